"""Weight tuning time per vehicle (issue 13): ``python -m bench.tuner.tuning`` tunes every vehicle
of tests/test_tuning.py with an empty cache on one LocalCluster (2 workers on this machine)
and prints a Markdown table (pasted into bench/tuner/README.md): the weights chosen, the worst contraction
per step on the unit homogeneous sphere, candidates, validation and wall time."""
from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))


def main() -> int:
    from test_tuning import CASES

    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.study.engine import Engine
    from nhmpc_codegen.derive.spec import load_spec, prior_weights
    from nhmpc_codegen.study.tuning import tune_weights

    rows = []
    with Engine(progress=False) as eng:
        for name, (path, _, _) in CASES.items():
            spec = load_spec(path)
            q, r = prior_weights(spec.n_x, spec.n_u)   # as if the weights were omitted
            spec = dataclasses.replace(spec, cost=dataclasses.replace(
                spec.cost, state_weights=q, input_weights=r, tune_state=True, tune_input=True))
            t0 = time.monotonic()
            t = tune_weights(spec, derive(spec).cost, engine=eng, use_cache=False, progress=False)
            wall = time.monotonic() - t0
            fmt = lambda v: ", ".join(f"{x:.2g}" for x in v)  # noqa: E731
            rows.append(f"| {name} | ({fmt(t.state_weights)}) | {t.input_weights[0]:.2g} | "
                        f"{t.worst_contraction:.3f} | {t.evaluations} | "
                        f"{'yes' if t.validated else 'no'} | {wall:.1f} |")
            print(rows[-1], flush=True)
    print("\n| vehicle | q | r (each input) | worst contraction / step | candidates | "
          "validated | tuning s |\n|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
