"""Closed-loop simulation of a generated controller against a finer plant.

The plant is the library's own reference plant, ``Controller.plant_step``: the generated
RK4 on x' = G(x) u (the CasADi xdot of ocp.py, the same code as the C demo's plant), with
``plant_substeps`` steps per sampling interval (default: 10x the controller's).
"""
from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

from .controller import Controller
from .plant import parse_plant_params, plant_for, plant_spec
from ..derive.expressions import SpecError, parse_expression


def parse_vector(text: str, option: str) -> list:
    """``--x0``/``--setpoint`` values: comma-separated constant expressions, read like the
    YAML's (numbers, pi, + - * / **, the whitelisted functions; never eval)."""
    values = []
    for i, part in enumerate(text.split(",")):
        path = f"{option}[{i}]"
        if not part.strip():
            raise SpecError(path, f"empty entry in {text!r} (expected comma-separated numbers)")
        try:
            v = float(parse_expression(part, {}, path))
        except TypeError:
            raise SpecError(path, f"{part.strip()!r} is not a number") from None
        if not math.isfinite(v):
            raise SpecError(path, f"must be finite, got {part.strip()!r}")
        values.append(v)
    return values


def simulate(controller: Controller, x0, duration: float, plant_substeps: int | None = None,
             progress: bool = False, plant_delay: float | None = None, plant=None,
             noise=None, seed: int = 0, kicks=(), budget: float = 0.0, plant_lag=None) -> dict:
    """Closed loop over ``duration`` seconds: N = round(duration/dt) plant steps, N+1 solves.
    With ``budget`` > 0 it starts as an embedded loop does: <name>_prepare, a cold first solve
    from the true x0 within ``budget`` s, before the first period.

    Returns arrays t (N+1), x (N+1, nx), u (N+1, nu), value, solve_ms, iterations, status.
    Row k holds the state at t_k and the controller's answer there (row N: final state).
    ``x_fine`` holds the plant's state at every integration substep (for drawing paths),
    ``prepare_s`` the wall time of the prepare (0.0 without a budget).

    Imperfections of the plant (issue 20, plant.py): ``plant_delay`` seconds (None: the
    controller's own mpc.input_delay, 0 without one) by which the plant applies each input
    late, and ``plant``, one RK4 step ``plant(x, u, h)`` of another model (e.g. a
    plant.ParamPlant with other parameters; None: the controller's plant_step).
    Real-world imperfections (issue 20; none given: the loop is exactly as before):
    ``noise``: measurement noise sigma, one number for every state or one per state; the
    controller is fed y_k = x_k + sigma * N(0, 1) drawn from numpy's default_rng(seed), the
    plant integrates the true x.  ``kicks``: ((T, dx), ...) jumps x += dx of the true state
    at the sample nearest T.  Then also x_meas (the measurements) and at_rest are returned,
    and x_hat (the controller's filtered state) for a controller generated with `noise:`.
    ``plant_lag`` (issue 36): a plant.PlantLag, the plant's velocities w following the
    commands with a first-order lag per input (after ``plant_delay``); its model is the
    vehicle, so ``plant`` must then be None or that same model.  Then also w, the plant's
    velocities at each sample (row k: w(t_k); an input without lag: the command applied
    just before t_k, 0 in row 0).  Every tau = 0: the loop is exactly the one without it.
    """
    dt = controller.dt
    steps = int(round(duration / dt))
    sub = plant_substeps or 10 * controller.substeps
    h = dt / sub
    nx = controller.nx
    x = np.asarray(x0, dtype=float).reshape(-1)
    if x.size != nx:
        raise ValueError(f"x0 needs {nx} entries, got {x.size}")
    prepare_s = 0.0
    if budget > 0:
        t_prepare = time.perf_counter()
        controller.prepare(x, budget)      # what an embedded loop does before it starts
        prepare_s = time.perf_counter() - t_prepare
    imperfect = noise is not None or len(kicks) > 0
    keys = ("t", "x", "u", "value", "solve_ms", "iterations", "status")
    if imperfect:
        keys += ("x_meas", "at_rest")
        if getattr(controller, "noise", None) is not None:
            keys += ("x_hat",)
        sigma = np.zeros(nx) if noise is None else np.broadcast_to(
            np.asarray(noise, dtype=float).reshape(-1), (nx,)).copy()
        rng = np.random.default_rng(seed)
        jumps = {}
        for T, dx in kicks:
            dx = np.asarray(dx, dtype=float).reshape(-1)
            if dx.size != nx:
                raise ValueError(f"kick at t = {T:g}: needs {nx} entries, got {dx.size}")
            k = int(round(T / dt))
            jumps[k] = jumps.get(k, 0.0) + dx
    from .plant import ModelLag
    if isinstance(plant_lag, ModelLag):    # a controller with actuators: its own extended model
        plant, plant_lag = plant_lag.plant, None
    lag, w = plant_lag, None
    if lag is not None:
        if lag.taus.size != controller.nu:
            raise ValueError(f"plant lag: needs {controller.nu} taus, got {lag.taus.size}")
        if lag.active and plant is not None and plant is not lag.model:
            raise ValueError("plant lag: its model is the plant; pass plant=None or the same model")
        keys += ("w",)
        w = lag.start()
    out = {k: [] for k in keys}
    fine, segments = [x.copy()], []
    delay = getattr(controller, "input_delay", 0.0) if plant_delay is None else float(plant_delay)
    line = None
    if delay > 0.0:
        from .plant import DelayLine
        line = DelayLine(delay, dt, sub, controller.nu)
    step = plant if plant is not None else (lambda xx, uu, hh: controller.plant_step(xx, uu, hh, 1))
    ticks = range(steps + 1)
    if progress:        # a progress line on a terminal (tqdm is silent when not a TTY)
        from tqdm import tqdm
        ticks = tqdm(ticks, desc=controller.name, unit="solve", leave=False,
                     disable=not sys.stderr.isatty())
    for k in ticks:
        y = x
        if imperfect:
            if k in jumps:
                x = x + jumps[k]
                fine.append(x.copy())
            y = x + sigma * rng.standard_normal(nx)
        u, st = controller.solve(y)
        for key, val in (("t", k * dt), ("x", x.copy()), ("u", u), ("value", st.value),
                         ("solve_ms", st.solve_ms), ("iterations", st.iterations),
                         ("status", st.status)):
            out[key].append(val)
        if imperfect:
            out["x_meas"].append(y)
            out["at_rest"].append(st.at_rest)
            if "x_hat" in out:
                out["x_hat"].append(st.x_hat)
        if lag is not None:
            out["w"].append(w.copy())
        if k < steps:
            n0 = len(fine) - 1
            if lag is not None and lag.active:     # a lagging drive (plant.PlantLag)
                if line is not None:
                    line.push(u)
                x, w = lag.interval(x, w, line.pieces() if line is not None else [(u, dt, sub)],
                                    fine)
            elif line is None and plant is None:
                # sub single RK4 steps of h = dt/sub: the same arithmetic as one call with
                # substeps = sub, but every substep's state is kept for drawing
                for _ in range(sub):
                    x = controller.plant_step(x, u, h, 1)
                    fine.append(x)
            else:           # a delayed plant and/or another model (plant.py)
                if line is not None:
                    line.push(u)
                for uu, span, m in (line.pieces() if line is not None else [(u, dt, sub)]):
                    for _ in range(m):
                        x = step(x, uu, span / m)
                        fine.append(x)
            if lag is not None and not lag.active:   # every tau = 0: w is the last command
                w = np.array(line.pieces()[-1][0] if line is not None else u, dtype=float)
            if imperfect:
                segments.append(path_length(controller, fine[n0:]))
    res = {k: np.array(v) for k, v in out.items()}
    res["x_fine"] = np.array(fine)
    res["prepare_s"] = prepare_s            # wall time of prepare (0 without a budget)
    if imperfect:
        res["path"] = np.array(segments)    # path of P over each plant interval (kicks excluded)
    return res


def path_length(controller: Controller, x_fine) -> float:
    """Length of the path of the reference point P (drawing.position, else the first two
    states) along plant states ``x_fine``."""
    dr = controller.meta.get("drawing") or {"position": list(controller.states[:2])}
    i, j = (controller.states.index(n) for n in dr["position"])
    xs = np.asarray(x_fine, float)
    if len(xs) < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(xs[:, i]), np.diff(xs[:, j]))))


def rest_report(result: dict, controller: Controller) -> dict:
    """When the vehicle came to rest and how much it moved after (issue 20): rest_from =
    the time from which every sample to the end is at rest (None: not at rest at the end),
    first_rest, restarts (rest -> moving), path_after (path of P after rest_from), and over
    the last third of the run path_last_third and max_dev_ratio = max_i,k |x_i - d_i| /
    tol_i of the true state (nan without a tolerance; states with tolerance 0 left out)."""
    t, x = np.asarray(result["t"]), np.asarray(result["x"])
    rest = np.asarray(result.get("at_rest", np.zeros(len(t), bool)), bool)
    if "path" in result:
        seg = np.asarray(result["path"], float)
    else:       # a loop without kicks: the fine states split evenly into the intervals
        fine = np.asarray(result.get("x_fine", x))
        sub = max(1, (len(fine) - 1) // max(1, len(t) - 1))
        seg = np.array([path_length(controller, fine[k * sub:(k + 1) * sub + 1])
                        for k in range(len(t) - 1)])
    k_rest = None
    if len(rest) and rest[-1]:
        k_rest = len(rest) - 1
        while k_rest > 0 and rest[k_rest - 1]:
            k_rest -= 1
    first = int(np.argmax(rest)) if rest.any() else None
    k3 = int(np.ceil(2 * (len(t) - 1) / 3))      # sample where the last third starts

    def fine_from(k):   # path of P from sample k to the end
        return float(np.sum(seg[k:]))
    tol = controller.tolerance
    ratio = float("nan")
    if tol is not None and np.any(tol > 0):
        dev = np.abs(x[k3:] - controller.setpoint)[:, tol > 0] / tol[tol > 0]
        ratio = float(np.max(dev))
    return dict(rest_from=None if k_rest is None else float(t[k_rest]),
                first_rest=None if first is None else float(t[first]),
                restarts=int(np.sum(rest[:-1] & ~rest[1:])),
                path_after=0.0 if k_rest is None else fine_from(k_rest),
                path_last_third=fine_from(k3), max_dev_ratio=ratio,
                last_third_from=float(t[k3]))


def rest_line(result: dict, controller: Controller) -> str:
    r = rest_report(result, controller)
    third = (f"last third (t >= {r['last_third_from']:g} s): path {r['path_last_third']:.4g} m"
             + ("" if np.isnan(r["max_dev_ratio"]) else
                f", max |x - d|/tolerance {r['max_dev_ratio']:.3g}"))
    if controller.tolerance is None:
        return f"rest: no tolerance in the spec, never at rest; {third}"
    if r["rest_from"] is None:
        when = ("not at rest at the end" if r["first_rest"] is None else
                f"first at rest at t = {r['first_rest']:g} s, not at rest at the end")
        return f"rest: {when} ({r['restarts']} restarts); {third}"
    return (f"rest: at rest from t = {r['rest_from']:g} s to the end (first at t = "
            f"{r['first_rest']:g} s, {r['restarts']} restarts), path after it "
            f"{r['path_after']:.4g} m; {third}")


def write_csv(path, result: dict, states, inputs) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        meas = "x_meas" in result    # noise/kicks: the measured state and the rest flag too
        est = "x_hat" in result      # a controller with `noise:`: its filtered state too
        lag = "w" in result          # --plant-lag: the plant's actual velocities too
        w.writerow(["t", *states, *inputs, "value", "solve_ms", "iterations", "status"]
                   + ([f"{s}_measured" for s in states] + ["at_rest"] if meas else [])
                   + ([f"{s}_estimated" for s in states] if est else [])
                   + ([f"w_{n}" for n in inputs] if lag else []))
        for k in range(len(result["t"])):
            w.writerow([repr(float(result["t"][k])), *(repr(float(v)) for v in result["x"][k]),
                        *(repr(float(v)) for v in result["u"][k]), repr(float(result["value"][k])),
                        f"{result['solve_ms'][k]:.3f}", int(result["iterations"][k]),
                        int(result["status"][k])]
                       + ([repr(float(v)) for v in result["x_meas"][k]]
                          + [int(result["at_rest"][k])] if meas else [])
                       + ([repr(float(v)) for v in result["x_hat"][k]] if est else [])
                       + ([repr(float(v)) for v in result["w"][k]] if lag else []))


def summary(result: dict, controller: Controller) -> str:
    """What happened: final deviation, solve times, non-ok solves by status, and one hint
    when deadlines dominate or the closed loop stalls away from the setpoint."""
    dev = result["x"][-1] - controller.setpoint
    ms, it, status = result["solve_ms"], result["iterations"], result["status"]
    n = len(result["t"])
    lines = [f"{controller.name}: {n} solves, one per sample t = 0 .. {result['t'][-1]:g} s "
             f"({n - 1} plant steps)",
             "final deviation from the setpoint:"]
    lines += [f"  {s:>10s} {d: .3e}" for s, d in zip(controller.states, dev)]
    # status 2: the step's budget (max_iter) was spent and the next step goes on with the
    # unfinished solve (the anytime rule applied meanwhile): normal work, not a failure
    bad = {int(c): int(np.sum(status == c)) for c in np.unique(status) if c > 2}
    names = controller.status_names
    cut = int(np.sum(status == 2))
    lines.append(f"solve ms: median {np.median(ms):.1f}, max {np.max(ms):.1f}; "
                 f"iterations: median {np.median(it):g}, max {np.max(it):g}"
                 + (f", {cut} steps spent the budget of {controller.options['max_iter']} "
                    "(continued)" if cut else "")
                 + f"; non-ok solves: {sum(bad.values())}"
                 + (" (" + ", ".join(f"{k} {names.get(c, c)}" for c, k in sorted(bad.items())) + ")"
                    if bad else ""))
    if controller.tolerance is not None or "x_meas" in result:
        lines.append(rest_line(result, controller))
    if getattr(controller, "rate_bounds", None) is not None:
        lines.append(rate_line(result, controller))
    hint = _hint(result, controller)
    if hint:
        lines.append(f"hint: {hint}")
    return "\n".join(lines)


def input_rates(result: dict, dt: float) -> np.ndarray:
    """max_k |u_k - u_{k-1}| / dt per input along a loop, u_{-1} = 0 (a loop from rest)."""
    u = np.asarray(result["u"], dtype=float)
    return np.max(np.abs(np.diff(np.vstack([np.zeros((1, u.shape[1])), u]), axis=0)), axis=0) / dt


def rate_line(result: dict, controller: Controller) -> str:
    """The largest input rates of the loop beside the spec's input_rate_bounds."""
    rates = input_rates(result, controller.dt)
    parts = [f"{n} {r:.4g}" + (f" (bound {b:g})" if np.isfinite(b) else " (no bound)")
             for n, r, b in zip(controller.inputs, rates, controller.rate_bounds)]
    return "input rates: max |du|/dt " + ", ".join(parts)


def stalled(result: dict, far: float = 1e-3, window: int = 10, drop: float = 0.01) -> bool:
    """The value stopped decreasing (by less than ``drop`` over the last ``window`` solves)
    while the state is still ``far`` (max-norm) from the setpoint."""
    v = np.asarray(result["value"], float)
    if len(v) <= window or not np.all(np.isfinite(v[-window - 1:])):
        return False
    dev = np.max(np.abs(result["x"][-1] - result.get("setpoint", 0.0)))
    return bool(v[-1] > (1 - drop) * v[-window - 1] and dev > far)


def _hint(result: dict, controller: Controller) -> str:
    status = result["status"]
    timeouts = int(np.sum(status == 3))
    if timeouts > 0.25 * len(status):
        return (f"{timeouts} of {len(status)} solves hit the {controller.options['max_time']:g} s "
                f"deadline; see --max-time or solver.backend (riccati is faster)")
    if stalled(dict(result, setpoint=controller.setpoint)):
        return "the value stopped decreasing while the state is still away from the setpoint: " \
            + stall_advice(controller)
    return ""


def stall_advice(controller: Controller) -> str:
    """What to try after a stall, by where the weights came from (design.json beside the
    controller, written by nhmpc-gen): the quadratic cost stalls by design (Lemma 1), tuned
    weights are refined by hand, hand-set ones can be left to the tuner."""
    import json
    design = {}
    try:
        design = json.loads((Path(controller.outdir) / "design.json").read_text(encoding="utf-8"))
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    if controller.meta.get("cost_type") == "quadratic":
        w = design.get("quadratic_witnesses") or []
        at = f" (e.g. at ({', '.join(f'{v:.3g}' for v in w[0])}))" if w else ""
        return ("the quadratic cost stalls by design (Lemma 1: u = 0 satisfies its optimality "
                f"conditions at such states{at}, see report.md); use cost.type: tailored")
    source = (design.get("cost_weights") or {}).get("source")
    if source == "tuned":
        return ("the tuned weights stall from this start (the tuner validated from d +- 0.2 "
                "along each state axis, report.md lists them): set cost.state_weights in the "
                "spec, e.g. the tuned ones with a 10x larger first weight, or a longer "
                "mpc.horizon")
    if source == "prior":
        return ("these are the tuner's untuned prior weights (--tune-budget 0 or "
                "--derive-only): run nhmpc-gen with a tuning budget, or set "
                "cost.state_weights / input_weights")
    return ("the closed loop stalls; try other cost.state_weights / input_weights (omit them "
            "and nhmpc-gen tunes them)")


def plot_run(result: dict, controller: Controller, obstacles=(), first_overlap=None):
    """The closed loop as a :class:`nhmpc_codegen.plots.Run` (drawing and footprint from
    controller.json; a scene's ``obstacles`` and the state of the ``first_overlap``)."""
    from .footprint import Footprint
    from .plots import Run
    meta = controller.meta
    return Run(label=f"{controller.name} ({meta.get('cost_type', 'tailored')})",
               states=controller.states, inputs=controller.inputs,
               input_bounds=tuple(map(tuple, controller.bounds)), setpoint=tuple(controller.setpoint),
               drawing=meta.get("drawing"), t=result["t"], x=result["x"], u=result["u"],
               value=result["value"], solve_ms=result["solve_ms"], iterations=result["iterations"],
               x_fine=result.get("x_fine"), path_constraints=tuple(meta.get("path_constraints", ())),
               tolerance=None if controller.tolerance is None else tuple(controller.tolerance),
               rate_bounds=None if getattr(controller, "rate_bounds", None) is None
               else tuple(controller.rate_bounds),
               footprint=Footprint.from_meta(meta), obstacles=tuple(obstacles),
               first_overlap=first_overlap)


# ------------------------------------------------- issue 20: plant delay and parameters
def check_budget(budget) -> None:
    """--budget (nhmpc-sim, nhmpc-study): a first-solve budget in s, finite and >= 0."""
    if budget is not None and not (math.isfinite(budget) and budget >= 0):
        raise ValueError("--budget must be >= 0")


def check_delay(delay, dt: float) -> None:
    """--delay: None (the controller's own) or 0 <= delay <= 4 sampling times."""
    from ..derive.spec import MAX_DELAY_STEPS
    if delay is None:
        return
    if not (math.isfinite(delay) and 0.0 <= delay <= MAX_DELAY_STEPS * dt * (1 + 1e-12)):
        raise ValueError(f"--delay must be a number of seconds in [0, {MAX_DELAY_STEPS} "
                         f"sampling times = {MAX_DELAY_STEPS * dt:g}], got {delay:g}")


def plant_line(controller: Controller, delay, params, lag=None) -> str:
    """The summary's line on the plant's imperfections (``lag``: a plant.PlantLag)."""
    d = controller.input_delay if delay is None else delay
    text = (f"plant: inputs applied {d:g} s late (the controller predicts through "
            f"{controller.input_delay:g} s)")
    if params:
        text += "; parameters " + ", ".join(f"{k} = {v:g}" for k, v in params.items())
    if lag is not None:
        text += ("; velocities lag the commands (first order): "
                 + lag.describe(controller.inputs))
    return text


def plant_lag_for(controller: Controller, text, outdir, spec_path, plant=None):
    """--plant-lag's PlantLag for ``controller`` (None without the flag): the taus by input
    name (left out: 0), the model ``plant`` (a --plant-param ParamPlant) or else the vehicle
    of OUTDIR/spec.yaml (or --spec) when a tau is > 0."""
    from .plant import PlantLag, model_lag_for, parse_plant_lag
    if text is None:
        return None
    if "drift" in controller.meta:   # issue 36: a controller with actuators, its own model's lag
        path, label = plant_spec(outdir, spec_path, "--plant-lag")
        return model_lag_for(controller, text, path, label,
                             plant.overrides if plant is not None else {})
    given = parse_plant_lag(text, controller.inputs, controller.name)
    taus = [given.get(n, 0.0) for n in controller.inputs]
    model = plant
    if model is None and any(t > 0 for t in taus):
        path, label = plant_spec(outdir, spec_path, "--plant-lag")
        model = plant_for(controller, path, {}, label)
    return PlantLag(taus, model if any(t > 0 for t in taus) else None)


def _imperfections(a) -> tuple:
    """--noise and --kick as (sigmas or None, ((T, dx), ...)); ValueError naming the flag."""
    noise = None
    if a.noise is not None:
        noise = parse_vector(a.noise, "--noise")
        bad = [v for v in noise if v < 0]
        if bad:
            raise ValueError(f"--noise: sigma must be >= 0, got {bad[0]:g}")
    kicks = []
    for text in a.kick:
        t_text, sep, dx_text = text.partition(":")
        if not sep:
            raise ValueError(f"--kick: expected T:DX1,DX2,.., got {text!r}")
        T = parse_vector(t_text, "--kick time")
        if len(T) != 1 or T[0] < 0:
            raise ValueError(f"--kick: the time must be one number >= 0, got {t_text!r}")
        kicks.append((T[0], parse_vector(dx_text, "--kick")))
    return noise, tuple(kicks)


def add_imperfection_flags(p) -> None:
    """The real world's flags of nhmpc-sim and nhmpc-study (issue 20): the plant's input
    delay and parameters (plant.py) and measurement noise."""
    p.add_argument("--delay", type=float, default=None, metavar="SECONDS",
                   help="the plant applies each input SECONDS late (default: the controller's "
                        "mpc.input_delay, 0 without one; 0 <= SECONDS <= 4 sampling times)")
    p.add_argument("--plant-param", default=None, metavar="NAME=VALUE[,..]",
                   help="plant parameters other than the controller's (the plant is built from "
                        "OUTDIR/spec.yaml, or from --spec)")
    p.add_argument("--plant-lag", default=None, metavar="INPUT=SECONDS[,..]",
                   help="the plant's velocities follow the commanded inputs with a first-order "
                        "lag tau per input, w' = (u - w)/tau, w(0) = 0 (an input left out, or "
                        "tau = 0: no lag); the CSV gains w_INPUT columns")
    p.add_argument("--spec", default=None, metavar="SPEC.yaml",
                   help="the spec OUTDIR was generated from, for --plant-param and --plant-lag "
                        "(default: OUTDIR/spec.yaml, which nhmpc-gen writes)")
    p.add_argument("--noise", default=None, metavar="SIGMA[,SIGMA..]",
                   help="measurement noise: Gaussian sigma added to the state fed to the "
                        "controller (one value for every state, or one per state; nhmpc-study "
                        "then adds the 'at rest within tolerance' columns)")


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise ValueError(message)


def main(argv=None) -> int:
    """nhmpc-sim OUTDIR --x0 0,0.2,0,0 --duration 15 [--csv out.csv] [--max-time S]
    [--plot fig.png] [--compare OTHER_OUTDIR] [--animate movie.gif]"""
    p = _Parser(prog="nhmpc-sim", description="closed-loop simulation of a generated controller")
    p.add_argument("outdir")
    p.add_argument("--x0", default=None,
                   help="comma-separated initial state; entries may be expressions as in the "
                        "YAML, e.g. 0,0.2,pi/8,0 (required unless --scene)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds (default 15, or the scene's duration with --scene)")
    p.add_argument("--scene", default=None, metavar="FILE.yaml",
                   help="a scene: start, goal and polygon obstacles (docs/parking.md); runs "
                        "from start to goal and reports the footprint's clearance and "
                        "collisions at every plant substep")
    p.add_argument("--csv", default=None)
    p.add_argument("--plant-substeps", type=int, default=None)
    p.add_argument("--max-time", type=float, default=None, help="per-solve deadline in s")
    p.add_argument("--budget", type=float, default=10.0,
                   help="first-solve budget in s (<name>_prepare before the loop; 0: none)")
    p.add_argument("--setpoint", default=None,
                   help="comma-separated setpoint d, entries as in --x0 (controllers generated "
                        "with setpoint: runtime), e.g. 0.5,0.3,pi/4")
    p.add_argument("--plot", default=None, help="write the paper-style figure (PNG/PDF/SVG)")
    p.add_argument("--compare", default=None, metavar="OTHER_OUTDIR",
                   help="also run this controller from the same x0 and overlay it in --plot")
    p.add_argument("--animate", default=None, help="write an animation (.gif, or .mp4 with ffmpeg)")
    add_imperfection_flags(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the noise (numpy default_rng)")
    p.add_argument("--kick", action="append", default=[], metavar="T:DX1,..",
                   help="a jump of the true state by DX at time T (repeatable)")
    args = list(sys.argv[1:] if argv is None else argv)
    for opt in ("--x0", "--setpoint"):  # allow "--x0 -0.4,0.2,..." (argparse reads it as an option)
        for i in range(len(args) - 1):
            if args[i] == opt:
                args[i:i + 2] = [f"{opt}={args[i + 1]}"]
                break
    i = 0
    while i < len(args) - 1:            # the same for "--noise -1e-4" and every "--kick -..."
        if args[i] in ("--noise", "--kick"):
            args[i:i + 2] = [f"{args[i]}={args[i + 1]}"]
        i += 1
    try:
        a = p.parse_args(args)
        outdir = Path(a.outdir)
        if not (outdir / "controller.json").is_file():
            raise ValueError(f"{outdir}: no controller.json (run the generator first)")
        if a.scene is not None:
            for opt, val in (("--x0", a.x0), ("--setpoint", a.setpoint), ("--compare", a.compare)):
                if val is not None:
                    raise ValueError(f"{opt}: not with --scene (the scene gives the start and "
                                     f"the goal)")
        elif a.x0 is None:
            raise ValueError("--x0: required (or --scene FILE.yaml)")
        x0 = None if a.x0 is None else parse_vector(a.x0, "--x0")
        d = None if a.setpoint is None else parse_vector(a.setpoint, "--setpoint")
        scene = None
        if a.scene is not None:
            from .controller import read_metadata
            from .scene import check_scene, load_scene
            meta = read_metadata(outdir)
            scene = load_scene(a.scene, tuple(meta["states"]))
            fp = check_scene(meta, scene, outdir)
            x0 = list(scene.start)
        if a.duration is None:
            a.duration = 15.0 if scene is None else scene.duration
        if not (math.isfinite(a.duration) and a.duration > 0):
            raise ValueError("--duration must be > 0")
        if a.plant_substeps is not None and a.plant_substeps < 1:
            raise ValueError("--plant-substeps must be >= 1")
        if a.max_time is not None and not a.max_time > 0:
            raise ValueError("--max-time must be > 0")
        check_budget(a.budget)
        if a.compare is not None and not (Path(a.compare) / "controller.json").is_file():
            raise ValueError(f"--compare: {a.compare}: no controller.json (run the generator first)")
        for opt in ("plot", "animate"):
            target = getattr(a, opt)
            if target is not None and not Path(target).resolve().parent.is_dir():
                raise ValueError(f"--{opt}: directory of {target} does not exist")
        noise, kicks = _imperfections(a)
        overrides = {} if a.max_time is None else {"max_time": a.max_time}
        plant_params = None if a.plant_param is None else parse_plant_params(a.plant_param)
        if plant_params is not None:
            spec_path, spec_label = plant_spec(outdir, a.spec)
        with Controller(outdir, **overrides) as c:
            if len(x0) != c.nx:
                raise ValueError(f"--x0: expected {c.nx} values ({', '.join(c.states)}), got {len(x0)}")
            check_delay(a.delay, c.dt)
            if scene is not None:
                from .scene import apply_scene
                apply_scene(c, scene)
            plant = None if plant_params is None else plant_for(c, spec_path, plant_params,
                                                                spec_label)
            lag = plant_lag_for(c, a.plant_lag, outdir, a.spec, plant)
            if d is not None:
                try:
                    c.set_setpoint(d)
                except ValueError as exc:
                    raise ValueError(f"--setpoint: {exc}") from None
            if noise is not None and len(noise) not in (1, c.nx):
                raise ValueError(f"--noise: expected 1 or {c.nx} values ({', '.join(c.states)}), "
                                 f"got {len(noise)}")
            for T, dx in kicks:
                if len(dx) != c.nx:
                    raise ValueError(f"--kick: expected T:{c.nx} values ({', '.join(c.states)}), "
                                     f"got {len(dx)}")
            res = simulate(c, x0, a.duration, a.plant_substeps, progress=True, noise=noise,
                           seed=a.seed, kicks=kicks, plant_delay=a.delay, plant=plant,
                           budget=a.budget, plant_lag=lag)   # a lag's model is this plant
            if a.csv:
                write_csv(a.csv, res, c.states, c.inputs)
            print(summary(res, c))
            if a.delay is not None or c.input_delay > 0 or plant is not None or lag is not None:
                print(plant_line(c, a.delay, plant_params, lag))
            first = None
            if scene is not None:
                from .scene import report, report_lines
                rep = report(res, c, scene, fp)
                print(f"scene {scene.name}: {len(scene.obstacles)} obstacles")
                print("\n".join(report_lines(rep, len(res["x_fine"]), c.has_obstacles)))
                first = rep.first_overlap_state
            run = plot_run(res, c, () if scene is None else scene.obstacles,
                           None if first is None else np.asarray(first))
        other = None
        if a.compare is not None:
            with Controller(a.compare, **overrides) as c2:
                if c2.nx != len(x0):
                    raise ValueError(f"--compare: {a.compare} has {c2.nx} states, x0 has {len(x0)}")
                res2 = simulate(c2, x0, a.duration, a.plant_substeps, progress=True,
                                plant_delay=a.delay, plant=plant, noise=noise, seed=a.seed, kicks=kicks, budget=a.budget,
                                plant_lag=lag)
                print(summary(res2, c2))
                other = plot_run(res2, c2)
        if a.plot:
            from .plots import save_figure
            save_figure(run, a.plot, compare=other)
            print(f"figure: {a.plot}")
        if a.animate:
            from .plots import save_animation
            print(f"animation: {save_animation(run, a.animate)}")
    except (ValueError, SpecError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
