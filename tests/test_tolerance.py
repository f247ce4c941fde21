"""Parking tolerance (issue 20): a spec `tolerance:` box in which the generated controller
rests (u = 0, no solve, stats.at_rest), left again only beyond REST_EXIT (2) times the box.

Real pipeline throughout: the shipped examples plus `tolerance:`, derived with SymPy,
generated, compiled by gcc, called through cffi; measurement noise from numpy's
default_rng(seed) on the state fed to the controller, the plant integrating the true state
(sim.simulate).  The acceptance scenarios run on both backends; max_time is generous so
that machine load cannot change a result.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nhmpc_codegen.cli import generate_outdir
from nhmpc_codegen.emit import interface
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import main as sim_main
from nhmpc_codegen.run.sim import rest_report, simulate

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_tolerance_spec_errors_name_the_field',
    'test_tolerance_spec_errors_exit_2_with_one_line',
    'test_rest_entry_and_exit_rule[riccati]',
    'test_parks_under_noise[riccati-car_1e-3]',
    'test_sim_cli_bad_flags_exit_2',
    'test_every_real_robot_field_at_once',
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
MAX_TIME = 10.0
BACKENDS = ("riccati", "ipopt")
CAR_TOL = {"x": 0.01, "y": 0.002, "theta": 0.01, "phi": 0.02}
KICK = (0.05, 0.02, 0.1, 0.0)


def spec_text(example: str, tolerance, backend: str = "riccati") -> str:
    data = yaml.safe_load((EXAMPLES / f"{example}.yaml").read_text())
    data["solver"]["backend"] = backend
    if tolerance is not None:
        data["tolerance"] = dict(tolerance)
    return yaml.safe_dump(data, sort_keys=False)


_BUILT: dict = {}


def built(tmp_path_factory, example: str, tolerance, backend: str = "riccati") -> Path:
    key = (example, None if tolerance is None else tuple(sorted(tolerance.items())), backend)
    if key not in _BUILT:
        root = tmp_path_factory.mktemp(f"{example}_{backend}")
        _BUILT[key] = build_text(root, spec_text(example, tolerance, backend))
    return _BUILT[key]


def build_text(root: Path, text: str) -> Path:
    """nhmpc-gen + make of the spec ``text`` in root/out, warning-free; returns the OUTDIR."""
    (root / "v.yaml").write_text(text)
    out = root / "out"
    generate_outdir(root / "v.yaml", out)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "warning" not in (r.stdout + r.stderr).lower(), r.stdout + r.stderr
    return out


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request):
    return request.param


def closed_loop(outdir, x0, duration, sigma, seed=1, kicks=()):
    with Controller(outdir, max_time=MAX_TIME) as c:
        res = simulate(c, x0, duration, noise=sigma, seed=seed, kicks=kicks)
        return res, rest_report(res, c), c.tolerance.copy(), c.setpoint.copy()


# ------------------------------------------------------------------ spec errors: exit 2, one line
def run_gen(tmp_path, text: str):
    spec = tmp_path / "v.yaml"
    spec.write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    return proc, out


@pytest.mark.parametrize("tolerance,message", [
    ({"x": -0.01}, "tolerance.x: must be > 0, got -0.01"),
    ({"x": 0}, "tolerance.x: must be > 0, got 0"),
    ({"z": 0.01}, "tolerance.z: 'z' is not a state"),
    ({"x": float("inf")}, "tolerance.x: number must be finite, got inf"),
    ({"x": float("nan")}, "tolerance.x: "),
    ({"x": "1/0"}, "tolerance.x: "),
    ({"x": [0.1]}, "tolerance.x: expected a number or an expression"),
], ids=["negative", "zero", "unknown_state", "inf", "nan", "division", "list"])
def test_tolerance_spec_errors_name_the_field(tolerance, message):
    from nhmpc_codegen.derive.spec import SpecError, parse_spec
    with pytest.raises(SpecError) as exc:
        parse_spec(spec_text("kinematic_car", tolerance))
    text = str(exc.value)
    assert text.startswith(message) and "\n" not in text, text


@pytest.mark.parametrize("tail,message", [
    ("tolerance: {x: -0.01}\n", "error: tolerance.x: must be > 0"),
    ("tolerance: {psi: 0.01}\n", "error: tolerance.psi: 'psi' is not a state"),
    ("tolerance: {x: .nan}\n", "error: tolerance.x: "),
    ("tolerance: 0.01\n", "error: tolerance: "),
], ids=["negative", "unknown_state", "non_finite", "not_a_mapping"])
def test_tolerance_spec_errors_exit_2_with_one_line(tmp_path, tail, message):
    proc, out = run_gen(tmp_path, spec_text("kinematic_car", None) + tail)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(message), proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


# ------------------------------------------------------------------ absent: nothing changes
def test_absent_tolerance_leaves_header_and_abi_alone(tmp_path_factory):
    """No `tolerance:` -> no TOLERANCE macro, no stats.at_rest, the cdef of the plain tables
    (and test_generated.py: generated/ byte for byte)."""
    plain = built(tmp_path_factory, "kinematic_car", None)
    tol = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    h_plain = (plain / "kinematic_car.h").read_text()
    h_tol = (tol / "kinematic_car.h").read_text()
    assert "TOLERANCE" not in h_plain and "at_rest" not in h_plain
    assert "#define KINEMATIC_CAR_TOLERANCE { 0.01, 0.002, 0.01, 0.02 }" in h_tol
    assert "int at_rest;" in h_tol
    meta = yaml.safe_load((plain / "controller.json").read_text())
    assert "tolerance" not in meta
    assert meta["interface"]["cdef"] == interface.cdef("kinematic_car", 60, 4, 2)
    assert "at_rest" not in (plain / "kinematic_car.c").read_text()


def test_tolerance_never_entered_is_bit_identical(tmp_path_factory, backend):
    """A box that is never entered (x within 1e-300, every other state exactly 0) leaves the
    closed loop bit for bit as without a tolerance: the rest logic only reads the deviation."""
    plain = built(tmp_path_factory, "kinematic_car", None, backend)
    never = built(tmp_path_factory, "kinematic_car", {"x": 1e-300}, backend)
    runs = []
    for out in (plain, never):
        with Controller(out, max_time=MAX_TIME) as c:
            runs.append(simulate(c, [0, 0.2, 0, 0], 6.0))
    for key in ("x", "u", "status", "iterations", "value"):
        assert np.array_equal(runs[0][key], runs[1][key]), key
    assert abs(runs[0]["x"][-1][1]) < 1e-3    # it did park meanwhile (not a standstill)


# ------------------------------------------------------------------ rest rule, hysteresis
def test_rest_entry_and_exit_rule(tmp_path_factory, backend):
    """At rest inside the box (u = 0, no solve); stays at rest up to 2x the box in every
    state; leaves it beyond 2x in any one state, with a real solve."""
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL, backend)
    tol = np.array([CAR_TOL[s] for s in ("x", "y", "theta", "phi")])
    with Controller(out, max_time=MAX_TIME) as c:
        u, st = c.solve(0.9 * tol)
        assert st.at_rest and st.status == 0 and st.iterations == 0 and np.all(u == 0)
        for i in range(4):     # 1.95x in one state, 1.5x in all: still at rest
            x = 0.5 * tol.copy()
            x[i] = -1.95 * tol[i]
            u, st = c.solve(x)
            assert st.at_rest and np.all(u == 0), i
        u, st = c.solve(1.5 * tol)
        assert st.at_rest
        x = 0.5 * tol.copy()
        x[1] = 2.05 * tol[1]       # y beyond 2x: a solve that moves
        u, st = c.solve(x)
        assert not st.at_rest and st.iterations > 0 and np.max(np.abs(u)) > 0
        u, st = c.solve(1.5 * tol)  # not at rest any more: 1.5x is outside the entry box
        assert not st.at_rest and st.iterations > 0
        u, st = c.solve(0.5 * tol)
        assert st.at_rest and np.all(u == 0)


def test_noise_never_restarts_a_resting_vehicle(tmp_path_factory, backend):
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL, backend)
    res, rep, _, _ = closed_loop(out, [0.002, -0.0005, 0.003, -0.005], 30.0, 1e-4, seed=7)
    assert np.all(res["at_rest"]) and rep["restarts"] == 0
    assert np.all(res["u"] == 0) and np.all(res["iterations"] == 0)
    assert np.array_equal(res["x"][-1], res["x"][0])            # the plant never moved
    assert np.max(np.abs(res["x_meas"] - res["x"])) > 2e-4      # the noise was there


# ------------------------------------------------------------------ the acceptance scenarios
SCENARIOS = {   # example, tolerance, x0, sigma, duration (the issue's, trailers 60 s)
    "car_1e-4": ("kinematic_car", CAR_TOL, [0, 0.2, 0, 0], 1e-4, 45.0),
    "car_1e-3": ("kinematic_car", {k: 2.5 * v for k, v in CAR_TOL.items()}, [0, 0.2, 0, 0],
                 1e-3, 45.0),
    "one_trailer_1e-4": ("one_trailer", {"x": 0.01, "y": 0.002, "theta": 0.01, "theta1": 0.01},
                         [0, 0.3, 0, 0], 1e-4, 60.0),
    "two_trailers_1e-4": ("two_trailers", {"x": 0.02, "y": 0.005, "theta": 0.02,
                                           "theta1": 0.02, "theta2": 0.02},
                          [-0.4, 0.2, 0, 0, 0], 1e-4, 60.0),
    "unicycle_1e-3": ("unicycle", {"x": 0.005, "y": 0.005, "theta": 0.01}, [0, 0, 0], 1e-3, 45.0),
}
PATH_BOUND = {"car_1e-3": 0.05, "unicycle_1e-3": 0.05}      # else 2 cm


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_parks_under_noise(tmp_path_factory, backend, scenario):
    """In the last third of the run the true state stays within 2x the tolerance and P moves
    <= 2 cm in total (<= 5 cm at sigma = 1e-3), and the controller is at rest."""
    example, tol, x0, sigma, duration = SCENARIOS[scenario]
    out = built(tmp_path_factory, example, tol, backend)
    res, rep, tol_v, d = closed_loop(out, x0, duration, sigma, seed=1)
    k3 = int(np.ceil(2 * (len(res["t"]) - 1) / 3))
    ratio = np.max(np.abs(res["x"][k3:] - d) / tol_v)
    assert ratio <= 2.0, (scenario, ratio)
    assert rep["path_last_third"] <= PATH_BOUND.get(scenario, 0.02), rep
    assert res["at_rest"][-1] and rep["rest_from"] is not None
    assert np.max(np.abs(res["x_meas"] - res["x"])) > 2 * sigma   # the noise was there


def test_kick_after_rest_reparks(tmp_path_factory, backend):
    """A kick of (5 cm, 2 cm, 0.1 rad, 0) of the true state at t = 25 s, after the car came
    to rest: it leaves rest, re-parks and rests again within 2x the tolerance by t = 40 s."""
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL, backend)
    res, rep, tol_v, d = closed_loop(out, [0, 0.2, 0, 0], 45.0, 1e-4, seed=1,
                                     kicks=((25.0, KICK),))
    dt = res["t"][1] - res["t"][0]
    k25, k40 = int(round(25 / dt)), int(round(40 / dt))
    assert res["at_rest"][k25 - 1]                      # resting before the kick
    assert not res["at_rest"][k25]                      # the kick ends the rest at once
    assert np.max(np.abs(res["u"][k25:k25 + 4])) > 0    # and it drives
    assert np.all(res["at_rest"][k40:])
    assert np.max(np.abs(res["x"][k40:] - d) / tol_v) <= 2.0
    assert rep["restarts"] == 1


# ------------------------------------------------------------------ nhmpc-sim, nhmpc-study
def test_sim_cli_noise_kick_csv_summary(tmp_path_factory, tmp_path, capsys):
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    csv_path, png = tmp_path / "run.csv", tmp_path / "run.png"
    argv = [str(out), "--x0", "0,0.2,0,0", "--duration", "8", "--noise", "1e-4", "--seed", "3",
            "--kick", "6:0.05,0.02,0.1,0", "--csv", str(csv_path), "--plot", str(png),
            "--max-time", "10"]
    assert sim_main(argv) == 0
    text = capsys.readouterr().out
    rest = [ln for ln in text.splitlines() if ln.startswith("rest:")]
    assert len(rest) == 1 and "path" in rest[0], text
    rows = list(__import__("csv").reader(csv_path.open()))
    head = rows[0]
    assert head[1:5] == ["x", "y", "theta", "phi"]
    assert head[-5:] == ["x_measured", "y_measured", "theta_measured", "phi_measured", "at_rest"]
    true = np.array([[float(v) for v in r[1:5]] for r in rows[1:]])
    meas = np.array([[float(v) for v in r[-5:-1]] for r in rows[1:]])
    noise = meas - true
    assert 0.5e-4 < np.std(noise) < 2e-4               # sigma 1e-4 on every state
    k6 = 6 * 4
    assert np.allclose(true[k6] - true[k6 - 1], KICK, atol=1e-12)   # the jump, at rest before
    assert png.stat().st_size > 0
    # the same seed gives the same bits
    assert sim_main(argv[:-6] + ["--csv", str(tmp_path / "b.csv"), "--max-time", "10"]) == 0
    capsys.readouterr()
    again = list(__import__("csv").reader((tmp_path / "b.csv").open()))
    col = head.index("solve_ms")        # wall clock: the only column that may differ
    assert [r[:col] + r[col + 1:] for r in again] == [r[:col] + r[col + 1:] for r in rows]


@pytest.mark.parametrize("args,message", [
    (["--noise", "-1e-4"], "--noise: sigma must be >= 0"),
    (["--noise", "1e-4,1e-4"], "--noise: expected 1 or 4 values"),
    (["--noise", "abc"], "--noise[0]"),
    (["--kick", "25"], "--kick: expected T:DX1"),
    (["--kick", "25:0.05"], "--kick: expected T:4 values"),
    (["--kick", "-1:0,0,0,0"], "--kick: the time must be"),
])
def test_sim_cli_bad_flags_exit_2(tmp_path_factory, capsys, args, message):
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    assert sim_main([str(out), "--x0", "0,0.2,0,0", "--duration", "1", "--budget", "0"] + args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err


def test_figure_marks_the_tolerance_box(tmp_path_factory):
    from nhmpc_codegen.run.plots import figure
    from nhmpc_codegen.run.sim import plot_run
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    with Controller(out, max_time=MAX_TIME) as c:
        res = simulate(c, [0, 0.2, 0, 0], 2.0, noise=1e-4, seed=1)
        fig = figure(plot_run(res, c))
    boxes = [p for p in fig.axes[0].patches if p.get_label() == "tolerance box"]
    assert len(boxes) == 1
    b = boxes[0]
    assert (b.get_x(), b.get_y(), b.get_width(), b.get_height()) == \
        pytest.approx((-0.01, -0.002, 0.02, 0.004))


def test_study_reports_at_rest_within_tolerance(tmp_path_factory):
    """run_sample (the function each Dask worker runs) adds the rest columns under noise;
    "at rest within tolerance" means resting at the end within 2x the box in the last third."""
    from nhmpc_codegen.study.engine import ControllerPackage
    from nhmpc_codegen.study.studies import run_sample
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    pkg = ControllerPackage.from_outdir(out)
    resting = run_sample((0, (0.002, 0.0005, 0.0, 0.0), None), pkg, 5.0, {"max_time": MAX_TIME},
                         1e-3, noise=(1e-4,), seed=0)
    moving = run_sample((1, (0.0, 0.2, 0.0, 0.0), None), pkg, 2.0, {"max_time": MAX_TIME},
                        1e-3, noise=(1e-4,), seed=0)
    assert resting["at_rest"] and resting["at_rest_within_tolerance"]
    assert resting["max_dev_over_tol"] == pytest.approx(0.25)      # x: 0.002 / 0.01... y 0.25
    assert resting["path_last_third"] == 0.0
    assert not moving["at_rest"] and not moving["at_rest_within_tolerance"]
    assert moving["max_dev_over_tol"] > 2 and moving["path_last_third"] > 0.01


def test_study_cli_noise(tmp_path_factory, tmp_path):
    """nhmpc-study --noise: per sample the rest columns, and the count in the summary."""
    import csv
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    res = tmp_path / "study"
    r = subprocess.run([sys.executable, "-m", "nhmpc_codegen.study.studies", str(out), "--box",
                        "x=-0.004:0.004,y=-0.001:0.001", "--samples", "3", "--duration", "3",
                        "--seed", "2", "--noise", "1e-4", "--out", str(res), "--workers", "1"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "at rest within tolerance: 3 of 3" in r.stdout, r.stdout
    rows = list(csv.reader((res / "results.csv").open()))
    col = {h: i for i, h in enumerate(rows[0])}
    assert [row[col["at_rest_within_tolerance"]] for row in rows[1:]] == ["1", "1", "1"]
    assert all(float(row[col["max_dev_over_tol"]]) <= 1.0 for row in rows[1:])
    assert "at rest within tolerance" in (res / "summary.md").read_text()
    bad = subprocess.run([sys.executable, "-m", "nhmpc_codegen.study.studies", str(out), "--box",
                          "x=0:1", "--samples", "1", "--duration", "1", "--noise", "-1",
                          "--out", str(tmp_path / "bad")], capture_output=True, text=True,
                         timeout=600)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--noise" in bad.stderr


@pytest.mark.skipif(__import__("shutil").which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc missing (apt-get install gcc-arm-none-eabi "
                           "libnewlib-arm-none-eabi)")
def test_tolerance_controller_compiles_for_cortex_m7(tmp_path_factory, tmp_path):
    """With a tolerance <name>.c stays C99, warning-free, without data or bss (no global
    mutable state: the box is a static const table)."""
    out = built(tmp_path_factory, "kinematic_car", CAR_TOL)
    m7 = ["-std=c99", "-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16", "-O2",
          "-Wall", "-Wextra", "-pedantic", "-c", "-DNH_CLOCK=board_clock"]
    obj = tmp_path / "car.o"
    r = subprocess.run(["arm-none-eabi-gcc", *m7, "kinematic_car.c", "-o", str(obj)], cwd=out,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr.lower(), r.stderr
    size = subprocess.run(["arm-none-eabi-size", str(obj)], capture_output=True,
                          text=True).stdout.splitlines()[1].split()
    assert int(size[1]) == 0 and int(size[2]) == 0


# ------------------------------------------------------------------ imperfections together
def _at_rest_within_2x(res, rep, tol_v, d):
    k3 = int(np.ceil(2 * (len(res["t"]) - 1) / 3))
    assert np.max(np.abs(res["x"][k3:] - d) / tol_v) <= 2.0
    assert res["at_rest"][-1] and rep["rest_from"] is not None
    assert rep["path_last_third"] <= 0.02, rep


def test_delay_and_noise_together(tmp_path_factory, backend):
    """The car with mpc.input_delay 0.25, a plant that applies every input one sample late
    and sigma = 1e-4: at rest within 2x the tolerance (issue 20's acceptance)."""
    data = yaml.safe_load(spec_text("kinematic_car", CAR_TOL, backend))
    data["name"] = "car_delay_tol"
    data["mpc"]["input_delay"] = 0.25
    root = tmp_path_factory.mktemp(f"delay_tol_{backend}")
    (root / "v.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    out = root / "out"
    generate_outdir(root / "v.yaml", out)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    assert subprocess.run(["make", "-j2"], cwd=out, capture_output=True, env=env).returncode == 0
    with Controller(out, max_time=MAX_TIME) as c:
        assert c.input_delay == 0.25
        res = simulate(c, [0, 0.2, 0, 0], 45.0, noise=1e-4, seed=1, plant_delay=0.25)
        _at_rest_within_2x(res, rest_report(res, c), c.tolerance, c.setpoint)


def test_plant_parameter_off_and_noise(tmp_path_factory, backend):
    """One trailer whose plant has l1 = 0.21 (+10 %, the controller's model 0.19), sigma = 1e-4,
    60 s: at rest within 2x the tolerance."""
    from nhmpc_codegen.run.plant import ParamPlant
    tol = {"x": 0.01, "y": 0.002, "theta": 0.01, "theta1": 0.01}
    out = built(tmp_path_factory, "one_trailer", tol, backend)
    plant = ParamPlant((EXAMPLES / "one_trailer.yaml").read_text(), {"l1": 0.21})
    with Controller(out, max_time=MAX_TIME) as c:
        res = simulate(c, [0, 0.3, 0, 0], 60.0, noise=1e-4, seed=1, plant=plant)
        _at_rest_within_2x(res, rest_report(res, c), c.tolerance, c.setpoint)


def test_every_real_robot_field_at_once(tmp_path_factory):
    """The car with everything a real robot declares at once: tolerance, mpc.input_delay 0.25
    (the plant applies each input one sample late), input_rate_bounds {v: 2, omega: 4} and
    noise: (the state estimate), sigma = 1e-4 in the loop, 45 s (riccati): at rest within 2x the
    tolerance, and no applied input steps by more than the bound x dt.  The options are
    optional blocks of one template; this checks that they compose."""
    data = yaml.safe_load(spec_text("kinematic_car", CAR_TOL, "riccati"))
    data["name"] = "car_everything"
    data["mpc"]["input_delay"] = 0.25
    data["input_rate_bounds"] = {"v": 2, "omega": 4}
    data["noise"] = {s: 1e-4 for s in data["states"]}
    out = build_text(tmp_path_factory.mktemp("everything"), yaml.safe_dump(data, sort_keys=False))
    with Controller(out, max_time=MAX_TIME) as c:
        assert c.input_delay == 0.25 and c.noise is not None and c.rate_bounds is not None
        res = simulate(c, [0, 0.2, 0, 0], 45.0, noise=1e-4, seed=1, plant_delay=0.25)
        _at_rest_within_2x(res, rest_report(res, c), c.tolerance, c.setpoint)
        du = np.abs(np.diff(np.vstack([np.zeros(c.nu), res["u"][:-1]]), axis=0))
        assert np.all(du <= np.array([2.0, 4.0]) * c.dt * (1 + 1e-9) + 1e-12), du.max(axis=0)
        k3 = int(np.ceil(2 * (len(res["t"]) - 1) / 3))   # at rest: the filter averages
        err_hat = np.mean(np.abs(res["x_hat"][k3:] - res["x"][k3:]))
        err_meas = np.mean(np.abs(res["x_meas"][k3:] - res["x"][k3:]))
        assert err_hat < 0.5 * err_meas, (err_hat, err_meas)
