"""Run-time setpoints with path rows work like fixed ones (issue 34, third "Why" bullet).

The one trailer with `setpoint: runtime` and the hitch row theta - theta1 in [-1.4, 1.4]
failed every solve (status 4 for 30 s, u = 0) from (0.8, -0.4, 0.5, 0.3) and (0.7, 0, pi, pi),
on both backends, while the fixed setpoint solved.  The cause was not the OCP: its stage
functions are the fixed one's to the last bit at d = 0.  With d symbolic the hitch row
depends on every scaled coordinate (through sin/cos of theta1_d - theta_d), so its Jacobian
is dense, and CasADi writes a dense pattern as {nrow, ncol, 1}, not as compressed columns;
the runtime read {1, 4, 1} as colind/row and took them from whatever followed in memory
(the constraint Jacobian both backends solved with was garbage).  The runtime now reads every
pattern through nh_sp_colind / nh_sp_row (c_runtime/nhmpc_runtime.c).

Real generated controllers, real closed loops (no deadline, as the fixed-setpoint hitch
tests run: tests/test_roa.py).
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from test_path_constraints import _build
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = ('test_runtime_first_solve_is_the_fixed_one',)

ROOT = Path(__file__).resolve().parent.parent
HITCH = 1.4
BASE = (ROOT / "examples" / "one_trailer.yaml").read_text(encoding="utf-8")
ROW = "path_constraints: {hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4]%s}}\n"
STARTS = {"sideways": (0.8, -0.4, 0.5, 0.3), "reversed": (0.7, 0.0, math.pi, math.pi)}
ORIGIN = (0.0, 0.0, 0.0, 0.0)


def _spec(name: str, runtime: bool, margin: bool) -> str:
    text = BASE.replace("name: one_trailer", f"name: {name}")
    if runtime:
        text = re.sub(r"^setpoint: .*$", "setpoint: runtime", text, count=1, flags=re.M)
    return text + ROW % (", margin: 0.25" if margin else "")


_BUILT: dict = {}


def _controller(tmp_path_factory, runtime: bool, margin: bool, backend: str = "riccati") -> Path:
    key = (runtime, margin, backend)
    if key not in _BUILT:
        name = f"ot_{'rt' if runtime else 'fx'}{'_m' if margin else ''}_{backend[0]}"
        _BUILT[key] = _build(_spec(name, runtime, margin), backend, tmp_path_factory.mktemp(name))
    return _BUILT[key]


def _loop(outdir: Path, x0, duration: float, runtime: bool) -> dict:
    with Controller(outdir, max_time=10.0) as c:
        if runtime:
            c.set_setpoint(ORIGIN)
        res = simulate(c, x0, duration)
        res["failures"] = int(np.sum(res["status"] == [k for k, v in c.status_names.items()
                                                         if v == "solver_failure"][0]))
    return res


def _hitch_at_samples(res) -> float:
    return float(np.max(np.abs(res["x"][:, 2] - res["x"][:, 3])))


def test_runtime_first_solve_is_the_fixed_one(tmp_path_factory):
    """From both starts the run-time controller's cold first solve at d = 0 is the fixed
    one's: the same status, input and plan (it was solver_failure with u = 0)."""
    fixed = _controller(tmp_path_factory, runtime=False, margin=False)
    rt = _controller(tmp_path_factory, runtime=True, margin=False)
    for x0 in STARTS.values():
        with Controller(fixed, max_time=10.0) as cf, Controller(rt, max_time=10.0) as cr:
            cr.set_setpoint(ORIGIN)
            uf, sf = cf.solve(x0)
            ur, sr = cr.solve(x0)
        assert sr.status_name in ("ok", "acceptable"), (x0, sr)
        assert sr.status == sf.status and sr.iterations == sf.iterations, (x0, sf, sr)
        assert np.max(np.abs(ur)) > 0.1, ur                    # it moves (was u = 0)
        np.testing.assert_allclose(ur, uf, rtol=0, atol=1e-9)
        np.testing.assert_allclose(sr.plan_x, sf.plan_x, rtol=0, atol=1e-9)


@pytest.mark.parametrize("start", list(STARTS))
def test_runtime_hitch_row_with_margin_parks(tmp_path_factory, start):
    """margin 0.25: the run-time trailer parks to 1e-3 from both starts, no solve fails and
    the hitch angle keeps its bounds at every sample, as with the fixed setpoint."""
    res = _loop(_controller(tmp_path_factory, runtime=True, margin=True), STARTS[start], 60.0,
                True)
    assert np.max(np.abs(res["x"][-1])) <= 1e-3, res["x"][-1]
    assert res["failures"] == 0
    assert _hitch_at_samples(res) <= HITCH + 1e-4, _hitch_at_samples(res)


@pytest.mark.parametrize("start", list(STARTS))
def test_runtime_hitch_row_closed_loop_is_the_fixed_one(tmp_path_factory, start):
    """Without a margin: the run-time closed loop at d = 0 is the fixed one, sample for sample
    (from the reversed start both park to 1e-3; from the sideways start neither does within
    30 s: both stand at the hitch limit, a property of the OCP, not of the run-time chart)."""
    duration = 60.0 if start == "reversed" else 30.0
    fx = _loop(_controller(tmp_path_factory, runtime=False, margin=False), STARTS[start],
               duration, False)
    rt = _loop(_controller(tmp_path_factory, runtime=True, margin=False), STARTS[start],
               duration, True)
    assert rt["failures"] == 0
    np.testing.assert_allclose(rt["x"], fx["x"], rtol=0, atol=1e-6)
    assert _hitch_at_samples(rt) <= HITCH + 1e-4
    if start == "reversed":
        assert np.max(np.abs(rt["x"][-1])) <= 1e-3, rt["x"][-1]


def test_runtime_hitch_row_parks_on_ipopt(tmp_path_factory):
    """The ipopt backend read the same patterns (every solve hit max_iter or failed): with
    the margin it parks from the reversed start, hitch within its bounds at every sample.
    (From the sideways start the ipopt closed loop stands at the hitch limit with the fixed
    setpoint as well, in the same place: measured, not asserted here.)"""
    res = _loop(_controller(tmp_path_factory, runtime=True, margin=True, backend="ipopt"),
                STARTS["reversed"], 60.0, True)
    assert np.max(np.abs(res["x"][-1])) <= 1e-3, res["x"][-1]
    assert res["failures"] == 0
    assert _hitch_at_samples(res) <= HITCH + 1e-4
