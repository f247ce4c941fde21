"""The compiled controller's NLP, rebuilt with CasADi-Python ``nlpsol('ipopt')``.

The reference of the benchmark's closed-loop section: the dilation-scaled NLP of
``bench/common/scaled_nlp.py`` (the same stage functions ``<name>_F``, ``<name>_l``,
``<name>_chart`` with p = [d; rho; q; r], the same rho, scale, bounds, cold guess and
shifted, re-dilated warm start as ``c_runtime/nhmpc_runtime.c``), solved by CasADi's Ipopt
with the options the ipopt backend gives Ipopt (``ipopt_options``: two solver instances,
cold and warm, since CasADi fixes options at construction).  ``expand=False`` keeps the MX
graph (CasADi AD of the assembled Lagrangian), ``expand=True`` expands it to SX.

Not replicated (as in the anchor): the zero-plan retry, the fallback and the anytime
rule, the floating-point resolution guard, state bounds.
"""
from __future__ import annotations

import casadi as ca

from nhmpc_codegen.emit.ocp import stage_functions

from ..common.scaled_nlp import ScaledNLP


def ipopt_options(spec, warm: bool, max_time: float, print_level: int = 0) -> dict:
    """The options c_runtime/backend_ipopt.c gives Ipopt (nh_set_static_options + the warm
    start's), with Ipopt 3.14's max_wall_time for the runtime's deadline check."""
    tol = float(spec.solver.tol)
    o = {"max_iter": int(spec.solver.max_iter), "tol": tol,
         "acceptable_tol": tol if tol > 1e-5 else 1e-5, "acceptable_iter": 5,
         "print_level": print_level, "sb": "yes", "hessian_approximation": "exact",
         "mu_strategy": "monotone" if warm else "adaptive",
         "warm_start_init_point": "yes" if warm else "no", "mu_init": 1e-6 if warm else 0.1,
         "max_wall_time": float(max_time), "option_file_name": ""}
    if warm:
        for k in ("warm_start_bound_push", "warm_start_bound_frac", "warm_start_slack_bound_push",
                  "warm_start_slack_bound_frac", "warm_start_mult_bound_push"):
            o[k] = 1e-9
    return o


class CasadiReference:
    """``solve(x) -> (u, info)`` on the scaled NLP with CasADi's Ipopt; ``reset()`` forgets
    the plan.  info: status (0 converged, 4 not), iterations, value (unscaled sum l dt),
    retried (always False: no zero-plan retry here)."""

    def __init__(self, spec, cost, *, expand: bool = False, max_time: float = 10.0):
        opts = {"expand": expand, "print_time": False}

        def solvers(nlp):
            return (ca.nlpsol("ref_cold", "ipopt", nlp, dict(opts, ipopt=ipopt_options(spec, False, max_time))),
                    ca.nlpsol("ref_warm", "ipopt", nlp, dict(opts, ipopt=ipopt_options(spec, True, max_time))))

        self._nlp = ScaledNLP(spec, cost, stage_functions, solvers)

    def reset(self):
        self._nlp.reset()

    def solve(self, x):
        u, info = self._nlp.solve(x)
        info.setdefault("value", 0.0)          # at the setpoint: no solve, value 0
        info["retried"] = False
        return u, info
