"""The Riccati interior-point core (c_runtime/nh_riccati.c), compiled with small C drivers
under tests/c/ and checked against independent solutions (no mocks)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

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
    u = np.array([float(l.split()[1]) for l in rest if l.startswith("u ")])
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
        if variant == 0:
            g.append(x1[0] + x1[1]); lbg.append(-0.5); ubg.append(0.96)
        else:
            g.append(x1[0] ** 2 + 4 * x1[1] ** 2); lbg.append(-ca.inf); ubg.append(1.1)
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


@pytest.mark.parametrize("variant", [0, 1])
def test_lq_ocp_matches_casadi(lq_driver, variant):
    r = subprocess.run([str(lq_driver), str(variant)], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stdout + r.stderr
    info, u, x = parse(r.stdout)
    assert info["status"] == 0, r.stdout[:300]
    uref, xref, fref = reference(variant)
    # the bounds and path constraints are active somewhere (else the test would be weak)
    assert np.max(np.abs(uref)) > 0.5 - 1e-9
    assert np.max(np.abs(u - uref)) < 1e-8, np.max(np.abs(u - uref))
    assert np.max(np.abs(x - xref)) < 1e-8
    assert abs(info["obj"] - fref) < 1e-8 * max(1.0, abs(fref))


# ------------------------------------------------------------------ 2.-5. real stage functions
import dataclasses  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402

EXAMPLES = ROOT / "examples"


def _build_vehicle(name: str, outdir: Path, with_ipopt: bool) -> Path:
    """generate the controller (real pipeline), optionally `make` it (Ipopt backend), and
    compile tests/c/riccati_car.c against its CasADi stage functions."""
    from nhmpc_codegen.codegen import generate
    from nhmpc_codegen.design import derive
    from nhmpc_codegen.spec import load_spec

    spec = load_spec(EXAMPLES / f"{name}.yaml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0))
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
        f"#define VEH_SETPOINT {up}_SETPOINT\n#define VEH_R {arr('r')}\n#define VEH_FEXP {arr('f')}\n")
    exe = outdir / "riccati_car"
    r = subprocess.run(["gcc", "-std=c99", "-O2", "-g", "-Wall", "-Wextra", "-Werror",
                        f"-I{RUNTIME}", f"-I{outdir}", str(CDIR / "riccati_car.c"),
                        str(outdir / f"{name}_funcs.c"), "-Wno-unused-parameter", "-lm",
                        "-o", str(exe)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return exe
