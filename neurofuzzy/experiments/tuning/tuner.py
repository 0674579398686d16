"""The tuning of one controller: several tuner seeds, the choice on validation robots, range rounds.

One round: a study per tuner (sampler) seed, the same budget each, over the round's ranges
(:func:`~neurofuzzy.experiments.tuning.study.run_study`; study ``<base>-s<seed>-r<round>``).
Each seed's best trial is re-simulated on the **validation** robots (a training set of
:func:`~neurofuzzy.experiments.tuning.objective.training_setup` drawn from the validation seed:
≥ 100 000 like the training seed, and its draws disjoint from the training ones) with the same
objective; the seed with the lowest validation J is the round's choice (ties: the first seed).
Then the range check (:mod:`~neurofuzzy.experiments.tuning.ranges`) of the chosen parameters:
if a bound binds, it is widened and the next round runs (new studies over the wider ranges),
up to :data:`~neurofuzzy.experiments.tuning.ranges.MAX_ROUNDS` rounds. If a bound still binds
after the last round, the result says so (``ok`` false): the preset is still written, with
``range_check.ok = false``, and ``python -m tune`` ends with one ``error:`` line and exit 2.

:func:`preset_data` is a preset file's content; :func:`trial_records` the records of
``<controller>.trials.json`` (every finished trial of every tuner seed of the final round).
"""
from __future__ import annotations

import datetime
import math
import sys
from dataclasses import dataclass, replace
from typing import Callable, Sequence

import optuna
from optuna.trial import TrialState

from ..._version import __version__
from ...errors import ConfigError
from ..scenarios import scenario_config
from .objective import evaluate_batch, objective_definition, training_setup
from .ranges import EDGE, MAX_ROUNDS, WIDEN, binding, check_ranges, widen
from .spaces import SPACES, Param, build_batch, space_ranges
from .study import DRAWS, StudySettings, default_study_name, run_study

__all__ = ["SeedResult", "Tuning", "check_validation_seed", "validate", "choose", "tune_controller", "preset_data",
           "trial_records", "TRIAL_KEYS"]

#: The keys of one record of ``<controller>.trials.json``.
TRIAL_KEYS = ("tuner_seed", "number", "params", "objective", "e_last", "u_rms", "peak", "diverged")
_PARTS = ("e_last", "u_rms", "peak", "diverged")


@dataclass
class SeedResult:
    """One tuner seed's study of the final round, its best trial and that trial's validation scores."""

    tuner_seed: int
    study: optuna.Study
    validation: dict  # {"value", "e_last", "u_rms", "peak", "diverged"} on the validation robots


@dataclass
class Tuning:
    """The outcome of :func:`tune_controller`."""

    settings: StudySettings  # the first seed's (sampler_seed is per result)
    seeds: list[SeedResult]
    chosen: int  # index into seeds
    ranges: tuple[Param, ...]  # the final round's
    rounds: int
    check: dict  # check_ranges of the chosen parameters over the final ranges
    widened: dict  # parameter -> the sides widened over the rounds
    validation_seed: int
    validation_robots: int

    @property
    def ok(self) -> bool:
        return not binding(self.check)

    @property
    def best(self) -> optuna.trial.FrozenTrial:
        return self.seeds[self.chosen].study.best_trial


def check_validation_seed(seed: int, robots: int, validation_seed: int, validation_robots: int) -> None:
    """The validation draws must not overlap the training ones: seeds ``[s, s + robots)`` (c_u(0) and
    least-squares draws) and ``s + 1000`` (the robots' generator) of each set are disjoint."""
    def overlap(a, n, b, m):  # [a, a + n) and [b, b + m) meet
        return a < b + m and b < a + n

    clash = any(overlap(a, n, b, m) for a, n in ((seed, robots), (seed + 1000, 1))
                for b, m in ((validation_seed, validation_robots), (validation_seed + 1000, 1)))
    if isinstance(validation_seed, bool) or not isinstance(validation_seed, int) or clash:
        raise ConfigError(f"the validation seed {validation_seed!r} (robots {validation_robots}) shares draws with the "
                          f"training seed {seed} (robots {robots}): choose one at least "
                          f"{max(robots, validation_robots, 1001)} away")


def validate(settings: StudySettings, params: Sequence[dict], *, seed: int, robots: int,
             engine: str = "auto") -> list[dict]:
    """Each parameter set's objective and parts on ``robots`` validation robots drawn from ``seed``
    (one batched run; the training horizon and dtype)."""
    setup = training_setup(robots, settings.periods, seed, settings.dtype)
    s = evaluate_batch(setup, build_batch(settings.controller, setup, list(params), robots), len(params), robots,
                       engine=engine)
    return [{"value": float(s.value[i]), "e_last": float(s.e_last[i]), "u_rms": float(s.u_rms[i]),
             "peak": float(s.peak[i]), "diverged": int(s.diverged[i])} for i in range(len(params))]


def choose(validation: Sequence[dict]) -> int:
    """The index of the lowest validation J (a nan counts as +inf; ties: the first)."""
    vals = [v["value"] if math.isfinite(v["value"]) else math.inf for v in validation]
    return vals.index(min(vals))


def _round(settings, seeds, trials, ranges, round_, *, storage, base, engine, echo):
    """One round: a study per tuner seed over ``ranges``; returns the studies."""
    studies = []
    for seed in seeds:
        s = replace(settings, sampler_seed=seed).check()
        studies.append(run_study(s, trials, storage=storage, name=default_study_name(s, base, round_), engine=engine,
                                 echo=echo, ranges=ranges))
    return studies


def tune_controller(settings: StudySettings, tuner_seeds: Sequence[int], trials: int, *,
                    validation_seed: int, validation_robots: int, storage: str | None = None,
                    base: str | None = None, engine: str = "auto", max_rounds: int = MAX_ROUNDS,
                    echo: Callable[[str], None] | None = None) -> Tuning:
    """Tune ``settings.controller`` with every seed of ``tuner_seeds`` (``trials`` each), choose on the
    validation robots and widen binding bounds for up to ``max_rounds`` rounds (module docstring)."""
    seeds = list(dict.fromkeys(int(x) for x in tuner_seeds))
    if not seeds:
        raise ConfigError("need at least one tuner seed")
    check_validation_seed(settings.seed, settings.robots, validation_seed, validation_robots)
    ranges, widened = space_ranges(settings.controller), {}
    for round_ in range(max_rounds):
        studies = _round(settings, seeds, trials, ranges, round_, storage=storage, base=base, engine=engine,
                         echo=echo)
        val = validate(settings, [st.best_trial.params for st in studies], seed=validation_seed,
                       robots=validation_robots, engine=engine)
        chosen = choose(val)
        check = check_ranges(studies[chosen].best_trial.params, ranges)
        if not binding(check) or round_ == max_rounds - 1:
            break
        for k in binding(check):
            widened.setdefault(k, []).append(check[k]["side"])
        if echo is not None:
            echo(f"{settings.controller}: round {round_} binds at {', '.join(binding(check))}: widening by {WIDEN:g}")
        ranges = widen(ranges, check)
    return Tuning(settings, [SeedResult(seed, st, v) for seed, st, v in zip(seeds, studies, val)], chosen,
                  tuple(ranges), round_ + 1, check, widened, validation_seed, validation_robots)


def _training(trial) -> dict:
    return {"value": trial.value, **{k: trial.user_attrs.get(k) for k in _PARTS}}


def training_q_weight() -> float:
    """``Q = q_weight I`` of eq. (18) on the training set (the fuzzy preset's ρ = rho_factor · γ*)."""
    return float(scenario_config("montecarlo").q_weight)


def preset_data(tuning: Tuning, *, storage: str | None, command: str) -> dict:
    """The preset file's content: the chosen seed's best trial (its ``params`` and training
    ``objective``), every tuner seed's best with its training and validation objective, the
    range check, and the study settings (see :mod:`neurofuzzy.experiments.tuning.presets`)."""
    st, settings = tuning.seeds[tuning.chosen].study, tuning.settings
    best, space = tuning.best, SPACES[settings.controller]
    complete = len(st.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    return {
        "controller": settings.controller, "label": space.label, "params": dict(best.params),
        "constructor": space.constructor, "q_weight": training_q_weight(),
        "objective": {**_training(best), "definition": objective_definition()},
        "validation": {"seed": tuning.validation_seed, "robots": tuning.validation_robots,
                       "chosen_tuner_seed": tuning.seeds[tuning.chosen].tuner_seed,
                       **tuning.seeds[tuning.chosen].validation},
        "tuner_seeds": [{"tuner_seed": r.tuner_seed, "study": r.study.study_name, "best_trial": r.study.best_trial.number,
                         "params": dict(r.study.best_trial.params), "training": _training(r.study.best_trial),
                         "validation": r.validation} for r in tuning.seeds],
        "range_check": {"ok": tuning.ok, "edge": EDGE, "widen": WIDEN, "rounds": tuning.rounds,
                        "max_rounds": MAX_ROUNDS,
                        "params": {k: {"position": c["position"], "range": c["range"], "side": c["side"],
                                       "at_floor": c["at_floor"], "widened": tuning.widened.get(k, [])}
                                   for k, c in tuning.check.items()}},
        "study": {"name": st.study_name, "storage": storage or "memory", "sampler": settings.sampler,
                  "sampler_seed": tuning.seeds[tuning.chosen].tuner_seed, "draws": DRAWS, "trials": complete,
                  "batch": settings.batch, "best_trial": best.number, "training_seed": settings.seed,
                  "robots": settings.robots, "periods": settings.periods, "dtype": settings.dtype,
                  "space": {p.name: [p.low, p.high] for p in tuning.ranges}},
        "command": command,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "versions": {"neurofuzzy": __version__, "optuna": optuna.__version__, "python": sys.version.split()[0]},
    }


def trial_records(tuning: Tuning) -> list[dict]:
    """Every finished trial of every tuner seed's final-round study, as ``{tuner_seed, number, params,
    objective, e_last, u_rms, peak, diverged}`` (:data:`TRIAL_KEYS`; ``objective`` is the training J)."""
    out = []
    for r in tuning.seeds:
        for t in r.study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
            out.append({"tuner_seed": r.tuner_seed, "number": t.number, "params": dict(t.params),
                        "objective": t.value, **{k: t.user_attrs.get(k) for k in _PARTS}})
    return out
