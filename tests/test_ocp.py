"""OCP description and cost: validation at construction, terminal ingredients."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import robmpc
from robmpc import OCP, QuadraticCost
from robmpc.exceptions import DimensionError, OptionError, TighteningError, ValidationError
from robmpc.models import LinearModel
from robmpc.ocp import SoftConstraints
from robmpc.sets import Polytope

A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.5], [1.0]])


@pytest.fixture
def model() -> LinearModel:
    return LinearModel(A, B)


@pytest.fixture
def cost() -> QuadraticCost:
    return QuadraticCost(np.eye(2), 0.01 * np.eye(1))


def X() -> Polytope:
    return Polytope(np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0]]), np.array([2.0, 10.0, 10.0]))


def U() -> Polytope:
    return Polytope.box([-1.0], [1.0])


def test_cost_validation() -> None:
    with pytest.raises(ValidationError, match="R must be positive definite"):
        QuadraticCost(np.eye(2), np.zeros((1, 1)))
    with pytest.raises(ValidationError, match="Q must be positive semidefinite"):
        QuadraticCost(np.diag([1.0, -1.0]), np.eye(1))
    with pytest.raises(ValidationError, match="symmetric"):
        QuadraticCost(np.array([[1.0, 1.0], [0.0, 1.0]]), np.eye(1))
    with pytest.raises(DimensionError):
        QuadraticCost(np.eye(2), np.eye(1), S=np.ones((3, 1)))
    with pytest.raises(ValidationError):  # [[Q, S], [S', R]] not PSD
        QuadraticCost(np.eye(2), np.eye(1), S=np.array([[5.0], [0.0]]))


def test_terminal_weight_defaults_to_dare(model: LinearModel, cost: QuadraticCost) -> None:
    ocp = OCP(model, 5, cost)
    P = scipy.linalg.solve_discrete_are(A, B, np.eye(2), 0.01 * np.eye(1))
    assert ocp.cost.P is not None
    np.testing.assert_allclose(ocp.cost.P, P, rtol=1e-8)
    # an explicit P is kept
    ocp2 = OCP(model, 5, QuadraticCost(np.eye(2), np.eye(1), P=3 * np.eye(2)))
    np.testing.assert_array_equal(ocp2.cost.P, 3 * np.eye(2))


@pytest.mark.parametrize("N", [0, -3, 2.5, True])
def test_bad_horizon(model: LinearModel, cost: QuadraticCost, N: object) -> None:
    with pytest.raises(ValidationError, match="horizon"):
        OCP(model, N, cost)  # type: ignore[arg-type]


def test_wrong_dimensions(model: LinearModel, cost: QuadraticCost) -> None:
    with pytest.raises(DimensionError, match="state_set"):
        OCP(model, 5, cost, state_set=Polytope.box([-1.0] * 3, [1.0] * 3))
    with pytest.raises(DimensionError, match="input_set"):
        OCP(model, 5, cost, input_set=Polytope.box([-1.0] * 2, [1.0] * 2))
    with pytest.raises(DimensionError, match="terminal_set"):
        OCP(model, 5, cost, terminal_set=Polytope.box([-1.0], [1.0]))
    with pytest.raises(DimensionError, match="cost"):
        OCP(model, 5, QuadraticCost(np.eye(3), np.eye(1)))
    with pytest.raises(DimensionError, match="state_reference"):
        OCP(model, 5, cost, state_reference=np.zeros((5, 2)))  # needs N+1 rows
    with pytest.raises(DimensionError, match="input_reference"):
        OCP(model, 5, cost, input_reference=np.zeros((5, 2)))
    with pytest.raises(DimensionError, match="state_margins"):
        OCP(model, 5, cost, state_set=X(), state_margins=np.zeros((5, 3)))


def test_references_broadcast(model: LinearModel, cost: QuadraticCost) -> None:
    ocp = OCP(model, 4, cost, state_reference=[1.0, 2.0], input_reference=0.5)
    assert ocp.state_reference.shape == (5, 2)
    np.testing.assert_array_equal(ocp.state_reference[3], [1.0, 2.0])
    np.testing.assert_array_equal(ocp.input_reference, 0.5 * np.ones((4, 1)))
    xr, ur = ocp.references(np.arange(10.0).reshape(5, 2), None)
    assert xr[4, 1] == 9.0 and ur[0, 0] == 0.5


def test_replace_and_soft(model: LinearModel, cost: QuadraticCost) -> None:
    ocp = OCP(model, 4, cost, X(), U(), soft_state=True)
    assert isinstance(ocp.soft_state, SoftConstraints)
    with pytest.raises(OptionError, match="unknown OCP field"):
        ocp.replace(horizn=3)
    o2 = ocp.replace(horizon=7)
    assert o2.horizon == 7 and o2.state_reference.shape == (8, 2)
    with pytest.raises(ValidationError):
        SoftConstraints(weight=-1.0)
    with pytest.raises(OptionError):
        OCP(model, 4, cost, soft_state="yes")  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="model"):
        OCP("not a model", 4, cost)


def test_lqr_terminal_ingredients_invariant(model: LinearModel, cost: QuadraticCost) -> None:
    ti = robmpc.lqr_terminal_ingredients(model, cost, X(), U())
    K, Xf = ti.K, ti.terminal_set
    A_K = A - B @ K
    V = Xf.vertices()
    # invariance: A_K maps every vertex into Xf; constraints hold on Xf
    assert np.all(Xf.contains(V @ A_K.T, tol=1e-7))
    assert np.all(X().contains(V, tol=1e-7))
    assert np.all(np.abs(V @ K.T) <= 1 + 1e-7)
    # maximality: a point just outside Xf leaves X or U within some steps
    c, _ = Xf.chebyshev_center()
    d = V[0] - c
    x = c + 1.05 * d
    bad = False
    for _ in range(200):
        if not X().contains(x) or abs(float(K @ x)) > 1 + 1e-9:
            bad = True
            break
        x = A_K @ x
    assert bad


def test_terminal_ingredients_empty_raise(model: LinearModel, cost: QuadraticCost) -> None:
    with pytest.raises(TighteningError):
        robmpc.lqr_terminal_ingredients(
            model, cost, X(), U(), state_margin=[3.0, 0.0, 0.0], input_margin=[0.0, 0.0]
        )


def test_with_lqr_terminal_set_recursive_feasibility(
    model: LinearModel, cost: QuadraticCost
) -> None:
    """Nominal MPC with the LQR terminal set: feasible at every step of the nominal loop."""
    ocp = OCP(model, 5, cost, X(), U()).with_lqr_terminal_set()
    ti = robmpc.lqr_terminal_ingredients(model, cost, X(), U())
    np.testing.assert_allclose(ocp.terminal_set.h, ti.terminal_set.h)
    tr = robmpc.simulate(model, robmpc.MPC(ocp, solver="daqp"), [-5.0, -2.0], 25)
    assert tr.all_feasible and tr.violations(X(), U(), tol=1e-9).count == 0
    assert np.linalg.norm(tr.states[-1]) < 1e-3


def test_lifted_set_from_a_flat_mrpi_keeps_e_and_the_inflation() -> None:
    """LiftedSet.from_mrpi of mrpi_outer's set for a flat E W (E of shape (3, 1)) is the
    inflated sum (1 - alpha)^-1 sum_i A^i (E W + delta B_inf), by its closed-form support."""
    from robmpc import Polytope, mrpi_outer
    from robmpc.ocp import LiftedSet

    A = np.array([[0.6, 0.2, 0.0], [0.0, 0.5, 0.1], [0.1, 0.0, 0.4]])
    E = np.array([[1.0], [0.5], [0.0]])
    W = Polytope.box([-1e-3], [1e-3])
    Z = mrpi_outer(A, W, 1e-3, E=E)
    assert Z.inflation > 0.0  # E W is a segment: mrpi_outer inflated it
    lifted = LiftedSet.from_mrpi(Z)
    rng = np.random.default_rng(3)
    D = rng.normal(size=(20, 3))
    powers = [np.linalg.matrix_power(A, i) for i in range(Z.s)]
    closed = np.array(
        [
            sum(
                1e-3 * abs(d @ Ai @ E[:, 0]) + Z.inflation * np.abs(Ai.T @ d).sum() for Ai in powers
            )
            / (1.0 - Z.alpha)
            for d in D
        ]
    )
    np.testing.assert_allclose(lifted.support(D), closed, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(lifted.support(D), Z.support(D), rtol=1e-10, atol=1e-15)
    with pytest.raises(robmpc.exceptions.SetError, match="un-mapped"):
        LiftedSet.from_mrpi(Z.affine_map(np.eye(3), np.ones(3)))
