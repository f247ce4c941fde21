"""Planar symmetry of a vehicle, used to derive privileged coordinates for a
run-time setpoint d with less symbolic work (``setpoint: runtime``).

A planar vehicle is invariant under rigid motions g of the plane: positions
(p1, p2) rotate by alpha and translate, the absolute angles a shift by alpha,
everything else (steering angle, ...) stays: G(g x) = L G(x) with L the linear
part of g.  Bellaiche's construction (eq:Trafo1Bellaiche, eq:Trafo2Bellaiche)
commutes with such affine maps -- the frame transforms with L, so
A^T(d) = L A^T(g^-1 d), and derivatives along frame fields are invariant -- hence,
exactly,

    z(x; d) = z'(g_d^-1 x; g_d^-1 d),

where g_d moves the origin to d's position and heading.  g_d^-1 d has zero position
and heading, so z' is derived with only the remaining setpoint entries symbolic
(articulation and steering angles).  The invariance is checked on G before use.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import sympy as sp

from .exact import is_zero
from .spec import VehicleSpec


@dataclass(frozen=True)
class PlanarSymmetry:
    position: tuple                # indices (i, j) of the planar position of the reference point
    heading: int                   # index of the angle whose setpoint defines the rotation
    angles: tuple                  # indices of all absolute angles (shifted by a rotation)

    def inverse_motion(self, x: tuple, d: tuple) -> tuple:
        """g_d^-1 applied to x (d: the setpoint, symbolic or numeric)."""
        i, j = self.position
        c, s = sp.cos(d[self.heading]), sp.sin(d[self.heading])
        out = list(x)
        dx, dy = x[i] - d[i], x[j] - d[j]
        out[i] = c * dx + s * dy
        out[j] = -s * dx + c * dy
        for a in self.angles:
            out[a] = x[a] - d[self.heading]
        return tuple(out)

    def linear_part(self, d: tuple, n: int) -> sp.Matrix:
        """L of g_d (rotation by d_heading on the positions, identity elsewhere)."""
        L = sp.eye(n)
        i, j = self.position
        c, s = sp.cos(d[self.heading]), sp.sin(d[self.heading])
        L[i, i], L[i, j], L[j, i], L[j, j] = c, -s, s, c
        return L


def _invariant(spec: VehicleSpec, sym: PlanarSymmetry) -> bool:
    x = spec.state_symbols
    alpha = sp.Symbol("alpha_rot", real=True)
    zero = tuple(sp.Integer(0) for _ in x)
    moved_d = list(zero)
    moved_d[sym.heading] = -alpha            # g^-1 with d = (0, .., -alpha, ..): rotation by +alpha
    gx = sym.inverse_motion(x, tuple(moved_d))
    G = spec.G
    lhs = G.subs(dict(zip(x, gx)), simultaneous=True)
    rhs = sym.linear_part(tuple(moved_d), spec.n_x).T * G   # L(-(-alpha)) = R(alpha)
    return all(is_zero(sp.expand(e)) for e in (lhs - rhs))


def detect_planar_symmetry(spec: VehicleSpec):
    """The first (in state order) position pair and angle set under which G is invariant."""
    x = spec.state_symbols
    n = spec.n_x
    G = spec.G
    free = G.free_symbols
    for i, j in itertools.permutations(range(n), 2):
        if x[i] in free or x[j] in free:
            continue
        rest = [k for k in range(n) if k not in (i, j)]
        for size in range(len(rest), 0, -1):
            for angles in itertools.combinations(rest, size):
                sym = PlanarSymmetry(position=(i, j), heading=angles[0], angles=angles)
                if _invariant(spec, sym):
                    return sym
    return None


def reduced_setpoint(spec: VehicleSpec, sym: PlanarSymmetry) -> tuple:
    """g_d^-1 d for a run-time setpoint, with fresh symbols sigma_<state> for what stays
    symbolic (angles relative to the heading, steering angles, ...)."""
    out = []
    for k, name in enumerate(spec.states):
        if k in sym.position or k == sym.heading:
            out.append(sp.Integer(0))
        else:
            out.append(sp.Symbol(f"sigma_{name}", real=True))
    return tuple(out)


def lift(pc, sym: PlanarSymmetry, spec: VehicleSpec):
    """Privileged coordinates derived at g_d^-1 d (see :func:`reduced_setpoint`) -> at d."""
    from .privileged import PrivilegedCoordinates

    x = spec.state_symbols
    d = spec.setpoint
    sigma_of_d = {}
    for k, name in enumerate(spec.states):
        if k in sym.position or k == sym.heading:
            continue
        rel = d[k] - d[sym.heading] if k in sym.angles else d[k]
        sigma_of_d[sp.Symbol(f"sigma_{name}", real=True)] = rel
    x_red = sym.inverse_motion(x, d)
    to_x = dict(zip(x, x_red))

    def pull(e):   # not expanded: z stays a polynomial in the (rotated) deviations from d
        return sp.sympify(e).subs(to_x, simultaneous=True).subs(sigma_of_d)

    def sub(e):
        return sp.expand(sp.sympify(e).subs(sigma_of_d))

    A_T = (sym.linear_part(d, spec.n_x) * pc.A_T.subs(sigma_of_d)).applyfunc(sp.expand)
    return PrivilegedCoordinates(
        y=tuple(map(pull, pc.y)), z=tuple(map(pull, pc.z)), z_of_y=tuple(map(sub, pc.z_of_y)),
        y_of_z=tuple(map(sub, pc.y_of_z)), A_T=A_T, orders=pc.orders,
        frame_determinant=sp.trigsimp(sub(pc.frame_determinant)), setpoint=tuple(d))
