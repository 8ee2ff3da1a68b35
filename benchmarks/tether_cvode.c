/* CVODE (SUNDIALS' BDF with Newton) on the tether chain: a prototype for the benchmark
 * benchmarks/tether_cvode.py (issue 18; docs/tether-model.md, "CVODE tried"). Not part of
 * the kernel or the FMU: it includes kernel.c for the derivatives and is linked against
 * libsundials' static libraries by the benchmark only.
 *
 * The state CVODE sees: B's 13 states as the kernel's, each particle's velocity relative
 * to C's (u_j = v_j - vC) and its position q_j. CVODE's error weights are diagonal,
 * 1 / (rtol |z_i| + atol), so in these coordinates they are the kernel's DOPRI5 norm (a
 * particle's velocity error relative to C's, scaled by |vj - vC|). relative = 0 gives
 * CVODE the kernel's inertial velocities instead (the plain norm).
 *
 * The Jacobian (jac = 0): the stiff part only, in a band of ml = 8, mu = 11 (each
 * particle's 6 states next to its neighbours'): dq_j'/du_j = I, dq_j'/dq_j = -[w]x, each
 * taut spring's stiffness and damping on the particles' velocities (as implicit.c on the
 * tether-stiff branch builds them), with the constraint's projection and its Baumgarte
 * terms on P1's rows. What couples every particle to B (gravity, w x, tau through vC')
 * is left to the Newton iteration: its rates are far below 1/h. jac = 1: CVODE's own
 * difference-quotient band Jacobian (20 evaluations each). */
#include <stdlib.h>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_band.h>
#include <sunmatrix/sunmatrix_band.h>

#include "../src/cosim/tether/kernel.c"

enum { ML = 8, MU = 11 };

typedef struct {
    SUNContext ctx;
    void *mem;
    N_Vector z;
    SUNMatrix J;
    SUNLinearSolver LS;
    int n, dim, relative, failed;
    double k[K_COUNT], piece[5], *m, *y, *ydot;
} Cv;

/* z = T y: particle velocities relative to C's (T is its own inverse but for the sign). */
static void to_z(const Cv *c, const double *y, double *z) {
    int j, i;
    memcpy(z, y, sizeof(double) * c->dim);
    if (!c->relative) return;
    for (j = 0; j < c->n; ++j)
        for (i = 0; i < 3; ++i) z[BODY + PART * j + i] -= y[3 + i];
}

static void from_z(const Cv *c, const double *z, double *y) {
    int j, i;
    memcpy(y, z, sizeof(double) * c->dim);
    if (!c->relative) return;
    for (j = 0; j < c->n; ++j)
        for (i = 0; i < 3; ++i) y[BODY + PART * j + i] += z[3 + i];
}

static int rhs(double t, N_Vector zv, N_Vector zdv, void *data) {
    Cv *c = data;
    double *zd = N_VGetArrayPointer(zdv);
    int i;
    from_z(c, N_VGetArrayPointer(zv), c->y);
    tether_derivatives(t, c->y, c->n, c->m, c->k, c->piece, c->ydot);
    to_z(c, c->ydot, zd);
    for (i = 0; i < c->dim; ++i)
        if (!isfinite(zd[i])) return 1;  /* recoverable: CVODE retries a smaller step */
    return 0;
}

static void mul3(const double *a, const double *b, double *out) {
    int r, s;
    for (r = 0; r < 3; ++r)
        for (s = 0; s < 3; ++s)
            out[3 * r + s] = a[3 * r] * b[s] + a[3 * r + 1] * b[3 + s] + a[3 * r + 2] * b[6 + s];
}

static void add_block(SUNMatrix J, int row, int col, const double *b, double f) {
    int r, s;
    for (r = 0; r < 3; ++r)
        for (s = 0; s < 3; ++s)
            if (b[3 * r + s] != 0.0) SM_ELEMENT_B(J, row + r, col + s) += f * b[3 * r + s];
}

static int jacobian(double t, N_Vector zv, N_Vector fz, SUNMatrix J, void *data,
                    N_Vector t1, N_Vector t2, N_Vector t3) {
    Cv *c = data;
    const double *w = c->y, *q1;
    const double p[3] = {c->k[K_P1], c->k[K_P2], c->k[K_P3]};
    double S[9], Dm[9], P[9], PS[9], PD[9], W[9], yl[3], D, d[3], dist, pb, id[9] = {0};
    int j, r, s;
    (void)t; (void)fz; (void)t1; (void)t2; (void)t3;
    from_z(c, N_VGetArrayPointer(zv), c->y);
    q1 = c->y + BODY + 3;
    SUNMatZero(J);
    /* kinematics: q_j' = u_j - w x (p + q_j) */
    W[0] = 0; W[1] = w[2]; W[2] = -w[1]; W[3] = -w[2]; W[4] = 0; W[5] = w[0];
    W[6] = w[1]; W[7] = -w[0]; W[8] = 0;
    for (r = 0; r < 3; ++r) id[4 * r] = 1.0;
    for (j = 0; j < c->n; ++j) {
        int b = BODY + PART * j;
        add_block(J, b + 3, b, id, 1.0);
        add_block(J, b + 3, b + 3, W, 1.0);
    }
    /* the constraint on P1: tau takes the spring force along q1 (projection P) and adds
     * the Baumgarte poles along q1 (relative to C: 1/m1 + 1/mB) */
    cross(p, q1, yl);
    D = dot(q1, q1) * (1.0 / c->m[0] + 1.0 / c->k[K_MB])
        + yl[0] * yl[0] / c->k[K_I1] + yl[1] * yl[1] / c->k[K_I2] + yl[2] * yl[2] / c->k[K_I3];
    pb = (1.0 / c->m[0] + 1.0 / c->k[K_MB]) / D;
    for (r = 0; r < 3; ++r)
        for (s = 0; s < 3; ++s) {
            P[3 * r + s] = (r == s) - q1[r] * q1[s] / (c->m[0] * D);
            W[3 * r + s] = -q1[r] * q1[s] * pb;
        }
    add_block(J, BODY, BODY + 3, W, c->k[K_KP]);
    add_block(J, BODY, BODY, W, c->k[K_KV]);
    /* the springs between a = j - 1 and b = j, taut ones only */
    for (j = 1; j < c->n; ++j) {
        const double *qa = c->y + BODY + PART * (j - 1) + 3, *qb = c->y + BODY + PART * j + 3;
        int ra = BODY + PART * (j - 1), rb = BODY + PART * j;
        double ma = c->m[j - 1], mb = c->m[j];
        for (r = 0; r < 3; ++r) d[r] = qb[r] - qa[r];
        dist = sqrt(dot(d, d));
        if (dist - c->k[K_LS] <= 0.0) continue;
        for (r = 0; r < 3; ++r) d[r] = fabs(d[r]) < 1e-150 * dist ? 0.0 : d[r] / dist;
        for (r = 0; r < 3; ++r)
            for (s = 0; s < 3; ++s) {
                double uu = d[r] * d[s];
                S[3 * r + s] = c->k[K_KS] * ((r == s ? 1.0 - c->k[K_LS] / dist : 0.0)
                                             + c->k[K_LS] / dist * uu);
                Dm[3 * r + s] = c->k[K_CS] * uu;
            }
        if (j == 1) {
            mul3(P, S, PS);
            mul3(P, Dm, PD);
        } else {
            memcpy(PS, S, sizeof S);
            memcpy(PD, Dm, sizeof Dm);
        }
        add_block(J, ra, rb + 3, PS, 1.0 / ma);
        add_block(J, ra, ra + 3, PS, -1.0 / ma);
        add_block(J, ra, rb, PD, 1.0 / ma);
        add_block(J, ra, ra, PD, -1.0 / ma);
        add_block(J, rb, ra + 3, S, 1.0 / mb);
        add_block(J, rb, rb + 3, S, -1.0 / mb);
        add_block(J, rb, ra, Dm, 1.0 / mb);
        add_block(J, rb, rb, Dm, -1.0 / mb);
    }
    return 0;
}

void cv_close(void *handle) {
    Cv *c = handle;
    if (!c) return;
    if (c->mem) CVodeFree(&c->mem);
    if (c->LS) SUNLinSolFree(c->LS);
    if (c->J) SUNMatDestroy(c->J);
    if (c->z) N_VDestroy(c->z);
    if (c->ctx) SUNContext_Free(&c->ctx);
    free(c->m);
    free(c->y);
    free(c->ydot);
    free(c);
}

/* A CVODE integration of one smooth stretch from (t0, y), to be advanced by cv_advance.
 * opts: rtol, atol, maxord, tstop (the next event; inf: none), jac (0 analytic band, 1
 * difference quotients), relative (1: the kernel's norm), max steps per call, stability
 * limit detection (0/1), hmax (0: none). NULL when CVODE refuses the set-up. */
void *cv_open(double t0, const double *y, int n, const double *m, const double *k,
              const double *piece, const double *opts) {
    Cv *c = calloc(1, sizeof(Cv));
    int ok = 1;
    if (!c) return NULL;
    c->n = n;
    c->dim = BODY + PART * n;
    c->relative = opts[5] != 0.0;
    memcpy(c->k, k, sizeof c->k);
    memcpy(c->piece, piece, sizeof c->piece);
    c->m = malloc(sizeof(double) * n);
    c->y = malloc(sizeof(double) * c->dim);
    c->ydot = malloc(sizeof(double) * c->dim);
    if (!c->m || !c->y || !c->ydot || SUNContext_Create(NULL, &c->ctx)) {
        cv_close(c);
        return NULL;
    }
    memcpy(c->m, m, sizeof(double) * n);
    c->z = N_VNew_Serial(c->dim, c->ctx);
    c->mem = CVodeCreate(CV_BDF, c->ctx);
    c->J = SUNBandMatrix(c->dim, MU, ML, c->ctx);
    if (!c->z || !c->mem || !c->J) {
        cv_close(c);
        return NULL;
    }
    c->LS = SUNLinSol_Band(c->z, c->J, c->ctx);
    to_z(c, y, N_VGetArrayPointer(c->z));
    ok = c->LS && CVodeInit(c->mem, rhs, t0, c->z) == CV_SUCCESS
         && CVodeSStolerances(c->mem, opts[0], opts[1]) == CV_SUCCESS
         && CVodeSetUserData(c->mem, c) == CV_SUCCESS
         && CVodeSetLinearSolver(c->mem, c->LS, c->J) == CV_SUCCESS
         && CVodeSetJacFn(c->mem, opts[4] == 0.0 ? jacobian : NULL) == CV_SUCCESS
         && CVodeSetMaxOrd(c->mem, (int)opts[2]) == CV_SUCCESS
         && CVodeSetMaxNumSteps(c->mem, (long)opts[6]) == CV_SUCCESS
         && CVodeSetStabLimDet(c->mem, opts[7] != 0.0) == CV_SUCCESS
         && CVodeSetMaxErrTestFails(c->mem, 20) == CV_SUCCESS
         && CVodeSetMaxConvFails(c->mem, 50) == CV_SUCCESS
         && (opts[8] <= 0.0 || CVodeSetMaxStep(c->mem, opts[8]) == CV_SUCCESS)
         && (!isfinite(opts[3]) || CVodeSetStopTime(c->mem, opts[3]) == CV_SUCCESS);
    if (!ok) {
        cv_close(c);
        return NULL;
    }
    return c;
}

/* Advance to t1 (CVODE steps past it and interpolates, except across tstop), y_out the
 * kernel's state there. stats (totals since cv_open): steps, error-test failures,
 * evaluations, evaluations for difference-quotient Jacobians, Jacobians, Newton
 * iterations, Newton convergence failures, linear-solver set-ups (factorisations), last
 * step, last order, time reached. Returns CVODE's flag (>= 0 fine). */
int cv_advance(void *handle, double t1, double *y_out, double *stats) {
    Cv *c = handle;
    double reached = t1, hlast = 0.0;
    long nst = 0, netf = 0, nfe = 0, nfels = 0, nje = 0, nni = 0, ncfn = 0, nsetups = 0;
    int flag = CVode(c->mem, t1, c->z, &reached, CV_NORMAL), q = 0;
    from_z(c, N_VGetArrayPointer(c->z), y_out);
    CVodeGetNumSteps(c->mem, &nst);
    CVodeGetNumErrTestFails(c->mem, &netf);
    CVodeGetNumRhsEvals(c->mem, &nfe);
    CVodeGetNumLinRhsEvals(c->mem, &nfels);
    CVodeGetNumJacEvals(c->mem, &nje);
    CVodeGetNumNonlinSolvIters(c->mem, &nni);
    CVodeGetNumNonlinSolvConvFails(c->mem, &ncfn);
    CVodeGetNumLinSolvSetups(c->mem, &nsetups);
    CVodeGetLastStep(c->mem, &hlast);
    CVodeGetLastOrder(c->mem, &q);
    stats[0] = nst; stats[1] = netf; stats[2] = nfe; stats[3] = nfels; stats[4] = nje;
    stats[5] = nni; stats[6] = ncfn; stats[7] = nsetups; stats[8] = hlast; stats[9] = q;
    stats[10] = reached;
    return flag;
}
