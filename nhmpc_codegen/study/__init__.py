"""Many closed loops: the Dask engine (engine), convergence studies and nhmpc-study (studies),
the weight tuner (tuning).  Imports ``run``, ``emit`` and ``derive``; never the command line."""
import importlib
import warnings

_SUBMODULES = ("engine", "studies", "tuning")


def __getattr__(name):
    """``from nhmpc_codegen.study import main`` from before the layers, when study.py was a
    module: the name from studies.py, with a DeprecationWarning (see CHANGELOG.md)."""
    if name.startswith("_") or name in _SUBMODULES:   # a submodule is imported, not looked up
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    studies = importlib.import_module(f"{__name__}.studies")
    if not hasattr(studies, name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"{__name__}.{name} moved to {studies.__name__}.{name}: import it from there "
                  "(see CHANGELOG.md)", DeprecationWarning, stacklevel=2)
    globals()[name] = value = getattr(studies, name)    # warned once, not on every lookup
    return value
