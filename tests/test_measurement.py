"""The measurement model (noise, quantisation, delay) and torque saturation of ``simulate``.

What the controller sees is observed through a spy controller on the eager engine (the generic
loop); the numba engine is held to eager at 1e-12 in float64 with every part on at once. Tiny
horizons; the numba runs reuse the compiled variant of ``tests/test_stats.py``.
"""
import copy
import math

import numpy as np
import pytest
import torch
from torch import nn

from neurofuzzy import PaperTrajectory, PDController, TwoLinkArm, simulate
from neurofuzzy.errors import ConfigError, ShapeError
from neurofuzzy.sim.engines.jit import load
from neurofuzzy.sim.measurement import Measurement
from neurofuzzy.sim.simulation import engine_for
from neurofuzzy.sim.sweep import Sweep
from tests.test_engines import assert_runs_close, initial_state, make_controller
from tests.test_stats import CTRL, PERIOD, assert_stats_close

F64 = torch.float64
MEASURE_ENGINES = ("eager", "numba")
LIMITS = (800.0, 500.0)  # N m: the paper's controller asks for more at t ≈ 0, so both joints clip


class Spy(nn.Module):
    """A PD controller that keeps the state it was shown at every control step."""

    def __init__(self):
        super().__init__()
        self.pd = PDController(2, kp=400.0, kv=40.0, dtype=F64)
        self.seen = []

    def forward(self, t, q, qd, ref):
        self.seen.append((q.clone(), qd.clone()))
        return self.pd(t, q, qd, ref)


def spy_run(measurement, t_end=0.02, t0=0.0, **kw):
    spy = Spy()
    q0, qd0 = initial_state(2, spread=0.01)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=F64), spy, PaperTrajectory(dtype=F64), q0, qd0, t0=t0,
                   t_end=t_end, measurement=measurement, engine="eager", **kw)
    q_seen = torch.stack([s[0] for s in spy.seen])  # (T, B, n)
    qd_seen = torch.stack([s[1] for s in spy.seen])
    return res, q_seen, qd_seen


def noise(m: Measurement, step: int, channel: int) -> torch.Tensor:
    """ξ of every element at ``step`` (the generator, called from Python). Shape: ``(B,)``."""
    return torch.tensor([load("noise").standard_normal(int(k), step, channel) for k in m.keys], dtype=F64)


def adaptive_run(engine, t_end=0.2, c=None, m=None, dtype=F64, **kw):
    c = copy.deepcopy(c if c is not None else make_controller(2, dtype=dtype, **CTRL))
    q0, qd0 = initial_state(2, dtype=dtype, spread=0.01)
    kw = dict(dict(q0=q0, qd0=qd0), **kw)
    res = simulate(TwoLinkArm.paper_true("paper", dtype=dtype), c, PaperTrajectory(dtype=dtype), t_end=t_end,
                   engine=engine, stats_period=PERIOD, measurement=m, **kw)
    return res, c


def full_model(B=2):
    return Measurement.from_seed(7, B, q_sigma=[1e-3, 2e-3], qd_sigma=1e-2, q_step=1e-3, delay=2)


def test_noise_is_gaussian_with_the_given_sigma_on_top_of_the_true_state():
    m = Measurement.from_seed(11, 2, q_sigma=[1e-3, 3e-3], qd_sigma=[2e-2, 5e-2])
    res, q_seen, qd_seen = spy_run(m, t_end=1.005, t0=1.0)  # 5 steps, absolute steps 1000..1004
    sig = m.resolved(2, 2)
    for j in range(5):
        for i in range(2):
            torch.testing.assert_close(q_seen[j, :, i], res.q[j, :, i] + sig.q_sigma[i] * noise(m, 1000 + j, i),
                                       rtol=0, atol=1e-15)
            torch.testing.assert_close(qd_seen[j, :, i], res.qd[j, :, i] + sig.qd_sigma[i] * noise(m, 1000 + j, 2 + i),
                                       rtol=0, atol=1e-15)
    z = torch.tensor([load("noise").standard_normal(3, j, c) for j in range(20000) for c in range(2)])
    assert abs(float(z.mean())) < 0.03 and abs(float(z.std()) - 1) < 0.03  # 4+ standard errors


def test_zero_noise_equals_no_measurement_model_exactly():
    zero = Measurement.from_seed(5, 2)
    for engine in MEASURE_ENGINES:
        (a, ca), (b, cb) = adaptive_run(engine), adaptive_run(engine, m=zero)
        for f in ("q", "qd", "u", "e", "q_final", "qd_final"):
            assert torch.equal(getattr(a, f), getattr(b, f)), (engine, f)
        assert torch.equal(ca.theta, cb.theta)
        assert_stats_close(a.stats, b.stats, rtol=0)


def test_quantisation_rounds_the_measured_angle_to_the_encoder_step():
    step = 2 * math.pi / 4096
    res, q_seen, qd_seen = spy_run(Measurement.from_seed(0, 2, q_step=step))
    assert torch.equal(q_seen, step * torch.floor(res.q / step + 0.5))
    assert torch.equal(qd_seen, res.qd)  # velocities are not quantised
    assert 0 < float((q_seen - res.q).abs().max()) <= step / 2


@pytest.mark.parametrize("delay", [1, 3])
def test_a_delay_of_k_periods_shows_the_state_of_k_periods_earlier(delay):
    res, q_seen, qd_seen = spy_run(Measurement.from_seed(0, 2, delay=delay))
    assert torch.equal(q_seen[delay:], res.q[:-delay]) and torch.equal(qd_seen[delay:], res.qd[:-delay])
    for j in range(delay):  # before there is history: the initial state
        assert torch.equal(q_seen[j], res.q[0]) and torch.equal(qd_seen[j], res.qd[0])
    assert res.delay_line.shape == (2, delay, 2, 2)


def test_noise_delay_and_saturation_agree_between_eager_and_numba():
    m = full_model()
    a = adaptive_run("eager", m=m, u_max=torch.tensor(LIMITS, dtype=F64))
    b = adaptive_run("numba", m=m, u_max=torch.tensor(LIMITS, dtype=F64))
    assert_runs_close(a, b)
    assert_stats_close(a[0].stats, b[0].stats)
    torch.testing.assert_close(b[0].delay_line, a[0].delay_line, rtol=0, atol=1e-12)
    for res, _ in (a, b):  # the torque the plant got is the clipped one, and it was clipped
        limit = torch.tensor(LIMITS, dtype=F64)
        assert bool((res.u.abs() <= limit).all()) and torch.equal(res.stats.peak_u(), limit.expand(2, 2))
        assert bool((res.stats.saturated.sum(1) > 0).all())


def test_the_kernels_draw_the_same_noise_bits_as_the_eager_engine():
    # frozen elements hold their state, so the delay line ends with measurements of the same state
    # taken by each engine's own loop (the numba kernel; measure_rows for eager)
    m = Measurement.from_seed(3, 2, q_sigma=1e-3, qd_sigma=1e-2, q_step=1e-4, delay=3)
    frozen = torch.ones(2, dtype=torch.bool)
    (a, _), (b, _) = (adaptive_run(e, t_end=0.011, m=m, frozen=frozen) for e in MEASURE_ENGINES)
    # steps 8, 9, 10 of the held state: what a fresh delay line for a start at step 11 holds
    want = m.resolved(2, 2).initial_delay_line(a.q_final, a.qd_final, 11)
    assert a.n_steps == 11 and torch.equal(a.delay_line, want) and torch.equal(b.delay_line, want)


def test_chunks_and_shards_see_the_same_noise_as_one_call():
    m, limits = full_model(3), torch.tensor([[800.0, 500.0], [900.0, 600.0], [700.0, 400.0]], dtype=F64)
    c = make_controller(3, **CTRL)
    q0, qd0 = initial_state(3, spread=0.01)
    kw = dict(stats_period=PERIOD, measurement=m, u_max=limits, engine="numba")
    robot, traj = TwoLinkArm.paper_true("paper", dtype=F64), PaperTrajectory(dtype=F64)
    c_one = copy.deepcopy(c)
    one = simulate(copy.deepcopy(robot), c_one, traj, q0, qd0, t_end=0.2, **kw)
    c_chunks = copy.deepcopy(c)
    first = simulate(copy.deepcopy(robot), c_chunks, traj, q0, qd0, t_end=0.07, **kw)
    second = simulate(copy.deepcopy(robot), c_chunks, traj, t_end=0.2, **first.resume_kwargs(), **kw)
    assert torch.equal(one.q_final, second.q_final) and torch.equal(c_one.theta, c_chunks.theta)
    assert torch.equal(one.delay_line, second.delay_line)
    assert torch.equal(one.u[70:], second.u)
    c_sharded = copy.deepcopy(c)
    sharded = Sweep(shard_size=2).simulate(copy.deepcopy(robot), c_sharded, traj, q0, qd0, t_end=0.2, **kw)
    for f in ("u", "q", "q_final", "delay_line"):
        assert torch.equal(getattr(one, f), getattr(sharded, f)), f
    assert_stats_close(one.stats, sharded.stats, rtol=0)
    assert torch.equal(c_one.theta, c_sharded.theta)


def test_float32_runs_with_every_part_on():
    m = full_model()
    (a, _), (b, _) = (adaptive_run(e, t_end=0.05, m=m, dtype=torch.float32, u_max=LIMITS[0])
                      for e in ("eager", "numba"))
    for res in (a, b):
        assert res.u.dtype == torch.float32 and res.stats.e_sq.dtype == F64 and not bool(res.diverged.any())
        assert float(res.u.abs().max()) <= LIMITS[0]
    torch.testing.assert_close(b.q, a.q, rtol=0, atol=1e-4)
    assert torch.equal(a.stats.steps, b.stats.steps)


def test_engines_without_the_measurement_model_or_saturation_decline_it(fast_engine):
    c, robot, traj = make_controller(2, **CTRL), TwoLinkArm.paper_true("paper", dtype=F64), PaperTrajectory(dtype=F64)
    q0, qd0 = initial_state(2)
    for kw, what in ((dict(measurement=Measurement.from_seed(0, 2)), "measurement"), (dict(u_max=100.0), "u_max")):
        if fast_engine in MEASURE_ENGINES:
            assert engine_for(robot, c, traj, q0, qd0, engine=fast_engine, **kw).name == fast_engine
        else:
            with pytest.raises(ConfigError, match=f"{what}.*eager and numba engines only"):
                engine_for(robot, c, traj, q0, qd0, engine=fast_engine, **kw)
        assert engine_for(robot, c, traj, q0, qd0, **kw).name == "numba"


@pytest.mark.parametrize("kw, error, match", [
    (dict(q_sigma=-1e-3), ConfigError, "q_sigma must be finite and ≥ 0"),
    (dict(qd_sigma=float("nan")), ConfigError, "qd_sigma must be finite and ≥ 0"),
    (dict(q_step=-0.1), ConfigError, "q_step must be finite and ≥ 0"),
    (dict(q_sigma=[1e-3, 1e-3, 1e-3]), ShapeError, r"q_sigma must be a number or one per joint, shape \(n,\) = \(2,\)"),
    (dict(delay=1.5), ConfigError, "delay must be an int ≥ 0"),
    (dict(delay=-1), ConfigError, "delay must be an int ≥ 0"),
    (dict(delay=True), ConfigError, "delay must be an int ≥ 0"),
])
def test_a_bad_measurement_model_is_refused_with_what_is_allowed(kw, error, match):
    q0, qd0 = initial_state(2)
    with pytest.raises(error, match=match):
        simulate(TwoLinkArm.paper_true("paper", dtype=F64), Spy(), PaperTrajectory(dtype=F64), q0, qd0, t_end=0.01,
                 measurement=Measurement.from_seed(0, 2, **kw), engine="eager")


@pytest.mark.parametrize("kw, error, match", [
    (dict(u_max=0.0), ConfigError, "u_max must be > 0"),
    (dict(u_max=[100.0, -1.0]), ConfigError, "u_max must be > 0"),
    (dict(u_max=float("nan")), ConfigError, "u_max must be > 0"),
    (dict(u_max=[1.0, 2.0, 3.0]), ShapeError, r"u_max must be a number, \(n,\) = \(2,\) or \(B, n\)"),
    (dict(u_max=np.ones((3, 2))), ShapeError, r"u_max must be a number, \(n,\) = \(2,\) or \(B, n\) = \(2, 2\)"),
    (dict(measurement=Measurement.from_seed(0, 3)), ShapeError,
     r"keys must be an int64 tensor of shape \(B,\) = \(2,\)"),
    (dict(measurement="noise"), ConfigError, "measurement must be a neurofuzzy.sim.measurement.Measurement"),
    (dict(delay_line=torch.zeros(2, 1, 2, 2, dtype=F64)), ConfigError, "pass measurement= too"),
    (dict(measurement=Measurement.from_seed(0, 2, delay=2), delay_line=torch.zeros(2, 1, 2, 2, dtype=F64)),
     ShapeError, r"delay_line must be a torch.float64 tensor of shape \(B, delay, 2, n\) = \(2, 2, 2, 2\)"),
])
def test_bad_limits_keys_and_delay_lines_are_refused(kw, error, match):
    q0, qd0 = initial_state(2)
    with pytest.raises(error, match=match):
        simulate(TwoLinkArm.paper_true("paper", dtype=F64), Spy(), PaperTrajectory(dtype=F64), q0, qd0, t_end=0.01,
                 engine="eager", **kw)


def test_seeds_must_be_non_negative_ints():
    for seed in (-1, 1.5, True, "0"):
        with pytest.raises(ConfigError, match="seed must be an int ≥ 0"):
            Measurement.from_seed(seed, 2)
    a, b = Measurement.from_seed(100_000, 4), Measurement.from_seed(100_000, 4)
    assert torch.equal(a.keys, b.keys) and not torch.equal(a.keys, Measurement.from_seed(0, 4).keys)
