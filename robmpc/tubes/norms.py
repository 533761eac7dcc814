r"""Norms of the tubes: parsing a norm spec, dual norms, and :math:`P`-norm helpers.

A tube of radius :math:`r` in a norm :math:`\|\cdot\|` tightens the row :math:`c^T x \le d` by
:math:`r \|c\|_*` (docs/theory.md §0.2); for :math:`\|x\|_P = (x^T P x)^{1/2}` the dual norm is
:math:`\|P^{-1/2} c\|_2` (:func:`inv_sqrt_apply`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_square, check_pd
from robmpc.exceptions import ValidationError
from robmpc.tubes.base import FloatArray, _rows

NormSpec = str | int | float | ArrayLike


def _parse_norm(name: str, norm: Any) -> tuple[str, FloatArray | None]:
    """Normalize a norm spec to ``("2"|"inf"|"1", None)`` or ``("P", P)``."""
    if isinstance(norm, str):
        key = norm.strip().lower()
        if key in ("2", "l2", "euclidean"):
            return "2", None
        if key in ("inf", "infinity", "linf", "max"):
            return "inf", None
        if key in ("1", "l1"):
            return "1", None
        raise ValidationError(
            f"{name} must be '2', 'inf', '1' or a positive definite matrix P (norm sqrt(x'Px)); "
            f"got {norm!r}"
        )
    if np.isscalar(norm):
        val = float(norm)  # type: ignore[arg-type]
        if val == 2.0:
            return "2", None
        if val == 1.0:
            return "1", None
        if math.isinf(val) and val > 0:
            return "inf", None
        raise ValidationError(f"{name} must be 2, 1, inf or a PD matrix, got {norm!r}")
    P = check_pd(name, as_square(name, norm))
    return "P", P


def _norm_label(kind: str, P: FloatArray | None) -> str:
    return "P-norm ||x||_P = sqrt(x'Px)" if kind == "P" else f"{kind}-norm"


def inv_sqrt_apply(P: FloatArray, C: FloatArray) -> FloatArray:
    r"""Row-wise :math:`\|P^{-1/2} c_j\|_2 = (c_j^T P^{-1} c_j)^{1/2}` for the rows of ``C``.

    This is the dual norm of :math:`\|x\|_P = (x^T P x)^{1/2}`: a :math:`P`-norm ball of radius
    :math:`r` tightens the row :math:`c_j^T x \le d_j` by :math:`r \|P^{-1/2} c_j\|_2`. Computed
    with the Cholesky factor :math:`P = L L^T` as :math:`\|L^{-1} c_j\|_2` (no matrix square
    root). No checks: use :func:`dual_norm` for validated input.

    Parameters
    ----------
    P : ndarray (n, n)
        Symmetric positive definite.
    C : ndarray (m, n)
        Rows :math:`c_j`.

    Returns
    -------
    ndarray (m,)
        :math:`\|P^{-1/2} c_j\|_2`.
    """
    L = np.linalg.cholesky(P)
    Y = np.linalg.solve(L, C.T)  # L^{-1} c, so ||.||^2 = c' P^{-1} c
    return np.sqrt(np.sum(Y * Y, axis=0))


def _sqrt_and_inv_sqrt(P: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Symmetric square root :math:`P^{1/2}` and its inverse (eigendecomposition of ``P``)."""
    lam, V = np.linalg.eigh(P)
    return (V * np.sqrt(lam)) @ V.T, (V / np.sqrt(lam)) @ V.T


def dual_norm(C: ArrayLike, norm: NormSpec = "2") -> FloatArray:
    r"""Dual norms :math:`\|c_j\|_*` of the rows of ``C``.

    :math:`\|c\|_* = \sup_{\|e\| \le 1} c^T e` is the support function of the unit ball, so a
    ball of radius :math:`r` tightens the row :math:`c^T x \le d` by :math:`r \|c\|_*`
    (docs/theory.md §0.2).

    Parameters
    ----------
    C : array_like, shape (m, n) or (n,)
        Rows :math:`c_j`.
    norm : {"2", "inf", "1"} or array_like (n, n)
        The primal norm. A positive definite matrix ``P`` means :math:`\|x\|_P = (x^T P x)^{1/2}`,
        whose dual is :math:`\|P^{-1/2} c\|_2`.

    Returns
    -------
    ndarray, shape (m,)
        ``||c||_2`` for ``"2"``, ``||c||_1`` for ``"inf"``, ``||c||_inf`` for ``"1"``,
        ``||P^{-1/2} c||_2`` for a matrix.
    """
    kind, P = _parse_norm("norm", norm)
    C = _rows("C", C, P.shape[0] if P is not None else None)
    if kind == "2":
        return np.linalg.norm(C, axis=1)
    if kind == "inf":
        return np.sum(np.abs(C), axis=1)
    if kind == "1":
        return np.max(np.abs(C), axis=1) if C.shape[1] else np.zeros(C.shape[0])
    assert P is not None
    return inv_sqrt_apply(P, C)
