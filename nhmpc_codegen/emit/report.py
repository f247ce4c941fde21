"""A Design as output: design.json (the derivation's results as data) and report.md (the same
in LaTeX, from templates/report.md.j2, to be held against the paper)."""
from __future__ import annotations

import json
import math

import sympy as sp

from ..derive.design import Design, weights_source
from ._resources import data_dir


def _num(v):
    """JSON number for an exact SymPy number: int when integral, else float."""
    v = sp.nsimplify(v) if not isinstance(v, (int, float)) else v
    if isinstance(v, (int, sp.Integer)) or (hasattr(v, "is_integer") and v.is_integer):
        return int(v)
    return float(v)


def design_dict(design: Design) -> dict:
    spec = design.spec
    cost = design.cost
    out = {
        "name": spec.name,
        "states": list(spec.states),
        "inputs": list(spec.inputs),
        "setpoint": [float(v) for v in spec.nominal_setpoint],
        "growth_vector": list(design.lie.growth_vector),
        "degree_of_nonholonomy": design.lie.degree_of_nonholonomy,
        "weights": list(design.lie.weights),
        "adapted_frame": [[sp.sstr(c) for c in b.field] for b in design.lie.adapted_frame],
        "privileged_coordinates": [sp.sstr(z) for z in design.privileged.z],
        "nilpotent_approximation": {u: [sp.sstr(c) for c in f]
                                    for u, f in zip(spec.inputs, design.nilpotent.fields)},
        "homogeneity": {"r": list(design.nilpotent.r), "s": list(design.nilpotent.s),
                        "tau": design.nilpotent.tau},
        "cost": {"expression": sp.sstr(cost.expression(spec.states, spec.inputs)),
                 "state_exponents": [_num(e) for e in cost.state_exponents],
                 "input_exponents": [_num(e) for e in cost.input_exponents]},
        "cost_weights": {"state_weights": list(cost.state_weights),
                         "input_weights": list(cost.input_weights),
                         "source": weights_source(design)},
        "quadratic_witnesses": [list(w) for w in design.witnesses.states],
        "domain": list(design.domain.conditions),
    }
    if design.actuated is not None:   # issue 36: only then (design.json is as it was without)
        a = design.actuated
        out["quadratic_witnesses"] = [list(x) for x in a.witnesses.states]
        out["actuators"] = {
            "controller_states": list(design.controller_spec.states),
            "kinds": {x.input: ({"lag": x.lag} if x.kind == "lag" else
                                {"acceleration": list(x.bounds)}) for x in spec.actuators},
            "homogeneity": {"r": list(a.r), "s": list(a.s), "tau": a.tau},
            "homogeneous_approximation": {
                "variables": [v.name for v in a.z_symbols],
                "drift": [sp.sstr(e) for e in a.drift],
                "inputs": {u: [sp.sstr(e) for e in c] for u, c in zip(spec.inputs, a.input_fields)}},
            "extended_system": {"drift": [sp.sstr(e) for e in design.controller_spec.drift],
                                "G": [[sp.sstr(design.controller_spec.G[i, j])
                                       for j in range(spec.n_u)]
                                      for i in range(len(design.controller_spec.states))]},
        }
    if design.tuning is not None:   # machine-dependent fields (seconds, cached) stay out
        t = design.tuning.as_dict()
        out["tuning"] = {k: v for k, v in t.items() if k not in ("seconds", "cached")}
    if spec.bounded_states:
        out["state_bounds"] = {spec.states[i]: list(spec.state_bounds[i]) for i in spec.bounded_states}
    if spec.path_constraints:
        out["path_constraints"] = path_constraints_json(spec)
    if spec.runtime_setpoint:
        # setpoint: runtime -- z(x; d) in these symbols; "setpoint" above is the nominal d
        out["setpoint_symbols"] = [v.name for v in spec.setpoint]
        out["regular_if"] = f"{sp.sstr(design.privileged.frame_determinant)} != 0"
    return out


def path_constraints_json(spec) -> list:
    """The spec's path constraints as data (controller.json, design.json): name, the
    expression in the spec's language (parameters substituted), bounds (+-inf as null)."""
    return [{"name": pc.name, "expr": sp.sstr(pc.expr),
             "bounds": [pc.lower if math.isfinite(pc.lower) else None,
                        pc.upper if math.isfinite(pc.upper) else None],
             "margin": pc.margin}
            for pc in spec.path_constraints]


def design_json(design: Design) -> str:
    return json.dumps(design_dict(design), indent=2) + "\n"


def _vec(entries) -> str:
    return r"\begin{bmatrix}" + r" \\ ".join(sp.latex(e) for e in entries) + r"\end{bmatrix}"


def report_context(design: Design) -> dict:
    """The values templates/report.md.j2 shows: LaTeX of the derivation's results."""
    spec, lie, pc, na = design.spec, design.lie, design.privileged, design.nilpotent
    w = design.witnesses
    return dict(
        name=spec.name, description=spec.description, runtime=spec.runtime_setpoint,
        max_iter=spec.solver.max_iter, max_time=f"{spec.solver.max_time:g}",
        backend=spec.solver.backend,
        x=_vec(spec.state_symbols), u=_vec([sp.Symbol(u) for u in spec.inputs]),
        d=_vec(spec.setpoint), nominal=_vec(spec.nominal_setpoint),
        frame_determinant=sp.latex(pc.frame_determinant) if spec.runtime_setpoint else "",
        vector_fields=[(spec.inputs.index(u) + 1, _vec(f), u)
                       for u, f in zip(spec.inputs, spec.vector_fields)],
        domain=(", ".join(f"${c}$" for c in design.domain.latex) if design.domain.latex
                else "all states"),
        brackets=[(_latex_word(b.word), _vec(b.field)) for b in lie.brackets[spec.n_u:]],
        growth_vector=str(tuple(lie.growth_vector)), degree_of_nonholonomy=lie.degree_of_nonholonomy,
        weights=str(tuple(lie.weights)),
        adapted_frame=", ".join(f"${_latex_word(b.word)}$" for b in lie.adapted_frame),
        A_T=sp.latex(pc.A_T), y=_vec(pc.y), z=_vec(pc.z), z_is_y=tuple(pc.y) == tuple(pc.z),
        orders=str(tuple(pc.orders)),
        nilpotent_fields=[_vec(f) for f in na.fields],
        r=str(tuple(na.r)), s=str(tuple(na.s)), tau=na.tau,
        degree=sp.latex(design.tailored.degree),
        state_exponents=str(tuple(_num(e) for e in design.tailored.state_exponents)),
        input_exponents=str(tuple(_num(e) for e in design.tailored.input_exponents)),
        tailored=sp.latex(design.tailored.expression(spec.states, spec.inputs)),
        quadratic=(sp.latex(design.cost.expression(spec.states, spec.inputs))
                   if design.cost.type == "quadratic" else None),
        Q_diagonal=str(tuple(w.Q_diagonal)),
        state_weights=", ".join(f"{v:.3g}" for v in design.cost.state_weights),
        input_weights=", ".join(f"{v:.3g}" for v in design.cost.input_weights),
        weights_source=weights_source(design),
        tuning=None if design.tuning is None else dict(
            worst=f"{design.tuning.worst_contraction:.4f}",
            samples=len(design.tuning.samples), scale=f"{design.tuning.trial_scale:g}",
            steps=design.tuning.trial_steps, evaluations=design.tuning.evaluations,
            validated=design.tuning.validated, cut=design.tuning.cut,
            budget=f"{design.tuning.budget:g}" if design.tuning.cut else "",
            cut_note=design.tuning.cut_note,
            validation=[(", ".join(f"{s} = {v:.4g}" for s, v in zip(spec.states, x0)),
                         f"{dev:.1e}", ", ".join(f"{v:.1e}" for v in per),
                         dev <= design.tuning.validation_tol)
                        for x0, dev, per in design.tuning.validation],
            states=", ".join(spec.states), time=f"{design.tuning.validation_time:g}",
            tol=f"{design.tuning.validation_tol:g}"),
        witnesses=[(f"{rho:g}", ", ".join(f"{c:.6g}" for c in x0), f"{res:.1e}")
                   for rho, x0, res in zip(w.radii, (design.actuated.witnesses.states
                                                     if design.actuated else w.states),
                                           w.residuals)],
        actuated=_actuated_context(design),
    )


def _actuated_context(design: Design):
    """report.md's section on the extended system of `actuators:` (None without them)."""
    a = design.actuated
    if a is None:
        return None
    kinds = []
    tex = lambda n: sp.latex(sp.Symbol(n))  # noqa: E731
    for act in design.spec.actuators:
        if act.kind == "lag":
            kinds.append(f"${tex(act.input)}$: first-order velocity lag, $\\dot w_{{{act.input}}} = "
                         f"(u_{{{act.input}}} - w_{{{act.input}}}) / {act.lag:g}$ "
                         f"(the input is the command)")
        else:
            lo, hi = act.bounds
            kinds.append(f"${tex(act.input)}$: acceleration input, $\\dot w_{{{act.input}}} = "
                         f"a_{{{act.input}}} \\in [{lo:g}, {hi:g}]$")
    direct = [u for u in design.spec.inputs if u not in {x.input for x in design.spec.actuators}]
    kinds += [f"${tex(u)}$: a velocity input (no actuator entry)" for u in direct]
    cols = sp.Matrix([list(c) for c in a.input_fields]).T
    return dict(kinds=kinds, state=_vec(sp.symbols(design.controller_spec.states, real=True)),
                u=_vec(a.u_symbols), r=str(a.r), s=str(a.s), tau=a.tau, drift=_vec(a.drift),
                inputs=sp.latex(cols))


def report_markdown(design: Design) -> str:
    """report.md: the derivation in LaTeX, to be held against the paper (Secs. 3-5)."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(data_dir("templates"))), autoescape=False,
        undefined=jinja2.StrictUndefined, keep_trailing_newline=True, trim_blocks=True,
        lstrip_blocks=True, variable_start_string="<<", variable_end_string=">>",
        block_start_string="<%", block_end_string="%>", comment_start_string="<#",
        comment_end_string="#>")
    return env.get_template("report.md.j2").render(**report_context(design))


def _latex_word(word) -> str:
    if isinstance(word, int):
        return f"X_{{{word}}}"
    return f"[{_latex_word(word[0])}, {_latex_word(word[1])}]"
