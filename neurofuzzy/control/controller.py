"""The adaptive fuzzy computed-torque controller (eqs. 12, 17–25) as one ``nn.Module``.

The four layers of Fig. 3 — :class:`~neurofuzzy.fuzzy.layers.InputLayer`,
:class:`~neurofuzzy.fuzzy.layers.RuleMatchingLayer`,
:class:`~neurofuzzy.fuzzy.layers.ImplicationLayer` and
:class:`~neurofuzzy.fuzzy.layers.DefuzzificationLayer` — give the torque (12)::

    u = D(x, ω)⁻¹ (F(x, θ^{ca}) + h(e, t)),   D_ik = ω_ikᵀ ĝ(x) + c_ik,
    F_i = Σ_j θ_{c,ij} ĝ_j − Σ_j α_ij f̃_j,    h_i = q̈_id − a_iᵀ e_i.

:meth:`AdaptiveFuzzyController.adapt_` applies the Lyapunov law once per control
period ``dt`` (explicit Euler of (21), i.e. the discrete law (17)), separately for
each batch element: gradient law (21) → dead-zone (Sec. 4.2) → projection
(22)–(23) → symmetric-G average (25) when ``symmetric`` → ``θ ← θ + dt θ̇``
(:func:`~neurofuzzy.control.adaptation.law_step`, the law in closed form over dot products).

Discrete projection. In continuous time the projection keeps ``|θ_i|`` from
growing once ``|θ_i| ≥ radius + ε*`` (``d_M = 1``). An Euler step still adds
``dt²|θ̇|²`` to ``|θ_i|²``; we remove that second-order growth by rescaling
``θ_i`` back to ``max(|θ_i(t)|, radius + ε*)`` when a step would exceed it. So
``|θ_i| ≤ max(|θ_i(0)|, radius + ε*)`` holds exactly in discrete time. With the
symmetric law the ω blocks of all joints share the smallest joint's scale, so
``ω_ij = ω_ji`` survives the rescale and each joint's bound still holds.
"""
from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn

from .._checks import check_input
from ..errors import ConfigError, ShapeError, SingularGainError
from ..fuzzy.functional import spread_regressor
from ..fuzzy.layers import (
    DefuzzificationLayer,
    ImplicationLayer,
    InputLayer,
    RuleMatchingLayer,
)
from ..fuzzy.membership import paper_labels
from . import adaptation as law
from .lsq_init import fit_consequents, fit_gain_matrix, sample_points
from .riccati import (
    InfeasibleAttenuationError,
    attenuation_bound,
    solve_attenuation_riccati,
    tracking_error_matrices,
)

__all__ = ["AdaptiveFuzzyController", "paper_adaptation_weights", "resolve_rho"]


def paper_adaptation_weights(n: int = 2) -> list[list[float]]:
    """The paper's block-scalar ``R_i`` (Sec. 6) as ``(n, K)`` nested lists, ``K = 2 + n``.

    ``R_1 = blkdiag(0.005 I, 3000 I, 2000 I)``, ``R_2 = blkdiag(0.0025 I, 2000 I, 3000 I)``
    with α held fixed (``R^{(a)} = ∞``), read as ``(R^{(c)}, R^{(a)}, R^{(1)}, R^{(2)})``
    (paper notes §4). Only defined for n = 2.

    Examples:
        >>> neurofuzzy.paper_adaptation_weights()  # blocks (θ_c, α, ω_i1, ω_i2) per joint; α held fixed
        [[0.005, inf, 3000.0, 2000.0], [0.0025, inf, 2000.0, 3000.0]]
    """
    if n != 2:
        raise ConfigError(f"the paper gives R_i only for n = 2 joints, got n = {n}; pass adaptation_weights")
    inf = float("inf")
    return [[0.005, inf, 3000.0, 2000.0], [0.0025, inf, 2000.0, 3000.0]]


def resolve_rho(rho: float, kp, kv, q_weight: float, *, infeasible: str = "raise", margin: float = 1.05) -> float:
    """The attenuation level actually used for eq. (18).

    ``infeasible="raise"`` (literal) raises :class:`InfeasibleAttenuationError`
    for ``ρ ≤ γ*``; ``"nearest"`` replaces such a ρ by ``margin·γ*`` (the paper's
    ρ = 0.01 then runs at ≈ 0.0514 with ``Q = 10 I``, ``k_p = 100``, ``k_v = 65``).

    Examples:
        >>> neurofuzzy.resolve_rho(0.5, 100.0, 65.0, 10.0)  # feasible: used as given
        0.5
        >>> round(neurofuzzy.resolve_rho(0.01, 100.0, 65.0, 10.0, infeasible="nearest"), 4)  # 1.05 γ*
        0.0514
    """
    A, b = tracking_error_matrices(kp, kv)
    Q = q_weight * torch.eye(2, dtype=torch.float64)
    gamma = float(attenuation_bound(A, b, Q).max())
    if rho > gamma * (1 + 1e-9):
        return float(rho)
    if infeasible == "nearest":
        return margin * gamma
    if infeasible == "raise":
        raise InfeasibleAttenuationError(rho, gamma)
    raise ConfigError(f"infeasible must be 'raise' or 'nearest', got {infeasible!r}")


def _riccati_solutions(rho, kp: float, kv: float, q_weight: float, bshape: tuple) -> tuple[torch.Tensor, torch.Tensor]:
    """``(ρ, P)``: the attenuation levels as given (a number or ``bshape``) and ``P`` of eq. (18)
    for each, ``(*ρ.shape, 2, 2)`` float64 (one Riccati solve per distinct ρ)."""
    A, b = tracking_error_matrices(kp, kv)
    Q = q_weight * torch.eye(2, dtype=torch.float64)
    rhos = torch.as_tensor(rho, dtype=torch.float64)
    if rhos.dim() not in (0, len(bshape)) or (rhos.dim() and tuple(rhos.shape) != bshape):
        raise ShapeError(f"rho must be a number or have shape batch_shape = {bshape}, got shape {tuple(rhos.shape)}")
    unique = {float(r): solve_attenuation_riccati(A, b, Q, float(r)) for r in rhos.flatten().tolist()}
    return rhos, torch.stack([unique[float(r)] for r in rhos.flatten().tolist()]).reshape(*rhos.shape, 2, 2)


def _adaptation_weights(adaptation_weights, n: int, bshape: tuple, symmetric: bool) -> torch.Tensor:
    """The checked block-scalar ``R_i`` (default: the paper's) as ``(*bshape, n, 2 + n)`` float64."""
    weights = torch.as_tensor(
        adaptation_weights if adaptation_weights is not None else paper_adaptation_weights(n), dtype=torch.float64
    )
    if weights.shape[-2:] != (n, 2 + n) or (weights.dim() > 2 and tuple(weights.shape[:-2]) != bshape):
        raise ConfigError(
            f"adaptation_weights must have shape (n, 2 + n) = ({n}, {2 + n}) or (*batch_shape, n, 2 + n), "
            f"got {tuple(weights.shape)}"
        )
    if not bool((weights > 0).all()):
        raise ConfigError("adaptation_weights R_i must be positive (use inf to hold a block fixed)")
    if symmetric and not torch.allclose(weights[..., 2:], weights[..., 2:].transpose(-1, -2)):
        raise ConfigError("the symmetric-G law (25) needs R_i^(j) = R_j^(i): adaptation_weights[..., 2:] must be symmetric")
    return weights.expand(*bshape, n, 2 + n)


class AdaptiveFuzzyController(nn.Module):
    """Adaptive fuzzy computed-torque controller of the paper, one per batch element.

    Args:
        n: joints. The x rule base has ``d = 2n`` inputs.
        batch_shape: leading dims of every adapted tensor; element ``b`` is an
            independent controller (its own θ, dead-zone state, projection).
        membership: label module ``(*, d) → (*, d, L)``; default the four labels
            of Sec. 6 (NB, NS, PS, PB) on every input, ``m = 4^{2n}`` rules.
        normalize: fuzzy basis functions ``ĝ/Σĝ`` (default) or the paper's raw
            product (literal; diverges from the paper's initial state, paper notes §2).
        gains: ``a_i = (k_p, k_v)`` of eq. (11)/(12), shared by the joints.
        q_weight: ``Q_i = q_weight · I₂`` in eq. (18).
        rho: attenuation level ρ of eq. (18), a number or one per element
            (shape ``batch_shape``); must exceed γ* (see :func:`resolve_rho`).
        adaptation_weights: block-scalar ``R_i``, ``(n, 2 + n)`` or per element
            ``(*batch_shape, n, 2 + n)``, for blocks ``(θ_c, α, ω_i1..ω_in)``;
            ``inf`` holds a block fixed (all ``inf``: the no-learning ablation).
            Default: the paper's.
        d0: dead-zone size ``d_0`` (Sec. 4.2): no adaptation while ``Σ s_i² ≤ d0²``; a
            number, or one per element (shape ``batch_shape``, e.g. a batch of tuning
            trials; kept as a non-persistent buffer ``d0``, so ``state_dict`` is unchanged).
        radius: ``M_θ = {|θ_i| ≤ radius}`` (a ball, our choice; Sec. 4.2).
        eps_star: ``ε*`` of eq. (23).
        symmetric: use the symmetric-G law (25).
        on_singular: ``"nan"`` — a batch element whose D is singular gets NaN
            torque (the simulation freezes and reports it, the others go on);
            ``"raise"`` — :class:`~neurofuzzy.SingularGainError`.
        rcond: reciprocal-condition threshold for a singular D.
        validate: check shapes and finiteness of ``q, q̇`` and the reference in
            :meth:`forward` (one host sync; :class:`~neurofuzzy.NonFiniteError` on
            NaN/inf). The simulation loop turns it off and freezes non-finite
            elements itself.

    Shape:
        forward: ``t`` 0-dim, ``q, qd: (*batch_shape, n)``, ``ref`` a
        :class:`~neurofuzzy.sim.trajectories.Reference` of ``(*batch_shape, n)`` (or
        broadcastable) tensors → ``u: (*batch_shape, n)``.

    Examples:
        Three independent controllers of the paper's two-link arm (``m = 4**4`` rules), one torque each:

        >>> ctrl = neurofuzzy.AdaptiveFuzzyController(2, batch_shape=(3,), dtype=torch.float64)
        >>> ctrl.m, ctrl.batch_shape
        (256, torch.Size([3]))
        >>> ref = neurofuzzy.PaperTrajectory(dtype=torch.float64)(torch.tensor(0.0, dtype=torch.float64))
        >>> q, qd = torch.zeros(3, 2, dtype=torch.float64), torch.zeros(3, 2, dtype=torch.float64)
        >>> u = ctrl(torch.tensor(0.0), q, qd, ref)
        >>> u.shape, bool(torch.isfinite(u).all())
        (torch.Size([3, 2]), True)
    """

    def __init__(
        self,
        n: int = 2,
        *,
        batch_shape: Sequence[int] = (),
        membership: nn.Module | None = None,
        normalize: bool = True,
        tnorm: str = "product",
        gains: tuple[float, float] = (100.0, 65.0),
        q_weight: float = 10.0,
        rho: float = 0.5,
        adaptation_weights=None,
        d0: float = 3e-5,
        radius: float = 2000.0,
        eps_star: float = 0.05,
        symmetric: bool = True,
        on_singular: str = "nan",
        rcond: float = 1e-8,
        validate: bool = True,
        device=None,
        dtype=None,
    ):
        super().__init__()
        factory = {"device": device, "dtype": dtype}
        if n < 1:
            raise ConfigError(f"n (joints) must be >= 1, got {n}")
        if not isinstance(batch_shape, Sequence) or any(
                isinstance(b, bool) or not isinstance(b, int) or b < 1 for b in batch_shape):
            raise ShapeError(f"batch_shape must be a tuple of positive ints, e.g. () or (B,), got {batch_shape!r}")
        d0s = torch.as_tensor(d0, dtype=torch.float64)
        if d0s.dim() and tuple(d0s.shape) != tuple(batch_shape):
            raise ShapeError(f"d0 must be a number or have shape batch_shape = {tuple(batch_shape)}, "
                             f"got shape {tuple(d0s.shape)}")
        if not bool((d0s >= 0).all()) or not radius > 0 or not eps_star > 0:
            raise ConfigError(f"need d0 >= 0, radius > 0, eps_star > 0; got d0={d0}, radius={radius}, eps_star={eps_star}")
        self.n = n
        self.batch_shape = torch.Size(batch_shape)
        self.radius, self.eps_star = float(radius), float(eps_star)
        if d0s.dim():  # per element, (*batch); moves with .to() like every other buffer
            self.register_buffer("d0", d0s.to(**factory), persistent=False)
        else:
            self.d0 = float(d0s)
        self.symmetric = bool(symmetric)
        self.rcond = float(rcond)
        self.on_singular = on_singular

        self.validate = bool(validate)
        # The layers skip their own checks (one host sync each); forward checks once.
        self.input_layer = InputLayer(n, validate=False, **factory)
        if membership is None:
            membership = paper_labels(2 * n, validate=False, **factory)
        self.rule_matching = RuleMatchingLayer(membership, tnorm=tnorm, normalize=normalize)
        m = self.rule_matching.num_rules
        self.m = m
        kp, kv = float(gains[0]), float(gains[1])
        self.implication = ImplicationLayer(n, m, batch_shape=batch_shape, kp=kp, kv=kv, validate=False, **factory)
        self.defuzzification = DefuzzificationLayer(
            n, m, batch_shape=batch_shape, on_singular=on_singular, rcond=rcond, validate=False, **factory
        )

        bshape = tuple(self.batch_shape)
        rhos, P = _riccati_solutions(rho, kp, kv, q_weight, bshape)
        self.register_buffer("rho", rhos.to(**factory).expand(bshape).clone())  # ρ per element, (*batch)
        self.register_buffer("P", P.unsqueeze(-3).expand(*bshape, n, 2, 2).clone().to(**factory))  # (*batch, n, 2, 2)
        weights = _adaptation_weights(adaptation_weights, n, bshape, symmetric)
        self.register_buffer("adaptation_weights", weights.to(**factory).clone())  # R, (*batch, n, K)
        self.register_buffer("r_inv", (1.0 / weights).to(**factory))  # R⁻¹, (*batch, n, K); 0 where fixed

    # ------------------------------------------------------------------ parameters
    @property
    def theta(self) -> torch.Tensor:
        """Stacked adapted parameters ``θ = (θ_c, α, ω_i1..ω_in)`` per joint: ``(*batch, n, K, m)`` (a detached copy)."""
        imp, dfz = self.implication, self.defuzzification
        return torch.cat([imp.theta_c.unsqueeze(-2), imp.alpha.unsqueeze(-2), dfz.omega], dim=-2).detach()

    @torch.no_grad()
    def randomize_consequents_(self, low: float = -50.0, high: float = 50.0, generator: torch.Generator | None = None):
        """``c_u(0)`` uniform in ``(low, high)`` (Sec. 6), written as ``θ_c = ω_ii c_u`` with ``ω_ii``-credits 1."""
        tc = self.implication.theta_c
        r = torch.rand(tc.shape, generator=generator, dtype=tc.dtype, device="cpu")
        tc.copy_((low + (high - low) * r).to(tc.device))
        return self

    @torch.no_grad()
    def initialize_least_squares_(
        self,
        nominal,
        trajectory,
        *,
        period: float,
        trajectory_samples: int = 32,
        region_samples: int = 512,
        q_box=(-2.0, 2.0),
        qd_box=(-3.0, 3.0),
        bias="mean",
        ridge: float = 1e-6,
        fit_f: bool = False,
        generator: torch.Generator | None = None,
        min_rcond: float = 1e-3,
    ):
        """Eq. (28): fit ``ω_0`` (and, with ``fit_f``, ``θ_c`` to ``−f_0``) to the nominal robot.

        ``nominal`` has ``inertia(q)``, ``coriolis(q, qd)`` and ``gravity(q)``
        (e.g. :class:`~neurofuzzy.plants.arms.TwoLinkArm` with the nominal parameters).
        The fit runs in float64 and is copied into every batch element. See
        :mod:`neurofuzzy.control.lsq_init` for the sample set and the choice of ``C``.

        Raises:
            SingularGainError: the fitted ``D`` has reciprocal condition below
                ``min_rcond`` at some sample point.
        """
        device = self.defuzzification.omega.device
        x = sample_points(
            trajectory, period=period, trajectory_samples=trajectory_samples, region_samples=region_samples,
            q_box=q_box, qd_box=qd_box, generator=generator, device=device,
        ).x  # (K, 2n) float64, on the controller's device
        n = self.n
        dtype = self.defuzzification.omega.dtype
        try:
            basis = self.rule_matching.to(torch.float64)(x)  # (K, m)
        finally:
            self.rule_matching.to(dtype)
        q, qd = x[:, :n], x[:, n:]
        M0 = nominal.inertia(q.to(_dtype_of(nominal))).to(torch.float64)  # (K, n, n)
        G0 = torch.linalg.inv(M0)
        omega, C = fit_gain_matrix(basis, G0, bias=bias, ridge=ridge)
        if self.symmetric:  # G0 is symmetric; remove the fit's rounding asymmetry so (25) keeps ω_ik = ω_ki exactly
            omega, C = 0.5 * (omega + omega.transpose(0, 1)), 0.5 * (C + C.T)
        D = torch.einsum("ikm,sm->sik", omega, basis) + C
        sv = torch.linalg.svdvals(D)
        worst = float((sv[:, -1] / sv[:, 0]).min())
        if worst < min_rcond:
            raise SingularGainError(
                f"least-squares initial D is nearly singular on the sample set (min reciprocal condition {worst:.2e} "
                f"< {min_rcond:g}); use bias='mean' or more region_samples"
            )
        self.defuzzification.omega.copy_(omega.to(dtype).expand_as(self.defuzzification.omega))
        self.defuzzification.bias.copy_(C.to(dtype).expand_as(self.defuzzification.bias))
        if fit_f:
            nd = _dtype_of(nominal)
            M0q = nominal.inertia(q.to(nd)).to(torch.float64)
            rhs = -(nominal.coriolis(q.to(nd), qd.to(nd)) + nominal.gravity(q.to(nd))).to(torch.float64)
            f0 = torch.linalg.solve(M0q, rhs[..., None])[..., 0]  # (K, n)
            tc = fit_consequents(basis, f0, ridge=ridge)
            self.implication.theta_c.copy_(tc.to(dtype).expand_as(self.implication.theta_c))
        return self

    # ------------------------------------------------------------------ control
    def _check(self, q, qd, ref) -> None:
        n = self.n
        dtype = self.defuzzification.omega.dtype
        for name, v in (("q", q), ("qd", qd), ("ref.q", ref.q), ("ref.qd", ref.qd), ("ref.qdd", ref.qdd)):
            check_input(name, v, (n,), "(*batch, n)")
            if v.dtype != dtype:
                raise ConfigError(f"{name} is {v.dtype} but this controller's parameters are {dtype}; convert the "
                                 f"inputs (.to({dtype})) or the controller (.to({v.dtype}))")
        if self.batch_shape and tuple(q.shape[:-1]) != tuple(self.batch_shape):
            raise ShapeError(
                f"q must have shape (*batch_shape, n) = {(*self.batch_shape, n)} for this batched controller, got {tuple(q.shape)}"
            )

    def _terms(self, q, qd, ref):
        """ĝ (*, m), e (*, n, 2), u (*, n) — the shared forward computation."""
        if self.validate:
            self._check(q, qd, ref)
        inp = self.input_layer(q, qd, ref.q, ref.qd, ref.qdd)
        g = self.rule_matching(inp.x)  # (*, m)
        imp = self.implication(g, inp.e, inp.qdd_ref)
        u = self.defuzzification(g, imp.F, imp.h)  # (*, n)
        return g, inp.e, u

    def forward(self, t, q, qd, ref) -> torch.Tensor:
        """Torque of eq. (12). Shape: ``q, qd: (*batch, n)`` → ``u: (*batch, n)``."""
        return self._terms(q, qd, ref)[2]

    def _law_terms(self, q, qd, ref):
        """ĝ (*, m), f̃ (*, m) and e (*, n, 2): what the law reads besides θ and u."""
        inp = self.input_layer(q, qd, ref.q, ref.qd, ref.qdd)
        g = self.rule_matching(inp.x)  # (*, m)
        return g, spread_regressor(g), inp.e

    @torch.no_grad()
    def rates(self, q, qd, ref, u):
        """``θ̇`` of the modified law (21)–(25) and its diagnostics, without applying it.

        Returns:
            dict with ``theta_dot: (*batch, n, K, m)``, ``in_dead_zone: (*batch)``
            bool, ``d_m: (*batch, n)``, ``s: (*batch, n)``.
        """
        g, ft, e = self._law_terms(q, qd, ref)
        imp, dfz = self.implication, self.defuzzification
        r = law.law_rates(imp.theta_c, imp.alpha, dfz.omega, g, ft, u, e, self.P, self.r_inv, d0=self.d0,
                          radius=self.radius, eps_star=self.eps_star, symmetric=self.symmetric)
        return {"theta_dot": r.theta_dot, "in_dead_zone": r.inside, "d_m": r.d_m, "s": r.s}

    @torch.no_grad()
    def adapt_(self, t, q, qd, ref, u, dt, active=None) -> dict[str, torch.Tensor]:
        """One discrete step of the law: ``θ ← θ + dt θ̇`` for the ``active`` elements
        (:func:`~neurofuzzy.control.adaptation.law_step`, written in place into the Parameters).

        Returns per-element diagnostics (``(*batch)`` tensors): ``in_dead_zone``,
        ``projecting`` (``d_M > 0`` on some joint), ``s_norm`` (``|s|``) and
        ``theta_norm`` (``max_i |θ_i|``); and per joint (``(*batch, n)``, for the per-period
        statistics of :mod:`neurofuzzy.sim.period_stats`): ``projecting_joints`` (``d_M > 0``),
        ``rescaled_joints`` (the discrete rescale shrank ``θ_i``) and ``theta_norms`` (``|θ_i|``).
        """
        step = float(dt) if isinstance(dt, (int, float, torch.Tensor)) and not isinstance(dt, bool) else math.nan
        if not (math.isfinite(step) and step > 0):
            raise ConfigError(f"dt (the control period the law integrates over) must be a finite positive number of "
                             f"seconds, got {dt!r}")
        g, ft, e = self._law_terms(q, qd, ref)
        imp, dfz = self.implication, self.defuzzification
        st = law.law_step(imp.theta_c, imp.alpha, dfz.omega, g, ft, u, e, self.P, self.r_inv, dt, d0=self.d0,
                          radius=self.radius, eps_star=self.eps_star, symmetric=self.symmetric, active=active,
                          inplace=True)
        return law.law_diagnostics(st.inside, st.d_m, st.s, st.scale, st.norms)

    def extra_repr(self) -> str:
        return (
            f"n={self.n}, m={self.m}, batch_shape={tuple(self.batch_shape)}, "
            f"d0={'per element' if isinstance(self.d0, torch.Tensor) else format(self.d0, 'g')}, "
            f"radius={self.radius:g}, eps_star={self.eps_star:g}, symmetric={self.symmetric}"
        )

    def numba_spec(self):
        """What the compiled fast path needs to run this controller: kind ``"adaptive_fuzzy"``
        (a :class:`~neurofuzzy.fuzzy.fast_path.FastPathSpec`; the ``"raise"`` policy for a
        singular gain refuses, it needs a check per step). Arrays: θ (``theta_c``, ``alpha``,
        ``omega``, advanced in place), ``gains``, ``bias``, ``P``, ``r_inv``, ``x_scale``,
        ``d0``; options: the rule base (``membership`` and its own ``labels`` declaration,
        ``tnorm``, ``normalize``, ``norm_eps``, ``error_rules``) and the law's settings."""
        from ..fuzzy.fast_path import FastPathSpec  # noqa: PLC0415 - the toolkit's declaration type

        if self.on_singular != "nan":
            return FastPathSpec.refuse("controller.on_singular must be 'nan' (the 'raise' policy needs a check per step)")
        rm, imp, de = self.rule_matching, self.implication, self.defuzzification
        labels = rm.membership.numba_spec() if hasattr(rm.membership, "numba_spec") else None
        arrays = {"theta_c": imp.theta_c, "alpha": imp.alpha, "omega": de.omega, "gains": imp.gains,
                  "bias": de.bias, "P": self.P, "r_inv": self.r_inv, "x_scale": self.input_layer.x_scale,
                  "d0": self.d0}
        options = {"n": self.n, "m": self.m, "batch_shape": tuple(self.batch_shape), "membership": rm.membership,
                   "labels": labels, "tnorm": rm.tnorm, "normalize": bool(rm.normalize), "norm_eps": rm.eps,
                   "error_rules": imp.num_error_rules, "symmetric": self.symmetric, "radius": self.radius,
                   "eps_star": self.eps_star, "rcond": self.rcond}
        return FastPathSpec("adaptive_fuzzy", arrays=arrays, options=options, state=("theta_c", "alpha", "omega"))


def _dtype_of(robot) -> torch.dtype:
    for t in robot.buffers() if isinstance(robot, nn.Module) else ():
        if t.is_floating_point():
            return t.dtype
    return torch.float64
