"""Stage 6: why a quadratic cost must stall (Lemma 1 / Theorem 1, eq:lemma_1).

Searches states x0 != d on spheres |x0 - d| = rho with (x0 - d)^T Q G(x0) = 0:
there u = 0 satisfies the necessary optimality conditions of the quadratic OCP
(and is the unique optimum close enough to d, Theorem 1).
"""
from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
import sympy as sp

from .spec import VehicleSpec

RADII = (0.2, 0.02, 0.002)
RESIDUAL_TOL = 1e-13


@dataclass(frozen=True)
class QuadraticWitnesses:
    Q_diagonal: tuple
    radii: tuple                   # the radii |x0 - d| at which a witness was found
    states: tuple                  # one witness x0 per such radius (floats)
    residuals: tuple               # |(x0-d)^T Q G(x0)|_inf for each


def lemma1_condition(spec: VehicleSpec, Q_diag: tuple) -> sp.Matrix:
    """(x - d)^T Q G(x) as a 1 x m SymPy row (eq:lemma_1 shifted to the setpoint d; a
    run-time setpoint is taken at its nominal value)."""
    x = sp.Matrix(spec.state_symbols)
    dx = x - sp.Matrix(spec.nominal_setpoint)
    return (dx.T * sp.diag(*[sp.Float(q) for q in Q_diag]) * spec.G)


def quadratic_witnesses(spec: VehicleSpec, radii: tuple = RADII, starts: int = 60) -> QuadraticWitnesses:
    Q = spec.cost.state_weights if spec.cost.type == "quadratic" else (1.0,) * spec.n_x
    x = spec.state_symbols
    cond = lemma1_condition(spec, Q)
    F = sp.lambdify(x, cond, "numpy")
    J = sp.lambdify(x, cond.jacobian(sp.Matrix(x)), "numpy")
    d = np.array(spec.setpoint_float)
    n = spec.n_x
    found = []                     # (rho, x0, residual)
    for rho in radii:
        rng = random.Random(1000 + n)
        dirs = [np.eye(n)[k] * sgn for k in range(n) for sgn in (1, -1)]
        dirs += [np.array([rng.gauss(0, 1) for _ in range(n)]) for _ in range(starts)]
        best = None
        for v in dirs:
            xv, r = _newton_on_sphere(F, J, d, rho, v)
            if r < RESIDUAL_TOL:
                best = (xv, r)
                break
        if best is not None:
            found.append((rho, tuple(float(c) for c in best[0]), float(best[1])))
    return QuadraticWitnesses(Q_diagonal=tuple(Q), radii=tuple(f[0] for f in found),
                              states=tuple(f[1] for f in found), residuals=tuple(f[2] for f in found))


def _newton_on_sphere(F, J, d, rho, v, iters: int = 60):
    """Gauss-Newton (minimum-norm steps) on x(v) = d + rho v/|v|."""
    v = np.asarray(v, dtype=float)
    r = np.inf
    for _ in range(iters):
        nv = np.linalg.norm(v)
        if nv < 1e-12:
            return d, np.inf
        xv = d + rho * v / nv
        Fx = np.atleast_1d(np.asarray(F(*xv), dtype=float).ravel())
        r = float(np.max(np.abs(Fx)))
        if r < RESIDUAL_TOL * 1e-3:
            break
        Jx = np.atleast_2d(np.asarray(J(*xv), dtype=float))
        dxdv = rho * (np.eye(len(v)) - np.outer(v, v) / nv ** 2) / nv
        step, *_ = np.linalg.lstsq(Jx @ dxdv, -Fx, rcond=None)
        v = v + step
    nv = np.linalg.norm(v)
    xv = d + rho * v / nv
    Fx = np.atleast_1d(np.asarray(F(*xv), dtype=float).ravel())
    return xv, float(np.max(np.abs(Fx)))
