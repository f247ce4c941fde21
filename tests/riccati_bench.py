"""Measurements for bench/backends/README.md, section "Riccati interior point" (not a test):

    .venv/bin/python tests/riccati_bench.py [OUTDIR]

For car, one trailer and two trailers: the Riccati driver (tests/c/riccati_car.c, default
options = the runtime's: tol from the spec, acceptable exit 1e-5 x 5) solves cold at x0 and
then N warm steps on the model's own trajectory (x <- F(x, u0), shifted plan); the
Ipopt-backed controller (Controller(...).solve, its own shifted warm start) solves the
same state sequence.  Then the Riccati factor + solve alone, repeated.
"""
from __future__ import annotations

import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import test_riccati as T  # noqa: E402

CASES = [("kinematic_car", (0.0, 0.2, 0.0, 0.0)), ("one_trailer", (0.0, 0.3, 0.0, 0.0)),
         ("two_trailers", (-0.4, 0.2, 0.0, 0.0, 0.0))]
N_WARM, REPS = 20, 3


def main(root: Path):
    rows = []
    for name, x0 in CASES:
        out = root / name
        out.mkdir(parents=True, exist_ok=True)
        exe = T._build_vehicle(name, out, with_ipopt=True)
        runs = [T.parse_solves(T.run_driver(exe, "loop", "1e-10", N_WARM, *x0, timeout=300))
                for _ in range(REPS)]
        ric = runs[0]
        for i, r in enumerate(ric):   # deterministic: same iterates, median time
            assert all(rr[i]["iterations"] == r["iterations"] for rr in runs)
            r["ms"] = statistics.median(rr[i]["ms"] for rr in runs)
        ref = T.ipopt_solve(out, [r["x"] for r in ric], sequence=True)
        fs = [float(T.run_driver(exe, "bench", "1e-10", 2000, *x0).split()[-1]) for _ in range(REPS)]
        du = [float(np.max(np.abs(r["u0"] - ui))) for r, (ui, st) in zip(ric, ref)]
        rows.append(dict(name=name, ric=ric, ref=ref, fs=statistics.median(fs), du=du))
    return rows


def report(rows):
    print("| vehicle | solve | Riccati iters | Riccati ms | ms/iter | Ipopt iters | Ipopt ms | ms/iter "
          "| speed-up/solve | speed-up/iter |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ric, ref = r["ric"], r["ref"]
        c, (_, cs) = ric[0], ref[0]
        warm = ric[1:]
        wref = [st for _, st in ref[1:]]
        def line(label, it, ms, iti, msi):
            print(f"| {r['name']} | {label} | {it} | {ms:.2f} | {ms / max(it, 1):.3f} | {iti} | {msi:.1f} | "
                  f"{msi / max(iti, 1):.3f} | {msi / ms:.0f}x | {(msi / max(iti, 1)) / (ms / max(it, 1)):.0f}x |")
        line("cold", c["iterations"], c["ms"], cs.iterations, cs.solve_ms)
        med = lambda v: statistics.median(v)  # noqa: E731
        line(f"warm median of {len(warm)}", med([w["iterations"] for w in warm]),
             med([w["ms"] for w in warm]), med([s.iterations for s in wref]),
             med([s.solve_ms for s in wref]))
        line("warm max", max(w["iterations"] for w in warm), max(w["ms"] for w in warm),
             max(s.iterations for s in wref), max(s.solve_ms for s in wref))
    print()
    for r in rows:
        st = [x["status"] for x in r["ric"]]
        sti = [s.status for _, s in r["ref"]]
        print(f"- {r['name']}: Riccati factor+solve alone {r['fs']:.1f} us; statuses Riccati {st}, "
              f"Ipopt {sti}; max |u0 - u0_ipopt| over the {len(st)} solves {max(r['du']):.1e} "
              f"(median {statistics.median(r['du']):.1e})")


if __name__ == "__main__":
    report(main(Path(sys.argv[1] if len(sys.argv) > 1 else "/tmp/riccati_bench")))
