"""``python -m eval --quick``: every scenario's short run is a valid config, its payload change inside it."""
import pytest
import torch

from neurofuzzy.app.evaluate import QUICK, quick_overrides
from neurofuzzy.experiments import scenarios as ex


@pytest.mark.parametrize("name", list(ex.SCENARIOS))
@pytest.mark.parametrize("overrides", [{}, {"periods": 0.004}])
def test_quick_run_of_every_scenario_is_valid_and_keeps_its_payload_at_the_same_fraction(name, overrides):
    """A scenario whose payload changes at a set time (payload_mid: 5.5 of its periods) gets that change at
    the same fraction of the quick run; the others keep theirs (none: half-way)."""
    full = ex.scenario_config(name)
    cfg = ex.scenario_config(name, quick_overrides(name, overrides)).validate()
    assert cfg.periods == overrides.get("periods", QUICK["periods"])
    if full.payload_time is None:
        assert cfg.payload_time is None
    else:
        assert cfg.payload_time / (cfg.periods * ex.PERIOD) == pytest.approx(full.payload_time / (full.periods * ex.PERIOD))


def test_an_explicit_payload_time_wins():
    assert quick_overrides("payload_mid", {"payload_time": 0.25})["payload_time"] == 0.25


def test_small_batches_run_torch_engines_on_one_thread_and_leave_numba_its_own():
    """``few_threads``: one torch thread for a torch engine (or ``"auto"``) with at most 64 robots;
    the numba engine keeps torch's count, from which it picks its threads by a segment's work."""
    before = torch.get_num_threads()
    cpu = torch.device("cpu")
    try:
        torch.set_num_threads(2)
        with ex.few_threads(8, cpu, "fused"):
            assert torch.get_num_threads() == 1
        with ex.few_threads(8, cpu, "auto"):
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
        with ex.few_threads(8, cpu, "numba"):
            assert torch.get_num_threads() == 2
        with ex.few_threads(128, cpu, "fused"):
            assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
