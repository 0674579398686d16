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
