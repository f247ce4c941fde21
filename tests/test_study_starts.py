"""Studies users can steer (issue 21, item 3): `nhmpc-study --starts FILE.csv`, --box entries
that are differences of two states, and results.csv's largest path-constraint violation per
run.  Real generated unicycle with a wall (riccati backend), short loops, no deadline."""
from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from test_path_constraints import _build
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_bad_starts_file',
    'test_bad_box_difference',
    'test_bad_budget',
)

ROOT = Path(__file__).resolve().parent.parent
STUDY = [str(Path(sys.executable).parent / "nhmpc-study")]
WALL = 0.2            # y >= 0.2; the unicycle's setpoint has y = 0.3
UNICYCLE = (ROOT / "examples" / "unicycle.yaml").read_text(encoding="utf-8").replace(
    "name: unicycle", "name: uni_wall") + \
    f"path_constraints: {{wall: {{expr: y, bounds: [{WALL}, .inf]}}}}\n"
TIMEOUT = 300


@pytest.fixture(scope="module")
def uni(tmp_path_factory) -> Path:
    return _build(UNICYCLE, "riccati", tmp_path_factory.mktemp("uni_wall"))


def run(outdir, out, *args) -> subprocess.CompletedProcess:
    return subprocess.run(STUDY + [str(outdir), *map(str, args), "--out", str(out),
                                   "--workers", "1"],
                          capture_output=True, text=True, timeout=TIMEOUT)


def main_in_process(outdir, out, *args) -> int:
    """The CLI's main (the errors come before any Dask worker starts: no subprocess needed)."""
    from nhmpc_codegen.study.studies import main
    return main([str(outdir), *map(str, args), "--out", str(out), "--workers", "1"])


def rows_of(path) -> list:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_starts_file_runs_its_rows_and_reports_the_violation(uni, tmp_path):
    """Columns in any order; each row is one sample; the violation column is the true fine
    path's largest y below the wall: 0.1 for a start 0.1 below it (status 8: u = 0, the
    unicycle stays), and for the others the same number as an in-process loop's fine path."""
    starts = tmp_path / "starts.csv"
    starts.write_text("theta,x,y\n0.785,0.3,0.5\n1.5,0.6,0.25\n0.2,0.4,0.1\n")
    out = tmp_path / "study"
    r = run(uni, out, "--starts", starts, "--duration", 3)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = rows_of(out / "results.csv")
    assert [(float(x["start_x"]), float(x["start_y"]), float(x["start_theta"])) for x in rows] == \
        [(0.3, 0.5, 0.785), (0.6, 0.25, 1.5), (0.4, 0.1, 0.2)]
    header = list(rows[0])
    assert header[-3:] == ["max_path_violation", "median_solve_ms", "max_solve_ms"]
    viol = [float(x["max_path_violation"]) for x in rows]
    assert viol[2] == pytest.approx(WALL - 0.1, abs=1e-12)
    for k, x0 in enumerate([(0.3, 0.5, 0.785), (0.6, 0.25, 1.5)]):
        with Controller(uni, max_time=1e9) as c:
            res = simulate(c, x0, 3.0)
        assert viol[k] == max(0.0, float(WALL - np.min(res["x_fine"][:, 1])))
        assert viol[k] < 1e-3 * 0.2 + 1e-9     # the runtime's slack: the wall holds
    summary = (out / "summary.md").read_text()
    assert f"starts: {starts}" in summary
    assert "path constraints (wall): 1 of 3 runs went past a bound (largest violation 0.1" \
        in summary


def test_box_difference_draws_the_second_state(uni, tmp_path):
    """theta-x=-0.2:0.1 (the rule: x = theta - U(-0.2, 0.1), theta boxed by its own entry or at
    the setpoint's); without the difference's own entry theta keeps pi/4."""
    out = tmp_path / "diff"
    r = run(uni, out, "--box", "theta=0:1.5,theta-x=-0.2:0.1", "--samples", 6, "--duration", 0.5,
            "--seed", 5)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = rows_of(out / "results.csv")
    th = np.array([float(x["start_theta"]) for x in rows])
    d = th - np.array([float(x["start_x"]) for x in rows])
    draws = np.random.default_rng(5).uniform([0, -0.2], [1.5, 0.1], size=(6, 2))
    assert np.array_equal(th, draws[:, 0]) and np.allclose(d, draws[:, 1], atol=1e-15)
    assert all(float(x["start_y"]) == 0.3 for x in rows)
    assert "start theta-x" in (out / "summary.md").read_text()
    out = tmp_path / "diff2"
    r = run(uni, out, "--box", "theta-x=-0.2:0.1", "--samples", 3, "--duration", 0.25)
    assert r.returncode == 0, r.stdout + r.stderr
    rows = rows_of(out / "results.csv")
    assert all(float(x["start_theta"]) == math.pi / 4 for x in rows)
    assert all(-0.2 <= math.pi / 4 - float(x["start_x"]) < 0.1 for x in rows)


@pytest.mark.parametrize("content,args,message", [
    ("x,y\n0,0\n", (), "error: --starts {f}: no column for state theta (the header names every "
                      "state)\n"),
    ("x,y,theta,phi\n0,0,0,0\n", (), "error: --starts {f}: column 'phi' is not a state (states: "
                                    "x, y, theta)\n"),
    ("x,y,theta\n0,0.3,abc\n", (), "error: --starts {f}: line 2, column theta: not a number: "
                                  "'abc'\n"),
    ("x,y,theta\n0,0.3\n", (), "error: --starts {f}: line 2: 2 cells, the header has 3\n"),
    ("x,y,theta\n0,nan,0\n", (), "error: --starts {f}: line 2, column y: not finite: 'nan'\n"),
    ("", (), "error: --starts {f}: empty file (expected a header of state names, then one start "
             "per row)\n"),
    ("x,y,theta\n", (), "error: --starts {f}: no starts (only the header)\n"),
    ("x,y,theta\n0,0.3,0\n", ("--samples", 2), "error: --samples: not with --starts (every row "
                                              "of the file is a sample)\n"),
    ("x,y,theta\n0,0.3,0\n", ("--box", "x=0:1"), "error: give either --box (with --samples) or "
                                                "--starts FILE.csv\n"),
])
def test_bad_starts_file(uni, tmp_path, capsys, content, args, message):
    f = tmp_path / "s.csv"
    f.write_text(content)
    out = tmp_path / "never"
    assert main_in_process(uni, out, "--starts", f, "--duration", 1, *args) == 2
    assert capsys.readouterr() == (("", message.format(f=f)))
    assert not out.exists()


@pytest.mark.parametrize("box,message", [
    ("x=0:1,theta-x=0:1", "error: --box[1]: theta-x: 'x' is boxed itself; box either 'x' or the "
                          "difference theta-x, not both\n"),
    ("theta-x=0:1,x=0:1", "error: --box[1]: x: 'x' is already given by theta-x; box either 'x' "
                          "or the difference, not both\n"),
    ("theta-x=0:1,y-x=0:1", "error: --box[1]: y-x: 'x' is already given by theta-x\n"),
    ("theta-x=0:1,y-theta=0:1", "error: --box[0]: theta-x: 'theta' is given by y-theta "
                                "(--box[1]); list that entry first\n"),
    ("theta-q=0:1", "error: --box[0]: 'q' is not a state (states: x, y, theta)\n"),
    ("", "error: give either --box (with --samples) or --starts FILE.csv\n"),
])
def test_bad_box_difference(uni, tmp_path, capsys, box, message):
    out = tmp_path / "never"
    args = ("--box", box, "--samples", 2) if box else ("--samples", 2)
    assert main_in_process(uni, out, *args, "--duration", 1) == 2
    assert capsys.readouterr() == ("", message)
    assert not out.exists()


def test_budget_starts_each_loop_as_nhmpc_sim_does(uni, tmp_path):
    """With --max-time the study's loops start as nhmpc-sim's and the demo's do: <name>_prepare
    (a cold first solve within --budget, default 10 s) before the first period; --budget 0 and
    a study without a deadline start cold in the first period, as before.  The rows equal
    in-process loops made both ways, bit for bit (a 10 s deadline cuts no solve here)."""
    x0 = (0.6, 0.25, 1.5)
    starts = tmp_path / "starts.csv"
    starts.write_text("x,y,theta\n" + ",".join(map(str, x0)) + "\n")
    finals = {}
    for budget in (0.0, 10.0):
        with Controller(uni, max_time=10.0) as c:
            if budget:
                c.prepare(x0, budget)
            res = simulate(c, x0, 2.0)
            finals[budget] = [float(v) for v in res["x"][-1] - c.setpoint]
    assert finals[0.0] != finals[10.0]    # the first solve's start matters: the test can tell
    for args, expect, line in [((), 10.0, "first solve: 10 s budget before the loop"),
                               (("--budget", 0), 0.0, "first solve: in the first period")]:
        out = tmp_path / f"study{len(args)}"
        r = run(uni, out, "--starts", starts, "--duration", 2, "--max-time", 10, *args)
        assert r.returncode == 0, r.stdout + r.stderr
        row = rows_of(out / "results.csv")[0]
        assert [float(row[f"dev_{s}"]) for s in ("x", "y", "theta")] == finals[expect]
        assert f"- deadline: 10 s per solve; {line}" in (out / "summary.md").read_text()
    out = tmp_path / "nodeadline"
    r = run(uni, out, "--starts", starts, "--duration", 2)
    assert r.returncode == 0, r.stdout + r.stderr
    row = rows_of(out / "results.csv")[0]
    assert [float(row[f"dev_{s}"]) for s in ("x", "y", "theta")] == finals[0.0]
    assert "- deadline:" not in (out / "summary.md").read_text()


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_bad_budget(uni, tmp_path, capsys, value):
    out = tmp_path / "never"
    assert main_in_process(uni, out, "--box", "x=0:1", "--samples", 1, "--duration", 1,
                           "--budget", value) == 2
    assert capsys.readouterr() == ("", "error: --budget must be >= 0\n")
    assert not out.exists()
