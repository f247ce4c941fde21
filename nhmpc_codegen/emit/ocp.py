"""Stage-wise CasADi functions of the discretized OCP eq:mpc_optprob_specific.

Zero-order hold on u, RK4 with ``spec.mpc.substeps`` steps per sampling interval
on the true dynamics x' = G(x) u, stage objective l(x, u) * dt with the stage
cost of eq:MPC_cost (see :class:`nhmpc_codegen.cost.StageCost`).

Only *stage* functions are built (their size does not depend on the horizon);
the C runtime assembles the multiple-shooting NLP from them:

    (variables are the dilation-scaled privileged coordinates of scaling.py:
     z_hat = delta_{1/rho} z(x; d), u_hat = u / rho^s; p = [d; rho; q; r] per solve, with the
     weights q_i, r_j of eq:MPC_cost as run-time parameters: <name>_set_weights, no rebuild)
    <name>_F(zh, uh, p)          -> zh_next = delta_{1/rho} z(F(x(delta_rho zh), rho^s uh))
    <name>_l(zh, uh, p)          -> l(x, u; d) * dt / rho^degree (tailored: l(zh, uh) * dt)
    <name>_l_grad(zh, uh, p)     -> [dl/dzh, dl/duh]      (dense, length nx+nu)
    <name>_F_jac(zh, uh, p)      -> dF/dzh, dF/duh
    <name>_stage_hess(zh, uh, lam, sigma, p)
                                 -> tril(Hessian wrt [zh; uh] of sigma*l - lam^T F)
    <name>_stage_derivs(zh, uh, lam, sigma, p) -> F_jac, l_grad and stage_hess in one call
    <name>_chart(xi, p)          -> zh(x - d)             (scaled privileged coordinates)
    <name>_chart_inv(zh, p)      -> xi = x - d            (the exact polynomial inverse)
    <name>_chart_jac(p)          -> dz/dxi at xi = 0      (dense nx x nx, resolution guard)
    <name>_path(zh, p)           -> c                     (state_bounds' states, path_constraints, domain rows)
    <name>_path_x(x)             -> c                     (the same rows at an absolute state)
    <name>_path_jac(zh, p), <name>_path_hess(zh, nuc, p)  (dc/dzh, tril Hessian of nuc^T c)
    <name>_ipath(zh, uh, p)      -> g: the path rows at the substep states 1..m-1 of the
                                  interval from zh with uh (only the middle one, m // 2, with
                                  mpc.path_between_samples: midpoint; only with path rows and
                                  m > 1; intersample_rows(spec, nc) of them)
    <name>_ipath_jac(zh, uh, p), <name>_ipath_hess(zh, uh, nug, p)
                                 (dg/dzh, dg/duh; tril Hessian wrt [zh; uh] of nug^T g)
    <name>_xdot(x, u)            -> G(x) u                (for the plant of the demo; with
                                  `actuators:` the extended system f0(x) + G u, issue 36)
    <name>_regularity(d)         -> det A^T(d)            (run-time setpoints: valid if != 0)
    <name>_domain(x)             -> margins, > 0 where G is finite (domain.py)
    <name>_orows, _orows_jac, _orows_hess, _vertices
                                 (the obstacle rows of `obstacles:`: emit/obstacles.py)
    <name>_est_step(x, u, h)     -> x_next, dx_next/dx    (one RK4 step and its Jacobian, dense:
                                  the state estimator's prediction; only with a spec `noise:`)
"""
from __future__ import annotations

import math
from typing import Mapping

import casadi as ca
import sympy as sp

from ..derive.cost import power_term

# ----------------------------------------------------------------------------- translators
_CA_FUNCS = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.sinh: ca.sinh,
             sp.cosh: ca.cosh, sp.tanh: ca.tanh, sp.exp: ca.exp, sp.log: ca.log}


class TranslationError(ValueError):
    pass


def to_casadi(expr: sp.Expr, symbols: Mapping[str, ca.SX]) -> ca.SX:
    """Whitelisted SymPy -> CasADi SX translation (tree walk, no string eval)."""
    return _walk(sp.sympify(expr), symbols, _CA_FUNCS, ca.fabs, ca.sqrt)


def _walk(e, syms, funcs, fabs, sqrt):
    rec = lambda a: _walk(a, syms, funcs, fabs, sqrt)  # noqa: E731
    if e.is_Symbol:
        if e.name not in syms:
            raise TranslationError(f"unknown symbol '{e.name}'")
        return syms[e.name]
    if e.is_number and not e.free_symbols:
        v = complex(e.evalf(30))
        if v.imag != 0 or not math.isfinite(v.real):
            raise TranslationError(f"constant {e} is not a finite real number")
        return v.real
    if isinstance(e, sp.Add):
        out = rec(e.args[0])
        for a in e.args[1:]:
            out = out + rec(a)
        return out
    if isinstance(e, sp.Mul):
        out = rec(e.args[0])
        for a in e.args[1:]:
            out = out * rec(a)
        return out
    if isinstance(e, sp.Pow):
        base, ex = e.args
        if ex == sp.Rational(1, 2):
            return sqrt(rec(base))
        if ex.is_Integer:
            return rec(base) ** int(ex)
        if ex.is_number:
            return rec(base) ** float(ex)
        return rec(base) ** rec(ex)
    if isinstance(e, sp.Abs):
        return fabs(rec(e.args[0]))
    f = funcs.get(e.func)
    if f is not None and len(e.args) == 1:
        return f(rec(e.args[0]))
    raise TranslationError(f"unsupported expression node '{e.func.__name__}'")


# ----------------------------------------------------------------------------- OCP pieces
def _dilate(v, rho, degrees):
    return ca.vertcat(*[v[i] * rho ** int(k) for i, k in enumerate(degrees)])


def _undilate(v, rho, degrees):
    return ca.vertcat(*[v[i] / rho ** int(k) for i, k in enumerate(degrees)])


def parameter_size(nx: int, nu: int) -> int:
    """Length of p = [d; rho; q; r], the last argument of the stage functions."""
    return 2 * nx + 1 + nu


def parameters(d, rho, cost) -> list:
    """p = [d; rho; q; r] for the stage functions, with the weights of ``cost``."""
    return [float(v) for v in d] + [float(rho)] + [float(v) for v in cost.state_weights] + \
        [float(v) for v in cost.input_weights]


def vehicle_xdot(spec, xs: Mapping[str, ca.SX], u: ca.SX) -> ca.SX:
    """x' = G(x) u, plus the drift f0(x) of the extended system of `actuators:` (issue 36,
    derive/actuators.py), as CasADi SX in the states ``xs`` (name -> SX) and inputs ``u``."""
    G = spec.G
    xdot = ca.vertcat(*[sum((to_casadi(G[i, j], xs) * u[j] for j in range(spec.n_u)), ca.SX(0))
                        for i in range(spec.n_x)])
    drift = getattr(spec, "drift", ())
    if drift:
        xdot = ca.vertcat(*[to_casadi(f0, xs) for f0 in drift]) + xdot
    return xdot


def stage_functions(spec, cost) -> list:
    """The CasADi stage functions (see module docstring), all named ``<name>_*``; ``cost`` is
    design.derive's, which carries the dilation chart and the vehicle's domain it derived."""
    nx, nu, name = spec.n_x, spec.n_u, spec.name
    chart = cost.chart
    if chart is None:
        raise TranslationError("the stage cost carries no dilation chart (use design.derive)")
    if cost.domain is None:
        raise TranslationError("the stage cost carries no vehicle domain (use design.derive)")
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    xs = {s: x[i] for i, s in enumerate(spec.states)}

    xdot = vehicle_xdot(spec, xs, u)
    f_cont = ca.Function(f"{name}_xdot", [x, u], [xdot], ["x", "u"], ["xdot"])

    # Per-solve parameter p = [d; rho; q; r]: the setpoint d, the scale rho of the dilation
    # z_hat = delta_{1/rho} z (scaling.py) and the cost weights of eq:MPC_cost; the NLP's
    # variables are z_hat and u_hat.
    zh = ca.SX.sym("zh", nx)
    uh = ca.SX.sym("uh", nu)
    p = ca.SX.sym("p", parameter_size(nx, nu))
    d, rho = p[:nx], p[nx]
    qw, rw = p[nx + 1:2 * nx + 1], p[2 * nx + 1:]
    dnames = {q.name: d[i] for i, q in enumerate(spec.setpoint) if isinstance(q, sp.Symbol)}
    A = ca.SX(nx, nx)
    Ainv = ca.SX(nx, nx)
    for i in range(nx):
        for j in range(nx):
            A[i, j] = to_casadi(chart.A_T[i, j], dnames)
            Ainv[i, j] = to_casadi(chart.A_T_inv[i, j], dnames)
    ymap = lambda v: {**dnames, **{s.name: v[i] for i, s in enumerate(chart.y_symbols)}}  # noqa: E731
    zmap = lambda v: {**dnames, **{s.name: v[i] for i, s in enumerate(chart.z_symbols)}}  # noqa: E731

    def y_of_z(z):
        return ca.vertcat(*[to_casadi(e, zmap(z)) for e in chart.y_of_z])

    def z_of_y(y):
        return ca.vertcat(*[to_casadi(e, ymap(y)) for e in chart.z_of_y])

    zs = _dilate(zh, rho, chart.r)                  # z = delta_rho z_hat
    us = _dilate(uh, rho, chart.s)
    y = y_of_z(zs)
    xi = ca.mtimes(A, y)                            # deviation x - d (eq:Trafo1Bellaiche)

    dt = float(spec.mpc.sampling_time)
    m = int(spec.mpc.substeps)
    h = dt / m
    dxi = ca.SX.zeros(nx)
    substates = []      # xi at the substeps 1..m-1 inside the interval (the intersample rows)
    for j in range(m):  # RK4 on xi' = G(d + xi) u with zero-order hold input, as increments
        xn = xi + dxi
        k1 = f_cont(d + xn, us)
        k2 = f_cont(d + xn + h / 2 * k1, us)
        k3 = f_cont(d + xn + h / 2 * k2, us)
        k4 = f_cont(d + xn + h * k3, us)
        dxi = dxi + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if j < m - 1:
            substates.append(xi + dxi)
    # z_{k+1} = z(F(x(z_k), u_k)): the increment is mapped by A^{-T}, so y keeps the
    # digits of the current state exactly (no round trip x -> y for the O(rho^{r_i}) parts)
    y_next = y + ca.mtimes(Ainv, dxi)
    zh_next = _undilate(z_of_y(y_next), rho, chart.r)
    F = ca.Function(f"{name}_F", [zh, uh, p], [zh_next], ["zh", "uh", "p"], ["zh_next"])

    # stage objective of eq:mpc_optprob_specific divided by rho^degree: for the tailored
    # cost eq:MPC_cost this is exactly the same cost in the hats (homogeneity)
    if cost.type == "tailored":
        zsym = [sp.Symbol(f"__zh{i}", real=True) for i in range(nx)]
        usym = [sp.Symbol(f"__uh{j}", real=True) for j in range(nu)]
        ell = (sum((qw[i] * to_casadi(power_term(c, e), {c.name: zh[i]})
                    for i, (c, e) in enumerate(zip(zsym, cost.state_exponents))), ca.SX(0))
               + sum((rw[j] * to_casadi(power_term(c, f), {c.name: uh[j]})
                      for j, (c, f) in enumerate(zip(usym, cost.input_exponents))), ca.SX(0))) * dt
    else:   # quadratic baseline: (x-d)^T Q (x-d) + u^T R u, divided by rho^2
        ell = (sum(qw[i] * xi[i] ** 2 for i in range(nx))
               + sum(rw[j] * us[j] ** 2 for j in range(nu))) * dt / rho ** 2
    L = ca.Function(f"{name}_l", [zh, uh, p], [ell], ["zh", "uh", "p"], ["l"])
    w = ca.vertcat(zh, uh)
    grad = ca.densify(ca.gradient(ell, w))
    Lg = ca.Function(f"{name}_l_grad", [zh, uh, p], [grad], ["zh", "uh", "p"], ["grad"])
    Fj = ca.Function(f"{name}_F_jac", [zh, uh, p], [ca.jacobian(zh_next, zh), ca.jacobian(zh_next, uh)],
                     ["zh", "uh", "p"], ["F_zh", "F_uh"])
    lam = ca.SX.sym("lam", nx)
    sigma = ca.SX.sym("sigma")
    lag = sigma * ell - ca.dot(lam, zh_next)
    hess = ca.tril(ca.hessian(lag, w)[0])
    Hs = ca.Function(f"{name}_stage_hess", [zh, uh, lam, sigma, p], [hess],
                     ["zh", "uh", "lam", "sigma", "p"], ["hess"])
    # the same derivatives in one function: the Riccati backend needs all of them at every
    # iterate, and one evaluation shares the sines, cosines and RK4 stages (CSE) that the
    # three separate ones recompute (bench/warm_steps/README.md, "Fused stage derivatives")
    Dv = ca.Function(f"{name}_stage_derivs", [zh, uh, lam, sigma, p],
                     [ca.jacobian(zh_next, zh), ca.jacobian(zh_next, uh), grad, hess],
                     ["zh", "uh", "lam", "sigma", "p"], ["F_zh", "F_uh", "grad", "hess"],
                     {"cse": True})

    # chart and its inverse (scaled): z_hat(xi) and xi(z_hat)
    xi_in = ca.SX.sym("xi", nx)
    Zc = ca.Function(f"{name}_chart", [xi_in, p],
                     [_undilate(z_of_y(ca.mtimes(Ainv, xi_in)), rho, chart.r)], ["xi", "p"], ["zh"])
    Xc = ca.Function(f"{name}_chart_inv", [zh, p], [xi], ["zh", "p"], ["xi"])
    # dz/dxi at the setpoint (rho = 1): how rounding of the absolute state reaches z (runtime's
    # floating-point resolution guard)
    zc = z_of_y(ca.mtimes(Ainv, xi_in))
    Jc = ca.Function(f"{name}_chart_jac", [p], [ca.densify(ca.substitute(ca.jacobian(zc, xi_in), xi_in,
                                                                         ca.SX.zeros(nx)))],
                     ["p"], ["dz_dxi"])

    # path constraints c(x) (eq:mpc_optprob_specific): the bounded states x_b (state_bounds),
    # the spec's path_constraints g(x), then the domain's rows (domain.py: a plan stays on the
    # setpoint's side of every singular set), all imposed in the scaled coordinates through
    # the exact inverse chart x = d + xi(z_hat); path_x is the same rows at an absolute state
    # (the runtime checks the measured state and a run-time setpoint with it)
    dom = cost.domain

    def rows(xa):
        xm = {s: xa[i] for i, s in enumerate(spec.states)}
        return [xa[i] for i in spec.bounded_states] + \
            [to_casadi(pc.expr, xm) for pc in spec.path_constraints] + \
            [to_casadi(g, xm) for g, _ in dom.rows]
    nc = len(spec.bounded_states) + len(spec.path_constraints) + len(dom.rows)
    c = ca.vertcat(*rows(d + xi)) if nc else ca.SX(0, 1)
    nuc = ca.SX.sym("nuc", nc)
    Pc = ca.Function(f"{name}_path", [zh, p], [c], ["zh", "p"], ["c"])
    Pj = ca.Function(f"{name}_path_jac", [zh, p], [ca.jacobian(c, zh)], ["zh", "p"], ["C"])
    Ph = ca.Function(f"{name}_path_hess", [zh, nuc, p],
                     [ca.tril(ca.hessian(ca.dot(nuc, c), zh)[0]) if nc else ca.SX(nx, nx)],
                     ["zh", "nuc", "p"], ["hess"])
    Px = ca.Function(f"{name}_path_x", [x], [ca.vertcat(*rows(x)) if nc else ca.SX(1, 1)],
                     ["x"], ["c"])

    # the same rows between the sampling instants (issue 21): at the RK4 substep states
    # x = d + xi + dxi_j, j = 1..m-1, of the interval that starts at x_k with input u_k, so
    # rows c(Phi_j(x_k, u_k)) of stage k's state AND input (x_{k+1} = Phi_m has its own rows
    # above); only when there are path rows, m > 1 and mpc.path_between_samples
    ni = intersample_rows(spec, nc)
    inter = []
    if ni:
        g = ca.vertcat(*[r for j in intersample_substeps(spec) for r in rows(d + substates[j - 1])])
        nug = ca.SX.sym("nug", ni)
        inter = [ca.Function(f"{name}_ipath", [zh, uh, p], [g], ["zh", "uh", "p"], ["g"]),
                 ca.Function(f"{name}_ipath_jac", [zh, uh, p],
                             [ca.jacobian(g, zh), ca.jacobian(g, uh)], ["zh", "uh", "p"],
                             ["G_zh", "G_uh"], {"cse": True}),
                 ca.Function(f"{name}_ipath_hess", [zh, uh, nug, p],
                             [ca.tril(ca.hessian(ca.dot(nug, g), w)[0])],
                             ["zh", "uh", "nug", "p"], ["hess"], {"cse": True})]

    # det A^T(d): a run-time setpoint is accepted only where the adapted frame is a basis
    dd = ca.SX.sym("d", nx)
    ds = {q.name: dd[i] for i, q in enumerate(spec.setpoint) if isinstance(q, sp.Symbol)}
    reg = ca.Function(f"{name}_regularity", [dd], [ca.SX(to_casadi(sp.sympify(cost.regularity), ds))],
                      ["d"], ["det"])
    # the vehicle's domain (domain.py, derived once in design.derive): margins > 0 where G(x)
    # is finite
    margins = [to_casadi(mg, xs) for mg in dom.margins] or [ca.SX(1.0)]
    Dm = ca.Function(f"{name}_domain", [x], [ca.vertcat(*margins)], ["x"], ["margin"])
    funcs = [F, L, Lg, Fj, Hs, f_cont, reg, Zc, Xc, Pc, Pj, Ph, Dm, Jc, Dv, Px] + inter
    orows = obstacle_rows(spec)       # the obstacle rows (issue 34): only with `obstacles:`
    if orows is not None:
        from . import obstacles
        funcs += obstacles.stage_functions(spec, orows, zh, uh, p, d,
                                           [xi] + substates + [xi + dxi])
    if getattr(spec, "noise", None) is not None:   # the state estimator (issue 20)
        funcs.append(estimator_step(name, x, u, f_cont))
    return funcs


def obstacle_rows(spec):
    """emit/obstacles.py's ObstacleRows of ``spec`` (None without `obstacles:`): rows at both
    ends of an interval and at its intersample_substeps."""
    from . import obstacles
    m = int(spec.mpc.substeps)
    return obstacles.design(spec, (0,) + tuple(intersample_substeps(spec)) + (m,), vehicle_xdot)


def intersample_substeps(spec) -> tuple:
    """The RK4 substeps j (1..m-1) of an interval whose states get the path rows: all of
    them with mpc.path_between_samples true, the one nearest the middle (j = m // 2) with
    "midpoint", none with false or with one substep."""
    m = int(spec.mpc.substeps)
    mode = getattr(spec.mpc, "path_between_samples", False)
    if m < 2 or not mode:
        return ()
    return (m // 2,) if mode == "midpoint" else tuple(range(1, m))


def intersample_rows(spec, nc: int) -> int:
    """Rows per stage of <name>_ipath: the nc path rows at each substep state of
    intersample_substeps (0 without path rows, with one substep, or with
    mpc.path_between_samples false)."""
    return nc * len(intersample_substeps(spec)) if nc > 0 else 0


def estimator_step(name: str, x, u, f_cont) -> ca.Function:
    """<name>_est_step(x, u, h) -> (x_next, A = dx_next/dx): one RK4 step of length h on
    x' = G(x) u (the arithmetic of the runtime's nh_rk4), A dense (column-major), for the
    prediction of the extended Kalman filter of a spec with `noise:`."""
    h = ca.SX.sym("h")
    k1 = f_cont(x, u)
    k2 = f_cont(x + h / 2 * k1, u)
    k3 = f_cont(x + h / 2 * k2, u)
    k4 = f_cont(x + h * k3, u)
    xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function(f"{name}_est_step", [x, u, h], [xn, ca.densify(ca.jacobian(xn, x))],
                       ["x", "u", "h"], ["x_next", "A"])
