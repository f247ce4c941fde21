"""The steps of bench/roa/run.py's closed loops where the runtime's remedies take effect (issue 21,
"the iterations and solve times of the steps that the new remedy takes").

    .venv/bin/python -m bench.roa.steps VEHICLE [--between] [--only k,k,..] [--max-time 0.25]
        [--out out/roa] [--over 30]

Re-runs starts of bench.roa.run's draw (seed 2121; the controller bench.roa.run built in
OUT/<vehicle>/controller[-between]) exactly as `nhmpc-study` runs them (sim.simulate, 60 s) and
lists per run the steps whose solve took more than OVER iterations (the warm solves of the
seed loops stay within 30; a step over it ran a cold solve: the first one, a stand-still
retry, a cold re-solve after a failed warm solve or the relaxed re-solve) and the steps
after which the stand-still escape's weights are in effect (<name>_get_weights differs from
the weights before the solve: the retry found nothing better there).  The runtime does not
report which remedy ran, so "over OVER iterations" is the proxy; the escape is exact.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from bench.roa.run import HITCH, ROOT, SEED, VEHICLES, build, draw


class Traced:
    """The controller, with the weights recorded after every solve (escape detection)."""

    def __init__(self, c):
        self._c, self.log = c, []

    def __getattr__(self, name):
        return getattr(self._c, name)

    def solve(self, x):
        u, st = self._c.solve(x)
        q, r = self._c.weights
        self.log.append(np.concatenate([q, r]))
        return u, st


def trace(outdir: Path, x0, max_time: float, over: int) -> dict:
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    from nhmpc_codegen.study.studies import path_violation
    with Controller(outdir, max_time=max_time) as c:
        w0 = np.concatenate(c.weights)
        t = Traced(c)
        res = simulate(t, x0, 60.0)
        setpoint = c.setpoint.copy()
        pcs = c.meta.get("path_constraints", ())
        at_samples = path_violation(pcs, c.states, res["x"])
        fine = path_violation(pcs, c.states, res["x_fine"])
    esc = [not np.array_equal(w, w0) for w in t.log]
    starts = [k for k in range(len(esc)) if esc[k] and (k == 0 or not esc[k - 1])]
    it, ms, status = res["iterations"], res["solve_ms"], res["status"]
    big = [k for k in range(len(it)) if it[k] > over]
    return {"converged": bool(np.max(np.abs(res["x"][-1] - setpoint)) <= 1e-3),
            "big": [(k, int(it[k]), round(float(ms[k]), 1), int(status[k])) for k in big],
            "escape_starts": starts, "escape_steps": int(sum(esc)),
            "viol_samples": at_samples, "viol_fine": fine,
            "max_it": int(np.max(it)), "max_ms": float(np.max(ms)),
            "timeouts": int(np.sum(status == 3))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.roa.steps")
    p.add_argument("vehicle", choices=list(VEHICLES))
    p.add_argument("--between", action="store_true", help="the controller built by bench.roa.run --between")
    p.add_argument("--only", default=None, help="sample indices of the draw (default: all 40)")
    p.add_argument("--samples", type=int, default=40)
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--max-time", type=float, default=0.25, help="per-solve deadline (shipped: 0.25)")
    p.add_argument("--over", type=int, default=30, help="list the steps over this many iterations")
    p.add_argument("--out", type=Path, default=ROOT / "out" / "roa")
    a = p.parse_args(argv)
    from nhmpc_codegen.run.controller import read_metadata
    out = build(a.vehicle, a.out, a.between, HITCH)
    states = list(read_metadata(out)["states"])
    starts = draw(states, VEHICLES[a.vehicle][2], a.samples, a.seed)
    idx = range(a.samples) if a.only is None else [int(k) for k in a.only.split(",")]
    allbig = []
    for k in idx:
        r = trace(out, starts[k], a.max_time, a.over)
        allbig += r["big"]
        print(f"sample {k}: converged {int(r['converged'])}, hitch - limit at the samples "
              f"{r['viol_samples']:.3g}, on the fine path {r['viol_fine']:.3g}, max it {r['max_it']}, max ms "
              f"{r['max_ms']:.1f}, timeouts {r['timeouts']}, escapes from steps "
              f"{r['escape_starts']} ({r['escape_steps']} steps); steps over {a.over} it "
              f"(step, it, ms, status): {r['big']}", flush=True)
    if allbig:
        print(f"all: {len(allbig)} steps over {a.over} iterations, max it "
              f"{max(b[1] for b in allbig)}, max ms {max(b[2] for b in allbig)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
