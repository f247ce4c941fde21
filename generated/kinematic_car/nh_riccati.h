/* nh_riccati: a stage-wise primal-dual interior-point method with a Riccati recursion for
 * multiple-shooting optimal control problems.  Plain C99, only libm, no malloc, no stdio
 * (unless NHR_DEBUG), no POSIX, deterministic (same inputs -> same bits).
 *
 * All functions in nh_riccati.c are `static` and prefixed nhr_: the file is #included into
 * a generated <vehicle>.c whose only exported symbols are <vehicle>_*.
 *
 * Problem (x_0 fixed, k = 0..H-1 for stages, path constraints on x_1..x_H):
 *   minimize    sum_{k=0}^{H-1} l_k(x_k, u_k)
 *   subject to  x_{k+1} = F_k(x_k, u_k)                        multiplier lam_k  (nx)
 *               lbu <= u_k <= ubu                                duals zl_k, zu_k  (nu)
 *               c_k(x_k) - s_k = 0,  k = 1..H                    multiplier y_k    (nc)
 *               lbc <= s_k <= ubc                                duals vl_k, vu_k  (nc)
 *               g_k(x_k, u_k) - t_k = 0,  k = 0..H-1             multiplier yg_k   (ng)
 *               lbg <= t_k <= ubg                                duals wl_k, wu_k  (ng)
 *   Lagrangian  L = sum l_k + sum lam_k^T (x_{k+1} - F_k) + sum y_k^T (c_k - s_k)
 *                   + sum yg_k^T (g_k - t_k)
 *                   - zl^T (u - lbu) - zu^T (ubu - u) - vl^T (s - lbc) - vu^T (ubc - s)
 *                   - wl^T (t - lbg) - wu^T (ubg - t)
 *   The mixed rows g_k (state AND input of stage k, acados' "general constraints" C x + D u
 *   linearised) are condensed like the path rows: Sigma_t = wl/(t-lbg) + wu/(ubg-t) gives
 *   [G_x G_u]^T Sigma_t [G_x G_u] on [Q_k S_k^T; S_k R_k] (at k = 0 only the u part counts,
 *   x_0 being fixed).  With ng = 0 nothing of them is computed (the same bits as without).
 *   (lam has Ipopt's sign for g = x_{k+1} - F_k = 0; zl, zu, vl, vu >= 0; the duals of an
 *   infinite bound stay 0).
 *
 * The iterate lives in the workspace, per stage (all arrays contiguous, stage-major):
 *   nhr_x   (H+1)*nx   x_0 .. x_H           (x_0 is overwritten with the x0 of nhr_solve)
 *   nhr_u   H*nu       u_0 .. u_{H-1}
 *   nhr_lam H*nx       lam_0 .. lam_{H-1}
 *   nhr_zl, nhr_zu H*nu   bound duals of u_k
 *   nhr_s   H*nc       slacks s_1 .. s_H of the path constraints (index k-1 for stage k)
 *   nhr_y   H*nc       multipliers y_1 .. y_H of c_k(x_k) - s_k = 0
 *   nhr_vl, nhr_vu H*nc   bound duals of s_k
 *   nhr_yg  H*ng       multipliers yg_0 .. yg_{H-1} of g_k(x_k, u_k) - t_k = 0 (their
 *                      slacks t_k and duals wl, wu stay in the workspace, like s, vl, vu)
 * A cold start (warm = 0) uses x, u as the primal guess (pushed strictly inside the u
 * bounds, s = c(x) pushed inside [lbc, ubc]) and resets all multipliers and duals (lam from
 * the adjoint recursion, y = 0, bound duals 1).  A warm start (warm = 1) uses everything as
 * given, only pushed strictly inside the bounds (Ipopt's warm_start_bound_push 1e-9) and
 * with the bound duals raised to at least 1e-9; non-finite entries are reset.
 *
 * Scaling: the solver works on the problem as given (the caller scales the cost, e.g. by
 * max(l(x0,0) H, 1e-200) as nhmpc_runtime.c does).  Statuses: NHR_OK kkt <= tol;
 * NHR_ACCEPTABLE kkt <= acceptable_tol on acceptable_iter consecutive iterates (or a
 * line search that cannot progress at such a point); NHR_MAX_ITER; NHR_STOPPED
 * (should_stop); NHR_FAILURE (callback error / non-finite values at the iterate, inertia
 * correction beyond 1e40, or no progress after restorations).  The iterate is left at the
 * last accepted point in every case.
 *
 * Compile-time knobs (defaults measured in bench/backends/README.md, "Riccati interior point"):
 * NHR_SHORT_TRIGGER (10), NHR_NREFS (4), NHR_KMINUS_INV (3.0), NHR_PIVOT_MIN (0.0),
 * NHR_ROLLOUT_AMIN (0.1); what a resumed solve of a changed problem keeps: NHR_RESUME_KEEP
 * (0), NHR_RESUME_MASK (0) (nh_riccati.c, bench/firmware/README.md).
 */
#ifndef NH_RICCATI_H
#define NH_RICCATI_H

#include <stddef.h>

typedef struct {
    int nx, nu, nc, H;          /* states, inputs, path constraints per stage, horizon */
    int ng;                     /* mixed rows g_k(x_k, u_k) per stage (0: none) */
} nhr_dims;

typedef struct {
    void *user;
    /* x_{k+1} = F_k(x_k, u_k), k = 0..H-1; Fx = dF/dx (nx*nx), Fu = dF/du (nx*nu), both
     * column-major; any of xnext, Fx, Fu may be NULL (then not wanted: xnext is NULL when
     * the solver already has the values and wants the Jacobians only). Return 0 on success. */
    int (*dyn)(void *user, int k, const double *x, const double *u, double *xnext,
               double *Fx, double *Fu);
    /* stage cost l_k(x_k, u_k), k = 0..H-1 (no terminal cost); grad = [l_x; l_u] (nx+nu) or NULL */
    int (*cost)(void *user, int k, const double *x, const double *u, double *l, double *grad);
    /* dense full symmetric Hessian w.r.t. [x; u] of  sigma*l_k - lam^T F_k, (nx+nu)^2
     * column-major, k = 0..H-1 (lam = multiplier of x_{k+1} - F_k(x_k,u_k) = 0, Ipopt's sign) */
    int (*hess)(void *user, int k, const double *x, const double *u, const double *lam,
                double sigma, double *H);
    /* optional (NULL: dyn, cost and hess are used): Fx, Fu, grad and H of dyn, cost and
     * hess at one point in one call, for an evaluation that shares their subexpressions */
    int (*derivs)(void *user, int k, const double *x, const double *u, const double *lam,
                  double sigma, double *Fx, double *Fu, double *grad, double *H);
    /* path constraints lbc <= c_k(x_k) <= ubc on x_k, k = 1..H: c (nc), C = dc/dx (nc*nx,
     * column-major) or NULL; may be NULL when nc == 0 */
    int (*path)(void *user, int k, const double *x, double *c, double *C);
    /* ADD the nu_c^T c''(x) term to Hxx (nx*nx col-major), k = 1..H; may be NULL (c linear) */
    int (*path_hess)(void *user, int k, const double *x, const double *nuc, double *Hxx);
    /* polled once per iteration; nonzero -> stop now with NHR_STOPPED (deadline). May be NULL. */
    int (*should_stop)(void *user);
    const double *lbu, *ubu;    /* nu: finite box on every u_k */
    const double *lbc, *ubc;    /* nc: bounds of c_k; <= -1e19 / >= 1e19 (or +-INFINITY): none */
    /* mixed rows lbg <= g_k(x_k, u_k) <= ubg, k = 0..H-1 (only read when ng > 0): g (ng),
     * Gx = dg/dx (ng*nx), Gu = dg/du (ng*nu), column-major, either may be NULL */
    int (*mixed)(void *user, int k, const double *x, const double *u, double *g, double *Gx,
                 double *Gu);
    /* ADD yg^T g''(x, u) to the full (nx+nu)^2 col-major stage Hessian; may be NULL (g linear) */
    int (*mixed_hess)(void *user, int k, const double *x, const double *u, const double *yg,
                      double *Hm);
    const double *lbg, *ubg;    /* ng: bounds of g_k, as lbc, ubc */
} nhr_problem;

typedef struct {
    int max_iter;
    double tol;          /* on the scaled KKT residual (see nhr_info.kkt) */
    double mu_init;      /* initial barrier parameter (cold: e.g. 0.1; warm: e.g. 1e-6) */
    int warm;            /* 1: the iterate (primal, multipliers, slacks, duals) is a warm start */
    int print_level;     /* 0 silent; >0 may print one line per iteration to stderr ONLY in a
                          * debug build (#ifdef NHR_DEBUG): the solver must not need stdio */
    /* added (0 = default): */
    double acceptable_tol; /* NHR_ACCEPTABLE after acceptable_iter consecutive iterates with
                            * kkt <= acceptable_tol; default max(tol, 1e-5) (the runtime's Ipopt
                            * setting); a negative value disables the acceptable exit */
    int acceptable_iter;   /* default 5 */
    double acceptable_progress; /* > 0: the acceptable exit only when the KKT error fell by
                            * less than this factor over the acceptable_iter iterates (else
                            * the count restarts: still converging, go on to tol); 0: Ipopt's
                            * rule */
    int mu_strategy;       /* cold solves: 0 (default) adaptive with Mehrotra's probing
                            * oracle (affine step, sigma = (compl_aff / compl)^3), falling
                            * back to monotone Fiacco-McCormick when the KKT error stalls;
                            * 1 monotone from mu_init; 2 adaptive with the LOQO rule.
                            * Warm solves are always monotone from mu_init. */
    int rollout;           /* 1: trial points by a closed-loop rollout through the dynamics
                            * (u + alpha k + K (x(alpha) - x)) instead of the linear step */
    int resume;            /* 1: go on where the last solve stopped (NHR_MAX_ITER or
                            * NHR_STOPPED): its barrier parameter and mode, filter and counters
                            * (nhr_state_load, after other solves), from the iterate as given;
                            * mu_init and warm are then not read (pass the options of the
                            * solve resumed: nhr_state_warm).  The same iterate at the same x_0
                            * gives the uncut solve's iterations; ignored if nothing is kept */
} nhr_options;

enum { NHR_OK = 0, NHR_ACCEPTABLE = 1, NHR_MAX_ITER = 2, NHR_STOPPED = 3, NHR_FAILURE = 4 };

typedef struct {
    int status, iterations;
    double obj;          /* sum_k l_k at the returned iterate */
    double kkt;          /* max of scaled stationarity, primal infeasibility, complementarity */
    double mu;           /* final barrier parameter */
    /* added: */
    double inf_pr;       /* max-norm of the constraint violation (dynamics defects, c - s) */
    double inf_du;       /* scaled max-norm of the Lagrangian gradient */
    double reg;          /* last Hessian regularisation delta (0: none needed) */
    int restorations;    /* projections onto the dynamics by forward simulation (line
                          * search failed, or 10 shortened steps in a row) */
    int factorizations;  /* Riccati factorisations incl. retries with larger delta */
    int soc;             /* accepted second-order corrections */
} nhr_info;

typedef struct nhr_solver nhr_solver;   /* workspace: everything, incl. the iterate */
typedef struct nhr_state nhr_state;     /* where a solve stopped (nh_riccati.c) */

static size_t nhr_work_size(const nhr_dims *d);
/* lays the solver out in mem (>= nhr_work_size bytes, any alignment handled inside); NULL
 * if too small or the dimensions are invalid (nx >= 1, nu >= 1, nc >= 0, H >= 1, and the
 * workspace below INT_MAX/2 bytes; nhr_work_size then returns 0).  The iterate is zeroed. */
static nhr_solver *nhr_init(void *mem, size_t bytes, const nhr_dims *d);

/* the iterate (layouts above), owned by the workspace, read/write between solves */
static double *nhr_x(nhr_solver *s);
static double *nhr_u(nhr_solver *s);
static double *nhr_lam(nhr_solver *s);
static double *nhr_zl(nhr_solver *s);
static double *nhr_zu(nhr_solver *s);
static double *nhr_s(nhr_solver *s);
static double *nhr_y(nhr_solver *s);
static double *nhr_vl(nhr_solver *s);
static double *nhr_vu(nhr_solver *s);
static double *nhr_yg(nhr_solver *s);

/* one solve from the current iterate; x0 is copied into x_0 */
static int nhr_solve(nhr_solver *s, const nhr_problem *p, const double *x0,
                     const nhr_options *o, nhr_info *info);

/* resuming a solve after other solves used the workspace: nhr_state_save copies where the
 * last solve stopped (its loop state and the row slacks and their bound duals, which live in
 * the workspace only) to *st and buf (nhr_state_doubles(d) doubles); nhr_state_load puts it
 * back, the slacks shifted by `shift` stages (k <- k + shift, the last stage repeated, as the
 * caller shifts the iterate) and their bound duals multiplied by dscale; the next solve with
 * resume = 1 goes on from it.  nhr_state_warm: the kept solve's kind (1 warm) */
static size_t nhr_state_doubles(const nhr_dims *d);
static void nhr_state_save(const nhr_solver *s, nhr_state *st, double *buf);
static void nhr_state_load(nhr_solver *s, const nhr_state *st, const double *buf, int shift,
                           double dscale);
static int nhr_state_warm(const nhr_state *st);

/* added, for benchmarks: redo the last Newton step's Riccati factorisation and solve on the
 * stage matrices assembled by the last iteration of nhr_solve (no function evaluations, the
 * iterate is not changed).  Returns 0 on success. */
static int nhr_factor_solve_again(nhr_solver *s);

#endif
