"""The C interface of a generated controller, as data: one source for <name>.h and Python.

codegen.py renders these tables into OUTDIR/<name>.h (templates/vehicle.h.j2), into
<name>_status_name (templates/vehicle.c.j2) and into the "interface" section of
controller.json: the cffi declarations (with the struct sizes of this vehicle), the status
and error tables and the option names.  controller.py reads only controller.json, so the
Python side never copies the C interface by hand (tests/test_interface.py compiles a C
program against <name>.h and compares every struct's layout with cffi's).

Solve outcomes and API errors are kept apart, like OSQP's osqp_status_type and
osqp_error_type: <name>_solve returns a STATUS (u is always usable), the functions that
change a handle's configuration return an ERROR code (0 = none).
"""
from __future__ import annotations

from typing import NamedTuple


class Code(NamedTuple):
    code: int
    name: str
    comment: str


class Field(NamedTuple):
    ctype: str
    name: str
    comment: str
    dims: tuple = ()        # product of named dimensions (H, H1 = H + 1, NX, NU); () = scalar


# returned by <name>_solve and in stats.status; <name>_set_setpoint returns 0 or
# INVALID_SETPOINT.  Numbers are part of the ABI: never renumber, only append.
# (6 was "no_memory", which was never returned: allocation failure is <name>_create
# returning NULL.)  Each code equals the runtime's NH_<NAME> (checked when <name>.c compiles).
STATUSES = (
    Code(0, "ok", "converged to tol"),
    Code(1, "acceptable", "converged to the acceptable level"),
    Code(2, "max_iter", "the step's budget of max_iter iterations spent: anytime rule; the next "
                         "step continues the unfinished solve"),
    Code(3, "timeout", "max_time exceeded (checked once per iteration): anytime rule"),
    Code(4, "solver_failure", "any other solver failure: anytime rule"),
    Code(5, "invalid_input", "NaN/Inf, |x_i| or |x_i - d_i| > MAX_ABS_STATE (1e12) in x (or NULL h/x/u), or x outside "
                             "the vehicle's domain (design.json \"domain\"): u = 0 (clipped), "
                             "no solve, warm start kept"),
    Code(7, "invalid_setpoint", "{name}_set_setpoint: d not finite, not a regular point, outside "
                                "the domain, state_bounds or path_constraints, or != SETPOINT of a "
                                "fixed-setpoint controller"),
    Code(8, "state_out_of_bounds", "x violates the spec's state_bounds or path_constraints (by "
                                   "more than 1e-3 of a row's range; a row's own bounds, not "
                                   "those less its margin): u = 0 (clipped), no solve, warm "
                                   "start kept"),
)

# returned by <name>_set_options and <name>_set_weights (the handle is unchanged on an error)
ERRORS = (
    Code(0, "none", "success"),
    Code(1, "invalid_options", "max_iter <= 0, tol <= 0 or max_time <= 0"),
    Code(2, "null_handle", "h == NULL"),
    Code(3, "invalid_weights", "q or r NULL, or a weight not finite or <= 0"),
)

# issue 34: appended to ERRORS only for a spec with `obstacles:` ({n}_set_obstacles)
OBSTACLE_ERRORS = (
    Code(4, "too_many_obstacles", "n < 0 or n > MAX_OBSTACLES"),
    Code(5, "obstacle_vertices", "an obstacle with fewer than 3 or more than "
                                 "MAX_OBSTACLE_VERTICES vertices (or NULL arrays with n > 0)"),
    Code(6, "obstacle_not_finite", "a vertex coordinate is NaN or infinite"),
    Code(7, "obstacle_not_simple", "an obstacle's boundary crosses or touches itself, or its "
                                   "area is zero"),
    Code(8, "obstacle_at_setpoint", "the footprint at the setpoint, grown by its margin, meets "
                                    "an obstacle"),
)


def errors(obstacles: bool = False) -> tuple:
    """The API error codes: ERRORS, plus OBSTACLE_ERRORS for a controller with obstacles."""
    return ERRORS + (OBSTACLE_ERRORS if obstacles else ())


OPTIONS = (
    Field("int", "max_iter", "per-step budget: iterations of all sub-solves of one solve together "
                              "(and one per sub-solve after the first); what is left unfinished "
                              "is continued by the next solve"),
    Field("double", "tol", "Ipopt tol (objective normalized by l(x0,0)*H*dt)"),
    Field("double", "max_time", "wall-clock deadline per solve, seconds"),
    Field("int", "print_level", "Ipopt print level (0 = silent)"),
    Field("int", "zero_initial_guess", "1: first solve starts from u = 0 and never retries"),
)

STATS = (
    Field("int", "status", "{NAME}_STATUS_*"),
    Field("int", "fallback", "1 if the returned input is the fallback (shifted previous plan or "
                             "u = 0)"),
    Field("int", "anytime", "1 if it is the cut solve's iterate, rolled out (anytime rule)"),
    Field("int", "iterations", "Ipopt iterations (all attempts)"),
    Field("double", "solve_ms", "wall-clock time of the call"),
    Field("double", "value", "unscaled optimal cost sum_k l(x_k,u_k) dt (value function)"),
    Field("double", "kkt", "KKT residual of the solver's last iterate (Ipopt: max(inf_pr, "
                           "inf_du); riccati: its scaled KKT error); NaN without a solve"),
    Field("double", "plan_u", "predicted inputs, row-major H x NU", ("H", "NU")),
    Field("double", "plan_x", "predicted states, (H+1) x NX, row 0 = x", ("H1", "NX")),
    Field("double", "setpoint", "the setpoint d this solve steered to (with obstacles: the "
                                "route's pose it followed, if any)", ("NX",)),
)

# issue 20, input delay: appended to STATS only for a controller generated with
# mpc.input_delay > 0 (without it the struct, the header and controller.json stay as they were)
DELAY_STATS = (
    Field("double", "x_pred", "the state predicted for the moment this solve's input starts "
                              "to act (x carried through the committed inputs, see "
                              "{NAME}_INPUT_DELAY); the OCP was solved from it", ("NX",)),
)


# appended to the stats only for a spec with `tolerance:` (issue 20; without it the header
# and the ABI stay as they were)
TOLERANCE_STATS = (
    Field("int", "at_rest", "1: the measured state is inside the parking tolerance "
                            "({NAME}_TOLERANCE, rest rule above): u = 0, no solve"),
)


# appended to the stats only for a spec with `noise:` (issue 20, the state estimator; without
# it the header and the ABI stay as they were)
ESTIMATE_STATS = (
    Field("double", "x_hat", "the filtered state (the estimate from this and the earlier "
                             "measurements, {NAME}_NOISE) the rest rule and the OCP used",
          ("NX",)),
)


def stats_fields(delay: bool = False, tolerance: bool = False, estimate: bool = False) -> tuple:
    """The stats struct's members: STATS, plus DELAY_STATS for a controller with input_delay,
    TOLERANCE_STATS for one with a parking tolerance and ESTIMATE_STATS for one with `noise:`
    (in that order)."""
    return (STATS + (DELAY_STATS if delay else ()) + (TOLERANCE_STATS if tolerance else ())
            + (ESTIMATE_STATS if estimate else ()))


# the functions, with {n} for the vehicle name: (comment in <name>.h, prototype)
FUNCTIONS = (
    ("defaults from the vehicle spec",
     "void {n}_default_options({n}_options *opt);"),
    ("allocates the solver once; opt == NULL -> defaults; returns NULL on failure (invalid\n"
     " * options or out of memory)",
     "{n}_handle *{n}_create(const {n}_options *opt);"),
    ("one MPC step from the measured state x[NX]; writes u[NU] (always within the bounds);\n"
     " * stats may be NULL; returns the status ({NAME}_STATUS_*)",
     "int {n}_solve({n}_handle *h, const double *x, double *u, {n}_stats *stats);"),
    ("the first-solve budget, for before the control loop starts: a cold solve from x0 with\n"
     " * budget_s seconds (max_time for this call only; at least 3000 iterations) whose plan warm-\n"
     " * starts the first solve from x0.  stats may be NULL; returns the status of that solve.\n"
     " * With obstacles (spec `obstacles:`, a run-time setpoint) it first searches a route to the\n"
     " * setpoint around them in up to 80 % of budget_s, which the later solves follow ({n}_route)",
     "int {n}_prepare({n}_handle *h, const double *x0, double budget_s, {n}_stats *stats);"),
    ("bytes {n}_create_in needs (any alignment): the whole controller in one block",
     "size_t {n}_work_size(void);"),
    ("the controller inside the caller's block mem[bytes] (e.g. a static buffer): nothing is\n"
     " * allocated, by create or by any solve (riccati backend; Ipopt allocates inside its solves).\n"
     " * NULL if bytes < {n}_work_size() or the options are invalid; {n}_destroy releases nothing",
     "{n}_handle *{n}_create_in(void *mem, size_t bytes, const {n}_options *opt);"),
    ("forget the warm start (next solve starts cold)",
     "void {n}_reset({n}_handle *h);"),
    ("options for the next solves (warm start kept); opt == NULL -> defaults.  Returns\n"
     " * {NAME}_ERROR_NONE, or {NAME}_ERROR_INVALID_OPTIONS / _NULL_HANDLE (h unchanged)",
     "int {n}_set_options({n}_handle *h, const {n}_options *opt);"),
    ("cost weights q[NX], r[NU] of eq:MPC_cost for the next solves (no rebuild; warm start\n"
     " * kept; the defaults are the spec's, design.json \"weights\").  Returns {NAME}_ERROR_NONE,\n"
     " * or {NAME}_ERROR_INVALID_WEIGHTS / _NULL_HANDLE (h unchanged)",
     "int {n}_set_weights({n}_handle *h, const double *q, const double *r);"),
    ("the current cost weights -> q[NX], r[NU] (either may be NULL)",
     "void {n}_get_weights(const {n}_handle *h, double *q, double *r);"),
    (None,
     "void {n}_destroy({n}_handle *h);"),
    ("change the setpoint d[NX] for the next solves (warm start kept).  Returns 0, or\n"
     " * {NAME}_STATUS_INVALID_SETPOINT (setpoint unchanged): d must be finite and a regular point\n"
     " * (|det A^T(d)| >= 1e-6 |det A^T(SETPOINT)|, see design.json \"regular_if\"); a controller\n"
     " * generated for a fixed setpoint accepts only that one.",
     "int {n}_set_setpoint({n}_handle *h, const double *d);"),
    ("the current setpoint -> d[NX]",
     "void {n}_get_setpoint(const {n}_handle *h, double *d);"),
    ("human-readable status name (\"unknown\" for a code that is not a status)",
     "const char *{n}_status_name(int status);"),
    ("RK4 with 'substeps' steps on x' = G(x) u over dt (reference plant)",
     "void {n}_plant_step(const double *x, const double *u, double dt, int substeps, double *x_next);"),
)

# issue 21, input rate limits: appended to FUNCTIONS only for a spec with input_rate_bounds
# (without it the header and controller.json stay as they were)
RATE_FUNCTIONS = (
    ("the input applied last, u[NU] (clipped to [LBU, UBU]; NULL: zero), for the next solve's\n"
     " * rate limit (RATE_BOUNDS): e.g. the drive's actual input when the controller starts or\n"
     " * takes over from another one.  Without it, it is the input the previous {n}_solve\n"
     " * returned (zero after create; reset and prepare keep it)",
     "void {n}_set_last_input({n}_handle *h, const double *u);"),
    ("the input applied last (see {n}_set_last_input) -> u[NU]",
     "void {n}_get_last_input(const {n}_handle *h, double *u);"),
)


# issue 34: appended to FUNCTIONS only for a spec with `obstacles:`
OBSTACLE_FUNCTIONS = (
    ("the obstacles for the next solves (issue 34): n simple polygons, convex or not, obstacle i\n"
     " * with n_vertices[i] vertices, all (x, y) pairs in xy in the setpoint's coordinates (a site's\n"
     " * own, up to MAX_ABS_STATE); n = 0 removes them.  Every plan keeps the footprint and its\n"
     " * margin off them, a setpoint whose footprint meets one is refused, a measured state whose\n"
     " * footprint overlaps one gets STATUS_STATE_OUT_OF_BOUNDS.  Returns {NAME}_ERROR_NONE or an\n"
     " * obstacle error, _NULL_HANDLE (obstacles unchanged on an error)",
     "int {n}_set_obstacles({n}_handle *h, int n, const int *n_vertices, const double *xy);"),
    ("the route {n}_prepare found to the setpoint around the obstacles (issue 34,\n"
     " * docs/parking.md), from the vehicle's progress along it to its end: up to max states into\n"
     " * x[max * NX] (row-major; x may be NULL).  Returns how many states are left, 0 without a\n"
     " * route (none found, none planned, a new setpoint since, or its last leg reached: the\n"
     " * solves then steer to the setpoint itself)",
     "int {n}_route(const {n}_handle *h, int max, double *x);"),
)


def functions(rate: bool = False, obstacles: bool = False) -> tuple:
    """The C API's functions: FUNCTIONS, plus RATE_FUNCTIONS for a controller with input
    rate limits and OBSTACLE_FUNCTIONS for one with obstacles."""
    return FUNCTIONS + (RATE_FUNCTIONS if rate else ()) + (OBSTACLE_FUNCTIONS if obstacles else ())


_C_DIM = {"H": "{NAME}_H", "H1": "({NAME}_H + 1)", "NX": "{NAME}_NX", "NU": "{NAME}_NU"}


def c_length(field: Field, NAME: str) -> str:
    """The array length of ``field`` in terms of the header's macros ('' for a scalar)."""
    return " * ".join(_C_DIM[d].format(NAME=NAME) for d in field.dims)


def length(field: Field, H: int, nx: int, nu: int) -> int:
    n = 1
    for d in field.dims:
        n *= {"H": H, "H1": H + 1, "NX": nx, "NU": nu}[d]
    return n


def _struct(fields, tag: str, H: int, nx: int, nu: int) -> str:
    members = " ".join(f"{f.ctype} {f.name}" + (f"[{length(f, H, nx, nu)}]" if f.dims else "") + ";"
                       for f in fields)
    return f"typedef struct {{ {members} }} {tag};"


def cdef(name: str, H: int, nx: int, nu: int, delay: bool = False,
         tolerance: bool = False, rate: bool = False,
         estimate: bool = False, obstacles: bool = False) -> str:
    """cffi declarations of the whole header (numeric array lengths, no macros)."""
    lines = [_struct(OPTIONS, f"{name}_options", H, nx, nu),
             _struct(stats_fields(delay, tolerance, estimate), f"{name}_stats", H, nx, nu),
             f"typedef struct {name}_handle {name}_handle;"]
    lines += [proto.format(n=name) for _, proto in functions(rate, obstacles)]
    return "\n".join(lines) + "\n"


def interface_json(name: str, H: int, nx: int, nu: int, delay: bool = False,
                   tolerance: bool = False, rate: bool = False,
                   estimate: bool = False, obstacles: bool = False) -> dict:
    """The "interface" section of controller.json."""
    return {
        "cdef": cdef(name, H, nx, nu, delay, tolerance, rate, estimate, obstacles),
        "statuses": {str(c.code): c.name for c in STATUSES},
        "errors": {str(c.code): c.name for c in errors(obstacles)},
        "options": {f.name: f.ctype for f in OPTIONS},
    }


def _aligned(decls, comments, width: int = 100) -> list:
    """C lines ``decl  /* comment */`` with the comments in one column, wrapped at ``width``."""
    col = max(len(d) for d in decls) + 1
    out = []
    for d, c in zip(decls, comments):
        words, lines, cur = c.split(), [], ""
        for w in words:
            if cur and col + 3 + len(cur) + 1 + len(w) + 3 > width:
                lines.append(cur)
                cur = w
            else:
                cur = f"{cur} {w}" if cur else w
        lines.append(cur)
        text = d.ljust(col) + "/* " + lines[0]
        for ln in lines[1:]:
            text += "\n" + " " * col + " * " + ln
        out.append(text + " */")
    return out


def template_context(name: str, delay: bool = False, tolerance: bool = False,
                     rate: bool = False, estimate: bool = False, obstacles: bool = False) -> dict:
    """What templates/vehicle.{h,c}.j2 need to render the same tables: the names, and the
    header's lines (declaration + aligned comment)."""
    NAME = name.upper()
    fmt = dict(name=name, NAME=NAME)
    stats = stats_fields(delay, tolerance, estimate)
    stats_decl = [f"    {f.ctype} {f.name}" + (f"[{c_length(f, NAME)}]" if f.dims else "") + ";"
                  for f in stats]
    return dict(
        statuses=list(STATUSES),
        options=list(OPTIONS),
        status_lines=_aligned([f"#define {NAME}_STATUS_{c.name.upper()} {c.code}" for c in STATUSES],
                              [c.comment.format(**fmt) for c in STATUSES]),
        error_lines=_aligned([f"#define {NAME}_ERROR_{c.name.upper()} {c.code}"
                              for c in errors(obstacles)],
                             [c.comment for c in errors(obstacles)]),
        option_lines=_aligned([f"    {f.ctype} {f.name};" for f in OPTIONS],
                              [f.comment for f in OPTIONS]),
        stats_lines=_aligned(stats_decl, [f.comment.format(**fmt) for f in stats]),
        functions=[(None if c is None else c.format(n=name, NAME=NAME), proto.format(n=name))
                   for c, proto in functions(rate, obstacles)],
    )
