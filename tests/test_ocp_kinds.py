"""robmpc.OCP for the three kinds of model: one set of checks, the kind-specific attributes.

The linear, nonlinear and parameter-affine OCPs share the checks of the horizon, the cost, the
sets, the references and the margins; the nonlinear one fills the terminal LQR of the model
linearized at the terminal reference; ``NonlinearOCP`` is a deprecated alias.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc import OCP, QuadraticCost
from robmpc.cost import riccati_terminal_weight
from robmpc.exceptions import DimensionError, ValidationError
from robmpc.models import (
    LinearModel,
    LinearParameterAffineModel,
    NonlinearModel,
    ParameterAffineModel,
)
from robmpc.ocp import NonlinearOCP
from robmpc.sets import Polytope

N = 5


def _pendulum(x, u):
    return np.stack([x[..., 1], np.sin(x[..., 0]) - 0.1 * x[..., 1] + u[..., 0]], axis=-1)


def _regressor(x, u):
    return np.stack([np.zeros(x.shape[:-1]), x[..., 0]], axis=-1)[..., None]


def _models():
    lin = LinearModel(np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]]))
    nl = NonlinearModel(_pendulum, 2, 1, 0.1, continuous=True)
    pa = ParameterAffineModel(
        lambda x, u: _pendulum(x, u),
        _regressor,
        2,
        1,
        1,
        0.1,
        continuous=True,
    )
    lpa = LinearParameterAffineModel(
        np.array([[1.0, 0.1], [0.0, 1.0]]),
        np.array([[0.0], [0.1]]),
        [np.array([[0.0, 0.0], [0.1, 0.0]])],
        [np.zeros((2, 1))],
    )
    return {"linear": lin, "nonlinear": nl, "parameter_affine": pa, "linear_parameter": lpa}


KINDS = {
    "linear": "linear",
    "nonlinear": "nonlinear",
    "parameter_affine": "parameter_affine",
    "linear_parameter": "parameter_affine",
}


@pytest.fixture(scope="module")
def models():
    return _models()


def _sets():
    X = Polytope.box([-2.0, -3.0], [2.0, 3.0])
    U = Polytope.box([-1.0], [1.0])
    return X, U


def _cost():
    return QuadraticCost(np.eye(2), 0.1 * np.eye(1))


@pytest.mark.parametrize("name", list(KINDS))
def test_kind_and_shared_attributes(models, name) -> None:
    X, U = _sets()
    ocp = OCP(models[name], N, _cost(), state_set=X, input_set=U, state_reference=[0.1, 0.0])
    assert ocp.kind == KINDS[name]
    assert (ocp.nx, ocp.nu, ocp.horizon) == (2, 1, N)
    assert ocp.state_reference.shape == (N + 1, 2)
    assert ocp.input_reference.shape == (N, 1)
    np.testing.assert_array_equal(ocp.F, X.H)
    np.testing.assert_array_equal(ocp.g, U.h)
    if ocp.kind == "linear":
        assert ocp.A is not None and ocp.K_terminal is None and ocp.cost.P is not None
    elif ocp.kind == "nonlinear":
        assert ocp.A is None and ocp.K_terminal.shape == (1, 2) and ocp.cost.P is not None
    else:
        assert ocp.A is None and ocp.K_terminal is None and ocp.cost.P is None


@pytest.mark.parametrize("name", list(KINDS))
def test_one_dimensional_margins_are_the_same_at_every_stage(models, name) -> None:
    """A (m,) margin is accepted for every kind and tiled over the stages."""
    X, U = _sets()
    mu, nu = np.arange(4) * 0.01, np.array([0.1, 0.2])
    ocp = OCP(
        models[name], N, _cost(), state_set=X, input_set=U, state_margins=mu, input_margins=nu
    )
    np.testing.assert_array_equal(ocp.state_margins, np.tile(mu, (N + 1, 1)))
    np.testing.assert_array_equal(ocp.input_margins, np.tile(nu, (N, 1)))
    full = OCP(
        models[name],
        N,
        _cost(),
        state_set=X,
        input_set=U,
        state_margins=np.tile(mu, (N + 1, 1)),
        input_margins=np.tile(nu, (N, 1)),
    )
    np.testing.assert_array_equal(full.tightened_state_bounds(), ocp.tightened_state_bounds())
    np.testing.assert_array_equal(full.tightened_input_bounds(), ocp.tightened_input_bounds())


@pytest.mark.parametrize("name", list(KINDS))
def test_the_same_checks_for_every_kind(models, name) -> None:
    X, U = _sets()
    m = models[name]
    with pytest.raises(ValidationError, match="horizon"):
        OCP(m, 0, _cost())
    with pytest.raises(ValidationError, match="cost"):
        OCP(m, N, "Q")
    with pytest.raises(DimensionError, match="cost"):
        OCP(m, N, QuadraticCost(np.eye(3), np.eye(1)))
    with pytest.raises(DimensionError, match="state_set"):
        OCP(m, N, _cost(), state_set=Polytope.box([-1.0], [1.0]))
    with pytest.raises(DimensionError, match="state_margins"):
        OCP(m, N, _cost(), state_set=X, state_margins=np.zeros((N, 4)))
    with pytest.raises(DimensionError, match="input_margins"):
        OCP(m, N, _cost(), input_set=U, input_margins=np.zeros(3))
    with pytest.raises(ValidationError, match="state_margins given without"):
        OCP(m, N, _cost(), state_margins=np.zeros(4))
    with pytest.raises(DimensionError, match="state_reference"):
        OCP(m, N, _cost(), state_reference=np.zeros((N, 2)))


def test_wrong_model_type_names_the_argument() -> None:
    with pytest.raises(ValidationError, match="model"):
        OCP(np.eye(2), N, _cost())
    with pytest.raises(ValidationError, match="model"):
        OCP(object(), N, _cost())


def test_initial_set_needs_a_linear_model(models) -> None:
    Z = Polytope.box([-0.1, -0.1], [0.1, 0.1])
    assert OCP(models["linear"], N, _cost(), initial_set=Z).free_initial_state
    for name in ("nonlinear", "parameter_affine"):
        with pytest.raises(ValidationError, match="initial_set"):
            OCP(models[name], N, _cost(), initial_set=Z)


def test_linear_only_methods_refuse_other_kinds(models) -> None:
    ocp = OCP(models["nonlinear"], N, _cost(), input_set=_sets()[1])
    with pytest.raises(ValidationError, match="linear"):
        ocp.to_cvxpy()
    with pytest.raises(ValidationError, match="linear"):
        ocp.with_lqr_terminal_set()


def test_nonlinear_terminal_lqr_at_the_terminal_reference(models) -> None:
    m = models["nonlinear"]
    xr, ur = np.array([0.3, 0.0]), np.array([-np.sin(0.3)])
    ocp = OCP(m, N, _cost(), state_reference=xr, input_reference=ur)
    lin = m.linearize(xr, ur)
    K, P = riccati_terminal_weight(lin.A, lin.B, np.eye(2), 0.1 * np.eye(1))
    np.testing.assert_allclose(ocp.K_terminal, K, rtol=0, atol=0)
    np.testing.assert_allclose(ocp.cost.P, P, rtol=0, atol=0)
    # a given P is kept
    P0 = 2 * np.eye(2)
    given = OCP(m, N, QuadraticCost(np.eye(2), 0.1 * np.eye(1), P0))
    np.testing.assert_array_equal(given.cost.P, P0)


def test_replace_keeps_the_kind_and_refreshes_derived(models) -> None:
    X, U = _sets()
    ocp = OCP(models["nonlinear"], N, _cost(), state_set=X, input_set=U)
    longer = ocp.replace(horizon=N + 3, state_margins=np.zeros(4))
    assert longer.kind == "nonlinear" and longer.horizon == N + 3
    assert longer.state_reference.shape == (N + 4, 2)
    assert longer.state_margins.shape == (N + 4, 4)
    np.testing.assert_array_equal(longer.K_terminal, ocp.K_terminal)
    assert ocp.trajectory_cost(np.zeros((N + 1, 2)), np.zeros((N, 1))) == 0.0


def test_nonlinear_ocp_alias_warns_and_returns_an_ocp(models) -> None:
    X, U = _sets()
    mu = np.zeros((N + 1, 4))
    with pytest.warns(DeprecationWarning, match="NonlinearOCP"):
        old = NonlinearOCP(models["nonlinear"], N, _cost(), X, U, None, None, None, mu)
    assert type(old) is OCP and old.kind == "nonlinear"
    np.testing.assert_array_equal(old.state_margins, mu)
    assert isinstance(old, NonlinearOCP)
    assert not isinstance(OCP(models["linear"], N, _cost()), NonlinearOCP)
    assert robmpc.controllers.nonlinear.NonlinearOCP is NonlinearOCP
    with pytest.warns(DeprecationWarning), pytest.raises(ValidationError, match="NonlinearModel"):
        NonlinearOCP(models["linear"], N, _cost())
