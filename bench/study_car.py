"""Convergence study of the kinematic car (riccati backend) on the Dask engine: the same 200
closed loops from starts in a (y, theta) box, on a LocalCluster of 1 and of 2 workers.

``python -m bench.study_car [--samples N]`` prints the wall times and their ratio, checks that
both runs give the same results (apart from solve times), writes the map to
docs/study_car_map.png and the section "Convergence study" of bench/RESULTS.md (between
markers; a rerun replaces it).  The box is one where the quadratic cost stalls (checked with
one closed loop, and with the same study on the quadratic controller)."""
from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.study.engine import ControllerPackage, Engine
from nhmpc_codegen.run.sim import simulate, stalled
from nhmpc_codegen.derive.spec import CostSpec, load_spec
from nhmpc_codegen.study.studies import NO_DEADLINE, StudyConfig, run_study, save_map

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "out" / "bench" / "study"
RESULTS = Path(__file__).resolve().parent / "RESULTS.md"
MAP = ROOT / "docs" / "study_car_map.png"
BEGIN = "<!-- study_car: begin (bench/study_car.py writes this part) -->"
END = "<!-- study_car: end -->"
BOX = (("y", -0.3, 0.3), ("theta", -0.5, 0.5))
DURATION, SEED, TOL = 30.0, 0, 1e-3
PROBE = (0.0, 0.2, 0.3, 0.0)    # one start in the box for the single closed-loop check


def build_car(cost_type: str) -> Path:
    spec = load_spec(ROOT / "examples" / "kinematic_car.yaml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend="riccati"))
    if cost_type == "quadratic":
        spec = dataclasses.replace(spec, cost=CostSpec("quadratic", (1.0,) * 4, (1.0,) * 2, "minimal"))
    out = OUT / f"car_{cost_type}"
    subprocess.run(["rm", "-rf", str(out)], check=True)
    generate(spec, derive(spec).cost, out)
    subprocess.run(["make", "-s", "-j2", "-C", str(out)], check=True, capture_output=True)
    return out


def one_loop(outdir: Path) -> tuple:
    with Controller(outdir, max_time=NO_DEADLINE) as c:
        res = simulate(c, PROBE, DURATION)
        dev = float(np.max(np.abs(res["x"][-1] - c.setpoint)))
        return dev, stalled(dict(res, setpoint=c.setpoint))


def timed_study(cfg, package, workers: int) -> tuple:
    t0 = time.perf_counter()
    with Engine(n_workers=workers, progress=False) as engine:
        t1 = time.perf_counter()
        rows = run_study(cfg, package, engine)
        t2 = time.perf_counter()
    return rows, t1 - t0, t2 - t1


def strip_timing(rows) -> list:
    return [{k: v for k, v in r.items() if not k.endswith("_solve_ms")} for r in rows]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.study_car")
    ap.add_argument("--samples", type=int, default=200)
    a = ap.parse_args(argv)
    tailored, quadratic = build_car("tailored"), build_car("quadratic")
    probe = {"tailored": one_loop(tailored), "quadratic": one_loop(quadratic)}
    for k, (dev, st) in probe.items():
        print(f"{k} from {PROBE}: max |final dev| {dev:.3e}, stalled {st}")
    states = ("x", "y", "theta", "phi")
    cfg = StudyConfig(states=states, setpoint=(0.0,) * 4, box=BOX, samples=a.samples,
                      duration=DURATION, seed=SEED, tol=TOL, options={"max_time": NO_DEADLINE},
                      weights=None)
    pkg = ControllerPackage.from_outdir(tailored)
    runs, load = {}, [os.getloadavg()[0]]
    for workers in (1, 2):
        rows, start_s, map_s = timed_study(cfg, pkg, workers)
        runs[workers] = (rows, start_s, map_s)
        print(f"{workers} worker(s): cluster start {start_s:.1f} s, {a.samples} samples {map_s:.1f} s")
    load.append(os.getloadavg()[0])
    same = strip_timing(runs[1][0]) == strip_timing(runs[2][0])
    rows = runs[2][0]
    qrows, _, q_s = timed_study(cfg, ControllerPackage.from_outdir(quadratic), 2)
    MAP.parent.mkdir(parents=True, exist_ok=True)
    save_map(MAP, cfg, rows)

    def frac(rs):
        return sum(r["converged"] for r in rs), sum(r["stalled"] for r in rs)

    conv, stall = frac(rows)
    qconv, qstall = frac(qrows)
    ttt = np.array([r["time_to_tol"] for r in rows if r["converged"]])
    ms = np.array([r["median_solve_ms"] for r in rows])
    ratio = runs[1][2] / runs[2][2]
    lines = [BEGIN, "## Convergence study (200 samples)", "",
             f"`python -m bench.study_car --samples {a.samples}` on {platform.node() or 'this machine'} "
             f"({os.cpu_count()} cores): the kinematic car (example weights, riccati backend, "
             f"H = 60), {a.samples} closed loops of {DURATION:g} s from starts uniform in "
             f"y in [-0.3, 0.3], theta in [-0.5, 0.5] (x = phi = 0; seed {SEED}), no deadline "
             f"(max_time 1e9), converged = max |final deviation| <= {TOL:g}.", "",
             "| engine | cluster start (s) | study wall time (s) | wall time / samples (s) |",
             "|---|---|---|---|"]
    for w in (1, 2):
        lines.append(f"| LocalCluster, {w} worker{'s' if w > 1 else ''} | {runs[w][1]:.1f} | "
                     f"{runs[w][2]:.1f} | {runs[w][2] / a.samples:.3f} |")
    lines += ["", f"- speed-up 1 -> 2 workers: **{ratio:.2f}x** (study wall time, cluster start "
              "excluded); results identical apart from the solve times: "
              f"{'yes' if same else 'NO'}",
              f"- tailored: {conv} of {a.samples} converged, {stall} stalled; time to tolerance "
              f"median {np.median(ttt):.2f} s, max {np.max(ttt):.2f} s; median solve "
              f"{np.median(ms):.2f} ms" if ttt.size else f"- tailored: {conv} converged",
              f"- quadratic cost (Q = I, R = I), same starts: {qconv} of {a.samples} converged, "
              f"{qstall} stalled (2 workers, {q_s:.1f} s); one closed loop from {PROBE}: "
              f"max |final dev| {probe['quadratic'][0]:.3f}, stalled {probe['quadratic'][1]} "
              f"(tailored: {probe['tailored'][0]:.1e})",
              f"- load average (1 min) before / after the two timed studies: "
              f"{load[0]:.2f} / {load[1]:.2f} (other processes on the 2 cores slow the "
              "2-worker run more than the 1-worker one)",
              "- map of the tailored study: `docs/study_car_map.png`", "", END]
    section = "\n".join(lines)
    text = RESULTS.read_text(encoding="utf-8")
    if BEGIN in text and END in text:
        text = text[:text.index(BEGIN)] + section + text[text.index(END) + len(END):]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    RESULTS.write_text(text, encoding="utf-8")
    print(section)
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
