"""The package's layers, read from the code's own imports (every import statement, the lazy
ones inside functions included): no import cycle, no library module importing the command
line, and each layer importing only the layers below it:

    derive  <  emit  <  run  <  study  <  cli (and the package's own __init__)
"""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "nhmpc_codegen"
LAYERS = ["derive", "emit", "run", "study"]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(name: str, path: Path, known: set) -> set:
    """The package's modules that ``name`` imports (resolved relative imports; ``from . import
    x`` names the module x when it is one)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "nhmpc_codegen"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.split(".")[0] == "nhmpc_codegen":
                target = node.module
            else:
                continue
            subs = {f"{target}.{a.name}" for a in node.names} & known
            out |= subs or {target}
    return {m for m in out if m in known and m != name}


def _graph() -> dict:
    mods = _modules()
    return {name: _imports(name, path, set(mods)) for name, path in mods.items()}


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) > 1 and parts[1] in LAYERS:
        return LAYERS.index(parts[1])
    return len(LAYERS)   # cli, the package's face: on top


def test_the_graph_is_read():
    g = _graph()
    # a reader that saw nothing would pass every check below
    assert "nhmpc_codegen.derive.spec_model" in g["nhmpc_codegen.derive.spec"]
    assert "nhmpc_codegen.emit.codegen" in g["nhmpc_codegen.study.tuning"]
    assert len(g) >= 28


def test_no_import_cycle():
    g = _graph()
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        for n in sorted(g[m]):
            if state.get(n) == 1:
                cycles.append(stack[stack.index(n):] + [n])
            elif n not in state:
                visit(n, stack + [n])
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_no_library_module_imports_the_command_line():
    g = _graph()
    offenders = sorted(m for m, deps in g.items() if "nhmpc_codegen.cli" in deps)
    assert not offenders, f"import nhmpc_codegen.cli: {offenders}"


def test_each_layer_imports_only_layers_below_it():
    wrong = [f"{m} -> {n}" for m, deps in sorted(_graph().items()) for n in sorted(deps)
             if _layer(n) > _layer(m)]
    assert not wrong, "imports of a higher layer: " + ", ".join(wrong)
