"""Generated code: warning-free build, H-independent size, determinism, C == cffi."""
from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.run.controller import Controller

from test_closed_loop import MAX_TIME, build, design_cost, make_spec

ROOT = Path(__file__).resolve().parent.parent


def _c_size(outdir: Path) -> int:
    return sum(p.stat().st_size for p in outdir.iterdir() if p.suffix in (".c", ".h"))


@pytest.mark.parametrize("backend", ["riccati", "ipopt"])
def test_build_warning_free_and_prefixed(tmp_path, backend):
    """The generated Makefile's own flags plus -Werror: any warning fails the build."""
    spec = make_spec("kinematic_car", backend=backend)
    log = build(spec, design_cost(spec), tmp_path, "CFLAGS=-O2 -Wall -Wextra -Werror -std=c99")
    assert "warning:" not in log.lower(), log   # gcc/make diagnostics (not paths)
    for f in ("libkinematic_car.a", "libkinematic_car.so", "kinematic_car_demo"):
        assert (tmp_path / f).exists()
    nm = subprocess.run(["nm", "-g", "--defined-only", "libkinematic_car.a"], cwd=tmp_path,
                        capture_output=True, text=True, check=True).stdout
    syms = [ln.split()[-1] for ln in nm.splitlines() if len(ln.split()) == 3]
    assert syms and all(s.startswith("kinematic_car_") for s in syms), syms


def test_size_independent_of_horizon(tmp_path):
    sizes = []
    for H in (20, 200):
        spec = make_spec("kinematic_car", horizon=H)
        generate(spec, design_cost(spec), tmp_path / f"h{H}")
        sizes.append(_c_size(tmp_path / f"h{H}"))
    assert abs(sizes[1] - sizes[0]) <= 0.1 * sizes[0], sizes


def test_generation_deterministic(tmp_path):
    """Two generations (in fresh interpreters with different hash seeds) are byte-identical."""
    code = ("import sys; sys.path.insert(0, {tests!r}); from test_closed_loop import *; "
            "spec = make_spec('two_trailers'); generate(spec, design_cost(spec), sys.argv[1])")
    code = code.format(tests=str(ROOT / "tests"))
    for i, seed in enumerate(("1", "2")):
        env = dict(os.environ, PYTHONHASHSEED=seed)
        subprocess.run([sys.executable, "-c", code, str(tmp_path / f"g{i}")], check=True,
                       env=env, cwd=ROOT)
    a, b = sorted((tmp_path / "g0").iterdir()), sorted((tmp_path / "g1").iterdir())
    assert [p.name for p in a] == [p.name for p in b]
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes(), pa.name
    text = "".join(p.read_text() for p in a)
    assert str(tmp_path) not in text and str(ROOT) not in text


def test_demo_matches_cffi(tmp_path):
    spec = make_spec("kinematic_car")
    build(spec, design_cost(spec), tmp_path)
    out = subprocess.run(["./kinematic_car_demo", "0,0.2,0,0", "10"], cwd=tmp_path,
                         capture_output=True, text=True, check=True).stdout
    rows = list(csv.DictReader(io.StringIO(out)))
    assert len(rows) == 10
    assert list(rows[0])[:7] == ["t", "x", "y", "theta", "phi", "v", "omega"]
    demo_u = np.array([[float(r["v"]), float(r["omega"])] for r in rows])
    with Controller(tmp_path, max_time=MAX_TIME) as c:
        x, us = np.array([0, 0.2, 0, 0], float), []
        c.prepare(x, 10.0)           # the demo's default first-solve budget (--budget 10)
        for _ in range(10):
            u, st = c.solve(x)
            us.append(u)
            x = c.plant_step(x, u)   # the demo's plant: RK4 with 10x substeps
    np.testing.assert_allclose(np.array(us), demo_u, rtol=0, atol=1e-12)
    assert np.max(np.abs(demo_u)) > 1e-3  # the car actually moves


def test_demo_bad_arguments(tmp_path):
    spec = make_spec("unicycle")
    build(spec, design_cost(spec), tmp_path)
    r = subprocess.run(["./unicycle_demo", "0,0", "5"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.startswith("error:")
