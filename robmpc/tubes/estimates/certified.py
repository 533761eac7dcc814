r"""Certified (interval) enclosures over sub-boxes: the ``method="interval"`` machinery.

The box of :math:`(x, u)` is cut into sub-boxes (:func:`robmpc.interval.subdivide_box`), the
discrete map is evaluated on interval jets over them in chunks
(:func:`robmpc.interval.discrete_map_jet`), and matrix norms of the enclosing interval matrices
are bounded from above with a margin for the rounding of the float norms.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from robmpc.exceptions import (
    DimensionError,
    IntervalError,
    OptionError,
    ValidationError,
)
from robmpc.interval import Interval, discrete_map_jet, linear_map, subdivide_box
from robmpc.tubes.base import FloatArray
from robmpc.tubes.norms import _sqrt_and_inv_sqrt

_MAX_BOXES = 200_000


_CHUNK = 4096


_NORM_REL = 1e-12  # relative margin on float norms/sums of enclosing matrices (>> n eps)


def _check_method(method: Any) -> str:
    if method not in ("sampled", "interval"):
        raise OptionError(f"method must be 'sampled' or 'interval', got {method!r}")
    return str(method)


def _sub_boxes(
    lo: FloatArray, hi: FloatArray, subdivisions: Any
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """Grid of sub-boxes of ``[lo, hi]`` (``subdivisions`` per dimension, int or per-dim)."""
    try:
        s = np.broadcast_to(np.asarray(subdivisions), lo.shape)
    except ValueError as exc:
        raise DimensionError(
            f"subdivisions must be an int or have one entry per box dimension ({lo.size}: "
            f"states then inputs), got {subdivisions!r}"
        ) from exc
    if s.dtype.kind not in "iu" or np.any(s < 1):
        raise ValidationError(f"subdivisions must be positive integers, got {subdivisions!r}")
    per = tuple(int(v) if hi[j] > lo[j] else 1 for j, v in enumerate(s))
    count = math.prod(per)
    if count > _MAX_BOXES:
        raise ValidationError(
            f"subdivisions={subdivisions!r} gives {count} sub-boxes > {_MAX_BOXES}; use fewer "
            "per dimension (an array lets you split only the dimensions that matter)"
        )
    L, H = subdivide_box(lo, hi, np.asarray(per))
    return L, H, per


def _enclose(
    model: Any,
    L: FloatArray,
    H: FloatArray,
    nx: int,
    x_seed: FloatArray,
    u_seed: FloatArray,
    order: int,
    interval_f: Any,
    reduce: Any,
) -> list[Any]:
    """Evaluate interval jets of F on the sub-boxes in chunks; ``reduce(jet, rows)`` per chunk."""
    out = []
    for start in range(0, L.shape[0], _CHUNK):
        rows = slice(start, min(start + _CHUNK, L.shape[0]))
        try:
            jet = discrete_map_jet(
                model,
                L[rows, :nx],
                H[rows, :nx],
                L[rows, nx:],
                H[rows, nx:],
                x_seed=x_seed,
                u_seed=u_seed,
                order=order,
                interval_f=interval_f,
            )
        except IntervalError as exc:
            raise IntervalError(f"method='interval': {exc}") from exc
        out.append(reduce(jet, rows))
    return out


def _mid_rad(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Midpoint and a radius with ``[lo, hi] within [mid - rad, mid + rad]`` (rounded up)."""
    mid = 0.5 * lo + 0.5 * hi
    rad = np.nextafter(np.maximum(hi - mid, mid - lo), np.inf)
    return mid, rad


def _spectral_upper(lo: FloatArray, hi: FloatArray) -> FloatArray:
    r"""Upper bound of :math:`\sup\{\|M\|_2 : lo \le M \le hi\}` per stacked matrix.

    :math:`\|M\|_2 \le \min(\|\,|M|_{\max}\|_2,\ \|m\|_2 + \|r\|_2)` with the
    elementwise magnitude :math:`|M|_{\max}`, midpoint :math:`m` and radius :math:`r` (the
    spectral norm is monotone on nonnegative matrices and :math:`\|M - m\|_2 \le
    \|\,|M - m|\,\|_2 \le \|r\|_2`), times :math:`1 + 10^{-12}` for the rounding of the
    float SVDs.
    """
    mag = np.maximum(np.abs(lo), np.abs(hi))
    mid, rad = _mid_rad(lo, hi)
    with np.errstate(invalid="ignore"):
        if not (np.all(np.isfinite(mag))):
            return np.full(lo.shape[0], np.inf)
        a = np.linalg.norm(mag, ord=2, axis=(-2, -1))
        b = np.linalg.norm(mid, ord=2, axis=(-2, -1)) + np.linalg.norm(rad, ord=2, axis=(-2, -1))
    return np.nextafter(np.minimum(a, b) * (1.0 + _NORM_REL), np.inf)


def _induced_upper(lo: FloatArray, hi: FloatArray, kind: str, P: FloatArray | None) -> FloatArray:
    """Certified upper bound of the induced norm over interval matrices ``(k, n, n)``."""
    n = lo.shape[-1]
    if kind in ("inf", "1"):
        mag = np.maximum(np.abs(lo), np.abs(hi))
        sums = np.sum(mag, axis=2 if kind == "inf" else 1)
        return np.nextafter(np.max(sums, axis=1) * (1.0 + (n + 2) * 2.3e-16), np.inf)
    if kind == "2":
        return _spectral_upper(lo, hi)
    assert P is not None
    S, Si = _sqrt_and_inv_sqrt(P)
    M = linear_map(Interval(lo, hi), S, 1)  # S J
    M = linear_map(M, Si.T, 2)  # (S J) Si
    return _spectral_upper(M.lo, M.hi)
