"""Input rate limits (issue 21): a spec `input_rate_bounds: {v: 2, omega: 4}` (units per
second) bounds |u_k - u_{k-1}| / dt between consecutive inputs of every plan and between the
first one and the input applied last (the previous solve's, zero after create, or
<name>_set_last_input's); every returned input is clamped to it as well.

Real pipeline throughout: the shipped car plus `input_rate_bounds:`, derived with SymPy,
generated, compiled by gcc, called through cffi (and the generated C demo); both backends.
max_time is generous so that machine load cannot change a result.
"""
from __future__ import annotations

import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nhmpc_codegen.emit import interface
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import input_rates, simulate

from test_tolerance import build_text

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_rate_spec_errors_name_the_field',
    'test_rate_spec_errors_exit_2_with_one_line',
    'test_rate_semantics_in_the_spec',
    'test_car_with_rate_limits_parks_within_them[riccati]',
    'test_plans_keep_the_rate_from_the_last_input[riccati]',
    'test_cut_solves_and_refused_states_keep_the_rate[riccati]',
    'test_demo_keeps_the_rate[riccati]',
    'test_figure_marks_the_rate_limit',
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
MAX_TIME = 10.0
BACKENDS = ("riccati", "ipopt")
RATES = {"v": 2, "omega": 4}
R = np.array([2.0, 4.0])          # the bounds in input order (v, omega)
DEG = math.pi / 180
SLACK = 1e-12                     # rounding of u_last +- R dt


def spec_text(rates, backend: str = "riccati") -> str:
    data = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())
    data["solver"]["backend"] = backend
    if rates is not None:
        data["input_rate_bounds"] = dict(rates)
    return yaml.safe_dump(data, sort_keys=False)


_BUILT: dict = {}


def built(tmp_path_factory, rates, backend: str = "riccati") -> Path:
    key = (None if rates is None else tuple(sorted(rates.items())), backend)
    if key not in _BUILT:
        _BUILT[key] = build_text(tmp_path_factory.mktemp(f"rate_{backend}"), spec_text(rates, backend))
    return _BUILT[key]


@pytest.fixture(scope="module", params=BACKENDS)
def backend(request):
    return request.param


# ------------------------------------------------------------------ spec errors: exit 2, one line
@pytest.mark.parametrize("rates,message", [
    ({"w": 2}, "input_rate_bounds.w: 'w' is not an input"),
    ({"v": 0}, "input_rate_bounds.v: must be > 0, got 0"),
    ({"v": -1.5}, "input_rate_bounds.v: must be > 0, got -1.5"),
    ({"v": "fast"}, "input_rate_bounds.v: expected a number, got a string"),
    ({"v": True}, "input_rate_bounds.v: expected a number, got a boolean"),
    ({"v": float("inf")}, "input_rate_bounds.v: must be finite, got inf"),
    ({"v": [2]}, "input_rate_bounds.v: expected a number, got a list"),
], ids=["unknown_input", "zero", "negative", "text", "bool", "inf", "list"])
def test_rate_spec_errors_name_the_field(rates, message):
    from nhmpc_codegen.derive.spec import SpecError, parse_spec
    with pytest.raises(SpecError) as exc:
        parse_spec(spec_text(rates))
    text = str(exc.value)
    assert text == message, text


@pytest.mark.parametrize("tail,message", [
    ("input_rate_bounds: {speed: 2}\n", "error: input_rate_bounds.speed: 'speed' is not an input"),
    ("input_rate_bounds: {v: -2}\n", "error: input_rate_bounds.v: must be > 0, got -2"),
    ("input_rate_bounds: {v: .nan}\n", "error: input_rate_bounds.v: must be finite"),
    ("input_rate_bounds: 2\n", "error: input_rate_bounds: expected a mapping"),
], ids=["unknown_input", "negative", "nan", "not_a_mapping"])
def test_rate_spec_errors_exit_2_with_one_line(tmp_path, tail, message):
    spec = tmp_path / "v.yaml"
    spec.write_text(spec_text(None) + tail)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(message), proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


def test_rate_semantics_in_the_spec():
    from nhmpc_codegen.derive.spec import parse_spec
    assert parse_spec(spec_text({"omega": 4})).input_rate_bounds == (math.inf, 4.0)
    assert parse_spec(spec_text({})).input_rate_bounds == ()      # nothing limited: as absent
    assert parse_spec(spec_text(None)).input_rate_bounds == ()


# ------------------------------------------------------------------ absent: nothing changes
def test_absent_rates_leave_header_and_abi_alone(tmp_path_factory):
    """No `input_rate_bounds:` -> no RATE_BOUNDS, no last-input functions, the plain cdef;
    the runtime compiles without NH_RATE (and test_generated.py: generated/ byte for byte)."""
    plain = ROOT / "generated" / "kinematic_car"
    rate = built(tmp_path_factory, RATES)
    h_plain, h_rate = (plain / "kinematic_car.h").read_text(), (rate / "kinematic_car.h").read_text()
    assert "RATE" not in h_plain and "last_input" not in h_plain
    assert "NH_RATE" not in (plain / "kinematic_car.c").read_text()
    assert "#define KINEMATIC_CAR_RATE_BOUNDS { 2.0, 4.0 }" in h_rate
    assert "void kinematic_car_set_last_input(kinematic_car_handle *h, const double *u);" in h_rate
    meta = yaml.safe_load((plain / "controller.json").read_text())
    assert "input_rate_bounds" not in meta
    assert meta["interface"]["cdef"] == interface.cdef("kinematic_car", 60, 4, 2)
    assert yaml.safe_load((rate / "controller.json").read_text())["input_rate_bounds"] == [2.0, 4.0]


# ------------------------------------------------------------------ the acceptance loop
def test_car_with_rate_limits_parks_within_them(tmp_path_factory, backend):
    """The paper's car scenario (x0 = (0, 0.2, 0, 0)) with v: 2, omega: 4: the paper's end
    state at 20 s (|y| <= 1e-6, |theta| <= 0.01 deg), and no applied input changes by more
    than the bound x 0.25 s between samples (from u = 0 at the start); the v limit binds
    (unlimited, the speed jumps by 0.79 m/s within a sample, issue 21)."""
    out = built(tmp_path_factory, RATES, backend)
    with Controller(out, max_time=MAX_TIME) as c:
        assert np.array_equal(c.rate_bounds, R) and np.array_equal(c.last_input, [0.0, 0.0])
        res = simulate(c, [0, 0.2, 0, 0], 20.0)
        assert np.array_equal(c.last_input, res["u"][-1])
    xf = res["x"][-1]
    assert abs(xf[1]) <= 1e-6 and abs(xf[2]) <= 0.01 * DEG, xf
    rates = input_rates(res, 0.25)
    assert np.all(rates <= R * (1 + SLACK)), rates
    assert rates[0] >= 0.99 * R[0], rates          # the v limit is active on the way


def test_plans_keep_the_rate_from_the_last_input(tmp_path_factory, backend):
    """The OCP itself keeps the limits (not only the clamp): every plan's inputs step by at
    most R dt (to the solver's tolerance), the first from the input applied last, which the
    caller may set (set_last_input, clipped to the box); prepare keeps it."""
    out = built(tmp_path_factory, RATES, backend)
    with Controller(out, max_time=MAX_TIME) as c:
        c.set_last_input([0.8, -5.0])                 # omega clipped to its box [-1, 1]
        assert np.array_equal(c.last_input, [0.8, -1.0])
        assert c.prepare([0, 0.2, 0, 0]) <= 1
        assert np.array_equal(c.last_input, [0.8, -1.0])
        x, last = np.array([0, 0.2, 0, 0.0]), np.array([0.8, -1.0])
        for _ in range(6):
            u, st = c.solve(x)
            assert st.status <= 1, st
            steps = np.abs(np.diff(np.vstack([last, st.plan_u]), axis=0))
            assert np.all(steps <= R * 0.25 * (1 + 1e-6) + 1e-9), steps.max(axis=0)
            assert np.all(np.abs(u - last) <= R * 0.25 + SLACK), (u, last)
            last = u
            x = c.plant_step(x, u)


def test_cut_solves_and_refused_states_keep_the_rate(tmp_path_factory, backend):
    """The anytime rule (max_iter = 1: every solve cut) applies a plan whose inputs keep the
    rate window (its rollout clips each to the one before it); a refused state (NaN: status
    5, u = 0) comes down to 0 at the rate bound, not in one jump."""
    out = built(tmp_path_factory, RATES, backend)
    with Controller(out, max_time=MAX_TIME, max_iter=1) as c:
        x, last, cut = np.array([0.3, 0.2, 0.4, 0.0]), np.zeros(2), 0
        for _ in range(8):
            u, st = c.solve(x)
            cut += st.status in (2, 3, 4)
            assert np.all(np.abs(u - last) <= R * 0.25 + SLACK), (u, last, st)
            if st.anytime:
                steps = np.abs(np.diff(np.vstack([last, st.plan_u]), axis=0))
                assert np.all(steps <= R * 0.25 + 1e-9), steps.max(axis=0)
            last = u
            x = c.plant_step(x, u)
        assert cut >= 6
        c.set_last_input([1.0, 1.0])
        u, st = c.solve([math.nan, 0, 0, 0])
        assert st.status == 5 and np.allclose(u, [0.5, 0.0], 0, 1e-15), u
        u, st = c.solve([math.nan, 0, 0, 0])
        assert st.status == 5 and np.array_equal(u, [0.0, 0.0]), u


def test_demo_keeps_the_rate(tmp_path_factory, backend):
    """The generated C demo (the same runtime, no Python): its CSV's inputs step by at most
    R dt, from 0."""
    out = built(tmp_path_factory, RATES, backend)
    r = subprocess.run([str(out / "kinematic_car_demo"), "--max-time", "10", "--budget", "0",
                        "0,0.2,0,0", "12"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = [ln.split(",") for ln in r.stdout.splitlines() if ln and ln[0].isdigit()]
    u = np.array([[float(v) for v in row[5:7]] for row in rows])
    assert len(u) >= 12
    rates = np.max(np.abs(np.diff(np.vstack([np.zeros((1, 2)), u]), axis=0)), axis=0) / 0.25
    assert np.all(rates <= R * (1 + SLACK)) and rates[0] >= 0.99 * R[0], rates


def test_rates_and_path_rows_together(tmp_path_factory):
    """With a path row as well: both hold along the loop, the steering limit |phi| <= 0.15 is
    active (the free loop steers to 0.204), and the car still approaches the setpoint.
    riccati only (one build less): its rate formulation puts the input box after the spec's
    rows, the index arithmetic this checks; ipopt's rate rows sit apart from its path rows."""
    pc = {"steer": {"expr": "phi", "bounds": [-0.15, 0.15]}}
    backend = "riccati"
    key = ("pc", backend)
    if key not in _BUILT:
        data = yaml.safe_load(spec_text(RATES, backend))
        data["path_constraints"] = pc
        _BUILT[key] = build_text(tmp_path_factory.mktemp(f"rate_pc_{backend}"),
                                 yaml.safe_dump(data, sort_keys=False))
    with Controller(_BUILT[key], max_time=MAX_TIME) as c:
        res = simulate(c, [0, 0.2, 0, 0], 8.0)
    phi = np.abs(res["x_fine"][:, 3])
    assert 0.149 <= phi.max() <= 0.15 * (1 + 1e-6), phi.max()
    rates = input_rates(res, 0.25)
    assert np.all(rates <= R * (1 + SLACK)), rates
    assert np.max(np.abs(res["x"][-1])) <= 1e-2 and abs(res["x"][-1][1]) <= 1e-6, res["x"][-1]


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc missing (apt-get install gcc-arm-none-eabi "
                           "libnewlib-arm-none-eabi)")
def test_rate_controller_compiles_for_cortex_m7(tmp_path_factory, tmp_path):
    """With rate limits <name>.c stays C99, warning-free (-pedantic), without data or bss (no
    global mutable state: the bounds are a static const table, u_last lives in the handle)."""
    out = built(tmp_path_factory, RATES)
    m7 = ["-std=c99", "-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16", "-O2",
          "-Wall", "-Wextra", "-pedantic", "-c", "-DNH_CLOCK=board_clock"]
    obj = tmp_path / "car.o"
    r = subprocess.run(["arm-none-eabi-gcc", *m7, "kinematic_car.c", "-o", str(obj)], cwd=out,
                       capture_output=True, text=True)
    assert r.returncode == 0 and "warning" not in r.stderr.lower(), r.stderr
    size = subprocess.run(["arm-none-eabi-size", str(obj)], capture_output=True,
                          text=True).stdout.splitlines()[1].split()
    assert int(size[1]) == 0 and int(size[2]) == 0


def test_figure_marks_the_rate_limit(tmp_path_factory, tmp_path):
    """nhmpc-sim's figure marks the samples where an input stepped by its rate bound."""
    from nhmpc_codegen.run.plots import figure, rate_active
    from nhmpc_codegen.run.sim import plot_run
    out = built(tmp_path_factory, RATES)
    with Controller(out, max_time=MAX_TIME) as c:
        res = simulate(c, [0, 0.2, 0, 0], 3.0)
        run = plot_run(res, c)
    assert run.rate_bounds == (2.0, 4.0)
    active = rate_active(run)
    assert active[0, 0] and active[1, 0], res["u"][:3]       # v: 0 -> 0.5 -> 1.0 at the limit
    fig = figure(run)
    labels = [ln.get_label() for ax in fig.axes for ln in ax.get_lines()]
    assert "v at its rate limit 2/s" in labels, labels
    fig.savefig(tmp_path / "car.png")
    assert (tmp_path / "car.png").stat().st_size > 10000
