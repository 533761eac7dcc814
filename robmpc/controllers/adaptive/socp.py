r"""The SOCP of the adaptive tube with one fixed sparsity pattern (docs/theory.md §5.5).

Decision variables: the nominal states :math:`z_0..z_N` and inputs :math:`v_0..v_{N-1}`, the
tube sizes :math:`s_0..s_N`, the parametric terms :math:`t_0..t_{N-1}` and the point-estimate
prediction :math:`\hat z_1..\hat z_N` (:math:`\hat z_0 = x` is substituted). With
:math:`S = P^{1/2}`, the set :math:`E(c, \Sigma)` and the stage model of :class:`StageModel`:

.. math::

    \|S(x - z_0)\| &\le s_0, \\
    \|S(A_k(c) z_k + B_k(c) v_k + a_k(c) - z_{k+1})\| &\le s_{k+1} - \rho s_k - t_k
        - \bar w, \\
    \|S D_k(z_k, v_k) \Sigma^{1/2}\|_F &\le t_k, \\
    F_j z_k + \|P^{-1/2}F_j^T\| s_k \le f_j, \quad
    G_j v_k + \|P^{-1/2}K^T G_j^T\| s_k &\le g_j, \\
    \|S(z_N - x_r)\| \le \alpha, \quad s_N &\le \bar s,

plus the point-estimate prediction rows of the cost. These are the constraints of the problem
in docs/theory.md §5.5 with two exact eliminations: the mismatch bound :math:`r_k` is
substituted into the tube row (``info["mismatch"]`` reports the norm at the solution), and
:math:`\hat z_0 = x` into the cost and the first prediction row (the cost's linear term and
constant then depend on :math:`x`).

Fixed structure, changing values. :class:`robmpc.Solver` updates the *values* of ``P``,
``A`` and of the cone blocks in place (clarabel natively: ``Solver.solve(Ax=..., Gx=...,
g=...)``), so every coefficient that depends on :math:`c`, :math:`\Sigma^{1/2}`,
:math:`\hat\theta` or :math:`x` is written straight into the rows where it acts:
:math:`S A(c)`, :math:`S B(c)`, :math:`S a(c)` into the mismatch cones, the columns of
:math:`S D(z, v) \Sigma^{1/2}` into the parametric cones, :math:`S x` into the offset of the
initial cone, the point-estimate model into the linear prediction rows. Every block is stored
dense with explicit zeros (:class:`robmpc.transcription.PatternBuilder`), so the sparsity
pattern never changes and the problem is never rebuilt; :math:`P, K, \rho` are fixed offline.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.controllers.adaptive.design import TubeDesign, _sqrtm_psd
from robmpc.programs import SOCP, Layout, SecondOrderCone
from robmpc.transcription import PatternBuilder

__all__ = ["StageModel", "TubeSOCP"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class StageModel:
    r"""Stage-wise parameter-affine prediction model (linear, or a linearization).

    .. math::

        x_{k+1} = a_k + A_k x_k + B_k u_k + \sum_i \theta_i (d_{ik} + A_{ik} x_k + B_{ik} u_k),

    so :math:`D_k(x, u) = [d_{ik} + A_{ik} x + B_{ik} u]_i`.

    Attributes
    ----------
    A, B, a : ndarray (N, nx, nx), (N, nx, nu), (N, nx)
    Ai, Bi, di : ndarray (N, p, nx, nx), (N, p, nx, nu), (N, p, nx)
    """

    A: FloatArray
    B: FloatArray
    a: FloatArray
    Ai: FloatArray
    Bi: FloatArray
    di: FloatArray

    def at(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        r""":math:`(A_k(\theta), B_k(\theta), a_k(\theta))` for all stages."""
        A = self.A + np.einsum("i,kirc->krc", theta, self.Ai)
        B = self.B + np.einsum("i,kirc->krc", theta, self.Bi)
        a = self.a + np.einsum("i,kir->kr", theta, self.di)
        return A, B, a

    def D(self, k: int, x: FloatArray, u: FloatArray) -> FloatArray:
        """Regressor of stage ``k`` at ``(x, u)``, shape (nx, p)."""
        cols = self.di[k] + self.Ai[k] @ x + self.Bi[k] @ u
        return np.asarray(cols.T, dtype=float)


def _shift(sl: slice, offset: int) -> slice:
    """``sl`` moved by ``offset`` (dynamic offsets -> positions in the value vector)."""
    return slice(sl.start + offset, sl.stop + offset)


def _dynamic_stages(
    builder: PatternBuilder,
    r0: NDArray[np.int64],
    c0: NDArray[np.int64],
    shape: tuple[int, int],
) -> slice:
    """One dynamic dense block per stage at ``(r0[k], c0[k])``; their values as one slice.

    The values are stage-major and row-major inside a block, i.e. an array of shape
    ``(K, *shape)`` raveled.
    """
    start = builder.n_dynamic
    for r, c in zip(r0.tolist(), c0.tolist()):
        builder.dynamic(r, c, shape)
    return slice(start, builder.n_dynamic)


class TubeSOCP:
    r"""The SOCP of the module docstring, built once; per step only values change.

    Decision vector (:class:`robmpc.programs.Layout`): ``z`` (N+1, nx), ``v`` (N, nu), ``s`` (N+1),
    ``t`` (N), ``zh`` (N, nx) = :math:`\hat z_1..\hat z_N` (:math:`\hat z_0 = x` is
    substituted). Cones, with the set/estimate-dependent coefficients in their values:

    * :math:`\|S z_0 - S x\| \le s_0` (offset :math:`S x`);
    * :math:`\|S A_k(c) z_k + S B_k(c) v_k - S z_{k+1} + S a_k(c)\| \le s_{k+1} - \rho s_k
      - t_k - \bar w` (the mismatch :math:`r_k` of the module docstring is the norm; its
      epigraph variable is eliminated into the tube row);
    * :math:`\|\mathrm{vec}(S D_k(z_k, v_k)\Sigma^{1/2})\| \le t_k`, rows ordered
      :math:`(j, r)`: :math:`\sum_i \Sigma^{1/2}_{ij}(S A_{ik} z_k + S B_{ik} v_k +
      S d_{ik})_r`;
    * :math:`\|S z_N - S x_r\| \le \alpha`.

    Linear rows: the point-estimate prediction (equalities; row 0 has :math:`x` in its
    bound), the tightened state and input rows, :math:`s_N \le \bar s`. The cost is
    :math:`\frac12 y^T P y + q(x)^T y + \text{const}(x)` with a constant ``P``.

    Parameters
    ----------
    nx, nu, p, N : int
        State, input and parameter dimensions, horizon.
    design : TubeDesign
        :math:`K, \rho, \bar w, \alpha, \bar s` and the row factors of the tightening.
    S : ndarray (nx, nx)
        :math:`P^{1/2}` of the design's metric.
    Fx, fx, Gu, gu : ndarray
        State and input constraint rows (possibly empty).
    Q, R, Pf : ndarray
        Stage and terminal weights of the point-estimate prediction.
    x_r, u_r : ndarray
        Target of the terminal set.
    trust : bool
        Add the trust-region rows of the certified mode (:meth:`set_trust_region`).

    Attributes
    ----------
    program : robmpc.programs.SOCP
        The program, set up once; :meth:`load` writes the values of a step, :meth:`Ax`,
        :meth:`Gx` and :attr:`gvec` give them in the order the solver takes.
    layout : robmpc.programs.Layout
        The decision vector.
    """

    def __init__(
        self,
        nx: int,
        nu: int,
        p: int,
        N: int,
        design: TubeDesign,
        S: FloatArray,
        Fx: FloatArray,
        fx: FloatArray,
        Gu: FloatArray,
        gu: FloatArray,
        Q: FloatArray,
        R: FloatArray,
        Pf: FloatArray,
        x_r: FloatArray,
        u_r: FloatArray,
        trust: bool = False,
    ) -> None:
        self.nx, self.nu, self.p, self.N = nx, nu, p, N
        self.S = S
        self.K = K = design.K
        self.rho, self.w_bar = design.rho, design.w_bar
        self.x_r, self.u_r = x_r, u_r
        lay = Layout()
        self.layout = lay
        iz = lay.add("z", (N + 1, nx))
        iv = lay.add("v", (N, nu))
        i_s = lay.add("s", N + 1)
        it = lay.add("t", N)
        izh = lay.add("zh", (N, nx))  # zh_1 .. zh_N
        n = lay.size

        def z(k: int) -> int:
            return iz.start + k * nx

        def v(k: int) -> int:
            return iv.start + k * nu

        def zh(k: int) -> int:  # k = 1..N
            return izh.start + (k - 1) * nx

        ks = np.arange(N, dtype=np.int64)

        # ---- linear rows ----------------------------------------------------------------
        # every block is kept dense with explicit zeros (keep_zeros): the pattern never
        # depends on the values; the blocks written per step are dynamic
        A = PatternBuilder(n)
        lo: list[FloatArray] = []
        up: list[FloatArray] = []
        # zh_{k+1} - (A_h - B_h K) zh_k - B_h v_k - B_h K z_k = a_h  (zh_0 = x: row 0 has
        # (A_h - B_h K) x in its bound)
        m = A.add_rows(N * nx)
        self.rows_h = slice(m, m + N * nx)
        A.const(m, izh.start, np.eye(N * nx))
        # the three point-estimate blocks are consecutive dynamic values: one slice for load()
        off_h = A.n_dynamic
        for k in range(1, N):
            A.dynamic(m + k * nx, zh(k), (nx, nx))
        for k in range(N):
            A.dynamic(m + k * nx, v(k), (nx, nu))
        for k in range(N):
            A.dynamic(m + k * nx, z(k), (nx, nx))
        self.a_h = slice(off_h, A.n_dynamic)
        lo.append(np.zeros(N * nx))
        up.append(np.zeros(N * nx))
        # F z_k + cx s_k <= f   (k = 0..N)
        mx = Fx.shape[0]
        if mx:
            m = A.add_rows((N + 1) * mx)
            cx = design.state_row_norms[:, None]
            for k in range(N + 1):
                A.const(m + k * mx, z(k), Fx, keep_zeros=True)
                A.const(m + k * mx, i_s.start + k, cx, keep_zeros=True)
            lo.append(np.full((N + 1) * mx, -np.inf))
            up.append(np.tile(fx, N + 1))
        # G v_k + cu s_k <= g   (k = 0..N-1)
        mu = Gu.shape[0]
        if mu:
            m = A.add_rows(N * mu)
            cu = design.input_row_norms[:, None]
            for k in range(N):
                A.const(m + k * mu, v(k), Gu, keep_zeros=True)
                A.const(m + k * mu, i_s.start + k, cu, keep_zeros=True)
            lo.append(np.full(N * mu, -np.inf))
            up.append(np.tile(gu, N))
        # s_N <= s_bar
        m = A.add_rows(1)
        A.const(m, i_s.start + N, np.ones((1, 1)))
        lo.append(np.array([-np.inf]))
        up.append(np.array([design.s_bar]))
        # trust region (certified mode): xi_bar_k - delta <= (z_k, v_k) <= xi_bar_k + delta,
        # rows (k, [z_k; v_k]); the bounds are written every step (set_trust_region)
        self.rows_trust: slice | None = None
        if trust:
            nzv = nx + nu
            m = A.add_rows(N * nzv)
            self.rows_trust = slice(m, m + N * nzv)
            for k in range(N):
                A.const(m + k * nzv, z(k), np.eye(nx))
                A.const(m + k * nzv + nx, v(k), np.eye(nu))
            lo.append(np.full(N * nzv, -1.0))
            up.append(np.full(N * nzv, 1.0))
        matA = A.build()
        # value vector [constants, dynamic values]; A.data = vals[perm] (one gather per step)
        const, self.perm = A.gather()
        self.vals = np.concatenate([const, np.zeros(A.n_dynamic)])
        self.a_h = _shift(self.a_h, const.size)
        self._indices, self._indptr = matA.indices.copy(), matA.indptr.copy()
        self.shape = matA.shape
        self.l = np.concatenate(lo)
        self.u = np.concatenate(up)

        # ---- cone rows (stacked; cone i is a contiguous row range, its first row is "t") ---
        C = PatternBuilder(n)
        ranges: list[tuple[int, int]] = []
        g_parts: list[FloatArray] = []
        # ||S z_0 - S x|| <= s_0
        mc = C.add_rows(1 + nx)
        C.const(mc, i_s.start, np.ones((1, 1)))
        C.const(mc + 1, z(0), -S, keep_zeros=True)
        self.g_0 = slice(mc + 1, mc + 1 + nx)
        ranges.append((mc, mc + 1 + nx))
        g_parts.append(np.zeros(1 + nx))
        # mismatch: ||S A_k(c) z_k + S B_k(c) v_k - S z_{k+1} + S a_k(c)||
        #           <= s_{k+1} - rho s_k - t_k - w_bar
        d = 1 + nx
        mc = C.add_rows(N * d)
        rb = mc + ks * d
        for k in range(N):
            r = int(rb[k])
            C.const(r, i_s.start + k + 1, np.ones((1, 1)))
            C.const(r, i_s.start + k, np.full((1, 1), -design.rho), keep_zeros=True)
            C.const(r, it.start + k, -np.ones((1, 1)))
            C.const(r + 1, z(k + 1), -S, keep_zeros=True)
        self.c_rz = _dynamic_stages(C, rb + 1, iz.start + ks * nx, (nx, nx))
        self.c_rv = _dynamic_stages(C, rb + 1, iv.start + ks * nu, (nx, nu))
        self.g_r = (rb[:, None] + 1 + np.arange(nx)[None]).ravel()
        for k in range(N):
            ranges.append((int(rb[k]), int(rb[k]) + d))
            g_parts.append(np.concatenate([[-design.w_bar], np.zeros(nx)]))
        # parametric term: ||vec(S D_k(z_k, v_k) Sigma^{1/2})|| <= t_k, rows (j, r)
        d = 1 + nx * p
        mc = C.add_rows(N * d)
        rb = mc + ks * d
        for k in range(N):
            C.const(int(rb[k]), it.start + k, np.ones((1, 1)))
        self.c_tz = _dynamic_stages(C, rb + 1, iz.start + ks * nx, (nx * p, nx))
        self.c_tv = _dynamic_stages(C, rb + 1, iv.start + ks * nu, (nx * p, nu))
        self.g_t = (rb[:, None] + 1 + np.arange(nx * p)[None]).ravel()
        for k in range(N):
            ranges.append((int(rb[k]), int(rb[k]) + d))
            g_parts.append(np.zeros(d))
        # terminal: ||S z_N - S x_r|| <= alpha
        mc = C.add_rows(1 + nx)
        C.const(mc + 1, z(N), S, keep_zeros=True)
        ranges.append((mc, mc + 1 + nx))
        g_parts.append(np.concatenate([[design.alpha], -S @ x_r]))
        matC = C.build()
        const, perm_c = C.gather()
        self.cvals = np.concatenate([const, np.zeros(C.n_dynamic)])
        self.c_rz, self.c_rv, self.c_tz, self.c_tv = (
            _shift(sl, const.size) for sl in (self.c_rz, self.c_rv, self.c_tz, self.c_tv)
        )
        # the solver takes the cone values cone by cone (each cone's own CSC order):
        # positions of those entries in the CSC data of the stacked matrix
        lab = sp.csc_matrix(
            (np.arange(1, matC.nnz + 1, dtype=float), matC.indices, matC.indptr),
            shape=matC.shape,
        ).tocsr()
        cpos: list[NDArray[np.int64]] = []
        cpatterns = []
        for a, b in ranges:
            sub = lab[a:b].tocsc()
            sub.sort_indices()
            cpos.append((sub.data - 1.0).astype(np.int64))
            cpatterns.append((sub.indices.astype(np.int64), sub.indptr.astype(np.int64), sub.shape))
        self.cperm = perm_c[np.concatenate(cpos)]  # Gx = cvals[cperm], cone by cone
        self.gvec = np.concatenate(g_parts)

        # ---- cost ------------------------------------------------------------------------
        # stage 0: uh_0 = v_0 + K z_0 - K x (zh_0 = x); stages k >= 1: uh_k = M [v_k; zh_k;
        # z_k] with M = [I, -K, K]. q and the constant are affine / quadratic in (x, x_r, u_r).
        Pm = sp.lil_matrix((n, n))
        Lx = np.zeros((n, nx))
        Lu = np.zeros((n, nu))
        Lxx = np.zeros((n, nx))
        Wsum = np.zeros((nx, nx))  # weights of zh_1..zh_N
        for k in range(1, N + 1):
            W = Q if k < N else Pf
            sl = slice(zh(k), zh(k) + nx)
            Pm[sl, sl] = Pm[sl, sl].toarray() + 2.0 * W
            Lx[sl] += -2.0 * W
            Wsum += W
        idx0 = np.concatenate([np.arange(v(0), v(0) + nu), np.arange(z(0), z(0) + nx)])
        M0 = np.hstack([np.eye(nu), K])
        Pm[np.ix_(idx0, idx0)] = Pm[np.ix_(idx0, idx0)].toarray() + 2.0 * M0.T @ R @ M0
        Lu[idx0] += -2.0 * M0.T @ R
        Lxx[idx0] += -2.0 * M0.T @ R @ K
        M = np.hstack([np.eye(nu), -K, K])
        for k in range(1, N):
            idx = np.concatenate(
                [
                    np.arange(v(k), v(k) + nu),
                    np.arange(zh(k), zh(k) + nx),
                    np.arange(z(k), z(k) + nx),
                ]
            )
            Pm[np.ix_(idx, idx)] = Pm[np.ix_(idx, idx)].toarray() + 2.0 * M.T @ R @ M
            Lu[idx] += -2.0 * M.T @ R
        self._Lx, self._Lu, self._Lxx = Lx, Lu, Lxx
        self._rows0 = np.flatnonzero(np.any(Lxx != 0.0, axis=1))  # only (v_0, z_0) depend on x
        self._Lxx0 = Lxx[self._rows0]
        self._target_key: tuple[bytes, bytes] | None = None
        self._Qh, self._Rh = _sqrtm_psd(Q), _sqrtm_psd(R)
        self._W = np.vstack([self._Qh, self._Rh @ K])
        self._w_target = np.zeros(nx + nu)
        self._q_target = np.zeros(n)
        self._c_target = 0.0
        self._Wsum, self._RN, self._Q, self._R = Wsum, N * R, Q, R
        qv, self.objective_constant = self.cost_terms(np.zeros(nx), x_r, u_r)
        Pc = sp.csc_matrix(Pm)

        cones = []
        Gx = self.Gx()
        k0 = 0
        for (a, b), (ind, ptr, shp) in zip(ranges, cpatterns):
            nnz = int(ptr[-1])
            G = sp.csc_matrix((Gx[k0 : k0 + nnz], ind, ptr), shape=shp)
            cones.append(SecondOrderCone(G, self.gvec[a:b]))
            k0 += nnz
        self.program = SOCP(Pc, qv, self.matrix(), self.l, self.u, cones)
        prog = self.program
        if not (
            np.array_equal(prog.A.indices, self._indices)
            and np.array_equal(prog.A.indptr, self._indptr)
            and all(
                np.array_equal(c.G.indices, ind) and np.array_equal(c.G.indptr, ptr)
                for c, (ind, ptr, _) in zip(prog.cones, cpatterns)
            )
        ):  # pragma: no cover - the program must keep the patterns and their order
            raise RuntimeError("the SOCP changed the constraint pattern")
        self._prep_key: StageModel | None = None
        self._prep: tuple[FloatArray, ...] = ()
        # (stage model, centre bytes, sqrt-shape bytes) of the cone values the solver holds;
        # load() sets pending_key when it wrote new ones (the caller uploads Gx, then commits)
        self.cone_key: tuple[Any, bytes, bytes] | None = None
        self.pending_key: tuple[Any, bytes, bytes] | None = None

    def set_trust_region(self, Z: FloatArray, V: FloatArray, delta: float) -> None:
        r"""Bounds :math:`|(z_k, v_k) - (\bar z_k, \bar v_k)|_\infty \le \delta` (``k < N``)."""
        if self.rows_trust is None:  # pragma: no cover - only built in certified mode
            raise RuntimeError("this SOCP has no trust-region rows")
        centre = np.hstack([Z[: self.N], V[: self.N]]).ravel()
        self.l[self.rows_trust] = centre - delta
        self.u[self.rows_trust] = centre + delta

    def Gx_pending(self) -> FloatArray | None:
        """The cone matrix values if :meth:`load` changed them since the last commit."""
        return None if self.pending_key is None else self.Gx()

    def commit(self) -> None:
        """The solver now holds the values of the last :meth:`load`."""
        if self.pending_key is not None:
            self.cone_key, self.pending_key = self.pending_key, None

    def matrix(self) -> sp.csc_matrix:
        return sp.csc_matrix((self.Ax(), self._indices, self._indptr), shape=self.shape)

    def cost_terms(
        self, x: FloatArray, x_r: FloatArray, u_r: FloatArray
    ) -> tuple[FloatArray, float]:
        r"""Linear cost ``q`` and objective constant at the state ``x`` for the target.

        With :math:`\hat z_0 = x` substituted, the constant holds
        :math:`\|x - x_r\|_Q^2 + \sum_{k \ge 1}\|x_r\|_{W_k}^2 + N\|u_r\|_R^2` and the
        :math:`x`-parts of :math:`\|v_0 + K z_0 - K x - u_r\|_R^2`. The target parts are
        computed once per target; per state only the rows of :math:`(v_0, z_0)` change.
        """
        key = (x_r.tobytes(), u_r.tobytes())
        if self._target_key != key:
            self._q_target = self._Lx @ x_r + self._Lu @ u_r
            self._c_target = float(
                x_r @ self._Wsum @ x_r + u_r @ self._RN @ u_r - u_r @ self._R @ u_r
            )
            self._w_target = np.concatenate([-self._Qh @ x_r, self._Rh @ u_r])
            self._target_key = key
        q = self._q_target.copy()
        q[self._rows0] += self._Lxx0 @ x
        # ||x - x_r||_Q^2 + ||K x + u_r||_R^2 as the squared norm of [Q^1/2 (x - x_r);
        # R^1/2 (K x + u_r)] = W x + w (a sum of squares: no cancellation)
        w = self._W @ x + self._w_target
        return q, self._c_target + float(w @ w)

    def _prepare(self, tube: StageModel) -> tuple[FloatArray, ...]:
        r"""Metric-scaled, flattened stage data (cached per StageModel object).

        Also the point-estimate prediction rows as affine maps of :math:`\hat\theta`: with
        ``w = [1, theta]``, ``w @ H`` are the values of the blocks ``(B_h K - A_h)_{1..N-1},
        -B_h, -B_h K`` (contiguous in the value array) followed by the offsets ``a_h``, and
        ``w @ M0`` (rows reshaped) is :math:`A_h - B_h K` of stage 0 (its product with ``x``
        goes into the first bound).
        """
        if self._prep_key is tube:
            return self._prep
        S, K = self.S, self.K
        N, nx, nu, p = self.N, self.nx, self.nu, self.p
        SA = np.matmul(S, tube.A).reshape(N, nx * nx)
        SB = np.matmul(S, tube.B).reshape(N, nx * nu)
        Sa = tube.a @ S.T
        SAi = np.matmul(S, tube.Ai).reshape(N, p, nx * nx)
        SBi = np.matmul(S, tube.Bi).reshape(N, p, nx * nu)
        Sdi = tube.di @ S.T  # (N, p, nx)

        def blocks(A: FloatArray, B: FloatArray) -> FloatArray:
            BK = np.matmul(B, K)
            return np.concatenate([(BK[1:] - A[1:]).ravel(), -B.ravel(), -BK.ravel()])

        # rows [theta = 0 part; coefficients of theta_i] of [prediction values | offsets a_h]
        H = np.stack(
            [np.concatenate([blocks(tube.A, tube.B), tube.a.ravel()])]
            + [
                np.concatenate([blocks(tube.Ai[:, i], tube.Bi[:, i]), tube.di[:, i].ravel()])
                for i in range(p)
            ]
        )
        # rows (i, r) of [A_h - B_h K at theta = 0; its coefficients of theta_i], stage 0
        M0 = np.concatenate(
            [(tube.A[0] - tube.B[0] @ K)[None], tube.Ai[0] - np.matmul(tube.Bi[0], K)]
        ).reshape((p + 1) * nx, nx)
        self._prep = (SA, SB, Sa, SAi, SBi, Sdi, H, M0)
        self._prep_key = tube
        return self._prep

    def load(
        self,
        tube: StageModel,
        center: FloatArray,
        sqrt_shape: FloatArray,
        theta_hat: FloatArray,
        x: FloatArray,
    ) -> None:
        r"""Write the values that depend on the set, the point estimate, the stage model and x.

        Mismatch cones get ``S A_k(c)``, ``S B_k(c)`` and the offset ``S a_k(c)``; rows
        ``(k, j, r)`` of the parametric cones get :math:`\sum_i \Sigma^{1/2}_{ij} (S
        A_{ik})_r` (and the same for ``B`` and ``d``); the prediction rows get the
        point-estimate model; the initial cone the offset :math:`S x`. Only values change:
        every block is stored dense, explicit zeros included.
        """
        SA, SB, Sa, SAi, SBi, Sdi, H, M0 = self._prepare(tube)
        g = self.gvec
        key = (tube, center.tobytes(), sqrt_shape.tobytes())
        if self.cone_key is None or not (
            self.cone_key[0] is tube and self.cone_key[1:] == key[1:]
        ):  # the set (or the stage model) changed: new cone matrix values
            self.cone_key = None  # until commit(): an interrupted upload is redone next time
            cv = self.cvals
            cv[self.c_rz] = (SA + center @ SAi).ravel()
            cv[self.c_rv] = (SB + center @ SBi).ravel()
            g[self.g_r] = (Sa + center @ Sdi).ravel()
            ShT = sqrt_shape.T
            cv[self.c_tz] = np.matmul(ShT, SAi).ravel()
            cv[self.c_tv] = np.matmul(ShT, SBi).ravel()
            g[self.g_t] = np.matmul(ShT, Sdi).ravel()
            self.pending_key = key
        else:
            self.pending_key = None
        g[self.g_0] = self.S @ x
        # cost model with the point estimate: prediction rows affine in theta_hat
        w = np.concatenate([[1.0], theta_hat])
        hv = w @ H
        nh = self.a_h.stop - self.a_h.start
        self.vals[self.a_h] = hv[:nh]
        ah = hv[nh:]
        ah[: self.nx] += w @ (M0 @ x).reshape(self.p + 1, self.nx)
        self.l[self.rows_h] = ah
        self.u[self.rows_h] = ah

    def Ax(self) -> FloatArray:
        """CSC data of the linear constraint matrix (the order of ``program.A.data``)."""
        return np.asarray(self.vals[self.perm])

    def Gx(self) -> FloatArray:
        """Cone matrix values, cone by cone (the order of ``program.cone_values()[0]``)."""
        return np.asarray(self.cvals[self.cperm])

    def mismatch(
        self, parts: dict[str, FloatArray], tube: StageModel, center: FloatArray
    ) -> FloatArray:
        r""":math:`r_k = \|S(A_k(c) z_k + B_k(c) v_k + a_k(c) - z_{k+1})\|` of a solution."""
        A, B, a = tube.at(center)
        Z, V = parts["z"], parts["v"]
        e = np.einsum("kij,kj->ki", A, Z[:-1]) + np.einsum("kij,kj->ki", B, V) + a - Z[1:]
        return np.asarray(np.linalg.norm(e @ self.S.T, axis=1))
