"""Fused fast path for one control period of the adaptive controller and its plant.

:func:`neurofuzzy.simulate` with ``engine="fused"`` (or ``"compile"``) runs this
instead of the generic ``control_step`` (:mod:`.eager`). It is the same math as
:meth:`AdaptiveFuzzyController.forward` + :meth:`~AdaptiveFuzzyController.adapt_`
+ the integrator + the divergence check, as one pure tensor function per period that
calls the same definitions:

1. memberships (the four labels evaluated directly from the label modules' centres /
   slopes / widths), rule firing and normalisation: :mod:`neurofuzzy.fuzzy.functional`;
2. ``F``, ``D`` as products over the rule axis (batched matrix products in eager mode) and
   ``u = D⁻¹(F + h)`` by :func:`~neurofuzzy.fuzzy.functional.solve_gain` (NaN where ``D``
   is singular);
3. the law (21)–(25) and the discrete projection rescale:
   :func:`neurofuzzy.control.adaptation.law_step` in closed form over the dot products (θ̇ is
   never formed; ``θ_c·ĝ``, ``ω·ĝ`` and ``α·f̃`` of step 2 are reused), written in place into the
   controller's own Parameters (``state_dict`` sees it);
4. the plant substeps (RK4 / Euler / semi-implicit) with ``TwoLinkArm``'s
   :func:`~neurofuzzy.plants.arms.two_link_acceleration` (per-robot constants hoisted out of
   the loop) or ``PlanarArm``'s ``forward_dynamics``; then the divergence check and freeze of
   :mod:`.base` (:func:`~.base.divergence_reason`, :func:`~.base.freeze`, :func:`~.base.hold`).

The loop over the periods is :class:`~.base.ControlPeriods`, as for the eager engine.
Agreement: float64 results match the eager engine and the numba kernels to ~1e-12
(``tests/test_engines.py``; per function, ``tests/test_parity.py``); only the summation order of
``F`` and ``D`` differs. The numba kernels (:mod:`.kernels`) are the other language's one
definition of the same math.

No host syncs in a step. ``torch.compile`` of the step (``engine="compile"``)
is a pure tensor function (``fullgraph=True``, ``dynamic=False``).

Shape symbols: ``B`` robots, ``n`` joints, ``d = 2n``, ``L`` labels, ``m`` rules, ``K = 2 + n``.
"""
from __future__ import annotations

import warnings
from typing import Callable

import torch

from ...control import adaptation as law
from ...control.controller import AdaptiveFuzzyController
from ...errors import ConfigError
from ...fuzzy import functional as Fn
from ...fuzzy.membership import Gaussian, LabelSet, Sigmoid
from ...plants.arms import PlanarArm, TwoLinkArm, two_link_acceleration
from ...plants.disturbances import FrictionDisturbance, NoDisturbance
from ..integrators import INTEGRATORS
from .base import (
    RECORD,
    ControlPeriods,
    Engine,
    EngineFallbackWarning,
    Problem,
    SimulationResult,
    divergence_reason,
    finish,
    freeze,
    hold,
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
        # F and D: batched matrix products uncompiled (fewer passes); compiled: mul+sum (inductor fuses them).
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
        self.tnorm, self.normalize, self.norm_eps = rm.tnorm, rm.normalize, rm.eps
        self.x_scale = c.input_layer.x_scale
        self.gains = c.implication.gains.detach()  # (*batch, n, 1, 2)
        self.theta_c = c.implication.theta_c.detach()  # (*batch, n, m), updated in place
        self.alpha = c.implication.alpha.detach()  # (*batch, n, m)
        self.omega = c.defuzzification.omega.detach()  # (*batch, n, n, m)
        self.bias = c.defuzzification.bias  # (*batch, n, n)
        self.P, self.r_inv = c.P, c.r_inv  # (*batch, n, 2, 2), (*batch, n, K)
        # α fixed and zero (paper): every α term is an exact zero; skip it in F and in the law.
        self.alpha_live = bool((c.r_inv[..., 1] != 0).any()) or bool((self.alpha != 0).any())
        self.rcond, self.radius, self.eps_star = c.rcond, c.radius, c.eps_star
        self.d0, self.symmetric = c.d0, c.symmetric
        # The symmetric law's new ω is formed before it is written (it reads ω_ki): one buffer, not one per step.
        self._omega_work = torch.empty_like(self.omega) if self.adapt and self.symmetric and self.eager_ops else None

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
        """``q̈`` of eq. (1): ``TwoLinkArm``'s :func:`~neurofuzzy.plants.arms.two_link_acceleration`
        with the hoisted constants and the paper disturbance from hoisted gains, or the robot's
        ``forward_dynamics``."""
        if not self.closed_form:
            return self.robot.forward_dynamics(q, qd, u, t)
        if self.dist_kind == "paper":  # d = K sin(q̇) + k_t sin t
            K, kt = self.dist_K, self.dist_kt
            sd1, sd2 = torch.sin(qd[..., 0]), torch.sin(qd[..., 1])
            st = torch.sin(torch.as_tensor(t, dtype=q.dtype, device=q.device))
            tau = torch.stack((u[..., 0] + (K[0][0] * sd1 + K[0][1] * sd2 + st * kt[0]),
                               u[..., 1] + (K[1][0] * sd1 + K[1][1] * sd2 + st * kt[1])), -1)
        elif self.dist_kind == "call":
            tau = u + self.robot.disturbance(q, qd, t)
        else:
            tau = u
        return two_link_acceleration(q, qd, tau, self.plant, self.robot.preset == "paper")

    # ------------------------------------------------------------------ controller
    def _firing(self, x):
        """ĝ: ``(B, d) -> (B, m)`` (normalised or raw, as the controller): the labels from their
        centres / slopes / widths (:func:`direct_labels`) or the membership module, then
        :func:`~neurofuzzy.fuzzy.functional.rule_firing` and
        :func:`~neurofuzzy.fuzzy.functional.normalize_firing`."""
        if self.labels is not None:
            centre, slope, width, is_sig = self.labels
            mu = torch.where(is_sig, Fn.sigmoid_membership(x, centre, slope), Fn.gaussian_membership(x, centre, width))
        else:
            mu = self.membership(x)
        g = Fn.rule_firing(mu, self.tnorm)
        return Fn.normalize_firing(g, self.norm_eps) if self.normalize else g

    def _dot(self, X, v):
        """``X·v`` over the rule axis. ``X: (*batch, r.., m)``, ``v: (B, m)`` → ``(B, r..)``."""
        if not self.eager_ops:
            shape = (v.shape[0],) + (1,) * (X.dim() - 1 - (1 if self.batched else 0)) + (v.shape[-1],)
            return (X * v.view(shape)).sum(-1)
        if self.batched:
            B = X.shape[0]
            return torch.bmm(v.unsqueeze(1), X.reshape(B, -1, X.shape[-1]).transpose(1, 2)).view(X.shape[:-1])
        return (v @ X.reshape(-1, X.shape[-1]).T).view(v.shape[0], *X.shape[:-1])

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
        h = Fn.takagi_sugeno_output(e, ref.qdd, self.gains)  # (B, n)
        Gc, Gw = self._dot(theta_c, g), self._dot(omega, g)  # (B, n) θ_c·ĝ, (B, n, n) ω_ik·ĝ
        ft = Aa = None
        if self.alpha_live:
            ft = Fn.spread_regressor(g)
            Aa = self._dot(alpha, ft)  # (B, n)     α·f̃
        F = Gc - Aa if self.alpha_live else Gc
        u = Fn.solve_gain(Gw + self.bias, F + h, rcond=self.rcond, on_singular="nan")  # (B, n)  D = ω·ĝ + c
        bad_u = ~torch.isfinite(u).all(-1) & ~frozen
        active = ~(frozen | bad_u)
        u = torch.where(active[:, None], u, 0.0)
        parts = [q, qd, ref.q, ref.qd, u]
        if self.adapt:  # ---- adaptation, eqs. (21)-(25) + discrete projection
            parts += self._adapt(g, ft, e, u, active, (Gc, Gw, Aa), theta_c, alpha, omega)
        # ---- plant: zero-order hold over the substeps
        q1, qd1 = q, qd
        for off in self.offsets:
            q1, qd1 = self.step_fn(self._dynamics, (t + off).to(q.dtype), q1, qd1, u, self.dt)
        new = divergence_reason(q1, qd1, bad_u, frozen, q_limit=self.q_limit, qd_limit=self.qd_limit)
        frozen1, reason, step_of = freeze(new, k, frozen, reason, step_of)
        q1, qd1 = hold(frozen1, q, qd, q1, qd1)
        row = torch.cat([p.to(q.dtype).reshape(q.shape[0], -1) for p in parts], -1)  # (B, row_width)
        return t + self.cp, k + 1, q1, qd1, frozen1, reason, step_of, row

    def _adapt(self, g, ft, e, u, active, forward, theta_c, alpha, omega):
        """One step of the law (:func:`~neurofuzzy.control.adaptation.law_step`, reusing the torque's
        products ``forward = (θ_c·ĝ, ω·ĝ, α·f̃)``), θ written in place into the controller's
        Parameters. Returns the diagnostics of ``DIAGNOSTICS``."""
        st = law.law_step(theta_c, alpha, omega, g, ft, u, e, self.P, self.r_inv, self.cp, d0=self.d0,
                          radius=self.radius, eps_star=self.eps_star, symmetric=self.symmetric, active=active,
                          alpha_live=self.alpha_live, forward=forward, inplace=True,
                          work=self._omega_work)
        diagnostics = law.law_diagnostics(st.inside, st.d_m, st.s, st.scale, st.norms)
        return [diagnostics[key] for key in self.DIAGNOSTICS]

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
        packed = torch.empty(p.T, p.B, loop.row_width, dtype=p.dtype, device=p.device)  # one row copy per record
        t = torch.tensor(p.t0, dtype=torch.float64, device=p.device)
        k_t = torch.zeros((), dtype=torch.int64, device=p.device)
        q, qd, frozen, reason, step_of = p.q0.clone(), p.qd0.clone(), p.frozen, p.reason, p.step_of
        periods = ControlPeriods(p, on_event=loop.refresh_robot,
                                 state=lambda t_py: {"t": t_py, "q": q, "diverged": frozen})
        for _, _, r in periods:
            t, k_t, q, qd, frozen, reason, step_of, row = loop.step(t, k_t, q, qd, frozen, reason, step_of)
            if r is not None:
                packed[r].copy_(row)
        n = p.n
        fields = {key: x.contiguous() for key, x in zip(RECORD[:5], packed.split(n, -1)[:5])}
        fields["e"] = torch.sub(fields["q"], fields["q_ref"])
        fields["ed"] = torch.sub(fields["qd"], fields["qd_ref"])
        diagnostics = {}
        if loop.adapt and p.T > 0:
            d = packed[..., 5 * n:]
            diagnostics = {"in_dead_zone": d[..., 0] != 0, "projecting": d[..., 1] != 0,
                           "s_norm": d[..., 2].contiguous(), "theta_norm": d[..., 3].contiguous()}
        return finish(p, fields, periods.times, q, qd, frozen, reason, step_of, periods.t, diagnostics)


class CompiledEngine(FusedEngine):
    name = "compile"
    summary = ("the fused step under torch.compile (inductor): the fast engine on a GPU; the first run "
               "compiles for 15-25 s")
    compile = True
