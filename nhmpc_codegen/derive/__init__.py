"""The derivation (paper Secs. 3-4), bottom layer: vehicle YAML -> VehicleSpec -> Lie algebra ->
privileged coordinates -> nilpotent approximation -> tailored cost, witnesses, domain and the
dilation chart, chained by :func:`design.derive`.  SymPy only; imports nothing above it."""
import sys
import types
import warnings


class _Package(types.ModuleType):
    def __call__(self, spec):
        """``nhmpc_codegen.derive(spec)`` from before the layers, when the name was this
        function (the package's only callable), with a DeprecationWarning."""
        from .design import derive
        warnings.warn("nhmpc_codegen.derive(spec) moved to nhmpc_codegen.derive.design.derive"
                      "(spec): import it from there (see CHANGELOG.md)", DeprecationWarning,
                      stacklevel=2)
        return derive(spec)


sys.modules[__name__].__class__ = _Package
