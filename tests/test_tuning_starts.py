"""The tuner validates from starts the controller may start from (issue 24, item 2): the
axis starts d +- 0.2 e_i move towards d until they are strictly inside state_bounds and
path_constraints and inside the domain and its rows; before, a start beyond a bound gave a
loop that could not move (status 8 at every step) and a false 'not every validation loop
converged'."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import parse_spec
from nhmpc_codegen.study.tuning import admissible, validation_starts

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def test_starts_move_inside_state_bounds_path_constraints_and_the_domain():
    text = (FIXTURES / "rear_axle_car.yaml").read_text(encoding="utf-8")   # phi in [-0.15, 0.15]
    text += "path_constraints: {bay: {expr: x + y, bounds: [-0.12, .inf]}}\n"
    spec = parse_spec(text)
    domain = derive(spec).domain
    starts = np.array(validation_starts(spec, domain))
    assert len(starts) == 2 * spec.n_x
    for x0 in starts:
        assert admissible(spec, domain, x0)
        assert -0.15 < x0[3] < 0.15 and x0[0] + x0[1] > -0.12
    # along phi both offsets halve once (0.2 -> 0.1); along x and y the wall x + y >= -0.12
    # halves the negative one (-0.2 -> -0.1); theta's stay 0.2 and so do x's and y's positive
    offsets = sorted(np.round(np.abs(starts).sum(axis=1), 12))
    assert offsets == [0.1] * 4 + [0.2] * 4


def test_a_start_that_cannot_be_made_admissible_is_left_out():
    text = (FIXTURES / "rear_axle_car.yaml").read_text(encoding="utf-8")
    # theta pinned to within 1e-4 of the setpoint: 0.2 / 2^6 = 0.003 is still outside
    text = text.replace("state_bounds: {phi: [-0.15, 0.15]}",
                        "state_bounds: {phi: [-0.15, 0.15], theta: [-0.0001, 0.0001]}")
    spec = parse_spec(text)
    starts = validation_starts(spec, derive(spec).domain)
    assert len(starts) == 2 * spec.n_x - 2
    assert all(x0[2] == 0.0 for x0 in starts)
