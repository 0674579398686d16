"""A small same-math Numba kernel of the paper benchmark, written apart from the package's engine, to
measure the engine against.

It runs B robots of the paper setup (n = 2, four labels per input, 256 rules, product t-norm with
normalised firing, the law (21)–(25) with dead-zone, projection, symmetric ω average and the
discrete projection rescale, eq. (12) by a 2×2 solve, RK4 under zero-order hold with the paper
disturbance), robots outer and control steps inner as the engine, and records q and e = q − q_d
every step. It is written from the equations and the plain-NumPy oracles
(``neurofuzzy/testing``), not from the engine's kernels, and compiled with ``fastmath=True`` (which
lets LLVM assume finite values, so its finite-value tests below may be folded away).
:func:`problem_from` reads every number from the package's objects (labels, θ(0), P, R⁻¹, ρ, ε*,
d0, gains, the plant's closed-form constants, the disturbance's gains, the trajectory's
sinusoids), so both run the same problem.

How a step goes (the straightforward order; the engine's algebra is not reused):

1. reference ``q_d, q̇_d, q̈_d`` from the trajectory's sinusoids at ``t_k = t0 + k·cp``;
2. memberships of ``x = (q, q̇) · x_scale``; each input's labels divided by their sum, so the
   product grid (16 × 16 halves) comes out normalised (``Σ_j ĝ_j = Π_a Σ_l μ_al``);
3. the θ pass: one read of θ for ``θ_c,i·ĝ``, ``ω_ik·ĝ`` and ``|θ_i|²``;
4. the torque ``u = D⁻¹(F + h)`` (NaN where ``σ_min/σ_max < rcond``);
5. the law: ``s_i = bᵀP_i e_i``; outside the dead-zone the rates ``R_i⁻¹ w s_i``, the
   projection (22)–(23) from ``θ_i·θ̇_i`` (closed form over the pass's dot products: ``θ̇`` is
   rank one in the rules), the symmetric ω average, a second pass that writes ``θ + cp θ̇`` and
   sums ``|θ_i(k+1)|²``, and, where that exceeds ``max(|θ_i|, ρ + ε*)``, a third pass that
   rescales (ω by the smallest factor, as the symmetric law needs);
6. RK4 of eq. (1) with ``u`` held, ``d = K sin q̇ + k_t sin t``, and the divergence check (a robot
   whose state leaves ``|q| ≤ q_limit``, ``|q̇| ≤ qd_limit`` or stops being finite stops there).

Stage switches (:func:`kernel`): each stage is a module-level constant the compiled function reads
(numba takes globals as compile-time constants), so a variant with a stage off is a separate
compilation without it, not a branch. ``STATS`` (off by default) adds per-step statistics of the
kind the engine's ``stats_period`` keeps (Σe², max|e|, Σu², max|u|, max|θ_i|, law steps), for
``stage_cost.py``. A stage switched off leaves its outputs as they were (ĝ, the dot products, u
and q keep their last values).

Shape: ``B`` robots, ``n = 2``, ``m = 256``; ``thc (B, 2, m)``, ``om (B, 2, 2, m)``; the record
``rec (B, 2, S, 2)`` (field 0 q, field 1 e).
"""
from __future__ import annotations

import types as pytypes

import numpy as np
import torch
from numba import njit, prange

from neurofuzzy.sim.engines import vector_width

vector_width.prefer_512_bit_vectors()  # the engine's vector-width choice, before anything compiles

__all__ = ["Problem", "problem_from", "kernel", "run", "STAGES"]

N, L, M, HALF_M = 2, 4, 256, 16
#: The stages a variant can switch off (``stage_cost.py``), and the one it can switch on.
STAGES = ("TRAJECTORY", "FIRING", "THETA_PASS", "LAW", "GAIN_SOLVE", "PLANT", "RECORD")
TRAJECTORY = FIRING = THETA_PASS = LAW = GAIN_SOLVE = PLANT = RECORD = 1
STATS = 0
#: ``cst``: the working dtype's scalars, by index.
(C_ZERO, C_HALF, C_ONE, C_TWO, C_SIX, C_CP, C_D0SQ, C_RHO, C_EPS, C_CAP, C_RCOND, C_TINY, C_NAN, C_QLIM,
 C_QDLIM) = range(15)
_OPTS = dict(fastmath=True, error_model="numpy", boundscheck=False, nogil=True)


class Problem:
    """Everything one reference run reads, as NumPy arrays of the working dtype (see
    :func:`problem_from`). ``thc``, ``om`` are copies: the reference advances them, the package's
    controller is left as it was."""

    def __init__(self, **arrays):
        self.__dict__.update(arrays)

    def copy(self) -> "Problem":
        return Problem(**{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()})


def _shared(x: torch.Tensor, item_dims: int, what: str) -> np.ndarray:
    """One row of a controller tensor that the benchmark's robots share (refused when they differ)."""
    x = x.detach().reshape(-1, *x.shape[x.dim() - item_dims:])
    if not bool((x == x[:1]).all()):
        raise ValueError(f"the reference kernel needs {what} shared by all robots")
    return x[0].numpy()


def _labels(membership) -> tuple[np.ndarray, ...]:
    """``(centre, slope, width, is_sigmoid)``, each ``(2n, L)``, from the label families' tensors."""
    spec = membership.numba_spec()
    cen, slo, wid, sig = [], [], [], []
    for fam, fs in zip(spec.options["modules"], spec.options["families"]):
        c = fs.arrays["centre"].detach()
        cen.append(c)
        is_sig = fs.kind == "sigmoid"
        slo.append(fs.arrays["slope"].detach() if is_sig else torch.ones_like(c))
        wid.append(torch.ones_like(c) if is_sig else fs.arrays["width"].detach())
        sig.append(torch.full_like(c, float(is_sig)))
    order = spec.arrays["order"]
    return tuple(torch.cat(x, -1).index_select(-1, order).reshape(-1, 2 * N, L)[0].numpy() for x in (cen, slo, wid, sig))


def problem_from(robot, ctrl, traj, q0, qd0, *, dt=1e-3, control_period=1e-3, q_limit=1e2, qd_limit=1e3) -> Problem:
    """The reference's arrays for ``simulate(robot, ctrl, traj, q0, qd0, ...)``: a ``TwoLinkArm`` of
    batch ``(B,)`` with a ``FrictionDisturbance``, an ``AdaptiveFuzzyController`` of n = 2 with
    four labels per input, the symmetric law, α = 0 and R⁻¹'s α entries 0 (the paper's setting),
    and a ``SinusoidTrajectory``. Refuses (``ValueError``) anything else."""
    real = q0.dtype
    s = ctrl.numba_spec()
    o = s.options
    if (o["n"], o["m"], o["tnorm"], o["normalize"], o["symmetric"]) != (N, M, "product", True, True):
        raise ValueError("the reference kernel runs n = 2, 256 rules, product t-norm, normalised, symmetric law")
    if bool((s.arrays["alpha"] != 0).any()) or bool((s.arrays["r_inv"][..., 1] != 0).any()):
        raise ValueError("the reference kernel runs α = 0 with R⁻¹'s α entries 0 (the paper's setting)")
    if round(control_period / dt) != 1:
        raise ValueError("the reference kernel runs one plant step per control period")
    B = q0.shape[0]
    k = robot.closed_form_constants()
    keys = ("a", "a2", "b", "m11c", "J1", "m22", "g2c", "g1c")
    plant = torch.stack(torch.broadcast_tensors(*[k[x] for x in keys]), -1).expand(B, len(keys))
    cen, slo, wid, sig = _labels(o["membership"])
    eps = o["norm_eps"] if o["norm_eps"] is not None else torch.finfo(real).tiny
    cst = [0.0, 0.5, 1.0, 2.0, 6.0, control_period, float(s.arrays["d0"]) ** 2, o["radius"], o["eps_star"],
           o["radius"] + o["eps_star"], o["rcond"], torch.finfo(real).tiny, float("nan"), q_limit, qd_limit]
    np_real = np.float32 if real == torch.float32 else np.float64
    d = robot.disturbance
    arr = dict(
        cen=cen, slo=slo, wid=wid, is_sig=sig, xs=s.arrays["x_scale"].detach().expand(2 * N).numpy(),
        gains=_shared(s.arrays["gains"][..., 0, :], 2, "the gains"), bias=_shared(s.arrays["bias"], 2, "C"),
        P1=_shared(s.arrays["P"][..., 1, :], 2, "P"), ri=_shared(s.arrays["r_inv"], 2, "R⁻¹"),
        plant=plant.detach().numpy(), dK=d.velocity_gain.detach().numpy(), dkt=d.time_gain.detach().numpy(),
        amp=traj.amplitude.numpy(), omg=traj.omega.numpy(), pha=traj.phase.numpy(), off=traj.offset.numpy(),
        cst=np.array(cst), q=q0.numpy(), qd=qd0.numpy(), norm_eps=eps,
        thc=s.arrays["theta_c"].detach().reshape(B, N, M).numpy(), om=s.arrays["omega"].detach().reshape(B, N, N, M).numpy())
    arr = {key: np.array(v, dtype=np_real, order="C") if isinstance(v, np.ndarray) else v for key, v in arr.items()}  # copies
    arr["cst"][C_NAN] = np.nan
    return Problem(dt=dt, cp64=float(control_period), **arr)


# ---------------------------------------------------------------------------- the stages
@njit(inline="always", **_OPTS)
def reference_at(t, amp, omg, pha, off, rf):
    """``rf (3, n)``: ``q_d = off + Σ a sin(ωt + φ)``, ``q̇_d``, ``q̈_d`` of the trajectory's sinusoids."""
    for i in range(N):
        a0 = off[i]
        a1 = a2 = off.dtype.type(0)
        for kk in range(amp.shape[1]):
            arg = omg[i, kk] * t + pha[i, kk]
            sn, cs = np.sin(arg), np.cos(arg)
            aw = amp[i, kk] * omg[i, kk]
            a0 += amp[i, kk] * sn
            a1 += aw * cs
            a2 -= aw * omg[i, kk] * sn
        rf[0, i], rf[1, i], rf[2, i] = a0, a1, a2


@njit(inline="always", **_OPTS)
def fire(x, cen, slo, wid, is_sig, mu, head, tail, g, one):
    """ĝ (eqs. 8–9): each input's four labels normalised by their sum, then the grid of rule
    ``j = ((l1 L + l2) L + l3) L + l4`` as the outer product of the (q1, q2) and (q̇1, q̇2) halves.
    No guard for a zero label sum: the paper's four labels sum to more than 0.5 at every x (the
    sigmoids tend to 1 on their sides), so the package's ``norm_eps`` test never fires for them."""
    for a in range(2 * N):
        s = x.dtype.type(0)
        for l in range(L):
            z = x[a] - cen[a, l]
            gz = z / wid[a, l]
            v = one / (one + np.exp(-slo[a, l] * z)) if is_sig[a, l] != 0 else np.exp(-gz * gz)
            mu[a, l] = v
            s += v
        for l in range(L):
            mu[a, l] = mu[a, l] / s
    for i in range(L):
        for j in range(L):
            head[i * L + j] = mu[0, i] * mu[1, j]
            tail[i * L + j] = mu[2, i] * mu[3, j]
    for i in range(HALF_M):
        hi = head[i]
        for j in range(HALF_M):
            g[i * HALF_M + j] = hi * tail[j]


@njit(inline="always", **_OPTS)
def theta_pass(thc, om, g, acc):
    """``acc[0:2] = θ_c,i·ĝ``, ``acc[2:6] = ω_ik·ĝ`` (row-major ik), ``acc[6:8] = |θ_i|²``."""
    z = g.dtype.type(0)
    c0 = c1 = w00 = w01 = w10 = w11 = n0 = n1 = z
    for j in range(M):
        gj = g[j]
        a0, a1, b00, b01, b10, b11 = thc[0, j], thc[1, j], om[0, 0, j], om[0, 1, j], om[1, 0, j], om[1, 1, j]
        c0 += a0 * gj
        c1 += a1 * gj
        w00 += b00 * gj
        w01 += b01 * gj
        w10 += b10 * gj
        w11 += b11 * gj
        n0 += a0 * a0 + b00 * b00 + b01 * b01
        n1 += a1 * a1 + b10 * b10 + b11 * b11
    acc[0], acc[1], acc[2], acc[3], acc[4], acc[5], acc[6], acc[7] = c0, c1, w00, w01, w10, w11, n0, n1


@njit(inline="always", **_OPTS)
def gain_solve(acc, bias, F, u, cst):
    """``u = D⁻¹ F`` (eq. 12), ``D = ω·ĝ + C``; NaN where D is not finite or ``σ_min/σ_max < rcond``."""
    a, b = acc[2] + bias[0, 0], acc[3] + bias[0, 1]
    c, d = acc[4] + bias[1, 0], acc[5] + bias[1, 1]
    det = a * d - b * c
    fro2 = a * a + b * b + c * c + d * d
    smax2 = cst[C_HALF] * (fro2 + np.sqrt(max(fro2 * fro2 - cst[C_TWO] * cst[C_TWO] * det * det, cst[C_ZERO])))
    ok = np.isfinite(fro2) and abs(det) / max(smax2, cst[C_TINY]) >= cst[C_RCOND]
    u[0] = (d * F[0] - b * F[1]) / det if ok else cst[C_NAN]
    u[1] = (a * F[1] - c * F[0]) / det if ok else cst[C_NAN]


@njit(inline="always", **_OPTS)
def _new_row(x, y, p, r, bb, gj):
    """One rule's entry after the step: ``p x + r y + b ĝ_j`` (``y``: ω_ki for ω_ik, else 0)."""
    return p * x + r * y + bb * gj


@njit(inline="always", **_OPTS)
def law_coefficients(e, u, acc, P1, ri, cst, cf):
    """The law (21)–(23) and (25) for one step as ``θ(k+1) = p θ + r θᵀ + b ĝ`` per row:
    ``cf[0, i] = (p, b)`` of θ_c,i, ``cf[1 + i, k] = (p, r, b)`` of ω_ik (r multiplies ω_ki,
    the symmetric average). Returns ``False`` inside the dead-zone (``Σ s_i² ≤ d0²``: no step)."""
    zero, one, half, cp = cst[C_ZERO], cst[C_ONE], cst[C_HALF], cst[C_CP]
    s0 = P1[0, 0] * e[0, 0] + P1[0, 1] * e[0, 1]  # s_i = bᵀ P_i e_i
    s1 = P1[1, 0] * e[1, 0] + P1[1, 1] * e[1, 1]
    if s0 * s0 + s1 * s1 <= cst[C_D0SQ]:
        return False
    coef = (zero, zero)
    for i in range(N):
        si = s0 if i == 0 else s1
        cu0, cu1 = ri[i, 2] * si * u[0], ri[i, 3] * si * u[1]  # ω̇_ik = R⁻¹_i,2+k s_i u_k ĝ
        inner = -(ri[i, 0] * si) * acc[i] + cu0 * acc[2 + 2 * i] + cu1 * acc[3 + 2 * i]  # θ_i·θ̇_i
        nrm = np.sqrt(acc[6 + i])
        d_m = min((nrm - cst[C_RHO]) / cst[C_EPS], one) if (inner > zero and nrm > cst[C_RHO]) else zero  # (22)-(23)
        c = d_m * inner / max(acc[6 + i], cst[C_TINY])
        coef = (c, coef[1]) if i == 0 else (coef[0], c)
        cf[0, i, 0], cf[0, i, 1] = one - cp * c, -cp * (ri[i, 0] * si)
        cf[1 + i, 0, 2], cf[1 + i, 1, 2] = cu0, cu1  # the unaveraged ω rates, averaged below
    for i in range(N):
        for kk in range(N):
            cf[1 + i, kk, 0] = one - half * cp * coef[i]
            cf[1 + i, kk, 1] = -half * cp * coef[kk]
    b01 = half * cp * (cf[1, 1, 2] + cf[2, 0, 2])  # (25): ½(ω̇_12 + ω̇_21)
    cf[1, 0, 2], cf[2, 1, 2] = cp * cf[1, 0, 2], cp * cf[2, 1, 2]
    cf[1, 1, 2], cf[2, 0, 2] = b01, b01
    return True


@njit(inline="always", **_OPTS)
def law_step(thc, om, g, acc, cf, cst):
    """The step of θ by ``cf``: a read pass for ``|θ_i(k+1)|²``, the discrete projection rescale
    ``max(|θ_i|, ρ + ε*) / |θ_i(k+1)|`` where it exceeds that (ω by the smallest factor), then a
    pass that writes the rescaled step. A step that is not finite is dropped."""
    z = g.dtype.type(0)
    n0 = n1 = z
    for j in range(M):
        gj = g[j]
        a0 = _new_row(thc[0, j], z, cf[0, 0, 0], z, cf[0, 0, 1], gj)
        a1 = _new_row(thc[1, j], z, cf[0, 1, 0], z, cf[0, 1, 1], gj)
        b00 = _new_row(om[0, 0, j], om[0, 0, j], cf[1, 0, 0], cf[1, 0, 1], cf[1, 0, 2], gj)
        b01 = _new_row(om[0, 1, j], om[1, 0, j], cf[1, 1, 0], cf[1, 1, 1], cf[1, 1, 2], gj)
        b10 = _new_row(om[1, 0, j], om[0, 1, j], cf[2, 0, 0], cf[2, 0, 1], cf[2, 0, 2], gj)
        b11 = _new_row(om[1, 1, j], om[1, 1, j], cf[2, 1, 0], cf[2, 1, 1], cf[2, 1, 2], gj)
        n0 += a0 * a0 + b00 * b00 + b01 * b01
        n1 += a1 * a1 + b10 * b10 + b11 * b11
    if not (np.isfinite(n0) and np.isfinite(n1)):
        return
    sc0 = sc1 = cst[C_ONE]
    c0, c1 = max(np.sqrt(acc[6]), cst[C_CAP]), max(np.sqrt(acc[7]), cst[C_CAP])
    r0, r1 = np.sqrt(n0), np.sqrt(n1)
    if r0 > c0:
        sc0 = c0 / max(r0, cst[C_TINY])
    if r1 > c1:
        sc1 = c1 / max(r1, cst[C_TINY])
    sw = min(sc0, sc1)
    for j in range(M):
        gj = g[j]
        x00, x01, x10, x11 = om[0, 0, j], om[0, 1, j], om[1, 0, j], om[1, 1, j]
        thc[0, j] = sc0 * _new_row(thc[0, j], z, cf[0, 0, 0], z, cf[0, 0, 1], gj)
        thc[1, j] = sc1 * _new_row(thc[1, j], z, cf[0, 1, 0], z, cf[0, 1, 1], gj)
        om[0, 0, j] = sw * _new_row(x00, x00, cf[1, 0, 0], cf[1, 0, 1], cf[1, 0, 2], gj)
        om[0, 1, j] = sw * _new_row(x01, x10, cf[1, 1, 0], cf[1, 1, 1], cf[1, 1, 2], gj)
        om[1, 0, j] = sw * _new_row(x10, x01, cf[2, 0, 0], cf[2, 0, 1], cf[2, 0, 2], gj)
        om[1, 1, j] = sw * _new_row(x11, x11, cf[2, 1, 0], cf[2, 1, 1], cf[2, 1, 2], gj)


@njit(inline="always", **_OPTS)
def accel(k, q0, q1, v0, v1, u, dK, dkt, st):
    """``q̈ = M⁻¹(u + d − c − g)`` (eq. 1) of the two-link arm, paper gravity, ``d = K sin q̇ + k_t sin t``
    (``st = sin t``); ``k``: ``closed_form_constants`` (a, a2, b, m11c, J1, m22, g2c, g1c)."""
    c2, s2 = np.cos(q1), np.sin(q1)
    m00, m01, m11 = k[3] + k[1] * c2 + k[4], k[2] + k[0] * c2, k[5]
    g2 = k[6] * np.cos(q0 + q1)
    h0 = k[7] * c2 + g2 - k[0] * s2 * (v0 * v1 + v0 * v1 + v1 * v1)
    h1 = k[0] * s2 * v0 * v0 + g2
    sv0, sv1 = np.sin(v0), np.sin(v1)
    r0 = u[0] + (dK[0, 0] * sv0 + dK[0, 1] * sv1 + st * dkt[0]) - h0
    r1 = u[1] + (dK[1, 0] * sv0 + dK[1, 1] * sv1 + st * dkt[1]) - h1
    det = m00 * m11 - m01 * m01
    return (m11 * r0 - m01 * r1) / det, (m00 * r1 - m01 * r0) / det


@njit(inline="always", **_OPTS)
def rk4(k, q, qd, u, dK, dkt, tt, dt, cst):
    """One RK4 step of length ``dt`` with ``u`` held, ``q``, ``q̇`` in place (stage times t, t + dt/2, t + dt)."""
    h = cst[C_HALF] * dt
    s0, s1, s2 = np.sin(tt), np.sin(tt + h), np.sin(tt + dt)
    x0, x1, v0, v1 = q[0], q[1], qd[0], qd[1]
    a0, a1 = accel(k, x0, x1, v0, v1, u, dK, dkt, s0)
    b0, b1 = accel(k, x0 + h * v0, x1 + h * v1, v0 + h * a0, v1 + h * a1, u, dK, dkt, s1)
    c0, c1 = accel(k, x0 + h * (v0 + h * a0), x1 + h * (v1 + h * a1), v0 + h * b0, v1 + h * b1, u, dK, dkt, s1)
    d0, d1 = accel(k, x0 + dt * (v0 + h * b0), x1 + dt * (v1 + h * b1), v0 + dt * c0, v1 + dt * c1, u, dK, dkt, s2)
    w, two = dt / cst[C_SIX], cst[C_TWO]
    q[0] = x0 + w * (v0 + two * (v0 + h * a0) + two * (v0 + h * b0) + (v0 + dt * c0))
    q[1] = x1 + w * (v1 + two * (v1 + h * a1) + two * (v1 + h * b1) + (v1 + dt * c1))
    qd[0] = v0 + w * (a0 + two * b0 + two * c0 + d0)
    qd[1] = v1 + w * (a1 + two * b1 + two * c1 + d1)


@njit(inline="always", **_OPTS)
def add_stats(st, e, u, acc, stepped):
    """Per-step statistics (float64): Σe², max|e|, Σu², max|u| per joint, max |θ_i| (before the step),
    the count of steps the law stepped θ (outside the dead-zone), the count of steps."""
    st[10] += 1 if stepped else 0
    st[11] += 1
    for i in range(N):
        ei, ui = np.float64(e[i, 0]), np.float64(u[i])
        st[i] += ei * ei
        st[2 + i] = max(st[2 + i], abs(ei))
        st[4 + i] += ui * ui
        st[6 + i] = max(st[6 + i], abs(ui))
        st[8 + i] = max(st[8 + i], np.sqrt(np.float64(acc[6 + i])))


def _robot(b, S, t0, cp, dt, lab, ctl, plantc, trj, state, out, cst):
    """Control steps 0 .. S − 1 of robot ``b`` from time ``t0`` (float64, advanced by ``cp`` a step as
    ``simulate`` does; see the module docstring for the order of a step). Returns the steps run (a
    robot that diverges stops after that step)."""
    cen, slo, wid, is_sig, xs = lab
    gains, bias, P1, ri = ctl
    plant, dK, dkt = plantc
    q_all, qd_all, thc_all, om_all = state
    rec, stats = out
    real = q_all.dtype.type
    one = cst[C_ONE]
    q, qd, u, F, x = np.empty(N, q_all.dtype), np.empty(N, q_all.dtype), np.zeros(N, q_all.dtype), \
        np.empty(N, q_all.dtype), np.empty(2 * N, q_all.dtype)
    mu, rf, e = np.empty((2 * N, L), q_all.dtype), np.zeros((3, N), q_all.dtype), np.empty((N, 2), q_all.dtype)
    head, tail, g = np.empty(HALF_M, q_all.dtype), np.empty(HALF_M, q_all.dtype), np.zeros(M, q_all.dtype)
    acc, cf = np.zeros(8, q_all.dtype), np.zeros((1 + N, N, 3), q_all.dtype)
    thc, om, k = thc_all[b], om_all[b], plant[b]
    for i in range(N):
        q[i], qd[i] = q_all[b, i], qd_all[b, i]
    t = t0
    for s in range(S):
        tt = real(t)
        if TRAJECTORY:
            reference_at(tt, trj[0], trj[1], trj[2], trj[3], rf)
        for i in range(N):
            x[i], x[N + i] = q[i] * xs[i], qd[i] * xs[N + i]
            e[i, 0], e[i, 1] = q[i] - rf[0, i], qd[i] - rf[1, i]
            F[i] = rf[2, i] - (gains[i, 0] * e[i, 0] + gains[i, 1] * e[i, 1])  # h = q̈_d − K_p e − K_v ė
        if FIRING:
            fire(x, cen, slo, wid, is_sig, mu, head, tail, g, one)
        if THETA_PASS:
            theta_pass(thc, om, g, acc)
        F[0], F[1] = F[0] + acc[0], F[1] + acc[1]  # F + h (α = 0)
        if GAIN_SOLVE:
            gain_solve(acc, bias, F, u, cst)
        active = np.isfinite(u[0]) and np.isfinite(u[1])
        if not active:
            u[0] = u[1] = cst[C_ZERO]
        if RECORD:
            for i in range(N):
                rec[b, 0, s, i], rec[b, 1, s, i] = q[i], e[i, 0]
        stepped = False
        if LAW and active:
            stepped = law_coefficients(e, u, acc, P1, ri, cst, cf)
        if stepped:
            law_step(thc, om, g, acc, cf, cst)
        if STATS:
            add_stats(stats[b], e, u, acc, stepped)
        if PLANT:
            rk4(k, q, qd, u, dK, dkt, tt, real(dt), cst)
        ok = np.isfinite(q[0]) and np.isfinite(q[1]) and np.isfinite(qd[0]) and np.isfinite(qd[1])
        if not ok or max(abs(q[0]), abs(q[1])) > cst[C_QLIM] or max(abs(qd[0]), abs(qd[1])) > cst[C_QDLIM]:
            S = s + 1  # diverged: the robot stops here
            break
        t += cp
    for i in range(N):
        q_all[b, i], qd_all[b, i] = q[i], qd[i]
    return S


def _serial(S, t0, cp, dt, lab, ctl, plantc, trj, state, out, cst, ran):
    """Every robot in turn on the calling thread."""
    for b in range(state[0].shape[0]):
        ran[b] = robot_steps(b, S, t0, cp, dt, lab, ctl, plantc, trj, state, out, cst)  # noqa: F821 - see kernel()


def _parallel(S, t0, cp, dt, lab, ctl, plantc, trj, state, out, cst, ran):
    """The robots spread over numba's threads."""
    for b in prange(state[0].shape[0]):
        ran[b] = robot_steps(b, S, t0, cp, dt, lab, ctl, plantc, trj, state, out, cst)  # noqa: F821 - see kernel()


_made: dict = {}


def kernel(off: tuple = (), *, stats: bool = False, parallel: bool = False):
    """The driver with the stages in ``off`` (names of :data:`STAGES`) compiled out and, with
    ``stats``, the statistics compiled in; ``parallel``: the robots over numba's threads. Each
    variant is its own compilation (numba reads the stage constants at compile time), cached on disk
    under its own name."""
    bad = set(off) - set(STAGES)
    if bad:
        raise ValueError(f"unknown stages {sorted(bad)}; choose from {STAGES}")
    key = (tuple(sorted(off)), bool(stats), bool(parallel))
    if key not in _made:
        tag = "_".join(["no_" + x.lower() for x in key[0]] + (["stats"] if stats else []) + [
            "parallel" if parallel else "serial"])
        scope = dict(globals(), **{x: 0 for x in key[0]}, STATS=int(stats))
        robot = pytypes.FunctionType(_robot.__code__, scope, f"robot_steps_{tag}")
        robot.__qualname__ = robot.__name__
        scope["robot_steps"] = njit(inline="always", cache=True, **_OPTS)(robot)
        drv = _parallel if parallel else _serial
        f = pytypes.FunctionType(drv.__code__, scope, f"drive_{tag}")
        f.__qualname__ = f.__name__
        _made[key] = njit(cache=True, parallel=parallel, **_OPTS)(f)
    return _made[key]


def run(p: Problem, steps: int, *, t0: float = 0.0, off: tuple = (), stats: bool = False,
        parallel: bool = False) -> np.ndarray:
    """``steps`` control steps of every robot of ``p`` (its ``q``, ``qd``, ``thc``, ``om`` advanced
    in place); returns the record ``(B, 2, steps, 2)`` (q, e). ``p.stats`` (``(B, 12)`` float64, see
    :func:`add_stats`) is made when first asked for; ``p.ran (B,)`` holds the steps each robot ran."""
    B = p.q.shape[0]
    rec = np.zeros((B, 2, steps, N), p.q.dtype)
    if not hasattr(p, "stats"):
        p.stats = np.zeros((B, 12))
    ran = p.ran = np.zeros(B, np.int64)
    kernel(off, stats=stats, parallel=parallel)(
        steps, float(t0), p.cp64, float(p.dt),
        (p.cen, p.slo, p.wid, p.is_sig, p.xs), (p.gains, p.bias, p.P1, p.ri), (p.plant, p.dK, p.dkt),
        (p.amp, p.omg, p.pha, p.off), (p.q, p.qd, p.thc, p.om), (rec, p.stats), p.cst, ran)
    return rec
