"""nhmpc-codegen: tailored-cost MPC for driftless non-holonomic vehicles.

Layers, each importing only those below it (the command line, ``cli``, on top):

    derive/  spec -> lie_algebra -> privileged -> nilpotent -> cost (+ witness, domain,
             scaling); design.derive chains them
    emit/    ocp -> codegen (+ interface), report (design.json, report.md), outdir
    run/     controller (the compiled controller through cffi), sim, plots
    study/   engine (Dask), studies (nhmpc-study), tuning (weights the spec omits)
"""

__all__ = ["Controller", "load_spec"]


def __getattr__(name):  # lazy: importing the package must not pull in casadi or cffi
    if name == "Controller":
        from .run.controller import Controller
        return Controller
    if name == "load_spec":
        from .derive.spec import load_spec
        return load_spec
    raise AttributeError(name)
