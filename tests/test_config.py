"""ExperimentConfig: unknown keys and wrongly typed values are ConfigErrors, never TypeErrors."""
import pytest

from neurofuzzy import ConfigError
from neurofuzzy.experiments.config import ExperimentConfig, apply_overrides, load_config


@pytest.mark.parametrize("item", [
    'gains=["a",1]', "gains=[100]", "rhos=[true]", "rhos=[]", "rhos=[-1]", "adaptation_weights=[1,2]",
    'adaptation_weights=[[1,2,3,4],[1,2,3,"x"]]', "q0=[1]", "periods=0", "batch=0", "dt=nan",
    "robot=scara", "bogus=1", "control_period=0.0015",
])
def test_bad_values_are_config_errors(item):
    with pytest.raises(ConfigError):
        apply_overrides(ExperimentConfig(), [item])


def test_presets_load_and_round_trip():
    for name in ("paper", "physical", "montecarlo", "three_link", "quick"):
        cfg = load_config(name)
        assert ExperimentConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="presets"):
        load_config("nope")
