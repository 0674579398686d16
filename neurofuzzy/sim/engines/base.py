"""What every engine shares: the result container, the divergence codes, the problem an
engine is asked to run, event firing, the engine interface, and the zero-order-hold loop of
the Python engines: :class:`ControlPeriods` (the loop over control periods: events, record
rows, progress, the float64 clock) and the divergence freeze (:func:`divergence_reason`,
:func:`freeze`, :func:`hold`), which the eager, fused and MuJoCo engines run; the numba
kernels (:mod:`.kernels`) are the same loop in compiled code.

An engine runs one :func:`neurofuzzy.simulate` call. ``simulate`` checks the arguments,
builds a :class:`Problem`, asks the registry (:mod:`neurofuzzy.sim.engines`) for an engine
that supports it and calls :meth:`Engine.run`. Engines never import ``simulate``.

Shape symbols: ``B`` robots, ``n`` joints, ``T`` recorded samples.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Callable

import torch

from ...errors import ConfigError, EngineFallbackWarning
from ..metrics import period_index
from ..period_stats import PeriodStats
from ..trajectories import Reference

__all__ = ["Divergence", "SimulationResult", "Problem", "Engine", "EngineFallbackWarning", "fire_due",
           "reference_like", "RECORD", "PeriodStats", "loop_extras_reason", "ControlPeriods", "divergence_reason",
           "freeze", "hold", "RECORDABLE", "check_record"]

#: The ``(T, B, n)`` fields of :class:`SimulationResult`, in the order engines record them.
RECORD = ("q", "qd", "q_ref", "qd_ref", "u", "e", "ed")
#: What ``simulate(record=...)`` may name: the fields of :data:`RECORD` and the law's ``"diagnostics"``.
RECORDABLE = RECORD + ("diagnostics",)


def check_record(record) -> tuple[str, ...]:
    """``simulate``'s ``record`` as the tuple of :data:`RECORDABLE` names to keep, in that order:
    ``None`` → all of them; otherwise an iterable of distinct names (may be empty: only the final
    state, the divergence bookkeeping and the statistics are returned)."""
    if record is None:
        return RECORDABLE
    if isinstance(record, str):
        raise ConfigError(f"record must be a sequence of names (e.g. ('q', 'e')), not the string {record!r}; "
                          f"names: {', '.join(RECORDABLE)}")
    names = list(record)
    bad = [x for x in names if x not in RECORDABLE]
    if bad or len(set(names)) != len(names):
        why = f"unknown {bad}" if bad else f"repeated names in {names}"
        raise ConfigError(f"record: {why}; allowed: {', '.join(RECORDABLE)} (None: all)")
    return tuple(x for x in RECORDABLE if x in names)


class Divergence(IntEnum):
    """Codes of ``SimulationResult.diverged_reason``.

    Examples:
        A state limit of 0.01 rad is crossed while the arm moves towards the reference (``q_2* ≈ 0.98``):

        >>> robot = neurofuzzy.TwoLinkArm("paper", dtype=torch.float64)
        >>> pd = neurofuzzy.PDController(2, dtype=torch.float64)
        >>> q0 = torch.zeros(1, 2, dtype=torch.float64)
        >>> res = neurofuzzy.simulate(robot, pd, neurofuzzy.PaperTrajectory(dtype=torch.float64), q0,
        ...                           torch.zeros_like(q0), t_end=0.05, q_limit=0.01, engine="eager")
        >>> res.diverged.tolist(), neurofuzzy.Divergence(int(res.diverged_reason[0])).name
        ([True], 'STATE_LIMIT')
    """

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
        (``e = q − q_ref``, ``ed = q̇ − q̇_ref`` of the true state; ``u`` the torque the
        plant received, clipped to ``u_max``), each ``None`` when ``simulate``'s ``record``
        left it out; diagnostics: ``{name: (T, B)}`` (empty when left out);
        diverged: ``(B,)`` bool; diverged_step: ``(B,)`` int64, the control step of this
        call at which the element froze (0 for ``FROZEN_ON_ENTRY``, −1 if never);
        diverged_reason: ``(B,)`` int64 ``Divergence`` codes;
        q_final, qd_final: ``(B, n)`` state at ``t_final``;
        stats: a :class:`~neurofuzzy.sim.period_stats.PeriodStats` of every control step
        (``(B, P, n)`` and ``(B, P)`` arrays, ``P`` periods of ``stats_period``), or ``None``
        when ``simulate`` was called without ``stats_period``;
        delay_line: ``(B, k, 2, n)``, the last ``k`` measurements of a measurement model with
        a delay of ``k`` control periods (``None`` without one): state of the run, passed on
        by ``resume_kwargs``.

    The numba engine stores its records robot-major and returns ``(T, B, ...)`` views of
    them (not contiguous); ``.contiguous()`` gives a time-major copy.

    Examples:
        >>> robot = neurofuzzy.TwoLinkArm("paper", dtype=torch.float64)
        >>> pd = neurofuzzy.PDController(2, dtype=torch.float64)
        >>> traj = neurofuzzy.PaperTrajectory(dtype=torch.float64)
        >>> q0 = torch.zeros(1, 2, dtype=torch.float64)
        >>> res = neurofuzzy.simulate(robot, pd, traj, q0, torch.zeros_like(q0), t_end=0.02, record_every=5,
        ...                           engine="eager")
        >>> res.n_steps, res.q.shape, torch.equal(res.e, res.q - res.q_ref)
        (20, torch.Size([4, 1, 2]), True)
        >>> more = neurofuzzy.simulate(robot, pd, traj, t_end=0.04, engine="eager", **res.resume_kwargs())
        >>> round(more.t[0].item(), 6), more.n_steps
        (0.02, 20)
    """

    t: torch.Tensor
    q: torch.Tensor | None
    qd: torch.Tensor | None
    q_ref: torch.Tensor | None
    qd_ref: torch.Tensor | None
    u: torch.Tensor | None
    e: torch.Tensor | None
    ed: torch.Tensor | None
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
    stats: PeriodStats | None = None
    delay_line: torch.Tensor | None = None

    def resume_kwargs(self) -> dict:
        """Keyword arguments that continue this run: ``simulate(..., **res.resume_kwargs())``
        (the measurement model and ``u_max`` are the caller's to pass again)."""
        kw = dict(q0=self.q_final, qd0=self.qd_final, t0=self.t_final, frozen=self.diverged)
        if self.delay_line is not None:
            kw["delay_line"] = self.delay_line
        return kw


@dataclass
class Problem:
    """One ``simulate`` call, checked: what an engine runs.

    Control step ``k`` (``0 ≤ k < n_steps``) starts at ``t0 + k · control_period``
    (accumulated in float64). ``frozen, reason, step_of: (B,)`` are the entry state of the
    divergence bookkeeping; ``pending`` the ``(time, fn)`` events still due, sorted.
    ``stats_period``: the period (s) of the per-step statistics, ``None`` for none;
    ``measurement``: a resolved :class:`~neurofuzzy.sim.measurement.Measurement` or ``None``, with
    ``delay_line: (B, max(k, 1), 2, n)`` (CPU) its initial delay line and ``step0`` the absolute
    index ``round(t0 / control_period)`` of step 0; ``u_max: (1 | B, n)`` the torque limits or ``None``.
    """

    robot: object
    controller: object
    trajectory: object
    q0: torch.Tensor
    qd0: torch.Tensor
    t0: float
    n_steps: int
    n_sub: int
    dt: float
    control_period: float
    integrator: str
    adapt: bool
    record_every: int
    q_limit: float
    qd_limit: float
    frozen: torch.Tensor
    reason: torch.Tensor
    step_of: torch.Tensor
    pending: list
    progress: Callable | None
    stats_period: float | None = None
    measurement: object = None
    delay_line: torch.Tensor | None = None
    step0: int = 0
    u_max: torch.Tensor | None = None
    record: tuple = RECORDABLE

    @property
    def B(self) -> int:
        return self.q0.shape[0]

    @property
    def n(self) -> int:
        return self.q0.shape[1]

    @property
    def T(self) -> int:
        """Recorded samples: ``ceil(n_steps / record_every)``."""
        return -(-self.n_steps // self.record_every)

    def stats_columns(self) -> tuple[int, int]:
        """``(first, P)``: the absolute index of the first period the steps fall in and the
        number of periods they span (``P = 0`` without steps). Needs ``stats_period``."""
        t_last = self.t0
        for _ in range(self.n_steps - 1):  # the engines' float64 accumulation of the step times
            t_last += self.control_period
        ends = period_index(torch.tensor([self.t0, t_last], dtype=torch.float64), self.stats_period).tolist()
        return ends[0], (ends[1] - ends[0] + 1 if self.n_steps > 0 else 0)

    def new_stats(self) -> PeriodStats | None:
        """Zeroed :class:`PeriodStats` for this problem (``None`` without ``stats_period``)."""
        if self.stats_period is None:
            return None
        first, P = self.stats_columns()
        return PeriodStats.zeros(self.stats_period, first, self.B, P, self.n, device=self.device)

    @property
    def dtype(self) -> torch.dtype:
        return self.q0.dtype

    @property
    def device(self) -> torch.device:
        return self.q0.device


class Engine:
    """An interchangeable implementation of the ``simulate`` loop.

    Subclasses set ``name`` and ``summary`` and implement :meth:`unsupported_reason` (why
    this engine cannot run a problem, naming the exact obstacle, or ``None``) and
    :meth:`run`. Every engine gives the same results up to rounding, the same divergence
    freezing, events, diagnostics and resume.
    """

    name = ""
    summary = ""
    #: Each batch element is computed on its own, bit for bit whatever the batch around it
    #: (the robot-major CPU kernels), so a run may be split into shards of elements.
    element_exact = False

    def unsupported_reason(self, problem: Problem) -> str | None:
        raise NotImplementedError

    def run(self, problem: Problem) -> SimulationResult:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<engine {self.name!r}: {self.summary}>"


def loop_extras_reason(p: Problem) -> str | None:
    """Why an engine without the loop's optional parts (the per-period statistics, the
    measurement model, torque saturation) cannot run ``p``, or ``None`` when ``p`` uses none
    of them: for the engines that decline them."""
    used = [what for what, on in (("the per-period statistics (stats_period)", p.stats_period is not None),
                                  ("the measurement model (measurement)", p.measurement is not None),
                                  ("torque saturation (u_max)", p.u_max is not None)) if on]
    if used:
        return f"{' and '.join(used)} run on the eager and numba engines only"
    return None


def fire_due(pending: list, t_py: float, control_period: float, robot) -> bool:
    """Call (and drop) the events due at the control step starting at ``t_py``, i.e. those
    with ``time ≤ t_py + control_period / 2``; ``True`` if any fired."""
    fired = False
    while pending and pending[0][0] <= t_py + control_period / 2:
        pending.pop(0)[1](robot)
        fired = True
    return fired


class ControlPeriods:
    """The loop over the control periods of ``p``: ``for k, t, r in ControlPeriods(p, ...)``.

    Before step ``k`` (at ``t = t0 + k · control_period``, accumulated in float64 as a Python
    float) it fires the events due (:func:`fire_due`; then ``on_event()``), and on a recorded
    step (``k % record_every == 0``) appends ``t`` to :attr:`times` and calls ``p.progress`` with
    ``state(t)``, the state at the start of the step; ``r`` is the record row (``None`` on an
    unrecorded step). After the last step :attr:`t` is ``t_final`` and ``progress`` is called
    once more.
    """

    def __init__(self, p: Problem, *, on_event: Callable | None = None, state: Callable | None = None):
        self.p, self.on_event, self.state = p, on_event, state
        self.t = p.t0
        self.times: list[float] = []

    def __iter__(self):
        p, cp = self.p, self.p.control_period
        for k in range(p.n_steps):
            if fire_due(p.pending, self.t, cp, p.robot) and self.on_event is not None:
                self.on_event()
            r = None
            if k % p.record_every == 0:
                r = k // p.record_every
                self.times.append(self.t)
                if p.progress is not None:
                    p.progress(k, p.n_steps, self.state(self.t))
            yield k, self.t, r
            self.t += cp
        if p.progress is not None:
            p.progress(p.n_steps, p.n_steps, self.state(self.t))


def divergence_reason(q1: torch.Tensor, qd1: torch.Tensor, bad_u: torch.Tensor, frozen: torch.Tensor, *,
                      q_limit: float, qd_limit: float) -> torch.Tensor:
    """The :class:`Divergence` code of each element after a control period: ``NONFINITE_TORQUE``
    where its torque was not finite, else ``NONFINITE_STATE`` where the new state is not, else
    ``STATE_LIMIT`` where ``|q| > q_limit`` or ``|q̇| > qd_limit``; ``NONE`` for the others and for
    the elements already frozen. No host sync.

    Shape: ``q1, qd1: (B, n)``; ``bad_u, frozen: (B,)`` bool → ``(B,)`` int64.
    """
    bad_x = ~(torch.isfinite(q1).all(-1) & torch.isfinite(qd1).all(-1))
    over = (q1.abs() > q_limit).any(-1) | (qd1.abs() > qd_limit).any(-1)
    reason = torch.where(bad_x, int(Divergence.NONFINITE_STATE),
                         torch.where(over, int(Divergence.STATE_LIMIT), int(Divergence.NONE)))
    reason = torch.where(bad_u, int(Divergence.NONFINITE_TORQUE), reason)
    return torch.where(frozen, int(Divergence.NONE), reason)


def freeze(new: torch.Tensor, k, frozen: torch.Tensor, reason: torch.Tensor, step_of: torch.Tensor):
    """The divergence bookkeeping after control step ``k``: the elements with a ``new`` code
    (:func:`divergence_reason`) freeze, with that reason and step. Returns
    ``(frozen, reason, step_of)``.

    Shape: ``new, frozen, reason, step_of: (B,)``; ``k`` an int or a 0-dim int64 tensor.
    """
    newly = new > 0
    return frozen | newly, torch.where(newly, new, reason), torch.where(newly, k, step_of)


def hold(stop: torch.Tensor, q: torch.Tensor, qd: torch.Tensor, q1: torch.Tensor, qd1: torch.Tensor):
    """The state after a period: ``(q1, qd1)``, but ``(q, qd)`` (the last good state) where ``stop``.

    Shape: ``stop: (B,)`` bool; states ``(B, n)``.
    """
    h = stop[:, None]
    return torch.where(h, q, q1), torch.where(h, qd, qd1)


def reference_like(trajectory, t: torch.Tensor, q: torch.Tensor) -> Reference:
    """The trajectory at ``t`` as views of shape ``q.shape`` in ``q``'s dtype."""
    ref = trajectory(t)
    return Reference(*(x.to(q.dtype).expand_as(q) for x in ref))


def finish(problem: Problem, fields: dict, t: list[float] | torch.Tensor, q, qd, frozen, reason, step_of,
           t_final: float, diagnostics: dict, stats: PeriodStats | None = None,
           delay_line: torch.Tensor | None = None) -> SimulationResult:
    """The :class:`SimulationResult` of ``problem`` from an engine's records."""
    if not isinstance(t, torch.Tensor):
        t = torch.tensor(t, dtype=torch.float64, device=problem.device).reshape(problem.T)
    fields = {k: (fields[k] if k in problem.record else None) for k in RECORD}
    if "diagnostics" not in problem.record:
        diagnostics = {}
    return SimulationResult(
        t=t, **fields, diverged=frozen, diverged_step=step_of, diverged_reason=reason, q_final=q, qd_final=qd,
        t_final=t_final, n_steps=problem.n_steps, control_period=problem.control_period, dt=problem.dt,
        diagnostics=diagnostics, stats=stats,
        delay_line=delay_line if problem.measurement is not None and problem.measurement.delay > 0 else None)
