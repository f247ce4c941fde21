"""The symbolic pipeline against the paper's printed results (Secs. 3-5).

Expected values are typed in from the paper (equation labels in comments); the
checks of non-holonomic orders and of Lemma 1 are independent re-implementations.
"""
from __future__ import annotations

from pathlib import Path

import mpmath
import pytest
import sympy as sp
import yaml

from nhmpc_codegen.derive.design import derive
from nhmpc_codegen.emit.report import design_dict
from nhmpc_codegen.derive.spec import load_spec, spec_from_dict

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def example(name: str, **overrides):
    data = yaml.safe_load((EXAMPLES / f"{name}.yaml").read_text())
    data.update(overrides)
    return spec_from_dict(data)


def symbols_of(spec):
    return {s.name: s for s in spec.state_symbols}


def assert_same(actual, expected):
    assert len(actual) == len(expected)
    for a, e in zip(actual, expected):
        assert sp.simplify(sp.expand(a - e)) == 0, (a, e)


def zsyms(n):
    return sp.symbols(f"z1:{n + 1}", real=True)


# ---------------------------------------------------------------- unicycle (Sec. 5.1)
def test_unicycle_general_setpoint_matches_eq_trafo_unicycle():
    d1, d2, d3 = sp.Integer(1), sp.Rational(-1, 2), sp.pi / 4
    spec = example("unicycle", setpoint=[1, -0.5, "pi/4"])
    des = derive(spec)
    S = symbols_of(spec)
    x1, x2, x3 = S["x"], S["y"], S["theta"]
    y_paper = [(x1 - d1) * sp.cos(d3) + (x2 - d2) * sp.sin(d3), x3 - d3,
               (x1 - d1) * sp.sin(d3) - (x2 - d2) * sp.cos(d3)]
    assert des.lie.growth_vector == (2, 3)
    assert des.lie.weights == (1, 1, 2)
    assert_same(des.privileged.y, y_paper)
    assert_same(des.privileged.z, y_paper)          # w_j < 3: z = y
    z1, z2, z3 = zsyms(3)
    assert_same(des.nilpotent.fields[0], [1, 0, -z2])
    assert_same(des.nilpotent.fields[1], [0, 1, 0])
    assert des.nilpotent.r == (1, 1, 2) and des.nilpotent.s == (1, 1) and des.nilpotent.tau == 0
    assert [int(e) for e in des.cost.state_exponents] == [4, 4, 2]      # eq:cost_unicycle
    assert [int(e) for e in des.cost.input_exponents] == [4, 4]


# ---------------------------------------------------------------- kinematic car (Sec. 5.2)
def test_kinematic_car_origin_matches_eq_trafo_car_and_eq_approx_car():
    spec = example("kinematic_car")
    des = derive(spec)
    S = symbols_of(spec)
    ell = sp.Rational(1, 5)
    y_paper = [S["x"], S["phi"], -ell * S["theta"], ell * S["y"]]       # eq:trafo_car
    assert des.lie.growth_vector == (2, 3, 4)
    assert des.lie.degree_of_nonholonomy == 3
    assert des.lie.weights == (1, 1, 2, 3)
    # brackets printed in Sec. 5.2
    th, ph = S["theta"], S["phi"]
    X3 = [sp.cos(th) * sp.sin(ph), sp.sin(th) * sp.sin(ph), -sp.cos(ph) / ell, 0]
    X4 = [-sp.sin(th) / ell, sp.cos(th) / ell, 0, 0]
    assert_same(list(des.lie.adapted_frame[2].field), X3)
    assert_same(list(des.lie.adapted_frame[3].field), X4)
    assert_same(des.privileged.y, y_paper)
    assert_same(des.privileged.z, y_paper)
    z1, z2, z3, z4 = zsyms(4)
    assert_same(des.nilpotent.fields[0], [1, 0, -z2, -z3])               # eq:approx_car
    assert_same(des.nilpotent.fields[1], [0, 1, 0, 0])
    assert des.nilpotent.r == (1, 1, 2, 3)
    assert [int(e) for e in des.cost.state_exponents] == [12, 12, 6, 4]  # eq:cost_car
    assert [int(e) for e in des.cost.input_exponents] == [12, 12]


def value_at(g, subs):
    """g at the point subs, to 30 digits (mpmath; the trees repeat sin and cos of the same
    arguments thousands of times, so they are evaluated once each, through sympy.cse)."""
    names = list(subs)
    fn = sp.lambdify(names, g, modules="mpmath", cse=True)
    with mpmath.workdps(30):
        return complex(fn(*[mpmath.mpmathify(sp.N(subs[n], 40)) for n in names]))


def independent_order(f, fields, x, d, max_order):
    """ord_d(f) by brute force over all words of control fields (Sec. 3.2)."""
    subs = dict(zip(x, d))
    level = [f]                    # X_{i1} ... X_{ik} f for every word of length k
    for k in range(max_order + 2):
        if any(abs(value_at(g, subs)) > 1e-20 for g in level):
            return k
        if k <= max_order:
            level = [sum(sp.diff(g, xi) * Xi for xi, Xi in zip(x, X)) for g in level for X in fields]
    return max_order + 2


def test_kinematic_car_steered_setpoint_needs_second_bellaiche_step():
    spec = example("kinematic_car", setpoint=[0, 0, 0, 0.3])
    des = derive(spec)
    x = spec.state_symbols
    d = spec.setpoint
    diff = [sp.simplify(a - b) for a, b in zip(des.privileged.z, des.privileged.y)]
    assert diff[3] != 0, "z4 must differ from y4 at d4 != 0 (Sec. 5.2)"
    assert all(dj == 0 for dj in diff[:3])
    fields = [list(f) for f in spec.vector_fields]
    orders = [independent_order(z, fields, x, d, w) for z, w in zip(des.privileged.z, (1, 1, 2, 3))]
    assert orders == [1, 1, 2, 3]
    # y itself is not privileged there: ord(y4) < w4
    assert independent_order(des.privileged.y[3], fields, x, d, 3) < 3
    J = sp.Matrix(des.privileged.z).jacobian(sp.Matrix(x)).subs(dict(zip(x, d)))
    assert abs(float(J.det())) > 1e-6


# ---------------------------------------------------------------- one trailer (Sec. 5.3)
def test_one_trailer_matches_eq_trafo_1trailer():
    spec = example("one_trailer")
    des = derive(spec)
    S = symbols_of(spec)
    l1 = sp.Rational(19, 100)
    y_paper = [S["x"], S["theta"], -S["y"], l1 * (S["y"] - l1 * S["theta1"])]
    assert des.lie.growth_vector == (2, 3, 4)
    assert des.lie.weights == (1, 1, 2, 3)
    assert_same(des.privileged.y, y_paper)
    assert_same(des.privileged.z, y_paper)
    z1, z2, z3, z4 = zsyms(4)
    assert_same(des.nilpotent.fields[0], [1, 0, -z2, -z3])               # same as eq:approx_car
    assert [int(e) for e in des.cost.state_exponents] == [12, 12, 6, 4]  # eq:cost_1trailer


# ---------------------------------------------------------------- two trailers (Sec. 5.4)
def test_two_trailers_match_sec_5_4_and_eq_approx_2trailer():
    spec = example("two_trailers")
    des = derive(spec)
    S = symbols_of(spec)
    l1 = l2 = sp.Rational(1, 5)
    x2, x4, x5 = S["y"], S["theta1"], S["theta2"]
    y_paper = [S["x"], S["theta"], -x2,
               x2 * (l1 + l2) - x4 * l1 * (l1 + l2) - x5 * l2 ** 2,
               -x2 * l1 * l2 + x4 * l1 ** 2 * l2 + x5 * l1 * l2 ** 2]
    assert des.lie.growth_vector == (2, 3, 4, 5)
    assert des.lie.weights == (1, 1, 2, 3, 4)
    assert des.lie.degree_of_nonholonomy == 4
    assert_same(des.privileged.y, y_paper)
    assert_same(des.privileged.z, y_paper)
    z1, z2, z3, z4, z5 = zsyms(5)
    assert_same(des.nilpotent.fields[0], [1, 0, -z2, -z3, -z4])          # eq:approx_2trailer
    assert_same(des.nilpotent.fields[1], [0, 1, 0, 0, 0])
    assert des.nilpotent.r == (1, 1, 2, 3, 4)
    assert [int(e) for e in des.cost.state_exponents] == [12, 12, 6, 4, 3]   # Sec. 5.4, e
    assert [int(e) for e in des.cost.input_exponents] == [12, 12]            # f
    # the odd exponent is written as |z5|^3
    assert "Abs" in sp.srepr(des.cost.expression(spec.states, spec.inputs))


# ---------------------------------------------------------------- cost degree
def test_explicit_degree_scales_exponents_and_too_small_degree_is_refused():
    spec = example("kinematic_car", cost={"degree": 24})
    des = derive(spec)
    assert [int(e) for e in des.cost.state_exponents] == [24, 24, 12, 8]
    from nhmpc_codegen.derive.spec import SpecError
    with pytest.raises(SpecError, match=r"cost\.degree"):
        derive(example("kinematic_car", cost={"degree": 4}))


# ---------------------------------------------------------------- Lemma 1 (Sec. 2)
@pytest.mark.parametrize("name", ["unicycle", "kinematic_car", "one_trailer", "two_trailers"])
def test_lemma1_witnesses_satisfy_condition(name):
    spec = load_spec(EXAMPLES / f"{name}.yaml")
    des = derive(spec)
    w = des.witnesses
    assert len(w.states) >= 2 and min(w.radii) <= 0.02
    x = spec.state_symbols
    d = [float(v) for v in spec.setpoint]
    G = spec.G
    for rho, x0 in zip(w.radii, w.states):
        dist = sum((a - b) ** 2 for a, b in zip(x0, d)) ** 0.5
        assert dist == pytest.approx(rho, rel=1e-9)
        Gx = G.subs(dict(zip(x, x0)))
        cond = [sum((x0[i] - d[i]) * float(Gx[i, j]) for i in range(spec.n_x)) for j in range(spec.n_u)]
        assert max(abs(c) for c in cond) <= 1e-12


# ---------------------------------------------------------------- design.json
def test_design_json_schema_and_parsable_strings():
    spec = example("kinematic_car")
    dd = design_dict(derive(spec))
    assert list(dd) == ["name", "states", "inputs", "setpoint", "growth_vector", "degree_of_nonholonomy",
                        "weights", "adapted_frame", "privileged_coordinates", "nilpotent_approximation",
                        "homogeneity", "cost", "cost_weights", "quadratic_witnesses", "domain"]
    assert dd["cost_weights"] == {"state_weights": [1e-6, 1.0, 1.0, 1.0],
                                  "input_weights": [1e-9, 1e-9], "source": "spec"}
    assert dd["domain"] == []          # cos/sin only: G is finite everywhere
    assert dd["growth_vector"] == [2, 3, 4] and dd["weights"] == [1, 1, 2, 3]
    assert dd["homogeneity"] == {"r": [1, 1, 2, 3], "s": [1, 1], "tau": 0}
    assert dd["cost"]["state_exponents"] == [12, 12, 6, 4]
    S = {n: sp.Symbol(n, real=True) for n in spec.states}
    z = [sp.parse_expr(e, local_dict=S) for e in dd["privileged_coordinates"]]
    assert_same(z, [S["x"], S["phi"], -S["theta"] / 5, S["y"] / 5])
    Z = {f"z{i}": sp.Symbol(f"z{i}", real=True) for i in range(1, 5)}
    v = [sp.parse_expr(e, local_dict=Z) for e in dd["nilpotent_approximation"]["v"]]
    assert_same(v, [1, 0, -Z["z2"], -Z["z3"]])
