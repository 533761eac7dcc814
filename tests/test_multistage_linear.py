"""MultiStageMPC on linear plants: an independent cvxpy scenario formulation, closed loops at
the tree's vertices, every backend, bad input (docs/theory.md §8)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg

import robmpc
from robmpc.controllers import MultiStageMPC
from robmpc.exceptions import DimensionError, OptionError, SetError, ValidationError
from robmpc.models import LinearParameterAffineModel

cp = pytest.importorskip("cvxpy")

A0 = np.array([[1.0, 0.1], [0.0, 1.0]])
B0 = np.array([[0.005], [0.1]])
A1 = np.array([[0.0, 0.0], [0.0, 0.05]])
B1 = np.array([[0.0], [0.02]])
TH_LO, TH_HI = -1.0, 1.0
W_HI = np.array([0.02, 0.02])
Q, R = np.eye(2), np.array([[0.1]])
X_BOX = (np.array([-5.0, -1.2]), np.array([5.0, 1.2]))
U_MAX = 1.0


def plant() -> LinearParameterAffineModel:
    return LinearParameterAffineModel(A0, B0, [A1], [B1])


def terminal_weight() -> np.ndarray:
    return scipy.linalg.solve_discrete_are(A0, B0, Q, R)


def make_ocp(N: int, terminal_box: float | None = None) -> robmpc.OCP:
    Pf = terminal_weight()
    term = None
    if terminal_box is not None:
        term = robmpc.Polytope.box([-terminal_box] * 2, [terminal_box] * 2)
    return robmpc.OCP(
        plant(),
        N,
        robmpc.QuadraticCost(Q, R, Pf),
        state_set=robmpc.Polytope.box(*X_BOX),
        input_set=robmpc.Polytope.box([-U_MAX], [U_MAX]),
        terminal_set=term,
    )


def cvxpy_tree(x0, N, Rh, thetas, ws, weights=None, terminal_box=None):
    """The same tree written per scenario, with explicit non-anticipativity constraints.

    Scenario s has the realization sequence of the s-th element of
    itertools.product(range(M), repeat=Rh), the last one held to the end of the horizon;
    realization (i, j) = (thetas[i], ws[j]). States X[k] (S, 2), inputs U[k] (S, 1) per stage.
    """
    real = list(itertools.product(thetas, ws))  # (theta, w) pairs, theta slowest
    M = len(real)
    seqs = [tuple(s) + (s[-1],) * (N - Rh) for s in itertools.product(range(M), repeat=Rh)]
    S = len(seqs)
    wts = np.full(S, 1.0 / S) if weights is None else np.asarray(weights) / np.sum(weights)
    sq = np.sqrt(wts)[:, None]
    Pf = terminal_weight()
    Lq, Lr, Lp = np.linalg.cholesky(Q), np.linalg.cholesky(R), np.linalg.cholesky(Pf)
    X = [cp.Variable((S, 2)) for _ in range(N + 1)]
    U = [cp.Variable((S, 1)) for _ in range(N)]
    cons = [X[0] == np.tile(x0, (S, 1))]
    obj = 0
    seq = np.array(seqs)
    for k in range(N):
        for r, (th, w) in enumerate(real):
            idx = np.flatnonzero(seq[:, k] == r)
            if idx.size == 0:
                continue
            A = A0 + th * A1
            B = B0 + th * B1
            cons.append(X[k + 1][idx] == X[k][idx] @ A.T + U[k][idx] @ B.T + np.tile(w, (idx.size, 1)))
        cons += [X[k + 1] <= np.tile(X_BOX[1], (S, 1)), X[k + 1] >= np.tile(X_BOX[0], (S, 1))]
        cons += [cp.abs(U[k]) <= U_MAX]
        obj += cp.sum_squares(cp.multiply(sq, X[k] @ Lq)) + cp.sum_squares(cp.multiply(sq, U[k] @ Lr))
        # non-anticipativity: scenarios with the same realizations before stage k share u_k
        first: dict[tuple[int, ...], int] = {}
        lead = np.array([first.setdefault(tuple(sq_[:k]), s) for s, sq_ in enumerate(seqs)])
        cons.append(U[k] == U[k][lead])
    obj += cp.sum_squares(cp.multiply(sq, X[N] @ Lp))
    if terminal_box is not None:
        cons.append(cp.abs(X[N]) <= terminal_box)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver="PIQP", eps_abs=1e-11, eps_rel=1e-11)
    assert prob.status == "optimal"
    return prob.value, U[0].value[0]


THETAS = [TH_LO, TH_HI]
WS = [np.array(v) for v in itertools.product(*[(-h, h) for h in W_HI])]


@pytest.mark.parametrize("Rh", [1, 2, 3])
def test_cost_and_first_input_match_cvxpy(Rh):
    N = 3
    x0 = np.array([2.0, 0.4])
    ctrl = MultiStageMPC(
        make_ocp(N, terminal_box=3.0),
        parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
        disturbance_set=robmpc.Polytope.box(-W_HI, W_HI),
        robust_horizon=Rh,
        preset="high",
    )
    assert ctrl.tree.n_scenarios == 8**Rh
    step = ctrl.step(x0)
    assert step.success
    J_ref, u_ref = cvxpy_tree(x0, N, Rh, THETAS, WS, terminal_box=3.0)
    assert abs(step.info["cost"] - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.allclose(step.u, u_ref, atol=1e-6)
    # the weighted cost is the weighted sum of the scenario costs
    Xs, Us = step.info["tree_states"], step.info["tree_inputs"]
    Jsum = np.mean([ctrl.cost.trajectory_cost(Xs[s], Us[s]) for s in range(Xs.shape[0])])
    assert abs(Jsum - J_ref) <= 1e-6 * max(1.0, abs(J_ref))


def test_user_weights_match_cvxpy():
    N, Rh = 3, 1
    x0 = np.array([-1.5, 0.8])
    wts = np.arange(1.0, 9.0)
    ctrl = MultiStageMPC(
        make_ocp(N),
        parameter_set=[[TH_LO], [TH_HI]],
        disturbance_set=np.array(WS),  # explicit points: the order of the weights
        robust_horizon=Rh,
        weights=wts,
        preset="high",
    )
    step = ctrl.step(x0)
    J_ref, u_ref = cvxpy_tree(x0, N, Rh, THETAS, WS, weights=wts)
    assert abs(step.info["cost"] - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.allclose(step.u, u_ref, atol=1e-6)
