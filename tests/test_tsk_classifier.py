"""TSKClassifier: scikit-learn's classifier checks, binary and multi-class behaviour, class weights."""
import numpy as np
import pytest

pytest.importorskip("sklearn")
from sklearn.datasets import load_iris, make_blobs  # noqa: E402
from sklearn.model_selection import GridSearchCV, train_test_split  # noqa: E402
from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402

import neurofuzzy  # noqa: E402
from neurofuzzy import TSKClassifier, TSKRegressor  # noqa: E402
from neurofuzzy.fuzzy.tsk.estimator import TSKEstimatorBase  # noqa: E402


@parametrize_with_checks([TSKClassifier(epochs=30, n_rules=4, lr=0.05)])
def test_sklearn_classifier_checks(estimator, check):
    check(estimator)


def test_the_classifier_and_regressor_share_one_base():
    """Settings checks, data handling and model building are one code path for both estimators."""
    assert issubclass(TSKClassifier, TSKEstimatorBase) and issubclass(TSKRegressor, TSKEstimatorBase)
    assert neurofuzzy.TSKClassifier is TSKClassifier


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_multiclass_probabilities_are_the_softmax_of_the_logits_and_predict_their_argmax(seed):
    """Iris (3 classes, string labels): proba = softmax(decision_function), rows sum to 1, predict = argmax
    mapped to classes_, log-proba consistent, and held-out accuracy at least 0.9."""
    X, y = load_iris(return_X_y=True)
    names = np.array(["setosa", "versicolor", "virginica"])[y]
    Xtr, Xte, ytr, yte = train_test_split(X, names, test_size=0.3, random_state=seed, stratify=y)
    clf = TSKClassifier(random_state=seed).fit(Xtr, ytr)
    z, p = clf.decision_function(Xte), clf.predict_proba(Xte)
    assert list(clf.classes_) == ["setosa", "versicolor", "virginica"] and z.shape == p.shape == (len(Xte), 3)
    e = np.exp(z - z.max(1, keepdims=True))
    np.testing.assert_allclose(p, e / e.sum(1, keepdims=True), rtol=1e-12)
    np.testing.assert_allclose(np.exp(clf.predict_log_proba(Xte)), p, rtol=1e-12)
    assert np.array_equal(clf.predict(Xte), clf.classes_[z.argmax(1)])
    assert clf.score(Xte, yte) >= 0.9
    assert clf.model_.o == 3 and float(clf.history_.train_loss[-1]) < float(np.log(3))


def test_binary_decision_is_the_logit_difference_and_its_sign_picks_the_class():
    """Two classes: decision_function is z_1 - z_0 of shape (N,), positive exactly where classes_[1] is
    predicted, and predict_proba[:, 1] is its logistic function."""
    X, y = make_blobs(200, centers=2, random_state=3)
    clf = TSKClassifier(n_rules=4, epochs=40, lr=0.05).fit(X, y + 5)
    d, p = clf.decision_function(X), clf.predict_proba(X)
    assert d.shape == (200,) and np.array_equal(clf.predict(X), np.where(d > 0, 6, 5))
    np.testing.assert_allclose(p[:, 1], 1 / (1 + np.exp(-d)), rtol=1e-10)
    assert clf.score(X, y + 5) > 0.95


def test_class_weight_moves_predictions_toward_the_heavier_class():
    """A weight of 100 on one class of two overlapping blobs makes it predicted far more often than with
    equal weights; 'balanced' trains; an unknown setting is refused."""
    X, y = make_blobs(300, centers=2, cluster_std=4.0, random_state=0)
    kw = {"n_rules": 3, "epochs": 60, "lr": 0.05}
    plain = np.mean(TSKClassifier(**kw).fit(X, y).predict(X) == 0)
    heavy = np.mean(TSKClassifier(class_weight={0: 100.0, 1: 1.0}, **kw).fit(X, y).predict(X) == 0)
    assert heavy > plain + 0.1
    assert TSKClassifier(class_weight="balanced", **kw).fit(X, y).score(X, y) > 0.7
    with pytest.raises(neurofuzzy.ConfigError, match="class_weight"):
        TSKClassifier(class_weight="heavy", **kw).fit(X, y)


def test_a_single_class_is_refused_and_grid_search_tunes_the_classifier():
    X, y = make_blobs(60, centers=3, random_state=1)
    with pytest.raises(ValueError, match="at least 2 classes"):
        TSKClassifier().fit(X, np.zeros(60))
    search = GridSearchCV(TSKClassifier(epochs=20, lr=0.05), {"n_rules": [2, 4]}, cv=2).fit(X, y)
    assert search.best_score_ > 0.8
