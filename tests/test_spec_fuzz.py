"""Property-based: random and mutated specs only ever load or raise SpecError;
(derandomized: the same examples every run, so CI is deterministic; explore with
`pytest tests/test_spec_fuzz.py --hypothesis-seed=N`)
the CLI only ever succeeds or prints one `error: <path>: ...` line with exit 2."""
from __future__ import annotations

import copy
from pathlib import Path

import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from nhmpc_codegen.cli import gen_main
from nhmpc_codegen.derive.spec import SpecError, parse_expression, parse_spec, spec_from_dict

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
CAR = yaml.safe_load((EXAMPLES / "kinematic_car.yaml").read_text())

TOKENS = ["x", "y", "theta", "phi", "l", "k", "pi", "sin", "cos", "exp", "__import__", "os", ".",
          "(", ")", "[", "]", "+", "-", "*", "/", "**", "^", "0", "1", "2.5", "1e308", "'a'",
          "lambda", ":", ",", "__class__", "=", "not", "if", " "]

junk = st.recursive(
    st.none() | st.booleans() | st.integers(-10**20, 10**20) |
    st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20) |
    st.lists(st.sampled_from(TOKENS), max_size=12).map("".join),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=10)


def paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from paths(v, prefix + (i,))


def mutate(data, path, value, delete):
    data = copy.deepcopy(data)
    if not path:
        return value
    node = data
    for p in path[:-1]:
        node = node[p]
    if delete and isinstance(node, dict):
        node.pop(path[-1], None)
    else:
        node[path[-1]] = value
    return data


ALL_PATHS = list(paths(CAR))


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(ALL_PATHS), junk, st.booleans())
# found by this test: a parameter named "\n" put a newline into the error's field path
@example(path=("parameters",), value={"\n": None}, delete=False)
@example(path=("inputs",), value=["v", "tab\there"], delete=False)
def test_mutated_spec_loads_or_raises_spec_error(path, value, delete):
    data = mutate(CAR, path, value, delete)
    try:
        spec_from_dict(data)
    except SpecError as exc:
        assert exc.path and "\n" not in str(exc)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(st.sampled_from(TOKENS), max_size=15).map("".join))
def test_random_expression_parses_or_raises_spec_error(text):
    syms = {"x": 1, "theta": 2}
    try:
        parse_expression(text, {k: v for k, v in syms.items()}, "f")
    except SpecError as exc:
        assert exc.path == "f"


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.text(max_size=200))
def test_random_yaml_text_loads_or_raises_spec_error(text):
    try:
        parse_spec(text)
    except SpecError as exc:
        assert "\n" not in str(exc)


@settings(max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(st.sampled_from(ALL_PATHS), junk, st.booleans())
def test_cli_on_mutated_spec_succeeds_or_prints_one_error_line(tmp_path_factory, capsys, path, value, delete):
    tmp = tmp_path_factory.mktemp("fuzz")
    spec = tmp / "v.yaml"
    try:
        spec.write_text(yaml.safe_dump(mutate(CAR, path, value, delete)))
    except (yaml.YAMLError, ValueError):
        return
    out = tmp / "out"
    code = gen_main([str(spec), "-o", str(out), "--derive-only"])
    err = capsys.readouterr().err
    assert code in (0, 2), err
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and ": " in lines[0][7:], err
        assert not out.exists()
    else:
        assert (out / "design.json").exists()
