"""Wall-clock time of the symbolic derivation (spec -> Design) per example vehicle."""
from __future__ import annotations

import statistics
import time
from pathlib import Path

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import load_spec

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
VEHICLES = ("unicycle", "kinematic_car", "one_trailer", "two_trailers")


def time_derivations(repeats: int = 3) -> dict:
    out = {}
    for name in VEHICLES:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            derive(load_spec(EXAMPLES / f"{name}.yaml"))
            times.append(time.perf_counter() - t0)
        out[name] = statistics.median(times)
    return out


def main() -> None:
    print("| vehicle | derivation, median of 3 [s] |")
    print("|---|---|")
    for name, t in time_derivations().items():
        print(f"| {name} | {t:.2f} |")


if __name__ == "__main__":
    main()
