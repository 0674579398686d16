"""Search spaces of the tuner: which parameters of which controller, over which ranges, and how a
batch of parameter sets becomes one batched controller (trial-major: element ``t·R + r`` is
trial ``t`` on training robot ``r``).

Every parameter is searched log-uniformly over ``[centre / WIDTH, centre · WIDTH]``, the same
relative width (``WIDTH² = 900``, about three decades) for every parameter of every controller,
centred on the package's untuned defaults (the fuzzy controller's on the ``physical`` preset).
These are the first round's ranges: :mod:`~neurofuzzy.experiments.tuning.ranges` widens a bound
the best trial sits against. Gains are shared by the joints (one number per gain), so no
controller gets more knobs for being written per joint.

* Slotine–Li adapts with the diagonal ``Γ = γ diag(max(|a_nom|, floor))²`` of
  :func:`~neurofuzzy.control.baselines.nominal_scaled_gamma` and the tuner searches the one
  number ``γ`` (``gamma_nom``): every parameter then adapts at the same rate relative to its own
  size, with the same three knobs as before (six free entries would give Slotine–Li twice the
  dimensions of the other controllers at the same budget).
* The fuzzy controller's error-dynamics gains ``(k_p, k_v)`` are searched like computed
  torque's. ρ's feasibility floor (eq. 18) depends on them through ``γ*(k_p, k_v)``, so ρ is
  searched as a factor over it, ``ρ = rho_factor · γ*(k_p, k_v)`` with ``rho_factor`` in
  ``[1.05, 1.05 · WIDTH²]``: every sampled point is feasible with ``ρ ≥ 1.05 γ*``, and 1.05 is a
  hard limit (:attr:`Param.floor`) no widening goes below.

Presets written before these spaces (a scalar ``gamma``; the fuzzy controller's absolute ``rho``
at the setup's gains) still build: :data:`LEGACY_PARAMS`.

Shape symbols: ``T`` trials in a batch, ``R`` training robots, ``B = T·R`` elements, ``n`` joints.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

import torch

from ...control.baselines import (
    ComputedTorqueController,
    PDController,
    PIDController,
    SlotineLiController,
    nominal_scaled_gamma,
)
from ...control.controller import resolve_rho
from ...control.riccati import (
    attenuation_bound,
    solve_attenuation_riccati,
    tracking_error_matrices,
)
from ...errors import ConfigError
from ..scenarios import INF, Setup, Variant, build_fuzzy

__all__ = ["WIDTH", "RHO_MARGIN", "Param", "Space", "SPACES", "CONTROLLERS", "LEGACY_PARAMS", "build_batch",
           "fuzzy_weights", "rho_floor", "gamma_star", "space_ranges"]

#: Each range is ``[centre / WIDTH, centre · WIDTH]`` (log-uniform).
WIDTH = 30.0
#: ω-block weights: the off-diagonal ``R_i^(j)`` is this fraction of the diagonal one (Sec. 6: 2000/3000).
OMEGA_OFF_DIAGONAL = 2.0 / 3.0
#: ``R_2^(c) = R_1^(c) / 2`` (Sec. 6: 0.0025 / 0.005).
THETA_C_JOINT2 = 0.5


#: ρ ≥ RHO_MARGIN · γ* (eq. 18 needs ρ > γ*): the fuzzy controller's ``rho_factor`` starts here.
RHO_MARGIN = 1.05


@dataclass(frozen=True)
class Param:
    """One searched parameter: log-uniform over ``[low, high]``; ``floor`` (if not ``None``) is a
    hard lower limit that widening never goes below (ρ's feasibility margin)."""

    name: str
    low: float
    high: float
    doc: str
    floor: float | None = None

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
    """``1.05 γ*`` of eq. (18) for the setup's error-dynamics gains and ``Q`` (what a legacy
    preset's absolute ρ was searched above)."""
    cfg = setup.cfg
    return resolve_rho(0.0, *cfg.gains, cfg.q_weight, infeasible="nearest", margin=RHO_MARGIN)


def gamma_star(kp: float, kv: float, q_weight: float) -> float:
    """``γ*`` of eq. (18) (the smallest feasible ρ) for error gains ``(k_p, k_v)`` and ``Q = q_weight I``."""
    A, b = tracking_error_matrices(kp, kv)
    return float(attenuation_bound(A, b, q_weight * torch.eye(2, dtype=torch.float64)).max())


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
    """Γ = γ diag(|a_nom|)² from ``gamma_nom`` (a legacy preset's ``gamma``: the scalar Γ = γ I)."""
    B = len(p["lam"]) * R
    if "gamma_nom" in p:
        gamma = nominal_scaled_gamma(setup.nominal, _per_element(p["gamma_nom"], R, setup, False))
    else:
        gamma = _per_element(p["gamma"], R, setup, False)
    return SlotineLiController(setup.nominal, batch_shape=(B,), lam=_per_element(p["lam"], R, setup, False),
                               kd=_per_element(p["kd"], R, setup, False), gamma=gamma)


def _fuzzy(setup, p, R):
    """One variant per trial, ``R`` elements each: every trial sees the same ``R`` draws of c_u(0).

    With ``kp, kv, rho_factor``: each trial's TS gains ``(k_p, k_v)``, ``ρ = rho_factor · γ*(k_p, k_v)``
    and its ``P`` of eq. (18) are written into the trial's elements (the least-squares ``ω_0``
    and c_u(0) do not depend on them). A legacy preset (absolute ``rho``) runs at the setup's gains."""
    T = len(p["r_c"])
    if "rho_factor" in p:
        cfg = setup.cfg
        gains = [(float(p["kp"][t]), float(p["kv"][t])) for t in range(T)]
        rhos = [float(p["rho_factor"][t]) * gamma_star(*g, cfg.q_weight) for t, g in enumerate(gains)]
    else:
        gains, rhos = [tuple(setup.cfg.gains)] * T, [float(p["rho"][t]) for t in range(T)]
    placeholder = max(rhos + [rho_floor(setup)])  # feasible at the setup's gains; replaced below
    variants = [Variant(f"trial {t}", placeholder, fuzzy_weights(float(p["r_c"][t]), float(p["r_w"][t])),
                        "random", float(p["d0"][t])) for t in range(T)]
    c = build_fuzzy(setup, variants, R)
    _set_error_gains(c, gains, rhos, setup.cfg.q_weight, R)
    return c


def _set_error_gains(c, gains, rhos, q_weight: float, R: int) -> None:
    """Trial ``t``'s elements ``[t·R, (t+1)·R)`` of fuzzy controller ``c`` get TS gains ``gains[t]``,
    ``ρ = rhos[t]`` and ``P`` of eq. (18) for them (``c.P: (B, n, 2, 2)``, ``c.rho: (B,)``,
    ``implication.gains: (B, n, m_e, 2)``)."""
    Q = q_weight * torch.eye(2, dtype=torch.float64)
    with torch.no_grad():
        for t, ((kp, kv), rho) in enumerate(zip(gains, rhos)):
            s = slice(t * R, (t + 1) * R)
            A, b = tracking_error_matrices(kp, kv)
            P = solve_attenuation_riccati(A, b, Q, rho).to(c.P)
            c.P[s] = P
            c.rho[s] = rho
            g = c.implication.gains
            g[s] = torch.tensor([kp, kv], dtype=g.dtype, device=g.device)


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
           Param.around("gamma_nom", 0.1, "γ of Γ = γ diag(max(|a_nom|, 0.01 max|a_nom|))²")),
          "SlotineLiController(nominal, lam=lam, kd=kd, gamma=nominal_scaled_gamma(nominal, gamma_nom))",
          _slotine_li),
    Space("fuzzy", "fuzzy k_p, k_v, ρ, R, d0 (tuned)",
          (Param.around("kp", 100.0, "k_p (1/s²) of eq. (11), both joints"),
           Param.around("kv", 65.0, "k_v (1/s) of eq. (11), both joints"),
           Param.around("r_c", 5e-7, "R_1^(c) (R_2^(c) = R_1^(c)/2)"),
           Param.around("r_w", 100.0, "R_i^(i) of the ω blocks (R_i^(j) = 2/3 of it)"),
           Param.around("d0", 3e-5, "dead-zone size d0"),
           Param("rho_factor", RHO_MARGIN, RHO_MARGIN * WIDTH * WIDTH, "ρ / γ*(k_p, k_v) of eq. (18); ≥ 1.05",
                 floor=RHO_MARGIN)),
          "ExperimentConfig(gains=[kp, kv], rhos=[rho_factor * gamma_star(kp, kv, q_weight)], "
          "adaptation_weights=fuzzy_weights(r_c, r_w), d0=d0); AdaptiveFuzzyController(2, gains=(kp, kv), "
          "rho=rho_factor * gamma_star(kp, kv, q_weight), adaptation_weights=fuzzy_weights(r_c, r_w), d0=d0, ...)",
          _fuzzy),
)}
#: The controllers the tuner knows, in the order of the tuning table (``docs/tuning.md``).
CONTROLLERS: tuple[str, ...] = tuple(SPACES)
#: Parameter sets of presets written before the current spaces, which still build: Slotine–Li
#: with a scalar Γ = gamma · I, the fuzzy controller with an absolute ρ at the setup's gains.
LEGACY_PARAMS: dict[str, tuple[str, ...]] = {"slotine_li": ("lam", "kd", "gamma"),
                                             "fuzzy": ("r_c", "r_w", "d0", "rho")}


def space_ranges(name: str) -> tuple[Param, ...]:
    """The first round's parameters of ``name`` with their ranges (the same for every setup: ρ is
    searched as a factor over its floor)."""
    if name not in SPACES:
        raise ConfigError(f"unknown controller {name!r}; choose from {list(CONTROLLERS)}")
    return SPACES[name].params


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
    legacy = LEGACY_PARAMS.get(name)
    if legacy and all(set(ps) == set(legacy) for ps in params):
        names = list(legacy)
    missing = [k for k in names if any(k not in ps for ps in params)]
    if missing:
        raise ConfigError(f"{name} needs parameters {names}; missing {missing}")
    columns = {k: torch.tensor([float(ps[k]) for ps in params], dtype=torch.float64) for k in names}
    return space.build(setup, columns, robots)
