"""Second-order-cone blocks of an :class:`~robmpc.programs.SOCP`.

A block is

.. math:: \\| G_{1:} x + g_{1:} \\|_2 \\le G_0 x + g_0 ;

the rotated cone :math:`2 a b \\ge \\|c\\|^2` is converted to an ordinary one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError
from robmpc.programs.matrices import _as_vec, as_csc

__all__ = ["RotatedSecondOrderCone", "SecondOrderCone", "cones_with_values"]

FloatArray = NDArray[np.float64]


def _cone_data(
    G: ArrayLike | sp.spmatrix, g: ArrayLike | None, min_rows: int, too_few: str
) -> tuple[sp.csc_matrix, FloatArray]:
    """Checked ``(G, g)`` of a cone block: ``G`` as CSC with at least ``min_rows`` rows and
    ``g`` finite of matching length (default zero); ``too_few`` is the error message."""
    Gc = as_csc(
        "G", G if sp.issparse(G) else np.atleast_2d(np.asarray(G, dtype=float)), (None, None)
    )
    k = Gc.shape[0]
    if k < min_rows:
        raise DimensionError(too_few)
    return Gc, (np.zeros(k) if g is None else _as_vec("g", g, k, allow_inf=False))


class SecondOrderCone:
    """Second-order-cone block ``||G[1:] x + g[1:]||_2 <= G[0] x + g[0]``.

    Parameters
    ----------
    G : (k, n) array_like or sparse, k >= 1
        First row is the "t" side (right-hand side of the inequality).
    g : (k,) array_like, optional
        Offset (default zero).

    In the standard conic form this is ``s = G x + g`` in ``Q^k = {(t, w): ||w|| <= t}``. Its
    dual variable ``z`` (reported in :attr:`robmpc.Solution.z`) also lies in ``Q^k`` and enters
    stationarity as ``P x + q + A^T y - sum_i G_i^T z_i = 0``.
    """

    __slots__ = ("G", "dim", "g")

    def __init__(self, G: ArrayLike | sp.spmatrix, g: ArrayLike | None = None) -> None:
        self.G, self.g = _cone_data(
            G, g, 1, "a second-order cone needs at least one row (the t row)"
        )
        self.dim = int(self.G.shape[0])

    @property
    def n(self) -> int:
        """Number of decision variables the cone acts on."""
        return int(self.G.shape[1])

    def residual(self, x: ArrayLike) -> float:
        """Cone violation ``max(0, ||w|| - t)`` at ``x`` (0 inside the cone)."""
        s = self.G @ np.asarray(x, dtype=float) + self.g
        return max(0.0, float(np.linalg.norm(s[1:]) - s[0]))

    def __repr__(self) -> str:
        return f"SecondOrderCone(dim={self.dim}, n={self.n})"


class RotatedSecondOrderCone:
    """Rotated cone ``2 a b >= ||w||^2, a >= 0, b >= 0`` with ``(a, b, w) = G x + g``.

    This is the MOSEK convention (factor 2). It is not a separate solver cone: the standard
    reformulation

    .. math::

        2ab \\ge \\|w\\|^2,\\ a, b \\ge 0 \\iff
        \\left\\| \\left(\\tfrac{a-b}{\\sqrt2}, w\\right) \\right\\|_2 \\le \\tfrac{a+b}{\\sqrt2}

    (since ``(a+b)^2/2 - (a-b)^2/2 = 2ab``) turns it into an ordinary
    :class:`SecondOrderCone`; :meth:`to_soc` returns it and :class:`SOCP` converts on
    construction. Needs ``k >= 2`` rows.
    """

    __slots__ = ("G", "dim", "g")

    def __init__(self, G: ArrayLike | sp.spmatrix, g: ArrayLike | None = None) -> None:
        self.G, self.g = _cone_data(
            G, g, 2, "a rotated second-order cone needs at least two rows (a and b)"
        )
        self.dim = int(self.G.shape[0])

    def to_soc(self) -> SecondOrderCone:
        """The equivalent :class:`SecondOrderCone` (rows ``(a+b)/√2, (a-b)/√2, w``)."""
        k = self.dim
        r = 1.0 / math.sqrt(2.0)
        T = sp.lil_matrix((k, k))
        T[0, 0] = r
        T[0, 1] = r
        T[1, 0] = r
        T[1, 1] = -r
        for i in range(2, k):
            T[i, i] = 1.0
        Tc = T.tocsc()
        return SecondOrderCone(Tc @ self.G, Tc @ self.g)


def cones_with_values(
    cones: Sequence[SecondOrderCone], Gx: FloatArray | None, g: FloatArray | None
) -> tuple[SecondOrderCone, ...]:
    """Cones with the patterns of ``cones`` and the values ``Gx`` / ``g`` (unchecked).

    ``Gx`` / ``g`` are flat in the order of :meth:`SOCP.cone_values` (None keeps the current
    values); the lengths must already be right. The new matrices own copies of the values.
    """
    out: list[SecondOrderCone] = []
    kG = kg = 0
    for c in cones:
        G = c.G
        if Gx is not None:
            G = sp.csc_matrix((Gx[kG : kG + G.nnz].copy(), G.indices, G.indptr), shape=G.shape)
        gi = c.g if g is None else g[kg : kg + c.dim].copy()
        kG += c.G.nnz
        kg += c.dim
        new = object.__new__(SecondOrderCone)
        new.G, new.g, new.dim = G, gi, c.dim
        out.append(new)
    return tuple(out)
