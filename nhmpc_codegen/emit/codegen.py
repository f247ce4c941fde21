"""Write a stand-alone, buildable C controller directory for one vehicle.

OUTDIR/
  <name>_funcs.c/.h   CasADi-generated stage functions (size independent of H, see ocp.py);
                      the .c includes its .h and exports only the stage functions
  <name>.c/.h         thin generated API over the runtime (templates/vehicle.*.j2)
  <name>_demo.c       pure-C closed-loop simulation
  nhmpc_runtime.c/.h  copied from c_runtime/
  Makefile            `make` -> lib<name>.a, lib<name>.so, <name>_demo
                      (`make firmware` -> <name>_firmware.elf, riccati backend only)
  firmware/           board files for `make firmware` (copied from firmware/, riccati only)
  controller.json     name, dims, bounds, setpoint, dt, H, G(x) as strings, and the C
                      interface (cffi declarations, statuses, errors, options; interface.py)

Output is deterministic: no timestamps, no absolute paths.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import casadi as ca
import sympy as sp
import jinja2

from . import interface
from ._resources import data_dir
from .ocp import intersample_rows, obstacle_rows, stage_functions
from .report import path_constraints_json

# nh_math.h: the deterministic sin, cos, exp, log, pow, ... of the runtime and <name>_funcs.c
RUNTIME_FILES = ("nhmpc_runtime.c", "nhmpc_runtime.h", "nh_math.h")
# the obstacles' geometry (issue 34): only for a spec with `obstacles:`
OBSTACLE_FILES = ("nh_obstacles.h", "nh_route.c")
# the solver adapter each backend adds (nhmpc_runtime.c #includes it)
BACKEND_FILES = {"ipopt": ("backend_ipopt.c",),
                 "riccati": ("backend_riccati.c", "nh_riccati.c", "nh_riccati.h")}


TEMPLATES = data_dir("templates")
RUNTIME = data_dir("c_runtime")
# board files of `make firmware` (vector table, reset handler, clock hook, linker script): only
# the riccati backend runs bare metal
FIRMWARE = data_dir("firmware")
FIRMWARE_BOARDS = {"mps2_an500": ("board.c", "nh_board.h", "startup.c", "mps2_an500.ld")}


def _c(v: float) -> str:
    """A C double literal that round-trips exactly."""
    s = repr(float(v))
    return s if any(ch in s for ch in ".en") else s + ".0"


def delay_pieces(delay: float, dt: float) -> tuple:
    """An input delay D = n dt + f (0 <= f < dt) as (n, f): n whole sampling intervals and
    the fraction f (a remainder within 1e-9 dt of 0 or of dt counts as a whole interval)."""
    n = int(math.floor(delay / dt + 1e-9))
    f = delay - n * dt
    if f < 1e-9 * dt:
        f = 0.0
    return n, f


def _estimate(spec, funcs):
    """The template context of the state estimator (spec `noise:`), or None without one:
    the noise's sigma per state and the work sizes of <name>_est_step."""
    noise = getattr(spec, "noise", None)
    if noise is None:
        return None
    step = next((f for f in funcs if f.name() == f"{spec.name}_est_step"), None)
    if step is None:
        raise ValueError(f"the prebuilt stage functions have no {spec.name}_est_step "
                         "(built for the spec without `noise:`?)")
    return dict(noise=[_c(v) for v in noise],
                sz=[max(1, int(v)) for v in (step.sz_arg(), step.sz_res(), step.sz_iw(),
                                             step.sz_w())])


def _delay(spec):
    """The template context of mpc.input_delay, or None without one (the templates then
    render exactly what they rendered before the field existed)."""
    delay = float(getattr(spec.mpc, "input_delay", 0.0))
    if delay <= 0.0:
        return None
    dt, m = float(spec.mpc.sampling_time), int(spec.mpc.substeps)
    n, f = delay_pieces(delay, dt)
    # the committed inputs still to act when a new one is computed: n whole intervals, plus
    # one more whose last fraction f is still to come
    pieces = n + (1 if f > 0 else 0)
    return dict(seconds=_c(delay), n=n, f=_c(f), f_text=f"{f:.9g}", pieces=pieces,
                f_substeps=max(1, math.ceil(m * f / dt - 1e-9)) if f > 0 else 0)


def _c_lower(bounds) -> list:
    """C literals of the lower bounds of (lower, upper) rows; -1e20: none."""
    return [_c(lo) if math.isfinite(lo) else "-1e20" for lo, _ in bounds]


def _c_upper(bounds) -> list:
    """C literals of the upper bounds of (lower, upper) rows; 1e20: none."""
    return [_c(hi) if math.isfinite(hi) else "1e20" for _, hi in bounds]


def generate(spec, cost, outdir, funcs=None) -> list:
    """Generate the controller for ``spec`` with stage cost ``cost`` into ``outdir``; returns
    the CasADi stage functions it was generated from: ``funcs`` when given (what an earlier
    ocp.stage_functions(spec, cost) or generate returned for this vehicle and cost: they do
    not depend on the weights, which are run-time parameters, nor on the backend), else
    ocp.stage_functions(spec, cost)."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    name = spec.name
    if funcs is None:
        funcs = stage_functions(spec, cost)
    elif not all(f.name().startswith(f"{name}_") for f in funcs):
        raise ValueError(f"the prebuilt stage functions are not {name}'s: "
                         f"{', '.join(f.name() for f in funcs)}")
    # nh_math.h's own sin, cos, ... make the riccati controller compute the same bits on every
    # machine; Ipopt computes with the C library's and its own BLAS anyway, so the ipopt
    # backend keeps the C library's functions (NH_LIBM) and with them its earlier closed loops
    _casadi_codegen(funcs, f"{name}_funcs", outdir, own_math=_own_math(spec))

    xdot = next(f for f in funcs if f.name() == f"{name}_xdot")
    # the path rows of ocp.stage_functions: state_bounds' states, path_constraints, then the
    # domain's rows (g(x) >= lower, domain.py)
    domain_rows = cost.domain.rows
    # the OCP's bounds (a path constraint's less its margin) and the measured state's check's
    path_bounds = [spec.state_bounds[i] for i in spec.bounded_states] + \
        [pc.planned for pc in spec.path_constraints] + \
        [(lo, math.inf) for _, lo in domain_rows]
    check_bounds = [spec.state_bounds[i] for i in spec.bounded_states] + \
        [(pc.lower, pc.upper) for pc in spec.path_constraints] + \
        [(lo, math.inf) for _, lo in domain_rows]
    orows = obstacle_rows(spec)
    runtime_files = list(RUNTIME_FILES) + list(BACKEND_FILES[spec.solver.backend]) + \
        (list(OBSTACLE_FILES) if orows is not None else [])
    ctx = dict(
        name=name, NAME=name.upper(), nx=spec.n_x, nu=spec.n_u, H=spec.mpc.horizon,
        # which solver the Makefile links: "ipopt" (pkg-config ipopt) or "riccati" (libm only)
        backend=spec.solver.backend,
        runtime_files=runtime_files,         # copied into OUTDIR, #included by <name>.c
        dt=_c(spec.mpc.sampling_time), substeps=spec.mpc.substeps,
        states=spec.states, inputs=spec.inputs,
        lbu=[_c(lo) for lo, _ in spec.input_bounds], ubu=[_c(hi) for _, hi in spec.input_bounds],
        setpoint=[_c(v) for v in spec.setpoint_float], runtime_setpoint=int(spec.runtime_setpoint),
        state_weights=[_c(v) for v in cost.state_weights],
        input_weights=[_c(v) for v in cost.input_weights],
        input_exponents=[_c(float(v)) for v in cost.input_exponents],
        max_iter=spec.solver.max_iter, tol=_c(spec.solver.tol), max_time=_c(spec.solver.max_time),
        xdot_sz=[max(1, int(v)) for v in (xdot.sz_arg(), xdot.sz_res(), xdot.sz_iw(), xdot.sz_w())],
        r_deg=list(cost.chart.r), s_deg=list(cost.chart.s), degree=_c(float(cost.degree)),
        translation=translation_states(spec),
        nc=len(path_bounds), nc_arr=max(1, len(path_bounds)), ndr=len(domain_rows),
        lbx=_c_lower(path_bounds) or ["0.0"], ubx=_c_upper(path_bounds) or ["0.0"],
        # the measured state's bounds: the same rows without the margins (None: the same)
        lbc=None if check_bounds == path_bounds else _c_lower(check_bounds),
        ubc=None if check_bounds == path_bounds else _c_upper(check_bounds),
        nd=int(next(f for f in funcs if f.name() == f"{name}_domain").size1_out(0)),
        # the path rows between the samples (issue 21): 0 without them (nothing rendered)
        ni=intersample_rows(spec, len(path_bounds)),
        **interface.template_context(name, delay=_delay(spec) is not None,
                                     tolerance=spec.tolerance is not None,
                                     rate=bool(spec.input_rate_bounds),
                                     estimate=_estimate(spec, funcs) is not None,
                                     obstacles=orows is not None),
        obstacles=_obstacles(spec, orows),   # None without `obstacles:` (nothing rendered)
        delay=_delay(spec),                   # None, or the input delay's pieces (issue 20)
        # the extended system of `actuators:` (issue 36): the runtime's drift-aware
        # stand-still cost and shift (NH_DRIFT); False without them (nothing rendered)
        drift=bool(getattr(spec, "drift", ())),
        # parking tolerance (issue 20): None without a spec `tolerance:` (nothing rendered)
        tolerance=None if spec.tolerance is None else [_c(v) for v in spec.tolerance],
        # input rate limits (issue 21): None without a spec `input_rate_bounds:` (nothing
        # rendered); per input, 1e20 where unlimited
        rate=[_c(r) if math.isfinite(r) else "1e20" for r in spec.input_rate_bounds] or None,
        # the state estimator (issue 20): None without a spec `noise:` (nothing rendered)
        estimate=_estimate(spec, funcs),
    )
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=False,
                             keep_trailing_newline=True, undefined=jinja2.StrictUndefined)
    for tpl, out in (("vehicle.h.j2", f"{name}.h"), ("vehicle.c.j2", f"{name}.c"),
                     ("demo.c.j2", f"{name}_demo.c"), ("Makefile.j2", "Makefile")):
        (outdir / out).write_text(env.get_template(tpl).render(**ctx), encoding="utf-8")
    for f in runtime_files:
        shutil.copyfile(RUNTIME / f, outdir / f)
    if spec.solver.backend == "riccati":
        for board, files in FIRMWARE_BOARDS.items():
            (outdir / "firmware" / board).mkdir(parents=True, exist_ok=True)
            for f in files:
                shutil.copyfile(FIRMWARE / board / f, outdir / "firmware" / board / f)

    meta = dict(
        name=name, states=list(spec.states), inputs=list(spec.inputs),
        setpoint=list(spec.setpoint_float), input_bounds=[list(b) for b in spec.input_bounds],
        dt=float(spec.mpc.sampling_time), H=int(spec.mpc.horizon), substeps=int(spec.mpc.substeps),
        cost_type=cost.type, runtime_setpoint=spec.runtime_setpoint,
        drawing=None if spec.drawing is None else dataclasses.asdict(spec.drawing),
        G=[[str(spec.G[i, j]) for j in range(spec.n_u)] for i in range(spec.n_x)],
        state_bounds={spec.states[i]: list(spec.state_bounds[i]) for i in spec.bounded_states},
        **({"path_constraints": path_constraints_json(spec)} if spec.path_constraints else {}),
        # the same tables that filled <name>.h: controller.py declares the C API from this
        interface=interface.interface_json(name, spec.mpc.horizon, spec.n_x, spec.n_u,
                                           delay=_delay(spec) is not None,
                                           tolerance=spec.tolerance is not None,
                                           rate=bool(spec.input_rate_bounds),
                                           estimate=_estimate(spec, funcs) is not None,
                                           obstacles=orows is not None),
    )
    if getattr(spec, "drift", ()):   # issue 36: the extended system of `actuators:` (only then)
        meta["drift"] = [str(e) for e in spec.drift]
    if _delay(spec) is not None:   # only then: without a delay controller.json is as it was
        meta["input_delay"] = float(spec.mpc.input_delay)
    if spec.tolerance is not None:   # only then: controller.json stays as it was without it
        meta["tolerance"] = list(spec.tolerance)
    if spec.input_rate_bounds:   # only then: controller.json stays as it was without it
        meta["input_rate_bounds"] = [r if math.isfinite(r) else None
                                     for r in spec.input_rate_bounds]
    if _estimate(spec, funcs) is not None:   # the same for `noise:`
        meta["noise"] = list(spec.noise)
    if spec.footprint is not None:   # issue 34: host-side outlines (run/footprint.py)
        meta["footprint"] = {"body": [list(v) for v in spec.footprint.body],
                             "trailers": [[list(v) for v in t] for t in spec.footprint.trailers],
                             "margin": spec.footprint.margin}
    if orows is not None:   # issue 34: the controller's obstacle rows (only then)
        meta["obstacles"] = {"max": orows.max, "max_vertices": orows.max_vertices,
                             "nearest": orows.nearest, "hulls": [list(map(list, h)) for h in orows.hulls],
                             "times": list(orows.times), "sag": orows.sag,
                             "route_nodes": orows.route_nodes}
    (outdir / "controller.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return funcs


def translation_states(spec) -> list:
    """Per state 1 if neither G(x) nor the drift depends on it (a planar position): the
    runtime's resolution floor (nh_below_resolution) counts its rounding as the measured
    deviation's only, not the dynamics' (a site's own coordinates, issue 34 item 5)."""
    free = set(spec.G.free_symbols)
    for e in spec.drift:
        free |= set(sp.sympify(e).free_symbols)
    return [0 if x in free else 1 for x in spec.state_symbols]


def _obstacles(spec, orows):
    """The template context of `obstacles:` (issue 34), or None without it."""
    if orows is None:
        return None
    return dict(max=orows.max, max_vertices=orows.max_vertices, nearest=orows.nearest,
                nbody=len(orows.hulls), body_nv=[len(h) for h in orows.hulls],
                ntimes=len(orows.times), nvert=orows.vertices, no=orows.row_count,
                max_points=max(64, len(orows.times) * max(len(h) for h in orows.hulls)),
                margin=_c(orows.margin), sag=_c(orows.sag), route_nodes=orows.route_nodes,
                route_ahead=orows.route_ahead, route_goal=[_c(v) for v in orows.route_goal],
                ipos=[spec.states.index(n) for n in spec.drawing.position])


def _own_math(spec) -> bool:
    """True if the controller takes its elementary functions from nh_math.h (riccati)."""
    return spec.solver.backend == "riccati"


def _casadi_codegen(funcs, basename: str, outdir: Path, own_math: bool = True) -> None:
    # static_aux: CasADi's helpers (casadi_sq, ...) become static instead of exported
    # <basename>_sq etc.
    cg = ca.CodeGenerator(f"{basename}.c", {"casadi_int": "int", "casadi_real": "double",
                                            "with_header": True, "static_aux": True})
    for f in funcs:
        cg.add(f)
    # CodeGenerator writes into the working directory of the given prefix; use a temp dir
    with tempfile.TemporaryDirectory() as tmp:
        cg.generate(tmp + os.sep)
        c_text = (Path(tmp) / f"{basename}.c").read_text(encoding="utf-8")
        h_text = (Path(tmp) / f"{basename}.h").read_text(encoding="utf-8")
    c_text, h_text = _postprocess_funcs(c_text, h_text, basename, own_math)
    (outdir / f"{basename}.c").write_text(c_text, encoding="utf-8")
    (outdir / f"{basename}.h").write_text(h_text, encoding="utf-8")


# CasADi's build-configuration queries: not part of the controller's API, and the only
# non-API symbols CasADi exports (there is no CodeGenerator option to leave them out)
_CONFIG_QUERIES = ("void {b}_casadi_version(int* major, int* minor, int* patch)",
                   "int {b}_casadi_int_size(void)", "int {b}_casadi_real_size(void)")


def _replace_once(text: str, old: str, new: str, what: str) -> str:
    if text.count(old) != 1:
        raise RuntimeError(f"unexpected CasADi output ({what}): {old!r} found "
                           f"{text.count(old)} times")
    return text.replace(old, new)


def _postprocess_funcs(c_text: str, h_text: str, basename: str, own_math: bool = True) -> tuple:
    """Deterministic fixes of CasADi's output (fails loudly if CasADi's text changes):
    the .c includes its own header (prototypes for -Wmissing-prototypes, and the compiler
    checks the two agree) and, with ``own_math``, nh_math.h (the runtime's deterministic sin,
    cos, ...: the same bits on the host and the firmware), and exports only the stage
    functions."""
    math_h = '#include "nh_math.h"\n' if own_math else ""
    c_text = _replace_once(c_text, "#include <math.h>\n",
                           f'#include <math.h>\n{math_h}\n#include "{basename}.h"\n', "include")
    for proto in _CONFIG_QUERIES:
        proto = proto.format(b=basename)
        h_text = _replace_once(h_text, proto + ";\n", "", proto)
        start = c_text.find("CASADI_SYMBOL_EXPORT " + proto + " {")
        end = c_text.find("}\n", start)
        if start < 0 or end < 0:
            raise RuntimeError(f"unexpected CasADi output: no definition of {proto}")
        c_text = c_text[:start] + c_text[end + 2:]
    c_text = _replace_once(c_text, "/* Configuration this file was compiled with */\n", "",
                           "configuration comment")
    return c_text, h_text
