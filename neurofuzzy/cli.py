"""Command lines of ``python -m train`` / ``neurofuzzy-train`` and ``python -m eval`` / ``neurofuzzy-eval``.

They only parse arguments, build the config and call :func:`neurofuzzy.training.train`
or :func:`neurofuzzy.evaluation.evaluate_to`. Bad input (unknown config key, bad value,
missing or corrupt checkpoint, unwritable output directory) is one line ``error: …`` on
stderr and exit code 2, never a traceback. Ctrl-C (SIGINT) or SIGTERM during training
stops at the end of the current chunk with the checkpoint and logs written (exit 130 /
143); ``--resume RUN_DIR`` continues.
"""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from .config import CONFIG_DIR, ExperimentConfig, apply_overrides, load_config

__all__ = ["train_main", "eval_main", "parse_overrides", "TRAIN_DEFAULTS"]

#: Overrides ``python -m train`` applies to a fresh run before the user's (none: the preset as written).
TRAIN_DEFAULTS: dict[str, object] = {}

EXIT_BAD_INPUT = 2
EXIT_SIGINT = 128 + signal.SIGINT  # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (``error: …``, exit 2) instead of usage + message."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"error: {message} (see {self.prog} --help)\n")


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
        where = f" {err.filename}" if err.filename else ""
        return f"cannot write or read{where}: {err.strerror}"
    text = " ".join(str(err).split())
    return text or type(err).__name__


def _guard(fn, argv) -> int:
    try:  # ConfigError and CheckpointError are ValueErrors
        return fn(argv)
    except (ValueError, OSError) as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_SIGINT


# ------------------------------------------------------------------------------ train
def _train_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m train", description=(
        "Run the paper's simulation (Sec. 6): the adaptive fuzzy controller learns on-line while it tracks. "
        "Writes runs/<experiment>__<seed>__<time>/ with checkpoint.pt, config.json, TensorBoard events, "
        "fig4.png and learning.png."))
    p.add_argument("--config", default="paper", metavar="NAME|PATH",
                   help=f"preset name ({_presets()}) or a JSON file; default: paper")
    _common(p)
    p.add_argument("--runs-dir", default="runs", help="parent folder of new run directories (default: runs)")
    p.add_argument("--out", help="write into exactly this run directory instead of a new one under --runs-dir")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR (or a checkpoint file)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--chunk-steps", type=int, help="control steps per chunk (default about 1 s simulated)")
    p.add_argument("--max-chunks", type=int, help=argparse.SUPPRESS)  # test hook: stop as if interrupted
    return p


def _train(argv) -> int:
    from .sweep_ray import sweep_for
    from .training import train

    args = _train_parser().parse_args(argv)
    items = _items(args)
    sweep = sweep_for(args.ray)
    if args.resume:
        result = train(resume=args.resume, run_dir=args.out, overrides=parse_overrides(items),
                       progress=not args.no_progress, chunk_steps=args.chunk_steps, max_chunks=args.max_chunks,
                       echo=_echo, sweep=sweep)
    else:
        cfg = load_config(args.config)
        defaults = [f"{k}={v}" for k, v in TRAIN_DEFAULTS.items()]
        cfg = apply_overrides(cfg, defaults + items)
        result = train(cfg, run_dir=args.out, runs_dir=args.runs_dir, progress=not args.no_progress,
                       chunk_steps=args.chunk_steps, max_chunks=args.max_chunks, echo=_echo, sweep=sweep)
    _train_summary(result)
    if result.interrupted is not None:
        name = {signal.SIGINT: "SIGINT", signal.SIGTERM: "SIGTERM"}.get(result.interrupted, "a stop request")
        print(f"stopped by {name} at control step {result.steps_done} of {result.total_steps}; "
              f"continue with: python -m train --resume {result.run_dir}", file=sys.stderr)
        return EXIT_SIGTERM if result.interrupted == signal.SIGTERM else EXIT_SIGINT
    return 0


def _echo(msg: str) -> None:
    print(msg, flush=True)


def _train_summary(r) -> None:
    from .metrics import last_period_rms

    d = r.run_dir
    print(f"run directory: {d}")
    print(f"  checkpoint:  {r.checkpoint}")
    print(f"  config:      {d / 'config.json'}")
    for name, path in r.figures.items():
        print(f"  {name + ':':<12} {path}")
    print(f"  tensorboard: tensorboard --logdir {d.parent}")
    h = r.history
    if h.get("t") is not None and h["t"].numel():
        rms = last_period_rms(h["e"], h["t"], 8.0)  # (B, n)
        k = r.cfg.batch
        for i, label in enumerate(r.labels):
            vals = ", ".join(f"{v:.3e}" for v in rms[i * k:(i + 1) * k].mean(0).tolist())
            print(f"  RMS e over the last period, {label}: [{vals}] rad")
    state = "complete" if r.done else "incomplete"
    per = f", {1e3 * r.wall_per_step:.3f} ms per control step" if r.wall_per_step == r.wall_per_step else ""
    print(f"{state}: {r.steps_done}/{r.total_steps} control steps; simulation wall time {r.elapsed:.1f} s{per}")


def train_main(argv=None) -> int:
    """Entry point of ``python -m train`` and ``neurofuzzy-train``; returns the exit code."""
    return _guard(_train, sys.argv[1:] if argv is None else argv)


# ------------------------------------------------------------------------------ eval
def _eval_parser() -> argparse.ArgumentParser:
    from .experiments import SCENARIOS

    p = _Parser(prog="python -m eval", description=(
        "Run the evaluation scenarios against the baselines; write metrics.json, results.md, PNG figures and "
        "TensorBoard events (tb/, tags eval/<scenario>/<controller>/...)."))
    p.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), metavar="NAME",
                   help=f"scenarios to run (default all: {', '.join(SCENARIOS)}); commas also separate")
    p.add_argument("--checkpoint", metavar="RUN_DIR|FILE",
                   help="a training run whose controller the 'unseen' scenario starts from")
    p.add_argument("--out", help="output folder (default runs/eval__<time>)")
    p.add_argument("--quick", action="store_true", help="short runs and small batches (a smoke test, < 1 min)")
    p.add_argument("--update-readme", metavar="README.md",
                   help="replace the text between <!-- results:start --> and <!-- results:end --> with the tables")
    _common(p)
    return p


def _eval(argv) -> int:
    from datetime import datetime

    from .evaluation import evaluate_to, trained_from_checkpoint, update_readme
    from .sweep_ray import sweep_for

    args = _eval_parser().parse_args(argv)
    names = [n for item in args.scenarios for n in item.split(",") if n]
    overrides = parse_overrides(_items(args))
    if args.update_readme and not Path(args.update_readme).is_file():
        raise ValueError(f"--update-readme: no file {args.update_readme}")
    trained = trained_from_checkpoint(args.checkpoint) if args.checkpoint else None
    if trained is not None and "unseen" not in names:
        print("note: --checkpoint is used by the 'unseen' scenario only, which is not selected", file=sys.stderr)
    if trained is not None and "unseen" in names:
        from .evaluation import checkpoint_mismatch

        why = checkpoint_mismatch(args.checkpoint, overrides)
        if why:
            print(f"note: {why}", file=sys.stderr)
    out = Path(args.out) if args.out else Path("runs") / f"eval__{datetime.now().strftime('%Y%m%d-%H%M%S')}"
    report = evaluate_to(out, names, overrides, trained=trained, quick=args.quick,
                         echo=lambda msg: print(msg, file=sys.stderr, flush=True), sweep=sweep_for(args.ray))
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


def eval_main(argv=None) -> int:
    """Entry point of ``python -m eval`` and ``neurofuzzy-eval``; returns the exit code."""
    return _guard(_eval, sys.argv[1:] if argv is None else argv)
