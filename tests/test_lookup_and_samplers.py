"""Day-one input errors: solver names in the wrong case, ZeroDisturbance given a set.

Each error is a robmpc exception that names the argument and says what to pass; an
installed solver is never reported as "not installed".
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.disturbances import ZeroDisturbance
from robmpc.exceptions import BackendNotFound, DimensionError


@pytest.fixture(scope="module")
def qp():
    return robmpc.QP(np.eye(2), [-1.0, -1.0], np.ones((1, 2)), [-np.inf], [1.0])


@pytest.mark.parametrize(
    ("given", "valid"),
    [
        ("OSQP", "osqp"),
        ("Clarabel", "clarabel"),
        ("DAQP", "daqp"),
        ("qpsolvers:OSQP", "qpsolvers:osqp"),
        ("cvxpy:clarabel", "cvxpy:CLARABEL"),
        ("HiGHS", "qpsolvers:highs"),
    ],
)
def test_wrong_case_names_the_valid_solver_and_never_says_not_installed(qp, given, valid):
    assert valid in robmpc.available_solvers()  # it is installed
    with pytest.raises(BackendNotFound) as info:
        robmpc.solve(qp, given)
    msg = str(info.value)
    assert f"solver={valid!r}" in msg
    assert "not installed" not in msg and "is unknown" not in msg
    assert f"{given!r}" in msg and f"{given} (" not in msg  # the name quoted on its own
    sol = robmpc.solve(qp, valid)  # and the valid name works
    assert sol.status.is_success


def test_wrong_case_solver_in_a_controller_is_the_same_clear_error():
    system = robmpc.systems.double_integrator()
    ocp = robmpc.OCP(
        system.model,
        3,
        robmpc.QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )
    with pytest.raises(BackendNotFound, match="solver='osqp'") as info:
        robmpc.MPC(ocp, solver="OSQP")
    assert "not installed" not in str(info.value)


def test_a_typo_gets_a_close_name():
    with pytest.raises(BackendNotFound, match="'osqp'") as info:
        robmpc.solve(robmpc.QP(np.eye(1), [1.0]), "osqpp")
    assert "unknown" in str(info.value)


def test_zero_disturbance_takes_a_set_or_a_dimension():
    W = robmpc.Polytope.box([-0.1, -0.2, -0.3], [0.1, 0.2, 0.3])
    z = ZeroDisturbance(W)
    assert z.dim == 3
    assert np.array_equal(z.sample(None, (4, 5)), np.zeros((4, 5, 3)))
    assert ZeroDisturbance(np.int64(2)).dim == 2
    for bad in ("2", None, W.vertices(), 2.5, -1, True):
        with pytest.raises(DimensionError, match="ZeroDisturbance"):
            ZeroDisturbance(bad)
