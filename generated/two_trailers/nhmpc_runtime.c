/* nhmpc runtime core (C99): see nhmpc_runtime.h.  #included by the generated <name>.c,
 * which defines _POSIX_C_SOURCE (clock_gettime, unless NH_CLOCK is given) before any
 * system header.
 *
 * Backend-neutral MPC core: scaling (rho), cold and shifted guesses, the zero-plan retry,
 * fallback, setpoint, domain and bounds checks, deadline and statuses.  The NLP solver is
 * an adapter #included below (NH_BACKEND_RICCATI: backend_riccati.c over nh_riccati.c,
 * else backend_ipopt.c, the only file that includes IpStdCInterface.h); both see the same
 * stage functions and the same per-stage iterate: w = [u_k, x_{k+1}] blocks, mg = the
 * multipliers of the dynamics (H nx) and of the path rows (H nc), ml/mu = the bound
 * duals of w. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "nh_math.h"        /* sin, cos, exp, log, pow: the same bits on every machine */
#include <stdint.h>
#ifndef NH_CLOCK
#include <time.h>
#endif

#include "nhmpc_runtime.h"
#if NH_OBS
#include "nh_obstacles.h"   /* the obstacles' convex pieces, lines and distances */
#endif

/* What a step's budget left unfinished (nh_solver.task; "The per-step budget" above
 * nh_solve): the main solve, one of its recoveries, or stand-still guess v (STILL + v) */
enum { NH_TASK_NONE = 0, NH_TASK_MAIN, NH_TASK_COLD, NH_TASK_COLD_ROWS, NH_TASK_RELAX,
       NH_TASK_STILL };
#ifndef NH_WARM_MU
#define NH_WARM_MU 1e-6       /* a warm solve's first barrier parameter (both backends) */
#endif

typedef struct {
    nh_model m;
    nh_options opt;
    int nb, n, ncon, nnz_jac, nnz_hess;
    int sz_arg, sz_res, sz_iw, sz_w, ntmp;   /* CasADi work sizes, scratch length */
    void *owned;              /* the block nh_create allocated (NULL: the caller's memory) */
    void *be;                 /* the backend's own state (backend_*.c) */
    double *xl, *xu, *gl, *gu;  /* NLP bounds of this solve (u bounds scaled by rho^-s) */
    /* CasADi work buffers (sized for the largest stage function) */
    const double **arg;
    double **res;
    int *iw;
    double *cw;
    double *tmp, *tmp2;
    /* NLP iterate / result */
    double *w, *mg, *ml, *mu;
    /* shifted warm start guess (also the fallback plan) */
    double *gw, *gmg, *gml, *gmu;
    double *sw;               /* the shifted plan in the previous scale (exact fallback input) */
    /* last accepted solution */
    double *pw, *pmg, *pml, *pmu;
    /* retry bookkeeping */
    double *bw, *bmg, *bml, *bmu;
    int have_prev;
    int unshifted;            /* the stored plan starts at the coming state (after prepare) */
    int plan_valid;           /* the stored plan is consistent: a converged solve's, or the
                               * plan applied by the anytime rule */
    int still_retried;        /* the last stand-still retry found nothing better: no further
                               * retry until a solve moves again (nh_solve) */
    /* the per-step budget (nh_options.max_iter; "The per-step budget" above nh_solve) */
    int left;                 /* units left in this step */
    int runs;                 /* backend runs in this step */
    int run_cap;              /* iterations the coming backend run may take */
    int cut;                  /* this step's budget or deadline cut a sub-solve */
    double warm_mu;           /* the barrier parameter a warm run starts from */
    double mu_last;           /* the backend's barrier parameter at its last iterate */
    int task;                 /* NH_TASK_*: the sub-solve the last step left unfinished, its
                               * iterate in uw.. (scale u_rho, u_scale, barrier u_mu) */
    double *uw, *umg, *uml, *umu;
    double u_rho, u_scale, u_mu;
    int u_fresh;              /* the task was cut before its first iteration: it starts over */
    int u_steps;              /* steps the kept task has run without converging (NH_CONT_STEPS) */
    int resuming;             /* the coming backend run continues the kept task (nh_resume):
                               * the backend goes on from the solver state it kept
                               * (nhb_keep), the stages shifted by r_shift, the row duals
                               * rescaled by r_dscale; the backend clears it if it cannot */
    int r_shift;
    double r_dscale;
    int ran_resumed;          /* the last backend run went on from a kept solver state */
    int u_kept;               /* the backend kept the task's solver state (nhb_keep) */
    int escape;               /* solves left with the stand-still escape weights (nh_solve) */
    double *wsave;            /* nx + nu: the weights [q; r] the escape replaced */
    double scale_prev, rho_prev;
    /* per-solve data passed to the callbacks through user_data */
    double *x0;               /* z_hat of the measured state (not a variable) */
    double *xi0;              /* the measured deviation x - d */
    double *p;                /* [d; rho; q; r]: the last argument of every stage function */
    double *d;                /* = p: the setpoint (fixed, or set at run time) */
    double *weights;          /* = p + nx + 1: [q; r] of eq:MPC_cost (set at run time) */
    double rho;               /* this solve's scale */
    double *aux;              /* 2 nx scratch (set_setpoint, resolution guard, riccati bounds) */
    double *fac;              /* 2 nb scratch: the warm start's re-dilation factors */
    double *uprep;            /* nu: the input nh_prepare computes and drops */
    double *dzdxi;            /* dz/dxi at the current setpoint (resolution guard), nx x nx */
    double det_nominal;       /* |det A^T| at the built-in setpoint (regularity reference) */
    double scale;
    double t_start;
    int timed_out, iters;
    double kkt;               /* KKT residual of the backend's last iterate (its own measure) */
    /* parking tolerance (nh_set_tolerance; NULL: none, the solve is as without it) */
    const double *tol;        /* nx: the box |x_i - d_i| <= tol_i (0: as precise as possible) */
    int at_rest;              /* resting: u = 0, no solve, until the deviation leaves the
                               * NH_REST_EXIT box */
    int inside;               /* consecutive samples measured inside the box */
#if NH_RATE
    /* input rate limits (nhmpc_runtime.h, NH_RATE): the extra multipliers of every stage
     * (nq per stage, after the dynamics' and the path rows' in mg; NHB_RATE_MULT nu, the
     * backend's) and this solve's scaled rate window */
    int nq;
    double *ulast;            /* nu: the input applied last (returned by nh_solve) */
    double *rl;               /* nu: min(R dt, ubu - lbu) / rho^s, the largest |du_hat| */
    double *ulh;              /* nu: u_last / rho^s, u_hat_{-1} of this solve */
    double *ukeep;            /* nu: u_last across nh_prepare */
#endif
#if NH_OBS
    /* run-time obstacles (issue 34): the active set obs[cur] (the other is where
     * nh_set_obstacles checks a new one), in the frame of the setpoint's position */
    nh_obstacles obs[2];
    int cur;
    double *oP;               /* H * 3 * ntimes * nbody * nearest: this step's lines (nh_obs_P) */
    double *vert;             /* ntimes * nvert * 2: the hull vertices of one interval */
    double *opts;             /* 2 ntimes nvert: one body's points of an interval; then 2 nvert:
                               * the measured state's vertices (nh_obs_lines) */
    /* the route (issue 34, item 4; nh_route.c): the goal the user set (d is the route's
     * target while one is followed), the search's node pool and the route found */
    double *goal;             /* nx */
    int rcap, nhash, rnodes;  /* pool size, hash slots (a power of 2), nodes the last search made */
    int rsearch, ropen[2], rturn;  /* a search goes on over steps (nh_route_run); the open
                               * nodes of its two trees, the tree that expands next */
    int rroot[2];             /* the roots of the two trees: the goal, the start (-1: none) */
    int rlen, rprog, rtgt;    /* route nodes (0: none), the progress along it, its target */
    int rstall, rstuck;       /* steps in a row without progress along the route; a search
                               * begun on a stall goes on until it ends (nh_route_follow) */
    int rfails;               /* steps in a row a failed solve stood still (a route followed
                               * or wanted: rwant) */
    int rwant;                /* prepare searched a route to the goal: while a failed solve
                               * stands still, a route is searched anew (NH_ROUTE_REPLAN), also
                               * when none is left (a failed search, the last leg, obstacles
                               * over its target); a new setpoint clears it */
    int rdrive;               /* bit j: input j drives (moves the position) */
    double *rx, *rg, *rf;     /* per node: deviation (nx), cost to come, g + eps h */
    uint64_t *rkey;           /* per node: its cell */
    int *rpar, *rprim, *rpos; /* per node: parent, primitive, heap position (or NONE, CLOSED) */
    int *rheap, *rhash, *rpath;   /* open heap (rcap), cell table (nhash), route (rcap) */
    int *rstep;               /* the route's primitive from node j to j + 1 (rcap) */
    double *rfield;           /* the distance field around the obstacles to the start (rgcap
                               * cells; nh_route_field): rfx, rfy cells of rfcell from rflo */
    int rgcap, rfx, rfy;      /* its capacity and size */
    double rflo[2], rfcell, rfgoal;   /* its corner and cell (goal deviations), the goal's value */
    double *rbuf, *rdnp, *rrate, *rcell;   /* 11 nx scratch; nx each: goal without position,
                               * the heuristic's rates, the grid */
#endif
} nh_solver;
#if NH_OBS
/* stage k's lines: (n_x, n_y, c) per evaluated time, body and slot */
#define nh_obs_P(s, k) ((s)->oP + (k) * 3 * (s)->m.ntimes * (s)->m.nbody * (s)->m.nearest)
#endif

typedef struct {
    int status, iterations, fallback, anytime;
    int at_rest;              /* 1: inside the tolerance box, u = 0, no solve */
    double solve_ms, value, kkt;
    double *plan_u, *plan_x;
} nh_result;

/* The clock hook: the deadline (max_time) and stats.solve_ms read seconds from a monotonic
 * clock.  Default: POSIX clock_gettime(CLOCK_MONOTONIC).  On an RTOS or bare metal, compile
 * <name>.c with -DNH_CLOCK=my_clock and provide  double my_clock(void);  returning seconds
 * (e.g. a cycle counter divided by the core clock); nothing else in the runtime needs POSIX. */
#ifdef NH_CLOCK
double NH_CLOCK(void);
static double nh_now(void) { return NH_CLOCK(); }
#else
static double nh_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}
#endif

static double nh_regularity(nh_solver *s, const double *d);
static void nh_update_chart_jac(nh_solver *s);
#if NH_OBS
static int nh_route_plan(nh_solver *s, const double *x0, double t_end);
static int nh_route_ok(const nh_solver *s);
#define NH_ON_ROUTE(s) ((s)->rlen > 0)   /* a route's target is this solve's d */
static void nh_route_follow(nh_solver *s, const double *x);
/* no route, none wanted, no search going on (a new controller, a new setpoint) */
static void nh_route_drop(nh_solver *s)
{
    s->rstuck = 0;
    s->rlen = 0;
    s->rwant = 0;
    s->rsearch = 0;
}
#ifndef NH_ROUTE_FIELD_CELLS
#define NH_ROUTE_FIELD_CELLS 65536   /* at most, of the route's distance field (nh_route.c) */
#endif
#ifndef NH_ROUTE_SHARE
#define NH_ROUTE_SHARE 0.8     /* of nh_prepare's budget the route search may take at most */
#endif
#else
#define NH_ON_ROUTE(s) 0
#endif

#define NH_INF 1e20               /* "no bound" in the NLP box (Ipopt's convention) */

static double nh_clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* ---------------------------------------------------------------------- stage functions */
static int nh_call(nh_solver *s, const nh_function *f, const double *a0, const double *a1,
                   const double *a2, const double *a3, double *r0, double *r1)
{
    s->arg[0] = a0; s->arg[1] = a1; s->arg[2] = a2; s->arg[3] = a3;
    s->arg[4] = s->p;   /* [d; rho; q; r]: last input of the hessian (the others take it as a2) */
    s->res[0] = r0; s->res[1] = r1;
    return f->eval(s->arg, s->res, s->iw, s->cw, 0);
}

/* A CasADi sparsity pattern, as its generated code writes it: compressed column storage
 * {nrow, ncol, colind[ncol+1], row[nnz]} (colind[0] = 0), or, for a dense pattern, only
 * {nrow, ncol, 1} (CasADi's Sparsity::compress).  Every reading of a pattern goes through
 * these three: a dense Jacobian is common (a run-time setpoint's path row depends on every
 * coordinate through sin/cos of d, the one trailer's hitch row), and reading {1, 4, 1} as
 * CCS took colind and row from whatever followed it in memory. */
static int nh_sp_dense(const int *sp)
{
    return sp[2] == 1;
}

static int nh_nnz(const int *sp)
{
    return nh_sp_dense(sp) ? sp[0] * sp[1] : sp[2 + sp[1]];
}

static int nh_sp_colind(const int *sp, int c)   /* colind[c], 0 <= c <= ncol */
{
    return nh_sp_dense(sp) ? c * sp[0] : sp[2 + c];
}

static int nh_sp_row(const int *sp, int p)      /* row[p], 0 <= p < nnz */
{
    return nh_sp_dense(sp) ? p % sp[0] : sp[3 + sp[1] + p];
}

/* x_k: k = 0 is the measured state (not a variable), else in block k-1 */
static const double *nh_xk(const nh_solver *s, const double *w, int k)
{
    return k == 0 ? s->x0 : w + (k - 1) * s->nb + s->m.nu;
}


/* lambda^e for the integer dilation degrees */
static double nh_powi(double v, int e)
{
    double r = 1.0;
    int i;
    for (i = 0; i < e; ++i) r *= v;
    return r;
}

/* ---------------------------------------------------------------------- memory */
/* Everything a handle needs lives in one block, carved by a bump allocator: nh_create
 * mallocs it once, nh_create_in takes the caller's (e.g. a static buffer on a
 * microcontroller).  A solve allocates nothing (the Ipopt backend aside: Ipopt allocates
 * inside its own solves). */
typedef struct {
    unsigned char *base;      /* NULL: only count (nh_work_size) */
    size_t size, used;
    int failed;
} nh_arena;

#define NH_ALIGN 16

static void *nh_take(nh_arena *a, size_t count, size_t elem)
{
    size_t off = (a->used + NH_ALIGN - 1) / NH_ALIGN * NH_ALIGN;
    size_t bytes = (count > 0 ? count : 1) * elem;
    a->used = off + bytes;
    if (a->base == NULL || a->used > a->size) {
        a->failed = 1;
        return NULL;
    }
    memset(a->base + off, 0, bytes);
    return a->base + off;
}

#if NH_MIXED
/* the mixed rows of a stage (NH_INTER's intersample rows, then NH_OBS's obstacle rows) */
static int nh_ng(const nh_solver *s)
{
    int ng = 0;
#if NH_INTER
    ng += s->m.ni;
#endif
#if NH_OBS
    ng += s->m.no;
#endif
    (void)s;
    return ng;
}
/* their multipliers, nh_ng per stage, after all others in mg */
static int nh_ioff(const nh_solver *s) { return s->ncon - s->m.H * nh_ng(s); }
#endif

/* ---------------------------------------------------------------------- backend */
/* This solve's NLP bounds: in the scaled variables the input bounds are lbu/rho^s,
 * ubu/rho^s; the path rows (state_bounds) keep their original bounds. */
static void nh_scale_bounds(nh_solver *s)
{
    int k, i, j, nx = s->m.nx, nu = s->m.nu, nc = s->m.nc, H = s->m.H;
    for (k = 0; k < H; ++k) {
        for (j = 0; j < nu; ++j) {
            double f = nh_powi(s->rho, s->m.s_deg[j]);
            s->xl[k * s->nb + j] = s->m.lbu[j] / f;
            s->xu[k * s->nb + j] = s->m.ubu[j] / f;
        }
        for (i = 0; i < nx; ++i) {
            s->xl[k * s->nb + nu + i] = -NH_INF;
            s->xu[k * s->nb + nu + i] = NH_INF;
        }
        for (i = 0; i < nx; ++i) s->gl[k * nx + i] = s->gu[k * nx + i] = 0.0;
        for (i = 0; i < nc; ++i) {
            s->gl[H * nx + k * nc + i] = s->m.lbx[i];
            s->gu[H * nx + k * nc + i] = s->m.ubx[i];
        }
    }
#if NH_RATE
    for (j = 0; j < nu; ++j) {   /* |du| never needs to exceed the box's width */
        double f = nh_powi(s->rho, s->m.s_deg[j]), w = s->m.rate[j] * s->m.dt;
        if (!(w < s->m.ubu[j] - s->m.lbu[j])) w = s->m.ubu[j] - s->m.lbu[j];
        s->rl[j] = w / f;
        s->ulh[j] = s->ulast[j] / f;
    }
    for (k = 0; k < H; ++k)      /* the rate rows u_k - u_{k-1} (ipopt: the first nu) */
        for (i = 0; i < s->nq; ++i) {
            s->gl[H * (nx + nc) + k * s->nq + i] = i < nu ? -s->rl[i] : -NH_INF;
            s->gu[H * (nx + nc) + k * s->nq + i] = i < nu ? s->rl[i] : NH_INF;
        }
#endif
#if NH_INTER
    for (k = 0; k < H; ++k)
        for (i = 0; i < s->m.ni; ++i) {   /* row i % nc of the path rows at a substep */
            s->gl[nh_ioff(s) + k * nh_ng(s) + i] = s->m.lbx[i % nc];
            s->gu[nh_ioff(s) + k * nh_ng(s) + i] = s->m.ubx[i % nc];
        }
#endif
#if NH_OBS
    for (k = 0; k < H; ++k)
        for (i = nh_ng(s) - s->m.no; i < nh_ng(s); ++i) {   /* n . v - c - clearance >= 0 */
            s->gl[nh_ioff(s) + k * nh_ng(s) + i] = 0.0;
            s->gu[nh_ioff(s) + k * nh_ng(s) + i] = NH_INF;
        }
#endif
}

#if NH_RATE
/* v clipped to the rate window around prev (scaled, this solve's) and to the input box */
static double nh_rate_clip(const nh_solver *s, int j, double v, double prev)
{
    v = nh_clip(v, prev - s->rl[j], prev + s->rl[j]);
    return nh_clip(v, s->xl[j], s->xu[j]);
}
#endif

/* the solver adapter: nhb_create, nhb_destroy, nhb_prepare, nhb_run, nhb_set_options,
 * nhb_keep */
#if NH_BACKEND_RICCATI
#include "backend_riccati.c"
#else
#include "backend_ipopt.c"
#endif

/* ---------------------------------------------------------------------- create / destroy */
static void nh_destroy(nh_solver *s)
{
    void *owned;
    if (s == NULL) return;
    nhb_destroy(s);
    owned = s->owned;
    free(owned);              /* s lives inside it when nh_create made it */
}

/* the CasADi work arrays large enough for f too */
static void nh_fit_work(nh_solver *s, const nh_function *f)
{
    int a = 0, r = 0, iw = 0, w = 0;
    f->work(&a, &r, &iw, &w);
    if (a > s->sz_arg) s->sz_arg = a;
    if (r > s->sz_res) s->sz_res = r;
    if (iw > s->sz_iw) s->sz_iw = iw;
    if (w > s->sz_w) s->sz_w = w;
}

/* sizes that follow from the model: CasADi work arrays, scratch, the NLP's dimensions */
static void nh_dims(nh_solver *s)
{
    const nh_function *fs[16];
    int i, nx = s->m.nx, nc = s->m.nc, H = s->m.H;
    fs[0] = &s->m.F; fs[1] = &s->m.l; fs[2] = &s->m.l_grad;
    fs[3] = &s->m.F_jac; fs[4] = &s->m.hess; fs[5] = &s->m.xdot; fs[6] = &s->m.regularity;
    fs[7] = &s->m.chart; fs[8] = &s->m.chart_inv; fs[9] = &s->m.path; fs[10] = &s->m.path_jac;
    fs[11] = &s->m.path_hess; fs[12] = &s->m.domain; fs[13] = &s->m.chart_jac;
    fs[14] = &s->m.derivs; fs[15] = &s->m.path_x;
    s->sz_arg = 5; s->sz_res = 4; s->sz_iw = 1; s->sz_w = 1;
    for (i = 0; i < 16; ++i) nh_fit_work(s, fs[i]);
    {
        const int *spx = s->m.F_jac.sparsity_out(0), *spu = s->m.F_jac.sparsity_out(1);
        const int *sph = s->m.hess.sparsity_out(0);
        const int *spc = s->m.path_jac.sparsity_out(0), *spch = s->m.path_hess.sparsity_out(0);
        int nh = nh_nnz(sph), nh0 = 0, c, ntmp;
        for (c = nx; c < sph[1]; ++c) nh0 += nh_sp_colind(sph, c + 1) - nh_sp_colind(sph, c);
        s->nnz_jac = H * (nh_nnz(spu) + nx) + (H - 1) * nh_nnz(spx) + (nc > 0 ? H * nh_nnz(spc) : 0);
        s->nnz_hess = (H - 1) * nh + nh0 + (nc > 0 ? H * nh_nnz(spch) : 0);
        ntmp = nh_nnz(spx) + nh_nnz(spu);
        if (nh > ntmp) ntmp = nh;
        if (nh_nnz(spc) > ntmp) ntmp = nh_nnz(spc);
        if (nh_nnz(spch) > ntmp) ntmp = nh_nnz(spch);
        if (nx + s->m.nu > ntmp) ntmp = nx + s->m.nu;
        if (s->m.nd > ntmp) ntmp = s->m.nd;
        if (nx * nx > ntmp) ntmp = nx * nx;
        {   /* the fused derivatives (backend_riccati.c): Jacobians in tmp, Hessian in tmp2 */
            const nh_function *dv = &s->m.derivs;
            int nj = nh_nnz(dv->sparsity_out(0)) + nh_nnz(dv->sparsity_out(1));
            if (nj > ntmp) ntmp = nj;
            if (nh_nnz(dv->sparsity_out(3)) > ntmp) ntmp = nh_nnz(dv->sparsity_out(3));
        }
        if (2 * nx + s->m.nu > ntmp) ntmp = 2 * nx + s->m.nu;
        if (nc + 1 > ntmp) ntmp = nc + 1;   /* path_x's rows (one unused row when nc = 0) */
        s->ntmp = ntmp;
    }
    s->nb = s->m.nu + nx;
    s->n = H * s->nb;
    s->ncon = H * (nx + nc);
#if NH_RATE
    s->nq = NHB_RATE_MULT * s->m.nu;
    s->ncon += H * s->nq;
    s->nnz_jac += (2 * H - 1) * s->m.nu;   /* ipopt's rate rows: +1 at u_k, -1 at u_{k-1} */
#endif
#if NH_INTER
    {   /* the intersample rows: ni per stage of x_k (k >= 1) and u_k, after all others */
        const int *sgx = s->m.ipath_jac.sparsity_out(0), *sgu = s->m.ipath_jac.sparsity_out(1);
        const int *sgh = s->m.ipath_hess.sparsity_out(0);
        int c, nh0 = 0;
        nh_fit_work(s, &s->m.ipath); nh_fit_work(s, &s->m.ipath_jac); nh_fit_work(s, &s->m.ipath_hess);
        for (c = nx; c < sgh[1]; ++c) nh0 += nh_sp_colind(sgh, c + 1) - nh_sp_colind(sgh, c);
        s->ncon += H * s->m.ni;
        s->nnz_jac += H * nh_nnz(sgu) + (H - 1) * nh_nnz(sgx);
        s->nnz_hess += (H - 1) * nh_nnz(sgh) + nh0;
        if (nh_nnz(sgx) + nh_nnz(sgu) > s->ntmp) s->ntmp = nh_nnz(sgx) + nh_nnz(sgu);
        if (nh_nnz(sgh) > s->ntmp) s->ntmp = nh_nnz(sgh);
        if (s->m.ni > s->ntmp) s->ntmp = s->m.ni;
    }
#endif
#if NH_OBS
    {   /* the obstacle rows: no per stage after the intersample rows (the riccati backend) */
        const int *sgx = s->m.orows_jac.sparsity_out(0), *sgu = s->m.orows_jac.sparsity_out(1);
        const int *sgh = s->m.orows_hess.sparsity_out(0);
        nh_fit_work(s, &s->m.orows); nh_fit_work(s, &s->m.orows_jac);
        nh_fit_work(s, &s->m.orows_hess); nh_fit_work(s, &s->m.vertices);
        s->ncon += H * s->m.no;
        if (nh_nnz(sgx) + nh_nnz(sgu) > s->ntmp) s->ntmp = nh_nnz(sgx) + nh_nnz(sgu);
        if (nh_nnz(sgh) > s->ntmp) s->ntmp = nh_nnz(sgh);
        if (s->m.no > s->ntmp) s->ntmp = s->m.no;
    }
#endif
}

/* every array of the handle, from the arena (a counting arena leaves them NULL) */
static void nh_carve(nh_solver *s, nh_arena *a)
{
    int nx = s->m.nx;
#define NH_TAKE(p, cnt) (p) = nh_take(a, (size_t)(cnt), sizeof(*(p)))
    NH_TAKE(s->arg, s->sz_arg); NH_TAKE(s->res, s->sz_res); NH_TAKE(s->iw, s->sz_iw);
    NH_TAKE(s->cw, s->sz_w); NH_TAKE(s->tmp, s->ntmp); NH_TAKE(s->tmp2, s->ntmp);
    NH_TAKE(s->w, s->n); NH_TAKE(s->mg, s->ncon); NH_TAKE(s->ml, s->n); NH_TAKE(s->mu, s->n);
    NH_TAKE(s->gw, s->n); NH_TAKE(s->gmg, s->ncon); NH_TAKE(s->gml, s->n); NH_TAKE(s->gmu, s->n);
    NH_TAKE(s->sw, s->n);
    NH_TAKE(s->pw, s->n); NH_TAKE(s->pmg, s->ncon); NH_TAKE(s->pml, s->n); NH_TAKE(s->pmu, s->n);
    NH_TAKE(s->bw, s->n); NH_TAKE(s->bmg, s->ncon); NH_TAKE(s->bml, s->n); NH_TAKE(s->bmu, s->n);
    NH_TAKE(s->uw, s->n); NH_TAKE(s->umg, s->ncon); NH_TAKE(s->uml, s->n); NH_TAKE(s->umu, s->n);
    NH_TAKE(s->wsave, nx + s->m.nu);
    NH_TAKE(s->xl, s->n); NH_TAKE(s->xu, s->n); NH_TAKE(s->gl, s->ncon); NH_TAKE(s->gu, s->ncon);
    NH_TAKE(s->x0, nx); NH_TAKE(s->xi0, nx); NH_TAKE(s->p, 2 * nx + 1 + s->m.nu); NH_TAKE(s->aux, 2 * nx);
    NH_TAKE(s->fac, 2 * s->nb); NH_TAKE(s->uprep, s->m.nu); NH_TAKE(s->dzdxi, nx * nx);
#if NH_RATE
    NH_TAKE(s->ulast, s->m.nu); NH_TAKE(s->rl, s->m.nu); NH_TAKE(s->ulh, s->m.nu);
    NH_TAKE(s->ukeep, s->m.nu);
#endif
#if NH_OBS
    {
        NH_TAKE(s->oP, s->m.H * 3 * s->m.ntimes * s->m.nbody * s->m.nearest);
        NH_TAKE(s->vert, 2 * s->m.ntimes * s->m.nvert);
        /* one body's points of an interval, then (nh_obs_lines' v0, at 2 ntimes nvert) the
         * measured state's vertices of all bodies: sized by nvert, not the largest body (with
         * a trailer, v0 ran 2 nvert doubles past the end) */
        NH_TAKE(s->opts, 2 * s->m.ntimes * s->m.nvert + 2 * s->m.nvert);
        s->rcap = s->m.route_nodes > 0 ? s->m.route_nodes : 0;
        for (s->nhash = 1; s->nhash < 2 * s->rcap; s->nhash *= 2) {}
        NH_TAKE(s->goal, nx);
        NH_TAKE(s->rx, (size_t)s->rcap * nx); NH_TAKE(s->rg, s->rcap); NH_TAKE(s->rf, s->rcap);
        NH_TAKE(s->rkey, s->rcap); NH_TAKE(s->rpar, s->rcap); NH_TAKE(s->rprim, s->rcap);
        NH_TAKE(s->rpos, s->rcap); NH_TAKE(s->rheap, s->rcap); NH_TAKE(s->rhash, s->nhash);
        NH_TAKE(s->rpath, s->rcap); NH_TAKE(s->rstep, s->rcap);
        s->rgcap = s->rcap / 4 < NH_ROUTE_FIELD_CELLS ? s->rcap / 4 : NH_ROUTE_FIELD_CELLS;
        NH_TAKE(s->rfield, s->rgcap);
        NH_TAKE(s->rbuf, 11 * nx); NH_TAKE(s->rdnp, nx); NH_TAKE(s->rrate, nx); NH_TAKE(s->rcell, nx);
    }
#endif
#undef NH_TAKE
}

/* bytes nh_create_in needs for this model (any alignment of the caller's block) */
static size_t nh_work_size(const nh_model *model)
{
    nh_solver s0;
    nh_arena a = {NULL, 0, 0, 0};
    memset(&s0, 0, sizeof s0);
    s0.m = *model;
    nh_dims(&s0);
    nh_take(&a, 1, sizeof(nh_solver));
    nh_carve(&s0, &a);
    nh_take(&a, 1, nhb_work_size(&s0));
    return a.used + NH_ALIGN;
}

/* ---------------------------------------------------------------------- parking tolerance
 * (issue 20; only with a spec `tolerance:`, nh_set_tolerance).  The measured deviation
 * xi = x - d against the box |xi_i| <= tol_i:
 *   - not at rest: NH_REST_ENTER consecutive samples inside the box -> at rest;
 *   - at rest: u = 0, no solve, until some |xi_i| > NH_REST_EXIT tol_i (hysteresis: noise
 *     well inside the larger box never restarts it); leaving rest, the solve starts cold
 *     (the warm start was dropped on entering rest).
 * A state with tol_i = 0 (left out of `tolerance:`) is "as precise as possible": the box
 * holds it only at xi_i = 0 exactly, and any deviation of it ends a rest.
 * NH_TOL_MODE (bench/tolerance/README.md): how the box reaches into the OCP: 0 rest and hysteresis
 * only; 1 also the scale rho never below the box's homogeneous norm (no effect measured: the
 * tailored OCP is dilation invariant, rho only scales its variables); 2 also the deviation
 * measured from the box: each |xi_i| is shrunk by NH_TOL_SHRINK tol_i before the OCP (a dead
 * zone: the OCP steers to the nearest point of the half box, and noise smaller than half the
 * box asks for no manoeuvre at all); 3 (kept) the same dead zone, but only near the box,
 * every |xi_i| <= NH_TOL_NEAR tol_i (farther out the OCP is the one without a tolerance:
 * mode 2 sent ipopt's one trailer into its x = 0.86 m stall, bench/tolerance/README.md). */
#ifndef NH_REST_EXIT
#define NH_REST_EXIT 2.0
#endif
#ifndef NH_REST_ENTER
#define NH_REST_ENTER 1
#endif
#ifndef NH_TOL_MODE
#define NH_TOL_MODE 3
#endif
#ifndef NH_TOL_SHRINK
#define NH_TOL_SHRINK 0.5
#endif
#ifndef NH_TOL_NEAR
#define NH_TOL_NEAR 4.0
#endif

static void nh_set_tolerance(nh_solver *s, const double *tol)
{
    s->tol = tol;
    s->at_rest = 0;
    s->inside = 0;
}

/* the handle inside the caller's block mem[bytes] (>= nh_work_size); NULL if too small */
static nh_solver *nh_create_in(const nh_model *model, const nh_options *opt, void *mem, size_t bytes)
{
    nh_arena a;
    nh_solver *s;
    size_t adj;
    int nx;
    if (mem == NULL || bytes < NH_ALIGN) return NULL;
    adj = (size_t)((NH_ALIGN - (uintptr_t)mem % NH_ALIGN) % NH_ALIGN);
    a.base = (unsigned char *)mem + adj;
    a.size = bytes - adj;
    a.used = 0;
    a.failed = 0;
    s = (nh_solver *)nh_take(&a, 1, sizeof(nh_solver));
    if (s == NULL) return NULL;
    s->m = *model;
    s->opt = *opt;
    nh_dims(s);
    nh_carve(s, &a);
    if (a.failed) return NULL;
    nx = s->m.nx;
    s->d = s->p;
    memcpy(s->d, s->m.setpoint, (size_t)nx * sizeof(double));
    s->rho = s->p[nx] = 1.0;
    s->rho_prev = 1.0;
    s->warm_mu = NH_WARM_MU;
    s->weights = s->p + nx + 1;
    memcpy(s->weights, s->m.state_weights, (size_t)nx * sizeof(double));
    memcpy(s->weights + nx, s->m.input_weights, (size_t)s->m.nu * sizeof(double));
    nh_scale_bounds(s);
    if (!nhb_create(s, &a)) {
        nhb_destroy(s);
        return NULL;
    }
    s->det_nominal = fabs(nh_regularity(s, s->d));
    nh_update_chart_jac(s);
#if NH_OBS
    s->cur = 0;               /* no obstacles */
    nh_obs_set(&s->obs[0], 0, NULL, NULL, s->d[s->m.ipos[0]], s->d[s->m.ipos[1]], NULL);
    nh_obs_set(&s->obs[1], 0, NULL, NULL, s->d[s->m.ipos[0]], s->d[s->m.ipos[1]], NULL);
    memcpy(s->goal, s->d, (size_t)nx * sizeof(double));
    nh_route_drop(s);
#endif
    nh_set_tolerance(s, NULL);   /* none unless <name>.c sets the spec's */
    return s;
}

/* allocates the handle's block once (the only malloc of the runtime) */
static nh_solver *nh_create(const nh_model *model, const nh_options *opt)
{
    size_t bytes = nh_work_size(model);
    void *mem = malloc(bytes);
    nh_solver *s = mem ? nh_create_in(model, opt, mem, bytes) : NULL;
    if (s == NULL) {
        free(mem);
        return NULL;
    }
    s->owned = mem;
    return s;
}

/* ---------------------------------------------------------------------- setpoint, domain */
static double nh_regularity(nh_solver *s, const double *d)
{
    double det = NAN;
    if (nh_call(s, &s->m.regularity, d, NULL, NULL, NULL, &det, NULL)) return NAN;
    return det;
}

/* dz/dxi at xi = 0 for the current setpoint (depends on d only): the resolution guard's */
static void nh_update_chart_jac(nh_solver *s)
{
    int nx = s->m.nx;
    double rho = s->p[nx];
    s->p[nx] = 1.0;
    if (nh_call(s, &s->m.chart_jac, s->p, NULL, NULL, NULL, s->dzdxi, NULL))
        memset(s->dzdxi, 0, (size_t)(nx * nx) * sizeof(double));
    s->p[nx] = rho;
}

/* x inside the vehicle's domain (domain.py): every margin > NH_DOMAIN_TOL */
static int nh_in_domain(nh_solver *s, const double *x)
{
    int i;
    if (nh_call(s, &s->m.domain, x, NULL, NULL, NULL, s->tmp2, NULL)) return 0;
    for (i = 0; i < s->m.nd; ++i)
        if (!(s->tmp2[i] > NH_DOMAIN_TOL)) return 0;
    return 1;
}

/* the slack of path row i for a measured state: NH_BOUND_TOL of its range, or of its
 * finite bound's size (at least 1) when one side is unbounded (+-1e20) */
static double nh_bound_tol(const nh_solver *s, int i)
{
    double lo = s->m.lbx[i], hi = s->m.ubx[i];
    if (lo > -1e19 && hi < 1e19) return NH_BOUND_TOL * (hi - lo);
    return NH_BOUND_TOL * fmax(1.0, lo > -1e19 ? fabs(lo) : fabs(hi));
}

#if NH_INTER
/* 1 if the intersample rows of the interval from x_k (scaled) with u_k hold: within
 * nh_bound_tol (slack, the anytime rule's rollout) or exactly (the cold guess) */
static int nh_inter_inside(nh_solver *s, const double *xk, const double *uk, int slack)
{
    int j, r;
    double *g = s->tmp2;
    if (nh_call(s, &s->m.ipath, xk, uk, s->p, NULL, g, NULL)) return 0;
    for (j = 0; j < s->m.ni; ++j) {
        double tol;
        r = j % s->m.nc;
        tol = slack ? nh_bound_tol(s, r) : 0.0;
        if (!(g[j] >= s->m.lbx[r] - tol && g[j] <= s->m.ubx[r] + tol)) return 0;
    }
    return 1;
}
#endif

/* 0 if x satisfies the path rows, else the status of the first row it violates:
 * NH_STATE_OUT_OF_BOUNDS (state_bounds, path_constraints) or NH_INVALID_INPUT (the domain's
 * rows).  A measured state is checked against the bounds without the margins (lbc, ubc) and
 * may exceed one by nh_bound_tol: the predicted x_1 meets it to the solver's tolerance, the
 * plant integrates more finely than the prediction.
 * strict: inside the open box of the planned bounds lbx, ubx (a setpoint). */
static int nh_row_status(nh_solver *s, const double *x, int strict)
{
    int i;
    if (s->m.nc == 0) return 0;
    if (nh_call(s, &s->m.path_x, x, NULL, NULL, NULL, s->tmp2, NULL)) return NH_INVALID_INPUT;
    for (i = 0; i < s->m.nc; ++i) {
        double v = s->tmp2[i], tol = nh_bound_tol(s, i);
        double lo = strict ? s->m.lbx[i] : s->m.lbc[i], hi = strict ? s->m.ubx[i] : s->m.ubc[i];
        if (strict ? !(v > lo && v < hi) : !(v >= lo - tol && v <= hi + tol))
            return i >= s->m.nc - s->m.ndr ? NH_INVALID_INPUT : NH_STATE_OUT_OF_BOUNDS;
    }
    return 0;
}

#if NH_OBS
/* ---------------------------------------------------------------------- obstacles (issue 34)
 * The obstacles are kept in the frame of the setpoint's position (nh_obs_frame), as the
 * rows see the vehicle (emit/obstacles.py): a site's coordinates far from the origin meet
 * only differences.  <name>_vertices gives the footprint's hull vertices at the evaluated
 * times of the interval from z_hat with u_hat: (time, body, vertex, [x, y]). */
#define NH_OBS_ROW_TOL 1e-6    /* metres an obstacle row of a rollout may miss (anytime rule) */
#ifndef NH_OBS_RELAX
#define NH_OBS_RELAX 1         /* a line the measured state is within the clearance of goes back
                                * to a floor (nh_obs_lines); 0: exactly to that state */
#endif
#define NH_OBS_IDLE 1.0        /* an unused slot's row: 0 . v + 1 + clearance - clearance = 1 */

/* body b's hull points at the times ts..te-1 of the interval in s->vert -> s->opts */
static int nh_obs_points(const nh_solver *s, int b, int ts, int te)
{
    int t, i, off = 0, cnt = 0;
    for (i = 0; i < b; ++i) off += s->m.body_nv[i];
    for (t = ts; t < te; ++t)
        for (i = 0; i < s->m.body_nv[b]; ++i, ++cnt) {
            s->opts[2 * cnt] = s->vert[2 * (t * s->m.nvert + off + i)];
            s->opts[2 * cnt + 1] = s->vert[2 * (t * s->m.nvert + off + i) + 1];
        }
    return cnt;
}

/* the largest n . v over the vertices v of piece p (its supporting line along n = L[0..1]) */
static double nh_obs_support(const nh_obstacles *o, int p, const double *L)
{
    int q;
    double hi = -INFINITY;
    for (q = 0; q < o->p_nv[p]; ++q) {
        const double *v = o->w[o->p_obs[p]][o->vi[o->p_off[p] + q]];
        double r = L[0] * v[0] + L[1] * v[1];
        if (r > hi) hi = r;
    }
    return hi;
}

/* the smallest row n . v - c - clear of line L = (n_x, n_y, c) over the np points v */
static double nh_obs_row_min(const double *L, const double *v, int np, double clear)
{
    int i;
    double lo = INFINITY;
    for (i = 0; i < np; ++i) {
        double r = L[0] * v[2 * i] + L[1] * v[2 * i + 1] - L[2] - clear;
        if (r < lo) lo = r;
    }
    return lo;
}

/* this step's lines from the iterate w (the shifted previous plan; NULL: none, standing still
 * at the measured state): per interval k and body b the nearest pieces to the body over the
 * interval and the lines that have them on their far side (nh_obs_nearest).  A line is then
 * moved back, where needed, to hold at the measured state (which the rows cannot move: it was
 * accepted, it does not overlap, but may be within the clearance) and at the plan the step
 * starts from: standing still and the warm start keep every row, so the OCP is never
 * infeasible (a driftless vehicle can always stop) and the barrier solve starts inside.
 * Where the measured body is on the piece's side of a line, its own line to the piece
 * replaces it (moving the line that far would put it inside the piece).  A moved line may
 * no longer have the whole piece on its far side: the applied input is checked against all
 * obstacles in any case (nh_solve). */
static void nh_obs_lines(nh_solver *s, const double *w)
{
    int k, b, j, i, t, K = s->m.nearest, nb = s->m.nbody, nt = s->m.ntimes, off;
    int idx[16];
    double nrm[32], c[16], dist[16], clear = s->m.margin + s->m.sag;
    double *v0 = s->opts + 2 * s->m.ntimes * s->m.nvert;   /* the measured state's vertices */
    const nh_obstacles *o = &s->obs[s->cur];
    memset(s->tmp2, 0, (size_t)s->m.nu * sizeof(double));
    nh_call(s, &s->m.vertices, s->x0, s->tmp2, s->p, NULL, s->vert, NULL);
    memcpy(v0, s->vert, (size_t)(2 * s->m.nvert) * sizeof(double));
    for (k = 0; k < s->m.H; ++k) {
        double *P = nh_obs_P(s, k), L[3];
        if (w == NULL)   /* no plan before: standing still at the measured state */
            memcpy(s->vert, v0, (size_t)(2 * s->m.nvert) * sizeof(double));
        else
            nh_call(s, &s->m.vertices, nh_xk(s, w, k), w + k * s->nb, s->p, NULL, s->vert, NULL);
        for (b = 0, off = 0; b < nb; off += s->m.body_nv[b], ++b) {
            int np = nh_obs_points(s, b, 0, w == NULL ? 1 : nt);
            int n = nh_obs_nearest(o, s->opts, np, K, idx, nrm, c, dist);
            for (j = 0; j < K; ++j) {
                double lo;
                if (j >= n) { L[0] = 0.0; L[1] = 0.0; L[2] = -(NH_OBS_IDLE + clear); }
                else {
                    L[0] = nrm[2 * j]; L[1] = nrm[2 * j + 1]; L[2] = c[j];
                    lo = nh_obs_row_min(L, v0 + 2 * off, s->m.body_nv[b], clear);
                    if (lo < -clear) {
                        /* the measured state is beyond this line: moved back to it, the line
                         * would enter the piece; the measured body's own line to the piece
                         * instead (it is outside the piece, the body at distance >= 0) */
                        nh_obs_separation(o, idx[j], v0 + 2 * off, s->m.body_nv[b], L, L + 2);
                        lo = nh_obs_row_min(L, v0 + 2 * off, s->m.body_nv[b], clear);
                    }
#if NH_OBS_RELAX
                    /* within the clearance (margin + sag) now: the line goes back to a
                     * floor, every vertex the larger of margin and sag beyond the piece's
                     * supporting line at the samples (the margin kept there; between two
                     * samples the chord may give up to the sag of it), so that the measured
                     * state has slack against it; exactly to the measured state where that is
                     * closer than the floor.  (The floor of the warm start's bound below,
                     * the sag alone, let the lane starts of the parallel-parking scene use
                     * up the margin 0.01: clearance 0.0023.)  Held exactly at the measured state
                     * (NH_OBS_RELAX 0), a car within the clearance of two pieces had zero
                     * slack in every stage's rows at once, and every solve failed on the same
                     * state for good (TPCAP case 10, bench/tpcap/README.md).  The floor bounds
                     * the creep that made the hold exact before the bound existed */
                    if (lo < 0.0) {
                        double fl = nh_obs_support(o, idx[j], L) - fmin(s->m.margin, s->m.sag);
                        L[2] = fmin(L[2] + lo, fl);
                    }
#else
                    if (lo < 0.0) L[2] += lo;    /* exactly: no closer than now (no creep) */
#endif
                    /* and at the plan the step starts from: every row then holds at the
                     * warm start (from a start outside its rows the barrier solve failed on
                     * a third of the scene's steps, with 3-4x the iterations; a line so
                     * moved into a piece is caught by the applied input's check) */
                    for (i = 0; i < np; ++i) {
                        double r = L[0] * s->opts[2 * i] + L[1] * s->opts[2 * i + 1] - L[2] - clear;
                        if (r < 0.0) L[2] += r;
                    }
                    /* but never into the piece: the rows keep every vertex at least the sag
                     * beyond the piece's supporting line, so the footprint stays off it
                     * between the samples too; only the margin may be given up.  (Moved
                     * without this bound, a line the plan before had pushed into the piece
                     * was moved in further step after step, and the car cut a parked car's
                     * corner between two samples.)  A warm start beyond the bounded line
                     * starts the solve outside that row; standing still keeps it. */
                    {   /* (the bound itself no further than standing still allows: the
                         * measured body may be within the sag of the line's extension) */
                        double lim = nh_obs_support(o, idx[j], L) - s->m.margin;
                        double hold = L[2] + nh_obs_row_min(L, v0 + 2 * off, s->m.body_nv[b], clear);
                        if (hold < lim) lim = hold;
                        if (L[2] < lim) L[2] = lim;
                    }
                }
                for (t = 0; t < nt; ++t) memcpy(P + 3 * ((t * nb + b) * K + j), L, sizeof L);
            }
            /* time 0 of interval k is x_k, the end of interval k-1: a line it repeats there
             * (a vehicle standing still) would be the same row twice, and the barrier solve's
             * multipliers of two equal rows are not unique (it stalled, the duals growing);
             * at k = 0 the rows of x_0, a constant, are not needed at all */
            for (j = 0; j < K; ++j) {
                double *L0 = P + 3 * (b * K + j);
                int dup = k == 0;
                for (i = 0; i < K && !dup && j < n; ++i) {
                    const double *Lp = nh_obs_P(s, k - 1) + 3 * (((nt - 1) * nb + b) * K + i);
                    dup = Lp[0] == L0[0] && Lp[1] == L0[1] && Lp[2] == L0[2];
                }
                if (dup) { L0[0] = 0.0; L0[1] = 0.0; L0[2] = -(NH_OBS_IDLE + clear); }
            }
        }
    }
}

/* 1 if the footprint at one of the times ts..te-1 of the interval from z_hat xk with u_hat
 * uk meets an obstacle grown by margin */
static int nh_obs_hit(nh_solver *s, const double *xk, const double *uk, int ts, int te, double margin)
{
    int b, t;
    const nh_obstacles *o = &s->obs[s->cur];
    if (nh_call(s, &s->m.vertices, xk, uk, s->p, NULL, s->vert, NULL)) return 1;
    for (t = ts; t < te; ++t)      /* each pose by itself (the hull of two would be larger) */
        for (b = 0; b < s->m.nbody; ++b)
            if (nh_obs_overlap(o, s->opts, nh_obs_points(s, b, t, t + 1), margin)) return 1;
    return 0;
}

/* 1 if the footprint at the deviation xi (setpoint frame) meets an obstacle grown by margin */
static int nh_obs_hit_at(nh_solver *s, const double *xi, double margin)
{
    double keep = s->p[s->m.nx], *zh = s->tmp2, *uh = s->tmp2 + s->m.nx;
    int hit;
    s->p[s->m.nx] = 1.0;
    nh_call(s, &s->m.chart, xi, s->p, NULL, NULL, zh, NULL);
    memset(uh, 0, (size_t)s->m.nu * sizeof(double));
    hit = nh_obs_hit(s, zh, uh, 0, 1, margin);
    s->p[s->m.nx] = keep;
    return hit;
}

/* 1 if stage k's obstacle rows hold within tol at (xk, uk) (the anytime rule's rollouts) */
static int nh_obs_rows_hold(nh_solver *s, int k, const double *xk, const double *uk, double tol)
{
    int i;
    double *g = s->tmp2;
    if (nh_call(s, &s->m.orows, xk, uk, s->p, nh_obs_P(s, k), g, NULL))
        return 0;
    for (i = 0; i < s->m.no; ++i)
        if (!(g[i] >= -tol)) return 0;
    return 1;
}

/* new obstacles (x, y pairs of all polygons, n_vertices[i] each; absolute coordinates):
 * 0, or an NH_OBS_E_* error of nh_obs_set, or NH_OBS_E_AT_SETPOINT if the footprint at the
 * setpoint (grown by the margin) meets one; on an error the obstacles are unchanged */
#define NH_OBS_E_AT_SETPOINT 100
static int nh_set_target(nh_solver *s, const double *d);
static int nh_set_obstacles(nh_solver *s, int n, const int *n_vertices, const double *xy, int *bad)
{
    int nx = s->m.nx, e, old = s->cur;
    double *xi = s->aux;
    const double *dp = s->d;
    e = nh_obs_set(&s->obs[1 - old], n, n_vertices, xy, dp[s->m.ipos[0]], dp[s->m.ipos[1]], bad);
    if (e) return e;
    s->cur = 1 - old;
    for (e = 0; e < nx; ++e) xi[e] = s->goal[e] - dp[e];     /* the goal, not a route's target */
    if (nh_obs_hit_at(s, xi, s->m.margin)) {
        s->cur = old;
        return NH_OBS_E_AT_SETPOINT;
    }
    memset(xi, 0, (size_t)nx * sizeof(double));
    if (s->rlen > 0 && nh_obs_hit_at(s, xi, s->m.margin)) {  /* they cover the route's target */
        s->rlen = 0;
        nh_set_target(s, s->goal);
    }
    return 0;
}
#endif

/* A run-time setpoint must be finite, inside the domain and the state bounds, and regular:
 * |det A^T(d)| >= NH_REGULAR_TOL |det A^T(d_0)| and finite (the adapted frame stays a basis);
 * a fixed-setpoint controller accepts only its own d.  The warm start is kept: the stored
 * plan is re-expressed in the privileged coordinates of the new setpoint. */
static void nh_escape_end(nh_solver *s);

/* Standing still is judged afresh: the stand-still retry may run again from its first guess
 * (a new setpoint, new weights, a reset, a solve that moves, the escape's start and end). */
static void nh_still_afresh(nh_solver *s)
{
    s->still_retried = 0;
    if (s->task >= NH_TASK_STILL) s->task = NH_TASK_NONE;   /* a retry left unfinished */
}

/* the solve's setpoint d (the user's goal, or the route's target: nh_route.c) */
static int nh_set_target(nh_solver *s, const double *d)
{
    int i, k, nx = s->m.nx, nu = s->m.nu;
    double det, *dold = s->aux, *xi = s->aux + s->m.nx, rho = s->p[s->m.nx];
    if (d == NULL) return NH_INVALID_SETPOINT;
    for (i = 0; i < nx; ++i)
        if (!isfinite(d[i]) || fabs(d[i]) > NH_MAX_ABS_STATE) return NH_INVALID_SETPOINT;
    if (!s->m.runtime_setpoint) {
        for (i = 0; i < nx; ++i)
            if (d[i] != s->m.setpoint[i]) return NH_INVALID_SETPOINT;
        return NH_OK;
    }
    if (!nh_in_domain(s, d) || nh_row_status(s, d, 1)) return NH_INVALID_SETPOINT;
    det = nh_regularity(s, d);
    if (!(isfinite(det) && fabs(det) >= NH_REGULAR_TOL * s->det_nominal)) return NH_INVALID_SETPOINT;
#if NH_OBS
    {   /* the footprint at d, grown by the margin, off every obstacle (in d's frame) */
        int hit;
        memcpy(dold, s->d, (size_t)nx * sizeof(double));
        memcpy(s->d, d, (size_t)nx * sizeof(double));
        nh_obs_frame(&s->obs[s->cur], d[s->m.ipos[0]], d[s->m.ipos[1]]);
        memset(xi, 0, (size_t)nx * sizeof(double));
        hit = nh_obs_hit_at(s, xi, s->m.margin);
        memcpy(s->d, dold, (size_t)nx * sizeof(double));
        if (hit) {
            nh_obs_frame(&s->obs[s->cur], dold[s->m.ipos[0]], dold[s->m.ipos[1]]);
            return NH_INVALID_SETPOINT;
        }
    }
#endif
    /* the stored plan (scale rho_prev): absolute states kept, coordinates of the new d */
    memcpy(dold, s->d, (size_t)nx * sizeof(double));
    s->p[nx] = s->rho_prev;
    for (k = 0; k < s->m.H; ++k) {
        double *zk = s->pw + k * s->nb + nu;
        memcpy(s->d, dold, (size_t)nx * sizeof(double));
        nh_call(s, &s->m.chart_inv, zk, s->p, NULL, NULL, xi, NULL);
        for (i = 0; i < nx; ++i) xi[i] += dold[i] - d[i];
        memcpy(s->d, d, (size_t)nx * sizeof(double));
        nh_call(s, &s->m.chart, xi, s->p, NULL, NULL, zk, NULL);
    }
    memcpy(s->d, d, (size_t)nx * sizeof(double));
    s->p[nx] = rho;
    nh_still_afresh(s);         /* a new setpoint */
    s->task = NH_TASK_NONE;     /* an unfinished sub-solve was for the old one */
    nh_escape_end(s);
    nh_update_chart_jac(s);
    return NH_OK;
}

/* the user's setpoint: the goal; a route to the one before is dropped (nh_prepare plans one) */
static int nh_set_setpoint(nh_solver *s, const double *d)
{
    int st = nh_set_target(s, d);
#if NH_OBS
    if (st == NH_OK) {
        memcpy(s->goal, s->d, (size_t)s->m.nx * sizeof(double));
        nh_route_drop(s);
    }
#endif
    return st;
}

/* ---------------------------------------------------------------------- solve */
static double nh_stage_cost(nh_solver *s, const double *x, const double *u)
{
    double v = 0.0;
    if (nh_call(s, &s->m.l, x, u, s->p, NULL, &v, NULL)) return NAN;
    return v;
}

/* deterministic cold start: u_k from a fixed smooth non-zero pattern (variant selects
 * the phase; u = 0 is a KKT point of the tailored OCP at many states), x by forward
 * simulation of that guess through F.  The amplitude of input j balances its cost
 * r_j |u_j|^f_j against the cost of standing still, l(x0, 0) (eq:MPC_cost), capped
 * at 30% of the bound, in the scaled variables (so it is O(1) at every scale).
 * keep_rows (after a cold solve failed, nh_solve): the amplitude is halved until the guess
 * keeps every path row (at most NH_GUESS_HALVINGS times; standing still keeps them, x0
 * does): a guess far outside a row (the rear-axle car's steering angle driven past +-pi/2)
 * is a start neither backend recovers from, while from other starts the full guess outside
 * a row is the better one (the one trailer against a wall, bench/roa/README.md). */
#define NH_GUESS_HALVINGS 12
static void nh_cold_guess(nh_solver *s, int variant, double l0, int keep_rows)
{
    int k, j, i, h, nu = s->m.nu, nx = s->m.nx, nc = s->m.nc;
    double gain = 1.0;
    /* variants 0 and 1: the pattern's two phases; from 2 on (NH_STILL_GUESSES > 2) also
     * faster patterns, 1 + v/2 periods over the horizon, up to 80 % of the bound */
    double freq = (double)(1 + variant / 2), cap = variant < 2 ? 0.3 : 0.8;
    for (h = 0; h <= NH_GUESS_HALVINGS; ++h, gain *= 0.5) {
        int inside = 1;
#if NH_OBS
        /* no halving kept the rows: stand still, which keeps every obstacle row exactly (the
         * lines hold at the measured state) and every path row (x0 does).  The last halving
         * unchecked left a guess that could still cut a line held at the measured state, and
         * a car within the clearance of a line failed the same cold solve step after step,
         * standing still for good (TPCAP case 04, bench/tpcap/README.md) */
        if (h == NH_GUESS_HALVINGS) gain = 0.0;
#endif
        for (k = 0; k < s->m.H; ++k) {
            double *uk = s->w + k * s->nb, *xn = s->w + k * s->nb + nu;
            for (j = 0; j < nu; ++j) {
                double bound = s->xu[j] < -s->xl[j] ? s->xu[j] : -s->xl[j];
                double a = pow(l0 / (s->m.dt * s->weights[nx + j]), 1.0 / s->m.input_exponents[j]);
                double ph = freq * 6.283185307179586 * (double)k / (double)s->m.H;
                if (!(a < cap * bound)) a = cap * bound;
                uk[j] = s->opt.zero_initial_guess ? 0.0
                      : gain * a * cos((double)(j + 1) * ph + 1.3 * (double)j + 2.1 * (double)variant);
#if NH_RATE
                uk[j] = nh_rate_clip(s, j, uk[j], k == 0 ? s->ulh[j] : uk[j - s->nb]);
#endif
            }
            nh_call(s, &s->m.F, nh_xk(s, s->w, k), uk, s->p, NULL, xn, NULL);
            for (j = 0; j < nx; ++j)
                if (!isfinite(xn[j])) xn[j] = s->x0[j];
#if NH_OBS
            /* the obstacle rows always: a guess through an obstacle is a start the barrier
             * solve does not recover from (it stalls at a primal infeasibility), while the
             * lines are moved to hold at the measured state (nh_obs_lines): a small enough
             * guess keeps them */
            if (inside && h < NH_GUESS_HALVINGS && !nh_obs_rows_hold(s, k, nh_xk(s, s->w, k), uk, 0.0))
                inside = 0;
#endif
            if (keep_rows && nc > 0 && inside && h < NH_GUESS_HALVINGS) {
                if (nh_call(s, &s->m.path, xn, s->p, NULL, NULL, s->tmp2, NULL)) inside = 0;
                for (i = 0; i < nc && inside; ++i)
                    if (!(s->tmp2[i] >= s->m.lbx[i] && s->tmp2[i] <= s->m.ubx[i])) inside = 0;
#if NH_INTER
                if (inside && !nh_inter_inside(s, nh_xk(s, s->w, k), uk, 0)) inside = 0;
#endif
            }
        }
        if (inside || s->opt.zero_initial_guess) break;
    }
    memset(s->mg, 0, (size_t)s->ncon * sizeof(double));
    memset(s->ml, 0, (size_t)s->n * sizeof(double));
    memset(s->mu, 0, (size_t)s->n * sizeof(double));
}

#if NH_DRIFT
/* The extended system of `actuators:` (issue 36) has a drift: u = 0 does not hold the state
 * (a lagging drive coasts while its velocity decays, an acceleration input keeps it).
 * x <- F(x, 0) in place, in the scale rho (s->p[nx] restored after). */
static void nh_drift_step(nh_solver *s, double *x, double rho)
{
    int i, nx = s->m.nx;
    double *zero = s->tmp, *xn = s->tmp + s->m.nu, keep = s->p[nx];
    memset(zero, 0, (size_t)s->m.nu * sizeof(double));
    s->p[nx] = rho;
    if (nh_call(s, &s->m.F, x, zero, s->p, NULL, xn, NULL) == 0)
        for (i = 0; i < nx; ++i)
            if (isfinite(xn[i])) x[i] = xn[i];
    s->p[nx] = keep;
}

/* The scaled cost of standing still from z_hat(x_0): u = 0 over the horizon, rolled out
 * through F (sum_k l(x_k, 0); without a drift H l(x_0, 0) = l0, which is returned as is).
 * Each x_k is written to plan (nx each, k = 1..H, scaled coordinates) when plan != NULL. */
static double nh_still_value(nh_solver *s, double l0, double *plan)
{
    int k, nx = s->m.nx;
    double J = 0.0, *x = s->tmp2, *zero = s->tmp2 + nx;
    memset(zero, 0, (size_t)s->m.nu * sizeof(double));
    memcpy(x, s->x0, (size_t)nx * sizeof(double));
    for (k = 0; k < s->m.H; ++k) {
        J += nh_stage_cost(s, x, zero);
        nh_drift_step(s, x, s->rho);
        if (plan) memcpy(plan + k * nx, x, (size_t)nx * sizeof(double));
    }
    (void)l0;
    return isfinite(J) ? J : INFINITY;
}
#else
static double nh_still_value(nh_solver *s, double l0, double *plan)
{
    (void)s; (void)plan;
    return l0;
}
#endif

/* shift the last accepted solution by one interval; the appended input is 0 (driftless:
 * the state then stays put; with a drift, NH_DRIFT, the appended state is F(x_{H-1}, 0)).  The stored plan is in the scale rho_prev: primal variables
 * are re-dilated, z_hat_i *= (rho_prev/rho)^r_i, u_hat_j *= (rho_prev/rho)^s_j, and the
 * multipliers follow from the unscaled ones (lambda_i = lambda_hat_i scale rho^(degree-r_i)). */
static void nh_shift_iterate(nh_solver *s, const double *pw, const double *pmg, const double *pml,
                             const double *pmu, double rho_src, double scale_src, double *gw,
                             double *gmg, double *gml, double *gmu, double *sw, int shift)
{
    int k, i, nb = s->nb, nu = s->m.nu, nx = s->m.nx, nc = s->m.nc, H = s->m.H;
    double q = rho_src / s->rho, sr = scale_src / s->scale, lc;
    /* per entry of a block [u_k, x_{k+1}]: f = primal factor, l = multiplier factor */
    double *f = s->fac, *l = s->fac + nb, *fz = f + nu, *lz = l + nu;
    for (i = 0; i < nb; ++i) {
        double deg = (double)(i < nu ? s->m.s_deg[i] : s->m.r_deg[i - nu]);
        f[i] = pow(q, deg);
        l[i] = sr * pow(q, s->m.degree - deg);
    }
    lc = sr * pow(q, s->m.degree);
    for (k = 0; k < H; ++k) {
        int src = k + shift < H ? k + shift : H - 1;
        for (i = 0; i < nb; ++i) {     /* the states have no bounds: their duals stay 0 */
            double li = i < nu ? l[i] : 0.0;
            if (sw) sw[k * nb + i] = pw[src * nb + i];
            gw[k * nb + i] = pw[src * nb + i] * f[i];
            gml[k * nb + i] = pml[src * nb + i] * li;
            gmu[k * nb + i] = pmu[src * nb + i] * li;
        }
        for (i = 0; i < nx; ++i) gmg[k * nx + i] = pmg[src * nx + i] * lz[i];
        for (i = 0; i < nc; ++i) gmg[H * nx + k * nc + i] = pmg[H * nx + src * nc + i] * lc;
#if NH_RATE
        for (i = 0; i < s->nq; ++i)   /* per u_hat_j row: the factor of u_j's bound duals */
            gmg[H * (nx + nc) + k * s->nq + i] = pmg[H * (nx + nc) + src * s->nq + i] * l[i % nu];
#endif
#if NH_MIXED
        for (i = 0; i < nh_ng(s); ++i)  /* undilated rows, as the path rows' */
            gmg[nh_ioff(s) + k * nh_ng(s) + i] = pmg[nh_ioff(s) + src * nh_ng(s) + i] * lc;
#endif
    }
    if (shift)
        for (i = 0; i < nu; ++i) {
            gw[(H - 1) * nb + i] = nh_clip(0.0, s->xl[i], s->xu[i]);
            if (sw) sw[(H - 1) * nb + i] = gw[(H - 1) * nb + i];
        }
    for (i = 0; i < nx && shift; ++i) {  /* x_H = F(x_{H-1}, 0) = x_{H-1} */
        gw[(H - 1) * nb + nu + i] = H > 1 ? gw[(H - 2) * nb + nu + i] : s->x0[i];
        if (sw) sw[(H - 1) * nb + nu + i] = H > 1 ? sw[(H - 2) * nb + nu + i] : s->x0[i] / fz[i];
    }
#if NH_DRIFT
    if (shift) {   /* with a drift u = 0 does not hold the state: x_H = F(x_{H-1}, 0) */
        nh_drift_step(s, gw + (H - 1) * nb + nu, s->rho);
        if (sw) nh_drift_step(s, sw + (H - 1) * nb + nu, rho_src);
    }
#endif
}

/* the stored plan, shifted: the warm start guess gw.. and the exact fallback plan sw */
static void nh_shift_guess(nh_solver *s, int shift)
{
    nh_shift_iterate(s, s->pw, s->pmg, s->pml, s->pmu, s->rho_prev, s->scale_prev,
                     s->gw, s->gmg, s->gml, s->gmu, s->sw, shift);
}

/* the stored plan and multipliers shifted by one interval in place, in their own scale
 * (after a fallback: applying it again gives exactly the next stored input) */
static void nh_shift_stored(nh_solver *s)
{
    int k, nb = s->nb, nx = s->m.nx, nc = s->m.nc, H = s->m.H;
    memcpy(s->pw, s->sw, (size_t)s->n * sizeof(double));
    for (k = 0; k + 1 < H; ++k) {
        memmove(s->pml + k * nb, s->pml + (k + 1) * nb, (size_t)nb * sizeof(double));
        memmove(s->pmu + k * nb, s->pmu + (k + 1) * nb, (size_t)nb * sizeof(double));
        memmove(s->pmg + k * nx, s->pmg + (k + 1) * nx, (size_t)nx * sizeof(double));
        if (nc > 0)
            memmove(s->pmg + H * nx + k * nc, s->pmg + H * nx + (k + 1) * nc, (size_t)nc * sizeof(double));
#if NH_RATE
        memmove(s->pmg + H * (nx + nc) + k * s->nq, s->pmg + H * (nx + nc) + (k + 1) * s->nq,
                (size_t)s->nq * sizeof(double));
#endif
#if NH_MIXED
        memmove(s->pmg + nh_ioff(s) + k * nh_ng(s), s->pmg + nh_ioff(s) + (k + 1) * nh_ng(s),
                (size_t)nh_ng(s) * sizeof(double));
#endif
    }
}

/* ---------------------------------------------------------------------- the per-step budget
 * Every sub-solve of one nh_solve (the main solve, its recoveries, the stand-still guesses)
 * draws from one budget of nh_options.max_iter units: one per iteration, and one for the
 * start of every sub-solve after the first (it evaluates the stage derivatives once, about
 * an iteration's work).  A step's work is then bounded by the budget, whatever the solve
 * meets (bench/firmware/README.md, issue 35).  A sub-solve the budget (or the deadline)
 * cuts is not lost: its iterate, scale and barrier parameter are kept (nh_keep_unfinished)
 * and the next step continues it warm (nh_resume), as a real-time iteration does, while
 * the anytime rule decides what is applied meanwhile; a recovery or a stand-still retry so
 * spreads over steps, and goes on where it stopped. */

static void nh_copy_iterate(nh_solver *s, double *w, double *mg, double *ml, double *mu, int to);

/* A continued sub-solve that has not converged after this many steps counts as failed (the
 * budget cut it in every one of them): the main solve's recovery chain starts (cold, cold in
 * the path rows, relaxed), a recovery goes on to the next one, a stand-still guess to the next
 * guess.  In the yard a warm solve cut by a small budget either converges within a few steps
 * or, continued, never does (the iterate keeps re-planning from a moving state); a cold
 * solve needs 100-1000 iterations, so it gets more steps (bench/firmware/README.md). */
#ifndef NH_CONT_STEPS
#define NH_CONT_STEPS 16
#endif
#ifndef NH_CONT_COLD_STEPS
#define NH_CONT_COLD_STEPS 20
#endif
#ifndef NH_STILL_CUT
#define NH_STILL_CUT 0
#endif
#ifndef NH_CONT_APPLIED
#define NH_CONT_APPLIED 1
#endif

/* the next sub-solve of the main solve's recovery chain after a failed one (NONE: none) */
static int nh_next_phase(const nh_solver *s, int phase)
{
    phase = phase == NH_TASK_MAIN ? (NH_WARM_FAIL_COLD ? NH_TASK_COLD : NH_TASK_NONE)
          : phase == NH_TASK_COLD ? (s->m.nc > 0 ? NH_TASK_COLD_ROWS : NH_TASK_RELAX)
          : phase == NH_TASK_COLD_ROWS ? NH_TASK_RELAX : NH_TASK_NONE;
    if (phase == NH_TASK_RELAX && !(NH_RELAX_TOL > 0.0)) phase = NH_TASK_NONE;
    return phase;
}

/* one backend run within what is left of the step's budget */
static int nh_run(nh_solver *s, int warm, double *obj, int *iters)
{
    int st;
    if (s->runs++ > 0) --s->left;            /* a later sub-solve's start */
    if (s->left < 0) {                       /* nothing left to start it with */
        s->resuming = s->ran_resumed = 0;
        s->left = 0;
        s->cut = 1;
        s->iters = 0;
        *obj = INFINITY;
        return NH_MAX_ITER;
    }
    s->run_cap = s->left;
    st = nhb_run(s, warm, obj);
    s->ran_resumed = s->resuming;
    s->resuming = 0;
    s->warm_mu = NH_WARM_MU;
    s->left -= s->iters;
    *iters += s->iters;
    if (st == NH_MAX_ITER || st == NH_TIMEOUT) s->cut = 1;
    return st;
}

/* the unfinished sub-solve's iterate, for the next step (nothing if it is not finite, or
 * if the main solve was cut before its first iteration: its iterate is the shifted plan,
 * which the next step shifts again from the stored one, bit for bit as a fallback does),
 * and the backend's solver state where it stopped (nhb_keep: the riccati backend's filter,
 * barrier mode, row slacks..., so that the next step goes on with the same solve).  A run
 * that went on from such a state keeps it even when cut before its first iteration. */
static void nh_keep_unfinished(nh_solver *s, int task)
{
    int i, kept = s->ran_resumed;
    if (task == NH_TASK_MAIN && s->iters == 0 && !kept) return;
    s->task = task;
    s->u_fresh = s->iters == 0 && !kept;
    if (s->u_fresh) return;
    for (i = 0; i < s->n; ++i)
        if (!isfinite(s->w[i])) { s->task = NH_TASK_NONE; return; }
    nh_copy_iterate(s, s->uw, s->umg, s->uml, s->umu, 1);
    s->u_rho = s->rho;
    s->u_scale = s->scale;
    s->u_mu = s->mu_last;
    s->u_kept = nhb_keep(s);
}

/* the iterate the last step left unfinished, shifted and re-dilated into this step's scale,
 * as the start of a warm run from its own barrier parameter; the backend goes on from the
 * solver state it kept, shifted and rescaled the same way (the row multipliers' factor) */
static void nh_resume(nh_solver *s)
{
    nh_shift_iterate(s, s->uw, s->umg, s->uml, s->umu, s->u_rho, s->u_scale,
                     s->w, s->mg, s->ml, s->mu, NULL, !s->unshifted);
    s->warm_mu = s->u_mu > 0.0 ? s->u_mu : NH_WARM_MU;
    s->resuming = 1;
    s->r_shift = !s->unshifted;
    s->r_dscale = (s->u_scale / s->scale) * pow(s->u_rho / s->rho, s->m.degree);
}

/* One sub-solve of the main solve's chain (nh_solve): start 0 from the phase's own guess,
 * 1 from the iterate in w (the shifted plan for NH_TASK_MAIN, the first solve's cold guess
 * for NH_TASK_COLD), 2 continuing the last step's unfinished one.  NH_TASK_COLD_ROWS: the
 * cold guess shrunk into the path rows.  NH_TASK_RELAX: one cold solve to the relaxed KKT
 * tolerance max(tol, NH_RELAX_TOL), after the solves to tol failed.  From folded
 * two-trailer starts with the hitch rows active the cold solve reaches a KKT error of 4e-6
 * and then, as mu falls further, leaves that plan and fails (bench/roa/README.md, issue 21);
 * no iterate usable for the anytime rule remains and every step repeats the failure.  A
 * plan that met the relaxed tolerance only is reported acceptable; the next solve starts
 * warm from it with the full tolerance.  Both backends (nhb_set_options re-reads tol). */
static int nh_run_phase(nh_solver *s, int phase, int start, double l0, double *obj, int *iters)
{
    int st;
    double tol = s->opt.tol;
    if (start == 2) nh_resume(s);
    else if (start == 0)
        nh_cold_guess(s, 0, l0, phase == NH_TASK_COLD_ROWS || (phase == NH_TASK_RELAX && s->m.nc > 0));
    if (phase == NH_TASK_RELAX && s->opt.tol < NH_RELAX_TOL) {
        s->opt.tol = NH_RELAX_TOL;
        nhb_set_options(s);
    }
    st = nh_run(s, start == 2 || phase == NH_TASK_MAIN, obj, iters);
    if (s->opt.tol != tol) {
        s->opt.tol = tol;
        nhb_set_options(s);
        if (st == NH_OK) st = NH_ACCEPTABLE;
    }
    return st;
}

/* The stand-still escape (issue 21).  With the tailored cost, standing still can be the
 * best plan within the horizon far from the setpoint: two trailers 0.65-1.4 m in front of it,
 * where only x's term (weight 1e-8) is left and every manoeuvre that brings x back first
 * raises the y and hitch terms by more than the horizon's x term (the cost is homogeneous, so
 * this holds on a whole ray of states; six cold guesses find nothing better, a horizon of
 * 2.7x would).  Then the weight of the term that standing still pays most is raised by
 * NH_ESCAPE_GAIN for the next NH_ESCAPE_STEPS solves (the OCP, its rows and bounds stay as
 * they are), and restored after them; a new stand-still starts another escape.  The
 * quadratic cost (degree 2) is left alone: there standing still near the setpoint is the
 * known property of the cost (Lemma 1) that the tests document. */
static void nh_escape_end(nh_solver *s)
{
    if (s->escape <= 0) return;
    memcpy(s->weights, s->wsave, (size_t)(s->m.nx + s->m.nu) * sizeof(double));
    s->escape = 0;
    nh_still_afresh(s);
}

static void nh_escape_begin(nh_solver *s)
{
    int i, j, best = -1, nx = s->m.nx, nu = s->m.nu;
    double tbest = 0.0, *zero = s->tmp2;
    memcpy(s->wsave, s->weights, (size_t)(nx + nu) * sizeof(double));
    memset(zero, 0, (size_t)nu * sizeof(double));
    for (i = 0; i < nx; ++i) {          /* q_i's term of l(x_0, 0) alone */
        double t;
        for (j = 0; j < nx + nu; ++j) s->weights[j] = j == i ? s->wsave[i] : 0.0;
        t = nh_stage_cost(s, s->x0, zero);
        if (isfinite(t) && t > tbest) { tbest = t; best = i; }
    }
    memcpy(s->weights, s->wsave, (size_t)(nx + nu) * sizeof(double));
    if (best < 0) return;
    s->weights[best] *= NH_ESCAPE_GAIN;
    s->escape = NH_ESCAPE_STEPS + 1;
    nh_still_afresh(s);
}

static void nh_copy_iterate(nh_solver *s, double *w, double *mg, double *ml, double *mu, int to)
{
    size_t n = (size_t)s->n * sizeof(double), m = (size_t)s->ncon * sizeof(double);
    if (to) { memcpy(w, s->w, n); memcpy(mg, s->mg, m); memcpy(ml, s->ml, n); memcpy(mu, s->mu, n); }
    else { memcpy(s->w, w, n); memcpy(s->mg, mg, m); memcpy(s->ml, ml, n); memcpy(s->mu, mu, n); }
}

/* src's inputs clipped to this solve's box, rolled out through F from x_0 into dst (may
 * be src): a consistent plan.  Returns its scaled cost, or INFINITY if it is not finite or
 * leaves a path row (state_bounds, path_constraints) by more than nh_bound_tol. */
static double nh_rollout(nh_solver *s, const double *src, double *dst)
{
    int k, j, nu = s->m.nu, nc = s->m.nc, nb = s->nb;
    double J = 0.0, *c = s->tmp2;
    for (k = 0; k < s->m.H; ++k) {
        double *uk = dst + k * nb, *xn = dst + k * nb + nu;
        const double *xk = k == 0 ? s->x0 : dst + (k - 1) * nb + nu;
#if NH_RATE
        for (j = 0; j < nu; ++j)    /* within the rate window of the input before it */
            uk[j] = nh_rate_clip(s, j, src[k * nb + j], k == 0 ? s->ulh[j] : dst[(k - 1) * nb + j]);
#else
        for (j = 0; j < nu; ++j) uk[j] = nh_clip(src[k * nb + j], s->xl[j], s->xu[j]);
#endif
        J += nh_stage_cost(s, xk, uk);
#if NH_INTER
        if (!nh_inter_inside(s, xk, uk, 1)) return INFINITY;   /* between the samples too */
#endif
#if NH_OBS
        if (!nh_obs_rows_hold(s, k, xk, uk, NH_OBS_ROW_TOL)) return INFINITY;
#endif
        if (nh_call(s, &s->m.F, xk, uk, s->p, NULL, xn, NULL)) return INFINITY;
        if (nc > 0) {
            if (nh_call(s, &s->m.path, xn, s->p, NULL, NULL, c, NULL)) return INFINITY;
            for (j = 0; j < nc; ++j) {
                double tol = nh_bound_tol(s, j);
                if (!(c[j] >= s->m.lbx[j] - tol && c[j] <= s->m.ubx[j] + tol)) return INFINITY;
            }
        }
    }
    J /= s->scale;
    return isfinite(J) ? J : INFINITY;
}

static int nh_plan_is_zero(const nh_solver *s)
{
    int k, j;
    for (k = 0; k < s->m.H; ++k)
        for (j = 0; j < s->m.nu; ++j)
            if (fabs(s->w[k * s->nb + j]) > NH_ZERO_PLAN) return 0;
    return 1;
}

/* u = rho^s u_hat_0 (clipped); the plan in original units: u_k = rho^s u_hat_k,
 * x_k = d + xi(z_hat_k) (the exact inverse chart) */
static void nh_fill_result_at(nh_solver *s, const double *w, double *u, nh_result *res, double rho)
{
    int k, i, nx = s->m.nx, nu = s->m.nu;
    for (i = 0; i < nu; ++i) {
        double v = w[i] * nh_powi(rho, s->m.s_deg[i]);
        u[i] = nh_clip(isfinite(v) ? v : 0.0, s->m.lbu[i], s->m.ubu[i]);
    }
    if (res == NULL) return;
    if (res->plan_u)
        for (k = 0; k < s->m.H; ++k)
            for (i = 0; i < nu; ++i) res->plan_u[k * nu + i] = w[k * s->nb + i] * nh_powi(rho, s->m.s_deg[i]);
    if (res->plan_x)
        for (k = 0; k <= s->m.H; ++k) {
            double *xk = res->plan_x + k * nx;
            if (k == 0) memcpy(xk, s->xi0, (size_t)nx * sizeof(double));
            else nh_call(s, &s->m.chart_inv, nh_xk(s, w, k), s->p, NULL, NULL, xk, NULL);
            for (i = 0; i < nx; ++i) xk[i] += s->d[i];
        }
}

static void nh_fill_result(nh_solver *s, const double *w, double *u, nh_result *res)
{
    nh_fill_result_at(s, w, u, res, s->rho);
}

/* Floating-point floor of the scaled prediction.  Two roundings reach z_hat: that of the
 * absolute state (one ulp of max(|x_j|, |d_j|)), and that of the increments of one interval,
 * dt |G(x)| rho^s, which eq:Trafo1Bellaiche mixes into the high-weight coordinates (their
 * O(rho^{r_i}) values are differences of O(rho) terms away from axis-aligned frames).  Both
 * go through dz/dxi; when their sum exceeds NH_RES_TOL rho^{r_i} in some coordinate, x equals
 * d to floating-point resolution in that direction, and the NLP would only see rounding.
 * A state G does not depend on (m.translation: a position) is the exception (issue 34, item
 * 5): its rounding is that of the measured deviation x - d alone, the dynamics work in xi and
 * never see it.  Far out in a site's frame it dominates; a coordinate of weight > 1 it reaches
 * above NH_RES_MEAS |z_i| is at the resolution of the measurement and counts as 0 (it is set
 * to 0 in s->x0: a manoeuvre of size |z_i|^{1/r_i} would chase rounding), one of weight 1 is
 * kept (driving straight does not amplify it); the others go on to the setpoint.
 * Returns 1 below resolution (stop), 2 when it set coordinates to 0 (choose rho anew), else 0. */
static int nh_below_resolution(nh_solver *s, double rho)
{
    int i, j, k, nx = s->m.nx, nu = s->m.nu, zeroed = 0;
    const double *J = s->dzdxi;
    double *g = s->aux, *xa = s->tmp2;
    const double eps = 2.220446049250313e-16;
    for (j = 0; j < nx; ++j) xa[j] = s->xi0[j] + s->d[j];
    memset(g, 0, (size_t)nx * sizeof(double));
    for (k = 0; k < nu; ++k) {            /* |G(x)| rho^s per state: one interval's increment */
        double *gk = xa + nx, *uk = xa + 2 * nx;
        for (i = 0; i < nu; ++i) uk[i] = i == k ? nh_powi(rho, s->m.s_deg[k]) : 0.0;
        if (nh_call(s, &s->m.xdot, xa, uk, NULL, NULL, gk, NULL)) return 0;
        for (j = 0; j < nx; ++j) g[j] += fabs(gk[j]) * s->m.dt;
    }
    for (i = 0; i < nx; ++i) {
        double noise = 0.0, measured = 0.0;   /* measured: the translation states' share */
        for (j = 0; j < nx; ++j) {
            double a = fabs(xa[j]), b = fabs(s->d[j]), e = fabs(J[j * nx + i]) * eps;
            if (s->m.translation[j]) {
                measured += e * (a > b ? a : b);
                noise += e * NH_RES_INCR * g[j];
            } else {
                noise += e * ((a > b ? a : b) + NH_RES_INCR * g[j]);
            }
        }
        if (noise > NH_RES_TOL * nh_powi(rho, s->m.r_deg[i])) return 1;
        if (s->m.r_deg[i] > 1 && s->x0[i] != 0.0 && measured > NH_RES_MEAS * fabs(s->x0[i])) {
            s->x0[i] = 0.0;
            zeroed = 1;
        }
    }
    return zeroed ? 2 : 0;
}

/* the scale of this solve from the measured deviation (see nhmpc_runtime.h); 0 at d.
 * Leaves z(x_0) itself (rho = 1) in s->x0, its coordinates below the measurement's
 * resolution set to 0 (nh_below_resolution). */
static double nh_choose_rho(nh_solver *s)
{
    int i, pass, nx = s->m.nx;
    s->p[nx] = 1.0;
    nh_call(s, &s->m.chart, s->xi0, s->p, NULL, NULL, s->x0, NULL);   /* z itself */
    for (pass = 0; pass <= nx; ++pass) {  /* each pass sets one coordinate to 0 at least */
        double rmax = 0.0;
        int below;
        for (i = 0; i < nx; ++i) {
            double v = pow(fabs(s->x0[i]), 1.0 / (double)s->m.r_deg[i]);
            if (!isfinite(v)) return NAN;
            if (v > rmax) rmax = v;
        }
        if (!(rmax >= NH_TINY_RHO)) return 0.0;
        below = nh_below_resolution(s, rmax);
        if (below == 1) return 0.0;
        if (below == 0) return rmax;
    }
    return 0.0;
}

static void nh_zero_result(nh_solver *s, double *u, nh_result *res, int status)
{
    int i, k, nx = s->m.nx, nu = s->m.nu;
    for (i = 0; i < nu; ++i) u[i] = nh_clip(0.0, s->m.lbu[i], s->m.ubu[i]);
    res->status = status;
    if (res->plan_u) memset(res->plan_u, 0, (size_t)(s->m.H * nu) * sizeof(double));
    if (res->plan_x) {
        if (status == NH_OK)   /* at the setpoint: standing still is optimal */
            for (k = 0; k <= s->m.H; ++k)
                for (i = 0; i < nx; ++i) res->plan_x[k * nx + i] = s->d[i] + s->xi0[i];
        else memset(res->plan_x, 0, (size_t)((s->m.H + 1) * nx) * sizeof(double));
    }
    res->value = status == NH_OK ? 0.0 : NAN;
    res->solve_ms = 1e3 * (nh_now() - s->t_start);
}

static void nh_reset(nh_solver *s);

/* 1: rest this sample (u = 0, no solve); updates the rest state from s->xi0 */
static int nh_rest(nh_solver *s)
{
    int i, inside = 1, beyond = 0;
    for (i = 0; i < s->m.nx; ++i) {
        double a = fabs(s->xi0[i]);
        if (!(a <= s->tol[i])) inside = 0;
        if (!(a <= NH_REST_EXIT * s->tol[i])) beyond = 1;
    }
    if (s->at_rest && !beyond) return 1;
    s->at_rest = 0;
    s->inside = inside ? s->inside + 1 : 0;
    if (s->inside >= NH_REST_ENTER) {
        s->at_rest = 1;
        s->inside = 0;
        nh_reset(s);          /* the plan that led here is stale when the rest ends */
        return 1;
    }
#if NH_TOL_MODE >= 2
#if NH_TOL_MODE == 3
    for (i = 0; i < s->m.nx; ++i)          /* only near the box: the approach is unchanged */
        if (fabs(s->xi0[i]) > NH_TOL_NEAR * s->tol[i] && s->tol[i] > 0.0) return 0;
#endif
    for (i = 0; i < s->m.nx; ++i) {
        double a = fabs(s->xi0[i]) - NH_TOL_SHRINK * s->tol[i];
        s->xi0[i] = a > 0.0 ? (s->xi0[i] > 0.0 ? a : -a) : 0.0;
    }
#endif
    return 0;
}

#if NH_TOL_MODE == 1
/* the box's homogeneous norm: the smallest rho of a deviation tol_i e_i along one axis */
static double nh_tol_rho(nh_solver *s)
{
    int i, j, nx = s->m.nx;
    double best = INFINITY, *xi = s->aux, *z = s->aux + nx, keep = s->p[nx];
    s->p[nx] = 1.0;
    for (j = 0; j < nx; ++j) {
        double r = 0.0;
        if (!(s->tol[j] > 0.0)) continue;
        memset(xi, 0, (size_t)nx * sizeof(double));
        xi[j] = s->tol[j];
        nh_call(s, &s->m.chart, xi, s->p, NULL, NULL, z, NULL);
        for (i = 0; i < nx; ++i) {
            double v = pow(fabs(z[i]), 1.0 / (double)s->m.r_deg[i]);
            if (v > r) r = v;
        }
        if (r < best) best = r;
    }
    s->p[nx] = keep;
    return isfinite(best) ? best : 0.0;
}
#endif

#if NH_RATE
static int nh_solve_unlimited(nh_solver *s, const double *x, double *u, nh_result *res);

/* nh_solve with input rate limits: the OCP keeps them (nh_scale_bounds, the backend), and
 * the returned input is clamped to u_last +- R dt in any case (the solver's tolerance, a
 * cut solve, u = 0 of a refused state: the drive never sees a larger step); it becomes
 * u_last of the next solve */
static int nh_solve(nh_solver *s, const double *x, double *u, nh_result *res)
{
    int j, st = nh_solve_unlimited(s, x, u, res);
    for (j = 0; j < s->m.nu; ++j) {
        double w = s->m.rate[j] * s->m.dt;
        u[j] = nh_clip(nh_clip(u[j], s->ulast[j] - w, s->ulast[j] + w), s->m.lbu[j], s->m.ubu[j]);
        s->ulast[j] = u[j];
    }
    return st;
}

/* the input applied last (u[nu], clipped to the box; NULL: zero), for the next solve's rate
 * limit: e.g. the drive's actual input when the controller starts or takes over */
static void nh_set_last_input(nh_solver *s, const double *u)
{
    int j;
    for (j = 0; j < s->m.nu; ++j)
        s->ulast[j] = nh_clip(u != NULL && isfinite(u[j]) ? u[j] : 0.0, s->m.lbu[j], s->m.ubu[j]);
}

static int nh_solve_unlimited(nh_solver *s, const double *x, double *u, nh_result *res)
#else
static int nh_solve(nh_solver *s, const double *x, double *u, nh_result *res)
#endif
{
    int i, st, status, nx = s->m.nx, nu = s->m.nu, iters, had_prev, keep_scale = 0, zplan, still;
    int cont, phase, age, expired, pending, resumed = NH_TASK_NONE, start, forced_still = 0;
    double ja = INFINITY;         /* the anytime rule's cost of A (INFINITY: leaves the rows) */

    double obj = 0.0, value, l0, rho, jstill, *zero = s->tmp2;
    nh_result dummy;
    if (res == NULL) { memset(&dummy, 0, sizeof dummy); res = &dummy; }
    s->t_start = nh_now();
    res->at_rest = 0;
    res->fallback = 0;
    res->anytime = 0;
    res->kkt = NAN;
    res->iterations = 0;
    for (i = 0; i < nx; ++i)
        if (x == NULL || !(fabs(x[i]) <= NH_MAX_ABS_STATE)
            || !(fabs(x[i] - s->d[i]) <= NH_MAX_ABS_STATE)) {   /* NaN fails both */
            nh_zero_result(s, u, res, NH_INVALID_INPUT);
            return res->status;
        }
    if (!nh_in_domain(s, x)) {                /* G(x) singular: no prediction possible */
        nh_zero_result(s, u, res, NH_INVALID_INPUT);
        return res->status;
    }
    if ((st = nh_row_status(s, x, 0)) != 0) {
        nh_zero_result(s, u, res, st);
        return res->status;
    }
#if NH_OBS
    nh_route_follow(s, x);                    /* a route's target as this solve's d */
#endif
    for (i = 0; i < nx; ++i) s->xi0[i] = x[i] - s->d[i];   /* the NLP works in xi = x - d */
#if NH_OBS
    if (nh_obs_hit_at(s, s->xi0, 0.0)) {      /* the footprint overlaps an obstacle */
        nh_zero_result(s, u, res, NH_STATE_OUT_OF_BOUNDS);
        return res->status;
    }
#endif
    if (s->tol != NULL && !NH_ON_ROUTE(s) && nh_rest(s)) {   /* no rest at a route's pose */
        res->at_rest = 1;
        nh_zero_result(s, u, res, NH_OK);
        return res->status;
    }
    rho = nh_choose_rho(s);
    if (!(rho > 0.0)) {
        s->p[nx] = s->rho;
        nh_zero_result(s, u, res, rho == 0.0 ? NH_OK : NH_INVALID_INPUT);
        return res->status;
    }
#if NH_TOL_MODE == 1
    if (s->tol != NULL) {       /* z(x_0) is in s->x0 (rho = 1): keep it across nh_tol_rho */
        double rt;
        memcpy(s->tmp, s->x0, (size_t)nx * sizeof(double));
        rt = nh_tol_rho(s);
        memcpy(s->x0, s->tmp, (size_t)nx * sizeof(double));
        if (rho < rt) rho = rt;
    }
#endif
    s->rho = s->p[nx] = rho;
    for (i = 0; i < nx; ++i) s->x0[i] /= nh_powi(rho, s->m.r_deg[i]);  /* z -> z_hat(x_0) */
#if NH_ESCAPE_STEPS > 0
    if (s->escape == 1) nh_escape_end(s);     /* NH_ESCAPE_STEPS solves had the weights */
    else if (s->escape > 1) --s->escape;
#endif
    memset(zero, 0, (size_t)nu * sizeof(double));
    l0 = nh_stage_cost(s, s->x0, zero) * s->m.H;   /* cost of standing still (1 if tailored) */
    s->scale = l0 > NH_TINY_SCALE ? l0 : NH_TINY_SCALE;
    nh_scale_bounds(s);
    if (!nhb_prepare(s)) {
        nh_zero_result(s, u, res, NH_SOLVER_FAILURE);
        return res->status;
    }

    had_prev = s->have_prev;
    cont = had_prev ? s->task : NH_TASK_NONE;   /* what the last step left unfinished */
    age = cont != NH_TASK_NONE ? s->u_steps : 0;
    expired = cont != NH_TASK_NONE
           && age >= (cont == NH_TASK_MAIN ? NH_CONT_STEPS : NH_CONT_COLD_STEPS);
    pending = NH_STILL_CUT && cont >= NH_TASK_STILL;   /* a cut step's stand-still retry */
    s->task = NH_TASK_NONE;
    s->left = s->opt.max_iter;
    s->runs = 0;
    s->cut = 0;
    iters = 0;
#if NH_OBS
    if (!had_prev) nh_obs_lines(s, NULL);   /* the lines first: the cold guess keeps them */
#endif
    if (had_prev) {
        nh_shift_guess(s, !s->unshifted);
        nh_copy_iterate(s, s->gw, s->gmg, s->gml, s->gmu, 0);
    } else {
        nh_cold_guess(s, 0, l0 / s->m.H, 0);
        nh_copy_iterate(s, s->gw, s->gmg, s->gml, s->gmu, 1);
    }
#if NH_OBS
    if (had_prev) nh_obs_lines(s, s->w);   /* this step's lines, from the plan before */
#endif
    /* The first solve and its recoveries: a warm solve that failed is solved again cold
     * (NH_WARM_FAIL_COLD: without it a failure at a path row's bound repeats, the anytime
     * rule keeps the shifted plan, from which the solver fails again at 0 iterations, and the
     * loop creeps along the fallback plans and stalls with the trailer at the hitch limit;
     * issue 21, bench/roa/README.md), with path rows then from the guess shrunk into them,
     * then once more to the relaxed tolerance (nh_run_phase).  gw keeps the shifted plan
     * for the anytime rule.  A sub-solve the budget cuts is continued by the next step; one
     * continued for NH_CONT_STEPS (recoveries NH_CONT_COLD_STEPS) steps without converging
     * counts as failed, and the chain goes on (after the last recovery: the main solve
     * afresh from the shifted plan).  With NH_STILL_CUT, a stand-still retry that a cut
     * step started goes on before any main solve (below): its guesses would otherwise get no
     * budget left.  (Without it, a retry the budget cut goes on after the main solve, as
     * before: run first, it parked one of tests/test_roa.py's twenty one-trailer starts
     * fewer at max_iter 500.) */
    if (pending) {
        status = NH_MAX_ITER;                   /* the shifted plan in w, not a solve */
        value = INFINITY;
    } else {
        if (cont >= NH_TASK_MAIN && cont <= NH_TASK_RELAX) {
            phase = expired ? nh_next_phase(s, cont) : cont;
            if (phase == NH_TASK_NONE) phase = NH_TASK_MAIN;
            start = phase != cont ? (phase == NH_TASK_MAIN ? 1 : 0)
                  : s->u_fresh ? (phase == NH_TASK_MAIN ? 1 : 0) : 2;
            if (phase == cont) resumed = cont;
        } else {
            phase = had_prev ? NH_TASK_MAIN : NH_TASK_COLD;
            start = 1;
        }
        status = nh_run_phase(s, phase, start, l0 / s->m.H, &obj, &iters);
        value = obj;
        while (status == NH_SOLVER_FAILURE && !s->cut && !s->opt.zero_initial_guess) {
            phase = nh_next_phase(s, phase);
            if (phase == NH_TASK_NONE) break;
            status = nh_run_phase(s, phase, 0, l0 / s->m.H, &obj, &iters);
            value = obj;
            resumed = NH_TASK_NONE;
        }
        if (s->cut && status > NH_ACCEPTABLE) nh_keep_unfinished(s, phase);
    }

    /* u = 0 is a KKT point of the tailored OCP away from the setpoint: retry once from
     * a perturbed non-zero start and keep the better of the two (not after a timeout:
     * the deadline has passed).  The same for a converged plan that is not exactly zero
     * but worth no more than standing still (value >= (1 - NH_STILL_REL) l0/scale): a warm
     * start can settle there, far from the setpoint, while a cold start parks (two
     * trailers from folded trailer angles, bench/warm_steps/README.md); once such a retry finds
     * nothing better (Lemma 1: the quadratic cost stands still near the setpoint), the
     * next ones wait until a solve moves again. */
    jstill = nh_still_value(s, l0, NULL) / s->scale;   /* standing still, scaled */
    zplan = !pending && nh_plan_is_zero(s);
    still = pending || (status <= NH_ACCEPTABLE && value >= (1.0 - NH_STILL_REL) * jstill);
    if (!still) nh_still_afresh(s);
    if (!s->opt.zero_initial_guess && !s->cut && (zplan || (still && !s->still_retried))) {
        int v, v0 = zplan ? 1 : 0;   /* cold guess variants: 0 is the first solve's */
        int found, resume = 0;       /* found: a guess found a plan better than standing still */
        if (still && cont >= NH_TASK_STILL && cont - NH_TASK_STILL >= v0) {
            v0 = cont - NH_TASK_STILL;   /* the guess the budget cut: go on with it */
            resume = !s->u_fresh;
            if (expired) {               /* ... unless it counts as failed: the next one */
                ++v0;
                resume = 0;
            } else resumed = cont;
        }
        for (v = v0; v < NH_STILL_GUESSES && !s->cut; ++v) {
            int st1 = status;
            double v1 = value;
            nh_copy_iterate(s, s->bw, s->bmg, s->bml, s->bmu, 1);
            if (resume && v == v0) nh_resume(s);
            else nh_cold_guess(s, v, l0 / s->m.H, 0);
            status = nh_run(s, resume && v == v0, &obj, &iters);
            value = obj;
            if (s->cut && status > NH_ACCEPTABLE) nh_keep_unfinished(s, NH_TASK_STILL + v);
            if (!(status <= NH_ACCEPTABLE && (st1 > NH_ACCEPTABLE || value < v1))) {
                nh_copy_iterate(s, s->bw, s->bmg, s->bml, s->bmu, 0);
                status = st1;
                value = v1;
            }
            if (value < (1.0 - NH_STILL_REL) * jstill) break;
        }
        /* A guess the budget cut with nothing better found goes on in the next solve that
         * stands still.  (Before the per-step budget, a retry the deadline cut went on from
         * the guess after it; before that, a cut retry counted as one that found nothing, and
         * the escape needed an uncut one: at the shipped 0.25 s the vehicle then stood still
         * for good, bench/roa/acceptance.md.) */
        found = value < (1.0 - NH_STILL_REL) * jstill;
        if (found && s->task >= NH_TASK_STILL) s->task = NH_TASK_NONE;
        s->still_retried = still && !found && s->task < NH_TASK_STILL;
#if NH_ESCAPE_STEPS > 0
        /* every guess tried (over one solve or, cut by the budget, several): escape */
        if (s->still_retried && s->escape == 0 && s->m.degree > 2.0
            && (status <= NH_ACCEPTABLE || pending))
            nh_escape_begin(s);     /* from the next solve on (this one stands still) */
#endif
    }

    if (s->task != NH_TASK_NONE) s->u_steps = s->task == resumed ? age + 1 : 1;
    res->iterations = iters;
    res->kkt = s->kkt;
    if (status <= NH_ACCEPTABLE) {
        nh_copy_iterate(s, s->pw, s->pmg, s->pml, s->pmu, 1);
        nh_fill_result(s, s->w, u, res);
        s->plan_valid = 1;
    } else {
        /* Anytime rule (<name>.h): A = the unconverged iterate's inputs, clipped to the box
         * and rolled out through F from x_0; B = the shifted previous plan rolled out the same
         * way, or standing still without one.  The cheaper one is applied (A: anytime, B:
         * fallback) and is the next step's warm start and previous plan -- except that
         * without a previous plan A (if finite and within the state bounds) is the warm start
         * even when standing still was cheaper: a solve cut by the deadline or the iteration
         * cap is never thrown away, and the applied cost never exceeds the shifted plan's.
         * A plan counts only if its rollout keeps the path rows (nh_rollout: INFINITY).  If
         * neither does, the vehicle stands still (u = 0), and B, unshifted from here on, stays
         * the warm start: for x' = G(x) u standing still keeps the measured state,
         * which is within the rows (else status 8), while B is a plan already known to leave
         * them (applying it anyway broke the hitch limit by up to 0.42 rad in cut yard loops,
         * bench/firmware/README.md).  A recovery spread over steps is applied by the same
         * rule (standing still meanwhile instead parked fewer yard starts: two trailers at
         * budget 10, 31 of 40 against 38). */
        int k, finite = 1, use_a;
        double jb;
        had_prev = had_prev && s->plan_valid;
        for (i = 0; i < s->n; ++i) finite = finite && isfinite(s->w[i]);
        if (finite) ja = nh_rollout(s, s->w, s->bw);
        jb = had_prev ? nh_rollout(s, s->gw, s->gw) : jstill;
        use_a = ja < jb;
        if (ja < INFINITY && (use_a || !had_prev)) {    /* A becomes the warm start */
            memcpy(s->w, s->bw, (size_t)s->n * sizeof(double));
            nh_copy_iterate(s, s->pw, s->pmg, s->pml, s->pmu, 1);
            s->plan_valid = 1;
        }
        if (use_a) {
            res->anytime = 1;
            nh_fill_result(s, s->w, u, res);
            value = ja;
        } else if (had_prev && jb < INFINITY) {
            res->fallback = 1;
            nh_shift_stored(s);         /* B stays the warm start, in its scale rho_prev */
            keep_scale = 1;
            /* in the previous scale: the applied input is bit for bit the stored plan's */
            s->p[nx] = s->rho_prev;
            nh_fill_result_at(s, s->sw, u, res, s->rho_prev);
            s->p[nx] = s->rho;
            value = jb;
        } else {
            double *pu = res->plan_u;
            res->fallback = 1;
            if (had_prev) {             /* neither keeps the rows: B, shifted to this state,
                                         * is the stored plan, as after a fallback, and the
                                         * next step starts from it unshifted */
                forced_still = 1;
                nh_shift_stored(s);
                keep_scale = 1;
            }
            if (!had_prev && ja == INFINITY) {   /* no usable iterate: start the next solve cold */
                nh_cold_guess(s, 0, l0 / s->m.H, 0);
                nh_copy_iterate(s, s->pw, s->pmg, s->pml, s->pmu, 1);
                s->plan_valid = 0;
            }
            for (i = 0; i < nu; ++i) u[i] = nh_clip(0.0, s->m.lbu[i], s->m.ubu[i]);
            res->plan_u = NULL;  /* report the stand-still plan */
            nh_fill_result(s, s->w, s->tmp, res);
            res->plan_u = pu;
            if (pu) memset(pu, 0, (size_t)(s->m.H * nu) * sizeof(double));
            if (res->plan_x)
                for (k = 1; k <= s->m.H; ++k) memcpy(res->plan_x + k * nx, x, (size_t)nx * sizeof(double));
#if NH_DRIFT
            if (res->plan_x) {    /* u = 0 rolled out: the state coasts (nh_still_value) */
                double *xk = s->bw;
                nh_still_value(s, l0, xk);
                for (k = 1; k <= s->m.H; ++k) {
                    nh_call(s, &s->m.chart_inv, xk + (k - 1) * nx, s->p, NULL, NULL, res->plan_x + k * nx, NULL);
                    for (i = 0; i < nx; ++i) res->plan_x[k * nx + i] += s->d[i];
                }
            }
#endif
            value = jstill;
        }
    }
    /* NH_CONT_APPLIED: the continued main solve goes on only from a plan consistent with
     * what was applied: A (its own inputs; shifted, it starts at the coming state) or
     * standing still (unshifted).  After B was applied, its iterate starts one interval off
     * the coming state; the next step's main solve starts warm from the shifted B again
     * (u_fresh), still counted as the continued task for NH_CONT_STEPS.  Only where the
     * backend keeps its solver state (riccati).  2: only if A also left the rows.  Measured
     * (bench/firmware/README.md, "Resuming a cut solve"): two trailers at budget 4, 200 yard
     * starts, 175 park with 1 against 170 on main (2: 104 of 120 against 106) */
    if (NH_CONT_APPLIED && s->task == NH_TASK_MAIN && s->u_kept && !s->u_fresh && res->fallback
        && !forced_still && (NH_CONT_APPLIED == 1 || ja == INFINITY))
        s->u_fresh = 1;
    /* NH_STILL_CUT: a cut step whose applied plan is worth no more than standing still is a
     * stand-still too (a small budget cuts every step in the yard, so the converged-only test
     * above never judges them): the stand-still retry starts with the next step, before the
     * main solve.  Off by default: in the yard it parked fewer starts (two trailers at budget
     * 4, 30 of 40 against 34; bench/firmware/README.md, "The budget against the yard"). */
    if (NH_STILL_CUT && s->cut && status > NH_ACCEPTABLE && !forced_still && !pending
        && !s->still_retried && !s->opt.zero_initial_guess && s->task <= NH_TASK_MAIN
        && value >= (1.0 - NH_STILL_REL) * jstill) {
        s->task = NH_TASK_STILL;
        s->u_fresh = 1;
        s->u_steps = 1;
    }
    s->have_prev = 1;
    s->unshifted = forced_still;  /* u = 0 applied: the stored plans start at the coming state */
#if NH_OBS
    {   /* the applied input's interval, at the evaluated times, off every obstacle (not
         * only the nearest the rows kept off): else stand still (driftless: the vehicle
         * stays where it is), and the plan stays the warm start of the next solve, unshifted */
        double *uh = s->aux;
        for (i = 0; i < nu; ++i) uh[i] = u[i] / nh_powi(s->rho, s->m.s_deg[i]);
        if (nh_obs_hit(s, s->x0, uh, 0, s->m.ntimes, 0.0)) {
            for (i = 0; i < nu; ++i) u[i] = nh_clip(0.0, s->m.lbu[i], s->m.ubu[i]);
            res->fallback = 1;
            s->unshifted = 1;
        }
    }
#endif
    if (!keep_scale) {
        s->scale_prev = s->scale;
        s->rho_prev = s->rho;
    }
    res->status = status;
    res->value = value * s->scale * pow(s->rho, s->m.degree);   /* unscaled sum_k l dt */
    res->solve_ms = 1e3 * (nh_now() - s->t_start);
#if NH_OBS
    /* steps in a row that stood still on a failed solve while following a route */
    s->rfails = (s->rlen > 0 || s->rwant) && res->fallback && status > NH_ACCEPTABLE ? s->rfails + 1 : 0;
#endif
    return status;
}

static void nh_reset(nh_solver *s)
{
    s->have_prev = 0; s->plan_valid = 0; s->unshifted = 0; s->task = NH_TASK_NONE; s->u_steps = 0;
    nh_still_afresh(s);
    nh_escape_end(s);
}

/* The first-solve budget: a cold solve from x0 with max_time = budget_s (and a generous
 * iteration cap) before the control loop starts.  Its plan (or, if the budget runs out,
 * the anytime rule's) becomes the warm start of the first solve from x0, unshifted: the
 * first period then starts warm.  Returns the status of that solve. */
static int nh_prepare(nh_solver *s, const double *x0, double budget_s, nh_result *res)
{
    nh_options saved = s->opt;
    int st;
    nh_reset(s);
#if NH_OBS
    {   /* the route first (nh_route.c), with up to NH_ROUTE_SHARE of the budget */
        double t0 = nh_now(), total = budget_s;
        s->rwant = nh_route_ok(s);
        nh_route_plan(s, x0, t0 + NH_ROUTE_SHARE * total);
        budget_s = total - (nh_now() - t0);
        if (budget_s < (1.0 - NH_ROUTE_SHARE) * total) budget_s = (1.0 - NH_ROUTE_SHARE) * total;
    }
#endif
    s->opt.max_time = budget_s;
    if (s->opt.max_iter < 3000) s->opt.max_iter = 3000;
    nhb_set_options(s);
#if NH_RATE
    {   /* its input is dropped: the one applied last stays u_last */
        memcpy(s->ukeep, s->ulast, (size_t)s->m.nu * sizeof(double));
        st = nh_solve(s, x0, s->uprep, res);
        memcpy(s->ulast, s->ukeep, (size_t)s->m.nu * sizeof(double));
    }
#else
    st = nh_solve(s, x0, s->uprep, res);
#endif
    s->opt = saved;
    nhb_set_options(s);
    if (st != NH_INVALID_INPUT && st != NH_STATE_OUT_OF_BOUNDS) s->unshifted = 1;
    return st;
}

/* new cost weights q[nx], r[nu] of eq:MPC_cost for the next solves (warm start kept: the
 * plan stays feasible, only its optimality changes); 0 if one is not finite or not > 0
 * (nothing changed then) */
static int nh_set_weights(nh_solver *s, const double *q, const double *r)
{
    int i, nx = s->m.nx, nu = s->m.nu;
    if (q == NULL || r == NULL) return 0;
    for (i = 0; i < nx; ++i)
        if (!(isfinite(q[i]) && q[i] > 0.0)) return 0;
    for (i = 0; i < nu; ++i)
        if (!(isfinite(r[i]) && r[i] > 0.0)) return 0;
    s->escape = 0;              /* the user's weights replace the escape's too */
    memcpy(s->weights, q, (size_t)nx * sizeof(double));
    memcpy(s->weights + nx, r, (size_t)nu * sizeof(double));
    nh_still_afresh(s);         /* new weights */
    return 1;
}

/* new options for the next solves (the warm start is kept) */
static void nh_set_options(nh_solver *s, const nh_options *opt)
{
    s->opt = *opt;
    nhb_set_options(s);
}

/* RK4 with 'substeps' steps of dt/substeps on x' = G(x) u (plant of the demo) */
static void nh_rk4(const nh_function *xdot, const double *x, const double *u, double dt,
                   int substeps, double *xn, int nx, const double **arg, double **res, int *iw,
                   double *cw, double *k4buf)
{
    double *k1 = k4buf, *k2 = k4buf + nx, *k3 = k4buf + 2 * nx, *k4 = k4buf + 3 * nx;
    double *xt = k4buf + 4 * nx, h = dt / (double)substeps;
    int s, i;
    memcpy(xn, x, (size_t)nx * sizeof(double));
    arg[1] = u;
    arg[0] = xt;
    for (s = 0; s < substeps; ++s) {
        memcpy(xt, xn, (size_t)nx * sizeof(double));
        res[0] = k1; xdot->eval(arg, res, iw, cw, 0);
        for (i = 0; i < nx; ++i) xt[i] = xn[i] + 0.5 * h * k1[i];
        res[0] = k2; xdot->eval(arg, res, iw, cw, 0);
        for (i = 0; i < nx; ++i) xt[i] = xn[i] + 0.5 * h * k2[i];
        res[0] = k3; xdot->eval(arg, res, iw, cw, 0);
        for (i = 0; i < nx; ++i) xt[i] = xn[i] + h * k3[i];
        res[0] = k4; xdot->eval(arg, res, iw, cw, 0);
        for (i = 0; i < nx; ++i) xn[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
}

#if NH_OBS
#include "nh_route.c"       /* the route around the obstacles (issue 34, item 4) */
#endif
