"""Oversized training passes and bad training settings are refused before any work, in one clear error."""
import math

import numpy as np
import pytest
import torch
from torch.profiler import ProfilerActivity, profile

from neurofuzzy import ConfigError, RuleBaseTooLargeError
from neurofuzzy.fuzzy.tsk import fit_adam, fit_hybrid, least_squares_, tsk_from_data
from neurofuzzy.fuzzy.tsk.training import check_training_memory

D64 = torch.float64
MiB = 2 ** 20


def _largest_allocation(fn) -> int:
    """Run ``fn`` (expected to raise) and return the largest single CPU allocation made meanwhile, in bytes."""
    with profile(activities=[ProfilerActivity.CPU], profile_memory=True) as prof:
        with pytest.raises(RuleBaseTooLargeError) as err:
            fn()
    fn.error = str(err.value)
    return max((e.cpu_memory_usage for e in prof.events()), default=0)


def _grid(n, d, labels, seed=0):
    x = torch.rand(n, d, generator=torch.Generator().manual_seed(seed), dtype=D64)
    return tsk_from_data(x, x.sum(1), num_labels=labels), x


@pytest.mark.parametrize("d, labels, n, needs", [(10, 3, 800, "design matrix"), (6, 4, 1000, "normal equations")])
def test_hybrid_least_squares_too_large_is_refused_before_any_allocation(d, labels, n, needs):
    """A grid of 3**10 rules (a 3.4 TB least-squares system) and of 4**6 rules (6.6 GB normal equations):
    fit_hybrid and least_squares_ raise RuleBaseTooLargeError naming the rule count, the tensor, its bytes
    and the ways out (cluster rules, fewer labels, method='adam'); no allocation above 1 MiB happens."""
    model, x = _grid(n, d, labels)
    for call in (lambda: fit_hybrid(model, x, x.sum(1), epochs=3), lambda: least_squares_(model, x, x.sum(1))):
        assert _largest_allocation(call) < MiB
        msg = call.error
        assert f"{labels ** d} rules" in msg and needs in msg and "bytes" in msg
        assert "rules='cluster'" in msg and "fewer labels" in msg and "method='adam'" in msg
    assert torch.count_nonzero(model.consequent.theta) == 0


def test_estimator_refuses_an_oversized_hybrid_fit_naming_the_way_out():
    """TSKRegressor on a 3**10 grid with the default hybrid method: the same refusal, nothing large allocated."""
    from neurofuzzy import TSKRegressor
    X = np.random.default_rng(0).random((800, 10))
    est = TSKRegressor(rules="grid", n_labels=3, epochs=2)
    fit = lambda: est.fit(X, X.sum(1))  # noqa: E731
    assert _largest_allocation(fit) < 64 * MiB  # the 5 MB consequents are built first
    assert "59049 rules" in fit.error and "normal equations" in fit.error


def test_adam_pass_too_large_is_refused_and_a_fitting_one_runs():
    """Adam needs no least squares: a 4**6 grid trains; a 3**12 grid on 1000 samples, whose firing alone is
    4 GB, is refused before any pass with the rule count and the suggestion of cluster rules."""
    model, x = _grid(1000, 6, 4)
    fit_adam(model, x, x.sum(1), epochs=1)
    big, xb = _grid(1000, 12, 3)
    fit = lambda: fit_adam(big, xb, xb.sum(1), epochs=1, batch_size=10)  # noqa: E731
    assert _largest_allocation(fit) < MiB
    assert "531441 rules" in fit.error and "firing" in fit.error and "rules='cluster'" in fit.error
    assert "method='adam'" not in fit.error


def test_the_limit_follows_max_bytes_and_counts_the_group():
    """The check uses the model's max_bytes unless given, and multiplies by the models of a group."""
    x = torch.rand(100, 2, dtype=D64)
    model = tsk_from_data(x, x.sum(1), num_labels=3, max_bytes=10 ** 6)
    P = model.consequent.num_coefficients
    assert check_training_memory(model, 100, 1, least_squares=True) == 100 * P * 8
    assert check_training_memory(model, 100, 4, least_squares=True) == 4 * 100 * P * 8
    with pytest.raises(RuleBaseTooLargeError, match="limit of 1000 bytes"):
        check_training_memory(model, 100, 1, least_squares=True, max_bytes=1000)
    tight = tsk_from_data(x, x.sum(1), num_labels=3, max_bytes=1000)
    with pytest.raises(RuleBaseTooLargeError):
        fit_hybrid(tight, x, x.sum(1), epochs=1)


@pytest.mark.parametrize("ridge", [-1.0, -1e-12, math.nan, math.inf, "a"])
def test_a_negative_or_non_finite_ridge_is_refused(ridge):
    """ridge < 0, NaN, inf or not a number: ConfigError saying a finite number >= 0 is allowed, from the
    toolkit and from the estimator (whatever its method)."""
    from neurofuzzy import TSKRegressor
    x = torch.rand(30, 2, dtype=D64)
    model = tsk_from_data(x, x.sum(1), num_labels=2)
    for call in (lambda: fit_hybrid(model, x, x.sum(1), epochs=1, ridge=ridge),
                 lambda: least_squares_(model, x, x.sum(1), ridge=ridge),
                 lambda: TSKRegressor(n_rules=3, epochs=1, ridge=ridge).fit(x.numpy(), x.sum(1).numpy()),
                 lambda: TSKRegressor(n_rules=3, epochs=1, ridge=ridge, method="adam").fit(x.numpy(),
                                                                                          x.sum(1).numpy())):
        with pytest.raises(ConfigError, match="ridge must be a finite number >= 0"):
            call()


@pytest.mark.parametrize("batch_size", [0, -5, 2.5, True])
def test_a_batch_size_that_is_not_a_positive_integer_is_refused(batch_size):
    """batch_size 0, negative, fractional or bool: ConfigError, never an empty or silent training loop."""
    from neurofuzzy import TSKRegressor
    x = torch.rand(30, 2, dtype=D64)
    model = tsk_from_data(x, x.sum(1), num_labels=2)
    with pytest.raises(ConfigError, match="batch_size must be a positive integer"):
        fit_adam(model, x, x.sum(1), epochs=1, batch_size=batch_size)
    with pytest.raises(ConfigError, match="batch_size must be a positive integer"):
        TSKRegressor(method="adam", n_rules=3, epochs=1, batch_size=batch_size).fit(x.numpy(), x.sum(1).numpy())


def test_a_numpy_integer_batch_size_trains_in_mini_batches():
    """batch_size given as a NumPy integer is accepted and changes the parameters."""
    x = torch.rand(30, 2, dtype=D64)
    model = tsk_from_data(x, x.sum(1), num_labels=2)
    h = fit_adam(model, x, x.sum(1), epochs=3, batch_size=np.int64(7), lr=0.05)
    assert float(h.train_rmse[-1]) < float(h.train_rmse[0])
