"""The controller on the microcontroller (issue 22): `make firmware` builds <name>_firmware.elf
for the Cortex-M7 of the Arm MPS2 AN500 board, and qemu-system-arm -M mps2-an500 runs the
demo's closed loop on it, with the instructions of every step (-icount shift=0: 1 ns of the
board's clock per instruction).  Real arm-none-eabi-gcc, real qemu; skipped where they are
missing (.ci/run installs them).

What is compared with the host demo: every row, every state and input, to 1e-6 (the issue's
criterion) and in fact bit for bit (the CSV prints 17 digits).  Both builds do the same IEEE
arithmetic (C99, no contraction, the same code) and, since c_runtime/nh_math.h, the same
elementary functions: the runtime and the CasADi stage functions no longer call the C
library's sin/cos/exp/log/pow, whose last bits differ between newlib and glibc (and between
glibc's FMA and non-FMA code paths on x86).  Before, the closed loop amplified those last-bit
differences (the solves stop at the acceptable level, so a solve could take one iteration more
or less) and the rows parted after 12.25 s (car) and 0.75 s (two trailers); bench/firmware/README.md.
The same holds for the host against itself on glibc's non-FMA path
(test_host_demo_is_the_same_on_glibcs_fma_and_non_fma_paths).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from nhmpc_codegen.cli import generate_outdir
from nhmpc_codegen.run.board import (board_report, elf_sections, flash_ram, qemu_command,
                                     read_csv)

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_firmware_is_a_warning_free_arm_elf_with_exit_codes[unicycle]',
    'test_firmware_runs_the_host_demos_closed_loop[unicycle]',
    'test_firmware_counts_instructions[unicycle]',
    'test_every_step_within_the_issues_instruction_budget[unicycle]',
    'test_the_deadline_keeps_every_step_within_the_budget_on_the_board[unicycle]',
    'test_an_iteration_cap_keeps_every_step_within_the_budget_with_the_hosts_bits[unicycle]',
    'test_the_per_step_budget_keeps_every_step_within_15_M_instructions[unicycle]',
    'test_firmware_memory_fits[unicycle]',
    'test_host_demo_is_the_same_on_glibcs_fma_and_non_fma_paths[unicycle]',
    'test_ipopt_outdir_refuses_firmware',
)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
QEMU = shutil.which("qemu-system-arm")
ARM_GCC = shutil.which("arm-none-eabi-gcc")
NEWLIB = Path("/usr/lib/arm-none-eabi/newlib")

STEPS = 60                      # 15 s of 0.25 s
MAX_TIME = "10"                 # s per solve on both: no deadline cuts a solve
# x0, the steps over which firmware and host agree to 1e-6 (all: the same bits, nh_math.h),
# the final distance to the setpoint both must reach
CASES = {
    "unicycle": ("0,0,0", STEPS, 1e-3),
    "kinematic_car": ("0,0.2,0,0", STEPS, 1e-4),
    "two_trailers": ("-0.4,0.2,0,0,0", STEPS, 2e-2),
}
NON_FMA = "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"     # glibc's code path for an x86 CPU without FMA
STEP_LIMIT = 75e6               # instructions per step (issue 22)
REAL_TIME = 0.25 * 600e6        # the sampling time at 600 MHz, one instruction per cycle
FLASH_LIMIT = 1 << 20           # two trailers: text + data
RAM_LIMIT = 512 << 10           # two trailers: data + bss + stack + work + heap

needs_arm = pytest.mark.skipif(
    QEMU is None or ARM_GCC is None or not NEWLIB.is_dir(),
    reason="qemu-system-arm, arm-none-eabi-gcc or newlib missing (apt-get install "
           "qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi; .ci/run installs them)")


def _env():
    return {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}


def _args(name: str) -> list:
    return ["--max-time", MAX_TIME, CASES[name][0], str(STEPS)]


@pytest.fixture(scope="module", params=sorted(CASES))
def host_build(request, tmp_path_factory):
    """OUTDIR with the host demo built, and its closed loop."""
    name = request.param
    out = tmp_path_factory.mktemp(name)
    generate_outdir(EXAMPLES / f"{name}.yaml", out)
    r = subprocess.run(["make", "-j2", f"{name}_demo"], cwd=out, capture_output=True,
                       text=True, env=_env())
    assert r.returncode == 0, r.stdout + r.stderr
    host = subprocess.run([str(out / f"{name}_demo"), *_args(name)], capture_output=True,
                          text=True, timeout=300)
    assert host.returncode == 0, host.stderr
    return dict(name=name, out=out, build_log=r.stdout + r.stderr, host=host)


@pytest.fixture(scope="module")
def run(host_build):
    name, out, host = host_build["name"], host_build["out"], host_build["host"]
    r = subprocess.run(["make", "-j2", "firmware"], cwd=out, capture_output=True, text=True,
                       env=_env())
    assert r.returncode == 0, r.stdout + r.stderr
    build_log = host_build["build_log"] + r.stdout + r.stderr
    args = _args(name)
    elf = out / f"{name}_firmware.elf"
    fw = subprocess.run(qemu_command(elf, args), capture_output=True, text=True, timeout=900)
    return dict(name=name, out=out, elf=elf, build_log=build_log, host=host, fw=fw)


@needs_arm
def test_firmware_is_a_warning_free_arm_elf_with_exit_codes(run):
    assert "warning" not in run["build_log"].lower(), run["build_log"]
    head = run["elf"].read_bytes()[:20]
    assert head[:4] == b"\x7fELF" and head[4] == 1                  # 32-bit ELF
    assert int.from_bytes(head[18:20], "little") == 40              # EM_ARM
    if shutil.which("file"):
        info = subprocess.run(["file", str(run["elf"])], capture_output=True, text=True).stdout
        assert "ELF 32-bit" in info and "ARM" in info, info
    # the demo's argument errors reach the host through semihosting: the message on stderr
    # and exit code 2
    r = subprocess.run(qemu_command(run["elf"], ["0,0.1"]), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "error: expected x0 and steps" in r.stderr, r.stderr


@needs_arm
def test_firmware_runs_the_host_demos_closed_loop(run):
    name, fw, host = run["name"], run["fw"], run["host"]
    _, agree_steps, parked = CASES[name]
    assert fw.returncode == 0, (fw.returncode, fw.stdout[-2000:], fw.stderr[-2000:])
    h_head, h_rows = read_csv(host.stdout)
    f_head, f_rows = read_csv(fw.stdout)
    assert f_head == h_head + ["instructions"]
    assert len(f_rows) == len(h_rows) == STEPS
    meta = json.loads((run["out"] / "controller.json").read_text())
    nx, d = len(meta["states"]), meta["setpoint"]
    n = len(h_head) - 5                                              # states and inputs
    dev = [max(abs(float(a) - float(b)) for a, b in zip(hr[1:1 + n], fr[1:1 + n]))
           for hr, fr in zip(h_rows, f_rows)]
    assert [hr[0] for hr in h_rows] == [fr[0] for fr in f_rows]      # t
    assert agree_steps == STEPS and max(dev[:agree_steps]) <= 1e-6, dev     # the issue's 1e-6
    # and the same bits: states, inputs, value, iterations, status (all but solve_ms)
    ms = h_head.index("solve_ms")
    assert [hr[:ms] + hr[ms + 1:] for hr in h_rows] == \
        [fr[:ms] + fr[ms + 1:len(h_head)] for fr in f_rows]
    for rows in (h_rows, f_rows):
        assert all(int(r[len(h_head) - 1]) in (0, 1) for r in rows)  # ok / acceptable
        last = [float(v) - di for v, di in zip(rows[-1][1:1 + nx], d)]
        assert max(abs(v) for v in last) <= parked, last             # parked


@needs_arm
def test_firmware_counts_instructions(run):
    _, f_rows = read_csv(run["fw"].stdout)
    rep = board_report(run["fw"].stderr)
    # the 40-instructions-per-tick conversion on a loop of known length (+ the readings)
    assert 0 <= rep["calibration"] - rep["calibration_loop"] <= 80, rep
    instr = [int(r[-1]) for r in f_rows]
    assert all(i > 0 and i % 40 == 0 for i in instr)
    # the runtime's clock (stats.solve_ms, 3 decimals) is the same board clock: 1e6 / ms
    for r in f_rows:
        assert abs(float(r[-4]) * 1e6 - int(r[-1])) <= 1000, r
    if run["name"] != "two_trailers":
        # the two trailers' worst step (44 iterations at t = 1.5 s, 135 M) does not fit: a
        # draw of the closed loop's sensitivity, not of the build (the glibc host build, x0
        # moved by one ulp, has worst steps of 29 to 63 iterations); bench/firmware/README.md
        assert max(instr) <= REAL_TIME, (max(instr), instr)
    assert 0 < rep["prepare"], rep


@needs_arm
def test_every_step_within_the_issues_instruction_budget(run, request):
    """<= 75 M instructions per step, the first included (the cold first solve is
    <name>_prepare's, before the loop).  Not met by the two trailers: a solve of 44
    iterations (~3 M per iteration; most of it the derivatives) takes 135 M;
    bench/firmware/README.md."""
    if run["name"] == "two_trailers":
        request.applymarker(pytest.mark.xfail(
            strict=True, reason="two trailers: one 44-iteration step takes 135 M instructions "
                                "(bench/firmware/README.md); the budget holds up to ~25 iterations"))
    _, f_rows = read_csv(run["fw"].stdout)
    instr = [int(r[-1]) for r in f_rows]
    assert max(instr) <= STEP_LIMIT, (max(instr), instr)


@needs_arm
def test_the_deadline_keeps_every_step_within_the_budget_on_the_board(run):
    """What an engineer does on the part: set max_time to the budget.  On the board the
    runtime's clock counts instructions (1 ns each), so --max-time 0.07 is a deadline of 70 M
    instructions; the anytime rule returns the cut solve's iterate.  With --budget 0 (no
    <name>_prepare: the first loop step is the cold solve) every step, the first included,
    stays within the issue's 75 M (the deadline is checked between iterations, one iteration
    is <= ~2.8 M), and the loop still parks: to the case's final distance, and the two
    trailers (whose uncut worst step takes 100 M) to the paper's end state (test_closed_loop's
    thresholds on y, theta1, theta2 at 15 s) at the last row, 14.75 s."""
    name = run["name"]
    x0, _, parked = CASES[name]
    fw = subprocess.run(qemu_command(run["elf"], ["--max-time", "0.07", "--budget", "0", x0,
                                              str(STEPS)]),
                        capture_output=True, text=True, timeout=900)
    assert fw.returncode == 0, (fw.returncode, fw.stderr[-2000:])
    head, rows = read_csv(fw.stdout)
    instr = [int(r[-1]) for r in rows]
    assert max(instr) <= STEP_LIMIT, (max(instr), instr)
    meta = json.loads((run["out"] / "controller.json").read_text())
    last = dict(zip(head, map(float, rows[-1])))
    dev = [abs(last[s] - d) for s, d in zip(meta["states"], meta["setpoint"])]
    if name != "two_trailers":
        assert max(dev) <= parked, (dev, parked)
    else:   # the paper's thresholds (its x is still 2 cm off at 14.75 s without a prepare)
        status = [int(r[head.index("status")]) for r in rows]
        assert instr[0] > 50e6 and 3 in status   # the cold first step and others were cut
        assert_paper_end_state(last)


def assert_paper_end_state(last):
    """The two trailers' end state at 15 s (test_closed_loop's thresholds, the paper's)."""
    deg = 3.141592653589793 / 180
    assert abs(last["y"]) <= 0.2e-3 and abs(last["theta1"]) <= 0.03 * deg \
        and abs(last["theta2"]) <= 0.002 * deg, last


def assert_loop_parked(run, head, rows, parked):
    """The loop's last row: the two trailers at the paper's end state, the others within
    their case's distance of the setpoint."""
    last = dict(zip(head, map(float, rows[-1])))
    if run["name"] == "two_trailers":
        assert_paper_end_state(last)
    else:
        meta = json.loads((run["out"] / "controller.json").read_text())
        dev = [abs(last[s] - d) for s, d in zip(meta["states"], meta["setpoint"])]
        assert max(dev) <= parked, (dev, parked)


def host_and_board(run, args):
    """The host demo and the firmware under qemu with the same arguments: both exit 0 and
    give the same rows bit for bit (every column but solve_ms); the board's (head, rows)."""
    name = run["name"]
    host = subprocess.run([str(run["out"] / f"{name}_demo"), *args], capture_output=True,
                          text=True, timeout=300)
    fw = subprocess.run(qemu_command(run["elf"], args), capture_output=True, text=True, timeout=900)
    assert host.returncode == 0 and fw.returncode == 0, (host.stderr, fw.stderr[-2000:])
    h_head, h_rows = read_csv(host.stdout)
    head, rows = read_csv(fw.stdout)
    ms = h_head.index("solve_ms")
    assert len(rows) == len(h_rows) == STEPS
    assert [hr[:ms] + hr[ms + 1:] for hr in h_rows] == \
        [fr[:ms] + fr[ms + 1:len(h_head)] for fr in rows]
    return head, rows


WARM_CAP = "20"   # warm iterations: (75 M - ~2 M of a warm start) / <= 3.3 M per iteration


@needs_arm
def test_an_iteration_cap_keeps_every_step_within_the_budget_with_the_hosts_bits(run):
    """The deterministic alternative to a deadline: --max-iter 20 caps every warm solve
    (<name>_prepare's cold solve keeps its own cap), so the board and the host cut the same
    solves at the same iterate.  The rows stay identical to the host demo's with the same cap
    and every step stays within the issue's 75 M instructions.  The two trailers (whose uncut
    worst step takes 135 M: test_every_step_within_the_issues_instruction_budget) still meet
    the paper's end state at 15 s (test_closed_loop's thresholds), the others park to their
    case's distance."""
    name = run["name"]
    x0, _, parked = CASES[name]
    args = ["--max-time", MAX_TIME, "--max-iter", WARM_CAP, x0, str(STEPS)]
    head, rows = host_and_board(run, args)
    iters = [int(r[head.index("iterations")]) for r in rows]
    status = [int(r[head.index("status")]) for r in rows]
    uncut = [int(r[head.index("iterations")]) for r in read_csv(run["fw"].stdout)[1]]
    if max(uncut) > int(WARM_CAP):                            # the car and the two trailers
        assert max(iters) == int(WARM_CAP) and 2 in status    # the cap did cut solves
    else:                                                     # the unicycle: nothing to cut
        assert iters == uncut and 2 not in status
    instr = [int(r[-1]) for r in rows]
    assert max(instr) <= STEP_LIMIT, (max(instr), instr)
    assert_loop_parked(run, head, rows, parked)


# issue 35: the per-step budget (max_iter, every sub-solve of a step together) that keeps every
# step of the seed loop within 15 M instructions on the M7 with the firmware's -O3
STEP_BUDGET = {"unicycle": "20", "kinematic_car": "10", "two_trailers": "4"}
STEP_GOAL = 15e6


@needs_arm
def test_the_per_step_budget_keeps_every_step_within_15_M_instructions(run):
    """Issue 35's goal for the seed loops: with its budget every step after prepare takes at
    most 15 M instructions on the board, the rows are the host demo's with the same budget
    bit for bit, the cut steps were continued (the loop parks: the two trailers meet the
    paper's end state at 15 s, test_closed_loop's thresholds; the others their case's
    distance)."""
    name = run["name"]
    x0, _, parked = CASES[name]
    args = ["--max-time", MAX_TIME, "--max-iter", STEP_BUDGET[name], x0, str(STEPS)]
    head, rows = host_and_board(run, args)
    iters = [int(r[head.index("iterations")]) for r in rows]
    assert max(iters) <= int(STEP_BUDGET[name])
    instr = [int(r[-1]) for r in rows]
    assert max(instr) <= STEP_GOAL, (max(instr), instr)
    if name == "two_trailers":
        assert 2 in [int(r[head.index("status")]) for r in rows]     # the budget did cut
    assert_loop_parked(run, head, rows, parked)


@needs_arm
def test_firmware_memory_fits(run):
    sec = elf_sections(run["elf"])
    rep = board_report(run["fw"].stderr)
    flash, ram = flash_ram(sec, rep)
    assert rep["stack_used"] < rep["stack"], rep                     # the paint survived
    assert rep["work"] > 0 and rep["heap"] > 0
    if run["name"] == "two_trailers":
        assert flash <= FLASH_LIMIT, sec
        assert ram <= RAM_LIMIT, (sec, rep)


def _has_fma() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return " fma" in flags and " avx2" in flags


@pytest.mark.skipif(not _has_fma(), reason="the CPU has no FMA/AVX2: glibc's FMA and "
                    "non-FMA code paths are the same path here")
def test_host_demo_is_the_same_on_glibcs_fma_and_non_fma_paths(host_build):
    """Same input, same bits, on any x86 CPU: the same host binary with glibc's code path for
    CPUs without FMA (GLIBC_TUNABLES) prints the same CSV but for solve_ms.  Before nh_math.h
    the car parted from itself by 3e-6 at 12.5 s and the two trailers by 4.5e-2 from 0.75 s."""
    name, host = host_build["name"], host_build["host"]
    env = dict(os.environ, GLIBC_TUNABLES=NON_FMA)
    other = subprocess.run([str(host_build["out"] / f"{name}_demo"), *_args(name)], env=env,
                           capture_output=True, text=True, timeout=300)
    assert other.returncode == 0, other.stderr
    head, rows = read_csv(host.stdout)
    o_head, o_rows = read_csv(other.stdout)
    ms = head.index("solve_ms")
    assert o_head == head and len(rows) == len(o_rows) == STEPS
    assert [r[:ms] + r[ms + 1:] for r in rows] == [r[:ms] + r[ms + 1:] for r in o_rows]


def test_ipopt_outdir_refuses_firmware(tmp_path):
    """Ipopt does not run bare metal: one clear line, a failing make, nothing built, and no
    board files in an ipopt OUTDIR."""
    import dataclasses
    from nhmpc_codegen.emit.codegen import generate
    from nhmpc_codegen.derive.design import derive
    from nhmpc_codegen.derive.spec import load_spec
    spec = load_spec(EXAMPLES / "unicycle.yaml")
    spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend="ipopt"))
    generate(spec, derive(spec).cost, tmp_path)
    assert not (tmp_path / "firmware").exists()
    r = subprocess.run(["make", "-s", "firmware"], cwd=tmp_path, capture_output=True, text=True,
                       env=_env())
    assert r.returncode != 0
    msg = [line for line in r.stderr.splitlines() if not line.startswith("make")]
    assert len(msg) == 1 and "riccati" in msg[0] and "Ipopt" in msg[0], r.stderr
    assert not list(tmp_path.glob("*.elf"))
