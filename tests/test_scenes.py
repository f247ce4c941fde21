"""Scenes (issue 34, item 6): nhmpc-sim --scene runs a start, a goal and polygon obstacles and
reports the footprint's clearance at every plant substep; nhmpc-study --scenes runs a folder
of them on Dask; bad scene files are refused in one line naming the field (exit 2, nothing
written).  The controller does not see the obstacles: the shipped parallel-parking scene's
car drives through the front car, which these tests pin as the baseline."""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
import yaml

# the fast tier: all but the study on a cluster the test starts (its workers' start-up alone
# takes ~20 s on the shared machine)
FAST = (
    "test_parallel_parking_scene_drives_through_the_front_car",
    "test_clear_scene_parks_without_overlap",
    "test_bad_scene_files_give_one_line_and_exit_2",
    "test_scene_flags_and_a_controller_without_footprint",
    "test_scenes_study_refuses_a_bad_file_before_starting",
    "test_tpcap_cases_convert_to_the_shipped_scenes",
    "test_path_length_and_direction_changes_of_a_three_point_turn",
)
ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "scenes" / "parallel_parking.yaml"
FIXED = ROOT / "generated" / "kinematic_car"      # controller.json only (not built here)
# the car's footprint (examples/kinematic_car.yaml), written out independently of the code
BODY = np.array([[-0.065, -0.07], [0.27, -0.07], [0.27, 0.07], [-0.065, 0.07]])
CLEAR = {"start": [0, 0.2, 0, 0], "goal": [0, 0, 0, 0], "duration": 12,
         "obstacles": [[[-0.5, 0.6], [0.5, 0.6], [0.5, 0.7], [-0.5, 0.7]]]}


@pytest.fixture(scope="module")
def car_rt(tmp_path_factory):
    """The car with setpoint: runtime, built as test_runtime_setpoint builds it (the same C,
    so a compiler cache replays it)."""
    from test_closed_loop import MAX_TIME, build
    from test_runtime_setpoint import runtime_design, spec_with
    spec = spec_with("kinematic_car", "runtime")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=MAX_TIME))
    out = tmp_path_factory.mktemp("car_rt_scenes")
    build(spec, runtime_design("kinematic_car").cost, out)
    return out


def sim(*args):
    return subprocess.run([sys.executable, "-m", "nhmpc_codegen.run.sim", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def number(pattern, text) -> float:
    m = re.search(pattern, text)
    assert m, (pattern, text)
    return float(m.group(1))


def body_at(x, y, th) -> shapely.Polygon:
    c, s = math.cos(th), math.sin(th)
    return shapely.Polygon([(x + c * a - s * b, y + s * a + c * b) for a, b in BODY])


def rows(path):
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def test_parallel_parking_scene_drives_through_the_front_car(car_rt, tmp_path):
    """The shipped scene's first 3 s: the car, blind to the obstacles, hits the front car
    within the first second and is not parked; the figure is written.  At the start the
    body [0.435, 0.77] x [0.15, 0.29] is 0.15 - 0.07 = 0.08 m above the front car."""
    png, out_csv = tmp_path / "scene.png", tmp_path / "scene.csv"
    r = sim(car_rt, "--scene", SCENE, "--duration", 3, "--plot", png, "--csv", out_csv)
    assert r.returncode == 0, r.stderr
    assert "scene parallel_parking: 3 obstacles" in r.stdout
    assert number(r"clearance: minimum (\S+) m", r.stdout) == 0.0
    first = number(r"first overlap at t = (\S+) s", r.stdout)
    assert 0.0 < first < 1.0
    assert "parked: no" in r.stdout and "does not see the obstacles" in r.stdout
    assert png.stat().st_size > 10_000
    x0 = rows(out_csv)[0]
    front = shapely.Polygon([(0.355, -0.07), (0.685, -0.07), (0.685, 0.07), (0.355, 0.07)])
    assert body_at(x0["x"], x0["y"], x0["theta"]).distance(front) == pytest.approx(0.08, abs=1e-12)


def test_clear_scene_parks_without_overlap(car_rt, tmp_path):
    """An obstacle 0.6 m above the goal: parked, no overlap, and the minimum clearance over
    the substeps is positive and at most the one at the samples (computed here from the CSV
    with the footprint written out above)."""
    scene, out_csv = tmp_path / "clear.yaml", tmp_path / "clear.csv"
    scene.write_text(yaml.safe_dump(CLEAR))
    r = sim(car_rt, "--scene", scene, "--csv", out_csv)
    assert r.returncode == 0, r.stderr
    assert "collisions: none (no overlap at any plant substep)" in r.stdout
    assert number(r"parked: yes, within 0.001 of the goal from t = (\S+) s", r.stdout) < 12
    shown = number(r"clearance: minimum (\S+) m", r.stdout)
    wall = shapely.Polygon(CLEAR["obstacles"][0])
    at_samples = min(body_at(k["x"], k["y"], k["theta"]).distance(wall) for k in rows(out_csv))
    assert 0.0 < shown <= at_samples * (1 + 1e-3)
    assert at_samples < 0.6 - 0.07 + 1e-9        # the goal's body top is 0.53 m below it


def _bad(tmp_path, text):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    return p


GOOD = yaml.safe_load(SCENE.read_text())


def _with(**changes):
    d = dict(GOOD)
    for k, v in changes.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    return yaml.safe_dump(d)


BAD = {
    "unknown": (_with(colour="red"),
                "colour: unknown field (allowed: description, start, goal, obstacles, duration)"),
    "no_start": (_with(start=None), "start: required field is missing"),
    "start_length": (_with(start=[0, 0.2, 0]),
                     "start: expected 4 numbers (x, y, theta, phi), got 3"),
    "start_text": (_with(start=[0, "y0", 0, 0]), "start[1]: unknown symbol 'y0'"),
    "obstacle_nan": (_with(obstacles=[[[0, 1], [1, 1], [1, float("nan")]]]),
                     "obstacles[0][2][1]: must be finite, got nan"),
    "obstacle_crossing": (_with(obstacles=GOOD["obstacles"] + [[[2, 2], [3, 3], [3, 2], [2, 3]]]),
                          "obstacles[3]: not a simple polygon: self-intersection at (2.5, 2.5)"),
    "obstacle_vertices": (_with(obstacles=[[[5 + math.cos(a), math.sin(a)]
                                            for a in np.linspace(0, 6, 17)]]),
                          "obstacles[0]: 17 vertices, at most 16"),
    "duration": (_with(duration=-1), "duration: must be a number of seconds > 0, got -1"),
    "fixed_goal": (_with(goal=[0.1, 0, 0, 0]),
                   "goal: this controller's setpoint is fixed at (0, 0, 0, 0); generate it "
                   "with 'setpoint: runtime' to park at another goal"),
    "start_overlaps": (_with(start=[-0.3, 0, 0, 0]),
                       "start: the footprint there overlaps obstacles[0]"),
    "not_mapping": ("- 1\n- 2\n", "expected a mapping with start, goal, obstacles, got list"),
    "yaml": ("start: [0, 0\n", "yaml: not a YAML file at line"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scene_files_give_one_line_and_exit_2(tmp_path, case):
    text, message = BAD[case]
    scene = _bad(tmp_path, text)
    png = tmp_path / "never.png"
    r = sim(FIXED, "--scene", scene, "--plot", png)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"error: {scene}: {message}"), lines[0]
    assert not png.exists()


def test_scene_flags_and_a_controller_without_footprint(tmp_path):
    r = sim(FIXED, "--scene", SCENE, "--x0", "0,0,0,0")
    assert r.returncode == 2
    assert r.stderr.strip() == ("error: --x0: not with --scene (the scene gives the start and "
                                "the goal)")
    bare = tmp_path / "bare"
    bare.mkdir()
    meta = json.loads((FIXED / "controller.json").read_text())
    del meta["footprint"]
    (bare / "controller.json").write_text(json.dumps(meta))
    shutil.copy(FIXED / "design.json", bare / "design.json")
    r = sim(bare, "--scene", SCENE)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == (f"error: {bare}: the controller has no footprint to measure "
                                f"clearance with (add footprint: to its spec and generate it "
                                f"again)")


def test_scenes_study_on_a_local_cluster(car_rt, tmp_path):
    """Two scenes on a LocalCluster of two worker processes on 127.0.0.1 that this test
    starts and stops: one row each, the same numbers as nhmpc-sim's for the clear scene."""
    from distributed import LocalCluster
    folder = tmp_path / "scenes"
    folder.mkdir()
    shutil.copy(SCENE, folder / "parallel_parking.yaml")
    (folder / "clear.yaml").write_text(yaml.safe_dump(CLEAR))
    (folder / "notes.txt").write_text("not a scene")
    out = tmp_path / "study"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        r = subprocess.run([sys.executable, "-m", "nhmpc_codegen.study.studies", str(car_rt),
                            "--scenes", str(folder), "--out", str(out),
                            "--scheduler", cluster.scheduler_address],
                           capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "2 scenes, 2 parked, 1 overlapped an obstacle" in r.stdout
    with open(out / "results.csv", newline="") as fh:
        res = {row["scene"]: row for row in csv.DictReader(fh)}
    assert sorted(res) == ["clear", "parallel_parking"]
    assert res["parallel_parking"]["overlap"] == "1" and res["clear"]["overlap"] == "0"
    assert res["parallel_parking"]["parked"] == "1"        # through the front car, blind
    assert 0.0 < float(res["parallel_parking"]["first_overlap_t"]) < 1.0
    assert float(res["parallel_parking"]["min_clearance"]) == 0.0
    solo = sim(car_rt, "--scene", folder / "clear.yaml")
    assert float(res["clear"]["min_clearance"]) == pytest.approx(
        number(r"clearance: minimum (\S+) m", solo.stdout), rel=1e-3)
    summary = (out / "summary.md").read_text()
    assert "parked without any overlap: 1 of 2" in summary
    assert f"scheduler {cluster.scheduler_address}" in summary


def test_scenes_study_refuses_a_bad_file_before_starting(tmp_path):
    folder = tmp_path / "scenes"
    folder.mkdir()
    shutil.copy(SCENE, folder / "a.yaml")
    (folder / "b.yaml").write_text(_with(duration=0))
    out = tmp_path / "study"
    r = subprocess.run([sys.executable, "-m", "nhmpc_codegen.study.studies", str(FIXED),
                        "--scenes", str(folder), "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == (f"error: {folder / 'b.yaml'}: duration: must be a number of "
                                f"seconds > 0, got 0")
    assert not out.exists()


def test_tpcap_cases_convert_to_the_shipped_scenes(tmp_path):
    """bench/tpcap/convert.py: Case1.csv's first numbers (the file itself: -16.0199004975124,
    -13.5074626865672, 0.200398553825878, then 3 obstacles of 4 vertices) scaled by 0.2/2.8;
    a goal heading -3 from a start heading 3 becomes -3 + 2 pi (the same pose); the scene
    files in bench/tpcap/scenes are the converter's output, byte for byte."""
    sys.path.insert(0, str(ROOT))          # bench/ is the checkout's, not installed
    from bench.tpcap.convert import main, read_case, to_scene
    case = read_case(ROOT / "bench" / "tpcap" / "cases" / "Case1.csv")
    assert case["start"] == pytest.approx((-16.0199004975124, -13.5074626865672,
                                           0.200398553825878), abs=0)
    assert [o.shape for o in case["obstacles"]] == [(4, 2)] * 3
    scene = to_scene(case)
    assert scene["start"][:2] == pytest.approx([-16.0199004975124 / 14, -13.5074626865672 / 14],
                                               rel=1e-11)
    assert scene["start"][3] == scene["goal"][3] == 0.0
    turned = to_scene({"start": (0, 0, 3.0), "goal": (1, 0, -3.0), "obstacles": case["obstacles"]})
    assert turned["goal"][2] == pytest.approx(2 * math.pi - 3.0, abs=1e-11)
    assert main(["--out", str(tmp_path)]) == 0
    shipped = ROOT / "bench" / "tpcap" / "scenes"
    names = sorted(p.name for p in shipped.glob("*.yaml"))
    assert len(names) == 20 and names == sorted(p.name for p in tmp_path.glob("*.yaml"))
    for n in names:
        assert (tmp_path / n).read_bytes() == (shipped / n).read_bytes(), n


def test_path_length_and_direction_changes_of_a_three_point_turn():
    """The bench columns path_length and direction_changes (issue 34's bench): a path driven
    0.3 m forward along heading 0, a stop, 0.2 m back, then 0.1 m forward along heading pi/2
    (x, y, theta, phi per substep, written out here), then a 0.4 mm wiggle, is 0.6008 m with
    2 direction changes: legs under 1 mm are not manoeuvres."""
    from nhmpc_codegen.run.footprint import Footprint
    from nhmpc_codegen.run.scene import path_measures
    fp = Footprint(body=np.zeros((3, 2)), trailers=(), margin=0.0, position=("x", "y"),
                   heading="theta", hitches=())
    fwd = [(0.01 * k, 0.0, 0.0, 0.0) for k in range(31)]
    stop = [(0.3, 0.0, 0.0, 0.0)] * 5
    back = [(0.3 - 0.01 * k, 0.0, 0.0, 0.0) for k in range(1, 21)]
    turn = [(0.1, 0.01 * k, math.pi / 2, 0.0) for k in range(1, 11)]
    # then the final approach's wiggle: 0.4 mm back and forth, below the 1 mm legs counted
    wiggle = [(0.1, 0.1 - 0.0002 * k, math.pi / 2, 0.0) for k in (1, 2)] + \
             [(0.1, 0.0996 + 0.0002 * k, math.pi / 2, 0.0) for k in (1, 2)]
    length, changes = path_measures(fp, ("x", "y", "theta", "phi"),
                                    np.array(fwd + stop + back + turn + wiggle))
    assert length == pytest.approx(0.3 + 0.2 + 0.1 + 0.0008, abs=1e-12)
    assert changes == 2
