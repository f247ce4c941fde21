"""Issue 35, item 4: a single-precision build of the firmware for a Cortex-M4F, measured under
``qemu-system-arm -M mps2-an386 -icount shift=0``, against the shipped double build on the
Cortex-M7 (``-M mps2-an500``).  Measurement only: the product is not changed.

For each vehicle the script generates an OUTDIR (riccati backend, as shipped), builds the
shipped firmware (``make firmware``), then COPIES the OUTDIR and turns the copy into a float
build (``float_copy``, below; bench/firmware/float/README.md lists every change):

* every translation unit is compiled with ``-include nh_float.h`` (this folder): the system
  headers first, then ``#define double float`` and the C library's double functions mapped to
  their float versions (sin -> sinf, ...), DBL_EPSILON/MAX/MIN -> FLT_*;
* ``-fsingle-precision-constant -DNH_LIBM``, and the copy's ``nh_math.h`` replaced by a stub
  that includes <math.h> (newlib's float sinf/cosf/powf/logf instead of the deterministic
  double kernels);
* constants outside float's range changed by sed: 1e300 -> 1e38, 1e-300 -> 1e-37 (nh_riccati.c),
  the inertia correction's give-up 1e40 -> 1e30, NH_TINY_SCALE 1e-200 -> 1e-30, NH_TINY_RHO
  1e-50 -> 1e-30 (nhmpc_runtime.h);
* variant ``m4f_float`` (the float build proper) also sets the resolution floor's machine epsilon
  (nh_below_resolution, nhmpc_runtime.c) to FLT_EPSILON; variant ``m4f_float_f64floor`` keeps the
  double's 2.2e-16 there (the floor then never fires, and the solver sees float rounding).
* ``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16``; the board files are the
  AN500's, unchanged (the AN386 has the same memory map and CMSDK timer at 0x40000000 in qemu;
  the start-up calibration reads exactly 1 000 000 for the 1 000 000-instruction loop).

Each configuration is run twice; the script checks that stdout and stderr are identical.
Prints a Markdown table and writes the raw numbers as JSON (``--out``, default out/bench/float).

    .venv/bin/python -m bench.firmware.float.run [--only kinematic_car,two_trailers] [--out DIR]
        [--tols 1e-10,1e-5] [--double-tols 1e-3] [--steps N] [--select "max_iter=4"]
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
HERE = Path(__file__).resolve().parent
M7 = "-mcpu=cortex-m7 -mthumb -mfloat-abi=hard -mfpu=fpv5-d16"
M4F = "-mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16"
FLOAT_CFLAGS = ("-O3 -Wall -Wextra -std=c99 -fsingle-precision-constant -DNH_LIBM "
                f"-include {HERE / 'nh_float.h'}")
# the seed loops of the issue, the paper's end states, the double build's per-step budgets
# (bench/firmware/qemu.py STEP_BUDGET)
SCENARIOS = {
    "kinematic_car": dict(x0="0,0.2,0,0", steps=60, budget=10, paper=None),
    "two_trailers": dict(x0="-0.4,0.2,0,0,0", steps=60, budget=4,
                         paper={"y": 2e-4, "theta1": 5.2e-4, "theta2": 3.5e-5}),
}
SEDS = [  # (file, sed expression): constants beyond float's range
    ("nh_riccati.c", "s/1e300/1e38/g; s/1e-300/1e-37/g; s/delta > 1e40/delta > 1e30/"),
    ("nhmpc_runtime.h", "s/#define NH_TINY_SCALE 1e-200/#define NH_TINY_SCALE 1e-30/; "
                        "s/#define NH_TINY_RHO 1e-50 /#define NH_TINY_RHO 1e-30 /"),
]
SED_FLOOR = ("nhmpc_runtime.c", "s/const double eps = 2.220446049250313e-16;/const double eps = FLT_EPSILON;/")
NH_MATH_STUB = ("/* nh_math.h replaced for the float build (bench/firmware/float): the C library's\n"
                " * float functions (newlib sinf, cosf, ...) through nh_float.h */\n"
                "#ifndef NH_MATH_H\n#define NH_MATH_H\n#include <math.h>\n#endif\n")


def _make(outdir: Path, *args: str) -> None:
    from bench.common.make import make
    make(outdir, "-s", *args)


def float_copy(src: Path, dst: Path, floor: bool) -> None:
    """A float build's OUTDIR: a copy of ``src`` with the changes of the module docstring."""
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("fw", "*.elf", "*.o", "*.a", "*.so*", "*_demo"))
    for name, expr in SEDS + ([SED_FLOOR] if floor else []):
        before = (dst / name).read_text()
        subprocess.run(["sed", "-i", expr, str(dst / name)], check=True)
        if (dst / name).read_text() == before:
            raise SystemExit(f"sed '{expr}' changed nothing in {name}: the runtime moved")
    (dst / "nh_math.h").write_text(NH_MATH_STUB)


def build(outdir: Path, arch: str, cflags: str | None) -> Path:
    args = ["firmware", f"ARM_ARCH={arch}"] + ([f"ARM_CFLAGS={cflags}"] if cflags else [])
    _make(outdir, *args)
    return outdir / f"{outdir.name.split('__')[0]}_firmware.elf"


def run_qemu(machine: str, elf: Path, args) -> subprocess.CompletedProcess:
    sh = ",".join(["enable=on", "target=native", f"arg={elf.stem}"] +
                  ["arg=" + str(a).replace(",", ",,") for a in args])
    cmd = ["qemu-system-arm", "-M", machine, "-nographic", "-monitor", "none", "-icount", "shift=0",
           "-kernel", str(elf), "-semihosting-config", sh]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {r.returncode}: {r.stderr[-800:]}")
    return r


def summarise(stdout: str, stderr: str, elf: Path, paper) -> dict:
    from nhmpc_codegen.run.board import board_report, elf_sections, flash_ram, read_csv
    head, rows = read_csv(stdout)
    ins = [int(r[head.index("instructions")]) for r in rows]
    its = [int(r[head.index("iterations")]) for r in rows]
    st = [int(r[head.index("status")]) for r in rows]
    k = max(range(len(ins)), key=lambda i: ins[i])
    nx = head.index("value") - 1 - 2   # t, states, 2 inputs (both vehicles have nu = 2)
    names = head[1:1 + nx]
    last = rows[-1]
    final = {n: float(last[1 + i]) for i, n in enumerate(names)}
    rep = board_report(stderr)
    flash, ram = flash_ram(elf_sections(elf), rep)
    res = dict(median=statistics.median_low(ins), max=ins[k], max_iterations=its[k],
               iterations=sum(its), cut=sum(1 for s in st if s == 2),
               statuses={str(s): st.count(s) for s in sorted(set(st))},
               prepare=rep["prepare"], flash=flash, ram=ram, work=rep["work"],
               calibration=rep["calibration"], t_last=float(last[0]), final=final,
               max_abs_final=max(abs(v) for v in final.values()))
    # when every state stays within 1e-3 of d (here 0) from then on (None: never)
    held = None
    for i in range(len(rows) - 1, -1, -1):
        if max(abs(float(rows[i][1 + j])) for j in range(nx)) <= 1e-3:
            held = float(rows[i][0])
        else:
            break
    res["all_within_1e-3_from"] = held
    at15 = next((r for r in rows if abs(float(r[0]) - 14.75) < 1e-6), None)   # "at 15 s", as before
    if at15 is not None and at15 is not last:
        res["at_14.75"] = {n: float(at15[1 + i]) for i, n in enumerate(names)}
    if paper:
        res["paper_met"] = all(abs(final[n]) <= b for n, b in paper.items())
        if "at_14.75" in res:
            res["paper_met_at_14.75"] = all(abs(res["at_14.75"][n]) <= b for n, b in paper.items())
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default=",".join(SCENARIOS))
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench" / "float")
    ap.add_argument("--tols", default="1e-10,1e-5", help="the float builds' --tol values")
    ap.add_argument("--double-tols", default="", help="also run the double build at these --tol values")
    ap.add_argument("--steps", type=int, default=None, help="closed-loop steps (default: 60)")
    ap.add_argument("--select", default="", help="run only the configurations whose key contains this")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from nhmpc_codegen.cli import generate_outdir
    a.out.mkdir(parents=True, exist_ok=True)
    results = {}
    for name in a.only.split(","):
        sc = SCENARIOS[name]
        src = a.out / name
        shutil.rmtree(src, ignore_errors=True)
        generate_outdir(ROOT / "examples" / f"{name}.yaml", src)
        builds = {"m7_double": ("mps2-an500", build(src, M7, None))}
        for var, floor in (("m4f_float", True), ("m4f_float_f64floor", False)):
            dst = a.out / f"{name}__{var}"
            float_copy(src, dst, floor)
            builds[var] = ("mps2-an386", build(dst, M4F, FLOAT_CFLAGS))
        runs = [("m7_double", None, None), ("m7_double", None, sc["budget"])]
        for tol in filter(None, a.double_tols.split(",")):
            runs += [("m7_double", tol, sc["budget"]), ("m7_double", tol, None)]
        for tol in reversed(a.tols.split(",")):        # the cheap (loose) tolerance first
            for var in ("m4f_float", "m4f_float_f64floor"):
                runs += [(var, tol, sc["budget"]), (var, tol, None)]
        steps = a.steps or sc["steps"]
        for var, tol, cap in runs:
            key = f"{name} {var} tol={tol or 'spec'} max_iter={cap or 'spec'}" + \
                  (f" steps={steps}" if steps != sc["steps"] else "")
            if a.select not in key:
                continue
            machine, elf = builds[var]
            args = ["--max-time", "10"] + (["--tol", tol] if tol else []) + \
                   (["--max-iter", str(cap)] if cap else []) + [sc["x0"], str(steps)]
            r1 = run_qemu(machine, elf, args)
            r2 = run_qemu(machine, elf, args)
            res = summarise(r1.stdout, r1.stderr, elf, sc["paper"])
            res.update(identical=(r1.stdout == r2.stdout and r1.stderr == r2.stderr),
                       machine=machine, args=args)
            results[key] = res
            (a.out / (key.replace(" ", "_").replace("=", "-") + ".csv")).write_text(r1.stdout)
            print(key, json.dumps(res), flush=True)
            (a.out / "results.json").write_text(json.dumps(results, indent=1))
    M = lambda v: f"{v / 1e6:.2f} M"  # noqa: E731
    print("\n| run | identical twice | median | max (its iterations) | iterations | cut | "
          "final state at t_last | paper | flash | RAM |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for key, r in results.items():
        fin = ", ".join(f"{n} {v:.1e}" for n, v in r["final"].items())
        print(f"| {key} | {'yes' if r['identical'] else 'NO'} | {M(r['median'])} | {M(r['max'])} "
              f"({r['max_iterations']}) | {r['iterations']} | {r['cut']} | {fin} | "
              f"{r.get('paper_met', '-')} | {r['flash'] / 1024:.0f} KiB | {r['ram'] / 1024:.0f} KiB |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
