"""Anytime semantics (nhmpc_runtime.h): a solve cut by the iteration cap (or the deadline)
is never thrown away.  The unconverged iterate's inputs, rolled out through the model, are
applied when they are cheaper than the shifted previous plan, and they become the next
step's warm start.  Deterministic here: the cut is max_iter = k, not a clock."""
from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from nhmpc_codegen.run.controller import Controller

from test_closed_loop import MAX_TIME, backend, built, design_cost, make_spec  # noqa: F401

# the fast tier (`make test`) runs only these; `make check` all (tests/conftest.py)
FAST = (
    'test_cut_solve_never_worse_than_shifted_plan[riccati-2]',
    'test_cut_solve_never_worse_than_shifted_plan[ipopt-2]',
    'test_capped_closed_loop_still_parks[riccati-2]',
    'test_prepare_gives_a_warm_first_step[riccati]',
)

X0 = np.array([0.0, 0.2, 0.0, 0.0])
KICK = np.array([0.0, 0.05, 0.0, 0.0])


def plan_cost(spec, c, x, plan_u):
    """sum_k l(x_k, u_k) dt along plan_u from x, with the library's RK4 (the model's own
    substeps) and the cost expression of the real pipeline (independent of the runtime)."""
    cost = design_cost(spec)
    syms = list(spec.state_symbols) + [sp.Symbol(n, real=True) for n in spec.inputs]
    ell = sp.lambdify(syms, cost.expression(spec.states, spec.inputs), "math")
    total, xk = 0.0, np.asarray(x, float)
    for uk in plan_u:
        total += ell(*xk, *uk) * c.dt
        xk = c.plant_step(xk, uk, c.dt, c.substeps)
    return total


@pytest.mark.parametrize("k", [1, 2, 5])
def test_cut_solve_never_worse_than_shifted_plan(built, k):
    spec = make_spec("kinematic_car")
    with Controller(built("kinematic_car"), max_time=MAX_TIME) as c:
        u, st = c.solve(X0)
        assert st.status in (0, 1)
        x, prev = X0, st
        c.set_options(max_iter=k)
        anytime = cut = 0
        for j in range(6):
            # a 5 cm push sideways every step, so that k iterations do not suffice: from an
            # undisturbed shifted plan the riccati backend's warm solves need 0-1 iterations
            x = c.plant_step(x, u) + KICK * (-1) ** j
            shifted = np.vstack([prev.plan_u[1:], np.zeros((1, c.nu))])
            j_shift = plan_cost(spec, c, x, shifted)
            u, st = c.solve(x)
            assert st.iterations <= k
            if st.status in (0, 1):
                prev = st
                continue
            assert st.status == 2
            cut += 1
            assert st.value <= j_shift * (1 + 1e-9) + 1e-300, (st.value, j_shift)
            # the reported plan is the applied one and its value is its cost
            np.testing.assert_allclose(st.value, plan_cost(spec, c, x, st.plan_u), rtol=1e-9)
            np.testing.assert_array_equal(u, np.clip(st.plan_u[0], c.bounds[:, 0], c.bounds[:, 1]))
            assert st.anytime + st.fallback == 1
            anytime += st.anytime
            prev = st
        # the cut iterates do get applied; with k = 5 the riccati backend's warm solves
        # (rollout line search) may converge within the cap, and then nothing is cut
        assert cut >= 1 or k >= 5
        assert anytime >= 1 or cut == 0


@pytest.mark.parametrize("k", [2, 5])
def test_capped_closed_loop_still_parks(built, k):
    """Every solve capped at k iterations, from a cold start (the first one needs far more):
    the work carries over from step to step, so the car moves within the first steps and the
    value falls by 15 orders of magnitude in the paper's 15 s; the lateral offset y, the hard
    direction, is parked to 2e-5 m (1e-5 before issue 35's expiry of continued solves: a
    solve that has not converged after 16 steps, 32 iterations at k = 2, now counts as
    failed and is solved again cold; the ipopt loop with k = 2 ends at y = 1.05e-5, with the
    expiry at 32 steps as before at 1.8e-6)."""
    out = built("kinematic_car")
    with Controller(out, max_time=MAX_TIME) as c:
        _, cold = c.solve(X0)
    assert cold.status in (0, 1) and cold.iterations > 5 * k
    with Controller(out, max_time=MAX_TIME, max_iter=k) as c:
        x, values, first_move = X0, [], None
        for step in range(60):
            u, st = c.solve(x)
            assert st.iterations <= k
            if first_move is None and np.linalg.norm(u) > 0:
                first_move = step                     # a cut iterate got applied
            values.append(st.value)
            x = c.plant_step(x, u)
    assert first_move is not None and first_move <= 5, first_move
    assert values[-1] <= 1e-15 * values[0], values[::10]
    assert abs(x[1]) <= 2e-5, x


def test_prepare_gives_a_warm_first_step(built):
    """<name>_prepare: the first-solve budget before the loop; the first period's solve then
    starts warm from it (few iterations) and reaches the same first input as a cold solve."""
    out = built("kinematic_car")
    with Controller(out, max_time=MAX_TIME) as c:
        u_cold, cold = c.solve(X0)
    with Controller(out, max_time=MAX_TIME) as c:
        assert c.prepare(X0, budget=MAX_TIME) in (0, 1)
        u, st = c.solve(X0)
    assert st.status in (0, 1)
    assert st.iterations <= 10 < cold.iterations
    np.testing.assert_allclose(u, u_cold, atol=1e-4)
    assert abs(st.value - cold.value) <= 1e-6 * cold.value
