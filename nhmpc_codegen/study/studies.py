"""Convergence studies: many closed loops (``sim.simulate``) from starts drawn in a box (or
read from a CSV file, --starts), run on the :mod:`engine` (a LocalCluster or a Dask scheduler),
written as DIR/results.csv, DIR/summary.md and DIR/map.png.

The starts are drawn upfront in the client from ``numpy.random.default_rng(seed)`` and there is
no wall-clock deadline unless --max-time is given, so results.csv is the same (apart from the
two solve-time columns) whichever engine, and however many workers, ran it.
"""
from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..run.controller import read_metadata
from ..run.sim import _Parser, parse_vector, simulate, stalled
from ..run.sim import add_imperfection_flags, check_budget, check_delay, plant_lag_for, plant_line
from ..run.plant import parse_plant_params, plant_for, plant_spec
from ..derive.expressions import SpecError

NO_DEADLINE = 1e9   # max_time (s) when --max-time is not given: never reached, so deterministic
TIMING_COLUMNS = ("median_solve_ms", "max_solve_ms")
WEIGHTS_MISSING = "--weights: this controller has no run-time weights (regenerate it)"


@dataclass(frozen=True)
class StudyConfig:
    states: tuple             # the controller's state names
    setpoint: tuple
    box: tuple                # ((name, lo, hi), ...) in the order given; name "a-b": a difference
    samples: int
    duration: float
    seed: int
    tol: float
    options: dict             # controller options (max_time)
    weights: tuple | None     # (q, r) for Controller.set_weights, or None
    noise: tuple | None = None      # measurement noise sigma (one, or one per state), or None
    tolerance: tuple | None = None  # the controller's parking tolerance (spec), or None
    starts: tuple | None = None     # --starts: the rows of the file (then box is empty), or None
    starts_file: str = ""           # --starts: the file's name (for the summary)
    path_constraints: tuple = ()    # the controller's path constraints' names (summary)
    budget: float = 0.0             # first-solve budget (s) before each loop; 0: none


def shown_entries(cfg: StudyConfig) -> list:
    """The start coordinates the summary's tables and the map show: the box's entries, or with
    --starts the states that differ between the rows (all states if none does)."""
    if cfg.box:
        return [b[0] for b in cfg.box]
    rows = np.asarray(cfg.starts, dtype=float).reshape(-1, len(cfg.states))
    varied = [s for j, s in enumerate(cfg.states) if np.ptp(rows[:, j]) > 0]
    return varied or list(cfg.states)


def difference(name: str) -> tuple | None:
    """("a", "b") for a box entry "a-b" (a difference of two states), None for a state."""
    a, minus, b = name.partition("-")
    return (a.strip(), b.strip()) if minus else None


def draw_starts(cfg: StudyConfig) -> np.ndarray:
    """(samples, nx): the rows of --starts, or the setpoint with the box's entries uniform in
    [lo, hi): a state is drawn directly, a difference "a-b" by drawing b = a - U(lo, hi) after
    the entries before it (a keeps its value: drawn by its own entry, derived by an earlier
    difference, or the setpoint's).  One draw per entry and sample, in the order given."""
    if cfg.starts is not None:
        return np.array(cfg.starts, dtype=float).reshape(len(cfg.starts), len(cfg.states))
    starts = np.tile(np.asarray(cfg.setpoint, float), (cfg.samples, 1))
    if cfg.box:
        lo = np.array([b[1] for b in cfg.box])
        hi = np.array([b[2] for b in cfg.box])
        draws = np.random.default_rng(cfg.seed).uniform(lo, hi, size=(cfg.samples, len(cfg.box)))
        for j, (name, _, _) in enumerate(cfg.box):
            pair = difference(name)
            if pair is None:
                starts[:, cfg.states.index(name)] = draws[:, j]
        for j, (name, _, _) in enumerate(cfg.box):
            pair = difference(name)
            if pair is not None:
                a, b = (cfg.states.index(s) for s in pair)
                starts[:, b] = starts[:, a] - draws[:, j]
    return starts


def box_value(entry: str, states, start) -> float:
    """The start's value of a box entry (a state, or the difference "a-b")."""
    pair = difference(entry)
    if pair is None:
        return float(start[states.index(entry)])
    return float(start[states.index(pair[0])] - start[states.index(pair[1])])


def path_violation(constraints, states, xs) -> float:
    """The largest violation max(lower - g(x), g(x) - upper, 0) of the path constraints
    (controller.json's {name, expr, bounds}) over the states ``xs`` (rows); 0 without any."""
    if not constraints:
        return 0.0
    import sympy as sp

    from ..derive.expressions import parse_expression
    syms = {n: sp.Symbol(n, real=True) for n in states}
    xs = np.asarray(xs, dtype=float)
    worst = 0.0
    for pc in constraints:
        f = sp.lambdify([syms[n] for n in states], parse_expression(pc["expr"], syms, pc["name"]),
                        "numpy")
        g = np.broadcast_to(np.asarray(f(*xs.T), dtype=float), (len(xs),))
        lo, hi = pc["bounds"]
        if lo is not None:
            worst = max(worst, float(np.max(lo - g)))
        if hi is not None:
            worst = max(worst, float(np.max(g - hi)))
    return worst


def run_sample(item, package, duration, options, tol, plant_delay=None, plant=None, noise=None,
               seed=0, budget=0.0, plant_lag=None) -> dict:
    """One closed loop on a worker: ``item = (index, x0, weights)`` with weights (q, r) for
    Controller.set_weights or None; a fresh controller per sample (the tuner's trials too).
    ``plant_delay`` and ``plant``: the plant's imperfections of sim.simulate (--delay,
    --plant-param), and ``plant_lag`` (--plant-lag, issue 36).  With ``noise`` (issue 20) the
    measurements carry Gaussian noise drawn from default_rng([seed, index]), and the row adds
    the rest columns (rest_columns).  With
    ``budget`` > 0 the loop starts as the demo's and nhmpc-sim's do (sim.simulate's budget)."""
    index, x0, weights = item
    with package.controller(**options) as c:
        if weights is not None:
            c.set_weights(*weights)
        res = simulate(c, x0, duration, progress=False, plant_delay=plant_delay, plant=plant,
                       budget=budget,
                       **({} if noise is None else dict(noise=noise, seed=[seed, index])),
                       **({} if plant_lag is None else dict(plant_lag=plant_lag)))
        setpoint = c.setpoint.copy()
        rest = None if noise is None and c.tolerance is None else rest_columns(res, c)
        # the true state at every plant substep (the path the vehicle drove)
        violation = path_violation(c.meta.get("path_constraints", ()), c.states, res["x_fine"])
    dev = res["x"] - setpoint
    err = np.max(np.abs(dev), axis=1)
    within = err <= tol
    converged = bool(within[-1])
    time_to_tol = None
    if converged:
        outside = np.flatnonzero(~within)
        time_to_tol = float(res["t"][outside[-1] + 1] if outside.size else res["t"][0])
    return {"sample": int(index), "start": [float(v) for v in x0],
            "final_dev": [float(v) for v in dev[-1]], "converged": converged,
            "time_to_tol": time_to_tol, "non_ok": int(np.sum(res["status"][1:] > 1)),
            "stalled": stalled(dict(res, setpoint=setpoint)),
            "max_path_violation": violation,
            "median_solve_ms": float(np.median(res["solve_ms"])),
            "max_solve_ms": float(np.max(res["solve_ms"])), **({} if rest is None else rest)}


REST_COLUMNS = ("at_rest", "max_dev_over_tol", "path_last_third", "at_rest_within_tolerance")


def rest_columns(res, c) -> dict:
    """Issue 20's per-sample report: at rest at the end (stats.at_rest), max |x_i - d_i|/tol_i
    of the true state over the last third, the path of P over the last third, and "at rest
    within tolerance": at rest at the end and the true state within REST_EXIT (2) times the
    tolerance over the last third (the box a rest holds in)."""
    from ..run.sim import rest_report
    r = rest_report(res, c)
    at_rest = bool(len(res.get("at_rest", ())) and res["at_rest"][-1])
    ratio = r["max_dev_ratio"]
    return {"at_rest": at_rest, "max_dev_over_tol": ratio, "path_last_third": r["path_last_third"],
            "at_rest_within_tolerance": bool(at_rest and ratio <= 2.0)}


def run_study(cfg: StudyConfig, package, engine, plant_delay=None, plant=None,
              plant_lag=None) -> list:
    starts = draw_starts(cfg)
    items = [(i, tuple(float(v) for v in starts[i]), cfg.weights) for i in range(cfg.samples)]
    extra = {}
    if plant_delay is not None or plant is not None:   # issue 20 (none: the call as before)
        extra = dict(plant_delay=plant_delay, plant=plant)
    if plant_lag is not None:                          # issue 36: --plant-lag
        extra.update(plant_lag=plant_lag)
    if cfg.noise is not None:
        extra.update(noise=cfg.noise, seed=cfg.seed)
    if cfg.budget > 0:
        extra.update(budget=cfg.budget)
    return engine.map(run_sample, items, package=package, duration=cfg.duration,
                      options=cfg.options, tol=cfg.tol, **extra)


def csv_header(states) -> list:
    return (["sample", *(f"start_{s}" for s in states), *(f"dev_{s}" for s in states),
             "converged", "time_to_tol", "non_ok", "stalled", "max_path_violation",
             *TIMING_COLUMNS])


def write_results(path, rows, states) -> None:
    rest = bool(rows) and "at_rest" in rows[0]      # noise or a tolerance: the rest columns
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(csv_header(states) + (list(REST_COLUMNS) if rest else []))
        for r in rows:
            w.writerow([r["sample"], *map(repr, r["start"]), *map(repr, r["final_dev"]),
                        int(r["converged"]), "" if r["time_to_tol"] is None else repr(r["time_to_tol"]),
                        r["non_ok"], int(r["stalled"]), repr(r["max_path_violation"]),
                        repr(r["median_solve_ms"]),
                        repr(r["max_solve_ms"])]
                       + ([int(r["at_rest"]), repr(r["max_dev_over_tol"]),
                           repr(r["path_last_third"]), int(r["at_rest_within_tolerance"])]
                          if rest else []))


STALL_HINT = ("hint: {n} of {total} runs stalled (the value stopped decreasing while the state "
              "is still away from the setpoint); try other cost.state_weights / input_weights")


def summary_markdown(cfg: StudyConfig, rows, engine_description: str, wall_s: float,
                     name: str, table_rows: int = 5, plant_note: str = "") -> str:
    n = len(rows)
    conv = [r for r in rows if r["converged"]]
    bad = [r for r in rows if not r["converged"] or r["stalled"]]
    stalls = sum(r["stalled"] for r in rows)
    box = ", ".join(f"{b[0]} in [{b[1]:g}, {b[2]:g}]" for b in cfg.box) or "(none)"
    where = f"box: {box}" if cfg.starts is None else f"starts: {cfg.starts_file}"
    names = shown_entries(cfg)
    pcs = bool(cfg.path_constraints)

    def table(rs, title):
        cols = [f"start {s}" for s in names] + ["max \\|dev\\|", "time to tol (s)", "stalled", "non-ok"] \
            + (["max path violation"] if pcs else [])
        out = [f"### {title}", "", "| sample | " + " | ".join(cols) + " |",
               "|---" * (len(cols) + 1) + "|"]
        for r in rs:
            t = "" if r["time_to_tol"] is None else f"{r['time_to_tol']:g}"
            starts = [f"{box_value(s, cfg.states, r['start']):.4g}" for s in names]
            out.append(f"| {r['sample']} | " + " | ".join(
                starts + [f"{max(abs(v) for v in r['final_dev']):.3e}", t,
                          "yes" if r["stalled"] else "no", str(r["non_ok"])]
                + ([f"{r['max_path_violation']:.3g}"] if pcs else [])) + " |")
        return out + [""]

    lines = [f"# Convergence study: {name}", "",
             f"- samples: {n} (seed {cfg.seed}), {where}, duration {cfg.duration:g} s"
             if cfg.starts is None else f"- samples: {n}, {where}, duration {cfg.duration:g} s",
             f"- converged (max |final deviation| <= {cfg.tol:g}): {len(conv)} of {n} "
             f"({len(conv) / n:.1%})",
             f"- stalled: {stalls}, failed or stalled: {len(bad)}",
             *([] if cfg.options.get("max_time", NO_DEADLINE) >= NO_DEADLINE else
               [f"- deadline: {cfg.options['max_time']:g} s per solve; first solve: "
                + (f"{cfg.budget:g} s budget before the loop" if cfg.budget > 0 else
                   "in the first period (no budget)")]),
             *_path_summary(cfg, rows),
             *_rest_summary(cfg, rows),
             f"- engine: {engine_description}", f"- wall time: {wall_s:.1f} s", ""]
    if plant_note:     # issue 20: --delay / --plant-param
        lines[-1:-1] = [f"- {plant_note}"]
    if stalls:
        lines += [STALL_HINT.format(n=stalls, total=n), ""]
    slow = sorted(conv, key=lambda r: (-r["time_to_tol"], r["sample"]))[:table_rows]
    if slow:
        lines += table(slow, "Slowest converged starts")
    if bad:
        lines += table(bad[:table_rows], f"Failed or stalled starts (first {min(len(bad), table_rows)}"
                                         f" of {len(bad)})")
    return "\n".join(lines)


def _path_summary(cfg: StudyConfig, rows) -> list:
    """The summary's path-constraint line (only when the controller has path constraints)."""
    if not cfg.path_constraints or not rows:
        return []
    past = sum(r["max_path_violation"] > 0.0 for r in rows)
    return [f"- path constraints ({', '.join(cfg.path_constraints)}): {past} of {len(rows)} runs "
            f"went past a bound (largest violation "
            f"{max(r['max_path_violation'] for r in rows):.3g}, true state at every plant substep)"]


def _rest_summary(cfg: StudyConfig, rows) -> list:
    """The summary's rest lines (only with --noise or a tolerance in the spec)."""
    if not rows or "at_rest" not in rows[0]:
        return []
    noise = "none" if cfg.noise is None else ",".join(f"{v:g}" for v in cfg.noise)
    n = sum(r["at_rest_within_tolerance"] for r in rows)
    return [f"- measurement noise sigma: {noise}; at rest within tolerance (at rest at the end, "
            f"true state within 2x the tolerance in the last third): {n} of {len(rows)}"]


def save_map(path, cfg: StudyConfig, rows) -> None:
    """The box's first two states (or the one state against the final deviation): converged
    starts coloured by their time to converge, failed or stalled ones as red crosses."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = shown_entries(cfg)[:2]
    ok = [r for r in rows if r["converged"] and not r["stalled"]]
    bad = [r for r in rows if not (r["converged"] and not r["stalled"])]

    def coords(rs):
        xs = np.array([box_value(names[0], cfg.states, r["start"]) for r in rs])
        if len(names) > 1:
            ys = np.array([box_value(names[1], cfg.states, r["start"]) for r in rs])
        else:
            ys = np.array([max(max(abs(v) for v in r["final_dev"]), 1e-300) for r in rs])
        return xs, ys

    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    if ok:
        xs, ys = coords(ok)
        sc = ax.scatter(xs, ys, c=[r["time_to_tol"] for r in ok], cmap="viridis", s=28,
                        label=f"converged ({len(ok)})")
        fig.colorbar(sc, ax=ax, label=f"time to |dev| <= {cfg.tol:g} (s)")
    if bad:
        xs, ys = coords(bad)
        ax.scatter(xs, ys, marker="x", color="#d7191c", s=36, label=f"failed or stalled ({len(bad)})")
    ax.set_xlabel(f"start {names[0]}")
    if len(names) > 1:
        ax.set_ylabel(f"start {names[1]}")
    else:
        ax.set_ylabel("max |final deviation|")
        ax.set_yscale("log")
    ax.set_title(f"{len(rows)} closed loops of {cfg.duration:g} s")
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _box(text: str, states) -> tuple:
    """--box NAME=LO:HI[,...]: NAME a state, or the difference of two states "a-b" (then b is
    drawn as a - U(LO, HI), a keeping its own value: boxed, derived by an earlier difference or
    the setpoint's).  Refused: b boxed itself or derived twice (over-determined), a derived by
    a later difference (list it first)."""
    out, seen, derived = [], set(), {}
    for k, part in enumerate(text.split(",")):
        field = f"--box[{k}]"
        name, eq, rng = part.partition("=")
        name = name.strip()
        lo_t, colon, hi_t = rng.partition(":")
        if not eq or not colon or not name:
            raise ValueError(f"{field}: expected NAME=LO:HI or A-B=LO:HI, got {part.strip()!r}")
        pair = difference(name)
        for s in (pair or (name,)):
            if s not in states:
                raise ValueError(f"{field}: {s!r} is not a state (states: {', '.join(states)})")
        if pair is not None:
            a, b = pair
            if a == b:
                raise ValueError(f"{field}: {name!r} is the difference of a state with itself")
            name = f"{a}-{b}"
            if b in seen:
                raise ValueError(f"{field}: {name}: {b!r} is boxed itself; box either {b!r} or "
                                 f"the difference {name}, not both")
            if b in derived:
                raise ValueError(f"{field}: {name}: {b!r} is already given by {derived[b]}")
            derived[b] = name
        elif name in seen:
            raise ValueError(f"{field}: state {name!r} given twice")
        elif name in derived:
            raise ValueError(f"{field}: {name}: {name!r} is already given by {derived[name]}; box "
                             f"either {name!r} or the difference, not both")
        seen.add(name)
        lo = parse_vector(lo_t, f"{field}.{name}.LO")
        hi = parse_vector(hi_t, f"{field}.{name}.HI")
        if len(lo) != 1 or len(hi) != 1:
            raise ValueError(f"{field}: expected NAME=LO:HI, got {part.strip()!r}")
        if not lo[0] < hi[0]:
            raise ValueError(f"{field}: {name}: LO must be < HI, got {lo[0]:g}:{hi[0]:g}")
        out.append((name, lo[0], hi[0]))
    for k, (name, _, _) in enumerate(out):     # a difference's a derived only later: refuse
        pair = difference(name)
        if pair is not None and pair[0] in derived:
            later = [j for j, e in enumerate(out) if e[0] == derived[pair[0]]][0]
            if later > k:
                raise ValueError(f"--box[{k}]: {name}: {pair[0]!r} is given by "
                                 f"{derived[pair[0]]} (--box[{later}]); list that entry first")
    return tuple(out)


def _starts(path: str, states) -> tuple:
    """--starts FILE.csv: a header of state names (every state once, any order), then one start
    per row of numbers; the rows in the controller's state order."""
    field = f"--starts {path}"
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = [r for r in csv.reader(fh) if any(c.strip() for c in r)]
    except UnicodeDecodeError:
        raise ValueError(f"{field}: not a text CSV file") from None
    except csv.Error as exc:
        raise ValueError(f"{field}: not a CSV file ({exc})") from None
    if not rows:
        raise ValueError(f"{field}: empty file (expected a header of state names, then one start "
                         f"per row)")
    header = [h.strip() for h in rows[0]]
    for h in header:
        if h not in states:
            raise ValueError(f"{field}: column {h!r} is not a state (states: {', '.join(states)})")
        if header.count(h) > 1:
            raise ValueError(f"{field}: column {h!r} given twice")
    missing = [s for s in states if s not in header]
    if missing:
        raise ValueError(f"{field}: no column for state{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)} (the header names every state)")
    if len(rows) == 1:
        raise ValueError(f"{field}: no starts (only the header)")
    out = []
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ValueError(f"{field}: line {i}: {len(row)} cells, the header has {len(header)}")
        vals = {}
        for h, cell in zip(header, row):
            try:
                v = float(cell)
            except ValueError:
                raise ValueError(f"{field}: line {i}, column {h}: not a number: {cell.strip()!r}") \
                    from None
            if not math.isfinite(v):
                raise ValueError(f"{field}: line {i}, column {h}: not finite: {cell.strip()!r}")
            vals[h] = v
        out.append(tuple(vals[s] for s in states))
    return tuple(out)


def _weights(text: str) -> tuple:
    q, colon, r = text.partition(":")
    if not colon:
        raise ValueError(f"--weights: expected Q1,..,Qn:R1,..,Rm, got {text!r}")
    return (tuple(parse_vector(q, "--weights.Q")), tuple(parse_vector(r, "--weights.R")))


def _run_options(a) -> float:
    """The flags every study checks the same way (ValueError naming the flag); returns the
    first-solve budget (10 s with a deadline, 0 without, unless --budget says)."""
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        raise ValueError("--duration must be > 0")
    if a.workers is not None and a.workers < 1:
        raise ValueError("--workers must be >= 1")
    if a.scheduler is not None and a.workers is not None:
        raise ValueError("--workers applies to the LocalCluster only, not with --scheduler")
    if a.max_time is not None and not (math.isfinite(a.max_time) and a.max_time > 0):
        raise ValueError("--max-time must be > 0")
    if not (math.isfinite(a.tol) and a.tol > 0):
        raise ValueError("--tol must be > 0")
    check_budget(a.budget)
    return (10.0 if a.max_time is not None else 0.0) if a.budget is None else a.budget


def _scenes(a, outdir: Path, meta: dict) -> int:
    """--scenes DIR (study/scenes.py): the flags that apply checked here, ValueError else."""
    for flag, val in (("--box", a.box), ("--starts", a.starts), ("--samples", a.samples),
                      ("--weights", a.weights), ("--noise", a.noise), ("--delay", a.delay),
                      ("--plant-param", a.plant_param), ("--plant-lag", a.plant_lag)):
        if val is not None:
            raise ValueError(f"{flag}: not with --scenes")
    budget = _run_options(a)
    out = Path(a.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out: {out} exists and is not a directory")
    from .scenes import main_scenes
    options = {"max_time": NO_DEADLINE if a.max_time is None else a.max_time}
    deadline = ("no deadline per solve (deterministic)" if a.max_time is None
                else f"deadline {a.max_time:g} s per solve, first-solve budget {budget:g} s")
    return main_scenes(a, outdir, meta, options, budget, deadline)


def main(argv=None) -> int:
    """nhmpc-study OUTDIR (--box NAME=LO:HI[,...] --samples N | --starts FILE.csv) --duration T
    --seed S --out DIR [--scheduler ADDRESS] [--workers K] [--max-time S] [--budget S]
    [--weights Q:R] [--tol 1e-3]"""
    p = _Parser(prog="nhmpc-study",
                description="convergence study: closed loops from starts drawn in a box (or "
                            "listed in a CSV file), on Dask")
    p.add_argument("outdir")
    p.add_argument("--box", default=None, help="NAME=LO:HI[,NAME=LO:HI...] over state names or "
                   "differences of two (theta-theta1=-1:1: theta1 drawn so that theta-theta1 is "
                   "in the range)")
    p.add_argument("--starts", default=None, help="CSV file: a header of state names, one start "
                   "per row (instead of --box and --samples)")
    p.add_argument("--samples", type=int, default=None, help="starts drawn in the --box")
    p.add_argument("--scenes", default=None, metavar="DIR",
                   help="a folder of scene files (start, goal, obstacles; docs/parking.md): "
                        "one closed loop each, results.csv with parked, time to park, minimum "
                        "clearance and overlap per scene (instead of --box / --starts)")
    p.add_argument("--duration", type=float, default=None,
                   help="closed-loop seconds per sample (required; with --scenes: instead of "
                        "each scene's own)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="directory for results.csv, summary.md, map.png")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:8786); "
                   "default: a LocalCluster on this machine")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: CPUs)")
    p.add_argument("--max-time", type=float, default=None,
                   help="per-solve deadline in s (default: none, so results are deterministic)")
    p.add_argument("--budget", type=float, default=None,
                   help="first-solve budget in s (<name>_prepare before each loop, as nhmpc-sim "
                        "and the demo do; default: 10 with --max-time, none without: then no "
                        "deadline cuts the first solve)")
    p.add_argument("--weights", default=None, help="run-time cost weights Q1,..,Qn:R1,..,Rm")
    p.add_argument("--tol", type=float, default=1e-3, help="converged: max |final deviation| <= tol")
    add_imperfection_flags(p)      # issues 20, 36: --delay, --plant-param, --plant-lag, --noise
    try:
        a = p.parse_args(argv)
        from .engine import ControllerPackage
        outdir = Path(a.outdir)
        if not (outdir / "controller.json").is_file():
            raise ValueError(f"{outdir}: no controller.json (run the generator first)")
        meta = read_metadata(outdir)
        states = tuple(meta["states"])
        if a.scenes is not None:
            return _scenes(a, outdir, meta)
        if (a.box is None) == (a.starts is None):
            raise ValueError("give either --box (with --samples) or --starts FILE.csv")
        starts = None
        if a.starts is not None:
            if a.samples is not None:
                raise ValueError("--samples: not with --starts (every row of the file is a "
                                 "sample)")
            starts = _starts(a.starts, states)
            box, samples = (), len(starts)
        else:
            box = _box(a.box, states)
            if a.samples is None:
                raise ValueError("--samples: required with --box")
            if a.samples < 1:
                raise ValueError(f"--samples must be >= 1, got {a.samples}")
            samples = a.samples
        if a.duration is None:
            raise ValueError("--duration: required (closed-loop seconds per sample)")
        budget = _run_options(a)
        if a.seed < 0:
            raise ValueError("--seed must be >= 0")
        weights = None if a.weights is None else _weights(a.weights)
        noise = None
        if a.noise is not None:
            noise = tuple(parse_vector(a.noise, "--noise"))
            if len(noise) not in (1, len(states)):
                raise ValueError(f"--noise: expected 1 or {len(states)} values, got {len(noise)}")
            if any(v < 0 for v in noise):
                raise ValueError("--noise: sigma must be >= 0")
        out = Path(a.out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out: {out} exists and is not a directory")
        package = ControllerPackage.from_outdir(outdir)
        options = {"max_time": NO_DEADLINE if a.max_time is None else a.max_time}
        plant_params = None if a.plant_param is None else parse_plant_params(a.plant_param)
        if plant_params is not None:
            spec_path, spec_label = plant_spec(outdir, a.spec)
        plant = None
        with package.controller(**options) as probe:   # fail here, not on every worker
            check_delay(a.delay, probe.dt)
            if plant_params is not None:
                plant = plant_for(probe, spec_path, plant_params, spec_label)
            lag = plant_lag_for(probe, a.plant_lag, outdir, a.spec, plant)
            if lag is not None and lag.active:
                plant = None              # the lag's model is the plant (with the parameters)
            plant_note = ""
            if (a.delay is not None or probe.input_delay > 0 or plant is not None
                    or lag is not None):
                plant_note = plant_line(probe, a.delay, plant_params, lag)
            if weights is not None:
                if not hasattr(probe, "set_weights"):
                    raise ValueError(WEIGHTS_MISSING)
                try:
                    probe.set_weights(*weights)
                except AttributeError:       # built before weights were run-time parameters
                    raise ValueError(WEIGHTS_MISSING) from None
                except ValueError as exc:
                    raise ValueError(f"--weights: {exc}") from None
            setpoint = tuple(float(v) for v in probe.setpoint)
        cfg = StudyConfig(states=states, setpoint=setpoint, box=box, samples=samples,
                          duration=a.duration, seed=a.seed, tol=a.tol, options=options,
                          weights=weights, noise=noise, tolerance=meta.get("tolerance"),
                          starts=starts, starts_file="" if a.starts is None else a.starts,
                          path_constraints=tuple(pc["name"]
                                                 for pc in meta.get("path_constraints", ())),
                          budget=budget)
    except (ValueError, SpecError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from ..emit.outdir import write_outdir
    from .engine import TaskError, start_engine
    t0 = time.perf_counter()
    engine = start_engine(a.scheduler, a.workers)
    if engine is None:
        return 2
    try:
        with engine:
            rows = run_study(cfg, package, engine, plant_delay=a.delay, plant=plant,
                             plant_lag=lag)
            description = engine.description
    except TaskError as exc:
        print(f"error: sample {exc.index} failed on a worker: {exc}", file=sys.stderr)
        return 3
    wall = time.perf_counter() - t0
    text = summary_markdown(cfg, rows, description, wall, package.name,
                            plant_note=plant_note)

    def write(tmp: Path) -> None:
        write_results(tmp / "results.csv", rows, states)
        (tmp / "summary.md").write_text(text + "\n", encoding="utf-8")
        save_map(tmp / "map.png", cfg, rows)

    write_outdir(out, write)
    conv = sum(r["converged"] for r in rows)
    print(f"{package.name}: {conv} of {len(rows)} converged ({description}, {wall:.1f} s); "
          f"wrote {out}/results.csv, summary.md, map.png")
    if rows and "at_rest" in rows[0]:
        print(f"at rest within tolerance: {sum(r['at_rest_within_tolerance'] for r in rows)} of "
              f"{len(rows)}")
    stalls = sum(r["stalled"] for r in rows)
    if stalls:
        print(STALL_HINT.format(n=stalls, total=len(rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
