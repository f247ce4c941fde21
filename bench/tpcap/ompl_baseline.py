"""A public baseline for the route search of issue 34: OMPL on Reeds-Shepp curves, TPCAP's 20 cases.

    python -m bench.tpcap.ompl_baseline [--time 10] [--margin 0.0043] [--only 07,09]
                                        [--planner rrtconnect|rrtstar|bitstar]

Our own route search (hybrid A* over motion primitives, docs/parking.md) finds no route for
cases 07 and 09 at the footprint and margin the controller keeps.  This asks whether a
standard sampling-based planner does: OMPL's RRTConnect (or RRT*, BIT*) on
ompl.base.ReedsSheppStateSpace with the car's minimum turning radius R = l / tan(phi_max),
a pose valid when the car's footprint (examples/kinematic_car_parking.yaml, footprint.body,
about the rear axle) is at least --margin from every obstacle of the scene (default 0.0043 m:
the bench's footprint margin 0.002 plus the controller's intersample allowance 0.00227, what
our own search keeps).  Motions are checked every ~5 mm; an exact solution is simplified
(PathSimplifier, 1 s) and interpolated every ~1 mm, where the minimum clearance is measured
again with shapely (no margin) as a check of the planner's collision checking.

Columns: solved (exact solutions only), time to the first solution, path length (the sum of
the simplified path's Reeds-Shepp lengths), direction changes (sign changes of the driving
direction along the interpolated path, legs shorter than 1 mm ignored), minimum clearance
along it, and the clearance of the start and goal poses themselves (a pose closer than the
margin cannot be planned from or to).  Scenes are shifted so the start is at the origin (cases
13-15 are in a site frame, ~3e8 m out); nothing else changes.  OMPL's RNG is seeded once
(seed 1), so a run is repeatable for the same command line (the cases run in order and share
the seed's stream); RRTConnect stops at its first solution, RRT* and BIT* use the whole
--time.  Prints a Markdown table to stdout; writes no files.
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import shapely
import yaml
from ompl import base as ob, geometric as og, util as ou

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "bench" / "tpcap" / "scenes"
SPEC = ROOT / "examples" / "kinematic_car_parking.yaml"
CHECK_STEP = 0.005    # m between the validity-checked states of a motion
DENSE_STEP = 0.001    # m between the states of the interpolated path
MIN_LEG = 0.001       # m: a shorter leg between two reversals is not counted
SLICE = 0.1           # s: RRT* and BIT* are resumed after each slice (see plan())
PLANNERS = {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar, "bitstar": og.BITstar}


def car() -> tuple[np.ndarray, float]:
    """The footprint (k, 2) in the body frame about the rear axle, and the minimum turning radius."""
    spec = yaml.safe_load(SPEC.read_text(encoding="utf-8"))
    phi_max = min(abs(b) for b in spec["state_bounds"]["phi"])
    return np.array(spec["footprint"]["body"], float), spec["parameters"]["l"] / math.tan(phi_max)


def footprints(body: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """The footprint polygons at poses (n, 3) of x, y, theta."""
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    x = poses[:, 0:1] + c * body[:, 0] - s * body[:, 1]
    y = poses[:, 1:2] + s * body[:, 0] + c * body[:, 1]
    return shapely.polygons(np.stack([x, y], axis=-1))


def direction_changes(poses: np.ndarray) -> int:
    """Reversals of the driving direction along densely interpolated poses (legs < MIN_LEG ignored)."""
    d = np.diff(poses[:, :2], axis=0)
    signed = d[:, 0] * np.cos(poses[:-1, 2]) + d[:, 1] * np.sin(poses[:-1, 2])
    legs = []                                   # [sign, length] of runs of one direction
    for v in signed:
        if v == 0.0:
            continue
        if legs and (v > 0) == (legs[-1][0] > 0):
            legs[-1][1] += abs(v)
        else:
            legs.append([v, abs(v)])
    signs = [sg > 0 for sg, length in legs if length >= MIN_LEG]
    return sum(a != b for a, b in zip(signs, signs[1:]))


def plan(name: str, body: np.ndarray, radius: float, args) -> dict:
    scene = yaml.safe_load((SCENES / f"{name}.yaml").read_text(encoding="utf-8"))
    origin = np.array(scene["start"][:2], float)
    start = np.array(scene["start"][:3], float) - [*origin, 0.0]
    goal = np.array(scene["goal"][:3], float) - [*origin, 0.0]
    polygons = [np.array(p, float) - origin for p in scene["obstacles"]]
    obstacles = shapely.union_all([shapely.Polygon(p) for p in polygons])
    shapely.prepare(obstacles)
    clearance = lambda poses: shapely.distance(footprints(body, poses), obstacles)
    start_clear, goal_clear = clearance(np.array([start, goal]))

    space = ob.ReedsSheppStateSpace(radius)
    points = np.vstack([start[:2], goal[:2], *polygons])
    bounds = ob.RealVectorBounds(2)
    for i in range(2):
        bounds.setLow(i, points[:, i].min() - 0.5)
        bounds.setHigh(i, points[:, i].max() + 0.5)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)

    def valid(state) -> bool:
        c, s = math.cos(state.getYaw()), math.sin(state.getYaw())
        xy = body @ np.array([[c, s], [-s, c]]) + (state.getX(), state.getY())
        return not shapely.dwithin(shapely.polygons(xy), obstacles, args.margin)

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(CHECK_STEP / space.getMaximumExtent())
    ss.setPlanner(PLANNERS[args.planner](si))
    states = []
    for pose in (start, goal):
        st = space.allocState()
        st.setX(pose[0]); st.setY(pose[1])
        st.setYaw(math.remainder(pose[2], 2 * math.pi))   # SO2's bounds: [-pi, pi]
        states.append(st)
    ss.setStartAndGoalStates(*states)

    # RRTConnect returns at its first solution.  RRT* and BIT* keep improving until the time
    # is up and report to the problem definition only when solve() returns (the binding does
    # not take an intermediate-solution callback), so they run in slices of SLICE s, resumed.
    t0, first = time.perf_counter(), None
    while (left := args.time - (time.perf_counter() - t0)) > 0:
        status = ss.solve(left if args.planner == "rrtconnect" else min(SLICE, left))
        if first is None and ss.haveExactSolutionPath():
            first = time.perf_counter() - t0
        if args.planner == "rrtconnect":
            break
    row = dict(case=name, solved=ss.haveExactSolutionPath(), status=str(status),
               start_clear=start_clear, goal_clear=goal_clear, first=first)
    if not row["solved"]:
        return row
    ss.simplifySolution(1.0)
    path = ss.getSolutionPath()
    row["length"] = path.length()
    path.interpolate(max(2, math.ceil(row["length"] / DENSE_STEP) + 1))
    poses = np.array([[s.getX(), s.getY(), s.getYaw()] for s in path.getStates()])
    row["reversals"] = direction_changes(poses)
    row["min_clear"] = clearance(poses).min()
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--time", type=float, default=10.0, help="planning time per case (s)")
    ap.add_argument("--margin", type=float, default=0.0043, help="footprint-obstacle distance (m)")
    ap.add_argument("--only", default="", help="cases, e.g. 07,09 (default: all 20)")
    ap.add_argument("--planner", choices=PLANNERS, default="rrtconnect")
    args = ap.parse_args()
    names = [f"case{int(n):02d}" for n in args.only.split(",")] if args.only else \
        [p.stem for p in sorted(SCENES.glob("case*.yaml"))]
    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(1)
    body, radius = car()

    print(f"<!-- python -m bench.tpcap.ompl_baseline --time {args.time:g} --margin {args.margin:g}"
          f"{' --only ' + args.only if args.only else ''} --planner {args.planner}"
          f" (ompl ReedsSheppStateSpace, R = {radius:.4f} m, seed 1) -->")
    print("| case | solved | first solution (s) | path (m) | direction changes "
          "| min clearance (m) | start / goal clearance (m) |")
    print("|---|---|---|---|---|---|---|")
    solved = 0
    for name in names:
        r = plan(name, body, radius, args)
        ends = f"{r['start_clear']:.4f} / {r['goal_clear']:.4f}"
        if r["solved"]:
            solved += 1
            print(f"| {name} | yes | {r['first']:.2f} | {r['length']:.3f} | {r['reversals']} "
                  f"| {r['min_clear']:.4f} | {ends} |", flush=True)
        else:
            print(f"| {name} | no ({r['status']}) | — | — | — | — | {ends} |", flush=True)
    print(f"\nsolved {solved}/{len(names)}")


if __name__ == "__main__":
    main()
