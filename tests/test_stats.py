"""Per-period step statistics (``simulate(..., stats_period=...)``, ``neurofuzzy.sim.period_stats``).

They are checked against the record of every step (``record_every=1``) of the same run, across
engines (eager, the reference, against every fast engine: numba computes them, the others
decline), across chunks (``resume_kwargs``) and shards. Tiny horizons; one compiled variant of
the numba kernels (the paper's controller with the extras compiled in) serves every test.
"""
import copy

import pytest
import torch

from neurofuzzy import ControllerBank, PaperTrajectory, PDController, TwoLinkArm, simulate
from neurofuzzy.errors import ConfigError
from neurofuzzy.sim.metrics import period_index, rms_per_period
from neurofuzzy.sim.period_stats import MAXIMA, SUMS, PeriodStats
from neurofuzzy.sim.simulation import engine_for
from neurofuzzy.sim.sweep import Sweep
from tests.test_engines import initial_state, make_controller

F64 = torch.float64
PERIOD = 0.15  # s: 150 steps of 1 ms; a 0.4 s run spans periods 0, 1, 2 (the last one partial)
STATS_ENGINES = ("eager", "numba")
# dead-zone, projection and rescale all engage within 0.4 s (see tests/test_engines.py)
CTRL = dict(d0=0.05, radius=470.0, symmetric=True)


def run(engine, t_end=0.4, B=2, c=None, robot=None, **kw):
    c = copy.deepcopy(c if c is not None else make_controller(B, **CTRL))
    robot = copy.deepcopy(robot if robot is not None else TwoLinkArm.paper_true("paper", dtype=F64))
    q0, qd0 = initial_state(B, spread=0.01)
    kw = dict(dict(q0=q0, qd0=qd0), **kw)
    res = simulate(robot, c, PaperTrajectory(dtype=F64), t_end=t_end, engine=engine, stats_period=PERIOD, **kw)
    return res, c


def assert_stats_close(a: PeriodStats, b: PeriodStats, rtol=1e-12):
    assert (a.period, a.first) == (b.period, b.first)
    for name in SUMS + MAXIMA:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        if x.dtype == torch.int64:
            assert torch.equal(x, y), name
        else:
            torch.testing.assert_close(y, x, rtol=rtol, atol=1e-300, msg=name)


def from_record(res) -> dict:
    """The statistics recomputed from a ``record_every=1`` run's record and diagnostics."""
    cols = period_index(res.t, PERIOD) - res.stats.first  # (T,)
    P = res.stats.steps.shape[1]
    out = {}
    for name, x in (("e", res.e), ("u", res.u)):
        x = x.to(F64)
        out[f"{name}_sq"] = torch.stack([x[cols == p].square().sum(0) for p in range(P)], 1)  # (B, P, n)
        out[f"{name}_max"] = torch.stack([x[cols == p].abs().amax(0) for p in range(P)], 1)
    d = res.diagnostics
    out["dead_zone"] = torch.stack([d["in_dead_zone"][cols == p].sum(0) for p in range(P)], 1)  # (B, P)
    out["theta_max"] = torch.stack([d["theta_norm"][cols == p].amax(0) for p in range(P)], 1)  # (B, P)
    out["any_projecting"] = torch.stack([d["projecting"][cols == p].any(0) for p in range(P)], 1)
    out["steps"] = torch.stack([(cols == p).sum().expand(res.e.shape[1]) for p in range(P)], 1)
    return out


def test_the_statistics_are_those_of_every_recorded_step(fast_engine):
    if fast_engine not in STATS_ENGINES:  # the engine declines with its reason; auto takes numba
        c, robot = make_controller(2, **CTRL), TwoLinkArm.paper_true("paper", dtype=F64)
        q0, qd0 = initial_state(2)
        with pytest.raises(ConfigError, match="stats_period"):
            engine_for(robot, c, PaperTrajectory(dtype=F64), q0, qd0, engine=fast_engine, t_end=0.1,
                       stats_period=PERIOD)
        assert engine_for(robot, c, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.1, stats_period=PERIOD).name == "numba"
        return
    (ref, _), (res, _) = run("eager"), run(fast_engine)
    for r in (ref, res):
        s, want = r.stats, from_record(r)
        assert s.first == 0 and s.steps.shape == (2, 3) and s.e_sq.shape == (2, 3, 2)
        assert torch.equal(s.steps, want["steps"]) and s.steps.sum() == 2 * r.n_steps
        torch.testing.assert_close(s.e_sq, want["e_sq"], rtol=1e-13, atol=0)
        torch.testing.assert_close(s.u_sq, want["u_sq"], rtol=1e-13, atol=0)
        assert torch.equal(s.e_max, want["e_max"]) and torch.equal(s.u_peak, want["u_max"])
        torch.testing.assert_close(s.rms_e().transpose(0, 1), rms_per_period(r.e, r.t, PERIOD), rtol=1e-13, atol=0)
        assert torch.equal(s.law_steps, s.steps) and torch.equal(s.dead_zone, want["dead_zone"])
        torch.testing.assert_close(s.theta_max.amax(-1), want["theta_max"], rtol=1e-13, atol=0)
        assert torch.equal(s.projecting.amax(-1) > 0, want["any_projecting"])
        # the run exercises what is counted: dead-zone, projection and rescale all engage
        assert 0 < s.dead_zone.sum() < s.law_steps.sum() and s.projecting.sum() > 0 and s.rescaled.sum() > 0
        assert torch.equal(s.saturated, torch.zeros_like(s.saturated))  # no torque limit
    assert_stats_close(ref.stats, res.stats)


def test_whole_run_and_last_period_helpers_agree_with_the_record():
    res, _ = run("numba", record_every=1)
    s = res.stats
    u, e = res.u.to(F64), res.e.to(F64)
    torch.testing.assert_close(s.whole_rms_u(), u.square().mean(0).sqrt(), rtol=1e-13, atol=0)
    torch.testing.assert_close(s.whole_rms_e(), e.square().mean(0).sqrt(), rtol=1e-13, atol=0)
    assert torch.equal(s.peak_u(), u.abs().amax(0)) and torch.equal(s.max_e(), e.abs().amax(0))
    last = res.t >= 2 * PERIOD - 1e-9  # the last (partial) period: [0.3, 0.4)
    torch.testing.assert_close(s.last_rms_e(), e[last].square().mean(0).sqrt(), rtol=1e-13, atol=0)
    torch.testing.assert_close(s.last_rms_u(), u[last].square().mean(0).sqrt(), rtol=1e-13, atol=0)
    frac = s.dead_zone_fraction()
    assert frac.shape == (2, 3) and bool(((frac >= 0) & (frac <= 1)).all())


def test_decimated_recording_does_not_change_the_statistics():
    (full, _), (sparse, _) = run("numba", record_every=1), run("numba", record_every=10**6)
    assert sparse.e.shape[0] == 1  # only step 0 is recorded
    assert_stats_close(full.stats, sparse.stats, rtol=0)


def test_chunked_runs_with_t0_combine_into_one_run_and_frozen_elements_count_nothing():
    frozen = torch.tensor([False, True])
    one, c_one = run("numba", frozen=frozen)
    first, c = run("numba", t_end=0.17, frozen=frozen)  # the boundary falls inside period 1
    second, c_chunks = run("numba", t_end=0.4, c=c, **first.resume_kwargs())
    assert (first.stats.first, first.stats.steps.shape[1]) == (0, 2)
    assert (second.stats.first, second.stats.steps.shape[1]) == (1, 2)  # absolute periods 1 and 2
    assert_stats_close(one.stats, first.stats.combine(second.stats), rtol=1e-13)
    assert torch.equal(c_one.theta, c_chunks.theta)
    assert one.stats.steps[1].sum() == 0 and one.stats.u_peak[1].max() == 0  # frozen on entry: no step counted


def test_shards_of_a_sweep_give_the_statistics_of_one_call():
    c, robot = make_controller(3, **CTRL), TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(3, spread=0.01)
    whole = simulate(robot, copy.deepcopy(c), PaperTrajectory(dtype=F64), q0, qd0, t_end=0.2, stats_period=PERIOD,
                     engine="numba")
    sharded = Sweep(shard_size=2).simulate(robot, copy.deepcopy(c), PaperTrajectory(dtype=F64), q0, qd0, t_end=0.2,
                                           stats_period=PERIOD, engine="numba")
    assert_stats_close(whole.stats, sharded.stats, rtol=0)


def test_a_bad_period_is_refused_with_what_is_allowed():
    c, robot = make_controller(1), TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(1)
    for bad in (0.0, -1.0, float("nan"), float("inf"), True, "8"):
        with pytest.raises(ConfigError, match="stats_period must be None or a finite positive number"):
            simulate(robot, c, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.01, stats_period=bad, engine="eager")


def test_combine_merges_the_shared_period_and_keeps_the_others():
    a = PeriodStats.zeros(1.0, 3, 1, 2, 1)
    b = PeriodStats.zeros(1.0, 4, 1, 2, 1)
    a.steps[:] = torch.tensor([[2, 3]])
    b.steps[:] = torch.tensor([[5, 7]])
    a.u_peak[:] = torch.tensor([[[1.0], [4.0]]])
    b.u_peak[:] = torch.tensor([[[2.0], [9.0]]])
    ab = a.combine(b)
    assert ab.first == 3 and ab.periods.tolist() == [3, 4, 5]
    assert ab.steps.tolist() == [[2, 8, 7]] and ab.u_peak[0, :, 0].tolist() == [1.0, 4.0, 9.0]
    with pytest.raises(ValueError, match="same period"):
        a.combine(PeriodStats.zeros(2.0, 4, 1, 2, 1))


def test_a_bank_with_an_adaptive_member_has_the_laws_diagnostics_and_statistics_on_its_rows_only():
    """``ControllerBank(fuzzy, PD)`` on the eager reference and on numba: the fuzzy rows carry the
    law's diagnostics and law statistics, those of the fuzzy controller run alone; the PD rows,
    where no law runs, carry zeros and count no law step (as the numba kernel writes them)."""
    B = 2
    robot = TwoLinkArm.paper_true("paper", dtype=F64)
    q0, qd0 = initial_state(2 * B, spread=0.01)  # its first B rows are run()'s initial state
    runs = {}
    for eng in STATS_ENGINES:
        bank = ControllerBank({"fuzzy": make_controller(B, **CTRL), "pd": PDController(2, batch_shape=(B,), dtype=F64)},
                              [B, B])
        runs[eng] = simulate(copy.deepcopy(robot), bank, PaperTrajectory(dtype=F64), q0, qd0, t_end=0.4, engine=eng,
                             stats_period=PERIOD)
    alone, _ = run("eager", B=B)
    assert alone.stats.law_steps.sum() > 0 and alone.diagnostics["projecting"].any()  # the law ran and projected
    for eng, res in runs.items():
        d = res.diagnostics
        assert sorted(d) == sorted(alone.diagnostics), eng
        for key, v in alone.diagnostics.items():
            if v.dtype == torch.bool:
                assert torch.equal(d[key][:, :B], v), (eng, key)
                assert not d[key][:, B:].any(), (eng, key)
            else:
                torch.testing.assert_close(d[key][:, :B], v, rtol=1e-12, atol=1e-12, msg=f"{eng} {key}")
                assert torch.equal(d[key][:, B:], torch.zeros_like(d[key][:, B:])), (eng, key)
        s = res.stats
        assert torch.equal(s.law_steps[:B], alone.stats.law_steps) and not s.law_steps[B:].any(), eng
        assert torch.equal(s.dead_zone[:B], alone.stats.dead_zone) and not s.dead_zone[B:].any(), eng
        assert torch.equal(s.projecting[:B], alone.stats.projecting) and not s.projecting[B:].any(), eng
        assert not s.theta_max[B:].any() and bool((s.theta_max[:B] > 0).all()), eng
        torch.testing.assert_close(s.theta_max[:B], alone.stats.theta_max, rtol=1e-12, atol=0, msg=eng)
    assert_stats_close(runs["eager"].stats, runs["numba"].stats)
