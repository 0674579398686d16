"""The MuJoCo engine: :func:`neurofuzzy.simulate` with the plant stepped by MuJoCo.

The plant is :class:`~neurofuzzy.plants.mujoco.MujocoArm` (the robot as an MJCF model, its
disturbance as a generalized force); the controllers run through
:class:`~neurofuzzy.sim.control_step.ControlStep`, the path a controller on hardware takes.
Everything else is :func:`neurofuzzy.simulate`'s: the same arguments (checked by
:func:`~neurofuzzy.sim.simulation.make_problem`), the same zero-order hold, divergence freezing,
events and :class:`~neurofuzzy.sim.engines.base.SimulationResult`, so the metrics of
:mod:`neurofuzzy.sim.metrics` score it unchanged. One ``MjData`` per batch element, and one
batched ``ControlStep`` per controller (one per member of a ``ControllerBank``). The loop over
the control periods and the divergence freeze are :mod:`.base`'s (:class:`~.base.ControlPeriods`,
:func:`~.base.divergence_reason`, :func:`~.base.freeze`), as for the eager and fused engines.

Why this is a function and not an entry of ``ENGINES``: an :class:`~.base.Engine` runs a
:class:`~.base.Problem` and gives the eager engine's results up to rounding, and the registry's
users rely on both (``engine="auto"``, and the engine tests that hold every registered engine
to eager at 1e-12). Here ``integrator`` names one of MuJoCo's integrators
(:data:`MUJOCO_INTEGRATORS`: its ``"Euler"`` is semi-implicit, ``"implicit"`` has no counterpart),
which a ``Problem`` has no field for; and MuJoCo's plant is its own algorithm, with the
disturbance applied as a generalized force, so it agrees with the analytic plant to ~1e-9
(RK4, no disturbance), not to rounding; its controllers are only those ``ControlStep`` runs,
with one reference for all robots.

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
from .base import RECORD, ControlPeriods, Problem, SimulationResult, divergence_reason, finish, freeze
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
    steps = _control_steps(controller, p)
    times = torch.tensor(list(_accumulate(p.t0, p.control_period, p.n_steps)), dtype=torch.float64)  # as the clock
    ref = trajectory(times.to(p.dtype)) if p.n_steps else None
    if ref is not None and tuple(ref.q.shape) != (p.n_steps, p.n):
        raise ShapeError(f"the reference must be shared by all robots (shape (n,) at each time), "
                         f"got {tuple(ref.q.shape[1:])}")
    run = _MujocoRun(p, MujocoArm(robot, p.B, dt=p.dt, integrator=integrator), steps)
    periods = ControlPeriods(p, on_event=run.plant.sync_parameters)
    for k, t, r in periods:
        run.period(k, t, r, ref.q[k], ref.qd[k], ref.qdd[k])
    return run.result(periods)


def _control_steps(controller, p: Problem) -> list[tuple[slice, ControlStep]]:
    """One batched ``ControlStep`` per controller (per member of a ``ControllerBank``) with its rows."""
    steps = []
    for s, c in _members(controller):
        step = ControlStep(c, control_period=p.control_period, adapt=p.adapt)
        rows = range(p.B)[s]
        if step.B != len(rows):
            raise ShapeError(f"{type(c).__name__} drives {len(rows)} robots but has batch {step.B}; "
                             f"give it batch_shape ({len(rows)},)")
        if step.n != p.n:
            raise ShapeError(f"{type(c).__name__} has {step.n} joints, the robot {p.n}")
        steps.append((s, step))
    return steps


class _MujocoRun:
    """The state of one :func:`simulate_mujoco` call: the ``(B, n)`` float64 state buffers the
    MuJoCo models are read into, the divergence bookkeeping, the records."""

    def __init__(self, p: Problem, plant: MujocoArm, steps: list):
        B, n, T = p.B, p.n, p.T
        self.p, self.plant, self.steps = p, plant, steps
        self.q, self.qd = p.q0.to(torch.float64).numpy().copy(), p.qd0.to(torch.float64).numpy().copy()  # (B, n)
        plant.set_state(np.nan_to_num(self.q), np.nan_to_num(self.qd), p.t0)  # rows frozen on entry never step
        self.frozen, self.reason, self.step_of = p.frozen.clone(), p.reason.clone(), p.step_of.clone()
        self.rec = {key: torch.empty(T, B, n, dtype=p.dtype) for key in RECORD}
        adaptive = p.adapt and any(st.call.ints["kind"] == 0 for _, st in steps)
        self.diag = torch.zeros(T, len(DIAGNOSTICS), B, dtype=p.dtype) if adaptive else None
        self.u = torch.zeros(B, n, dtype=p.dtype)
        self.q1, self.qd1 = self.q.copy(), self.qd.copy()  # the state at the end of the period
        self.qt, self.qdt = torch.from_numpy(self.q), torch.from_numpy(self.qd)  # views of the state at the start
        self.all_rows = np.arange(B)

    def period(self, k: int, t: float, r: int | None, rq, rqd, rqdd) -> None:
        """Control step ``k`` at ``t``: the torques, record row ``r``, the plant, the freeze."""
        p, u, frozen = self.p, self.u, self.frozen.numpy()
        qk, qdk = self.qt.to(p.dtype), self.qdt.to(p.dtype)
        active = ~self.frozen
        all_active = not frozen.any()
        if not all_active:  # a frozen row may hold a non-finite state, which ControlStep refuses
            qk, qdk = torch.where(active[:, None], qk, 0.0), torch.where(active[:, None], qdk, 0.0)
        for s, st in self.steps:
            u[s] = st(qk[s], qdk[s], rq, rqd, rqdd, active=None if all_active else active[s])
        un = u.to(torch.float64).numpy()
        bad_u = ~np.isfinite(un).all(-1) & ~frozen
        go = ~(frozen | bad_u)
        if not go.all():
            u[torch.from_numpy(~go)] = 0.0
        if r is not None:
            self._record(r, rq, rqd)
        everyone = go.all()
        np.copyto(self.q1, self.q)
        np.copyto(self.qd1, self.qd)
        self.plant.advance(un, t, p.n_sub, self.all_rows if everyone else np.flatnonzero(go), self.q1, self.qd1)
        # nobody can have diverged: NaN fails both comparisons, so this is also the finiteness check
        if everyone and np.abs(self.q1).max() <= p.q_limit and np.abs(self.qd1).max() <= p.qd_limit:
            self.q, self.q1, self.qd, self.qd1 = self.q1, self.q, self.qd1, self.qd  # swap buffers
            self.qt, self.qdt = torch.from_numpy(self.q), torch.from_numpy(self.qd)
            return
        new = divergence_reason(torch.from_numpy(self.q1), torch.from_numpy(self.qd1), torch.from_numpy(bad_u),
                                self.frozen, q_limit=p.q_limit, qd_limit=p.qd_limit)
        self.frozen, self.reason, self.step_of = freeze(new, k, self.frozen, self.reason, self.step_of)
        self.plant.set_state(self.q, self.qd, t + p.control_period, rows=np.flatnonzero((new > 0).numpy()))  # held
        keep = ~self.frozen.numpy()
        self.q[keep], self.qd[keep] = self.q1[keep], self.qd1[keep]  # qt, qdt are views of q, qd

    def _record(self, r: int, rq, rqd) -> None:
        rec = self.rec
        rec["q"][r], rec["qd"][r], rec["u"][r] = self.qt, self.qdt, self.u
        rec["q_ref"][r], rec["qd_ref"][r] = rq, rqd
        torch.sub(rec["q"][r], rq, out=rec["e"][r])
        torch.sub(rec["qd"][r], rqd, out=rec["ed"][r])
        if self.diag is not None:
            for s, st in self.steps:
                for j, v in enumerate(st.diagnostics.values()):
                    self.diag[r, j, s] = v

    def result(self, periods: ControlPeriods) -> SimulationResult:
        diagnostics, d = {}, self.diag
        if d is not None and self.p.T > 0:
            diagnostics = {"in_dead_zone": d[:, 0] != 0, "projecting": d[:, 1] != 0, "s_norm": d[:, 2],
                           "theta_norm": d[:, 3]}
        return finish(self.p, self.rec, periods.times, self.qt.to(self.p.dtype).clone(), self.qdt.to(self.p.dtype).clone(),
                      self.frozen, self.reason, self.step_of, periods.t, diagnostics)


def _accumulate(t0: float, cp: float, n: int):
    t = t0
    for _ in range(n):
        yield t
        t += cp
