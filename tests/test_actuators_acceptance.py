"""Issue 36's acceptance with the imperfections in the loop (bench/lag/acceptance.py measures
the tables of bench/lag/README.md; these tests hold them): the lag-aware vehicles with
measurement noise and a tolerance box, on their own lags and on lags 50 % off; the
acceleration-input car from the paper's start and the yard; the tuner on a vehicle nobody
tuned; the runtime's drift-aware stand-still plan.  Real generated C, compiled by gcc with
-Wall -Wextra -Werror, in the real closed loop."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp
import yaml

from bench.lag import acceptance as acc
from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import spec_from_dict
from nhmpc_codegen.run.controller import Controller

ROOT = Path(__file__).resolve().parent.parent
DEG = math.pi / 180

FAST = ("test_lag_aware_rests_inside_twice_the_box_under_noise[kinematic_car-0.1]",
        "test_stand_still_plan_coasts_with_a_drift",
        "test_without_actuators_the_runtime_has_no_drift",
        "test_derivation_of_an_untuned_vehicle_with_lags_verifies",
        "test_acceleration_car_parks_from_the_paper_start",
        "test_tuner_searches_the_vehicle_weights_and_ties_the_velocities_to_the_inputs")


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return tmp_path_factory.mktemp("lag_acceptance")


_BUILT: dict = {}


def built(root: Path, spec: dict) -> Path:
    if spec["name"] not in _BUILT:
        _BUILT[spec["name"]] = acc._gen(spec, root)
    return _BUILT[spec["name"]]


CASES = [(name, tau) for name, *_ in acc.NOISE_RUNS for tau in acc.TAUS]
# measured failures (bench/lag/README.md, "With noise and a tolerance box"): the loop wanders
# near the box and never rests; strict, so that a fix shows up as an unexpected pass
_WANDERS = "measured: wanders near the box, never at rest (bench/lag/README.md)"


def _cases(failing=()):
    return [pytest.param(n, t, marks=pytest.mark.xfail(strict=True, reason=_WANDERS))
            if (n, t) in failing else (n, t) for n, t in CASES]


def _noise_case(name):
    return next(r for r in acc.NOISE_RUNS if r[0] == name)


@pytest.mark.parametrize("name,tau", _cases({("two_trailers", 0.1)}))
def test_lag_aware_rests_inside_twice_the_box_under_noise(root, name, tau):
    """sigma = 1e-4 on every state (x and w), the spec's `noise:` (the EKF over x and w), the
    plant = the model's lags: the true state stays inside twice the tolerance box over the
    last third, and comes to rest."""
    _, x0, box, T = _noise_case(name)
    out = built(root, acc.lag_spec(name, tau, box))
    r = acc.noise_run(out, x0, T, 1.0)
    assert r["x_ratio"] <= 2.0, r
    assert r["w_ratio"] <= 2.0, r
    assert r["rest_from"] is not None and r["rest_from"] < 2 * T / 3, r
    assert r["non_ok"] == 0, r


MISMATCH_FAILING = {1.5: {("two_trailers", 0.1)},
                    0.5: {("kinematic_car", 0.1), ("kinematic_car", 0.25), ("two_trailers", 0.1),
                          ("two_trailers", 0.25)}}


@pytest.mark.parametrize("factor,name,tau", [
    pytest.param(f, n, t, marks=[pytest.mark.xfail(strict=True, reason=_WANDERS)]
                 if (n, t) in MISMATCH_FAILING[f] else [])
    for f in (1.5, 0.5) for n, t in CASES])
def test_plant_lag_half_off_still_rests_inside_the_box(root, name, tau, factor):
    """The plant's lags 50 % longer (1.5 tau) or shorter (0.5 tau) than the model's, with the
    same noise: the true vehicle state stays inside the box itself over the last third."""
    _, x0, box, T = _noise_case(name)
    out = built(root, acc.lag_spec(name, tau, box))
    r = acc.noise_run(out, x0, T, factor)
    assert r["x_ratio"] <= 1.0, r
    assert r["rest_from"] is not None, r
    assert r["non_ok"] == 0, r


def test_acceleration_car_parks_from_the_paper_start(root):
    """|a| <= 1, |v| <= 1: the paper's end state (|y| <= 1e-6, |theta| <= 0.01 deg) within
    twice the paper's 15 s, both bounds kept along the loop."""
    out = built(root, acc.accel_spec())
    r = acc.park_run(out, acc.ACCEL_PAPER_START, 30.0)
    x = r["x"][-1]
    assert abs(x[1]) <= 1e-6 and abs(x[2]) <= 0.01 * DEG, x
    assert np.all(np.abs(r["x"][:, 4]) <= 1.0 + 1e-6)
    assert np.all(np.abs(r["u"][:, 0]) <= 1.0)
    assert r["non_ok"] == 0


def test_acceleration_car_parks_from_39_of_40_yard_starts(root):
    """bench/roa's 40 yard starts (1-2 m, any heading) at rest: at least 39 end within 1e-3
    of the setpoint (every state, the velocity too) after 60 s."""
    out = built(root, acc.accel_spec())
    starts = acc.yard_starts(5)
    assert len(starts) == 40
    finals = [acc.park_run(out, x0, acc.YARD_TIME)["final"] for x0 in starts]
    parked = sum(f <= acc.PARK_TOL for f in finals)
    assert parked >= 39, sorted(finals)[-3:]


def test_tuner_parks_an_untuned_vehicle_with_lags(root, tmp_path):
    """tests/fixtures/untuned/heading_first_drive.yaml with a lag of 0.1 s on both inputs,
    weights omitted: nhmpc-gen's tuner (no cache) chooses weights that are validated from
    every start, the velocities weighted like the inputs, and the closed loop from another
    start parks."""
    data = yaml.safe_load(acc.UNTUNED.read_text())
    assert "state_weights" not in (data.get("cost") or {})
    data.update(name="hfd_lag", actuators={"v": {"lag": 0.1}, "omega": {"lag": 0.1}})
    path = tmp_path / "hfd_lag.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    env = dict(os.environ, NHMPC_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(path), "-o", str(out),
                           "--tune-budget", "600"], capture_output=True, text=True, env=env,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr
    assert "WARNING" not in proc.stderr, proc.stderr
    tuning = json.loads((out / "design.json").read_text())["tuning"]
    assert tuning["validated"] is True
    q, r = tuning["state_weights"], tuning["input_weights"]
    assert len(q) == 5 and q[3:] == r                       # q_w = r (study/tuning.py)
    assert len(tuning["validation"]) == 10                  # +-0.2 along (theta, x, y, w_v, w_omega)
    assert all(v["final_deviation"] <= 1e-3 for v in tuning["validation"])
    subprocess.run(["make", "-C", str(out), "CFLAGS=-O2 -Wall -Wextra -std=c99 -Werror"],
                   check=True, capture_output=True, timeout=600)
    got = acc.park_run(out, acc.TUNED_START, 40.0)
    assert got["final"] <= 1e-3, got["final"]


def test_derivation_of_an_untuned_vehicle_with_lags_verifies():
    """The off-axle tractor-trailer of tests/fixtures/untuned (nobody tuned it) with lags:
    the derivation runs its checks (nhmpc-gen would raise DerivationBug), and here the
    homogeneity identity of f^[0] is checked again numerically at a random point and scale,
    and breaks when a velocity's weight is changed."""
    from nhmpc_codegen.derive.actuators import check_extended_homogeneity
    from nhmpc_codegen.derive.privileged import DerivationBug
    data = yaml.safe_load((ROOT / "tests/fixtures/untuned/offaxle_trailer.yaml").read_text())
    data["actuators"] = {"v": {"lag": 0.1}, "omega": {"lag": 0.25}}
    act = derive(spec_from_dict(data)).actuated
    assert act.r[4:] == (1, 1) and act.s == (1, 1)
    f0 = [sp.sympify(d) + sum(sp.sympify(col[i]) * u for col, u in zip(act.input_fields, act.u_symbols))
          for i, d in enumerate(act.drift)]
    rng = np.random.default_rng(5)
    pt = dict(zip(act.z_symbols + act.u_symbols, rng.uniform(-1, 1, 8)))
    lam = 0.37
    dil = {v: lam ** k * val for (v, val), k in zip(pt.items(), act.r + act.s)}
    for fi, ri in zip(f0, act.r):
        assert float(fi.subs(dil)) == pytest.approx(lam ** ri * float(fi.subs(pt)), rel=1e-12, abs=1e-15)
    bad = act.r[:4] + (2, 1)
    with pytest.raises(DerivationBug):
        check_extended_homogeneity(f0, act.z_symbols, bad, act.u_symbols, act.s)


def test_stand_still_plan_coasts_with_a_drift(root):
    """A solve cut before it converges from a state with w_v = 0.5 and no previous plan
    falls back to standing still (u = 0): the plan it reports is u = 0 rolled out through
    the model (NH_DRIFT: the lagging drive coasts x by tau w_v = 0.05 m while w_v decays),
    not the state held."""
    out = built(root, yaml.safe_load((ROOT / "examples/kinematic_car_lag.yaml").read_text()))
    x0 = np.array([0.0, 0.2, 0.0, 0.0, 0.5, 0.0])
    with Controller(out, max_time=10.0, max_iter=1) as c:
        u, st = c.solve(x0)
        assert st.fallback and not st.anytime and np.all(u == 0.0)
        x = x0.copy()
        for k in range(c.H):
            x = c.plant_step(x, np.zeros(2), c.dt, c.substeps)
            assert np.allclose(st.plan_x[k + 1], x, rtol=0, atol=1e-9), k
    assert st.plan_x[-1][0] == pytest.approx(0.05, abs=1e-6)


def test_without_actuators_the_runtime_has_no_drift():
    """NH_DRIFT is rendered only with actuators: the shipped kinematic controllers compile
    the runtime exactly as before."""
    for name in ("kinematic_car", "one_trailer", "two_trailers", "unicycle"):
        assert "NH_DRIFT" not in (ROOT / "generated" / name / f"{name}.c").read_text()


def test_tuner_searches_the_vehicle_weights_and_ties_the_velocities_to_the_inputs():
    """With actuators the search keeps its n_u + 1 dimensions: the velocities (degree-1
    coordinates of the extended chart) are not searched but weighted like their inputs."""
    from nhmpc_codegen.study.tuning import _Problem
    data = yaml.safe_load((ROOT / "examples/kinematic_car_lag.yaml").read_text())
    del data["cost"]["state_weights"], data["cost"]["input_weights"]
    spec = spec_from_dict(data)
    design = derive(spec)
    p = _Problem(spec.cost, design.cost.chart.r, ((4, 0), (5, 1)))
    assert design.cost.chart.r == (1, 1, 2, 3, 1, 1) and p.iq == [0, 1] and len(p.bounds) == 3
    q, r = p.weights([-3.0, -1.0, -7.0])
    assert q == (1e-3, 0.1, 1.0, 1.0, 1e-7, 1e-7) and r == (1e-7, 1e-7)
