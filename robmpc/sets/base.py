"""The :class:`ConvexSet` interface shared by every set in :mod:`robmpc.sets`.

A convex set :math:`S \\subseteq \\mathbb{R}^n` is used by the rest of robmpc almost only
through its support function

.. math::

    h_S(d) = \\sup_{s \\in S} d^\\top s ,

because tightening a polytope :math:`\\{x : F x \\le f\\}` by :math:`S` is
:math:`\\{x : F_j x \\le f_j - h_S(F_j^\\top)\\}` (docs/theory.md §0.1). Every set therefore
implements a vectorized :meth:`ConvexSet.support`; membership, affine images, emptiness and a
2-D plot complete the protocol.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import DimensionError

__all__ = ["ConvexSet"]

FloatArray = NDArray[np.float64]


class ConvexSet(ABC):
    """Abstract convex set in :math:`\\mathbb{R}^n`.

    Subclasses implement :attr:`dim`, :meth:`support`, :meth:`contains`, :meth:`affine_map`,
    :meth:`is_empty` and :meth:`plot`. Arrays of directions or points are row-wise: ``d`` of
    shape ``(n,)`` is one direction, ``(k, n)`` are ``k`` directions.
    """

    # Let ``ndarray @ set`` and ``ndarray + set`` fall through to the set's reflected operators.
    __array_ufunc__ = None

    @property
    @abstractmethod
    def dim(self) -> int:
        """Dimension :math:`n` of the ambient space."""

    @abstractmethod
    def support(self, d: ArrayLike) -> Any:
        """Support function :math:`h_S(d) = \\sup_{s \\in S} d^\\top s`.

        ``d`` of shape ``(n,)`` gives a float, ``(k, n)`` gives an array ``(k,)``.
        """

    @abstractmethod
    def contains(self, x: ArrayLike, tol: float = 1e-9) -> Any:
        """Membership test: ``x`` ``(n,)`` gives a bool, ``(k, n)`` gives a bool array ``(k,)``."""

    @abstractmethod
    def affine_map(self, M: ArrayLike, t: ArrayLike | None = None) -> ConvexSet:
        """Image :math:`\\{M x + t : x \\in S\\}`."""

    @abstractmethod
    def is_empty(self) -> bool:
        """True if the set has no points."""

    @abstractmethod
    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw a 2-D set on a matplotlib axes (created if None); returns the axes."""

    def __contains__(self, x: object) -> bool:
        return bool(self.contains(np.asarray(x, dtype=float)))

    # ------------------------------------------------------------------ helpers for subclasses
    def _directions(self, name: str, d: ArrayLike) -> tuple[FloatArray, bool]:
        """Return ``d`` as a ``(k, n)`` array and whether a single vector was given."""
        try:
            arr = np.asarray(d, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DimensionError(f"{name} must be a numeric array") from exc
        if np.ndim(arr) == 1:
            return as_vector(name, arr, self.dim).reshape(1, -1), True
        if np.ndim(arr) == 2:
            return as_matrix(name, arr, (None, self.dim)), False
        raise DimensionError(
            f"{name} must have shape ({self.dim},) or (k, {self.dim}), got shape {np.shape(arr)}"
        )

    def _points(self, name: str, x: ArrayLike) -> tuple[FloatArray, bool]:
        """Return points ``x`` as a ``(k, n)`` array and whether a single point was given."""
        return self._directions(name, x)
