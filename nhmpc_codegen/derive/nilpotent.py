"""Stage 4: homogeneous nilpotent approximation at d (Sec. 3.3).

The control fields are written in privileged coordinates, Z_i(z) = (dz/dx) X_i
at x = x(z), and expanded by weighted degree (eq:vector_field_Taylor).  The
degree -1 part Z_i^[-1] gives eq:system_approx.  Component j of a monomial
vector field z^a d/dz_j has weighted degree w(a) - w_j, so Z_ij^[-1] collects the
monomials of weighted degree w_j - 1: with the dilation z_k -> t^{w_k} z_k it is
the t^{w_j-1} Taylor coefficient of Z_ij, and every lower coefficient must
vanish (all of Z_i has order >= -1 in privileged coordinates).
"""
from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import sympy as sp

from .lie_algebra import LieAlgebraAtSetpoint
from .exact import is_zero, tidy
from .privileged import DerivationBug, PrivilegedCoordinates
from .spec import VehicleSpec


@dataclass(frozen=True)
class NilpotentApproximation:
    z_symbols: tuple               # z1..zn
    fields: tuple                  # per input: tuple of polynomials Z_i^[-1](z)
    r: tuple                       # homogeneity degrees of the states
    s: tuple                       # ... of the inputs
    tau: int                       # degree of homogeneity


def fields_in_privileged_coordinates(spec: VehicleSpec, pc: PrivilegedCoordinates) -> tuple:
    """Z_i(z) = (dz/dx)(x(z)) X_i(x(z)) -- the exact dynamics in z."""
    x = spec.state_symbols
    x_of_z = pc.A_T * sp.Matrix(pc.y_of_z) + sp.Matrix(pc.setpoint)
    to_z = dict(zip(x, x_of_z))
    J = sp.Matrix(pc.z).jacobian(sp.Matrix(x))
    out = []
    for f in spec.vector_fields:
        Z = (J * sp.Matrix(f)).subs(to_z, simultaneous=True)
        out.append(tuple(Z))
    return tuple(out)


def clean_polynomial(expr: sp.Expr, zs: tuple) -> sp.Expr:
    """Expand a polynomial in z with exact numeric coefficients; coefficients that
    vanish numerically (SymPy cannot always prove e.g. trig identities) become 0."""
    expr = sp.expand(expr)
    if expr == 0:
        return sp.Integer(0)
    poly = sp.Poly(expr, *zs)
    terms = []
    for monom, coeff in poly.terms():
        if is_zero(coeff):
            continue
        coeff = tidy(coeff)
        terms.append(coeff * sp.Mul(*[zk ** e for zk, e in zip(zs, monom)]))
    return sp.Add(*terms)


def nilpotent_approximation(spec: VehicleSpec, lie: LieAlgebraAtSetpoint,
                            pc: PrivilegedCoordinates) -> NilpotentApproximation:
    n = spec.n_x
    w = lie.weights
    zs = sp.symbols(f"z1:{n + 1}", real=True)
    t = sp.Symbol("t", positive=True)
    dilate = {zk: t ** wk * zk for zk, wk in zip(zs, w)}
    Zs = fields_in_privileged_coordinates(spec, pc)
    approx = []
    for i, Z in enumerate(Zs):
        comps = []
        for j, Zij in enumerate(Z):
            g = Zij.subs(dilate, simultaneous=True)
            coef = None
            for p in range(w[j]):              # Taylor coefficients of t^0 .. t^{w_j - 1}
                c = clean_polynomial(g.subs(t, 0) / factorial(p), zs)
                if p < w[j] - 1 and c != 0:
                    raise DerivationBug(f"nilpotent approximation: Z{i + 1} component {j + 1} has a term of "
                                        f"weighted degree {p - w[j]} < -1 ({c}); z is not privileged")
                coef = c
                g = sp.diff(g, t)
            comps.append(coef)
        approx.append(tuple(comps))
    approx = tuple(approx)
    r = tuple(w)
    s = (1,) * spec.n_u
    tau = 0
    check_homogeneity(approx, zs, r, s, tau)
    return NilpotentApproximation(z_symbols=zs, fields=approx, r=r, s=s, tau=tau)


def check_homogeneity(fields: tuple, zs: tuple, r: tuple, s: tuple, tau: int) -> None:
    """G(Lambda_a z) Delta_a u = a^tau Lambda_a G(z) u, symbolically (Sec. 3)."""
    a = sp.Symbol("alpha", positive=True)
    us = sp.symbols(f"u1:{len(fields) + 1}", real=True)
    lam = {zk: a ** rk * zk for zk, rk in zip(zs, r)}
    for j in range(len(zs)):
        lhs = sum(f[j].subs(lam, simultaneous=True) * a ** sj * uj for f, sj, uj in zip(fields, s, us))
        rhs = a ** tau * a ** r[j] * sum(f[j] * uj for f, uj in zip(fields, us))
        if sp.simplify(sp.expand(lhs - rhs)) != 0:
            raise DerivationBug(f"nilpotent approximation is not ({r}, {s}, {tau})-homogeneous "
                                f"in component {j + 1}")
