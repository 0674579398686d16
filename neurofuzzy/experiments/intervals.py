"""Medians over seeds and a distribution-free 95 % confidence interval of the median.

Every number of the results tables is a statistic over independent seeds (draws of c_u(0),
of the least-squares sample points and, where a scenario samples them, of the robots). A
table cell gives the **median** over the seeds and the **order-statistic confidence interval
of the median**: with the values sorted, ``x_(1) ≤ … ≤ x_(S)``, the interval
``[x_(k), x_(S+1−k)]`` contains the true median of the distribution the seeds are drawn from
with probability ``1 − 2 P(Bin(S, ½) ≤ k − 1)`` whatever that distribution is (the binomial
sign-test interval; exact, no resampling, so no extra randomness). ``k`` is the largest index
whose coverage is at least ``level``; for ``S = 32`` and 95 % that is ``[x_(10), x_(23)]``
(coverage 98.0 %; ``k = 11`` would give 94.9 %). With fewer than 6 seeds no interval reaches
95 %; then the interval is ``[min, max]`` and :attr:`Interval.coverage` says what it covers.

This is an interval for the *median* (where a typical draw lands), not for the spread of
single draws; the box plots of :mod:`neurofuzzy.experiments.report.figures` show the spread.

``+inf`` (a diverged robot's metric, a run that never entered the band) is a value like any
other, worse than every finite one, so it moves the median and the interval honestly instead
of being dropped. ``nan`` means "not applicable" (``max |e|`` after the first period of a
run shorter than two periods) and is left out; with nothing left the result is ``nan``.

Shape symbols: ``S`` seeds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..errors import ConfigError

__all__ = ["Interval", "median_interval", "median_interval_along", "order_statistic_rank", "LEVEL"]

#: Confidence level of every interval in the tables.
LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    """The median of ``count`` seeds and its confidence interval ``[lo, hi]`` (``coverage`` ≥ level
    where ``count`` allows it)."""

    median: float
    lo: float
    hi: float
    count: int
    coverage: float

    def to_dict(self) -> dict:
        return {"median": self.median, "lo": self.lo, "hi": self.hi, "seeds": self.count, "coverage": self.coverage}


def _binom_cdf_half(k: int, S: int) -> float:
    """``P(Bin(S, ½) ≤ k)``."""
    return sum(math.comb(S, i) for i in range(k + 1)) / 2.0 ** S


def order_statistic_rank(S: int, level: float = LEVEL) -> tuple[int, float]:
    """``(k, coverage)``: the 1-based rank of the lower bound ``x_(k)`` (upper ``x_(S+1−k)``) and the
    interval's exact coverage; ``k = 1`` (min, max) where no rank reaches ``level``."""
    if S < 1:
        raise ConfigError(f"an interval needs at least one seed, got {S}")
    if not 0 < level < 1:
        raise ConfigError(f"level must be in (0, 1), got {level}")
    best = 1
    for k in range(1, (S + 1) // 2 + 1):
        if 1 - 2 * _binom_cdf_half(k - 1, S) >= level:
            best = k
        else:
            break
    return best, 1 - 2 * _binom_cdf_half(best - 1, S)


def median_interval_along(x, dim: int = 0, level: float = LEVEL):
    """``(median, lo, hi, coverage)`` over seeds along ``dim`` (see :func:`median_interval`), vectorised;
    ``x`` must hold no ``nan`` (``+inf`` is fine).

    Shape: ``x: (…, S, …)`` → three tensors of ``x``'s shape without ``dim``, and a float.
    """
    x = torch.as_tensor(x).to(torch.float64).movedim(dim, 0).sort(0).values  # nan sorts last
    S = x.shape[0]
    k, coverage = order_statistic_rank(S, level)
    a, b = x[(S - 1) // 2], x[S // 2]
    median = torch.where(a == b, a, (a + b) / 2)
    return median, x[k - 1], x[S - k], coverage


def median_interval(values, level: float = LEVEL) -> Interval:
    """Median and order-statistic interval of the median of per-seed ``values`` (``S`` numbers).

    The median of an even count is the mean of the two middle values (``inf`` if either is).
    """
    x = torch.as_tensor(values, dtype=torch.float64).flatten()
    x = x[~torch.isnan(x)]
    if x.numel() == 0:
        return Interval(math.nan, math.nan, math.nan, 0, math.nan)
    median, lo, hi, coverage = median_interval_along(x, 0, level)
    return Interval(float(median), float(lo), float(hi), x.numel(), coverage)
