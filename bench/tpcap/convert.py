"""The TPCAP parking benchmark's cases as scene files (issue 34): bench/tpcap/cases/CaseN.csv
(the competition's own files, BSD 2-Clause, see cases/LICENSE) -> bench/tpcap/scenes/caseN.yaml
for ``nhmpc-sim OUTDIR --scene`` and ``nhmpc-study OUTDIR --scenes bench/tpcap/scenes``.

    python -m bench.tpcap.convert [--scale 0.2/2.8] [--out bench/tpcap/scenes] [CSV ...]

A case is one flat row of numbers: x0, y0, theta0, xf, yf, thetaf, m, n_1..n_m, then the m
polygons' vertices as x, y pairs; poses are of the rear-axle midpoint, as the kinematic car's
(x, y) is.  The competition's car (2.8 m wheelbase, 4.689 m x 1.942 m) is mapped onto the
shipped car (wheelbase l = 0.2) by scaling every length by ``--scale`` (default 0.2 / 2.8);
the steering angle phi is 0 at the start and the goal, and the goal's heading is the
representative theta_f + 2 pi k nearest the start's (the same pose).  Every polygon is checked
as nhmpc-sim checks a scene's (simple, finite, at most 64 obstacles of at most 16 vertices).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SCALE = 0.2 / 2.8
SOURCE = ("TPCAP, the Trajectory Planning Competition of Automated Parking (IEEE ITSC 2022), "
          "preliminary-round case; (c) 2022 Bai Li, BSD 2-Clause (bench/tpcap/cases/LICENSE)")


def read_case(path) -> dict:
    """A case file's start and goal poses (x, y, theta) and obstacles ((k, 2) arrays)."""
    text = Path(path).read_text(encoding="utf-8")
    v = np.array([float(t) for t in text.replace("\n", ",").split(",") if t.strip()])
    m = int(v[6])
    counts = v[7:7 + m].astype(int)
    cursor, obstacles = 7 + m, []
    for n in counts:
        obstacles.append(v[cursor:cursor + 2 * n].reshape(n, 2))
        cursor += 2 * n
    if cursor != len(v):
        raise ValueError(f"{path}: {len(v)} numbers, the counts account for {cursor}")
    return {"start": tuple(v[0:3]), "goal": tuple(v[3:6]), "obstacles": obstacles}


def to_scene(case: dict, scale: float = SCALE) -> dict:
    """The case as a scene of the kinematic car (x, y, theta, phi), lengths times ``scale``."""
    from nhmpc_codegen.run.footprint import check_obstacles
    x0, y0, th0 = case["start"]
    xf, yf, thf = case["goal"]
    thf += 2 * math.pi * round((th0 - thf) / (2 * math.pi))     # the same pose, nearest turn
    obstacles = check_obstacles([(np.asarray(o) * scale).tolist() for o in case["obstacles"]])
    r = lambda v: float(f"{v:.12g}")  # noqa: E731  (short, exact enough, stable text)
    dist = math.hypot(xf - x0, yf - y0) * scale
    return {"start": [r(x0 * scale), r(y0 * scale), r(th0), 0.0],
            "goal": [r(xf * scale), r(yf * scale), r(thf), 0.0],
            "obstacles": [[[r(a), r(b)] for a, b in o] for o in obstacles],
            # time enough at the shipped car's |v| <= 1 for a few direction changes
            "duration": float(max(30, 10 * math.ceil(3 * dist + 1)))}


def scene_text(name: str, scene: dict, scale: float) -> str:
    import yaml
    head = (f"# {name}: {SOURCE}.\n"
            f"# Converted by bench/tpcap/convert.py: lengths x {scale:.6g} (the 2.8 m wheelbase "
            f"-> the shipped car's 0.2), phi = 0.\n")
    body = yaml.safe_dump({"description": f"TPCAP {name}, scaled by {scale:.6g}", **scene},
                          default_flow_style=None, sort_keys=False, width=100)
    return head + body


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.tpcap.convert", description=__doc__.split("\n")[0])
    p.add_argument("cases", nargs="*", type=Path, help="case files (default: cases/Case*.csv)")
    p.add_argument("--scale", type=float, default=SCALE)
    p.add_argument("--out", type=Path, default=HERE / "scenes")
    a = p.parse_args(argv)
    files = a.cases or sorted((HERE / "cases").glob("Case*.csv"), key=lambda f: int(f.stem[4:]))
    a.out.mkdir(parents=True, exist_ok=True)
    for f in files:
        name = f"case{int(f.stem[4:]):02d}" if f.stem[4:].isdigit() else f.stem.lower()
        try:
            scene = to_scene(read_case(f), a.scale)
        except ValueError as exc:
            print(f"error: {f}: {exc}", file=sys.stderr)
            return 2
        (a.out / f"{name}.yaml").write_text(scene_text(name, scene, a.scale), encoding="utf-8")
        print(f"{name}: {len(scene['obstacles'])} obstacles, start to goal "
              f"{math.dist(scene['start'][:2], scene['goal'][:2]):.3f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
