"""Tests of robmpc.tubes: tubes, margins, emptiness checks, offline design helpers.

Reference values come from outside the module: docs/theory.md tables (§1.3, §1.5), LPs solved with
scipy's HiGHS on lifted problems, closed forms, and sampled maxima.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from robmpc.exceptions import DimensionError, TighteningError, ValidationError
from robmpc.models import LinearModel, NonlinearModel
from robmpc.tubes import (
    ContractionTube,
    LipschitzTube,
    PrestabilizedLipschitzTube,
    ReachableSetTube,
    RigidTube,
    check_nonempty,
    contraction_metric,
    disturbance_bound,
    disturbance_bound_P,
    dual_norm,
    jacobian_polytope,
    linearization_error_bound,
    lipschitz_constant,
    lipschitz_horizon_bounds,
    lipschitz_max_horizon,
    lipschitz_terminal_condition,
)

# --------------------------------------------------------------------------------------------
# small independent helpers (no robmpc code)
# --------------------------------------------------------------------------------------------


class Box:
    """Axis-aligned box with an H-representation and a closed-form support function."""

    def __init__(self, lb, ub):
        self.lb = np.asarray(lb, float)
        self.ub = np.asarray(ub, float)
        n = self.lb.size
        self.H = np.vstack([np.eye(n), -np.eye(n)])
        self.h = np.concatenate([self.ub, -self.lb])
        self.dim = n

    def support(self, d):
        d = np.asarray(d, float)
        vals = np.sum(np.maximum(np.atleast_2d(d) * self.ub, np.atleast_2d(d) * self.lb), axis=1)
        return float(vals[0]) if d.ndim == 1 else vals


def lifted_lp_support(A_K, H, h, c, k, pre=None):
    """max c^T sum_{i<k} M A_K^i w_i s.t. H w_i <= h, by one LP over (w_0..w_{k-1})."""
    n = A_K.shape[0]
    if k == 0:
        return 0.0
    M = np.eye(n) if pre is None else pre
    obj = np.concatenate([-(c @ M @ np.linalg.matrix_power(A_K, i)) for i in range(k)])
    A_ub = np.kron(np.eye(k), H)
    b_ub = np.tile(h, k)
    res = linprog(obj, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * (n * k), method="highs")
    assert res.status == 0
    return -res.fun


class SupportSumSet:
    """(1-alpha)^{-1} sum_{i<s} A^i W computed by our own loop (stands in for mrpi_outer)."""

    def __init__(self, A, W, eps=5e-5, max_s=200):
        self.A, self.W, self.dim = A, W, A.shape[0]
        n = A.shape[0]
        for s in range(1, max_s):
            As = np.linalg.matrix_power(A, s)
            alpha = max(W.support(As.T @ W.H[i]) / W.h[i] for i in range(W.H.shape[0]))
            M = max(
                max(
                    sum(W.support(np.linalg.matrix_power(A, i).T @ e) for i in range(s)),
                    sum(W.support(-np.linalg.matrix_power(A, i).T @ e) for i in range(s)),
                )
                for e in np.eye(n)
            )
            if alpha <= eps / (eps + M):
                break
        self.s, self.alpha = s, alpha

    def support(self, d):
        d = np.atleast_2d(np.asarray(d, float))
        tot = sum(self.W.support(d @ np.linalg.matrix_power(self.A, i)) for i in range(self.s))
        return tot / (1 - self.alpha)


# double integrator of Mayne et al. 2005 (docs/theory.md §7, example E2) with an LQR-like gain
# (u = -K x)
A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.5], [1.0]])
K = np.array([[0.6, 1.2]])
A_K = A - B @ K
W = Box([-0.1, -0.1], [0.1, 0.1])
F = np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0], [1.0, 1.0], [0.3, -0.7]])
G = np.array([[1.0], [-1.0]])


def test_closed_loop_is_schur():
    assert max(abs(np.linalg.eigvals(A_K))) < 1


# --------------------------------------------------------------------------------------------
# docs/theory.md tables
# --------------------------------------------------------------------------------------------

TABLE_13 = {  # r_N / mu from docs/theory.md §1.3
    0.8: (3.362, 4.463, 4.942, 4.999),
    0.9: (4.095, 6.513, 8.784, 9.852),
    1.0: (5, 10, 20, 40),
    1.05: (5.526, 12.58, 33.07, 120.8),
    1.1: (6.105, 15.94, 57.27, 442.6),
    1.2: (7.442, 25.96, 186.7, 7344),
    1.5: (13.19, 113.3, 6649, 2.2e7),
}


@pytest.mark.parametrize("L", sorted(TABLE_13))
def test_lipschitz_radii_match_theory_table(L):
    tube = LipschitzTube(L=L, mu=1.0)
    for N, ref in zip((5, 10, 20, 40), TABLE_13[L]):
        r = tube.radii(N)
        independent = sum(L**i for i in range(N))  # the definition, summed here
        assert r[-1] == pytest.approx(independent, rel=1e-12)
        # the printed table has 4 significant digits (2 for 2.2e7)
        assert r[-1] == pytest.approx(ref, rel=6e-3 if ref > 1e6 else 6e-4)
        assert r[0] == 0.0
    # mu scales radii linearly
    assert LipschitzTube(L=L, mu=0.3).radii(10)[-1] == pytest.approx(0.3 * tube.radii(10)[-1])


TABLE_15 = {  # s_k / w_bar for k = 1, 5, 10, 20 and the limit, docs/theory.md §1.5
    0.5: (1, 1.9375, 1.9980, 2.0000, 2),
    0.8: (1, 3.3616, 4.4631, 4.9424, 5),
    0.9: (1, 4.0951, 6.5132, 8.7842, 10),
    0.95: (1, 4.5244, 8.0253, 12.8303, 20),
}


@pytest.mark.parametrize("rho", sorted(TABLE_15))
def test_contraction_radii_match_theory_table(rho):
    w_bar = 0.7
    tube = ContractionTube(np.eye(2), np.zeros((1, 2)), rho, w_bar)
    s = tube.radii(20) / w_bar
    ref = TABLE_15[rho]
    for k, val in zip((1, 5, 10, 20), ref[:4]):
        assert s[k] == pytest.approx(val, abs=6e-5)
        assert s[k] == pytest.approx(sum(rho**i for i in range(k)), rel=1e-12)
    assert tube.delta / w_bar == pytest.approx(ref[4])
    rigid = ContractionTube(np.eye(2), np.zeros((1, 2)), rho, w_bar, rigid=True)
    assert np.allclose(rigid.radii(7), w_bar / (1 - rho))


# --------------------------------------------------------------------------------------------
# linear tubes
# --------------------------------------------------------------------------------------------


def test_reachable_set_margins_equal_lifted_lp():
    N = 8
    tube = ReachableSetTube(A_K, K, W)
    mx = tube.state_margins(F, N)
    mu = tube.input_margins(G, N)
    assert mx.shape == (N + 1, F.shape[0]) and mu.shape == (N, G.shape[0])
    for k in range(N + 1):
        for j in range(F.shape[0]):
            ref = lifted_lp_support(A_K, W.H, W.h, F[j], k)
            assert mx[k, j] == pytest.approx(ref, abs=1e-9)
    for k in range(N):
        for j in range(G.shape[0]):
            ref = lifted_lp_support(A_K, W.H, W.h, G[j], k, pre=-K)
            assert mu[k, j] == pytest.approx(ref, abs=1e-9)
    assert np.all(mx[0] == 0) and np.all(mu[0] == 0)
    assert np.all(np.diff(mx, axis=0) >= -1e-12)  # nested growth F_k ⊆ F_{k+1}


def test_reachable_set_asymmetric_disturbance_uses_signed_directions():
    Wa = Box([-0.05, 0.0], [0.1, 0.2])  # not symmetric: h_W(c) != h_W(-c)
    tube = ReachableSetTube(A_K, K, Wa)
    mu = tube.input_margins(G, 4)
    for k in range(4):
        ref_plus = lifted_lp_support(A_K, Wa.H, Wa.h, G[0], k, pre=-K)
        assert mu[k, 0] == pytest.approx(ref_plus, abs=1e-9)
    # and the sign matters here (u = v - K e, not v + K e)
    wrong = lifted_lp_support(A_K, Wa.H, Wa.h, G[0], 3, pre=K)
    assert abs(wrong - mu[3, 0]) > 1e-3


def test_rigid_tube_equals_scaled_support_sum_and_dominates_reachable():
    Z = SupportSumSet(A_K, W)
    tube = RigidTube.from_set(Z, K)
    N = 12
    mx = tube.state_margins(F, N)
    mu = tube.input_margins(G, N)
    assert mx.shape == (N + 1, F.shape[0]) and mu.shape == (N, G.shape[0])
    # closed form (1-alpha)^-1 sum_{i<s} h_W((A_K^i)^T c), sum evaluated by LP
    for j in range(F.shape[0]):
        ref = lifted_lp_support(A_K, W.H, W.h, F[j], Z.s) / (1 - Z.alpha)
        assert np.allclose(mx[:, j], ref, atol=1e-9)
    for j in range(G.shape[0]):
        ref = lifted_lp_support(A_K, W.H, W.h, G[j], Z.s, pre=-K) / (1 - Z.alpha)
        assert np.allclose(mu[:, j], ref, atol=1e-9)
    reach = ReachableSetTube(A_K, K, W)
    assert np.all(mx >= reach.state_margins(F, N) - 1e-12)
    assert np.all(mu >= reach.input_margins(G, N) - 1e-12)
    # and the reachable margins approach the rigid ones (eps-close for long horizons)
    gap = mx[-1] - reach.state_margins(F, 60)[-1]
    assert np.all(gap < 1e-3)


def test_rigid_tube_from_mrpi_outer():
    from robmpc import Polytope

    Wp = Polytope.box([-0.1, -0.1], [0.1, 0.1])
    tube = RigidTube(A_K, K, Wp, eps=5e-5)
    Z = tube.Z
    N = 5
    mx = tube.state_margins(F, N)
    for j in range(F.shape[0]):
        ref = lifted_lp_support(A_K, W.H, W.h, F[j], Z.s) / (1 - Z.alpha)
        assert np.allclose(mx[:, j], ref, atol=1e-8)
    ref_u = lifted_lp_support(A_K, W.H, W.h, G[1], Z.s, pre=-K) / (1 - Z.alpha)
    assert np.allclose(tube.input_margins(G, N)[:, 1], ref_u, atol=1e-8)
    assert np.all(mx >= ReachableSetTube(A_K, K, Wp).state_margins(F, N) - 1e-12)
    # vertices are accepted for W and give the same tube
    V = np.array([[0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]])
    assert np.allclose(RigidTube(A_K, K, V).state_margins(F, 2), mx[:3], atol=1e-8)


def test_open_loop_reachable_tube_has_no_input_margins():
    As = np.array([[0.5, 0.1], [0.0, 0.4]])
    tube = ReachableSetTube(As, None, W)
    assert tube.input_parametrization == "open_loop"
    assert np.all(tube.input_margins(G, 5) == 0)


# --------------------------------------------------------------------------------------------
# Lipschitz tubes
# --------------------------------------------------------------------------------------------


def _sample_ball(norm, n, count, rng, P=None):
    """Points on the unit sphere of a norm (directions normalized)."""
    X = rng.normal(size=(count, n))
    if norm == "2":
        return X / np.linalg.norm(X, axis=1, keepdims=True)
    if norm == "inf":
        signs = np.sign(rng.normal(size=(count, n)))  # vertices of the inf-ball
        return np.vstack([signs, X / np.max(np.abs(X), axis=1, keepdims=True)])
    if norm == "1":
        return np.vstack([np.eye(n), -np.eye(n), X / np.sum(np.abs(X), axis=1, keepdims=True)])
    Lc = np.linalg.cholesky(P)  # ||x||_P = ||Lc^T x||_2
    U = X / np.linalg.norm(X, axis=1, keepdims=True)
    return np.linalg.solve(Lc.T, U.T).T


@pytest.mark.parametrize("norm", ["2", "inf", "1", "P"])
def test_lipschitz_margins_are_sampled_maxima_over_the_ball(norm):
    rng = np.random.default_rng(0)
    P = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 3.0]])
    spec = P if norm == "P" else norm
    L, mu, N = 1.1, 0.2, 6
    tube = LipschitzTube(L, mu, spec)
    C = rng.normal(size=(4, 3))
    margins = tube.state_margins(C, N)
    r = mu * sum(L**i for i in range(N))
    E = r * _sample_ball(norm, 3, 20000, rng, P)
    sampled = np.max(E @ C.T, axis=0)
    assert np.all(sampled <= margins[-1] + 1e-9)  # it is an upper bound ...
    assert np.allclose(sampled, margins[-1], rtol=2e-2)  # ... and it is attained
    assert np.all(tube.input_margins(np.ones((2, 1)), N) == 0)


def test_dual_norms_closed_forms():
    c = np.array([[3.0, -4.0]])
    assert dual_norm(c, "2")[0] == pytest.approx(5.0)
    assert dual_norm(c, "inf")[0] == pytest.approx(7.0)
    assert dual_norm(c, "1")[0] == pytest.approx(4.0)
    P = np.diag([4.0, 1.0])
    assert dual_norm(c, P)[0] == pytest.approx(np.sqrt(9 / 4 + 16))


def test_prestabilized_lipschitz_tube_margins():
    Kp = np.array([[0.5, -1.0, 2.0]])
    G2 = np.array([[1.0], [-2.0]])
    tube = PrestabilizedLipschitzTube(0.7, 0.1, Kp, "inf")
    N = 9
    r = 0.1 * np.array([sum(0.7**i for i in range(k)) for k in range(N + 1)])
    assert np.allclose(tube.radii(N), r)
    F3 = np.array([[1.0, -2.0, 0.5], [0.0, 0.0, -1.0]])
    mx = tube.state_margins(F3, N)
    # dual of the inf-norm is the 1-norm: ||F_j||_1 r_k
    assert np.allclose(mx, np.outer(r, [3.5, 1.0]))
    mu = tube.input_margins(G2, N)
    # ||K^T g||_1 (dual of inf) times r_k for k < N
    assert mu.shape == (N, 2)
    assert np.allclose(mu[:, 0], r[:N] * 3.5) and np.allclose(mu[:, 1], r[:N] * 7.0)
    assert tube.radii(200)[-1] == pytest.approx(0.1 / 0.3, rel=1e-9)  # saturates for L_K < 1


@pytest.mark.parametrize(
    ("kwargs", "arg"),
    [({"L": 0.0, "mu": 1.0}, "L"), ({"L": -1.0, "mu": 1.0}, "L"), ({"L": 1.0, "mu": -0.1}, "mu")],
)
def test_lipschitz_tube_validation(kwargs, arg):
    with pytest.raises(ValidationError, match=rf"^{arg} must"):
        LipschitzTube(**kwargs)


def test_lipschitz_tube_rejects_unknown_norm_and_horizon():
    with pytest.raises(ValidationError, match="norm"):
        LipschitzTube(1.0, 0.1, "3")
    with pytest.raises(ValidationError, match="horizon"):
        LipschitzTube(1.0, 0.1).radii(0)
    with pytest.raises(ValidationError, match="L_K"):
        PrestabilizedLipschitzTube(0.0, 0.1, np.ones((1, 2)))


# --------------------------------------------------------------------------------------------
# contraction tube
# --------------------------------------------------------------------------------------------


def test_contraction_tube_margins_are_supports_of_the_P_ball():
    rng = np.random.default_rng(1)
    P = np.array([[3.0, 1.0], [1.0, 2.0]])
    Kc = np.array([[1.0, 0.5], [0.0, -2.0]])
    tube = ContractionTube(P, Kc, 0.8, 0.05)
    N = 10
    s = tube.radii(N)
    E = s[-1] * _sample_ball("P", 2, 40000, rng, P)  # the P-ball of radius s_N
    mx = tube.state_margins(F, N)
    assert np.allclose(np.max(E @ F.T, axis=0), mx[-1], rtol=1e-3)
    Gc = np.array([[1.0, 0.0], [0.3, -1.0]])
    mu = tube.input_margins(Gc, N)
    s_prev = s[N - 1]
    # input deviation -K e over the ball of radius s_{N-1}
    Dev = -(s_prev / s[-1]) * E @ Kc.T
    assert np.allclose(np.max(Dev @ Gc.T, axis=0), mu[-1], rtol=1e-3)
    assert np.all(mx[0] == 0)


@pytest.mark.parametrize("rho", [-0.1, 1.0, 1.5])
def test_contraction_tube_rejects_rates_outside_unit_interval(rho):
    with pytest.raises(ValidationError, match="rho"):
        ContractionTube(np.eye(2), np.zeros((1, 2)), rho, 0.1)


def test_contraction_tube_rejects_non_pd_metric():
    with pytest.raises(ValidationError, match="P"):
        ContractionTube(np.diag([1.0, -1.0]), np.zeros((1, 2)), 0.5, 0.1)


# --------------------------------------------------------------------------------------------
# emptiness
# --------------------------------------------------------------------------------------------


def test_check_nonempty_returns_chebyshev_radii():
    Fb = np.vstack([np.eye(2), -np.eye(2)])
    fb = np.ones(4)
    margins = np.array([[0.0] * 4, [0.5] * 4, [1.0] * 4])
    r = check_nonempty(Fb, fb, margins)
    assert np.allclose(r, [1.0, 0.5, 0.0], atol=1e-9)


def test_check_nonempty_names_stage_and_rows():
    Fb = np.vstack([np.eye(2), -np.eye(2)])
    fb = np.array([1.0, 5.0, 1.0, 5.0])
    margins = np.zeros((4, 4))
    margins[3, [0, 2]] = 1.2  # x1 <= -0.2 and -x1 <= -0.2: empty at stage 3 only
    with pytest.raises(TighteningError) as info:
        check_nonempty(Fb, fb, margins)
    msg = str(info.value)
    assert "stage 3" in msg and "[0, 2]" in msg and "1.2" in msg
    check_nonempty(Fb, fb, margins[:3])  # the first stages are fine


def test_tube_tighten_raises_when_disturbance_too_large():
    tube = ReachableSetTube(A_K, K, Box([-1.0, -1.0], [1.0, 1.0]))
    Fx = np.array([[0.0, 1.0], [0.0, -1.0]])
    with pytest.raises(TighteningError, match="stage"):
        tube.tighten_states(Fx, [2.0, 2.0], 10)
    ok = ReachableSetTube(A_K, K, W).tighten_states(Fx, [2.0, 2.0], 10)
    assert ok.shape == (11, 2) and np.all(ok <= 2.0)


def test_unbounded_sets_and_infinite_rows():
    r = check_nonempty(np.array([[0.0, 1.0]]), [2.0], np.array([[0.5]]))
    assert np.isinf(r[0])
    r = check_nonempty(np.eye(2), [np.inf, 1.0], np.zeros((1, 2)))
    assert np.isinf(r[0])


def test_dimension_errors_name_the_argument():
    tube = ReachableSetTube(A_K, K, W)
    with pytest.raises(DimensionError, match="F"):
        tube.state_margins(np.ones((2, 3)), 4)
    with pytest.raises(DimensionError, match="G"):
        tube.input_margins(np.ones((2, 2)), 4)


# --------------------------------------------------------------------------------------------
# terminal conditions (T3)
# --------------------------------------------------------------------------------------------


def test_lipschitz_terminal_condition_slack_and_error():
    # alpha - alpha_v = 0.5, L_V mu = 0.1: (T3) 0.5 >= 0.1 * 1.2^(N-1) <=> N <= 9.83 -> N_max = 9
    slack = lipschitz_terminal_condition(1.0, 0.5, 2.0, 1.2, 0.05, 9)
    assert slack == pytest.approx(0.5 - 0.1 * 1.2**8)
    with pytest.raises(TighteningError) as info:
        lipschitz_terminal_condition(1.0, 0.5, 2.0, 1.2, 0.05, 10)
    msg = str(info.value)
    assert "N = 10" in msg and "0.5" in msg and "N = 9" in msg
    assert lipschitz_max_horizon(1.0, 0.5, 2.0, 1.2, 0.05) == 9


@pytest.mark.parametrize(
    ("alpha", "alpha_v", "L_V", "L", "mu"),
    [
        (1.0, 0.5, 2.0, 1.2, 0.05),
        (1.0, 0.9, 1.0, 1.5, 0.2),  # fails already at N = 1
        (1.0, 0.9, 1.0, 0.8, 0.2),  # L < 1: holds from some N on
        (1.0, 0.5, 1.0, 1.0, 0.3),
        (2.0, 1.0, 3.0, 1.05, 0.01),
    ],
)
def test_lipschitz_horizon_bounds_match_brute_force(alpha, alpha_v, L_V, L, mu):
    ok = [N for N in range(1, 400) if alpha - alpha_v >= L_V * L ** (N - 1) * mu]
    n_min, n_max = lipschitz_horizon_bounds(alpha, alpha_v, L_V, L, mu)
    if not ok:
        assert n_max == 0
    else:
        assert n_min == ok[0]
        if ok[-1] == 399:
            assert n_max == np.inf
        else:
            assert n_max == ok[-1]


def test_terminal_condition_validation():
    with pytest.raises(ValidationError, match="alpha"):
        lipschitz_terminal_condition(0.5, 1.0, 1.0, 1.1, 0.1, 5)
    with pytest.raises(ValidationError, match=r"^L must"):
        lipschitz_terminal_condition(1.0, 0.5, 1.0, 0.0, 0.1, 5)
    with pytest.raises(ValidationError, match=r"^mu must"):
        lipschitz_max_horizon(1.0, 0.5, 1.0, 1.1, -0.1)


# --------------------------------------------------------------------------------------------
# models for the offline estimates
# --------------------------------------------------------------------------------------------

# CSTR of docs/theory.md §4.5, written here independently of robmpc.systems
CSTR = dict(
    q=100.0, V=100.0, k0=7.2e10, ER=8750.0, Tf=350.0, dH=-5e4, rho=1000.0, cp=0.239, UA=5e4, CAf=1.0
)
SCALE = np.array([0.1, 10.0])


def cstr_rhs_physical(x, u):
    p = CSTR
    CA, T, Tc = x[..., 0], x[..., 1], u[..., 0]
    k = p["k0"] * np.exp(-p["ER"] / T)
    dCA = p["q"] / p["V"] * (p["CAf"] - CA) - k * CA
    dT = (
        p["q"] / p["V"] * (p["Tf"] - T)
        + (-p["dH"]) / (p["rho"] * p["cp"]) * k * CA
        + p["UA"] / (p["rho"] * p["cp"] * p["V"]) * (Tc - T)
    )
    return np.stack([dCA, dT], axis=-1)


def cstr_jacobian_physical(CA, T):
    p = CSTR
    k = p["k0"] * np.exp(-p["ER"] / T)
    dk = k * p["ER"] / T**2
    c = (-p["dH"]) / (p["rho"] * p["cp"])
    return np.array(
        [
            [-p["q"] / p["V"] - k, -dk * CA],
            [c * k, -p["q"] / p["V"] + c * dk * CA - p["UA"] / (p["rho"] * p["cp"] * p["V"])],
        ]
    )


def euler_cstr_model(dt=0.05):
    """Euler step in states scaled by (0.1 mol/L, 10 K), as in docs/theory.md §1.3."""

    def f(xs, u):
        return xs + dt * cstr_rhs_physical(xs * SCALE, u) / SCALE

    return NonlinearModel(f, 2, 1, dt=dt, x_test=[5.0, 35.0], u_test=[300.0], name="cstr_euler")


CSTR_REGION = ([3.0, 34.0], [7.0, 36.0], [250.0], [350.0])  # C_A in [0.3, 0.7], T in [340, 360]


def test_cstr_equilibrium_jacobian_matches_theory():
    J = cstr_jacobian_physical(0.5, 350.0)
    assert np.allclose(J, [[-1.99990, -0.0357], [209.19, 4.379]], rtol=2e-3)
    assert np.allclose(np.sort(np.linalg.eigvals(J).real), [-0.4543, 2.8334], atol=2e-4)


def test_cstr_lipschitz_estimate_reproduces_theory_value():
    model = euler_cstr_model()
    est = lipschitz_constant(model, *CSTR_REGION, n_samples=500, rng=np.random.default_rng(0))
    assert est.is_estimate and "estimate" in est.method
    assert est.value == pytest.approx(1.90, abs=0.01)  # docs/theory.md §1.3: ≈ 1.90
    assert est.value > 1
    # independent dense grid with the analytic Jacobian: the sampled estimate is a lower
    # estimate of the supremum and (with the box vertices sampled) attains it here
    Sinv = np.diag(1 / SCALE)
    dense = max(
        np.linalg.norm(np.eye(2) + 0.05 * Sinv @ cstr_jacobian_physical(ca, T) @ np.diag(SCALE), 2)
        for ca in np.linspace(0.3, 0.7, 61)
        for T in np.linspace(340, 360, 61)
    )
    assert est.raw_value <= dense + 1e-9
    assert est.raw_value == pytest.approx(dense, rel=1e-6)
    assert np.allclose(est.max_point[0], [7.0, 36.0])  # the corner (0.7 mol/L, 360 K)
    # safety factor
    est2 = lipschitz_constant(
        model, *CSTR_REGION, n_samples=100, safety_factor=1.1, rng=np.random.default_rng(1)
    )
    assert est2.value == pytest.approx(1.1 * est2.raw_value)


def test_lipschitz_constant_of_linear_model_is_induced_norm():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    Kg = rng.normal(size=(2, 3))
    model = LinearModel(A, B)
    region = (-np.ones(3), np.ones(3), -np.ones(2), np.ones(2))
    kw = dict(n_samples=20, rng=rng)
    assert lipschitz_constant(model, *region, **kw).value == pytest.approx(np.linalg.norm(A, 2))
    assert lipschitz_constant(model, *region, norm="inf", **kw).value == pytest.approx(
        np.abs(A).sum(axis=1).max()
    )
    assert lipschitz_constant(model, *region, norm="1", **kw).value == pytest.approx(
        np.abs(A).sum(axis=0).max()
    )
    M = rng.normal(size=(3, 3))
    P = M @ M.T + np.eye(3)
    lam, V = np.linalg.eigh(P)
    Ph, Pmh = V @ np.diag(lam**0.5) @ V.T, V @ np.diag(lam**-0.5) @ V.T
    est = lipschitz_constant(model, *region, P=P, K=Kg, **kw)
    assert est.closed_loop and est.norm == "P"
    assert est.value == pytest.approx(np.linalg.norm(Ph @ (A - B @ Kg) @ Pmh, 2))


def test_lipschitz_constant_validation():
    model = LinearModel(np.eye(2), np.ones((2, 1)))
    with pytest.raises(ValidationError, match="region_lb"):
        lipschitz_constant(model, [1.0, 0.0], [0.0, 1.0], [0.0], [1.0])
    with pytest.raises(DimensionError, match="region_lb"):
        lipschitz_constant(model, [0.0], [1.0], [0.0], [1.0])
    with pytest.raises(ValidationError, match="safety_factor"):
        lipschitz_constant(model, [0, 0], [1, 1], [0.0], [1.0], safety_factor=0.5)


# --------------------------------------------------------------------------------------------
# Jacobian polytope, disturbance bound, contraction metric
# --------------------------------------------------------------------------------------------


def test_jacobian_polytope_linear_model_is_a_single_vertex():
    A = np.array([[1.0, 0.2], [0.0, 0.9]])
    B = np.array([[0.0], [0.5]])
    jp = jacobian_polytope(
        LinearModel(A, B), [-1, -1], [1, 1], [-1], [1], 10, np.random.default_rng(0)
    )
    assert jp.n_vertices == 1 and jp.is_estimate
    assert np.allclose(jp.A_vertices[0], A) and np.allclose(jp.B_vertices[0], B)


def test_jacobian_polytope_contains_fresh_cstr_jacobians():
    model = euler_cstr_model()
    jp = jacobian_polytope(model, *CSTR_REGION, 300, np.random.default_rng(0))
    # Euler: B is constant, the four entries of A vary -> 2^4 vertices
    assert jp.n_vertices == 16
    rng = np.random.default_rng(99)
    lo, hi = np.array(CSTR_REGION[0]), np.array(CSTR_REGION[1])
    X = lo + (hi - lo) * rng.random((2000, 2))
    U = 250 + 100 * rng.random((2000, 1))
    A, B = model.jacobians(X, U)
    assert all(jp.contains(A[i], B[i]) for i in range(len(X)))
    # the vertices are extreme combinations of the bounds
    assert np.allclose(jp.A_vertices.min(axis=0), jp.A_lb)
    assert np.allclose(jp.A_vertices.max(axis=0), jp.A_ub)


def test_disturbance_bound_P_over_box_vertices():
    P = np.array([[2.0, 0.7], [0.7, 1.0]])
    Wb = Box([-0.1, -0.2], [0.1, 0.2])
    ref = max(
        np.sqrt(v @ P @ v) for v in np.array([[0.1, 0.2], [0.1, -0.2], [-0.1, 0.2], [-0.1, -0.2]])
    )
    assert disturbance_bound_P(P, Wb) == pytest.approx(ref)
    # sampling the box never exceeds it
    rng = np.random.default_rng(0)
    S = rng.uniform([-0.1, -0.2], [0.1, 0.2], size=(5000, 2))
    assert np.max(np.sqrt(np.einsum("ki,ij,kj->k", S, P, S))) <= ref + 1e-12
    assert disturbance_bound(Wb, "inf") == pytest.approx(0.2)
    assert disturbance_bound(Wb, "1") == pytest.approx(0.3)
    # vertices given directly
    assert disturbance_bound_P(P, [[0.1, 0.2], [-0.1, -0.2]]) == pytest.approx(
        np.sqrt(np.array([0.1, 0.2]) @ P @ np.array([0.1, 0.2]))
    )


def test_disturbance_bound_of_real_sets():
    from robmpc import Ellipsoid, Polytope

    P = np.diag([4.0, 1.0])
    assert disturbance_bound_P(P, Polytope.box([-1, -1], [1, 1])) == pytest.approx(np.sqrt(5))
    S = np.array([[1.0, 0.3], [0.3, 0.5]])  # {w' S^-1 w <= 1}: max ||w||_P = sqrt(lmax(S^½PS^½))
    lam = np.linalg.eigvals(np.linalg.cholesky(S).T @ P @ np.linalg.cholesky(S)).real.max()
    assert disturbance_bound_P(P, Ellipsoid(np.zeros(2), S)) == pytest.approx(np.sqrt(lam))


def _rates(A_list, B_list, P, Kg):
    lam, V = np.linalg.eigh(P)
    Ph, Pmh = V @ np.diag(lam**0.5) @ V.T, V @ np.diag(lam**-0.5) @ V.T
    return [np.linalg.norm(Ph @ (A - B @ Kg) @ Pmh, 2) for A, B in zip(A_list, B_list)]


def test_contraction_metric_scalar_deadbeat():
    cm = contraction_metric(np.array([[2.0]]), np.array([[1.0]]), rho_tol=1e-3)
    assert cm.rho <= 2e-3  # K = 2 gives a_cl = 0
    assert cm.K[0, 0] == pytest.approx(2.0, abs=2e-3)
    assert abs(2.0 - cm.K[0, 0]) <= cm.rho + 1e-6


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_contraction_metric_uncontrollable_mode_sets_the_rate(solver):
    # x1 is uncontrollable with eigenvalue 0.9 (0.8) at the two vertices: rho* = 0.9 exactly,
    # attained by K = [0, k2] with k2 in [1.1, 1.4] and a diagonal metric
    A_v = np.array([np.diag([0.9, 0.5]), np.diag([0.8, 2.0])])
    B = np.array([[0.0], [1.0]])
    cm = contraction_metric(A_v, B, solver=solver, rho_tol=1e-3)
    assert 0.9 - 1e-6 <= cm.rho <= 0.9 + 2e-3
    rates = _rates(A_v, [B, B], cm.P, cm.K)
    assert max(rates) <= cm.rho + 1e-5
    assert max(rates) >= 0.9 - 1e-6  # the uncontrollable eigenvalue bounds every metric


def test_contraction_metric_linear_system_given_rho_and_objectives():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    for objective in ("condition", "logdet", "trace"):
        cm = contraction_metric(A, B, rho=0.6, objective=objective)
        r = _rates([A], [B], cm.P, cm.K)[0]
        assert r <= 0.6 + 1e-6
        assert r >= max(abs(np.linalg.eigvals(A - B @ cm.K))) - 1e-9  # ||.||_P >= spectral radius
        assert np.all(np.linalg.eigvalsh(cm.P) > 0)
    # bisection: rate is >= the spectral radius of its own closed loop, and small (controllable)
    cm = contraction_metric(A, B, rho_tol=1e-2)
    assert cm.rho >= max(abs(np.linalg.eigvals(A - B @ cm.K))) - 1e-6
    assert cm.rho < 0.1


def test_contraction_metric_infeasible_and_validation():
    A_v = np.diag([1.2, 0.5])  # unstable uncontrollable mode: no contraction
    with pytest.raises(TighteningError, match="no contraction metric"):
        contraction_metric(A_v, np.array([[0.0], [1.0]]))
    with pytest.raises(ValidationError, match="rho"):
        contraction_metric(np.eye(2), np.ones((2, 1)), rho=1.0)
    with pytest.raises(ValidationError, match="objective"):
        contraction_metric(np.eye(2), np.ones((2, 1)), objective="volume")
    with pytest.raises(DimensionError, match="B"):
        contraction_metric(np.eye(2), np.ones((3, 1)))


def test_cstr_contraction_metric_contracts_sampled_pairs():
    """Metric from the Jacobian box of the Euler CSTR; check incremental contraction on
    sampled state pairs of the nonlinear model (u = v - K (x - z))."""
    model = euler_cstr_model()
    jp = jacobian_polytope(model, *CSTR_REGION, 200, np.random.default_rng(0))
    cm = contraction_metric(jp.A_vertices, jp.B_vertices, rho_tol=5e-3)
    assert cm.rho < 1
    assert max(_rates(jp.A_vertices, jp.B_vertices, cm.P, cm.K)) <= cm.rho + 1e-5
    rng = np.random.default_rng(5)
    lo, hi = np.array(CSTR_REGION[0]), np.array(CSTR_REGION[1])
    Xs = lo + (hi - lo) * rng.random((3000, 2))
    Zs = lo + (hi - lo) * rng.random((3000, 2))
    V = 250 + 100 * rng.random((3000, 1))
    Ux = V - (Xs - Zs) @ cm.K.T
    d_next = model.step(Xs, Ux) - model.step(Zs, V)
    d_now = Xs - Zs
    normP = lambda D: np.sqrt(np.einsum("ki,ij,kj->k", D, cm.P, D))  # noqa: E731
    assert np.all(normP(d_next) <= cm.rate * normP(d_now) * (1 + 1e-9))
    # the tube built from it
    Wb = Box([-0.01, -0.01], [0.01, 0.01])
    tube = cm.tube(disturbance_bound_P(cm.P, Wb))
    assert tube.radii(200)[-1] == pytest.approx(tube.delta, rel=1e-3)


# --------------------------------------------------------------------------------------------
# linearization-error bound
# --------------------------------------------------------------------------------------------


def test_linearization_error_bound_quadratic_model_exact_hessians():
    def f(x, u):
        return np.stack(
            [
                x[..., 0] + 0.1 * x[..., 0] ** 2,
                x[..., 1] + 0.1 * x[..., 0] * x[..., 1] + 0.1 * u[..., 0] ** 2,
            ],
            axis=-1,
        )

    model = NonlinearModel(f, 2, 1, dt=0.1)
    est = linearization_error_bound(
        model, [-1, -1], [1, 1], [-1], [1], n_samples=20, rng=np.random.default_rng(0)
    )
    # Hessians: F_0 -> diag(0.2, 0, 0); F_1 -> [[0, .1, 0], [.1, 0, 0], [0, 0, .2]]
    assert np.allclose(est.H, [0.2, 0.2], atol=1e-6)
    assert est.L_J == pytest.approx(np.sqrt(0.08), abs=1e-6)
    assert est.is_estimate and "estimate" in est.method
    lin = linearization_error_bound(
        LinearModel(np.eye(2), np.ones((2, 1))),
        [-1, -1],
        [1, 1],
        [-1],
        [1],
        n_samples=5,
        rng=np.random.default_rng(0),
    )
    assert np.allclose(lin.H, 0, atol=1e-8)


def test_linearization_error_bound_covers_cstr_remainders():
    model = euler_cstr_model()
    est = linearization_error_bound(
        model, *CSTR_REGION, n_samples=300, rng=np.random.default_rng(0), safety_factor=1.05
    )
    rng = np.random.default_rng(7)
    lo = np.array(CSTR_REGION[0] + CSTR_REGION[2])
    hi = np.array(CSTR_REGION[1] + CSTR_REGION[3])
    Zb = lo + (hi - lo) * rng.random((500, 3))
    Zn = np.clip(Zb + 0.3 * rng.normal(size=(500, 3)) * (hi - lo) / 4, lo, hi)
    A, B = model.jacobians(Zb[:, :2], Zb[:, 2:])
    lin = model.step(Zb[:, :2], Zb[:, 2:]) + np.einsum(
        "kij,kj->ki", np.concatenate([A, B], axis=2), Zn - Zb
    )
    r = model.step(Zn[:, :2], Zn[:, 2:]) - lin
    d2 = np.sum((Zn - Zb) ** 2, axis=1)
    assert np.all(np.abs(r) <= 0.5 * est.H[None, :] * d2[:, None] + 1e-12)
    assert np.all(np.linalg.norm(r, axis=1) <= est.remainder_bound(np.sqrt(d2)) + 1e-12)
    # and the bound is not vacuous: some remainder uses a fair part of it
    assert np.max(np.abs(r[:, 1]) / (0.5 * est.H[1] * d2 + 1e-300)) > 0.3


def _quadratic_model():
    def f(x, u):
        return np.stack(
            [
                x[..., 0] + 0.1 * x[..., 0] ** 2,
                x[..., 1] + 0.1 * x[..., 0] * x[..., 1] + 0.1 * u[..., 0] ** 2,
            ],
            axis=-1,
        )

    return NonlinearModel(f, 2, 1, dt=0.1)


def test_jacobian_hull_is_exact_for_affine_jacobians():
    # the Jacobian of a quadratic map is affine in (x, u): the hull of the Jacobians at the box
    # vertices contains every Jacobian in the box, with no inflation
    model = _quadratic_model()
    jp = jacobian_polytope(
        model,
        [-1, -1],
        [1, 1],
        [-1],
        [1],
        0,
        np.random.default_rng(0),
        kind="hull",
        grid_points=2,
        inflation=0.0,
    )
    assert jp.kind == "hull" and jp.n_vertices <= 8
    rng = np.random.default_rng(1)
    Z = rng.uniform(-1, 1, size=(200, 3))
    A, B = model.jacobians(Z[:, :2], Z[:, 2:])
    assert all(jp.contains(A[i], B[i]) for i in range(len(Z)))
    # and a pair outside the region's Jacobians is rejected
    assert not jp.contains(A[0] + 0.5 * np.eye(2), B[0])


def test_real_cstr_contraction_metric_hull_vs_box():
    """robmpc.systems.cstr (RK4, dt = 0.1 min, scaled deviation coordinates), region
    C_A in [0.4, 0.6] mol/L, T in [345, 355] K, T_c in [290, 330] K."""
    cstr_mod = pytest.importorskip("robmpc.systems.cstr")
    sysm = cstr_mod.cstr()
    model = sysm.model
    lb = sysm.to_scaled_state([0.4, 345.0])
    ub = sysm.to_scaled_state([0.6, 355.0])
    ul, uu = sysm.u_lb, sysm.u_ub
    box = jacobian_polytope(model, lb, ub, ul, uu, 200, np.random.default_rng(0))
    with pytest.raises(TighteningError, match="no contraction metric"):
        contraction_metric(box.A_vertices, box.B_vertices, rho_tol=1e-2)
    hull = jacobian_polytope(model, lb, ub, ul, uu, 0, np.random.default_rng(0), kind="hull")
    cm = contraction_metric(hull.A_vertices, hull.B_vertices, rho_tol=5e-3)
    assert cm.rho < 0.9
    # incremental contraction of the nonlinear RK4 model on sampled pairs whose inputs stay
    # in the box (the metric is an estimate: allow 1 % on top of the rate)
    rng = np.random.default_rng(3)
    Xs = lb + (ub - lb) * rng.random((4000, 2))
    Zs = lb + (ub - lb) * rng.random((4000, 2))
    Vs = ul + (uu - ul) * rng.random((4000, 1))
    Ux = Vs - (Xs - Zs) @ cm.K.T
    keep = np.all((Ux >= ul) & (Ux <= uu), axis=1)
    assert keep.sum() > 200
    Xs, Zs, Vs, Ux = Xs[keep], Zs[keep], Vs[keep], Ux[keep]
    d_next = model.step(Xs, Ux) - model.step(Zs, Vs)
    d_now = Xs - Zs
    nP = lambda D: np.sqrt(np.einsum("ki,ij,kj->k", D, cm.P, D))  # noqa: E731
    ratio = nP(d_next) / nP(d_now)
    assert np.max(ratio) <= 1.01 * cm.rate
    assert np.max(ratio) > 0.5 * cm.rate  # the rate is not vacuous


def test_terminal_level_ellipsoid_touches_the_tightened_box():
    from robmpc.tubes import terminal_level, terminal_norm_lipschitz

    Pf = np.array([[2.0, 0.5], [0.5, 1.0]])
    Fb = np.vstack([np.eye(2), -np.eye(2)])
    tube = LipschitzTube(1.1, 0.05)
    N = 6
    f_tight = np.ones(4) - tube.state_margins(Fb, N)[N - 1]
    Kf = np.array([[0.4, 0.9]])
    Gu = np.array([[1.0], [-1.0]])
    alpha = terminal_level(Pf, Fb, f_tight, K_f=Kf, G=Gu, g=[0.5, 0.5])
    # boundary of Phi_alpha = {x' Pf x <= alpha^2}: inside the tightened box and the input
    # bounds, touching one of them; 2 % larger leaves them
    t = np.linspace(0, 2 * np.pi, 4001)
    Lc = np.linalg.cholesky(Pf)
    Xb = np.linalg.solve(Lc.T, np.vstack([np.cos(t), np.sin(t)])).T * alpha
    viol_x = np.max(Xb @ Fb.T - f_tight)
    viol_u = np.max(np.abs(Xb @ Kf.T)) - 0.5
    assert max(viol_x, viol_u) <= 1e-9
    assert max(viol_x, viol_u) >= -1e-5
    assert max(np.max(1.02 * Xb @ Fb.T - f_tight), np.max(np.abs(1.02 * Xb @ Kf.T)) - 0.5) > 0
    # centre outside: error
    with pytest.raises(TighteningError, match="row 0"):
        terminal_level(Pf, Fb, f_tight, center=[1.0, 0.0])
    # L_V of ||x||_Pf in the 2-norm and sampled check in the inf-norm
    assert terminal_norm_lipschitz(Pf) == pytest.approx(np.sqrt(np.linalg.eigvalsh(Pf)[-1]))
    g = np.linspace(-1, 1, 201)  # brute force over a grid of the unit inf-ball
    E = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    brute = np.max(np.sqrt(np.einsum("ki,ij,kj->k", E, Pf, E)))
    assert terminal_norm_lipschitz(Pf, "inf") == pytest.approx(brute, rel=1e-12)
    assert terminal_norm_lipschitz(Pf, "1") == pytest.approx(np.sqrt(2.0))


def test_disturbance_bound_of_a_triangle_uses_its_vertices():
    from robmpc import Polytope

    V = np.array([[0.3, 0.0], [-0.1, 0.2], [-0.1, -0.25]])
    Wt = Polytope.from_vertices(V)
    assert disturbance_bound(Wt, "2") == pytest.approx(np.max(np.linalg.norm(V, axis=1)))
    P = np.diag([1.0, 9.0])
    assert disturbance_bound_P(P, Wt) == pytest.approx(np.sqrt(0.1**2 + 9 * 0.25**2))
    # no point of the triangle does better (random convex combinations)
    lam = np.random.default_rng(0).dirichlet(np.ones(3), size=5000)
    S = lam @ V
    assert np.max(np.sqrt(np.einsum("ki,ij,kj->k", S, P, S))) <= disturbance_bound_P(P, Wt)


def test_cstr_lipschitz_with_the_library_vector_field():
    """Same docs/theory.md §1.3 figure with robmpc.systems.cstr's vector field (scaled deviations:
    the offsets do not change the Jacobian, the scales (0.1, 10) are the same)."""
    cstr_mod = pytest.importorskip("robmpc.systems.cstr")
    sysm = cstr_mod.cstr()
    dt = 0.05

    def f(xs, us):
        x = sysm.x_offset + sysm.x_scale * xs
        u = sysm.u_offset + sysm.u_scale * us
        return xs + dt * cstr_mod.cstr_rhs(x, u, sysm.params) / sysm.x_scale

    model = NonlinearModel(f, 2, 1, dt=dt, name="cstr_euler_lib")
    lb = sysm.to_scaled_state([0.3, 340.0])
    ub = sysm.to_scaled_state([0.7, 360.0])
    est = lipschitz_constant(
        model, lb, ub, sysm.u_lb, sysm.u_ub, n_samples=300, rng=np.random.default_rng(0)
    )
    assert est.value == pytest.approx(1.90, abs=0.01)
    ours = lipschitz_constant(
        euler_cstr_model(), *CSTR_REGION, n_samples=300, rng=np.random.default_rng(0)
    )
    assert est.value == pytest.approx(ours.value, rel=1e-6)


def test_contraction_metric_tightening_objective_beats_the_round_metric():
    from robmpc import Polytope

    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    Wp = Polytope.box([-0.1, -0.1], [0.1, 0.1])
    Fs = np.array([[0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]]) / np.array(
        [[2.0], [2.0], [10.0], [10.0]]
    )
    Gs = np.array([[1.0], [-1.0]])

    def worst(cm):  # largest tightening per row of the tube, per unit 1/(1 - rho)
        wb = disturbance_bound_P(cm.P, Wp)
        return max(np.max(dual_norm(Fs, cm.P)), np.max(dual_norm(Gs @ cm.K, cm.P))) * wb, wb

    tight = contraction_metric(A, B, rho=0.7, objective="tightening", W=Wp, F=Fs, G=Gs)
    round_ = contraction_metric(A, B, rho=0.7)
    assert tight.rho_certified <= 0.7 + 1e-6
    w_tight, wb = worst(tight)
    assert wb <= 1 + 1e-6  # the normalization ||w||_P <= 1 at the vertices of W
    assert w_tight <= worst(round_)[0] + 1e-6
    assert w_tight < 0.5 * worst(round_)[0]  # and by a lot on this example
    with pytest.raises(ValidationError, match="tightening"):
        contraction_metric(A, B, rho=0.7, objective="tightening")


def test_tightening_is_a_deprecated_alias_of_tubes():
    """``robmpc.tightening`` warns at import and re-exports the objects of ``robmpc.tubes``."""
    import importlib
    import sys

    import robmpc.tubes

    sys.modules.pop("robmpc.tightening", None)
    with pytest.warns(DeprecationWarning, match="robmpc.tubes"):
        shim = importlib.import_module("robmpc.tightening")
    assert shim.__all__ == robmpc.tubes.__all__
    for name in robmpc.tubes.__all__:
        assert getattr(shim, name) is getattr(robmpc.tubes, name)
