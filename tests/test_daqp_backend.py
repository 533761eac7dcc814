"""DAQP backend: single-entry rows as DAQP simple bounds, the sparse ``Ax -> A R^-1`` map.

Oracle: Clarabel at the "high" preset (an interior-point solver that sees every row as a
general row). The random QPs have a unique primal-dual solution (strictly convex, generic
data, no ties between the bounds of one variable), so x, objective and the duals per row are
compared, and KKT stationarity ``P x + q + A'y = 0`` with robmpc's signs is checked directly.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import robmpc
from robmpc import QP, Solver, Status

pytest.importorskip("daqp")
pytest.importorskip("clarabel")

TOL = 1e-7


def _hessian(rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    if kind == "diag":
        return np.diag(rng.uniform(0.5, 3.0, n))
    if kind == "block":  # diagonal plus dense blocks: some rows of R^-1 are not diagonal
        P = np.diag(rng.uniform(0.5, 3.0, n))
        for s in range(0, n - 2, 5):
            B = rng.standard_normal((3, 3))
            P[s : s + 3, s : s + 3] += B @ B.T
        return P
    if kind == "dense":
        B = rng.standard_normal((n, n))
        return B @ B.T / n + 0.5 * np.eye(n)
    if kind == "singular":  # positive semidefinite: DAQP keeps the original form
        B = rng.standard_normal((n, n // 2))
        return B @ B.T
    raise ValueError(kind)


def random_qp_point(
    seed: int, kind: str = "block", n: int = 12, general: int = 5
) -> tuple[QP, np.ndarray]:
    """Single-entry rows (coefficients of both signs, equalities, several per variable) mixed
    with general inequality and equality rows; feasible around a random point."""
    rng = np.random.default_rng(seed)
    P = _hessian(rng, n, kind)
    q = rng.standard_normal(n) * 3
    xf = rng.standard_normal(n)
    rows, lo, hi = [], [], []

    def add(a: np.ndarray, lval: float, uval: float) -> None:
        rows.append(a)
        lo.append(lval)
        hi.append(uval)

    for j in range(n):
        r = rng.uniform()
        a = np.zeros(n)
        c = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 3.0)
        a[j] = c
        v = float(c * xf[j])
        if r < 0.15:
            add(a, v, v)  # equality on one variable
        elif r < 0.25:
            continue  # free variable
        else:
            # box on c x_j with distinct ends, some one-sided
            lval = v - rng.uniform(0.05, 1.0) if rng.uniform() < 0.8 else -np.inf
            uval = v + rng.uniform(0.05, 1.0) if rng.uniform() < 0.8 else np.inf
            add(a, lval, uval)
            if rng.uniform() < 0.6:  # a second (and third) row on the same variable
                b = np.zeros(n)
                d = rng.choice([-1.0, 1.0]) * rng.uniform(0.3, 3.0)
                b[j] = d
                w = float(d * xf[j])
                if rng.uniform() < 0.5:
                    add(b, -np.inf, w + rng.uniform(0.05, 1.0))
                else:
                    add(b, w - rng.uniform(0.05, 1.0), np.inf)
                if rng.uniform() < 0.3:
                    e = np.zeros(n)
                    e[j] = 1.0
                    add(
                        e,
                        float(xf[j]) - rng.uniform(0.05, 1.0),
                        float(xf[j]) + rng.uniform(0.05, 1.0),
                    )
    for k in range(general):
        g = rng.standard_normal(n) * (rng.uniform(size=n) < 0.5)
        g[rng.integers(n, size=2)] = rng.standard_normal(2) + 2.0  # at least two entries
        v = float(g @ xf)
        if k % 3 == 0:
            add(g, v, v)
        else:
            add(g, v - rng.uniform(0.0, 0.5), v + rng.uniform(0.0, 0.5))
    perm = rng.permutation(len(rows))  # bound rows and general rows interleaved
    A = np.array(rows)[perm]
    prog = QP(sp.csc_matrix(P), q, sp.csc_matrix(A), np.array(lo)[perm], np.array(hi)[perm])
    return prog, xf


def random_qp(seed: int, kind: str = "block", n: int = 12, general: int = 5) -> QP:
    return random_qp_point(seed, kind, n, general)[0]


def moved_bounds(
    prog: QP, xf: np.ndarray, Ax: np.ndarray, xnew: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds for the values Ax that keep each row's offsets from the feasible point, moved
    to ``xnew`` (equalities stay equalities, the QP stays feasible)."""
    v0 = prog.A @ xf
    A = sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape)
    v = A @ xnew
    return v - (v0 - prog.l), v + (prog.u - v0)


def _oracle(prog: QP) -> robmpc.Solution:
    ref = robmpc.solve(prog, "clarabel", eps_abs=1e-11, eps_rel=1e-11)
    assert ref.status == Status.OPTIMAL
    return ref


def _check(sol: robmpc.Solution, prog: QP, ref: robmpc.Solution | None = None) -> None:
    assert sol.status == Status.OPTIMAL, sol.raw_status
    x, y = sol.x, sol.y
    assert x is not None and y is not None
    P, A = prog.P.toarray(), prog.A.toarray()
    scale = 1.0 + np.abs(prog.q).max()
    # stationarity with robmpc's convention, primal feasibility, dual signs
    assert np.abs(P @ x + prog.q + A.T @ y).max() <= 1e-8 * scale
    Ax = A @ x
    assert np.all(Ax <= prog.u + 1e-8) and np.all(Ax >= prog.l - 1e-8)
    eq = prog.l == prog.u
    up = ~eq & (y > 1e-9)
    lo = ~eq & (y < -1e-9)
    assert np.allclose(Ax[up], prog.u[up], atol=1e-7)
    assert np.allclose(Ax[lo], prog.l[lo], atol=1e-7)
    assert abs(sol.objective - prog.objective(x)) <= 1e-9 * (1 + abs(sol.objective))
    if ref is not None:
        assert ref.x is not None and ref.y is not None
        assert np.abs(x - ref.x).max() <= TOL * (1 + np.abs(ref.x).max())
        assert np.abs(y - ref.y).max() <= TOL * (1 + np.abs(ref.y).max())
        assert abs(sol.objective - ref.objective) <= TOL * (1 + abs(ref.objective))


def _backend(s: Solver):  # type: ignore[no-untyped-def]
    return s._backend


@pytest.mark.parametrize("kind", ["diag", "block", "dense", "singular"])
@pytest.mark.parametrize("seed", range(6))
def test_random_qp_matches_clarabel(kind: str, seed: int) -> None:
    prog = random_qp(seed, kind)
    s = Solver(prog, "daqp", preset="high")
    b = _backend(s)
    assert b._ms == 0  # A not changed yet: all rows general
    _check(s.solve(), prog)
    sol = s.solve(Ax=prog.A.data)  # an A update: bounds (z = R x form unless P is singular)
    assert (b._Ri is None) == (kind == "singular")
    if kind != "dense":  # dense R^-1: only the last variable can have a bound
        assert b._ms > 0
    _check(sol, prog, _oracle(prog))


@pytest.mark.parametrize("kind", ["diag", "block", "dense"])
@pytest.mark.parametrize("seed", range(5))
def test_update_sequence_equals_fresh_solves(kind: str, seed: int) -> None:
    """Ax / q / l / u updates (the z = R x form after the first Ax) equal fresh solves."""
    prog, xf = random_qp_point(100 + seed, kind)
    rng = np.random.default_rng(seed)
    s = Solver(prog, "daqp", preset="high")
    cur = prog
    for k in range(6):
        Ax = prog.A.data * rng.uniform(0.7, 1.3, prog.A.nnz)
        if k == 3:
            Ax = -Ax  # every coefficient changes sign (bounds swap ends)
        q = prog.q + 0.5 * rng.standard_normal(prog.n)
        l, u = moved_bounds(prog, xf, Ax, xf + 0.2 * rng.standard_normal(prog.n))
        A = sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape)
        cur = QP(prog.P, q, A, l, u)
        sol = s.solve(q=q, l=l, u=u, Ax=Ax)
        b = _backend(s)
        if kind == "diag":
            assert b._Ri is not None and b._mg == 5  # all single-entry rows are bounds
        elif kind == "block":
            assert b._Ri is not None and 5 < b._mg < prog.m
        ref = _oracle(cur)
        _check(sol, cur, ref)
        fresh = robmpc.solve(cur, "daqp", preset="high")
        assert sol.x is not None and sol.y is not None
        assert fresh.x is not None and fresh.y is not None
        assert np.abs(sol.x - fresh.x).max() <= 1e-8 * (1 + np.abs(fresh.x).max())
        assert np.abs(sol.y - fresh.y).max() <= 1e-8 * (1 + np.abs(fresh.y).max())
        # vector-only re-solve from the loaded A
        q2 = q + 0.1 * rng.standard_normal(prog.n)
        sol2 = s.solve(q=q2)
        cur2 = QP(prog.P, q2, A, l, u)
        _check(sol2, cur2, _oracle(cur2))


def test_warm_start_explicit_and_cold() -> None:
    prog = random_qp(7, "block", n=20, general=8)
    s = Solver(prog, "daqp", preset="high")
    Ax = prog.A.data * 1.1
    first = s.solve(Ax=Ax)
    A = sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape)
    cur = QP(prog.P, prog.q, A, prog.l, prog.u)
    ref = _oracle(cur)
    for ws in (True, False, first, (first.x, first.y)):
        sol = s.solve(warm_start=ws)
        _check(sol, cur, ref)
    # the working set from the duals: re-solving from the optimal duals takes few iterations
    cold = s.solve(warm_start=False)
    warm = s.solve(warm_start=(None, first.y))
    assert warm.iterations <= max(1, cold.iterations // 2)


def test_bound_coefficient_becoming_zero_repartitions() -> None:
    prog = random_qp(3, "diag")
    s = Solver(prog, "daqp", preset="high")
    s.solve(Ax=prog.A.data)  # bounds are used from the first A update on
    b = _backend(s)
    rows = b._b_row.copy()
    Ax = prog.A.data.copy()
    Ax[b._b_ent[0]] = 0.0  # that row is now 0 x in [l, u]: must contain 0
    r = rows[0]
    l, u = prog.l.copy(), prog.u.copy()
    l[r], u[r] = min(l[r], -1.0), max(u[r], 1.0)
    sol = s.solve(Ax=Ax, l=l, u=u)
    A = sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape)
    cur = QP(prog.P, prog.q, A, l, u)
    _check(sol, cur, _oracle(cur))
    assert r in b._G  # now a general row
    # and back to a nonzero coefficient
    sol = s.solve(Ax=prog.A.data, l=prog.l, u=prog.u)
    _check(sol, prog, _oracle(prog))


def test_px_update_and_new_pattern() -> None:
    prog = random_qp(11, "block")
    s = Solver(prog, "daqp", preset="high")
    s.solve(Ax=prog.A.data * 0.9)
    A = sp.csc_matrix((prog.A.data * 0.9, prog.A.indices, prog.A.indptr), shape=prog.A.shape)
    P2 = prog.P.copy()
    P2.data = P2.data * 1.5
    sol = s.solve(Px=P2.data)
    cur = QP(P2, prog.q, A, prog.l, prog.u)
    _check(sol, cur, _oracle(cur))
    # a new P pattern (dense) -> new setup: rows of R^-1 are no longer diagonal
    rng = np.random.default_rng(0)
    B = rng.standard_normal((prog.n, prog.n))
    P3 = B @ B.T / prog.n + np.eye(prog.n)
    sol = s.solve(P=P3)
    cur = QP(sp.csc_matrix(P3), prog.q, A, prog.l, prog.u)
    _check(sol, cur, _oracle(cur))
    sol = s.solve(Ax=prog.A.data)
    cur = QP(sp.csc_matrix(P3), prog.q, prog.A, prog.l, prog.u)
    _check(sol, cur, _oracle(cur))
    # a singular P: the original form (bounds on x directly)
    sol = s.solve(P=np.zeros((prog.n, prog.n)) + np.diag(np.r_[np.ones(prog.n - 1), 0.0]))
    ref = robmpc.solve(s.current_program(), "clarabel", preset="high")
    if ref.status == Status.OPTIMAL:
        assert sol.status == Status.OPTIMAL
        assert abs(sol.objective - ref.objective) <= 1e-6 * (1 + abs(ref.objective))


def _box_program(n: int = 4) -> tuple[np.ndarray, np.ndarray]:
    P = np.diag(np.arange(1.0, n + 1))
    q = np.arange(n) - 2.0
    return P, q


def test_all_rows_single_entry() -> None:
    P, q = _box_program()
    A = np.vstack([np.diag([2.0, -1.0, 0.5, 1.0]), -np.eye(4)])
    l = np.r_[-1.0, -0.2, -0.1, 0.3, -np.inf * np.ones(4)]
    u = np.r_[1.0, 0.2, 0.1, 0.3, 0.05, 0.4, 3.0, np.inf]
    prog = QP(P, q, A, l, u)
    s = Solver(prog, "daqp", preset="high")
    _check(s.solve(), prog, _oracle(prog))
    Ax = prog.A.data * 1.2
    sol = s.solve(Ax=Ax, u=u + 0.1)
    cur = QP(P, q, sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=(8, 4)), l, u + 0.1)
    assert _backend(s)._mg == 0 and _backend(s)._Ri is not None
    _check(sol, cur, _oracle(cur))


def test_no_single_entry_rows_and_no_rows() -> None:
    P, q = _box_program()
    A = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 1.0, -1.0, 2.0]])
    prog = QP(P, q, A, np.array([-0.5, 0.1]), np.array([0.5, 0.1]))
    s = Solver(prog, "daqp", preset="high")
    assert _backend(s)._ms == 0
    _check(s.solve(), prog, _oracle(prog))
    sol = s.solve(Ax=prog.A.data * 2)
    cur = QP(P, q, A * 2, prog.l, prog.u)
    _check(sol, cur, _oracle(cur))
    free = QP(P, q)
    s = Solver(free, "daqp")
    sol = s.solve()
    assert sol.status == Status.OPTIMAL and sol.y is not None and sol.y.size == 0
    assert sol.x is not None and np.allclose(sol.x, -q / np.diag(P))
    sol = s.solve(q=2 * q)
    assert sol.x is not None and np.allclose(sol.x, -2 * q / np.diag(P))


def test_infeasible_bounds_on_one_variable() -> None:
    P, q = _box_program()
    # x0 <= 1 (row 0) and -2 x0 <= -4 (x0 >= 2, row 1): infeasible, both single-entry rows
    A = np.array([[1.0, 0, 0, 0], [-2.0, 0, 0, 0], [1.0, 1.0, 1.0, 1.0]])
    prog = QP(P, q, A, np.array([-np.inf, -np.inf, -1.0]), np.array([1.0, -4.0, 1.0]))
    s = Solver(prog, "daqp")
    assert s.solve().status == Status.INFEASIBLE  # general rows: DAQP's own status
    assert s.solve(Ax=prog.A.data * 1.0).status == Status.INFEASIBLE  # bounds, z = R x form
    assert _backend(s)._dups
    ok = s.solve(u=np.array([1.0, -1.0, 1.0]))  # x0 in [0.5, 1]: feasible again
    cur = QP(P, q, A, prog.l, np.array([1.0, -1.0, 1.0]))
    _check(ok, cur, _oracle(cur))
    # an equality row against a bound on the same variable
    A2 = np.array([[1.0, 0, 0, 0], [3.0, 0, 0, 0]])
    bad = QP(P, q, A2, np.array([2.0, -np.inf]), np.array([2.0, 3.0]))
    assert robmpc.solve(bad, "daqp").status == Status.INFEASIBLE
    s = Solver(bad, "daqp")
    assert s.solve(Ax=bad.A.data).status == Status.INFEASIBLE
    good = QP(P, q, A2, np.array([0.5, -np.inf]), np.array([0.5, 3.0]))
    _check(robmpc.solve(good, "daqp", preset="high"), good, _oracle(good))


def test_unbounded_status_unchanged() -> None:
    P = np.diag([1.0, 0.0])
    A = np.array([[1.0, 0.0], [2.0, 0.0]])
    prog = QP(P, np.array([0.0, -1.0]), A, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    assert robmpc.solve(prog, "daqp").status == Status.UNBOUNDED


def test_sl_mpc_qp_partition() -> None:
    """The successive-linearization CSTR QP: bounds as simple bounds, few general rows."""
    from robmpc.controllers.nonlinear import SuccessiveLinearizationMPC
    from robmpc.systems.cstr import cstr

    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    ocp = robmpc.OCP(
        sysc.model,
        10,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    ctrl = SuccessiveLinearizationMPC(ocp, "daqp", eps_abs=1e-9)
    ref = SuccessiveLinearizationMPC(ocp, "clarabel", eps_abs=1e-9, eps_rel=1e-9)
    x0 = sysc.to_scaled_state((0.3, 335.0))
    a, r = ctrl.step(x0), ref.step(x0)
    assert a.success and r.success
    assert np.abs(a.u - r.u).max() <= 1e-6
    b = _backend(ctrl.solver)
    prog = ctrl.solver.program
    nrows_dyn = np.count_nonzero(np.bincount(prog.A.indices, minlength=prog.m) > 1)
    # dynamics rows plus the bound rows of the one terminal variable with a non-diagonal row
    assert b._Ri is not None and b._mg <= nrows_dyn + 2


def test_tied_bound_rows_share_the_multiplier() -> None:
    """Two rows at the same finite end of one variable share the bound's multiplier equally
    (``y_r c_r`` equal, KKT holds); with distinct ends the duals are unique (vs Clarabel)."""
    P = np.diag([1.0, 2.0, 1.0])
    q = np.array([-5.0, 3.0, 0.5])
    # x0 in [-1, 1] and 2 x0 in [-3, 2] (the same upper end), x1 >= -0.5 and 3 x1 <= 6, one
    # general row
    A = np.array([[1.0, 0, 0], [2.0, 0, 0], [0, -1.0, 0], [0, 3.0, 0], [1.0, 1.0, 1.0]])
    l = np.array([-1.0, -3.0, -np.inf, -np.inf, -2.0])
    u = np.array([1.0, 2.0, 0.5, 6.0, 2.0])
    prog = QP(P, q, A, l, u)
    s = Solver(prog, "daqp", preset="high")
    sol = s.solve(Ax=prog.A.data)  # bounds from the first A update on
    b = _backend(s)
    assert b._pair and b._tie and b._ms == 2
    _check(sol, prog)
    assert sol.x is not None and sol.y is not None
    np.testing.assert_allclose(sol.x, [1.0, -0.5, -0.5], atol=1e-9)
    # mu = 4 on x0 <= 1, split equally: y_0 * 1 = y_1 * 2 = 2
    np.testing.assert_allclose(sol.y[:2], [2.0, 1.0], atol=1e-9)
    assert sol.y[2] > 0 and sol.y[3] == 0 and sol.y[4] == 0
    # 2 x0 <= 3: x0 <= 1 alone is active, the duals are unique
    u2 = u.copy()
    u2[1] = 3.0
    sol = s.solve(u=u2)
    assert not b._tie
    cur = QP(P, q, A, l, u2)
    _check(sol, cur, _oracle(cur))
    assert sol.y is not None and sol.y[1] == 0 and sol.y[0] > 0
    # and tied again, with new coefficients on the tied rows
    Ax = prog.A.data.copy()
    assert prog.A.indices[1] == 1
    Ax[1] = 4.0  # 4 x0 <= 2: ties with x0 <= 0.5
    u3 = u.copy()
    u3[0] = 0.5
    sol = s.solve(Ax=Ax, u=u3)
    assert b._tie
    cur = QP(P, q, sp.csc_matrix((Ax, prog.A.indices, prog.A.indptr), shape=A.shape), l, u3)
    _check(sol, cur)
    assert sol.y is not None and sol.x is not None
    np.testing.assert_allclose(sol.x[0], 0.5, atol=1e-9)
    np.testing.assert_allclose([sol.y[0] * 1.0, sol.y[1] * 4.0], [4.5 / 2, 4.5 / 2], atol=1e-9)


def test_pair_duals_equal_the_general_mapping() -> None:
    """At most two bound rows per variable, no ties: the per-row duals (lam[src] * factor)
    are the same numbers as the general mapping (multiplier to the rows at the active end)."""
    checked = 0
    for seed in range(40):
        for kind in ("diag", "block"):
            prog, xf = random_qp_point(200 + seed, kind)
            s = Solver(prog, "daqp", preset="high")
            rng = np.random.default_rng(seed)
            Ax = prog.A.data * rng.uniform(0.8, 1.2, prog.A.nnz)
            l, u = moved_bounds(prog, xf, Ax, xf + 0.3 * rng.standard_normal(prog.n))
            sol = s.solve(Ax=Ax, l=l, u=u)
            b = _backend(s)
            if not (b._pair and not b._tie) or sol.status != Status.OPTIMAL:
                continue
            lam = sol.info["lam"]
            fast = b._duals(lam)
            b._tie = True  # force the general mapping
            general = b._duals(lam)
            np.testing.assert_array_equal(fast, general)
            assert np.count_nonzero(lam[: b._ms]) > 0  # some bound is active
            checked += 1
    assert checked >= 5


@pytest.mark.parametrize("kind", ["diag", "block", "dense"])
def test_partial_updates_reuse_nothing_stale(kind: str) -> None:
    """Updates that leave parts the same (the same q, the bound rows' l / u unchanged, new
    bound coefficients with the same l / u) equal fresh solves of the loaded program."""
    prog, xf = random_qp_point(300, kind)
    rng = np.random.default_rng(1)
    s = Solver(prog, "daqp", preset="high")
    b = _backend(s)
    Ax = prog.A.data * rng.uniform(0.8, 1.2, prog.A.nnz)
    l, u = moved_bounds(prog, xf, Ax, xf + 0.2 * rng.standard_normal(prog.n))
    s.solve(Ax=Ax, l=l, u=u)
    single = np.bincount(prog.A.indices, minlength=prog.m) == 1
    steps = []
    # 1. new general-row bounds only, the same q passed again
    l2, u2 = l.copy(), u.copy()
    l2[~single] -= 0.1
    u2[~single] += 0.1
    steps.append({"q": prog.q.copy(), "l": l2, "u": u2})
    # 2. new coefficients of the bound rows (same sign), l / u unchanged (may be infeasible:
    # then both solvers must say so)
    Ax3 = Ax.copy()
    Ax3[b._b_ent] *= 1.5
    steps.append({"Ax": Ax3})
    # 3. the old coefficients back (l / u unchanged), 4. a new q alone
    steps.append({"Ax": Ax})
    steps.append({"q": prog.q + 1.0})
    feasible = 0
    for kw in steps:
        sol = s.solve(**kw)
        cur = s.current_program()
        ref = robmpc.solve(cur, "clarabel", eps_abs=1e-11, eps_rel=1e-11)
        if ref.status == Status.INFEASIBLE:
            assert sol.status == Status.INFEASIBLE
            continue
        feasible += 1
        fresh = robmpc.solve(cur, "daqp", preset="high")
        _check(sol, cur, _oracle(cur))
        assert sol.x is not None and fresh.x is not None and sol.y is not None
        assert fresh.y is not None
        assert np.abs(sol.x - fresh.x).max() <= 1e-8 * (1 + np.abs(fresh.x).max())
        assert np.abs(sol.y - fresh.y).max() <= 1e-8 * (1 + np.abs(fresh.y).max())
    assert feasible >= 3


@pytest.mark.parametrize("case", ["identity_H_dense_rows", "large_dense"])
def test_large_and_permutation_maps_of_A(case: str) -> None:
    """The A -> A[G] R^-1 map in its other forms: one gather (R^-1 = I, dense rows, as for a
    condensed QP in Cholesky coordinates) and scipy's matvec (a large map); vs Clarabel."""
    rng = np.random.default_rng(5)
    if case == "identity_H_dense_rows":
        n, mg = 15, 25
        P = np.eye(n)
    else:
        n, mg = 30, 30
        B = rng.standard_normal((n, n))
        P = B @ B.T / n + 0.5 * np.eye(n)
    xf = rng.standard_normal(n)
    G = rng.standard_normal((mg, n))
    bounds = np.eye(n)[: n // 2]  # single-entry rows too
    A = np.vstack([G, bounds])
    v = A @ xf
    l = v - rng.uniform(0.0, 0.5, A.shape[0])
    u = v + rng.uniform(0.0, 0.5, A.shape[0])
    l[:3] = u[:3] = v[:3]  # some equalities
    prog = QP(P, rng.standard_normal(n) * 3, A, l, u)
    s = Solver(prog, "daqp", preset="high")
    for k in range(3):
        Ax = prog.A.data * rng.uniform(0.8, 1.2, prog.A.nnz)
        lk, uk = moved_bounds(prog, xf, Ax, xf + 0.1 * k * rng.standard_normal(n))
        sol = s.solve(Ax=Ax, l=lk, u=uk)
        b = _backend(s)
        if case == "identity_H_dense_rows":
            assert b._T_perm is not None
        else:
            assert b._T_perm is None and b._T_mat is not None
        cur = s.current_program()
        _check(sol, cur, _oracle(cur))
