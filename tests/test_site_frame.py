"""A site's own coordinates (issue 34, item 5): setpoints and states 1e9-1e10 m out, or at a
UTM northing of 5e6 m, are states, not errors (the limit was 1e6; it is 1e12 now, where a
double's spacing is over 1e-4).  The runtime takes x - d first, so the run-time car's first
solve at a translated setpoint is the untranslated one's to rounding.  Real generated
controller (riccati).  Refusal messages: tests/test_runtime_setpoint.py
(test_invalid_setpoints_are_refused) and tests/test_reliability.py (test_demo_rejects_bad_x0).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from test_path_constraints import _build
from nhmpc_codegen.run.controller import Controller

ROOT = Path(__file__).resolve().parent.parent
DEV = np.array([0.0, 0.2, 0.0, 0.0])            # the paper's parallel parking, about d
SITES = [(1e9, -3e9), (5e5, 5e6), (1e10, 1e10)]


@pytest.fixture(scope="module")
def car(tmp_path_factory) -> Path:
    text = (ROOT / "examples" / "kinematic_car_runtime.yaml").read_text(encoding="utf-8")
    return _build(text.replace("name: kinematic_car_rt", "name: car_site"), "riccati",
                  tmp_path_factory.mktemp("car_site"))


def _first(outdir, d):
    with Controller(outdir, max_time=10.0) as c:
        c.set_setpoint(d)
        u, st = c.solve(np.asarray(d) + DEV)
    return u, st


@pytest.mark.parametrize("site", SITES, ids=["1e9", "utm", "1e10"])
def test_translated_first_solve_is_the_untranslated_one(car, site):
    u0, s0 = _first(car, [0.0, 0.0, 0.0, 0.0])
    d = [site[0], site[1], 0.0, 0.0]
    u, st = _first(car, d)
    assert st.status_name == s0.status_name == "ok"
    assert st.iterations == s0.iterations
    np.testing.assert_allclose(u, u0, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(st.setpoint, d)


def test_beyond_the_limit_is_invalid_input(car):
    with Controller(car, max_time=10.0) as c:
        c.set_setpoint([5e5, 5e6, 0.0, 0.0])
        assert c.solve([5e5 + 2e12, 5e6, 0.0, 0.0])[1].status_name == "invalid_input"
        assert c.solve([5e5, 5e6 + 0.2, 0.0, 0.0])[1].status_name == "ok"


@pytest.mark.parametrize("site", [(1e9, -3e9, 0.7), (3.2e8, -2.5e7, 0.0), (1e10, 1e10, 0.7)],
                         ids=["1e9", "tpcap", "1e10"])
def test_the_paper_manoeuvre_parks_to_1e_3_in_a_site_frame(car, site):
    """The paper's parallel parking (0.2 m to the side of d, heading along d) about a setpoint
    in a site's frame, closed loop with the plant integrating the absolute state: it parks to
    1e-3 (issue 34, item 5) with every step ok.  The plant's own rounding there is 1.2e-7 m
    (1e9) to 1.9e-6 m (1e10); before the resolution floor told the measured deviation's rounding
    from the dynamics', these loops stopped 1-8 cm short (docs/parking.md)."""
    from nhmpc_codegen.run.sim import simulate
    d = np.array([site[0], site[1], site[2], 0.0])
    x0 = d + np.array([-0.2 * np.sin(site[2]), 0.2 * np.cos(site[2]), 0.0, 0.0])
    with Controller(car, max_time=10.0) as c:
        c.set_setpoint(d)
        loop = simulate(c, x0, 20.0)
    err = np.max(np.abs(loop["x"] - d), axis=1)
    assert np.all(err[-20:] <= 1e-3), err[-20:]
    assert np.all(loop["status"] <= 1)                     # ok or acceptable, every step
    assert np.max(err) >= 0.19                             # it did start 0.2 m away
