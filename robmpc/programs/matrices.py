"""Checked conversions of program data: CSC matrices, vectors, the PSD test of ``P``.

Matrices are stored as ``scipy.sparse`` CSC with sorted, unique ``int64`` indices; explicit zeros
of sparse input are kept, so a sparsity pattern (e.g. of Jacobians that are zero at the
linearization point) survives construction.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.exceptions import DimensionError, ValidationError

__all__ = ["as_csc", "check_psd_sparse"]

FloatArray = NDArray[np.float64]

#: Above this size the PSD check of P avoids a dense eigendecomposition.
_DENSE_EIG_MAX_N = 600


def as_csc(name: str, M: Any, shape: tuple[int | None, int | None]) -> sp.csc_matrix:
    """Convert dense or sparse ``M`` to a float CSC matrix with sorted, unique indices.

    Explicit zeros of sparse input are kept (they are part of the sparsity pattern).
    ``shape`` gives the required dimensions (None: any); ``name`` is used in the errors.

    Raises
    ------
    DimensionError
        ``M`` is not a finite numeric 2-D matrix of the required shape.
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
    """``v`` as a float ``(n,)`` vector (a scalar is broadcast, None gives ``default``)."""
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
