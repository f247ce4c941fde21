"""Runtime reliability of the generated controllers (real generated C, gcc, Ipopt, cffi).

Invalid states, solver failure / iteration cap fallback, the per-solve deadline, input
bounds under all outcomes, no global mutable state (interleaved instances; two vehicles
linked into one executable), valgrind memcheck, flat RSS over create/solve/destroy, and
byte-identical regeneration through the CLI.

The only wall-clock assertion is the deadline check (generous slack, minimum over tries).
Controllers are built once per session (the ``built`` fixture of test_closed_loop).
"""
from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.run.controller import Controller

from test_closed_loop import MAX_TIME, backend, build, built, design_cost, make_spec  # noqa: F401

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_invalid_state_safe_and_warm_start_kept[riccati]',
    'test_demo_rejects_bad_x0',
    'test_max_iter_fallback_after_good_solve[riccati]',
    'test_fallback_without_previous_plan_is_zero[riccati]',
    'test_deadline_1ms[riccati-kinematic_car-x00]',
    'test_inputs_always_within_bounds[riccati]',
    'test_interleaved_instances_bitwise[riccati]',
    'test_cli_regeneration_byte_identical',
)

ROOT = Path(__file__).resolve().parent.parent
SUPP = Path(__file__).resolve().parent / "valgrind.supp"
CAR_X0 = [0, 0.2, 0, 0]
PUSH = np.array([0.0, 0.02, 0.0, 0.0])      # 2 cm sideways, after the first solve
TRAILERS_X0 = [-0.4, 0.2, 0, 0, 0]
INVALID = (math.nan, math.inf, -math.inf, 1e12 * (1 + 1e-12), -2e12)
STATUS_OK, STATUS_ACCEPTABLE, STATUS_MAX_ITER, STATUS_TIMEOUT = 0, 1, 2, 3
STATUS_INVALID = 5
# steps of the valgrind demo run (issue: 200; ~1 s per step under memcheck, see the test)
VALGRIND_STEPS = int(os.environ.get("NHMPC_VALGRIND_STEPS", "40"))


# ------------------------------------------------------------------------ helpers
def assert_in_bounds(c: Controller, u) -> None:
    assert np.all(np.isfinite(u)), u
    assert np.all(u >= c.bounds[:, 0]) and np.all(u <= c.bounds[:, 1]), (u, c.bounds)


def same_result(a, b) -> None:
    """Bitwise equality of (u, stats) pairs (solve_ms excluded: wall clock)."""
    (ua, sa), (ub, sb) = a, b
    assert ua.tobytes() == ub.tobytes(), (ua, ub)
    assert (sa.status, sa.fallback, sa.iterations) == (sb.status, sb.fallback, sb.iterations)
    assert np.float64(sa.value).tobytes() == np.float64(sb.value).tobytes()
    assert sa.plan_u.tobytes() == sb.plan_u.tobytes()
    assert sa.plan_x.tobytes() == sb.plan_x.tobytes()


def closed_loop(c: Controller, x0, steps: int):
    x, out = np.asarray(x0, float), []
    for _ in range(steps):
        u, st = c.solve(x)
        out.append((u, st))
        x = c.plant_step(x, u)
    return out


def ipopt_link_flags() -> list:
    """Like the generated Makefile: pkg-config's libs if they link, else -lipopt alone."""
    full = subprocess.run(["pkg-config", "--libs", "ipopt"], capture_output=True, text=True,
                          check=True).stdout.split()
    probe = subprocess.run(["cc", "-x", "c", "-", "-o", os.devnull] + full,
                           input="int main(void){return 0;}", capture_output=True, text=True)
    if probe.returncode == 0:
        return full + ["-lm"]
    libs_l = subprocess.run(["pkg-config", "--libs-only-L", "ipopt"], capture_output=True,
                            text=True, check=True).stdout.split()
    return libs_l + ["-lipopt", "-lm"]


DRIVER_C = r"""
/* links three generated controllers into one executable (symbol clashes = link error) */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "kinematic_car.h"
#include "two_trailers.h"
#include "unicycle.h"

static long rss_pages(void)
{
    long size = 0, res = -1;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f == NULL) return -1;
    if (fscanf(f, "%ld %ld", &size, &res) != 2) res = -1;
    fclose(f);
    return res;
}

static int null_checks(void)
{
    double x[KINEMATIC_CAR_NX] = {0, 0.2, 0, 0}, u[KINEMATIC_CAR_NU] = {7, 7};
    kinematic_car_stats st;
    kinematic_car_options o;
    kinematic_car_handle *h = kinematic_car_create(NULL);
    int ok = h != NULL;
    ok = ok && kinematic_car_solve(NULL, x, u, &st) == KINEMATIC_CAR_STATUS_INVALID_INPUT;
    ok = ok && u[0] == 0.0 && u[1] == 0.0;
    u[0] = u[1] = 7;
    ok = ok && kinematic_car_solve(h, NULL, u, &st) == KINEMATIC_CAR_STATUS_INVALID_INPUT;
    ok = ok && u[0] == 0.0 && u[1] == 0.0 && st.fallback == 0 && st.iterations == 0;
    ok = ok && kinematic_car_solve(h, x, NULL, NULL) == KINEMATIC_CAR_STATUS_INVALID_INPUT;
    kinematic_car_default_options(&o);
    o.max_iter = 0;
    ok = ok && kinematic_car_set_options(h, &o) == KINEMATIC_CAR_ERROR_INVALID_OPTIONS;
    ok = ok && kinematic_car_set_options(NULL, NULL) == KINEMATIC_CAR_ERROR_NULL_HANDLE;
    ok = ok && kinematic_car_set_options(h, NULL) == KINEMATIC_CAR_ERROR_NONE;
    ok = ok && kinematic_car_create(&o) == NULL;
    kinematic_car_destroy(h);
    kinematic_car_destroy(NULL);
    return ok;
}

static int steps_mode(int n)
{
    double xc[KINEMATIC_CAR_NX] = {0, 0.2, 0, 0}, xt[TWO_TRAILERS_NX] = {-0.4, 0.2, 0, 0, 0};
    double uc[KINEMATIC_CAR_NU], ut[TWO_TRAILERS_NU], xcn[KINEMATIC_CAR_NX], xtn[TWO_TRAILERS_NX];
    kinematic_car_handle *hc = kinematic_car_create(NULL);
    two_trailers_handle *ht = two_trailers_create(NULL);
    int k, i, sc, stt;
    if (hc == NULL || ht == NULL) return 1;
    for (k = 0; k < n; ++k) {
        sc = kinematic_car_solve(hc, xc, uc, NULL);
        stt = two_trailers_solve(ht, xt, ut, NULL);
        printf("kinematic_car %d %d", k, sc);
        for (i = 0; i < KINEMATIC_CAR_NU; ++i) printf(" %a", uc[i]);
        printf("\ntwo_trailers %d %d", k, stt);
        for (i = 0; i < TWO_TRAILERS_NU; ++i) printf(" %a", ut[i]);
        printf("\n");
        kinematic_car_plant_step(xc, uc, KINEMATIC_CAR_DT, 10 * KINEMATIC_CAR_SUBSTEPS, xcn);
        two_trailers_plant_step(xt, ut, TWO_TRAILERS_DT, 10 * TWO_TRAILERS_SUBSTEPS, xtn);
        memcpy(xc, xcn, sizeof xc);
        memcpy(xt, xtn, sizeof xt);
    }
    kinematic_car_destroy(hc);
    two_trailers_destroy(ht);
    return 0;
}

/* create / solve (valid, invalid, warm) / destroy; RSS after warm-up and at the end */
static int rss_mode(int n, int warm)
{
    double x0[UNICYCLE_NX] = {0, 0, 0}, bad[UNICYCLE_NX] = {0, NAN, 0}, u[UNICYCLE_NU];
    double lb[UNICYCLE_NU] = UNICYCLE_LBU, ub[UNICYCLE_NU] = UNICYCLE_UBU, xn[UNICYCLE_NX];
    unicycle_options o;
    unicycle_stats st;
    long rss_warm = -1;
    int it, i;
    unicycle_default_options(&o);
    o.max_iter = 2;
    for (it = 0; it < n; ++it) {
        unicycle_handle *h = unicycle_create(&o);
        if (h == NULL) return 1;
        unicycle_solve(h, x0, u, &st);
        unicycle_plant_step(x0, u, UNICYCLE_DT, UNICYCLE_SUBSTEPS, xn);
        if (unicycle_solve(h, bad, u, &st) != UNICYCLE_STATUS_INVALID_INPUT) return 1;
        unicycle_solve(h, xn, u, NULL);
        for (i = 0; i < UNICYCLE_NU; ++i) if (!(u[i] >= lb[i] && u[i] <= ub[i])) return 1;
        unicycle_destroy(h);
        if (it + 1 == warm) rss_warm = rss_pages();
    }
    printf("rss_pages %ld %ld\n", rss_warm, rss_pages());
    return 0;
}

int main(int argc, char **argv)
{
    if (!null_checks()) { fprintf(stderr, "null checks failed\n"); return 1; }
    printf("null_checks ok\n");
    if (argc == 3 && strcmp(argv[1], "steps") == 0) return steps_mode(atoi(argv[2]));
    if (argc == 4 && strcmp(argv[1], "rss") == 0) return rss_mode(atoi(argv[2]), atoi(argv[3]));
    return 0;
}
"""


@pytest.fixture(scope="session")
def driver(built, tmp_path_factory) -> Path:
    """One executable linking libkinematic_car.a, libtwo_trailers.a and libunicycle.a."""
    dirs = [built(n) for n in ("kinematic_car", "two_trailers", "unicycle")]
    tmp = tmp_path_factory.mktemp("driver")
    (tmp / "driver.c").write_text(DRIVER_C)
    cmd = ["cc", "-O2", "-g", "-Wall", "-Wextra", "-std=c99", "-o", str(tmp / "driver"),
           str(tmp / "driver.c")] + [f"-I{d}" for d in dirs]
    cmd += [str(d / f"lib{d_name}.a") for d, d_name in zip(dirs, ("kinematic_car", "two_trailers",
                                                                 "unicycle"))]
    r = subprocess.run(cmd + ipopt_link_flags(), capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "warning:" not in (r.stdout + r.stderr).lower(), r.stderr
    return tmp / "driver"


# ------------------------------------------------------------------------ invalid states
def test_invalid_state_safe_and_warm_start_kept(built):
    """NaN/Inf/|x| > 1e12 in any entry (a double's spacing there is over 1e-4): status invalid_input, u = 0 (inside the bounds),
    Ipopt not called; afterwards the controller continues exactly (bitwise) as an
    instance that never saw the garbage."""
    out = built("kinematic_car")
    with Controller(out, max_time=MAX_TIME) as ref, Controller(out, max_time=MAX_TIME) as c:
        u0, _ = c.solve(CAR_X0)
        ref.solve(CAR_X0)
        x1 = c.plant_step(CAR_X0, u0)
        for i in range(c.nx):
            for bad in INVALID:
                x = np.array(x1)
                x[i] = bad
                u, st = c.solve(x)
                assert st.status == STATUS_INVALID and st.status_name == "invalid_input"
                assert not st.fallback and st.iterations == 0
                assert math.isnan(st.value)
                assert np.all(u == 0.0)
                assert_in_bounds(c, u)
                assert not st.plan_u.any() and not st.plan_x.any()
        r1 = c.solve(x1)
        same_result(r1, ref.solve(x1))
        x2 = c.plant_step(x1, r1[0])
        same_result(c.solve(x2), ref.solve(x2))
        # |x_i| = 1e12 exactly is still a state (no rejection at the limit), and so is a
        # state 2e6 m out (the old limit, 1e6, refused it): a site's own frame is no error
        c.set_options(max_iter=2)
        assert c.solve([1e12, 0, 0, -1e12])[1].status != STATUS_INVALID
        assert c.solve([2e6, -1000000.5, 0, 0])[1].status != STATUS_INVALID
        assert c.solve([2e12, 0, 0, 0])[1].status == STATUS_INVALID


@pytest.mark.parametrize("arg,why", [("nan,0,0", "not a finite number"),
                                     ("0,inf,0", "not a finite number"),
                                     ("0,0,-inf", "not a finite number"),
                                     ("1e400,0,0", "not a finite number"),
                                     ("2e12,0,0", "exceeds 1e+12"),
                                     ("0,-1000000000000.5,0", "exceeds 1e+12"),
                                     ("0,0,3e15", "exceeds 1e+12")])
def test_demo_rejects_bad_x0(built, arg, why):
    """Non-finite entries and magnitudes beyond 1e12 (a double's spacing there is over 1e-4)
    are refused in one line naming the entry and why; 2e6 (refused before) is a state."""
    r = subprocess.run(["./unicycle_demo", arg, "3"], cwd=built("unicycle"), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.startswith("error: x0_") and why in r.stderr, r.stderr
    assert len(r.stderr.splitlines()) == 1 and r.stdout == ""


def test_demo_accepts_a_site_frame_x0(built):
    r = subprocess.run(["./unicycle_demo", "2e6,-1000000.5,0", "1"], cwd=built("unicycle"),
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[1].split(",")[1:3] == ["2000000", "-1000000.5"], r.stdout


# ------------------------------------------------------------------------ fallback
def test_max_iter_fallback_after_good_solve(built):
    """max_iter = 1 after a converged solve, at a state pushed 2 cm sideways (undisturbed,
    the warm start is already acceptable and no cap is reached): status max_iter, flagged as
    fallback or anytime, u = the reported plan's first input (clipped).  The fallback itself
    is exact under a deadline that leaves no iteration: u = the previous plan's second input,
    the reported plan is the shifted one, and again one step later (fallback of a fallback).
    Restoring the options lets the controller converge again."""
    with Controller(built("kinematic_car"), max_time=MAX_TIME) as c:
        u0, st0 = c.solve(CAR_X0)
        assert st0.status in (STATUS_OK, STATUS_ACCEPTABLE) and not st0.fallback
        x1 = c.plant_step(CAR_X0, u0) + PUSH
        c.set_options(max_iter=1)
        u1, st1 = c.solve(x1)
        assert st1.status == STATUS_MAX_ITER and st1.status_name == "max_iter"
        assert st1.iterations == 1 and st1.fallback + st1.anytime == 1
        assert u1.tobytes() == np.clip(st1.plan_u[0], c.bounds[:, 0], c.bounds[:, 1]).tobytes()
        assert_in_bounds(c, u1)
    with Controller(built("kinematic_car"), max_time=MAX_TIME) as c:
        u0, st0 = c.solve(CAR_X0)
        prev_plan = st0.plan_u.copy()
        x1 = c.plant_step(CAR_X0, u0) + PUSH
        c.set_options(max_time=1e-9)
        u1, st1 = c.solve(x1)
        assert st1.status == STATUS_TIMEOUT and st1.fallback and st1.iterations == 0
        expect = np.clip(prev_plan[1], c.bounds[:, 0], c.bounds[:, 1])
        assert u1.tobytes() == expect.tobytes(), (u1, expect)
        np.testing.assert_array_equal(st1.plan_u[:-1], prev_plan[1:])
        np.testing.assert_array_equal(st1.plan_u[-1], 0.0)
        assert_in_bounds(c, u1)
        u2, st2 = c.solve(c.plant_step(x1, u1))
        assert st2.status == STATUS_TIMEOUT and st2.fallback
        assert u2.tobytes() == np.clip(prev_plan[2], c.bounds[:, 0], c.bounds[:, 1]).tobytes()
        c.set_options(max_time=MAX_TIME)
        _, st3 = c.solve(c.plant_step(x1, u1))
        assert st3.status in (STATUS_OK, STATUS_ACCEPTABLE) and not st3.fallback


def test_fallback_without_previous_plan_is_zero(built):
    with Controller(built("kinematic_car"), max_time=MAX_TIME, max_iter=1) as c:
        u, st = c.solve(CAR_X0)
        assert st.status == STATUS_MAX_ITER and st.fallback
        assert np.all(u == 0.0) and not st.plan_u.any()
        np.testing.assert_array_equal(st.plan_x, np.tile(CAR_X0, (c.H + 1, 1)))


# ------------------------------------------------------------------------ deadline
@pytest.mark.parametrize("name,x0", [("kinematic_car", CAR_X0), ("two_trailers", TRAILERS_X0)])
def test_deadline_1ms(built, name, x0):
    """max_time = 1 ms: timeout status, fallback, bounded input, and the call returns
    within max_time + 200 ms (minimum over 3 tries; the deadline is checked once per
    Ipopt iteration)."""
    elapsed = []
    for _ in range(3):
        with Controller(built(name), max_time=0.001) as c:
            t = time.perf_counter()
            u, st = c.solve(x0)
            elapsed.append(time.perf_counter() - t)
            assert st.status == STATUS_TIMEOUT and st.status_name == "timeout"
            assert st.fallback + st.anytime == 1     # anytime rule (test_anytime.py)
            assert_in_bounds(c, u)
    print(f"\n{name}: 1 ms deadline, solve returned after min {1e3 * min(elapsed):.2f} ms "
          f"(all: {', '.join(f'{1e3 * e:.2f}' for e in elapsed)} ms)")
    assert min(elapsed) <= 0.001 + 0.2


def test_deadline_after_warm_start(built):
    """A tight deadline set on a warmed-up controller: timeout + shifted plan, bounded."""
    with Controller(built("two_trailers"), max_time=MAX_TIME) as c:
        u0, st0 = c.solve(TRAILERS_X0)
        c.set_options(max_time=1e-9)
        # pushed: from the undisturbed shifted plan the warm solve is acceptable at once
        u1, st1 = c.solve(c.plant_step(TRAILERS_X0, u0) + np.r_[0.0, 0.02, 0.0, 0.0, 0.0])
        assert st1.status == STATUS_TIMEOUT and st1.fallback
        expect = np.clip(st0.plan_u[1], c.bounds[:, 0], c.bounds[:, 1])
        assert u1.tobytes() == expect.tobytes()


# ------------------------------------------------------------------------ bounds
def test_inputs_always_within_bounds(built):
    """Every returned input is finite and inside input_bounds: random states (some far
    away, some invalid), iteration caps 1..3 and the full solver, tiny deadlines."""
    rng = np.random.default_rng(7)
    for name in ("kinematic_car", "unicycle"):
        with Controller(built(name), max_time=MAX_TIME) as c:
            settings = [dict(max_iter=1), dict(max_iter=2), dict(max_iter=3),
                        dict(max_iter=500, max_time=0.02), dict(max_iter=500, max_time=1e-6)]
            for k in range(40):
                c.set_options(**settings[k % len(settings)])
                x = rng.uniform(-3, 3, c.nx) * (10.0 ** rng.integers(-6, 4))
                if k % 7 == 3:
                    x[rng.integers(c.nx)] = INVALID[k % len(INVALID)]
                if k % 11 == 5:
                    c.reset()
                u, st = c.solve(x)
                assert_in_bounds(c, u)
                assert (st.status == STATUS_INVALID) == (not np.all(np.abs(x) <= 1e12))
                # statuses 2..4: the anytime rule applies the cut iterate or the fallback
                assert st.fallback + st.anytime == (1 if STATUS_MAX_ITER <= st.status <= 4 else 0)


# ------------------------------------------------------------------------ no global state
def test_interleaved_instances_bitwise(built):
    """Two instances of one controller (same loaded .so) stepped interleaved give results
    bitwise identical to two separate runs."""
    out, steps = built("kinematic_car"), 6
    xa0, xb0 = CAR_X0, [0.1, -0.15, 0.2, 0.1]
    with Controller(out, max_time=MAX_TIME) as c:
        sep_a = closed_loop(c, xa0, steps)
    with Controller(out, max_time=MAX_TIME) as c:
        sep_b = closed_loop(c, xb0, steps)
    with Controller(out, max_time=MAX_TIME) as a, Controller(out, max_time=MAX_TIME) as b:
        xa, xb = np.asarray(xa0, float), np.asarray(xb0, float)
        for k in range(steps):
            ra, rb = a.solve(xa), b.solve(xb)
            same_result(ra, sep_a[k])
            same_result(rb, sep_b[k])
            xa, xb = a.plant_step(xa, ra[0]), b.plant_step(xb, rb[0])


def test_two_vehicles_in_one_executable(built, driver):
    """libkinematic_car.a + libtwo_trailers.a (+ libunicycle.a) link into one program
    (no symbol clashes), NULL arguments are handled, and both controllers run, bitwise
    as through cffi on their own .so."""
    r = subprocess.run([str(driver), "steps", "4"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[0] == "null_checks ok"
    got: dict = {"kinematic_car": [], "two_trailers": []}
    for ln in lines[1:]:
        name, _, status, *u = ln.split()
        got[name].append((int(status), np.array([float.fromhex(v) for v in u])))
    for name, x0 in (("kinematic_car", CAR_X0), ("two_trailers", TRAILERS_X0)):
        assert len(got[name]) == 4
        with Controller(built(name), max_time=MAX_TIME) as c:
            for (status, u_c), (u_py, st) in zip(got[name], closed_loop(c, x0, 4)):
                assert status == st.status and status in (STATUS_OK, STATUS_ACCEPTABLE)
                assert u_c.tobytes() == u_py.tobytes(), (name, u_c, u_py)
        assert np.max(np.abs(np.array([u for _, u in got[name]]))) > 1e-3  # it moves


# ------------------------------------------------------------------------ memory
def _valgrind(cmd, cwd, timeout=600):
    if shutil.which("valgrind") is None:
        pytest.skip("valgrind not installed")
    vg = ["valgrind", "--tool=memcheck", "--error-exitcode=99", "--leak-check=full",
          "--errors-for-leak-kinds=definite", f"--suppressions={SUPP}"]
    r = subprocess.run(vg + cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    log = r.stderr
    summary = [ln.split("== ", 1)[-1] for ln in log.splitlines()
               if any(k in ln for k in ("ERROR SUMMARY", "definitely lost", "All heap blocks",
                                        "in use at exit", "indirectly lost"))]
    print("\n" + " ".join(cmd[:1]) + ": " + " | ".join(summary))
    assert r.returncode == 0, log[-6000:]
    assert "Invalid read" not in log and "Invalid write" not in log, log[-6000:]
    assert "ERROR SUMMARY: 0 errors" in log, log[-6000:]
    assert ("definitely lost: 0 bytes" in log) or ("no leaks are possible" in log), log[-6000:]
    return r


@pytest.fixture(scope="session")
def car_short_horizon(tmp_path_factory) -> Path:
    """The kinematic car with H = 10 (same code paths as H = 60, ~20x cheaper under memcheck)."""
    spec = make_spec("kinematic_car", horizon=10)
    out = tmp_path_factory.mktemp("kinematic_car_h10")
    build(spec, design_cost(spec), out)
    return out


def test_valgrind_demo(car_short_horizon):
    """memcheck on the pure-C car demo: no invalid accesses, 0 bytes definitely lost.
    The issue asks for 200 steps; under memcheck a step costs ~0.5-1 s even at H = 10,
    so VALGRIND_STEPS (default 40, env NHMPC_VALGRIND_STEPS) steps are run."""
    r = _valgrind(["./kinematic_car_demo", "0,0.2,0,0", str(VALGRIND_STEPS)], car_short_horizon)
    rows = r.stdout.splitlines()
    assert len(rows) == VALGRIND_STEPS + 1
    statuses = {int(row.rsplit(",", 1)[1]) for row in rows[1:]}
    assert statuses & {STATUS_OK, STATUS_ACCEPTABLE}, statuses


def test_valgrind_driver(driver):
    """memcheck on create / valid, invalid and capped solves / destroy and NULL arguments."""
    r = _valgrind([str(driver), "rss", "6", "1"], driver.parent)
    assert "null_checks ok" in r.stdout


def test_rss_flat_over_create_solve_destroy(driver):
    """1000 x (create, solve, invalid solve, warm solve, destroy; max_iter = 2): resident
    memory at the end within 5 % of the value after 100 warm-up iterations."""
    r = subprocess.run([str(driver), "rss", "1000", "100"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    warm, end = (int(v) for v in r.stdout.split("rss_pages")[1].split())
    page_kib = os.sysconf("SC_PAGE_SIZE") / 1024
    print(f"\nRSS after 100 iterations {warm * page_kib:.0f} KiB, "
          f"after 1000 {end * page_kib:.0f} KiB "
          f"({100 * (end - warm) / warm:+.2f} %)")
    assert warm > 0 and abs(end - warm) <= 0.05 * warm, (warm, end)


# ------------------------------------------------------------------------ regeneration
def test_cli_regeneration_byte_identical(tmp_path):
    """`nhmpc-gen VEHICLE.yaml -o DIR` twice (different hash seeds): same files, same bytes."""
    exe = Path(sys.executable).with_name("nhmpc-gen")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "nhmpc_codegen.cli"]
    for i, seed in enumerate(("0", "12345")):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        r = subprocess.run(cmd + [str(ROOT / "examples" / "kinematic_car.yaml"), "-o",
                                  str(tmp_path / f"g{i}")], env=env, capture_output=True,
                           text=True, timeout=300, cwd=tmp_path)
        assert r.returncode == 0, r.stderr

    def tree(d: Path) -> dict:
        return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}

    a, b = tree(tmp_path / "g0"), tree(tmp_path / "g1")
    assert sorted(a) == sorted(b) and len(a) >= 9, sorted(a)
    for f in a:
        assert a[f] == b[f], f
    assert "design.json" in a and "kinematic_car.h" in a and "Makefile" in a
