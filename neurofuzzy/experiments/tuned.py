"""The tuned presets (``neurofuzzy/experiments/configs/tuned/<controller>.json``) as entries of the evaluation.

:func:`tuned_outcomes` runs every committed preset on a scenario's held-out seeds (``0 …``;
the presets were tuned on seeds from 100 000 on, so no draw is shared): the baselines side by
side in one :class:`~neurofuzzy.control.baselines.ControllerBank`, the fuzzy controller (random
c_u(0), no prior knowledge) as one batch whose element ``j`` gets the same draws as the
untuned fuzzy entry's element ``j``. Each entry's ``extra["tuned"]`` names its preset, which
:mod:`neurofuzzy.experiments.report.comparisons` uses for the tuned target (fuzzy without prior
knowledge, tuned, below every tuned baseline).
"""
from __future__ import annotations

from ..control.baselines import ControllerBank
from . import scenarios as ex
from .config import ExperimentConfig
from .tuning import load_preset, preset_names

__all__ = ["tuned_outcomes", "TUNED_SCENARIOS"]

#: The scenarios that get the tuned entries (the tuned target is stated on these two).
TUNED_SCENARIOS = ("payload", "montecarlo")


def tuned_outcomes(cfg: ExperimentConfig, options: dict) -> dict[str, ex.Outcome]:
    """label → :class:`~neurofuzzy.experiments.scenarios.Outcome` of every tuned preset on ``cfg``'s seeds
    (``{}`` where no preset is committed)."""
    setup = ex.build_setup(cfg)
    k = cfg.batch
    presets = [load_preset(name) for name in preset_names()]
    out = {}
    fuzzy = [p for p in presets if p.controller == "fuzzy"]
    others = [p for p in presets if p.controller != "fuzzy"]
    if others:
        bank = ControllerBank({p.label: p.controller_for(setup, k) for p in others}, [k] * len(others))
        groups = {p.label: slice(i * k, (i + 1) * k) for i, p in enumerate(others)}
        out.update(ex.run_outcomes(setup, bank, groups, **options))
    for p in fuzzy:
        out.update(ex.run_outcomes(setup, p.controller_for(setup, k), {p.label: slice(0, k)}, **options))
    for p in presets:
        out[p.label].extra["tuned"] = p.controller
        out[p.label].extra["preset_params"] = p.params
    return out
