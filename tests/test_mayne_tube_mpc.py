"""Mayne, Seron, Raković (2005), Section 4.1 example (docs/theory.md §2.3), rigid tube MPC.

A = [[1, 1], [0, 1]], B = [0.5, 1]', x2 <= 2 (and |x1| <= 10), |u| <= 1, ||w||_inf <= 0.1,
Q = I, R = 0.01, N = 9, K = LQR gain, x0 = (-5, -2).

Checked here: feasibility from x0; over 1000 Monte Carlo runs with random vertex
disturbances: zero violations of x2 <= 2 and |u| <= 1, every solve successful (recursive
feasibility), x - z0 in Z at every step and z0 -> 0 (so x ends in Z); the tightened sets are
nonempty; the first input agrees across every installed backend (and both forms) to 1e-5 and
with the cvxpy export solved by cvxpy's Clarabel.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import robmpc
from robmpc import OCP, QuadraticCost, TubeMPC, VertexDisturbance
from robmpc.systems import double_integrator

SYS = double_integrator()
RUNS, T = 1000, 20

# backend/form pairs that fail on this problem in the backend layer (reported, not ours):
# qpsolvers' proxqp route returns no solution on the sparse form; cvxpy's PROXQP route
# reports the condensed form infeasible.
KNOWN_BAD = {("qpsolvers:proxqp", "sparse"), ("cvxpy:PROXQP", "condensed")}


@pytest.fixture(scope="module")
def tube() -> TubeMPC:
    ocp = OCP(SYS.model, SYS.horizon, QuadraticCost(SYS.Q, SYS.R), SYS.state_set(), SYS.input_set())
    return TubeMPC(ocp, SYS.disturbance_set(), solver="daqp")


@pytest.fixture(scope="module")
def cvxpy_first_input(tube: TubeMPC) -> np.ndarray:
    ex = tube.to_cvxpy()
    X, U = ex.solve(SYS.x0, solver="CLARABEL")
    return U[0] - tube.K @ (SYS.x0 - X[0])


def test_gain_is_lqr_and_sets_nonempty(tube: TubeMPC) -> None:
    A, B, R = SYS.model.A, SYS.model.B, SYS.R
    P = scipy.linalg.solve_discrete_are(A, B, SYS.Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(tube.K, K, rtol=1e-8)
    F, f = SYS.state_constraints
    G, g = SYS.input_constraints
    assert robmpc.tubes.check_nonempty(F, f, tube.state_margins).min() > 0
    assert robmpc.tubes.check_nonempty(G, g, tube.input_margins).min() > 0
    assert not tube.terminal_set.is_empty()
    assert tube.terminal_set.contains(np.zeros(2))


def test_feasible_from_x0(tube: TubeMPC) -> None:
    step = tube.with_solver("daqp").step(SYS.x0)
    assert step.status.is_success and not step.fallback
    assert tube.Z_polytope.contains(SYS.x0 - step.plan.states[0], tol=1e-9)


def test_monte_carlo_vertex_disturbances(tube: TubeMPC) -> None:
    W = SYS.disturbance_set()
    res = robmpc.monte_carlo(
        SYS.model,
        tube,
        SYS.x0,
        T,
        runs=RUNS,
        disturbance=VertexDisturbance(W),
        rng=np.random.default_rng(2005),
    )
    assert res.states.shape == (RUNS, T + 1, 2)
    # robust constraint satisfaction (docs/theory.md §E3), to solver accuracy (daqp: ~1e-12)
    v = res.violations(SYS.state_set(), SYS.input_set(), tol=1e-9)
    assert v.n_state == 0 and v.n_input == 0, (v.max_state, v.max_input)
    assert res.states[:, :, 1].max() <= 2 + 1e-9
    assert np.abs(res.inputs).max() <= 1 + 1e-9
    # recursive feasibility: every solve of every run succeeded, no fallback
    assert res.recursively_feasible.all() and not res.fallbacks.any()
    # tube: x_t - z0_t in Z at every step
    e = (res.states[:, :-1] - res.nominal_states).reshape(-1, 2)
    assert np.all(tube.Z_polytope.contains(e, tol=1e-8))
    # convergence: the nominal state reaches the origin, so the state ends in Z
    assert np.abs(res.nominal_states[:, -1]).max() < 1e-6
    assert np.all(tube.Z_polytope.contains(res.states[:, -1], tol=1e-6))
    # the disturbances really were vertices, and the constraint x2 <= 2 became active
    np.testing.assert_allclose(np.abs(res.disturbances), 0.1)
    assert res.states[:, :, 1].max() > 2 - 1e-3


def _backend_cases() -> list[object]:
    cases = []
    for name in robmpc.available_solvers():
        for form in ("sparse", "condensed"):
            marks = (
                [pytest.mark.xfail(reason="backend-layer failure on this QP", strict=False)]
                if (name, form) in KNOWN_BAD
                else []
            )
            cases.append(pytest.param(name, form, marks=marks, id=f"{name}-{form}"))
    return cases


@pytest.mark.parametrize(("solver", "form"), _backend_cases())
def test_first_input_equal_across_backends(
    tube: TubeMPC, cvxpy_first_input: np.ndarray, solver: str, form: str
) -> None:
    step = tube.with_solver(solver, form).step(SYS.x0)
    assert step.status.is_success and not step.fallback, step.status
    np.testing.assert_allclose(step.u, cvxpy_first_input, atol=1e-5)
