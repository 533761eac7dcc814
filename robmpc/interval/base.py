"""Rounding helpers and the base class that :class:`Interval` and :class:`Jet` share.

Endpoints are moved outward with :func:`numpy.nextafter` (:func:`_down`, :func:`_up`); the base
class routes Python operators through the numpy ufuncs and refuses every conversion that would
lose the enclosure (``float(x)``, ``bool(x)``, comparisons). See :mod:`robmpc.interval` for the
rounding rules.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.exceptions import DimensionError, IntervalError

FloatArray = NDArray[np.float64]


_ULP_FN = 4  # outward widening of not-correctly-rounded functions, in ulps


_INF = np.inf


def _down(a: Any, n: int = 1) -> FloatArray:
    a = np.asarray(a, dtype=float)
    for _ in range(n):
        a = np.nextafter(a, -_INF)
    return a


def _up(a: Any, n: int = 1) -> FloatArray:
    a = np.asarray(a, dtype=float)
    for _ in range(n):
        a = np.nextafter(a, _INF)
    return a


def _no_float(self: Any) -> float:
    raise IntervalError(
        "an interval was converted to a float (float(x), a float output buffer such as "
        "np.empty((k, n)) / np.zeros(...) filled with interval values, out=, or math.* "
        "functions): the enclosure would be lost. Allocate with np.empty_like(x) or build the "
        "result with np.stack, and use numpy functions (np.exp, not math.exp)"
    )


def _no_bool(self: Any) -> bool:
    raise IntervalError(
        "the truth value of an interval is undefined: the model uses Python control flow or "
        "comparisons on values (if x > 0, np.maximum, min, abs, ...), which interval "
        "arithmetic cannot evaluate"
    )


def _no_compare(self: Any, other: Any) -> Any:
    _no_bool(self)


_METHODS = ("sqrt", "exp", "log", "sin", "cos", "tanh", "sinh", "cosh", "arctan", "square")


def _index(idx: Any, ndim: int) -> Any:
    """Replace an Ellipsis by explicit slices (so trailing derivative axes are untouched)."""
    t = idx if isinstance(idx, tuple) else (idx,)
    if not any(i is Ellipsis for i in t):
        return t
    used = sum(
        1
        for i in t
        if i is not None
        and i is not Ellipsis
        and not (isinstance(i, np.ndarray) and i.dtype == bool)
    ) + sum(i.ndim for i in t if isinstance(i, np.ndarray) and i.dtype == bool)
    out: list[Any] = []
    for i in t:
        if i is Ellipsis:
            out.extend([slice(None)] * (ndim - used))
        else:
            out.append(i)
    return tuple(out)


def _axis(axis: int, ndim: int, name: str = "axis") -> int:
    if not -ndim <= axis < ndim:
        raise DimensionError(f"{name} {axis} is out of bounds for {ndim} dimensions")
    return axis % ndim


class _Enclosure:
    """What :class:`Interval` and :class:`Jet` share: Python operators routed through the numpy
    ufuncs (so ``__array_ufunc__`` decides), iteration, conversion to an object array of 0-d
    elements, and refusal of every conversion that would lose the enclosure."""

    __slots__ = ()

    def __iter__(self: Any) -> Any:
        for i in range(len(self)):
            yield self[i]

    # -- conversions that would lose the enclosure ------------------------------------------

    __float__ = _no_float
    __int__ = _no_float  # type: ignore[assignment]
    __complex__ = _no_float  # type: ignore[assignment]
    __bool__ = _no_bool
    __lt__ = _no_compare
    __le__ = _no_compare
    __gt__ = _no_compare
    __ge__ = _no_compare
    __hash__ = None  # type: ignore[assignment]

    def __array__(self: Any, dtype: Any = None, copy: Any = None) -> NDArray[Any]:
        if dtype is not None and np.dtype(dtype) != np.dtype(object):
            _no_float(self)
        out = np.empty(self.shape, dtype=object)
        for idx in np.ndindex(*self.shape):
            out[idx] = self[idx]
        return out

    def __add__(self: Any, o: Any) -> Any:
        return np.add(self, o)

    def __radd__(self: Any, o: Any) -> Any:
        return np.add(o, self)

    def __sub__(self: Any, o: Any) -> Any:
        return np.subtract(self, o)

    def __rsub__(self: Any, o: Any) -> Any:
        return np.subtract(o, self)

    def __mul__(self: Any, o: Any) -> Any:
        return np.multiply(self, o)

    def __rmul__(self: Any, o: Any) -> Any:
        return np.multiply(o, self)

    def __truediv__(self: Any, o: Any) -> Any:
        return np.true_divide(self, o)

    def __rtruediv__(self: Any, o: Any) -> Any:
        return np.true_divide(o, self)

    def __pow__(self: Any, p: Any) -> Any:
        return np.power(self, p)


def _ufunc_method(ufunc: Any) -> Callable[[Any], Any]:
    def method(self: Any) -> Any:
        return ufunc(self)

    method.__name__ = ufunc.__name__
    method.__doc__ = f"``np.{ufunc.__name__}(self)`` (used by numpy's object-array loops)."
    return method
