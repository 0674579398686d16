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
  ``(T, B)`` buffers in ``SimulationResult.diagnostics``.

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
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Callable, Iterable

import torch

from ._checks import check_floating, check_trailing
from .errors import ConfigError, ShapeError
from .integrators import INTEGRATORS
from .trajectories import Reference


class Divergence(IntEnum):
    """Codes of ``SimulationResult.diverged_reason``."""

    NONE = 0
    NONFINITE_STATE = 1
    STATE_LIMIT = 2
    NONFINITE_TORQUE = 3
    FROZEN_ON_ENTRY = 4


@dataclass
class SimulationResult:
    """Recorded run. Row ``r`` is control step ``r * record_every``: the state at the
    start of that control period, its reference and the torque held over it.

    Shape:
        t: ``(T,)`` float64; q, qd, q_ref, qd_ref, u, e, ed: ``(T, B, n)``
        (``e = q − q_ref``, ``ed = q̇ − q̇_ref``); diagnostics: ``{name: (T, B)}``;
        diverged: ``(B,)`` bool; diverged_step: ``(B,)`` int64, the control step of this
        call at which the element froze (0 for ``FROZEN_ON_ENTRY``, −1 if never);
        diverged_reason: ``(B,)`` int64 ``Divergence`` codes;
        q_final, qd_final: ``(B, n)`` state at ``t_final``.

    The native engine stores its records robot-major and returns ``(T, B, ...)`` views of
    them (not contiguous); ``.contiguous()`` gives a time-major copy.
    """

    t: torch.Tensor
    q: torch.Tensor
    qd: torch.Tensor
    q_ref: torch.Tensor
    qd_ref: torch.Tensor
    u: torch.Tensor
    e: torch.Tensor
    ed: torch.Tensor
    diverged: torch.Tensor
    diverged_step: torch.Tensor
    diverged_reason: torch.Tensor
    q_final: torch.Tensor
    qd_final: torch.Tensor
    t_final: float
    n_steps: int
    control_period: float
    dt: float
    diagnostics: dict[str, torch.Tensor] = field(default_factory=dict)

    def resume_kwargs(self) -> dict:
        """Keyword arguments that continue this run: ``simulate(..., **res.resume_kwargs())``."""
        return dict(q0=self.q_final, qd0=self.qd_final, t0=self.t_final, frozen=self.diverged)


@dataclass
class StepOutput:
    """One control period's result (``control_step``). Shape: ``q, qd, u: (B, n)``,
    ``ref`` of ``(B, n)``, ``reason: (B,)`` int64 (new divergences only)."""

    q: torch.Tensor
    qd: torch.Tensor
    u: torch.Tensor
    ref: Reference
    diagnostics: dict | None
    reason: torch.Tensor


def _reference(trajectory, t: torch.Tensor, q: torch.Tensor) -> Reference:
    """The trajectory at ``t`` as views of shape ``q.shape`` in ``q``'s dtype."""
    ref = trajectory(t)
    return Reference(*(x.to(q.dtype).expand_as(q) for x in ref))


def control_step(robot, controller, trajectory, step_fn: Callable, t: torch.Tensor,
                 q: torch.Tensor, qd: torch.Tensor, frozen: torch.Tensor, offsets: torch.Tensor, *,
                 dt: float, control_period: float, adapt: bool, q_limit: float,
                 qd_limit: float) -> StepOutput:
    """Reference, torque, adaptation and ``len(offsets)`` plant substeps (torque held),
    then the divergence check. No host syncs, no Python branching on tensor values.

    Shape: ``t: ()`` float64; ``q, qd: (B, n)``; ``frozen: (B,)`` bool;
    ``offsets: (S,)`` float64 substep time offsets ``j · dt``.
    """
    tt = t.to(q.dtype)
    ref = _reference(trajectory, tt, q)
    u = controller(tt, q, qd, ref)
    bad_u = ~torch.isfinite(u).all(-1) & ~frozen  # (B,)
    active = ~(frozen | bad_u)
    u = torch.where(active[:, None], u, 0.0)
    adapt_fn = getattr(controller, "adapt_", None) if adapt else None
    diagnostics = adapt_fn(tt, q, qd, ref, u, control_period, active) if adapt_fn is not None else None
    q1, qd1 = q, qd
    for j in range(offsets.shape[0]):
        q1, qd1 = step_fn(robot.forward_dynamics, (t + offsets[j]).to(q.dtype), q1, qd1, u, dt)
    bad_x = ~(torch.isfinite(q1).all(-1) & torch.isfinite(qd1).all(-1))
    over = (q1.abs() > q_limit).any(-1) | (qd1.abs() > qd_limit).any(-1)
    reason = torch.where(bad_x, int(Divergence.NONFINITE_STATE),
                         torch.where(over, int(Divergence.STATE_LIMIT), int(Divergence.NONE)))
    reason = torch.where(bad_u, int(Divergence.NONFINITE_TORQUE), reason)
    reason = torch.where(frozen, int(Divergence.NONE), reason)
    hold = (frozen | (reason > 0))[:, None]  # (B, 1)
    return StepOutput(torch.where(hold, q, q1), torch.where(hold, qd, qd1), u, ref, diagnostics, reason)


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
             frozen: torch.Tensor | None = None, engine: str = "auto") -> SimulationResult:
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
        engine: ``"eager"`` — the generic ``control_step`` (any controller and robot);
            ``"fused"`` — :mod:`neurofuzzy.fused`, one fused pass per control period for an
            ``AdaptiveFuzzyController`` on a ``PlanarArm``/``TwoLinkArm`` (``ConfigError``
            naming what is unsupported otherwise); ``"compile"`` — the fused step under
            ``torch.compile``; ``"native"`` — :mod:`neurofuzzy.native`, a C kernel that runs
            each robot through a segment of control periods with its parameters in cache
            (CPU, two-link arm; falls back to fused with a warning when no C compiler is
            found); ``"auto"`` (default) — native when supported, else fused, else eager.
            Results, divergence freezing, events, diagnostics and resume are the same
            (native calls ``progress`` once per segment of up to 1000 control periods,
            fewer for large batches).

    Shape: ``q0, qd0: (B, n)`` -> ``SimulationResult`` with ``T = ceil(n_steps / record_every)``.
    """
    n_sub, n_steps = _check_setup(robot, q0, qd0, dt, control_period, t0, t_end, integrator, record_every)
    t0, t_end = float(t0), float(t_end)
    step_fn = INTEGRATORS[integrator]
    B, n = q0.shape
    dev, dtype = q0.device, q0.dtype
    T = -(-n_steps // record_every)
    rec = {k: torch.empty(T, B, n, dtype=dtype, device=dev) for k in ("q", "qd", "q_ref", "qd_ref", "u", "e", "ed")}
    rec_t = torch.empty(T, dtype=torch.float64, device=dev)
    diagnostics: dict[str, torch.Tensor] = {}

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

    if engine not in ENGINES:
        raise ConfigError(f"unknown engine {engine!r}; choose one of {list(ENGINES)}")
    if engine in ("native", "auto"):
        from . import native

        why = native.unsupported_reason(robot, controller, trajectory, adapt=adapt, B=B, dtype=dtype, device=dev)
        if why is not None and engine == "native":
            raise ConfigError(f"engine='native' does not support this setup: {why}")
        if why is None:
            try:
                loop = native.NativeLoop(robot, controller, trajectory, integrator=integrator, dt=dt,
                                         control_period=control_period, n_sub=n_sub, adapt=adapt, q_limit=q_limit,
                                         qd_limit=qd_limit, B=B, dtype=dtype, device=dev)
            except native.NativeUnavailable as err:
                native.warn_fallback(err)
            else:
                return native.simulate_native(loop, q0, qd0, t0, n_steps, record_every, T, frozen, reason,
                                              step_of, pending, progress)
    if engine != "eager":
        from . import fused

        why = fused.unsupported_reason(robot, controller, adapt=adapt, B=B)
        if why is not None and engine != "auto":
            raise ConfigError(f"engine={engine!r} does not support this setup: {why}")
        if why is None:
            loop = fused.FusedLoop(robot, controller, trajectory, integrator=integrator, dt=dt,
                                   control_period=control_period, n_sub=n_sub, adapt=adapt, q_limit=q_limit,
                                   qd_limit=qd_limit, B=B, dtype=dtype, device=dev, compile=engine == "compile")
            return _simulate_fused(loop, q0, qd0, t0, n_steps, record_every, T, frozen, reason, step_of,
                                   pending, progress)

    offsets = torch.arange(n_sub, dtype=torch.float64, device=dev) * dt  # (S,)
    t = torch.tensor(t0, dtype=torch.float64, device=dev)
    t_py = t0
    q, qd = q0.clone(), qd0.clone()
    for k in range(n_steps):
        _fire_due(pending, t_py, control_period, robot)
        out = control_step(robot, controller, trajectory, step_fn, t, q, qd, frozen, offsets, dt=dt,
                           control_period=control_period, adapt=adapt, q_limit=q_limit, qd_limit=qd_limit)
        if k % record_every == 0:
            r = k // record_every
            rec_t[r] = t
            for key, x in (("q", q), ("qd", qd), ("q_ref", out.ref.q), ("qd_ref", out.ref.qd), ("u", out.u)):
                rec[key][r] = x
            torch.sub(q, out.ref.q, out=rec["e"][r])
            torch.sub(qd, out.ref.qd, out=rec["ed"][r])
            for key, v in (out.diagnostics or {}).items():
                if key not in diagnostics:
                    diagnostics[key] = torch.zeros(T, B, dtype=v.dtype, device=dev)
                diagnostics[key][r] = v
            if progress is not None:
                progress(k, n_steps, {"t": t_py, "q": q, "diverged": frozen})
        newly = out.reason > 0
        reason = torch.where(newly, out.reason, reason)
        step_of = torch.where(newly, k, step_of)
        frozen = frozen | newly
        q, qd = out.q, out.qd
        t.add_(control_period)
        t_py += control_period
    if progress is not None:
        progress(n_steps, n_steps, {"t": t_py, "q": q, "diverged": frozen})
    return SimulationResult(
        t=rec_t, **rec, diverged=frozen, diverged_step=step_of, diverged_reason=reason,
        q_final=q, qd_final=qd, t_final=t_py, n_steps=n_steps, control_period=control_period,
        dt=dt, diagnostics=diagnostics,
    )


ENGINES = ("auto", "eager", "fused", "compile", "native")


def _fire_due(pending: list, t_py: float, control_period: float, robot) -> bool:
    """Call (and drop) the events due at the control step starting at ``t_py``, i.e. those
    with ``time ≤ t_py + control_period / 2``; ``True`` if any fired."""
    fired = False
    while pending and pending[0][0] <= t_py + control_period / 2:
        pending.pop(0)[1](robot)
        fired = True
    return fired


def _simulate_fused(loop, q0, qd0, t0, n_steps, record_every, T, frozen, reason, step_of, pending, progress):
    """The ``simulate`` loop on :class:`neurofuzzy.fused.FusedLoop`: same timing, events,
    freezing, diagnostics and resume as the eager loop. A recorded step costs one row
    copy into a preallocated ``(T, B, 5n [+ 4])`` buffer; the fields are split at the end."""
    B, n = q0.shape
    dev, dtype = q0.device, q0.dtype
    cp = loop.cp
    packed = torch.empty(T, B, loop.row_width, dtype=dtype, device=dev)
    times = []
    t = torch.tensor(t0, dtype=torch.float64, device=dev)
    k_t = torch.zeros((), dtype=torch.int64, device=dev)
    t_py = t0
    q, qd = q0.clone(), qd0.clone()
    for k in range(n_steps):
        if _fire_due(pending, t_py, cp, loop.robot):
            loop.refresh_robot()
        t_next, k_t, q1, qd1, frozen1, reason, step_of, row = loop.step(t, k_t, q, qd, frozen, reason, step_of)
        if k % record_every == 0:
            packed[k // record_every].copy_(row)
            times.append(t_py)  # float64 accumulation, identical to ``t.add_``
            if progress is not None:
                progress(k, n_steps, {"t": t_py, "q": q, "diverged": frozen})
        t, q, qd, frozen = t_next, q1, qd1, frozen1
        t_py += cp
    if progress is not None:
        progress(n_steps, n_steps, {"t": t_py, "q": q, "diverged": frozen})
    return _result_from_packed(loop, packed, times, q, qd, frozen, reason, step_of, t_py, n_steps, T)


def _result_from_packed(loop, packed, times, q, qd, frozen, reason, step_of, t_py, n_steps, T) -> SimulationResult:
    """Split the packed ``(T, B, 5n [+ 4])`` record rows of the fused/native engines into fields."""
    n, dev = q.shape[1], q.device
    fields = packed.split(n, -1)[:5]
    rec = {key: x.contiguous() for key, x in zip(("q", "qd", "q_ref", "qd_ref", "u"), fields)}
    rec["e"] = torch.sub(rec["q"], rec["q_ref"])
    rec["ed"] = torch.sub(rec["qd"], rec["qd_ref"])
    diagnostics = {}
    if loop.adapt and T > 0:
        d = packed[..., 5 * n:]
        diagnostics = {"in_dead_zone": d[..., 0] != 0, "projecting": d[..., 1] != 0,
                       "s_norm": d[..., 2].contiguous(), "theta_norm": d[..., 3].contiguous()}
    return SimulationResult(
        t=torch.tensor(times, dtype=torch.float64, device=dev).reshape(T), **rec, diverged=frozen,
        diverged_step=step_of, diverged_reason=reason, q_final=q, qd_final=qd, t_final=t_py, n_steps=n_steps,
        control_period=loop.cp, dt=loop.dt, diagnostics=diagnostics,
    )
