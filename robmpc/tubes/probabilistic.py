r"""Probabilistic reachable sets (PRS) of a linear error system and chance-constraint margins.

Hewing & Zeilinger, "Stochastic model predictive control for linear systems using
probabilistic reachable sets", IEEE CDC 2018; Hewing, Wabersich & Zeilinger, "Recursively
feasible stochastic model predictive control using indirect feedback", *Automatica*
119:109095, 2020 (docs/theory.md §9).

The error :math:`e = x - z` of the indirect-feedback scheme (:class:`robmpc.StochasticMPC`)
obeys :math:`e_{k+1} = A_K e_k + E w_k`, :math:`e_0 = 0`, with i.i.d. :math:`w_k` of mean 0 and
covariance :math:`\Sigma_w`. Its covariance is

.. math:: \Sigma_{k+1} = A_K \Sigma_k A_K^T + E \Sigma_w E^T, \qquad \Sigma_0 = 0,

nondecreasing in the Loewner order and converging to the solution :math:`\Sigma_\infty` of
the discrete Lyapunov equation. A set :math:`\mathcal R_k` with
:math:`P(e_k \in \mathcal R_k) \ge 1 - p` is a PRS of level :math:`1 - p`. The margin of a
half-space :math:`h^T x \le b` at stage :math:`k` is

.. math:: m_k = \gamma \sqrt{h^T \Sigma_k h},

with the multiplier :math:`\gamma` of :func:`chance_multiplier`:

==============  ====================================  ===================================
distribution    individual (one row, risk ``p``)      joint (all rows, PRS ellipsoid)
==============  ====================================  ===================================
``gaussian``    :math:`\Phi^{-1}(1-p)`                :math:`\sqrt{\chi^2_n{}^{-1}(1-p)}`
``chebyshev``   :math:`\sqrt{(1-p)/p}` (Cantelli)     :math:`\sqrt{n/p}` (Markov)
==============  ====================================  ===================================

The joint column is the support function of the ellipsoidal PRS
:math:`\{e : e^T \Sigma_k^{-1} e \le \gamma^2\}`, so ``h^T z <= b - m_k`` for every row means
``z ⊕ R_k ⊆ X``. The ``chebyshev`` column holds for any distribution with that covariance.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg as sla
from scipy import stats

from robmpc._validation import as_matrix, as_square, check_psd
from robmpc.exceptions import DimensionError, OptionError, ValidationError
from robmpc.sets import Ellipsoid
from robmpc.tubes.base import FloatArray, _check_horizon, _rows

__all__ = [
    "DISTRIBUTIONS",
    "ProbabilisticTube",
    "chance_multiplier",
    "check_risk",
    "error_covariances",
    "probabilistic_reachable_set",
    "prs_margins",
    "stationary_covariance",
]

#: The noise models of :func:`chance_multiplier`.
DISTRIBUTIONS = ("gaussian", "chebyshev")


def check_risk(name: str, risk: Any, m: int | None = None) -> FloatArray:
    """Violation probabilities ``p`` as a float array, each in the open interval (0, 1).

    Parameters
    ----------
    name : str
        Argument name for messages.
    risk : float or array_like
        One ``p`` or one per row.
    m : int, optional
        Number of rows; a scalar is repeated ``m`` times, a vector must have ``m`` entries.

    Returns
    -------
    ndarray
        Shape ``(m,)`` when ``m`` is given, else ``np.atleast_1d(risk)``.

    Raises
    ------
    ValidationError
        A value outside (0, 1), NaN, or not a number.
    DimensionError
        A vector of the wrong length.
    """
    try:
        arr = np.atleast_1d(np.asarray(risk, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ValidationError(
            f"{name} must be a probability in (0, 1) or an array of them, got {risk!r}"
        ) from exc
    if arr.ndim != 1:
        raise DimensionError(f"{name} must be a scalar or a vector, got shape {arr.shape}")
    if not np.all((arr > 0.0) & (arr < 1.0)):
        raise ValidationError(
            f"{name} must lie in the open interval (0, 1) (an allowed violation probability "
            f"p of P(h^T x <= b) >= 1 - p), got {np.array2string(arr, precision=4)}"
        )
    if m is not None:
        if arr.size == 1:
            arr = np.full(m, float(arr[0]))
        elif arr.size != m:
            raise DimensionError(
                f"{name} has {arr.size} entries but the constraint set has {m} rows; pass "
                "one probability or one per row"
            )
    return arr


def _check_distribution(distribution: Any) -> str:
    if distribution not in DISTRIBUTIONS:
        raise OptionError(
            f"distribution must be one of {DISTRIBUTIONS} ('gaussian': Gaussian noise; "
            f"'chebyshev': any noise with the given covariance), got {distribution!r}"
        )
    return str(distribution)


def chance_multiplier(
    risk: Any, distribution: str = "gaussian", *, joint: bool = False, dim: int = 1
) -> FloatArray:
    r"""The factor :math:`\gamma` of the margin :math:`\gamma \sqrt{h^T \Sigma h}`.

    Parameters
    ----------
    risk : float or array_like
        Allowed violation probability ``p`` in (0, 1) (one per row for individual
        constraints; a scalar for ``joint=True``).
    distribution : {"gaussian", "chebyshev"}
        ``"gaussian"``: :math:`e \sim \mathcal N(0, \Sigma)`. ``"chebyshev"``: any
        distribution of mean 0 and covariance :math:`\Sigma`.
    joint : bool
        False: individual half-space constraints :math:`P(h^T e \le m) \ge 1 - p`, by the
        Gaussian quantile :math:`\Phi^{-1}(1-p)` or Cantelli's one-sided inequality
        :math:`P(h^T e \ge t) \le \sigma^2 / (\sigma^2 + t^2)`, which gives
        :math:`\sqrt{(1-p)/p}` (the two-sided Chebyshev bound :math:`1/\sqrt p` is looser and
        not needed for one side). True: the ellipsoidal PRS
        :math:`\{e : e^T \Sigma^{-1} e \le \gamma^2\}` with :math:`P(e \in \mathcal R) \ge
        1 - p`: :math:`\gamma^2 = \chi^2_n{}^{-1}(1-p)` (Gaussian) or :math:`n / p` (Markov's
        inequality on :math:`E[e^T \Sigma^{-1} e] = n`, the multivariate Chebyshev bound).
    dim : int
        Dimension ``n`` of the joint PRS (``nx`` for states, ``nu`` for inputs ``K e``).

    Returns
    -------
    ndarray
        :math:`\gamma`, the shape of ``np.atleast_1d(risk)``. Quantiles from scipy.stats.
    """
    dist = _check_distribution(distribution)
    p = check_risk("risk", risk)
    if joint:
        if p.size != 1:
            raise DimensionError(
                f"a joint chance constraint has one risk, got {p.size}; pass a scalar"
            )
        if isinstance(dim, bool) or not isinstance(dim, int | np.integer) or dim < 1:
            raise ValidationError(f"dim must be an integer >= 1, got {dim!r}")
        c = stats.chi2.ppf(1.0 - p, df=int(dim)) if dist == "gaussian" else int(dim) / p
        return np.asarray(np.sqrt(c), dtype=float)
    if dist == "gaussian":
        return np.asarray(stats.norm.ppf(1.0 - p), dtype=float)
    return np.asarray(np.sqrt((1.0 - p) / p), dtype=float)


def _noise_covariance(noise_covariance: ArrayLike, E: ArrayLike | None, nx: int) -> FloatArray:
    """``E Sigma_w E^T`` checked (``Sigma_w`` symmetric PSD of the size of ``E``'s columns)."""
    if E is None:
        S = check_psd("noise_covariance", as_square("noise_covariance", noise_covariance, nx))
        return S
    Em = as_matrix("E", E, (nx, None))
    S = check_psd("noise_covariance", as_square("noise_covariance", noise_covariance, Em.shape[1]))
    return np.asarray(Em @ S @ Em.T, dtype=float)


def error_covariances(
    A_K: ArrayLike,
    noise_covariance: ArrayLike,
    steps: int,
    *,
    E: ArrayLike | None = None,
    initial: ArrayLike | None = None,
) -> FloatArray:
    r"""Covariances :math:`\Sigma_0..\Sigma_{steps}` of :math:`e^+ = A_K e + E w`.

    :math:`\Sigma_{k+1} = A_K \Sigma_k A_K^T + E \Sigma_w E^T`, :math:`\Sigma_0` = ``initial``
    (default 0: the indirect-feedback error starts at 0).

    Parameters
    ----------
    A_K : (n, n) array_like
    noise_covariance : (nw, nw) array_like
        :math:`\Sigma_w`, symmetric positive semidefinite.
    steps : int
    E : (n, nw) array_like, optional
        Default: the identity.
    initial : (n, n) array_like, optional

    Returns
    -------
    ndarray, shape (steps + 1, n, n)
    """
    AK = as_square("A_K", A_K)
    n = AK.shape[0]
    T = _check_horizon(steps)
    Sw = _noise_covariance(noise_covariance, E, n)
    S0 = (
        np.zeros((n, n))
        if initial is None
        else check_psd("initial", as_square("initial", initial, n))
    )
    out = np.empty((T + 1, n, n))
    out[0] = S0
    for k in range(T):
        S = AK @ out[k] @ AK.T + Sw
        out[k + 1] = 0.5 * (S + S.T)
    return out


def stationary_covariance(
    A_K: ArrayLike, noise_covariance: ArrayLike, *, E: ArrayLike | None = None
) -> FloatArray:
    r""":math:`\Sigma_\infty = A_K \Sigma_\infty A_K^T + E \Sigma_w E^T` (``A_K`` Schur).

    Every :math:`\Sigma_k` of :func:`error_covariances` from :math:`\Sigma_0 = 0` satisfies
    :math:`\Sigma_k \preceq \Sigma_\infty` (:math:`\Sigma_\infty - \Sigma_k =
    A_K^k \Sigma_\infty (A_K^k)^T \succeq 0`).

    Raises
    ------
    ValidationError
        ``A_K`` is not Schur stable (no stationary covariance).
    """
    AK = as_square("A_K", A_K)
    rho = float(np.max(np.abs(np.linalg.eigvals(AK)))) if AK.size else 0.0
    if rho >= 1.0:
        raise ValidationError(
            f"A_K must be Schur stable for a stationary covariance (spectral radius "
            f"{rho:.4g} >= 1); pass a stabilizing K"
        )
    Sw = _noise_covariance(noise_covariance, E, AK.shape[0])
    S = sla.solve_discrete_lyapunov(AK, Sw)
    return np.asarray(0.5 * (S + S.T), dtype=float)


def prs_margins(H: ArrayLike, covariances: ArrayLike, multiplier: ArrayLike) -> FloatArray:
    r"""Margins :math:`m_{k,j} = \gamma_j \sqrt{H_j \Sigma_k H_j^T}` ``(K, m)``.

    Parameters
    ----------
    H : (m, n) array_like
        Constraint rows.
    covariances : (K, n, n) or (n, n) array_like
    multiplier : float or (m,) array_like
        :func:`chance_multiplier`.
    """
    Hm = _rows("H", H, None)
    S = np.asarray(covariances, dtype=float)
    if S.ndim == 2:
        S = S[None]
    if S.ndim != 3 or S.shape[1:] != (Hm.shape[1], Hm.shape[1]):
        raise DimensionError(
            f"covariances must have shape (K, {Hm.shape[1]}, {Hm.shape[1]}), got {S.shape}"
        )
    var = np.einsum("jn,knp,jp->kj", Hm, S, Hm)
    gam = np.broadcast_to(np.asarray(multiplier, dtype=float), (Hm.shape[0],))
    return np.asarray(gam[None, :] * np.sqrt(np.maximum(var, 0.0)), dtype=float)


def probabilistic_reachable_set(
    covariance: ArrayLike, risk: float, distribution: str = "gaussian"
) -> Ellipsoid:
    r"""The ellipsoidal PRS :math:`\{e : e^T \Sigma^{-1} e \le \gamma^2\}` of level ``1 - risk``.

    :math:`\gamma` from :func:`chance_multiplier` with ``joint=True`` and ``dim = n``. As a
    :class:`robmpc.Ellipsoid` (shape :math:`\gamma^2 \Sigma`), so ``Sigma`` must be positive
    definite; a singular covariance (e.g. :math:`\Sigma_1 = E \Sigma_w E^T` with a flat
    ``E``) has a flat PRS, whose support function :math:`\gamma \sqrt{h^T \Sigma h}` is
    still what :func:`prs_margins` uses.
    """
    S = check_psd("covariance", as_square("covariance", covariance))
    gam = float(chance_multiplier(risk, distribution, joint=True, dim=S.shape[0])[0])
    return Ellipsoid(np.zeros(S.shape[0]), gam * gam * S)


class ProbabilisticTube:
    r"""Chance-constraint margins from the covariance of :math:`e^+ = A_K e + E w`.

    The tube of :class:`robmpc.StochasticMPC` (docs/theory.md §9.2-9.3): stage ``k``
    (counted from the error's start, :math:`\Sigma_0 = 0`, plus ``start``) has the state
    margins :math:`\gamma^x_j \sqrt{F_j \Sigma_k F_j^T}` and the input margins
    :math:`\gamma^u_j \sqrt{G_j K \Sigma_k K^T G_j^T}` (input ``u = v - K e``).

    Parameters
    ----------
    A_K : (nx, nx) array_like
        ``A - B K``, Schur.
    K : (nu, nx) array_like
        Tube gain (``u = v - K (x - z)``).
    noise_covariance : (nw, nw) array_like
        :math:`\Sigma_w`.
    state_risk, input_risk : float or array_like
        Allowed violation probabilities (per row for individual constraints).
    distribution : {"gaussian", "chebyshev"}
    joint : bool
        Joint (ellipsoidal PRS) instead of individual (per-row) chance constraints.
    E : (nx, nw) array_like, optional

    Attributes
    ----------
    input_parametrization : str
        ``"feedback"``.
    stationary : (nx, nx) ndarray
        :math:`\Sigma_\infty`.
    """

    input_parametrization = "feedback"

    def __init__(
        self,
        A_K: ArrayLike,
        K: ArrayLike,
        noise_covariance: ArrayLike,
        state_risk: Any = 0.05,
        input_risk: Any = 0.05,
        distribution: str = "gaussian",
        *,
        joint: bool = False,
        E: ArrayLike | None = None,
    ) -> None:
        self.A_K = as_square("A_K", A_K)
        nx = self.A_K.shape[0]
        self.K = as_matrix("K", K, (None, nx))
        self.noise_covariance = _noise_covariance(noise_covariance, E, nx)
        self.distribution = _check_distribution(distribution)
        if not isinstance(joint, bool | np.bool_):
            raise OptionError(f"joint must be True or False, got {joint!r}")
        self.joint = bool(joint)
        self.state_risk = check_risk("state_risk", state_risk)
        self.input_risk = check_risk("input_risk", input_risk)
        if self.joint:
            for name, r in (("state_risk", self.state_risk), ("input_risk", self.input_risk)):
                if r.size != 1:
                    raise DimensionError(
                        f"{name}: a joint chance constraint has one risk, got {r.size} values"
                    )
        self.stationary = stationary_covariance(self.A_K, self.noise_covariance)

    def covariances(self, stop: int, start: int = 0) -> FloatArray:
        r""":math:`\Sigma_{start}..\Sigma_{stop}` ``(stop - start + 1, nx, nx)`` from
        :math:`\Sigma_0 = 0`."""
        if start < 0 or stop < start:
            raise ValidationError(f"need 0 <= start <= stop, got start={start}, stop={stop}")
        if stop == 0:
            return np.zeros((1, *self.A_K.shape))
        S = error_covariances(self.A_K, self.noise_covariance, int(stop))
        return S[start:]

    def state_multiplier(self, m: int) -> FloatArray:
        """:math:`\\gamma^x` for ``m`` state rows."""
        return self._multiplier(self.state_risk, m, self.A_K.shape[0], "state_risk")

    def input_multiplier(self, m: int) -> FloatArray:
        """:math:`\\gamma^u` for ``m`` input rows."""
        return self._multiplier(self.input_risk, m, self.K.shape[0], "input_risk")

    def _multiplier(self, risk: FloatArray, m: int, dim: int, name: str) -> FloatArray:
        if self.joint:
            g = float(chance_multiplier(risk, self.distribution, joint=True, dim=dim)[0])
            return np.full(m, g)
        return chance_multiplier(check_risk(name, risk, m), self.distribution)

    def state_margins_for(self, F: ArrayLike, covariances: ArrayLike) -> FloatArray:
        """State margins of the rows of ``F`` for the given covariances ``(K, nx, nx)``."""
        Fm = _rows("F", F, self.A_K.shape[0])
        return prs_margins(Fm, covariances, self.state_multiplier(Fm.shape[0]))

    def input_margins_for(self, G: ArrayLike, covariances: ArrayLike) -> FloatArray:
        """Input margins of the rows of ``G`` (of ``u = v - K e``) for the covariances."""
        Gm = _rows("G", G, self.K.shape[0])
        return prs_margins(Gm @ self.K, covariances, self.input_multiplier(Gm.shape[0]))

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``(N+1, m_x)`` at stages ``0..N`` (:math:`\\Sigma_0 = 0`)."""
        N = _check_horizon(horizon)
        return self.state_margins_for(F, self.covariances(N))

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``(N, m_u)`` at stages ``0..N-1``."""
        N = _check_horizon(horizon)
        return self.input_margins_for(G, self.covariances(N - 1))

    def settling_steps(self, rtol: float = 1e-6, max_steps: int = 10_000) -> int:
        r"""The first ``k`` with :math:`\|\Sigma_\infty - \Sigma_k\|_2 \le` ``rtol``
        :math:`\|\Sigma_\infty\|_2` (capped at ``max_steps``)."""
        S = np.zeros_like(self.stationary)
        ref = max(float(np.linalg.norm(self.stationary, 2)), 1e-300)
        for k in range(int(max_steps)):
            if float(np.linalg.norm(self.stationary - S, 2)) <= rtol * ref:
                return k
            S = self.A_K @ S @ self.A_K.T + self.noise_covariance
        return int(max_steps)

    def __repr__(self) -> str:
        return (
            f"ProbabilisticTube(nx={self.A_K.shape[0]}, distribution={self.distribution!r}, "
            f"joint={self.joint}, state_risk={self.state_risk}, input_risk={self.input_risk})"
        )
