"""Stage 5: the tailored stage cost of eq:MPC_cost (or the quadratic baseline).

    l(z, u) = sum_i q_i |z_i|^(d/r_i) + sum_j r_j |u_j|^(d/s_j)

with (r, s) the homogeneity degrees of the nilpotent approximation and
d = 2 prod r_i by default; ``degree: minimal`` cancels common factors as the
paper does in Sec. 5.4 (see :func:`minimal_degree`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import reduce
from math import gcd

import sympy as sp

from .expressions import SpecError
from .spec import VehicleSpec


@dataclass(frozen=True)
class StageCost:
    """What the OCP needs of the cost: l(x, u) = sum q_i |c_i(x)|^e_i + sum r_j |u_j|^f_j."""
    type: str                      # 'tailored' | 'quadratic'
    coordinates: tuple             # c_i(x): privileged coordinates z(x) (tailored) or x - d (quadratic)
    state_weights: tuple           # q_i (floats)
    input_weights: tuple           # r_j (floats)
    state_exponents: tuple         # e_i (sympy Rational)
    input_exponents: tuple         # f_j (sympy Rational)
    degree: object                 # d (sympy Rational); 2 for the quadratic cost
    setpoint_symbols: tuple = ()   # run-time setpoint d (symbols in coordinates), else ()
    regularity: object = 1         # det A^T(d) for a run-time setpoint: valid where != 0
    chart: object = None           # scaling.DilationChart: the scaled coordinates the OCP uses
    domain: object = None          # domain.Domain of design.derive: the OCP's <name>_domain margins

    def expression(self, states: tuple, inputs: tuple) -> sp.Expr:
        """The stage cost as one SymPy expression in the state and input symbols."""
        u = [sp.Symbol(n, real=True) for n in inputs]
        terms = [sp.Float(q) * power_term(c, e) for q, c, e in
                 zip(self.state_weights, self.coordinates, self.state_exponents)]
        terms += [sp.Float(r) * power_term(uj, f) for r, uj, f in
                  zip(self.input_weights, u, self.input_exponents)]
        return sp.Add(*terms, evaluate=False)


def power_term(base: sp.Expr, exponent) -> sp.Expr:
    """|base|^p, written as a plain power when p is an even integer (smooth, sign-free)."""
    exponent = sp.nsimplify(exponent)
    if exponent.is_integer and int(exponent) % 2 == 0:
        return sp.Pow(base, exponent, evaluate=False)
    return sp.Pow(sp.Abs(base), exponent, evaluate=False)


def minimal_degree(r: tuple, s: tuple) -> sp.Rational:
    """The degree d behind ``degree: minimal``.

    Start from d = 2 prod r_i (eq:MPC_cost), whose exponents d/r_i, d/s_j are
    integers, and divide all exponents by their largest common divisor g > 1
    that keeps every exponent >= 3 (g = 1 if there is none) (cf. [CoronGrueneWorthmann20, Rem. 4.7] and
    Sec. 5.4: "all exponents have been divided by their greatest common
    divisor").  This reproduces the paper's exponents: unicycle (4,4,2)/(4,4),
    kinematic car and one trailer (12,12,6,4)/(12,12), two trailers
    (12,12,6,4,3)/(12,12) -- a full gcd cancellation would turn the car's into
    (6,6,3,2) and the unicycle's into (2,2,1), which the paper does not use.
    """
    d0 = 2 * reduce(lambda a, b: a * b, (sp.Integer(ri) for ri in r), sp.Integer(1))
    exps = [int(d0 / ri) for ri in r] + [int(d0 / sj) for sj in s]
    g_all = reduce(gcd, exps)
    best = 1
    for g in range(1, g_all + 1):
        if g_all % g == 0 and all(e % g == 0 and e // g >= 3 for e in exps):
            best = g
    return d0 / best


def tailored_cost(spec: VehicleSpec, z: tuple, r: tuple, s: tuple, regularity=1, chart=None,
                  domain=None) -> StageCost:
    """eq:MPC_cost in the privileged coordinates z(x) with homogeneity degrees (r, s);
    for a run-time setpoint z = z(x; d), valid where ``regularity`` (det A^T(d)) != 0."""
    if spec.cost.degree == "minimal":
        d = minimal_degree(r, s)
    else:
        d = sp.nsimplify(spec.cost.degree)
    e = tuple(sp.nsimplify(d / ri) for ri in r)
    f = tuple(sp.nsimplify(d / sj) for sj in s)
    for i, ei in enumerate(e):
        if ei < 2:
            raise SpecError("cost.degree", f"degree {d} gives exponent {ei} < 2 on z{i + 1} "
                                           f"(the OCP needs a C^2 cost; use a degree >= {2 * max(r)})")
    for j, fj in enumerate(f):
        if fj < 2:
            raise SpecError("cost.degree", f"degree {d} gives exponent {fj} < 2 on input {spec.inputs[j]} "
                                           f"(the OCP needs a C^2 cost; use a degree >= {2 * max(s)})")
    return StageCost(type="tailored", coordinates=tuple(z), state_weights=spec.cost.state_weights,
                     input_weights=spec.cost.input_weights, state_exponents=e, input_exponents=f, degree=d,
                     setpoint_symbols=spec.setpoint_symbols, regularity=regularity, chart=chart,
                     domain=domain)


def quadratic_cost(spec: VehicleSpec, chart=None, regularity=1, domain=None) -> StageCost:
    """The conventional cost (x-d)^T Q (x-d) + u^T R u with diagonal Q, R (Sec. 2)."""
    x = spec.state_symbols
    coords = tuple(xi - di for xi, di in zip(x, spec.setpoint))
    two = sp.Integer(2)
    return StageCost(type="quadratic", coordinates=coords, state_weights=spec.cost.state_weights,
                     input_weights=spec.cost.input_weights, state_exponents=(two,) * spec.n_x,
                     input_exponents=(two,) * spec.n_u, degree=two, setpoint_symbols=spec.setpoint_symbols,
                     regularity=regularity, chart=chart, domain=domain)
