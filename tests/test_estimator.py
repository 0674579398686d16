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


@parametrize_with_checks([TSKRegressor(epochs=15, n_rules=5), TSKRegressor(epochs=15, n_rules=5, n_models=2),
                          TSKRegressor(epochs=3)],
                         expected_failed_checks=lambda e: EXPECTED)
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


def test_jangs_premise_step_is_the_toolkits_and_records_its_step_size():
    """``premise="jang"`` trains as ``fit_hybrid(..., premise="jang")`` on the same initial model
    (bitwise) and differs from the Adam premise step."""
    import torch

    from neurofuzzy.fuzzy.tsk import fit_hybrid, tsk_from_data

    X, y = make_friedman1(120, n_features=5, random_state=2)
    est = TSKRegressor(n_rules=4, epochs=8, lr=0.05, premise="jang", ridge=1e-9).fit(X, y)
    x, yt = torch.tensor(X), torch.tensor(y).reshape(-1, 1)
    model = tsk_from_data(x, yt, rules="cluster", num_rules=4, membership="gaussian", tnorm="geometric",
                          firing="auto", order=1, spread=False, cluster="kmeans", seed=0)
    hist = fit_hybrid(model, x, yt, epochs=8, lr=0.05, premise="jang", ridge=1e-9)
    with torch.no_grad():
        assert torch.equal(est.model_(x), model(x))
    assert len(est.history_.step_size) == len(hist.step_size) > 0
    adam = TSKRegressor(n_rules=4, epochs=8, lr=0.05, ridge=1e-9).fit(X, y)
    assert not np.array_equal(adam.predict(X), est.predict(X))


@pytest.mark.parametrize("kw, what", [({"premise": "newton"}, "premise must be one of"),
                                      ({"method": "adam", "premise": "jang"}, "needs method='hybrid'")])
def test_bad_premise_settings_are_refused_with_what_is_allowed(kw, what):
    X, y = make_friedman1(40, n_features=5, random_state=0)
    with pytest.raises(neurofuzzy.ConfigError, match=what):
        TSKRegressor(n_rules=3, epochs=2, **kw).fit(X, y)


def test_the_default_penalty_is_chosen_by_gcv():
    """ridge defaults to "gcv": the fit equals fit_hybrid(..., ridge="gcv") from the same initial model,
    and differs from a fixed near-zero penalty."""
    import torch

    from neurofuzzy.fuzzy.tsk import fit_hybrid, tsk_from_data

    X, y = make_friedman1(150, n_features=5, noise=1.0, random_state=3)
    est = TSKRegressor(n_rules=6, epochs=4).fit(X, y)
    assert est.get_params()["ridge"] == "gcv"
    x, yt = torch.tensor(X), torch.tensor(y).reshape(-1, 1)
    model = tsk_from_data(x, yt, rules="cluster", num_rules=6, tnorm="geometric", seed=0)
    fit_hybrid(model, x, yt, epochs=4, ridge="gcv")
    with torch.no_grad():
        assert torch.equal(est.model_(x), model(x))
    assert not np.array_equal(TSKRegressor(n_rules=6, epochs=4, ridge=1e-9).fit(X, y).predict(X), est.predict(X))


def test_random_state_takes_what_scikit_learn_takes():
    """An int seeds the fit; a RandomState or Generator gives the same fit as the int it draws (and advances);
    None fits; anything else is refused with a ConfigError naming what is allowed."""
    X, y = make_friedman1(60, n_features=5, random_state=0)
    kw = {"n_rules": 3, "epochs": 2, "method": "adam", "batch_size": 16}
    base = TSKRegressor(random_state=7, **kw).fit(X, y).predict(X)
    assert np.array_equal(TSKRegressor(random_state=np.int64(7), **kw).fit(X, y).predict(X), base)
    for make, draw in ((np.random.RandomState, lambda r: r.randint(2 ** 31)),
                       (np.random.default_rng, lambda r: r.integers(2 ** 31))):
        for seed in (0, 1, 2):
            seed_int = int(draw(make(seed)))
            got = TSKRegressor(random_state=make(seed), **kw).fit(X, y).predict(X)
            assert np.array_equal(got, TSKRegressor(random_state=seed_int, **kw).fit(X, y).predict(X))
    assert TSKRegressor(random_state=None, **kw).fit(X, y).predict(X).shape == (60,)
    with pytest.raises(neurofuzzy.ConfigError, match="random_state must be"):
        TSKRegressor(random_state="seven", **kw).fit(X, y)


@pytest.mark.parametrize("kw", [{}, {"method": "adam", "lr": 0.05}, {"premise": "jang", "ridge": 1e-6}])
def test_each_model_of_a_batch_equals_the_model_fitted_alone(kw):
    """n_models=B fits B seeds in one batched model; model k (its predictions, its parameters, its
    one-model estimator) equals TSKRegressor(random_state=seed + k) fitted alone, to 1e-10 in float64,
    for hybrid learning with either premise step and for full-batch Adam."""
    X, y = make_friedman1(150, n_features=6, noise=0.5, random_state=5)
    est = TSKRegressor(n_rules=4, epochs=12, random_state=11, n_models=3, **kw).fit(X, y)
    assert est.seeds_ == [11, 12, 13] and est.model_.batch_shape == (3,)
    every = est.predict_all(X)
    assert every.shape == (3, 150)
    for k in range(3):
        alone = TSKRegressor(n_rules=4, epochs=12, random_state=11 + k, **kw).fit(X, y)
        np.testing.assert_allclose(every[k], alone.predict(X), rtol=0, atol=1e-10)
        sub = est.sub_estimator(k)
        assert sub.n_models == 1 and sub.random_state == 11 + k and sub.model_.batch_shape == ()
        for (name, a), b in zip(sub.model_.state_dict().items(), alone.model_.state_dict().values()):
            np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=0, atol=1e-10, err_msg=name)
        np.testing.assert_allclose(sub.predict(X), alone.predict(X), rtol=0, atol=1e-10)
    assert not np.allclose(every[0], every[1])  # the seeds differ


def test_a_batch_predicts_the_mean_of_its_models_and_keeps_the_output_shape():
    """predict (and so score) is the mean of predict_all over the models; 2-D targets keep their outputs
    axis; partial_fit starts a batch of the same seeds."""
    X, y = make_friedman1(120, n_features=5, random_state=6)
    est = TSKRegressor(n_rules=3, epochs=5, n_models=4).fit(X, y)
    np.testing.assert_allclose(est.predict(X), est.predict_all(X).mean(0), rtol=0, atol=1e-12)
    assert est.fit(X, np.c_[y, -y]).predict_all(X).shape == (4, 120, 2)
    assert est.predict(X).shape == (120, 2)
    online = TSKRegressor(n_rules=3, n_models=2, random_state=3).partial_fit(X, y)
    assert online.seeds_ == [3, 4] and online.predict_all(X).shape == (2, 120)


@pytest.mark.parametrize("kw, what", [({"n_models": 0}, "n_models must be a positive integer"),
                                      ({"n_models": 2.0}, "n_models must be a positive integer"),
                                      ({"n_models": 2, "n_iter_no_change": 3}, "early stopping"),
                                      ({"n_models": 2, "method": "adam", "batch_size": 8}, "mini-batches")])
def test_batch_settings_that_cannot_hold_are_refused_with_the_reason(kw, what):
    X, y = make_friedman1(40, n_features=5, random_state=0)
    with pytest.raises(neurofuzzy.ConfigError, match=what):
        TSKRegressor(n_rules=3, epochs=2, **kw).fit(X, y)


def test_sub_estimator_refuses_an_index_outside_the_batch():
    X, y = make_friedman1(40, n_features=5, random_state=0)
    est = TSKRegressor(n_rules=3, epochs=2, n_models=2).fit(X, y)
    assert est.sub_estimator(-1).random_state == 1
    with pytest.raises(neurofuzzy.ConfigError, match="range"):
        est.sub_estimator(2)


def test_auto_rule_count_is_the_best_hold_out_count_refitted_on_all_samples():
    """n_rules="auto" (the default): the counts tried are RULE_CANDIDATES in order, stopping after
    RULE_PATIENCE in a row not below the best; n_rules_ is the one of least hold-out RMSE; the model is
    TSKRegressor(n_rules=n_rules_) fitted on all samples; each hold-out RMSE is that of the count fitted
    on the samples outside the seeded hold-out. Checked over three seeds."""
    import torch

    from neurofuzzy.fuzzy.tsk.estimator import RULE_CANDIDATES, RULE_PATIENCE, RULE_SEARCH_FRACTION

    X, y = make_friedman1(160, n_features=5, noise=0.5, random_state=4)
    for seed in range(3):
        est = TSKRegressor(epochs=6, random_state=seed).fit(X, y)
        tried = list(est.rule_scores_)
        assert tried == list(RULE_CANDIDATES[:len(tried)]) and est.get_params()["n_rules"] == "auto"
        assert est.n_rules_ == min(tried, key=est.rule_scores_.get)
        best = [est.rule_scores_[c] for c in tried]
        running = [min(best[:i + 1]) for i in range(len(best))]
        after = [b >= r for b, r in zip(best[1:], running[:-1])]
        if len(tried) < len(RULE_CANDIDATES):
            assert after[-RULE_PATIENCE:] == [True] * RULE_PATIENCE
        alone = TSKRegressor(epochs=6, random_state=seed, n_rules=est.n_rules_).fit(X, y)
        np.testing.assert_array_equal(est.predict(X), alone.predict(X))
        n_val = int(round(RULE_SEARCH_FRACTION * len(X)))
        perm = torch.randperm(len(X), generator=torch.Generator().manual_seed(seed)).numpy()
        count = tried[-1]
        part = TSKRegressor(epochs=6, random_state=seed, n_rules=count).fit(X[perm[n_val:]], y[perm[n_val:]])
        err = np.sqrt(np.mean((part.predict(X[perm[:n_val]]) - y[perm[:n_val]]) ** 2))
        assert err == pytest.approx(est.rule_scores_[count], rel=1e-12)


def test_auto_rule_count_is_shared_by_a_batch_and_fixed_online():
    """With n_models > 1 the counts are compared on the batch's mean prediction and every model uses the
    chosen count (sub_estimator(k) equals the lone fit with n_rules=n_rules_); partial_fit, which trains
    no premises to compare, uses ONLINE_RULES; a grid reports its own rule count."""
    from neurofuzzy.fuzzy.tsk.estimator import ONLINE_RULES

    X, y = make_friedman1(120, n_features=5, random_state=8)
    est = TSKRegressor(epochs=4, n_models=2, random_state=2).fit(X, y)
    assert est.model_.num_rules == est.n_rules_ and est.rule_scores_
    alone = TSKRegressor(epochs=4, random_state=3, n_rules=est.n_rules_).fit(X, y)
    np.testing.assert_allclose(est.sub_estimator(1).predict(X), alone.predict(X), rtol=0, atol=1e-10)
    assert TSKRegressor().partial_fit(X, y).n_rules_ == ONLINE_RULES
    grid = TSKRegressor(rules="grid", n_labels=2, epochs=2).fit(X, y)
    assert grid.n_rules_ == 2 ** 5 and grid.rule_scores_ == {}
    with pytest.raises(neurofuzzy.ConfigError, match="n_rules must be a positive integer or 'auto'"):
        TSKRegressor(n_rules="many", epochs=2).fit(X, y)
