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
    assert t["validated"] and not t["budget_hit"], summary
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
