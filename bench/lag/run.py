"""The shipped kinematic controllers on a plant whose velocities follow the commands with a
first-order lag (issue 36's "Why" table, measured with nhmpc-sim's --plant-lag plant):

    .venv/bin/python -m bench.lag.run [--taus 0,0.05,0.1,0.25] [--only kinematic_car]

Copies generated/kinematic_car and generated/two_trailers into a temporary directory, builds
them (make), and runs each 45 s from the paper's start (car x0 = (0, 0.2, 0, 0), two trailers
(-0.4, 0.2, 0, 0, 0)) on plants with the lag tau on both inputs (plant.PlantLag, w(0) = 0, the
plant's default 10x substeps).  Per run, over the last 15 s (t >= 30 s): max_k max_i |x_i - d_i|
of the true state at the samples (every state, in its own unit), and the path the reference
point P drove (drawing.position, along every plant substep).  Prints a Markdown table, the
date and the machine.  Deterministic: a 10 s deadline per solve and a 10 s first-solve budget
(nhmpc-sim's), so the machine's load cannot cut a solve.
"""
from __future__ import annotations

import argparse
import os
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.lag.run")
    p.add_argument("--taus", default=",".join(f"{t:g}" for t in TAUS))
    p.add_argument("--only", default=None, help="one vehicle: kinematic_car or two_trailers")
    a = p.parse_args(argv)
    taus = [float(t) for t in a.taus.split(",")]
    vehicles = [v for v in VEHICLES if a.only in (None, v[0])]
    t0 = time.monotonic()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, x0 in vehicles:
            out = build(name, Path(tmp))
            for tau in taus:
                results[name, tau] = r = run(out, x0, tau)
                print(f"# {name} tau = {tau:g} s: max |x - d| {r['dev']:.2g}, path "
                      f"{r['path']:.2g} m, final {r['final']:.2g}, non-ok {r['non_ok']}",
                      flush=True)
    print()
    print("| plant lag τ | " + " | ".join(f"{n}: max \\|x − d\\|, path driven" for n, _ in vehicles)
          + " |")
    print("|---" * (len(vehicles) + 1) + "|")
    for tau in taus:
        cells = [f"{results[n, tau]['dev']:.2g}, {results[n, tau]['path']:.2g} m"
                 for n, _ in vehicles]
        print(f"| {tau:g} s | " + " | ".join(cells) + " |")
    print()
    print(f"date: {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    cpu = next((line.split(":", 1)[1].strip() for line in
                Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")),
               platform.processor()) if Path("/proc/cpuinfo").exists() else platform.processor()
    print(f"machine: {cpu}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}, "
          f"Python {platform.python_version()}, {platform.machine()}")
    print(f"wall time: {time.monotonic() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
