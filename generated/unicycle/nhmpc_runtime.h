/* nhmpc runtime: vehicle-independent multiple-shooting MPC core over Ipopt's C interface.
 *
 * This file and nhmpc_runtime.c are #included by the generated <name>.c, so every
 * function here is static and the only exported symbols are the vehicle-prefixed
 * <name>_* wrappers.  All state lives in one nh_solver struct (no globals).
 *
 * OCP (eq:mpc_optprob_specific, discretized with zero-order hold):
 *   variables  w = [u_0, x_1, u_1, x_2, ..., u_{H-1}, x_H]   (block k = [u_k, x_{k+1}])
 *   minimize   sum_k l(x_k, u_k) / scale         (l includes dt, eq:MPC_cost)
 *   subject to g_k = x_{k+1} - F(x_k, u_k) = 0,  lbu <= u_k <= ubu,  x_0 = measured state
 *   scale = max(l(x_0, 0) * H, NH_TINY_SCALE)    (unscaled value reported)
 */
#ifndef NHMPC_RUNTIME_H
#define NHMPC_RUNTIME_H

#include <IpStdCInterface.h>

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
    const double *input_weights, *input_exponents;  /* r_j, f_j of eq:MPC_cost */
    nh_function F, l, l_grad, F_jac, hess, xdot, regularity;
    int runtime_setpoint;     /* 1: the cost depends on d, set with nh_set_setpoint */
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
    NH_INVALID_INPUT = 5,   /* NaN/Inf/|x| > 1e6 in the state: u = 0 (clipped), Ipopt not called */
    NH_NO_MEMORY = 6,       /* allocation failed */
    NH_INVALID_SETPOINT = 7 /* set_setpoint: d not finite, not regular, or != a fixed setpoint */
};

#define NH_TINY_SCALE 1e-200
#define NH_MAX_ABS_STATE 1e6
#define NH_REGULAR_TOL 1e-6

#endif
