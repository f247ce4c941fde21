"""Issue 36, item 4 (the plant side): `nhmpc-sim/nhmpc-study --plant-lag v=0.15,omega=0.05`, a
plant whose velocities w follow the commanded inputs with a first-order lag per input,
x' = G(x) w, w' = (u - w)/tau, w(0) = 0 (run/plant.py's PlantLag).

Real builds (the shipped generated/kinematic_car, copied and made) and real closed loops,
through the command line and through sim.simulate.  No wall-clock assertions: the closed loops
have a 10 s deadline per solve, so the machine's load cannot change a number.
"""
from __future__ import annotations

import csv
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.plant import DelayLine, ParamPlant, PlantLag, plant_for
from nhmpc_codegen.run.sim import simulate

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    "test_no_lag_is_the_plant_without_it_in_python",
    "test_straight_line_follows_the_closed_form",
    "test_lag_degrades_the_kinematic_car",
)

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
CAR_X0 = "0,0.2,0,0"


@pytest.fixture(scope="module")
def car(tmp_path_factory) -> Path:
    """The shipped kinematic car's controller (generated/kinematic_car), built."""
    out = tmp_path_factory.mktemp("lag") / "kinematic_car"
    shutil.copytree(ROOT / "generated" / "kinematic_car", out)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def sim(*args):
    return subprocess.run([str(BIN / "nhmpc-sim"), *map(str, args)], capture_output=True,
                          text=True, timeout=600)


def rows(path) -> list:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


# ------------------------------------------------------------- tau = 0 is today's plant
@pytest.mark.parametrize("extra", [(), ("--delay", "0.1", "--plant-param", "l=0.22", "--noise",
                                        "1e-4", "--kick", "1:0.01,0,0.02,0")])
def test_no_lag_is_the_plant_without_the_flag(car, tmp_path, extra):
    """--plant-lag v=0,omega=0 and --plant-lag v=0 (omega left out): every column of the CSV
    but solve_ms is the same string as without --plant-lag (with a delay, other parameters,
    noise and a kick too), and w is the command applied just before each sample."""
    base = ("--x0", CAR_X0, "--duration", "3", "--budget", "0", "--max-time", "10", *extra)
    p = sim(car, *base, "--csv", tmp_path / "plain.csv")
    assert p.returncode == 0, p.stderr
    plain = rows(tmp_path / "plain.csv")
    for lag in ("v=0,omega=0", "v=0"):
        p = sim(car, *base, "--plant-lag", lag, "--csv", tmp_path / "lag.csv")
        assert p.returncode == 0, p.stderr
        assert "velocities lag the commands (first order): v tau = 0 s, omega tau = 0 s" \
            in p.stdout
        lagged = rows(tmp_path / "lag.csv")
        assert list(lagged[0]) == list(plain[0]) + ["w_v", "w_omega"]
        assert len(lagged) == len(plain) == 13
        for a, b in zip(plain, lagged):
            assert {k: v for k, v in a.items() if k != "solve_ms"} == \
                {k: v for k, v in b.items() if k not in ("solve_ms", "w_v", "w_omega")}
        # w(t_k) is the input applied over the end of interval k-1: u_{k-1} (0 in row 0)
        assert (lagged[0]["w_v"], lagged[0]["w_omega"]) == ("0.0", "0.0")
        for prev, row in zip(lagged, lagged[1:]):
            assert (row["w_v"], row["w_omega"]) == (prev["v"], prev["omega"])


def test_no_lag_is_the_plant_without_it_in_python(car):
    """sim.simulate with a PlantLag of zeros: the plant's substeps are the same bits as
    without plant_lag (and a PlantLag of zeros needs no model)."""
    with Controller(car, max_time=10.0) as c:
        a = simulate(c, [0, 0.2, 0, 0], 2.0)
    with Controller(car, max_time=10.0) as c:        # a fresh one: no warm start carried over
        b = simulate(c, [0, 0.2, 0, 0], 2.0, plant_lag=PlantLag([0.0, 0.0]))
    assert np.array_equal(a["x_fine"], b["x_fine"]) and np.array_equal(a["u"], b["u"])
    assert "w" not in a and b["w"].shape == (9, 2)


# ------------------------------------------------------------- the lag, against its closed form
@pytest.mark.parametrize("delay", [0.0, 0.1])
def test_straight_line_follows_the_closed_form(delay):
    """The unicycle at heading 0, command (v, omega) = (1, 0) held from t = 0 through a delay
    D: w_v(t) = 1 - exp(-(t - D)/tau) for t >= D (0 before) to 1e-9, and x(t) = (t - D) -
    tau (1 - exp(-(t - D)/tau)) (RK4 in x over the car plant's substeps: to 1e-9 too); y,
    theta and w_omega stay exactly 0.  The same interval integration sim.simulate runs."""
    dt, sub, tau = 0.25, 40, 0.15
    model = ParamPlant((ROOT / "examples" / "unicycle.yaml").read_text(), {})
    lag = PlantLag([tau, 0.05], model)
    line = DelayLine(delay, dt, sub, 2)
    x, w = np.zeros(3), lag.start()
    worst_w = worst_x = 0.0
    for k in range(1, 13):                      # 3 s
        line.push([1.0, 0.0])
        x, w = lag.interval(x, w, line.pieces())
        s = max(k * dt - delay, 0.0)
        worst_w = max(worst_w, abs(w[0] - (1 - math.exp(-s / tau))))
        worst_x = max(worst_x, abs(x[0] - (s - tau * (1 - math.exp(-s / tau)))))
        assert w[1] == 0.0 and x[1] == 0.0 and x[2] == 0.0
    assert worst_w < 1e-9, worst_w
    assert worst_x < 1e-9, worst_x
    assert 1 - w[0] < 1e-7         # after 3 s (20 tau) the drive follows the command


def test_closed_loop_velocities_follow_the_commands(car, tmp_path):
    """nhmpc-sim --plant-lag v=0.15,omega=0.05 --delay 0.1 --noise --kick: in the CSV, from
    sample to sample, w_{k+1} = u_k + (u_{k-1} + (w_k - u_{k-1}) e^(-f/tau) - u_k)
    e^(-(dt - f)/tau) (the delay's fraction f = 0.1 s of the previous command, then the new
    one) to 1e-12; the kick moves x, not w; the summary names both lags."""
    p = sim(car, "--x0", CAR_X0, "--duration", "3", "--budget", "0", "--max-time", "10",
            "--plant-lag", "v=0.15,omega=0.05", "--delay", "0.1", "--noise", "1e-4",
            "--kick", "1:0.01,0,0.02,0", "--csv", tmp_path / "run.csv")
    assert p.returncode == 0, p.stderr
    assert ("plant: inputs applied 0.1 s late (the controller predicts through 0 s); "
            "velocities lag the commands (first order): v tau = 0.15 s, omega tau = 0.05 s") \
        in p.stdout
    r = rows(tmp_path / "run.csv")
    assert list(r[0])[-2:] == ["w_v", "w_omega"] and "x_measured" in r[0]
    f, dt = 0.1, 0.25
    worst = 0.0
    for j, (name, tau) in enumerate((("v", 0.15), ("omega", 0.05))):
        u = [float(row[name]) for row in r]
        w = [float(row[f"w_{name}"]) for row in r]
        assert w[0] == 0.0
        for k in range(len(r) - 1):
            u_prev = u[k - 1] if k > 0 else 0.0
            mid = u_prev + (w[k] - u_prev) * math.exp(-f / tau)
            worst = max(worst, abs(w[k + 1] - (u[k] + (mid - u[k]) * math.exp(-(dt - f) / tau))))
    assert worst < 1e-12, worst
    # the lag is physics: the velocities at the samples are not the commands
    assert max(abs(float(row["w_v"]) - float(row["v"])) for row in r) > 0.1


# ------------------------------------------------------------- errors
@pytest.mark.parametrize("value,message", [
    ("x=0.1", "error: --plant-lag 'x=0.1': 'x' is not an input of kinematic_car "
              "(inputs: v, omega)"),
    ("v=-0.1", "error: --plant-lag 'v=-0.1': the lag must be >= 0 seconds, got -0.1"),
    ("v=1e999", "error: --plant-lag 'v=1e999': number must be finite, got inf"),
    ("v=inf", "error: --plant-lag 'v=inf': unknown symbol 'inf'"),
    ("v=1/0", "error: --plant-lag 'v=1/0': division by zero"),
    ("v", "error: --plant-lag[0]: expected INPUT=SECONDS, got 'v'"),
    ("v=0.1,=0.2", "error: --plant-lag[1]: expected INPUT=SECONDS, got '=0.2'"),
    ("v=0.1,v=0.2", "error: --plant-lag 'v=0.2': input 'v' given twice"),
    ("omega=fast", "error: --plant-lag 'omega=fast': unknown symbol 'fast'"),
])
def test_cli_errors(car, value, message):
    p = sim(car, "--x0", CAR_X0, "--duration", "1", "--plant-lag", value)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert p.stderr.strip().splitlines() == [message]


def test_cli_needs_the_spec_for_a_lag(car, tmp_path):
    """A tau > 0 integrates G(x): from OUTDIR/spec.yaml, else --spec (one line naming both)."""
    old = tmp_path / "old"
    shutil.copytree(car, old)
    (old / "spec.yaml").unlink()
    p = sim(old, "--x0", CAR_X0, "--duration", "1", "--plant-lag", "v=0.1")
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        f"error: --plant-lag needs --spec SPEC.yaml, the spec {old} was generated from ({old} "
        "has no spec.yaml: an older nhmpc-gen generated it)"]
    p = sim(old, "--x0", CAR_X0, "--duration", "0.5", "--budget", "0", "--plant-lag", "v=0.1",
            "--spec", ROOT / "examples" / "kinematic_car.yaml")
    assert p.returncode == 0, p.stderr


def test_study_takes_the_lag(car, tmp_path):
    common = [str(BIN / "nhmpc-study"), str(car), "--box", "y=0.1:0.2", "--samples", "1",
              "--duration", "1", "--workers", "1"]
    p = subprocess.run(common + ["--out", str(tmp_path / "s"), "--plant-lag", "v=0.1"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert ("velocities lag the commands (first order): v tau = 0.1 s, omega tau = 0 s"
            in (tmp_path / "s" / "summary.md").read_text())
    p = subprocess.run(common + ["--out", str(tmp_path / "t"), "--plant-lag", "v=-1"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "error: --plant-lag 'v=-1': the lag must be >= 0 seconds, got -1"]


# ------------------------------------------------------------- the degradation issue 36 reports
def test_lag_degrades_the_kinematic_car(car):
    """The shipped (kinematic) car from the paper's start, 45 s: without a lag it parks to
    1e-9; with tau = 0.1 s on both inputs its final max |x - d| is larger by orders of
    magnitude (measured 8.0e-6; band 1e-6 .. 1e-4) and over the last 15 s it reaches
    4.9e-4 (band 1e-4 .. 2e-3; bench/lag/README.md)."""
    with Controller(car, max_time=10.0) as c:
        model = plant_for(c, car / "spec.yaml", {})
    out = {}
    for tau in (0.0, 0.1):
        with Controller(car, max_time=10.0) as c:
            res = simulate(c, [0, 0.2, 0, 0], 45.0, budget=10.0,
                           plant_lag=PlantLag([tau, tau], model if tau else None))
            k30 = int(round(30.0 / c.dt))
            out[tau] = (float(np.abs(res["x"][-1] - c.setpoint).max()),
                        float(np.abs(res["x"][k30:] - c.setpoint).max()))
    assert out[0.0][0] < 1e-9 and out[0.0][1] < 1e-9, out
    assert 1e-6 < out[0.1][0] < 1e-4, out
    assert 1e-4 < out[0.1][1] < 2e-3, out
    assert out[0.1][0] > 1e3 * out[0.0][0]
