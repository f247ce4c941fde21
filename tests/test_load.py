"""Closed loops with the shipped deadline (the spec's max_time, 0.25 s) while two
CPU-burning processes compete for this machine's cores.  The test starts and stops them
itself (bounded in time).  With the anytime rule and the first-solve budget, work done
before a deadline is kept, so the seed scenarios still reach the paper's end states."""
from __future__ import annotations

import contextlib
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

from test_closed_loop import backend, built  # noqa: F401

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = ()

pytestmark = pytest.mark.serial   # the deadline under this load only: run alone (Makefile)

DEG = math.pi / 180
SHIPPED_MAX_TIME = 0.25  # examples/*.yaml solver.max_time (the tests build with 10 s)
BURN_LIMIT_S = 600      # the burners stop themselves after this, whatever happens


@contextlib.contextmanager
def cpu_burners(n=2):
    code = f"import time\nt = time.time()\nwhile time.time() - t < {BURN_LIMIT_S}: pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]
    try:
        time.sleep(0.2)
        yield procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=10)


def loaded_run(outdir, x0, duration):
    with Controller(outdir, max_time=SHIPPED_MAX_TIME) as c:   # the examples' deadline
        with cpu_burners():
            c.prepare(x0, budget=10.0)        # what an embedded loop does before it starts
            res = simulate(c, x0, duration)
    return res


@pytest.mark.parametrize("name, x0, T, checks", [
    ("one_trailer", [0, 0.3, 0, 0], 25.0, [(0, 0.2e-3), (1, 0.5e-3), (2, 2 * DEG), (3, 0.5 * DEG)]),
    ("two_trailers", [-0.4, 0.2, 0, 0, 0], 20.0, [(1, 0.2e-3), (3, 0.03 * DEG), (4, 0.002 * DEG)]),
    ("kinematic_car", [0, 0.2, 0, 0], 15.0, [(1, 1e-6), (2, 0.01 * DEG)]),
])
def test_closed_loop_under_cpu_load(built, name, x0, T, checks):
    res = loaded_run(built(name), x0, T)
    xf = res["x"][-1]
    status = np.asarray(res["status"])
    print(f"\n{name}: {np.sum(status == 3)} of {len(status)} steps hit the deadline, "
          f"median solve {np.median(res['solve_ms']):.1f} ms, final {xf}")
    for i, tol in checks:
        assert abs(xf[i]) <= tol, (i, xf)
