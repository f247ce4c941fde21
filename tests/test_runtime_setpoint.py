"""setpoint: runtime -- privileged coordinates z(x; d) symbolic in the setpoint."""
from __future__ import annotations

import math
import random
import zlib
from pathlib import Path

import pytest
import sympy as sp
import yaml

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.lie_algebra import lie_algebra_at_setpoint
from nhmpc_codegen.derive.privileged import privileged_coordinates
from nhmpc_codegen.derive.spec import spec_from_dict

from test_derivation import independent_order, value_at

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_unicycle_runtime_coordinates_are_eq_trafo_unicycle',
    'test_runtime_coordinates_match_fixed_derivation_at_10_setpoints[unicycle]',
    'test_regular_region_is_reported',
    'test_car_reaches_three_setpoints_including_steered_one',
    'test_invalid_setpoints_are_refused',
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
VEHICLES = ("unicycle", "kinematic_car", "one_trailer", "two_trailers")


def spec_with(name, setpoint):
    data = yaml.safe_load((EXAMPLES / f"{name}.yaml").read_text())
    data["setpoint"] = setpoint
    return spec_from_dict(data)


_RUNTIME = {}


def runtime_design(name):
    if name not in _RUNTIME:
        _RUNTIME[name] = derive(spec_with(name, "runtime"))
    return _RUNTIME[name]


def random_setpoint(name, rng):
    """Angles in (-pi, pi), trailer articulation within +-0.5 rad, steering within +-1.2 rad."""
    th = rng.uniform(-math.pi, math.pi)
    d = [rng.uniform(-2, 2), rng.uniform(-2, 2), th]
    if name == "kinematic_car":
        d.append(rng.uniform(-1.2, 1.2))
    elif name == "one_trailer":
        d.append(th + rng.uniform(-0.5, 0.5))
    elif name == "two_trailers":
        t1 = th + rng.uniform(-0.5, 0.5)
        d += [t1, t1 + rng.uniform(-0.5, 0.5)]
    return [round(v, 6) for v in d]


def test_unicycle_runtime_coordinates_are_eq_trafo_unicycle():
    des = runtime_design("unicycle")
    spec = des.spec
    x1, x2, x3 = spec.state_symbols
    d1, d2, d3 = spec.setpoint
    assert [s.name for s in spec.setpoint] == ["x_d", "y_d", "theta_d"]
    y_paper = [(x1 - d1) * sp.cos(d3) + (x2 - d2) * sp.sin(d3), x3 - d3,
               (x1 - d1) * sp.sin(d3) - (x2 - d2) * sp.cos(d3)]
    for a, e in zip(des.privileged.z, y_paper):
        assert sp.simplify(a - e) == 0
    assert des.lie.weights == (1, 1, 2)


@pytest.mark.parametrize("name", VEHICLES)
def test_runtime_coordinates_match_fixed_derivation_at_10_setpoints(name):
    des = runtime_design(name)
    spec_rt = des.spec
    x = spec_rt.state_symbols
    rng = random.Random(zlib.crc32(name.encode()) % 1000 + 17)   # hash() differs per process
    for trial in range(10):     # 20 until the suite outgrew its time (each costs a derivation)
        d = random_setpoint(name, rng)
        fixed = spec_with(name, d)
        lie = lie_algebra_at_setpoint(fixed)
        assert lie.weights == des.lie.weights
        z_fixed = privileged_coordinates(fixed, lie).z
        at_d = dict(zip(spec_rt.setpoint, fixed.setpoint))
        z_rt = [sp.sympify(z).subs(at_d) for z in des.privileged.z]
        for _ in range(3):  # compare as functions of x, at random states, to 25 digits
            pt = {xi: sp.Rational(rng.randint(-1000, 1000), 997) for xi in x}
            for a, b in zip(z_rt, z_fixed):
                assert abs(value_at(a - b, pt)) < 1e-20, (name, d)
        if trial < 2:  # independent check of the non-holonomic orders at that d
            fields = [list(f) for f in fixed.vector_fields]
            orders = [independent_order(sp.expand(z), fields, x, fixed.setpoint, w)
                      for z, w in zip(z_rt, des.lie.weights)]
            assert tuple(orders) == des.lie.weights, (name, d)


def test_regular_region_is_reported():
    # two trailers: the adapted frame degenerates at a jackknifed first trailer
    det = runtime_design("two_trailers").privileged.frame_determinant
    spec = runtime_design("two_trailers").spec
    s = {v.name: v for v in spec.setpoint}
    at = lambda th, th1: float(det.subs({s["theta_d"]: th, s["theta1_d"]: th1}))  # noqa: E731
    assert abs(at(0.3, 0.3)) > 1.0
    assert abs(at(0.0, math.pi / 2)) < 1e-9


# ------------------------------------------------------------------ compiled controller
DEG = math.pi / 180


@pytest.fixture(scope="module")
def runtime_controllers(tmp_path_factory):
    """The unicycle and the car generated with setpoint: runtime, built once."""
    from test_closed_loop import build, MAX_TIME
    import dataclasses
    out = {}
    for name in ("unicycle", "kinematic_car"):
        spec = spec_with(name, "runtime")
        spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=MAX_TIME))
        d = tmp_path_factory.mktemp(f"{name}_rt")
        build(spec, runtime_design(name).cost, d)
        out[name] = d
    return out


def drive_through(outdir, x0, setpoints, duration=15.0):
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    finals = []
    with Controller(outdir, max_time=10.0) as c:
        x = x0
        for d in setpoints:
            c.set_setpoint(d)                       # at run time: no regeneration, no rebuild
            res = simulate(c, x, duration)
            assert np.allclose(res["status"] >= 0, True)
            finals.append(res["x"][-1] - np.asarray(d))
            x = res["x"][-1]
    return finals


import numpy as np  # noqa: E402


def test_unicycle_reaches_three_setpoints_in_sequence(runtime_controllers):
    setpoints = [[0.5, 0.3, math.pi / 4], [-0.4, 0.6, 2.5], [0.2, -0.5, -1.0]]
    for dev in drive_through(runtime_controllers["unicycle"], [0, 0, 0], setpoints):
        assert math.hypot(dev[0], dev[1]) <= 1e-3
        assert abs(dev[2]) <= 0.1 * DEG


def test_car_reaches_three_setpoints_including_steered_one(runtime_controllers):
    setpoints = [[0.0, 0.0, 0.0, 0.0], [0.5, 0.3, 0.6, 0.0], [-0.3, 0.1, -0.4, 0.3]]  # last: phi_d = 0.3
    for dev in drive_through(runtime_controllers["kinematic_car"], [0, 0.2, 0, 0], setpoints):
        assert math.hypot(dev[0], dev[1]) <= 1e-3
        assert abs(dev[2]) <= 0.1 * DEG


def test_invalid_setpoints_are_refused(runtime_controllers, tmp_path):
    from nhmpc_codegen.run.controller import Controller
    with Controller(runtime_controllers["kinematic_car"]) as c:
        for bad, why in (([math.nan, 0, 0, 0], "d_1 = nan is not finite"),
                         ([0, math.inf, 0, 0], "d_2 = inf is not finite"),
                         ([2e12, 0, 0, 0], r"\|d_1\| = 2e\+12 exceeds 1e\+12")):
            with pytest.raises(ValueError, match="rejected: " + why):
                c.set_setpoint(bad)
        c.set_setpoint([1e9, -3e9, 0.3, 0.1])          # a site's own frame: accepted
        c.set_setpoint([0.1, 0.2, 0.3, 0.1])
        u, st = c.solve([0.1, 0.2, 0.3, 0.1])
        assert st.setpoint.tolist() == [0.1, 0.2, 0.3, 0.1]
