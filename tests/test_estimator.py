"""TSKRegressor: scikit-learn's estimator checks, Pipeline and GridSearchCV."""
import numpy as np
import pytest

sklearn = pytest.importorskip("sklearn")
from sklearn.datasets import make_friedman1  # noqa: E402
from sklearn.model_selection import GridSearchCV  # noqa: E402
from sklearn.pipeline import make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402
from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402

import neurofuzzy  # noqa: E402
from neurofuzzy import TSKRegressor  # noqa: E402

# Identical fits agree to ~1e-14 but not bit for bit (BLAS/LAPACK blocking); this check
# compares predictions at rtol=1e-7 on outputs that are ~1e-9, which needs bitwise equality.
EXPECTED = {"check_supervised_y_2d": "predictions agree to ~1e-14 absolute, not bit for bit, near 0"}


@parametrize_with_checks([TSKRegressor(epochs=15, n_rules=5)], expected_failed_checks=lambda e: EXPECTED)
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def test_pipeline_and_grid_search():
    X, y = make_friedman1(300, n_features=5, noise=0.0, random_state=0)
    pipe = make_pipeline(StandardScaler(), TSKRegressor(epochs=30))
    search = GridSearchCV(pipe, {"tskregressor__n_rules": [3, 8], "tskregressor__order": [0, 1]}, cv=2)
    search.fit(X, y)
    assert search.cv_results_["mean_test_score"].shape == (4,)
    assert search.best_estimator_[-1].n_rules == search.best_params_["tskregressor__n_rules"]
    assert search.best_params_["tskregressor__order"] == 1  # linear consequents fit Friedman #1 far better
    assert search.score(X, y) > 0.8


def test_top_level_name_and_text():
    assert neurofuzzy.TSKRegressor is TSKRegressor
    X, y = make_friedman1(200, n_features=5, random_state=1)
    est = TSKRegressor(n_rules=4, epochs=10).fit(X, y)
    assert len(neurofuzzy.rules_as_text(est.model_)) == 4
    assert est.predict(X).shape == (200,) and est.fit(X, np.c_[y, -y]).predict(X).shape == (200, 2)
