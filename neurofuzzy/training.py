"""The training run: the paper's simulation (Sec. 6) in chunks, logged, checkpointed, resumable.

"Training" here is on-line adaptation: the batched fuzzy controller of
:func:`~neurofuzzy.experiments.build_fuzzy` (one element per ρ variant and robot)
adapts by the Lyapunov law while it tracks the trajectory. :func:`train` runs
:func:`~neurofuzzy.experiments.run` in short chunks, each continuing the previous one
with :meth:`SimulationResult.resume_kwargs` (bit-identical to one long call), and after
each chunk

* appends the recorded ``t, e, ė, u`` and the adaptation diagnostics to the history,
* logs to TensorBoard (:mod:`neurofuzzy.tb`),
* every ``checkpoint_every`` periods, writes the checkpoint (:mod:`neurofuzzy.checkpoint`).

SIGINT / SIGTERM set a flag; the loop stops at the end of the current chunk, writes the
checkpoint, the figures and the logs, and :func:`train` returns with ``interrupted`` set
(a second Ctrl-C raises ``KeyboardInterrupt`` at once; the checkpoint then holds the state
at the start of the unfinished chunk). :func:`train` with ``resume=RUN_DIR`` continues
from the checkpoint and gives the same parameters and history, bit for bit, as a run
that was never interrupted.

Shape symbols: ``T`` recorded samples, ``B`` batch elements (``len(variants) · batch``), ``n`` joints.
"""
from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Callable

import torch

from . import __version__, experiments as ex, tb
from .checkpoint import CHECKPOINT_NAME, FORMAT, CheckpointError, load_checkpoint, resolve_checkpoint, save_checkpoint
from .config import ExperimentConfig
from .errors import ConfigError
from .metrics import rms_per_period
from .sweep import using

__all__ = ["TrainResult", "train", "new_run_dir", "resume_config", "RESUMABLE_KEYS", "history_element"]

PERIOD = ex.PERIOD
#: Config keys a resumed run may change (the rest define what was learned).
RESUMABLE_KEYS = ("periods", "checkpoint_every", "device", "engine")
_HISTORY = ("t", "e", "ed", "u")


@dataclass
class TrainResult:
    """What :func:`train` did and where it wrote it."""

    run_dir: Path
    checkpoint: Path
    figures: dict[str, Path]
    cfg: ExperimentConfig
    controller: torch.nn.Module
    labels: list[str]
    #: ``{"t": (T,), "e", "ed", "u": (T, B, n), "diag/<name>": (T, B)}`` over the whole run (resumes included).
    history: dict[str, torch.Tensor]
    steps_done: int
    total_steps: int
    #: Signal number that stopped the run early, or ``None``.
    interrupted: int | None = None
    elapsed: float = 0.0
    wall_per_step: float = field(default=math.nan)

    @property
    def done(self) -> bool:
        return self.steps_done >= self.total_steps


def new_run_dir(cfg: ExperimentConfig, runs_dir="runs") -> Path:
    """``<runs_dir>/<experiment>__<seed>__<YYYYmmdd-HHMMSS>`` (``-2``, ``-3``… if taken), created."""
    root = Path(runs_dir)
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = root / f"{cfg.experiment}__{cfg.seed}__{stamp}"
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
        if key == "periods" and value != data[key] and data["payload_factor"] != 1.0 and data["payload_time"] is None:
            # The payload change sits at half the run's length: pin it, or resuming would move it.
            data["payload_time"] = data["periods"] * PERIOD / 2
        data[key] = value
    return ExperimentConfig.from_dict(data)


def history_element(history: dict[str, torch.Tensor], b: int) -> dict[str, torch.Tensor]:
    """Element ``b`` of the history as the dict :func:`neurofuzzy.plots.figure4` takes."""
    return {"t": history["t"], "e": history["e"][:, b], "ed": history["ed"][:, b], "u": history["u"][:, b]}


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


def _default_chunk(cfg: ExperimentConfig, ckpt_steps: int) -> int:
    """About 1 s of simulated time (and no more than a checkpoint interval), a multiple of ``record_every``."""
    one_second = max(1, round(1.0 / cfg.control_period))
    steps = min(one_second, ckpt_steps)
    return max(cfg.record_every, (steps // cfg.record_every) * cfg.record_every)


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


def _cat(parts: list[torch.Tensor], empty: torch.Tensor) -> torch.Tensor:
    return torch.cat(parts, 0) if parts else empty


def train(cfg: ExperimentConfig | None = None, *, run_dir=None, runs_dir="runs", resume=None,
          overrides: dict | None = None, progress: bool = False, chunk_steps: int | None = None,
          max_chunks: int | None = None, log_points_per_period: int = 100, figures: bool = True,
          echo: Callable[[str], None] | None = None, sweep=None) -> TrainResult:
    """Run (or continue) a training run; see the module docstring.

    Args:
        cfg: the experiment (ignored with ``resume``; the checkpoint's config is used).
        run_dir: where to write; default a new :func:`new_run_dir` under ``runs_dir``.
        resume: a run directory or checkpoint file to continue; ``overrides`` may change
            :data:`RESUMABLE_KEYS` (e.g. more ``periods``).
        progress: show a tqdm bar (only where stderr is a terminal).
        chunk_steps: control steps per chunk (default about 1 s simulated); rounded to a
            multiple of ``record_every``. The result does not depend on it.
        max_chunks: stop (as if interrupted, ``interrupted = 0``) after this many chunks — a test hook.
        log_points_per_period: per-sample TensorBoard scalars per period and variant.
        figures: write ``fig4.png`` and ``learning.png`` (and the Fig. 4 image to TensorBoard).
        echo: called with one-line status messages (e.g. ``print``).
        sweep: a :class:`neurofuzzy.sweep.Sweep` (e.g. on Ray) that shards each chunk's
            simulation over the batch (Monte Carlo); the run is the same bit for bit.

    Returns:
        :class:`TrainResult`. Raises :class:`~neurofuzzy.ConfigError` (and its subclass
        :class:`~neurofuzzy.checkpoint.CheckpointError`) for bad input, ``OSError`` for
        an unwritable run directory.
    """
    say = echo or (lambda msg: None)
    ckpt = None
    if resume is not None:
        ckpt_path = resolve_checkpoint(resume)
        ckpt = load_checkpoint(ckpt_path)
        cfg = resume_config(ckpt["config"], overrides)
        run_dir = ckpt_path.parent if run_dir is None else Path(run_dir)
    else:
        cfg = (cfg or ExperimentConfig()).validate()
        run_dir = new_run_dir(cfg, runs_dir) if run_dir is None else Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
    run_dir = Path(run_dir)
    ckpt_file = run_dir / CHECKPOINT_NAME
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2) + "\n")  # inf as Infinity (Python reads it)

    setup = ex.build_setup(cfg)
    variants = ex.paper_variants(cfg)
    controller = ex.build_fuzzy(setup, variants)
    k = cfg.batch
    B = k * len(variants)
    groups = {v.label: slice(i * k, (i + 1) * k) for i, v in enumerate(variants)}
    robot = ex._tile_robot(setup.robot, B)
    factory = {"dtype": setup.dtype, "device": setup.device}

    cp = cfg.control_period
    total = math.floor(setup.t_end / cp + 1e-9)
    ckpt_steps = max(1, round(cfg.checkpoint_every * PERIOD / cp))
    chunk = _default_chunk(cfg, ckpt_steps) if chunk_steps is None else \
        max(cfg.record_every, (int(chunk_steps) // cfg.record_every) * cfg.record_every)
    period_steps = round(PERIOD / cp)

    history: dict[str, list[torch.Tensor]] = {}
    if ckpt is None:
        q0, qd0 = setup.initial_state(B)
        state = dict(q0=q0, qd0=qd0, t0=0.0, frozen=torch.zeros(B, dtype=torch.bool, device=setup.device))
        step = 0
    else:
        try:
            controller.load_state_dict(ckpt["controller"])
            robot.load_state_dict(ckpt["plant"]["robot"])
            pl = ckpt["plant"]
            state = dict(q0=pl["q"].to(**factory), qd0=pl["qd"].to(**factory), t0=float(pl["t"]),
                         frozen=pl["frozen"].to(setup.device, torch.bool))
            step = int(pl["step"])
            if state["q0"].shape != (B, setup.n):
                raise ValueError(f"plant state has shape {tuple(state['q0'].shape)}, expected {(B, setup.n)}")
            for key, v in ckpt["history"].items():
                history[key] = [v.to(setup.device)]
        except (RuntimeError, KeyError, ValueError, TypeError) as err:
            raise CheckpointError(f"checkpoint {ckpt_file} does not match its config: "
                                  f"{str(err).strip().splitlines()[0]}") from None
        _set_rng_state(ckpt["rng"])
    if step % cfg.record_every:
        raise CheckpointError(f"checkpoint step {step} is not a multiple of record_every={cfg.record_every}")

    writer = tb.open_writer(run_dir, purge_step=step if ckpt is not None else None)
    if ckpt is None:
        tb.log_settings(writer, cfg.to_dict(), {
            "variants": "; ".join(groups), "version": __version__, "torch": torch.__version__,
            "B": B, "total_steps": total})
    rows_per_period = max(1, period_steps // cfg.record_every)
    log_every = max(1, rows_per_period // max(1, log_points_per_period))
    periods_logged = _complete_periods(step, period_steps)

    def payload(snap: dict) -> dict:
        hist = {key: _cat(parts, torch.empty(0)) for key, parts in snap["history"].items()}
        return {
            "format": FORMAT, "version": __version__, "config": cfg.to_dict(),
            "controller": snap["controller"],
            "plant": {"q": snap["state"]["q0"], "qd": snap["state"]["qd0"], "t": float(snap["state"]["t0"]),
                      "step": snap["step"], "frozen": snap["state"]["frozen"], "robot": snap["robot"]},
            "rng": _rng_state(), "history": hist, "done": snap["step"] >= total,
            "labels": list(groups), "batch_per_variant": k,
        }

    def snapshot() -> dict:
        return {"controller": _state_clone(controller), "robot": _state_clone(robot), "state": dict(state),
                "step": step, "history": {key: list(parts) for key, parts in history.items()}}

    t_start = time.perf_counter()
    steps_at_start = step
    chunks = 0
    stopper = _StopFlag()
    snap = snapshot()
    last_ckpt_block = step // ckpt_steps
    bar = _Bar(False, total, step, cfg.experiment)
    try:
        with stopper, using(sweep):
            say(f"run directory: {run_dir} ({'resuming at step ' + str(step) if ckpt else 'new run'}, "
                f"{total} control steps, B = {B})")  # from here on, Ctrl-C stops at the end of a chunk
            bar = _Bar(progress and sys.stderr.isatty() and step < total, total, step, cfg.experiment)
            while step < total and stopper.signum is None:
                if max_chunks is not None and chunks >= max_chunks:
                    stopper.signum = 0
                    break
                n_now = min(chunk, total - step)
                t_end = state["t0"] + n_now * cp
                res = ex.run(setup, controller, B=B, state=state, t_end=t_end, robot=robot,
                             progress=bar.callback(step))
                if res.n_steps != n_now:
                    raise RuntimeError(f"chunk ran {res.n_steps} control steps, expected {n_now}")
                rec = {"t": res.t, "e": res.e, "ed": res.ed, "u": res.u,
                       **{f"diag/{name}": d for name, d in res.diagnostics.items()}}
                for key, v in rec.items():
                    history.setdefault(key, []).append(v)
                steps_rec = step + torch.arange(res.t.shape[0]) * cfg.record_every
                tb.log_chunk(writer, groups, rec, steps_rec, controller.P, every=log_every)
                state = res.resume_kwargs()
                step += n_now
                chunks += 1
                periods_logged = _log_periods(writer, groups, history, step, period_steps, periods_logged)
                snap = snapshot()
                block = step // ckpt_steps
                if block != last_ckpt_block or step >= total:
                    last_ckpt_block = block
                    tb.log_parameters(writer, controller, groups, step)
                    writer.flush()
                    save_checkpoint(ckpt_file, payload(snap))
                bar.chunk_done(step, float(res.e.double().square().mean().sqrt()) if res.e.numel() else math.nan)
    except KeyboardInterrupt:
        bar.close()
        save_checkpoint(ckpt_file, payload(snap))
        writer.flush()
        writer.close()
        say(f"interrupted: checkpoint at step {snap['step']} of {total} written to {ckpt_file}; "
            f"continue with: python -m train --resume {run_dir}")
        raise
    except BaseException:
        bar.close()
        writer.close()
        raise
    bar.close()
    elapsed = time.perf_counter() - t_start
    tb.log_parameters(writer, controller, groups, step)
    save_checkpoint(ckpt_file, payload(snap))
    hist = {key: _cat(parts, torch.empty(0)) for key, parts in history.items()}
    figs: dict[str, Path] = {}
    if figures and hist.get("t") is not None and hist["t"].numel():
        figs = _figures(run_dir, writer, hist, groups, step)
    if step >= total and steps_at_start < total:
        _log_hparams(writer, cfg, hist, groups)
    writer.flush()
    writer.close()
    ran = step - steps_at_start
    return TrainResult(run_dir=run_dir, checkpoint=ckpt_file, figures=figs, cfg=cfg, controller=controller,
                       labels=list(groups), history=hist, steps_done=step, total_steps=total,
                       interrupted=stopper.signum, elapsed=elapsed,
                       wall_per_step=elapsed / ran if ran else math.nan)


def _complete_periods(step: int, period_steps: int) -> int:
    return step // period_steps


def _log_periods(writer, groups, history, step, period_steps, logged: int) -> int:
    """Log RMS per period for the periods completed since the last call."""
    done = _complete_periods(step, period_steps)
    if done <= logged:
        return logged
    t = torch.cat(history["t"])
    e = torch.cat(history["e"])
    keep = t < done * PERIOD - 1e-9
    rms = rms_per_period(e[keep], t[keep], PERIOD)  # (P, B, n)
    tb.log_period_rms(writer, groups, rms, [(p + 1) * period_steps for p in range(rms.shape[0])], first=logged)
    return done


def _figures(run_dir: Path, writer, hist, groups, step) -> dict[str, Path]:
    from . import plots

    runs = {label: history_element(hist, s.start) for label, s in groups.items()}
    fig = plots.figure4(runs, title="Fig. 4: tracking errors and torques")
    out = {"fig4": run_dir / "fig4.png", "learning": run_dir / "learning.png"}
    plots.save(fig, out["fig4"])
    tb.log_png(writer, "figures/fig4", out["fig4"], step)
    rms = rms_per_period(hist["e"], hist["t"], PERIOD)  # (P, B, n)
    curves = {label: rms[:, s].mean(1) for label, s in groups.items()}
    fig = plots.learning_curves(curves, period=PERIOD, title="RMS position error per period")
    plots.save(fig, out["learning"])
    tb.log_png(writer, "figures/learning", out["learning"], step)
    return out


def _log_hparams(writer, cfg, hist, groups) -> None:
    """The HParams dashboard entry: scalar settings and the final last-period RMS per variant."""
    from .metrics import last_period_rms

    hp = {key: (v if isinstance(v, (int, float, str, bool)) else str(v)) for key, v in cfg.to_dict().items()}
    hp = {key: ("none" if v is None else v) for key, v in hp.items()}
    rms = last_period_rms(hist["e"], hist["t"], PERIOD)  # (B, n)
    tags = tb.slugs(groups)
    metrics = {f"hparams/rms_last_period/{tags[label]}": float(rms[s].mean()) for label, s in groups.items()}
    writer.add_hparams(hp, metrics, run_name=".")

