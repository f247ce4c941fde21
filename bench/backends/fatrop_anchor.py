"""CasADi-Python FATROP on the scaled NLP: the anchor of the Riccati vs Ipopt benchmark.

The scaled NLP of bench/common/scaled_nlp.py (the same NLP as the generated controller, from the
same CasADi stage functions), solved with ``nlpsol('fatrop')`` (structure detection
``auto``).  Warm start: the multipliers passed as lam_g0 / lam_x0 (measured: FATROP 1.1.8
through CasADi 3.8 gives the same iterates with or without them, so in effect this is a
primal warm start), with mu_init = 1e-6 and bound_push = 1e-9 on warm solves (the runtime's
warm settings; FATROP has no warm_start_init_point option).

Not replicated: the zero-plan retry, the fallback and the anytime rule, the
floating-point resolution guard (the benchmark skips the anchor where the compiled
controller's guard answered without a solve), state bounds (the seed vehicles have
none).  Times: wall clock around the nlpsol call alone (the guess construction in
Python excluded; CasADi's call overhead included).
"""
from __future__ import annotations

import casadi as ca

try:
    from ..common.scaled_nlp import ScaledNLP
except ImportError:     # imported as a top-level module (bench/backends/scaled_backends.py's child)
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "common"))
    from scaled_nlp import ScaledNLP


class FatropAnchor(ScaledNLP):
    """The scaled NLP with ``nlpsol('fatrop')``: cold, and warm with mu_init = 1e-6 and
    bound_push = 1e-9."""

    def __init__(self, spec, cost, stage_functions):
        nx, H = spec.n_x, spec.mpc.horizon
        fat = {"tol": float(spec.solver.tol), "print_level": 0, "max_iter": int(spec.solver.max_iter)}
        opts = {"structure_detection": "auto", "expand": True, "print_time": False,
                "equality": [True] * (nx * (H + 1)), "fatrop": fat}

        def solvers(nlp):
            return (ca.nlpsol("anchor_cold", "fatrop", nlp, opts),
                    ca.nlpsol("anchor_warm", "fatrop", nlp,
                              dict(opts, fatrop=dict(fat, mu_init=1e-6, bound_push=1e-9))))

        super().__init__(spec, cost, stage_functions, solvers)
