"""Obstacles in the controller (issue 34, items 2, 3, 5): `obstacles:` sizes a controller whose
OCP keeps the footprint's convex hull off run-time polygons (emit/obstacles.py,
c_runtime/nh_obstacles.h); <name>_set_obstacles / Controller.set_obstacles refuse bad
polygons in one line; a setpoint whose footprint meets one is refused, a measured state
whose footprint overlaps one gets status 8; in closed loop among the parallel-parking
scene's parked cars the outline never overlaps them (shapely, at every plant substep), where
the blind controller drives through the front car; a site's coordinates 1e9 m away give the
same loop.  Real SymPy derivation, generated C compiled by gcc, cffi calls."""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

FAST = (
    "test_obstacles_spec_needs_a_footprint_and_the_riccati_backend",
    "test_obstacle_rows_data_follow_the_footprint_and_the_limits",
    "test_set_obstacles_refuses_bad_polygons_in_one_line",
    "test_setpoint_and_measured_state_against_the_obstacles",
)
ROOT = Path(__file__).resolve().parent.parent
SPEC = ROOT / "examples" / "kinematic_car_parking.yaml"
SCENE = ROOT / "examples" / "scenes" / "parallel_parking.yaml"
# the car's footprint (the example's), written out independently of the code
BODY = np.array([[-0.065, -0.07], [0.27, -0.07], [0.27, 0.07], [-0.065, 0.07]])


@pytest.fixture(scope="module")
def parking(tmp_path_factory):
    from test_closed_loop import build
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    spec = load_spec(SPEC)
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0))
    out = tmp_path_factory.mktemp("car_park")
    build(spec, derive(spec).cost, out)
    return out


def outline(x):
    c, s = math.cos(x[2]), math.sin(x[2])
    return shapely.Polygon([(x[0] + a * c - b * s, x[1] + a * s + b * c) for a, b in BODY])


def scene():
    return yaml.safe_load(SCENE.read_text())


def gen(tmp_path, text):
    p = tmp_path / "v.yaml"
    p.write_text(text)
    return subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(p), "-o",
                           str(tmp_path / "out")], capture_output=True, text=True, timeout=120)


def test_obstacles_spec_needs_a_footprint_and_the_riccati_backend(tmp_path):
    base = SPEC.read_text()
    no_fp = base.split("footprint:")[0] + "obstacles: {max: 8}\n"
    r = gen(tmp_path, no_fp)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "obstacles" in r.stderr and "footprint" in r.stderr
    assert not (tmp_path / "out").exists()
    r = gen(tmp_path, base.replace("max_time: 0.25}", "max_time: 0.25, backend: ipopt}"))
    assert r.returncode == 2 and "riccati" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = gen(tmp_path, base.replace("nearest: 4", "nearest: 0"))
    assert r.returncode == 2 and "obstacles.nearest" in r.stderr


def test_obstacle_rows_data_follow_the_footprint_and_the_limits():
    from nhmpc_codegen.derive.spec import load_spec
    from nhmpc_codegen.emit.ocp import obstacle_rows
    spec = load_spec(SPEC)
    rows = obstacle_rows(spec)
    assert rows.hulls == (((-0.065, -0.07), (0.27, -0.07), (0.27, 0.07), (-0.065, 0.07)),)
    assert rows.times == (0, 4) and rows.row_count == 2 * 4 * 4
    # the sag bound: dt^2/8 max|v''| * 1.25; a corner of the body (0.27, 0.07) from the rear
    # axle turns at v sin(phi)/l and the axle's heading changes with the steering rate:
    # |v''| >= |p| (v sin(phi_max)/l)^2 at least (centripetal part alone), <= a loose bound
    v, l, phimax = 0.18, 0.2, 0.75
    r = math.hypot(0.27, 0.07)
    lower = 0.25 ** 2 / 8 * r * (v * math.sin(phimax) / l) ** 2
    assert lower < rows.sag < 20 * lower
    assert rows.clearance == pytest.approx(0.01 + rows.sag)


def test_set_obstacles_refuses_bad_polygons_in_one_line(parking):
    from nhmpc_codegen.run.controller import Controller
    c = Controller(parking)
    lib, h, ffi = c._lib, c._h, c._ffi
    sq = [[1.0, 1.0], [1.2, 1.0], [1.2, 1.2], [1.0, 1.2]]
    with pytest.raises(ValueError, match=r"obstacles\[0\].*simple"):
        c.set_obstacles([[[1, 1], [1.2, 1.2], [1.2, 1], [1, 1.2]]])      # a bow tie
    with pytest.raises(ValueError, match="65 obstacles, at most 64"):
        c.set_obstacles([sq] * 65)
    with pytest.raises(ValueError, match=r"obstacles\[1\]: 17 vertices, at most 16"):
        ring = [[2 + 0.1 * math.cos(t), 0.1 * math.sin(t)] for t in np.linspace(0, 6, 17)]
        c.set_obstacles([sq, ring])
    with pytest.raises(ValueError, match="footprint at the setpoint"):
        c.set_obstacles([[[0.2, -0.02], [0.3, -0.02], [0.3, 0.02], [0.2, 0.02]]])
    # the C function itself, past the Python checks: the codes of controller.json
    errors = {v: int(k) for k, v in c.meta["interface"]["errors"].items()}
    nv = ffi.new("int[]", [4])
    bow = ffi.new("double[]", [1, 1, 1.2, 1.2, 1.2, 1, 1, 1.2])
    assert getattr(lib, f"{c.name}_set_obstacles")(h, 1, nv, bow) == errors["obstacle_not_simple"]
    nan = ffi.new("double[]", [1, 1, 1.2, float("nan"), 1.2, 1.2, 1, 1.2])
    assert getattr(lib, f"{c.name}_set_obstacles")(h, 1, nv, nan) == errors["obstacle_not_finite"]
    assert getattr(lib, f"{c.name}_set_obstacles")(h, 65, nv, bow) == errors["too_many_obstacles"]
    nv2 = ffi.new("int[]", [2])
    assert getattr(lib, f"{c.name}_set_obstacles")(h, 1, nv2, bow) == errors["obstacle_vertices"]
    c.set_obstacles([sq])        # a good one is taken, also [] (none)
    # repeated vertices and a closed ring (as the TPCAP files have them): the same polygon
    c.set_obstacles([[[1, 1], [1, 1], [1.2, 1], [1.2, 1.2], [1.2, 1.2], [1, 1.2], [1, 1]]])
    c.set_obstacles([])


def test_setpoint_and_measured_state_against_the_obstacles(parking):
    from nhmpc_codegen.run.controller import Controller
    c = Controller(parking)
    c.set_obstacles([[[0.5, -0.1], [0.7, -0.1], [0.7, 0.1], [0.5, 0.1]]])
    # the footprint at (0.3, 0, 0, 0) reaches x = 0.57: inside the obstacle
    with pytest.raises(ValueError, match="setpoint"):
        c.set_setpoint([0.3, 0, 0, 0])
    # within the margin (0.01) but not touching: refused too (the grown footprint meets it)
    with pytest.raises(ValueError):
        c.set_setpoint([0.5 - 0.27 - 0.005, 0, 0, 0])
    c.set_setpoint([0.5 - 0.27 - 0.05, 0, 0, 0])
    assert np.allclose(c.setpoint, [0.18, 0, 0, 0])
    c.set_setpoint([0, 0, 0, 0])
    u, st = c.solve([0.3, 0.0, 0.0, 0.0])        # the measured footprint overlaps it
    assert st.status == 8 and np.all(u == 0)
    u, st = c.solve([0.2, 0.0, 0.0, 0.0])        # 0.03 m off it: solved
    assert st.status in (0, 1)


def run_loop(c, x0, steps, fine=10):
    x = np.asarray(x0, float)
    path = [x]
    for _ in range(steps):
        u, st = c.solve(x)
        for _ in range(fine):
            x = c.plant_step(x, u, dt=c.dt / fine, substeps=4)
            path.append(x)
    return np.array(path)


def clearance(path, obstacles):
    polys = [shapely.Polygon(o) for o in obstacles]
    return min(min(outline(x).distance(p) for p in polys) for x in path)


def test_parked_cars_are_never_touched_where_the_blind_controller_drives_through(parking):
    """From the lane behind the slot (start (-0.3, 0.22)): the blind controller (no
    obstacles set) cuts through the car behind the slot; with the obstacles set the outline
    keeps off every parked car and the kerb at every plant substep."""
    from nhmpc_codegen.run.controller import Controller
    sc = scene()
    c = Controller(parking)
    c.set_setpoint(sc["goal"])
    blind = run_loop(c, [-0.3, 0.22, 0, 0], 40)
    assert clearance(blind, sc["obstacles"]) == 0.0          # it overlaps a parked car
    c.reset()
    c.set_obstacles(sc["obstacles"])
    seen = run_loop(c, [-0.3, 0.22, 0, 0], 40)
    assert clearance(seen, sc["obstacles"]) > 0.0
    assert np.max(np.abs(seen[-1][:2] - seen[0][:2])) > 0.1  # and it does move


def test_a_site_frame_1e9_m_away_keeps_the_same_geometry(parking):
    """The setpoint and obstacle tests of above with everything translated by (1e9, -2e9) m,
    where a coordinate is rounded to 2.4e-7: the same answers to the millimetre (the rows
    and checks see only differences to the setpoint's position)."""
    from nhmpc_codegen.run.controller import Controller
    off = np.array([1e9, -2e9])
    c = Controller(parking)
    c.set_setpoint([off[0], off[1], 0, 0])
    c.set_obstacles([(np.array([[0.5, -0.1], [0.7, -0.1], [0.7, 0.1], [0.5, 0.1]]) + off).tolist()])
    with pytest.raises(ValueError):
        c.set_setpoint([off[0] + 0.5 - 0.27 - 0.005, off[1], 0, 0])
    c.set_setpoint([off[0] + 0.5 - 0.27 - 0.012, off[1], 0, 0])
    c.set_setpoint([off[0], off[1], 0, 0])
    u, st = c.solve([off[0] + 0.3, off[1], 0.0, 0.0])
    assert st.status == 8 and np.all(u == 0)
    u, st = c.solve([off[0] + 0.2, off[1], 0.0, 0.0])
    assert st.status not in (5, 7, 8)          # accepted: solved (the step itself may fail)
