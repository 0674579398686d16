"""The metrics that show the whole run (start-up transient, torque after it, peak against the tuner's
limit, the payload step's response), the seeds of each scenario (sampled robots or one run), and the
tables that show them."""
import dataclasses
import math

import pytest
import torch

from neurofuzzy.experiments import results as R
from neurofuzzy.experiments import scenarios as ex
from neurofuzzy.experiments.report import tables as T
from neurofuzzy.experiments.tuning.objective import PEAK_LIMIT
from neurofuzzy.sim import metrics as M
from neurofuzzy.sim.period_stats import PeriodStats


def _stats(e_max, e_sq=None, u_sq=None, u_peak=None, steps=10):
    """Statistics of B elements over P periods of 8 s with the given per-period values. Shape: (B, P, n)."""
    e_max = torch.tensor(e_max, dtype=torch.float64)
    B, P, n = e_max.shape
    st = PeriodStats.zeros(8.0, 0, B, P, n)
    st.steps[:] = steps
    st.e_max[:] = e_max
    st.e_sq[:] = e_max.square() * steps if e_sq is None else torch.tensor(e_sq, dtype=torch.float64)
    st.u_sq[:] = 0.0 if u_sq is None else torch.tensor(u_sq, dtype=torch.float64)
    st.u_peak[:] = 0.0 if u_peak is None else torch.tensor(u_peak, dtype=torch.float64)
    return st


def test_torque_after_the_first_period_leaves_the_start_up_out():
    """The RMS torque after period 1 uses the steps of periods 2… only; a one-period run has none (nan)."""
    st = _stats([[[0.1], [0.1], [0.1]]], u_sq=[[[1e6 * 10], [4.0 * 10], [16.0 * 10]]])
    assert M.rms_torque_after_first(st)[0, 0].item() == pytest.approx(math.sqrt(10.0))
    assert math.isnan(M.rms_torque_after_first(_stats([[[0.1]]]))[0, 0].item())


def test_step_response_counts_from_the_period_holding_the_step():
    """The peak error from the step's period on, and the whole periods from it until max |e| stays in the
    band (0: inside throughout, +inf: outside in the last period)."""
    st = _stats([[[0.01], [0.02], [0.30], [0.10], [0.01]],   # leaves the band at the step, back after 2 periods
                 [[0.01], [0.02], [0.02], [0.01], [0.01]],   # never leaves it
                 [[0.01], [0.02], [0.30], [0.20], [0.10]]])  # not back by the end
    out = M.step_response(st, t_step=2 * 8.0 + 3.0, tol=0.05)
    assert out["peak_error_after_step"][:, 0].tolist() == [0.30, 0.02, 0.30]
    assert out["periods_to_reenter_band"].tolist() == [2.0, 0.0, math.inf]


def test_transient_metrics_are_infinite_for_a_diverged_robot_and_include_the_step_only_with_one():
    st = _stats([[[0.2], [0.01]], [[0.2], [0.01]]], u_sq=[[[10.0], [10.0]]] * 2)
    div = torch.tensor([False, True])
    out = M.transient_metrics(st, div)
    assert set(out) == {"rms_whole_run", "rms_first_period", "rms_torque_after_first"}
    assert out["rms_first_period"][0, 0].item() == pytest.approx(0.2)
    assert all(math.isinf(v[1].flatten()[0].item()) for v in out.values())
    assert "periods_to_reenter_band" in M.transient_metrics(st, div, t_step=8.0)


def test_peak_torque_is_read_against_the_tuners_limit():
    """peak_torque_over_limit: the peak |u| over joints and steps over U_max of the tuning objective."""
    st = _stats([[[0.01, 0.01]]], u_peak=[[[2e3, 1.5e4]]])
    cfg = {"tolerance": 0.05, "periods": 1.0, "payload_factor": 1.0}
    per = R.per_seed_metrics(st, torch.tensor([False]), cfg)
    assert per["peak_torque_over_limit"].tolist() == [1.5e4 / PEAK_LIMIT]
    assert "peak_error_after_step" not in per
    assert R.step_time({"payload_factor": 2.0, "periods": 10.0, "payload_time": None}) == 5 * ex.PERIOD
    assert R.step_time({"payload_factor": 2.0, "periods": 10.0, "payload_time": 44.0}) == 44.0


@pytest.mark.parametrize("name", list(ex.SCENARIOS))
def test_every_scenario_samples_its_robots_or_runs_its_baselines_once(name):
    """The scenarios on the physical arm (and three_link, montecarlo) draw one robot per seed with ±20 %
    inertial error; the paper's scenarios keep the printed plant and run each baseline once."""
    cfg = ex.scenario_config(name)
    if name in ("paper", "paper_long", "bias"):
        assert cfg.uncertainty == 0 and ex.baseline_seeds(cfg) == 1
    else:
        assert cfg.uncertainty == pytest.approx(ex.ROBOT_SPREAD) and ex.baseline_seeds(cfg) == cfg.batch
    assert ex.baseline_seeds(cfg, {"q_sigma": 1e-4}) == cfg.batch  # noise drawn per seed: seeds again


def test_sampled_robots_differ_per_seed_and_repeat_for_the_same_seed():
    """Seed j's robot is the same in every build (its ROBOT draws) and differs from seed j + 1's."""
    cfg = ex.scenario_config("physical", {"batch": 3, "periods": 0.01})
    a, b = ex.build_setup(cfg).robot, ex.build_setup(cfg).robot
    assert torch.equal(a.masses, b.masses) and a.masses.shape[0] == 3
    assert not torch.equal(a.masses[0], a.masses[1])
    nominal = ex.build_setup(ex.scenario_config("paper", {"batch": 3})).robot
    assert nominal.masses.dim() == 1


def _iv(m, lo=None, hi=None):
    return {"median": m, "lo": m if lo is None else lo, "hi": m if hi is None else hi, "seeds": 3, "coverage": 0.75}


def test_a_one_run_entry_reads_1_run_and_the_whole_run_table_shows_the_new_metrics():
    per = {"rms_whole_run": [_iv(1e-2)] * 2, "rms_first_period": [_iv(2e-2)] * 2,
           "rms_torque_after_first": [_iv(50.0)] * 2, "peak_torque_over_limit": [_iv(0.5)],
           "peak_error_after_step": [_iv(3e-2)] * 2, "periods_to_reenter_band": [_iv(math.inf, 2.0, math.inf)]}
    metrics = {"PD": {"summary": per, "seeds": 1, "deterministic": True, "peak_torque_over_limit": [0.5]},
               "fuzzy": {"summary": per, "seeds": 3, "peak_torque_over_limit": [0.5, 1.2, 0.9]}}
    assert T._seeds_cell(metrics["PD"]) == "1 run" and T._seeds_cell(metrics["fuzzy"]) == "3"
    text = T.whole_run_table("payload", metrics)
    assert "RMS e, first period" in text and "payload step" in text and "| 1/3 |" in text
    assert "never [2, never]" in text
    assert T.pareto_table("payload", {"skipped": "no trials file x"}).endswith("skipped — no trials file x.")


def test_unseen_with_one_trained_controller_runs_it_on_the_first_seeds_robot():
    """With a checkpoint's one controller the two trained rows are seed 0 on seed 0's sampled robot; the
    other rows keep every seed."""
    cfg = ex.scenario_config("unseen", {"periods": 0.005, "batch": 2})
    one = ex.build_fuzzy(ex.build_setup(dataclasses.replace(cfg, batch=1)), ex.paper_variants(cfg)[-1:], 1)
    runs = ex.evaluate(["unseen"], {"periods": 0.005, "batch": 2}, trained=one)["unseen"]["runs"]
    assert runs["trained, adaptation on"].seeds == [0] and runs["trained, adaptation frozen"].seeds == [0]
    assert runs["computed torque, nominal model"].seeds == [0, 1]
