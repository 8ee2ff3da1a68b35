/* The tether/spacecraft equations of dynamics.py, compiled for speed.
 *
 * Same state layout, same formulas, same order of operations where it matters; the test
 * tests/test_tether_kernel.py holds this file to the numpy reference. Plain C99, no
 * globals, no allocation: each call works on the caller's arrays, so any number of model
 * instances can share the library.
 *
 * constants[]: mu, mB, I1, I2, I3, p1, p2, p3, k_s, c_s, Ls, kv, kp, M1, M2, M3
 * piece[]:     t0, a, b, c, d   with l(t) = a + b exp(c (t - t0)) + d (t - t0)
 *
 * Integrators: tether_rk4 (fixed step, the reference), tether_adaptive (the embedded
 * pairs DOPRI5 and DOP853 with error control) and tether_rosenbrock (a W-method with the
 * springs implicit, for a damped chain); docs/tether-model.md, Integrator. All integrate
 * one smooth stretch: the caller stops them at every event.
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

static double derive(int dense, double t, const double *y, int n, const double *m,
                     const double *k, const double *piece, double *out, double *solver) {
    return dense ? tether_derivatives_dense(t, y, n, m, k, piece, out, solver)
                 : tether_derivatives(t, y, n, m, k, piece, out);
}

/* The attitude quaternion back on the unit sphere (it carries no dynamics); the same
 * factor on its rate when one is given (the FSAL stage belongs to the normalised state). */
static void renormalise(double *y, double *ydot) {
    double norm = sqrt(y[9] * y[9] + y[10] * y[10] + y[11] * y[11] + y[12] * y[12]);
    int i;
    for (i = 9; i < 13; ++i) {
        y[i] /= norm;
        if (ydot) ydot[i] /= norm;
    }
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
    for (s = 0; s < steps; ++s) {
        double t = t0 + s * h;
        derive(dense, t, y, n, m, k, piece, k1, solver);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + 0.5 * h * k1[i];
        derive(dense, t + 0.5 * h, yt, n, m, k, piece, k2, solver);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + 0.5 * h * k2[i];
        derive(dense, t + 0.5 * h, yt, n, m, k, piece, k3, solver);
        for (i = 0; i < dim; ++i) yt[i] = y[i] + h * k3[i];
        derive(dense, t + h, yt, n, m, k, piece, k4, solver);
        for (i = 0; i < dim; ++i) y[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
        renormalise(y, NULL);
        for (i = 0; i < dim; ++i)
            if (!isfinite(y[i])) return s + 1;
    }
    return 0;
}

/* The weighted sum of squares of the error controller (Hairer, Norsett & Wanner I, II.4):
 * sum_i (e_i / (atol + rtol max(|y_i|, |z_i|)))^2 over the whole state, except that a
 * particle's velocity counts relative to C's (e_vj - e_vC, scaled by |vj - vC|): the
 * inertial 7.5 km/s would otherwise let rtol swallow the tether's own motion (mm/s).
 * e3 (may be NULL): a second error on the same scale, its sum into *sum3 (one pass for
 * DOP853's two estimates). Loops by body and particle, no index arithmetic per element. */
/* One component's share: (e / scale)^2 for the error e and, when e3, for e3 on the same
 * scale. fmax without the libm call: the same for these finite, non-negative values. */
static inline void add_scaled(double ei, double e3i, double yi, double zi, double rtol,
                              double atol, int both, double *sum, double *sum3) {
    const double scale = atol + rtol * (yi >= zi ? yi : zi);
    double r = ei / scale;
    *sum += r * r;
    if (both) { r = e3i / scale; *sum3 += r * r; }
}

static double scaled_squares(const double *e, const double *e3, const double *y,
                             const double *z, int dim, double rtol, double atol,
                             double *sum3) {
    double sum = 0.0, sum_3 = 0.0;
    const int both = e3 != NULL;
    int i, slot;
    for (i = 0; i < BODY; ++i)
        add_scaled(e[i], both ? e3[i] : 0.0, fabs(y[i]), fabs(z[i]), rtol, atol, both, &sum,
                   &sum_3);
    for (; i < dim; i += PART)
        for (slot = 0; slot < PART; ++slot) {
            const int at = i + slot, c = 3 + slot;
            if (slot < 3)  /* vj relative to vC */
                add_scaled(e[at] - e[c], both ? e3[at] - e3[c] : 0.0, fabs(y[at] - y[c]),
                           fabs(z[at] - z[c]), rtol, atol, both, &sum, &sum_3);
            else
                add_scaled(e[at], both ? e3[at] : 0.0, fabs(y[at]), fabs(z[at]), rtol, atol,
                           both, &sum, &sum_3);
        }
    if (sum3) *sum3 = sum_3;
    return sum;
}

static double rms(const double *e, const double *y, const double *z, int dim, double rtol,
                  double atol) {
    return sqrt(scaled_squares(e, NULL, y, z, dim, rtol, atol, NULL) / dim);
}

/* out = base + sum_q f[q] p[q] (base NULL: 0 + ...), the terms added left to right in q's
 * order, so the result has the bits of the term-by-term loop it replaces; up to four terms
 * a pass over the state (register-held factors, one store per element and pass). */
/* Vectorised by GCC beyond -O2's cheap model (clang does at -O2), and on x86-64 Linux also
 * built for AVX2, chosen at load time where the CPU has it: lane by lane the same IEEE
 * operations (no fused multiply-add: C99 mode contracts nothing), so the same bits on
 * every path. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define VECTORISED                                                                         \
    __attribute__((optimize("tree-vectorize", "vect-cost-model=dynamic"),                  \
                   target_clones("avx2", "default")))
#elif defined(__GNUC__) && !defined(__clang__)
#define VECTORISED __attribute__((optimize("tree-vectorize", "vect-cost-model=dynamic")))
#else
#define VECTORISED
#endif
/* Written in GCC's vector extension (row_sum, pair_squares): four doubles a value, two
 * SSE2 halves on the default path, one AVX2 register in the avx2 clone; lane by lane the
 * same IEEE operations, so the same bits on both. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define CLONED __attribute__((target_clones("avx2", "default")))
#else
#define CLONED
#endif
#if defined(__GNUC__)
typedef double V4 __attribute__((vector_size(32)));
typedef long long V4I __attribute__((vector_size(32)));
/* an unaligned load (a macro: a function returning V4 would change the psABI) */
#define LOAD4(v, p) memcpy(&(v), (p), sizeof(V4))
#endif
VECTORISED
static void accumulate(double *out, const double *base, const double *f,
                       const double *const *p, int count, int dim) {
    int q = 0, i;
    if (count == 0) {
        if (base != out) {
            if (base) memcpy(out, base, sizeof(double) * dim);
            else memset(out, 0, sizeof(double) * dim);
        }
        return;
    }
    for (; q < count; q += 4) {
        const double *b = q == 0 ? base : out, *p0 = p[q];
        const double f0 = f[q];
        switch (count - q) {
        case 1:
            if (b) for (i = 0; i < dim; ++i) out[i] = b[i] + f0 * p0[i];
            else for (i = 0; i < dim; ++i) out[i] = 0.0 + f0 * p0[i];
            break;
        case 2: {
            const double f1 = f[q + 1], *p1 = p[q + 1];
            if (b) for (i = 0; i < dim; ++i) out[i] = b[i] + f0 * p0[i] + f1 * p1[i];
            else for (i = 0; i < dim; ++i) out[i] = 0.0 + f0 * p0[i] + f1 * p1[i];
            break;
        }
        case 3: {
            const double f1 = f[q + 1], *p1 = p[q + 1], f2 = f[q + 2], *p2 = p[q + 2];
            if (b)
                for (i = 0; i < dim; ++i)
                    out[i] = b[i] + f0 * p0[i] + f1 * p1[i] + f2 * p2[i];
            else
                for (i = 0; i < dim; ++i)
                    out[i] = 0.0 + f0 * p0[i] + f1 * p1[i] + f2 * p2[i];
            break;
        }
        default: {
            const double f1 = f[q + 1], *p1 = p[q + 1], f2 = f[q + 2], *p2 = p[q + 2];
            const double f3 = f[q + 3], *p3 = p[q + 3];
            if (b)
                for (i = 0; i < dim; ++i)
                    out[i] = b[i] + f0 * p0[i] + f1 * p1[i] + f2 * p2[i] + f3 * p3[i];
            else
                for (i = 0; i < dim; ++i)
                    out[i] = 0.0 + f0 * p0[i] + f1 * p1[i] + f2 * p2[i] + f3 * p3[i];
        }
        }
    }
}

/* A tableau row without its zeros (DOP853's rows are mostly zeros): the stages it uses. */
typedef struct {
    int count, stage[16];
    double coefficient[16];
} Row;

static void sparse_row(const double *c, int count, Row *row) {
    int j;
    row->count = 0;
    for (j = 0; j < count; ++j)
        if (c[j] != 0.0) {
            row->stage[row->count] = j;
            row->coefficient[row->count++] = c[j];
        }
}

/* out = base + h sum_q c_q K_{j_q} over a row (base NULL: 0 + ...), the terms added left to
 * right in q's order, so with accumulate's bits, for the embedded pairs. Their output is
 * never one of the terms (ROS34PW2 calls accumulate with it among them). One pass over the
 * state for the whole row (up to ROW_MAX terms, DOP853's longest; a longer row in
 * accumulate's passes), four elements at a time in GCC's vector extension, the factors broadcast
 * once into registers and each stage's load folded into its multiply: two instructions a
 * term and chunk of four (the vectoriser's passes of four terms, with a store and reload of
 * out a pass, cost 1.3 instructions a term and element; eight terms a pass spilled). */
enum { ROW_MAX = 9 };
#if defined(__GNUC__)
/* elements i to i + 3 of a row_pass */
static inline __attribute__((always_inline)) void row_chunk(
    double *restrict out, const double *restrict base, const double *restrict const *p,
    const V4 *fv, const int count, int i) {
    V4 acc, k;
    int q;
    if (base) LOAD4(acc, base + i);
    else acc = (V4){0.0, 0.0, 0.0, 0.0};
#pragma GCC unroll 16
    for (q = 0; q < ROW_MAX; ++q)
        if (q < count) {
            LOAD4(k, p[q] + i);
            acc += fv[q] * k;
        }
    memcpy(out + i, &acc, sizeof acc);
}
static inline __attribute__((always_inline)) void row_pass(
    double *restrict out, const double *restrict base, const Row *row, double h,
    double *const *K, const int count, const int dim) {
    const double *restrict p[ROW_MAX] = {NULL};  /* (zeros for -Wmaybe-uninitialized) */
    V4 fv[ROW_MAX] = {{0.0}};
    int i, q;
#pragma GCC unroll 16
    for (q = 0; q < ROW_MAX; ++q)
        if (q < count) {
            const double c = h * row->coefficient[q];
            p[q] = K[row->stage[q]];
            fv[q] = (V4){c, c, c, c};
        }
    for (i = 0; i + 4 <= dim; i += 4) row_chunk(out, base, p, fv, count, i);
    /* the last dim % 4 as the chunk that ends on dim, overlapping the one before: its
     * shared elements computed again by the same operations, the same bits stored twice
     * (no scalar tail; dim >= 4: the body alone is 13) */
    if (i < dim) row_chunk(out, base, p, fv, count, dim - 4);
}
#define ROW_CASE(N)                                                                        \
    case N:                                                                                \
        if (base) row_pass(out, base, row, h, K, N, dim);                                  \
        else row_pass(out, NULL, row, h, K, N, dim);                                       \
        break;
#define ROW_CASES                                                                          \
    ROW_CASE(1) ROW_CASE(2) ROW_CASE(3) ROW_CASE(4) ROW_CASE(5) ROW_CASE(6) ROW_CASE(7)    \
    ROW_CASE(8) ROW_CASE(9)
CLONED
static void row_sum(double *restrict out, const double *restrict base, const Row *row,
                    double h, double *const *K, int dim) {
    const double *p[16];
    double f[16];
    int q;
    if (row->count == 0) {  /* as accumulate: the base itself */
        if (base) memcpy(out, base, sizeof(double) * dim);
        else memset(out, 0, sizeof(double) * dim);
        return;
    }
    if (row->count <= ROW_MAX) {  /* every row of both pairs: one pass, no loop around */
        switch (row->count) { ROW_CASES }
        return;
    }
    /* longer rows in accumulate's passes (out the next pass's base, which row_pass's
     * overlapping last chunk cannot take): the terms in the same order, the same bits */
    for (q = 0; q < row->count; ++q) {
        f[q] = h * row->coefficient[q];
        p[q] = K[row->stage[q]];
    }
    accumulate(out, base, f, p, row->count, dim);
}
#undef ROW_CASES
#undef ROW_CASE
#else
/* out = base + h sum_q c_q K_{j_q} over a row (base NULL: 0 + ...), in accumulate's passes,
 * order and bits, for the embedded pairs. Their output is never one of the terms (ROS34PW2
 * calls accumulate with it among them), so the loops are restrict and GCC drops the
 * overlap tests it puts before each pass; h c_q is formed here, not listed first. */
#define ROW_PASS(B)                                                                       \
    switch (left) {                                                                        \
    case 1:                                                                                \
        for (i = 0; i < dim; ++i) out[i] = B + f0 * p0[i];                                 \
        break;                                                                             \
    case 2:                                                                                \
        for (i = 0; i < dim; ++i) out[i] = B + f0 * p0[i] + f1 * p1[i];                    \
        break;                                                                             \
    case 3:                                                                                \
        for (i = 0; i < dim; ++i) out[i] = B + f0 * p0[i] + f1 * p1[i] + f2 * p2[i];       \
        break;                                                                             \
    default:                                                                               \
        for (i = 0; i < dim; ++i)                                                          \
            out[i] = B + f0 * p0[i] + f1 * p1[i] + f2 * p2[i] + f3 * p3[i];                \
    }
static void row_sum(double *restrict out, const double *restrict base, const Row *row,
                    double h, double *const *K, int dim) {
    int q, i;
    if (row->count == 0) {  /* as accumulate: the base itself */
        if (base) memcpy(out, base, sizeof(double) * dim);
        else memset(out, 0, sizeof(double) * dim);
    }
    for (q = 0; q < row->count; q += 4) {
        const int left = row->count - q;
        const double *restrict p0 = K[row->stage[q]], *restrict p1 = p0, *restrict p2 = p0;
        const double *restrict p3 = p0;
        const double f0 = h * row->coefficient[q];
        double f1 = 0.0, f2 = 0.0, f3 = 0.0;
        if (left > 1) { p1 = K[row->stage[q + 1]]; f1 = h * row->coefficient[q + 1]; }
        if (left > 2) { p2 = K[row->stage[q + 2]]; f2 = h * row->coefficient[q + 2]; }
        if (left > 3) { p3 = K[row->stage[q + 3]]; f3 = h * row->coefficient[q + 3]; }
        if (q > 0) { ROW_PASS(out[i]) }
        else if (base) { ROW_PASS(base[i]) }
        else { ROW_PASS(0.0) }
    }
}
#undef ROW_PASS
#endif

/* The new solution and both error estimates, where the three rows use the same stages and
 * not the last (DOP853: 0 and 5 to 11): z = y + h b.K, e = h e5.K, e3 = h e3.K, each with
 * row_sum's order and bits; for DOP853's eight terms one pass each, in one call (three
 * outputs in one pass of four terms would need 12 factors, 4 stages and 3 sums: 19 of
 * AVX2's 16 registers). */
CLONED
static void final_sums(double *restrict z, double *restrict e, double *restrict e3,
                       const double *restrict y, const Row *rows, const Row *b, double h,
                       double *const *K, int dim) {
#if defined(__GNUC__)
    if (b->count == 8) {
        row_pass(z, y, b, h, K, 8, dim);
        row_pass(e, NULL, &rows[0], h, K, 8, dim);
        row_pass(e3, NULL, &rows[1], h, K, 8, dim);
        return;
    }
#endif
    row_sum(z, y, b, h, K, dim);
    row_sum(e, NULL, &rows[0], h, K, dim);
    row_sum(e3, NULL, &rows[1], h, K, dim);
}

/* Whether final_sums applies: rows[0], rows[1] (the errors) and b with the same stages, a
 * multiple of four of them, none the last stage (its f(z) is not yet there). */
static int fusable(const Row *rows, const Row *b, int stages, int has_e3) {
    int q;
    if (!has_e3 || b->count == 0 || b->count % 4 != 0 || rows[0].count != b->count
        || rows[1].count != b->count)
        return 0;
    for (q = 0; q < b->count; ++q)
        if (rows[0].stage[q] != b->stage[q] || rows[1].stage[q] != b->stage[q]
            || b->stage[q] == stages - 1)
            return 0;
    return 1;
}

/* An explicit embedded pair: `stages` stages, the last one at t + h on the new solution
 * (first same as last), a[stages][stages - 1] (its last row b), c[stages - 1]. The error is
 * h sum_j e_j k_j over all the stages; DOP853 adds a third-order estimate e3 and combines
 * the two as Hairer's dop853.f does. `order`: of the error estimate (k = order + 1 in
 * the controller's exponents); beta: the PI controller's, 0.04 for both (Hairer's dop853.f
 * uses 0: on the note's 6 h run that rejected 22 % of the steps, 0.04 rejects 5 %), which
 * also sets a rejected step's retry, 0.9 err^-(1/k - 0.75 beta), for both controllers;
 * h211b: the accepted steps' controller, Soderlind's H211b (1) or the PI rule (0). */
typedef struct {
    int stages;
    const double *a, *c, *e, *e3;
    double order, beta;
    int h211b;
} Pair;

/* Dormand & Prince (1980), HNW I, Table II.5.2. Row 6 of DP_A is b. */
static const double DP_C[6] = {0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0};
static const double DP_A[7][6] = {
    {0},
    {0.2},
    {3.0 / 40.0, 9.0 / 40.0},
    {44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0},
    {19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0},
    {9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0},
    {35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0}};
/* b5 - b4, the embedded error estimate's weights */
static const double DP_E[7] = {71.0 / 57600.0, 0.0, -71.0 / 16695.0, 71.0 / 1920.0,
                               -17253.0 / 339200.0, 22.0 / 525.0, -1.0 / 40.0};

/* DOP853 (Hairer, Norsett & Wanner I, II.10; Hairer's dop853.f), the coefficients
 * transcribed from scipy.integrate._ivp.dop853_coefficients (shortest round-trip
 * decimal of each double). Row 12 of D8_A is b. */
static const double D8_C[12] = {
    0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726,
    0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6,
    0.8571428571428571, 1.0};
static const double D8_A[13][12] = {
    {
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {
        0.05260015195876773, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {
        0.0197250569845379, 0.0591751709536137, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 0.0},
    {
        0.02958758547680685, 0.0, 0.08876275643042054, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 0.0},
    {
        0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0},
    {
        0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {
        0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0},
    {
        0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328,
        -0.015319437748624402, 0.008273789163814023, 0.0, 0.0, 0.0, 0.0, 0.0},
    {
        0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726,
        27.59209969944671, 20.154067550477894, -43.48988418106996, 0.0, 0.0, 0.0, 0.0},
    {
        0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843,
        21.230051448181193, 15.279233632882423, -33.28821096898486, -0.020331201708508627,
        0.0, 0.0, 0.0},
    {
        -0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295,
        -8.149787010746927, -18.52006565999696, 22.739487099350505, 2.4936055526796523,
        -3.0467644718982196, 0.0, 0.0},
    {
        2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625,
        -17.9589318631188, 27.94888452941996, -2.8589982771350235, -8.87285693353063,
        12.360567175794303, 0.6433927460157636, 0.0},
    {
        0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
        -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034,
        0.04471061572777259},
};
static const double D8_E3[13] = {
    -0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034,
    0.02265179219836082, 0.0};
static const double D8_E5[13] = {
    0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502,
    1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571,
    -0.022355307863886294, 0.0};

/* DOPRI5 keeps the PI rule: with H211b the note's 6 h run at 1e-11 took 4.7 % more
 * evaluations (docs/tether-model.md, DOP853 on the note's case) */
static const Pair PAIRS[2] = {
    {7, &DP_A[0][0], DP_C, DP_E, NULL, 4.0, 0.04, 0},
    {13, &D8_A[0][0], D8_C, D8_E5, D8_E3, 7.0, 0.04, 1},
};
enum { MAX_STAGES = 13 };

/* Hairer's starting step (HNW I, II.4): h with h^(p+1) |f'| about the tolerance, after one
 * explicit Euler trial; at most hmax and the span. f0 holds f(t, y); trial, f1: dim each. */
static double starting_step(const Pair *pair, double t, const double *y, const double *f0,
                            int dim, double rtol, double atol, double hmax, double span,
                            int n, const double *m, const double *k, const double *piece,
                            int dense, double *trial, double *f1, double *solver,
                            double *evaluations) {
    double d0 = rms(y, y, y, dim, rtol, atol), d1 = rms(f0, y, y, dim, rtol, atol), d2, h1;
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    int i;
    h0 = fmin(h0, fmin(hmax, span));
    for (i = 0; i < dim; ++i) trial[i] = y[i] + h0 * f0[i];
    derive(dense, t + h0, trial, n, m, k, piece, f1, solver);
    *evaluations += 1;
    for (i = 0; i < dim; ++i) f1[i] -= f0[i];
    d2 = rms(f1, y, y, dim, rtol, atol) / h0;
    h1 = fmax(d1, d2) <= 1e-15 ? fmax(1e-6, 1e-3 * h0)
                               : pow(0.01 / fmax(d1, d2), 1.0 / (pair->order + 1.0));
    return fmin(fmin(100.0 * h0, h1), fmin(hmax, span));
}

/* The embedded pairs' norm: scaled_squares' sums (the same components, vj relative to vC)
 * with its bits. The squares four components at a time in GCC's vector extension (the
 * scalar loop's 26 instructions a component were 0.18 G of the note's 6 h at DOP853), each
 * chunk into a buffer, then added one by one in scaled_squares' order: summed in four lanes
 * instead, the last place of the error moves, and so does every step after (the energy
 * drift at one tolerance, 1e-8, went from 1.3e-4 J to 6.8e-4 and 9.5e-4 J with it: a draw,
 * which is why the drift tests take medians over 32 tolerances). The state from
 * element 12 on has the period of 12 elements, three chunks of four: [q3 v v v],
 * [q q q v], [v v q q] (q3 the quaternion's last, then P1, P2, ...); each chunk subtracts
 * C's velocity in its v lanes (x - 0 is x, bit for bit). e3 NULL: one sum. */
#if defined(__GNUC__)

/* One chunk of four components from i, into the buffer at lane `at`: each array less its
 * SUB (C's velocity in the v lanes, or 0), divided by atol + rtol max(|y|, |z|), squared. */
#define NORM_CHUNK(i, at, SE, S3, SY, SZ)                                                  \
    do {                                                                                   \
        V4 ev_, fv_, yv_, zv_, scale_;                                                     \
        V4I ya_, za_, larger_;                                                             \
        LOAD4(ev_, e + (i));                                                               \
        LOAD4(fv_, f + (i));                                                               \
        LOAD4(yv_, y + (i));                                                               \
        LOAD4(zv_, z + (i));                                                               \
        ev_ -= (SE);                                                                       \
        fv_ -= (S3);                                                                       \
        ya_ = (V4I)(yv_ - (SY)) & magnitude;                                               \
        za_ = (V4I)(zv_ - (SZ)) & magnitude;                                               \
        larger_ = (V4)ya_ >= (V4)za_; /* all ones where |y| >= |z| */                      \
        scale_ = atol + rtol * (V4)((ya_ & larger_) | (za_ & ~larger_));                   \
        ev_ /= scale_;                                                                     \
        fv_ /= scale_;                                                                     \
        ev_ *= ev_;                                                                        \
        fv_ *= fv_;                                                                        \
        memcpy(square + (at), &ev_, sizeof ev_);                                           \
        memcpy(square3 + (at), &fv_, sizeof fv_);                                          \
    } while (0)
/* the buffer's first `count` squares added to the sums in order (scaled_squares' order) */
#define NORM_ADD(count)                                                                    \
    do {                                                                                   \
        int j_;                                                                            \
        for (j_ = 0; j_ < (count); ++j_) {                                                 \
            sum += square[j_];                                                             \
            sum_3 += square3[j_];                                                          \
        }                                                                                  \
    } while (0)

/* C's velocity (x[3], x[4], x[5]) in the v lanes of the period's three chunks: [0 c0 c1 c2],
 * [0 0 0 c0], [c1 c2 0 0], each an unaligned load masked */
#define RELATIVE_TO_C(x, s0, s1, s2)                                                       \
    do {                                                                                   \
        LOAD4(s0, (x) + 2);                                                                \
        LOAD4(s1, (x));                                                                    \
        LOAD4(s2, (x) + 4);                                                                \
        s0 = (V4)((V4I)s0 & keep0);                                                        \
        s1 = (V4)((V4I)s1 & keep1);                                                        \
        s2 = (V4)((V4I)s2 & keep2);                                                        \
    } while (0)

CLONED
static double pair_squares(const double *e, const double *e3, const double *y,
                           const double *z, int dim, double rtol, double atol, double *sum3) {
    const long long all = -1LL, mag = 0x7fffffffffffffffLL;
    const V4I magnitude = {mag, mag, mag, mag}, keep0 = {0, all, all, all};
    const V4I keep1 = {0, 0, 0, all}, keep2 = {all, all, 0, 0};
    const V4 none = {0.0, 0.0, 0.0, 0.0};
    const double *f = e3 ? e3 : e;
    V4 se0, se1, se2, s30, s31, s32, sy0, sy1, sy2, sz0, sz1, sz2;
    double sum = 0.0, sum_3 = 0.0, square[12], square3[12];
    int i;
    RELATIVE_TO_C(e, se0, se1, se2);
    RELATIVE_TO_C(f, s30, s31, s32);
    RELATIVE_TO_C(y, sy0, sy1, sy2);
    RELATIVE_TO_C(z, sz0, sz1, sz2);
    NORM_CHUNK(0, 0, none, none, none, none);  /* the body's first 12 (dim >= 19) */
    NORM_CHUNK(4, 4, none, none, none, none);
    NORM_CHUNK(8, 8, none, none, none, none);
    NORM_ADD(12);
    for (i = 12; i + 12 <= dim; i += 12) {  /* two particles */
        NORM_CHUNK(i, 0, se0, s30, sy0, sz0);
        NORM_CHUNK(i + 4, 4, se1, s31, sy1, sz1);
        NORM_CHUNK(i + 8, 8, se2, s32, sy2, sz2);
        NORM_ADD(12);
    }
    if (i + 4 <= dim) {
        NORM_CHUNK(i, 0, se0, s30, sy0, sz0);
        NORM_ADD(4);
        i += 4;
    }
    if (i + 4 <= dim) {
        NORM_CHUNK(i, 0, se1, s31, sy1, sz1);
        NORM_ADD(4);
        i += 4;
    }
    for (; i < dim; ++i) {  /* the last dim % 4, one by one */
        const int slot = i < BODY ? PART : (i - BODY) % PART, ci = slot < 3 ? 3 + slot : -1;
        add_scaled(ci < 0 ? e[i] : e[i] - e[ci], ci < 0 ? f[i] : f[i] - f[ci],
                   fabs(ci < 0 ? y[i] : y[i] - y[ci]), fabs(ci < 0 ? z[i] : z[i] - z[ci]),
                   rtol, atol, 1, &sum, &sum_3);
    }
    if (sum3) *sum3 = sum_3;
    return sum;
}
#undef NORM_CHUNK
#undef NORM_ADD
#undef RELATIVE_TO_C
#else
static double pair_squares(const double *e, const double *e3, const double *y,
                           const double *z, int dim, double rtol, double atol, double *sum3) {
    return scaled_squares(e, e3, y, z, dim, rtol, atol, sum3);
}
#endif

/* The error of a step of length h, in units of the tolerance (accept when <= 1). */
static double step_error(const Pair *pair, const Row *rows, double *const *K, double h,
                         const double *y, const double *z, int dim, double rtol, double atol,
                         double *e, double *e3, int summed) {
    double s5, s3;
    if (!summed) row_sum(e, NULL, &rows[0], h, K, dim);  /* summed: by final_sums */
    if (!pair->e3) return sqrt(pair_squares(e, NULL, y, z, dim, rtol, atol, NULL) / dim);
    if (!summed) row_sum(e3, NULL, &rows[1], h, K, dim);
    s5 = pair_squares(e, e3, y, z, dim, rtol, atol, &s3);
    if (s5 == 0.0 && s3 == 0.0) return 0.0;
    return s5 / sqrt((s5 + 0.01 * s3) * dim);
}

/* A spring's stretch |qb - qa| - Ls and its rate, from the state y and its derivative f. */
static void stretch_of(const double *y, const double *f, int j, double Ls, double *s,
                       double *rate) {
    const double *qa = y + BODY + PART * (j - 1) + 3, *qb = qa + PART;
    const double *fa = f + BODY + PART * (j - 1) + 3, *fb = fa + PART;
    double d[3], dd[3], dist;
    int i;
    for (i = 0; i < 3; ++i) { d[i] = qb[i] - qa[i]; dd[i] = fb[i] - fa[i]; }
    dist = sqrt(dot(d, d));
    *s = dist - Ls;
    *rate = dot(d, dd) / dist;
}

/* 1 when every y[i] is finite: y - y is 0 then and NaN for an infinity or a NaN, and a sum
 * of them in four lanes has no branch an element (isfinite's loop was 1 % of a step). */
static int all_finite(const double *y, int dim) {
    double lane[4] = {0.0, 0.0, 0.0, 0.0};
    int i, j;
    for (i = 0; i + 4 <= dim; i += 4)
        for (j = 0; j < 4; ++j) lane[j] += y[i + j] - y[i + j];
    for (; i < dim; ++i) lane[0] += y[i] - y[i];
    return isfinite(lane[0] + lane[1] + lane[2] + lane[3]);
}

/* The springs' slack kinks (the force ks max(stretch, 0) bends at natural length, where no
 * pair keeps its order): the first instant in a step of length h, from y (f0 = f(y)) to z
 * (f1 = f(z)), at which a spring's stretch changes sign, as the fraction theta of h, from
 * the cubic Hermite interpolant of the stretch through both ends (bisected: its sign
 * differs at the ends). Returns 0 when no spring changes between y and z. The stretches
 * and rates at y (s_y, r_y, index j) are the previous step's at its z, kept: those at z go
 * to s_z, r_z. */
static const double KINK_MARGIN = 0.002;

static int first_kink(const double *z, const double *f1, int n, double Ls, double h,
                      const double *s_y, const double *r_y, double *s_z, double *r_z,
                      double *theta) {
    int j, found = 0, it;
    for (j = 1; j < n; ++j) {
        double s0 = s_y[j], r0 = r_y[j], s1, r1, lo = 0.0, hi = 1.0;
        stretch_of(z, f1, j, Ls, &s_z[j], &r_z[j]);
        s1 = s_z[j];
        r1 = r_z[j];
        if ((s0 > 0.0) == (s1 > 0.0)) continue;
        r0 *= h;
        r1 *= h;
        for (it = 0; it < 60; ++it) {
            const double x = 0.5 * (lo + hi), u = 1.0 - x;
            const double v = u * u * ((1.0 + 2.0 * x) * s0 + x * r0)
                             + x * x * ((3.0 - 2.0 * x) * s1 - u * r1);
            if ((v > 0.0) == (s0 > 0.0)) lo = x; else hi = x;
        }
        if (!found || hi < *theta) *theta = hi;
        found = 1;
    }
    return found;
}

/* An embedded explicit Runge-Kutta pair (method 0: Dormand-Prince 5(4), 1: DOP853) with
 * first-same-as-last and the pair's step control (DOPRI5 Hairer's PI rule, DOP853
 * Soderlind's H211b), over [t0, t1], y updated in place (the higher-order solution is
 * propagated; the quaternion renormalised after each step).
 *   h:      3 doubles, in/out: [0] the step to try first (<= 0: chosen by starting_step,
 *           as after an event; the controller's memory is then forgotten), out the step
 *           proposed for the next call; [1], [2] H211b's memory, the last accepted step's
 *           error and length (h[2] = 0: none), carried from call to call so that the steps
 *           depend less on where the calls end, and a rollback that restores all three
 *           repeats them. (The PI rule's err_old starts at 1e-4 every call, as it did.)
 *   tol:    rtol, atol, hmax, max_steps.
 *   counts: in/out accepted, rejected, evaluations (added to); out [3] the time reached.
 *   work:   (stages + 3) * dim doubles (+ the dense solver's space when dense != 0).
 * The last step ends exactly on t1 (an event, or the end of a communication step); a step
 * across a spring's slack kink is retried to end on it (first_kink; counted as rejected).
 * Returns 0; 1 the state stopped being finite; 2 the step fell below 1e-14 |t|; 3 more
 * than max_steps steps were needed; 4 no such method. */
int tether_adaptive(int method, double t0, double t1, double *h, const double *tol,
                    double *y, int n, const double *m, const double *k, const double *piece,
                    int dense, double *work, double *counts) {
    const double rtol = tol[0], atol = tol[1], hmax = tol[2], max_steps = tol[3];
    const double safe = 0.9, shrink = 0.2, grow = 10.0;
    const Pair *pair;
    int dim = BODY + PART * n, i, s, S, rejected_last = 0, status = 0, aimed = 0;
    double *K[MAX_STAGES], *yt, *z, *e3, *solver, t = t0, step = *h, err_old = 1e-4, taken = 0.0;
    double resume = 0.0, theta;
    /* the springs' stretches and rates at y and z (first_kink), at y known or not; on the
     * stack, 4 n doubles (32 kB at the largest n, 1000) */
    double springs[4 * n], *s_y = springs, *r_y = s_y + n, *s_z = r_y + n, *r_z = s_z + n;
    int springs_known = 0, checked, fused;
    Row rows[MAX_STAGES + 1];
    double expo, pi_expo, h_old = 0.0;

    if (method < 0 || method > 1) return 4;
    pair = &PAIRS[method];
    S = pair->stages;
    /* H211b (Soderlind 2003, "Digital filters in adaptive time-stepping", b = 4): after an
     * accepted step h with error err, h' = h clamp(0.9 (err err_old)^(-1/(4k)) (h /
     * h_old)^(-1/4), 0.2, 10), (err_old, h_old) the accepted step before; with no memory
     * (after a restart) the elementary 0.9 err^(-1/k). err_old's floor, 1e-4, is the PI
     * controller's. On the note's 6 h run at n = 4 DOP853 takes 3-6 % fewer evaluations
     * with it than with PI at the same tolerance, 9 % at 8e-11 than PI at 5e-11 for the
     * same worst window (docs/tether-model.md, DOP853 on the note's case). */
    expo = 1.0 / (4.0 * (pair->order + 1.0));
    pi_expo = 1.0 / (pair->order + 1.0) - 0.75 * pair->beta;  /* and a retry's */
    if (pair->h211b && step > 0.0) {
        err_old = h[1];
        h_old = h[2];
    }
    /* rows[0], [1]: the error weights (e, e3); rows[s + 1]: stage s's */
    sparse_row(pair->e, S, &rows[0]);
    if (pair->e3) sparse_row(pair->e3, S, &rows[1]);
    for (s = 1; s < S; ++s) sparse_row(pair->a + s * (S - 1), s, &rows[s + 1]);
    fused = fusable(rows, &rows[S], S, pair->e3 != NULL);
    for (s = 0; s < S; ++s) K[s] = work + s * dim;
    yt = work + S * dim;
    z = yt + dim;
    e3 = z + dim;
    solver = e3 + dim;
    derive(dense, t, y, n, m, k, piece, K[0], solver);
    counts[2] += 1;
    if (!(step > 0.0))
        step = starting_step(pair, t, y, K[0], dim, rtol, atol, hmax, t1 - t0, n, m, k,
                             piece, dense, yt, K[1], solver, &counts[2]);
    while (t < t1) {
        double wanted = fmin(step, hmax), used = wanted, err, fac;
        int last = 0;
        if (taken >= max_steps) { status = 3; break; }
        if (t + 1.01 * used >= t1) { used = t1 - t; last = 1; }
        if (!(used > 1e-14 * fmax(1.0, fabs(t)))) { status = 2; break; }
        for (s = 1; s < S; ++s) {  /* stage s at t + c_s h; the last is the new solution z */
            double *target = s < S - 1 ? yt : z;
            /* DOP853's zeros skipped, the rest summed in stage order */
            if (fused && s == S - 1) final_sums(z, yt, e3, y, rows, &rows[S], used, K, dim);
            else row_sum(target, y, &rows[s + 1], used, K, dim);
            derive(dense, t + (s < S - 1 ? pair->c[s] : 1.0) * used, target, n, m, k,
                   piece, K[s], solver);
        }
        counts[2] += S - 1;
        err = step_error(pair, rows, K, used, y, z, dim, rtol, atol, yt, e3, fused);
        taken += 1;
        if (!isfinite(err)) {  /* a stage left the model's range: much smaller */
            counts[1] += 1;
            step = shrink * used;
            rejected_last = 1;
            continue;
        }
        /* A spring went slack or taut inside the step: the step is tried again to end
         * there (once; then the step resumes at the length it had). A kink in the first or
         * last 0.2 % is stepped over: one just located, or a spring inserted at natural
         * length, would otherwise shrink the step without end. */
        checked = !aimed && n > 1;
        if (checked && !springs_known) {
            for (i = 1; i < n; ++i) stretch_of(y, K[0], i, k[K_LS], &s_y[i], &r_y[i]);
            springs_known = 1;
        }
        if (checked && first_kink(z, K[S - 1], n, k[K_LS], used, s_y, r_y, s_z, r_z, &theta)
            && theta > KINK_MARGIN && theta < 1.0 - KINK_MARGIN) {
            counts[1] += 1;
            resume = wanted;
            step = theta * used;
            aimed = 1;
            continue;
        }
        if (err <= 1.0) {
            double proposal;
            if (pair->h211b) {
                fac = h_old > 0.0 ? pow(err * err_old, -expo) / sqrt(sqrt(used / h_old))
                                  : pow(err, -4.0 * expo);
                proposal = used * fmin(grow, fmax(shrink, safe * fac));
            } else {  /* PI */
                fac = pow(err, pi_expo) / pow(err_old, pair->beta) / safe;
                proposal = used / fmax(1.0 / grow, fmin(1.0 / shrink, fac));
            }
            err_old = fmax(err, 1e-4);
            h_old = used;
            if (rejected_last) proposal = fmin(proposal, used);
            rejected_last = 0;
            renormalise(z, K[S - 1]);
            memcpy(y, z, sizeof(double) * dim);
            {  /* first same as last: f(z) becomes the next step's first stage */
                double *first = K[0];
                K[0] = K[S - 1];
                K[S - 1] = first;
            }
            if (checked) {  /* z's springs are the new y's (renormalise moves no q) */
                double *swap = s_y;
                s_y = s_z;
                s_z = swap;
                swap = r_y;
                r_y = r_z;
                r_z = swap;
            }
            springs_known = checked;
            counts[0] += 1;
            t = last ? t1 : t + used;
            /* a step cut short by t1 says nothing against the step wanted */
            step = (last && proposal >= used) ? fmax(proposal, wanted) : proposal;
            if (aimed && proposal >= used) step = fmax(step, resume);
            aimed = 0;
            if (!all_finite(y, dim)) { status = 1; break; }
        } else {
            counts[1] += 1;
            step = used / fmin(1.0 / shrink, pow(err, pi_expo) / safe);
            rejected_last = 1;
        }
    }
    h[0] = step;
    h[1] = err_old;
    h[2] = h_old;
    counts[3] = t;
    return status;
}

/* ---- ROS34PW2: the springs implicit (issue 18; docs/tether-model.md, Integrator) ------
 * A linearly implicit W-method on the springs' stiffness and damping (first built as the
 * prototype in benchmarks/tether_ros2.c, which now calls this code). J holds only the
 * stiff part: qj' = vj + ... (dq'/dv = I) and each taut spring's stiffness and damping on
 * its two particles, with P1's rows projected as the constraint does (tau takes the part
 * of the spring force along q1: I - q1 q1^T / (m1 D)). W is then block tridiagonal in
 * 3 x 3 blocks, factored and solved in O(n); everything else (gravity, Coriolis, the
 * constraint, B) stays explicit. The chain's artefact modes must be damped
 * (segment_damping): neither the error test nor the step then follows them. */

/* 3 x 3 row-major: out = inverse of a (a is I plus a positive semi-definite part here). */
static void w_invert3(const double *a, double *out) {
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
#define W_INLINE static inline __attribute__((always_inline))
#else
#define W_INLINE static inline
#endif

W_INLINE void w_mat3_mul(const double *a, const double *b, double *out) {
    int r, c;
    for (r = 0; r < 3; ++r)
        for (c = 0; c < 3; ++c)
            out[3 * r + c] = a[3 * r] * b[c] + a[3 * r + 1] * b[3 + c] + a[3 * r + 2] * b[6 + c];
}

W_INLINE void w_mat3_vec(const double *a, const double *x, double *out) {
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
} WFactored;

static void w_factor(const double *y, int n, const double *m, const double *k, double gh,
                        double *ws, WFactored *f) {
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
        if (dist - k[K_LS] <= 0.0) {  /* slack: no coupling (S's 0 marks it, see w_taut_as) */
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
            w_mat3_mul(proj, W, tmp);
            for (r = 0; r < 9; ++r) W[r] = tmp[r];
            w_mat3_mul(proj, S, tmp);
            for (r = 0; r < 9; ++r) f->S1[r] = gh * tmp[r] / ma;
        }
        for (r = 0; r < 9; ++r) {
            f->pivot[9 * (j - 1) + r] += W[r] / ma;
            f->U[9 * (j - 1) + r] = -W[r] / ma;       /* row a, column b */
        }
    }
    /* block Thomas: A_j <- A_j - L_j A_{j-1}^-1 U_{j-1}; keep A_j^-1 and L_j A_{j-1}^-1 */
    w_invert3(f->pivot, inv);
    memcpy(f->pivot, inv, sizeof inv);
    for (j = 1; j < n; ++j) {
        double g[9], prod[9];
        w_mat3_mul(f->G + 9 * j, f->pivot + 9 * (j - 1), g);
        w_mat3_mul(g, f->U + 9 * (j - 1), prod);
        for (r = 0; r < 9; ++r) f->pivot[9 * j + r] -= prod[r];
        memcpy(f->G + 9 * j, g, sizeof g);
        w_invert3(f->pivot + 9 * j, inv);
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
static void w_solve(const WFactored *f, const double *r, double *x, int n, double gh,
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
        w_mat3_vec(f->S1, dq, w);
        for (i = 0; i < 3; ++i) b[i] = r[BODY + i] + w[i];
        w_mat3_vec(S + 9, dq, v);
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
            w_mat3_vec(S + 9 * (j + 1), dq, v);
        } else {
            v[0] = v[1] = v[2] = 0.0;
        }
        w_mat3_vec(G + 9 * j, bj - 3, w);  /* the elimination: b_{j-1} is final */
        for (i = 0; i < 3; ++i) bj[i] = rv[i] - below[i] * im + v[i] * im - w[i];
    }
    for (j = n - 1; j >= 0; --j) {
        double rhs[3], *bj = b + 3 * j, *xv = x + BODY + PART * j;
        const double *rq = r + BODY + PART * j + 3;
        for (i = 0; i < 3; ++i) rhs[i] = bj[i];
        if (j < n - 1) {
            w_mat3_vec(U + 9 * j, bj + 3, v);  /* b_{j+1} holds x_v now */
            for (i = 0; i < 3; ++i) rhs[i] -= v[i];
        }
        w_mat3_vec(pivot + 9 * j, rhs, bj);
        for (i = 0; i < 3; ++i) {
            double q = rq[i] - rvc[i] + gh * bj[i];
            xv[i] = bj[i];
            xv[3 + i] = q;
        }
    }
}

static const double ROS34_GAMMA = 0.43586652150845900;
static const double ROS34_ALPHA[4] = {0.0, 0.87173304301691801, 0.73157995778885243, 1.0};
static const double ROS34_A[4][3] = {{0.0, 0.0, 0.0},
                                  {2.0000000000000004, 0.0, 0.0},
                                  {1.4192173174557652, -0.25923221167296978, 0.0},
                                  {4.1847604823191613, -0.28519201735549599, 2.2942803602790423}};
static const double ROS34_C[4][3] = {{0.0, 0.0, 0.0},
                                  {-4.5885607205580836, 0.0, 0.0},
                                  {-4.1847604823191613, 0.28519201735549599, 0.0},
                                  {-6.3681792001283597, -6.7956209444668367, 2.8700986043310555}};
static const double ROS34_M[4] = {4.1847604823191631, -0.28519201735549571,
                                  2.2942803602790427, 1.0};
static const double ROS34_MHAT[4] = {3.9070105346711932, 1.1180478778205032,
                                     0.52165023261149102, 0.5};

/* Do the springs of y still have the slack pattern f was factored with? (S's first
 * entry: positive for a taut spring, zero for a slack one.) The same test as w_factor. */
static int w_taut_as(const WFactored *f, const double *y, int n, const double *k) {
    int j, r;
    for (j = 1; j < n; ++j) {
        const double *qa = y + BODY + PART * (j - 1) + 3, *qb = y + BODY + PART * j + 3;
        double d[3];
        for (r = 0; r < 3; ++r) d[r] = qb[r] - qa[r];
        if ((sqrt(dot(d, d)) - k[K_LS] > 0.0) != (f->S[9 * j] > 0.0)) return 0;
    }
    return 1;
}

/* Reuse of W in tether_rosenbrock (constants of the method, not parameters): at most
 * ROS34_MAX_AGE steps on one factorisation, and h kept while the controller's proposal is
 * within [ROS34_HOLD_LO, ROS34_HOLD] h (the best of the few tried, docs/tether-model.md). */
static const int ROS34_MAX_AGE = 20;
static const double ROS34_HOLD_LO = 0.9, ROS34_HOLD = 1.2;

/* ROS34PW2 with the factorisation kept across steps (the W-method's licence: order 3 and
 * the embedded order 2 hold for any J), over [t0, t1], y updated in place; the arguments,
 * statuses (0 done, 1 not finite, 2 step too small, 3 too many steps), norm and step
 * carried in *h (<= 0: chosen afresh, as after an event) as tether_adaptive's; the last
 * step ends exactly on t1. W = I - gamma h J is refactored (J from the step's own y) when
 * any of: it is the call's first step (so a call's result depends only on y and *h: a
 * rollback repeats it bit for bit), gamma h differs in any bit from the factored one,
 * `max_age` steps have used it, or (`pattern` != 0) a spring's slack/taut state differs
 * from the factored J's. To let h stay bit-equal, an accepted step whose proposal lies in
 * [hold_lo h, hold h] keeps h (its error then up to hold_lo^-3 times the controller's aim:
 * 0.73 at 0.9, below 1 mostly; the rejections are counted). max_age = 1, hold_lo = hold =
 * 1: a fresh W every step and the controller's own h. The controller:
 * h+ = h / clamp(err^(1/3) / 0.9, 0.2, 5), no memory between calls.
 *   counts: accepted, rejected, evaluations (added to), [3] the time reached, [4] the
 *           factorisations (added to).
 *   work:   8 dim + 40 n doubles (+ the dense solver's space when dense != 0).
 * Relies on the springs' damping (segment_damping > 0): the model refuses it without.
 * Static: tether_rosenbrock is the entry point; benchmarks/tether_ros2.c, which includes
 * this file, calls it with other reuse settings. */
static int w_rosenbrock(double t0, double t1, double *h, const double *tol, double *y, int n,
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
    WFactored f;

    for (s = 0; s < 4; ++s) {
        u[s] = work + s * dim;
        pa[s] = u[s];
        fm[s] = ROS34_M[s];
        fe[s] = ROS34_M[s] - ROS34_MHAT[s];
    }
    if (!(step > 0.0)) {  /* Hairer's first guess for order 2, no trial: h |f| ~ 0.01 |y| */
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
        gh = ROS34_GAMMA * used;
        if (age == 0 || age >= max_age || gh != factored_gh
            || (pattern && !w_taut_as(&f, y, n, k))) {
            w_factor(y, n, m, k, gh, ws, &f);
            factored_gh = gh;
            age = 0;
            counts[4] += 1;
        }
        age += 1;
        for (s = 0; s < 4; ++s) {
            /* the stage sums term by term, in accumulate's passes */
            for (q = j = 0; j < s; ++j)
                if (ROS34_A[s][j] != 0.0) { fa[q] = ROS34_A[s][j]; pa[q++] = u[j]; }
            if (q) accumulate(yt, y, fa, pa, q, dim);  /* stage 1 evaluates at y itself */
            derive(dense, t + ROS34_ALPHA[s] * used, q ? yt : y, n, m, k, piece, fs, solver);
            /* gh f + gamma sum c u in one pass (0 + gh f: the bits of gh f) */
            fc[0] = gh;
            pa[0] = fs;
            for (q = 1, j = 0; j < s; ++j)
                if (ROS34_C[s][j] != 0.0) { fc[q] = ROS34_GAMMA * ROS34_C[s][j]; pa[q++] = u[j]; }
            accumulate(fs, NULL, fc, pa, q, dim);
            w_solve(&f, fs, u[s], n, gh, b);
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
            else step = (proposal >= hold_lo * used && proposal <= hold * used) ? used
                                                                                : proposal;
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

/* ROS34PW2 with W kept as above, the reuse settings the constants ROS34_*: integrator
 * "ros34pw2" (3). */
int tether_rosenbrock(double t0, double t1, double *h, const double *tol, double *y, int n,
                      const double *m, const double *k, const double *piece, int dense,
                      double *work, double *counts) {
    return w_rosenbrock(t0, t1, h, tol, y, n, m, k, piece, dense, work, counts, ROS34_MAX_AGE,
                        ROS34_HOLD_LO, ROS34_HOLD, 1);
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
