"""The vehicle's domain: where G(x) of eq:system is finite (and smooth).

Walks every entry of G and collects one *margin* per singularity, a function of x
that is positive exactly inside the domain:

    a / b, b**(-k)   ->  |b|          (denominators)
    tan(a)           ->  |cos(a)|
    log(a)           ->  a
    sqrt(a), a**p    ->  a            (non-integer powers; a > 0 keeps G smooth)

A margin that can never vanish (SymPy proves it positive for real states, e.g. the
``(l + 2/5)**2/2 + 1/2`` of a denominator) is dropped: it is no condition at all.

The runtime refuses states and run-time setpoints whose smallest margin is below
DOMAIN_TOL (status 5 resp. 7); a fixed setpoint outside the domain is a spec error.

The domain as a constraint (fixed setpoints): a plan must not cross a singular set, so each
margin becomes a path row on the setpoint's side of it, ``sign(m(d)) m(x) >= DOMAIN_MARGIN
|m(d)|`` (``rows``), imposed like path_constraints after them; a measured state beyond a row
gets status 5.  A tenth of the setpoint's margin keeps the rows' barrier terms of the order of
the other rows' (a ZYX-Euler vehicle: |pitch| <= 1.47 rad instead of the singular pi/2).
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .exact import is_zero
from .expressions import SpecError

DOMAIN_TOL = 1e-9
DOMAIN_MARGIN = 0.1


@dataclass(frozen=True)
class Domain:
    margins: tuple                 # expressions in the state symbols, > 0 inside the domain
    conditions: tuple              # human-readable: "cos(phi) != 0", "x > 0", ...
    latex: tuple = ()              # the same conditions in LaTeX (report.md)
    rows: tuple = ()               # ((g(x), lower), ...): g(x) >= lower on the setpoint's side


def _walk(e, out: list) -> None:
    for a in e.args:
        _walk(a, out)
    if isinstance(e, sp.Pow):
        base, ex = e.args
        if ex.is_number and ex.is_negative:
            out.append(("abs", base))
        if ex.is_number and not ex.is_integer:
            out.append(("pos", base))
    elif isinstance(e, sp.tan):
        out.append(("abs", sp.cos(e.args[0])))
    elif isinstance(e, sp.log):
        out.append(("pos", e.args[0]))


def vehicle_domain(spec) -> Domain:
    found = []
    for col in spec.vector_fields:
        for e in col:
            _walk(sp.sympify(e), found)
    margins, conds, tex, rows, seen = [], [], [], [], set()
    at_d = None if spec.runtime_setpoint else dict(zip(spec.state_symbols, spec.setpoint))
    for kind, base in found:
        if base.is_number:
            continue
        key = (kind, sp.srepr(base))
        if key in seen:
            continue
        seen.add(key)
        if base.is_positive or (kind == "abs" and base.is_negative):
            continue                     # never violated (SymPy's proof for real states)
        if kind == "abs":
            margins.append(sp.Abs(base))
            conds.append(f"{sp.sstr(base)} != 0")
            tex.append(f"{sp.latex(base)} \\neq 0")
        else:
            margins.append(base)
            conds.append(f"{sp.sstr(base)} > 0")
            tex.append(f"{sp.latex(base)} > 0")
        v = None if at_d is None else base.subs(at_d)
        if v is not None and not is_zero(v) and v.is_real is not False:
            v = float(v)
            if kind == "abs" or v > 0:   # (outside: check_setpoint_in_domain refuses the spec)
                sign = 1 if v > 0 else -1
                rows.append((sign * base, DOMAIN_MARGIN * abs(v)))
    return Domain(margins=tuple(margins), conditions=tuple(conds), latex=tuple(tex),
                  rows=tuple(rows))


def check_setpoint_in_domain(spec, domain: Domain) -> None:
    """A fixed setpoint must lie strictly inside the domain (SpecError otherwise)."""
    if spec.runtime_setpoint:
        return
    at = dict(zip(spec.state_symbols, spec.setpoint))
    for m, cond in zip(domain.margins, domain.conditions):
        v = m.subs(at)
        if is_zero(v) or not float(v) > DOMAIN_TOL:
            raise SpecError("setpoint", f"outside the vehicle's domain: needs {cond} "
                                        f"(G(x) is singular there)")
