/* Driver binding c_runtime/nh_riccati.c to the CasADi-generated stage functions of a
 * vehicle (OUTDIR/<name>_funcs.c).  The vehicle is chosen at compile time by a header
 * "riccati_vehicle.h" (written by tests/test_riccati.py) that defines
 *   VEH(f)          token-pastes <name>_##f
 *   VEH_NX, VEH_NU, VEH_H, VEH_DT, VEH_LBU, VEH_UBU, VEH_SETPOINT, VEH_R, VEH_FEXP
 * and includes <name>_funcs.h.  Same OCP as c_runtime/nhmpc_runtime.c at the dilation
 * scale rho = 1: states are the privileged coordinates z = <name>_chart(x - d; p) with
 * p = [d; 1; q; r] (the spec's weights), the cost is divided by scale = max(l(x0,0)*H, 1e-200) per solve,
 * the cold start is nh_cold_guess's deterministic non-zero input pattern (variant 0).
 *
 *   riccati_car solve TOL x...        cold solve; prints status, iterations, u0, ...
 *   riccati_car loop TOL N x...       cold solve, then N steps of x <- F(x, u0) with a
 *                                     shifted warm start each
 *   riccati_car fd x...               finite-difference check of dyn/cost/hess
 *   riccati_car bench TOL REPS x...   cold + warm solve, then REPS Riccati factor+solve
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "riccati_vehicle.h"
#include "nh_riccati.c"

#define NX VEH_NX
#define NU VEH_NU
#define HOR VEH_H
#define NW (NX + NU)

typedef struct {
    const double **arg;
    double **res;
    int *iw;
    double *w;
    double d[2 * NX + 1 + NU]; /* p = [d; rho; q; r] of the stage functions, rho = 1 */
    double scale;
    double tmp[NW * NW + 2 * NX * NW];
} car_user;

static const int *sp_out(const int *(*f)(int), int i) { return f(i); }

static int call(car_user *c, int (*f)(const double **, double **, int *, double *, int),
                const double *a0, const double *a1, const double *a2, const double *a3,
                const double *a4, double *r0, double *r1)
{
    c->arg[0] = a0; c->arg[1] = a1; c->arg[2] = a2; c->arg[3] = a3; c->arg[4] = a4;
    c->res[0] = r0; c->res[1] = r1;
    return f(c->arg, c->res, c->iw, c->w, 0);
}

/* CasADi CCS (nrow, ncol, colind[ncol+1], row[nnz]) -> dense col-major */
static void densify(const int *sp, const double *v, double *out, int sym_lower)
{
    /* CasADi's CCS {nrow, ncol, colind[ncol+1], row[nnz]}, or {nrow, ncol, 1} when dense */
    int nr = sp[0], ncol = sp[1], dense = sp[2] == 1, c, p;
    memset(out, 0, (size_t)(nr * ncol) * sizeof(double));
    for (c = 0; c < ncol; ++c)
        for (p = dense ? c * nr : sp[2 + c]; p < (dense ? (c + 1) * nr : sp[3 + c]); ++p) {
            int r = dense ? p % nr : sp[3 + ncol + p];
            out[r + nr * c] = v[p];
            if (sym_lower) out[c + nr * r] = v[p];
        }
}

static int car_dyn(void *user, int k, const double *x, const double *u, double *xn,
                   double *Fx, double *Fu)
{
    car_user *c = (car_user *)user;
    double *vx = c->tmp, *vu = c->tmp + NX * NX;
    (void)k;
    if (xn != NULL && call(c, VEH(F), x, u, c->d, NULL, NULL, xn, NULL)) return 1;
    if (Fx != NULL || Fu != NULL) {
        if (call(c, VEH(F_jac), x, u, c->d, NULL, NULL, vx, vu)) return 1;
        if (Fx) { double t[NX * NX]; memcpy(t, vx, sizeof t); densify(sp_out(VEH(F_jac_sparsity_out), 0), t, Fx, 0); }
        if (Fu) { double t[NX * NU]; memcpy(t, vu, sizeof t); densify(sp_out(VEH(F_jac_sparsity_out), 1), t, Fu, 0); }
    }
    return 0;
}

static int car_cost(void *user, int k, const double *x, const double *u, double *l, double *g)
{
    car_user *c = (car_user *)user;
    int i;
    (void)k;
    if (call(c, VEH(l), x, u, c->d, NULL, NULL, l, NULL)) return 1;
    *l /= c->scale;
    if (g) {
        if (call(c, VEH(l_grad), x, u, c->d, NULL, NULL, g, NULL)) return 1;
        for (i = 0; i < NW; ++i) g[i] /= c->scale;
    }
    return 0;
}

static int car_hess(void *user, int k, const double *x, const double *u, const double *lam,
                    double sigma, double *Hm)
{
    car_user *c = (car_user *)user;
    double sg = sigma / c->scale;
    (void)k;
    if (call(c, VEH(stage_hess), x, u, lam, &sg, c->d, c->tmp, NULL)) return 1;
    densify(sp_out(VEH(stage_hess_sparsity_out), 0), c->tmp, Hm, 1);
    return 0;
}

static const double lbu[NU] = VEH_LBU, ubu[NU] = VEH_UBU, setp[NX] = VEH_SETPOINT;
static const double qw[NX] = VEH_Q, rw[NU] = VEH_R, fexp[NU] = VEH_FEXP;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* cost of standing still, l(xi0, 0) (unscaled), and the per-solve scale */
static double still_cost(car_user *c, const double *xi0)
{
    double z[NU] = {0}, l = 0.0;
    call(c, VEH(l), xi0, z, c->d, NULL, NULL, &l, NULL);
    return l;
}

/* nh_cold_guess, variant 0: smooth non-zero input pattern, states by forward simulation */
static void cold_guess(car_user *c, nhr_solver *s, const double *xi0, double l0)
{
    double *x = nhr_x(s), *u = nhr_u(s);
    int k, j;
    memcpy(x, xi0, sizeof(double) * NX);
    for (k = 0; k < HOR; ++k) {
        for (j = 0; j < NU; ++j) {
            double bound = ubu[j] < -lbu[j] ? ubu[j] : -lbu[j];
            double a = pow(l0 / (VEH_DT * rw[j]), 1.0 / fexp[j]);
            double ph = 6.283185307179586 * (double)k / (double)HOR;
            if (!(a < 0.3 * bound)) a = 0.3 * bound;
            u[k * NU + j] = a * cos((double)(j + 1) * ph + 1.3 * (double)j);
        }
        call(c, VEH(F), x + k * NX, u + k * NU, c->d, NULL, NULL, x + (k + 1) * NX, NULL);
    }
}

/* shift the plan by one stage (the runtime's nh_shift_guess); multipliers rescaled */
static void shift(nhr_solver *s, double r)
{
    double *x = nhr_x(s), *u = nhr_u(s), *lam = nhr_lam(s), *zl = nhr_zl(s), *zu = nhr_zu(s);
    int k, i;
    for (k = 0; k < HOR; ++k) {
        int src = k + 1 < HOR ? k + 1 : HOR - 1;
        for (i = 0; i < NU; ++i) {
            u[k * NU + i] = u[src * NU + i];
            zl[k * NU + i] = zl[src * NU + i] * r;
            zu[k * NU + i] = zu[src * NU + i] * r;
        }
        for (i = 0; i < NX; ++i) lam[k * NX + i] = lam[src * NX + i] * r;
    }
    for (k = 0; k < HOR; ++k)
        for (i = 0; i < NX; ++i) x[k * NX + i] = x[(k + 1) * NX + i];
    for (i = 0; i < NU; ++i) u[(HOR - 1) * NU + i] = 0.0 < lbu[i] ? lbu[i] : (0.0 > ubu[i] ? ubu[i] : 0.0);
    /* x_H = F(x_{H-1}, 0) = x_{H-1} (driftless): already in place */
}

static void setup(car_user *c, nhr_problem *p)
{
    int sz_arg = 5, sz_res = 2, sz_iw = 1, sz_w = 1, a, r, iw, w, i;
    int (*works[7])(int *, int *, int *, int *) = {VEH(F_work), VEH(F_jac_work), VEH(l_work),
                                                   VEH(l_grad_work), VEH(stage_hess_work),
                                                   VEH(chart_work), VEH(chart_inv_work)};
    for (i = 0; i < 7; ++i) {
        a = r = iw = w = 0;
        works[i](&a, &r, &iw, &w);
        if (a > sz_arg) sz_arg = a;
        if (r > sz_res) sz_res = r;
        if (iw > sz_iw) sz_iw = iw;
        if (w > sz_w) sz_w = w;
    }
    c->arg = (const double **)calloc((size_t)sz_arg, sizeof(double *));
    c->res = (double **)calloc((size_t)sz_res, sizeof(double *));
    c->iw = (int *)calloc((size_t)sz_iw, sizeof(int));
    c->w = (double *)calloc((size_t)sz_w, sizeof(double));
    memcpy(c->d, setp, sizeof setp);
    c->d[NX] = 1.0;
    memcpy(c->d + NX + 1, qw, sizeof qw);          /* the spec's weights */
    memcpy(c->d + 2 * NX + 1, rw, sizeof rw);
    c->scale = 1.0;
    memset(p, 0, sizeof *p);
    p->user = c; p->dyn = car_dyn; p->cost = car_cost; p->hess = car_hess;
    p->lbu = lbu; p->ubu = ubu;
}

/* x - d -> z (in place) */
static void to_z(car_user *c, double *v)
{
    double t[NX];
    memcpy(t, v, sizeof t);
    call(c, VEH(chart), t, c->d, NULL, NULL, NULL, v, NULL);
}

static int solve_at(car_user *c, nhr_solver *s, const nhr_problem *p, const double *x,
                    double tol, int warm, nhr_info *info, double *ms)
{
    double xi0[NX], l0, t0, prev = c->scale;
    nhr_options o;
    int i, st;
    for (i = 0; i < NX; ++i) xi0[i] = x[i] - c->d[i];
    to_z(c, xi0);
    l0 = still_cost(c, xi0);
    c->scale = l0 * HOR > 1e-200 ? l0 * HOR : 1e-200;
    memset(&o, 0, sizeof o);
    o.max_iter = 500; o.tol = tol;
    o.print_level = getenv("NHR_PRINT") ? 1 : 0;
    if (getenv("NHR_ACC")) o.acceptable_tol = atof(getenv("NHR_ACC"));
    if (getenv("NHR_MONO")) o.mu_strategy = atoi(getenv("NHR_MONO"));
    if (warm) { shift(s, prev / c->scale); o.warm = 1; o.mu_init = 1e-6; }
    else { cold_guess(c, s, xi0, l0); o.warm = 0; o.mu_init = 0.1; }
    t0 = now();
    st = nhr_solve(s, p, xi0, &o, info);
    *ms = 1e3 * (now() - t0);
    return st;
}

static void print_result(const char *tag, int st, const nhr_info *in, nhr_solver *s,
                         const double *x, double ms, double scale)
{
    int i;
    printf("%s status %d iterations %d kkt %.3e obj %.17g ms %.4f mu %.2e restorations %d x",
           tag, st, in->iterations, in->kkt, in->obj * scale, ms, in->mu, in->restorations);
    for (i = 0; i < NX; ++i) printf(" %.17g", x[i]);
    printf(" u0");
    for (i = 0; i < NU; ++i) printf(" %.17g", nhr_u(s)[i]);
    printf("\n");
}

/* finite differences of the callbacks at the cold-guess trajectory */
static int fd_check(car_user *c, nhr_solver *s, const nhr_problem *p, const double *x)
{
    double xi0[NX], l0, worst1 = 0.0, worst2 = 0.0;
    int k, i, j;
    for (i = 0; i < NX; ++i) xi0[i] = x[i] - c->d[i];
    to_z(c, xi0);
    l0 = still_cost(c, xi0);
    c->scale = l0 * HOR > 1e-200 ? l0 * HOR : 1e-200;
    cold_guess(c, s, xi0, l0);
    for (k = 0; k < HOR; k += HOR / 6 > 0 ? HOR / 6 : 1) {
        double w[NW], Fx[NX * NX], Fu[NX * NU], g[NW], Hm[NW * NW], lam[NX], xn[NX];
        double J[NX * NW], l;
        memcpy(w, nhr_x(s) + k * NX, sizeof(double) * NX);
        memcpy(w + NX, nhr_u(s) + k * NU, sizeof(double) * NU);
        for (i = 0; i < NX; ++i) lam[i] = 0.3 + 0.1 * (double)i - 0.05 * (double)k / HOR;
        p->dyn(c, k, w, w + NX, xn, Fx, Fu);
        p->cost(c, k, w, w + NX, &l, g);
        p->hess(c, k, w, w + NX, lam, 1.0, Hm);
        memcpy(J, Fx, sizeof Fx);
        memcpy(J + NX * NX, Fu, sizeof Fu);
        for (j = 0; j < NW; ++j) {
            double h = 1e-6 * (1.0 + fabs(w[j])), wp[NW], wm[NW], fp[NX], fm[NX], lp, lm;
            double Fxp[NX * NX], Fup[NX * NU], Fxm[NX * NX], Fum[NX * NU], gp[NW], gm[NW];
            memcpy(wp, w, sizeof w); memcpy(wm, w, sizeof w);
            wp[j] += h; wm[j] -= h;
            p->dyn(c, k, wp, wp + NX, fp, Fxp, Fup);
            p->dyn(c, k, wm, wm + NX, fm, Fxm, Fum);
            p->cost(c, k, wp, wp + NX, &lp, gp);
            p->cost(c, k, wm, wm + NX, &lm, gm);
            for (i = 0; i < NX; ++i) {   /* dF/dw_j */
                double fd = (fp[i] - fm[i]) / (2 * h), an = J[i + NX * j];
                double e = fabs(fd - an) / (1.0 + fabs(an));
                if (e > worst1) worst1 = e;
            }
            {   /* dl/dw_j (l is O(1) after scaling) */
                double fd = (lp - lm) / (2 * h), e = fabs(fd - g[j]) / (1.0 + fabs(g[j]));
                if (e > worst1) worst1 = e;
            }
            for (i = 0; i < NW; ++i) {   /* d/dw_j of grad(l) - J^T lam  vs column j of Hm */
                double ap = gp[i], am = gm[i], fd, an = Hm[i + NW * j], e;
                int r;
                for (r = 0; r < NX; ++r) {
                    double jp = i < NX ? Fxp[r + NX * i] : Fup[r + NX * (i - NX)];
                    double jm = i < NX ? Fxm[r + NX * i] : Fum[r + NX * (i - NX)];
                    ap -= lam[r] * jp; am -= lam[r] * jm;
                }
                fd = (ap - am) / (2 * h);
                e = fabs(fd - an) / (1.0 + fabs(an));
                if (e > worst2) worst2 = e;
            }
        }
        for (i = 0; i < NW; ++i)
            for (j = 0; j < NW; ++j)
                if (Hm[i + NW * j] != Hm[j + NW * i]) worst2 = 1.0;
    }
    printf("fd first %.3e second %.3e\n", worst1, worst2);
    return 0;
}

int main(int argc, char **argv)
{
    static double mem_x[1];
    car_user c;
    nhr_problem p;
    nhr_dims d = {NX, NU, 0, HOR, 0};
    nhr_info info;
    nhr_solver *s;
    size_t bytes = nhr_work_size(&d);
    void *mem = malloc(bytes);
    double x[NX], ms, tol = 1e-10;
    int i, st, argi = 2;
    (void)mem_x;
    if (argc < 2 || mem == NULL) return 2;
    setup(&c, &p);
    s = nhr_init(mem, bytes, &d);
    if (s == NULL) return 3;
    if (strcmp(argv[1], "fd") != 0) tol = atof(argv[argi++]);
    if (strcmp(argv[1], "loop") == 0 || strcmp(argv[1], "bench") == 0) argi++;
    if (argc < argi + NX) return 2;
    for (i = 0; i < NX; ++i) x[i] = atof(argv[argi + i]);
    if (strcmp(argv[1], "fd") == 0) {
        fd_check(&c, s, &p, x);
    } else if (strcmp(argv[1], "solve") == 0) {
        st = solve_at(&c, s, &p, x, tol, 0, &info, &ms);
        print_result("cold", st, &info, s, x, ms, c.scale);
    } else if (strcmp(argv[1], "loop") == 0) {
        int n = atoi(argv[3]), step;
        st = solve_at(&c, s, &p, x, tol, 0, &info, &ms);
        print_result("cold", st, &info, s, x, ms, c.scale);
        for (step = 0; step < n; ++step) {
            double xn[NX], xi[NX];
            for (i = 0; i < NX; ++i) xi[i] = x[i] - c.d[i];
            to_z(&c, xi);
            call(&c, VEH(F), xi, nhr_u(s), c.d, NULL, NULL, xn, NULL);  /* plant = model */
            call(&c, VEH(chart_inv), xn, c.d, NULL, NULL, NULL, xi, NULL);
            for (i = 0; i < NX; ++i) x[i] = xi[i] + c.d[i];
            st = solve_at(&c, s, &p, x, tol, 1, &info, &ms);
            print_result("warm", st, &info, s, x, ms, c.scale);
        }
    } else if (strcmp(argv[1], "bench") == 0) {
        int reps = atoi(argv[3]), r2;
        double t0, t1;
        st = solve_at(&c, s, &p, x, tol, 0, &info, &ms);
        print_result("cold", st, &info, s, x, ms, c.scale);
        t0 = now();
        for (r2 = 0; r2 < reps; ++r2) nhr_factor_solve_again(s);
        t1 = now();
        printf("factor_solve_us %.3f\n", 1e6 * (t1 - t0) / reps);
    } else {
        return 2;
    }
    free(c.arg); free(c.res); free(c.iw); free(c.w);
    free(mem);
    return 0;
}
