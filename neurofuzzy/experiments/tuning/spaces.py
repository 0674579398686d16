"""Search spaces of the tuner: which parameters of which controller, over which ranges, and how a
batch of parameter sets becomes one batched controller (trial-major: element ``t·R + r`` is
trial ``t`` on training robot ``r``).

Every parameter is searched log-uniformly over ``[centre / WIDTH, centre · WIDTH]``, the same
relative width (``WIDTH² = 900``, about three decades) for every parameter of every controller,
centred on the package's untuned defaults (the fuzzy controller's on the ``physical`` preset).
The one exception is ρ, bounded below by eq. (18)'s feasibility limit: ``[1.05 γ*, 1.05 γ* · WIDTH²]``,
the same width. Gains are shared by the joints (one number per gain), so no controller gets
more knobs for being written per joint.

Shape symbols: ``T`` trials in a batch, ``R`` training robots, ``B = T·R`` elements, ``n`` joints.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import torch

from ...control.baselines import (
    ComputedTorqueController,
    PDController,
    PIDController,
    SlotineLiController,
)
from ...control.controller import resolve_rho
from ...errors import ConfigError
from ..scenarios import INF, Setup, Variant, build_fuzzy

__all__ = ["WIDTH", "Param", "Space", "SPACES", "CONTROLLERS", "build_batch", "fuzzy_weights", "rho_floor",
           "space_ranges"]

#: Each range is ``[centre / WIDTH, centre · WIDTH]`` (log-uniform).
WIDTH = 30.0
#: ω-block weights: the off-diagonal ``R_i^(j)`` is this fraction of the diagonal one (Sec. 6: 2000/3000).
OMEGA_OFF_DIAGONAL = 2.0 / 3.0
#: ``R_2^(c) = R_1^(c) / 2`` (Sec. 6: 0.0025 / 0.005).
THETA_C_JOINT2 = 0.5


@dataclass(frozen=True)
class Param:
    """One searched parameter: log-uniform over ``[low, high]``."""

    name: str
    low: float
    high: float
    doc: str

    @classmethod
    def around(cls, name: str, centre: float, doc: str) -> "Param":
        return cls(name, centre / WIDTH, centre * WIDTH, doc)


@dataclass(frozen=True)
class Space:
    """A controller's search space and its constructor over a batch of parameter sets."""

    name: str
    label: str
    params: tuple[Param, ...]
    constructor: str  # how a preset's params map onto the constructor (written into each preset)
    build: Callable[[Setup, dict[str, torch.Tensor], int], torch.nn.Module]


def rho_floor(setup: Setup) -> float:
    """``1.05 γ*`` of eq. (18) for the setup's error-dynamics gains and ``Q``: the smallest ρ searched."""
    cfg = setup.cfg
    return resolve_rho(0.0, *cfg.gains, cfg.q_weight, infeasible="nearest")


def fuzzy_weights(r_c: float, r_w: float, n: int = 2) -> list[list[float]]:
    """Block-scalar ``R_i`` of the ``physical`` preset's form from two numbers:
    ``R_1^(c) = r_c``, ``R_2^(c) = r_c/2``, α fixed, ``R_i^(i) = r_w``, ``R_i^(j) = (2/3) r_w``."""
    if n != 2:
        raise ConfigError(f"the tuner's fuzzy search space is the two-link one, got n = {n}")
    off = OMEGA_OFF_DIAGONAL * r_w
    return [[r_c, INF, r_w, off], [THETA_C_JOINT2 * r_c, INF, off, r_w]]


def _per_element(values: torch.Tensor, R: int, setup: Setup, joints: bool = True) -> torch.Tensor:
    """``(T,)`` trial values → ``(T·R, n)`` (or ``(T·R,)``) in the setup's dtype."""
    x = values.to(dtype=setup.dtype, device=setup.device).repeat_interleave(R)
    return x[:, None].expand(-1, setup.n).clone() if joints else x


def _pd(setup, p, R):
    B = len(p["kp"]) * R
    return PDController(setup.n, _per_element(p["kp"], R, setup), _per_element(p["kv"], R, setup),
                        batch_shape=(B,), dtype=setup.dtype, device=setup.device)


def _pid(setup, p, R):
    B = len(p["kp"]) * R
    return PIDController(setup.n, _per_element(p["kp"], R, setup), _per_element(p["kv"], R, setup),
                         _per_element(p["ki"], R, setup), batch_shape=(B,), dtype=setup.dtype, device=setup.device)


def _ct(setup, p, R):
    B = len(p["kp"]) * R
    ki = _per_element(p["ki"], R, setup) if "ki" in p else 0.0
    return ComputedTorqueController(setup.nominal, _per_element(p["kp"], R, setup), _per_element(p["kv"], R, setup),
                                    ki, batch_shape=(B,))


def _slotine_li(setup, p, R):
    B = len(p["lam"]) * R
    return SlotineLiController(setup.nominal, batch_shape=(B,), lam=_per_element(p["lam"], R, setup, False),
                               kd=_per_element(p["kd"], R, setup, False),
                               gamma=_per_element(p["gamma"], R, setup, False))


def _fuzzy(setup, p, R):
    """One variant per trial, ``R`` elements each: every trial sees the same ``R`` draws of c_u(0)."""
    variants = [Variant(f"trial {t}", float(p["rho"][t]), fuzzy_weights(float(p["r_c"][t]), float(p["r_w"][t])),
                        "random", float(p["d0"][t])) for t in range(len(p["rho"]))]
    return build_fuzzy(setup, variants, R)


_GAINS_PD = (Param.around("kp", 2000.0, "K_p (N m/rad), both joints"),
             Param.around("kv", 500.0, "K_v (N m s/rad), both joints"))
_GAINS_CT = (Param.around("kp", 100.0, "k_p (1/s²), both joints"),
             Param.around("kv", 65.0, "k_v (1/s), both joints"))

#: Controller name → search space. ρ's range is set per setup (see :func:`space_ranges`).
SPACES: dict[str, Space] = {s.name: s for s in (
    Space("pd", "PD (tuned)", _GAINS_PD, "PDController(n, kp=kp, kv=kv)", _pd),
    Space("pid", "PID (tuned)", _GAINS_PD + (Param.around("ki", 2000.0, "K_i (N m/(rad s)), both joints"),),
          "PIDController(n, kp=kp, kv=kv, ki=ki)", _pid),
    Space("ct_nominal", "computed torque, nominal model (tuned)", _GAINS_CT,
          "ComputedTorqueController(nominal, kp=kp, kv=kv)", _ct),
    Space("ct_nominal_i", "computed torque + integral, nominal model (tuned)",
          _GAINS_CT + (Param.around("ki", 100.0, "k_i (1/s³), both joints"),),
          "ComputedTorqueController(nominal, kp=kp, kv=kv, ki=ki)", _ct),
    Space("slotine_li", "Slotine–Li adaptive (tuned)",
          (Param.around("lam", 10.0, "Λ (1/s)"), Param.around("kd", 200.0, "K_D (N m s/rad)"),
           Param.around("gamma", 5.0, "Γ (adaptation gain)")),
          "SlotineLiController(nominal, lam=lam, kd=kd, gamma=gamma)", _slotine_li),
    Space("fuzzy", "fuzzy ρ, R, d0 (tuned)",
          (Param.around("r_c", 5e-7, "R_1^(c) (R_2^(c) = R_1^(c)/2)"),
           Param.around("r_w", 100.0, "R_i^(i) of the ω blocks (R_i^(j) = 2/3 of it)"),
           Param.around("d0", 3e-5, "dead-zone size d0"),
           Param("rho", math.nan, math.nan, "attenuation level ρ of eq. (18): [1.05 γ*, 900 · 1.05 γ*]")),
          "ExperimentConfig(rhos=[rho], adaptation_weights=fuzzy_weights(r_c, r_w), d0=d0); "
          "AdaptiveFuzzyController(2, rho=rho, adaptation_weights=fuzzy_weights(r_c, r_w), d0=d0, ...)", _fuzzy),
)}
#: The controllers the tuner knows, in the order of the tuning table (``docs/tuning.md``).
CONTROLLERS: tuple[str, ...] = tuple(SPACES)


def space_ranges(name: str, setup: Setup) -> tuple[Param, ...]:
    """The parameters of ``name`` with their ranges for ``setup`` (ρ's floor depends on the gains)."""
    if name not in SPACES:
        raise ConfigError(f"unknown controller {name!r}; choose from {list(CONTROLLERS)}")
    out = []
    for p in SPACES[name].params:
        if p.name == "rho":
            lo = rho_floor(setup)
            p = Param("rho", lo, lo * WIDTH * WIDTH, p.doc)
        out.append(p)
    return tuple(out)


def build_batch(name: str, setup: Setup, params: Sequence[Mapping[str, float]], robots: int) -> torch.nn.Module:
    """One controller of batch ``T·R`` for ``T = len(params)`` parameter sets on ``R = robots`` robots.

    Shape: element ``t·R + r`` runs parameter set ``t`` (trial-major), to be simulated on the
    setup's ``R`` robots tiled ``T`` times (:func:`neurofuzzy.experiments.scenarios.run` tiles them so).
    """
    space = SPACES[name] if name in SPACES else None
    if space is None:
        raise ConfigError(f"unknown controller {name!r}; choose from {list(CONTROLLERS)}")
    if not params:
        raise ConfigError("need at least one parameter set")
    names = [p.name for p in space.params]
    missing = [k for k in names if any(k not in ps for ps in params)]
    if missing:
        raise ConfigError(f"{name} needs parameters {names}; missing {missing}")
    columns = {k: torch.tensor([float(ps[k]) for ps in params], dtype=torch.float64) for k in names}
    return space.build(setup, columns, robots)
