"""Generalisation guards: a warning when a model has more parameters than samples, and early stopping."""
import warnings

import numpy as np
import pytest
import torch

pytest.importorskip("sklearn")
from sklearn.datasets import load_breast_cancer, make_friedman1  # noqa: E402

from neurofuzzy import ConfigError, OverparameterizedWarning, TSKClassifier, TSKRegressor  # noqa: E402
from neurofuzzy.fuzzy.tsk import fit_adam, fit_hybrid, rmse, tsk_from_data  # noqa: E402

D64 = torch.float64


def test_more_parameters_than_samples_warns_with_the_counts():
    """A 3**4 grid (405 consequent and 24 premise parameters) on 100 samples warns, naming both counts and
    the ways out, for hybrid learning and for Adam; 3 cluster rules on the same data do not."""
    x = torch.rand(100, 4, generator=torch.Generator().manual_seed(0), dtype=D64)
    y = x.sum(1)
    for fit in (fit_hybrid, fit_adam):
        with pytest.warns(OverparameterizedWarning, match=r"429 parameters per model \(81 rules\) for 100 "
                                                          r"training samples.*n_iter_no_change"):
            fit(tsk_from_data(x, y, num_labels=3), x, y, epochs=1)
        with warnings.catch_warnings():
            warnings.simplefilter("error", OverparameterizedWarning)
            fit(tsk_from_data(x, y, rules="cluster", num_rules=3), x, y, epochs=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_early_stopping_restores_the_best_validation_epoch(seed):
    """Adam with n_iter_no_change: it stops before the epoch budget, n_iter_ says when, and the model left is
    the one of the best validation RMSE recorded (the held-out split is the estimator's own)."""
    X, y = make_friedman1(300, n_features=5, noise=1.0, random_state=seed)
    est = TSKRegressor(n_rules=12, method="adam", lr=0.05, epochs=400, n_iter_no_change=5, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OverparameterizedWarning)
        est.fit(X, y)
    val = torch.stack(est.history_.val_rmse)
    assert est.n_iter_ == len(val) < 400 and int(val.argmin()) == len(val) - 6
    _, _, xv, yv = est._split(torch.from_numpy(X), torch.from_numpy(y).reshape(-1, 1), seed)
    assert float(rmse(est.model_, xv, yv)) == float(val.min())


def test_early_stopping_helps_an_overfitting_hybrid_fit():
    """Friedman #1, d = 10, noise 1, 20 cluster rules: hybrid learning to 150 epochs overfits; with
    n_iter_no_change=10 the test RMSE is lower on every one of three seeds."""
    for seed in range(3):
        X, y = make_friedman1(600, n_features=10, noise=1.0, random_state=seed)
        Xt, yt = make_friedman1(400, n_features=10, noise=1.0, random_state=100 + seed)
        kw = {"n_rules": 20, "tnorm": "geometric", "epochs": 150, "random_state": seed}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OverparameterizedWarning)
            full = TSKRegressor(**kw).fit(X, y)
            early = TSKRegressor(n_iter_no_change=10, **kw).fit(X, y)
        assert early.n_iter_ < 150
        assert np.sqrt(np.mean((early.predict(Xt) - yt) ** 2)) < np.sqrt(np.mean((full.predict(Xt) - yt) ** 2))


def test_the_classifier_stops_on_its_held_out_cross_entropy():
    X, y = load_breast_cancer(return_X_y=True)
    clf = TSKClassifier(n_rules=4, epochs=300, lr=0.05, n_iter_no_change=5).fit(X[:400], y[:400])
    assert clf.n_iter_ == len(clf.history_.val_loss) < 300 and clf.score(X[400:], y[400:]) > 0.9


@pytest.mark.parametrize("kw, what", [({"n_iter_no_change": 0}, "n_iter_no_change must be"),
                                      ({"n_iter_no_change": 2.5}, "n_iter_no_change must be"),
                                      ({"n_iter_no_change": 3, "validation_fraction": 1.0}, "validation_fraction"),
                                      ({"n_iter_no_change": 3, "validation_fraction": 0.95}, "fewer than 2")])
def test_bad_early_stopping_settings_are_refused(kw, what):
    X, y = make_friedman1(20, n_features=5, random_state=0)
    with pytest.raises(ConfigError, match=what):
        TSKRegressor(n_rules=2, epochs=2, **kw).fit(X, y)
