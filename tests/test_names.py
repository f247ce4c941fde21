"""Any identifier names a state, input or parameter (issue 24, item 3): the names kinematics
texts use ('beta', 'I', 'E', 'gamma', 'lambda', 'Q', ...) are plain symbols, never SymPy's
constants or Python's keywords; only the expression language's own words stay reserved, and
the message says so.  The car renamed this way is the car: same derivation, same C, parks
like the paper's car (Sec. 5, eq:kinematic_car)."""
from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from nhmpc_codegen.cli import generate_outdir
from nhmpc_codegen.derive.expressions import SpecError, parse_expression
from nhmpc_codegen.derive.spec import parse_spec
from nhmpc_codegen.run.controller import Controller
from nhmpc_codegen.run.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
CAR = ROOT / "examples" / "kinematic_car.yaml"
# the car's names -> names SymPy or Python would read as something else
RENAME = {"x": "lambda", "theta": "beta", "phi": "I", "l": "E", "omega": "Q"}


def renamed_car(name: str = "car_names") -> str:
    text = CAR.read_text(encoding="utf-8").replace("name: kinematic_car", f"name: {name}")
    for old, new in RENAME.items():
        text = re.sub(rf"\b{old}\b", new, text)
    return text


def test_sympy_and_python_words_are_plain_symbols():
    import sympy as sp
    syms = {n: sp.Symbol(n, real=True) for n in ("I", "E", "beta", "gamma", "lambda", "S", "N",
                                                   "O", "zeta", "in")}
    e = parse_expression("sin(beta)*I + E**2 - lambda/gamma + S*N*O*zeta + in", syms, "f")
    assert e.free_symbols == set(syms.values())
    assert e.subs({s: 1 for s in syms.values()}) == sp.sin(1) + 1 - 1 + 1 + 1


@pytest.mark.parametrize("word", ["sin", "pi", "sqrt"])
def test_only_the_expression_language_is_reserved(word):
    doc = yaml.safe_load(CAR.read_text(encoding="utf-8"))
    doc["states"][2] = word
    with pytest.raises(SpecError) as exc:
        parse_spec(yaml.safe_dump(doc))
    msg = str(exc.value)
    assert msg.startswith("states[2]: ") and "word of the expression language" in msg, msg


def test_a_car_named_with_beta_I_E_lambda_generates_builds_and_parks(tmp_path):
    spec_file = tmp_path / "car_names.yaml"
    spec_file.write_text(renamed_car(), encoding="utf-8")
    out = tmp_path / "car_names"
    generate_outdir(spec_file, out)
    # the same CasADi functions as the car's: names are only names
    ours = (out / "car_names_funcs.c").read_text(encoding="utf-8").replace("car_names", "kinematic_car")
    ref = (ROOT / "generated" / "kinematic_car" / "kinematic_car_funcs.c").read_text(encoding="utf-8")
    assert ours == ref
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    r = subprocess.run(["make", "-j2"], cwd=out, capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    with Controller(out, max_time=10.0) as c:
        res = simulate(c, [0, 0.2, 0, 0], 15.0)
    xf = res["x"][-1]
    # the paper's car end state (tests/test_closed_loop.py: |y| <= 1e-6, |theta| <= 0.01 deg)
    assert abs(xf[1]) <= 1e-6 and abs(xf[2]) <= 0.01 * math.pi / 180, xf
    # the user's names in the CSV and the summary of nhmpc-sim
    csv = tmp_path / "run.csv"
    proc = subprocess.run([str(Path(sys.executable).parent / "nhmpc-sim"), str(out), "--x0",
                           "0,0.2,0,0", "--duration", "2", "--csv", str(csv)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert csv.read_text(encoding="utf-8").splitlines()[0].startswith("t,lambda,y,beta,I,v,Q,")
    assert re.search(r"^\s+beta\s", proc.stdout, re.M), proc.stdout
