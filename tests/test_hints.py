"""Hints that fit (issue 24, item 4): after a stall nhmpc-sim's advice depends on where the
weights came from -- the quadratic cost stalls by design (Lemma 1, with a witness), the
tuner's untuned prior says how to tune, hand-set weights can be left to the tuner -- instead
of one sentence for all of them."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import stall_advice

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_quadratic_stall_names_lemma_1_and_a_witness',
)

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
CAR = (ROOT / "examples" / "kinematic_car.yaml").read_text(encoding="utf-8")


def _run(cmd, **kw):
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, **kw)


def _generate(tmp_path, name, text, *extra):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(text.replace("name: kinematic_car", f"name: {name}"), encoding="utf-8")
    out = tmp_path / name
    r = _run([BIN / "nhmpc-gen", spec, "-o", out, *extra])
    assert r.returncode == 0, r.stderr
    r = _run(["make", "-s", "-C", out])
    assert r.returncode == 0, r.stdout + r.stderr
    return out


def test_quadratic_stall_names_lemma_1_and_a_witness(tmp_path):
    text = CAR.replace("type: tailored", "type: quadratic").replace(
        "state_weights: [1.0e-6, 1, 1, 1]", "state_weights: [1, 1, 1, 1]").replace(
        "input_weights: [1.0e-9, 1.0e-9]", "input_weights: [1, 1]")
    out = _generate(tmp_path, "quad_car", text)
    r = _run([BIN / "nhmpc-sim", out, "--x0", "0,0.2,0,0", "--duration", "15"])
    assert r.returncode == 0, r.stderr
    hint = [line for line in r.stdout.splitlines() if line.startswith("hint: ")]
    assert len(hint) == 1 and "stalls by design (Lemma 1" in hint[0], r.stdout
    assert "e.g. at (" in hint[0] and "omit them" not in hint[0], hint[0]


@pytest.mark.parametrize("source, words", [
    ("spec", "omit them and nhmpc-gen tunes them"),
    ("prior", "untuned prior weights"),
])
def test_advice_follows_where_the_weights_came_from(tmp_path, source, words):
    text = CAR
    extra = ()
    if source == "prior":     # weights omitted, not tuned: the tuner's prior
        text = "\n".join(line for line in CAR.splitlines() if "_weights" not in line) + "\n"
        extra = ("--tune-budget", "0")
    out = _generate(tmp_path, f"car_{source}", text, *extra)
    with Controller(out) as c:
        advice = stall_advice(c)
    assert words in advice, advice
