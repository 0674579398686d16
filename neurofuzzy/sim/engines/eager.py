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
    Divergence,
    Engine,
    Problem,
    SimulationResult,
    finish,
    fire_due,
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
    bad_x = ~(torch.isfinite(q1).all(-1) & torch.isfinite(qd1).all(-1))
    over = (q1.abs() > q_limit).any(-1) | (qd1.abs() > qd_limit).any(-1)
    reason = torch.where(bad_x, int(Divergence.NONFINITE_STATE),
                         torch.where(over, int(Divergence.STATE_LIMIT), int(Divergence.NONE)))
    reason = torch.where(bad_u, int(Divergence.NONFINITE_TORQUE), reason)
    reason = torch.where(frozen, int(Divergence.NONE), reason)
    hold = (frozen | (reason > 0))[:, None]  # (B, 1)
    return StepOutput(torch.where(hold, q, q1), torch.where(hold, qd, qd1), u, ref, diagnostics, reason, saturated)


class EagerEngine(Engine):
    name = "eager"
    summary = "the generic reference loop: any controller and robot, any device"

    def unsupported_reason(self, problem: Problem) -> str | None:
        return None

    def run(self, p: Problem) -> SimulationResult:
        B, n, T, dev = p.B, p.n, p.T, p.device
        rec = {k: torch.empty(T, B, n, dtype=p.dtype, device=dev) for k in RECORD}
        rec_t = torch.empty(T, dtype=torch.float64, device=dev)
        diagnostics: dict[str, torch.Tensor] = {}
        step_fn = INTEGRATORS[p.integrator]
        offsets = torch.arange(p.n_sub, dtype=torch.float64, device=dev) * p.dt  # (S,)
        t = torch.tensor(p.t0, dtype=torch.float64, device=dev)
        t_py, cp = p.t0, p.control_period
        q, qd, frozen, reason, step_of = p.q0.clone(), p.qd0.clone(), p.frozen, p.reason, p.step_of
        stats = p.new_stats()
        m = p.measurement
        if m is not None:  # the measurement model runs on the CPU (neurofuzzy.sim.engines.noise.measure_rows)
            keys, sig, line = m.keys.numpy(), m.sigma_table(), p.delay_line.clone()
            seen_np = np.empty((B, 2, n), line.numpy().dtype)
        for k in range(p.n_steps):
            fire_due(p.pending, t_py, cp, p.robot)
            seen = None
            if m is not None:
                load("noise").measure_rows(q.detach().cpu().contiguous().numpy(), qd.detach().cpu().contiguous().numpy(), keys,
                             p.step0 + k, sig, m.delay, line.numpy(), seen_np)
                seen = tuple(torch.from_numpy(seen_np[:, r].copy()).to(dev) for r in range(2))
            out = control_step(p.robot, p.controller, p.trajectory, step_fn, t, q, qd, frozen, offsets, dt=p.dt,
                               control_period=cp, adapt=p.adapt, q_limit=p.q_limit, qd_limit=p.qd_limit, seen=seen,
                               u_max=p.u_max)
            if k % p.record_every == 0:
                r = k // p.record_every
                rec_t[r] = t
                for key, x in (("q", q), ("qd", qd), ("q_ref", out.ref.q), ("qd_ref", out.ref.qd), ("u", out.u)):
                    rec[key][r] = x
                torch.sub(q, out.ref.q, out=rec["e"][r])
                torch.sub(qd, out.ref.qd, out=rec["ed"][r])
                for key, v in (out.diagnostics or {}).items():
                    if key in STATS_ONLY:
                        continue
                    if key not in diagnostics:
                        diagnostics[key] = torch.zeros(T, B, dtype=v.dtype, device=dev)
                    diagnostics[key][r] = v
                if p.progress is not None:
                    p.progress(k, p.n_steps, {"t": t_py, "q": q, "diverged": frozen})
            if stats is not None:
                col = int(period_index(t.reshape(1), p.stats_period)) - stats.first
                stats.add_step(col, ~frozen, q - out.ref.q, out.u, out.saturated, law=out.diagnostics)
            newly = out.reason > 0
            reason = torch.where(newly, out.reason, reason)
            step_of = torch.where(newly, k, step_of)
            frozen = frozen | newly
            q, qd = out.q, out.qd
            t.add_(cp)
            t_py += cp
        if p.progress is not None:
            p.progress(p.n_steps, p.n_steps, {"t": t_py, "q": q, "diverged": frozen})
        return finish(p, rec, rec_t, q, qd, frozen, reason, step_of, t_py, diagnostics, stats,
                      None if m is None else line)
