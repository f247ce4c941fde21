"""Where the tuner's time goes, and whether it keeps --tune-budget (issue 24, item 2):
``python -m bench.tuner.budget SPEC OUTDIR [BUDGET]`` runs nhmpc-gen's generate_outdir with an
empty tuner cache and prints, as they end, the trial build, the engine's start, every engine
map (trials or validation loops) and the search, with the time since the start; the last
line is the whole generate.  Numbers in bench/tuner/README.md."""
from __future__ import annotations

import functools
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

T0 = time.monotonic()


def _timed(owner, name, describe=None):
    f = getattr(owner, name)

    @functools.wraps(f)
    def wrapper(*args, **kwargs):
        t = time.monotonic()
        out = f(*args, **kwargs)
        extra = describe(args, kwargs) if describe else ""
        print(f"[{time.monotonic() - T0:7.1f} s] {name}: {time.monotonic() - t:.1f} s{extra}", flush=True)
        return out
    setattr(owner, name, wrapper)


def main() -> int:
    os.environ["NHMPC_CACHE_DIR"] = tempfile.mkdtemp(prefix="nhmpc-tune-bench-")
    from nhmpc_codegen import cli
    from nhmpc_codegen.study import engine, tuning
    _timed(tuning, "_build_trial_controller")   # the engine starts meanwhile (__init__)
    _timed(tuning, "search")
    _timed(tuning, "tune_weights")
    _timed(engine.Engine, "map", lambda a, k: f" ({len(a[2])} loops of {k.get('duration'):g} s)")
    _timed(engine.Engine, "__init__")
    _timed(engine.Engine, "close")
    spec, out = Path(sys.argv[1]), Path(sys.argv[2])
    budget = float(sys.argv[3]) if len(sys.argv) > 3 else 120.0
    cli.generate_outdir(spec, out, tune_budget=budget,
                        log=lambda m: print(f"[{time.monotonic() - T0:7.1f} s] {m}", flush=True))
    print(f"[{time.monotonic() - T0:7.1f} s] generate done", flush=True)
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    print(f"CPU: this process {me.ru_utime + me.ru_stime:.1f} s, its ended children (make, gcc, "
          f"the engine's workers) {kids.ru_utime + kids.ru_stime:.1f} s; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    return 0


if __name__ == "__main__":      # the engine's worker processes import this module again
    raise SystemExit(main())
