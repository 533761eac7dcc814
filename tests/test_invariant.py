"""Tests of mrpi_outer (RKKM05) and maximal (robust) positively invariant sets."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import robmpc
from robmpc import Ellipsoid, Polytope, mrpi_outer
from robmpc.exceptions import DimensionError, SetError, ValidationError
from robmpc.sets import OuterMRPI, max_positively_invariant, max_robust_positively_invariant

# RKKM05 example (docs/theory.md §2.3).
A_E1 = np.array([[1.0, 1.0], [0.0, 1.0]])
B_E1 = np.array([[1.0], [1.0]])
K_E1 = np.array([[1.17, 1.03]])
A_K = A_E1 - B_E1 @ K_E1
W_E1 = Polytope.box(-np.ones(2), np.ones(2))


def box_support(d: np.ndarray, wbar: np.ndarray) -> np.ndarray:
    """h_W(d) = sum_i wbar_i |d_i| for the box |w_i| <= wbar_i (closed form)."""
    return np.abs(np.atleast_2d(d)) @ wbar


def directions(k: int, seed: int = 0) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, k, endpoint=False)
    rng = np.random.default_rng(seed)
    return np.vstack([np.column_stack([np.cos(t), np.sin(t)]), rng.normal(size=(k, 2))])


@pytest.fixture(scope="module")
def Z_E1() -> OuterMRPI:
    return mrpi_outer(A_K, W_E1, eps=5e-5)


def test_e1_closed_loop_matrix() -> None:
    np.testing.assert_allclose(A_K, [[-0.17, -0.03], [-1.17, -0.03]], atol=1e-15)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A_K).real), [-0.3, 0.1], atol=1e-12)


def test_e1_published_s_and_alpha(Z_E1: OuterMRPI) -> None:
    # Published (RKKM05 / Polyhedra.jl docs): s = 10, alpha ~ 1.9e-5.
    assert Z_E1.s == 10
    assert 1.85e-5 <= Z_E1.alpha <= 1.95e-5
    # Intermediate values of docs/theory.md §2.3.
    np.testing.assert_allclose(Z_E1.alpha_history[:3], [1.2, 0.27, 0.09], rtol=1e-9)
    assert len(Z_E1.alpha_history) == 10
    assert np.all(np.diff(Z_E1.alpha_history) < 0)


def test_e1_alpha_definition_independently(Z_E1: OuterMRPI) -> None:
    # alpha^o(s) = max_i h_W((A^s)^T f_i) / g_i for the box (f_i = +-e_i, g_i = 1).
    As = np.linalg.matrix_power(A_K, Z_E1.s)
    F = np.vstack([np.eye(2), -np.eye(2)])
    assert Z_E1.alpha == pytest.approx(np.max(box_support(F @ As, np.ones(2))), rel=1e-12)

    # The stop test fails at s - 1 and passes at s.
    def M(s: int) -> float:
        sums = sum(
            box_support(
                np.vstack([np.eye(2), -np.eye(2)]) @ np.linalg.matrix_power(A_K, i), np.ones(2)
            )
            for i in range(s)
        )
        return float(np.max(sums))

    eps = 5e-5
    assert Z_E1.alpha <= eps / (eps + M(10))
    assert Z_E1.alpha_history[8] > eps / (eps + M(9))


def test_e1_rpi_by_support_functions(Z_E1: OuterMRPI) -> None:
    # A Z (+) W subset of Z  <=>  h_Z(A^T d) + h_W(d) <= h_Z(d) for all d.
    D = directions(360)
    lhs = Z_E1.support(D @ A_K) + box_support(D, np.ones(2))
    rhs = Z_E1.support(D)
    assert np.all(lhs <= rhs + 1e-9)
    # Z contains F_inf and lies within eps (inf-norm) of it: compare with a long partial sum.
    F_long = sum(box_support(D @ np.linalg.matrix_power(A_K, i), np.ones(2)) for i in range(60))
    assert np.all(Z_E1.support(D) >= F_long - 1e-12)
    assert np.all(Z_E1.support(D) <= F_long + 5e-5 * np.abs(D).sum(axis=1) + 1e-12)


def test_e1_support_is_the_lifted_sum(Z_E1: OuterMRPI) -> None:
    D = directions(50, seed=1)
    ref = sum(box_support(D @ np.linalg.matrix_power(A_K, i), np.ones(2)) for i in range(10))
    np.testing.assert_allclose(Z_E1.support(D), ref / (1 - Z_E1.alpha), rtol=1e-12)
    assert isinstance(Z_E1.support(D[0]), float)


def test_e1_to_polytope_and_contains(Z_E1: OuterMRPI) -> None:
    P = Z_E1.to_polytope()
    D = directions(200, seed=2)
    np.testing.assert_allclose(P.support(D), Z_E1.support(D), rtol=1e-9, atol=1e-9)
    V = P.vertices()
    assert np.all(Z_E1.contains(0.999 * V))
    assert not np.any(Z_E1.contains(1.001 * V))
    rng = np.random.default_rng(3)
    X = rng.uniform(-3, 3, size=(60, 2))
    np.testing.assert_array_equal(Z_E1.contains(X), P.contains(X))
    assert Z_E1.contains(np.zeros(2)) is True


def test_affine_image_of_mrpi(Z_E1: OuterMRPI) -> None:
    # K Z: support h_{KZ}(d) = h_Z(K^T d); used for input tightening.
    KZ = Z_E1.affine_map(K_E1, [0.5])
    for d in (1.0, -1.0):
        assert KZ.support([d]) == pytest.approx(Z_E1.support(d * K_E1[0]) + 0.5 * d, rel=1e-12)
    u_max = Z_E1.support(K_E1[0])
    assert KZ.contains([0.5 + 0.99 * u_max]) and not KZ.contains([0.5 + 1.01 * u_max])


def test_mrpi_general_polytope_w() -> None:
    hexagon = Polytope.from_vertices(
        0.5 * np.array([[np.cos(t), np.sin(t)] for t in np.arange(6) * np.pi / 3]) + [0.1, 0.0]
    )
    A = np.array([[0.6, 0.4], [-0.2, 0.7]])
    Z = mrpi_outer(A, hexagon, eps=1e-4)
    D = directions(180, seed=4)
    # Support of W by brute force over its vertices, independent of the code path.
    hW = np.max(D @ hexagon.vertices().T, axis=1)
    assert np.all(Z.support(D @ A) + hW <= Z.support(D) + 1e-9)
    assert Z.alpha <= 1e-4 and Z.s >= 1


def test_mrpi_bad_input() -> None:
    with pytest.raises(ValidationError, match=r"A_cl.*Schur"):
        mrpi_outer(A_E1, W_E1)
    with pytest.raises(SetError, match="contain the origin"):
        mrpi_outer(A_K, Polytope.box([0.5, -1.0], [1.0, 1.0]))
    with pytest.raises(SetError, match="bounded"):
        mrpi_outer(A_K, Polytope([[1.0, 0.0]], [1.0]))
    with pytest.raises(DimensionError, match="W"):
        mrpi_outer(A_K, Polytope.box(-np.ones(3), np.ones(3)))
    with pytest.raises(DimensionError, match="A_cl"):
        mrpi_outer(np.ones((2, 3)), W_E1)
    with pytest.raises(DimensionError, match="A_cl"):
        mrpi_outer([[0.1, np.nan], [0.0, 0.1]], W_E1)
    with pytest.raises(ValidationError, match="eps"):
        mrpi_outer(A_K, W_E1, eps=0.0)
    with pytest.raises(SetError, match="max_s"):
        mrpi_outer(0.99 * np.eye(2), W_E1, eps=1e-9, max_s=5)


# ---------------------------------------------------------------------------- MPI sets
def dlqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    P = solve_discrete_are(A, B, Q, R)
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


@pytest.fixture(scope="module")
def di_system() -> tuple[np.ndarray, np.ndarray, Polytope]:
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    K = dlqr_gain(A, B, np.eye(2), np.array([[0.1]]))
    A_cl = A - B @ K
    # State box |x1| <= 5, |x2| <= 2 and input |K x| <= 1, all as one polytope in x.
    H = np.vstack([np.eye(2), -np.eye(2), K, -K])
    h = np.array([5.0, 2.0, 5.0, 2.0, 1.0, 1.0])
    return A_cl, K, Polytope(H, h)


def test_mpi_invariant_and_inside_X(di_system) -> None:
    A_cl, _, X = di_system
    O = max_positively_invariant(A_cl, X)
    assert not O.is_empty()
    assert O.is_subset_of(X)
    # Invariance A O subset of O: h_O(A^T H_j) <= h_j for each row of O.
    assert np.all(O.support(O.H @ A_cl) <= O.h + 1e-8)
    # It is a strict subset of X here (the input constraint binds along trajectories).
    assert O.volume() < X.volume() - 1e-3


def test_mpi_is_maximal_by_simulation(di_system) -> None:
    A_cl, _, X = di_system
    O = max_positively_invariant(A_cl, X)
    rng = np.random.default_rng(5)
    pts = rng.uniform([-5, -2], [5, 2], size=(600, 2))
    pts = pts[X.contains(pts)]
    inside = O.contains(pts, tol=-1e-6)  # strictly inside
    outside = ~O.contains(pts, tol=1e-6)
    assert inside.sum() > 20 and outside.sum() > 20

    def stays_in_X(x: np.ndarray, steps: int = 200) -> bool:
        for _ in range(steps):
            if not X.contains(x, tol=1e-9):
                return False
            x = A_cl @ x
        return True

    assert all(stays_in_X(x) for x in pts[inside])
    assert not any(stays_in_X(x) for x in pts[outside])


def test_mpi_trivial_and_not_finitely_determined() -> None:
    X = Polytope.box(-np.ones(2), np.ones(2))
    # A contraction that maps the box into itself: O_inf = X.
    O = max_positively_invariant(0.5 * np.eye(2), X)
    assert O.n_constraints == 4 and O.is_subset_of(X) and X.is_subset_of(O)
    # Rotation by an irrational angle: O_inf is the inscribed disc, not finitely determined.
    th = 1.0
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    with pytest.raises(SetError, match="finitely determined"):
        max_positively_invariant(R, X, max_iter=15)
    with pytest.raises(DimensionError, match="X"):
        max_positively_invariant(np.eye(3) * 0.5, X)
    with pytest.raises(DimensionError, match="A_cl"):
        max_positively_invariant(np.ones((2, 3)), X)


def test_mrpi_robust_invariant_and_maximal(di_system) -> None:
    A_cl, _, X = di_system
    wbar = np.array([0.1, 0.1])
    W = Polytope.box(-wbar, wbar)
    O = max_robust_positively_invariant(A_cl, X, W)
    assert O.is_subset_of(X)
    # Robust invariance A O (+) W subset of O through support functions.
    assert np.all(O.support(O.H @ A_cl) + box_support(O.H, wbar) <= O.h + 1e-8)
    # Smaller than the nominal one; it contains every RPI subset of X, e.g. the mRPI outer
    # approximation of RKKM05.
    O_nom = max_positively_invariant(A_cl, X)
    assert O.is_subset_of(O_nom) and O.volume() < O_nom.volume()
    Z = mrpi_outer(A_cl, W).to_polytope()
    assert Z.is_subset_of(X) and Z.is_subset_of(O)
    # Maximality: from points outside O a worst-case disturbance sequence leaves X.
    rng = np.random.default_rng(6)
    pts = rng.uniform([-5, -2], [5, 2], size=(600, 2))
    pts = pts[X.contains(pts) & ~O.contains(pts, tol=1e-6)]
    assert len(pts) > 20
    HX, hX = X.H, X.h
    for x in pts:
        left = False
        for k in range(1, 80):
            # Row j at step k under the worst disturbance: H_j A^k x + sum_i h_W((A^i)^T H_j).
            Ak = np.linalg.matrix_power(A_cl, k)
            worst = HX @ Ak @ x + sum(
                box_support(HX @ np.linalg.matrix_power(A_cl, i), wbar) for i in range(k)
            )
            if np.any(worst > hX + 1e-9):
                left = True
                break
        assert left


def test_mrpi_robust_with_ellipsoid_and_too_large() -> None:
    A_cl = np.array([[0.5, 0.2], [0.0, 0.6]])
    X = Polytope.box(-np.ones(2), np.ones(2))
    E = Ellipsoid.ball(np.zeros(2), 0.1)
    O = max_robust_positively_invariant(A_cl, X, E)
    D = O.H
    assert np.all(O.support(D @ A_cl) + E.support(D) <= O.h + 1e-8)
    with pytest.raises(SetError, match="empty"):
        max_robust_positively_invariant(A_cl, X, Ellipsoid.ball(np.zeros(2), 0.9))


def test_exported() -> None:
    for name in ("mrpi_outer", "max_positively_invariant", "max_robust_positively_invariant"):
        assert name in robmpc.sets.__all__ and hasattr(robmpc.sets, name)
    assert "mrpi_outer" in robmpc.__all__
