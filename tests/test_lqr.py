"""dlqr against independent references: Riccati iteration, DARE residual, python-control."""

from __future__ import annotations

import numpy as np
import pytest

from robmpc.exceptions import DimensionError, ModelError, RobMPCError, ValidationError
from robmpc.lqr import dlqr, is_stabilizable


def riccati_iteration(A, B, Q, R, S=None, iters=20000, tol=1e-14):
    """Independent reference: iterate the Riccati difference equation to its fixed point."""
    nx, nu = B.shape
    S = np.zeros((nx, nu)) if S is None else S
    P = Q.copy()
    for _ in range(iters):
        G = R + B.T @ P @ B
        K = np.linalg.solve(G, B.T @ P @ A + S.T)
        Pn = A.T @ P @ A - (A.T @ P @ B + S) @ K + Q
        if np.max(np.abs(Pn - P)) <= tol * max(1.0, np.max(np.abs(P))):
            P = Pn
            break
        P = Pn
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)
    return K, P


def dare_residual(A, B, Q, R, P, S=None):
    S = np.zeros(B.shape) if S is None else S
    G = R + B.T @ P @ B
    res = A.T @ P @ A - (A.T @ P @ B + S) @ np.linalg.solve(G, B.T @ P @ A + S.T) + Q - P
    return np.max(np.abs(res)) / max(1.0, np.max(np.abs(P)))


def test_double_integrator_against_riccati_iteration():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    Q, R = np.eye(2), np.array([[0.01]])
    K, P, poles = dlqr(A, B, Q, R)
    K_ref, P_ref = riccati_iteration(A, B, Q, R)
    assert K.shape == (1, 2) and P.shape == (2, 2)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    np.testing.assert_allclose(P, P_ref, rtol=1e-9)
    assert dare_residual(A, B, Q, R, P) < 1e-10
    np.testing.assert_allclose(
        np.sort_complex(poles), np.sort_complex(np.linalg.eigvals(A - B @ K))
    )
    assert np.all(np.abs(poles) < 1)


def test_theory_e1_lqr_gain():
    # docs/theory.md §7, example E1: for A=[[1,1],[0,1]], B=[[1],[1]], Q=I, R=0.01 the LQR
    # gain is [0.6136, 0.9962]
    K, _, _ = dlqr([[1, 1], [0, 1]], [[1], [1]], np.eye(2), 0.01)
    np.testing.assert_allclose(K, [[0.6136, 0.9962]], atol=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_mimo_against_control_and_iteration(seed):
    control = pytest.importorskip("control")
    rng = np.random.default_rng(seed)
    nx, nu = 5, 2
    A = rng.normal(size=(nx, nx)) * 0.6
    B = rng.normal(size=(nx, nu))
    C = rng.normal(size=(nx, nx))
    Q = C.T @ C + 0.1 * np.eye(nx)
    D = rng.normal(size=(nu, nu))
    R = D.T @ D + 0.5 * np.eye(nu)
    S = 0.05 * rng.normal(size=(nx, nu))
    K, P, poles = dlqr(A, B, Q, R, S)
    Kc, Pc, Ec = control.dlqr(A, B, Q, R, S)
    np.testing.assert_allclose(K, Kc, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(P, Pc, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(Ec), atol=1e-8)
    K_ref, _ = riccati_iteration(A, B, Q, R, S)
    np.testing.assert_allclose(K, K_ref, rtol=1e-7, atol=1e-9)
    assert dare_residual(A, B, Q, R, P, S) < 1e-10


def test_not_stabilizable_raises_model_error():
    A = np.diag([1.5, 0.5])
    B = np.array([[0.0], [1.0]])  # unstable mode 1.5 not reachable
    assert not is_stabilizable(A, B)
    with pytest.raises(ModelError, match="stabilizable"):
        dlqr(A, B, np.eye(2), 1.0)
    # an uncontrollable but stable mode is fine
    _, _, poles = dlqr(np.diag([0.5, 1.5]), [[0.0], [1.0]], np.eye(2), 1.0)
    assert np.all(np.abs(poles) < 1)


def test_bad_inputs_name_the_argument():
    A = np.eye(2)
    B = np.ones((2, 1))
    with pytest.raises(DimensionError, match="A"):
        dlqr(np.ones((2, 3)), B, np.eye(2), 1.0)
    with pytest.raises(DimensionError, match="B"):
        dlqr(A, np.ones((3, 1)), np.eye(2), 1.0)
    with pytest.raises(ValidationError, match="Q"):
        dlqr(A, B, -np.eye(2), 1.0)
    with pytest.raises(ValidationError, match="R"):
        dlqr(A, B, np.eye(2), 0.0)
    with pytest.raises(ValidationError, match="Q"):
        dlqr(A, B, [[1.0, 2.0], [0.0, 1.0]], 1.0)  # not symmetric
    with pytest.raises(DimensionError, match="Q"):
        dlqr(A, B, np.eye(3), 1.0)
    with pytest.raises(DimensionError, match="A"):
        dlqr([[1.0, np.nan], [0.0, 1.0]], B, np.eye(2), 1.0)
    with pytest.raises(ValidationError, match=r"\[\[Q, S\]"):
        dlqr(A, B, np.eye(2), 1.0, S=[[5.0], [5.0]])
    with pytest.raises(RobMPCError):
        dlqr(A, B, np.eye(2), np.eye(2))
