/* nhmpc runtime: vehicle-independent multiple-shooting MPC core over Ipopt's C interface.
 *
 * This file and nhmpc_runtime.c are #included by the generated <name>.c, so every
 * function here is static and the only exported symbols are the vehicle-prefixed
 * <name>_* wrappers.  All state lives in one nh_solver struct (no globals).
 *
 * OCP (eq:mpc_optprob_specific, discretized with zero-order hold), solved in the
 * dilation-scaled privileged coordinates of scaling.py: per solve a scale rho > 0 is taken
 * from the measured state (a homogeneous norm of z(x_0)), and the variables are
 *   z_hat_i = z_i / rho^{r_i},  u_hat_j = u_j / rho^{s_j}     (p = [d; rho; q; r] for the
 *   functions, q and r the run-time weights of eq:MPC_cost)
 *   variables  w = [u_0, x_1, u_1, x_2, ..., u_{H-1}, x_H]   (block k = [u_k, x_{k+1}], hats)
 *   minimize   sum_k l(x_k, u_k) / scale         (l includes dt and 1/rho^degree)
 *   subject to g_k = x_{k+1} - F(x_k, u_k) = 0,  lbu/rho^s <= u_k <= ubu/rho^s,
 *              lbx <= c(x_k) <= ubx (k = 1..H, state_bounds and path_constraints),  x_0 = z_hat(measured)
 *   rho = max_i |z_i(x_0)|^(1/r_i) (so max_i |z_hat_i(x_0)| = 1), scale = H l(x_0, 0): for
 *   the tailored cost (eq:MPC_cost is homogeneous) both depend only on the direction of
 *   x_0 - d, not on its size.  The unscaled value sum_k l dt is reported.
 */
#ifndef NHMPC_RUNTIME_H
#define NHMPC_RUNTIME_H

/* NH_RATE 1 (set by <name>.c for a spec with input_rate_bounds): rate limits
 *   |u_hat_k - u_hat_{k-1}| <= R dt / rho^s,  k = 0..H-1,  u_hat_{-1} = u_last / rho^s
 * (u_last: the input the previous nh_solve returned, zero at create, or the caller's,
 * nh_set_last_input), and every input nh_solve returns is clamped to u_last +- R dt.
 * Without it the runtime compiles exactly as before. */
#ifndef NH_RATE
#define NH_RATE 0
#endif

/* NH_INTER 1 (set by <name>.c for a spec with path rows and mpc.path_between_samples):
 * the path rows also at the RK4 substep states inside every interval, ni rows
 * g_k(z_hat_k, u_hat_k) per stage k = 0..H-1 (ocp.py <name>_ipath), their multipliers in mg
 * after all other rows.  Without it the runtime compiles exactly as before. */
#ifndef NH_INTER
#define NH_INTER 0
#endif

/* NH_OBS 1 (set by <name>.c for a spec with `obstacles:`, issue 34): run-time polygon
 * obstacles (nh_obstacles.h, sized by NH_OBS_MAX and NH_OBS_MAX_V) and no rows per stage
 * k = 0..H-1 that keep the footprint's convex hulls off the nearest of their convex pieces
 * at the evaluated times of interval k (ocp: <name>_orows, emit/obstacles.py): mixed rows of
 * x_k and u_k, n . v - c - clearance >= 0 with this step's lines (n, c) (nh_obs_lines), their
 * multipliers in mg after the intersample rows'.  Without it the runtime compiles exactly as
 * before. */
#ifndef NH_OBS
#define NH_OBS 0
#endif
/* the mixed rows of stage k's x_k and u_k: the intersample rows, then the obstacle rows */
#define NH_MIXED (NH_INTER || NH_OBS)

/* signatures of CasADi-generated code with casadi_int = int, casadi_real = double */
typedef int (*nh_eval_fn)(const double **arg, double **res, int *iw, double *w, int mem);
typedef int (*nh_work_fn)(int *sz_arg, int *sz_res, int *sz_iw, int *sz_w);
typedef const int *(*nh_sparsity_fn)(int i);

typedef struct {
    nh_eval_fn eval;
    nh_work_fn work;
    nh_sparsity_fn sparsity_out;
} nh_function;

typedef struct {
    int nx, nu, H;
    double dt;
    const double *lbu, *ubu, *setpoint;
    const double *state_weights;  /* q_i of eq:MPC_cost: the defaults (nh_set_weights) */
    const double *input_weights, *input_exponents;  /* r_j, f_j of eq:MPC_cost */
    const int *r_deg, *s_deg; /* dilation degrees of z (nx) and u (nu) */
    double degree;            /* of the stage cost (scaling.py): l(delta_lambda) = lambda^degree l */
    int nc;                   /* path rows c(x) on x_1..x_H: state_bounds, path_constraints,
                               * then ndr rows that keep plans inside the domain (domain.py) */
    int ndr;
    const double *lbx, *ubx;  /* their bounds (nc; +-1e20 where a side is unbounded) */
    const double *lbc, *ubc;  /* the bounds a measured state is checked against: lbx, ubx
                               * widened by the path constraints' margins (the plan keeps a
                               * back-off, the plant may use it; == lbx, ubx without margins) */
    int nd;                   /* domain margins (domain.py) */
    nh_function F, l, l_grad, F_jac, hess, xdot, regularity;
    nh_function chart, chart_inv, path, path_jac, path_hess, domain, chart_jac;
    nh_function path_x;       /* the path rows at an absolute state (measured x, setpoint d) */
    nh_function derivs;       /* F_jac, l_grad and hess in one evaluation (ocp.py) */
    int runtime_setpoint;     /* 1: the cost depends on d, set with nh_set_setpoint */
    const int *translation;   /* nx: 1 where G(x) does not depend on the state (a position):
                               * its rounding far from the origin reaches the measured
                               * deviation only (nh_below_resolution) */
#if NH_RATE
    const double *rate;       /* nu: max |u_k - u_{k-1}| / dt per input (units per second;
                               * >= 1e20: none) */
#endif
#if NH_INTER
    int ni;                   /* intersample rows per stage: the nc path rows at each substep
                               * state inside an interval (bounds lbx, ubx of row i % nc) */
    nh_function ipath, ipath_jac, ipath_hess;
#endif
#if NH_OBS
    int no;                   /* obstacle rows per stage: ntimes * nbody * nearest lines' worth */
    int nbody, nearest, ntimes, nvert;   /* bodies (body, trailers), slots per body, times per
                               * interval, hull vertices of all bodies */
    const int *body_nv;       /* hull vertices per body */
    int ipos[2];              /* the position states (drawing.position): the obstacles' frame
                               * is the setpoint's position */
    double margin, sag;       /* the footprint's margin; the intersample allowance (metres) */
    nh_function orows, orows_jac, orows_hess, vertices;
    int route_nodes;          /* the route search's node pool (nh_route.c; 0: no route) */
    int route_ahead;          /* route nodes between the progress and the solve's setpoint */
    const double *route_goal; /* nx: how far the route's first node may be from the start
                               * (position: ignored, one cell; >= 1e20: free, e.g. the
                               * steering angle; nh_route.c searches from the goal back) */
#endif
} nh_model;

typedef struct {
    int max_iter;
    double tol;
    double max_time;          /* seconds of wall clock per solve */
    int print_level;
    int zero_initial_guess;   /* 1: cold start from u = 0 and no zero-plan retry */
} nh_options;

/* status codes (mirrored as <NAME>_STATUS_* in the generated header) */
enum {
    NH_OK = 0,              /* converged to tol */
    NH_ACCEPTABLE = 1,      /* converged to Ipopt's acceptable level */
    NH_MAX_ITER = 2,        /* iteration cap hit: fallback input applied */
    NH_TIMEOUT = 3,         /* max_time exceeded: fallback input applied */
    NH_SOLVER_FAILURE = 4,  /* any other Ipopt failure: fallback input applied */
    NH_INVALID_INPUT = 5,   /* NaN/Inf/|x|, |x - d| > 1e12, outside the domain or its margin (the domain's
                             * path rows): u = 0 (clipped), no solve */
    /* 6 is not used (was "no memory": create returns NULL instead) */
    NH_INVALID_SETPOINT = 7,/* set_setpoint: d not finite, not regular, outside the domain or bounds */
    NH_STATE_OUT_OF_BOUNDS = 8 /* the measured state violates state_bounds or path_constraints,
                                * or its footprint overlaps an obstacle: u = 0, warm start kept */
};

#define NH_TINY_SCALE 1e-200
#define NH_TINY_RHO 1e-50      /* homogeneous norm below which x counts as the setpoint */
#define NH_DOMAIN_TOL 1e-9     /* smallest admissible domain margin (domain.py DOMAIN_TOL) */
#define NH_RES_TOL 1e-3        /* rounding of x and of one interval's increments seen in z_hat
                                * above this: x equals d to floating-point resolution (u = 0,
                                * ok); measured in bench/backends/README.md */
#define NH_RES_INCR 1.6e4      /* weight of the increments' rounding: the dynamics must be
                                * consistent to ~1e-6 (16 roundings in the RK4 stages) for the
                                * solver, the state itself only to ~1e-3 */
#ifndef NH_RES_MEAS
#define NH_RES_MEAS 1e-2       /* the measured deviation's rounding (a translation state's)
                                * above this share of |z_i| (weight > 1): z_i counts as 0 */
#endif
#define NH_BOUND_TOL 1e-3      /* relative slack of a path row for a measured state (nh_bound_tol) */
#define NH_ZERO_PLAN 1e-8      /* |u_hat| below which a plan counts as standing still */
#ifndef NH_STILL_REL
#define NH_STILL_REL 1e-3      /* a converged plan whose value is within this fraction of
                                * standing still's is a stand-still KKT point: solved again from
                                * the cold guesses 0 and 1, the better kept (bench/warm_steps/README.md) */
#endif
#ifndef NH_WARM_FAIL_COLD
#define NH_WARM_FAIL_COLD 1    /* a failed warm solve is solved again cold (issue 21) */
#endif
#ifndef NH_STILL_GUESSES
#define NH_STILL_GUESSES 6     /* cold guess variants the stand-still retry tries (0..N-1) */
#endif
#ifndef NH_RELAX_TOL
#define NH_RELAX_TOL 1e-6      /* a cold solve that failed is run once more to this KKT
                                * tolerance (0: never; issue 21, bench/roa/README.md) */
#endif
#ifndef NH_ESCAPE_STEPS
#define NH_ESCAPE_STEPS 20     /* stand-still escape (tailored cost only; 0: never): when the
                                * stand-still retry finds nothing better, the next this many
                                * solves raise the weight of the cost term that standing still
                                * pays most by NH_ESCAPE_GAIN (issue 21, bench/roa/README.md) */
#endif
#ifndef NH_ESCAPE_GAIN
#define NH_ESCAPE_GAIN 1e4
#endif
/* |x_i|, |d_i| and |x_i - d_i| above this are refused (statuses 5, 7): a double there
 * resolves only 1.2e-4 (its ulp at 1e12), a tenth of the 1e-3 a vehicle parks to; below it
 * any site's own frame (UTM northing 5e6 m, 1e10 m) is a state: the NLP only ever sees the
 * deviation x - d, taken first in double precision (issue 34, item 5) */
#define NH_MAX_ABS_STATE 1e12
#define NH_REGULAR_TOL 1e-6

#endif
