"""Tests of robmpc.estimation against closed forms, the examples of docs/theory.md §7 and
independent solvers."""

from __future__ import annotations

import math
from types import SimpleNamespace

import cvxpy as cp
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from robmpc.estimation import (
    ProjectedLMS,
    RLSPointEstimator,
    RLSRadiusEstimator,
    SetMembershipEstimator,
    min_volume_weight,
    obe_fusion_update,
    obe_strip_update,
    obe_update,
    project_onto_ellipsoid,
    strip_update_nested,
)
from robmpc.exceptions import DimensionError, EstimationError, OptionError
from robmpc.sets.ellipsoid import Ellipsoid


def sample_in_ellipsoid(E: Ellipsoid, k: int, rng: np.random.Generator) -> np.ndarray:
    """k points uniformly distributed in E."""
    m = E.dim
    u = rng.normal(size=(k, m))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    u *= rng.uniform(size=(k, 1)) ** (1.0 / m)
    L = np.linalg.cholesky(E.shape)
    return E.center + u @ L.T


def inside(E: Ellipsoid, X: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    D = X - E.center
    return np.einsum("ij,ij->i", D, np.linalg.solve(E.shape, D.T).T) <= 1.0 + tol


def random_spd(m: int, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    A = rng.normal(size=(m, m))
    return scale * (A @ A.T + 0.3 * np.eye(m))


# ------------------------------------------------------------------------------------- E3


def test_E3_case1_exact_values() -> None:
    E0 = Ellipsoid(np.zeros(2), np.eye(2))
    r = obe_strip_update(E0, [1.0, 0.0], 0.5, 0.2)
    assert r.updated and r.consistent
    assert r.q == pytest.approx(17.75, abs=1e-12)
    np.testing.assert_allclose(r.ellipsoid.center, [0.473333333333, 0.0], atol=1e-9)
    np.testing.assert_allclose(r.P, np.diag([0.8 / 15.0, 1.0]), atol=1e-12)  # 0.053333
    assert r.sigma2 == pytest.approx(1.473333333333, abs=1e-9)
    np.testing.assert_allclose(r.ellipsoid.shape, r.sigma2 * r.P, rtol=1e-12)
    assert np.linalg.det(r.ellipsoid.shape) == pytest.approx(0.115771259, abs=1e-8)
    # touches (0.3, +-0.954): on the boundary of the new ellipsoid
    p = np.array([0.3, math.sqrt(1 - 0.09)])
    d = p - r.ellipsoid.center
    assert float(d @ np.linalg.solve(r.ellipsoid.shape, d)) == pytest.approx(1.0, abs=1e-12)


def test_E3_case2_no_update() -> None:
    E0 = Ellipsoid(np.zeros(2), np.eye(2))
    r = obe_strip_update(E0, [0.1, 0.0], 0.0, 0.5)
    assert not r.updated and r.consistent and r.q == 0.0
    assert r.ellipsoid is E0
    assert obe_update(E0, [0.1, 0.0], 0.0, 0.5) is E0


@pytest.mark.parametrize("m", [2, 3, 4, 5])
def test_qstar_matches_bruteforce_logdet(m: int) -> None:
    rng = np.random.default_rng(10 + m)
    done = 0
    while done < 25:
        P = random_spd(m, rng)
        phi = rng.normal(size=m)
        G = float(phi @ P @ phi)
        delta = rng.normal() * math.sqrt(G)
        gamma = abs(rng.normal()) * 0.5 * math.sqrt(G)
        if m * (gamma**2 - delta**2) - G >= 0 or abs(delta) > gamma + math.sqrt(G):
            continue
        q = min_volume_weight(m, G, delta, gamma)

        def logdet(t: float, G: float = G, delta: float = delta, gamma: float = gamma) -> float:
            qq = math.exp(t)
            s2 = 1 + qq * gamma**2 - qq * delta**2 / (1 + qq * G)
            return m * math.log(s2) - math.log1p(qq * G)

        res = minimize_scalar(logdet, bounds=(-30, 30), method="bounded", options={"xatol": 1e-12})
        assert q == pytest.approx(math.exp(res.x), rel=1e-5)
        assert logdet(math.log(q)) <= res.fun + 1e-12
        # consistency with the full update: det(shape+) = sigma2^m det(P) / (1 + qG)
        E = Ellipsoid(rng.normal(size=m), P)
        r = obe_strip_update(E, phi, float(phi @ E.center) + delta, gamma)
        assert r.q == pytest.approx(q, rel=1e-12)
        ld = np.linalg.slogdet(r.ellipsoid.shape)[1] - np.linalg.slogdet(P)[1]
        assert ld == pytest.approx(logdet(math.log(q)), abs=1e-9)
        done += 1


def test_no_update_when_alpha3_nonnegative() -> None:
    E0 = Ellipsoid(np.zeros(3), np.eye(3))
    # m (gamma^2 - delta^2) - G = 3 (0.64 - 0.01) - 1 > 0
    assert not obe_strip_update(E0, [1.0, 0, 0], 0.1, 0.8).updated


# ------------------------------------------------------------------------------------- E4


def test_E4_raw_update_not_nested_and_estimator_keeps_prior() -> None:
    E0 = Ellipsoid(np.zeros(2), np.eye(2))
    E1 = obe_update(E0, [1.0, 0.0], 0.5, 0.2)
    p = np.array([0.473, 1.2])
    assert E1.contains(p) and not E0.contains(p)
    assert not E0.contains_ellipsoid(E1)
    est = SetMembershipEstimator(E0, 0.2)
    res = est.update([1.0, 0.0], 0.5)
    assert res.raw_updated and not res.accepted and res.consistent
    np.testing.assert_array_equal(est.set.center, E0.center)
    np.testing.assert_array_equal(est.set.shape, E0.shape)
    np.testing.assert_allclose(est.raw_set.center, E1.center)
    assert res.volume == pytest.approx(math.pi)
    # without nesting the raw set is handed over
    est2 = SetMembershipEstimator(E0, 0.2, nested=False)
    assert est2.update([1.0, 0.0], 0.5).accepted
    np.testing.assert_allclose(est2.set.shape, E1.shape)


def test_strip_nesting_closed_form_matches_exact_test() -> None:
    rng = np.random.default_rng(3)
    agree = 0
    n_nested = 0
    for _ in range(150):
        m = int(rng.integers(1, 4))
        E = Ellipsoid(rng.normal(size=m), random_spd(m, rng))
        phi = rng.normal(size=m)
        G = float(phi @ E.shape @ phi)
        delta = rng.normal() * 2 * math.sqrt(G)
        gamma = abs(rng.normal()) * math.sqrt(G)
        q = float(math.exp(rng.uniform(-4, 3)) / G)
        s2 = 1 + q * gamma**2 - q * delta**2 / (1 + q * G)
        if s2 <= 1e-6:
            continue
        Pphi = E.shape @ phi
        P = E.shape - q * np.outer(Pphi, Pphi) / (1 + q * G)
        E1 = Ellipsoid(E.center + q * delta * Pphi / (1 + q * G), s2 * P)
        ratio = E.containment_ratio(E1)
        if abs(ratio - 1) < 1e-6:
            continue
        assert strip_update_nested(G, q, delta, s2, m, 0.0) == (ratio <= 1.0)
        n_nested += ratio <= 1.0
        agree += 1
    assert agree > 100 and n_nested > 5


def test_strip_update_never_nested_when_strip_boundary_crosses() -> None:
    # identity (derived in robmpc.estimation.obe): max ||z||^2 = 1 + q gamma^2 when the
    # maximizer is interior
    rng = np.random.default_rng(4)
    for _ in range(25):
        m = int(rng.integers(2, 5))
        E = Ellipsoid(np.zeros(m), random_spd(m, rng))
        phi = rng.normal(size=m)
        G = float(phi @ E.shape @ phi)
        delta = rng.uniform(-0.5, 0.5) * math.sqrt(G)  # strip boundary crosses E
        gamma = rng.uniform(0.05, 0.4) * math.sqrt(G)
        for q in np.geomspace(1e-4, 1e3, 6) / G:
            s2 = 1 + q * gamma**2 - q * delta**2 / (1 + q * G)
            assert not strip_update_nested(G, q, delta, s2, m, 0.0)
            Pphi = E.shape @ phi
            E1 = Ellipsoid(
                q * delta * Pphi / (1 + q * G),
                s2 * (E.shape - q * np.outer(Pphi, Pphi) / (1 + q * G)),
            )
            assert E.containment_ratio(E1) ** 2 == pytest.approx(1 + q * gamma**2, rel=1e-7)


def test_no_proper_nested_ellipsoid_contains_set_cut_by_one_strip() -> None:
    # Docstring claim of SetMembershipEstimator: the boundary patch of Theta inside an open
    # strip lies in Theta ∩ S, so any ellipsoid between Theta ∩ S and Theta has those points on
    # its boundary. A quadric through them is unique: the monomial matrix at patch points has a
    # one-dimensional null space, spanned by Theta's own quadric.
    rng = np.random.default_rng(11)
    for _ in range(20):
        m = int(rng.integers(2, 4))
        c = rng.normal(size=m)
        shape = random_spd(m, rng)
        L = np.linalg.cholesky(shape)
        phi = rng.normal(size=m)
        half = float(np.sqrt(phi @ shape @ phi))
        y = float(phi @ c) + rng.uniform(-0.5, 0.5) * half
        gamma = rng.uniform(0.05, 0.3) * half
        u = rng.normal(size=(4000, m))
        p = c + (u / np.linalg.norm(u, axis=1, keepdims=True)) @ L.T
        patch = p[np.abs(p @ phi - y) < gamma]
        iu = np.triu_indices(m)
        quad = np.stack([np.outer(x, x)[iu] for x in patch])
        M = np.hstack([quad, patch, np.ones((len(patch), 1))])
        assert M.shape[0] > 3 * M.shape[1]
        sv = np.linalg.svd(M / np.linalg.norm(M, axis=0), compute_uv=False)
        assert sv[-1] < 1e-9 * sv[0] and sv[-2] > 1e-5 * sv[0]
        # Theta's quadric (x-c)' shape^-1 (x-c) - 1 is that null vector
        Si = np.linalg.inv(shape)
        Qc = (2 * Si - np.diag(np.diag(Si)))[iu]
        coef = np.concatenate([Qc, -2 * Si @ c, [c @ Si @ c - 1]])
        assert np.max(np.abs(M @ coef)) < 1e-9 * np.max(np.abs(coef)) * np.max(np.abs(M))


# ------------------------------------------------------------------- outer bounding (sampled)


@pytest.mark.parametrize("criterion", ["volume", "trace"])
def test_strip_update_is_outer_bound(criterion: str) -> None:
    rng = np.random.default_rng(5)
    total = 0
    for _ in range(12):
        m = int(rng.integers(2, 5))
        E = Ellipsoid(rng.normal(size=m), random_spd(m, rng))
        phi = rng.normal(size=m)
        G = float(phi @ E.shape @ phi)
        y = float(phi @ E.center) + rng.uniform(-1, 1) * math.sqrt(G)
        gamma = rng.uniform(0.05, 0.5) * math.sqrt(G)
        r = obe_strip_update(E, phi, y, gamma, criterion)
        assert r.consistent
        X = sample_in_ellipsoid(E, 20000, rng)
        X = X[np.abs(y - X @ phi) <= gamma]
        total += len(X)
        assert np.all(inside(r.ellipsoid, X))
    assert total > 30000


def test_trace_criterion_minimizes_trace() -> None:
    rng = np.random.default_rng(6)
    for _ in range(10):
        m = 3
        E = Ellipsoid(np.zeros(m), random_spd(m, rng))
        phi = rng.normal(size=m)
        G = float(phi @ E.shape @ phi)
        y = 0.8 * math.sqrt(G)
        gamma = 0.2 * math.sqrt(G)
        r = obe_strip_update(E, phi, y, gamma, "trace")
        rv = obe_strip_update(E, phi, y, gamma, "volume")
        assert np.trace(r.ellipsoid.shape) <= np.trace(rv.ellipsoid.shape) + 1e-9
        assert np.linalg.det(rv.ellipsoid.shape) <= np.linalg.det(r.ellipsoid.shape) + 1e-12
        for q in np.geomspace(1e-3, 1e3, 40) / G:  # grid never beats the search
            s2 = 1 + q * gamma**2 - q * y**2 / (1 + q * G)
            Pphi = E.shape @ phi
            tr = s2 * (np.trace(E.shape) - q * Pphi @ Pphi / (1 + q * G))
            assert np.trace(r.ellipsoid.shape) <= tr + 1e-9


@pytest.mark.parametrize("criterion", ["volume", "trace"])
def test_fusion_update_is_outer_bound(criterion: str) -> None:
    rng = np.random.default_rng(7)
    total = n_upd = 0
    for _ in range(10):
        m, n = int(rng.integers(2, 4)), int(rng.integers(1, 4))
        E = Ellipsoid(rng.normal(size=m), random_spd(m, rng))
        Phi = rng.normal(size=(n, m))
        R = random_spd(n, rng, 0.1)
        theta = sample_in_ellipsoid(E, 1, rng)[0]
        y = Phi @ theta + 0.5 * sample_in_ellipsoid(Ellipsoid(np.zeros(n), R), 1, rng)[0]
        r = obe_fusion_update(E, Phi, y, R, criterion)
        assert r.consistent and (not r.updated or 0 < r.q < 1)
        n_upd += r.updated
        if r.updated:  # docs/theory.md §3.4b formulas, in absolute (not deviation) form
            lam, Pi, Ri = r.q, np.linalg.inv(E.shape), np.linalg.inv(R)
            M = (1 - lam) * Pi + lam * Phi.T @ Ri @ Phi
            th = np.linalg.solve(M, (1 - lam) * Pi @ E.center + lam * Phi.T @ Ri @ y)
            k = 1 - (1 - lam) * E.center @ Pi @ E.center - lam * y @ Ri @ y + th @ M @ th
            np.testing.assert_allclose(r.ellipsoid.center, th, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(r.ellipsoid.shape, k * np.linalg.inv(M), rtol=1e-7)
        X = sample_in_ellipsoid(E, 30000, rng)
        Wd = y - X @ Phi.T
        X = X[np.einsum("ij,ij->i", Wd, np.linalg.solve(R, Wd.T).T) <= 1.0]
        total += len(X)
        assert np.all(inside(r.ellipsoid, X))
        assert inside(r.ellipsoid, theta[None])[0]
    assert total > 5000 and n_upd >= 4


def test_fusion_consistency_flag_against_cvxpy() -> None:
    rng = np.random.default_rng(8)
    n_empty = n_full = 0
    for _ in range(30):
        m, n = 2, 2
        E = Ellipsoid(np.zeros(m), random_spd(m, rng))
        Phi = rng.normal(size=(n, m))
        R = random_spd(n, rng, 0.2)
        y = rng.normal(size=n) * 3
        r = obe_fusion_update(E, Phi, y, R)
        th = cp.Variable(m)
        t = cp.Variable()
        Li0 = np.linalg.cholesky(np.linalg.inv(E.shape))
        LiR = np.linalg.cholesky(np.linalg.inv(R))
        prob = cp.Problem(
            cp.Minimize(t), [cp.norm(Li0.T @ th) <= t, cp.norm(LiR.T @ (y - Phi @ th)) <= t]
        )
        prob.solve(solver=cp.CLARABEL)
        tmin = float(t.value)  # intersection non-empty iff min max-"radius" <= 1
        if abs(tmin - 1) < 1e-4:
            continue
        assert r.consistent == (tmin < 1)
        n_empty += tmin > 1
        n_full += tmin < 1
        if not r.consistent:
            assert not r.updated and r.ellipsoid is E
    assert n_empty > 3 and n_full > 3


def test_multi_output_box_noise_strips_in_sequence() -> None:
    rng = np.random.default_rng(9)
    E = Ellipsoid(np.zeros(3), 4 * np.eye(3))
    theta = np.array([0.5, -0.3, 0.2])
    Phi = rng.normal(size=(4, 3))
    gamma = np.array([0.1, 0.2, 0.1, 0.3])
    y = Phi @ theta + gamma * rng.uniform(-1, 1, 4)
    E1 = obe_update(E, Phi, y, gamma)
    Eseq = E
    for i in range(4):
        Eseq = obe_strip_update(Eseq, Phi[i], y[i], gamma[i]).ellipsoid
    np.testing.assert_allclose(E1.shape, Eseq.shape)
    X = sample_in_ellipsoid(E, 200000, rng)
    X = X[np.all(np.abs(y - X @ Phi.T) <= gamma, axis=1)]
    assert len(X) > 20 and np.all(inside(E1, X)) and E1.contains(theta)


def test_scalar_parameter_exact_interval() -> None:
    E = Ellipsoid([1.0], [[4.0]])  # [-1, 3]
    r = obe_strip_update(E, [2.0], 3.0, 1.0)  # |3 - 2 t| <= 1  ->  [1, 2]
    assert r.updated and r.consistent and math.isnan(r.q)
    assert r.ellipsoid.center[0] == pytest.approx(1.5)
    assert r.ellipsoid.shape[0, 0] == pytest.approx(0.25)
    r = obe_strip_update(E, [-1.0], 2.5, 1.0)  # t in [-3.5, -1.5]: touches nothing -> empty
    assert not r.consistent and not r.updated
    r = obe_strip_update(E, [1.0], 2.5, 1.0)  # [1.5, 3.5] -> [1.5, 3]
    assert r.ellipsoid.center[0] == pytest.approx(2.25)
    assert math.sqrt(r.ellipsoid.shape[0, 0]) == pytest.approx(0.75)


def test_strip_missing_ellipsoid_is_inconsistent_not_error() -> None:
    E = Ellipsoid(np.zeros(2), np.eye(2))
    r = obe_strip_update(E, [1.0, 0.0], 1.5, 0.2)  # strip 1.3 <= t1 <= 1.7
    assert not r.consistent and not r.updated and r.ellipsoid is E
    est = SetMembershipEstimator(E, 0.2)
    res = est.update([1.0, 0.0], 1.5)
    assert not res.consistent and not res.accepted
    assert est.consistent.tolist() == [False]


# ------------------------------------------------------------- long runs of the estimator


def _check_history(est: SetMembershipEstimator, theta: np.ndarray) -> None:
    C, S = est.centers, est.shapes
    D = theta - C
    vals = np.einsum("ki,ki->k", D, np.linalg.solve(S, D[..., None])[..., 0])
    assert np.all(vals <= 1 + 1e-9), "true parameter left the set"
    acc = np.flatnonzero(est.accepted) + 1
    prev = 0
    for k in acc:  # every change of the controller's set is nested (exact test)
        outer = Ellipsoid(C[prev], S[prev])
        assert outer.contains_ellipsoid(Ellipsoid(C[k], S[k]), tol=1e-8)
        prev = k
    assert np.all(np.diff(est.volumes) <= 1e-12 * est.volumes[:-1])


@pytest.mark.parametrize("noise", ["uniform", "worst"])
def test_long_run_contains_truth_nested_and_shrinks(noise: str) -> None:
    rng = np.random.default_rng(11)
    theta = np.array([0.3, -0.5])
    gamma = 0.1
    N = 10000
    Phi = rng.normal(size=(N, 2))
    w = rng.uniform(-gamma, gamma, N) if noise == "uniform" else gamma * rng.choice([-1, 1], N)
    Y = Phi @ theta + w
    est = SetMembershipEstimator(Ellipsoid.ball([0.0, 0.0], 2.0), gamma)
    raw_ok = True
    for k in range(N):
        est.update(Phi[k], Y[k])
        d = theta - est._cr  # the running OBE set too (private state, normalized = original)
        raw_ok &= float(d @ np.linalg.solve(est._Sr, d)) <= 1 + 1e-9
    assert raw_ok
    assert est.consistent.all()
    _check_history(est, theta)
    assert est.volume < 1e-3 * est.volumes[0]
    assert est.accepted.sum() >= 5


def test_fusion_estimator_run() -> None:
    rng = np.random.default_rng(12)
    theta = np.array([1.0, -0.5, 0.25])
    R = np.diag([0.04, 0.01])
    noise = Ellipsoid(np.zeros(2), R)
    est = SetMembershipEstimator(Ellipsoid.ball(np.zeros(3), 3.0), noise)
    for _ in range(150):
        G = rng.normal(size=(2, 3))
        w = sample_in_ellipsoid(noise, 1, rng)[0]
        res = est.update(G, G @ theta + w)
        assert res.consistent
    _check_history(est, theta)
    assert est.volume < 1e-2 * est.volumes[0]


def test_trace_criterion_estimator_and_multi_output() -> None:
    rng = np.random.default_rng(13)
    theta = np.array([0.2, 0.1])
    est = SetMembershipEstimator(Ellipsoid.ball([0, 0], 1.0), [0.05, 0.1], criterion="trace")
    for _ in range(400):
        G = rng.normal(size=(2, 2))
        est.update(G, G @ theta + np.array([0.05, 0.1]) * rng.uniform(-1, 1, 2))
    _check_history(est, theta)
    assert est.volume < 0.05 * est.volumes[0]


def test_scale_option_cstr_like_parameters() -> None:
    rng = np.random.default_rng(14)
    nom = np.array([7.2e10, 1.506e13])
    theta = nom * np.array([1.1, 0.93])
    prior = Ellipsoid(nom, np.diag((0.5 * nom) ** 2))
    gam = 1e-3
    est = SetMembershipEstimator(prior, gam, scale=nom)
    est_u = SetMembershipEstimator(prior, gam, floor=0.0)
    for _ in range(300):
        G = rng.normal(size=(2, 2)) / nom * 0.1  # G theta is O(0.1)
        y = G @ theta + gam * rng.uniform(-1, 1, 2)
        est.update(G, y)
        est_u.update(G, y)
    assert est.set.contains(theta)
    _check_history(est, theta)
    assert est.volume < 1e-2 * prior.volume()
    # the update is scale invariant: same sets with and without normalization
    np.testing.assert_allclose(est.center, est_u.center, rtol=1e-6)
    r1 = obe_strip_update(prior, G[0], y[0], gam, scale=nom)
    r2 = obe_strip_update(prior, G[0], y[0], gam)
    np.testing.assert_allclose(r1.ellipsoid.center, r2.ellipsoid.center, rtol=1e-9)
    assert r1.q == pytest.approx(r2.q, rel=1e-9)


# ----------------------------------------------------------------------------- E5: RLS


def test_E5_rls_radius_identity_and_ball() -> None:
    rng = np.random.default_rng(15)
    m, n = 3, 2
    theta = np.array([0.4, -0.2, 0.7])
    theta0 = np.zeros(m)
    z0 = 1.2 * float(np.linalg.norm(theta - theta0))
    Sigma0 = np.diag([2.0, 1.0, 0.5])
    est = RLSRadiusEstimator(theta0, Sigma0, z0)
    V_true = float((theta - theta0) @ np.linalg.solve(Sigma0, theta - theta0))
    gap0 = est.V_z - V_true
    assert gap0 >= 0
    n_reset = 0
    for _ in range(100):
        g = rng.normal(size=(n, m))
        Sig_k = est.Sigma
        res = est.update(g, g @ theta)
        e = res.error
        dec = float(e @ np.linalg.solve(np.eye(n) + g @ Sig_k @ g.T, e))
        assert res.decrement == pytest.approx(dec, rel=1e-12, abs=1e-15)
        tt = theta - est.theta_hat
        V_new = float(tt @ np.linalg.solve(est.Sigma, tt))
        assert V_new == pytest.approx(V_true - dec, rel=1e-9, abs=1e-12)  # the identity
        V_true = V_new
        assert est.V_z - V_true == pytest.approx(gap0, abs=1e-10)
        assert np.linalg.norm(theta - est.theta_hat) <= est.z_theta + 1e-12
        assert np.linalg.norm(theta - est.center) <= est.radius + 1e-12
        n_reset += res.reset
        assert res.consistent
    h = est.history
    steps = np.linalg.norm(np.diff(h["center"], axis=0), axis=1)
    assert np.all(steps + h["radius"][1:] <= h["radius"][:-1] + 1e-12)  # nested balls
    assert n_reset >= 3 and h["radius"][-1] < 0.1 * z0
    B = est.ball
    assert isinstance(B, Ellipsoid) and B.contains(theta)
    np.testing.assert_allclose(B.shape, est.radius**2 * np.eye(m))


def test_rls_point_estimator_converges() -> None:
    rng = np.random.default_rng(16)
    theta = np.array([1.0, 2.0])
    est = RLSPointEstimator([0, 0], 100.0)
    for _ in range(200):
        g = rng.normal(size=2)
        est.update(g, g @ theta + 0.01 * rng.normal())
    np.testing.assert_allclose(est.theta, theta, atol=5e-3)
    # matches batch least squares with the same prior (Sigma0 = 100 I)
    est2 = RLSPointEstimator([0, 0], 100.0)
    Gs = rng.normal(size=(30, 2))
    ys = Gs @ theta + 0.01 * rng.normal(size=30)
    for g, y in zip(Gs, ys):
        est2.update(g, y)
    ls = np.linalg.solve(Gs.T @ Gs + np.eye(2) / 100.0, Gs.T @ ys)
    np.testing.assert_allclose(est2.theta, ls, rtol=1e-10)


# -------------------------------------------------------------------------- projection


def test_projection_matches_cvxpy() -> None:
    rng = np.random.default_rng(17)
    for _ in range(15):
        m = int(rng.integers(2, 5))
        c = rng.normal(size=m)
        S = random_spd(m, rng) * rng.uniform(0.01, 3)
        p = c + rng.normal(size=m) * 4
        x = project_onto_ellipsoid(p, Ellipsoid(c, S))
        xv = cp.Variable(m)
        L = np.linalg.cholesky(np.linalg.inv(S))
        prob = cp.Problem(cp.Minimize(cp.sum_squares(xv - p)), [cp.norm(L.T @ (xv - c)) <= 1])
        prob.solve(solver=cp.CLARABEL)
        np.testing.assert_allclose(x, xv.value, atol=1e-4 * max(1.0, np.linalg.norm(p)))
        # ours is at least as good as the interior-point solution (objective, feasibility)
        assert np.sum((x - p) ** 2) <= prob.value + 1e-9 * max(1.0, prob.value)
        d = x - c
        if float((p - c) @ np.linalg.solve(S, p - c)) > 1:
            assert float(d @ np.linalg.solve(S, d)) == pytest.approx(1.0, abs=1e-12)
            # KKT: p - x along the outer normal S^{-1}(x - c)
            nrm = np.linalg.solve(S, d)
            cosang = (p - x) @ nrm / np.linalg.norm(p - x) / np.linalg.norm(nrm)
            assert cosang == pytest.approx(1.0, abs=1e-10)
    q = np.array([0.1, 0.0])
    np.testing.assert_array_equal(project_onto_ellipsoid(q, Ellipsoid.ball([0, 0], 1.0)), q)


def test_projected_lms_stays_in_set() -> None:
    rng = np.random.default_rng(18)
    theta = np.array([0.3, -0.5])
    gamma = 0.05
    sm = SetMembershipEstimator(Ellipsoid.ball([0, 0], 1.0), gamma)
    lms = ProjectedLMS([0.9, 0.9], 0.5, sm, normalized=True)
    assert not sm.set.contains(lms.theta)
    for _ in range(300):
        g = rng.normal(size=2)
        y = g @ theta + gamma * rng.uniform(-1, 1)
        sm.update(g, y)
        th = lms.update(g, y)
        assert sm.set.contains(th, tol=1e-9)
    assert np.linalg.norm(lms.theta - theta) < 0.1
    fixed = ProjectedLMS([5.0, 0.0], 0.1, Ellipsoid.ball([0, 0], 1.0))
    np.testing.assert_allclose(fixed.update([0.0, 0.0], 0.0), [1.0, 0.0])
    calls = ProjectedLMS([5.0, 0.0], 0.1, lambda: Ellipsoid.ball([0, 0], 2.0))
    np.testing.assert_allclose(calls.update([0.0, 0.0], 0.0), [2.0, 0.0])


# --------------------------------------------------------------------------- bad input


def test_bad_inputs_name_the_argument() -> None:
    E = Ellipsoid(np.zeros(2), np.eye(2))
    with pytest.raises(EstimationError, match="prior"):
        SetMembershipEstimator((np.zeros(2), np.diag([1.0, -1.0])), 0.1)
    with pytest.raises(EstimationError, match="prior"):
        SetMembershipEstimator((np.zeros(2), np.zeros((2, 2))), 0.1)
    with pytest.raises(DimensionError, match="prior"):
        SetMembershipEstimator((np.zeros(3), np.eye(2)), 0.1)
    with pytest.raises(EstimationError, match="prior"):
        SetMembershipEstimator("not a set", 0.1)  # type: ignore[arg-type]
    for bad in (0.0, -1.0, [0.1, -0.1], math.nan):
        with pytest.raises(EstimationError, match="noise_bound"):
            SetMembershipEstimator(E, bad)
    with pytest.raises(OptionError, match="criterion"):
        SetMembershipEstimator(E, 0.1, criterion="det")  # type: ignore[arg-type]
    est = SetMembershipEstimator(E, 0.1)
    with pytest.raises(DimensionError, match="G"):
        est.update([1.0, 2.0, 3.0], 0.0)
    with pytest.raises(DimensionError, match="y"):
        est.update(np.ones((2, 2)), [1.0, 2.0, 3.0])
    with pytest.raises(DimensionError, match="noise_bound"):
        SetMembershipEstimator(E, [0.1, 0.2]).update(np.ones((3, 2)), np.zeros(3))
    with pytest.raises(EstimationError, match="gamma"):
        obe_strip_update(E, [1.0, 0.0], 0.0, 0.0)
    with pytest.raises(EstimationError, match="gamma"):
        obe_update(E, np.ones((2, 2)), [0.0, 0.0], -1.0)
    with pytest.raises(DimensionError, match="phi"):
        obe_strip_update(E, [1.0], 0.0, 0.1)
    with pytest.raises(DimensionError, match="y"):
        obe_update(E, [1.0, 0.0], [0.0, 1.0], 0.1)
    with pytest.raises(EstimationError, match="noise_shape"):
        obe_fusion_update(E, np.eye(2), np.zeros(2), np.diag([1.0, 0.0]))
    with pytest.raises(DimensionError, match="noise_shape"):
        obe_fusion_update(E, np.eye(2), np.zeros(2), np.eye(3))
    with pytest.raises(EstimationError, match="scale"):
        obe_strip_update(E, [1.0, 0.0], 0.0, 0.1, scale=[1.0, 0.0])
    with pytest.raises(EstimationError, match="Sigma0"):
        RLSRadiusEstimator(np.zeros(2), np.diag([1.0, -2.0]), 1.0)
    with pytest.raises(DimensionError, match="Sigma0"):
        RLSRadiusEstimator(np.zeros(2), np.eye(3), 1.0)
    with pytest.raises(EstimationError, match="z0"):
        RLSRadiusEstimator(np.zeros(2), np.eye(2), 0.0)
    rls = RLSRadiusEstimator(np.zeros(2), np.eye(2), 1.0)
    with pytest.raises(DimensionError, match="g"):
        rls.update(np.ones((2, 3)), np.zeros(2))
    with pytest.raises(EstimationError, match="gain"):
        ProjectedLMS(np.zeros(2), -0.1)
    with pytest.raises(DimensionError, match="point"):
        project_onto_ellipsoid([1.0, 2.0, 3.0], E)


def test_contradictory_data_flag_not_crash() -> None:
    noise = Ellipsoid(np.zeros(2), 0.01 * np.eye(2))
    est = SetMembershipEstimator(Ellipsoid.ball([0, 0], 1.0), noise)
    res = est.update(np.eye(2), [5.0, 5.0])  # far outside: empty intersection
    assert not res.consistent and not res.accepted and not res.raw_updated
    assert est.volume == pytest.approx(math.pi)
    rls = RLSRadiusEstimator(np.zeros(2), np.eye(2), 0.1)
    r = rls.update(np.eye(2), [10.0, 10.0])  # contradicts ||theta - theta0|| <= 0.1
    assert not r.consistent and rls.V_z == 0.0


def test_scalar_estimator_is_exact_interval_intersection() -> None:
    rng = np.random.default_rng(19)
    theta, gamma = 0.37, 0.2
    est = SetMembershipEstimator(Ellipsoid([0.0], [[1.0]]), gamma)
    lo, hi = -1.0, 1.0
    for _ in range(200):
        g = rng.normal()
        y = g * theta + rng.uniform(-gamma, gamma)
        a, b = sorted(((y - gamma) / g, (y + gamma) / g))
        lo, hi = max(lo, a), min(hi, b)
        res = est.update([g], y)
        assert res.consistent
        c, r = est.center[0], math.sqrt(est.shape[0, 0])
        assert c - r == pytest.approx(lo, abs=1e-12) and c + r == pytest.approx(hi, abs=1e-12)
    assert lo <= theta <= hi and hi - lo < 0.01


def test_eigenvalue_floor_keeps_sets_valid() -> None:
    # the same direction again and again: the set collapses along theta_1
    theta = np.array([0.2, -0.1])
    est = SetMembershipEstimator(Ellipsoid.ball([0, 0], 1.0), 1e-9, nested=False)
    est.update([0.0, 1.0], theta[1])  # theta_2 pinned too
    for _ in range(30):
        est.update([1.0, 0.0], theta[0])
    lam = np.linalg.eigvalsh(est.shape)
    assert lam[0] >= 1e-12 * lam.sum() * (1 - 1e-9)
    assert est.set.contains(theta)  # constructible and still containing the truth
    thin = SimpleNamespace(center=np.zeros(2), shape=np.diag([1.0, 1e-15]))  # not an Ellipsoid
    raw = obe_strip_update(thin, [1.0, 0.0], 0.1, 0.05)  # type: ignore[arg-type]
    assert np.linalg.eigvalsh(raw.ellipsoid.shape)[0] >= 1e-12 * np.trace(raw.ellipsoid.shape)


def test_public_exports() -> None:
    import robmpc

    for name in (
        "obe_update",
        "obe_strip_update",
        "SetMembershipEstimator",
        "RLSRadiusEstimator",
        "ProjectedLMS",
        "project_onto_ellipsoid",
        "EstimatorUpdate",
        "OBEResult",
    ):
        assert name in robmpc.estimation.__all__ and hasattr(robmpc.estimation, name)
    assert robmpc.obe_update is obe_update
