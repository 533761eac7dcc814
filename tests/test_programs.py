"""Programs: QP / SOCP construction and checks, qpsolvers interop, cones, Layout."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from robmpc import QP
from robmpc.exceptions import DimensionError, ValidationError
from robmpc.programs import SOCP, Layout, RotatedSecondOrderCone, SecondOrderCone

qpsolvers = pytest.importorskip("qpsolvers")


def _random_qp(rng, n=5, m=4):
    M = rng.standard_normal((n, n))
    P = M @ M.T + 0.1 * np.eye(n)
    A = rng.standard_normal((m, n))
    return P, rng.standard_normal(n), A, -np.ones(m), np.ones(m)


def test_dense_and_sparse_input_agree():
    rng = np.random.default_rng(0)
    P, q, A, l, u = _random_qp(rng)
    a = QP(P, q, A, l, u)
    b = QP(sp.csr_matrix(P), q, sp.coo_matrix(A), l, u)
    assert sp.isspmatrix_csc(a.P) and sp.isspmatrix_csc(a.A)
    assert np.allclose(a.P.toarray(), P) and np.allclose(b.P.toarray(), P)
    assert np.allclose(a.A.toarray(), b.A.toarray())
    assert (a.n, a.m) == (5, 4)
    assert a.P.has_sorted_indices and a.A.has_sorted_indices


def test_defaults_and_broadcasting():
    qp = QP(np.eye(3), np.zeros(3), np.eye(3), l=None, u=2.0)
    assert np.all(qp.l == -np.inf) and np.all(qp.u == 2.0)
    lp = QP(None, np.ones(2), np.eye(2), 0.0, 1.0)
    assert lp.P.nnz == 0 and lp.P.shape == (2, 2)
    free = QP(np.eye(2), np.ones(2))
    assert free.m == 0 and free.A.shape == (0, 2)


def test_explicit_zeros_of_sparse_input_are_kept():
    A = sp.csc_matrix((np.array([1.0, 0.0, 2.0]), (np.array([0, 1, 1]), np.array([0, 0, 1]))))
    qp = QP(np.eye(2), np.zeros(2), A, -np.ones(2), np.ones(2))
    assert qp.A.nnz == 3  # the explicit zero at (1, 0) is part of the pattern
    P = sp.csc_matrix((np.array([1.0, 0.0, 0.0, 1.0]), ([0, 0, 1, 1], [0, 1, 0, 1])))
    assert QP(P, np.zeros(2)).P.nnz == 4


def test_nearly_symmetric_P_is_symmetrized():
    P = np.array([[2.0, 1.0], [1.0 + 1e-12, 2.0]])
    qp = QP(P, np.zeros(2))
    assert np.array_equal(qp.P.toarray(), qp.P.toarray().T)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"P": np.array([[1.0, 0], [0, -1.0]])}, ValidationError, "positive semidefinite"),
        ({"P": np.array([[1.0, 1.0], [0.0, 1.0]])}, ValidationError, "upper triangular"),
        ({"P": np.array([[1.0, 2.0], [0.5, 1.0]])}, ValidationError, "symmetric"),
        ({"q": np.array([np.nan, 0.0])}, DimensionError, "q contains NaN"),
        ({"q": np.array([np.inf, 0.0])}, DimensionError, "q contains NaN or inf"),
        ({"l": np.array([2.0, 0.0]), "u": np.array([1.0, 1.0])}, ValidationError, "row 0"),
        ({"l": np.array([np.nan, 0.0])}, DimensionError, "l contains NaN"),
        ({"q": np.zeros(3)}, DimensionError, "q has length 3"),
        ({"A": np.ones((2, 3))}, DimensionError, "A must have shape"),
        ({"u": np.ones(3)}, DimensionError, "u must have shape"),
        ({"P": np.ones((2, 3))}, DimensionError, "square"),
        ({"A": np.array([[np.nan, 1.0], [0, 1]])}, DimensionError, "A contains NaN"),
        ({"u": np.array([-np.inf, 1.0]), "l": np.array([-np.inf, 0.0])}, ValidationError, "inf"),
    ],
)
def test_bad_input_raises_naming_the_argument(kwargs, exc, match):
    args = {
        "P": np.eye(2),
        "q": np.zeros(2),
        "A": np.eye(2),
        "l": -np.ones(2),
        "u": np.ones(2),
    }
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        QP(**args)


def test_large_sparse_non_psd_P_detected_without_dense_eig():
    n = 2000
    rng = np.random.default_rng(1)
    # tridiagonal, not diagonally dominant, with one negative direction
    main = np.full(n, 2.0)
    off = np.full(n - 1, -1.5)
    P = sp.diags([off, main, off], [-1, 0, 1], format="csc")
    with pytest.raises(ValidationError, match="positive semidefinite"):
        QP(P, rng.standard_normal(n))
    ok = sp.diags([np.full(n - 1, -1.0), main, np.full(n - 1, -1.0)], [-1, 0, 1], format="csc")
    QP(ok, np.zeros(n))  # PSD (Laplacian-like), accepted by the Gershgorin test
    # PSD, not diagonally dominant, nearly singular: the sparse LDL^T inertia test accepts it
    L2 = (ok @ ok).tocsc()
    QP(L2, np.zeros(n))
    with pytest.raises(ValidationError, match="eigenvalue"):
        QP((L2 - 1e-3 * sp.eye(n)).tocsc(), np.zeros(n))


def test_qpsolvers_roundtrip_and_npz(tmp_path):
    rng = np.random.default_rng(2)
    n = 4
    M = rng.standard_normal((n, n))
    prob = qpsolvers.Problem(
        M @ M.T + np.eye(n),
        rng.standard_normal(n),
        rng.standard_normal((3, n)),
        np.ones(3),
        np.ones((1, n)),
        np.array([0.5]),
        -np.ones(n),
        np.ones(n),
    )
    qp = QP.from_qpsolvers(prob)
    assert qp.m == 3 + 1 + n
    ref = qpsolvers.solve_problem(prob, "quadprog")
    assert ref.found
    back = qp.to_qpsolvers(dense=True)
    again = qpsolvers.solve_problem(back, "quadprog")
    assert np.allclose(again.x, ref.x, atol=1e-8)

    if not hasattr(qpsolvers.Problem, "save"):
        pytest.skip("this qpsolvers has no Problem.save")
    path = tmp_path / "small.npz"
    prob.save(str(path))
    loaded = QP.load_npz(path)
    assert loaded.m == qp.m
    assert np.allclose(loaded.P.toarray(), qp.P.toarray())
    assert np.allclose(loaded.A.toarray(), qp.A.toarray())
    assert np.array_equal(loaded.l, qp.l) and np.array_equal(loaded.u, qp.u)

    # optional entries saved as None are skipped
    prob2 = qpsolvers.Problem(np.eye(2), np.ones(2), None, None, np.ones((1, 2)), np.array([1.0]))
    prob2.save(str(tmp_path / "eq_only.npz"))
    eq = QP.load_npz(tmp_path / "eq_only.npz")
    assert eq.m == 1 and eq.l[0] == eq.u[0] == 1.0


def test_to_qpsolvers_rejects_socp():
    soc = SOCP(np.eye(2), np.zeros(2), cones=[SecondOrderCone(np.eye(2))])
    with pytest.raises(ValidationError, match="QPs only"):
        soc.to_qpsolvers()


def test_second_order_cone_residual_and_shapes():
    G = np.vstack([np.zeros(2), np.eye(2)])
    c = SecondOrderCone(G, [1.0, 0.0, 0.0])  # ||x|| <= 1
    assert c.dim == 3 and c.n == 2
    assert c.residual([0.6, 0.0]) == 0.0
    assert c.residual([3.0, 4.0]) == pytest.approx(4.0)
    with pytest.raises(DimensionError):
        SecondOrderCone(np.zeros((0, 2)))
    with pytest.raises(DimensionError, match="columns"):
        SOCP(np.eye(3), np.zeros(3), cones=[c])


def test_rotated_cone_reformulation_is_exact():
    rng = np.random.default_rng(3)
    k, n = 4, 4
    G = rng.standard_normal((k, n))
    g = rng.standard_normal(k)
    rot = RotatedSecondOrderCone(G, g)
    soc = rot.to_soc()
    for _ in range(500):
        x = rng.standard_normal(n) * 2
        a, b, *w = G @ x + g
        inside_rot = a >= 0 and b >= 0 and 2 * a * b >= np.dot(w, w)
        s = soc.G @ x + soc.g
        inside_soc = np.linalg.norm(s[1:]) <= s[0]
        if abs(2 * a * b - np.dot(w, w)) > 1e-9 and abs(a) > 1e-9 and abs(b) > 1e-9:
            assert inside_rot == inside_soc
    prog = SOCP(np.eye(n), np.zeros(n), cones=[rot])
    assert isinstance(prog.cones[0], SecondOrderCone)
    with pytest.raises(DimensionError):
        RotatedSecondOrderCone(np.ones((1, 2)))


def test_layout_roundtrip():
    lay = Layout()
    xs = lay.add("states", (3, 2))
    us = lay.add("inputs", (2, 1))
    s = lay.add("slack", 1)
    assert (xs, us, s) == (slice(0, 6), slice(6, 8), slice(8, 9))
    assert (
        lay.size == 9 and lay.slice("inputs") == us and lay.names == ["states", "inputs", "slack"]
    )
    x = np.arange(9.0)
    parts = lay.unpack(x)
    assert parts["states"].shape == (3, 2) and parts["inputs"].shape == (2, 1)
    assert np.array_equal(parts["states"].ravel(), x[:6])
    assert np.array_equal(lay.pack(parts), x)
    with pytest.raises(ValidationError):
        lay.add("states", 2)
    with pytest.raises(DimensionError):
        lay.unpack(np.zeros(3))
    with pytest.raises(KeyError, match="states"):
        lay.slice("nope")


def test_load_npz_never_drops_a_pickled_sparse_matrix(tmp_path) -> None:
    """qpsolvers.Problem.save pickles a sparse G: without allow_pickle the loader must refuse
    (not drop the constraints); with it, the QP has its constraint and the closed-form optimum."""
    import qpsolvers
    import scipy.sparse as sp

    import robmpc

    path = tmp_path / "sparse_G.npz"
    qpsolvers.Problem(
        np.eye(2), np.array([-1.0, -1.0]), sp.csc_matrix(np.ones((1, 2))), np.array([1.0])
    ).save(str(path))
    with pytest.raises(robmpc.exceptions.ValidationError, match="allow_pickle=True"):
        robmpc.QP.load_npz(path)
    qp = robmpc.QP.load_npz(path, allow_pickle=True)
    assert qp.m == 1
    # min 1/2|x|^2 - x1 - x2 s.t. x1 + x2 <= 1  ->  x = (1/2, 1/2)
    assert np.allclose(robmpc.solve(qp, "clarabel", preset="high").x, [0.5, 0.5], atol=1e-7)


def test_cone_values_order_and_round_trip():
    """cone_values() = concatenated CSC data / offsets per cone; with_cone_values inverts it."""
    import scipy.sparse as sp

    from robmpc.programs import SOCP, SecondOrderCone

    G1 = sp.csc_matrix(np.array([[0.0, 1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 3.0]]))
    G2 = sp.csc_matrix(np.array([[1.0, 0.0, 0.0], [0.0, 4.0, 5.0]]))
    prog = SOCP(np.eye(3), np.ones(3), cones=[SecondOrderCone(G1, [1, 0, 0]), SecondOrderCone(G2)])
    Gx, g = prog.cone_values()
    # CSC data is column-major: G1 -> 2, 1, 3; G2 -> 1, 4, 5
    np.testing.assert_array_equal(Gx, [2.0, 1.0, 3.0, 1.0, 4.0, 5.0])
    np.testing.assert_array_equal(g, [1.0, 0.0, 0.0, 0.0, 0.0])
    assert (prog.cone_nnz, prog.cone_rows) == (6, 5)
    new = prog.with_cone_values(Gx=10 * Gx, g=g + 1)
    np.testing.assert_array_equal(new.cones[1].G.toarray(), 10 * G2.toarray())
    np.testing.assert_array_equal(new.cones[0].g, [2.0, 1.0, 1.0])
    np.testing.assert_array_equal(prog.cones[1].G.toarray(), G2.toarray())  # original kept
    x = np.array([0.1, -0.2, 0.3])
    assert new.cones[0].residual(x) == SecondOrderCone(10 * G1.toarray(), g[:3] + 1).residual(x)
