"""The MuJoCo engine: :func:`neurofuzzy.simulate` with the plant stepped by MuJoCo.

The plant is :class:`~neurofuzzy.plants.mujoco.MujocoArm` (the robot as an MJCF model, its
disturbance as a generalized force); the controllers run through
:class:`~neurofuzzy.sim.control_step.ControlStep`, the path a controller on hardware takes.
Everything else is :func:`neurofuzzy.simulate`'s: the same arguments (checked by
:func:`~neurofuzzy.sim.simulation.make_problem`), the same zero-order hold, divergence freezing,
events and :class:`~neurofuzzy.sim.engines.base.SimulationResult`, so the metrics of
:mod:`neurofuzzy.sim.metrics` score it unchanged. One ``MjData`` per batch element, and one
batched ``ControlStep`` per controller (one per member of a ``ControllerBank``).

Shape symbols: ``B`` robots (one ``MjData`` each), ``n`` joints, ``T`` recorded samples.
"""
from __future__ import annotations

from typing import Iterable

import numpy as np
import torch

from ...control.baselines import ControllerBank
from ...errors import ConfigError, ShapeError
from ...plants.mujoco import MUJOCO_INTEGRATORS, MujocoArm
from ..control_step import ControlStep
from ..simulation import make_problem
from .base import RECORD, Divergence, SimulationResult, fire_due
from .numba_engine import DIAGNOSTICS

__all__ = ["simulate_mujoco", "MUJOCO_INTEGRATORS"]


def _members(controller) -> list[tuple[slice, object]]:
    if type(controller) is ControllerBank:
        return list(zip(controller.slices, controller.members))
    return [(slice(None), controller)]


@torch.no_grad()
def simulate_mujoco(robot, controller, trajectory, q0: torch.Tensor, qd0: torch.Tensor, *, t_end: float,
                    dt: float = 1e-3, control_period: float = 1e-3, t0: float = 0.0, integrator: str = "RK4",
                    adapt: bool = True, record_every: int = 1, q_limit: float = 1e2, qd_limit: float = 1e3,
                    events: Iterable = (), frozen: torch.Tensor | None = None) -> SimulationResult:
    """:func:`neurofuzzy.simulate` on the MuJoCo model of ``robot``.

    Every control period (control step ``k`` at ``t_k = t0 + k · control_period``): the
    reference at ``t_k``, the torque and one update of each controller's state from
    :class:`~neurofuzzy.sim.control_step.ControlStep` (one per controller, or per member of a
    ``ControllerBank``, over its rows), then ``control_period / dt`` MuJoCo steps with the torque
    held, then the divergence check (a non-finite state: MuJoCo's automatic reset is off, ``|q| > q_limit``,
    ``|q̇| > qd_limit`` or a NaN torque freeze the element at its last good state with
    ``u = 0``, its controller row no longer updated).

    Args: as :func:`neurofuzzy.simulate`, except
        integrator: MuJoCo's, one of :data:`MUJOCO_INTEGRATORS`, at timestep ``dt``.
        controller: what ``ControlStep`` takes (batch ``(B,)``, or ``(1,)``/unbatched for
            ``B = 1``), or a ``ControllerBank`` of them; the trajectory's reference must be
            shared by all elements (shape ``(n,)``).
        events: ``(time, fn)``; ``fn(robot)`` changes the robot, whose parameters are then
            written into the MuJoCo models.

    Shape: ``q0, qd0: (B, n)`` -> ``SimulationResult`` with ``T = ceil(n_steps / record_every)``,
    fields in ``q0``'s dtype; ``diagnostics`` (``in_dead_zone``, ``projecting``, ``s_norm``,
    ``theta_norm``: ``(T, B)``, zero in the rows of non-adaptive controllers) when an adaptive
    controller adapts.
    """
    # make_problem checks the arguments and the divergence entry state; its integrator is unused here
    p = make_problem(robot, controller, trajectory, q0, qd0, t_end=t_end, dt=dt, control_period=control_period,
                     t0=t0, integrator="rk4", adapt=adapt, record_every=record_every, q_limit=q_limit,
                     qd_limit=qd_limit, events=events, frozen=frozen)
    if p.device.type != "cpu":
        raise ConfigError(f"the MuJoCo plant runs on the CPU; q0 is on {p.device}")
    B, n, T, cp = p.B, p.n, p.T, p.control_period
    steps = []
    for s, c in _members(controller):
        step = ControlStep(c, control_period=cp, adapt=adapt)
        rows = range(B)[s]
        if step.B != len(rows):
            raise ShapeError(f"{type(c).__name__} drives {len(rows)} robots but has batch {step.B}; "
                             f"give it batch_shape ({len(rows)},)")
        if step.n != n:
            raise ShapeError(f"{type(c).__name__} has {step.n} joints, the robot {n}")
        steps.append((s, step))
    times = torch.tensor(list(_accumulate(p.t0, cp, p.n_steps)), dtype=torch.float64)  # as the engines add cp
    ref = trajectory(times.to(p.dtype)) if p.n_steps else None
    if ref is not None and tuple(ref.q.shape) != (p.n_steps, n):
        raise ShapeError(f"the reference must be shared by all robots (shape (n,) at each time), "
                         f"got {tuple(ref.q.shape[1:])}")
    plant = MujocoArm(robot, B, dt=p.dt, integrator=integrator)
    q, qd = p.q0.to(torch.float64).numpy().copy(), p.qd0.to(torch.float64).numpy().copy()  # (B, n)
    plant.set_state(np.nan_to_num(q), np.nan_to_num(qd), p.t0)  # rows frozen on entry never step
    frozen, reason, step_of = p.frozen.numpy().copy(), p.reason.clone(), p.step_of.clone()
    rec = {key: torch.empty(T, B, n, dtype=p.dtype) for key in RECORD}
    adaptive = adapt and any(st.call.ints["kind"] == 0 for _, st in steps)
    diag = torch.zeros(T, len(DIAGNOSTICS), B, dtype=p.dtype) if adaptive else None
    u = torch.zeros(B, n, dtype=p.dtype)
    q1, qd1 = q.copy(), qd.copy()  # the state at the end of the period
    qt, qdt = torch.from_numpy(q), torch.from_numpy(qd)  # views of the state at the start
    all_rows = np.arange(B)
    t_rec, t_py = [], p.t0
    for k in range(p.n_steps):
        if fire_due(p.pending, t_py, cp, robot):
            plant.sync_parameters()
        qk, qdk = qt.to(p.dtype), qdt.to(p.dtype)
        active = torch.from_numpy(~frozen)
        all_active = not frozen.any()
        if not all_active:  # a frozen row may hold a non-finite state, which ControlStep refuses
            qk, qdk = torch.where(active[:, None], qk, 0.0), torch.where(active[:, None], qdk, 0.0)
        rq, rqd, rqdd = ref.q[k], ref.qd[k], ref.qdd[k]
        for s, st in steps:
            u[s] = st(qk[s], qdk[s], rq, rqd, rqdd, active=None if all_active else active[s])
        un = u.to(torch.float64).numpy()
        bad_u = ~np.isfinite(un).all(-1) & ~frozen
        go = ~(frozen | bad_u)
        if not go.all():
            u[torch.from_numpy(~go)] = 0.0
        if k % p.record_every == 0:
            r = k // p.record_every
            t_rec.append(t_py)
            rec["q"][r], rec["qd"][r], rec["u"][r] = qt, qdt, u
            rec["q_ref"][r], rec["qd_ref"][r] = rq, rqd
            torch.sub(rec["q"][r], rq, out=rec["e"][r])
            torch.sub(rec["qd"][r], rqd, out=rec["ed"][r])
            if diag is not None:
                for s, st in steps:
                    for j, v in enumerate(st.diagnostics.values()):
                        diag[r, j, s] = v
        everyone = go.all()
        rows = all_rows if everyone else np.flatnonzero(go)
        np.copyto(q1, q)
        np.copyto(qd1, qd)
        plant.advance(un, t_py, p.n_sub, rows, q1, qd1)
        # NaN fails both comparisons, so this is also the finiteness check
        if everyone and np.abs(q1).max() <= p.q_limit and np.abs(qd1).max() <= p.qd_limit:
            q, q1, qd, qd1 = q1, q, qd1, qd  # swap buffers
            qt, qdt = torch.from_numpy(q), torch.from_numpy(qd)
        else:
            new = np.where(~(np.isfinite(q1).all(-1) & np.isfinite(qd1).all(-1)), int(Divergence.NONFINITE_STATE),
                           np.where((np.abs(q1) > p.q_limit).any(-1) | (np.abs(qd1) > p.qd_limit).any(-1),
                                    int(Divergence.STATE_LIMIT), int(Divergence.NONE)))
            new = np.where(bad_u, int(Divergence.NONFINITE_TORQUE), new)
            new[frozen] = int(Divergence.NONE)
            newly = new > 0
            idx = np.flatnonzero(newly)
            reason[idx], step_of[idx] = torch.from_numpy(new[idx]), k
            frozen |= newly
            plant.set_state(q, qd, t_py + cp, rows=idx)  # held at the last good state
            keep = ~frozen
            q[keep], qd[keep] = q1[keep], qd1[keep]  # qt, qdt are views of q, qd
        t_py += cp
    diagnostics = {}
    if diag is not None and T > 0:
        diagnostics = {"in_dead_zone": diag[:, 0] != 0, "projecting": diag[:, 1] != 0, "s_norm": diag[:, 2],
                       "theta_norm": diag[:, 3]}
    return SimulationResult(
        t=torch.tensor(t_rec, dtype=torch.float64).reshape(T), **rec, diverged=torch.from_numpy(frozen),
        diverged_step=step_of, diverged_reason=reason, q_final=qt.to(p.dtype).clone(),
        qd_final=qdt.to(p.dtype).clone(), t_final=t_py, n_steps=p.n_steps, control_period=cp, dt=p.dt,
        diagnostics=diagnostics)


def _accumulate(t0: float, cp: float, n: int):
    t = t0
    for _ in range(n):
        yield t
        t += cp
