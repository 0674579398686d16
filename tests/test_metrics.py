"""Metrics over the per-period statistics of every control step: the long-horizon summaries on
synthetic curves, the entry metrics, and merging fine periods (``--quick``) back into periods."""
import math

import pytest
import torch

from neurofuzzy import PDController, PaperTrajectory, TwoLinkArm, simulate
from neurofuzzy.sim import metrics as M
from neurofuzzy.sim.period_stats import PeriodStats
from neurofuzzy.experiments.results import coarsen


def _stats(e_max: torch.Tensor) -> PeriodStats:
    B, P, n = e_max.shape
    s = PeriodStats.zeros(8.0, 0, B, P, n)
    s.e_max.copy_(e_max)
    s.steps.fill_(10)
    return s


def test_stays_from_counts_periods_before_the_condition_holds_for_good():
    ok = torch.tensor([[0, 1, 1, 1], [1, 1, 1, 1], [1, 0, 1, 1], [1, 1, 1, 0]], dtype=torch.bool)  # (B=4, P=4)
    k = M.stays_from(ok)
    assert k[:3].tolist() == [1.0, 0.0, 2.0] and math.isnan(k[3])


def test_periods_to_band_on_a_synthetic_learning_curve():
    P = 50
    peak = 0.3 * 0.9 ** torch.arange(P, dtype=torch.float64)  # max |e| per period; 0.3·0.9^17 ≈ 0.0500 > 0.05
    e_max = torch.stack([peak, peak / 2], -1)[None].expand(2, P, 2).clone()
    e_max[1, P - 1, 0] = 1.0  # robot 1 leaves the band in the last period
    k = M.periods_to_band(_stats(e_max), 0.05)
    expect = int((peak > 0.05).nonzero().max()) + 1
    assert k[0] == expect == 18 and math.isnan(k[1])


def test_overtaking_period_on_synthetic_curves():
    P = 40
    p = torch.arange(P, dtype=torch.float64)
    ablation = torch.full((3, P, 2), 0.01, dtype=torch.float64)
    adaptive = (0.1 * 0.8 ** p)[None, :, None].expand(3, P, 2).clone()  # below 0.01 from p = 11 on
    adaptive[1, 5] = 0.001  # a dip below before the crossing does not count
    adaptive[2] = 0.02  # never below
    k = M.overtaking_period(adaptive, ablation)
    first = int((0.1 * 0.8 ** p >= 0.01).nonzero().max()) + 1
    assert k[0] == first == 11 and k[1] == first and math.isnan(k[2])


def test_entry_metrics_mark_diverged_and_never_as_inf():
    e_max = torch.zeros(2, 2, 1, dtype=torch.float64)
    e_max[1] = 1.0
    s = _stats(e_max)
    row = M.entry_metrics(s, torch.tensor([True, False]), 0.05)
    assert row["rms_last_period"][0, 0] == math.inf and row["periods_to_band"].tolist() == [math.inf, math.inf]
    row = M.entry_metrics(s, torch.tensor([False, False]), 0.05)
    assert row["periods_to_band"].tolist() == [0.0, math.inf]
    assert row["max_abs_after_first"].tolist() == [[0.0], [1.0]]


@pytest.mark.parametrize("k", [4, 3])
def test_coarsen_equals_the_statistics_of_longer_periods(k):
    dt = torch.float64
    q0 = torch.tensor([[-1.5, -1.2], [0.1, 0.2]], dtype=dt)
    run = lambda period: simulate(TwoLinkArm.paper_true(dtype=dt), PDController(2, dtype=dt),  # noqa: E731
                                  PaperTrajectory(dtype=dt), q0, torch.zeros_like(q0), t_end=0.12, engine="eager",
                                  record_every=1000, stats_period=period).stats
    fine, coarse = coarsen(run(0.01), k), run(0.01 * k)
    assert fine.steps.tolist() == coarse.steps.tolist()
    torch.testing.assert_close(fine.e_sq, coarse.e_sq, rtol=1e-12, atol=0)
    assert torch.equal(fine.u_peak, coarse.u_peak) and fine.period == pytest.approx(coarse.period)
    torch.testing.assert_close(M.entry_metrics(fine, torch.zeros(2, dtype=torch.bool), 0.05)["rms_torque"],
                               coarse.whole_rms_u(), rtol=1e-12, atol=0)
