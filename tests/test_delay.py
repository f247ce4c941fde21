"""Issue 20, input delay: mpc.input_delay in the spec, the runtime's prediction through the
committed inputs, the plant that applies inputs late (nhmpc-sim --delay, the C demo's
--delay), plant parameters other than the controller's (--plant-param).

Real generated C (both backends) through cffi and the demo binary; the closed loops have
the delay in the loop (the plant applies each input one sample late).  No wall-clock
assertions: max_time is generous (test_closed_loop.MAX_TIME).
"""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nhmpc_codegen.derive.expressions import SpecError
from nhmpc_codegen.derive.spec import load_spec, parse_spec
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.plant import ParamPlant
from nhmpc_codegen.run.sim import simulate
from test_closed_loop import DEG, EXAMPLES, MAX_TIME, build, design_cost, make_spec

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_input_delay_spec_errors',
    'test_input_delay_accepted_up_to_four_samples',
    'test_input_delay_error_through_the_cli',
    'test_zero_delay_generates_exactly_todays_files',
    'test_prediction_through_the_committed_inputs',
    'test_delayed_plant_semantics',
    'test_one_sample_delay_compensated[kinematic_car-riccati]',
    'test_param_plant_is_the_model_when_unchanged',
)

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
CAR = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())


def car_text(**mpc) -> str:
    data = yaml.safe_load(yaml.safe_dump(CAR))
    data["mpc"].update(mpc)
    return yaml.safe_dump(data)


# ------------------------------------------------------------------------ spec errors
@pytest.mark.parametrize("value,message", [
    (-0.1, "mpc.input_delay: must be >= 0"),
    (float("inf"), "mpc.input_delay: must be finite"),
    (float("nan"), "mpc.input_delay: must be finite"),
    (1.25, "mpc.input_delay: must be <= 4 sampling times (1 s), got 1.25"),
    ("0.25", "mpc.input_delay: expected a number"),
])
def test_input_delay_spec_errors(value, message):
    with pytest.raises(SpecError) as e:
        parse_spec(car_text(input_delay=value))
    assert str(e.value).startswith(message), str(e.value)


def test_input_delay_accepted_up_to_four_samples():
    assert parse_spec(car_text(input_delay=1.0)).mpc.input_delay == 1.0
    assert parse_spec(car_text(input_delay=0)).mpc.input_delay == 0.0
    assert load_spec(EXAMPLES / "kinematic_car.yaml").mpc.input_delay == 0.0


def test_input_delay_error_through_the_cli(tmp_path):
    spec = tmp_path / "car.yaml"
    spec.write_text(car_text(input_delay=-0.25))
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == ["error: mpc.input_delay: must be >= 0, got -0.25"]
    assert not out.exists()


def test_zero_delay_generates_exactly_todays_files(tmp_path):
    """input_delay: 0 written out is the same controller as no input_delay: generated/."""
    from nhmpc_codegen.cli import generate_outdir
    from test_generated import controller_files
    spec = tmp_path / "kinematic_car.yaml"
    spec.write_text(car_text(input_delay=0.0))
    generate_outdir(spec, tmp_path / "out")
    fresh = controller_files(tmp_path / "out")
    old = controller_files(ROOT / "generated" / "kinematic_car")
    assert fresh == old


# ------------------------------------------------------------------------ builds
_BUILT: dict = {}


def built(tmp_path_factory, name: str, backend: str, delay: float) -> Path:
    key = (name, backend, delay)
    if key not in _BUILT:
        spec = make_spec(name, "tailored", backend)
        spec = dataclasses.replace(spec, mpc=dataclasses.replace(spec.mpc, input_delay=delay))
        out = tmp_path_factory.mktemp(f"delay_{name}_{backend}")
        log = build(spec, design_cost(spec), out)
        assert "warning" not in log.lower(), log
        _BUILT[key] = out
    return _BUILT[key]


# ------------------------------------------------------------------------ the prediction
def car_rk4(x, u, dt, m, l=0.2):
    """RK4 of the car's x' = G(x) u (examples/kinematic_car.yaml, written out here)."""
    def f(x):
        th, ph = x[2], x[3]
        return np.array([math.cos(th) * math.cos(ph) * u[0], math.sin(th) * math.cos(ph) * u[0],
                         math.sin(ph) / l * u[0], u[1]])
    h = dt / m
    x = np.array(x, float)
    for _ in range(m):
        k1 = f(x)
        k2 = f(x + h / 2 * k1)
        k3 = f(x + h / 2 * k2)
        k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


F = 0.35 - 0.25     # the fraction of a 0.35 s delay, as the runtime computes it


def test_prediction_through_the_committed_inputs(tmp_path_factory):
    """input_delay 0.35 s = 1 dt + 0.1 s: each solve starts from x carried through the rest
    (0.1 s) of the input committed two solves ago and the whole last one (RK4 with 4 substeps
    per dt, 2 for the 0.1 s), and plan_x starts there; the first solve has nothing committed."""
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.35)
    with Controller(out, max_time=MAX_TIME) as c:
        assert c.input_delay == 0.35
        x = np.array([0.0, 0.2, 0.0, 0.0])
        us = []
        for k in range(6):
            u, st = c.solve(x)
            if k == 0:
                expect = x
            else:
                u2 = us[-2] if k >= 2 else np.zeros(2)
                expect = c.plant_step(c.plant_step(x, u2, F, 2), us[-1], 0.25, 4)
                np.testing.assert_allclose(st.x_pred, car_rk4(car_rk4(x, u2, F, 2), us[-1], 0.25, 4),
                                           rtol=0, atol=1e-12)
                assert np.max(np.abs(st.x_pred - x)) > 1e-3   # the prediction moved it
            np.testing.assert_array_equal(st.x_pred, expect)
            np.testing.assert_array_equal(st.plan_x[0], expect)
            assert st.status <= 1
            us.append(u)
            x = x + np.array([0.01, -0.005, 0.02, 0.01])   # any next measurement


def test_delayed_plant_semantics(tmp_path_factory):
    """nhmpc-sim's plant with --delay 0.35: over [t_k, t_k + 0.1) it applies u_{k-2}, then
    u_{k-1} (40 plant substeps per dt: 16 and 24), inputs before the first are 0; and the C
    demo's --delay plant gives the same closed loop bit for bit."""
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.35)
    with Controller(out, max_time=MAX_TIME) as c:
        res = simulate(c, [0, 0.2, 0, 0], 2.0, plant_delay=0.35)
        X, U = res["x"], res["u"]
        for k in range(len(X) - 1):
            ua = U[k - 2] if k >= 2 else np.zeros(2)
            ub = U[k - 1] if k >= 1 else np.zeros(2)
            xm = X[k]
            for _ in range(16):
                xm = c.plant_step(xm, ua, F / 16, 1)
            for _ in range(24):
                xm = c.plant_step(xm, ub, (0.25 - F) / 24, 1)
            np.testing.assert_array_equal(X[k + 1], xm)
    np.testing.assert_array_equal(X[:2], [[0, 0.2, 0, 0]] * 2)   # nothing acts before 0.35 s
    demo = subprocess.run([str(out / "kinematic_car_demo"), "--budget", "0", "--max-time",
                           str(MAX_TIME), "--delay", "0.35", "0,0.2,0,0", str(len(X))],
                          capture_output=True, text=True, timeout=300)
    assert demo.returncode == 0, demo.stderr
    rows = np.array([[float(v) for v in line.split(",")[1:7]]
                     for line in demo.stdout.strip().splitlines()[1:]])
    np.testing.assert_array_equal(rows[:, :4], X)
    np.testing.assert_array_equal(rows[:, 4:6], U)
    for bad in ("-0.1", "1.5", "x"):
        p = subprocess.run([str(out / "kinematic_car_demo"), "--delay", bad, "0,0.2,0,0", "2"],
                           capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and p.stdout == ""
        assert p.stderr.splitlines() == [f"error: --delay: '{bad}' is not a number of seconds "
                                         "in [0, 4 DT]"], p.stderr


# ------------------------------------------------------------------------ closed loops
# the paper's end-state thresholds of the seed scenarios (test_closed_loop.py), reached here
# 5 s later: with one sample of input delay in the loop
def car_ok(xf):
    return abs(xf[1]) <= 1e-6 and abs(xf[2]) <= 0.01 * DEG


def one_trailer_ok(xf):
    return (abs(xf[0]) <= 0.2e-3 and abs(xf[1]) <= 0.5e-3 and abs(xf[2]) <= 2 * DEG
            and abs(xf[3]) <= 0.5 * DEG)


def two_trailers_ok(xf):
    return abs(xf[1]) <= 0.2e-3 and abs(xf[3]) <= 0.03 * DEG and abs(xf[4]) <= 0.002 * DEG


SEEDS = [("kinematic_car", [0, 0.2, 0, 0], 20.0, car_ok),
         ("one_trailer", [0, 0.3, 0, 0], 25.0, one_trailer_ok),
         ("two_trailers", [-0.4, 0.2, 0, 0, 0], 20.0, two_trailers_ok)]


@pytest.mark.parametrize("backend", ["riccati", "ipopt"])
@pytest.mark.parametrize("name,x0,duration,ok", SEEDS, ids=[s[0] for s in SEEDS])
def test_one_sample_delay_compensated(tmp_path_factory, backend, name, x0, duration, ok):
    """mpc.input_delay 0.25 and a plant applying every input one sample (0.25 s) late, no
    noise: the paper's end states, as without delay."""
    out = built(tmp_path_factory, name, backend, 0.25)
    with Controller(out, max_time=MAX_TIME) as c:
        res = simulate(c, x0, duration, plant_delay=0.25)
    assert ok(res["x"][-1]), res["x"][-1]
    if backend == "riccati":   # ipopt: one trailer had one solve cut by max_iter (anytime rule)
        assert np.all(res["status"] <= 1), res["status"]


def test_one_sample_delay_uncompensated_car_fails(tmp_path_factory):
    """The control: the same delayed plant under today's controller (input_delay 0) leaves
    the car far from the paper's end state (measured |theta| 0.48 rad at 20 s)."""
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.0)
    with Controller(out, max_time=MAX_TIME) as c:
        assert c.input_delay == 0.0
        res = simulate(c, [0, 0.2, 0, 0], 20.0, plant_delay=0.25)
    xf = res["x"][-1]
    assert not car_ok(xf)
    assert abs(xf[1]) > 1e-2 or abs(xf[2]) > 1 * DEG, xf


# ------------------------------------------------------------------------ plant parameters
def test_param_plant_is_the_model_when_unchanged(tmp_path_factory):
    """ParamPlant with no change is the controller's own model (to rounding); with l1 changed
    it is another one."""
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.0)
    text = (EXAMPLES / "kinematic_car.yaml").read_text()
    same, longer = ParamPlant(text, {}), ParamPlant(text, {"l": 0.22})
    x, u = np.array([0.1, -0.2, 0.3, 0.4]), np.array([0.5, -0.3])
    with Controller(out, max_time=MAX_TIME) as c:
        np.testing.assert_allclose(same(x, u, 0.01), c.plant_step(x, u, 0.01, 1), rtol=0, atol=1e-15)
    np.testing.assert_allclose(longer(x, u, 0.01), car_rk4(x, u, 0.01, 1, l=0.22), rtol=0, atol=1e-15)
    assert abs(longer(x, u, 0.01)[2] - same(x, u, 0.01)[2]) > 1e-4


def sim_cli(*args):
    return subprocess.run([str(BIN / "nhmpc-sim"), *map(str, args)], capture_output=True,
                          text=True, timeout=600)


def test_sim_cli_delay_and_plant_param(tmp_path_factory, tmp_path):
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.25)
    spec = EXAMPLES / "kinematic_car.yaml"
    p = sim_cli(out, "--x0", "0,0.2,0,0", "--duration", "1", "--budget", "0", "--delay", "0.25",
                "--spec", spec, "--plant-param", "l=0.22", "--csv", tmp_path / "run.csv")
    assert p.returncode == 0, p.stderr
    assert ("plant: inputs applied 0.25 s late (the controller predicts through 0.25 s); "
            "parameters l = 0.22") in p.stdout
    assert (tmp_path / "run.csv").read_text().count("\n") == 6
    for args, message in [
        (("--spec", spec, "--plant-param", "wheelbase=0.22"),
         "error: --plant-param: 'wheelbase' is not a parameter of kinematic_car (parameters: l)"),
        (("--plant-param", "l=0.22"), "error: --plant-param needs --spec SPEC.yaml"),
        (("--spec", spec, "--plant-param", "l=x"), "error: --plant-param.l: unknown symbol 'x'"),
        (("--spec", EXAMPLES / "one_trailer.yaml", "--plant-param", "l1=0.2"),
         "error: --spec: "),
        (("--delay", "-0.25"), "error: --delay must be a number of seconds in [0, 4 sampling"),
        (("--delay", "1.5"), "error: --delay must be a number of seconds in [0, 4 sampling"),
    ]:
        p = sim_cli(out, "--x0", "0,0.2,0,0", "--duration", "1", "--budget", "0", *args)
        assert p.returncode == 2, (args, p.stdout, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(message), (args, p.stderr)
        assert "Traceback" not in p.stderr


def test_study_cli_delay_and_plant_param(tmp_path_factory, tmp_path):
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.25)
    p = subprocess.run([str(BIN / "nhmpc-study"), str(out), "--box", "y=0.1:0.2", "--samples", "1",
                        "--duration", "1", "--workers", "1", "--out", str(tmp_path / "s"),
                        "--delay", "0.25", "--spec", str(EXAMPLES / "kinematic_car.yaml"),
                        "--plant-param", "l=0.22"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "plant: inputs applied 0.25 s late" in (tmp_path / "s" / "summary.md").read_text()
    p = subprocess.run([str(BIN / "nhmpc-study"), str(out), "--box", "y=0.1:0.2", "--samples", "1",
                        "--duration", "1", "--out", str(tmp_path / "t"), "--plant-param", "q=1",
                        "--spec", str(EXAMPLES / "kinematic_car.yaml")],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "error: --plant-param: 'q' is not a parameter of kinematic_car (parameters: l)"]


# ------------------------------------------------------------------------ embedded
def test_delay_controller_on_cortex_m7_and_without_malloc(tmp_path_factory, tmp_path):
    """The delay's ring of committed inputs lives in the handle: <name>.c with input_delay
    still compiles for a Cortex-M7 warning-free with no data or bss, and create_in + 20
    solves allocate nothing (test_backends.py's checks, on this build)."""
    from test_backends import CREATE_IN_DRIVER, M7
    out = built(tmp_path_factory, "kinematic_car", "riccati", 0.25)
    r = subprocess.run(["arm-none-eabi-gcc", *M7, "-DNH_CLOCK=board_clock", "kinematic_car.c",
                        "-o", str(tmp_path / "car.o")], cwd=out, capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr.lower(), r.stderr
    size = subprocess.run(["arm-none-eabi-size", str(tmp_path / "car.o")],
                          capture_output=True, text=True).stdout.splitlines()[1].split()
    assert int(size[1]) == 0 and int(size[2]) == 0
    (tmp_path / "drv.c").write_text(CREATE_IN_DRIVER)
    exe = tmp_path / "drv"
    r = subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", f"-I{out}", str(tmp_path / "drv.c"),
                        str(out / "libkinematic_car.a"), "-lm",
                        "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr.lower(), r.stderr
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stdout, r.stderr)
    assert int(r.stdout.split()[3]) == 0, r.stdout
