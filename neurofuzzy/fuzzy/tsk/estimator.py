"""``TSKRegressor``: a scikit-learn estimator around :class:`~neurofuzzy.fuzzy.tsk.TSK`, and the base it
shares with :class:`~neurofuzzy.fuzzy.tsk.classifier.TSKClassifier`.

Follows scikit-learn's estimator contract (parameters only stored by
``__init__``, learned attributes end in ``_``, ``fit`` returns ``self``), so it
works in ``Pipeline``, ``GridSearchCV`` and ``clone``, and it passes
``sklearn.utils.estimator_checks``. scikit-learn is an optional dependency
(``pip install "neurofuzzy[sklearn]"``); importing this module without it
raises an ``ImportError`` that says so.

Decisions: inputs and targets are standardised inside the model (labels live
on standardised inputs); the regressor's consequent penalty is chosen by
generalised cross-validation unless ``ridge`` is given (the toolkit's functions
keep a fixed 1e-9); the regressor's t-norm defaults to the geometric mean (HTSK)
and its rule count to a choice on a hold-out of the training samples, and it fits
several seeds in one batch with ``n_models`` (:class:`TSKRegressor`); the rule
count of cluster rules is capped at the number of samples; ``y`` of shape ``(N,)`` predicts ``(N,)``, ``(N, o)``
predicts ``(N, o)``; ``random_state`` follows scikit-learn (:func:`fit_seed`).

Early stopping (both estimators), as in scikit-learn's gradient boosting: off by
default (``n_iter_no_change=None``); with ``n_iter_no_change=n`` a seeded random
``validation_fraction`` of the samples is held out (the model is built and trained
on the rest), its score (RMSE, or the classifier's cross-entropy) is taken every
epoch, and training stops once it has not improved by ``tol`` for ``n`` epochs;
the parameters of the best epoch are restored (for hybrid learning, its premises,
then the final least-squares solve). ``n_iter_`` is the number of epochs run.
"""
from __future__ import annotations

import copy
import math
import warnings

import numpy as np
import torch

try:
    from sklearn.base import BaseEstimator, RegressorMixin, clone
    from sklearn.utils import check_random_state
    from sklearn.utils.validation import check_is_fitted, validate_data
except ImportError as exc:  # pragma: no cover - exercised only without scikit-learn
    raise ImportError("neurofuzzy.TSKRegressor needs scikit-learn: pip install 'neurofuzzy[sklearn]'") from exc

from ...errors import ConfigError, OverparameterizedWarning
from .batching import stack_models, unstack_model
from .guards import warn_zero_firing
from .model import tsk_from_data
from .online import RecursiveLeastSquares
from .training import PREMISE_STEPS, check_batch_size, check_ridge, fit_adam, fit_hybrid

__all__ = ["RULE_CANDIDATES", "RULE_PATIENCE", "RULE_SEARCH_FRACTION", "ONLINE_RULES", "TSKRegressor", "fit_seed"]

#: Rule counts ``n_rules="auto"`` tries, in this order (class docstring of :class:`TSKRegressor`).
RULE_CANDIDATES = (2, 3, 5, 8, 13, 20)
#: ``n_rules="auto"`` stops after this many counts in a row that are not below the best so far.
RULE_PATIENCE = 2
#: The share of the training samples ``n_rules="auto"`` holds out to compare the counts.
RULE_SEARCH_FRACTION = 0.2
#: The cluster rule count of ``n_rules="auto"`` in ``partial_fit`` (no training run to compare counts on).
ONLINE_RULES = 10

_DT = {"float32": (torch.float32, np.float32), "float64": (torch.float64, np.float64)}


def fit_seed(random_state) -> int:
    """The one integer seed of a fit from scikit-learn's ``random_state`` conventions.

    An int is the seed itself; ``None`` draws one from NumPy's global random state; a
    ``numpy.random.RandomState`` or ``Generator`` gives the next draw from it (so, as in
    scikit-learn, it advances and repeated fits differ).
    """
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(2 ** 31))
    if isinstance(random_state, (int, np.integer)) and not isinstance(random_state, bool):
        return int(random_state)
    try:
        return int(check_random_state(random_state).randint(2 ** 31))
    except ValueError:
        raise ConfigError(f"random_state must be None, an int, a numpy.random.RandomState or Generator, "
                          f"got {random_state!r}") from None


class TSKEstimatorBase(BaseEstimator):
    """What the TSK estimators share: settings checks, data to tensors, the model from data, outputs.

    Subclasses store their parameters in ``__init__`` (scikit-learn's contract) and
    define ``fit``; the parameters read here are ``rules``, ``n_rules``, ``n_labels``,
    ``membership``, ``order``, ``tnorm``, ``firing``, ``cluster``, ``dtype``,
    ``ridge``, ``batch_size``, ``random_state``, ``n_iter_no_change``,
    ``validation_fraction`` and ``tol``, and ``spread`` where present.
    """

    def _check_settings(self) -> None:
        if self.dtype not in _DT:
            raise ConfigError(f"dtype must be one of {sorted(_DT)}, got {self.dtype!r}")
        check_ridge(getattr(self, "ridge", 0.0))
        check_batch_size(self.batch_size, 1)

    def _split(self, x: torch.Tensor, t: torch.Tensor, seed: int):
        """``(x_fit, t_fit, x_val, t_val)``: the seeded hold-out of early stopping (``None`` parts when off)."""
        n, frac = self.n_iter_no_change, self.validation_fraction
        if n is None:
            return x, t, None, None
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"n_iter_no_change must be None or a positive integer, got {n!r}")
        if not 0.0 < float(frac) < 1.0:
            raise ConfigError(f"validation_fraction must be in (0, 1), got {frac!r}")
        n_val = max(1, int(round(float(frac) * len(x))))
        if len(x) - n_val < 2:
            raise ConfigError(f"early stopping holds out {n_val} of {len(x)} samples, leaving fewer than 2 to fit")
        perm = torch.randperm(len(x), generator=torch.Generator().manual_seed(seed))
        return x[perm[n_val:]], t[perm[n_val:]], x[perm[:n_val]], t[perm[:n_val]]

    def _stopper(self):
        """The fit callback of early stopping (module docstring), or None when it is off."""
        if self.n_iter_no_change is None:
            return None
        best = {"score": math.inf, "state": None, "since": 0}

        def callback(epoch, h) -> bool:
            score = float((h.val_rmse or h.val_loss)[-1])
            if score < best["score"] - float(self.tol):
                best.update(score=score, since=0, state=copy.deepcopy(self.model_.state_dict()))
            else:
                best["since"] += 1
            if best["since"] >= int(self.n_iter_no_change):
                self.model_.load_state_dict(best["state"])
                return True
            return False

        return callback

    def _tensor(self, X) -> torch.Tensor:
        return torch.tensor(np.asarray(X), dtype=_DT[self.dtype][0])  # a copy: X may be read-only

    def _build(self, x: torch.Tensor, yt: torch.Tensor, seed: int, standardize_targets: bool = True,
               n_rules=None):
        """The initial model on ``x``, ``yt (N, o)`` with ``n_rules`` (default ``self.n_rules``) cluster
        rules, capped at the sample count."""
        n_rules = self.n_rules if n_rules is None else n_rules
        kw = {"num_rules": min(int(n_rules), len(x))} if self.rules == "cluster" else {}
        return tsk_from_data(x, yt, rules=self.rules, num_labels=int(self.n_labels), membership=self.membership,
                             tnorm=self.tnorm, firing=self.firing, order=int(self.order),
                             spread=bool(getattr(self, "spread", False)), cluster=self.cluster, seed=seed,
                             standardize_targets=standardize_targets, **kw)

    def _online_update(self, x: torch.Tensor, t: torch.Tensor, sample_weight=None) -> None:
        """``partial_fit``'s step: recursive least squares of ``model_``'s consequents on ``x``, ``t (N, o)``.

        One :class:`~neurofuzzy.fuzzy.tsk.online.RecursiveLeastSquares` per fitted model (a new
        ``fit`` starts a new one), forgetting ``forgetting`` (1 where the estimator has none), initial
        information ``ridge`` (1e-9 where ``ridge`` is absent, 0 or ``"gcv"``).
        """
        if getattr(self, "rls_", None) is None or self.rls_.model is not self.model_:
            ridge = getattr(self, "ridge", 0.0)
            delta = ridge if not isinstance(ridge, str) and float(ridge) > 0 else 1e-9
            self.rls_ = RecursiveLeastSquares(self.model_, forgetting=getattr(self, "forgetting", 1.0), ridge=delta)
        self.rls_.update_(x, t, sample_weight)

    def _outputs(self, X) -> np.ndarray:
        """The fitted model's outputs on ``X``, with the zero-firing warning. Shape: ``(N, o)``."""
        check_is_fitted(self, "model_")
        X = validate_data(self, X, reset=False, dtype=_DT[self.dtype][1])
        x = self._tensor(X)
        with torch.no_grad():
            f = self.model_.fire(x)
            warn_zero_firing(int(f.no_rule.sum()), len(X) * math.prod(self.model_.batch_shape), x.dtype)
            return self.model_(x).numpy()


class TSKRegressor(RegressorMixin, TSKEstimatorBase):
    """A first-order (or zero-order) TSK / ANFIS regressor.

    Args:
        rules: ``"cluster"`` (``n_rules`` rules by ``cluster``) or ``"grid"`` (``n_labels**d`` rules).
        n_rules: rules of a cluster rule base, a positive int or ``"auto"`` (the default: chosen on a
            hold-out of the training samples, below); n_labels: labels per input of a grid.
        membership: family name (:data:`neurofuzzy.fuzzy.tsk.init.DATA_FAMILIES`).
        order: consequent order, 0 or 1; spread: add eq. (12)'s spread-credit term.
        tnorm: ``"geometric"`` (the default: the geometric mean of the degrees, HTSK), ``"product"`` or
            ``"min"``; firing: ``"linear"``, ``"log"``, ``"auto"``.
        method: ``"hybrid"`` (least squares + a premise step) or ``"adam"`` (Adam on every parameter).
        premise: the hybrid method's premise step, ``"adam"`` (Adam, step ``lr``) or ``"jang"``
            (Jang's normalised steepest descent with his step-size rules, initial step ``lr``; the
            original ANFIS); only with ``method="hybrid"``.
        epochs, lr: training length and Adam's learning rate; batch_size: Adam mini-batch (None: full).
        ridge: least-squares regularisation (finite, ``>= 0``), or ``"gcv"`` (the default: chosen per solve by
            generalised cross-validation, :mod:`~neurofuzzy.fuzzy.tsk.ridge`; about twice the cost of a fixed
            penalty); cluster: ``"kmeans"`` or ``"fcm"``.
        random_state: seed of the cluster initialisation and mini-batches: None, an int, a
            ``numpy.random.RandomState`` or ``Generator`` (:func:`fit_seed`).
        dtype: ``"float64"`` or ``"float32"``.
        n_iter_no_change, validation_fraction, tol: early stopping (module docstring; off by default).
        forgetting: ``partial_fit``'s recursive least-squares forgetting factor in ``(0, 1]``.
        n_models: how many models to fit at once, one batch of ``batch_shape = (n_models,)``
            (the seeds' grid below; 1, the default: one model).

    Attributes:
        model_: the fitted :class:`~neurofuzzy.fuzzy.tsk.TSK` (``batch_shape = (n_models,)`` when
        ``n_models > 1``); ``history_``: its :class:`~neurofuzzy.fuzzy.tsk.History`; ``n_iter_``: epochs
        run; ``seeds_``: the seed of each model; ``n_rules_``: the rule count (cluster rules before the
        cap at the sample count; a grid's ``n_labels**d``); ``rule_scores_``: the hold-out RMSE
        of each count tried by ``n_rules="auto"`` (empty otherwise); ``n_features_in_``: ``d``.

    Defaults for many inputs. With the product t-norm a cluster rule's firing is
    ``exp(-Σ_k (z_k - c_k)² / 2σ_k²)``, a sum of ``d`` terms, so as ``d`` grows the normalised
    firing of the nearest rule tends to 1 and the model to a hard partition by distances that the
    uninformative inputs dominate (Cui, Wu & Xu, 2021, "Curse of dimensionality for TSK fuzzy
    neural networks"); the geometric mean (HTSK, their remedy) divides that sum by ``d``, so the
    rules overlap alike at any ``d``: it is the default t-norm. The rule count is a model-size
    choice the least squares' GCV cannot make (it does not see the trained premises), so
    ``n_rules="auto"`` makes it by validation: a seeded :data:`RULE_SEARCH_FRACTION` of the
    training samples is held out, models of :data:`RULE_CANDIDATES` rules (all other settings
    equal) are fitted on the rest in that order until :data:`RULE_PATIENCE` counts in a row have a
    hold-out RMSE not below the best so far (the curve over the counts is not always U-shaped at
    small counts), the best count is kept, and the model is refitted on all samples with it
    (several times the cost of one fit: docs/tsk.md gives the times). ``partial_fit`` has no training run to compare on and
    uses :data:`ONLINE_RULES`.

    A grid of seeds in one batch: with ``n_models = B`` model ``k`` is initialised with seed
    ``seeds_[k] = fit_seed(random_state) + k`` (its own k-means draw) and all ``B`` are trained
    together in one batched model (:func:`~neurofuzzy.fuzzy.tsk.batching.stack_models`); each
    equals the model ``TSKRegressor(random_state=seeds_[k])`` fits alone, with the other settings
    equal (to rounding, about 1e-14 in float64). ``predict`` and ``score`` answer for the ensemble,
    the mean of the models' outputs; :meth:`predict_all` gives each model's, and
    :meth:`sub_estimator` returns model ``k`` as a fitted one-model estimator. Only the seed
    varies inside a batch: the other settings fix the tensors' shapes or the optimiser, so a grid
    over them is several fits (``GridSearchCV``). Early stopping (each model would hold out its
    own samples) and Adam mini-batches (each model its own batch order) need ``n_models=1``.

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> X = rng.uniform(-1, 1, (200, 2))
        >>> y = np.sin(2 * X[:, 0]) * X[:, 1]
        >>> reg = neurofuzzy.TSKRegressor(n_rules=5, epochs=10, ridge=1e-8).fit(X, y)
        >>> reg.predict(X[:3]).shape, reg.score(X, y) > 0.9
        ((3,), True)
    """

    def __init__(self, rules="cluster", n_rules="auto", n_labels=2, membership="gaussian", order=1, spread=False,
                 tnorm="geometric", firing="auto", method="hybrid", epochs=100, lr=0.01, batch_size=None,
                 ridge="gcv", cluster="kmeans", random_state=0, dtype="float64", premise="adam",
                 n_iter_no_change=None, validation_fraction=0.1, tol=1e-4, forgetting=1.0, n_models=1):
        self.rules = rules
        self.n_rules = n_rules
        self.n_labels = n_labels
        self.membership = membership
        self.order = order
        self.spread = spread
        self.tnorm = tnorm
        self.firing = firing
        self.method = method
        self.premise = premise
        self.epochs = epochs
        self.lr = lr
        self.batch_size = batch_size
        self.ridge = ridge
        self.cluster = cluster
        self.random_state = random_state
        self.dtype = dtype
        self.n_iter_no_change = n_iter_no_change
        self.validation_fraction = validation_fraction
        self.tol = tol
        self.forgetting = forgetting
        self.n_models = n_models

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags

    def _seeds(self) -> list:
        """``seeds_``: ``n_models`` consecutive seeds from ``random_state`` (class docstring)."""
        n = self.n_models
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"n_models must be a positive integer, got {n!r}")
        if n > 1 and self.n_iter_no_change is not None:
            raise ConfigError(f"early stopping (n_iter_no_change={self.n_iter_no_change!r}) needs n_models=1: "
                              f"each model would hold out its own samples; fit the seeds one by one")
        if n > 1 and self.method == "adam" and self.batch_size is not None:
            raise ConfigError(f"Adam mini-batches (batch_size={self.batch_size!r}) need n_models=1: each model "
                              f"draws its own batch order; use batch_size=None or fit the seeds one by one")
        seed = fit_seed(self.random_state)
        return [seed + k for k in range(int(n))]

    def _build_models(self, x: torch.Tensor, yt: torch.Tensor):
        """One model per seed of ``seeds_`` with ``n_rules_`` rules (:meth:`_build`), stacked when several."""
        models = [self._build(x, yt, s, n_rules=self.n_rules_) for s in self.seeds_]
        if self.n_rules_ is None:  # a grid: its rules
            self.n_rules_ = models[0].num_rules
        return models[0] if len(models) == 1 else stack_models(models)

    def _rule_count(self, X, y, online: bool = False):
        """``(n_rules_, rule_scores_)``: the count given, or the hold-out ladder's (class docstring)."""
        n = self.n_rules
        if isinstance(n, str) and n == "auto":
            if self.rules != "cluster":
                return None, {}
            return (ONLINE_RULES, {}) if online else self._search_rules(X, y)
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ConfigError(f"n_rules must be a positive integer or 'auto', got {n!r}")
        return int(n), {}

    def _search_rules(self, X, y):
        """The ``n_rules="auto"`` ladder: ``(best count, {count: hold-out RMSE})``."""
        n_val = max(1, int(round(RULE_SEARCH_FRACTION * len(X))))
        if len(X) - n_val < RULE_CANDIDATES[0]:
            return RULE_CANDIDATES[0], {}
        perm = torch.randperm(len(X), generator=torch.Generator().manual_seed(self.seeds_[0])).numpy()
        fit_idx, val_idx = perm[n_val:], perm[:n_val]
        scores, best, worse = {}, RULE_CANDIDATES[0], 0
        for count in (c for c in RULE_CANDIDATES if c <= len(fit_idx)):
            cand = clone(self).set_params(n_rules=count, random_state=self.seeds_[0])
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", OverparameterizedWarning)
                pred = cand.fit(X[fit_idx], y[fit_idx]).predict(X[val_idx])
            scores[count] = float(np.sqrt(np.mean((pred - y[val_idx]) ** 2)))
            if count == best or scores[count] < scores[best]:
                best, worse = count, 0
            else:
                worse += 1
                if worse == RULE_PATIENCE:
                    break
        return best, scores

    def fit(self, X, y):
        self._check_settings()
        if self.method not in ("hybrid", "adam"):
            raise ConfigError(f"method must be 'hybrid' or 'adam', got {self.method!r}")
        if self.premise not in PREMISE_STEPS:
            raise ConfigError(f"premise must be one of {PREMISE_STEPS}, got {self.premise!r}")
        if self.method == "adam" and self.premise != "adam":
            raise ConfigError(f"premise={self.premise!r} needs method='hybrid' (method='adam' trains every "
                              f"parameter with Adam)")
        X, y = validate_data(self, X, y, y_numeric=True, multi_output=True, dtype=_DT[self.dtype][1])
        self._y_1d = y.ndim == 1
        self.seeds_ = self._seeds()
        seed = self.seeds_[0]
        self.n_rules_, self.rule_scores_ = self._rule_count(X, y)
        x, yt, xv, yv = self._split(self._tensor(X), self._tensor(y).reshape(len(X), -1), seed)
        self.model_ = self._build_models(x, yt)
        kw = {"epochs": int(self.epochs), "lr": float(self.lr), "x_val": xv, "y_val": yv, "callback": self._stopper()}
        if self.method == "hybrid":
            self.history_ = fit_hybrid(self.model_, x, yt, premise=self.premise, ridge=check_ridge(self.ridge), **kw)
            self.n_iter_ = len(self.history_.train_rmse) - 1
        else:
            self.history_ = fit_adam(self.model_, x, yt, batch_size=self.batch_size, seed=seed, **kw)
            self.n_iter_ = len(self.history_.train_rmse)
        return self

    def partial_fit(self, X, y):
        """Online learning: update the consequents by recursive least squares on this batch.

        The first call (or the first after ``fit``) starts the estimator: without a fitted
        model it builds one from this batch (labels, standardisation, as ``fit`` does) and
        then fits its consequents; after ``fit`` it continues from the trained premises. The
        premises stay fixed; the consequents minimise the forgetting-weighted squared error
        over every batch seen since (:class:`~neurofuzzy.fuzzy.tsk.online.RecursiveLeastSquares`,
        initial information ``ridge`` or 1e-9 where ``ridge`` is 0 or ``"gcv"``). With
        ``forgetting=1`` this is the batch least squares of everything seen.
        """
        self._check_settings()
        started = hasattr(self, "model_")
        X, y = validate_data(self, X, y, y_numeric=True, multi_output=True, dtype=_DT[self.dtype][1],
                             reset=not started)
        x, yt = self._tensor(X), self._tensor(y).reshape(len(X), -1)
        if not started:
            self._y_1d = y.ndim == 1
            self.seeds_ = self._seeds()
            self.n_rules_, self.rule_scores_ = self._rule_count(X, y, online=True)
            self.model_ = self._build_models(x, yt)
        if yt.shape[1] != self.model_.o:
            raise ConfigError(f"partial_fit got {yt.shape[1]} outputs, the model has {self.model_.o}")
        self._online_update(x, yt)
        return self

    def predict_all(self, X):
        """Each model's prediction. Shape: ``(n_models, N)``, or ``(n_models, N, o)`` for 2-D ``y``."""
        y = self._outputs(X)  # (N, o), or (N, B, o) for a batch
        y = y.reshape(len(y), -1, y.shape[-1]).transpose(1, 0, 2)  # (B, N, o)
        return y[..., 0] if self._y_1d else y

    def predict(self, X):
        """The prediction (the mean of the models' when ``n_models > 1``). Shape: ``(N,)`` or ``(N, o)``."""
        return self.predict_all(X).mean(0)

    def sub_estimator(self, k: int) -> "TSKRegressor":
        """Model ``k`` of the batch as a fitted one-model estimator (``n_models=1``, ``random_state=seeds_[k]``,
        ``n_rules=n_rules_``).

        Its ``history_`` is the batch's (per-model records have a model axis).
        """
        check_is_fitted(self, "model_")
        B = len(self.seeds_)
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not -B <= k < B:
            raise ConfigError(f"model index must be an integer in range(-{B}, {B}), got {k!r}")
        est = copy.deepcopy(self).set_params(n_models=1, random_state=self.seeds_[k], n_rules=self.n_rules_)
        if B > 1:
            est.model_ = unstack_model(self.model_, int(k))
        est.seeds_ = [self.seeds_[k]]
        est.rls_ = None
        return est
