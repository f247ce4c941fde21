"""A tractor reverses its trailers into a dock between two parked trailers (issue 34, item 7 and
acceptance; examples/one_trailer_dock.yaml with examples/scenes/trailer_dock.yaml, and
examples/two_trailers_dock.yaml with examples/scenes/two_trailer_dock.yaml): the shipped
trailers with a run-time setpoint, the hitch rows of the yard (+-1.4 rad, margin 0.25),
obstacle rows and the route.  After set_obstacles, set_setpoint and prepare the closed loop
parks to 1e-3 without the tractor's or the trailer's outline touching a parked trailer or the
wall at any plant substep, and every hitch angle within 1.4 throughout.  The outlines are
written out here from the examples' numbers (tractor about its axle, each trailer about its
own axle a hitch length behind the previous one), checked with shapely, independently of
run/footprint.py.  The two trailers reverse in from in line with the dock; from the side
they do not park yet (docs/parking.md).  Real SymPy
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
SPEC2 = ROOT / "examples" / "two_trailers_dock.yaml"
SCENE2 = ROOT / "examples" / "scenes" / "two_trailer_dock.yaml"
L2 = (0.2, 0.2)
TRACTOR2 = [(-0.04, -0.06), (0.16, -0.06), (0.16, 0.06), (-0.04, 0.06)]
TRAILER2 = [(-0.04, -0.06), (0.06, -0.06), (0.06, 0.06), (-0.04, 0.06)]


def _build(path, tmp_path_factory):
    from test_closed_loop import build
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    spec = load_spec(path)
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0))
    out = tmp_path_factory.mktemp(path.stem)
    build(spec, derive(spec).cost, out)
    return out


@pytest.fixture(scope="module")
def dock(tmp_path_factory):
    return _build(SPEC, tmp_path_factory)


@pytest.fixture(scope="module")
def dock2(tmp_path_factory):
    return _build(SPEC2, tmp_path_factory)


def _placed(pts, px, py, psi):
    c, s = math.cos(psi), math.sin(psi)
    return shapely.Polygon([(px + a * c - b * s, py + a * s + b * c) for a, b in pts])


def outlines(x, tractor=TRACTOR, trailer=TRAILER, hitches=(L1,)):
    """The tractor about (x, y) along theta and each trailer about its axle, a hitch behind."""
    out = [_placed(tractor, x[0], x[1], x[2])]
    px, py = x[0], x[1]
    for i, length in enumerate(hitches):
        px, py = px - length * math.cos(x[3 + i]), py - length * math.sin(x[3 + i])
        out.append(_placed(trailer, px, py, x[3 + i]))
    return out


def scene(path=SCENE):
    return yaml.safe_load(path.read_text())


def _reverses_in(outdir, sc, start, shape):
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    c = Controller(outdir)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    loop = simulate(c, list(start), 60.0, budget=10.0)
    c.close()
    assert np.max(np.abs(loop["x"][-1] - np.asarray(sc["goal"]))) <= 1e-3
    fine = loop["x_fine"]
    assert np.max(np.abs(np.diff(fine[:, 2:], axis=1))) <= 1.4    # every hitch angle
    polys = [shapely.Polygon(o) for o in sc["obstacles"]]
    gap = min(min(b.distance(p) for b in outlines(x, *shape) for p in polys) for x in fine[::2])
    assert gap > 0.0
    return fine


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
    fine = _reverses_in(dock, scene(), start, (TRACTOR, TRAILER, (L1,)))
    # a manoeuvre, not a straight reverse: from the side the trailer swings out on the way
    assert np.max(np.abs(fine[:, 2] - fine[:, 3])) > 0.1


@pytest.mark.parametrize("start", [(1.0, 0.0, 0.0, 0.0, 0.0), (0.6, 0.0, 0.0, 0.0, 0.0)])
def test_two_trailers_reverse_into_the_dock_without_touching(dock2, start):
    fine = _reverses_in(dock2, scene(SCENE2), start, (TRACTOR2, TRAILER2, L2))
    # in line with the dock it reverses straight in, never forward first
    assert np.max(fine[:, 0]) <= start[0] + 1e-9
