"""Tests of robmpc.Ellipsoid against closed forms, sampling and an independent SDP-free check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robmpc import Ellipsoid
from robmpc.exceptions import DimensionError, SetError, ValidationError


def random_pd(rng: np.random.Generator, n: int, floor: float = 0.05) -> np.ndarray:
    L = rng.normal(size=(n, n))
    return L @ L.T + floor * np.eye(n)


def sampled_ratio(E1: Ellipsoid, E2: Ellipsoid, k: int = 200_000) -> float:
    """Max of sqrt((x-c1)^T P1^{-1} (x-c1)) over boundary samples x of E2 (independent)."""
    n = E1.dim
    if n == 2:  # uniform angle grid on the circle
        t = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
        U = np.column_stack([np.cos(t), np.sin(t)])
    else:
        U = np.random.default_rng(0).normal(size=(k, n))
        U /= np.linalg.norm(U, axis=1, keepdims=True)
    L2 = np.linalg.cholesky(E2.shape)  # any factor P2 = L L^T gives the same set
    X = E2.center + U @ L2.T
    Y = X - E1.center
    q = np.einsum("ij,ij->i", Y, np.linalg.solve(E1.shape, Y.T).T)
    return float(np.sqrt(q.max()))


def test_support_closed_form_and_sampling() -> None:
    rng = np.random.default_rng(1)
    for n in (1, 2, 3, 5):
        P = random_pd(rng, n)
        c = rng.normal(size=n)
        E = Ellipsoid(c, P)
        D = rng.normal(size=(30, n))
        ref = D @ c + np.sqrt(np.einsum("ij,jk,ik->i", D, P, D))
        np.testing.assert_allclose(E.support(D), ref, rtol=1e-12)
        assert E.support(D[0]) == pytest.approx(ref[0], rel=1e-12)
        # Sampled points never exceed the support value, and get close to it.
        U = rng.normal(size=(20_000, n))
        U /= np.linalg.norm(U, axis=1, keepdims=True)
        X = c + U @ np.linalg.cholesky(P).T
        samp = np.max(D @ X.T, axis=1)
        assert np.all(samp <= E.support(D) + 1e-9)
        if n <= 2:
            np.testing.assert_allclose(samp, E.support(D), rtol=1e-3, atol=1e-3)


def test_contains_inside_outside() -> None:
    rng = np.random.default_rng(2)
    P = random_pd(rng, 3)
    c = rng.normal(size=3)
    E = Ellipsoid(c, P)
    U = rng.normal(size=(500, 3))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    L = np.linalg.cholesky(P)
    assert np.all(E.contains(c + 0.999 * U @ L.T))
    assert not np.any(E.contains(c + 1.001 * U @ L.T))
    assert E.contains(c) and isinstance(E.contains(c), bool)


def test_boundary_points_lie_on_boundary() -> None:
    E = Ellipsoid([1.0, -2.0], [[4.0, 1.0], [1.0, 2.0]])
    X = E.boundary_points(64)
    assert X.shape == (64, 2)
    Y = X - E.center
    q = np.einsum("ij,ij->i", Y, np.linalg.solve(E.shape, Y.T).T)
    np.testing.assert_allclose(q, 1.0, rtol=1e-12)
    with pytest.raises(DimensionError):
        Ellipsoid.ball(np.zeros(3), 1.0).boundary_points()


def test_volume_closed_form_and_monte_carlo() -> None:
    E = Ellipsoid([0.0, 0.0], np.diag([9.0, 4.0]))
    assert E.volume() == pytest.approx(math.pi * 3 * 2, rel=1e-12)
    assert Ellipsoid.ball(np.zeros(3), 2.0).volume() == pytest.approx(4 / 3 * math.pi * 8)
    rng = np.random.default_rng(3)
    P = random_pd(rng, 3, floor=0.3)
    E3 = Ellipsoid(np.zeros(3), P)
    half = np.sqrt(np.diag(P))  # bounding box half-widths: h_E(e_i)
    X = rng.uniform(-half, half, size=(200_000, 3))
    frac = np.mean(E3.contains(X))
    box = np.prod(2 * half)
    se = box * np.sqrt(frac * (1 - frac) / X.shape[0])
    assert abs(E3.volume() - frac * box) < 5 * se


def test_affine_map_support_identity() -> None:
    rng = np.random.default_rng(4)
    E = Ellipsoid(rng.normal(size=3), random_pd(rng, 3))
    M = rng.normal(size=(2, 3))
    t = rng.normal(size=2)
    img = E.affine_map(M, t)
    D = rng.normal(size=(20, 2))
    np.testing.assert_allclose(img.support(D), E.support(D @ M) + D @ t, rtol=1e-10)
    with pytest.raises(SetError, match="full row rank"):
        E.affine_map(np.vstack([M, M[:1]]))
    np.testing.assert_allclose((2.0 * np.eye(3) @ E).support(D @ M), 2 * E.support(D @ M))


def test_ball_and_chebyshev() -> None:
    B = Ellipsoid.ball([1.0, 2.0], 3.0)
    assert B.support([0.0, 1.0]) == pytest.approx(5.0)
    E = Ellipsoid([0.0, 0.0], np.diag([4.0, 0.25]))
    c, r = E.chebyshev_center()
    assert r == pytest.approx(0.5) and np.allclose(c, 0)
    with pytest.raises(ValidationError, match="radius"):
        Ellipsoid.ball([0.0], 0.0)


def test_contains_ellipsoid_balls_closed_form() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        n = int(rng.integers(1, 5))
        c1, c2 = rng.normal(size=n), rng.normal(size=n)
        r1, r2 = rng.uniform(0.5, 3.0), rng.uniform(0.1, 2.0)
        B1, B2 = Ellipsoid.ball(c1, r1), Ellipsoid.ball(c2, r2)
        # Exact: B2 in B1 iff |c2 - c1| + r2 <= r1; smallest scaling about c1 is (|dc| + r2)/r1.
        ratio = (np.linalg.norm(c2 - c1) + r2) / r1
        assert B1.containment_ratio(B2) == pytest.approx(ratio, rel=1e-9)
        if abs(ratio - 1) > 1e-6:
            assert B1.contains_ellipsoid(B2) == (ratio < 1)


@pytest.mark.parametrize("seed", range(6))
def test_contains_ellipsoid_against_dense_sampling(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    E1 = Ellipsoid(rng.normal(size=2), random_pd(rng, 2))
    E2 = Ellipsoid(E1.center + 0.3 * rng.normal(size=2), 0.3 * random_pd(rng, 2))
    r = E1.containment_ratio(E2)
    samp = sampled_ratio(E1, E2)
    assert samp <= r + 1e-9
    assert r == pytest.approx(samp, rel=1e-4)
    # Scaling E1 about its centre by the ratio makes it (just) contain E2.
    grown = Ellipsoid(E1.center, (r * 1.001) ** 2 * E1.shape)
    shrunk = Ellipsoid(E1.center, (r * 0.999) ** 2 * E1.shape)
    assert grown.contains_ellipsoid(E2)
    assert not shrunk.contains_ellipsoid(E2)


def test_contains_ellipsoid_3d_sampling_and_hard_case() -> None:
    rng = np.random.default_rng(7)
    E1 = Ellipsoid(np.zeros(3), random_pd(rng, 3))
    E2 = Ellipsoid(0.2 * rng.normal(size=3), 0.2 * random_pd(rng, 3))
    r = E1.containment_ratio(E2)
    samp = sampled_ratio(E1, E2, 300_000)
    assert samp <= r + 1e-9
    assert r == pytest.approx(samp, rel=5e-3)
    # Hard case of the trust-region problem: the offset b = (0, 0.05) has no component along
    # the dominant axis of A^T A = diag(0.81, 0.01), so the multiplier sits at lambda_max.
    E1 = Ellipsoid.ball([0.0, 0.0], 1.0)
    E2 = Ellipsoid([0.0, 0.05], np.diag([0.81, 0.01]))
    assert E1.containment_ratio(E2) == pytest.approx(sampled_ratio(E1, E2, 200_000), rel=1e-8)
    # Identical and concentric scaled ellipsoids.
    P = random_pd(rng, 3)
    E = Ellipsoid(np.ones(3), P)
    assert E.containment_ratio(E) == pytest.approx(1.0, rel=1e-9)
    assert E.containment_ratio(Ellipsoid(np.ones(3), 0.25 * P)) == pytest.approx(0.5, rel=1e-9)
    assert E.contains_ellipsoid(E)


def test_minkowski_sum_outer_contains_sum() -> None:
    rng = np.random.default_rng(8)
    E1 = Ellipsoid(rng.normal(size=2), random_pd(rng, 2))
    E2 = Ellipsoid(rng.normal(size=2), random_pd(rng, 2))
    S = E1.minkowski_sum_outer(E2)
    D = rng.normal(size=(200, 2))
    assert np.all(S.support(D) >= E1.support(D) + E2.support(D) - 1e-12)
    a, b = E1.boundary_points(100), E2.boundary_points(100)
    assert np.all(S.contains((a[:, None, :] + b[None, :, :]).reshape(-1, 2), tol=1e-9))


def test_bad_input() -> None:
    with pytest.raises(ValidationError, match="shape"):
        Ellipsoid([0.0, 0.0], [[1.0, 0.0], [0.0, -1.0]])
    with pytest.raises(ValidationError, match="shape"):
        Ellipsoid([0.0, 0.0], [[1.0, 0.5], [0.0, 1.0]])  # not symmetric
    with pytest.raises(ValidationError, match="shape"):
        Ellipsoid([0.0, 0.0], np.zeros((2, 2)))
    with pytest.raises(DimensionError, match="shape"):
        Ellipsoid([0.0, 0.0], np.eye(3))
    with pytest.raises(DimensionError, match="center"):
        Ellipsoid([0.0, np.nan], np.eye(2))
    with pytest.raises(DimensionError, match="shape"):
        Ellipsoid([0.0, 0.0], [[1.0, np.inf], [np.inf, 1.0]])
    E = Ellipsoid.ball([0.0, 0.0], 1.0)
    with pytest.raises(DimensionError, match="d"):
        E.support(np.ones((3, 3)))
    with pytest.raises(DimensionError):
        E.contains_ellipsoid(Ellipsoid.ball([0.0], 1.0))


def test_containment_ratio_with_a_vanishing_centre_offset() -> None:
    """Regression (found by hypothesis): an offset of 1e-150 must not give 0/0 in the secular
    equation; the ratio of two equal balls is exactly 1."""
    a = Ellipsoid([0.0, 0.0], 0.05 * np.eye(2))
    b = Ellipsoid([9.324150794440966e-150, 0.0], 0.05 * np.eye(2))
    assert a.containment_ratio(b) == pytest.approx(1.0, abs=1e-12)
    assert a.contains_ellipsoid(b)
