"""nhmpc-sim reports what happened: solves vs steps, non-ok solves by status, a hint when
deadlines dominate, and it uses the first-solve budget."""
from __future__ import annotations

import numpy as np

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import main, simulate, stalled, summary

from test_closed_loop import backend, built  # noqa: F401


def test_summary_counts_statuses_and_hints_at_deadlines(built, capsys):
    out = built("two_trailers")
    with Controller(out, max_time=1e-4) as c:        # every solve is cut by the deadline
        res = simulate(c, [-0.4, 0.2, 0, 0, 0], 1.0)
        text = summary(res, c)
    n = len(res["t"])
    assert f"{n} solves" in text and f"({n - 1} plant steps)" in text
    timeouts = int(np.sum(res["status"] == 3))
    assert timeouts == n
    assert f"non-ok solves: {timeouts} ({timeouts} timeout)" in text
    assert f"hint: {timeouts} of {n} solves hit the 0.0001 s deadline" in text


def test_cli_prepares_and_reports(built, capsys):
    out = built("kinematic_car")
    assert main([str(out), "--x0", "0,0.2,0,0", "--duration", "2", "--max-time", "10"]) == 0
    text = capsys.readouterr().out
    assert "9 solves" in text and "(8 plant steps)" in text
    assert "non-ok solves: 0" in text and "hint:" not in text
    with Controller(out, max_time=10) as c:           # the same first step: prepared, warm
        c.prepare([0, 0.2, 0, 0], 10.0)
        _, st = c.solve([0, 0.2, 0, 0])
    assert st.iterations <= 10


def test_stall_detection():
    flat = {"value": np.full(20, 2e-5), "x": np.array([[0.29, -0.06, 0.23, -0.81]] * 20)}
    assert stalled(dict(flat, setpoint=np.zeros(4)))
    falling = dict(flat, value=2e-5 * 0.5 ** np.arange(20))
    assert not stalled(dict(falling, setpoint=np.zeros(4)))
    near = dict(flat, x=np.full((20, 4), 1e-6))
    assert not stalled(dict(near, setpoint=np.zeros(4)))
