"""The Lyapunov adaptation law of Sec. 4 as tensor functions.

Parameter layout. The adapted parameters of joint ``i`` are
``θ_i = (θ_{c,i}, α_i, ω_i1, …, ω_in)`` (paper notes §3): ``K = 2 + n`` blocks of
length ``m``. The law step takes them as the controller holds them,
``theta_c, alpha: (*, n, m)`` and ``omega: (*, n, n, m)``; the single equations take them stacked

    theta: (*, n, K, m)     block 0 = θ_c, block 1 = α, block 2+k = ω_ik

and the regressor of eq. (15) is ``w_i = (f̂, ĝ u_1, …, ĝ u_n)`` with
``f̂ = (−ĝ, f̃)``. All joints share the x rule base, so ``w`` is the same for
every joint: ``w: (*, K, m)``. The inverse adaptation gains ``R_i⁻¹`` are
block-scalar (the paper's ``R_i`` are ``blkdiag(r I_m, …)``): ``r_inv: (n, K)``
or ``(*, n, K)``; a zero entry removes that block's gradient term, so a zero block stays zero
(the paper holds α = 0).

The law step is written once, in closed form over dot products: θ̇ of (21)–(25) is rank one in
the rules (``θ̇_iK = c_iK w_K − κ_i θ_iK``, ``c_iK = R_iK⁻¹ s_i``), so :func:`law_dots` (one pass over θ
for every product a step reads), :func:`rate_map` (the law as per-block coefficients) and
:func:`law_step` (the Euler step ``θ ← θ + dt θ̇`` with the discrete projection rescale of the module
docstring of :mod:`neurofuzzy.control.controller`, norms in closed form, θ̇ never formed) are the
one torch definition of a step (``AdaptiveFuzzyController.adapt_`` and the fused engine call it);
:func:`law_rates` materialises θ̇ from the same coefficients. :func:`gradient_law`,
:func:`dead_zone`, :func:`projection` and :func:`symmetrise` are the single equations on a
materialised rate (:func:`projection` shares :func:`projection_gain` with the closed form).
Nothing here changes a tensor in place except :func:`law_step` with ``inplace=True``.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = [
    "Dots",
    "LawStep",
    "Projected",
    "RateMap",
    "Rates",
    "dead_zone",
    "gradient_law",
    "in_dead_zone",
    "law_diagnostics",
    "law_dots",
    "law_rates",
    "law_step",
    "lyapunov_function",
    "projection",
    "projection_gain",
    "rate_map",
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


def _sq(x: torch.Tensor, dims) -> torch.Tensor:
    """``|x|²`` over ``dims``: one norm pass uncompiled, a product and a sum that inductor fuses when compiled."""
    if torch.compiler.is_compiling():
        return (x * x).sum(dims)
    return torch.linalg.vector_norm(x, dim=dims).square()


def _rule_dot(x: torch.Tensor, v: torch.Tensor, rows: int) -> torch.Tensor:
    """``x·v`` over the rule axis. Shape: ``x: (*, r_1..r_rows, m)``, ``v: (*, m)`` → ``(*, r_1..r_rows)``."""
    return (x * v.reshape(v.shape[:-1] + (1,) * rows + v.shape[-1:])).sum(-1)


def _cross(omega: torch.Tensor) -> torch.Tensor:
    """``X_ik = ω_ik·ω_ki``. Shape: ``omega: (*, n, n, m)`` → ``(*, n, n)``."""
    if omega.shape[-3] == 2 and not torch.compiler.is_compiling():  # one off-diagonal product, the diagonal norms
        x01 = (omega[..., 0, 1, :] * omega[..., 1, 0, :]).sum(-1)
        d = _sq(torch.diagonal(omega, dim1=-3, dim2=-2), -2)  # (*, n)
        return torch.stack((torch.stack((d[..., 0], x01), -1), torch.stack((x01, d[..., 1]), -1)), -2)
    return (omega * omega.transpose(-2, -3)).sum(-1)


def projection_gain(sq: torch.Tensor, inner: torch.Tensor, radius, eps_star) -> tuple[torch.Tensor, torch.Tensor]:
    """Eqs. (22)–(23) per joint from ``|θ_i|²`` and ``θ_iᵀ θ̇_i``: ``d_M`` and ``κ_i = d_M θ_iᵀθ̇_i / |θ_i|²``,
    so that the projection is ``θ̇_i ← θ̇_i − κ_i θ_i`` (``= (I − d_M θ_⊥ θ_⊥ᵀ) θ̇_i``, ``θ_⊥ = θ_i/|θ_i|``).

    ``M_θ`` is the ball ``{θ_i : |θ_i| ≤ radius}`` (our choice; the paper does not give it), so
    ``dist(θ_i, M_θ) = max(0, |θ_i| − radius)`` and ``d_M = min(1, dist/ε*)`` where ``θ_iᵀ θ̇_i > 0``,
    else 0. ``d_M = 0`` wherever ``|θ_i| = 0``, so the guard on ``|θ_i|²`` only avoids 0/0.

    Shape:
        sq, inner: ``(*, n)``; radius: float or ``(n,)``/``(*, n)`` → ``d_m, coef: (*, n)``.
    """
    dist = (sq.sqrt() - radius).clamp_min(0.0)
    d_m = torch.where(inner > 0, (dist / eps_star).clamp_max(1.0), torch.zeros_like(dist))
    return d_m, d_m * inner / sq.clamp_min(torch.finfo(sq.dtype).tiny)


class Projected(NamedTuple):
    """Result of :func:`projection`: the projected rate and the distance measure ``d_M``."""

    theta_dot: torch.Tensor  # (*, n, K, m)
    d_m: torch.Tensor  # (*, n)


def projection(theta: torch.Tensor, theta_dot: torch.Tensor, radius, eps_star) -> Projected:
    """Eqs. (22)–(23) on a materialised rate: ``θ̇_i ← θ̇_i − κ_i θ_i`` (:func:`projection_gain`).

    Shape:
        theta, theta_dot: ``(*, n, K, m)``; radius: float or ``(n,)``/``(*, n)``
        → :class:`Projected` with ``theta_dot: (*, n, K, m)``, ``d_m: (*, n)``.
    """
    sq = (theta * theta).sum((-1, -2))  # (*, n)
    inner = (theta * theta_dot).sum((-1, -2))  # (*, n)
    d_m, coef = projection_gain(sq, inner, radius, eps_star)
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


class Dots(NamedTuple):
    """The products over the rule axis that a law step reads (:func:`law_dots`)."""

    gc: torch.Tensor  # (*, n): θ_c,i·ĝ
    gw: torch.Tensor  # (*, n, n): ω_ik·ĝ
    aa: torch.Tensor | None  # (*, n): α_i·f̃ (None: α skipped)
    sq: torch.Tensor  # (*, n): |θ_c,i|² + |α_i|²
    sw: torch.Tensor  # (*, n, n): |ω_ik|²
    cross: torch.Tensor | None  # (*, n, n): ω_ik·ω_ki (symmetric law only)
    gg: torch.Tensor  # (*): |ĝ|²
    ff: torch.Tensor | None  # (*): |f̃|²


def law_dots(theta_c: torch.Tensor, alpha: torch.Tensor, omega: torch.Tensor, g: torch.Tensor,
             f_tilde: torch.Tensor | None, *, symmetric: bool, alpha_live: bool = True,
             forward: tuple | None = None) -> Dots:
    """Every dot product of θ and the regressor that :func:`law_step` needs, one pass over θ.

    ``forward = (θ_c·ĝ, ω·ĝ, α·f̃)`` reuses the products the torque (12) already formed (``F`` and
    ``D``); ``alpha_live=False`` skips α (see :func:`law_step`).

    Shape:
        theta_c, alpha: ``(*, n, m)``; omega: ``(*, n, n, m)``; g, f_tilde: ``(*, m)`` → :class:`Dots`.
    """
    if forward is None:
        forward = (_rule_dot(theta_c, g, 1), _rule_dot(omega, g, 2),
                   _rule_dot(alpha, f_tilde, 1) if alpha_live else None)
    gc, gw, aa = forward
    sq = _sq(theta_c, -1)
    ff = None
    if alpha_live:
        sq = sq + _sq(alpha, -1)
        ff = _sq(f_tilde, -1)
    return Dots(gc, gw, aa if alpha_live else None, sq, _sq(omega, -1), _cross(omega) if symmetric else None,
                _sq(g, -1), ff)


class RateMap(NamedTuple):
    """``θ̇`` of the law (21)–(25) as a map of θ, rank one in the rules (:func:`rate_map`)::

        θ̇_c,i = a_i θ_c,i + b_c,i ĝ,   α̇_i = a_i α_i + b_a,i f̃,   ω̇_ik = p_ik ω_ik + r_ik ω_ki + b_w,ik ĝ.
    """

    a: torch.Tensor  # (*, n)
    bc: torch.Tensor  # (*, n)
    ba: torch.Tensor  # (*, n)
    p: torch.Tensor  # (*, n, n)
    r: torch.Tensor | None  # (*, n, n); None for the plain law (r = 0)
    bw: torch.Tensor  # (*, n, n)
    inside: torch.Tensor  # (*) bool: in the dead-zone
    d_m: torch.Tensor  # (*, n)
    s: torch.Tensor  # (*, n)


def rate_map(dots: Dots, u: torch.Tensor, e: torch.Tensor, P: torch.Tensor, r_inv: torch.Tensor, *,
             d0, radius, eps_star, symmetric: bool) -> RateMap:
    """The law in closed form over :class:`Dots`. Gradient law (21): ``θ̇_iK = c_iK w_K`` with
    ``c_iK = R_iK⁻¹ s_i`` (``w = (−ĝ, f̃, ĝ u_1..ĝ u_n)``, :func:`regressor`); ``c = 0`` in the dead-zone
    (Sec. 4.2) and where ``R⁻¹ = 0`` (that block's rate is then the projection's alone, and a block
    that is zero stays zero); projection (22)–(23): ``−κ_i θ_i`` with ``κ`` of :func:`projection_gain`
    from ``θ_iᵀ θ̇_i = −c_i0 θ_c·ĝ + c_i1 α·f̃ + Σ_k c_i,2+k u_k ω_ik·ĝ``; the symmetric average (25)
    gives ``p_ik = −½κ_i``, ``r_ik = −½κ_k``, ``b_w,ik = ½(c_i,2+k u_k + c_k,2+i u_i)`` (plain law:
    ``p_ik = −κ_i``, ``b_w,ik = c_i,2+k u_k``).

    Shape:
        u: ``(*, n)``; e: ``(*, n, 2)``; P: ``(*, n, 2, 2)``; r_inv: ``(*, n, K)``; d0: float or ``(*)``
        → :class:`RateMap`.
    """
    s = tracking_signal(e, P)  # (*, n)
    inside = in_dead_zone(s, d0)
    c = (r_inv * s[..., None]) * (~inside).to(s.dtype)[..., None, None]  # (*, n, K)
    cu = c[..., 2:] * u[..., None, :]  # (*, n, n): c_i,2+k u_k, the ĝ coefficient of ω̇_ik in (21)
    inner = -c[..., 0] * dots.gc + (cu * dots.gw).sum(-1)  # θ_iᵀ θ̇_i before the projection
    if dots.aa is not None:
        inner = inner + c[..., 1] * dots.aa
    d_m, coef = projection_gain(dots.sq + dots.sw.sum(-1), inner, radius, eps_star)
    a = -coef
    if symmetric:
        half = -0.5 * coef
        p, r, bw = half[..., :, None].expand_as(cu), half[..., None, :].expand_as(cu), 0.5 * (cu + cu.transpose(-1, -2))
    else:
        p, r, bw = a[..., :, None].expand_as(cu), None, cu
    return RateMap(a, -c[..., 0], c[..., 1], p, r, bw, inside, d_m, s)


class Rates(NamedTuple):
    """Result of :func:`law_rates`."""

    theta_dot: torch.Tensor  # (*, n, K, m)
    inside: torch.Tensor  # (*) bool: in the dead-zone
    d_m: torch.Tensor  # (*, n)
    s: torch.Tensor  # (*, n)


def law_rates(theta_c: torch.Tensor, alpha: torch.Tensor, omega: torch.Tensor, g: torch.Tensor,
              f_tilde: torch.Tensor, u: torch.Tensor, e: torch.Tensor, P: torch.Tensor, r_inv: torch.Tensor, *,
              d0, radius, eps_star, symmetric: bool) -> Rates:
    """``θ̇`` of the modified law, materialised from :func:`rate_map`: gradient law (21) → dead-zone
    (Sec. 4.2) → projection (22)–(23) → symmetric-G average (25) when ``symmetric``.

    Shape:
        theta_c, alpha: ``(*, n, m)``; omega: ``(*, n, n, m)``; g, f_tilde: ``(*, m)``; u: ``(*, n)``;
        e: ``(*, n, 2)``; P: ``(*, n, 2, 2)``; r_inv: ``(*, n, K)`` → :class:`Rates` (``θ̇: (*, n, K, m)``).
    """
    dots = law_dots(theta_c, alpha, omega, g, f_tilde, symmetric=symmetric)
    rm = rate_map(dots, u, e, P, r_inv, d0=d0, radius=radius, eps_star=eps_star, symmetric=symmetric)
    col = lambda x: x[..., None]  # noqa: E731
    tc = torch.addcmul(theta_c * col(rm.a), col(rm.bc), g[..., None, :])
    al = torch.addcmul(alpha * col(rm.a), col(rm.ba), f_tilde[..., None, :])
    om = torch.addcmul(omega * col(rm.p), col(rm.bw), g[..., None, None, :])
    if rm.r is not None:
        om = torch.addcmul(om, col(rm.r), omega.transpose(-2, -3))
    return Rates(torch.cat([tc.unsqueeze(-2), al.unsqueeze(-2), om], -2), rm.inside, rm.d_m, rm.s)


class LawStep(NamedTuple):
    """Result of :func:`law_step`."""

    theta_c: torch.Tensor  # (*, n, m): after the step (unchanged where not kept)
    alpha: torch.Tensor  # (*, n, m)
    omega: torch.Tensor  # (*, n, n, m)
    scale: torch.Tensor  # (*, n): the discrete rescale factor (< 1 where it shrank θ_i)
    norms: torch.Tensor  # (*, n): |θ_i| after the step
    inside: torch.Tensor  # (*) bool: in the dead-zone
    d_m: torch.Tensor  # (*, n)
    s: torch.Tensor  # (*, n)

    @property
    def theta(self) -> torch.Tensor:
        """The stacked ``θ = (θ_c, α, ω_i1..ω_in)``: ``(*, n, K, m)``."""
        return torch.cat([self.theta_c.unsqueeze(-2), self.alpha.unsqueeze(-2), self.omega], -2)


def _stepped_squares(dots: Dots, rm: RateMap, dt) -> tuple:
    """``|θ_i + dt θ̇_i|²`` in closed form, split into the (θ_c, α) part and the ω part, with the step's
    coefficients ``θ_new = A θ + dt b v`` (``A = 1 + dt a``; ω: ``P ω_ik + R ω_ki + B ĝ``).

    Shape: → ``sq_a, sq_w, A, Bc, Ba: (*, n)``; ``Pw, Rw (or None), Bw: (*, n, n)``.
    """
    A, Bc, Ba = 1.0 + dt * rm.a, dt * rm.bc, dt * rm.ba
    gg = dots.gg[..., None]
    sq_a = A * A * dots.sq + 2 * A * Bc * dots.gc + Bc * Bc * gg
    if dots.aa is not None:
        sq_a = sq_a + 2 * A * Ba * dots.aa + Ba * Ba * dots.ff[..., None]
    Pw, Bw = 1.0 + dt * rm.p, dt * rm.bw
    gg = gg[..., None]
    sq_w = Pw * Pw * dots.sw + 2 * Pw * Bw * dots.gw + Bw * Bw * gg
    Rw = None
    if rm.r is not None:
        Rw = dt * rm.r
        sq_w = (sq_w + Rw * Rw * dots.sw.transpose(-1, -2) + 2 * Pw * Rw * dots.cross
                + 2 * Rw * Bw * dots.gw.transpose(-1, -2))
    return sq_a, sq_w.sum(-1), A, Bc, Ba, Pw, Rw, Bw


def _affine(x: torch.Tensor, a: torch.Tensor, b: torch.Tensor, v: torch.Tensor, inplace: bool) -> torch.Tensor:
    """``a x + b v`` (in place into ``x`` when ``inplace``)."""
    return x.mul_(a).addcmul_(b, v) if inplace else torch.addcmul(x * a, b, v)


def law_step(theta_c: torch.Tensor, alpha: torch.Tensor, omega: torch.Tensor, g: torch.Tensor,
             f_tilde: torch.Tensor | None, u: torch.Tensor, e: torch.Tensor, P: torch.Tensor, r_inv: torch.Tensor,
             dt, *, d0, radius, eps_star, symmetric: bool, active: torch.Tensor | None = None,
             alpha_live: bool = True, forward: tuple | None = None, inplace: bool = False,
             work: torch.Tensor | None = None) -> LawStep:
    """One discrete step of the law (21)–(25), in closed form over the dot products: θ̇ is never formed.

    ``θ ← θ + dt θ̇`` (:func:`rate_map`) is, per block, ``A θ_iK (+ R θ_ki) + B v`` with ``v`` = ĝ or f̃, so
    ``|θ_i + dt θ̇_i|²`` follows from :class:`Dots`. The discrete projection rescales ``θ_i`` so that
    ``|θ_i|`` does not grow beyond ``max(|θ_i(t)|, radius + ε*)`` (module docstring of
    :mod:`neurofuzzy.control.controller`); with the symmetric law every ω block takes the smallest
    joint's scale, so ``ω_ik = ω_ki`` survives. Elements whose new ``|θ_i|²`` is not finite, or not
    ``active``, keep their θ (``ĝ`` and ``f̃`` must be finite, as they are for a finite state: the
    step of an element not kept is ``1·θ + 0·v``). ``alpha_live=False`` asserts ``α = 0`` with ``R⁻¹ = 0`` on that block
    (the paper's α): its terms are exact zeros and are skipped (``f_tilde`` may be None). ``inplace``
    writes the new θ into ``theta_c``, ``alpha``, ``omega``; else they are left unchanged. ``work``, a
    tensor of ω's shape, holds the symmetric law's new ω before it is written (no allocation per step;
    with ``inplace=False`` it is the returned ω).

    Shape:
        theta_c, alpha: ``(*, n, m)``; omega: ``(*, n, n, m)``; g, f_tilde: ``(*, m)``; u: ``(*, n)``;
        e: ``(*, n, 2)``; P: ``(*, n, 2, 2)``; r_inv: ``(*, n, K)``; d0: float or ``(*)``; active: ``(*)``
        bool or None; forward: see :func:`law_dots` → :class:`LawStep`.
    """
    dots = law_dots(theta_c, alpha, omega, g, f_tilde, symmetric=symmetric, alpha_live=alpha_live, forward=forward)
    rm = rate_map(dots, u, e, P, r_inv, d0=d0, radius=radius, eps_star=eps_star, symmetric=symmetric)
    sq_a, sq_w, A, Bc, Ba, Pw, Rw, Bw = _stepped_squares(dots, rm, dt)
    sq = dots.sq + dots.sw.sum(-1)  # |θ_i(t)|²
    new_sq = (sq_a + sq_w).clamp_min(0.0)
    new_norm = new_sq.sqrt()
    cap = torch.clamp_min(sq.sqrt(), radius + eps_star)
    scale = torch.where(new_norm > cap, cap / new_norm.clamp_min(torch.finfo(sq.dtype).tiny), torch.ones_like(new_norm))
    scale_w = scale.amin(-1, keepdim=True).expand_as(scale) if symmetric else scale
    keep = torch.isfinite(new_sq).all(-1)
    if active is not None:
        keep = keep & active
    kk = keep[..., None]  # kept: θ ← scale·(θ + dt θ̇); others: A = 1, B = 0 (θ kept: ĝ, f̃ are finite)
    one, zero = torch.ones_like(A), torch.zeros_like(A)
    a_k = torch.where(kk, scale * A, one)[..., None]
    theta_c = _affine(theta_c, a_k, torch.where(kk, scale * Bc, zero)[..., None], g[..., None, :], inplace)
    if alpha_live:
        alpha = _affine(alpha, a_k, torch.where(kk, scale * Ba, zero)[..., None], f_tilde[..., None, :], inplace)
    kw, sw = kk[..., None], scale_w[..., None]
    p_k = torch.where(kw, sw * Pw, torch.ones_like(Pw))[..., None]
    b_k = torch.where(kw, sw * Bw, torch.zeros_like(Bw))[..., None]
    if Rw is None:
        omega = _affine(omega, p_k, b_k, g[..., None, None, :], inplace)
    else:  # reads ω_ki: the new ω is formed (in ``work`` when given) before it is written
        new = torch.mul(omega, p_k, out=work) if work is not None else omega * p_k
        new.addcmul_(torch.where(kw, sw * Rw, torch.zeros_like(Rw))[..., None], omega.transpose(-2, -3))
        new.addcmul_(b_k, g[..., None, None, :])
        omega = omega.copy_(new) if inplace else new
    norms = torch.where(kk, (scale * scale * sq_a + scale_w * scale_w * sq_w).clamp_min(0.0), sq).sqrt()
    return LawStep(theta_c, alpha, omega, scale, norms, rm.inside, rm.d_m, rm.s)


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
