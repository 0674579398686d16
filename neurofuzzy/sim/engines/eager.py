"""The reference engine: the generic loop over control periods, for any controller that
follows the protocol of :mod:`neurofuzzy.sim.simulation` and any robot with a
``forward_dynamics``. Every other engine is tested against this one.

Shape symbols: ``B`` robots, ``n`` joints, ``S`` plant substeps per control period.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from ..integrators import INTEGRATORS
from ..metrics import period_index
from ..period_stats import STATS_ONLY
from ..saturation import saturate
from ..trajectories import Reference
from .base import (
    RECORD,
    ControlPeriods,
    Engine,
    Problem,
    SimulationResult,
    divergence_reason,
    finish,
    freeze,
    hold,
    reference_like,
)
from .jit import load

__all__ = ["EagerEngine", "StepOutput", "control_step"]


@dataclass
class StepOutput:
    """One control period's result (``control_step``). Shape: ``q, qd, u: (B, n)`` (``u`` the
    applied torque), ``ref`` of ``(B, n)``, ``reason: (B,)`` int64 (new divergences only),
    ``saturated: (B, n)`` bool (``None`` without ``u_max``)."""

    q: torch.Tensor
    qd: torch.Tensor
    u: torch.Tensor
    ref: Reference
    diagnostics: dict | None
    reason: torch.Tensor
    saturated: torch.Tensor | None = None


def control_step(robot, controller, trajectory, step_fn: Callable, t: torch.Tensor,
                 q: torch.Tensor, qd: torch.Tensor, frozen: torch.Tensor, offsets: torch.Tensor, *,
                 dt: float, control_period: float, adapt: bool, q_limit: float,
                 qd_limit: float, seen: tuple | None = None, u_max: torch.Tensor | None = None) -> StepOutput:
    """Reference, torque, adaptation and ``len(offsets)`` plant substeps (torque held),
    then the divergence check. No host syncs, no Python branching on tensor values.

    ``seen``: the measured ``(q, q̇)`` the controller and its law see (``None``: the true
    state); ``u_max``: the torque limits of the plant (``neurofuzzy.sim.saturation``).

    Shape: ``t: ()`` float64; ``q, qd: (B, n)``; ``frozen: (B,)`` bool;
    ``offsets: (S,)`` float64 substep time offsets ``j · dt``; ``seen``: two ``(B, n)``;
    ``u_max: (1 | B, n)``.
    """
    tt = t.to(q.dtype)
    ref = reference_like(trajectory, tt, q)
    qs, qds = (q, qd) if seen is None else seen
    u = controller(tt, qs, qds, ref)
    bad_u = ~torch.isfinite(u).all(-1) & ~frozen  # (B,)
    active = ~(frozen | bad_u)
    u = torch.where(active[:, None], u, 0.0)
    saturated = None
    if u_max is not None:
        u, saturated = saturate(u, u_max)
    adapt_fn = getattr(controller, "adapt_", None) if adapt else None
    diagnostics = adapt_fn(tt, qs, qds, ref, u, control_period, active) if adapt_fn is not None else None
    q1, qd1 = q, qd
    for j in range(offsets.shape[0]):
        q1, qd1 = step_fn(robot.forward_dynamics, (t + offsets[j]).to(q.dtype), q1, qd1, u, dt)
    reason = divergence_reason(q1, qd1, bad_u, frozen, q_limit=q_limit, qd_limit=qd_limit)
    q1, qd1 = hold(frozen | (reason > 0), q, qd, q1, qd1)
    return StepOutput(q1, qd1, u, ref, diagnostics, reason, saturated)


class EagerEngine(Engine):
    name = "eager"
    summary = "the generic reference loop: any controller and robot, any device"

    def unsupported_reason(self, problem: Problem) -> str | None:
        return None

    def run(self, p: Problem) -> SimulationResult:
        B, n, T, dev = p.B, p.n, p.T, p.device
        rec = {k: torch.empty(T, B, n, dtype=p.dtype, device=dev) for k in RECORD}
        diagnostics: dict[str, torch.Tensor] = {}
        step_fn = INTEGRATORS[p.integrator]
        offsets = torch.arange(p.n_sub, dtype=torch.float64, device=dev) * p.dt  # (S,)
        t = torch.tensor(p.t0, dtype=torch.float64, device=dev)
        q, qd, frozen, reason, step_of = p.q0.clone(), p.qd0.clone(), p.frozen, p.reason, p.step_of
        stats = p.new_stats()
        m = p.measurement
        if m is not None:  # the measurement model runs on the CPU (neurofuzzy.sim.engines.noise.measure_rows)
            keys, sig, line = m.keys.numpy(), m.sigma_table(), p.delay_line.clone()
            seen_np = np.empty((B, 2, n), line.numpy().dtype)
        periods = ControlPeriods(p, state=lambda t_py: {"t": t_py, "q": q, "diverged": frozen})
        for k, _, r in periods:
            seen = None
            if m is not None:
                load("noise").measure_rows(q.detach().cpu().contiguous().numpy(), qd.detach().cpu().contiguous().numpy(), keys,
                             p.step0 + k, sig, m.delay, line.numpy(), seen_np)
                seen = tuple(torch.from_numpy(seen_np[:, i].copy()).to(dev) for i in range(2))
            out = control_step(p.robot, p.controller, p.trajectory, step_fn, t, q, qd, frozen, offsets, dt=p.dt,
                               control_period=p.control_period, adapt=p.adapt, q_limit=p.q_limit,
                               qd_limit=p.qd_limit, seen=seen, u_max=p.u_max)
            if r is not None:
                _record(rec, diagnostics, r, q, qd, out)
            if stats is not None:
                col = int(period_index(t.reshape(1), p.stats_period)) - stats.first
                stats.add_step(col, ~frozen, q - out.ref.q, out.u, out.saturated, law=out.diagnostics)
            frozen, reason, step_of = freeze(out.reason, k, frozen, reason, step_of)
            q, qd = out.q, out.qd
            t.add_(p.control_period)
        return finish(p, rec, periods.times, q, qd, frozen, reason, step_of, periods.t, diagnostics, stats,
                      None if m is None else line)


def _record(rec: dict, diagnostics: dict, r: int, q: torch.Tensor, qd: torch.Tensor, out: StepOutput) -> None:
    """Write record row ``r``: the state at the start of the step, its reference, the torque and
    the law's diagnostics (all but the statistics-only ones, ``(T, B)`` buffers made on first sight)."""
    for key, x in (("q", q), ("qd", qd), ("q_ref", out.ref.q), ("qd_ref", out.ref.qd), ("u", out.u)):
        rec[key][r] = x
    torch.sub(q, out.ref.q, out=rec["e"][r])
    torch.sub(qd, out.ref.qd, out=rec["ed"][r])
    for key, v in (out.diagnostics or {}).items():
        if key in STATS_ONLY:
            continue
        if key not in diagnostics:
            diagnostics[key] = torch.zeros(rec["q"].shape[:2], dtype=v.dtype, device=rec["q"].device)
        diagnostics[key][r] = v
