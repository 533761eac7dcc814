"""Robust SL-MPC on the CSTR: Lipschitz tubes, contraction tube, linearization-error SOCP tube.

Monte Carlo with worst-case (vertex) additive disturbances inside the assumed box, the plant
being the RK4 model plus the disturbance (the model the tubes are designed for); started inside
the feasible set, the robust controllers must never violate T <= 351 K or 290 <= T_c <= 330 K.
Tightening margins are recomputed here from the formulas of docs/theory.md §1.2-1.5.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.controllers.robust import (
    ContractionTubeMPC,
    LipschitzTubeMPC,
    RobustSLMPC,
    RobustSLSettings,
)
from robmpc.controllers.sqp import SuccessiveLinearizationMPC
from robmpc.exceptions import TighteningError, ValidationError
from robmpc.ocp import OCP
from robmpc.systems.cstr import cstr

REGION = ([-0.5, -0.5], [0.5, 0.1])
STARTS_PHYS = [(0.47, 347.0), (0.53, 350.5), (0.45, 349.0), (0.55, 346.0), (0.5, 345.5)]


def _setup(w_bound: float, N: int, T_ref: float = 350.0):
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=w_bound)
    x_ref, u_ref = sysc.x_ref, sysc.u_ref
    if T_ref != 350.0:
        from robmpc.systems.cstr import cstr_equilibrium

        eq = cstr_equilibrium(T_ref)
        x_ref = sysc.to_scaled_state(eq[:2])
        u_ref = np.atleast_1d(sysc.to_scaled_input(eq[2]))
    ocp = OCP(
        sysc.model,
        N,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=x_ref,
        input_reference=u_ref,
    )
    return sysc, ocp


def _monte_carlo(sysc, ctrl, runs: int, steps: int = 30, seed: int = 1):
    x0 = np.array([sysc.to_scaled_state(p) for p in STARTS_PHYS])
    # "started inside the feasible set": keep the starts where the first solve succeeds
    feasible = []
    for x in x0:
        ctrl.reset()
        feasible.append(ctrl.step(x).success)
    ctrl.reset()
    x0 = x0[np.array(feasible)]
    assert len(x0) >= 3
    X0 = x0[np.arange(runs) % len(x0)]
    res = robmpc.monte_carlo(
        sysc.model,
        ctrl,
        X0,
        steps,
        disturbance=robmpc.VertexDisturbance(sysc.disturbance_set()),
        rng=np.random.default_rng(seed),
    )
    return res, res.violations(sysc.state_set(), sysc.input_set(), tol=1e-9)


# -- Lipschitz tubes ---------------------------------------------------------------------------


def test_lipschitz_margins_follow_the_formula() -> None:
    sysc, ocp = _setup(1e-4, 3)
    ctrl = LipschitzTubeMPC(ocp, sysc.disturbance_set(), L=2.5, region=REGION)
    mu = np.sqrt(2) * 1e-4  # 2-norm of a vertex of the box
    assert ctrl.mu == pytest.approx(mu)
    r = mu * (2.5 ** np.arange(4) - 1) / 1.5
    F = ctrl.ocp.F
    expected = np.outer(r, np.linalg.norm(F, axis=1))
    expected[3] = expected[2]  # stage N handled by the terminal set (Omega in X_{N-1})
    np.testing.assert_allclose(ctrl.ocp.state_margins, expected, rtol=1e-12)
    np.testing.assert_allclose(ctrl.ocp.input_margins, 0.0)  # open loop: inputs untouched
    # margins enter the QP bounds only
    up = ctrl.lqp.qp.u[ctrl.lqp.rows.state].reshape(3, -1)
    np.testing.assert_allclose(up, ctrl.ocp.f[None] - expected[1:], rtol=1e-12)
    assert ctrl.lipschitz_method == "given by the user"
    t = ctrl.terminal
    assert t is not None and t.kind == "lipschitz"
    # (T3) alpha - alpha_v >= L_V L^(N-1) mu
    assert t.alpha - t.alpha_terminal >= t.required_margin
    assert t.beta <= t.alpha_terminal  # (T2), sampled


def test_lipschitz_constant_is_estimated_and_reported() -> None:
    sysc, ocp = _setup(1e-4, 3)
    ctrl = LipschitzTubeMPC(ocp, sysc.disturbance_set(), region=REGION)
    assert ctrl.lipschitz is not None and ctrl.lipschitz.is_estimate
    assert "estimate" in ctrl.lipschitz_method
    assert 2.0 < ctrl.L < 3.0  # open-loop unstable map: L > 1 in the 2-norm
    step = ctrl.step(sysc.to_scaled_state((0.47, 347.0)))
    assert step.success


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), "two"])
def test_lipschitz_constant_must_be_positive(bad) -> None:
    sysc, ocp = _setup(1e-4, 3)
    with pytest.raises(ValidationError, match="L must be"):
        LipschitzTubeMPC(ocp, sysc.disturbance_set(), L=bad, region=REGION)


def test_open_loop_lipschitz_tube_blows_up_with_the_horizon() -> None:
    sysc, ocp = _setup(2e-3, 10)
    with pytest.raises(TighteningError, match="empty"):
        LipschitzTubeMPC(ocp, sysc.disturbance_set(), region=REGION)
    sysc, ocp = _setup(1e-4, 6)  # tightened sets nonempty, but (T1)-(T3) cannot hold
    with pytest.raises(TighteningError, match=r"terminal conditions \(T1\)-\(T3\) cannot hold"):
        LipschitzTubeMPC(ocp, sysc.disturbance_set(), region=REGION)


def test_open_loop_lipschitz_monte_carlo_no_violations() -> None:
    sysc, ocp = _setup(1e-4, 4)
    ctrl = LipschitzTubeMPC(ocp, sysc.disturbance_set(), region=REGION, preset="high")
    res, v = _monte_carlo(sysc, ctrl, runs=50)
    assert v.count == 0
    assert np.all(res.recursively_feasible)


def test_prestabilized_lipschitz_monte_carlo_no_violations() -> None:
    sysc, ocp = _setup(2e-3, 10)
    ctrl = LipschitzTubeMPC(
        ocp, sysc.disturbance_set(), region=REGION, K="lqr", norm="lqr", preset="high"
    )
    assert ctrl.L < 1.0  # contractive in the LQR P-norm over the region
    assert np.all(ctrl.ocp.input_margins[1:] > 0)  # inputs are tightened with a feedback
    K = ctrl.K
    G = ctrl.ocp.G
    r = ctrl.tube.radii(10)
    from robmpc.tubes import dual_norm

    np.testing.assert_allclose(
        ctrl.ocp.input_margins, np.outer(r[:-1], dual_norm(G @ K, ctrl.tube.norm)), rtol=1e-12
    )
    res, v = _monte_carlo(sysc, ctrl, runs=60)
    assert v.count == 0
    assert np.all(res.recursively_feasible)


# -- contraction tube --------------------------------------------------------------------------


def test_contraction_tube_monte_carlo_and_less_conservative() -> None:
    sysc, ocp = _setup(2e-3, 10)
    W = sysc.disturbance_set()
    ctrl = ContractionTubeMPC(ocp, W, region=REGION, preset="high")
    assert 0.0 < ctrl.rho < 1.0
    assert "estimate" in ctrl.metric_method
    # tube s_k = w_bar (1 - rho^k) / (1 - rho), margins ||P^{-1/2} F_j|| s_k (docs/theory.md §1.5)
    s = ctrl.w_bar * (1 - ctrl.rho ** np.arange(11)) / (1 - ctrl.rho)
    Pinv = np.linalg.inv(ctrl.metric.P)
    F = ctrl.ocp.F
    cF = np.sqrt(np.einsum("ij,jk,ik->i", F, Pinv, F))
    np.testing.assert_allclose(ctrl.ocp.state_margins, np.outer(s, cF), rtol=1e-9)
    # the tube saturates at w_bar / (1 - rho); with the same W and N the open-loop Lipschitz
    # tube (L ~ 2.4, growing like L^k) leaves no feasible set at all
    assert np.all(ctrl.ocp.state_margins <= ctrl.w_bar / (1 - ctrl.rho) * cF + 1e-15)
    with pytest.raises(TighteningError):
        LipschitzTubeMPC(ocp, W, region=REGION)
    res, v = _monte_carlo(sysc, ctrl, runs=60)
    assert v.count == 0
    assert np.all(res.recursively_feasible)


def test_contraction_tube_rti_monte_carlo() -> None:
    sysc, ocp = _setup(2e-3, 10)
    ctrl = ContractionTubeMPC(
        ocp,
        sysc.disturbance_set(),
        region=REGION,
        settings=robmpc.controllers.sqp.SQPSettings(mode="rti"),
    )
    _, v = _monte_carlo(sysc, ctrl, runs=60)
    assert v.count == 0


def test_terminal_conditions_that_cannot_hold_raise() -> None:
    # target on the constraint T = 351 K: no terminal set fits inside the tightened set
    sysc, ocp = _setup(2e-3, 10, T_ref=351.0)
    with pytest.raises(TighteningError, match=r"terminal conditions \(K1\)-\(K3\) cannot hold"):
        ContractionTubeMPC(ocp, sysc.disturbance_set(), region=REGION)
    # the nominal controller accepts it and does violate the constraint under the same W
    nominal = SuccessiveLinearizationMPC(ocp, "osqp", preset="high")
    x0 = np.array([sysc.to_scaled_state(p) for p in STARTS_PHYS])
    res = robmpc.monte_carlo(
        sysc.model,
        nominal,
        x0,
        40,
        disturbance=robmpc.VertexDisturbance(sysc.disturbance_set()),
        rng=np.random.default_rng(1),
    )
    v = res.violations(sysc.state_set(), sysc.input_set(), tol=1e-9)
    assert v.n_state > 0


# -- linearization-error tube (SOCP) -----------------------------------------------------------


def _check_tube(ctrl: RobustSLMPC, tol: float = 1e-6) -> None:
    s, tau = ctrl.last_tube["s"], ctrl.last_tube["tau"]
    lhs = s[1:] - ctrl.rho * s[:-1] - ctrl.w_bar
    rhs = 0.5 * ctrl.L_tilde * (tau + ctrl.c_xi * s[:-1]) ** 2
    assert np.all(lhs >= rhs - tol)
    assert np.all(tau <= ctrl.robust_settings.trust_region + tol)
    assert s[-1] <= ctrl.s_bar + tol
    assert abs(s[0]) <= tol


def test_robust_sl_socp_monte_carlo_nominal_error_model() -> None:
    sysc, ocp = _setup(2e-3, 20)
    ctrl = RobustSLMPC(
        ocp,
        sysc.disturbance_set(),
        region=REGION,
        rho=0.9,
        robust_settings=RobustSLSettings(error_model="nominal"),
    )
    assert ctrl.socp.is_socp and len(ctrl.socp.cones) == 2 * 20
    assert ctrl.socp_solver.capabilities.soc
    st = ctrl.step(sysc.to_scaled_state((0.47, 347.0)))
    assert st.success
    _check_tube(ctrl)
    res, v = _monte_carlo(sysc, ctrl, runs=40)
    assert v.count == 0
    assert np.all(res.recursively_feasible)


def test_robust_sl_socp_theory_error_model() -> None:
    """docs/theory.md §6.2 bound (remainder at the real xi, c_xi > 0): feasible for tiny W only."""
    sysc, ocp = _setup(2e-3, 20)
    with pytest.raises(TighteningError, match="no fixed point"):
        RobustSLMPC(ocp, sysc.disturbance_set(), region=REGION, rho=0.9)
    sysc, ocp = _setup(2e-5, 20)
    ctrl = RobustSLMPC(
        ocp,
        sysc.disturbance_set(),
        region=REGION,
        rho=0.9,
        robust_settings=RobustSLSettings(trust_region=0.005),
    )
    assert ctrl.c_xi > 1.0
    st = ctrl.step(sysc.to_scaled_state((0.47, 347.0)))
    assert st.success
    _check_tube(ctrl)
    _, v = _monte_carlo(sysc, ctrl, runs=20)
    assert v.count == 0


# -- (K1) cost decrease of the terminal ingredients --------------------------------------------


def _rk4(f, x, u, dt):
    k1 = f(x, u)
    k2 = f(x + 0.5 * dt * k1, u)
    k3 = f(x + 0.5 * dt * k2, u)
    k4 = f(x + dt * k3, u)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _own_dare(sysc, x_ref, u_ref):
    """LQR gain and DARE weight at the target, from scipy and central differences of RK4."""
    from scipy.linalg import solve_discrete_are

    f, h = sysc.model.f, 1e-6
    A = np.column_stack(
        [
            (_rk4(f, x_ref + h * e, u_ref, 0.1) - _rk4(f, x_ref - h * e, u_ref, 0.1)) / (2 * h)
            for e in np.eye(2)
        ]
    )
    B = ((_rk4(f, x_ref, u_ref + h, 0.1) - _rk4(f, x_ref, u_ref - h, 0.1)) / (2 * h))[:, None]
    P = solve_discrete_are(A, B, sysc.Q, sysc.R)
    K = np.linalg.solve(sysc.R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def _fresh_samples(H, h, m, seed, shrink=1.0, centre=None):
    """Uniform points of {x : H (c + (x - c)/shrink) <= h} by rejection from its bounding box."""
    from scipy.optimize import linprog

    lo, hi = [], []
    for e in np.eye(H.shape[1]):
        lo.append(linprog(e, A_ub=H, b_ub=h, bounds=[(None, None)] * 2).fun)
        hi.append(-linprog(-e, A_ub=H, b_ub=h, bounds=[(None, None)] * 2).fun)
    lo, hi = np.array(lo), np.array(hi)
    c = np.zeros(H.shape[1]) if centre is None else centre
    lo, hi = c + shrink * (lo - c), c + shrink * (hi - c)
    Z = np.random.default_rng(seed).uniform(lo, hi, (m, H.shape[1]))
    inside = np.all((c + (Z - c) / shrink) @ H.T <= h, axis=1)
    return Z[inside]


def _decrease(sysc, Z, x_ref, u_ref, K, Pf):
    """V_f(z+) - V_f(z) + l(z, k_f(z)) and z+, with own RK4, own terminal law and own cost."""
    U = u_ref - (Z - x_ref) @ K.T
    Zn = _rk4(sysc.model.f, Z, U, 0.1)
    E, En, Du = Z - x_ref, Zn - x_ref, U - u_ref
    Vf = np.einsum("ki,ij,kj->k", E, Pf, E)
    Vn = np.einsum("ki,ij,kj->k", En, Pf, En)
    ell = np.einsum("ki,ij,kj->k", E, sysc.Q, E) + np.einsum("ki,ij,kj->k", Du, sysc.R, Du)
    return Vn - Vf + ell, ell, Zn


@pytest.mark.parametrize("tube", ["contraction", "lipschitz_lqr"])
def test_terminal_cost_decrease_holds_on_fresh_samples(tube) -> None:
    sysc, ocp = _setup(2e-3, 10)
    W = sysc.disturbance_set()
    if tube == "contraction":
        ctrl = ContractionTubeMPC(ocp, W, region=REGION)
    else:
        ctrl = LipschitzTubeMPC(ocp, W, region=REGION, K="lqr", norm="lqr")
    t = ctrl.terminal
    assert t is not None and t.terminal_cost_mode == "scale"  # default weight: may be scaled
    assert t.cost_decrease_checked_on.startswith("sampled")
    xr, ur = ocp.state_reference[-1], ocp.input_reference[-1]
    K, P_dare = _own_dare(sysc, xr, ur)
    np.testing.assert_allclose(t.K, K, rtol=1e-5)
    np.testing.assert_allclose(ocp.cost.P, P_dare, rtol=1e-5)  # the default is the DARE
    # the DARE weight is exact for the linearization only: the nonlinearity needs c* > 1
    assert 1.0 < t.cost_scale_required < 1.2
    assert t.cost_scale == pytest.approx(1.1 * t.cost_scale_required)
    Pf = ctrl.ocp.cost.P  # what the controller's QP uses
    np.testing.assert_allclose(Pf, t.cost_scale * P_dare, rtol=1e-5)
    np.testing.assert_allclose(ctrl.nominal_ocp.cost.P, ocp.cost.P)  # user's OCP untouched
    assert t.cost_decrease_margin <= t.cost_decrease_tolerance
    assert t.cost_decrease_ratio <= -0.09  # 10 % room from c = 1.1 c*
    # fresh samples of the set the decrease is claimed on: X_f (contraction) or
    # Phi_alpha = (alpha / alpha_v) (Omega - r) + r (Lipschitz)
    shrink = t.alpha / t.alpha_terminal
    Z = _fresh_samples(ctrl.ocp.Hf, ctrl.ocp.hf, 20000, seed=123, shrink=shrink, centre=xr)
    assert Z.shape[0] > 1000
    dec, ell, Zn = _decrease(sysc, Z, xr, ur, K, Pf)
    assert np.all(dec <= 1e-12)
    assert np.max(dec / ell) < -0.05
    assert np.all(Zn @ ctrl.ocp.Hf.T <= ctrl.ocp.hf + 1e-12)  # invariance (K1 first half)
    # the scaling was needed: the unscaled DARE weight fails somewhere on the same points
    dec0, _, _ = _decrease(sysc, Z, xr, ur, K, P_dare)
    assert np.max(dec0) > 0


def test_terminal_cost_decrease_user_weight_is_checked_not_changed() -> None:
    sysc, ocp = _setup(2e-3, 10)
    W = sysc.disturbance_set()
    first = ContractionTubeMPC(ocp, W, region=REGION)
    xr, ur = ocp.state_reference[-1], ocp.input_reference[-1]
    P = np.asarray(ocp.cost.P)
    small = ocp.replace(cost=robmpc.QuadraticCost(sysc.Q, sysc.R, 0.05 * P))
    with pytest.raises(
        TighteningError,
        match=r"\(K1\) cannot hold.*worst sample z = .*"
        r"terminal_cost='scale'",
    ):
        ContractionTubeMPC(small, W, metric=first.metric, region=REGION)
    # asked to scale, it does, and reports by how much
    scaled = ContractionTubeMPC(small, W, metric=first.metric, region=REGION, terminal_cost="scale")
    t = scaled.terminal
    assert t is not None and t.cost_scale > 15.0
    np.testing.assert_allclose(scaled.ocp.cost.P, t.cost_scale * 0.05 * P, rtol=1e-12)
    Z = _fresh_samples(scaled.ocp.Hf, scaled.ocp.hf, 5000, seed=7)
    K, _ = _own_dare(sysc, xr, ur)
    assert np.all(_decrease(sysc, Z, xr, ur, K, scaled.ocp.cost.P)[0] <= 1e-12)
    # a user weight that satisfies (K1) is kept exactly
    big = ocp.replace(cost=robmpc.QuadraticCost(sysc.Q, sysc.R, 3.0 * P))
    kept = ContractionTubeMPC(big, W, metric=first.metric, region=REGION)
    assert kept.terminal is not None and kept.terminal.cost_scale == 1.0
    assert kept.terminal.terminal_cost_mode == "check"
    assert kept.terminal.cost_scale_required < 1.0
    np.testing.assert_array_equal(kept.ocp.cost.P, 3.0 * P)
    Z = _fresh_samples(kept.ocp.Hf, kept.ocp.hf, 5000, seed=8)
    assert np.all(_decrease(sysc, Z, xr, ur, K, 3.0 * P)[0] <= 1e-12)
    with pytest.raises(robmpc.exceptions.OptionError, match="terminal_cost"):
        ContractionTubeMPC(ocp, W, metric=first.metric, region=REGION, terminal_cost="yes")


# -- certified bounds (interval arithmetic) carried into the controllers ------------------------

# On REGION the certified Jacobian box (interval hull, 64 vertices) is too loose for the LMI
# (no rho <= 0.9999); on this smaller box with 16 sub-boxes per dimension it is feasible.
SMALL = ([-0.1, -0.1], [0.1, 0.1])


def _lmi_min_eig(A, B, P, K, rho):
    """Smallest eigenvalue of [[rho^2 E, (A E + B Y)^T], [A E + B Y, E]], E = P^-1, Y = -K E."""
    E = np.linalg.inv(P)
    Y = -K @ E
    M = A @ E + B @ Y
    S = np.block([[rho**2 * E, M.T], [M, E]])
    return np.linalg.eigvalsh(0.5 * (S + S.T))[0] / np.linalg.eigvalsh(E)[-1]


def test_contraction_tube_with_certified_jacobians() -> None:
    from robmpc.tubes.estimates import jacobian_polytope

    sysc, ocp = _setup(1e-4, 10)
    W = sysc.disturbance_set()
    jp = jacobian_polytope(
        sysc.model, *SMALL, sysc.u_lb, sysc.u_ub, method="interval", subdivisions=16
    )
    assert jp.certified
    ctrl = ContractionTubeMPC(ocp, W, region=SMALL, jacobians=jp)
    assert ctrl.metric_certified and ctrl.jacobians is jp
    assert ctrl.metric_method.startswith("certified")
    P, K, rho = ctrl.metric.P, ctrl.metric.K, ctrl.rho
    assert 0.9 < rho < 0.9999
    # the LMI at every vertex of the certified box, checked here with numpy
    for A, B in zip(jp.A_vertices, jp.B_vertices):
        assert _lmi_min_eig(A, B, P, K, rho) >= -1e-7
    # hence contraction at the exact Jacobians of random points of SMALL x U
    rng = np.random.default_rng(5)
    X = rng.uniform(SMALL[0], SMALL[1], (2000, 2))
    U = rng.uniform(sysc.u_lb, sysc.u_ub, (2000, 1))
    Aj, Bj = sysc.model.jacobians(X, U)
    lam, V = np.linalg.eigh(P)
    Ph, Pmh = (V * np.sqrt(lam)) @ V.T, (V / np.sqrt(lam)) @ V.T
    rates = np.linalg.norm(Ph @ (Aj - Bj @ K) @ Pmh, 2, axis=(1, 2))
    assert np.all(rates <= rho + 1e-6)
    # the sampled grid design on the same box: much smaller (uncertified) rate
    sampled = ContractionTubeMPC(ocp, W, region=SMALL)
    assert sampled.metric_method.startswith("estimate") and not sampled.metric_certified
    assert sampled.rho < 0.6 < rho
    # jacobians="interval" builds the same box inside
    inner = ContractionTubeMPC(ocp, W, region=SMALL, jacobians="interval", subdivisions=16)
    assert inner.metric_method.startswith("certified")
    np.testing.assert_array_equal(inner.jacobians.A_ub, jp.A_ub)
    assert inner.rho == pytest.approx(rho)
    assert ctrl.step(sysc.to_scaled_state((0.49, 350.5))).success
    # on REGION the certified box admits no metric: the LMI's error, not a silent estimate
    with pytest.raises(TighteningError, match="no contraction metric"):
        ContractionTubeMPC(ocp, W, region=REGION, jacobians="interval", subdivisions=16)
    # a polytope computed over a smaller box than the region is refused
    with pytest.raises(ValidationError, match="does not contain the exact Jacobians"):
        ContractionTubeMPC(ocp, W, region=([-0.2, -0.2], [0.2, 0.1]), jacobians=jp)
    with pytest.raises(ValidationError, match="not both"):
        ContractionTubeMPC(ocp, W, region=SMALL, jacobians=jp, metric=ctrl.metric)


def test_robust_sl_takes_certified_linearization_bounds() -> None:
    from robmpc.tubes.estimates import linearization_error_bound

    sysc, ocp = _setup(1e-4, 10)
    W = sysc.disturbance_set()
    est = linearization_error_bound(
        sysc.model, *SMALL, sysc.u_lb, sysc.u_ub, method="interval", subdivisions=8
    )
    assert est.certified
    nominal = RobustSLSettings(error_model="nominal")
    ctrl = RobustSLMPC(
        ocp,
        W,
        region=SMALL,
        jacobians="interval",
        subdivisions=16,
        L_tilde=est,
        robust_settings=nominal,
    )
    assert ctrl.metric_method.startswith("certified") and ctrl.metric_certified
    assert ctrl.L_tilde_method.startswith("certified") and ctrl.linearization_error is est
    # Euclidean bound converted to the metric: ||r||_P <= ||P^(1/2)||_2 ||r||_2
    factor = np.sqrt(np.max(np.linalg.eigvalsh(ctrl.metric.P)))
    assert ctrl.L_tilde >= est.L_J * factor
    assert ctrl.L_tilde == pytest.approx(est.L_J * factor, rel=1e-9)
    # the converted bound dominates the remainder of the exact map at random pairs in C
    rng = np.random.default_rng(3)
    lo = np.concatenate([SMALL[0], sysc.u_lb])
    hi = np.concatenate([SMALL[1], sysc.u_ub])
    Z1, Z2 = rng.uniform(lo, hi, (500, 3)), rng.uniform(lo, hi, (500, 3))
    A, B = sysc.model.jacobians(Z1[:, :2], Z1[:, 2:])
    J = np.concatenate([A, B], axis=2)
    r = sysc.model.step(Z2[:, :2], Z2[:, 2:]) - sysc.model.step(Z1[:, :2], Z1[:, 2:])
    r = r - np.einsum("kij,kj->ki", J, Z2 - Z1)
    rP = np.sqrt(np.einsum("ki,ij,kj->k", r, ctrl.metric.P, r))
    assert np.all(rP <= 0.5 * ctrl.L_tilde * np.sum((Z2 - Z1) ** 2, axis=1))
    st = ctrl.step(sysc.to_scaled_state((0.49, 350.5)))
    assert st.success
    _check_tube(ctrl)
    # computed inside in the controller's metric: certified too
    inner = RobustSLMPC(
        ocp,
        W,
        region=SMALL,
        metric=ctrl.metric,
        L_tilde="interval",
        subdivisions=8,
        robust_settings=nominal,
    )
    assert inner.L_tilde_method.startswith("certified") and "P^(1/2)" in inner.L_tilde_method
    assert inner.linearization_error.certified
    # an estimate in some P-metric cannot be checked against this metric: refused
    inP = linearization_error_bound(
        sysc.model, *SMALL, sysc.u_lb, sysc.u_ub, P=np.eye(2), method="interval", subdivisions=4
    )
    with pytest.raises(ValidationError, match="P-metric"):
        RobustSLMPC(ocp, W, region=SMALL, metric=ctrl.metric, L_tilde=inP)


# -- certified terminal conditions (terminal_check="interval") --------------------------------


@pytest.mark.parametrize("tube", ["contraction", "lipschitz_lqr"])
def test_certified_terminal_bounds_dominate_fresh_samples(tube) -> None:
    """The interval proof's bounds of sup V_f(f(x, k_f(x))) and sup Delta are upper bounds of
    the values at 20000 fresh points (own RK4, own terminal law, own cost), and meet the
    requirements; the design is then no longer an estimate."""
    sysc, ocp = _setup(2e-3, 10)
    W = sysc.disturbance_set()
    if tube == "contraction":
        ctrl = ContractionTubeMPC(ocp, W, region=REGION, terminal_check="interval")
        required = ctrl.terminal.alpha - ctrl.terminal.required_margin
    else:
        ctrl = LipschitzTubeMPC(
            ocp, W, region=REGION, K="lqr", norm="lqr", terminal_check="interval"
        )
        required = ctrl.terminal.alpha_terminal
    t = ctrl.terminal
    cert = t.certificate
    assert cert.certified and not t.is_estimate
    assert t.cost_decrease_checked_on.startswith("certified")
    assert cert.beta_bound <= cert.beta_required == pytest.approx(required, rel=1e-15)
    assert cert.cost_decrease_bound <= cert.tolerance == t.cost_decrease_tolerance
    xr, ur = ocp.state_reference[-1], ocp.input_reference[-1]
    K, _ = _own_dare(sysc, xr, ur)
    shrink = t.alpha / t.alpha_terminal
    Z = _fresh_samples(ctrl.ocp.Hf, ctrl.ocp.hf, 20000, seed=7, shrink=shrink, centre=xr)
    dec, _, Zn = _decrease(sysc, Z, xr, ur, t.K, ctrl.ocp.cost.P)
    V = np.max(np.abs((Zn - xr) @ t.T.T), axis=1)
    assert V.max() <= cert.beta_bound
    assert dec.max() <= cert.cost_decrease_bound
    np.testing.assert_allclose(t.K, K, rtol=1e-5)


def test_certificate_fails_where_the_conditions_fail() -> None:
    """Where a real point violates a condition the proof must fail: the unscaled DARE weight
    (its decrease is positive at sampled points) and an invariance bound below the sampled
    supremum."""
    from robmpc.tubes.terminal import certify_terminal

    sysc, ocp = _setup(2e-3, 10)
    ctrl = ContractionTubeMPC(ocp, sysc.disturbance_set(), region=REGION)
    t = ctrl.terminal
    xr, ur = ocp.state_reference[-1], ocp.input_reference[-1]
    args = (ocp.model, t.T, xr, ur, t.K, t.alpha)
    req = t.alpha - t.required_margin
    P0 = np.asarray(ocp.cost.P)
    Q, R = ocp.cost.Q, ocp.cost.R
    Z = _fresh_samples(ctrl.ocp.Hf, ctrl.ocp.hf, 20000, seed=8, centre=xr)
    dec0, _, Zn = _decrease(sysc, Z, xr, ur, t.K, P0)
    assert dec0.max() > 1e-6  # the unscaled weight really fails somewhere
    c1 = certify_terminal(*args, req, P0, Q, R, tolerance=t.cost_decrease_tolerance, max_boxes=600)
    assert not c1.certified and not c1.cost_decrease_holds and c1.invariance_holds
    assert c1.cost_decrease_bound >= dec0.max()
    V = np.max(np.abs((Zn - xr) @ t.T.T), axis=1)
    c2 = certify_terminal(
        *args,
        0.999 * V.max(),
        t.terminal_weight,
        Q,
        R,
        tolerance=t.cost_decrease_tolerance,
        max_boxes=600,
    )
    assert not c2.certified and not c2.invariance_holds and c2.worst_box is not None
    assert c2.beta_bound >= V.max()


def test_certificate_bad_input() -> None:
    from robmpc.exceptions import OptionError
    from robmpc.tubes.terminal import certify_terminal

    sysc, ocp = _setup(2e-3, 10)
    with pytest.raises(OptionError, match="terminal_check"):
        ContractionTubeMPC(ocp, sysc.disturbance_set(), region=REGION, terminal_check="proof")
    xr, ur = ocp.state_reference[-1], ocp.input_reference[-1]
    K = np.zeros((1, 2))
    common = (ocp.model, np.eye(2), xr, ur, K)
    with pytest.raises(ValidationError, match="level"):
        certify_terminal(*common, -0.1, 0.1, np.eye(2), np.eye(2), np.eye(1))
    with pytest.raises(ValidationError, match="tolerance"):
        certify_terminal(*common, 0.1, 0.1, np.eye(2), np.eye(2), np.eye(1), tolerance="tiny")
    with pytest.raises(ValidationError, match="beta_required"):
        certify_terminal(*common, 0.1, -1.0, np.eye(2), np.eye(2), np.eye(1))
    with pytest.raises(ValidationError, match="max_boxes"):
        certify_terminal(*common, 0.1, 0.1, np.eye(2), np.eye(2), np.eye(1), max_boxes=0)
    with pytest.raises(ValidationError, match="T must be"):
        certify_terminal(
            ocp.model, np.zeros((2, 2)), xr, ur, K, 0.1, 0.1, np.eye(2), np.eye(2), np.eye(1)
        )
