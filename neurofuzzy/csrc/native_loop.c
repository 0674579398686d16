/*
 * Robot-major CPU kernel of the fused control period (engine="native").
 *
 * The same math as neurofuzzy/fused.py (FusedLoop._step and FusedLoop._adapt), one
 * robot at a time: for each robot of [b0, b1) it runs `nsteps` control periods in a
 * row, so the robot's adapted parameters (1536 numbers for the paper's 256 rules)
 * stay in the L1 cache for the whole segment instead of streaming through memory
 * once per step. Robots are independent, so the order of the loops does not change
 * any result: every step of every robot does the arithmetic of the fused step, up to
 * rounding (summation order, fused multiply-adds, multiplying by 1/Σĝ). Each robot
 * writes its recorded samples into robot-major (B, T, ...) buffers, as sequential runs.
 *
 * Scope (checked in neurofuzzy/native.py before this is called): NJ = n joints (2 to 4,
 * a compile-time constant: one library per n), the two-link arm's closed-form dynamics
 * (n = 2) or the planar point-mass chain of robots.py, the paper's disturbance (n = 2)
 * or none, Sigmoid and Gaussian labels (2 to 64 per input), one error rule per joint,
 * a reference shared by all robots. A change to the law in fused.py must be made here too; the tests
 * shared by the engines (tests/test_fused.py) catch a mismatch.
 *
 * Compiled by neurofuzzy/native.py per dtype and n: -DREAL=float|double -DNJ=n.
 * No allocation and no library calls in the loop except libm's exp/sin/cos/sqrt.
 */
#include <float.h>
#include <stdint.h>
#include <tgmath.h>

#ifndef REAL
#define REAL double
#endif
typedef REAL real;
#ifndef NJ
#define NJ 2
#endif
#define ND (2 * NJ)  /* rule inputs x = (q, q̇) */
#define NK (2 + NJ)  /* parameter blocks per joint: θ_c, α, ω_i1..ω_in */

/* Indices of the pointer, integer and double argument arrays (native.py mirrors them). */
enum {
    P_Q, P_QD, P_FROZEN, P_REASON, P_STEP_OF, P_REF, P_SINT,
    P_REC_Q, P_REC_QD, P_REC_QREF, P_REC_QDREF, P_REC_U, P_REC_E, P_REC_ED,
    P_REC_DEAD_ZONE, P_REC_PROJECTING, P_REC_S_NORM, P_REC_THETA_NORM,
    P_CENTRE, P_SLOPE, P_WIDTH, P_IS_SIG, P_X_SCALE,
    P_GAINS, P_THETA_C, P_ALPHA, P_OMEGA, P_BIAS, P_P1, P_R_INV, P_PLANT, P_WORK,
    N_PTR
};
enum {
    I_L, I_M, I_K0, I_NSTEPS, I_REC_EVERY, I_NSUB, I_NSTAGE,
    I_NORMALIZE, I_TNORM_MIN, I_ALPHA_LIVE, I_ADAPT, I_SYMMETRIC, I_INTEGRATOR, I_DIST, I_PAPER_PRESET,
    I_LABELS_BATCHED, I_CTRL_BATCHED, I_PLANT_BATCHED, I_T_REC, I_CHECK_INPUTS, I_PLANT_KIND, I_PLANT_WIDTH,
    N_INT
};
enum {
    D_DT, D_CP, D_Q_LIMIT, D_QD_LIMIT, D_D0_SQ, D_RADIUS, D_EPS_STAR, D_CAP, D_RCOND, D_NORM_EPS, D_TINY,
    D_K00, D_K01, D_K10, D_K11, D_KT0, D_KT1,
    N_DBL
};
enum { INT_RK4 = 0, INT_EULER = 1, INT_SEMI_IMPLICIT = 2 };
enum { DIV_NONE = 0, DIV_NONFINITE_STATE = 1, DIV_STATE_LIMIT = 2, DIV_NONFINITE_TORQUE = 3 };
/* Plant constants per robot. Two-link arm (closed form, FusedLoop.refresh_robot): */
enum { K_A, K_A2, K_B, K_M11C, K_J1, K_M22, K_G2C, K_G1C, N_PLANT };
/* planar chain: masses[NJ], lengths[NJ], armature[NJ], g0 (PlanarArm). */
enum { PLANT_TWO_LINK = 0, PLANT_CHAIN = 1 };

#define CAT2(a, b) a##_##b
#define CAT(a, b) CAT2(a, b)
#ifndef SUFFIX
#define SUFFIX f64
#endif

typedef struct {
    const real *k;  /* plant constants of this robot */
    real K00, K01, K10, K11, kt0, kt1;
    int dist, paper, kind;
} plant_t;

/* Solve A x = b in place (Gaussian elimination, partial pivoting; A, b overwritten). */
static inline void solve_nj(real A[NJ][NJ], real b[NJ], real x[NJ]) {
    for (int c = 0; c < NJ; c++) {
        int piv = c;
        for (int r = c + 1; r < NJ; r++)
            if (fabs(A[r][c]) > fabs(A[piv][c])) piv = r;
        if (piv != c) {
            for (int j = 0; j < NJ; j++) { real t = A[c][j]; A[c][j] = A[piv][j]; A[piv][j] = t; }
            real t = b[c]; b[c] = b[piv]; b[piv] = t;
        }
        for (int r = c + 1; r < NJ; r++) {
            real f = A[r][c] / A[c][c];
            for (int j = c; j < NJ; j++) A[r][j] = A[r][j] - f * A[c][j];
            b[r] = b[r] - f * b[c];
        }
    }
    for (int r = NJ - 1; r >= 0; r--) {
        real acc = b[r];
        for (int j = r + 1; j < NJ; j++) acc = acc - A[r][j] * x[j];
        x[r] = acc / A[r][r];
    }
}

/* q̈ of eq. (1) for the planar point-mass chain (robots.py: planar_inertia, planar_coriolis,
   planar_gravity, with absolute angles φ_a = q_1 + … + q_a and tail masses μ_a). */
static inline void chain_dynamics(const plant_t *p, const real q[NJ], const real qd[NJ], const real u[NJ],
                                  real qdd[NJ]) {
    const real *ms = p->k, *rs = p->k + NJ, *Js = p->k + 2 * NJ, g0 = p->k[3 * NJ];
    real phi[NJ], phid[NJ], mu[NJ], W[NJ][NJ], zc[NJ], seg[NJ], M[NJ][NJ], rhs[NJ];
    real acc = 0, accd = 0, tail = 0;
    for (int a = 0; a < NJ; a++) { acc += q[a]; accd += qd[a]; phi[a] = acc; phid[a] = accd; }
    for (int a = NJ - 1; a >= 0; a--) { tail += ms[a]; mu[a] = tail; }
    for (int a = 0; a < NJ; a++) {
        zc[a] = 0;
        for (int b = 0; b < NJ; b++) {
            real w = rs[a] * rs[b] * mu[a > b ? a : b];
            W[a][b] = w * cos(phi[a] - phi[b]);
            zc[a] += w * sin(phi[a] - phi[b]) * (phid[b] * phid[b]);
        }
        seg[a] = g0 * mu[a] * rs[a] * cos(phi[a]);
    }
    /* M_ij = Σ_{a≥i} Σ_{b≥j} W_ab + J_i δ_ij; c_i = Σ_{a≥i} zc_a; g_i = Σ_{a≥i} seg_a */
    for (int i = 0; i < NJ; i++) {
        real c = 0, gr = 0;
        for (int a = i; a < NJ; a++) c += zc[a], gr += seg[a];
        rhs[i] = u[i] - c - gr;
        for (int j = 0; j < NJ; j++) {
            real sum = 0;
            for (int a = i; a < NJ; a++)
                for (int b = j; b < NJ; b++) sum += W[a][b];
            M[i][j] = sum + (i == j ? Js[i] : 0);
        }
    }
    solve_nj(M, rhs, qdd);
}

/* q̈ of eq. (1): the two-link arm in closed form (FusedLoop._dynamics, same operation order)
   or the planar chain. st: sin of the stage time (paper disturbance, n = 2 only). */
static inline void dynamics(const plant_t *p, const real *q, const real *qd, const real *u, real st,
                            real *qdd) {
#if NJ == 2
    if (p->kind == PLANT_CHAIN) {
#endif
        chain_dynamics(p, q, qd, u, qdd);
        (void)st;
        return;
#if NJ == 2
    }
    const real *k = p->k;
    real c2 = cos(q[1]), s2 = sin(q[1]);
    real m12 = k[K_B] + k[K_A] * c2;
    real m11 = k[K_M11C] + k[K_A2] * c2 + k[K_J1];
    real m22 = k[K_M22];
    real c12 = cos(q[0] + q[1]);
    real g2 = k[K_G2C] * c12;
    real g1 = k[K_G1C] * (p->paper ? c2 : cos(q[0])) + g2;
    real u1 = u[0], u2 = u[1];
    if (p->dist) {
        real sd1 = sin(qd[0]), sd2 = sin(qd[1]);
        u1 = u1 + (p->K00 * sd1 + p->K01 * sd2 + st * p->kt0);
        u2 = u2 + (p->K10 * sd1 + p->K11 * sd2 + st * p->kt1);
    }
    real rhs1 = u1 + k[K_A] * s2 * (2 * qd[0] * qd[1] + qd[1] * qd[1]) - g1;
    real rhs2 = u2 - k[K_A] * s2 * qd[0] * qd[0] - g2;
    real det = m11 * m22 - m12 * m12;
    qdd[0] = (m22 * rhs1 - m12 * rhs2) / det;
    qdd[1] = (m11 * rhs2 - m12 * rhs1) / det;
#endif
}

/* One plant step of length dt with u held (integrators.py). st: sin of the stage times. */
static inline void plant_step(const plant_t *p, int integrator, real q[NJ], real qd[NJ], const real u[NJ],
                              const real *st, real dt) {
    real a1[NJ], a2[NJ], a3[NJ], a4[NJ], x[NJ], v2[NJ], v3[NJ], v4[NJ];
    int j;
    if (integrator == INT_EULER) {
        dynamics(p, q, qd, u, st[0], a1);
        for (j = 0; j < NJ; j++) { q[j] = q[j] + dt * qd[j]; qd[j] = qd[j] + dt * a1[j]; }
        return;
    }
    if (integrator == INT_SEMI_IMPLICIT) {
        dynamics(p, q, qd, u, st[0], a1);
        for (j = 0; j < NJ; j++) { qd[j] = qd[j] + dt * a1[j]; q[j] = q[j] + dt * qd[j]; }
        return;
    }
    real h = (real)(0.5 * (double)dt);
    dynamics(p, q, qd, u, st[0], a1);
    for (j = 0; j < NJ; j++) { v2[j] = qd[j] + h * a1[j]; x[j] = q[j] + h * qd[j]; }
    dynamics(p, x, v2, u, st[1], a2);
    for (j = 0; j < NJ; j++) { v3[j] = qd[j] + h * a2[j]; x[j] = q[j] + h * v2[j]; }
    dynamics(p, x, v3, u, st[1], a3);
    for (j = 0; j < NJ; j++) { v4[j] = qd[j] + dt * a3[j]; x[j] = q[j] + dt * v3[j]; }
    dynamics(p, x, v4, u, st[2], a4);
    real w = (real)((double)dt / 6);
    for (j = 0; j < NJ; j++) {
        real qn = q[j] + w * (qd[j] + 2 * v2[j] + 2 * v3[j] + v4[j]);
        real vn = qd[j] + w * (a1[j] + 2 * a2[j] + 2 * a3[j] + a4[j]);
        q[j] = qn;
        qd[j] = vn;
    }
}

static inline real dot(const real *restrict a, const real *restrict b, int64_t m) {
    real acc = 0;
    #pragma omp simd reduction(+ : acc)
    for (int64_t j = 0; j < m; j++) acc += a[j] * b[j];
    return acc;
}

static inline int is_finite(real x) { return isfinite(x); }

/* torch's clamp_min / clamp_max / amax / amin: NaN propagates (a plain ternary would drop it). */
static inline real clamp_lo(real x, real lo) { return x < lo ? lo : x; }
static inline real clamp_hi(real x, real hi) { return x > hi ? hi : x; }
static inline real max_nan(real a, real b) { return (a > b || a != a) ? a : b; }
static inline real min_nan(real a, real b) { return (a < b || a != a) ? a : b; }

/* out[a L + l] = T(x[a], y[l]) for the product or minimum t-norm T (eq. 8). */
static inline void outer(const real *restrict x, int64_t nx, const real *restrict y, int64_t L,
                         real *restrict out, int tmin) {
    if (tmin) {
        for (int64_t a = 0; a < nx; a++)
            for (int64_t l = 0; l < L; l++) out[a * L + l] = x[a] < y[l] ? x[a] : y[l];
    } else if (L == 4) {  /* the paper's four labels: a fixed inner trip count vectorises */
        const real y0 = y[0], y1 = y[1], y2 = y[2], y3 = y[3];
        for (int64_t a = 0; a < nx; a++) {
            real xa = x[a];
            out[4 * a] = xa * y0, out[4 * a + 1] = xa * y1, out[4 * a + 2] = xa * y2, out[4 * a + 3] = xa * y3;
        }
    } else {
        for (int64_t a = 0; a < nx; a++)
            for (int64_t l = 0; l < L; l++) out[a * L + l] = x[a] * y[l];
    }
}

#if NJ != 2
/* σ_min/σ_max of D (functional._reciprocal_condition: torch.linalg.svdvals), by one-sided
   Jacobi rotations of its columns (accurate for small singular values, unlike eig(DᵀD)). */
static inline real recip_cond(const real D[NJ][NJ], real tiny) {
    const real eps = sizeof(real) == sizeof(float) ? FLT_EPSILON : DBL_EPSILON;
    real A[NJ][NJ], smin = 0, smax = 0;
    for (int i = 0; i < NJ; i++)
        for (int j = 0; j < NJ; j++) A[i][j] = D[i][j];
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (int i = 0; i < NJ - 1; i++)
            for (int j = i + 1; j < NJ; j++) {
                real al = 0, be = 0, ga = 0;
                for (int r = 0; r < NJ; r++) al += A[r][i] * A[r][i], be += A[r][j] * A[r][j], ga += A[r][i] * A[r][j];
                if (!(fabs(ga) > eps * sqrt(al) * sqrt(be))) continue;  /* no overflow of al·be */
                rotated = 1;
                real zeta = (be - al) / (2 * ga);
                real t = (zeta >= 0 ? 1 : -1) / (fabs(zeta) + sqrt(1 + zeta * zeta));
                real c = 1 / sqrt(1 + t * t), sn = c * t;
                for (int r = 0; r < NJ; r++) {
                    real ai = A[r][i], aj = A[r][j];
                    A[r][i] = c * ai - sn * aj, A[r][j] = sn * ai + c * aj;
                }
            }
        if (!rotated) break;
    }
    for (int j = 0; j < NJ; j++) {
        real n2 = 0;
        for (int r = 0; r < NJ; r++) n2 += A[r][j] * A[r][j];
        real sv = sqrt(n2);
        smin = j == 0 ? sv : (sv < smin ? sv : smin);
        smax = j == 0 ? sv : (sv > smax ? sv : smax);
    }
    return smin / clamp_lo(smax, tiny);
}
#endif

/*
 * Run control steps k0 .. k0 + nsteps - 1 of robots b0 .. b1 - 1. Returns 0; with the
 * check_inputs flag, a NaN or infinite entry of q, q̇ or the reference makes it return
 * their count instead, before anything is changed.
 *
 * Arrays (C-contiguous, dtype REAL unless noted; "(B?)" = per robot when the matching
 * *_BATCHED flag is set, else shared; n = NJ, d = 2n, K = 2 + n):
 *   q, qd (B, n) in/out; frozen (B,) uint8 in/out; reason, step_of (B,) int64 in/out;
 *   ref (nsteps, 3, n): q_d, q̇_d, q̈_d of each step; sint (nsteps, nsub, nstage): sin of
 *   the plant's stage times; rec_* the SimulationResult fields, robot-major so that each
 *   robot writes its own sequential runs, for steps with k % rec_every == 0: q, q̇, q_d, q̇_d,
 *   u, e, ė (B, T, n), in_dead_zone and projecting (B, T) uint8 (bool), s_norm and
 *   theta_norm (B, T) (written only when adapting);
 *   centre, slope, width (B?, d, L); is_sig (d, L) uint8; x_scale (d,);
 *   gains (B?, n, 2); theta_c, alpha (B?, n, m) and omega (B?, n, n, m) in/out;
 *   bias (B?, n, n); P1 (B?, n, 2): second rows of P_i; r_inv (B?, n, K);
 *   plant (B?, plant_width): see PLANT_TWO_LINK / PLANT_CHAIN; work: 4 m reals per robot
 *   range (ĝ, f̃, two staging rows).
 */
int64_t CAT(nf_native_run, SUFFIX)(void **ptr, const int64_t *iv, const double *dv, int64_t b0, int64_t b1) {
    real *Q = ptr[P_Q], *QD = ptr[P_QD];
    uint8_t *FROZEN = ptr[P_FROZEN];
    int64_t *REASON = ptr[P_REASON], *STEP_OF = ptr[P_STEP_OF];
    const real *REF = ptr[P_REF], *SINT = ptr[P_SINT];
    real *RQ = ptr[P_REC_Q], *RQD = ptr[P_REC_QD], *RQR = ptr[P_REC_QREF], *RQDR = ptr[P_REC_QDREF];
    real *RU = ptr[P_REC_U], *RE = ptr[P_REC_E], *RED = ptr[P_REC_ED];
    uint8_t *RDZ = ptr[P_REC_DEAD_ZONE], *RPJ = ptr[P_REC_PROJECTING];
    real *RSN = ptr[P_REC_S_NORM], *RTN = ptr[P_REC_THETA_NORM];
    const real *CENTRE = ptr[P_CENTRE], *SLOPE = ptr[P_SLOPE], *WIDTH = ptr[P_WIDTH];
    const uint8_t *IS_SIG = ptr[P_IS_SIG];
    const real *XS = ptr[P_X_SCALE];
    const real *GAINS = ptr[P_GAINS], *BIAS = ptr[P_BIAS], *P1 = ptr[P_P1], *RINV = ptr[P_R_INV];
    real *THC = ptr[P_THETA_C], *ALPHA = ptr[P_ALPHA], *OMEGA = ptr[P_OMEGA];
    const real *PLANT = ptr[P_PLANT];
    real *g = ptr[P_WORK];

    const int64_t L = iv[I_L], m = iv[I_M], k0 = iv[I_K0], nsteps = iv[I_NSTEPS];
    const int64_t rec_every = iv[I_REC_EVERY], nsub = iv[I_NSUB], nstage = iv[I_NSTAGE];
    const int64_t T_rec = iv[I_T_REC], plant_width = iv[I_PLANT_WIDTH];
    const int normalize = (int)iv[I_NORMALIZE], tmin = (int)iv[I_TNORM_MIN];
    const int alpha_live = (int)iv[I_ALPHA_LIVE], adapt = (int)iv[I_ADAPT], sym = (int)iv[I_SYMMETRIC];
    const int integrator = (int)iv[I_INTEGRATOR];
    const real dt = (real)dv[D_DT], cp = (real)dv[D_CP];
    const real q_limit = (real)dv[D_Q_LIMIT], qd_limit = (real)dv[D_QD_LIMIT];
    /* d0², radius + ε* are formed in double and rounded once, as torch does with python scalars */
    const real d0_sq = (real)dv[D_D0_SQ], radius = (real)dv[D_RADIUS], eps_star = (real)dv[D_EPS_STAR];
    const real cap0 = (real)dv[D_CAP];
    const real rcond = (real)dv[D_RCOND], norm_eps = (real)dv[D_NORM_EPS], tiny = (real)dv[D_TINY];
    const real nan = (real)NAN;
    real *ft = g + m, *stage0 = g + 2 * m, *stage1 = g + 3 * m;  /* work row: ĝ, f̃, two staging rows */
    real mu[ND][64];

    if (iv[I_CHECK_INPUTS]) {  /* refuse the whole call, before any change, on a NaN/inf input */
        int64_t bad = 0;
        for (int64_t b = b0; b < b1; b++)
            for (int j = 0; j < NJ; j++) bad += !is_finite(Q[NJ * b + j]) + !is_finite(QD[NJ * b + j]);
        for (int64_t j = 0; j < 3 * NJ * nsteps; j++) bad += !is_finite(REF[j]);
        if (bad) return bad;
    }
    /* Robot-major: each robot runs the whole segment before the next one starts, so its
       parameters stay in cache and its recorded samples are sequential runs. */
    for (int64_t b = b0; b < b1; b++) {
        real q[NJ], qd[NJ];
        for (int i = 0; i < NJ; i++) q[i] = Q[NJ * b + i], qd[i] = QD[NJ * b + i];
        int fz = FROZEN[b] != 0;
        int64_t reason = REASON[b], step_of = STEP_OF[b];
        const int64_t lb = iv[I_LABELS_BATCHED] ? b : 0, cb = iv[I_CTRL_BATCHED] ? b : 0;
        const real *cen = CENTRE + lb * ND * L, *slo = SLOPE + lb * ND * L, *wid = WIDTH + lb * ND * L;
        const real *G = GAINS + cb * NJ * 2, *bias = BIAS + cb * NJ * NJ, *P1b = P1 + cb * NJ * 2;
        const real *ri = RINV + cb * NJ * NK;
        real *thc = THC + cb * NJ * m, *al = ALPHA + cb * NJ * m, *om = OMEGA + cb * NJ * NJ * m;
        plant_t pl = {PLANT + (iv[I_PLANT_BATCHED] ? b : 0) * plant_width,
                      (real)dv[D_K00], (real)dv[D_K01], (real)dv[D_K10], (real)dv[D_K11],
                      (real)dv[D_KT0], (real)dv[D_KT1], (int)iv[I_DIST], (int)iv[I_PAPER_PRESET],
                      (int)iv[I_PLANT_KIND]};
        for (int64_t s = 0; s < nsteps; s++) {
            const int64_t k = k0 + s;
            const real *rf = REF + 3 * NJ * s;  /* q_d(NJ), q̇_d(NJ), q̈_d(NJ) */
            /* ---- layers 1-2: memberships and rule firing (eqs. 8-9) */
            real x[ND];
            for (int i = 0; i < NJ; i++) x[i] = q[i] * XS[i], x[NJ + i] = qd[i] * XS[NJ + i];
            for (int dd = 0; dd < ND; dd++)
                for (int64_t l = 0; l < L; l++) {
                    real z = x[dd] - cen[dd * L + l];
                    real gz = z / wid[dd * L + l];
                    mu[dd][l] = IS_SIG[dd * L + l] ? 1 / (1 + exp(-(slo[dd * L + l] * z))) : exp(-gz * gz);
                }
            {   /* ĝ_j = ((μ0 μ1) μ2) … over j = ((i0 L + i1) L + i2) …, the fused order; the
                   partial products alternate between the two staging rows. */
                const real *prev = mu[0];
                int64_t len = L;
                for (int dd = 1; dd < ND; dd++) {
                    real *out = dd == ND - 1 ? g : (dd % 2 ? stage0 : stage1);
                    outer(prev, len, mu[dd], L, out, tmin);
                    prev = out;
                    len *= L;
                }
            }
            if (normalize) {  /* eq. (9): ĝ / Σ ĝ, zero where nothing fires */
                real sum = 0;
                #pragma omp simd reduction(+ : sum)
                for (int64_t j = 0; j < m; j++) sum += g[j];
                if (!(sum > norm_eps)) {
                    for (int64_t j = 0; j < m; j++) g[j] = 0;
                } else if (isnormal(sum)) {  /* 1/Σ is finite: multiply (within an ulp of g/Σ) */
                    real inv = 1 / sum;
                    #pragma omp simd
                    for (int64_t j = 0; j < m; j++) g[j] = g[j] * inv;
                } else {
                    for (int64_t j = 0; j < m; j++) g[j] = g[j] / sum;
                }
            }
            /* ---- layers 3-4: dot products over the rules, eq. (12) */
            real e[NJ][2], h[NJ], Gc[NJ], Gw[NJ][NJ], Aa[NJ], F[NJ];
            real Sc[NJ], Sw[NJ][NJ], X[NJ][NJ], Sa[NJ], gg = 0, ff = 0;
            for (int i = 0; i < NJ; i++) {
                e[i][0] = q[i] - rf[i], e[i][1] = qd[i] - rf[NJ + i];
                h[i] = rf[2 * NJ + i] - (G[2 * i] * e[i][0] + G[2 * i + 1] * e[i][1]);
                Aa[i] = 0, Sc[i] = 0, Sa[i] = 0;
                for (int kk = 0; kk < NJ; kk++) Sw[i][kk] = 0, X[i][kk] = 0;
            }
#if NJ == 2
            {   /* one pass over θ for every dot product of the step (FusedLoop._step, step 2) */
                const real *c0 = thc, *c1 = thc + m, *w00 = om, *w01 = om + m, *w10 = om + 2 * m, *w11 = om + 3 * m;
                real gc0 = 0, gc1 = 0, g00 = 0, g01 = 0, g10 = 0, g11 = 0;
                if (adapt) {
                    real s_gg = 0, sc0 = 0, sc1 = 0, s00 = 0, s01 = 0, s10 = 0, s11 = 0, x01 = 0;
                    #pragma omp simd reduction(+ : gc0, gc1, g00, g01, g10, g11) \
                        reduction(+ : s_gg, sc0, sc1, s00, s01, s10, s11, x01)
                    for (int64_t j = 0; j < m; j++) {
                        real gj = g[j];
                        gc0 += c0[j] * gj, gc1 += c1[j] * gj;
                        g00 += w00[j] * gj, g01 += w01[j] * gj, g10 += w10[j] * gj, g11 += w11[j] * gj;
                        s_gg += gj * gj, sc0 += c0[j] * c0[j], sc1 += c1[j] * c1[j];
                        s00 += w00[j] * w00[j], s01 += w01[j] * w01[j], s10 += w10[j] * w10[j];
                        s11 += w11[j] * w11[j], x01 += w01[j] * w10[j];
                    }
                    gg = s_gg, Sc[0] = sc0, Sc[1] = sc1;
                    Sw[0][0] = s00, Sw[0][1] = s01, Sw[1][0] = s10, Sw[1][1] = s11;
                    X[0][0] = s00, X[1][1] = s11, X[0][1] = X[1][0] = x01;
                } else {
                    #pragma omp simd reduction(+ : gc0, gc1, g00, g01, g10, g11)
                    for (int64_t j = 0; j < m; j++) {
                        real gj = g[j];
                        gc0 += c0[j] * gj, gc1 += c1[j] * gj;
                        g00 += w00[j] * gj, g01 += w01[j] * gj, g10 += w10[j] * gj, g11 += w11[j] * gj;
                    }
                }
                Gc[0] = gc0, Gc[1] = gc1, Gw[0][0] = g00, Gw[0][1] = g01, Gw[1][0] = g10, Gw[1][1] = g11;
            }
#else
            for (int i = 0; i < NJ; i++) {  /* one dot product per row of θ */
                Gc[i] = dot(thc + i * m, g, m);
                for (int kk = 0; kk < NJ; kk++) Gw[i][kk] = dot(om + (NJ * i + kk) * m, g, m);
            }
            if (adapt) {
                gg = dot(g, g, m);
                for (int i = 0; i < NJ; i++) {
                    Sc[i] = dot(thc + i * m, thc + i * m, m);
                    for (int kk = 0; kk < NJ; kk++) {
                        const real *w = om + (NJ * i + kk) * m;
                        Sw[i][kk] = dot(w, w, m);
                    }
                }
                for (int i = 0; i < NJ; i++)
                    for (int kk = 0; kk < NJ; kk++)
                        X[i][kk] = i == kk ? Sw[i][i]
                                 : kk > i ? dot(om + (NJ * i + kk) * m, om + (NJ * kk + i) * m, m) : X[kk][i];
            }
#endif
            if (alpha_live) {
                for (int64_t j = 0; j < m; j++) {
                    real v = g[j] * (1 - g[j]);
                    ft[j] = sqrt(clamp_lo(v, 0));
                }
                for (int i = 0; i < NJ; i++) Aa[i] = dot(al + i * m, ft, m);
            }
            for (int i = 0; i < NJ; i++) F[i] = alpha_live ? Gc[i] - Aa[i] : Gc[i];
            /* u = D⁻¹ (F + h), NaN where D is singular (FusedLoop._solve, functional.solve_gain) */
            real u[NJ];
            {
                real D[NJ][NJ], r[NJ];
                int fin = 1;
                for (int i = 0; i < NJ; i++) {
                    r[i] = F[i] + h[i];
                    for (int kk = 0; kk < NJ; kk++) D[i][kk] = Gw[i][kk] + bias[NJ * i + kk], fin &= is_finite(D[i][kk]);
                }
#if NJ == 2
                real Da = D[0][0], Db = D[0][1], Dc = D[1][0], Dd = D[1][1];
                real fro2 = Da * Da + Db * Db + Dc * Dc + Dd * Dd;
                real det = Da * Dd - Db * Dc, adet = fabs(det);
                real disc = fro2 * fro2 - 4 * adet * adet;
                real smax2 = (real)0.5 * (fro2 + sqrt(clamp_lo(disc, 0)));
                int bad = !fin || !(adet / clamp_lo(smax2, tiny) >= rcond);
                u[0] = bad ? nan : (Dd * r[0] - Db * r[1]) / det;
                u[1] = bad ? nan : (Da * r[1] - Dc * r[0]) / det;
#else
                int bad = !fin || !(recip_cond(D, tiny) >= rcond);
                if (bad) {
                    for (int i = 0; i < NJ; i++) u[i] = nan;
                } else {
                    solve_nj(D, r, u);
                }
#endif
            }
            int u_fin = 1;
            for (int i = 0; i < NJ; i++) u_fin &= is_finite(u[i]);
            int bad_u = !u_fin && !fz;
            int active = !(fz || bad_u);
            if (!active)
                for (int i = 0; i < NJ; i++) u[i] = 0;
            /* record sample r = k / rec_every: element (b, r) of each robot-major (B, T[, n]) field */
            const int rec = k % rec_every == 0;
            const int64_t at = b * T_rec + k / rec_every;
            if (rec)
                for (int i = 0; i < NJ; i++) {
                    RQ[NJ * at + i] = q[i], RQD[NJ * at + i] = qd[i];
                    RQR[NJ * at + i] = rf[i], RQDR[NJ * at + i] = rf[NJ + i];
                    RU[NJ * at + i] = u[i], RE[NJ * at + i] = e[i][0], RED[NJ * at + i] = e[i][1];
                }
            /* ---- adaptation, eqs. (21)-(25) + discrete projection (FusedLoop._adapt) */
            if (adapt) {
                real sv[NJ], c[NJ][NK], ss = 0;
                for (int i = 0; i < NJ; i++) sv[i] = P1b[2 * i] * e[i][0] + P1b[2 * i + 1] * e[i][1], ss += sv[i] * sv[i];
                int inside = ss <= d0_sq;
                for (int i = 0; i < NJ; i++)
                    for (int kk = 0; kk < NK; kk++) c[i][kk] = (ri[NK * i + kk] * sv[i]) * (real)(!inside);
                if (alpha_live) {
                    ff = dot(ft, ft, m);
                    for (int i = 0; i < NJ; i++) Sa[i] = dot(al + i * m, al + i * m, m);
                }
                real cu[NJ][NJ], inner[NJ], sq[NJ], norm[NJ], d_m[NJ], coef[NJ], a[NJ], bc[NJ], ba[NJ], nsq[NJ];
                for (int i = 0; i < NJ; i++) {
                    real in_w = 0, sw = 0;
                    for (int kk = 0; kk < NJ; kk++) {
                        cu[i][kk] = c[i][2 + kk] * u[kk];
                        in_w += cu[i][kk] * Gw[i][kk];
                        sw += Sw[i][kk];
                    }
                    inner[i] = -c[i][0] * Gc[i] + in_w;
                    sq[i] = Sc[i] + sw;
                    if (alpha_live) {
                        inner[i] = inner[i] + c[i][1] * Aa[i];
                        sq[i] = sq[i] + Sa[i];
                    }
                    norm[i] = sqrt(sq[i]);
                    real dist = clamp_lo(norm[i] - radius, 0);
                    real rr = dist / eps_star;
                    d_m[i] = inner[i] > 0 ? clamp_hi(rr, 1) : 0;
                    coef[i] = d_m[i] * inner[i] / clamp_lo(sq[i], tiny);
                    a[i] = 1 - cp * coef[i];
                    bc[i] = -cp * c[i][0];
                    ba[i] = 0;
                    nsq[i] = a[i] * a[i] * Sc[i] + 2 * a[i] * bc[i] * Gc[i] + bc[i] * bc[i] * gg;
                    if (alpha_live) {
                        ba[i] = cp * c[i][1];
                        nsq[i] = nsq[i] + a[i] * a[i] * Sa[i] + 2 * a[i] * ba[i] * Aa[i] + ba[i] * ba[i] * ff;
                    }
                }
                real p[NJ][NJ], rr[NJ][NJ], bw[NJ][NJ], nw[NJ][NJ];
                for (int i = 0; i < NJ; i++)
                    for (int kk = 0; kk < NJ; kk++) {
                        if (sym) {  /* (25): ω̇_ik ← ½(ω̇_ik + ω̇_ki) */
                            p[i][kk] = 1 - (real)0.5 * cp * coef[i];
                            rr[i][kk] = -(real)0.5 * cp * coef[kk];
                            bw[i][kk] = (real)0.5 * cp * (cu[i][kk] + cu[kk][i]);
                            nw[i][kk] = p[i][kk] * p[i][kk] * Sw[i][kk] + rr[i][kk] * rr[i][kk] * Sw[kk][i]
                                        + bw[i][kk] * bw[i][kk] * gg + 2 * p[i][kk] * rr[i][kk] * X[i][kk]
                                        + 2 * p[i][kk] * bw[i][kk] * Gw[i][kk]
                                        + 2 * rr[i][kk] * bw[i][kk] * Gw[kk][i];
                        } else {
                            p[i][kk] = a[i];
                            rr[i][kk] = 0;
                            bw[i][kk] = cp * cu[i][kk];
                            nw[i][kk] = p[i][kk] * p[i][kk] * Sw[i][kk] + 2 * p[i][kk] * bw[i][kk] * Gw[i][kk]
                                        + bw[i][kk] * bw[i][kk] * gg;
                        }
                    }
                real sq_w[NJ], scale[NJ], scale_w[NJ], tsq[NJ], smin = 0;
                int keep = active;
                for (int i = 0; i < NJ; i++) {
                    sq_w[i] = 0;
                    for (int kk = 0; kk < NJ; kk++) sq_w[i] += nw[i][kk];
                    real ns = clamp_lo(nsq[i] + sq_w[i], 0);
                    if (!is_finite(ns)) keep = 0;
                    real nn = sqrt(ns);
                    real cap = clamp_lo(norm[i], cap0);
                    scale[i] = nn > cap ? cap / clamp_lo(nn, tiny) : 1;
                    smin = i == 0 ? scale[0] : min_nan(smin, scale[i]);
                }
                for (int i = 0; i < NJ; i++) scale_w[i] = sym ? smin : scale[i];
                if (keep) {
                    for (int i = 0; i < NJ; i++) {
                        real A = scale[i] * a[i], bb = scale[i] * bc[i];
                        real *t = thc + i * m;
                        #pragma omp simd
                        for (int64_t j = 0; j < m; j++) t[j] = t[j] * A + bb * g[j];
                        if (alpha_live) {
                            real ab = scale[i] * ba[i];
                            real *ta = al + i * m;
                            #pragma omp simd
                            for (int64_t j = 0; j < m; j++) ta[j] = ta[j] * A + ab * ft[j];
                        }
                    }
                    real P[NJ][NJ], R[NJ][NJ], Bw[NJ][NJ];
                    for (int i = 0; i < NJ; i++)
                        for (int kk = 0; kk < NJ; kk++)
                            P[i][kk] = scale_w[i] * p[i][kk], R[i][kk] = scale_w[i] * rr[i][kk],
                            Bw[i][kk] = scale_w[i] * bw[i][kk];
#if NJ == 2
                    real *w00 = om, *w01 = om + m, *w10 = om + 2 * m, *w11 = om + 3 * m;
                    if (sym) {
                        #pragma omp simd
                        for (int64_t j = 0; j < m; j++) {
                            real x00 = w00[j], x01 = w01[j], x10 = w10[j], x11 = w11[j], gj = g[j];
                            w00[j] = x00 * P[0][0] + R[0][0] * x00 + Bw[0][0] * gj;
                            w01[j] = x01 * P[0][1] + R[0][1] * x10 + Bw[0][1] * gj;
                            w10[j] = x10 * P[1][0] + R[1][0] * x01 + Bw[1][0] * gj;
                            w11[j] = x11 * P[1][1] + R[1][1] * x11 + Bw[1][1] * gj;
                        }
                    } else {
                        #pragma omp simd
                        for (int64_t j = 0; j < m; j++) {
                            real gj = g[j];
                            w00[j] = w00[j] * P[0][0] + Bw[0][0] * gj;
                            w01[j] = w01[j] * P[0][1] + Bw[0][1] * gj;
                            w10[j] = w10[j] * P[1][0] + Bw[1][0] * gj;
                            w11[j] = w11[j] * P[1][1] + Bw[1][1] * gj;
                        }
                    }
#else
                    if (sym) {  /* ω_ik ← P ω_ik + R ω_ki + B ĝ: every ω_·· of rule j read before any write */
                        for (int64_t j = 0; j < m; j++) {
                            real w[NJ][NJ], gj = g[j];
                            for (int i = 0; i < NJ; i++)
                                for (int kk = 0; kk < NJ; kk++) w[i][kk] = om[(NJ * i + kk) * m + j];
                            for (int i = 0; i < NJ; i++)
                                for (int kk = 0; kk < NJ; kk++)
                                    om[(NJ * i + kk) * m + j] = w[i][kk] * P[i][kk] + R[i][kk] * w[kk][i]
                                                                + Bw[i][kk] * gj;
                        }
                    } else {
                        for (int i = 0; i < NJ; i++)
                            for (int kk = 0; kk < NJ; kk++) {
                                real *w = om + (NJ * i + kk) * m, Pk = P[i][kk], Bk = Bw[i][kk];
                                #pragma omp simd
                                for (int64_t j = 0; j < m; j++) w[j] = w[j] * Pk + Bk * g[j];
                            }
                    }
#endif
                }
                real tmax = 0;
                for (int i = 0; i < NJ; i++) {
                    real v = scale[i] * scale[i] * nsq[i] + scale_w[i] * scale_w[i] * sq_w[i];
                    tsq[i] = keep ? clamp_lo(v, 0) : sq[i];
                    tmax = i == 0 ? sqrt(tsq[0]) : max_nan(tmax, sqrt(tsq[i]));
                }
                if (rec) {
                    RDZ[at] = (uint8_t)inside;
                    int proj = 0;
                    for (int i = 0; i < NJ; i++) proj |= d_m[i] > 0;
                    RPJ[at] = (uint8_t)proj;
                    RSN[at] = sqrt(ss);
                    RTN[at] = tmax;
                }
            }
            /* ---- plant: zero-order hold over the substeps, then the divergence check */
            real q1[NJ], qd1[NJ];
            for (int i = 0; i < NJ; i++) q1[i] = q[i], qd1[i] = qd[i];
            for (int64_t j = 0; j < nsub; j++)
                plant_step(&pl, integrator, q1, qd1, u, SINT + (s * nsub + j) * nstage, dt);
            int bad_x = 0, over = 0;
            for (int i = 0; i < NJ; i++) {
                bad_x |= !(is_finite(q1[i]) && is_finite(qd1[i]));
                over |= fabs(q1[i]) > q_limit || fabs(qd1[i]) > qd_limit;
            }
            int64_t nw_reason = bad_x ? DIV_NONFINITE_STATE : over ? DIV_STATE_LIMIT : DIV_NONE;
            if (bad_u) nw_reason = DIV_NONFINITE_TORQUE;
            if (fz) nw_reason = DIV_NONE;
            if (nw_reason > 0) {
                fz = 1;
                reason = nw_reason;
                step_of = k;
            } else if (!fz) {
                for (int i = 0; i < NJ; i++) q[i] = q1[i], qd[i] = qd1[i];
            }
        }
        for (int i = 0; i < NJ; i++) Q[NJ * b + i] = q[i], QD[NJ * b + i] = qd[i];
        FROZEN[b] = (uint8_t)fz, REASON[b] = reason, STEP_OF[b] = step_of;
    }
    return 0;
}
