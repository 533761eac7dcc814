"""Argument checks shared by every module (private).

Each function takes the *name* of the argument so that the error names it, and converts the
value to a float ndarray. They raise :class:`robmpc.exceptions.DimensionError` for shapes and
``ValueError`` subclasses of :class:`robmpc.exceptions.RobMPCError` for values.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError, ValidationError

__all__ = [
    "as_matrix",
    "as_square",
    "as_vector",
    "check_pd",
    "check_psd",
    "check_symmetric",
]

FloatArray = NDArray[np.float64]


def _to_float(name: str, value: ArrayLike) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    return arr


def _check_finite(name: str, arr: FloatArray, allow_inf: bool = False) -> None:
    if (not np.isnan(arr).any()) if allow_inf else np.isfinite(arr).all():
        return  # the common case: one ufunc and one reduction
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if np.any(bad):
        what = "NaN" if allow_inf else "NaN or inf"
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise DimensionError(f"{name} contains {what} (first at index {idx}); pass finite values")


def as_vector(
    name: str,
    value: ArrayLike,
    n: int | None = None,
    *,
    allow_inf: bool = False,
    allow_scalar: bool = False,
) -> FloatArray:
    """Return ``value`` as a flat float vector of length ``n`` (any length if ``n`` is None).

    ``allow_scalar`` broadcasts a scalar to length ``n``.
    """
    arr = _to_float(name, value)
    if arr.ndim == 0 and allow_scalar and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim != 1:
        raise DimensionError(
            f"{name} must be a vector of shape ({n if n is not None else 'n'},), "
            f"got shape {arr.shape}"
        )
    if n is not None and arr.shape[0] != n:
        raise DimensionError(f"{name} must have length {n}, got {arr.shape[0]}")
    _check_finite(name, arr, allow_inf)
    return arr.copy()


def as_matrix(
    name: str,
    value: ArrayLike,
    shape: Sequence[int | None] | None = None,
    *,
    allow_inf: bool = False,
) -> FloatArray:
    """Return ``value`` as a 2-D float array; ``shape`` entries that are None are free.

    A 1-D input is accepted as a single column only when ``shape`` asks for one column.
    """
    arr = _to_float(name, value)
    if arr.ndim == 1 and shape is not None and len(shape) == 2 and shape[1] == 1:
        arr = arr.reshape(-1, 1)
    if arr.ndim == 0 and shape is not None and tuple(shape) == (1, 1):
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                expected = tuple("?" if s is None else s for s in shape)
                raise DimensionError(f"{name} must have shape {expected}, got {arr.shape}")
    _check_finite(name, arr, allow_inf)
    return arr.copy()


def as_square(name: str, value: ArrayLike, n: int | None = None) -> FloatArray:
    """Return ``value`` as a square float matrix (of size ``n`` if given).

    A scalar, 0-d or one-element array is the ``(1, 1)`` matrix, as python-control's ``lqr`` /
    ``dlqr`` read a scalar weight (``np.array(R, ndmin=2)``); it is refused where ``n > 1``
    (a multiple of the identity must be written as ``r * np.eye(n)``).
    """
    if np.ndim(value) < 2 and np.size(value) == 1:
        if n is not None and n != 1:
            raise DimensionError(
                f"{name} must have shape ({n}, {n}), got a scalar; pass a ({n}, {n}) matrix "
                f"(r * np.eye({n}) for a multiple of the identity)"
            )
        value = np.reshape(_to_float(name, value), (1, 1))
    arr = as_matrix(name, value, (n, n))
    if arr.shape[0] != arr.shape[1]:
        raise DimensionError(f"{name} must be square, got shape {arr.shape}")
    return arr


def check_symmetric(name: str, M: FloatArray, rtol: float = 1e-8) -> FloatArray:
    """Check ``M`` is symmetric up to ``rtol * max|M|`` and return its symmetric part."""
    scale = max(1.0, float(np.max(np.abs(M)))) if M.size else 1.0
    if not np.allclose(M, M.T, atol=rtol * scale, rtol=0.0):
        raise ValidationError(
            f"{name} must be symmetric (max |M - M^T| = {float(np.max(np.abs(M - M.T))):.3g})"
        )
    return 0.5 * (M + M.T)


def check_psd(name: str, M: FloatArray, tol: float = 1e-9) -> FloatArray:
    """Check ``M`` is symmetric positive semidefinite; return its symmetric part."""
    M = check_symmetric(name, M)
    if M.size:
        lam = float(np.linalg.eigvalsh(M)[0])
        scale = max(1.0, float(np.max(np.abs(M))))
        if lam < -tol * scale:
            raise ValidationError(
                f"{name} must be positive semidefinite (smallest eigenvalue "
                f"{lam:.3g}); use a PSD weight, e.g. C^T C"
            )
    return M


def check_pd(name: str, M: FloatArray, tol: float = 1e-12) -> FloatArray:
    """Check ``M`` is symmetric positive definite; return its symmetric part."""
    M = check_symmetric(name, M)
    if M.size:
        lam = float(np.linalg.eigvalsh(M)[0])
        scale = max(1.0, float(np.max(np.abs(M))))
        if lam <= tol * scale:
            raise ValidationError(
                f"{name} must be positive definite (smallest eigenvalue "
                f"{lam:.3g}); add a small multiple of the identity or fix "
                "the weight"
            )
    return M
