"""The package as a user installs it: sdist and wheel from a clean clone, installed into a
fresh venv, used from a directory outside the repository (generate, make, closed loop).

Only committed files are in a clone, which is the point: the sdist/wheel must not depend on
anything that happens to lie around in the working tree.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tarfile
import textwrap
import zipfile
from pathlib import Path

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = ()

ROOT = Path(__file__).resolve().parent.parent
DATA = ("templates/vehicle.h.j2", "templates/vehicle.c.j2", "templates/demo.c.j2",
        "templates/Makefile.j2", "c_runtime/nhmpc_runtime.c", "c_runtime/nhmpc_runtime.h")


def _run(cmd, **kw):
    env = {k: v for k, v in os.environ.items()
           if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "PYTHONPATH", "VIRTUAL_ENV")}
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, **kw)
    assert r.returncode == 0, f"{cmd}\n{r.stdout}\n{r.stderr}"
    return r.stdout


def test_wheel_and_sdist_from_clean_clone(tmp_path):
    clone, dist = tmp_path / "clone", tmp_path / "dist"
    _run(["git", "clone", "-q", "--no-hardlinks", ROOT, clone])
    # the wheel as the issue built it, and a wheel built from the sdist: both carry the data
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", dist, clone])
    wheel, = dist.glob("*.whl")
    _run([sys.executable, "-m", "build", "-q", "--sdist", "--outdir", tmp_path / "sdist", clone])
    sdist, = (tmp_path / "sdist").glob("*.tar.gz")
    with tarfile.open(sdist) as tar:
        snames = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    for f in DATA + ("examples/unicycle.yaml", "pyproject.toml", "MANIFEST.in"):
        assert f in snames, f
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", tmp_path / "from_sdist",
          sdist])
    for whl in (wheel, *(tmp_path / "from_sdist").glob("*.whl")):
        names = set(zipfile.ZipFile(whl).namelist())
        for f in DATA:
            assert f"nhmpc_codegen/_data/{f}" in names, (whl.name, f)
        assert "nhmpc_codegen/vehicle.schema.json" in names

    # a fresh venv that sees neither the repository nor the development venv; the
    # dependencies come from pip's configured index / local cache
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", venv])
    py = venv / "bin" / "python"
    _run([py, "-m", "pip", "install", "-q", wheel])

    work = tmp_path / "elsewhere"
    work.mkdir()
    _run([venv / "bin" / "nhmpc-gen", clone / "examples" / "unicycle.yaml", "-o", "out"], cwd=work)
    assert _run([venv / "bin" / "nhmpc-gen", "--schema"], cwd=work) == \
        (ROOT / "nhmpc_codegen" / "vehicle.schema.json").read_text()
    _run(["make", "-s", "-C", "out"], cwd=work)
    loop = textwrap.dedent("""
        import sys
        import numpy as np
        import nhmpc_codegen
        from nhmpc_codegen import Controller
        assert nhmpc_codegen.__file__.startswith(sys.prefix), nhmpc_codegen.__file__
        with Controller("out", max_time=10.0) as c:
            x = np.zeros(c.nx)
            d0 = np.linalg.norm(x - c.setpoint)
            for _ in range(5):
                u, st = c.solve(x)
                assert st.status in (0, 1), st
                x = c.plant_step(x, u)
            print(d0, np.linalg.norm(x - c.setpoint))
    """)
    d0, d5 = map(float, _run([py, "-c", loop], cwd=work).split())
    assert d5 < d0 - 0.05, (d0, d5)
