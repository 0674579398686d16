import math

import pytest
import torch

from neurofuzzy.experiments.intervals import median_interval, median_interval_along, order_statistic_rank


def _coverage(k, S):
    return 1 - 2 * sum(math.comb(S, i) for i in range(k)) / 2 ** S


@pytest.mark.parametrize("S", [6, 7, 20, 32, 33, 100])
def test_rank_is_the_largest_with_95_percent_coverage(S):
    k, cov = order_statistic_rank(S)
    assert cov == pytest.approx(_coverage(k, S)) and cov >= 0.95
    assert _coverage(k + 1, S) < 0.95


def test_interval_of_1_to_32_is_the_10th_and_23rd_value():
    iv = median_interval(torch.randperm(32, generator=torch.Generator().manual_seed(0)) + 1)
    assert (iv.median, iv.lo, iv.hi, iv.count) == (16.5, 10.0, 23.0, 32)
    assert iv.coverage == pytest.approx(0.97994, abs=1e-5)


def test_too_few_seeds_give_min_and_max_with_their_coverage():
    iv = median_interval([3.0, 1.0, 2.0])
    assert (iv.median, iv.lo, iv.hi) == (2.0, 1.0, 3.0) and iv.coverage == pytest.approx(0.75)


def test_inf_counts_as_worst_and_nan_is_left_out():
    iv = median_interval([1.0, math.inf, math.inf, math.nan])
    assert iv.count == 3 and iv.median == math.inf and iv.lo == 1.0
    assert math.isnan(median_interval([math.nan]).median)


def test_vectorised_matches_scalar():
    x = torch.rand(32, 5, 2, generator=torch.Generator().manual_seed(1))
    med, lo, hi, _ = median_interval_along(x, dim=0)
    iv = median_interval(x[:, 3, 1])
    assert (float(med[3, 1]), float(lo[3, 1]), float(hi[3, 1])) == (iv.median, iv.lo, iv.hi)
