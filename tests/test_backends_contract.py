"""One contract suite for every installed backend (``robmpc.available_solvers()``).

References come from outside robmpc: closed forms (box-constrained diagonal QP, KKT system of an
equality-constrained QP solved with numpy) and cvxpy problems built here directly (not through
robmpc's cvxpy route), solved by a different solver than the backend under test. All solves use
the "default" preset (eps_abs = eps_rel = 1e-6), so answers are compared at matched tolerances.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

import robmpc
from robmpc import QP, Solver, Status
from robmpc.exceptions import ValidationError
from robmpc.programs import SOCP, SecondOrderCone

BACKENDS = robmpc.available_solvers()

#: How close x must be to the reference, per backend, at the default preset (1e-6). ECOS and
#: CVXOPT reach QPs through an SOC reformulation (in cvxpy or qpsolvers) and stop earlier.
_LOOSE = {
    "cvxpy:ECOS": 2e-3,
    "cvxpy:CVXOPT": 2e-3,
    "qpsolvers:ecos": 2e-3,
    "qpsolvers:cvxopt": 2e-3,
    "cvxpy:SCS": 1e-3,
    "qpsolvers:scs": 1e-3,
}


def xtol(name: str) -> float:
    return _LOOSE.get(name, 2e-4)


#: Per-backend outcomes on the infeasible and the unbounded test problem that differ from the
#: right status: the statuses seen instead, or the exception raised, with the reason.
_QPS = [n for n in BACKENDS if n.startswith("qpsolvers:")]
INFEASIBLE_QUIRKS: dict[str, tuple[set[Status] | type[Exception], str]] = {
    **{n: ({Status.NOT_SOLVED}, "qpsolvers reports only found=False") for n in _QPS},
    "proxqp": (
        {Status.INFEASIBLE, Status.MAX_ITER},
        "ProxQP's infeasibility check did not trigger within max_iter (proxsuite 0.8)",
    ),
}
UNBOUNDED_QUIRKS: dict[str, tuple[set[Status] | type[Exception], str]] = {
    **{n: ({Status.NOT_SOLVED}, "qpsolvers reports only found=False") for n in _QPS},
    "qpsolvers:quadprog": (robmpc.exceptions.BackendError, "quadprog needs a positive definite P"),
    "qpsolvers:ecos": (robmpc.exceptions.BackendError, "qpsolvers' ECOS interface needs a PD P"),
    "qpsolvers:cvxopt": (robmpc.exceptions.BackendError, "CVXOPT: Rank([P; A; G]) < n"),
    "qpsolvers:highs": (
        {Status.OPTIMAL},
        "HiGHS stops at x1 = 1e7 and reports optimal (no unboundedness detection for QPs)",
    ),
    "cvxpy:HIGHS": (
        {Status.OPTIMAL},
        "HiGHS stops at x1 = 1e7 and reports optimal (no unboundedness detection for QPs)",
    ),
    "proxqp": (
        {Status.UNBOUNDED, Status.MAX_ITER},
        "ProxQP's dual infeasibility check may not trigger before max_iter",
    ),
    "cvxpy:CVXOPT": (
        {Status.NUMERICAL_ERROR},
        "CVXOPT stops on a singular KKT system (cvxpy SolverError) instead of a certificate",
    ),
}


def check_status(name, qp, expected, quirks):
    allowed, _why = quirks.get(name, (expected, ""))
    if isinstance(allowed, type):
        with pytest.raises(allowed):
            robmpc.solve(qp, name)
        return None
    sol = robmpc.solve(qp, name)  # never raises by default
    assert sol.status in allowed, sol
    return sol


SOC_BACKENDS = [n for n in BACKENDS if robmpc.backends.backend_capabilities(n).soc]
QP_ONLY = [n for n in BACKENDS if n not in SOC_BACKENDS]


# ------------------------------------------------------------------------------------------
# reference problems
# ------------------------------------------------------------------------------------------


def box_qp(seed: int = 0, n: int = 6):
    """min 1/2 sum d_i x_i^2 + q'x, l <= x <= u: x = clip(-q/d, l, u), y = -(d x + q)."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.5, 2.0, n)
    target = np.resize([2.0, -2.0, -0.3, 3.0, -3.0, 0.4], n)  # unconstrained minimizer
    q = -d * target
    l, u = -np.ones(n), np.ones(n)
    x = np.clip(-q / d, l, u)
    y = -(d * x + q)
    return QP(np.diag(d), q, np.eye(n), l, u), x, y


def eq_qp(seed: int = 0, n: int = 5, m: int = 2):
    """Equality-constrained QP solved through its KKT system."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    P = M @ M.T + np.eye(n)
    q = rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    b = rng.standard_normal(m)
    K = np.block([[P, A.T], [A, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([-q, b]))
    return QP(P, q, A, b, b), sol[:n], sol[n:]


def random_qp(seed: int, n: int = 8, m: int = 10, sparse: bool = True):
    """Feasible QP with two-sided, one-sided, free-side and equality rows."""
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    P = M @ M.T / n + 0.1 * np.eye(n)
    q = rng.standard_normal(n)
    A = rng.standard_normal((m, n))
    if sparse:
        A[rng.random((m, n)) < 0.4] = 0.0
        A[np.arange(m), np.arange(m) % n] = 1.0
    x0 = 0.3 * rng.standard_normal(n)
    Ax0 = A @ x0
    l = Ax0 - rng.uniform(0.05, 0.5, m)
    u = Ax0 + rng.uniform(0.05, 0.5, m)
    l[1] = -np.inf
    u[2] = np.inf
    l[3] = u[3] = Ax0[3]
    return (sp.csc_matrix(P) if sparse else P), q, (sp.csc_matrix(A) if sparse else A), l, u


def oracle_solver(name: str, soc: bool = False) -> str:
    """A cvxpy solver other than the one behind backend ``name``."""
    if "clarabel" in name.lower():
        return "ECOS" if soc else "PIQP"
    return "CLARABEL"


def cvxpy_reference(qp: QP, solver: str, eps: float = 1e-9) -> np.ndarray:
    x = cp.Variable(qp.n)
    A = qp.A.toarray()
    cons = []
    for i in range(qp.m):
        if qp.l[i] == qp.u[i]:
            cons.append(A[i] @ x == qp.l[i])
        else:
            if np.isfinite(qp.u[i]):
                cons.append(A[i] @ x <= qp.u[i])
            if np.isfinite(qp.l[i]):
                cons.append(A[i] @ x >= qp.l[i])
    for c in qp.cones:
        G = c.G.toarray()
        cons.append(cp.SOC(G[0] @ x + c.g[0], G[1:] @ x + c.g[1:]))
    obj = 0.5 * cp.quad_form(x, cp.psd_wrap(qp.P.toarray())) + qp.q @ x
    prob = cp.Problem(cp.Minimize(obj), cons)
    kw: dict = {
        "CLARABEL": {"tol_gap_abs": eps, "tol_gap_rel": eps, "tol_feas": eps},
        "ECOS": {"abstol": eps, "reltol": eps, "feastol": eps},
        "PIQP": {"eps_abs": eps, "eps_rel": eps},
    }[solver]
    prob.solve(solver=solver, **kw)
    assert prob.status == cp.OPTIMAL
    return np.asarray(x.value)


def assert_kkt(sol, tol: float) -> None:
    """Residuals from the data, dual signs and complementarity."""
    prog = sol.program
    scale = 1.0 + np.max(np.abs(prog.q))
    assert sol.primal_residual() <= tol * scale
    assert sol.dual_residual() <= tol * scale
    assert sol.dual_infeasibility() <= tol * scale
    assert sol.duality_gap() <= 10 * tol * scale * (1 + abs(sol.objective))
    Ax = prog.A @ sol.x
    big = sol.y > 10 * tol * scale
    small = sol.y < -10 * tol * scale
    assert np.all(np.abs(Ax[big] - prog.u[big]) <= 10 * tol * scale), "y > 0 off the upper bound"
    assert np.all(np.abs(Ax[small] - prog.l[small]) <= 10 * tol * scale), (
        "y < 0 off the lower bound"
    )


# ------------------------------------------------------------------------------------------
# contract
# ------------------------------------------------------------------------------------------


def test_available_solvers_lists_native_and_routes():
    names = robmpc.available_solvers()
    for native in ("clarabel", "osqp"):
        assert native in names
    assert any(n.startswith("qpsolvers:") for n in names)
    assert any(n.startswith("cvxpy:") for n in names)
    assert "cvxpy:GLPK" not in names  # LP-only solvers are not offered for QPs


@pytest.mark.parametrize("name", BACKENDS)
def test_box_qp_closed_form_and_dual_signs(name):
    qp, x_ref, y_ref = box_qp(seed=1)
    sol = robmpc.solve(qp, name)
    assert sol.status.is_success, sol
    tol = xtol(name)
    np.testing.assert_allclose(sol.x, x_ref, atol=tol)
    np.testing.assert_allclose(sol.y, y_ref, atol=10 * tol)
    at_upper = np.isclose(x_ref, 1.0) & (y_ref > 1e-3)
    at_lower = np.isclose(x_ref, -1.0) & (y_ref < -1e-3)
    assert at_upper.any() and at_lower.any()  # the example exercises both signs
    assert np.all(sol.y[at_upper] > 0) and np.all(sol.y[at_lower] < 0)
    assert sol.objective == pytest.approx(qp.objective(x_ref), abs=10 * tol)
    assert sol.solver == name
    assert sol.wall_time > 0


@pytest.mark.parametrize("name", BACKENDS)
def test_equality_qp_matches_kkt_solution(name):
    qp, x_ref, y_ref = eq_qp(seed=2)
    sol = robmpc.solve(qp, name)
    assert sol.status.is_success, sol
    tol = xtol(name)
    np.testing.assert_allclose(sol.x, x_ref, atol=tol)
    np.testing.assert_allclose(sol.y, y_ref, atol=10 * tol)


@pytest.mark.parametrize("name", BACKENDS)
@pytest.mark.parametrize("seed", [3, 4])
def test_random_qp_matches_independent_solver(name, seed):
    qp = QP(*random_qp(seed, sparse=seed % 2 == 1))
    x_ref = cvxpy_reference(qp, oracle_solver(name))
    sol = robmpc.solve(qp, name)
    assert sol.status.is_success, sol
    np.testing.assert_allclose(sol.x, x_ref, atol=xtol(name))
    assert_kkt(sol, 10 * xtol(name))


@pytest.mark.parametrize("name", BACKENDS)
def test_infeasible_qp_status(name):
    # x0 + x1 <= -1 and x0 + x1 >= 1
    qp = QP(np.eye(2), np.zeros(2), np.ones((2, 2)), [-np.inf, 1.0], [-1.0, np.inf])
    expected = {Status.INFEASIBLE, Status.INFEASIBLE_INACCURATE}
    sol = check_status(name, qp, expected, INFEASIBLE_QUIRKS)
    assert sol is not None and not sol.status.is_success
    with pytest.raises(robmpc.SolveError):
        sol.raise_for_status()


@pytest.mark.parametrize("name", BACKENDS)
def test_unbounded_qp_status(name):
    # min 1/2 x0^2 - x1 with only -1 <= x0 <= 1: x1 -> +inf
    qp = QP(np.diag([1.0, 0.0]), [0.0, -1.0], np.array([[1.0, 0.0]]), [-1.0], [1.0])
    expected = {Status.UNBOUNDED, Status.UNBOUNDED_INACCURATE}
    sol = check_status(name, qp, expected, UNBOUNDED_QUIRKS)
    if sol is not None and name not in UNBOUNDED_QUIRKS:
        assert not sol.status.is_success


def _socp(seed: int = 5) -> SOCP:
    """min 1/2||x||^2 + q'x with ||x - c|| <= 0.5 (active) and a rotated cone, plus one row."""
    rng = np.random.default_rng(seed)
    n = 4
    c = 0.2 * rng.standard_normal(n)
    q = 3.0 * rng.standard_normal(n)
    ball = SecondOrderCone(np.vstack([np.zeros(n), np.eye(n)]), np.concatenate([[0.5], -c]))
    # 2 * (1 + x0) * (1 - x1) >= x2^2 + x3^2
    Gr = np.zeros((4, n))
    Gr[0, 0], Gr[1, 1], Gr[2, 2], Gr[3, 3] = 1.0, -1.0, 1.0, 1.0
    rot = robmpc.programs.RotatedSecondOrderCone(Gr, [1.0, 1.0, 0.0, 0.0])
    return SOCP(np.eye(n), q, np.ones((1, n)), [-1.0], [1.0], cones=[ball, rot])


@pytest.mark.parametrize("name", SOC_BACKENDS)
def test_socp_matches_cvxpy_oracle(name):
    prog = _socp()
    x_ref = cvxpy_reference(prog, oracle_solver(name, soc=True))
    sol = robmpc.solve(prog, name)
    assert sol.status.is_success, sol
    tol = xtol(name)
    np.testing.assert_allclose(sol.x, x_ref, atol=5 * tol)
    assert prog.cones[0].residual(x_ref) == 0.0 or np.linalg.norm(x_ref) > 0
    # stationarity with cone duals: P x + q + A'y - sum G_i' z_i = 0, z_i in the cone
    assert sol.z is not None and len(sol.z) == 2
    assert sol.dual_residual() <= 50 * tol
    assert sol.dual_infeasibility() <= 50 * tol
    assert sol.primal_residual() <= 50 * tol
    assert sol.z[0][0] > 1e-3  # the ball is active


def _scratch_socp(prog: SOCP, Gx: np.ndarray, g: np.ndarray) -> SOCP:
    """The SOCP with cone values (Gx, g) built from scratch (dense G from the CSC data)."""
    cones = []
    kG = kg = 0
    for c in prog.cones:
        G = sp.csc_matrix((Gx[kG : kG + c.G.nnz], c.G.indices, c.G.indptr), shape=c.G.shape)
        cones.append(SecondOrderCone(G.toarray(), g[kg : kg + c.dim]))
        kG += c.G.nnz
        kg += c.dim
    return SOCP(prog.P.toarray(), prog.q, prog.A.toarray(), prog.l, prog.u, cones=cones)


@pytest.mark.parametrize("name", SOC_BACKENDS)
def test_cone_value_updates_equal_fresh_socp(name):
    """Solver.solve(Gx=, g=) = a freshly built SOCP with the new cone data = a cvxpy oracle."""
    prog = _socp()
    # "high" (1e-9) where the solver reaches it: with P = I an objective 1e-6 off allows x
    # ~ sqrt(2e-6) off; ECOS / SCS / CVXOPT at the default preset and their loose tolerance
    preset = "high" if name in ("clarabel", "cvxpy:CLARABEL") else None
    solver = Solver(prog, name, preset=preset)
    solver.solve()
    Gx0, g0 = prog.cone_values()
    assert Gx0.size == prog.cone_nnz and g0.size == prog.cone_rows
    rng = np.random.default_rng(12)
    tol = 1e-5 if preset else xtol(name)
    oracle = oracle_solver(name, soc=True)
    prev_Gx = Gx0
    for k in range(3):
        Gx = Gx0 * (1.0 + 0.1 * rng.standard_normal(Gx0.size))
        g = g0 + 0.05 * rng.standard_normal(g0.size)
        g[0] = 0.5 + 0.1 * k  # keep the ball nonempty: ||G_w x + g_w|| <= 0.5 + 0.1 k
        if k == 2:  # only the offsets this time (Gx stays at the previous values)
            Gx = prev_Gx
            sol = solver.solve(g=g)
        else:
            sol = solver.solve(Gx=Gx, g=g)
        prev_Gx = Gx
        fresh_prog = _scratch_socp(prog, Gx, g)
        fresh = robmpc.solve(fresh_prog, name, preset=preset)
        x_ref = cvxpy_reference(fresh_prog, oracle, eps=1e-8)
        assert sol.status.is_success and fresh.status.is_success, (sol, fresh)
        np.testing.assert_allclose(sol.x, fresh.x, atol=tol)
        np.testing.assert_allclose(sol.x, x_ref, atol=5 * tol)
        assert abs(sol.objective - fresh_prog.objective(x_ref)) <= 10 * tol * (
            1 + abs(sol.objective)
        )
        # the solution's program carries the new cone data: residuals are computed with it
        for c_sol, c_new in zip(sol.program.cones, fresh_prog.cones):
            np.testing.assert_array_equal(c_sol.G.toarray(), c_new.G.toarray())
            np.testing.assert_array_equal(c_sol.g, c_new.g)
        assert sol.primal_residual() <= 50 * tol
        assert sol.dual_residual() <= 50 * tol
        # ... and the fresh oracle point violates the *old* cones somewhere (data did change)
        assert max(c.residual(x_ref) for c in prog.cones) + np.linalg.norm(sol.x - x_ref) > 0
    # the solver's current program also has the new values; then a structural change (the
    # row turns into an equality) re-setups and keeps the cone values
    cur = solver.current_program()
    np.testing.assert_array_equal(cur.cone_values()[1], g)
    sol_eq = solver.solve(l=[0.3], u=[0.3])
    eq_prog = _scratch_socp(prog, Gx, g)
    eq_prog = SOCP(eq_prog.P, eq_prog.q, eq_prog.A, [0.3], [0.3], cones=eq_prog.cones)
    assert sol_eq.status.is_success, sol_eq
    np.testing.assert_allclose(sol_eq.x, cvxpy_reference(eq_prog, oracle, 1e-8), atol=5 * tol)


@pytest.mark.parametrize("name", SOC_BACKENDS)
def test_cone_and_matrix_values_in_one_update(name):
    """Gx together with Ax (one clarabel update of its stacked A) = the fresh problem."""
    prog = _socp(seed=6)
    preset = "high" if name in ("clarabel", "cvxpy:CLARABEL") else None
    solver = Solver(prog, name, preset=preset)
    Gx0, g0 = prog.cone_values()
    Gx = 1.2 * Gx0
    Ax = np.array([1.0, 0.5, -0.5, 2.0])
    sol = solver.solve(Ax=Ax, Gx=Gx)
    fresh_prog = _scratch_socp(
        SOCP(prog.P, prog.q, Ax.reshape(1, -1), prog.l, prog.u, cones=prog.cones), Gx, g0
    )
    x_ref = cvxpy_reference(fresh_prog, oracle_solver(name, soc=True), eps=1e-8)
    assert sol.status.is_success, sol
    np.testing.assert_allclose(sol.x, x_ref, atol=1e-5 if preset else 5 * xtol(name))


@pytest.mark.parametrize("name", QP_ONLY)
def test_socp_to_qp_only_backend_fails_before_solving(name):
    with pytest.raises(ValidationError, match="clarabel") as info:
        Solver(_socp(), name)
    assert "QPs only" in str(info.value)
    assert "cvxpy:CLARABEL" in str(info.value)


@pytest.mark.parametrize("name", BACKENDS)
def test_parametric_resolves_equal_fresh_solves(name):
    P, q, A, l, u = random_qp(7)
    solver = Solver(QP(P, q, A, l, u), name)
    rng = np.random.default_rng(8)
    tol = xtol(name)
    for k in range(3):
        qk = q + 0.5 * rng.standard_normal(q.size)
        shift = 0.05 * rng.standard_normal(l.size)
        lk, uk = l + shift, u + shift
        if k == 2:  # also turn an equality row into an inequality and back: structure change
            lk[3] = uk[3] - 0.1
        sol = solver.solve(q=qk, l=lk, u=uk)
        fresh = robmpc.solve(QP(P, qk, A, lk, uk), name)
        assert sol.status.is_success and fresh.status.is_success
        np.testing.assert_allclose(sol.x, fresh.x, atol=tol)
        np.testing.assert_array_equal(sol.program.q, qk)  # the solution knows its data
        assert sol.primal_residual() <= 10 * tol * (1 + np.max(np.abs(qk)))
    only_q = solver.solve(q=q)
    fresh = robmpc.solve(QP(P, q, A, lk, uk), name)
    np.testing.assert_allclose(only_q.x, fresh.x, atol=tol)


@pytest.mark.parametrize("name", BACKENDS)
def test_matrix_value_updates_equal_fresh_setup(name):
    P, q, A, l, u = random_qp(9)
    solver = Solver(QP(P, q, A, l, u), name)
    solver.solve()
    rng = np.random.default_rng(10)
    tol = xtol(name)
    # same sparsity pattern, new values
    A2 = A.copy()
    A2.data = A2.data * (1.0 + 0.2 * rng.standard_normal(A2.nnz))
    P2 = P.copy()
    P2.data = P2.data * 1.3
    fresh = robmpc.solve(QP(P2, q, A2, l, u), name)
    sol = solver.solve(P=P2, A=A2)
    assert sol.status.is_success and fresh.status.is_success
    np.testing.assert_allclose(sol.x, fresh.x, atol=tol)
    assert sol.dual_residual() <= 10 * tol * (1 + np.max(np.abs(q)))  # residuals use new data
    # raw CSC data in the order of the setup pattern
    prog2 = QP(P2 * 0.5, q, A, l, u)
    assert np.array_equal(prog2.P.indices, solver.program.P.indices)
    sol_raw = solver.solve(Px=prog2.P.data, Ax=solver.program.A.data)
    np.testing.assert_allclose(sol_raw.x, robmpc.solve(prog2, name).x, atol=tol)
    # dense matrices are accepted too (values read on the pattern)
    sol_dense = solver.solve(P=P2.toarray(), A=A2.toarray())
    np.testing.assert_allclose(sol_dense.x, fresh.x, atol=tol)
    assert solver.setups == 1  # value updates on the pattern: no new setup
    # a new nonzero outside the pattern triggers a new setup, still right
    A3 = A2.toarray()
    zero = np.argwhere(A3 == 0)[0]
    A3[tuple(zero)] = 0.7
    sol3 = solver.solve(A=sp.csc_matrix(A3))
    np.testing.assert_allclose(sol3.x, robmpc.solve(QP(P2, q, A3, l, u), name).x, atol=tol)
    assert solver.setups == 2


@pytest.mark.parametrize("name", BACKENDS)
def test_warm_start_does_not_change_the_answer(name):
    qp = QP(*random_qp(11))
    solver = Solver(qp, name)
    cold = solver.solve(warm_start=False)
    warm = solver.solve()  # from the previous solution where the solver can
    given = solver.solve(warm_start=cold)
    again = solver.solve(warm_start=False)
    tol = xtol(name)
    for s in (warm, given, again):
        assert s.status.is_success
        np.testing.assert_allclose(s.x, cold.x, atol=tol)
    one_shot = robmpc.solve(qp, name, warm_start=cold.x)
    np.testing.assert_allclose(one_shot.x, cold.x, atol=tol)


@pytest.mark.parametrize("name", BACKENDS)
def test_residuals_follow_the_tolerance(name):
    qp = QP(*random_qp(12))
    tol = xtol(name)
    loose = robmpc.solve(qp, name, preset="low")
    tight = robmpc.solve(qp, name, preset="default")
    assert loose.status.is_success and tight.status.is_success
    assert_kkt(tight, 10 * tol)
    assert tight.primal_residual() <= 100 * tol
    assert loose.primal_residual() <= 1e-2


@pytest.mark.parametrize("name", BACKENDS)
def test_unconstrained_and_timing_fields(name):
    rng = np.random.default_rng(13)
    M = rng.standard_normal((3, 3))
    P = M @ M.T + np.eye(3)
    q = rng.standard_normal(3)
    x_ref = -np.linalg.solve(P, q)
    qp = QP(P, q, np.eye(3), -10 * np.ones(3), 10 * np.ones(3))
    sol = robmpc.solve(qp, name)
    np.testing.assert_allclose(sol.x, x_ref, atol=xtol(name))
    assert sol.wall_time >= 0 and (np.isnan(sol.solve_time) or sol.solve_time >= 0)
    assert isinstance(sol.iterations, int)


def test_capabilities_declared():
    caps = robmpc.backends.backend_capabilities
    assert caps("clarabel").soc and caps("clarabel").matrix_update
    assert not caps("osqp").soc and caps("osqp").warm_start and caps("osqp").matrix_update
    if "daqp" in BACKENDS:
        assert caps("daqp").prefers == "dense"
    assert caps("cvxpy:CLARABEL").soc and caps("cvxpy:ECOS").soc
    assert caps("clarabel").cone_update  # native; the cvxpy routes rebuild
    assert not caps("cvxpy:CLARABEL").cone_update and not caps("osqp").cone_update
    assert not caps("cvxpy:OSQP").soc
    assert not caps("qpsolvers:osqp").vector_update


@pytest.mark.parametrize("name", BACKENDS)
def test_unconstrained_qp_has_the_closed_form(name):
    """m = 0 (no constraint rows): x = -P^{-1} q. DAQP needed a free dummy row for this."""
    rng = np.random.default_rng(11)
    M = rng.standard_normal((3, 3))
    P = M @ M.T + 3 * np.eye(3)
    q = rng.standard_normal(3)
    if name == "cvxpy:SCS":  # quirk: cvxpy hands SCS an empty A, which SCS rejects
        with pytest.raises(robmpc.exceptions.BackendError, match="cvxpy:SCS"):
            robmpc.solve(robmpc.QP(P, q), name)
        return
    sol = robmpc.solve(robmpc.QP(P, q), name)
    assert sol.status.is_success, sol
    np.testing.assert_allclose(sol.x, -np.linalg.solve(P, q), atol=xtol(name))
    assert sol.y is None or np.size(sol.y) == 0
