"""Experiment configuration: one dataclass, a docstring per field, strict keys.

A config is built from a preset name (``neurofuzzy/experiments/configs/<name>.json``) or a dict,
then overridden field by field (``key=value`` strings from the command line).
Unknown keys and values of the wrong type are :class:`~neurofuzzy.ConfigError`.
The checkpoint stores the config it ran with (:meth:`ExperimentConfig.to_dict`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from ..errors import ConfigError
from ..sim.engines import ENGINE_NAMES
from ..sim.trajectories import PaperTrajectory

__all__ = ["ExperimentConfig", "CONFIG_DIR", "load_config", "apply_overrides", "SEED_LIMIT", "INFINITE_OK",
           "EXPERIMENT_NAME"]

#: Where the named presets live (``neurofuzzy/experiments/configs/*.json``, package data: every install has them).
CONFIG_DIR = Path(__file__).resolve().parent / "configs"
#: Seeds of a run are ``seed … seed + batch − 1``, each below this bound (``torch.manual_seed(4 · seed + 3)``
#: must fit a signed 64-bit int).
SEED_LIMIT = 2 ** 61
#: The float fields that may be ``inf`` (``d0=inf``: a dead zone that never ends adaptation; ``"inf"`` on the command
#: line); every other float field must be finite, and NaN is refused everywhere.
INFINITE_OK = ("d0",)
#: What an experiment name may be: it becomes a folder name under ``--runs-dir``, so no ``/``, ``..``,
#: NUL or leading dot: letters, digits, ``_``, ``-``, ``.`` and ``+``, 1-100 characters.
EXPERIMENT_NAME = re.compile(r"[A-Za-z0-9_+\-][A-Za-z0-9_+.\-]{0,99}")


@dataclass
class ExperimentConfig:
    """Everything a run needs. Field docstrings are the ``#:`` comments."""

    #: Experiment name; runs go under ``runs/<experiment>__<seed>__<time>/`` (:data:`EXPERIMENT_NAME`).
    experiment: str = "paper"
    #: Seed of every random draw (c_u(0), LS region samples, sampled robots); ``0 <= seed`` and
    #: ``seed + batch - 1 < SEED_LIMIT`` (2**61).
    seed: int = 0
    #: Plant: ``"paper"`` (gravity as printed), ``"physical"`` (g0 = 9.81) or ``"planar3"`` (3-link).
    robot: str = "paper"
    #: Disturbance ``d(q̇, t)`` added to u: ``"paper"`` (Sec. 6) or ``"none"``.
    disturbance: str = "paper"
    #: Desired trajectory: ``"paper"`` (Sec. 6, period 8 s) or ``"unseen"`` (other sinusoids, same period).
    trajectory: str = "paper"
    #: Simulated time in trajectory periods (8 s each).
    periods: float = 5.0
    #: Plant integration step (s).
    dt: float = 1e-3
    #: Control period (s), a multiple of dt; the torque is held over it (zero-order hold).
    control_period: float = 1e-3
    #: Plant integrator: ``"rk4"``, ``"semi_implicit"`` or ``"euler"``.
    integrator: str = "rk4"
    #: Attenuation levels ρ of eq. (18): one adaptive controller per entry (Fig. 4: 0.01 and 0.5).
    rhos: list = field(default_factory=lambda: [0.01, 0.5])
    #: What an infeasible ρ (≤ γ*) does: ``"nearest"`` runs at 1.05 γ*; ``"raise"`` refuses it.
    infeasible_rho: str = "nearest"
    #: Error-dynamics gains (k_p, k_v) of eq. (11) (Sec. 6: 100, 65).
    gains: list = field(default_factory=lambda: [100.0, 65.0])
    #: Q_i = q_weight · I₂ in eq. (18) (Sec. 6: 10).
    q_weight: float = 10.0
    #: Block-scalar R_i, shape (n, 2 + n) for (θ_c, α, ω_i1..ω_in); null = the paper's (Sec. 6). "inf" holds a block fixed.
    adaptation_weights: Optional[list] = None
    #: Dead-zone size d0 of Sec. 4.2 (not given in the paper).
    d0: float = 3e-5
    #: Radius of the ball ``M_θ = {|θ_i| ≤ radius}`` of eqs. (22)-(23) (not given in the paper).
    radius: float = 2000.0
    #: ε* of eq. (23) (Sec. 6: 0.05).
    eps_star: float = 0.05
    #: Use the symmetric-G law (25).
    symmetric: bool = True
    #: Normalised fuzzy basis functions ĝ/Σĝ (default) or the paper's raw products (literal).
    normalize: bool = True
    #: Bias matrix C: ``"mean"`` (mean nominal G0 over the samples, default) or ``"paper"`` (c_ij = 1).
    bias: str = "mean"
    #: Samples on the desired trajectory for eq. (28) (Sec. 6: 32 over one period).
    trajectory_samples: int = 32
    #: Extra samples in the region the arm visits for eq. (28) (0 = the paper's trajectory-only fit).
    region_samples: int = 512
    #: Relative ridge λ of the least-squares fit.
    ridge: float = 1e-6
    #: c_u(0) is uniform in (−consequent_range, consequent_range) (Sec. 6: 50).
    consequent_range: float = 50.0
    #: Robots (and controllers) per ρ in one batch.
    batch: int = 1
    #: Relative inertial-parameter error of the sampled robots (0.2 = ±20 %); 0 = the true Sec. 6 robot.
    uncertainty: float = 0.0
    #: Multiply m2 by this factor at ``payload_time`` (1 = no payload change).
    payload_factor: float = 1.0
    #: Time (s) of the payload change, in ``[0, periods · 8)`` (inside the run); null = half-way through the run.
    payload_time: Optional[float] = None
    #: Initial joint positions q(0) (Sec. 6: −1.5, −1.2); q̇(0) = 0. Null = q_d(0).
    q0: Optional[list] = field(default_factory=lambda: [-1.5, -1.2])
    #: Tensor dtype: ``"float64"`` or ``"float32"``.
    dtype: str = "float64"
    #: Torch device: ``"cpu"``, ``"cuda"`` or ``"auto"`` (cuda where present).
    device: str = "cpu"
    #: Record every this many control steps (figures, metrics, logs).
    record_every: int = 10
    #: Write a checkpoint every this many periods (and on SIGINT/SIGTERM and at the end).
    checkpoint_every: float = 1.0
    #: Simulation engine: a name of ``neurofuzzy.sim.engines.ENGINE_NAMES``: ``"auto"`` (the first of
    #: numba, fused, eager that supports the setup), ``"numba"``, ``"fused"``, ``"compile"`` or
    #: ``"eager"`` (see ``simulate``; ``"native"``, an alias, runs ``"numba"``: ``engines.ALIASES``).
    engine: str = "auto"
    #: Tolerance band (rad) for "periods until ``|e|`` stays inside".
    tolerance: float = 0.05

    # ------------------------------------------------------------------ helpers
    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ExperimentConfig":
        """Build from a dict; unknown keys or wrongly typed values raise ``ConfigError``."""
        if not isinstance(data, dict):
            raise ConfigError(f"a config must be a JSON object, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown config key(s) {unknown}; known keys: {sorted(known)}")
        cfg = cls()
        for key, value in data.items():
            setattr(cfg, key, _coerce(key, value))
        cfg.validate()
        return cfg

    def validate(self) -> "ExperimentConfig":
        """Check values; raise ``ConfigError`` naming the field and what is allowed."""
        choices = {
            "robot": ("paper", "physical", "planar3"),
            "disturbance": ("paper", "none"),
            "trajectory": ("paper", "unseen"),
            "integrator": ("rk4", "semi_implicit", "euler"),
            "infeasible_rho": ("nearest", "raise"),
            "bias": ("mean", "paper"),
            "dtype": ("float64", "float32"),
            "device": ("cpu", "cuda", "auto"),
            "engine": ENGINE_NAMES,
        }
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"{key}={getattr(self, key)!r} is not allowed; choose one of {list(allowed)}")
        self._check_names_and_numbers()
        positive = ("periods", "dt", "control_period", "q_weight", "radius", "eps_star", "ridge", "tolerance",
                    "checkpoint_every", "payload_factor")
        for key in positive:
            v = getattr(self, key)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{key} must be a finite positive number, got {v!r}")
        for key in ("batch", "record_every", "trajectory_samples"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{key} must be >= 1, got {getattr(self, key)!r}")
        for key in ("region_samples", "d0", "consequent_range"):
            if not getattr(self, key) >= 0:
                raise ConfigError(f"{key} must be >= 0, got {getattr(self, key)!r}")
        if not 0 <= self.uncertainty < 1:
            raise ConfigError(f"uncertainty must be in [0, 1), got {self.uncertainty!r}")
        if not self.rhos or any(not (_is_number(r) and r > 0) for r in self.rhos):
            raise ConfigError(f"rhos must be a non-empty list of positive numbers, got {self.rhos!r}")
        if len(self.gains) != 2 or any(not (_is_number(g) and g > 0) for g in self.gains):
            raise ConfigError(f"gains must be [k_p, k_v], two positive numbers, got {self.gains!r}")
        if self.q0 is not None and (len(self.q0) != self.n or not all(_is_number(v) for v in self.q0)):
            raise ConfigError(f"q0 must be null or {self.n} numbers for robot {self.robot!r}, got {self.q0!r}")
        w = self.adaptation_weights
        if w is not None:
            ok = isinstance(w, list) and len(w) == self.n and all(
                isinstance(row, list) and len(row) == 2 + self.n
                and all((_is_number(v) and v > 0) or v == "inf" for v in row) for row in w)
            if not ok:
                raise ConfigError(f"adaptation_weights must be null or {self.n} rows of {2 + self.n} positive "
                                  f"numbers or \"inf\" (R_i blocks theta_c, alpha, omega_i1..), got {w!r}")
        ratio = self.control_period / self.dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ConfigError(f"control_period ({self.control_period}) must be an integer multiple of dt ({self.dt})")
        t_end = self.periods * PaperTrajectory.period
        if self.payload_time is not None and self.payload_factor != 1.0 and not 0 <= self.payload_time < t_end:
            raise ConfigError(f"payload_time must be in [0, {t_end:g}) s, inside the run of periods={self.periods:g} "
                              f"(or null: half-way), got {self.payload_time!r}; outside it the payload change would "
                              f"never happen")
        return self

    def _check_names_and_numbers(self) -> None:
        """The experiment name (a folder name), the seed range and NaN/inf in the float fields."""
        if not EXPERIMENT_NAME.fullmatch(self.experiment):
            raise ConfigError(f"experiment={self.experiment!r} is not allowed: it becomes a folder name under "
                              f"--runs-dir, so it must be 1-100 letters, digits, '_', '-', '+' or '.', not starting "
                              f"with '.' (no '/', '..', NUL or spaces)")
        if not 0 <= self.seed or self.seed + max(1, self.batch) - 1 >= SEED_LIMIT:
            raise ConfigError(f"seed={self.seed} is out of range: the run's seeds seed … seed + batch - 1 must lie "
                              f"in [0, 2**61) (batch={self.batch})")
        hints = typing.get_type_hints(ExperimentConfig)
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if hints[f.name] in (float, Optional[float]) and v is not None:
                if math.isnan(v) or (math.isinf(v) and f.name not in INFINITE_OK):
                    allowed = "a number or inf" if f.name in INFINITE_OK else "a finite number"
                    raise ConfigError(f"{f.name} must be {allowed}, got {v!r}")

    @property
    def n(self) -> int:
        """Joints of the configured robot."""
        return 3 if self.robot == "planar3" else 2


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _coerce(key: str, value: Any) -> Any:
    """Check ``value`` against the field's annotation (ints accepted for floats)."""
    hints = typing.get_type_hints(ExperimentConfig)
    kind = hints[key]
    optional = typing.get_origin(kind) is typing.Union and type(None) in typing.get_args(kind)
    if optional:
        if value is None:
            return None
        kind = next(a for a in typing.get_args(kind) if a is not type(None))
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind is bool and isinstance(value, bool):
        return value
    if kind is str and isinstance(value, str):
        return value
    if kind is list and isinstance(value, list):
        return value
    want = getattr(kind, "__name__", str(kind))
    raise ConfigError(f"config key {key!r} must be {want}{' or null' if optional else ''}, got {value!r}")


def load_config(name_or_path: str | None = None) -> ExperimentConfig:
    """A named preset from :data:`CONFIG_DIR` or a path to a JSON file; ``None`` = defaults."""
    if name_or_path is None:
        return ExperimentConfig().validate()
    path = Path(name_or_path)
    if not path.suffix:
        path = CONFIG_DIR / f"{name_or_path}.json"
    if not path.is_file():
        presets = sorted(p.stem for p in CONFIG_DIR.glob("*.json"))
        raise ConfigError(f"config {name_or_path!r} not found; presets: {presets} (or a path to a .json file)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"config file {path} is not valid JSON: {err}") from None
    return ExperimentConfig.from_dict(data)


def apply_overrides(cfg: ExperimentConfig, overrides: list[str]) -> ExperimentConfig:
    """Apply ``key=value`` strings; values are JSON (``rhos=[0.5]``, ``symmetric=false``) or plain strings."""
    data = cfg.to_dict()
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value")
        key, raw = item.split("=", 1)
        key = key.strip().replace("-", "_")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        if key in ("radius", "d0") and value == "inf":
            value = float("inf")
        data[key] = value
    return ExperimentConfig.from_dict(data)
