"""Robust adaptive tube MPC (issue 6): oracle, closed loop, conservatism, errors.

Example (``_example``): the 2-state system that docs/theory.md §5.1 quotes from a student
reimplementation of Lorenzen, Cannon, Allgöwer (2019): A0 = [[0.85, 0.5], [0.6, 0.6]],
A1 = diag(0.1, 0.3), A2 = [[0, 0.2], [0, 0]], B0 = [1.5; 0.4], B_i = 0, |w_i| <= 0.05,
|u| <= 2. Its provenance is unconfirmed ([U] in THEORY): it is *not* a published check, only
a convenient open-loop-unstable plant. Our variant: prior set = the unit ball (inside the box
[-1, 1]^2 of that source), state box |x_i| <= 10 (the source has only x_i >= -10; a bounded
box gives a bounded terminal set), horizon 10, contraction rate 0.7.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.controllers.adaptive import AdaptiveSettings, AdaptiveSLMPC, AdaptiveTubeMPC

A0 = np.array([[0.85, 0.5], [0.6, 0.6]])
A1 = np.diag([0.1, 0.3])
A2 = np.array([[0.0, 0.2], [0.0, 0.0]])
B0 = np.array([[1.5], [0.4]])
W_BAR = 0.05


def _model() -> robmpc.LinearParameterAffineModel:
    return robmpc.LinearParameterAffineModel(A0, B0, [A1, A2], [np.zeros((2, 1))] * 2)


X_SET = robmpc.Polytope.box([-10.0, -10.0], [10.0, 10.0])
U_SET = robmpc.Polytope.box([-2.0], [2.0])
PRIOR = robmpc.Ellipsoid(np.zeros(2), np.eye(2))


@pytest.fixture(scope="module")
def metric() -> robmpc.tubes.ContractionMetric:
    """P, K, rho from the LMI at the vertices of [-1, 1]^2 (contains the prior)."""
    import itertools

    m = _model()
    th = np.array(list(itertools.product([-1.0, 1.0], repeat=2)))
    Av = np.stack([m.A_of(t) for t in th])
    Bv = np.stack([m.B_of(t) for t in th])
    return robmpc.tubes.contraction_metric(Av, Bv, rho=0.7)


def _controller(metric, **kw) -> AdaptiveTubeMPC:
    args = dict(state_set=X_SET, input_set=U_SET, horizon=10, metric=metric, on_failure="raise")
    args.update(kw)
    return AdaptiveTubeMPC(_model(), PRIOR, W_BAR, **args)


def _theta_in_prior(rng: np.random.Generator, n: int) -> np.ndarray:
    d = rng.standard_normal((n, 2))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * np.sqrt(rng.uniform(0.0, 1.0, (n, 1)))  # uniform in the unit disk


# ----------------------------------------------------------------------------------------------
# the SOCP of one step against an independent cvxpy formulation
# ----------------------------------------------------------------------------------------------


def _cvxpy_step(ctrl: AdaptiveTubeMPC, x: np.ndarray, solver: str = "CLARABEL"):
    """The step's SOCP written from scratch with cvxpy norms (no auxiliary variables)."""
    import cvxpy as cp

    m = ctrl.model
    d = ctrl.design
    N, nx, nu = ctrl.N, ctrl.nx, ctrl.nu
    lam, U = np.linalg.eigh(d.P)
    S = (U * np.sqrt(lam)) @ U.T
    Si = np.linalg.inv(S)
    c = ctrl.parameter_set.center
    Sh = ctrl.parameter_set.sqrt_shape
    th = ctrl.theta_hat
    K = d.K
    Ac, Bc = m.A_of(c), m.B_of(c)
    Ah, Bh = m.A_of(th), m.B_of(th)
    z = cp.Variable((N + 1, nx))
    v = cp.Variable((N, nu))
    s = cp.Variable(N + 1)
    zh = cp.Variable((N + 1, nx))
    cons = [cp.norm(S @ (x - z[0])) <= s[0], zh[0] == x]
    cost = 0
    Fx, fx = X_SET.H, X_SET.h
    Gu, gu = U_SET.H, U_SET.h
    cx = np.linalg.norm(Fx @ Si, axis=1)
    cu = np.linalg.norm(Gu @ K @ Si, axis=1)
    for k in range(N):
        Dk = cp.hstack(
            [
                cp.reshape(m.A_list[i] @ z[k] + m.B_list[i] @ v[k], (nx, 1), order="F")
                for i in range(2)
            ]
        )
        uh = v[k] - K @ (zh[k] - z[k])
        cons += [
            s[k + 1]
            >= d.rho * s[k]
            + cp.norm(S @ (Ac @ z[k] + Bc @ v[k] - z[k + 1]))
            + cp.norm(S @ Dk @ Sh, "fro")
            + d.w_bar,
            zh[k + 1] == Ah @ zh[k] + Bh @ uh,
            Gu @ v[k] + cu * s[k] <= gu,
        ]
        cost += cp.quad_form(zh[k], ctrl.Q) + cp.quad_form(uh, ctrl.R)
    for k in range(N + 1):
        cons.append(Fx @ z[k] + cx * s[k] <= fx)
    cons += [cp.norm(S @ z[N]) <= d.alpha, s[N] <= d.s_bar]
    cost += cp.quad_form(zh[N], ctrl.P_terminal)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=solver)
    u0 = v.value[0] - K @ (x - z.value[0])
    return prob.value, u0, prob.status


def test_one_step_socp_matches_cvxpy(metric):
    """Objective and first input of the native SOCP = cvxpy's independent SOCP (1e-5)."""
    ctrl = _controller(metric, preset="high")
    rng = np.random.default_rng(3)
    plant = ctrl.model.model(np.array([0.5, -0.4]))
    x = np.array([1.0, 1.5])
    checked = 0
    for t in range(6):
        step = ctrl.step(x)
        if t in (0, 2, 5):  # prior set, and after some (nested) set updates
            # re-solve the same step's data and compare with cvxpy
            obj_ref, u_ref, status = _cvxpy_step(ctrl, x)
            assert status == "optimal"
            assert step.plan is not None
            assert abs(step.plan.cost - obj_ref) <= 1e-5 * max(1.0, abs(obj_ref))
            np.testing.assert_allclose(step.u, u_ref, atol=1e-5)
            checked += 1
        x = plant.step(x, step.u, rng.uniform(-W_BAR, W_BAR, 2))
    assert checked == 3
    assert ctrl.n_set_updates >= 1  # the comparison covered updated values
    # the structure was never rebuilt: same program object, values updated in place
    assert ctrl.solver.program is ctrl.socp.program


def test_default_settings_match_cvxpy_and_residuals_use_the_new_cones(metric):
    """Default preset and clarabel defaults (iterative refinement off) against the oracle.

    The step's own Solution carries the cone values of that step (written with Gx= / g=),
    so its residuals are those of the problem that was solved; the invariants of the tube
    row hold at the solution with the reported mismatch r_k = ||S(A(c) z_k + B(c) v_k -
    z_{k+1})||.
    """
    from robmpc.controllers.adaptive import CLARABEL_DEFAULT_OPTIONS

    ctrl = _controller(metric)
    assert ctrl.solver.settings.options["iterative_refinement_enable"] is False
    assert dict(CLARABEL_DEFAULT_OPTIONS) == {"iterative_refinement_enable": False}
    N, nx, nu = ctrl.N, ctrl.nx, ctrl.nu
    prog = ctrl.socp.program
    # no auxiliary variables: z, v, s, t, zh_1..zh_N; cones: initial, 2 per stage, terminal
    assert prog.n == (N + 1) * nx + N * nu + (N + 1) + N + N * nx
    assert len(prog.cones) == 2 * N + 2
    G0 = prog.cone_values()[0].copy()
    rng = np.random.default_rng(3)
    plant = ctrl.model.model(np.array([0.5, -0.4]))
    x = np.array([1.0, 1.5])
    d = ctrl.design
    for t in range(8):
        step = ctrl.step(x)
        sol = step.plan.solution
        assert sol.status.is_success
        assert sol.primal_residual() <= 1e-6 and sol.dual_residual() <= 1e-6
        assert len(sol.program.cones) == 2 * N + 2
        s, tt, r = step.info["tube"], step.info["param_terms"], step.info["mismatch"]
        np.testing.assert_array_less(d.rho * s[:-1] + r + tt + d.w_bar, s[1:] + 1e-6)
        if t in (0, 4, 7):
            obj_ref, u_ref, status = _cvxpy_step(ctrl, x)
            assert status == "optimal"
            assert abs(step.plan.cost - obj_ref) <= 1e-5 * max(1.0, abs(obj_ref))
            np.testing.assert_allclose(step.u, u_ref, atol=1e-5)
        x = plant.step(x, step.u, rng.uniform(-W_BAR, W_BAR, 2))
    assert ctrl.n_set_updates >= 1
    # the cone values were updated in place (same program object, new values loaded)
    assert ctrl.solver.program is prog
    Gx_now = ctrl.solver.current_program().cone_values()[0]
    assert np.max(np.abs(Gx_now - G0)) > 1e-3


def test_iterative_refinement_can_be_turned_back_on(metric):
    """solver_options override the controller's clarabel defaults; the step is the same."""
    a = _controller(metric)
    b = _controller(metric, solver_options={"iterative_refinement_enable": True})
    assert b.solver.settings.options["iterative_refinement_enable"] is True
    c = _controller(metric, solver="cvxpy:CLARABEL")
    assert "iterative_refinement_enable" not in c.solver.settings.options  # native only
    x = np.array([-2.0, 3.0])
    sa, sb = a.step(x), b.step(x)
    assert abs(sa.plan.cost - sb.plan.cost) <= 1e-7 * max(1.0, abs(sb.plan.cost))
    np.testing.assert_allclose(sa.u, sb.u, atol=1e-7)


def test_cvxpy_backend_through_solver_agrees(metric):
    """The same robmpc.SOCP through the "cvxpy:CLARABEL" backend gives the same step."""
    a = _controller(metric, preset="high")
    b = _controller(metric, solver="cvxpy:CLARABEL", preset="high")
    x = np.array([-2.0, 3.0])
    sa, sb = a.step(x), b.step(x)
    assert sa.plan is not None and sb.plan is not None
    assert abs(sa.plan.cost - sb.plan.cost) <= 1e-5 * max(1.0, abs(sa.plan.cost))
    np.testing.assert_allclose(sa.u, sb.u, atol=1e-5)


def test_frobenius_bound_monotone_under_nesting():
    """||L a|| + ||L M||_F <= ||L||_F for E(a, M M^T) inside the unit ball (lemma proved in the
    module docstring of robmpc.controllers.adaptive; checked here on random nested pairs).

    This is what makes the shifted plan feasible after a nested set update (module docstring).
    Containment is decided by the exact test of robmpc.Ellipsoid.contains_ellipsoid.
    """
    rng = np.random.default_rng(7)
    ball = robmpc.Ellipsoid(np.zeros(3), np.eye(3))
    worst = 0.0
    for _ in range(150):
        p = int(rng.integers(2, 4))
        L = rng.standard_normal((int(rng.integers(1, 4)), p)) * rng.exponential(1.0, (1, p))
        a = rng.standard_normal(p)
        a *= rng.uniform(0.0, 0.95) / np.linalg.norm(a)
        M = rng.standard_normal((p, p)) * rng.exponential(1.0, (p, p))
        unit = robmpc.Ellipsoid(np.zeros(p), np.eye(p)) if p != 3 else ball
        lo, hi = 0.0, 5.0
        for _ in range(40):  # largest scaling of M that stays inside
            mid = 0.5 * (lo + hi)
            inner = robmpc.Ellipsoid(a, mid * mid * (M @ M.T) + 1e-14 * np.eye(p))
            if unit.contains_ellipsoid(inner):
                lo = mid
            else:
                hi = mid
        Ms = lo * M
        ratio = (np.linalg.norm(L @ a) + np.linalg.norm(L @ Ms)) / np.linalg.norm(L)
        worst = max(worst, ratio)
    assert worst <= 1.0 + 1e-6


# ----------------------------------------------------------------------------------------------
# closed loop
# ----------------------------------------------------------------------------------------------


def _run(ctrl, theta, x0, W):
    plant = ctrl.model.model(theta)
    traj = robmpc.simulate(plant, ctrl, x0, W.shape[0], W)
    return traj


def test_monte_carlo_no_violations_recursive_feasibility(metric):
    """100 runs (60 uniform, 40 vertex disturbances), theta uniform in the prior ellipsoid."""
    ctrl = _controller(metric, on_failure="fallback")
    rng = np.random.default_rng(11)
    runs, T = 100, 20
    thetas = _theta_in_prior(rng, runs)
    x0 = np.array([1.0, 1.5])
    uni = robmpc.disturbances.UniformDisturbance(robmpc.Polytope.box([-W_BAR] * 2, [W_BAR] * 2))
    ver = robmpc.VertexDisturbance(robmpc.Polytope.box([-W_BAR] * 2, [W_BAR] * 2))
    n_viol = n_fallback = n_fail = 0
    contains_truth = True
    updates = []
    for i in range(runs):
        sampler = uni if i < 60 else ver
        W = sampler.sample(rng, (T,))
        traj = _run(ctrl, thetas[i], x0, W)
        n_viol += traj.violations(X_SET, U_SET).count
        n_fallback += int(np.sum(traj.fallbacks))
        n_fail += sum(not s.is_success for s in traj.statuses)
        contains_truth &= ctrl.parameter_set.contains(thetas[i], tol=1e-7)
        updates.append(ctrl.n_set_updates)
    assert n_viol == 0
    assert n_fallback == 0  # recursively feasible in every run, no fallback used
    assert n_fail == 0
    assert contains_truth
    print("set updates per run: mean", np.mean(updates), "min", min(updates), "max", max(updates))
    assert np.mean(np.asarray(updates) >= 1) >= 0.5  # most runs adapted their set


def test_shifted_plan_feasible_after_nested_update(metric):
    """Recursive feasibility from nesting, checked directly on the candidate of the proof.

    After each step the shifted plan (z_{k+1}, v_{k+1}, s_{k+1}) completed by the terminal law
    is evaluated with the *new* set and the new state: every constraint of the next SOCP holds.
    """
    ctrl = _controller(metric, preset="high")
    d = ctrl.design
    S = ctrl.S
    m = ctrl.model
    rng = np.random.default_rng(5)
    theta = np.array([-0.3, 0.6])
    plant = m.model(theta)
    x = np.array([-1.5, 2.0])
    checked_after_update = 0
    tol = 1e-6
    for _ in range(12):
        step = ctrl.step(x)
        plan = step.plan
        assert plan is not None and not step.fallback
        s_old = step.info["tube"]
        x = plant.step(x, step.u, rng.choice([-W_BAR, W_BAR], 2))
        before = ctrl.n_set_updates
        ctrl.observe(ctrl._prev[0], ctrl._prev[1], x)  # the update the next step would make
        c, Sh = ctrl.parameter_set.center, ctrl.parameter_set.sqrt_shape
        N = ctrl.N
        zN = plan.states[-1]
        vN = -d.K @ zN
        Z = np.vstack([plan.states[1:], (m.A_of(c) - m.B_of(c) @ d.K) @ zN])
        V = np.vstack([plan.inputs[1:], vN])
        s = np.empty(N + 1)
        s[:N] = s_old[1:]
        assert np.linalg.norm(S @ (x - Z[0])) <= s[0] + tol
        for k in range(N):
            r = np.linalg.norm(S @ (m.A_of(c) @ Z[k] + m.B_of(c) @ V[k] - Z[k + 1]))
            t = np.linalg.norm(S @ m.D(Z[k], V[k]) @ Sh)
            need = d.rho * s[k] + r + t + d.w_bar
            if k == N - 1:
                s[N] = need
            assert s[k + 1] >= need - tol
        assert s[N] <= d.s_bar + tol
        assert np.linalg.norm(S @ Z[N]) <= d.alpha + tol
        for k in range(N + 1):
            assert np.all(X_SET.H @ Z[k] + d.state_row_norms * s[k] <= X_SET.h + tol)
        for k in range(N):
            assert np.all(U_SET.H @ V[k] + d.input_row_norms * s[k] <= U_SET.h + tol)
        checked_after_update += ctrl.n_set_updates > before
        # undo the manual observation so that step() makes it (same data, same result)
        ctrl._prev = None
    assert checked_after_update >= 1


def test_conservatism_shrinks_with_the_set(metric):
    """Margins shrink and the feasible region grows as the set shrinks (vs the prior set)."""
    rng = np.random.default_rng(2)
    theta = np.array([0.6, -0.5])
    x0 = np.array([2.0, 2.5])
    T = 25
    W = rng.uniform(-W_BAR, W_BAR, (T, 2))
    adaptive = _controller(metric)
    fixed = _controller(metric, settings=AdaptiveSettings(update_set=False))
    tr_a = _run(adaptive, theta, x0, W)
    first_plan_states = adaptive.history.tube  # planned tubes per step
    final_shape = adaptive.parameter_set.shape
    final_center = adaptive.parameter_set.center
    tr_f = _run(fixed, theta, x0, W)
    # (1) tightening margins of a fixed plan at stages 1..N: prior set vs the learned set
    step0 = _controller(metric).step(x0)
    assert step0.plan is not None
    sig_prior = adaptive.tube_sizes(step0.plan.states, step0.plan.inputs, shape=PRIOR.shape)
    sig_final = adaptive.tube_sizes(step0.plan.states, step0.plan.inputs, shape=final_shape)
    assert np.all(sig_final[1:] < sig_prior[1:])
    assert sig_final[-1] < 0.8 * sig_prior[-1]
    assert len(first_plan_states) == T
    # (2) closed-loop cost: on this plant the two are within a fraction of a percent (the
    # constraints are rarely active); the cost comparison is in the CSTR test below
    cost_a = tr_a.closed_loop_cost(np.eye(2), np.eye(1))
    cost_f = tr_f.closed_loop_cost(np.eye(2), np.eye(1))
    assert abs(cost_a - cost_f) <= 0.05 * cost_f
    assert tr_a.violations(X_SET, U_SET).count == 0
    assert tr_f.violations(X_SET, U_SET).count == 0
    # (3) feasible region on a grid: learned set vs prior
    g = np.linspace(-10.0, 10.0, 15)
    probe = _controller(metric)
    n_prior = sum(probe.is_feasible([a, b]) for a in g for b in g)
    probe.set_parameter_set(final_center, final_shape)
    n_final = sum(probe.is_feasible([a, b]) for a in g for b in g)
    assert n_final > n_prior


# ----------------------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------------------


def test_bad_inputs(metric):
    m = _model()
    with pytest.raises(robmpc.exceptions.DimensionError, match="ntheta"):
        AdaptiveTubeMPC(m, robmpc.Ellipsoid(np.zeros(3), np.eye(3)), W_BAR, metric=metric)
    with pytest.raises(robmpc.exceptions.ValidationError, match="positive definite"):
        AdaptiveTubeMPC(m, (np.zeros(2), np.diag([1.0, 0.0])), W_BAR, metric=metric)
    with pytest.raises(robmpc.exceptions.ValidationError, match="positive definite"):
        AdaptiveTubeMPC(m, (np.zeros(2), np.diag([1.0, -1.0])), W_BAR, metric=metric)
    for bad in (0.0, -0.05, [0.05, 0.0], np.inf):
        with pytest.raises(robmpc.exceptions.ValidationError, match="w_bound"):
            AdaptiveTubeMPC(m, PRIOR, bad, metric=metric)
    with pytest.raises(robmpc.exceptions.DimensionError, match="w_bound"):
        AdaptiveTubeMPC(m, PRIOR, [0.05, 0.05, 0.05], metric=metric)
    with pytest.raises(robmpc.exceptions.ModelError):
        AdaptiveTubeMPC(m.model(), PRIOR, W_BAR, metric=metric)
    with pytest.raises(robmpc.exceptions.OptionError):
        AdaptiveSettings(point_estimate="kalman")
    with pytest.raises(robmpc.exceptions.OptionError):
        AdaptiveSettings(lms_gain=3.0)
    # no terminal set: disturbance too large for the constraints
    with pytest.raises(robmpc.TighteningError):
        AdaptiveTubeMPC(m, PRIOR, 1.5, state_set=X_SET, input_set=U_SET, metric=metric)


def test_references_rejected(metric):
    ctrl = _controller(metric)
    with pytest.raises(robmpc.exceptions.OptionError):
        ctrl.step([0.0, 0.0], state_reference=[1.0, 0.0])


def test_point_estimates_and_reset(metric):
    for pe in ("lms", "rls", "center"):
        ctrl = _controller(metric, settings=AdaptiveSettings(point_estimate=pe))
        tr = _run(ctrl, np.array([0.4, 0.3]), np.array([1.0, 1.5]), np.zeros((8, 2)))
        assert not np.any(tr.fallbacks)
        assert ctrl.parameter_set.contains(ctrl.theta_hat, tol=1e-7)
        assert ctrl.estimator.volume < PRIOR.volume()
        ctrl.reset()
        np.testing.assert_allclose(ctrl.theta_hat, PRIOR.center)
        np.testing.assert_allclose(ctrl.parameter_set.shape, PRIOR.shape)


# ----------------------------------------------------------------------------------------------
# nonlinear: successive linearization (AdaptiveSLMPC)
# ----------------------------------------------------------------------------------------------


def test_sl_linearization_of_an_affine_model_is_exact(metric):
    """For a linear plant written as a ParameterAffineModel the SL stage model is exact."""
    m = _model()

    def f0(x, u):
        return x @ A0.T + u @ B0.T

    def G(x, u):
        return np.stack([x @ A1.T, x @ A2.T], axis=-1)

    pam = robmpc.ParameterAffineModel(f0, G, 2, 1, 2)

    def sl_controller(**options):
        return AdaptiveSLMPC(
            pam,
            PRIOR,
            W_BAR,
            x_ref=np.zeros(2),
            u_ref=np.zeros(1),
            state_set=X_SET,
            input_set=U_SET,
            horizon=10,
            metric=metric,
            **options,
        )

    sl = sl_controller()
    rng = np.random.default_rng(0)
    Z, V = rng.standard_normal((10, 2)), rng.standard_normal((10, 1))
    st = sl._linearize(Z, V)
    np.testing.assert_allclose(st.A, np.broadcast_to(A0, st.A.shape), atol=1e-12)
    np.testing.assert_allclose(st.B, np.broadcast_to(B0, st.B.shape), atol=1e-12)
    np.testing.assert_allclose(st.a, 0.0, atol=1e-12)
    np.testing.assert_allclose(st.Ai[:, 0], np.broadcast_to(A1, (10, 2, 2)), atol=1e-12)
    np.testing.assert_allclose(st.Ai[:, 1], np.broadcast_to(A2, (10, 2, 2)), atol=1e-12)
    np.testing.assert_allclose(st.Bi, 0.0, atol=1e-12)
    np.testing.assert_allclose(st.di, 0.0, atol=1e-12)
    # hence the same first input as the linear controller at the same data
    lin = _controller(metric, preset="high")
    sl2 = sl_controller(preset="high")
    x = np.array([1.0, 1.5])
    a, b = lin.step(x), sl2.step(x)
    np.testing.assert_allclose(a.u, b.u, atol=1e-6)
    assert m.ntheta == 2


def _cstr_setup():
    from robmpc.systems.cstr import CSTRParameters, cstr_equilibrium

    sysc = robmpc.systems.cstr(dt=0.1, Tc_bounds=(250.0, 350.0))
    p0 = sysc.params

    def target(th):
        prm = CSTRParameters(k0=p0.k0 * th[0], dH=p0.dH * th[1] / th[0])
        e = cstr_equilibrium(350.0, prm)
        return sysc.to_scaled_state(e[:2]), np.atleast_1d(sysc.to_scaled_input(e[2]))

    X = robmpc.Polytope.box(sysc.x_lb, sysc.x_ub)
    U = robmpc.Polytope.box(sysc.u_lb, sysc.u_ub)
    return sysc, target, X, U


def test_cstr_adaptive_sl_closed_loop():
    """CSTR (docs/theory.md §4.5), uncertain k0 and (-dH) k0 (+-5 %): constraints, set, estimates."""
    sysc, target, X, U = _cstr_setup()
    pm = sysc.parameter_model
    w = 0.005
    ctrl = AdaptiveSLMPC(
        pm,
        robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
        w,
        x_ref=sysc.x_ref,
        u_ref=sysc.u_ref,
        state_set=X,
        input_set=U,
        horizon=15,
        region=([-0.6, -0.6], [0.6, 0.6]),
        settings=AdaptiveSettings(rho=0.95, terminal="none"),
        target=target,
    )
    theta = np.array([1.03, 0.975])
    rng = np.random.default_rng(1)

    class Plant:  # the Euler parameter model with the true parameter (what the set assumes)
        nx, nu, nw = 2, 1, 2

        def step(self, x, u, wk):
            return pm.step(x, u, theta, wk)

    T = 40
    x0 = sysc.to_scaled_state([0.3, 335.0])
    W = rng.uniform(-w, w, (T, 2))
    tr = robmpc.simulate(Plant(), ctrl, x0, T, W)
    assert tr.violations(X, U).count == 0
    assert ctrl.parameter_set.contains(theta, tol=1e-7)
    assert ctrl.n_set_updates >= 1
    assert ctrl.parameter_set.volume() < 0.5 * robmpc.Ellipsoid.ball([1.0, 1.0], 0.05).volume()
    assert np.linalg.norm(ctrl.theta_hat - theta) < 0.25 * np.linalg.norm(theta - 1.0)
    T_final = sysc.to_physical_state(tr.states[-1])[1]
    assert abs(T_final - 350.0) < 1.0
    assert np.sum(tr.fallbacks) <= 0.1 * T  # no recursive-feasibility guarantee here
    # non-adaptive robust controller with the prior set: offset from the wrong kinetics, and a
    # higher closed-loop cost measured against the true steady state
    fixed = AdaptiveSLMPC(
        pm,
        robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
        w,
        x_ref=sysc.x_ref,
        u_ref=sysc.u_ref,
        state_set=X,
        input_set=U,
        horizon=15,
        metric=ctrl.metric,
        region=([-0.6, -0.6], [0.6, 0.6]),
        settings=AdaptiveSettings(rho=0.95, terminal="none", update_set=False),
        target=target,
    )
    tf = robmpc.simulate(Plant(), fixed, x0, T, W)
    xr, ur = target(theta)

    def cost(traj):
        return float(np.sum((traj.states[:-1] - xr) ** 2) + 0.1 * np.sum((traj.inputs - ur) ** 2))

    assert tf.violations(X, U).count == 0
    assert cost(tr) < 0.9 * cost(tf)
    assert abs(sysc.to_physical_state(tf.states[-1])[1] - 350.0) > 1.0  # offset without adaptation


# ----------------------------------------------------------------------------------------------
# certified mode (settings.certified): docs/theory.md §6.2-6.3, error model "nominal"
# ----------------------------------------------------------------------------------------------

CERT_HALF = 0.6  # region C = x_ref +- 0.6 (scaled): the certified LMI exists there
CERT_TAU = 0.05


@pytest.fixture(scope="module")
def certified_cstr():
    sysc, target, X, U = _cstr_setup()
    region = (sysc.x_ref - CERT_HALF, sysc.x_ref + CERT_HALF)
    ctrl = AdaptiveSLMPC(
        sysc.parameter_model,
        robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
        0.005,
        x_ref=sysc.x_ref,
        u_ref=sysc.u_ref,
        state_set=X,
        input_set=U,
        horizon=15,
        region=region,
        settings=AdaptiveSettings(terminal="none", certified=True, trust_region=CERT_TAU),
        target=target,
    )
    return sysc, ctrl, region, X, U


def _sqrt(P):
    lam, V = np.linalg.eigh(P)
    return (V * np.sqrt(lam)) @ V.T


def _in_box(rng, lo, hi, n):
    return rng.uniform(lo, hi, (n, np.size(lo)))


def test_certified_design_reports_what_was_certified(certified_cstr):
    sysc, ctrl, region, _, _ = certified_cstr
    d = ctrl.design
    cert = d.certificate
    assert d.certified and cert["jacobian_method"].startswith("certified")
    assert cert["hessian_method"].startswith("certified")
    assert ctrl.jacobian_box.certified and not ctrl.jacobian_box.is_estimate
    assert 0.0 < d.rho < 1.0 and cert["rho"] == d.rho
    # the allowance is (1/2) ||P^(1/2)||_2 L_J tau^2 and is paid in w_bar
    S = _sqrt(d.P)
    expect = 0.5 * np.linalg.norm(S, 2) * cert["L_J"] * CERT_TAU**2
    assert cert["allowance"] == pytest.approx(expect, rel=1e-12)
    assert d.w_bar == pytest.approx(cert["w_bar_disturbance"] + cert["allowance"], rel=1e-12)
    # the region rows are tightened state rows: 4 more than the state set's box
    assert ctrl.Fx.shape[0] == 4 + 4 and ctrl.socp.rows_trust is not None
    # every sampled Jacobian of the augmented map over C x U x Theta_box lies in the box
    rng = np.random.default_rng(3)
    lo, hi = ctrl.theta_box
    Xs = _in_box(rng, *region, 3000)
    Ua = _in_box(rng, np.concatenate([sysc.u_lb, lo]), np.concatenate([sysc.u_ub, hi]), 3000)
    A, B = ctrl.augmented.jacobians(Xs, Ua)
    jp = ctrl.jacobian_box
    assert np.all(A >= jp.A_lb) and np.all(A <= jp.A_ub)
    assert np.all(B >= jp.B_lb) and np.all(B <= jp.B_ub)


def test_certified_allowance_bounds_the_linearization_remainder(certified_cstr):
    """(a) ||F(xi, th) - F_lin(xi; xi_bar, th)||_P <= allowance for ||xi - xi_bar|| <= tau."""
    sysc, ctrl, region, _, _ = certified_cstr
    pm = sysc.parameter_model
    d = ctrl.design
    S = _sqrt(d.P)
    rng = np.random.default_rng(11)
    lo, hi = ctrl.theta_box
    n = 400
    xl = np.concatenate([region[0], sysc.u_lb])
    xu = np.concatenate([region[1], sysc.u_ub])
    worst = 0.0
    for _ in range(5):
        Xb = _in_box(rng, xl, xu, ctrl.N)  # linearization points (one "plan")
        step = rng.standard_normal((ctrl.N, 3))
        step *= CERT_TAU * rng.uniform(0, 1, (ctrl.N, 1)) / np.linalg.norm(step, axis=1)[:, None]
        Xi = np.clip(Xb + step, xl, xu)  # stays in C x U; ||xi - xi_bar|| <= tau still
        assert np.all(np.linalg.norm(Xi - Xb, axis=1) <= CERT_TAU + 1e-15)
        st = ctrl._linearize(Xb[:, :2], Xb[:, 2:])
        for th in _in_box(rng, lo, hi, n // 5):
            A, B, a = st.at(th)
            lin = np.einsum("kij,kj->ki", A, Xi[:, :2]) + np.einsum("kij,kj->ki", B, Xi[:, 2:]) + a
            true = np.array([pm.step(Xi[k, :2], Xi[k, 2:], th) for k in range(ctrl.N)])
            r = np.linalg.norm((true - lin) @ S.T, axis=1)
            worst = max(worst, float(np.max(r)))
    allowance = d.certificate["allowance"]
    print(f"max remainder {worst:.3g}, certified allowance {allowance:.3g}")
    assert 0.0 < worst <= allowance


def test_certified_rate_holds_for_the_nonlinear_map(certified_cstr):
    """(b) ||F(x, v - K(x - z), th) - F(z, v, th)||_P <= rho ||x - z||_P on C x U x box."""
    sysc, ctrl, region, _, _ = certified_cstr
    pm = sysc.parameter_model
    d = ctrl.design
    S = _sqrt(d.P)
    rng = np.random.default_rng(12)
    lo, hi = ctrl.theta_box
    n = 20000
    x = _in_box(rng, *region, n)
    z = x + rng.standard_normal((n, 2)) * rng.choice([0.01, 0.1, 0.5], (n, 1))
    v = _in_box(rng, sysc.u_lb, sysc.u_ub, n)
    kappa = v - (x - z) @ d.K.T
    th = _in_box(rng, lo, hi, n)
    ok = np.all((z >= region[0]) & (z <= region[1]), axis=1) & np.all(
        (kappa >= sysc.u_lb) & (kappa <= sysc.u_ub), axis=1
    )
    assert ok.sum() > 5000
    x, z, v, kappa, th = x[ok], z[ok], v[ok], kappa[ok], th[ok]
    Fx = np.array([pm.step(a, b, c) for a, b, c in zip(x, kappa, th)])
    Fz = np.array([pm.step(a, b, c) for a, b, c in zip(z, v, th)])
    ratio = np.linalg.norm((Fx - Fz) @ S.T, axis=1) / np.linalg.norm((x - z) @ S.T, axis=1)
    print(f"max observed rate {ratio.max():.4f}, certified rho {d.rho:.4f}")
    assert ratio.max() <= d.rho + 1e-12
    assert ratio.max() > 0.5 * d.rho  # the bound is about the right size, not vacuous


def test_certified_closed_loop_monte_carlo_tube_containment(certified_cstr):
    """(c) vertex disturbances, true parameter in the prior: constraints, X_0, C, tubes."""
    sysc, ctrl, region, X, U = certified_cstr
    pm = sysc.parameter_model
    S = _sqrt(ctrl.design.P)
    rng = np.random.default_rng(13)
    w = 0.005
    runs, T = 12, 25
    solved = contained = 0
    for _ in range(runs):
        theta = 1.0 + _theta_in_prior(rng, 1)[0] * 0.05
        x = sysc.x_ref + rng.uniform(-0.35, 0.35, 2)
        ctrl.reset()
        last = None  # (z, s, age) of the latest solved plan
        for _t in range(T):
            assert X.contains(x) and np.all(x >= region[0] - 1e-9) and np.all(x <= region[1] + 1e-9)
            if last is not None:  # the true state is in the tube of the latest solved plan
                z, s, age = last
                assert np.linalg.norm(S @ (x - z[age])) <= s[age] + 1e-7
                contained += 1
            res = ctrl.step(x)
            if not res.fallback:
                solved += 1
                z0, s0 = res.plan.states[0], res.info["tube"][0]
                assert np.linalg.norm(S @ (x - z0)) <= s0 + 1e-7  # x_t in X_0
                last = (res.plan.states, res.info["tube"], 0)
            assert last is not None
            z, s, age = last
            last = (z, s, age + 1)
            u = np.asarray(res.u)
            assert U.contains(u)
            x = pm.step(x, u, theta, rng.choice([-w, w], 2))
    print(f"solved {solved} of {runs * T} steps, {contained} containment checks")
    assert solved >= 0.9 * runs * T and contained == runs * (T - 1)


def test_certified_bad_inputs_and_uncertifiable_region():
    """(d) option errors name the argument; a region without a certified metric raises."""
    for kw in (
        {"trust_region": 0.0},
        {"trust_region": -1.0},
        {"trust_region": float("nan")},
        {"trust_region": True},
        {"interval_subdivisions": 0},
        {"interval_subdivisions": 2.5},
        {"certified": "yes"},
    ):
        name = next(iter(kw))
        with pytest.raises(robmpc.exceptions.OptionError, match=name):
            AdaptiveSettings(**kw)
    with pytest.raises(robmpc.exceptions.OptionError, match="certified"):
        AdaptiveTubeMPC(
            _model(),
            PRIOR,
            W_BAR,
            state_set=X_SET,
            input_set=U_SET,
            settings=AdaptiveSettings(certified=True),
        )
    sysc, target, X, U = _cstr_setup()
    args = dict(
        x_ref=sysc.x_ref, u_ref=sysc.u_ref, state_set=X, input_set=U, horizon=5, target=target
    )
    prior = robmpc.Ellipsoid.ball([1.0, 1.0], 0.05)
    cert = AdaptiveSettings(terminal="none", certified=True)
    # the box containing the book's three initial states: no certified metric
    with pytest.raises(robmpc.exceptions.TighteningError, match="certified Jacobian box"):
        AdaptiveSLMPC(
            sysc.parameter_model,
            prior,
            0.005,
            region=([-2.1, -1.6], [1.1, 1.4]),
            settings=cert,
            **args,
        )
    with pytest.raises(robmpc.exceptions.ValidationError, match="u_region"):
        AdaptiveSLMPC(
            sysc.parameter_model,
            prior,
            0.005,
            region=([-0.6, -0.6], [0.6, 0.6]),
            u_region=([-1.0], [1.0]),
            settings=cert,
            **args,
        )
    # with the terminal tube the CSTR's parameter-dependent equilibrium leaves no terminal set
    with pytest.raises(robmpc.exceptions.TighteningError, match="terminal"):
        AdaptiveSLMPC(
            sysc.parameter_model,
            prior,
            0.005,
            region=([-0.6, -0.6], [0.6, 0.6]),
            settings=AdaptiveSettings(certified=True),
            **args,
        )


def test_default_mode_has_no_certified_parts(metric):
    """(e) default: no trust-region rows, no region rows, empty certificate."""
    ctrl = _controller(metric)
    assert not ctrl.design.certified and len(ctrl.design.certificate) == 0
    assert ctrl.socp.rows_trust is None and ctrl.Fx.shape[0] == 4
    assert not AdaptiveSettings().certified


def _quadratic_plant() -> robmpc.ParameterAffineModel:
    """The example plant plus 0.1 x_1^2 in the second state: nonlinear, G(0, 0) = 0."""

    def f0(x, u):
        x1, x2, u1 = x[..., 0], x[..., 1], u[..., 0]
        return np.stack(
            [
                A0[0, 0] * x1 + A0[0, 1] * x2 + B0[0, 0] * u1,
                A0[1, 0] * x1 + A0[1, 1] * x2 + B0[1, 0] * u1 + 0.1 * x1 * x1,
            ],
            axis=-1,
        )

    def G(x, u):
        c1 = np.stack([A1[0, 0] * x[..., 0], A1[1, 1] * x[..., 1]], axis=-1)
        c2 = np.stack([A2[0, 1] * x[..., 1], 0.0 * x[..., 1]], axis=-1)
        return np.stack([c1, c2], axis=-1)

    return robmpc.ParameterAffineModel(f0, G, 2, 1, 2, name="quadratic")


def test_certified_terminal_tube_on_a_quadratic_plant():
    """Terminal set of the nonlinear map: gamma bounds the regressor growth; Monte Carlo."""
    pam = _quadratic_plant()
    prior = robmpc.Ellipsoid.ball([0.0, 0.0], 0.3)
    w, C = 0.01, ([-2.0, -2.0], [2.0, 2.0])
    ctrl = AdaptiveSLMPC(
        pam,
        prior,
        w,
        x_ref=np.zeros(2),
        u_ref=np.zeros(1),
        state_set=X_SET,
        input_set=U_SET,
        horizon=10,
        region=C,
        settings=AdaptiveSettings(certified=True, trust_region=CERT_TAU),
    )
    d = ctrl.design
    assert d.certified and d.alpha > 0 and d.s_bar > 0 and d.r0 == 0.0 and d.t0 == 0.0
    S = _sqrt(d.P)
    Si = np.linalg.inv(S)
    Sh0 = _sqrt(prior.shape)
    rng = np.random.default_rng(14)
    # gamma: ||S (G(z, -K z) - G(0, 0)) Sigma0^(1/2)||_F <= gamma ||z||_P on X_f
    e = rng.standard_normal((2000, 2))
    e *= (d.alpha * rng.uniform(0, 1, (2000, 1))) / np.linalg.norm(e, axis=1)[:, None]
    zs = e @ Si.T
    Gz = np.array([pam.regressor(z, -d.K @ z) for z in zs])
    lhs = np.linalg.norm(S @ Gz @ Sh0, axis=(1, 2))
    assert np.all(lhs <= d.gamma * np.linalg.norm(e, axis=1) + 1e-12)
    # closed loop: vertex disturbances, true parameters in the prior
    solved = total = 0
    for _ in range(8):
        theta = _theta_in_prior(rng, 1)[0] * 0.3
        x = rng.uniform(-1.0, 1.0, 2)
        ctrl.reset()
        last = None
        for _t in range(20):
            assert X_SET.contains(x) and np.all(np.abs(x) <= 2.0 + 1e-9)
            if last is not None:
                z, s, age = last
                assert np.linalg.norm(S @ (x - z[age])) <= s[age] + 1e-7
            res = ctrl.step(x)
            total += 1
            if not res.fallback:
                solved += 1
                last = (res.plan.states, res.info["tube"], 0)
            assert last is not None  # the first step is solved
            z, s, age = last
            last = (z, s, age + 1)
            assert U_SET.contains(np.asarray(res.u))
            x = pam.step(x, res.u, theta, rng.choice([-w, w], 2))
    print(f"quadratic plant: solved {solved} of {total}")
    assert solved >= 0.9 * total
