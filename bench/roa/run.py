"""The region of attraction from a practical yard (issue 21, acceptance table): 40 random starts
per vehicle, any heading, position 1-2 m from the setpoint, hitch angles within +-pi/3, 60 s
closed loops, the shipped deadline, riccati backend, converged = every state within 1e-3; the
shipped examples plus a hitch constraint of +-1.4 rad on each trailer (path_constraints), and
the off-axle tractor of tests/fixtures/untuned with the generator-tuned weights.

    .venv/bin/python -m bench.roa.run [--vehicles car,unicycle,...] [--samples 40] [--seed 2121]
        [--max-time 0.25] [--workers 2] [--out out/roa]

The starts are drawn here (numpy default_rng(seed), seed 2121: no test uses it), written as
OUT/<vehicle>/starts.csv and run by `nhmpc-study --starts`, so each row of the table can be
re-run, or one start of it looked at with nhmpc-sim.  Prints the table (markdown) and the
failures; the per-run rows are in OUT/<vehicle>/study/results.csv.
"""
from __future__ import annotations

import argparse
import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from bench.common.make import make

ROOT = Path(__file__).resolve().parents[2]
HITCH = 1.4
SEED = 2121
# vehicle: (spec file, hitch constraints as (name, expr), hitch angles for the draw)
VEHICLES = {
    "car": (ROOT / "examples/kinematic_car.yaml", (), ()),
    "unicycle": (ROOT / "examples/unicycle.yaml", (), ()),
    "one_trailer": (ROOT / "examples/one_trailer.yaml", (("hitch1", "theta - theta1"),),
                    (("theta", "theta1"),)),
    "two_trailers": (ROOT / "examples/two_trailers.yaml",
                     (("hitch1", "theta - theta1"), ("hitch2", "theta1 - theta2")),
                     (("theta", "theta1"), ("theta1", "theta2"))),
    "offaxle": (ROOT / "tests/fixtures/untuned/offaxle_trailer.yaml",
                (("hitch1", "theta - theta1"),), (("theta", "theta1"),)),
}


def spec_text(path: Path, hitches, backend: str = "riccati", between: bool = False,
              hitch: float = HITCH, margin: float = 0.0) -> str:
    """The spec with the riccati backend (explicit) and the hitch path constraints (bounds
    +-hitch); with ``between`` (and hitch rows) also `mpc: {path_between_samples: B}`, B
    true or "midpoint"; with ``margin`` > 0 the rows' `margin` (the plan backs off by it)."""
    lines = []
    for line in path.read_text().splitlines():
        if line.startswith("solver:") and "backend" not in line:
            line = line.rstrip().rstrip("}") + f", backend: {backend}}}"
        if between and hitches and line.startswith("mpc: {"):
            mode = "midpoint" if between == "midpoint" else "true"
            line = line.rstrip().rstrip("}") + f", path_between_samples: {mode}}}"
        lines.append(line)
    if between and hitches and "path_between_samples" not in "\n".join(lines):
        raise SystemExit(f"--between: no one-line `mpc: {{...}}` in {path}")
    if hitches:
        lines.append("path_constraints:")
        extra = f", margin: {margin!r}" if margin else ""
        lines += [f"  {n}: {{expr: {e}, bounds: [{-hitch!r}, {hitch!r}]{extra}}}" for n, e in hitches]
    return "\n".join(lines) + "\n"


def flavour(between: bool = False, hitch: float = HITCH, margin: float = 0.0) -> str:
    """The name suffix of a controller built with non-default rows ("" for the default)."""
    rows = "-midpoint" if between == "midpoint" else "-between" if between else ""
    return rows + ("" if hitch == HITCH else f"-h{hitch:g}") + (f"-m{margin:g}" if margin else "")


def build(vehicle: str, root: Path, between: bool = False, hitch: float = HITCH,
          margin: float = 0.0) -> Path:
    from nhmpc_codegen.cli import generate_outdir
    path, hitches, _ = VEHICLES[vehicle]
    fl = flavour(between, hitch, margin) if hitches else ""
    out = root / vehicle / f"controller{fl}"
    if (out / "controller.json").exists():
        return out
    (root / vehicle).mkdir(parents=True, exist_ok=True)
    spec = root / vehicle / f"spec{fl}.yaml"
    spec.write_text(spec_text(path, hitches, between=between, hitch=hitch, margin=margin))
    generate_outdir(spec, out)
    make(out, "-j2")
    return out


def variant(vehicle: str, root: Path, tag: str, cppflags: str, spec_extra: str = "") -> Path:
    """A copy of the vehicle's controller with this tree's c_runtime and CPPFLAGS (a remedy to
    measure: e.g. -DNH_STILL_GUESSES=6), or regenerated with spec_extra lines appended."""
    import shutil
    base = build(vehicle, root)
    out = root / vehicle / f"controller-{tag}"
    if (out / "controller.json").exists():
        return out
    if spec_extra:
        from nhmpc_codegen.cli import generate_outdir
        spec = root / vehicle / f"spec-{tag}.yaml"
        text = (root / vehicle / "spec.yaml").read_text()
        for edit in spec_extra.split(";;"):    # OLD=>NEW replaces, other text is appended
            old, arrow, new = edit.partition("=>")
            if arrow and old not in text:
                raise SystemExit(f"--spec-extra: {old!r} is not in the spec")
            text = text.replace(old, new) if arrow else text + edit
        spec.write_text(text)
        generate_outdir(spec, out)
    else:
        shutil.copytree(base, out, ignore=shutil.ignore_patterns("*.o", "*.so", "*.a", "*_demo"))
    for f in ("nhmpc_runtime.c", "nhmpc_runtime.h", "backend_riccati.c", "nh_riccati.c",
              "nh_riccati.h"):
        shutil.copy(ROOT / "c_runtime" / f, out / f)
    make(out, "-j2", f"CPPFLAGS={cppflags}")
    return out


def draw(states, hitch_pairs, samples: int, seed: int) -> np.ndarray:
    """Starts: position at a distance U(1, 2) m in a direction U(-pi, pi) from the setpoint
    (0), heading U(-pi, pi), each hitch angle theta_{i-1} - theta_i U(-pi/3, pi/3)."""
    rng = np.random.default_rng(seed)
    x = np.zeros((samples, len(states)))
    r = rng.uniform(1.0, 2.0, samples)
    a = rng.uniform(-math.pi, math.pi, samples)
    x[:, 0], x[:, 1] = r * np.cos(a), r * np.sin(a)
    x[:, states.index("theta")] = rng.uniform(-math.pi, math.pi, samples)
    for front, back in hitch_pairs:
        x[:, states.index(back)] = x[:, states.index(front)] - \
            rng.uniform(-math.pi / 3, math.pi / 3, samples)
    return x


def write_starts(path: Path, states, starts) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(states)
        w.writerows([[repr(float(v)) for v in row] for row in starts])


def run(vehicle: str, root: Path, samples: int, seed: int, max_time: float, workers: int,
        tag: str = "", cppflags: str = "", spec_extra: str = "", only=None,
        between: bool = False, hitch: float = HITCH, budget=None, margin: float = 0.0) -> dict:
    from nhmpc_codegen.run.controller import read_metadata
    _, hitches, pairs = VEHICLES[vehicle]
    if tag and (between or hitch != HITCH or margin):
        raise SystemExit("--tag measures a copy of the default controller: not with "
                         "--between/--hitch/--margin")
    out = variant(vehicle, root, tag, cppflags, spec_extra) if tag else \
        build(vehicle, root, between, hitch, margin)
    states = list(read_metadata(out)["states"])
    starts = draw(states, pairs, samples, seed)
    if only is not None:
        starts = starts[only]
    suffix = f"-{tag}" if tag else (flavour(between, hitch, margin) if hitches else "")
    suffix += f"-mt{max_time:g}" if max_time != 0.25 else ""
    suffix += "" if budget is None else f"-b{budget:g}"
    suffix += "" if only is None else "-only"
    starts_csv = root / vehicle / f"starts{suffix}.csv"
    write_starts(starts_csv, states, starts)
    study = root / vehicle / f"study{suffix}"
    cmd = [str(Path(sys.executable).parent / "nhmpc-study"), str(out), "--starts", str(starts_csv),
           "--duration", "60", "--max-time", repr(max_time), "--workers", str(workers),
           "--out", str(study)] + ([] if budget is None else ["--budget", repr(budget)])
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"{vehicle}: {' '.join(cmd)}\n{r.stdout}{r.stderr}")
    with open(study / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    idx = list(range(samples)) if only is None else only    # the draw's sample numbers
    conv = [int(x["converged"]) for x in rows]
    viol = [float(x["max_path_violation"]) for x in rows]
    # the hitch angles along the loop, from the true state: max |hitch| - 1.4 > 0 is a violation
    return {"vehicle": vehicle, "n": len(rows), "converged": sum(conv),
            "hitch_ok": sum(v <= 0.0 for v in viol) if hitches else None,
            "both": sum(c and v <= 0.0 for c, v in zip(conv, viol)),
            "hitch_ok_1e4": sum(v <= 1e-4 for v in viol) if hitches else None,
            "both_1e4": sum(c and v <= 1e-4 for c, v in zip(conv, viol)),
            "worst_violation": max(viol) if viol else 0.0,
            "failures": [(idx[int(x["sample"])], x) for x, c in zip(rows, conv) if not c],
            "violators": [idx[int(x["sample"])] for x, v in zip(rows, viol) if v > 0.0],
            "solve_ms": [float(x["max_solve_ms"]) for x in rows], "states": states,
            "stalled": sum(int(x["stalled"]) for x in rows),
            "non_ok_runs": sum(int(x["non_ok"]) > 0 for x in rows),
            "non_ok_steps": sum(int(x["non_ok"]) for x in rows)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.roa.run")
    p.add_argument("--vehicles", default=",".join(VEHICLES))
    p.add_argument("--samples", type=int, default=40)
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--max-time", type=float, default=0.25, help="per-solve deadline (shipped: 0.25)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, default=ROOT / "out" / "roa")
    p.add_argument("--build-only", action="store_true")
    p.add_argument("--tag", default="", help="measure a remedy: a controller copy OUT/<v>/controller-TAG")
    p.add_argument("--cppflags", default="", help="with --tag: CPPFLAGS of its build")
    p.add_argument("--spec-extra", default="", help="with --tag: YAML lines appended to the spec, or OLD=>NEW edits (;; between)")
    p.add_argument("--only", default=None, help="sample indices of the draw to run (k,k,..)")
    p.add_argument("--between", nargs="?", const=True, default=False, choices=[True, "midpoint"],
                   help="impose the hitch rows between the samples too (mpc: {path_between_samples: "
                        "true}; the RK4 substeps); its own controller OUT/<v>/controller-between; "
                        "--between midpoint: at the middle substep only (controller-midpoint)")
    p.add_argument("--budget", type=float, default=None,
                   help="nhmpc-study --budget: first-solve budget before each loop (default: "
                        "the study's, 10 s with a deadline; 0: none, as in the loaded table of "
                        "bench/roa/acceptance.md)")
    p.add_argument("--hitch", type=float, default=HITCH,
                   help=f"the hitch rows' bound +-HITCH rad (default {HITCH}, the issue's)")
    p.add_argument("--margin", type=float, default=0.0,
                   help="the hitch rows' margin: the plan keeps it from +-HITCH, the violation is "
                        "measured against +-HITCH (default 0)")
    a = p.parse_args(argv)
    only = None if a.only is None else [int(k) for k in a.only.split(",")]
    names = a.vehicles.split(",")
    if a.build_only:
        for v in names:
            print(v, build(v, a.out, a.between, a.hitch, a.margin), flush=True)
        return 0
    print(f"| vehicle | converged | hitch within +-{a.hitch:g} rad throughout | both | hitch within "
          f"+-({a.hitch:g} + 1e-4) | both | worst violation (rad) | max solve ms |")
    print("|---|---|---|---|---|---|---|---|")
    results = []
    for v in names:
        res = run(v, a.out, a.samples, a.seed, a.max_time, a.workers, a.tag, a.cppflags,
                  a.spec_extra.replace("\\n", "\n"), only, a.between, a.hitch, a.budget, a.margin)
        results.append(res)
        hitch = "—" if res["hitch_ok"] is None else f"{res['hitch_ok']}/{res['n']}"
        hitch4 = "—" if res["hitch_ok"] is None else f"{res['hitch_ok_1e4']}/{res['n']}"
        print(f"| {v} | {res['converged']}/{res['n']} | {hitch} | {res['both']}/{res['n']} | "
              f"{hitch4} | {res['both_1e4']}/{res['n']} | "
              f"{res['worst_violation']:.3g} | {max(res['solve_ms']):.1f} |", flush=True)
    for res in results:
        for k, row in res["failures"]:
            start = ", ".join(f"{s}={float(row['start_' + s]):.3f}" for s in res["states"])
            dev = ", ".join(f"{s}={float(row['dev_' + s]):.3g}" for s in res["states"])
            print(f"{res['vehicle']} sample {k} not converged: start {start}; end dev {dev}; "
                  f"stalled {row['stalled']}, non-ok {row['non_ok']}")
        if res["violators"]:
            print(f"{res['vehicle']}: hitch limit broken in samples {res['violators']}")
        print(f"{res['vehicle']}: {res['stalled']} runs stalled, {res['non_ok_runs']} runs with "
              f"non-ok steps ({res['non_ok_steps']} steps)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
