"""The first command needs root only for what it uses (issue 25): `make demo` (the default
riccati backend) needs a C compiler, make and python3 with venv, never sudo or apt-get, while
`make test` keeps installing Debian's Ipopt for the suite.

Everything runs in a copy of the repository's tracked files (no .venv, no out/), with Ipopt
hidden from pkg-config the way the issue saw it (PKG_CONFIG_LIBDIR=/nonexistent), and with
`sudo` and `apt-get` on PATH replaced by traps that record any call and fail.
"""
from __future__ import annotations

import csv
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TRAP = "#!/bin/sh\necho \"$(basename \"$0\") $*\" >> \"{log}\"\nexit 1\n"


@pytest.fixture
def clean_copy(tmp_path):
    """The tracked files of the working tree (what a clone has), nothing else."""
    dst = tmp_path / "repo"
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True,
                           check=True).stdout.decode().split("\0")
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)
    assert not (dst / ".venv").exists()
    return dst


@pytest.fixture
def env(tmp_path):
    """Ipopt hidden from pkg-config; sudo and apt-get are traps writing to trap.log."""
    shim = tmp_path / "shim"
    shim.mkdir()
    log = tmp_path / "trap.log"
    for tool in ("sudo", "apt-get"):
        (shim / tool).write_text(TRAP.format(log=log))
        (shim / tool).chmod(0o755)
    e = {k: v for k, v in os.environ.items()
         if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "VIRTUAL_ENV", "PYTHONPATH")}
    e["PATH"] = f"{shim}{os.pathsep}{e['PATH']}"
    e["PKG_CONFIG_LIBDIR"] = "/nonexistent"
    e["TRAP_LOG"] = str(log)
    return e


def _trapped(env) -> str:
    log = Path(env["TRAP_LOG"])
    return log.read_text() if log.exists() else ""


def _make(args, cwd, env, **kw):
    return subprocess.run(["make", *args], cwd=cwd, env=env, capture_output=True, text=True, **kw)


def test_ipopt_is_hidden(env):
    """The premise of the other tests: pkg-config finds Ipopt normally, not with the env."""
    if shutil.which("pkg-config") is None:
        pytest.skip("pkg-config is not installed: Ipopt cannot be found anyway")
    assert subprocess.run(["pkg-config", "--exists", "ipopt"]).returncode == 0
    assert subprocess.run(["pkg-config", "--exists", "ipopt"], env=env).returncode != 0


@pytest.mark.parametrize("user", ["as_is", "non_root"])
def test_make_n_demo_shows_no_apt_get_and_no_sudo(clean_copy, env, user):
    """non_root: SUDO=sudo, what the Makefile sets for a user who is not root (the suite
    may run as root, where SUDO is empty)."""
    r = _make(["-n", "demo"] + (["SUDO=sudo"] if user == "non_root" else []), clean_copy, env)
    out = r.stdout + r.stderr
    assert "python3 -m venv .venv" in out, out          # the set-up recipe is shown
    assert "tools/demo-prereqs.sh" in out, out
    assert "pip install -q -e '.[test]'" in out, out
    assert "apt-get" not in out and "sudo" not in out, out
    assert _trapped(env) == ""


@pytest.mark.parametrize("target", ["test", "check"])
def test_make_n_test_still_installs_ipopt(clean_copy, env, target):
    """`make test`'s and `make check`'s set-up is unchanged: Ipopt, pkg-config, build-essential
    (and ccache) via apt-get, with sudo when not root; and it comes before the venv.  The fast
    tier leaves the acceptance and serial tests out; make check runs the serial ones alone."""
    r = _make(["-n", target], clean_copy, env)
    out = r.stdout
    if target == "test":
        assert '-m "not acceptance and not serial" tests' in out, out
    else:
        assert '-m "not serial" tests' in out and "-m serial tests" in out, out
    assert "apt-get install -y -qq coinor-libipopt-dev pkg-config build-essential" in out, out
    assert "pkg-config --exists ipopt" in out
    if os.getuid() != 0:
        assert "sudo apt-get" in out, out
    as_user = _make(["-n", target, "SUDO=sudo"], clean_copy, env).stdout
    assert "sudo apt-get install -y -qq coinor-libipopt-dev" in as_user, as_user
    assert out.index("coinor-libipopt-dev") < out.index("python3 -m venv .venv")
    assert out.index("python3 -m venv .venv") < out.index("pytest")
    assert _trapped(env) == ""


@pytest.mark.parametrize("var, value, words", [
    ("CC", "/nonexistent/cc", "error: no C compiler (/nonexistent/cc)"),
    ("PYTHON3", "/nonexistent/python3", "error: no python3 (/nonexistent/python3)"),
    ("PYTHON3", "/bin/false", "error: /bin/false lacks venv/ensurepip"),
])
def test_missing_tool_is_named_in_one_line(clean_copy, env, tmp_path, var, value, words):
    r = _make(["demo", f"{var}={value}"], clean_copy, env, timeout=120)
    assert r.returncode != 0
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error: ")]
    assert len(errors) == 1 and errors[0].startswith(words), r.stderr
    assert "install" in errors[0]
    assert _trapped(env) == ""
    assert not (clean_copy / ".venv").exists() and not (clean_copy / "out").exists()


def test_make_demo_parks_without_ipopt(clean_copy, env, tmp_path):
    """`make demo` with Ipopt hidden builds the riccati controller and parks the car as today.
    The venv is the suite's own (a fresh one takes about 2.5 minutes on this machine) with a
    stamp of the copy's, so the check of the tools and the whole demo recipe run as a user's."""
    stamp = tmp_path / "stamp"
    stamp.touch()
    r = _make(["demo", f"VENV={sys.prefix}", f"STAMP={stamp}"], clean_copy, env, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert _trapped(env) == ""
    assert "final deviation from the setpoint:" in r.stdout
    assert "non-ok solves: 0" in r.stdout, r.stdout
    rows = list(csv.DictReader(open(clean_copy / "out" / "kinematic_car.csv")))
    assert float(rows[0]["y"]) == 0.2 and float(rows[-1]["t"]) == 15.0
    final = {s: abs(float(rows[-1][s])) for s in ("x", "y", "theta", "phi")}
    assert max(final.values()) < 1e-3, final           # parked: as `make demo` prints today
    assert (clean_copy / "out" / "kinematic_car.png").stat().st_size > 0
    so = clean_copy / "out" / "kinematic_car" / "libkinematic_car.so"
    ldd = subprocess.run(["ldd", str(so)], capture_output=True, text=True).stdout
    assert "ipopt" not in ldd, ldd
    assert stat.S_ISREG(so.stat().st_mode)
