"""Parking from the yard with a hitch limit (issue 21, item 2): the two ways the one-trailer
closed loop used to stall with |theta - theta1| <= 1.4 imposed (bench/roa/README.md), each from
a start where it did.  Real generated controller (riccati), real closed loops, no deadline.

- WARM_FAILS: the warm solves failed at the hitch limit and kept failing from the fallback
  plan (217 of 241 steps solver_failure, stalled at x = 1.26 m); a failed warm solve is now
  solved again cold (NH_WARM_FAIL_COLD).
- STANDS_STILL: a state where standing still is the OCP's KKT point that the first two cold
  guesses of the stand-still retry also return (the loop stayed there 40 s); the retry now
  tries NH_STILL_GUESSES = 6.

The two trailers with both hitch rows (issue 21, items 2 and 4):

- NEVER_MOVED: every cold solve from this start failed (KKT error 4e-6 reached, then lost as
  the barrier parameter fell further), so u = 0 for 60 s; the cold solve is now run once more
  to NH_RELAX_TOL (1e-6) and the loop parks.
- STALLS: from this start the loop stood still 0.65 m in front of the setpoint (standing
  still is the best plan the horizon sees there: only x's term, weight 1e-8, is left); the
  stand-still escape (NH_ESCAPE_STEPS) raises that term's weight for 20 solves and it parks.
- twenty random yard starts per trailer vehicle (seed 2122, drawn as bench/roa/run.py draws:
  1-2 m away, any heading, hitch angles within +-pi/3), 60 s each, no deadline: the one
  trailer parks from all 20, the two trailers from 19 (measured; start 18 does not), and
  every run keeps the hitch limit at every sampling instant (the rows are imposed there;
  between samples the two trailers can swing past it, bench/roa/README.md).
- the same twenty two-trailer starts with a margin of 0.25 on both rows (the plan keeps
  |hitch| <= 1.15 at its samples): 19 park (start 17 does not), and the hitch stays within
  1.4 along the whole fine path, between the samples too.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from test_path_constraints import _build
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_parks_within_the_hitch_limit[warm_fails]',
    'test_parks_within_the_hitch_limit_at_a_small_per_step_budget[10]',
)

ROOT = Path(__file__).resolve().parent.parent
HITCH = 1.4
TRAILER = (ROOT / "examples" / "one_trailer.yaml").read_text(encoding="utf-8").replace(
    "name: one_trailer", "name: trailer_hitch") + \
    f"path_constraints: {{hitch1: {{expr: theta - theta1, bounds: [-{HITCH}, {HITCH}]}}}}\n"
WARM_FAILS = (1.024, 0.589, -1.086, -1.049)
STANDS_STILL = (1.09, -0.0839, -0.128, -1.39)


@pytest.fixture(scope="module")
def trailer(tmp_path_factory) -> Path:
    return _build(TRAILER, "riccati", tmp_path_factory.mktemp("trailer_hitch"))


@pytest.mark.parametrize("x0,duration", [(WARM_FAILS, 60.0), (STANDS_STILL, 40.0)],
                         ids=["warm_fails", "stands_still"])
def test_parks_within_the_hitch_limit(trailer, x0, duration):
    with Controller(trailer, max_time=10.0) as c:
        res = simulate(c, x0, duration)
        failure = [k for k, v in c.status_names.items() if v == "solver_failure"][0]
    assert np.max(np.abs(res["x"][-1])) <= 1e-3, res["x"][-1]
    hitch = res["x_fine"][:, 2] - res["x_fine"][:, 3]
    assert np.max(np.abs(hitch)) <= HITCH + 1e-4
    assert int(np.sum(res["status"] == failure)) == 0


# Issue 35: the same start at the one trailer's firmware budget of 10 (and 15), with the yard's
# rows (margin 0.25, bench/roa/acceptance.md) and the first-solve budget an embedded loop has:
# it parks within the limit, the recoveries spread over steps (a continued solve that has not
# converged after NH_CONT_STEPS steps counts as failed).  A guard, not a fix: main parks here
# too.  Without the margin and the first-solve budget this start stalls 1.3-1.7 m off at 10,
# on main as with the expiry (15 parks); what that needs is in bench/firmware/README.md,
# "The budget against the yard".
TRAILER_MARGIN = TRAILER.replace("name: trailer_hitch", "name: trailer_margin").replace(
    f"bounds: [-{HITCH}, {HITCH}]}}", f"bounds: [-{HITCH}, {HITCH}], margin: 0.25}}")


@pytest.fixture(scope="module")
def trailer_margin(tmp_path_factory) -> Path:
    assert TRAILER_MARGIN.count("margin: 0.25") == 1
    return _build(TRAILER_MARGIN, "riccati", tmp_path_factory.mktemp("trailer_margin"))


@pytest.mark.parametrize("max_iter", [10, 15])
def test_parks_within_the_hitch_limit_at_a_small_per_step_budget(trailer_margin, max_iter):
    with Controller(trailer_margin, max_time=10.0, max_iter=max_iter) as c:
        res = simulate(c, WARM_FAILS, 60.0, budget=10.0)
    assert np.max(np.abs(res["x"][-1])) <= 1e-3, res["x"][-1]
    assert int(np.max(res["iterations"][1:])) <= max_iter
    hitch = res["x_fine"][:, 2] - res["x_fine"][:, 3]
    assert np.max(np.abs(hitch)) <= HITCH


TWO = (ROOT / "examples" / "two_trailers.yaml").read_text(encoding="utf-8").replace(
    "name: two_trailers", "name: two_hitch") + \
    f"path_constraints: {{hitch1: {{expr: theta - theta1, bounds: [-{HITCH}, {HITCH}]}}, " \
    f"hitch2: {{expr: theta1 - theta2, bounds: [-{HITCH}, {HITCH}]}}}}\n"
# bench/roa/run.py sample 14 of seed 2121 (written as repr'd by its starts.csv)
NEVER_MOVED = (1.5497751841790688, 0.09651162183942986, -1.2202202946243075,
               -0.6021588465060438, -0.3065198366656352)
# bench/roa/run.py sample 12 of seed 2121: without the escape the loop creeps from 4 s on (value
# flat at 1.82e-9, 3 iterations a step) and stands still from about 40 s at
# (0.648, -0.007, -0.054, -0.072, 0.078) until 60 s (a fresh controller's cold solve from that
# state moves: the stand-still is reached warm)
STALLS = (-1.302672808758211, 1.2461417777948611, 0.4306173390497876, 0.10938029953237027,
          -0.2594659775270658)
SEED = 2122                                             # not bench/roa/run.py's 2121


@pytest.fixture(scope="module")
def two(tmp_path_factory) -> Path:
    return _build(TWO, "riccati", tmp_path_factory.mktemp("two_hitch"))


def hitch_at_samples(x) -> float:
    """max |theta_{i-1} - theta_i| over the samples (columns 2.. are the headings)."""
    x = np.asarray(x)
    return float(np.max(np.abs(x[:, 2:-1] - x[:, 3:])))


def test_two_trailers_first_cold_solve_no_longer_fails(two):
    with Controller(two, max_time=10.0) as c:
        u, st = c.solve(NEVER_MOVED)
        assert st.status_name in ("ok", "acceptable"), st
        assert np.max(np.abs(u)) > 0.5        # it moves (was u = 0, solver_failure, 240 times)
        c.reset()
        res = simulate(c, NEVER_MOVED, 60.0)
    assert np.max(np.abs(res["x"][-1])) <= 1e-3, res["x"][-1]
    assert hitch_at_samples(res["x"]) <= HITCH + 1e-4


def test_two_trailers_escape_the_stand_still(two):
    with Controller(two, max_time=10.0) as c:
        res = simulate(c, STALLS, 60.0)
    assert np.max(np.abs(res["x"][-1])) <= 1e-3, res["x"][-1]
    assert hitch_at_samples(res["x"]) <= HITCH + 1e-4


def yard_starts(nx: int, n: int, seed: int) -> np.ndarray:
    """bench/roa/run.py's draw: 1-2 m from the setpoint in any direction, any heading, each hitch
    angle U(-pi/3, pi/3) (states x, y, theta, theta1, ...)."""
    rng = np.random.default_rng(seed)
    x = np.zeros((n, nx))
    r, a = rng.uniform(1.0, 2.0, n), rng.uniform(-math.pi, math.pi, n)
    x[:, 0], x[:, 1] = r * np.cos(a), r * np.sin(a)
    x[:, 2] = rng.uniform(-math.pi, math.pi, n)
    for i in range(3, nx):
        x[:, i] = x[:, i - 1] - rng.uniform(-math.pi / 3, math.pi / 3, n)
    return x


def hitch_fine(x_fine) -> float:
    """The largest |hitch angle| along the plant's fine path (every integration substep)."""
    return float(np.max(np.abs(np.diff(np.asarray(x_fine)[:, 2:], axis=1))))


def _yard_run(args):
    outdir, x0 = args
    with Controller(outdir, max_time=10.0) as c:
        res = simulate(c, x0, 60.0)
    return float(np.max(np.abs(res["x"][-1]))), hitch_at_samples(res["x"]), hitch_fine(res["x_fine"])


# (vehicle, starts that must park): the two trailers park from 19 of the 20; start 18,
# (0.79, 1.48, 1.51, 1.40, 2.03), ends 2.6 away after 60 s (bench/roa/README.md)
YARD = [("one_trailer", 20), ("two_trailers", 19)]


@pytest.mark.parametrize("vehicle,parked", YARD, ids=[v for v, _ in YARD])
def test_twenty_yard_starts_park_within_the_hitch_limit(vehicle, parked, trailer, two):
    outdir = trailer if vehicle == "one_trailer" else two
    nx = 4 if vehicle == "one_trailer" else 5
    starts = yard_starts(nx, 20, SEED)
    with ProcessPoolExecutor(2) as pool:     # the machine's two cores
        runs = list(pool.map(_yard_run, [(outdir, x0) for x0 in starts]))
    dev = [d for d, _, _ in runs]
    assert sum(d <= 1e-3 for d in dev) >= parked, [(k, d) for k, d in enumerate(dev) if d > 1e-3]
    assert max(h for _, h, _ in runs) <= HITCH + 1e-4, [h for _, h, _ in runs]


# The rows hold at the samples; between two samples the two trailers swing past them (by
# up to 0.234 rad in bench/roa/run.py's yard).  A margin of 0.25 on both rows (the plan keeps
# |hitch| <= 1.15 at its samples, the measured state is checked against 1.4) keeps the fine
# path within the limit itself (bench/roa/acceptance.md).
MARGIN = 0.25
MARGIN_PARKED = 19    # start 17 ends 0.41 m away after 60 s (the margin-free rows: start 18)
TWO_MARGIN = TWO.replace("name: two_hitch", "name: two_margin").replace(
    f"bounds: [-{HITCH}, {HITCH}]}}", f"bounds: [-{HITCH}, {HITCH}], margin: {MARGIN}}}")


def test_twenty_yard_starts_with_a_margin_keep_the_limit_between_the_samples(tmp_path):
    assert TWO_MARGIN.count(f"margin: {MARGIN}") == 2
    outdir = _build(TWO_MARGIN, "riccati", tmp_path / "two_margin")
    starts = yard_starts(5, 20, SEED)
    with ProcessPoolExecutor(2) as pool:
        runs = list(pool.map(_yard_run, [(outdir, x0) for x0 in starts]))
    dev = [d for d, _, _ in runs]
    assert sum(d <= 1e-3 for d in dev) >= MARGIN_PARKED, [(k, d) for k, d in enumerate(dev) if d > 1e-3]
    assert max(h for _, h, _ in runs) <= HITCH - MARGIN + 1e-3 * 2 * (HITCH - MARGIN), \
        [h for _, h, _ in runs]                            # the plan's bound at the samples
    assert max(h for _, _, h in runs) <= HITCH, [h for _, _, h in runs]    # the fine path
