"""The generated Makefile as an embedder or a cross build uses it (real make, gcc, Ipopt):

(a) CC, AR, CPPFLAGS, CFLAGS, LDFLAGS and PKG_CONFIG are honoured; IPOPT_CFLAGS/IPOPT_LIBS
    replace pkg-config (which then never runs); the toolchain -L directories recorded in
    ipopt.pc do not reach the link; lib<name>.so has a SONAME; `make install`; only
    <name>_* symbols are exported (the .so: exactly <name>.h); <name>_funcs.c compiles
    without -Wmissing-prototypes warnings; the demo's command-line options; a riccati
    Makefile needs no pkg-config.
(b) an aarch64 cross build of the unicycle (ipopt backend) against Debian's arm64 Ipopt (sysroot made by
    tools/ipopt-arm64-sysroot.sh), run under qemu-aarch64, matches the host build to 1e-9.
    Skips with the reason when the cross toolchain, qemu or the sysroot is unavailable.
"""
from __future__ import annotations

import csv
import io
import os
import re
import shutil
import stat
import subprocess
from pathlib import Path

import jinja2
import numpy as np
import pytest

from nhmpc_codegen.cli import generate_outdir
from nhmpc_codegen.run.controller import Controller

from test_reliability import ipopt_link_flags

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_make_variables_honoured',
    'test_pkg_config_variable',
    'test_toolchain_dirs_from_ipopt_pc_do_not_reach_the_link',
    'test_make_install',
    'test_exported_symbols_and_prototypes',
    'test_riccati_makefile_needs_no_pkg_config',
    'test_demo_options_reach_the_controller',
    'test_demo_bad_options',
)

ROOT = Path(__file__).resolve().parent.parent
NAME = "unicycle"
X0 = "0,0,0"
SYSROOT_SCRIPT = ROOT / "tools" / "ipopt-arm64-sysroot.sh"
CROSS_CC, CROSS_AR, QEMU = "aarch64-linux-gnu-gcc", "aarch64-linux-gnu-ar", "qemu-aarch64"
# no deadline: host and qemu must run the same iterations (qemu is ~30x slower)
NO_DEADLINE = "1000"


def make_env() -> dict:
    """make without the parent's MAKEFLAGS (under `make test`) and without the caller's
    CC/CFLAGS/... so that only the variables a test passes count."""
    drop = {"MAKEFLAGS", "MFLAGS", "MAKELEVEL", "CC", "AR", "CPPFLAGS", "CFLAGS", "LDFLAGS",
            "PKG_CONFIG", "IPOPT_CFLAGS", "IPOPT_LIBS", "PREFIX", "DESTDIR"}
    return {k: v for k, v in os.environ.items() if k not in drop}


def make(outdir: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["make", *args], cwd=outdir, capture_output=True, text=True,
                       env=make_env(), timeout=600)
    if check:
        assert r.returncode == 0, r.stdout + r.stderr
    return r


def ipopt_cflags() -> str:
    return subprocess.run(["pkg-config", "--cflags", "ipopt"], capture_output=True, text=True,
                          check=True).stdout.strip()


def logging_tool(path: Path, log: Path, exec_: str | None = None) -> str:
    """A shell script that appends its arguments to ``log`` and then execs ``exec_``
    (or fails when ``exec_`` is None)."""
    tail = f'exec {exec_} "$@"' if exec_ else "exit 1"
    path.write_text(f'#!/bin/sh\necho "$*" >> "{log}"\n{tail}\n')
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return str(path)


def csv_rows(text: str) -> list:
    return list(csv.DictReader(io.StringIO(text)))


def with_backend(example: str, backend: str, tmp: Path) -> Path:
    """The example's YAML with an explicit solver backend."""
    text = (ROOT / "examples" / f"{example}.yaml").read_text()
    text = text.replace("max_time: 0.25}", f"max_time: 0.25, backend: {backend}}}")
    assert f"backend: {backend}" in text
    (tmp / f"{example}_{backend}.yaml").write_text(text)
    return tmp / f"{example}_{backend}.yaml"


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> Path:
    """The unicycle on the ipopt backend: (a) and (b) are about its pkg-config route."""
    tmp = tmp_path_factory.mktemp("gen")
    out = tmp / NAME
    generate_outdir(with_backend(NAME, "ipopt", tmp), out)
    return out


@pytest.fixture
def outdir(generated, tmp_path) -> Path:
    """A fresh copy of the generated unicycle directory."""
    d = tmp_path / NAME
    shutil.copytree(generated, d)
    return d


@pytest.fixture(scope="module")
def host_build(generated, tmp_path_factory) -> Path:
    """The unicycle built with the defaults (`make`)."""
    d = tmp_path_factory.mktemp("host") / NAME
    shutil.copytree(generated, d)
    make(d, "-j2")
    return d


# ------------------------------------------------------------------ (a) the Makefile
def test_make_variables_honoured(outdir, tmp_path):
    log = tmp_path / "tools.log"
    cc = logging_tool(tmp_path / "my-cc", log, "gcc")
    ar = logging_tool(tmp_path / "my-ar", log, "ar")
    pkg = logging_tool(tmp_path / "my-pkg-config", tmp_path / "pkg.log")   # fails if run
    ipopt_libs = " ".join(ipopt_link_flags())
    args = [f"CC={cc}", f"AR={ar}", "CPPFLAGS=-DNH_TEST_CPPFLAGS=1",
            "CFLAGS=-O1 -Wall -Wextra -std=c99 -DNH_TEST_CFLAGS=1",
            "LDFLAGS=-Wl,-z,now", f"PKG_CONFIG={pkg}",
            f"IPOPT_CFLAGS={ipopt_cflags()}", f"IPOPT_LIBS={ipopt_libs}"]
    dry = make(outdir, "-n", *args).stdout
    commands = [ln for ln in dry.splitlines() if ln.startswith(cc)]
    compiles = [ln for ln in commands if " -c " in ln]
    links = [ln for ln in commands if " -c " not in ln]
    assert len(compiles) == 4 and len(links) == 2, dry   # {name,funcs} x {static,pic}; .so, demo
    for ln in compiles:
        assert "-DNH_TEST_CPPFLAGS=1" in ln and "-DNH_TEST_CFLAGS=1" in ln and "-O1" in ln, ln
        assert "-O2" not in ln, ln                         # CFLAGS replaced the default
    for ln in links:
        assert "-Wl,-z,now" in ln and ipopt_libs in ln, ln
    assert any(ln.startswith(f"{ar} rcs lib{NAME}.a") for ln in dry.splitlines()), dry

    r = make(outdir, *args)
    assert "warning:" not in (r.stdout + r.stderr).lower(), r.stdout + r.stderr
    assert not (tmp_path / "pkg.log").exists(), "pkg-config ran although both IPOPT_* were given"
    used = log.read_text().splitlines()
    assert sum(" -c " in ln for ln in used) == 4 and any(ln.startswith("rcs ") for ln in used)
    dyn = subprocess.run(["readelf", "-d", f"lib{NAME}.so"], cwd=outdir, capture_output=True,
                         text=True, check=True).stdout
    assert re.search(r"\(SONAME\)\s+Library soname: \[lib%s\.so\.0\]" % NAME, dyn), dyn
    assert "BIND_NOW" in dyn or re.search(r"\(FLAGS\).*NOW", dyn), dyn   # LDFLAGS reached ld
    demo = subprocess.run([f"./{NAME}_demo", X0, "2"], cwd=outdir, capture_output=True,
                          text=True, check=True).stdout
    assert len(csv_rows(demo)) == 2


def test_pkg_config_variable(outdir, tmp_path):
    """PKG_CONFIG=... is the pkg-config that runs, once per flag; a failing one is an error
    that says what to pass instead."""
    log = tmp_path / "pkg.log"
    pkg = logging_tool(tmp_path / "cross-pkg-config", log, "pkg-config")
    make(outdir, f"PKG_CONFIG={pkg}")
    assert sorted(log.read_text().splitlines()) == ["--cflags ipopt", "--libs ipopt"]
    assert (outdir / f"{NAME}_demo").exists()

    r = make(outdir, "clean", "all", "PKG_CONFIG=/nonexistent/pkg-config", check=False)
    assert r.returncode != 0
    assert "IPOPT_CFLAGS" in r.stderr and "/nonexistent/pkg-config" in r.stderr, r.stderr


def test_toolchain_dirs_from_ipopt_pc_do_not_reach_the_link(outdir, tmp_path):
    """ipopt.pc (libtool) lists the -L search path of the compiler Ipopt was built with; a
    cross link must not get the build machine's directories. Other -L directories stay."""
    fake = tmp_path / "fake-pkg-config"
    fake.write_text(
        "#!/bin/sh\ncase \"$*\" in\n"
        f"  *--cflags*) echo '{ipopt_cflags()}' ;;\n"
        "  *--libs*) echo '-L/opt/ipopt/lib -lipopt -L/usr/lib/gcc/x86_64-linux-gnu/12 "
        "-L/usr/lib/gcc/x86_64-linux-gnu/12/../../../x86_64-linux-gnu -L/lib/x86_64-linux-gnu "
        "-L/lib/../lib -L/usr/lib/x86_64-linux-gnu -L/usr/lib/../lib -L/usr/lib "
        "-L/sysroot/usr/lib/gcc/aarch64-linux-gnu/12 -L/sysroot/usr/lib/aarch64-linux-gnu "
        "-lm' ;;\nesac\n")
    fake.chmod(0o755)
    dry = make(outdir, "-n", f"PKG_CONFIG={fake}").stdout
    links = [ln for ln in dry.splitlines() if ln.startswith("cc ") and " -c " not in ln]
    assert len(links) == 2, dry
    for ln in links:
        dirs = re.findall(r"-L(\S+)", ln)
        assert dirs == ["/opt/ipopt/lib", "/sysroot/usr/lib/aarch64-linux-gnu"], ln


def test_make_install(outdir, tmp_path):
    stage = tmp_path / "stage"
    make(outdir, "-j2")
    make(outdir, "install", "PREFIX=/opt/nh", f"DESTDIR={stage}")
    root = stage / "opt" / "nh"
    lib = root / "lib"
    assert sorted(p.name for p in lib.iterdir()) == [f"lib{NAME}.a", f"lib{NAME}.so",
                                                     f"lib{NAME}.so.0"]
    assert os.readlink(lib / f"lib{NAME}.so") == f"lib{NAME}.so.0"   # relative: relocatable
    assert not (lib / f"lib{NAME}.so.0").is_symlink()
    assert [p.name for p in (root / "include").iterdir()] == [f"{NAME}.h"]
    assert os.access(root / "bin" / f"{NAME}_demo", os.X_OK)

    # an embedder's program against the installed library (by its SONAME at run time)
    (tmp_path / "main.c").write_text(
        f'#include <stdio.h>\n#include "{NAME}.h"\n'
        "int main(void) {\n"
        f"    double x[{NAME.upper()}_NX] = {{0}}, u[{NAME.upper()}_NU];\n"
        f"    {NAME}_stats st;\n    {NAME}_handle *h = {NAME}_create(NULL);\n"
        f"    if (h == NULL) return 1;\n    {NAME}_solve(h, x, u, &st);\n"
        f'    printf("%d\\n", st.status);\n    {NAME}_destroy(h);\n    return 0;\n}}\n')
    subprocess.run(["cc", "-Wall", "-Wextra", "-std=c99", f"-I{root / 'include'}", "main.c",
                    f"-L{lib}", f"-l{NAME}", "-o", "main"], cwd=tmp_path, check=True)
    needed = subprocess.run(["readelf", "-d", "main"], cwd=tmp_path, capture_output=True,
                            text=True, check=True).stdout
    assert f"[lib{NAME}.so.0]" in needed, needed
    r = subprocess.run(["./main"], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, LD_LIBRARY_PATH=str(lib)))
    assert r.returncode == 0 and r.stdout.strip().isdigit(), (r.stdout, r.stderr)


def _defined_globals(*cmd: str, cwd: Path) -> list:
    out = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, check=True).stdout
    return sorted({ln.split()[-1] for ln in out.splitlines()
                   if len(ln.split()) == 3 and ln.split()[1] in "TDRBVW"})


def test_exported_symbols_and_prototypes(host_build):
    d = host_build
    header = (d / f"{NAME}.h").read_text()
    api = sorted(set(re.findall(r"\b(%s_[a-z_]+)\s*\(" % NAME, header)))
    static = _defined_globals("nm", "-g", "--defined-only", f"lib{NAME}.a", cwd=d)
    assert static and all(s.startswith(f"{NAME}_") for s in static), static
    assert not [s for s in static if s.startswith(f"{NAME}_funcs_")], static   # casadi_sq etc.
    # the CasADi stage functions that <name>.c calls across the two objects stay reachable
    for f in ("F", "l", "l_grad", "F_jac", "stage_hess", "xdot", "regularity"):
        for suffix in ("", "_work", "_sparsity_out"):
            assert f"{NAME}_{f}{suffix}" in static, f
    assert set(api) <= set(static)
    # the shared library exports exactly the API of <name>.h
    assert _defined_globals("nm", "-D", "--defined-only", f"lib{NAME}.so", cwd=d) == api

    funcs = (d / f"{NAME}_funcs.c").read_text()
    assert f'#include "{NAME}_funcs.h"' in funcs
    for src, extra in ((f"{NAME}_funcs.c", ["-Wno-unused-parameter"]),
                       (f"{NAME}.c", ipopt_cflags().split()), (f"{NAME}_demo.c", [])):
        r = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wmissing-prototypes",
                            *extra, "-c", src, "-o", os.devnull], cwd=d, capture_output=True,
                           text=True)
        assert r.returncode == 0 and "warning:" not in r.stderr, (src, r.stderr)


def test_riccati_makefile_needs_no_pkg_config(outdir, tmp_path):
    """The template for the second backend: no pkg-config, no Ipopt, only libm."""
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(ROOT / "templates")),
                             keep_trailing_newline=True, undefined=jinja2.StrictUndefined)
    (outdir / "Makefile").write_text(env.get_template("Makefile.j2").render(
        name=NAME, backend="riccati", runtime_files=["nhmpc_runtime.c", "nhmpc_runtime.h"]))
    pkg = logging_tool(tmp_path / "pkg-config", tmp_path / "pkg.log")
    dry = make(outdir, "-n", f"PKG_CONFIG={pkg}", "CC=aarch64-linux-gnu-gcc").stdout
    assert not (tmp_path / "pkg.log").exists()
    links = [ln for ln in dry.splitlines() if ln.startswith("aarch64-linux-gnu-gcc")
             and " -c " not in ln]
    assert len(links) == 2, dry
    for ln in links:
        assert "ipopt" not in ln and "-L" not in ln and ln.endswith("-lm"), ln
    assert "ipopt" not in dry


# ------------------------------------------------------------------ (a) the demo's options
def test_demo_options_reach_the_controller(host_build):
    """--max-time/--max-iter/--tol create the controller with those options: the demo's
    closed loop equals the cffi controller's with the same options (no deadline hit)."""
    opts = dict(max_time=float(NO_DEADLINE), max_iter=4, tol=1e-6)
    out = subprocess.run([f"./{NAME}_demo", "--max-time", NO_DEADLINE, "--max-iter=4",
                          "--tol", "1e-6", "--budget", "0", X0, "4"], cwd=host_build, capture_output=True,
                         text=True, check=True).stdout
    rows = csv_rows(out)
    assert len(rows) == 4
    demo_u = np.array([[float(r["v"]), float(r["omega"])] for r in rows])
    with Controller(host_build, **opts) as c:
        x, us, statuses = np.zeros(3), [], []
        for _ in range(4):
            u, st = c.solve(x)
            us.append(u)
            statuses.append(st.status)
            x = c.plant_step(x, u)
    np.testing.assert_allclose(np.array(us), demo_u, rtol=0, atol=1e-12)
    assert [int(r["status"]) for r in rows] == statuses
    assert 2 in statuses      # max_iter = 4 really capped a solve (status 2: iteration cap)


@pytest.mark.parametrize("args, message", [
    (["--max-time", "0", X0, "3"], "--max-time"),
    (["--max-time=abc", X0, "3"], "--max-time"),
    (["--max-iter", "1.5", X0, "3"], "--max-iter"),
    (["--tol", "-1", X0, "3"], "--tol"),
    (["--tol"], "--tol"),
    (["--budget", "-1", X0, "3"], "--budget"),
    (["--frobnicate", "1", X0, "3"], "--frobnicate"),
    ([X0], "expected"),
    ([X0, "3", "4"], "unexpected"),
])
def test_demo_bad_options(host_build, args, message):
    r = subprocess.run([f"./{NAME}_demo", *args], cwd=host_build, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.startswith("error: ") and message in r.stderr, r.stderr
    assert len(r.stderr.splitlines()) == 1 and r.stdout == ""


# ------------------------------------------------------------------ (b) aarch64 cross build
@pytest.fixture(scope="session")
def arm64_sysroot() -> Path:
    """Debian's arm64 Ipopt unpacked by tools/ipopt-arm64-sysroot.sh into build/ (kept
    between sessions; `make clean` removes it; absolute paths inside: do not move it)."""
    missing = [t for t in (CROSS_CC, CROSS_AR, QEMU, "apt-get", "dpkg-deb")
               if shutil.which(t) is None]
    if missing:
        pytest.skip(f"aarch64 cross build needs {', '.join(missing)} "
                    "(apt-get install gcc-aarch64-linux-gnu qemu-user)")
    sysroot = ROOT / "build" / "ipopt-arm64-sysroot"
    r = subprocess.run(["sh", str(SYSROOT_SCRIPT), str(sysroot)], capture_output=True,
                       text=True, timeout=900)
    if r.returncode != 0:
        tail = (r.stderr.strip().splitlines() or ["no output"])[-1]
        pytest.skip(f"no arm64 Ipopt sysroot ({SYSROOT_SCRIPT.name} failed: {tail})")
    return sysroot.resolve()   # the script's flags and pkg-config name the physical path


def sysroot_flags(sysroot: Path) -> dict:
    text = (sysroot / "ipopt-flags.mk").read_text()
    return dict(ln.split("=", 1) for ln in text.splitlines() if "=" in ln)


def test_aarch64_cross_build_matches_host(arm64_sysroot, generated, host_build, tmp_path):
    flags = sysroot_flags(arm64_sysroot)
    d = tmp_path / NAME
    shutil.copytree(generated, d)
    make(d, "-j2", f"CC={CROSS_CC}", f"AR={CROSS_AR}", f"IPOPT_CFLAGS={flags['IPOPT_CFLAGS']}",
         f"IPOPT_LIBS={flags['IPOPT_LIBS']}")
    for f in (f"{NAME}_demo", f"lib{NAME}.so"):
        hdr = subprocess.run(["readelf", "-h", f], cwd=d, capture_output=True, text=True,
                             check=True).stdout
        assert "AArch64" in hdr, (f, hdr)
    assert "lib%s.so.0" % NAME in subprocess.run(["readelf", "-d", f"lib{NAME}.so"], cwd=d,
                                                 capture_output=True, text=True).stdout

    demo = [f"./{NAME}_demo", "--max-time", NO_DEADLINE, X0, "5"]
    host = csv_rows(subprocess.run(demo, cwd=host_build, capture_output=True, text=True,
                                   check=True, timeout=300).stdout)
    r = subprocess.run([QEMU, "-L", str(arm64_sysroot), *demo], cwd=d, capture_output=True,
                       text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    cross = csv_rows(r.stdout)
    assert len(host) == len(cross) == 5
    cols = ["x", "y", "theta", "v", "omega"]
    a = np.array([[float(row[c]) for c in cols] for row in host])
    b = np.array([[float(row[c]) for c in cols] for row in cross])
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    assert [row["status"] for row in cross] == [row["status"] for row in host]
    assert np.max(np.abs(a[:, 3:])) > 1e-3     # the unicycle actually moves


def test_aarch64_pkg_config_route_keeps_host_dirs_out(arm64_sysroot, outdir):
    """PKG_CONFIG=<sysroot>/pkg-config instead of IPOPT_*: every -L of the link is inside
    the sysroot (ipopt.pc's toolchain directories are dropped)."""
    rpath = sysroot_flags(arm64_sysroot)["IPOPT_LIBS"].split()[1]   # -Wl,-rpath-link,...
    dry = make(outdir, "-n", f"CC={CROSS_CC}", f"AR={CROSS_AR}",
               f"PKG_CONFIG={arm64_sysroot / 'pkg-config'}", f"LDFLAGS={rpath}").stdout
    links = [ln for ln in dry.splitlines() if ln.startswith(CROSS_CC) and " -c " not in ln]
    assert len(links) == 2, dry
    for ln in links:
        dirs = re.findall(r"-L(\S+)", ln)
        assert dirs and all(p.startswith(str(arm64_sysroot) + "/") for p in dirs), ln
        assert "/gcc/" not in ln and "/../" not in ln, ln


def test_aarch64_riccati_cross_build_matches_host(tmp_path):
    """The riccati backend needs no sysroot: `make CC=aarch64-linux-gnu-gcc AR=...` alone,
    run under qemu-aarch64 -L /usr/aarch64-linux-gnu; its first 10 steps match the host
    build's to 1e-9."""
    missing = [t for t in (CROSS_CC, CROSS_AR, QEMU) if shutil.which(t) is None]
    if missing:
        pytest.skip(f"aarch64 cross build needs {', '.join(missing)} "
                    "(apt-get install gcc-aarch64-linux-gnu qemu-user)")
    host, cross = tmp_path / "host", tmp_path / "cross"
    generate_outdir(with_backend("kinematic_car", "riccati", tmp_path), host)
    shutil.copytree(host, cross)
    make(host, "-j2")
    make(cross, "-j2", f"CC={CROSS_CC}", f"AR={CROSS_AR}", "PKG_CONFIG=/nonexistent")
    assert "AArch64" in subprocess.run(["readelf", "-h", "kinematic_car_demo"], cwd=cross,
                                       capture_output=True, text=True, check=True).stdout
    demo = ["./kinematic_car_demo", "--max-time", NO_DEADLINE, "0,0.2,0,0", "10"]
    a_rows = csv_rows(subprocess.run(demo, cwd=host, capture_output=True, text=True,
                                     check=True, timeout=300).stdout)
    r = subprocess.run([QEMU, "-L", "/usr/aarch64-linux-gnu", *demo], cwd=cross,
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr
    b_rows = csv_rows(r.stdout)
    cols = ["x", "y", "theta", "phi", "v", "omega"]
    a = np.array([[float(row[c]) for c in cols] for row in a_rows])
    b = np.array([[float(row[c]) for c in cols] for row in b_rows])
    assert a.shape == b.shape == (10, 6)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)
    assert [row["status"] for row in b_rows] == [row["status"] for row in a_rows]
    assert np.max(np.abs(a[:, 4:])) > 1e-3
