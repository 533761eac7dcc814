r"""Sparse transcription of the scenario-tree QP (docs/theory.md §8.2).

Variables: one state :math:`x_n` per tree node (the root's included, pinned to the measured
state by equality rows) and one input :math:`u_n` per inner node (depth ``< N``): the inputs
of the scenarios that share a node are one variable, which *is* the non-anticipativity
constraint. Layout ``y = (x_0, ..., x_{n_nodes-1}, u_0, ..., u_{n_inner-1})``.

.. math::

    \min_y\ \sum_{n\ \mathrm{inner}} \omega_n
        \begin{bmatrix} x_n - r_{k_n} \\ u_n - s_{k_n} \end{bmatrix}^\top
        \begin{bmatrix} Q & S \\ S^\top & R \end{bmatrix}
        \begin{bmatrix} x_n - r_{k_n} \\ u_n - s_{k_n} \end{bmatrix}
        + \sum_{n\ \mathrm{leaf}} \omega_n \|x_n - r_N\|_P^2

    \text{s.t.}\quad x_0 = \hat x,\quad
    x_n = A_n x_{p(n)} + B_n u_{p(n)} + c_n\ (n \ne 0),\quad
    F x_n \le f - \mu_{k_n}\ (k_n \ge 1),\quad H_f x_n \le h_f\ (k_n = N),\quad
    G u_n \le g - \nu_{k_n},

with :math:`\omega_n` the summed weight of the scenarios through node :math:`n` and
:math:`k_n` its depth: the weighted sum of the scenario costs, each stage cost counted once per
node. Every block is as large as one stage of one node, so the numbers of variables, rows and
nonzeros are linear in the number of nodes, at most ``S (N + 1)``.

The pattern of :math:`A_n, B_n` is dense (explicit zeros kept), so successive linearization
writes new values into the same CSC positions (:meth:`TreeQP.matrix_values`) and the dynamics
offsets :math:`c_n` and the root state into the bounds (:meth:`TreeQP.bounds`).

Public names: :class:`TreeQP`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.controllers.multistage.tree import ScenarioTree
from robmpc.cost import QuadraticCost
from robmpc.programs import QP

__all__ = ["TreeQP"]

FloatArray = NDArray[np.float64]


class TreeQP:
    """The QP of a scenario tree with a fixed sparsity pattern (module docstring).

    Parameters
    ----------
    tree : ScenarioTree
    nx, nu : int
    cost : QuadraticCost
        With its terminal weight ``P`` set.
    state_rows : (F, f_k (N+1, m)) or None
        State rows and the right-hand side per depth (margins already subtracted).
    input_rows : (G, g_k (N, m_u)) or None
    terminal_rows : (Hf, hf) or None

    Attributes
    ----------
    n, m : int
        Variables and rows.
    program : QP
        The QP with zero dynamics matrices and offsets and ``x_0 = 0`` (update with
        :meth:`matrix_values` and :meth:`bounds`).
    rows : dict[str, slice]
        ``"init"``, ``"dyn"``, ``"state"``, ``"term"``, ``"input"``.
    """

    def __init__(
        self,
        tree: ScenarioTree,
        nx: int,
        nu: int,
        cost: QuadraticCost,
        state_rows: tuple[FloatArray, FloatArray] | None,
        input_rows: tuple[FloatArray, FloatArray] | None,
        terminal_rows: tuple[FloatArray, FloatArray] | None,
    ) -> None:
        assert cost.P is not None
        self.tree, self.nx, self.nu, self.cost = tree, nx, nu, cost
        nn, ni = tree.n_nodes, tree.n_inner
        self.n_nodes, self.n_inner = nn, ni
        self.nX = nn * nx
        self.n = self.nX + ni * nu
        self.depth = np.asarray(tree.depth)
        self.parent = np.asarray(tree.parent)
        self.omega = np.asarray(tree.node_weights)
        self._build_hessian()
        rows_i: list[NDArray[np.intp]] = []
        cols_i: list[NDArray[np.intp]] = []
        vals: list[FloatArray] = []
        lo: list[FloatArray] = []
        up: list[FloatArray] = []
        r0 = 0
        # x_root = x0
        rows_i.append(np.arange(nx))
        cols_i.append(np.arange(nx))
        vals.append(np.ones(nx))
        lo.append(np.zeros(nx))
        up.append(np.zeros(nx))
        self.rows: dict[str, slice] = {"init": slice(0, nx)}
        r0 = nx
        # dynamics of each edge (child c, parent p): x_c - A x_p - B u_p = c
        E = nn - 1
        ch = np.arange(1, nn)
        par = self.parent[1:]
        erow = r0 + (ch - 1)[:, None] * nx + np.arange(nx)[None, :]  # (E, nx)
        rows_i.append(erow.reshape(-1))
        cols_i.append((ch[:, None] * nx + np.arange(nx)[None, :]).reshape(-1))
        vals.append(np.ones(E * nx))
        n_id = nx + E * nx  # entries before the -A blocks: the root identity, the edge identities
        # -A block: row (e, i), col x_p j
        ra = np.repeat(erow[:, :, None], nx, axis=2)
        ca = np.repeat((par[:, None] * nx + np.arange(nx)[None, :])[:, None, :], nx, axis=1)
        rows_i.append(ra.reshape(-1))
        cols_i.append(ca.reshape(-1))
        vals.append(np.zeros(E * nx * nx))
        rb = np.repeat(erow[:, :, None], nu, axis=2)
        cb = np.repeat((self.nX + par[:, None] * nu + np.arange(nu)[None, :])[:, None, :], nx, 1)
        rows_i.append(rb.reshape(-1))
        cols_i.append(cb.reshape(-1))
        vals.append(np.zeros(E * nx * nu))
        lo.append(np.zeros(E * nx))
        up.append(np.zeros(E * nx))
        self.rows["dyn"] = slice(r0, r0 + E * nx)
        r0 += E * nx
        # state rows at depths 1..N
        self.rows["state"] = slice(r0, r0)
        if state_rows is not None:
            F, fk = state_rows
            m = F.shape[0]
            nodes = np.arange(1, nn)
            r0 = self._block(rows_i, cols_i, vals, r0, F, nodes * nx, nodes.size)
            lo.append(np.full(nodes.size * m, -np.inf))
            up.append(fk[self.depth[nodes]].reshape(-1))
            self.rows["state"] = slice(r0 - nodes.size * m, r0)
        self.rows["term"] = slice(r0, r0)
        if terminal_rows is not None:
            Hf, hf = terminal_rows
            leaves = np.arange(ni, nn)
            r0 = self._block(rows_i, cols_i, vals, r0, Hf, leaves * nx, leaves.size)
            lo.append(np.full(leaves.size * Hf.shape[0], -np.inf))
            up.append(np.tile(hf, leaves.size))
            self.rows["term"] = slice(r0 - leaves.size * Hf.shape[0], r0)
        self.rows["input"] = slice(r0, r0)
        if input_rows is not None:
            G, gk = input_rows
            inner = np.arange(ni)
            r0 = self._block(rows_i, cols_i, vals, r0, G, self.nX + inner * nu, ni)
            lo.append(np.full(ni * G.shape[0], -np.inf))
            up.append(gk[self.depth[inner]].reshape(-1))
            self.rows["input"] = slice(r0 - ni * G.shape[0], r0)
        self.m = r0
        ri = np.concatenate(rows_i)
        ci = np.concatenate(cols_i)
        v = np.concatenate(vals)
        # CSC positions of each entry: build once with the entry numbers as values
        ids = sp.csc_matrix((np.arange(1, v.size + 1, dtype=float), (ri, ci)), shape=(r0, self.n))
        ids.sort_indices()
        order = ids.data.astype(np.intp) - 1  # CSC position -> entry number
        self._pos = np.empty(v.size, dtype=np.intp)
        self._pos[order] = np.arange(v.size)  # entry number -> CSC position
        data = v[order]
        A = sp.csc_matrix((data, ids.indices.copy(), ids.indptr.copy()), shape=(r0, self.n))
        self._data0 = data.copy()
        self._dynA = slice(n_id, n_id + E * nx * nx)
        self._dynB = slice(n_id + E * nx * nx, n_id + E * nx * nx + E * nx * nu)
        self.l0 = np.concatenate(lo)
        self.u0 = np.concatenate(up)
        self.program = QP(self.P, np.zeros(self.n), A, self.l0, self.u0, check_convexity=False)
        assert np.array_equal(self.program.A.indices, A.indices)
        ineq = slice(self.rows["state"].start, self.m)
        self._ineq = ineq
        self._A_ineq = A[ineq].tocsr()

    @staticmethod
    def _block(
        rows_i: list[NDArray[np.intp]],
        cols_i: list[NDArray[np.intp]],
        vals: list[FloatArray],
        r0: int,
        M: FloatArray,
        col0: NDArray[np.intp],
        count: int,
    ) -> int:
        """Append ``count`` copies of the nonzeros of ``M`` at columns ``col0[i] + 0..``."""
        m = M.shape[0]
        i, j = np.nonzero(M)
        rr = r0 + np.arange(count)[:, None] * m + i[None, :]
        cc = col0[:, None] + j[None, :]
        rows_i.append(rr.reshape(-1))
        cols_i.append(cc.reshape(-1))
        vals.append(np.tile(M[i, j].astype(float), count))
        return r0 + count * m

    def _build_hessian(self) -> None:
        c = self.cost
        nx, nu, ni, nn = self.nx, self.nu, self.n_inner, self.n_nodes
        S = np.zeros((nx, nu)) if c.S is None else c.S
        W = np.block([[c.Q, S], [S.T, c.R]])
        self.W, self.Pf = W, np.asarray(c.P)
        idx_inner = np.hstack(
            [
                np.arange(ni)[:, None] * nx + np.arange(nx)[None, :],
                self.nX + np.arange(ni)[:, None] * nu + np.arange(nu)[None, :],
            ]
        )  # (ni, nx+nu)
        leaves = np.arange(ni, nn)
        idx_leaf = leaves[:, None] * nx + np.arange(nx)[None, :]
        om = self.omega
        r = [np.repeat(idx_inner[:, :, None], nx + nu, 2), np.repeat(idx_leaf[:, :, None], nx, 2)]
        cc = [np.repeat(idx_inner[:, None, :], nx + nu, 1), np.repeat(idx_leaf[:, None, :], nx, 1)]
        v = [2.0 * om[:ni, None, None] * W[None], 2.0 * om[ni:, None, None] * self.Pf[None]]
        self.P = sp.csc_matrix(
            (
                np.concatenate([a.reshape(-1) for a in v]),
                (
                    np.concatenate([a.reshape(-1) for a in r]),
                    np.concatenate([a.reshape(-1) for a in cc]),
                ),
            ),
            shape=(self.n, self.n),
        )
        self._idx_inner, self._idx_leaf = idx_inner, idx_leaf

    # -- data of one solve --------------------------------------------------------------------
    def linear_cost(self, xr: FloatArray, ur: FloatArray) -> tuple[FloatArray, float]:
        """``(q, const)`` with ``J(y) = 1/2 y'Py + q'y + const`` for references ``xr``, ``ur``."""
        ni = self.n_inner
        d_in = self.depth[:ni]
        ref = np.hstack([xr[d_in], ur[d_in]])  # (ni, nx+nu)
        om = self.omega
        q = np.zeros(self.n)
        q[self._idx_inner.reshape(-1)] = (-2.0 * om[:ni, None] * (ref @ self.W)).reshape(-1)
        rN = xr[-1]
        q[self._idx_leaf.reshape(-1)] = np.tile(-2.0 * (self.Pf @ rN), self.n_scenarios)
        q[self._idx_leaf.reshape(-1)] *= np.repeat(om[ni:], self.nx)
        const = float(np.sum(om[:ni] * np.einsum("ki,ij,kj->k", ref, self.W, ref)))
        const += float(np.sum(om[ni:]) * (rN @ self.Pf @ rN))
        return q, const

    @property
    def n_scenarios(self) -> int:
        """``S``."""
        return self.tree.n_scenarios

    def matrix_values(self, A: FloatArray, B: FloatArray) -> FloatArray:
        """CSC data of the constraint matrix with edge Jacobians ``A (E,nx,nx)``, ``B (E,nx,nu)``.

        Only the dynamics entries change; the other rows keep their values.
        """
        data = self._data0.copy()
        data[self._pos[self._dynA]] = -np.asarray(A, dtype=float).reshape(-1)
        data[self._pos[self._dynB]] = -np.asarray(B, dtype=float).reshape(-1)
        return data

    def bounds(self, x0: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(l, u)`` with the root state ``x0`` and the edge offsets ``c (E, nx)``."""
        lo, up = self.l0.copy(), self.u0.copy()
        for b in (lo, up):
            b[self.rows["init"]] = x0
            b[self.rows["dyn"]] = np.asarray(c, dtype=float).reshape(-1)
        return lo, up

    def pack(self, X: FloatArray, U: FloatArray) -> FloatArray:
        """``y`` from node states ``X (n_nodes, nx)`` and inner-node inputs ``U (n_inner, nu)``."""
        return np.concatenate([np.asarray(X, float).reshape(-1), np.asarray(U, float).reshape(-1)])

    def unpack(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(X (n_nodes, nx), U (n_inner, nu))`` from ``y``."""
        y = np.asarray(y, dtype=float)
        return y[: self.nX].reshape(self.n_nodes, self.nx), y[self.nX :].reshape(
            self.n_inner, self.nu
        )

    def objective(
        self, y: FloatArray, q: FloatArray, const: float = 0.0
    ) -> tuple[float, FloatArray]:
        """``(J(y), grad J(y))`` of the QP objective."""
        Py = self.P @ y
        return float(0.5 * y @ Py + q @ y + const), np.asarray(Py + q)

    def scenarios(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per-scenario trajectories ``(S, N+1, nx)`` and ``(S, N, nu)`` of a tree solution."""
        paths = self.tree.paths
        return X[paths], U[paths[:, :-1]]

    def inequality_violation(self, y: FloatArray) -> FloatArray:
        """Excess of the (linear) inequality rows at ``y``, per row (0 where satisfied)."""
        sl = self._ineq
        Ay = self._A_ineq @ y
        return np.maximum(Ay - self.u0[sl], 0.0) + np.maximum(self.l0[sl] - Ay, 0.0)
