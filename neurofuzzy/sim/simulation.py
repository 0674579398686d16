"""Batched fixed-step closed-loop simulation of eq. (1) under a digital controller.

The loop runs ``B`` independent robots (one controller element each) in lock step:
every ``control_period`` it evaluates the reference, asks the controller for a torque,
lets the controller adapt (Sec. 4, at the control rate), then integrates the plant over
``control_period / dt`` substeps with the torque held (zero-order hold).

Controller protocol
-------------------
A controller is an ``nn.Module`` or any callable with

- ``controller(t, q, qd, ref) -> u``: ``t`` a 0-dim tensor (dtype of ``q``),
  ``q, qd: (B, n)``, ``ref`` a ``Reference`` of ``(B, n)`` tensors; ``u: (B, n)``.
  A controller that cannot produce a torque for element ``b`` (e.g. a singular gain
  ``D`` of eq. 12) returns NaN in row ``b``; the loop then freezes that element with
  reason ``NONFINITE_TORQUE`` instead of raising.
- optionally ``adapt_(t, q, qd, ref, u, dt, active) -> dict[str, Tensor (B,)] | None``:
  an in-place, no-grad parameter update over one control period ``dt``; ``active: (B,)``
  bool marks the elements that may adapt (frozen ones must be left unchanged). The
  returned per-element diagnostics (e.g. ``V``, ``in_deadzone``) are recorded as
  ``(T, B)`` buffers in ``SimulationResult.diagnostics``; those named in
  ``period_stats.STATS_ONLY`` (the per-joint ones, and the rows a bank's law ran for) feed
  only the per-period statistics.

Per-period statistics
---------------------
With ``stats_period=P`` the loop also accumulates, from every control step (whatever
``record_every``), per element and period ``floor(t / P)``: ``Σ e²``, ``max |e|``, ``Σ u²``
and peak ``|u|`` per joint, the step count, and the adaptation law's dead-zone,
projection and rescale counts and ``max |θ_i|`` (``SimulationResult.stats``, a
:class:`~neurofuzzy.sim.period_stats.PeriodStats`). They are sums and maxima over absolute
periods, so chunks of a run (``resume_kwargs``) combine with ``PeriodStats.combine`` into
what one call gives. Memory is ``O(B · P · n)``, independent of the step count.

Measurement and actuators
-------------------------
``measurement=`` (:class:`~neurofuzzy.sim.measurement.Measurement`: noise on ``q`` and ``q̇``,
encoder quantisation, a delay of ``k`` control periods) changes what the controller and its
adaptation law see; the plant, the divergence checks, the record and the statistics use the
true state. ``u_max=`` clips the torque the plant receives (:mod:`neurofuzzy.sim.saturation`);
the clipped torque is recorded and given to the law.

Divergence
----------
After each control period, an element whose new state is non-finite, whose ``|q|``
exceeds ``q_limit`` or ``|q̇|`` exceeds ``qd_limit``, or whose torque was non-finite,
is frozen: its state is held at the last good value, its torque is zero, it is not
adapted any more. ``diverged_reason`` codes are ``Divergence`` values. The other
elements go on unaffected (every operation is per element).

Shape symbols: ``B`` batch of independent robots, ``n`` joints, ``T`` recorded samples.
"""
from __future__ import annotations

import math
from typing import Callable, Iterable

import torch

from .._checks import check_floating, check_trailing
from ..errors import ConfigError, ShapeError
from .engines import ENGINE_NAMES, Problem, select
from .engines.base import Divergence, SimulationResult, check_record
from .engines.eager import StepOutput, control_step
from .integrators import INTEGRATORS
from .measurement import Measurement
from .period_stats import PeriodStats, check_period
from .saturation import check_u_max

__all__ = ["simulate", "make_problem", "engine_for", "SimulationResult", "Divergence", "StepOutput", "control_step",
           "ENGINE_NAMES", "PeriodStats"]


def _check_setup(robot, q0, qd0, dt, control_period, t0, t_end, integrator, record_every):
    n = robot.n
    if q0.dim() != 2:
        raise ShapeError(f"q0 must have shape (B, n) = (B, {n}), got {tuple(q0.shape)}")
    for name, x in (("q0", q0), ("qd0", qd0)):  # non-finite rows are frozen per robot in simulate, not refused
        check_trailing(name, x, (n,), "(B, n)")
        check_floating(name, x)
    if qd0.shape != q0.shape:
        raise ShapeError(f"qd0 must have the shape of q0 {tuple(q0.shape)}, got {tuple(qd0.shape)}")
    batch_shape = tuple(getattr(robot, "batch_shape", ()))
    if batch_shape not in ((), (q0.shape[0],)):
        raise ShapeError(f"robot batch_shape {batch_shape} must be () or (B,) = ({q0.shape[0]},)")
    buf = next(iter(robot.buffers()), None) if isinstance(robot, torch.nn.Module) else None
    if buf is not None and (buf.dtype != q0.dtype or buf.device != q0.device):
        raise ConfigError(
            f"robot is {buf.dtype} on {buf.device} but q0 is {q0.dtype} on {q0.device}; "
            f"use robot.to(q0) first"
        )
    if integrator not in INTEGRATORS:
        raise ConfigError(f"unknown integrator {integrator!r}; choose one of {sorted(INTEGRATORS)}")
    for name, v in (("dt", dt), ("control_period", control_period)):
        if _real(v) is None or not _real(v) > 0:
            raise ConfigError(f"{name} must be a finite positive number of seconds, got {v!r}")
    for name, v in (("t0", t0), ("t_end", t_end)):
        if _real(v) is None:
            raise ConfigError(f"{name} must be a finite number of seconds, got {v!r}")
    t0, t_end = float(t0), float(t_end)
    n_sub = round(control_period / dt)
    if n_sub < 1 or abs(n_sub * dt - control_period) > 1e-9 * control_period:
        raise ConfigError(
            f"control_period ({control_period}) must be an integer multiple of dt ({dt})"
        )
    if isinstance(record_every, bool) or not isinstance(record_every, int) or record_every < 1:
        raise ConfigError(f"record_every must be a positive int, got {record_every!r}")
    n_steps = math.floor((t_end - t0) / control_period + 1e-9)
    if n_steps < 0:
        raise ConfigError(f"t_end ({t_end}) must not be before t0 ({t0})")
    return n_sub, n_steps


def _real(v) -> float | None:
    """``float(v)`` for a finite real number (a Python or NumPy number, a one-element tensor), else ``None``."""
    if isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError, RuntimeError):
        return None
    return f if math.isfinite(f) else None


@torch.no_grad()
def simulate(robot, controller, trajectory, q0: torch.Tensor, qd0: torch.Tensor, *, t_end: float,
             dt: float = 1e-3, control_period: float = 1e-3, t0: float = 0.0, integrator: str = "rk4",
             adapt: bool = True, record_every: int = 1, q_limit: float = 1e2, qd_limit: float = 1e3,
             events: Iterable = (), progress: Callable | None = None,
             frozen: torch.Tensor | None = None, engine: str = "auto",
             stats_period: float | None = None, measurement: Measurement | None = None, u_max=None,
             delay_line: torch.Tensor | None = None, record=None) -> SimulationResult:
    """Simulate ``B`` robots of eq. (1) under ``controller`` tracking ``trajectory``.

    Control steps start at ``t_k = t0 + k · control_period`` (accumulated in float64,
    so resuming from ``t_final`` repeats the same times) for every ``t_k < t_end``.

    Args:
        robot: e.g. ``TwoLinkArm``; ``batch_shape`` ``()`` (shared) or ``(B,)``; same
            dtype/device as ``q0``.
        controller: see the module docstring (protocol).
        trajectory: callable ``t -> Reference`` of ``(n,)`` or ``(B, n)``.
        q0, qd0: initial state; their dtype (float32/float64) and device are used throughout.
        t_end, t0: end and start time (s).
        dt: plant integration step; control_period: controller rate, an integer multiple of dt.
        integrator: an ``INTEGRATORS`` key (``"euler"``, ``"semi_implicit"``, ``"rk4"``).
        adapt: call ``controller.adapt_`` if it exists.
        record_every: record every this many control steps.
        q_limit, qd_limit: divergence limits on ``|q|`` (rad) and ``|q̇|`` (rad/s).
        events: ``(time, fn)`` pairs; ``fn(robot)`` is called once, before the first
            control step with ``t_k ≥ time − control_period / 2`` (events before ``t0`` are
            taken as already applied), e.g. ``(5.0, lambda r: r.set_parameters(m2=2 * r.masses[..., 1]))``.
        progress: ``progress(step, total, info)`` called at every recorded step and at the
            end; ``info = {"t": float, "q": (B, n), "diverged": (B,)}`` (tensors, no sync).
        frozen: ``(B,)`` bool, elements frozen on entry (``resume_kwargs`` passes the
            previous ``diverged``).
        engine: a name of :data:`neurofuzzy.sim.engines.ENGINES` — ``"eager"`` (the generic
            loop: any controller and robot), ``"fused"`` / ``"compile"`` (the adaptive
            controller as one torch pass per period, uncompiled or under ``torch.compile``:
            the GPU engines), ``"numba"`` (robot-major CPU kernels for every controller and
            plant of the package; ``"native"`` is an alias of it) — or ``"auto"`` (default):
            the first of ``numba``, ``fused``, ``eager`` that supports the setup. An engine
            named explicitly that cannot run the setup raises ``ConfigError`` naming why.
            Results, divergence freezing, events, diagnostics and resume are the same
            (numba calls ``progress`` once per segment of up to 1000 control periods,
            fewer for large batches). The per-period statistics are computed by ``eager``
            and ``numba`` only; ``"auto"`` then picks numba where it can run the setup.
        stats_period: ``None`` (default), or a period in seconds (e.g.
            ``PaperTrajectory.period``): accumulate the per-period statistics of every
            control step (module docstring) into ``result.stats``.
        measurement: ``None`` (the controller sees the true state) or a
            :class:`~neurofuzzy.sim.measurement.Measurement` for these ``B`` elements (e.g.
            ``Measurement.from_seed(seed, B, q_sigma=1e-4, q_step=2 * math.pi / 4096, delay=1)``).
        u_max: ``None`` or the torque limits (N m, ``> 0``): a number, ``(n,)`` or ``(B, n)``.
        delay_line: the measurement model's delay line to continue from (``resume_kwargs``
            passes it); ``None``: a fresh one (the robot at rest at ``q0``, ``qd0`` before ``t0``).
        record: ``None`` (default: every field and the law's diagnostics) or the names to record,
            from ``RECORDABLE`` = ``("q", "qd", "q_ref", "qd_ref", "u", "e", "ed", "diagnostics")``,
            e.g. ``("q", "e")``; the others come back ``None`` (``diagnostics``: ``{}``). The numba
            engine then writes only those (less memory and time); the results are the same.

    Shape: ``q0, qd0: (B, n)`` -> ``SimulationResult`` with ``T = ceil(n_steps / record_every)``.

    Examples:
        Two robots under PD control track the paper's trajectory for 50 control steps (the generic eager loop):

        >>> robot = neurofuzzy.TwoLinkArm("paper", dtype=torch.float64)
        >>> pd = neurofuzzy.PDController(2, dtype=torch.float64)
        >>> traj = neurofuzzy.PaperTrajectory(dtype=torch.float64)
        >>> q0 = torch.zeros(2, 2, dtype=torch.float64)
        >>> res = neurofuzzy.simulate(robot, pd, traj, q0, torch.zeros_like(q0), t_end=0.05, engine="eager")
        >>> res.q.shape, res.t.shape, res.diverged.tolist()
        (torch.Size([50, 2, 2]), torch.Size([50]), [False, False])
        >>> bool(res.e[-1].abs().max() < res.e[0].abs().max())  # the error shrinks from the start
        True
    """
    problem = make_problem(robot, controller, trajectory, q0, qd0, t_end=t_end, dt=dt, control_period=control_period,
                           t0=t0, integrator=integrator, adapt=adapt, record_every=record_every, q_limit=q_limit,
                           qd_limit=qd_limit, events=events, progress=progress, frozen=frozen,
                           stats_period=stats_period, measurement=measurement, u_max=u_max, delay_line=delay_line,
                           record=record)
    return select(engine, problem).run(problem)


def make_problem(robot, controller, trajectory, q0: torch.Tensor, qd0: torch.Tensor, *, t_end: float,
                 dt: float = 1e-3, control_period: float = 1e-3, t0: float = 0.0, integrator: str = "rk4",
                 adapt: bool = True, record_every: int = 1, q_limit: float = 1e2, qd_limit: float = 1e3,
                 events: Iterable = (), progress: Callable | None = None,
                 frozen: torch.Tensor | None = None, stats_period: float | None = None,
                 measurement: Measurement | None = None, u_max=None, delay_line: torch.Tensor | None = None,
                 record=None) -> Problem:
    """The checked :class:`~neurofuzzy.sim.engines.Problem` of a ``simulate`` call (same arguments)."""
    n_sub, n_steps = _check_setup(robot, q0, qd0, dt, control_period, t0, t_end, integrator, record_every)
    stats_period = check_period(stats_period)
    record = check_record(record)
    step0 = round(float(t0) / control_period)  # the absolute index of step 0 (the noise's counter)
    measurement, delay_line = _check_measurement(measurement, delay_line, q0, qd0, step0)
    u_max = check_u_max(u_max, q0.shape[0], q0.shape[1], q0.dtype, q0.device)
    t0, t_end = float(t0), float(t_end)
    B = q0.shape[0]
    dev = q0.device
    frozen = torch.zeros(B, dtype=torch.bool, device=dev) if frozen is None else frozen.to(dev, torch.bool).clone()
    if frozen.shape != (B,):
        raise ShapeError(f"frozen must have shape (B,) = ({B},), got {tuple(frozen.shape)}")
    reason = torch.where(frozen, int(Divergence.FROZEN_ON_ENTRY), int(Divergence.NONE))  # (B,)
    step_of = torch.where(frozen, 0, -1)  # (B,) int64
    # A robot that starts at NaN/inf is isolated like one that starts past the limits: frozen at step 0.
    bad_start = ~(torch.isfinite(q0).all(-1) & torch.isfinite(qd0).all(-1)) & ~frozen  # (B,), no host sync
    reason = torch.where(bad_start, int(Divergence.NONFINITE_STATE), reason)
    step_of = torch.where(bad_start, 0, step_of)
    frozen = frozen | bad_start
    pending = sorted(((float(tm), fn) for tm, fn in events), key=lambda e: e[0])
    pending = [e for e in pending if e[0] >= t0 - control_period / 2]
    problem = Problem(robot=robot, controller=controller, trajectory=trajectory, q0=q0, qd0=qd0, t0=t0,
                      n_steps=n_steps, n_sub=n_sub, dt=float(dt), control_period=float(control_period),
                      integrator=integrator, adapt=bool(adapt), record_every=record_every, q_limit=float(q_limit),
                      qd_limit=float(qd_limit), frozen=frozen, reason=reason, step_of=step_of, pending=pending,
                      progress=progress, stats_period=stats_period, measurement=measurement, delay_line=delay_line,
                      step0=step0, u_max=u_max, record=record)
    return problem


def _check_measurement(measurement, delay_line, q0: torch.Tensor, qd0: torch.Tensor, step0: int):
    """The resolved model and its initial delay line ``(B, max(k, 1), 2, n)`` (CPU, dtype of ``q0``)."""
    B, n = q0.shape
    if measurement is None:
        if delay_line is not None:
            raise ConfigError("delay_line is the state of a measurement model's delay; pass measurement= too")
        return None, None
    if not isinstance(measurement, Measurement):
        raise ConfigError(f"measurement must be a neurofuzzy.sim.measurement.Measurement, got {type(measurement).__name__}")
    m = measurement.resolved(B, n)
    if delay_line is None:
        return m, m.initial_delay_line(q0, qd0, step0)
    want = (B, max(m.delay, 1), 2, n)
    if m.delay == 0 or not isinstance(delay_line, torch.Tensor) or tuple(delay_line.shape) != want \
            or delay_line.dtype != q0.dtype:
        got = f"{delay_line.dtype} {tuple(delay_line.shape)}" if isinstance(delay_line, torch.Tensor) else \
            type(delay_line).__name__
        raise ShapeError(f"delay_line must be a {q0.dtype} tensor of shape (B, delay, 2, n) = {want} for a delay of "
                         f"{m.delay} control periods, got {got}")
    return m, delay_line.detach().cpu().clone().contiguous()


def engine_for(robot, controller, trajectory, q0: torch.Tensor, qd0: torch.Tensor, *, engine: str = "auto",
               **options):
    """The engine ``simulate(robot, controller, trajectory, q0, qd0, engine=engine, **options)`` would run
    (``ConfigError`` where the named engine cannot)."""
    options.setdefault("t_end", 0.0)
    options.pop("progress", None)
    return select(engine, make_problem(robot, controller, trajectory, q0, qd0, **options))
