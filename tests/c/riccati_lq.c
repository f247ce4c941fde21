/* Unit-test driver for c_runtime/nh_riccati.c: a double integrator, input box, two path
 * constraints (one with an infinite bound); variant 1 replaces the second one by a
 * nonlinear disc constraint (exercises path_hess); variant 2 adds two mixed rows of (x_k, u_k),
 * k = 0..H-1 (the velocity at mid-interval >= -0.2 and u^2 <= 0.2: exercises the mixed rows
 * at stage 0, their condensation and mixed_hess).  Prints the solution at full precision;
 * tests/test_riccati.py compares it with an independent solution.
 *   usage: riccati_lq <variant 0|1|2> */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "nh_riccati.c"

#define NX 2
#define NU 1
#define NC 2
#define HOR 20
#define DT 0.1

static const double Qw[NX] = {1.0, 0.1}, Rw = 0.01, qlin[NX] = {0.05, -0.02};
static int variant;
static int polls, stop_after = -1;

static int lq_stop(void *user)
{
    (void)user;
    return stop_after >= 0 && ++polls > stop_after;
}

static int lq_dyn(void *user, int k, const double *x, const double *u, double *xn,
                  double *Fx, double *Fu)
{
    (void)user; (void)k;
    if (xn) {
        xn[0] = x[0] + DT * x[1] + 0.5 * DT * DT * u[0];
        xn[1] = x[1] + DT * u[0];
    }
    if (Fx) { Fx[0] = 1.0; Fx[1] = 0.0; Fx[2] = DT; Fx[3] = 1.0; }
    if (Fu) { Fu[0] = 0.5 * DT * DT; Fu[1] = DT; }
    return 0;
}

static int lq_cost(void *user, int k, const double *x, const double *u, double *l, double *g)
{
    (void)user; (void)k;
    *l = 0.5 * (Qw[0] * x[0] * x[0] + Qw[1] * x[1] * x[1] + Rw * u[0] * u[0])
       + qlin[0] * x[0] + qlin[1] * x[1];
    if (g) { g[0] = Qw[0] * x[0] + qlin[0]; g[1] = Qw[1] * x[1] + qlin[1]; g[2] = Rw * u[0]; }
    return 0;
}

static int lq_hess(void *user, int k, const double *x, const double *u, const double *lam,
                   double sigma, double *H)
{
    int i;
    (void)user; (void)k; (void)x; (void)u; (void)lam;
    for (i = 0; i < 9; ++i) H[i] = 0.0;
    H[0] = sigma * Qw[0]; H[4] = sigma * Qw[1]; H[8] = sigma * Rw;
    return 0;
}

static int lq_path(void *user, int k, const double *x, double *c, double *C)
{
    (void)user; (void)k;
    c[0] = x[1];                       /* velocity >= -0.3 */
    if (variant == 0) {
        c[1] = x[0] + x[1];            /* -0.5 <= x1 + x2 <= 0.96 */
        if (C) { C[0] = 0.0; C[1] = 1.0; C[2] = 1.0; C[3] = 1.0; }
    } else {
        c[1] = x[0] * x[0] + 4.0 * x[1] * x[1];   /* inside an ellipse */
        if (C) { C[0] = 0.0; C[1] = 2.0 * x[0]; C[2] = 1.0; C[3] = 8.0 * x[1]; }
    }
    return 0;
}

static int lq_mixed(void *user, int k, const double *x, const double *u, double *g, double *Gx,
                    double *Gu)
{
    (void)user; (void)k;
    if (g) { g[0] = x[1] + 0.5 * DT * u[0]; g[1] = u[0] * u[0]; }
    if (Gx) { Gx[0] = 0.0; Gx[1] = 0.0; Gx[2] = 1.0; Gx[3] = 0.0; }
    if (Gu) { Gu[0] = 0.5 * DT; Gu[1] = 2.0 * u[0]; }
    return 0;
}

static int lq_mixed_hess(void *user, int k, const double *x, const double *u, const double *yg,
                         double *Hm)
{
    (void)user; (void)k; (void)x; (void)u;
    Hm[8] += 2.0 * yg[1];
    return 0;
}

static int lq_path_hess(void *user, int k, const double *x, const double *nuc, double *Hxx)
{
    (void)user; (void)k; (void)x;
    if (variant == 1) { Hxx[0] += 2.0 * nuc[1]; Hxx[3] += 8.0 * nuc[1]; }
    return 0;
}

int main(int argc, char **argv)
{
    static const double lbu[NU] = {-0.5}, ubu[NU] = {0.5};
    double lbc[NC], ubc[NC], x0[NX] = {1.0, 0.0};
    static const double lbg[2] = {-0.2, -INFINITY}, ubg[2] = {INFINITY, 0.2};
    nhr_dims d = {NX, NU, NC, HOR, 0};
    nhr_problem p;
    nhr_options o = {0};
    nhr_info info;
    nhr_solver *s;
    size_t bytes;
    void *mem;
    int k, i, st;
    variant = argc > 1 ? atoi(argv[1]) : 0;
    d.ng = variant == 2 ? 2 : 0;
    lbc[0] = -0.3; ubc[0] = INFINITY;
    if (variant == 0) { lbc[1] = -0.5; ubc[1] = 0.96; }
    else { lbc[1] = -INFINITY; ubc[1] = 1.1; }
    p.user = NULL; p.dyn = lq_dyn; p.cost = lq_cost; p.hess = lq_hess; p.path = lq_path;
    p.path_hess = lq_path_hess; p.should_stop = lq_stop; p.derivs = NULL;
    p.lbu = lbu; p.ubu = ubu; p.lbc = lbc; p.ubc = ubc;
    p.mixed = lq_mixed; p.mixed_hess = lq_mixed_hess; p.lbg = lbg; p.ubg = ubg;
    {   /* invalid or absurd dimensions: no workspace */
        nhr_dims bad = {0, 1, 0, 1, 0}, huge = {4096, 4096, 0, 1000000, 0};
        if (nhr_work_size(&bad) != 0 || nhr_work_size(&huge) != 0 || nhr_init(x0, sizeof x0, &bad)) {
            printf("invalid dims accepted\n");
            return 1;
        }
    }
    bytes = nhr_work_size(&d);
    mem = malloc(bytes + 3);
    if (nhr_init((char *)mem + 3, bytes - 1, &d) != NULL) { printf("init accepted a short buffer\n"); return 1; }
    s = nhr_init((char *)mem + 3, bytes, &d);   /* deliberately misaligned */
    if (s == NULL) { printf("init failed\n"); return 1; }
    o.max_iter = 100; o.tol = 1e-12; o.mu_init = 0.1;
    o.print_level = argc > 2 ? atoi(argv[2]) : 0;
    st = nhr_solve(s, &p, x0, &o, &info);
    printf("status %d iterations %d kkt %.3e obj %.17g bytes %lu\n", st, info.iterations, info.kkt,
           info.obj, (unsigned long)bytes);
    for (k = 0; k < HOR; ++k) printf("u %.17g\n", nhr_u(s)[k]);
    for (k = 0; k <= HOR; ++k)
        for (i = 0; i < NX; ++i) printf("x %.17g\n", nhr_x(s)[k * NX + i]);
    {   /* warm re-solve from the solution (all multipliers, duals, slacks kept) */
        double u0 = nhr_u(s)[0];
        o.warm = 1; o.mu_init = 1e-9;
        st = nhr_solve(s, &p, x0, &o, &info);
        printf("warm %d %d %.3e\n", st, info.iterations, fabs(nhr_u(s)[0] - u0));
    }
    {   /* deadline hook: stop at the 4th poll */
        o.warm = 0; o.mu_init = 0.1; polls = 0; stop_after = 3;
        for (k = 0; k < HOR; ++k) nhr_u(s)[k] = 0.0;
        st = nhr_solve(s, &p, x0, &o, &info);
        printf("stop %d %d\n", st, info.iterations);
    }
    {   /* resume: the cold solve cut every 3 iterations and resumed (nhr_options.resume),
         * with another solve using the workspace in between (nhr_state_save / _load), is
         * the uncut solve bit for bit */
        static double ref[HOR + (HOR + 1) * NX], kbuf[3 * HOR * (NC + 2) + NX];
        nhr_state kst;
        int n0, ntot = 0, same = 1, runs = 0;
        double obj0;
        stop_after = 1000000;
        if (nhr_state_doubles(&d) > sizeof kbuf / sizeof kbuf[0]) { printf("resume buffer\n"); return 1; }
        memset(nhr_u(s), 0, HOR * sizeof(double));
        memset(nhr_x(s), 0, (HOR + 1) * NX * sizeof(double));
        o.warm = 0; o.mu_init = 0.1; o.max_iter = 100; o.resume = 0;
        st = nhr_solve(s, &p, x0, &o, &info);
        n0 = info.iterations; obj0 = info.obj;
        memcpy(ref, nhr_u(s), HOR * sizeof(double));
        memcpy(ref + HOR, nhr_x(s), (HOR + 1) * NX * sizeof(double));
        memset(nhr_u(s), 0, HOR * sizeof(double));
        memset(nhr_x(s), 0, (HOR + 1) * NX * sizeof(double));
        o.max_iter = 3;
        for (;;) {
            static double wu[HOR], wx[(HOR + 1) * NX], wl[HOR * NX], wz[2 * HOR], wy[HOR * NC],
                          wg[HOR * 2];
            int warm = 0;
            st = nhr_solve(s, &p, x0, &o, &info);
            ntot += info.iterations;
            if (st != NHR_MAX_ITER || ++runs > 100) break;
            nhr_state_save(s, &kst, kbuf);
            /* another solve in between (a warm re-solve from a perturbed iterate) */
            memcpy(wu, nhr_u(s), sizeof wu); memcpy(wx, nhr_x(s), sizeof wx);
            memcpy(wl, nhr_lam(s), sizeof wl); memcpy(wy, nhr_y(s), sizeof wy);
            memcpy(wz, nhr_zl(s), HOR * sizeof(double)); memcpy(wz + HOR, nhr_zu(s), HOR * sizeof(double));
            memcpy(wg, nhr_yg(s), (size_t)(HOR * d.ng) * sizeof(double));
            if (!getenv("NHR_NO_BETWEEN")) {
                for (k = 0; k < HOR; ++k) nhr_u(s)[k] *= 0.5;
                o.warm = 1; o.mu_init = 1e-6; o.resume = 0; o.max_iter = 100;
                nhr_solve(s, &p, x0, &o, &info);
                o.max_iter = 3;
            }
            memcpy(nhr_u(s), wu, sizeof wu); memcpy(nhr_x(s), wx, sizeof wx);
            memcpy(nhr_lam(s), wl, sizeof wl); memcpy(nhr_y(s), wy, sizeof wy);
            memcpy(nhr_zl(s), wz, HOR * sizeof(double)); memcpy(nhr_zu(s), wz + HOR, HOR * sizeof(double));
            memcpy(nhr_yg(s), wg, (size_t)(HOR * d.ng) * sizeof(double));
            nhr_state_load(s, &kst, kbuf, 0, 1.0);
            warm = nhr_state_warm(&kst);
            o.warm = warm; o.resume = 1;
        }
        for (k = 0; k < HOR; ++k) same = same && nhr_u(s)[k] == ref[k];
        for (k = 0; k < (HOR + 1) * NX; ++k) same = same && nhr_x(s)[k] == ref[HOR + k];
        printf("resume %d %d %d %d %d\n", st, same && info.obj == obj0, ntot, n0, runs);
    }
    free(mem);
    return 0;
}
