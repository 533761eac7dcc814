"""Direct tests of robmpc.transcription.linearized (the successive-linearization QP).

The QP's constraint matrix is built once with a fixed sparsity pattern and only its values
change per linearization. These tests check that contract against independent constructions:
a dense numpy assembly of the same QP written out from the equations, a KKT solve by numpy,
and a freshly built QP solved by a different backend.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

import robmpc
from robmpc.exceptions import DimensionError
from robmpc.transcription import LinearizedQP, PatternBuilder

NX, NU, N = 2, 1, 4


def _jacobians(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    A = np.eye(NX)[None] + 0.3 * rng.normal(size=(N, NX, NX))
    B = rng.normal(size=(N, NX, NU))
    c = 0.1 * rng.normal(size=(N, NX))
    return A, B, c


def _weights() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    Q = np.diag([1.0, 0.5])
    R = np.array([[0.2]])
    P = np.array([[2.0, 0.3], [0.3, 1.5]])
    return Q, R, P


def _boxes() -> dict[str, np.ndarray]:
    F = np.vstack([np.eye(NX), -np.eye(NX)])
    G = np.array([[1.0], [-1.0]])
    return {"F": F, "f": np.full(4, 3.0), "G": G, "g": np.full(2, 0.4)}


def _dense_constraints(A: np.ndarray, B: np.ndarray, F: np.ndarray, G: np.ndarray) -> np.ndarray:
    """The constraint matrix written out from the equations, rows in the documented order:
    x_0; x_{k+1} - A_k x_k - B_k u_k; F x_k (k = 1..N); G u_k (k = 0..N-1)."""
    nX, nU = (N + 1) * NX, N * NU
    rows = []
    init = np.zeros((NX, nX + nU))
    init[:, :NX] = np.eye(NX)
    rows.append(init)
    for k in range(N):
        r = np.zeros((NX, nX + nU))
        r[:, (k + 1) * NX : (k + 2) * NX] = np.eye(NX)
        r[:, k * NX : (k + 1) * NX] = -A[k]
        r[:, nX + k * NU : nX + (k + 1) * NU] = -B[k]
        rows.append(r)
    for k in range(1, N + 1):
        r = np.zeros((F.shape[0], nX + nU))
        r[:, k * NX : (k + 1) * NX] = F
        rows.append(r)
    for k in range(N):
        r = np.zeros((G.shape[0], nX + nU))
        r[:, nX + k * NU : nX + (k + 1) * NU] = G
        rows.append(r)
    return np.vstack(rows)


# --------------------------------------------------------------------------------------------
# PatternBuilder
# --------------------------------------------------------------------------------------------
def test_pattern_builder_matches_dense_assembly_and_updates_in_place() -> None:
    b = PatternBuilder(5)
    r0 = b.add_rows(2)
    r1 = b.add_rows(3)
    C = np.array([[1.0, 0.0, 2.0], [0.0, 3.0, 0.0]])
    b.const(r0, 0, C)
    off = b.dynamic(r1, 2, (3, 3))
    assert (r0, r1, off) == (0, 2, 0)
    d1 = np.arange(1.0, 10.0)
    M = b.build(d1)
    dense = np.zeros((5, 5))
    dense[0:2, 0:3] = C
    dense[2:5, 2:5] = d1.reshape(3, 3)  # row-major, as documented
    np.testing.assert_array_equal(M.toarray(), dense)
    # new dynamic values: same pattern, data in the order of M.data
    d2 = -np.arange(9.0)  # includes a zero, which must stay an explicit entry
    data = b.data(d2)
    M2 = sp.csc_matrix((data, M.indices, M.indptr), shape=M.shape)
    dense[2:5, 2:5] = d2.reshape(3, 3)
    np.testing.assert_array_equal(M2.toarray(), dense)
    # constant zeros are dropped, every dynamic entry is kept
    assert M.nnz == 3 + 9


def test_pattern_builder_keep_zeros_and_errors() -> None:
    b = PatternBuilder(2)
    b.add_rows(2)
    b.const(0, 0, np.zeros((2, 2)), keep_zeros=True)
    M = b.build()
    assert M.nnz == 4 and not np.any(M.data)
    with pytest.raises(DimensionError):
        b.data(np.zeros(1))  # no dynamic block: zero values expected
    overlap = PatternBuilder(2)
    overlap.add_rows(1)
    overlap.const(0, 0, np.ones((1, 2)))
    overlap.dynamic(0, 1, (1, 1))
    with pytest.raises(DimensionError, match="overlapping"):
        overlap.build()


# --------------------------------------------------------------------------------------------
# LinearizedQP: the fixed pattern
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constraint_values_equal_a_fresh_assembly(seed: int) -> None:
    Q, R, P = _weights()
    box = _boxes()
    lqp = LinearizedQP(NX, NU, N, Q, R, P, **box)
    pattern = (lqp.qp.A.indices.copy(), lqp.qp.A.indptr.copy())
    for s in (seed, seed + 10):
        A, B, _ = _jacobians(s)
        data = lqp.constraint_values(A, B)
        assert data.shape == lqp.qp.A.data.shape
        M = sp.csc_matrix((data, *pattern), shape=lqp.qp.A.shape)
        np.testing.assert_allclose(
            M.toarray(), _dense_constraints(A, B, box["F"], box["G"]), rtol=0, atol=1e-15
        )
    # the pattern of the program is untouched by the updates
    np.testing.assert_array_equal(lqp.qp.A.indices, pattern[0])
    np.testing.assert_array_equal(lqp.qp.A.indptr, pattern[1])
    assert (lqp.n, lqp.m) == ((N + 1) * NX + N * NU, NX + N * NX + N * 4 + N * 2)


def test_bounds_and_hessian_follow_the_equations() -> None:
    Q, R, P = _weights()
    box = _boxes()
    mx = np.full((N + 1, 4), 0.25)
    lqp = LinearizedQP(NX, NU, N, Q, R, P, state_margins=mx, **box)
    _, _, c = _jacobians(3)
    x0 = np.array([0.5, -0.2])
    lo, up = lqp.bounds(x0, c)
    np.testing.assert_array_equal(lo[:NX], x0)
    np.testing.assert_array_equal(up[:NX], x0)
    np.testing.assert_array_equal(lo[NX : NX + N * NX], c.reshape(-1))
    np.testing.assert_array_equal(up[NX : NX + N * NX], c.reshape(-1))
    state = slice(NX + N * NX, NX + N * NX + 4 * N)
    np.testing.assert_allclose(up[state], 3.0 - 0.25)  # f - margin
    assert np.all(np.isneginf(lo[state]))
    H = 2.0 * sp.block_diag([Q] * N + [P] + [R for _ in range(N)]).toarray()
    np.testing.assert_array_equal(lqp.H.toarray(), H)


def test_objective_is_the_tracking_cost_up_to_a_constant() -> None:
    Q, R, P = _weights()
    lqp = LinearizedQP(NX, NU, N, Q, R, P)
    rng = np.random.default_rng(4)
    xr, ur = rng.normal(size=(N + 1, NX)), rng.normal(size=(N, NU))
    q = lqp.cost_vector(xr, ur)

    def cost(X: np.ndarray, U: np.ndarray) -> float:
        J = sum((X[k] - xr[k]) @ Q @ (X[k] - xr[k]) for k in range(N))
        J += sum((U[k] - ur[k]) @ R @ (U[k] - ur[k]) for k in range(N))
        return float(J + (X[N] - xr[N]) @ P @ (X[N] - xr[N]))

    consts = []
    for _ in range(3):
        X, U = rng.normal(size=(N + 1, NX)), rng.normal(size=(N, NU))
        y = lqp.pack(X, U)
        J, g = lqp.objective(y, q)
        np.testing.assert_allclose(g, lqp.H @ y + q)
        consts.append(cost(X, U) - J)
    np.testing.assert_allclose(consts, consts[0], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# LinearizedQP: solutions
# --------------------------------------------------------------------------------------------
def _solve_kkt(H: np.ndarray, q: np.ndarray, E: np.ndarray, e: np.ndarray) -> np.ndarray:
    n, m = H.shape[0], E.shape[0]
    K = np.block([[H, E.T], [E, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-q, e]))[:n]


def test_equality_qp_matches_a_kkt_solve_after_an_update() -> None:
    """No inequality rows: the QP is the KKT system of the dynamics; values updated in the
    solver give numpy's solution of the fresh system."""
    Q, R, P = _weights()
    lqp = LinearizedQP(NX, NU, N, Q, R, P)
    x0 = np.array([1.0, -0.5])
    xr, ur = np.zeros((N + 1, NX)), np.zeros((N, NU))
    q = lqp.cost_vector(xr, ur)
    solver = robmpc.Solver(lqp.qp, "clarabel", preset="high")
    for seed in (5, 6):  # the second solve is a pure value update of the first solver
        A, B, c = _jacobians(seed)
        lo, up = lqp.bounds(x0, c)
        sol = solver.solve(q=q, l=lo, u=up, Ax=lqp.constraint_values(A, B))
        assert sol.status.is_success
        E = _dense_constraints(A, B, np.zeros((0, NX)), np.zeros((0, NU)))
        y_ref = _solve_kkt(lqp.H.toarray(), q, E, lo)
        np.testing.assert_allclose(sol.x, y_ref, atol=1e-6)
        X, U = lqp.unpack(sol.x)
        np.testing.assert_allclose(X[0], x0, atol=1e-7)
        for k in range(N):  # the states follow the linearized dynamics
            np.testing.assert_allclose(X[k + 1], A[k] @ X[k] + B[k] @ U[k] + c[k], atol=1e-6)
        assert np.max(lqp.violations(sol.x, x0, X[1:])) < 1e-6


def test_updated_values_give_the_solution_of_a_fresh_qp_by_another_solver() -> None:
    Q, R, P = _weights()
    box = _boxes()
    lqp = LinearizedQP(NX, NU, N, Q, R, P, **box)
    x0 = np.array([2.0, 1.0])
    q = lqp.cost_vector(np.zeros((N + 1, NX)), np.zeros((N, NU)))
    solver = robmpc.Solver(lqp.qp, "osqp", preset="high")
    active = 0
    for seed in (7, 8, 9):
        A, B, c = _jacobians(seed)
        lo, up = lqp.bounds(x0, c)
        sol = solver.solve(q=q, l=lo, u=up, Ax=lqp.constraint_values(A, B))
        fresh = robmpc.QP(lqp.H.toarray(), q, _dense_constraints(A, B, box["F"], box["G"]), lo, up)
        ref = robmpc.solve(fresh, "daqp")
        assert sol.status.is_success and ref.status.is_success
        np.testing.assert_allclose(sol.x, ref.x, atol=1e-4)
        _, U = lqp.unpack(ref.x)
        active += int(np.any(np.abs(U) > 0.4 - 1e-6))
        assert lqp.inequality_violation(ref.x) < 1e-8
    assert active > 0  # the input bound is active in at least one problem (not a free QP)


def test_inequality_violation_is_the_l1_excess() -> None:
    Q, R, P = _weights()
    box = _boxes()
    lqp = LinearizedQP(NX, NU, N, Q, R, P, **box)
    X = np.zeros((N + 1, NX))
    U = np.zeros((N, NU))
    X[2] = [3.5, 0.0]  # x_2 above its bound 3 by 0.5
    U[1] = [-0.9]  # u_1 below -0.4 by 0.5
    y = lqp.pack(X, U)
    assert lqp.inequality_violation(y) == pytest.approx(1.0)
    v = lqp.violations(y, np.zeros(NX), X[1:])  # the dynamics "hold": Fv = X[1:]
    assert v[: NX + N * NX].max() == 0.0
    assert v.sum() == pytest.approx(1.0)


def test_scaled_program_has_the_same_physical_solution() -> None:
    Q, R, P = _weights()
    box = _boxes()
    A, B, c = _jacobians(11)
    x0 = np.array([1.5, -1.0])
    xr, ur = np.zeros((N + 1, NX)), np.zeros((N, NU))
    solutions = []
    for scaling in (
        {},
        {"x_scale": np.array([2.0, 0.5]), "u_scale": np.array([0.4])},
        {
            "x_scale": np.array([2.0, 0.5]),
            "u_scale": np.array([0.4]),
            "x_offset": np.array([0.3, -0.1]),
            "u_offset": np.array([0.05]),
        },
    ):
        lqp = LinearizedQP(NX, NU, N, Q, R, P, **box, **scaling)
        lo, up = lqp.bounds(x0, c, A, B)
        Ax = lqp.constraint_values(A, B)
        qp = robmpc.QP(
            lqp.H,
            lqp.cost_vector(xr, ur),
            sp.csc_matrix((Ax, lqp.qp.A.indices, lqp.qp.A.indptr)),
            lo,
            up,
        )
        sol = robmpc.solve(qp, "daqp")
        assert sol.status.is_success
        X, U = lqp.unpack(sol.x)
        np.testing.assert_allclose(lqp.unpack(lqp.pack(X, U))[0], X, atol=1e-12)
        solutions.append(np.concatenate([X.reshape(-1), U.reshape(-1)]))
    np.testing.assert_allclose(solutions[1], solutions[0], atol=1e-7)
    np.testing.assert_allclose(solutions[2], solutions[0], atol=1e-7)


def test_bounds_with_offsets_need_the_jacobians() -> None:
    Q, R, P = _weights()
    lqp = LinearizedQP(NX, NU, N, Q, R, P, x_offset=np.array([0.1, 0.0]))
    _, _, c = _jacobians(0)
    with pytest.raises(DimensionError):
        lqp.bounds(np.zeros(NX), c)


_SCALINGS: tuple[dict[str, Any], ...] = (
    {},
    {"x_scale": np.array([2.0, 0.5]), "u_scale": np.array([0.4])},
    {
        "x_scale": np.array([2.0, 0.5]),
        "u_scale": np.array([0.4]),
        "x_offset": np.array([0.3, -0.1]),
        "u_offset": np.array([0.05]),
    },
)


@pytest.mark.parametrize("scaling", _SCALINGS)
def test_load_holds_a_trajectory_of_the_linearized_dynamics(scaling: dict[str, Any]) -> None:
    """``load`` (the Jacobians scaled once): a trajectory simulated with the physical
    ``x_{k+1} = A_k x_k + B_k u_k + c_k`` from ``x_0`` satisfies the loaded equality rows in
    the program's variables, and ``load`` equals ``constraint_values`` with ``bounds``."""
    Q, R, P = _weights()
    box: dict[str, Any] = dict(_boxes())
    lqp = LinearizedQP(NX, NU, N, Q, R, P, **box, **scaling)
    A, B, c = _jacobians(21)
    x0 = np.array([0.7, -0.4])
    U = np.random.default_rng(4).normal(size=(N, NU))
    X = np.empty((N + 1, NX))
    X[0] = x0
    for k in range(N):
        X[k + 1] = A[k] @ X[k] + B[k] @ U[k] + c[k]
    Ax, lo, up = lqp.load(x0, A, B, c)
    M = sp.csc_matrix((Ax, lqp.qp.A.indices, lqp.qp.A.indptr), shape=lqp.qp.A.shape)
    r = M @ lqp.pack(X, U)
    eq = slice(0, NX + N * NX)
    np.testing.assert_array_equal(lo[eq], up[eq])
    np.testing.assert_allclose(r[eq], lo[eq], rtol=0, atol=1e-12)
    # a trajectory that misses the dynamics by 0.1 in u_2 violates them
    U2 = U.copy()
    U2[2] += 0.1
    assert np.max(np.abs((M @ lqp.pack(X, U2))[eq] - lo[eq])) > 1e-3
    np.testing.assert_array_equal(Ax, lqp.constraint_values(A, B))
    for got, want in zip((lo, up), lqp.bounds(x0, c, A, B), strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("scaling", _SCALINGS)
def test_violations_with_the_unpacked_iterate(scaling: dict[str, Any]) -> None:
    """``violations(y, x0, F, XU)`` with ``XU = unpack(y)`` is the old call, and both are the
    defects ``|x_0 - x0| / s_x``, ``|F_k - x_{k+1}| / s_x`` and the excess over the bounds."""
    Q, R, P = _weights()
    box: dict[str, Any] = dict(_boxes())
    lqp = LinearizedQP(NX, NU, N, Q, R, P, **box, **scaling)
    rng = np.random.default_rng(8)
    X = rng.normal(size=(N + 1, NX))
    X[1, 0] = 3.6  # above the state bound 3 by 0.6
    U = np.full((N, NU), 0.1)
    U[0] = 0.7  # above the input bound 0.4 by 0.3
    Fv = X[1:] + 0.01 * rng.normal(size=(N, NX))
    x0 = X[0] + 0.02
    y = lqp.pack(X, U)
    v_old = lqp.violations(y, x0, Fv)
    v_new = lqp.violations(y, x0, Fv, lqp.unpack(y))
    np.testing.assert_array_equal(v_new, v_old)
    sx = lqp.x_scale
    np.testing.assert_allclose(v_new[:NX], 0.02 / sx, rtol=1e-9)
    np.testing.assert_allclose(
        v_new[NX : NX + N * NX], (np.abs(Fv - X[1:]) / sx).reshape(-1), rtol=1e-9
    )
    excess = v_new[NX + N * NX :]
    assert excess.sum() == pytest.approx(0.6 + 0.3, abs=1e-12)
