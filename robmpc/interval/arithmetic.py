"""Interval arrays (:class:`Interval`) and their outward-rounded elementwise arithmetic.

Every operation returns an interval that contains the exact result for every point of its
operands (rounding rules in :mod:`robmpc.interval`). Numpy ufuncs and the supported numpy
functions dispatch here through ``__array_ufunc__`` / ``__array_function__``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError, IntervalError, ValidationError
from robmpc.interval.base import (
    _INF,
    _METHODS,
    _ULP_FN,
    FloatArray,
    _axis,
    _down,
    _Enclosure,
    _no_float,
    _ufunc_method,
    _up,
)


def _make(lo: Any, hi: Any) -> Interval:
    """Interval from computed endpoints without checks (NaN endpoints become infinite)."""
    out = Interval.__new__(Interval)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    if lo.shape != hi.shape:
        lo, hi = np.broadcast_arrays(lo, hi)
    if np.isnan(lo).any() or np.isnan(hi).any():
        lo = np.where(np.isnan(lo), -_INF, lo)
        hi = np.where(np.isnan(hi), _INF, hi)
    out.lo = lo
    out.hi = hi
    return out


def _is_jet(x: Any) -> bool:
    """Whether ``x`` is a :class:`~robmpc.interval.Jet` (the only other enclosure type; the jet
    module builds on this one, so the test is by the shared base class)."""
    return isinstance(x, _Enclosure) and not isinstance(x, Interval)


def _as_interval(x: Any) -> Interval:
    """Interval operand from an interval, a real array or a number (a point interval)."""
    if isinstance(x, Interval):
        return x
    if _is_jet(x):
        raise TypeError("a Jet is not an Interval")  # pragma: no cover - dispatch handles it
    a = np.asarray(x)
    if a.dtype.kind == "O":
        return _collect_intervals(a)
    if a.dtype.kind not in "biuf":
        raise IntervalError(
            f"cannot combine an interval with a {a.dtype} array (only real numbers)"
        )
    a = a.astype(float)
    return _make(a, a)


def _collect_intervals(a: NDArray[Any]) -> Interval:
    """Object array of 0-d intervals / numbers (``np.asarray(interval)``) back to an Interval."""
    lo = np.empty(a.shape)
    hi = np.empty(a.shape)
    for idx, el in np.ndenumerate(a):
        if isinstance(el, Interval):
            lo[idx], hi[idx] = float(el.lo), float(el.hi)
        elif _is_jet(el):
            raise IntervalError("mixed Interval and Jet elements in an object array")
        else:
            try:
                lo[idx] = hi[idx] = float(el)
            except (TypeError, ValueError) as exc:
                raise IntervalError(
                    f"object array element of type {type(el).__name__} is not a number"
                ) from exc
    return _make(lo, hi)


def _add(a: Interval, b: Interval) -> Interval:
    return _make(_down(a.lo + b.lo), _up(a.hi + b.hi))


def _sub(a: Interval, b: Interval) -> Interval:
    return _make(_down(a.lo - b.hi), _up(a.hi - b.lo))


def _minmax4(p: Sequence[FloatArray]) -> tuple[FloatArray, FloatArray]:
    lo = np.minimum(np.minimum(p[0], p[1]), np.minimum(p[2], p[3]))
    hi = np.maximum(np.maximum(p[0], p[1]), np.maximum(p[2], p[3]))
    bad = np.isnan(p[0]) | np.isnan(p[1]) | np.isnan(p[2]) | np.isnan(p[3])
    if bad.any():  # 0 * inf: no information
        lo = np.where(bad, -_INF, lo)
        hi = np.where(bad, _INF, hi)
    return lo, hi


def _mul(a: Interval, b: Interval) -> Interval:
    with np.errstate(invalid="ignore", over="ignore"):
        p = (a.lo * b.lo, a.lo * b.hi, a.hi * b.lo, a.hi * b.hi)
    lo, hi = _minmax4(p)
    return _make(_down(lo), _up(hi))


def _check_nonzero(b: Interval, what: str) -> None:
    bad = (b.lo <= 0) & (b.hi >= 0)
    if bad.any():
        j = np.argwhere(bad)[0] if bad.ndim else ()
        j = tuple(int(i) for i in j)
        raise IntervalError(
            f"{what} an interval containing 0 ([{b.lo[j]:.6g}, {b.hi[j]:.6g}] at index {j}); "
            "the enclosure is unbounded: subdivide the region (more subdivisions), shrink "
            "it, or use method='sampled'"
        )


def _div(a: Interval, b: Interval) -> Interval:
    _check_nonzero(b, "division by")
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        p = (a.lo / b.lo, a.lo / b.hi, a.hi / b.lo, a.hi / b.hi)
    lo, hi = _minmax4(p)
    return _make(_down(lo), _up(hi))


def _neg(a: Interval) -> Interval:
    return _make(-a.hi, -a.lo)


def _mag(a: Interval) -> FloatArray:
    """Largest absolute value over the interval."""
    return np.maximum(np.abs(a.lo), np.abs(a.hi))


def _mig(a: Interval) -> FloatArray:
    """Smallest absolute value over the interval (0 if it contains 0)."""
    out = np.minimum(np.abs(a.lo), np.abs(a.hi))
    return np.where((a.lo <= 0) & (a.hi >= 0), 0.0, out)


def _abs(a: Interval) -> Interval:
    return _make(_mig(a), _mag(a))


def _square(a: Interval) -> Interval:
    lo = _mig(a)
    hi = _mag(a)
    with np.errstate(over="ignore"):
        return _make(np.maximum(_down(lo * lo), 0.0), _up(hi * hi))


def _ipow(a: Interval, n: int) -> Interval:
    """Integer power (monotone for odd n, even function for even n)."""
    if n == 0:
        return _make(np.ones(a.lo.shape), np.ones(a.lo.shape))
    if n == 1:
        return a
    if n == 2:
        return _square(a)
    if n < 0:
        _check_nonzero(a, f"a negative power ({n}) of")
        return _div(_as_interval(1.0), _ipow(a, -n))
    ulps = _ULP_FN + n
    with np.errstate(over="ignore"):
        if n % 2:
            return _make(_down(a.lo**n, ulps), _up(a.hi**n, ulps))
        return _make(np.maximum(_down(_mig(a) ** n, ulps), 0.0), _up(_mag(a) ** n, ulps))


def _power(a: Interval, p: Any) -> Interval:
    if isinstance(p, _Enclosure):  # an Interval or a Jet
        raise IntervalError("x ** y with an interval exponent is not supported; use exp(y log x)")
    pa = np.asarray(p, dtype=float)
    if pa.ndim and np.unique(pa).size != 1:
        raise IntervalError("x ** p needs one constant exponent p (not an array of them)")
    pv = float(pa.ravel()[0]) if pa.size else 1.0
    if math.isfinite(pv) and pv == int(pv) and abs(pv) <= 64:
        return _ipow(a, int(pv))
    if (a.lo < 0).any() or (pv < 0 and (a.lo <= 0).any()):
        raise IntervalError(
            f"x ** {pv:g} (non-integer exponent) needs x > 0 (x >= 0 for a positive exponent); "
            f"the interval reaches {float(np.min(a.lo)):.6g}"
        )
    with np.errstate(over="ignore", divide="ignore"):
        e_lo, e_hi = a.lo**pv, a.hi**pv
    if pv < 0:
        e_lo, e_hi = e_hi, e_lo
    return _make(np.maximum(_down(e_lo, _ULP_FN), 0.0), _up(e_hi, _ULP_FN))


def _monotone(fn: Callable[[Any], Any], lo_clip: float, hi_clip: float) -> Callable[..., Interval]:
    def op(a: Interval) -> Interval:
        with np.errstate(over="ignore"):
            lo = np.maximum(_down(fn(a.lo), _ULP_FN), lo_clip)
            hi = np.minimum(_up(fn(a.hi), _ULP_FN), hi_clip)
        return _make(lo, hi)

    return op


_exp = _monotone(np.exp, 0.0, _INF)


_tanh = _monotone(np.tanh, -1.0, 1.0)


_sinh = _monotone(np.sinh, -_INF, _INF)


_arctan = _monotone(np.arctan, -float(_up(np.pi / 2)), float(_up(np.pi / 2)))


def _cosh(a: Interval) -> Interval:
    with np.errstate(over="ignore"):
        return _make(np.maximum(_down(np.cosh(_mig(a)), _ULP_FN), 1.0), _up(np.cosh(_mag(a)), 4))


def _log(a: Interval) -> Interval:
    if (a.lo < 0).any():
        raise IntervalError(
            f"log of an interval reaching below 0 (lo = {float(np.min(a.lo)):.6g}); subdivide or "
            "shrink the region, or use method='sampled'"
        )
    with np.errstate(divide="ignore"):
        return _make(_down(np.log(a.lo), _ULP_FN), _up(np.log(a.hi), _ULP_FN))


def _sqrt(a: Interval) -> Interval:
    if (a.lo < 0).any():
        raise IntervalError(
            f"sqrt of an interval reaching below 0 (lo = {float(np.min(a.lo)):.6g})"
        )
    return _make(np.maximum(_down(np.sqrt(a.lo)), 0.0), _up(np.sqrt(a.hi)))


def _trig(fn: Callable[[Any], Any], peak: float, trough: float) -> Callable[[Interval], Interval]:
    """sin/cos: endpoint values, plus +-1 where a maximum ``peak + 2k pi`` (minimum) lies in
    the interval. The containment test is done on the interval widened by a relative 1e-9, so
    rounding in it can only add extrema (sound)."""
    two_pi = 2.0 * np.pi

    def contains(lo: FloatArray, hi: FloatArray, p: float) -> Any:
        k = np.ceil((lo - p) / two_pi)
        return p + two_pi * k <= hi

    def op(a: Interval) -> Interval:
        lo, hi = a.lo, a.hi
        scale = 1.0 + np.maximum(np.abs(lo), np.abs(hi))
        with np.errstate(invalid="ignore"):
            v_lo, v_hi = fn(lo), fn(hi)
        out_lo = np.maximum(_down(np.minimum(v_lo, v_hi), _ULP_FN), -1.0)
        out_hi = np.minimum(_up(np.maximum(v_lo, v_hi), _ULP_FN), 1.0)
        wlo, whi = lo - 1e-9 * scale, hi + 1e-9 * scale
        wide = ~np.isfinite(scale) | (scale > 1e8) | (hi - lo >= two_pi)
        with np.errstate(invalid="ignore"):
            has_max = wide | contains(wlo, whi, peak)
            has_min = wide | contains(wlo, whi, trough)
        return _make(np.where(has_min, -1.0, out_lo), np.where(has_max, 1.0, out_hi))

    return op


_sin = _trig(np.sin, np.pi / 2, -np.pi / 2)


_cos = _trig(np.cos, 0.0, np.pi)


def _maximum(a: Interval, b: Interval) -> Interval:
    return _make(np.maximum(a.lo, b.lo), np.maximum(a.hi, b.hi))


def _minimum(a: Interval, b: Interval) -> Interval:
    return _make(np.minimum(a.lo, b.lo), np.minimum(a.hi, b.hi))


def _sum_axis(a: Interval, axis: int) -> Interval:
    """Sum along an axis by repeated outward-rounded addition."""
    axis = axis % max(a.lo.ndim, 1)
    m = a.lo.shape[axis]
    lo = np.moveaxis(a.lo, axis, 0)
    hi = np.moveaxis(a.hi, axis, 0)
    if m == 0:
        z = np.zeros(lo.shape[1:])
        return _make(z, z)
    acc = _make(lo[0], hi[0])
    for j in range(1, m):
        acc = _add(acc, _make(lo[j], hi[j]))
    return acc


def linear_map(a: Interval, L: ArrayLike, axis: int) -> Interval:
    r"""Apply a constant (or interval) matrix along one axis of an interval array.

    .. math::

        y_{\dots i \dots} = \sum_j L_{ij}\, x_{\dots j \dots},

    with ``j`` running along ``axis`` of ``a``; each product and partial sum is rounded
    outward, so ``y`` encloses :math:`L x` for every point ``x`` of ``a`` (and every ``L`` of
    an interval ``L``).

    Parameters
    ----------
    a : Interval
        Interval array with ``m`` entries along ``axis``.
    L : array_like (p, m) or Interval
        The matrix.
    axis : int
        Axis of ``a`` the matrix acts on (negative values count from the end).

    Returns
    -------
    Interval
        Same shape as ``a`` except ``p`` entries along ``axis``.
    """
    axis = axis % a.lo.ndim
    lo = np.moveaxis(a.lo, axis, -1)[..., None, :]
    hi = np.moveaxis(a.hi, axis, -1)[..., None, :]
    prod = _mul(_make(lo, hi), _as_interval(L))  # (..., p, m)
    s = _sum_axis(prod, -1)  # (..., p)
    return _make(np.moveaxis(s.lo, -1, axis), np.moveaxis(s.hi, -1, axis))


def _matmul(a: Any, b: Any) -> Interval:
    """Interval matrix product (numpy matmul semantics for 1-D/2-D/stacked operands)."""
    A, B = _as_interval(a), _as_interval(b)
    if A.ndim == 0 or B.ndim == 0:
        raise IntervalError("matmul: scalar operands are not allowed (use *)")
    a1, b1 = A.ndim == 1, B.ndim == 1
    A2 = A[None, :] if a1 else A
    B2 = B[:, None] if b1 else B
    if A2.shape[-1] != B2.shape[-2]:
        raise DimensionError(f"matmul: shapes {A.shape} and {B.shape} do not align")
    prod = _mul(A2[..., :, :, None], B2[..., None, :, :])  # (..., n, m, p)
    s = _sum_axis(prod, -2)  # (..., n, p)
    if b1:
        s = s[..., 0]
    if a1:
        s = s[..., 0, :] if not b1 else s[..., 0]
    return s


_UNARY: dict[Any, Callable[[Interval], Interval]] = {
    np.negative: _neg,
    np.positive: lambda a: a,
    np.square: _square,
    np.sqrt: _sqrt,
    np.exp: _exp,
    np.log: _log,
    np.sin: _sin,
    np.cos: _cos,
    np.tanh: _tanh,
    np.sinh: _sinh,
    np.cosh: _cosh,
    np.arctan: _arctan,
    np.absolute: _abs,
    np.reciprocal: lambda a: _div(_as_interval(1.0), a),
}


_BINARY: dict[Any, Callable[[Interval, Interval], Interval]] = {
    np.add: _add,
    np.subtract: _sub,
    np.multiply: _mul,
    np.true_divide: _div,
    np.maximum: _maximum,
    np.minimum: _minimum,
}


def _unsupported_ufunc(ufunc: Any, what: str) -> IntervalError:
    return IntervalError(
        f"numpy ufunc {ufunc.__name__!r} is not supported on {what}s (supported: "
        + ", ".join(sorted({u.__name__ for u in (*_UNARY, *_BINARY)} | {"power", "matmul"}))
        + "); use method='sampled' or provide the constants"
    )


class Interval(_Enclosure):
    r"""Array of closed intervals :math:`[\text{lo}, \text{hi}]` (elementwise, any shape).

    Arithmetic (``+ - * / **``, unary ``-``, ``@``) and the supported numpy ufuncs
    (``np.exp(x)``, ...) return intervals enclosing the exact result for every point of the
    operands, with outward rounding (rules in :mod:`robmpc.interval`). Real numbers and arrays
    combine with intervals as point intervals.

    Parameters
    ----------
    lo : array_like
        Lower bounds.
    hi : array_like, optional
        Upper bounds (default ``lo``: a point interval). Broadcast against ``lo``.

    Raises
    ------
    ValidationError
        If ``lo > hi`` somewhere, or an endpoint is NaN.
    """

    __slots__ = ("hi", "lo")
    __array_priority__ = 1000.0
    lo: FloatArray
    hi: FloatArray

    def __init__(self, lo: ArrayLike, hi: ArrayLike | None = None) -> None:
        lo_a = np.array(lo, dtype=float)
        hi_a = lo_a.copy() if hi is None else np.array(hi, dtype=float)
        try:
            lo_a, hi_a = (np.array(x) for x in np.broadcast_arrays(lo_a, hi_a))
        except ValueError as exc:
            raise DimensionError(
                f"lo and hi do not broadcast: shapes {lo_a.shape} and {hi_a.shape}"
            ) from exc
        if np.isnan(lo_a).any() or np.isnan(hi_a).any():
            raise ValidationError("lo and hi must not contain NaN")
        bad = np.argwhere(lo_a > hi_a)
        if bad.size:
            j = tuple(int(i) for i in bad[0])
            raise ValidationError(
                f"lo must be <= hi elementwise; lo{list(j)} = {lo_a[j]:.6g} > hi{list(j)} = "
                f"{hi_a[j]:.6g}"
            )
        self.lo = lo_a
        self.hi = hi_a

    # -- basic properties --------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the interval array."""
        return tuple(self.lo.shape)

    @property
    def ndim(self) -> int:
        """Number of dimensions."""
        return int(self.lo.ndim)

    @property
    def size(self) -> int:
        """Number of intervals."""
        return int(self.lo.size)

    @property
    def mid(self) -> FloatArray:
        """Midpoints (rounded; not an enclosure)."""
        return 0.5 * self.lo + 0.5 * self.hi

    @property
    def width(self) -> FloatArray:
        """``hi - lo`` (rounded up)."""
        return _up(self.hi - self.lo)

    @property
    def mag(self) -> FloatArray:
        r"""Magnitude :math:`\max(|\text{lo}|, |\text{hi}|)` (largest absolute value)."""
        return _mag(self)

    @property
    def T(self) -> Interval:
        """Transpose."""
        return _make(self.lo.T, self.hi.T)

    def __len__(self) -> int:
        if self.lo.ndim == 0:
            raise TypeError("len() of a 0-d interval")
        return int(self.lo.shape[0])

    def __repr__(self) -> str:
        if self.lo.ndim == 0:
            return f"Interval([{float(self.lo):.17g}, {float(self.hi):.17g}])"
        return f"Interval(lo={self.lo!r}, hi={self.hi!r})"

    def contains(self, x: ArrayLike) -> NDArray[np.bool_]:
        """Elementwise ``lo <= x <= hi`` (broadcast)."""
        xa = np.asarray(x, dtype=float)
        return (self.lo <= xa) & (xa <= self.hi)

    def copy(self) -> Interval:
        """A copy with its own arrays."""
        return _make(self.lo.copy(), self.hi.copy())

    def reshape(self, *shape: Any) -> Interval:
        """Reshaped interval array (numpy semantics)."""
        return _make(self.lo.reshape(*shape), self.hi.reshape(*shape))

    def hull(self, axis: int | tuple[int, ...] | None = None) -> Interval:
        """Interval hull over an axis (the smallest interval containing all of them)."""
        return _make(self.lo.min(axis=axis), self.hi.max(axis=axis))

    # -- indexing ----------------------------------------------------------------------------

    def __getitem__(self, idx: Any) -> Interval:
        return _make(self.lo[idx], self.hi[idx])

    def __setitem__(self, idx: Any, value: Any) -> None:
        v = _as_interval(value)
        self.lo[idx] = v.lo
        self.hi[idx] = v.hi

    # -- arithmetic --------------------------------------------------------------------------

    def __neg__(self) -> Interval:
        return _neg(self)

    def __pos__(self) -> Interval:
        return self

    def __abs__(self) -> Interval:
        return _abs(self)

    def __matmul__(self, o: Any) -> Any:
        return np.matmul(self, o)

    def __rmatmul__(self, o: Any) -> Any:
        return np.matmul(o, self)

    # -- numpy protocols ---------------------------------------------------------------------

    def __array_ufunc__(self, ufunc: Any, method: str, *inputs: Any, **kwargs: Any) -> Any:
        if any(_is_jet(x) for x in inputs):
            return NotImplemented
        out = kwargs.pop("out", None)
        if method != "__call__" or kwargs:
            raise IntervalError(
                f"np.{ufunc.__name__}.{method} with {sorted(kwargs)} is not supported on intervals"
            )
        if ufunc is np.matmul:
            res = _matmul(*inputs)
        elif ufunc is np.power:
            res = _power(_as_interval(inputs[0]), inputs[1])
        elif ufunc in _UNARY and len(inputs) == 1:
            res = _UNARY[ufunc](_as_interval(inputs[0]))
        elif ufunc in _BINARY and len(inputs) == 2:
            res = _BINARY[ufunc](_as_interval(inputs[0]), _as_interval(inputs[1]))
        else:
            raise _unsupported_ufunc(ufunc, "interval")
        if out is not None:
            (target,) = out
            if not isinstance(target, Interval):
                _no_float(self)
            target[...] = res
            return target
        return res

    def __array_function__(self, func: Any, types: Any, args: Any, kwargs: Any) -> Any:
        impl = _INTERVAL_FUNCTIONS.get(func)
        if impl is None:
            raise IntervalError(
                f"numpy function np.{func.__name__} is not supported on intervals (supported: "
                + ", ".join(sorted(f.__name__ for f in _INTERVAL_FUNCTIONS))
                + "); use method='sampled' or provide the constants"
            )
        return impl(*args, **kwargs)


for _name in _METHODS:  # object-array ufunc loops call these methods on 0-d elements
    setattr(Interval, _name, _ufunc_method(getattr(np, _name)))


def _i_stack(arrays: Sequence[Any], axis: int = 0, **kw: Any) -> Interval:
    its = [_as_interval(a) for a in arrays]
    return _make(np.stack([i.lo for i in its], axis), np.stack([i.hi for i in its], axis))


def _i_concatenate(arrays: Sequence[Any], axis: int = 0, **kw: Any) -> Interval:
    its = [_as_interval(a) for a in arrays]
    return _make(
        np.concatenate([i.lo for i in its], axis), np.concatenate([i.hi for i in its], axis)
    )


def _i_zeros_like(a: Any, dtype: Any = None, **kw: Any) -> Interval:
    z = np.zeros(_as_interval(a).shape)
    return _make(z, z.copy())


def _i_ones_like(a: Any, dtype: Any = None, **kw: Any) -> Interval:
    z = np.ones(_as_interval(a).shape)
    return _make(z, z.copy())


def _i_sum(a: Any, axis: Any = None, **kw: Any) -> Interval:
    it = _as_interval(a)
    if axis is None:
        return _sum_axis(it.reshape(-1), 0)
    return _sum_axis(it, _axis(axis, it.ndim))


_INTERVAL_FUNCTIONS: dict[Any, Callable[..., Any]] = {
    np.stack: _i_stack,
    np.concatenate: _i_concatenate,
    np.zeros_like: _i_zeros_like,
    np.empty_like: _i_zeros_like,
    np.ones_like: _i_ones_like,
    np.sum: _i_sum,
    np.shape: lambda a: _as_interval(a).shape,
    np.ndim: lambda a: _as_interval(a).ndim,
    np.copy: lambda a, **kw: _as_interval(a).copy(),
    np.reshape: lambda a, shape, **kw: _as_interval(a).reshape(shape),
    np.transpose: lambda a, axes=None: _make(np.transpose(a.lo, axes), np.transpose(a.hi, axes)),
    np.broadcast_to: lambda a, shape, **kw: _make(
        np.broadcast_to(a.lo, shape).copy(), np.broadcast_to(a.hi, shape).copy()
    ),
}
