"""Numba kernels of the CPU engine: one definition of the plant, the integrators, every
controller and the adaptation law for compiled code.

The torch definitions are :mod:`neurofuzzy.plants.arms` (plant), :mod:`neurofuzzy.sim.integrators`,
:mod:`neurofuzzy.control.baselines` and :mod:`neurofuzzy.control.controller` / :mod:`neurofuzzy.control.adaptation`
(the law); these kernels compute the same quantities robot by robot, and the engine tests
hold them to the torch engines at ~1e-12 in float64.

Layout: robots are independent, so the drivers made by :func:`segment_kernels` (``prange``
over robots, or one thread for small batches, or :class:`~neurofuzzy.sim.control_step.ControlStep`'s
address-table entry) run each robot through a whole segment of control periods before the next
robot, and its adapted parameters stay in cache. All call :func:`robot_segment`, which runs
without numba's reference counting (see ``_JIT``) on work buffers its driver allocates.

Every scalar argument comes in two arrays, ``iv`` (int64) and ``dv`` (the working dtype,
so that float32 runs stay float32: numba promotes a float32 times a Python literal to
float64, hence the typed constants ``dv[D_HALF]``, ``dv[D_ONE]``, ``dv[D_TWO]``, …). Their
layouts are the name tuples ``INTS`` and ``DBLS`` below; the engine builds both arrays from
these tuples, so there is one definition of the layout.

Shape symbols: ``B`` robots, ``n`` joints, ``d = 2n``, ``L`` labels per input, ``m = L**d``
rules, ``K = 2 + n`` parameter blocks per joint, ``S`` control periods in a segment,
``T`` recorded samples.
"""
from __future__ import annotations

import types as pytypes

import numpy as np
from numba import carray, njit, prange, types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

from . import vector_width
from .cache_lock import guard, guard_all
from .noise import measure_robot

# Floating-point semantics. float32 kernels may reassociate and contract (``_FM``: the loops
# over the rules vectorise, in an order that depends on the CPU's vector width and LLVM's
# tuning for it); not 'fast': no-NaN/no-inf flags would fold away the divergence checks.
# float64 kernels are compiled without fast-math (``_EXACT``): every operation is rounded in
# the program's order, so a float64 run gives the same bits on every x86-64 CPU (AVX2 or
# AVX-512, any vector width; ``tests/test_float64_any_cpu.py``). The per-step pieces are inlined
# into :func:`robot_segment`, and the helpers it calls leave ``fastmath`` unset, which numba
# then takes from the caller: the one setting of each of its two compilations decides.
# (``fastmath=False`` must be given explicitly: unset, a function inherits its caller's.)
_FM = {"reassoc", "contract", "nsz"}
# The per-robot code runs without numba's reference counting (``_nrt=False``): it allocates
# nothing (the drivers hand it its work buffers) and every array it sees outlives the call, but
# with counting on, each array passed to a function or viewed costs two atomic updates, about
# 40 % of the kernel's time in a profile (``perf``: ``NRT_incref``/``NRT_decref``).
# fastmath is left unset (the caller's); forceinline is False explicitly: unset, it too would be
# taken from an ``_INLINE`` caller.
_JIT = dict(cache=True, error_model="numpy", boundscheck=False, nogil=True, _nrt=False, forceinline=False)
_EXACT = dict(_JIT, fastmath=False)
_FAST = dict(_JIT, fastmath=_FM)
_DRIVER = dict(cache=True, fastmath=_FM, error_model="numpy", boundscheck=False, nogil=True)  # allocates
# The per-step pieces are compiled each on its own and carry LLVM's ``alwaysinline`` (numba's
# ``forceinline``): LLVM inlines them into :func:`robot_segment` when it links the kernel, so the
# kernel is one function with no argument marshalling. Numba's own inliner (``inline="always"``,
# on its IR) gave the same function but copied each callee's IR whole at each level: 14 s of the
# float64 kernel's 45 s cold compile (that compile and the speed of both: docs/design-notes.md).
# Each piece is now a cached function of its own, keyed by its argument types only: the first
# caller's fast-math setting is the one it keeps in this process and on disk, so only the kernels'
# two compilations (and code compiled with their flags) may call them.
_INLINE = dict(_JIT, forceinline=True)
#: Whether the kernels compile for an AVX-512 processor; :func:`firing`'s rule grid is shaped by it
#: (a compile-time constant: one machine code per processor, as numba's cache keeps them).
_AVX512 = vector_width.avx512_target()

INTS = ("kind", "n", "L", "m", "k0", "nsteps", "rec_every", "T_rec", "nsub", "integrator", "plant_kind",
        "paper", "plant_batched", "dist", "normalize", "tnorm_min", "prod_sums", "labels_batched",
        "ctrl_batched", "alpha_live", "adapt", "symmetric", "model_kind", "model_paper", "model_batched",
        "stats", "meas", "delay", "j0", "sat", "umax_batched", "rec_fields", "rec_diag")
DBLS = ("dt", "cp", "q_limit", "qd_limit", "d0_sq", "radius", "eps_star", "cap", "rcond", "norm_eps", "tiny",
        "lam", "kd", "zero", "half", "one", "two", "six", "nan")
(I_KIND, I_N, I_L, I_M, I_K0, I_NSTEPS, I_REC_EVERY, I_T_REC, I_NSUB, I_INTEGRATOR, I_PLANT_KIND,
 I_PAPER, I_PLANT_BATCHED, I_DIST, I_NORMALIZE, I_TNORM_MIN, I_PROD_SUMS, I_LABELS_BATCHED,
 I_CTRL_BATCHED, I_ALPHA_LIVE, I_ADAPT, I_SYMMETRIC, I_MODEL_KIND, I_MODEL_PAPER, I_MODEL_BATCHED) = range(INTS.index("stats"))
#: The loop extras' (``robot_segment``): statistics on, measurement model on, its delay, the absolute
#: index of step 0, torque saturation on, one limit row per robot; then what is recorded: a bit
#: mask of ``base.RECORD``'s fields (bit j: field j, each in the record's next row) and the law's
#: diagnostics on.
I_STATS, I_MEAS, I_DELAY, I_J0, I_SAT, I_UMAX_BATCHED, I_REC_FIELDS, I_REC_DIAG = range(INTS.index("stats"), len(INTS))
#: The recordable fields (``base.RECORD``: q, q̇, q_d, q̇_d, u, e, ė), and ``iv[I_REC_FIELDS]`` for all of them.
N_FIELDS = 7
ALL_FIELDS = (1 << N_FIELDS) - 1
(D_DT, D_CP, D_Q_LIMIT, D_QD_LIMIT, D_D0_SQ, D_RADIUS, D_EPS_STAR, D_CAP, D_RCOND, D_NORM_EPS, D_TINY,
 D_LAM, D_KD, D_ZERO, D_HALF, D_ONE, D_TWO, D_SIX, D_NAN) = range(len(DBLS))
N_DBLS = len(DBLS)

#: Controller kinds (``iv[I_KIND]``).
ADAPTIVE, PID, COMPUTED_TORQUE, SLOTINE_LI = 0, 1, 2, 3
#: Plant kinds: the two-link arm in closed form, the planar point-mass chain.
TWO_LINK, CHAIN = 0, 1
#: Two-link constants (``plant[b]``), as ``TwoLinkArm``'s closed form.
TWO_LINK_KEYS = ("a", "a2", "b", "m11c", "J1", "m22", "g2c", "g1c")
K_A, K_A2, K_B, K_M11C, K_J1, K_M22, K_G2C, K_G1C = range(8)
#: Integrators (``iv[I_INTEGRATOR]``) and their stage counts (sines of the stage times).
INTEGRATOR_CODES = {"rk4": 0, "euler": 1, "semi_implicit": 2}
STAGES = {"rk4": 3, "euler": 1, "semi_implicit": 1}
RK4, EULER, SEMI_IMPLICIT = 0, 1, 2
#: ``simulation.Divergence`` codes the kernel writes.
DIV_NONE, DIV_NONFINITE_STATE, DIV_STATE_LIMIT, DIV_NONFINITE_TORQUE = 0, 1, 2, 3



#: Work rows of :func:`adaptive_law`: ``wk[W_*, i]`` per joint, ``wm[M_*, i, k]`` per joint pair/block
#: (2-D indexing rather than views: each view costs two atomic reference-count updates).
(W_S, W_NORM, W_D_M, W_A, W_BC, W_BA, W_NSQ, W_SQ, W_COEF, W_SQ_W, W_SCALE) = range(11)
W_THETA = 11  # |θ_i| after the step (the per-period statistics read it)
WORK_ROWS = 12
(M_C, M_CU, M_P, M_R, M_BW) = range(5)


# ---------------------------------------------------------------------------- NaN-propagating clamps
@njit(**_JIT)
def clamp_lo(x, lo):
    """torch's ``clamp_min``: NaN stays NaN (``max`` would drop it)."""
    return lo if x < lo else x


@njit(**_JIT)
def clamp_hi(x, hi):
    """torch's ``clamp_max``: NaN stays NaN."""
    return hi if x > hi else x


# ---------------------------------------------------------------------------- plant
#: Rows of the plant's work array ``ws: (PLANT_ROWS + 2n, n)``: stage states and slopes,
#: ``h = c + g``, the right-hand side, ``sin q̇``, the held torque, the chain's angle sums,
#: then ``M`` (n rows) and the chain's ``W`` (n rows).
(R_Q, R_QD, R_X, R_V2, R_V3, R_V4, R_A1, R_A2, R_A3, R_A4, R_H, R_RHS, R_SD, R_U, R_PHI, R_PHID, R_MU, R_ZC,
 R_SEG) = range(19)
PLANT_ROWS = 19
R_M = PLANT_ROWS


@njit(**_INLINE)
def plant_terms(kind, k, paper, n, ws, rq, rqd, dv):
    """``M(q)`` and ``h = c(q, q̇) + g(q)`` of eq. (1) for ``q = ws[rq]``, ``q̇ = ws[rqd]``, into
    ``ws[R_M:R_M + n]`` and ``ws[R_H]``.

    ``kind == TWO_LINK``: ``TwoLinkArm`` (constants ``TWO_LINK_KEYS``; ``paper`` selects
    the printed gravity). ``kind == CHAIN``: ``PlanarArm``'s point-mass chain with
    constants ``(masses (n), lengths (n), armature (n), g0)``, absolute angles
    ``φ_a = q_1 + … + q_a`` and tail masses ``μ_a``:
    ``M_ij = Σ_{a≥i} Σ_{b≥j} W_ab + J_i δ_ij`` with ``W_ab = r_a r_b μ_max(a,b) cos(φ_a − φ_b)``,
    ``h_i = Σ_{a≥i} (Σ_b r_a r_b μ_max(a,b) sin(φ_a − φ_b) φ̇_b² + g0 μ_a r_a cos φ_a)``.
    (Work arrays are indexed by row, never sliced: a view costs two atomic reference-count
    updates, more than this whole function for n = 2.)
    """
    zero = dv[D_ZERO]
    if kind == TWO_LINK:
        q0, q1, qd0, qd1 = ws[rq, 0], ws[rq, 1], ws[rqd, 0], ws[rqd, 1]
        c2, s2 = np.cos(q1), np.sin(q1)
        m12 = k[K_B] + k[K_A] * c2
        ws[R_M, 0] = k[K_M11C] + k[K_A2] * c2 + k[K_J1]
        ws[R_M, 1] = m12
        ws[R_M + 1, 0] = m12
        ws[R_M + 1, 1] = k[K_M22]
        g2 = k[K_G2C] * np.cos(q0 + q1)
        g1 = k[K_G1C] * (c2 if paper else np.cos(q0)) + g2
        ws[R_H, 0] = g1 - k[K_A] * s2 * (dv[D_TWO] * qd0 * qd1 + qd1 * qd1)
        ws[R_H, 1] = k[K_A] * s2 * qd0 * qd0 + g2
        return
    g0 = k[3 * n]
    RW = R_M + n  # rows of W
    acc, accd, tail = zero, zero, zero
    for a in range(n):
        acc += ws[rq, a]
        accd += ws[rqd, a]
        ws[R_PHI, a], ws[R_PHID, a] = acc, accd
    for a in range(n - 1, -1, -1):
        tail += k[a]
        ws[R_MU, a] = tail
    for a in range(n):
        z = zero
        for b in range(n):
            w = k[n + a] * k[n + b] * ws[R_MU, max(a, b)]
            ws[RW + a, b] = w * np.cos(ws[R_PHI, a] - ws[R_PHI, b])
            z += w * np.sin(ws[R_PHI, a] - ws[R_PHI, b]) * (ws[R_PHID, b] * ws[R_PHID, b])
        ws[R_ZC, a] = z
        ws[R_SEG, a] = g0 * ws[R_MU, a] * k[n + a] * np.cos(ws[R_PHI, a])
    for i in range(n):
        c = zero
        for a in range(i, n):
            c += ws[R_ZC, a] + ws[R_SEG, a]
        ws[R_H, i] = c
        for j in range(n):
            sm = zero
            for a in range(i, n):
                for b in range(j, n):
                    sm += ws[RW + a, b]
            ws[R_M + i, j] = sm + (k[2 * n + i] if i == j else zero)


@njit(**_JIT)
def solve_small(A, b, x, n):
    """``x = A⁻¹ b`` by Gaussian elimination with partial pivoting (``A``, ``b`` overwritten)."""
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[piv, c]):
                piv = r
        if piv != c:
            for j in range(n):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
            b[c], b[piv] = b[piv], b[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for j in range(c, n):
                A[r, j] = A[r, j] - f * A[c, j]
            b[r] = b[r] - f * b[c]
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for j in range(r + 1, n):
            acc = acc - A[r, j] * x[j]
        x[r] = acc / A[r, r]


@njit(**_INLINE)
def dynamics(kind, k, paper, dist, dK, dkt, n, ws, rq, rqd, st, rout, dv):
    """``q̈ = M⁻¹(u + d − c − g)`` (eq. 1) for ``q = ws[rq]``, ``q̇ = ws[rqd]``, ``u = ws[R_U]``,
    into ``ws[rout]``. ``d = K sin(q̇) + k_t sin t`` when ``dist`` (``FrictionDisturbance``;
    ``st = sin t``)."""
    plant_terms(kind, k, paper, n, ws, rq, rqd, dv)
    if dist:
        for j in range(n):
            ws[R_SD, j] = np.sin(ws[rqd, j])
    for i in range(n):
        r = ws[R_U, i]
        if dist:
            f = dv[D_ZERO]
            for j in range(n):
                f += dK[i, j] * ws[R_SD, j]
            r = r + (f + st * dkt[i])
        ws[R_RHS, i] = r - ws[R_H, i]
    if n == 2:
        m00, m01, m10, m11 = ws[R_M, 0], ws[R_M, 1], ws[R_M + 1, 0], ws[R_M + 1, 1]
        det = m00 * m11 - m01 * m10
        r0, r1 = ws[R_RHS, 0], ws[R_RHS, 1]
        ws[rout, 0] = (m11 * r0 - m01 * r1) / det
        ws[rout, 1] = (m00 * r1 - m10 * r0) / det
    else:
        solve_small(ws[R_M:R_M + n], ws[R_RHS], ws[rout], n)


@njit(**_INLINE)
def plant_step(kind, k, paper, dist, dK, dkt, n, integrator, q, qd, u, sint, s, j, dt, ws, dv):
    """One step of length ``dt`` with ``u`` held (``integrators.py``), ``q``, ``q̇`` in place.
    ``sint[s, j]``: sines of the stage times (1 or 3). The stages are a loop around one
    :func:`dynamics` (one inlined copy of the plant instead of one per stage: compile time)."""
    for i in range(n):
        ws[R_Q, i], ws[R_QD, i], ws[R_U, i] = q[i], qd[i], u[i]
    rk4 = integrator == RK4
    hh = dv[D_HALF] * dt
    for st in range(4 if rk4 else 1):  # RK4: stage st reads (x, v) and writes a_{st+1}, then the next (x, v)
        rx, rv = (R_Q, R_QD) if st == 0 else (R_X, R_V2 + st - 1)
        dynamics(kind, k, paper, dist, dK, dkt, n, ws, rx, rv, sint[s, j, (st + 1) // 2], R_A1 + st, dv)
        if rk4 and st < 3:
            c = hh if st < 2 else dt
            for i in range(n):
                ws[R_V2 + st, i] = qd[i] + c * ws[R_A1 + st, i]
                ws[R_X, i] = q[i] + c * ws[rv, i]
    if not rk4:
        for i in range(n):
            if integrator == EULER:
                q[i] = q[i] + dt * qd[i]
                qd[i] = qd[i] + dt * ws[R_A1, i]
            else:
                qd[i] = qd[i] + dt * ws[R_A1, i]
                q[i] = q[i] + dt * qd[i]
        return
    w = dt / dv[D_SIX]
    two = dv[D_TWO]
    for i in range(n):
        qn = q[i] + w * (qd[i] + two * ws[R_V2, i] + two * ws[R_V3, i] + ws[R_V4, i])
        vn = qd[i] + w * (ws[R_A1, i] + two * ws[R_A2, i] + two * ws[R_A3, i] + ws[R_A4, i])
        q[i] = qn
        qd[i] = vn


# ---------------------------------------------------------------------------- rule firing
@njit(**_INLINE)
def grid_product(mu, a0, a1, L, tmin, out):
    """The rule grid of inputs ``a0 .. a1 − 1`` (the outer product of their labels ``mu[a]``,
    product or minimum) into ``out[:L**(a1 − a0)]``; returns its length. Built in place from the
    last entry back, so every entry is read before anything overwrites it."""
    for l in range(L):
        out[l] = mu[a0, l]
    P = L
    for a in range(a0 + 1, a1):
        for i in range(P - 1, -1, -1):
            xa = out[i]
            for l in range(L - 1, -1, -1):
                out[i * L + l] = min(xa, mu[a, l]) if tmin else xa * mu[a, l]
        P *= L
    return P


@njit(**_INLINE)
def firing(x, cen, slo, wid, is_sig, d, L, m, normalize, tmin, prod_sums, norm_eps, mu, g, stage, dv):
    """ĝ of eqs. (8)–(9) into ``g: (m,)``: labels (sigmoid ``1/(1+e^{−s z})`` or Gaussian
    ``e^{−(z/w)²}``, ``z = x − c``), grid rule ``j = ((l_1 L + l_2) L + …)``, product or
    minimum t-norm, then ``ĝ/Σĝ`` (zero where ``Σĝ ≤ norm_eps``).

    With the product t-norm ``Σ_j ĝ_j = Π_a Σ_l μ_al`` (product of sums): each input's
    labels are divided by their sum first and the rules come out normalised, with no
    pass over the ``m`` rules for the sum (``prod_sums``).
    """
    one = dv[D_ONE]
    total = one
    for a in range(d):
        s = dv[D_ZERO]
        for l in range(L):
            z = x[a] - cen[a, l]
            if is_sig[a, l]:
                v = one / (one + np.exp(-(slo[a, l] * z)))
            else:
                gz = z / wid[a, l]
                v = np.exp(-gz * gz)
            mu[a, l] = v
            s += v
        if prod_sums:
            total = total * s
            if s > 0:
                inv = one / s
                for l in range(L):
                    mu[a, l] = mu[a, l] * inv
    # the rule grid as the outer product of two halves' grids: an inner loop over the second
    # half's L**(d − d//2) rules, which vectorises (one pass of L over each rule did not)
    if d == 1:
        for l in range(L):
            g[l] = mu[0, l]
    else:
        head, tail = stage[0], stage[1]
        nh = grid_product(mu, 0, d // 2, L, tmin, head)
        nt = grid_product(mu, d // 2, d, L, tmin, tail)  # L**(d − d//2): a compile-time constant
        # Both lengths known at compile time, LLVM unrolls the inner loop and vectorises the outer one:
        # with shuffles on AVX2 (a step about 10 % faster there than with the run-time length, whose
        # unrolled short inner loops each had their own overlap checks; docs/performance.md), with
        # scatter stores on AVX-512 (5 % of a step slower there): on AVX-512 it comes from m at run time.
        if _AVX512:
            nt = m // nh
        if tmin:
            for i in range(nh):
                hi = head[i]
                for j in range(nt):
                    g[i * nt + j] = min(hi, tail[j])
        else:
            for i in range(nh):
                hi = head[i]
                for j in range(nt):
                    g[i * nt + j] = hi * tail[j]
    if not normalize:
        return
    if prod_sums:
        if not (total > norm_eps):
            g[:] = dv[D_ZERO]
        return
    s = dv[D_ZERO]
    for j in range(m):
        s += g[j]
    if not (s > norm_eps):
        g[:] = dv[D_ZERO]
    else:
        for j in range(m):
            g[j] = g[j] / s


# ---------------------------------------------------------------------------- passes over θ
# The law's step of θ at control step k is rank one in the rules (``a θ + b ĝ_k`` per row, see
# :func:`adaptive_law`); the dot products of step k + 1 need the stepped θ and ĝ_{k+1}. Both
# happen in one pass over θ: :func:`adaptive_law` leaves the step's coefficients in
# ``cf: (1 + n, n, 3)`` (``cf[0, i] = (a, b, ·)`` for θ_c,i; ``cf[1 + i, k] = (p, r, b)`` for
# ω_ik, see :func:`_mix`) and the next step's pass applies them with the ĝ they were made
# with (``hp``) before it reads the row (``upd``); the segment's last step is applied by one
# more pass at its end. Each entry of θ is computed as a separate update loop would.
@njit(**_INLINE)
def _scale_add(x, a, b, gj):
    """One rule's entry of a θ row after the law's step: ``a x + b ĝ_j``."""
    return x * a + b * gj


@njit(**_INLINE)
def _mix(x, y, p, r, b, gj):
    """One rule's entry of ω_ik after the symmetric step, ``y`` the same entry of ω_ki (the
    diagonal: ``y = x``): ``p x + r y + b ĝ_j``."""
    return x * p + r * y + b * gj


@njit(**_INLINE)
def theta_pass_two(thc, om, hp, g, m, upd, cf, Gc, Gw):
    """n = 2, symmetric law (25): the pending step of θ (``upd``) with the 7 products with ĝ
    (``θ_c·ĝ``, ``ω_ik·ĝ``, ``ĝ·ĝ``) in one loop; θ's squared norms are :func:`norms_two`'s,
    a second loop over the same rows (θ of one robot, 6 KiB in float32, sits in L1), which the
    caller runs whenever θ changed since they were last made. Two loops of 7 accumulators fit
    the 16 vector registers of AVX2 (in one loop of 14, LLVM kept seven of them on the stack,
    stored and reloaded every iteration). Each sum runs over the rules in order, as one loop
    would. Inlined; each call passes ``upd`` as a constant, so the loop has no branch (a branch
    in the loop cost 5 to 8 % of a float64 step). Returns ĝ·ĝ."""
    A0, b0, A1, b1 = cf[0, 0, 0], cf[0, 0, 1], cf[0, 1, 0], cf[0, 1, 1]
    P00, R00, B00 = cf[1, 0, 0], cf[1, 0, 1], cf[1, 0, 2]
    P01, R01, B01 = cf[1, 1, 0], cf[1, 1, 1], cf[1, 1, 2]
    P10, R10, B10 = cf[2, 0, 0], cf[2, 0, 1], cf[2, 0, 2]
    P11, R11, B11 = cf[2, 1, 0], cf[2, 1, 1], cf[2, 1, 2]
    z = g.dtype.type(0)
    gc0, gc1, g00, g01, g10, g11, s_gg = z, z, z, z, z, z, z
    for j in range(m):
        a0, a1, b00, b01, b10, b11 = thc[0, j], thc[1, j], om[0, 0, j], om[0, 1, j], om[1, 0, j], om[1, 1, j]
        if upd:
            hj = hp[j]
            a0, a1 = _scale_add(a0, A0, b0, hj), _scale_add(a1, A1, b1, hj)
            b00, b11 = _mix(b00, b00, P00, R00, B00, hj), _mix(b11, b11, P11, R11, B11, hj)
            b01, b10 = _mix(b01, b10, P01, R01, B01, hj), _mix(b10, b01, P10, R10, B10, hj)
            thc[0, j], thc[1, j], om[0, 0, j], om[0, 1, j], om[1, 0, j], om[1, 1, j] = a0, a1, b00, b01, b10, b11
        gj = g[j]
        gc0 += a0 * gj
        gc1 += a1 * gj
        g00 += b00 * gj
        g01 += b01 * gj
        g10 += b10 * gj
        g11 += b11 * gj
        s_gg += gj * gj
    Gc[0], Gc[1] = gc0, gc1
    Gw[0, 0], Gw[0, 1], Gw[1, 0], Gw[1, 1] = g00, g01, g10, g11
    return s_gg


@njit(**_INLINE)
def norms_two(thc, om, m, Sc, Sw, X):
    """n = 2: ``|θ_c,i|²``, ``|ω_ik|²`` and ``X = ω_12·ω_21`` (symmetric in ``X``'s corners, its
    diagonal ``|ω_ii|²``), 7 accumulators over the rules in order."""
    z = Sc.dtype.type(0)
    sc0, sc1, s00, s01, s10, s11, x01 = z, z, z, z, z, z, z
    for j in range(m):
        a0, a1, b00, b01, b10, b11 = thc[0, j], thc[1, j], om[0, 0, j], om[0, 1, j], om[1, 0, j], om[1, 1, j]
        sc0 += a0 * a0
        sc1 += a1 * a1
        s00 += b00 * b00
        s01 += b01 * b01
        s10 += b10 * b10
        s11 += b11 * b11
        x01 += b01 * b10
    Sc[0], Sc[1] = sc0, sc1
    Sw[0, 0], Sw[0, 1], Sw[1, 0], Sw[1, 1] = s00, s01, s10, s11
    X[0, 0], X[1, 1], X[0, 1], X[1, 0] = s00, s11, x01, x01


@njit(**_JIT)
def _pass_row(row, a, bb, hp, g, m, upd):
    """One row: its pending step ``a x + b ĝ_prev`` (``upd``), then ``(row·ĝ, |row|²)``."""
    if not upd:
        return _dot_sq(row, g, m)
    z = g.dtype.type(0)
    dg, sq = z, z
    for j in range(m):
        v = _scale_add(row[j], a, bb, hp[j])
        row[j] = v
        dg += v * g[j]
        sq += v * v
    return dg, sq


@njit(**_JIT)
def _pass_diag(row, p, r, bb, hp, g, m, upd):
    """ω_ii: its pending symmetric step (:func:`_mix` with ``y = x``), then ``(row·ĝ, |row|²)``."""
    if not upd:
        return _dot_sq(row, g, m)
    z = g.dtype.type(0)
    dg, sq = z, z
    for j in range(m):
        v = row[j]
        v = _mix(v, v, p, r, bb, hp[j])
        row[j] = v
        dg += v * g[j]
        sq += v * v
    return dg, sq


@njit(**_JIT)
def _pass_pair(x, y, cx, cy, hp, g, m, upd):
    """ω_ik and ω_ki (i < k): their pending symmetric step, each reading the other's old
    value (coefficients ``cx``, ``cy: (3,)``), then ``(x·ĝ, |x|², y·ĝ, |y|², x·y)``."""
    px, rx, bx, py, ry, by = cx[0], cx[1], cx[2], cy[0], cy[1], cy[2]
    z = g.dtype.type(0)
    dx, sx, dy, sy, xy = z, z, z, z, z
    if not upd:
        dx, sx = _dot_sq(x, g, m)
        dy, sy = _dot_sq(y, g, m)
        return dx, sx, dy, sy, _dot(x, y, m)
    for j in range(m):
        u, v = x[j], y[j]
        hj = hp[j]
        u, v = _mix(u, v, px, rx, bx, hj), _mix(v, u, py, ry, by, hj)
        x[j], y[j] = u, v
        gj = g[j]
        dx += u * gj
        sx += u * u
        dy += v * gj
        sy += v * v
        xy += u * v
    return dx, sx, dy, sy, xy


@njit(**_JIT)
def _dot_sq(row, g, m):
    """``(row·ĝ, |row|²)`` in one pass."""
    z = g.dtype.type(0)
    dg, sq = z, z
    for j in range(m):
        v = row[j]
        dg += v * g[j]
        sq += v * v
    return dg, sq


@njit(**_JIT)
def _dot(a, b, m):
    z = a.dtype.type(0)
    for j in range(m):
        z += a[j] * b[j]
    return z


@njit(**_JIT)
def theta_pass(thc, om, hp, g, n, m, sym, upd, cf, Gc, Gw, Sc, Sw, X):
    """Any n, either law: each row of θ read once, for its pending step (``upd``) and its
    two dot products (``·ĝ``, ``|·|²``); with the symmetric law (25) the ω pairs are read
    together, which also gives the cross products ``X[i, k] = ω_ik·ω_ki`` (``X`` is only
    filled, and only read, for that law). Returns ĝ·ĝ."""
    for i in range(n):
        Gc[i], Sc[i] = _pass_row(thc[i], cf[0, i, 0], cf[0, i, 1], hp, g, m, upd)
    for i in range(n):
        if not sym:
            for kk in range(n):
                Gw[i, kk], Sw[i, kk] = _pass_row(om[i, kk], cf[1 + i, kk, 0], cf[1 + i, kk, 2], hp, g, m, upd)
            continue
        Gw[i, i], Sw[i, i] = _pass_diag(om[i, i], cf[1 + i, i, 0], cf[1 + i, i, 1], cf[1 + i, i, 2], hp, g, m, upd)
        X[i, i] = Sw[i, i]
        for kk in range(i + 1, n):
            Gw[i, kk], Sw[i, kk], Gw[kk, i], Sw[kk, i], X[i, kk] = _pass_pair(
                om[i, kk], om[kk, i], cf[1 + i, kk], cf[1 + kk, i], hp, g, m, upd)
            X[kk, i] = X[i, kk]
    return _dot(g, g, m)


@njit(**_INLINE)
def dots_fixed(thc, om, g, n, m, Gc, Gw):
    """No adaptation: only the products with ĝ, ``θ_c·ĝ`` and ``ω_ik·ĝ`` (for n = 2 in one pass
    with 6 accumulators)."""
    if n == 2:
        z = g.dtype.type(0)
        gc0, gc1, g00, g01, g10, g11 = z, z, z, z, z, z
        for j in range(m):
            gj = g[j]
            gc0 += thc[0, j] * gj
            gc1 += thc[1, j] * gj
            g00 += om[0, 0, j] * gj
            g01 += om[0, 1, j] * gj
            g10 += om[1, 0, j] * gj
            g11 += om[1, 1, j] * gj
        Gc[0], Gc[1] = gc0, gc1
        Gw[0, 0], Gw[0, 1], Gw[1, 0], Gw[1, 1] = g00, g01, g10, g11
        return
    for i in range(n):
        Gc[i] = _dot(thc[i], g, m)
        for kk in range(n):
            Gw[i, kk] = _dot(om[i, kk], g, m)


# ---------------------------------------------------------------------------- adaptive controller
@njit(**_JIT)
def recip_cond(D, n, tiny, A):
    """``σ_min/σ_max`` of ``D: (n, n)`` (``functional.solve_gain``'s test) by one-sided Jacobi
    rotations of its columns (accurate for small singular values)."""
    eps = np.finfo(D.dtype).eps
    for i in range(n):
        for j in range(n):
            A[i, j] = D[i, j]
    for _ in range(60):
        rotated = False
        for i in range(n - 1):
            for j in range(i + 1, n):
                al = be = ga = D.dtype.type(0)
                for r in range(n):
                    al += A[r, i] * A[r, i]
                    be += A[r, j] * A[r, j]
                    ga += A[r, i] * A[r, j]
                if not (abs(ga) > eps * np.sqrt(al) * np.sqrt(be)):  # no overflow of al·be
                    continue
                rotated = True
                zeta = (be - al) / (ga + ga)
                one = D.dtype.type(1)
                t = (one if zeta >= 0 else -one) / (abs(zeta) + np.sqrt(one + zeta * zeta))
                c = one / np.sqrt(one + t * t)
                sn = c * t
                for r in range(n):
                    ai, aj = A[r, i], A[r, j]
                    A[r, i] = c * ai - sn * aj
                    A[r, j] = sn * ai + c * aj
        if not rotated:
            break
    smin = smax = D.dtype.type(0)
    for j in range(n):
        n2 = D.dtype.type(0)
        for r in range(n):
            n2 += A[r, j] * A[r, j]
        sv = np.sqrt(n2)
        if j == 0:
            smin = smax = sv
        else:
            smin = min(smin, sv)
            smax = max(smax, sv)
    return smin / clamp_lo(smax, tiny)


@njit(**_INLINE)
def gain_solve(D, r, u, n, rcond, tiny, A, dv):
    """``u = D⁻¹ r`` (eq. 12), NaN where D is singular: not finite or ``σ_min/σ_max < rcond``
    (``functional.solve_gain`` with ``on_singular="nan"``). ``D``, ``r`` are overwritten."""
    fin = True
    for i in range(n):
        for kk in range(n):
            fin = fin and np.isfinite(D[i, kk])
    if n == 2:
        Da, Db, Dc, Dd = D[0, 0], D[0, 1], D[1, 0], D[1, 1]
        fro2 = Da * Da + Db * Db + Dc * Dc + Dd * Dd
        det = Da * Dd - Db * Dc
        adet = abs(det)
        disc = fro2 * fro2 - dv[D_TWO] * dv[D_TWO] * adet * adet
        smax2 = dv[D_HALF] * (fro2 + np.sqrt(clamp_lo(disc, dv[D_ZERO])))
        bad = not fin or not (adet / clamp_lo(smax2, tiny) >= rcond)
        u[0] = dv[D_NAN] if bad else (Dd * r[0] - Db * r[1]) / det
        u[1] = dv[D_NAN] if bad else (Da * r[1] - Dc * r[0]) / det
        return
    bad = not fin or not (recip_cond(D, n, tiny, A) >= rcond)
    if bad:
        u[:] = dv[D_NAN]
    else:
        solve_small(D, r, u, n)


@njit(**_INLINE)
def _law_theta_c(n, iv, dv, P1, ri, u, e, Gc, Gw, Sc, Sw, Aa, gg, ff, wk, wm):
    """The law's rates (21) with the dead-zone and the projection (22)–(23), per joint, and the
    step's coefficients of θ_c and α with the squared norm of their part after it (``wk``,
    ``wm``; see :func:`adaptive_law`). Returns ``(Σ s_i², inside the dead-zone)``."""
    zero, one, two = dv[D_ZERO], dv[D_ONE], dv[D_TWO]
    cp, tiny, radius, eps_star = dv[D_CP], dv[D_TINY], dv[D_RADIUS], dv[D_EPS_STAR]
    alpha_live = iv[I_ALPHA_LIVE]
    K = 2 + n
    ss = zero
    for i in range(n):
        wk[W_S, i] = P1[i, 0] * e[i, 0] + P1[i, 1] * e[i, 1]  # s_i = bᵀ P_i e_i
        ss += wk[W_S, i] * wk[W_S, i]
    inside = ss <= dv[D_D0_SQ]  # dead-zone
    gate = zero if inside else one
    for i in range(n):
        for kk in range(K):
            wm[M_C, i, kk] = (ri[i, kk] * wk[W_S, i]) * gate  # θ̇_iK = c_iK w_K   (21)
    for i in range(n):
        in_w, sw = zero, zero
        for kk in range(n):
            wm[M_CU, i, kk] = wm[M_C, i, 2 + kk] * u[kk]
            in_w += wm[M_CU, i, kk] * Gw[i, kk]
            sw += Sw[i, kk]
        inner = -wm[M_C, i, 0] * Gc[i] + in_w  # θ_iᵀ θ̇_i before projection
        if alpha_live:
            inner = inner + wm[M_C, i, 1] * Aa[i]
        wk[W_SQ, i] = Sc[i] + sw
        wk[W_NORM, i] = np.sqrt(wk[W_SQ, i])
        dist = clamp_lo(wk[W_NORM, i] - radius, zero)
        wk[W_D_M, i] = clamp_hi(dist / eps_star, one) if inner > 0 else zero  # (22)-(23)
        wk[W_COEF, i] = wk[W_D_M, i] * inner / clamp_lo(wk[W_SQ, i], tiny)
        wk[W_A, i] = one - cp * wk[W_COEF, i]
        wk[W_BC, i] = -cp * wm[M_C, i, 0]
        wk[W_BA, i] = cp * wm[M_C, i, 1] if alpha_live else zero
        # |θ_c + α part|² after the step; Sc holds |θ_c|² + |α|² (the α cross terms below)
        a_i, bc_i, ba_i = wk[W_A, i], wk[W_BC, i], wk[W_BA, i]
        wk[W_NSQ, i] = a_i * a_i * Sc[i] + two * a_i * bc_i * Gc[i] + bc_i * bc_i * gg
        if alpha_live:
            wk[W_NSQ, i] = wk[W_NSQ, i] + two * a_i * ba_i * Aa[i] + ba_i * ba_i * ff
    return ss, inside


@njit(**_INLINE)
def _law_omega(n, sym, dv, Gw, Sw, X, gg, wk, wm):
    """The step's coefficients of ω (``wm[M_P]``, ``wm[M_R]``, ``wm[M_BW]``; the symmetric law (25)
    averages ω̇_ik and ω̇_ki) and the squared norm of each joint's ω after it (``wk[W_SQ_W]``)."""
    zero, one, half, two, cp = dv[D_ZERO], dv[D_ONE], dv[D_HALF], dv[D_TWO], dv[D_CP]
    for i in range(n):
        wk[W_SQ_W, i] = zero
    for i in range(n):
        for kk in range(n):
            if sym:  # (25): ω̇_ik ← ½(ω̇_ik + ω̇_ki)
                wm[M_P, i, kk] = one - half * cp * wk[W_COEF, i]
                wm[M_R, i, kk] = -half * cp * wk[W_COEF, kk]
                wm[M_BW, i, kk] = half * cp * (wm[M_CU, i, kk] + wm[M_CU, kk, i])
                p_, r_, b_ = wm[M_P, i, kk], wm[M_R, i, kk], wm[M_BW, i, kk]
                nw = (p_ * p_ * Sw[i, kk] + r_ * r_ * Sw[kk, i] + b_ * b_ * gg + two * p_ * r_ * X[i, kk]
                      + two * p_ * b_ * Gw[i, kk] + two * r_ * b_ * Gw[kk, i])
            else:
                wm[M_P, i, kk] = wk[W_A, i]
                wm[M_R, i, kk] = zero
                wm[M_BW, i, kk] = cp * wm[M_CU, i, kk]
                p_, b_ = wm[M_P, i, kk], wm[M_BW, i, kk]
                nw = p_ * p_ * Sw[i, kk] + two * p_ * b_ * Gw[i, kk] + b_ * b_ * gg
            wk[W_SQ_W, i] += nw


@njit(**_INLINE)
def _law_rescale(n, dv, active, wk):
    """The discrete projection rescale of each joint (``wk[W_SCALE]``). Returns ``(keep, smin)``:
    whether the step is kept (``active`` and finite) and the smallest rescale (NaN propagates,
    as torch's ``amin``)."""
    zero, one, tiny, cap0 = dv[D_ZERO], dv[D_ONE], dv[D_TINY], dv[D_CAP]
    keep = active
    smin = one
    for i in range(n):
        ns = clamp_lo(wk[W_NSQ, i] + wk[W_SQ_W, i], zero)
        if not np.isfinite(ns):
            keep = False
        nn = np.sqrt(ns)
        cap = clamp_lo(wk[W_NORM, i], cap0)
        wk[W_SCALE, i] = cap / clamp_lo(nn, tiny) if nn > cap else one  # discrete projection rescale
        sc = wk[W_SCALE, i]
        smin = sc if (i == 0 or sc < smin or sc != sc) else smin  # torch's amin: NaN propagates
    return keep, smin


@njit(**_INLINE)
def _law_commit(n, m, sym, alpha_live, keep, smin, al, ft, wk, wm, cf):
    """A kept step: θ_c and ω's coefficients into ``cf`` (applied by the next pass over θ,
    :func:`theta_pass`), α updated in place."""
    if keep:
        for i in range(n):
            cf[0, i, 0], cf[0, i, 1] = wk[W_SCALE, i] * wk[W_A, i], wk[W_SCALE, i] * wk[W_BC, i]
            si = smin if sym else wk[W_SCALE, i]
            for kk in range(n):
                cf[1 + i, kk, 0], cf[1 + i, kk, 1] = si * wm[M_P, i, kk], si * wm[M_R, i, kk]
                cf[1 + i, kk, 2] = si * wm[M_BW, i, kk]
    if keep and alpha_live:
        for i in range(n):
            Ai, ab = wk[W_SCALE, i] * wk[W_A, i], wk[W_SCALE, i] * wk[W_BA, i]
            for j in range(m):
                al[i, j] = _scale_add(al[i, j], Ai, ab, ft[j])


@njit(**_INLINE)
def adaptive_law(n, m, iv, dv, P1, ri, al, u, ft, e, Gc, Gw, Sc, Sw, X, Aa, gg, ff, active, diag, wk, wm, cf):
    """One discrete step of the law (21)–(25) with the discrete projection rescale, in closed
    form over the dot products (``θ̇_i = R_i⁻¹ w s_i − coef_i θ_i`` is rank-one in the rules).
    When ``active``, outside the dead-zone and the stepped θ is finite, α is updated in place and
    the step of θ_c and ω is left in ``cf`` for the next pass over θ (:func:`theta_pass`); returns
    whether it was.
    ``diag``: in_dead_zone, projecting, |s|, max_i |θ_i|; ``wk: (WORK_ROWS, n)``,
    ``wm: (5, n, 2 + n)`` work rows (``wk[W_D_M]``, ``wk[W_SCALE]`` and ``wk[W_THETA]`` hold
    each joint's ``d_M``, rescale factor and ``|θ_i|`` afterwards)."""
    zero, one = dv[D_ZERO], dv[D_ONE]
    sym = iv[I_SYMMETRIC]
    ss, inside = _law_theta_c(n, iv, dv, P1, ri, u, e, Gc, Gw, Sc, Sw, Aa, gg, ff, wk, wm)
    _law_omega(n, sym, dv, Gw, Sw, X, gg, wk, wm)
    keep, smin = _law_rescale(n, dv, active, wk)
    # Inside the dead-zone the step is the identity (θ̇ = 0: a = 1, b = 0, no projection, a
    # rescale of 1): it is not applied, so the next pass over θ only reads. (Applied, it would
    # write every entry back unchanged, but for an ω entry of −0.0, which it turned into +0.0.)
    keep = keep and not inside
    _law_commit(n, m, sym, iv[I_ALPHA_LIVE], keep, smin, al, ft, wk, wm, cf)
    tmax = zero
    proj = False
    for i in range(n):
        sw_i = smin if sym else wk[W_SCALE, i]
        v = wk[W_SCALE, i] * wk[W_SCALE, i] * wk[W_NSQ, i] + sw_i * sw_i * wk[W_SQ_W, i]
        t = np.sqrt(clamp_lo(v, zero)) if keep else wk[W_NORM, i]
        wk[W_THETA, i] = t
        tmax = t if i == 0 else (t if (t > tmax or t != t) else tmax)
        proj = proj or wk[W_D_M, i] > 0
    diag[0] = one if inside else zero
    diag[1] = one if proj else zero
    diag[2] = np.sqrt(ss)
    diag[3] = tmax
    return keep


# ---------------------------------------------------------------------------- baselines
@njit(**_JIT)
def slotine_regressor(q, qd, qr_dot, qr_ddot, paper, Y, dv):
    """``Y (2, 6)`` with ``Y a = M q̈_r + C q̇_r + g`` (``baselines.two_link_regressor``)."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    c12 = np.cos(q[0] + q[1])
    gam = c2 if paper else np.cos(q[0])
    v1, v2, r1, r2 = qr_ddot[0], qr_ddot[1], qr_dot[0], qr_dot[1]
    zero = dv[D_ZERO]
    Y[0, 0], Y[0, 1], Y[0, 2], Y[0, 3], Y[0, 4], Y[0, 5] = (
        v1, c2 * (dv[D_TWO] * v1 + v2) - s2 * (qd[1] * r1 + (qd[0] + qd[1]) * r2), v2, zero, gam, c12)
    Y[1, 0], Y[1, 1], Y[1, 2], Y[1, 3], Y[1, 4], Y[1, 5] = zero, c2 * v1 + s2 * qd[0] * r1, v1, v2, zero, c12


# ---------------------------------------------------------------------------- per-period step statistics
#: Rows of the statistics arrays (``neurofuzzy.sim.period_stats``): ``sf: (B, 5, P, n)`` float64,
#: ``si: (B, 3, P, n)`` and ``sc: (B, 3, P)`` int64.
SF_E_SQ, SF_E_MAX, SF_U_SQ, SF_U_PEAK, SF_THETA = range(5)
SI_SATURATED, SI_PROJECTING, SI_RESCALED = range(3)
SC_STEPS, SC_LAW, SC_DEAD_ZONE = range(3)


@njit(**_EXACT)  # no fast-math in either dtype: float64 sums as torch's
def add_step_stats(sf, si, sc, b, p, n, q, rf, u, sat, law, inside, wk):
    """Add one counted control step of robot ``b`` to period column ``p``: ``e = q − q_d``,
    the applied ``u``, ``sat[i]`` (1 where joint i's torque was clipped) and, when ``law``
    ran, the dead-zone test ``inside`` and the law's per-joint ``d_M``, rescale and ``|θ_i|``
    from ``wk``."""
    sc[b, SC_STEPS, p] += 1
    for i in range(n):
        e = np.float64(q[i] - rf[0, i])
        ua = np.float64(u[i])
        sf[b, SF_E_SQ, p, i] += e * e
        sf[b, SF_U_SQ, p, i] += ua * ua
        if abs(e) > sf[b, SF_E_MAX, p, i]:
            sf[b, SF_E_MAX, p, i] = abs(e)
        if abs(ua) > sf[b, SF_U_PEAK, p, i]:
            sf[b, SF_U_PEAK, p, i] = abs(ua)
        si[b, SI_SATURATED, p, i] += sat[i]
    if law:
        sc[b, SC_LAW, p] += 1
        if inside:
            sc[b, SC_DEAD_ZONE, p] += 1
        for i in range(n):
            if wk[W_D_M, i] > 0:
                si[b, SI_PROJECTING, p, i] += 1
            if wk[W_SCALE, i] < 1:
                si[b, SI_RESCALED, p, i] += 1
            th = np.float64(wk[W_THETA, i])
            if th > sf[b, SF_THETA, p, i]:
                sf[b, SF_THETA, p, i] = th


# ---------------------------------------------------------------------------- the address table
#: The arrays of ``run_packed`` (``ControlStep``'s entry), each given by one row of its address
#: table ``tab: (len(PACK), 5)`` int64: the address of its first element, then its shape (C order).
#: ``(name, ndim, dtype)``, dtype ``"f"`` the working one, ``"d"`` float64, ``"i"`` int64, ``"u"``
#: uint8. ``numba_engine.KernelCall.packed`` writes the table; the arrays it names must outlive
#: every call.
PACK = (("iv", 1, "i"), ("xs", 1, "f"), ("cen", 3, "f"), ("slo", 3, "f"), ("wid", 3, "f"), ("gains", 3, "f"),
        ("bias", 3, "f"), ("P1", 3, "f"), ("ri", 3, "f"), ("kgain", 3, "f"), ("model", 2, "f"), ("plant", 2, "f"),
        ("dK", 2, "f"), ("dkt", 1, "f"), ("q", 2, "f"), ("qd", 2, "f"), ("ref", 3, "f"), ("sint", 3, "f"),
        ("rec", 4, "f"), ("diag", 3, "f"), ("w", 1, "f"), ("reason", 1, "i"), ("step_of", 1, "i"), ("wi", 1, "i"),
        ("pidx", 1, "i"), ("sf", 4, "d"), ("si", 4, "i"), ("sc", 3, "i"), ("frozen", 1, "u"), ("is_sig", 2, "u"),
        ("mkeys", 1, "i"), ("msig", 2, "d"), ("dline", 4, "f"), ("umax", 2, "f"), ("thc", 3, "f"), ("al", 3, "f"),
        ("om", 4, "f"), ("integ", 2, "f"), ("a_hat", 2, "f"))
(S_IV, S_XS, S_CEN, S_SLO, S_WID, S_GAINS, S_BIAS, S_P1, S_RI, S_KGAIN, S_MODEL, S_PLANT, S_DK, S_DKT, S_Q, S_QD,
 S_REF, S_SINT, S_REC, S_DIAG, S_W, S_REASON, S_STEP_OF, S_WI, S_PIDX, S_SF, S_SI, S_SC, S_FROZEN, S_IS_SIG,
 S_MKEYS, S_MSIG, S_DLINE, S_UMAX, S_THC, S_AL, S_OM, S_INTEG, S_A_HAT) = range(len(PACK))


@intrinsic
def _pointer(typingctx, addr, like):
    """The int64 ``addr`` as a pointer to elements of ``like``'s dtype (``like``: an array, or a
    NumPy scalar type such as ``np.uint8``)."""
    dtype = like.dtype if isinstance(like, types.Array) else like.instance_type
    sig = types.CPointer(dtype)(addr, like)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

    return sig, codegen


@intrinsic
def _block(typingctx, w, o, shape):
    """``w[o : o + prod(shape)]`` of the 1-D C-contiguous ``w`` as a C-contiguous array of
    ``shape`` (a tuple of ints) that owns nothing: what ``w[o:o + r * c].reshape((r, c))`` gives,
    without the out-of-line layout check each ``reshape`` calls (:func:`_carve` makes fourteen per
    segment, and a ``ControlStep`` call is a segment of one step)."""
    ret = types.Array(w.dtype, len(shape), "C")

    def codegen(context, builder, signature, args):
        src = make_array(signature.args[0])(context, builder, args[0])
        start = context.cast(builder, args[1], signature.args[1], types.intp)
        dims = [context.cast(builder, d, t, types.intp)
                for d, t in zip(cgutils.unpack_tuple(builder, args[2]), signature.args[2])]
        step = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(ret.dtype)))
        itemsize, strides = step, []
        for d in reversed(dims):  # C order: the last dim's stride is the item size
            strides.insert(0, step)
            step = builder.mul(step, d)
        out = make_array(ret)(context, builder)
        populate_array(out, data=builder.gep(src.data, [start]), shape=dims, strides=strides, itemsize=itemsize,
                       meminfo=None)
        return out._getvalue()

    return ret(w, o, shape), codegen


# The views are made where reference counting is on (``run_packed``): ``carray`` is not
# compiled without it. They own nothing; the table's arrays do.
_VIEW = dict(_DRIVER, inline="always")


@njit(**_VIEW)
def view1(tab, k, like):
    """Row ``k`` of the address table as an array of ``like``'s dtype (``view2`` … ``view4``: of
    that many dimensions)."""
    return carray(_pointer(tab[k, 0], like), (tab[k, 1],))


@njit(**_VIEW)
def view2(tab, k, like):
    return carray(_pointer(tab[k, 0], like), (tab[k, 1], tab[k, 2]))


@njit(**_VIEW)
def view3(tab, k, like):
    return carray(_pointer(tab[k, 0], like), (tab[k, 1], tab[k, 2], tab[k, 3]))


@njit(**_VIEW)
def view4(tab, k, like):
    return carray(_pointer(tab[k, 0], like), (tab[k, 1], tab[k, 2], tab[k, 3], tab[k, 4]))


# ---------------------------------------------------------------------------- one robot, one segment
# :func:`robot_segment`'s arguments come in groups (tuples of arrays, unpacked where they are
# used; a tuple costs nothing once compiled):
#
# - ``state = (q (B, n), qd (B, n), frozen (B,) uint8, reason (B,) int64, step_of (B,) int64)``;
# - ``tables = (ref (S, 3, n), sint (S, nsub, stages), rec (B, 7, T, n), diag_rec (B, 4, T | 1))``;
# - ``plantc = (plant (1 | B, W), dK (n, n), dkt (n,))``: the plant's constants and its friction;
# - ``ctl = (xs, cen, slo, wid, is_sig, gains, bias, P1, ri, thc, al, om, kgain, integ, model, a_hat)``:
#   the controller's arrays (``numba_engine.KernelCall``; those of the other kinds are placeholders);
# - ``stats = (pidx (S,), sf, si, sc)`` and ``loop = (mkeys, msig, dline, umax)``: the loop's extras;
# - ``work = (w (work_len,), wi (n,) int64)``: the driver's work buffers.
#
# The loop's optional parts, switched at run time (one compiled variant serves runs with and
# without them; a loop-invariant test per step, no measurable cost): with ``iv[I_STATS]`` the
# per-period statistics of every step into ``sf, si, sc`` (:func:`add_step_stats`; ``pidx[s]`` is
# the period column of step ``s``); with ``iv[I_MEAS]`` the controller sees the measured state
# (:func:`neurofuzzy.sim.engines.noise.measure_robot`: keys ``mkeys (B,)``, settings ``msig (3, n)``,
# delay line ``dline (B, max(delay, 1), 2, n)``), the plant, the record and the statistics the
# true one; with ``iv[I_SAT]`` the torque is clipped to ``± umax[b]`` (``(1 | B, n)``) before the
# law and the plant see it.
@njit(**_JIT)
def work_len(n, m, L, kind, alpha_live):
    """Length of :func:`robot_segment`'s work buffer ``w`` (the sum of the arrays it carves)."""
    mg = m if kind == ADAPTIVE else 1
    mf = m if kind == ADAPTIVE and alpha_live else 1
    ms = m // L if kind == ADAPTIVE and m >= L else 1
    d = 2 * n
    return (5 * n + d + 6 * n + 4 + 2 * mg + mf + (PLANT_ROWS + 2 * n) * n + WORK_ROWS * n + 5 * n * (2 + n) + 2 * ms
            + d * L + 2 * n + 5 * n * n + 3 * n * (1 + n) + 12 + 2 * n + N_DBLS)


@njit(**_INLINE)
def _carve(w, n, m, L, kind, alpha_live):
    """The work arrays, views of ``w`` in the order of :func:`work_len`: ``(vec, small, ws, mats, rules)``
    with ``vec = (q, qd, u, q1, qd1)`` (n each), ``small = (x, rv, vv, sl, Gc, Sc, Aa, diag)``,
    the plant's rows ``ws``, ``mats = (wk, wm, mu, e, Gw, Sw, X, D, A, cf, Y, ym, dvr)`` and,
    last, the rule-sized ``rules = (g, hp, ft, stage)``: every array before them sits at an
    offset known at compile time."""
    d = 2 * n
    mg = m if kind == ADAPTIVE else 1
    mf = m if kind == ADAPTIVE and alpha_live else 1
    ms = m // L if kind == ADAPTIVE and m >= L else 1
    o = 0
    vec = (w[o:o + n], w[o + n:o + 2 * n], w[o + 2 * n:o + 3 * n], w[o + 3 * n:o + 4 * n], w[o + 4 * n:o + 5 * n])
    o += 5 * n
    small = (w[o:o + d], w[o + d:o + d + n], w[o + d + n:o + d + 2 * n], w[o + d + 2 * n:o + d + 3 * n],
             w[o + d + 3 * n:o + d + 4 * n], w[o + d + 4 * n:o + d + 5 * n], w[o + d + 5 * n:o + d + 6 * n],
             w[o + d + 6 * n:o + d + 6 * n + 4])
    o += d + 6 * n + 4
    ws = _block(w, o, (PLANT_ROWS + 2 * n, n))
    o += (PLANT_ROWS + 2 * n) * n
    wk = _block(w, o, (WORK_ROWS, n))
    o += WORK_ROWS * n
    wm = _block(w, o, (5, n, 2 + n))
    o += 5 * n * (2 + n)
    mu = _block(w, o, (d, L))
    o += d * L
    e = _block(w, o, (n, 2))
    o += 2 * n
    Gw, Sw, X, D, A = (_block(w, o, (n, n)), _block(w, o + n * n, (n, n)),
                       _block(w, o + 2 * n * n, (n, n)), _block(w, o + 3 * n * n, (n, n)),
                       _block(w, o + 4 * n * n, (n, n)))
    o += 5 * n * n
    cf = _block(w, o, (1 + n, n, 3))  # the law's pending step of θ (theta_pass)
    o += 3 * n * (1 + n)
    Y = _block(w, o, (2, 6))
    o += 12
    ym = _block(w, o, (2, n))  # the measured state
    o += 2 * n
    dvr = w[o:o + N_DBLS]  # this robot's copy of ``dv`` where a row has scalars of its own
    o += N_DBLS
    rules = (w[o:o + mg], w[o + mg:o + 2 * mg], w[o + 2 * mg:o + 2 * mg + mf],  # ĝ now, ĝ of the pending step, f̃
             _block(w, o + 2 * mg + mf, (2, ms)))
    return vec, small, ws, (wk, wm, mu, e, Gw, Sw, X, D, A, cf, Y, ym, dvr), rules


@njit(**_INLINE)
def _row_scalars(kind, cb, dv, dvr, kgain):
    """``dv``, or this controller row's copy of it with its own scalars: d0² (adaptive) or
    (Λ, K_D) (Slotine–Li; its diagonal Γ is read from ``kgain[cb, 2, :]`` by ``_baseline_update``),
    from ``kgain[cb, :, 0]``."""
    if kind != ADAPTIVE and kind != SLOTINE_LI:
        return dv
    for j in range(N_DBLS):
        dvr[j] = dv[j]
    if kind == ADAPTIVE:
        dvr[D_D0_SQ] = kgain[cb, 0, 0]
    else:
        dvr[D_LAM], dvr[D_KD] = kgain[cb, 0, 0], kgain[cb, 1, 0]
    return dvr


@njit(**_INLINE)
def _fuzzy_torque(n, m, L, iv, dv, qc, qdc, rf, lab, cons, th, small, mats, rules, adapt, sym, pend, norms,
                  alpha_live):
    """Layers 1–4 (eqs. 8–12) of the adaptive controller: ĝ, the dot products (with the
    law's pending step of θ when ``pend``), ``u = D⁻¹(F + h)`` into ``small``'s ``u``. ``norms``:
    θ's squared norms are made afresh (n = 2, symmetric law: else they are kept from the last
    step, θ being unchanged since; the other laws make them every step).
    ``lab = (cen, slo, wid, is_sig)`` this robot's labels, ``cons = (xs, gains, bias, u)``,
    ``th = (thc, al, om)``. Returns ``(ĝ·ĝ, |f̃|²)`` for the law."""
    d, zero = 2 * n, dv[D_ZERO]
    cen, slo, wid, is_sig = lab
    xs, gains, bias, u = cons
    thc, al, om = th
    x, rv, vv, sl, Gc, Sc, Aa, diag = small
    wk, wm, mu, e, Gw, Sw, X, D, A, cf, Y, ym, dvr = mats
    g, hp, ft, stage = rules
    gg = ff = zero
    for i in range(n):
        x[i] = qc[i] * xs[i]
        x[n + i] = qdc[i] * xs[n + i]
    firing(x, cen, slo, wid, is_sig, d, L, m, iv[I_NORMALIZE], iv[I_TNORM_MIN], iv[I_PROD_SUMS],
           dv[D_NORM_EPS], mu, g, stage, dv)
    if not adapt:
        dots_fixed(thc, om, g, n, m, Gc, Gw)
    elif n == 2 and sym:  # upd a constant in each call, so each inlined loop has no branch
        if pend:
            gg = theta_pass_two(thc, om, hp, g, m, True, cf, Gc, Gw)
        else:
            gg = theta_pass_two(thc, om, hp, g, m, False, cf, Gc, Gw)
        if pend or norms or alpha_live:  # θ stepped, or not yet measured; α's part is added to Sc below
            norms_two(thc, om, m, Sc, Sw, X)
    else:
        gg = theta_pass(thc, om, hp, g, n, m, sym, pend, cf, Gc, Gw, Sc, Sw, X)
    if alpha_live:  # f̃ = √(ĝ(1 − ĝ)) into ft, for the law too
        for j in range(m):
            ft[j] = np.sqrt(clamp_lo(g[j] * (dv[D_ONE] - g[j]), zero))
            ff += ft[j] * ft[j]
        for i in range(n):
            Aa[i] = _dot(al[i], ft, m)
            if adapt:
                Sa = zero
                for j in range(m):
                    Sa += al[i, j] * al[i, j]
                Sc[i] += Sa  # |θ_c|² + |α|²: the law only needs their sum
    for i in range(n):
        e[i, 0] = qc[i] - rf[0, i]
        e[i, 1] = qdc[i] - rf[1, i]
        h = rf[2, i] - (gains[i, 0] * e[i, 0] + gains[i, 1] * e[i, 1])
        rv[i] = (Gc[i] - Aa[i] if alpha_live else Gc[i]) + h
        for kk in range(n):
            D[i, kk] = Gw[i, kk] + bias[i, kk]
    gain_solve(D, rv, u, n, dv[D_RCOND], dv[D_TINY], A, dv)
    return gg, ff


@njit(**_INLINE)
def _baseline_torque(kind, n, iv, dv, cb, qc, qdc, rf, kgain, integ, mk, a_hat, ws, small, Y, u):
    """The baselines' torque into ``u``: PID (``u = −K_p e − K_v ė − K_i ∫e``), computed torque
    (``u = M̂(q) v + ĉ + ĝ``, ``v = q̈_d − k_p e − k_v ė − k_i ∫e``) or Slotine–Li
    (``q̇_r = q̇_d − Λe``, ``s = ė + Λe``, ``u = Y â − K_D s``; ``s`` left in ``small``'s ``sl``)."""
    x, rv, vv, sl = small[0], small[1], small[2], small[3]
    if kind == PID:
        for i in range(n):
            u[i] = (-kgain[cb, 0, i] * (qc[i] - rf[0, i]) - kgain[cb, 1, i] * (qdc[i] - rf[1, i])
                    - kgain[cb, 2, i] * integ[cb, i])
    elif kind == COMPUTED_TORQUE:
        for i in range(n):
            vv[i] = (rf[2, i] - kgain[cb, 0, i] * (qc[i] - rf[0, i]) - kgain[cb, 1, i] * (qdc[i] - rf[1, i])
                     - kgain[cb, 2, i] * integ[cb, i])
        for i in range(n):
            ws[R_Q, i], ws[R_QD, i] = qc[i], qdc[i]
        plant_terms(iv[I_MODEL_KIND], mk, iv[I_MODEL_PAPER], n, ws, R_Q, R_QD, dv)
        for i in range(n):
            acc_u = ws[R_H, i]
            for j in range(n):
                acc_u += ws[R_M + i, j] * vv[j]
            u[i] = acc_u
    else:  # SLOTINE_LI
        lam = dv[D_LAM]
        for i in range(2):
            ei, edi = qc[i] - rf[0, i], qdc[i] - rf[1, i]
            vv[i] = rf[1, i] - lam * ei  # q̇_r
            x[i] = rf[2, i] - lam * edi  # q̈_r
            sl[i] = edi + lam * ei
        slotine_regressor(qc, qdc, vv, x, iv[I_MODEL_PAPER], Y, dv)
        for i in range(2):
            acc_u = dv[D_ZERO]
            for j in range(6):
                acc_u += Y[i, j] * a_hat[cb, j]
            u[i] = acc_u - dv[D_KD] * sl[i]


@njit(**_INLINE)
def _guard_torque(n, fz, sat_on, umax_b, u, sat, zero):
    """A non-finite torque of a live robot is flagged (``bad_u``); a frozen or flagged robot gets
    ``u = 0``; with ``sat_on`` the torque the plant receives is clipped to ``|u_i| ≤ u_max,i``
    (``sat[i]`` = 1 where it was). Returns ``(bad_u, active)``."""
    u_fin = True
    for i in range(n):
        u_fin = u_fin and np.isfinite(u[i])
    bad_u = (not u_fin) and not fz
    active = not (fz or bad_u)
    if not active:
        u[:] = zero
    if sat_on:
        for i in range(n):
            lim = umax_b[i]
            sat[i] = 0
            if u[i] > lim:
                u[i], sat[i] = lim, 1
            elif u[i] < -lim:
                u[i], sat[i] = -lim, 1
    return bad_u, active


@njit(**_INLINE)
def _field(j, i, q, qd, rf, u):
    """Joint ``i``'s entry of field ``j`` of ``base.RECORD`` (q, q̇, q_d, q̇_d, u, e, ė)."""
    if j == 0:
        return q[i]
    if j == 1:
        return qd[i]
    if j == 4:
        return u[i]
    if j == 5:
        return q[i] - rf[0, i]
    if j == 6:
        return qd[i] - rf[1, i]
    return rf[j - 2, i]


@njit(**_INLINE)
def _record(rec, b, at, n, q, qd, rf, u, fields):
    """Sample ``at`` of robot ``b`` into the robot-major record ``(B, F, T, n)``: the fields of
    ``base.RECORD`` whose bit is set in ``fields``, in that order (``F`` of them)."""
    o = 0
    for j in range(N_FIELDS):
        if (fields >> j) & 1:
            for i in range(n):
                rec[b, o, at, i] = _field(j, i, q, qd, rf, u)
            o += 1


@njit(**_INLINE)
def _baseline_update(kind, n, cp, dv, cb, active, qc, rf, integ, a_hat, Y, sl, kgain):
    """The baselines' state over the control period: Slotine–Li ``â ← â − dt Γ Yᵀ s`` with the
    diagonal ``Γ_j = kgain[cb, 2, j]`` (kept only when finite), PID / computed torque
    ``∫e ← ∫e + dt e`` (live robots)."""
    if kind == SLOTINE_LI:
        ok = active
        for j in range(6):
            v = a_hat[cb, j] - cp * kgain[cb, 2, j] * (Y[0, j] * sl[0] + Y[1, j] * sl[1])
            vv_ok = np.isfinite(v)
            ok = ok and vv_ok
        if ok:
            for j in range(6):
                a_hat[cb, j] = a_hat[cb, j] - cp * kgain[cb, 2, j] * (Y[0, j] * sl[0] + Y[1, j] * sl[1])
    elif active:
        for i in range(n):
            integ[cb, i] = integ[cb, i] + cp * (qc[i] - rf[0, i])


@njit(**_INLINE)
def _plant_advance(pk, kplant, paper, plantc, n, how, vec, u, sint, s, ws, dv, bad_u, fz):
    """``nsub`` plant substeps of the trial state ``q1, q̇1`` with ``u`` held, then the divergence
    check: a new divergence freezes the robot (its state stays), else the state moves on.
    ``how = (integrator, dist, nsub, dt, q_limit, qd_limit)``, read once before the loop (a read
    of ``iv`` inside it is repeated every step: the stores to the work arrays may alias it).
    Returns the new divergence code (``DIV_NONE``: none)."""
    integrator, dist, nsub, dt, q_limit, qd_limit = how
    q, qd, _, q1, qd1 = vec
    dK, dkt = plantc[1], plantc[2]
    for i in range(n):
        q1[i], qd1[i] = q[i], qd[i]
    for j in range(nsub):
        plant_step(pk, kplant, paper, dist, dK, dkt, n, integrator, q1, qd1, u, sint, s, j, dt, ws, dv)
    bad_x = False
    over = False
    for i in range(n):
        bad_x = bad_x or not (np.isfinite(q1[i]) and np.isfinite(qd1[i]))
        over = over or abs(q1[i]) > q_limit or abs(qd1[i]) > qd_limit
    new = DIV_NONFINITE_STATE if bad_x else (DIV_STATE_LIMIT if over else DIV_NONE)
    if bad_u:
        new = DIV_NONFINITE_TORQUE
    if fz:
        new = DIV_NONE
    if new == DIV_NONE and not fz:
        for i in range(n):
            q[i], qd[i] = q1[i], qd1[i]
    return new


@njit(**_INLINE)
def _flush_pending(n, m, sym, pend, th, hp, mats, small):
    """The segment's last step of θ (its dot products are not needed). ``pend`` is true, and a
    run-time bool, as :func:`robot_segment`'s starting ``False`` is: numba types a call while it is
    still inferring its arguments, and a literal ``True`` or ``False`` made it compile
    :func:`theta_pass` and its row passes once more for each literal."""
    thc, om = th[0], th[2]
    Gc, Sc = small[4], small[5]
    cf, Gw, Sw, X = mats[9], mats[4], mats[5], mats[6]
    if n == 2 and sym:
        theta_pass_two(thc, om, hp, hp, m, True, cf, Gc, Gw)
    else:
        theta_pass(thc, om, hp, hp, n, m, sym, pend, cf, Gc, Gw, Sc, Sw, X)


def _robot_segment(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work):
    """Control steps ``k0 .. k0 + nsteps − 1`` of robot ``b`` (``n`` joints, ``L`` labels per input:
    compile-time constants, see :func:`segment_kernels`; the controller kind ``iv[I_KIND]`` and the
    plant kind ``iv[I_PLANT_KIND]``: run-time values; the argument groups: see above): torque,
    recording, the controller's state update (law / integral / estimates), ``nsub`` plant substeps
    with the torque held, the divergence check (a frozen robot keeps its state, gets ``u = 0`` and
    is not adapted). The law's step of θ_c and ω is applied by the next step's pass over θ and,
    for the segment's last step, at its end (see "passes over θ"): θ is up to date when it
    returns. ``nsub = 0`` (``ControlStep``): no plant. The loop's optional parts: see above.
    The stages are functions that LLVM inlines into this one (``_INLINE``: one compiled function,
    no argument marshalling; a call with forty array arguments cost ~6 % of a step)."""
    q_all, qd_all, frozen_all, reason_all, step_all = state
    ref, sint, rec, diag_rec = tables
    xs, cen, slo, wid, is_sig, gains, bias, P1, ri, thc_all, al_all, om_all, kgain, integ, model, a_hat = ctl
    (pidx, sf, si, sc), (mkeys, msig, dline, umax) = stats, loop
    w, wi = work
    m, nsteps, k0, rec_every = iv[I_M], iv[I_NSTEPS], iv[I_K0], iv[I_REC_EVERY]
    kind, pk = iv[I_KIND], iv[I_PLANT_KIND]
    adapt, sym, zero, cp, j0, delay = iv[I_ADAPT] != 0, iv[I_SYMMETRIC] != 0, dv[D_ZERO], dv[D_CP], iv[I_J0], iv[I_DELAY]
    how = (iv[I_INTEGRATOR], iv[I_DIST], iv[I_NSUB], dv[D_DT], dv[D_Q_LIMIT], dv[D_QD_LIMIT])  # the plant's
    w[:], wi[:] = zero, 0  # every robot starts from zeros
    vec, small, ws, mats, rules = _carve(w, n, m, L, kind, iv[I_ALPHA_LIVE])
    q, qd, u, sat = vec[0], vec[1], vec[2], wi[:n]
    g, hp, ft, stage = rules
    for i in range(n):
        q[i], qd[i] = q_all[b, i], qd_all[b, i]
    fz, reason, step_of = frozen_all[b] != 0, reason_all[b], step_all[b]
    cb, lb = (b if iv[I_CTRL_BATCHED] else 0), (b if iv[I_LABELS_BATCHED] else 0)  # this robot's rows
    dv = _row_scalars(kind, cb, dv, mats[12], kgain)
    kplant, paper = plantc[0][b if iv[I_PLANT_BATCHED] else 0], iv[I_PAPER]
    ab = cb if kind == ADAPTIVE else 0  # the adaptive controller's arrays are placeholders otherwise
    th = (thc_all[ab], al_all[ab], om_all[ab])
    lab, cons = (cen[lb], slo[lb], wid[lb], is_sig), (xs, gains[ab], bias[ab], u)
    stats_on, meas, sat_on, rec_diag = iv[I_STATS] != 0, iv[I_MEAS] != 0, iv[I_SAT] != 0, iv[I_REC_DIAG] != 0
    umax_b, mk = umax[b if iv[I_UMAX_BATCHED] else 0], model[b if iv[I_MODEL_BATCHED] else 0]
    alpha_live = kind == ADAPTIVE and iv[I_ALPHA_LIVE] != 0
    pend = nsteps < 0  # a step of θ_c, ω left in cf by the law (with ĝ = hp); False, not a literal (see _flush_pending)
    fresh = not pend  # θ's norms are not yet made (see norms_two)
    for s in range(nsteps):
        k = k0 + s
        rf = ref[s]  # (3, n): q_d, q̇_d, q̈_d
        live = not fz
        qc, qdc = q, qd  # the state the controller sees
        if meas:
            measure_robot(q, qd, mkeys[b], j0 + k, msig, delay, dline[b], mats[11])
            qc, qdc = mats[11][0], mats[11][1]
        gg = ff = zero
        if kind == ADAPTIVE:
            gg, ff = _fuzzy_torque(n, m, L, iv, dv, qc, qdc, rf, lab, cons, th, small, mats, (g, hp, ft, stage),
                                   adapt, sym, pend, fresh, alpha_live)
            pend = fresh = False
        else:
            _baseline_torque(kind, n, iv, dv, cb, qc, qdc, rf, kgain, integ, mk, a_hat, ws, small, mats[10], u)
        bad_u, active = _guard_torque(n, fz, sat_on, umax_b, u, sat, zero)
        rec_now, at = k % rec_every == 0, k // rec_every
        if rec_now:
            _record(rec, b, at, n, q, qd, rf, u, iv[I_REC_FIELDS])
        if adapt and kind == ADAPTIVE:
            pend = adaptive_law(n, m, iv, dv, P1[ab], ri[ab], th[1], u, ft, mats[3], small[4], mats[4], small[5],
                                mats[5], mats[6], small[6], gg, ff, active, small[7], mats[0], mats[1], mats[9])
            g, hp = hp, g
            if rec_now and rec_diag:
                for j in range(4):
                    diag_rec[b, j, at] = small[7][j]
        elif adapt:
            _baseline_update(kind, n, cp, dv, cb, active, qc, rf, integ, a_hat, mats[10], small[3], kgain)
        if stats_on and live:
            add_step_stats(sf, si, sc, b, pidx[s], n, q, rf, u, sat, adapt and kind == ADAPTIVE, small[7][0] != 0,
                           mats[0])
        new = DIV_NONFINITE_TORQUE if bad_u else DIV_NONE
        if how[2] != 0:
            new = _plant_advance(pk, kplant, paper, plantc, n, how, vec, u, sint, s, ws, dv, bad_u, fz)
        if new > 0:
            fz, reason, step_of = True, new, k
    if pend:
        _flush_pending(n, m, sym, pend, th, hp, mats, small)
    for i in range(n):
        q_all[b, i], qd_all[b, i] = q[i], qd[i]
    frozen_all[b] = 1 if fz else 0
    reason_all[b], step_all[b] = reason, step_of


def _compiled(fn, name: str, flags: dict):
    """``fn`` compiled by numba with ``flags`` under the name ``name`` (its own cache files:
    numba's cache keys hold the signature and the CPU, not the flags)."""
    f = pytypes.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    f.__qualname__, f.__doc__ = name, fn.__doc__
    return njit(**flags)(f)


#: :func:`_robot_segment` for float32 (fast-math ``_FM``) and for float64 (``_EXACT``: the same
#: bits on every CPU); :func:`segment_kernels` picks by dtype.
robot_segment = _compiled(_robot_segment, "robot_segment", _FAST)
robot_segment_exact = _compiled(_robot_segment, "robot_segment_exact", _EXACT)


@njit(**_VIEW)
def _packed_groups(tab, dv):
    """:func:`robot_segment`'s argument groups, as views of the address table's arrays."""
    state = (view2(tab, S_Q, dv), view2(tab, S_QD, dv), view1(tab, S_FROZEN, np.uint8), view1(tab, S_REASON, tab),
             view1(tab, S_STEP_OF, tab))
    tables = (view3(tab, S_REF, dv), view3(tab, S_SINT, dv), view4(tab, S_REC, dv), view3(tab, S_DIAG, dv))
    plantc = (view2(tab, S_PLANT, dv), view2(tab, S_DK, dv), view1(tab, S_DKT, dv))
    ctl = (view1(tab, S_XS, dv), view3(tab, S_CEN, dv), view3(tab, S_SLO, dv), view3(tab, S_WID, dv),
           view2(tab, S_IS_SIG, np.uint8), view3(tab, S_GAINS, dv), view3(tab, S_BIAS, dv), view3(tab, S_P1, dv),
           view3(tab, S_RI, dv), view3(tab, S_THC, dv), view3(tab, S_AL, dv), view4(tab, S_OM, dv),
           view3(tab, S_KGAIN, dv), view2(tab, S_INTEG, dv), view2(tab, S_MODEL, dv), view2(tab, S_A_HAT, dv))
    stats = (view1(tab, S_PIDX, tab), view4(tab, S_SF, np.float64), view4(tab, S_SI, tab), view3(tab, S_SC, tab))
    loop = (view1(tab, S_MKEYS, tab), view2(tab, S_MSIG, np.float64), view4(tab, S_DLINE, dv), view2(tab, S_UMAX, dv))
    return state, tables, plantc, ctl, stats, loop, (view1(tab, S_W, dv), view1(tab, S_WI, tab))


@njit(**_VIEW)
def _copy_in(n, q, qd, ref, qi, qdi, r0, r1, r2):
    """The state ``qi, qdi: (B, n)`` and the reference ``r0, r1, r2: (n,)`` into ``q, qd, ref[0]``,
    unless one of them has a NaN or infinite entry: returns their count (0: copied)."""
    B = q.shape[0]
    bad = 0
    for b in range(B):
        for i in range(n):
            bad += (not np.isfinite(qi[b, i])) + (not np.isfinite(qdi[b, i]))
    for i in range(n):
        bad += (not np.isfinite(r0[i])) + (not np.isfinite(r1[i])) + (not np.isfinite(r2[i]))
    if bad:
        return bad
    for b in range(B):
        for i in range(n):
            q[b, i], qd[b, i] = qi[b, i], qdi[b, i]
    for i in range(n):
        ref[0, 0, i], ref[0, 1, i], ref[0, 2, i] = r0[i], r1[i], r2[i]
    return 0


def _make_segment(n, L, exact):
    """The drivers of one (joints, labels, exact): :func:`robot_segment` (float32) or
    :func:`robot_segment_exact` (float64, ``exact``) is compiled with ``n, L`` as constants, so
    the loops over joints and labels unroll. Their arguments after ``iv, dv`` are
    :func:`robot_segment`'s groups ``state, tables, plantc, ctl, stats, loop``.

    The drivers close over ``n, L, exact`` only (numbers): numba keys a closure's disk cache by
    the closed-over values, and a closed-over compiled function pickles differently in every
    process, so that every new process would compile the drivers again. ``exact`` is a constant
    of each driver: numba compiles only the branch it selects."""

    @njit(parallel=True, **_DRIVER)
    def run_parallel(b0, b1, iv, dv, state, tables, plantc, ctl, stats, loop):
        """:func:`robot_segment` for robots ``b0 .. b1 − 1``, spread over numba's threads."""
        nw = work_len(n, iv[I_M], L, iv[I_KIND], iv[I_ALPHA_LIVE])
        for b in prange(b0, b1):
            work = (np.empty(nw, state[0].dtype), np.empty(n, np.int64))
            if exact:
                robot_segment_exact(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work)
            else:
                robot_segment(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work)

    @njit(**_DRIVER)
    def run_serial(b0, b1, iv, dv, state, tables, plantc, ctl, stats, loop):
        """:func:`robot_segment` for robots ``b0 .. b1 − 1`` on the calling thread."""
        work = (np.empty(work_len(n, iv[I_M], L, iv[I_KIND], iv[I_ALPHA_LIVE]), state[0].dtype), np.empty(n, np.int64))
        for b in range(b0, b1):
            if exact:
                robot_segment_exact(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work)
            else:
                robot_segment(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work)

    @njit(**_DRIVER)
    def run_packed(dv, tab, q_in, qd_in, q_ref, qd_ref, qdd_ref):
        """One control period of every robot with no plant (``ControlStep``), on the calling
        thread, from few arguments (each array argument of a call from Python costs about
        0.1 µs to unbox): ``dv`` (the working dtype's scalars), the address table ``tab``
        (:data:`PACK`) of every other array, and the addresses of the state ``q, q̇: (B, n)`` and
        of the reference ``(n,)`` each (C-contiguous, of the working dtype: the caller checks).

        The state and the reference are copied in; a NaN or infinite entry among them makes it
        return their count before anything is changed. Else it runs :func:`robot_segment` (the
        same compiled code as :func:`run_serial`) and returns 0; a robot whose torque came out
        non-finite gets ``u = NaN`` in the record and is not frozen (the next call starts
        afresh)."""
        state, tables, plantc, ctl, stats, loop, work = _packed_groups(tab, dv)
        q, qd, frozen, reason, step_of = state
        B, rec = q.shape[0], tables[2]
        bad = _copy_in(n, q, qd, tables[0], carray(_pointer(q_in, dv), (B, n)), carray(_pointer(qd_in, dv), (B, n)),
                       carray(_pointer(q_ref, dv), (n,)), carray(_pointer(qd_ref, dv), (n,)),
                       carray(_pointer(qdd_ref, dv), (n,)))
        if bad:
            return bad
        iv = view1(tab, S_IV, tab)
        for b in range(B):
            if exact:
                robot_segment_exact(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work)
            else:
                robot_segment(n, L, b, iv, dv, state, tables, plantc, ctl, stats, loop, work)
            if reason[b] == DIV_NONFINITE_TORQUE:  # a singular gain: u = NaN, as on_singular="nan"
                for i in range(n):
                    rec[b, 4, 0, i] = dv[D_NAN]
                frozen[b], reason[b], step_of[b] = 0, DIV_NONE, -1
        return 0

    return run_parallel, run_serial, run_packed


_made: dict[tuple[int, int, bool], tuple] = {}

#: The labels per input of the variant that runs the baselines (which have no labels): the
#: paper's controller's, so that a study of it and its baselines compiles one variant.
BASELINE_LABELS = 4


def variant_labels(kind: int, L: int) -> int:
    """The ``L`` of the compiled variant that runs controller ``kind`` with ``L`` labels per input."""
    return int(L) if kind == ADAPTIVE else BASELINE_LABELS


def segment_kernels(n: int, L: int, dtype) -> tuple:
    """``(run_parallel, run_serial, run_packed)`` for ``n`` joints, ``L`` labels per input
    (:func:`variant_labels`) and the working dtype (``np.float32``: fast-math; ``np.float64``:
    the same bits on every CPU, see ``_EXACT``): every controller kind and plant kind runs on them (both are read
    from ``iv`` at run time: a branch per step that the predictor always gets right, and one
    compiled variant where a kind each cost as much to compile).

    ``run_parallel(b0, b1, iv, dv, …)`` runs :func:`robot_segment` for robots ``b0 .. b1 − 1``
    spread over numba's threads; ``run_serial`` on the calling thread; ``run_packed`` is
    ``ControlStep``'s entry (compiled on its first call only). Each (joints, labels, dtype) is
    compiled on first use (numba caches it on disk: about half a minute once per machine)."""
    key = (int(n), int(L), np.dtype(dtype) == np.float64)
    if key not in _made:
        _made[key] = _make_segment(*key)
        for driver in _made[key]:
            guard(driver)  # the drivers share one cache index per driver name (see cache_lock)
    return _made[key]


guard_all(globals())  # every dispatcher above saves to and loads from numba's disk cache under a lock
