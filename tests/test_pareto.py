"""The Pareto statement of the tuned comparison: fronts of (whole-run torque, last-period error) points,
the verdict between two fronts, the trials-file reader and the section that skips without trials."""
import json
import math

import pytest

from neurofuzzy.errors import ConfigError
from neurofuzzy.experiments import pareto as PA
from neurofuzzy.experiments.tuning.objective import PEAK_LIMIT


def test_front_keeps_exactly_the_non_dominated_points_sorted_by_torque():
    """A point is on the front iff no other point has no more torque and no more error (one strictly less)."""
    pts = [(3.0, 1.0), (1.0, 3.0), (2.0, 2.0), (2.5, 2.5), (1.0, 4.0), (2.0, 2.0), (4.0, 1.0)]
    assert PA.pareto_front(pts) == [(1.0, 3.0), (2.0, 2.0), (3.0, 1.0)]
    assert PA.pareto_front([]) == []


@pytest.mark.parametrize("seed", range(5))
def test_front_of_random_points_matches_the_definition(seed):
    """On random clouds the front equals the brute-force set of points no other point dominates."""
    import random

    rnd = random.Random(seed)
    pts = [(rnd.random(), rnd.random()) for _ in range(60)]
    brute = sorted(p for p in pts if not any(q != p and q[0] <= p[0] and q[1] <= p[1] for q in pts))
    assert PA.pareto_front(pts) == brute


def test_verdicts_dominates_is_dominated_crosses_equal_and_undecided():
    """Dominates: the other front is weakly dominated everywhere and some own point beats it; crosses: each
    front has a point the other does not weakly dominate; equal fronts; an empty front decides nothing."""
    base = [(1.0, 3.0), (2.0, 2.0), (3.0, 1.0)]
    better = [(1.0, 2.5), (2.0, 2.0), (3.0, 1.0)]  # lower error at torque 1, the same elsewhere
    assert PA.front_verdict(better, base) == "dominates"
    assert PA.front_verdict(base, better) == "is dominated by"
    crossing = [(0.5, 3.5), (2.0, 2.5)]  # cheaper start, worse at torque 2
    assert PA.front_verdict(crossing, base) == "crosses" and PA.front_verdict(base, crossing) == "crosses"
    assert PA.front_verdict(base, list(base)) == "equal"
    assert PA.front_verdict([], base) == "undecided" and PA.front_verdict(base, []) == "undecided"
    assert set(PA.VERDICTS) >= {"dominates", "is dominated by", "crosses", "equal", "undecided"}


def _trial(u, e, peak=100.0, diverged=0, number=0):
    return {"tuner_seed": 0, "number": number, "params": {"x": 1.0}, "objective": e + 1e-6 * u, "e_last": e,
            "u_rms": u, "peak": peak, "diverged": diverged}


def test_reader_returns_none_without_a_file_refuses_a_malformed_one_and_keeps_feasible_trials(tmp_path):
    """No file: None (the report skips); a file that is not a list of complete trials: ConfigError naming
    it; feasible = no diverged robot, peak within U_max, finite values."""
    assert PA.load_trials("fuzzy", tmp_path) is None
    (tmp_path / "pd.trials.json").write_text(json.dumps([{"number": 1}]))
    with pytest.raises(ConfigError, match="pd.trials.json"):
        PA.load_trials("pd", tmp_path)
    rows = [_trial(1.0, 2.0), _trial(1.0, 1.0, diverged=1), _trial(1.0, 0.5, peak=2 * PEAK_LIMIT),
            {**_trial(1.0, 0.1), "e_last": None}]
    (tmp_path / "fuzzy.trials.json").write_text(json.dumps(rows))
    trials = PA.load_trials("fuzzy", tmp_path)
    assert len(trials) == 4 and math.isnan(trials[3].e_last)
    assert PA.feasible_points(trials) == [(1.0, 2.0)]


def _row(tuned, e, u):
    return {"tuned": tuned, "rms_last_period": [[e, e]] * 3, "rms_torque": [[u, u]] * 3}


def test_section_skips_with_a_reason_and_gives_a_verdict_per_baseline_with_trials(tmp_path):
    """Without the fuzzy trials the section says which file is missing; with them each tuned baseline
    gets its verdict, or the reason it has none."""
    metrics = {"fuzzy (tuned)": _row("fuzzy", 1e-3, 100.0), "PD (tuned)": _row("pd", 2e-3, 120.0),
               "PID (tuned)": _row("pid", 2e-3, 120.0)}
    skipped = PA.pareto_section(metrics, tmp_path)
    assert "fuzzy.trials.json" in skipped["skipped"]
    assert "no tuned fuzzy entry" in PA.pareto_section({"PD (tuned)": metrics["PD (tuned)"]}, tmp_path)["skipped"]
    (tmp_path / "fuzzy.trials.json").write_text(json.dumps([_trial(1.0, 1.0), _trial(2.0, 0.5, number=1)]))
    (tmp_path / "pd.trials.json").write_text(json.dumps([_trial(1.5, 2.0)]))
    sec = PA.pareto_section(metrics, tmp_path)
    assert sec["verdicts"]["PD (tuned)"] == "dominates"
    assert sec["verdicts"]["PID (tuned)"].startswith("skipped: no trials file")
    assert sec["trials"]["fuzzy"]["front"] == [[1.0, 1.0], [2.0, 0.5]]
    assert sec["trials"]["fuzzy"]["evaluated"] == [100.0, 1e-3]


def test_the_figure_draws_every_controllers_trials_front_and_evaluated_point(tmp_path):
    """One scatter of trials, one step line per front (legend: label and feasible count) and one star each."""
    from neurofuzzy.experiments.report import figures as plots

    section = {"fuzzy": {"label": "fuzzy (tuned)", "trials": 3, "points": [[1.0, 1.0], [2.0, 0.5], [3.0, 0.9]],
                         "front": [[1.0, 1.0], [2.0, 0.5]], "evaluated": [1.5, 0.8]},
               "pd": {"label": "PD (tuned)", "trials": 1, "points": [[1.5, 2.0]], "front": [[1.5, 2.0]],
                      "evaluated": [1.4, 2.1]}}
    fig = plots.pareto_fronts(section, title="payload")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["fuzzy (tuned) (3 feasible)", "PD (tuned) (1 feasible)"]
    plots.save(fig, tmp_path / "p.png")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
