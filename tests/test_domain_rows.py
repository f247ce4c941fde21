"""The vehicle's domain as a constraint (issue 24, item 1): for a fixed setpoint every domain
margin m(x) (derive/domain.py) is also a path row sign(m(d)) m(x) >= 0.1 |m(d)|, so a plan never
crosses a singular set of G; a measured state beyond the row gets status 5.  Margins that
SymPy proves positive are no condition and are dropped (item 7).

Vehicle: the rear-axle car of tests/fixtures (theta' = v tan(phi)/l, singular at phi = +-pi/2)
without its state_bounds, so the row cos(phi) >= 0.1 (|phi| <= 1.4706) is the only limit."""
from __future__ import annotations

import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import parse_spec
from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "rear_axle_car.yaml"
TEXT = "\n".join(line for line in FIXTURE.read_text(encoding="utf-8").splitlines()
                 if not line.startswith("state_bounds")).replace("name: rear_axle_car",
                                                                 "name: rear_axle_free") + "\n"
# random starts with the steering angle beyond 1.1 rad (cos(phi) 0.38-0.45)
STARTS = ([-0.892, -0.233, -0.575, -1.182], [-0.215, -0.014, 1.11, -1.142])


def test_the_domain_margin_is_a_row_on_the_setpoints_side():
    rows = derive(parse_spec(TEXT)).domain.rows
    phi = sp.Symbol("phi", real=True)
    assert len(rows) == 1
    g, lower = rows[0]
    assert sp.simplify(g - sp.cos(phi)) == 0 and lower == pytest.approx(0.1)


def test_margins_that_cannot_vanish_are_no_condition():
    text = TEXT.replace("tan(phi)/l", "1/(phi**2 + 1) + 1/(phi + 2)")
    dom = derive(parse_spec(text)).domain
    assert dom.conditions == ("phi + 2 != 0",), dom.conditions
    g, lower = dom.rows[0]
    assert lower == pytest.approx(0.2)     # d = 0: phi + 2 = 2 at the setpoint


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    spec = parse_spec(TEXT)
    out = tmp_path_factory.mktemp("rear_axle_free")
    generate(spec, derive(spec).cost, out)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
    assert r.returncode == 0 and "warning" not in (r.stdout + r.stderr).lower(), r.stdout + r.stderr
    return out


@pytest.mark.parametrize("x0", STARTS)
def test_plans_keep_the_margin_and_the_car_parks(built, x0):
    with Controller(built, max_time=10.0) as c:
        res = simulate(c, x0, 40.0)
    cos_phi = np.cos(res["x_fine"][:, 3])
    assert np.min(cos_phi) >= 0.1 * (1 - 1e-3), np.min(cos_phi)
    assert float(np.max(np.abs(res["x"][-1]))) <= 1e-3, res["x"][-1]
    assert np.all(res["status"] <= 1), np.bincount(res["status"].astype(int))


def test_a_state_within_the_margin_gets_status_5(built):
    with Controller(built, max_time=10.0) as c:
        for phi in (1.5, -1.49):                       # cos(phi) < 0.1: within the margin
            u, st = c.solve(np.array([0.0, 0.0, 0.0, phi]))
            assert st.status == 5 and np.all(u == 0.0), (phi, st.status)
        u, st = c.solve(np.array([0.0, 0.0, 0.0, 1.46]))   # cos = 0.11: it steers back
        assert st.status <= 1 and u[1] < -0.5, (st.status, u)
    assert math.cos(1.46) > 0.1 > math.cos(1.49)
