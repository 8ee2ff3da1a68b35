/* The tether/spacecraft equations of dynamics.py, compiled for speed.
 *
 * Same state layout, same formulas, same order of operations where it matters; the test
 * tests/test_tether_kernel.py holds this file to the numpy reference. Plain C99, no
 * globals, no allocation: each call works on the caller's arrays, so any number of model
 * instances can share the library.
 *
 * constants[]: mu, mB, I1, I2, I3, p1, p2, p3, k_s, c_s, Ls, kv, kp, M1, M2, M3
 * piece[]:     t0, a, b, c, d   with l(t) = a + b exp(c (t - t0)) + d (t - t0)
 */
#include <math.h>
#include <string.h>

enum { BODY = 13, PART = 6 };
enum { K_MU, K_MB, K_I1, K_I2, K_I3, K_P1, K_P2, K_P3, K_KS, K_CS, K_LS, K_KV, K_KP,
       K_M1, K_M2, K_M3, K_COUNT };

static inline void cross(const double *a, const double *b, double *out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static inline double dot(const double *a, const double *b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static inline void gravity(const double *r, double mu, double *g) {
    double d2 = dot(r, r), d = sqrt(d2), f = -mu / (d2 * d);
    g[0] = f * r[0]; g[1] = f * r[1]; g[2] = f * r[2];
}

static void length_now(const double *piece, double t, double *l, double *ld, double *ldd) {
    double s = t - piece[0], ex = exp(piece[3] * s);
    *l = piece[1] + piece[2] * ex + piece[4] * s;
    *ld = piece[2] * piece[3] * ex + piece[4];
    *ldd = piece[2] * piece[3] * piece[3] * ex;
}

/* Everything but the constraint force: relative velocities (into ydot's q slots),
 * accelerations without tau (into ydot's v slots), body rates. Returns nothing. */
static void free_motion(const double *y, int n, const double *m, const double *k,
                        double *ydot) {
    const double *w = y, *vC = y + 3, *rC = y + 6, *quat = y + 9;
    const double p[3] = {k[K_P1], k[K_P2], k[K_P3]};
    const double I[3] = {k[K_I1], k[K_I2], k[K_I3]};
    double tmp[3], z[3], g[3];
    int j, i;

    /* qj' = vj - vC - w x (p + qj), and gravity - w x vj */
    for (j = 0; j < n; ++j) {
        const double *v = y + BODY + PART * j, *q = v + 3;
        double *vd = ydot + BODY + PART * j, *qd = vd + 3;
        for (i = 0; i < 3; ++i) z[i] = p[i] + q[i];
        cross(w, z, tmp);
        for (i = 0; i < 3; ++i) qd[i] = v[i] - vC[i] - tmp[i];
        for (i = 0; i < 3; ++i) z[i] += rC[i];
        gravity(z, k[K_MU], g);
        cross(w, v, tmp);
        for (i = 0; i < 3; ++i) vd[i] = g[i] - tmp[i];
    }
    /* springs between P(j-1) and Pj: tension only */
    for (j = 1; j < n; ++j) {
        const double *qa = y + BODY + PART * (j - 1) + 3, *qb = y + BODY + PART * j + 3;
        double *va = ydot + BODY + PART * (j - 1), *vb = ydot + BODY + PART * j;
        double d[3], dd[3], dist, stretch, rate, pull;
        for (i = 0; i < 3; ++i) { d[i] = qb[i] - qa[i]; dd[i] = vb[3 + i] - va[3 + i]; }
        dist = sqrt(dot(d, d));
        stretch = dist - k[K_LS];
        if (stretch <= 0.0) continue;
        rate = dot(d, dd) / dist;
        pull = k[K_KS] * stretch + k[K_CS] * rate;
        if (pull <= 0.0) continue;
        pull /= dist;
        for (i = 0; i < 3; ++i) {
            va[i] += pull * d[i] / m[j - 1];
            vb[i] -= pull * d[i] / m[j];
        }
    }
    /* C: gravity - w x vC; B: Euler's equations without tau */
    gravity(rC, k[K_MU], g);
    cross(w, vC, tmp);
    for (i = 0; i < 3; ++i) ydot[3 + i] = g[i] - tmp[i];
    for (i = 0; i < 3; ++i) z[i] = I[i] * w[i];
    cross(w, z, tmp);
    ydot[0] = (k[K_M1] - tmp[0]) / I[0];
    ydot[1] = (k[K_M2] - tmp[1]) / I[1];
    ydot[2] = (k[K_M3] - tmp[2]) / I[2];
    /* kinematics of C and of the attitude quaternion */
    cross(w, rC, tmp);
    for (i = 0; i < 3; ++i) ydot[6 + i] = vC[i] - tmp[i];
    ydot[9] = 0.5 * (-quat[1] * w[0] - quat[2] * w[1] - quat[3] * w[2]);
    ydot[10] = 0.5 * (quat[0] * w[0] + quat[2] * w[2] - quat[3] * w[1]);
    ydot[11] = 0.5 * (quat[0] * w[1] + quat[3] * w[0] - quat[1] * w[2]);
    ydot[12] = 0.5 * (quat[0] * w[2] + quat[1] * w[1] - quat[2] * w[0]);
}

/* The right side G of the stabilised constraint q1.v1' - q1.vC' - y.w' = G. */
static double constraint_rhs(const double *y, int n, const double *k, const double *ydot,
                             double l, double ld, double ldd) {
    const double *w = y, *q1 = y + BODY + 3, *s = ydot + BODY + 3;
    double ws[3], y4 = l - (n - 1) * k[K_LS];
    double e = dot(q1, q1) - y4 * y4;
    double ed = 2.0 * dot(q1, s) - 2.0 * y4 * ld;
    cross(w, s, ws);
    return dot(q1, ws) - dot(s, s) + ld * ld + y4 * ldd - 0.5 * (k[K_KV] * ed + k[K_KP] * e);
}

/* dy/dt by the closed-form elimination of tau; returns tau. */
double tether_derivatives(double t, const double *y, int n, const double *m,
                          const double *k, const double *piece, double *ydot) {
    const double p[3] = {k[K_P1], k[K_P2], k[K_P3]};
    const double I[3] = {k[K_I1], k[K_I2], k[K_I3]};
    const double *q1 = y + BODY + 3;
    double *a1 = ydot + BODY, yl[3], rel[3], l, ld, ldd, G, D, tau, mB = k[K_MB];
    int i;

    length_now(piece, t, &l, &ld, &ldd);
    free_motion(y, n, m, k, ydot);
    G = constraint_rhs(y, n, k, ydot, l, ld, ldd);
    cross(p, q1, yl);
    for (i = 0; i < 3; ++i) rel[i] = a1[i] - ydot[3 + i];
    D = dot(q1, q1) * (1.0 / m[0] + 1.0 / mB)
        + yl[0] * yl[0] / I[0] + yl[1] * yl[1] / I[1] + yl[2] * yl[2] / I[2];
    tau = (dot(q1, rel) - dot(yl, ydot) - G) / D;
    for (i = 0; i < 3; ++i) {
        ydot[i] += tau * yl[i] / I[i];
        ydot[3 + i] += tau * q1[i] / mB;
        a1[i] -= tau * q1[i] / m[0];
    }
    return tau;
}

/* Solve A x = b in place (A row-major, size N), Gaussian elimination, partial pivoting. */
static int solve_dense(double *A, double *b, int N) {
    int r, c, i, piv;
    for (c = 0; c < N; ++c) {
        double best = fabs(A[c * N + c]);
        piv = c;
        for (r = c + 1; r < N; ++r)
            if (fabs(A[r * N + c]) > best) { best = fabs(A[r * N + c]); piv = r; }
        if (best == 0.0) return -1;
        if (piv != c) {
            for (i = 0; i < N; ++i) {
                double tmp = A[c * N + i]; A[c * N + i] = A[piv * N + i]; A[piv * N + i] = tmp;
            }
            double tmp = b[c]; b[c] = b[piv]; b[piv] = tmp;
        }
        for (r = c + 1; r < N; ++r) {
            double f = A[r * N + c] / A[c * N + c];
            if (f == 0.0) continue;
            for (i = c; i < N; ++i) A[r * N + i] -= f * A[c * N + i];
            b[r] -= f * b[c];
        }
    }
    for (r = N - 1; r >= 0; --r) {
        double acc = b[r];
        for (i = r + 1; i < N; ++i) acc -= A[r * N + i] * b[i];
        b[r] = acc / A[r * N + r];
    }
    return 0;
}

/* The same equations with tau from one dense (7 + 3n)-square solve, as a general-purpose
 * multibody code would do it. work needs (7 + 3n)^2 + (7 + 3n) doubles. */
double tether_derivatives_dense(double t, const double *y, int n, const double *m,
                                const double *k, const double *piece, double *ydot,
                                double *work) {
    const double p[3] = {k[K_P1], k[K_P2], k[K_P3]};
    const double I[3] = {k[K_I1], k[K_I2], k[K_I3]};
    const double *q1 = y + BODY + 3;
    int size = 6 + 3 * n, N = size + 1, i, j;
    double *A = work, *b = work + N * N, l, ld, ldd, h[9], mB = k[K_MB];

    length_now(piece, t, &l, &ld, &ldd);
    free_motion(y, n, m, k, ydot);  /* forces / mass, kinematics */
    memset(A, 0, sizeof(double) * N * N);
    for (i = 0; i < 3; ++i) { A[i * N + i] = I[i]; b[i] = I[i] * ydot[i]; }
    for (i = 0; i < 3; ++i) { A[(3 + i) * N + 3 + i] = mB; b[3 + i] = mB * ydot[3 + i]; }
    for (j = 0; j < n; ++j)
        for (i = 0; i < 3; ++i) {
            int r = 6 + 3 * j + i;
            A[r * N + r] = m[j];
            b[r] = m[j] * ydot[BODY + PART * j + i];
        }
    cross(p, q1, h);
    for (i = 0; i < 3; ++i) { h[3 + i] = q1[i]; h[6 + i] = -q1[i]; }
    for (i = 0; i < 9; ++i) { A[i * N + size] = -h[i]; A[size * N + i] = h[i]; }
    b[size] = -constraint_rhs(y, n, k, ydot, l, ld, ldd);
    if (solve_dense(A, b, N) != 0) return NAN;
    for (i = 0; i < 6; ++i) ydot[i] = b[i];
    for (j = 0; j < n; ++j)
        for (i = 0; i < 3; ++i) ydot[BODY + PART * j + i] = b[6 + 3 * j + i];
    return b[size];
}

/* Classical RK4 over [t0, t1] in `steps` equal steps, y updated in place.
 * work: 5 * dim doubles (+ the dense solver's space when dense != 0).
 * Returns 0, or the number of the step (from 1) after which the state stopped being finite. */
int tether_rk4(double t0, double t1, int steps, double *y, int n, const double *m,
               const double *k, const double *piece, int dense, double *work) {
    int dim = BODY + PART * n, s, i;
    double h = (t1 - t0) / steps;
    double *k1 = work, *k2 = k1 + dim, *k3 = k2 + dim, *k4 = k3 + dim, *yt = k4 + dim;
    double *solver = yt + dim;
#define DERIV(T, Y, OUT) (dense ? tether_derivatives_dense(T, Y, n, m, k, piece, OUT, solver) \
                                : tether_derivatives(T, Y, n, m, k, piece, OUT))
    for (s = 0; s < steps; ++s) {
        double t = t0 + s * h, norm;
        DERIV(t, y, k1);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + 0.5 * h * k1[i];
        DERIV(t + 0.5 * h, yt, k2);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + 0.5 * h * k2[i];
        DERIV(t + 0.5 * h, yt, k3);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + h * k3[i];
        DERIV(t + h, yt, k4);
        for (i = 0; i < dim; ++i) y[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        /* keep the attitude quaternion on the unit sphere (it carries no dynamics) */
        norm = sqrt(y[9] * y[9] + y[10] * y[10] + y[11] * y[11] + y[12] * y[12]);
        for (i = 9; i < 13; ++i) y[i] /= norm;
        for (i = 0; i < dim; ++i)
            if (!isfinite(y[i])) return s + 1;
    }
#undef DERIV
    return 0;
}

/* What users look at (model.py's Outputs, computed as frames.py does), in one call:
 * out[0] tension, [1] in-plane angle, [2] out-of-plane angle, [3] constraint error e,
 * [4] unloaded springs, [5..7] roll, pitch, yaw, [8..10] their rates, [11..13] payload in
 * LVLH. work: BODY + PART * n doubles. */
void tether_observe(double t, const double *y, int n, const double *m, const double *k,
                    const double *piece, double *work, double *out) {
    const double *w = y, *vC = y + 3, *rC = y + 6, *q1 = y + BODY + 3;
    const double *qn = y + BODY + PART * (n - 1) + 3;
    double tau, l, ld, ldd, y4, a[3], tmp[3], h[3], zen[3], along[3], nrm[3], omega_l[3];
    double rel[3], d[3], dl[3], rr, hn, c[3][3];
    int i, j, slack = 0;

    tau = tether_derivatives(t, y, n, m, k, piece, work);
    out[0] = tau * sqrt(dot(q1, q1));
    length_now(piece, t, &l, &ld, &ldd);
    y4 = l - (n - 1) * k[K_LS];
    out[3] = dot(q1, q1) - y4 * y4;
    for (j = 1; j < n; ++j) {
        const double *qa = y + BODY + PART * (j - 1) + 3, *qb = y + BODY + PART * j + 3;
        for (i = 0; i < 3; ++i) tmp[i] = qb[i] - qa[i];
        if (sqrt(dot(tmp, tmp)) - k[K_LS] <= 0.0) ++slack;
    }
    out[4] = slack;
    /* LVLH axes in b: zenith, along-track, normal */
    rr = sqrt(dot(rC, rC));
    cross(rC, vC, h);
    hn = sqrt(dot(h, h));
    for (i = 0; i < 3; ++i) { zen[i] = rC[i] / rr; nrm[i] = h[i] / hn; }
    cross(nrm, zen, along);
    /* LVLH rate from r, v and C's inertial acceleration a = vC' + w x vC */
    cross(w, vC, tmp);
    for (i = 0; i < 3; ++i) a[i] = work[3 + i] + tmp[i];
    for (i = 0; i < 3; ++i)
        omega_l[i] = nrm[i] * hn / (rr * rr) + zen[i] * rr * dot(a, nrm) / hn;
    for (i = 0; i < 3; ++i) rel[i] = w[i] - omega_l[i];
    /* C = axes^T (v_b = C v_lvlh): column j of C is LVLH axis j in b */
    for (i = 0; i < 3; ++i) { c[i][0] = zen[i]; c[i][1] = along[i]; c[i][2] = nrm[i]; }
    out[6] = atan2(c[0][1], c[0][0]);                                   /* pitch */
    out[5] = -asin(c[0][2] > 1.0 ? 1.0 : (c[0][2] < -1.0 ? -1.0 : c[0][2])); /* roll */
    out[7] = atan2(c[1][2], c[2][2]);                                   /* yaw */
    out[8] = rel[1]; out[9] = rel[2]; out[10] = rel[0];
    /* C -> payload in LVLH */
    for (i = 0; i < 3; ++i) d[i] = k[K_P1 + i] + qn[i];
    dl[0] = dot(zen, d); dl[1] = dot(along, d); dl[2] = dot(nrm, d);
    out[1] = atan2(dl[1], -dl[0]);
    out[2] = atan2(dl[2], sqrt(dl[0] * dl[0] + dl[1] * dl[1]));
    for (i = 0; i < 3; ++i) out[11 + i] = dl[i];
}
