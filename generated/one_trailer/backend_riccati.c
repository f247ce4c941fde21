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
 * better one, monotone with fewer iterations (bench/backends/README.md) */
#ifndef NHB_MU_STRATEGY
#define NHB_MU_STRATEGY 1
#endif

/* trial points by a closed-loop rollout through the dynamics (nhr_options.rollout): 2 every
 * solve, 1 warm solves only, 0 never (the linear multiple-shooting step of Ipopt).
 * Measured (bench/warm_steps/README.md, "Rollout line search"): the warm steps at manoeuvre switches
 * stop needing 30-190 iterations, cold solves take 39-43 instead of 97-117 */
#ifndef NHB_ROLLOUT
#define NHB_ROLLOUT 2
#endif

/* a continued solve (nh_resume) goes on from the solver state kept where it stopped
 * (nhr_state_save / _load, nhr_options.resume): 1 always, 2 only when the problem is the
 * same (unshifted, same scale), 3 only the row slacks and their duals are kept (shifted),
 * the loop starts afresh, 0 never (main before it: the same bits at every budget) */
#ifndef NHB_RESUME
#define NHB_RESUME 1
#endif

/* the obstacle rows' curvature in the stage Hessian: 0 leaves it out (a Gauss-Newton model
 * of the rows n . v(x) - c, whose second derivative is the footprint's rotation times the
 * rows' multipliers), 1 the exact Lagrangian.  The solution is the same KKT point; only the
 * Newton model differs.  Measured (docs/parking.md, "What made the rows solvable";
 * bench/tpcap/README.md): with it the Hessian turned indefinite wherever rows were active,
 * the inertia correction then damped every stage's step (regularisation 0.04-0.3 against a
 * cost of 0.017), and TPCAP's warm solves stalled at 500 iterations with the barrier
 * parameter stuck; without it the same solves end in 5-10 */
#ifndef NHB_OBS_CURVATURE
#define NHB_OBS_CURVATURE 0
#endif
/* the mixed rows have curvature to add to the stage Hessian (nhb_mixed_hess): the
 * intersample rows', and the obstacle rows' only with NHB_OBS_CURVATURE; without any the
 * solver gets no mixed_hess callback (nhr_problem: NULL) */
#define NHB_MIXED_HESS (NH_INTER || (NH_OBS && NHB_OBS_CURVATURE))

/* input rate limits (NH_RATE): the solver sees the rate formulation of the OCP (below,
 * "rate limits"); the core keeps 4 nu extra multipliers per stage for it */
#define NHB_RATE_MULT 4

typedef struct {
    nhr_solver *ws;
    void *mem;
    nhr_state *kst;           /* where the kept unfinished solve stopped (nhb_keep) */
    double *kbuf;             /* its row slacks and their duals (nhr_state_doubles) */
#if NH_RATE
    /* the rate formulation's buffers (nhb_create) */
    double *x0a, *ua, *Fx, *Fu, *g, *Hm, *C, *Hc, *lbc, *ubc, *lbv, *ubv;
#endif
#if NH_MIXED
    /* the mixed rows (NH_INTER, NH_OBS): their bounds (ng) and the rate formulation's buffers */
    double *lbg, *ubg, *Gx, *Gu, *Hg, *Hga;
#endif
} nhb_riccati;

/* a CasADi pattern's values (nh_sp_colind, nh_sp_row) -> dense column-major; lower -> full */
static void nhb_densify(const int *sp, const double *v, double *out, int sym_lower, int add)
{
    int nr = sp[0], ncol = sp[1], c, p;
    if (!add) memset(out, 0, (size_t)(nr * ncol) * sizeof(double));
    for (c = 0; c < ncol; ++c)
        for (p = nh_sp_colind(sp, c); p < nh_sp_colind(sp, c + 1); ++p) {
            int r = nh_sp_row(sp, p);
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

#if NH_MIXED
/* a CasADi pattern's values -> rows r0.. of a dense column-major matrix of ld rows */
static void nhb_densify_rows(const int *sp, const double *v, double *out, int ld, int r0)
{
    int c, p;
    for (c = 0; c < sp[1]; ++c) {
        for (p = 0; p < sp[0]; ++p) out[r0 + p + ld * c] = 0.0;
        for (p = nh_sp_colind(sp, c); p < nh_sp_colind(sp, c + 1); ++p)
            out[r0 + nh_sp_row(sp, p) + ld * c] = v[p];
    }
}

/* the mixed rows g_k(x_k, u_k) of nh_riccati: the intersample rows c(x at the substeps inside
 * interval k) (ocp.py <name>_ipath), then the obstacle rows (emit/obstacles.py <name>_orows,
 * with this step's lines of stage k); G_x and G_u from their _jac functions */
static int nhb_mixed(void *user, int k, const double *x, const double *u, double *g,
                     double *Gx, double *Gu)
{
    nh_solver *s = (nh_solver *)user;
    int ng = nh_ng(s), r0 = 0;
    (void)k;
#if NH_INTER
    {
        const nh_function *f = &s->m.ipath_jac;
        double *vx = s->tmp, *vu = s->tmp + nh_nnz(f->sparsity_out(0));
        if (g != NULL && nh_call(s, &s->m.ipath, x, u, s->p, NULL, g, NULL)) return 1;
        if (Gx != NULL || Gu != NULL) {
            if (nh_call(s, f, x, u, s->p, NULL, vx, vu)) return 1;
            if (Gx) nhb_densify_rows(f->sparsity_out(0), vx, Gx, ng, 0);
            if (Gu) nhb_densify_rows(f->sparsity_out(1), vu, Gu, ng, 0);
        }
        r0 = s->m.ni;
    }
#endif
#if NH_OBS
    {
        const nh_function *f = &s->m.orows_jac;
        const double *P = nh_obs_P(s, k);
        double *vx = s->tmp, *vu = s->tmp + nh_nnz(f->sparsity_out(0));
        if (g != NULL && nh_call(s, &s->m.orows, x, u, s->p, P, g + r0, NULL)) return 1;
        if (Gx != NULL || Gu != NULL) {
            if (nh_call(s, f, x, u, s->p, P, vx, vu)) return 1;
            if (Gx) nhb_densify_rows(f->sparsity_out(0), vx, Gx, ng, r0);
            if (Gu) nhb_densify_rows(f->sparsity_out(1), vu, Gu, ng, r0);
        }
    }
#endif
    (void)r0; (void)ng;
    return 0;
}

#if NHB_MIXED_HESS
/* ADD yg^T g''(x, u) (full, [x; u]) to the stage Hessian */
static int nhb_mixed_hess(void *user, int k, const double *x, const double *u, const double *yg,
                          double *Hm)
{
    nh_solver *s = (nh_solver *)user;
    (void)k;
#if NH_INTER
    if (nh_call(s, &s->m.ipath_hess, x, u, yg, s->p, s->tmp, NULL)) return 1;
    nhb_densify(s->m.ipath_hess.sparsity_out(0), s->tmp, Hm, 1, 1);
    yg += s->m.ni;
#endif
#if NH_OBS && NHB_OBS_CURVATURE
    /* <name>_orows_hess(zh, uh, nuo, P, p): nh_call passes p as the fifth argument */
    if (nh_call(s, &s->m.orows_hess, x, u, yg, nh_obs_P(s, k),
                s->tmp, NULL)) return 1;
    nhb_densify(s->m.orows_hess.sparsity_out(0), s->tmp, Hm, 1, 1);
#endif
    return 0;
}
#endif

/* the rows' bounds: the nc path rows' bounds at every substep, then n . v - c - clearance >= 0 */
static void nhb_mixed_bounds(nh_solver *s, nhr_problem *pr)
{
    nhb_riccati *b = (nhb_riccati *)s->be;
    int i, r0 = 0;
#if NH_INTER
    for (i = 0; i < s->m.ni; ++i) {
        b->lbg[i] = s->m.lbx[i % s->m.nc];
        b->ubg[i] = s->m.ubx[i % s->m.nc];
    }
    r0 = s->m.ni;
#endif
#if NH_OBS
    for (i = r0; i < r0 + s->m.no; ++i) { b->lbg[i] = 0.0; b->ubg[i] = NH_INF; }
#endif
    (void)i; (void)r0;
    pr->lbg = b->lbg; pr->ubg = b->ubg;
}
#endif

static int nhb_should_stop(void *user)
{
    nh_solver *s = (nh_solver *)user;
    if (nh_now() - s->t_start > s->opt.max_time) {
        s->timed_out = 1;
        return 1;
    }
    return 0;
}

#if NH_RATE
/* ---------------------------------------------------------------------- rate limits
 * The rate formulation (as acados/HPIPM users write rate constraints for a stage-wise
 * solver): the state carries the previous input and the solver's input is its increment,
 *   x~_k = [x_k; u_{k-1}],  v_k = u_k - u_{k-1},  x~_{k+1} = [F(x_k, u_{k-1} + v_k); u_{k-1} + v_k]
 *   x~_0 = [x_0; u_hat_{-1}],  -rl <= v_k <= rl (the solver's input box, the same every stage),
 *   lbu <= u_k <= ubu as nu extra path rows on x~_{k+1} (after the nc rows of c(x)).
 * nh_riccati.c is unchanged: these callbacks wrap the stage functions' (u = u_prev + v:
 * d/dx~ = [d/dx, d/du], d/dv = d/du; the Hessian is T^T H T for [x; u] = T [x; u_prev; v]).
 * The core's iterate stays [u_k, x_{k+1}]: u_k = u_{k-1} + v_k.  The extra multipliers (of
 * the u_prev rows of the dynamics, the box rows, and the box rows' bound duals; the rate
 * duals are the core's input duals) live in the core's mg after the path rows, nq = 4 nu
 * per stage, so that they are shifted with the plan. */
static int nhb_rdyn(void *user, int k, const double *xa, const double *v, double *xn,
                    double *Fxa, double *Fva)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int nx = s->m.nx, nu = s->m.nu, na = nx + nu, i, j, jac = Fxa != NULL || Fva != NULL;
    for (j = 0; j < nu; ++j) b->ua[j] = xa[nx + j] + v[j];
    if (nhb_dyn(user, k, xa, b->ua, xn, jac ? b->Fx : NULL, jac ? b->Fu : NULL)) return 1;
    if (xn) for (j = 0; j < nu; ++j) xn[nx + j] = b->ua[j];
    if (Fxa) {
        memset(Fxa, 0, (size_t)(na * na) * sizeof(double));
        for (j = 0; j < nx; ++j)
            for (i = 0; i < nx; ++i) Fxa[i + na * j] = b->Fx[i + nx * j];
        for (j = 0; j < nu; ++j) {
            for (i = 0; i < nx; ++i) Fxa[i + na * (nx + j)] = b->Fu[i + nx * j];
            Fxa[nx + j + na * (nx + j)] = 1.0;
        }
    }
    if (Fva) {
        memset(Fva, 0, (size_t)(na * nu) * sizeof(double));
        for (j = 0; j < nu; ++j) {
            for (i = 0; i < nx; ++i) Fva[i + na * j] = b->Fu[i + nx * j];
            Fva[nx + j + na * j] = 1.0;
        }
    }
    return 0;
}

/* [l_x; l_u] -> [l_x; l_u; l_u] (d/dx, d/du_prev, d/dv) */
static void nhb_rgrad(const nh_solver *s, const double *g, double *ga)
{
    int nx = s->m.nx, nu = s->m.nu, j;
    for (j = 0; j < nx + nu; ++j) ga[j] = g[j];
    for (j = 0; j < nu; ++j) ga[nx + nu + j] = g[nx + j];
}

/* the Hessian in [x; u] (n = nx + nu) -> T^T H T in [x; u_prev; v] */
static void nhb_rhess_expand(const nh_solver *s, const double *Hm, double *Ha)
{
    int nx = s->m.nx, nu = s->m.nu, n = nx + nu, nt = n + nu, i, j;
    for (j = 0; j < nt; ++j)
        for (i = 0; i < nt; ++i)
            Ha[i + nt * j] = Hm[(i < n ? i : i - nu) + n * (j < n ? j : j - nu)];
    (void)nx;
}

static int nhb_rcost(void *user, int k, const double *xa, const double *v, double *l, double *g)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int j, nx = s->m.nx;
    for (j = 0; j < s->m.nu; ++j) b->ua[j] = xa[nx + j] + v[j];
    if (nhb_cost(user, k, xa, b->ua, l, g ? b->g : NULL)) return 1;
    if (g) nhb_rgrad(s, b->g, g);
    return 0;
}

static int nhb_rhess(void *user, int k, const double *xa, const double *v, const double *lam,
                     double sigma, double *Hm)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int j, nx = s->m.nx;
    for (j = 0; j < s->m.nu; ++j) b->ua[j] = xa[nx + j] + v[j];
    if (nhb_hess(user, k, xa, b->ua, lam, sigma, b->Hm)) return 1;   /* lam's first nx */
    nhb_rhess_expand(s, b->Hm, Hm);
    return 0;
}

static int nhb_rderivs(void *user, int k, const double *xa, const double *v, const double *lam,
                       double sigma, double *Fxa, double *Fva, double *g, double *Hm)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int i, j, nx = s->m.nx, nu = s->m.nu, na = nx + nu;
    for (j = 0; j < nu; ++j) b->ua[j] = xa[nx + j] + v[j];
    if (nhb_derivs(user, k, xa, b->ua, lam, sigma, b->Fx, b->Fu, b->g, b->Hm)) return 1;
    memset(Fxa, 0, (size_t)(na * na) * sizeof(double));
    memset(Fva, 0, (size_t)(na * nu) * sizeof(double));
    for (j = 0; j < nx; ++j)
        for (i = 0; i < nx; ++i) Fxa[i + na * j] = b->Fx[i + nx * j];
    for (j = 0; j < nu; ++j) {
        for (i = 0; i < nx; ++i) Fxa[i + na * (nx + j)] = Fva[i + na * j] = b->Fu[i + nx * j];
        Fxa[nx + j + na * (nx + j)] = Fva[nx + j + na * j] = 1.0;
    }
    nhb_rgrad(s, b->g, g);
    nhb_rhess_expand(s, b->Hm, Hm);
    return 0;
}

/* [c(x); u_prev] and its Jacobian [[C, 0], [0, I]] */
static int nhb_rpath(void *user, int k, const double *xa, double *c, double *Ca)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int i, j, nx = s->m.nx, nu = s->m.nu, nc = s->m.nc, na = nx + nu, ncp = nc + nu;
    if (nc > 0 && nhb_path(user, k, xa, c, Ca ? b->C : NULL)) return 1;
    for (j = 0; j < nu; ++j) c[nc + j] = xa[nx + j];
    if (Ca) {
        memset(Ca, 0, (size_t)(ncp * na) * sizeof(double));
        for (j = 0; j < nx; ++j)
            for (i = 0; i < nc; ++i) Ca[i + ncp * j] = b->C[i + nc * j];
        for (j = 0; j < nu; ++j) Ca[nc + j + ncp * (nx + j)] = 1.0;
    }
    return 0;
}

#if NH_MIXED
/* the mixed rows in the rate formulation: g(x, u_prev + v), d/dx~ = [G_x, G_u],
 * d/dv = G_u */
static int nhb_rmixed(void *user, int k, const double *xa, const double *v, double *g,
                      double *Gxa, double *Gva)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int i, j, nx = s->m.nx, nu = s->m.nu, ni = nh_ng(s), jac = Gxa != NULL || Gva != NULL;
    for (j = 0; j < nu; ++j) b->ua[j] = xa[nx + j] + v[j];
    if (nhb_mixed(user, k, xa, b->ua, g, jac ? b->Gx : NULL, jac ? b->Gu : NULL)) return 1;
    if (Gxa) {
        for (j = 0; j < nx; ++j)
            for (i = 0; i < ni; ++i) Gxa[i + ni * j] = b->Gx[i + ni * j];
        for (j = 0; j < nu; ++j)
            for (i = 0; i < ni; ++i) Gxa[i + ni * (nx + j)] = b->Gu[i + ni * j];
    }
    if (Gva) memcpy(Gva, b->Gu, (size_t)(ni * nu) * sizeof(double));
    return 0;
}

#if NHB_MIXED_HESS
/* T^T (yg^T g'') T added to the stage Hessian in [x; u_prev; v] */
static int nhb_rmixed_hess(void *user, int k, const double *xa, const double *v,
                           const double *yg, double *Hm)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int i, j, nx = s->m.nx, nu = s->m.nu, n = nx + nu, nt = n + nu;
    for (j = 0; j < nu; ++j) b->ua[j] = xa[nx + j] + v[j];
    memset(b->Hg, 0, (size_t)(n * n) * sizeof(double));
    if (nhb_mixed_hess(user, k, xa, b->ua, yg, b->Hg)) return 1;
    nhb_rhess_expand(s, b->Hg, b->Hga);
    for (j = 0; j < nt * nt; ++j) Hm[j] += b->Hga[j];
    (void)i;
    return 0;
}
#endif
#endif

/* the input rows are linear: only c(x)'s curvature, into the x block */
static int nhb_rpath_hess(void *user, int k, const double *xa, const double *nuc, double *Hxx)
{
    nh_solver *s = (nh_solver *)user;
    nhb_riccati *b = (nhb_riccati *)s->be;
    int i, j, nx = s->m.nx, na = nx + s->m.nu;
    memset(b->Hc, 0, (size_t)(nx * nx) * sizeof(double));
    if (nhb_path_hess(user, k, xa, nuc, b->Hc)) return 1;
    for (j = 0; j < nx; ++j)
        for (i = 0; i < nx; ++i) Hxx[i + na * j] += b->Hc[i + nx * j];
    return 0;
}
#endif

#if NH_MIXED
/* the mixed rows' multipliers: the core's mg (after all other rows, nh_ioff) <->
 * the solver's yg (their slacks and bound duals stay in the solver's workspace) */
static void nhb_mixed_in(nh_solver *s, nhr_solver *ws)
{
    memcpy(nhr_yg(ws), s->mg + nh_ioff(s), (size_t)(s->m.H * nh_ng(s)) * sizeof(double));
}

static void nhb_mixed_out(nh_solver *s, nhr_solver *ws)
{
    memcpy(s->mg + nh_ioff(s), nhr_yg(ws), (size_t)(s->m.H * nh_ng(s)) * sizeof(double));
}
#endif

static nhr_dims nhb_dims(const nh_solver *s)
{
    nhr_dims d;
    d.nx = s->m.nx; d.nu = s->m.nu; d.nc = s->m.nc; d.H = s->m.H;
#if NH_MIXED
    d.ng = nh_ng(s);          /* intersample and obstacle rows: mixed rows of x_k and u_k */
#else
    d.ng = 0;
#endif
#if NH_RATE
    d.nx += s->m.nu;          /* x~ = [x; u_prev] */
    d.nc += s->m.nu;          /* the input box rows */
#endif
    return d;
}

#if NH_RATE
/* the rate formulation's buffers (doubles) */
static size_t nhb_rate_doubles(const nh_solver *s)
{
    size_t nx = (size_t)s->m.nx, nu = (size_t)s->m.nu, nc = (size_t)s->m.nc, n = nx + nu;
    return (n + 1) + nu + nx * nx + nx * nu + n + n * n + (nc * nx + 1) + nx * nx
           + 2 * (nc + nu) + 2 * nu + 12 * (NH_ALIGN / sizeof(double));
}
#endif

/* the adapter's state and the solver's workspace, from the handle's block */
static size_t nhb_work_size(const nh_solver *s)
{
    nhr_dims d = nhb_dims(s);
#if NH_MIXED
    /* bounds 2 ng, the rate formulation's G_x, G_u, H and T^T H T; 6 alignments */
    size_t ni = (size_t)nh_ng(s), n = (size_t)(s->m.nx + s->m.nu), nt = n + (size_t)s->m.nu;
    size_t inter = (2 * ni + ni * n + n * n + nt * nt + 6 * (NH_ALIGN / sizeof(double)))
                   * sizeof(double);
#else
    size_t inter = 0;
#endif
    size_t kept = sizeof(nhr_state) + NH_ALIGN + (nhr_state_doubles(&d) + 1) * sizeof(double)
                  + NH_ALIGN;
#if NH_RATE
    return sizeof(nhb_riccati) + NH_ALIGN + nhr_work_size(&d) + NH_ALIGN
           + nhb_rate_doubles(s) * sizeof(double) + inter + kept;
#else
    return sizeof(nhb_riccati) + NH_ALIGN + nhr_work_size(&d) + inter + kept;
#endif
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
    b->kst = (nhr_state *)nh_take(a, 1, sizeof(nhr_state));
    b->kbuf = (double *)nh_take(a, nhr_state_doubles(&d) + 1, sizeof(double));
    if (b->kbuf == NULL) return 0;
#if NH_RATE
    {
        int nx = s->m.nx, nu = s->m.nu, nc = s->m.nc, n = nx + nu;
#define NHB_TAKE(p, cnt) (p) = (double *)nh_take(a, (size_t)(cnt), sizeof(double))
        NHB_TAKE(b->x0a, n); NHB_TAKE(b->ua, nu); NHB_TAKE(b->Fx, nx * nx); NHB_TAKE(b->Fu, nx * nu);
        NHB_TAKE(b->g, n); NHB_TAKE(b->Hm, n * n); NHB_TAKE(b->C, nc * nx + 1); NHB_TAKE(b->Hc, nx * nx);
        NHB_TAKE(b->lbc, nc + nu); NHB_TAKE(b->ubc, nc + nu); NHB_TAKE(b->lbv, nu); NHB_TAKE(b->ubv, nu);
#undef NHB_TAKE
        if (b->ubv == NULL) return 0;
    }
#endif
#if NH_MIXED
    {
        int ni = nh_ng(s), n = s->m.nx + s->m.nu, nt = n + s->m.nu;
#define NHB_TAKE(p, cnt) (p) = (double *)nh_take(a, (size_t)(cnt), sizeof(double))
        NHB_TAKE(b->lbg, ni); NHB_TAKE(b->ubg, ni); NHB_TAKE(b->Gx, ni * s->m.nx);
        NHB_TAKE(b->Gu, ni * s->m.nu); NHB_TAKE(b->Hg, n * n); NHB_TAKE(b->Hga, nt * nt);
#undef NHB_TAKE
        if (b->Hga == NULL) return 0;
    }
#endif
    return b->ws != NULL;
}

static void nhb_destroy(nh_solver *s) { s->be = NULL; }   /* all in the handle's block */

static int nhb_prepare(nh_solver *s) { (void)s; return 1; }   /* bounds are read per solve */

static void nhb_set_options(nh_solver *s) { (void)s; }       /* read per solve */

/* the unfinished solve's state, for the next step's nh_resume (0: none to go on from) */
static int nhb_keep(nh_solver *s)
{
    nhb_riccati *b = (nhb_riccati *)s->be;
    nhr_state_save(b->ws, b->kst, b->kbuf);
    return b->kst->valid && NHB_RESUME != 0;
}

/* a resumed run (s->resuming): the kept state back in the workspace, shifted and rescaled
 * as the core's iterate; the options of the solve it continues.  Nothing kept (the solve
 * stopped where it cannot be resumed): a warm run, as before */
static int nhb_resume_in(nh_solver *s, int warm)
{
    nhb_riccati *b = (nhb_riccati *)s->be;
    if (!s->resuming) return warm;
    if (!b->kst->valid || NHB_RESUME == 0 || (NHB_RESUME == 2 && (s->r_shift || s->r_dscale != 1.0))) {
        s->resuming = 0;
        return warm;
    }
    nhr_state_load(b->ws, b->kst, b->kbuf, s->r_shift, s->r_dscale);
    if (NHB_RESUME == 3) { s->resuming = 0; return warm; }   /* the slacks only */
    return nhr_state_warm(b->kst);
}

/* this solve's options (warm: the core's shifted plan) */
static void nhb_options(const nh_solver *s, int warm, nhr_options *o)
{
    memset(o, 0, sizeof *o);
    o->max_iter = s->run_cap;            /* what is left of the step's budget */
    o->tol = s->opt.tol;
    o->mu_init = warm ? s->warm_mu : 0.1;   /* as the Ipopt adapter (backend_ipopt.c) */
    o->warm = warm;
    o->mu_strategy = NHB_MU_STRATEGY;
    o->rollout = NHB_ROLLOUT == 2 || (NHB_ROLLOUT == 1 && warm);
    /* the cold solve's plan starts everything: run it on to tol while the KKT error still
     * falls fast (with the rollout it reaches 1e-5 in 35-45 iterations, and stopping there
     * left the car's value 1.2e-6 relative above Ipopt's).  Warm solves stop at the first
     * iterate within acceptable_tol: on the flat costs the KKT error of a nearly optimal
     * plan bounces around 1e-5 for tens of iterations while the value changes by 1e-5
     * relative, and five in a row made 28 % of the two-trailer warm steps need > 30
     * iterations (1.5 % with one; same closed loops, bench/warm_steps/README.md) */
    o->acceptable_progress = warm ? 0.0 : 0.1;
    o->acceptable_iter = warm ? 1 : 5;
    o->print_level = s->opt.print_level;
}

/* the solver's status -> the core's */
static int nhb_status(const nh_solver *s, int st)
{
    if (s->timed_out || st == NHR_STOPPED) return NH_TIMEOUT;
    switch (st) {
    case NHR_OK: return NH_OK;
    case NHR_ACCEPTABLE: return NH_ACCEPTABLE;
    case NHR_MAX_ITER: return NH_MAX_ITER;
    default: return NH_SOLVER_FAILURE;
    }
}

#if NH_RATE
/* the rate formulation (above): core iterate -> solver iterate, solve, and back */
static int nhb_run(nh_solver *s, int warm, double *obj)
{
    nhb_riccati *b = (nhb_riccati *)s->be;
    nhr_solver *ws = b->ws;
    nhr_problem pr;
    nhr_options o;
    nhr_info info;
    int k, i, nx = s->m.nx, nu = s->m.nu, nc = s->m.nc, H = s->m.H, nb = s->nb, nq = s->nq, st;
    int na = nx + nu, ncp = nc + nu;
    double *x = nhr_x(ws), *u = nhr_u(ws), *lam = nhr_lam(ws), *zl = nhr_zl(ws), *zu = nhr_zu(ws);
    double *y = nhr_y(ws), *sl = nhr_s(ws), *vl = nhr_vl(ws), *vu = nhr_vu(ws);
    double *ext = s->mg + H * (nx + nc);
    warm = nhb_resume_in(s, warm);     /* before the core's iterate is copied in */
    for (k = 0; k < H; ++k) {
        const double *uk = s->w + k * nb, *up = k == 0 ? s->ulh : s->w + (k - 1) * nb;
        double *xa = x + (k + 1) * na;
        for (i = 0; i < nu; ++i) {
            u[k * nu + i] = uk[i] - up[i];
            xa[nx + i] = uk[i];
            sl[k * ncp + nc + i] = uk[i];
            lam[k * na + nx + i] = ext[k * nq + i];
            y[k * ncp + nc + i] = ext[k * nq + nu + i];
            vl[k * ncp + nc + i] = ext[k * nq + 2 * nu + i];
            vu[k * ncp + nc + i] = ext[k * nq + 3 * nu + i];
        }
        memcpy(xa, s->w + k * nb + nu, (size_t)nx * sizeof(double));
        memcpy(lam + k * na, s->mg + k * nx, (size_t)nx * sizeof(double));
        memcpy(zl + k * nu, s->ml + k * nb, (size_t)nu * sizeof(double));
        memcpy(zu + k * nu, s->mu + k * nb, (size_t)nu * sizeof(double));
        if (nc > 0) memcpy(y + k * ncp, s->mg + H * nx + k * nc, (size_t)nc * sizeof(double));
    }
    memcpy(b->x0a, s->x0, (size_t)nx * sizeof(double));
    memcpy(b->x0a + nx, s->ulh, (size_t)nu * sizeof(double));
    for (i = 0; i < nc; ++i) { b->lbc[i] = s->m.lbx[i]; b->ubc[i] = s->m.ubx[i]; }
    for (i = 0; i < nu; ++i) {
        b->lbc[nc + i] = s->xl[i]; b->ubc[nc + i] = s->xu[i];   /* the scaled input box */
        b->lbv[i] = -s->rl[i]; b->ubv[i] = s->rl[i];
    }
    memset(&pr, 0, sizeof pr);
    pr.user = s;
    pr.dyn = nhb_rdyn; pr.cost = nhb_rcost; pr.hess = nhb_rhess; pr.derivs = nhb_rderivs;
    pr.path = nhb_rpath;
    pr.path_hess = nc > 0 ? nhb_rpath_hess : NULL;
    pr.should_stop = nhb_should_stop;
    pr.lbu = b->lbv; pr.ubu = b->ubv;
    pr.lbc = b->lbc; pr.ubc = b->ubc;
#if NH_MIXED
    pr.mixed = nhb_rmixed;
#if NHB_MIXED_HESS
    pr.mixed_hess = nhb_rmixed_hess;
#endif
    nhb_mixed_bounds(s, &pr);
    nhb_mixed_in(s, ws);
#endif
    nhb_options(s, warm, &o);
    o.resume = s->resuming;
    s->timed_out = 0;
    st = nhr_solve(ws, &pr, b->x0a, &o, &info);
    s->iters = info.iterations;
    s->kkt = info.kkt;
    s->mu_last = info.mu;
    *obj = info.obj;
    for (k = 0; k < H; ++k) {
        double *uk = s->w + k * nb;
        const double *up = k == 0 ? s->ulh : s->w + (k - 1) * nb;
        for (i = 0; i < nu; ++i) {   /* u_k = u_{k-1} + v_k: within the rate window */
            uk[i] = up[i] + u[k * nu + i];
            ext[k * nq + i] = lam[k * na + nx + i];
            ext[k * nq + nu + i] = y[k * ncp + nc + i];
            ext[k * nq + 2 * nu + i] = vl[k * ncp + nc + i];
            ext[k * nq + 3 * nu + i] = vu[k * ncp + nc + i];
        }
        memcpy(s->w + k * nb + nu, x + (k + 1) * na, (size_t)nx * sizeof(double));
        memcpy(s->mg + k * nx, lam + k * na, (size_t)nx * sizeof(double));
        memcpy(s->ml + k * nb, zl + k * nu, (size_t)nu * sizeof(double));
        memcpy(s->mu + k * nb, zu + k * nu, (size_t)nu * sizeof(double));
        if (nc > 0) memcpy(s->mg + H * nx + k * nc, y + k * ncp, (size_t)nc * sizeof(double));
    }
#if NH_MIXED
    nhb_mixed_out(s, ws);
#endif
    return nhb_status(s, st);
}
#else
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
    warm = nhb_resume_in(s, warm);     /* before the core's iterate is copied in */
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
#if NH_MIXED
    pr.mixed = nhb_mixed;
#if NHB_MIXED_HESS
    pr.mixed_hess = nhb_mixed_hess;
#endif
    nhb_mixed_bounds(s, &pr);
    nhb_mixed_in(s, ws);
#endif
    nhb_options(s, warm, &o);
    o.resume = s->resuming;
    s->timed_out = 0;
    st = nhr_solve(ws, &pr, s->x0, &o, &info);
    s->iters = info.iterations;
    s->kkt = info.kkt;          /* nh_riccati's scaled KKT error */
    s->mu_last = info.mu;
    *obj = info.obj;
    for (k = 0; k < H; ++k) {
        memcpy(s->w + k * nb, u + k * nu, (size_t)nu * sizeof(double));
        memcpy(s->w + k * nb + nu, x + (k + 1) * nx, (size_t)nx * sizeof(double));
        memcpy(s->mg + k * nx, lam + k * nx, (size_t)nx * sizeof(double));
        memcpy(s->ml + k * nb, zl + k * nu, (size_t)nu * sizeof(double));
        memcpy(s->mu + k * nb, zu + k * nu, (size_t)nu * sizeof(double));
        if (nc > 0) memcpy(s->mg + H * nx + k * nc, y + k * nc, (size_t)nc * sizeof(double));
    }
#if NH_MIXED
    nhb_mixed_out(s, ws);
#endif
    return nhb_status(s, st);
}
#endif
