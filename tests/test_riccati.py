"""The Riccati interior-point core (c_runtime/nh_riccati.c), compiled with small C drivers
under tests/c/ and checked against independent solutions (no mocks)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_lq_ocp_matches_casadi',
    'test_stage_blocks_finite_differences[car]',
    'test_warm_start_shifted_plan',
    'test_deterministic',
    'test_valgrind_clean',
    'test_core_compiles_pedantic_and_needs_only_libm',
    'test_compile_time_dimensions_refuse_other_dimensions',
)

ROOT = Path(__file__).resolve().parent.parent
RUNTIME = ROOT / "c_runtime"
CDIR = Path(__file__).resolve().parent / "c"


def cc(src: Path, out: Path, *extra: str) -> None:
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{RUNTIME}", str(src),
           *extra, "-lm", "-o", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def parse(out: str):
    head, *rest = out.strip().splitlines()
    f = head.split()
    info = {f[i]: float(f[i + 1]) for i in range(0, len(f) - 1, 2)}
    u = np.array([float(l.split()[1]) for l in rest if l.startswith("u ")])  # noqa: E741
    x = np.array([float(l.split()[1]) for l in rest if l.startswith("x ")])
    return info, u, x


# ------------------------------------------------------------------ 1. LQ OCP vs CasADi
NX, NU, H, DT = 2, 1, 20, 0.1
QW, RW, QL = (1.0, 0.1), 0.01, (0.05, -0.02)


def reference(variant: int):
    """The same OCP in CasADi: the QP by qpOASES (exact active set), the nonlinear
    variant by Ipopt at tol 1e-13."""
    A = ca.DM([[1, DT], [0, 1]])
    B = ca.DM([[0.5 * DT * DT], [DT]])
    X = ca.SX.sym("X", NX, H + 1)
    U = ca.SX.sym("U", NU, H)
    f, g, lbg, ubg = 0, [], [], []
    for k in range(H):
        xk, uk = X[:, k], U[:, k]
        f += 0.5 * (QW[0] * xk[0] ** 2 + QW[1] * xk[1] ** 2 + RW * uk[0] ** 2) + QL[0] * xk[0] + QL[1] * xk[1]
        g.append(X[:, k + 1] - (A @ xk + B @ uk)); lbg += [0, 0]; ubg += [0, 0]
        x1 = X[:, k + 1]
        g.append(x1[1]); lbg.append(-0.3); ubg.append(ca.inf)
        if variant in (0, 2):
            g.append(x1[0] + x1[1]); lbg.append(-0.5); ubg.append(0.96)
        else:
            g.append(x1[0] ** 2 + 4 * x1[1] ** 2); lbg.append(-ca.inf); ubg.append(1.1)
        if variant == 2:     # the mixed rows of (x_k, u_k), k = 0..H-1 (x_0 fixed)
            g.append(xk[1] + 0.5 * DT * uk[0]); lbg.append(-0.2); ubg.append(ca.inf)
            g.append(uk[0] ** 2); lbg.append(-ca.inf); ubg.append(0.2)
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    lbw = [1.0, 0.0] + [-ca.inf] * (NX * H) + [-0.5] * (NU * H)
    ubw = [1.0, 0.0] + [ca.inf] * (NX * H) + [0.5] * (NU * H)
    prob = {"x": w, "f": f, "g": ca.vertcat(*g)}
    if variant == 0:
        S = ca.qpsol("S", "qpoases", prob, {"printLevel": "none"})
    else:
        S = ca.nlpsol("S", "ipopt", prob, {"ipopt.tol": 1e-13, "ipopt.print_level": 0, "ipopt.sb": "yes",
                                            "ipopt.bound_relax_factor": 0.0,
                                            "print_time": False})
    r = S(lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, x0=0)
    wv = np.array(r["x"]).ravel()
    return wv[NX * (H + 1):], wv[:NX * (H + 1)], float(r["f"])


@pytest.fixture(scope="module")
def lq_driver(tmp_path_factory):
    out = tmp_path_factory.mktemp("lq") / "riccati_lq"
    cc(CDIR / "riccati_lq.c", out)
    return out


@pytest.mark.parametrize("variant", [0, 1, 2])
def test_lq_ocp_matches_casadi(lq_driver, variant):
    r = subprocess.run([str(lq_driver), str(variant)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    info, u, x = parse(r.stdout)
    assert info["status"] == 0, r.stdout[:300]
    uref, xref, fref = reference(variant)
    # the bounds and path constraints are active somewhere (else the test would be weak)
    if variant == 2:     # the mixed rows instead of the input box
        xr = xref.reshape(-1, NX)
        assert np.max(uref ** 2) > 0.2 - 1e-9
        assert np.min(xr[:-1, 1] + 0.5 * DT * uref) < -0.2 + 1e-9
    else:
        assert np.max(np.abs(uref)) > 0.5 - 1e-9
    assert np.max(np.abs(u - uref)) < 1e-8, np.max(np.abs(u - uref))
    assert np.max(np.abs(x - xref)) < 1e-8
    assert abs(info["obj"] - fref) < 1e-8 * max(1.0, abs(fref))
    warm = [l.split() for l in r.stdout.splitlines() if l.startswith("warm ")][0]
    assert int(warm[1]) == 0 and int(warm[2]) <= 3 and float(warm[3]) < 1e-9, warm
    stop = [l.split() for l in r.stdout.splitlines() if l.startswith("stop ")][0]
    assert stop[1:] == ["3", "3"], stop     # NHR_STOPPED after 3 iterations
    # the solve cut every 3 iterations and resumed, other solves in between: the uncut one
    res = [l.split() for l in r.stdout.splitlines() if l.startswith("resume ")][0]
    assert res[1] == "0" and res[2] == "1" and res[3] == res[4] and int(res[5]) >= 2, res


# ------------------------------------------------------------------ 2.-5. real stage functions
import dataclasses  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402

EXAMPLES = ROOT / "examples"


def _build_vehicle(name: str, outdir: Path, with_ipopt: bool) -> Path:
    """generate the controller (real pipeline), optionally `make` it (Ipopt backend), and
    compile tests/c/riccati_car.c against its CasADi stage functions."""
    from nhmpc_codegen.emit.codegen import generate
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec

    spec = load_spec(EXAMPLES / f"{name}.yaml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0,
                                                                backend="ipopt"))
    generate(spec, derive(spec).cost, outdir)
    if with_ipopt:
        env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
        r = subprocess.run(["make", "-j2"], cwd=outdir, capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stdout + r.stderr
    src = (outdir / f"{name}.c").read_text()
    arr = lambda tag: re.search(rf"{name}_{tag}_\[[A-Z_]+\] = (\{{[^}}]*\}})", src).group(1)  # noqa: E731
    up = name.upper()
    (outdir / "riccati_vehicle.h").write_text(
        f'#include "{name}.h"\n#include "{name}_funcs.h"\n'
        f"#define VEH(f) {name}_##f\n"
        f"#define VEH_NX {up}_NX\n#define VEH_NU {up}_NU\n#define VEH_H {up}_H\n"
        f"#define VEH_DT {up}_DT\n#define VEH_LBU {up}_LBU\n#define VEH_UBU {up}_UBU\n"
        f"#define VEH_SETPOINT {up}_SETPOINT\n#define VEH_Q {arr('q')}\n#define VEH_R {arr('r')}\n#define VEH_FEXP {arr('f')}\n")
    exe = outdir / "riccati_car"
    r = subprocess.run(["gcc", "-std=c99", "-O2", "-g", "-Wall", "-Wextra", "-Werror",
                        f"-I{RUNTIME}", f"-I{outdir}", str(CDIR / "riccati_car.c"),
                        str(outdir / f"{name}_funcs.c"), "-Wno-unused-parameter", "-lm",
                        "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return exe


def run_driver(exe: Path, *args, env=None, timeout=60):
    r = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True,
                       timeout=timeout, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout


def parse_solves(out: str):
    """lines 'cold|warm status S iterations N ... x x1..xn u0 u1..um'"""
    res = []
    for line in out.strip().splitlines():
        f = line.split()
        if f[0] not in ("cold", "warm"):
            continue
        ix, iu = f.index("x"), f.index("u0")
        kv = dict(zip(f[1:ix:2], f[2:ix:2]))
        res.append(dict(kind=f[0], status=int(kv["status"]), iterations=int(kv["iterations"]),
                        kkt=float(kv["kkt"]), obj=float(kv["obj"]), ms=float(kv["ms"]),
                        x=np.array(list(map(float, f[ix + 1:iu]))),
                        u0=np.array(list(map(float, f[iu + 1:])))))
    return res


@pytest.fixture(scope="module")
def car(tmp_path_factory):
    out = tmp_path_factory.mktemp("car")
    return out, _build_vehicle("kinematic_car", out, with_ipopt=True)


@pytest.fixture(scope="module")
def two_trailers(tmp_path_factory):
    out = tmp_path_factory.mktemp("two_trailers")
    return out, _build_vehicle("two_trailers", out, with_ipopt=True)


def ipopt_solve(outdir: Path, states, sequence=False):
    """the Ipopt-backed controller: a fresh (cold) controller per state, or one controller
    over the sequence (its own shifted warm start)"""
    from nhmpc_codegen.run.controller import Controller
    out, c = [], None
    try:
        for x in states:
            if c is None or not sequence:
                if c is not None:
                    c.close()
                c = Controller(outdir, max_time=10.0)
            out.append(c.solve(x))
    finally:
        if c is not None:
            c.close()
    return out


# cross-checks converge to tol without the "acceptable" exit (kkt <= 1e-5 five times):
# on the flat costs that exit leaves u0 uncertain at the 1e-6 level
TIGHT = {**os.environ, "NHR_ACC": "-1"}


# states where the optimal u0 is well determined (far from the setpoint, inputs saturate
# or the cost is not yet flat): u0 must agree with the Ipopt backend to 1e-6
CAR_STATES = [(0.0, 0.2, 0.0, 0.0), (0.2, 0.1, -0.3, 0.2)]
# near the setpoint the cost is ~|z|^12-flat: a KKT tolerance of 1e-10 does not pin u0 to
# 1e-6 (bench/backends/README.md); there the Riccati solution must be at least as good as Ipopt's
CAR_FLAT_STATES = [(0.01, 0.01, 0.02, -0.01), (0.0, 0.05, 0.0, 0.0)]


def test_car_u0_matches_ipopt_backend(car):
    """At (0.2, 0.1, -0.3, 0.2) Ipopt reaches the optimum but may not declare it: it stops
    at max_iter/timeout (status 2/3) for 4 of 6 starts one or two ulp away, and at this one
    with nh_math.h's functions (bench/nh_math/README.md; the ipopt backend keeps the C library's).  A stalled reference counts
    when it stalled at the Riccati solution's value (to 1e-9); u0 is compared either way."""
    outdir, exe = car
    ref = ipopt_solve(outdir, CAR_STATES)
    for x, (ui, st) in zip(CAR_STATES, ref):
        (r,) = parse_solves(run_driver(exe, "solve", "1e-10", *x, env=TIGHT))
        assert r["status"] == 0, r
        assert st.status <= 1 or (st.status in (2, 3) and
                                  abs(r["obj"] - st.value) <= 1e-9 * abs(st.value)), \
            (r, st.status, st.value)
        assert np.max(np.abs(r["u0"] - ui)) < 1e-6, (x, r["u0"], ui)
        assert r["kkt"] <= 1e-10


def test_car_flat_states_not_worse_than_ipopt(car):
    outdir, exe = car
    ref = ipopt_solve(outdir, CAR_FLAT_STATES)
    for x, (ui, st) in zip(CAR_FLAT_STATES, ref):
        (r,) = parse_solves(run_driver(exe, "solve", "1e-10", *x, env=TIGHT))
        assert r["status"] == 0 and st.status <= 1
        assert r["obj"] <= st.value * (1 + 1e-9), (x, r["obj"], st.value)
        assert np.max(np.abs(r["u0"] - ui)) < 1e-3   # same local solution, flat cost


def test_two_trailers_cold_converges(two_trailers):
    """the anchor (FATROP) fails here in restoration; the Riccati IP must converge"""
    outdir, exe = two_trailers
    x = (-0.4, 0.2, 0.0, 0.0, 0.0)
    (r,) = parse_solves(run_driver(exe, "solve", "1e-10", *x))
    assert r["status"] <= 1, r      # the default: acceptable exit on, like the runtime
    (r,) = parse_solves(run_driver(exe, "solve", "1e-10", *x, env=TIGHT))
    assert r["status"] == 0, r
    ((ui, st),) = ipopt_solve(outdir, [x])
    assert st.status <= 1
    assert np.max(np.abs(r["u0"] - ui)) < 1e-6, (r["u0"], ui)
    assert r["obj"] <= st.value * (1 + 1e-4)


@pytest.mark.parametrize("which", ["car", "two_trailers"])
def test_stage_blocks_finite_differences(which, request):
    outdir, exe = request.getfixturevalue(which)
    x = (0.0, 0.2, 0.0, 0.0) if which == "car" else (-0.4, 0.2, 0.0, 0.0, 0.0)
    f = run_driver(exe, "fd", *x).split()
    first, second = float(f[2]), float(f[4])
    assert first < 1e-6, f      # F_jac, l_grad vs central differences of F, l
    assert second < 1e-5, f     # densified stage_hess vs differences of the gradients


def test_warm_start_shifted_plan(car):
    """solve, shift by one stage, re-solve at the model's next state: few iterations; each
    u0 agrees with the Ipopt backend fed the same states (its own warm start)"""
    outdir, exe = car
    res = parse_solves(run_driver(exe, "loop", "1e-10", 4, 0.0, 0.2, 0.0, 0.0, env=TIGHT))
    assert res[0]["kind"] == "cold" and len(res) == 5
    warm = res[1:]
    assert all(r["status"] == 0 for r in warm)
    assert max(r["iterations"] for r in warm) <= 10, [r["iterations"] for r in warm]
    # the default (acceptable exit on) also stays short
    fast = parse_solves(run_driver(exe, "loop", "1e-10", 4, 0.0, 0.2, 0.0, 0.0))[1:]
    assert all(r["status"] <= 1 for r in fast)
    assert max(r["iterations"] for r in fast) <= 15, [r["iterations"] for r in fast]
    ref = ipopt_solve(outdir, [r["x"] for r in res], sequence=True)
    compared = 0
    for r, (ui, st) in zip(res, ref):
        assert st.status <= 1
        if st.status == 0:      # Ipopt converged to tol: u0 agrees to 1e-6
            assert np.max(np.abs(r["u0"] - ui)) < 1e-6, (r["x"], r["u0"], ui)
            compared += 1
        else:                   # Ipopt stopped at its acceptable level: ours is not worse
            assert r["obj"] <= st.value * (1 + 1e-6), (r["x"], r["obj"], st.value)
            assert np.max(np.abs(r["u0"] - ui)) < 1e-5, (r["x"], r["u0"], ui)
    assert compared + sum(st.status == 1 for _, st in ref) == len(ref)


def test_deterministic(car):
    _, exe = car
    a = run_driver(exe, "loop", "1e-10", 2, 0.0, 0.2, 0.0, 0.0)
    b = run_driver(exe, "loop", "1e-10", 2, 0.0, 0.2, 0.0, 0.0)
    strip = lambda s: [re.sub(r" ms \S+", "", l) for l in s.splitlines()]  # noqa: E731
    assert strip(a) == strip(b)


# ------------------------------------------------------------------ 5. memory, portability
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_valgrind_clean(car, lq_driver):
    _, exe = car
    for cmd in ([str(exe), "loop", "1e-10", "1", "0", "0.2", "0", "0"], [str(lq_driver), "1"]):
        r = subprocess.run(["valgrind", "-q", "--error-exitcode=9", "--leak-check=full",
                            "--errors-for-leak-kinds=definite", *cmd],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "ERROR SUMMARY" not in r.stderr or "0 errors" in r.stderr


CORE_TU = CDIR / "nhr_compile.c"
LIBM_AND_STRING = {"sqrt", "log", "pow", "fabs", "memset", "memcpy", "memmove"}


def undefined_symbols(obj: Path, nm: str = "nm"):
    r = subprocess.run([nm, "-u", str(obj)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return {l.split()[-1] for l in r.stdout.splitlines() if l.strip()}


def test_core_compiles_pedantic_and_needs_only_libm(tmp_path):
    obj = tmp_path / "core.o"
    r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2",
                        f"-I{RUNTIME}", "-c", str(CORE_TU), "-o", str(obj)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    und = undefined_symbols(obj)
    assert und <= LIBM_AND_STRING, und - LIBM_AND_STRING   # no malloc, no stdio, no POSIX


def test_core_compiles_for_cortex_m7(tmp_path):
    arm = shutil.which("arm-none-eabi-gcc")
    if arm is None:
        pytest.skip("arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    obj = tmp_path / "core_m7.o"
    r = subprocess.run([arm, "-std=c99", "-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=hard",
                        "-mfpu=fpv5-d16", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{RUNTIME}",
                        "-c", str(CORE_TU), "-o", str(obj)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    nm = shutil.which("arm-none-eabi-nm") or "nm"
    und = undefined_symbols(obj, nm)
    # the M7 build may call the AEABI double helpers; nothing else beyond libm/string
    extra = {s for s in und - LIBM_AND_STRING if not s.startswith("__aeabi_")}
    assert not extra, extra


# ------------------------------------------------------------------ 6. the fused warm start
@pytest.mark.parametrize("name,x0,steps", [("kinematic_car", "0,0.2,0,0", 30),
                                           ("two_trailers", "-0.4,0.2,0,0,0", 12)])
def test_fused_warm_start_gives_the_same_closed_loop(tmp_path, name, x0, steps):
    """A warm start takes its first and second derivatives from <name>_stage_derivs in one
    evaluation per stage (NHR_FUSED_START, the default) instead of F_jac/l_grad and then
    stage_hess, and the Riccati recursion runs with the dimensions as compile-time constants
    (NHR_CONST_NX/NU from the generated <name>.c): against a build with neither, the
    generated demo's closed loop is the same bit for bit (solve_ms apart), warm steps with
    and without iterations included (bench/firmware/README.md)."""
    from nhmpc_codegen.cli import generate_outdir
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    generate_outdir(EXAMPLES / f"{name}.yaml", tmp_path / "fused")
    shutil.copytree(tmp_path / "fused", tmp_path / "separate")
    src = tmp_path / "separate" / f"{name}.c"
    text = src.read_text()
    generic = re.sub(r"#define NHR_CONST_N[XU] \d+[^\n]*\n", "", text)
    assert text.count("#define NHR_CONST_N") == 2 and "NHR_CONST_N" not in generic
    src.write_text(generic)
    rows = {}
    for tag, cpp in (("fused", ""), ("separate", "-DNHR_FUSED_START=0")):
        out = tmp_path / tag
        r = subprocess.run(["make", "-j2", f"{name}_demo", f"CPPFLAGS={cpp}"], cwd=out,
                           capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stdout + r.stderr
        r = subprocess.run([str(out / f"{name}_demo"), "--max-time", "10", x0, str(steps)],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.strip().splitlines()
        ms = lines[0].split(",").index("solve_ms")
        rows[tag] = [[v for i, v in enumerate(line.split(",")) if i != ms] for line in lines]
    assert len(rows["fused"]) == steps + 1
    assert rows["fused"] == rows["separate"]
    it = rows["fused"][0].index("iterations")
    iters = [int(r[it]) for r in rows["fused"][2:]]              # the warm steps
    assert 0 in iters and max(iters) >= 5, iters                 # both kinds are compared


def test_compile_time_dimensions_refuse_other_dimensions(tmp_path):
    """With NHR_CONST_NX/NU (as the generated <name>.c defines them) the solver exists only
    for those dimensions: a workspace of other ones has size 0 and nhr_init refuses it; the
    same dimensions give the generic build's size."""
    src = tmp_path / "dims.c"
    src.write_text(
        '#include <stdio.h>\n#include "nh_riccati.c"\n'
        "int main(void)\n{\n"
        "    static double mem[4096];\n"
        "    int (*solve)(nhr_solver *, const nhr_problem *, const double *, const nhr_options *,\n"
        "                 nhr_info *) = nhr_solve;\n"
        "    nhr_dims ok = {3, 2, 1, 4, 0}, nx = {4, 2, 1, 4, 0}, nu = {3, 1, 1, 4, 0};\n"
        '    printf("%lu %lu %lu %d %d\\n", (unsigned long)nhr_work_size(&ok),\n'
        "           (unsigned long)nhr_work_size(&nx), (unsigned long)nhr_work_size(&nu),\n"
        "           nhr_init(mem, sizeof mem, &ok) != NULL, nhr_init(mem, sizeof mem, &nx) != NULL);\n"
        "    return solve == NULL;\n}\n")
    sizes = {}
    for tag, extra in (("const", ["-DNHR_CONST_NX=3", "-DNHR_CONST_NU=2"]), ("generic", [])):
        exe = tmp_path / f"dims_{tag}"
        cc(src, exe, *extra)
        sizes[tag] = [int(v) for v in run_driver(exe).split()]
    ok, wrong_nx, wrong_nu, init_ok, init_wrong = sizes["const"]
    assert ok > 0 and wrong_nx == 0 and wrong_nu == 0 and init_ok == 1 and init_wrong == 0
    assert ok == sizes["generic"][0] and sizes["generic"][1] > ok and sizes["generic"][2] > 0
