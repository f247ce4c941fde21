"""OUTDIR keeps its spec (issue 37, item 4): nhmpc-gen writes the vehicle YAML it was given into
OUTDIR/spec.yaml, byte for byte, so `nhmpc-sim OUTDIR --plant-param NAME=VALUE` (and
nhmpc-study's) builds its plant without --spec; --spec still works and wins; an OUTDIR without
spec.yaml (an older nhmpc-gen's) gets one error line naming --spec, exit code 2.

Real nhmpc-gen, make and nhmpc-sim on a unicycle with one parameter (k scales the turn rate),
1 s closed loops."""
from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from test_cli_messages import one_error_line
from test_tuning import _env

BIN = Path(sys.executable).parent
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

# the unicycle of examples/ with a parameter; comments and layout are part of what is kept
SPEC = """\
# a unicycle whose turn rate is k times omega (k: a gear ratio)
name: geared_unicycle
states: [x, y, theta]
inputs: [v, omega]
parameters: {k: 1.0}
vector_fields:
  v:     [cos(theta), sin(theta), 0]
  omega: [0, 0, k]       # the parameter nhmpc-sim --plant-param changes
setpoint: [0, 0, 0]
input_bounds: {v: [-1, 1], omega: [-1, 1]}
cost: {type: tailored, state_weights: [1, 1, 1], input_weights: [1.0e-2, 1.0e-2]}
mpc: {sampling_time: 0.25, horizon: 20, substeps: 4}
solver: {max_iter: 200, tol: 1.0e-8, max_time: 10}
"""
X0 = "0.1,0.1,0.3"


@pytest.fixture(scope="module")
def outdir(tmp_path_factory):
    """nhmpc-gen's OUTDIR of the geared unicycle, built."""
    tmp = tmp_path_factory.mktemp("outdir_spec")
    (tmp / "geared.yaml").write_text(SPEC, encoding="utf-8")
    out = tmp / "out"
    env = _env(tmp / "cache")
    r = subprocess.run([str(BIN / "nhmpc-gen"), str(tmp / "geared.yaml"), "-o", str(out)],
                       capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def sim(out, *args, csv_path=None):
    cmd = [str(BIN / "nhmpc-sim"), str(out), "--x0", X0, "--duration", "1", "--budget", "0",
           *map(str, args)]
    if csv_path is not None:
        cmd += ["--csv", str(csv_path)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def rows(path: Path) -> list:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def test_outdir_keeps_the_spec_as_given(outdir):
    assert (outdir / "spec.yaml").read_bytes() == SPEC.encode()
    assert {"design.json", "report.md", "controller.json"} <= {p.name for p in outdir.iterdir()}


def test_plant_param_without_spec_uses_outdirs_spec(outdir, tmp_path):
    """k = 1.5 without --spec: the plant turns 1.5x as fast as the controller's model (theta
    after the first interval is 1.5x the model's turn), k = 1 is the controller's own plant
    (the same rows as no --plant-param at all)."""
    plain, same, geared = tmp_path / "plain.csv", tmp_path / "same.csv", tmp_path / "geared.csv"
    for args, path in [((), plain), (("--plant-param", "k=1"), same),
                       (("--plant-param", "k=1.5"), geared)]:
        p = sim(outdir, *args, csv_path=path)
        assert p.returncode == 0, p.stderr
    assert "parameters k = 1.5" in p.stdout, p.stdout
    a, b, c = rows(plain), rows(same), rows(geared)
    assert len(a) == len(c) == 5
    for ra, rb in zip(a, b):
        assert all(abs(ra[key] - rb[key]) <= 1e-12 for key in ra if key != "solve_ms"), (ra, rb)
    # the first input is the same (same x0); the plant's turn over [0, dt) is 1.5x the model's
    assert c[0]["omega"] == pytest.approx(a[0]["omega"], abs=1e-12) and abs(a[0]["omega"]) > 1e-3
    turn_model, turn_plant = a[1]["theta"] - a[0]["theta"], c[1]["theta"] - c[0]["theta"]
    assert turn_plant == pytest.approx(1.5 * turn_model, rel=1e-9)


def test_spec_flag_still_works_and_wins(outdir, tmp_path):
    spec = tmp_path / "geared.yaml"
    spec.write_text(SPEC, encoding="utf-8")
    p = sim(outdir, "--spec", spec, "--plant-param", "k=1.5")
    assert p.returncode == 0 and "parameters k = 1.5" in p.stdout, p.stderr
    # --spec is read instead of OUTDIR/spec.yaml: another vehicle's spec is refused by name
    line = one_error_line(sim(outdir, "--spec", EXAMPLES / "unicycle.yaml", "--plant-param", "k=2"))
    assert line.startswith(f"error: --spec: {EXAMPLES / 'unicycle.yaml'} is not the spec"), line


def test_study_plant_param_without_spec(outdir, tmp_path):
    p = subprocess.run([str(BIN / "nhmpc-study"), str(outdir), "--box", "y=0.1:0.2", "--samples",
                        "1", "--duration", "0.5", "--workers", "1", "--out", str(tmp_path / "s"),
                        "--plant-param", "k=1.5"], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "parameters k = 1.5" in (tmp_path / "s" / "summary.md").read_text()


def test_an_outdir_without_spec_yaml_names_the_flag(outdir, tmp_path):
    """An OUTDIR from an nhmpc-gen that kept no spec: one line naming --spec, exit code 2."""
    old = tmp_path / "old"
    shutil.copytree(outdir, old, symlinks=True)
    (old / "spec.yaml").unlink()
    p = sim(old, "--plant-param", "k=1.5")
    assert p.returncode == 2
    assert one_error_line(p) == (f"error: --plant-param needs --spec SPEC.yaml, the spec {old} was "
                                 f"generated from ({old} has no spec.yaml: an older nhmpc-gen "
                                 "generated it)")
    p = sim(old, "--plant-param", "k=1.5", "--spec", outdir / "spec.yaml")
    assert p.returncode == 0 and "parameters k = 1.5" in p.stdout, p.stderr
    # an edited OUTDIR/spec.yaml of another vehicle is named as the file it is, not as --spec
    (old / "spec.yaml").write_text((EXAMPLES / "unicycle.yaml").read_text())
    line = one_error_line(sim(old, "--plant-param", "k=1.5"))
    assert line.startswith(f"error: {old / 'spec.yaml'} is not the spec {old} was generated"), line


def test_a_failed_generate_leaves_the_outdir_and_its_spec_as_they_were(outdir, tmp_path):
    """All or nothing: a spec error writes nothing, the old spec.yaml stays."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(SPEC.replace("parameters: {k: 1.0}", "parameters: {k: one}"), encoding="utf-8")
    target = tmp_path / "target"
    shutil.copytree(outdir, target, symlinks=True)
    p = subprocess.run([str(BIN / "nhmpc-gen"), str(bad), "-o", str(target)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert one_error_line(p).startswith("error: parameters.k")
    assert (target / "spec.yaml").read_bytes() == SPEC.encode()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["bad.yaml", "target"]   # no leftovers
