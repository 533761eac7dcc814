"""Recursive least squares with a computable parameter-error radius and nested resets.

Discrete-time counterpart (docs/theory.md §4.4,; identity checked numerically) of the
continuous-time set-based estimator of Adetola & Guay as described in Guay, Adetola &
DeHaan, *Robust and Adaptive Model Predictive Control of Nonlinear Systems* (IET, 2015),
with the nested reset rule of its Algorithm 7.2.1 as docs/theory.md §4.3 reads it (the rule is
elementary geometry; that the book implements it this way is our reading, not checked against
the book).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import DimensionError, EstimationError
from robmpc.sets.ellipsoid import Ellipsoid

__all__ = ["RLSPointEstimator", "RLSRadiusEstimator", "RLSUpdate"]

FloatArray = NDArray[np.float64]


def _check_sigma(Sigma0: ArrayLike, m: int, name: str = "Sigma0") -> FloatArray:
    S = np.asarray(Sigma0, dtype=float)
    if S.ndim == 0:
        S = float(S) * np.eye(m)
    S = as_matrix(name, S, (m, m))
    if not np.allclose(S, S.T, atol=1e-10 * max(1.0, float(np.max(np.abs(S))))):
        raise EstimationError(f"{name} must be symmetric")
    S = 0.5 * (S + S.T)
    lam = np.linalg.eigvalsh(S)
    if lam[0] <= 1e-14 * max(1.0, float(lam[-1])):
        raise EstimationError(
            f"{name} must be positive definite (smallest eigenvalue {lam[0]:.3g})"
        )
    return S


def _regressor(G: ArrayLike, y: ArrayLike, m: int) -> tuple[FloatArray, FloatArray]:
    Ga = np.asarray(G, dtype=float)
    g = as_vector("g", G, m).reshape(1, m) if Ga.ndim <= 1 else as_matrix("g", G, (None, m))
    yv = as_vector("y", y, g.shape[0], allow_scalar=g.shape[0] == 1)
    return g, yv


@dataclass(frozen=True)
class RLSUpdate:
    """Outcome of :meth:`RLSRadiusEstimator.update`.

    Attributes
    ----------
    error : ndarray (n,)
        Prediction error ``e_k = y_k - g_k theta_hat_k``.
    decrement : float
        ``e_k^T (I + g_k Sigma_k g_k^T)^{-1} e_k`` (the decrease of ``V_z``).
    V_z : float
        Bound ``V_z`` after the step.
    z_theta : float
        Radius ``z_theta`` after the step.
    reset : bool
        Whether the controller's (centre, radius) pair was reset to the new ball.
    consistent : bool
        False when ``V_z`` would become negative beyond rounding, i.e. the data contradict the
        disturbance-free model or the prior radius (``V_z`` is then clipped at 0).
    """

    error: FloatArray
    decrement: float
    V_z: float
    z_theta: float
    reset: bool
    consistent: bool


class RLSRadiusEstimator:
    r"""RLS with the computable radius bound ``z_theta`` and the nested ball reset.

    Model ``y_k = g_k theta + w_k`` with ``g_k`` of shape (n, m) (docs/theory.md §4.4). Updates

    .. math::
        \Sigma_{k+1}^{-1} = \Sigma_k^{-1} + g_k^T g_k,\quad
        \hat\theta_{k+1} = \hat\theta_k + \Sigma_{k+1} g_k^T e_k,\quad
        e_k = y_k - g_k\hat\theta_k,

    and, since without disturbance ``V_k = theta_tilde^T Sigma_k^{-1} theta_tilde`` obeys
    exactly ``V_{k+1} = V_k - e_k^T (I + g_k Sigma_k g_k^T)^{-1} e_k``,

    .. math::
        V_{z,k+1} = V_{z,k} - e_k^T (I + g_k\Sigma_k g_k^T)^{-1} e_k,\quad
        V_{z,0} = \lambda_{\max}(\Sigma_0^{-1}) z_0^2,\quad
        z_{\theta,k} = (V_{z,k} / \lambda_{\min}(\Sigma_k^{-1}))^{1/2},

    so ``theta in B(theta_hat_k, z_theta_k)`` whenever ``||theta - theta0|| <= z0`` and
    ``w = 0``. With disturbances this bound is not valid (docs/theory.md §4.4); use
    :class:`~robmpc.SetMembershipEstimator` for the robust set then.

    Reset (Guay, Adetola & DeHaan 2015, Algorithm 7.2.1, as docs/theory.md §4.3 describes it): the
    controller's pair ``(theta_c, z_c)`` starts at ``(theta0, z0)`` and is replaced by
    ``(theta_hat, z_theta)`` only when ``||theta_hat - theta_c|| + z_theta <= z_c``, i.e. when
    ``B(theta_hat, z_theta) ⊆ B(theta_c, z_c)``. The controller's balls are therefore nested.

    Parameters
    ----------
    theta0 : array_like (m,)
        Initial estimate (centre of the prior ball).
    Sigma0 : array_like (m, m) or float
        Initial gain ``Sigma_0`` (symmetric positive definite; a scalar means ``s I``).
    z0 : float
        Prior radius: ``||theta - theta0|| <= z0``. Must be positive.
    """

    def __init__(self, theta0: ArrayLike, Sigma0: ArrayLike, z0: float) -> None:
        self._theta = as_vector("theta0", theta0)
        m = self._theta.shape[0]
        self._m = m
        self._Sigma = _check_sigma(Sigma0, m)
        try:
            z = float(z0)
        except (TypeError, ValueError) as exc:
            raise EstimationError(f"z0 must be a positive number, got {z0!r}") from exc
        if not (math.isfinite(z) and z > 0.0):
            raise EstimationError(f"z0 (the prior radius) must be positive and finite, got {z!r}")
        lam = np.linalg.eigvalsh(self._Sigma)
        self._Vz0 = float(z * z / lam[0])  # lambda_max(Sigma0^{-1}) z0^2
        self._Vz = self._Vz0
        self._z = self._radius(lam)
        self._center_c = self._theta.copy()
        self._radius_c = z
        self._hist_theta: list[FloatArray] = [self._theta.copy()]
        self._hist_z: list[float] = [self._z]
        self._hist_Vz: list[float] = [self._Vz]
        self._hist_cc: list[FloatArray] = [self._center_c.copy()]
        self._hist_rc: list[float] = [self._radius_c]

    def _radius(self, lam: NDArray[np.floating] | None = None) -> float:
        if lam is None:
            lam = np.linalg.eigvalsh(self._Sigma)
        # lambda_min(Sigma^{-1}) = 1 / lambda_max(Sigma)
        return math.sqrt(max(self._Vz, 0.0) * float(lam[-1]))

    # -- state -------------------------------------------------------------------------------
    @property
    def theta_hat(self) -> FloatArray:
        """Current RLS estimate (m,)."""
        return self._theta.copy()

    @property
    def Sigma(self) -> FloatArray:
        """Current gain ``Sigma_k`` (m, m)."""
        return self._Sigma.copy()

    @property
    def V_z(self) -> float:
        """Computable bound ``V_z >= theta_tilde^T Sigma^{-1} theta_tilde``."""
        return self._Vz

    @property
    def z_theta(self) -> float:
        """Radius with ``||theta - theta_hat|| <= z_theta``."""
        return self._z

    @property
    def center(self) -> FloatArray:
        """Controller's centre ``theta_c`` (after nested resets)."""
        return self._center_c.copy()

    @property
    def radius(self) -> float:
        """Controller's radius ``z_c`` (after nested resets)."""
        return self._radius_c

    @property
    def ball(self) -> Ellipsoid:
        """The controller's ball ``B(theta_c, z_c)`` as a :class:`robmpc.Ellipsoid`.

        The radius is raised to at least ``1.5e-6`` (the smallest ball ``robmpc.Ellipsoid``
        accepts: its shape check has an absolute tolerance of 1e-12); this only enlarges it.
        """
        r = max(self._radius_c, 1.5e-6)
        return Ellipsoid.ball(self._center_c, r)

    @property
    def history(self) -> dict[str, FloatArray]:
        """Arrays over time: ``theta_hat`` (k+1, m), ``z_theta``, ``V_z``, ``center`` (k+1, m),
        ``radius``."""
        return {
            "theta_hat": np.array(self._hist_theta),
            "z_theta": np.array(self._hist_z),
            "V_z": np.array(self._hist_Vz),
            "center": np.array(self._hist_cc),
            "radius": np.array(self._hist_rc),
        }

    # -- update ------------------------------------------------------------------------------
    def update(self, g: ArrayLike, y: ArrayLike) -> RLSUpdate:
        """Process ``y = g theta`` with ``g`` (m,) (one output) or (n, m)."""
        g2, yv = _regressor(g, y, self._m)
        n = g2.shape[0]
        Sig = self._Sigma
        e = yv - g2 @ self._theta
        SgT = Sig @ g2.T
        Mx = np.eye(n) + g2 @ SgT
        Mx = 0.5 * (Mx + Mx.T)
        try:
            L = np.linalg.cholesky(Mx)
        except np.linalg.LinAlgError as exc:  # pragma: no cover - Mx >= I always
            raise EstimationError("g produced a singular innovation covariance") from exc
        u = np.linalg.solve(L, e)
        dec = float(u @ u)
        K = np.linalg.solve(L, SgT.T)  # L^{-1} g Sigma
        Sig_new = Sig - K.T @ K  # Woodbury: (Sigma^{-1} + g^T g)^{-1}
        Sig_new = 0.5 * (Sig_new + Sig_new.T)
        self._theta = self._theta + Sig_new @ (g2.T @ e)
        self._Sigma = Sig_new
        Vz = self._Vz - dec
        consistent = Vz >= -1e-10 * self._Vz0
        self._Vz = max(Vz, 0.0)
        self._z = self._radius()
        reset = False
        if float(np.linalg.norm(self._theta - self._center_c)) + self._z <= self._radius_c:
            self._center_c = self._theta.copy()
            self._radius_c = self._z
            reset = True
        self._hist_theta.append(self._theta.copy())
        self._hist_z.append(self._z)
        self._hist_Vz.append(self._Vz)
        self._hist_cc.append(self._center_c.copy())
        self._hist_rc.append(self._radius_c)
        return RLSUpdate(e, dec, self._Vz, self._z, reset, consistent)


class RLSPointEstimator:
    r"""Plain recursive least squares point estimate (optionally with forgetting).

    ``Sigma_{k+1}^{-1} = f Sigma_k^{-1} + g_k^T g_k``, ``theta_{k+1} = theta_k +
    Sigma_{k+1} g_k^T (y_k - g_k theta_k)`` with forgetting factor ``f in (0, 1]``. Satisfies
    :class:`~robmpc.estimation.projection.PointEstimator`; for the cost only, not for
    robustness.

    Parameters
    ----------
    theta0 : array_like (m,)
    Sigma0 : array_like (m, m) or float
        Symmetric positive definite initial gain.
    forgetting : float
        Forgetting factor in (0, 1].
    """

    def __init__(self, theta0: ArrayLike, Sigma0: ArrayLike, *, forgetting: float = 1.0) -> None:
        self._theta = as_vector("theta0", theta0)
        self._m = self._theta.shape[0]
        self._Sigma = _check_sigma(Sigma0, self._m)
        f = float(forgetting)
        if not 0.0 < f <= 1.0:
            raise EstimationError(f"forgetting must be in (0, 1], got {f}")
        self._f = f

    @property
    def theta(self) -> FloatArray:
        """Current estimate (m,)."""
        return self._theta.copy()

    @property
    def Sigma(self) -> FloatArray:
        """Current gain (m, m)."""
        return self._Sigma.copy()

    def update(self, G: ArrayLike, y: ArrayLike) -> FloatArray:
        """RLS step; returns the new estimate."""
        g2, yv = _regressor(G, y, self._m)
        if g2.shape[0] != yv.shape[0]:  # pragma: no cover - checked in _regressor
            raise DimensionError("g and y disagree")
        Sig = self._Sigma / self._f
        SgT = Sig @ g2.T
        Mx = np.eye(g2.shape[0]) + g2 @ SgT
        K = np.linalg.solve(Mx, SgT.T).T  # Sigma g^T (I + g Sigma g^T)^{-1}
        e = yv - g2 @ self._theta
        self._theta = self._theta + K @ e
        S = Sig - K @ SgT.T
        self._Sigma = 0.5 * (S + S.T)
        return self._theta.copy()
