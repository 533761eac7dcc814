"""Transcription of an :class:`robmpc.OCP` into the QP of the backend layer.

Both forms write the predicted states as an affine function of the decision vector ``z`` and
the measured state ``x_hat``,

.. math:: X = T z + T_p \\hat x + t, \\qquad U = T_u z,

with ``X = (x_0, ..., x_N)`` and ``U = (u_0, ..., u_{N-1})`` stacked:

* **sparse** (multiple shooting): ``z = (X, U, sigma)``, ``T``, ``T_u`` are selections,
  ``T_p = 0``, and the dynamics ``x_{k+1} - A x_k - B u_k = c`` (and ``x_0 = x_hat`` unless
  ``x_0`` is free) are equality rows. Matrices have ``O(N)`` non-zeros.
* **condensed** (single shooting): ``z = (U, sigma)`` or ``(x_0, U, sigma)`` when ``x_0`` is
  free (tube MPC), ``x_k = A^k x_0 + sum_{i<k} A^{k-1-i}(B u_i + c)``; dense ``O(N^2)``
  blocks, fewer variables.

With ``Y = (X, U)``, ``Y = M z + M_p \\hat x + m`` and the stacked weight ``W`` of the cost,
the cost ``(Y - Y_r)^T W (Y - Y_r)`` becomes ``1/2 z^T P z + q^T z + const`` with

.. math::

    P = 2 M^T W M,\\qquad
    q = 2 M^T W (M_p \\hat x + m) - 2 M^T W Y_r,

and each constraint row ``l <= C Y <= u`` becomes ``l - C(M_p x_hat + m) <= C M z <= ...``.
Everything except the vectors is built once; per step :meth:`Transcription.vectors` evaluates
the precomputed affine maps ``q = q_0 + Q_x x_hat + Q_r r``, ``l = l_0 + L_x x_hat``,
``u = u_0 + L_x x_hat`` (no matrix is rebuilt).

Two-sided constraints given as opposite row pairs (``Polytope.box``) are merged into single
rows ``l <= a^T y <= u`` (except softened rows, which keep one slack per row).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector
from robmpc.exceptions import OptionError, SetError
from robmpc.programs import QP, SOCP, SecondOrderCone

if TYPE_CHECKING:  # robmpc.ocp imports this package (OCP.transcribe, OCP.to_cvxpy)
    from robmpc.ocp import OCP

__all__ = ["InitialCone", "Transcription", "merge_opposite_rows", "transcribe"]

FloatArray = NDArray[np.float64]
Form = Literal["sparse", "condensed"]

#: Affine maps with at most this many entries are applied as dense arrays per step.
_DENSE_MAX = 40_000


def merge_opposite_rows(
    H: FloatArray, tol: float = 1e-12
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Pair rows ``H_j = -H_i``; return ``(upper_idx, lower_idx)`` of the merged rows.

    Merged row ``r`` is ``H[upper_idx[r]]`` with upper bound ``h[upper_idx[r]]`` and lower bound
    ``-h[lower_idx[r]]`` (``lower_idx[r] = -1``: no lower bound).
    """
    m = H.shape[0]
    used = np.zeros(m, dtype=bool)
    upper: list[int] = []
    lower: list[int] = []
    scale = max(1.0, float(np.max(np.abs(H)))) if H.size else 1.0
    for i in range(m):
        if used[i]:
            continue
        used[i] = True
        partner = -1
        for j in range(i + 1, m):
            if not used[j] and np.all(np.abs(H[j] + H[i]) <= tol * scale):
                partner = j
                used[j] = True
                break
        upper.append(i)
        lower.append(partner)
    return np.asarray(upper, dtype=np.int64), np.asarray(lower, dtype=np.int64)


def _check_pairs(
    name: str,
    bounds: FloatArray,
    up: NDArray[np.int64],
    lo: NDArray[np.int64],
    first_stage: int,
) -> None:
    """Raise :class:`SetError` when a merged row pair asks ``a^T y >= l`` with ``l > u``."""
    paired = lo >= 0
    if not np.any(paired):
        return
    ub = bounds[:, up[paired]]
    lb = -bounds[:, lo[paired]]
    bad = lb > ub
    if np.any(bad):
        k, r = (int(i) for i in np.argwhere(bad)[0])
        i, j = int(up[paired][r]), int(lo[paired][r])
        raise SetError(
            f"the {name} constraints at stage {first_stage + k} are empty: row {i} asks "
            f"a^T y <= {ub[k, r]:.6g} and the opposite row {j} asks a^T y >= {lb[k, r]:.6g}; "
            f"{name}_set is empty (e.g. Polytope.box with lb > ub) or its tightening margins "
            "exceed it"
        )


@dataclass
class _Rows:
    """A block of constraint rows ``l0 + Lx x <= C z_core (- sigma) <= u0 + Lx x``."""

    name: str
    C: sp.csr_matrix
    l0: FloatArray
    u0: FloatArray
    Lx: sp.csr_matrix
    soft: bool = False
    stages: int = 0  # number of stages (for reshaping slacks)


def _stage_rows(
    name: str,
    Hm: FloatArray,
    bounds: FloatArray,
    sel: sp.csr_matrix,
    shift_x: sp.csr_matrix,
    shift_c: FloatArray,
    soft: bool,
    first_stage: int = 0,
) -> _Rows:
    """Rows ``Hm y_k <= bounds[k]`` for stages k stacked in ``sel`` (y_k = sel_k z + ...).

    ``bounds`` (K, m) right-hand sides; ``sel`` (K*n, ncore), ``shift_x`` (K*n, nx),
    ``shift_c`` (K*n,) the affine part of the stacked stage vectors.
    """
    K, _ = bounds.shape
    if soft:
        up = np.arange(Hm.shape[0])
        lo = -np.ones(Hm.shape[0], dtype=np.int64)
    else:
        up, lo = merge_opposite_rows(Hm)
        _check_pairs(name, bounds, up, lo, first_stage)
    Hmm = Hm[up]
    blk = sp.kron(sp.identity(K, format="csr"), sp.csr_matrix(Hmm), format="csr")
    C = (blk @ sel).tocsr()
    Lx = (-(blk @ shift_x)).tocsr()
    off = -(blk @ shift_c)
    u0 = bounds[:, up].reshape(-1) + off
    lb = np.where(lo[None, :] >= 0, -bounds[:, np.maximum(lo, 0)], -np.inf)
    l0 = lb.reshape(-1) + off
    return _Rows(name, C, l0, u0, Lx, soft, K)


@dataclass(eq=False)
class Transcription:
    """QP data of an OCP with the affine maps of its x0/reference-dependent vectors.

    Attributes
    ----------
    ocp : OCP
    form : {"sparse", "condensed"}
    P, A : scipy.sparse.csc_matrix
        Hessian (full symmetric) and constraint matrix, fixed.
    q0, l0, u0 : ndarray
        Constant parts of the vectors.
    q_x, q_r, L_x : scipy.sparse.csr_matrix
        ``q = q0 + q_x x_hat + q_r r``, ``l = l0 + L_x x_hat``, ``u = u0 + L_x x_hat`` with
        ``r = (vec(state_reference), vec(input_reference))``.
    n_core : int
        Number of state/input (and free x0) variables; slacks follow.
    slack : slice
        Slack variables (empty without soft constraints).
    rows : dict[str, slice]
        Row ranges of the constraint blocks ("initial", "dynamics", "initial_set", "state",
        "input", "terminal", "slack_bounds").
    """

    ocp: OCP
    form: str
    P: sp.csc_matrix
    A: sp.csc_matrix
    q0: FloatArray
    q_x: sp.csr_matrix
    q_r: sp.csr_matrix
    l0: FloatArray
    u0: FloatArray
    L_x: sp.csr_matrix
    T: sp.csr_matrix
    T_p: sp.csr_matrix
    t: FloatArray
    T_u: sp.csr_matrix
    n_core: int
    slack: slice
    rows: dict[str, slice]
    soft_rows: dict[str, tuple[slice, int]]
    initial_cone: InitialCone | None = None

    def __post_init__(self) -> None:
        # hot-path operators: small maps as dense arrays (a dense mat-vec has a far smaller
        # fixed overhead than a scipy.sparse one), selections as slices
        def op(M: sp.csr_matrix) -> Any:
            if M.nnz == 0:
                return None
            return M.toarray() if M.shape[0] * M.shape[1] <= _DENSE_MAX else M

        self._q_r = op(self.q_r)
        # cache of q0 + q_r r for the last reference values: (dtype and size of r, bytes of r,
        # the q0 it was built on, q0 + q_r r), one tuple so that a read sees a consistent entry
        # when threads share the transcription; references rarely change between steps, and a
        # sparse q_r (condensed, long horizon) is an expensive product
        self._qr_cache: tuple[str, bytes, Any, FloatArray] | None = None
        self._q_x = op(self.q_x)
        self._L_x = op(self.L_x)
        self._T_p = op(self.T_p)
        nX = (self.ocp.horizon + 1) * self.ocp.nx
        nU = self.ocp.horizon * self.ocp.nu
        self._sel = self.form == "sparse"
        self._nX, self._nU = nX, nU
        self._T = None if self._sel else op(self.T)
        self._T_u = None if self._sel else op(self.T_u)

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.P.shape[0])

    @property
    def m(self) -> int:
        """Number of constraint rows."""
        return int(self.A.shape[0])

    def _refs(
        self, state_reference: ArrayLike | None, input_reference: ArrayLike | None
    ) -> FloatArray:
        xr, ur = self.ocp.references(state_reference, input_reference)
        return np.concatenate([xr.reshape(-1), ur.reshape(-1)])

    def vectors(
        self,
        x0: ArrayLike,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, l, u)`` for measured state ``x0`` and references (None: the OCP's own).

        ``q0 + q_r r`` is cached for the last reference values (compared by value, so
        unchanged references skip the product): ``q0`` may be replaced but is not to be
        changed in place. The returned arrays are fresh on every call.
        """
        if check:
            x = as_vector("x0", x0, self.ocp.nx)
            r = self._refs(state_reference, input_reference)
        else:  # hot path: x0 a float vector, references None or validated arrays
            x = x0  # type: ignore[assignment]
            xr = self.ocp.state_reference if state_reference is None else state_reference
            ur = self.ocp.input_reference if input_reference is None else input_reference
            r = np.concatenate([np.ravel(xr), np.ravel(ur)])  # type: ignore[arg-type]
        if self._q_r is None:
            qr = self.q0
        else:
            kind, rb, q0 = r.dtype.char + str(r.size), r.tobytes(), self.q0
            c = self._qr_cache
            if c is not None and c[2] is q0 and c[1] == rb and c[0] == kind:
                qr = c[3]
            else:
                qr = q0 + self._q_r @ r
                self._qr_cache = (kind, rb, q0, qr)
        # a fresh q every call (the cache and q0 are never handed out)
        q = qr + self._q_x @ x if self._q_x is not None else qr.copy()
        if self._L_x is None:
            return q, self.l0.copy(), self.u0.copy()
        shift = self._L_x @ x
        return q, self.l0 + shift, self.u0 + shift

    def qp(
        self,
        x0: ArrayLike,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> Any:
        """A :class:`robmpc.QP` for ``x0`` (and references); see :meth:`program`."""
        if self.initial_cone is not None:
            raise SetError("an ellipsoidal initial_set needs Transcription.program (an SOCP)")
        q, l, u = self.vectors(x0, state_reference, input_reference)
        return QP(self.P, q, self.A, l, u, check_convexity=False)

    def program(
        self,
        x0: ArrayLike,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> Any:
        """:meth:`qp`, or with an ellipsoidal initial set the :class:`~robmpc.programs.SOCP`."""
        cone = self.initial_cone
        if cone is None:
            return self.qp(x0, state_reference, input_reference)
        q, l, u = self.vectors(x0, state_reference, input_reference)
        soc = SecondOrderCone(cone.G, cone.offset(np.asarray(x0, dtype=float)))
        return SOCP(self.P, q, self.A, l, u, [soc], check_convexity=False)

    def unpack(
        self, z: ArrayLike, x0: ArrayLike
    ) -> tuple[FloatArray, FloatArray, dict[str, FloatArray]]:
        """States (N+1, nx), inputs (N, nu) and slacks {"state": (K, m), "terminal": (m,)}."""
        zv = np.asarray(z, dtype=float)
        x = np.asarray(x0, dtype=float)
        N, nx, nu = self.ocp.horizon, self.ocp.nx, self.ocp.nu
        core = zv[: self.n_core]
        if self._sel:  # sparse form: states and inputs are the first variables
            X = core[: self._nX].copy()
            U = core[self._nX : self._nX + self._nU].copy()
        else:
            X = self._T @ core + self.t
            U = self._T_u @ core
            if self._T_p is not None:
                X = X + self._T_p @ x
        slacks: dict[str, FloatArray] = {}
        for name, (sl, stages) in self.soft_rows.items():
            s = zv[sl]
            slacks[name] = s.reshape(stages, -1) if stages > 1 else s
        return X.reshape(N + 1, nx), U.reshape(N, nu), slacks

    def objective_constant(
        self,
        x0: ArrayLike,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> float:
        """Constant dropped from the QP objective: OCP cost = QP objective + this."""
        # evaluate J at z = 0 directly (cheap, O(N))
        x = np.asarray(x0, dtype=float)
        X0, U0, _ = self.unpack(np.zeros(self.n), x)
        xr, ur = self.ocp.references(state_reference, input_reference)
        return self.ocp.cost.trajectory_cost(X0, U0, xr, ur)


def _stacked_weight(ocp: OCP) -> sp.csr_matrix:
    """Weight W of Y = (X, U): blockdiag(Q,...,Q,P), blockdiag(R), cross S (k < N)."""
    N = ocp.horizon
    c = ocp.cost
    assert c.P is not None
    Wxx = sp.block_diag([sp.kron(sp.identity(N), c.Q), sp.csr_matrix(c.P)])
    Wuu = sp.kron(sp.identity(N), c.R)
    if c.S is None:
        return sp.block_diag([Wxx, Wuu], format="csr")
    Sx = sp.vstack([sp.kron(sp.identity(N), c.S), sp.csr_matrix((ocp.nx, N * ocp.nu))])
    return sp.bmat([[Wxx, Sx], [Sx.T, Wuu]], format="csr")


def transcribe(ocp: OCP, form: Form = "sparse") -> Transcription:
    """Transcribe ``ocp`` into QP data (see the module docstring).

    Parameters
    ----------
    ocp : OCP
    form : {"sparse", "condensed"}
        Multiple shooting (states and inputs as variables) or single shooting (inputs only,
        plus ``x_0`` when it is free).
    """
    if form not in ("sparse", "condensed"):
        raise OptionError(f"form must be 'sparse' or 'condensed', got {form!r}")
    N, nx, nu = ocp.horizon, ocp.nx, ocp.nu
    A, B, c = ocp.A, ocp.B, ocp.c
    free_x0 = ocp.free_initial_state
    nX, nU = (N + 1) * nx, N * nu
    blocks: list[_Rows] = []
    if form == "sparse":
        n_core = nX + nU
        T = sp.hstack([sp.identity(nX), sp.csr_matrix((nX, nU))], format="csr")
        Tu = sp.hstack([sp.csr_matrix((nU, nX)), sp.identity(nU)], format="csr")
        Tp = sp.csr_matrix((nX, nx))
        t = np.zeros(nX)
        if not free_x0:
            C0 = T[:nx]
            blocks.append(
                _Rows("initial", C0, np.zeros(nx), np.zeros(nx), sp.identity(nx, format="csr"))
            )
        Dx = sp.kron(sp.eye(N, N + 1, k=1), sp.identity(nx)) - sp.kron(sp.eye(N, N + 1), A)
        Du = -sp.kron(sp.identity(N), B)
        Cd = sp.hstack([Dx, Du], format="csr")
        cc = np.tile(c, N)
        blocks.append(_Rows("dynamics", Cd, cc, cc.copy(), sp.csr_matrix((N * nx, nx))))
    else:
        Phi = np.zeros((nX, nx))
        Gam = np.zeros((nX, nU))
        d = np.zeros(nX)
        Phi[:nx] = np.eye(nx)
        for k in range(N):
            r0, r1 = k * nx, (k + 1) * nx
            Phi[r1 : r1 + nx] = A @ Phi[r0:r1]
            Gam[r1 : r1 + nx] = A @ Gam[r0:r1]
            Gam[r1 : r1 + nx, k * nu : (k + 1) * nu] = B
            d[r1 : r1 + nx] = A @ d[r0:r1] + c
        if free_x0:
            n_core = nx + nU
            T = sp.csr_matrix(np.hstack([Phi, Gam]))
            Tu = sp.hstack([sp.csr_matrix((nU, nx)), sp.identity(nU)], format="csr")
            Tp = sp.csr_matrix((nX, nx))
        else:
            n_core = nU
            T = sp.csr_matrix(Gam)
            Tu = sp.identity(nU, format="csr")
            Tp = sp.csr_matrix(Phi)
        t = d
    omega = slice(n_core, n_core)
    if ocp.lifted is not None:
        # x - z_0 = sum_i G_i w_i, H_W w_i <= h_W (lifted representation of Z)
        L = ocp.lifted
        n_gen, _, nw = L.generators.shape
        n_w = n_gen * nw
        T = sp.hstack([T, sp.csr_matrix((nX, n_w))], format="csr")
        Tu = sp.hstack([Tu, sp.csr_matrix((nU, n_w))], format="csr")
        omega = slice(n_core, n_core + n_w)
        n_core += n_w
        for b in blocks:  # dynamics rows built before: pad with the new columns
            b.C = sp.hstack([b.C, sp.csr_matrix((b.C.shape[0], n_w))], format="csr")
        Gcat = np.hstack(list(L.generators))  # (nx, s*nw)
        C0 = (T[:nx] + sp.hstack([sp.csr_matrix((nx, omega.start)), sp.csr_matrix(Gcat)])).tocsr()
        blocks.append(
            _Rows("initial_set", C0, np.zeros(nx), np.zeros(nx), sp.identity(nx, format="csr"))
        )
        HW, hW = L.H_W, L.h_W
        CW = sp.hstack(
            [sp.csr_matrix((n_gen * HW.shape[0], omega.start)), sp.kron(sp.identity(n_gen), HW)],
            format="csr",
        )
        mw = CW.shape[0]
        blocks.append(
            _Rows(
                "initial_W", CW, np.full(mw, -np.inf), np.tile(hW, n_gen), sp.csr_matrix((mw, nx))
            )
        )
    elif free_x0 and ocp.initial_ellipsoid is None:
        assert ocp.Hz is not None and ocp.hz is not None
        Hz = ocp.Hz
        C0 = (sp.csr_matrix(Hz) @ T[:nx]).tocsr()
        mz = Hz.shape[0]
        blocks.append(_Rows("initial_set", C0, -ocp.hz, np.full(mz, np.inf), sp.csr_matrix(Hz)))
    soft = ocp.soft_state
    if ocp.F is not None:
        assert ocp.f is not None
        k0 = 0 if free_x0 else 1
        bounds = ocp.tightened_state_bounds()
        assert bounds is not None
        rs = slice(k0 * nx, nX)
        blocks.append(
            _stage_rows("state", ocp.F, bounds[k0:], T[rs], Tp[rs], t[rs], soft is not None, k0)
        )
    if ocp.G is not None:
        gb = ocp.tightened_input_bounds()
        assert gb is not None
        blocks.append(
            _stage_rows("input", ocp.G, gb, Tu, sp.csr_matrix((nU, nx)), np.zeros(nU), False)
        )
    if ocp.Hf is not None:
        assert ocp.hf is not None
        rs = slice(N * nx, nX)
        blocks.append(
            _stage_rows(
                "terminal",
                ocp.Hf,
                ocp.hf[None, :],
                T[rs],
                Tp[rs],
                t[rs],
                soft is not None and soft.terminal,
                N,
            )
        )
    # slacks: one per soft row
    n_slack = sum(b.C.shape[0] for b in blocks if b.soft)
    n = n_core + n_slack
    mats, l0s, u0s, lxs = [], [], [], []
    rows: dict[str, slice] = {}
    soft_rows: dict[str, tuple[slice, int]] = {}
    r = 0
    s_off = n_core
    for b in blocks:
        mb = b.C.shape[0]
        if b.soft:
            S = sp.hstack(
                [
                    sp.csr_matrix((mb, s_off)),
                    -sp.identity(mb),
                    sp.csr_matrix((mb, n - s_off - mb)),
                ]
            )
            soft_rows[b.name] = (slice(s_off, s_off + mb), b.stages)
            s_off += mb
            mats.append(sp.hstack([b.C, S.tocsr()[:, n_core:]], format="csr"))
        else:
            mats.append(sp.hstack([b.C, sp.csr_matrix((mb, n_slack))], format="csr"))
        l0s.append(b.l0)
        u0s.append(b.u0)
        lxs.append(b.Lx)
        rows[b.name] = slice(r, r + mb)
        r += mb
    if n_slack:
        mats.append(sp.hstack([sp.csr_matrix((n_slack, n_core)), sp.identity(n_slack)]).tocsr())
        l0s.append(np.zeros(n_slack))
        u0s.append(np.full(n_slack, np.inf))
        lxs.append(sp.csr_matrix((n_slack, nx)))
        rows["slack_bounds"] = slice(r, r + n_slack)
    if mats:
        Amat = sp.vstack(mats, format="csc")
        l0 = np.concatenate(l0s)
        u0 = np.concatenate(u0s)
        Lx = sp.vstack(lxs, format="csr")
    else:  # unconstrained condensed problem
        Amat = sp.csc_matrix((0, n))
        l0 = u0 = np.zeros(0)
        Lx = sp.csr_matrix((0, nx))
    # cost
    W2 = 2.0 * _stacked_weight(ocp)
    M = sp.vstack([T, Tu], format="csr")  # (nX+nU, n_core)
    MtW = (M.T @ W2).tocsr()
    Pcore = (MtW @ M).tocsc()
    Pcore = 0.5 * (Pcore + Pcore.T)
    Mp = sp.vstack([Tp, sp.csr_matrix((nU, nx))], format="csr")
    m_aff = np.concatenate([t, np.zeros(nU)])
    q_core0 = MtW @ m_aff
    q_core_x = (MtW @ Mp).tocsr()
    q_core_r = (-MtW).tocsr()
    if n_slack:
        assert soft is not None
        Ps = sp.identity(n_slack) * (2.0 * soft.quadratic_weight)
        P = sp.block_diag([Pcore, Ps], format="csc")
        q0 = np.concatenate([q_core0, np.full(n_slack, soft.weight)])
        q_x = sp.vstack([q_core_x, sp.csr_matrix((n_slack, nx))], format="csr")
        q_r = sp.vstack([q_core_r, sp.csr_matrix((n_slack, nX + nU))], format="csr")
    else:
        P = Pcore.tocsc()
        q0 = np.asarray(q_core0, dtype=float)
        q_x, q_r = q_core_x, q_core_r
    q_x.eliminate_zeros()
    P.sort_indices()
    Amat.sort_indices()
    return Transcription(
        ocp=ocp,
        form=form,
        P=P,
        A=Amat,
        q0=np.asarray(q0, dtype=float),
        q_x=q_x,
        q_r=q_r,
        l0=l0,
        u0=u0,
        L_x=Lx,
        T=T,
        T_p=Tp,
        t=t,
        T_u=Tu,
        n_core=n_core,
        slack=slice(n_core, n),
        rows=rows,
        soft_rows=soft_rows,
        initial_cone=_initial_cone(ocp, T[:nx], n),
    )


@dataclass(frozen=True, eq=False)
class InitialCone:
    """``x_hat - x_0 in E(c, S)`` as ``||R (x_hat - x_0 - c)|| <= 1``, ``R^T R = S^{-1}``.

    The cone block is ``s = G z + g0 + g_x x_hat`` (row 0 the constant 1); only the offset
    depends on ``x_hat`` (docs/theory.md §10.2).
    """

    G: sp.csc_matrix
    g0: FloatArray
    g_x: FloatArray

    def offset(self, x0: FloatArray) -> FloatArray:
        """``g0 + g_x x_hat``."""
        return self.g0 + self.g_x @ x0


def _initial_cone(ocp: OCP, T0: sp.csr_matrix, n: int) -> InitialCone | None:
    """The cone of an ellipsoidal initial set (None for the other initial conditions)."""
    Z = ocp.initial_ellipsoid
    if Z is None:
        return None
    nx = ocp.nx
    lam, V = np.linalg.eigh(np.asarray(Z.shape, dtype=float))
    R = (V / np.sqrt(lam)).T  # R^T R = S^{-1}
    T0n = sp.hstack([T0, sp.csr_matrix((nx, n - T0.shape[1]))], format="csr")
    G = sp.vstack([sp.csr_matrix((1, n)), sp.csr_matrix(-R) @ T0n], format="csc")
    g0 = np.concatenate([[1.0], -R @ np.asarray(Z.center, dtype=float)])
    return InitialCone(G, g0, np.vstack([np.zeros((1, nx)), R]))
