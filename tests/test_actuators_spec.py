"""`actuators:` (issue 36, item 1): the spec's field, its errors, the controller's state."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nhmpc_codegen.derive.expressions import SpecError
from nhmpc_codegen.derive.spec import spec_from_dict

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
CAR = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())


def car(actuators, state_weights=None, **changes):
    data = yaml.safe_load(yaml.safe_dump(CAR))
    data["actuators"] = actuators
    if state_weights is not None:
        data["cost"]["state_weights"] = state_weights
    elif actuators:
        n = sum(1 for u in data["inputs"] if isinstance(actuators, dict) and u in actuators)
        data["cost"]["state_weights"] = data["cost"]["state_weights"] + [1] * n
    data.update(changes)
    return data


def test_lag_on_both_inputs_extends_the_state_in_the_order_of_inputs():
    spec = spec_from_dict(car({"omega": {"lag": 0.05}, "v": {"lag": 0.1}}))
    assert spec.controller_states == ("x", "y", "theta", "phi", "w_v", "w_omega")
    assert [(a.input, a.kind, a.lag) for a in spec.actuators] == [("v", "lag", 0.1),
                                                                ("omega", "lag", 0.05)]
    assert spec.cost.state_weights == (1e-6, 1.0, 1.0, 1.0, 1.0, 1.0)


def test_an_input_without_an_entry_stays_a_velocity_input():
    spec = spec_from_dict(car({"v": {"acceleration": [-1, "1/2"]}}))
    assert spec.controller_states == ("x", "y", "theta", "phi", "w_v")
    (a,) = spec.actuators
    assert (a.input, a.kind, a.bounds) == ("v", "acceleration", (-1.0, 0.5))


def test_without_actuators_nothing_changes():
    spec = spec_from_dict(yaml.safe_load(yaml.safe_dump(CAR)))
    assert spec.actuators == () and spec.controller_states == spec.states and spec.drift == ()


BAD = {
    "unknown_input": ({"speed": {"lag": 0.1}}, "actuators.speed: 'speed' is not an input"),
    "lag_zero": ({"v": {"lag": 0}}, "actuators.v.lag: must be > 0, got 0"),
    "lag_negative": ({"v": {"lag": -0.1}}, "actuators.v.lag: must be > 0, got -0.1"),
    "lag_inf": ({"v": {"lag": float("inf")}}, "actuators.v.lag: must be finite"),
    "lag_nan": ({"v": {"lag": float("nan")}}, "actuators.v.lag: must be finite"),
    "lag_text": ({"v": {"lag": "fast"}}, "actuators.v.lag: expected a number"),
    "both": ({"v": {"lag": 0.1, "acceleration": [-1, 1]}},
             "actuators.v: give lag or acceleration, not both"),
    "neither": ({"v": {}}, "actuators.v: give exactly one of lag or acceleration"),
    "unknown_key": ({"v": {"tau": 0.1}}, "actuators.v.tau: unknown field"),
    "bounds_order": ({"v": {"acceleration": [1, -1]}},
                     "actuators.v.acceleration: lower bound 1 must be < upper bound -1"),
    "bounds_zero": ({"v": {"acceleration": [0, 1]}},
                    "actuators.v.acceleration: bounds must contain 0 strictly inside"),
    "bounds_len": ({"v": {"acceleration": [1]}}, "actuators.v.acceleration: expected 2 entries"),
    "bounds_inf": ({"v": {"acceleration": [-1, "1/0"]}}, "actuators.v.acceleration[1]"),
    "not_mapping": ([0.1], "actuators: expected a mapping"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_actuators_name_the_field(case):
    actuators, message = BAD[case]
    with pytest.raises(SpecError) as exc:
        spec_from_dict(car(actuators, state_weights=[1e-6, 1, 1, 1, 1]))
    assert str(exc.value).startswith(message), str(exc.value)


def test_state_weights_count_the_velocities():
    with pytest.raises(SpecError) as exc:
        spec_from_dict(car({"v": {"lag": 0.1}}, state_weights=[1e-6, 1, 1, 1]))
    assert str(exc.value) == "cost.state_weights: expected 5 weights, got 4"


@pytest.mark.parametrize("actuators,field,value,message", [
    ({"v": {"lag": 0.1}}, "setpoint", "runtime",
     "setpoint: a run-time setpoint is not supported with actuators"),
    ({"v": {"acceleration": [-1, 1]}}, "tolerance", {"x": 0.01},
     "tolerance: not supported with an acceleration input (actuators.v): at rest the input "
     "a = 0 keeps the velocity w_v"),
    ({"v": {"lag": 0.1}}, "tolerance", {"w_omega": 0.01}, "tolerance.w_omega: 'w_omega' is not a state"),
])
def test_fields_the_extended_system_does_not_handle_are_refused(actuators, field, value, message):
    with pytest.raises(SpecError) as exc:
        spec_from_dict(car(actuators, **{field: value}))
    assert str(exc.value).startswith(message), str(exc.value)


def test_tolerance_noise_and_delay_cover_the_velocities():
    """With lags, `tolerance:` and `noise:` may name the velocities w_<input> (a velocity left
    out: 0, as a state left out), and mpc.input_delay is accepted; the controller's system
    carries the box and the noise over (x, w)."""
    from nhmpc_codegen.derive.actuators import controller_spec, kinematic_spec
    data = car({"v": {"lag": 0.1}, "omega": {"lag": 0.05}},
               tolerance={"x": 0.01, "w_v": 0.02}, noise={"y": 1e-4, "w_omega": 1e-3})
    data["mpc"]["input_delay"] = 0.1
    spec = spec_from_dict(data)
    assert spec.tolerance == (0.01, 0.0, 0.0, 0.0, 0.02, 0.0)
    assert spec.noise == (0.0, 1e-4, 0.0, 0.0, 0.0, 1e-3)
    assert spec.mpc.input_delay == 0.1
    ext = controller_spec(spec)
    assert ext.tolerance == spec.tolerance and ext.noise == spec.noise
    assert kinematic_spec(spec).tolerance == (0.01, 0.0, 0.0, 0.0)


def test_omitted_weights_are_left_to_the_tuner_with_actuators():
    """One weight per state and velocity, to be tuned (study/tuning.py ties q_w to r)."""
    data = car({"v": {"lag": 0.1}})
    del data["cost"]["state_weights"]
    spec = spec_from_dict(data)
    assert spec.cost.tune_state and len(spec.cost.state_weights) == 5


def test_nhmpc_gen_exits_2_with_one_line_and_writes_nothing(tmp_path):
    spec = tmp_path / "car.yaml"
    spec.write_text(yaml.safe_dump(car({"v": {"lag": 0}}, state_weights=[1e-6, 1, 1, 1, 1])))
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out),
                           "--derive-only"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == ["error: actuators.v.lag: must be > 0, got 0"]
    assert "Traceback" not in proc.stderr and not out.exists()


def test_state_weights_of_the_wrong_type_count_the_velocities():
    with pytest.raises(SpecError) as exc:
        spec_from_dict(car({"v": {"lag": 0.1}}, state_weights={"x": 1}))
    assert str(exc.value) == "cost.state_weights: expected 'auto' or a list of 5 numbers, got a mapping"
