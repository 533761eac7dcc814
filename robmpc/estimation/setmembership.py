"""Set-membership parameter estimator with nested ellipsoidal sets.

:class:`SetMembershipEstimator` runs the optimal bounding ellipsoid recursion of docs/theory.md
§3.2-3.4 (:mod:`robmpc.estimation.obe`) and hands its set to the controller only when it is
contained in the controller's current set (the exact containment test of docs/theory.md §4.3);
otherwise the controller's set is kept. This is the ellipsoidal form of the reset rule of
Guay, Adetola & DeHaan (2015), Algorithm 7.2.1 (for balls: docs/theory.md §4.3), needed by robust
adaptive MPC for recursive feasibility (Lorenzen, Cannon & Allgöwer 2019). The ellipsoidal
reading of the book's rule is our reconstruction (docs/theory.md §4.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.estimation.obe import (
    ABS_FLOOR,
    EIG_FLOOR,
    Criterion,
    _check_criterion,
    _check_ellipsoid,
    _check_noise_shape,
    _contains,
    _floor_shape,
    _fusion_core,
    _scale_vector,
    _strip_core,
)
from robmpc.exceptions import DimensionError, EstimationError
from robmpc.sets.ellipsoid import Ellipsoid

__all__ = ["EstimatorUpdate", "SetMembershipEstimator"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EstimatorUpdate:
    """Outcome of :meth:`SetMembershipEstimator.update`.

    Attributes
    ----------
    accepted : bool
        The controller's set was replaced by the running OBE set (which was nested in it).
    consistent : bool
        False when the data contradict the noise bound and the current set (a strip that
        misses the set, or an empty ellipsoid intersection). Such data are skipped.
    volume : float
        Volume of the controller's set :attr:`SetMembershipEstimator.set` after the update.
    weight : float
        Weight ``q`` (strips; last strip that changed the set, ``nan`` for an exact interval)
        or ``lambda`` (fusion) of the OBE update; 0 if nothing changed.
    raw_updated : bool
        The running OBE set changed.
    raw_volume : float
        Volume of the running OBE set :attr:`SetMembershipEstimator.raw_set`.
    """

    accepted: bool
    consistent: bool
    volume: float
    weight: float
    raw_updated: bool
    raw_volume: float


def _unit_ball_logvol(m: int) -> float:
    return 0.5 * m * math.log(math.pi) - math.lgamma(0.5 * m + 1.0)


def _check_pd_shape(S: FloatArray, name: str) -> FloatArray:
    if S.ndim != 2 or S.shape[0] != S.shape[1]:
        raise DimensionError(f"{name} shape must be square, got {S.shape}")
    if not np.all(np.isfinite(S)):
        raise EstimationError(f"{name} shape contains NaN or inf")
    if not np.allclose(S, S.T, atol=1e-10 * max(1.0, float(np.max(np.abs(S))))):
        raise EstimationError(f"{name} shape must be symmetric")
    lam = np.linalg.eigvalsh(S)
    if lam[0] <= 1e-14 * max(1.0, float(lam[-1])):
        raise EstimationError(
            f"{name} shape must be positive definite (smallest eigenvalue "
            f"{lam[0]:.3g}); a set-membership prior must be a proper ellipsoid"
        )
    return 0.5 * (S + S.T)


class SetMembershipEstimator:
    r"""Ellipsoidal set-membership estimator for ``y = G(x, u) theta + w``, ``w`` bounded.

    Two sets are kept, both containing the true parameter whenever the noise bound holds:

    - the running OBE set :attr:`raw_set` ``E_k``: ``E_{k+1}`` is the optimal bounding
      ellipsoid of ``E_k ∩ S_k`` (strips in sequence for box noise, docs/theory.md §3.2 / 3.4a; the
      ellipsoid fusion for ellipsoidal noise, docs/theory.md §3.4b). These sets are *not* nested;
    - the controller's set :attr:`set` ``Theta_k``: with ``nested=True``, ``Theta_{k+1} =
      E_{k+1}`` if ``E_{k+1} ⊆ Theta_k`` (exact test, :meth:`robmpc.Ellipsoid.contains_ellipsoid`)
      and ``Theta_{k+1} = Theta_k`` otherwise. So ``Theta_{k+1} ⊆ Theta_k``, as robust adaptive
      MPC needs for recursive feasibility (Lorenzen, Cannon & Allgöwer 2019).

    This is the reset rule of Guay, Adetola & DeHaan (2015), Algorithm 7.2.1, for ellipsoids:
    the estimator evolves freely and the controller's set is reset only to nested sets; for
    balls it is the rule of docs/theory.md §4.3 (the ellipsoidal reading is ours). Accepting a
    single OBE step only when it is nested would not work: for ``m >= 2`` a Fogel-Huang update
    whose strip boundary crosses ``E_k`` is never nested for any weight (see
    :func:`~robmpc.estimation.obe.strip_update_nested`; docs/theory.md §E4).

    In fact no ellipsoid does better, for any update rule. *If the open strip* ``S`` *meets the
    boundary of* ``Theta``, *the only ellipsoid* ``E'`` *with* ``Theta ∩ S ⊆ E' ⊆ Theta`` *is*
    ``Theta`` *itself* (``m >= 2``). Proof: every point ``p`` of the relatively open patch
    ``∂Theta ∩ S`` lies in ``E' ⊆ Theta``, so ``p ∈ ∂E'``; the quadratic forms of ``E'`` and
    ``Theta`` then agree on an open piece of an ``(m-1)``-dimensional quadric surface, which
    determines the quadric, so ``E' = Theta`` (checked numerically in
    ``tests/test_estimation.py``). So a nested shrink needs several strips whose intersection
    stays away from ``∂Theta``: that is why the raw set is accumulated over many steps and
    accepted only from time to time (each acceptance makes ``Theta = E_k``, after which the
    raw set must shrink clear of the new boundary before the next acceptance). A denser rule
    would need non-ellipsoidal sets (e.g. ``Theta ∩ E_k``), which the SOCP tightening of
    :class:`robmpc.AdaptiveTubeMPC` does not support.

    Parameters
    ----------
    prior : robmpc.Ellipsoid or (center, shape)
        Initial parameter set ``Theta_0 = E_0`` (must contain the true parameter). Its shape
        must be symmetric positive definite.
    noise_bound : float, array_like (n,), or robmpc.Ellipsoid
        A positive scalar or vector ``gamma`` means box noise ``|w_i| <= gamma_i``: each output
        is a strip, processed in sequence. An Ellipsoid ``E(c_w, R)`` means ``w in E(c_w, R)``
        and uses the ellipsoid fusion.
    criterion : {"volume", "trace"}
        Weight selection (minimum volume in closed form, or minimum trace by 1-D search).
    nested : bool
        Apply the nesting rule (default). With False, :attr:`set` is the running OBE set.
    scale : float or array_like (m,), optional
        Nominal parameter magnitudes. The estimator works on ``theta_i / scale_i`` internally
        (docs/theory.md §3.4: essential when parameters differ by orders of magnitude, e.g. the
        CSTR's ``k0 ~ 7.2e10``); sets are reported in the original parameters.
    floor : float
        Relative eigenvalue floor ``eig >= floor * tr`` of the (normalized) shape.
    tol : float
        Tolerance of the containment test.
    record_shapes : bool
        Keep the controller's shape of every step in :attr:`shapes` (memory ``O(steps m^2)``).

    Notes
    -----
    ``consistent`` is False when a strip misses the running set or the fused ``k <= 0``: the
    data contradict the noise bound (or the prior). Such data are skipped, so the sets stay
    outer bounds of what the consistent data allow. For box noise with several outputs the
    check is strip by strip against the running set: a flag is never a false alarm, but an
    empty intersection of several strips with the set can go unflagged.

    References: Fogel & Huang (1982); Guay, Adetola & DeHaan (2015), Algorithm 7.2.1; docs/theory.md
    §3.2, §3.4, §4.3.
    """

    def __init__(
        self,
        prior: Ellipsoid | tuple[ArrayLike, ArrayLike],
        noise_bound: float | ArrayLike | Ellipsoid,
        *,
        criterion: Criterion = "volume",
        nested: bool = True,
        scale: float | ArrayLike | None = None,
        floor: float = EIG_FLOOR,
        tol: float = 1e-9,
        record_shapes: bool = True,
    ) -> None:
        _check_criterion(criterion)
        if isinstance(prior, tuple):
            if len(prior) != 2:
                raise EstimationError("prior must be an Ellipsoid or a (center, shape) pair")
            c = as_vector("prior center", prior[0])
            S = as_matrix("prior shape", prior[1])
        else:
            c, S = _check_ellipsoid(prior, "prior")
        m = c.shape[0]
        if S.shape != (m, m):
            raise DimensionError(
                f"prior shape must be ({m}, {m}) for a center of length {m}, got {S.shape}"
            )
        S = _check_pd_shape(S, "prior")
        self._m = m
        self._criterion = criterion
        self._nested = bool(nested)
        self._floor = float(floor)
        self._tol = float(tol)
        self._record_shapes = bool(record_shapes)
        self._s = _scale_vector(scale, m)
        if self._s is not None:
            c, S = c / self._s, S / np.outer(self._s, self._s)
        logdet = float(np.linalg.slogdet(S)[1])
        # running OBE set (r) and controller's set (a), normalized parameters
        self._cr, self._Sr, self._ldr = c, S, logdet
        self._ca, self._Sa, self._lda = c.copy(), S.copy(), logdet
        self._logvol_offset = _unit_ball_logvol(m) + (
            float(np.sum(np.log(self._s))) if self._s is not None else 0.0
        )
        self._R: FloatArray | None = None
        self._w_center: FloatArray | None = None
        self._gamma: FloatArray | None = None
        if hasattr(noise_bound, "shape") and hasattr(noise_bound, "center"):
            wc, R = _check_ellipsoid(noise_bound, "noise_bound")
            self._R = _check_noise_shape(R, wc.shape[0], "noise_bound")
            self._w_center = wc
        else:
            try:
                gam = np.asarray(noise_bound, dtype=float).reshape(-1)
            except (TypeError, ValueError) as exc:
                raise EstimationError(
                    "noise_bound must be a positive number, vector or Ellipsoid, got "
                    f"{type(noise_bound).__name__}"
                ) from exc
            if gam.size == 0 or not np.all(np.isfinite(gam)) or np.any(gam <= 0.0):
                raise EstimationError(f"noise_bound must be positive and finite, got {gam}")
            self._gamma = gam
        self._set_cache: Ellipsoid | None = None
        self._W: FloatArray | None = None
        self._centers: list[FloatArray] = [self._ca.copy()]
        self._shapes: list[FloatArray] = [self._Sa.copy()]
        self._volumes: list[float] = [self.volume]
        self._raw_volumes: list[float] = [self.volume]
        self._accepted: list[bool] = []
        self._consistent: list[bool] = []

    # -- coordinates -------------------------------------------------------------------------

    def _to_orig(self, c: FloatArray, S: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._s is None:
            return c.copy(), S.copy()
        return c * self._s, S * np.outer(self._s, self._s)

    def _vol(self, logdet: float) -> float:
        return math.exp(self._logvol_offset + 0.5 * logdet)

    # -- properties --------------------------------------------------------------------------

    @property
    def dim(self) -> int:
        """Number of parameters m."""
        return self._m

    @property
    def center(self) -> FloatArray:
        """Centre of the controller's set (original parameters)."""
        return self._to_orig(self._ca, self._Sa)[0]

    @property
    def shape(self) -> FloatArray:
        """Shape matrix of the controller's set (original parameters)."""
        return self._to_orig(self._ca, self._Sa)[1]

    @property
    def set(self) -> Ellipsoid:
        """The controller's (nested) parameter set as a :class:`robmpc.Ellipsoid`."""
        if self._set_cache is None:
            self._set_cache = Ellipsoid(*self._to_orig(self._ca, self._Sa))
        return self._set_cache

    @property
    def raw_set(self) -> Ellipsoid:
        """The running OBE set (not nested over time) as a :class:`robmpc.Ellipsoid`."""
        return Ellipsoid(*self._to_orig(self._cr, self._Sr))

    @property
    def volume(self) -> float:
        """Volume of the controller's set (original parameters)."""
        return self._vol(self._lda)

    @property
    def raw_volume(self) -> float:
        """Volume of the running OBE set."""
        return self._vol(self._ldr)

    @property
    def log_volume(self) -> float:
        """Natural log of :attr:`volume` (no overflow for tiny or huge sets)."""
        return self._logvol_offset + 0.5 * self._lda

    @property
    def centers(self) -> FloatArray:
        """Centres of the controller's set after each step, (steps + 1, m)."""
        C = np.array(self._centers)
        return C * self._s if self._s is not None else C

    @property
    def shapes(self) -> FloatArray:
        """Shapes of the controller's set after each step, (steps + 1, m, m)."""
        Sh = np.array(self._shapes)
        return Sh * np.outer(self._s, self._s) if self._s is not None else Sh

    @property
    def volumes(self) -> FloatArray:
        """Volumes of the controller's set after each step, (steps + 1,)."""
        return np.array(self._volumes)

    @property
    def raw_volumes(self) -> FloatArray:
        """Volumes of the running OBE set after each step, (steps + 1,)."""
        return np.array(self._raw_volumes)

    @property
    def accepted(self) -> NDArray[np.bool_]:
        """Whether each step replaced the controller's set, (steps,)."""
        return np.array(self._accepted, dtype=bool)

    @property
    def consistent(self) -> NDArray[np.bool_]:
        """Consistency flag of each step, (steps,)."""
        return np.array(self._consistent, dtype=bool)

    def contains(self, theta: ArrayLike, tol: float = 1e-9) -> bool:
        """Whether ``theta`` lies in the controller's set."""
        t = as_vector("theta", theta, self._m)
        if self._s is not None:
            t = t / self._s
        d = t - self._ca
        return float(d @ np.linalg.solve(self._Sa, d)) <= 1.0 + tol

    # -- update ------------------------------------------------------------------------------

    def update(self, G: ArrayLike, y: ArrayLike) -> EstimatorUpdate:
        """Process one measurement ``y = G theta + w``.

        Parameters
        ----------
        G : array_like (m,) or (n, m)
            Regressor row ``phi`` (one output) or regressor matrix.
        y : float or array_like (n,)
            Measurement.

        Returns
        -------
        EstimatorUpdate
        """
        m = self._m
        Ga = np.asarray(G, dtype=float)
        Phi = as_vector("G", G, m).reshape(1, m) if Ga.ndim <= 1 else as_matrix("G", G, (None, m))
        n = Phi.shape[0]
        yv = as_vector("y", y, n, allow_scalar=n == 1)
        if self._s is not None:
            Phi = Phi * self._s
        if self._R is not None:
            raw, consistent, weight = self._raw_fusion(Phi, yv)
        else:
            raw, consistent, weight = self._raw_strips(Phi, yv)
        accepted = False
        if raw:
            if not self._nested or self._raw_nested():
                self._ca, self._Sa, self._lda = self._cr.copy(), self._Sr.copy(), self._ldr
                self._set_cache = None
                self._W = None
                accepted = True
        self._centers.append(self._ca.copy())
        if self._record_shapes:
            self._shapes.append(self._Sa.copy())
        vol = self.volume
        rvol = self.raw_volume
        self._volumes.append(vol)
        self._raw_volumes.append(rvol)
        self._accepted.append(accepted)
        self._consistent.append(consistent)
        return EstimatorUpdate(accepted, consistent, vol, weight, raw, rvol)

    def _raw_nested(self) -> bool:
        """``E_raw ⊆ Theta``, exact, with cheap necessary and sufficient pre-checks.

        In coordinates where ``Theta`` is the unit ball (``z = W (theta - c_a)``,
        ``W = S_a^{-1/2}``, cached per accepted set) ``E_raw = E(b, Q)``. With ``q_max`` the
        largest eigenvalue of ``Q`` and ``v`` its eigenvector: ``||b|| + sqrt(q_max) <= 1`` is
        sufficient (docs/theory.md §4.3's cheap test); the support-function bounds in the directions
        ``v`` and ``b`` (``|b^T v| + sqrt(q_max) <= 1``, ``||b|| + sqrt(b^T Q b)/||b|| <= 1``)
        are necessary. Only undecided cases call the exact
        :meth:`robmpc.Ellipsoid.contains_ellipsoid`.
        """
        if self._ldr > self._lda + 1e-12:  # volume is necessary
            return False
        if self._W is None:
            lam, U = np.linalg.eigh(self._Sa)
            self._W = (U / np.sqrt(lam)) @ U.T
        W = self._W
        b = W @ (self._cr - self._ca)
        Q = W @ self._Sr @ W
        one = 1.0 + self._tol
        nb = math.sqrt(float(b @ b))
        if nb > 0.0 and nb + math.sqrt(max(float(b @ Q @ b), 0.0)) / nb > one:  # direction b
            return False
        if nb + math.sqrt(max(float(np.trace(Q)), 0.0)) <= 1.0:  # sufficient (q_max <= tr Q)
            return True
        qs, V = np.linalg.eigh(0.5 * (Q + Q.T))
        rq = math.sqrt(max(float(qs[-1]), 0.0))
        if nb + rq <= 1.0:  # sufficient
            return True
        if abs(float(b @ V[:, -1])) + rq > one:  # support in direction +-v (necessary)
            return False
        return _contains((self._ca, self._Sa), (self._cr, self._Sr), self._tol)

    def _needs_floor(self, S: FloatArray, logdet: float) -> bool:
        # lambda_min >= det / tr^(m-1) for S > 0: decompose only if this bound is below the floor
        if self._floor <= 0.0 or self._m == 1:
            return False
        tr = float(np.trace(S))
        lo = max(self._floor * tr, ABS_FLOOR * max(1.0, tr))
        return logdet - (self._m - 1) * math.log(tr) < math.log(lo)

    def _raw_strips(self, Phi: FloatArray, yv: FloatArray) -> tuple[bool, bool, float]:
        assert self._gamma is not None
        n = Phi.shape[0]
        gam = self._gamma
        if gam.size == 1 and n > 1:
            gam = np.full(n, float(gam[0]))
        elif gam.size != n:
            raise DimensionError(f"y has {n} outputs but noise_bound has {gam.size} entries")
        m = self._m
        raw = False
        consistent = True
        weight = 0.0
        for i in range(n):
            c, S = self._cr, self._Sr
            cn, Sn, q, upd, cons, sigma2, _ = _strip_core(
                c, S, Phi[i], float(yv[i]), float(gam[i]), self._criterion
            )
            consistent &= cons
            if not upd:
                continue
            if m == 1:
                logdet = math.log(float(Sn[0, 0]))
            else:
                Gi = float(Phi[i] @ S @ Phi[i])
                logdet = self._ldr + m * math.log(sigma2) - math.log1p(q * Gi)
                if self._needs_floor(Sn, logdet):
                    Sn, changed = _floor_shape(Sn, self._floor)
                    if changed:
                        logdet = float(np.linalg.slogdet(Sn)[1])
            self._cr, self._Sr, self._ldr = cn, Sn, logdet
            raw = True
            weight = q
        return raw, consistent, weight

    def _raw_fusion(self, Phi: FloatArray, yv: FloatArray) -> tuple[bool, bool, float]:
        assert self._R is not None and self._w_center is not None
        n = Phi.shape[0]
        if self._R.shape[0] != n:
            raise DimensionError(
                f"y has {n} outputs but the noise ellipsoid has dimension {self._R.shape[0]}"
            )
        cn, Sn, lam, upd, cons, _, _ = _fusion_core(
            self._cr, self._Sr, Phi, yv - self._w_center, self._R, self._criterion, self._floor
        )
        if upd:
            self._cr, self._Sr = cn, Sn
            self._ldr = float(np.linalg.slogdet(Sn)[1])
        return upd, cons, lam if upd else 0.0

    def __repr__(self) -> str:
        return (
            f"SetMembershipEstimator(dim={self._m}, criterion={self._criterion!r}, "
            f"nested={self._nested}, steps={len(self._accepted)}, volume={self.volume:.3g})"
        )
