r"""Bounds of a disturbance set in a norm: :math:`\bar w = \sup_{w \in W} \|w\|`.

The tubes need the size of the disturbance set in the tube norm (docs/theory.md §1.3, §1.5):
from the vertices of :math:`W` where they exist (:func:`set_vertices`), otherwise from its
support function.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_matrix, as_square, check_pd
from robmpc.exceptions import (
    DimensionError,
    ValidationError,
)
from robmpc.tubes.base import FloatArray
from robmpc.tubes.norms import _parse_norm, _sqrt_and_inv_sqrt, dual_norm


def set_vertices(name: str, W: Any, n: int | None) -> FloatArray | None:
    """Vertices of a (disturbance) set, where they are available.

    Parameters
    ----------
    name : str
        Name of the argument, for error messages.
    W : array_like (k, n) or set
        An array of vertices (returned as a validated ``(k, n)`` matrix); a set with an
        H-representation ``H w <= h`` that is an axis-aligned box (its :math:`2^n` corners);
        or a set with a ``vertices()`` method (e.g. :class:`~robmpc.sets.Polytope`).
    n : int or None
        Expected dimension of an array of vertices (``None``: any).

    Returns
    -------
    ndarray (V, n) or None
        The vertices, or ``None`` for a set that has neither (an ellipsoid) or whose
        ``vertices()`` fails; callers then use the support function instead.
    """
    if not hasattr(W, "support"):
        return as_matrix(name, W, (None, n))
    H = getattr(W, "H", None)
    h = getattr(W, "h", None)
    if H is not None and h is not None:
        H = np.asarray(H, dtype=float)
        h = np.asarray(h, dtype=float)
        dim = H.shape[1]
        lb, ub = np.full(dim, -np.inf), np.full(dim, np.inf)
        is_box = True
        for row, val in zip(H, h):
            nz = np.flatnonzero(np.abs(row) > 1e-14)
            if nz.size != 1:
                is_box = False
                break
            j = int(nz[0])
            if row[j] > 0:
                ub[j] = min(ub[j], val / row[j])
            else:
                lb[j] = max(lb[j], val / row[j])
        if is_box and np.all(np.isfinite(lb)) and np.all(np.isfinite(ub)):
            return np.array(list(itertools.product(*zip(lb, ub))), dtype=float)
    vert = getattr(W, "vertices", None)
    if callable(vert):
        try:
            return np.asarray(vert(), dtype=float)
        except Exception:  # fall through to the error below
            return None
    return None


def disturbance_bound(W: Any, norm: Any = "2") -> float:
    r"""Smallest :math:`\mu` with :math:`W \subseteq \{w : \|w\| \le \mu\}`.

    A norm is convex, so its maximum over a polytope is attained at a vertex:
    :math:`\mu = \max_{v \in \mathrm{vert}(W)} \|v\|`. ``W`` may be an array of vertices
    ``(k, n)``, a set with ``vertices()``, a box given as a Polytope (vertices enumerated
    exactly), or an ellipsoid :math:`\{(w - c)^T S^{-1} (w - c) \le 1\}` (attributes
    ``center`` and ``shape``), for which the bound :math:`\|c\| + \max_{\|S^{-1/2}e\|\le 1}
    \|e\|` is used (exact when :math:`c = 0` and the norm is "2" or a P-norm).

    Parameters
    ----------
    W : set or array_like (k, n)
    norm : {"2", "inf", "1"} or array_like (n, n)
    """
    kind, P = _parse_norm("norm", norm)
    if hasattr(W, "center") and hasattr(W, "shape") and not hasattr(W, "H"):
        c = np.asarray(W.center, dtype=float)
        S = np.asarray(W.shape, dtype=float)
        Ls, Vs = np.linalg.eigh(S)
        Sh = (Vs * np.sqrt(np.maximum(Ls, 0))) @ Vs.T
        if kind == "P":
            assert P is not None
            Ph, _ = _sqrt_and_inv_sqrt(P)
            spread = float(np.linalg.norm(Ph @ Sh, 2))
            return float(np.sqrt(c @ P @ c)) + spread
        if kind == "2":
            spread = float(np.linalg.norm(Sh, 2))
        elif kind == "inf":
            spread = float(np.max(np.sqrt(np.diag(S))))
        else:  # 1-norm: max over sign vectors s of ||S^{1/2} s||_2
            n = S.shape[0]
            if n > 16:
                raise ValidationError("1-norm bound of an ellipsoid needs n <= 16")
            spread = max(
                float(np.linalg.norm(Sh @ np.array(s)))
                for s in itertools.product((-1, 1), repeat=n)
            )
        return float(dual_norm(c[None], {"2": "2", "inf": "1", "1": "inf"}[kind])[0]) + spread
    n = P.shape[0] if P is not None else None
    V = set_vertices("W", W, n)
    if V is None or V.size == 0:
        raise ValidationError(
            "W must be an array of vertices, a box Polytope, a set with vertices(), or an "
            f"ellipsoid; got {type(W).__name__} without usable vertices"
        )
    if kind == "2":
        vals = np.linalg.norm(V, axis=1)
    elif kind == "inf":
        vals = np.max(np.abs(V), axis=1)
    elif kind == "1":
        vals = np.sum(np.abs(V), axis=1)
    else:
        assert P is not None
        if V.shape[1] != P.shape[0]:
            raise DimensionError(f"W has dimension {V.shape[1]} but P is {P.shape}")
        vals = np.sqrt(np.einsum("ki,ij,kj->k", V, P, V))
    return float(np.max(vals))


def disturbance_bound_P(P: ArrayLike, W: Any) -> float:
    r""":math:`\bar w = \max_{w \in W} \|w\|_P = \max_{v \in \mathrm{vert}(W)} (v^T P v)^{1/2}`.

    The disturbance bound of the contraction tube (docs/theory.md §1.5: "for a box, take the max
    over its vertices"). See :func:`disturbance_bound` for the accepted forms of ``W``.
    """
    Pm = check_pd("P", as_square("P", P))
    return disturbance_bound(W, Pm)
