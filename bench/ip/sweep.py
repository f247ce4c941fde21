"""Riccati interior point: iterations per step from many nearby starts (issues 21 and 22).

    .venv/bin/python -m bench.ip.sweep --builddir /tmp/ips [--only two_trailers,kinematic_car]
                                       [--ulps 16] [--cflags "-DNHR_KPLUS=2.0"] [--label NAME]

The closed loops of the host demo (`<name>_demo`, the firmware's reference: the same plant,
the same `<name>_prepare`, the same bits as the board since nh_math.h), run with
--max-time 10 (no deadline cuts a solve) from

* the seed state with y moved by 0 .. ULPS-1 ulp (np.nextafter towards +1), 15 s and 30 s:
  one trajectory is one draw of a loop that is chaotic in the last bits (bench/nh_math/README.md),
  so the worst step is measured over many of them;
* the 10 seeded starts of tests/test_closed_loop.py::test_riccati_warm_steps_from_many_starts
  (rng 11, uniform in [-0.4, 0.4]^n, 20 s; their worst steps include the stand-still
  retry's cold solves).

Prints per vehicle and start set: the worst step's iterations (max, median and sum over the
starts), steps above 26 (the ~75 M instructions of issue 22 at ~2.8 M per iteration) and
above 30 iterations (issue 21), total iterations, non-ok steps.  Iteration counts are
deterministic.  Variants of the solver: compile-time knobs through --cflags (one builddir
per variant: the outdir is generated once, later runs copy the working tree's c_runtime/ in
and re-make the demo).
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import shutil
import subprocess
from pathlib import Path

import numpy as np

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
SEEDS = {"two_trailers": [-0.4, 0.2, 0, 0, 0], "kinematic_car": [0, 0.2, 0, 0],
         "one_trailer": [0, 0.3, 0, 0]}


def build(name: str, builddir: Path, cflags: str) -> Path:
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    from nhmpc_codegen.emit.codegen import RUNTIME_FILES, generate
    out = builddir / name
    if not (out / "Makefile").exists():
        spec = load_spec(ROOT / "examples" / f"{name}.yaml")
        # max_time 10 s in the spec too, as bench/warm_steps/warm_switch.py (with the shipped 0.25 s and
        # the demo's --max-time 10 the 10 seeded two-trailer starts differ: 15 instead of 16
        # steps > 30, the ulp starts are the same; not traced)
        spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0,
                                                                    backend="riccati"))
        generate(spec, derive(spec).cost, out)
    for f in (ROOT / "c_runtime").iterdir():     # the working tree's runtime
        if (out / f.name).exists() or f.name in RUNTIME_FILES:
            shutil.copy2(f, out / f.name)
    make(out, "-s", "-B", f"CFLAGS=-O2 -Wall -Wextra -std=c99 {cflags}", f"{name}_demo")
    return out / f"{name}_demo"


def run(demo: Path, x0, steps: int):
    r = subprocess.run([str(demo), "--max-time", "10", ",".join(repr(float(v)) for v in x0),
                        str(steps)], capture_output=True, text=True, check=True)
    rows = list(csv.reader(io.StringIO(r.stdout)))
    head = rows[0]
    it = np.array([int(z[head.index("iterations")]) for z in rows[1:]])
    st = np.array([int(z[head.index("status")]) for z in rows[1:]])
    return it, st


def ulp_starts(name: str, n: int) -> list:
    out = []
    for k in range(n):
        x = [float(v) for v in SEEDS[name]]
        y = x[1]
        for _ in range(k):
            y = float(np.nextafter(y, 1.0))
        x[1] = y
        out.append(x)
    return out


def summary(label: str, demo: Path, starts, steps: int) -> str:
    worst, total, n26, n30, nonok, nsteps = [], 0, 0, 0, 0, 0
    for x in starts:
        it, st = run(demo, x, steps)
        worst.append(int(it.max()))
        total += int(it.sum())
        n26 += int(np.sum(it > 26))
        n30 += int(np.sum(it > 30))
        nonok += int(np.sum(st > 1))
        nsteps += it.size
    return (f"{label}: worst max {max(worst)} median {int(np.median(worst))} sum {sum(worst)}"
            f"  steps >26 {n26} >30 {n30} of {nsteps}  total iterations {total}"
            f"  non-ok {nonok}  worst per start {worst}")


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.ip.sweep")
    ap.add_argument("--builddir", type=Path, required=True)
    ap.add_argument("--only", default="two_trailers,kinematic_car")
    ap.add_argument("--ulps", type=int, default=16)
    ap.add_argument("--cflags", default="", help="extra CFLAGS (-D knobs); use its own builddir")
    ap.add_argument("--label", default="")
    a = ap.parse_args()
    a.builddir.mkdir(parents=True, exist_ok=True)
    for name in a.only.split(","):
        demo = build(name, a.builddir, a.cflags)
        for steps in (60, 120):
            print(a.label, name, f"{steps // 4} s, y + 0..{a.ulps - 1} ulp,",
                  summary("", demo, ulp_starts(name, a.ulps), steps), flush=True)
        rng = np.random.default_rng(11)
        starts = [list(rng.uniform(-0.4, 0.4, len(SEEDS[name]))) for _ in range(10)]
        print(a.label, name, "20 s, 10 seeded starts,", summary("", demo, starts, 80), flush=True)


if __name__ == "__main__":
    main()
