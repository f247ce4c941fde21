"""Deciding that an exact SymPy value is zero.

SymPy cannot always prove trigonometric identities (e.g. sin^2 - sin^4 =
sin^2(2a)/4), so a value counts as zero when it vanishes to 30 significant
digits -- at every one of a few fixed, generic sample points when it still
depends on symbolic parameters (the run-time setpoint d).  A non-zero analytic
function vanishing at all of several random points is a measure-zero accident.
"""
from __future__ import annotations

import random

import sympy as sp

ZERO_TOL = 1e-25
SAMPLES = 5
SAMPLE_RADIUS = 0.5      # |d_i| of the sample points (trailer angles stay within +-0.5 rad)


def sample_points(params: tuple, count: int = SAMPLES) -> list:
    """Fixed pseudo-random values for symbolic parameters (deterministic)."""
    rng = random.Random(7177)
    return [{p: sp.Rational(round(rng.uniform(-SAMPLE_RADIUS, SAMPLE_RADIUS), 6)) for p in params}
            for _ in range(count)]


def is_zero(value: sp.Expr) -> bool:
    if value == 0:
        return True
    params = tuple(sorted(value.free_symbols, key=lambda s: s.name))
    points = sample_points(params) if params else [{}]
    for pt in points:
        v = complex(sp.N(value.subs(pt), 30))
        if abs(v) >= ZERO_TOL:
            return False
    return True


def tidy(value: sp.Expr) -> sp.Expr:
    """A compact exact form of a non-zero value.  Short numeric values are simplified
    (they become polynomial coefficients; nested trig products would swell every later
    derivative), long or symbolic ones only expanded (simplifying them costs more than
    it saves)."""
    if value.is_Rational:
        return value
    if not value.free_symbols and sp.count_ops(value) <= 60:
        return sp.simplify(value)
    return sp.expand(value)
