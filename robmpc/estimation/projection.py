"""Euclidean projection onto an ellipsoid and the projected-LMS point estimator.

The point estimate used in the MPC cost is kept separate from the set used for robustness
(docs/theory.md §4.4 and 5.1; Lorenzen, Cannon & Allgöwer 2019; Köhler et al. 2019): LMS (or RLS)
gives ``theta_hat`` and it is projected onto the current parameter set so that it stays
admissible.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol, Union, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.estimation.obe import _check_ellipsoid
from robmpc.exceptions import EstimationError

if TYPE_CHECKING:  # pragma: no cover
    from robmpc.sets.ellipsoid import Ellipsoid

__all__ = ["PointEstimator", "ProjectedLMS", "project_onto_ellipsoid"]

FloatArray = NDArray[np.float64]


def _project_arrays(p: FloatArray, c: FloatArray, S: FloatArray) -> tuple[FloatArray, float]:
    """Projection of ``p`` onto ``E(c, S)``; returns (x, mu) with ``mu`` the multiplier."""
    d = p - c
    lam, U = np.linalg.eigh(0.5 * (S + S.T))
    z = U.T @ d
    if float(np.sum(z * z / lam)) <= 1.0:
        return p.copy(), 0.0
    w = lam * z * z  # secular: f(mu) = sum lam_i z_i^2 / (lam_i + mu)^2 = 1, mu > 0

    def f(mu: float) -> float:
        return float(np.sum(w / (lam + mu) ** 2)) - 1.0

    lo, hi = 0.0, math.sqrt(float(np.sum(w)))  # f(hi) <= sum w / hi^2 - 1 = 0
    # safeguarded Newton on 1/sqrt(f+1) - 1 (nearly linear in mu, Moré-Sorensen style)
    mu = 0.5 * (lo + hi)
    for _ in range(100):
        r = lam + mu
        F = float(np.sum(w / r**2))
        dF = -2.0 * float(np.sum(w / r**3))
        if F > 1.0:
            lo = mu
        else:
            hi = mu
        g = 1.0 - 1.0 / math.sqrt(F)
        dg = 0.5 * dF / F**1.5
        step = g / dg if dg != 0.0 else 0.0
        new = mu - step
        if not (lo < new < hi):
            new = 0.5 * (lo + hi)
        if abs(new - mu) <= 4e-16 * max(1.0, abs(mu)) or hi - lo <= 4e-16 * max(1.0, hi):
            mu = new
            break
        mu = new
    zx = lam * z / (lam + mu)
    # land exactly on the boundary (removes the last rounding of mu)
    nrm = math.sqrt(float(np.sum(zx * zx / lam)))
    if nrm > 1.0:
        zx = zx / nrm
    return c + U @ zx, mu


def project_onto_ellipsoid(
    point: ArrayLike, ellipsoid: Ellipsoid | tuple[ArrayLike, ArrayLike]
) -> FloatArray:
    r"""Euclidean projection of ``point`` onto ``E(c, S) = {x : (x-c)^T S^{-1} (x-c) <= 1}``.

    Solves ``min ||x - p||^2`` s.t. ``x in E(c, S)`` exactly. If ``p`` is outside, with
    ``S = U diag(s) U^T`` and ``z = U^T (p - c)`` the KKT conditions give
    ``x = c + U diag(s_i / (s_i + mu)) z`` where ``mu > 0`` is the unique root of the secular
    equation

    .. math:: \sum_i \frac{s_i z_i^2}{(s_i + \mu)^2} = 1,

    found by safeguarded Newton iterations on ``1 - f(mu)^{-1/2}`` inside the bracket
    ``(0, (sum_i s_i z_i^2)^{1/2}]`` to machine precision.

    Parameters
    ----------
    point : array_like (m,)
    ellipsoid : robmpc.Ellipsoid or (center, shape)

    Returns
    -------
    ndarray (m,)
    """
    if isinstance(ellipsoid, tuple):
        c = as_vector("ellipsoid center", ellipsoid[0])
        S = as_matrix("ellipsoid shape", ellipsoid[1], (c.shape[0], c.shape[0]))
    else:
        c, S = _check_ellipsoid(ellipsoid)
    p = as_vector("point", point, c.shape[0])
    return _project_arrays(p, c, S)[0]


@runtime_checkable
class PointEstimator(Protocol):
    """Protocol of the point estimators used for the cost: ``.theta`` and ``update(G, y)``."""

    @property
    def theta(self) -> FloatArray:
        """Current point estimate."""
        ...

    def update(self, G: ArrayLike, y: ArrayLike) -> FloatArray:
        """Process ``y = G theta + w`` and return the new estimate."""
        ...


SetProvider = Union["Ellipsoid", Callable[[], "Ellipsoid"], object, None]


class ProjectedLMS:
    r"""Least-mean-squares point estimate projected onto the current parameter set.

    .. math::
        \tilde\theta = \hat\theta_k + \mu\, G_k^T (y_k - G_k\hat\theta_k),\qquad
        \hat\theta_{k+1} = \mathrm{Proj}_{\Theta_k}(\tilde\theta)

    (Lorenzen, Cannon & Allgöwer 2019; Köhler et al. 2019; docs/theory.md §5.1). The projection
    is the exact Euclidean projection onto an ellipsoid (:func:`project_onto_ellipsoid`). The
    usual step-size condition ``0 < mu < 2 / sup ||G||_2^2`` (normalized LMS; docs/theory.md
    §5.1 gives it as we recall it, not from the paper); with ``normalized=True`` the step is
    ``mu / (eps + ||G||_F^2)``.

    Parameters
    ----------
    theta0 : array_like (m,)
        Initial estimate.
    gain : float
        Step size ``mu > 0``.
    set_provider : Ellipsoid, callable, estimator or None
        The set to project onto: an Ellipsoid; a zero-argument callable returning one; any
        object with a ``.set`` attribute (e.g. :class:`~robmpc.SetMembershipEstimator`); or
        None (no projection).
    normalized : bool
        Use the normalized step ``mu / (eps + ||G||_F^2)``.
    eps : float
        Regularization of the normalized step.
    """

    def __init__(
        self,
        theta0: ArrayLike,
        gain: float,
        set_provider: SetProvider = None,
        *,
        normalized: bool = False,
        eps: float = 1e-9,
    ) -> None:
        self._theta = as_vector("theta0", theta0)
        try:
            mu = float(gain)
        except (TypeError, ValueError) as exc:
            raise EstimationError(f"gain must be a positive number, got {gain!r}") from exc
        if not (math.isfinite(mu) and mu > 0.0):
            raise EstimationError(f"gain must be positive and finite, got {mu!r}")
        self._mu = mu
        self._provider = set_provider
        self._normalized = bool(normalized)
        self._eps = float(eps)
        self._history: list[FloatArray] = [self._theta.copy()]

    @property
    def theta(self) -> FloatArray:
        """Current point estimate (m,)."""
        return self._theta.copy()

    @property
    def history(self) -> FloatArray:
        """Estimates after each step, shape (steps + 1, m)."""
        return np.array(self._history)

    def _current_set(self) -> object | None:
        p = self._provider
        if p is None:
            return None
        if hasattr(p, "center") and hasattr(p, "shape"):
            return p
        if hasattr(p, "set"):
            return p.set
        if callable(p):
            return p()
        raise EstimationError(
            "set_provider must be an Ellipsoid, a callable returning one, an "
            "object with .set, or None"
        )

    def update(self, G: ArrayLike, y: ArrayLike) -> FloatArray:
        """LMS step with regressor ``G`` ((m,) or (n, m)) and measurement ``y``; returns theta."""
        m = self._theta.shape[0]
        Ga = np.asarray(G, dtype=float)
        Phi = as_vector("G", G, m).reshape(1, m) if Ga.ndim <= 1 else as_matrix("G", G, (None, m))
        yv = as_vector("y", y, Phi.shape[0], allow_scalar=Phi.shape[0] == 1)
        mu = self._mu
        if self._normalized:
            mu = mu / (self._eps + float(np.sum(Phi * Phi)))
        t = self._theta + mu * (Phi.T @ (yv - Phi @ self._theta))
        E = self._current_set()
        if E is not None:
            c, S = _check_ellipsoid(E, "set_provider")
            t = _project_arrays(t, c, S)[0]
        self._theta = t
        self._history.append(t.copy())
        return t.copy()
