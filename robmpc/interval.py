r"""Interval arithmetic with outward rounding, and interval jets (forward-mode derivatives).

This module turns model code written with numpy into a *certified* range enclosure: an
:class:`Interval` holds elementwise bounds ``lo <= x <= hi`` (numpy arrays of any shape), and
every operation returns an interval that contains the result of the operation applied to
*every* point of its operands, in exact real arithmetic. A :class:`Jet` carries, in addition,
interval enclosures of the first (and optionally second) derivatives with respect to ``n``
independent variables, so evaluating a map :math:`F` on a jet seeded over a box :math:`Z`
encloses

.. math::

    \{F(z) : z \in Z\},\qquad \{\partial F(z) : z \in Z\},\qquad
    \{\nabla^2 F_i(z) : z \in Z\}.

It lives below :mod:`robmpc.models` in the data flow (it imports only
:mod:`robmpc.exceptions`): it is generic numerics, not tube design, and
:mod:`robmpc.tubes.estimates` (certified Lipschitz constants, Jacobian boxes and Hessian
bounds), set code or studies can all use it without importing the tube layer.

Rounding
--------
Floating-point results are widened outward so the enclosure is rigorous in floating point:

* ``+``, ``-``, ``*``, ``/``, ``sqrt`` and ``x*x`` are correctly rounded in IEEE 754, so the
  computed endpoint is within half an ulp of the exact one; it is moved outward by **one ulp**
  (:func:`numpy.nextafter` towards :math:`\mp\infty`).
* ``exp``, ``log``, ``sin``, ``cos``, ``tanh``, ``sinh``, ``cosh``, ``arctan`` and ``**`` are
  not correctly rounded; numpy's SIMD (SVML) and libm implementations stay within 4 ulp, so
  these endpoints are moved outward by **4 ulp** (plus ``|n|`` for integer powers
  computed by repeated multiplication). Results are also clipped to the function's range
  (``exp >= 0``, ``|tanh| <= 1``, ...), which is always sound.
* Products with an operand that overflows (``0 * inf``) give :math:`[-\infty, \infty]`.

Evaluating model code
---------------------
``Interval`` and ``Jet`` implement ``__array_ufunc__`` and ``__array_function__``, so a
function written with numpy operators and ufuncs (``np.exp(-E / T) * C``, ``x[..., 0]``,
``np.stack``, ``np.empty_like(x)`` plus item assignment, products with constant matrices
``x @ A.T``) runs on them unchanged. ``np.asarray(x)`` on an interval returns an *object*
array of 0-d intervals (numpy cannot be told otherwise); everything elementwise keeps
working on it (numpy calls the elements' ``exp()``, ``sin()``, ... methods), only slower.
What cannot work, and raises :class:`IntervalError` with the reason:

* Python control flow or comparisons on values (``if x > 0``, ``np.maximum``, ``abs`` in a
  jet): an interval has no truth value;
* writing interval results into a float buffer (``out = np.empty((k, n))`` then
  ``np.multiply(x, a, out=out[:, 0])``, ``float(x)``): the enclosure would be lost;
* unsupported ufuncs and numpy functions; division by an interval containing 0; ``log``,
  ``sqrt`` of intervals reaching below 0.

Supported ufuncs: ``add subtract multiply true_divide negative positive power square
reciprocal sqrt exp log sin cos tanh sinh cosh arctan`` (plus ``absolute maximum minimum``
on plain intervals, which are not differentiable) and ``matmul`` (intervals or jets times
constant matrices; interval times interval).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError, IntervalError, ValidationError

__all__ = [
    "Interval",
    "IntervalError",
    "Jet",
    "as_jet",
    "box_vertices",
    "discrete_map_jet",
    "jet_variables",
    "subdivide_box",
]

FloatArray = NDArray[np.float64]

_ULP_FN = 4  # outward widening of not-correctly-rounded functions, in ulps
_INF = np.inf


# ----------------------------------------------------------------------------------------------
# rounding helpers
# ----------------------------------------------------------------------------------------------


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


def _as_interval(x: Any) -> Interval:
    """Interval operand from an interval, a real array or a number (a point interval)."""
    if isinstance(x, Interval):
        return x
    if isinstance(x, Jet):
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
        elif isinstance(el, Jet):
            raise IntervalError("mixed Interval and Jet elements in an object array")
        else:
            try:
                lo[idx] = hi[idx] = float(el)
            except (TypeError, ValueError) as exc:
                raise IntervalError(
                    f"object array element of type {type(el).__name__} is not a number"
                ) from exc
    return _make(lo, hi)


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


# ----------------------------------------------------------------------------------------------
# elementwise interval operations (on Interval operands, broadcasting)
# ----------------------------------------------------------------------------------------------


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
    if isinstance(p, Interval | Jet):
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


def _linmap(a: Interval, L: FloatArray, axis: int) -> Interval:
    r"""Apply a constant (or interval) matrix along one axis: :math:`y_i = \sum_j L_{ij} x_j`."""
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
_METHODS = ("sqrt", "exp", "log", "sin", "cos", "tanh", "sinh", "cosh", "arctan", "square")


def _unsupported_ufunc(ufunc: Any, what: str) -> IntervalError:
    return IntervalError(
        f"numpy ufunc {ufunc.__name__!r} is not supported on {what}s (supported: "
        + ", ".join(sorted({u.__name__ for u in (*_UNARY, *_BINARY)} | {"power", "matmul"}))
        + "); use method='sampled' or provide the constants"
    )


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


# ----------------------------------------------------------------------------------------------
# Interval
# ----------------------------------------------------------------------------------------------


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


class Interval(_Enclosure):
    r"""Array of closed intervals :math:`[\text{lo}, \text{hi}]` (elementwise, any shape).

    Arithmetic (``+ - * / **``, unary ``-``, ``@``) and the supported numpy ufuncs
    (``np.exp(x)``, ...) return intervals enclosing the exact result for every point of the
    operands, with outward rounding (module docstring). Real numbers and arrays combine with
    intervals as point intervals.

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
        if any(isinstance(x, Jet) for x in inputs):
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


def _ufunc_method(ufunc: Any) -> Callable[[Any], Any]:
    def method(self: Any) -> Any:
        return ufunc(self)

    method.__name__ = ufunc.__name__
    method.__doc__ = f"``np.{ufunc.__name__}(self)`` (used by numpy's object-array loops)."
    return method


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


# ----------------------------------------------------------------------------------------------
# Jet: value interval + first (and second) derivative intervals
# ----------------------------------------------------------------------------------------------


def _expand(a: Interval, k: int) -> Interval:
    """Append ``k`` length-1 axes (to broadcast a value against derivative arrays)."""
    idx = (Ellipsis,) + (None,) * k
    return _make(a.lo[idx], a.hi[idx])


class Jet(_Enclosure):
    r"""Interval jet: enclosures of a value and its derivatives w.r.t. ``n`` variables.

    For a quantity :math:`y(z)` with :math:`z` ranging over a box, ``val`` encloses
    :math:`y`, ``der[..., j]`` encloses :math:`\partial y/\partial z_j` and (order 2)
    ``hess[..., j, l]`` encloses :math:`\partial^2 y / \partial z_j \partial z_l`, all over the
    whole box. Operations follow the chain rule with interval arithmetic:

    .. math::

        (ab)' = a'b + ab',\quad (ab)'' = a''b + a'b'^T + b'a'^T + ab'',\quad
        g(a)' = g'(a) a',\quad g(a)'' = g'(a) a'' + g''(a) a' a'^T,

    where :math:`g'(a), g''(a)` are interval enclosures over the value enclosure of
    :math:`a`. So ``der`` and ``hess`` are certified enclosures of the derivatives over the
    box (by the same argument as the value: each is a composition of enclosed operations).

    Parameters
    ----------
    val : Interval, shape S
    der : Interval, shape S + (n,)
    hess : Interval, shape S + (n, n), optional
        Second derivatives (order 2); ``None`` for first-order jets.
    """

    __slots__ = ("der", "hess", "val")
    __array_priority__ = 2000.0

    def __init__(self, val: Interval, der: Interval, hess: Interval | None = None) -> None:
        if der.shape[:-1] != val.shape:
            raise DimensionError(f"der must have shape {val.shape} + (n,), got {der.shape}")
        self.val = val
        self.der = der
        self.hess = hess

    @property
    def n(self) -> int:
        """Number of independent variables."""
        return int(self.der.shape[-1])

    @property
    def order(self) -> int:
        """1 or 2."""
        return 1 if self.hess is None else 2

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the value."""
        return self.val.shape

    @property
    def ndim(self) -> int:
        """Number of dimensions of the value."""
        return self.val.ndim

    def __len__(self) -> int:
        return len(self.val)

    def __repr__(self) -> str:
        return f"Jet(shape={self.shape}, n={self.n}, order={self.order})"

    # -- construction helpers ----------------------------------------------------------------

    def _const(self, x: Any) -> Jet:
        """A constant (zero-derivative) jet like ``self`` from a number, array or Interval."""
        if isinstance(x, Jet):
            return x
        v = _as_interval(x)
        z = np.zeros((*v.shape, self.n))
        hz = None
        if self.hess is not None:
            h0 = np.zeros((*v.shape, self.n, self.n))
            hz = _make(h0, h0.copy())
        return Jet(v, _make(z, z.copy()), hz)

    # -- indexing ----------------------------------------------------------------------------

    def __getitem__(self, idx: Any) -> Jet:
        t = _index(idx, self.val.ndim)
        return Jet(self.val[t], self.der[t], None if self.hess is None else self.hess[t])

    def __setitem__(self, idx: Any, value: Any) -> None:
        t = _index(idx, self.val.ndim)
        v = self._const(value)
        target = self.val.lo[t].shape
        self.val[t] = v.val
        self.der[t] = _make(
            np.broadcast_to(v.der.lo, (*target, self.n)),
            np.broadcast_to(v.der.hi, (*target, self.n)),
        )
        if self.hess is not None:
            if v.hess is None:
                raise IntervalError("assigning a first-order jet into a second-order one")
            shp = (*target, self.n, self.n)
            self.hess[t] = _make(np.broadcast_to(v.hess.lo, shp), np.broadcast_to(v.hess.hi, shp))

    # -- arithmetic --------------------------------------------------------------------------

    def __neg__(self) -> Jet:
        return _j_neg(self)

    def __pos__(self) -> Jet:
        return self

    def __matmul__(self, o: Any) -> Any:
        return np.matmul(self, o)

    def __rmatmul__(self, o: Any) -> Any:
        return np.matmul(o, self)

    def __array_ufunc__(self, ufunc: Any, method: str, *inputs: Any, **kwargs: Any) -> Any:
        out = kwargs.pop("out", None)
        if method != "__call__" or kwargs:
            raise IntervalError(
                f"np.{ufunc.__name__}.{method} with {sorted(kwargs)} is not supported on jets"
            )
        like = next(x for x in inputs if isinstance(x, Jet))
        if ufunc is np.matmul:
            res = _j_matmul(like, *inputs)
        elif ufunc is np.power:
            if isinstance(inputs[1], Jet | Interval):
                raise IntervalError("x ** y with a variable exponent is not supported on jets")
            res = _j_power(like._const(inputs[0]), inputs[1])
        elif ufunc in _J_UNARY and len(inputs) == 1:
            res = _J_UNARY[ufunc](like._const(inputs[0]))
        elif ufunc in _J_BINARY and len(inputs) == 2:
            res = _J_BINARY[ufunc](inputs[0], inputs[1], like)
        else:
            raise _unsupported_ufunc(ufunc, "jet")
        if out is not None:
            (target,) = out
            if not isinstance(target, Jet):
                _no_float(self)
            target[...] = res
            return target
        return res

    def __array_function__(self, func: Any, types: Any, args: Any, kwargs: Any) -> Any:
        impl = _JET_FUNCTIONS.get(func)
        if impl is None:
            raise IntervalError(
                f"numpy function np.{func.__name__} is not supported on interval jets "
                "(supported: "
                + ", ".join(sorted(f.__name__ for f in _JET_FUNCTIONS))
                + "); use method='sampled' or provide the constants"
            )
        return impl(*args, **kwargs)


def _jet_parts(x: Any, like: Jet) -> Jet:
    return like._const(x)


def _is_const(x: Any) -> bool:
    return not isinstance(x, Jet | Interval)


def _j_add(a: Any, b: Any, like: Jet) -> Jet:
    if _is_const(b):
        return Jet(a.val + b, a.der, a.hess)
    if _is_const(a):
        return Jet(a + b.val, b.der, b.hess)
    A, B = like._const(a), like._const(b)
    h = None if A.hess is None or B.hess is None else A.hess + B.hess
    return Jet(A.val + B.val, A.der + B.der, h)


def _j_neg(a: Jet) -> Jet:
    return Jet(-a.val, -a.der, None if a.hess is None else -a.hess)


def _j_sub(a: Any, b: Any, like: Jet) -> Jet:
    if _is_const(b):
        return Jet(a.val - b, a.der, a.hess)
    return _j_add(a, _j_neg(like._const(b)), like)


def _scale(J: Jet, c: Any) -> Jet:
    """Jet times a constant or interval (no derivative)."""
    ci = _as_interval(c)
    h = None if J.hess is None else J.hess * _expand(ci, 2)
    return Jet(J.val * ci, J.der * _expand(ci, 1), h)


def _outer(a: Interval, b: Interval) -> Interval:
    """``a[..., :, None] * b[..., None, :]``."""
    return _make(a.lo[..., :, None], a.hi[..., :, None]) * _make(
        b.lo[..., None, :], b.hi[..., None, :]
    )


def _j_mul(a: Any, b: Any, like: Jet) -> Jet:
    if not isinstance(b, Jet):
        return _scale(a, b)
    if not isinstance(a, Jet):
        return _scale(b, a)
    der = a.der * _expand(b.val, 1) + b.der * _expand(a.val, 1)
    h = None
    if a.hess is not None and b.hess is not None:
        cross = _outer(a.der, b.der)
        h = a.hess * _expand(b.val, 2) + b.hess * _expand(a.val, 2) + cross + _swap_last(cross)
    return Jet(a.val * b.val, der, h)


def _swap_last(a: Interval) -> Interval:
    return _make(np.swapaxes(a.lo, -1, -2), np.swapaxes(a.hi, -1, -2))


def _chain(a: Jet, g0: Interval, g1: Interval, g2: Interval | None) -> Jet:
    der = a.der * _expand(g1, 1)
    h = None
    if a.hess is not None:
        assert g2 is not None
        h = a.hess * _expand(g1, 2) + _outer(a.der, a.der) * _expand(g2, 2)
    return Jet(g0, der, h)


def _j_exp(a: Jet) -> Jet:
    e = _exp(a.val)
    return _chain(a, e, e, e)


def _j_log(a: Jet) -> Jet:
    _check_nonzero(_make(np.minimum(a.val.lo, 0.0), a.val.hi), "log' (1/x) of")
    r = _div(_as_interval(1.0), a.val)
    return _chain(a, _log(a.val), r, None if a.hess is None else -_square(r))


def _j_sqrt(a: Jet) -> Jet:
    _check_nonzero(_make(np.minimum(a.val.lo, 0.0), a.val.hi), "sqrt' (1/(2 sqrt x)) of")
    s = _sqrt(a.val)
    g1 = _div(_as_interval(0.5), s)
    g2 = None if a.hess is None else _div(_as_interval(-0.25), a.val * s)
    return _chain(a, s, g1, g2)


def _j_sin(a: Jet) -> Jet:
    s = _sin(a.val)
    return _chain(a, s, _cos(a.val), None if a.hess is None else -s)


def _j_cos(a: Jet) -> Jet:
    c = _cos(a.val)
    return _chain(a, c, -_sin(a.val), None if a.hess is None else -c)


def _j_tanh(a: Jet) -> Jet:
    t = _tanh(a.val)
    one_minus = _sub(_as_interval(1.0), _square(t))  # tanh' = 1 - tanh^2 in [0, 1]
    d = _make(np.maximum(one_minus.lo, 0.0), np.minimum(one_minus.hi, 1.0))
    g2 = None if a.hess is None else _as_interval(-2.0) * t * d
    return _chain(a, t, d, g2)


def _j_sinh(a: Jet) -> Jet:
    s = _sinh(a.val)
    c = _cosh(a.val)
    return _chain(a, s, c, s)


def _j_cosh(a: Jet) -> Jet:
    s = _sinh(a.val)
    c = _cosh(a.val)
    return _chain(a, c, s, c)


def _j_arctan(a: Jet) -> Jet:
    q = _add(_as_interval(1.0), _square(a.val))
    g1 = _div(_as_interval(1.0), q)
    g2 = None if a.hess is None else _div(_as_interval(-2.0) * a.val, _square(q))
    return _chain(a, _arctan(a.val), g1, g2)


def _j_square(a: Jet) -> Jet:
    return _chain(a, _square(a.val), _as_interval(2.0) * a.val, _as_interval(2.0))


def _j_recip(a: Jet) -> Jet:
    _check_nonzero(a.val, "division by")
    r = _div(_as_interval(1.0), a.val)
    r2 = _square(r)
    return _chain(a, r, -r2, None if a.hess is None else _as_interval(2.0) * r2 * r)


def _j_div(a: Any, b: Any, like: Jet) -> Jet:
    if not isinstance(b, Jet):
        bi = _as_interval(b)
        h = None if a.hess is None else a.hess / _expand(bi, 2)
        return Jet(a.val / bi, a.der / _expand(bi, 1), h)
    inv = _j_recip(b)
    return _j_mul(a, inv, like) if isinstance(a, Jet) else _scale(inv, a)


def _j_power(a: Jet, p: Any) -> Jet:
    pa = np.asarray(p, dtype=float)
    if pa.ndim and np.unique(pa).size != 1:
        raise IntervalError("x ** p needs one constant exponent p (not an array of them)")
    pv = float(pa.ravel()[0]) if pa.size else 1.0
    if pv == 0:
        return a._const(np.ones(a.shape))
    if pv == 1:
        return a
    if pv == 2:
        return _j_square(a)
    if pv == -1:
        return _j_recip(a)
    g0 = _power(a.val, pv)
    g1 = _as_interval(pv) * _power(a.val, pv - 1)
    g2 = None if a.hess is None else _as_interval(pv * (pv - 1)) * _power(a.val, pv - 2)
    return _chain(a, g0, g1, g2)


def _lin_jet(J: Jet, L: FloatArray, axis: int) -> Jet:
    """Linear map ``L`` along value axis ``axis`` of a jet."""
    h = None if J.hess is None else _linmap(J.hess, L, axis)
    return Jet(_linmap(J.val, L, axis), _linmap(J.der, L, axis), h)


def _j_matmul(like: Jet, a: Any, b: Any) -> Jet:
    if isinstance(a, Jet) and isinstance(b, Jet):
        raise IntervalError("jet @ jet is not supported (write the sums with * and +)")
    if isinstance(a, Jet):
        if isinstance(b, Interval) or np.ndim(b) != 2:
            raise IntervalError("jet @ M needs a constant 2-D matrix M")
        if a.ndim < 1:
            raise IntervalError("matmul: scalar operands are not allowed (use *)")
        return _lin_jet(a, np.asarray(b, dtype=float).T, a.ndim - 1)
    if isinstance(a, Interval) or np.ndim(a) != 2:
        raise IntervalError("M @ jet needs a constant 2-D matrix M")
    return _lin_jet(b, np.asarray(a, dtype=float), 0 if b.ndim == 1 else b.ndim - 2)


_J_UNARY: dict[Any, Callable[[Jet], Jet]] = {
    np.negative: _j_neg,
    np.positive: lambda a: a,
    np.square: _j_square,
    np.sqrt: _j_sqrt,
    np.exp: _j_exp,
    np.log: _j_log,
    np.sin: _j_sin,
    np.cos: _j_cos,
    np.tanh: _j_tanh,
    np.sinh: _j_sinh,
    np.cosh: _j_cosh,
    np.arctan: _j_arctan,
    np.reciprocal: _j_recip,
}
_J_BINARY: dict[Any, Callable[[Any, Any, Jet], Jet]] = {
    np.add: _j_add,
    np.subtract: _j_sub,
    np.multiply: _j_mul,
    np.true_divide: _j_div,
}

for _name in _METHODS:
    setattr(Jet, _name, _ufunc_method(getattr(np, _name)))


def _jets(arrays: Sequence[Any]) -> list[Jet]:
    like = next((a for a in arrays if isinstance(a, Jet)), None)
    if like is None:  # pragma: no cover - dispatch guarantees a jet
        raise IntervalError("no jet among the arrays")
    return [like._const(a) for a in arrays]


def _j_stack(arrays: Sequence[Any], axis: int = 0, **kw: Any) -> Jet:
    js = _jets(arrays)
    ax = _axis(axis, js[0].ndim + 1)
    h = None
    if all(j.hess is not None for j in js):
        h = _i_stack([j.hess for j in js], ax)
    return Jet(_i_stack([j.val for j in js], ax), _i_stack([j.der for j in js], ax), h)


def _j_concatenate(arrays: Sequence[Any], axis: int = 0, **kw: Any) -> Jet:
    js = _jets(arrays)
    ax = _axis(axis, js[0].ndim)
    h = None
    if all(j.hess is not None for j in js):
        h = _i_concatenate([j.hess for j in js], ax)
    return Jet(_i_concatenate([j.val for j in js], ax), _i_concatenate([j.der for j in js], ax), h)


def _j_zeros_like(a: Jet, dtype: Any = None, **kw: Any) -> Jet:
    return a._const(np.zeros(a.shape))


def _j_sum(a: Jet, axis: Any = None, **kw: Any) -> Jet:
    if axis is None:
        a = _j_reshape(a, (-1,))
        axis = 0
    ax = _axis(axis, a.ndim)
    h = None if a.hess is None else _sum_axis(a.hess, ax)
    return Jet(_sum_axis(a.val, ax), _sum_axis(a.der, ax), h)


def _j_reshape(a: Jet, shape: Any, **kw: Any) -> Jet:
    new = np.empty(a.shape)[...].reshape(shape).shape
    h = None if a.hess is None else a.hess.reshape((*new, a.n, a.n))
    return Jet(a.val.reshape(new), a.der.reshape((*new, a.n)), h)


_JET_FUNCTIONS: dict[Any, Callable[..., Any]] = {
    np.stack: _j_stack,
    np.concatenate: _j_concatenate,
    np.zeros_like: _j_zeros_like,
    np.empty_like: _j_zeros_like,
    np.sum: _j_sum,
    np.shape: lambda a: a.shape,
    np.ndim: lambda a: a.ndim,
    np.reshape: _j_reshape,
}


# ----------------------------------------------------------------------------------------------
# boxes, seeding, model evaluation
# ----------------------------------------------------------------------------------------------


def subdivide_box(
    lo: ArrayLike, hi: ArrayLike, subdivisions: int | ArrayLike
) -> tuple[FloatArray, FloatArray]:
    r"""Split a box into a grid of sub-boxes that cover it exactly.

    Dimension ``j`` is cut into ``subdivisions[j]`` equal parts (1: not cut; degenerate
    dimensions are never cut). Neighbouring sub-boxes share their float edges and the outer
    edges are ``lo`` and ``hi`` themselves, so the union is the box (no gaps from rounding).

    Returns
    -------
    lo, hi : ndarray (k, n)
        The :math:`k = \prod_j s_j` sub-boxes.
    """
    lo_a = np.asarray(lo, dtype=float).ravel()
    hi_a = np.asarray(hi, dtype=float).ravel()
    s = np.broadcast_to(np.asarray(subdivisions), lo_a.shape)
    if s.dtype.kind not in "iu" or np.any(s < 1):
        raise ValidationError(
            f"subdivisions must be positive integers (one, or one per dimension), got "
            f"{subdivisions!r}"
        )
    edges = []
    for j in range(lo_a.size):
        m = int(s[j]) if hi_a[j] > lo_a[j] else 1
        e = np.linspace(lo_a[j], hi_a[j], m + 1)
        e[0], e[-1] = lo_a[j], hi_a[j]
        edges.append(e)
    cells = list(itertools.product(*[range(e.size - 1) for e in edges]))
    L = np.array([[edges[j][c[j]] for j in range(lo_a.size)] for c in cells], dtype=float)
    H = np.array([[edges[j][c[j] + 1] for j in range(lo_a.size)] for c in cells], dtype=float)
    return L.reshape(len(cells), lo_a.size), H.reshape(len(cells), lo_a.size)


def box_vertices(lo: ArrayLike, hi: ArrayLike) -> FloatArray:
    """All ``2^m`` vertices of a box (``m`` = number of non-degenerate dimensions), ``(V, n)``."""
    lo_a = np.asarray(lo, dtype=float).ravel()
    hi_a = np.asarray(hi, dtype=float).ravel()
    free = np.flatnonzero(hi_a > lo_a)
    V = np.tile(lo_a, (2**free.size, 1))
    for r, combo in enumerate(itertools.product((0, 1), repeat=free.size)):
        sel = np.asarray(combo, dtype=bool)
        V[r, free] = np.where(sel, hi_a[free], lo_a[free])
    return V


def jet_variables(lo: ArrayLike, hi: ArrayLike, seed: ArrayLike, order: int = 1) -> Jet:
    r"""Independent variables over boxes: value ``[lo, hi]``, derivative ``seed``.

    Parameters
    ----------
    lo, hi : array_like (k, m)
        ``k`` boxes in ``m`` variables.
    seed : array_like (m, n)
        Derivative of each variable w.r.t. the ``n`` directions (identity: plain variables;
        ``(I, -K)`` stacked: derivatives along the pre-stabilized loop).
    order : {1, 2}
        With 2 the Hessians (zero for the variables) are carried too.
    """
    val = Interval(np.atleast_2d(lo), np.atleast_2d(hi))
    S = np.asarray(seed, dtype=float)
    if S.ndim != 2 or S.shape[0] != val.shape[-1]:
        raise DimensionError(f"seed must have shape ({val.shape[-1]}, n), got {S.shape}")
    if order not in (1, 2):
        raise ValidationError(f"order must be 1 or 2, got {order!r}")
    D = np.broadcast_to(S, (*val.shape, S.shape[1])).copy()
    h = None
    if order == 2:
        z = np.zeros((*val.shape, S.shape[1], S.shape[1]))
        h = _make(z, z.copy())
    return Jet(val, _make(D, D.copy()), h)


def as_jet(out: Any, like: Jet, shape: tuple[int, ...]) -> Jet:
    """A model function's result as a jet of ``shape`` (object arrays of 0-d jets, constant
    arrays and jets are accepted)."""
    if isinstance(out, Jet):
        res = out
    elif isinstance(out, Interval):
        res = like._const(out)
    else:
        a = np.asarray(out) if not isinstance(out, np.ndarray) else out
        if a.dtype.kind == "O":
            flat = [like._const(e) if not isinstance(e, Jet) else e for e in a.ravel()]
            if not flat:
                raise IntervalError("the model returned an empty array")
            res = _j_reshape(_j_stack(flat, axis=0), a.shape)
        elif a.dtype.kind in "biuf":
            res = like._const(a.astype(float))
        else:
            raise IntervalError(f"the model returned a {a.dtype} array on interval input")
    if res.shape != shape:
        raise IntervalError(
            f"on interval input the model returned shape {res.shape}, expected {shape}"
        )
    if res.hess is None and like.hess is not None:
        raise IntervalError("the model dropped the second derivatives")
    return res


def _call(
    f: Callable[[Any, Any], Any], X: Jet, U: Jet, vectorized: bool, nx: int, name: str
) -> Jet:
    k = X.shape[0]
    try:
        with np.errstate(all="ignore"):
            if vectorized:
                out = as_jet(f(X, U), X, (k, nx))
            else:
                rows = [as_jet(f(X[i], U[i]), X, (nx,)) for i in range(k)]
                out = _j_stack(rows, axis=0)
    except IntervalError as exc:
        raise IntervalError(
            f"{name}: the model cannot be evaluated in interval arithmetic: {exc}. Use "
            "method='sampled', pass interval_f= (the same function written with numpy "
            "operations that keep intervals), or provide the constants"
        ) from exc
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        hint = ""
        if "Cannot cast" in str(exc) or "float()" in str(exc):
            hint = (
                "; it writes interval values into a float array (a buffer from np.empty/"
                "np.zeros with a float dtype, or out=)"
            )
        raise IntervalError(
            f"{name}: the model cannot be evaluated in interval arithmetic "
            f"({type(exc).__name__}: {exc}{hint}). Use method='sampled', pass interval_f= "
            "(the same "
            "function written with numpy operators, ufuncs, x[..., i] and np.stack), or "
            "provide the constants"
        ) from exc
    return out


def discrete_map_jet(
    model: Any,
    x_lo: ArrayLike,
    x_hi: ArrayLike,
    u_lo: ArrayLike,
    u_hi: ArrayLike,
    *,
    x_seed: ArrayLike,
    u_seed: ArrayLike,
    order: int = 1,
    interval_f: Callable[[Any, Any], Any] | None = None,
) -> Jet:
    r"""Interval jet of the model's discrete map :math:`F(x, u)` over boxes.

    For a :class:`~robmpc.models.LinearModel`, :math:`F = A x + B u + c`. For a
    :class:`~robmpc.models.NonlinearModel` the map is built exactly as the model builds it:
    the discrete ``f`` itself, or for ``continuous=True`` ``substeps`` classical RK4 steps of
    length :math:`h = dt/\text{substeps}` with ``u`` held constant
    (:func:`robmpc.models.rk4_step`),

    .. math::

        k_1 = f(x,u),\ k_2 = f(x + \tfrac h2 k_1, u),\ k_3 = f(x + \tfrac h2 k_2, u),\
        k_4 = f(x + h k_3, u),\quad x^+ = x + \tfrac h6 (k_1 + 2k_2 + 2k_3 + k_4),

    evaluated on jets, so the result encloses :math:`F` and its derivatives over every box
    (the real-arithmetic RK4 map with the model's step constants).

    Parameters
    ----------
    model : LinearModel or NonlinearModel
    x_lo, x_hi : array_like (k, nx)
        State boxes (one row per box).
    u_lo, u_hi : array_like (k, nu)
        Input boxes.
    x_seed : array_like (nx, n)
    u_seed : array_like (nu, n)
        Derivatives of ``x`` and ``u`` w.r.t. the ``n`` directions (see
        :func:`jet_variables`): ``([I, 0], [0, I])`` gives :math:`[\partial_x F,
        \partial_u F]`; ``(I, -K)`` gives :math:`\partial_x F - \partial_u F K`.
    order : {1, 2}
    interval_f : callable, optional
        Function used in place of ``model.f`` (same signature, batching and meaning) when the
        model's own code cannot run on intervals (e.g. it writes into float buffers).

    Raises
    ------
    IntervalError
        If the model cannot be evaluated on intervals (the message says why and what to do).
    """
    if interval_f is not None and not callable(interval_f):
        raise ValidationError(
            f"interval_f must be a callable f(x, u) like the model's f, got "
            f"{type(interval_f).__name__}"
        )
    X = jet_variables(x_lo, x_hi, x_seed, order)
    U = jet_variables(u_lo, u_hi, u_seed, order)
    if X.shape[0] != U.shape[0]:
        raise DimensionError(f"{X.shape[0]} state boxes but {U.shape[0]} input boxes")
    if getattr(model, "is_linear", False) and interval_f is None:
        A = np.asarray(model.A, dtype=float)
        B = np.asarray(model.B, dtype=float)
        out = X @ A.T
        if B.shape[1]:
            out = out + U @ B.T
        return out + np.asarray(getattr(model, "c", np.zeros(A.shape[0])), dtype=float)
    f = interval_f if interval_f is not None else getattr(model, "f", None)
    if f is None or not hasattr(model, "continuous"):
        raise IntervalError(
            f"{type(model).__name__} has no model function to evaluate on intervals; use "
            "method='sampled' or provide the constants"
        )
    nx = int(model.nx)
    vec = bool(getattr(model, "vectorized", True))
    name = str(getattr(model, "name", type(model).__name__))
    if not model.continuous:
        return _call(f, X, U, vec, nx, name)
    h = float(model.dt) / int(model.substeps)
    x = X
    for _ in range(int(model.substeps)):
        k1 = _call(f, x, U, vec, nx, name)
        k2 = _call(f, x + 0.5 * h * k1, U, vec, nx, name)
        k3 = _call(f, x + 0.5 * h * k2, U, vec, nx, name)
        k4 = _call(f, x + h * k3, U, vec, nx, name)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
