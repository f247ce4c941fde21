"""nhmpc-codegen: tailored-cost MPC for driftless non-holonomic vehicles.

Layers, each importing only those below it (the command line, ``cli``, on top):

    derive/  spec -> lie_algebra -> privileged -> nilpotent -> cost (+ witness, domain,
             scaling); design.derive chains them
    emit/    ocp -> codegen (+ interface), report (design.json, report.md), outdir
    run/     controller (the compiled controller through cffi), sim, plots
    study/   engine (Dask), studies (nhmpc-study), tuning (weights the spec omits)

The flat module paths from before the layers (``nhmpc_codegen.controller`` ...) still import,
with a DeprecationWarning naming the new one (_MOVED, CHANGELOG.md).
"""
import importlib
import importlib.abc
import importlib.util
import sys
import warnings

__all__ = ["Controller", "load_spec"]


def __getattr__(name):  # lazy: importing the package must not pull in casadi or cffi
    if name == "Controller":
        from .run.controller import Controller
        return Controller
    if name == "load_spec":
        from .derive.spec import load_spec
        return load_spec
    raise AttributeError(name)


# the modules moved by the layers (commit 39e8090): old name -> the module(s) its names live in
# now (design.py was split in two; spec.py's expression language went to expressions.py).
# nhmpc_codegen.study (was study.py, now the package) and nhmpc_codegen.derive (was a function,
# now the package) keep working in study/__init__.py and derive/__init__.py.
_MOVED = {
    "spec": ("derive.spec", "derive.expressions"), "spec_model": ("derive.spec_model",),
    "lie_algebra": ("derive.lie_algebra",), "privileged": ("derive.privileged",),
    "nilpotent": ("derive.nilpotent",), "cost": ("derive.cost",), "witness": ("derive.witness",),
    "domain": ("derive.domain",), "scaling": ("derive.scaling",), "exact": ("derive.exact",),
    "symmetry": ("derive.symmetry",), "design": ("derive.design", "emit.report"),
    "ocp": ("emit.ocp",), "codegen": ("emit.codegen",), "interface": ("emit.interface",),
    "_resources": ("emit._resources",), "controller": ("run.controller",), "sim": ("run.sim",),
    "plots": ("run.plots",), "engine": ("study.engine",), "tune": ("study.tuning",),
}


class _MovedModules(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """``import nhmpc_codegen.<old>``: the module it moved to (one split in two: a module that
    reads its names from both), with a DeprecationWarning at the importing line."""

    def find_spec(self, fullname, path=None, target=None):
        package, _, old = fullname.rpartition(".")
        if package == __name__ and old in _MOVED:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        return None

    def exec_module(self, module):
        old = module.__name__
        new = [importlib.import_module(f"{__name__}.{m}") for m in _MOVED[old.rpartition(".")[2]]]
        warnings.warn(f"{old} moved to {' and '.join(m.__name__ for m in new)}: import from there "
                      "(see CHANGELOG.md)", DeprecationWarning, stacklevel=2)
        if len(new) == 1:
            sys.modules[old] = new[0]       # the import statement returns what is here
            return

        def __getattr__(name):
            for m in new:
                if hasattr(m, name):
                    return getattr(m, name)
            raise AttributeError(f"module {old!r} has no attribute {name!r}")
        module.__getattr__ = __getattr__
        module.__dir__ = lambda: sorted({n for m in new for n in dir(m)})


if not any(type(f).__name__ == "_MovedModules" for f in sys.meta_path):
    sys.meta_path.append(_MovedModules())
