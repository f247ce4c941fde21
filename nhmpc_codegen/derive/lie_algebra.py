"""Stage 1-2: Lie brackets, distributions Delta^s, growth vector, weights and an
adapted frame at the setpoint d (paper Sec. 3.1).

Brackets are exact SymPy vector fields; ranks at a point are decided from a
double-precision SVD of the exactly evaluated matrix (tolerance RANK_TOL).
"""
from __future__ import annotations

import random
from dataclasses import dataclass

import numpy as np
import sympy as sp

from .exact import sample_points
from .expressions import SpecError
from .spec import VehicleSpec

RANK_TOL = 1e-9
#: stop enumerating brackets beyond this many per level (safety net for large m)
MAX_BRACKETS_PER_LEVEL = 400


@dataclass(frozen=True)
class Bracket:
    """A Lie bracket word, e.g. (1, (1, 2)) for [X1,[X1,X2]], and its vector field."""
    word: object
    field: sp.Matrix

    @property
    def label(self) -> str:
        return word_label(self.word)

    @property
    def length(self) -> int:
        return word_length(self.word)


@dataclass(frozen=True)
class LieAlgebraAtSetpoint:
    """Everything Sec. 3.1 defines at d."""
    growth_vector: tuple           # n(d) = (n_1, ..., n_r)
    degree_of_nonholonomy: int     # r
    weights: tuple                 # w_1..w_n
    adapted_frame: tuple           # Bracket per frame field, ordered by weight
    brackets: tuple                # every bracket generated up to length r (for the report)


def word_label(word) -> str:
    if isinstance(word, int):
        return f"X{word}"
    return f"[{word_label(word[0])},{word_label(word[1])}]"


def word_length(word) -> int:
    if isinstance(word, int):
        return 1
    return word_length(word[0]) + word_length(word[1])


def lie_bracket(X: sp.Matrix, Y: sp.Matrix, x: tuple) -> sp.Matrix:
    """[X, Y] = (dY/dx) X - (dX/dx) Y (sign as in the paper's X3 = [X1, X2])."""
    xs = sp.Matrix(x)
    return (Y.jacobian(xs) * X - X.jacobian(xs) * Y).applyfunc(_tidy)


def _tidy(e: sp.Expr) -> sp.Expr:
    e = sp.expand(e, trig=False)
    if e.has(sp.sin, sp.cos):
        e2 = sp.trigsimp(e)
        if sp.count_ops(e2) < sp.count_ops(e):
            e = e2
    return e


def numeric_rank(M: np.ndarray) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(1.0, s[0])))


def _at(fields, x, point) -> np.ndarray:
    subs = dict(zip(x, point))
    cols = [[complex(sp.N(e.subs(subs), 30)).real for e in f] for f in fields]
    return np.array(cols, dtype=float).T


def next_level(generators: list, level: list, length: int, x: tuple) -> list:
    """Brackets of the next length in the paper's order ([X1,X2]; [X1,[X1,X2]],
    [X2,[X1,X2]]; ...): [X_i, B] with i outer and B of the previous level inner.
    Identically zero brackets are dropped; [X_i, X_j] only for i < j."""
    out = []
    for g in generators:
        for b in level:
            if length == 2 and not g.word < b.word:
                continue
            field = lie_bracket(g.field, b.field, x)
            if all(c == 0 for c in field):
                continue
            out.append(Bracket((g.word, b.word), field))
            if len(out) >= MAX_BRACKETS_PER_LEVEL:
                return out
    return out


def growth_at(brackets: list, x: tuple, point, n_x: int) -> tuple:
    """Growth vector at a point: dims of Delta^1, Delta^2, ... until n_x or saturation."""
    by_len = {}
    for b in brackets:
        by_len.setdefault(b.length, []).append(b.field)
    dims = []
    lam = sp.lambdify(x, sp.Matrix.hstack(*[b.field for b in brackets]), "numpy")
    M = np.asarray(lam(*[float(p) for p in point]), dtype=float)
    idx = 0
    for s in sorted(by_len):
        idx += len(by_len[s])
        dims.append(numeric_rank(M[:, :idx]))
        if dims[-1] == n_x:
            break
    return tuple(dims)


def lie_algebra_at_setpoint(spec: VehicleSpec, *, check_regular: bool = True) -> LieAlgebraAtSetpoint:
    x = spec.state_symbols
    n = spec.n_x
    d = spec.setpoint
    others = []
    if spec.runtime_setpoint:
        # symbolic d: decide ranks at generic sample points (see exact.py); the frame is
        # chosen at the first, the growth vector must agree at all of them
        pts = [tuple(sp.sympify(v).subs(p) for v in spec.setpoint)
               for p in sample_points(spec.setpoint_symbols)]
        d, others = pts[0], pts[1:]
    frame: list = []
    frame_vals = np.zeros((n, 0))
    growth = []
    weights = []
    all_brackets = []
    level = [Bracket(i + 1, sp.Matrix(f)) for i, f in enumerate(spec.vector_fields)]
    gens = list(level)
    length = 1
    # Delta^{s+1} = Delta^s + [Delta^1, Delta^s]: grow level by level until rank n.
    while True:
        all_brackets.extend(level)
        vals = _at([b.field for b in level], x, d) if level else np.zeros((n, 0))
        for b, col in zip(level, vals.T):
            trial = np.column_stack([frame_vals, col])
            if numeric_rank(trial) > frame_vals.shape[1]:
                frame.append(b)
                weights.append(length)
                frame_vals = trial
        growth.append(frame_vals.shape[1])
        if frame_vals.shape[1] == n:
            break
        stalled = len(growth) >= 3 and growth[-1] == growth[-2] == growth[-3]
        if length >= n or not level or stalled:
            k = frame_vals.shape[1]
            if check_regular:
                _check_regular(spec, all_brackets, tuple(growth), d, final_rank_only=True)
            raise SpecError("vector_fields", f"system is not controllable (rank of the Lie algebra at the "
                                             f"setpoint is {k} < {n})")
        length += 1
        level = next_level(gens, level, length, x)
    growth = tuple(growth)
    for p in others:
        g = growth_at(all_brackets, x, [float(v) for v in p], n)
        if g != growth:
            raise SpecError("setpoint", f"'runtime' needs a growth vector that does not depend on d: "
                                        f"{list(growth)} at d = {[float(v) for v in d]}, {list(g)} at "
                                        f"d = {[float(v) for v in p]}")
    if check_regular:
        _check_regular(spec, all_brackets, growth, d)
    return LieAlgebraAtSetpoint(growth_vector=growth, degree_of_nonholonomy=len(growth),
                                weights=tuple(weights), adapted_frame=tuple(frame),
                                brackets=tuple(all_brackets))


def _check_regular(spec: VehicleSpec, brackets: list, growth: tuple, d: tuple, samples: int = 4,
                   radius: float = 1e-3, final_rank_only: bool = False) -> None:
    """A regular point has a locally constant growth vector (Sec. 3.1, [Vendittelli04]).
    With ``final_rank_only`` only the rank of the whole Lie algebra is compared
    (used to tell a singular setpoint from an uncontrollable system)."""
    rng = random.Random(20240611)
    x = spec.state_symbols
    d = [float(v) for v in d]
    for _ in range(samples):
        p = [di + radius * rng.uniform(-1, 1) for di in d]
        g = growth_at(brackets, x, p, spec.n_x)
        if (g[-1:] != growth[-1:]) if final_rank_only else (g != growth):
            raise SpecError("setpoint", f"not a regular point: growth vector {list(growth)} at the setpoint "
                                        f"but {list(g)} nearby; choose a setpoint where it is locally constant")
