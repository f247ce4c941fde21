"""Issue 34's benchmark in closed loop: cases of the public TPCAP parking benchmark
(bench/tpcap/scenes, scaled to the seed car) with the passenger car's controller of
bench/tpcap/README.md (examples/kinematic_car_parking.yaml, footprint margin 0.002),
set_obstacles + set_setpoint + prepare(x0, 10), then 90 s of closed loop on the riccati
backend.  The four cases are the ones that did not park with one of the solve's earlier
settings (the rows' curvature in the Newton model: 16, 20; a line held exactly at the
measured state and an unchecked last halving of the cold guess: 04, 10; bench/tpcap/README.md).
Checked independently of the code: the pose within 1e-3 of the goal at the end (every
state), and the footprint's outline (shapely) off every obstacle at every plant substep.
Real SymPy derivation, generated C compiled by gcc, cffi calls."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import shapely
import yaml

from test_obstacles import BODY, ROOT, SPEC

FAST = ()                 # the acceptance tier (make check): four closed loops of 90 s
MARGIN = 0.002            # bench/tpcap/README.md: the scaled slots leave less than 0.01
DURATION = 90.0           # the acceptance's time to park


@pytest.fixture(scope="module")
def tpcap_car(tmp_path_factory):
    from test_closed_loop import build
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    doc = yaml.safe_load(SPEC.read_text())
    doc["footprint"]["margin"] = MARGIN
    out = tmp_path_factory.mktemp("tpcap_car")
    (out.parent / "tpcap_car.yaml").write_text(yaml.safe_dump(doc))
    spec = load_spec(out.parent / "tpcap_car.yaml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, max_time=10.0))
    build(spec, derive(spec).cost, out)
    return out


def outlines(x: np.ndarray):
    """The footprint's outline at every pose (rows x, y, theta, ...), as shapely polygons."""
    c, s = np.cos(x[:, 2])[:, None], np.sin(x[:, 2])[:, None]
    px = x[:, :1] + BODY[:, 0] * c - BODY[:, 1] * s
    py = x[:, 1:2] + BODY[:, 0] * s + BODY[:, 1] * c
    return shapely.polygons(np.stack([px, py], axis=-1))


@pytest.mark.parametrize("case", ["case04", "case10", "case16", "case20"])
def test_the_car_parks_in_the_benchmark_case_without_touching_an_obstacle(tpcap_car, case):
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import simulate
    sc = yaml.safe_load((ROOT / "bench" / "tpcap" / "scenes" / f"{case}.yaml").read_text())
    c = Controller(tpcap_car)
    c.set_setpoint(sc["goal"])
    c.set_obstacles(sc["obstacles"])
    lp = simulate(c, sc["start"], DURATION, budget=10.0)
    c.close()
    err = np.max(np.abs(lp["x"] - np.asarray(sc["goal"])), axis=1)
    assert err[-1] <= 1e-3, (case, err[-1])
    polys = outlines(lp["x_fine"])
    gap = min(float(np.min(shapely.distance(polys, shapely.Polygon(o)))) for o in sc["obstacles"])
    assert gap > 0.0, (case, gap)                       # no overlap at any plant substep
