"""The numba engine (``simulate(engine="numba")``): its own variants, the baselines, the
chains, invariances and refusals.

The tests it shares with the other engines (eager agreement with dead-zone and
projection, the NumPy references, divergence freezing, events, decimated recording)
are in ``tests/test_engines.py``. No timed tests.
"""
import copy

import numba
import pytest
import torch

from neurofuzzy import (AdaptiveFuzzyController, ComputedTorqueController, ControllerBank, FrictionDisturbance,
                        PaperTrajectory, PDController, PIDController, PlanarArm, SinusoidTrajectory,
                        SlotineLiController, TwoLinkArm, make_robot, nominal_scaled_gamma, simulate)
from neurofuzzy.plants.disturbances import NoDisturbance
from neurofuzzy.sim.engines import numba_engine
from neurofuzzy.errors import ConfigError
from neurofuzzy.fuzzy.membership import Gaussian, paper_labels
from neurofuzzy.sim.simulation import Divergence
from tests.test_engines import FIELDS, assert_runs_close, both, initial_state, make_controller

F64 = torch.float64
#: The tests that need a kernel variant of their own (three joints): about 40 s to compile from a cold cache.
N3 = pytest.mark.slow


def run(engine, c, robot=None, t_end=0.1, B=2, traj=None, **kw):
    c = copy.deepcopy(c)
    robot = copy.deepcopy(robot) if robot is not None else TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(B, spread=0.01)
    res = simulate(robot, c, traj or PaperTrajectory(dtype=F64), q0, qd0, t_end=t_end, engine=engine, **kw)
    return res, c


def assert_identical(a, b):
    (ra, ca), (rb, cb) = a, b
    for f in FIELDS + ("diverged", "diverged_step", "diverged_reason", "q_final", "qd_final"):
        assert torch.equal(getattr(ra, f), getattr(rb, f)), f
    for k, v in ra.diagnostics.items():
        assert torch.equal(v, rb.diagnostics[k]), k
    assert torch.equal(ca.theta, cb.theta)


@pytest.mark.parametrize("case", ["min_tnorm", "live_alpha", "batched_labels", "no_disturbance", "physical_rk4"])
def test_numba_variants_match_eager(case):
    B, robot, kw = 2, TwoLinkArm.paper_true("paper", dtype=F64), {}
    if case == "min_tnorm":
        kw = dict(tnorm="min")
    elif case == "live_alpha":  # R^(a) finite: the α block of eq. (21) adapts, f̃ enters every sum
        kw = dict(adaptation_weights=[[0.01, 0.02, 500.0, 333.3], [0.005, 0.01, 333.3, 500.0]], d0=1e-4)
    elif case == "batched_labels":  # one label set per robot
        labels = paper_labels(4, dtype=F64, batch_shape=(B,), validate=False)
        with torch.no_grad():
            for p in labels.parameters():
                p.mul_(1 + 0.05 * torch.arange(B, dtype=F64).view(B, *([1] * (p.dim() - 1))))
        kw = dict(membership=labels)
    elif case == "no_disturbance":
        robot = TwoLinkArm.paper_true("paper", dtype=F64, disturbance=NoDisturbance())
    else:
        robot = TwoLinkArm.paper_true("physical", dtype=F64)
    if case == "batched_labels":  # (the LS init takes shared labels; random consequents instead)
        c = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=F64, validate=False, d0=1e-4, **kw)
        c.randomize_consequents_(generator=torch.Generator().manual_seed(3))
        a, b = run("eager", c, t_end=0.2), run("numba", c, t_end=0.2)
    else:
        a, b = both(B, 0.2, robot=robot, engines=("eager", "numba"), **kw)
    assert a[0].diagnostics["in_dead_zone"].float().mean() < 1  # the law ran
    assert_runs_close(a, b)
    if case == "live_alpha":
        assert not torch.equal(b[1].implication.alpha, make_controller(B, **kw).implication.alpha)


def test_segments_threads_and_chunks_do_not_change_a_single_bit(monkeypatch):
    """Robot-major order: the kernel's segment length, the thread split and where a run is cut
    leave every result bitwise the same."""
    c = make_controller(16, d0=0.05, radius=470.0)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = run("numba", c, B=16, t_end=0.3)
        monkeypatch.setattr(numba_engine, "SEGMENT", 7)
        monkeypatch.setattr(numba_engine, "MIN_ROBOT_STEPS_PER_THREAD", 1)  # 16 robots over 2 threads
        torch.set_num_threads(2)
        split = run("numba", c, B=16, t_end=0.3)
    finally:
        torch.set_num_threads(threads)
    assert_identical(one, split)
    # the same run in three calls
    ce, robot = copy.deepcopy(c), TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(16, spread=0.01)
    kw, parts = dict(q0=q0, qd0=qd0, t0=0.0), []
    for t_end in (0.05, 0.21, 0.3):
        parts.append(simulate(robot, ce, PaperTrajectory(dtype=F64), t_end=t_end, engine="numba", **kw))
        kw = parts[-1].resume_kwargs()
    for f in FIELDS:
        assert torch.equal(torch.cat([getattr(p, f) for p in parts]), getattr(one[0], f)), f
    assert torch.equal(ce.theta, one[1].theta)


def test_float32_numba_tracks_float64():
    c64 = make_controller(4, d0=0.05, radius=470.0)
    c32 = copy.deepcopy(c64).to(torch.float32)
    r64, _ = run("numba", c64, B=4, t_end=0.5)
    q0, qd0 = initial_state(4, dtype=torch.float32, spread=0.01)
    r32 = simulate(TwoLinkArm.paper_true("paper", dtype=torch.float32), c32, PaperTrajectory(dtype=torch.float32),
                   q0, qd0, t_end=0.5, engine="numba")
    assert r32.q.dtype == torch.float32
    torch.testing.assert_close(r32.e.double(), r64.e, rtol=0, atol=1e-4)


def test_progress_is_called_per_segment_and_at_the_end(monkeypatch):
    monkeypatch.setattr(numba_engine, "SEGMENT", 30)
    seen = []
    run("numba", make_controller(2), t_end=0.1, progress=lambda k, total, info: seen.append((k, total)))
    assert seen == [(30, 100), (60, 100), (90, 100), (100, 100)]


def test_unsupported_setups_name_the_reason_and_auto_falls_back():
    c = make_controller(2)
    traj = SinusoidTrajectory(torch.rand(2, 2, 1, dtype=F64), torch.ones(2, 2, 1, dtype=F64))  # one per robot
    with pytest.raises(ConfigError, match="shared by all robots"):
        run("numba", c, traj=traj)
    auto, fused = run("auto", c, traj=traj), run("fused", c, traj=traj)
    assert_identical(auto, fused)
    push = TwoLinkArm.paper_true("paper", dtype=F64, disturbance=lambda q, qd, t: 0.1 * q)
    with pytest.raises(ConfigError, match="FrictionDisturbance"):
        run("numba", c, robot=push)
    assert_identical(run("auto", c, robot=push), run("fused", c, robot=push))


def test_auto_and_the_alias_native_run_numba():
    c = make_controller(2, d0=0.05, radius=470.0)
    ref = run("numba", c, t_end=0.05)
    assert_identical(run("auto", c, t_end=0.05), ref)
    assert_identical(run("native", c, t_end=0.05), ref)  # "native" is an alias of "numba"


def test_a_trajectory_written_for_scalar_time_is_called_per_step():
    """simulate's protocol promises a 0-dim t; a callable that stacks its joints on dim 0
    must not be handed a vector of times."""
    from neurofuzzy.sim.trajectories import Reference

    def traj(t):
        t = torch.as_tensor(t, dtype=F64)
        return Reference(torch.stack((0.3 * torch.sin(t), 0.2 * torch.cos(3 * t))),
                         torch.stack((0.3 * torch.cos(t), -0.6 * torch.sin(3 * t))),
                         torch.stack((-0.3 * torch.sin(t), -1.8 * torch.cos(3 * t))))

    c = make_controller(2)
    a, b = run("fused", c, traj=traj, t_end=0.05), run("numba", c, traj=traj, t_end=0.05)
    assert_runs_close(a, b)
    torch.testing.assert_close(b[0].q_ref[5, 0], torch.stack(traj(torch.tensor(0.005, dtype=F64)).q.unbind()))


def test_a_sinusoid_subclass_with_its_own_forward_is_followed_and_the_paper_trajectory_tabulated():
    """The engine tabulates a ``SinusoidTrajectory`` (``tabulate``: the bits of its forward) only
    where ``forward`` is the class's own: a subclass that overrides it gets its references from
    the override, as the torch engines do."""
    class Shifted(PaperTrajectory):
        def forward(self, t):
            ref = super().forward(t)
            return ref._replace(q=ref.q + 0.05)

    c = make_controller(2)
    shifted, paper = run("numba", c, traj=Shifted(dtype=F64), t_end=0.05), run("numba", c, t_end=0.05)
    torch.testing.assert_close(shifted[0].q_ref, paper[0].q_ref + 0.05, rtol=0, atol=1e-15)
    assert_runs_close(run("fused", c, traj=Shifted(dtype=F64), t_end=0.05), shifted)
    expect = PaperTrajectory(dtype=F64)(paper[0].t).q  # (T, n) at the recorded times
    assert torch.equal(paper[0].q_ref, expect[:, None].expand_as(paper[0].q_ref))


def test_an_event_that_installs_an_unsupported_disturbance_is_refused():
    class Push(torch.nn.Module):
        def forward(self, q, qd, t):
            return torch.full_like(q, 50.0)

    def install(robot):
        robot.disturbance = Push()

    with pytest.raises(ConfigError, match="FrictionDisturbance"):
        run("numba", make_controller(2), t_end=0.05, events=[(0.02, install)])


def test_nan_propagates_as_in_the_fused_clamps():
    """float32 R^(c) = 1e-39 makes r_inv = inf: the law's NaNs must keep θ unchanged (keep = false),
    as torch's clamp_min does in the fused step, not be clamped to 0."""
    w = torch.tensor([[1e-39, float("inf"), 1.0, 1.0], [1.0, float("inf"), 1.0, 1.0]], dtype=F64)
    c = AdaptiveFuzzyController(2, batch_shape=(2,), dtype=torch.float32, validate=False, adaptation_weights=w)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(1))
    assert torch.isinf(c.r_inv[0, 0, 0])
    robot = TwoLinkArm.paper_true("paper", dtype=torch.float32)
    q0, qd0 = initial_state(2, dtype=torch.float32, spread=0.01)
    out = []
    for eng in ("fused", "numba"):
        ce = copy.deepcopy(c)
        out.append((simulate(copy.deepcopy(robot), ce, PaperTrajectory(dtype=torch.float32), q0, qd0, t_end=0.005,
                             engine=eng), ce))
    (f, cf), (n, cn) = out
    assert torch.isfinite(cn.theta).all() and not n.diverged.any()
    assert torch.equal(cn.theta, cf.theta) and torch.equal(cn.theta, c.theta)  # no update was kept
    torch.testing.assert_close(n.diagnostics["theta_norm"], f.diagnostics["theta_norm"])


@pytest.mark.slow  # compiles the numba kernel variant of one label per input (about 35 s from a cold cache)
def test_one_label_per_input_matches_eager():
    c = AdaptiveFuzzyController(2, batch_shape=(2,), dtype=F64, validate=False, d0=1e-4,
                                membership=Gaussian(4, centres=[0.0], widths=[1.0], dtype=F64))
    c.randomize_consequents_(generator=torch.Generator().manual_seed(3))
    assert_runs_close(run("eager", c, t_end=0.05), run("numba", c, t_end=0.05))


def _sampled_chain(n, B):
    robot = (make_robot("planar3", dtype=F64) if n == 3 else
             PlanarArm(n, masses=[1.0 + 0.5 * i for i in range(n)], lengths=[1.0 - 0.1 * i for i in range(n)],
                       armature=[2.0] * n, dtype=F64))
    return robot.sample_uncertain(B, generator=torch.Generator().manual_seed(2))


@pytest.mark.parametrize("n, symmetric", [(2, True), pytest.param(3, True, marks=N3), pytest.param(3, False, marks=N3)])
def test_planar_chains_match_eager_with_projection(n, symmetric, monkeypatch):
    """The chain dynamics and the n-joint law (n × n solve with σ_min/σ_max, the symmetric
    ω update) against the eager loop, on sampled robots, with the projection active.
    The paper's four labels (256 rules for n = 2, 4096 for n = 3). The kernels special-case
    n = 2 only, so n = 3 runs the code every larger chain runs; each (n, labels) is a kernel
    compiled for the suite (about 40 s from a cold cache: the n = 3 cases are slow-marked),
    and these two are the ones other tests compile too.
    The same run cut into 3-step segments (the law's last step of each is applied at its end,
    not by the next step's pass) is bitwise the same."""
    B = 3
    w = [[0.005, float("inf")] + [3000.0 if k == i else 2000.0 for k in range(n)] for i in range(n)]
    c = AdaptiveFuzzyController(n, batch_shape=(B,), dtype=F64, d0=1e-4, adaptation_weights=w, validate=False,
                                symmetric=symmetric)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(0))
    c.radius = 0.999 * float(c.theta.flatten(-2).norm(dim=-1).min())  # every joint at the ball's edge
    traj = SinusoidTrajectory([[0.3]] * n, [[1.5]] * n, dtype=F64)
    q0 = torch.tensor([[0.3 * (-1) ** i for i in range(n)]] * B, dtype=F64) + 0.01 * torch.arange(B, dtype=F64)[:, None]
    robot = _sampled_chain(n, B)
    runs = []
    for eng in ("eager", "numba"):
        ce = copy.deepcopy(c)
        runs.append((simulate(copy.deepcopy(robot), ce, traj, q0, torch.zeros_like(q0), t_end=0.02, engine=eng), ce))
    d = runs[0][0].diagnostics
    assert d["projecting"].any() and not d["in_dead_zone"].all()
    assert_runs_close(*runs)
    monkeypatch.setattr(numba_engine, "SEGMENT", 3)
    ce = copy.deepcopy(c)
    cut = simulate(copy.deepcopy(robot), ce, traj, q0, torch.zeros_like(q0), t_end=0.02, engine="numba")
    assert_identical(runs[1], (cut, ce))


@N3
def test_the_conditioning_test_of_a_large_nearly_singular_gain_matches_svdvals():
    """σ_min/σ_max of D = bias (ω = 0) with entries near 1e100: a nearly rank-1 upper block, so
    σ_min/σ_max ≈ 2.5e-11 < rcond. The one-sided Jacobi must not overflow (al·be) and call
    it conditioned: like the eager loop, the robot is frozen with a non-finite torque. (With
    ω = 0 the labels do not enter D; the paper's share the kernel of the n = 3 tests.)"""
    n = 3
    c = AdaptiveFuzzyController(n, batch_shape=(1,), dtype=F64, validate=False,
                                adaptation_weights=[[0.005, float("inf")] + [1.0] * n for _ in range(n)])
    with torch.no_grad():
        c.defuzzification.omega.zero_()
        c.defuzzification.bias.copy_(1e100 * torch.tensor([[1.0, 1.0, 0.0], [1.0, 1.0 + 1e-10, 0.0],
                                                            [0.0, 0.0, 1.0]], dtype=F64))
    sv = torch.linalg.svdvals(c.defuzzification.bias[0])
    assert float(sv[-1] / sv[0]) < c.rcond
    traj = SinusoidTrajectory([[0.3]] * n, [[1.5]] * n, dtype=F64)
    q0 = torch.zeros(1, n, dtype=F64)
    out = [simulate(_sampled_chain(n, 1), copy.deepcopy(c), traj, q0, q0, t_end=0.003, engine=eng)
           for eng in ("eager", "numba")]
    assert out[0].diverged_reason.tolist() == [int(Divergence.NONFINITE_TORQUE)]
    assert torch.equal(out[1].diverged_reason, out[0].diverged_reason)


def _baselines(B, nominal, robot, dtype=F64):
    """One of each baseline, ``B`` robots each, with per-element gains where they take them."""
    spread = 1 + 0.1 * torch.arange(B, dtype=dtype)[:, None]
    return ControllerBank({
        "pd": PDController(2, kp=2000.0 * spread, kv=500.0, batch_shape=(B,), dtype=dtype),
        "pid": PIDController(2, kp=2000.0, kv=500.0, ki=4000.0 * spread, batch_shape=(B,), dtype=dtype),
        "ct": ComputedTorqueController(nominal, kp=100.0, kv=65.0),
        "ct_i": ComputedTorqueController(nominal, kp=100.0, kv=65.0, ki=200.0, batch_shape=(B,)),
        "ct_true": ComputedTorqueController(robot_rows(robot, B), kp=100.0,
                                            kv=65.0, batch_shape=(B,)),
        "sl": SlotineLiController(nominal, batch_shape=(B,)),
        "sl_diag": SlotineLiController(nominal, batch_shape=(B,), gamma=nominal_scaled_gamma(nominal, 0.05 * spread[:, 0])),
    }, [B] * 7)


def robot_rows(robot, B):
    """The first ``B`` robots of a sampled plant, as a plant of their own."""
    r = copy.deepcopy(robot)
    for name, buf in list(r._buffers.items()):
        if buf is not None and buf.dim() >= 1 and buf.shape[0] == robot.batch_shape[0]:
            r._buffers[name] = buf[:B].clone()
    r.batch_shape = torch.Size((B,))
    return r


@pytest.mark.parametrize("preset, integrator", [("paper", "rk4"), ("physical", "rk4"), ("physical", "semi_implicit"),
                                                ("physical", "euler")])
def test_every_baseline_matches_eager_in_one_bank(preset, integrator):
    """PD, PID, computed torque with and without integral action and with the true model, and
    Slotine–Li with a scalar and with a diagonal (nominal-scaled, per-element) Γ, side by side on
    sampled robots: the kernel's torques, integrals and estimates are the eager ones (float64),
    and a robot started beyond the limits is frozen alone."""
    B = 3
    robot = TwoLinkArm.paper_true(preset, dtype=F64).sample_uncertain(7 * B, generator=torch.Generator().manual_seed(4))
    nominal = TwoLinkArm.paper_nominal(preset, dtype=F64)
    bank = _baselines(B, nominal, robot)
    q0, qd0 = initial_state(7 * B, spread=0.01)
    q0[4, 0] = 150.0  # beyond q_limit: frozen on its first step
    runs = []
    for eng in ("eager", "numba"):
        b = copy.deepcopy(bank)
        res = simulate(copy.deepcopy(robot), b, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.3, engine=eng,
                       integrator=integrator)
        runs.append((res, b))
    (ra, ba), (rb, bb) = runs
    for f in FIELDS:
        x = getattr(ra, f)
        torch.testing.assert_close(getattr(rb, f), x, rtol=0, atol=1e-11 * (1 + float(x[torch.isfinite(x)].abs().max())),
                                   msg=f)
    for f in ("diverged", "diverged_step", "diverged_reason"):
        assert torch.equal(getattr(ra, f), getattr(rb, f)), f
    assert rb.diverged.tolist() == [i == 4 for i in range(7 * B)]
    for name, buf in ba.state_dict().items():
        torch.testing.assert_close(bb.state_dict()[name], buf, rtol=1e-12, atol=1e-12, msg=name)
    assert not torch.equal(bb.members[1].integral, torch.zeros_like(bb.members[1].integral))  # integrated
    assert not torch.equal(bb.members[5].a_hat, bank.members[5].a_hat)  # adapted
    assert not torch.equal(bb.members[6].a_hat, bank.members[6].a_hat)


@pytest.mark.parametrize("n", [2, pytest.param(3, marks=N3)])  # n = 2 special-cased in the kernels, n = 3 the code of every larger n
def test_chains_with_friction_under_every_baseline_but_slotine_li_match_eager(n):
    robot = PlanarArm(n, masses=[1.0 + 0.3 * i for i in range(n)], lengths=[0.9 - 0.1 * i for i in range(n)],
                      armature=[1.0] * n, dtype=F64,
                      disturbance=FrictionDisturbance(0.5 * torch.eye(n) + 0.1, [0.2] * n, dtype=F64))
    robot = robot.sample_uncertain(4, generator=torch.Generator().manual_seed(5))
    nominal = PlanarArm(n, masses=[1.0] * n, lengths=[0.8] * n, armature=[1.0] * n, dtype=F64)
    bank = ControllerBank({"pid": PIDController(n, kp=400.0, kv=40.0, ki=100.0, batch_shape=(2,), dtype=F64),
                           "ct": ComputedTorqueController(nominal, ki=50.0, batch_shape=(2,))}, [2, 2])
    traj = SinusoidTrajectory([[0.4]] * n, [[1.0 + 0.2 * i] for i in range(n)], dtype=F64)
    q0 = torch.full((4, n), 0.1, dtype=F64)
    out = []
    for eng in ("eager", "numba"):
        b = copy.deepcopy(bank)
        out.append((simulate(copy.deepcopy(robot), b, traj, q0, torch.zeros_like(q0), t_end=0.2, engine=eng), b))
    (ra, ba), (rb, bb) = out
    for f in FIELDS:
        torch.testing.assert_close(getattr(rb, f), getattr(ra, f), rtol=1e-10, atol=1e-10, msg=f)
    torch.testing.assert_close(bb.members[1].integral, ba.members[1].integral, rtol=1e-10, atol=1e-14)


@N3
def test_adaptive_controller_on_a_chain_with_friction_matches_eager():
    n, B = 3, 2
    robot = make_robot("planar3", dtype=F64)
    robot.disturbance = FrictionDisturbance(torch.full((n, n), 0.3), [0.1, 0.2, 0.3], dtype=F64)
    w = [[0.005, float("inf")] + [3000.0 if k == i else 2000.0 for k in range(n)] for i in range(n)]
    c = AdaptiveFuzzyController(n, batch_shape=(B,), dtype=F64, d0=1e-4, adaptation_weights=w, validate=False)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(0))
    traj = SinusoidTrajectory([[0.3]] * n, [[1.5]] * n, dtype=F64)
    q0 = torch.tensor([[0.2, -0.1, 0.1]] * B, dtype=F64)
    runs = []
    for eng in ("eager", "numba"):
        ce = copy.deepcopy(c)
        runs.append((simulate(copy.deepcopy(robot), ce, traj, q0, torch.zeros_like(q0), t_end=0.03, engine=eng), ce))
    assert_runs_close(*runs)


def test_a_per_element_gain_batch_is_one_call_and_each_row_is_its_own_controller():
    """Tuning evaluates many gains at once: row b of a batched PD equals a PD with gains b alone."""
    B = 4
    kp = torch.tensor([[500.0], [1000.0], [2000.0], [4000.0]], dtype=F64).expand(B, 2)
    robot = TwoLinkArm.paper_true("physical", dtype=F64)
    q0, qd0 = initial_state(B)
    res = simulate(robot, PDController(2, kp=kp, kv=300.0, batch_shape=(B,), dtype=F64), PaperTrajectory(dtype=F64),
                   q0, qd0, t_end=0.2, engine="numba")
    for b in range(B):
        one = simulate(robot, PDController(2, kp=kp[b], kv=300.0, dtype=F64), PaperTrajectory(dtype=F64), q0[b:b + 1],
                       qd0[b:b + 1], t_end=0.2, engine="numba")
        assert torch.equal(one.q[:, 0], res.q[:, b])


def test_the_tables_run_torch_on_one_thread_and_restore_the_count_even_on_error():
    from neurofuzzy.sim.engines.numba_engine import one_torch_thread

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        with pytest.raises(ValueError, match="from the trajectory"):
            with one_torch_thread():
                assert torch.get_num_threads() == 1
                raise ValueError("from the trajectory")
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("d, L", [(2, 2), (4, 2), (6, 2), (2, 3), (4, 3), (4, 4), (6, 4), (8, 2)])
def test_the_kernels_rule_grid_is_the_brute_force_grid_for_any_inputs_labels_and_t_norm(d, L):
    """``kernels.firing`` builds ĝ as the outer product of two halves' grids: it must equal the
    grid computed rule by rule (eqs. 8–9), with the product or minimum t-norm, normalised or not
    (with the product t-norm also through the product of the label sums)."""
    import itertools

    import numba
    import numpy as np

    from neurofuzzy.sim.engines.jit import load

    K = load("kernels")

    @numba.njit
    def fire(x, cen, slo, wid, is_sig, d, L, normalize, tmin, prod_sums, mu, g, stage, dv):
        K.firing(x, cen, slo, wid, is_sig, d, L, L ** d, normalize, tmin, prod_sums, dv[K.D_NORM_EPS], mu, g, stage, dv)

    dv = np.zeros(K.N_DBLS)
    dv[K.D_ONE], dv[K.D_NORM_EPS] = 1.0, 1e-300
    rng = np.random.default_rng(d * 10 + L)
    x, cen = rng.standard_normal(d), np.tile(np.linspace(-1.0, 1.0, L), (d, 1))
    slo, wid = np.full((d, L), 3.0), np.full((d, L), 0.7)
    is_sig = np.zeros((d, L), np.uint8)
    is_sig[:, 0] = is_sig[:, -1] = 1
    z = x[:, None] - cen
    labels = np.where(is_sig == 1, 1 / (1 + np.exp(-slo * z)), np.exp(-(z / wid) ** 2))
    for tmin, prod_sums, normalize in ((0, 1, 1), (0, 0, 1), (1, 0, 1), (0, 0, 0), (1, 0, 0)):
        tnorm = np.min if tmin else np.prod
        expect = np.array([tnorm(labels[np.arange(d), ix]) for ix in itertools.product(range(L), repeat=d)])
        if normalize:
            expect = expect / expect.sum()
        mu, g, stage = np.zeros((d, L)), np.full(L ** d, np.nan), np.zeros((2, L ** (d - 1)))
        fire(x, cen, slo, wid, is_sig, d, L, normalize, tmin, prod_sums, mu, g, stage, dv)
        np.testing.assert_allclose(g, expect, rtol=1e-12, atol=0)


def test_robots_go_to_a_second_thread_only_when_a_segment_has_the_work_for_it():
    """One thread per robot at most, and one per ``MIN_ROBOT_STEPS_PER_THREAD`` robot-steps of a
    segment; never more than torch's thread count."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba has one thread here")
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        per = numba_engine.MIN_ROBOT_STEPS_PER_THREAD
        assert numba_engine._threads(1, 4096) == 1
        assert numba_engine._threads(16, 4096) == 2
        assert numba_engine._threads(16, (2 * per) // 16) == 2
        assert numba_engine._threads(16, (2 * per) // 16 - 1) == 1
        torch.set_num_threads(1)
        assert numba_engine._threads(4096, 4096) == 1
    finally:
        torch.set_num_threads(threads)
