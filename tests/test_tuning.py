"""Weights that converge by default (study/tuning.py): specs that omit cost.state_weights /
input_weights get them from nhmpc-gen's tuner, and the closed loops converge.

Real everything: the nhmpc-gen CLI tunes on a Dask LocalCluster with the compiled riccati
controller, the controller is built with make and run through cffi.  The vehicles: five that
nobody tuned by hand (tests/fixtures/untuned/) and the four seed scenarios with their
weights removed.  Thresholds: the issue's 1e-3 m / 1e-2 rad within 40 s, and for the seeds
also the paper's (tests/test_closed_loop.py) at the paper's durations.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_explicit_weights_win_and_budget_zero_keeps_the_prior',
    'test_budget_projects_each_step_from_the_measured_seconds_per_step',
    'test_a_tiny_budget_stops_after_the_first_trial_says_so_and_is_cached',
)

ROOT = Path(__file__).resolve().parent.parent
UNTUNED = ROOT / "tests" / "fixtures" / "untuned"
BIN = Path(sys.executable).parent
DEG = math.pi / 180
M, RAD = 1e-3, 1e-2          # the convergence thresholds (m, rad) within 40 s

# name -> (spec file, x0, which states are angles)
CASES = {
    "offaxle_trailer": (UNTUNED / "offaxle_trailer.yaml", [0, 0.3, 0, 0], (2, 3)),
    "rear_axle_car": (UNTUNED / "rear_axle_car.yaml", [0, 0.2, 0, 0], (2, 3)),
    "heading_first_drive": (UNTUNED / "heading_first_drive.yaml", [0, 0, 0.3], (0,)),
    "car_general_setpoint": (UNTUNED / "car_general_setpoint.yaml", [0, 0, 0, 0], (2, 3)),
    "chained5": (UNTUNED / "chained5.yaml", [0.1, 0, 0, 0, 0.05], ()),
    "kinematic_car": (ROOT / "examples" / "kinematic_car.yaml", [0, 0.2, 0, 0], (2, 3)),
    "one_trailer": (ROOT / "examples" / "one_trailer.yaml", [0, 0.3, 0, 0], (2, 3)),
    "two_trailers": (ROOT / "examples" / "two_trailers.yaml", [-0.4, 0.2, 0, 0, 0], (2, 3, 4)),
    "unicycle": (ROOT / "examples" / "unicycle.yaml", [0, 0, 0], (2,)),
}


def _env(cache: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env["NHMPC_CACHE_DIR"] = str(cache)
    return env


def without_weights(src: Path, dst: Path) -> Path:
    """A copy of the spec with cost.state_weights / input_weights removed."""
    doc = yaml.safe_load(src.read_text(encoding="utf-8"))
    cost = doc.get("cost") or {}
    cost.pop("state_weights", None)
    cost.pop("input_weights", None)
    if cost:
        doc["cost"] = cost
    else:
        doc.pop("cost", None)
    dst.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return dst


def gen(spec: Path, out: Path, cache: Path, *extra) -> subprocess.CompletedProcess:
    r = subprocess.run([str(BIN / "nhmpc-gen"), str(spec), "-o", str(out), *extra],
                       capture_output=True, text=True, env=_env(cache), timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """name -> (OUTDIR built with the tuned weights, nhmpc-gen's stdout, the spec file without
    weights, the tuner's cache directory)."""
    cache = tmp_path_factory.mktemp("tune_cache")
    done = {}

    def get(name):
        if name not in done:
            src, _, _ = CASES[name]
            tmp = tmp_path_factory.mktemp(name)
            spec = without_weights(src, tmp / f"{name}.yaml")
            out = tmp / "out"
            # a generous budget: the result must not depend on the machine's load
            r = gen(spec, out, cache, "--tune-budget", "900")
            b = subprocess.run(["make", "-s", "-j2", "-C", str(out)], capture_output=True,
                               text=True, env=_env(cache))
            assert b.returncode == 0, b.stdout + b.stderr
            done[name] = (out, r.stdout, spec, cache)
        return done[name]
    return get


def closed_loop(outdir: Path, x0, duration: float) -> dict:
    with Controller(outdir, max_time=10.0) as c:
        c.prepare(x0, 10.0)
        res = simulate(c, x0, duration)
        res["setpoint"] = np.asarray(c.setpoint)
    return res


@pytest.mark.parametrize("name", list(CASES))
def test_omitted_weights_are_tuned_and_converge(tuned, name):
    out, stdout, _, _ = tuned(name)
    design = json.loads((out / "design.json").read_text(encoding="utf-8"))
    w = design["cost_weights"]
    assert w["source"] == "tuned"
    t = design["tuning"]
    summary = {k: t[k] for k in ("state_weights", "input_weights", "worst_contraction",
                                 "validation", "evaluations")}
    assert t["validated"] and not t["cut"] and t["budget"] is None, summary
    assert len(t["validation"]) == 2 * len(design["states"])
    assert len(t["samples"]) == len(t["contraction"]) >= 2 * len(design["states"])
    assert t["worst_contraction"] < 1.0, summary     # every sphere direction contracts
    assert max(t["contraction"]) == t["worst_contraction"]
    assert w["state_weights"] == t["state_weights"] and w["input_weights"] == t["input_weights"]
    assert "tuning" in stdout and "worst contraction" in stdout
    # the generated defaults are the tuned weights
    with Controller(out) as c:
        q, r = c.weights
    np.testing.assert_array_equal(q, t["state_weights"])
    np.testing.assert_array_equal(r, t["input_weights"])
    # report.md lists every validation start with its final deviation (issue 24, item 2)
    rows = [ln for ln in (out / "report.md").read_text(encoding="utf-8").splitlines()
            if ln.startswith("| ") and ln.endswith(" |") and "=" in ln]
    assert len(rows) == len(t["validation"])
    for row, v in zip(rows, t["validation"]):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == f"{v['final_deviation']:.1e}" and cells[3] == "yes"
        assert [float(c) for c in cells[2].split(",")] == pytest.approx(v["deviation"], rel=0.06)
        assert max(v["deviation"]) == v["final_deviation"]
    _, x0, angles = CASES[name]
    res = closed_loop(out, x0, 40.0)
    dev = np.abs(res["x"][-1] - res["setpoint"])
    for i, e in enumerate(dev):
        assert e <= (RAD if i in angles else M), (name, i, dev)


def test_rebuild_uses_the_cache_and_tuning_is_deterministic(tuned, tmp_path):
    """Same spec again: no re-tune (cache by spec hash), identical design.json; an empty cache
    re-tunes to the same bits (seeded search, no wall-clock deadline)."""
    out, _, spec, cache = tuned("heading_first_drive")
    first = (out / "design.json").read_text(encoding="utf-8")
    again = gen(spec, tmp_path / "again", cache, "--tune-budget", "900")
    assert "from the cache" in again.stdout
    assert (tmp_path / "again" / "design.json").read_text(encoding="utf-8") == first
    fresh = gen(spec, tmp_path / "fresh", tmp_path / "empty_cache", "--tune-budget", "900")
    assert "from the cache" not in fresh.stdout
    assert (tmp_path / "fresh" / "design.json").read_text(encoding="utf-8") == first


def test_explicit_weights_win_and_budget_zero_keeps_the_prior(tmp_path):
    """Explicit weights: nothing is tuned.  --tune-budget 0: the prior, recorded as such."""
    src, _, _ = CASES["heading_first_drive"]
    r = gen(ROOT / "examples" / "unicycle.yaml", tmp_path / "uni", tmp_path / "c", "--derive-only")
    d = json.loads((tmp_path / "uni" / "design.json").read_text(encoding="utf-8"))
    assert d["cost_weights"] == {"state_weights": [1.0, 1.0, 1.0], "input_weights": [0.01, 0.01],
                                 "source": "spec"}
    assert "tuning" not in d and "tuning" not in r.stdout
    r = gen(src, tmp_path / "hf", tmp_path / "c", "--tune-budget", "0")
    d = json.loads((tmp_path / "hf" / "design.json").read_text(encoding="utf-8"))
    assert d["cost_weights"]["source"] == "prior" and "tuning" not in d
    assert d["cost_weights"]["state_weights"] == [1e-6, 1.0, 1.0]
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())
    bad = subprocess.run([str(BIN / "nhmpc-gen"), str(src), "-o", str(tmp_path / "x"),
                          "--tune-budget", "-1"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.startswith("error: --tune-budget")
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "x").exists()


# the paper's end states (tests/test_closed_loop.py): (x0, duration, {state index: bound})
SEED_THRESHOLDS = {
    "kinematic_car": ([0, 0.2, 0, 0], 15.0, {1: 1e-6, 2: 0.01 * DEG}),
    "one_trailer": ([0, 0.3, 0, 0], 20.0, {0: 0.2e-3, 1: 0.5e-3, 2: 2 * DEG, 3: 0.5 * DEG}),
    "two_trailers": ([-0.4, 0.2, 0, 0, 0], 15.0, {1: 0.2e-3, 3: 0.03 * DEG, 4: 0.002 * DEG}),
    "unicycle": ([0, 0, 0], 15.0, {0: 1e-3 / math.sqrt(2), 1: 1e-3 / math.sqrt(2), 2: 0.1 * DEG}),
}


@pytest.mark.parametrize("name", list(SEED_THRESHOLDS))
def test_tuned_seeds_meet_the_papers_end_states(tuned, name):
    """With their weights removed, the seed scenarios still reach the paper's end states in
    the paper's time (the ipopt backend of the examples; the tuner's trials ran on riccati)."""
    out = tuned(name)[0]
    x0, duration, bounds = SEED_THRESHOLDS[name]
    res = closed_loop(out, x0, duration)
    dev = np.abs(res["x"][-1] - res["setpoint"])
    for i, b in bounds.items():
        assert dev[i] <= b, (name, i, dev)


# ------------------------------------------------- issue 24, item 2: a tuner that keeps its word
def test_budget_projects_each_step_from_the_measured_seconds_per_step():
    """The budget logic on a clock the test sets: a step is allowed when its projection (the
    seconds per closed-loop step measured so far times its steps, plus a reserve) ends within
    the budget; a validation step is projected at VALIDATION_STEP_FACTOR trial steps until one
    is measured; the first cut is the one reported."""
    from nhmpc_codegen.study.tuning import VALIDATION_STEP_FACTOR, Budget
    now = [100.0]
    b = Budget(10.0, clock=lambda: now[0])
    started = b.now()
    now[0] = 102.0
    b.record("trial", 100, started)                          # 2 s for 100 steps
    assert b.projected("trial", 200) == pytest.approx(4.0)
    assert b.projected("validation", 100) == pytest.approx(2.0 * VALIDATION_STEP_FACTOR)
    assert b.allows("trial", 400) and not b.allows("trial", 401)     # 2 + 8 = 10 s
    assert b.allows("trial", 200, reserve=4.0) and not b.allows("trial", 200, reserve=4.1)
    started = b.now()
    now[0] = 103.0
    b.record("validation", 20, started)                      # 0.05 s per validation step
    assert b.projected("validation", 100) == pytest.approx(5.0)
    assert not b.was_cut
    b.cut("after the first trial")
    b.cut("after 2 of 5 generations of the search")
    assert b.was_cut and b.note == "after the first trial"


def _unicycle_without_weights(tmp: Path, keep_state_weights=False, **edits) -> Path:
    doc = yaml.safe_load((ROOT / "examples" / "unicycle.yaml").read_text(encoding="utf-8"))
    if not keep_state_weights:
        doc["cost"].pop("state_weights")
    doc["cost"].pop("input_weights")
    for key, value in edits.items():
        doc[key] = value
    path = tmp / "unicycle_untuned.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def test_a_tiny_budget_stops_after_the_first_trial_says_so_and_is_cached(tmp_path):
    """--tune-budget 0.001: the trial build alone takes longer, so the search stops after its
    first trial (the prior) and validates nothing; stdout, design.json and report.md say so.
    The cut search is cached: the second generate does not tune (its output says "from the
    cache", design.json is the same); --retune searches again."""
    spec, cache = _unicycle_without_weights(tmp_path), tmp_path / "cache"
    r = gen(spec, tmp_path / "a", cache, "--tune-budget", "0.001")
    assert "cut by --tune-budget 0.001 after the first trial" in r.stdout
    assert "not validated" in r.stdout and "omit them" not in r.stdout
    first = (tmp_path / "a" / "design.json").read_text(encoding="utf-8")
    t = json.loads(first)["tuning"]
    assert t["cut"] is True and t["budget"] == 0.001 and t["cut_note"] == "after the first trial"
    assert t["evaluations"] == 1 and t["validation"] == [] and not t["validated"]
    assert t["validations"] == 0
    assert t["state_weights"] == [1e-6, 1.0, 1.0]               # the prior (its first trial)
    report = (tmp_path / "a" / "report.md").read_text(encoding="utf-8")
    assert "**The search was cut by the time budget** (--tune-budget 0.001 s) after the first trial" in report
    assert "**not validated**" in report
    assert len(list(cache.glob("tune-*.json"))) == 1
    again = gen(spec, tmp_path / "b", cache, "--tune-budget", "0.001")
    assert "from the cache" in again.stdout and "cached as cut: --retune searches again" in again.stdout
    assert (tmp_path / "b" / "design.json").read_text(encoding="utf-8") == first
    fresh = gen(spec, tmp_path / "c", cache, "--tune-budget", "0.001", "--retune")
    assert "--retune: a new search" in fresh.stdout and "from the cache" not in fresh.stdout
    assert json.loads((tmp_path / "c" / "design.json").read_text(encoding="utf-8"))["tuning"] == t


def test_starts_that_cannot_park_are_named_with_their_deviation_and_what_to_set(tmp_path):
    """|v| <= 0.002 m/s: in 40 s the unicycle moves at most 0.08 m, so from 0.2 m along x or y
    no weights park (the final deviation is >= 0.12 m).  The tuner does not stop at its first
    candidates: the wider search moves the tuned weight too; then it names each start that
    fails, its final deviation per state, how far over the tolerance, and which spec fields
    to set -- never "omit them and nhmpc-gen tunes them" (they were omitted).  Only r is tuned
    (state_weights given) and the horizon is short: a cheap search."""
    from nhmpc_codegen.study.tuning import VALIDATION_TOL, WIDER_STEPS
    spec = _unicycle_without_weights(
        tmp_path, keep_state_weights=True,
        input_bounds={"v": [-0.002, 0.002], "omega": [-1, 1]},
        mpc={"sampling_time": 0.25, "horizon": 10, "substeps": 4})
    r = gen(spec, tmp_path / "o", tmp_path / "cache", "--tune-budget", "900")
    t = json.loads((tmp_path / "o" / "design.json").read_text(encoding="utf-8"))["tuning"]
    assert not t["cut"] and not t["validated"]
    assert t["wider"] >= len(WIDER_STEPS) and t["validations"] > t["wider"]
    bad = [v for v in t["validation"] if v["final_deviation"] > VALIDATION_TOL]
    d = (0.5, 0.3)
    for axis, name in ((0, "x"), (1, "y")):
        for sgn in (1, -1):
            start = [0.5, 0.3, math.pi / 4]
            start[axis] += sgn * 0.2
            v = next(v for v in bad if v["start"] == pytest.approx(start))
            assert v["deviation"][axis] >= 0.12 - 1e-9          # physics, whatever the weights
            assert f"from {name} = {d[axis] + sgn * 0.2:.4g}: final deviation" in r.stdout
    assert f"{len(bad)} of {len(t['validation'])} validation starts do not park" in r.stdout
    assert "cost.state_weights (now [1, 1, 1], from the spec" in r.stdout
    assert "cost.input_weights (now [" in r.stdout and "], tuned)" in r.stdout
    assert "mpc.horizon (now 10)" in r.stdout and "wider input_bounds" in r.stdout
    assert "omit them" not in r.stdout
    report = (tmp_path / "o" / "report.md").read_text(encoding="utf-8")
    assert report.count("| **no** |") == len(bad)
