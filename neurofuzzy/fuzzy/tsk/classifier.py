"""``TSKClassifier``: a TSK / ANFIS classifier with scikit-learn's classifier contract.

The model has one output per class, a logit ``z_k = Σ_j ĝ_j c_kj(x)`` (first-order
consequents by default: every rule has a linear function of the inputs per class),
and the class probabilities are ``softmax(z)``. Training is Adam on every parameter
(premises and consequents) against the cross-entropy, each sample's term scaled
by its class's weight (``class_weight``). It shares its settings, data handling and
model construction with :class:`~neurofuzzy.fuzzy.tsk.estimator.TSKRegressor`
(:class:`~neurofuzzy.fuzzy.tsk.estimator.TSKEstimatorBase`).

Decisions: the inputs are standardised inside the model, the logits are not
(no target scaling); the consequents start at 0 (uniform probabilities); binary
problems have two logits too, and ``decision_function`` is then ``z_1 - z_0``
(scikit-learn's convention: positive for ``classes_[1]``); there is no least-squares
(hybrid) step in ``fit``, since the cross-entropy is not quadratic in the consequents.

Online learning (``partial_fit``): the premises stay fixed (built from the first
batch, or those of ``fit``) and the logits are fitted by recursive least squares
to the one-hot class indicators (each sample's squared error scaled by its class
weight), the streaming form of the regressor's least-squares step
(:class:`~neurofuzzy.fuzzy.tsk.online.RecursiveLeastSquares`). Indicator regression
ranks the classes well but its softmax probabilities are flatter than those of the
cross-entropy fit; ``class_weight="balanced"`` is refused there (it needs the class
counts of all the data), and ``classes=`` is required on the first call, as in
scikit-learn's online classifiers.
"""
from __future__ import annotations

import numpy as np
import torch
from scipy.special import softmax
from sklearn.base import ClassifierMixin
from sklearn.preprocessing import LabelEncoder
from sklearn.utils.class_weight import compute_class_weight
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import validate_data

from ...errors import ConfigError
from .estimator import _DT, TSKEstimatorBase, fit_seed
from .training import fit_adam

__all__ = ["TSKClassifier"]


class TSKClassifier(ClassifierMixin, TSKEstimatorBase):
    """A TSK / ANFIS classifier: per-class logits from the rules, softmax, cross-entropy (module docstring).

    Args:
        rules: ``"cluster"`` (``n_rules`` rules by ``cluster``) or ``"grid"`` (``n_labels**d`` rules).
        n_rules: rules of a cluster rule base; n_labels: labels per input of a grid.
        membership: family name (:data:`neurofuzzy.fuzzy.tsk.init.DATA_FAMILIES`).
        order: consequent order, 1 (a linear function of the inputs per class and rule) or 0.
        tnorm: ``"product"``, ``"min"`` or ``"geometric"`` (HTSK); firing: ``"linear"``, ``"log"``, ``"auto"``.
        epochs, lr: Adam's epochs and learning rate; batch_size: mini-batch size (None: full batch).
        class_weight: None (all 1), ``"balanced"`` (``N / (K n_k)``) or ``{class: weight}``.
        cluster: ``"kmeans"`` or ``"fcm"``.
        random_state: seed of the cluster initialisation and mini-batches (as in ``TSKRegressor``).
        dtype: ``"float64"`` or ``"float32"``.
        n_iter_no_change, validation_fraction, tol: early stopping on the held-out cross-entropy
            (:mod:`~neurofuzzy.fuzzy.tsk.estimator`; off by default).
        ridge: ``partial_fit``'s initial information ``δ I`` (``> 0``; 1e-9 where 0).
        forgetting: ``partial_fit``'s recursive least-squares forgetting factor in ``(0, 1]``.

    Attributes:
        classes_: the class labels, sorted; ``model_``: the fitted :class:`~neurofuzzy.fuzzy.tsk.TSK`
        (``o = K`` logits); history_: its :class:`~neurofuzzy.fuzzy.tsk.History` (``train_loss``);
        n_iter_: epochs run; ``n_features_in_``: ``d``.

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> X = rng.uniform(-1, 1, (200, 2))
        >>> labels = (X[:, 0] * X[:, 1] > 0).astype(int)  # XOR of the signs
        >>> clf = neurofuzzy.TSKClassifier(n_rules=4, epochs=50).fit(X, labels)
        >>> clf.classes_.tolist(), clf.score(X, labels) > 0.9
        ([0, 1], True)
        >>> np.allclose(clf.predict_proba(X[:3]).sum(axis=1), 1.0)
        True
    """

    def __init__(self, rules="cluster", n_rules=10, n_labels=2, membership="gaussian", order=1, tnorm="product",
                 firing="auto", epochs=100, lr=0.02, batch_size=None, class_weight=None, cluster="kmeans",
                 random_state=0, dtype="float64", n_iter_no_change=None, validation_fraction=0.1, tol=1e-4,
                 ridge=1e-9, forgetting=1.0):
        self.rules = rules
        self.n_rules = n_rules
        self.n_labels = n_labels
        self.membership = membership
        self.order = order
        self.tnorm = tnorm
        self.firing = firing
        self.epochs = epochs
        self.lr = lr
        self.batch_size = batch_size
        self.class_weight = class_weight
        self.cluster = cluster
        self.random_state = random_state
        self.dtype = dtype
        self.n_iter_no_change = n_iter_no_change
        self.validation_fraction = validation_fraction
        self.tol = tol
        self.ridge = ridge
        self.forgetting = forgetting

    def fit(self, X, y):
        self._check_settings()
        X, y = validate_data(self, X, y, dtype=_DT[self.dtype][1])
        check_classification_targets(y)
        enc = LabelEncoder().fit(y)
        self.classes_ = enc.classes_
        K = len(self.classes_)
        if K < 2:
            raise ConfigError(f"TSKClassifier needs samples of at least 2 classes, got 1 class ({self.classes_[0]!r})")
        codes = enc.transform(y)
        w = self._class_weights(codes)
        x = self._tensor(X)
        target = torch.zeros(len(X), K, dtype=x.dtype)
        target[torch.arange(len(X)), torch.from_numpy(codes)] = torch.as_tensor(w[codes], dtype=x.dtype)
        seed = fit_seed(self.random_state)
        x, target, xv, tv = self._split(x, target, seed)
        self.model_ = self._build(x, target, seed, standardize_targets=False)
        self.history_ = fit_adam(self.model_, x, target, epochs=int(self.epochs), lr=float(self.lr),
                                 batch_size=self.batch_size, seed=seed, loss="cross_entropy", x_val=xv, y_val=tv,
                                 callback=self._stopper())
        self.n_iter_ = len(self.history_.train_loss)
        return self

    def _class_weights(self, codes: np.ndarray) -> np.ndarray:
        """The weight of each class ``(K,)`` from ``class_weight`` (``codes``: the samples' class indices)."""
        K = len(self.classes_)
        try:
            return compute_class_weight(self.class_weight, classes=np.arange(K), y=codes) \
                if not isinstance(self.class_weight, dict) else \
                np.array([float(self.class_weight.get(c, 1.0)) for c in self.classes_])
        except ValueError as exc:
            raise ConfigError(f"class_weight must be None, 'balanced' or a dict {{class: weight}}: {exc}") from None

    def _start_online(self, classes) -> None:
        """The first ``partial_fit`` call's classes (module docstring)."""
        if classes is None:
            raise ConfigError("the first partial_fit call needs classes= (every class label the stream can hold)")
        self.classes_ = np.unique(np.asarray(classes))
        if len(self.classes_) < 2:
            raise ConfigError(f"TSKClassifier needs at least 2 classes, got classes={list(self.classes_)!r}")

    def partial_fit(self, X, y, classes=None):
        """Online learning: the logits by recursive least squares on this batch (module docstring).

        ``classes`` (all labels) is required on the first call unless ``fit`` ran before;
        when given later it must be the same set. The premises stay fixed; with
        ``forgetting=1`` the consequents equal the batch least squares on the class
        indicators of every sample seen, with ``ridge`` as the penalty.
        """
        self._check_settings()
        if isinstance(self.class_weight, str):
            raise ConfigError(f"partial_fit takes class_weight None or a dict {{class: weight}}, got "
                              f"{self.class_weight!r} (it needs the class counts of all the data)")
        started = hasattr(self, "model_")
        if not started:
            self._start_online(classes)
        elif classes is not None and not np.array_equal(np.unique(np.asarray(classes)), self.classes_):
            raise ConfigError(f"classes={list(np.unique(classes))!r} differ from those of the first call, "
                              f"{list(self.classes_)!r}")
        X, y = validate_data(self, X, y, dtype=_DT[self.dtype][1], reset=not started)
        check_classification_targets(y)
        codes = np.searchsorted(self.classes_, y).clip(0, len(self.classes_) - 1)
        if not np.array_equal(self.classes_[codes], y):
            raise ConfigError(f"partial_fit got labels outside classes {list(self.classes_)!r}: "
                              f"{sorted(set(np.asarray(y).tolist()) - set(self.classes_.tolist()))!r}")
        x = self._tensor(X)
        target = torch.zeros(len(X), len(self.classes_), dtype=x.dtype)
        target[torch.arange(len(X)), torch.from_numpy(codes)] = 1.0
        if not started:
            self.model_ = self._build(x, target, fit_seed(self.random_state), standardize_targets=False)
        self._online_update(x, target, self._class_weights(codes)[codes])
        return self

    def decision_function(self, X):
        """Class logits ``(N, K)``; for two classes ``z_1 - z_0``, shape ``(N,)``."""
        z = self._outputs(X)
        return z[:, 1] - z[:, 0] if z.shape[1] == 2 else z

    def predict_proba(self, X):
        """``softmax`` of the logits. Shape: ``(N, K)``, rows summing to 1."""
        return softmax(self._outputs(X), axis=1)

    def predict_log_proba(self, X):
        z = self._outputs(X)
        return z - np.logaddexp.reduce(z, axis=1, keepdims=True)

    def predict(self, X):
        z = self._outputs(X)
        return self.classes_[np.argmax(z, axis=1)]
