"""Path constraints (issue 21, item 1): a hitch limit and a wall hold along real closed loops
on both backends, from starts where the unconstrained controller breaks them; a measured
state outside gets status 8; bad specs are refused with one line.

The starts were picked from random draws where the shipped one-trailer controller folds the
trailer to 3.15 rad (start C) or swings 8.4 cm below y = 0 (start B); with the constraints the
same loops must keep |theta - theta1| <= 1.4 and y >= -0.05 on the plant's fine path (to the
runtime's 1e-3 slack) and still park (the issue's "converged": every state within 1e-3).
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.cli import gen_main
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import parse_spec
from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
TRAILER = (ROOT / "examples" / "one_trailer.yaml").read_text(encoding="utf-8")
CONSTRAINTS = ("path_constraints: {hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4]},\n"
               "                   wall: {expr: y, bounds: [-0.05, .inf]}}\n")
HITCH, WALL = 1.4, -0.05
START_B = [0.024, 0.901, -2.236, -1.296]   # the wall is active
START_C = [-0.679, 0.94, 0.101, -0.704]    # the hitch limit is active


def _build(text: str, backend: str, outdir: Path) -> Path:
    spec = parse_spec(text)
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend=backend))
    generate(spec, derive(spec).cost, outdir)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-j2"], cwd=outdir, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "warning" not in (r.stdout + r.stderr).lower(), r.stdout + r.stderr
    return outdir


_BUILT: dict = {}


def _constrained(backend: str, tmp_path_factory) -> Path:
    if backend not in _BUILT:
        text = TRAILER.replace("name: one_trailer", "name: trailer_pc") + CONSTRAINTS
        _BUILT[backend] = _build(text, backend, tmp_path_factory.mktemp(backend))
    return _BUILT[backend]


@pytest.fixture(scope="module", params=("riccati", "ipopt"))
def constrained(request, tmp_path_factory):
    return request.param, _constrained(request.param, tmp_path_factory)


def _loop(outdir: Path, x0, duration: float) -> dict:
    with Controller(outdir, max_time=10.0) as c:
        return simulate(c, x0, duration)


def _hitch(res) -> float:
    return float(np.max(np.abs(res["x_fine"][:, 2] - res["x_fine"][:, 3])))


def test_unconstrained_controller_breaks_both_limits(tmp_path):
    """The control: without the rows, the same starts fold past 1.4 and cross the wall."""
    out = _build(TRAILER, "riccati", tmp_path / "free")
    assert _hitch(_loop(out, START_C, 20.0)) > 2.5
    assert float(np.min(_loop(out, START_B, 20.0)["x_fine"][:, 1])) < -0.08


def test_hitch_limit_holds_and_the_trailer_parks(constrained):
    backend, out = constrained
    duration = 40.0 if backend == "riccati" else 30.0
    res = _loop(out, START_C, duration)
    assert _hitch(res) <= HITCH * (1 + 1e-3), _hitch(res)
    assert float(np.min(res["x_fine"][:, 1])) >= WALL - 1e-3 * abs(WALL)
    assert float(np.max(np.abs(res["x"][-1]))) <= 1e-3, res["x"][-1]
    assert np.all(res["status"] != 8)


def test_wall_holds_and_the_trailer_parks(tmp_path_factory):
    """Riccati only (the ipopt backend's loops cost ~100x more; it runs start C above, where
    both rows are imposed)."""
    res = _loop(_constrained("riccati", tmp_path_factory), START_B, 40.0)
    ymin = float(np.min(res["x_fine"][:, 1]))
    assert WALL - 1e-3 * abs(WALL) <= ymin < WALL + 0.01, ymin    # held, and it mattered
    assert _hitch(res) <= HITCH * (1 + 1e-3)
    assert float(np.max(np.abs(res["x"][-1]))) <= 1e-3, res["x"][-1]


def test_measured_state_beyond_a_row_gets_status_8(constrained):
    _, out = constrained
    with Controller(out, max_time=10.0) as c:
        u, st = c.solve(np.array([0.0, WALL - 0.01, 0.0, 0.0]))     # behind the wall
        assert st.status == 8 and np.all(u == 0.0)
        u, st = c.solve(np.array([0.0, 0.1, 0.8, 0.8 - 1.5]))        # folded past 1.4
        assert st.status == 8 and np.all(u == 0.0)
        u, st = c.solve(np.array([0.0, 0.1, 0.0, 0.0]))              # inside: it drives
        assert st.status in (0, 1) and np.max(np.abs(u)) > 0


@pytest.mark.parametrize("field, message", [
    ("{h: {expr: theta - q, bounds: [-1, 1]}}", "error: path_constraints.h.expr: unknown symbol 'q'"),
    ("{h: {expr: y, bounds: [0.1, 1]}}", "error: path_constraints.h: the setpoint gives h = 0"),
    ("{h: {expr: y, bounds: [-.inf, .inf]}}",
     "error: path_constraints.h.bounds: at least one bound must be finite"),
    ("{h: {expr: y, bounds: [1, -1]}}", "error: path_constraints.h.bounds: lower bound 1 must be <"),
    ("{h: {expr: l1 * 2, bounds: [-1, 1]}}", "error: path_constraints.h.expr: must depend on a state"),
    ("{h: {expr: y, bounds: [-1]}}", "error: path_constraints.h.bounds: expected [lower, upper]"),
    ("{h: {expr: y, bound: [-1, 1]}}", "error: path_constraints.h.bound: unknown field"),
    ("{h: {expr: y, bounds: [.inf, 1]}}", "error: path_constraints.h.bounds[0]: must be finite, or -.inf"),
])
def test_spec_errors_are_one_line_exit_2(tmp_path, capsys, field, message):
    spec = tmp_path / "bad.yaml"
    spec.write_text(TRAILER + f"path_constraints: {field}\n", encoding="utf-8")
    code = gen_main([str(spec), "-o", str(tmp_path / "out"), "--derive-only"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(message), err
    assert not (tmp_path / "out").exists()
