"""OUTDIR as a whole: written into a temporary directory beside it and moved into place only
when everything succeeded (nhmpc-gen's output, nhmpc-study's results)."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

# the vehicle YAML an OUTDIR was generated from, as given (nhmpc-gen writes it; nhmpc-sim and
# nhmpc-study build a --plant-param plant from it); tuned weights are in design.json, not here
SPEC_FILE = "spec.yaml"


def write_outdir(outdir: Path, write) -> None:
    """Run ``write(tmpdir)`` and move the result to ``outdir`` only if it succeeds
    (no partial output; an existing ``outdir`` stays untouched on failure)."""
    outdir = outdir.resolve()
    outdir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.tmp-", dir=outdir.parent))
    try:
        write(tmp)
        os.chmod(tmp, 0o755)
        old = None
        if outdir.exists():
            old = outdir.with_name(f".{outdir.name}.old-{os.getpid()}")
            os.rename(outdir, old)
        os.rename(tmp, outdir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
