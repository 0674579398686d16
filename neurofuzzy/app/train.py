"""The training run: the paper's simulation (Sec. 6) in chunks, logged, checkpointed, resumable.

"Training" here is on-line adaptation: the batched fuzzy controller of
:func:`~neurofuzzy.experiments.scenarios.build_fuzzy` (one element per ρ variant and robot)
adapts by the Lyapunov law while it tracks the trajectory. :func:`train` goes through
five stages, one function each:

1. **build** (:func:`_build`): config, plant, controller, sizes — everything that can
   fail on bad input fails here, before any file is written;
2. **claim or resume** (:func:`_claim_run_dir` / :func:`_restore`): a new run takes a
   directory that does not exist yet (or is empty) and a fresh run id; a resumed run verifies its
   checkpoint and history parts (their run identity included) and restores the state. Either
   way the run holds the directory's lock file :data:`LOCK_NAME` until :func:`train` returns, so
   a second writer (two ``--out`` of one directory at the same instant, two ``--resume`` of
   one run) is refused with one line naming the process that holds it;
3. **run chunks** (:func:`_run_chunks`): :func:`~neurofuzzy.experiments.scenarios.run` in short
   chunks, each continuing the previous one with :meth:`SimulationResult.resume_kwargs`
   (bit-identical to one long call); after each chunk the rows go to TensorBoard
   (:mod:`neurofuzzy.app.tb`) and to the in-memory rows of the current history part;
4. **checkpoint** (:meth:`_Run.commit`): every ``checkpoint_every`` periods, at a stop
   and at the end, the pending rows are written as the next history part
   (:mod:`neurofuzzy.app.history`), then the checkpoint (:mod:`neurofuzzy.app.checkpoint`);
5. **finalize** (:func:`_finalize`): one streaming pass over the history parts gives the
   last-period RMS, the learning curves and Fig. 4, and the figures are written.

Memory stays flat on long runs: only the rows since the last checkpoint are held (at
most ``checkpoint_every`` periods), the checkpoint does not grow, and the final pass
holds one part at a time plus Fig. 4's rows, decimated to at most :data:`FIG_ROWS`.

SIGINT / SIGTERM set a flag; the loop stops at the end of the current chunk, writes the
checkpoint, the figures and the logs, and :func:`train` returns with ``interrupted`` set
(a second Ctrl-C raises ``KeyboardInterrupt`` at once; the checkpoint then holds the state
at the start of the unfinished chunk). :func:`train` with ``resume=RUN_DIR`` continues
from the checkpoint and gives the same parameters and history, bit for bit, as a run
that was never interrupted.

Divergence: a robot that diverges is frozen by the simulation (:mod:`neurofuzzy.sim.simulation`)
and the others go on; :class:`TrainResult` carries, per robot, whether, at which global
control step and why (``Divergence`` codes), over the whole run, resumes included.

Shape symbols: ``T`` recorded samples, ``B`` batch elements (``len(variants) · batch``), ``n`` joints.
"""
from __future__ import annotations

import json
import math
import shlex
import shutil
import signal
import sys
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Callable

import torch

from .._files import TEMP_SUFFIX, atomic_write, hold_lock, remove_stale_temporaries
from .._version import __version__
from ..errors import ConfigError, ShapeError
from ..experiments import scenarios as ex
from ..experiments.config import ExperimentConfig
from ..sim.simulation import Divergence
from ..sim.sweep import using
from . import history as hist_io
from . import sizes, tb
from .checkpoint import (
    CHECKPOINT_NAME,
    CheckpointError,
    load_checkpoint,
    resolve_checkpoint,
    save_checkpoint,
)

__all__ = ["TrainResult", "train", "new_run_dir", "resume_config", "RESUMABLE_KEYS", "FIG_ROWS", "LOCK_NAME",
           "resume_command"]

PERIOD = ex.PERIOD
#: Config keys a resumed run may change (the rest define what was learned).
RESUMABLE_KEYS = ("periods", "checkpoint_every", "device", "engine")
#: Fig. 4 draws at most this many rows per curve: every k-th recorded row, ``k = ceil(T / FIG_ROWS)``.
FIG_ROWS = 20000
#: The lock file of a run directory (names its holder; informational once the run ended).
LOCK_NAME = "run.lock"
#: What a run writes before its first checkpoint: a directory holding only these (and no checkpoint) is
#: a run killed before it learned anything, which ``--out`` may take over (:func:`_claim_run_dir`).
_EARLY_FILES = ("config.json", LOCK_NAME, hist_io.HISTORY_DIR)


def resume_command(run_dir) -> str:
    """The shell command that continues the run in ``run_dir`` (quoted: it can be pasted)."""
    return shlex.join(["python", "-m", "train", "--resume", str(run_dir)])


@dataclass
class TrainResult:
    """What :func:`train` did and where it wrote it.

    Shape: ``diverged (B,)`` bool; ``diverged_step (B,)`` int64, the global control step at
    which a robot froze (−1 if never); ``diverged_reason (B,)`` int64 ``Divergence`` codes;
    ``last_period_rms (B, n)`` float64, RMS error over the run's last period (``None`` if
    nothing was recorded).
    """

    run_dir: Path
    checkpoint: Path
    figures: dict[str, Path]
    cfg: ExperimentConfig
    controller: torch.nn.Module
    labels: list[str]
    steps_done: int
    total_steps: int
    diverged: torch.Tensor
    diverged_step: torch.Tensor
    diverged_reason: torch.Tensor
    last_period_rms: torch.Tensor | None
    #: Signal number that stopped the run early, or ``None``.
    interrupted: int | None = None
    elapsed: float = 0.0
    wall_per_step: float = field(default=math.nan)

    @property
    def done(self) -> bool:
        return self.steps_done >= self.total_steps

    @property
    def groups(self) -> dict[str, slice]:
        """Variant label → slice of its robots."""
        k = self.cfg.batch
        return {label: slice(i * k, (i + 1) * k) for i, label in enumerate(self.labels)}

    def load_history(self) -> dict[str, torch.Tensor]:
        """``{"t": (T,), "e", "ed", "u": (T, B, n), "diag/<name>": (T, B)}`` over the whole run,
        read from the history parts on disk (memory ``O(T)``)."""
        return hist_io.read_history(self.run_dir)


def new_run_dir(cfg: ExperimentConfig, runs_dir="runs") -> Path:
    """``<runs_dir>/<experiment>__<seed>__<YYYYmmdd-HHMMSS>`` (``-2``, ``-3``… if taken), created.

    The name stays inside ``runs_dir`` (the config refuses experiment names with ``/``, ``..`` or NUL,
    and the resolved path is checked again here)."""
    root = Path(runs_dir)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{cfg.experiment}__{cfg.seed}__{stamp}"
    if base.resolve().parent != root.resolve():
        raise ConfigError(f"experiment={cfg.experiment!r} would put the run outside --runs-dir {root}")
    path, k = base, 1
    while True:
        try:
            path.mkdir(parents=True, exist_ok=False)
            return path
        except FileExistsError:
            k += 1
            path = base.with_name(f"{base.name}-{k}")


def resume_config(saved: dict, overrides: dict | None = None) -> ExperimentConfig:
    """The config of a resumed run: the checkpoint's, with only :data:`RESUMABLE_KEYS` changed."""
    try:
        cfg = ExperimentConfig.from_dict(saved)
    except ConfigError as err:
        raise CheckpointError(f"the checkpoint's config is not valid for this version: {err}") from None
    data = cfg.to_dict()
    for key, value in (overrides or {}).items():
        if key not in data:
            raise ConfigError(f"unknown config key {key!r}")
        if value != data[key] and key not in RESUMABLE_KEYS:
            raise ConfigError(f"{key} cannot change when resuming (it defines what was learned); "
                              f"only {list(RESUMABLE_KEYS)} can")
        if key == "periods" and isinstance(value, (int, float)) and value < data[key]:
            raise ConfigError(f"periods={value!r} is shorter than the run's periods={data[key]!r}: a resumed run can "
                              f"only be continued or extended, never cut (its config and data would disagree)")
        if key == "periods" and value != data[key] and data["payload_factor"] != 1.0 and data["payload_time"] is None:
            # The payload change sits at half the run's length: pin it, or resuming would move it.
            data["payload_time"] = data["periods"] * PERIOD / 2
        data[key] = value
    return ExperimentConfig.from_dict(data)


class _StopFlag:
    """SIGINT/SIGTERM → ``signum`` is set; a second SIGINT raises ``KeyboardInterrupt``."""

    def __init__(self):
        self.signum: int | None = None
        self._old: dict = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc):
        for sig, old in self._old.items():
            signal.signal(sig, old)
        return False


class _Bar:
    """A tqdm bar over control steps with the live RMS error; redrawn at most every 0.5 s."""

    def __init__(self, enabled: bool, total: int, initial: int, desc: str):
        self.bar = None
        if enabled:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=desc, unit="step", unit_scale=True,
                            dynamic_ncols=True, mininterval=0.5, leave=True)
        self.base = initial
        self._last = 0.0

    def callback(self, base: int) -> Callable | None:
        if self.bar is None:
            return None
        self.base = base

        def progress(k, total, info):
            now = time.monotonic()
            if now - self._last >= 0.5:
                self._last = now
                self.bar.n = self.base + int(k)
                self.bar.refresh()

        return progress

    def chunk_done(self, step: int, rms: float) -> None:
        if self.bar is not None:
            self.bar.n = step
            self.bar.set_postfix_str(f"rms e={rms:.3e} rad", refresh=False)
            now = time.monotonic()
            if now - self._last >= 0.5:
                self._last = now
                self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.refresh()
            self.bar.close()


class _PeriodRMS:
    """Running RMS of ``e`` per period ``[pP, (p+1)P)`` over the recorded rows.

    ``open`` maps a period index to ``(Σ e², count)`` with ``Σ e²: (B, n)`` float64.
    """

    def __init__(self, open_periods: dict | None = None):
        self.open: dict[int, tuple[torch.Tensor, int]] = dict(open_periods or {})

    def add(self, t: torch.Tensor, e: torch.Tensor) -> None:
        """Shape: ``t: (T,)``, ``e: (T, B, n)``."""
        if t.numel() == 0:
            return
        idx = torch.floor(t.to(torch.float64) / PERIOD + 1e-9).long().cpu()
        for p in torch.unique(idx).tolist():
            sel = (idx == p).to(e.device)
            sq = e[sel].to(torch.float64).square().sum(0).cpu()
            old, count = self.open.get(p, (torch.zeros_like(sq), 0))
            self.open[p] = (old + sq, count + int(sel.sum()))

    def pop(self, before: int | None = None) -> list[tuple[int, torch.Tensor]]:
        """Remove and return ``(p, RMS (B, n))`` for the open periods ``p < before`` (all if None)."""
        done = sorted(p for p in self.open if before is None or p < before)
        return [(p, (self.open[p][0] / self.open.pop(p)[1]).sqrt()) for p in done]


def _state_clone(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _rng_state() -> dict:
    out = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["cuda"] = torch.cuda.get_rng_state_all()
    return out


def _set_rng_state(state: dict) -> None:
    if "torch" in state:
        torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _positive_int(name: str, value, minimum: int = 1):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


class _Run:
    """The state of one training run (built by :func:`_build`, advanced by :func:`_run_chunks`)."""

    def __init__(self, cfg: ExperimentConfig, chunk_steps: int | None):
        self.cfg = cfg
        self.setup = ex.build_setup(cfg)
        variants = ex.paper_variants(cfg)
        self.controller = ex.build_fuzzy(self.setup, variants)
        k = cfg.batch
        self.B = k * len(variants)
        self.groups = {v.label: slice(i * k, (i + 1) * k) for i, v in enumerate(variants)}
        self.robot = ex._tile_robot(self.setup.robot, self.B)
        cp = cfg.control_period
        self.total = math.floor(self.setup.t_end / cp + 1e-9)
        self.ckpt_steps = max(1, round(cfg.checkpoint_every * PERIOD / cp))
        self.period_steps = round(PERIOD / cp)
        steps = min(max(1, round(1.0 / cp)), self.ckpt_steps) if chunk_steps is None else chunk_steps
        self.chunk = max(cfg.record_every, (steps // cfg.record_every) * cfg.record_every)
        dev = self.setup.device
        q0, qd0 = self.setup.initial_state(self.B)
        self.state = dict(q0=q0, qd0=qd0, t0=0.0, frozen=torch.zeros(self.B, dtype=torch.bool, device=dev))
        self.step = 0
        self.div_step = torch.full((self.B,), -1, dtype=torch.int64)
        self.div_reason = torch.zeros(self.B, dtype=torch.int64)
        self.parts = 0  # committed history parts
        self.rows = 0  # committed rows
        self.pending: list[dict[str, torch.Tensor]] = []
        self.periods = _PeriodRMS()
        self.run_dir: Path | None = None
        self.lock = None  # the run directory's HeldLock while the run writes there
        self.run_id = uuid.uuid4().hex  # a resumed run takes its checkpoint's
        self.last_part: str | None = None  # digest of the last committed history part
        self.committed = False  # a checkpoint of this call exists on disk
        self.committed_step = 0

    @property
    def ckpt_file(self) -> Path:
        return self.run_dir / CHECKPOINT_NAME

    def snapshot(self) -> dict:
        """Everything a checkpoint holds, as of now (cloned: the run goes on)."""
        return {"controller": _state_clone(self.controller), "robot": _state_clone(self.robot),
                "state": dict(self.state), "step": self.step, "div_step": self.div_step.clone(),
                "div_reason": self.div_reason.clone(), "pending": list(self.pending), "parts": self.parts,
                "rows": self.rows, "periods": {p: (s.clone(), c) for p, (s, c) in self.periods.open.items()},
                "rng": _rng_state(), "last_part": self.last_part}

    def commit(self, snap: dict) -> None:
        """Stage 4: the snapshot's pending rows as the next history part, then the checkpoint."""
        parts, rows, last = snap["parts"], snap["rows"], snap["last_part"]
        if snap["pending"]:
            part = {key: torch.cat([c[key] for c in snap["pending"]], 0) for key in snap["pending"][0]}
            last = hist_io.write_part(self.run_dir, parts, part, run_id=self.run_id, prev=last)
            parts, rows = parts + 1, rows + int(part["t"].shape[0])
        st = snap["state"]
        save_checkpoint(self.ckpt_file, {
            "version": __version__, "config": self.cfg.to_dict(), "controller": snap["controller"],
            "plant": {"q": st["q0"], "qd": st["qd0"], "t": float(st["t0"]), "step": snap["step"],
                      "frozen": st["frozen"], "diverged_step": snap["div_step"],
                      "diverged_reason": snap["div_reason"], "robot": snap["robot"]},
            "rng": snap["rng"], "history": {"parts": parts, "rows": rows}, "periods": {"open": snap["periods"]},
            "run": {"id": self.run_id, "last_part": last},
            "done": snap["step"] >= self.total, "labels": list(self.groups), "batch_per_variant": self.cfg.batch,
        })
        self.pending = self.pending[len(snap["pending"]):]
        snap.update(pending=[], parts=parts, rows=rows, last_part=last)
        if parts >= self.parts:
            self.parts, self.rows, self.last_part = parts, rows, last
        self.committed = True
        self.committed_step = snap["step"]


# ------------------------------------------------------------------------------ stage 1: build
def _build(cfg: ExperimentConfig, chunk_steps: int | None) -> _Run:
    """Validate and build everything; raises before any file is written, and before anything of the
    configured sizes is allocated when they cannot fit in memory (:mod:`neurofuzzy.app.sizes`)."""
    cfg, chunk_steps = cfg.validate(), _positive_int("chunk_steps", chunk_steps)
    sizes.check_run(cfg, chunk_steps)
    return _Run(cfg, chunk_steps)


# ------------------------------------------------------------------------------ stage 2: claim / resume
def _claim_run_dir(run: _Run, run_dir, runs_dir) -> Path:
    """A new run's directory, claimed atomically and locked (``run.lock`` is set).

    A fresh one under ``runs_dir``, or ``run_dir`` if it does not exist, is empty, or holds a run
    that was killed before its first checkpoint (:func:`_early_leftovers`; those files are removed).
    The claim is atomic: ``mkdir`` without ``exist_ok``, then the lock file created with ``O_EXCL``
    (or, for a killed run's directory, its lock taken), so of two runs that claim one directory at
    the same instant exactly one gets it and the other gets one ``error:`` line.
    """
    if run_dir is None:
        path = new_run_dir(run.cfg, runs_dir)
        run.lock = hold_lock(path / LOCK_NAME, f"run directory {path}", exclusive_create=True)
        return path
    path = Path(run_dir)
    try:
        path.mkdir(parents=True)
    except FileExistsError:
        leftovers = _early_leftovers(path)
        if leftovers is None:
            raise ConfigError(f"run directory {path} already exists and is not empty; a run directory is never "
                              f"reused: choose a new --out, or continue that run with: {resume_command(path)}"
                              ) from None
        if (path / LOCK_NAME).exists():
            run.lock = hold_lock(path / LOCK_NAME, f"run directory {path}")
            for p in leftovers:
                if p.is_dir():
                    shutil.rmtree(p)
                else:
                    p.unlink()
            return path
    run.lock = hold_lock(path / LOCK_NAME, f"run directory {path}", exclusive_create=True)
    return path


def _early_leftovers(path: Path) -> list[Path] | None:
    """What ``--out`` may clear in an existing ``path``: ``[]`` for an empty directory; the files of a
    run killed before its first checkpoint (no checkpoint, nothing but :data:`_EARLY_FILES`,
    TensorBoard events and temporaries, the lock file present and not held) except the lock
    file; ``None`` (refused) for anything else."""
    if not path.is_dir():
        return None
    entries = list(path.iterdir())
    if not entries:
        return []
    names = {p.name for p in entries}
    ours = all(p.name in _EARLY_FILES or p.name.startswith("events.out.tfevents.") or
               (p.name.startswith(".") and p.name.endswith(TEMP_SUFFIX)) for p in entries)
    if LOCK_NAME not in names or not ours:
        return None
    history = path / hist_io.HISTORY_DIR
    if history.is_dir() and any(not p.name.startswith(("part-", ".")) for p in history.iterdir()):
        return None
    return [p for p in entries if p.name != LOCK_NAME]


def _load_for_resume(resume, run_dir, overrides):
    """``(checkpoint, run directory, config, lock)``: the run directory's lock is taken before anything
    in it is read, so a second ``--resume`` of a live run is refused before it touches a file."""
    path = Path(resume)
    if path.is_dir() and not (path / CHECKPOINT_NAME).is_file() and (path / LOCK_NAME).is_file() \
            and _early_leftovers(path) is not None:  # only what a run killed before its first checkpoint writes
        with hold_lock(path / LOCK_NAME, f"run directory {path}", sign=False):
            pass  # in use: that error; free: the run was killed before its first checkpoint
        raise CheckpointError(f"no checkpoint in {path}: that run was stopped before its first checkpoint, so "
                              f"nothing was learned; start it again in the same directory with --out "
                              f"{shlex.quote(str(path))}")
    ckpt_path = resolve_checkpoint(resume)
    if run_dir is not None and Path(run_dir).resolve() != ckpt_path.parent.resolve():
        raise ConfigError(f"a resumed run continues in its own directory {ckpt_path.parent}; "
                          f"run_dir={str(run_dir)!r} differs")
    lock = hold_lock(ckpt_path.parent / LOCK_NAME, f"run directory {ckpt_path.parent}", sign=False)
    try:
        ckpt = load_checkpoint(ckpt_path)
        return ckpt, ckpt_path.parent, resume_config(ckpt["config"], overrides), lock
    except BaseException:
        lock.release()
        raise


def _restore(run: _Run, ckpt: dict, run_dir: Path) -> None:
    """Put the checkpoint's state into ``run`` and verify the committed history parts."""
    setup, dev = run.setup, run.setup.device
    factory = {"dtype": setup.dtype, "device": dev}
    try:
        run.controller.load_state_dict(ckpt["controller"])
        run.robot.load_state_dict(ckpt["plant"]["robot"])
        pl, h = ckpt["plant"], ckpt["history"]
        run.state = dict(q0=pl["q"].to(**factory), qd0=pl["qd"].to(**factory), t0=float(pl["t"]),
                         frozen=pl["frozen"].to(dev, torch.bool))
        run.step = int(pl["step"])
        run.div_step = pl["diverged_step"].to(torch.int64).clone()
        run.div_reason = pl["diverged_reason"].to(torch.int64).clone()
        run.parts, run.rows = int(h["parts"]), int(h["rows"])
        run.run_id, run.last_part = str(ckpt["run"]["id"]), ckpt["run"]["last_part"]
        run.periods = _PeriodRMS({int(p): (s.to(torch.float64), int(c)) for p, (s, c) in
                                  ckpt["periods"]["open"].items()})
        if run.state["q0"].shape != (run.B, setup.n) or run.div_step.shape != (run.B,):
            raise ShapeError(f"plant state has shape {tuple(run.state['q0'].shape)}, expected {(run.B, setup.n)}")
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError) as err:
        raise CheckpointError(f"checkpoint {run_dir / CHECKPOINT_NAME} does not match its config: "
                              f"{str(err).strip().splitlines()[0]}") from None
    if run.step % run.cfg.record_every and not ckpt["done"]:  # a finished run may end between two records
        raise CheckpointError(f"checkpoint step {run.step} is not a multiple of record_every={run.cfg.record_every}")
    hist_io.verify_parts(run_dir, run.parts, run.rows, {"id": run.run_id, "last_part": run.last_part})
    _set_rng_state(ckpt["rng"])
    run.run_dir = run_dir


def _write_config(run: _Run) -> None:
    text = json.dumps(run.cfg.to_dict(), indent=2) + "\n"  # inf as Infinity (Python reads it)
    atomic_write(run.run_dir / "config.json", lambda f: f.write(text.encode()))


# ------------------------------------------------------------------------------ stage 3: run chunks
def _run_chunks(run: _Run, writer, stopper: _StopFlag, bar: _Bar, max_chunks: int | None,
                log_points_per_period: int) -> dict:
    """Simulate chunk after chunk until done, stopped or ``max_chunks``; return the last snapshot.

    A ``KeyboardInterrupt`` (second Ctrl-C) commits the snapshot of the last complete chunk and is re-raised.
    """
    cfg, cp = run.cfg, run.cfg.control_period
    rows_per_period = max(1, run.period_steps // cfg.record_every)
    log_every = max(1, rows_per_period // max(1, log_points_per_period))
    last_block = run.step // run.ckpt_steps
    chunks = 0
    snap = run.snapshot()
    try:
        while run.step < run.total and stopper.signum is None:
            if max_chunks is not None and chunks >= max_chunks:
                stopper.signum = 0
                break
            # A run extended after it ended between two records first runs up to the next record step, unrecorded:
            # the rows stay at the multiples of record_every, as in a run that was never stopped.
            offset = run.step % cfg.record_every
            n_now = min(run.chunk if not offset else cfg.record_every - offset, run.total - run.step)
            res = ex.run(run.setup, run.controller, B=run.B, state=run.state, t_end=run.state["t0"] + n_now * cp,
                         robot=run.robot, progress=bar.callback(run.step))
            if res.n_steps != n_now:
                raise RuntimeError(f"chunk ran {res.n_steps} control steps, expected {n_now}")
            if not offset:
                _record(run, writer, res, log_every)
            _note_divergence(run, res)
            run.state = res.resume_kwargs()
            run.step += n_now
            chunks += 1
            for p, rms in run.periods.pop(before=run.step // run.period_steps):
                tb.log_period_rms(writer, run.groups, rms[None], [(p + 1) * run.period_steps])
            snap = run.snapshot()
            block = run.step // run.ckpt_steps
            if block != last_block or run.step >= run.total:
                last_block = block
                tb.log_parameters(writer, run.controller, run.groups, run.step)
                writer.flush()
                run.commit(snap)
            bar.chunk_done(run.step, float(res.e.double().square().mean().sqrt()) if res.e.numel() else math.nan)
    except KeyboardInterrupt:
        bar.close()
        run.commit(snap)
        raise
    return snap


def _record(run: _Run, writer, res, log_every: int) -> None:
    """A chunk's recorded rows: to the pending history part, TensorBoard and the period RMS."""
    rec = {"t": res.t, "e": res.e, "ed": res.ed, "u": res.u,
           **{f"diag/{name}": d for name, d in res.diagnostics.items()}}
    run.pending.append({key: v.contiguous() for key, v in rec.items()})
    tb.log_chunk(writer, run.groups, rec, run.step + torch.arange(res.t.shape[0]) * run.cfg.record_every,
                 run.controller.P, every=log_every)
    run.periods.add(res.t, res.e)


def _note_divergence(run: _Run, res) -> None:
    """Global step and reason of the robots that froze in this chunk (``res`` counts from the chunk's start)."""
    newly = (res.diverged & (res.diverged_reason != int(Divergence.FROZEN_ON_ENTRY))).cpu()
    if bool(newly.any()):
        run.div_step = torch.where(newly, run.step + res.diverged_step.cpu(), run.div_step)
        run.div_reason = torch.where(newly, res.diverged_reason.cpu(), run.div_reason)


# ------------------------------------------------------------------------------ stage 5: finalize
@dataclass
class _Summary:
    last_rms: torch.Tensor | None  # (B, n)
    curves: dict[str, torch.Tensor]  # label -> (P, n)
    fig_rows: dict[str, dict[str, torch.Tensor]]  # label -> {"t", "e", "ed", "u"} of the variant's first robot


def _summarize_history(run: _Run) -> _Summary:
    """One pass over the committed history parts, one part in memory at a time."""
    if run.parts == 0 or run.rows == 0:
        return _Summary(None, {}, {})
    t_from = float(hist_io.read_part(run.run_dir, run.parts - 1)["t"][-1]) - PERIOD + 1e-9
    stride = max(1, math.ceil(run.rows / FIG_ROWS))
    periods, sq, count = _PeriodRMS(), None, 0
    firsts = {label: s.start for label, s in run.groups.items()}
    fig: dict[str, dict[str, list]] = {label: {k: [] for k in ("t", "e", "ed", "u")} for label in firsts}
    offset = 0
    for part in hist_io.iter_parts(run.run_dir, run.parts):
        t, e = part["t"], part["e"]
        periods.add(t, e)
        keep = t >= t_from
        if bool(keep.any()):
            s = e[keep].to(torch.float64).square().sum(0)
            sq, count = (s if sq is None else sq + s), count + int(keep.sum())
        rows = torch.arange(offset, offset + t.shape[0])
        pick = (rows % stride) == 0
        for label, b in firsts.items():
            fig[label]["t"].append(t[pick])
            for key in ("e", "ed", "u"):
                fig[label][key].append(part[key][pick, b])
        offset += t.shape[0]
    rms = torch.stack([r for _, r in periods.pop()])  # (P, B, n)
    curves = {label: rms[:, s].mean(1) for label, s in run.groups.items()}
    fig_rows = {label: {k: torch.cat(v, 0) for k, v in d.items()} for label, d in fig.items()}
    return _Summary((sq / count).sqrt(), curves, fig_rows)


def _figures(run: _Run, writer, summary: _Summary) -> dict[str, Path]:
    from ..experiments.report import figures as plots

    out = {"fig4": run.run_dir / "fig4.png", "learning": run.run_dir / "learning.png"}
    plots.save(plots.figure4(summary.fig_rows, title="Fig. 4: tracking errors and torques"), out["fig4"])
    tb.log_png(writer, "figures/fig4", out["fig4"], run.step)
    plots.save(plots.learning_curves(summary.curves, period=PERIOD, title="RMS position error per period"),
               out["learning"])
    tb.log_png(writer, "figures/learning", out["learning"], run.step)
    return out


def _log_hparams(writer, cfg: ExperimentConfig, last_rms: torch.Tensor, groups) -> None:
    """The HParams dashboard entry: scalar settings and the final last-period RMS per variant."""
    hp = {key: (v if isinstance(v, (int, float, str, bool)) else str(v)) for key, v in cfg.to_dict().items()}
    hp = {key: ("none" if v is None else v) for key, v in hp.items()}
    tags = tb.slugs(groups)
    metrics = {f"hparams/rms_last_period/{tags[label]}": float(last_rms[s].mean()) for label, s in groups.items()}
    writer.add_hparams(hp, metrics, run_name=".")


def _finalize(run: _Run, writer, snap: dict, figures: bool, steps_at_start: int) -> tuple[dict, torch.Tensor | None]:
    tb.log_parameters(writer, run.controller, run.groups, run.step)
    run.commit(snap)
    summary = _summarize_history(run)
    figs: dict[str, Path] = {}
    if figures and summary.last_rms is not None:
        figs = _figures(run, writer, summary)
    if run.step >= run.total and steps_at_start < run.total and summary.last_rms is not None:
        _log_hparams(writer, run.cfg, summary.last_rms, run.groups)
    writer.flush()
    return figs, summary.last_rms


# ------------------------------------------------------------------------------ the whole run
def train(cfg: ExperimentConfig | None = None, *, run_dir=None, runs_dir="runs", resume=None,
          overrides: dict | None = None, progress: bool = False, chunk_steps: int | None = None,
          max_chunks: int | None = None, log_points_per_period: int = 100, figures: bool = True,
          echo: Callable[[str], None] | None = None, sweep=None) -> TrainResult:
    """Run (or continue) a training run; see the module docstring.

    Args:
        cfg: the experiment (ignored with ``resume``; the checkpoint's config is used).
        run_dir: where a new run writes; default a new :func:`new_run_dir` under ``runs_dir``.
            It must not exist or be an empty directory: a run directory is never reused.
        resume: a run directory or checkpoint file to continue (in that directory);
            ``overrides`` may change :data:`RESUMABLE_KEYS` (e.g. more ``periods``).
        progress: show a tqdm bar (only where stderr is a terminal).
        chunk_steps: control steps per chunk (an int ≥ 1; default about 1 s simulated, at most a
            checkpoint interval); rounded to a multiple of ``record_every``. The result does not depend on it.
        max_chunks: stop (as if interrupted, ``interrupted = 0``) after this many chunks — a test hook.
        log_points_per_period: per-sample TensorBoard scalars per period and variant.
        figures: write ``fig4.png`` and ``learning.png`` (and the images to TensorBoard).
        echo: called with one-line status messages (e.g. ``print``).
        sweep: a :class:`neurofuzzy.sim.sweep.Sweep` (e.g. on Ray) that shards each chunk's
            simulation over the batch (Monte Carlo); the run is the same bit for bit.

    Returns:
        :class:`TrainResult`. Raises :class:`~neurofuzzy.ConfigError` (and its subclass
        :class:`~neurofuzzy.app.checkpoint.CheckpointError`) for bad input, ``OSError`` for an
        unwritable run directory or a full disk. A new run that fails before its first
        checkpoint removes the directory it created.
    """
    say = echo or (lambda msg: None)
    _positive_int("max_chunks", max_chunks, minimum=0)
    if resume is not None:
        ckpt, resume_dir, cfg, lock = _load_for_resume(resume, run_dir, overrides)
        try:
            run = _build(cfg, chunk_steps)
            _restore(run, ckpt, resume_dir)
        except BaseException:
            lock.release()
            raise
        run.lock = lock
        lock.sign()  # verified: from here on the run writes
        del ckpt
        hist_io.discard_uncommitted(run.run_dir, run.parts)
        remove_stale_temporaries(run.run_dir, "*")  # of the checkpoint, config.json, the figures
    else:
        run = _build(cfg or ExperimentConfig(), chunk_steps)
        run.run_dir = _claim_run_dir(run, run_dir, runs_dir)
    try:
        return _train_in(run, resumed=resume is not None, progress=progress, max_chunks=max_chunks,
                         log_points_per_period=log_points_per_period, figures=figures, say=say, sweep=sweep)
    except BaseException:
        if resume is None and not run.committed:
            shutil.rmtree(run.run_dir, ignore_errors=True)  # nothing was learned: leave no stray directory
        raise
    finally:
        run.lock.release()


def _train_in(run: _Run, *, resumed: bool, progress: bool, max_chunks, log_points_per_period, figures,
              say, sweep=None) -> TrainResult:
    _write_config(run)
    writer = tb.open_writer(run.run_dir, purge_step=run.step if resumed else None)
    if not resumed:
        tb.log_settings(writer, run.cfg.to_dict(), {
            "variants": "; ".join(run.groups), "version": __version__, "torch": torch.__version__,
            "B": run.B, "total_steps": run.total})
    t_start = time.perf_counter()
    steps_at_start = run.step
    stopper = _StopFlag()
    bar = _Bar(False, run.total, run.step, run.cfg.experiment)
    try:
        with stopper, using(sweep):
            say(f"run directory: {run.run_dir} ({'resuming at step ' + str(run.step) if resumed else 'new run'}, "
                f"{run.total} control steps, B = {run.B})")  # from here on, Ctrl-C stops at the end of a chunk
            bar = _Bar(progress and sys.stderr.isatty() and run.step < run.total, run.total, run.step,
                       run.cfg.experiment)
            snap = _run_chunks(run, writer, stopper, bar, max_chunks, log_points_per_period)
            bar.close()
            elapsed = time.perf_counter() - t_start
            figs, last_rms = _finalize(run, writer, snap, figures, steps_at_start)
    except KeyboardInterrupt:
        _close_quietly(writer)
        say(f"interrupted: checkpoint at step {run.committed_step} of {run.total} "
            f"written to {run.ckpt_file}; continue with: {resume_command(run.run_dir)}")
        raise
    except BaseException:
        bar.close()
        _close_quietly(writer)
        raise
    writer.close()
    ran = run.step - steps_at_start
    return TrainResult(run_dir=run.run_dir, checkpoint=run.ckpt_file, figures=figs, cfg=run.cfg,
                       controller=run.controller, labels=list(run.groups), steps_done=run.step,
                       total_steps=run.total, diverged=run.div_step >= 0, diverged_step=run.div_step,
                       diverged_reason=run.div_reason, last_period_rms=last_rms, interrupted=stopper.signum,
                       elapsed=elapsed, wall_per_step=elapsed / ran if ran else math.nan)


def _close_quietly(writer) -> None:
    """Close the TensorBoard writer after an error; a second error (e.g. the same full disk) is dropped."""
    try:
        writer.close()
    except Exception:  # noqa: BLE001 - the first error is the one reported
        pass
