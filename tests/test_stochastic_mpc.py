"""StochasticMPC (Hewing & Zeilinger 2018; Hewing, Wabersich & Zeilinger 2020), docs/theory.md §9.

The oracles: Monte Carlo violation rates of each chance constraint with a one-sided
Clopper-Pearson bound (scipy.stats.beta), margins recomputed here from the covariance
recursion (numpy) and scipy.stats quantiles, the robust margins of ConstraintTighteningMPC for
the bounded support of the same noise, and the extremal two-point distribution of Cantelli's
inequality.

The closed loop is vectorized over runs. That is exact for the indirect-feedback scheme: the
QP at time t depends only on the nominal state z_t (never on the measurement), so every run
gets the same plan and differs only in the feedback u = v_0 - K (x - z_t);
``test_plan_does_not_depend_on_the_measurement`` checks this on separate controllers.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg as sla
from scipy import stats

from robmpc import OCP, LinearModel, Polytope, QuadraticCost, simulate
from robmpc.controllers import ConstraintTighteningMPC, StochasticMPC
from robmpc.exceptions import (
    BackendError,
    DimensionError,
    OptionError,
    RobMPCError,
    ValidationError,
)
from robmpc.tubes import (
    chance_multiplier,
    error_covariances,
    probabilistic_reachable_set,
    stationary_covariance,
)

A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.5], [1.0]])
SIGMA = 0.1  # standard deviation of each noise component
SIGMA_W = SIGMA**2 * np.eye(2)
P_STATE = 0.05
P_INPUT = 0.05
CONFIDENCE = 0.99
RUNS, STEPS = 400, 50  # 2 * 10^4 counted steps per constraint row


def _ocp(horizon: int = 8) -> OCP:
    # the reference x1 = 3 lies outside x1 <= 2: the nominal state settles on the tightened
    # bound, so the chance constraint x1 <= 2 is active at every step after the transient
    return OCP(
        LinearModel(A, B),
        horizon,
        QuadraticCost(np.eye(2), 0.1 * np.eye(1)),
        Polytope.box([-10.0, -3.0], [2.0, 3.0]),
        Polytope.box([-1.0], [1.0]),
        state_reference=[3.0, 0.0],
    )


def _gaussian(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    return SIGMA * rng.standard_normal((*shape, 2))


def _uniform(rng: np.random.Generator, shape: tuple[int, int]) -> np.ndarray:
    a = np.sqrt(3.0) * SIGMA  # variance a^2 / 3 = SIGMA^2
    return rng.uniform(-a, a, (*shape, 2))


def _closed_loop(
    ctrl: StochasticMPC, noise, seed: int, runs: int = RUNS, steps: int = STEPS, x0=(0.0, 0.0)
):
    """States (runs, T+1, 2) and inputs (runs, T, 1) of the closed loop from ``x0``.

    Also the nominal states z_t (T, 2) and inputs v_t (T, 1) of the controller.
    """
    rng = np.random.default_rng(seed)
    W = noise(rng, (runs, steps))
    X = np.zeros((runs, steps + 1, 2))
    X[:, 0] = x0
    U = np.zeros((runs, steps, 1))
    Z = np.zeros((steps, 2))
    V = np.zeros((steps, 1))
    ctrl.reset()
    K = ctrl.K
    for t in range(steps):
        st = ctrl.step(X[0, t])
        assert st.plan is not None and not st.fallback
        Z[t], V[t] = st.plan.states[0], st.plan.inputs[0]
        U[:, t] = V[t] - (X[:, t] - Z[t]) @ K.T
        np.testing.assert_allclose(U[0, t], st.u, atol=1e-12)
        X[:, t + 1] = X[:, t] @ A.T + U[:, t] @ B.T + W[:, t]
    return X, U, Z, V


def _lower_bound(k: int, n: int) -> float:
    """One-sided Clopper-Pearson lower bound (CONFIDENCE) of a binomial proportion."""
    return 0.0 if k == 0 else float(stats.beta.ppf(1.0 - CONFIDENCE, k, n - k + 1))


def _violations(ctrl: StochasticMPC, X: np.ndarray, U: np.ndarray):
    """Per row: violation counts of the state rows (t = 1..T) and input rows (t = 0..T-1)."""
    F, f, G, g = ctrl.ocp.F, ctrl.ocp.f, ctrl.ocp.G, ctrl.ocp.g
    vx = np.einsum("mn,rtn->rtm", F, X[:, 1:]) > f
    vu = np.einsum("mn,rtn->rtm", G, U) > g
    return vx, vu


@pytest.mark.parametrize(
    ("distribution", "noise"),
    [("gaussian", _gaussian), ("chebyshev", _uniform), ("chebyshev", _gaussian)],
    ids=["gaussian-design-gaussian-noise", "chebyshev-design-uniform-noise", "chebyshev-gauss"],
)
def test_individual_violation_rates(distribution, noise):
    ctrl = StochasticMPC(
        _ocp(), SIGMA_W, state_risk=P_STATE, input_risk=P_INPUT, distribution=distribution
    )
    X, U, _, _ = _closed_loop(ctrl, noise, seed=1)
    vx, vu = _violations(ctrl, X, U)
    n = RUNS * STEPS
    for counts, p in ((vx.sum(axis=(0, 1)), P_STATE), (vu.sum(axis=(0, 1)), P_INPUT)):
        for k in counts:
            assert _lower_bound(int(k), n) <= p, (distribution, counts / n)
    assert ctrl.n_fallbacks == 0
    if distribution == "gaussian":
        # tight: the active row x1 <= 2 is violated at nearly the design rate once the
        # nominal state sits on its tightened bound (steps 20..T; the Gaussian quantile is
        # exact there). No binomial bound here: the steps of one run are correlated.
        rate = vx[:, 19:, 0].mean()
        assert 0.8 * P_STATE < rate, rate


@pytest.mark.parametrize(
    ("distribution", "noise", "umax"),
    [("gaussian", _gaussian, 0.5), ("chebyshev", _uniform, 1.0)],
    ids=["gaussian-design-gaussian-noise", "chebyshev-design-uniform-noise"],
)
def test_rates_where_the_constraints_are_active(distribution, noise, umax):
    """From x0 = (-4, 0) the input and the speed bound are active during the transient.

    Counted only at the steps where the nominal constraint is active (z_t or v_t on its
    tightened bound), where the design rate is reached for Gaussian noise.
    """
    ocp = OCP(
        LinearModel(A, B),
        10,
        QuadraticCost(np.eye(2), 0.1 * np.eye(1)),
        Polytope.box([-10.0, -1.0], [2.0, 1.0]),
        Polytope.box([-umax], [umax]),
    )
    ctrl = StochasticMPC(ocp, SIGMA_W, distribution=distribution, preset="high")
    runs, steps = 4000, 10
    X, U, Z, V = _closed_loop(ctrl, noise, seed=3, runs=runs, steps=steps, x0=(-4.0, 0.0))
    F, f, G, g = ocp.F, ocp.f, ocp.G, ocp.g
    active_x, active_u, hits_x, hits_u = 0, 0, 0, 0
    for t in range(1, steps):
        mx, mu = ctrl.margins_at(t)
        ax = np.abs(F @ Z[t] - (f - mx[0])) < 1e-6
        au = np.abs(G @ V[t] - (g - mu[0])) < 1e-6
        active_x += int(ax.sum()) * runs
        active_u += int(au.sum()) * runs
        hits_x += int((X[:, t] @ F[ax].T > f[ax]).sum())
        hits_u += int((U[:, t] @ G[au].T > g[au]).sum())
    # the scenario does what it says (the Chebyshev design keeps the inputs off their bound)
    assert active_x >= 2 * runs
    assert active_u >= 2 * runs or distribution == "chebyshev"
    for hits, n in ((hits_x, active_x), (hits_u, active_u)):
        if n == 0:
            continue
        assert _lower_bound(hits, n) <= P_STATE, hits / n
        if distribution == "gaussian":
            assert hits / n > 0.8 * P_STATE, hits / n


def test_monte_carlo_has_power():
    """The same check fails for a design without tightening (risk 0.5: Phi^-1(0.5) = 0)."""
    ctrl = StochasticMPC(_ocp(), SIGMA_W, state_risk=0.5, input_risk=0.5)
    assert np.allclose(ctrl.state_margins, 0.0)
    X, U, _, _ = _closed_loop(ctrl, _gaussian, seed=1, runs=100)
    vx, _ = _violations(ctrl, X, U)
    k = int(vx[:, :, 0].sum())
    assert _lower_bound(k, vx[:, :, 0].size) > P_STATE


def test_joint_violation_rates():
    ctrl = StochasticMPC(_ocp(), SIGMA_W, state_risk=P_STATE, input_risk=P_INPUT, joint=True)
    X, U, _, _ = _closed_loop(ctrl, _gaussian, seed=2)
    vx, vu = _violations(ctrl, X, U)
    n = RUNS * STEPS
    for v, p in ((vx.any(axis=2), P_STATE), (vu.any(axis=2), P_INPUT)):
        assert _lower_bound(int(v.sum()), n) <= p, v.mean()
    # the ellipsoid of level 1 - p in R^2 is wider than a half-space of level 1 - p
    ind = StochasticMPC(_ocp(), SIGMA_W, state_risk=P_STATE)
    assert np.all(ctrl.state_margins > ind.state_margins)


def _independent_margins(ctrl, t, gamma_x, gamma_u):
    """Margins of time t from Sigma_k (numpy loop), the gains and the given multipliers."""
    N = ctrl.horizon
    AK = A - B @ ctrl.K
    S = [np.zeros((2, 2))]
    for _ in range(t + N):
        S.append(AK @ S[-1] @ AK.T + SIGMA_W)
    F, G, KK = ctrl.ocp.F, ctrl.ocp.G, ctrl.K
    mx = np.array([[gamma_x * np.sqrt(Fj @ S[t + i] @ Fj) for Fj in F] for i in range(N + 1)])
    mu = np.array(
        [[gamma_u * np.sqrt(Gj @ KK @ S[t + i] @ KK.T @ Gj) for Gj in G] for i in range(N)]
    )
    return mx, mu


@pytest.mark.parametrize("t", [0, 1, 3, 40])
@pytest.mark.parametrize(
    ("distribution", "joint"),
    [("gaussian", False), ("chebyshev", False), ("gaussian", True), ("chebyshev", True)],
)
def test_margins_match_independent_computation(t, distribution, joint):
    ps, pu = 0.03, 0.1
    ctrl = StochasticMPC(
        _ocp(), SIGMA_W, state_risk=ps, input_risk=pu, distribution=distribution, joint=joint
    )
    if distribution == "gaussian" and not joint:
        gx, gu = stats.norm.ppf(1 - ps), stats.norm.ppf(1 - pu)
    elif distribution == "chebyshev" and not joint:  # Cantelli, one-sided
        gx, gu = np.sqrt((1 - ps) / ps), np.sqrt((1 - pu) / pu)
    elif distribution == "gaussian":
        gx, gu = np.sqrt(stats.chi2.ppf(1 - ps, 2)), np.sqrt(stats.chi2.ppf(1 - pu, 1))
    else:  # multivariate Chebyshev (Markov on e^T Sigma^-1 e)
        gx, gu = np.sqrt(2 / ps), np.sqrt(1 / pu)
    mx, mu = _independent_margins(ctrl, t, gx, gu)
    got_x, got_u = ctrl.margins_at(t)
    # after settling the controller uses Sigma_inf >= Sigma_k: equal to 1e-6 relative
    rtol = 1e-12 if t + ctrl.horizon <= ctrl.settling_steps else 1e-5
    np.testing.assert_allclose(got_x, mx, rtol=rtol, atol=1e-12)
    np.testing.assert_allclose(got_u, mu, rtol=rtol, atol=1e-12)
    assert np.all(got_x >= mx - 1e-12) and np.all(got_u >= mu - 1e-12)
    S_inf = sla.solve_discrete_lyapunov(A - B @ ctrl.K, SIGMA_W)
    F = ctrl.ocp.F
    np.testing.assert_allclose(ctrl.state_margins, gx * np.sqrt(np.diag(F @ S_inf @ F.T)))


def test_qp_uses_the_time_varying_margins():
    """The QP of time t has the bounds f - m_{t+i}: compare with cvxpy on the same data."""
    cp = pytest.importorskip("cvxpy")
    ctrl = StochasticMPC(_ocp(), SIGMA_W, preset="high")
    zs = []
    for t in range(3):
        st = ctrl.step(np.zeros(2))
        zs.append((t, st.plan))
    for t, plan in zs:
        mx, mu = ctrl.margins_at(t)
        N = ctrl.horizon
        ocp = ctrl.ocp
        z = cp.Variable((N + 1, 2))
        v = cp.Variable((N, 1))
        xr = np.array([3.0, 0.0])
        cons = [z[0] == plan.states[0]]
        cost = 0
        for i in range(N):
            cons += [z[i + 1] == A @ z[i] + B @ v[i], ocp.G @ v[i] <= ocp.g - mu[i]]
            cons += [ocp.F @ z[i + 1] <= ocp.f - mx[i + 1]]
            cost += cp.quad_form(z[i] - xr, np.eye(2)) + 0.1 * cp.sum_squares(v[i])
        cost += cp.quad_form(z[N] - xr, ocp.cost.P)
        cons += [ctrl.terminal_set.H @ z[N] <= ctrl.terminal_set.h]
        cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL")
        np.testing.assert_allclose(plan.inputs, v.value, atol=1e-5)


def test_tightening_smaller_than_robust():
    """Gaussian PRS margins < ConstraintTighteningMPC margins for the uniform noise box."""
    a = np.sqrt(3.0) * SIGMA
    W = Polytope.box([-a, -a], [a, a])  # support of the uniform noise of covariance SIGMA_W
    rob = ConstraintTighteningMPC(_ocp(), W)
    sto = StochasticMPC(_ocp(), SIGMA_W, state_risk=P_STATE, input_risk=P_INPUT, K=rob.K)
    mx, mu = sto.margins_at(0)
    assert np.all(mx[1:] < rob.state_margins[1:])
    assert np.all(mu[1:] < rob.input_margins[1:])
    # and the stationary ones below the robust last stage (which is below the mRPI support)
    assert np.all(sto.state_margins < rob.state_margins[-1])


def test_chebyshev_against_robust_for_truncated_gaussian():
    """Distribution-free margins pay for the unknown support (docs/theory.md §9.2).

    Noise: the Gaussian of covariance SIGMA_W truncated to the box |w_i| <= 3 SIGMA (its
    covariance is below SIGMA_W, so both designs are valid for it). The Cantelli margin
    4.359 sigma exceeds the robust 3 sigma at stage 1 but not at the stationary stage, where
    variances add (l2) and worst cases add (l1).
    """
    W = Polytope.box([-3 * SIGMA] * 2, [3 * SIGMA] * 2)
    rob = ConstraintTighteningMPC(_ocp(), W)
    gau = StochasticMPC(_ocp(), SIGMA_W, K=rob.K)
    che = StochasticMPC(_ocp(), SIGMA_W, K=rob.K, distribution="chebyshev")
    mg, _ = gau.margins_at(0)
    mc, _ = che.margins_at(0)
    assert np.all(mg[1:] < rob.state_margins[1:])
    assert np.all(mc[1] > rob.state_margins[1])
    assert np.all(che.state_margins < rob.state_margins[-1])


def test_plan_does_not_depend_on_the_measurement():
    """Indirect feedback: different noise, same plans; u = v_0 - K (x - z_t); z_{t+1} = z_{1|t}."""
    ctrls = [StochasticMPC(_ocp(), SIGMA_W) for _ in range(3)]
    rng = np.random.default_rng(5)
    xs = [np.zeros(2) for _ in ctrls]
    for _ in range(15):
        steps = [c.step(x) for c, x in zip(ctrls, xs, strict=True)]
        for c, st, x in zip(ctrls, steps, xs, strict=True):
            np.testing.assert_allclose(st.plan.inputs, steps[0].plan.inputs, atol=1e-9)
            np.testing.assert_allclose(st.u, st.plan.inputs[0] - c.K @ (x - st.plan.states[0]))
            np.testing.assert_allclose(c.nominal_state, st.plan.states[1])
        xs = [
            A @ x + B @ st.u + _gaussian(rng, (1, 1))[0, 0] for x, st in zip(xs, steps, strict=True)
        ]
    ctrls[0].reset()
    assert ctrls[0].nominal_state is None


def test_vectorized_loop_matches_simulate():
    """robmpc.simulate with the same noise reproduces run 0 of the vectorized closed loop."""
    ctrl = StochasticMPC(_ocp(), SIGMA_W)
    X, U, _, _ = _closed_loop(ctrl, _gaussian, seed=7, runs=3, steps=20)
    W = _gaussian(np.random.default_rng(7), (3, 20))
    for r in range(3):
        traj = simulate(LinearModel(A, B), ctrl, np.zeros(2), 20, disturbance=W[r])
        np.testing.assert_allclose(traj.states, X[r], atol=1e-9)
        np.testing.assert_allclose(traj.inputs, U[r], atol=1e-9)


def test_flat_noise_input():
    """E = [0; 1] (noise on the speed only): Sigma_1 is singular; margins and rates hold."""
    E = np.array([[0.0], [1.0]])
    sw = np.array([[0.02]])
    ocp = _ocp().replace(model=LinearModel(A, B, E=E))
    ctrl = StochasticMPC(ocp, sw, joint=True)
    AK = A - B @ ctrl.K
    S = [np.zeros((2, 2))]
    for _ in range(ctrl.horizon):
        S.append(AK @ S[-1] @ AK.T + E @ sw @ E.T)
    g = np.sqrt(stats.chi2.ppf(0.95, 2))
    mx, _ = ctrl.margins_at(0)
    want = np.array([[g * np.sqrt(Fj @ Si @ Fj) for Fj in ocp.F] for Si in S])
    k = min(ctrl.settling_steps, ctrl.horizon) + 1  # Sigma_k itself up to settling
    np.testing.assert_allclose(mx[:k], want[:k], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(mx, want, rtol=1e-5, atol=1e-14)
    assert np.all(mx >= want - 1e-14)
    rng = np.random.default_rng(8)
    runs, steps = 400, 40
    X = np.zeros((runs, steps + 1, 2))
    ctrl.reset()
    for t in range(steps):
        st = ctrl.step(X[0, t])
        u = st.plan.inputs[0] - (X[:, t] - st.plan.states[0]) @ ctrl.K.T
        X[:, t + 1] = X[:, t] @ A.T + u @ B.T + np.sqrt(0.02) * rng.standard_normal((runs, 1)) @ E.T
    viol = (np.einsum("mn,rtn->rtm", ocp.F, X[:, 1:]) > ocp.f).any(axis=2)
    assert _lower_bound(int(viol.sum()), viol.size) <= P_STATE


def test_saturate_projects_onto_the_input_set():
    ctrl = StochasticMPC(_ocp(), SIGMA_W, saturate=True)
    free = StochasticMPC(_ocp(), SIGMA_W)
    x = np.array([-1.0, -2.5])  # far from the nominal z_0 = 0 after the first step
    for c in (ctrl, free):
        c.step(np.zeros(2))
    a, b = ctrl.step(x), free.step(x)
    assert abs(b.u[0]) > 1.0 and "input_excess" in b.info
    np.testing.assert_allclose(a.u, np.clip(b.u, -1.0, 1.0))
    assert a.projected


def test_to_cvxpy_exports_the_stationary_problem():
    ctrl = StochasticMPC(_ocp(), SIGMA_W)
    np.testing.assert_allclose(ctrl.ocp.state_margins[1], ctrl.state_margins)
    assert ctrl.to_cvxpy() is not None


def test_backends_agree():
    ref = StochasticMPC(_ocp(), SIGMA_W, preset="high")  # clarabel at 1e-9
    other = ref.with_options(solver="daqp", form="condensed")
    for t in range(4):
        a, b = ref.step(np.zeros(2)), other.step(np.zeros(2))
        np.testing.assert_allclose(a.plan.inputs, b.plan.inputs, atol=1e-5, err_msg=str(t))


def test_fallback_is_the_shifted_plan():
    ctrl = StochasticMPC(_ocp(), SIGMA_W)
    ctrl.step(np.zeros(2))
    prev = ctrl.last_plan

    def failing_solve(**kwargs):
        raise BackendError("a solver failure injected by the test")

    ctrl.solver.solve = failing_solve
    st = ctrl.step(np.array([0.05, -0.02]))
    assert st.fallback
    np.testing.assert_allclose(st.plan.states[0], prev.states[1])
    np.testing.assert_allclose(ctrl.nominal_state, prev.states[2])


def test_expected_cost_offset():
    """E[J(x, u)] - J(z, v) over sampled errors of the prediction equals the closed form."""
    ctrl = StochasticMPC(_ocp(), SIGMA_W, preset="high")
    plan = ctrl.step(np.zeros(2)).plan
    N, K, c = ctrl.horizon, ctrl.K, ctrl.ocp.cost
    xr = np.array([3.0, 0.0])
    rng = np.random.default_rng(11)
    n = 40000
    e = np.zeros((n, 2))
    J = np.zeros(n)
    AK = A - B @ K
    for i in range(N + 1):
        dx = plan.states[i] + e - xr
        if i == N:
            J += np.einsum("ri,ij,rj->r", dx, c.P, dx)
            break
        du = plan.inputs[i] - e @ K.T
        J += np.einsum("ri,ij,rj->r", dx, c.Q, dx) + np.einsum("ri,ij,rj->r", du, c.R, du)
        e = e @ AK.T + _gaussian(rng, (n, 1))[:, 0]
    J0 = c.trajectory_cost(plan.states, plan.inputs, np.tile(xr, (N + 1, 1)), np.zeros((N, 1)))
    se = J.std() / np.sqrt(n)
    assert abs(J.mean() - J0 - ctrl.expected_cost_offset(0)) < 4 * se


def test_stationary_option():
    ctrl = StochasticMPC(_ocp(), SIGMA_W, transient=False)
    mx, mu = ctrl.margins_at(0)
    np.testing.assert_allclose(mx, np.tile(ctrl.state_margins, (ctrl.horizon + 1, 1)))
    np.testing.assert_allclose(mu, np.tile(ctrl.input_margins, (ctrl.horizon, 1)))
    X, U, _, _ = _closed_loop(ctrl, _gaussian, seed=4, runs=200, steps=30)
    vx, _ = _violations(ctrl, X, U)
    assert _lower_bound(int(vx[:, :, 0].sum()), vx[:, :, 0].size) <= P_STATE


def test_cantelli_is_tight_for_one_side():
    """The two-point law with mean 0, variance s^2 reaches P(X >= gamma s) = p."""
    p, s = 0.07, 0.3
    g = float(chance_multiplier(p, "chebyshev")[0])
    hi, lo = s * np.sqrt((1 - p) / p), -s * np.sqrt(p / (1 - p))
    mean, var = p * hi + (1 - p) * lo, p * hi**2 + (1 - p) * lo**2
    assert abs(mean) < 1e-15 and np.isclose(var, s**2)
    assert np.isclose(hi, g * s)  # so no smaller multiplier is valid for every law
    assert g < 1 / np.sqrt(p)  # the two-sided Chebyshev bound is looser


def test_prs_functions():
    AK = A - B @ np.array([[0.5, 1.0]])
    S = error_covariances(AK, SIGMA_W, 200)
    assert np.allclose(S[0], 0)
    S_inf = stationary_covariance(AK, SIGMA_W)
    np.testing.assert_allclose(S[-1], S_inf, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(S_inf - S[5]) >= -1e-14)
    R = probabilistic_reachable_set(S_inf, 0.1)
    rng = np.random.default_rng(0)
    e = rng.multivariate_normal(np.zeros(2), S_inf, size=20000)
    frac = float(np.mean(R.contains(e)))  # chi-square: exactly 0.9 in expectation
    assert abs(frac - 0.9) < 4 * np.sqrt(0.09 / e.shape[0])


@pytest.mark.parametrize(
    ("kwargs", "exc", "name"),
    [
        ({"state_risk": 0.0}, ValidationError, "state_risk"),
        ({"state_risk": 1.0}, ValidationError, "state_risk"),
        ({"input_risk": -0.1}, ValidationError, "input_risk"),
        ({"input_risk": float("nan")}, ValidationError, "input_risk"),
        ({"state_risk": [0.1, 0.2]}, DimensionError, "state_risk"),
        ({"state_risk": [0.1] * 4, "joint": True}, DimensionError, "state_risk"),
        ({"distribution": "laplace"}, OptionError, "distribution"),
        ({"terminal": "big"}, OptionError, "terminal"),
        ({"K": np.zeros((1, 2))}, ValidationError, "K"),
        ({"K": np.zeros((2, 2))}, DimensionError, "K"),
        ({"settle_rtol": 0.0}, ValidationError, "settle_rtol"),
    ],
)
def test_bad_input(kwargs, exc, name):
    with pytest.raises(exc, match=name):
        StochasticMPC(_ocp(), SIGMA_W, **kwargs)


@pytest.mark.parametrize(
    ("cov", "exc"),
    [
        (np.array([[1.0, 0.0], [0.0, -0.1]]), ValidationError),  # not PSD
        (np.array([[1.0, 0.5], [0.0, 1.0]]), ValidationError),  # not symmetric
        (np.eye(3), DimensionError),
        (np.ones(2), DimensionError),
    ],
)
def test_bad_covariance(cov, exc):
    with pytest.raises(exc, match="noise_covariance"):
        StochasticMPC(_ocp(), cov)


def test_bad_ocp():
    with pytest.raises(RobMPCError, match="ocp"):
        StochasticMPC("not an ocp", SIGMA_W)
