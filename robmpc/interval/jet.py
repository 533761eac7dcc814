"""Interval jets (:class:`Jet`): enclosures of a value and its first (and second) derivatives.

Forward-mode differentiation with interval arithmetic: each operation applies the chain rule
to the enclosures of :mod:`robmpc.interval.arithmetic`, so the derivative parts enclose the
derivatives over the whole box the jet was seeded on.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from robmpc.exceptions import DimensionError, IntervalError
from robmpc.interval.arithmetic import (
    Interval,
    _add,
    _arctan,
    _as_interval,
    _check_nonzero,
    _cos,
    _cosh,
    _div,
    _exp,
    _i_concatenate,
    _i_stack,
    _log,
    _make,
    _power,
    _sin,
    _sinh,
    _sqrt,
    _square,
    _sub,
    _sum_axis,
    _tanh,
    _unsupported_ufunc,
    linear_map,
)
from robmpc.interval.base import (
    _METHODS,
    FloatArray,
    _axis,
    _Enclosure,
    _index,
    _no_float,
    _ufunc_method,
)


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
    h = None if J.hess is None else linear_map(J.hess, L, axis)
    return Jet(linear_map(J.val, L, axis), linear_map(J.der, L, axis), h)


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
