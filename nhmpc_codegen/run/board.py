"""The firmware of `make -C OUTDIR firmware` on the emulated board (issue 22).

``qemu-system-arm -M mps2-an500`` (a Cortex-M7 with 4 MiB of SRAM) runs
``OUTDIR/<name>_firmware.elf`` with semihosting: argv and the exit code, the demo's CSV on
stdout with an ``instructions`` column (``-icount shift=0``: the board's clock advances 1 ns per
instruction), and the board's report on stderr (the controller's block, the painted stack's
high-water mark, newlib's heap, the clock's calibration, the instructions of
``<name>_prepare``).  Used by tests/test_firmware.py and by `make bench`.
"""
from __future__ import annotations

import csv
import io
import re
import subprocess
from pathlib import Path

QEMU = "qemu-system-arm"
SIZE = "arm-none-eabi-size"
_REPORT = re.compile(r"# board mps2_an500: work_bytes (\d+) stack_used (\d+) stack_reserved (\d+) "
                     r"heap_bytes (\d+) calibration (\d+)/(\d+) instructions")
_PREPARE = re.compile(r"# prepare_instructions (\d+)")


def qemu_command(elf: Path, args, qemu: str = QEMU) -> list:
    """qemu-system-arm on the AN500 with semihosting: argv[0] (the ELF's stem) and ``args``,
    commas inside an argument doubled (qemu's option syntax)."""
    sh = ",".join(["enable=on", "target=native", f"arg={Path(elf).stem}"] +
                  ["arg=" + str(a).replace(",", ",,") for a in args])
    return [qemu, "-M", "mps2-an500", "-nographic", "-monitor", "none", "-icount", "shift=0",
            "-kernel", str(elf), "-semihosting-config", sh]


def read_csv(text: str):
    """The demo's CSV: (header, rows of strings)."""
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], rows[1:]


def board_report(stderr: str) -> dict:
    """The board's report at exit: work, stack_used, stack, heap, calibration,
    calibration_loop (bytes / instructions), and prepare (instructions, 0 without one)."""
    m = _REPORT.search(stderr)
    if m is None:
        raise ValueError("no '# board mps2_an500:' report on the firmware's stderr")
    keys = ("work", "stack_used", "stack", "heap", "calibration", "calibration_loop")
    rep = dict(zip(keys, map(int, m.groups())))
    p = _PREPARE.search(stderr)
    rep["prepare"] = int(p.group(1)) if p else 0
    return rep


def elf_sections(elf: Path, size: str = SIZE) -> dict:
    """Section name -> bytes, from ``arm-none-eabi-size -A``."""
    out = subprocess.run([size, "-A", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    return {p[0]: int(p[1]) for p in (line.split() for line in out.splitlines())
            if len(p) >= 3 and p[0].startswith(".") and p[1].isdigit()}


def flash_ram(sections: dict, report: dict) -> tuple:
    """Flash = .text + .ARM.exidx + .data (its load image); RAM = .data + .bss + the stack
    reserve + the controller's block + newlib's heap."""
    flash = sum(v for k, v in sections.items() if k in (".text", ".ARM.exidx", ".data"))
    ram = sections.get(".data", 0) + sections.get(".bss", 0) + report["stack"] + \
        report["work"] + report["heap"]
    return flash, ram


def run_firmware(elf: Path, args, timeout: float = 900) -> subprocess.CompletedProcess:
    """The firmware's closed loop under qemu (``args`` as for the host demo)."""
    return subprocess.run(qemu_command(elf, args), capture_output=True, text=True,
                          timeout=timeout)
