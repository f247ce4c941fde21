"""Command lines a new user meets: nhmpc-sim's --x0/--setpoint read like the YAML, an
unbuilt controller gets a hint naming make, messages print plain numbers, and a YAML list
split at a comma says so.  Every failure is one line `error: ...`, no traceback."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import SpecError, load_spec, parse_spec

from test_closed_loop import build

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def unicycle_rt(tmp_path_factory):
    """(built OUTDIR, generated-but-unbuilt OUTDIR) of the run-time-setpoint unicycle."""
    spec = load_spec(EXAMPLES / "unicycle_runtime.yaml")
    cost = derive(spec).cost
    built, unbuilt = tmp_path_factory.mktemp("rt_built"), tmp_path_factory.mktemp("rt_unbuilt")
    build(spec, cost, built)
    generate(spec, cost, unbuilt)
    return built, unbuilt


def sim(*args):
    return subprocess.run([sys.executable, "-m", "nhmpc_codegen.run.sim", *map(str, args)],
                          capture_output=True, text=True, timeout=300)


def one_error_line(proc) -> str:
    assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    return lines[0]


def test_setpoint_and_x0_take_yaml_expressions(unicycle_rt):
    built, _ = unicycle_rt
    proc = sim(built, "--x0", "0,0,-pi/8", "--setpoint", "0.5,0.3,pi/4", "--duration", "6",
               "--max-time", "10")
    assert proc.returncode == 0, proc.stderr
    dev = [float(ln.split()[-1]) for ln in proc.stdout.splitlines()[2:5]]
    assert max(abs(v) for v in dev) < 0.05, proc.stdout   # it drove to (0.5, 0.3, pi/4)


def test_unbuilt_outdir_names_make(unicycle_rt):
    _, unbuilt = unicycle_rt
    line = one_error_line(sim(unbuilt, "--x0", "0,0,0"))
    assert f"not built: run make -C {unbuilt}" in line, line


@pytest.mark.parametrize("arg, expected", [
    ("__import__('os'),0,0", "error: --setpoint[0]: unknown function '__import__'"),
    ("0.5,theta,0", "error: --setpoint[1]: unknown symbol 'theta'"),
    ("0.5,,0", "error: --setpoint[1]: empty entry"),
    ("0.5,0.3,2**", "error: --setpoint[2]: invalid expression"),
])
def test_bad_setpoint_expressions(unicycle_rt, arg, expected):
    built, _ = unicycle_rt
    assert one_error_line(sim(built, "--x0", "0,0,0", "--setpoint", arg)).startswith(expected)


def test_rejected_setpoint_prints_plain_numbers(unicycle_rt):
    built, _ = unicycle_rt
    line = one_error_line(sim(built, "--x0", "0,0,0", "--setpoint", "3e15,0,pi/2"))
    assert "setpoint [3000000000000000.0, 0.0, 1.5707963267948966] rejected" in line, line
    assert "|d_1| = 3e+15 exceeds 1e+12" in line, line        # and why
    assert "np.float64" not in line


def test_comma_split_yaml_entry_gets_a_quoting_hint():
    car = (EXAMPLES / "kinematic_car.yaml").read_text()
    text = car.replace("sin(phi)/l, 0]", "sin(phi)/l, sin(phi, l)]")
    assert text != car
    with pytest.raises(SpecError) as exc:
        parse_spec(text)
    assert str(exc.value).startswith("vector_fields.v: expected 4 entries (one per state), got 5")
    assert "quote it" in str(exc.value) and '"sin(phi, l)"' in str(exc.value), str(exc.value)
    # quoted, the same entry is read as one expression (and refused for its two arguments)
    data = yaml.safe_load(car)
    data["vector_fields"]["v"][3] = "sin(phi, l)"
    with pytest.raises(SpecError, match=r"vector_fields\.v\[3\]: function 'sin' takes exactly one"):
        parse_spec(yaml.safe_dump(data))


def test_sim_plant_is_the_library_plant(unicycle_rt):
    """simulate() integrates with Controller.plant_step (the generated RK4, bit-identical to
    the C demo's plant): its substeps compose to exactly one call over the whole interval."""
    import numpy as np

    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    built, _ = unicycle_rt
    with Controller(built, max_time=10.0) as c:
        c.set_setpoint([0.5, 0.3, np.pi / 4])
        res = simulate(c, [0.0, 0.0, 0.0], 2 * c.dt)
        x1 = c.plant_step(res["x"][0], res["u"][0], c.dt, 10 * c.substeps)
    assert np.array_equal(res["x"][1], x1)
    assert len(res["x_fine"]) == 1 + 2 * 10 * c.substeps
    assert np.linalg.norm(res["x"][2]) > 1e-3   # it moved
