"""ControlStep: one control period per call (controller + law, no plant) for a real control loop."""
import copy

import pytest
import torch

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, SinusoidTrajectory, TwoLinkArm, make_robot, simulate
from neurofuzzy.errors import ConfigError, NonFiniteError, ShapeError
from neurofuzzy.sim.control_step import ControlStep
from tests.test_engines import initial_state, make_controller

F64 = torch.float64



def test_control_step_replays_an_eager_closed_loop():
    """Fed the states of an eager simulate run, the step gives that run's torques and θ."""
    B = 2
    c = make_controller(B, d0=0.05, radius=470.0)
    step_c = copy.deepcopy(c)
    traj = PaperTrajectory(dtype=F64)
    q0, qd0 = initial_state(B, spread=0.01)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, traj, q0, qd0, t_end=0.3, engine="eager")
    assert res.diagnostics["projecting"].any() and not res.diagnostics["in_dead_zone"].all()
    step = ControlStep(step_c)
    for k in range(res.n_steps):
        ref = traj(res.t[k])
        u = step(res.q[k], res.qd[k], ref.q, ref.qd, ref.qdd)
        torch.testing.assert_close(u, res.u[k], rtol=0, atol=1e-9 * (1 + float(res.u[k].abs().max())))
        for key, v in step.diagnostics.items():
            if v.dtype == torch.bool:
                assert torch.equal(v, res.diagnostics[key][k]), (k, key)
            else:
                torch.testing.assert_close(v, res.diagnostics[key][k], rtol=1e-9, atol=1e-12)
    torch.testing.assert_close(step_c.theta, c.theta, rtol=0, atol=1e-9 * float(c.theta.abs().max()))


def test_strided_and_grad_requiring_inputs_give_what_contiguous_ones_give():
    """The kernel reads the inputs' memory directly: a strided view (copied first) or a tensor that
    requires grad must give the same torque and θ as a plain contiguous one."""
    c = make_controller(2, d0=0.05, radius=470.0)
    c2 = copy.deepcopy(c)
    traj = PaperTrajectory(dtype=F64)
    state = torch.tensor([[0.1, -0.2], [0.3, 0.05]], dtype=F64)
    q_t, qd_t = state.t(), (2 * state).t()  # (2, 2) views with swapped strides
    assert not q_t.is_contiguous()
    ref = traj(torch.tensor(0.5, dtype=F64))
    qr = torch.stack((ref.q, ref.q))[:, 0]  # a strided (n,) view of the reference
    assert not qr.is_contiguous()
    u1 = ControlStep(c)(q_t, qd_t.requires_grad_(), qr, ref.qd, ref.qdd)
    u2 = ControlStep(c2)(q_t.contiguous(), qd_t.detach().contiguous(), qr.contiguous(), ref.qd, ref.qdd)
    assert torch.equal(u1, u2) and torch.equal(c.theta, c2.theta) and not torch.equal(c.theta, make_controller(2).theta)


def test_torque_only_leaves_theta_alone_and_matches_forward():
    c = make_controller(1)
    before = c.theta.clone()
    step = ControlStep(c, adapt=False)
    traj = PaperTrajectory(dtype=F64)
    q, qd = torch.tensor([[0.1, -0.2]], dtype=F64), torch.tensor([[0.3, 0.0]], dtype=F64)
    ref = traj(torch.tensor(0.5, dtype=F64))
    u = step(q, qd, ref.q, ref.qd, ref.qdd)
    expect = c(torch.tensor(0.5, dtype=F64), q, qd, type(ref)(*(x.expand(1, 2) for x in ref)))
    torch.testing.assert_close(u, expect, rtol=1e-12, atol=1e-9)
    assert torch.equal(c.theta, before) and step.diagnostics == {}


def test_a_singular_gain_gives_nan_for_that_robot_only_and_no_update():
    c = make_controller(2)
    omega1, bias1 = c.defuzzification.omega[1].clone(), c.defuzzification.bias[1].clone()
    with torch.no_grad():
        c.defuzzification.omega[1] = 0.0
        c.defuzzification.bias[1] = 1.0  # D = all ones: singular
    before = c.theta.clone()
    step = ControlStep(c)
    q, qd = initial_state(2)
    ref = PaperTrajectory(dtype=F64)(torch.tensor(0.0, dtype=F64))
    u = step(q, qd, ref.q, ref.qd, ref.qdd)
    assert torch.isnan(u[1]).all() and torch.isfinite(u[0]).all()
    assert torch.equal(c.theta[1], before[1]) and not torch.equal(c.theta[0], before[0])
    # Mend D from outside: the next call re-reads the controller and robot 1 is not stuck.
    with torch.no_grad():
        c.defuzzification.omega[1] = omega1
        c.defuzzification.bias[1] = bias1
    u = step(q, qd, ref.q, ref.qd, ref.qdd)
    assert torch.isfinite(u).all() and not torch.equal(c.theta[1], before[1])


def test_changes_from_outside_are_seen_and_u_is_a_new_tensor():
    """A state_dict loaded after the step was built (here: a non-zero α, which the kernel skips
    while it is zero and R^(a) = ∞) is used by the next call; returned torques are not reused."""
    c = make_controller(1)
    step = ControlStep(c, adapt=False)
    traj = PaperTrajectory(dtype=F64)
    ref = traj(torch.tensor(0.5, dtype=F64))
    q, qd = torch.tensor([[0.1, -0.2]], dtype=F64), torch.tensor([[0.3, 0.0]], dtype=F64)
    u1 = step(q, qd, ref.q, ref.qd, ref.qdd)
    kept = u1.clone()
    sd = c.state_dict()
    sd["implication.alpha"] = torch.full_like(sd["implication.alpha"], 3.0)
    c.load_state_dict(sd)
    u2 = step(q, qd, ref.q, ref.qd, ref.qdd)
    expect = c(torch.tensor(0.5, dtype=F64), q, qd, type(ref)(*(x.expand(1, 2) for x in ref)))
    torch.testing.assert_close(u2, expect, rtol=1e-12, atol=1e-9)
    assert torch.equal(u1, kept) and not torch.allclose(u2, u1)


def test_diagnostics_are_new_tensors_that_later_calls_leave_alone():
    """``step.diagnostics`` after one call keeps that call's values while the law runs on."""
    c = make_controller(1)
    step = ControlStep(c)
    traj = PaperTrajectory(dtype=F64)
    q, qd = torch.tensor([[0.4, -0.6]], dtype=F64), torch.tensor([[0.3, 0.0]], dtype=F64)
    ref = traj(torch.tensor(0.0, dtype=F64))
    step(q, qd, ref.q, ref.qd, ref.qdd)
    first = step.diagnostics
    kept = {k: v.clone() for k, v in first.items()}
    assert first["in_dead_zone"].dtype == torch.bool and first["s_norm"].dtype == F64
    for k in range(1, 20):
        ref = traj(torch.tensor(k * 1e-3, dtype=F64))
        step(q + 0.01 * k, qd, ref.q, ref.qd, ref.qdd)
    later = step.diagnostics
    assert not torch.equal(later["theta_norm"], kept["theta_norm"])  # θ moved: the values changed
    assert all(torch.equal(first[k], kept[k]) for k in kept)


def test_a_refused_call_changes_nothing_and_the_next_call_is_clean():
    c = make_controller(2, d0=0.05, radius=470.0)
    twin = copy.deepcopy(c)
    step, fresh = ControlStep(c), ControlStep(twin)
    q, qd = initial_state(2, spread=0.01)
    ref = PaperTrajectory(dtype=F64)(torch.tensor(0.1, dtype=F64))
    bad = q.clone()
    bad[1, 0] = float("nan")
    before = c.theta.clone()
    with pytest.raises(NonFiniteError, match=r"q holds NaN or infinite values \(first at index \(1, 0\)\)"):
        step(bad, qd, ref.q, ref.qd, ref.qdd)
    assert torch.equal(c.theta, before)  # robot 0 did not adapt either
    torch.testing.assert_close(step(q, qd, ref.q, ref.qd, ref.qdd), fresh(q, qd, ref.q, ref.qd, ref.qdd),
                               rtol=0, atol=0)
    assert torch.equal(c.theta, twin.theta)


def test_bad_calls_and_setups_are_refused_with_what_is_allowed():
    step = ControlStep(make_controller(1))
    ok = torch.zeros(1, 2, dtype=F64)
    r = torch.zeros(2, dtype=F64)
    with pytest.raises(ShapeError, match=r"q must be a torch.float64 tensor of shape \(1, 2\) \(\(B, n\)\), got \(3, 2\)"):
        step(torch.zeros(3, 2, dtype=F64), ok, r, r, r)
    with pytest.raises(ShapeError, match="float32"):
        step(ok.float(), ok, r, r, r)
    step32 = ControlStep(make_controller(3, dtype=torch.float32))
    with pytest.raises(ShapeError, match=r"qd must be a torch.float32 tensor of shape \(3, 2\)"):
        step32(torch.zeros(3, 2), torch.zeros(1, 2), torch.zeros(2), torch.zeros(2), torch.zeros(2))
    assert step32(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(2), torch.zeros(2), torch.zeros(2)).dtype \
        == torch.float32
    with pytest.raises(NonFiniteError, match="qdd_ref holds NaN or infinite"):
        step(ok, ok, r, r, torch.tensor([0.0, float("inf")], dtype=F64))
    with pytest.raises(NonFiniteError, match="qd holds NaN"):
        step(ok, torch.full((1, 2), float("nan"), dtype=F64), r, r, r)
    with pytest.raises(ShapeError, match="one reference for the batch"):
        step(ok, ok, ok, r, r)
    with pytest.raises(ConfigError, match="batch_shape"):
        ControlStep(make_controller(1).__class__(2, dtype=F64, validate=False))
    with pytest.raises(ConfigError, match="control_period"):
        ControlStep(make_controller(1), control_period=0.0)


@pytest.mark.slow  # compiles the numba kernel variant of three joints (about 40 s from a cold cache)
def test_three_joints_replay_an_eager_closed_loop():
    """n = 3 (4096 rules, the planar chain in the eager run, the 3 × 3 solve in the step)."""
    B, inf = 2, float("inf")
    w = [[0.005, inf, 3000.0, 2000.0, 2000.0], [0.0025, inf, 2000.0, 3000.0, 2000.0],
         [0.0025, inf, 2000.0, 2000.0, 3000.0]]
    c = AdaptiveFuzzyController(3, batch_shape=(B,), dtype=F64, d0=1e-4, adaptation_weights=w, validate=False)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(0))
    step_c = copy.deepcopy(c)
    traj = SinusoidTrajectory([[0.3], [0.3], [0.2]], [[1.5], [1.5], [1.5]], dtype=F64)
    q0 = torch.tensor([[-0.5, 0.4, 0.3]] * B, dtype=F64)
    # 20 steps: each eager step evaluates 4096 rules (the law leaves the dead zone within 4, see test_engines)
    res = simulate(make_robot("planar3", dtype=F64), c, traj, q0, torch.zeros_like(q0), t_end=0.02, engine="eager")
    assert not res.diagnostics["in_dead_zone"].all()
    step = ControlStep(step_c)
    for k in range(res.n_steps):
        ref = traj(res.t[k])
        u = step(res.q[k], res.qd[k], ref.q, ref.qd, ref.qdd)
        torch.testing.assert_close(u, res.u[k], rtol=0, atol=1e-9 * (1 + float(res.u[k].abs().max())))
    torch.testing.assert_close(step_c.theta, c.theta, rtol=0, atol=1e-9 * float(c.theta.abs().max()))


def test_control_step_drives_the_baselines_and_advances_their_state():
    """A PID (its integral) and Slotine–Li (its estimates) under ControlStep replay an eager run."""
    from neurofuzzy import PIDController, SlotineLiController

    traj = PaperTrajectory(dtype=F64)
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    for make in (lambda: PIDController(2, ki=500.0, batch_shape=(1,), dtype=F64),
                 lambda: SlotineLiController(TwoLinkArm.paper_nominal("paper", dtype=F64), batch_shape=(1,))):
        c, step_c = make(), make()
        q0, qd0 = initial_state(1)
        res = simulate(copy.deepcopy(robot), c, traj, q0, qd0, t_end=0.2, engine="eager")
        step = ControlStep(step_c)
        for k in range(res.n_steps):
            ref = traj(res.t[k])
            u = step(res.q[k], res.qd[k], ref.q, ref.qd, ref.qdd)
            torch.testing.assert_close(u, res.u[k], rtol=1e-10, atol=1e-9)
        for (name, a), b in zip(c.state_dict().items(), step_c.state_dict().values()):
            torch.testing.assert_close(b, a, rtol=1e-10, atol=1e-12, msg=name)
        assert step.diagnostics == {}
