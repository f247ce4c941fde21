"""One place for each thing (issue 23): the vehicle's domain is derived once (design.derive)
and the stage functions are built once per nhmpc-gen run (the tuner's trial controller and the
final one share them).  Real SymPy, real CasADi, real generated files; no make (cheap)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.derive.spec import load_spec
from nhmpc_codegen.emit.codegen import generate
from nhmpc_codegen.emit.ocp import TranslationError, stage_functions

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
FIXTURES = Path(__file__).resolve().parent / "fixtures"


def _files(d: Path) -> dict:
    """Every file of an OUTDIR (board files under firmware/ too), by path relative to it."""
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_the_ocp_domain_is_the_derivation_s():
    spec = load_spec(FIXTURES / "rear_axle_car.yaml")      # tan(phi): singular at phi = +-pi/2
    des = derive(spec)
    assert des.cost.domain is des.domain and des.tailored.domain is des.domain
    assert des.domain.conditions == ("cos(phi) != 0",)
    f = {g.name()[len(spec.name) + 1:]: g for g in stage_functions(spec, des.cost)}
    for phi in (0.3, -1.2, 1.5):
        margin = float(f["domain"](np.array([0.1, -0.2, 0.05, phi])))
        assert margin == pytest.approx(abs(math.cos(phi)), rel=1e-15)
    with pytest.raises(TranslationError, match="no vehicle domain"):
        stage_functions(spec, dataclasses.replace(des.cost, domain=None))


def test_prebuilt_stage_functions_give_the_same_controller(tmp_path):
    """What nhmpc-gen does when it tunes: the stage functions are built with the spec's prior
    weights, a riccati trial controller is generated from them, the weights change; the final
    controller generated from the same functions is byte-identical to one generated afresh."""
    spec = load_spec(EXAMPLES / "unicycle.yaml")
    des = derive(spec)
    funcs = stage_functions(spec, des.cost)
    trial = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend="riccati"))
    assert generate(trial, des.cost, tmp_path / "trial", funcs=funcs) is funcs
    q, r = (2.5e-3, 0.5, 1.0), (3e-7, 3e-7)
    final_spec = dataclasses.replace(spec, solver=dataclasses.replace(spec.solver, backend="ipopt"),
                                     cost=dataclasses.replace(spec.cost, state_weights=q, input_weights=r))
    final_cost = dataclasses.replace(des.cost, state_weights=q, input_weights=r)
    generate(final_spec, final_cost, tmp_path / "reused", funcs=funcs)
    generate(final_spec, final_cost, tmp_path / "fresh")
    reused, fresh = _files(tmp_path / "reused"), _files(tmp_path / "fresh")
    assert reused == fresh
    # the weights are in the generated defaults (unicycle.c), not in the stage functions; the
    # trial's (riccati) functions differ from the final's (ipopt) only by taking sin, cos, ...
    # from nh_math.h (issue 22: the ipopt backend keeps the C library's)
    trial_funcs = _files(tmp_path / "trial")["unicycle_funcs.c"]
    assert b'#include "nh_math.h"\n' in trial_funcs and b"nh_math.h" not in fresh["unicycle_funcs.c"]
    assert b"3e-07" in fresh["unicycle.c"]
    assert trial_funcs.replace(b'#include "nh_math.h"\n', b"", 1) == fresh["unicycle_funcs.c"]
    other = load_spec(EXAMPLES / "kinematic_car.yaml")
    with pytest.raises(ValueError, match="not kinematic_car's"):
        generate(other, derive(other).cost, tmp_path / "wrong", funcs=funcs)
