"""The lag-aware generated controller (issue 36, item 3): the extended system through the
same OCP and code generation, its plant in nhmpc-sim, and Lemma 1 on the extended OCP."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import yaml

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import load_spec, spec_from_dict
from nhmpc_codegen.emit.ocp import parameters, stage_functions
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
LAG_CAR = ROOT / "examples" / "kinematic_car_lag.yaml"
DEG = math.pi / 180
MAX_TIME = 10.0          # generous: machine load must not cut a solve
# the paper's car (Sec. 5): from (0, 0.2, 0, 0) within 15 s, |y| <= 1e-6 and |theta| <= 0.01 deg
# (tests/test_closed_loop.py); here within twice that time, from rest (w = 0)
X0 = [0, 0.2, 0, 0, 0, 0]

FAST = ("test_lag_car_parks_on_its_own_model[riccati]", "test_plant_step_is_the_extended_model",
        "test_lemma1_witness_is_a_stationary_point_of_the_extended_quadratic_ocp",
        "test_plant_lag_off_the_model_by_half_still_parks",
        "test_plant_lag_refuses_an_input_the_controller_does_not_lag")


def build(tmp_path_factory, spec_path, backend="riccati", tag="") -> Path:
    out = tmp_path_factory.mktemp(f"lag_{backend}{tag}") / "out"
    spec = Path(spec_path)
    if backend != "riccati":
        data = yaml.safe_load(spec.read_text())
        data["solver"]["backend"] = backend
        spec = out.parent / "spec.yaml"
        spec.write_text(yaml.safe_dump(data))
    subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                   check=True, capture_output=True, timeout=600)
    subprocess.run(["make", "-C", str(out), "CFLAGS=-O2 -Wall -Wextra -std=c99 -Werror"],
                   check=True, capture_output=True, timeout=600)
    return out


@pytest.fixture(scope="module")
def riccati(tmp_path_factory):
    return build(tmp_path_factory, LAG_CAR)


def paper_end_state_met(x) -> bool:
    return abs(x[1]) <= 1e-6 and abs(x[2]) <= 0.01 * DEG


@pytest.mark.parametrize("backend", ["riccati", "ipopt"])
def test_lag_car_parks_on_its_own_model(tmp_path_factory, riccati, backend):
    out = riccati if backend == "riccati" else build(tmp_path_factory, LAG_CAR, backend)
    with Controller(out, max_time=MAX_TIME) as c:
        assert c.states == ("x", "y", "theta", "phi", "w_v", "w_omega")
        res = simulate(c, X0, 30.0)
    assert np.all(res["status"] <= 1)
    assert paper_end_state_met(res["x"][-1]), res["x"][-1]
    assert np.all(np.abs(res["u"]) <= 1.0)


def _f(x, u, tau=(0.1, 0.05), l=0.2):
    """The lagging car, written here by hand: x' = G(x) w, w' = (u - w)/tau."""
    _, _, th, ph, wv, wo = x
    return np.array([wv * math.cos(th) * math.cos(ph), wv * math.sin(th) * math.cos(ph),
                     wv * math.sin(ph) / l, wo, (u[0] - wv) / tau[0], (u[1] - wo) / tau[1]])


def _rk4(x, u, h, tau=(0.1, 0.05)):
    k1 = _f(x, u, tau)
    k2 = _f(x + h / 2 * k1, u, tau)
    k3 = _f(x + h / 2 * k2, u, tau)
    k4 = _f(x + h * k3, u, tau)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def test_plant_step_is_the_extended_model(riccati):
    """The generated <name>_plant_step (the demo's and nhmpc-sim's plant) integrates the
    extended system with the spec's lags: one RK4 step against a hand-written RK4."""
    x, u, h = np.array([0.1, -0.2, 0.3, 0.2, 0.5, -0.4]), np.array([0.7, 0.9]), 0.01
    expected = _rk4(x, u, h)
    with Controller(riccati) as c:
        got = c.plant_step(x, u, h, 1)
    assert np.allclose(got, expected, rtol=0, atol=1e-14)


def _quadratic_objective(design, x0, H=20):
    """The discrete quadratic OCP's objective as a function of the inputs (rho = 1), built
    from the generated stage functions, and its gradient at u = 0."""
    spec = design.controller_spec
    funcs = {f.name().split(f"{spec.name}_", 1)[1]: f for f in stage_functions(spec, design.cost)}
    d = [float(v) for v in spec.setpoint_float]
    p = parameters(d, 1.0, design.cost)
    U = ca.MX.sym("U", spec.n_u, H)
    z = funcs["chart"](ca.DM(np.asarray(x0) - np.asarray(d)), p)
    J = 0
    for k in range(H):
        J = J + funcs["l"](z, U[:, k], p)
        z = funcs["F"](z, U[:, k], p)
    g = ca.Function("g", [U], [ca.gradient(J, U)])
    return np.asarray(g(np.zeros((spec.n_u, H)))).ravel()


def test_lemma1_witness_is_a_stationary_point_of_the_extended_quadratic_ocp():
    """Lemma 1 carries over to (x0, w = 0) with (x0 - d)^T Q G(x0) = 0 (derive/actuators.py):
    the gradient of the quadratic OCP in the commands vanishes at u = 0 there; away from the
    witnesses, and with the same x0 but w != 0 (u = 0 does not hold the state), it does not."""
    data = yaml.safe_load(LAG_CAR.read_text())
    data["cost"] = {"type": "quadratic"}
    design = derive(spec_from_dict(data))
    witness = design.actuated.witnesses.states[0]
    assert witness == (0.0, 0.2, 0.0, 0.0, 0.0, 0.0)
    assert np.max(np.abs(_quadratic_objective(design, witness))) <= 1e-15
    assert np.max(np.abs(_quadratic_objective(design, (0.1, 0.2, 0, 0, 0, 0)))) > 1e-3
    assert np.max(np.abs(_quadratic_objective(design, (0, 0.2, 0, 0, 0.1, 0)))) > 1e-3


def test_plant_lag_off_the_model_by_half_still_parks(riccati):
    """--plant-lag overrides the model's lags (50 % longer): the paper's end state within
    twice its time all the same."""
    from nhmpc_codegen.run.sim import plant_lag_for
    with Controller(riccati, max_time=MAX_TIME) as c:
        lag = plant_lag_for(c, "v=0.15,omega=0.075", riccati, None)
        assert lag.taus == {"v": 0.15, "omega": 0.075}
        x = np.array([0.1, -0.2, 0.3, 0.2, 0.5, -0.4])
        u, h = np.array([0.7, 0.9]), 0.01
        assert np.allclose(lag.plant(x, u, h), _rk4(x, u, h, tau=(0.15, 0.075)), rtol=0,
                           atol=1e-14)
        res = simulate(c, X0, 30.0, plant_lag=lag)
    assert np.all(res["status"] <= 1)
    assert paper_end_state_met(res["x"][-1]), res["x"][-1]


def test_plant_lag_refuses_an_input_the_controller_does_not_lag(riccati):
    proc = subprocess.run([sys.executable, "-m", "nhmpc_codegen.run.sim", str(riccati), "--x0",
                           "0,0.2,0,0,0,0", "--duration", "1", "--plant-lag", "v=0"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("error: --plant-lag v=0: the controller models v's lag, the "
                                   "plant's must be > 0 seconds")


def test_acceleration_input_car_parks(tmp_path_factory):
    """|a| <= 1 m/s^2, |v| <= 1 m/s (input_bounds.v bound the velocity w_v): from the paper's
    start to the paper's end state within twice the paper's time."""
    data = yaml.safe_load(LAG_CAR.read_text())
    data.update(name="car_accel", actuators={"v": {"acceleration": [-1, 1]}})
    data["cost"]["state_weights"] = [1e-6, 1, 1, 1, 1e-9]
    spec = tmp_path_factory.mktemp("acc") / "car_accel.yaml"
    spec.write_text(yaml.safe_dump(data))
    out = build(tmp_path_factory, spec, tag="acc")
    with Controller(out, max_time=MAX_TIME) as c:
        res = simulate(c, [0, 0.2, 0, 0, 0], 30.0)
    assert np.all(res["status"] <= 1)
    assert paper_end_state_met(res["x"][-1]), res["x"][-1]
    assert np.all(np.abs(res["x"][:, 4]) <= 1.0 + 1e-6)      # the velocity bound
    assert np.all(np.abs(res["u"][:, 0]) <= 1.0)              # the acceleration bound
