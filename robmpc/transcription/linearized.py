r"""Linearized OCP of successive-linearization MPC with one fixed sparsity pattern.

At a linearization trajectory :math:`(\bar x_k, \bar u_k)` the discrete map is replaced by

.. math::

    x_{k+1} = A_k x_k + B_k u_k + c_k,\qquad
    A_k = \partial_x F(\bar x_k,\bar u_k),\ B_k = \partial_u F(\bar x_k,\bar u_k),\
    c_k = F(\bar x_k,\bar u_k) - A_k \bar x_k - B_k \bar u_k ,

and the QP in the *absolute* variables :math:`y = (x_0..x_N, u_0..u_{N-1})` is

.. math::

    \min_y\ \tfrac12 y^\top H y + q^\top y \quad\text{s.t.}\quad
    \begin{aligned}
    & x_0 = \hat x, && \\
    & x_{k+1} - A_k x_k - B_k u_k = c_k, && k = 0..N-1\\
    & F x_k \le f - m^x_k, && k = 1..N\\
    & G u_k \le g - m^u_k, && k = 0..N-1\\
    & H_f x_N \le h_f , &&
    \end{aligned}

with the Gauss-Newton Hessian :math:`H = 2\,\mathrm{blkdiag}(Q,\dots,Q,P,R,\dots,R)` (exact for
the quadratic cost; the curvature of the dynamics is ignored, Bock's generalized Gauss-Newton).
The cost and the sets never change, so the sparsity pattern of ``H`` and of the constraint matrix
is built once. All entries of the dense blocks :math:`A_k, B_k` are kept as explicit entries
(even where a Jacobian is zero at some point), so a new linearization only changes the *values*:
:meth:`LinearizedQP.constraint_values` maps the stacked Jacobians to the CSC data array in the
order of ``qp.A.data``, ready for ``robmpc.Solver.solve(Ax=...)`` (an in-place update in OSQP and
Clarabel; no rebuild, no new symbolic factorization).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError
from robmpc.programs import QP

__all__ = ["LinearizedQP", "PatternBuilder"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class PatternBuilder:
    """Assemble a sparse matrix from constant and *dynamic* dense blocks with a fixed pattern.

    Entries are either constants or references into a dynamic value vector ``d``; after
    :meth:`build`, :meth:`data` returns the CSC data array for given dynamic values without
    touching the pattern (``const`` and ``d`` are gathered through one precomputed index).

    Parameters
    ----------
    ncols : int
        Number of columns.
    """

    def __init__(self, ncols: int) -> None:
        self.ncols = int(ncols)
        self.nrows = 0
        self._r: list[IntArray] = []
        self._c: list[IntArray] = []
        self._src: list[IntArray] = []  # >= 0: constant index; < 0: -(1 + dynamic index)
        self._const: list[FloatArray] = []
        self._nconst = 0
        self.n_dynamic = 0
        self._perm: IntArray | None = None
        self._const_arr: FloatArray | None = None
        self._matrix: sp.csc_matrix | None = None

    def add_rows(self, count: int) -> int:
        """Reserve ``count`` rows; return the index of the first."""
        start = self.nrows
        self.nrows += int(count)
        return start

    def const(self, r0: int, c0: int, M: ArrayLike, *, keep_zeros: bool = False) -> None:
        """Constant dense block ``M`` at ``(r0, c0)`` (zeros dropped unless ``keep_zeros``)."""
        Ma = np.atleast_2d(np.asarray(M, dtype=float))
        ii, jj = np.nonzero(np.ones_like(Ma, dtype=bool) if keep_zeros else Ma)
        vals = Ma[ii, jj]
        self._r.append(r0 + ii.astype(np.int64))
        self._c.append(c0 + jj.astype(np.int64))
        self._src.append(self._nconst + np.arange(vals.size, dtype=np.int64))
        self._const.append(vals)
        self._nconst += vals.size

    def dynamic(self, r0: int, c0: int, shape: tuple[int, int]) -> int:
        """Dynamic dense block of ``shape`` at ``(r0, c0)``; return its offset in ``d``.

        The block's values are ``d[offset : offset + rows*cols]`` in row-major order.
        """
        nr, nc = shape
        ii, jj = np.divmod(np.arange(nr * nc, dtype=np.int64), nc)
        off = self.n_dynamic
        self._r.append(r0 + ii)
        self._c.append(c0 + jj)
        self._src.append(-(1 + off + np.arange(nr * nc, dtype=np.int64)))
        self.n_dynamic += nr * nc
        return off

    def build(self, dynamic_values: ArrayLike | None = None) -> sp.csc_matrix:
        """The CSC matrix (sorted indices, explicit zeros kept) with the given dynamic values."""
        r = np.concatenate(self._r) if self._r else np.zeros(0, dtype=np.int64)
        c = np.concatenate(self._c) if self._c else np.zeros(0, dtype=np.int64)
        src = np.concatenate(self._src) if self._src else np.zeros(0, dtype=np.int64)
        self._const_arr = np.concatenate(self._const) if self._const else np.zeros(0)
        ne = r.size
        ids = np.arange(1, ne + 1, dtype=float)  # 1-based so that no id is an implicit zero
        M = sp.csc_matrix((ids, (r, c)), shape=(self.nrows, self.ncols))
        M.sort_indices()
        if M.nnz != ne:
            raise DimensionError("PatternBuilder: overlapping blocks (duplicate entries)")
        entry = M.data.astype(np.int64) - 1  # which entry sits at each CSC position
        s = src[entry]
        # gather index into [const, dynamic]
        self._perm = np.where(s >= 0, s, self._nconst + (-s - 1))
        d = np.zeros(self.n_dynamic) if dynamic_values is None else dynamic_values
        M.data = self.data(d)
        self._matrix = M
        return M

    def data(self, dynamic_values: ArrayLike) -> FloatArray:
        """CSC data array (order of the built matrix) for dynamic values ``d``."""
        assert self._perm is not None and self._const_arr is not None
        d = np.asarray(dynamic_values, dtype=float).reshape(-1)
        if d.size != self.n_dynamic:
            raise DimensionError(f"expected {self.n_dynamic} dynamic values, got {d.size}")
        return np.concatenate([self._const_arr, d])[self._perm]

    def gather(self) -> tuple[FloatArray, IntArray]:
        """:meth:`data` as one gather: ``(values, index)`` with
        ``data(d) == concatenate([values, d])[index]`` (after :meth:`build`).

        For callers that keep the value vector themselves (the constants, then the dynamic
        values written in place at offset ``values.size``) and read the CSC data, or a
        permutation of it, with a single indexing operation.
        """
        assert self._perm is not None and self._const_arr is not None
        return self._const_arr.copy(), self._perm.copy()


_DENSE_LIMIT = 200_000  # n * m below which constant products use dense arrays


@dataclass(frozen=True)
class _Rows:
    init: slice
    dyn: slice
    state: slice
    inp: slice
    term: slice


class LinearizedQP:
    r"""The SL-MPC QP of the module docstring, built once; values updated per linearization.

    Parameters
    ----------
    nx, nu, horizon : int
    Q, R, P : ndarray
        Stage and terminal weights of :math:`J = \sum_k \|x_k - r_k\|_Q^2 + \|u_k - s_k\|_R^2
        + 2 (x_k - r_k)^\top S (u_k - s_k) + \|x_N - r_N\|_P^2` (no factor 1/2, as
        :class:`robmpc.QuadraticCost`).
    S : ndarray or None
        Cross weight.
    F, f : ndarray or None
        State rows ``F x <= f`` (stages 1..N).
    G, g : ndarray or None
        Input rows ``G u <= g`` (stages 0..N-1).
    Hf, hf : ndarray or None
        Terminal rows ``H_f x_N <= h_f``.
    state_margins : (N+1, m_x) ndarray or None
        Per-stage margins (row 0 unused: ``x_0`` is fixed).
    input_margins : (N, m_u) ndarray or None
    regularization : float
        Added to the diagonal of ``H`` (Levenberg-Marquardt style; 0 keeps the exact GN model).
    soft : SoftConstraints, optional
        Soften the state rows (and the terminal rows if ``soft.terminal``) with slacks
        :math:`\sigma \ge 0`, :math:`F x_k - \sigma_k \le f - m^x_k`, penalized by
        :math:`\rho_1 \mathbf 1^\top\sigma + \rho_2\|\sigma\|^2` (exact l1 penalty,
        Kerrigan & Maciejowski 2000). The slacks are the last block of the decision vector.
    x_scale, u_scale, x_offset, u_offset : (nx,), (nu,) ndarray, optional
        Variable scaling (:mod:`robmpc.controllers.sqp.scaling`): the program's variables are
        :math:`\tilde x_k = (x_k - o_x) / s_x`, :math:`\tilde u_k = (u_k - o_u) / s_u`
        (slacks unchanged, :math:`y = D\tilde y + o`) and the dynamics rows are divided by
        :math:`s_x`, so the program data are :math:`\tilde H = D H D`,
        :math:`\tilde q = D (q + H o)`, :math:`\tilde A_k = D_x^{-1} A_k D_x`,
        :math:`\tilde B_k = D_x^{-1} B_k D_u`,
        :math:`\tilde c_k = D_x^{-1}(c_k - o_x + A_k o_x + B_k o_u)`, :math:`F D_x` with the
        bound :math:`f - m - F o_x`, :math:`G D_u` with :math:`g - m - G o_u` (the inequality
        rows keep their units). The objective differs from the cost by a constant.
        :meth:`pack` and :meth:`unpack` convert between the program's vector and physical
        ``(X, U)``; :meth:`constraint_values`, :meth:`bounds` and :meth:`cost_vector` take
        physical data; the other methods work on the program's vectors. ``qp`` keeps the
        unshifted row bounds ``f - m`` (its pattern and finite bounds are what a solver is
        set up with; :meth:`bounds` gives the values to solve with). Default: no scaling.

    Attributes
    ----------
    qp : robmpc.QP
        The program at zero Jacobians (use :meth:`constraint_values` and :meth:`vectors`).
    n, m : int
    """

    def __init__(
        self,
        nx: int,
        nu: int,
        horizon: int,
        Q: FloatArray,
        R: FloatArray,
        P: FloatArray,
        S: FloatArray | None = None,
        F: FloatArray | None = None,
        f: FloatArray | None = None,
        G: FloatArray | None = None,
        g: FloatArray | None = None,
        Hf: FloatArray | None = None,
        hf: FloatArray | None = None,
        state_margins: FloatArray | None = None,
        input_margins: FloatArray | None = None,
        regularization: float = 0.0,
        soft: Any = None,
        x_scale: FloatArray | None = None,
        u_scale: FloatArray | None = None,
        x_offset: FloatArray | None = None,
        u_offset: FloatArray | None = None,
    ) -> None:
        N = int(horizon)
        self.nx, self.nu, self.horizon = nx, nu, N
        nX, nU = (N + 1) * nx, N * nu
        sx = np.ones(nx) if x_scale is None else np.asarray(x_scale, dtype=float).reshape(nx)
        su = np.ones(nu) if u_scale is None else np.asarray(u_scale, dtype=float).reshape(nu)
        ox = np.zeros(nx) if x_offset is None else np.asarray(x_offset, dtype=float).reshape(nx)
        ou = np.zeros(nu) if u_offset is None else np.asarray(u_offset, dtype=float).reshape(nu)
        self.x_scale, self.u_scale, self.x_offset, self.u_offset = sx, su, ox, ou
        self.shifted = bool(np.any(ox != 0.0) or np.any(ou != 0.0))
        self.scaled = self.shifted or not (np.all(sx == 1.0) and np.all(su == 1.0))
        # dynamics blocks: A~ = A * _sA (elementwise), B~ = B * _sB
        self._sA = sx[None, :] / sx[:, None]
        self._sB = su[None, :] / sx[:, None]
        mx = 0 if F is None else F.shape[0]
        mf = 0 if Hf is None else Hf.shape[0]
        self.soft = soft
        n_sx = N * mx if soft is not None else 0
        n_sf = mf if soft is not None and soft.terminal else 0
        self.n_slack = ns = n_sx + n_sf
        self.n = n = nX + nU + ns
        self._xs = slice(0, nX)
        self._us = slice(nX, nX + nU)
        self._ss = slice(nX + nU, n)
        self._n_sx = n_sx
        self.Q, self.R, self.P, self.S = Q, R, P, S
        # Hessian (constant)
        blocks = [2.0 * Q] * N + [2.0 * P]
        Hx = sp.block_diag(blocks, format="csc")
        Hu = sp.block_diag([2.0 * R] * N, format="csc")
        if S is not None:
            Sx = sp.kron(sp.eye(N + 1, N, format="csc"), 2.0 * S, format="csc")
            H = sp.bmat([[Hx, Sx], [Sx.T, Hu]], format="csc")
        else:
            H = sp.block_diag([Hx, Hu], format="csc")
        if ns:
            H = sp.block_diag([H, 2.0 * soft.quadratic_weight * sp.eye(ns)], format="csc")
        self.y_scale = np.concatenate([np.tile(sx, N + 1), np.tile(su, N), np.ones(ns)])
        self.y_offset = np.concatenate([np.tile(ox, N + 1), np.tile(ou, N), np.zeros(ns)])
        self._Ho = H @ self.y_offset  # gradient of the cost at the offset (q~ = D (q + H o))
        if self.scaled:
            Dy = sp.diags(self.y_scale)
            H = Dy @ H @ Dy
        if regularization > 0:
            H = H + regularization * sp.eye(n, format="csc")
        self.H = sp.csc_matrix(H)
        # constraints
        b = PatternBuilder(n)
        I = np.eye(nx)
        r_init = b.add_rows(nx)
        b.const(r_init, 0, I)
        r_dyn = b.add_rows(N * nx)
        self._offA: list[int] = []
        self._offB: list[int] = []
        for k in range(N):
            r = r_dyn + k * nx
            b.const(r, (k + 1) * nx, I)
            self._offA.append(b.dynamic(r, k * nx, (nx, nx)))
        for k in range(N):
            r = r_dyn + k * nx
            self._offB.append(b.dynamic(r, nX + k * nu, (nx, nu)))
        r_state = b.add_rows(N * mx)
        for k in range(N):
            if F is not None and mx:
                b.const(r_state + k * mx, (k + 1) * nx, F * sx[None, :])
                if n_sx:
                    b.const(r_state + k * mx, nX + nU + k * mx, -np.eye(mx))
        mu = 0 if G is None else G.shape[0]
        r_inp = b.add_rows(N * mu)
        for k in range(N):
            if G is not None and mu:
                b.const(r_inp + k * mu, nX + k * nu, G * su[None, :])
        r_term = b.add_rows(mf)
        if Hf is not None and mf:
            b.const(r_term, N * nx, Hf * sx[None, :])
            if n_sf:
                b.const(r_term, nX + nU + n_sx, -np.eye(mf))
        r_slack = b.add_rows(ns)
        if ns:
            b.const(r_slack, nX + nU, np.eye(ns))
        self.builder = b
        A = b.build()
        self.m = m = b.nrows
        self.rows = _Rows(
            slice(r_init, r_init + nx),
            slice(r_dyn, r_dyn + N * nx),
            slice(r_state, r_state + N * mx),
            slice(r_inp, r_inp + N * mu),
            slice(r_term, r_term + mf),
        )
        lo = np.full(m, -np.inf)
        up = np.full(m, np.inf)
        lo[self.rows.init] = up[self.rows.init] = 0.0
        lo[self.rows.dyn] = up[self.rows.dyn] = 0.0
        if mx:
            assert f is not None
            mX = np.zeros((N + 1, mx)) if state_margins is None else state_margins
            up[self.rows.state] = (f[None, :] - mX[1:]).reshape(-1)
        if mu:
            assert g is not None
            mU = np.zeros((N, mu)) if input_margins is None else input_margins
            up[self.rows.inp] = (g[None, :] - mU).reshape(-1)
        if mf:
            assert hf is not None
            up[self.rows.term] = hf
        lo[r_slack : r_slack + ns] = 0.0
        self._l0, self._u0 = lo, up
        # bounds in the program's variables: the inequality rows shifted by (row) @ offset
        self._l0s, self._u0s = lo, up
        if self.shifted:
            shift = np.zeros(m)
            ineq_rows = slice(self.rows.state.start, m)
            shift[ineq_rows] = (A @ (self.y_offset / self.y_scale))[ineq_rows]
            self._l0s, self._u0s = lo - shift, up - shift
        self.qp = QP(self.H, np.zeros(n), A, lo, up)
        self._dyn = np.zeros(b.n_dynamic)
        self._nA = N * nx * nx
        ineq = slice(self.rows.state.start, m)
        self._ineq = ineq
        A_ineq = sp.csr_matrix(A[ineq.start : ineq.stop]) if ineq.start < m else None
        # small problems: dense products (a scipy.sparse mat-vec has a large fixed overhead);
        # H and the inequality rows are constant, so this is done once
        dense = n * m <= _DENSE_LIMIT
        self._A_ineq: Any = A_ineq.toarray() if (dense and A_ineq is not None) else A_ineq
        self.H_op: Any = self.H.toarray() if dense else self.H
        self._u_ineq = self._u0s[ineq].copy()
        self._l_ineq = self._l0s[ineq].copy()
        self._ineq_has_l = bool(np.any(np.isfinite(self._l_ineq)))
        self._ineq_has_u = bool(np.any(np.isfinite(self._u_ineq)))

    # -- per-iteration data ---------------------------------------------------------------------
    def scale_dynamics(
        self, A_stack: FloatArray, B_stack: FloatArray, c: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """Physical ``A (N,nx,nx)``, ``B (N,nx,nu)``, ``c (N,nx)`` in the program's scaling."""
        if not self.scaled:
            return A_stack, B_stack, c
        if c is not None:
            if self.shifted:
                c = c - self.x_offset + A_stack @ self.x_offset + B_stack @ self.u_offset
            c = c / self.x_scale
        return A_stack * self._sA, B_stack * self._sB, c

    def constraint_values(self, A_stack: FloatArray, B_stack: FloatArray) -> FloatArray:
        """CSC data of the constraint matrix for Jacobians ``A (N,nx,nx)``, ``B (N,nx,nu)``.

        ``A, B`` are the physical Jacobians (scaled here, see ``x_scale``).
        """
        A_stack, B_stack, _ = self.scale_dynamics(A_stack, B_stack)
        d = self._dyn
        d[: self._nA] = -A_stack.reshape(-1)
        d[self._nA :] = -B_stack.reshape(-1)
        return self.builder.data(d)

    def load(
        self, x0: FloatArray, A_stack: FloatArray, B_stack: FloatArray, c: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(Ax, l, u)`` for one linearization: :meth:`constraint_values` and :meth:`bounds`.

        The physical Jacobians ``A (N,nx,nx)``, ``B (N,nx,nu)`` and offsets ``c (N,nx)`` are
        scaled once (:meth:`scale_dynamics`) and shared by the constraint matrix and the
        bounds; the result equals ``(constraint_values(A, B), *bounds(x0, c, A, B))``.
        """
        A_s, B_s, c_s = self.scale_dynamics(A_stack, B_stack, c)
        assert c_s is not None  # c is given, so its image is
        d = self._dyn
        d[: self._nA] = -A_s.reshape(-1)
        d[self._nA :] = -B_s.reshape(-1)
        lo, up = self._bounds_scaled(self.initial_state(x0), c_s)
        return self.builder.data(d), lo, up

    def cost_vector(self, xr: FloatArray, ur: FloatArray) -> FloatArray:
        """Linear cost ``q`` for references ``xr (N+1, nx)``, ``ur (N, nu)``."""
        N = self.horizon
        Wx = np.concatenate([np.repeat(self.Q[None], N, axis=0), self.P[None]], axis=0)
        qx = -2.0 * np.einsum("kij,kj->ki", Wx, xr)
        qu = -2.0 * ur @ self.R.T
        if self.S is not None:
            qx[:N] -= 2.0 * ur @ self.S.T
            qu -= 2.0 * xr[:N] @ self.S
        qs = np.full(self.n_slack, 0.0 if self.soft is None else float(self.soft.weight))
        q = np.concatenate([qx.reshape(-1), qu.reshape(-1), qs])
        return (q + self._Ho) * self.y_scale if self.scaled else q

    def initial_state(self, x0: FloatArray) -> FloatArray:
        """The measured state in the program's variables (the values of the init rows)."""
        return (x0 - self.x_offset) / self.x_scale if self.scaled else x0

    def bounds(
        self,
        x0: FloatArray,
        c: FloatArray,
        A_stack: FloatArray | None = None,
        B_stack: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``(l, u)`` for the measured state ``x0`` and affine terms ``c (N, nx)`` (physical).

        With offsets (``x_offset``, ``u_offset``) the dynamics rows' values depend on the
        Jacobians too: pass ``A_stack``, ``B_stack``.
        """
        if self.scaled:
            if self.shifted:
                if A_stack is None or B_stack is None:
                    raise DimensionError("LinearizedQP.bounds with offsets needs A_stack, B_stack")
                c_scaled = self.scale_dynamics(A_stack, B_stack, c)[2]
                assert c_scaled is not None  # c is given, so its image is
                c = c_scaled
            else:
                c = c / self.x_scale
            x0 = self.initial_state(x0)
        return self._bounds_scaled(x0, c)

    def _bounds_scaled(self, x0: FloatArray, c: FloatArray) -> tuple[FloatArray, FloatArray]:
        """:meth:`bounds` for ``x0`` and ``c`` already in the program's variables."""
        lo = self._l0s.copy()
        up = self._u0s.copy()
        lo[self.rows.init] = up[self.rows.init] = x0
        cc = c.reshape(-1)
        lo[self.rows.dyn] = cc
        up[self.rows.dyn] = cc
        return lo, up

    def pack(self, X: FloatArray, U: FloatArray) -> FloatArray:
        """Decision vector from ``X (N+1, nx)``, ``U (N, nu)`` (smallest feasible slacks)."""
        if self.scaled:
            X = (X - self.x_offset) / self.x_scale
            U = (U - self.u_offset) / self.u_scale
        y = np.concatenate([X.reshape(-1), U.reshape(-1), np.zeros(self.n_slack)])
        if self.n_slack:
            A = self.qp.A
            soft_rows = np.r_[
                self.rows.state.start : self.rows.state.start + self._n_sx,
                self.rows.term.start : self.rows.term.start + (self.n_slack - self._n_sx),
            ]
            r = A[soft_rows] @ y
            y[self._ss] = np.maximum(r - self._u0s[soft_rows], 0.0)
        return y

    def slacks(self, y: FloatArray) -> dict[str, FloatArray]:
        """Slacks of the softened rows: ``{"state": (N, m_x), "terminal": (m_f,)}``."""
        if not self.n_slack:
            return {}
        sv = y[self._ss]
        out = {"state": sv[: self._n_sx].reshape(self.horizon, -1)}
        if self.n_slack > self._n_sx:
            out["terminal"] = sv[self._n_sx :]
        return out

    def unpack(self, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(X (N+1, nx), U (N, nu))`` (physical) from a decision vector.

        Views into ``y`` without scaling, new arrays with it.
        """
        X = y[self._xs].reshape(self.horizon + 1, self.nx)
        U = y[self._us].reshape(self.horizon, self.nu)
        if self.scaled:
            return X * self.x_scale + self.x_offset, U * self.u_scale + self.u_offset
        return X, U

    def violations(
        self,
        y: FloatArray,
        x0: FloatArray,
        Fv: FloatArray,
        XU: tuple[FloatArray, FloatArray] | None = None,
    ) -> FloatArray:
        r"""Violation of every row at ``y``, in the program's row units, shape ``(m,)``.

        Rows in the order of the program: ``|x_0 - \hat x| / s_x``,
        ``|F(x_k, u_k) - x_{k+1}| / s_x`` (``Fv`` the values ``F(x_k, u_k)``, physical),
        then the inequality rows' excess over their bounds (0 where satisfied). ``XU``: the
        physical ``(X, U)`` of ``y`` (:meth:`unpack`) when the caller has them already.
        """
        X = self.unpack(y)[0] if XU is None else XU[0]
        out = np.zeros(self.m)
        ne = self._ineq.start  # the init and dynamics rows, (N+1) nx
        eq = out[:ne].reshape(self.horizon + 1, self.nx)
        np.subtract(X[0], x0, out=eq[0])
        np.subtract(Fv, X[1:], out=eq[1:])
        np.abs(eq, out=eq)
        if self.scaled:
            eq /= self.x_scale
        if self._A_ineq is not None:
            r = self._A_ineq @ y
            v = out[ne:]
            if self._ineq_has_u:
                v += np.maximum(r - self._u_ineq, 0.0)
            if self._ineq_has_l:
                v += np.maximum(self._l_ineq - r, 0.0)
        return out

    def inequality_violation(self, y: FloatArray) -> float:
        """l1 violation of the (linear, constant) inequality rows at ``y``."""
        if self._A_ineq is None:
            return 0.0
        r = self._A_ineq @ y
        v = 0.0
        if self._ineq_has_u:  # rows with an infinite bound contribute 0 (skip whole sides)
            over = r - self._u_ineq
            v += float(np.maximum(over, 0.0, out=over).sum())
        if self._ineq_has_l:
            under = self._l_ineq - r
            v += float(np.maximum(under, 0.0, out=under).sum())
        return v

    def objective(self, y: FloatArray, q: FloatArray) -> tuple[float, FloatArray]:
        """``(1/2 y'Hy + q'y, Hy + q)``: QP objective and its gradient at ``y``."""
        g = self.H_op @ y
        J = 0.5 * float(y @ g) + float(q @ y)
        g += q
        return J, g
