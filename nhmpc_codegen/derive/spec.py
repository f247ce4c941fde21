"""Stage 0 of the pipeline: vehicle YAML -> validated :class:`VehicleSpec`.

User expressions are never handed to ``eval``/``sympify``: they are parsed with
Python's ``ast`` module and every node is checked against a whitelist before
it is turned into a SymPy expression by hand (see :func:`parse_expression`).
Every problem is raised as :class:`SpecError` carrying the field path, so the
CLI can print ``error: <field path>: <what is wrong>`` and exit with code 2.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import sympy as sp
import yaml
from pydantic import ValidationError

from .expressions import IDENT_RE, SpecError, _comma_split_hint, _number, _typename, parse_expression
from .spec_model import (CostModel, MpcModel, SolverModel, SpecDocument, check_field_names,
                         spec_error)

# the structure (fields, types, ranges, defaults) is spec_model.SpecDocument
BACKENDS = ("ipopt", "riccati")


@dataclass(frozen=True)
class CostSpec:
    type: str                      # 'tailored' | 'quadratic'
    state_weights: tuple           # floats, q_i > 0
    input_weights: tuple           # floats, r_j > 0
    degree: Any                    # 'minimal' or a positive sympy Rational
    # weights the spec omits (or writes as 'auto') for the tailored cost: nhmpc-gen tunes them
    # (study/tuning.py), starting from prior_weights(), which they hold until then
    tune_state: bool = False
    tune_input: bool = False

    @property
    def auto_weights(self) -> bool:
        return self.tune_state or self.tune_input


@dataclass(frozen=True)
class MpcSpec:
    sampling_time: float
    horizon: int
    substeps: int
    input_delay: float = 0.0       # s; the runtime predicts through it (issue 20)
    path_between_samples: bool | str = False  # True, "midpoint" or False (issue 21, ocp.py)


@dataclass(frozen=True)
class SolverSpec:
    max_iter: int
    tol: float
    max_time: float
    backend: str = "riccati"       # 'riccati' | 'ipopt' (the runtime adapter compiled in)


@dataclass(frozen=True)
class DrawingSpec:
    """How nhmpc-sim draws the vehicle (optional; lengths in metres)."""
    position: tuple                # state names of the reference point P (x, y)
    heading: Any                   # state name of the body's heading, or None
    body_length: float
    body_width: float
    steering: Any                  # (steering-angle state, wheelbase) or None
    trailers: tuple                # ((heading state, hitch length), ...)


@dataclass(frozen=True)
class FootprintSpec:
    """The vehicle's outline (issue 34): polygons in the body's frame about the reference
    point P (x along drawing.heading, y to its left) and in each trailer's frame about its
    axle, and the clearance margin; host-side data (run/footprint.py), not in the C."""
    body: tuple                    # ((x, y), ...) floats, a simple polygon
    trailers: tuple                # per drawing.trailers entry: ((x, y), ...)
    margin: float = 0.0            # metres >= 0: the outlines grown by it keep off obstacles


@dataclass(frozen=True)
class ObstaclesSpec:
    """The controller's sizing for run-time obstacles (issue 34, item 2)."""
    max: int = 64                  # obstacles at most
    max_vertices: int = 16         # vertices per obstacle at most
    nearest: int = 4               # convex pieces kept off per body and interval
    route_nodes: int = 50000       # the route search's node pool (0: no route)
    route_ahead: int = 2           # route nodes from the progress to the solve's setpoint


@dataclass(frozen=True)
class PathConstraint:
    """lower <= expr(x) <= upper on the predicted states x_1..x_H (eq:mpc_optprob_specific's
    path constraints); one of the bounds may be infinite."""
    name: str
    expr: Any                      # sympy expression in the state symbols (parameters substituted)
    lower: float
    upper: float
    margin: float = 0.0            # the OCP plans within [lower + margin, upper - margin]

    @property
    def planned(self) -> tuple:
        """(lower + margin, upper - margin): the bounds the OCP imposes."""
        return self.lower + self.margin, self.upper - self.margin


@dataclass(frozen=True)
class ActuatorSpec:
    """One input's drive (issue 36): ``kind`` 'lag' (w' = (u - w)/lag, the input is the
    command u) or 'acceleration' (w' = a, the input a within ``bounds``; the spec's
    input_bounds of the input then bound the velocity w)."""
    input: str
    kind: str                      # 'lag' | 'acceleration'
    lag: float = 0.0               # seconds > 0 for 'lag'
    bounds: tuple = ()             # (lower, upper) of the acceleration for 'acceleration'


@dataclass(frozen=True)
class VehicleSpec:
    """The driftless vehicle x' = G(x) u of eq:system, validated."""
    name: str
    description: str
    states: tuple                  # state names
    inputs: tuple                  # input names
    parameters: tuple              # ((name, sympy Rational), ...)
    vector_fields: tuple           # per input: tuple of sympy expressions (parameters substituted)
    setpoint: tuple                # sympy numbers, exact; the symbols <state>_d for a run-time setpoint
    input_bounds: tuple            # ((lower, upper), ...) floats, per input
    cost: CostSpec
    mpc: MpcSpec
    solver: SolverSpec
    drawing: Any = None            # DrawingSpec or None (plots only)
    state_bounds: tuple = ()       # ((lower, upper), ...) floats per state, +-inf where unbounded
    path_constraints: tuple = ()   # PathConstraint, ...: functions of the state, after state_bounds
    input_rate_bounds: tuple = ()  # max |u_k - u_{k-1}| / dt per input (floats, inf where
                                   # unlimited), or () without an `input_rate_bounds:` field
    tolerance: Any = None          # parking tolerance per state (floats, 0.0 = as precise as
                                   # possible), or None without a `tolerance:` field
    noise: Any = None              # measurement noise sigma per state (floats, 0.0 = measured
                                   # exactly), or None without a `noise:` field (no filter)
    footprint: Any = None          # FootprintSpec or None (host side: clearance, figures)
    obstacles: Any = None          # ObstaclesSpec or None: obstacle rows (needs footprint)
    actuators: tuple = ()          # ActuatorSpec per actuated input, in the order of inputs
                                   # (issue 36), or () without an `actuators:` field
    drift: tuple = ()              # f0(x) of x' = f0(x) + G(x) u per state, () = driftless:
                                   # only derive/actuators.py's extended system has one

    @property
    def velocity_states(self) -> tuple:
        """The controller's velocity states w_<input> of the actuated inputs (issue 36)."""
        return tuple(velocity_name(a.input) for a in self.actuators)

    @property
    def controller_states(self) -> tuple:
        """The controller's state: the states, then the actuated inputs' velocities."""
        return self.states + self.velocity_states

    @property
    def bounded_states(self) -> tuple:
        """Indices of the states with a finite lower or upper bound (path constraints)."""
        return tuple(i for i, (lo, hi) in enumerate(self.state_bounds)
                     if math.isfinite(lo) or math.isfinite(hi))

    @property
    def n_x(self) -> int:
        return len(self.states)

    @property
    def n_u(self) -> int:
        return len(self.inputs)

    @property
    def state_symbols(self) -> tuple:
        return tuple(sp.Symbol(s, real=True) for s in self.states)

    @property
    def G(self) -> sp.Matrix:
        """Input matrix G(x) = [X_1 ... X_m] (eq:system)."""
        return sp.Matrix([list(f) for f in self.vector_fields]).T

    @property
    def runtime_setpoint(self) -> bool:
        """``setpoint: runtime``: d is symbolic, set at run time (z = z(x; d))."""
        return any(isinstance(v, sp.Symbol) for v in self.setpoint)

    @property
    def setpoint_symbols(self) -> tuple:
        return tuple(v for v in self.setpoint if isinstance(v, sp.Symbol))

    @property
    def nominal_setpoint(self) -> tuple:
        """d itself, or the origin for a run-time setpoint (its initial value)."""
        return tuple(sp.Integer(0) if isinstance(v, sp.Symbol) else v for v in self.setpoint)

    @property
    def setpoint_float(self) -> tuple:
        return tuple(float(v) for v in self.nominal_setpoint)


def prior_weights(n_x: int, n_u: int) -> tuple:
    """Where the weight tuner starts, and what omitted weights are before it ran: a small
    weight on z_1, the easy direction of the first input field, and on the inputs, 1 on the
    rest -- the pattern of the paper's examples (Sec. 5), which make the value function drop
    by orders of magnitude per second."""
    return (1e-6,) + (1.0,) * (n_x - 1), (1e-9,) * n_u


def _weights(value: Any, n: int, path: str) -> tuple | None:
    """Weights already checked > 0 and finite by the model; here: one per state/input.
    None: omitted or 'auto'."""
    if value is None or value == "auto":
        return None
    if len(value) != n:
        raise SpecError(path, f"expected {n} weights, got {len(value)}")
    return tuple(float(v) for v in value)


def load_spec(path: str | Path) -> VehicleSpec:
    """Read and validate a vehicle YAML file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(str(path), f"cannot read file ({exc.__class__.__name__})") from None
    return parse_spec(text)


def parse_spec(text: str) -> VehicleSpec:
    try:
        data = yaml.safe_load(text)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"line {mark.line + 1}" if mark is not None else "unknown line"
        problem = (exc.problem or exc.context or "syntax error").strip()
        raise SpecError("yaml", f"{where}: {problem}") from None
    except yaml.YAMLError as exc:
        raise SpecError("yaml", f"syntax error ({str(exc).splitlines()[0] if str(exc) else 'unknown'})") from None
    except (RecursionError, ValueError, OverflowError, TypeError):
        raise SpecError("yaml", "document could not be read") from None
    return spec_from_dict(data)


def spec_from_dict(data: Any) -> VehicleSpec:
    """Validate a parsed YAML document: its structure by the pydantic model
    (spec_model.SpecDocument, extra="forbid", strict types), whose after-validator is
    :func:`vehicle_from_document`; the first problem is raised as one SpecError."""
    if not isinstance(data, dict):
        raise SpecError("spec", f"the document must be a mapping of fields, got {_typename(data)}")
    check_field_names(data)
    try:
        return SpecDocument.model_validate(data, context=_context(data)).vehicle
    except ValidationError as exc:
        raise spec_error(exc, data) from None


def _context(data: dict) -> dict:
    """What the validators need besides the document: the state and input names (for nested
    fields) and the semantic pass that builds the VehicleSpec."""
    def names(v):
        return tuple(v) if isinstance(v, list) and all(isinstance(n, str) for n in v) else None
    states, inputs = names(data.get("states")), names(data.get("inputs"))
    acts = data.get("actuators")
    controller_states = states
    if states is not None and inputs is not None and isinstance(acts, dict):
        controller_states = states + tuple(velocity_name(u) for u in inputs if u in acts)
    return {"states": states, "inputs": inputs, "controller_states": controller_states,
            "semantics": vehicle_from_document}


def velocity_name(u: str) -> str:
    """The controller's state that holds input u's actual velocity (issue 36)."""
    return f"w_{u}"


def vehicle_from_document(doc) -> VehicleSpec:
    """The semantic checks of a structurally valid document (a SpecDocument): names used
    in expressions, one vector field and one bound per input, lengths = number of states,
    bounds and setpoint consistent.  Raises SpecError with the field path."""
    name = doc.name
    description = doc.description or ""
    # names, their clashes and the keys of the per-input mappings were checked by the
    # model's field validators (spec_model.SpecDocument)
    states, inputs = tuple(doc.states), tuple(doc.inputs)
    params = tuple((k, _number(v, f"parameters.{k}")) for k, v in (doc.parameters or {}).items())

    x_syms = {s: sp.Symbol(s, real=True) for s in states}
    symbols = dict(x_syms)
    symbols.update(dict(params))

    fields = []
    for u, col in zip(inputs, _per_input(doc.vector_fields, "vector_fields", inputs,
                                         "missing vector field for this input")):
        if len(col) != len(states):
            raise SpecError(f"vector_fields.{u}", f"expected {len(states)} entries (one per state), "
                                                  f"got {len(col)}{_comma_split_hint(col)}")
        exprs = []
        for i, e in enumerate(col):
            ex = parse_expression(e, symbols, f"vector_fields.{u}[{i}]")
            if ex.has(sp.zoo, sp.nan, sp.oo, -sp.oo):
                raise SpecError(f"vector_fields.{u}[{i}]", "expression is not finite")
            exprs.append(ex)
        fields.append(tuple(exprs))
    fields = tuple(fields)

    sp_raw = doc.setpoint
    if sp_raw is None:
        setpoint = (sp.Integer(0),) * len(states)
    elif sp_raw == "runtime":
        names = [f"{s}_d" for s in states]
        for n in names:
            if n in symbols:
                raise SpecError("setpoint", f"'runtime' needs the name '{n}' for the setpoint, "
                                            f"but it is already a state or parameter")
        setpoint = tuple(sp.Symbol(n, real=True) for n in names)
    else:
        if len(sp_raw) != len(states):
            raise SpecError("setpoint", f"expected {len(states)} entries (one per state), "
                                        f"got {len(sp_raw)}{_comma_split_hint(sp_raw)}")
        const_syms = dict(params)
        setpoint = []
        for i, v in enumerate(sp_raw):
            val = parse_expression(v, const_syms, f"setpoint[{i}]")
            try:
                fv = float(val)
            except TypeError:
                raise SpecError(f"setpoint[{i}]", "must be a number") from None
            if not math.isfinite(fv):
                raise SpecError(f"setpoint[{i}]", "must be finite")
            setpoint.append(val)
        setpoint = tuple(setpoint)
    for j, col in enumerate(fields):
        for i, e in enumerate(col):
            try:
                at = [0 if isinstance(v, sp.Symbol) else v for v in setpoint]
                val = complex(e.subs(dict(zip(x_syms.values(), at))).evalf())
            except (TypeError, ValueError, ZeroDivisionError):
                val = complex("nan")
            if not (math.isfinite(val.real) and abs(val.imag) < 1e-12):
                raise SpecError(f"vector_fields.{inputs[j]}[{i}]", "is not finite and real at the setpoint")

    bounds = []
    for u, b in zip(inputs, _per_input(doc.input_bounds, "input_bounds", inputs,
                                       "missing bounds for this input")):
        lo = float(parse_expression(b[0], dict(params), f"input_bounds.{u}[0]").evalf())
        hi = float(parse_expression(b[1], dict(params), f"input_bounds.{u}[1]").evalf())
        for k, v in ((0, lo), (1, hi)):
            if not math.isfinite(v):
                raise SpecError(f"input_bounds.{u}[{k}]", "must be finite")
        if not lo < hi:
            raise SpecError(f"input_bounds.{u}", f"lower bound {lo:g} must be < upper bound {hi:g}")
        if not lo <= 0 <= hi:
            raise SpecError(f"input_bounds.{u}", "bounds must contain 0 (the vehicle must be able to stand still)")
        bounds.append((lo, hi))
    bounds = tuple(bounds)
    state_bounds = _state_bounds(doc.state_bounds, states, dict(params), setpoint)
    path_constraints = _path_constraints(doc.path_constraints, symbols, dict(params), x_syms,
                                         setpoint)

    actuators = _actuators(doc.actuators, inputs, dict(params), bounds)
    cost = _cost(doc.cost or CostModel(), len(states) + len(actuators), len(inputs))
    _check_actuator_combinations(doc, actuators, cost)
    mpc, solver = doc.mpc or MpcModel(), doc.solver or SolverModel()
    mpc = MpcSpec(sampling_time=float(mpc.sampling_time), horizon=mpc.horizon, substeps=mpc.substeps,
                  input_delay=_input_delay(mpc), path_between_samples=mpc.path_between_samples)
    solver = SolverSpec(max_iter=solver.max_iter, tol=float(solver.tol),
                        max_time=float(solver.max_time), backend=solver.backend)
    drawing = _drawing(doc.drawing, states, dict(params))
    footprint = _footprint(doc.footprint, drawing)
    obstacles = _obstacles(doc.obstacles, footprint, solver, actuators)
    # with actuators (issue 36) the box and the noise also name the velocities w_<input>
    wstates = states + tuple(velocity_name(a.input) for a in actuators)
    tolerance = _tolerance(doc.tolerance, wstates, dict(params))
    noise = _tolerance(doc.noise, wstates, dict(params), field="noise",
                       missing="measured exactly")

    return VehicleSpec(name=name, description=description, states=states, inputs=inputs,
                       parameters=params, vector_fields=fields, setpoint=setpoint,
                       input_bounds=bounds, cost=cost, mpc=mpc, solver=solver, drawing=drawing,
                       state_bounds=state_bounds, path_constraints=path_constraints,
                       tolerance=tolerance, noise=noise, footprint=footprint, actuators=actuators,
                       obstacles=obstacles,
                       input_rate_bounds=_input_rate_bounds(doc.input_rate_bounds, inputs))


# what the extended system of `actuators:` does not handle yet (issue 36): refused by name
_NOT_WITH_ACTUATORS = (("setpoint", "a run-time setpoint"),)


def _actuators(raw: Any, inputs: tuple, params: dict, input_bounds: tuple) -> tuple:
    """``actuators:`` (issue 36) as ActuatorSpec per actuated input, in the order of inputs
    (keys checked by the model: inputs; each entry exactly one of a lag > 0 or acceleration
    bounds); () without the field."""
    if not raw:
        return ()
    out = []
    for j, u in enumerate(inputs):
        a = raw.get(u)
        if a is None:
            continue
        if a.lag is not None:
            out.append(ActuatorSpec(input=u, kind="lag", lag=float(a.lag)))
            continue
        path = f"actuators.{u}.acceleration"
        lo = float(parse_expression(a.acceleration[0], params, f"{path}[0]").evalf())
        hi = float(parse_expression(a.acceleration[1], params, f"{path}[1]").evalf())
        for k, v in ((0, lo), (1, hi)):
            if not math.isfinite(v):
                raise SpecError(f"{path}[{k}]", "must be finite")
        if not lo < hi:
            raise SpecError(path, f"lower bound {lo:g} must be < upper bound {hi:g}")
        if not lo < 0 < hi:
            raise SpecError(path, "bounds must contain 0 strictly inside (the vehicle must be "
                                  "able to brake and to speed up)")
        vlo, vhi = input_bounds[j]
        if not vlo < 0 < vhi:
            raise SpecError(f"input_bounds.{u}", "with an acceleration input these bound the "
                                                 "velocity w_" + u + ", and must contain 0 "
                                                 "strictly inside")
        out.append(ActuatorSpec(input=u, kind="acceleration", bounds=(lo, hi)))
    return tuple(out)


def _check_actuator_combinations(doc, actuators: tuple, cost) -> None:
    """The fields the extended system of `actuators:` does not support yet: one line each."""
    if not actuators:
        return
    accel = [a.input for a in actuators if a.kind == "acceleration"]
    if doc.tolerance is not None and accel:
        raise SpecError("tolerance", f"not supported with an acceleration input (actuators."
                                     f"{accel[0]}): at rest the input a = 0 keeps the velocity "
                                     f"w_{accel[0]}, and the vehicle would coast away")
    given = {"setpoint": doc.setpoint == "runtime"}
    for field, what in _NOT_WITH_ACTUATORS:
        if given[field]:
            raise SpecError(field, f"{what} is not supported with actuators yet (issue 36)")


def _input_rate_bounds(raw: Any, inputs: tuple) -> tuple:
    """Optional rate limits |u_k - u_{k-1}| / dt <= R_j per input (units per second; the model
    checked the keys and that each is a finite number > 0): R_j per input, inf for an input
    without one; () without the field (nothing changes then)."""
    rates = tuple(float(raw[u]) if u in raw else math.inf for u in inputs) if raw else ()
    return rates if any(math.isfinite(r) for r in rates) else ()


MAX_DELAY_STEPS = 4   # mpc.input_delay <= MAX_DELAY_STEPS sampling times


def _input_delay(mpc) -> float:
    """mpc.input_delay in seconds (>= 0 and finite by the model), at most MAX_DELAY_STEPS
    sampling times (the runtime keeps that many committed inputs)."""
    delay, dt = float(mpc.input_delay), float(mpc.sampling_time)
    if delay > MAX_DELAY_STEPS * dt * (1 + 1e-12):
        raise SpecError("mpc.input_delay", f"must be <= {MAX_DELAY_STEPS} sampling times "
                                           f"({MAX_DELAY_STEPS * dt:g} s), got {delay:g}")
    return delay


def _per_input(raw: Mapping, field: str, inputs: tuple, missing: str) -> list:
    """The values of a mapping keyed by input name, in input order (keys checked by the model)."""
    for u in inputs:
        if u not in raw:
            raise SpecError(f"{field}.{u}", missing)
    return [raw[u] for u in inputs]


def _state_bounds(raw: Any, states: tuple, params: dict, setpoint: tuple) -> tuple:
    """Optional box bounds on original states, enforced at every sample x_1..x_H of the
    horizon; a fixed setpoint must lie strictly inside (a run-time one is checked by
    set_setpoint)."""
    out = [(-math.inf, math.inf)] * len(states)
    if raw is None:
        return tuple(out)
    for key, b in raw.items():
        label = key if IDENT_RE.match(key) else repr(key)
        if key not in states:
            raise SpecError(f"state_bounds.{label}", f"'{key}' is not a state")
        lo = float(parse_expression(b[0], params, f"state_bounds.{key}[0]").evalf())
        hi = float(parse_expression(b[1], params, f"state_bounds.{key}[1]").evalf())
        for k, v in ((0, lo), (1, hi)):
            if not math.isfinite(v):
                raise SpecError(f"state_bounds.{key}[{k}]", "must be finite")
        if not lo < hi:
            raise SpecError(f"state_bounds.{key}", f"lower bound {lo:g} must be < upper bound {hi:g}")
        i = states.index(key)
        d = setpoint[i]
        if not isinstance(d, sp.Symbol) and not lo < float(d) < hi:
            raise SpecError(f"state_bounds.{key}", f"the setpoint {float(d):g} must lie strictly "
                                                   f"inside [{lo:g}, {hi:g}]")
        out[i] = (lo, hi)
    return tuple(out)


def _path_constraints(raw: Any, symbols: dict, params: dict, x_syms: dict,
                      setpoint: tuple) -> tuple:
    """Optional constraints lower <= expr(x) <= upper, enforced like state_bounds at every
    sample x_1..x_H; a fixed setpoint must satisfy them strictly."""
    if not raw:
        return ()
    out = []
    for key, c in raw.items():
        label = key if IDENT_RE.match(key) else repr(key)
        path = f"path_constraints.{label}"
        if not IDENT_RE.match(key):
            raise SpecError(path, f"{key!r} is not an identifier ([A-Za-z_][A-Za-z0-9_]*)")
        expr = parse_expression(c.expr, symbols, f"{path}.expr")
        if not expr.free_symbols & set(x_syms.values()):
            raise SpecError(f"{path}.expr", "must depend on a state")
        bounds = []
        for k, b in enumerate(c.bounds):
            v = b if isinstance(b, float) and math.isinf(b) else \
                float(parse_expression(b, params, f"{path}.bounds[{k}]").evalf())
            if not (math.isfinite(v) or (v == -math.inf and k == 0) or (v == math.inf and k == 1)):
                raise SpecError(f"{path}.bounds[{k}]", "must be finite, or "
                                + ("-.inf" if k == 0 else ".inf"))
            bounds.append(v)
        lo, hi = bounds
        if not lo < hi:
            raise SpecError(f"{path}.bounds", f"lower bound {lo:g} must be < upper bound {hi:g}")
        if not (math.isfinite(lo) or math.isfinite(hi)):
            raise SpecError(f"{path}.bounds", "at least one bound must be finite")
        margin = 0.0
        if c.margin is not None:
            margin = float(parse_expression(c.margin, params, f"{path}.margin").evalf())
            if not (math.isfinite(margin) and margin >= 0):
                raise SpecError(f"{path}.margin", f"must be a finite number >= 0, got {margin:g}")
            if not lo + margin < hi - margin:
                raise SpecError(f"{path}.margin", f"{margin:g} leaves no room inside "
                                                  f"[{lo:g}, {hi:g}]")
        pc = PathConstraint(name=key, expr=expr, lower=lo, upper=hi, margin=margin)
        if not any(isinstance(d, sp.Symbol) for d in setpoint):
            at_d = expr.subs(dict(zip(x_syms.values(), setpoint))).evalf()
            plo, phi = pc.planned
            if not (at_d.is_real and plo < float(at_d) < phi):
                raise SpecError(path, f"the setpoint gives {key} = {sp.sstr(at_d)}, which must lie "
                                      f"strictly inside [{plo:g}, {phi:g}]"
                                      + (f" (the bounds less the margin {margin:g})" if margin else ""))
        out.append(pc)
    return tuple(out)


def _tolerance(raw: Any, states: tuple, params: dict, field: str = "tolerance",
               missing: str = "as precise as possible"):
    """The parking tolerance box (issue 20): None without the field, else one float per
    state, 0.0 for a state the field leaves out ("as precise as possible").  The same for
    ``field`` = "noise" (the measurement noise's sigma; a missing state is measured exactly)."""
    if raw is None:
        return None
    out = [0.0] * len(states)
    for key, v in raw.items():
        label = key if IDENT_RE.match(key) else repr(key)
        if key not in states:
            raise SpecError(f"{field}.{label}", f"'{key}' is not a state")
        val = complex(parse_expression(v, params, f"{field}.{key}").evalf())
        if not (math.isfinite(val.real) and val.imag == 0):
            raise SpecError(f"{field}.{key}", "must be finite")
        if not val.real > 0:
            raise SpecError(f"{field}.{key}", f"must be > 0, got {val.real:g} (leave the state "
                                              f"out for '{missing}')")
        out[states.index(key)] = float(val.real)
    return tuple(out)


def _drawing(raw, states: tuple, params: dict):
    """raw: a spec_model.DrawingModel (structure checked) or None."""
    if raw is None:
        return None

    def state(v, path):
        if v not in states:
            raise SpecError(path, f"{v!r} is not a state")
        return v

    def length(v, path):
        val = parse_expression(v, params, path)
        try:
            f = float(val)
        except TypeError:
            raise SpecError(path, "must be a number or a parameter") from None
        if not (math.isfinite(f) and f > 0):
            raise SpecError(path, "must be > 0")
        return f

    pos = list(states[:2]) if raw.position is None else raw.position
    pos = tuple(state(v, f"drawing.position[{i}]") for i, v in enumerate(pos))
    heading = None if raw.heading is None else state(raw.heading, "drawing.heading")
    body = raw.body
    bl = length(0.3 if body is None or body.length is None else body.length, "drawing.body.length")
    bw = length(0.6 * bl if body is None or body.width is None else body.width, "drawing.body.width")
    steering = None
    if raw.steering is not None:
        steering = (state(raw.steering.angle, "drawing.steering.angle"),
                    length(raw.steering.wheelbase, "drawing.steering.wheelbase"))
    tr = [(state(t.heading, f"drawing.trailers[{i}].heading"),
           length(t.length, f"drawing.trailers[{i}].length"))
          for i, t in enumerate(raw.trailers or [])]
    if (steering or tr) and heading is None:
        raise SpecError("drawing.heading", "required when steering or trailers are drawn")
    return DrawingSpec(position=pos, heading=heading, body_length=bl, body_width=bw,
                       steering=steering, trailers=tuple(tr))


def _footprint(raw, drawing):
    """raw: a spec_model.FootprintModel (each polygon simple and finite) or None.  It is
    placed as the drawing places the vehicle, so it needs drawing with a heading, and one
    trailer outline per drawn trailer."""
    if raw is None:
        return None
    if drawing is None:
        raise SpecError("footprint", "needs drawing (the outlines are placed about "
                                     "drawing.position along drawing.heading)")
    if drawing.heading is None:
        raise SpecError("footprint", "needs drawing.heading (the body's outline turns with it)")
    trailers = raw.trailers or []
    if len(trailers) != len(drawing.trailers):
        raise SpecError("footprint.trailers", f"expected {len(drawing.trailers)} outline"
                        f"{'s' if len(drawing.trailers) != 1 else ''} (one per drawing.trailers "
                        f"entry), got {len(trailers)}")

    def poly(vs):
        return tuple((float(x), float(y)) for x, y in vs)
    return FootprintSpec(body=poly(raw.body), trailers=tuple(poly(t) for t in trailers),
                         margin=float(raw.margin))


def _obstacles(raw, footprint, solver, actuators=()):
    """raw: a spec_model.ObstaclesModel or None.  The rows keep the footprint off the
    obstacles, so it needs one; only the riccati backend has the rows (nh_riccati's mixed
    rows, backend_riccati.c)."""
    if raw is None:
        return None
    if footprint is None:
        raise SpecError("obstacles", "needs footprint (the outlines kept off the obstacles)")
    if solver.backend != "riccati":
        raise SpecError("obstacles", "needs solver.backend riccati (the ipopt backend has no "
                                     "obstacle rows)")
    if actuators:   # the rows' sag bound and the stand-still safety assume x' = G(x) u
        raise SpecError("obstacles", "not supported with actuators yet (a vehicle with drift "
                                     "cannot stop at once)")
    return ObstaclesSpec(max=raw.max, max_vertices=raw.max_vertices, nearest=raw.nearest,
                         route_nodes=raw.route_nodes, route_ahead=raw.route_ahead)


def _cost(raw, n_x: int, n_u: int) -> CostSpec:
    """raw: a spec_model.CostModel (types and signs checked)."""
    q = _weights(raw.state_weights, n_x, "cost.state_weights")
    r = _weights(raw.input_weights, n_u, "cost.input_weights")
    degree = raw.degree
    if degree != "minimal":
        if raw.type == "quadratic":
            raise SpecError("cost.degree", "only applies to the tailored cost")
        degree = _number(degree, "cost.degree")
    tune_q = tune_r = False
    if raw.type == "tailored":
        q0, r0 = prior_weights(n_x, n_u)
        tune_q, tune_r = q is None, r is None
        q, r = q or q0, r or r0
    else:   # the quadratic baseline: Q = I, R = I unless given
        q, r = q or (1.0,) * n_x, r or (1.0,) * n_u
    return CostSpec(type=raw.type, state_weights=q, input_weights=r, degree=degree,
                    tune_state=tune_q, tune_input=tune_r)
