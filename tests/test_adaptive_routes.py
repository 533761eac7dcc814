"""AdaptiveSLMPC's inputs do not depend on the SOCP backend (docs/theory.md §5.6).

The tube centre ``z`` of the adaptive SOCP is not unique at the optimum (the cost sees it only
through ``K z``), so a successive linearization along ``z`` made the iterates depend on which
optimal point a solver returned. The controller now relinearizes along the point-estimate
prediction, which is unique; three independent SOCP routes (clarabel natively, clarabel and
ECOS through cvxpy) must then give the same inputs and the same prediction over a closed
loop, while their tube centres may differ. ``preset="high"`` (tolerances 1e-9): at the
default 1e-6 ECOS's own solution error is of the order of the tolerance asked for.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.systems.cstr import cstr_equilibrium

pytest.importorskip("cvxpy")
pytest.importorskip("ecos")

ROUTES = ("clarabel", "cvxpy:CLARABEL", "cvxpy:ECOS")
STEPS = 5


def _controller(solver: str) -> robmpc.AdaptiveSLMPC:
    """The controller of notebooks/make_03.py with horizon 10."""
    sysc = robmpc.systems.cstr(dt=0.1, Tc_bounds=(250.0, 350.0))
    pm = sysc.parameter_model
    p0 = sysc.params

    def target(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        prm = robmpc.systems.CSTRParameters(k0=p0.k0 * theta[0], dH=p0.dH * theta[1] / theta[0])
        eq = cstr_equilibrium(350.0, prm)
        return sysc.to_scaled_state(eq[:2]), np.atleast_1d(sysc.to_scaled_input(eq[2]))

    ocp = robmpc.OCP(
        pm,
        10,
        robmpc.QuadraticCost(np.eye(2), np.eye(1)),
        state_set=robmpc.Polytope.box(sysc.x_lb, sysc.x_ub),
        input_set=robmpc.Polytope.box(sysc.u_lb, sysc.u_ub),
    )
    return robmpc.AdaptiveSLMPC(
        ocp,
        robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
        0.005,
        x_ref=sysc.x_ref,
        u_ref=sysc.u_ref,
        region=([-0.6, -0.6], [0.6, 0.6]),
        settings=robmpc.AdaptiveSettings(rho=0.95, terminal="none"),
        target=target,
        rng=np.random.default_rng(0),
        solver=solver,
        preset="high",
    )


def _closed_loop(solver: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """(u, prediction states, prediction inputs, plan states) of 5 steps from (0.5, -0.5).

    Plant: the Euler model with a parameter other than the prior centre plus a seeded uniform
    disturbance.
    """
    ctrl = _controller(solver)
    pm = ctrl.model
    theta_true = np.array([1.03, 0.975])
    w = np.random.default_rng(1).uniform(-0.005, 0.005, size=(STEPS, 2))
    x = np.array([0.5, -0.5])
    out = []
    for k in range(STEPS):
        res = ctrl.step(x)
        assert res.status.is_success and not res.fallback, (solver, k, res.status)
        pred = ctrl._last_prediction
        assert pred is not None and res.plan is not None
        # the prediction starts at the measured state with the applied input (tube law)
        np.testing.assert_allclose(pred.states[0], x, rtol=0, atol=0)
        np.testing.assert_allclose(pred.inputs[0], res.u, rtol=0, atol=1e-12)
        out.append((res.u.copy(), pred.states.copy(), pred.inputs.copy(), res.plan.states.copy()))
        x = pm.step(x, res.u, theta_true) + w[k]
    return out


@pytest.fixture(scope="module")
def loops() -> dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]]:
    return {s: _closed_loop(s) for s in ROUTES}


@pytest.mark.parametrize("route", ROUTES[1:])
def test_routes_give_the_same_inputs_and_prediction(
    loops: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]], route: str
) -> None:
    # before the fix the first inputs were 1.14106 / 1.14273 / 1.14134 (differences ~1.7e-3)
    for k, (ref, got) in enumerate(zip(loops["clarabel"], loops[route])):
        np.testing.assert_allclose(got[0], ref[0], rtol=0, atol=1e-6, err_msg=f"u, step {k}")
        np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=1e-6, err_msg=f"zh, step {k}")
        # the later predicted inputs carry ECOS's solution error amplified a little by K
        np.testing.assert_allclose(got[2], ref[2], rtol=0, atol=2e-6, err_msg=f"uh, step {k}")


def test_tube_centre_is_not_what_is_compared(
    loops: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]],
) -> None:
    """The tube centres differ between routes (the reason for linearizing along zh)."""
    gap = max(
        float(np.max(np.abs(a[3] - b[3])))
        for r in ROUTES[1:]
        for a, b in zip(loops["clarabel"], loops[r])
    )
    assert gap > 1e-4


def test_next_guess_is_the_shifted_prediction() -> None:
    """The next step linearizes along the prediction shifted with the terminal law, once per
    shift of the plan (a fallback shifts the plan once more)."""
    ctrl = _controller("clarabel")
    x = np.array([0.5, -0.5])
    ctrl.step(x)
    pred = ctrl._last_prediction
    assert pred is not None and ctrl.last_plan is not None
    Zh, Uh = pred.states, pred.inputs
    K, xr, ur, c = ctrl.design.K, ctrl.x_r, ctrl.u_r, ctrl.parameter_set.center
    N = ctrl.N

    def law(z: np.ndarray) -> np.ndarray:
        return ur - K @ (z - xr)

    Z, V = ctrl._guess(x)
    np.testing.assert_allclose(Z, Zh[1:], rtol=0, atol=1e-14)
    np.testing.assert_allclose(V, np.vstack([Uh[1:], law(Zh[N])]), rtol=0, atol=1e-14)
    # what Controller.step does after a failed solve: the plan is shifted once more
    ctrl._last_plan = ctrl.shift_plan(ctrl.last_plan)
    Z2, V2 = ctrl._guess(x)
    zN1 = ctrl.model.step(Zh[N], law(Zh[N]), c)
    np.testing.assert_allclose(Z2, np.vstack([Zh[2:], zN1]), rtol=0, atol=1e-14)
    np.testing.assert_allclose(V2, np.vstack([Uh[2:], law(Zh[N]), law(zN1)]), rtol=0, atol=1e-14)
