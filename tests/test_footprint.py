"""The vehicle's footprint (issue 34): host-side data that changes no generated C, placed in
the world as the drawing places the vehicle, clearance and overlap against obstacles."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _gen(tmp_path, name, data):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(yaml.safe_dump(data))
    out = tmp_path / name
    subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o", str(out)],
                   check=True, capture_output=True, text=True, timeout=300)
    return out


def test_footprint_changes_no_generated_c(tmp_path):
    """The car with and without its footprint: every C source and header, the Makefile and
    design.json byte for byte the same; controller.json differs only by the footprint."""
    car = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())
    assert "footprint" in car
    bare = {k: v for k, v in car.items() if k != "footprint"}
    a, b = _gen(tmp_path, "with", car), _gen(tmp_path, "without", bare)
    sources = sorted(p.name for p in a.iterdir() if p.suffix in (".c", ".h") or p.name == "Makefile")
    assert len(sources) >= 8
    assert sources == sorted(p.name for p in b.iterdir() if p.suffix in (".c", ".h")
                             or p.name == "Makefile")
    for name in sources + ["design.json"]:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ja, jb = (json.loads((d / "controller.json").read_text()) for d in (a, b))
    assert ja.pop("footprint") == {"body": [[-0.065, -0.07], [0.27, -0.07], [0.27, 0.07],
                                            [-0.065, 0.07]], "trailers": [], "margin": 0.01}
    assert ja == jb
