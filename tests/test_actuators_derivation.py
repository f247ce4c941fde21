"""The extended system of `actuators:` (issue 36, item 2) against values derived by hand.

The car of the paper (l = 0.2) with a lag of 0.1 s on v and 0.05 s on omega.  By hand, from
the construction (derive/actuators.py's docstring, the paper's Sec. 3 for the kinematic part):
the car's privileged coordinates have weights r = (1, 1, 2, 3) and its inputs s = (1, 1); the
velocity states w_v, w_omega take the weights of the inputs they replace, 1 and 1, and the
commands keep 1.  Its nilpotent approximation with the velocities as inputs is
z1' = w_v, z2' = w_omega, z3' = -z2 w_v, z4' = -z3 w_v (z = (x, phi, -theta/5, y/5)), and the
actuators add w_v' = (u_v - w_v)/0.1, w_omega' = (u_omega - w_omega)/0.05.  The degree
d = 2 * 1 * 1 * 2 * 3 * 1 * 1 = 12; the exponents d/r = (12, 12, 6, 4, 12, 12) and d/s =
(12, 12) have the common divisor 2, which would leave 2 < 3 on z4, so d stays 12.
"""
from __future__ import annotations

import random
from pathlib import Path

import pytest
import sympy as sp
import yaml

from nhmpc_codegen.derive.actuators import (check_extended_homogeneity, check_extended_orders,
                                            controller_spec)
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.privileged import DerivationBug
from nhmpc_codegen.derive.spec import spec_from_dict

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
UNSEEN = Path(__file__).resolve().parent.parent / "bench" / "unseen"


def with_actuators(path, actuators):
    data = yaml.safe_load(Path(path).read_text())
    data["actuators"] = actuators
    n = sum(1 for u in data["inputs"] if u in actuators)
    cost = data.setdefault("cost", {})
    cost["state_weights"] = list(cost.get("state_weights") or [1] * len(data["states"])) + [1] * n
    cost.setdefault("input_weights", [1e-9] * len(data["inputs"]))
    return spec_from_dict(data)


@pytest.fixture(scope="module")
def car():
    return derive(with_actuators(EXAMPLES / "kinematic_car.yaml",
                                 {"v": {"lag": 0.1}, "omega": {"lag": 0.05}}))


def test_weights_of_the_extended_state_and_inputs(car):
    assert car.actuated.r == (1, 1, 2, 3, 1, 1)
    assert car.actuated.s == (1, 1)
    assert car.actuated.tau == 0
    assert car.cost.chart.r == (1, 1, 2, 3, 1, 1) and car.cost.chart.s == (1, 1)


def test_homogeneous_approximation_by_hand(car):
    z1, z2, z3, z4 = sp.symbols("z1:5", real=True)
    wv, wo = sp.symbols("w_v w_omega", real=True)
    assert car.actuated.z_symbols[4:] == (wv, wo)
    expected = (wv, wo, -z2 * wv, -z3 * wv, -10 * wv, -20 * wo)
    assert all(sp.expand(a - b) == 0 for a, b in zip(car.actuated.drift, expected))
    assert car.actuated.input_fields == ((0, 0, 0, 0, 10, 0), (0, 0, 0, 0, 0, 20))


def test_tailored_cost_of_the_same_construction(car):
    assert car.tailored.degree == 12
    assert tuple(car.tailored.state_exponents) == (12, 12, 6, 4, 12, 12)
    assert tuple(car.tailored.input_exponents) == (12, 12)
    x, y, theta, phi = sp.symbols("x y theta phi", real=True)
    wv, wo = sp.symbols("w_v w_omega", real=True)
    expected = (x, phi, -theta / 5, y / 5, wv, wo)
    assert all(sp.expand(a - b) == 0 for a, b in zip(car.tailored.coordinates, expected))


def test_homogeneity_identity_at_random_points(car):
    """f0(delta_a (z, w), Delta_a u) = delta_a f0(z, w, u), evaluated at random numbers
    (independent of the module's symbolic check)."""
    a = car.actuated
    f0 = [d + sum(col[i] * u for col, u in zip(a.input_fields, a.u_symbols))
          for i, d in enumerate(a.drift)]
    rng = random.Random(36)
    for _ in range(5):
        lam = rng.uniform(0.1, 3.0)
        pt = {v: rng.uniform(-1, 1) for v in a.z_symbols + a.u_symbols}
        dil = {v: lam ** k * pt[v] for v, k in zip(a.z_symbols, a.r)}
        dil.update({u: lam ** k * pt[u] for u, k in zip(a.u_symbols, a.s)})
        for fi, ri in zip(f0, a.r):
            assert float(fi.subs(dil)) == pytest.approx(lam ** ri * float(fi.subs(pt)), rel=1e-12,
                                                        abs=1e-14)


def test_the_checks_catch_a_wrong_weight_and_a_wrong_approximation(car):
    a = car.actuated
    f0 = [d + sum(col[i] * u for col, u in zip(a.input_fields, a.u_symbols))
          for i, d in enumerate(a.drift)]
    with pytest.raises(DerivationBug):      # w_v with weight 2 instead of the input's 1
        check_extended_homogeneity(f0, a.z_symbols, a.r[:4] + (2, 1), a.u_symbols, a.s)
    z1, z2, z3, z4 = a.z_symbols[:4]
    wv = a.z_symbols[4]
    with pytest.raises(DerivationBug):      # a degree-0 part that is not the approximation's
        check_extended_orders([wv * (1 + z2)], [2 * wv], a.z_symbols, a.r, a.u_symbols, a.s)
    with pytest.raises(DerivationBug):      # a term of too low order in z3' (weight 2)
        check_extended_orders([0, 0, wv], [0, 0, 0], a.z_symbols, a.r, a.u_symbols, a.s)


def test_controller_spec_is_the_extended_model(car):
    spec = car.controller_spec
    assert spec.states == ("x", "y", "theta", "phi", "w_v", "w_omega")
    x, y, theta, phi, wv, wo = sp.symbols("x y theta phi w_v w_omega", real=True)
    expected = (wv * sp.cos(theta) * sp.cos(phi), wv * sp.sin(theta) * sp.cos(phi),
                5 * wv * sp.sin(phi), wo, -10 * wv, -20 * wo)
    assert all(sp.simplify(a - b) == 0 for a, b in zip(spec.drift, expected))
    assert spec.G == sp.Matrix([[0, 0], [0, 0], [0, 0], [0, 0], [10, 0], [0, 20]])
    assert spec.setpoint == (0,) * 6


def test_lemma1_witnesses_are_the_kinematic_ones_at_rest(car):
    kin = derive(spec_from_dict(yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())))
    assert car.actuated.witnesses.states == tuple(tuple(x) + (0.0, 0.0)
                                                  for x in kin.witnesses.states)
    assert len(car.actuated.witnesses.states) == 3


def test_acceleration_input_beside_a_direct_one():
    d = derive(with_actuators(EXAMPLES / "kinematic_car.yaml", {"v": {"acceleration": [-1, 1]}}))
    a = d.actuated
    wv = sp.Symbol("w_v", real=True)
    z1, z2, z3, z4 = sp.symbols("z1:5", real=True)
    omega = sp.Symbol("omega", real=True)
    assert a.r == (1, 1, 2, 3, 1) and a.s == (1, 1)
    assert all(sp.expand(p - q) == 0 for p, q in zip(a.drift, (wv, 0, -z2 * wv, -z3 * wv, 0)))
    # omega stays a velocity input: its column is Z_omega^[-1] = d/dz2, v's is d/dw_v
    assert a.input_fields == ((0, 0, 0, 0, 1), (0, 1, 0, 0, 0))
    assert omega in a.u_symbols
    assert tuple(d.tailored.state_exponents) == (12, 12, 6, 4, 12)
    spec = d.controller_spec
    assert spec.input_bounds == ((-1.0, 1.0), (-1.0, 1.0))
    assert spec.state_bounds[4] == (-1.0, 1.0)     # input_bounds.v bound the velocity w_v
    assert spec.bounded_states == (4,)


# d = 2 prod r, reduced by the largest common divisor that keeps every exponent >= 3 (the
# paper's Sec. 5.4); the velocities add exponents d/1 = d, which every divisor of d keeps
@pytest.mark.parametrize("vehicle,r,d", [
    ("unicycle", (1, 1, 2), 4), ("kinematic_car", (1, 1, 2, 3), 12),
    ("one_trailer", (1, 1, 2, 3), 12), ("two_trailers", (1, 1, 2, 3, 4), 12)])
def test_seed_vehicles_with_lag_on_every_input(vehicle, r, d):
    path = EXAMPLES / f"{vehicle}.yaml"
    inputs = yaml.safe_load(path.read_text())["inputs"]
    design = derive(with_actuators(path, {u: {"lag": 0.1} for u in inputs}))
    m = len(inputs)
    assert design.actuated.r == r + (1,) * m
    assert design.tailored.degree == d
    assert tuple(design.tailored.state_exponents) == tuple(d // k for k in r) + (d,) * m
    assert tuple(design.tailored.input_exponents) == (d,) * m


def test_a_vehicle_nobody_tuned():
    """bench/unseen's fire truck: the derivation of its extended system verifies too."""
    path = UNSEEN / "fire_truck.yaml"
    inputs = yaml.safe_load(path.read_text())["inputs"]
    spec = with_actuators(path, {inputs[0]: {"lag": 0.2}})
    design = derive(spec)
    kin = design.nilpotent
    assert design.actuated.r == tuple(kin.r) + (1,)
    assert controller_spec(spec).states == spec.states + (f"w_{inputs[0]}",)


def test_report_and_design_json_show_the_extended_system(car):
    from nhmpc_codegen.emit.report import design_dict, report_markdown
    text = report_markdown(car)
    assert "## The drive: actuators and the extended system (issue 36)" in text
    assert r"$r = (1, 1, 2, 3, 1, 1)$ on $(z, w)$" in text
    assert r"e = (12, 12, 6, 4, 12, 12)" in text
    assert r"$x_0 = (0, 0.2, 0, 0, 0, 0)$" in text
    data = design_dict(car)
    assert data["actuators"]["controller_states"] == ["x", "y", "theta", "phi", "w_v", "w_omega"]
    assert data["actuators"]["homogeneity"] == {"r": [1, 1, 2, 3, 1, 1], "s": [1, 1], "tau": 0}
    assert data["actuators"]["homogeneous_approximation"]["drift"] == \
        ["w_v", "w_omega", "-w_v*z2", "-w_v*z3", "-10*w_v", "-20*w_omega"]
    assert data["cost"]["state_exponents"] == [12, 12, 6, 4, 12, 12]
