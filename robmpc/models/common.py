"""Argument checks and array helpers shared by the model classes of :mod:`robmpc.models`.

Points or batches (``(n,)`` or ``(k, n)``), disturbance matrices ``E``, sampling times and
boxes; private to the package.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import DimensionError, ValidationError

FloatArray = NDArray[np.float64]


ModelFunction = Callable[[Any, Any], Any]


def _as_points(name: str, value: ArrayLike, n: int) -> tuple[FloatArray, bool]:
    """Return ``value`` as a ``(k, n)`` float array and whether the input was a single point."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if arr.ndim == 0 and n == 1:
        arr = arr.reshape(1)
    if arr.ndim == 1:
        if arr.shape[0] != n:
            raise DimensionError(f"{name} must have length {n}, got {arr.shape[0]}")
        single = True
        arr = arr.reshape(1, n)
    elif arr.ndim == 2:
        if arr.shape[1] != n:
            raise DimensionError(
                f"{name} must have shape ({n},) or (k, {n}), got shape {arr.shape}"
            )
        single = False
    else:
        raise DimensionError(f"{name} must have shape ({n},) or (k, {n}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise DimensionError(f"{name} contains NaN or inf (first at index {idx})")
    return arr, single


def _pair(
    x: ArrayLike, u: ArrayLike, nx: int, nu: int, xname: str = "x", uname: str = "u"
) -> tuple[FloatArray, FloatArray, bool]:
    """Validate a state/input pair; broadcast a single point against a batch."""
    X, sx = _as_points(xname, x, nx)
    U, su = _as_points(uname, u, nu)
    if X.shape[0] != U.shape[0]:
        if X.shape[0] == 1 and sx:
            X = np.repeat(X, U.shape[0], axis=0)
        elif U.shape[0] == 1 and su:
            U = np.repeat(U, X.shape[0], axis=0)
        else:
            raise DimensionError(
                f"{xname} and {uname} must have the same number of rows, got {X.shape[0]} "
                f"and {U.shape[0]}"
            )
    return X, U, bool(sx and su)


def _disturbance(w: ArrayLike | None, k: int, nw: int) -> FloatArray | None:
    if w is None:
        return None
    W, single = _as_points("w", w, nw)
    if W.shape[0] != k:
        if W.shape[0] == 1 and single:
            W = np.repeat(W, k, axis=0)
        else:
            raise DimensionError(f"w must have {k} rows to match x, got {W.shape[0]}")
    return W


def _column_matrix(name: str, M: ArrayLike, nrows: int, ncols: int | None = None) -> FloatArray:
    """A matrix with ``nrows`` rows; a 1-D array is read as a single column."""
    if np.ndim(M) == 1:
        return as_matrix(name, M, (nrows, 1))
    return as_matrix(name, M, (nrows, ncols))


def _disturbance_matrix(
    E: ArrayLike | None, nx: int, nw: int | None = None, name: str = "E"
) -> FloatArray:
    """Disturbance matrix: ``E`` checked to have nx rows (and nw columns if given), else I."""
    if E is None:
        if nw is None or nw == nx:
            return np.eye(nx)
        if nw == 0:
            return np.zeros((nx, 0))
        raise DimensionError(f"nw={nw} differs from nx={nx}: pass E of shape ({nx}, {nw})")
    return _column_matrix(name, E, nx, nw)


def _finish(out: FloatArray, single: bool) -> FloatArray:
    return out[0] if single else out


def _check_dt(dt: float | None, *, required: bool, name: str = "dt") -> float | None:
    if dt is None:
        if required:
            raise ValidationError(f"{name} is required (a positive sampling time)")
        return None
    try:
        val = float(dt)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} must be a positive number, got {dt!r}") from exc
    if not np.isfinite(val) or val <= 0:
        raise ValidationError(f"{name} must be a positive finite number, got {dt!r}")
    return val


def _bounds(
    name: str, value: tuple[ArrayLike, ArrayLike] | None, n: int
) -> tuple[FloatArray, FloatArray] | None:
    """A box ``(lower, upper)`` with finite entries and ``lower <= upper``, or None."""
    if value is None:
        return None
    try:
        lo, hi = value
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} must be a pair (lower, upper) of length-{n} arrays") from exc
    lo_v = as_vector(f"{name}[0]", lo, n, allow_scalar=True)
    hi_v = as_vector(f"{name}[1]", hi, n, allow_scalar=True)
    if np.any(hi_v < lo_v):
        raise ValidationError(f"{name}: each lower bound must not exceed the upper bound")
    lo_v.setflags(write=False)
    hi_v.setflags(write=False)
    return lo_v, hi_v


def _check_dim(name: str, n: Any, allow_zero: bool = False) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValidationError(f"{name} must be an integer, got {n!r}")
    if n < (0 if allow_zero else 1):
        raise ValidationError(f"{name} must be {'>= 0' if allow_zero else '>= 1'}, got {n}")
    return int(n)
