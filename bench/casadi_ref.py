"""The compiled controller's NLP, rebuilt with CasADi-Python ``nlpsol('ipopt')``.

A line-by-line re-implementation of ``c_runtime/nhmpc_runtime.c`` (nh_solve) in
Python, used only as the reference of the benchmark:

* variables  w = [u_0, x_1, u_1, x_2, ..., u_{H-1}, x_H]     (block k = [u_k, x_{k+1}])
* objective  sum_k l(x_k, u_k) / scale,  l = ``<name>_l`` (includes dt)
* scale      max(l(x_0, 0) * H, 1e-200)              (nh_solve: l0 = nh_stage_cost * H)
* g_k        x_{k+1} - F(x_k, u_k) = 0               (same order as nh_eval_g)
* bounds     lbu <= u_k <= ubu, x free               (nh_create)
* x_0 and scale are NLP parameters p = [x_0; scale]
* cold guess nh_cold_guess (same smooth pattern, forward simulation through F, zero
  multipliers), warm guess nh_shift_guess (shift by one interval, u_{H-1} = 0,
  multipliers rescaled by scale_prev / scale), zero-plan retry and fallback as nh_solve.
* Ipopt options as nh_set_static_options + nh_run_ipopt (two solver instances:
  the cold one and the warm one, since CasADi fixes options at construction).

The stage functions come from ``nhmpc_codegen.ocp.stage_functions`` (F and l only);
the exact Hessian is CasADi's own AD of the assembled Lagrangian.
"""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from nhmpc_codegen.ocp import stage_functions

TINY = 1e-200  # NH_TINY_SCALE
OK, ACCEPTABLE, MAX_ITER, TIMEOUT, FAILURE = range(5)
_STATUS = {"Solve_Succeeded": OK, "Solved_To_Acceptable_Level": ACCEPTABLE,
           "Maximum_Iterations_Exceeded": MAX_ITER, "Maximum_CpuTime_Exceeded": TIMEOUT,
           "Maximum_WallTime_Exceeded": TIMEOUT}


def ipopt_options(spec, warm: bool, max_time: float, print_level: int = 0) -> dict:
    """Exactly the options nh_set_static_options + nh_run_ipopt give Ipopt."""
    tol = float(spec.solver.tol)
    o = {"max_iter": int(spec.solver.max_iter), "tol": tol,
         "acceptable_tol": tol if tol > 1e-5 else 1e-5, "acceptable_iter": 5,
         "print_level": print_level, "sb": "yes", "hessian_approximation": "exact",
         "mu_strategy": "monotone" if warm else "adaptive",
         "warm_start_init_point": "yes" if warm else "no", "mu_init": 1e-6 if warm else 0.1,
         # the runtime checks its wall-clock deadline in the intermediate callback; Ipopt
         # 3.14 has the equivalent option (generous in the benchmark anyway)
         "max_wall_time": float(max_time), "option_file_name": ""}
    if warm:
        for k in ("warm_start_bound_push", "warm_start_bound_frac", "warm_start_slack_bound_push",
                  "warm_start_slack_bound_frac", "warm_start_mult_bound_push"):
            o[k] = 1e-9
    return o


class CasadiReference:
    """``solve(x) -> (u, info)`` with the runtime's policy; ``reset()`` forgets the plan."""

    def __init__(self, spec, cost, *, expand: bool = False, max_time: float = 10.0):
        # the runtime's NLP works in deviations xi = x - d with d passed to every function;
        # bind d = the spec's setpoint and shift states in solve()
        F3, L3 = stage_functions(spec, cost)[:2]
        self.d = np.array(spec.setpoint_float, float)
        xi_, u_ = ca.SX.sym("xi", spec.n_x), ca.SX.sym("u", spec.n_u)
        F = ca.Function("F", [xi_, u_], [F3(xi_, u_, self.d)])
        L = ca.Function("L", [xi_, u_], [L3(xi_, u_, self.d)])
        self.F, self.L = F, L
        nx, nu, H = spec.n_x, spec.n_u, int(spec.mpc.horizon)
        self.nx, self.nu, self.H, self.nb = nx, nu, H, nx + nu
        self.n, self.ncon = H * (nx + nu), H * nx
        self.dt = float(spec.mpc.sampling_time)
        self.lbu = np.array([lo for lo, _ in spec.input_bounds], float)
        self.ubu = np.array([hi for _, hi in spec.input_bounds], float)
        self.r = np.array([float(v) for v in cost.input_weights])
        self.f = np.array([float(v) for v in cost.input_exponents])

        w = ca.MX.sym("w", self.n)
        p = ca.MX.sym("p", nx + 1)
        blk = ca.reshape(w, self.nb, H)            # column k = [u_k; x_{k+1}]
        U, Xn = blk[:nu, :], blk[nu:, :]
        Xk = ca.horzcat(p[:nx], Xn[:, :H - 1])      # x_0 (parameter), x_1 .. x_{H-1}
        g = ca.vec(Xn - F.map(H)(Xk, U))            # g[k*nx + i], as nh_eval_g
        obj = ca.sum2(L.map(H)(Xk, U)) / p[nx]
        nlp = {"x": w, "p": p, "f": obj, "g": g}
        common = {"print_time": False, "error_on_fail": False, "expand": expand}
        self.solvers = {warm: ca.nlpsol(f"{spec.name}_{'warm' if warm else 'cold'}", "ipopt", nlp,
                                        {**common, "ipopt": ipopt_options(spec, warm, max_time)})
                        for warm in (False, True)}
        lbx = np.full(self.n, -np.inf)
        ubx = np.full(self.n, np.inf)
        for k in range(H):
            lbx[k * self.nb:k * self.nb + nu] = self.lbu
            ubx[k * self.nb:k * self.nb + nu] = self.ubu
        self.lbx, self.ubx = lbx, ubx
        self.zg = np.zeros(self.ncon)
        self._F = F.expand() if isinstance(F, ca.Function) else F
        self.reset()

    # ------------------------------------------------------------------ runtime policy
    def reset(self):
        self.have_prev = False
        self.plan_valid = False
        self.scale_prev = 1.0
        self.pw = self.pmg = self.pmx = None

    def _Fnum(self, x, u):
        return np.asarray(self._F(x, u)).reshape(-1)

    def stage_cost(self, x, u):
        return float(self.L(x, u))

    def cold_guess(self, x0, variant: int, l0: float):
        """nh_cold_guess (l0 = l(x0, 0), dt included)."""
        H, nu, nb = self.H, self.nu, self.nb
        w = np.zeros(self.n)
        xk = np.asarray(x0, float)
        for k in range(H):
            uk = np.zeros(nu)
            for j in range(nu):
                bound = min(self.ubu[j], -self.lbu[j])
                with np.errstate(all="ignore"):
                    a = math.pow(l0 / (self.dt * self.r[j]), 1.0 / self.f[j]) if l0 >= 0 else math.nan
                ph = 6.283185307179586 * k / H
                if not (a < 0.3 * bound):
                    a = 0.3 * bound
                uk[j] = a * math.cos((j + 1) * ph + 1.3 * j + 2.1 * variant)
            xn = self._Fnum(xk, uk)
            xn = np.where(np.isfinite(xn), xn, x0)
            w[k * nb:k * nb + nu] = uk
            w[k * nb + nu:(k + 1) * nb] = xn
            xk = xn
        return w, np.zeros(self.ncon), np.zeros(self.n)

    def shift_guess(self, x0, scale):
        """nh_shift_guess (lam_x = z_U - z_L, CasADi's combined bound multiplier)."""
        H, nb, nu, nx = self.H, self.nb, self.nu, self.nx
        r = self.scale_prev / scale
        src = np.minimum(np.arange(H) + 1, H - 1)
        gw = self.pw.reshape(H, nb)[src].reshape(-1).copy()
        gmx = (self.pmx.reshape(H, nb)[src] * r).reshape(-1)
        gmg = (self.pmg.reshape(H, nx)[src] * r).reshape(-1)
        gw[(H - 1) * nb:(H - 1) * nb + nu] = np.clip(0.0, self.lbu, self.ubu)
        gw[(H - 1) * nb + nu:] = self.pw[(H - 1) * nb + nu:] if H > 1 else x0
        return gw, gmg, gmx

    def _run(self, warm, x0, scale, w, mg, mx):
        S = self.solvers[warm]
        sol = S(x0=w, p=np.concatenate([x0, [scale]]), lbx=self.lbx, ubx=self.ubx,
                lbg=self.zg, ubg=self.zg, lam_x0=mx, lam_g0=mg)
        st = S.stats()
        status = _STATUS.get(st.get("return_status"), FAILURE)
        return (status, int(st.get("iter_count", 0)), float(sol["f"]) * scale,
                np.asarray(sol["x"]).reshape(-1), np.asarray(sol["lam_g"]).reshape(-1),
                np.asarray(sol["lam_x"]).reshape(-1))

    def _plan_is_zero(self, w):
        U = w.reshape(self.H, self.nb)[:, :self.nu]
        return bool(np.all(np.abs(U) <= 1e-9 * (self.ubu - self.lbu)))

    def solve(self, x):
        t0 = time.perf_counter()
        x0 = np.asarray(x, float).reshape(-1) - self.d     # xi_0, as nh_solve
        nu = self.nu
        l0 = self.stage_cost(x0, np.zeros(nu)) * self.H
        scale = l0 if l0 > TINY else TINY
        had_prev = self.have_prev
        if had_prev:
            gw, gmg, gmx = self.shift_guess(x0, scale)
        else:
            gw, gmg, gmx = self.cold_guess(x0, 0, l0 / self.H)
        status, iters, value, w, mg, mx = self._run(had_prev, x0, scale, gw, gmg, gmx)
        retried = False
        if status != TIMEOUT and l0 > 1e3 * TINY and self._plan_is_zero(w):
            retried = True
            cw, cmg, cmx = self.cold_guess(x0, 1, l0 / self.H)
            st2, it2, v2, w2, mg2, mx2 = self._run(False, x0, scale, cw, cmg, cmx)
            iters += it2
            if st2 <= ACCEPTABLE and (status > ACCEPTABLE or v2 < value):
                status, value, w, mg, mx = st2, v2, w2, mg2, mx2
        fallback = False
        if status <= ACCEPTABLE:
            self.pw, self.pmg, self.pmx = w, mg, mx
            self.plan_valid = True
            u = np.clip(np.where(np.isfinite(w[:nu]), w[:nu], 0.0), self.lbu, self.ubu)
        else:  # nh_solve's fallback branch
            fallback = True
            had_prev = had_prev and self.plan_valid   # never apply an unconverged plan
            if not had_prev:
                if not np.all(np.isfinite(w)):
                    w, mg, mx = self.cold_guess(x0, 0, l0 / self.H)
                gw, gmg, gmx = w, mg, mx
                u = np.clip(np.zeros(nu), self.lbu, self.ubu)
            else:
                u = np.clip(np.where(np.isfinite(gw[:nu]), gw[:nu], 0.0), self.lbu, self.ubu)
            self.pw, self.pmg, self.pmx = gw, gmg, gmx
        self.have_prev = True
        self.scale_prev = scale
        return u, {"status": status, "iterations": iters, "value": value, "retried": retried,
                   "fallback": fallback, "wall_s": time.perf_counter() - t0}
