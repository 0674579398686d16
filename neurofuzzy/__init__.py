"""neurofuzzy: neuro-fuzzy layers and the adaptive fuzzy computed-torque controller.

The public API is re-exported here; the README fixes the shape symbols
(``B`` batch, ``n`` joints, ``d = 2n`` rule inputs, ``L`` labels, ``m = L**d`` rules).
"""
from .vector_width import prefer_512_bit_vectors as _prefer_512_bit_vectors

_prefer_512_bit_vectors()  # before any module below defines a numba function (see vector_width)

from . import functional  # noqa: E402  (the imports below come after the numba setting above)
from .baselines import BASELINES, ComputedTorqueController, ControllerBank, PDController, PIDController, SlotineLiController
from .controller import AdaptiveFuzzyController, paper_adaptation_weights, resolve_rho
from .disturbances import DISTURBANCES, FrictionDisturbance, FunctionDisturbance, NoDisturbance, PaperDisturbance
from .errors import ConfigError, NonFiniteError, ShapeError, SingularGainError
from .integrators import INTEGRATORS
from .layers import DefuzzificationLayer, Implication, ImplicationLayer, InputLayer, LayerInput, RuleMatchingLayer
from .period_stats import PeriodStats
from .measurement import Measurement
from .membership import (MEMBERSHIPS, Gaussian, GeneralizedBell, LabelSet, PartitionBell, PiShaped, Sigmoid,
                         SShaped, Trapezoidal, Triangular, ZShaped, paper_labels)
from .riccati import InfeasibleAttenuationError, attenuation_bound, solve_attenuation_riccati
from .robots import ROBOTS, PlanarArm, TwoLinkArm, make_robot
from .simulation import Divergence, SimulationResult, simulate
from .trajectories import TRAJECTORIES, PaperTrajectory, QuinticTrajectory, Reference, SinusoidTrajectory
from .tsk import (TSK, Antecedent, ClusterRules, Consequent, GridRules, RuleBaseTooLargeError, RuleList, TSKConfig,
                  ZeroFiringWarning, fit_adam, fit_hybrid, load_model, rules_as_text, save_model, tsk_from_data)

__version__ = "0.1.0"

__all__ = [
    "AdaptiveFuzzyController", "BASELINES", "ComputedTorqueController", "ConfigError", "ControllerBank", "DISTURBANCES",
    "DefuzzificationLayer", "Divergence", "FrictionDisturbance", "FunctionDisturbance", "Gaussian", "GeneralizedBell", "INTEGRATORS",
    "Implication", "ImplicationLayer", "InfeasibleAttenuationError", "InputLayer", "LabelSet", "LayerInput",
    "MEMBERSHIPS", "Measurement", "NoDisturbance", "NonFiniteError", "PDController", "PIDController", "PaperDisturbance", "PaperTrajectory",
    "PartitionBell", "PeriodStats", "PlanarArm", "QuinticTrajectory", "ROBOTS", "Reference", "RuleMatchingLayer", "ShapeError",
    "Sigmoid", "SimulationResult", "SingularGainError", "SinusoidTrajectory", "SlotineLiController",
    "TRAJECTORIES", "TwoLinkArm", "__version__", "attenuation_bound", "functional", "make_robot",
    "paper_adaptation_weights", "paper_labels", "resolve_rho", "simulate", "solve_attenuation_riccati",
    "Antecedent", "ClusterRules", "Consequent", "GridRules", "PiShaped", "RuleBaseTooLargeError", "RuleList",
    "SShaped", "TSK", "TSKConfig", "TSKRegressor", "Trapezoidal", "Triangular", "ZShaped", "ZeroFiringWarning",
    "fit_adam", "fit_hybrid", "load_model", "rules_as_text", "save_model", "tsk_from_data",
]


def __getattr__(name):
    """``neurofuzzy.TSKRegressor`` is loaded on first use: it needs the optional scikit-learn."""
    if name == "TSKRegressor":
        from .tsk.estimator import TSKRegressor

        return TSKRegressor
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
