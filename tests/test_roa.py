"""Parking from the yard with a hitch limit (issue 21, item 2): the two ways the one-trailer
closed loop used to stall with |theta - theta1| <= 1.4 imposed (bench/findings.md), each from
a start where it did.  Real generated controller (riccati), real closed loops, no deadline.

- WARM_FAILS: the warm solves failed at the hitch limit and kept failing from the fallback
  plan (217 of 241 steps solver_failure, stalled at x = 1.26 m); a failed warm solve is now
  solved again cold (NH_WARM_FAIL_COLD).
- STANDS_STILL: a state where standing still is the OCP's KKT point that the first two cold
  guesses of the stand-still retry also return (the loop stayed there 40 s); the retry now
  tries NH_STILL_GUESSES = 6.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from test_path_constraints import _build
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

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
