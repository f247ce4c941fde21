"""The README is the front door and docs/ the reference (issue 23, item 3): the generated parts
of docs/ are current, docs/spec.md names every field of `nhmpc-gen --schema`, the README is
short and links the five pages, and no relative link in README.md or docs/ is broken."""
from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = ("spec.md", "c-api.md", "embedding.md", "studies.md", "troubleshooting.md")
BIN = Path(sys.executable).parent


def _tool(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cli_schema() -> dict:
    r = subprocess.run([BIN / "nhmpc-gen", "--schema"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _field_paths(schema: dict) -> list:
    """Every field of the schema as docs/spec.md names it: "a", "a.b", "a[].b"."""
    defs = schema.get("$defs", {})

    def ref(s):
        for m in [s] + s.get("anyOf", []):
            if "$ref" in m:
                return m["$ref"].rsplit("/", 1)[1], ""
            if m.get("type") == "array" and "$ref" in m.get("items", {}):
                return m["items"]["$ref"].rsplit("/", 1)[1], "[]"
        return None, ""

    def walk(obj, prefix):
        for key, s in obj.get("properties", {}).items():
            path = f"{prefix}.{key}" if prefix else key
            yield path
            name, suffix = ref(s)
            if name:
                yield from walk(defs[name], path + suffix)
    return list(walk(schema, ""))


def _missing_fields(schema: dict, page: str) -> list:
    """The fields of ``schema`` that have no row (| `path` |) in ``page``."""
    return [p for p in _field_paths(schema) if f"| `{p}` |" not in page]


def test_spec_page_is_current():
    r = subprocess.run([sys.executable, ROOT / "tools" / "spec_doc.py"], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    assert r.stdout == (DOCS / "spec.md").read_text(encoding="utf-8"), \
        "docs/spec.md is stale: run `make docs`"


def test_spec_page_names_every_field_of_the_cli_schema():
    schema = _cli_schema()
    page = (DOCS / "spec.md").read_text(encoding="utf-8")
    top = list(schema["properties"])
    assert len(top) >= 13 and "vector_fields" in top and "solver" in top
    assert _missing_fields(schema, page) == []
    for field in top:
        assert f"| `{field}` |" in page, field
    assert "| `solver.backend` |" in page and "| `drawing.trailers[].length` |" in page


def test_a_field_the_page_lacks_is_found():
    """The check above fails when the schema gains a field (top-level or nested)."""
    schema = _cli_schema()
    page = (DOCS / "spec.md").read_text(encoding="utf-8")
    schema["properties"]["input_delay"] = {"type": "number", "default": 0}
    schema["$defs"]["SolverModel"]["properties"]["warm"] = {"type": "boolean"}
    assert sorted(_missing_fields(schema, page)) == ["input_delay", "solver.warm"]
    # and the script renders them, so `make docs` makes the page whole again
    rendered = _tool("spec_doc").Doc(schema).render()
    assert _missing_fields(schema, rendered) == []


def test_c_api_reference_is_current():
    api_doc = _tool("api_doc")
    page = (DOCS / "c-api.md").read_text(encoding="utf-8")
    assert api_doc.rewrite(page) == page, "docs/c-api.md's reference is stale: run `make docs`"
    from nhmpc_codegen.emit import interface
    for _, proto in interface.FUNCTIONS:
        fn = re.search(r"\{n\}_(\w+)\(", proto).group(1)
        assert f"<name>_{fn}(" in page, fn
    for c in interface.STATUSES:
        assert f"`<NAME>_STATUS_{c.name.upper()}`" in page
    for f in interface.STATS + interface.OPTIONS:
        assert f"| `{f.name}` |" in page
    assert "Anytime rule, for statuses 2..4" in page


def test_readme_is_a_front_door():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    lines = readme.count("\n") + (not readme.endswith("\n"))
    assert lines <= 220, lines
    for page in PAGES:
        assert (DOCS / page).is_file(), page
        assert f"](docs/{page})" in readme, f"README does not link docs/{page}"
    assert "make demo" in readme and "make test" in readme and "make check" in readme
    assert "suite-duration" in readme


def _strip_code(text: str) -> str:
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def _anchor(heading: str) -> str:
    text = heading.replace("`", "").strip().lower()
    return "".join(c for c in text if c.isalnum() or c in " -_").replace(" ", "-")


def _anchors(path: Path) -> set:
    text = re.sub(r"^```.*?^```", "", path.read_text(encoding="utf-8"), flags=re.S | re.M)
    return {_anchor(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.*)$", text, flags=re.M)}


@pytest.mark.parametrize("doc", ["README.md"] + [f"docs/{p}" for p in PAGES])
def test_relative_links_resolve(doc):
    path = ROOT / doc
    targets = re.findall(r"\]\(([^)\s]+)\)", _strip_code(path.read_text(encoding="utf-8")))
    assert targets, doc
    for target in targets:
        if re.match(r"^[a-z]+:", target):      # http:, https:, mailto:
            continue
        file, _, anchor = target.partition("#")
        dest = (path.parent / file).resolve() if file else path
        assert dest.is_relative_to(ROOT), f"{doc}: {target} points outside the repository"
        assert dest.exists(), f"{doc}: broken link {target}"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{doc}: no heading for {target}"


def test_no_tracked_file_refers_to_the_shared_folder_outside_the_repository():
    """The repository stands alone (issue 37): a clone has no "shared" folder beside it (where
    the paper's source once lay), so no tracked file may point there; the README cites the
    paper instead."""
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
                           ).stdout.decode().split("\0")
    assert len(files) > 100 and "README.md" in files        # the listing was read
    outside = "../" + "shared"                               # not the string itself: this file
    hits = [f for f in files if f and (ROOT / f).is_file()
            and outside.encode() in (ROOT / f).read_bytes()]
    assert not hits, f"tracked files referring to {outside}: {hits}"
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    assert "Rosenfelder, Ebel, Krauspenhaar and Eberhard" in readme
    assert "Model Predictive Control of Non-Holonomic Vehicles: Beyond Differential-Drive" in readme
