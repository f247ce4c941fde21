"""The scale-invariant OCP (issue: solve in dilation-scaled privileged coordinates).

The NLP's variables are z_hat = delta_{1/rho} z(x; d), u_hat = u / rho^s (scaling.py,
nhmpc_runtime.h).  Checked here on the real generated C (gcc, Ipopt, cffi):
- the chart and its exact inverse, and the z-dynamics against an independent RK4 in x
  (numpy on a lambdified G, not the CasADi code under test);
- dilation invariance on a vehicle that is exactly its own homogeneous approximation
  (Brockett's integrator): cold solves from delta_lambda(x0) give the same u / lambda;
- state bounds (a rear-axle car with a steering limit) and the vehicle's domain
  (tan(phi) is singular at phi = pi/2);
- run-time setpoints with a steered setpoint phi_d != 0, and long seed closed loops.
"""
from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.emit.ocp import parameters, stage_functions
from nhmpc_codegen.derive.spec import load_spec

from test_closed_loop import MAX_TIME, backend, build, built, make_spec, design_cost  # noqa: F401
from test_runtime_setpoint import runtime_controllers, spec_with  # noqa: F401

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_chart_inverse_and_z_dynamics',
    'test_fused_stage_derivatives',
    'test_chart_inverse_is_exact_symbolically',
    'test_dilation_invariance_on_brockett_integrator',
    'test_state_out_of_bounds_status',
    'test_fixed_setpoint_outside_domain_exits_2',
)

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = Path(__file__).resolve().parent / "fixtures"
DEG = math.pi / 180
OK_STATUSES = (0, 1)


def fixture_spec(name, **solver):
    spec = load_spec(FIXTURES / f"{name}.yaml")
    return dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=MAX_TIME, **solver))


@pytest.fixture(scope="module")
def fixtures_built(tmp_path_factory):
    cache = {}

    def get(name, cost_type="tailored"):
        if (name, cost_type) not in cache:
            spec = fixture_spec(name)
            if cost_type == "quadratic":     # Q = I, R = I, as in test_closed_loop
                spec = dataclasses.replace(spec, cost=dataclasses.replace(
                    spec.cost, type="quadratic", state_weights=(1.0,) * spec.n_x,
                    input_weights=(1.0,) * spec.n_u))
            out = tmp_path_factory.mktemp(f"{name}_{cost_type}")
            build(spec, derive(spec).cost, out)
            cache[(name, cost_type)] = out
        return cache[(name, cost_type)]
    return get


# ------------------------------------------------------------------ chart and z-dynamics
def rk4_x(G, x, u, dt, m):
    """Independent reference: RK4 with m substeps on x' = G(x) u (numpy)."""
    h = dt / m
    f = lambda v: np.asarray(G(*v), float) @ u  # noqa: E731
    for _ in range(m):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("name", ["unicycle", "kinematic_car", "one_trailer", "two_trailers"])
def test_chart_inverse_and_z_dynamics(name):
    spec = load_spec(ROOT / "examples" / f"{name}.yaml")
    des = derive(spec)
    f = {g.name()[len(spec.name) + 1:]: g for g in stage_functions(spec, des.cost)}
    G = sp.lambdify(spec.state_symbols, spec.G, "numpy")
    d = np.array(spec.setpoint_float)
    r = np.array(des.nilpotent.r, float)
    rng = np.random.default_rng(7)
    for rho in (1.0, 1e-2, 1e-5):
        p = parameters(d, rho, des.cost)
        for _ in range(3):
            xi = rng.normal(size=spec.n_x) * 0.3 * rho
            u = rng.normal(size=spec.n_u) * 0.3 * rho
            zh = np.array(f["chart"](xi, p)).ravel()
            back = np.array(f["chart_inv"](zh, p)).ravel()
            np.testing.assert_allclose(back, xi, rtol=1e-12, atol=1e-15 * rho)
            # z_hat(x; rho) = z(x; 1) / rho^r: the dilation
            np.testing.assert_allclose(zh * rho ** r, np.array(f["chart"](xi, parameters(d, 1.0, des.cost))).ravel(),
                                       rtol=1e-12, atol=1e-300)
            zn = np.array(f["F"](zh, u / rho, p)).ravel()
            xn = rk4_x(G, d + xi, u, spec.mpc.sampling_time, spec.mpc.substeps)
            ref = np.array(f["chart"](xn - d, p)).ravel()
            np.testing.assert_allclose(zn, ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["kinematic_car", "two_trailers"])
def test_fused_stage_derivatives(name):
    """stage_derivs (the riccati backend's one call per stage) against central differences
    of F and l, and against the separate F_jac, l_grad and stage_hess"""
    spec = load_spec(ROOT / "examples" / f"{name}.yaml")
    des = derive(spec)
    f = {g.name()[len(spec.name) + 1:]: g for g in stage_functions(spec, des.cost)}
    nx, nu = spec.n_x, spec.n_u
    rng = np.random.default_rng(3)
    p = parameters(np.array(spec.setpoint_float), 0.05, des.cost)
    zh, uh, lam = rng.uniform(-1, 1, nx), rng.uniform(-1, 1, nu), rng.normal(size=nx)
    Fz, Fu, g, Hl = (np.array(v) for v in f["stage_derivs"](zh, uh, lam, 0.7, p))
    w0, h = np.concatenate([zh, uh]), 1e-6

    def at(w, fn):
        return np.array(fn(w[:nx], w[nx:])).ravel()

    def central(fn):
        return np.column_stack([(at(w0 + h * e, fn) - at(w0 - h * e, fn)) / (2 * h)
                                for e in np.eye(nx + nu)])

    np.testing.assert_allclose(np.hstack([Fz, Fu]), central(lambda z, u: f["F"](z, u, p)),
                               rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(g.ravel(), central(lambda z, u: f["l"](z, u, p)).ravel(),
                               rtol=1e-6, atol=1e-7)
    lag_grad = lambda z, u: (0.7 * np.array(f["l_grad"](z, u, p)).ravel()  # noqa: E731
                             - np.hstack([np.array(m) for m in f["F_jac"](z, u, p)]).T @ lam)
    Hfd = central(lag_grad)
    np.testing.assert_allclose(np.tril(Hl), np.tril(Hfd), rtol=1e-5, atol=1e-6)
    sep = [np.array(v) for v in (*f["F_jac"](zh, uh, p), f["l_grad"](zh, uh, p),
                                 f["stage_hess"](zh, uh, lam, 0.7, p))]
    for fused, one in zip((Fz, Fu, g, Hl), sep):
        np.testing.assert_allclose(fused, one, rtol=1e-12, atol=1e-14)


def test_chart_inverse_is_exact_symbolically():
    """y(z) is the exact inverse of z(y) (eq:Trafo2Bellaiche), e.g. for the car at phi_d = 0.3,
    where Bellaiche's second step changes the coordinates."""
    data = dict(__import__("yaml").safe_load((ROOT / "examples" / "kinematic_car.yaml").read_text()))
    data["setpoint"] = [0, 0, 0, 0.3]
    from nhmpc_codegen.derive.spec import spec_from_dict
    ch = derive(spec_from_dict(data)).cost.chart
    assert ch.z_of_y != tuple(ch.y_symbols)         # step 2 is not the identity here
    for zj, back in zip(ch.z_symbols, ch.z_of_y):
        e = back.subs(dict(zip(ch.y_symbols, ch.y_of_z)), simultaneous=True)
        assert sp.expand(e - zj) == 0


# ------------------------------------------------------------------ dilation invariance
def test_dilation_invariance_on_brockett_integrator(fixtures_built):
    """Exactly homogeneous vehicle: cold solves from delta_lambda(x0) for lambda = 1 ... 1e-6
    give u / lambda equal to 1e-6 relative, with iteration counts within +-3."""
    out = fixtures_built("brockett")
    x0 = np.array([0.3, -0.2, 0.25])
    us, its = [], []
    for lam in (1.0, 1e-2, 1e-4, 1e-6):
        with Controller(out, max_time=MAX_TIME) as c:
            u, st = c.solve(x0 * np.array([lam, lam, lam ** 2]))
        assert st.status == 0, st
        us.append(u / lam)
        its.append(st.iterations)
    assert np.linalg.norm(us[0]) > 0.1                  # a real manoeuvre, not u = 0
    for v in us[1:]:
        np.testing.assert_allclose(v, us[0], rtol=1e-6)
    assert max(its) - min(its) <= 3, its


# ------------------------------------------------------------------ state bounds, domain
def test_state_bounds_rear_axle_car_parks_within_steering_limit(fixtures_built):
    spec = fixture_spec("rear_axle_car")
    lo, hi = spec.state_bounds[3]
    res_x, statuses = [], []
    with Controller(fixtures_built("rear_axle_car"), max_time=MAX_TIME) as c:
        x = np.array([0, 0.2, 0, 0.0])
        for _ in range(120):
            u, st = c.solve(x)
            statuses.append(st.status)
            # the plan respects the bound at every sample (to Ipopt's acceptable level 1e-4)
            assert np.all(st.plan_x[1:, 3] >= lo - 1e-4) and np.all(st.plan_x[1:, 3] <= hi + 1e-4)
            x = c.plant_step(x, u)
            res_x.append(x)
    res_x = np.array(res_x)
    assert np.max(np.abs(res_x[:, 3])) <= hi + 1e-4
    assert np.max(np.abs(res_x[:, 3])) >= hi - 1e-3     # the limit is active
    assert math.hypot(res_x[-1, 0], res_x[-1, 1]) <= 1e-3 and abs(res_x[-1, 2]) <= 1e-2
    assert 8 not in statuses


def test_state_bounds_quadratic_baseline_still_stalls(fixtures_built):
    with Controller(fixtures_built("rear_axle_car", "quadratic"), max_time=MAX_TIME) as c:
        x = np.array([0, 0.2, 0, 0.0])
        for _ in range(60):
            u, st = c.solve(x)
            x = c.plant_step(x, u)
    assert abs(x[1]) >= 0.9 * 0.2


def test_state_out_of_bounds_status(fixtures_built):
    with Controller(fixtures_built("rear_axle_car"), max_time=MAX_TIME) as c:
        u, st = c.solve([0, 0.2, 0, 0.2])               # phi beyond 0.15
        assert st.status_name == "state_out_of_bounds" and st.status == 8
        assert np.all(u == 0)
        u, st = c.solve([0, 0.2, 0, 0.0])
        assert st.status in OK_STATUSES


def test_fixed_setpoint_outside_domain_exits_2(tmp_path):
    text = (FIXTURES / "rear_axle_car.yaml").read_text()
    text = text.replace("setpoint: [0, 0, 0, 0]", "setpoint: [0, 0, 0, pi/2]")
    text = text.replace("state_bounds: {phi: [-0.15, 0.15]}\n", "")
    (tmp_path / "pole.yaml").write_text(text)
    r = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(tmp_path / "pole.yaml"),
                        "-o", str(tmp_path / "out")], capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def rear_runtime(tmp_path_factory):
    spec = fixture_spec("rear_axle_car_runtime")
    des = derive(spec)
    assert des.domain.conditions == ("cos(phi) != 0",)
    out = tmp_path_factory.mktemp("rear_rt")
    build(spec, des.cost, out)
    return out


def test_runtime_setpoint_at_the_pole_refused_and_state_at_pole_invalid(rear_runtime):
    with Controller(rear_runtime, max_time=MAX_TIME) as c:
        with pytest.raises(ValueError, match="rejected"):
            c.set_setpoint([0, 0, 0, math.pi / 2])
        with pytest.raises(ValueError, match="rejected"):
            c.set_setpoint([0.3, 0.1, 0.2, -math.pi / 2])
        c.set_setpoint([0.3, 0.1, 0.2, 0.3])                   # a regular point is accepted
        u, st = c.solve([0.0, 0.0, 0.0, math.pi / 2])           # a measured state at the pole
        assert st.status == 5 and st.status_name == "invalid_input"
        assert np.all(u == 0)
        u, st = c.solve([0.0, 0.0, 0.0, 0.0])
        assert st.status in OK_STATUSES and np.linalg.norm(u) > 0


# ------------------------------------------------------------------ run-time steered setpoints
@pytest.mark.parametrize("x0, d", [([0, 0, 0, 0], [0.3, -0.2, 0.5, 0.3]),
                                   ([0.5, 0.3, 0.6, 0], [-0.3, 0.1, -0.4, 0.3])])
def test_car_reaches_steered_runtime_setpoint(runtime_controllers, x0, d):
    """phi_d != 0 behaves like phi_d = 0: within 30 s <= 1e-4 m and <= 1e-3 rad off."""
    with Controller(runtime_controllers["kinematic_car"], max_time=MAX_TIME) as c:
        c.set_setpoint(d)
        x, statuses = np.asarray(x0, float), []
        for _ in range(120):
            u, st = c.solve(x)
            statuses.append(st.status)
            x = c.plant_step(x, u)
    dev = x - np.asarray(d)
    assert math.hypot(dev[0], dev[1]) <= 1e-4, dev
    assert np.max(np.abs(dev[2:])) <= 1e-3, dev
    assert all(s in OK_STATUSES for s in statuses[1:]), statuses


# ------------------------------------------------------------------ long seed closed loops
INF = math.inf


@pytest.mark.parametrize("name, x0, T, tol", [      # tol: the paper's end states (Sec. 5)
    ("kinematic_car", [0, 0.2, 0, 0], 30.0, [INF, 1e-6, 0.01 * DEG, INF]),
    ("one_trailer", [0, 0.3, 0, 0], 40.0, [0.2e-3, 0.5e-3, 2 * DEG, 0.5 * DEG]),
    ("two_trailers", [-0.4, 0.2, 0, 0, 0], 30.0, [INF, 0.2e-3, INF, 0.03 * DEG, 0.002 * DEG]),
])
def test_seed_closed_loops_twice_the_paper_time(built, name, x0, T, tol):
    """Twice the paper's time, deadline out of the way: after the first step only ok /
    acceptable, and the final deviations at least as small as the paper's end states,
    here within a factor 1000 of them (the scaled NLP keeps converging near d)."""
    with Controller(built(name), max_time=MAX_TIME) as c:
        x, statuses = np.asarray(x0, float), []
        for _ in range(int(round(T / c.dt))):
            u, st = c.solve(x)
            statuses.append(st.status)
            x = c.plant_step(x, u)
    assert all(s in OK_STATUSES for s in statuses[1:]), statuses
    assert np.all(np.abs(x) <= 1e-3 * np.asarray(tol)), x
