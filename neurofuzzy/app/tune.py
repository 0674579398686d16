"""Command line of ``python -m tune`` / ``neurofuzzy-tune``: parse, run the studies, write presets.

Exit codes: 0 done; 2 an error (one ``error: …`` line on stderr: bad input, a study stored with
other settings, an unwritable storage or folder); 130 Ctrl-C, after which every finished trial
is kept in the storage and the line printed says how to resume.
"""
from __future__ import annotations

import argparse
import math
import shlex
import sys

from ..errors import ConfigError
from ..experiments.config import SEED_LIMIT
from ..experiments.tuning.objective import TUNING_SEED_MIN
from ..experiments.tuning.spaces import CONTROLLERS
from .cli import EXIT_ERROR, EXIT_SIGINT, _one_line, _Parser

__all__ = ["tune_main", "DEFAULT_STORAGE", "presets_table", "spaces_table"]

DEFAULT_STORAGE = "sqlite:///runs/tuning.db"


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m tune", description=(
        "Tune controllers on a training set of uncertain robots with Optuna (one objective and one trial budget "
        "for every controller) and write the best values as preset files."))
    p.add_argument("--controller", nargs="+", default=["all"], metavar="NAME",
                   help=f"controllers to tune: {', '.join(CONTROLLERS)} or all (default)")
    p.add_argument("--trials", type=int, default=128, help="finished trials per study, the budget (default 128)")
    p.add_argument("--batch", type=int, default=16, help="trials per batched run (default 16)")
    p.add_argument("--robots", type=int, default=8, help="training robots per trial (default 8)")
    p.add_argument("--periods", type=float, default=4.0, help="tuning horizon in trajectory periods (default 4)")
    p.add_argument("--seed", type=int, default=TUNING_SEED_MIN,
                   help=f"seed of the training draws, >= {TUNING_SEED_MIN} (default {TUNING_SEED_MIN})")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64", help="default float64")
    p.add_argument("--sampler", choices=("tpe", "cmaes"), default="tpe", help="default tpe")
    p.add_argument("--sampler-seed", type=int, default=0, help="the sampler's seed (default 0)")
    p.add_argument("--storage", default=DEFAULT_STORAGE,
                   help=f"Optuna storage URL (default {DEFAULT_STORAGE}; a study there resumes)")
    p.add_argument("--memory", action="store_true", help="keep the study in memory only (nothing resumes)")
    p.add_argument("--study", help="study name (one controller only; default <controller>-<sampler>-s<sampler seed>)")
    p.add_argument("--preset-dir", metavar="DIR", help="write DIR/<controller>.json for each study's best trial")
    p.add_argument("--engine", default="auto", help="simulation engine (default auto: numba on the CPU)")
    p.add_argument("--show", nargs="?", const="", metavar="DIR",
                   help="print the table of tuned presets in DIR (default the package's) and exit")
    p.add_argument("--spaces", action="store_true", help="print the search spaces and exit")
    return p


def _fmt(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def _position(value: float, low: float, high: float) -> float:
    """Where ``value`` lies in its log-uniform range: 0 at ``low``, 1 at ``high``."""
    return math.log(value / low) / math.log(high / low)


def presets_table(directory=None) -> str:
    """Markdown table of the tuned presets in ``directory`` (default the package's). Each value is
    followed by its position in its log-uniform range (0: the low end, 1: the high end)."""
    from ..experiments.tuning.presets import load_preset, preset_names

    names = preset_names(directory)
    if not names:
        raise ConfigError(f"no tuned presets in {directory or 'the package'}")
    rows = ["| controller | tuned values (position in range) | J | last-period RMS e (rad) | whole-run RMS u (N m) | peak u (N m) | "
            "diverged robots | trials | study (sampler, seed) | date |", "|---|---|---:|---:|---:|---:|---:|---:|---|---|"]
    for name in names:
        pr = load_preset(name, directory)
        o, s = pr.data["objective"], pr.data["study"]
        space = s.get("space", {})
        values = ", ".join(f"{k} = {v:.3g}" + (f" ({_position(v, *space[k]):.2f})" if k in space else "")
                           for k, v in pr.params.items())
        rows.append(f"| {pr.label} | {values} | {_fmt(o['value'])} | {_fmt(o['e_last'])} | {_fmt(o['u_rms'])} | "
                    f"{_fmt(o['peak'])} | {o['diverged']} of {s['robots']} | {s['trials']} | "
                    f"{s['name']} ({s['sampler']}, {s['sampler_seed']}) | {pr.data['date'][:10]} |")
    return "\n".join(rows)


def spaces_table() -> str:
    """Markdown table of every controller's search space (ρ's floor for the training setup's gains)."""
    from ..experiments.tuning.objective import training_setup
    from ..experiments.tuning.spaces import SPACES, space_ranges

    setup = training_setup(1, 1.0)
    rows = ["| controller | parameter | low | high | meaning |", "|---|---|---:|---:|---|"]
    for name, space in SPACES.items():
        for p in space_ranges(name, setup):
            rows.append(f"| `{name}` | `{p.name}` | {p.low:.4g} | {p.high:.4g} | {p.doc} |")
    return "\n".join(rows)


def _tune(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.show is not None:
        print(presets_table(args.show or None))
        return 0
    if args.spaces:
        print(spaces_table())
        return 0
    names = list(CONTROLLERS) if args.controller == ["all"] else args.controller
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise ConfigError(f"unknown controller(s) {unknown}; choose from {list(CONTROLLERS)} or all")
    if args.study and len(names) != 1:
        raise ConfigError("--study names one study: give exactly one --controller with it")
    if args.trials < 1 or args.batch < 1 or args.robots < 1:
        raise ConfigError(f"--trials, --batch and --robots must be >= 1, got {args.trials}, {args.batch}, "
                          f"{args.robots}")
    if args.seed < TUNING_SEED_MIN:
        raise ConfigError(f"--seed must be >= {TUNING_SEED_MIN} (seeds 0-99999 are the evaluation's), got {args.seed}")
    if not (math.isfinite(args.periods) and args.periods > 0):
        raise ConfigError(f"--periods must be a finite positive number, got {args.periods!r}")
    if args.seed + args.robots - 1 >= SEED_LIMIT:
        raise ConfigError(f"--seed {args.seed} is out of range: the training seeds seed … seed + robots - 1 must lie "
                          f"below 2**61")
    from ..sim.engines import ENGINE_NAMES
    from .sizes import check_tune

    check_tune(args.batch, args.robots, args.periods)

    if args.engine not in ENGINE_NAMES:
        raise ConfigError(f"--engine {args.engine!r} is not allowed; choose one of {list(ENGINE_NAMES)}")

    import optuna

    from ..experiments.tuning.presets import save_preset
    from ..experiments.tuning.study import (
        StudySettings,
        default_study_name,
        preset_data,
        run_study,
    )

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = None if args.memory else args.storage
    command = "python -m tune " + shlex.join(argv)
    for name in names:
        settings = StudySettings(name, robots=args.robots, periods=args.periods, seed=args.seed, dtype=args.dtype,
                                 sampler=args.sampler, sampler_seed=args.sampler_seed, batch=args.batch).check()
        study_name = args.study or default_study_name(settings)
        try:
            study = run_study(settings, args.trials, storage=storage, name=study_name, engine=args.engine,
                              echo=lambda msg: print(msg, file=sys.stderr, flush=True))
        except KeyboardInterrupt:
            if storage is None:
                print("interrupted: the study was in memory (--memory), nothing is kept", file=sys.stderr)
            else:
                print(f"interrupted: every finished trial of study {study_name!r} is kept in {storage}; "
                      f"resume with: {command}", file=sys.stderr)
            return EXIT_SIGINT
        best = study.best_trial
        values = ", ".join(f"{k} = {v:.4g}" for k, v in best.params.items())
        print(f"{name}: best J = {best.value:.4g} (trial {best.number} of study {study_name!r}): {values}")
        if args.preset_dir:
            path = save_preset(preset_data(study, settings, storage=storage, command=command), args.preset_dir)
            print(f"preset: {path}")
    return 0


def tune_main(argv=None) -> int:
    """Entry point of ``python -m tune`` and ``neurofuzzy-tune``; returns the exit code."""
    try:  # ConfigError is a ValueError
        return _tune(sys.argv[1:] if argv is None else list(argv))
    except (ValueError, OSError, ImportError) as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_SIGINT
