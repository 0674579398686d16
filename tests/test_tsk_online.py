"""Recursive least squares of the consequents and TSKRegressor.partial_fit."""
import numpy as np
import pytest
import torch

import neurofuzzy
from neurofuzzy.fuzzy.tsk import least_squares_, rmse, tsk_from_data
from neurofuzzy.fuzzy.tsk.online import RecursiveLeastSquares

D64 = torch.float64


def _stream(seed, n=300, d=2):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, d, generator=g, dtype=D64) * 4 - 2
    return x, torch.stack([torch.sin(x[:, 0]) * x[:, 1], x.sum(1)], 1) + 0.05 * torch.randn(n, 2, generator=g,
                                                                                             dtype=D64)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_without_forgetting_the_stream_gives_the_batch_solution(seed):
    """Blocks of 1, 7 and the rest, forgetting 1: the consequents equal least_squares_ with the same ridge
    on all samples (to 1e-9), for one model and for a batch of cluster models."""
    x, y = _stream(seed)
    for kw in ({"num_labels": 3}, {"rules": "cluster", "num_rules": 6, "batch_shape": (3,), "seed": seed}):
        online, batch = tsk_from_data(x, y, **kw), tsk_from_data(x, y, **kw)
        rls = RecursiveLeastSquares(online, ridge=1e-6)
        for s, e in ((0, 1), (1, 8), (8, len(x))):
            rls.update_(x[s:e], y[s:e])
        least_squares_(batch, x, y, ridge=1e-6)
        assert rls.seen == len(x)
        torch.testing.assert_close(online.consequent.theta, batch.consequent.theta, rtol=1e-9, atol=1e-9)


def test_forgetting_tracks_a_drifting_target_that_plain_least_squares_averages():
    """The target changes half-way (y = x1 + x2, then y = x1 - x2): after the stream, forgetting 0.97 fits
    the new target closely while forgetting 1 still averages the two."""
    x, _ = _stream(3, n=600)
    y = torch.where(torch.arange(600)[:, None] < 300, x.sum(1, keepdim=True), (x[:, :1] - x[:, 1:]))
    err = {}
    for lam in (1.0, 0.97):
        m = tsk_from_data(x, y, num_labels=2)
        rls = RecursiveLeastSquares(m, forgetting=lam, ridge=1e-6)
        for s in range(0, 600, 20):
            rls.update_(x[s:s + 20], y[s:s + 20])
        err[lam] = float(rmse(m, x[300:], y[300:]))
    assert err[0.97] < 0.05 and err[1.0] > 0.5


def test_bad_rls_settings_are_refused():
    x, y = _stream(0, n=20)
    m = tsk_from_data(x, y, num_labels=2)
    for kw in ({"forgetting": 0.0}, {"forgetting": 1.5}, {"ridge": 0.0}, {"ridge": float("nan")}):
        with pytest.raises(neurofuzzy.ConfigError):
            RecursiveLeastSquares(m, **kw)


def test_partial_fit_builds_from_the_first_batch_then_streams_least_squares():
    """TSKRegressor.partial_fit over batches equals the model built from the first batch with its consequents
    solved on all samples; after fit, partial_fit keeps the trained premises and only moves the consequents."""
    pytest.importorskip("sklearn")
    from neurofuzzy import TSKRegressor
    x, y = _stream(4)
    X, Y = x.numpy(), y[:, 0].numpy()
    est = TSKRegressor(rules="grid", n_labels=3, ridge=1e-6)
    for s in range(0, 300, 50):
        est.partial_fit(X[s:s + 50], Y[s:s + 50])
    ref = tsk_from_data(x[:50], y[:50, :1], num_labels=3, tnorm="geometric")
    least_squares_(ref, x, y[:, :1], ridge=1e-6)
    np.testing.assert_allclose(est.predict(X), ref.predict(X)[:, 0], rtol=1e-9, atol=1e-9)
    fitted = TSKRegressor(n_rules=5, epochs=5).fit(X, Y)
    premises = [p.detach().clone() for p in fitted.model_.premise_parameters()]
    fitted.partial_fit(X[:40], 2 * Y[:40])
    assert all(torch.equal(a, b) for a, b in zip(premises, fitted.model_.premise_parameters()))
    with pytest.raises(ValueError):
        fitted.partial_fit(X[:, :1], Y)


def _labelled_stream(seed, n=240):
    g = np.random.default_rng(seed)
    X = g.uniform(-2, 2, (n, 2))
    return X, np.where(X[:, 0] * X[:, 1] > 0, "even", np.where(X[:, 0] > 0, "right", "left"))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_classifier_partial_fit_over_chunks_equals_the_batch_least_squares_of_the_indicators(seed):
    """TSKClassifier.partial_fit over chunks of 1, 39 and the rest (classes= on the first call) gives the
    logits of the model built from the first chunk with its consequents the least squares of the one-hot
    class indicators on all samples, same ridge (to 1e-10, float64); with class weights, the weighted
    least squares (each sample's squared error times its class's weight)."""
    pytest.importorskip("sklearn")
    from neurofuzzy import TSKClassifier
    X, y = _labelled_stream(seed)
    classes = np.array(["even", "left", "right"])
    onehot = torch.from_numpy((y[:, None] == classes).astype(np.float64))
    weights = {"even": 1.0, "left": 3.0, "right": 0.5}
    for cw in (None, weights):
        clf = TSKClassifier(rules="grid", n_labels=3, ridge=1e-6, class_weight=cw)
        for s, e in ((0, 1), (1, 40), (40, len(X))):
            clf.partial_fit(X[s:e], y[s:e], classes=classes if s == 0 else None)
        ref = tsk_from_data(torch.from_numpy(X[:1]), onehot[:1], num_labels=3, standardize_targets=False)
        sw = torch.ones(len(X), dtype=D64) if cw is None else torch.tensor([weights[c] for c in y], dtype=D64)
        phi, _ = ref.regressor(torch.from_numpy(X))  # (N, P)
        coef = torch.linalg.solve(phi.T @ (sw[:, None] * phi) + 1e-6 * torch.eye(phi.shape[1], dtype=D64),
                                  phi.T @ (sw[:, None] * onehot))
        ref.consequent.set_coefficients_(coef.T)
        np.testing.assert_allclose(clf.decision_function(X), ref.predict(X), rtol=1e-10, atol=1e-10)
        assert list(clf.classes_) == list(classes)
    if seed == 0:
        assert clf.score(X, y) > 0.8


def test_classifier_partial_fit_follows_scikit_learns_online_contract():
    """classes= is required on the first call and must not change later; labels outside it, a changed
    feature count and class_weight='balanced' are refused; after fit, partial_fit keeps the premises;
    sklearn's own partial_fit feature-count check passes."""
    pytest.importorskip("sklearn")
    from sklearn.utils.estimator_checks import check_estimators_partial_fit_n_features
    from neurofuzzy import TSKClassifier
    X, y = _labelled_stream(5, n=120)
    with pytest.raises(neurofuzzy.ConfigError, match="classes="):
        TSKClassifier(n_rules=4).partial_fit(X, y)
    clf = TSKClassifier(n_rules=4).partial_fit(X[:60], y[:60], classes=["left", "even", "right"])
    assert list(clf.classes_) == ["even", "left", "right"] and not hasattr(clf, "n_iter_")
    with pytest.raises(neurofuzzy.ConfigError, match="differ"):
        clf.partial_fit(X[60:], y[60:], classes=["even", "left"])
    with pytest.raises(neurofuzzy.ConfigError, match="outside"):
        clf.partial_fit(X[60:], np.where(y[60:] == "even", "odd", y[60:]))
    with pytest.raises(ValueError):
        clf.partial_fit(X[60:, :1], y[60:])
    with pytest.raises(neurofuzzy.ConfigError, match="balanced"):
        TSKClassifier(class_weight="balanced").partial_fit(X, y, classes=np.unique(y))
    fitted = TSKClassifier(n_rules=4, epochs=5).fit(X, y)
    premises = [p.detach().clone() for p in fitted.model_.premise_parameters()]
    fitted.partial_fit(X[:30], y[:30])
    assert all(torch.equal(a, b) for a, b in zip(premises, fitted.model_.premise_parameters()))
    check_estimators_partial_fit_n_features("TSKClassifier", TSKClassifier(n_rules=3))
