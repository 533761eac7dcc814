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
import pickle
import zipfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError, ValidationError
from robmpc.programs.cones import RotatedSecondOrderCone, SecondOrderCone, cones_with_values
from robmpc.programs.matrices import _as_vec, _check_symmetric_sparse, as_csc, check_psd_sparse

__all__ = ["QP", "SOCP", "ConeValuesSOCP"]

FloatArray = NDArray[np.float64]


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
            Pc = as_csc("P", P, (None, None))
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
            Ac = as_csc("A", A, (None, n))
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
            Gc = as_csc("G", G if sp.issparse(G) else np.atleast_2d(G), (None, n))
            if h is None:
                raise DimensionError("G given without h")
            hv = np.asarray(h, dtype=float).reshape(-1)
            blocks.append(Gc)
            lows.append(np.full(Gc.shape[0], -np.inf))
            ups.append(hv)
        if A is not None and np.size(A if not sp.issparse(A) else A.shape[0]):
            Aeq = as_csc("A", A if sp.issparse(A) else np.atleast_2d(A), (None, n))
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


class ConeValuesSOCP(SOCP):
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
    def _make(cls, base: QP, Gx: FloatArray | None, g: FloatArray | None) -> ConeValuesSOCP:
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
