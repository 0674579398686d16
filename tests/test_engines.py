"""Every engine of the registry against the eager reference and the NumPy references.

Tests that take the ``fast_engine`` fixture (``tests/conftest.py``) run for every registered
engine but ``eager``; ``tests/test_numba.py`` has the numba engine's own tests (baselines,
chains, invariances).

No timed tests. The compile engine is slow to compile (tens of seconds) and runs in the
shared tests only with ``NEUROFUZZY_TEST_COMPILE=1``; ``test_compiled_step_matches_fused``
checks it once in float64 always.
"""
import copy
import os

import numpy as np
import pytest
import torch

from neurofuzzy import AdaptiveFuzzyController, PaperTrajectory, SinusoidTrajectory, TwoLinkArm, make_robot, simulate
from neurofuzzy.errors import ConfigError
from neurofuzzy.testing import numpy_plant
from neurofuzzy.testing.numpy_controller import NumpyFuzzyController
from neurofuzzy.sim.simulation import Divergence

F64 = torch.float64
Q0 = (-1.5, -1.2)
FIELDS = ("q", "qd", "q_ref", "qd_ref", "u", "e", "ed")
COMPILE = os.environ.get("NEUROFUZZY_TEST_COMPILE") == "1"


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make_controller(B, dtype=F64, seed=0, **kw):
    kw.setdefault("validate", False)
    c = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=dtype, **kw)
    c.initialize_least_squares_(TwoLinkArm.paper_nominal("paper", dtype=dtype), PaperTrajectory(dtype=dtype),
                                period=8.0, generator=torch.Generator().manual_seed(seed))
    c.randomize_consequents_(generator=torch.Generator().manual_seed(seed + 1))
    return c


def initial_state(B, dtype=F64, spread=0.0):
    q0 = torch.tensor([Q0] * B, dtype=dtype) + spread * torch.arange(B, dtype=dtype)[:, None]
    return q0, torch.zeros_like(q0)


def both(B, t_end, robot=None, spread=0.0, engines=("eager", "fused"), sim_kw=None, **ctrl_kw):
    """Run the same setup on several engines from identical copies; returns [(result, controller)]."""
    c = make_controller(B, **ctrl_kw)
    robot = robot if robot is not None else TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(B, spread=spread)
    out = []
    for eng in engines:
        ce, re = copy.deepcopy(c), copy.deepcopy(robot)
        out.append((simulate(re, ce, PaperTrajectory(dtype=F64), q0, qd0, t_end=t_end, engine=eng,
                             **(sim_kw or {})), ce))
    return out


def assert_runs_close(a, b, atol=1e-12, u_rtol=1e-11):
    (ra, ca), (rb, cb) = a, b
    for f in FIELDS:
        x, y = getattr(ra, f), getattr(rb, f)
        tol = u_rtol * (1 + float(x.abs().max())) if f == "u" else atol
        torch.testing.assert_close(y, x, rtol=0, atol=tol, msg=f)
    assert ra.diagnostics.keys() == rb.diagnostics.keys()
    for k, v in ra.diagnostics.items():
        if v.dtype == torch.bool:
            assert torch.equal(v, rb.diagnostics[k]), k
        else:
            torch.testing.assert_close(rb.diagnostics[k], v, rtol=1e-12, atol=atol, msg=k)
    th_a, th_b = ca.theta, cb.theta
    torch.testing.assert_close(th_b, th_a, rtol=0, atol=1e-12 * (1 + float(th_a.abs().max())))
    for f in ("diverged", "diverged_step", "diverged_reason"):
        assert torch.equal(getattr(ra, f), getattr(rb, f)), f
    assert ra.t_final == rb.t_final and torch.equal(ra.t, rb.t)


@pytest.mark.parametrize("B, symmetric, t_end", [(2, True, 1.0), (4, False, 0.4)])  # B = n, B = K (= 2 + n)
def test_engine_matches_eager_over_1000_steps_with_dead_zone_and_projection(B, symmetric, t_end, fast_engine):
    eager, fused = both(B, t_end, spread=0.01, d0=0.05, radius=470.0 if symmetric else 466.0, symmetric=symmetric,
                        engines=("eager", fast_engine))
    assert eager[0].n_steps == round(1000 * t_end)
    d = eager[0].diagnostics
    assert d["projecting"].any() and d["in_dead_zone"].any() and not d["in_dead_zone"].all()
    assert_runs_close(eager, fused)


def test_engine_matches_numpy_reference_controller_and_plant(fast_engine):
    (res, c), = both(2, 1.0, engines=(fast_engine,), d0=0.05, radius=470.0, symmetric=True)
    c0 = make_controller(2, d0=0.05, radius=470.0, symmetric=True)
    theta0 = c0.theta
    assert res.diagnostics["projecting"].any() and res.diagnostics["in_dead_zone"].any()
    dyn = numpy_plant.make_dynamics(
        lambda q, qd: numpy_plant.two_link_terms(q, qd, TwoLinkArm.true_parameters(), "paper"),
        numpy_plant.paper_disturbance)
    for b in range(2):
        ref = NumpyFuzzyController(
            theta0[b, :, 0].numpy(), theta0[b, :, 1].numpy(), theta0[b, :, 2:].numpy(),
            c0.defuzzification.bias[b].numpy(), c0.P.reshape(-1, 2, 2, 2)[0].numpy(),
            c0.r_inv.reshape(-1, 2, 4)[0].numpy(), (100.0, 65.0), d0=c0.d0, radius=c0.radius,
            eps_star=c0.eps_star, symmetric=True)

        def control(t, q, qd, qr, qdr, qddr):
            u = ref.torque(q, qd, qr, qdr, qddr)[0]
            ref.adapt(q, qd, qr, qdr, qddr, u, 1e-3)
            return u

        _, qs, _, us, _, _ = numpy_plant.simulate_numpy(dyn, control, numpy_plant.paper_reference, list(Q0),
                                                        [0.0, 0.0], t_end=1.0)
        np.testing.assert_allclose(res.u[:, b].numpy(), us, rtol=0, atol=1e-9 * (1 + np.abs(us).max()))
        np.testing.assert_allclose(res.q[:, b].numpy(), qs, rtol=0, atol=1e-9)
        np.testing.assert_allclose(c.theta[b, :, 0].numpy(), ref.theta_c, rtol=0, atol=1e-9)
        np.testing.assert_allclose(c.theta[b, :, 2:].numpy(), ref.omega, rtol=0, atol=1e-9)


def test_singular_gain_and_state_limit_freeze_identically_across_engines(fast_engine):
    """Element 1 gets the singular D = C (NaN torque → NONFINITE_TORQUE); a tight q_limit freezes others later."""
    def poison(c):
        with torch.no_grad():
            c.defuzzification.omega[1] = 0.0
            c.defuzzification.bias[1] = 1.0  # D = C = all ones: exactly singular
    runs = []
    for eng in ("eager", fast_engine):
        c = make_controller(3, d0=0.05, radius=470.0)
        poison(c)
        q0, qd0 = initial_state(3, spread=-0.1)
        res = simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), q0, qd0,
                       t_end=0.3, q_limit=1.65, qd_limit=3.0, engine=eng)
        runs.append((res, c))
    res = runs[0][0]
    assert res.diverged_reason[1] == Divergence.NONFINITE_TORQUE and res.diverged_step[1] == 0
    assert (res.diverged_reason == Divergence.STATE_LIMIT).any()
    assert (res.u[1:, 1] == 0).all()
    assert_runs_close(*runs)
    # resume: frozen on entry, state held, parameters of frozen elements untouched
    more = []
    for (r, c), eng in zip(runs, ("eager", fast_engine)):
        before = c.theta.clone()
        m = simulate(TwoLinkArm.paper_true("paper", dtype=F64), c, PaperTrajectory(dtype=F64), t_end=0.35,
                     engine=eng, **r.resume_kwargs())
        assert torch.equal(c.theta[r.diverged], before[r.diverged])
        more.append((m, c))
    assert (more[1][0].diverged_reason[1] == Divergence.FROZEN_ON_ENTRY)
    assert_runs_close(*more)


def test_chunked_run_with_event_equals_one_eager_run(fast_engine):
    event = [(0.05, lambda r: r.set_parameters(m2=2 * r.masses[..., 1]))]
    (one, c1), = both(2, 0.1, engines=("eager",), sim_kw={"events": event})
    c2 = make_controller(2)
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(2)
    parts, kw = [], dict(q0=q0, qd0=qd0, t0=0.0)
    for t_end in (0.03, 0.07, 0.1):
        parts.append(simulate(robot, c2, PaperTrajectory(dtype=F64), t_end=t_end, events=event, engine=fast_engine,
                              **kw))
        kw = parts[-1].resume_kwargs()
    for f in FIELDS:
        torch.testing.assert_close(torch.cat([getattr(p, f) for p in parts]), getattr(one, f), rtol=0,
                                   atol=1e-9, msg=f)
    for k in one.diagnostics:
        assert torch.cat([p.diagnostics[k] for p in parts]).shape == one.diagnostics[k].shape
    torch.testing.assert_close(c2.theta, c1.theta, rtol=1e-12, atol=1e-9)


def test_decimated_recording_and_state_dict_see_the_update(fast_engine):
    (full, _), = both(2, 0.04, engines=(fast_engine,))
    (dec, c), = both(2, 0.04, engines=(fast_engine,), sim_kw={"record_every": 3})
    assert dec.q.shape[0] == 14
    for f in FIELDS:
        assert torch.equal(getattr(dec, f), getattr(full, f)[::3]), f
    for k, v in full.diagnostics.items():
        assert torch.equal(dec.diagnostics[k], v[::3]), k
    sd = c.state_dict()
    c0 = make_controller(2)
    assert not torch.equal(sd["defuzzification.omega"], c0.defuzzification.omega)
    assert torch.equal(sd["implication.theta_c"], c.implication.theta_c)


@pytest.mark.parametrize("kw", [dict(normalize=False), dict(adapt=False), dict(integrator="euler"),
                                dict(integrator="semi_implicit", preset="physical")])
def test_engine_variants_match_eager(kw, fast_engine):
    kw = dict(kw)
    sim_kw = {k: kw.pop(k) for k in ("adapt", "integrator") if k in kw}
    robot = TwoLinkArm.paper_true(kw.pop("preset", "paper"), dtype=F64)
    a, b = both(2, 0.05, robot=robot, sim_kw=sim_kw, engines=("eager", fast_engine), **kw)
    assert_runs_close(a, b)
    if sim_kw.get("adapt") is False:
        assert a[0].diagnostics == {} == b[0].diagnostics


@pytest.mark.slow  # compiles the numba kernel variant of three joints (about 40 s from a cold cache)
def test_three_link_4096_rules_matches_eager(fast_engine):
    inf = float("inf")
    w = [[0.005, inf, 3000.0, 2000.0, 2000.0], [0.0025, inf, 2000.0, 3000.0, 2000.0],
         [0.0025, inf, 2000.0, 2000.0, 3000.0]]
    c = AdaptiveFuzzyController(3, batch_shape=(3,), dtype=F64, d0=1e-4, adaptation_weights=w, validate=False)
    c.randomize_consequents_(generator=torch.Generator().manual_seed(0))
    assert c.m == 4096
    traj = SinusoidTrajectory([[0.3], [0.3], [0.2]], [[1.5], [1.5], [1.5]], dtype=F64)
    q0 = torch.tensor([[-0.5, 0.4, 0.3]] * 3, dtype=F64)
    runs = []
    for eng in ("eager", fast_engine):
        ce = copy.deepcopy(c)
        res = simulate(make_robot("planar3", dtype=F64), ce, traj, q0, torch.zeros_like(q0), t_end=0.004,
                       engine=eng)
        runs.append((res, ce))
    assert not runs[0][0].diagnostics["in_dead_zone"].all()
    assert_runs_close(*runs)


def test_engine_selection_and_unsupported_setups():
    from tests.test_simulation import PD  # noqa: PLC0415  (plain controller following the protocol)

    robot, traj = TwoLinkArm("paper", dtype=F64), PaperTrajectory(dtype=F64)
    q0, qd0 = initial_state(2)
    with pytest.raises(ConfigError, match="AdaptiveFuzzyController"):
        simulate(robot, PD(2, 2), traj, q0, qd0, t_end=0.01, engine="fused")
    with pytest.raises(ConfigError, match="engine"):
        simulate(robot, PD(2, 2), traj, q0, qd0, t_end=0.01, engine="jit")
    auto = simulate(robot, PD(2, 2), traj, q0, qd0, t_end=0.01)  # auto falls back to eager
    assert auto.n_steps == 10
    with pytest.raises(ConfigError, match="controller must be"):
        simulate(robot, PD(2, 2), traj, q0, qd0, t_end=0.01, engine="numba")
    c = make_controller(2, on_singular="raise")
    with pytest.raises(ConfigError, match="on_singular"):
        simulate(robot, c, traj, q0, qd0, t_end=0.01, engine="fused")


@pytest.mark.parametrize("dtype", [
    F64,  # the presets' engine and dtype: always tested (~15 s of compiling)
    pytest.param(torch.float32, marks=pytest.mark.skipif(
        not COMPILE, reason="slow (torch.compile takes ~15 s); set NEUROFUZZY_TEST_COMPILE=1")),
])
def test_compiled_step_matches_fused(dtype):
    c = make_controller(2, dtype=dtype, d0=0.05, radius=470.0)
    robot = TwoLinkArm.paper_true("paper", dtype=dtype)
    q0, qd0 = initial_state(2, dtype=dtype)
    runs = []
    for eng in ("fused", "compile"):
        ce = copy.deepcopy(c)
        runs.append((simulate(robot, ce, PaperTrajectory(dtype=dtype), q0, qd0, t_end=0.1, engine=eng), ce))
    (rf, cf), (rc, cc) = runs
    tol = 1e-9 if dtype == F64 else 1e-3
    for f in FIELDS:
        x = getattr(rf, f)
        torch.testing.assert_close(getattr(rc, f), x, rtol=tol, atol=tol * (1 + float(x.abs().max())), msg=f)
    torch.testing.assert_close(cc.theta, cf.theta, rtol=tol, atol=tol * float(cf.theta.abs().max()))
    assert torch.equal(rf.diverged, rc.diverged)
