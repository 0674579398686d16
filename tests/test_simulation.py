"""The batched simulation loop: batch consistency, divergence isolation, events, resume."""
import pytest
import torch
from torch import nn

from neurofuzzy.errors import ConfigError, ShapeError
from neurofuzzy.sim.integrators import INTEGRATORS
from neurofuzzy.plants.arms import TwoLinkArm, make_robot
from neurofuzzy.sim.simulation import Divergence, SimulationResult, simulate
from neurofuzzy.sim.trajectories import PaperTrajectory, QuinticTrajectory

F64 = torch.float64
FIELDS = ("t", "q", "qd", "q_ref", "qd_ref", "u", "e", "ed")


class PD(nn.Module):
    """Computed-reference PD with a per-element adapted offset, following the protocol."""

    def __init__(self, B, n, kp=400.0, kv=80.0, dtype=F64):
        super().__init__()
        self.kp, self.kv = kp, kv
        self.register_buffer("bias", torch.zeros(B, n, dtype=dtype))  # adapted per element
        self.register_buffer("poison", torch.zeros(B, n, dtype=dtype))  # added to u

    def forward(self, t, q, qd, ref):
        return self.kp * (ref.q - q) + self.kv * (ref.qd - qd) + self.bias + self.poison

    @torch.no_grad()
    def adapt_(self, t, q, qd, ref, u, dt, active):
        s = 5.0 * (ref.q - q) + (ref.qd - qd)
        self.bias.add_(torch.where(active[:, None], 50.0 * s * dt, 0.0))
        return {"V": 0.5 * (s * s).sum(-1), "active": active}


def initial_state(B, n=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    q0 = torch.tensor([-1.5, -1.2, 0.3][:n], dtype=F64) + 0.2 * torch.randn(B, n, generator=g, dtype=F64)
    return q0, torch.zeros(B, n, dtype=F64)


def run(B, t_end=0.1, robot=None, controller=None, **kw):
    robot = robot if robot is not None else TwoLinkArm("paper", dtype=F64)
    controller = controller if controller is not None else PD(B, robot.n)
    q0, qd0 = initial_state(B, robot.n)
    return simulate(robot, controller, PaperTrajectory(dtype=F64), q0, qd0, t_end=t_end, **kw)


def test_result_shapes_and_diagnostics():
    res = run(3, t_end=0.05)
    assert isinstance(res, SimulationResult) and res.n_steps == 50
    assert res.q.shape == res.u.shape == res.e.shape == (50, 3, 2) and res.t.shape == (50,)
    assert res.diagnostics["V"].shape == (50, 3) and res.diagnostics["active"].dtype == torch.bool
    torch.testing.assert_close(res.e, res.q - res.q_ref)
    torch.testing.assert_close(res.ed, res.qd - res.qd_ref)
    assert res.t[0] == 0.0 and abs(res.t_final - 0.05) < 1e-12
    assert not res.diverged.any() and (res.diverged_step == -1).all()


@pytest.mark.parametrize("B", [1, 2, 3])
def test_batched_run_equals_single_runs(B):
    robots = TwoLinkArm("paper", dtype=F64).sample_uncertain(B, generator=torch.Generator().manual_seed(7))
    q0, qd0 = initial_state(B)
    batched = simulate(robots, PD(B, 2), PaperTrajectory(dtype=F64), q0, qd0, t_end=0.05)
    for b in range(B):
        params = {k: float(v[b]) for k, v in robots.parameters_dict().items()}
        single = simulate(TwoLinkArm("paper", params=params, dtype=F64), PD(1, 2), PaperTrajectory(dtype=F64),
                          q0[b:b + 1], qd0[b:b + 1], t_end=0.05)
        for f in FIELDS[1:]:
            torch.testing.assert_close(getattr(batched, f)[:, b], getattr(single, f)[:, 0], rtol=0, atol=1e-12)
        torch.testing.assert_close(batched.diagnostics["V"][:, b], single.diagnostics["V"][:, 0],
                                   rtol=0, atol=1e-12)


@pytest.mark.parametrize("poison, q_limit, reason", [
    (1e9, 1e2, Divergence.STATE_LIMIT),
    (1e300, float("inf"), Divergence.NONFINITE_STATE),
    (float("nan"), 1e2, Divergence.NONFINITE_TORQUE),
])
def test_divergent_element_is_frozen_and_isolated(poison, q_limit, reason):
    clean = run(3, q_limit=q_limit, qd_limit=float("inf"))
    ctrl = PD(3, 2)
    ctrl.poison[1, 0] = poison
    res = run(3, controller=ctrl, q_limit=q_limit, qd_limit=float("inf"))
    assert res.diverged.tolist() == [False, True, False]
    assert res.diverged_reason.tolist() == [0, int(reason), 0]
    k = int(res.diverged_step[1])
    assert res.diverged_step[[0, 2]].tolist() == [-1, -1] and 0 <= k < 3
    for f in FIELDS[1:]:
        assert torch.equal(getattr(res, f)[:, [0, 2]], getattr(clean, f)[:, [0, 2]]), f
    assert torch.equal(res.q_final[[0, 2]], clean.q_final[[0, 2]])
    # Frozen: state held (finite), torque zero, adaptation stopped.
    assert bool(torch.isfinite(res.q[:, 1]).all() and torch.isfinite(res.q_final[1]).all())
    assert (res.q[k + 1:, 1] == res.q[k + 1, 1]).all() and (res.u[k + 1:, 1] == 0).all()
    assert not res.diagnostics["active"][k + 1:, 1].any()
    bias = ctrl.bias.clone()
    more = simulate(TwoLinkArm("paper", dtype=F64), ctrl, PaperTrajectory(dtype=F64), t_end=0.15,
                    **res.resume_kwargs())
    assert torch.equal(ctrl.bias[1], bias[1]) and not torch.equal(ctrl.bias[0], bias[0])
    assert (more.u[:, 1] == 0).all() and more.diverged_reason[1] == Divergence.FROZEN_ON_ENTRY


def test_events_apply_once_at_their_time():
    calls = []

    def payload(robot):
        calls.append(1)
        robot.set_parameters(m2=2 * robot.masses[..., 1])

    robot = TwoLinkArm("paper", dtype=F64)
    res = run(2, robot=robot, events=[(0.05, payload)])
    clean = run(2)
    assert len(calls) == 1 and robot.masses[1].item() == 2 * 6.35
    assert torch.equal(res.q[:51], clean.q[:51])  # state at 0.05 is before the change acts
    assert not torch.allclose(res.q[60:], clean.q[60:], rtol=0, atol=1e-9)


def test_chunked_run_equals_one_run():
    def pieces():
        robot = TwoLinkArm("paper", dtype=F64)
        events = [(0.07, lambda r: r.set_parameters(m2=12.7))]
        ctrl = PD(3, 2)
        ctrl.poison[2, 1] = 1e9
        return robot, ctrl, events

    robot, ctrl, events = pieces()
    q0, qd0 = initial_state(3)
    one = simulate(robot, ctrl, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.12, events=events)
    robot, ctrl, events = pieces()
    parts, kw = [], dict(q0=q0, qd0=qd0, t0=0.0)
    for t_end in (0.04, 0.07, 0.12):
        parts.append(simulate(robot, ctrl, PaperTrajectory(dtype=F64), t_end=t_end, events=events, **kw))
        kw = parts[-1].resume_kwargs()
    for f in FIELDS:
        assert torch.equal(torch.cat([getattr(p, f) for p in parts]), getattr(one, f)), f
    assert torch.equal(torch.cat([p.diagnostics["V"] for p in parts]), one.diagnostics["V"])
    assert torch.equal(parts[-1].q_final, one.q_final) and parts[-1].t_final == one.t_final
    assert parts[-1].diverged.tolist() == one.diverged.tolist() == [False, False, True]
    assert parts[-1].diverged_reason[2] == Divergence.FROZEN_ON_ENTRY


def test_substeps_and_decimation():
    full = run(2, t_end=0.06, dt=5e-4, control_period=1e-3)
    assert full.n_steps == 60
    dec = run(2, t_end=0.06, dt=5e-4, control_period=1e-3, record_every=4)
    assert dec.q.shape[0] == 15
    for f in FIELDS:
        assert torch.equal(getattr(dec, f), getattr(full, f)[::4]), f
    # The torque is held over the substeps: u changes only at control instants.
    fine = run(2, t_end=0.06, dt=5e-4, control_period=5e-4)
    assert not torch.allclose(fine.q_final, full.q_final, rtol=0, atol=1e-12)


@pytest.mark.parametrize("integrator", sorted(INTEGRATORS))
def test_integrators_converge_with_their_order(integrator):
    robot = make_robot("planar3", dtype=F64)
    q0, qd0 = initial_state(2, n=3)
    rest = QuinticTrajectory(torch.zeros(3), torch.zeros(3), dtype=F64)

    def final(dt, method):
        return simulate(robot, lambda t, q, qd, ref: torch.zeros_like(q), rest, q0, qd0, t_end=0.2, dt=dt,
                        control_period=dt, integrator=method).q_final

    exact = final(1e-3, "rk4")
    err = [(final(dt, integrator) - exact).abs().max().item() for dt in (0.02, 0.01)]
    order = {"euler": 1, "semi_implicit": 1, "rk4": 4}[integrator]
    assert 2 ** order * 0.6 < err[0] / err[1] < 2 ** order * 1.6


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_float32_and_float64(dtype):
    robot = TwoLinkArm("paper", dtype=dtype)
    q0, qd0 = (x.to(dtype) for x in initial_state(2))
    res = simulate(robot, PD(2, 2, dtype=dtype), PaperTrajectory(dtype=F64), q0, qd0, t_end=0.05)
    assert res.q.dtype == res.u.dtype == dtype and bool(torch.isfinite(res.q).all())
    assert res.t.dtype == F64


def test_progress_called():
    seen = []
    run(1, t_end=0.01, record_every=5, progress=lambda step, total, info: seen.append((step, total, info["t"])))
    assert [s[:2] for s in seen] == [(0, 10), (5, 10), (10, 10)]


def test_bad_inputs():
    robot, traj, ctrl = TwoLinkArm("paper", dtype=F64), PaperTrajectory(dtype=F64), PD(2, 2)
    q0, qd0 = initial_state(2)
    with pytest.raises(ValueError, match="integer multiple"):
        simulate(robot, ctrl, traj, q0, qd0, t_end=0.1, dt=1e-3, control_period=1.5e-3)
    with pytest.raises(ShapeError):
        simulate(robot, ctrl, traj, q0[0], qd0[0], t_end=0.1)
    with pytest.raises(ShapeError):
        simulate(robot, ctrl, traj, torch.zeros(2, 3, dtype=F64), torch.zeros(2, 3, dtype=F64), t_end=0.1)
    with pytest.raises(ShapeError):
        simulate(TwoLinkArm(batch_shape=(3,), dtype=F64), ctrl, traj, q0, qd0, t_end=0.1)
    with pytest.raises(ConfigError, match="robot.to"):
        simulate(TwoLinkArm("paper", dtype=torch.float32), ctrl, traj, q0, qd0, t_end=0.1)
    with pytest.raises(ConfigError, match="rk4"):
        simulate(robot, ctrl, traj, q0, qd0, t_end=0.1, integrator="leapfrog")
    res = simulate(robot, ctrl, traj, q0 * float("nan"), qd0, t_end=0.1)  # frozen per robot
    assert res.diverged.all() and (res.diverged_reason == Divergence.NONFINITE_STATE).all()
