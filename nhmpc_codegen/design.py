"""The whole derivation, spec -> Design, and its serialisations (design.json, report.md).

    spec --lie_algebra--> LieAlgebraAtSetpoint --privileged--> PrivilegedCoordinates
         --nilpotent--> NilpotentApproximation --cost--> StageCost (+ witness)
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import sympy as sp

from .domain import Domain, check_setpoint_in_domain, vehicle_domain
from .cost import StageCost, quadratic_cost, tailored_cost
from .lie_algebra import LieAlgebraAtSetpoint, lie_algebra_at_setpoint
from .nilpotent import NilpotentApproximation, nilpotent_approximation
from .privileged import PrivilegedCoordinates, privileged_coordinates
from .scaling import dilation_chart
from .spec import VehicleSpec
from .symmetry import detect_planar_symmetry, lift, reduced_setpoint
from .witness import QuadraticWitnesses, quadratic_witnesses


@dataclass(frozen=True)
class Design:
    spec: VehicleSpec
    lie: LieAlgebraAtSetpoint
    privileged: PrivilegedCoordinates
    nilpotent: NilpotentApproximation
    tailored: StageCost            # eq:MPC_cost (always derived, for the report)
    cost: StageCost                # what the controller uses: tailored or quadratic (spec.cost.type)
    witnesses: QuadraticWitnesses
    domain: Domain                 # where G(x) is finite (domain.py)


def derive(spec: VehicleSpec) -> Design:
    domain = vehicle_domain(spec)
    check_setpoint_in_domain(spec, domain)
    sym = detect_planar_symmetry(spec) if spec.runtime_setpoint else None
    if sym is not None:
        # z(x; d) = z'(g_d^-1 x; g_d^-1 d): derive at the reduced setpoint, then lift (symmetry.py)
        reduced = dataclasses.replace(spec, setpoint=reduced_setpoint(spec, sym))
        lie = lie_algebra_at_setpoint(reduced)
        pc = lift(privileged_coordinates(reduced, lie), sym, spec)
    else:
        lie = lie_algebra_at_setpoint(spec)
        pc = privileged_coordinates(spec, lie)
    # a run-time setpoint's approximation is reported at the nominal d (the origin); the
    # cost only needs (r, s), i.e. the weights, which do not depend on d
    na = nilpotent_approximation(spec, lie, pc.at(dict(zip(spec.setpoint, spec.nominal_setpoint)))
                                 if spec.runtime_setpoint else pc)
    chart = dilation_chart(pc, na, spec.setpoint_symbols)
    tailored = tailored_cost(spec, pc.z, na.r, na.s, regularity=pc.frame_determinant, chart=chart)
    cost = tailored if spec.cost.type == "tailored" else \
        quadratic_cost(spec, chart=chart, regularity=pc.frame_determinant)
    return Design(spec=spec, lie=lie, privileged=pc, nilpotent=na, tailored=tailored, cost=cost,
                  witnesses=quadratic_witnesses(spec), domain=domain)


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
        "quadratic_witnesses": [list(w) for w in design.witnesses.states],
        "domain": list(design.domain.conditions),
    }
    if spec.bounded_states:
        out["state_bounds"] = {spec.states[i]: list(spec.state_bounds[i]) for i in spec.bounded_states}
    if spec.runtime_setpoint:
        # setpoint: runtime -- z(x; d) in these symbols; "setpoint" above is the nominal d
        out["setpoint_symbols"] = [v.name for v in spec.setpoint]
        out["regular_if"] = f"{sp.sstr(design.privileged.frame_determinant)} != 0"
    return out


def design_json(design: Design) -> str:
    return json.dumps(design_dict(design), indent=2) + "\n"


def _vec(entries) -> str:
    return r"\begin{bmatrix}" + r" \\ ".join(sp.latex(e) for e in entries) + r"\end{bmatrix}"


def report_markdown(design: Design) -> str:
    spec, lie, pc, na = design.spec, design.lie, design.privileged, design.nilpotent
    x = spec.state_symbols
    lines = [f"# Derivation for `{spec.name}`", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += ["Generated by nhmpc-codegen following the paper's Secs. 3-5 (equation labels in brackets).", "",
              "## Vehicle (eq:system)", "",
              f"$$x = {_vec(x)},\\quad u = {_vec([sp.Symbol(u) for u in spec.inputs])},\\quad "
              f"d = {_vec(spec.setpoint)}$$", ""]
    if spec.runtime_setpoint:
        lines += ["The setpoint is set at run time: everything below is symbolic in $d$ "
                  f"(nominal value ${_vec(spec.nominal_setpoint)}$). The result holds where the "
                  f"adapted frame is a basis, $\\det A^{{\\mathsf T}}(d) = "
                  f"{sp.latex(pc.frame_determinant)} \\neq 0$ (the regular points).", ""]
    for u, f in zip(spec.inputs, spec.vector_fields):
        lines.append(f"$$X_{{{spec.inputs.index(u) + 1}}} = {_vec(f)} \\quad (\\text{{input }} {u})$$")
    lines += ["", "Domain (where $G(x)$ is finite): " +
              (", ".join(f"${c}$" for c in design.domain.latex) if design.domain.latex
               else "all states") + "."]
    lines += ["", "## Lie brackets and growth vector (Sec. 3.1)", ""]
    for b in lie.brackets[spec.n_u:]:
        lines.append(f"- ${_latex_word(b.word)} = {_vec(b.field)}^{{\\mathsf T}}$")
    lines += ["", f"Growth vector $n(d) = {tuple(lie.growth_vector)}$, degree of non-holonomy "
              f"$r = {lie.degree_of_nonholonomy}$, weights $w = {tuple(lie.weights)}$.", "",
              "Adapted frame at $d$: " + ", ".join(f"${_latex_word(b.word)}$" for b in lie.adapted_frame), "",
              "## Privileged coordinates (Bellaiche's algorithm, Sec. 3.2)", "",
              f"Step 1 (eq:Trafo1Bellaiche): $A^{{\\mathsf T}} = {sp.latex(pc.A_T)}$,", "",
              f"$$y = A^{{-\\mathsf T}}(x - d) = {_vec(pc.y)}$$", "",
              "Step 2 (eq:Trafo2Bellaiche):", "",
              f"$$z = {_vec(pc.z)}$$", "",
              ("$z = y$ (every correction $h_{j,k}$ vanishes at $d$)." if tuple(pc.y) == tuple(pc.z)
               else "$z \\neq y$: the second step changes the coordinates."),
              f"Verified: $\\mathrm{{ord}}_d(z_j) = {tuple(pc.orders)} = w$ and $\\partial z/\\partial x$ is "
              "invertible at $d$.", "",
              "## Homogeneous nilpotent approximation (Sec. 3.3, eq:system_approx)", ""]
    for i, f in enumerate(na.fields):
        lines.append(f"$$Z_{{{i + 1}}}^{{[-1]}}(z) = {_vec(f)}$$")
    lines += ["", f"$(r, s, \\tau)$-homogeneous with $r = {tuple(na.r)}$, $s = {tuple(na.s)}$, "
              f"$\\tau = {na.tau}$ (checked symbolically).", "",
              "## Tailored stage cost (eq:MPC_cost)", "",
              f"Degree $d = {sp.latex(design.tailored.degree)}$, exponents $e = "
              f"{tuple(_num(e) for e in design.tailored.state_exponents)}$, "
              f"$f = {tuple(_num(e) for e in design.tailored.input_exponents)}$:", "",
              f"$$\\ell(x, u) = {sp.latex(design.tailored.expression(spec.states, spec.inputs))}$$", ""]
    if design.cost.type == "quadratic":
        lines += ["The spec selects the **quadratic** cost for the controller:", "",
                  f"$$\\ell(x, u) = {sp.latex(design.cost.expression(spec.states, spec.inputs))}$$", ""]
    w = design.witnesses
    lines += ["## Why a quadratic cost stalls (Lemma 1, eq:lemma_1)", "",
              f"With $Q = \\mathrm{{diag}}{tuple(w.Q_diagonal)}$, states $x_0 \\neq d$ with "
              "$(x_0 - d)^{\\mathsf T} Q G(x_0) = 0$, where $u \\equiv 0$ satisfies the necessary "
              "optimality conditions of the quadratic OCP:", ""]
    if w.states:
        for rho, x0, res in zip(w.radii, w.states, w.residuals):
            lines.append(f"- $|x_0 - d| = {rho:g}$: $x_0 = ({', '.join(f'{c:.6g}' for c in x0)})$, "
                         f"residual ${res:.1e}$")
    else:
        lines.append("- none found")
    return "\n".join(lines) + "\n"


def _latex_word(word) -> str:
    if isinstance(word, int):
        return f"X_{{{word}}}"
    return f"[{_latex_word(word[0])}, {_latex_word(word[1])}]"
