/* ROS2 and ROS34PW2 on the damped chain: benchmark prototypes, NOT in the kernel (issue 18;
 * docs/tether-model.md, "ROS2 and ROS34PW2 with the artefact modes damped").
 * benchmarks/tether_implicit.py compiles this file, which includes the kernel's kernel.c and
 * adds tether_ros2, tether_ros34pw2 and tether_ros34pw2w (its factorisation kept across
 * steps) beside its integrators; TetherModel's adaptive path calls them in place of
 * tether_adaptive. */
#include "../src/cosim/tether/kernel.c"

/* ---- ROS2: the linearly implicit method, the springs implicit ------------------------
 * Verwer, Spee, Blom & Hundsdorfer (1999), gamma = 1 + 1/sqrt 2:
 *   W k1 = f(t, y),   W k2 = f(t + h, y + h k1) - 2 k1,   y+ = y + h (3 k1 + k2) / 2,
 * W = I - gamma h J; the error estimate y+ - (y + h k1) = h (k1 + k2) / 2 (first order).
 * A W-method: order 2 for any J, L-stable for the exact one. J holds only the stiff part:
 * qj' = vj + ... (dq'/dv = I) and each taut spring's stiffness and damping on its two
 * particles, with P1's rows projected as the constraint does (tau takes the part of the
 * spring force along q1: I - q1 q1^T / (m1 D)). W is then block tridiagonal in 3 x 3
 * blocks, factored once a step and solved twice, in O(n); everything else (gravity,
 * Coriolis, the constraint, B) stays explicit. With the artefact modes damped
 * (segment_damping) neither the stability limit nor the error test sees them. Ported from
 * branch tether-kernel-ros2 (a8bbc02), with two changes: the factorisation is shared by
 * both stages, and J has the q rows' vC column (see ros2_solve). */

/* 3 x 3 row-major: out = inverse of a (a is I plus a positive semi-definite part here). */
static void invert3(const double *a, double *out) {
    double c0 = a[4] * a[8] - a[5] * a[7], c1 = a[5] * a[6] - a[3] * a[8];
    double c2 = a[3] * a[7] - a[4] * a[6], det = a[0] * c0 + a[1] * c1 + a[2] * c2;
    out[0] = c0 / det; out[1] = (a[2] * a[7] - a[1] * a[8]) / det;
    out[2] = (a[1] * a[5] - a[2] * a[4]) / det;
    out[3] = c1 / det; out[4] = (a[0] * a[8] - a[2] * a[6]) / det;
    out[5] = (a[2] * a[3] - a[0] * a[5]) / det;
    out[6] = c2 / det; out[7] = (a[1] * a[6] - a[0] * a[7]) / det;
    out[8] = (a[0] * a[4] - a[1] * a[3]) / det;
}

/* Inlined: called four times a particle a solve, a call each was a third of its cost. */
#if defined(__GNUC__)
#define INLINE static inline __attribute__((always_inline))
#else
#define INLINE static inline
#endif

INLINE void mat3_mul(const double *a, const double *b, double *out) {
    int r, c;
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 3; ++c)
            out[3 * r + c] = a[3 * r] * b[c] + a[3 * r + 1] * b[3 + c] + a[3 * r + 2] * b[6 + c];
}

INLINE void mat3_vec(const double *a, const double *x, double *out) {
    out[0] = a[0] * x[0] + a[1] * x[1] + a[2] * x[2];
    out[1] = a[3] * x[0] + a[4] * x[1] + a[5] * x[2];
    out[2] = a[6] * x[0] + a[7] * x[1] + a[8] * x[2];
}

/* The factored W of one step. For the particles' velocity rows (x_q = r_q + gh x_v):
 *   (I + M^-1 (gh^2 K + gh C)) x_v = r_v - gh M^-1 K r_q,
 * K, C the springs' stiffness and damping matrices (block tridiagonal), P1's row
 * premultiplied by the constraint's projection. Stored: gh S_j (spring j's stiffness
 * block, once for both its rows, which scale it by 1 / m: inv_m), P1's row's gh proj S_1 /
 * m_1 (S1), the inverted pivots, L_j A_{j-1}^-1 and U_j. ws: 37 n doubles. */
typedef struct {
    double *S, *pivot, *G, *U;  /* 9 n each; S's, G's block 0 unused, U's block n - 1 */
    double *inv_m;              /* n */
    double S1[9];
} Factored;

static void ros2_factor(const double *y, int n, const double *m, const double *k, double gh,
                        double *ws, Factored *f) {
    const double *q1 = y + BODY + 3, p[3] = {k[K_P1], k[K_P2], k[K_P3]};
    const double I[3] = {k[K_I1], k[K_I2], k[K_I3]};
    double proj[9], yl[3], D, tmp[9], inv[9];
    int j, r, c;
    f->S = ws; f->pivot = ws + 9 * n; f->G = ws + 18 * n; f->U = ws + 27 * n;
    f->inv_m = ws + 36 * n;
    /* zeroed only where no taut spring writes (a slack spring's blocks, below): zeroing
     * all of ws was 47 000 instructions a step at n = 100, a tenth of the step */
    memset(f->pivot, 0, sizeof(double) * 9 * n);
    memset(f->S1, 0, sizeof f->S1);
    memset(f->U + 9 * (n - 1), 0, sizeof(double) * 9);
    for (j = 0; j < n; ++j) f->inv_m[j] = 1.0 / m[j];
    /* tau's share of a force on P1: a1 = (I - q1 q1^T / (m1 D)) F / m1 */
    cross(p, q1, yl);
    D = dot(q1, q1) * (1.0 / m[0] + 1.0 / k[K_MB])
        + yl[0] * yl[0] / I[0] + yl[1] * yl[1] / I[1] + yl[2] * yl[2] / I[2];
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 3; ++c)
            proj[3 * r + c] = (r == c ? 1.0 : 0.0) - q1[r] * q1[c] / (m[0] * D);
    for (j = 0; j < n; ++j)
        for (r = 0; r < 3; ++r) f->pivot[9 * j + 4 * r] = 1.0;
    /* spring j between a = j - 1 and b = j: its force on a is S (qb - qa) + Dm (vb - va),
     * S = ks [(1 - Ls/d) I + (Ls/d) u u^T], Dm = cs u u^T (zero when slack) */
    for (j = 1; j < n; ++j) {
        const double *qa = y + BODY + PART * (j - 1) + 3, *qb = y + BODY + PART * j + 3;
        double d[3], dist, S[9], W[9], ma = m[j - 1], mb = m[j];
        for (r = 0; r < 3; ++r) d[r] = qb[r] - qa[r];
        dist = sqrt(dot(d, d));
        if (dist - k[K_LS] <= 0.0) {  /* slack: no coupling (S's 0 marks it, see taut_as) */
            memset(f->S + 9 * j, 0, sizeof(double) * 9);
            memset(f->G + 9 * j, 0, sizeof(double) * 9);
            memset(f->U + 9 * (j - 1), 0, sizeof(double) * 9);
            continue;
        }
        for (r = 0; r < 3; ++r) d[r] /= dist;
        for (r = 0; r < 3; ++r)
            for (c = 0; c < 3; ++c) {
                double uu = d[r] * d[c];
                S[3 * r + c] = k[K_KS] * ((r == c ? 1.0 - k[K_LS] / dist : 0.0)
                                          + k[K_LS] / dist * uu);
                W[3 * r + c] = gh * gh * S[3 * r + c] + gh * k[K_CS] * uu;
            }
        for (r = 0; r < 9; ++r) f->S[9 * j + r] = gh * S[r];
        /* row b, column a: the unprojected W (W symmetric in a, b) */
        for (r = 0; r < 9; ++r) {
            f->pivot[9 * j + r] += W[r] / mb;
            f->G[9 * j + r] = -W[r] / mb;  /* L_j for now */
        }
        /* row a, premultiplied by the projection when a is P1 */
        if (j == 1) {
            mat3_mul(proj, W, tmp);
            for (r = 0; r < 9; ++r) W[r] = tmp[r];
            mat3_mul(proj, S, tmp);
            for (r = 0; r < 9; ++r) f->S1[r] = gh * tmp[r] / ma;
        }
        for (r = 0; r < 9; ++r) {
            f->pivot[9 * (j - 1) + r] += W[r] / ma;
            f->U[9 * (j - 1) + r] = -W[r] / ma;       /* row a, column b */
        }
    }
    /* block Thomas: A_j <- A_j - L_j A_{j-1}^-1 U_{j-1}; keep A_j^-1 and L_j A_{j-1}^-1 */
    invert3(f->pivot, inv);
    memcpy(f->pivot, inv, sizeof inv);
    for (j = 1; j < n; ++j) {
        double g[9], prod[9];
        mat3_mul(f->G + 9 * j, f->pivot + 9 * (j - 1), g);
        mat3_mul(g, f->U + 9 * (j - 1), prod);
        for (r = 0; r < 9; ++r) f->pivot[9 * j + r] -= prod[r];
        memcpy(f->G + 9 * j, g, sizeof g);
        invert3(f->pivot + 9 * j, inv);
        memcpy(f->pivot + 9 * j, inv, sizeof inv);
    }
}

/* x = W^-1 r over the full state (x and r may alias); b: 3 n doubles. J's B rows are zero,
 * so x_B = r_B; its q rows hold qj' = vj - vC - ...: dq/dv = I and dq/dvC = -I, so
 * x_q = r_q - gh r_vC + gh x_v. (Without the vC column the q rows carry gamma h^2 vC' into
 * the first-order estimate: vC' is B's frame turning, about 1.7 m/s^2 off LVLH, and that
 * alone set the step.) One pass forward (the r_q term, - gh M^-1 K r_q, and the
 * elimination: b_j is final once spring j + 1's share is in), one back (the pivots, and
 * x written as each b_j is solved: r's particle j is not read after that). */
static void ros2_solve(const Factored *f, const double *r, double *x, int n, double gh,
                       double *b_) {
    /* restrict: b and the factors alias nothing (r and x may alias each other) */
    double *restrict b = b_;
    const double *restrict S = f->S, *restrict G = f->G, *restrict U = f->U;
    const double *restrict pivot = f->pivot, *restrict inv_m = f->inv_m;
    double v[3], w[3], dq[3], rvc[3];
    int j, i;
    for (i = 0; i < 3; ++i) rvc[i] = gh * r[3 + i];
    memmove(x, r, sizeof(double) * BODY);
    /* row 0 (P1, projected): spring 1's share; v keeps spring j's gh S dq for row j */
    v[0] = v[1] = v[2] = 0.0;
    if (n > 1) {
        const double *rq = r + BODY + 3;
        for (i = 0; i < 3; ++i) dq[i] = rq[PART + i] - rq[i];
        mat3_vec(f->S1, dq, w);
        for (i = 0; i < 3; ++i) b[i] = r[BODY + i] + w[i];
        mat3_vec(S + 9, dq, v);
    } else {
        for (i = 0; i < 3; ++i) b[i] = r[BODY + i];
    }
    for (j = 1; j < n; ++j) {
        const double *rv = r + BODY + PART * j, *rq = rv + 3;
        double *bj = b + 3 * j, im = inv_m[j], below[3];
        /* spring j + 1 (between j and j + 1) adds gh S (rq_{j+1} - rq_j) / m_j to row j and
         * takes it / m_{j+1} from row j + 1 (the vC column adds the same to every r_q) */
        for (i = 0; i < 3; ++i) below[i] = v[i];
        if (j + 1 < n) {
            for (i = 0; i < 3; ++i) dq[i] = rq[PART + i] - rq[i];
            mat3_vec(S + 9 * (j + 1), dq, v);
        } else {
            v[0] = v[1] = v[2] = 0.0;
        }
        mat3_vec(G + 9 * j, bj - 3, w);  /* the elimination: b_{j-1} is final */
        for (i = 0; i < 3; ++i) bj[i] = rv[i] - below[i] * im + v[i] * im - w[i];
    }
    for (j = n - 1; j >= 0; --j) {
        double rhs[3], *bj = b + 3 * j, *xv = x + BODY + PART * j;
        const double *rq = r + BODY + PART * j + 3;
        for (i = 0; i < 3; ++i) rhs[i] = bj[i];
        if (j < n - 1) {
            mat3_vec(U + 9 * j, bj + 3, v);  /* b_{j+1} holds x_v now */
            for (i = 0; i < 3; ++i) rhs[i] -= v[i];
        }
        mat3_vec(pivot + 9 * j, rhs, bj);
        for (i = 0; i < 3; ++i) {
            double q = rq[i] - rvc[i] + gh * bj[i];
            xv[i] = bj[i];
            xv[3 + i] = q;
        }
    }
}

/* ROS2 over [t0, t1] with the error control of tether_adaptive: the same arguments (but
 * no method), the same statuses (0 done, 1 not finite, 2 step too small, 3 too many steps),
 * the same norm, the step carried in *h (<= 0: chosen afresh, as after an event), the last
 * step ending exactly on t1. The controller is the plain one of an order-1 estimate:
 * h+ = h / clamp(sqrt(err) / 0.9, 0.2, 5); it keeps no memory between calls, so the state
 * and *h are all a rollback needs. work: 5 dim + 40 n doubles (+ the dense solver's). */
int tether_ros2(double t0, double t1, double *h, const double *tol, double *y, int n,
                const double *m, const double *k, const double *piece, int dense,
                double *work, double *counts) {
    const double rtol = tol[0], atol = tol[1], hmax = tol[2], max_steps = tol[3];
    const double gamma = 1.0 + 1.0 / sqrt(2.0), safe = 0.9, shrink = 0.2, grow = 5.0;
    int dim = BODY + PART * n, i, status = 0, rejected_last = 0;
    double *k1 = work, *k2 = k1 + dim, *yt = k2 + dim, *z = yt + dim, *e = z + dim;
    double *ws = e + dim, *b = ws + 37 * n, *solver = b + 3 * n;
    double t = t0, step = *h, taken = 0.0;
    Factored f;

    if (!(step > 0.0)) {  /* Hairer's first guess for order 2, without the trial: h |f| ~ 0.01 |y| */
        double d0 = rms(y, y, y, dim, rtol, atol), d1;
        derive(dense, t, y, n, m, k, piece, k1, solver);
        counts[2] += 1;
        d1 = rms(k1, y, y, dim, rtol, atol);
        step = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
        step = fmin(step, fmin(hmax, t1 - t0));
    }
    while (t < t1) {
        double wanted = fmin(step, hmax), used = wanted, gh, err, fac;
        int last = 0;
        if (taken >= max_steps) { status = 3; break; }
        if (t + 1.01 * used >= t1) { used = t1 - t; last = 1; }
        if (!(used > 1e-14 * fmax(1.0, fabs(t)))) { status = 2; break; }
        gh = gamma * used;
        ros2_factor(y, n, m, k, gh, ws, &f);
        derive(dense, t, y, n, m, k, piece, k1, solver);
        ros2_solve(&f, k1, k1, n, gh, b);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + used * k1[i];
        derive(dense, t + used, yt, n, m, k, piece, k2, solver);
        for (i = 0; i < dim; ++i) k2[i] -= 2.0 * k1[i];
        ros2_solve(&f, k2, k2, n, gh, b);
        counts[2] += 2;
        for (i = 0; i < dim; ++i) {
            z[i] = y[i] + used * (1.5 * k1[i] + 0.5 * k2[i]);
            e[i] = 0.5 * used * (k1[i] + k2[i]);
        }
        err = rms(e, y, z, dim, rtol, atol);
        taken += 1;
        if (!isfinite(err)) {  /* a stage left the model's range: much smaller */
            counts[1] += 1;
            step = shrink * used;
            rejected_last = 1;
            continue;
        }
        fac = fmax(1.0 / grow, fmin(1.0 / shrink, sqrt(err) / safe));
        if (err <= 1.0) {
            double proposal = used / fac;
            if (rejected_last) proposal = fmin(proposal, used);
            rejected_last = 0;
            renormalise(z, NULL);
            memcpy(y, z, sizeof(double) * dim);
            counts[0] += 1;
            t = last ? t1 : t + used;
            /* a step cut short by t1 says nothing against the step wanted */
            step = (last && proposal >= used) ? fmax(proposal, wanted) : proposal;
            for (i = 0; i < dim; ++i)
                if (!isfinite(y[i])) { status = 1; break; }
            if (status) break;
        } else {
            counts[1] += 1;
            step = used / fac;
            rejected_last = 1;
        }
    }
    *h = step;
    counts[3] = t;
    return status;
}

/* ---- ROS34PW2: a third-order W-method with the same J and solve ------------------------
 * Rang & Angermann (2005), 4 stages, order 3 for any J, embedded order 2, stiffly
 * accurate, in the transformed variables of Hairer & Wanner (II, IV.7.4'), u_i:
 *   (I - gamma h J) u_i = gamma h f(t + alpha_i h, y + sum_j a_ij u_j) + gamma sum_j c_ij u_j,
 *   y+ = y + sum m_i u_i, error sum (m_i - mhat_i) u_i;
 * a = alpha Gamma^-1, c = diag(1/gamma) - Gamma^-1, m = b Gamma^-1 from the paper's
 * alpha, Gamma, b, bhat (computed in double, the roundoff zeros dropped). The controller:
 * h+ = h / clamp(err^(1/3) / 0.9, 0.2, 5); the rest as tether_ros2. work: 8 dim + 40 n. */
static const double W3_GAMMA = 0.43586652150845900;
static const double W3_ALPHA[4] = {0.0, 0.87173304301691801, 0.73157995778885243, 1.0};
static const double W3_A[4][3] = {{0.0, 0.0, 0.0},
                                  {2.0000000000000004, 0.0, 0.0},
                                  {1.4192173174557652, -0.25923221167296978, 0.0},
                                  {4.1847604823191613, -0.28519201735549599, 2.2942803602790423}};
static const double W3_C[4][3] = {{0.0, 0.0, 0.0},
                                  {-4.5885607205580836, 0.0, 0.0},
                                  {-4.1847604823191613, 0.28519201735549599, 0.0},
                                  {-6.3681792001283597, -6.7956209444668367, 2.8700986043310555}};
static const double W3_M[4] = {4.1847604823191631, -0.28519201735549571, 2.2942803602790427,
                               1.0};
static const double W3_MHAT[4] = {3.9070105346711932, 1.1180478778205032, 0.52165023261149102,
                                  0.5};

/* Factorisations done by ros34pw2_run since load: a benchmark's counter (counts[] has the
 * kernel's four entries), read and reset by tether_ros34_factorisations. */
static double ros34_factorisations = 0.0;

double tether_ros34_factorisations(int reset) {
    double out = ros34_factorisations;
    if (reset) ros34_factorisations = 0.0;
    return out;
}

/* Do the springs of y still have the slack pattern f was factored with? (S's first
 * entry: positive for a taut spring, zero for a slack one.) The same test as ros2_factor. */
static int taut_as(const Factored *f, const double *y, int n, const double *k) {
    int j, r;
    for (j = 1; j < n; ++j) {
        const double *qa = y + BODY + PART * (j - 1) + 3, *qb = y + BODY + PART * j + 3;
        double d[3];
        for (r = 0; r < 3; ++r) d[r] = qb[r] - qa[r];
        if ((sqrt(dot(d, d)) - k[K_LS] > 0.0) != (f->S[9 * j] > 0.0)) return 0;
    }
    return 1;
}

/* ROS34PW2 with the factorisation kept across steps (the W-method's licence: order 3 and
 * the embedded order 2 hold for any J). W = I - gamma h J is refactored (J from the step's
 * own y) when any of: it is the call's first step (so a call's result depends only on y
 * and *h: a rollback repeats it bit for bit), gamma h differs in any bit from the
 * factored one, `max_age` steps have used it, or a spring's slack/taut state differs from
 * the factored J's (unless `pattern` is 0). To let h stay bit-equal, an accepted step whose proposal lies in
 * [hold_lo h, hold h] keeps h: up to hold times shorter than the controller would take,
 * or up to 1 / hold_lo longer (its error then up to hold_lo^-3 times the controller's
 * aim, 0.73: still below 1 mostly; the rejections are counted). max_age = 1,
 * hold_lo = hold = 1: a fresh factorisation every step and the controller's own
 * proposal, the first prototype. */
static int ros34pw2_run(double t0, double t1, double *h, const double *tol, double *y, int n,
                        const double *m, const double *k, const double *piece, int dense,
                        double *work, double *counts, int max_age, double hold_lo,
                        double hold, int pattern) {
    const double rtol = tol[0], atol = tol[1], hmax = tol[2], max_steps = tol[3];
    const double safe = 0.9, shrink = 0.2, grow = 5.0;
    int dim = BODY + PART * n, i, j, s, status = 0, rejected_last = 0, age = 0;
    double *u[4], *yt = work + 4 * dim, *z = yt + dim, *e = z + dim, *fs = e + dim;
    double *ws = fs + dim, *b = ws + 37 * n, *solver = b + 3 * n;
    double t = t0, step = *h, taken = 0.0, factored_gh = 0.0;
    double fa[3], fc[4], fm[4], fe[4];
    const double *pa[4];
    Factored f;

    for (s = 0; s < 4; ++s) {
        u[s] = work + s * dim;
        pa[s] = u[s];
        fm[s] = W3_M[s];
        fe[s] = W3_M[s] - W3_MHAT[s];
    }
    if (!(step > 0.0)) {  /* as tether_ros2 */
        double d0 = rms(y, y, y, dim, rtol, atol), d1;
        derive(dense, t, y, n, m, k, piece, fs, solver);
        counts[2] += 1;
        d1 = rms(fs, y, y, dim, rtol, atol);
        step = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
        step = fmin(step, fmin(hmax, t1 - t0));
    }
    while (t < t1) {
        double wanted = fmin(step, hmax), used = wanted, gh, err, fac;
        int last = 0, q;
        if (taken >= max_steps) { status = 3; break; }
        if (t + 1.01 * used >= t1) { used = t1 - t; last = 1; }
        if (!(used > 1e-14 * fmax(1.0, fabs(t)))) { status = 2; break; }
        gh = W3_GAMMA * used;
        if (age == 0 || age >= max_age || gh != factored_gh || (pattern && !taut_as(&f, y, n, k))) {
            ros2_factor(y, n, m, k, gh, ws, &f);
            factored_gh = gh;
            age = 0;
            ros34_factorisations += 1;
        }
        age += 1;
        for (s = 0; s < 4; ++s) {
            /* the term-by-term sums of the first prototype, in accumulate's passes */
            for (q = j = 0; j < s; ++j)
                if (W3_A[s][j] != 0.0) { fa[q] = W3_A[s][j]; pa[q++] = u[j]; }
            if (q) accumulate(yt, y, fa, pa, q, dim);  /* stage 1 evaluates at y itself */
            derive(dense, t + W3_ALPHA[s] * used, q ? yt : y, n, m, k, piece, fs, solver);
            /* gh f + gamma sum c u in one pass (0 + gh f: the bits of gh f) */
            fc[0] = gh;
            pa[0] = fs;
            for (q = 1, j = 0; j < s; ++j)
                if (W3_C[s][j] != 0.0) { fc[q] = W3_GAMMA * W3_C[s][j]; pa[q++] = u[j]; }
            accumulate(fs, NULL, fc, pa, q, dim);
            ros2_solve(&f, fs, u[s], n, gh, b);
        }
        for (s = 0; s < 4; ++s) pa[s] = u[s];
        counts[2] += 4;
        accumulate(z, y, fm, pa, 4, dim);
        accumulate(e, NULL, fe, pa, 4, dim);
        err = rms(e, y, z, dim, rtol, atol);
        taken += 1;
        if (!isfinite(err)) {
            counts[1] += 1;
            step = shrink * used;
            rejected_last = 1;
            continue;
        }
        fac = fmax(1.0 / grow, fmin(1.0 / shrink, cbrt(err) / safe));
        if (err <= 1.0) {
            double proposal = used / fac;
            if (rejected_last) proposal = fmin(proposal, used);
            rejected_last = 0;
            renormalise(z, NULL);
            memcpy(y, z, sizeof(double) * dim);
            counts[0] += 1;
            t = last ? t1 : t + used;
            if (last) step = proposal >= used ? fmax(proposal, wanted) : proposal;
            else step = (proposal >= hold_lo * used && proposal <= hold * used) ? used : proposal;
            for (i = 0; i < dim; ++i)
                if (!isfinite(y[i])) { status = 1; break; }
            if (status) break;
        } else {
            counts[1] += 1;
            step = used / fac;
            rejected_last = 1;
        }
    }
    *h = step;
    counts[3] = t;
    return status;
}

/* The first prototype: a factorisation every step. */
int tether_ros34pw2(double t0, double t1, double *h, const double *tol, double *y, int n,
                    const double *m, const double *k, const double *piece, int dense,
                    double *work, double *counts) {
    return ros34pw2_run(t0, t1, h, tol, y, n, m, k, piece, dense, work, counts, 1, 1.0, 1.0, 1);
}

/* The factorisation kept (ros34pw2_run): at most ros34_age steps, h held within
 * [ros34_hold_lo, ros34_hold] (set by tether_ros34_reuse; constants of a run, so they do
 * not touch reproducibility). */
static int ros34_age = 20;
static double ros34_hold_lo = 0.9, ros34_hold = 1.2;
static int ros34_pattern = 1;  /* 0: no slack-pattern test (for the test that it works) */

void tether_ros34_reuse(int max_age, double hold_lo, double hold, int pattern) {
    ros34_age = max_age;
    ros34_hold_lo = hold_lo;
    ros34_hold = hold;
    ros34_pattern = pattern;
}

int tether_ros34pw2w(double t0, double t1, double *h, const double *tol, double *y, int n,
                     const double *m, const double *k, const double *piece, int dense,
                     double *work, double *counts) {
    return ros34pw2_run(t0, t1, h, tol, y, n, m, k, piece, dense, work, counts, ros34_age,
                        ros34_hold_lo, ros34_hold, ros34_pattern);
}
