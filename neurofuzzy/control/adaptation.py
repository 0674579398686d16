"""The Lyapunov adaptation law of Sec. 4 as pure functions returning ``θ̇``.

Parameter layout. The adapted parameters of joint ``i`` are
``θ_i = (θ_{c,i}, α_i, ω_i1, …, ω_in)`` (paper notes §3): ``K = 2 + n`` blocks of
length ``m``. They are handled here stacked as one tensor

    theta: (*, n, K, m)     block 0 = θ_c, block 1 = α, block 2+k = ω_ik

and the regressor of eq. (15) is ``w_i = (f̂, ĝ u_1, …, ĝ u_n)`` with
``f̂ = (−ĝ, f̃)``. All joints share the x rule base, so ``w`` is the same for
every joint: ``w: (*, K, m)``. The inverse adaptation gains ``R_i⁻¹`` are
block-scalar (the paper's ``R_i`` are ``blkdiag(r I_m, …)``): ``r_inv: (n, K)``
or ``(*, n, K)``; a zero entry holds that block fixed (the paper holds α = 0).

:func:`law_rates` composes (21) → dead-zone → (22)–(23) → (25); :func:`discrete_step` is the
Euler step ``θ ← θ + dt θ̇`` with the discrete projection rescale (module docstring of
:mod:`neurofuzzy.control.controller`); :func:`law_step` is both, the one torch definition of a
step of the law (``AdaptiveFuzzyController.adapt_`` and the fused engine call it).
Nothing here changes a tensor in place; writing the new θ is the caller's.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = [
    "LawStep",
    "Projected",
    "Rates",
    "Stepped",
    "dead_zone",
    "discrete_step",
    "gradient_law",
    "in_dead_zone",
    "law_diagnostics",
    "law_rates",
    "law_step",
    "lyapunov_function",
    "projection",
    "regressor",
    "symmetrise",
    "tracking_signal",
]


def regressor(g: torch.Tensor, f_tilde: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """The regressor ``w = (−ĝ, f̃, ĝ u_1, …, ĝ u_n)`` of eqs. (15)–(16).

    Shape:
        g, f_tilde: ``(*, m)``; u: ``(*, n)`` → ``w: (*, 2 + n, m)``.
    """
    gu = g[..., None, :] * u[..., :, None]  # (*, n, m)
    return torch.cat([-g[..., None, :], f_tilde[..., None, :], gu], dim=-2)  # (*, K, m)


def tracking_signal(e: torch.Tensor, P: torch.Tensor) -> torch.Tensor:
    """``s_i = bᵀ P_i e_i`` with ``b = (0, 1)ᵀ`` (eq. 17): the second row of ``P_i`` times ``e_i``.

    Shape:
        e: ``(*, n, 2)``; P: ``(n, 2, 2)`` or ``(*, n, 2, 2)`` → ``s: (*, n)``.
    """
    return (P[..., 1, :] * e).sum(-1)


def gradient_law(w: torch.Tensor, s: torch.Tensor, r_inv: torch.Tensor) -> torch.Tensor:
    """Eq. (21): ``θ̇_i = R_i⁻¹ w_i bᵀ P_i e_i = R_i⁻¹ w s_i``.

    Shape:
        w: ``(*, K, m)``; s: ``(*, n)``; r_inv: ``(*, n, K)`` → ``θ̇: (*, n, K, m)``.
    """
    return (r_inv * s[..., None])[..., None] * w[..., None, :, :]


def in_dead_zone(s: torch.Tensor, d0) -> torch.Tensor:
    """True where ``eᵀ P b bᵀ P e = Σ_i s_i² ≤ d0²`` (Sec. 4.2).

    Shape:
        s: ``(*, n)`` → ``(*)`` bool.
    """
    return (s * s).sum(-1) <= d0 * d0


def dead_zone(theta_dot: torch.Tensor, inside: torch.Tensor) -> torch.Tensor:
    """Sec. 4.2: ``θ̇_i = 0`` for every joint where ``inside`` (see :func:`in_dead_zone`).

    Shape:
        theta_dot: ``(*, n, K, m)``; inside: ``(*)`` → ``(*, n, K, m)``.
    """
    return theta_dot * (~inside).to(theta_dot.dtype)[..., None, None, None]


class Projected(NamedTuple):
    """Result of :func:`projection`: the projected rate and the distance measure ``d_M``."""

    theta_dot: torch.Tensor  # (*, n, K, m)
    d_m: torch.Tensor  # (*, n)


def projection(theta: torch.Tensor, theta_dot: torch.Tensor, radius, eps_star) -> Projected:
    """Eqs. (22)–(23): ``θ̇_i ← (I − d_M θ_⊥ θ_⊥ᵀ) θ̇_i``, ``θ_⊥ = θ_i/|θ_i|``.

    ``M_θ`` is the ball ``{θ_i : |θ_i| ≤ radius}`` (our choice; the paper does
    not give it), so ``dist(θ_i, M_θ) = max(0, |θ_i| − radius)`` and
    ``d_M = min(1, dist/ε*)`` where ``θ_iᵀ θ̇_i > 0``, else 0.

    Shape:
        theta, theta_dot: ``(*, n, K, m)``; radius: float or ``(n,)``/``(*, n)``
        → :class:`Projected` with ``theta_dot: (*, n, K, m)``, ``d_m: (*, n)``.
    """
    sq = (theta * theta).sum((-1, -2))  # (*, n)
    norm = sq.sqrt()
    inner = (theta * theta_dot).sum((-1, -2))  # (*, n)
    dist = (norm - radius).clamp_min(0.0)
    d_m = torch.where(inner > 0, (dist / eps_star).clamp_max(1.0), torch.zeros_like(dist))
    # θ_⊥ θ_⊥ᵀ θ̇ = θ (θᵀθ̇)/|θ|²; d_M = 0 wherever |θ| = 0, so the guard only avoids 0/0.
    coef = d_m * inner / sq.clamp_min(torch.finfo(sq.dtype).tiny)
    return Projected(theta_dot - coef[..., None, None] * theta, d_m)


def symmetrise(theta_dot: torch.Tensor) -> torch.Tensor:
    """Eq. (25): replace ``ω̇_ij`` by ``½(ω̇_ij + ω̇_ji)`` (the ω blocks 2..K−1).

    Keeps ``ω_ij = ω_ji`` when it holds initially; the corollary needs
    ``R_i^{(j)} = R_j^{(i)}``.

    Shape:
        theta_dot: ``(*, n, 2 + n, m)`` → same.
    """
    om = theta_dot[..., 2:, :]  # (*, n, n, m)
    sym = 0.5 * (om + om.transpose(-2, -3))
    return torch.cat([theta_dot[..., :2, :], sym], dim=-2)


class Rates(NamedTuple):
    """Result of :func:`law_rates`."""

    theta_dot: torch.Tensor  # (*, n, K, m)
    inside: torch.Tensor  # (*) bool: in the dead-zone
    d_m: torch.Tensor  # (*, n)
    s: torch.Tensor  # (*, n)


def law_rates(theta: torch.Tensor, w: torch.Tensor, e: torch.Tensor, P: torch.Tensor, r_inv: torch.Tensor, *,
              d0, radius, eps_star, symmetric: bool) -> Rates:
    """``θ̇`` of the modified law: gradient law (21) → dead-zone (Sec. 4.2) → projection
    (22)–(23) → symmetric-G average (25) when ``symmetric``.

    Shape:
        theta: ``(*, n, K, m)``; w: ``(*, K, m)`` (:func:`regressor`); e: ``(*, n, 2)``;
        P: ``(*, n, 2, 2)``; r_inv: ``(*, n, K)``; d0: float or ``(*)`` → :class:`Rates`.
    """
    s = tracking_signal(e, P)  # (*, n)
    td = gradient_law(w, s, r_inv)
    inside = in_dead_zone(s, d0)
    td = dead_zone(td, inside)
    proj = projection(theta, td, radius, eps_star)
    td = symmetrise(proj.theta_dot) if symmetric else proj.theta_dot
    return Rates(td, inside, proj.d_m, s)


class Stepped(NamedTuple):
    """Result of :func:`discrete_step`."""

    theta: torch.Tensor  # (*, n, K, m): θ after the step (unchanged where not kept)
    scale: torch.Tensor  # (*, n): the discrete rescale factor (< 1 where it shrank θ_i)
    norms: torch.Tensor  # (*, n): |θ_i| after the step


def discrete_step(theta: torch.Tensor, theta_dot: torch.Tensor, dt, *, radius, eps_star, symmetric: bool,
                  active: torch.Tensor | None = None) -> Stepped:
    """``θ ← θ + dt θ̇``, rescaled so that ``|θ_i|`` does not grow beyond ``max(|θ_i(t)|, radius + ε*)``
    (the discrete projection; with the symmetric law every ω block takes the smallest joint's
    scale, so ``ω_ik = ω_ki`` survives). Elements whose new θ is not finite, or not ``active``,
    keep their θ.

    Shape:
        theta, theta_dot: ``(*, n, K, m)``; active: ``(*)`` bool or None → :class:`Stepped`.
    """
    new = theta + dt * theta_dot
    old_norm = theta.flatten(-2).norm(dim=-1)  # (*, n)
    new_norm = new.flatten(-2).norm(dim=-1)
    cap = torch.clamp_min(old_norm, radius + eps_star)
    scale = torch.where(new_norm > cap, cap / new_norm.clamp_min(torch.finfo(new.dtype).tiny), torch.ones_like(new_norm))
    # Symmetric law: one scale for every ω block keeps ω_ik = ω_ki (and ≤ each joint's own scale).
    scale_w = scale.amin(-1, keepdim=True).expand_as(scale) if symmetric else scale
    new = torch.cat([new[..., :2, :] * scale[..., None, None], new[..., 2:, :] * scale_w[..., None, None]], -2)
    keep = torch.isfinite(new).flatten(-3).all(-1)
    if active is not None:
        keep = keep & active
    new = torch.where(keep[..., None, None, None], new, theta)
    return Stepped(new, scale, new.flatten(-2).norm(dim=-1))


class LawStep(NamedTuple):
    """Result of :func:`law_step`: :class:`Stepped` and :class:`Rates` without ``θ̇``."""

    theta: torch.Tensor  # (*, n, K, m)
    scale: torch.Tensor  # (*, n)
    norms: torch.Tensor  # (*, n)
    inside: torch.Tensor  # (*)
    d_m: torch.Tensor  # (*, n)
    s: torch.Tensor  # (*, n)


def law_step(theta: torch.Tensor, w: torch.Tensor, e: torch.Tensor, P: torch.Tensor, r_inv: torch.Tensor, dt, *,
             d0, radius, eps_star, symmetric: bool, active: torch.Tensor | None = None) -> LawStep:
    """One discrete step of the law: :func:`law_rates`, then :func:`discrete_step`.

    Shape: as :func:`law_rates`; active: ``(*)`` bool or None → :class:`LawStep`.
    """
    r = law_rates(theta, w, e, P, r_inv, d0=d0, radius=radius, eps_star=eps_star, symmetric=symmetric)
    st = discrete_step(theta, r.theta_dot, dt, radius=radius, eps_star=eps_star, symmetric=symmetric, active=active)
    return LawStep(st.theta, st.scale, st.norms, r.inside, r.d_m, r.s)


def law_diagnostics(inside: torch.Tensor, d_m: torch.Tensor, s: torch.Tensor, scale: torch.Tensor,
                    norms: torch.Tensor) -> dict[str, torch.Tensor]:
    """The per-element diagnostics of a law step (``(*)``): ``in_dead_zone``, ``projecting``
    (``d_M > 0`` on some joint), ``s_norm`` (``|s|``), ``theta_norm`` (``max_i |θ_i|``); and per
    joint (``(*, n)``): ``projecting_joints``, ``rescaled_joints`` (the discrete rescale shrank
    ``θ_i``) and ``theta_norms`` (``|θ_i|``)."""
    projecting = d_m > 0  # (*, n)
    return {
        "in_dead_zone": inside,
        "projecting": projecting.any(-1),
        "s_norm": s.norm(dim=-1),
        "theta_norm": norms.amax(-1),
        "projecting_joints": projecting,
        "rescaled_joints": scale < 1,
        "theta_norms": norms,
    }


def lyapunov_function(e: torch.Tensor, P: torch.Tensor, theta_err: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """``V = Σ_i ½ e_iᵀ P_i e_i + ½ θ̃_iᵀ R_i θ̃_i`` (Sec. 5.3, outside the dead-zone).

    ``r`` holds the block-scalar ``R_i`` (not the inverse); blocks with
    ``r = inf`` (held fixed) must have ``θ̃ = 0`` there and are skipped.

    Shape:
        e: ``(*, n, 2)``; P: ``(*, n, 2, 2)``; theta_err: ``(*, n, K, m)``; r: ``(*, n, K)`` → ``V: (*)``.
    """
    ve = 0.5 * (e[..., :, None] * P * e[..., None, :]).sum((-1, -2, -3))
    finite = torch.isfinite(r)
    r_safe = torch.where(finite, r, torch.zeros_like(r))
    vt = 0.5 * (r_safe[..., None] * theta_err * theta_err).sum((-1, -2, -3))
    return ve + vt
