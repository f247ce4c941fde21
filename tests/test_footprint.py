"""The vehicle's footprint (issue 34): host-side data that changes no generated C, placed in
the world as the drawing places the vehicle, clearance and overlap against obstacles."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _gen(tmp_path, name, data):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(yaml.safe_dump(data))
    out = tmp_path / name
    subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                   check=True, capture_output=True, text=True, timeout=300)
    return out


def test_footprint_changes_no_generated_c(tmp_path):
    """The car with and without its footprint: every C source and header, the Makefile and
    design.json byte for byte the same; controller.json differs only by the footprint."""
    car = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())
    assert "footprint" in car
    bare = {k: v for k, v in car.items() if k != "footprint"}
    a, b = _gen(tmp_path, "with", car), _gen(tmp_path, "without", bare)
    sources = sorted(p.name for p in a.iterdir() if p.suffix in (".c", ".h") or p.name == "Makefile")
    assert len(sources) >= 8
    assert sources == sorted(p.name for p in b.iterdir() if p.suffix in (".c", ".h")
                             or p.name == "Makefile")
    for name in sources + ["design.json"]:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ja, jb = (json.loads((d / "controller.json").read_text()) for d in (a, b))
    assert ja.pop("footprint") == {"body": [[-0.065, -0.07], [0.27, -0.07], [0.27, 0.07],
                                            [-0.065, 0.07]], "trailers": [], "margin": 0.01}
    assert ja == jb


# ------------------------------------------------------ geometry against hand-computed values
import math  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from nhmpc_codegen.run.footprint import (Footprint, check_obstacles, clearance,  # noqa: E402
                                         overlaps, world_outlines)

UNIT = [[0, 0], [1, 0], [1, 1], [0, 1]]
HALF = [[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]]
CAR_STATES = ("x", "y", "theta", "phi")
TRAILER_STATES = ("x", "y", "theta", "theta1")


def _fp(body, trailers=(), margin=0.0, hitches=()):
    return Footprint.from_meta({
        "footprint": {"body": body, "trailers": list(trailers), "margin": margin},
        "drawing": {"position": ["x", "y"], "heading": "theta", "trailers": list(hitches)}})


def _square(x0, y0, side=1.0):
    return np.array([[x0, y0], [x0 + side, y0], [x0 + side, y0 + side], [x0, y0 + side]])


def test_unit_square_at_known_poses():
    fp = _fp(UNIT)
    far = [_square(5, 0)]
    # P = (2, 0), heading 0: the square [2, 3] x [0, 1], 2 m from [5, 6] x [0, 1]
    assert clearance(fp, CAR_STATES, [2, 0, 0, 0], far).minimum == pytest.approx(2.0, abs=1e-12)
    # heading pi/2: the vertex (a, b) goes to (2 - b, a), the square [1, 2] x [0, 1]: 3 m
    np.testing.assert_allclose(world_outlines(fp, CAR_STATES, [2, 0, math.pi / 2, 0])[0],
                               [[2, 0], [2, 1], [1, 1], [1, 0]], atol=1e-12)
    assert clearance(fp, CAR_STATES, [2, 0, math.pi / 2, 0], far).minimum == \
        pytest.approx(3.0, abs=1e-12)
    # corner to corner: (3, 1) to (4, 3) is sqrt(1 + 4)
    assert clearance(fp, CAR_STATES, [2, 0, 0, 0], [_square(4, 3)]).minimum == \
        pytest.approx(math.sqrt(5.0), abs=1e-12)
    # overlapping: 0, and the overlap test says so
    inside = [np.array([[2.5, 0.5], [4, 0.5], [4, 2], [2.5, 2]])]
    c = clearance(fp, CAR_STATES, [2, 0, 0, 0], inside)
    assert c.minimum == 0.0 and bool(c.overlap[0])
    assert overlaps(fp, CAR_STATES, [2, 0, 0, 0], inside)
    assert not overlaps(fp, CAR_STATES, [2, 0, 0, 0], far)


def test_many_states_at_once_and_the_nearest_obstacle():
    fp = _fp(UNIT)
    obstacles = [_square(5, 0), _square(-3, 0)]      # right: [5, 6], left: [-3, -2]
    xs = np.array([[2, 0, 0, 0], [0, 0, 0, 0], [-1.5, 0, 0, 0], [3.5, 0, 0, 0]])
    c = clearance(fp, CAR_STATES, xs, obstacles)
    # squares [2, 3], [0, 1], [-1.5, -0.5], [3.5, 4.5]
    np.testing.assert_allclose(c.distance, [2.0, 2.0, 0.5, 0.5], atol=1e-12)
    assert list(c.obstacle[2:]) == [1, 0]
    assert c.minimum == pytest.approx(0.5, abs=1e-12)


def test_trailer_placed_behind_its_hitch():
    """One trailer, hitch length 1, heading pi/2, P at the origin: its axle at (0, -1), the
    square [-0.5, 0.5] x [-1.5, -0.5]; an obstacle [-0.5, 0.5] x [-3, -2] is 0.5 m from it
    and 2 m from the body [0, 1] x [0, 1]."""
    fp = _fp(UNIT, trailers=[HALF], hitches=[["theta1", 1.0]])
    x = [0, 0, 0, math.pi / 2]
    np.testing.assert_allclose(world_outlines(fp, TRAILER_STATES, x)[1],
                               [[0.5, -1.5], [0.5, -0.5], [-0.5, -0.5], [-0.5, -1.5]], atol=1e-12)
    c = clearance(fp, TRAILER_STATES, x, [np.array([[-0.5, -3], [0.5, -3], [0.5, -2], [-0.5, -2]])])
    assert c.minimum == pytest.approx(0.5, abs=1e-12) and c.part[0] == 1


def test_margin_and_non_convex_obstacle():
    """An L-shaped obstacle: a 0.5 m square at (2, 2) sits in its notch 1 m from both arms,
    though inside the L's convex hull; with a margin 1.2 the grown outline reaches it."""
    ell = [np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 4], [0, 4]])]
    x = [2, 2, 0, 0]
    small = [[0, 0], [0.5, 0], [0.5, 0.5], [0, 0.5]]
    assert clearance(_fp(small), CAR_STATES, x, ell).minimum == pytest.approx(1.0, abs=1e-12)
    assert not overlaps(_fp(small, margin=0.9), CAR_STATES, x, ell, inflated=True)
    assert overlaps(_fp(small, margin=1.2), CAR_STATES, x, ell, inflated=True)
    assert not overlaps(_fp(small, margin=1.2), CAR_STATES, x, ell)


@pytest.mark.parametrize("obstacles, message", [
    ([_square(0, 0)] * 65, "obstacles: 65 obstacles, at most 64"),
    ([[[math.cos(a), math.sin(a)] for a in np.linspace(0, 6, 17)]],
     "obstacles[0]: 17 vertices, at most 16"),
    ([_square(0, 0).tolist(), [[0, 0], [1, 0]]],
     "obstacles[1]: expected a polygon of at least 3 vertices [x, y], got 2"),
    ([[[0, 0], [1, 0], [1, float("nan")]]], "obstacles[0][2][1]: must be finite, got nan"),
    ([[[0, 0], [1, 1], [1, 0], [0, 1]]],
     "obstacles[0]: not a simple polygon: self-intersection at (0.5, 0.5)"),
    ([[[0, 0], [1, 0], [1, "a"]]], "obstacles[0][2][1]: expected a number, got 'a'"),
    ([[[0, 0], [1, 0], [1]]], "obstacles[0][2]: expected a vertex [x, y]"),
])
def test_obstacles_refused_with_the_entry_named(obstacles, message):
    with pytest.raises(ValueError) as exc:
        check_obstacles(obstacles)
    assert str(exc.value) == message


def test_obstacles_accepted_as_arrays():
    out = check_obstacles([_square(0, 0).tolist(), [[0, 0], [2, 0], [2, 2], [1, 0.5], [0, 2]]])
    assert [o.shape for o in out] == [(4, 2), (5, 2)]


def test_figure_draws_the_footprint_and_the_obstacles():
    """A hand-made run standing at P = (2, 0), heading 0, with the unit-square footprint and
    margin 0.1, and two obstacles: the path panel holds the obstacles as filled polygons with
    their vertices, the square [2, 3] x [0, 1] as an outline and the same grown by 0.1
    (dotted, 0.1 outside it), and the first overlap's outline in red."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgba
    from matplotlib.patches import Polygon as Patch

    from nhmpc_codegen.run.plots import Run, figure
    fp = _fp(UNIT, margin=0.1)
    obstacles = (_square(5, 0), np.array([[2.5, 0.5], [4, 0.5], [4, 2], [2.5, 2]]))
    x = np.array([[2.0, 0, 0, 0]] * 3)
    run = Run(label="hand", states=CAR_STATES, inputs=("v", "omega"), input_bounds=((-1, 1),) * 2,
              setpoint=(0, 0, 0, 0), drawing={"position": ["x", "y"], "heading": "theta",
                                              "body_length": 0.3, "body_width": 0.15,
                                              "steering": ["phi", 0.2], "trailers": []},
              t=np.arange(3) * 0.25, x=x, u=np.zeros((3, 2)), value=np.ones(3),
              solve_ms=np.ones(3), iterations=np.ones(3), footprint=fp, obstacles=obstacles,
              first_overlap=x[0])
    fig = figure(run)
    ax = fig.axes[0]
    patches = [p for p in ax.patches if isinstance(p, Patch)]
    filled = [p for p in patches if p.get_fill() and p.get_facecolor()[:3] == to_rgba("#636363")[:3]]
    assert len(filled) == 2
    np.testing.assert_allclose(filled[0].get_xy()[:4], obstacles[0])
    outlines = [p for p in patches if not p.get_fill() and p.get_linestyle() == "solid"
                and p.get_edgecolor()[:3] != (1.0, 0.0, 0.0)]
    assert outlines, "no footprint outline"
    xy = outlines[0].get_xy()
    assert (xy[:, 0].min(), xy[:, 0].max(), xy[:, 1].min(), xy[:, 1].max()) == \
        pytest.approx((2, 3, 0, 1), abs=1e-12)
    grown = [p for p in patches if not p.get_fill() and p.get_linestyle() == ":"]
    gxy = grown[0].get_xy()
    assert (gxy[:, 0].min(), gxy[:, 0].max(), gxy[:, 1].min(), gxy[:, 1].max()) == \
        pytest.approx((1.9, 3.1, -0.1, 1.1), abs=1e-9)
    red = [p for p in patches if not p.get_fill() and p.get_edgecolor()[:3] == (1.0, 0.0, 0.0)]
    assert len(red) == 1
    plt.close(fig)
