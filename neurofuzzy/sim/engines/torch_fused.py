"""Fused fast path for one control period of the adaptive controller and its plant.

:func:`neurofuzzy.simulate` with ``engine="fused"`` (or ``"compile"``) runs this
instead of the generic ``control_step`` (:mod:`.eager`). It is the same math as
:meth:`AdaptiveFuzzyController.forward` + :meth:`~AdaptiveFuzzyController.adapt_`
+ the integrator + the divergence check, written as one pure tensor function:

1. memberships (the four labels evaluated directly from the label modules'
   centres / slopes / widths), rule firing, normalisation, ``f̃``;
2. one pass over θ for every dot product the step needs — ``θ_c·ĝ``, ``ω_ik·ĝ``
   (``F``, ``D`` and the projection inner product ``θᵀθ̇``), ``|θ_i|²`` and, for
   the symmetric law, ``ω_ik·ω_ki``;
3. ``u`` (closed-form 2×2 solve and conditioning for ``n = 2``; NaN where ``D``
   is singular, as :func:`~neurofuzzy.fuzzy.functional.solve_gain` with ``"nan"``);
4. the law (21)–(25) and the discrete projection rescale. θ̇ is never
   materialised: ``θ̇_i = R_i⁻¹ w s_i − coef_i θ_i`` has rank-one structure
   (``w = (−ĝ, f̃, ĝu_1..ĝu_n)``), so ``θᵀθ̇`` and ``|θ + dt θ̇|²`` follow in
   closed form from the dot products of step 2, and the update is one fused
   ``θ ← A θ (+ Γ θᵀ) + b ĝ`` per block, written in place into the
   controller's own Parameters (``state_dict`` sees it);
5. the plant substeps (RK4 / Euler / semi-implicit) with ``TwoLinkArm``'s closed
   form (per-robot constants hoisted out of the loop) or ``PlanarArm``'s
   ``forward_dynamics``; then the divergence check and freezing of ``simulate``.

Agreement: float64 results match the eager path to ~1e-12 and the NumPy
reference to 1e-9 (``tests/test_fused.py``); only the summation order differs.
The CPU kernels (:mod:`.kernels`, numba) run this same math robot by robot; a change to the
law must be made in each language's one definition (``adaptation.py`` for torch,
``engines/kernels.py`` for numba); the shared tests catch a mismatch.

Blocks that are held fixed and zero (the paper's α: ``R^{(a)} = ∞``, α = 0)
contribute exact zeros to every sum and are skipped.

No host syncs in a step. ``torch.compile`` of the step (``engine="compile"``)
is a pure tensor function (``fullgraph=True``, ``dynamic=False``).

Shape symbols: ``B`` robots, ``n`` joints, ``d = 2n``, ``L`` labels, ``m`` rules.
"""
from __future__ import annotations

import warnings
from typing import Callable

import torch

from ...control.controller import AdaptiveFuzzyController
from ...errors import ConfigError
from ...fuzzy.functional import solve_gain
from ...fuzzy.membership import Gaussian, LabelSet, Sigmoid
from ...plants.arms import PlanarArm, TwoLinkArm
from ...plants.disturbances import FrictionDisturbance, NoDisturbance
from ..integrators import INTEGRATORS
from .base import (
    RECORD,
    Divergence,
    Engine,
    EngineFallbackWarning,
    Problem,
    SimulationResult,
    finish,
    fire_due,
    loop_extras_reason,
    reference_like,
)

__all__ = ["FusedLoop", "FusedEngine", "CompiledEngine", "unsupported_reason", "direct_labels"]


def unsupported_reason(robot, controller, *, adapt: bool, B: int) -> str | None:
    """Why the fused path cannot run this setup (``None`` when it can)."""
    if type(controller) is not AdaptiveFuzzyController:
        return f"controller must be an AdaptiveFuzzyController, got {type(controller).__name__}"
    if not isinstance(robot, PlanarArm):
        return f"robot must be a PlanarArm or TwoLinkArm, got {type(robot).__name__}"
    if controller.on_singular != "nan":
        return "controller.on_singular must be 'nan' (the 'raise' policy needs a host sync per step)"
    if controller.implication.num_error_rules != 1:
        return "only one error rule per joint (m_e = 1) is fused"
    if controller.n != robot.n:
        return f"controller has n = {controller.n} joints, robot n = {robot.n}"
    bs = tuple(controller.batch_shape)
    if adapt and bs != (B,):
        return f"adaptation needs controller batch_shape (B,) = ({B},), got {bs}"
    if bs not in ((), (B,)):
        return f"controller batch_shape must be () or (B,) = ({B},), got {bs}"
    mb = tuple(getattr(controller.rule_matching.membership, "batch_shape", ()))
    if mb not in ((), (B,)):
        return f"membership batch_shape must be () or (B,), got {mb}"
    return None


def direct_labels(membership):
    """``(centre, slope, width, is_sigmoid)`` over the output labels when the
    membership is a ``LabelSet`` of ``Sigmoid``/``Gaussian`` families (the paper's
    four labels), else ``None``. Shapes ``(*batch, d, L)``; ``is_sigmoid: (d, L)``."""
    fams = list(membership.families) if type(membership) is LabelSet else [membership]
    if not all(type(f) in (Sigmoid, Gaussian) for f in fams):
        return None
    cs, ss, ws, sig = [], [], [], []
    for f in fams:
        one = torch.ones_like(f.centre)
        cs.append(f.centre)
        if type(f) is Sigmoid:
            ss.append(f.slope), ws.append(one), sig.append(torch.ones_like(f.centre, dtype=torch.bool))
        else:
            ss.append(one), ws.append(f.width), sig.append(torch.zeros_like(f.centre, dtype=torch.bool))
    cat = [torch.cat(x, -1) for x in (cs, ss, ws, sig)]
    if type(membership) is LabelSet:
        cat = [x.index_select(-1, membership.order) for x in cat]
    centre, slope, width, is_sig = (x.detach().contiguous() for x in cat)
    return centre, slope, width, is_sig


class FusedLoop:
    """State and constants of one ``simulate`` call on the fused path.

    Built once per call (host-side checks, hoisted constants); :meth:`step` is the
    per-control-period pure tensor function, optionally ``torch.compile``-d.

    Shape: ``q, qd: (B, n)``; ``t: ()`` float64; ``frozen: (B,)`` bool;
    ``reason, step_of: (B,)`` int64; the record row is ``(B, 5n [+ 4])``:
    ``q, q̇, q_ref, q̇_ref, u`` and, when adapting, ``in_dead_zone, projecting,
    s_norm, theta_norm`` (as the dtype of ``q``).
    """

    DIAGNOSTICS = ("in_dead_zone", "projecting", "s_norm", "theta_norm")

    def __init__(self, robot, controller: AdaptiveFuzzyController, trajectory, *, integrator: str, dt: float,
                 control_period: float, n_sub: int, adapt: bool, q_limit: float, qd_limit: float, B: int,
                 dtype: torch.dtype, device, compile: bool = False, eager_ops: bool | None = None):
        why = unsupported_reason(robot, controller, adapt=adapt, B=B)
        if why is not None:
            raise ConfigError(f"engine='fused' does not support this setup: {why}")
        c = controller
        self.robot, self.controller, self.trajectory = robot, c, trajectory
        self.n, self.m, self.B = c.n, c.m, B
        self.dt, self.cp, self.n_sub = float(dt), float(control_period), int(n_sub)
        self.adapt, self.q_limit, self.qd_limit = bool(adapt), float(q_limit), float(qd_limit)
        self.step_fn: Callable = INTEGRATORS[integrator]
        self.dtype, self.device = dtype, device
        self.batched = tuple(c.batch_shape) == (B,)
        # Eager: matmul/vector_norm reductions (fewer passes); compiled: mul+sum (inductor fuses them).
        self.eager_ops = (not compile) if eager_ops is None else eager_ops
        with torch.no_grad():
            self._setup_controller()
            self.refresh_robot()
        self.offsets = [j * self.dt for j in range(self.n_sub)]
        self.row_width = 5 * self.n + (4 if self.adapt else 0)
        self._fn = self._step
        if compile:
            self._fn = torch.compile(self._step, dynamic=False, fullgraph=True)

    # ------------------------------------------------------------------ setup
    def _setup_controller(self) -> None:
        c = self.controller
        rm = c.rule_matching
        self.membership = rm.membership
        self.labels = direct_labels(rm.membership)
        self.tnorm, self.normalize = rm.tnorm, rm.normalize
        self.norm_eps = rm.eps if rm.eps is not None else torch.finfo(self.dtype).tiny
        self.x_scale = c.input_layer.x_scale
        self.gains = c.implication.gains.detach()[..., 0, :]  # (*batch, n, 2)
        self.theta_c = c.implication.theta_c.detach()  # (*batch, n, m), updated in place
        self.alpha = c.implication.alpha.detach()  # (*batch, n, m)
        self.omega = c.defuzzification.omega.detach()  # (*batch, n, n, m)
        self.bias = c.defuzzification.bias  # (*batch, n, n)
        self.P1 = c.P[..., 1, :]  # (*batch, n, 2): second row of P_i
        self.r_inv = c.r_inv  # (*batch, n, K)
        # α fixed and zero (paper): every α term is an exact zero; skip the block.
        self.alpha_live = bool((c.r_inv[..., 1] != 0).any()) or bool((self.alpha != 0).any())
        self.rcond, self.radius, self.eps_star = c.rcond, c.radius, c.eps_star
        self.d0, self.symmetric = c.d0, c.symmetric
        if self.adapt and self.symmetric:
            self._omega_work = torch.empty_like(self.omega)  # preallocated: ω update reads ωᵀ

    @torch.no_grad()
    def refresh_robot(self) -> None:
        """Hoist the robot's per-element constants (call after an event changed them)."""
        r = self.robot
        self.closed_form = type(r) is TwoLinkArm
        dist = r.disturbance
        self.dist_kind = ("paper" if isinstance(dist, FrictionDisturbance) and r.n == 2
                          else "none" if type(dist) is NoDisturbance else "call")
        if self.dist_kind == "paper":
            # Shared (unbatched) gains as python floats: no indexing ops in the hot loop.
            self.dist_K, self.dist_kt = dist.velocity_gain.tolist(), dist.time_gain.tolist()
        if not self.closed_form:
            return
        self.plant = r.closed_form_constants()

    # ------------------------------------------------------------------ plant
    def _dynamics(self, q, qd, u, t):
        """``q̈`` of eq. (1); ``TwoLinkArm`` in closed form with hoisted constants
        (same operation order as ``TwoLinkArm.forward_dynamics``)."""
        if not self.closed_form:
            return self.robot.forward_dynamics(q, qd, u, t)
        k = self.plant
        q1, q2, qd1, qd2 = q[..., 0], q[..., 1], qd[..., 0], qd[..., 1]
        c2, s2 = torch.cos(q2), torch.sin(q2)
        m12 = k["b"] + k["a"] * c2
        m11 = k["m11c"] + k["a2"] * c2 + k["J1"]
        m22 = k["m22"]
        c12 = torch.cos(q1 + q2)
        g2 = k["g2c"] * c12
        g1 = k["g1c"] * (c2 if self.robot.preset == "paper" else torch.cos(q1)) + g2
        u1, u2 = u[..., 0], u[..., 1]
        if self.dist_kind == "paper":  # d = K sin(q̇) + k_t sin t
            K, kt = self.dist_K, self.dist_kt
            sd1, sd2 = torch.sin(qd1), torch.sin(qd2)
            st = torch.sin(torch.as_tensor(t, dtype=q.dtype, device=q.device))
            u1 = u1 + (K[0][0] * sd1 + K[0][1] * sd2 + st * kt[0])
            u2 = u2 + (K[1][0] * sd1 + K[1][1] * sd2 + st * kt[1])
        elif self.dist_kind == "call":
            d = self.robot.disturbance(q, qd, t)
            u1, u2 = u1 + d[..., 0], u2 + d[..., 1]
        rhs1 = u1 + k["a"] * s2 * (2 * qd1 * qd2 + qd2 * qd2) - g1
        rhs2 = u2 - k["a"] * s2 * qd1 * qd1 - g2
        det = m11 * m22 - m12 * m12
        return torch.stack(((m22 * rhs1 - m12 * rhs2) / det, (m11 * rhs2 - m12 * rhs1) / det), -1)

    # ------------------------------------------------------------------ controller
    def _firing(self, x):
        """ĝ: ``(B, d) -> (B, m)`` (normalised or raw, as the controller)."""
        if self.labels is not None:
            centre, slope, width, is_sig = self.labels
            z = x.unsqueeze(-1) - centre  # (B, d, L)
            gz = z / width
            mu = torch.where(is_sig, torch.sigmoid(slope * z), torch.exp(-gz * gz))
        else:
            mu = self.membership(x)
        t = torch.mul if self.tnorm == "product" else torch.minimum
        g = mu[..., 0, :]
        for k in range(1, mu.shape[-2]):
            g = t(g.unsqueeze(-1), mu[..., k, :].unsqueeze(-2)).flatten(-2)  # (B, L**(k+1))
        if self.normalize:
            s = g.sum(-1, keepdim=True)
            fires = s > self.norm_eps
            g = torch.where(fires, g / torch.where(fires, s, torch.ones_like(s)), torch.zeros_like(g))
        return g

    def _dot(self, X, v):
        """``X·v`` over the rule axis. ``X: (*batch, r.., m)``, ``v: (B, m)`` → ``(B, r..)``."""
        if not self.eager_ops:
            shape = (v.shape[0],) + (1,) * (X.dim() - 1 - (1 if self.batched else 0)) + (v.shape[-1],)
            return (X * v.view(shape)).sum(-1)
        if self.batched:
            B = X.shape[0]
            return torch.bmm(v.unsqueeze(1), X.reshape(B, -1, X.shape[-1]).transpose(1, 2)).view(X.shape[:-1])
        return (v @ X.reshape(-1, X.shape[-1]).T).view(v.shape[0], *X.shape[:-1])

    def _sq(self, X, dims):
        if self.eager_ops:
            return torch.linalg.vector_norm(X, dim=dims).square()
        return (X * X).sum(dims)

    def _solve(self, D, rhs):
        """``u = D⁻¹ rhs`` with NaN where D is singular (``solve_gain``, ``"nan"``)."""
        if self.n != 2:
            return solve_gain(D, rhs, rcond=self.rcond, on_singular="nan")
        Dv = D.flatten(-2)  # (B, 4)
        a, b, c, d = Dv.unbind(-1)
        finite = torch.isfinite(Dv).all(-1)
        fro2 = Dv.square().sum(-1)
        det = a * d - b * c
        adet = det.abs()
        tiny = torch.finfo(D.dtype).tiny
        smax2 = 0.5 * (fro2 + (fro2 * fro2 - 4 * adet * adet).clamp_min(0).sqrt())
        bad = ~finite | ~(adet / smax2.clamp_min(tiny) >= self.rcond)
        r0, r1 = rhs[..., 0], rhs[..., 1]
        u = torch.stack(((d * r0 - b * r1) / det, (a * r1 - c * r0) / det), -1)
        return torch.where(bad.unsqueeze(-1), torch.full_like(u, float("nan")), u)

    def _step(self, t, k, q, qd, frozen, reason, step_of, theta_c, alpha, omega):
        """One control period. Pure except for the in-place θ update.

        Returns ``(t + period, k + 1, q, qd, frozen, reason, step_of, row)``.
        """
        tt = t.to(q.dtype)
        ref = reference_like(self.trajectory, tt, q)
        # ---- forward, eq. (12)
        x = torch.cat([q, qd], -1) * self.x_scale  # (B, d)
        g = self._firing(x)  # (B, m)
        e = torch.stack((q - ref.q, qd - ref.qd), -1)  # (B, n, 2)
        h = ref.qdd - (self.gains * e).sum(-1)  # (B, n)
        Gc = self._dot(theta_c, g)  # (B, n)      θ_c·ĝ
        Gw = self._dot(omega, g)  # (B, n, n)     ω_ik·ĝ
        if self.alpha_live:
            v = g * (1.0 - g)
            ft = v.clamp_min(0.0).sqrt()  # f̃ = sqrt(ĝ(1 − ĝ)), 0 where ĝ(1 − ĝ) ≤ 0
            Aa = self._dot(alpha, ft)  # (B, n)
            F = Gc - Aa
        else:
            F = Gc
        u = self._solve(Gw + self.bias, F + h)  # (B, n)
        bad_u = ~torch.isfinite(u).all(-1) & ~frozen
        active = ~(frozen | bad_u)
        u = torch.where(active[:, None], u, 0.0)
        parts = [q, qd, ref.q, ref.qd, u]
        # ---- adaptation, eqs. (21)-(25) + discrete projection
        if self.adapt:
            parts += self._adapt(g, ft if self.alpha_live else None, e, u, active, Gc, Gw,
                                 Aa if self.alpha_live else None, theta_c, alpha, omega)
        # ---- plant: zero-order hold over the substeps
        q1, qd1 = q, qd
        for off in self.offsets:
            q1, qd1 = self.step_fn(self._dynamics, (t + off).to(q.dtype), q1, qd1, u, self.dt)
        bad_x = ~(torch.isfinite(q1).all(-1) & torch.isfinite(qd1).all(-1))
        over = (q1.abs() > self.q_limit).any(-1) | (qd1.abs() > self.qd_limit).any(-1)
        new = torch.where(bad_x, int(Divergence.NONFINITE_STATE),
                          torch.where(over, int(Divergence.STATE_LIMIT), int(Divergence.NONE)))
        new = torch.where(bad_u, int(Divergence.NONFINITE_TORQUE), new)
        new = torch.where(frozen, int(Divergence.NONE), new)
        newly = new > 0
        hold = (frozen | newly)[:, None]
        row = torch.cat([p.to(q.dtype).reshape(q.shape[0], -1) for p in parts], -1)  # (B, row_width)
        return (t + self.cp, k + 1, torch.where(hold, q, q1), torch.where(hold, qd, qd1), frozen | newly,
                torch.where(newly, new, reason), torch.where(newly, k, step_of), row)

    def _adapt(self, g, ft, e, u, active, Gc, Gw, Aa, theta_c, alpha, omega):
        """The law in closed form over the dot products; θ updated in place. Returns diagnostics."""
        n, dt, dtype = self.n, self.cp, g.dtype
        tiny = torch.finfo(dtype).tiny
        s = (self.P1 * e).sum(-1)  # (B, n)  s_i = bᵀ P_i e_i
        inside = (s * s).sum(-1) <= self.d0 * self.d0  # (B,)
        c = (self.r_inv * s[..., None]) * (~inside).to(dtype)[:, None, None]  # (B, n, K): θ̇_iK = c_iK w_K
        gg = (g * g).sum(-1)  # (B,)
        Sc = self._sq(theta_c, -1)  # (B, n)
        Sw = self._sq(omega, -1)  # (B, n, n)
        cu = c[..., 2:] * u[:, None, :]  # (B, n, n): coefficient of ĝ in ω̇_ik
        inner = -c[..., 0] * Gc + (cu * Gw).sum(-1)  # θ_iᵀ θ̇_i before projection
        sq = Sc + Sw.sum(-1)
        if Aa is not None:
            Sa = self._sq(alpha, -1)
            inner = inner + c[..., 1] * Aa
            sq = sq + Sa
        norm = sq.sqrt()
        dist = (norm - self.radius).clamp_min(0.0)
        d_m = torch.where(inner > 0, (dist / self.eps_star).clamp_max(1.0), torch.zeros_like(dist))  # (B, n)
        coef = d_m * inner / sq.clamp_min(tiny)  # θ̇_i ← θ̇_i − coef_i θ_i   (22)-(23)
        # new_iK = a θ_iK (+ r θ_ki for symmetric ω) + b ĝ (or f̃); squared norms in closed form.
        a = 1.0 - dt * coef  # (B, n)
        bc = -dt * c[..., 0]
        new_sq = a * a * Sc + 2 * a * bc * Gc + bc * bc * gg[:, None]
        if Aa is not None:
            ff = (ft * ft).sum(-1)
            ba = dt * c[..., 1]
            new_sq = new_sq + a * a * Sa + 2 * a * ba * Aa + ba * ba * ff[:, None]
        if self.symmetric:  # (25): ω̇_ik ← ½(ω̇_ik + ω̇_ki)
            X = self._cross(omega)  # (B, n, n)  ω_ik·ω_ki
            p = (1.0 - 0.5 * dt * coef)[..., None].expand(-1, n, n)  # coefficient of ω_ik
            r = (-0.5 * dt * coef)[:, None, :].expand(-1, n, n)  # coefficient of ω_ki
            bw = 0.5 * dt * (cu + cu.transpose(-1, -2))
            Sw_t, Gw_t = Sw.transpose(-1, -2), Gw.transpose(-1, -2)
            new_w = (p * p * Sw + r * r * Sw_t + bw * bw * gg[:, None, None] + 2 * p * r * X
                     + 2 * p * bw * Gw + 2 * r * bw * Gw_t)
        else:
            p = a[..., None].expand(-1, n, n)
            bw = dt * cu
            new_w = p * p * Sw + 2 * p * bw * Gw + bw * bw * gg[:, None, None]
        sq_a, sq_w = new_sq, new_w.sum(-1)  # (θ_c, α) part and ω part of |θ_i(t + dt)|²
        new_sq = (sq_a + sq_w).clamp_min(0.0)
        new_norm = new_sq.sqrt()
        cap = torch.clamp_min(norm, self.radius + self.eps_star)
        scale = torch.where(new_norm > cap, cap / new_norm.clamp_min(tiny), torch.ones_like(new_norm))
        # Symmetric law: one scale for every ω block keeps ω_ik = ω_ki (and ≤ each joint's own scale).
        scale_w = scale.amin(-1, keepdim=True).expand_as(scale) if self.symmetric else scale
        keep = torch.isfinite(new_sq).all(-1) & active  # (B,)
        kk = keep[:, None]
        # Kept elements: θ ← scale·(θ + dt θ̇); others: identity (A = 1, b = 0).
        zero = torch.zeros_like(a)
        one = torch.where(kk, scale * a, torch.ones_like(a))
        self._axpy_(theta_c, one, torch.where(kk, scale * bc, zero), g)  # θ_c ← A θ_c + b ĝ
        if Aa is not None:
            self._axpy_(alpha, one, torch.where(kk, scale * ba, zero), ft)  # α ← A α + b f̃
        kw, scw = kk[..., None], scale_w[..., None]
        pk = torch.where(kw, scw * p, torch.ones_like(p))
        bwk = torch.where(kw, scw * bw, torch.zeros_like(bw))[..., None]
        gw = g[:, None, None, :]
        if self.symmetric:  # ω_ik ← P ω_ik + R ω_ki + b ĝ (reads ωᵀ: through a work buffer)
            rk = torch.where(kw, scw * r, torch.zeros_like(r))[..., None]
            if self.eager_ops:
                w = self._omega_work
                torch.mul(omega, pk[..., None], out=w)
                w.addcmul_(rk, omega.transpose(-2, -3)).addcmul_(bwk, gw)
                omega.copy_(w)
            else:
                omega.copy_(omega * pk[..., None] + rk * omega.transpose(-2, -3) + bwk * gw)
        else:
            omega.mul_(pk[..., None]).addcmul_(bwk, gw)
        theta_sq = torch.where(kk, (scale * scale * sq_a + scale_w * scale_w * sq_w).clamp_min(0.0), sq)
        return [inside, (d_m > 0).any(-1), torch.linalg.vector_norm(s, dim=-1), theta_sq.sqrt().amax(-1)]

    def _cross(self, omega):
        """``X_ik = ω_ik·ω_ki``: ``(B, n, n, m) -> (B, n, n)``."""
        if self.eager_ops and self.n == 2:
            x01 = (omega[:, 0, 1] * omega[:, 1, 0]).sum(-1)
            d = torch.linalg.vector_norm(torch.diagonal(omega, dim1=1, dim2=2), dim=1).square()  # (B, n)
            return torch.stack((torch.stack((d[:, 0], x01), -1), torch.stack((x01, d[:, 1]), -1)), -2)
        return (omega * omega.transpose(1, 2)).sum(-1)

    @staticmethod
    def _axpy_(X, A, b, v):
        """In place ``X ← A X + b v``: ``X: (B, n, m)``, ``A, b: (B, n)``, ``v: (B, m)``."""
        X.mul_(A[..., None]).addcmul_(b[..., None], v[:, None, :])

    # ------------------------------------------------------------------ driver
    def step(self, t, k, q, qd, frozen, reason, step_of):
        """Run one control period; see :meth:`_step`.

        With ``compile=True`` a failure to compile (no C++ compiler, an unsupported
        backend) falls back to the uncompiled fused step with one warning; compilation
        happens before the step runs, so no state has changed when it fails.
        """
        args = (t, k, q, qd, frozen, reason, step_of, self.theta_c, self.alpha, self.omega)
        if self._fn is self._step:
            return self._step(*args)
        try:
            return self._fn(*args)
        except Exception as err:  # noqa: BLE001 - any compiler/backend failure
            warnings.warn(f"torch.compile of the fused step failed ({type(err).__name__}: "
                          f"{str(err).splitlines()[0] if str(err) else ''}); running uncompiled",
                          EngineFallbackWarning, stacklevel=2)
            self._fn = self._step
            return self._step(*args)


class FusedEngine(Engine):
    name = "fused"
    summary = ("one fused torch pass per control period for the adaptive controller (any device); "
               "the engine for GPUs")
    compile = False

    def unsupported_reason(self, p: Problem) -> str | None:
        return loop_extras_reason(p) or unsupported_reason(p.robot, p.controller, adapt=p.adapt, B=p.B)

    def run(self, p: Problem) -> SimulationResult:
        loop = FusedLoop(p.robot, p.controller, p.trajectory, integrator=p.integrator, dt=p.dt,
                         control_period=p.control_period, n_sub=p.n_sub, adapt=p.adapt, q_limit=p.q_limit,
                         qd_limit=p.qd_limit, B=p.B, dtype=p.dtype, device=p.device, compile=self.compile)
        B, dev, dtype, cp = p.B, p.device, p.dtype, p.control_period
        packed = torch.empty(p.T, B, loop.row_width, dtype=dtype, device=dev)  # one row copy per record
        times = []
        t = torch.tensor(p.t0, dtype=torch.float64, device=dev)
        k_t = torch.zeros((), dtype=torch.int64, device=dev)
        t_py = p.t0
        q, qd, frozen, reason, step_of = p.q0.clone(), p.qd0.clone(), p.frozen, p.reason, p.step_of
        for k in range(p.n_steps):
            if fire_due(p.pending, t_py, cp, loop.robot):
                loop.refresh_robot()
            t_next, k_t, q1, qd1, frozen1, reason, step_of, row = loop.step(t, k_t, q, qd, frozen, reason, step_of)
            if k % p.record_every == 0:
                packed[k // p.record_every].copy_(row)
                times.append(t_py)  # float64 accumulation, identical to ``t.add_``
                if p.progress is not None:
                    p.progress(k, p.n_steps, {"t": t_py, "q": q, "diverged": frozen})
            t, q, qd, frozen = t_next, q1, qd1, frozen1
            t_py += cp
        if p.progress is not None:
            p.progress(p.n_steps, p.n_steps, {"t": t_py, "q": q, "diverged": frozen})
        n = p.n
        fields = {key: x.contiguous() for key, x in zip(RECORD[:5], packed.split(n, -1)[:5])}
        fields["e"] = torch.sub(fields["q"], fields["q_ref"])
        fields["ed"] = torch.sub(fields["qd"], fields["qd_ref"])
        diagnostics = {}
        if loop.adapt and p.T > 0:
            d = packed[..., 5 * n:]
            diagnostics = {"in_dead_zone": d[..., 0] != 0, "projecting": d[..., 1] != 0,
                           "s_norm": d[..., 2].contiguous(), "theta_norm": d[..., 3].contiguous()}
        return finish(p, fields, times, q, qd, frozen, reason, step_of, t_py, diagnostics)


class CompiledEngine(FusedEngine):
    name = "compile"
    summary = ("the fused step under torch.compile (inductor): the fast engine on a GPU; the first run "
               "compiles for 15-25 s")
    compile = True
