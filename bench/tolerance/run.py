"""Parking under measurement noise with a spec `tolerance:` (issue 20): the acceptance
scenarios, per backend and per way the tolerance box reaches into the OCP (NH_TOL_MODE,
nhmpc_runtime.c: 0 rest and hysteresis only, 1 also rho >= the box's homogeneous norm,
2 also the deviation measured from the half box), and the rest rule's NH_REST_ENTER.

    .venv/bin/python -m bench.tolerance.run [--backends riccati,ipopt] [--modes 0,1,2] [--enter 1]

Prints one line per run: max |x - d|/tolerance of the true state in the last third, the
path of P in the last third, when the vehicle came to rest (and stayed), restarts.
Deterministic: noise from numpy's default_rng(seed); max_time 10 s so load cannot matter.
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
CAR_TOL = {"x": 0.01, "y": 0.002, "theta": 0.01, "phi": 0.02}
# (label, example, tolerance, x0, sigma, duration, kicks)
SCENARIOS = (
    ("car s=1e-4", "kinematic_car", CAR_TOL, (0, 0.2, 0, 0), 1e-4, 45.0, ()),
    ("car s=1e-3 2.5x", "kinematic_car", {k: 2.5 * v for k, v in CAR_TOL.items()},
     (0, 0.2, 0, 0), 1e-3, 45.0, ()),
    ("one trailer s=1e-4", "one_trailer", {"x": 0.01, "y": 0.002, "theta": 0.01, "theta1": 0.01},
     (0, 0.3, 0, 0), 1e-4, 60.0, ()),
    ("two trailers s=1e-4", "two_trailers",
     {"x": 0.02, "y": 0.005, "theta": 0.02, "theta1": 0.02, "theta2": 0.02},
     (-0.4, 0.2, 0, 0, 0), 1e-4, 60.0, ()),
    ("unicycle s=1e-3", "unicycle", {"x": 0.005, "y": 0.005, "theta": 0.01}, (0, 0, 0), 1e-3,
     45.0, ()),
    ("car kick", "kinematic_car", CAR_TOL, (0, 0.2, 0, 0), 1e-4, 45.0,
     ((25.0, (0.05, 0.02, 0.1, 0.0)),)),
)


def spec_text(example: str, tolerance: dict, backend: str) -> str:
    """The shipped example plus `tolerance:` and the backend."""
    lines = []
    for line in (ROOT / "examples" / f"{example}.yaml").read_text().splitlines():
        if line.startswith("solver:"):
            line = line.rstrip().rstrip("}") + f", backend: {backend}}}"
        lines.append(line)
    lines.append("tolerance: {" + ", ".join(f"{k}: {v!r}" for k, v in tolerance.items()) + "}")
    return "\n".join(lines) + "\n"


def build(example, tolerance, backend, mode, enter, root: Path) -> Path:
    from nhmpc_codegen.cli import generate_outdir
    out = root / f"{example}_{backend}_{mode}_{enter}_{abs(hash(tuple(tolerance.values())))}"
    if (out / "controller.json").exists():
        return out
    spec = root / f"{out.name}.yaml"
    spec.write_text(spec_text(example, tolerance, backend))
    generate_outdir(spec, out)
    make(out, "-j2", f"CPPFLAGS=-DNH_TOL_MODE={mode} -DNH_REST_ENTER={enter}")
    return out


def run(outdir, x0, sigma, duration, kicks, seed):
    from nhmpc_codegen.run.controller import Controller
    from nhmpc_codegen.run.sim import rest_report, simulate
    with Controller(outdir, max_time=10.0) as c:
        res = simulate(c, x0, duration, noise=sigma, seed=seed, kicks=kicks)
        rep = rest_report(res, c)
        if kicks:   # re-parked by 40 s: at rest from then on, within 2x after 40 s
            import numpy as np
            k40 = int(round(40.0 / c.dt))
            dev = np.abs(res["x"][k40:] - c.setpoint) / c.tolerance
            rep["after40"] = float(dev.max())
            rep["rest_by_40"] = bool(np.all(res["at_rest"][k40:]))
    return rep


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m bench.tolerance.run")
    p.add_argument("--backends", default="riccati,ipopt")
    p.add_argument("--modes", default="0,1,2")
    p.add_argument("--enter", default="1")
    p.add_argument("--seeds", default="1")
    p.add_argument("--only", default=None, help="substring of the scenario label")
    a = p.parse_args(argv)
    root = Path(tempfile.gettempdir()) / "nhmpc_tolerance_bench"
    root.mkdir(exist_ok=True)
    print("| backend | mode | enter | scenario | seed | max dev/tol (last third) | path last third m "
          "| at rest from s | restarts | after kick |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for backend in a.backends.split(","):
        for mode in map(int, a.modes.split(",")):
            for enter in map(int, a.enter.split(",")):
                for label, ex, tol, x0, sigma, dur, kicks in SCENARIOS:
                    if a.only and a.only not in label:
                        continue
                    out = build(ex, tol, backend, mode, enter, root)
                    for seed in map(int, a.seeds.split(",")):
                        r = run(out, x0, sigma, dur, kicks, seed)
                        kick = (f"rest by 40 s: {r['rest_by_40']}, max dev/tol after 40 s "
                                f"{r['after40']:.3f}" if kicks else "")
                        print(f"| {backend} | {mode} | {enter} | {label} | {seed} | "
                              f"{r['max_dev_ratio']:.3f} | {r['path_last_third']:.4f} | "
                              f"{r['rest_from']} | {r['restarts']} | {kick} |", flush=True)


if __name__ == "__main__":
    main()
