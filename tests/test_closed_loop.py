"""Closed-loop acceptance of the generated controllers (through cffi on lib<name>.so).

Costs come from the real symbolic pipeline (nhmpc_codegen.derive.design.derive); the
acceptance numbers are the paper's (Sec. 5) as tabulated in the code-generation
issue.  No wall-clock assertions: max_time is set generously so machine load cannot
change results.
"""
from __future__ import annotations

import dataclasses
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.derive.cost import StageCost
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.run.sim import simulate
from nhmpc_codegen.derive.spec import CostSpec, load_spec

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_car_parallel_parking',
    'test_quadratic_car_stalls[riccati]',
    'test_quadratic_car_zero_guess_never_moves[riccati]',
    'test_invalid_state_and_bounds',
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
MAX_TIME = 10.0  # s per solve: generous, results must not depend on machine load
DEG = math.pi / 180


def design_cost(spec) -> StageCost:
    """The stage cost the real pipeline derives for ``spec`` (tailored or quadratic)."""
    return derive(spec).cost


BACKENDS = ("ipopt", "riccati")


def make_spec(name: str, cost_type: str = "tailored", backend: str = "ipopt", **mpc):
    spec = load_spec(EXAMPLES / f"{name}.yaml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=MAX_TIME,
                                                                backend=backend))
    if mpc:
        spec = dataclasses.replace(spec, mpc=dataclasses.replace(spec.mpc, **mpc))
    if cost_type == "quadratic":  # Q = I, R = I
        spec = dataclasses.replace(spec, cost=CostSpec("quadratic", (1.0,) * spec.n_x,
                                                       (1.0,) * spec.n_u, "minimal"))
    return spec


def build(spec, cost, outdir: Path, *make_args: str) -> str:
    """generate + make (with ``make_args``, e.g. CFLAGS=...); returns make's combined output."""
    generate(spec, cost, outdir)
    # a clean environment for make: under `make test` the parent's MAKEFLAGS would make
    # this make warn "jobserver unavailable", which is not our build's warning
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-j2", *make_args], cwd=outdir, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout + r.stderr


_BUILT: dict = {}


@pytest.fixture(scope="session", params=BACKENDS)
def backend(request):
    """Every closed-loop test runs for both solver backends (same stage functions)."""
    return request.param


def built_for(tmp_path_factory, name: str, cost_type: str, backend: str) -> Path:
    """The built controller of an example (once per session)."""
    key = (name, cost_type, backend)
    if key not in _BUILT:
        spec = make_spec(name, cost_type, backend)
        cost = design_cost(spec)
        out = tmp_path_factory.mktemp(f"{name}_{cost_type}_{backend}")
        build(spec, cost, out)
        _BUILT[key] = out
    return _BUILT[key]


@pytest.fixture(scope="session")
def built(tmp_path_factory, backend):
    return lambda name, cost_type="tailored": built_for(tmp_path_factory, name, cost_type, backend)


_RUNS: dict = {}


def run(outdir: Path, x0, duration: float, **options) -> dict:
    key = (str(outdir), tuple(x0), duration, tuple(sorted(options.items())))
    if key not in _RUNS:
        _RUNS[key] = _run(outdir, x0, duration, **options)
    return _RUNS[key]


def _run(outdir: Path, x0, duration: float, **options) -> dict:
    with Controller(outdir, max_time=MAX_TIME, **options) as c:
        res = simulate(c, x0, duration)
    res["setpoint"] = np.asarray(c.setpoint)
    return res


def assert_value_nonincreasing(res, rel=2e-2):
    """Value function decreases along the tailored closed loop (up to solver tolerance)."""
    v = res["value"]
    ok = res["status"] <= 1
    for k in range(len(v) - 1):
        if ok[k] and ok[k + 1]:
            assert v[k + 1] <= v[k] * (1 + rel) + 1e-300, (k, v[k], v[k + 1])


# ------------------------------------------------------------------------ tailored
def test_car_parallel_parking(built):
    res = run(built("kinematic_car"), [0, 0.2, 0, 0], 15.0)
    xf = res["x"][-1]
    assert abs(xf[1]) <= 1e-6
    assert abs(xf[2]) <= 0.01 * DEG
    assert_value_nonincreasing(res)


def test_one_trailer_parallel_parking(built):
    res = run(built("one_trailer"), [0, 0.3, 0, 0], 20.0)
    xf = res["x"][-1]
    assert abs(xf[0]) <= 0.2e-3
    assert abs(xf[1]) <= 0.5e-3
    assert abs(xf[2]) <= 2 * DEG
    assert abs(xf[3]) <= 0.5 * DEG
    assert_value_nonincreasing(res)


def test_two_trailers(built):
    res = run(built("two_trailers"), [-0.4, 0.2, 0, 0, 0], 15.0)
    xf = res["x"][-1]
    assert abs(xf[1]) <= 0.2e-3
    assert abs(xf[3]) <= 0.03 * DEG
    assert abs(xf[4]) <= 0.002 * DEG
    assert_value_nonincreasing(res)


def test_unicycle_to_setpoint(built):
    res = run(built("unicycle"), [0, 0, 0], 15.0)
    dev = res["x"][-1] - res["setpoint"]
    assert math.hypot(dev[0], dev[1]) <= 1e-3
    assert abs(dev[2]) <= 0.1 * DEG
    assert_value_nonincreasing(res)


# ------------------------------------------------------------------------ quadratic baseline
def test_quadratic_car_stalls(built):
    res = run(built("kinematic_car", "quadratic"), [0, 0.2, 0, 0], 15.0)
    assert abs(res["x"][-1][1]) >= 0.9 * 0.2


def test_quadratic_car_zero_guess_never_moves(built):
    res = run(built("kinematic_car", "quadratic"), [0, 0.2, 0, 0], 15.0, zero_initial_guess=1)
    assert np.max(np.abs(res["u"])) < 1e-8
    assert abs(res["x"][-1][1]) >= 0.9 * 0.2


def test_quadratic_one_trailer_stalls(built):
    res = run(built("one_trailer", "quadratic"), [0, 0.3, 0, 0], 20.0)
    assert abs(res["x"][-1][1]) >= 0.9 * 0.3


def test_quadratic_two_trailers_far_worse(built):
    x0 = [-0.4, 0.2, 0, 0, 0]
    quad = run(built("two_trailers", "quadratic"), x0, 15.0)
    tail = run(built("two_trailers"), x0, 15.0)
    # the paper's comparison (Sec. 5.4): the hardly controllable directions y, theta1, theta2
    # (x, weighted 1e-8, is the easy direction and is still being parked at 15 s)
    hard = [1, 3, 4]
    assert np.linalg.norm(quad["x"][-1][hard]) >= 100 * np.linalg.norm(tail["x"][-1][hard])


# ------------------------------------------------------------------------ robustness
def test_invalid_state_and_bounds(built):
    with Controller(built("unicycle"), max_time=MAX_TIME) as c:
        for bad in ([math.nan, 0, 0], [0, math.inf, 0], [2e12, 0, 0]):   # |x| > 1e12: refused
            u, st = c.solve(bad)
            assert st.status_name == "invalid_input"
            assert np.all(u >= c.bounds[:, 0]) and np.all(u <= c.bounds[:, 1])
        u, st = c.solve([0, 0, 0])
        assert st.status in (0, 1)
        assert np.all(u >= c.bounds[:, 0] - 1e-15) and np.all(u <= c.bounds[:, 1] + 1e-15)
        assert st.plan_u.shape == (c.H, c.nu) and st.plan_x.shape == (c.H + 1, c.nx)
        np.testing.assert_array_equal(st.plan_x[0], [0, 0, 0])


# ------------------------------------------------------------------------ warm steps (issue 10)
# (name, x0, duration, steps allowed above 30, max iterations): the bound everywhere.
# Measured with the scaled inertia correction (NHR_REG_SCALED): max 21 / 30 / 29 iterations;
# with Ipopt's delta*I one trailer had 1 step of 35 and two trailers 3 of 34-47 (bench/warm_steps/README.md)
# Two trailers since nh_math.h (the same bits everywhere, other bits than glibc's): 2 steps of
# 35 and 36.  One trajectory decides it: with glibc, x0 moved by 1-3 ulp, the demo's 30 s have
# 1-3 steps above 30 (up to 88 iterations), with nh_math 1-5 (up to 58) (bench/nh_math/README.md);
# the rate from many starts (test_riccati_warm_steps_from_many_starts) is the measure.
SEED_2X = [("kinematic_car", [0, 0.2, 0, 0], 30.0, 0, 30), ("one_trailer", [0, 0.3, 0, 0], 40.0, 0, 30),
           ("two_trailers", [-0.4, 0.2, 0, 0, 0], 30.0, 2, 40)]


@pytest.mark.parametrize("name,x0,duration,allowed,cap", SEED_2X, ids=[s[0] for s in SEED_2X])
def test_riccati_warm_steps_need_few_iterations(tmp_path_factory, name, x0, duration, allowed, cap):
    """Issue 10: the seed closed loops for twice the paper's time, after the first step no
    solve needs more than 30 iterations and every solve ends ok or acceptable.  The margin
    is small (one trailer: 30): the loops are chaotic in the last bits, the rate from many
    starts is the next test.  The ipopt backend does not meet it (up to 290 iterations at
    6-12 steps per run), so this test is for riccati only."""
    res = run(built_for(tmp_path_factory, name, "tailored", "riccati"), x0, duration)
    it = res["iterations"][1:]
    big = [(k + 1, int(v)) for k, v in enumerate(it) if v > 30]
    assert len(big) <= allowed and int(it.max()) <= cap, big
    assert np.all(res["status"] <= 1)


# two trailers from folded trailer angles: without the stand-still retry (NH_STILL_REL) the
# riccati closed loop settled at x = 0.85-1.2 m with the trailers folded, its warm plans worth
# no more than standing still, while the ipopt backend parks from all of them
FOLDED = [[0.343, -0.344, -0.296, 0.359, 0.098], [-0.026, -0.178, -0.334, 0.317, -0.056],
          [-0.374, -0.239, -0.123, -0.025, 0.325]]


@pytest.mark.parametrize("x0", FOLDED, ids=["folded1", "folded2", "folded3"])
def test_riccati_does_not_stand_still_where_a_cold_start_parks(tmp_path_factory, x0):
    """A warm plan within NH_STILL_REL of standing still, far from the setpoint, is retried
    from the cold starts and the better plan kept: the vehicle parks (|x| <= 1e-4 after 60 s,
    measured 5-7e-6; without the retry 0.85-1.2), every solve ok or acceptable."""
    res = run(built_for(tmp_path_factory, "two_trailers", "tailored", "riccati"), x0, 60.0)
    assert np.all(res["status"] <= 1)
    assert np.max(np.abs(res["x"][-1])) <= 1e-4, res["x"][-1]


@pytest.mark.parametrize("name", ["kinematic_car", "one_trailer", "two_trailers"])
def test_riccati_warm_steps_from_many_starts(tmp_path_factory, name):
    """The same bound where a single trajectory's manoeuvre switches do not decide it: from
    10 seeded random states in [-0.4, 0.4]^n, 20 s each, at most 2 % of the warm steps need
    more than 30 iterations (measured 0.1 / 0.4 / 1.1 %; with Ipopt's delta*I 0.6 / 0.6 /
    1.8 %, and with Ipopt's rule of five acceptable iterates in a row for warm solves 0.6 /
    13 / 18 %), and no warm step ends other than ok or acceptable."""
    out = built_for(tmp_path_factory, name, "tailored", "riccati")
    rng = np.random.default_rng(11)
    nx = len(make_spec(name, "tailored", "riccati").states)
    long_steps = steps = 0
    for _ in range(10):
        x0 = rng.uniform(-0.4, 0.4, nx)
        res = run(out, x0, 20.0)
        it = res["iterations"][1:]
        long_steps += int(np.sum(it > 30))
        steps += it.size
        assert np.all(res["status"][1:] <= 1), (x0, res["status"])
    assert long_steps <= 0.02 * steps, (long_steps, steps)
