"""Tuned presets: the files ``neurofuzzy/experiments/configs/tuned/<controller>.json`` a study writes, and
how to build a controller from one.

A preset holds ``controller`` (a name of :data:`~neurofuzzy.experiments.tuning.spaces.SPACES`), ``params``
(the chosen trial's values), ``constructor`` (how they map onto the constructor), the training
objective and its parts, and the ``study`` that produced it (command, study name, storage, sampler,
seeds, budget, horizon, date); a preset of the current tuner also holds ``validation`` (the
validation set and the chosen seed's scores there), ``tuner_seeds`` (every tuner seed's best
parameters with their training and validation objective) and ``range_check``
(:mod:`~neurofuzzy.experiments.tuning.tuner`). Beside it, ``<controller>.trials.json`` lists every
trial of every tuner seed (:func:`save_trials`).

Mapping onto the constructors (``n`` joints, ``nominal`` the setup's nominal model)::

    pd            PDController(n, kp=kp, kv=kv)                    gains shared by the joints
    pid           PIDController(n, kp=kp, kv=kv, ki=ki)
    ct_nominal    ComputedTorqueController(nominal, kp=kp, kv=kv)
    ct_nominal_i  ComputedTorqueController(nominal, kp=kp, kv=kv, ki=ki)
    slotine_li    SlotineLiController(nominal, lam=lam, kd=kd, gamma=nominal_scaled_gamma(nominal, gamma_nom))
                  (older files: gamma, the scalar Γ = gamma · I)
    fuzzy         config keys gains=[kp, kv], rhos=[rho_factor · γ*(kp, kv)],
                  adaptation_weights=fuzzy_weights(r_c, r_w), d0=d0
                  (R_1^(c) = r_c, R_2^(c) = r_c/2, R_i^(i) = r_w, R_i^(j) = 2/3 r_w, α fixed;
                  older files: rho absolute, the setup's gains)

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
from .spaces import (
    CONTROLLERS,
    LEGACY_PARAMS,
    SPACES,
    build_batch,
    fuzzy_weights,
    gamma_star,
)

__all__ = ["PRESET_DIR", "TunedPreset", "load_preset", "save_preset", "save_trials", "trials_path", "preset_names"]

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
        """The file's own label (what it was tuned as), else the search space's."""
        return str(self.data.get("label") or SPACES[self.controller].label)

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
        out = {"adaptation_weights": [[("inf" if v == float("inf") else v) for v in row]
                                      for row in fuzzy_weights(p["r_c"], p["r_w"])], "d0": p["d0"]}
        if "rho_factor" not in p:  # an older file: absolute ρ at the setup's gains
            return {"rhos": [p["rho"]], **out}
        q_weight = self.data.get("q_weight", 10.0)
        return {"gains": [p["kp"], p["kv"]], "rhos": [p["rho_factor"] * gamma_star(p["kp"], p["kv"], q_weight)],
                **out}

    @property
    def range_ok(self) -> bool | None:
        """The range check's verdict (``None`` for a file written before the check)."""
        check = self.data.get("range_check")
        return None if check is None else bool(check["ok"])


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
    if isinstance(params, dict) and name in LEGACY_PARAMS and sorted(params) == sorted(LEGACY_PARAMS[name]):
        want = list(LEGACY_PARAMS[name])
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


def trials_path(controller: str, directory: str | Path) -> Path:
    """``<directory>/<controller>.trials.json``."""
    return Path(directory) / f"{controller}.trials.json"


def save_trials(controller: str, records: list, directory: str | Path) -> Path:
    """Write the trial records (``{tuner_seed, number, params, objective, e_last, u_rms, peak,
    diverged}`` each; a JSON list) as ``<directory>/<controller>.trials.json`` and return the path."""
    path = trials_path(controller, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(records, indent=1, ensure_ascii=False) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))
    return path
