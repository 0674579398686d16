"""Optuna studies over the search spaces, batch by batch (ask/tell): each batch of trials is one
batched run (:func:`~neurofuzzy.experiments.tuning.objective.evaluate_batch`), so ``T`` trials on ``R``
robots cost one simulation of ``T·R`` elements.

* Samplers: TPE (default; Optuna's defaults: multivariate, constant liar, so the trials of one
  batch spread out) or CMA-ES (population = the batch, at least 4, so one batch is one generation; needs
  the ``cmaes`` package, in the ``tune`` extra). Both seeded, batch by batch: each batch's sampler is
  made afresh with a seed drawn from (sampler seed, finished trials) (:func:`batch_sampler`), so the
  same seed and the same history give the same trials.
* Storage: an Optuna storage URL (``sqlite:///runs/tuning.db``, the CLI's default) or ``None``
  for memory. SQLite commits every trial as it is told, so an interrupted study keeps every
  finished trial; rerunning the same study continues it up to ``trials`` finished trials. A
  batch cut short (Ctrl-C, an error) is told as failed and not counted. With TPE a study stopped
  and rerun with the same command ends with the trials of one run straight through (each batch's
  seed and size depend only on the finished trials), unless the stop fell while a batch's values
  were being told (its told trials then count and move the later batches' boundaries), or the
  rerun asks for another ``trials``; CMA-ES also mixes each trial's number, failed ones counted,
  into its draws, so after a batch cut short it goes on with valid but other draws.
* One process per study: with a SQLite storage the study is locked (:func:`_study_lock`, a lock
  file ``<db>.<study>.lock`` beside the database, held while :func:`run_study` runs; the
  database's own ``<db>.lock`` while a study is created or opened), so a second ``tune`` of
  the same study is refused with one line naming the process that runs it, instead of marking
  that process's running trials as failed; two studies of one database run side by side.
  Other storages (a database server) are not locked.
* Every study stores what defines its objective (controller, training seed, robots, horizon,
  dtype, search space, objective constants) and the seeding scheme (``DRAWS``) as user
  attributes; resuming a study with other settings, or one begun under another scheme, is refused.
"""
from __future__ import annotations

import contextlib
import json
import math
import urllib.parse
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import optuna
from optuna.trial import TrialState

from ..._files import hold_lock
from ...errors import ConfigError
from .objective import (
    TUNING_SEED_MIN,
    evaluate_batch,
    objective_definition,
    training_setup,
)
from .spaces import SPACES, build_batch, space_ranges

__all__ = ["SAMPLERS", "StudySettings", "make_sampler", "batch_sampler", "open_study", "run_study",
           "default_study_name"]

#: How a study's draws are seeded (stored with it: a study begun under another scheme is not resumed).
DRAWS = "each batch: a sampler seeded from SeedSequence((sampler seed, finished trials))"

SAMPLERS = ("tpe", "cmaes")


@dataclass(frozen=True)
class StudySettings:
    """What defines a study (stored in it, checked on resume)."""

    controller: str
    robots: int = 8
    periods: float = 4.0
    seed: int = TUNING_SEED_MIN
    dtype: str = "float64"
    sampler: str = "tpe"
    sampler_seed: int = 0
    batch: int = 16

    def check(self) -> "StudySettings":
        if self.controller not in SPACES:
            raise ConfigError(f"unknown controller {self.controller!r}; choose from {list(SPACES)}")
        if self.sampler not in SAMPLERS:
            raise ConfigError(f"unknown sampler {self.sampler!r}; choose from {list(SAMPLERS)}")
        for name in ("robots", "batch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{name} must be a positive int, got {v!r}")
        if not (isinstance(self.periods, (int, float)) and math.isfinite(self.periods) and self.periods > 0):
            raise ConfigError(f"periods must be a finite positive number, got {self.periods!r}")
        if self.dtype not in ("float64", "float32"):
            raise ConfigError(f"dtype must be 'float64' or 'float32', got {self.dtype!r}")
        if isinstance(self.sampler_seed, bool) or not isinstance(self.sampler_seed, int) or self.sampler_seed < 0:
            raise ConfigError(f"the sampler seed must be an int >= 0, got {self.sampler_seed!r}")
        return self


def default_study_name(s: StudySettings, base: str | None = None, round_: int = 0) -> str:
    """``<base>-s<sampler seed>-r<round>``, ``base`` by default ``<controller>-<sampler>``: one study per
    tuner seed and range round (:mod:`~neurofuzzy.experiments.tuning.tuner`)."""
    return f"{base or f'{s.controller}-{s.sampler}'}-s{s.sampler_seed}-r{round_}"


def make_sampler(name: str, seed: int, batch: int) -> optuna.samplers.BaseSampler:
    """The seeded sampler: ``"tpe"`` or ``"cmaes"`` (population ``batch``, at least 4: CMA-ES's weights
    need more than one parent)."""
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, popsize=max(4, batch))
    raise ConfigError(f"unknown sampler {name!r}; choose from {list(SAMPLERS)}")


def batch_sampler(settings: StudySettings, finished: int) -> optuna.samplers.BaseSampler:
    """The sampler of the batch asked after ``finished`` finished trials: :func:`make_sampler` with the
    seed ``SeedSequence((sampler_seed, finished))`` gives (its first 32-bit word)."""
    seed = int(np.random.SeedSequence((settings.sampler_seed, finished)).generate_state(1)[0])
    return make_sampler(settings.sampler, seed, settings.batch)


def _storage(url: str | None):
    if url is None:
        return optuna.storages.InMemoryStorage()
    if url.startswith("sqlite:///"):
        path = Path(url[len("sqlite:///"):])
        if path.parent and not path.parent.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
    return url


def _sqlite_path(url: str | None) -> Path | None:
    return Path(url[len("sqlite:///"):]) if url and url.startswith("sqlite:///") else None


@contextlib.contextmanager
def _study_lock(storage: str | None, name: str):
    """Hold study ``name``'s lock file beside a SQLite ``storage`` (nothing for other storages)."""
    db = _sqlite_path(storage)
    if db is None:
        yield
        return
    _storage(storage)  # the folder
    lock = db.with_name(f"{db.name}.{urllib.parse.quote(name, safe='')}.lock")
    with hold_lock(lock, f"study {name!r} in {storage}"):
        yield


def open_study(settings: StudySettings, ranges, *, storage: str | None, name: str) -> optuna.Study:
    """Create or continue study ``name`` in ``storage`` (``None``: memory); refuse a stored study
    made with other settings or begun under another seeding scheme. (Its sampler is the first
    batch's; :func:`run_study` sets each batch's own.)"""
    sampler = batch_sampler(settings, 0)
    db = _sqlite_path(storage)
    try:
        with contextlib.ExitStack() as stack:
            if db is not None:  # creating the tables or the study: one process at a time
                _storage(storage)
                stack.enter_context(hold_lock(db.with_name(db.name + ".lock"), f"storage {storage}", wait=True))
            study = optuna.create_study(storage=_storage(storage), sampler=sampler, study_name=name,
                                        direction="minimize", load_if_exists=True)
    except ConfigError:
        raise
    except Exception as err:  # noqa: BLE001 - a bad URL, an unknown dialect, an unreadable file: one line
        raise ConfigError(f"cannot open storage {storage!r}: {' '.join(str(err).split())}") from None
    attrs = {"settings": asdict(settings), "space": [[p.name, p.low, p.high] for p in ranges],
             "objective": objective_definition(), "draws": DRAWS}
    stored = study.user_attrs
    if "settings" in stored and stored.get("draws") != DRAWS:
        raise ConfigError(f"study {name!r} in {storage} was begun under another seeding scheme "
                          f"({stored.get('draws') or 'one sampler per study'}); it cannot be continued with this "
                          f"one ({DRAWS}): start a new --study")
    if "settings" in stored:
        for key, value in attrs.items():
            if json.dumps(stored.get(key), sort_keys=True) != json.dumps(value, sort_keys=True):
                raise ConfigError(f"study {name!r} in {storage} was made with other {key} ({stored.get(key)}); "
                                  f"this run has {value}; choose another --study or the same settings")
    else:  # "settings" last: a study killed while its definition is written has none, and is defined again
        for key in sorted(attrs, key=lambda k: k == "settings"):
            study.set_user_attr(key, attrs[key])
    return study


def run_study(settings: StudySettings, trials: int, *, storage: str | None = None, name: str | None = None,
              engine: str = "auto", echo: Callable[[str], None] | None = None, ranges=None) -> optuna.Study:
    """Run (or continue) a study until it holds ``trials`` finished trials; returns it.

    ``ranges``: the parameters with their ranges (default the first round's,
    :func:`~neurofuzzy.experiments.tuning.spaces.space_ranges`); stored with the study.

    Each batch: a fresh sampler (:func:`batch_sampler`), ask ``min(batch, missing)`` trials,
    build one controller of batch ``T·robots`` (:func:`~neurofuzzy.experiments.tuning.spaces.build_batch`),
    score them in one batched run, tell every value (and its parts as user attributes:
    ``e_last``, ``u_rms``, ``peak``, ``diverged``). Trials not told when an exception (Ctrl-C)
    stops a batch are told as failed. With a SQLite storage the study is locked while this runs
    (see the module docstring): a second process gets ``ConfigError`` naming this one."""
    settings.check()
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError(f"trials must be a positive int, got {trials!r}")
    name = name or default_study_name(settings)
    with _study_lock(storage, name):
        return _run_locked(settings, trials, storage, name, engine, echo,
                           tuple(ranges) if ranges is not None else space_ranges(settings.controller))


def _run_locked(settings: StudySettings, trials: int, storage, name: str, engine: str, echo, ranges) -> optuna.Study:
    setup = training_setup(settings.robots, settings.periods, settings.seed, settings.dtype)
    study = open_study(settings, ranges, storage=storage, name=name)
    for stale in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):  # left by a killed run
        study.tell(stale.number, state=TrialState.FAIL)
    done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    while done < trials:
        k = min(settings.batch, trials - done)
        study.sampler = batch_sampler(settings, done)
        asked = [study.ask() for _ in range(k)]
        told = 0
        try:
            params = [{p.name: tr.suggest_float(p.name, p.low, p.high, log=True) for p in ranges} for tr in asked]
            scores = evaluate_batch(setup, build_batch(settings.controller, setup, params, settings.robots),
                                    k, settings.robots, engine=engine)
            for i, tr in enumerate(asked):
                for key in ("e_last", "u_rms", "peak"):
                    tr.set_user_attr(key, float(getattr(scores, key)[i]))
                tr.set_user_attr("diverged", int(scores.diverged[i]))
                study.tell(tr, float(scores.value[i]))
                told += 1
        except BaseException:
            for tr in asked[told:]:
                study.tell(tr, state=TrialState.FAIL)
            raise
        done += k
        if echo is not None:
            best = study.best_trial
            echo(f"{name}: {done}/{trials} trials, best J = {best.value:.4g} (trial {best.number})")
    return study
