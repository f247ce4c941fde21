"""Warm steps at manoeuvre switches (issue 10) and the riccati 25 ms cap (issue 11).

    .venv/bin/python -m bench.warm_steps.warm_switch --builddir /tmp/ws [--only car,two] [--backends riccati]
                                          [--json out.json] [--label NAME]

Builds every example for the requested backends into BUILDDIR (generate once; later runs
only copy c_runtime/ into the build and re-make, so the runtime of the working tree is
measured), runs the seed closed loops for twice the paper's time (car 30 s, one trailer
40 s, two trailers 30 s; unicycle 15 s) with max_time = 10 s, and prints per run: steps
after the first with > 30 iterations, their max, the first solve's iterations, total
iterations, non-ok steps, final deviation, and the solve times (sum, first, max warm).
Iteration counts are deterministic; times follow the machine's load.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = {
    "car": ("kinematic_car", (0, 0.2, 0, 0), 30.0),
    "one": ("one_trailer", (0, 0.3, 0, 0), 40.0),
    "two": ("two_trailers", (-0.4, 0.2, 0, 0, 0), 30.0),
    "uni": ("unicycle", (0, 0, 0), 15.0),
}


def build(name: str, backend: str, builddir: Path, cflags: str = "") -> Path:
    from nhmpc_codegen.emit.codegen import RUNTIME_FILES, generate
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    out = builddir / f"{name}_{backend}"
    if not (out / "Makefile").exists():
        spec = load_spec(ROOT / "examples" / f"{name}.yaml")
        spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0,
                                                                    backend=backend))
        generate(spec, derive(spec).cost, out)
    for f in (ROOT / "c_runtime").iterdir():     # the working tree's runtime
        if (out / f.name).exists() or f.name in RUNTIME_FILES:
            shutil.copy2(f, out / f.name)
    make(out, "-s", *([f"CFLAGS=-O2 -Wall -Wextra -std=c99 {cflags}"] if cflags else []))
    return out


def run(out: Path, x0, duration: float) -> dict:
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    with Controller(out, max_time=10.0) as c:
        res = simulate(c, x0, duration)
        sp = np.asarray(c.setpoint)
    it, ms, st = res["iterations"], res["solve_ms"], res["status"]
    big = [(k, int(it[k])) for k in range(1, len(it)) if it[k] > 30]
    return {
        "n30": len(big), "max_warm_it": int(it[1:].max()), "first_it": int(it[0]),
        "total_it": int(it.sum()), "nonok": int(np.sum(st > 1)), "big": big,
        "final_dev": [float(v) for v in res["x"][-1] - sp],
        "sum_ms": float(ms.sum()), "first_ms": float(ms[0]), "max_warm_ms": float(ms[1:].max()),
        "over25": [(k, round(float(ms[k]), 1), int(it[k])) for k in range(len(ms)) if ms[k] > 25],
        "iterations": [int(v) for v in it],
    }


def main() -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.warm_steps.warm_switch")
    ap.add_argument("--builddir", type=Path, required=True)
    ap.add_argument("--only", default="car,one,two,uni")
    ap.add_argument("--backends", default="ipopt,riccati")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--label", default="")
    ap.add_argument("--cflags", default="", help="extra CFLAGS (e.g. -D knobs); use its own builddir")
    a = ap.parse_args()
    a.builddir.mkdir(parents=True, exist_ok=True)
    results = {}
    for key in a.only.split(","):
        name, x0, dur = SCENARIOS[key]
        for backend in a.backends.split(","):
            r = run(build(name, backend, a.builddir, a.cflags), x0, dur)
            results[f"{key}/{backend}"] = r
            dev = " ".join(f"{v:.1e}" for v in r["final_dev"])
            print(f"{a.label} {key:3s} {backend:7s} >30: {r['n30']:2d} max {r['max_warm_it']:3d} "
                  f"first {r['first_it']:3d} total {r['total_it']:5d} nonok {r['nonok']} "
                  f"ms sum {r['sum_ms']:7.1f} first {r['first_ms']:6.1f} maxw {r['max_warm_ms']:6.1f} "
                  f"dev {dev}", flush=True)
            print(f"      big {r['big']}  over25 {r['over25']}", flush=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
