"""The module paths from before the package got its layers (commit 39e8090: derive/ emit/ run/
study/) still import, each with a DeprecationWarning at the user's import line naming the new
path, and give the very objects of the new modules (CHANGELOG.md lists them)."""
from __future__ import annotations

import importlib
import sys
import warnings

import pytest

# old module -> the new module(s) its names live in, and names to check (one per new module)
MOVED = {
    "spec": (("derive.spec", "load_spec"), ("derive.expressions", "NAME_RE")),
    "spec_model": (("derive.spec_model", "json_schema"),),
    "lie_algebra": (("derive.lie_algebra", "lie_algebra_at_setpoint"),),
    "privileged": (("derive.privileged", "privileged_coordinates"),),
    "nilpotent": (("derive.nilpotent", "nilpotent_approximation"),),
    "cost": (("derive.cost", "tailored_cost"),),
    "witness": (("derive.witness", "quadratic_witnesses"),),
    "domain": (("derive.domain", "vehicle_domain"),),
    "scaling": (("derive.scaling", "dilation_chart"),),
    "exact": (("derive.exact", None),),
    "symmetry": (("derive.symmetry", "detect_planar_symmetry"),),
    "design": (("derive.design", "derive"), ("emit.report", "design_json")),
    "ocp": (("emit.ocp", "stage_functions"),),
    "codegen": (("emit.codegen", "generate"),),
    "interface": (("emit.interface", "FUNCTIONS"),),
    "_resources": (("emit._resources", "data_dir"),),
    "controller": (("run.controller", "Controller"),),
    "sim": (("run.sim", "simulate"),),
    "plots": (("run.plots", "save_figure"),),
    "engine": (("study.engine", "Engine"),),
    "tune": (("study.tuning", "tune_weights"),),
}


def _import(statement: str):
    """Run ``statement`` as if written in this file; the DeprecationWarnings it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        namespace: dict = {}
        exec(compile(statement, __file__, "exec"), namespace)
    return namespace, [w for w in caught if issubclass(w.category, DeprecationWarning)]


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_module_path_imports_warns_and_gives_the_same_objects(old):
    sys.modules.pop(f"nhmpc_codegen.{old}", None)       # imported afresh: the warning comes now
    targets = MOVED[old]
    ns, warned = _import(f"import nhmpc_codegen.{old} as old_module")
    assert len(warned) == 1, [str(w.message) for w in warned]
    message = str(warned[0].message)
    for new, _ in targets:
        assert f"nhmpc_codegen.{new}" in message, message
    assert message.startswith(f"nhmpc_codegen.{old} moved to ")
    assert warned[0].filename == __file__          # at the user's line, not inside importlib
    module = ns["old_module"]
    if len(targets) == 1:
        assert module is importlib.import_module(f"nhmpc_codegen.{targets[0][0]}")
    for new, name in targets:
        if name is not None:
            assert getattr(module, name) is getattr(importlib.import_module(f"nhmpc_codegen.{new}"), name)
            assert name in dir(module)
    with pytest.raises(AttributeError):
        getattr(module, "no_such_name")
    sys.modules.pop(f"nhmpc_codegen.{old}", None)


def test_the_issue_s_example_controller():
    sys.modules.pop("nhmpc_codegen.controller", None)
    ns, warned = _import("from nhmpc_codegen.controller import Controller")
    from nhmpc_codegen import Controller
    from nhmpc_codegen.run.controller import Controller as new
    assert ns["Controller"] is Controller is new
    assert len(warned) == 1 and "nhmpc_codegen.run.controller" in str(warned[0].message)
    sys.modules.pop("nhmpc_codegen.controller", None)


def test_study_module_names_come_from_studies_once_with_a_warning():
    """study.py became the package study/ (its code: study/studies.py)."""
    import nhmpc_codegen.study as pkg
    from nhmpc_codegen.study import studies
    pkg.__dict__.pop("main", None)
    pkg.__dict__.pop("StudyConfig", None)
    ns, warned = _import("from nhmpc_codegen.study import main, StudyConfig")
    assert ns["main"] is studies.main and ns["StudyConfig"] is studies.StudyConfig
    assert sorted(str(w.message) for w in warned) == [
        "nhmpc_codegen.study.StudyConfig moved to nhmpc_codegen.study.studies.StudyConfig: "
        "import it from there (see CHANGELOG.md)",
        "nhmpc_codegen.study.main moved to nhmpc_codegen.study.studies.main: "
        "import it from there (see CHANGELOG.md)"]
    assert all(w.filename == __file__ for w in warned)
    # the submodules import as ever, without a warning; unknown names still fail
    ns, warned = _import("from nhmpc_codegen.study import engine, tuning")
    assert ns["tuning"] is importlib.import_module("nhmpc_codegen.study.tuning") and not warned
    with pytest.raises(ImportError):
        _import("from nhmpc_codegen.study import no_such_name")


def test_derive_called_as_the_function_it_was():
    """``nhmpc_codegen.derive(spec)`` was the derivation; the name is now the package."""
    from pathlib import Path

    from nhmpc_codegen import load_spec
    from nhmpc_codegen.derive.design import Design
    spec = load_spec(Path(__file__).resolve().parent.parent / "examples" / "unicycle.yaml")
    ns, warned = _import("from nhmpc_codegen import derive")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        design = ns["derive"](spec)
    assert isinstance(design, Design) and design.spec.name == "unicycle"
    assert [str(w.message) for w in caught] == [
        "nhmpc_codegen.derive(spec) moved to nhmpc_codegen.derive.design.derive(spec): import it "
        "from there (see CHANGELOG.md)"]
    assert caught[0].filename == __file__
