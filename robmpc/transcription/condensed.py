r"""The linearized QP of successive-linearization MPC with the states eliminated.

:class:`CondensedLinearizedQP` condenses a
:class:`~robmpc.transcription.linearized.LinearizedQP`
at each linearization: the states follow from the inputs by one triangular solve, and the QP
in the inputs (and slacks) is passed to the solver in Cholesky coordinates, with the identity
as its constant Hessian (see the class notes). Dense, for small problems and dense solvers.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import solve_triangular
from scipy.linalg.blas import dtrsm

from robmpc.exceptions import ValidationError
from robmpc.programs import QP
from robmpc.transcription.linearized import LinearizedQP

__all__ = ["CondensedLinearizedQP"]

FloatArray = NDArray[np.float64]

#: Multiply-adds of a dense product above which a constant operand with at most
#: :data:`SPARSE_DENSITY` nonzeros is used as a sparse matrix (below it the fixed cost of a
#: scipy.sparse product exceeds that of the dense BLAS product).
SPARSE_PRODUCT_MIN = 200_000

#: Largest fraction of nonzeros of a constant operand used as a sparse matrix.
SPARSE_DENSITY = 0.25


def product_operand(M: FloatArray, n_cols: int) -> Any:
    """``M`` (dense) as the left operand of products with ``n_cols`` dense columns.

    A CSR matrix when the dense product costs at least :data:`SPARSE_PRODUCT_MIN`
    multiply-adds and ``M`` has at most :data:`SPARSE_DENSITY` nonzeros, else ``M``; either
    way ``operand @ X`` is the dense array ``M @ X``.
    """
    rows, cols = M.shape
    if (
        rows * cols * n_cols >= SPARSE_PRODUCT_MIN
        and np.count_nonzero(M) <= SPARSE_DENSITY * M.size
    ):
        return sp.csr_matrix(M)
    return M


class CondensedLinearizedQP:
    r"""The QP of :class:`LinearizedQP` with the states eliminated (condensed form).

    The linearized dynamics fix the states given ``x_0 = \hat x`` and the inputs. With the block
    lower-bidiagonal :math:`L` (identity blocks on the diagonal, :math:`-A_k` below it,
    :math:`k = 1..N-1`), :math:`L\,(x_1, \dots, x_N) = \mathrm{blkdiag}(B_k)\,u + c
    + (A_0 \hat x, 0, \dots, 0)`, so one unit lower-triangular solve gives

    .. math::

        (x_1,\dots,x_N) = \Gamma u + \Phi_0 \hat x + \xi,\qquad
        y = M w + m_0(\hat x),\quad w = (u, \sigma),

    (:math:`\sigma` the slacks of the soft rows). The QP in ``w`` is
    :math:`\min \tfrac12 w^\top H_c w + q_c^\top w` with :math:`H_c = M^\top H M`,
    :math:`q_c = M^\top (H m_0 + q)` and the inequality rows :math:`C y \in [l, u]` of the
    sparse QP as :math:`C M w \in [l - C m_0, u - C m_0]` (the same rows in the same order, so
    the same multipliers). It is passed to the solver in Cholesky coordinates centred at a
    point :math:`\bar w`: with :math:`H_c = R^\top R`, :math:`z = R w`,
    :math:`q_z = R^{-\top} q_c` and :math:`\zeta = z - R\bar w`, the objective is
    :math:`\tfrac12 z^\top z + q_z^\top z = \tfrac12\zeta^\top\zeta + (R\bar w + q_z)^\top
    \zeta + \text{const}`, so the solver sees

    .. math::

        \min_\zeta\ \tfrac12 \zeta^\top \zeta + (R\bar w + q_z)^\top \zeta
        \quad\text{s.t.}\quad l - C m_0 - A_z R\bar w \le A_z \zeta
        \le u - C m_0 - A_z R\bar w,
        \qquad A_z = C M R^{-1}:

    the Hessian is the constant identity, so a new linearization is an update of ``A`` and
    the vectors only (for every backend). The SQP centres at its iterate (:math:`\zeta` is
    the step, the objective the predicted cost change); without :math:`\bar w` the centre is
    the unconstrained minimizer :math:`R\bar w = -q_z` (a projection, zero linear cost). The
    centring matters for solvers with relative stopping criteria: uncentred, the objective's
    dropped constant can be orders of magnitude larger than the cost (on the soft CSTR
    problem with an l1 weight of 1e3 the optimal value was -6.7e6 for a cost of 12.6, and
    clarabel stopped 1.3e-2 away from the optimal inputs). The multipliers of the
    eliminated equality rows follow from stationarity in the states,
    :math:`L^\top \lambda_{dyn} = -\omega`, :math:`\omega_k = (H y + q + C^\top \mu)_{x_k}`,
    and :math:`\lambda_{init} = A_0^\top \lambda_{dyn,0} - \omega_0` (robmpc's sign convention
    :math:`Hy + q + A^\top \lambda = 0`), which :meth:`expand` returns in the row order of
    the sparse QP.

    Cost per linearization: the solve with :math:`L` for :math:`N n_u + n_x + 1` right-hand
    sides, the products :math:`H M`, :math:`M^\top H M`, :math:`C M`, a Cholesky
    factorization of the :math:`n_w \times n_w` matrix :math:`H_c` and the product with
    :math:`R^{-1}`; meant for small problems (dense solvers such as DAQP). :math:`H` and the
    constraint rows :math:`C` are constant and sparse (block diagonal, a few entries per row),
    so :math:`H M` and :math:`C M` are sparse-times-dense products; the rest is dense. The
    solve with the unit lower block-bidiagonal :math:`L` (:math:`-A_k` at block
    :math:`(k, k-1)`) is one BLAS ``dtrsm`` call; the solve with :math:`L^\top` for the
    multipliers (only in :meth:`expand`), the block back substitution
    :math:`v_k \mathrel{+}= A_{k+1}^\top v_{k+1}`, is another (one right-hand side), so
    :math:`L^{-1}` itself is never formed.

    Parameters
    ----------
    lqp : LinearizedQP
        The sparse QP (its cost, sets, margins, soft rows and regularization are used as is).

    Raises
    ------
    ValidationError
        The condensed Hessian is not positive definite (e.g. soft rows without a quadratic
        penalty, ``soft.quadratic_weight = 0``, and no regularization): use the sparse form.
    """

    def __init__(self, lqp: LinearizedQP) -> None:
        self._trsm = solve_triangular
        self._dtrsm = dtrsm
        self.lqp = lqp
        nx, nu, N = lqp.nx, lqp.nu, lqp.horizon
        nX, nU, ns = (N + 1) * nx, N * nu, lqp.n_slack
        self.nw = nw = nU + ns
        n = lqp.n
        H = lqp.H.toarray()
        self._H = H
        # M (n, nw): u and slack rows are identities; the state rows 1..N get Gamma per QP
        M = np.zeros((n, nw))
        M[nX : nX + nU, :nU] = np.eye(nU)
        M[nX + nU :, nU:] = np.eye(ns)
        self._M = M
        ineq = lqp._ineq
        A = lqp.qp.A
        C = A[ineq.start : ineq.stop].toarray() if ineq.start < lqp.m else np.zeros((0, n))
        self._C = C
        # H and C are constant and sparse (block diagonal, a few entries per row): their
        # products with E (nw + nx + 1 columns) and with vectors are sparse where that pays
        nE = nw + nx + 1
        self._H_op = product_operand(H, nE)
        self._Cx = product_operand(np.ascontiguousarray(C[:, nx:nX]), nE)  # states 1..N
        self._H_vec = product_operand(H, 1)
        self._CT_vec = product_operand(np.ascontiguousarray(C.T), 1)
        self._Cx0 = np.ascontiguousarray(C[:, :nx])
        # E (n, nw + nx + 1): y = E (w, x0, 1); the x0 rows are [0 I 0], u and slack rows
        # identities, the state rows 1..N [Gamma 0 | Phi_0 | xi] (written per linearization)
        E = np.zeros((n, nw + nx + 1))
        E[:, :nw] = M
        E[:nx, nw : nw + nx] = np.eye(nx)
        self._E = E
        self._zcols = np.r_[0:nU, nw : nw + nx + 1]
        self._CE0 = C @ E  # its state columns are zero at construction
        self._l_ineq = lqp._l0s[ineq].copy()
        self._u_ineq = lqp._u0s[ineq].copy()
        self.m = mc = C.shape[0]
        self.n = nw
        # L: unit lower block-bidiagonal, -A_k at block (k, k-1); indices of those entries
        Nx = N * nx
        self._S = np.zeros((Nx, Nx))  # strictly lower part of L: -A_k at block (k, k-1)
        kk, ii, jj = np.meshgrid(np.arange(1, N), np.arange(nx), np.arange(nx), indexing="ij")
        self._Lr = (kk * nx + ii).reshape(-1)
        self._Lc = ((kk - 1) * nx + jj).reshape(-1)
        # right-hand sides [blkdiag(B_k) | A_0 in block 0 | c]; the entries outside those
        # blocks stay zero, the blocks are overwritten per linearization
        self._rhs = np.zeros((Nx, nU + nx + 1))
        kb, ib, jb = np.meshgrid(np.arange(N), np.arange(nx), np.arange(nu), indexing="ij")
        self._Br = (kb * nx + ib).reshape(-1)
        self._Bc = (kb * nu + jb).reshape(-1)
        # the solver's program: identity Hessian, dense constraint pattern (all entries kept)
        ones = np.ones((max(mc, 0), nw))
        Ad = sp.csc_matrix(ones)
        Ad.data[:] = 0.0
        lo = np.where(np.isfinite(self._l_ineq), 0.0, -np.inf)
        up = np.where(np.isfinite(self._u_ineq), 0.0, np.inf)
        self.qp = QP(sp.identity(nw, format="csc"), np.zeros(nw), Ad, lo, up)
        self._nx, self._nu, self._N, self._nX, self._nU = nx, nu, N, nX, nU
        self.n_states = nX  # the decision vector of the sparse QP is (states, w)
        self._state: dict[str, Any] | None = None
        self._eye_w = np.eye(nw)
        # a check of positive definiteness at zero Jacobians (H_c >= R-part > 0 if PD at all)
        Hc0 = M.T @ H @ M
        try:
            np.linalg.cholesky(Hc0)
        except np.linalg.LinAlgError:
            raise ValidationError(
                "form='condensed' needs a positive definite condensed Hessian; with soft "
                "constraints set SoftConstraints(quadratic_weight > 0) or a regularization, "
                "or use form='sparse'"
            ) from None

    def condense(
        self, A_stack: FloatArray, B_stack: FloatArray, c: FloatArray, q: FloatArray
    ) -> FloatArray:
        """Eliminate the states for Jacobians ``A, B``, offsets ``c (N, nx)`` and cost ``q``.

        Returns the CSC data ``Ax`` of the solver's constraint matrix (column-major, dense
        pattern); :meth:`vectors` gives the bounds for a measured state.
        """
        nx, nU, nw = self._nx, self._nU, self.nw
        A_stack, B_stack, c_s = self.lqp.scale_dynamics(A_stack, B_stack, c)
        assert c_s is not None
        c = c_s
        rhs = self._rhs
        rhs[self._Br, self._Bc] = B_stack.reshape(-1)
        rhs[:nx, nU : nU + nx] = A_stack[0]
        rhs[:, nU + nx] = c.reshape(-1)
        self._A_stack = A_stack
        Z = self._solve_L(A_stack, rhs)  # (N nx, nU + nx + 1): [Gamma | Phi_0 | xi]
        # y = E (w, x0, 1): E is constant but for the state rows 1..N
        E = self._E
        E[nx : self._nX, self._zcols] = Z
        HE = self._H_op @ E
        G = E.T @ HE
        Hc = G[:nw, :nw]
        Lc = np.linalg.cholesky(Hc)  # LinAlgError if not positive definite (caller's status)
        if not np.all(np.isfinite(Lc)):
            raise np.linalg.LinAlgError("condensed Hessian is not finite")
        # q_c(x0) = M'(H m0(x0) + q) = G[w, 1] + M'q + G[w, x0] x0
        qc0 = G[:nw, -1] + E[:, :nw].T @ q
        # C y = C E (w, x0, 1): only the state columns of C meet the changing rows of E
        CE = self._CE0 + self._Cx @ E[nx : self._nX]
        # z = Lc' w: q_z = Lc^-1 q_c, A_z = C M Lc^-T
        Li = self._dtrsm(1.0, Lc, self._eye_w, lower=1)
        AzT = Li @ CE[:, :nw].T  # A_z', row-major: its rows are the CSC columns of A_z
        Az = AzT.T
        self._state = {
            "Z": Z,
            "Lc": Lc,
            "Li": Li,
            "Az": Az,
            "qz0": Li @ qc0,
            "Qz": Li @ G[:nw, nw : nw + nx],
            "Cm0c": CE[:, -1],
            "CMx0": CE[:, nw : nw + nx],
            "q": q,
        }
        return AzT.reshape(-1)

    def vectors(
        self, x0: FloatArray, w_bar: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, l, u)`` of the solver's program for the measured state ``x0``.

        ``w_bar``: the centre :math:`\bar w` (inputs then slacks, e.g. those of the SQP
        iterate); None centres at the unconstrained minimizer, where ``q`` is zero.
        """
        s = self._state
        assert s is not None, "condense() first"
        x0 = self.lqp.initial_state(x0)
        qz = s["qz0"] + s["Qz"] @ x0
        if w_bar is None:
            zbar = -qz
            qp = np.zeros_like(qz)
        else:
            zbar = s["Lc"].T @ w_bar
            qp = zbar + qz
        s["zbar"] = zbar
        shift = s["Cm0c"] + s["CMx0"] @ x0 + s["Az"] @ zbar
        return qp, self._l_ineq - shift, self._u_ineq - shift

    def expand(
        self, z: FloatArray, mu: FloatArray | None, x0: FloatArray, q: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray | None]:
        r"""Decision vector and multipliers of the *sparse* QP from the condensed solution.

        ``z`` solves the centred program (:math:`\zeta` of the class notes), ``mu`` are its
        multipliers (the inequality rows of the sparse QP); returns ``(y, lambda)`` in the
        variable and row order of :class:`LinearizedQP` (``lambda`` None if ``mu`` is).
        """
        s = self._state
        assert s is not None
        nx, nU, nX, N = self._nx, self._nU, self._nX, self._N
        x0 = self.lqp.initial_state(x0)
        w = s["Li"].T @ (z + s["zbar"])
        Z = s["Z"]
        lqp = self.lqp
        y = np.empty(lqp.n)
        y[:nx] = x0
        y[nx:nX] = Z[:, :nU] @ w[:nU] + Z[:, nU : nU + nx] @ x0 + Z[:, -1]
        y[nX:] = w
        A0 = self._A_stack[0]
        if mu is None:
            return y, None
        mu = np.asarray(mu, dtype=float)
        g = self._H_vec @ y + (s["q"] if q is None else q)
        if mu.size:
            g += self._CT_vec @ mu
        om = g[:nX]
        lam_dyn = self._solve_LT(-om[nx:])
        lam_init = A0.T @ lam_dyn[:nx] - om[:nx]
        lam = np.concatenate([lam_init, lam_dyn, mu])
        assert lam.size == lqp.m and N >= 1
        return y, lam

    def _solve_L(self, A_stack: FloatArray, rhs: FloatArray) -> FloatArray:
        """``L^{-1} rhs`` (see the class notes): one BLAS-3 triangular solve.

        ``dtrsm`` directly, without a LAPACK wrapper: the unit diagonal is implied and ``_S``
        holds ``-A_k`` at block ``(k, k-1)``; one level-3 BLAS call for all right-hand sides
        instead of a block substitution.
        """
        S = self._S
        if self._N > 1:
            S[self._Lr, self._Lc] = -A_stack[1:].reshape(-1)
        return np.asarray(self._dtrsm(1.0, S, rhs, lower=1, diag=1), dtype=float)

    def _solve_LT(self, v: FloatArray) -> FloatArray:
        """``L^{-T} v`` for the Jacobians of the last :meth:`condense`.

        The block back substitution :math:`v_k \\mathrel{+}= A_{k+1}^\\top v_{k+1}` as one
        BLAS triangular solve with the transpose of the unit lower ``L`` (``_S`` still holds
        the last :meth:`condense`'s ``-A_k``).
        """
        rhs = np.asarray(v, dtype=float).reshape(-1, 1)
        out = self._dtrsm(1.0, self._S, rhs, lower=1, trans_a=1, diag=1)
        return np.asarray(out, dtype=float).reshape(-1)
