"""General neuro-fuzzy models (TSK / ANFIS) from the package's building blocks.

- memberships: :mod:`neurofuzzy.fuzzy.membership`; the math: :mod:`neurofuzzy.fuzzy.functional`;
- rule bases (:mod:`.rules`), firing in the linear or log domain (:mod:`.antecedent`),
  consequents (:mod:`.consequents`), the model (:mod:`.model`), data initialisation
  (:mod:`.init`, :mod:`.clustering`), training (:mod:`.training`), guards
  (:mod:`.guards`), interpretability (:mod:`.interpret`), save/load (:mod:`.io`), MATLAB
  ``.fis`` files (:mod:`.fis`), the GCV penalty (:mod:`.ridge`), online least squares
  (:mod:`.online`), single models stacked into one batch and taken out (:mod:`.batching`);
- the scikit-learn estimators ``TSKRegressor`` (:mod:`.estimator`) and ``TSKClassifier``
  (:mod:`.classifier`), which need scikit-learn, loaded on first access.

Shape symbols: ``N`` samples, ``d`` inputs, ``L`` labels, ``R`` rules, ``o`` outputs,
``B`` independent models (``batch_shape``).
"""
from .antecedent import Antecedent, Firing
from .batching import stack_models, unstack_model
from .clustering import fuzzy_cmeans, kmeans
from .consequents import Consequent
from .fis import load_fis, save_fis
from .guards import RuleBaseTooLargeError, ZeroFiringWarning, check_rule_memory
from .interpret import (
    controller_rules_as_text,
    plot_memberships,
    plot_surface,
    rules_as_text,
)
from .io import load_model, save_model
from .model import TSK, TSKConfig, build_tsk, tsk_from_data
from .online import RecursiveLeastSquares
from .rules import ClusterRules, GridRules, RuleList
from .training import (
    History,
    fit_adam,
    fit_hybrid,
    jang_step_factor,
    least_squares_,
    models_per_chunk,
    rmse,
)

__all__ = [
    "Antecedent", "ClusterRules", "Consequent", "Firing", "GridRules", "History", "RecursiveLeastSquares",
    "RuleBaseTooLargeError", "RuleList", "TSK", "TSKClassifier", "TSKConfig", "TSKRegressor", "ZeroFiringWarning",
    "build_tsk", "check_rule_memory", "controller_rules_as_text", "fit_adam", "fit_hybrid", "fuzzy_cmeans",
    "jang_step_factor", "kmeans", "least_squares_", "load_fis", "load_model", "models_per_chunk",
    "plot_memberships", "plot_surface", "rmse", "rules_as_text", "save_fis", "save_model", "stack_models",
    "tsk_from_data", "unstack_model",
]


def __getattr__(name):
    if name == "TSKRegressor":
        from .estimator import TSKRegressor

        return TSKRegressor
    if name == "TSKClassifier":
        from .classifier import TSKClassifier

        return TSKClassifier
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
