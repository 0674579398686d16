"""Tuning controllers on a training set of uncertain robots.

* :mod:`~neurofuzzy.experiments.tuning.spaces` — the search space of every controller and its batched constructor;
* :mod:`~neurofuzzy.experiments.tuning.objective` — the training set and the one objective, scored in one batched run;
* :mod:`~neurofuzzy.experiments.tuning.study` — Optuna studies, ask/tell by batch (needs the ``tune`` extra);
* :mod:`~neurofuzzy.experiments.tuning.ranges` — the range check of a best trial and the widening of a binding bound;
* :mod:`~neurofuzzy.experiments.tuning.tuner` — one controller over several tuner seeds and range rounds, chosen
  on validation robots; the preset's content and the trial records (needs the ``tune`` extra);
* :mod:`~neurofuzzy.experiments.tuning.presets` — the tuned preset files and building a controller from one;
* :mod:`~neurofuzzy.app.tune` — ``python -m tune``.

Only :mod:`~neurofuzzy.experiments.tuning.study`, :mod:`~neurofuzzy.experiments.tuning.tuner` and the CLI import Optuna, so :func:`load_preset` works
without it.
"""
from .objective import (
           PEAK_LIMIT,
           TORQUE_WEIGHT,
           TUNING_SEED_MIN,
           evaluate_batch,
           training_setup,
)
from .presets import PRESET_DIR, TunedPreset, load_preset, preset_names
from .spaces import CONTROLLERS, SPACES, build_batch, fuzzy_weights, space_ranges

__all__ = ["CONTROLLERS", "SPACES", "PRESET_DIR", "PEAK_LIMIT", "TORQUE_WEIGHT", "TUNING_SEED_MIN", "TunedPreset",
           "build_batch", "evaluate_batch", "fuzzy_weights", "load_preset", "preset_names", "space_ranges",
           "training_setup"]
