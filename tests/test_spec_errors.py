"""Bad specs: exit code 2, one line `error: <field path>: <message>`, nothing written."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
CAR = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())


def run_gen(tmp_path, spec_text: str):
    spec = tmp_path / "vehicle.yaml"
    spec.write_text(spec_text)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out),
                           "--derive-only"], capture_output=True, text=True, timeout=300)
    return proc, out


def car_with(**changes):
    data = yaml.safe_load(yaml.safe_dump(CAR))
    for key, value in changes.items():
        node = data
        parts = key.split("__")
        for p in parts[:-1]:
            node = node[p]
        if value is None:
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = value
    return yaml.safe_dump(data)


CASES = {
    "uncontrollable": (yaml.safe_dump({
        "name": "stuck", "states": ["x", "y", "theta"], "inputs": ["v", "w"],
        "vector_fields": {"v": [1, 0, 0], "w": [0, 1, 0]}, "input_bounds": {"v": [-1, 1], "w": [-1, 1]}}),
        "error: vector_fields: system is not controllable (rank of the Lie algebra at the setpoint is 2 < 3)"),
    "unknown_symbol": (car_with(vector_fields__v=["cos(theta)*cos(phi)", "k*sin(theta)", "sin(phi)/l", 0]),
                       "error: vector_fields.v[1]: unknown symbol 'k'"),
    "import": (car_with(vector_fields__v=["__import__('os').system('touch PWNED')", 0, 0, 0]),
               "error: vector_fields.v[0]: unknown function '__import__'"),
    "attribute": (car_with(vector_fields__omega=[0, 0, 0, "theta.__class__"]),
                  "error: vector_fields.omega[3]: attribute access '.__class__' is not allowed"),
    "dimension": (car_with(vector_fields__omega=[0, 0, 1]),
                  "error: vector_fields.omega: expected 4 entries (one per state), got 3"),
    "bounds": (car_with(input_bounds={"v": [1, -1], "omega": [-1, 1]}),
               "error: input_bounds.v: lower bound 1 must be < upper bound -1"),
    "sampling_time": (car_with(mpc={"sampling_time": 0, "horizon": 60, "substeps": 4}),
                      "error: mpc.sampling_time: must be > 0, got 0"),
    "missing": (car_with(states=None), "error: states: required field is missing"),
    "unknown_field": (car_with(colour="red"), "error: colour: unknown field"),
    "yaml_syntax": ("name: car\nstates: [x, y\n", "error: yaml: line"),
    "c_keyword": (car_with(name="double"), "error: name: 'double' is a C keyword"),
    "weights": (car_with(cost={"state_weights": [1, 0, 1, 1]}), "error: cost.state_weights[1]: must be > 0"),
    "setpoint_len": (car_with(setpoint=[0, 0]), "error: setpoint: expected 4 entries"),
    # the footprint (issue 34): a simple polygon of >= 3 finite vertices, placed by drawing
    "footprint_vertices": (car_with(footprint__body=[[0, 0], [0.2, 0]]),
                           "error: footprint.body: expected at least 3 vertices [x, y], got 2"),
    "footprint_crossing": (car_with(footprint__body=[[0, 0], [0.2, 0.1], [0.2, 0], [0, 0.1]]),
                           "error: footprint.body: not a simple polygon: self-intersection at "
                           "(0.1, 0.05)"),
    "footprint_infinite": (car_with(footprint__body=[[0, 0], [0.2, 0], [float("inf"), 0.1]]),
                           "error: footprint.body[2][0]: must be finite, got inf"),
    "footprint_vertex": (car_with(footprint__body=[[0, 0], [0.2, 0], [0.1]]),
                         "error: footprint.body[2]: expected a vertex [x, y]"),
    "footprint_margin": (car_with(footprint__margin=-0.01),
                         "error: footprint.margin: must be >= 0, got -0.01"),
    "footprint_trailers": (car_with(footprint__trailers=[[[0, 0], [0.1, 0], [0.1, 0.1]]]),
                           "error: footprint.trailers: expected 0 outlines (one per "
                           "drawing.trailers entry), got 1"),
    "footprint_no_drawing": (car_with(drawing=None),
                             "error: footprint: needs drawing (the outlines are placed about "
                             "drawing.position along drawing.heading)"),
    "footprint_no_heading": (car_with(drawing={"position": ["x", "y"]}),
                             "error: footprint: needs drawing.heading"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_spec_gives_one_error_line_and_exit_2(tmp_path, case):
    text, expected = CASES[case]
    proc, out = run_gen(tmp_path, text)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(expected), lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    assert not (tmp_path / "PWNED").exists() and not Path("PWNED").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["vehicle.yaml"]


def test_failed_run_leaves_existing_output_untouched(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    proc, _ = run_gen(tmp_path, car_with(mpc={"sampling_time": -1}))
    assert proc.returncode == 2
    assert (out / "keep.txt").read_text() == "old"
