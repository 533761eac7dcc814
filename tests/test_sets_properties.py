"""Property-based tests (hypothesis) for set operations and for bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from robmpc import Ellipsoid, Polytope, RobMPCError
from robmpc.exceptions import DimensionError, ValidationError

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

coord = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)


@st.composite
def point_clouds(draw: st.DrawFn, n: int | None = None) -> np.ndarray:
    n = draw(st.integers(2, 3)) if n is None else n
    k = draw(st.integers(n + 1, 9))
    V = draw(arrays(np.float64, (k, n), elements=coord))
    # Avoid nearly flat clouds (they are handled, but make ratios of tiny volumes flaky).
    Y = V - V.mean(axis=0)
    assume(np.linalg.svd(Y, compute_uv=False)[-1] > 0.2)
    return V


@st.composite
def ellipsoids(draw: st.DrawFn, n: int) -> Ellipsoid:
    L = draw(arrays(np.float64, (n, n), elements=st.floats(-2, 2)))
    c = draw(arrays(np.float64, (n,), elements=coord))
    return Ellipsoid(c, L @ L.T + 0.05 * np.eye(n))


def unit_dirs(n: int, k: int = 64, seed: int = 0) -> np.ndarray:
    D = np.random.default_rng(seed).normal(size=(k, n))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


@SETTINGS
@given(point_clouds(), st.data())
def test_support_of_hull_is_max_over_points(V: np.ndarray, data: st.DataObject) -> None:
    P = Polytope.from_vertices(V)
    D = unit_dirs(V.shape[1])
    np.testing.assert_allclose(P.support(D), np.max(D @ V.T, axis=1), atol=1e-9)
    # The H-representation alone (LP route) gives the same support function.
    Q = Polytope(P.H, P.h)
    np.testing.assert_allclose(Q.support(D), np.max(D @ V.T, axis=1), atol=1e-7)
    # Every input point is inside; every point of the hull satisfies all support bounds.
    assert np.all(P.contains(V, tol=1e-9))
    lam = np.random.default_rng(1).dirichlet(np.ones(len(V)), size=20)
    X = lam @ V
    assert np.all(X @ D.T <= P.support(D) + 1e-9)


@SETTINGS
@given(st.integers(2, 3).flatmap(lambda n: st.tuples(point_clouds(n), point_clouds(n))))
def test_minkowski_sum_support_is_additive(pair: tuple[np.ndarray, np.ndarray]) -> None:
    V1, V2 = pair
    P, Q = Polytope.from_vertices(V1), Polytope.from_vertices(V2)
    D = unit_dirs(V1.shape[1])
    np.testing.assert_allclose((P + Q).support(D), P.support(D) + Q.support(D), atol=1e-9)


@SETTINGS
@given(st.integers(2, 3).flatmap(lambda n: st.tuples(point_clouds(n), point_clouds(n))))
def test_pontryagin_difference_properties(pair: tuple[np.ndarray, np.ndarray]) -> None:
    V1, V2 = pair
    P = Polytope.from_vertices(3.0 * V1)
    S = Polytope.from_vertices(0.2 * V2)
    D = P - S
    # (P (+) S) (-) S == P (exact for convex P): compare support functions.
    back = (P + S) - S
    dirs = unit_dirs(P.dim)
    np.testing.assert_allclose(back.support(dirs), P.support(dirs), atol=1e-7)
    if D.is_empty():
        return
    # (P (-) S) (+) S is inside P: every vertex of D plus every vertex of S lies in P.
    if D.chebyshev_center()[1] < 1e-6:
        return  # flat difference: no vertex enumeration from its H-representation
    VD, VS = D.vertices(), S.vertices()
    sums = (VD[:, None, :] + VS[None, :, :]).reshape(-1, P.dim)
    assert np.all(P.contains(sums, tol=1e-7))


@SETTINGS
@given(point_clouds(), st.data())
def test_affine_map_support_identity(V: np.ndarray, data: st.DataObject) -> None:
    n = V.shape[1]
    P = Polytope.from_vertices(V)
    p = data.draw(st.integers(1, n))
    M = data.draw(arrays(np.float64, (p, n), elements=st.floats(-2, 2)))
    t = data.draw(arrays(np.float64, (p,), elements=coord))
    D = unit_dirs(p)
    np.testing.assert_allclose(P.affine_map(M, t).support(D), P.support(D @ M) + D @ t, atol=1e-8)


@SETTINGS
@given(st.integers(1, 4).flatmap(lambda n: st.tuples(ellipsoids(n), ellipsoids(n))))
def test_ellipsoid_properties(pair: tuple[Ellipsoid, Ellipsoid]) -> None:
    E1, E2 = pair
    n = E1.dim
    D = unit_dirs(n)
    # Support closed form and the outer Minkowski sum bound.
    ref = D @ E1.center + np.sqrt(np.einsum("ij,jk,ik->i", D, E1.shape, D))
    np.testing.assert_allclose(E1.support(D), ref, rtol=1e-10, atol=1e-10)
    S = E1.minkowski_sum_outer(E2)
    assert np.all(S.support(D) >= E1.support(D) + E2.support(D) - 1e-9)
    # Containment ratio: scaling E1 about its centre by r makes it contain E2, and r is tight
    # (its support functions then dominate E2's, with equality approached in some direction).
    r = E1.containment_ratio(E2)
    big = Ellipsoid(E1.center, (r * (1 + 1e-6)) ** 2 * E1.shape)
    assert big.contains_ellipsoid(E2)
    assert np.all(big.support(D) >= E2.support(D) - 1e-9)
    if r > 1e-3:
        small = Ellipsoid(E1.center, (r * (1 - 1e-3)) ** 2 * E1.shape)
        assert not small.contains_ellipsoid(E2)
    # Self containment is exact.
    assert E1.containment_ratio(E1) == pytest.approx(1.0, rel=1e-9)


@SETTINGS
@given(
    st.integers(1, 4),
    st.integers(1, 5),
    st.sampled_from([np.nan, np.inf, -np.inf]),
    st.data(),
)
def test_bad_entries_raise_dimension_error(n: int, m: int, bad: float, data: st.DataObject) -> None:
    H = np.ones((m, n))
    h = np.ones(m)
    i, j = data.draw(st.integers(0, m - 1)), data.draw(st.integers(0, n - 1))
    Hb = H.copy()
    Hb[i, j] = bad
    with pytest.raises(DimensionError, match="H"):
        Polytope(Hb, h)
    hb = h.copy()
    hb[i] = bad
    with pytest.raises(DimensionError, match="h"):
        Polytope(H, hb)
    c = np.zeros(n)
    c[j] = bad
    with pytest.raises(DimensionError, match="center"):
        Ellipsoid(c, np.eye(n))
    B = Polytope.box(-np.ones(n), np.ones(n))
    d = np.ones(n)
    d[j] = bad
    with pytest.raises(DimensionError, match="d"):
        B.support(d)


@SETTINGS
@given(st.integers(1, 4), st.integers(1, 4))
def test_shape_mismatch_raises(n: int, k: int) -> None:
    assume(n != k)
    B = Polytope.box(-np.ones(n), np.ones(n))
    E = Ellipsoid.ball(np.zeros(n), 1.0)
    for S in (B, E):
        with pytest.raises(DimensionError):
            S.support(np.ones(k))
        with pytest.raises(DimensionError):
            S.contains(np.ones((3, k)))
    with pytest.raises(DimensionError, match="h"):
        Polytope(np.ones((n, 2)), np.ones(k))
    with pytest.raises(DimensionError, match="shape"):
        Ellipsoid(np.zeros(n), np.eye(k))
    with pytest.raises(DimensionError):
        B.pontryagin_difference(Ellipsoid.ball(np.zeros(k), 0.1))


@SETTINGS
@given(arrays(np.float64, (3, 3), elements=st.floats(-2, 2)))
def test_non_pd_shape_raises_validation_error(L: np.ndarray) -> None:
    S = L @ L.T
    w, Q = np.linalg.eigh(S)
    w[0] = -abs(w[0]) - 0.1  # make one eigenvalue negative
    bad = (Q * w) @ Q.T
    with pytest.raises(ValidationError, match="shape"):
        Ellipsoid(np.zeros(3), bad)
    with pytest.raises(RobMPCError):
        Ellipsoid(np.zeros(3), bad + np.triu(np.ones((3, 3)), 1))  # also non-symmetric
