"""The published JSON Schema of the vehicle YAML (nhmpc-gen --schema, shipped as
nhmpc_codegen/vehicle.schema.json): valid JSON Schema, every example validates, the
structural bad specs do not."""
from __future__ import annotations

import json
import subprocess
import sys
from importlib.resources import files
from pathlib import Path

import jsonschema
import pytest
import yaml

from test_spec_errors import CASES, car_with

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
# the bad-spec fixtures of test_spec_errors.py whose problem is the structure (the others
# need the derivation or the other fields: unknown symbols, lengths, bounds order, ...)
STRUCTURAL = ("sampling_time", "missing", "unknown_field", "c_keyword", "weights",
              "footprint_vertices", "footprint_margin")
MORE_STRUCTURAL = {
    "horizon_text": car_with(mpc={"horizon": "60"}),
    "cost_type": car_with(cost={"type": "cubic"}),
    "backend": car_with(solver={"backend": "osqp"}),
    "states_not_list": car_with(states="x, y"),
    "bound_pair": car_with(input_bounds={"v": [-1, 0, 1], "omega": [-1, 1]}),
    "nested_unknown": car_with(drawing={"position": ["x", "y"], "colour": "red"}),
    "expression_type": car_with(vector_fields__omega=[0, 0, 0, True]),
}


@pytest.fixture(scope="module")
def schema():
    out = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", "--schema"],
                         capture_output=True, text=True, check=True).stdout
    shipped = files("nhmpc_codegen").joinpath("vehicle.schema.json").read_text(encoding="utf-8")
    assert out == shipped, "vehicle.schema.json is stale: run make generated"
    s = json.loads(out)
    jsonschema.Draft202012Validator.check_schema(s)
    return s


@pytest.mark.parametrize("example", sorted(p.name for p in EXAMPLES.glob("*.yaml")))
def test_examples_validate(schema, example):
    jsonschema.validate(yaml.safe_load((EXAMPLES / example).read_text()), schema,
                        cls=jsonschema.Draft202012Validator)


@pytest.mark.parametrize("case", STRUCTURAL)
def test_structural_bad_specs_fail(schema, case):
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(yaml.safe_load(CASES[case][0]), schema,
                            cls=jsonschema.Draft202012Validator)


@pytest.mark.parametrize("case", sorted(MORE_STRUCTURAL))
def test_more_structural_bad_specs_fail_schema_and_generator(schema, case, tmp_path):
    data = yaml.safe_load(MORE_STRUCTURAL[case])
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(data, schema, cls=jsonschema.Draft202012Validator)
    spec = tmp_path / "v.yaml"
    spec.write_text(MORE_STRUCTURAL[case])
    r = subprocess.run([sys.executable, "-m", "nhmpc_codegen.cli", str(spec), "-o",
                        str(tmp_path / "out"), "--derive-only"], capture_output=True, text=True)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith("error: ") and "Traceback" not in r.stderr
