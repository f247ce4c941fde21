"""The paper's seed scenarios with hitch rows (issue 21): end states at the paper's times,
per backend, for the runtime of a git revision (--rev, default HEAD: the committed one) or
this tree's c_runtime (--rev tree).  Builds each controller once into OUT/<vehicle>_<backend>,
swaps the runtime sources in and re-makes.  `python -m bench.seedhitch.run OUT [--rev REV]
[--rows 0|1] [--only one_trailer:ipopt,...]`; prints a table row per loop and writes
OUT/<tag>_<vehicle>_<backend>.npz (x, u, iterations, status, value) for bit comparisons."""
from __future__ import annotations

import argparse
import dataclasses
import subprocess
from pathlib import Path

import numpy as np

from bench.common.make import make

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import parse_spec
from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

ROOT = Path(__file__).resolve().parents[2]
RUNTIME = ("nhmpc_runtime.c", "nhmpc_runtime.h", "backend_riccati.c", "backend_ipopt.c",
           "nh_riccati.c", "nh_riccati.h", "nh_math.h")
HITCH = {"one_trailer": "path_constraints: {hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4]}}\n",
         "two_trailers": "path_constraints: {hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4]}, "
                         "hitch2: {expr: theta1 - theta2, bounds: [-1.4, 1.4]}}\n"}
SEED = {"one_trailer": ([0, 0.3, 0, 0], 20.0), "two_trailers": ([-0.4, 0.2, 0, 0, 0], 15.0)}


def paper_met(vehicle, xf) -> bool:
    """tests/test_closed_loop.py's bounds (the paper's figures)."""
    deg = np.pi / 180
    if vehicle == "one_trailer":
        return (abs(xf[0]) <= 0.2e-3 and abs(xf[1]) <= 0.5e-3 and abs(xf[2]) <= 2 * deg
                and abs(xf[3]) <= 0.5 * deg)
    return abs(xf[1]) <= 0.2e-3 and abs(xf[3]) <= 0.03 * deg and abs(xf[4]) <= 0.002 * deg


def build(vehicle, backend, rows, out: Path, margin: float = 0.0, midpoint: bool = False) -> Path:
    """The controller; with ``margin`` the hitch rows' margin, with ``midpoint`` also
    `mpc: {path_between_samples: midpoint}`."""
    flavour = (f"_m{margin:g}" if margin else "") + ("_midpoint" if midpoint else "")
    d = out / f"{vehicle}_{backend}_{'rows' if rows else 'free'}{flavour}"
    if not (d / "Makefile").exists():
        text = (ROOT / "examples" / f"{vehicle}.yaml").read_text(encoding="utf-8")
        if rows:
            hitch = HITCH[vehicle].replace("1.4]}", f"1.4], margin: {margin!r}}}") if margin \
                else HITCH[vehicle]
            text = text.replace(f"name: {vehicle}", f"name: {vehicle}_h") + hitch
            if midpoint:
                assert "substeps: 4}" in text
                text = text.replace("substeps: 4}", "substeps: 4, path_between_samples: midpoint}")
        spec = parse_spec(text)
        spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend=backend))
        generate(spec, derive(spec).cost, d)
    return d


def runtime(d: Path, rev: str):
    for f in RUNTIME:
        if not (d / f).exists():
            continue
        src = (ROOT / "c_runtime" / f).read_bytes() if rev == "tree" else subprocess.run(
            ["git", "show", f"{rev}:c_runtime/{f}"], cwd=ROOT, capture_output=True, check=True).stdout
        if (d / f).read_bytes() != src:
            (d / f).write_bytes(src)
    log = make(d, "-j2")
    assert "warning" not in log.lower(), log


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m bench.seedhitch.run")
    ap.add_argument("out", type=Path)
    ap.add_argument("--rev", default="HEAD")
    ap.add_argument("--rows", type=int, default=1)
    ap.add_argument("--only", default="one_trailer:riccati,one_trailer:ipopt,two_trailers:riccati,"
                                       "two_trailers:ipopt")
    ap.add_argument("--factor", type=float, default=1.0, help="duration x factor")
    ap.add_argument("--margin", type=float, default=0.0, help="the hitch rows' margin")
    ap.add_argument("--midpoint", action="store_true",
                    help="the rows also at each interval's middle (path_between_samples: midpoint)")
    a = ap.parse_args(argv)
    tag = f"{a.rev}_{'rows' if a.rows else 'free'}" + (f"_m{a.margin:g}" if a.margin else "") \
        + ("_midpoint" if a.midpoint else "")
    for item in a.only.split(","):
        vehicle, backend = item.split(":")
        d = build(vehicle, backend, a.rows, a.out, a.margin, a.midpoint)
        runtime(d, a.rev)
        x0, T = SEED[vehicle]
        with Controller(d, max_time=10.0) as c:
            res = simulate(c, x0, T * a.factor)
        xf = res["x"][-1]
        it = np.asarray(res["iterations"])
        hitch = np.max(np.abs(np.diff(np.asarray(res["x_fine"])[:, 2:], axis=1)))
        np.savez(a.out / f"{tag}_{vehicle}_{backend}.npz", x=res["x"], u=res["u"], iterations=it,
                 status=res["status"], value=res["value"])
        print(f"| {vehicle} | {backend} | {tag} | {T * a.factor:g} s | "
              f"({', '.join(f'{v:.2g}' for v in xf)}) | {'yes' if paper_met(vehicle, xf) else 'NO'} | "
              f"{it.mean():.2f} / {it.max()} | warm max {it[1:].max()} | "
              f"{np.mean(res['solve_ms']):.1f} | hitch max {hitch:.3f} |", flush=True)


if __name__ == "__main__":
    main()
