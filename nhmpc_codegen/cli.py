"""Command-line entry points: ``nhmpc-gen``, ``nhmpc-sim`` and ``nhmpc-study``."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .derive.expressions import SpecError
from .derive.spec import load_spec
from .emit.outdir import SPEC_FILE, write_outdir

EXIT_SPEC_ERROR = 2
EXIT_INTERNAL = 3


def _fail(message: str, code: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return code


def generate_outdir(spec_path: Path, outdir: Path, *, derive_only: bool = False,
                    tune_budget: float = 120.0, retune: bool = False, log=None,
                    on_progress=None) -> None:
    """Derivation (and code generation) of one vehicle into ``outdir``, with the spec file as
    given (SPEC_FILE, for nhmpc-sim --plant-param); raises SpecError.
    Weights the spec omits are tuned first (study/tuning.py, at most ``tune_budget`` s, cached;
    ``retune``: a new search even if the cache holds one; ``on_progress``: the tuner's
    progress callback, study.tuning.Progress)."""
    from .derive.design import derive, with_tuned_weights
    from .emit.report import design_json, report_markdown

    spec = load_spec(spec_path)
    spec_text = Path(spec_path).read_bytes()     # kept in OUTDIR as given (SPEC_FILE)
    design = derive(spec)
    # the stage functions, built once: the weights enter them only as run-time parameters
    # (p = [d; rho; q; r]), so the tuner's trial controller and the final one share them
    funcs = None
    if not derive_only:
        from .emit.ocp import stage_functions
        # the extended system for a spec with `actuators:` (issue 36), else the spec itself
        funcs = stage_functions(design.controller_spec, design.cost)
    if spec.cost.auto_weights and spec.cost.type == "tailored" and not derive_only \
            and tune_budget > 0:
        from .study.tuning import tune_weights
        if log:
            log(f"cost weights omitted: tuning them (at most {tune_budget:g} s; cached by spec hash"
                + ("; --retune: a new search" if retune else "") + ")")
        tuning = tune_weights(spec, design.cost, budget=tune_budget, retune=retune, funcs=funcs,
                              on_progress=on_progress)
        design = with_tuned_weights(design, tuning)
        if log:
            fmt = lambda v: ", ".join(f"{x:.3g}" for x in v)  # noqa: E731
            log(f"weights q = ({fmt(tuning.state_weights)}), r = ({fmt(tuning.input_weights)}): "
                f"worst contraction {tuning.worst_contraction:.3f} per step, "
                + ("from the cache" if tuning.cached else
                   f"{tuning.evaluations} candidates in {tuning.seconds:.0f} s")
                + (f"; the search was cut by --tune-budget {tuning.budget:g} {tuning.cut_note}"
                   + (" (cached as cut: --retune searches again)" if tuning.cached else "")
                   if tuning.cut else "")
                + ("" if tuning.validated else "; WARNING: " +
                   _unvalidated(tuning, design.controller_spec)))
    spec = design.spec

    def write(tmp: Path) -> None:
        (tmp / SPEC_FILE).write_bytes(spec_text)
        (tmp / "design.json").write_text(design_json(design), encoding="utf-8")
        (tmp / "report.md").write_text(report_markdown(design), encoding="utf-8")
        if not derive_only:
            from .emit.codegen import generate
            generate(design.controller_spec, design.cost, tmp, funcs=funcs)

    write_outdir(outdir, write)


def progress_text(p) -> str:
    """The tuner's progress line for a study.tuning.Progress ``p``."""
    where = {"build": "building the trial controller",
             "search": f"generation {p.done} of {p.total}",
             "validation": f"validated {p.done} of {p.total} candidates",
             "wider": f"wider search, {p.done} candidate{'s' if p.done != 1 else ''}"}[p.stage]
    best = "" if p.best is None else f", best contraction {p.best:.3f} per step"
    return f"tuning weights: {where}{best}, {p.seconds_left:.0f} s left"


class _ProgressLine:
    """nhmpc-gen's progress line for the tuner on a terminal (stderr, cleared when done), like
    nhmpc-sim's: ``callback`` is None when stderr is not a terminal, so nothing is printed."""

    def __init__(self):
        self._bar = None
        self.callback = self._show if sys.stderr.isatty() else None

    def _show(self, p) -> None:
        if self._bar is None:
            from tqdm import tqdm
            self._bar = tqdm(total=None, bar_format="{desc}", leave=False, file=sys.stderr)
        self._bar.set_description_str(progress_text(p))

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _unvalidated(tuning, spec) -> str:
    """Which validation starts of the tuned weights do not park, by how much, what to set."""
    from .study.tuning import failed_starts_text
    return failed_starts_text(tuning, spec)


def schema_text() -> str:
    """The JSON Schema of a vehicle YAML, as shipped in nhmpc_codegen/vehicle.schema.json."""
    import json

    from .derive.spec_model import json_schema
    return json.dumps(json_schema(), indent=2) + "\n"


def gen_main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="nhmpc-gen",
        description="Derive the tailored MPC cost of a driftless vehicle (privileged coordinates, "
                    "nilpotent approximation) and generate its C controller.")
    parser.add_argument("spec", type=Path, nargs="?", help="vehicle YAML file")
    parser.add_argument("-o", "--outdir", type=Path, help="output directory")
    parser.add_argument("--derive-only", action="store_true",
                        help="write design.json and report.md only, no C code")
    parser.add_argument("--tune-budget", type=float, default=120.0, metavar="SECONDS",
                        help="time limit for choosing the cost weights the spec omits "
                             "(default 120; 0: use the tuner's prior without tuning)")
    parser.add_argument("--retune", action="store_true",
                        help="tune the omitted cost weights again even if the tuner's cache "
                             "holds a result for this spec (and replace it)")
    parser.add_argument("--schema", action="store_true",
                        help="print the JSON Schema of the vehicle YAML and exit (for editors: "
                             "'# yaml-language-server: $schema=<file>')")
    args = parser.parse_args(argv)
    if args.schema:
        print(schema_text(), end="")
        return 0
    if args.spec is None or args.outdir is None:
        parser.error("the spec file and -o/--outdir are required (or --schema)")
    if not (math.isfinite(args.tune_budget) and args.tune_budget >= 0):
        return _fail("--tune-budget must be a number of seconds >= 0", EXIT_SPEC_ERROR)
    line = _ProgressLine()

    def log(message):
        line.close()        # the tuner's line goes before its result is printed
        print(message, flush=True)
    try:
        try:
            generate_outdir(args.spec, args.outdir, derive_only=args.derive_only,
                            tune_budget=args.tune_budget, retune=args.retune, log=log,
                            on_progress=line.callback)
        finally:
            line.close()    # before any error line
    except SpecError as exc:
        return _fail(str(exc), EXIT_SPEC_ERROR)
    except KeyboardInterrupt:
        return _fail("interrupted", 130)
    except Exception as exc:  # a failed internal check is our bug, not the user's
        return _fail(f"internal: {exc.__class__.__name__}: {exc} (this is a bug in nhmpc-codegen)",
                     EXIT_INTERNAL)
    print(f"wrote {args.outdir}")
    return 0


def sim_main(argv=None) -> int:
    from .run.sim import main
    return main(argv)


def study_main(argv=None) -> int:
    from .study.studies import main
    return main(argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(gen_main())
