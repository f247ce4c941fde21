"""Stage 5c (issue 36): the extended system of a spec with `actuators:` and its homogeneous
approximation, tailored cost and Lemma-1 witnesses.

A drive whose velocity follows its command with a first-order lag, or whose input is an
acceleration, turns the driftless vehicle x' = G(x) u of eq:system into a system with drift:

    x' = sum_{j actuated} X_j(x) w_j + sum_{j direct} X_j(x) u_j,
    w_k' = (u_k - w_k) / lag_k        (lag)        or        w_k' = a_k   (acceleration),

with the actual velocities w_k as states after x.  The derivation of Sec. 3 (brackets,
privileged coordinates z, the nilpotent approximation Z^[-1] of eq:system_approx) is made for
the kinematic vehicle, whose inputs are the velocities w; this stage extends its dilation:

    z_i -> lambda^{r_i} z_i,   w_k -> lambda^{s_k} w_k,   u_j -> lambda^{s_j} u_j,   t -> t,

the velocity state w_k taking the weight s_k of the input it replaces and the new input
(command or acceleration) the same weight.  In (z, w) the exact dynamics are
z' = Z(z) w (eq:vector_field_Taylor), and

    f^[0](z, w, u) = ( sum_j Z_j^[-1](z) w_j ,  (u - w)/lag  or  a )

is homogeneous of degree 0: f^[0](delta_lambda (z, w), Delta_lambda u) = delta_lambda f^[0]
(Z_j^[-1] has degree -1 and w_j weight s_j = 1; the actuator equations are linear in
variables of one weight), with time unscaled, as the driftless system's tau = 0.  The rest,
f - f^[0], has components of weighted order > r_i (z) and none in w (the actuator equations are
exact).  The stage cost of eq:MPC_cost extends by the same construction,

    l = sum_i q_i |z_i|^(d/r_i) + sum_k q_{w_k} |w_k|^(d/s_k) + sum_j r_j |u_j|^(d/s_j),

homogeneous of degree d: l(delta_lambda(z, w), Delta_lambda u) = lambda^d l.  Both identities
and the orders are checked here symbolically, like nilpotent.py's.  Lemma 1 (eq:lemma_1)
carries over to the states (x0, w = 0) with (x0 - d)^T Q G(x0) = 0, see
:func:`lemma1_witnesses`; what does not carry over is written in docs/inertia.md.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from math import factorial

import sympy as sp

from .nilpotent import NilpotentApproximation, clean_polynomial, fields_in_privileged_coordinates
from .privileged import DerivationBug, PrivilegedCoordinates
from .scaling import DilationChart, verify_inverse
from .spec import VehicleSpec
from .witness import QuadraticWitnesses


@dataclass(frozen=True)
class ActuatedSystem:
    """The extended system of a spec with `actuators:` (module docstring)."""
    spec: VehicleSpec              # the controller's system: states + w, drift, input columns
    kinematic: VehicleSpec         # the vehicle with the velocities w as its inputs (Sec. 3)
    z_symbols: tuple               # z1..zn, then w_<input> of the actuated inputs
    u_symbols: tuple               # the controller's inputs (commands or accelerations)
    r: tuple                       # dilation weights of (z, w): r_i of z, then s_k
    s: tuple                       # dilation weights of the inputs
    tau: int                       # degree of homogeneity of f^[0] (0: time unscaled)
    drift: tuple                   # f^[0](z, w, 0): the homogeneous approximation's drift
    input_fields: tuple            # per input j: d f^[0] / d u_j (constant or Z_j^[-1](z))
    witnesses: QuadraticWitnesses  # Lemma 1 for the extended quadratic OCP: (x0, w = 0)


def kinematic_spec(spec: VehicleSpec) -> VehicleSpec:
    """The spec's vehicle x' = G(x) w with the velocities as inputs (the derivation of Sec. 3
    is made for it): no actuators, the state weights of x only."""
    n = spec.n_x
    cost = dataclasses.replace(spec.cost, state_weights=tuple(spec.cost.state_weights[:n]))
    cut = (lambda v: None if v is None else tuple(v[:n]))   # the box / noise of x only
    return dataclasses.replace(spec, actuators=(), cost=cost, tolerance=cut(spec.tolerance),
                               noise=cut(spec.noise))


def controller_spec(spec: VehicleSpec) -> VehicleSpec:
    """The extended system as the VehicleSpec the OCP and the C code are generated from:
    states x then w, x' = f0(x, w) + B u with f0 = (sum_k X_k(x) w_k, -w/lag or 0) and B's
    columns (0, e_k/lag or e_k) for an actuated input, (X_j(x), 0) for a direct one."""
    if not spec.actuators:
        return spec
    n, nw = spec.n_x, len(spec.actuators)
    act = {a.input: (k, a) for k, a in enumerate(spec.actuators)}
    w = [sp.Symbol(name, real=True) for name in spec.velocity_states]
    zero = sp.Integer(0)
    drift = [zero] * (n + nw)
    columns = []
    for j, u in enumerate(spec.inputs):
        col = [zero] * (n + nw)
        if u in act:
            k, a = act[u]
            for i in range(n):
                drift[i] = drift[i] + spec.vector_fields[j][i] * w[k]
            if a.kind == "lag":
                lag = sp.nsimplify(a.lag)
                drift[n + k] = -w[k] / lag
                col[n + k] = 1 / lag
            else:
                col[n + k] = sp.Integer(1)
        else:
            col[:n] = list(spec.vector_fields[j])
        columns.append(tuple(col))
    input_bounds, w_bounds = [], []
    for j, u in enumerate(spec.inputs):
        a = act.get(u, (None, None))[1]
        if a is not None and a.kind == "acceleration":
            input_bounds.append(a.bounds)           # the input is the acceleration
            w_bounds.append(spec.input_bounds[j])   # its velocity keeps the spec's bounds
        else:
            input_bounds.append(spec.input_bounds[j])
            if a is not None:       # a lag keeps w within the commands' bounds (and w(0)'s)
                w_bounds.append((-math.inf, math.inf))
    return dataclasses.replace(
        spec, states=spec.controller_states, vector_fields=tuple(columns),
        setpoint=tuple(spec.setpoint) + (zero,) * nw, input_bounds=tuple(input_bounds),
        state_bounds=tuple(spec.state_bounds) + tuple(w_bounds), actuators=(),
        drift=tuple(sp.expand(e) for e in drift), tolerance=_padded(spec.tolerance, n + nw),
        noise=_padded(spec.noise, n + nw))


def _padded(box, n):
    """A tolerance box or the noise's sigma over (x, w) (spec.py gives one entry per state and
    velocity): None stays None."""
    return None if box is None else tuple(box) + (0.0,) * (n - len(box))


def extended_chart(chart: DilationChart, weights: tuple) -> DilationChart:
    """The dilation chart of (x, w): Bellaiche's map on x - d, the identity on w (weights
    ``weights`` of the velocities); checked like scaling.dilation_chart's."""
    n, nw = len(chart.r), len(weights)
    ys = sp.symbols(f"y1:{n + nw + 1}", real=True)
    zs = sp.symbols(f"z1:{n + nw + 1}", real=True)
    out = dataclasses.replace(
        chart, r=tuple(chart.r) + tuple(int(v) for v in weights),
        A_T=sp.diag(chart.A_T, sp.eye(nw)), A_T_inv=sp.diag(chart.A_T_inv, sp.eye(nw)),
        z_of_y=tuple(chart.z_of_y) + tuple(ys[n:]), y_of_z=tuple(chart.y_of_z) + tuple(zs[n:]),
        y_symbols=ys, z_symbols=zs)
    verify_inverse(out)
    return out


def actuated_system(spec: VehicleSpec, pc: PrivilegedCoordinates, na: NilpotentApproximation,
                    witnesses: QuadraticWitnesses) -> ActuatedSystem:
    """The extended system's weights, homogeneous approximation (verified: orders and the
    homogeneity identity) and Lemma-1 witnesses; ``pc``, ``na``, ``witnesses`` are the
    kinematic vehicle's (kinematic_spec)."""
    n, nw, m = spec.n_x, len(spec.actuators), spec.n_u
    act = {a.input: (k, a) for k, a in enumerate(spec.actuators)}
    zs = tuple(na.z_symbols)
    ws = tuple(sp.Symbol(name, real=True) for name in spec.velocity_states)
    us = tuple(sp.Symbol(u, real=True) for u in spec.inputs)
    # the velocity state takes the weight of the input it replaces, the new input the same
    r = tuple(int(v) for v in na.r) + tuple(int(na.s[spec.inputs.index(a.input)])
                                            for a in spec.actuators)
    s = tuple(int(v) for v in na.s)
    # f^[0]: the nilpotent approximation driven by w (actuated) or u (direct), and the
    # actuator equations, exact
    speeds = [ws[act[u][0]] if u in act else us[j] for j, u in enumerate(spec.inputs)]
    f_z = [sp.expand(sum((na.fields[j][i] * speeds[j] for j in range(m)), sp.Integer(0)))
           for i in range(n)]
    f_w = []
    for a in spec.actuators:
        k, u = act[a.input][0], us[spec.inputs.index(a.input)]
        f_w.append((u - ws[k]) / sp.nsimplify(a.lag) if a.kind == "lag" else u)
    f0 = f_z + f_w
    variables = zs + ws
    check_extended_homogeneity(f0, variables, r, us, s)
    Z = fields_in_privileged_coordinates(kinematic_spec(spec), pc)   # the exact z' per input
    exact = [sum((Zj[i] * speeds[j] for j, Zj in enumerate(Z)), sp.Integer(0)) for i in range(n)]
    check_extended_orders(exact, f_z, variables, r, us, s)
    zero_u = {uj: 0 for uj in us}
    drift = tuple(sp.expand(e.subs(zero_u)) for e in f0)
    inputs = tuple(tuple(sp.expand(sp.diff(e, uj)) for e in f0) for uj in us)
    return ActuatedSystem(spec=controller_spec(spec), kinematic=kinematic_spec(spec),
                          z_symbols=variables, u_symbols=us, r=r, s=s, tau=0, drift=drift,
                          input_fields=inputs, witnesses=lemma1_witnesses(witnesses, nw))


def check_extended_homogeneity(f0, variables, r, us, s) -> None:
    """f^[0](delta_alpha (z, w), Delta_alpha u) = alpha^0 delta_alpha f^[0](z, w, u),
    symbolically; raises DerivationBug otherwise."""
    a = sp.Symbol("alpha", positive=True)
    dil = {v: a ** k * v for v, k in zip(variables, r)}
    dil.update({u: a ** k * u for u, k in zip(us, s)})
    for i, (fi, ri) in enumerate(zip(f0, r)):
        if sp.simplify(sp.expand(fi.subs(dil, simultaneous=True) - a ** ri * fi)) != 0:
            raise DerivationBug(f"extended system: component {i + 1} of the homogeneous "
                                f"approximation is not of degree 0 (weights {r}, {s})")


def check_extended_orders(exact, approx, variables, r, us, s) -> None:
    """Component i of the exact z' = Z(z) (w, u), dilated by t: its Taylor coefficients of
    t^0 .. t^{r_i - 1} vanish and that of t^{r_i} is f^[0]'s (the rest has weighted order
    > r_i); raises DerivationBug otherwise."""
    t = sp.Symbol("t", positive=True)
    dil = {v: t ** k * v for v, k in zip(variables, r)}
    dil.update({u: t ** k * u for u, k in zip(us, s)})
    allv = tuple(variables) + tuple(us)
    for i, (fi, gi) in enumerate(zip(exact, approx)):
        g = sp.sympify(fi).subs(dil, simultaneous=True)
        for p in range(r[i] + 1):
            c = clean_polynomial(g.subs(t, 0) / factorial(p), allv)
            if p < r[i] and c != 0:
                raise DerivationBug(f"extended system: component {i + 1} has a term of weighted "
                                    f"degree {p} < {r[i]} ({c})")
            if p == r[i] and sp.expand(c - gi) != 0:
                raise DerivationBug(f"extended system: component {i + 1}'s degree-{r[i]} part "
                                    f"{c} is not the homogeneous approximation {gi}")
            g = sp.diff(g, t)


def check_cost_homogeneity(cost, variables, us, r, s) -> None:
    """l(delta_alpha (z, w), Delta_alpha u) = alpha^d l for the extended tailored cost."""
    a = sp.Symbol("alpha", positive=True)
    from .cost import power_term
    terms = [sp.Float(q) * power_term(v, e) for q, v, e in
             zip(cost.state_weights, variables, cost.state_exponents)]
    terms += [sp.Float(q) * power_term(u, f) for q, u, f in
              zip(cost.input_weights, us, cost.input_exponents)]
    ell = sp.Add(*terms)
    dil = {v: a ** k * v for v, k in zip(variables, r)}
    dil.update({u: a ** k * u for u, k in zip(us, s)})
    if sp.simplify(sp.expand(ell.subs(dil, simultaneous=True) - a ** cost.degree * ell)) != 0:
        raise DerivationBug(f"extended tailored cost is not homogeneous of degree {cost.degree}")


def lemma1_witnesses(kinematic: QuadraticWitnesses, nw: int) -> QuadraticWitnesses:
    """eq:lemma_1 for the extended quadratic OCP: at (x0, w = 0) with (x0 - d)^T Q G(x0) = 0
    the commands u = 0 keep w = 0 and x = x0 (an equilibrium), the cost's gradient in w is 0
    there, and a first-order change of the commands moves x only within the range of G(x0)
    (x' = G(x) w, w = 0 along the stationary trajectory), orthogonal to Q (x0 - d): u = 0
    satisfies the necessary conditions, as in Lemma 1.  The witnesses are the kinematic
    ones with w = 0 (the same residuals)."""
    return dataclasses.replace(kinematic, states=tuple(tuple(x) + (0.0,) * nw
                                                       for x in kinematic.states))
