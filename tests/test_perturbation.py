"""The rounding-level perturbation of θ(0): its size, its determinism per seed, what it touches, and
how the evaluation reads the change of each metric."""
import math

import pytest
import torch

from neurofuzzy.control.baselines import ControllerBank, PDController, SlotineLiController
from neurofuzzy.control.controller import AdaptiveFuzzyController
from neurofuzzy.errors import ConfigError
from neurofuzzy.experiments import perturbation as PT
from neurofuzzy.experiments import results as R
from neurofuzzy.plants.arms import TwoLinkArm


def _fuzzy(B=3):
    c = AdaptiveFuzzyController(2, batch_shape=(B,), dtype=torch.float64)
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for t in (c.implication.theta_c, c.implication.alpha, c.defuzzification.omega):
            t.copy_(torch.rand(t.shape, generator=g, dtype=torch.float64) + 0.5)
    return c


@pytest.mark.parametrize("rel", [1e-12, 1e-6])
def test_each_entry_of_theta_changes_by_the_stated_relative_amount(rel):
    """Every entry of θ = (θ_c, α, ω) moves by rel relative (up to the rounding of the product), so
    |θ' − θ| / |θ| = rel for every element."""
    c = _fuzzy()
    before = c.theta.clone()
    mask = PT.perturb_theta_(c, [0, 1, 2], rel)
    after = c.theta
    assert mask.tolist() == [True, True, True]
    ratio = (after - before).abs() / before.abs()
    assert torch.allclose(ratio, torch.full_like(ratio, rel), rtol=1e-3, atol=0)
    norm = (after - before).flatten(1).norm(dim=1) / before.flatten(1).norm(dim=1)
    assert torch.allclose(norm, torch.full_like(norm, rel), rtol=1e-3)


def test_the_perturbation_is_deterministic_per_seed_and_differs_between_seeds():
    """The same seed perturbs the same way in every run; two seeds draw different signs."""
    a, b = _fuzzy(), _fuzzy()
    PT.perturb_theta_(a, [5, 6, 7], 1e-6)
    PT.perturb_theta_(b, [5, 6, 7], 1e-6)
    assert torch.equal(a.theta, b.theta)
    c = _fuzzy()
    PT.perturb_theta_(c, [7, 6, 5], 1e-6)
    assert torch.equal(c.theta[1], a.theta[1]) and not torch.equal(c.theta[0], a.theta[0])
    signs = [torch.randint(0, 2, (50,), generator=PT.perturbation_generator(s)) for s in range(4)]
    assert len({tuple(x.tolist()) for x in signs}) == 4


def test_a_bank_perturbs_only_its_adaptive_members_rows():
    """In a bank, Slotine–Li's estimates move (by rel) and PD, which adapts nothing, is untouched;
    the mask marks the adaptive rows only."""
    nominal = TwoLinkArm.paper_nominal("physical", dtype=torch.float64)
    sl = SlotineLiController(nominal, batch_shape=(2,))
    bank = ControllerBank({"pd": PDController(2, dtype=torch.float64), "sl": sl}, [2, 2])
    a0 = sl.a_hat.clone()
    mask = PT.perturb_theta_(bank, [0, 1, 0, 1], 1e-9)
    assert mask.tolist() == [False, False, True, True]
    nonzero = a0 != 0
    ratio = ((sl.a_hat - a0).abs() / a0.abs())[nonzero]
    assert torch.allclose(ratio, torch.full_like(ratio, 1e-9), rtol=1e-3)
    assert PT.adapted_parameters(PDController(2)) == []
    with pytest.raises(ConfigError, match="positive relative size"):
        PT.perturb_theta_(bank, [0, 1, 0, 1], 0.0)


def test_relative_change_treats_equal_infinities_as_no_change_and_one_infinity_as_unbounded():
    """0 where the two values agree (two +inf too), +inf where only one is finite, nan stays nan."""
    a = torch.tensor([1.0, math.inf, math.inf, 0.0, math.nan, 2.0], dtype=torch.float64)
    b = torch.tensor([1.5, math.inf, 3.0, 1.0, 1.0, 2.0], dtype=torch.float64)
    d = R.relative_change(a, b)
    assert d[:4].tolist() == [0.5, 0.0, math.inf, math.inf] and math.isnan(d[4]) and d[5] == 0.0


def test_perturbation_row_gives_the_largest_change_and_the_seeds_over_one_percent_per_joint():
    base = {"m": torch.tensor([[1.0, 1.0], [2.0, 1.0], [4.0, 1.0]], dtype=torch.float64),
            "p": torch.tensor([3.0, 3.0, 3.0], dtype=torch.float64)}
    twin = {"m": torch.tensor([[1.0, 1.0], [2.1, 1.0], [4.0 + 4e-12, 1.0]], dtype=torch.float64),
            "p": torch.tensor([3.0, 4.0, 3.0], dtype=torch.float64)}
    row = R.perturbation_row(base, twin, 1e-12)
    assert row["rel"] == 1e-12 and row["over"] == {"m": [1, 0], "p": [1]}
    assert row["max"]["m"][0] == pytest.approx(0.05) and row["max"]["m"][1] == 0.0
    assert row["max"]["p"] == [pytest.approx(1 / 3)]


def test_a_scenario_run_with_perturb_reruns_exactly_its_adaptive_entries():
    """evaluate(..., perturb=rel): the fuzzy variants, the ablation and Slotine–Li carry a rerun with θ(0)
    perturbed, PD and computed torque (nothing adapted) none; over a few steps every metric moves by
    rounding only, and the rows carry the change per metric."""
    from neurofuzzy.experiments import scenarios as ex

    runs = ex.evaluate(["paper"], {"periods": 0.005, "batch": 2}, perturb=1e-12)["paper"]["runs"]
    rerun = {label for label, o in runs.items() if o.perturbed is not None}
    assert rerun == {label for label in runs if label.startswith(("fuzzy", "no learning", "Slotine"))}
    cfg = ex.scenario_config("paper", {"periods": 0.005, "batch": 2}).to_dict()
    for label in rerun:
        row = R.row_of(runs[label], cfg)
        assert row["perturbation"]["rel"] == 1e-12
        assert max(row["perturbation"]["max"]["rms_last_period"]) < 1e-6, label
    assert "perturbation" not in R.row_of(runs["PD (no model)"], cfg)
