"""Issue 36's acceptance with the imperfections in the loop (the parts bench/lag/run.py does not
measure):

    .venv/bin/python -m bench.lag.acceptance [--part noise|yard|tuner|all] [--out DIR]

noise  (a, b) the lag-aware car, one trailer and two trailers (the shipped specs with
       ``actuators: {v: {lag: tau}, omega: {lag: tau}}``, q_w = r, and a ``tolerance:`` box:
       bench/tolerance's box of the vehicle's states and W_TOL on each velocity w_<input>)
       for tau = 0.1 and 0.25 s, from the paper's starts at rest, Gaussian measurement noise
       sigma = 1e-4 on every state (x and w, numpy default_rng(SEED)) and the spec's
       ``noise:`` of the same sigma (the EKF covering the velocities; ``--raw``: without
       it, the controller sees the noisy measurement itself), on three plants: the
       model's lags, and 0.5 tau and 1.5 tau (50 % off, --plant-lag).  Per run, over the last
       third: max_i,k |x_i - d_i| / tol_i of the true vehicle state (the box of x; the
       velocities' ratio apart), the path of P, when at rest.
yard   (c) the acceleration-input car (|a| <= 1 m/s^2 on v, |v| <= 1 m/s, omega direct):
       from the paper's start, and from bench/roa's 40 yard starts (its draw, seed 2121:
       1-2 m from the setpoint, any heading, phi = 0, at rest), 60 s; parked = every state
       (x and w_v) within 1e-3 of the setpoint at the end.
tuner  (d) a vehicle nobody tuned (tests/fixtures/untuned/heading_first_drive.yaml) with a
       lag of 0.1 s on both inputs and its weights omitted: nhmpc-gen tunes them (budget
       TUNE_BUDGET s, no cache), then the closed loops from its validation starts and from
       (x, y, theta) = (0.3, 0.3, 1.0) at rest, 40 s.

Every solve has a 10 s deadline (no solve is cut by the machine's load), riccati backend.
Prints Markdown tables, the date and the machine.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
SIGMA, SEED, W_TOL = 1e-4, 1, 0.01
# the boxes of bench/tolerance/README.md (tolerance of the vehicle's states), starts, run time
NOISE_RUNS = (("kinematic_car", (0.0, 0.2, 0.0, 0.0),
               {"x": 0.01, "y": 0.002, "theta": 0.01, "phi": 0.02}, 45.0),
              ("one_trailer", (0.0, 0.3, 0.0, 0.0),
               {"x": 0.01, "y": 0.002, "theta": 0.01, "theta1": 0.01}, 60.0),
              ("two_trailers", (-0.4, 0.2, 0.0, 0.0, 0.0),
               {"x": 0.02, "y": 0.005, "theta": 0.02, "theta1": 0.02, "theta2": 0.02}, 60.0))
TAUS = (0.1, 0.25)
PLANT_FACTORS = (1.0, 0.5, 1.5)
MAX_TIME = 10.0
YARD_SAMPLES, YARD_SEED, YARD_TIME, PARK_TOL = 40, 2121, 60.0, 1e-3
ACCEL_PAPER_START = (0.0, 0.2, 0.0, 0.0, 0.0)
UNTUNED = ROOT / "tests" / "fixtures" / "untuned" / "heading_first_drive.yaml"
TUNE_BUDGET = 600.0
TUNED_START = (1.0, 0.3, 0.3, 0.0, 0.0)     # theta, x, y, w_v, w_omega (at rest)


def _gen(spec: dict, root: Path) -> Path:
    path = root / f"{spec['name']}.yaml"
    path.write_text(yaml.safe_dump(spec), encoding="utf-8")
    out = root / spec["name"]
    subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(path), "-o", str(out)],
                   check=True, capture_output=True)
    make(out, "-j2", "CFLAGS=-O2 -Wall -Wextra -std=c99 -Werror")
    return out


def lag_spec(name: str, tau: float, box: dict | None, estimate: bool = True) -> dict:
    """The shipped spec of ``name``, a lag tau on every input, the velocities weighted like
    the inputs (q_w = r), and the tolerance ``box`` plus W_TOL on each velocity; with
    ``estimate`` also ``noise:`` SIGMA on every state and velocity (the EKF)."""
    data = yaml.safe_load((ROOT / "examples" / f"{name}.yaml").read_text(encoding="utf-8"))
    data["name"] = f"{name}_lag{int(round(tau * 100)):02d}" + ("_tol" if box else "")
    data["actuators"] = {u: {"lag": tau} for u in data["inputs"]}
    data["cost"]["state_weights"] = list(data["cost"]["state_weights"]) + \
        list(data["cost"]["input_weights"])
    if box:
        data["tolerance"] = dict(box, **{f"w_{u}": W_TOL for u in data["inputs"]})
        if estimate:    # the state estimator of `noise:`, on every state and velocity
            data["noise"] = {k: SIGMA for k in data["tolerance"]}
            data["name"] += "_ekf"
    return data


def accel_spec() -> dict:
    """The paper's car whose v is commanded by acceleration (|a| <= 1 m/s^2, |v| <= 1 m/s)."""
    data = yaml.safe_load((ROOT / "examples" / "kinematic_car_lag.yaml").read_text())
    data.update(name="car_accel", actuators={"v": {"acceleration": [-1, 1]}})
    data["cost"]["state_weights"] = [1e-6, 1, 1, 1, 1e-9]
    return data


def noise_run(outdir: Path, x0, duration: float, factor: float) -> dict:
    """The loop from x0 at rest with SIGMA noise on every state, the plant's lags ``factor``
    times the model's; the measures of the module docstring."""
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import path_length, plant_lag_for, rest_report, simulate
    with Controller(outdir, max_time=MAX_TIME) as c:
        taus = {a: float(v["lag"]) for a, v in
                yaml.safe_load((outdir / "spec.yaml").read_text())["actuators"].items()}
        lag = None if factor == 1.0 else plant_lag_for(
            c, ",".join(f"{u}={factor * taus[u]:g}" for u in c.inputs), outdir, None)
        n = len(x0)
        res = simulate(c, list(x0) + [0.0] * c.nu, duration, noise=SIGMA, seed=SEED,
                       plant_lag=lag)
        rep = rest_report(res, c)
        k3 = int(np.ceil(2 * (len(res["t"]) - 1) / 3))
        tol = c.tolerance
        dev = np.abs(res["x"][k3:] - c.setpoint) / np.where(tol > 0, tol, np.inf)
        return dict(x_ratio=float(dev[:, :n].max()), w_ratio=float(dev[:, n:].max()),
                    path=rep["path_last_third"], rest_from=rep["rest_from"],
                    restarts=rep["restarts"], non_ok=int(np.sum(res["status"] > 1)),
                    final=float(np.abs(res["x"][-1, :n] - c.setpoint[:n]).max()))


def yard_starts(n_states: int) -> np.ndarray:
    """bench/roa's draw (seed YARD_SEED) for the car's states, at rest (w_v = 0)."""
    from bench.roa.run import draw
    return draw(["x", "y", "theta", "phi", "w_v"][:n_states], (), YARD_SAMPLES, YARD_SEED)


def park_run(outdir: Path, x0, duration: float) -> dict:
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    with Controller(outdir, max_time=MAX_TIME) as c:
        res = simulate(c, x0, duration)
        x = res["x"] - c.setpoint
        return dict(final=float(np.abs(x[-1]).max()), non_ok=int(np.sum(res["status"] > 1)),
                    x=x, u=res["u"], t=res["t"])


def part_noise(root: Path, estimate: bool = True) -> list:
    rows = []
    for name, x0, box, T in NOISE_RUNS:
        for tau in TAUS:
            out = _gen(lag_spec(name, tau, box, estimate), root)
            for f in PLANT_FACTORS:
                r = noise_run(out, x0, T, f)
                rows.append((name, tau, f, r))
                print(f"# {name} tau {tau:g} plant x{f:g}: {r}", flush=True)
    print("\n| vehicle | model τ | plant τ | max \\|x − d\\|/tol (x, last third) | "
          "max \\|w\\|/tol_w | path last third | at rest from | restarts | non-ok |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, tau, f, r in rows:
        rest = "never" if r["rest_from"] is None else f"{r['rest_from']:g} s"
        print(f"| {name} | {tau:g} s | {f * tau:g} s | {r['x_ratio']:.3g} | {r['w_ratio']:.3g} "
              f"| {r['path']:.2g} m | {rest} | {r['restarts']} | {r['non_ok']} |")
    return rows


def part_yard(root: Path) -> dict:
    out = _gen(accel_spec(), root)
    paper = park_run(out, ACCEL_PAPER_START, 30.0)
    DEG = math.pi / 180
    at15 = paper["x"][int(round(15.0 / 0.25))]
    starts = yard_starts(5)
    finals, bad = [], []
    for k, x0 in enumerate(starts):
        r = park_run(out, x0, YARD_TIME)
        finals.append(r["final"])
        if not r["final"] <= PARK_TOL:
            bad.append((k, tuple(np.round(x0, 3)), r["final"]))
        print(f"# yard {k}: start {np.round(x0, 3)}, final max |x - d| {r['final']:.2g}, "
              f"non-ok {r['non_ok']}", flush=True)
    parked = sum(f <= PARK_TOL for f in finals)
    print(f"\npaper start (0, 0.2, 0, 0) at rest: at 30 s |y| = {abs(paper['x'][-1][1]):.2g} m, "
          f"|theta| = {abs(paper['x'][-1][2]) / DEG:.2g} deg (paper's end state: 1e-6 m, "
          f"0.01 deg); at 15 s |y| = {abs(at15[1]):.2g}, |theta| = {abs(at15[2]) / DEG:.2g} deg; "
          f"max |v| {np.abs(paper['x'][:, 4]).max():.3g}, max |a| {np.abs(paper['u'][:, 0]).max():.3g}")
    print(f"yard: {parked} of {len(starts)} park (max |x - d| <= {PARK_TOL:g} at {YARD_TIME:g} s); "
          f"worst final {max(finals):.2g}, median {float(np.median(finals)):.2g}; failing: {bad}")
    return dict(paper=paper, parked=parked, finals=finals, bad=bad)


def part_tuner(root: Path) -> dict:
    data = yaml.safe_load(UNTUNED.read_text())
    data.update(name="hfd_lag", actuators={"v": {"lag": 0.1}, "omega": {"lag": 0.1}})
    path = root / "hfd_lag.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = root / "hfd_lag"
    env = dict(os.environ, NHMPC_CACHE_DIR=str(root / "tune-cache"))
    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(path), "-o", str(out),
                        "--tune-budget", repr(TUNE_BUDGET), "--retune"],
                       check=True, capture_output=True, text=True, env=env)
    secs = time.time() - t0
    make(out, "-j2", "CFLAGS=-O2 -Wall -Wextra -std=c99 -Werror")
    import json
    tuning = json.loads((out / "design.json").read_text())["tuning"]
    own = park_run(out, TUNED_START, 40.0)
    print(r.stderr.strip())
    print(f"tuned in {secs:.0f} s: q = {np.round(tuning['state_weights'], 6).tolist()}, "
          f"r = {np.round(tuning['input_weights'], 9).tolist()}, validated {tuning['validated']}, "
          f"{tuning['evaluations']} candidates, worst contraction {tuning['worst_contraction']:.3f}")
    for v in tuning["validation"]:
        print(f"  validation from {v['start']}: final max |x - d| {v['final_deviation']:.2g}")
    print(f"from (theta, x, y) = {TUNED_START[:3]} at rest: final max |x - d| {own['final']:.2g} "
          f"at 40 s, non-ok {own['non_ok']}")
    return dict(tuning=tuning, own=own)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", default="all", choices=("noise", "yard", "tuner", "all"))
    ap.add_argument("--out", default=None, help="keep the generated controllers here")
    ap.add_argument("--raw", action="store_true", help="noise part without the EKF (no noise:)")
    a = ap.parse_args(argv)
    t0 = time.time()
    with tempfile.TemporaryDirectory(prefix="nhmpc-lag-") as tmp:
        root = Path(a.out) if a.out else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        for part, fn in (("noise", lambda r: part_noise(r, not a.raw)), ("yard", part_yard),
                         ("tuner", part_tuner)):
            if a.part in (part, "all"):
                fn(root)
    print(f"\nrun of {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"{platform.processor() or platform.machine()}, load {os.getloadavg()[0]:.1f}, "
          f"Python {platform.python_version()}; {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
