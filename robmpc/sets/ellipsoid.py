"""Ellipsoids :math:`E(c, P) = \\{x : (x - c)^\\top P^{-1} (x - c) \\le 1\\}`, :math:`P \\succ 0`.

Equivalently :math:`E(c, P) = \\{c + P^{1/2} u : \\|u\\|_2 \\le 1\\}`, so that

* support function :math:`h_E(d) = c^\\top d + \\|P^{1/2} d\\|_2`,
* affine image :math:`M E + t = E(M c + t, M P M^\\top)` (exact when ``M`` has full row rank),
* volume :math:`\\operatorname{vol}(B_n)\\sqrt{\\det P}` with
  :math:`\\operatorname{vol}(B_n) = \\pi^{n/2} / \\Gamma(n/2 + 1)`.

The containment test :meth:`Ellipsoid.contains_ellipsoid` is exact (S-procedure, solved as a
one-dimensional trust-region secular equation; docs/theory.md §4.3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import brentq

from robmpc._validation import as_matrix, as_vector, check_pd
from robmpc.exceptions import DimensionError, SetError, ValidationError
from robmpc.sets.base import ConvexSet

__all__ = ["Ellipsoid"]

FloatArray = NDArray[np.float64]


class Ellipsoid(ConvexSet):
    """Ellipsoid :math:`\\{x : (x - c)^\\top P^{-1} (x - c) \\le 1\\}`.

    Parameters
    ----------
    center : array_like, shape (n,)
        Centre :math:`c`.
    shape : array_like, shape (n, n)
        Shape matrix :math:`P`, symmetric positive definite (else
        :class:`~robmpc.exceptions.ValidationError`). Its eigenvalues are the squared
        semi-axes.
    """

    def __init__(self, center: ArrayLike, shape: ArrayLike) -> None:
        c = as_vector("center", center)
        n = c.shape[0]
        P = check_pd("shape", as_matrix("shape", shape, (n, n)))
        c.setflags(write=False)
        P.setflags(write=False)
        self._c: FloatArray = c
        self._P: FloatArray = P
        lam, Q = np.linalg.eigh(P)
        self._eig = lam
        self._sqrt = (Q * np.sqrt(lam)) @ Q.T
        self._sqrt.setflags(write=False)
        self._chol = cho_factor(P, lower=True)

    @classmethod
    def ball(cls, center: ArrayLike, radius: float) -> Ellipsoid:
        """Euclidean ball :math:`\\{x : \\|x - c\\|_2 \\le r\\}` (``radius > 0``)."""
        c = as_vector("center", center)
        r = float(radius)
        if not np.isfinite(r) or r <= 0:
            raise ValidationError(f"radius must be a finite positive number, got {radius!r}")
        return cls(c, r * r * np.eye(c.shape[0]))

    # ------------------------------------------------------------------ properties
    @property
    def center(self) -> FloatArray:
        """Centre :math:`c`, shape ``(n,)`` (read-only)."""
        return self._c

    @property
    def shape(self) -> FloatArray:
        """Shape matrix :math:`P`, shape ``(n, n)`` (read-only)."""
        return self._P

    @property
    def sqrt_shape(self) -> FloatArray:
        """Symmetric square root :math:`P^{1/2}` (read-only)."""
        return self._sqrt

    @property
    def semi_axes(self) -> FloatArray:
        """Semi-axis lengths :math:`\\sqrt{\\lambda_i(P)}`, ascending."""
        return np.sqrt(self._eig)

    @property
    def dim(self) -> int:
        return int(self._c.shape[0])

    def __repr__(self) -> str:
        return f"Ellipsoid(center={self._c.tolist()}, semi_axes={self.semi_axes.tolist()})"

    # ------------------------------------------------------------------ protocol
    def support(self, d: ArrayLike) -> Any:
        """Support function :math:`h_E(d) = c^\\top d + \\|P^{1/2} d\\|_2`.

        ``d`` of shape ``(n,)`` gives a float, ``(k, n)`` gives ``(k,)``.
        """
        D, single = self._directions("d", d)
        vals = D @ self._c + np.linalg.norm(D @ self._sqrt, axis=1)
        return float(vals[0]) if single else vals

    def contains(self, x: ArrayLike, tol: float = 1e-9) -> Any:
        """Membership :math:`(x - c)^\\top P^{-1} (x - c) \\le 1 + tol`."""
        X, single = self._points("x", x)
        Y = X - self._c
        q = np.einsum("ij,ij->i", Y, cho_solve(self._chol, Y.T).T)
        ok = q <= 1.0 + tol
        return bool(ok[0]) if single else ok

    def affine_map(self, M: ArrayLike, t: ArrayLike | None = None) -> Ellipsoid:
        """Image :math:`M E + t = E(M c + t, M P M^\\top)`.

        Raises
        ------
        SetError
            If ``M`` does not have full row rank (the image is a flat ellipsoid, which this
            class cannot represent).
        """
        Mm = as_matrix("M", M, (None, self.dim))
        p = Mm.shape[0]
        tv = np.zeros(p) if t is None else as_vector("t", t, p)
        P2 = Mm @ self._P @ Mm.T
        try:
            P2 = check_pd("M P M^T", 0.5 * (P2 + P2.T))
        except ValidationError as exc:
            raise SetError(
                "affine_map: M does not have full row rank, the image is a degenerate "
                "ellipsoid; use support functions (h(d) = h_E(M^T d) + t^T d) instead"
            ) from exc
        return Ellipsoid(Mm @ self._c + tv, P2)

    def linear_map(self, M: ArrayLike) -> Ellipsoid:
        """Image :math:`M E`."""
        return self.affine_map(M)

    def translate(self, t: ArrayLike) -> Ellipsoid:
        """Translate: :math:`E(c + t, P)`."""
        return Ellipsoid(self._c + as_vector("t", t, self.dim), self._P)

    def scale(self, a: float) -> Ellipsoid:
        """Scaled set :math:`a E = E(a c, a^2 P)` for ``a != 0``."""
        a = float(a)
        if not np.isfinite(a) or a == 0.0:
            raise ValidationError(f"a must be finite and nonzero, got {a!r}")
        return Ellipsoid(a * self._c, a * a * self._P)

    def is_empty(self) -> bool:
        """Always False (a PD shape matrix gives a full-dimensional set)."""
        return False

    def is_bounded(self) -> bool:
        """Always True."""
        return True

    def chebyshev_center(self) -> tuple[FloatArray, float]:
        """Largest inscribed ball: centre :math:`c`, radius :math:`\\sqrt{\\lambda_{\\min}(P)}`."""
        return self._c.copy(), float(math.sqrt(self._eig[0]))

    def volume(self) -> float:
        """Volume :math:`\\pi^{n/2} / \\Gamma(n/2 + 1) \\cdot \\sqrt{\\det P}`."""
        n = self.dim
        log_unit = 0.5 * n * math.log(math.pi) - math.lgamma(0.5 * n + 1.0)
        return float(math.exp(log_unit + 0.5 * float(np.sum(np.log(self._eig)))))

    def boundary_points(self, k: int = 200) -> FloatArray:
        """``k`` points :math:`c + P^{1/2} (\\cos t, \\sin t)` on the boundary of a 2-D ellipsoid.

        Returns an array ``(k, 2)``; the first point is not repeated at the end.
        """
        if self.dim != 2:
            raise DimensionError(
                f"boundary_points needs a 2-D ellipsoid, this one has dim {self.dim}"
            )
        if int(k) != k or k < 3:
            raise ValidationError(f"k must be an integer >= 3, got {k!r}")
        t = np.linspace(0.0, 2.0 * np.pi, int(k), endpoint=False)
        U = np.column_stack([np.cos(t), np.sin(t)])
        return self._c + U @ self._sqrt

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw a 2-D ellipsoid (see :func:`robmpc.plotting.plot_ellipsoid`)."""
        from robmpc.plotting import plot_ellipsoid  # lazy: plotting needs matplotlib (optional)

        return plot_ellipsoid(self, ax=ax, **kwargs)

    # ------------------------------------------------------------------ containment
    def containment_ratio(self, other: Ellipsoid) -> float:
        """Smallest :math:`r \\ge 0` with :math:`E_2 \\subseteq c + r (E - c)`.

        With :math:`P = L L^\\top` (Cholesky), :math:`A = L^{-1} P_2^{1/2}` and
        :math:`b = L^{-1}(c_2 - c)`,

        .. math::

            r^2 = \\max_{\\|u\\|_2 \\le 1} \\|A u + b\\|_2^2
                = \\min_{\\mu \\ge \\lambda_{\\max}(A^\\top A)}
                  \\mu + \\|b\\|^2 + \\sum_i \\frac{\\beta_i^2}{\\mu - \\lambda_i},

        where :math:`A^\\top A = Q \\operatorname{diag}(\\lambda) Q^\\top` and
        :math:`\\beta = Q^\\top A^\\top b`. The equality is the S-lemma (lossless for one
        quadratic constraint). The minimizer solves the secular equation
        :math:`\\sum_i \\beta_i^2 / (\\mu - \\lambda_i)^2 = 1` on
        :math:`(\\lambda_{\\max}, \\lambda_{\\max} + \\|\\beta\\|]` (Brent's method), or is
        :math:`\\lambda_{\\max}` in the "hard case".
        """
        if not isinstance(other, Ellipsoid):
            raise SetError(f"other must be an Ellipsoid, got {type(other).__name__}")
        if other.dim != self.dim:
            raise DimensionError(f"other has dimension {other.dim}, expected {self.dim}")
        # np.linalg.solve: scipy's solve_triangular is slow for tiny matrices on some BLAS builds.
        L = np.tril(self._chol[0])
        A = np.linalg.solve(L, other.sqrt_shape)
        b = np.linalg.solve(L, other.center - self._c)
        lam, Q = np.linalg.eigh(A.T @ A)
        lam = np.maximum(lam, 0.0)
        beta = Q.T @ (A.T @ b)
        lmax = float(lam[-1])
        gap = lmax - lam  # >= 0, exact zeros for the largest eigenvalue(s)
        bb = float(b @ b)
        nb = float(np.linalg.norm(beta))

        # Ratios beta_i / (tau + gap_i) are formed before squaring so that tiny offsets
        # (|beta| ~ 1e-150) neither underflow to 0/0 nor overflow.
        def phi(tau: float) -> float:  # objective at mu = lmax + tau
            return lmax + tau + bb + float(np.sum(beta * (beta / (tau + gap))))

        if nb == 0.0:
            t = lmax + bb
        else:

            def dphi(tau: float) -> float:
                return 1.0 - float(np.sum((beta / (tau + gap)) ** 2))

            lo = nb * 1e-15
            if dphi(lo) >= 0.0:  # hard case: the minimizer is mu = lmax
                t = phi(lo)
            else:
                hi = nb * (1.0 + 1e-9)  # dphi(hi) > 0 since sum beta_i^2 = nb^2
                tau = brentq(dphi, lo, hi, xtol=1e-15 * max(1.0, nb), rtol=1e-15, maxiter=500)
                t = phi(tau)
        return float(math.sqrt(max(t, 0.0)))

    def contains_ellipsoid(self, other: Ellipsoid, tol: float = 1e-9) -> bool:
        """Exact test :math:`E_2 \\subseteq E` (``other`` inside ``self``).

        True iff :meth:`containment_ratio` is at most :math:`1 + tol`.
        """
        return self.containment_ratio(other) <= 1.0 + tol

    def minkowski_sum_outer(self, other: Ellipsoid, p: float | None = None) -> Ellipsoid:
        """Outer ellipsoid of the Minkowski sum :math:`E_1 \\oplus E_2` (not exact).

        :math:`E(c_1 + c_2, (1 + 1/p) P_1 + (1 + p) P_2)` contains the sum for every
        :math:`p > 0`; the default :math:`p = \\sqrt{\\operatorname{tr} P_1 /
        \\operatorname{tr} P_2}` minimizes the trace. The exact sum of two ellipsoids is not an
        ellipsoid; its support function is :math:`h_{E_1} + h_{E_2}`.
        """
        if not isinstance(other, Ellipsoid):
            raise SetError(f"other must be an Ellipsoid, got {type(other).__name__}")
        if other.dim != self.dim:
            raise DimensionError(f"other has dimension {other.dim}, expected {self.dim}")
        if p is None:
            p = math.sqrt(float(np.trace(self._P)) / float(np.trace(other.shape)))
        if not np.isfinite(p) or p <= 0:
            raise ValidationError(f"p must be a finite positive number, got {p!r}")
        shape = (1.0 + 1.0 / p) * self._P + (1.0 + p) * other.shape
        return Ellipsoid(self._c + other.center, shape)

    def __add__(self, other: object) -> Ellipsoid:
        if isinstance(other, np.ndarray | list | tuple):
            return self.translate(np.asarray(other, dtype=float))
        return NotImplemented

    __radd__ = __add__

    def __rmatmul__(self, M: object) -> Ellipsoid:
        return self.linear_map(np.asarray(M, dtype=float))
