"""Eight vehicles no example or test covers (issue 24's acceptance): ``python -m bench.unseen.run``
generates each spec of bench/unseen/ with its weights omitted (so nhmpc-gen tunes them, with
its default budget and an empty cache), builds it (riccati), and runs the fixed starts below for
60 s each.  Parked = max |final deviation| <= 1e-3 over the states.  Prints a Markdown table:
per vehicle, the growth vector, the tuning wall time, and per start the final deviation and the
statuses of the loop.  Deterministic apart from the tuning wall time (the tuner's budget is
wall-clock)."""
from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from math import pi
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
UNSEEN = ROOT / "bench" / "unseen"
DURATION = 60.0
TOL = 1e-3

# 28 starts: away from the setpoint by what a parking manoeuvre meets (headings up to ~pi/2,
# positions up to ~0.5, joint/hitch angles up to ~0.5); the ball on a plate's third start is
# one from which the closed loop used to cross pitch = -pi/2.
STARTS = {
    "rolling_disk": [(0.3, 0.2, 0.5, 1.0), (-0.4, 0.1, -1.0, 0.0), (0.0, 0.3, 0.0, -2.0),
                     (0.2, -0.2, pi / 2, 3.0)],
    "car_trailer": [(0.0, 0.2, 0.0, 0.0, 0.0), (-0.4, 0.2, 0.3, 0.0, 0.0),
                    (0.3, -0.2, -0.3, 0.1, 0.2)],
    "fire_truck": [(0.0, 0.2, 0.0, 0.0, 0.0, 0.0), (-0.3, 0.1, 0.1, 0.2, 0.0, 0.1),
                   (0.2, -0.2, 0.0, -0.3, 0.1, -0.2)],
    "hopping_robot": [(0.5, 0.1, 0.3), (-0.5, 0.2, -0.4), (1.0, 0.05, 0.5), (0.0, 0.2, 1.0)],
    "space_robot": [(0.3, 0.0, pi / 2), (-0.5, 0.5, pi / 2 - 0.5), (0.2, -0.4, pi / 2 - 0.2),
                    (0.0, 1.0, pi / 2)],
    "ball_plate": [(0.3, 0.2, 0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 0.3, -0.3),
                   (0.2, -0.3, 0.4, -1.0, 0.5)],
    "underwater": [(0.5, 0.3, 0.2, 0.0, 0.0, 0.0), (-0.3, 0.2, -0.2, 0.1, 0.2, 0.5),
                   (0.2, -0.4, 0.3, 0.4, -0.3, -0.5)],
    "two_unicycles": [(0.3, 0.2, 0.0, 1.2, -0.2, 0.0), (-0.3, 0.0, 1.0, 0.8, 0.3, -1.0),
                      (0.0, 0.3, 0.0, 1.0, 0.3, 0.0), (0.4, -0.3, -0.5, 1.5, 0.2, 0.5)],
}


def main(argv=None) -> int:
    from nhmpc_codegen import Controller
    from nhmpc_codegen.run.sim import simulate

    names = (argv or sys.argv[1:]) or list(STARTS)
    total, parked, rows = 0, 0, []
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            spec = UNSEEN / f"{name}.yaml"
            out = Path(tmp) / name
            t0 = time.monotonic()
            gen = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o",
                                  str(out), "--retune"], capture_output=True, text=True)
            if gen.returncode == 2 and "--retune" in gen.stderr:   # a tuner without --retune
                gen = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec),
                                      "-o", str(out)], capture_output=True, text=True)
            tune_s = time.monotonic() - t0
            if gen.returncode != 0:
                rows.append(f"| {name} | generate failed: {gen.stderr.strip()[-200:]} |")
                continue
            subprocess.run(["make", "-s", "-C", str(out)], check=True, capture_output=True)
            design = json.loads((out / "design.json").read_text())
            growth = tuple(design.get("growth_vector", ()))
            with Controller(out) as c:
                setpoint = np.asarray(c.setpoint, dtype=float)
                for x0 in STARTS[name]:
                    res = simulate(c, x0, DURATION)
                    dev = float(np.max(np.abs(res["x"][-1] - setpoint)))
                    st = np.asarray(res["status"])
                    ok = dev <= TOL
                    total += 1
                    parked += ok
                    statuses = ", ".join(f"{s}: {int(np.sum(st == s))}"
                                         for s in sorted(set(st.tolist())))
                    rows.append(f"| {name} {growth} | {tune_s:.0f} | {x0} | {dev:.1e} | "
                                f"{'yes' if ok else 'NO'} | {statuses} |")
                    print(rows[-1], flush=True)
    print(f"\n{parked}/{total} starts parked (max |final deviation| <= {TOL:g} in {DURATION:g} s)")
    print("\n| vehicle (growth vector) | generate + tune s | x0 | max final deviation | parked "
          "| statuses (status: steps) |\n|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0 if parked == total else 1


if __name__ == "__main__":
    raise SystemExit(main())
