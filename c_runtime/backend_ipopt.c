/* backend_ipopt.c -- the Ipopt 3.11 adapter of the nhmpc runtime (#included by
 * nhmpc_runtime.c; the only file that includes IpStdCInterface.h).  The multiple-shooting
 * NLP of nhmpc_runtime.h is handed to Ipopt's C interface (cf. Ipopt's hs071_c.c) with the
 * stage functions' sparsity; Ipopt keeps its own algorithm objects per solve. */
#include <IpStdCInterface.h>

/* input rate limits (NH_RATE): one linear row u_k - u_{k-1} per input and stage, after the
 * path rows (u_{-1} = u_last / rho^s, a constant of this solve) */
#define NHB_RATE_MULT 1

/* offset of x_k (k >= 1) in w */
static int nh_xoff(const nh_solver *s, int k) { return (k - 1) * s->nb + s->m.nu; }

static Bool nh_eval_f(Index n, Number *w, Bool new_x, Number *obj, UserDataPtr ud)
{
    nh_solver *s = (nh_solver *)ud;
    double acc = 0.0, lk;
    int k;
    (void)n; (void)new_x;
    for (k = 0; k < s->m.H; ++k) {
        if (nh_call(s, &s->m.l, nh_xk(s, w, k), w + k * s->nb, s->p, NULL, &lk, NULL)) return FALSE;
        acc += lk;
    }
    *obj = acc / s->scale;
    return isfinite(*obj) ? TRUE : FALSE;
}

static Bool nh_eval_grad_f(Index n, Number *w, Bool new_x, Number *grad, UserDataPtr ud)
{
    nh_solver *s = (nh_solver *)ud;
    int k, i, nx = s->m.nx, nu = s->m.nu;
    (void)new_x;
    memset(grad, 0, (size_t)n * sizeof(double));
    for (k = 0; k < s->m.H; ++k) {
        if (nh_call(s, &s->m.l_grad, nh_xk(s, w, k), w + k * s->nb, s->p, NULL, s->tmp, NULL))
            return FALSE;
        for (i = 0; i < nu; ++i) grad[k * s->nb + i] += s->tmp[nx + i] / s->scale;
        if (k > 0)
            for (i = 0; i < nx; ++i) grad[nh_xoff(s, k) + i] += s->tmp[i] / s->scale;
    }
    return TRUE;
}

static Bool nh_eval_g(Index n, Number *w, Bool new_x, Index m, Number *g, UserDataPtr ud)
{
    nh_solver *s = (nh_solver *)ud;
    int k, i, nx = s->m.nx, nc = s->m.nc, H = s->m.H;
    (void)n; (void)new_x; (void)m;
    for (k = 0; k < H; ++k) {
        const double *xn = w + k * s->nb + s->m.nu;
        if (nh_call(s, &s->m.F, nh_xk(s, w, k), w + k * s->nb, s->p, NULL, s->tmp, NULL))
            return FALSE;
        for (i = 0; i < nx; ++i) g[k * nx + i] = xn[i] - s->tmp[i];
        /* path constraints c(x_{k+1}) on the bounded states (state_bounds) */
        if (nc > 0 && nh_call(s, &s->m.path, xn, s->p, NULL, NULL, g + H * nx + k * nc, NULL))
            return FALSE;
#if NH_RATE
        for (i = 0; i < s->m.nu; ++i)
            g[H * (nx + nc) + k * s->m.nu + i] = w[k * s->nb + i]
                - (k == 0 ? s->ulh[i] : w[(k - 1) * s->nb + i]);
#endif
#if NH_INTER
        /* the path rows at the substep states inside interval k: g(x_k, u_k) */
        if (nh_call(s, &s->m.ipath, nh_xk(s, w, k), w + k * s->nb, s->p, NULL,
                    g + nh_ioff(s) + k * s->m.ni, NULL))
            return FALSE;
#endif
    }
    return TRUE;
}

/* One CasADi pattern's block (nh_sp_colind, nh_sp_row) into Ipopt's
 * triplets from entry e on: sign * v at (row0 + row, col0 + col), or only the pattern when
 * values is NULL.  Returns the next entry. */
static int nh_scatter_ccs(const int *sp, const double *v, double sign, int row0, int col0,
                          int e, Index *iRow, Index *jCol, Number *values)
{
    int c, p;
    for (c = 0; c < sp[1]; ++c)
        for (p = nh_sp_colind(sp, c); p < nh_sp_colind(sp, c + 1); ++p, ++e) {
            if (values) values[e] = sign * v[p];
            else { iRow[e] = row0 + nh_sp_row(sp, p); jCol[e] = col0 + c; }
        }
    return e;
}

/* g_k = x_{k+1} - F(x_k, u_k): blocks -F_x (k >= 1), -F_u, +I; patterns from F_jac's CCS;
 * then the path rows c(x_{k+1}) with path_jac's pattern */
static Bool nh_eval_jac_g(Index n, Number *w, Bool new_x, Index m, Index nele, Index *iRow,
                          Index *jCol, Number *values, UserDataPtr ud)
{
    nh_solver *s = (nh_solver *)ud;
    const int *spx = s->m.F_jac.sparsity_out(0), *spu = s->m.F_jac.sparsity_out(1);
    const int *spc = s->m.path_jac.sparsity_out(0);
    int nx = s->m.nx, nu = s->m.nu, nc = s->m.nc, H = s->m.H, k, i, e = 0;
    double *vx = s->tmp, *vu = s->tmp + nh_nnz(spx);
    (void)n; (void)new_x; (void)m; (void)nele;
    for (k = 0; k < H; ++k) {
        if (values != NULL &&
            nh_call(s, &s->m.F_jac, nh_xk(s, w, k), w + k * s->nb, s->p, NULL, vx, vu))
            return FALSE;
        if (k > 0)
            e = nh_scatter_ccs(spx, vx, -1.0, k * nx, nh_xoff(s, k), e, iRow, jCol, values);
        e = nh_scatter_ccs(spu, vu, -1.0, k * nx, k * s->nb, e, iRow, jCol, values);
        for (i = 0; i < nx; ++i, ++e) {
            if (values) values[e] = 1.0;
            else { iRow[e] = k * nx + i; jCol[e] = k * s->nb + nu + i; }
        }
    }
    if (nc > 0)
        for (k = 1; k <= H; ++k) {
            if (values != NULL &&
                nh_call(s, &s->m.path_jac, w + nh_xoff(s, k), s->p, NULL, NULL, vx, NULL))
                return FALSE;
            e = nh_scatter_ccs(spc, vx, 1.0, H * nx + (k - 1) * nc, nh_xoff(s, k), e,
                               iRow, jCol, values);
        }
#if NH_RATE
    for (k = 0; k < H; ++k)        /* the rate rows: +1 at u_k, -1 at u_{k-1} */
        for (i = 0; i < nu; ++i) {
            int row = H * (nx + nc) + k * nu + i;
            if (values) values[e] = 1.0;
            else { iRow[e] = row; jCol[e] = k * s->nb + i; }
            ++e;
            if (k > 0) {
                if (values) values[e] = -1.0;
                else { iRow[e] = row; jCol[e] = (k - 1) * s->nb + i; }
                ++e;
            }
        }
#endif
#if NH_INTER
    {   /* the intersample rows g(x_k, u_k): blocks G_x (k >= 1) and G_u */
        const int *sgx = s->m.ipath_jac.sparsity_out(0), *sgu = s->m.ipath_jac.sparsity_out(1);
        double *gx = s->tmp, *gu = s->tmp + nh_nnz(sgx);
        for (k = 0; k < H; ++k) {
            int r0 = nh_ioff(s) + k * s->m.ni;
            if (values != NULL &&
                nh_call(s, &s->m.ipath_jac, nh_xk(s, w, k), w + k * s->nb, s->p, NULL, gx, gu))
                return FALSE;
            if (k > 0)
                e = nh_scatter_ccs(sgx, gx, 1.0, r0, nh_xoff(s, k), e, iRow, jCol, values);
            e = nh_scatter_ccs(sgu, gu, 1.0, r0, k * s->nb, e, iRow, jCol, values);
        }
    }
#endif
    return TRUE;
}

/* stage-wise exact Hessian of the Lagrangian; local [x_k; u_k] maps monotonically onto
 * global indices, so the local lower triangle is the global lower triangle.
 * x_0 is not a variable: stage 0 drops all entries in x columns.  The path constraints
 * add nu_c^T c''(x_k) for k = 1..H as separate entries (Ipopt sums duplicates). */
static Bool nh_eval_h(Index n, Number *w, Bool new_x, Number obj_factor, Index m, Number *lambda,
                      Bool new_lambda, Index nele, Index *iRow, Index *jCol, Number *values,
                      UserDataPtr ud)
{
    nh_solver *s = (nh_solver *)ud;
    const int *sp = s->m.hess.sparsity_out(0), *spc = s->m.path_hess.sparsity_out(0);
    int nx = s->m.nx, nc = s->m.nc, H = s->m.H, ncol = sp[1], k, c, p, e = 0;
    double sigma = obj_factor / s->scale;
    (void)n; (void)new_x; (void)m; (void)new_lambda; (void)nele;
    for (k = 0; k < H; ++k) {
        if (values != NULL &&
            nh_call(s, &s->m.hess, nh_xk(s, w, k), w + k * s->nb, lambda + k * nx, &sigma,
                    s->tmp, NULL))
            return FALSE;
        for (c = (k == 0 ? nx : 0); c < ncol; ++c)
            for (p = nh_sp_colind(sp, c); p < nh_sp_colind(sp, c + 1); ++p, ++e) {
                if (values) values[e] = s->tmp[p];
                else {
                    int r = nh_sp_row(sp, p);
                    iRow[e] = r < nx ? nh_xoff(s, k) + r : k * s->nb + (r - nx);
                    jCol[e] = c < nx ? nh_xoff(s, k) + c : k * s->nb + (c - nx);
                }
            }
    }
    if (nc > 0)
        for (k = 1; k <= H; ++k) {
            if (values != NULL &&
                nh_call(s, &s->m.path_hess, w + nh_xoff(s, k), lambda + H * nx + (k - 1) * nc,
                        s->p, NULL, s->tmp, NULL))
                return FALSE;
            for (c = 0; c < spc[1]; ++c)
                for (p = nh_sp_colind(spc, c); p < nh_sp_colind(spc, c + 1); ++p, ++e) {
                    if (values) values[e] = s->tmp[p];
                    else { iRow[e] = nh_xoff(s, k) + nh_sp_row(spc, p); jCol[e] = nh_xoff(s, k) + c; }
                }
        }
#if NH_INTER
    {   /* nug^T g''(x_k, u_k) of the intersample rows, mapped as the stage Hessian */
        const int *sg = s->m.ipath_hess.sparsity_out(0);
        for (k = 0; k < H; ++k) {
            if (values != NULL &&
                nh_call(s, &s->m.ipath_hess, nh_xk(s, w, k), w + k * s->nb,
                        lambda + nh_ioff(s) + k * s->m.ni, s->p, s->tmp, NULL))
                return FALSE;
            for (c = (k == 0 ? nx : 0); c < sg[1]; ++c)
                for (p = nh_sp_colind(sg, c); p < nh_sp_colind(sg, c + 1); ++p, ++e) {
                    if (values) values[e] = s->tmp[p];
                    else {
                        int r = nh_sp_row(sg, p);
                        iRow[e] = r < nx ? nh_xoff(s, k) + r : k * s->nb + (r - nx);
                        jCol[e] = c < nx ? nh_xoff(s, k) + c : k * s->nb + (c - nx);
                    }
                }
        }
    }
#endif
    return TRUE;
}

/* per-solve wall-clock deadline (Ipopt 3.11 has no max_wall_time) */
static Bool nh_intermediate(Index alg_mod, Index iter, Number obj, Number inf_pr, Number inf_du,
                            Number mu, Number d_norm, Number reg, Number alpha_du,
                            Number alpha_pr, Index ls, UserDataPtr ud)
{
    nh_solver *s = (nh_solver *)ud;
    (void)alg_mod; (void)obj; (void)d_norm; (void)reg;
    (void)alpha_du; (void)alpha_pr; (void)ls;
    s->iters = iter;
    s->mu_last = mu;
    s->kkt = inf_pr > inf_du ? inf_pr : inf_du;   /* Ipopt's primal and dual infeasibility */
    if (nh_now() - s->t_start > s->opt.max_time) {
        s->timed_out = 1;
        return FALSE;
    }
    return TRUE;
}

static void nhb_set_options(nh_solver *s)
{
    /* never read ./ipopt.opt: a stray file in the working directory must not change
     * (or break) an embedded controller */
    AddIpoptStrOption((IpoptProblem)s->be, "option_file_name", "");
    AddIpoptNumOption((IpoptProblem)s->be, "tol", s->opt.tol);   /* max_iter: per run (nhb_run) */
    /* stop after a few "acceptable" iterates: the filter line search can stall at tiny
     * steps on the high-order costs (cf. the remark after eq:MPC_cost for two trailers:
     * larger exponents make eq:mpc_optprob_specific harder to solve) */
    AddIpoptNumOption((IpoptProblem)s->be, "acceptable_tol", s->opt.tol > 1e-5 ? s->opt.tol : 1e-5);
    AddIpoptIntOption((IpoptProblem)s->be, "acceptable_iter", 5);
    /* an acceptable iterate must meet the state bounds to 1e-4 (Ipopt's default 1e-2) */
    AddIpoptNumOption((IpoptProblem)s->be, "acceptable_constr_viol_tol", 1e-4);
    AddIpoptIntOption((IpoptProblem)s->be, "print_level", s->opt.print_level);
    AddIpoptStrOption((IpoptProblem)s->be, "sb", "yes");
    AddIpoptStrOption((IpoptProblem)s->be, "hessian_approximation", "exact");
    /* the NLP is scaled by construction (dilation, nhmpc_runtime.h) */
    AddIpoptStrOption((IpoptProblem)s->be, "nlp_scaling_method", "none");
}

/* (Re)creates the Ipopt problem with this solve's bounds (s->xl.. from nh_scale_bounds:
 * Ipopt's C interface copies bounds at creation, and the scaled u bounds change with rho) */
static int nhb_prepare(nh_solver *s)
{
    if (s->be) FreeIpoptProblem((IpoptProblem)s->be);
    s->be = CreateIpoptProblem(s->n, s->xl, s->xu, s->ncon, s->gl, s->gu, s->nnz_jac,
                                 s->nnz_hess, 0, nh_eval_f, nh_eval_g, nh_eval_grad_f,
                                 nh_eval_jac_g, nh_eval_h);
    if (s->be == NULL) return 0;
    SetIntermediateCallback((IpoptProblem)s->be, nh_intermediate);
    nhb_set_options(s);
    return 1;
}

/* Ipopt allocates its own memory (inside CreateIpoptProblem and every IpoptSolve) */
static size_t nhb_work_size(const nh_solver *s) { (void)s; return 1; }

static int nhb_create(nh_solver *s, nh_arena *a) { (void)a; return nhb_prepare(s); }

static void nhb_destroy(nh_solver *s)
{
    if (s->be) FreeIpoptProblem((IpoptProblem)s->be);
    s->be = NULL;
}

/* Ipopt's own state is not kept between solves: a continued solve starts warm from the
 * kept iterate (nh_resume) */
static int nhb_keep(nh_solver *s) { (void)s; return 0; }

static int nhb_run(nh_solver *s, int warm, double *obj)
{
    enum ApplicationReturnStatus st;
    s->resuming = 0;
    AddIpoptStrOption((IpoptProblem)s->be, "warm_start_init_point", warm ? "yes" : "no");
    AddIpoptNumOption((IpoptProblem)s->be, "mu_init", warm ? s->warm_mu : 0.1);
    AddIpoptIntOption((IpoptProblem)s->be, "max_iter", s->run_cap);   /* the step's budget left */
    /* cold solves far from the optimum: adaptive mu needs far fewer iterations (two
     * trailers 203 -> 77, bench/RESULTS.md); warm solves stay monotone from a small mu */
    AddIpoptStrOption((IpoptProblem)s->be, "mu_strategy", warm ? "monotone" : "adaptive");
    if (warm) {
        AddIpoptNumOption((IpoptProblem)s->be, "warm_start_bound_push", 1e-9);
        AddIpoptNumOption((IpoptProblem)s->be, "warm_start_bound_frac", 1e-9);
        AddIpoptNumOption((IpoptProblem)s->be, "warm_start_slack_bound_push", 1e-9);
        AddIpoptNumOption((IpoptProblem)s->be, "warm_start_slack_bound_frac", 1e-9);
        AddIpoptNumOption((IpoptProblem)s->be, "warm_start_mult_bound_push", 1e-9);
    }
    s->timed_out = 0;
    s->iters = 0;
    s->kkt = NAN;
    st = IpoptSolve((IpoptProblem)s->be, s->w, NULL, obj, s->mg, s->ml, s->mu, s);
    if (s->timed_out) return NH_TIMEOUT;
    switch (st) {
    case Solve_Succeeded: return NH_OK;
    case Solved_To_Acceptable_Level: return NH_ACCEPTABLE;
    case Maximum_Iterations_Exceeded: return NH_MAX_ITER;
    case Maximum_CpuTime_Exceeded: return NH_TIMEOUT;
    default: return NH_SOLVER_FAILURE;
    }
}

