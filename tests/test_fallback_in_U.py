"""Every applied input lies in U, on every path: solved plan, shifted plan, terminal law.

The cases are the ones of issue 12 (item 2): rigid tube MPC falling back with a large tube
feedback, successive-linearization MPC whose first QP is infeasible (terminal law), a
prestabilized Lipschitz tube in closed loop with disturbances beyond its design, and the
adaptive SL-MPC on the scaled CSTR of notebook 03. The expected inputs are recomputed here
from the law that produced them (the tube law of the shifted plan, the terminal law) and
clipped to the box; the general-polytope projection is checked against cvxpy.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import pytest

import robmpc
from robmpc.controllers.base import InputProjection
from robmpc.controllers.robust import LipschitzTubeMPC
from robmpc.controllers.sqp import SuccessiveLinearizationMPC
from robmpc.exceptions import OptionError, SolverFailureWarning
from robmpc.ocp import OCP
from robmpc.solution import CONSTRAINT_TOL
from robmpc.systems import double_integrator
from robmpc.systems.cstr import cstr, cstr_equilibrium


def _in_box(u, lo, hi) -> bool:
    return bool(np.all(u >= lo) and np.all(u <= hi))


# -- rigid tube MPC ----------------------------------------------------------------------------


def _double_integrator_ocp():
    system = double_integrator()
    ocp = robmpc.OCP(
        system.model,
        system.horizon,
        robmpc.QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )
    return system, ocp


def test_tube_mpc_shifted_plan_fallback_is_projected_onto_U() -> None:
    system, ocp = _double_integrator_ocp()
    ctrl = robmpc.TubeMPC(
        ocp, system.disturbance_set(), solver="osqp", form="condensed", preset="high"
    )
    first = ctrl.step(np.array([-5.0, -2.0]))
    assert first.success
    # the solved first input is on the bound up to solver accuracy: u lies in U exactly and
    # the step does not count as projected
    assert _in_box(first.u, system.u_lb, system.u_ub)
    assert not first.projected
    x = np.array([-3.0, 1.0])  # x - z_0 far outside the tube: the QP fails
    step = ctrl.step(x)
    assert step.fallback and step.info["fallback"] == "shifted_plan"
    plan = step.plan
    raw = plan.inputs[0] - ctrl.K @ (x - plan.states[0])  # the tube law of the shifted plan
    assert raw[0] < system.u_lb[0] - 1.0  # -4.29 on the run: far outside |u| <= 1
    assert _in_box(step.u, system.u_lb, system.u_ub)
    np.testing.assert_allclose(step.u, np.clip(raw, system.u_lb, system.u_ub), atol=1e-12)
    assert step.projected
    assert step.info["projection_distance"] == pytest.approx(float(np.linalg.norm(raw - step.u)))


def test_solver_failures_warn_once_naming_solver_and_status() -> None:
    system, ocp = _double_integrator_ocp()
    ctrl = robmpc.TubeMPC(
        ocp,
        system.disturbance_set(),
        solver="osqp",
        form="condensed",
        options=robmpc.ControllerOptions(max_iter=5),
    )
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        for _ in range(8):
            step = ctrl.step(np.array([-5.0, -2.0]))
            assert step.fallback
            assert _in_box(step.u, system.u_lb, system.u_ub)
    failures = [w for w in rec if issubclass(w.category, SolverFailureWarning)]
    assert len(failures) == 1
    msg = str(failures[0].message)
    assert "'osqp'" in msg and "max_iter" in msg and "solver=" in msg


# -- successive linearization ------------------------------------------------------------------


def _pendulum_ocp(Q=(100.0, 1.0), R=0.1, N=20):
    def f(x, u):
        th, w = x[..., 0], x[..., 1]
        return np.stack([w, -9.81 * np.sin(th) - 0.1 * w + u[..., 0]], axis=-1)

    model = robmpc.NonlinearModel(f, 2, 1, 0.05, continuous=True, nw=2)
    X = robmpc.Polytope.box([-np.pi, -4.0], [np.pi, 4.0])
    U = robmpc.Polytope.box([-6.0], [6.0])
    cost = robmpc.QuadraticCost(np.diag(Q), R * np.eye(1))
    return OCP(model, N, cost, state_set=X, input_set=U)


@pytest.mark.parametrize("x", [(2.5, 3.9), (3.0, -3.9)])
def test_sl_mpc_terminal_law_fallback_is_projected_onto_U(x) -> None:
    ctrl = SuccessiveLinearizationMPC(_pendulum_ocp())
    xv = np.array(x)
    step = ctrl.step(xv)
    assert step.fallback and step.info["fallback"] == "terminal_law"
    raw = ctrl.terminal_law(xv)
    assert abs(raw[0]) > 6.0 + 1.0
    assert _in_box(step.u, -6.0, 6.0)
    np.testing.assert_allclose(step.u, np.clip(raw, -6.0, 6.0), atol=1e-12)
    assert step.projected


def test_lipschitz_tube_closed_loop_inputs_stay_in_U() -> None:
    # prestabilized Lipschitz tube on the scaled CSTR, plant disturbances 3000 times the
    # design bound: states leave the tube, the solves fail, and the shifted plan's tube law
    # u = v - K (x - z) asks for inputs beyond the coolant limits
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=1e-4)
    ocp = OCP(
        sysc.model,
        3,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    ctrl = LipschitzTubeMPC(
        ocp, sysc.disturbance_set(), L=2.5, K="lqr", region=([-0.5, -0.5], [0.5, 0.1])
    )

    class Plant:
        nx, nu, nw = 2, 1, 2

        def step(self, x, u, w):
            return sysc.model.step(x, u) + w

    W = np.random.default_rng(0).uniform(-0.3, 0.3, (30, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SolverFailureWarning)
        traj = robmpc.simulate(Plant(), ctrl, sysc.to_scaled_state((0.5, 345.5)), 30, W)
    assert traj.n_fallbacks > 0
    assert np.all(traj.inputs >= sysc.u_lb) and np.all(traj.inputs <= sysc.u_ub)
    assert traj.violations(input_set=sysc.input_set(), tol=0.0).count == 0
    assert traj.projected is not None and traj.projected.any()


# -- adaptive SL-MPC on the CSTR of notebook 03 ------------------------------------------------


def _adaptive_cstr(horizon: int, **options):
    sysc = robmpc.systems.cstr(dt=0.1, Tc_bounds=(250.0, 350.0))
    p0 = sysc.params

    def target(theta):
        prm = robmpc.systems.CSTRParameters(k0=p0.k0 * theta[0], dH=p0.dH * theta[1] / theta[0])
        eq = cstr_equilibrium(350.0, prm)
        return sysc.to_scaled_state(eq[:2]), np.atleast_1d(sysc.to_scaled_input(eq[2]))

    ocp = robmpc.OCP(
        sysc.parameter_model,
        horizon,
        robmpc.QuadraticCost(np.eye(2), np.eye(1)),
        state_set=robmpc.Polytope.box(sysc.x_lb, sysc.x_ub),
        input_set=robmpc.Polytope.box(sysc.u_lb, sysc.u_ub),
    )
    ctrl = robmpc.AdaptiveSLMPC(
        ocp,
        robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
        0.005,
        x_ref=sysc.x_ref,
        u_ref=sysc.u_ref,
        region=([-0.6, -0.6], [0.6, 0.6]),
        settings=robmpc.AdaptiveSettings(rho=0.95, terminal="none"),
        target=target,
        rng=np.random.default_rng(0),
        **options,
    )
    return sysc, ctrl


def test_adaptive_sl_mpc_shifted_plan_fallback_is_projected_onto_U() -> None:
    sysc, ctrl = _adaptive_cstr(15)
    assert sysc.u_ub[0] == pytest.approx(5.0) and sysc.u_lb[0] == pytest.approx(-5.0)
    assert ctrl.step(np.zeros(2)).success
    x = np.array([3.0, 1.3])
    step = ctrl.step(x)
    assert step.fallback and step.info["fallback"] == "shifted_plan"
    plan = step.plan
    raw = plan.inputs[0] - ctrl.K @ (x - plan.states[0])
    assert raw[0] < -6.0
    assert _in_box(step.u, sysc.u_lb, sysc.u_ub)
    np.testing.assert_allclose(step.u, np.clip(raw, sysc.u_lb, sysc.u_ub), atol=1e-12)
    assert step.projected


def test_adaptive_sl_mpc_diverging_initial_guess_does_not_raise() -> None:
    # at x = (4.625, -1.880), inside X, the Euler rollout of the terminal law overflows to inf
    # within a 35-step horizon; the step must not raise (held-state guess instead)
    sysc, ctrl = _adaptive_cstr(35)
    x = np.array([4.625, -1.880])
    assert robmpc.Polytope.box(sysc.x_lb, sysc.x_ub).contains(x)
    step = ctrl.step(x)
    assert np.all(np.isfinite(step.u))
    assert _in_box(step.u, sysc.u_lb, sysc.u_ub)


# -- the projection itself ---------------------------------------------------------------------


def test_polytope_projection_matches_cvxpy() -> None:
    # U = {u in R^3 : |u_1| + |u_2| + |u_3| <= 1, u_1 - u_2 <= 0.2} is not a box
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    G = np.vstack([signs, [[1.0, -1.0, 0.0]]]).astype(float)
    g = np.concatenate([np.ones(8), [0.2]])
    proj = InputProjection(3, (G, g))
    assert proj.box is None
    rng = np.random.default_rng(3)
    u = cp.Variable(3)
    v = cp.Parameter(3)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(u - v)), [G @ u <= g])
    for _ in range(20):
        vv = rng.normal(scale=2.0, size=3)
        v.value = vv
        prob.solve(solver=cp.SCS, eps=1e-10, max_iters=200000)
        got = proj(vv)
        assert np.all(G @ got <= g + 1e-12)
        np.testing.assert_allclose(got, u.value, atol=1e-6)


def test_box_projection_is_a_clip_and_inside_points_stay() -> None:
    G = np.array([[1.0, 0.0], [-2.0, 0.0], [0.0, 0.5]])
    g = np.array([1.0, 4.0, 1.5])  # u_1 in [-2, 1], u_2 <= 3
    proj = InputProjection(2, (G, g))
    assert proj.box is not None
    np.testing.assert_array_equal(proj(np.array([5.0, 9.0])), [1.0, 3.0])
    np.testing.assert_array_equal(proj(np.array([-7.0, -9.0])), [-2.0, -9.0])
    inside = np.array([0.3, -1.0])
    np.testing.assert_array_equal(proj(inside), inside)


# -- one tolerance for violations ----------------------------------------------------------------


@pytest.mark.parametrize("excess", [5e-7, 2.8e-6])
def test_violation_tolerance_is_the_same_in_trajectory_and_closed_loop_cost(excess) -> None:
    system, _ = _double_integrator_ocp()
    U = system.input_set()

    def law(x):  # just above the upper bound |u| <= 1
        return np.full((np.atleast_2d(x).shape[0], 1), 1.0 + excess)

    traj = robmpc.simulate(system.model, law, np.zeros(2), 5)
    res = robmpc.studies.closed_loop_cost(
        system.model, law, np.zeros(2), 5, runs=2, Q=np.eye(2), R=np.eye(1), input_set=U
    )
    counted = excess > CONSTRAINT_TOL
    assert (traj.violations(input_set=U).count > 0) == counted
    assert (res.violations > 0) == counted


# -- with_options ------------------------------------------------------------------------------


def test_with_options_returns_a_controller_with_the_options_changed() -> None:
    system, ocp = _double_integrator_ocp()
    ctrl = robmpc.TubeMPC(ocp, system.disturbance_set(), solver="daqp", form="condensed")
    other = ctrl.with_options(solver="clarabel", form="sparse", preset="high")
    assert type(other) is robmpc.TubeMPC and other is not ctrl
    assert other.options.solver == "clarabel" and other.options.form == "sparse"
    assert ctrl.options.solver == "daqp"  # the original is unchanged
    x = np.array([-5.0, -2.0])
    a, b = ctrl.step(x), other.step(x)
    assert a.success and b.success
    np.testing.assert_allclose(a.u, b.u, atol=1e-5)  # two solvers, two transcriptions
    with pytest.raises(OptionError, match="solvr"):
        ctrl.with_options(solvr="osqp")


def test_with_options_on_sl_mpc() -> None:
    ctrl = SuccessiveLinearizationMPC(_pendulum_ocp(Q=(10.0, 1.0), R=1.0), "osqp")
    other = ctrl.with_options(solver="clarabel")
    assert isinstance(other, SuccessiveLinearizationMPC) and other.options.solver == "clarabel"
    x = np.array([0.3, 1.2])
    a, b = ctrl.step(x), other.step(x)
    assert a.success and b.success
    np.testing.assert_allclose(a.u, b.u, atol=1e-4)


def test_with_options_on_adaptive_sl_mpc() -> None:
    # the copy behaves as a controller constructed with the changed options, and the original
    # keeps its own solver, SOCP data and estimator
    _, ctrl = _adaptive_cstr(10)
    other = ctrl.with_options(preset="high")
    _, fresh = _adaptive_cstr(10, preset="high")
    assert type(other) is type(ctrl) and other.options.preset == "high"
    x = np.array([0.5, -0.5])
    a, b, c = ctrl.step(x), other.step(x), fresh.step(x)
    assert a.success and b.success and c.success
    np.testing.assert_allclose(b.u, c.u, atol=1e-8)
    np.testing.assert_allclose(a.u, c.u, atol=1e-5)
    assert ctrl.n_steps == other.n_steps == 1
