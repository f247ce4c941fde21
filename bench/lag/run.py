"""The shipped kinematic controllers on a plant whose velocities follow the commands with a
first-order lag (issue 36's "Why" table, measured with nhmpc-sim's --plant-lag plant):

    .venv/bin/python -m bench.lag.run [--taus 0,0.05,0.1,0.25] [--only kinematic_car]
                                      [--table why|aware|both]

Copies generated/kinematic_car and generated/two_trailers into a temporary directory, builds
them (make), and runs each 45 s from the paper's start (car x0 = (0, 0.2, 0, 0), two trailers
(-0.4, 0.2, 0, 0, 0)) on plants with the lag tau on both inputs (plant.PlantLag, w(0) = 0, the
plant's default 10x substeps).  Per run, over the last 15 s (t >= 30 s): max_k max_i |x_i - d_i|
of the true state at the samples (every state, in its own unit), and the path the reference
point P drove (drawing.position, along every plant substep).  Prints a Markdown table, the
date and the machine.  Deterministic: a 10 s deadline per solve and a 10 s first-solve budget
(nhmpc-sim's), so the machine's load cannot cut a solve.

The second table (``--table aware``) puts the lag-aware controllers (issue 36, item 3) beside
the kinematic ones: for the car, one trailer and two trailers, the shipped spec with
``actuators: {v: {lag: tau}, omega: {lag: tau}}`` and the velocities weighted like the inputs
(q_w = r), generated and built, on the same plants (tau = 0.1 and 0.25 s on both inputs): the
lag-aware controller on its own model, and on a plant whose lags are 1.5 tau (50 % off the
model, --plant-lag).  Per run the same two numbers (over the vehicle's states x only) and
whether the paper's end state (tests/test_closed_loop.py's bounds) holds at twice the paper's
time.  The kinematic controller's plant integrates w exactly (PlantLag), the lag-aware one's
by RK4 on (x, w) at the same substeps (ParamPlant / the controller's plant_step).
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import platform
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
VEHICLES = (("kinematic_car", (0.0, 0.2, 0.0, 0.0)), ("two_trailers", (-0.4, 0.2, 0.0, 0.0, 0.0)))
DURATION, LAST = 45.0, 15.0
TAUS = (0.0, 0.05, 0.1, 0.25)


def build(name: str, root: Path) -> Path:
    out = root / name
    shutil.copytree(ROOT / "generated" / name, out)
    make(out, "-j2")
    return out


def run(outdir: Path, x0, tau: float) -> dict:
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.plant import PlantLag, plant_for
    from nhmpc_codegen.run.sim import path_length, simulate
    with Controller(outdir, max_time=10.0) as c:
        model = plant_for(c, outdir / "spec.yaml", {}) if tau > 0 else None
        lag = PlantLag([tau] * c.nu, model)
        res = simulate(c, x0, DURATION, plant_lag=lag, budget=10.0)
        k0 = int(round((DURATION - LAST) / c.dt))
        sub = (len(res["x_fine"]) - 1) // (len(res["t"]) - 1)
        dev = np.abs(res["x"][k0:] - c.setpoint).max()
        return dict(dev=float(dev), path=path_length(c, res["x_fine"][k0 * sub:]),
                    final=float(np.abs(res["x"][-1] - c.setpoint).max()),
                    non_ok=int(np.sum(res["status"] > 1)))


DEG = math.pi / 180
# (vehicle, x0, the paper's time, its end state as (state index, bound)): the bounds of
# tests/test_closed_loop.py (the paper's Sec. 5)
AWARE = (("kinematic_car", (0.0, 0.2, 0.0, 0.0), 15.0, ((1, 1e-6), (2, 0.01 * DEG))),
         ("one_trailer", (0.0, 0.3, 0.0, 0.0), 20.0,
          ((0, 0.2e-3), (1, 0.5e-3), (2, 2 * DEG), (3, 0.5 * DEG))),
         ("two_trailers", (-0.4, 0.2, 0.0, 0.0, 0.0), 15.0,
          ((1, 0.2e-3), (3, 0.03 * DEG), (4, 0.002 * DEG))))
AWARE_TAUS = (0.1, 0.25)
MISMATCH = 1.5


def build_aware(name: str, tau: float, root: Path) -> Path:
    """The shipped spec of ``name`` with a lag tau on every input, generated and built."""
    import yaml
    data = yaml.safe_load((ROOT / "examples" / f"{name}.yaml").read_text(encoding="utf-8"))
    data["name"] = f"{name}_lag"
    data["actuators"] = {u: {"lag": tau} for u in data["inputs"]}
    data["cost"]["state_weights"] = list(data["cost"]["state_weights"]) + \
        list(data["cost"]["input_weights"])
    spec = root / f"{name}_lag_{tau:g}.yaml"
    spec.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = root / f"{name}_lag_{tau:g}"
    subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                   check=True, capture_output=True)
    make(out, "-j2")
    return out


def _measure(c, res, n: int, T: float, end) -> dict:
    from nhmpc_codegen.run.sim import path_length
    k0 = int(round((DURATION - LAST) / c.dt))
    sub = (len(res["x_fine"]) - 1) // (len(res["t"]) - 1)
    x = res["x"][:, :n] - c.setpoint[:n]
    at = x[int(round(2 * T / c.dt))]
    return dict(dev=float(np.abs(x[k0:]).max()), path=path_length(c, res["x_fine"][k0 * sub:]),
                met=all(abs(at[i]) <= b for i, b in end), non_ok=int(np.sum(res["status"] > 1)))


def run_kinematic(outdir: Path, x0, tau: float, T: float, end) -> dict:
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.plant import PlantLag, plant_for
    from nhmpc_codegen.run.sim import simulate
    with Controller(outdir, max_time=10.0) as c:
        lag = PlantLag([tau] * c.nu, plant_for(c, outdir / "spec.yaml", {}))
        res = simulate(c, x0, DURATION, plant_lag=lag, budget=10.0)
        return _measure(c, res, len(x0), T, end)


def run_aware(outdir: Path, x0, plant_tau, T: float, end) -> dict:
    """The lag-aware controller from rest (w = 0), on its own model (``plant_tau`` None) or
    with the plant's lags ``plant_tau`` on every input."""
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import plant_lag_for, simulate
    with Controller(outdir, max_time=10.0) as c:
        lag = None if plant_tau is None else plant_lag_for(
            c, ",".join(f"{u}={plant_tau:g}" for u in c.inputs), outdir, None)
        res = simulate(c, list(x0) + [0.0] * c.nu, DURATION, plant_lag=lag, budget=10.0)
        return _measure(c, res, len(x0), T, end)


def aware_table(only, root: Path) -> None:
    """The kinematic and the lag-aware controllers on the same lagging plants (module doc)."""
    rows = []
    for name, x0, T, end in AWARE:
        if only not in (None, name):
            continue
        kin = build(name, root)
        for tau in AWARE_TAUS:
            aware = build_aware(name, tau, root)
            cells = [run_kinematic(kin, x0, tau, T, end), run_aware(aware, x0, None, T, end),
                     run_aware(aware, x0, MISMATCH * tau, T, end)]
            rows.append((name, tau, T, cells))
            print(f"# {name} tau = {tau:g} s: " + "; ".join(
                f"max |x - d| {r['dev']:.2g}, path {r['path']:.2g} m, end state "
                f"{'met' if r['met'] else 'NOT met'}, non-ok {r['non_ok']}" for r in cells),
                flush=True)
    print()
    print("| vehicle | plant lag τ | kinematic controller | lag-aware, plant = model | "
          f"lag-aware, plant τ × {MISMATCH:g} |")
    print("|---|---|---|---|---|")
    for name, tau, T, cells in rows:
        text = [f"{r['dev']:.2g}, {r['path']:.2g} m, " + ("**met**" if r['met'] else "not met")
                for r in cells]
        print(f"| {name} | {tau:g} s | " + " | ".join(text) + " |")
    print()
    print("cells: max |x − d| and path driven over the last 15 s of 45 s; the paper's end state "
          "at twice the paper's time (car 30 s, one trailer 40 s, two trailers 30 s)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.lag.run")
    p.add_argument("--taus", default=",".join(f"{t:g}" for t in TAUS))
    p.add_argument("--only", default=None, help="one vehicle: kinematic_car, one_trailer (the "
                                                 "second table only) or two_trailers")
    p.add_argument("--table", choices=("why", "aware", "both"), default="both",
                   help="why: the kinematic controllers on lagging plants (issue 36's table); "
                        "aware: beside the lag-aware ones; both (default)")
    a = p.parse_args(argv)
    taus = [float(t) for t in a.taus.split(",")]
    vehicles = [v for v in VEHICLES if a.only in (None, v[0])]
    t0 = time.monotonic()
    results = {}
    if a.table == "aware":
        vehicles = []
    with tempfile.TemporaryDirectory() as tmp:
        if a.table in ("aware", "both"):
            (Path(tmp) / "aware").mkdir()
            aware_table(a.only, Path(tmp) / "aware")
        for name, x0 in vehicles:
            out = build(name, Path(tmp))
            for tau in taus:
                results[name, tau] = r = run(out, x0, tau)
                print(f"# {name} tau = {tau:g} s: max |x - d| {r['dev']:.2g}, path "
                      f"{r['path']:.2g} m, final {r['final']:.2g}, non-ok {r['non_ok']}",
                      flush=True)
    if vehicles:
        why_table(vehicles, taus, results)
    _footer(t0)
    return 0


def why_table(vehicles, taus, results) -> None:
    print()
    print("| plant lag τ | " + " | ".join(f"{n}: max \\|x − d\\|, path driven" for n, _ in vehicles)
          + " |")
    print("|---" * (len(vehicles) + 1) + "|")
    for tau in taus:
        cells = [f"{results[n, tau]['dev']:.2g}, {results[n, tau]['path']:.2g} m"
                 for n, _ in vehicles]
        print(f"| {tau:g} s | " + " | ".join(cells) + " |")


def _footer(t0) -> None:
    print()
    print(f"date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    cpu = next((line.split(":", 1)[1].strip() for line in
                Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")),
               platform.processor()) if Path("/proc/cpuinfo").exists() else platform.processor()
    print(f"machine: {cpu}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}, "
          f"Python {platform.python_version()}, {platform.machine()}")
    print(f"wall time: {time.monotonic() - t0:.0f} s")


if __name__ == "__main__":
    raise SystemExit(main())
