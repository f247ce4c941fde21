"""nhmpc-codegen: tailored-cost MPC for driftless non-holonomic vehicles.

Pipeline (one module per stage): spec -> lie_algebra -> privileged -> nilpotent ->
cost (+ witness) -> ocp -> codegen; the compiled controller is driven from Python
through :class:`Controller` (cffi) and :mod:`nhmpc_codegen.sim`.
"""

__all__ = ["Controller", "derive", "load_spec"]


def __getattr__(name):  # lazy: importing the package must not pull in casadi or cffi
    if name == "Controller":
        from .controller import Controller
        return Controller
    if name == "derive":
        from .design import derive
        return derive
    if name == "load_spec":
        from .spec import load_spec
        return load_spec
    raise AttributeError(name)
