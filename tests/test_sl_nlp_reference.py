"""Converged SQP of SuccessiveLinearizationMPC vs an independent NLP solve of the same problem.

The reference is written here from scratch: the CSTR vector field from the Seborg/Henson
parameters (docs/theory.md §4.5), its own RK4 (dt = 0.1 min, one step per sample), the scaled
coordinates ((C_A - 0.5)/0.1, (T - 350)/10, (T_c - 300)/10), a single-shooting NLP in the 20
inputs with the constraints T <= 351 K (stages 1..N) as scipy inequality functions and
290 <= T_c <= 330 K as bounds, solved by scipy's SLSQP to ftol 1e-13 with exact (complex-step)
gradients. Only the terminal weight P (a number) and the target are shared with robmpc.
"""

from __future__ import annotations

import numpy as np
import pytest
from _nlp_reference import solve_reference
from scipy.optimize import minimize

import robmpc
from robmpc.controllers.nonlinear import SQPSettings, SuccessiveLinearizationMPC
from robmpc.exceptions import ModelError, OptionError
from robmpc.systems.cstr import cstr, cstr_equilibrium

N = 20
DT = 0.1
Q = np.eye(2)
R = np.array([[0.1]])


def _rhs_physical(CA, T, Tc):  # complex-safe scalar/array code
    q, V, k0, ER, Tf, dH, rho, cp, UA, CAf = (
        100.0,
        100.0,
        7.2e10,
        8750.0,
        350.0,
        -5.0e4,
        1000.0,
        0.239,
        5.0e4,
        1.0,
    )
    r = k0 * np.exp(-ER / T) * CA
    dCA = q / V * (CAf - CA) - r
    dT = q / V * (Tf - T) + (-dH) / (rho * cp) * r + UA / (rho * cp * V) * (Tc - T)
    return dCA, dT


def _f_scaled(x, u):
    CA = 0.5 + 0.1 * x[0]
    T = 350.0 + 10.0 * x[1]
    Tc = 300.0 + 10.0 * u
    dCA, dT = _rhs_physical(CA, T, Tc)
    return np.array([dCA / 0.1, dT / 10.0])


def _rk4(x, u):
    k1 = _f_scaled(x, u)
    k2 = _f_scaled(x + 0.5 * DT * k1, u)
    k3 = _f_scaled(x + 0.5 * DT * k2, u)
    k4 = _f_scaled(x + DT * k3, u)
    return x + DT / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rollout(x0, U):
    xs = [np.asarray(x0, dtype=U.dtype)]
    for k in range(N):
        xs.append(_rk4(xs[-1], U[k]))
    return np.array(xs)


def _reference_nlp(x0, xr, ur, P, U0):
    """Independent multiple-shooting NLP in z = (x_1..x_N, u_0..u_{N-1}); returns (cost, U).

    Multiple shooting (dynamics as equality constraints) keeps SLSQP's iterates away from
    the blow-up of single shooting on this open-loop unstable plant. Gradients and constraint
    Jacobians are exact (complex step, h = 1e-30), evaluated for all directions in one batch.
    """
    nz = 3 * N
    h = 1e-30

    def split(z):  # z (nz,) or (nz, B)
        X = z[: 2 * N].reshape((N, 2, *z.shape[1:]))
        U = z[2 * N :]
        X0 = np.broadcast_to(np.reshape(x0, (2,) + (1,) * (z.ndim - 1)), (2, *z.shape[1:]))
        return np.concatenate([X0[None], X], axis=0), U

    def cost(z):
        X, U = split(z)
        e = X - np.reshape(xr, (1, 2) + (1,) * (z.ndim - 1))
        v = U - ur
        stage = np.sum(e[:N] ** 2, axis=(0, 1))  # Q = I
        term = np.einsum("i...,ij,j...->...", e[N], P, e[N])
        return stage + float(R[0, 0]) * np.sum(v * v, axis=0) + term

    def defects(z):  # x_{k+1} - RK4(x_k, u_k), k = 0..N-1
        X, U = split(z)
        out = [X[k + 1] - _rk4(X[k], U[k]) for k in range(N)]
        return np.concatenate(out, axis=0)

    def temp_margin(z):  # 0.1 - x2_k >= 0, k = 1..N (T <= 351 K)
        X, _ = split(z)
        return 0.1 - X[1:, 1]

    def cs_jac(fun, z):
        Z = np.repeat(z[:, None].astype(complex), nz, axis=1)
        Z[np.arange(nz), np.arange(nz)] += 1j * h
        return np.imag(fun(Z)) / h  # (m, nz) or (nz,)

    z0 = np.concatenate([np.tile(x0, N), U0])
    res = minimize(
        lambda z: float(np.real(cost(z))),
        z0,
        jac=lambda z: cs_jac(cost, z),
        method="SLSQP",
        bounds=[(None, None)] * (2 * N) + [(-1.0, 3.0)] * N,
        constraints=[
            {"type": "eq", "fun": lambda z: defects(z), "jac": lambda z: cs_jac(defects, z)},
            {
                "type": "ineq",
                "fun": lambda z: temp_margin(z),
                "jac": lambda z: cs_jac(temp_margin, z),
            },
        ],
        options={"ftol": 1e-13, "maxiter": 1000},
    )
    assert res.success, res.message
    assert np.max(np.abs(defects(res.x))) < 1e-10
    assert np.min(temp_margin(res.x)) > -1e-10
    return float(res.fun), res.x[2 * N :]


@pytest.fixture(scope="module")
def problem():
    sysc = cstr(dt=DT, T_bounds=(300.0, 351.0))
    cost = robmpc.QuadraticCost(sysc.Q, sysc.R)
    ocp = robmpc.OCP(
        sysc.model,
        N,
        cost,
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    return sysc, ocp


STARTS = [(0.3, 335.0), (0.6, 335.0), (0.7, 348.0), (0.4, 350.5)]


@pytest.mark.parametrize("solver", ["clarabel", "osqp"])
@pytest.mark.parametrize("x_phys", STARTS)
def test_converged_sqp_equals_independent_nlp(problem, solver, x_phys) -> None:
    sysc, ocp = problem
    x0 = sysc.to_scaled_state(x_phys)
    P = np.asarray(ocp.cost.P)
    xr, ur = sysc.x_ref, float(sysc.u_ref[0])
    ref_cost, U_ref = _reference_nlp(x0, xr, ur, P, np.full(N, ur))
    ctrl = SuccessiveLinearizationMPC(ocp, solver, preset="high")
    step = ctrl.step(x0)
    rep = step.info["sqp"]
    assert step.status is robmpc.Status.OPTIMAL and rep.converged, rep.message
    assert abs(step.plan.cost - ref_cost) <= 1e-6 * abs(ref_cost)
    # the plan is a trajectory of the independent model too
    X_check = _rollout(x0, step.plan.inputs[:, 0])
    np.testing.assert_allclose(step.plan.states, X_check, atol=1e-7)
    np.testing.assert_allclose(step.plan.inputs[:, 0], U_ref, atol=1e-4)
    assert rep.violation <= 1e-8
    assert len(rep.step_norms) == rep.iterations == len(rep.qp_statuses)


@pytest.mark.parametrize("x_phys", [(0.6, 335.0), (0.3, 335.0)])
def test_converged_sqp_from_poor_initial_guess(problem, x_phys) -> None:
    """Globalization: a far-off, dynamically inconsistent guess still converges to the optimum."""
    sysc, ocp = problem
    x0 = sysc.to_scaled_state(x_phys)
    P = np.asarray(ocp.cost.P)
    ref_cost, _ = _reference_nlp(x0, sysc.x_ref, float(sysc.u_ref[0]), P, np.zeros(N))
    rng = np.random.default_rng(3)
    # far from the solution and far from dynamically consistent (C_A ~ 0.65, T ~ 322 K)
    X_bad = np.tile([1.5, -2.8], (N + 1, 1)) + rng.normal(0, 0.5, (N + 1, 2))
    U_bad = rng.uniform(-1.0, 3.0, (N, 1))
    ctrl = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high", initial_guess=(X_bad, U_bad))
    step = ctrl.step(x0)
    rep = step.info["sqp"]
    assert rep.converged, rep.message
    assert abs(step.plan.cost - ref_cost) <= 1e-6 * abs(ref_cost)
    assert rep.step_norms[0] > 1.0  # the first step was large: the guess was poor


@pytest.mark.parametrize("x_phys", STARTS)
def test_rate_based_stop_keeps_the_optimum(problem, x_phys) -> None:
    sysc, ocp = problem
    x0 = sysc.to_scaled_state(x_phys)
    P = np.asarray(ocp.cost.P)
    ref_cost, _ = _reference_nlp(x0, sysc.x_ref, float(sysc.u_ref[0]), P, np.full(N, 0.0))
    plain = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high").step(x0)
    ctrl = SuccessiveLinearizationMPC(
        ocp, "clarabel", preset="high", settings=SQPSettings(contraction_stop=True)
    )
    step = ctrl.step(x0)
    rep = step.info["sqp"]
    assert rep.converged
    assert rep.iterations <= plain.info["sqp"].iterations
    assert abs(step.plan.cost - ref_cost) <= 1e-6 * abs(ref_cost)


def test_without_globalization_reports_iterations(problem) -> None:
    sysc, ocp = problem
    x0 = sysc.to_scaled_state((0.3, 335.0))
    ctrl = SuccessiveLinearizationMPC(
        ocp, "clarabel", preset="high", settings=SQPSettings(globalization="none")
    )
    step = ctrl.step(x0)
    rep = step.info["sqp"]
    assert rep.converged
    assert all(t == 1.0 for t in rep.step_sizes)
    assert all(np.isnan(m) for m in rep.merit)


def test_line_search_converges_where_full_steps_cycle() -> None:
    """Cart-pole from a random, inconsistent guess: full GN-SQP steps do not converge in 100
    iterations, the l1-merit line search does (to a point that satisfies the dynamics)."""
    from robmpc.systems.cartpole import cartpole

    sysc = cartpole(phi_max=np.pi, omega_max=20.0, v_max=10.0, p_max=5.0)
    H = 30
    ocp = robmpc.OCP(
        sysc.model,
        H,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        soft_state=True,  # elastic QPs: feasible at any linearization point
    )
    rng = np.random.default_rng(0)
    for _ in range(3):  # the third draw of this stream is a guess where full steps cycle
        x0 = np.array([0.0, rng.uniform(0.5, 1.2), 0.0, 0.0])
        X = np.tile(x0, (H + 1, 1)) + rng.normal(0, 0.5, (H + 1, 4))
        U = rng.uniform(-10, 10, (H, 1))
    results = {}
    for glob in ("line_search", "none"):
        ctrl = SuccessiveLinearizationMPC(
            ocp,
            "clarabel",
            preset="high",
            initial_guess=(X, U),
            settings=SQPSettings(globalization=glob, max_iterations=100),
        )
        results[glob] = ctrl.step(x0)
    ls, full = results["line_search"], results["none"]
    assert ls.status is robmpc.Status.OPTIMAL and ls.info["sqp"].converged
    assert ls.info["sqp"].violation <= 1e-8
    assert min(ls.info["sqp"].step_sizes) < 1.0  # the line search did cut steps
    np.testing.assert_allclose(
        ls.plan.states[1:], sysc.model.step(ls.plan.states[:-1], ls.plan.inputs), atol=1e-7
    )
    assert full.status is robmpc.Status.MAX_ITER and full.info["sqp"].iterations == 100


# -- cold starts, infeasible linearizations, units (the generic SLSQP transcription) -------------


def _physical_cstr_ocp(horizon=N, T_bounds=(300.0, 400.0)):
    """The CSTR OCP in physical units (C_A mol/L, T K, T_c K): robmpc's physical RK4 model,
    the scaled problem's weights transformed to physical units, the physical boxes."""
    sysc = cstr(dt=DT, T_bounds=T_bounds)
    eq = cstr_equilibrium(350.0)
    xs, us = sysc.x_scale, sysc.u_scale
    ocp = robmpc.OCP(
        sysc.physical_model,
        horizon,
        robmpc.QuadraticCost(np.diag(1.0 / xs**2), np.array([[0.1 / us[0] ** 2]])),
        state_set=robmpc.Polytope.box([0.0, T_bounds[0]], [1.0, T_bounds[1]]),
        input_set=robmpc.Polytope.box([290.0], [330.0]),
        state_reference=eq[:2],
        input_reference=eq[2:],
    )
    scaled = robmpc.OCP(
        sysc.model,
        horizon,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    return sysc, ocp, scaled


@pytest.mark.parametrize("solver", ["clarabel", "daqp"])
def test_physical_cstr_cold_start_converges_to_the_nlp_optimum(solver) -> None:
    """Issue 12, 8(b): from the low steady state (0.877 mol/L, 324.5 K), default guess and
    settings, the SQP converges within the default iteration limit (before: 100 iterations at
    step 1/128-1/256 and MAX_ITER) to SLSQP's optimum of the same discretized OCP."""
    _, ocp, _ = _physical_cstr_ocp()
    x0 = np.array([0.877, 324.5])
    # SLSQP is not invariant to units: it works in the book's deviations (C_A - 0.5)/0.1 etc.
    ref = solve_reference(ocp, x0, units=([0.1, 10.0], [10.0], [0.5, 350.0], [300.0]))
    assert ref.success and ref.max_defect < 1e-9 and ref.max_violation < 1e-9, ref.message
    step = SuccessiveLinearizationMPC(ocp, solver, preset="high").step(x0)
    rep = step.info["sqp"]
    assert step.status is robmpc.Status.OPTIMAL and rep.converged, rep.message
    assert rep.iterations <= 20
    assert abs(step.plan.cost - ref.cost) <= 1e-6 * ref.cost
    np.testing.assert_allclose(step.plan.inputs, ref.U, atol=1e-3)  # K


def _loop(ctrl, model, x0, steps, to_phys_u):
    x = np.array(x0, dtype=float)
    its, us = [], []
    for _ in range(steps):
        st = ctrl.step(x)
        assert st.status is robmpc.Status.OPTIMAL, st.info.get("error")
        its.append(st.info["sqp"].iterations)
        us.append(float(to_phys_u(st.u)[0]))
        x = model.step(x, st.u)
    return np.array(its), np.array(us)


@pytest.mark.parametrize("solver", ["daqp", "clarabel"])
@pytest.mark.parametrize("x_phys", [(0.7, 335.0), (0.877, 324.5)])
def test_iteration_counts_do_not_depend_on_units(solver, x_phys) -> None:
    """Issue 12, 8(c): the CSTR in K and mol/L and the shifted and scaled copy of robmpc.systems
    give the same SQP iteration counts (within 1) and the same closed loop (before: 13-15 vs
    1-3 iterations per step during the transient from (0.7, 335))."""
    sysc, phys, scaled = _physical_cstr_ocp()
    kw = {"preset": "high"}
    cp = SuccessiveLinearizationMPC(phys, solver, **kw)
    cs = SuccessiveLinearizationMPC(scaled, solver, **kw)
    it_p, u_p = _loop(cp, sysc.physical_model, x_phys, 15, lambda u: u)
    it_s, u_s = _loop(cs, sysc.model, sysc.to_scaled_state(x_phys), 15, sysc.to_physical_input)
    # the scaled QPs of the two unit systems are the same up to rounding (Clarabel's solutions
    # differ by its tolerance, ~1e-8 in the scaled variables, the size of step_tol)
    assert np.max(np.abs(it_p - it_s)) <= 1, (it_p, it_s)
    np.testing.assert_allclose(u_p, u_s, atol=1e-5)  # K
    assert it_p.sum() <= 40


def _inverted_pendulum_ocp():
    """theta'' = g sin(theta) - 0.1 omega + u (theta = 0 upright), dt = 0.05, N = 30,
    |theta| <= 0.65, |omega| <= 10, |u| <= 6.5. From (0.3, 1.2) the full brake u = -6.5 keeps
    theta below 0.63 on the nonlinear model, while the model linearized at the constant
    default guess predicts 0.67: the first QP is infeasible, the NLP is not."""

    def f(x, u):
        return np.stack([x[..., 1], 9.81 * np.sin(x[..., 0]) + u[..., 0] - 0.1 * x[..., 1]], -1)

    model = robmpc.NonlinearModel(f, 2, 1, 0.05, continuous=True, name="inverted_pendulum")
    return robmpc.OCP(
        model,
        30,
        robmpc.QuadraticCost(np.diag([10.0, 1.0]), np.array([[0.1]])),
        state_set=robmpc.Polytope.box([-0.65, -10.0], [0.65, 10.0]),
        input_set=robmpc.Polytope.box([-6.5], [6.5]),
    )


@pytest.mark.parametrize("solver", ["clarabel", "daqp"])
def test_infeasible_first_qp_uses_elastic_mode_and_reaches_the_optimum(solver) -> None:
    """Issue 12, 8(a): the QP at the default guess is infeasible; the l1-elastic QP gives the
    step, the report says so, and the SQP converges to SLSQP's optimum (before: INFEASIBLE at
    the first QP)."""
    ocp = _inverted_pendulum_ocp()
    x0 = np.array([0.3, 1.2])
    ref = solve_reference(ocp, x0)
    assert ref.success and ref.max_defect < 1e-9 and ref.max_violation < 1e-9, ref.message
    step = SuccessiveLinearizationMPC(ocp, solver, preset="high").step(x0)
    rep = step.info["sqp"]
    assert rep.qp_statuses[0] is robmpc.Status.INFEASIBLE  # the plain first QP
    assert rep.elastic_iterations >= 1 and "elastic mode" in rep.message
    assert step.status is robmpc.Status.OPTIMAL and rep.converged, rep.message
    assert abs(step.plan.cost - ref.cost) <= 1e-6 * ref.cost
    assert rep.violation <= 1e-8
    assert np.all(np.abs(step.plan.states[1:, 0]) <= 0.65 + 1e-7)


def test_overflowing_initial_guess_is_a_model_error_naming_it() -> None:
    """Issue 12, item 13: a guess on which the model overflows (T = -20 K gives
    exp(E/R / 20) ~ 1e190) is refused at construction (before: NaN/huge QP data and the
    solver's own 'data validation' or 'not set up' error at the first step)."""
    _, ocp, _ = _physical_cstr_ocp(horizon=10)
    X = np.tile([0.5, -20.0], (11, 1))
    U = np.full((10, 1), 300.0)
    for solver in ("daqp", "osqp"):
        with pytest.raises(ModelError, match="initial_guess"):
            SuccessiveLinearizationMPC(ocp, solver, initial_guess=(X, U))


def test_scaling_setting_is_checked_and_used() -> None:
    _, phys, _ = _physical_cstr_ocp(horizon=5)
    with pytest.raises(OptionError, match="scaling"):
        SQPSettings(scaling="units")
    with pytest.raises(OptionError, match="x_scale"):
        SuccessiveLinearizationMPC(phys, "daqp", settings=SQPSettings(scaling=([1.0, -1.0], [1])))
    auto = SuccessiveLinearizationMPC(phys, "daqp").scaling
    # half-widths and centres of the boxes C_A in [0, 1], T in [300, 400], T_c in [290, 330]
    np.testing.assert_allclose(auto.x_scale, [0.5, 50.0])
    np.testing.assert_allclose(auto.x_offset, [0.5, 350.0])
    np.testing.assert_allclose(auto.u_scale, [20.0])
    np.testing.assert_allclose(auto.u_offset, [310.0])
    user = SQPSettings(scaling=([0.1, 10.0], [10.0], [0.5, 350.0], [300.0]))
    ctrl = SuccessiveLinearizationMPC(phys, "daqp", settings=user)
    assert ctrl.scaling.source == "user"
    none = SuccessiveLinearizationMPC(phys, "daqp", settings=SQPSettings(scaling="none"))
    assert none.scaling.source == "none" and not none.lqp.scaled
    # the same optimum whatever the scaling (it changes the iterates' units, not the NLP)
    x0 = np.array([0.7, 335.0])
    costs = [c.step(x0).plan.cost for c in (ctrl, none, SuccessiveLinearizationMPC(phys, "daqp"))]
    assert max(costs) - min(costs) <= 1e-7 * costs[0]
