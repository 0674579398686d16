"""Tuned presets: the files ``neurofuzzy/experiments/configs/tuned/<controller>.json`` a study writes, and
how to build a controller from one.

A preset holds ``controller`` (a name of :data:`~neurofuzzy.experiments.tuning.spaces.SPACES`), ``params``
(the best trial's values), ``constructor`` (how they map onto the constructor), the objective
value and its parts, and the ``study`` that produced it (command, study name, storage, sampler,
seeds, budget, horizon, date).

Mapping onto the constructors (``n`` joints, ``nominal`` the setup's nominal model)::

    pd            PDController(n, kp=kp, kv=kv)                    gains shared by the joints
    pid           PIDController(n, kp=kp, kv=kv, ki=ki)
    ct_nominal    ComputedTorqueController(nominal, kp=kp, kv=kv)
    ct_nominal_i  ComputedTorqueController(nominal, kp=kp, kv=kv, ki=ki)
    slotine_li    SlotineLiController(nominal, lam=lam, kd=kd, gamma=gamma)
    fuzzy         config keys rhos=[rho], adaptation_weights=fuzzy_weights(r_c, r_w), d0=d0
                  (R_1^(c) = r_c, R_2^(c) = r_c/2, R_i^(i) = r_w, R_i^(j) = 2/3 r_w, α fixed)

:meth:`TunedPreset.controller` builds any of them with ``batch_shape (B,)`` for a
:class:`~neurofuzzy.experiments.scenarios.Setup`; :meth:`TunedPreset.config_overrides` gives the fuzzy
controller's config keys, for :func:`~neurofuzzy.experiments.scenarios.paper_variants` and friends.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from ..._files import atomic_write
from ...errors import ConfigError
from ..config import CONFIG_DIR
from ..scenarios import Setup
from .spaces import CONTROLLERS, SPACES, build_batch, fuzzy_weights

__all__ = ["PRESET_DIR", "TunedPreset", "load_preset", "save_preset", "preset_names"]

#: Where the committed presets live (package data).
PRESET_DIR = CONFIG_DIR / "tuned"


@dataclass
class TunedPreset:
    """One tuned controller (see the module docstring for the file's keys)."""

    controller: str
    params: dict
    data: dict  # the whole file

    @property
    def label(self) -> str:
        return SPACES[self.controller].label

    def controller_for(self, setup: Setup, batch: int) -> torch.nn.Module:
        """The tuned controller with ``batch_shape (batch,)`` for ``setup`` (its dtype, device, nominal
        model; the fuzzy one initialised as :func:`~neurofuzzy.experiments.scenarios.build_fuzzy` does, with
        the setup's seed for c_u(0))."""
        return build_batch(self.controller, setup, [self.params], batch)

    def config_overrides(self) -> dict:
        """Fuzzy only: the :class:`~neurofuzzy.ExperimentConfig` keys of the tuned values."""
        if self.controller != "fuzzy":
            raise ConfigError(f"config_overrides is the fuzzy controller's; {self.controller!r} is built "
                              f"with controller_for(setup, batch)")
        p = self.params
        return {"rhos": [p["rho"]], "adaptation_weights": [[("inf" if v == float("inf") else v) for v in row]
                                                           for row in fuzzy_weights(p["r_c"], p["r_w"])],
                "d0": p["d0"]}


def preset_names(directory: str | Path | None = None) -> list[str]:
    """The presets present, in the order of :data:`~neurofuzzy.experiments.tuning.spaces.CONTROLLERS`."""
    d = Path(directory) if directory is not None else PRESET_DIR
    return [c for c in CONTROLLERS if (d / f"{c}.json").is_file()]


def load_preset(name_or_path: str | Path, directory: str | Path | None = None) -> TunedPreset:
    """A tuned preset by controller name (from ``directory``, default :data:`PRESET_DIR`) or by path."""
    path = Path(name_or_path)
    if path.suffix != ".json":
        path = (Path(directory) if directory is not None else PRESET_DIR) / f"{name_or_path}.json"
    if not path.is_file():
        raise ConfigError(f"tuned preset {str(name_or_path)!r} not found at {path}; present: "
                          f"{preset_names(path.parent) or 'none'}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"tuned preset {path} is not valid JSON: {err}") from None
    name = data.get("controller") if isinstance(data, dict) else None
    if name not in SPACES:
        raise ConfigError(f"tuned preset {path}: 'controller' must be one of {list(CONTROLLERS)}, got {name!r}")
    want = [p.name for p in SPACES[name].params]
    params = data.get("params")
    if not isinstance(params, dict) or sorted(params) != sorted(want) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0 for v in params.values()):
        raise ConfigError(f"tuned preset {path}: 'params' must hold positive numbers for {want}, got {params!r}")
    return TunedPreset(name, {k: float(v) for k, v in params.items()}, data)


def save_preset(data: dict, directory: str | Path) -> Path:
    """Write ``data`` as ``<directory>/<controller>.json`` (atomically) and return the path."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{data['controller']}.json"
    text = json.dumps(data, indent=2, ensure_ascii=False) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))
    return path
