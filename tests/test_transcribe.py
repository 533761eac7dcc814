"""Transcription: sparse == condensed == cvxpy export == independent oracles.

Oracles: an independent numpy least-squares solution (closed form) for unconstrained
tracking, exact tracking of a reachable reference, scipy HiGHS feasibility LPs for the soft
constraints, and cvxpy (Clarabel) on a problem written independently in the test.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linprog

import robmpc
from robmpc import MPC, OCP, QuadraticCost, transcribe
from robmpc.models import LinearModel
from robmpc.ocp import SoftConstraints
from robmpc.sets import Polytope
from robmpc.transcribe import Transcription

A2 = np.array([[1.0, 1.0], [0.0, 1.0]])
B2 = np.array([[0.5], [1.0]])


def di_ocp(N: int = 9, **kw: object) -> OCP:
    X = Polytope(np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0]]), np.array([2.0, 10.0, 10.0]))
    return OCP(
        LinearModel(A2, B2),
        N,
        QuadraticCost(np.eye(2), 0.01 * np.eye(1)),
        X,
        Polytope.box([-1.0], [1.0]),
        **kw,  # type: ignore[arg-type]
    )


def random_ocp(seed: int, N: int = 8, terminal: bool = True) -> OCP:
    rng = np.random.default_rng(seed)
    nx, nu = 4, 2
    A = rng.normal(size=(nx, nx))
    A = A / max(abs(np.linalg.eigvals(A))) * 1.1
    B = rng.normal(size=(nx, nu))
    c = 0.05 * rng.normal(size=nx)
    M = rng.normal(size=(nx, nx))
    Q = M @ M.T + 0.1 * np.eye(nx)
    R = np.diag(rng.uniform(0.1, 1.0, nu))
    S = 0.05 * rng.normal(size=(nx, nu))
    X = Polytope.box(-3 * np.ones(nx), 3 * np.ones(nx))
    U = Polytope.box(-np.ones(nu), np.ones(nu))
    Xf = Polytope.box(-2 * np.ones(nx), 2 * np.ones(nx)) if terminal else None
    return OCP(
        LinearModel(A, B, c=c),
        N,
        QuadraticCost(Q, R, S=S),
        X,
        U,
        Xf,
        state_reference=0.3 * rng.normal(size=(N + 1, nx)),
        input_reference=0.1 * rng.normal(size=(N, nu)),
    )


def solve_qp_cvxpy(tr: Transcription, q, l, u):  # type: ignore[no-untyped-def]
    """Solve the transcribed QP with cvxpy/Clarabel (independent of the backends)."""
    z = cp.Variable(tr.n)
    Am = tr.A.toarray()
    fu, fl = np.isfinite(u), np.isfinite(l)
    prob = cp.Problem(
        cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(tr.P.toarray())) + q @ z),
        [Am[fu] @ z <= u[fu], Am[fl] @ z >= l[fl]],
    )
    prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == "optimal"
    return z.value, prob.value


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_sparse_equals_condensed_equals_cvxpy_export(seed: int) -> None:
    ocp = random_ocp(seed)
    x0 = np.array([0.5, -0.3, 0.2, 0.1])
    res = {}
    for form in ("sparse", "condensed"):
        tr = transcribe(ocp, form)
        q, l, u = tr.vectors(x0)
        z, val = solve_qp_cvxpy(tr, q, l, u)
        X, U, _ = tr.unpack(z, x0)
        res[form] = (X, U, val + tr.objective_constant(x0))
    ex = ocp.to_cvxpy()
    Xc, Uc = ex.solve(x0, solver="CLARABEL")
    for form in ("sparse", "condensed"):
        X, U, J = res[form]
        np.testing.assert_allclose(U, Uc, atol=1e-6)
        np.testing.assert_allclose(X, Xc, atol=1e-6)
        assert J == pytest.approx(ex.problem.value, rel=1e-7, abs=1e-7)
        # the QP objective + constant is the OCP cost of the plan
        assert J == pytest.approx(
            ocp.cost.trajectory_cost(X, U, ocp.state_reference, ocp.input_reference), rel=1e-6
        )


def test_vectors_are_affine_and_matrices_fixed() -> None:
    ocp = random_ocp(3)
    rng = np.random.default_rng(0)
    for form in ("sparse", "condensed"):
        tr = transcribe(ocp, form)
        P0, A0 = tr.P.copy(), tr.A.copy()
        x1, x2 = rng.normal(size=4), rng.normal(size=4)
        r1, r2 = rng.normal(size=(9, 4)), rng.normal(size=(9, 4))
        v1 = tr.vectors(x1, r1)
        v2 = tr.vectors(x2, r2)
        vm = tr.vectors(0.3 * x1 + 0.7 * x2, 0.3 * r1 + 0.7 * r2)
        for a, b, c in zip(v1, v2, vm):
            fin = np.isfinite(c)
            np.testing.assert_allclose(c[fin], (0.3 * a + 0.7 * b)[fin], atol=1e-10)
        # a fresh transcription from an OCP whose references are r1 gives the same q
        tr1 = transcribe(ocp.replace(state_reference=r1), form)
        np.testing.assert_allclose(tr1.vectors(x1)[0], v1[0], atol=1e-10)
        assert (tr.P != P0).nnz == 0 and (tr.A != A0).nnz == 0


def _prediction(A: np.ndarray, B: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """Phi, Gamma by simulating unit inputs (independent of robmpc.transcribe)."""
    nx, nu = B.shape
    Phi = np.vstack([np.linalg.matrix_power(A, k) for k in range(N + 1)])
    Gam = np.zeros(((N + 1) * nx, N * nu))
    for j in range(N * nu):
        U = np.zeros(N * nu)
        U[j] = 1.0
        x = np.zeros(nx)
        for k in range(N):
            x = A @ x + B @ U[k * nu : (k + 1) * nu]
            Gam[(k + 1) * nx : (k + 2) * nx, j] = x
    return Phi, Gam


@pytest.mark.parametrize("form", ["sparse", "condensed"])
def test_time_varying_reference_closed_form(form: str) -> None:
    """Unconstrained tracking of a time-varying reference = weighted least squares."""
    N = 12
    t = np.arange(N + 1)
    xr = np.stack([np.sin(0.4 * t), 0.4 * np.cos(0.4 * t)], axis=1)
    ur = 0.1 * np.cos(0.3 * np.arange(N))[:, None]
    Q, R = np.diag([2.0, 0.5]), np.array([[0.3]])
    P = scipy.linalg.solve_discrete_are(A2, B2, Q, R)
    ocp = OCP(LinearModel(A2, B2), N, QuadraticCost(Q, R), state_reference=xr, input_reference=ur)
    x0 = np.array([0.7, -0.2])
    Phi, Gam = _prediction(A2, B2, N)
    Wsq = scipy.linalg.block_diag(*([scipy.linalg.sqrtm(Q).real] * N), scipy.linalg.sqrtm(P).real)
    Rsq = np.kron(np.eye(N), np.sqrt(R))
    # residual [Wsq (Phi x0 + Gam U - xr); Rsq (U - ur)]
    Mls = np.vstack([Wsq @ Gam, Rsq])
    bls = np.concatenate([Wsq @ (xr.reshape(-1) - Phi @ x0), Rsq @ ur.reshape(-1)])
    U_star = np.linalg.lstsq(Mls, bls, rcond=None)[0]
    ctrl = MPC(ocp, solver="clarabel", form=form)
    step = ctrl.step(x0)
    np.testing.assert_allclose(step.plan.inputs.reshape(-1), U_star, atol=1e-6)
    # per-step override of the reference gives the same as building it in
    ctrl0 = MPC(ocp.replace(state_reference=0.0, input_reference=0.0), "clarabel", form)
    s2 = ctrl0.step(x0, state_reference=xr, input_reference=ur)
    np.testing.assert_allclose(s2.plan.inputs, step.plan.inputs, atol=1e-7)


@pytest.mark.parametrize("form", ["sparse", "condensed"])
def test_reachable_reference_is_tracked_exactly(form: str) -> None:
    N = 10
    us = 0.3 * np.sin(np.arange(N))[:, None]
    xs = np.zeros((N + 1, 2))
    xs[0] = [1.0, 0.5]
    for k in range(N):
        xs[k + 1] = A2 @ xs[k] + B2 @ us[k]
    ocp = di_ocp(N, state_reference=xs, input_reference=us)
    step = MPC(ocp, solver="clarabel", form=form).step(xs[0])
    np.testing.assert_allclose(step.plan.states, xs, atol=1e-6)
    np.testing.assert_allclose(step.plan.inputs, us, atol=1e-6)
    assert step.plan.cost == pytest.approx(0.0, abs=1e-8)


def _hard_feasibility_margin(ocp: OCP, x0: np.ndarray) -> float:
    """max t s.t. the hard constraints hold with margin t (HiGHS LP; independent)."""
    N, nx, nu = ocp.horizon, ocp.nx, ocp.nu
    Phi, Gam = _prediction(ocp.A, ocp.B, N)
    rows, rhs = [], []
    assert ocp.F is not None and ocp.f is not None and ocp.G is not None and ocp.g is not None
    for k in range(1, N + 1):
        rows.append(ocp.F @ Gam[k * nx : (k + 1) * nx])
        rhs.append(ocp.f - ocp.F @ Phi[k * nx : (k + 1) * nx] @ x0)
    for k in range(N):
        sel = np.zeros((nu, N * nu))
        sel[:, k * nu : (k + 1) * nu] = np.eye(nu)
        rows.append(ocp.G @ sel)
        rhs.append(ocp.g)
    if ocp.Hf is not None:
        assert ocp.hf is not None
        rows.append(ocp.Hf @ Gam[N * nx :])
        rhs.append(ocp.hf - ocp.Hf @ Phi[N * nx :] @ x0)
    Aub = np.vstack(rows)
    bub = np.concatenate(rhs)
    Aub = np.hstack([Aub, np.ones((Aub.shape[0], 1))])
    c = np.zeros(N * nu + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=Aub, b_ub=bub, bounds=[(None, None)] * (N * nu) + [(None, 1.0)])
    assert res.status == 0
    return float(-res.fun)


def test_soft_constraints_exactly_when_infeasible() -> None:
    Xf = Polytope.box([-1.0, -1.0], [1.0, 1.0])
    soft = SoftConstraints(weight=1e4)
    ocp_h = di_ocp(5, terminal_set=Xf)
    ocp_s = ocp_h.replace(soft_state=soft)
    ctrl = MPC(ocp_s, solver="clarabel")
    ctrl_c = MPC(ocp_s, solver="clarabel", form="condensed")
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-9, 9, 60), rng.uniform(-3.5, 3.0, 60)])
    n_inf = n_feas = 0
    for x0 in pts:
        margin = _hard_feasibility_margin(ocp_h, x0)
        if abs(margin) < 1e-3:
            continue  # too close to the boundary of the feasible region to call
        s = ctrl.step(x0)
        sc = ctrl_c.step(x0)
        assert s.status.is_success and sc.status.is_success
        assert s.softening == pytest.approx(sc.softening, abs=1e-5)
        if margin > 0:
            n_feas += 1
            assert s.plan.max_softening <= soft.tol, (x0, margin, s.softening)
        else:
            n_inf += 1
            assert s.plan.max_softening > soft.tol, (x0, margin, s.softening)
    assert n_inf >= 5 and n_feas >= 5
    # the hard controller reports infeasibility where softening was needed
    hard = MPC(ocp_h, solver="clarabel", on_failure="raise")
    x_bad = np.array([8.0, 2.5])
    assert _hard_feasibility_margin(ocp_h, x_bad) < 0
    with pytest.raises(robmpc.InfeasibleError):
        hard.step(x_bad)
    s = ctrl.step(x_bad)
    assert s.softening > 0 and s.info["softening"] == s.softening


def test_soft_cvxpy_export_matches() -> None:
    ocp = di_ocp(5, terminal_set=Polytope.box([-1.0, -1.0], [1.0, 1.0]), soft_state=True)
    x0 = np.array([8.0, 2.5])
    s = MPC(ocp, solver="clarabel", eps_abs=1e-9, eps_rel=1e-9).step(x0)
    ex = ocp.to_cvxpy()
    _, Uc = ex.solve(x0, solver="CLARABEL")
    np.testing.assert_allclose(s.plan.inputs, Uc, atol=1e-5)
    assert s.plan.slacks["state"].sum() == pytest.approx(ex.state_slack.value.sum(), abs=1e-5)


def test_free_initial_state_forms_agree() -> None:
    Z = Polytope.box([-0.3, -0.3], [0.3, 0.3])
    ocp = di_ocp(6, initial_set=Z)
    x0 = np.array([-4.0, -1.0])
    out = []
    for form in ("sparse", "condensed"):
        tr = transcribe(ocp, form)
        z, val = solve_qp_cvxpy(tr, *tr.vectors(x0))
        X, U, _ = tr.unpack(z, x0)
        assert Z.contains(x0 - X[0], tol=1e-7)
        out.append((X, U, val + tr.objective_constant(x0)))
    np.testing.assert_allclose(out[0][1], out[1][1], atol=1e-6)
    assert out[0][2] == pytest.approx(out[1][2], rel=1e-7)
    _, Uc = ocp.to_cvxpy().solve(x0, solver="CLARABEL")
    np.testing.assert_allclose(out[0][1], Uc, atol=1e-6)


def test_box_rows_are_merged() -> None:
    ocp = di_ocp(4)
    tr = transcribe(ocp, "sparse")
    # state: x2 <= 2 and |x1| <= 10 -> 2 merged rows per stage (4 stages); input: 1 per stage
    assert tr.rows["state"].stop - tr.rows["state"].start == 2 * 4
    assert tr.rows["input"].stop - tr.rows["input"].start == 4
    # soft rows are not merged (one slack per original row)
    trs = transcribe(ocp.replace(soft_state=True), "sparse")
    assert trs.rows["state"].stop - trs.rows["state"].start == 3 * 4
    assert trs.slack.stop - trs.slack.start == 3 * 4


def test_bad_form() -> None:
    with pytest.raises(robmpc.exceptions.OptionError):
        transcribe(di_ocp(), "dense")  # type: ignore[arg-type]


def test_cvxpy_export_is_extensible() -> None:
    """Users add constraints/cost terms to the exported problem and solve with any solver."""
    ocp = di_ocp(6)
    ex = ocp.to_cvxpy()
    x0 = np.array([-5.0, -2.0])
    extra = [ex.inputs <= 0.95, ex.states[:, 0] >= -9.0]
    prob = cp.Problem(
        cp.Minimize(ex.cost + 0.1 * cp.sum_squares(cp.diff(ex.inputs, axis=0))),
        ex.problem.constraints + extra,
    )
    ex.x0.value = x0
    prob.solve(solver="OSQP", eps_abs=1e-9, eps_rel=1e-9)
    assert prob.status == "optimal"
    assert ex.inputs.value.max() <= 0.95 + 1e-6
    assert ex.states.value[:, 0].min() >= -9.0 - 1e-6
    np.testing.assert_allclose(ex.states.value[0], x0, atol=1e-6)
    # the unmodified export still equals the fast path
    _, U = ex.solve(x0, solver="CLARABEL")
    u_fast = MPC(ocp, solver="clarabel").step(x0).u
    np.testing.assert_allclose(u_fast, U[0], atol=1e-5)
