"""Stage-wise CasADi functions of the discretized OCP eq:mpc_optprob_specific.

Zero-order hold on u, RK4 with ``spec.mpc.substeps`` steps per sampling interval
on the true dynamics x' = G(x) u, stage objective l(x, u) * dt with the stage
cost of eq:MPC_cost (see :class:`nhmpc_codegen.cost.StageCost`).

Only *stage* functions are built (their size does not depend on the horizon);
the C runtime assembles the multiple-shooting NLP from them:

    (states are deviations xi = x - d from the setpoint d)
    <name>_F(xi, u, d)           -> xi_next               (RK4 over one interval)
    <name>_l(xi, u, d)           -> l(d + xi, u; d) * dt
    <name>_l_grad(xi, u, d)      -> [dl/dxi, dl/du] * dt  (dense, length nx+nu)
    <name>_F_jac(xi, u, d)       -> dF/dxi, dF/du
    <name>_stage_hess(xi, u, lam, sigma, d)
                                 -> tril(Hessian wrt [xi; u] of sigma*l*dt - lam^T F)
    <name>_xdot(x, u)            -> G(x) u                (for the plant of the demo)
    <name>_regularity(d)         -> det A^T(d)            (run-time setpoints: valid if != 0)
"""
from __future__ import annotations

import math
from typing import Callable, Mapping

import casadi as ca
import sympy as sp

# ----------------------------------------------------------------------------- translators
_CA_FUNCS = {sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.sinh: ca.sinh,
             sp.cosh: ca.cosh, sp.tanh: ca.tanh, sp.exp: ca.exp, sp.log: ca.log}
_MATH_FUNCS = {sp.sin: math.sin, sp.cos: math.cos, sp.tan: math.tan, sp.sinh: math.sinh,
               sp.cosh: math.cosh, sp.tanh: math.tanh, sp.exp: math.exp, sp.log: math.log}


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


def to_callable(expr: sp.Expr, names: tuple) -> Callable:
    """Compile a SymPy expression into a float closure f(*values) by walking the tree once."""
    e = sp.sympify(expr)
    return _closure(e, {n: i for i, n in enumerate(names)})


def _closure(e, idx):
    rec = lambda a: _closure(a, idx)  # noqa: E731
    if e.is_Symbol:
        if e.name not in idx:
            raise TranslationError(f"unknown symbol '{e.name}'")
        i = idx[e.name]
        return lambda v: v[i]
    if e.is_number and not e.free_symbols:
        c = float(e)
        return lambda v: c
    if isinstance(e, (sp.Add, sp.Mul)):
        parts = [rec(a) for a in e.args]
        if isinstance(e, sp.Add):
            return lambda v: math.fsum(p(v) for p in parts)
        def mul(v):
            out = 1.0
            for p in parts:
                out *= p(v)
            return out
        return mul
    if isinstance(e, sp.Pow):
        b, x = rec(e.args[0]), rec(e.args[1])
        return lambda v: b(v) ** x(v)
    if isinstance(e, sp.Abs):
        a = rec(e.args[0])
        return lambda v: abs(a(v))
    f = _MATH_FUNCS.get(e.func)
    if f is not None and len(e.args) == 1:
        a = rec(e.args[0])
        return lambda v: f(a(v))
    if e.func == sp.sqrt:
        a = rec(e.args[0])
        return lambda v: math.sqrt(a(v))
    raise TranslationError(f"unsupported expression node '{e.func.__name__}'")


# ----------------------------------------------------------------------------- OCP pieces
def stage_functions(spec, cost) -> list:
    """The CasADi stage functions (see module docstring), all named ``<name>_*``."""
    nx, nu, name = spec.n_x, spec.n_u, spec.name
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    xs = {s: x[i] for i, s in enumerate(spec.states)}
    us = {s: u[j] for j, s in enumerate(spec.inputs)}

    G = spec.G
    xdot = ca.vertcat(*[sum((to_casadi(G[i, j], xs) * u[j] for j in range(nu)), ca.SX(0))
                        for i in range(nx)])
    f_cont = ca.Function(f"{name}_xdot", [x, u], [xdot], ["x", "u"], ["xdot"])

    # The NLP's states are deviations xi = x - d from the setpoint d (an input of every
    # function): near a setpoint d != 0 absolute states would leave only ~1e-16*|d| of
    # resolution for deviations whose cost terms are ~|xi|^12 (eq:MPC_cost).
    xi = ca.SX.sym("xi", nx)
    d = ca.SX.sym("d", nx)
    dt = float(spec.mpc.sampling_time)
    m = int(spec.mpc.substeps)
    h = dt / m
    xn = xi
    for _ in range(m):  # RK4 on xi' = G(d + xi) u with zero-order hold input
        k1 = f_cont(d + xn, u)
        k2 = f_cont(d + xn + h / 2 * k1, u)
        k3 = f_cont(d + xn + h / 2 * k2, u)
        k4 = f_cont(d + xn + h * k3, u)
        xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function(f"{name}_F", [xi, u, d], [xn], ["xi", "u", "d"], ["xi_next"])

    # stage objective of eq:mpc_optprob_specific: l(x, u; d) * dt with l from eq:MPC_cost,
    # written in xi: substituting x = d + xi cancels the (x_k - d_k) of z exactly (SymPy)
    dsyms = [sp.Symbol(f"__d{i}", real=True) for i in range(nx)]
    xisyms = [sp.Symbol(f"__xi{i}", real=True) for i in range(nx)]
    expr = cost.expression(spec.states, spec.inputs)
    if cost.setpoint_symbols:       # run-time setpoint: d is the functions' input
        expr = expr.subs(dict(zip(cost.setpoint_symbols, dsyms)), simultaneous=True)
        dval = dsyms
    else:                           # fixed setpoint: the runtime passes d = SETPOINT
        dval = [sp.sympify(v) for v in spec.setpoint]
    expr = expr.subs({xk: dk + ek for xk, dk, ek in zip(spec.state_symbols, dval, xisyms)},
                     simultaneous=True)
    ell = to_casadi(expr, {**{e.name: xi[i] for i, e in enumerate(xisyms)},
                           **{q.name: d[i] for i, q in enumerate(dsyms)}, **us}) * dt
    L = ca.Function(f"{name}_l", [xi, u, d], [ell], ["xi", "u", "d"], ["l"])
    w = ca.vertcat(xi, u)
    grad = ca.densify(ca.gradient(ell, w))
    Lg = ca.Function(f"{name}_l_grad", [xi, u, d], [grad], ["xi", "u", "d"], ["grad"])
    Fj = ca.Function(f"{name}_F_jac", [xi, u, d], [ca.jacobian(xn, xi), ca.jacobian(xn, u)],
                     ["xi", "u", "d"], ["F_xi", "F_u"])
    lam = ca.SX.sym("lam", nx)
    sigma = ca.SX.sym("sigma")
    lag = sigma * ell - ca.dot(lam, xn)
    hess = ca.tril(ca.hessian(lag, w)[0])
    Hs = ca.Function(f"{name}_stage_hess", [xi, u, lam, sigma, d], [hess],
                     ["xi", "u", "lam", "sigma", "d"], ["hess"])
    ds = {sym.name: d[i] for i, sym in enumerate(cost.setpoint_symbols)}
    # det A^T(d): a run-time setpoint is accepted only where the adapted frame is a basis
    reg = ca.Function(f"{name}_regularity", [d], [ca.SX(to_casadi(sp.sympify(cost.regularity), ds))],
                      ["d"], ["det"])
    return [F, L, Lg, Fj, Hs, f_cont, reg]
