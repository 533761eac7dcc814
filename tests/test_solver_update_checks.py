"""Solver.solve / Solver.update: the update arrays are checked (shape, numbers, NaN; inf only
in the bounds) on every backend, a rejected update loads nothing, and the inlined hot path
(vectors and matrix values) gives the same solution as the general update path."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from robmpc import QP, Solver, available_solvers
from robmpc.exceptions import DimensionError

NATIVE = [s for s in ("clarabel", "osqp", "daqp", "piqp", "proxqp") if s in available_solvers()]


def _qp() -> QP:
    P = sp.csc_matrix(np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.5]]))
    A = sp.csc_matrix(np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 1.0], [0, 2.0, -1.0]]))
    return QP(P, np.array([1.0, -1.0, 0.5]), A, np.array([-1.0, -1.0, -2.0, 0.0]), np.ones(4))


BAD = [
    ("l", "l", [np.nan, -1.0, -2.0, 0.0], "l contains NaN"),
    ("u", "u", [1.0, 1.0, np.nan, 1.0], "u contains NaN"),
    ("q NaN", "q", [0.0, np.nan, 0.0], "q contains NaN or inf"),
    ("q inf", "q", [0.0, np.inf, 0.0], "q contains NaN or inf"),
    ("Ax", "Ax", [1.0, np.nan, 1.0, 1.0, 2.0, 1.0, -1.0], "Ax contains NaN or inf"),
    ("Px", "Px", [2.0, 0.5, 0.5, np.inf, 1.5], "Px contains NaN or inf"),
    ("shape", "u", np.ones(5), r"u must have shape \(4,\)"),
    ("text", "q", "abc", "q must be a numeric vector"),
]


@pytest.mark.parametrize("solver", NATIVE)
@pytest.mark.parametrize(("case", "key", "value", "match"), BAD, ids=[b[0] for b in BAD])
def test_bad_update_raises_and_loads_nothing(
    solver: str, case: str, key: str, value: object, match: str
) -> None:
    prog = _qp()
    s = Solver(prog, solver, preset="high")
    before = s.solve()
    assert before.x is not None
    # a valid array next to the bad one
    good = {"q": np.array([-1.0, 0.5, 0.25])} if key != "q" else {"u": prog.u + 1.0}
    for call in (s.solve, s.update):
        with pytest.raises(DimensionError, match=match):
            call(**good, **{key: value})  # type: ignore[operator]
    # nothing of the rejected call was loaded (not even the valid array next to the bad one)
    cur = s.current_program()
    np.testing.assert_array_equal(cur.q, prog.q)
    np.testing.assert_array_equal(cur.l, prog.l)
    np.testing.assert_array_equal(cur.u, prog.u)
    np.testing.assert_array_equal(cur.P.data, prog.P.data)
    np.testing.assert_array_equal(cur.A.data, prog.A.data)
    again = s.solve()
    assert again.x is not None
    np.testing.assert_allclose(again.x, before.x, atol=1e-6)


@pytest.mark.parametrize("solver", NATIVE)
def test_infinite_bounds_are_accepted(solver: str) -> None:
    prog = _qp()
    s = Solver(prog, solver, preset="high")
    l = prog.l.copy()
    l[3] = -np.inf
    sol = s.solve(l=l, u=np.r_[prog.u[:3], np.inf])
    assert sol.status.is_success and sol.x is not None
    np.testing.assert_array_equal(s.current_program().u, np.r_[prog.u[:3], np.inf])


@pytest.mark.parametrize("solver", NATIVE)
def test_hot_path_matches_general_update(solver: str) -> None:
    """solve(q, l, u, Ax) (inlined) equals update(...) through the general path + solve()."""
    prog = _qp()
    rng = np.random.default_rng(3)
    a, b = Solver(prog, solver, preset="high"), Solver(prog, solver, preset="high")
    for _ in range(4):
        q = prog.q + rng.standard_normal(3)
        Ax = prog.A.data * rng.uniform(0.8, 1.2, prog.A.nnz)
        u = prog.u + rng.uniform(0, 0.5, 4)
        # the hot path, with lists for q and u (converted and copied)
        sa = a.solve(q=list(q), l=prog.l, u=list(u), Ax=Ax)
        # the general path: A given as a matrix of the same pattern
        A = sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape)
        sb = b.solve(q=q, l=prog.l, u=u, A=A)
        assert sa.status.is_success and sb.status.is_success
        assert sa.x is not None and sb.x is not None
        np.testing.assert_allclose(sa.x, sb.x, atol=1e-6)
        np.testing.assert_array_equal(a.current_program().A.data, Ax)
        np.testing.assert_array_equal(a.current_program().q, q)
        # KKT stationarity of the loaded program (robmpc's sign convention)
        cur = a.current_program()
        assert sa.y is not None
        r = cur.P @ sa.x + cur.q + cur.A.T @ sa.y
        assert np.abs(r).max() <= 1e-5


def test_update_arrays_are_copied() -> None:
    prog = _qp()
    s = Solver(prog, "clarabel")
    q = np.array([-1.0, 0.5, 0.25])
    Ax = prog.A.data.copy()
    sol = s.solve(q=q, Ax=Ax)
    q[:] = 100.0
    Ax[:] = 7.0
    np.testing.assert_array_equal(s.current_program().q, [-1.0, 0.5, 0.25])
    np.testing.assert_array_equal(sol.program.A.data, prog.A.data)
