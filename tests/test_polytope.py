"""Tests of robmpc.Polytope against independent LPs, closed forms and sampling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

import robmpc
from robmpc import Ellipsoid, Polytope
from robmpc.exceptions import DimensionError, SetError, ValidationError


def lp_support(H: np.ndarray, h: np.ndarray, d: np.ndarray) -> float:
    """Independent support function: one plain HiGHS LP per direction."""
    res = linprog(-d, A_ub=H, b_ub=h, bounds=[(None, None)] * H.shape[1], method="highs")
    if res.status == 3:
        return np.inf
    assert res.status == 0
    return -res.fun


def random_polytope(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Random bounded polytope containing the origin: random normals plus a bounding box."""
    H = rng.normal(size=(m, n))
    h = rng.uniform(0.2, 2.0, size=m)
    H = np.vstack([H, np.eye(n), -np.eye(n)])
    h = np.concatenate([h, 3 * np.ones(2 * n)])
    return H, h


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_support_matches_independent_lp(n: int) -> None:
    rng = np.random.default_rng(n)
    for _ in range(3):
        H, h = random_polytope(rng, n, 6)
        P = Polytope(H, h)
        D = rng.normal(size=(25, n))
        ref = np.array([lp_support(H, h, d) for d in D])
        got = P.support(D)
        assert got.shape == (25,)
        np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-7)
        assert isinstance(P.support(D[0]), float)
        assert P.support(D[0]) == pytest.approx(ref[0], rel=1e-7, abs=1e-7)


def test_support_of_vertex_polytope_is_max_over_points() -> None:
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(30, 3))
    P = Polytope.from_vertices(pts)
    D = rng.normal(size=(50, 3))
    np.testing.assert_allclose(P.support(D), np.max(D @ pts.T, axis=1), rtol=1e-12, atol=1e-12)
    # The H-representation from qhull describes the same set (check through the LP route).
    Q = Polytope(P.H, P.h)
    np.testing.assert_allclose(
        [lp_support(Q.H, Q.h, d) for d in D], np.max(D @ pts.T, axis=1), rtol=1e-8, atol=1e-8
    )


def test_support_unbounded_is_inf_and_empty_raises() -> None:
    half = Polytope([[1.0, 0.0]], [1.0])
    assert half.support([1.0, 0.0]) == pytest.approx(1.0)
    assert half.support([-1.0, 0.0]) == np.inf
    np.testing.assert_array_equal(half.support([[0.0, 1.0], [2.0, 0.0]]), [np.inf, 2.0])
    assert not half.is_bounded()
    with pytest.raises(SetError, match="unbounded"):
        half.vertices()
    empty = Polytope([[1.0, 0.0], [-1.0, 0.0]], [-1.0, -1.0])  # x <= -1 and x >= 1
    assert empty.is_empty()
    with pytest.raises(SetError, match="empty"):
        empty.support([1.0, 0.0])
    with pytest.raises(SetError, match="empty"):
        empty.chebyshev_center()


def test_box_closed_forms() -> None:
    lb, ub = np.array([-1.0, 0.5, -3.0]), np.array([2.0, 1.0, -1.0])
    B = Polytope.box(lb, ub)
    rng = np.random.default_rng(2)
    D = rng.normal(size=(40, 3))
    ref = np.sum(np.maximum(D * ub, D * lb), axis=1)
    np.testing.assert_allclose(B.support(D), ref, rtol=1e-8, atol=1e-8)
    assert B.volume() == pytest.approx(np.prod(ub - lb), rel=1e-12)
    c, r = B.chebyshev_center()
    assert r == pytest.approx(0.25, abs=1e-8)  # half of the narrowest side
    assert c[1] == pytest.approx(0.75, abs=1e-8)  # unique along the narrowest side
    assert B.contains(c)
    assert B.contains(0.5 * (lb + ub))
    assert not B.contains(ub + 0.01)
    np.testing.assert_array_equal(B.contains(np.array([lb, ub, ub + 1])), [True, True, False])
    assert Polytope.box(-1.0, [1.0, 2.0]).support([0.0, 1.0]) == pytest.approx(2.0)
    with pytest.raises(SetError, match=r"lb\[1\]"):
        Polytope.box([0.0, 2.0], [1.0, 1.0])


def test_chebyshev_center_matches_independent_lp() -> None:
    rng = np.random.default_rng(3)
    for n in (2, 3):
        H, h = random_polytope(rng, n, 7)
        norms = np.linalg.norm(H, axis=1)
        res = linprog(
            np.r_[np.zeros(n), -1.0],
            A_ub=np.hstack([H, norms[:, None]]),
            b_ub=h,
            bounds=[(None, None)] * n + [(0, None)],
            method="highs",
        )
        c, r = Polytope(H, h).chebyshev_center()
        assert r == pytest.approx(res.x[-1], rel=1e-7)
        # The centre may not be unique; check that the ball of radius r around it fits.
        assert np.all(H @ c + r * norms <= h + 1e-7)


def test_from_vertices_prunes_and_contains() -> None:
    rng = np.random.default_rng(4)
    pts = rng.uniform(-1, 1, size=(40, 2))
    P = Polytope.from_vertices(pts)
    V = P.vertices()
    # Every vertex is one of the input points, and every input point is in the hull.
    assert all(np.min(np.linalg.norm(pts - v, axis=1)) < 1e-12 for v in V)
    assert np.all(P.contains(pts))
    # Convex combinations are inside; extreme vertices pushed outward are outside.
    lam = rng.dirichlet(np.ones(len(pts)), size=200)
    assert np.all(P.contains(lam @ pts))
    c = pts.mean(axis=0)
    assert not np.any(P.contains(V + 0.01 * (V - c)))
    # 2-D vertices are counter-clockwise: positive signed area equal to the area.
    x, y = V[:, 0], V[:, 1]
    signed = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert signed > 0
    assert signed == pytest.approx(P.volume(), rel=1e-10)


def test_vertices_of_h_rep_match_known_square() -> None:
    # The square |x|_1 <= 1 as intersections of four half-planes plus a redundant one.
    H = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1], [1, 0]], dtype=float)
    P = Polytope(H, [1, 1, 1, 1, 5])
    V = P.vertices()
    expected = {(1, 0), (0, 1), (-1, 0), (0, -1)}
    assert {tuple(np.round(v, 9) + 0.0) for v in V} == expected
    assert P.volume() == pytest.approx(2.0, rel=1e-12)


def test_lower_dimensional_hull() -> None:
    seg = Polytope.from_vertices([[0.0, 0.0], [1.0, 1.0], [0.5, 0.5]])
    assert seg.vertices().shape == (2, 2)
    assert seg.contains([0.25, 0.25])
    assert not seg.contains([0.25, 0.3])
    assert seg.support([1.0, 0.0]) == pytest.approx(1.0)
    assert seg.volume() == 0.0
    pt = Polytope.from_vertices([[1.0, 2.0, 3.0]])
    assert pt.contains([1.0, 2.0, 3.0]) and not pt.contains([1.0, 2.0, 3.1])


@pytest.mark.parametrize("n", [2, 3])
def test_volume_against_monte_carlo(n: int) -> None:
    rng = np.random.default_rng(10 + n)
    H, h = random_polytope(rng, n, 5)
    P = Polytope(H, h)
    X = rng.uniform(-3, 3, size=(200_000, n))
    frac = np.mean(np.all(X @ H.T <= h, axis=1))
    est = frac * 6.0**n
    se = 6.0**n * np.sqrt(frac * (1 - frac) / X.shape[0])
    assert abs(P.volume() - est) < 5 * se


def test_triangle_area_exact() -> None:
    T = Polytope.from_vertices([[0.0, 0.0], [4.0, 0.0], [1.0, 3.0]])
    assert T.volume() == pytest.approx(6.0, rel=1e-12)


def test_minkowski_sum_support_and_samples() -> None:
    rng = np.random.default_rng(5)
    P = Polytope.from_vertices(rng.normal(size=(8, 2)))
    Q = Polytope(*random_polytope(rng, 2, 4))
    S = P + Q
    D = rng.normal(size=(60, 2))
    ref = np.array([lp_support(P.H, P.h, d) + lp_support(Q.H, Q.h, d) for d in D])
    np.testing.assert_allclose(S.support(D), ref, rtol=1e-7, atol=1e-7)
    a = rng.dirichlet(np.ones(len(P.vertices())), size=300) @ P.vertices()
    b = rng.dirichlet(np.ones(len(Q.vertices())), size=300) @ Q.vertices()
    assert np.all(S.contains(a + b))
    with pytest.raises(SetError, match="not a polytope"):
        P.minkowski_sum(Ellipsoid.ball([0, 0], 1.0))  # type: ignore[arg-type]


@pytest.mark.parametrize("kind", ["box", "ellipsoid", "polytope"])
def test_pontryagin_difference_by_sampling(kind: str) -> None:
    rng = np.random.default_rng(6)
    X = Polytope(*random_polytope(rng, 2, 6)).scale(2.0)
    if kind == "box":
        S = Polytope.box([-0.3, -0.1], [0.2, 0.4])
        s_pts = S.vertices()
    elif kind == "ellipsoid":
        S = Ellipsoid([0.1, 0.0], [[0.2, 0.05], [0.05, 0.1]])
        s_pts = S.boundary_points(400)
    else:
        S = Polytope.from_vertices(0.3 * rng.normal(size=(6, 2)))
        s_pts = S.vertices()
    D = X - S
    assert not D.is_empty()
    # Points of D plus any point of S stay in X.
    c, _ = D.chebyshev_center()
    V = D.vertices()
    xs = np.vstack([V, c + 0.9 * (V - c)])
    for x in xs:
        assert np.all(X.contains(x + s_pts, tol=1e-7))
    # Points just outside D can be pushed out of X by a point of S (maximality).
    for x in V + 0.02 * (V - c):
        assert not D.contains(x)
        # The worst point of S for the violated row: argmax of H_i s over S.
        i = int(np.argmax(D.H @ x - D.h))
        s_worst = s_pts[np.argmax(s_pts @ X.H[i])]
        assert X.H[i] @ (x + s_worst) > X.h[i] - 1e-3 * (kind == "ellipsoid")


def test_affine_map_support_identity() -> None:
    rng = np.random.default_rng(7)
    P = Polytope(*random_polytope(rng, 3, 5))
    D = rng.normal(size=(20, 3))
    t = rng.normal(size=3)
    for M in (rng.normal(size=(3, 3)), rng.normal(size=(2, 3)), np.diag([1.0, 1.0, 0.0])):
        img = P.affine_map(M, t[: M.shape[0]])
        Dm = D[:, : M.shape[0]]
        ref = np.array([lp_support(P.H, P.h, M.T @ d) for d in Dm]) + Dm @ t[: M.shape[0]]
        np.testing.assert_allclose(img.support(Dm), ref, rtol=1e-7, atol=1e-7)
    M = rng.normal(size=(3, 3))
    np.testing.assert_allclose((M @ P).support(D), P.affine_map(M).support(D), atol=1e-7)
    np.testing.assert_allclose(
        P.translate(t).support(D), P.support(D) + D @ t, rtol=1e-8, atol=1e-8
    )
    np.testing.assert_allclose((-2.0 * P).support(D), 2.0 * P.support(-D), atol=1e-7)


def test_remove_redundant() -> None:
    rng = np.random.default_rng(8)
    B = Polytope.box(-np.ones(3), np.ones(3))
    extra_H = np.vstack([2 * np.eye(3), rng.normal(size=(10, 3)) * 0.1, np.ones((1, 3))])
    extra_h = np.concatenate([2 * np.ones(3) + 0.5, np.ones(10), [3.0]])
    P = Polytope(np.vstack([B.H, extra_H]), np.concatenate([B.h, extra_h]))
    R = P.remove_redundant()
    assert R.n_constraints == 6
    D = rng.normal(size=(30, 3))
    np.testing.assert_allclose(R.support(D), B.support(D), rtol=1e-8, atol=1e-8)
    # Duplicates: exactly one copy of a doubled row survives.
    dup = Polytope(np.vstack([B.H, B.H[:1] * 3.0]), np.concatenate([B.h, [3.0]]))
    assert dup.remove_redundant().n_constraints == 6


def test_intersection_and_subset() -> None:
    A = Polytope.box([0, 0], [2, 2])
    B = Polytope.box([1, 1], [3, 3])
    C = A & B
    assert C.volume() == pytest.approx(1.0)
    assert C.is_subset_of(A) and C.is_subset_of(B)
    assert not A.is_subset_of(B)
    assert Polytope.box([5, 5], [6, 6]).intersect(A).is_empty()
    assert C.is_subset_of(Ellipsoid.ball([1.5, 1.5], 0.75))
    assert not C.is_subset_of(Ellipsoid.ball([1.5, 1.5], 0.7))


def test_bad_input_names_argument() -> None:
    with pytest.raises(DimensionError, match="H"):
        Polytope([[1.0, np.nan]], [1.0])
    with pytest.raises(DimensionError, match="h"):
        Polytope(np.eye(2), [1.0, 2.0, 3.0])
    with pytest.raises(DimensionError, match="h"):
        Polytope(np.eye(2), [1.0, np.inf])
    with pytest.raises(DimensionError, match="H"):
        Polytope([1.0, 2.0], [1.0])
    P = Polytope.box([0, 0], [1, 1])
    with pytest.raises(DimensionError, match="d"):
        P.support([1.0, 2.0, 3.0])
    with pytest.raises(DimensionError, match="x"):
        P.contains(np.ones((2, 3)))
    with pytest.raises(DimensionError, match="M"):
        P.affine_map(np.eye(3))
    with pytest.raises(DimensionError, match="other"):
        P.intersect(Polytope.box([0], [1]))
    with pytest.raises(SetError):
        Polytope.from_vertices(np.zeros((0, 2)))
    with pytest.raises(ValidationError):
        Polytope.unit_ball_inf(2, -1.0)
    with pytest.raises(SetError, match="unbounded"):
        Polytope([[1.0, 0.0]], [1.0]).volume()


def test_top_level_exports_and_plot() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    assert robmpc.Polytope is Polytope and "mrpi_outer" in robmpc.__all__
    P = Polytope.from_vertices([[0, 0], [1, 0], [0, 1]])
    fig, ax = plt.subplots()
    out = P.plot(ax=ax, color="C0")
    assert out is ax
    patch = ax.patches[-1]
    xy = patch.get_xy()[:-1]  # closed polygon repeats the first point
    assert {tuple(np.round(p, 12) + 0.0) for p in xy} == {(0, 0), (1, 0), (0, 1)}
    E = Ellipsoid.ball([0.0, 0.0], 2.0)
    E.plot(ax=ax)
    pts = ax.patches[-1].get_xy()
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 2.0, rtol=1e-12)
    plt.close(fig)
    with pytest.raises(DimensionError):
        Polytope.box(-np.ones(3), np.ones(3)).plot()


def test_support_of_badly_conditioned_box_image_matches_closed_form() -> None:
    """A_K^6 W of the Mayne double integrator is a ~1e-12-thin sliver: its support must still
    equal the closed form h_W(M^T d) = sum_i w_i |(M^T d)_i| (an LP on its H-rep fails)."""
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    K = np.array([[0.6609, 1.3261]])
    M = np.linalg.matrix_power(A - B @ K, 6)
    W = Polytope.box([-0.1, -0.1], [0.1, 0.1])
    D = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, -1.0], [0.3, 0.7], [-1.0, 2.0]])
    expected = 0.1 * np.abs(D @ M).sum(axis=1)
    assert np.allclose(W.affine_map(M).support(D), expected, rtol=1e-9, atol=1e-15)


def test_support_lp_of_a_tiny_polytope_in_tiny_directions() -> None:
    """The LP route (dimension > 3, no vertices) rescales rows, right-hand side and directions
    (HiGHS fails on 1e-8 data): a polytope of size 1e-7 in directions of size 1e-9 gives
    1e-16 times the support of the unit-sized polytope in unit directions (homogeneity)."""
    H = np.vstack([np.eye(4), -np.eye(4), [[1.0, 0.2, 0.3, -0.1], [-0.5, -0.5, 0.2, 0.4]]])
    h1 = np.array([1.0, 2.0, 1.5, 1.0, 3.0, 1.0, 2.0, 1.0, 1.2, 2.5])
    D1 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, -1.0, 0.5], [-1.0, -1.0, 0.3, 0.2]])
    ref = np.array(
        [-linprog(-d, A_ub=H, b_ub=h1, bounds=(None, None), method="highs").fun for d in D1]
    )
    tiny = Polytope(H, 1e-7 * h1)
    assert np.allclose(tiny.support(1e-9 * D1), 1e-16 * ref, rtol=1e-7, atol=0.0)
