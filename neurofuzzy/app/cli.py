"""Command lines of ``python -m train`` / ``neurofuzzy-train`` and ``python -m eval`` / ``neurofuzzy-eval``.

They only parse arguments, build the config and call :func:`neurofuzzy.app.train.train`
or :func:`neurofuzzy.app.evaluate.evaluate_to`. Exit codes:

* 0 — the run is complete and no robot diverged;
* 2 (:data:`EXIT_ERROR`) — an error, printed as one line ``error: …`` on stderr, never a
  traceback: bad input (unknown config key, bad value, a missing, corrupt or other-format
  checkpoint, a history part of another run, a run directory that exists or that another
  process is writing, ``--resume`` with an option that would change the run, settings whose
  linear algebra fails, a size that does not fit in memory) or a failed write (unwritable
  directory, full disk);
* 3 (:data:`EXIT_DIVERGED`) — the run is complete, but some robots diverged: one
  ``diverged: …`` line per variant says how many, when and why; the other robots'
  results, the checkpoint and the figures are written as usual;
* 130 / 143 — stopped by Ctrl-C (SIGINT) / SIGTERM at the end of the current chunk, with the
  checkpoint and logs written; ``--resume RUN_DIR`` continues. A Ctrl-C during start-up
  (imports) prints ``interrupted`` and exits with 130 too.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from ..errors import ConfigError
from ..experiments.config import (
    CONFIG_DIR,
    ExperimentConfig,
    apply_overrides,
    load_config,
)

__all__ = ["train_main", "eval_main", "parse_overrides", "TRAIN_DEFAULTS", "EXIT_ERROR", "EXIT_DIVERGED",
           "EXIT_SIGINT", "EXIT_SIGTERM"]

#: Overrides ``python -m train`` applies to a fresh run before the user's (none: the preset as written).
TRAIN_DEFAULTS: dict[str, object] = {}

EXIT_ERROR = 2
EXIT_DIVERGED = 3
EXIT_SIGINT = 128 + signal.SIGINT  # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``error: …``, exit 2) instead of usage + message."""

    def error(self, message):
        self.exit(EXIT_ERROR, f"error: {message} (see {self.prog} --help)\n")


def _presets() -> str:
    return ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.json"))) or "none found"


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE",
                   help="config overrides, e.g. periods=2 rhos=[0.5] symmetric=false (values are JSON or strings)")
    p.add_argument("--set", dest="set_", action="append", default=[], metavar="KEY=VALUE",
                   help="a config override (repeatable); same as a positional KEY=VALUE")
    p.add_argument("--device", choices=("cpu", "cuda", "auto"), help="torch device; auto = cuda where present")
    p.add_argument("--dtype", choices=("float64", "float32"), help="tensor dtype")
    p.add_argument("--seed", type=int, help="seed of every random draw")
    p.add_argument("--ray", nargs="?", const="env", metavar="local[:N]|ADDRESS",
                   help="run the simulations' shards on Ray: local:N starts Ray here with N workers, ADDRESS joins a "
                        "cluster (alone: $RAY_ADDRESS); needs the distributed extra")


def parse_overrides(items: list[str], base: ExperimentConfig | None = None) -> dict:
    """``["key=value", …]`` → ``{key: value}``, keys and values checked by :func:`apply_overrides`."""
    cfg = apply_overrides(base or ExperimentConfig(), items)
    keys = [item.split("=", 1)[0].strip().replace("-", "_") for item in items]
    return {k: getattr(cfg, k) for k in keys}


def _items(args) -> list[str]:
    items = list(args.overrides) + list(args.set_)
    for flag in ("device", "dtype", "seed"):
        value = getattr(args, flag)
        if value is not None:
            items.append(f"{flag}={value}")
    return items


def _one_line(err: BaseException) -> str:
    if isinstance(err, OSError) and err.strerror:
        where = f" {err.filename}" if err.filename else " the run's files"
        return f"cannot write or read{where}: {err.strerror}"
    text = " ".join(str(err).split())
    return text or type(err).__name__


def _quiet_writer_threads(args) -> None:
    """``threading.excepthook`` for the CLI: an ``OSError`` in a background writer thread (TensorBoard's,
    e.g. on a full disk) is not printed as a traceback; the main thread meets the same error on its next
    write or flush and reports it as one ``error:`` line."""
    if issubclass(args.exc_type, OSError):
        return
    _default_excepthook(args)


_default_excepthook = threading.excepthook


def _linalg_error(err: BaseException) -> bool:
    """Whether ``err`` is torch's ``LinAlgError`` (a singular or non-finite matrix; torch is not imported here)."""
    torch = sys.modules.get("torch")
    return torch is not None and isinstance(err, torch.linalg.LinAlgError)


def _guard(fn, argv) -> int:
    threading.excepthook = _quiet_writer_threads
    try:  # ConfigError and CheckpointError are ValueErrors
        return fn(argv)
    except (ValueError, OSError) as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return EXIT_ERROR
    except RuntimeError as err:
        if not _linalg_error(err):
            raise
        print(f"error: the linear algebra of these settings failed ({_one_line(err)}); a gain, weight or ρ is "
              f"too large or too small for float arithmetic (e.g. q_weight, rhos, gains)", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_SIGINT
    finally:
        threading.excepthook = _default_excepthook


# ------------------------------------------------------------------------------ train
def _train_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m train", description=(
        "Run the paper's simulation (Sec. 6): the adaptive fuzzy controller learns on-line while it tracks. "
        "Writes runs/<experiment>__<seed>__<time>/ with checkpoint.pt, config.json, TensorBoard events, "
        "fig4.png and learning.png."))
    p.add_argument("--config", metavar="NAME|PATH",
                   help=f"preset name ({_presets()}) or a JSON file; default: paper")
    _common(p)
    p.add_argument("--runs-dir", help="parent folder of new run directories (default: runs)")
    p.add_argument("--out", help="write into exactly this new run directory (it must not exist, or be empty) "
                                 "instead of a new one under --runs-dir")
    p.add_argument("--resume", metavar="RUN_DIR",
                   help="continue the run in RUN_DIR (or a checkpoint file), in that directory; only --set of "
                        "periods, checkpoint_every, device or engine may go with it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--chunk-steps", type=int, help="control steps per chunk, >= 1 (default about 1 s simulated)")
    p.add_argument("--max-chunks", type=int, help=argparse.SUPPRESS)  # test hook: stop as if interrupted
    return p


def _train(argv) -> int:
    from ..sim.sweep_ray import sweep_for
    from .train import resume_command, train

    args = _train_parser().parse_args(argv)
    items = _items(args)
    sweep = sweep_for(args.ray)
    if args.resume:
        clash = [flag for flag, value in (("--config", args.config), ("--out", args.out),
                                          ("--runs-dir", args.runs_dir)) if value is not None]
        if clash:
            raise ConfigError(f"--resume continues {args.resume} as it was configured, in its own directory; it "
                              f"cannot go with {' or '.join(clash)} (only --set periods=…, checkpoint_every=…, "
                              f"device=… or engine=… may change)")
        result = train(resume=args.resume, overrides=parse_overrides(items), progress=not args.no_progress,
                       chunk_steps=args.chunk_steps, max_chunks=args.max_chunks, echo=_echo,
                       sweep=sweep)
    else:
        cfg = load_config(args.config or "paper")
        defaults = [f"{k}={v}" for k, v in TRAIN_DEFAULTS.items()]
        cfg = apply_overrides(cfg, defaults + items)
        result = train(cfg, run_dir=args.out, runs_dir=args.runs_dir or "runs", progress=not args.no_progress,
                       chunk_steps=args.chunk_steps, max_chunks=args.max_chunks, echo=_echo, sweep=sweep)
    _train_summary(result)
    if result.interrupted is not None:
        name = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}.get(result.interrupted, "a stop request")
        print(f"stopped by {name} at control step {result.steps_done} of {result.total_steps}; "
              f"continue with: {resume_command(result.run_dir)}", file=sys.stderr)
        return EXIT_SIGTERM if result.interrupted == signal.SIGTERM else EXIT_SIGINT
    return EXIT_DIVERGED if bool(result.diverged.any()) else 0


def _echo(msg: str) -> None:
    print(msg, flush=True)


def _train_summary(r) -> None:
    d = r.run_dir
    print(f"run directory: {d}")
    print(f"  checkpoint:  {r.checkpoint}")
    print(f"  config:      {d / 'config.json'}")
    for name, path in r.figures.items():
        print(f"  {name + ':':<12} {path}")
    print(f"  tensorboard: tensorboard --logdir {d.parent}")
    groups = r.groups
    if r.last_period_rms is not None:
        for label, s in groups.items():
            ok = ~r.diverged[s]
            if not bool(ok.any()):
                print(f"  RMS e over the last period, {label}: — (every robot diverged)")
                continue
            vals = ", ".join(f"{v:.3e}" for v in r.last_period_rms[s][ok].mean(0).tolist())
            note = f" (mean of the {int(ok.sum())} robots that did not diverge)" if not bool(ok.all()) else ""
            print(f"  RMS e over the last period, {label}: [{vals}] rad{note}")
    state = "complete" if r.done else "incomplete"
    per = f", {1e3 * r.wall_per_step:.3f} ms per control step" if r.wall_per_step == r.wall_per_step else ""
    print(f"{state}: {r.steps_done}/{r.total_steps} control steps; simulation wall time {r.elapsed:.1f} s{per}")
    for line in divergence_lines(r):
        print(line)


def _reasons() -> dict[int, str]:
    """What each ``Divergence`` code means, for the summary line (limits: ``simulate``'s defaults)."""
    import inspect

    from ..sim.simulation import Divergence, simulate

    p = inspect.signature(simulate).parameters
    return {int(Divergence.NONFINITE_STATE): "non-finite state",
            int(Divergence.STATE_LIMIT): f"|q| > {p['q_limit'].default:g} rad or |q̇| > {p['qd_limit'].default:g} "
                                         f"rad/s (state limit)",
            int(Divergence.NONFINITE_TORQUE): "non-finite torque (singular gain D)",
            int(Divergence.FROZEN_ON_ENTRY): "frozen on entry"}


def divergence_lines(r) -> list[str]:
    """One ``diverged: …`` line per variant with diverged robots: how many, when (control step and
    time) and why."""
    lines = []
    cp, reasons = r.cfg.control_period, _reasons()
    for label, s in r.groups.items():
        div = r.diverged[s]
        k = int(div.sum())
        if not k:
            continue
        steps = r.diverged_step[s][div]
        first, last = int(steps.min()), int(steps.max())
        when = f"at control step {first} (t = {first * cp:.3f} s)" if first == last else \
            f"at control steps {first} to {last} (t = {first * cp:.3f} to {last * cp:.3f} s)"
        codes = r.diverged_reason[s][div].tolist()
        why = ", ".join(f"{reasons.get(c, f'code {c}')} ({codes.count(c)})" for c in sorted(set(codes)))
        lines.append(f"diverged: {k} of {div.numel()} robots of {label} {when}; why: {why}")
    return lines


def train_main(argv=None) -> int:
    """Entry point of ``python -m train`` and ``neurofuzzy-train``; returns the exit code."""
    return _guard(_train, sys.argv[1:] if argv is None else argv)


# ------------------------------------------------------------------------------ eval
def _eval_parser() -> argparse.ArgumentParser:
    from ..experiments.scenarios import SCENARIOS

    p = _Parser(prog="python -m eval", description=(
        "Run the evaluation scenarios against the baselines; write metrics.json, results.md, PNG figures and "
        "TensorBoard events (tb/, tags eval/<scenario>/<controller>/...)."))
    p.add_argument("--scenarios", nargs="+", default=None, metavar="NAME",
                   help=f"scenarios to run (default all: {', '.join(SCENARIOS)}; 'mujoco' only where the mujoco "
                        f"package is installed); commas also separate")
    p.add_argument("--checkpoint", metavar="RUN_DIR|FILE",
                   help="a training run whose controller the 'unseen' scenario starts from")
    p.add_argument("--out", help="output folder (default runs/eval__<time>)")
    p.add_argument("--quick", action="store_true", help="short runs and small batches (a smoke test, < 1 min)")
    p.add_argument("--keep-others", action="store_true",
                   help="rerun only --scenarios and keep the other scenarios already in --out's metrics.json; the "
                        "tables (and --update-readme) show them all")
    p.add_argument("--update-readme", metavar="README.md",
                   help="write the tables into the file by its markers: <!-- results-headline:start/end -->: "
                        "the headline table (and the results page docs/results.md beside it); "
                        "<!-- results:start/end -->: all of them")
    p.add_argument("--perturb", type=float, default=0.0, metavar="REL",
                   help="rerun every adaptive entry with its initial parameters perturbed by REL (relative, e.g. "
                        "1e-12) and report how far each metric moves (default 0: off)")
    _common(p)
    return p


def _eval(argv) -> int:
    from datetime import datetime

    from ..experiments.report.tables import update_readme
    from ..experiments.scenarios import SCENARIOS
    from ..sim.sweep_ray import sweep_for
    from .evaluate import evaluate_to, trained_from_checkpoint

    args = _eval_parser().parse_args(argv)
    if args.scenarios is None:
        import importlib.util

        names = list(SCENARIOS)
        if importlib.util.find_spec("mujoco") is None:
            names.remove("mujoco")
            print('note: skipping scenario mujoco: it needs the mujoco package (pip install -e ".[mujoco]")',
                  file=sys.stderr)
    else:
        names = [n.strip() for item in args.scenarios for n in item.split(",") if n.strip()]
        if not names:
            raise ConfigError(f"--scenarios {' '.join(args.scenarios)!r} names no scenario; give one or more of "
                              f"{', '.join(SCENARIOS)} (or leave --scenarios out for all)")
    overrides = parse_overrides(_items(args))
    if not (args.perturb == 0 or 0 < args.perturb < 1):
        raise ConfigError(f"--perturb must be 0 (off) or a relative size in (0, 1), e.g. 1e-12; got {args.perturb!r}")
    _check_eval_sizes(names, overrides, args.quick)
    if args.update_readme and not Path(args.update_readme).is_file():
        raise ConfigError(f"--update-readme: no file {args.update_readme}")
    trained = trained_from_checkpoint(args.checkpoint) if args.checkpoint else None
    if trained is not None and "unseen" not in names:
        print("note: --checkpoint is used by the 'unseen' scenario only, which is not selected", file=sys.stderr)
    if trained is not None and "unseen" in names:
        from .evaluate import checkpoint_mismatch

        why = checkpoint_mismatch(args.checkpoint, overrides)
        if why:
            print(f"note: {why}", file=sys.stderr)
    out = Path(args.out) if args.out else Path("runs") / f"eval__{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    report = evaluate_to(out, names, overrides, trained=trained, quick=args.quick,
                         echo=lambda msg: print(msg, file=sys.stderr, flush=True), sweep=sweep_for(args.ray),
                         keep_others=args.keep_others, perturb=args.perturb)
    print(report.markdown)
    print(f"metrics:     {report.metrics}")
    print(f"table:       {report.table}")
    for path in report.figures:
        print(f"figure:      {path}")
    print(f"tensorboard: tensorboard --logdir {report.tb_dir}")
    if args.update_readme:
        update_readme(args.update_readme, report.markdown)
        print(f"updated {args.update_readme}")
    return 0


def _check_eval_sizes(names, overrides: dict, quick: bool) -> None:
    """Each known scenario's run must fit in memory before anything runs (:mod:`neurofuzzy.app.sizes`)."""
    from ..experiments.scenarios import SCENARIOS, scenario_config
    from .evaluate import quick_overrides
    from .sizes import check_run

    for name in names:
        if name in SCENARIOS:
            check_run(scenario_config(name, quick_overrides(name, overrides) if quick else overrides))


def eval_main(argv=None) -> int:
    """Entry point of ``python -m eval`` and ``neurofuzzy-eval``; returns the exit code."""
    return _guard(_eval, sys.argv[1:] if argv is None else argv)
