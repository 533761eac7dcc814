"""Optimal bounding ellipsoid (OBE) updates for models linear in the parameters.

The measurement model is ``y = G(x, u) theta + w`` with ``theta`` in R^m constant and ``w``
bounded. A box bound ``|w_i| <= gamma_i`` turns each output into a *strip*
``S = {theta : |y - phi^T theta| <= gamma}``; an ellipsoidal bound ``w in E(0, R)`` gives an
ellipsoid in parameter space. The functions here compute one outer-bounding ellipsoid of the
intersection of the current set with that information (docs/theory.md §3.2 and §3.4) and the
exact ellipsoid-in-ellipsoid containment test used for nesting (docs/theory.md §4.3).

Ellipsoids are ``robmpc.Ellipsoid(center, shape)``, i.e. ``{theta : (theta - c)^T shape^{-1}
(theta - c) <= 1}``. docs/theory.md writes the set as ``(theta - theta_hat)^T P^{-1} (theta -
theta_hat) <= sigma^2``; the input ellipsoid is read with ``sigma^2 = 1, P = shape`` and the
result has ``shape = sigma2_plus * P_plus``.

References
----------
E. Fogel and Y. F. Huang, "On the value of information in system identification - bounded
noise case", Automatica 18(2):229-238, 1982 (the OBE family; cited as in Jaulin & Walter 1993).
The closed-form coefficients of the minimum-volume weight, the trace criterion, the
ellipsoidal-noise fusion and the exact containment test are derived in docs/theory.md §3.2-3.4
and §4.3 (not taken from the papers), and checked numerically in this package's tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import DimensionError, EstimationError, OptionError
from robmpc.sets.ellipsoid import Ellipsoid

__all__ = [
    "OBEResult",
    "min_volume_weight",
    "obe_fusion_update",
    "obe_strip_update",
    "obe_update",
    "strip_update_nested",
]

FloatArray = NDArray[np.float64]
Criterion = Literal["volume", "trace"]

#: Relative eigenvalue floor of docs/theory.md §3.4 (numerical hygiene): eig(P) >= FLOOR * tr(P).
EIG_FLOOR = 1e-12
#: Absolute eigenvalue floor: robmpc.Ellipsoid rejects shapes whose smallest eigenvalue is below
#: 1e-12 * max(1, max|shape|) (robmpc._validation.check_pd), so shrinking sets are kept
#: representable by enlarging them to at least this (semi-axes >= ~1.4e-6). Use ``scale`` so
#: that the parameters are O(1) and this floor is negligible.
ABS_FLOOR = 2e-12


@dataclass(frozen=True)
class OBEResult:
    """Outcome of one OBE update.

    Attributes
    ----------
    ellipsoid : robmpc.Ellipsoid
        The raw updated set (before any nesting rule). Equal to the input set when
        ``updated`` is False.
    q : float
        The weight of the strip (``q >= 0``; docs/theory.md §3.2) or ``lambda`` in [0, 1) for the
        ellipsoidal fusion (docs/theory.md §3.4b). ``nan`` when the update is the exact interval
        intersection of the scalar case ``m = 1``.
    updated : bool
        Whether the set changed (False when the criterion does not improve, e.g.
        ``alpha_3 >= 0`` for the minimum-volume weight, or when the data are inconsistent).
    consistent : bool
        False when the data contradict the bounds: the strip does not meet the ellipsoid,
        the fused ``k <= 0``, or the intersection is empty.
    sigma2 : float
        ``sigma^2`` of the new set in the form of docs/theory.md §3.2, with the input read as
        ``sigma^2 = 1``.
    P : ndarray (m, m)
        ``P`` of the new set in the form of docs/theory.md §3.2 (``shape = sigma2 * P``).
    """

    ellipsoid: Ellipsoid
    q: float
    updated: bool
    consistent: bool
    sigma2: float
    P: FloatArray


def _check_criterion(criterion: str) -> None:
    if criterion not in ("volume", "trace"):
        raise OptionError(f"criterion must be 'volume' or 'trace', got {criterion!r}")


def _check_gamma(gamma: float, name: str = "gamma") -> float:
    try:
        g = float(gamma)
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"{name} must be a positive number, got {gamma!r}") from exc
    if not (math.isfinite(g) and g > 0.0):
        raise EstimationError(f"{name} (the noise bound) must be positive and finite, got {g!r}")
    return g


def _scalar_gamma(gamma: ArrayLike) -> float:
    g = np.asarray(gamma, dtype=float)
    if g.size != 1:
        raise DimensionError(f"gamma must be a scalar for one strip, got shape {g.shape}")
    return float(g.reshape(-1)[0])


def _check_ellipsoid(ellipsoid: object, name: str = "ellipsoid") -> tuple[FloatArray, FloatArray]:
    center = getattr(ellipsoid, "center", None)
    shape = getattr(ellipsoid, "shape", None)
    try:
        if center is None or shape is None or callable(center) or callable(shape):
            raise TypeError
        c: FloatArray = np.asarray(center, dtype=np.float64).reshape(-1).copy()
        S: FloatArray = np.asarray(shape, dtype=np.float64)
        if S.shape != (c.shape[0], c.shape[0]):
            raise TypeError
    except (TypeError, ValueError) as exc:
        raise EstimationError(
            f"{name} must be a robmpc.Ellipsoid (with .center and .shape), "
            f"got {type(ellipsoid).__name__}"
        ) from exc
    return c, 0.5 * (S + S.T)


def _scale_vector(scale: ArrayLike | None, m: int) -> FloatArray | None:
    if scale is None:
        return None
    s = as_vector("scale", scale, m, allow_scalar=True)
    if np.any(s <= 0.0):
        raise EstimationError(f"scale must be positive (nominal parameter magnitudes), got {s}")
    return s


def floor_shape(S: FloatArray, floor: float = EIG_FLOOR) -> FloatArray:
    """Symmetrize ``S`` and raise its eigenvalues to at least ``floor * tr(S)``.

    Also to at least ``ABS_FLOOR * max(1, max|S|)`` so that ``robmpc.Ellipsoid`` accepts the
    shape (``floor <= 0`` disables both). Raising eigenvalues only enlarges the ellipsoid, so
    an outer bound stays an outer bound.
    """
    return _floor_shape(S, floor)[0]


def _floor_shape(S: FloatArray, floor: float = EIG_FLOOR) -> tuple[FloatArray, bool]:
    S = 0.5 * (S + S.T)
    if floor <= 0.0:
        return S, False
    tr = float(np.trace(S))
    lam, U = np.linalg.eigh(S)
    lo = max(floor * tr, ABS_FLOOR * max(1.0, float(np.max(np.abs(S)))))
    if lam[0] >= lo:
        return S, False
    lam = np.maximum(lam, lo)
    S = (U * lam) @ U.T
    return 0.5 * (S + S.T), True


# ---------------------------------------------------------------------------------------------
# strip update (docs/theory.md §3.2)
# ---------------------------------------------------------------------------------------------


def min_volume_weight(m: int, G: float, delta: float, gamma: float) -> float:
    r"""Closed-form minimum-volume weight ``q*`` of the Fogel-Huang update (docs/theory.md §3.2).

    ``q*`` minimizes ``det(sigma2_plus(q) P_plus(q)) = sigma2_plus^m det(P) / (1 + q G)`` over
    ``q >= 0`` (with ``sigma^2 = 1``). It is the positive root of
    ``alpha_1 q^2 + alpha_2 q + alpha_3 = 0`` with

    .. math::
        \alpha_1 = (m-1)\gamma^2 G^2,\quad
        \alpha_2 = G[(2m-1)\gamma^2 + \delta^2 - G],\quad
        \alpha_3 = m(\gamma^2 - \delta^2) - G,

    and ``q* = 0`` (no update) unless ``alpha_3 < 0``.

    Parameters
    ----------
    m : int
        Number of parameters (``m >= 2``; ``m = 1`` is an interval, see ``obe_strip_update``).
    G : float
        ``phi^T P phi``.
    delta : float
        Innovation ``y - phi^T theta_hat``.
    gamma : float
        Noise bound of the strip.
    """
    a3 = m * (gamma * gamma - delta * delta) - G
    if not a3 < 0.0 or G <= 0.0:
        return 0.0
    a1 = (m - 1) * gamma * gamma * G * G
    a2 = G * ((2 * m - 1) * gamma * gamma + delta * delta - G)
    if a1 <= 0.0:  # m == 1 (linear equation); kept for completeness
        return -a3 / a2 if a2 > 0.0 else 0.0
    disc = a2 * a2 - 4.0 * a1 * a3
    root = math.sqrt(disc)
    # numerically stable form of (-a2 + sqrt(disc)) / (2 a1)
    if a2 <= 0.0:
        return (-a2 + root) / (2.0 * a1)
    return (2.0 * -a3) / (a2 + root)


def _trace_weight(trP: float, a: float, G: float, delta: float, gamma: float) -> float:
    """Minimize ``sigma2_plus(q) * tr P_plus(q)`` over ``q > 0`` by bounded Brent on log q."""
    g2 = gamma * gamma
    d2 = delta * delta

    def f(t: float) -> float:
        q = math.exp(t)
        s = 1.0 + q * G
        return (1.0 + q * g2 - q * d2 / s) * (trP - q * a / s)

    lo = math.log(1e-10 / G)
    hi = math.log(1e10 / G)
    res = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
    t = float(res.x)
    if f(t) < trP * (1.0 - 1e-12):
        return math.exp(t)
    return 0.0


def _strip_core(
    c: FloatArray,
    S: FloatArray,
    phi: FloatArray,
    y: float,
    gamma: float,
    criterion: str,
) -> tuple[FloatArray, FloatArray, float, bool, bool, float, FloatArray]:
    """Strip update on arrays: returns (c+, S+, q, updated, consistent, sigma2, P+)."""
    m = c.shape[0]
    Pphi = S @ phi
    G = float(phi @ Pphi)
    delta = float(y - phi @ c)
    sqG = math.sqrt(max(G, 0.0))
    # the strip misses the ellipsoid: min over E of |y - phi^T theta| = |delta| - sqrt(G)
    if abs(delta) - sqG > gamma * (1.0 + 1e-12) + 1e-15:
        return c, S, 0.0, False, False, 1.0, S
    if m == 1:
        return _interval_core(c, S, float(phi[0]), float(y), gamma)
    if criterion == "volume":
        q = min_volume_weight(m, G, delta, gamma)
    else:
        q = _trace_weight(float(np.trace(S)), float(Pphi @ Pphi), G, delta, gamma) if G > 0 else 0.0
    if q <= 0.0:
        return c, S, 0.0, False, True, 1.0, S
    s = 1.0 + q * G
    sigma2 = 1.0 + q * gamma * gamma - q * delta * delta / s
    if not sigma2 > 0.0:  # strip tangent to the ellipsoid (numerically): degenerate set
        return c, S, q, False, False, 1.0, S
    P = S - (q / s) * np.outer(Pphi, Pphi)
    P = 0.5 * (P + P.T)
    c_new = c + (q * delta / s) * Pphi
    return c_new, sigma2 * P, q, True, True, sigma2, P


def _interval_core(
    c: FloatArray, S: FloatArray, phi: float, y: float, gamma: float
) -> tuple[FloatArray, FloatArray, float, bool, bool, float, FloatArray]:
    """Exact interval intersection for m = 1."""
    r = math.sqrt(float(S[0, 0]))
    lo, hi = float(c[0]) - r, float(c[0]) + r
    if phi == 0.0:
        return c, S, 0.0, False, abs(y) <= gamma, 1.0, S
    a, b = sorted(((y - gamma) / phi, (y + gamma) / phi))
    nlo, nhi = max(lo, a), min(hi, b)
    if nlo > nhi:  # empty, unless only by rounding (touching intervals)
        if nlo - nhi > 1e-12 * max(1.0, abs(lo), abs(hi), abs(a), abs(b)):
            return c, S, 0.0, False, False, 1.0, S
        nlo = nhi = 0.5 * (nlo + nhi)
    if nlo <= lo and nhi >= hi:
        return c, S, 0.0, False, True, 1.0, S
    half = 0.5 * (nhi - nlo)
    shape = np.array([[half * half]])
    # keep a positive width (touching intervals): floor at the eigenvalue floor
    shape[0, 0] = max(shape[0, 0], EIG_FLOOR * float(S[0, 0]), ABS_FLOOR)
    return np.array([0.5 * (nlo + nhi)]), shape, math.nan, True, True, 1.0, shape


def _as_phi(phi: ArrayLike, m: int, name: str = "phi") -> FloatArray:
    return as_vector(name, phi, m)


def obe_strip_update(
    ellipsoid: Ellipsoid,
    phi: ArrayLike,
    y: float,
    gamma: float,
    criterion: Criterion = "volume",
    *,
    scale: ArrayLike | None = None,
    floor: float = EIG_FLOOR,
) -> OBEResult:
    r"""Optimal bounding ellipsoid of ``E_k`` intersected with one strip (Fogel-Huang form).

    With the current set ``E_k = {theta : (theta - theta_hat)^T P^{-1} (theta - theta_hat)
    <= sigma^2}`` (here ``sigma^2 = 1``, ``P = ellipsoid.shape``) and the strip
    ``S = {theta : |y - phi^T theta| <= gamma}``, every weight ``q >= 0`` gives an outer bound
    ``E_{k+1}(q) ⊇ E_k ∩ S`` (docs/theory.md §3.2, derived there):

    .. math::
        G = \phi^T P \phi,\quad \delta = y - \phi^T\hat\theta,\quad
        P^+ = P - \frac{q P\phi\phi^T P}{1 + qG},\quad
        \hat\theta^+ = \hat\theta + \frac{q P \phi\,\delta}{1 + qG},\quad
        \sigma^{2+} = \sigma^2 + q\gamma^2 - \frac{q\delta^2}{1 + qG}.

    ``criterion="volume"`` takes the closed-form minimum-volume ``q*``
    (:func:`min_volume_weight`); ``criterion="trace"`` minimizes ``sigma2_plus tr P_plus`` by a
    bounded 1-D search on ``log q``. For ``m = 1`` the exact interval intersection is returned.

    Parameters
    ----------
    ellipsoid : robmpc.Ellipsoid
        Current set ``E_k`` (dimension m).
    phi : array_like (m,)
        Regressor row.
    y : float
        Measurement.
    gamma : float
        Noise bound, ``|y - phi^T theta| <= gamma``; must be positive.
    criterion : {"volume", "trace"}
        Choice of the weight.
    scale : array_like (m,) or float, optional
        Nominal parameter magnitudes: the update is carried out in normalized parameters
        ``theta_i / scale_i`` (docs/theory.md §3.4 hygiene) and mapped back. The minimum-volume
        update is invariant to this scaling (``G`` and ``delta`` are); the trace criterion and the
        eigenvalue floor are not.
    floor : float
        Relative eigenvalue floor ``eig >= floor * tr`` applied to the normalized shape
        (0 disables it).

    Returns
    -------
    OBEResult
        The raw updated ellipsoid (no nesting rule), ``q`` and the flags. When the strip does
        not meet the ellipsoid, ``consistent`` is False and the set is returned unchanged.
    """
    _check_criterion(criterion)
    c, S = _check_ellipsoid(ellipsoid)
    m = c.shape[0]
    p = _as_phi(phi, m)
    yy = float(as_vector("y", y, 1, allow_scalar=True)[0])
    g = _check_gamma(gamma)
    s = _scale_vector(scale, m)
    if s is not None:
        c, S, p = c / s, S / np.outer(s, s), p * s
    cn, Sn, q, updated, consistent, sigma2, P = _strip_core(c, S, p, yy, g, criterion)
    if updated:
        Sn = floor_shape(Sn, floor)
    if s is not None:
        cn, Sn = cn * s, Sn * np.outer(s, s)
        P = P * np.outer(s, s)
    E = Ellipsoid(cn, Sn) if updated else ellipsoid
    return OBEResult(E, q, updated, consistent, sigma2, P)


def obe_update(
    ellipsoid: Ellipsoid,
    phi: ArrayLike,
    y: float | ArrayLike,
    gamma: float | ArrayLike,
    criterion: Criterion = "volume",
    *,
    scale: ArrayLike | None = None,
) -> Ellipsoid:
    """Raw OBE update of ``ellipsoid`` with one strip or several strips in sequence.

    ``phi`` of shape (m,) with scalar ``y`` and ``gamma`` is one strip
    (:func:`obe_strip_update`); ``phi`` of shape (n, m) with ``y`` (n,) and ``gamma`` scalar
    or (n,) is box noise, processed one strip after another (docs/theory.md §3.4a: each step is
    a valid outer bound, so the result is too, in any order). Inconsistent strips are skipped; use
    :func:`obe_strip_update` or :class:`robmpc.SetMembershipEstimator` to see the flags.

    Returns
    -------
    robmpc.Ellipsoid
        The updated set, before any nesting rule.
    """
    _check_criterion(criterion)
    c, _ = _check_ellipsoid(ellipsoid)
    m = c.shape[0]
    arr = np.asarray(phi, dtype=float)
    if arr.ndim <= 1:
        if np.size(y) != 1:
            raise DimensionError(
                f"y must be a scalar when phi is a vector (one strip), got shape {np.shape(y)}"
            )
        yy = float(np.asarray(y, dtype=float).reshape(-1)[0])
        return obe_strip_update(
            ellipsoid,
            phi,
            yy,
            _scalar_gamma(gamma),
            criterion,
            scale=scale,
        ).ellipsoid
    Phi = as_matrix("phi", phi, (None, m))
    n = Phi.shape[0]
    yv = as_vector("y", y, n, allow_scalar=True)
    gv = as_vector("gamma", gamma, n, allow_scalar=True)
    E = ellipsoid
    for i in range(n):
        E = obe_strip_update(
            E, Phi[i], float(yv[i]), float(gv[i]), criterion, scale=scale
        ).ellipsoid
    return E


# ---------------------------------------------------------------------------------------------
# ellipsoidal noise fusion (docs/theory.md §3.4b)
# ---------------------------------------------------------------------------------------------


def _fusion_eval(
    lam: float, Pinv: FloatArray, H: FloatArray, h: FloatArray, d2: float
) -> tuple[float, FloatArray, FloatArray]:
    """k(lambda), the centre offset e* and M(lambda) for deviations e = theta - theta_hat.

    With ``H = Phi^T R^{-1} Phi``, ``h = Phi^T R^{-1} delta`` and ``d2 = delta^T R^{-1} delta``:
    ``M = (1-lam) P^{-1} + lam H``, ``e* = lam M^{-1} h``, ``k = 1 - lam d2 + lam h^T e*``
    (``= 1 - min_e [(1-lam) e^T P^{-1} e + lam (delta - Phi e)^T R^{-1} (delta - Phi e)]``).
    """
    M = (1.0 - lam) * Pinv + lam * H
    e: FloatArray = np.asarray(lam * np.linalg.solve(M, h), dtype=np.float64)
    k = 1.0 - lam * d2 + lam * float(h @ e)
    return k, e, M


def obe_fusion_update(
    ellipsoid: Ellipsoid,
    Phi: ArrayLike,
    y: ArrayLike,
    noise_shape: ArrayLike,
    criterion: Criterion = "volume",
    *,
    scale: ArrayLike | None = None,
    floor: float = EIG_FLOOR,
) -> OBEResult:
    r"""Outer ellipsoid of ``E_k`` intersected with ``{theta : y - Phi theta in E(0, R)}``.

    For ``lambda in [0, 1)`` (docs/theory.md §3.4b),

    .. math::
        M = (1-\lambda) P^{-1} + \lambda \Phi^T R^{-1} \Phi,\quad
        \hat\theta^+ = M^{-1}[(1-\lambda)P^{-1}\hat\theta + \lambda\Phi^T R^{-1} y],

    ``k = 1 - (1-lambda) theta_hat^T P^{-1} theta_hat - lambda y^T R^{-1} y + theta_hat_plus^T M
    theta_hat_plus`` and ``E^+ = E(theta_hat_plus, k M^{-1})`` contains the intersection
    (computed here in deviations from ``theta_hat`` for accuracy). ``lambda`` minimizes
    ``log det(k M^{-1})`` (``"volume"``) or ``tr(k M^{-1})`` (``"trace"``) by a bounded 1-D
    search; the update is kept only if it improves on ``lambda = 0`` (the current set).

    Consistency: ``k(lambda)`` is convex in ``lambda`` and, by Lagrangian duality for two
    ellipsoids, the intersection is empty exactly when ``min_lambda k(lambda) < 0``. That
    minimum is computed (bounded search) and reported as ``consistent``.

    Parameters
    ----------
    ellipsoid : robmpc.Ellipsoid
        Current set (dimension m).
    Phi : array_like (n, m)
        Regressor matrix.
    y : array_like (n,)
        Measurement.
    noise_shape : array_like (n, n)
        Shape ``R`` (symmetric positive definite) of the noise ellipsoid ``w^T R^{-1} w <= 1``.
    criterion, scale, floor
        As in :func:`obe_strip_update`.

    Returns
    -------
    OBEResult
        ``q`` holds ``lambda``; ``sigma2`` holds ``k`` and ``P`` holds ``M^{-1}``.
    """
    _check_criterion(criterion)
    c, S = _check_ellipsoid(ellipsoid)
    m = c.shape[0]
    A = as_matrix("Phi", Phi, (None, m))
    n = A.shape[0]
    yv = as_vector("y", y, n, allow_scalar=n == 1)
    R = _check_noise_shape(noise_shape, n)
    s = _scale_vector(scale, m)
    if s is not None:
        c, S, A = c / s, S / np.outer(s, s), A * s
    cn, Sn, lam, updated, consistent, k, Minv = _fusion_core(c, S, A, yv, R, criterion, floor=floor)
    if s is not None:
        cn, Sn, Minv = cn * s, Sn * np.outer(s, s), Minv * np.outer(s, s)
    E = Ellipsoid(cn, Sn) if updated else ellipsoid
    return OBEResult(E, lam, updated, consistent, k, Minv)


def _check_noise_shape(noise_shape: ArrayLike, n: int, name: str = "noise_shape") -> FloatArray:
    R = as_matrix(name, noise_shape, (n, n))
    R = 0.5 * (R + R.T)
    lam = np.linalg.eigvalsh(R)
    if lam[0] <= 1e-14 * max(1.0, float(lam[-1])):
        raise EstimationError(
            f"{name} must be symmetric positive definite (smallest eigenvalue {lam[0]:.3g})"
        )
    return R


def _fusion_core(
    c: FloatArray,
    S: FloatArray,
    A: FloatArray,
    y: FloatArray,
    R: FloatArray,
    criterion: str,
    floor: float = 0.0,
) -> tuple[FloatArray, FloatArray, float, bool, bool, float, FloatArray]:
    """Fusion update on arrays: returns (c+, S+, lambda, updated, consistent, k, M^{-1})."""
    m_dim = c.shape[0]
    Pinv = np.linalg.inv(S)
    Pinv = 0.5 * (Pinv + Pinv.T)
    Rinv_A = np.linalg.solve(R, A)
    delta = y - A @ c
    Rinv_d = np.linalg.solve(R, delta)
    H = A.T @ Rinv_A
    H = 0.5 * (H + H.T)
    h = A.T @ Rinv_d
    d2 = float(delta @ Rinv_d)
    top = 1.0 - 1e-9

    def kval(lam: float) -> float:
        try:
            return _fusion_eval(lam, Pinv, H, h, d2)[0]
        except np.linalg.LinAlgError:
            return math.inf

    # consistency: min over lambda of the convex function k
    kres = minimize_scalar(kval, bounds=(0.0, top), method="bounded", options={"xatol": 1e-12})
    kmin = min(float(kres.fun), kval(top))
    if kmin <= 0.0:
        return c, S, 0.0, False, False, 1.0, S

    def crit(lam: float) -> float:
        try:
            k, _, M = _fusion_eval(lam, Pinv, H, h, d2)
        except np.linalg.LinAlgError:
            return math.inf
        if not k > 0.0:
            return math.inf
        if criterion == "volume":
            sign, logdet = np.linalg.slogdet(M)
            return math.inf if sign <= 0 else m_dim * math.log(k) - float(logdet)
        try:
            return k * float(np.trace(np.linalg.inv(M)))
        except np.linalg.LinAlgError:
            return math.inf

    def candidate(lam: float) -> tuple[FloatArray, FloatArray, float, FloatArray]:
        k, e, M = _fusion_eval(lam, Pinv, H, h, d2)
        Minv = np.linalg.inv(M)
        Minv = 0.5 * (Minv + Minv.T)
        Sn = _floor_shape(k * Minv, floor)[0] if floor > 0.0 else k * Minv
        return c + e, Sn, k, Minv

    f0 = crit(0.0)
    res = minimize_scalar(crit, bounds=(0.0, top), method="bounded", options={"xatol": 1e-10})
    lam = float(res.x)

    def improves(val: float) -> bool:
        return math.isfinite(val) and val < f0 - 1e-12 * max(1.0, abs(f0))

    if not improves(float(res.fun)):
        return c, S, 0.0, False, True, 1.0, S
    cn, Sn, k, Minv = candidate(lam)
    return cn, Sn, lam, True, True, k, Minv


# ---------------------------------------------------------------------------------------------
# exact containment (docs/theory.md §4.3)
# ---------------------------------------------------------------------------------------------


def _contains(
    outer: tuple[FloatArray, FloatArray], inner: tuple[FloatArray, FloatArray], tol: float = 1e-9
) -> bool:
    """Exact ``inner ⊆ outer`` on (center, shape) pairs via robmpc.Ellipsoid.contains_ellipsoid."""
    return bool(Ellipsoid(*outer).contains_ellipsoid(Ellipsoid(*inner), tol=tol))


def strip_update_nested(
    G: float, q: float, delta: float, sigma2: float, m: int, tol: float = 1e-9
) -> bool:
    r"""Exact containment ``E_{k+1}(q) ⊆ E_k`` for a strip update, in closed form (derived here).

    In coordinates where ``E_k`` is the unit ball, ``E_{k+1}`` has centre ``beta u`` with
    ``beta = q delta sqrt(G)/(1+qG)`` along the unit vector ``u = P^{1/2}phi/sqrt(G)``, squared
    semi-axis ``a = sigma2/(1+qG)`` along ``u`` and ``s = sigma2`` across it. On its boundary
    ``||z||^2 = beta^2 + s + 2 beta sqrt(a) c + (a - s) c^2`` with ``c = cos t in [-1, 1]``,
    a concave quadratic in ``c`` (``a <= s``), maximized in closed form.

    Consequence (derived here): when the maximizer is interior (``|delta| < sqrt(G)``
    roughly, i.e. a strip boundary crosses ``E_k``) the maximum simplifies to exactly
    ``1 + q gamma^2 > 1``, so **no** ``q > 0`` gives a nested update. The points of ``∂E_k`` on
    the strip boundary lie on ``∂E_{k+1}(q)`` for every ``q`` and the two boundaries cross
    there. Nesting therefore has to come from a reset rule (keep the running OBE set and hand
    it to the controller only once it fits inside the current set), as in
    :class:`~robmpc.SetMembershipEstimator`.
    """
    sq = 1.0 + q * G
    beta = abs(q * delta * math.sqrt(max(G, 0.0)) / sq)
    a = sigma2 / sq
    ra = math.sqrt(a)
    if m == 1:
        return (beta + ra) ** 2 <= 1.0 + tol
    s = sigma2
    gap = s - a
    cstar = 1.0 if gap <= beta * ra else beta * ra / gap
    val = beta * beta + s + 2.0 * beta * ra * cstar - gap * cstar * cstar
    return val <= 1.0 + tol
