"""neurofuzzy: neuro-fuzzy layers and the adaptive fuzzy computed-torque controller.

The public API is re-exported here and loaded on first use (PEP 562): ``import neurofuzzy``
imports neither torch nor numba and changes no process-wide setting; ``neurofuzzy.simulate``
loads what it needs the first time it is named. The documentation (``docs/concepts.md``) fixes the shape symbols
(``B`` batch, ``n`` joints, ``d = 2n`` rule inputs, ``L`` labels, ``m = L**d`` rules) and
``docs/architecture.md`` describes the layers of the package.
"""
from __future__ import annotations

import importlib

from ._version import __version__

#: Where each public name is defined: ``{module (relative to the package): names}``.
_EXPORTS: dict[str, tuple[str, ...]] = {
    ".errors": ("CheckpointError", "ConfigError", "EngineFallbackWarning", "InfeasibleAttenuationError",
                "NeurofuzzyError", "NeurofuzzyWarning", "NonFiniteError", "RuleBaseTooLargeError", "ShapeError",
                "SingularGainError", "SweepError", "ZeroFiringWarning", "OverparameterizedWarning"),
    ".fuzzy.membership": ("MEMBERSHIPS", "Gaussian", "GeneralizedBell", "LabelSet", "PartitionBell", "PiShaped",
                          "Sigmoid", "SShaped", "Trapezoidal", "Triangular", "ZShaped", "paper_labels"),
    ".fuzzy.layers": ("DefuzzificationLayer", "Implication", "ImplicationLayer", "InputLayer", "LayerInput",
                      "RuleMatchingLayer"),
    ".fuzzy.tsk": ("TSK", "Antecedent", "ClusterRules", "Consequent", "GridRules", "RuleList", "TSKConfig",
                   "fit_adam", "fit_hybrid", "load_fis", "load_model", "rules_as_text", "save_fis", "save_model",
                   "tsk_from_data"),
    ".fuzzy.tsk.estimator": ("TSKRegressor",),
    ".fuzzy.tsk.classifier": ("TSKClassifier",),
    ".control.baselines": ("BASELINES", "ComputedTorqueController", "ControllerBank", "PDController",
                           "PIDController", "SlotineLiController", "nominal_scaled_gamma"),
    ".control.controller": ("AdaptiveFuzzyController", "paper_adaptation_weights", "resolve_rho"),
    ".control.riccati": ("attenuation_bound", "solve_attenuation_riccati"),
    ".plants.arms": ("ROBOTS", "PlanarArm", "TwoLinkArm", "make_robot"),
    ".plants.disturbances": ("DISTURBANCES", "FrictionDisturbance", "FunctionDisturbance", "NoDisturbance",
                             "PaperDisturbance"),
    ".sim.integrators": ("INTEGRATORS",),
    ".sim.period_stats": ("PeriodStats",),
    ".sim.measurement": ("Measurement",),
    ".sim.simulation": ("SimulationResult", "simulate"),
    ".sim.engines": ("ENGINES", "Divergence"),
    ".sim.control_step": ("ControlStep",),
    ".sim.trajectories": ("TRAJECTORIES", "PaperTrajectory", "QuinticTrajectory", "Reference", "SinusoidTrajectory"),
}
#: Modules re-exported by name (``neurofuzzy.functional``, ``neurofuzzy.datasets``, ``neurofuzzy.tsk``).
_MODULES = {"functional": ".fuzzy.functional", "datasets": ".datasets", "tsk": ".fuzzy.tsk"}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted([*_WHERE, *_MODULES, "__version__"])


def __getattr__(name: str):
    """Load a public name from its defining module the first time it is asked for."""
    if name in _MODULES:
        value = importlib.import_module(_MODULES[name], __name__)
    elif name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
