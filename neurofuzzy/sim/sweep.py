"""Sweeps: ``simulate`` calls split into shards of batch elements, run anywhere, merged in order.

A :class:`Job` is the arguments of one :func:`~neurofuzzy.sim.simulation.simulate` call over
``B`` elements (robots, and the variants laid side by side in one batch). A :class:`Sweep`
cuts each job into contiguous element ranges (:class:`Shard`), runs every shard as a
``simulate`` call of its own through a backend, and merges the shards' records, final
states and adapted parameters back in element order. Several jobs (seeds, scenarios,
a tuner's batch of trials) go in one :meth:`Sweep.run` call, so all their shards are in
flight together.

Backends:

* :class:`InProcess` (the default) runs the shards one after the other in this process.
  It needs nothing but torch; with one shard per job (the default), ``Sweep.run`` is
  exactly ``simulate`` on the job's own modules.
* :class:`neurofuzzy.sim.sweep_ray.RayBackend` sends each shard to a Ray worker
  (``pip install -e ".[distributed]"``); this module never imports Ray.

**Bit-identical merging.** Every random input of a run (sampled robots, ``c_u(0)``, the
least-squares samples) is drawn by the caller when it builds the job, before any split, so
a shard carries no generator of its own: its seed is the slice of the job's draws it holds,
the same numbers whatever the shard boundaries. A job is split only where ``simulate``
computes every element on its own, bit for bit whatever the batch around it: the
robot-major CPU engine, numba (:func:`element_exact`; every controller of the
package, the baseline banks included, runs on one of them on a CPU). The torch engines
(eager, fused, compile) are not: a batched matmul such as the paper disturbance's
``sin(q̇) Kᵀ`` takes a different BLAS path for another batch size and rounds differently, so
their jobs run as one shard each; ``Sweep(exact=False)`` splits them anyway (equal to
rounding, not bitwise). Shards are merged by their index, never by completion order.
Across machines the kernels are compiled per CPU (numba targets the host CPU), so
bit-identity across the nodes of a cluster needs nodes with the same CPU flags.

**What is split.** A module is split along its ``batch_shape`` (which must be ``(B,)``):
its direct parameters and buffers with leading dim ``B`` are per-element; everything else
(the membership labels of a shared rule base, a nominal model, the disturbance) is shared
and copied whole to every shard. Special cases, named here because they do not say
``batch_shape`` themselves: a :class:`~neurofuzzy.control.baselines.ControllerBank` is split by
its members' rows, each member cut at its own rows, so a shard boundary may fall anywhere
inside a member (:class:`~neurofuzzy.control.baselines.SlotineLiController`'s estimates
``a_hat (B, 6)`` and gains ``(B, 1)`` included); a batched membership family
(``MEMBERSHIPS``) has per-element parameters and shared ``(d, L)`` buffers. After a shard
ran, its per-element tensors are written back into the job's modules at its rows (the
controller adapted, a payload event changed the robot); a shared tensor that the runs
changed (a payload on an unbatched plant) is written back when every shard changed it the
same way, and is an error otherwise. The trajectory is shared and must not be batched.

**Failures.** A shard that raises, or whose worker died more often than the backend
retries, is reported by a :class:`SweepError` naming its element range; the shards that
finished are kept in ``SweepError.done`` and ``Sweep.run(jobs, done=err.done)`` runs only
the missing ones.

**Progress.** ``progress(k, total, info)`` is called on the driver: for one job ``k`` is
the control steps done averaged over its elements and ``total`` its ``n_steps`` (as
``simulate`` calls it; ``info`` has ``"t"``, ``"shards_done"`` and ``"shards"``), for
several jobs both count robot-steps over all of them. TensorBoard logging stays on the
driver, which holds the merged records.

A tuner submits each batch of trials as one ``Sweep.run(jobs)`` call: one job per trial
(or one job whose elements are the trials), each split into shards like any other.

Shape symbols: ``B`` elements of a job, ``n`` joints, ``T`` recorded samples.
"""
from __future__ import annotations

import contextlib
import contextvars
import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

import torch
from torch import nn

from ..control.baselines import ControllerBank
from ..errors import ConfigError, SweepError
from ..fuzzy.membership import MEMBERSHIPS
from .period_stats import PeriodStats
from .simulation import SimulationResult, engine_for
from .simulation import simulate as _simulate

__all__ = ["Job", "Shard", "ShardOutput", "ShardFailure", "TaskFailed", "SweepError", "InProcess", "Sweep", "split",
           "take", "run_shard", "merge", "element_exact", "using", "active", "simulate"]

_PER_STEP = ("q", "qd", "q_ref", "qd_ref", "u", "e", "ed")  # (T, B, n) records
_PER_ELEMENT = ("diverged", "diverged_step", "diverged_reason", "q_final", "qd_final")  # (B, ...)
_SAME = ("t_final", "n_steps", "control_period", "dt")  # equal in every shard


@dataclass
class Job:
    """The arguments of one ``simulate`` call: ``simulate(robot, controller, trajectory, q0, qd0, **options)``.

    ``options`` are ``simulate``'s keyword arguments except ``progress`` (``t_end``,
    ``dt``, ``control_period``, ``integrator``, ``adapt``, ``record_every``, ``events``,
    ``frozen``, ``engine``, …). Shape: ``q0, qd0: (B, n)``; ``options["frozen"]: (B,)``.
    """

    robot: nn.Module
    controller: object
    trajectory: object
    q0: torch.Tensor
    qd0: torch.Tensor
    options: dict = dataclasses.field(default_factory=dict)

    @property
    def B(self) -> int:
        return int(self.q0.shape[0])


@dataclass(frozen=True)
class Shard:
    """Elements ``[start, stop)`` of job ``job`` (of ``B`` elements), the ``index``-th shard of a sweep."""

    index: int
    job: int
    start: int
    stop: int
    B: int

    def __str__(self) -> str:
        return f"job {self.job}, elements {self.start}-{self.stop - 1} of {self.B}"


@dataclass
class ShardFailure:
    """A shard that did not finish: the error it raised (or why its worker died) and the tries."""

    shard: Shard
    error: str
    tries: int = 1

    def __str__(self) -> str:
        again = f" ({self.tries} tries)" if self.tries > 1 else ""
        return f"{self.shard}: {self.error}{again}"


def element_exact(job: Job) -> bool:
    """Whether ``simulate`` computes each element of ``job`` bit for bit as it would alone: the
    robot-major CPU engine (``Engine.element_exact``: numba)."""
    options = {k: v for k, v in job.options.items() if k not in ("events",)}
    try:
        return engine_for(job.robot, job.controller, job.trajectory, job.q0, job.qd0, **options).element_exact
    except ConfigError:
        return False


def split(B: int, *, shards: int | None = None, shard_size: int | None = None) -> list[tuple[int, int]]:
    """Contiguous ranges ``[start, stop)`` covering ``0 … B`` in order, sizes differing by at most one.

    ``shards`` asks for that many ranges (at most ``B``); ``shard_size`` for ranges of at
    most that many elements; neither gives one range.
    """
    if B < 1:
        raise ConfigError(f"a job needs at least one element, got B = {B}")
    if shards is not None and shard_size is not None:
        raise ConfigError("give shards or shard_size, not both")
    if shard_size is not None:
        if shard_size < 1:
            raise ConfigError(f"shard_size must be a positive int, got {shard_size!r}")
        shards = -(-B // shard_size)
    count = 1 if shards is None else int(shards)
    if count < 1:
        raise ConfigError(f"shards must be a positive int, got {shards!r}")
    count = min(count, B)
    base, extra = divmod(B, count)
    out, start = [], 0
    for i in range(count):
        stop = start + base + (i < extra)
        out.append((start, stop))
        start = stop
    return out


# ------------------------------------------------------------------ splitting modules by element
def _batched(module: nn.Module, B: int) -> bool:
    bs = getattr(module, "batch_shape", None)
    if not bs:
        return False
    if len(bs) != 1 or bs[0] != B:
        raise ConfigError(f"cannot split a {type(module).__name__} with batch_shape {tuple(bs)} into shards of a "
                          f"batch of {B}: only batch_shape (B,) = ({B},) or () can be split")
    return True


def _element_names(module: nn.Module, B: int) -> list[tuple[str, str]]:
    """``(kind, name)`` of the per-element tensors held directly by ``module`` (see the module docstring)."""
    out = []
    if not _batched(module, B):
        return out
    family = isinstance(module, tuple(MEMBERSHIPS.values()))
    for kind in ("_parameters", "_buffers") if not family else ("_parameters",):
        for name, t in getattr(module, kind).items():
            if t is not None and t.dim() >= 1 and t.shape[0] == B:
                out.append((kind, name))
    return out


def _walk(module: nn.Module, B: int) -> Iterator[tuple[str, nn.Module, str, str, bool]]:
    """``(path, owner, kind, name, per_element)`` for every tensor of ``module``; a bank is split by member."""
    if isinstance(module, ControllerBank):
        raise TypeError("a ControllerBank is split by its members (_bank_parts)")
    for path, owner in module.named_modules():
        per = set(_element_names(owner, B))
        for kind in ("_parameters", "_buffers"):
            for name, t in getattr(owner, kind).items():
                if t is not None:
                    yield path, owner, kind, name, (kind, name) in per


def _take_module(module, start: int, stop: int, B: int):
    """A copy of ``module`` holding elements ``[start, stop)`` (shared tensors copied whole)."""
    if isinstance(module, ControllerBank):
        members, sizes = {}, []
        for label, member, s in zip(module.labels, module.members, module.slices):
            lo, hi = max(start, s.start), min(stop, s.stop)
            if lo < hi:
                members[label] = _take_module(member, lo - s.start, hi - s.start, s.stop - s.start)
                sizes.append(hi - lo)
        return ControllerBank(members, sizes)
    if not isinstance(module, nn.Module):
        return copy.deepcopy(module)
    memo: dict = {}
    for _, owner, kind, name, per in _walk(module, B):
        if per:
            t = getattr(owner, kind)[name]
            part = t.detach()[start:stop].clone()
            memo[id(t)] = nn.Parameter(part, requires_grad=t.requires_grad) if isinstance(t, nn.Parameter) else part
    new = copy.deepcopy(module, memo)
    for old, m in zip(module.modules(), new.modules()):
        if getattr(old, "batch_shape", None) and _batched(old, B):
            m.batch_shape = torch.Size((stop - start,))
            if isinstance(getattr(m, "_shape", None), tuple):  # a batched membership family
                m._shape = (stop - start, *m._shape[1:])
    return new


def _pairs(full, part, start: int, stop: int, B: int) -> Iterator[tuple[str, torch.Tensor, torch.Tensor, bool]]:
    """``(name, tensor in full, tensor in part, per_element)`` for a module and its ``_take_module`` copy."""
    if isinstance(full, ControllerBank):
        byname = dict(zip(part.labels, part.members))
        for label, member, s in zip(full.labels, full.members, full.slices):
            lo, hi = max(start, s.start), min(stop, s.stop)
            if lo < hi:
                for name, a, b, per in _pairs(member, byname[label], lo - s.start, hi - s.start, s.stop - s.start):
                    yield f"{label}: {name}", a, b, per
        return
    if not isinstance(full, nn.Module):
        return
    other = dict(((p, k, n), getattr(o, k)[n]) for p, o, k, n, _ in _walk(part, stop - start))
    for path, owner, kind, name, per in _walk(full, B):
        t = getattr(owner, kind)[name]
        label = f"{type(full).__name__}.{path + '.' if path else ''}{name}"
        yield label, (t[start:stop] if per else t), other[(path, kind, name)], per


@torch.no_grad()
def _write_back(full, part, start: int, stop: int, B: int, first: bool) -> None:
    """Copy the shard's per-element tensors into ``full``'s rows.

    A shared tensor the run changed (an event on an unbatched plant, say) is copied from
    the ``first`` shard of the job; every other shard must have changed it the same way.
    """
    for name, a, b, per in _pairs(full, part, start, stop, B):
        if per:
            a.copy_(b)
        elif not (a.shape == b.shape and torch.equal(a, b.to(a.device))):
            if not first or a.shape != b.shape:
                raise ConfigError(f"{name} is shared by all elements (no leading batch dim), but the shards' runs "
                                  f"changed it differently; state that differs per element needs batch_shape (B,)")
            a.copy_(b)


def take(job: Job, start: int, stop: int) -> Job:
    """The job restricted to elements ``[start, stop)`` (copies; the job's modules are not touched)."""
    B = job.B
    options = dict(job.options)
    for name in ("frozen", "delay_line"):  # per-element options travel with their elements
        if options.get(name) is not None:
            options[name] = options[name][start:stop].clone()
    if options.get("measurement") is not None:  # the elements' noise keys
        options["measurement"] = options["measurement"].rows(slice(start, stop))
    u_max = options.get("u_max")
    if isinstance(u_max, torch.Tensor) and u_max.dim() == 2 and u_max.shape[0] == B:  # one limit row per element
        options["u_max"] = u_max[start:stop].clone()
    return Job(_take_module(job.robot, start, stop, B), _take_module(job.controller, start, stop, B),
               job.trajectory, job.q0[start:stop].clone(), job.qd0[start:stop].clone(), options)


@dataclass
class ShardOutput:
    """A finished shard: its record and its modules after the run (for the write-back)."""

    result: SimulationResult
    robot: nn.Module
    controller: object


def run_shard(job: Job, report: Callable[[int], None] | None = None, *, contiguous: bool = False) -> ShardOutput:
    """Run one shard's ``simulate`` call; ``report(k)`` gets the control steps done.

    ``contiguous`` makes every record its own compact tensor (the numba engine returns
    views of a larger buffer), so that sending the output to another process sends no more
    than the shard's rows.
    """
    progress = None if report is None else (lambda k, total, info: report(int(k)))
    res = _simulate(job.robot, job.controller, job.trajectory, job.q0, job.qd0, progress=progress, **job.options)
    if contiguous:
        res = dataclasses.replace(
            res, **{f.name: getattr(res, f.name).contiguous() for f in dataclasses.fields(res)
                    if isinstance(getattr(res, f.name), torch.Tensor)},
            diagnostics={k: v.contiguous() for k, v in res.diagnostics.items()},
            stats=None if res.stats is None else dataclasses.replace(
                res.stats, **{f.name: getattr(res.stats, f.name).contiguous() for f in dataclasses.fields(res.stats)
                              if isinstance(getattr(res.stats, f.name), torch.Tensor)}))
    return ShardOutput(res, job.robot, job.controller)


def merge(parts: Sequence[SimulationResult]) -> SimulationResult:
    """Shards' results (in element order) as one result over all their elements.

    Shape: each part ``(T, B_i, n)`` … → ``(T, Σ B_i, n)``; ``t`` and the scalar fields must agree.
    """
    first = parts[0]
    for p in parts[1:]:
        if not torch.equal(p.t, first.t) or any(getattr(p, k) != getattr(first, k) for k in _SAME):
            raise ConfigError("shards of one job recorded different times; they cannot be merged")
        if set(p.diagnostics) != set(first.diagnostics):
            raise ConfigError(f"shards of one job recorded different diagnostics: {sorted(p.diagnostics)} "
                              f"vs {sorted(first.diagnostics)}")
    fields = {k: None if getattr(first, k) is None else torch.cat([getattr(p, k) for p in parts], 1)
              for k in _PER_STEP}
    fields.update({k: torch.cat([getattr(p, k) for p in parts], 0) for k in _PER_ELEMENT})
    fields.update({k: getattr(first, k) for k in _SAME})
    if first.delay_line is not None:
        fields["delay_line"] = torch.cat([p.delay_line for p in parts], 0)
    diagnostics = {k: torch.cat([p.diagnostics[k] for p in parts], 1) for k in first.diagnostics}
    stats = None if first.stats is None else PeriodStats.cat([p.stats for p in parts])
    return SimulationResult(t=first.t, diagnostics=diagnostics, stats=stats, **fields)


# ------------------------------------------------------------------ backends and the sweep
@dataclass
class TaskFailed:
    """What a backend returns for a task that did not finish: why, and how often it was tried."""

    error: str
    tries: int


class InProcess:
    """Runs shards one after the other in this process (no Ray, no copies beyond the split)."""

    remote = False

    def run(self, fn: Callable, tasks: Sequence, report: Callable[[int, int], None] | None = None) -> list:
        """``fn(task, report_k)`` for every task, in order; an entry is the output, or ``TaskFailed`` if it raised.

        ``report(i, k)``: task ``i`` has done ``k`` control steps (``report_k`` is ``None`` without it).
        """
        out = []
        for i, task in enumerate(tasks):
            try:
                out.append(fn(task, None if report is None else (lambda k, i=i: report(i, k))))
            except Exception as err:  # reported with its shard; KeyboardInterrupt goes through
                out.append(TaskFailed(f"{type(err).__name__}: {err}", 1))
        return out


class Sweep:
    """Split jobs into shards, run them on ``backend`` (default :class:`InProcess`), merge in order.

    Args:
        backend: where shards run, :class:`InProcess` or
            :class:`neurofuzzy.sim.sweep_ray.RayBackend`; anything with their
            ``run(fn, tasks, report)`` (returning outputs in task order, :class:`TaskFailed`
            for the failed), ``remote`` (``True`` where tasks leave this process) and,
            optionally, ``workers``.
        shards: shards per job (at most ``B``); default the backend's ``workers``
            (one shard per worker), or 1 in process.
        shard_size: elements per shard instead (at most).
        exact: split only the jobs whose elements are computed independently
            (:func:`element_exact`; the others run as one shard), so the merged result is
            bit-identical to one ``simulate`` call. ``False`` splits every job.
    """

    def __init__(self, backend=None, *, shards: int | None = None, shard_size: int | None = None,
                 exact: bool = True):
        self.backend = InProcess() if backend is None else backend
        if shards is None and shard_size is None:
            shards = getattr(self.backend, "workers", 1)
        split(1, shards=shards, shard_size=shard_size)  # validates the numbers
        self.shards, self.shard_size, self.exact = shards, shard_size, exact

    def plan(self, jobs: Sequence[Job]) -> list[Shard]:
        """The shards of ``jobs``, in order (job by job, elements ascending)."""
        out = []
        for j, job in enumerate(jobs):
            whole = self.exact and not element_exact(job)
            ranges = [(0, job.B)] if whole else split(job.B, shards=self.shards, shard_size=self.shard_size)
            for start, stop in ranges:
                out.append(Shard(len(out), j, start, stop, job.B))
        return out

    def simulate(self, robot, controller, trajectory, q0, qd0, *, progress: Callable | None = None,
                 **options) -> SimulationResult:
        """``simulate(...)`` of :mod:`neurofuzzy.sim.simulation`, sharded; same arguments and result."""
        return self.run([Job(robot, controller, trajectory, q0, qd0, options)], progress=progress)[0]

    def run(self, jobs: Sequence[Job], *, progress: Callable | None = None, done: dict | None = None
            ) -> list[SimulationResult]:
        """Run every job, sharded; returns one merged :class:`SimulationResult` per job, in order.

        The job's controller and robot end in the state a single ``simulate`` call would
        leave them in (adapted parameters, events applied). ``progress``: see the module
        docstring. ``done`` (from a :class:`SweepError`) skips shards that finished.
        """
        jobs = list(jobs)
        shards = self.plan(jobs)
        # One shard per job in process: simulate itself, on the job's modules (unless progress must add up jobs).
        direct = (isinstance(self.backend, InProcess) and len(shards) == len(jobs)
                  and (progress is None or len(jobs) == 1))
        if not direct:
            return self._run_sharded(jobs, shards, progress, dict(done or {}))
        if done:
            raise ConfigError("done= is only meaningful for a sharded run")
        return [_simulate(job.robot, job.controller, job.trajectory, job.q0, job.qd0, progress=progress, **job.options)
                for job in jobs]

    def _run_sharded(self, jobs, shards, progress, done) -> list[SimulationResult]:
        todo = [s for s in shards if s not in done]
        tasks = [take(jobs[s.job], s.start, s.stop) for s in todo]
        n_steps = [_n_steps(job) for job in jobs]
        steps = {s: (n_steps[s.job] if s in done else 0) for s in shards}

        def report(i: int, k: int) -> None:
            s = todo[i]
            steps[s] = max(steps[s], k)
            _progress(progress, jobs, steps, n_steps)

        fn = _remote_shard if getattr(self.backend, "remote", False) else run_shard
        outcomes = self.backend.run(fn, tasks, None if progress is None else report)
        failures = []
        for s, outcome in zip(todo, outcomes):
            if isinstance(outcome, TaskFailed):
                failures.append(ShardFailure(s, outcome.error, outcome.tries))
            else:
                done[s] = outcome
        if failures:
            raise SweepError(failures, done, len(shards))
        results = []
        for j, job in enumerate(jobs):
            mine = [s for s in shards if s.job == j]
            for s in mine:
                _write_back(job.robot, done[s].robot, s.start, s.stop, job.B, s is mine[0])
                _write_back(job.controller, done[s].controller, s.start, s.stop, job.B, s is mine[0])
            results.append(merge([done[s].result for s in mine]))
        if progress is not None:
            _progress(progress, jobs, {s: n_steps[s.job] for s in shards}, n_steps)
        return results


def _remote_shard(job: Job, report) -> ShardOutput:
    return run_shard(job, report, contiguous=True)


def _n_steps(job: Job) -> int:
    o = job.options
    t0, cp = float(o.get("t0", 0.0)), float(o.get("control_period", 1e-3))
    return max(0, math.floor((float(o["t_end"]) - t0) / cp + 1e-9))


def _progress(progress, jobs: list[Job], steps: dict, n_steps: list[int]) -> None:
    """One job: ``progress(k, n_steps, {"t", "shards_done", "shards"})``, ``k`` the steps done averaged over its
    elements. Several jobs: ``k`` and the total are robot-steps over all of them."""
    work = sum(v * (s.stop - s.start) for s, v in steps.items())
    info = {"shards_done": sum(v >= n_steps[s.job] for s, v in steps.items()), "shards": len(steps)}
    if len(jobs) == 1:
        job = jobs[0]
        k = work // job.B
        info["t"] = float(job.options.get("t0", 0.0)) + k * float(job.options.get("control_period", 1e-3))
        progress(k, n_steps[0], info)
    else:
        progress(work, sum(n * job.B for n, job in zip(n_steps, jobs)), info)


# ------------------------------------------------------------------ the active sweep
_ACTIVE: contextvars.ContextVar[Sweep | None] = contextvars.ContextVar("neurofuzzy_sweep", default=None)


@contextlib.contextmanager
def using(sweep: Sweep | None):
    """Make ``sweep`` the one :func:`simulate` uses inside the ``with`` block (``None``: plain ``simulate``)."""
    token = _ACTIVE.set(sweep)
    try:
        yield sweep
    finally:
        _ACTIVE.reset(token)


def active() -> Sweep | None:
    """The sweep set by :func:`using`, or ``None``."""
    return _ACTIVE.get()


def simulate(robot, controller, trajectory, q0, qd0, **kwargs) -> SimulationResult:
    """:func:`neurofuzzy.sim.simulation.simulate` through the active sweep (plain ``simulate`` without one).

    :mod:`neurofuzzy.experiments.scenarios` calls this, so ``with sweep.using(Sweep(RayBackend(...))):``
    shards every scenario, evaluation and training run inside the block.
    """
    s = _ACTIVE.get()
    if s is None:
        return _simulate(robot, controller, trajectory, q0, qd0, **kwargs)
    return s.simulate(robot, controller, trajectory, q0, qd0, **kwargs)
