"""generated/ holds the committed output for the four examples; regenerating must
reproduce it byte for byte (deterministic output, and nobody forgot `make generated`)."""
from __future__ import annotations

from pathlib import Path

import pytest

from nhmpc_codegen.cli import generate_outdir

ROOT = Path(__file__).resolve().parent.parent
BUILD_PRODUCTS = {".o", ".a", ".so"}


def source_files(d: Path) -> dict:
    out = {}
    for p in sorted(d.rglob("*")):
        if p.is_file() and p.suffix not in BUILD_PRODUCTS and p.parent.name != "pic" \
                and not p.name.endswith("_demo"):
            out[str(p.relative_to(d))] = p.read_bytes()
    return out


def controller_files(d: Path) -> dict:
    """source_files without OUTDIR/spec.yaml, the input kept as given: two specs that differ
    only in how they say the same thing generate the same controller."""
    out = source_files(d)
    out.pop("spec.yaml", None)
    return out


@pytest.mark.parametrize("name", ["unicycle", "kinematic_car", "one_trailer", "two_trailers"])
def test_generated_is_up_to_date(tmp_path, name):
    committed = ROOT / "generated" / name
    assert committed.is_dir(), "run `make generated`"
    out = tmp_path / name
    generate_outdir(ROOT / "examples" / f"{name}.yaml", out)
    fresh, old = source_files(out), source_files(committed)
    assert sorted(fresh) == sorted(old), "file set differs: run `make generated`"
    for f in fresh:
        assert fresh[f] == old[f], f"generated/{name}/{f} is stale: run `make generated`"
