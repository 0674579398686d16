"""Command line of ``python -m tune`` / ``neurofuzzy-tune``: parse, run the studies, write presets.

Exit codes: 0 done; 2 an error (one ``error: …`` line on stderr: bad input, a study stored with
other settings, an unwritable storage or folder, or a tuned value still in the outer 5 % of its
range after the last round: its preset is written with ``range_check.ok = false`` and the line
names it); 130 Ctrl-C, after which every finished trial is kept in the storage and the line
printed says how to resume.
"""
from __future__ import annotations

import argparse
import math
import shlex
import sys

from ..errors import ConfigError
from ..experiments.config import SEED_LIMIT
from ..experiments.tuning.objective import TUNING_SEED_MIN
from ..experiments.tuning.ranges import MAX_ROUNDS, binding, position
from ..experiments.tuning.spaces import CONTROLLERS
from .cli import EXIT_ERROR, EXIT_SIGINT, _one_line, _Parser

__all__ = ["tune_main", "DEFAULT_STORAGE", "presets_table", "spaces_table"]

DEFAULT_STORAGE = "sqlite:///runs/tuning.db"
#: Default seed of the validation robots (the training seed's default is 100 000).
VALIDATION_SEED = 200_000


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
    p.add_argument("--tuner-seeds", type=int, nargs="+", default=[0, 1, 2], metavar="SEED",
                   help="sampler seeds, one study each at the same budget (default 0 1 2)")
    p.add_argument("--validation-seed", type=int, default=VALIDATION_SEED,
                   help=f"seed of the validation robots that choose among the tuner seeds' bests, >= "
                        f"{TUNING_SEED_MIN} and apart from --seed (default {VALIDATION_SEED})")
    p.add_argument("--validation-robots", type=int, help="validation robots (default: --robots)")
    p.add_argument("--max-rounds", type=int, default=MAX_ROUNDS,
                   help=f"range rounds: a bound the best sits against is widened and the studies rerun "
                        f"(default {MAX_ROUNDS})")
    p.add_argument("--storage", default=DEFAULT_STORAGE,
                   help=f"Optuna storage URL (default {DEFAULT_STORAGE}; a study there resumes)")
    p.add_argument("--memory", action="store_true", help="keep the study in memory only (nothing resumes)")
    p.add_argument("--study", help="study base name (one controller only; default <controller>-<sampler>); the "
                                   "studies are <base>-s<tuner seed>-r<round>")
    p.add_argument("--preset-dir", metavar="DIR",
                   help="write DIR/<controller>.json (the chosen trial) and DIR/<controller>.trials.json (every trial)")
    p.add_argument("--engine", default="auto", help="simulation engine (default auto: numba on the CPU)")
    p.add_argument("--show", nargs="?", const="", metavar="DIR",
                   help="print the table of tuned presets in DIR (default the package's) and exit")
    p.add_argument("--spaces", action="store_true", help="print the search spaces and exit")
    return p


def _fmt(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def presets_table(directory=None) -> str:
    """Markdown table of the tuned presets in ``directory`` (default the package's). Each value is
    followed by its position in its log-uniform range (0: the low end, 1: the high end)."""
    from ..experiments.tuning.presets import load_preset, preset_names

    names = preset_names(directory)
    if not names:
        raise ConfigError(f"no tuned presets in {directory or 'the package'}")
    rows = ["| controller | tuned values (position in range) | J | last-period RMS e (rad) | whole-run RMS u (N m) | peak u (N m) | "
            "diverged robots | validation J (tuner seeds: min–max) | range check (rounds) | trials | "
            "study (sampler, seed) | date |", "|---|---|---:|---:|---:|---:|---:|---:|---|---:|---|---|"]
    for name in names:
        pr = load_preset(name, directory)
        o, s, d = pr.data["objective"], pr.data["study"], pr.data
        space = s.get("space", {})
        values = ", ".join(f"{k} = {v:.3g}" + (f" ({position(v, *space[k]):.2f})" if k in space else "")
                           for k, v in pr.params.items())
        seeds = [r["validation"]["value"] for r in d.get("tuner_seeds", [])]
        val = (f"{_fmt(d['validation']['value'])} ({_fmt(min(seeds))}–{_fmt(max(seeds))})" if seeds else "—")
        rc = d.get("range_check")
        check = "—" if rc is None else f"{'ok' if rc['ok'] else 'BINDS'} ({rc['rounds']})"
        rows.append(f"| {pr.label} | {values} | {_fmt(o['value'])} | {_fmt(o['e_last'])} | {_fmt(o['u_rms'])} | "
                    f"{_fmt(o['peak'])} | {o['diverged']} of {s['robots']} | {val} | {check} | {s['trials']} | "
                    f"{s['name']} ({s['sampler']}, {s['sampler_seed']}) | {pr.data['date'][:10]} |")
    return "\n".join(rows)


def spaces_table() -> str:
    """Markdown table of every controller's first-round search space."""
    from ..experiments.tuning.spaces import SPACES, space_ranges

    rows = ["| controller | parameter | low | high | meaning |", "|---|---|---:|---:|---|"]
    for name, space in SPACES.items():
        for p in space_ranges(name):
            rows.append(f"| `{name}` | `{p.name}` | {p.low:.4g} | {p.high:.4g} | {p.doc} |")
    return "\n".join(rows)


def _check_args(args) -> list[str]:
    """The controllers to tune, after refusing bad input (``ConfigError``, one line)."""
    names = list(CONTROLLERS) if args.controller == ["all"] else args.controller
    unknown = [n for n in names if n not in CONTROLLERS]
    if unknown:
        raise ConfigError(f"unknown controller(s) {unknown}; choose from {list(CONTROLLERS)} or all")
    if args.study and len(names) != 1:
        raise ConfigError("--study names one study: give exactly one --controller with it")
    if args.trials < 1 or args.batch < 1 or args.robots < 1:
        raise ConfigError(f"--trials, --batch and --robots must be >= 1, got {args.trials}, {args.batch}, "
                          f"{args.robots}")
    if args.validation_robots is not None and args.validation_robots < 1 or args.max_rounds < 1:
        raise ConfigError(f"--validation-robots and --max-rounds must be >= 1, got {args.validation_robots}, "
                          f"{args.max_rounds}")
    if any(x < 0 for x in args.tuner_seeds):
        raise ConfigError(f"--tuner-seeds must be >= 0, got {args.tuner_seeds}")
    for flag, seed in (("--seed", args.seed), ("--validation-seed", args.validation_seed)):
        if seed < TUNING_SEED_MIN:
            raise ConfigError(f"{flag} must be >= {TUNING_SEED_MIN} (seeds 0-99999 are the evaluation's), got {seed}")
    if not (math.isfinite(args.periods) and args.periods > 0):
        raise ConfigError(f"--periods must be a finite positive number, got {args.periods!r}")
    if max(args.seed, args.validation_seed) + max(args.robots, args.validation_robots or 0) + 1000 >= SEED_LIMIT:
        raise ConfigError(f"--seed {args.seed} is out of range: the training seeds seed … seed + robots - 1 must lie "
                          f"below 2**61")
    from ..experiments.tuning.tuner import check_validation_seed
    from ..sim.engines import ENGINE_NAMES
    from .sizes import check_tune

    check_tune(args.batch, args.robots, args.periods)
    check_tune(len(args.tuner_seeds), args.validation_robots or args.robots, args.periods)  # the validation run
    check_validation_seed(args.seed, args.robots, args.validation_seed, args.validation_robots or args.robots)
    if args.engine not in ENGINE_NAMES:
        raise ConfigError(f"--engine {args.engine!r} is not allowed; choose one of {list(ENGINE_NAMES)}")
    return names


def _report(name: str, tuning) -> None:
    """One line per tuner seed, the choice and the range check, on stdout."""
    for i, r in enumerate(tuning.seeds):
        best = r.study.best_trial
        values = ", ".join(f"{k} = {v:.4g}" for k, v in best.params.items())
        mark = " <- chosen" if i == tuning.chosen else ""
        print(f"{name}: tuner seed {r.tuner_seed}: J = {best.value:.4g} (trial {best.number} of study "
              f"{r.study.study_name!r}), validation J = {r.validation['value']:.4g}: {values}{mark}")
    where = ", ".join(f"{k} {c['position']:.2f}" + (" (at floor)" if c["at_floor"] else "")
                      for k, c in tuning.check.items())
    print(f"{name}: range check after {tuning.rounds} round(s): {'ok' if tuning.ok else 'BINDS'}: {where}")


def _tune(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    if args.show is not None:
        print(presets_table(args.show or None))
        return 0
    if args.spaces:
        print(spaces_table())
        return 0
    names = _check_args(args)

    import optuna

    from ..experiments.tuning.presets import save_preset, save_trials
    from ..experiments.tuning.study import StudySettings
    from ..experiments.tuning.tuner import preset_data, trial_records, tune_controller

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = None if args.memory else args.storage
    command = "python -m tune " + shlex.join(argv)
    still_binding = []
    for name in names:
        settings = StudySettings(name, robots=args.robots, periods=args.periods, seed=args.seed, dtype=args.dtype,
                                 sampler=args.sampler, sampler_seed=args.tuner_seeds[0], batch=args.batch).check()
        try:
            tuning = tune_controller(settings, args.tuner_seeds, args.trials, validation_seed=args.validation_seed,
                                     validation_robots=args.validation_robots or args.robots, storage=storage,
                                     base=args.study, engine=args.engine, max_rounds=args.max_rounds,
                                     echo=lambda msg: print(msg, file=sys.stderr, flush=True))
        except KeyboardInterrupt:
            if storage is None:
                print("interrupted: the study was in memory (--memory), nothing is kept", file=sys.stderr)
            else:
                print(f"interrupted: every finished trial of the studies of {name!r} is kept in {storage}; "
                      f"resume with: {command}", file=sys.stderr)
            return EXIT_SIGINT
        _report(name, tuning)
        if not tuning.ok:
            still_binding.append(f"{name} ({', '.join(binding(tuning.check))})")
        if args.preset_dir:
            print(f"preset: {save_preset(preset_data(tuning, storage=storage, command=command), args.preset_dir)}")
            print(f"trials: {save_trials(name, trial_records(tuning), args.preset_dir)}")
    if still_binding:
        raise ConfigError(f"still in the outer 5 % of its range after {args.max_rounds} round(s): "
                          f"{'; '.join(still_binding)}" + (" (presets written with range_check.ok = false)"
                                                            if args.preset_dir else ""))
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
