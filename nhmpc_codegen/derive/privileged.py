"""Stage 3: privileged coordinates at d by Bellaiche's algorithm (Sec. 3.2).

Step 1 (eq:Trafo1Bellaiche): y = A^{-T} (x - d) with A^T = [X_1 ... X_n](d), the
adapted frame at d.  Step 2 (eq:Trafo2Bellaiche): z_j = y_j - sum_{k=2}^{w_j-1}
h_{j,k}(y_1..y_{j-1}), whose coefficients are non-holonomic derivatives
Y_1^a1 ... Y_{j-1}^a(j-1) of y_j - sum_q h_{j,q} at d.  Since Y_i = (dy/dx) X_i,
a derivative along Y_i of g(y(x)) is the Lie derivative along X_i in x, so all
derivatives are taken in the original coordinates.

The result is verified independently (:func:`verify_privileged`): ord_d(z_j) = w_j
along the control fields, and dz/dx is invertible at d.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import factorial

import sympy as sp

from .exact import is_zero, sample_points, tidy
from .lie_algebra import LieAlgebraAtSetpoint
from .spec import VehicleSpec



class DerivationBug(RuntimeError):
    """An internal consistency check failed: a bug in nhmpc-codegen, not in the spec."""


@dataclass(frozen=True)
class PrivilegedCoordinates:
    y: tuple                       # eq:Trafo1Bellaiche, in the state symbols
    z: tuple                       # eq:Trafo2Bellaiche, in the state symbols
    z_of_y: tuple                  # z as polynomials in the y symbols y1..yn
    y_of_z: tuple                  # inverse of z_of_y (triangular, polynomial), in z1..zn
    A_T: sp.Matrix                 # [X_1 ... X_n](d)
    orders: tuple                  # verified ord_d(z_j) (== weights)
    frame_determinant: sp.Expr     # det A^T(d): the frame is a basis (d regular) where != 0
    setpoint: tuple                # the d they are centred at (numbers, or the run-time symbols)

    def at(self, values: dict) -> "PrivilegedCoordinates":
        """The coordinates of a run-time setpoint evaluated at d = ``values`` (symbol -> number)."""
        sub = lambda e: sp.expand(sp.sympify(e).subs(values))  # noqa: E731
        keep = lambda e: sp.sympify(e).subs(values)            # noqa: E731  (deviation form)
        return PrivilegedCoordinates(
            y=tuple(map(keep, self.y)), z=tuple(map(keep, self.z)), z_of_y=tuple(map(sub, self.z_of_y)),
            y_of_z=tuple(map(sub, self.y_of_z)), A_T=self.A_T.subs(values), orders=self.orders,
            frame_determinant=sub(self.frame_determinant), setpoint=tuple(map(sub, self.setpoint)))


def lie_derivative(f: sp.Expr, X, x: tuple) -> sp.Expr:
    return sp.Add(*[sp.diff(f, xi) * Xi for xi, Xi in zip(x, X) if Xi != 0])


def value_at(expr: sp.Expr, x: tuple, d: tuple) -> sp.Expr:
    """Exact value at d (numbers or the run-time setpoint's symbols); values that
    vanish (see :mod:`nhmpc_codegen.exact`) are returned as exact 0."""
    v = expr.subs(dict(zip(x, d)))
    return sp.Integer(0) if is_zero(v) else tidy(v)


def _multi_indices(j: int, k: int, weights: tuple, w_j: int):
    """alpha over y_1..y_{j-1} with |alpha| = k and w(alpha) < w_j."""
    for combo in itertools.combinations_with_replacement(range(j), k):
        alpha = [0] * j
        for i in combo:
            alpha[i] += 1
        if sum(a * weights[i] for i, a in enumerate(alpha)) < w_j:
            yield tuple(alpha)


def privileged_coordinates(spec: VehicleSpec, lie: LieAlgebraAtSetpoint) -> PrivilegedCoordinates:
    x = spec.state_symbols
    d = spec.setpoint
    n = spec.n_x
    w = lie.weights
    frame = [b.field for b in lie.adapted_frame]
    subs_d = dict(zip(x, d))
    A_T = sp.Matrix.hstack(*[f.subs(subs_d) for f in frame]).applyfunc(tidy)
    det = tidy(A_T.det())
    # eq:Trafo1Bellaiche
    A_T_inv = (A_T.adjugate() / det).applyfunc(tidy)
    # y and z are kept as polynomials in the deviations e = x - d (e replaced by the
    # unexpanded x_k - d_k at the end): expanding them in x cancels digits near d in C
    es = sp.symbols(f"e1:{n + 1}", real=True)
    y_e = [sp.expand(v) for v in (A_T_inv * sp.Matrix(es))]
    to_x = {ek: xk - dk for ek, xk, dk in zip(es, x, d)}
    y_x = [sp.expand(v.xreplace(to_x)) for v in y_e]
    ys = sp.symbols(f"y1:{n + 1}", real=True)

    # eq:Trafo2Bellaiche
    z_y = []
    for j in range(n):
        hs = []                                  # h_{j,2}, h_{j,3}, ... as polynomials in y
        for k in range(2, w[j]):
            base_y = ys[j] - sp.Add(*hs)          # y_j - sum_{q=2}^{k-1} h_{j,q}
            base_x = base_y.subs(dict(zip(ys, y_x)))
            h = sp.Integer(0)
            for alpha in _multi_indices(j, k, w, w[j]):
                g = base_x
                # Y_1^a1 ... Y_{j-1}^a(j-1) g: the rightmost operator acts first
                for i in reversed(range(j)):
                    for _ in range(alpha[i]):
                        g = lie_derivative(g, frame[i], x)
                coef = value_at(g, x, d)
                if coef != 0:
                    mono = sp.Mul(*[ys[i] ** a / factorial(a) for i, a in enumerate(alpha)])
                    h += coef * mono
            hs.append(sp.expand(h))
        z_y.append(sp.expand(ys[j] - sp.Add(*hs)))
    z_x = tuple(sp.expand(zj.subs(dict(zip(ys, y_e)))).xreplace(to_x) for zj in z_y)
    y_x = [v.xreplace(to_x) for v in y_e]

    # inverse: z_j = y_j - h_j(y_1..y_{j-1}) is triangular, so y_j = z_j + h_j(y(z)) recursively
    zs = sp.symbols(f"z1:{n + 1}", real=True)
    y_z = []
    for j in range(n):
        hj = ys[j] - z_y[j]
        y_z.append(sp.expand(zs[j] + hj.subs(dict(zip(ys[:j], y_z)))))

    pc = PrivilegedCoordinates(y=tuple(y_x), z=z_x, z_of_y=tuple(z_y), y_of_z=tuple(y_z), A_T=A_T,
                               orders=tuple(w), frame_determinant=det, setpoint=tuple(d))
    if spec.runtime_setpoint:
        # z(x; d): verify at two of the generic sample points (exact numbers there; the
        # test suite checks 10 random setpoints independently)
        for pt in sample_points(spec.setpoint_symbols)[:2]:
            at = pc.at(pt)
            verify_privileged(spec, lie, at.z, at.setpoint)
    else:
        verify_privileged(spec, lie, z_x, d)
    return pc


def nonholonomic_order(f: sp.Expr, controls: list, x: tuple, d: tuple, max_order: int) -> int:
    """ord_d(f): smallest k with a non-vanishing derivative X_{i1}...X_{ik} f (d) (Sec. 3.2)."""
    level = [f]
    for k in range(max_order + 1):
        if any(not is_zero(g.subs(dict(zip(x, d)))) for g in level):
            return k
        level = [lie_derivative(g, X, x) for g in level for X in controls]
    return max_order + 1


def verify_privileged(spec: VehicleSpec, lie: LieAlgebraAtSetpoint, z: tuple, d: tuple) -> tuple:
    """ord_d(z_j) == w_j for all j and dz/dx invertible at d, else DerivationBug.

    Numeric constants in z are evaluated to 40 digits first: the derivatives are
    only tested for vanishing at d (exact.ZERO_TOL), and exact trigonometric
    constants would make every further derivative swell."""
    z = tuple(sp.N(zj, 40) for zj in z)
    x = spec.state_symbols
    controls = [sp.Matrix(f) for f in spec.vector_fields]
    orders = tuple(nonholonomic_order(zj, controls, x, d, w) for zj, w in zip(z, lie.weights))
    if orders != tuple(lie.weights):
        raise DerivationBug(f"privileged coordinates failed verification: ord_d(z) = {list(orders)} "
                            f"but the weights are {list(lie.weights)} (d = {list(d)})")
    J = sp.Matrix(z).jacobian(sp.Matrix(x)).subs(dict(zip(x, d)))
    if is_zero(J.det()):
        raise DerivationBug("privileged coordinates failed verification: dz/dx is singular at the setpoint")
    return orders
