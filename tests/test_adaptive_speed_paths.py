"""The fast data paths of the adaptive SOCP (issue 6) against independent assembly.

* ``_TubeSOCP.load`` writes the point-estimate prediction rows from affine maps of
  :math:`\\hat\\theta` precomputed per stage model; here they are compared with the rows built
  directly from :math:`A_k(\\hat\\theta), B_k(\\hat\\theta), a_k(\\hat\\theta)` and ``K``.
* ``_TubeSOCP.cost_terms`` caches the target part; the objective ``1/2 y'Py + q'y + const``
  is compared with the cost of the module docstring evaluated term by term at random points,
  for changing states and targets.
* The clarabel backend sends only the changed entries of ``P`` / ``A`` (``(indices, values)``
  updates) and whole vectors; a sequence of updates is compared with fresh set-ups of the
  same data, and the partial path is checked to have been taken.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp

import robmpc
from robmpc import Solver
from robmpc.controllers.adaptive import AdaptiveTubeMPC, StageModel
from robmpc.programs import SOCP, SecondOrderCone

A0 = np.array([[0.85, 0.5], [0.6, 0.6]])
A_LIST = [np.diag([0.1, 0.3]), np.array([[0.0, 0.2], [0.0, 0.0]])]
B0 = np.array([[1.5], [0.4]])


@pytest.fixture(scope="module")
def ctrl() -> AdaptiveTubeMPC:
    m = robmpc.LinearParameterAffineModel(A0, B0, A_LIST, [np.zeros((2, 1))] * 2)
    th = np.array(list(itertools.product([-1.0, 1.0], repeat=2)))
    metric = robmpc.tubes.contraction_metric(
        np.stack([m.A_of(t) for t in th]), np.stack([m.B_of(t) for t in th]), rho=0.7
    )
    return AdaptiveTubeMPC(
        m,
        robmpc.Ellipsoid(np.zeros(2), np.eye(2)),
        0.05,
        state_set=robmpc.Polytope.box([-10.0, -10.0], [10.0, 10.0]),
        input_set=robmpc.Polytope.box([-2.0], [2.0]),
        horizon=6,
        metric=metric,
        Q=np.array([[2.0, 0.3], [0.3, 1.0]]),
        R=np.array([[0.5]]),
    )


def _random_stage_model(rng: np.random.Generator, N: int, nx: int, nu: int, p: int) -> StageModel:
    """Stage-varying data, every entry nonzero (the SL controller's linearizations)."""
    return StageModel(
        A=rng.standard_normal((N, nx, nx)),
        B=rng.standard_normal((N, nx, nu)),
        a=rng.standard_normal((N, nx)),
        Ai=rng.standard_normal((N, p, nx, nx)),
        Bi=rng.standard_normal((N, p, nx, nu)),
        di=rng.standard_normal((N, p, nx)),
    )


def test_prediction_rows_equal_direct_assembly(ctrl):
    """Rows zh_{k+1} - (A_h - B_h K) zh_k - B_h v_k - B_h K z_k = a_h (zh_0 = x in the bound)."""
    soc = ctrl.socp
    N, nx, nu, p, K = ctrl.N, ctrl.nx, ctrl.nu, ctrl.p, ctrl.K
    lay = soc.layout
    rng = np.random.default_rng(11)
    for trial in range(4):
        tube = _random_stage_model(rng, N, nx, nu, p) if trial else ctrl._tube_model
        for _ in range(2):  # the second load reuses the stage model's cached maps
            th = rng.uniform(-0.5, 0.5, p)
            x = rng.standard_normal(nx)
            soc.load(tube, ctrl._set_center, ctrl._sqrt_shape, th, x)
            soc.commit()
            A_h, B_h, a_h = tube.at(th)
            M = soc.matrix().toarray()[soc.rows_h]
            exp = np.zeros((N * nx, lay.size))
            b_exp = a_h.copy()
            b_exp[0] += (A_h[0] - B_h[0] @ K) @ x
            zh0 = lay.slice("zh").start
            for k in range(N):
                r = slice(k * nx, (k + 1) * nx)
                exp[r, zh0 + k * nx : zh0 + (k + 1) * nx] = np.eye(nx)
                if k >= 1:
                    c = zh0 + (k - 1) * nx
                    exp[r, c : c + nx] = -(A_h[k] - B_h[k] @ K)
                cv = lay.slice("v").start + k * nu
                exp[r, cv : cv + nu] = -B_h[k]
                cz = lay.slice("z").start + k * nx
                exp[r, cz : cz + nx] = -B_h[k] @ K
            np.testing.assert_allclose(M, exp, rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(soc.l[soc.rows_h], b_exp.ravel(), rtol=1e-13, atol=1e-13)
            np.testing.assert_array_equal(soc.l[soc.rows_h], soc.u[soc.rows_h])
    soc.load(ctrl._tube_model, ctrl._set_center, ctrl._sqrt_shape, ctrl._theta_hat, np.zeros(nx))
    soc.commit()


def test_objective_equals_the_cost_term_by_term(ctrl):
    """1/2 y'Py + q(x)'y + const(x) = sum ||zh_k - x_r||_Q^2 + ||uh_k - u_r||_R^2 + terminal."""
    soc = ctrl.socp
    N, K = ctrl.N, ctrl.K
    Q, R, Pf = ctrl.Q, ctrl.R, ctrl.P_terminal
    P = soc.program.P.toarray()
    rng = np.random.default_rng(5)
    targets = [(ctrl.x_r, ctrl.u_r), (np.array([0.4, -0.2]), np.array([0.1]))]
    targets.append(targets[0])  # back to the first target: the cache must follow
    for x_r, u_r in targets:
        for _ in range(3):
            x = rng.standard_normal(2)
            q, const = soc.cost_terms(x, x_r, u_r)
            y = rng.standard_normal(soc.layout.size)
            parts = soc.layout.unpack(y)
            Z, V = parts["z"], parts["v"]
            ZH = np.vstack([x, parts["zh"]])  # zh_0 = x substituted
            cost = 0.0
            for k in range(N):
                uh = V[k] - K @ (ZH[k] - Z[k])
                cost += (ZH[k] - x_r) @ Q @ (ZH[k] - x_r) + (uh - u_r) @ R @ (uh - u_r)
            cost += (ZH[N] - x_r) @ Pf @ (ZH[N] - x_r)
            obj = 0.5 * y @ P @ y + q @ y + const
            assert abs(obj - cost) <= 1e-10 * max(1.0, abs(cost)), (obj, cost)


class _Spy:
    """Proxy of a ``clarabel.DefaultSolver`` that records the keyword data of each update."""

    def __init__(self, raw: Any) -> None:
        self.raw = raw
        self.calls: list[dict[str, Any]] = []

    def update(self, **kw: Any) -> None:
        self.calls.append(kw)
        self.raw.update(**kw)

    def solve(self) -> Any:
        return self.raw.solve()


def _socp(rng: np.random.Generator) -> SOCP:
    n = 6
    L = rng.standard_normal((n, n))
    P = sp.csc_matrix(L @ L.T + np.eye(n))
    A = sp.csc_matrix(rng.standard_normal((5, n)))
    l = np.array([0.2, -1.0, -np.inf, -2.0, -1.5])
    u = np.array([0.2, 1.0, 1.5, np.inf, 1.5])
    G = sp.csc_matrix(rng.standard_normal((4, n)))
    cone = SecondOrderCone(G, np.array([3.0, 0.1, -0.2, 0.3]))
    return SOCP(P, rng.standard_normal(n), A, l, u, [cone])


def test_clarabel_changed_entry_updates_equal_fresh_setups():
    """A sequence of value updates (few entries, none, many, a row-kind change) = fresh solves."""
    rng = np.random.default_rng(2)
    prog = _socp(rng)
    solver = Solver(prog, "clarabel", preset="high")
    backend = solver._backend
    spy = _Spy(backend._solver)
    backend._solver = spy
    Px, Ax = prog.P.data.copy(), prog.A.data.copy()
    Gx, g = (a.copy() for a in prog.cone_values())
    q, l, u = prog.q.copy(), prog.l.copy(), prog.u.copy()
    for step in range(7):
        kw: dict[str, Any] = {}
        if step in (1, 4):  # two A entries (the rest unchanged)
            Ax[[0, 7]] += rng.uniform(0.1, 0.3, 2)
            kw["Ax"] = Ax.copy()
        if step == 2:  # P: one symmetric pair (its upper-triangle entry is sent)
            i, j = 1, 3
            for a, b in ((i, j), (j, i)):
                pos = prog.P.indptr[b] + np.flatnonzero(
                    prog.P.indices[prog.P.indptr[b] : prog.P.indptr[b + 1]] == a
                )
                Px[pos] += 0.05
            kw["Px"] = Px.copy()
        if step == 3:  # cone values and offsets, plus the same Ax again (nothing to send)
            Gx *= 1.1
            g[0] += 0.5
            kw.update(Gx=Gx.copy(), g=g.copy(), Ax=Ax.copy())
        if step == 5:  # every A entry: the whole vector is sent
            Ax = Ax * 0.9
            kw["Ax"] = Ax.copy()
        if step == 6:  # a finite upper bound becomes infinite: new setup, values kept
            u[1] = np.inf
        q = q + rng.uniform(-0.1, 0.1, q.size)
        l[0] = u[0] = l[0] + 0.05  # the equality row moves
        sol = solver.solve(q=q, l=l.copy(), u=u.copy(), **kw)
        if step == 6:
            assert backend._solver is not spy  # rebuilt
        ref = robmpc.solve(solver.current_program(), "clarabel", preset="high")
        assert sol.status.is_success and ref.status.is_success
        np.testing.assert_allclose(sol.x, ref.x, atol=1e-7)
        assert abs(sol.objective - ref.objective) <= 1e-7 * max(1.0, abs(ref.objective))
        # the solution satisfies the loaded problem (the Solver's independent record of it)
        assert sol.primal_residual() <= 1e-7
    partial = [c["A"] for c in spy.calls if isinstance(c.get("A"), tuple)]
    assert partial and all(len(idx) < prog.A.nnz + prog.cone_nnz for idx, _ in partial)
    assert any(isinstance(c.get("P"), tuple) and len(c["P"][0]) == 1 for c in spy.calls)
    assert any(isinstance(c.get("A"), list) for c in spy.calls)  # step 5: whole A
    step3 = spy.calls[3]  # one update call per step
    assert isinstance(step3["A"], tuple) and len(step3["A"][0]) == prog.cone_nnz  # Gx only


def test_benchmark_paths_agree_and_settings_are_shared():
    """benchmarks/adaptive_mpc_step.py: native = cvxpy DPP = rebuilt cvxpy, same clarabel settings.

    A tiny run (N = 4, 6 steps in blocks of 4, so a partial last block): the first inputs and
    the objectives of the paths agree, the native solves take Clarabel's 1e-6 tolerances and
    its non-default settings are the ones handed to cvxpy, and the native time contains the
    wall time of Clarabel's own solve().
    """
    from benchmarks import adaptive_mpc_step as bench

    res = bench.run(4, 6, rebuilt=True, block=4)
    assert res["max_abs_du"] <= 1e-6 and res["max_abs_du_rebuilt"] <= 1e-6
    assert res["max_rel_dobj"] <= 1e-7
    opts = res["clarabel_options"]
    assert opts["tol_gap_abs"] == opts["tol_gap_rel"] == opts["tol_feas"] == 1e-6
    assert opts["presolve_enable"] is False and opts["iterative_refinement_enable"] is False
    assert 0.0 < res["native_clarabel_wall_median_ms"] <= res["native_median_ms"]
    assert res["native_rest_median_ms"] > 0.0
    assert res["native_iterations"] > 0 and res["cvxpy_iterations"] > 0
