"""The Riccati backend as a product: a controller without Ipopt (ldd, no pkg-config), the
same <name>.h API, its sources compile for a Cortex-M7 with newlib (the clock hook), and it
agrees with the Ipopt backend on the same states."""
from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.derive.design import derive

from test_closed_loop import MAX_TIME, make_spec

M7 = ["-std=c99", "-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv5-d16", "-O2",
      "-Wall", "-Wextra", "-c"]


@pytest.fixture(scope="module")
def riccati_car(tmp_path_factory):
    spec = make_spec("kinematic_car", backend="riccati")
    out = tmp_path_factory.mktemp("car_riccati")
    generate(spec, derive(spec).cost, out)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    # no pkg-config at all: a PKG_CONFIG that fails would stop an Ipopt build
    r = subprocess.run(["make", "-j2", "PKG_CONFIG=/nonexistent/pkg-config"], cwd=out,
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "warning" not in (r.stdout + r.stderr).lower()
    return out


def test_riccati_controller_links_no_ipopt(riccati_car):
    for f in ("kinematic_car_demo", "libkinematic_car.so"):
        r = subprocess.run(["ldd", str(riccati_car / f)], capture_output=True, text=True)
        assert r.returncode == 0
        assert "ipopt" not in r.stdout.lower() and "mumps" not in r.stdout.lower(), r.stdout
    assert not (riccati_car / "backend_ipopt.c").exists()
    assert "#include <IpStdCInterface.h>" not in (riccati_car / "nhmpc_runtime.c").read_text()


def test_riccati_demo_parks_the_car(riccati_car):
    r = subprocess.run(["./kinematic_car_demo", "--max-time", "10", "0,0.2,0,0", "60"],
                       cwd=riccati_car, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows = [list(map(float, line.split(","))) for line in r.stdout.splitlines()[1:]]
    last = rows[-1]
    assert abs(last[2]) <= 1e-6          # y after 15 s: the paper's end state
    assert all(int(row[-1]) in (0, 1) for row in rows)


def test_backends_agree_on_the_first_solve(riccati_car, tmp_path):
    """Same NLP, two solvers: from the same cold state both converge, to values within 1e-6
    relative and first inputs within 1e-4 (the |z|^12 cost is flat: an acceptable exit at
    1e-5 does not pin u0 closer; tests/test_riccati.py checks 1e-6 at tol without it)."""
    spec = make_spec("kinematic_car", backend="ipopt")
    generate(spec, derive(spec).cost, tmp_path)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    subprocess.run(["make", "-j2"], cwd=tmp_path, check=True, capture_output=True, env=env)
    for x in ([0.0, 0.2, 0.0, 0.0], [0.2, 0.1, -0.3, 0.2]):
        with Controller(riccati_car, max_time=MAX_TIME) as a, Controller(tmp_path, max_time=MAX_TIME) as b:
            ua, sa = a.solve(x)
            ub, sb = b.solve(x)
        # Ipopt (b) may stall at the optimum of (0.2, 0.1, -0.3, 0.2) without declaring it
        # (max_iter/timeout): it does so at 4 of 6 starts one or two ulp away, and at this one
        # when its stage functions use nh_math.h (bench/nh_math/README.md; the ipopt backend keeps
        # the C library's); it counts when its value is the Riccati one (below)
        assert sa.status in (0, 1) and sb.status in (0, 1, 2, 3), (sa.status, sb.status)
        assert abs(sa.value - sb.value) <= 1e-6 * abs(sb.value), (sa.value, sb.value)
        assert np.max(np.abs(ua - ub)) <= 1e-4, (ua, ub)


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                    reason="arm-none-eabi-gcc missing (apt-get install gcc-arm-none-eabi "
                           "libnewlib-arm-none-eabi; .ci/run installs it)")
def test_riccati_sources_compile_for_cortex_m7(riccati_car, tmp_path):
    """<name>.c (core + Riccati adapter + solver) and <name>_funcs.c with newlib: C99, no
    POSIX (the clock comes through -DNH_CLOCK), warning-free."""
    for src, extra in (("kinematic_car.c", ["-DNH_CLOCK=board_clock"]),
                       ("kinematic_car_funcs.c", ["-Wno-unused-parameter"])):
        r = subprocess.run(["arm-none-eabi-gcc", *M7, *extra, src, "-o", str(tmp_path / (src + ".o"))],
                           cwd=riccati_car, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        assert "warning" not in r.stderr.lower(), r.stderr
        size = subprocess.run(["arm-none-eabi-size", str(tmp_path / (src + ".o"))],
                              capture_output=True, text=True).stdout.splitlines()[1].split()
        assert int(size[1]) == 0 and int(size[2]) == 0     # no data, no bss: no global state


CREATE_IN_DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "kinematic_car.h"
/* every malloc/calloc/realloc of the process is counted (-Wl,--wrap=...) */
static long n_alloc = 0;
void *__real_malloc(size_t); void *__real_calloc(size_t, size_t); void *__real_realloc(void *, size_t);
void *__wrap_malloc(size_t n) { ++n_alloc; return __real_malloc(n); }
void *__wrap_calloc(size_t a, size_t b) { ++n_alloc; return __real_calloc(a, b); }
void *__wrap_realloc(void *p, size_t n) { ++n_alloc; return __real_realloc(p, n); }
static unsigned char block[4 << 20];
int main(void)
{
    double x[4] = {0, 0.2, 0, 0}, xa[4], xb[4], ua[2], ub[2], xn[4];
    kinematic_car_stats st;
    size_t need = kinematic_car_work_size();
    kinematic_car_handle *a, *b;
    long before;
    int k;
    if (need + 3 > sizeof block) return 3;
    if (kinematic_car_create_in(block + 3, need - 64, NULL) != NULL) return 4;   /* too small */
    a = kinematic_car_create(NULL);                          /* mallocs its block once */
    before = n_alloc;
    b = kinematic_car_create_in(block + 3, need, NULL);       /* misaligned on purpose */
    if (b == NULL) return 5;
    memcpy(xa, x, sizeof x); memcpy(xb, x, sizeof x);
    for (k = 0; k < 20; ++k) {
        long m0 = n_alloc;
        kinematic_car_solve(a, xa, ua, &st);
        m0 = n_alloc - m0;
        before += m0;              /* allocations of the malloc'ed controller, not counted */
        kinematic_car_solve(b, xb, ub, &st);
        if (memcmp(ua, ub, sizeof ua) != 0) return 6;          /* same bits */
        kinematic_car_plant_step(xa, ua, 0.25, 40, xn); memcpy(xa, xn, sizeof xn);
        kinematic_car_plant_step(xb, ub, 0.25, 40, xn); memcpy(xb, xn, sizeof xn);
    }
    printf("work_size %zu allocations_in_caller_block %ld y %.3e kkt %.2e\n", need,
           n_alloc - before, xb[1], st.kkt);
    kinematic_car_destroy(a);
    kinematic_car_destroy(b);
    return 0;
}
"""


def test_create_in_caller_buffer_allocates_nothing(riccati_car, tmp_path):
    """<name>_create_in on a caller's (misaligned, static) block: no malloc/calloc/realloc by
    create or by 20 solves, bit-identical inputs to <name>_create's, too small -> NULL."""
    (tmp_path / "drv.c").write_text(CREATE_IN_DRIVER)
    exe = tmp_path / "drv"
    r = subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", f"-I{riccati_car}",
                        str(tmp_path / "drv.c"), str(riccati_car / "libkinematic_car.a"), "-lm",
                        "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc", "-o", str(exe)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(exe)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.returncode, r.stdout, r.stderr)
    f = r.stdout.split()
    assert f[0] == "work_size" and int(f[1]) > 0
    assert int(f[3]) == 0, r.stdout          # nothing allocated for the caller-block controller
    assert abs(float(f[5])) < 0.2            # it is parking (y from 0.2)
    assert float(f[7]) >= 0.0                # a KKT residual is reported
