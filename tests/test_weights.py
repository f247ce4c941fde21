"""Run-time cost weights (<name>_set_weights, Controller.set_weights): the weights q_i, r_j
of eq:MPC_cost are parameters of the generated stage functions, so a controller built with
weights A and switched to B behaves bit for bit like one built with B."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.run.sim import simulate
from test_closed_loop import MAX_TIME, build, make_spec

Q_B, R_B = (1e-4, 1.0, 0.5, 2.0), (1e-8, 3e-9)


@pytest.fixture(scope="module")
def cars(tmp_path_factory):
    """The kinematic car built with the paper's weights (A) and with weights B."""
    out = {}
    for tag, q, r in (("A", None, None), ("B", Q_B, R_B)):
        spec = make_spec("kinematic_car", backend="riccati", horizon=30)
        if q is not None:
            spec = dataclasses.replace(spec, cost=dataclasses.replace(spec.cost, state_weights=q,
                                                                      input_weights=r))
        out[tag] = tmp_path_factory.mktemp(f"car_{tag}")
        build(spec, derive(spec).cost, out[tag])
    return out


def test_set_weights_equals_a_rebuild(cars):
    x0 = [0.0, 0.2, 0.0, 0.0]
    with Controller(cars["B"], max_time=MAX_TIME) as cb:
        ref = simulate(cb, x0, 5.0)
    with Controller(cars["A"], max_time=MAX_TIME) as ca_:
        q, r = ca_.weights
        np.testing.assert_array_equal(q, [1e-6, 1, 1, 1])
        np.testing.assert_array_equal(r, [1e-9, 1e-9])
        ca_.set_weights(Q_B, R_B)
        np.testing.assert_array_equal(ca_.weights[0], Q_B)
        got = simulate(ca_, x0, 5.0)
    np.testing.assert_array_equal(got["u"], ref["u"])
    np.testing.assert_array_equal(got["x"], ref["x"])
    # and the weights matter: the paper's weights steer differently
    with Controller(cars["A"], max_time=MAX_TIME) as ca_:
        other = simulate(ca_, x0, 5.0)
    assert np.max(np.abs(other["u"] - ref["u"])) > 1e-3


@pytest.mark.parametrize("q, r", [((1, 1, 1, 0.0), (1, 1)), ((1, 1, 1, -1), (1, 1)),
                                  ((1, 1, 1, float("nan")), (1, 1)), ((1, 1, 1, 1), (1, float("inf"))),
                                  ((1, 1, 1), (1, 1)), ((1, 1, 1, 1), (1,))])
def test_invalid_weights_are_refused_and_change_nothing(cars, q, r):
    with Controller(cars["A"], max_time=MAX_TIME) as c:
        with pytest.raises(ValueError, match="weights"):
            c.set_weights(q, r)
        np.testing.assert_array_equal(c.weights[0], [1e-6, 1, 1, 1])
        np.testing.assert_array_equal(c.weights[1], [1e-9, 1e-9])
