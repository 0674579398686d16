"""The evaluation's derived quantities: the d0-from-noise rule, the n ≥ 3 radius rule, the seed
generators, and the comparison bullets read off synthetic metrics."""
import math

import pytest
import torch

from neurofuzzy.app import evaluate as ev
from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.experiments.report.comparisons import comparison_bullets
from neurofuzzy.experiments.report.strict_json import strict_json


def test_noise_dead_zone_is_three_sigma_of_the_noise_in_s():
    P = torch.tensor([[[9.0, 2.0], [2.0, 3.0]], [[5.0, 1.0], [1.0, 4.0]]], dtype=torch.float64)
    d0 = ex.noise_dead_zone(P, q_sigma=1e-3, qd_sigma=1e-2)
    var = (2.0 ** 2 * 1e-6 + 3.0 ** 2 * 1e-4) + (1.0 ** 2 * 1e-6 + 4.0 ** 2 * 1e-4)
    assert d0 == pytest.approx(3 * math.sqrt(var))
    # an encoder step Δ adds Δ²/12 to the variance of q
    assert ex.noise_dead_zone(P, q_step=0.012) == pytest.approx(3 * math.sqrt((4 + 1) * 0.012 ** 2 / 12))
    # noise in s from simulated draws: |s| ≤ d0 at least 8/9 of the time (Markov), here far more often
    g = torch.Generator().manual_seed(0)
    nu_q, nu_qd = 1e-3 * torch.randn(20000, 2, generator=g, dtype=torch.float64), \
        1e-2 * torch.randn(20000, 2, generator=g, dtype=torch.float64)
    s = P[:, 1, 0] * nu_q + P[:, 1, 1] * nu_qd
    assert float((s.norm(dim=-1) <= d0).double().mean()) > 8 / 9


def test_radius_scales_with_the_root_of_the_rule_count():
    assert ex.rule_scaled_radius(2) == 2000.0 and ex.rule_scaled_radius(3) == 8000.0
    assert ex.rule_scaled_radius(4) == 32000.0


def test_seed_generators_are_distinct_per_kind_and_seed():
    draws = {(s, k): torch.rand(4, generator=ex.draw_generator(s, k)) for s in (0, 1) for k in range(4)}
    assert len({tuple(v.tolist()) for v in draws.values()}) == 8
    assert torch.equal(torch.rand(4, generator=ex.draw_generator(1, ex.LSQ)), draws[(1, ex.LSQ)])


def _iv(m, lo=None, hi=None):
    return {"median": m, "lo": m if lo is None else lo, "hi": m if hi is None else hi, "seeds": 32, "coverage": 0.98}


def _row(e, u, tuned=None):
    row = {"summary": {"rms_last_period": [_iv(e), _iv(e)], "rms_torque": [_iv(u), _iv(u)]},
           "diverged": [False] * 32, "seeds": 32, "curve": {"median": [[e, e]] * 6}}
    if tuned:
        row["tuned"] = tuned
    return row


def test_tuned_bullet_counts_the_baselines_beaten_on_error_at_no_more_torque():
    cfg = {"periods": 10.0, "tolerance": 0.05}
    data = {"payload": {"config": cfg, "metrics": {"fuzzy (tuned)": _row(1e-3, 100.0, "fuzzy"),
                                                   "PD (tuned)": _row(2e-3, 120.0, "pd")}}}
    assert "**1 of 1 tuned baselines**" in comparison_bullets(data)
    data["payload"]["metrics"]["PID (tuned)"] = _row(5e-4, 200.0, "pid")  # lower error than the fuzzy one
    assert "**1 of 2 tuned baselines**" in comparison_bullets(data)
    data["payload"]["metrics"]["PID (tuned)"] = _row(2e-3, 90.0, "pid")  # less torque than the fuzzy one
    assert "**1 of 2 tuned baselines**" in comparison_bullets(data)
    data["payload"]["metrics"]["PID (tuned)"] = _row(2e-3, 100.0, "pid")  # the same torque: no more for the fuzzy
    assert "**2 of 2 tuned baselines**" in comparison_bullets(data)


def test_evaluation_seeds_stay_below_the_tuning_seeds():
    from neurofuzzy.errors import ConfigError

    ex.check_evaluation_seeds(ex.scenario_config("payload", {"seed": ex.EVAL_SEED_LIMIT - 32, "batch": 32}))
    with pytest.raises(ConfigError, match="evaluation seeds must stay below"):
        ex.check_evaluation_seeds(ex.scenario_config("payload", {"seed": ex.EVAL_SEED_LIMIT - 31, "batch": 32}))
    # the tuner builds its training set from the same scenarios, with seeds from the limit on
    assert ex.scenario_config("montecarlo", {"seed": ex.EVAL_SEED_LIMIT}).seed == ex.EVAL_SEED_LIMIT


def test_metrics_json_keeps_infinities_apart_from_missing_values(tmp_path):
    """+inf (a diverged seed's cost, "never") survives metrics.json, so a table re-rendered from the
    file says what the fresh one said; NaN is written as null."""
    assert strict_json([math.nan, math.inf, -math.inf, 1.5]) == [None, "inf", "-inf", 1.5]
    cfg = {"periods": 10.0, "tolerance": 0.05}
    data = {"payload": {"config": cfg, "metrics": {"fuzzy (tuned)": _row(1e-3, 100.0, "fuzzy"),
                                                   "PD (tuned)": _row(math.inf, 120.0, "pd")}}}
    ev._write_json(tmp_path / "metrics.json", data)
    back = ev._kept(tmp_path / "metrics.json", [])
    assert back == data and back["payload"]["metrics"]["PD (tuned)"]["summary"]["rms_last_period"][0]["median"] == math.inf
    assert comparison_bullets(back) == comparison_bullets(data)


def _band(median, lo, hi, reached=32):
    return {"median": median, "lo": lo, "hi": hi, "min": 5.0, "max": 400.0, "reached": reached, "seeds": 32}


def _long(a, b):
    rows = {"fuzzy ρ=0.01": {"periods_to_band": a}, "fuzzy ρ=0.5": {"periods_to_band": b}}
    return {"paper_long": {"config": {"periods": 500.0, "tolerance": 0.05}, "metrics": {}, "long_horizon": rows}}


def test_sooner_is_claimed_only_where_the_intervals_of_the_medians_lie_apart():
    """"which ρ enters the band sooner" names a ρ only where the two intervals do not overlap; otherwise the
    bullet says the difference is within the seed noise."""
    apart = comparison_bullets(_long(_band(20.0, 15.0, 25.0), _band(50.0, 40.0, 60.0)))
    assert "sooner: **fuzzy ρ=0.01**" in apart and "intervals lie apart" in apart
    close = comparison_bullets(_long(_band(37.0, 25.0, 45.0), _band(49.0, 40.0, 60.0)))
    assert "within the seed noise" in close and "sooner: **" not in close


def test_never_is_claimed_only_where_the_whole_interval_is_never():
    """A median of "never" whose interval reaches a finite period is not written as "never"."""
    from neurofuzzy.experiments.report.comparisons import from_period

    assert from_period(_band(math.inf, math.inf, math.inf), 500).startswith("never within 500 periods")
    tie = from_period(_band(math.inf, 300.0, math.inf), 500)
    assert not tie.startswith("never") and "within the seed noise" in tie
    assert from_period(_band(37.0, 30.0, 45.0), 500) == "from period 37 [30, 45] on"


def test_lower_is_claimed_only_where_the_intervals_lie_apart():
    from neurofuzzy.experiments.report.comparisons import interval_order

    assert interval_order(_iv(1.0, 0.9, 1.1), _iv(2.0, 1.8, 2.2)) == -1
    assert interval_order(_iv(2.0, 1.8, 2.2), _iv(1.0, 0.9, 1.1)) == 1
    assert interval_order(_iv(1.0, 0.9, 1.9), _iv(2.0, 1.8, 2.2)) == 0
    cfg = {"periods": 10.0, "tolerance": 0.05}
    overlap = {"payload": {"config": cfg, "metrics": {"fuzzy (tuned)": _row(1e-3, 100.0, "fuzzy"),
                                                      "PD (tuned)": _row(2e-3, 120.0, "pd")}}}
    overlap["payload"]["metrics"]["fuzzy (tuned)"]["summary"]["rms_last_period"] = [_iv(1e-3, 5e-4, 2.5e-3)] * 2
    text = comparison_bullets(overlap)
    assert "**0 of 1 tuned baselines**" in text and "within the seed noise" in text


def test_the_tuned_bullet_carries_the_pareto_verdict_or_why_it_is_skipped():
    cfg = {"periods": 10.0, "tolerance": 0.05}
    data = {"payload": {"config": cfg, "metrics": {"fuzzy (tuned)": _row(1e-3, 100.0, "fuzzy"),
                                                   "PD (tuned)": _row(2e-3, 120.0, "pd")},
                        "pareto": {"verdicts": {"PD (tuned)": "crosses"}, "trials": {}}}}
    assert "Pareto: the fuzzy controller's front crosses this baseline's" in comparison_bullets(data)
    data["payload"]["pareto"] = {"skipped": "no trials file f"}
    assert "Pareto comparison of the tuner trials: skipped — no trials file f." in comparison_bullets(data)
