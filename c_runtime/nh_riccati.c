/* nh_riccati: stage-wise primal-dual interior point with a Riccati recursion (C99, libm only).
 * See nh_riccati.h for the problem, the sign conventions and the iterate layout.
 *
 * Algorithm (bench/backends/README.md, "Riccati interior point"):
 *  - Newton step of the primal-dual barrier KKT system; bound duals and path slacks are
 *    eliminated stage by stage (u: Sigma_u = zl/(u-lbu) + zu/(ubu-u) on R_k; path: C^T
 *    Sigma_s C on Q_k), the remaining LQ problem in (dx, du, lam+) is solved by a dense
 *    backward Riccati recursion, O(H (nx+nu)^3).
 *  - Inertia: delta * (1 + |h_ii|) is added to every diagonal entry h_ii of every stage
 *    Hessian (x and u; Marquardt's scaling, NHR_REG_SCALED; Ipopt adds delta*I); delta
 *    follows Ipopt's schedule (0 first, then 1e-4 or delta_last/3, then *100 / *8) until
 *    the Cholesky factorisation of every reduced Hessian R_k + B_k^T P_{k+1} B_k succeeds,
 *    which is exactly positive definiteness of the reduced Hessian on the null space of
 *    the dynamics (x_0 fixed).
 *  - Filter line search (Ipopt: theta = l1 constraint violation, phi = barrier objective,
 *    switching condition + Armijo, fraction to the boundary tau = max(0.99, 1 - mu)).
 *    When the line search fails, a feasibility restoration by forward simulation of the
 *    dynamics (theta_dyn = 0 exactly) replaces Ipopt's restoration phase.
 *  - Rollout trial points (nhr_options.rollout): the trial point of step alpha is the
 *    closed-loop rollout u_k + alpha k_k + K_k (x_k(alpha) - x_k) through the nonlinear
 *    dynamics (as in DDP), so the dynamics hold exactly and the filter reduces to Armijo on
 *    the barrier objective; on the flat, non-convex valleys of the homogeneous costs the
 *    linear step's dynamics defects otherwise grow to 1e-3 and the iterates crawl.  When
 *    the rollout does not give a sufficient decrease down to NHR_ROLLOUT_AMIN of the first
 *    step, that iteration falls back to the linear trial points (filter, SOC).
 *  - Barrier: cold -> adaptive: Mehrotra's probing oracle (one extra Riccati solve with
 *    mu = 0 per iteration, sigma = (avg compl after the affine step / avg compl)^3) while
 *    the KKT error keeps decreasing (Ipopt's "kkt-error" globalisation of the free mode),
 *    monotone Fiacco-McCormick otherwise; warm -> monotone from mu_init.
 */
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
#include "nh_math.h"        /* log, pow: the same bits on every machine */
#ifdef NHR_DEBUG
#include <stdio.h>
#endif

#include "nh_riccati.h"

#define NHR_FMAX 64          /* filter entries */
#ifndef NHR_PIVOT_MIN
#define NHR_PIVOT_MIN 0.0   /* Cholesky diagonal of R_k + B_k^T P B_k must exceed this */
#endif
#ifndef NHR_KMINUS_INV
#define NHR_KMINUS_INV 3.0   /* Ipopt's 1/kappa_w^-: first delta = delta_last / 3 */
#endif
#ifndef NHR_REG_SCALED
/* inertia correction on diagonal entry h_ii: delta * (1 + NHR_REG_SCALED |h_ii|).  1: the
 * correction follows each variable's own curvature (on the |z|^12 costs the diagonal spans
 * many decades), 0: Ipopt's delta*I.  From 30 starts (bench/warm_steps/README.md) 1 has 25 % fewer
 * warm steps over 30 iterations at the same total */
#define NHR_REG_SCALED 1.0
#endif
#ifndef NHR_NREFS
#define NHR_NREFS 4          /* free mu mode: KKT error must drop against one of the last NREFS (Ipopt: 4) */
#endif
#ifndef NHR_ROLLOUT_AMIN
#define NHR_ROLLOUT_AMIN 0.1  /* rollout trials down to this fraction of the first step */
#endif
#ifndef NHR_FUSED_START
/* 1: a warm start takes its first and second derivatives from p->derivs in one evaluation
 * per stage (bit for bit the values of dyn/cost/hess; bench/firmware/README.md), 0: separately */
#define NHR_FUSED_START 1
#endif
/* the state and input dimensions as compile-time constants, where the includer knows them
 * (the generated <name>.c defines NHR_CONST_NX and NHR_CONST_NU): the Riccati recursion's
 * loops then have constant trip counts (same operations in the same order, the same bits;
 * bench/firmware/README.md: -18 % instructions in nhr_backward).  A solver of other dimensions is
 * refused (nhr_dims_ok) */
#if defined(NHR_CONST_NX) && defined(NHR_CONST_NU)
#define NHR_BW_NX(d) NHR_CONST_NX
#define NHR_BW_NU(d) NHR_CONST_NU
#else
#define NHR_BW_NX(d) ((d).nx)
#define NHR_BW_NU(d) ((d).nu)
#endif
/* A resumed solve (nhr_options.resume) of the same problem at the same x_0 goes on with
 * everything (the uncut solve's iterations).  Of a changed one (x_0 moved, the stages
 * shifted or the cost rescaled: an MPC step) it keeps the barrier parameter and mode, and:
 * NHR_RESUME_KEEP  the filter and theta_max, theta_min: 0 drops them (theta_max, theta_min
 *                  from the new start), 1 keeps them as they are, 2 moves them with the
 *                  iterate (each entry keeps its offset from the iterate's (theta, phi), phi's
 *                  in the new cost scale);
 * NHR_RESUME_MASK  1 the acceptance, restoration and short-step counters, 2 the inertia
 *                  correction (delta, delta_last) and the last step length.
 * Measured in the yard and the two-trailer seed loop at budget 4 (bench/firmware/README.md,
 * "Resuming a cut solve"): 0 and 0 */
#ifndef NHR_RESUME_KEEP
#define NHR_RESUME_KEEP 0
#endif
#ifndef NHR_RESUME_MASK
#define NHR_RESUME_MASK 0
#endif
#ifndef NHR_SHORT_TRIGGER
#define NHR_SHORT_TRIGGER 10 /* shortened steps in a row before a projection (0: never) */
#endif

/* Where a solve stopped (the budget or should_stop cut it at the top of an iteration): the
 * loop's state besides the iterate, so that a later solve with nhr_options.resume goes on
 * from there (nhr_state_save / nhr_state_load; the filter, the barrier parameter and mode,
 * the acceptance and restoration counters, the inertia correction) */
struct nhr_state {
    double mu, theta_max, theta_min, kkt_acc0, refs[NHR_NREFS];
    double delta, delta_last, alpha_last;
    double th, ph, dscale;  /* theta and phi at the iterate where it stopped; the cost's
                             * factor since (nhr_state_load) */
    double fth[NHR_FMAX], fph[NHR_FMAX];
    int nf, warm, free_mode, nrefs, nacc, tiny, nrest, nshort, ls_fail, nsoc;
    int fresh;              /* no barrier update done yet (the free mode's first one) */
    int valid;              /* 1: the last solve stopped where it can be resumed */
    int changed;            /* set by nhr_state_load: the problem was shifted or rescaled */
};

struct nhr_solver {
    nhr_dims d;
    nhr_state rs;           /* where the last solve stopped */
    double *x0k;            /* nx: the x_0 it stopped at */
    /* iterate */
    double *x, *u, *lam, *zl, *zu, *s, *y, *vl, *vu;
    /* step */
    double *dx, *du, *dlam, *dzl, *dzu, *ds, *dy, *dvl, *dvu;
    /* trial point and its values */
    double *xt, *ut, *st, *Ft, *ct;
    /* values and derivatives at the iterate */
    double *F, *c, *grad, *A, *B, *Hs, *C, *HP;
    double obj;
    /* condensed LQ stage data (index = stage k; Q, q for k = 1..H; S, R, r, b for k < H) */
    double *Q, *q, *S, *R, *r, *b, *rc;
    /* Riccati */
    double *P, *p, *K, *kff;
    double *PA, *PB, *Rb, *Sb, *pb, *hv, *tmp;
    /* the mixed rows g_k(x_k, u_k) (ng per stage; all NULL-sized when ng = 0): slacks t,
     * multipliers yg, bound duals wl, wu, their steps, trial values, g, G_x, G_u at the
     * iterate and the residual g - t */
    double *sg, *yg, *wl, *wu, *dsg, *dyg, *dwl, *dwu, *sgt, *gt, *g, *Gx, *Gu, *rg;
    double delta, delta_last, mu_step, alpha_last;
    int nfact;
    /* filter */
    double fth[NHR_FMAX], fph[NHR_FMAX];
    int nf;
};

/* ------------------------------------------------------------------------ layout */
static size_t nhr_ndoubles(const nhr_dims *d)
{
    size_t nx = (size_t)d->nx, nu = (size_t)d->nu, nc = (size_t)d->nc, H = (size_t)d->H;
    size_t ng = (size_t)d->ng, n = nx + nu, m = nx > nu ? nx : nu;
    size_t t = 0;
    t += (H + 1) * nx + H * nu + H * nx + 2 * H * nu + 4 * H * nc;         /* iterate */
    t += (H + 1) * nx + H * nu + H * nx + 2 * H * nu + 4 * H * nc;         /* step */
    t += (H + 1) * nx + H * nu + H * nc + H * nx + H * nc;                 /* trial */
    t += H * nx + H * nc + H * n + H * nx * nx + H * nx * nu + H * n * n   /* values, derivs */
       + H * nc * nx + H * nx * nx;
    t += (H + 1) * nx * nx + (H + 1) * nx + H * nu * nx + H * nu * nu + H * nu + H * nx + H * nc;
    t += (H + 1) * nx * nx + (H + 1) * nx + H * nu * nx + H * nu;          /* P p K k */
    t += nx * nx + nx * nu + nu * nu + nu * nx + nx + nu + m * m + 2 * m + n; /* temps */
    t += H * ng * (12 + nx + nu);                                          /* mixed rows */
    t += nx;                                                               /* x0k */
    return t;
}

/* the stage offsets are int arithmetic and the byte count a size_t (32 bits on the M7):
 * bound the total, estimated in double (no wrap-around), well inside both */
static int nhr_dims_ok(const nhr_dims *d)
{
    double n, est;
    if (d == NULL || d->nx < 1 || d->nu < 1 || d->nc < 0 || d->H < 1 || d->ng < 0) return 0;
    if (d->nx != NHR_BW_NX(*d) || d->nu != NHR_BW_NU(*d)) return 0;
    n = (double)d->nx + (double)d->nu;
    est = ((double)d->H + 1.0) * (8.0 * n * n + 16.0 * n + 12.0 * (double)d->nc +
                                  (double)d->nc * (double)d->nx +
                                  (double)d->ng * (12.0 + n)) + 4.0 * n * n;
    return est < (double)INT_MAX / 16.0;
}

static size_t nhr_work_size(const nhr_dims *d)
{
    if (!nhr_dims_ok(d)) return 0;
    return sizeof(nhr_solver) + 16 + nhr_ndoubles(d) * sizeof(double) + 16;
}

static nhr_solver *nhr_init(void *mem, size_t bytes, const nhr_dims *d)
{
    size_t need = nhr_work_size(d), off;
    char *base;
    nhr_solver *s;
    double *w;
    int nx, nu, nc, H, n, m;
    if (mem == NULL || need == 0 || bytes < need) return NULL;
    base = (char *)mem;
    off = (size_t)((uintptr_t)base % 16u);
    if (off) base += 16 - off;
    s = (nhr_solver *)(void *)base;
    memset(s, 0, sizeof *s);
    s->d = *d;
    nx = d->nx; nu = d->nu; nc = d->nc; H = d->H; n = nx + nu; m = nx > nu ? nx : nu;
    base += sizeof(nhr_solver);
    off = (size_t)((uintptr_t)base % 16u);
    if (off) base += 16 - off;
    w = (double *)(void *)base;
    memset(w, 0, nhr_ndoubles(d) * sizeof(double));
#define NHR_TAKE(ptr, cnt) do { (ptr) = w; w += (cnt); } while (0)
    NHR_TAKE(s->x, (H + 1) * nx); NHR_TAKE(s->u, H * nu); NHR_TAKE(s->lam, H * nx);
    NHR_TAKE(s->zl, H * nu); NHR_TAKE(s->zu, H * nu); NHR_TAKE(s->s, H * nc);
    NHR_TAKE(s->y, H * nc); NHR_TAKE(s->vl, H * nc); NHR_TAKE(s->vu, H * nc);
    NHR_TAKE(s->dx, (H + 1) * nx); NHR_TAKE(s->du, H * nu); NHR_TAKE(s->dlam, H * nx);
    NHR_TAKE(s->dzl, H * nu); NHR_TAKE(s->dzu, H * nu); NHR_TAKE(s->ds, H * nc);
    NHR_TAKE(s->dy, H * nc); NHR_TAKE(s->dvl, H * nc); NHR_TAKE(s->dvu, H * nc);
    NHR_TAKE(s->xt, (H + 1) * nx); NHR_TAKE(s->ut, H * nu); NHR_TAKE(s->st, H * nc);
    NHR_TAKE(s->Ft, H * nx); NHR_TAKE(s->ct, H * nc);
    NHR_TAKE(s->F, H * nx); NHR_TAKE(s->c, H * nc); NHR_TAKE(s->grad, H * n);
    NHR_TAKE(s->A, H * nx * nx); NHR_TAKE(s->B, H * nx * nu); NHR_TAKE(s->Hs, H * n * n);
    NHR_TAKE(s->C, H * nc * nx); NHR_TAKE(s->HP, H * nx * nx);
    NHR_TAKE(s->Q, (H + 1) * nx * nx); NHR_TAKE(s->q, (H + 1) * nx);
    NHR_TAKE(s->S, H * nu * nx); NHR_TAKE(s->R, H * nu * nu); NHR_TAKE(s->r, H * nu);
    NHR_TAKE(s->b, H * nx); NHR_TAKE(s->rc, H * nc);
    NHR_TAKE(s->P, (H + 1) * nx * nx); NHR_TAKE(s->p, (H + 1) * nx);
    NHR_TAKE(s->K, H * nu * nx); NHR_TAKE(s->kff, H * nu);
    NHR_TAKE(s->PA, nx * nx); NHR_TAKE(s->PB, nx * nu); NHR_TAKE(s->Rb, nu * nu);
    NHR_TAKE(s->Sb, nu * nx); NHR_TAKE(s->pb, nx); NHR_TAKE(s->hv, nu);
    NHR_TAKE(s->tmp, m * m + 2 * m + n);
    {
        int ng = d->ng;
        NHR_TAKE(s->sg, H * ng); NHR_TAKE(s->yg, H * ng); NHR_TAKE(s->wl, H * ng);
        NHR_TAKE(s->wu, H * ng); NHR_TAKE(s->dsg, H * ng); NHR_TAKE(s->dyg, H * ng);
        NHR_TAKE(s->dwl, H * ng); NHR_TAKE(s->dwu, H * ng); NHR_TAKE(s->sgt, H * ng);
        NHR_TAKE(s->gt, H * ng); NHR_TAKE(s->g, H * ng); NHR_TAKE(s->Gx, H * ng * nx);
        NHR_TAKE(s->Gu, H * ng * nu); NHR_TAKE(s->rg, H * ng);
    }
    NHR_TAKE(s->x0k, nx);
#undef NHR_TAKE
    /* the accessors are part of the interface: reference them so that a translation
     * unit using only some of them compiles without -Wunused-function */
    (void)nhr_x; (void)nhr_u; (void)nhr_lam; (void)nhr_zl; (void)nhr_zu; (void)nhr_s;
    (void)nhr_y; (void)nhr_vl; (void)nhr_vu; (void)nhr_yg; (void)nhr_factor_solve_again;
    (void)nhr_state_doubles; (void)nhr_state_save; (void)nhr_state_load; (void)nhr_state_warm;
    return s;
}

static double *nhr_x(nhr_solver *s) { return s->x; }
static double *nhr_u(nhr_solver *s) { return s->u; }
static double *nhr_lam(nhr_solver *s) { return s->lam; }
static double *nhr_zl(nhr_solver *s) { return s->zl; }
static double *nhr_zu(nhr_solver *s) { return s->zu; }
static double *nhr_s(nhr_solver *s) { return s->s; }
static double *nhr_y(nhr_solver *s) { return s->y; }
static double *nhr_vl(nhr_solver *s) { return s->vl; }
static double *nhr_vu(nhr_solver *s) { return s->vu; }
static double *nhr_yg(nhr_solver *s) { return s->yg; }

/* ------------------------------------------------------------------------ helpers */
static int nhr_fin(double v) { return v == v && v - v == 0.0; }   /* finite, no isfinite() needed */
static double nhr_max(double a, double b) { return a > b ? a : b; }
static double nhr_min(double a, double b) { return a < b ? a : b; }
static int nhr_hasl(const nhr_problem *p, int i) { return p->lbc[i] > -1e19; }   /* Ipopt: <= -1e19 is none */
static int nhr_hasu(const nhr_problem *p, int i) { return p->ubc[i] < 1e19; }
static int nhr_hasgl(const nhr_problem *p, int i) { return p->lbg[i] > -1e19; }   /* mixed rows */
static int nhr_hasgu(const nhr_problem *p, int i) { return p->ubg[i] < 1e19; }

/* push v strictly inside [lo, hi] (Ipopt's bound_push / bound_frac with k1 = k2 = kap) */
static double nhr_push(double v, double lo, double hi, double kap, int hl, int hu)
{
    double pl, pu;
    if (hl && hu) {
        pl = nhr_min(kap * nhr_max(1.0, fabs(lo)), kap * (hi - lo));
        pu = nhr_min(kap * nhr_max(1.0, fabs(hi)), kap * (hi - lo));
        if (!nhr_fin(v)) v = 0.5 * (lo + hi);
        if (v < lo + pl) v = lo + pl;
        if (v > hi - pu) v = hi - pu;
        if (!(v > lo && v < hi)) v = 0.5 * (lo + hi);
    } else if (hl) {
        pl = kap * nhr_max(1.0, fabs(lo));
        if (!nhr_fin(v) || v < lo + pl) v = lo + pl;
    } else if (hu) {
        pu = kap * nhr_max(1.0, fabs(hi));
        if (!nhr_fin(v) || v > hi - pu) v = hi - pu;
    } else if (!nhr_fin(v)) {
        v = 0.0;
    }
    return v;
}

/* in-place Cholesky of the n x n col-major matrix a (lower triangle); 0 on success */
static int nhr_chol(double *a, int n)
{
    int i, j, k;
    for (j = 0; j < n; ++j) {
        double dj = a[j + n * j];
        for (k = 0; k < j; ++k) dj -= a[j + n * k] * a[j + n * k];
        if (!(dj > NHR_PIVOT_MIN * NHR_PIVOT_MIN) || !nhr_fin(dj)) return 1;
        dj = sqrt(dj);
        a[j + n * j] = dj;
        for (i = j + 1; i < n; ++i) {
            double v = a[i + n * j];
            for (k = 0; k < j; ++k) v -= a[i + n * k] * a[j + n * k];
            a[i + n * j] = v / dj;
        }
    }
    return 0;
}

/* solve L L^T z = v in place */
static void nhr_cholsolve(const double *L, int n, double *v)
{
    int i, k;
    for (i = 0; i < n; ++i) {
        double t = v[i];
        for (k = 0; k < i; ++k) t -= L[i + n * k] * v[k];
        v[i] = t / L[i + n * i];
    }
    for (i = n - 1; i >= 0; --i) {
        double t = v[i];
        for (k = i + 1; k < n; ++k) t -= L[k + n * i] * v[k];
        v[i] = t / L[i + n * i];
    }
}

/* ------------------------------------------------------------------------ evaluations */
/* F, l, c at the point (x, u, sv) into (F, c), objective into *obj; 0 on success */
static int nhr_eval_values(nhr_solver *s, const nhr_problem *p, const double *x,
                           const double *u, double *F, double *c, double *gv, double *obj)
{
    int k, i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H, ng = s->d.ng;
    double acc = 0.0, lk;
    for (k = 0; k < H; ++k) {
        if (p->dyn(p->user, k, x + k * nx, u + k * nu, F + k * nx, NULL, NULL)) return 1;
        if (p->cost(p->user, k, x + k * nx, u + k * nu, &lk, NULL)) return 1;
        acc += lk;
        for (i = 0; i < nx; ++i) if (!nhr_fin(F[k * nx + i])) return 1;
        if (nc > 0) {
            if (p->path(p->user, k + 1, x + (k + 1) * nx, c + k * nc, NULL)) return 1;
            for (i = 0; i < nc; ++i) if (!nhr_fin(c[k * nc + i])) return 1;
        }
        if (ng > 0) {
            if (p->mixed(p->user, k, x + k * nx, u + k * nu, gv + k * ng, NULL, NULL)) return 1;
            for (i = 0; i < ng; ++i) if (!nhr_fin(gv[k * ng + i])) return 1;
        }
    }
    if (!nhr_fin(acc)) return 1;
    *obj = acc;
    return 0;
}

/* stage k of the first derivatives, after dyn and cost: finite values, path constraints */
static int nhr_stage_first(nhr_solver *s, const nhr_problem *p, int k)
{
    int i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, n = nx + nu;
    for (i = 0; i < nx * nx; ++i) if (!nhr_fin(s->A[k * nx * nx + i])) return 1;
    for (i = 0; i < nx * nu; ++i) if (!nhr_fin(s->B[k * nx * nu + i])) return 1;
    for (i = 0; i < n; ++i) if (!nhr_fin(s->grad[k * n + i])) return 1;
    for (i = 0; i < nx; ++i) if (!nhr_fin(s->F[k * nx + i])) return 1;
    if (nc > 0) {
        if (p->path(p->user, k + 1, s->x + (k + 1) * nx, s->c + k * nc, s->C + k * nc * nx))
            return 1;
        for (i = 0; i < nc * nx; ++i) if (!nhr_fin(s->C[k * nc * nx + i])) return 1;
    }
    if (s->d.ng > 0) {
        int ng = s->d.ng;
        if (p->mixed(p->user, k, s->x + k * nx, s->u + k * nu, s->g + k * ng, s->Gx + k * ng * nx,
                     s->Gu + k * ng * nu))
            return 1;
        for (i = 0; i < ng; ++i) if (!nhr_fin(s->g[k * ng + i])) return 1;
        for (i = 0; i < ng * nx; ++i) if (!nhr_fin(s->Gx[k * ng * nx + i])) return 1;
        for (i = 0; i < ng * nu; ++i) if (!nhr_fin(s->Gu[k * ng * nu + i])) return 1;
    }
    return 0;
}

/* stage k of the second derivatives, after hess: finite values, the path Hessian */
static int nhr_stage_second(nhr_solver *s, const nhr_problem *p, int k)
{
    int i, nx = s->d.nx, nc = s->d.nc, n = nx + s->d.nu;
    double *Hk = s->Hs + k * n * n, *HPk = s->HP + k * nx * nx;
    for (i = 0; i < n * n; ++i) if (!nhr_fin(Hk[i])) return 1;
    memset(HPk, 0, (size_t)(nx * nx) * sizeof(double));
    if (nc > 0 && p->path_hess != NULL) {
        if (p->path_hess(p->user, k + 1, s->x + (k + 1) * nx, s->y + k * nc, HPk)) return 1;
        for (i = 0; i < nx * nx; ++i) if (!nhr_fin(HPk[i])) return 1;
    }
    if (s->d.ng > 0 && p->mixed_hess != NULL) {   /* yg^T g'' into the stage's Hessian */
        if (p->mixed_hess(p->user, k, s->x + k * nx, s->u + k * s->d.nu, s->yg + k * s->d.ng, Hk))
            return 1;
        for (i = 0; i < n * n; ++i) if (!nhr_fin(Hk[i])) return 1;
    }
    return 0;
}

/* second derivatives at the iterate with the current multipliers */
static int nhr_eval_second(nhr_solver *s, const nhr_problem *p)
{
    int k, nx = s->d.nx, nu = s->d.nu, H = s->d.H, n = nx + nu;
    for (k = 0; k < H; ++k) {
        if (p->hess(p->user, k, s->x + k * nx, s->u + k * nu, s->lam + k * nx, 1.0,
                    s->Hs + k * n * n))
            return 1;
        if (nhr_stage_second(s, p, k)) return 1;
    }
    return 0;
}

/* derivatives at the iterate (values F, c, obj too); Fknown: F(x_k, u_k) is already in Ft
 * (the accepted trial point's values), dyn is asked for the Jacobians only.  second: the
 * Hessians with the current multipliers as well -- with p->derivs in the same call per
 * stage (the Jacobians, gradient and Hessian share their subexpressions), else by hess
 * after the first derivatives; the same values either way */
static int nhr_eval(nhr_solver *s, const nhr_problem *p, int Fknown, int second)
{
    int k, nx = s->d.nx, nu = s->d.nu, H = s->d.H, n = nx + nu;
    int fused = second && p->derivs != NULL;
    double acc = 0.0, lk;
    if (Fknown) memcpy(s->F, s->Ft, (size_t)(H * nx) * sizeof(double));
    for (k = 0; k < H; ++k) {
        const double *xk = s->x + k * nx, *uk = s->u + k * nu;
        double *Fk = Fknown ? NULL : s->F + k * nx, *Ak = s->A + k * nx * nx;
        double *Bk = s->B + k * nx * nu, *gk = s->grad + k * n;
        if (fused) {
            if (Fk != NULL && p->dyn(p->user, k, xk, uk, Fk, NULL, NULL)) return 1;
            if (p->cost(p->user, k, xk, uk, &lk, NULL)) return 1;
            if (p->derivs(p->user, k, xk, uk, s->lam + k * nx, 1.0, Ak, Bk, gk, s->Hs + k * n * n))
                return 1;
        } else if (p->dyn(p->user, k, xk, uk, Fk, Ak, Bk) || p->cost(p->user, k, xk, uk, &lk, gk)) {
            return 1;
        }
        acc += lk;
        if (nhr_stage_first(s, p, k) || (fused && nhr_stage_second(s, p, k))) return 1;
    }
    if (!nhr_fin(acc)) return 1;
    s->obj = acc;
    return second && !fused ? nhr_eval_second(s, p) : 0;
}

/* ------------------------------------------------------------------------ measures */
static double nhr_theta(const nhr_solver *s, const double *x, const double *sv, const double *F,
                        const double *c, const double *tv, const double *gv)
{
    int i, nx = s->d.nx, nc = s->d.nc, H = s->d.H;
    double t = 0.0;
    for (i = 0; i < H * nx; ++i) t += fabs(x[nx + i] - F[i]);
    for (i = 0; i < H * nc; ++i) t += fabs(c[i] - sv[i]);
    for (i = 0; i < H * s->d.ng; ++i) t += fabs(gv[i] - tv[i]);
    return t;
}

static double nhr_barrier(const nhr_solver *s, const nhr_problem *p, const double *u,
                          const double *sv, const double *tv, double mu)
{
    int k, i, nu = s->d.nu, nc = s->d.nc, H = s->d.H, ng = s->d.ng;
    double acc = 0.0;
    for (k = 0; k < H; ++k) {
        for (i = 0; i < nu; ++i)
            acc += log(u[k * nu + i] - p->lbu[i]) + log(p->ubu[i] - u[k * nu + i]);
        for (i = 0; i < nc; ++i) {
            if (nhr_hasl(p, i)) acc += log(sv[k * nc + i] - p->lbc[i]);
            if (nhr_hasu(p, i)) acc += log(p->ubc[i] - sv[k * nc + i]);
        }
        for (i = 0; i < ng; ++i) {
            if (nhr_hasgl(p, i)) acc += log(tv[k * ng + i] - p->lbg[i]);
            if (nhr_hasgu(p, i)) acc += log(p->ubg[i] - tv[k * ng + i]);
        }
    }
    return -mu * acc;
}

typedef struct { double du, pr, co, sd, sc, avg, mincompl; int ncompl; } nhr_err;

/* optimality errors at the iterate (Ipopt's scaled NLP error with s_max = 100) */
static void nhr_errors(const nhr_solver *s, const nhr_problem *p, double mu, nhr_err *e)
{
    int k, i, j, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H, n = nx + nu, ng = s->d.ng;
    double du = 0.0, pr = 0.0, co = 0.0, sm = 0.0, sz = 0.0, csum = 0.0, cmin = 1e300;
    int nm = 0, nz = 0;
    for (k = 0; k < H; ++k) {
        const double *g = s->grad + k * n, *Bk = s->B + k * nx * nu, *lk = s->lam + k * nx;
        for (j = 0; j < nu; ++j) {
            int t = k * nu + j;
            double v = g[nx + j] - s->zl[t] + s->zu[t], sl = s->u[t] - p->lbu[j],
                   su = p->ubu[j] - s->u[t];
            for (i = 0; i < nx; ++i) v -= Bk[i + nx * j] * lk[i];
            for (i = 0; i < ng; ++i) v += s->Gu[k * ng * nu + i + ng * j] * s->yg[k * ng + i];
            du = nhr_max(du, fabs(v));
            co = nhr_max(co, nhr_max(fabs(sl * s->zl[t] - mu), fabs(su * s->zu[t] - mu)));
            csum += sl * s->zl[t] + su * s->zu[t];
            cmin = nhr_min(cmin, nhr_min(sl * s->zl[t], su * s->zu[t]));
            sz += s->zl[t] + s->zu[t];
            nz += 2;
        }
        for (j = 0; j < nx; ++j) {   /* stationarity in x_{k+1} */
            double v = s->lam[k * nx + j];
            if (k + 1 < H) {
                const double *A1 = s->A + (k + 1) * nx * nx, *l1 = s->lam + (k + 1) * nx;
                v += s->grad[(k + 1) * n + j];
                for (i = 0; i < nx; ++i) v -= A1[i + nx * j] * l1[i];
                for (i = 0; i < ng; ++i)
                    v += s->Gx[(k + 1) * ng * nx + i + ng * j] * s->yg[(k + 1) * ng + i];
            }
            for (i = 0; i < nc; ++i) v += s->C[k * nc * nx + i + nc * j] * s->y[k * nc + i];
            du = nhr_max(du, fabs(v));
            pr = nhr_max(pr, fabs(s->x[(k + 1) * nx + j] - s->F[k * nx + j]));
            sm += fabs(s->lam[k * nx + j]);
            ++nm;
        }
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            double v = -s->y[t] - s->vl[t] + s->vu[t];
            du = nhr_max(du, fabs(v));
            pr = nhr_max(pr, fabs(s->c[t] - s->s[t]));
            sm += fabs(s->y[t]);
            ++nm;
            if (nhr_hasl(p, i)) {
                double sl = s->s[t] - p->lbc[i];
                co = nhr_max(co, fabs(sl * s->vl[t] - mu));
                csum += sl * s->vl[t]; cmin = nhr_min(cmin, sl * s->vl[t]);
                sz += s->vl[t]; ++nz;
            }
            if (nhr_hasu(p, i)) {
                double su = p->ubc[i] - s->s[t];
                co = nhr_max(co, fabs(su * s->vu[t] - mu));
                csum += su * s->vu[t]; cmin = nhr_min(cmin, su * s->vu[t]);
                sz += s->vu[t]; ++nz;
            }
        }
        for (i = 0; i < ng; ++i) {   /* the mixed rows g_k(x_k, u_k) - t_k */
            int t = k * ng + i;
            double v = -s->yg[t] - s->wl[t] + s->wu[t];
            du = nhr_max(du, fabs(v));
            pr = nhr_max(pr, fabs(s->g[t] - s->sg[t]));
            sm += fabs(s->yg[t]);
            ++nm;
            if (nhr_hasgl(p, i)) {
                double sl = s->sg[t] - p->lbg[i];
                co = nhr_max(co, fabs(sl * s->wl[t] - mu));
                csum += sl * s->wl[t]; cmin = nhr_min(cmin, sl * s->wl[t]);
                sz += s->wl[t]; ++nz;
            }
            if (nhr_hasgu(p, i)) {
                double su = p->ubg[i] - s->sg[t];
                co = nhr_max(co, fabs(su * s->wu[t] - mu));
                csum += su * s->wu[t]; cmin = nhr_min(cmin, su * s->wu[t]);
                sz += s->wu[t]; ++nz;
            }
        }
    }
    e->du = du; e->pr = pr; e->co = co;
    e->sd = nhr_max(100.0, (sm + sz) / (double)(nm + nz)) / 100.0;
    e->sc = nhr_max(100.0, sz / (double)nz) / 100.0;
    e->avg = csum / (double)nz;
    e->mincompl = cmin;
    e->ncompl = nz;
}

static double nhr_kkt(const nhr_err *e)
{
    return nhr_max(e->du / e->sd, nhr_max(e->pr, e->co / e->sc));
}

/* ------------------------------------------------------------------------ Newton step */
static void nhr_assemble_path(nhr_solver *s, const nhr_problem *p, double mu, int withQ);

/* condensed LQ data for barrier parameter mu */
static void nhr_assemble(nhr_solver *s, const nhr_problem *p, double mu)
{
    int k, i, j, a, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H, n = nx + nu;
    for (k = 0; k < H; ++k) {
        const double *Hk = s->Hs + k * n * n, *g = s->grad + k * n;
        double *Rk = s->R + k * nu * nu, *Sk = s->S + k * nu * nx, *rk = s->r + k * nu;
        for (a = 0; a < nu; ++a) {
            int t = k * nu + a;
            double sl = s->u[t] - p->lbu[a], su = p->ubu[a] - s->u[t];
            for (j = 0; j < nu; ++j) Rk[a + nu * j] = Hk[(nx + a) + n * (nx + j)];
            Rk[a + nu * a] += s->zl[t] / sl + s->zu[t] / su;
            for (j = 0; j < nx; ++j) Sk[a + nu * j] = Hk[(nx + a) + n * j];
            rk[a] = g[nx + a] - mu / sl + mu / su;
        }
        for (i = 0; i < nx; ++i) s->b[k * nx + i] = s->F[k * nx + i] - s->x[(k + 1) * nx + i];
    }
    for (i = 0; i < H * nc; ++i) s->rc[i] = s->c[i] - s->s[i];
    for (i = 0; i < H * s->d.ng; ++i) s->rg[i] = s->g[i] - s->sg[i];
    nhr_assemble_path(s, p, mu, 1);
}

/* the mixed rows' barrier terms and Newton residuals rg (after the path rows): with
 * sig = wl/(t-lbg) + wu/(ubg-t) and rs = -mu/(t-lbg) + mu/(ubg-t) per row,
 *   [Q S^T; S R] += [G_x G_u]^T diag(sig) [G_x G_u],  [q; r] += [G_x G_u]^T (sig rg + rs)
 * (the yg terms cancel as for the path rows); withQ = 0 (second-order correction): only the
 * linear terms, r_k recomputed from its barrier part first */
static void nhr_assemble_mixed(nhr_solver *s, const nhr_problem *p, double mu, int withQ)
{
    int k, i, j, a, nx = s->d.nx, nu = s->d.nu, ng = s->d.ng, H = s->d.H, n = nx + nu;
    for (k = 0; k < H; ++k) {
        const double *Gxk = s->Gx + k * ng * nx, *Guk = s->Gu + k * ng * nu;
        double *Qk = s->Q + k * nx * nx, *qk = s->q + k * nx;
        double *Rk = s->R + k * nu * nu, *Sk = s->S + k * nu * nx, *rk = s->r + k * nu;
        if (!withQ)
            for (a = 0; a < nu; ++a) {
                int t = k * nu + a;
                double sl = s->u[t] - p->lbu[a], su = p->ubu[a] - s->u[t];
                rk[a] = s->grad[k * n + nx + a] - mu / sl + mu / su;
            }
        for (a = 0; a < ng; ++a) {
            int t = k * ng + a;
            double sig = 0.0, rs = 0.0, v;
            if (nhr_hasgl(p, a)) {
                double sl = s->sg[t] - p->lbg[a];
                sig += s->wl[t] / sl; rs -= mu / sl;
            }
            if (nhr_hasgu(p, a)) {
                double su = p->ubg[a] - s->sg[t];
                sig += s->wu[t] / su; rs += mu / su;
            }
            v = sig * s->rg[t] + rs;
            for (i = 0; i < nu; ++i) rk[i] += Guk[a + ng * i] * v;
            if (k >= 1) for (i = 0; i < nx; ++i) qk[i] += Gxk[a + ng * i] * v;
            if (sig == 0.0 || !withQ) continue;
            for (j = 0; j < nu; ++j)
                for (i = 0; i < nu; ++i) Rk[i + nu * j] += sig * Guk[a + ng * i] * Guk[a + ng * j];
            for (j = 0; j < nx; ++j)
                for (i = 0; i < nu; ++i) Sk[i + nu * j] += sig * Guk[a + ng * i] * Gxk[a + ng * j];
            if (k >= 1)
                for (j = 0; j < nx; ++j)
                    for (i = 0; i < nx; ++i) Qk[i + nx * j] += sig * Gxk[a + ng * i] * Gxk[a + ng * j];
        }
    }
}

/* Q_k (if withQ) and q_k for k = 1..H from the path residuals rc (and the mixed rows' rg) */
static void nhr_assemble_path(nhr_solver *s, const nhr_problem *p, double mu, int withQ)
{
    int k, i, j, a, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H, n = nx + nu;
    for (k = 1; k <= H; ++k) {
        double *Qk = s->Q + k * nx * nx, *qk = s->q + k * nx;
        const double *HPk = s->HP + (k - 1) * nx * nx, *Ck = s->C + (k - 1) * nc * nx;
        if (withQ)
            for (j = 0; j < nx; ++j)
                for (i = 0; i < nx; ++i)
                    Qk[i + nx * j] = HPk[i + nx * j] + (k < H ? s->Hs[k * n * n + i + n * j] : 0.0);
        for (i = 0; i < nx; ++i) qk[i] = k < H ? s->grad[k * n + i] : 0.0;
        for (a = 0; a < nc; ++a) {
            int t = (k - 1) * nc + a;
            double sig = 0.0, rs = 0.0, rc = s->rc[t];
            if (nhr_hasl(p, a)) {
                double sl = s->s[t] - p->lbc[a];
                sig += s->vl[t] / sl; rs -= mu / sl;
            }
            if (nhr_hasu(p, a)) {
                double su = p->ubc[a] - s->s[t];
                sig += s->vu[t] / su; rs += mu / su;
            }
            /* q += C^T (Sigma rc + rs + y) - C^T y: the y terms cancel (primal-dual) */
            for (i = 0; i < nx; ++i) qk[i] += Ck[a + nc * i] * (sig * rc + rs);
            if (sig != 0.0 && withQ)
                for (j = 0; j < nx; ++j)
                    for (i = 0; i < nx; ++i)
                        Qk[i + nx * j] += sig * Ck[a + nc * i] * Ck[a + nc * j];
        }
    }
    if (s->d.ng > 0) nhr_assemble_mixed(s, p, mu, withQ);
}

/* the inertia correction added to a diagonal entry h_ii of a stage Hessian */
static double nhr_reg(double delta, double hii) { return delta * (1.0 + NHR_REG_SCALED * fabs(hii)); }

/* backward Riccati recursion with the inertia correction delta on the stage Hessians; 0 if
 * every reduced Hessian R_k + B_k^T P_{k+1} B_k is positive definite */
static int nhr_backward(nhr_solver *s, double delta)
{
    int k, i, j, l, a, c2, nx = NHR_BW_NX(s->d), nu = NHR_BW_NU(s->d), H = s->d.H;
    double *PH = s->P + H * nx * nx;
    ++s->nfact;
    for (i = 0; i < nx * nx; ++i) PH[i] = s->Q[H * nx * nx + i];
    for (i = 0; i < nx; ++i) PH[i + nx * i] += nhr_reg(delta, PH[i + nx * i]);
    for (i = 0; i < nx; ++i) s->p[H * nx + i] = s->q[H * nx + i];
    for (k = H - 1; k >= 0; --k) {
        const double *P = s->P + (k + 1) * nx * nx, *pv = s->p + (k + 1) * nx;
        const double *A = s->A + k * nx * nx, *B = s->B + k * nx * nu, *bk = s->b + k * nx;
        double *Kk = s->K + k * nu * nx, *kk = s->kff + k * nu;
        for (j = 0; j < nx; ++j)
            for (i = 0; i < nx; ++i) {
                double v = 0.0;
                for (l = 0; l < nx; ++l) v += P[i + nx * l] * A[l + nx * j];
                s->PA[i + nx * j] = v;
            }
        for (j = 0; j < nu; ++j)
            for (i = 0; i < nx; ++i) {
                double v = 0.0;
                for (l = 0; l < nx; ++l) v += P[i + nx * l] * B[l + nx * j];
                s->PB[i + nx * j] = v;
            }
        for (i = 0; i < nx; ++i) {
            double v = pv[i];
            for (l = 0; l < nx; ++l) v += P[i + nx * l] * bk[l];
            s->pb[i] = v;
        }
        for (c2 = 0; c2 < nu; ++c2)
            for (a = 0; a < nu; ++a) {
                double v = s->R[k * nu * nu + a + nu * c2] + (a == c2 ? nhr_reg(delta, s->R[k * nu * nu + a + nu * a]) : 0.0);
                for (i = 0; i < nx; ++i) v += B[i + nx * a] * s->PB[i + nx * c2];
                s->Rb[a + nu * c2] = v;
            }
        for (j = 0; j < nx; ++j)
            for (a = 0; a < nu; ++a) {
                double v = s->S[k * nu * nx + a + nu * j];
                for (i = 0; i < nx; ++i) v += B[i + nx * a] * s->PA[i + nx * j];
                s->Sb[a + nu * j] = v;
            }
        for (a = 0; a < nu; ++a) {
            double v = s->r[k * nu + a];
            for (i = 0; i < nx; ++i) v += B[i + nx * a] * s->pb[i];
            s->hv[a] = v;
        }
        /* symmetrise (B^T P B in floating point) before the factorisation */
        for (c2 = 0; c2 < nu; ++c2)
            for (a = c2 + 1; a < nu; ++a) {
                double v = 0.5 * (s->Rb[a + nu * c2] + s->Rb[c2 + nu * a]);
                s->Rb[a + nu * c2] = s->Rb[c2 + nu * a] = v;
            }
        if (nhr_chol(s->Rb, nu)) return 1;
        for (j = 0; j < nx; ++j) {
            for (a = 0; a < nu; ++a) s->tmp[a] = s->Sb[a + nu * j];
            nhr_cholsolve(s->Rb, nu, s->tmp);
            for (a = 0; a < nu; ++a) Kk[a + nu * j] = -s->tmp[a];
        }
        for (a = 0; a < nu; ++a) s->tmp[a] = s->hv[a];
        nhr_cholsolve(s->Rb, nu, s->tmp);
        for (a = 0; a < nu; ++a) kk[a] = -s->tmp[a];
        if (k >= 1) {
            double *Pk = s->P + k * nx * nx, *pk = s->p + k * nx;
            const double *Qk = s->Q + k * nx * nx;
            for (j = 0; j < nx; ++j)
                for (i = 0; i < nx; ++i) {
                    double v = Qk[i + nx * j] + (i == j ? nhr_reg(delta, Qk[i + nx * i]) : 0.0);
                    for (l = 0; l < nx; ++l) v += A[l + nx * i] * s->PA[l + nx * j];
                    for (a = 0; a < nu; ++a) v += s->Sb[a + nu * i] * Kk[a + nu * j];
                    Pk[i + nx * j] = v;
                }
            for (j = 0; j < nx; ++j)
                for (i = j + 1; i < nx; ++i) {
                    double v = 0.5 * (Pk[i + nx * j] + Pk[j + nx * i]);
                    Pk[i + nx * j] = Pk[j + nx * i] = v;
                }
            for (i = 0; i < nx; ++i) {
                double v = s->q[k * nx + i];
                for (l = 0; l < nx; ++l) v += A[l + nx * i] * s->pb[l];
                for (a = 0; a < nu; ++a) v += s->Sb[a + nu * i] * kk[a];
                pk[i] = v;
            }
        }
    }
    return 0;
}

/* one stage of the forward pass: du_k = k_k + K_k dx_k, dx_{k+1} = A dx_k + B du_k + b_k,
 * and the multiplier step from lam+_k = -(P_{k+1} dx_{k+1} + p_{k+1}) */
static void nhr_forward_stage(nhr_solver *s, int k)
{
    int i, j, a, nx = s->d.nx, nu = s->d.nu;
    const double *A = s->A + k * nx * nx, *B = s->B + k * nx * nu, *dxk = s->dx + k * nx;
    const double *Kk = s->K + k * nu * nx, *P1 = s->P + (k + 1) * nx * nx;
    double *duk = s->du + k * nu, *dx1 = s->dx + (k + 1) * nx;
    for (a = 0; a < nu; ++a) {
        double v = s->kff[k * nu + a];
        for (j = 0; j < nx; ++j) v += Kk[a + nu * j] * dxk[j];
        duk[a] = v;
    }
    for (i = 0; i < nx; ++i) {
        double v = s->b[k * nx + i];
        for (j = 0; j < nx; ++j) v += A[i + nx * j] * dxk[j];
        for (a = 0; a < nu; ++a) v += B[i + nx * a] * duk[a];
        dx1[i] = v;
    }
    for (i = 0; i < nx; ++i) {
        double v = s->p[(k + 1) * nx + i];
        for (j = 0; j < nx; ++j) v += P1[i + nx * j] * dx1[j];
        s->dlam[k * nx + i] = -v - s->lam[k * nx + i];
    }
}

/* forward pass: dx, du, dlam; then the eliminated slacks and duals */
static void nhr_forward(nhr_solver *s, const nhr_problem *p, double mu)
{
    int k, i, j, a, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    for (i = 0; i < nx; ++i) s->dx[i] = 0.0;
    for (k = 0; k < H; ++k) {
        const double *duk = s->du + k * nu, *dx1 = s->dx + (k + 1) * nx;
        nhr_forward_stage(s, k);
        for (a = 0; a < nu; ++a) {
            int t = k * nu + a;
            double sl = s->u[t] - p->lbu[a], su = p->ubu[a] - s->u[t];
            s->dzl[t] = mu / sl - s->zl[t] - s->zl[t] / sl * duk[a];
            s->dzu[t] = mu / su - s->zu[t] + s->zu[t] / su * duk[a];
        }
        for (a = 0; a < nc; ++a) {
            int t = k * nc + a;
            const double *Ck = s->C + k * nc * nx;
            double dsv = s->rc[t], nvl = 0.0, nvu = 0.0;
            for (j = 0; j < nx; ++j) dsv += Ck[a + nc * j] * dx1[j];
            s->ds[t] = dsv;
            if (nhr_hasl(p, a)) {
                double sl = s->s[t] - p->lbc[a];
                nvl = mu / sl - s->vl[t] / sl * dsv;
            }
            if (nhr_hasu(p, a)) {
                double su = p->ubc[a] - s->s[t];
                nvu = mu / su + s->vu[t] / su * dsv;
            }
            s->dvl[t] = nhr_hasl(p, a) ? nvl - s->vl[t] : 0.0;
            s->dvu[t] = nhr_hasu(p, a) ? nvu - s->vu[t] : 0.0;
            s->dy[t] = (-nvl + nvu) - s->y[t];
        }
        for (a = 0; a < s->d.ng; ++a) {   /* mixed rows: dt = rg + G_x dx_k + G_u du_k */
            int ng = s->d.ng, t = k * ng + a;
            const double *Gxk = s->Gx + k * ng * nx, *Guk = s->Gu + k * ng * nu;
            const double *dxk = s->dx + k * nx;
            double dsv = s->rg[t], nvl = 0.0, nvu = 0.0;
            for (j = 0; j < nx; ++j) dsv += Gxk[a + ng * j] * dxk[j];
            for (j = 0; j < nu; ++j) dsv += Guk[a + ng * j] * duk[j];
            s->dsg[t] = dsv;
            if (nhr_hasgl(p, a)) {
                double sl = s->sg[t] - p->lbg[a];
                nvl = mu / sl - s->wl[t] / sl * dsv;
            }
            if (nhr_hasgu(p, a)) {
                double su = p->ubg[a] - s->sg[t];
                nvu = mu / su + s->wu[t] / su * dsv;
            }
            s->dwl[t] = nhr_hasgl(p, a) ? nvl - s->wl[t] : 0.0;
            s->dwu[t] = nhr_hasgu(p, a) ? nvu - s->wu[t] : 0.0;
            s->dyg[t] = (-nvl + nvu) - s->yg[t];
        }
    }
}

/* Ipopt's inertia correction schedule around the Riccati factorisation */
/* Note: the probing oracle calls this twice per iteration on the same matrices; the second
 * call deliberately restarts the schedule (0, then delta_last/3, ...) instead of reusing the
 * first call's delta: reusing it (one factorisation less) cost 25 % more cold iterations on
 * two trailers, because the restart lets delta shrink twice as fast. */
static int nhr_newton(nhr_solver *s, const nhr_problem *p, double mu)
{
    double delta = 0.0;
    nhr_assemble(s, p, mu);
    for (;;) {
        if (!nhr_backward(s, delta)) break;
        if (delta == 0.0)
            delta = s->delta_last == 0.0 ? 1e-4 : nhr_max(1e-20, s->delta_last / NHR_KMINUS_INV);
        else
            delta *= s->delta_last == 0.0 ? 100.0 : 8.0;
        if (delta > 1e40) return 1;
    }
    if (delta > 0.0) s->delta_last = delta;
    s->delta = delta;
    s->mu_step = mu;
    nhr_forward(s, p, mu);
    return 0;
}

static int nhr_factor_solve_again(nhr_solver *s)
{
    int k, i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    (void)nu; (void)nc;
    if (nhr_backward(s, s->delta)) return 1;
    /* forward pass without the dual recovery (needs the problem's bounds) */
    for (i = 0; i < nx; ++i) s->dx[i] = 0.0;
    for (k = 0; k < H; ++k) nhr_forward_stage(s, k);
    return 0;
}

/* ------------------------------------------------------------------------ line search */
static double nhr_ftb(const double *v, const double *dv, int n, double tau, double amax)
{
    int i;
    for (i = 0; i < n; ++i)
        if (dv[i] < 0.0 && v[i] + amax * dv[i] < (1.0 - tau) * v[i])
            amax = -tau * v[i] / dv[i];
    return amax;
}

/* largest alpha in (0, 1] keeping the u slacks / path slacks (primal) or the bound duals
 * (dual) above (1 - tau) times their value */
static double nhr_alpha_primal(const nhr_solver *s, const nhr_problem *p, double tau)
{
    int k, i, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    double a = 1.0;
    for (k = 0; k < H; ++k) {
        for (i = 0; i < nu; ++i) {
            int t = k * nu + i;
            double sl = s->u[t] - p->lbu[i], su = p->ubu[i] - s->u[t], d = s->du[t], md = -d;
            a = nhr_ftb(&sl, &d, 1, tau, a);
            a = nhr_ftb(&su, &md, 1, tau, a);
        }
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            double d = s->ds[t], md = -d;
            if (nhr_hasl(p, i)) { double sl = s->s[t] - p->lbc[i]; a = nhr_ftb(&sl, &d, 1, tau, a); }
            if (nhr_hasu(p, i)) { double su = p->ubc[i] - s->s[t]; a = nhr_ftb(&su, &md, 1, tau, a); }
        }
        for (i = 0; i < s->d.ng; ++i) {
            int t = k * s->d.ng + i;
            double d = s->dsg[t], md = -d;
            if (nhr_hasgl(p, i)) { double sl = s->sg[t] - p->lbg[i]; a = nhr_ftb(&sl, &d, 1, tau, a); }
            if (nhr_hasgu(p, i)) { double su = p->ubg[i] - s->sg[t]; a = nhr_ftb(&su, &md, 1, tau, a); }
        }
    }
    return a;
}

static double nhr_alpha_dual(const nhr_solver *s, double tau)
{
    int nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    double a = 1.0;
    a = nhr_ftb(s->zl, s->dzl, H * nu, tau, a);
    a = nhr_ftb(s->zu, s->dzu, H * nu, tau, a);
    a = nhr_ftb(s->vl, s->dvl, H * nc, tau, a);
    a = nhr_ftb(s->vu, s->dvu, H * nc, tau, a);
    if (s->d.ng > 0) {
        a = nhr_ftb(s->wl, s->dwl, H * s->d.ng, tau, a);
        a = nhr_ftb(s->wu, s->dwu, H * s->d.ng, tau, a);
    }
    return a;
}

/* directional derivative of the barrier objective along the primal step */
static double nhr_dphi(const nhr_solver *s, const nhr_problem *p, double mu)
{
    int k, i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H, n = nx + nu;
    double g = 0.0;
    for (k = 0; k < H; ++k) {
        const double *gk = s->grad + k * n;
        if (k > 0) for (i = 0; i < nx; ++i) g += gk[i] * s->dx[k * nx + i];
        for (i = 0; i < nu; ++i) {
            int t = k * nu + i;
            g += (gk[nx + i] - mu / (s->u[t] - p->lbu[i]) + mu / (p->ubu[i] - s->u[t])) * s->du[t];
        }
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            double v = 0.0;
            if (nhr_hasl(p, i)) v -= mu / (s->s[t] - p->lbc[i]);
            if (nhr_hasu(p, i)) v += mu / (p->ubc[i] - s->s[t]);
            g += v * s->ds[t];
        }
        for (i = 0; i < s->d.ng; ++i) {
            int t = k * s->d.ng + i;
            double v = 0.0;
            if (nhr_hasgl(p, i)) v -= mu / (s->sg[t] - p->lbg[i]);
            if (nhr_hasgu(p, i)) v += mu / (p->ubg[i] - s->sg[t]);
            g += v * s->dsg[t];
        }
    }
    return g;
}

static void nhr_trial_point(nhr_solver *s, double alpha)
{
    int i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    for (i = 0; i < nx; ++i) s->xt[i] = s->x[i];
    for (i = nx; i < (H + 1) * nx; ++i) s->xt[i] = s->x[i] + alpha * s->dx[i];
    for (i = 0; i < H * nu; ++i) s->ut[i] = s->u[i] + alpha * s->du[i];
    for (i = 0; i < H * nc; ++i) s->st[i] = s->s[i] + alpha * s->ds[i];
    for (i = 0; i < H * s->d.ng; ++i) s->sgt[i] = s->sg[i] + alpha * s->dsg[i];
}

static int nhr_filter_ok(const nhr_solver *s, double th, double ph)
{
    int j;
    for (j = 0; j < s->nf; ++j)
        if (th >= s->fth[j] && ph >= s->fph[j]) return 0;
    return 1;
}

static void nhr_filter_add(nhr_solver *s, double th, double ph)
{
    int j, m = 0;
    for (j = 0; j < s->nf; ++j)          /* drop the entries the new one dominates */
        if (!(s->fth[j] >= th && s->fph[j] >= ph)) {
            s->fth[m] = s->fth[j]; s->fph[m] = s->fph[j]; ++m;
        }
    s->nf = m;
    if (s->nf == NHR_FMAX) {             /* full: forget the oldest */
        for (j = 1; j < s->nf; ++j) { s->fth[j - 1] = s->fth[j]; s->fph[j - 1] = s->fph[j]; }
        --s->nf;
    }
    s->fth[s->nf] = th; s->fph[s->nf] = ph; ++s->nf;
}

/* a <= b up to Ipopt's relative tolerance 10 eps |ref| */
static int nhr_le(double a, double b, double ref) { return a - b <= 10.0 * DBL_EPSILON * fabs(ref); }

/* Ipopt's filter acceptance of a trial point (theta_t, phi_t) at step alpha */
static int nhr_accept(const nhr_solver *s, double th, double ph, double tht, double pht,
                      double alpha, double dphi, double theta_min, double theta_max, int *ftype)
{
    *ftype = 0;
    if (!nhr_fin(pht) || !nhr_fin(tht) || tht > theta_max) return 0;
    if (!nhr_filter_ok(s, tht, pht)) return 0;
    if (dphi < 0.0 && th <= theta_min && alpha * pow(-dphi, 2.3) > pow(th, 1.1)) {
        /* f-type: Armijo on the barrier objective */
        if (nhr_le(pht - ph, 1e-8 * alpha * dphi, ph)) { *ftype = 1; return 1; }
        return 0;
    }
    return nhr_le(tht, (1.0 - 1e-5) * th, th) || nhr_le(pht, ph - 1e-8 * th, ph);
}

/* accept the trial point (xt, ut, st, Ft, ct) as the new primal iterate */
static void nhr_take_trial(nhr_solver *s)
{
    int nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    memcpy(s->x, s->xt, (size_t)((H + 1) * nx) * sizeof(double));
    memcpy(s->u, s->ut, (size_t)(H * nu) * sizeof(double));
    if (nc > 0) memcpy(s->s, s->st, (size_t)(H * nc) * sizeof(double));
    if (s->d.ng > 0) memcpy(s->sg, s->sgt, (size_t)(H * s->d.ng) * sizeof(double));
}

static void nhr_update_duals(nhr_solver *s, const nhr_problem *p, double ap, double ad, double mu)
{
    int k, i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    const double ks = 1e10;
    for (i = 0; i < H * nx; ++i) s->lam[i] += ap * s->dlam[i];
    for (i = 0; i < H * nc; ++i) s->y[i] += ap * s->dy[i];
    for (i = 0; i < H * s->d.ng; ++i) s->yg[i] += ap * s->dyg[i];
    for (k = 0; k < H; ++k) {
        for (i = 0; i < nu; ++i) {
            int t = k * nu + i;
            double sl = s->u[t] - p->lbu[i], su = p->ubu[i] - s->u[t];
            s->zl[t] += ad * s->dzl[t];
            s->zu[t] += ad * s->dzu[t];
            s->zl[t] = nhr_max(nhr_min(s->zl[t], ks * mu / sl), mu / (ks * sl));
            s->zu[t] = nhr_max(nhr_min(s->zu[t], ks * mu / su), mu / (ks * su));
        }
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            if (nhr_hasl(p, i)) {
                double sl = s->s[t] - p->lbc[i];
                s->vl[t] += ad * s->dvl[t];
                s->vl[t] = nhr_max(nhr_min(s->vl[t], ks * mu / sl), mu / (ks * sl));
            }
            if (nhr_hasu(p, i)) {
                double su = p->ubc[i] - s->s[t];
                s->vu[t] += ad * s->dvu[t];
                s->vu[t] = nhr_max(nhr_min(s->vu[t], ks * mu / su), mu / (ks * su));
            }
        }
        for (i = 0; i < s->d.ng; ++i) {
            int t = k * s->d.ng + i;
            if (nhr_hasgl(p, i)) {
                double sl = s->sg[t] - p->lbg[i];
                s->wl[t] += ad * s->dwl[t];
                s->wl[t] = nhr_max(nhr_min(s->wl[t], ks * mu / sl), mu / (ks * sl));
            }
            if (nhr_hasgu(p, i)) {
                double su = p->ubg[i] - s->sg[t];
                s->wu[t] += ad * s->dwu[t];
                s->wu[t] = nhr_max(nhr_min(s->wu[t], ks * mu / su), mu / (ks * su));
            }
        }
    }
}

/* restoration: forward-simulate the states from x_0 with the inputs ut (theta_dyn = 0),
 * slacks = c(x) pushed inside their bounds; result in the trial buffers.  0 on success */
static int nhr_restore(nhr_solver *s, const nhr_problem *p)
{
    int k, i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    double lk, acc = 0.0;
    for (i = 0; i < nx; ++i) s->xt[i] = s->x[i];
    for (k = 0; k < H; ++k) {
        if (p->dyn(p->user, k, s->xt + k * nx, s->ut + k * nu, s->Ft + k * nx, NULL, NULL)) return 1;
        for (i = 0; i < nx; ++i) {
            if (!nhr_fin(s->Ft[k * nx + i])) return 1;
            s->xt[(k + 1) * nx + i] = s->Ft[k * nx + i];
        }
        if (p->cost(p->user, k, s->xt + k * nx, s->ut + k * nu, &lk, NULL)) return 1;
        acc += lk;
        if (nc > 0) {
            if (p->path(p->user, k + 1, s->xt + (k + 1) * nx, s->ct + k * nc, NULL)) return 1;
            for (i = 0; i < nc; ++i) {
                if (!nhr_fin(s->ct[k * nc + i])) return 1;
                s->st[k * nc + i] = nhr_push(s->ct[k * nc + i], p->lbc[i], p->ubc[i], 1e-8,
                                             nhr_hasl(p, i), nhr_hasu(p, i));
            }
        }
        if (s->d.ng > 0) {
            int ng = s->d.ng;
            if (p->mixed(p->user, k, s->xt + k * nx, s->ut + k * nu, s->gt + k * ng, NULL, NULL))
                return 1;
            for (i = 0; i < ng; ++i) {
                if (!nhr_fin(s->gt[k * ng + i])) return 1;
                s->sgt[k * ng + i] = nhr_push(s->gt[k * ng + i], p->lbg[i], p->ubg[i], 1e-8,
                                              nhr_hasgl(p, i), nhr_hasgu(p, i));
            }
        }
    }
    return nhr_fin(acc) ? 0 : 1;
}

/* the trial point of step alpha by a closed-loop rollout through the nonlinear dynamics:
 * u_k(alpha) = u_k + alpha k_k + K_k (x_k(alpha) - x_k), x_{k+1}(alpha) = F(x_k(alpha), u_k(alpha))
 * (the Riccati feedback of the Newton step; to first order the Newton step itself when the
 * iterate is dynamically feasible).  The dynamics hold exactly at the trial point; the
 * slacks move linearly.  Returns 1 if an input leaves its fraction-to-the-boundary margin
 * or an evaluation fails. */
static int nhr_rollout_trial(nhr_solver *s, const nhr_problem *p, double alpha, double tau,
                             double *obj)
{
    int k, i, j, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    double acc = 0.0, lk;
    for (i = 0; i < nx; ++i) s->xt[i] = s->x[i];
    for (i = 0; i < H * nc; ++i) s->st[i] = s->s[i] + alpha * s->ds[i];
    for (i = 0; i < H * s->d.ng; ++i) s->sgt[i] = s->sg[i] + alpha * s->dsg[i];
    for (k = 0; k < H; ++k) {
        const double *Kk = s->K + k * nu * nx, *xk = s->x + k * nx, *xtk = s->xt + k * nx;
        double *utk = s->ut + k * nu;
        for (i = 0; i < nu; ++i) {
            double v = s->u[k * nu + i] + alpha * s->kff[k * nu + i];
            double sl = s->u[k * nu + i] - p->lbu[i], su = p->ubu[i] - s->u[k * nu + i];
            for (j = 0; j < nx; ++j) v += Kk[i + nu * j] * (xtk[j] - xk[j]);
            if (!(v - p->lbu[i] >= (1.0 - tau) * sl && p->ubu[i] - v >= (1.0 - tau) * su)) return 1;
            utk[i] = v;
        }
        if (p->dyn(p->user, k, xtk, utk, s->Ft + k * nx, NULL, NULL)) return 1;
        for (i = 0; i < nx; ++i) {
            if (!nhr_fin(s->Ft[k * nx + i])) return 1;
            s->xt[(k + 1) * nx + i] = s->Ft[k * nx + i];
        }
        if (p->cost(p->user, k, xtk, utk, &lk, NULL)) return 1;
        acc += lk;
        if (nc > 0) {
            if (p->path(p->user, k + 1, s->xt + (k + 1) * nx, s->ct + k * nc, NULL)) return 1;
            for (i = 0; i < nc; ++i) if (!nhr_fin(s->ct[k * nc + i])) return 1;
        }
        if (s->d.ng > 0) {
            int ng = s->d.ng;
            if (p->mixed(p->user, k, xtk, utk, s->gt + k * ng, NULL, NULL)) return 1;
            for (i = 0; i < ng; ++i) if (!nhr_fin(s->gt[k * ng + i])) return 1;
        }
    }
    if (!nhr_fin(acc)) return 1;
    *obj = acc;
    return 0;
}

/* average complementarity after the step (alpha_p, alpha_d) */
static double nhr_compl_after(const nhr_solver *s, const nhr_problem *p, double ap, double ad)
{
    int k, i, nu = s->d.nu, nc = s->d.nc, H = s->d.H, n = 0;
    double acc = 0.0;
    for (k = 0; k < H; ++k) {
        for (i = 0; i < nu; ++i) {
            int t = k * nu + i;
            double sl = s->u[t] - p->lbu[i] + ap * s->du[t], su = p->ubu[i] - s->u[t] - ap * s->du[t];
            acc += sl * (s->zl[t] + ad * s->dzl[t]) + su * (s->zu[t] + ad * s->dzu[t]);
            n += 2;
        }
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            if (nhr_hasl(p, i)) {
                acc += (s->s[t] + ap * s->ds[t] - p->lbc[i]) * (s->vl[t] + ad * s->dvl[t]);
                ++n;
            }
            if (nhr_hasu(p, i)) {
                acc += (p->ubc[i] - s->s[t] - ap * s->ds[t]) * (s->vu[t] + ad * s->dvu[t]);
                ++n;
            }
        }
        for (i = 0; i < s->d.ng; ++i) {
            int t = k * s->d.ng + i;
            if (nhr_hasgl(p, i)) {
                acc += (s->sg[t] + ap * s->dsg[t] - p->lbg[i]) * (s->wl[t] + ad * s->dwl[t]);
                ++n;
            }
            if (nhr_hasgu(p, i)) {
                acc += (p->ubg[i] - s->sg[t] - ap * s->dsg[t]) * (s->wu[t] + ad * s->dwu[t]);
                ++n;
            }
        }
    }
    return acc / (double)n;
}

/* ------------------------------------------------------------------------ solve */
static void nhr_loqo(const nhr_err *e, double *mu)
{
    double xi = e->avg > 0.0 ? e->mincompl / e->avg : 1.0, sg;
    if (!(xi > 1e-300)) xi = 1e-300;
    sg = nhr_min(0.05 * (1.0 - xi) / xi, 2.0);
    *mu = 0.1 * sg * sg * sg * e->avg;
}

/* a bound dual of a warm start made usable: >= 1e-9, 1 where not finite; keep (a resumed
 * solve): a positive one as it is */
static double nhr_dual0(double z, int keep)
{
    if (!nhr_fin(z)) return 1.0;
    return keep && z > 0.0 ? z : nhr_max(z, 1e-9);
}

/* a warm start's duals and multipliers as given, made usable (nhr_dual0); the path
 * multipliers and adjoints 0 where not finite */
static void nhr_warm_duals(nhr_solver *s, const nhr_problem *p, int keep)
{
    int k, i, nx = s->d.nx, nu = s->d.nu, nc = s->d.nc, H = s->d.H;
    for (i = 0; i < H * nu; ++i) {
        s->zl[i] = nhr_dual0(s->zl[i], keep);
        s->zu[i] = nhr_dual0(s->zu[i], keep);
    }
    for (k = 0; k < H; ++k)
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            s->vl[t] = nhr_hasl(p, i) ? nhr_dual0(s->vl[t], keep) : 0.0;
            s->vu[t] = nhr_hasu(p, i) ? nhr_dual0(s->vu[t], keep) : 0.0;
            if (!nhr_fin(s->y[t])) s->y[t] = 0.0;
        }
    for (k = 0; k < H; ++k)
        for (i = 0; i < s->d.ng; ++i) {
            int t = k * s->d.ng + i;
            s->wl[t] = nhr_hasgl(p, i) ? nhr_dual0(s->wl[t], keep) : 0.0;
            s->wu[t] = nhr_hasgu(p, i) ? nhr_dual0(s->wu[t], keep) : 0.0;
            if (!nhr_fin(s->yg[t])) s->yg[t] = 0.0;
        }
    for (i = 0; i < H * nx; ++i) if (!nhr_fin(s->lam[i])) s->lam[i] = 0.0;
}

/* push v inside [lo, hi] as a start does (kap); a resumed solve (keep) leaves a value
 * strictly inside as it is */
static double nhr_push0(double v, double lo, double hi, double kap, int hl, int hu, int keep)
{
    if (keep && nhr_fin(v) && (!hl || v > lo) && (!hu || v < hi)) return v;
    return nhr_push(v, lo, hi, kap, hl, hu);
}

/* ------------------------------------------------------------------------ resuming
 * The loop state where a solve stopped, and the slacks of its rows with their bound duals
 * (they live in the workspace only), kept outside the workspace while other solves use it:
 * buf holds nhr_state_doubles(d) doubles.  nhr_state_load puts them back, shifted by
 * `shift` stages (s_k <- s_{k+1}, the last one repeated, as the caller shifts the iterate)
 * with the bound duals multiplied by dscale (the caller's rescaling of the multipliers). */
static size_t nhr_state_doubles(const nhr_dims *d)
{
    return (size_t)(3 * d->H * (d->nc + d->ng) + d->nx);
}

static void nhr_state_save(const nhr_solver *s, nhr_state *st, double *buf)
{
    int H = s->d.H, nc = s->d.nc, ng = s->d.ng, nx = s->d.nx;
    const double *src[6];
    int j, len[6];
    *st = s->rs;
    src[0] = s->s; src[1] = s->vl; src[2] = s->vu; src[3] = s->sg; src[4] = s->wl; src[5] = s->wu;
    for (j = 0; j < 6; ++j) {
        len[j] = H * (j < 3 ? nc : ng);
        if (len[j] > 0) memcpy(buf, src[j], (size_t)len[j] * sizeof(double));
        buf += len[j];
    }
    memcpy(buf, s->x0k, (size_t)nx * sizeof(double));
}

static void nhr_state_load(nhr_solver *s, const nhr_state *st, const double *buf, int shift,
                           double dscale)
{
    int H = s->d.H, nx = s->d.nx, j, k, i;
    double *dst[6];
    s->rs = *st;
    s->rs.changed = shift != 0 || dscale != 1.0;
    s->rs.dscale = dscale;
    dst[0] = s->s; dst[1] = s->vl; dst[2] = s->vu; dst[3] = s->sg; dst[4] = s->wl; dst[5] = s->wu;
    for (j = 0; j < 6; ++j) {
        int m = j < 3 ? s->d.nc : s->d.ng;
        double f = j == 0 || j == 3 ? 1.0 : dscale;
        for (k = 0; k < H; ++k) {
            int src = k + shift < H ? k + shift : H - 1;
            for (i = 0; i < m; ++i) dst[j][k * m + i] = buf[src * m + i] * f;
        }
        buf += H * m;
    }
    memcpy(s->x0k, buf, (size_t)nx * sizeof(double));
}

/* the kind of solve a kept state continues (1 warm, 0 cold; 1 if nothing is kept) */
static int nhr_state_warm(const nhr_state *st) { return st->valid ? st->warm : 1; }

static int nhr_solve(nhr_solver *s, const nhr_problem *p, const double *x0,
                     const nhr_options *o, nhr_info *info)
{
    int k, i, nx, nu, nc, H;
    int iter, status = NHR_FAILURE, nacc = 0, acc_iter, free_mode, tiny = 0, nfail = 0;
    int nrest = 0, ls_fail_in_row = 0, nsoc = 0, nshort = 0, rollout, fused0;
    int resume, same = 0, wmode, fresh = 1, cut = 0, nacc_in = 0;
    double tol, acc_tol, mu, mu_min, mu_floor, kkt = 1e300, kkt_acc0 = 0.0, acc0_in = 0.0;
    double theta_max = 0.0, theta_min = 0.0, refs[NHR_NREFS];
    int nrefs = 0;
    nhr_err e;
    nhr_info dummy;
    if (info == NULL) info = &dummy;
    memset(info, 0, sizeof *info);
    if (s == NULL || p == NULL || o == NULL || x0 == NULL || p->dyn == NULL || p->cost == NULL ||
        p->hess == NULL || p->lbu == NULL || p->ubu == NULL ||
        (s->d.nc > 0 && (p->path == NULL || p->lbc == NULL || p->ubc == NULL)) ||
        (s->d.ng > 0 && (p->mixed == NULL || p->lbg == NULL || p->ubg == NULL))) {
        info->status = NHR_FAILURE;
        return NHR_FAILURE;
    }
    nx = s->d.nx; nu = s->d.nu; nc = s->d.nc; H = s->d.H;
    tol = o->tol > 0.0 ? o->tol : 1e-8;
    acc_tol = o->acceptable_tol > 0.0 ? o->acceptable_tol
            : (o->acceptable_tol < 0.0 ? -1.0 : nhr_max(tol, 1e-5));
    acc_iter = o->acceptable_iter > 0 ? o->acceptable_iter : 5;
    mu_floor = tol / 11.0;                 /* Ipopt: tol / (barrier_tol_factor + 1) */
    mu_min = nhr_min(1e-11, 0.5 * tol);
    mu = o->mu_init > 0.0 ? o->mu_init : 0.1;
    free_mode = !o->warm && o->mu_strategy != 1;
    s->delta_last = 0.0; s->delta = 0.0; s->nfact = 0; s->nf = 0;
    /* resume: go on where the last solve stopped (its loop state in s->rs, the iterate as
     * the caller left it).  If neither x_0 nor the problem changed (nhr_state_load), the
     * iterations are those the uncut solve would have made, bit for bit; otherwise the
     * filter's entries belong to another problem (another x_0, the stages shifted, another
     * scale): only the barrier parameter and mode go on, and what NHR_RESUME_KEEP and
     * NHR_RESUME_MASK keep (above) */
    resume = o->resume && s->rs.valid;
    wmode = resume ? s->rs.warm : o->warm;
    if (resume) {
        const nhr_state *r = &s->rs;
        same = !r->changed;
        for (i = 0; i < nx; ++i) if (!(x0[i] == s->x0k[i])) same = 0;
        mu = r->mu; free_mode = r->free_mode; fresh = r->fresh;
        nrefs = r->nrefs;
        for (i = 0; i < nrefs; ++i) refs[i] = r->refs[i];
        if (same || (NHR_RESUME_MASK & 1)) {
            nacc = r->nacc; kkt_acc0 = r->kkt_acc0; tiny = r->tiny; nrest = r->nrest;
            nshort = r->nshort; ls_fail_in_row = r->ls_fail; nsoc = r->nsoc;
        }
        if (same || (NHR_RESUME_MASK & 2)) {
            s->delta = r->delta; s->delta_last = r->delta_last; s->alpha_last = r->alpha_last;
        }
        if (same || NHR_RESUME_KEEP > 0) {
            s->nf = r->nf;
            for (i = 0; i < r->nf; ++i) { s->fth[i] = r->fth[i]; s->fph[i] = r->fph[i]; }
            theta_max = r->theta_max; theta_min = r->theta_min;
        }
    }
    s->rs.valid = 0;
    for (i = 0; i < nx; ++i) s->x0k[i] = x0[i];

    /* ---- starting point */
    for (i = 0; i < nx; ++i) s->x[i] = x0[i];
    {
        double kap = o->warm || resume ? 1e-9 : 1e-2;
        for (k = 0; k < H; ++k)
            for (i = 0; i < nu; ++i)
                s->u[k * nu + i] = nhr_push0(s->u[k * nu + i], p->lbu[i], p->ubu[i], kap, 1, 1,
                                             resume);
        for (i = 0; i < (H + 1) * nx; ++i) if (!nhr_fin(s->x[i])) s->x[i] = x0[i % nx];
    }
    /* warm: the multipliers are given (the previous solve's), so the start needs no first
     * derivatives before its Hessians and takes all of them from one fused evaluation per
     * stage (p->derivs), as every iteration does -- the same values; cold: the adjoint
     * multipliers below come from the first derivatives, the Hessians after them */
    fused0 = NHR_FUSED_START && (o->warm || resume) && p->derivs != NULL;
    if (fused0) nhr_warm_duals(s, p, resume);
    if (nhr_eval(s, p, 0, fused0)) { info->status = NHR_FAILURE; return NHR_FAILURE; }
    for (k = 0; k < H; ++k)
        for (i = 0; i < nc; ++i) {
            int t = k * nc + i;
            if (!o->warm && !resume) s->s[t] = s->c[t];
            s->s[t] = nhr_push0(s->s[t], p->lbc[i], p->ubc[i], o->warm || resume ? 1e-9 : 1e-2,
                                nhr_hasl(p, i), nhr_hasu(p, i), resume);
        }
    for (k = 0; k < H; ++k)
        for (i = 0; i < s->d.ng; ++i) {
            int t = k * s->d.ng + i;
            if (!o->warm && !resume) s->sg[t] = s->g[t];
            s->sg[t] = nhr_push0(s->sg[t], p->lbg[i], p->ubg[i], o->warm || resume ? 1e-9 : 1e-2,
                                 nhr_hasgl(p, i), nhr_hasgu(p, i), resume);
        }
    if (!o->warm && !resume) {
        double lmax = 0.0;
        for (i = 0; i < H * nu; ++i) s->zl[i] = s->zu[i] = 1.0;
        for (k = 0; k < H; ++k)
            for (i = 0; i < nc; ++i) {
                s->y[k * nc + i] = 0.0;
                s->vl[k * nc + i] = nhr_hasl(p, i) ? 1.0 : 0.0;
                s->vu[k * nc + i] = nhr_hasu(p, i) ? 1.0 : 0.0;
            }
        for (k = 0; k < H; ++k)
            for (i = 0; i < s->d.ng; ++i) {
                s->yg[k * s->d.ng + i] = 0.0;
                s->wl[k * s->d.ng + i] = nhr_hasgl(p, i) ? 1.0 : 0.0;
                s->wu[k * s->d.ng + i] = nhr_hasgu(p, i) ? 1.0 : 0.0;
            }
        /* adjoint multipliers: exact stationarity in x_1..x_H for y = 0 */
        for (i = 0; i < nx; ++i) s->lam[(H - 1) * nx + i] = 0.0;
        for (k = H - 1; k >= 1; --k) {
            const double *A = s->A + k * nx * nx;
            for (i = 0; i < nx; ++i) {
                double v = -s->grad[k * (nx + nu) + i];
                int l;
                for (l = 0; l < nx; ++l) v += A[l + nx * i] * s->lam[k * nx + l];
                s->lam[(k - 1) * nx + i] = v;
            }
        }
        for (i = 0; i < H * nx; ++i) lmax = nhr_max(lmax, fabs(s->lam[i]));
        if (!(lmax <= 1e3)) for (i = 0; i < H * nx; ++i) s->lam[i] = 0.0;
    } else if (!fused0) {
        nhr_warm_duals(s, p, resume);
    }
    if (!fused0 && nhr_eval_second(s, p)) { info->status = NHR_FAILURE; return NHR_FAILURE; }
    if (!resume || !(same || NHR_RESUME_KEEP > 0)) {
        double th0 = nhr_theta(s, s->x, s->s, s->F, s->c, s->sg, s->g);
        theta_max = 1e4 * nhr_max(1.0, th0);
        theta_min = 1e-4 * nhr_max(1.0, th0);
    } else if (!same && NHR_RESUME_KEEP == 2) {
        /* the filter moved with the problem: each entry keeps its offset from the iterate
         * (phi's in the new cost scale), theta_max too */
        double th0 = nhr_theta(s, s->x, s->s, s->F, s->c, s->sg, s->g);
        double ph0 = s->obj + nhr_barrier(s, p, s->u, s->s, s->sg, mu), f = s->rs.dscale;
        for (i = 0; i < s->nf; ++i) {
            s->fth[i] = nhr_max(0.0, th0 + (s->fth[i] - s->rs.th));
            s->fph[i] = ph0 + f * (s->fph[i] - s->rs.ph);
        }
        theta_max = nhr_max(theta_max, th0 + (theta_max - s->rs.th));
    }

    for (iter = 0;; ++iter) {
        double ap, ad, tau, dphi, th, ph, alpha, alpha_min;
        int accepted = 0, ftype = 0, mu_changed = 0, fknown = 0;
        nacc_in = nacc; acc0_in = kkt_acc0;     /* before this iterate's test (resume) */
        nhr_errors(s, p, 0.0, &e);
        kkt = nhr_kkt(&e);
        info->iterations = iter;
#ifdef NHR_DEBUG
        if (o->print_level > 0)
            fprintf(stderr, "nhr %3d obj %.10e pr %.2e du %.2e co %.2e mu %.2e reg %.1e kkt %.2e nf %d a %.2e\n",
                    iter, s->obj, e.pr, e.du / e.sd, e.co / e.sc, mu, s->delta, kkt, s->nf, s->alpha_last);
#endif
        if (kkt <= tol) { status = NHR_OK; break; }
        if (acc_tol > 0.0 && kkt <= acc_tol) {
            if (nacc++ == 0) kkt_acc0 = kkt;
            if (nacc >= acc_iter) {
                /* still converging fast (the KKT error fell by the factor
                 * acceptable_progress over the run): not a stall at the acceptable level,
                 * go on towards tol */
                if (!(kkt < o->acceptable_progress * kkt_acc0)) { status = NHR_ACCEPTABLE; break; }
                nacc = 1;
                kkt_acc0 = kkt;
            }
        } else {
            nacc = 0;
        }
        if (iter >= o->max_iter) { status = NHR_MAX_ITER; cut = 1; break; }
        if (p->should_stop != NULL && p->should_stop(p->user)) { status = NHR_STOPPED; cut = 1; break; }

        /* ---- barrier parameter */
        if (fresh && free_mode) {
            mu = nhr_max(mu, mu_min);
            refs[0] = kkt; nrefs = 1;
            mu_changed = 1;
        } else if (free_mode) {
            int ok = 0, j;
            for (j = 0; j < nrefs; ++j) if (kkt <= 0.9999 * refs[j]) ok = 1;
            if (ok) {
                double mnew;
                if (o->mu_strategy == 2) {
                    nhr_loqo(&e, &mnew);
                } else if (nhr_newton(s, p, 0.0)) {   /* probing: Mehrotra's affine step */
                    status = NHR_FAILURE;
                    break;
                } else {
                    double sg = nhr_compl_after(s, p, nhr_alpha_primal(s, p, 1.0),
                                                nhr_alpha_dual(s, 1.0)) / e.avg;
                    sg = nhr_min(sg * sg * sg, 100.0);
                    mnew = sg * e.avg;
                }
                mu = nhr_max(mu_min, nhr_min(mnew, 1e5));
                if (nrefs == NHR_NREFS) {
                    for (j = 1; j < NHR_NREFS; ++j) refs[j - 1] = refs[j];
                    nrefs = NHR_NREFS - 1;
                }
                refs[nrefs++] = kkt;
            } else {     /* no progress: monotone mode from the average complementarity */
                free_mode = 0;
                mu = nhr_max(mu_floor, nhr_min(0.8 * e.avg, 1e5));
                refs[0] = kkt; nrefs = 1;
            }
            mu_changed = 1;
        } else {
            /* monotone: decrease mu while the barrier problem is solved to kappa_eps mu */
            for (;;) {
                nhr_err em;
                double emu;
                nhr_errors(s, p, mu, &em);
                emu = nhr_max(em.du / em.sd, nhr_max(em.pr, em.co / em.sc));
                if (!((emu <= 10.0 * mu || tiny) && mu > mu_floor)) break;
                mu = nhr_max(mu_floor, nhr_min(0.2 * mu, pow(mu, 1.5)));
                mu_changed = 1;
                tiny = 0;
                if (!wmode && o->mu_strategy != 1 && nrefs > 0 && kkt <= 0.9999 * refs[0]) {
                    free_mode = 1;   /* sub-problem solved with progress: back to the rule */
                    refs[0] = kkt; nrefs = 1;
                    break;
                }
            }
        }
        fresh = 0;
        if (mu_changed) s->nf = 0;

        /* ---- Newton step */
        if (nhr_newton(s, p, mu)) { status = NHR_FAILURE; break; }
        tau = nhr_max(0.99, 1.0 - mu);
        ap = nhr_alpha_primal(s, p, tau);
        ad = nhr_alpha_dual(s, tau);

        /* tiny step: accept without line search (Ipopt's tiny_step_tol = 10 eps) */
        {
            double rel = 0.0;
            for (i = nx; i < (H + 1) * nx; ++i) rel = nhr_max(rel, fabs(s->dx[i]) / (1.0 + fabs(s->x[i])));
            for (i = 0; i < H * nu; ++i) rel = nhr_max(rel, fabs(s->du[i]) / (1.0 + fabs(s->u[i])));
            for (i = 0; i < H * nc; ++i) rel = nhr_max(rel, fabs(s->ds[i]) / (1.0 + fabs(s->s[i])));
            for (i = 0; i < H * s->d.ng; ++i)
                rel = nhr_max(rel, fabs(s->dsg[i]) / (1.0 + fabs(s->sg[i])));
            tiny = rel < 10.0 * DBL_EPSILON && e.pr < 1e-8;
        }

        th = nhr_theta(s, s->x, s->s, s->F, s->c, s->sg, s->g);
        ph = s->obj + nhr_barrier(s, p, s->u, s->s, s->sg, mu);
#ifdef NHR_DEBUG
        if (o->print_level > 0) {
            int kmx = 0, kmu = 0; double mxx = 0, mxu = 0;
            for (i = nx; i < (H + 1) * nx; ++i) if (fabs(s->dx[i]) > mxx) { mxx = fabs(s->dx[i]); kmx = i / nx; }
            for (i = 0; i < H * nu; ++i) if (fabs(s->du[i]) > mxu) { mxu = fabs(s->du[i]); kmu = i / nu; }
            fprintf(stderr, "    step |dx| %.2e @%d |du| %.2e @%d ap %.2e u@ %.2e\n", mxx, kmx, mxu, kmu, ap, s->u[kmu*nu]);
        }
#endif
        dphi = nhr_dphi(s, p, mu);
        if (dphi < 0.0) {
            double a1 = 1e-5, a2 = 1e-8 * th / (-dphi);
            alpha_min = nhr_min(a1, a2);
            if (th <= theta_min) alpha_min = nhr_min(alpha_min, pow(th, 1.1) / pow(-dphi, 2.3));
            alpha_min *= 0.05;
        } else {
            alpha_min = 0.05 * 1e-5;
        }
        if (alpha_min < 1e-14) alpha_min = 1e-14;
        rollout = o->rollout;
        for (alpha = ap;; alpha *= 0.5) {
            double tht, pht, objt;
            int first = alpha == ap && !rollout;
            if (rollout && !tiny && (alpha < ap * NHR_ROLLOUT_AMIN || alpha < alpha_min)) {
                alpha = 2.0 * ap;    /* the rollout made no progress: the linear step from ap */
                rollout = 0;
                continue;
            }
            if (alpha < alpha_min && !tiny) break;
            if (rollout && !tiny) {
                if (nhr_rollout_trial(s, p, alpha, tau, &objt)) continue;
                tht = nhr_theta(s, s->xt, s->st, s->Ft, s->ct, s->sgt, s->gt);
                pht = objt + nhr_barrier(s, p, s->ut, s->st, s->sgt, mu);
                if (nhr_accept(s, th, ph, tht, pht, alpha, dphi, theta_min, theta_max, &ftype) &&
                    (ftype || th > 0.0 || pht < ph)) {
                    accepted = 1;
                    break;
                }
                continue;
            }
            nhr_trial_point(s, alpha);
            if (nhr_eval_values(s, p, s->xt, s->ut, s->Ft, s->ct, s->gt, &objt)) {
                if (tiny) break;
                continue;
            }
            if (tiny) { accepted = 1; break; }
            tht = nhr_theta(s, s->xt, s->st, s->Ft, s->ct, s->sgt, s->gt);
            pht = objt + nhr_barrier(s, p, s->ut, s->st, s->sgt, mu);
            if (nhr_accept(s, th, ph, tht, pht, alpha, dphi, theta_min, theta_max, &ftype)) {
                accepted = 1;
                break;
            }
            if (first && tht >= th) {
                /* second-order corrections (Ipopt: up to 4, while theta drops by 0.99):
                 * same factorisation, constraint residual alpha*c(x) + c(x_trial) */
                double asoc = alpha, thold;
                int ksoc;
                for (ksoc = 0; ksoc < 4; ++ksoc) {
                    for (i = 0; i < H * nx; ++i) s->b[i] = asoc * s->b[i] + (s->Ft[i] - s->xt[nx + i]);
                    for (i = 0; i < H * nc; ++i) s->rc[i] = asoc * s->rc[i] + (s->ct[i] - s->st[i]);
                    for (i = 0; i < H * s->d.ng; ++i)
                        s->rg[i] = asoc * s->rg[i] + (s->gt[i] - s->sgt[i]);
                    nhr_assemble_path(s, p, mu, 0);
                    if (nhr_backward(s, s->delta)) break;
                    nhr_forward(s, p, mu);
                    asoc = nhr_alpha_primal(s, p, tau);
                    nhr_trial_point(s, asoc);
                    if (nhr_eval_values(s, p, s->xt, s->ut, s->Ft, s->ct, s->gt, &objt)) break;
                    thold = tht;
                    tht = nhr_theta(s, s->xt, s->st, s->Ft, s->ct, s->sgt, s->gt);
                    pht = objt + nhr_barrier(s, p, s->ut, s->st, s->sgt, mu);
                    if (nhr_accept(s, th, ph, tht, pht, asoc, dphi, theta_min, theta_max, &ftype)) {
                        accepted = 1;
                        break;
                    }
                    if (tht > 0.99 * thold) break;
                }
                if (accepted) {
                    ++nsoc;
                    alpha = asoc;
                    ad = nhr_alpha_dual(s, tau);
                    break;
                }
                /* back to the original Newton step */
                nhr_assemble(s, p, mu);
                nhr_backward(s, s->delta);
                nhr_forward(s, p, mu);
            }
        }
        if (accepted) {
            if (!ftype && !tiny) nhr_filter_add(s, (1.0 - 1e-5) * th, ph - 1e-8 * th);
            nhr_take_trial(s);
            fknown = 1;
            nhr_update_duals(s, p, alpha, ad, mu);
            s->alpha_last = alpha;
            ls_fail_in_row = 0;
            nshort = alpha < 0.5 * ap ? nshort + 1 : 0;
            if (NHR_SHORT_TRIGGER > 0 && nshort >= NHR_SHORT_TRIGGER && nrest < 20) {
                /* many shortened steps in a row (filter blocking on a flat cost, cf.
                 * Ipopt's watchdog trigger of 10): project onto the dynamics, reset
                 * the filter */
                double th1 = nhr_theta(s, s->x, s->s, s->Ft, s->ct, s->sg, s->gt);
                nshort = 0;
                if (th1 > 0.0) {
                    nhr_trial_point(s, 0.0);
                    if (!nhr_restore(s, p)) {
                        ++nrest;
                        s->nf = 0;
                        nhr_take_trial(s);
                    } else {
                        fknown = 0;      /* Ft holds the failed projection's values */
                    }
                }
            }
        } else {
            /* restoration: project onto the dynamics by forward simulation of the
             * current inputs (a small move when theta is small; the inputs of the
             * rejected step are not used: on flat costs they can be far off) */
            int ok = 0;
            ++nfail;
            ++ls_fail_in_row;
            if (th > 1e-12 * nhr_max(1.0, fabs(s->obj)) && nrest < 20) {
                nhr_trial_point(s, 0.0);
                ok = !nhr_restore(s, p);
            }
            if (ok) {
                ++nrest;
                s->nf = 0;
                nhr_take_trial(s);
                fknown = 1;
            } else if (ls_fail_in_row <= 3) {
                /* feasible and no acceptable decrease: the barrier problem is solved to
                 * rounding; force a mu decrease (monotone) and retry */
                free_mode = 0;
                tiny = 1;
                refs[0] = kkt; nrefs = 1;
                continue;
            } else {
                status = (acc_tol > 0.0 && kkt <= acc_tol) ? NHR_ACCEPTABLE : NHR_FAILURE;
                break;
            }
        }
        if (nhr_eval(s, p, fknown, 1)) {
            status = NHR_FAILURE;
            info->iterations = iter + 1;
            break;
        }
    }
    if (cut) {       /* stopped at the top of an iteration: it can be resumed from here */
        nhr_state *r = &s->rs;
        r->valid = 1; r->changed = 0; r->warm = wmode;
        r->mu = mu; r->theta_max = theta_max; r->theta_min = theta_min;
        r->free_mode = free_mode; r->fresh = fresh; r->nrefs = nrefs;
        for (i = 0; i < nrefs; ++i) r->refs[i] = refs[i];
        r->nacc = nacc_in; r->kkt_acc0 = acc0_in; r->tiny = tiny; r->nrest = nrest;
        r->nshort = nshort; r->ls_fail = ls_fail_in_row; r->nsoc = nsoc;
        r->delta = s->delta; r->delta_last = s->delta_last; r->alpha_last = s->alpha_last;
        r->nf = s->nf;
        for (i = 0; i < s->nf; ++i) { r->fth[i] = s->fth[i]; r->fph[i] = s->fph[i]; }
        r->th = nhr_theta(s, s->x, s->s, s->F, s->c, s->sg, s->g);
        r->ph = s->obj + nhr_barrier(s, p, s->u, s->s, s->sg, mu);
        r->dscale = 1.0;
    }
    nhr_errors(s, p, 0.0, &e);
    info->status = status;
    info->obj = s->obj;
    info->kkt = nhr_kkt(&e);
    info->mu = mu;
    info->inf_pr = e.pr;
    info->inf_du = e.du / e.sd;
    info->reg = s->delta;
    info->restorations = nrest;
    info->factorizations = s->nfact;
    info->soc = nsoc;
    (void)nfail;
    return status;
}
