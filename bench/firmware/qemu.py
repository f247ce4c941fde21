"""`make bench`'s firmware section (issue 22): each scenario's example (riccati backend) built
with `make firmware` and run under qemu-system-arm -M mps2-an500 -icount shift=0, the same
closed loop as the host demo.  Instructions per step (median, p95, max and its iterations;
<name>_prepare's cold first solve apart), flash and RAM, and the same loop with a warm
iteration cap (bench/firmware/README.md, "A warm iteration cap").  Skipped with a reason where qemu
or the cross toolchain is missing."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
WARM_CAP = 20          # tests/test_firmware.py's cap: (75 M - 2 M) / 3.3 M per iteration, less a margin
# issue 35: the per-step budget (max_iter, shared by every sub-solve of a step) that keeps
# every step of each seed loop within STEP_GOAL instructions (-O3; bench/firmware/README.md)
STEP_BUDGET = {"unicycle": 20, "kinematic_car": 10, "one_trailer": 10, "two_trailers": 4}
STEP_GOAL = 15e6
PART_HZ = 600e6        # the part: 600 MHz, one instruction per cycle


def missing() -> str | None:
    """None when the firmware can be built and run here, else why not."""
    for tool in ("qemu-system-arm", "arm-none-eabi-gcc", "arm-none-eabi-size"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (.ci/run installs it)"
    return None


def _steps(rows, head) -> dict:
    ins = [int(r[-1]) for r in rows]
    its = [int(r[head.index("iterations")]) for r in rows]
    order = sorted(ins)
    k = max(range(len(ins)), key=lambda i: ins[i])
    return {"median": order[len(order) // 2], "p95": order[min(len(order) - 1, int(0.95 * len(order) + 0.5) - 1)],
            "max": ins[k], "max_iterations": its[k], "steps": len(ins)}


def measure(name: str, x0, duration: float, out: Path) -> dict:
    from nhmpc_codegen.cli import generate_outdir
    from nhmpc_codegen.run.board import board_report, elf_sections, flash_ram, read_csv, run_firmware
    out = out / f"{name}_firmware"
    shutil.rmtree(out, ignore_errors=True)         # this tree's generator and runtime, always
    generate_outdir(ROOT / "examples" / f"{name}.yaml", out)
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    subprocess.run(["make", "-s", "-j2", "firmware"], cwd=out, check=True, env=env,
                   capture_output=True)
    elf = out / f"{name}_firmware.elf"
    steps = int(round(duration / 0.25))
    x = ",".join(repr(float(v)) for v in x0)
    res = {}
    runs = [("uncut", []), ("capped", ["--max-iter", str(WARM_CAP)])]
    if name in STEP_BUDGET:
        runs.append(("budget", ["--max-iter", str(STEP_BUDGET[name])]))
    for key, extra in runs:
        fw = run_firmware(elf, ["--max-time", "10", *extra, x, str(steps)])
        if fw.returncode != 0:
            raise RuntimeError(f"{name} firmware exited {fw.returncode}: {fw.stderr[-500:]}")
        head, rows = read_csv(fw.stdout)
        res[key] = _steps(rows, head)
        if key == "uncut":
            rep = board_report(fw.stderr)
            flash, ram = flash_ram(elf_sections(elf), rep)
            res.update(prepare=rep["prepare"], flash=flash, ram=ram, work=rep["work"],
                       stack=rep["stack"], stack_used=rep["stack_used"], heap=rep["heap"])
    return res


def render(fw: dict) -> list:
    """The section's lines (fw: name -> measure(), or {"skipped": reason})."""
    L = ["## 5. On the microcontroller: Cortex-M7 firmware under qemu (issue 22)", ""]
    if "skipped" in fw:
        return L + ["| firmware | not measured |", "|---|---|", f"| every example | {fw['skipped']} |", ""]
    L += ["| scenario (steps) | first solve (`prepare`) | median | p95 | max (its iterations) | max at 600 MHz | "
          f"capped: max (iterations) | flash | RAM (work + stack + heap + data/bss) | every step ≤ 75 M: uncut / capped | "
          f"per-step budget (issue 35): max_iter, max (iterations), median, ≤ {STEP_GOAL / 1e6:g} M |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    M = lambda v: f"{v / 1e6:.2f} M"  # noqa: E731
    for name, r in fw.items():
        u, c = r["uncut"], r["capped"]
        L.append(f"| {name} ({u['steps']}) | {M(r['prepare'])} | {M(u['median'])} | {M(u['p95'])} | "
                 f"{M(u['max'])} ({u['max_iterations']}) | {u['max'] / PART_HZ * 1e3:.1f} ms of 250 | "
                 f"{M(c['max'])} ({c['max_iterations']}) | {r['flash'] / 1024:.0f} KiB | "
                 f"{r['ram'] / 1024:.0f} KiB | {'yes' if u['max'] <= 75e6 else 'no'} / "
                 f"{'yes' if c['max'] <= 75e6 else 'no'} | "
                 + (f"{STEP_BUDGET[name]}, {M(r['budget']['max'])} ({r['budget']['max_iterations']}), "
                    f"{M(r['budget']['median'])}, {'yes' if r['budget']['max'] <= STEP_GOAL else 'no'} |"
                    if "budget" in r else "— |"))
    return L + [""]
