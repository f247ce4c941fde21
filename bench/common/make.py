"""`make` in a generated OUTDIR, as the bench scripts run it."""
from __future__ import annotations

import os
import subprocess
from pathlib import Path


def make(outdir: Path, *args: str) -> str:
    """``make ARGS`` in ``outdir`` without the caller's make variables (a ``make bench``
    parent's MAKEFLAGS would leak its -j and flags into the generated Makefile).  Exits with
    make's output when it fails; returns that output (stdout + stderr) otherwise."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", *args], cwd=outdir, capture_output=True, text=True, env=env)
    if r.returncode:
        raise SystemExit(r.stdout + r.stderr)
    return r.stdout + r.stderr
