"""The compiled controller's scaled NLP in CasADi-Python: the one builder of bench/.

The same NLP as the generated controller (issue 10's dilation-scaled privileged
coordinates), built from the same CasADi stage functions (``<name>_F``, ``<name>_l`` and
``<name>_chart`` of ``nhmpc_codegen.emit.ocp.stage_functions``):

* variables  w = [z_hat_0, u_hat_0, z_hat_1, ..., u_hat_{H-1}, z_hat_H]  (FATROP's stage order)
* g          z_hat_0 - z_hat(x_0) = 0,  z_hat_{k+1} - F(z_hat_k, u_hat_k; d, rho) = 0
* objective  sum_k l(z_hat_k, u_hat_k; d, rho) / scale,  scale = H l(z_hat_0, 0)
* bounds     lbu / rho^s <= u_hat_k <= ubu / rho^s
* rho        max_i |z_i(x_0)|^(1/r_i), z = chart(x_0 - d; rho = 1)   (nh_choose_rho)
* cold guess the runtime's nh_cold_guess (variant 0), rolled out through F
* warm guess the previous solution shifted by one interval and re-dilated by the ratio
  of the scales (nh_shift_guess); multipliers shifted and rescaled the same way and
  passed as lam_g0 / lam_x0.

Which solver solves it is the caller's: ``solvers(nlp) -> (cold, warm)`` returns two
``nlpsol`` instances over the NLP dict (CasADi fixes options at construction).  Its users:
bench/backends/fatrop_anchor.py (``nlpsol('fatrop')``, the anchor of the Riccati vs Ipopt benchmark)
and bench/closed_loop/casadi_ref.py (``nlpsol('ipopt')`` with the ipopt backend's options, the reference
of ``make bench``'s closed-loop section).

Not replicated: the zero-plan retry, the fallback and the anytime rule, the floating-point
resolution guard, state bounds (the seed vehicles have none).  Times: wall clock around the
nlpsol call alone (the guess construction in Python excluded; CasADi's call overhead
included).
"""
from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from nhmpc_codegen.emit.ocp import parameter_size, parameters


class ScaledNLP:
    """``solve(x) -> (u, info)`` on the scaled NLP with the solvers ``solvers(nlp)`` returns
    (cold, warm); ``reset()`` forgets the plan.  ``stage_functions`` is
    nhmpc_codegen.emit.ocp.stage_functions (or another tree's, bench/backends/scaled_backends.py)."""

    def __init__(self, spec, cost, stage_functions, solvers):
        f = {g.name()[len(spec.name) + 1:]: g for g in stage_functions(spec, cost)}
        self.f = f
        self.cost = cost
        nx, nu, H = spec.n_x, spec.n_u, spec.mpc.horizon
        self.nx, self.nu, self.H, self.nb = nx, nu, H, nx + nu
        self.r = np.array([int(v) for v in cost.chart.r], float)
        self.s = np.array([int(v) for v in cost.chart.s], float)
        self.deg = float(cost.degree)
        self.d = np.array(spec.setpoint_float, float)
        self.bounds = np.array(spec.input_bounds, float)
        self.dt = float(spec.mpc.sampling_time)
        self.qw, self.qe = [float(v) for v in cost.input_weights], [float(v) for v in cost.input_exponents]
        npar = parameter_size(nx, nu)
        P = ca.MX.sym("p", npar + nx + 1)
        p, z0, scale = P[:npar], P[npar:npar + nx], P[-1]
        X = [ca.MX.sym(f"x{k}", nx) for k in range(H + 1)]
        U = [ca.MX.sym(f"u{k}", nu) for k in range(H)]
        w, g, J = [], [X[0] - z0], 0
        for k in range(H):
            w += [X[k], U[k]]
            g.append(X[k + 1] - f["F"](X[k], U[k], p))
            J += f["l"](X[k], U[k], p)
        w.append(X[H])
        nlp = {"x": ca.vertcat(*w), "p": P, "f": J / scale, "g": ca.vertcat(*g)}
        self.cold, self.warm = solvers(nlp)
        self.reset()

    def reset(self):
        self.prev = None

    def solve(self, x):
        nx, nu, H, nb = self.nx, self.nu, self.H, self.nb
        xi = np.asarray(x, float) - self.d
        zc = np.array(self.f["chart"](xi, parameters(self.d, 1.0, self.cost))).ravel()
        rho = max(abs(zc[i]) ** (1.0 / self.r[i]) for i in range(nx))
        if not rho > 0:
            return np.zeros(nu), {"status": 0, "iterations": 0, "t": 0.0, "skipped": True}
        pp = parameters(self.d, rho, self.cost)
        zh0 = np.array(self.f["chart"](xi, pp)).ravel()
        l0 = float(self.f["l"](zh0, np.zeros(nu), pp))
        scale = max(l0 * H, 1e-200)
        lbu, ubu = self.bounds[:, 0] / rho ** self.s, self.bounds[:, 1] / rho ** self.s
        lbw = np.r_[np.tile(np.r_[[-np.inf] * nx, lbu], H), [-np.inf] * nx]
        ubw = np.r_[np.tile(np.r_[[np.inf] * nx, ubu], H), [np.inf] * nx]
        arg = dict(p=np.r_[pp, zh0, scale], lbx=lbw, ubx=ubw, lbg=0, ubg=0)
        if self.prev is None:
            wg, xk = [], zh0
            for k in range(H):
                uk = []
                for j in range(nu):
                    bound = min(ubu[j], -lbu[j])
                    a = (l0 / (self.dt * self.qw[j])) ** (1.0 / self.qe[j])
                    a = a if a < 0.3 * bound else 0.3 * bound
                    uk.append(a * math.cos((j + 1) * 2 * math.pi * k / H + 1.3 * j))
                wg += list(xk) + uk
                xk = np.array(self.f["F"](xk, uk, pp)).ravel()
            arg["x0"] = np.array(wg + list(xk))
            S = self.cold
        else:
            wp, lg, lx, rp, sp = self.prev
            q, sr = rp / rho, sp / scale
            blocks = wp[:H * nb].reshape(H, nb).copy()
            xH = wp[H * nb:] * q ** self.r
            blocks[:, :nx] *= q ** self.r
            blocks[:, nx:] *= q ** self.s
            wg = np.r_[np.vstack([blocks[1:], np.r_[xH, np.zeros(nu)]]).ravel(), xH]
            wg[:nx] = zh0
            wg[nx:nx + nu] = np.clip(wg[nx:nx + nu], lbu, ubu)
            lz, lu = sr * q ** (self.deg - self.r), sr * q ** (self.deg - self.s)
            arg["x0"] = wg
            arg["lam_g0"] = np.r_[lg[:nx], lg[2 * nx:], np.zeros(nx)] * np.tile(lz, H + 1)
            arg["lam_x0"] = np.r_[lx[nb:], np.zeros(nb)] * np.r_[np.tile(np.r_[np.zeros(nx), lu], H),
                                                                 np.zeros(nx)]
            S = self.warm
        t0 = time.perf_counter()
        sol = S(**arg)
        t = time.perf_counter() - t0
        st = S.stats()
        w = np.array(sol["x"]).ravel()
        ok = bool(st["success"]) and np.all(np.isfinite(w))
        if ok:
            self.prev = (w, np.array(sol["lam_g"]).ravel(), np.array(sol["lam_x"]).ravel(), rho, scale)
        u = w[nx:nx + nu] * rho ** self.s
        return u, {"status": 0 if ok else 4, "iterations": int(st["iter_count"]),
                   "t": t, "skipped": False, "value": float(sol["f"]) * scale * rho ** self.deg,
                   "return_status": str(st.get("return_status"))}
