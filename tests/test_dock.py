"""A tractor reverses its trailer into a dock between two parked trailers (issue 34, item 7 and
acceptance; examples/one_trailer_dock.yaml, examples/scenes/trailer_dock.yaml): the shipped
one trailer with a run-time setpoint, the hitch row of the yard (+-1.4 rad, margin 0.25),
obstacle rows and the route.  After set_obstacles, set_setpoint and prepare the closed loop
parks to 1e-3 without the tractor's or the trailer's outline touching a parked trailer or the
wall at any plant substep, and |theta - theta1| <= 1.4 throughout.  The outlines are written
out here from the example's numbers (tractor about its axle, trailer about its own axle l1
behind the hitch), checked with shapely, independently of run/footprint.py.  Real SymPy
derivation, generated C compiled by gcc, cffi calls."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

FAST = ()                # one more build and 60 s loops: the acceptance tier
ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "examples" / "one_trailer_dock.yaml"
SCENE = ROOT / "examples" / "scenes" / "trailer_dock.yaml"
L1 = 0.19
TRACTOR = [(-0.04, -0.075), (0.16, -0.075), (0.16, 0.075), (-0.04, 0.075)]
TRAILER = [(-0.04, -0.075), (0.06, -0.075), (0.06, 0.075), (-0.04, 0.075)]


@pytest.fixture(scope="module")
def dock(tmp_path_factory):
    from test_closed_loop import build
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    spec = load_spec(SPEC)
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0))
    out = tmp_path_factory.mktemp("trailer_dock")
    build(spec, derive(spec).cost, out)
    return out


def _placed(pts, px, py, psi):
    c, s = math.cos(psi), math.sin(psi)
    return shapely.Polygon([(px + a * c - b * s, py + a * s + b * c) for a, b in pts])


def outlines(x):
    """The tractor about (x, y) along theta and the trailer about its axle, l1 behind."""
    tx, ty = x[0] - L1 * math.cos(x[3]), x[1] - L1 * math.sin(x[3])
    return _placed(TRACTOR, x[0], x[1], x[2]), _placed(TRAILER, tx, ty, x[3])


def scene():
    return yaml.safe_load(SCENE.read_text())


def test_prepare_keeps_the_goal_with_a_trailer(dock):
    """The route's search and the first solve leave the user's setpoint as it was set: with a
    trailer (two bodies) the measured state's vertices were once written past their buffer
    into the goal (CHANGELOG)."""
    from nhmpc_codegen.run.controller import Controller
    sc = scene()
    c = Controller(dock)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    c.prepare(sc["start"], 10.0)
    d = c._ffi.new("double[]", 4)
    getattr(c._lib, f"{c.name}_get_setpoint")(c._h, d)
    assert list(d) == [float(g) for g in sc["goal"]]
    r = c.route()
    assert len(r) >= 10 and np.max(np.abs(r[-1] - sc["goal"])) <= 1e-12
    c.close()


@pytest.mark.parametrize("start", [(1.0, 0.45, 0.0, 0.0), (0.8, -0.4, 0.0, 0.0)])
def test_the_trailer_reverses_into_the_dock_without_touching(dock, start):
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    sc = scene()
    c = Controller(dock)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    loop = simulate(c, list(start), 60.0, budget=10.0)
    c.close()
    assert np.max(np.abs(loop["x"][-1] - np.asarray(sc["goal"]))) <= 1e-3
    fine = loop["x_fine"]
    assert np.max(np.abs(fine[:, 2] - fine[:, 3])) <= 1.4
    polys = [shapely.Polygon(o) for o in sc["obstacles"]]
    gap = min(min(b.distance(p) for b in outlines(x) for p in polys) for x in fine[::2])
    assert gap > 0.0
    # it does reverse: the trailer enters the dock (x < 0.1) with the tractor behind it
    assert np.min(fine[:, 0]) < 0.1 and np.max(fine[:, 0]) >= start[0] - 1e-9
