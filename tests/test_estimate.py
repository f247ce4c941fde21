"""State estimate (issue 20, item 3): a spec `noise:` makes the generated controller filter its
measurements (extended Kalman filter on its own model, innovation gate) before the rest rule
and the OCP.

Real pipeline throughout: the shipped unicycle plus `tolerance:`/`noise:`, derived with SymPy,
generated, compiled by gcc, called through cffi; measurement noise from numpy's
default_rng(seed) on the state fed to the controller, the plant integrating the true state
(sim.simulate).  The expected estimates come from an independent numpy EKF whose Jacobian is
a central difference of the library's plant step.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nhmpc_codegen.derive.expressions import SpecError
from nhmpc_codegen.derive.spec import parse_spec
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import rest_report, simulate

from test_tolerance import build_text

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_noise_spec_errors',
    'test_noise_spec_values_and_exact_states',
    'test_noise_error_through_the_cli_exits_2_with_one_line',
    'test_estimate_matches_an_independent_ekf_and_the_gate_restarts_it',
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
UNI_TOL = {"x": 0.005, "y": 0.005, "theta": 0.01}


def spec_text(noise=None, tolerance=UNI_TOL, backend="riccati", example="unicycle", **extra):
    data = yaml.safe_load((EXAMPLES / f"{example}.yaml").read_text())
    data["solver"]["backend"] = backend
    if tolerance is not None:
        data["tolerance"] = dict(tolerance)
    if noise is not None:
        data["noise"] = noise
    for k, v in extra.items():
        data.setdefault("mpc", {})[k] = v
    return yaml.safe_dump(data, sort_keys=False)


_BUILT: dict = {}


def built(tmp_path_factory, text: str) -> Path:
    if text not in _BUILT:
        _BUILT[text] = build_text(tmp_path_factory.mktemp("est"), text)
    return _BUILT[text]


@pytest.mark.parametrize("noise, message", [
    ({"x": -1e-3}, "noise.x: must be > 0, got -0.001 (leave the state out for 'measured exactly')"),
    ({"x": 0}, "noise.x: must be > 0, got 0 (leave the state out for 'measured exactly')"),
    ({"q": 1e-3}, "noise.q: 'q' is not a state"),
    ({"x": float("inf")}, "noise.x: number must be finite, got inf"),
    ([1e-3], "noise: expected a mapping, got a list"),
])
def test_noise_spec_errors(noise, message):
    with pytest.raises(SpecError) as exc:
        parse_spec(spec_text(noise))
    assert str(exc.value) == message


def test_noise_spec_values_and_exact_states():
    spec = parse_spec(spec_text({"x": 1e-3, "theta": "2*1e-3"}))
    assert spec.noise == (1e-3, 0.0, 2e-3)
    assert parse_spec(spec_text()).noise is None


def test_noise_error_through_the_cli_exits_2_with_one_line(tmp_path):
    spec = tmp_path / "v.yaml"
    spec.write_text(spec_text({"x": -1e-3}))
    p = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o",
                        str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert p.returncode == 2
    assert p.stderr.strip().splitlines() == [
        "error: noise.x: must be > 0, got -0.001 (leave the state out for 'measured exactly')"]
    assert not (tmp_path / "out").exists()


class NumpyEKF:
    """An independent EKF: the library's plant step (RK4, SUBSTEPS steps) as the model, its
    Jacobian by central differences, Q = (0.1 sigma)^2, gate 4 predicted standard deviations."""

    def __init__(self, c, sigma):
        self.c, self.R = c, np.diag(np.asarray(sigma) ** 2)
        self.Q = np.diag((0.1 * np.asarray(sigma)) ** 2)
        self.x = self.P = None

    def __call__(self, y, u, pieces=None):
        """pieces: [(u, seconds, substeps), ..] that acted since the last measurement
        (default: u over one sampling interval)."""
        c = self.c
        if self.x is None:
            self.x, self.P = np.array(y, float), self.R.copy()
            return self.x
        pieces = pieces or [(u, c.dt, c.substeps)]

        def f(x):
            for uu, span, m in pieces:
                x = c.plant_step(x, uu, span, m)
            return x
        A = np.column_stack([(f(self.x + e) - f(self.x - e)) / 2e-6
                             for e in 1e-6 * np.eye(c.nx)])
        x, P = f(self.x), A @ self.P @ A.T + self.Q
        S = P + self.R
        if np.any(np.abs(y - x) > 4.0 * np.sqrt(np.diag(S))):
            self.x, self.P = np.array(y, float), self.R.copy()
            return self.x
        K = P @ np.linalg.inv(S)
        self.x = x + K @ (y - x)
        self.P = (np.eye(c.nx) - K) @ P
        return self.x


def test_estimate_matches_an_independent_ekf_and_the_gate_restarts_it(tmp_path_factory):
    sigma = np.array([2e-3, 1e-3, 3e-3])
    out = built(tmp_path_factory, spec_text(dict(zip(("x", "y", "theta"), sigma.tolist())),
                                            tolerance=None))
    rng = np.random.default_rng(7)
    with Controller(out, max_time=10.0) as c:
        assert np.array_equal(c.noise, sigma)
        ref = NumpyEKF(c, sigma)
        x, u_prev = np.zeros(3), np.zeros(2)
        for k in range(12):
            y = x + sigma * rng.standard_normal(3)
            expect = ref(y, u_prev).copy()
            u, st = c.solve(y)
            assert np.allclose(st.x_hat, expect, rtol=0, atol=1e-9), (k, st.x_hat, expect)
            if k > 2:   # filtered: not the measurement any more
                assert np.max(np.abs(st.x_hat - y)) > 1e-4
            assert np.allclose(st.plan_x[0], st.x_hat, rtol=0, atol=1e-12)   # the OCP's x_0
            x = c.plant_step(x, u, c.dt, 40)
            u_prev = u
        # a push of 5 cm: far beyond 4 standard deviations, the filter restarts from y
        y = x + np.array([0.05, 0.0, 0.0])
        u, st = c.solve(y)
        assert np.array_equal(st.x_hat, y)
        # a non-finite measurement: reported as invalid input, u = 0
        u, st = c.solve([np.nan, 0.0, 0.0])
        assert st.status_name == "invalid_input" and np.all(u == 0.0)


def test_estimate_with_an_input_delay_predicts_through_the_inputs_that_acted(tmp_path_factory):
    """input_delay 0.35 s = 1 dt + 0.1 s: the measurement at t_k follows u_{k-3} over 0.1 s and
    u_{k-2} over 0.15 s (2 + 2 of the model's 4 substeps); the OCP starts from the estimate
    carried through the committed inputs (stats.x_pred)."""
    sigma = np.array([1e-3, 1e-3, 2e-3])
    out = built(tmp_path_factory, spec_text(dict(zip(("x", "y", "theta"), sigma.tolist())),
                                            tolerance=None, input_delay=0.35))
    rng = np.random.default_rng(3)
    with Controller(out, max_time=10.0) as c:
        ref = NumpyEKF(c, sigma)
        x, us = np.zeros(3), [np.zeros(2)] * 3      # us[-1] = u_{k-1}
        for k in range(14):
            y = x + sigma * rng.standard_normal(3)
            expect = ref(y, None, [(us[-3], 0.1, 2), (us[-2], 0.15, 2)]).copy()
            u, st = c.solve(y)
            assert np.allclose(st.x_hat, expect, rtol=0, atol=1e-9), (k, st.x_hat, expect)
            pred = c.plant_step(c.plant_step(st.x_hat, us[-2], 0.1, 2), us[-1], 0.25, 4)
            assert np.allclose(st.x_pred, pred, rtol=0, atol=1e-12)
            # the plant: u_{k-2} over 0.1 s, u_{k-1} over 0.15 s (40 substeps a sample)
            x = c.plant_step(c.plant_step(x, us[-2], 0.1, 16), us[-1], 0.15, 24)
            us = us[1:] + [u]


@pytest.mark.parametrize("backend", ["riccati", "ipopt"])
def test_filter_parks_the_unicycle_where_noise_equals_the_box(tmp_path_factory, backend):
    """sigma = 5e-3 = the unicycle's box (bench/estimate/README.md): with `noise:` it comes to rest
    within the box and stays; the same controller without `noise:` (riccati) never rests."""
    sigma = 5e-3
    out = built(tmp_path_factory, spec_text({"x": sigma, "y": sigma, "theta": sigma},
                                            backend=backend))
    with Controller(out, max_time=10.0) as c:
        r = rest_report(simulate(c, (0, 0, 0), 45.0, noise=sigma, seed=1), c)
    assert r["rest_from"] is not None and r["rest_from"] <= 15.0, r
    assert r["max_dev_ratio"] <= 2.0 and r["path_last_third"] <= 0.005, r
    if backend == "riccati":
        plain = built(tmp_path_factory, spec_text(None, backend=backend))
        with Controller(plain, max_time=10.0) as c:
            r0 = rest_report(simulate(c, (0, 0, 0), 45.0, noise=sigma, seed=1), c)
        assert r0["rest_from"] is None and r0["path_last_third"] > 0.5, r0


def test_nhmpc_sim_csv_has_the_estimate(tmp_path_factory, tmp_path):
    """nhmpc-sim with --noise on a controller with `noise:`: the CSV adds <state>_estimated,
    the controller's filtered state, which is closer to the true state than the measurement."""
    import csv
    from nhmpc_codegen.run.sim import main as sim_main
    sigma = 5e-3
    out = built(tmp_path_factory, spec_text({"x": sigma, "y": sigma, "theta": sigma}))
    path = tmp_path / "run.csv"
    assert sim_main([str(out), "--x0", "0,0,0", "--duration", "10", "--noise", str(sigma),
                     "--seed", "1", "--csv", str(path)]) == 0
    rows = list(csv.DictReader(path.open()))
    assert len(rows) == 41
    states = ("x", "y", "theta")
    true = np.array([[float(r[s]) for s in states] for r in rows])
    meas = np.array([[float(r[f"{s}_measured"]) for s in states] for r in rows])
    est = np.array([[float(r[f"{s}_estimated"]) for s in states] for r in rows])
    assert np.array_equal(est[0], meas[0])          # the first solve takes the measurement
    rms = lambda e: float(np.sqrt(np.mean(e[20:] ** 2)))  # noqa: E731  (at rest by then)
    assert rms(est - true) < 0.5 * rms(meas - true), (rms(est - true), rms(meas - true))


def test_estimator_on_cortex_m7_and_without_malloc(tmp_path_factory, tmp_path):
    """The filter's state lives in the handle, its work on the stack: <name>.c with `noise:`
    compiles for a Cortex-M7 warning-free with no data or bss, and create_in + 20 solves
    allocate nothing (test_backends.py's checks, on this build)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_backends import CREATE_IN_DRIVER, M7
    out = built(tmp_path_factory, spec_text({"x": 1e-4, "y": 1e-4, "theta": 1e-4, "phi": 1e-4},
                                            tolerance=None, example="kinematic_car"))
    r = subprocess.run(["arm-none-eabi-gcc", *M7, "-DNH_CLOCK=board_clock", "kinematic_car.c",
                        "-o", str(tmp_path / "car.o")], cwd=out, capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr.lower(), r.stderr
    size = subprocess.run(["arm-none-eabi-size", str(tmp_path / "car.o")],
                          capture_output=True, text=True).stdout.splitlines()[1].split()
    assert int(size[1]) == 0 and int(size[2]) == 0
    (tmp_path / "drv.c").write_text(CREATE_IN_DRIVER)
    exe = tmp_path / "drv"
    r = subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", f"-I{out}",
                        str(tmp_path / "drv.c"), str(out / "libkinematic_car.a"), "-lm",
                        "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr.lower(), r.stderr
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, (r.returncode, r.stdout, r.stderr)
    assert int(r.stdout.split()[3]) == 0, r.stdout


@pytest.mark.parametrize("backend", ["riccati", "ipopt"])
def test_filter_with_delay_and_noise_rests_within_twice_the_box(tmp_path_factory, backend):
    """Issue 20's delay + noise scenario with the filter: the car with mpc.input_delay 0.25,
    the plant applying each input one sample late, sigma = 1e-4 on every state, 45 s."""
    tol = {"x": 0.01, "y": 0.002, "theta": 0.01, "phi": 0.02}
    out = built(tmp_path_factory, spec_text({s: 1e-4 for s in tol}, tolerance=tol,
                                            backend=backend, example="kinematic_car",
                                            input_delay=0.25))
    with Controller(out, max_time=10.0) as c:
        res = simulate(c, (0, 0.2, 0, 0), 45.0, noise=1e-4, seed=1)
        r = rest_report(res, c)
    assert r["rest_from"] is not None and r["restarts"] == 0, r
    assert r["max_dev_ratio"] <= 2.0 and r["path_last_third"] <= 0.02, r
    # the controller's belief in the last third is closer to the truth than the measurement
    k3 = int(np.ceil(2 * (len(res["t"]) - 1) / 3))
    err = lambda z: float(np.max(np.abs(z[k3:] - res["x"][k3:])))  # noqa: E731
    assert err(res["x_hat"]) < 0.5 * err(res["x_meas"])
