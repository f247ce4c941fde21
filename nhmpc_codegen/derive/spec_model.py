"""The structure of a vehicle YAML as a pydantic v2 model (extra="forbid", strict types).

The model checks what does not depend on other fields: which keys exist, their types,
ranges and defaults, and (context-free) the expression whitelist of spec.parse_expression.
What relates fields to each other (names used in expressions, one vector field per input,
list lengths = number of states, the setpoint inside the bounds, ...) is spec.py's
semantic validation, run as this model's after-validator.  :func:`spec_error` turns a
pydantic error into the one-line ``<field path>: <what is wrong>`` SpecError that spec.py has
always raised (same paths, same words), and
:func:`json_schema` is what ``nhmpc-gen --schema`` prints.
"""
from __future__ import annotations

import re
import typing
from typing import Any, Dict, List, Literal, Optional, Union

from pydantic import (BaseModel, BeforeValidator, ConfigDict, Field, PrivateAttr, StrictBool,
                      StrictFloat,
                      StrictInt, StrictStr, ValidationError, ValidationInfo, WithJsonSchema,
                      field_validator, model_validator)
from pydantic_core import PydanticCustomError
from typing_extensions import Annotated

from .expressions import (C_KEYWORDS, CONSTANTS, FUNCTIONS, LITERALS, NAME_RE, SpecError,
                          _comma_split_hint, _float, _identifier, _number, _typename,
                          parse_expression)
from .expressions import _names as _name_list

SCHEMA_ID = "urn:nhmpc-codegen:vehicle-spec"


def _fail(kind: str, message: str):
    # the message goes through the context: pydantic formats templates, user text has braces
    raise PydanticCustomError(kind, "{message}", {"message": message})


class _AnyName(dict):
    """Symbols for the context-free whitelist check: every name that is not a function or
    constant is accepted here (spec.py's semantic pass resolves the names)."""

    def __contains__(self, name):
        return name not in FUNCTIONS and name not in CONSTANTS

    def __getitem__(self, name):
        import sympy as sp
        return sp.Symbol(name)


def _expression(value: Any) -> Any:
    """A number or an expression string within spec.parse_expression's whitelist."""
    try:
        parse_expression(value, _AnyName(), "")
    except SpecError as exc:
        _fail("expression", exc.message)
    return value


def _state_name(value: Any) -> Any:
    if not isinstance(value, str):
        _fail("state_name", f"{value!r} is not a state")
    return value


_EXPR_SCHEMA = {"anyOf": [{"type": "number"}, {"type": "string"}],
                "description": "a number or an expression: numbers, names, + - * / **, "
                               "parentheses, pi, sin cos tan sinh cosh tanh exp log sqrt"}
Expr = Annotated[Union[StrictInt, StrictFloat, StrictStr], BeforeValidator(_expression),
                 WithJsonSchema(_EXPR_SCHEMA)]
StateName = Annotated[StrictStr, BeforeValidator(_state_name)]
Positive = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
Pair = Annotated[List[Expr], Field(min_length=2, max_length=2)]


def _bound(value: Any) -> Any:
    """A bound of a path constraint: an expression, or +-.inf for a one-sided constraint."""
    if isinstance(value, float) and value in (float("inf"), float("-inf")):
        return value
    return _expression(value)


Bound = Annotated[Union[StrictInt, StrictFloat, StrictStr], BeforeValidator(_bound),
                  WithJsonSchema({"anyOf": [_EXPR_SCHEMA, {"enum": [".inf", "-.inf"]}],
                                  "description": "an expression, or .inf / -.inf (YAML) for "
                                                 "no bound on that side"})]


def _name(value: Any) -> Any:
    import keyword
    if not isinstance(value, str) or not NAME_RE.match(value) or len(value) > 48:
        _fail("name", f"{value!r} must match [a-z][a-z0-9_]* (at most 48 characters)")
    if value in C_KEYWORDS or keyword.iskeyword(value):
        _fail("name", f"'{value}' is a C keyword")
    return value


def _names(value: Any) -> Any:
    return list(_name_list(value, "")) if isinstance(value, list) else value


def _degree(value: Any) -> Any:
    if isinstance(value, str):
        if value != "minimal":
            _fail("degree", f"must be 'minimal' or a number > 0, got {value!r}")
        return value
    _float(value, "", positive=True)     # SpecError, located by spec_error
    return value


def _parameter(value: Any) -> Any:
    _number(value, "")                   # exact numbers only, |n| <= 1e15, finite
    return value


def _reserved() -> tuple:
    import keyword
    c_keywords = sorted(set(C_KEYWORDS) | set(keyword.kwlist))
    names = sorted(set(FUNCTIONS) | set(CONSTANTS) | set(LITERALS))
    return c_keywords, names


_C_KEYWORDS, _RESERVED = _reserved()
_IDENTIFIER_SCHEMA = {"type": "string", "pattern": r"^[A-Za-z_][A-Za-z0-9_]*$", "maxLength": 64,
                      "not": {"enum": _RESERVED}}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


def _weights_check(value: Any, info: ValidationInfo) -> Any:
    """spec.py's order: a list, of the right length, then each weight (by the model)."""
    key = "controller_states" if info.field_name == "state_weights" else "inputs"
    names = (info.context or {}).get(key)
    if value is None or value == "auto" or names is None:
        return value
    n = len(names)
    if not isinstance(value, list):
        raise SpecError("", f"expected 'auto' or a list of {n} numbers, got {_typename(value)}")
    if len(value) != n:
        raise SpecError("", f"expected {n} weights, got {len(value)}")
    return value


class CostModel(_Strict):
    type: Literal["tailored", "quadratic"] = "tailored"
    state_weights: Optional[Union[Literal["auto"], List[Positive]]] = Field(
        None, description="q_i > 0 on z_1..z_n (tailored) or diag(Q) (quadratic); omitted or "
                          "'auto': chosen by nhmpc-gen's tuner (tailored), 1 (quadratic)")
    input_weights: Optional[Union[Literal["auto"], List[Positive]]] = Field(
        None, description="r_j > 0; omitted or 'auto': chosen by nhmpc-gen's tuner (tailored), "
                          "1 (quadratic)")
    degree: Annotated[Union[Literal["minimal"], Positive], BeforeValidator(_degree)] = Field(
        "minimal", description="tailored only: 'minimal' or a number d > 0")

    _weights = field_validator("state_weights", "input_weights", mode="before")(_weights_check)


class MpcModel(_Strict):
    sampling_time: Positive = 0.25
    horizon: Annotated[int, Field(strict=True, ge=1, le=1000)] = 60
    substeps: Annotated[int, Field(strict=True, ge=1, le=100)] = 4
    # issue 20, input delay: seconds from a measurement to the moment its input acts
    input_delay: Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)] = Field(
        0.0, description="seconds between a measurement and the moment the input computed "
                         "from it starts to act (0 <= input_delay <= 4 sampling times; 0: none)")
    # issue 21: path rows (state_bounds, path_constraints, the domain's) also between samples
    path_between_samples: Union[StrictBool, Literal["midpoint"]] = Field(
        False, description="true: the path rows (state_bounds, path_constraints, the domain's) "
                           "also hold at the RK4 substep states inside every sampling "
                           "interval (rows c(x(t)) of stage k's x_k and u_k), not only at the "
                           "sampling instants; midpoint: at one of them only, the substep "
                           "state nearest the middle of the interval (one set of rows instead "
                           "of substeps - 1); false (default): only at the instants (no "
                           "effect without path rows)")


class SolverModel(_Strict):
    max_iter: Annotated[int, Field(strict=True, ge=1, le=100000)] = 500   # the per-step budget
    tol: Positive = 1.0e-10
    max_time: Positive = Field(0.25, description="wall-clock deadline per solve, seconds")
    backend: Literal["ipopt", "riccati"] = "riccati"


class BodyModel(_Strict):
    length: Optional[Expr] = None
    width: Optional[Expr] = None


class SteeringModel(_Strict):
    angle: StateName
    wheelbase: Expr


class TrailerModel(_Strict):
    heading: StateName
    length: Expr


class PathConstraintModel(_Strict):
    expr: Expr = Field(description="a function of the states and parameters")
    bounds: Annotated[List[Bound], Field(min_length=2, max_length=2)] = Field(
        description="[lower, upper]; one side may be .inf / -.inf")
    margin: Optional[Expr] = Field(
        None, description="back-off (>= 0, in the expression's units): the OCP plans within "
                          "[lower + margin, upper - margin] so that what the plant does between "
                          "the rows' instants stays within [lower, upper]; a measured state is "
                          "checked against [lower, upper] (default 0)")


class DrawingModel(_Strict):
    position: Optional[Annotated[List[StateName], Field(min_length=2, max_length=2)]] = None
    heading: Optional[StateName] = None
    body: Optional[BodyModel] = None
    steering: Optional[SteeringModel] = None
    trailers: Optional[List[TrailerModel]] = None


def _polygon(value: Any) -> Any:
    """A footprint polygon (issue 34): >= 3 vertices [x, y] of finite numbers, a simple
    polygon (its boundary does not cross itself; shapely's validity).  SpecError paths are
    relative to the polygon ("", "[i]", "[i][j]")."""
    from .footprint_check import check_simple_polygon
    if not isinstance(value, list):
        raise SpecError("", f"expected a list of [x, y] vertices, got {_typename(value)}")
    if len(value) < 3:
        raise SpecError("", f"expected at least 3 vertices [x, y], got {len(value)}")
    for i, v in enumerate(value):
        if not isinstance(v, list) or len(v) != 2:
            raise SpecError(f"[{i}]", f"expected a vertex [x, y], got {_typename(v)}"
                                      + ("" if not isinstance(v, list) else
                                         f" of {len(v)} entries"))
        for j, c in enumerate(v):
            _float(c, f"[{i}][{j}]")
    problem = check_simple_polygon([(float(a), float(b)) for a, b in value])
    if problem:
        raise SpecError("", problem)
    return value


_POLYGON_SCHEMA = {"type": "array", "minItems": 3,
                   "items": {"type": "array", "minItems": 2, "maxItems": 2,
                             "items": {"type": "number"}},
                   "description": "a simple polygon: >= 3 vertices [x, y] in metres, its "
                                  "boundary not crossing itself"}
Polygon = Annotated[List[List[Union[StrictInt, StrictFloat]]], BeforeValidator(_polygon),
                    WithJsonSchema(_POLYGON_SCHEMA)]


class FootprintModel(_Strict):
    """The vehicle's body as polygons (issue 34): host-side data for clearance, scenes and
    the figure; the generated C does not use it (yet)."""
    body: Polygon = Field(description="the body's outline in its own frame: x forward along "
                                      "drawing.heading, y to the left, about the reference "
                                      "point drawing.position (metres)")
    trailers: Optional[List[Polygon]] = Field(
        None, description="one outline per drawing.trailers entry, in that trailer's frame "
                          "about its axle (x forward along its heading)")
    margin: Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)] = Field(
        0.0, description="clearance to keep (metres, >= 0): the outlines grown by it are the "
                         "ones that must stay off obstacles")


class ObstaclesModel(_Strict):
    """How many run-time obstacles the controller is sized for (issue 34, item 2)."""
    max: Annotated[int, Field(strict=True, ge=1, le=256)] = Field(
        64, description="obstacles set_obstacles accepts at most (1..256)")
    max_vertices: Annotated[int, Field(strict=True, ge=3, le=64)] = Field(
        16, description="vertices per obstacle at most (3..64)")
    nearest: Annotated[int, Field(strict=True, ge=1, le=16)] = Field(
        4, description="convex pieces of obstacles each body keeps off in every interval of a "
                       "plan: the nearest ones to it in the plan before (1..16)")
    route_nodes: Annotated[int, Field(strict=True, ge=0, le=2_000_000)] = Field(
        50000, description="nodes of the route search <name>_prepare runs around the obstacles "
                           "(hybrid A* over the vehicle's motion primitives; 0: no route; "
                           "needs setpoint: runtime)")
    route_ahead: Annotated[int, Field(strict=True, ge=1, le=1000)] = Field(
        2, description="route nodes (sampling intervals) between the vehicle's progress along "
                       "the route and the setpoint each solve steers to")


class ActuatorModel(_Strict):
    """One input's drive (issue 36): a first-order velocity loop or an acceleration input."""
    lag: Optional[Positive] = Field(
        None, description="seconds > 0: the velocity w follows the command u with "
                          "w' = (u - w)/lag (the controller's input is the command u)")
    acceleration: Optional[Pair] = Field(
        None, description="[lower, upper] (contains 0): the input is the acceleration "
                          "a = w' within these bounds; input_bounds of this input then "
                          "bound its velocity w")

    @model_validator(mode="after")
    def _one_kind(self):
        if (self.lag is None) == (self.acceleration is None):
            raise SpecError("", "give exactly one of lag or acceleration" if self.lag is None
                            else "give lag or acceleration, not both")
        return self


Names = Annotated[List[StrictStr], Field(min_length=1), BeforeValidator(_names),
                  WithJsonSchema({"type": "array", "minItems": 1, "uniqueItems": True,
                                  "items": _IDENTIFIER_SCHEMA})]


class SpecDocument(_Strict):
    """A vehicle x' = G(x) u (eq:system), as written in the YAML file."""
    name: Annotated[StrictStr, BeforeValidator(_name),
                    WithJsonSchema({"type": "string", "pattern": "^[a-z][a-z0-9_]*$",
                                    "maxLength": 48, "not": {"enum": _C_KEYWORDS},
                                    "description": "C identifier, prefix of every symbol"})]
    description: Optional[StrictStr] = None
    states: Names
    inputs: Names
    parameters: Optional[Dict[StrictStr, Annotated[Union[StrictInt, StrictFloat],
                                                   BeforeValidator(_parameter)]]] = Field(
        None, description="numeric constants usable in expressions")
    vector_fields: Dict[StrictStr, List[Expr]] = Field(
        description="one list of len(states) expressions per input")
    setpoint: Optional[Union[Literal["runtime"], List[Expr]]] = Field(
        None, description="numbers or constant expressions (default: origin), or 'runtime'")
    input_bounds: Dict[StrictStr, Pair] = Field(description="[lower, upper] per input, contains 0")
    state_bounds: Optional[Dict[StrictStr, Pair]] = Field(
        None, description="optional [lower, upper] per state; the setpoint strictly inside")
    path_constraints: Optional[Dict[StrictStr, PathConstraintModel]] = Field(
        None, description="name: {expr, bounds}: lower <= expr(x) <= upper at x_1..x_H of every "
                          "plan (hitch angles, walls); the setpoint strictly inside")
    input_rate_bounds: Optional[Dict[StrictStr, Positive]] = Field(
        None, description="optional max |u_k - u_{k-1}| / dt per input (units per second): "
                          "between consecutive inputs of every plan, and between the first one "
                          "and the input applied last")
    # issue 36: the drive's dynamics per input; the controller's state is then the states
    # followed by the velocities w_<input> of the inputs listed here (in the order of inputs)
    actuators: Optional[Dict[StrictStr, ActuatorModel]] = Field(
        None, description="optional, per input: {lag: SECONDS} (the velocity follows the "
                          "command with a first-order lag) or {acceleration: [lower, upper]} "
                          "(the input is the acceleration); the controller's state gains "
                          "w_<input>, the actual velocity, after the states")
    cost: Optional[CostModel] = None
    mpc: Optional[MpcModel] = None
    solver: Optional[SolverModel] = None
    drawing: Optional[DrawingModel] = None
    # the vehicle's body (issue 34): placed as drawing places the vehicle
    footprint: Optional[FootprintModel] = Field(
        None, description="optional outlines of the body and trailers (needs drawing with a "
                          "heading): clearance to obstacles in nhmpc-sim --scene and the "
                          "figure; with obstacles: also the controller's")
    # obstacles given at run time (issue 34, item 2): the controller keeps the footprint off them
    obstacles: Optional[ObstaclesModel] = Field(
        None, description="optional sizing of the run-time obstacles (needs footprint): simple "
                          "polygons set with <name>_set_obstacles / Controller.set_obstacles, "
                          "which every plan keeps the footprint and its margin off")
    # parking tolerance (issue 20): per state, in state units; a missing state: as precise
    # as possible
    tolerance: Optional[Dict[StrictStr, Expr]] = Field(
        None, description="optional parking tolerance > 0 per state (state units): inside this "
                          "box around the setpoint the controller rests (u = 0, no solve)")
    # measurement noise (issue 20, item 3): per state, the standard deviation (state units);
    # a missing state is measured exactly.  With it the controller filters its measurements
    # (an extended Kalman filter on the same model) before the rest rule and the solve.
    noise: Optional[Dict[StrictStr, Expr]] = Field(
        None, description="optional standard deviation > 0 of the measurement noise per state "
                          "(state units; a missing state is measured exactly): the controller "
                          "then filters its measurements (extended Kalman filter)")

    _vehicle: Any = PrivateAttr(None)

    # Checks that need an earlier field (the states, the inputs) run before the field's own
    # type checks, in the order spec.py always reported them (keys, then lengths, then
    # entries).  They raise spec.SpecError with a path relative to the field ("", ".key",
    # "[i]"); spec_error prefixes the field's location.
    @field_validator("inputs", mode="before")
    @classmethod
    def _inputs_vs_states(cls, value, info: ValidationInfo):
        states = info.data.get("states")
        if states is None or not isinstance(value, list):
            return value
        inputs = _name_list(value, "")
        clash = set(states) & set(inputs)
        if clash:
            raise SpecError("", f"name '{sorted(clash)[0]}' is also a state")
        if len(inputs) >= len(states):
            raise SpecError("", f"need fewer inputs than states (got {len(inputs)} inputs, "
                                f"{len(states)} states)")
        return value

    @field_validator("parameters", mode="before")
    @classmethod
    def _parameter_names(cls, value, info: ValidationInfo):
        if not isinstance(value, dict):
            return value
        taken = set(info.data.get("states") or ()) | set(info.data.get("inputs") or ())
        for k, v in value.items():
            _identifier(k, f".{k}")
            if k in taken:
                raise SpecError(f".{k}", f"name '{k}' is also a state or input")
            _number(v, f".{k}")
        return value

    @field_validator("vector_fields", "input_bounds", mode="before")
    @classmethod
    def _per_input(cls, value, info: ValidationInfo):
        inputs = info.data.get("inputs")
        if inputs is None or not isinstance(value, dict):
            return value
        missing = ("missing vector field for this input" if info.field_name == "vector_fields"
                   else "missing bounds for this input")
        for key in value:
            if key not in inputs:
                raise SpecError(f".{key}", f"'{key}' is not an input")
        for u in inputs:
            if u not in value:
                raise SpecError(f".{u}", missing)
        states = info.data.get("states")
        for u in inputs:
            col = value[u]
            if info.field_name == "input_bounds":
                if not isinstance(col, list) or len(col) != 2:
                    raise SpecError(f".{u}", "expected [lower, upper]")
            elif states is not None:
                if not isinstance(col, list):
                    raise SpecError(f".{u}", f"expected a list of {len(states)} expressions, "
                                       f"got {_typename(col)}")
                if len(col) != len(states):
                    raise SpecError(f".{u}", f"expected {len(states)} entries (one per state), "
                                       f"got {len(col)}{_comma_split_hint(col)}")
        return value

    @field_validator("input_rate_bounds", "actuators", mode="before")
    @classmethod
    def _input_keys(cls, value, info: ValidationInfo):
        """Keyed by input name (input_rate_bounds: each input optional)."""
        inputs = info.data.get("inputs")
        if inputs is None or not isinstance(value, dict):
            return value
        for key in value:
            label = key if isinstance(key, str) and _IDENT.match(key) else repr(key)
            if key not in inputs:
                raise SpecError(f".{label}", f"'{key}' is not an input")
        return value

    @field_validator("setpoint", mode="before")
    @classmethod
    def _setpoint(cls, value, info: ValidationInfo):
        if value is None or value == "runtime":
            return value
        states = info.data.get("states")
        n = "n" if states is None else len(states)
        if not isinstance(value, list):
            raise SpecError("", f"expected a list of {n} numbers or 'runtime', got {_typename(value)}")
        if states is not None and len(value) != len(states):
            raise SpecError("", f"expected {len(states)} entries (one per state), "
                                f"got {len(value)}{_comma_split_hint(value)}")
        for i, v in enumerate(value):
            try:
                _expression(v)
            except PydanticCustomError as exc:
                raise SpecError(f"[{i}]", exc.context["message"]) from None
        return value

    @field_validator("state_bounds", "tolerance", "noise", mode="before")
    @classmethod
    def _state_keys(cls, value, info: ValidationInfo):
        """Keyed by state name (state_bounds: each a pair)."""
        states = info.data.get("states")
        if states is None or not isinstance(value, dict):
            return value
        if info.field_name in ("tolerance", "noise"):   # with actuators: w_<input> too
            states = (info.context or {}).get("controller_states") or states
        for key, b in value.items():
            label = key if isinstance(key, str) and _IDENT.match(key) else repr(key)
            if key not in states:
                raise SpecError(f".{label}", f"'{key}' is not a state")
            if info.field_name == "state_bounds" and not (isinstance(b, list) and len(b) == 2):
                raise SpecError(f".{key}", "expected [lower, upper]")
        return value

    @model_validator(mode="after")
    def _semantics(self, info: ValidationInfo):
        """The cross-field checks: the validation context's ``semantics`` (spec.py's
        vehicle_from_document, handed in so that this module needs nothing above it) builds
        the VehicleSpec and raises SpecError."""
        semantics = (info.context or {}).get("semantics")
        self._vehicle = semantics(self) if semantics is not None else None
        return self

    @property
    def vehicle(self):
        """The validated :class:`nhmpc_codegen.derive.spec.VehicleSpec` (None when validated
        without spec.py's semantics in the context)."""
        return self._vehicle


# ----------------------------------------------------------------- errors -> SpecError
_LIST_MESSAGES = {   # loc pattern ('*' = any key) -> message for a wrong type / length
    ("setpoint",): "expected a list of {n_x} numbers or 'runtime', got {got}",
    ("vector_fields", "*"): "expected a list of {n_x} expressions, got {got}",
    ("input_bounds", "*"): "expected [lower, upper]",
    ("state_bounds", "*"): "expected [lower, upper]",
    ("path_constraints", "*", "bounds"): "expected [lower, upper]",
    ("cost", "state_weights"): "expected a list of {n_x} numbers, got {got}",
    ("cost", "input_weights"): "expected a list of {n_u} numbers, got {got}",
    ("drawing", "position"): "expected [x_state, y_state]",
    ("drawing", "trailers"): "expected a list of {{heading, length}}",
    ("states",): "expected a non-empty list of names, got {got}",
    ("inputs",): "expected a non-empty list of names, got {got}",
}
_LIST_ERRORS = {"list_type", "too_short", "too_long", "setpoint"}
_OWN_KINDS = {"expression", "state_name", "name", "degree"}   # raised by this module: as is
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _path(loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            label = part if _IDENT.match(part) else repr(part)
            out += f".{label}" if out else label
    return out


def _unwrap(tp):
    """The model / container behind Optional[...] and Annotated[...]."""
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
        elif origin is Union:
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) != 1:
                return tp
            tp = args[0]
        else:
            return tp


def _model_at(loc):
    """The pydantic model class at ``loc`` (None if there is none)."""
    tp = SpecDocument
    for part in loc:
        tp = _unwrap(tp)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            if part not in tp.model_fields:
                return None
            tp = tp.model_fields[part].annotation
        elif typing.get_origin(tp) in (list, List):
            tp = typing.get_args(tp)[0]
        elif typing.get_origin(tp) in (dict, Dict):
            tp = typing.get_args(tp)[1]
        else:
            return None
    tp = _unwrap(tp)
    return tp if isinstance(tp, type) and issubclass(tp, BaseModel) else None


def _raw_at(data, loc):
    node = data
    for part in loc:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def _list_message(loc, data):
    for pattern, msg in _LIST_MESSAGES.items():
        if len(pattern) == len(loc) and all(p in ("*", q) for p, q in zip(pattern, loc)):
            n_x = len(data["states"]) if isinstance(data.get("states"), list) else "n"
            acts = data.get("actuators")
            if pattern == ("cost", "state_weights") and isinstance(n_x, int) \
                    and isinstance(acts, dict):   # and one per velocity w_<input> (issue 36)
                n_x += sum(1 for u in data.get("inputs") or () if u in acts)
            n_u = len(data["inputs"]) if isinstance(data.get("inputs"), list) else "m"
            return msg.format(n_x=n_x, n_u=n_u, got=_typename(_raw_at(data, loc)))
    return None


def _message(err: dict, loc: tuple, data: dict) -> tuple:
    """(path, message) of one pydantic error, in spec.py's words."""
    kind, value, ctx = err["type"], err.get("input"), err.get("ctx") or {}
    if kind == "extra_forbidden":
        key = loc[-1]
        if not isinstance(key, str):
            return _path(loc[:-1]) or "spec", f"field names must be strings, got {key!r}"
        model = _model_at(loc[:-1])
        allowed = ", ".join(model.model_fields) if model else ""
        return _path(loc), f"unknown field (allowed: {allowed})"
    if kind == "missing":
        return _path(loc), "required field is missing"
    if kind in _LIST_ERRORS or (kind == "dict_type" and _list_message(loc, data)):
        msg = _list_message(loc, data)
        if msg is not None:
            return _path(loc), msg
    if kind in ("model_type", "model_attributes_type", "dict_type"):
        return _path(loc), f"expected a mapping, got {_typename(value)}"
    if kind in ("float_type", "float_parsing"):
        return _path(loc), f"expected a number, got {_typename(value)}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return _path(loc), f"expected an integer, got {_typename(value)}"
    if kind == "string_type":
        if loc and loc[-1] == "[key]":
            return _path(loc[:-2]) or "spec", f"field names must be strings, got {loc[-2]!r}"
        return _path(loc), (f"expected text, got {_typename(value)}" if loc == ("description",)
                            else f"expected a name, got {_typename(value)}")
    if kind == "finite_number":
        return _path(loc), f"must be finite, got {value!r}"
    if kind == "greater_than":
        return _path(loc), f"must be > {ctx['gt']:g}, got {value!r}"
    if kind == "greater_than_equal":
        ge = ctx["ge"]
        ge = f"{ge:g}" if isinstance(ge, float) else ge     # mpc.input_delay's 0.0: "0"
        return _path(loc), f"must be >= {ge}, got {value!r}"
    if kind == "less_than_equal":
        return _path(loc), f"must be <= {ctx['le']}, got {value!r}"
    if kind == "literal_error":
        if loc == ("solver", "backend"):
            return _path(loc), f"must be one of ipopt, riccati, got {value!r}"
        return _path(loc), f"must be {ctx.get('expected')}, got {value!r}"
    if kind in ("too_short", "too_long"):
        return _path(loc), f"expected {ctx.get('min_length', ctx.get('max_length'))} entries"
    msg = err["msg"]
    if kind in _OWN_KINDS:
        return _path(loc), msg
    return _path(loc), msg[:1].lower() + msg[1:]


def check_field_names(data, loc=()) -> None:
    """pydantic ignores non-string keys of a model's mapping; spec.py always refused them."""
    if isinstance(data, dict) and (not loc or _model_at(loc) is not None):
        for key, value in data.items():
            if not isinstance(key, str):
                raise SpecError(_path(loc) or "spec", f"field names must be strings, got {key!r}")
            if _model_at(loc + (key,)) is not None or isinstance(value, list):
                check_field_names(value, loc + (key,))
    elif isinstance(data, list) and loc:
        for i, item in enumerate(data):
            if _model_at(loc + (i,)) is not None:
                check_field_names(item, loc + (i,))


def _without_union_tags(errors) -> list:
    """The weights are 'auto' or a list (text other than 'auto' is refused by _weights_check
    before the union is tried): report the list member's errors at the field's own path,
    without the member tag pydantic puts into loc, and drop the 'auto' member's."""
    def tag(p, kind):
        return isinstance(p, str) and p.startswith(kind)
    return [dict(err, loc=tuple(p for p in err["loc"] if not tag(p, "list[")))
            for err in errors if not any(tag(p, "literal[") for p in err["loc"])] or errors


def spec_error(exc: ValidationError, data: dict):
    """The one SpecError to report for ``exc`` (spec.py's paths and wording)."""
    errors = _without_union_tags(exc.errors(include_url=False))
    for err in errors:   # a semantic check's own SpecError (absolute path) wins as it is
        inner = (err.get("ctx") or {}).get("error")
        if isinstance(inner, SpecError) and err["loc"] == ():
            return inner

    fields = list(SpecDocument.model_fields)

    def rank(item):
        """spec.py's order: unknown then missing top-level keys, then field by field; within
        a field the outer problem (keys, list length) before its entries'."""
        i, err = item
        loc, kind = err["loc"], err["type"]
        if not loc:
            return (len(fields) + 1, 0, 0, i)
        if len(loc) == 1 and kind in ("extra_forbidden", "missing"):
            return (-2 if kind == "extra_forbidden" else -1, 0, 0, i)
        top = fields.index(loc[0]) if loc[0] in fields else len(fields)
        keyed = kind in ("extra_forbidden", "missing")
        return (top, len(loc) - keyed, 0 if kind == "extra_forbidden" else 1 if keyed else 2, i)

    _, err = min(enumerate(errors), key=rank)
    loc = tuple(err["loc"])
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, SpecError):   # a before-validator that reuses spec.py's checks
        # its path is relative to the field: "", ".key" or "[i]" (spec.py's own labels)
        return SpecError(_path(loc) + inner.path, inner.message)
    return SpecError(*_message(err, loc, data))


def json_schema() -> dict:
    """JSON Schema (draft 2020-12) of a vehicle YAML: what ``nhmpc-gen --schema`` prints and
    nhmpc_codegen/vehicle.schema.json ships.  It checks the structure; the cross-field
    rules (names in expressions, lengths = number of states, ...) need nhmpc-gen."""
    schema = SpecDocument.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID, **schema}
