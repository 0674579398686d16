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
 * Scope (checked in neurofuzzy/native.py before this is called): n = 2 joints, the
 * two-link arm's closed-form dynamics, the paper's disturbance or none, Sigmoid and
 * Gaussian labels (2 to 64 per input), one error rule per joint, a reference shared
 * by all robots. A change to the law in fused.py must be made here too; the tests
 * shared by the engines (tests/test_fused.py) catch a mismatch.
 *
 * Compiled twice by neurofuzzy/native.py, with -DREAL=float and -DREAL=double.
 * No allocation and no library calls in the loop except libm's exp/sin/cos/sqrt.
 */
#include <stdint.h>
#include <tgmath.h>

#ifndef REAL
#define REAL double
#endif
typedef REAL real;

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
    I_LABELS_BATCHED, I_CTRL_BATCHED, I_PLANT_BATCHED, I_T_REC, I_CHECK_INPUTS,
    N_INT
};
enum {
    D_DT, D_CP, D_Q_LIMIT, D_QD_LIMIT, D_D0_SQ, D_RADIUS, D_EPS_STAR, D_CAP, D_RCOND, D_NORM_EPS, D_TINY,
    D_K00, D_K01, D_K10, D_K11, D_KT0, D_KT1,
    N_DBL
};
enum { INT_RK4 = 0, INT_EULER = 1, INT_SEMI_IMPLICIT = 2 };
enum { DIV_NONE = 0, DIV_NONFINITE_STATE = 1, DIV_STATE_LIMIT = 2, DIV_NONFINITE_TORQUE = 3 };
/* Plant constants per robot, in this order (FusedLoop.refresh_robot). */
enum { K_A, K_A2, K_B, K_M11C, K_J1, K_M22, K_G2C, K_G1C, N_PLANT };

#define CAT2(a, b) a##_##b
#define CAT(a, b) CAT2(a, b)
#ifndef SUFFIX
#define SUFFIX f64
#endif

typedef struct {
    const real *k;  /* plant constants of this robot */
    real K00, K01, K10, K11, kt0, kt1;
    int dist, paper;
} plant_t;

/* q̈ of eq. (1) for the two-link arm (FusedLoop._dynamics, same operation order). */
static inline void dynamics(const plant_t *p, const real q[2], const real qd[2], const real u[2], real st,
                            real qdd[2]) {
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
}

/* One plant step of length dt with u held (integrators.py). st: sin of the stage times. */
static inline void plant_step(const plant_t *p, int integrator, real q[2], real qd[2], const real u[2],
                              const real *st, real dt) {
    real a1[2], a2[2], a3[2], a4[2], x[2], v2[2], v3[2], v4[2];
    int j;
    if (integrator == INT_EULER) {
        dynamics(p, q, qd, u, st[0], a1);
        for (j = 0; j < 2; j++) { q[j] = q[j] + dt * qd[j]; qd[j] = qd[j] + dt * a1[j]; }
        return;
    }
    if (integrator == INT_SEMI_IMPLICIT) {
        dynamics(p, q, qd, u, st[0], a1);
        for (j = 0; j < 2; j++) { qd[j] = qd[j] + dt * a1[j]; q[j] = q[j] + dt * qd[j]; }
        return;
    }
    real h = (real)(0.5 * (double)dt);
    dynamics(p, q, qd, u, st[0], a1);
    for (j = 0; j < 2; j++) { v2[j] = qd[j] + h * a1[j]; x[j] = q[j] + h * qd[j]; }
    dynamics(p, x, v2, u, st[1], a2);
    for (j = 0; j < 2; j++) { v3[j] = qd[j] + h * a2[j]; x[j] = q[j] + h * v2[j]; }
    dynamics(p, x, v3, u, st[1], a3);
    for (j = 0; j < 2; j++) { v4[j] = qd[j] + dt * a3[j]; x[j] = q[j] + dt * v3[j]; }
    dynamics(p, x, v4, u, st[2], a4);
    real w = (real)((double)dt / 6);
    for (j = 0; j < 2; j++) {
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

/*
 * Run control steps k0 .. k0 + nsteps - 1 of robots b0 .. b1 - 1. Returns 0; with the
 * check_inputs flag, a NaN or infinite entry of q, q̇ or the reference makes it return
 * their count instead, before anything is changed.
 *
 * Arrays (C-contiguous, dtype REAL unless noted; "(B?)" = per robot when the matching
 * *_BATCHED flag is set, else shared):
 *   q, qd (B, 2) in/out; frozen (B,) uint8 in/out; reason, step_of (B,) int64 in/out;
 *   ref (nsteps, 3, 2): q_d, q̇_d, q̈_d of each step; sint (nsteps, nsub, nstage): sin of
 *   the plant's stage times; rec_* the SimulationResult fields, robot-major so that each
 *   robot writes its own sequential runs, for steps with k % rec_every == 0: q, q̇, q_d, q̇_d,
 *   u, e, ė (B, T, 2), in_dead_zone and projecting (B, T) uint8 (bool), s_norm and
 *   theta_norm (B, T) (written only when adapting);
 *   centre, slope, width (B?, 4, L); is_sig (4, L) uint8; x_scale (4,);
 *   gains (B?, 2, 2); theta_c, alpha (B?, 2, m) and omega (B?, 2, 2, m) in/out;
 *   bias (B?, 2, 2); P1 (B?, 2, 2): second rows of P_i; r_inv (B?, 2, 4);
 *   plant (B?, N_PLANT); work: 2 m + L² + L³ reals per robot range (ĝ, f̃, staging).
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
    const int64_t T_rec = iv[I_T_REC];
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
    real *ft = g + m;
    real mu[4][64];

    /* Robot-major: each robot runs the whole segment before the next one starts, so its
       parameters stay in cache and its recorded samples are sequential runs. */
    if (iv[I_CHECK_INPUTS]) {  /* refuse the whole call, before any change, on a NaN/inf input */
        int64_t bad = 0;
        for (int64_t b = b0; b < b1; b++)
            for (int j = 0; j < 2; j++) bad += !is_finite(Q[2 * b + j]) + !is_finite(QD[2 * b + j]);
        for (int64_t j = 0; j < 6 * nsteps; j++) bad += !is_finite(REF[j]);
        if (bad) return bad;
    }
    for (int64_t b = b0; b < b1; b++) {
        real q[2] = {Q[2 * b], Q[2 * b + 1]}, qd[2] = {QD[2 * b], QD[2 * b + 1]};
        int fz = FROZEN[b] != 0;
        int64_t reason = REASON[b], step_of = STEP_OF[b];
        const int64_t lb = iv[I_LABELS_BATCHED] ? b : 0, cb = iv[I_CTRL_BATCHED] ? b : 0;
        const real *cen = CENTRE + lb * 4 * L, *slo = SLOPE + lb * 4 * L, *wid = WIDTH + lb * 4 * L;
        const real *G = GAINS + cb * 4, *bias = BIAS + cb * 4, *P1b = P1 + cb * 4, *ri = RINV + cb * 8;
        real *thc = THC + cb * 2 * m, *al = ALPHA + cb * 2 * m, *om = OMEGA + cb * 4 * m;
        plant_t pl = {PLANT + (iv[I_PLANT_BATCHED] ? b : 0) * N_PLANT,
                      (real)dv[D_K00], (real)dv[D_K01], (real)dv[D_K10], (real)dv[D_K11],
                      (real)dv[D_KT0], (real)dv[D_KT1], (int)iv[I_DIST], (int)iv[I_PAPER_PRESET]};
        for (int64_t s = 0; s < nsteps; s++) {
            const int64_t k = k0 + s;
            const real *rf = REF + 6 * s;  /* q_d(2), q̇_d(2), q̈_d(2) */
            /* ---- layers 1-2: memberships and rule firing (eqs. 8-9) */
            real x[4] = {q[0] * XS[0], q[1] * XS[1], qd[0] * XS[2], qd[1] * XS[3]};
            for (int dd = 0; dd < 4; dd++)
                for (int64_t l = 0; l < L; l++) {
                    real z = x[dd] - cen[dd * L + l];
                    real gz = z / wid[dd * L + l];
                    mu[dd][l] = IS_SIG[dd * L + l] ? 1 / (1 + exp(-(slo[dd * L + l] * z))) : exp(-gz * gz);
                }
            {   /* ĝ_j = ((μ0 μ1) μ2) μ3 over j = ((i0 L + i1) L + i2) L + i3, the fused order;
                   the partial products are staged after ĝ and f̃ in the work row. */
                real *p01 = g + 2 * m, *p012 = p01 + L * L;
                outer(mu[0], L, mu[1], L, p01, tmin);
                outer(p01, L * L, mu[2], L, p012, tmin);
                outer(p012, L * L * L, mu[3], L, g, tmin);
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
            real e[2][2] = {{q[0] - rf[0], qd[0] - rf[2]}, {q[1] - rf[1], qd[1] - rf[3]}};
            real h[2], Gc[2], Gw[2][2], Aa[2] = {0, 0}, F[2];
            real Sc[2] = {0, 0}, Sw[2][2] = {{0, 0}, {0, 0}}, Sa[2] = {0, 0}, X01 = 0, gg = 0, ff = 0;
            for (int i = 0; i < 2; i++) h[i] = rf[4 + i] - (G[2 * i] * e[i][0] + G[2 * i + 1] * e[i][1]);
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
                    gg = s_gg, Sc[0] = sc0, Sc[1] = sc1, X01 = x01;
                    Sw[0][0] = s00, Sw[0][1] = s01, Sw[1][0] = s10, Sw[1][1] = s11;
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
            if (alpha_live) {
                for (int64_t j = 0; j < m; j++) {
                    real v = g[j] * (1 - g[j]);
                    ft[j] = sqrt(clamp_lo(v, 0));
                }
                for (int i = 0; i < 2; i++) Aa[i] = dot(al + i * m, ft, m);
            }
            for (int i = 0; i < 2; i++) F[i] = alpha_live ? Gc[i] - Aa[i] : Gc[i];
            /* u = D⁻¹ (F + h), NaN where D is singular (FusedLoop._solve) */
            real u[2];
            {
                real Da = Gw[0][0] + bias[0], Db = Gw[0][1] + bias[1], Dc = Gw[1][0] + bias[2],
                     Dd = Gw[1][1] + bias[3];
                int fin = is_finite(Da) && is_finite(Db) && is_finite(Dc) && is_finite(Dd);
                real fro2 = Da * Da + Db * Db + Dc * Dc + Dd * Dd;
                real det = Da * Dd - Db * Dc, adet = fabs(det);
                real disc = fro2 * fro2 - 4 * adet * adet;
                real smax2 = (real)0.5 * (fro2 + sqrt(clamp_lo(disc, 0)));
                int bad = !fin || !(adet / clamp_lo(smax2, tiny) >= rcond);
                real r0 = F[0] + h[0], r1 = F[1] + h[1];
                u[0] = bad ? nan : (Dd * r0 - Db * r1) / det;
                u[1] = bad ? nan : (Da * r1 - Dc * r0) / det;
            }
            int bad_u = !(is_finite(u[0]) && is_finite(u[1])) && !fz;
            int active = !(fz || bad_u);
            if (!active) u[0] = u[1] = 0;
            /* record sample r = k / rec_every: element (b, r) of each robot-major (B, T[, 2]) field */
            const int rec = k % rec_every == 0;
            const int64_t at = b * T_rec + k / rec_every;
            if (rec) {
                real *x;
                x = RQ + 2 * at, x[0] = q[0], x[1] = q[1];
                x = RQD + 2 * at, x[0] = qd[0], x[1] = qd[1];
                x = RQR + 2 * at, x[0] = rf[0], x[1] = rf[1];
                x = RQDR + 2 * at, x[0] = rf[2], x[1] = rf[3];
                x = RU + 2 * at, x[0] = u[0], x[1] = u[1];
                x = RE + 2 * at, x[0] = e[0][0], x[1] = e[1][0];
                x = RED + 2 * at, x[0] = e[0][1], x[1] = e[1][1];
            }
            /* ---- adaptation, eqs. (21)-(25) + discrete projection (FusedLoop._adapt) */
            if (adapt) {
                real sv[2], c[2][4];
                for (int i = 0; i < 2; i++) sv[i] = P1b[2 * i] * e[i][0] + P1b[2 * i + 1] * e[i][1];
                int inside = sv[0] * sv[0] + sv[1] * sv[1] <= d0_sq;
                for (int i = 0; i < 2; i++)
                    for (int kk = 0; kk < 4; kk++) c[i][kk] = (ri[4 * i + kk] * sv[i]) * (real)(!inside);
                if (alpha_live) {
                    ff = dot(ft, ft, m);
                    for (int i = 0; i < 2; i++) Sa[i] = dot(al + i * m, al + i * m, m);
                }
                real cu[2][2], inner[2], sq[2], norm[2], d_m[2], coef[2], a[2], bc[2], ba[2] = {0, 0}, nsq[2];
                for (int i = 0; i < 2; i++) {
                    for (int kk = 0; kk < 2; kk++) cu[i][kk] = c[i][2 + kk] * u[kk];
                    inner[i] = -c[i][0] * Gc[i] + (cu[i][0] * Gw[i][0] + cu[i][1] * Gw[i][1]);
                    sq[i] = Sc[i] + (Sw[i][0] + Sw[i][1]);
                    if (alpha_live) {
                        inner[i] = inner[i] + c[i][1] * Aa[i];
                        sq[i] = sq[i] + Sa[i];
                    }
                    norm[i] = sqrt(sq[i]);
                    real dist = norm[i] - radius;
                    dist = clamp_lo(dist, 0);
                    real r = dist / eps_star;
                    d_m[i] = inner[i] > 0 ? clamp_hi(r, 1) : 0;
                    coef[i] = d_m[i] * inner[i] / clamp_lo(sq[i], tiny);
                    a[i] = 1 - cp * coef[i];
                    bc[i] = -cp * c[i][0];
                    nsq[i] = a[i] * a[i] * Sc[i] + 2 * a[i] * bc[i] * Gc[i] + bc[i] * bc[i] * gg;
                    if (alpha_live) {
                        ba[i] = cp * c[i][1];
                        nsq[i] = nsq[i] + a[i] * a[i] * Sa[i] + 2 * a[i] * ba[i] * Aa[i] + ba[i] * ba[i] * ff;
                    }
                }
                real p[2][2], rr[2][2] = {{0, 0}, {0, 0}}, bw[2][2], nw[2][2];
                for (int i = 0; i < 2; i++)
                    for (int kk = 0; kk < 2; kk++) {
                        if (sym) {  /* (25): ω̇_ik ← ½(ω̇_ik + ω̇_ki) */
                            real X = (i == kk) ? Sw[i][i] : X01;
                            p[i][kk] = 1 - (real)0.5 * cp * coef[i];
                            rr[i][kk] = -(real)0.5 * cp * coef[kk];
                            bw[i][kk] = (real)0.5 * cp * (cu[i][kk] + cu[kk][i]);
                            nw[i][kk] = p[i][kk] * p[i][kk] * Sw[i][kk] + rr[i][kk] * rr[i][kk] * Sw[kk][i]
                                        + bw[i][kk] * bw[i][kk] * gg + 2 * p[i][kk] * rr[i][kk] * X
                                        + 2 * p[i][kk] * bw[i][kk] * Gw[i][kk]
                                        + 2 * rr[i][kk] * bw[i][kk] * Gw[kk][i];
                        } else {
                            p[i][kk] = a[i];
                            bw[i][kk] = cp * cu[i][kk];
                            nw[i][kk] = p[i][kk] * p[i][kk] * Sw[i][kk] + 2 * p[i][kk] * bw[i][kk] * Gw[i][kk]
                                        + bw[i][kk] * bw[i][kk] * gg;
                        }
                    }
                real sq_w[2], scale[2], scale_w[2], tsq[2];
                int keep = active;
                for (int i = 0; i < 2; i++) {
                    sq_w[i] = nw[i][0] + nw[i][1];
                    real ns = nsq[i] + sq_w[i];
                    ns = clamp_lo(ns, 0);
                    if (!is_finite(ns)) keep = 0;
                    real nn = sqrt(ns);
                    real cap = clamp_lo(norm[i], cap0);
                    scale[i] = nn > cap ? cap / clamp_lo(nn, tiny) : 1;
                }
                for (int i = 0; i < 2; i++)
                    scale_w[i] = sym ? min_nan(scale[0], scale[1]) : scale[i];
                if (keep) {
                    for (int i = 0; i < 2; i++) {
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
                    real P00 = scale_w[0] * p[0][0], P01 = scale_w[0] * p[0][1];
                    real P10 = scale_w[1] * p[1][0], P11 = scale_w[1] * p[1][1];
                    real B00 = scale_w[0] * bw[0][0], B01 = scale_w[0] * bw[0][1];
                    real B10 = scale_w[1] * bw[1][0], B11 = scale_w[1] * bw[1][1];
                    real *w00 = om, *w01 = om + m, *w10 = om + 2 * m, *w11 = om + 3 * m;
                    if (sym) {
                        real R00 = scale_w[0] * rr[0][0], R01 = scale_w[0] * rr[0][1];
                        real R10 = scale_w[1] * rr[1][0], R11 = scale_w[1] * rr[1][1];
                        #pragma omp simd
                        for (int64_t j = 0; j < m; j++) {
                            real x00 = w00[j], x01 = w01[j], x10 = w10[j], x11 = w11[j], gj = g[j];
                            w00[j] = x00 * P00 + R00 * x00 + B00 * gj;
                            w01[j] = x01 * P01 + R01 * x10 + B01 * gj;
                            w10[j] = x10 * P10 + R10 * x01 + B10 * gj;
                            w11[j] = x11 * P11 + R11 * x11 + B11 * gj;
                        }
                    } else {
                        #pragma omp simd
                        for (int64_t j = 0; j < m; j++) {
                            real gj = g[j];
                            w00[j] = w00[j] * P00 + B00 * gj;
                            w01[j] = w01[j] * P01 + B01 * gj;
                            w10[j] = w10[j] * P10 + B10 * gj;
                            w11[j] = w11[j] * P11 + B11 * gj;
                        }
                    }
                }
                for (int i = 0; i < 2; i++) {
                    real v = scale[i] * scale[i] * nsq[i] + scale_w[i] * scale_w[i] * sq_w[i];
                    tsq[i] = keep ? clamp_lo(v, 0) : sq[i];
                }
                if (rec) {
                    RDZ[at] = (uint8_t)inside;
                    RPJ[at] = (uint8_t)(d_m[0] > 0 || d_m[1] > 0);
                    RSN[at] = sqrt(sv[0] * sv[0] + sv[1] * sv[1]);
                    real t0 = sqrt(tsq[0]), t1 = sqrt(tsq[1]);
                    RTN[at] = max_nan(t0, t1);
                }
            }
            /* ---- plant: zero-order hold over the substeps, then the divergence check */
            real q1[2] = {q[0], q[1]}, qd1[2] = {qd[0], qd[1]};
            for (int64_t j = 0; j < nsub; j++)
                plant_step(&pl, integrator, q1, qd1, u, SINT + (s * nsub + j) * nstage, dt);
            int bad_x = !(is_finite(q1[0]) && is_finite(q1[1]) && is_finite(qd1[0]) && is_finite(qd1[1]));
            int over = fabs(q1[0]) > q_limit || fabs(q1[1]) > q_limit || fabs(qd1[0]) > qd_limit
                       || fabs(qd1[1]) > qd_limit;
            int64_t nw_reason = bad_x ? DIV_NONFINITE_STATE : over ? DIV_STATE_LIMIT : DIV_NONE;
            if (bad_u) nw_reason = DIV_NONFINITE_TORQUE;
            if (fz) nw_reason = DIV_NONE;
            if (nw_reason > 0) {
                fz = 1;
                reason = nw_reason;
                step_of = k;
            } else if (!fz) {
                q[0] = q1[0], q[1] = q1[1], qd[0] = qd1[0], qd[1] = qd1[1];
            }
        }
        Q[2 * b] = q[0], Q[2 * b + 1] = q[1], QD[2 * b] = qd[0], QD[2 * b + 1] = qd[1];
        FROZEN[b] = (uint8_t)fz, REASON[b] = reason, STEP_OF[b] = step_of;
    }
    return 0;
}
