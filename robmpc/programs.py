"""Convex programs handed to the solver backends: :class:`QP`, :class:`SOCP` and :class:`Layout`.

A QP is

.. math::

    \\min_x \\tfrac12 x^\\top P x + q^\\top x \\quad \\text{s.t.} \\quad l \\le A x \\le u,

with rows ``l_i = u_i`` being equalities and ``l_i = -inf`` / ``u_i = +inf`` one-sided or free
rows. An SOCP adds second-order-cone blocks

.. math::

    \\| G_{1:} x + g_{1:} \\|_2 \\le G_0 x + g_0 .

Matrices are stored as ``scipy.sparse`` CSC with sorted indices; ``P`` is stored *full
symmetric* (both triangles). The CSC data arrays ``program.P.data`` and ``program.A.data`` define
the order of the raw value updates ``Px`` / ``Ax`` accepted by :class:`robmpc.Solver`. Explicit
zeros of sparse input are kept, so a sparsity pattern (e.g. of Jacobians that are zero at the
linearization point) survives construction.
"""

from __future__ import annotations

import io
import math
import pickle
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError, ValidationError

__all__ = [
    "QP",
    "SOCP",
    "Layout",
    "RotatedSecondOrderCone",
    "SecondOrderCone",
    "cones_with_values",
]

FloatArray = NDArray[np.float64]

#: Above this size the PSD check of P avoids a dense eigendecomposition.
_DENSE_EIG_MAX_N = 600


# ----------------------------------------------------------------------------------------------
# matrix helpers
# ----------------------------------------------------------------------------------------------


def _as_csc(name: str, M: Any, shape: tuple[int | None, int | None]) -> sp.csc_matrix:
    """Convert dense or sparse ``M`` to a float CSC matrix with sorted, unique indices.

    Explicit zeros of sparse input are kept (they are part of the sparsity pattern).
    """
    if sp.issparse(M):
        try:
            out = sp.csc_matrix(M, dtype=float, copy=True)
        except (TypeError, ValueError) as exc:
            raise DimensionError(f"{name} must be a numeric matrix") from exc
        out.sum_duplicates()
        out.sort_indices()
    else:
        try:
            arr = np.asarray(M, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DimensionError(
                f"{name} must be a numeric matrix, got {type(M).__name__}"
            ) from exc
        if arr.ndim == 1 and shape[1] is not None and shape[1] == arr.shape[0] and shape[0] == 1:
            arr = arr.reshape(1, -1)
        if arr.ndim == 0 and shape == (1, 1):
            arr = arr.reshape(1, 1)
        if arr.ndim != 2:
            raise DimensionError(f"{name} must be a 2-D array, got shape {arr.shape}")
        out = sp.csc_matrix(arr)
    for axis, want in enumerate(shape):
        if want is not None and out.shape[axis] != want:
            expected = tuple("?" if s is None else s for s in shape)
            raise DimensionError(f"{name} must have shape {expected}, got {out.shape}")
    if out.nnz and not np.all(np.isfinite(out.data)):
        raise DimensionError(f"{name} contains NaN or inf; pass finite values")
    out.indices = out.indices.astype(np.int64, copy=False)
    out.indptr = out.indptr.astype(np.int64, copy=False)
    return out


def _symmetrize_keep_pattern(P: sp.csc_matrix) -> sp.csc_matrix:
    """Return ``(P + P^T) / 2`` on the union pattern of P and P^T, keeping explicit zeros."""
    coo = P.tocoo()
    rows = np.concatenate([coo.row, coo.col])
    cols = np.concatenate([coo.col, coo.row])
    data = 0.5 * np.concatenate([coo.data, coo.data])
    out = sp.csc_matrix((data, (rows, cols)), shape=P.shape)  # sums duplicates, keeps zeros
    out.sort_indices()
    out.indices = out.indices.astype(np.int64, copy=False)
    out.indptr = out.indptr.astype(np.int64, copy=False)
    return out


def _check_symmetric_sparse(name: str, P: sp.csc_matrix, rtol: float = 1e-8) -> sp.csc_matrix:
    scale = max(1.0, float(np.max(np.abs(P.data)))) if P.nnz else 1.0
    diff = P - P.T
    err = float(np.max(np.abs(diff.data))) if diff.nnz else 0.0
    if err > rtol * scale:
        hint = ""
        if sp.tril(P, -1).nnz == 0 and sp.triu(P, 1).nnz > 0:
            hint = (
                "; it looks upper triangular: robmpc takes the full symmetric matrix, "
                "pass P + scipy.sparse.triu(P, 1).T"
            )
        raise ValidationError(f"{name} must be symmetric (max |P - P^T| = {err:.3g}){hint}")
    if err == 0.0 and _pattern_symmetric(P):
        return P
    return _symmetrize_keep_pattern(P)


def _pattern_symmetric(P: sp.csc_matrix) -> bool:
    T = P.T.tocsc()
    T.sort_indices()
    return bool(np.array_equal(T.indptr, P.indptr) and np.array_equal(T.indices, P.indices))


def _min_eig_lower_bound_gershgorin(P: sp.csc_matrix) -> float:
    """Gershgorin lower bound on the smallest eigenvalue of symmetric ``P``."""
    d = P.diagonal()
    absrow = np.asarray(abs(P).sum(axis=0)).ravel()
    radius = absrow - np.abs(d)
    return float(np.min(d - radius)) if d.size else 0.0


def _negative_pivots(P: sp.csc_matrix, delta: float) -> int | None:
    """Number of nonpositive pivots of an LDL^T factorization of ``P + delta I``.

    SuperLU in symmetric mode with ``diag_pivot_thresh = 0`` factors ``Q^T (P + delta I) Q`` as
    ``L D L^T`` (a symmetric permutation ``Q``); by Sylvester's law of inertia the number of
    nonpositive pivots is the number of eigenvalues ``<= -delta``. Returns None when SuperLU had
    to pivot off the diagonal (then the count says nothing).
    """
    from scipy.sparse.linalg import splu

    n = P.shape[0]
    M = (P + delta * sp.eye(n, format="csc")).tocsc()
    try:
        lu = splu(
            M,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError:  # exactly singular: an eigenvalue at -delta
        return 1
    if not np.array_equal(lu.perm_r, lu.perm_c):
        return None
    return int(np.count_nonzero(lu.U.diagonal() <= 0.0))


def _smallest_eigenvalue_sparse(P: sp.csc_matrix) -> float:
    from scipy.sparse.linalg import ArpackNoConvergence, eigsh

    n = P.shape[0]
    try:
        vals = eigsh(P, k=1, which="SA", tol=1e-6, maxiter=10 * n, return_eigenvectors=False)
        return float(vals[0])
    except ArpackNoConvergence as exc:  # pragma: no cover - rare
        return float(np.min(exc.eigenvalues)) if exc.eigenvalues.size else 0.0


def check_psd_sparse(name: str, P: sp.csc_matrix, tol: float = 1e-9) -> None:
    """Raise :class:`ValidationError` unless symmetric ``P`` is positive semidefinite.

    Cheapest test first:

    1. a Gershgorin bound accepts diagonally dominant matrices (the usual diagonal or
       block-diagonal MPC weights) without any factorization;
    2. ``n <= 600``: a dense eigendecomposition (smallest eigenvalue ``>= -tol * scale``);
    3. larger: a sparse LDL^T of ``P + tol * scale * I`` (SuperLU, symmetric mode) must have
       only positive pivots (Sylvester's law of inertia), about the cost of one KKT
       factorization of the solver; ARPACK's smallest eigenvalue only if SuperLU pivoted off
       the diagonal.

    ``scale = max(1, max |P_ij|)``. Pass ``check_convexity=False`` to :class:`QP` to skip.
    """
    if P.shape[0] == 0:
        return
    scale = max(1.0, float(np.max(np.abs(P.data)))) if P.nnz else 1.0
    if _min_eig_lower_bound_gershgorin(P) >= -tol * scale:
        return
    if P.shape[0] <= _DENSE_EIG_MAX_N:
        lam = float(np.linalg.eigvalsh(P.toarray())[0])
        bad, what = lam < -tol * scale, f"smallest eigenvalue {lam:.3g}"
    else:
        neg = _negative_pivots(P, tol * scale)
        if neg is None:
            lam = _smallest_eigenvalue_sparse(P)
            bad, what = lam < -tol * scale, f"smallest eigenvalue {lam:.3g}"
        else:
            bad, what = neg > 0, f"{neg} eigenvalue(s) below {-tol * scale:.3g}"
    if bad:
        raise ValidationError(
            f"{name} must be positive semidefinite ({what}); use a PSD weight, e.g. C^T C"
        )


def _as_vec(
    name: str, v: Any, n: int, *, allow_inf: bool, default: float | None = None
) -> FloatArray:
    if v is None:
        if default is None:
            raise DimensionError(f"{name} is required")
        return np.full(n, default)
    try:
        arr = np.asarray(v, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a numeric vector, got {type(v).__name__}") from exc
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise DimensionError(f"{name} must have shape ({n},), got {arr.shape}")
    if allow_inf:
        if np.any(np.isnan(arr)):
            i = int(np.argmax(np.isnan(arr)))
            raise DimensionError(
                f"{name} contains NaN (first at index {i}); use +-inf for no bound"
            )
    elif not np.all(np.isfinite(arr)):
        i = int(np.argmax(~np.isfinite(arr)))
        raise DimensionError(f"{name} contains NaN or inf (first at index {i}); pass finite values")
    return np.array(arr, dtype=float)


# ----------------------------------------------------------------------------------------------
# QP
# ----------------------------------------------------------------------------------------------


class QP:
    """Quadratic program ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u``.

    Parameters
    ----------
    P : (n, n) array_like or scipy.sparse matrix, or None
        Symmetric positive semidefinite Hessian (full matrix, both triangles). None is the zero
        matrix (an LP).
    q : (n,) array_like
        Linear cost, finite.
    A : (m, n) array_like or scipy.sparse matrix, optional
        Constraint matrix. None means no constraints (m = 0).
    l, u : (m,) array_like, optional
        Lower and upper bounds; ``-inf`` / ``+inf`` allowed (defaults), NaN not. Rows with
        ``l_i == u_i`` are equalities. Scalars broadcast.
    check_convexity : bool
        Check that P is PSD (default True). Symmetry, shapes, ``l <= u`` and finiteness are
        always checked.

    Attributes
    ----------
    n, m : int
        Number of variables and of constraint rows.
    P, A : scipy.sparse.csc_matrix
        Stored CSC with sorted indices; P full symmetric.
    q, l, u : ndarray
    cones : tuple
        Empty for a QP (see :class:`SOCP`).

    Raises
    ------
    DimensionError
        Wrong shapes, NaN (or inf in P, A, q).
    ValidationError
        Non-symmetric or non-PSD P, or ``l > u`` in some row.
    """

    __slots__ = ("A", "P", "_P_dense", "cones", "l", "m", "n", "q", "u")

    def __init__(
        self,
        P: ArrayLike | sp.spmatrix | None,
        q: ArrayLike,
        A: ArrayLike | sp.spmatrix | None = None,
        l: ArrayLike | None = None,
        u: ArrayLike | None = None,
        *,
        check_convexity: bool = True,
    ) -> None:
        try:
            q_arr = np.asarray(q, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise DimensionError(f"q must be a numeric vector, got {type(q).__name__}") from exc
        n = q_arr.shape[0]
        if P is None:
            Pc = sp.csc_matrix((n, n), dtype=float)
            Pc.indices = Pc.indices.astype(np.int64)
            Pc.indptr = Pc.indptr.astype(np.int64)
        else:
            Pc = _as_csc("P", P, (None, None))
            if Pc.shape[0] != Pc.shape[1]:
                raise DimensionError(f"P must be square, got shape {Pc.shape}")
            if Pc.shape[0] != n:
                raise DimensionError(f"P has shape {Pc.shape} but q has length {n}")
        self.q = _as_vec("q", q_arr, n, allow_inf=False)
        Pc = _check_symmetric_sparse("P", Pc)
        if check_convexity:
            check_psd_sparse("P", Pc)
        if A is None:
            if (l is not None and np.size(l)) or (u is not None and np.size(u)):
                raise DimensionError("l and u given without A; pass the constraint matrix A")
            Ac = sp.csc_matrix((0, n), dtype=float)
            Ac.indices = Ac.indices.astype(np.int64)
            Ac.indptr = Ac.indptr.astype(np.int64)
        else:
            Ac = _as_csc("A", A, (None, n))
        m = Ac.shape[0]
        lv = _as_vec("l", l, m, allow_inf=True, default=-np.inf)
        uv = _as_vec("u", u, m, allow_inf=True, default=np.inf)
        bad = lv > uv
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValidationError(
                f"l must be <= u in every row; row {i} has l = {lv[i]:.6g} > u = {uv[i]:.6g}"
            )
        if np.any(lv == np.inf) or np.any(uv == -np.inf):
            raise ValidationError(
                "l = +inf or u = -inf makes the problem infeasible; fix the bounds"
            )
        self.n = n
        self.m = m
        self.P = Pc
        self.A = Ac
        self.l = lv
        self.u = uv
        self.cones: tuple[SecondOrderCone, ...] = ()
        self._P_dense: FloatArray | None = None

    # -- internal constructor without checks (used by Solution for updated data) -------------
    @classmethod
    def _unchecked(
        cls,
        P: sp.csc_matrix,
        q: FloatArray,
        A: sp.csc_matrix,
        l: FloatArray,
        u: FloatArray,
        cones: tuple[SecondOrderCone, ...] = (),
    ) -> QP:
        obj = object.__new__(SOCP if cones else QP)
        obj.P, obj.q, obj.A, obj.l, obj.u = P, q, A, l, u
        obj.n, obj.m = q.shape[0], A.shape[0]
        obj.cones = tuple(cones)
        obj._P_dense = None
        return obj

    @property
    def is_socp(self) -> bool:
        """True when the program has second-order-cone blocks."""
        return bool(self.cones)

    @property
    def P_dense(self) -> FloatArray:
        """Dense copy of P (cached)."""
        if self._P_dense is None:
            self._P_dense = self.P.toarray()
        return self._P_dense

    def objective(self, x: ArrayLike) -> float:
        """``1/2 x'Px + q'x``."""
        xv = np.asarray(x, dtype=float)
        return float(0.5 * xv @ (self.P @ xv) + self.q @ xv)

    def __repr__(self) -> str:
        kind = type(self).__name__
        extra = f", cones={len(self.cones)}" if self.cones else ""
        return f"{kind}(n={self.n}, m={self.m}, nnz(P)={self.P.nnz}, nnz(A)={self.A.nnz}{extra})"

    # -- qpsolvers interop --------------------------------------------------------------------
    @classmethod
    def from_qpsolvers(cls, problem: Any) -> QP:
        """Build a QP from a :class:`qpsolvers.Problem` (``P, q, G, h, A, b, lb, ub`` form).

        Rows are stacked as ``[G; A; I_box]`` with bounds ``[-inf, h]``, ``[b, b]`` and
        ``[lb, ub]`` (box rows only for variables with a finite bound).
        """
        return cls._from_arrays(
            getattr(problem, "P", None),
            problem.q,
            getattr(problem, "G", None),
            getattr(problem, "h", None),
            getattr(problem, "A", None),
            getattr(problem, "b", None),
            getattr(problem, "lb", None),
            getattr(problem, "ub", None),
        )

    @classmethod
    def load_npz(cls, path: str | Path, *, allow_pickle: bool = False) -> QP:
        """Read a QP saved in the qpsolvers / qpbenchmark ``.npz`` format.

        Keys ``P q G h A b lb ub``. Absent entries are stored as pickled ``None``; those are
        read without running any pickle code. Entries holding other pickled objects (a
        ``scipy.sparse`` matrix saved by ``qpsolvers.Problem.save``) need
        ``allow_pickle=True``: pass it only for files you trust. Such an entry is never
        silently dropped.
        """
        if allow_pickle:
            data = np.load(path, allow_pickle=True)

            def get(key: str) -> Any:
                if key not in data.files:
                    return None
                val = data[key]
                return val.item() if val.dtype == object and val.ndim == 0 else val

        else:
            data = np.load(path, allow_pickle=False)

            def get(key: str) -> Any:
                if key not in data.files:
                    return None
                try:
                    return data[key]
                except ValueError:  # an object array: only a pickled None is read safely
                    value = _read_pickled_none(path, key)
                    if value is not _NOT_NONE:
                        return None
                    raise ValidationError(
                        f"entry {key!r} of {str(path)!r} is a pickled object (e.g. a "
                        "scipy.sparse matrix); pass allow_pickle=True if you trust the file"
                    ) from None

        return cls._from_arrays(
            get("P"), get("q"), get("G"), get("h"), get("A"), get("b"), get("lb"), get("ub")
        )

    @classmethod
    def _from_arrays(cls, P: Any, q: Any, G: Any, h: Any, A: Any, b: Any, lb: Any, ub: Any) -> QP:
        if q is None:
            raise DimensionError("q is required")
        qv = np.asarray(q, dtype=float).reshape(-1)
        n = qv.shape[0]
        blocks: list[sp.csc_matrix] = []
        lows: list[FloatArray] = []
        ups: list[FloatArray] = []
        if G is not None and np.size(G if not sp.issparse(G) else G.shape[0]):
            Gc = _as_csc("G", G if sp.issparse(G) else np.atleast_2d(G), (None, n))
            if h is None:
                raise DimensionError("G given without h")
            hv = np.asarray(h, dtype=float).reshape(-1)
            blocks.append(Gc)
            lows.append(np.full(Gc.shape[0], -np.inf))
            ups.append(hv)
        if A is not None and np.size(A if not sp.issparse(A) else A.shape[0]):
            Aeq = _as_csc("A", A if sp.issparse(A) else np.atleast_2d(A), (None, n))
            if b is None:
                raise DimensionError("A given without b")
            bv = np.asarray(b, dtype=float).reshape(-1)
            blocks.append(Aeq)
            lows.append(bv)
            ups.append(bv)
        if lb is not None or ub is not None:
            lbv = (
                np.full(n, -np.inf)
                if lb is None
                else np.broadcast_to(np.asarray(lb, float).reshape(-1), (n,))
            )
            ubv = (
                np.full(n, np.inf)
                if ub is None
                else np.broadcast_to(np.asarray(ub, float).reshape(-1), (n,))
            )
            idx = np.flatnonzero(np.isfinite(lbv) | np.isfinite(ubv))
            if idx.size:
                E = sp.csc_matrix(
                    (np.ones(idx.size), (np.arange(idx.size), idx)), shape=(idx.size, n)
                )
                blocks.append(E)
                lows.append(lbv[idx])
                ups.append(ubv[idx])
        if blocks:
            Aall = sp.vstack(blocks, format="csc")
            return cls(P, qv, Aall, np.concatenate(lows), np.concatenate(ups))
        return cls(P, qv)

    def to_qpsolvers(self, *, dense: bool = False) -> Any:
        """Return an equivalent :class:`qpsolvers.Problem` (``G x <= h``, ``A x = b``).

        Equality rows go to ``A, b``; finite upper bounds to ``G`` rows and finite lower bounds
        to ``-G`` rows. ``dense=True`` gives numpy arrays (for dense-only solvers such as
        quadprog). Cones are not representable (raises ``ValidationError`` for an SOCP).
        """
        if self.cones:
            raise ValidationError("an SOCP has no qpsolvers form; qpsolvers solves QPs only")
        import qpsolvers

        G, h, Aeq, b = self._inequality_form()
        P: Any = self.P
        if dense:
            P = self.P.toarray()
            G = G.toarray() if G is not None else None
            Aeq = Aeq.toarray() if Aeq is not None else None
        return qpsolvers.Problem(P, self.q, G, h, Aeq, b)

    def _inequality_form(
        self,
    ) -> tuple[sp.csc_matrix | None, FloatArray | None, sp.csc_matrix | None, FloatArray | None]:
        eq = self.l == self.u
        up = np.flatnonzero(~eq & np.isfinite(self.u))
        lo = np.flatnonzero(~eq & np.isfinite(self.l))
        ie = np.flatnonzero(eq)
        A = self.A.tocsr()
        G = sp.vstack([A[up], -A[lo]], format="csc") if up.size + lo.size else None
        h = np.concatenate([self.u[up], -self.l[lo]]) if G is not None else None
        Aeq = A[ie].tocsc() if ie.size else None
        b = self.l[ie] if ie.size else None
        return G, h, Aeq, b


# ----------------------------------------------------------------------------------------------
# cones and SOCP
# ----------------------------------------------------------------------------------------------


def _cone_data(
    G: ArrayLike | sp.spmatrix, g: ArrayLike | None, min_rows: int, too_few: str
) -> tuple[sp.csc_matrix, FloatArray]:
    """Checked ``(G, g)`` of a cone block: ``G`` as CSC with at least ``min_rows`` rows and
    ``g`` finite of matching length (default zero); ``too_few`` is the error message."""
    Gc = _as_csc(
        "G", G if sp.issparse(G) else np.atleast_2d(np.asarray(G, dtype=float)), (None, None)
    )
    k = Gc.shape[0]
    if k < min_rows:
        raise DimensionError(too_few)
    return Gc, (np.zeros(k) if g is None else _as_vec("g", g, k, allow_inf=False))


class SecondOrderCone:
    """Second-order-cone block ``||G[1:] x + g[1:]||_2 <= G[0] x + g[0]``.

    Parameters
    ----------
    G : (k, n) array_like or sparse, k >= 1
        First row is the "t" side (right-hand side of the inequality).
    g : (k,) array_like, optional
        Offset (default zero).

    In the standard conic form this is ``s = G x + g`` in ``Q^k = {(t, w): ||w|| <= t}``. Its
    dual variable ``z`` (reported in :attr:`robmpc.Solution.z`) also lies in ``Q^k`` and enters
    stationarity as ``P x + q + A^T y - sum_i G_i^T z_i = 0``.
    """

    __slots__ = ("G", "dim", "g")

    def __init__(self, G: ArrayLike | sp.spmatrix, g: ArrayLike | None = None) -> None:
        self.G, self.g = _cone_data(
            G, g, 1, "a second-order cone needs at least one row (the t row)"
        )
        self.dim = int(self.G.shape[0])

    @property
    def n(self) -> int:
        """Number of decision variables the cone acts on."""
        return int(self.G.shape[1])

    def residual(self, x: ArrayLike) -> float:
        """Cone violation ``max(0, ||w|| - t)`` at ``x`` (0 inside the cone)."""
        s = self.G @ np.asarray(x, dtype=float) + self.g
        return max(0.0, float(np.linalg.norm(s[1:]) - s[0]))

    def __repr__(self) -> str:
        return f"SecondOrderCone(dim={self.dim}, n={self.n})"


class RotatedSecondOrderCone:
    """Rotated cone ``2 a b >= ||w||^2, a >= 0, b >= 0`` with ``(a, b, w) = G x + g``.

    This is the MOSEK convention (factor 2). It is not a separate solver cone: the standard
    reformulation

    .. math::

        2ab \\ge \\|w\\|^2,\\ a, b \\ge 0 \\iff
        \\left\\| \\left(\\tfrac{a-b}{\\sqrt2}, w\\right) \\right\\|_2 \\le \\tfrac{a+b}{\\sqrt2}

    (since ``(a+b)^2/2 - (a-b)^2/2 = 2ab``) turns it into an ordinary
    :class:`SecondOrderCone`; :meth:`to_soc` returns it and :class:`SOCP` converts on
    construction. Needs ``k >= 2`` rows.
    """

    __slots__ = ("G", "dim", "g")

    def __init__(self, G: ArrayLike | sp.spmatrix, g: ArrayLike | None = None) -> None:
        self.G, self.g = _cone_data(
            G, g, 2, "a rotated second-order cone needs at least two rows (a and b)"
        )
        self.dim = int(self.G.shape[0])

    def to_soc(self) -> SecondOrderCone:
        """The equivalent :class:`SecondOrderCone` (rows ``(a+b)/√2, (a-b)/√2, w``)."""
        k = self.dim
        r = 1.0 / math.sqrt(2.0)
        T = sp.lil_matrix((k, k))
        T[0, 0] = r
        T[0, 1] = r
        T[1, 0] = r
        T[1, 1] = -r
        for i in range(2, k):
            T[i, i] = 1.0
        Tc = T.tocsc()
        return SecondOrderCone(Tc @ self.G, Tc @ self.g)


class SOCP(QP):
    """Second-order-cone program: a :class:`QP` plus cone blocks.

    ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u,  ||G_i[1:] x + g_i[1:]|| <= G_i[0] x + g_i[0]``.

    Parameters
    ----------
    P, q, A, l, u
        As for :class:`QP`.
    cones : sequence of SecondOrderCone or RotatedSecondOrderCone
        Rotated cones are converted to ordinary ones (:meth:`RotatedSecondOrderCone.to_soc`).
    """

    __slots__ = ()

    def __init__(
        self,
        P: ArrayLike | sp.spmatrix | None,
        q: ArrayLike,
        A: ArrayLike | sp.spmatrix | None = None,
        l: ArrayLike | None = None,
        u: ArrayLike | None = None,
        cones: Iterable[SecondOrderCone | RotatedSecondOrderCone] = (),
        *,
        check_convexity: bool = True,
    ) -> None:
        super().__init__(P, q, A, l, u, check_convexity=check_convexity)
        out: list[SecondOrderCone] = []
        for i, c in enumerate(cones):
            if isinstance(c, RotatedSecondOrderCone):
                c = c.to_soc()
            if not isinstance(c, SecondOrderCone):
                raise ValidationError(
                    f"cones[{i}] must be a SecondOrderCone or RotatedSecondOrderCone, "
                    f"got {type(c).__name__}"
                )
            if c.n != self.n:
                raise DimensionError(
                    f"cones[{i}].G has {c.n} columns, the program has n = {self.n}"
                )
            out.append(c)
        self.cones = tuple(out)

    @property
    def cone_dims(self) -> list[int]:
        """Dimension of each cone block."""
        return [c.dim for c in self.cones]

    @property
    def cone_nnz(self) -> int:
        """Length of the cone value vector ``Gx``: ``sum_i nnz(G_i)``."""
        return int(sum(c.G.nnz for c in self.cones))

    @property
    def cone_rows(self) -> int:
        """Length of the cone offset vector ``g``: ``sum_i dim_i``."""
        return int(sum(c.dim for c in self.cones))

    def cone_values(self) -> tuple[FloatArray, FloatArray]:
        """The cone data as two flat vectors ``(Gx, g)``.

        ``Gx`` is the concatenation of ``cones[i].G.data`` (CSC order, sorted indices,
        explicit zeros kept) over ``i``, ``g`` the concatenation of ``cones[i].g``. These
        are the orders of the in-place cone updates ``Solver.solve(Gx=..., g=...)``.
        """
        if not self.cones:
            return np.zeros(0), np.zeros(0)
        return (
            np.concatenate([c.G.data for c in self.cones]),
            np.concatenate([c.g for c in self.cones]),
        )

    def with_cone_values(self, Gx: ArrayLike | None = None, g: ArrayLike | None = None) -> SOCP:
        """A copy with new cone values on the same sparsity pattern (checked).

        Parameters
        ----------
        Gx : (cone_nnz,) array_like, optional
            New values of all cone matrices in the order of :meth:`cone_values`.
        g : (cone_rows,) array_like, optional
            New offsets in the order of :meth:`cone_values`.

        Raises
        ------
        DimensionError
            Wrong length, NaN or inf.
        ValidationError
            The program has no cones.
        """
        if not self.cones:
            raise ValidationError("the program has no cone blocks; Gx / g need an SOCP with cones")
        Gv = None if Gx is None else _as_vec("Gx", Gx, self.cone_nnz, allow_inf=False)
        gv = None if g is None else _as_vec("g", g, self.cone_rows, allow_inf=False)
        out = QP._unchecked(self.P, self.q, self.A, self.l, self.u, self.cones)
        out.cones = cones_with_values(self.cones, Gv, gv)
        return out  # type: ignore[return-value]


def cones_with_values(
    cones: Sequence[SecondOrderCone], Gx: FloatArray | None, g: FloatArray | None
) -> tuple[SecondOrderCone, ...]:
    """Cones with the patterns of ``cones`` and the values ``Gx`` / ``g`` (unchecked).

    ``Gx`` / ``g`` are flat in the order of :meth:`SOCP.cone_values` (None keeps the current
    values); the lengths must already be right. The new matrices own copies of the values.
    """
    out: list[SecondOrderCone] = []
    kG = kg = 0
    for c in cones:
        G = c.G
        if Gx is not None:
            G = sp.csc_matrix((Gx[kG : kG + G.nnz].copy(), G.indices, G.indptr), shape=G.shape)
        gi = c.g if g is None else g[kg : kg + c.dim].copy()
        kG += c.G.nnz
        kg += c.dim
        new = object.__new__(SecondOrderCone)
        new.G, new.g, new.dim = G, gi, c.dim
        out.append(new)
    return tuple(out)


class _ConeValuesSOCP(SOCP):
    """An SOCP whose cones carry updated values, built on first access (a solve's program).

    :class:`robmpc.Solver` attaches one to each :class:`robmpc.Solution` after a cone update,
    so the per-step hot path does not build ``len(cones)`` sparse matrices that are only
    needed when the caller asks for residuals.
    """

    __slots__ = ("_base_cones", "_built", "_cone_Gx", "_cone_g")
    _base_cones: tuple[SecondOrderCone, ...]
    _built: tuple[SecondOrderCone, ...] | None
    _cone_Gx: FloatArray | None
    _cone_g: FloatArray | None

    @classmethod
    def _make(cls, base: QP, Gx: FloatArray | None, g: FloatArray | None) -> _ConeValuesSOCP:
        obj = object.__new__(cls)
        obj.P, obj.q, obj.A, obj.l, obj.u = base.P, base.q, base.A, base.l, base.u
        obj.n, obj.m = base.n, base.m
        obj._P_dense = None
        obj._base_cones = base.cones
        obj._cone_Gx, obj._cone_g = Gx, g
        obj._built = None
        return obj

    @property  # type: ignore[override]
    def cones(self) -> tuple[SecondOrderCone, ...]:  # type: ignore[override]
        if self._built is None:
            self._built = cones_with_values(self._base_cones, self._cone_Gx, self._cone_g)
        return self._built


# ----------------------------------------------------------------------------------------------
# Layout
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Block:
    slice: slice
    shape: tuple[int, ...]


class Layout:
    """Names for blocks of the decision vector.

    Examples
    --------
    >>> lay = Layout()
    >>> xs = lay.add("states", (3, 2))     # slice(0, 6)
    >>> us = lay.add("inputs", (2, 1))     # slice(6, 8)
    >>> lay.size
    8
    >>> lay.unpack(np.arange(8.0))["states"].shape
    (3, 2)
    """

    __slots__ = ("_blocks", "_size")

    def __init__(self) -> None:
        self._blocks: dict[str, _Block] = {}
        self._size = 0

    def add(self, name: str, shape: int | Sequence[int]) -> slice:
        """Append a block ``name`` of the given shape; return its slice in the vector."""
        if not isinstance(name, str) or not name:
            raise ValidationError("a layout block name must be a non-empty string")
        if name in self._blocks:
            raise ValidationError(f"layout block {name!r} already exists")
        shp: tuple[int, ...]
        if isinstance(shape, (int, np.integer)):
            shp = (int(shape),)
        else:
            shp = tuple(int(s) for s in shape)
        if any(s < 0 for s in shp):
            raise DimensionError(f"layout block {name!r} has a negative dimension {shp}")
        size = int(np.prod(shp)) if shp else 1
        sl = slice(self._size, self._size + size)
        self._blocks[name] = _Block(sl, shp)
        self._size += size
        return sl

    def slice(self, name: str) -> slice:
        """Slice of block ``name``."""
        try:
            return self._blocks[name].slice
        except KeyError:
            raise KeyError(f"no layout block {name!r}; blocks: {list(self._blocks)}") from None

    def shape(self, name: str) -> tuple[int, ...]:
        """Shape of block ``name``."""
        return self._blocks[name].shape

    @property
    def size(self) -> int:
        """Total length of the decision vector."""
        return self._size

    @property
    def names(self) -> list[str]:
        """Block names in order."""
        return list(self._blocks)

    def unpack(self, x: ArrayLike) -> dict[str, FloatArray]:
        """Split ``x`` (length :attr:`size`) into ``{name: block reshaped}`` (views)."""
        xv = np.asarray(x, dtype=float)
        if xv.shape != (self._size,):
            raise DimensionError(f"x must have shape ({self._size},), got {xv.shape}")
        return {k: xv[b.slice].reshape(b.shape) for k, b in self._blocks.items()}

    def pack(self, values: Mapping[str, ArrayLike], fill: float = 0.0) -> FloatArray:
        """Inverse of :meth:`unpack`; missing blocks are filled with ``fill``."""
        out = np.full(self._size, float(fill))
        for k, v in values.items():
            b = self._blocks[k]
            arr = np.asarray(v, dtype=float)
            if arr.size != b.slice.stop - b.slice.start:
                raise DimensionError(f"block {k!r} needs shape {b.shape}, got {arr.shape}")
            out[b.slice] = arr.reshape(-1)
        return out

    def __contains__(self, name: object) -> bool:
        return name in self._blocks

    def __len__(self) -> int:
        return len(self._blocks)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}{b.shape}" for k, b in self._blocks.items())
        return f"Layout({inner}; size={self._size})"


_NOT_NONE = object()


class _NoneOnlyUnpickler(pickle.Unpickler):
    """Unpickles a numpy object array only if it holds ``None`` (no other class is loaded)."""

    _SAFE = frozenset(
        {
            ("numpy.core.multiarray", "_reconstruct"),
            ("numpy._core.multiarray", "_reconstruct"),
            ("numpy", "ndarray"),
            ("numpy", "dtype"),
        }
    )

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self._SAFE:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"{module}.{name} is not loaded without allow_pickle")


def _read_pickled_none(path: str | Path, key: str) -> Any:
    """``None`` if entry ``key`` of the ``.npz`` file is a pickled ``None``, else _NOT_NONE."""
    with zipfile.ZipFile(path) as zf, zf.open(f"{key}.npy") as fp:
        version = np.lib.format.read_magic(fp)
        if version == (1, 0):
            _, _, dtype = np.lib.format.read_array_header_1_0(fp)
        elif version == (2, 0):
            _, _, dtype = np.lib.format.read_array_header_2_0(fp)
        else:
            return _NOT_NONE
        if dtype.kind != "O":
            return _NOT_NONE
        try:
            arr = _NoneOnlyUnpickler(io.BytesIO(fp.read())).load()
        except (pickle.UnpicklingError, EOFError, AttributeError, TypeError):
            return _NOT_NONE
    if isinstance(arr, np.ndarray) and arr.size == 1 and arr.reshape(-1)[0] is None:
        return None
    return None if arr is None else _NOT_NONE
