"""Boxes, jet seeding and the interval evaluation of a model's discrete map.

:func:`discrete_map_jet` evaluates :math:`F(x, u)` (the model's discrete map, RK4 as the model
builds it) on interval jets over boxes: the enclosures that the certified bounds of
:mod:`robmpc.tubes.estimates` and :func:`robmpc.tubes.certify_terminal` are built from.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc.exceptions import DimensionError, IntervalError, ValidationError
from robmpc.interval.arithmetic import Interval, _make
from robmpc.interval.base import FloatArray
from robmpc.interval.jet import Jet, _j_reshape, _j_stack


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
