"""SuccessiveLinearizationMPC: RTI vs converged SQP in closed loop, the fast path, bad input.

The plant is the *continuous* ODE integrated by scipy's solve_ivp (LSODA, rtol 1e-10), not the
RK4 prediction model, so the loop sees a (small) model mismatch.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import robmpc
from robmpc.controllers.base import ControllerOptions
from robmpc.controllers.sqp import (
    SQPReport,
    SQPSettings,
    SuccessiveLinearizationMPC,
)
from robmpc.exceptions import ModelError, OptionError, SolveError, ValidationError
from robmpc.systems.cartpole import cartpole, cartpole_rhs
from robmpc.systems.cstr import cstr, cstr_rhs

N = 20


@pytest.fixture(scope="module")
def cstr_problem():
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    ocp = robmpc.OCP(
        sysc.model,
        N,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    return sysc, ocp


def _cstr_plant(sysc):
    def plant(xs, us):
        xp = sysc.to_physical_state(xs)
        up = sysc.to_physical_input(us)
        sol = solve_ivp(
            lambda t, x: cstr_rhs(x, up), (0.0, 0.1), xp, method="LSODA", rtol=1e-10, atol=1e-12
        )
        return sysc.to_scaled_state(sol.y[:, -1])

    return plant


def _closed_loop(ctrl, plant, x0, xr, ur, Q, R, steps):
    ctrl.reset()
    x = np.array(x0, dtype=float)
    J = 0.0
    X = [x]
    for t in range(steps):
        st = ctrl.step(x)
        assert st.success, (t, st.status, st.info.get("error"))
        e, v = x - xr, st.u - ur
        J += float(e @ Q @ e + v @ R @ v)
        x = plant(x, st.u)
        X.append(x)
    return J, np.array(X)


@pytest.mark.parametrize("x_phys", [(0.3, 335.0), (0.5, 345.0), (0.2, 340.0), (0.45, 349.0)])
def test_rti_closed_loop_cost_matches_converged_sqp(cstr_problem, x_phys) -> None:
    sysc, ocp = cstr_problem
    plant = _cstr_plant(sysc)
    x0 = sysc.to_scaled_state(x_phys)
    sqp = SuccessiveLinearizationMPC(ocp, "osqp", preset="high")
    rti = SuccessiveLinearizationMPC(ocp, "osqp", settings=SQPSettings(mode="rti"))
    args = (x0, sysc.x_ref, sysc.u_ref, sysc.Q, sysc.R, 40)
    J_sqp, X_sqp = _closed_loop(sqp, plant, *args)
    J_rti, X_rti = _closed_loop(rti, plant, *args)
    assert abs(J_rti - J_sqp) <= 1e-3 * J_sqp
    for X in (X_sqp, X_rti):
        assert np.max(np.abs(X[-1] - sysc.x_ref)) < 1e-5  # the plant reaches the target
        assert np.max(X[:, 1]) <= 0.1 + 1e-6  # T <= 351 K on the plant
    # after the first (converged) step, RTI solved exactly one QP per step
    assert rti.last_report is not None and rti.last_report.mode == "rti"
    assert rti.last_report.iterations == 1


def test_rti_cold_start_still_converges(cstr_problem) -> None:
    sysc, ocp = cstr_problem
    plant = _cstr_plant(sysc)
    x0 = sysc.to_scaled_state((0.45, 349.0))
    rti = SuccessiveLinearizationMPC(
        ocp, "osqp", settings=SQPSettings(mode="rti", rti_initialization="none")
    )
    sqp = SuccessiveLinearizationMPC(ocp, "osqp", preset="high")
    args = (x0, sysc.x_ref, sysc.u_ref, sysc.Q, sysc.R, 40)
    J_rti, X = _closed_loop(rti, plant, *args)
    J_sqp, _ = _closed_loop(sqp, plant, *args)
    assert np.max(np.abs(X[-1] - sysc.x_ref)) < 1e-4
    assert J_rti >= J_sqp * (1 - 1e-9)  # suboptimal, never better than the optimum
    assert J_rti <= 1.05 * J_sqp


def test_prepare_feedback_split_and_fixed_pattern(cstr_problem) -> None:
    """prepare() loads Jacobians; feedback(x) only touches the initial-state rows and solves."""
    sysc, ocp = cstr_problem
    ctrl = SuccessiveLinearizationMPC(ocp, "osqp", settings=SQPSettings(mode="rti"))
    program = ctrl.solver.program
    pattern = (program.A.indptr.copy(), program.A.indices.copy())
    setups = ctrl.solver.setups
    x = sysc.to_scaled_state((0.3, 335.0))
    first = ctrl.step(x)  # converged SQP initialization + prepare()
    assert first.info["sqp"].mode == "rti-init" and first.info["sqp"].converged
    calls = []
    model = ctrl.model
    orig = model.linearize_stages

    def counting(X, U):
        calls.append(np.shape(X))
        return orig(X, U)

    model.linearize_stages = counting  # type: ignore[method-assign]
    try:
        x = sysc.model.step(x, first.u)
        fb = ctrl.feedback(x)  # feedback only: no linearization
        assert calls == []
        assert fb.info["sqp"].mode == "rti" and fb.info["sqp"].time_linearize >= 0
        ctrl.prepare()
        assert calls == [(N, 2)]  # all N stages in one vectorized call
    finally:
        model.linearize_stages = orig  # type: ignore[method-assign]
    assert ctrl.solver.program is program  # never rebuilt
    assert np.array_equal(program.A.indptr, pattern[0])
    assert np.array_equal(program.A.indices, pattern[1])
    assert ctrl.solver.setups == setups  # never set up again
    assert ctrl.preparation_time > 0


def test_sqp_report_contents(cstr_problem) -> None:
    sysc, ocp = cstr_problem
    ctrl = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high")
    st = ctrl.step(sysc.to_scaled_state((0.6, 335.0)))
    rep = st.info["sqp"]
    assert isinstance(rep, SQPReport)
    assert rep.converged
    # default stop: the last step is below step_tol, or the observed rate bounds the rest
    d1, d0 = rep.step_norms[-1], rep.step_norms[-2]
    theta = d1 / d0
    assert d1 <= 1e-8 or (theta < 0.5 and theta / (1 - theta) * d1 <= 1e-8)
    # and the plan is where a run that always confirms with a last QP ends up
    confirm = SuccessiveLinearizationMPC(
        ocp, "clarabel", preset="high", settings=SQPSettings(contraction_stop=False)
    )
    st_c = confirm.step(sysc.to_scaled_state((0.6, 335.0)))
    assert st_c.info["sqp"].step_norms[-1] <= 1e-8
    assert st_c.info["sqp"].iterations > rep.iterations
    np.testing.assert_allclose(st.plan.inputs, st_c.plan.inputs, atol=1e-8)
    assert all(s is robmpc.Status.OPTIMAL for s in rep.qp_statuses)
    assert rep.iterations == len(rep.qp_iterations) == st.info["iterations"]
    for name in ("time_linearize", "time_update", "time_solve", "time_glue"):
        assert getattr(rep, name) >= 0.0
    # the step norms decrease (linear GN convergence near the solution)
    assert rep.step_norms[-1] < rep.step_norms[-2] < rep.step_norms[-3]


def test_cartpole_rti_stabilizes_plant() -> None:
    sysc = cartpole()
    ocp = robmpc.OCP(
        sysc.model,
        sysc.horizon,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
    )
    p = sysc.extra["params"]
    rti = SuccessiveLinearizationMPC(ocp, "osqp", settings=SQPSettings(mode="rti"))
    sqp = SuccessiveLinearizationMPC(ocp, "osqp", preset="high")
    dt = float(sysc.model.dt)

    def plant(x, u):
        sol = solve_ivp(
            lambda t, z: cartpole_rhs(z, u, p), (0.0, dt), x, method="LSODA", rtol=1e-10, atol=1e-12
        )
        return sol.y[:, -1]

    x0 = np.array([0.0, 0.3, 0.0, 0.0])
    args = (x0, np.zeros(4), np.zeros(1), sysc.Q, sysc.R, 160)
    J_rti, X = _closed_loop(rti, plant, *args)
    J_sqp, _ = _closed_loop(sqp, plant, *args)
    assert np.max(np.abs(X[-1])) < 1e-3
    assert np.all(np.abs(X) <= sysc.x_ub + 1e-6)
    assert abs(J_rti - J_sqp) <= 1e-3 * J_sqp


# -- bad input ---------------------------------------------------------------------------------


def test_model_with_wrong_output_shape_is_a_model_error() -> None:
    with pytest.raises(ModelError, match="shape"):
        robmpc.NonlinearModel(lambda x, u: x[..., :1], 2, 1, 0.1, continuous=True)


def test_non_model_is_rejected(cstr_problem) -> None:
    sysc, _ = cstr_problem
    lin = sysc.model.linearize(sysc.x_ref, sysc.u_ref)
    linear_ocp = robmpc.OCP(lin, N, robmpc.QuadraticCost(sysc.Q, sysc.R))
    with pytest.raises(ValidationError, match="nonlinear model"):
        SuccessiveLinearizationMPC(linear_ocp)
    with pytest.raises(OptionError):
        SQPSettings(mode="fast")
    with pytest.raises(OptionError):
        SQPSettings(backtrack=1.5)


def _nan_model() -> robmpc.NonlinearModel:
    """Double integrator, except that the model returns NaN for u > 1 (outside its domain)."""

    def f(x, u):
        bad = np.real(u[..., 0]) > 1.0
        out = np.stack([x[..., 0] + 0.1 * x[..., 1], x[..., 1] + 0.5 * u[..., 0]], axis=-1)
        return np.where(bad[..., None], np.nan, out)

    return robmpc.NonlinearModel(f, 2, 1, name="nan_model")


def test_nan_from_model_gives_failed_status_not_traceback() -> None:
    model = _nan_model()
    ocp = robmpc.OCP(
        model,
        5,
        robmpc.QuadraticCost(np.eye(2), 1e-3 * np.eye(1), P=np.eye(2)),
        state_reference=[3.0, 0.0],
        input_reference=[0.0],
    )
    # full steps jump into u > 1, where the model returns NaN: a failed status, no traceback
    full = SQPSettings(globalization="none")
    ctrl = SuccessiveLinearizationMPC(ocp, "osqp", settings=full)
    with np.errstate(invalid="ignore"):
        st = ctrl.step([0.0, 0.0])
    assert st.status is robmpc.Status.NUMERICAL_ERROR
    assert st.fallback
    assert "NaN" in st.info["error"]
    strict = SuccessiveLinearizationMPC(ocp, "osqp", settings=full, on_failure="raise")
    with pytest.raises(SolveError, match="NaN"), np.errstate(invalid="ignore"):
        strict.step([0.0, 0.0])
    # the line search treats NaN trial points as infinite merit and stays in the domain
    ls = SuccessiveLinearizationMPC(ocp, "osqp")
    with np.errstate(invalid="ignore"):
        st = ls.step([0.0, 0.0])
    # (the QP does not know the domain, so this either converges inside it or stops with a
    # clear line-search failure once every trial point leaves it)
    if st.status.is_success:
        assert np.all(st.plan.inputs <= 1.0 + 1e-9)
    else:
        assert st.status is robmpc.Status.NUMERICAL_ERROR
        assert "line search failed" in st.info["error"]


# -- soft state constraints (exact l1 penalty) ------------------------------------------------


@pytest.fixture(scope="module")
def soft_problem(cstr_problem):
    sysc, ocp = cstr_problem
    return sysc, ocp.replace(soft_state=True)


def test_soft_constraints_are_exact_when_hard_problem_feasible(cstr_problem, soft_problem) -> None:
    sysc, hard = cstr_problem
    _, soft = soft_problem
    x0 = sysc.to_scaled_state((0.6, 335.0))  # T <= 351 K is active in the optimum
    st_h = SuccessiveLinearizationMPC(hard, "clarabel", preset="high").step(x0)
    st_s = SuccessiveLinearizationMPC(soft, "clarabel", preset="high").step(x0)
    assert st_s.info["sqp"].converged
    assert abs(st_s.plan.cost - st_h.plan.cost) <= 1e-6 * st_h.plan.cost
    assert st_s.plan.max_softening < 1e-7
    assert st_s.plan.slacks["state"].shape == (N, soft.F.shape[0])


@pytest.mark.parametrize("x_phys", [(0.6, 335.0), (0.7, 348.0)])
def test_soft_rti_closed_loop_with_active_temperature_bound(soft_problem, x_phys) -> None:
    """With T <= 351 K active, the plant mismatch makes the hard QP infeasible at times; the
    softened SL-MPC keeps going, softens by less than 1e-3 and RTI tracks converged SQP."""
    sysc, ocp = soft_problem
    plant = _cstr_plant(sysc)
    x0 = sysc.to_scaled_state(x_phys)
    sqp = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high")
    rti = SuccessiveLinearizationMPC(ocp, "clarabel", settings=SQPSettings(mode="rti"))
    args = (x0, sysc.x_ref, sysc.u_ref, sysc.Q, sysc.R, 40)
    J_sqp, X_sqp = _closed_loop(sqp, plant, *args)
    J_rti, X_rti = _closed_loop(rti, plant, *args)
    assert abs(J_rti - J_sqp) <= 1e-3 * J_sqp
    for X in (X_sqp, X_rti):
        assert np.max(np.abs(X[-1] - sysc.x_ref)) < 1e-5
        assert np.max(X[:, 1]) <= 0.1 + 1e-3  # within 0.01 K of T = 351 K on the plant


# -- condensed form (states eliminated) vs sparse form ----------------------------------------


def _sqp_pair(ocp, solver="daqp", **kw):
    out = {}
    for form in ("sparse", "condensed"):
        out[form] = SuccessiveLinearizationMPC(
            ocp,
            solver,
            options=ControllerOptions(eps_abs=1e-10),
            settings=SQPSettings(step_tol=1e-9, form=form, **kw),
        )
    assert out["condensed"].form == "condensed" and out["sparse"].form == "sparse"
    return out


@pytest.mark.parametrize("x_phys", [(0.3, 335.0), (0.6, 335.0)])
def test_condensed_sqp_iterates_equal_sparse_cstr(cstr_problem, x_phys) -> None:
    """Same QP solutions, so the same SQP iterates, step sizes and cost (an independent
    elimination: the sparse QP keeps the states and the dynamics as equality rows)."""
    sysc, ocp = cstr_problem
    x0 = sysc.to_scaled_state(x_phys)
    c = _sqp_pair(ocp)
    s, d = c["sparse"].step(x0), c["condensed"].step(x0)
    rs, rd = s.info["sqp"], d.info["sqp"]
    assert rs.converged and rd.converged
    assert rs.iterations == rd.iterations
    assert rs.step_sizes == rd.step_sizes
    # the QPs after the first full step are solved to a few 1e-6 relative by every backend
    # (DAQP, Clarabel and PIQP on the sparse form spread by 3e-6 on the second step norm);
    # the converged plans below agree to 1e-8
    np.testing.assert_allclose(rd.step_norms, rs.step_norms, rtol=1e-5, atol=1e-6)
    # the penalties come from the multipliers of the eliminated dynamics rows (adjoint). With
    # one penalty per row, averaged over the iterations (Powell's rule), the largest differs by
    # up to 0.2 % between the forms on this problem although every iterate agrees: an open
    # question (multipliers of the intermediate QPs), recorded in the closing note
    assert abs(rd.penalty - rs.penalty) <= 5e-3 * max(rs.penalty, 1.0)
    np.testing.assert_allclose(d.plan.states, s.plan.states, atol=1e-8)
    np.testing.assert_allclose(d.plan.inputs, s.plan.inputs, atol=1e-8)
    assert abs(d.plan.cost - s.plan.cost) <= 1e-8 * max(s.plan.cost, 1.0)


def test_condensed_dynamics_multipliers_satisfy_sparse_kkt(cstr_problem) -> None:
    """expand() returns multipliers of the sparse QP's rows: P y + q + A^T lambda = 0 with the
    sparse matrices (a check in the sparse QP's own terms), and the states follow the
    linearized dynamics."""
    sysc, ocp = cstr_problem
    ctrl = SuccessiveLinearizationMPC(ocp, "daqp", settings=SQPSettings(form="condensed"))
    x0 = sysc.to_scaled_state((0.6, 335.0))
    X = np.tile(x0, (N + 1, 1))
    U = np.tile(sysc.u_ref, (N, 1))
    A, B, c = ocp.model.linearize_stages(X[:-1], U)
    q = ctrl.lqp.cost_vector(ocp.state_reference, ocp.input_reference)
    Ax = ctrl.cqp.condense(A, B, c, q)
    qz, lo, up = ctrl.cqp.vectors(x0)
    sol = ctrl.solver.solve(q=qz, l=lo, u=up, Ax=Ax)
    assert sol.status.is_success
    y, lam = ctrl.cqp.expand(sol.x, sol.y, x0)
    lqp = ctrl.lqp
    Asp = lqp.qp.A.copy()
    Asp.data = lqp.constraint_values(A, B)
    l, u = lqp.bounds(x0, c, A, B)
    r = Asp @ y
    eq = l == u
    assert np.max(np.abs(r[eq] - l[eq])) < 1e-9
    assert np.all(r <= u + 1e-8) and np.all(r >= l - 1e-8)
    kkt = lqp.H @ y + q + Asp.T @ lam
    assert np.max(np.abs(kkt)) < 1e-7
    assert np.max(np.abs(lam)) > 1.0  # the dynamics multipliers are not trivially zero


def test_condensed_closed_loop_equals_sparse_cstr_and_rti(cstr_problem) -> None:
    sysc, ocp = cstr_problem
    plant = _cstr_plant(sysc)
    x0 = sysc.to_scaled_state((0.2, 340.0))
    args = (x0, sysc.x_ref, sysc.u_ref, sysc.Q, sysc.R, 25)
    c = _sqp_pair(ocp)
    J_s, X_s = _closed_loop(c["sparse"], plant, *args)
    J_d, X_d = _closed_loop(c["condensed"], plant, *args)
    assert abs(J_d - J_s) <= 1e-8 * J_s
    np.testing.assert_allclose(X_d, X_s, atol=1e-8)
    r = {
        f: SuccessiveLinearizationMPC(
            ocp,
            "daqp",
            options=ControllerOptions(eps_abs=1e-10),
            settings=SQPSettings(mode="rti", form=f),
        )
        for f in ("sparse", "condensed")
    }
    J_rs, X_rs = _closed_loop(r["sparse"], plant, *args)
    J_rd, X_rd = _closed_loop(r["condensed"], plant, *args)
    assert abs(J_rd - J_rs) <= 1e-8 * J_rs
    np.testing.assert_allclose(X_rd, X_rs, atol=1e-8)


def test_condensed_cartpole_iterates_and_closed_loop_equal_sparse() -> None:
    sysc = cartpole()
    ocp = robmpc.OCP(
        sysc.model,
        sysc.horizon,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
    )
    x0 = np.array([0.0, 0.3, 0.0, 0.0])
    c = _sqp_pair(ocp)
    s, d = c["sparse"].step(x0), c["condensed"].step(x0)
    rs, rd = s.info["sqp"], d.info["sqp"]
    assert rs.converged and rd.converged
    # the same iterates until the steps reach the QP tolerance (1e-10), where the count of
    # confirming QPs may differ by one
    k = min(rs.iterations, rd.iterations)
    assert abs(rs.iterations - rd.iterations) <= 1
    np.testing.assert_allclose(rd.step_norms[:k], rs.step_norms[:k], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d.plan.inputs, s.plan.inputs, atol=1e-8)
    assert abs(d.plan.cost - s.plan.cost) <= 1e-8 * s.plan.cost
    model = sysc.model

    def plant(x, u):
        return model.step(x, u)

    args = (x0, np.zeros(4), np.zeros(1), sysc.Q, sysc.R, 40)
    J_s, X_s = _closed_loop(c["sparse"], plant, *args)
    J_d, X_d = _closed_loop(c["condensed"], plant, *args)
    assert abs(J_d - J_s) <= 1e-8 * J_s
    np.testing.assert_allclose(X_d, X_s, atol=1e-7)


def test_condensed_soft_terminal_and_margins(cstr_problem) -> None:
    """Soft rows (with an l2 term), a terminal set and margins: condensed equals sparse; soft
    rows without an l2 term make the condensed Hessian singular, a clear error."""
    sysc, ocp = cstr_problem
    from robmpc.ocp import SoftConstraints
    from robmpc.sets import Polytope

    mX = np.full((N + 1, ocp.F.shape[0]), 0.01)
    mU = np.full((N, ocp.G.shape[0]), 0.05)
    term = Polytope.box(sysc.x_ref - 0.3, sysc.x_ref + 0.3)
    p = ocp.replace(
        soft_state=SoftConstraints(weight=1e3, quadratic_weight=10.0, terminal=True),
        terminal_set=term,
        state_margins=mX,
        input_margins=mU,
    )
    x0 = sysc.to_scaled_state((0.6, 335.0))
    c = {
        f: SuccessiveLinearizationMPC(
            p,
            "daqp",
            options=ControllerOptions(eps_abs=1e-10),
            settings=SQPSettings(step_tol=1e-9, form=f),
        )
        for f in ("sparse", "condensed")
    }
    s, d = c["sparse"].step(x0), c["condensed"].step(x0)
    assert s.success and d.success
    # an interior-point solver with relative stopping criteria on the condensed program: its
    # objective is centred at the SQP iterate (uncentred it was -6.7e6 for a cost of 12.6, and
    # clarabel stopped 1.3e-2 away from these inputs)
    ipm = SuccessiveLinearizationMPC(
        p, "clarabel", preset="high", settings=SQPSettings(step_tol=1e-9, form="condensed")
    ).step(x0)
    assert ipm.success and ipm.info["sqp"].converged
    np.testing.assert_allclose(ipm.plan.inputs, s.plan.inputs, atol=1e-7)
    assert abs(ipm.plan.cost - s.plan.cost) <= 1e-9 * s.plan.cost
    np.testing.assert_allclose(d.plan.inputs, s.plan.inputs, atol=1e-6)
    assert abs(d.plan.cost - s.plan.cost) <= 1e-7 * s.plan.cost
    np.testing.assert_allclose(d.plan.slacks["state"], s.plan.slacks["state"], atol=1e-6)
    assert np.all(term.H @ d.plan.states[-1] <= term.h + 1e-6 + d.plan.slacks["terminal"].max())
    with pytest.raises(ValidationError, match="condensed"):
        SuccessiveLinearizationMPC(
            ocp.replace(soft_state=True), "daqp", settings=SQPSettings(form="condensed")
        )
    with pytest.raises(OptionError, match="form"):
        SQPSettings(form="dense")


class _EagerShiftSLMPC(SuccessiveLinearizationMPC):
    """The same controller with the shift done eagerly (a user override of the terminal step):
    no lazy terminal step and no reuse of the last line-search batch across steps."""

    def _terminal_step(self, z):
        return SuccessiveLinearizationMPC._terminal_step(self, z)


def _counting_cstr_ocp():
    """CSTR OCP; its model counts its batched evaluations (``model.evaluations``: every values
    or complex-step batch). Returns ``(sysc, ocp)``."""
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    model = sysc.model
    X, U = np.tile(sysc.x_ref, (N, 1)), np.tile(sysc.u_ref, (N, 1))
    n0 = model.evaluations
    model.step(X, U)  # one batch of values
    model.linearize_stages(X, U)  # one complex-step batch for all N stages
    assert model.evaluations == n0 + 2
    ocp = robmpc.OCP(
        model,
        N,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    return sysc, ocp


def test_rate_stop_reuses_last_batch_as_next_linearization() -> None:
    """With the rate stop, the last line-search batch (stages + terminal point) linearizes the
    next step's shifted guess: the closed loop is the same as with an eager shift and fresh
    linearizations, and it needs fewer model evaluations."""
    sysc, ocp = _counting_cstr_ocp()
    model = sysc.model
    rng = np.random.default_rng(3)
    W = rng.uniform(-2e-3, 2e-3, (25, 2))
    runs = {}
    for name, cls in (("reuse", SuccessiveLinearizationMPC), ("eager", _EagerShiftSLMPC)):
        ctrl = cls(
            ocp,
            "daqp",
            options=ControllerOptions(eps_abs=1e-9),
            settings=SQPSettings(step_tol=1e-6),
        )
        n0 = model.evaluations
        x = sysc.to_scaled_state((0.3, 335.0))
        us, reused = [], 0
        for t in range(25):
            st = ctrl.step(x)
            assert st.success and st.info["sqp"].converged
            reused += st.info["shift_linearized"]
            us.append(st.u.copy())
            x = model.step(x, st.u) + W[t]  # counted too: one per step in both runs
        runs[name] = (np.array(us), model.evaluations - n0, reused)
    (u_re, n_re, k_re), (u_ea, n_ea, k_ea) = runs["reuse"], runs["eager"]
    np.testing.assert_allclose(u_re, u_ea, rtol=0, atol=1e-10)
    # many steps stop on the rate test and hand on the batch (the others stop on a second
    # step already below step_tol, which needs no further batch)
    assert k_ea == 0 and k_re >= 10
    # each handed-on batch saves a model evaluation: the values-only check of the last step
    # is folded into the batch that the next step's first QP would otherwise evaluate
    assert n_re <= n_ea - (k_re - 1)


def test_rti_lazy_shift_equals_eager_shift() -> None:
    """RTI preparation takes the shifted plan's terminal step from its linearization batch:
    the same closed loop as the eager shift (a separate model evaluation), one evaluation less
    per step."""
    sysc, ocp = _counting_cstr_ocp()
    model = sysc.model
    plant = cstr(dt=0.1, T_bounds=(300.0, 351.0)).model  # the same map, its own counter
    W = np.random.default_rng(4).uniform(-2e-3, 2e-3, (20, 2))
    runs, counts = [], []
    for cls in (SuccessiveLinearizationMPC, _EagerShiftSLMPC):
        ctrl = cls(ocp, "daqp", settings=SQPSettings(mode="rti"))
        x = sysc.to_scaled_state((0.3, 335.0))
        us = []
        n0 = model.evaluations
        for t in range(20):
            st = ctrl.step(x)
            assert st.success
            us.append(st.u.copy())
            x = plant.step(x, st.u) + W[t]  # the plant, not counted
        runs.append(np.array(us))
        counts.append(model.evaluations - n0)
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-12)
    assert counts[0] <= counts[1] - 19  # every preparation after the first saves one


def test_sqp_stops_at_the_qp_solvers_noise_floor(soft_problem) -> None:
    """Where an interior-point QP answer leaves steps of about 1e-7 that the line search
    cannot use (soft CSTR, step 4 of the closed loop from (0.6, 335)), the SQP stops as
    converged at the noise floor, with the input of an active-set solver's converged SQP."""
    sysc, ocp = soft_problem
    plant = _cstr_plant(sysc)
    ipm = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high")
    exact = SuccessiveLinearizationMPC(ocp, "daqp")
    x = sysc.to_scaled_state((0.6, 335.0))
    messages = []
    for _ in range(6):
        st, ref = ipm.step(x), exact.step(x)
        assert st.success and ref.success
        assert np.max(np.abs(st.u - ref.u)) <= 1e-6
        messages.append(st.info["sqp"].message)
        x = plant(x, st.u)
    assert any("solver's accuracy" in m for m in messages), messages
