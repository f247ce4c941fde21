"""Convergence studies: many closed loops (``sim.simulate``) from starts drawn in a box, run on
the :mod:`engine` (a LocalCluster or a Dask scheduler), written as DIR/results.csv,
DIR/summary.md and DIR/map.png.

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
from ..run.sim import add_imperfection_flags, check_delay, plant_line
from ..run.plant import parse_plant_params, plant_for
from ..derive.expressions import SpecError

NO_DEADLINE = 1e9   # max_time (s) when --max-time is not given: never reached, so deterministic
TIMING_COLUMNS = ("median_solve_ms", "max_solve_ms")
WEIGHTS_MISSING = "--weights: this controller has no run-time weights (regenerate it)"


@dataclass(frozen=True)
class StudyConfig:
    states: tuple             # the controller's state names
    setpoint: tuple
    box: tuple                # ((name, lo, hi), ...) in the order given
    samples: int
    duration: float
    seed: int
    tol: float
    options: dict             # controller options (max_time)
    weights: tuple | None     # (q, r) for Controller.set_weights, or None
    noise: tuple | None = None      # measurement noise sigma (one, or one per state), or None
    tolerance: tuple | None = None  # the controller's parking tolerance (spec), or None


def draw_starts(cfg: StudyConfig) -> np.ndarray:
    """(samples, nx): the setpoint, with the box's states uniform in [lo, hi)."""
    starts = np.tile(np.asarray(cfg.setpoint, float), (cfg.samples, 1))
    if cfg.box:
        lo = np.array([b[1] for b in cfg.box])
        hi = np.array([b[2] for b in cfg.box])
        draws = np.random.default_rng(cfg.seed).uniform(lo, hi, size=(cfg.samples, len(cfg.box)))
        for j, (name, _, _) in enumerate(cfg.box):
            starts[:, cfg.states.index(name)] = draws[:, j]
    return starts


def run_sample(item, package, duration, options, tol, plant_delay=None, plant=None, noise=None,
               seed=0) -> dict:
    """One closed loop on a worker: ``item = (index, x0, weights)`` with weights (q, r) for
    Controller.set_weights or None; a fresh controller per sample (the tuner's trials too).
    ``plant_delay`` and ``plant``: the plant's imperfections of sim.simulate (--delay,
    --plant-param).  With ``noise`` (issue 20) the measurements carry Gaussian noise drawn from
    default_rng([seed, index]), and the row adds the rest columns (rest_columns)."""
    index, x0, weights = item
    with package.controller(**options) as c:
        if weights is not None:
            c.set_weights(*weights)
        res = simulate(c, x0, duration, progress=False, plant_delay=plant_delay, plant=plant,
                       **({} if noise is None else dict(noise=noise, seed=[seed, index])))
        setpoint = c.setpoint.copy()
        rest = None if noise is None and c.tolerance is None else rest_columns(res, c)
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


def run_study(cfg: StudyConfig, package, engine, plant_delay=None, plant=None) -> list:
    starts = draw_starts(cfg)
    items = [(i, tuple(float(v) for v in starts[i]), cfg.weights) for i in range(cfg.samples)]
    extra = {}
    if plant_delay is not None or plant is not None:   # issue 20 (none: the call as before)
        extra = dict(plant_delay=plant_delay, plant=plant)
    if cfg.noise is not None:
        extra.update(noise=cfg.noise, seed=cfg.seed)
    return engine.map(run_sample, items, package=package, duration=cfg.duration,
                      options=cfg.options, tol=cfg.tol, **extra)


def csv_header(states) -> list:
    return (["sample", *(f"start_{s}" for s in states), *(f"dev_{s}" for s in states),
             "converged", "time_to_tol", "non_ok", "stalled", *TIMING_COLUMNS])


def write_results(path, rows, states) -> None:
    rest = bool(rows) and "at_rest" in rows[0]      # noise or a tolerance: the rest columns
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(csv_header(states) + (list(REST_COLUMNS) if rest else []))
        for r in rows:
            w.writerow([r["sample"], *map(repr, r["start"]), *map(repr, r["final_dev"]),
                        int(r["converged"]), "" if r["time_to_tol"] is None else repr(r["time_to_tol"]),
                        r["non_ok"], int(r["stalled"]), repr(r["median_solve_ms"]),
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
    names = [b[0] for b in cfg.box]

    def table(rs, title):
        cols = [f"start {s}" for s in names] + ["max \\|dev\\|", "time to tol (s)", "stalled", "non-ok"]
        out = [f"### {title}", "", "| sample | " + " | ".join(cols) + " |",
               "|---" * (len(cols) + 1) + "|"]
        for r in rs:
            t = "" if r["time_to_tol"] is None else f"{r['time_to_tol']:g}"
            starts = [f"{r['start'][cfg.states.index(s)]:.4g}" for s in names]
            out.append(f"| {r['sample']} | " + " | ".join(
                starts + [f"{max(abs(v) for v in r['final_dev']):.3e}", t,
                          "yes" if r["stalled"] else "no", str(r["non_ok"])]) + " |")
        return out + [""]

    lines = [f"# Convergence study: {name}", "",
             f"- samples: {n} (seed {cfg.seed}), box: {box}, duration {cfg.duration:g} s",
             f"- converged (max |final deviation| <= {cfg.tol:g}): {len(conv)} of {n} "
             f"({len(conv) / n:.1%})",
             f"- stalled: {stalls}, failed or stalled: {len(bad)}",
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

    names = [b[0] for b in cfg.box][:2]
    ix = [cfg.states.index(s) for s in names]
    ok = [r for r in rows if r["converged"] and not r["stalled"]]
    bad = [r for r in rows if not (r["converged"] and not r["stalled"])]

    def coords(rs):
        xs = np.array([r["start"][ix[0]] for r in rs])
        if len(ix) > 1:
            ys = np.array([r["start"][ix[1]] for r in rs])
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
    if len(ix) > 1:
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
    out, seen = [], set()
    for k, part in enumerate(text.split(",")):
        field = f"--box[{k}]"
        name, eq, rng = part.partition("=")
        name = name.strip()
        lo_t, colon, hi_t = rng.partition(":")
        if not eq or not colon or not name:
            raise ValueError(f"{field}: expected NAME=LO:HI, got {part.strip()!r}")
        if name not in states:
            raise ValueError(f"{field}: {name!r} is not a state (states: {', '.join(states)})")
        if name in seen:
            raise ValueError(f"{field}: state {name!r} given twice")
        seen.add(name)
        lo = parse_vector(lo_t, f"{field}.{name}.LO")
        hi = parse_vector(hi_t, f"{field}.{name}.HI")
        if len(lo) != 1 or len(hi) != 1:
            raise ValueError(f"{field}: expected NAME=LO:HI, got {part.strip()!r}")
        if not lo[0] < hi[0]:
            raise ValueError(f"{field}: {name}: LO must be < HI, got {lo[0]:g}:{hi[0]:g}")
        out.append((name, lo[0], hi[0]))
    return tuple(out)


def _weights(text: str) -> tuple:
    q, colon, r = text.partition(":")
    if not colon:
        raise ValueError(f"--weights: expected Q1,..,Qn:R1,..,Rm, got {text!r}")
    return (tuple(parse_vector(q, "--weights.Q")), tuple(parse_vector(r, "--weights.R")))


def main(argv=None) -> int:
    """nhmpc-study OUTDIR --box NAME=LO:HI[,...] --samples N --duration T --seed S --out DIR
    [--scheduler ADDRESS] [--workers K] [--max-time S] [--weights Q:R] [--tol 1e-3]"""
    p = _Parser(prog="nhmpc-study",
                description="convergence study: closed loops from starts drawn in a box, on Dask")
    p.add_argument("outdir")
    p.add_argument("--box", required=True, help="NAME=LO:HI[,NAME=LO:HI...] over state names")
    p.add_argument("--samples", type=int, required=True)
    p.add_argument("--duration", type=float, required=True, help="closed-loop seconds per sample")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="directory for results.csv, summary.md, map.png")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:8786); "
                   "default: a LocalCluster on this machine")
    p.add_argument("--workers", type=int, default=None, help="LocalCluster workers (default: CPUs)")
    p.add_argument("--max-time", type=float, default=None,
                   help="per-solve deadline in s (default: none, so results are deterministic)")
    p.add_argument("--weights", default=None, help="run-time cost weights Q1,..,Qn:R1,..,Rm")
    p.add_argument("--tol", type=float, default=1e-3, help="converged: max |final deviation| <= tol")
    add_imperfection_flags(p)      # issue 20: --delay, --plant-param, --spec, --noise
    try:
        a = p.parse_args(argv)
        from .engine import ControllerPackage
        outdir = Path(a.outdir)
        if not (outdir / "controller.json").is_file():
            raise ValueError(f"{outdir}: no controller.json (run the generator first)")
        meta = read_metadata(outdir)
        states = tuple(meta["states"])
        box = _box(a.box, states)
        if a.samples < 1:
            raise ValueError(f"--samples must be >= 1, got {a.samples}")
        if not (math.isfinite(a.duration) and a.duration > 0):
            raise ValueError("--duration must be > 0")
        if a.workers is not None and a.workers < 1:
            raise ValueError("--workers must be >= 1")
        if a.scheduler is not None and a.workers is not None:
            raise ValueError("--workers applies to the LocalCluster only, not with --scheduler")
        if a.max_time is not None and not (math.isfinite(a.max_time) and a.max_time > 0):
            raise ValueError("--max-time must be > 0")
        if not (math.isfinite(a.tol) and a.tol > 0):
            raise ValueError("--tol must be > 0")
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
        if plant_params is not None and a.spec is None:
            raise ValueError("--plant-param needs --spec SPEC.yaml, the spec OUTDIR was generated "
                             "from (controller.json keeps G(x) with the parameters substituted)")
        plant = None
        with package.controller(**options) as probe:   # fail here, not on every worker
            check_delay(a.delay, probe.dt)
            if plant_params is not None:
                plant = plant_for(probe, a.spec, plant_params)
            plant_note = ""
            if a.delay is not None or probe.input_delay > 0 or plant is not None:
                plant_note = plant_line(probe, a.delay, plant_params)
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
        cfg = StudyConfig(states=states, setpoint=setpoint, box=box, samples=a.samples,
                          duration=a.duration, seed=a.seed, tol=a.tol, options=options,
                          weights=weights, noise=noise, tolerance=meta.get("tolerance"))
    except (ValueError, SpecError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from ..emit.outdir import write_outdir
    from .engine import Engine
    from .engine import TaskError
    t0 = time.perf_counter()
    try:
        engine = Engine(a.scheduler, a.workers, progress=True)
    except (OSError, TimeoutError) as exc:
        print(f"error: --scheduler: cannot connect to {a.scheduler}: {exc}", file=sys.stderr)
        return 2
    try:
        with engine:
            rows = run_study(cfg, package, engine, plant_delay=a.delay, plant=plant)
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
