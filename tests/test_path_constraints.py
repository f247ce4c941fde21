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
import json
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

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_hitch_limit_holds_and_the_trailer_parks[riccati]',
    'test_measured_state_beyond_a_row_gets_status_8[riccati]',
    'test_wall_holds_and_the_trailer_parks',
    'test_spec_errors_are_one_line_exit_2',
    'test_intersample_rows_are_the_rows_at_the_rk4_substeps_and_their_derivatives',
    'test_midpoint_rows_are_the_rows_at_the_middle_substep_only',
    'test_path_between_samples_must_be_a_boolean_or_midpoint',
    'test_the_figure_draws_a_walls_margin_and_marks_where_the_plan_meets_it',
)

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
    ("{h: {expr: y, bounds: [-1, 1], margin: -0.1}}",
     "error: path_constraints.h.margin: must be a finite number >= 0, got -0.1"),
    ("{h: {expr: y, bounds: [-1, 1], margin: 1}}",
     "error: path_constraints.h.margin: 1 leaves no room inside [-1, 1]"),
    ("{h: {expr: y, bounds: [-0.1, 1], margin: 0.2}}",
     "error: path_constraints.h: the setpoint gives h = 0, which must lie strictly inside "
     "[0.1, 0.8] (the bounds less the margin 0.2)"),
    ("{h: {expr: y, bounds: [-1, 1], margin: q}}", "error: path_constraints.h.margin: unknown symbol 'q'"),
])
def test_spec_errors_are_one_line_exit_2(tmp_path, capsys, field, message):
    spec = tmp_path / "bad.yaml"
    spec.write_text(TRAILER + f"path_constraints: {field}\n", encoding="utf-8")
    code = gen_main([str(spec), "-o", str(tmp_path / "out"), "--derive-only"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith(message), err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------ margins (back-off)
# path_constraints.<name>.margin: the OCP plans within [lower + margin, upper - margin]; a
# measured state is checked against [lower, upper] (status 8 only beyond them).
MARGIN = 0.1


def test_a_margin_backs_the_plan_off_and_the_check_keeps_the_bounds(tmp_path):
    text = TRAILER.replace("name: one_trailer", "name: trailer_margin") + CONSTRAINTS.replace(
        "bounds: [-1.4, 1.4]}", f"bounds: [-1.4, 1.4], margin: {MARGIN}}}")
    out = _build(text, "riccati", tmp_path / "margin")
    meta = json.loads((out / "controller.json").read_text())
    hitch = next(pc for pc in meta["path_constraints"] if pc["name"] == "hitch1")
    assert hitch["bounds"] == [-HITCH, HITCH] and hitch["margin"] == MARGIN
    # the closed loop from the start where the hitch limit is active: the samples stay within
    # the planned 1.3 (to the runtime's slack), the trailer parks
    res = _loop(out, START_C, 40.0)
    at_samples = float(np.max(np.abs(res["x"][:, 2] - res["x"][:, 3])))
    assert at_samples <= HITCH - MARGIN + 1e-3 * 2 * (HITCH - MARGIN), at_samples
    assert at_samples > HITCH - MARGIN - 0.02, at_samples            # and the margin mattered
    assert float(np.max(np.abs(res["x"][-1]))) <= 1e-3, res["x"][-1]
    assert np.all(res["status"] != 8)
    with Controller(out, max_time=10.0) as c:
        # measured in the margin (1.3 < 1.37 < 1.4): no status 8, it drives the hitch back
        x = np.array([0.0, 0.1, 0.8, 0.8 - 1.37])
        u, st = c.solve(x)
        assert st.status in (0, 1) and np.max(np.abs(u)) > 0, st.status
        # beyond the bound itself: status 8
        u, st = c.solve(np.array([0.0, 0.1, 0.8, 0.8 - 1.45]))
        assert st.status == 8 and np.all(u == 0.0)
    res = _loop(out, [0.0, 0.1, 0.8, 0.8 - 1.37], 5.0)
    late = np.abs(res["x"][4:, 2] - res["x"][4:, 3])                  # from the 4th sample on
    assert float(np.max(late)) <= HITCH - MARGIN + 1e-3 * 2 * (HITCH - MARGIN), late
    assert np.all(res["status"] != 8)


# ------------------------------------------------------------------------ between the samples
# The path rows also hold at the RK4 substep states inside every interval (issue 21:
# mpc.path_between_samples: true; default false), as rows c(Phi_j(x_k, u_k)) of stage k's
# state and input.  X_FOLDED: the state the two-trailer loop from bench/roa/run.py's start 0 (seed 2121,
# rows at the sampling instants only, riccati, no deadline) reaches at t = 12 s; two
# intervals later that loop keeps theta1 - theta2 = -1.4 at both samples and reaches -1.535
# in between (bench/intersample/README.md).
TWO = (ROOT / "examples" / "two_trailers.yaml").read_text(encoding="utf-8")
HITCHES2 = ("path_constraints: {hitch1: {expr: theta - theta1, bounds: [-1.4, 1.4]},\n"
            "                   hitch2: {expr: theta1 - theta2, bounds: [-1.4, 1.4]}}\n")
SAMPLES_ONLY = "mpc: {sampling_time: 0.25, horizon: 80, substeps: 4}"
X_FOLDED = [0.527031315712482, 0.2830171092780368, 0.5924138446854998, 1.3545752962334179,
            2.7429980521274846]


def _hitches_fine(res) -> float:
    xf = res["x_fine"]
    return float(np.max(np.abs(np.vstack([xf[:, 2] - xf[:, 3], xf[:, 3] - xf[:, 4]]))))


def _hitches_samples(res) -> float:
    x = res["x"]
    return float(np.max(np.abs(np.vstack([x[:, 2] - x[:, 3], x[:, 3] - x[:, 4]]))))


_BUILT2: dict = {}


def _two(backend: str, between: bool, tmp_path_factory) -> Path:
    key = (backend, between)
    if key not in _BUILT2:
        text = TWO.replace("name: two_trailers", "name: tt_pc") + HITCHES2
        assert SAMPLES_ONLY in text
        text = text.replace(SAMPLES_ONLY, SAMPLES_ONLY[:-1] + f", path_between_samples: {str(between).lower()}}}")
        _BUILT2[key] = _build(text, backend, tmp_path_factory.mktemp(f"tt_{backend}_{between}"))
    return _BUILT2[key]


def test_rows_at_the_samples_only_cross_the_hitch_limit_between_them(tmp_path_factory):
    """The control: with path_between_samples false (the default) the rows hold at every
    sample and the plant's fine path folds past 1.4 inside an interval."""
    out = _two("riccati", False, tmp_path_factory)
    assert "NH_INTER" not in (out / "tt_pc.c").read_text()
    res = _loop(out, X_FOLDED, 1.0)
    assert _hitches_samples(res) <= HITCH + 1e-4, _hitches_samples(res)
    assert _hitches_fine(res) > HITCH + 0.1, _hitches_fine(res)


@pytest.mark.parametrize("backend", ["riccati", "ipopt"])
def test_rows_between_the_samples_hold_along_the_fine_path(tmp_path_factory, backend):
    out = _two(backend, True, tmp_path_factory)
    assert "#define NH_INTER 1" in (out / "tt_pc.c").read_text()
    res = _loop(out, X_FOLDED, 1.0)
    # the rows are imposed at the solver's RK4 substeps: there the plant's fine path (10
    # points per solver substep, so every 10th is a solver substep) meets them to the
    # runtime's slack, 1e-3 of the row's range
    hitch = np.abs(np.vstack([res["x_fine"][:, 2] - res["x_fine"][:, 3],
                              res["x_fine"][:, 3] - res["x_fine"][:, 4]])).max(axis=0)
    assert float(hitch[::10].max()) <= HITCH + 1e-3 * 2 * HITCH, hitch[::10].max()
    # between the substeps the path bulges past the bound, but by a hundredth of what the
    # rows at the samples alone let through (more than 0.1 rad: the test above). Measured
    # since the runtime reads CasADi's dense patterns (the intersample rows' u-Jacobian is
    # dense; before, both backends read it as compressed columns, from the wrong memory):
    # riccati 1.3e-4 rad past the bound, ipopt 8.6e-3 rad half-way between two substeps.
    assert _hitches_fine(res) <= HITCH + 1e-2 * HITCH, _hitches_fine(res)
    assert np.all(res["status"] != 8)
    assert float(np.max(np.abs(res["u"][:, 0]))) > 0.05      # it drives, it does not stand


def _stage(text: str):
    from nhmpc_codegen.emit.ocp import parameters, stage_functions
    spec = parse_spec(text)
    cost = derive(spec).cost
    return spec, cost, {f.name(): f for f in stage_functions(spec, cost)}, parameters


def _substep_rows(spec, cost, fs, p, zh, uh) -> list:
    """[hitch1, wall] at the RK4 substep states 1..m-1 of the interval from zh with uh: an RK4
    of x' = G(x) u written here (numpy, G from SymPy)."""
    import sympy as sp
    m = spec.mpc.substeps
    x = np.array(spec.setpoint_float) + np.array(fs[f"{spec.name}_chart_inv"](zh, p)).ravel()
    u = uh * RHO ** np.array(cost.chart.s)        # p = parameters(d, RHO, cost)
    G = sp.lambdify([sp.symbols(spec.states)], spec.G, "numpy")
    f = lambda v: np.asarray(G(v), dtype=float) @ u  # noqa: E731
    h = spec.mpc.sampling_time / m
    rows = []
    for _j in range(m - 1):
        k1 = f(x); k2 = f(x + h / 2 * k1); k3 = f(x + h / 2 * k2); k4 = f(x + h * k3)  # noqa: E702
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        rows.append([x[2] - x[3], x[1]])
    return rows


RHO = 0.7


def test_intersample_rows_are_the_rows_at_the_rk4_substeps_and_their_derivatives():
    """<name>_ipath against an RK4 of x' = G(x) u written here (numpy, G from SymPy), its
    Jacobians and Hessian against central differences."""
    spec, cost, fs, parameters = _stage(TRAILER.replace("substeps: 4}", "substeps: 4, path_between_samples: true}")
                                        + CONSTRAINTS)
    name, nx, nu, m = spec.name, spec.n_x, spec.n_u, spec.mpc.substeps
    assert fs[f"{name}_ipath"].size1_out(0) == 2 * (m - 1)      # hitch1 and wall, 3 substeps
    rng = np.random.default_rng(5)
    p = parameters(np.array(spec.setpoint_float), RHO, cost)
    for _ in range(3):
        zh, uh = rng.uniform(-0.5, 0.5, nx), rng.uniform(-0.5, 0.5, nu)
        want = [r for rows in _substep_rows(spec, cost, fs, p, zh, uh) for r in rows]
        got = np.array(fs[f"{name}_ipath"](zh, uh, p)).ravel()
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        # derivatives: central differences of the function itself
        gx, gu = (np.array(v) for v in fs[f"{name}_ipath_jac"](zh, uh, p))
        e = 1e-6
        ipath = lambda a, b: np.array(fs[f"{name}_ipath"](a, b, p)).ravel()  # noqa: E731
        fdx = np.column_stack([(ipath(zh + e * I, uh) - ipath(zh - e * I, uh)) / (2 * e) for I in np.eye(nx)])
        fdu = np.column_stack([(ipath(zh, uh + e * I) - ipath(zh, uh - e * I)) / (2 * e) for I in np.eye(nu)])
        np.testing.assert_allclose(gx, fdx, atol=1e-7)
        np.testing.assert_allclose(gu, fdu, atol=1e-7)
        nug = rng.uniform(-1, 1, 2 * (m - 1))
        hess = np.array(fs[f"{name}_ipath_hess"](zh, uh, nug, p))
        hess = hess + np.tril(hess, -1).T
        w = np.concatenate([zh, uh])
        grad = lambda v: np.concatenate([nug @ np.array(a) for a in fs[f"{name}_ipath_jac"](v[:nx], v[nx:], p)])  # noqa: E731,E501
        fdh = np.column_stack([(grad(w + e * I) - grad(w - e * I)) / (2 * e) for I in np.eye(nx + nu)])
        np.testing.assert_allclose(hess, fdh, atol=1e-6)


def test_midpoint_rows_are_the_rows_at_the_middle_substep_only():
    """path_between_samples: midpoint: one set of rows per interval, at substep m // 2 (the
    interval's middle for 4 substeps), against the RK4 written here."""
    spec, cost, fs, parameters = _stage(TRAILER.replace(
        "substeps: 4}", "substeps: 4, path_between_samples: midpoint}") + CONSTRAINTS)
    name, nx, nu = spec.name, spec.n_x, spec.n_u
    assert spec.mpc.path_between_samples == "midpoint"
    assert fs[f"{name}_ipath"].size1_out(0) == 2                 # hitch1 and wall, once
    rng = np.random.default_rng(6)
    p = parameters(np.array(spec.setpoint_float), RHO, cost)
    for _ in range(3):
        zh, uh = rng.uniform(-0.5, 0.5, nx), rng.uniform(-0.5, 0.5, nu)
        want = _substep_rows(spec, cost, fs, p, zh, uh)[1]      # after 2 of the 4 substeps
        got = np.array(fs[f"{name}_ipath"](zh, uh, p)).ravel()
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        gx, gu = (np.array(v) for v in fs[f"{name}_ipath_jac"](zh, uh, p))
        e = 1e-6
        ipath = lambda a, b: np.array(fs[f"{name}_ipath"](a, b, p)).ravel()  # noqa: E731
        fdu = np.column_stack([(ipath(zh, uh + e * I) - ipath(zh, uh - e * I)) / (2 * e) for I in np.eye(nu)])
        np.testing.assert_allclose(gu, fdu, atol=1e-7)


def test_no_intersample_rows_without_path_rows_or_when_not_asked_for():
    on = TRAILER.replace("substeps: 4}", "substeps: 4, path_between_samples: true}")
    _, _, fs, _ = _stage(on)                       # no path rows: nothing to impose
    assert not any(n.endswith("_ipath") for n in fs)
    for text in (TRAILER + CONSTRAINTS,            # the default: at the samples only
                 TRAILER.replace("substeps: 4}", "substeps: 4, path_between_samples: false}") + CONSTRAINTS,
                 on.replace("substeps: 4,", "substeps: 1,") + CONSTRAINTS):   # no substeps
        _, _, fs, _ = _stage(text)
        assert not any(n.endswith("_ipath") for n in fs)


@pytest.mark.parametrize("value", ["1", "middle", "yes please"])
def test_path_between_samples_must_be_a_boolean_or_midpoint(tmp_path, capsys, value):
    spec = tmp_path / "bad.yaml"
    spec.write_text(TRAILER.replace("substeps: 4}", f"substeps: 4, path_between_samples: {value}}}")
                    + CONSTRAINTS, encoding="utf-8")
    code = gen_main([str(spec), "-o", str(tmp_path / "out"), "--derive-only"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: mpc.path_between_samples"), err
    assert not (tmp_path / "out").exists()


def test_rate_bounds_and_rows_between_the_samples_together(tmp_path):
    """The rate formulation of the riccati backend (state [x; u_prev]) with the intersample
    rows: the applied inputs keep the rate window, the rows hold along the fine path."""
    rates = "input_rate_bounds: {v: 2, omega: 4}\n"
    text = TRAILER.replace("name: one_trailer", "name: trailer_rate_pc").replace(
        "substeps: 4}", "substeps: 4, path_between_samples: true}")
    out = _build(text + CONSTRAINTS + rates, "riccati", tmp_path / "rate")
    text = (out / "trailer_rate_pc.c").read_text()
    assert "#define NH_RATE 1" in text and "#define NH_INTER 1" in text
    res = _loop(out, START_C, 6.0)
    du = np.abs(np.diff(res["u"], axis=0)).max(axis=0)
    assert du[0] <= 2 * 0.25 + 1e-9 and du[1] <= 4 * 0.25 + 1e-9, du
    assert _hitch(res) <= HITCH * (1 + 1e-3), _hitch(res)
    assert float(np.min(res["x_fine"][:, 1])) >= WALL - 1e-3 * abs(WALL)
    assert np.all(res["status"] <= 2), res["status"]
    assert res["value"][-1] < 0.5 * res["value"][0], res["value"][[0, -1]]


def test_the_figure_draws_a_walls_margin_and_marks_where_the_plan_meets_it():
    """A wall y >= -0.5 with margin 0.1: the figure draws the wall and, dashed, the line
    y = -0.4 the OCP plans with; the samples at y = -0.4 are marked active (they are 0.1 from
    the wall itself, which without the margin would be no activity at all)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from nhmpc_codegen.run.plots import Run, draw_path_constraints

    y = np.array([0.3, 0.0, -0.3, -0.4, -0.4, -0.2, 0.0])
    x = np.linspace(-1.0, 0.0, y.size)
    run = Run(label="wall", states=("x", "y"), inputs=("v",), input_bounds=((-1.0, 1.0),),
              setpoint=(0.0, 0.0), drawing=None, t=np.arange(y.size) * 0.25,
              x=np.column_stack([x, y]), u=np.zeros((y.size, 1)), value=np.ones(y.size),
              solve_ms=np.ones(y.size), iterations=np.ones(y.size),
              path_constraints=({"name": "wall", "expr": "y", "bounds": [-0.5, None],
                                 "margin": 0.1},))
    fig, ax = plt.subplots()
    draw_path_constraints(ax, run)
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_allclose(lines["wall >= -0.5"].get_ydata(), [-0.5, -0.5])
    dashed = lines["wall planned within -0.4 (margin 0.1)"]
    np.testing.assert_allclose(dashed.get_ydata(), [-0.4, -0.4])
    assert dashed.get_linestyle() != "-"
    np.testing.assert_allclose(lines["constraint active"].get_xdata(), x[[3, 4]])
    np.testing.assert_allclose(lines["constraint active"].get_ydata(), [-0.4, -0.4])
    plt.close(fig)
