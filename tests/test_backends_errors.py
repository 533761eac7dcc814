"""Errors of the backend layer: lookup, keywords and options, solver exceptions, statuses."""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc import QP, BackendNotFound, InfeasibleError, SolveError, Solver, Status
from robmpc.backends.base import make_settings
from robmpc.exceptions import BackendError, DimensionError, OptionError, ValidationError
from robmpc.programs import SOCP, SecondOrderCone


@pytest.fixture
def qp():
    return QP(np.diag([1.0, 2.0]), [1.0, -1.0], np.eye(2), [-1.0, -1.0], [1.0, 1.0])


@pytest.fixture
def infeasible():
    return QP(np.eye(2), np.zeros(2), np.ones((2, 2)), [-np.inf, 1.0], [-1.0, np.inf])


# -- lookup -------------------------------------------------------------------------------


def test_unknown_solver_lists_installed_ones(qp):
    with pytest.raises(BackendNotFound) as info:
        robmpc.solve(qp, "no_such_solver")
    msg = str(info.value)
    assert "no_such_solver" in msg and "unknown" in msg
    assert "clarabel" in msg and "osqp" in msg  # what is installed


def test_misspelled_solver_gets_a_hint(qp):
    with pytest.raises(BackendNotFound, match="did you mean 'osqp'"):
        robmpc.solve(qp, "OSQP")
    with pytest.raises(BackendNotFound, match="did you mean 'qpsolvers:quadprog'"):
        robmpc.solve(qp, "quadprog")
    with pytest.raises(BackendNotFound, match="cvxpy:CLARABEL"):
        robmpc.solve(qp, "cvxpy:clarabel")


def test_uninstalled_solver_says_how_to_install(qp, monkeypatch):
    import robmpc.backends as backends

    real = backends.importlib.import_module

    def fake(name, *args):
        if name == "daqp":
            raise ImportError("No module named 'daqp'")
        return real(name, *args)

    monkeypatch.setattr(backends.importlib, "import_module", fake)
    with pytest.raises(BackendNotFound) as info:
        robmpc.solve(qp, "daqp")
    msg = str(info.value)
    assert "not installed" in msg and "pip install daqp" in msg and "robmpc[solvers]" in msg


def test_uninstalled_routes(qp):
    with pytest.raises(BackendNotFound, match="pip install gurobipy"):
        robmpc.solve(qp, "qpsolvers:gurobi")
    with pytest.raises(BackendNotFound, match="not a qpsolvers solver"):
        robmpc.solve(qp, "qpsolvers:nope")
    with pytest.raises(BackendNotFound, match="pip install Mosek"):
        robmpc.solve(qp, "cvxpy:MOSEK")


def test_error_inside_solver_is_backend_error_not_not_found(qp, monkeypatch):
    import osqp

    def boom(self, *args, **kwargs):
        raise ImportError("something inside osqp failed")

    monkeypatch.setattr(osqp.OSQP, "solve", boom)
    with pytest.raises(BackendError, match="osqp: solve failed") as info:
        robmpc.solve(qp, "osqp")
    assert isinstance(info.value.__cause__, ImportError)
    assert not isinstance(info.value, BackendNotFound)


def test_error_in_setup_is_backend_error(qp, monkeypatch):
    import clarabel

    def boom(*args, **kwargs):
        raise RuntimeError("factorization exploded")

    monkeypatch.setattr(clarabel, "DefaultSolver", boom)
    with pytest.raises(BackendError, match="setup failed: factorization exploded"):
        Solver(qp, "clarabel")


def test_socp_to_qp_only_backend_names_the_ones_that_can():
    prog = SOCP(np.eye(2), np.zeros(2), cones=[SecondOrderCone(np.eye(2), [1.0, 0.0])])
    with pytest.raises(ValidationError) as info:
        robmpc.solve(prog, "osqp")
    msg = str(info.value)
    for name in ("clarabel", "cvxpy:CLARABEL", "cvxpy:ECOS", "cvxpy:SCS"):
        assert name in msg
    assert "osqp" in msg and "QPs only" in msg


def test_program_must_be_a_qp():
    with pytest.raises(ValidationError, match=r"robmpc\.QP"):
        Solver({"P": np.eye(2)}, "osqp")


# -- keywords and options ----------------------------------------------------------------


def test_unknown_keyword_is_option_error_with_hint(qp):
    with pytest.raises(OptionError, match="did you mean 'eps_abs'"):
        robmpc.solve(qp, "osqp", eps_ab=1e-3)
    with pytest.raises(OptionError, match="did you mean 'max_iter'"):
        Solver(qp, "clarabel", maxiter=10)
    s = Solver(qp, "osqp")
    with pytest.raises(OptionError, match="warm_start"):
        s.solve(warmstart=False)
    with pytest.raises(TypeError):  # OptionError is also a TypeError
        s.solve(qq=np.zeros(2))


@pytest.mark.parametrize("name", ["clarabel", "osqp", "daqp", "piqp", "proxqp"])
def test_unknown_native_option_is_option_error(qp, name):
    if name not in robmpc.available_solvers(qpsolvers=False, cvxpy=False):
        pytest.skip(f"{name} not installed")
    with pytest.raises(OptionError, match="nonsense_option"):
        robmpc.solve(qp, name, options={"nonsense_option": 1})


def test_native_options_pass_through(qp):
    sol = robmpc.solve(qp, "osqp", options={"polishing": True, "rho": 0.5})
    assert sol.status is Status.OPTIMAL
    sol = robmpc.solve(qp, "clarabel", options={"max_step_fraction": 0.95})
    assert sol.status is Status.OPTIMAL


def test_settings_validation():
    with pytest.raises(OptionError, match="preset"):
        make_settings(preset="ultra")
    with pytest.raises(OptionError, match="eps_abs"):
        make_settings(eps_abs=-1.0)
    with pytest.raises(OptionError, match="max_iter"):
        make_settings(max_iter=0)
    with pytest.raises(OptionError, match="time_limit"):
        make_settings(time_limit=0.0)
    with pytest.raises(OptionError, match="options"):
        make_settings(options=[("a", 1)])
    s = make_settings(preset="high", eps_abs=1e-5)
    assert (s.eps_abs, s.eps_rel) == (1e-5, 1e-9)
    assert s.explicit == frozenset({"eps_abs"})
    assert make_settings(preset="native").eps_abs is None


def test_explicit_setting_without_solver_equivalent_is_an_error(qp):
    with pytest.raises(OptionError, match="time_limit"):
        robmpc.solve(qp, "piqp", time_limit=1.0)
    with pytest.raises(OptionError, match="eps_rel"):
        robmpc.solve(qp, "daqp", eps_rel=1e-6)
    # preset tolerances are applied where a matching option exists and skipped otherwise
    assert robmpc.solve(qp, "qpsolvers:quadprog", preset="high").status.is_success


def test_tolerances_reach_the_solver(qp):
    loose = Solver(qp, "osqp", eps_abs=1e-2, eps_rel=1e-2, max_iter=7)
    assert loose._backend._s.settings.eps_abs == 1e-2
    assert loose._backend._s.settings.max_iter == 7
    c = Solver(qp, "clarabel", preset="high")
    assert c._backend._st.tol_gap_abs == 1e-9


def test_iteration_limit_status_and_raise(qp):
    qp2 = QP(*_hard_qp())
    sol = robmpc.solve(qp2, "osqp", max_iter=1)
    assert sol.status is Status.MAX_ITER
    with pytest.raises(SolveError, match="max_iter"):
        sol.raise_for_status()
    with pytest.raises(SolveError):
        robmpc.solve(qp2, "osqp", max_iter=1, check=True)


def _hard_qp():
    rng = np.random.default_rng(0)
    n, m = 10, 15
    M = rng.standard_normal((n, n))
    A = rng.standard_normal((m, n))
    return M @ M.T, rng.standard_normal(n), A, -0.1 * np.ones(m), 0.1 * np.ones(m)


# -- statuses never raise by default ------------------------------------------------------


@pytest.mark.parametrize("name", ["clarabel", "osqp", "piqp", "daqp"])
def test_infeasible_returns_status_and_check_raises(infeasible, name):
    sol = robmpc.solve(infeasible, name)
    assert (sol.status.is_infeasible and sol.x is None) or sol.status.is_infeasible
    with pytest.raises(InfeasibleError) as info:
        sol.raise_for_status()
    assert info.value.status.is_infeasible
    with pytest.raises(InfeasibleError):
        robmpc.solve(infeasible, name, check=True)
    with pytest.raises(InfeasibleError):
        Solver(infeasible, name).solve(check=True)


def test_residuals_need_a_primal_point(infeasible):
    sol = robmpc.solve(infeasible, "clarabel")
    if sol.x is None:
        with pytest.raises(SolveError, match="no primal solution"):
            sol.primal_residual()


def test_successful_solution_raise_for_status_returns_self(qp):
    sol = robmpc.solve(qp, "osqp")
    assert sol.raise_for_status() is sol
    assert "osqp" in repr(sol)


# -- hot-path input checks -------------------------------------------------------------------


def test_update_shapes_are_checked(qp):
    s = Solver(qp, "osqp")
    with pytest.raises(DimensionError, match="q must have shape"):
        s.solve(q=np.zeros(3))
    with pytest.raises(DimensionError, match="Ax must have shape"):
        s.solve(Ax=np.zeros(5))
    with pytest.raises(DimensionError, match="P must have shape"):
        s.solve(P=np.eye(3))
    with pytest.raises(ValidationError, match="P or Px"):
        s.solve(P=np.eye(2), Px=np.ones(2))
    # the solver still works after the errors
    assert s.solve(q=[0.5, 0.5]).status.is_success


def _ball_socp() -> SOCP:
    """min 1/2||x||^2 + (1, 1)'x  s.t.  ||x|| <= 0.5 (active: x = -0.5 (1, 1)/sqrt 2)."""
    cone = SecondOrderCone(np.vstack([np.zeros(2), np.eye(2)]), [0.5, 0.0, 0.0])
    return SOCP(np.eye(2), [1.0, 1.0], cones=[cone])


@pytest.mark.parametrize("name", ["clarabel", "cvxpy:CLARABEL"])
def test_cone_update_lengths_are_checked_and_leave_the_data(name):
    prog = _ball_socp()
    s = Solver(prog, name)
    x0 = s.solve().x
    np.testing.assert_allclose(x0, -0.5 / np.sqrt(2) * np.ones(2), atol=1e-5)
    with pytest.raises(DimensionError, match="Gx must have shape \\(2,\\)"):
        s.solve(Gx=np.ones(3))
    with pytest.raises(DimensionError, match="g must have shape \\(3,\\)"):
        s.solve(g=np.ones(2))
    with pytest.raises(DimensionError, match="g must have shape"):  # Gx fine, g not: neither
        s.solve(Gx=[2.0, 2.0], g=np.ones(4))
    # nothing was loaded by the failed calls: same answer, same cone data
    sol = s.solve()
    np.testing.assert_allclose(sol.x, x0, atol=1e-7)
    np.testing.assert_array_equal(s.current_program().cone_values()[0], [1.0, 1.0])
    # a valid update: ||2 x|| <= 0.5 is ||x|| <= 0.25
    np.testing.assert_allclose(s.solve(Gx=[2.0, 2.0]).x, -0.25 / np.sqrt(2) * np.ones(2), atol=1e-5)


def test_cone_update_of_a_program_without_cones_is_an_error(qp):
    s = Solver(qp, "clarabel")
    with pytest.raises(ValidationError, match="no cones"):
        s.solve(Gx=np.ones(1))
    with pytest.raises(ValidationError, match="no cones"):
        s.update(g=np.ones(1))
    with pytest.raises(ValidationError, match="no cone blocks"):
        SOCP(qp.P, qp.q, qp.A, qp.l, qp.u).with_cone_values(g=[1.0])
    assert s.solve().status.is_success


def test_with_cone_values_checks_lengths_and_values():
    prog = _ball_socp()
    with pytest.raises(DimensionError, match="Gx must have shape"):
        prog.with_cone_values(Gx=[1.0])
    with pytest.raises(DimensionError, match="g contains NaN"):
        prog.with_cone_values(g=[np.nan, 0.0, 0.0])
    new = prog.with_cone_values(g=[0.25, 0.0, 0.0])
    assert new.cones[0].g[0] == 0.25 and prog.cones[0].g[0] == 0.5  # a copy


# -- limits ------------------------------------------------------------------------------------


def _big_qp():
    rng = np.random.default_rng(1)
    n, m = 120, 180
    M = rng.standard_normal((n, n))
    A = rng.standard_normal((m, n))
    return QP(M @ M.T, rng.standard_normal(n), A, -0.01 * np.ones(m), 0.01 * np.ones(m))


@pytest.mark.parametrize("name", ["clarabel", "osqp", "daqp", "piqp", "proxqp"])
def test_iteration_limit_maps_to_max_iter(name):
    if name not in robmpc.available_solvers(qpsolvers=False, cvxpy=False):
        pytest.skip(f"{name} not installed")
    sol = robmpc.solve(_big_qp(), name, max_iter=2)
    assert sol.status is Status.MAX_ITER, sol
    assert sol.status.is_limit and not sol.status.is_success


@pytest.mark.parametrize("name", ["clarabel", "osqp", "daqp"])
def test_time_limit_maps_to_time_limit(name):
    sol = robmpc.solve(_big_qp(), name, time_limit=1e-7)
    assert sol.status is Status.TIME_LIMIT, sol
    assert robmpc.backends.backend_capabilities(name).time_limit


def test_new_P_pattern_with_raw_A_data_applies_both() -> None:
    """Regression: Solver.solve(P=<new pattern>, Ax=...) used to drop Ax after the rebuild."""
    import scipy.sparse as sp

    import robmpc

    P0 = sp.csc_matrix(np.diag([1.0, 1.0]))
    A0 = sp.csc_matrix(np.array([[1.0, 1.0]]))
    qp = robmpc.QP(P0, np.array([-1.0, -1.0]), A0, np.array([-np.inf]), np.array([1.0]))
    solver = robmpc.Solver(qp, "clarabel")
    solver.solve()
    P1 = sp.csc_matrix(np.array([[2.0, 0.5], [0.5, 1.0]]))  # new off-diagonal nonzeros
    Ax = np.array([1.0, 3.0])  # A = [1, 3], same pattern as A0
    sol = solver.solve(P=P1, Ax=Ax)
    fresh = robmpc.solve(
        robmpc.QP(P1, qp.q, sp.csc_matrix(np.array([[1.0, 3.0]])), qp.l, qp.u), "clarabel"
    )
    assert sol.status.is_success and fresh.status.is_success
    assert np.allclose(sol.x, fresh.x, atol=1e-6)
    assert abs(sol.x @ np.array([1.0, 3.0])) <= 1.0 + 1e-6
