"""Linear controllers: tightening against independent LPs, terminal sets, fallback, errors.

Oracles: support functions computed here by scipy HiGHS LPs over the H-representation of W
(Chisci margins) and of Z (rigid-tube margins); invariance checked by LPs; the fallback input
recomputed by hand from the previous plan.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

import robmpc
from robmpc import MPC, OCP, ConstraintTighteningMPC, QuadraticCost, TubeMPC
from robmpc.exceptions import (
    BackendError,
    BackendNotFound,
    DimensionError,
    InfeasibleError,
    OptionError,
    SetError,
    TighteningError,
    ValidationError,
)
from robmpc.sets import Polytope
from robmpc.status import Status
from robmpc.systems import double_integrator, oscillating_masses

SYS = double_integrator()


def lp_support(H: np.ndarray, h: np.ndarray, d: np.ndarray) -> float:
    """max d'x s.t. H x <= h (HiGHS)."""
    res = linprog(-d, A_ub=H, b_ub=h, bounds=[(None, None)] * H.shape[1], method="highs")
    assert res.status == 0
    return float(-res.fun)


def di_ocp(N: int | None = None, **kw: object) -> OCP:
    return OCP(
        SYS.model,
        SYS.horizon if N is None else N,
        QuadraticCost(SYS.Q, SYS.R),
        SYS.state_set(),
        SYS.input_set(),
        **kw,  # type: ignore[arg-type]
    )


@pytest.fixture(scope="module")
def chisci() -> ConstraintTighteningMPC:
    return ConstraintTighteningMPC(di_ocp(), SYS.disturbance_set(), solver="daqp")


@pytest.fixture(scope="module")
def tube() -> TubeMPC:
    return TubeMPC(di_ocp(), SYS.disturbance_set(), solver="daqp")


def test_chisci_margins_equal_lp_support_sums(chisci: ConstraintTighteningMPC) -> None:
    K = chisci.K
    A_K = SYS.model.A - SYS.model.B @ K
    Hw, hw = SYS.disturbance_constraints
    F, _f = SYS.state_constraints
    G, _g = SYS.input_constraints
    N = SYS.horizon
    mu = np.zeros((N + 1, F.shape[0]))
    nu = np.zeros((N, G.shape[0]))
    for k in range(1, N + 1):
        for j in range(F.shape[0]):
            mu[k, j] = sum(
                lp_support(Hw, hw, np.linalg.matrix_power(A_K, i).T @ F[j]) for i in range(k)
            )
    for k in range(1, N):
        for j in range(G.shape[0]):
            nu[k, j] = sum(
                lp_support(Hw, hw, -(K @ np.linalg.matrix_power(A_K, i)).T @ G[j]) for i in range(k)
            )
    # rows of the OCP are the system's rows in the same order
    np.testing.assert_allclose(chisci.ocp.F, F)
    np.testing.assert_allclose(chisci.state_margins, mu, atol=1e-9)
    np.testing.assert_allclose(chisci.input_margins, nu, atol=1e-9)
    assert chisci.state_margins[0].max() == 0.0  # F_0 = {0}


def test_chisci_terminal_set_robust_invariant(chisci: ConstraintTighteningMPC) -> None:
    """A_K Xf + A_K^N W in Xf, and Xf inside the stage-N tightened constraints."""
    K, N = chisci.K, SYS.horizon
    A_K = SYS.model.A - SYS.model.B @ K
    Xf = chisci.terminal_set
    Hw, hw = SYS.disturbance_constraints
    AKN = np.linalg.matrix_power(A_K, N)
    for Hj, hj in zip(Xf.H, Xf.h):
        lhs = lp_support(Xf.H, Xf.h, A_K.T @ Hj) + lp_support(Hw, hw, AKN.T @ Hj)
        assert lhs <= hj + 1e-7
    F, f = SYS.state_constraints
    for j in range(F.shape[0]):
        assert lp_support(Xf.H, Xf.h, F[j]) <= f[j] - chisci.state_margins[N, j] + 1e-7
    assert Xf.contains(np.zeros(2))


def test_tube_margins_equal_lp_over_Z(tube: TubeMPC) -> None:
    Hz, hz = tube.Z_polytope.H, tube.Z_polytope.h
    F, f = SYS.state_constraints
    G, _g = SYS.input_constraints
    for j in range(F.shape[0]):
        assert tube.state_margins[0, j] == pytest.approx(lp_support(Hz, hz, F[j]), abs=1e-7)
    for j in range(G.shape[0]):
        assert tube.input_margins[0, j] == pytest.approx(
            lp_support(Hz, hz, -(tube.K.T @ G[j])), abs=1e-7
        )
    # tightened sets, as attributes, are nonempty and are the Pontryagin differences
    for S in (tube.tightened_state_set, tube.tightened_input_set, tube.terminal_set):
        assert not S.is_empty()
    np.testing.assert_allclose(tube.tightened_state_set.h, f - tube.state_margins[0])
    assert robmpc.tubes.check_nonempty(F, f, tube.state_margins).min() > 0


def test_tube_Z_is_rpi_and_terminal_invariant(tube: TubeMPC) -> None:
    """docs/theory.md §E3: A_K Z + W in Z; Xf invariant for A_K inside the tightened sets."""
    A_K = SYS.model.A - SYS.model.B @ tube.K
    Hz, hz = tube.Z_polytope.H, tube.Z_polytope.h
    Hw, hw = SYS.disturbance_constraints
    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    for d in np.column_stack([np.cos(ang), np.sin(ang)]):
        lhs = lp_support(Hz, hz, A_K.T @ d) + lp_support(Hw, hw, d)
        assert lhs <= float(tube.Z.support(d)) + 1e-7
    Xf = tube.terminal_set
    V = Xf.vertices()
    assert np.all(Xf.contains(V @ A_K.T, tol=1e-7))
    assert np.all(tube.tightened_state_set.contains(V, tol=1e-7))
    assert np.all(tube.tightened_input_set.contains(-(V @ tube.K.T), tol=1e-7))


def test_tube_law_and_plan(tube: TubeMPC) -> None:
    ctrl = tube.with_solver("daqp")
    x = SYS.x0
    step = ctrl.step(x)
    assert step.status is Status.OPTIMAL and not step.fallback and step.success
    z0, v0 = step.plan.states[0], step.plan.inputs[0]
    np.testing.assert_allclose(step.u, v0 - tube.K @ (x - z0), atol=1e-12)
    assert tube.Z_polytope.contains(x - z0, tol=1e-8)
    assert step.plan.states.shape == (SYS.horizon + 1, 2)
    assert step.plan.inputs.shape == (SYS.horizon, 1)
    assert step.wall_time > 0 and step.plan.solution is not None
    assert step.plan.cost == pytest.approx(
        tube.ocp.cost.trajectory_cost(step.plan.states, step.plan.inputs), rel=1e-9
    )


def test_mpc_and_chisci_first_input_match_cvxpy(chisci: ConstraintTighteningMPC) -> None:
    for ctrl in (MPC(di_ocp(), solver="daqp"), chisci.with_solver("osqp")):
        u = ctrl.step(SYS.x0).u
        _X, U = ctrl.to_cvxpy().solve(SYS.x0, solver="CLARABEL")
        np.testing.assert_allclose(u, U[0], atol=1e-5)


# --- fallback --------------------------------------------------------------------------


def small_terminal_mpc(**kw: object) -> MPC:
    ocp = di_ocp(3, terminal_set=Polytope.box([-0.5, -0.5], [0.5, 0.5]))
    return MPC(ocp, solver="daqp", **kw)  # type: ignore[arg-type]


def test_fallback_without_plan_projects_terminal_law() -> None:
    ctrl = small_terminal_mpc()
    x = np.array([-8.0, 1.0])
    s = ctrl.step(x)
    assert s.status.is_infeasible and s.fallback and s.info["fallback"] == "terminal_law"
    assert s.plan is None and not s.success
    np.testing.assert_allclose(s.u, np.clip(-ctrl.K @ x, -1, 1))
    assert ctrl.n_fallbacks == 1


def test_fallback_shifted_plan_with_tube_feedback() -> None:
    ctrl = small_terminal_mpc()
    xa = np.array([-1.0, 0.5])
    sa = ctrl.step(xa)
    assert sa.status.is_success
    xb = np.array([-8.0, 1.0])  # infeasible
    sb = ctrl.step(xb)
    assert sb.fallback and sb.info["fallback"] == "shifted_plan"
    z1, v1 = sa.plan.states[1], sa.plan.inputs[1]
    # the tube law of the shifted plan, projected onto U = [-1, 1] (it asks for 3.96)
    np.testing.assert_allclose(sb.u, np.clip(v1 - ctrl.K @ (xb - z1), -1, 1), atol=1e-12)
    assert sb.projected
    assert sb.plan.shifted == 1
    np.testing.assert_allclose(sb.plan.states[:-1], sa.plan.states[1:])
    # terminal extension z_{N+1} = A_K z_N, v_N = -K z_N
    zN = sa.plan.states[-1]
    np.testing.assert_allclose(sb.plan.inputs[-1], -ctrl.K @ zN, atol=1e-12)
    np.testing.assert_allclose(sb.plan.states[-1], SYS.model.A @ zN - SYS.model.B @ ctrl.K @ zN)
    sc = ctrl.step(xb)
    assert sc.plan.shifted == 2 and ctrl.n_failures_in_a_row == 2
    ctrl.reset()
    assert ctrl.last_plan is None and ctrl.n_fallbacks == 0


def test_on_failure_raise() -> None:
    ctrl = small_terminal_mpc(on_failure="raise")
    with pytest.raises(InfeasibleError, match="infeasible"):
        ctrl.step(np.array([-8.0, 1.0]))


def test_solver_exception_becomes_fallback(monkeypatch: pytest.MonkeyPatch) -> None:
    ctrl = small_terminal_mpc()
    ctrl.step(np.array([-1.0, 0.5]))

    def boom(*a: object, **k: object) -> None:
        raise BackendError("daqp: solve failed: boom")

    monkeypatch.setattr(ctrl.solver, "solve", boom)
    s = ctrl.step(np.array([-0.5, 0.2]))
    assert s.fallback and s.status is Status.NUMERICAL_ERROR and "boom" in s.info["error"]


# --- errors at construction --------------------------------------------------------------


def test_disturbance_too_large_raises_tightening_error() -> None:
    W = Polytope.box([-1.0, -1.0], [1.0, 1.0])
    with pytest.raises(TighteningError, match="margin"):
        TubeMPC(di_ocp(), W)
    with pytest.raises(TighteningError, match="margin"):
        ConstraintTighteningMPC(di_ocp(), W)


def test_bad_arguments() -> None:
    W = SYS.disturbance_set()
    with pytest.raises(DimensionError, match="disturbance_set"):
        TubeMPC(di_ocp(), Polytope.box([-0.1] * 3, [0.1] * 3))
    with pytest.raises(DimensionError, match="disturbance_set"):
        ConstraintTighteningMPC(di_ocp(), Polytope.box([-0.1] * 3, [0.1] * 3))
    with pytest.raises(ValidationError, match="stabilize"):
        TubeMPC(di_ocp(), W, K=np.zeros((1, 2)))
    with pytest.raises(DimensionError):
        MPC(di_ocp(), K=np.zeros((2, 2)))
    with pytest.raises(ValidationError, match="ocp"):
        MPC("ocp")  # type: ignore[arg-type]
    with pytest.raises(OptionError, match="form"):
        MPC(di_ocp(), form="dense")
    with pytest.raises(OptionError, match="on_failure"):
        MPC(di_ocp(), on_failure="ignore")
    with pytest.raises(BackendNotFound):
        MPC(di_ocp(), solver="no-such-solver")
    with pytest.raises(SetError):
        TubeMPC(di_ocp(), "W")
    with pytest.raises(DimensionError):
        MPC(di_ocp(), solver="daqp").step([1.0, 2.0, 3.0])


def test_tube_needs_h_representation_in_high_dimension() -> None:
    s = oscillating_masses()
    ocp = OCP(s.model, 5, QuadraticCost(s.Q, s.R), s.state_set(), s.input_set())
    with pytest.raises(SetError, match="lifted"):
        TubeMPC(ocp, s.disturbance_set(), initial_constraint="hrep")
    with pytest.raises(OptionError, match="initial_constraint"):
        TubeMPC(ocp, s.disturbance_set(), initial_constraint="vertices")


def test_lifted_initial_constraint_equals_hrep(tube: TubeMPC) -> None:
    """x - z0 in Z via (1-alpha)^-1 sum A_K^i w_i, w_i in W gives the same QP optimum."""
    lifted = TubeMPC(
        di_ocp(), SYS.disturbance_set(), solver="clarabel", initial_constraint="lifted"
    )
    assert isinstance(lifted.initial_set, robmpc.ocp.LiftedSet) and lifted.Z_polytope is None
    d = np.random.default_rng(0).normal(size=(20, 2))
    np.testing.assert_allclose(lifted.initial_set.support(d), tube.Z.support(d), rtol=1e-9)
    for form in ("sparse", "condensed"):
        a = tube.with_solver("clarabel", form).step(SYS.x0)
        b = lifted.with_solver("clarabel", form).step(SYS.x0)
        np.testing.assert_allclose(b.u, a.u, atol=1e-5)
        np.testing.assert_allclose(b.plan.states[0], a.plan.states[0], atol=1e-5)
    X, U = lifted.to_cvxpy().solve(SYS.x0, solver="CLARABEL")
    np.testing.assert_allclose(U[0] - lifted.K @ (SYS.x0 - X[0]), a.u, atol=1e-5)


def test_tube_oscillating_masses_lifted_closed_loop() -> None:
    """nx = 8 rigid tube MPC (lifted x - z0 in Z): no violations, x - z0 in Z throughout."""
    s = oscillating_masses()
    ocp = OCP(s.model, 15, QuadraticCost(s.Q, s.R), s.state_set(), s.input_set())
    ctrl = TubeMPC(ocp, s.disturbance_set(), solver="piqp", eps=1e-3)
    assert isinstance(ctrl.initial_set, robmpc.ocp.LiftedSet)
    rng = np.random.default_rng(8)
    for _ in range(2):
        tr = robmpc.simulate(
            s.model, ctrl, 0.25 * s.x0, 20, robmpc.VertexDisturbance(s.disturbance_set()), rng
        )
        assert tr.all_feasible and tr.n_fallbacks == 0
        assert tr.violations(s.state_set(), s.input_set(), tol=1e-6).count == 0
        e = tr.states[:-1] - tr.nominal_states
        assert np.all(ctrl.Z.contains(e, tol=1e-6))


def test_chisci_oscillating_masses_closed_loop() -> None:
    """nx = 8: no violations, recursively feasible under vertex disturbances."""
    s = oscillating_masses()
    ocp = OCP(s.model, 20, QuadraticCost(s.Q, s.R), s.state_set(), s.input_set())
    ctrl = ConstraintTighteningMPC(ocp, s.disturbance_set(), solver="daqp")
    rng = np.random.default_rng(3)
    for _ in range(3):
        tr = robmpc.simulate(
            s.model, ctrl, 0.5 * s.x0, 25, robmpc.VertexDisturbance(s.disturbance_set()), rng
        )
        assert tr.all_feasible and tr.n_fallbacks == 0
        v = tr.violations(s.state_set(), s.input_set(), tol=1e-7)
        assert v.count == 0
    # condensed gives the same first input
    u_s = ctrl.step(0.5 * s.x0).u
    u_c = ctrl.with_solver("daqp", "condensed").step(0.5 * s.x0).u
    np.testing.assert_allclose(u_s, u_c, atol=1e-6)


@pytest.mark.parametrize("horizon", [5, 6, 7])
def test_chisci_terminal_set_builds_for_every_horizon(horizon: int) -> None:
    """Regression: for N = 5..7 the terminal set's disturbance A_K^N W is a thin sliver and the
    support LPs on its H-representation failed; the terminal set must be robustly invariant."""
    from robmpc.systems import double_integrator

    system = double_integrator()
    ocp = robmpc.OCP(
        system.model,
        horizon,
        robmpc.QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )
    W = system.disturbance_set()
    ctrl = robmpc.ConstraintTighteningMPC(ocp, W)
    Xf = ctrl.terminal_set
    A_K = system.model.A - system.model.B @ ctrl.K
    D = W.affine_map(np.linalg.matrix_power(A_K, horizon))
    # A_K Xf + A_K^N W is inside Xf, checked row by row with support functions.
    lhs = Xf.support(Xf.H @ A_K) + D.support(Xf.H)
    assert np.all(lhs <= Xf.h + 1e-8)
