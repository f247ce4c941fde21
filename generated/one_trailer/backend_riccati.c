/* backend_riccati.c -- the Riccati interior-point adapter of the nhmpc runtime (#included by
 * nhmpc_runtime.c when NH_BACKEND_RICCATI is 1).  Binds the CasADi stage functions to the
 * callbacks of nh_riccati.c (plain C99, libm only) and maps the core's per-stage iterate
 * (w = [u_k, x_{k+1}], mg, ml, mu) onto the solver's (x, u, lam, zl, zu, y); the path
 * slacks and their duals stay in the solver's workspace between solves.  The workspace is
 * part of the handle's block (nh_create / nh_create_in); a solve allocates nothing. */
#include "nh_riccati.c"

/* cold solves: monotone barrier (nhr_options.mu_strategy 1).  Mehrotra's oracle (0) needs
 * fewer iterations but lands the one-trailer cold solve in a worse local optimum (value
 * 6.08e-4 vs 6.06e-4) whose closed loop stalls at x = 0.86 m; monotone and LOQO (2) find the
 * better one, monotone with fewer iterations (bench/findings.md) */
#ifndef NHB_MU_STRATEGY
#define NHB_MU_STRATEGY 1
#endif

/* trial points by a closed-loop rollout through the dynamics (nhr_options.rollout): 2 every
 * solve, 1 warm solves only, 0 never (the linear multiple-shooting step of Ipopt).
 * Measured (bench/findings.md, "Rollout line search"): the warm steps at manoeuvre switches
 * stop needing 30-190 iterations, cold solves take 39-43 instead of 97-117 */
#ifndef NHB_ROLLOUT
#define NHB_ROLLOUT 2
#endif

typedef struct {
    nhr_solver *ws;
    void *mem;
} nhb_riccati;

/* CasADi CCS (nrow, ncol, colind[ncol+1], row[nnz]) -> dense column-major; lower -> full */
static void nhb_densify(const int *sp, const double *v, double *out, int sym_lower, int add)
{
    int nr = sp[0], ncol = sp[1], c, p;
    if (!add) memset(out, 0, (size_t)(nr * ncol) * sizeof(double));
    for (c = 0; c < ncol; ++c)
        for (p = sp[2 + c]; p < sp[3 + c]; ++p) {
            int r = sp[3 + ncol + p];
            out[r + nr * c] += v[p];
            if (sym_lower && r != c) out[c + nr * r] += v[p];
        }
}

static int nhb_dyn(void *user, int k, const double *x, const double *u, double *xn,
                   double *Fx, double *Fu)
{
    nh_solver *s = (nh_solver *)user;
    double *vx = s->tmp, *vu = s->tmp + nh_nnz(s->m.F_jac.sparsity_out(0));
    (void)k;
    if (xn != NULL && nh_call(s, &s->m.F, x, u, s->p, NULL, xn, NULL)) return 1;
    if (Fx != NULL || Fu != NULL) {
        if (nh_call(s, &s->m.F_jac, x, u, s->p, NULL, vx, vu)) return 1;
        if (Fx) nhb_densify(s->m.F_jac.sparsity_out(0), vx, Fx, 0, 0);
        if (Fu) nhb_densify(s->m.F_jac.sparsity_out(1), vu, Fu, 0, 0);
    }
    return 0;
}

static int nhb_cost(void *user, int k, const double *x, const double *u, double *l, double *g)
{
    nh_solver *s = (nh_solver *)user;
    int i;
    (void)k;
    if (nh_call(s, &s->m.l, x, u, s->p, NULL, l, NULL)) return 1;
    *l /= s->scale;
    if (g) {
        if (nh_call(s, &s->m.l_grad, x, u, s->p, NULL, g, NULL)) return 1;
        for (i = 0; i < s->m.nx + s->m.nu; ++i) g[i] /= s->scale;
    }
    return 0;
}

static int nhb_hess(void *user, int k, const double *x, const double *u, const double *lam,
                    double sigma, double *Hm)
{
    nh_solver *s = (nh_solver *)user;
    double sg = sigma / s->scale;
    (void)k;
    if (nh_call(s, &s->m.hess, x, u, lam, &sg, s->tmp, NULL)) return 1;
    nhb_densify(s->m.hess.sparsity_out(0), s->tmp, Hm, 1, 0);
    return 0;
}

/* F_jac, l_grad and stage_hess from the one function that evaluates them together
 * (<name>_stage_derivs: the sines, cosines and RK4 stages once, not three times) */
static int nhb_derivs(void *user, int k, const double *x, const double *u, const double *lam,
                      double sigma, double *Fx, double *Fu, double *g, double *Hm)
{
    nh_solver *s = (nh_solver *)user;
    const nh_function *f = &s->m.derivs;
    double sg = sigma / s->scale, *vx = s->tmp, *vu = s->tmp + nh_nnz(f->sparsity_out(0));
    int i;
    (void)k;
    s->res[2] = g; s->res[3] = s->tmp2;      /* nh_call sets the inputs and res[0..1] */
    if (nh_call(s, f, x, u, lam, &sg, vx, vu)) return 1;
    nhb_densify(f->sparsity_out(0), vx, Fx, 0, 0);
    nhb_densify(f->sparsity_out(1), vu, Fu, 0, 0);
    for (i = 0; i < s->m.nx + s->m.nu; ++i) g[i] /= s->scale;
    nhb_densify(f->sparsity_out(3), s->tmp2, Hm, 1, 0);
    return 0;
}

static int nhb_path(void *user, int k, const double *x, double *c, double *C)
{
    nh_solver *s = (nh_solver *)user;
    (void)k;
    if (nh_call(s, &s->m.path, x, s->p, NULL, NULL, c, NULL)) return 1;
    if (C) {
        if (nh_call(s, &s->m.path_jac, x, s->p, NULL, NULL, s->tmp, NULL)) return 1;
        nhb_densify(s->m.path_jac.sparsity_out(0), s->tmp, C, 0, 0);
    }
    return 0;
}

static int nhb_path_hess(void *user, int k, const double *x, const double *nuc, double *Hxx)
{
    nh_solver *s = (nh_solver *)user;
    (void)k;
    if (nh_call(s, &s->m.path_hess, x, nuc, s->p, NULL, s->tmp, NULL)) return 1;
    nhb_densify(s->m.path_hess.sparsity_out(0), s->tmp, Hxx, 1, 1);
    return 0;
}

static int nhb_should_stop(void *user)
{
    nh_solver *s = (nh_solver *)user;
    if (nh_now() - s->t_start > s->opt.max_time) {
        s->timed_out = 1;
        return 1;
    }
    return 0;
}

static nhr_dims nhb_dims(const nh_solver *s)
{
    nhr_dims d;
    d.nx = s->m.nx; d.nu = s->m.nu; d.nc = s->m.nc; d.H = s->m.H;
    return d;
}

/* the adapter's state and the solver's workspace, from the handle's block */
static size_t nhb_work_size(const nh_solver *s)
{
    nhr_dims d = nhb_dims(s);
    return sizeof(nhb_riccati) + NH_ALIGN + nhr_work_size(&d);
}

static int nhb_create(nh_solver *s, nh_arena *a)
{
    nhr_dims d = nhb_dims(s);
    size_t bytes = nhr_work_size(&d);
    nhb_riccati *b = (nhb_riccati *)nh_take(a, 1, sizeof(nhb_riccati));
    if (b == NULL || bytes == 0) return 0;
    s->be = b;
    b->mem = nh_take(a, bytes, 1);
    if (b->mem == NULL) return 0;
    b->ws = nhr_init(b->mem, bytes, &d);
    return b->ws != NULL;
}

static void nhb_destroy(nh_solver *s) { s->be = NULL; }   /* all in the handle's block */

static int nhb_prepare(nh_solver *s) { (void)s; return 1; }   /* bounds are read per solve */

static void nhb_set_options(nh_solver *s) { (void)s; }       /* read per solve */

/* core iterate -> solver iterate, solve, solver iterate -> core iterate */
static int nhb_run(nh_solver *s, int warm, double *obj)
{
    nhb_riccati *b = (nhb_riccati *)s->be;
    nhr_solver *ws = b->ws;
    nhr_problem pr;
    nhr_options o;
    nhr_info info;
    int k, i, nx = s->m.nx, nu = s->m.nu, nc = s->m.nc, H = s->m.H, nb = s->nb, st;
    double *x = nhr_x(ws), *u = nhr_u(ws), *lam = nhr_lam(ws), *zl = nhr_zl(ws), *zu = nhr_zu(ws);
    double *y = nhr_y(ws), *lbu = s->aux, *ubu = s->aux + nu;
    for (k = 0; k < H; ++k) {
        memcpy(u + k * nu, s->w + k * nb, (size_t)nu * sizeof(double));
        memcpy(x + (k + 1) * nx, s->w + k * nb + nu, (size_t)nx * sizeof(double));
        memcpy(lam + k * nx, s->mg + k * nx, (size_t)nx * sizeof(double));
        memcpy(zl + k * nu, s->ml + k * nb, (size_t)nu * sizeof(double));
        memcpy(zu + k * nu, s->mu + k * nb, (size_t)nu * sizeof(double));
        if (nc > 0) memcpy(y + k * nc, s->mg + H * nx + k * nc, (size_t)nc * sizeof(double));
    }
    /* the scaled input box of this solve, the same for every stage (aux: 2 nx >= 2 nu) */
    for (i = 0; i < nu; ++i) { lbu[i] = s->xl[i]; ubu[i] = s->xu[i]; }
    memset(&pr, 0, sizeof pr);
    pr.user = s;
    pr.dyn = nhb_dyn; pr.cost = nhb_cost; pr.hess = nhb_hess; pr.derivs = nhb_derivs;
    pr.path = nc > 0 ? nhb_path : NULL;
    pr.path_hess = nc > 0 ? nhb_path_hess : NULL;
    pr.should_stop = nhb_should_stop;
    pr.lbu = lbu; pr.ubu = ubu;
    pr.lbc = s->m.lbx; pr.ubc = s->m.ubx;
    memset(&o, 0, sizeof o);
    o.max_iter = s->opt.max_iter;
    o.tol = s->opt.tol;
    o.mu_init = warm ? 1e-6 : 0.1;     /* as the Ipopt adapter (backend_ipopt.c) */
    o.warm = warm;
    o.mu_strategy = NHB_MU_STRATEGY;
    o.rollout = NHB_ROLLOUT == 2 || (NHB_ROLLOUT == 1 && warm);
    /* the cold solve's plan starts everything: run it on to tol while the KKT error still
     * falls fast (with the rollout it reaches 1e-5 in 35-45 iterations, and stopping there
     * left the car's value 1.2e-6 relative above Ipopt's).  Warm solves stop at the first
     * iterate within acceptable_tol: on the flat costs the KKT error of a nearly optimal
     * plan bounces around 1e-5 for tens of iterations while the value changes by 1e-5
     * relative, and five in a row made 28 % of the two-trailer warm steps need > 30
     * iterations (1.5 % with one; same closed loops, bench/findings.md) */
    o.acceptable_progress = warm ? 0.0 : 0.1;
    o.acceptable_iter = warm ? 1 : 5;
    o.print_level = s->opt.print_level;
    s->timed_out = 0;
    st = nhr_solve(ws, &pr, s->x0, &o, &info);
    s->iters = info.iterations;
    s->kkt = info.kkt;          /* nh_riccati's scaled KKT error */
    *obj = info.obj;
    for (k = 0; k < H; ++k) {
        memcpy(s->w + k * nb, u + k * nu, (size_t)nu * sizeof(double));
        memcpy(s->w + k * nb + nu, x + (k + 1) * nx, (size_t)nx * sizeof(double));
        memcpy(s->mg + k * nx, lam + k * nx, (size_t)nx * sizeof(double));
        memcpy(s->ml + k * nb, zl + k * nu, (size_t)nu * sizeof(double));
        memcpy(s->mu + k * nb, zu + k * nu, (size_t)nu * sizeof(double));
        if (nc > 0) memcpy(s->mg + H * nx + k * nc, y + k * nc, (size_t)nc * sizeof(double));
    }
    if (s->timed_out || st == NHR_STOPPED) return NH_TIMEOUT;
    switch (st) {
    case NHR_OK: return NH_OK;
    case NHR_ACCEPTABLE: return NH_ACCEPTABLE;
    case NHR_MAX_ITER: return NH_MAX_ITER;
    default: return NH_SOLVER_FAILURE;
    }
}
