"""The route around the obstacles (issue 34, item 4; c_runtime/nh_route.c): after
set_obstacles and set_setpoint, Controller.prepare / <name>_prepare searches the vehicle's
own motion primitives (hybrid A* on G(x), no malloc) for a route to the goal, and every later
solve steers to the pose a few nodes ahead on it.  Checked independently of the code: every
route state's outline, grown by the margin, is off every obstacle (shapely), inside the
steering limit, and the route ends near the goal; from the lane in front of the slot of the
parallel-parking scene the car parks with the route where it stalls without one, and its
outline never touches a parked car or the kerb at any plant substep.  Real SymPy derivation,
generated C compiled by gcc, cffi calls."""
from __future__ import annotations

import numpy as np
import pytest
import shapely

from test_obstacles import clearance, outline, parking, scene  # noqa: F401

FAST = ("test_the_route_keeps_the_grown_outline_off_the_obstacles_and_ends_at_the_goal",
        "test_a_new_setpoint_drops_the_route_and_get_setpoint_is_the_goal",
        "test_the_route_goes_round_a_row_of_slots_to_a_start_behind_it")
MARGIN = 0.01            # the example's footprint margin
STEER = 0.75             # |phi| <= 0.75 (state_bounds)


def test_the_route_keeps_the_grown_outline_off_the_obstacles_and_ends_at_the_goal(parking):
    from nhmpc_codegen.run.controller import Controller
    sc = scene()
    c = Controller(parking)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    x0 = np.array([0.5, 0.22, 0.0, 0.0])
    c.prepare(x0, 10.0)
    r = c.route()
    assert len(r) >= 10                                   # a manoeuvre, not a straight line
    # searched from the goal back: it ends at the goal; it begins within a cell (0.0225 m) of
    # x0, and the rest of it (from the progress prepare's solve made) within two primitives
    assert np.max(np.abs(r[-1] - sc["goal"])) <= 1e-12
    assert np.hypot(*(r[0][:2] - x0[:2])) <= 0.0225 + 2 * 0.045 and abs(r[0][2] - x0[2]) <= 0.3
    polys = [shapely.Polygon(o) for o in sc["obstacles"]]
    for x in r[:-1]:                                      # the goal itself may be closer
        assert min(outline(x).distance(p) for p in polys) >= MARGIN
    assert np.all(np.abs(r[:, 3]) < STEER)
    # consecutive nodes one sampling interval apart: at most |v| dt = 0.045 m
    assert np.max(np.hypot(*np.diff(r[:, :2], axis=0).T)) <= 0.18 * 0.25 + 1e-9
    # it reverses into the slot: the route's x goes back and forth at least once
    dx = np.diff(r[:, 0])
    assert (dx > 1e-6).any() and (dx < -1e-6).any()


def test_the_route_goes_round_a_row_of_slots_to_a_start_behind_it(parking):
    """TPCAP case 09 (bench/tpcap/scenes): an angled slot between two blocks of slots, the
    start beside the second block, 1.4 m away; the straight line from the slot to the start
    crosses the block.  With the straight distance alone as the heuristic the search filled
    200000 nodes in front of the block and found nothing; with the distance around the
    obstacles (nh_route_field) it finds a route: every node's outline, grown by the margin,
    off both blocks, within the steering limit, beginning within a cell (and 0.15 rad of
    heading and steering) of the start and ending at the goal."""
    from nhmpc_codegen.run.controller import Controller
    from test_obstacles import ROOT
    import yaml
    sc = yaml.safe_load((ROOT / "bench" / "tpcap" / "scenes" / "case09.yaml").read_text())
    c = Controller(parking)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    c.prepare(sc["start"], 10.0)
    r = c.route()
    c.close()
    assert len(r) >= 20
    x0, goal = np.array(sc["start"]), np.array(sc["goal"])
    assert np.max(np.abs(r[-1] - goal)) <= 1e-12
    # prepare's first solve may have moved the progress on by a node or two (0.045 m each)
    assert np.hypot(*(r[0][:2] - x0[:2])) <= 0.0225 + 2 * 0.045
    assert abs(r[0][2] - x0[2]) <= 0.15 + 0.1 and abs(r[0][3] - x0[3]) <= 0.15 + 2 * 0.125
    polys = [shapely.Polygon(o) for o in sc["obstacles"]]
    for x in r[:-1]:
        assert min(outline(x).distance(p) for p in polys) >= MARGIN
    assert np.all(np.abs(r[:, 3]) < STEER)
    # round the block: the route leaves the straight segment from the goal to the start
    a, e = goal[:2], (x0[:2] - goal[:2]) / np.linalg.norm(x0[:2] - goal[:2])
    off = np.abs((r[:, 0] - a[0]) * e[1] - (r[:, 1] - a[1]) * e[0])
    assert off.max() > 0.1


def test_a_new_setpoint_drops_the_route_and_get_setpoint_is_the_goal(parking):
    from nhmpc_codegen.run.controller import Controller
    sc = scene()
    c = Controller(parking)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    x0 = [0.5, 0.22, 0.0, 0.0]
    c.prepare(x0, 10.0)
    assert len(c.route()) > 0
    u, st = c.solve(x0)
    assert not np.allclose(st.setpoint, sc["goal"])       # steered to a pose on the route
    d = c._ffi.new("double[]", 4)
    getattr(c._lib, f"{c.name}_get_setpoint")(c._h, d)
    assert np.allclose(list(d), sc["goal"])               # the user's setpoint is the goal
    c.set_setpoint([0.01, 0.0, 0.0, 0.0])
    assert len(c.route()) == 0


@pytest.mark.parametrize("start", [(-0.3, 0.22), (0.5, 0.22), (0.8, 0.22), (1.0, 0.3), (0.0, 0.16)])
def test_with_the_route_the_car_parks_from_the_lane_where_it_stalls_without(parking, start):
    """The scene's lane starts, heading 0 (issue 34: from 3 of 4 the car stalled behind the
    front car for good), as nhmpc-sim --scene runs them (run/sim.py: 40 plant substeps per
    sample, prepare with a 10 s budget).  Without the route (no prepare) the controller
    stalls; with it the car parks to 1e-3 within 40 s, the outline off the cars and the kerb
    at every plant substep."""
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    sc = scene()
    x0 = [start[0], start[1], 0.0, 0.0]
    loops = {}
    for name, budget in (("without", 0.0), ("with_route", 10.0)):   # each a fresh controller
        c = Controller(parking)
        c.set_setpoint(sc["goal"])
        c.set_obstacles(sc["obstacles"])
        loops[name] = simulate(c, x0, 40.0, budget=budget)
        c.close()
    without, with_route = loops["without"], loops["with_route"]
    assert np.max(np.abs(without["x"][-1] - sc["goal"])) > 0.1
    assert np.max(np.abs(with_route["x"][-1] - sc["goal"])) <= 1e-3
    assert clearance(with_route["x_fine"], sc["obstacles"]) > 0.0
    assert clearance(without["x_fine"], sc["obstacles"]) > 0.0
