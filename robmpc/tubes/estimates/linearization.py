r"""Linearization-error bounds: Hessian bounds of the discrete map (docs/theory.md §6.2).

:func:`linearization_error_bound` bounds :math:`\|\nabla^2 F_i\|_2` over a region, so the
remainder of the linearization at a point is bounded by :math:`\tfrac12 H_i \|\delta z\|^2`
componentwise: a sampled estimate (central differences of the Jacobians) or a certified
interval bound (second-order jets).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_square, check_pd
from robmpc.exceptions import (
    ValidationError,
)
from robmpc.interval import linear_map
from robmpc.tubes.base import FloatArray, _check_positive
from robmpc.tubes.estimates.certified import (
    _NORM_REL,
    _check_method,
    _enclose,
    _spectral_upper,
    _sub_boxes,
)
from robmpc.tubes.estimates.sampling import _region, _samples, region_jacobians
from robmpc.tubes.norms import _sqrt_and_inv_sqrt


@dataclass(frozen=True, eq=False)
class LinearizationErrorEstimate:
    r"""Second-derivative bounds (:func:`linearization_error_bound`), sampled or certified.

    With :math:`\xi = (x, u)` and :math:`F(\xi) = F(\bar\xi) + J(\bar\xi)(\xi - \bar\xi) +
    r(\xi)` on a convex region :math:`C`:

    * :math:`|r_i(\xi)| \le \tfrac12 H_i \|\xi - \bar\xi\|_2^2` with
      :math:`H_i \ge \sup_C \|\nabla^2 F_i\|_2`;
    * :math:`\|r(\xi)\|_2 \le \tfrac12 L_J \|\xi - \bar\xi\|_2^2` and
      :math:`\|J(\xi) - J(\xi')\|_2 \le L_J \|\xi - \xi'\|_2` with
      :math:`L_J = (\sum_i H_i^2)^{1/2}` (Frobenius bound of the derivative of :math:`J`).

    With ``P`` the components are those of :math:`P^{1/2} F`, so the bound is on
    :math:`\|r\|_P`.

    Attributes
    ----------
    H : ndarray (nx,)
        Per-component Hessian-norm estimates, or certified bounds (times ``safety_factor``).
    L_J : float
        :math:`(\sum_i H_i^2)^{1/2}`.
    n_samples : int
        Number of sample points (each uses ``2 (nx+nu)`` Jacobian evaluations).
    max_points : ndarray (nx, nx+nu)
        Point :math:`\xi` where each :math:`H_i` was found.
    step : ndarray (nx+nu,)
        Central finite-difference steps (zeros for the interval method).
    method : str
        ``"estimate: ..."`` or ``"certified: ..."``.
    safety_factor : float
    is_estimate : bool
        True for sampled values.
    certified : bool
        True if ``H`` and ``L_J`` are proven bounds (``method="interval"``).
    subdivisions : tuple of int or None
        Sub-boxes per dimension of :math:`(x, u)` (interval method).
    """

    H: FloatArray
    L_J: float
    n_samples: int
    max_points: FloatArray
    step: FloatArray
    method: str
    safety_factor: float
    is_estimate: bool = True
    certified: bool = False
    subdivisions: tuple[int, ...] | None = None

    def remainder_bound(self, distance: ArrayLike) -> Any:
        r""":math:`\tfrac12 L_J d^2`: bound on :math:`\|r\|` at distance :math:`d = \|\xi -
        \bar\xi\|_2` (elementwise for arrays)."""
        d = np.asarray(distance, dtype=float)
        return 0.5 * self.L_J * d * d


def linearization_error_bound(
    model: Any,
    region_lb: ArrayLike,
    region_ub: ArrayLike,
    u_lb: ArrayLike,
    u_ub: ArrayLike,
    *,
    n_samples: int = 500,
    rng: np.random.Generator | None = None,
    grid_points: int = 3,
    fd_step: float = 1e-4,
    P: ArrayLike | None = None,
    safety_factor: float = 1.0,
    method: str = "sampled",
    subdivisions: int | ArrayLike = 4,
    interval_f: Any = None,
) -> LinearizationErrorEstimate:
    r"""Hessian bounds :math:`H_i` and :math:`L_J` of the discrete map over a region.

    docs/theory.md §6.2: the linearization error of successive-linearization MPC is bounded by
    :math:`\tfrac12 H_i \|\xi - \bar\xi\|^2` per component, or :math:`\tfrac12 L_J \|\xi -
    \bar\xi\|^2` in norm. The Hessians :math:`\nabla^2 F_i` are computed by central finite
    differences of the model's **exact** Jacobians,
    :math:`\partial_l J_{i,:}(\xi) \approx (J_{i,:}(\xi + h_l e_l) - J_{i,:}(\xi - h_l
    e_l))/(2 h_l)` (error :math:`O(h^2)`), symmetrized, at a grid (all vertex
    combinations), ``n_samples`` uniform points and the centre of the box. The supremum is
    the sampled maximum: an **estimate** (``is_estimate=True``), inflate it with
    ``safety_factor`` where a margin is wanted. The norm :math:`\|\xi\|_2` mixes states and
    inputs: scale the model first if their units differ.

    With ``method="interval"`` the bounds are **certified**: second-order interval jets
    (:func:`robmpc.interval.discrete_map_jet`, ``order=2``) enclose every Hessian
    :math:`\nabla^2 F_i` over each sub-box :math:`C_b` of a grid (``subdivisions`` per
    dimension) in a symmetric interval matrix :math:`[H_{i,b}]`, and

    .. math::

        H_i = \max_b \min\big(\|\,|[H_{i,b}]|\,\|_2,\ \|m_{i,b}\|_2 + \|r_{i,b}\|_2\big)
        \ \ge\ \sup_C \|\nabla^2 F_i\|_2

    (magnitude; midpoint plus radius). With ``P``, the Hessians of :math:`P^{1/2} F` are the
    interval combinations :math:`\sum_j (P^{1/2})_{ij} [\nabla^2 F_j]`. The sampling
    arguments are then unused.

    Parameters
    ----------
    model : NonlinearModel
        Anything with batched ``jacobians``.
    region_lb, region_ub : array_like (nx,)
    u_lb, u_ub : array_like (nu,)
    n_samples : int
    rng : numpy.random.Generator, optional
    grid_points : int
    fd_step : float
        Relative finite-difference step: :math:`h_l = \text{fd\_step} \cdot \max(\text{width}_l,
        10^{-3} \max(1, |\text{centre}_l|))`.
    P : array_like (nx, nx), optional
        Bound the remainder in :math:`\|\cdot\|_P` (components of :math:`P^{1/2} F`).
    safety_factor : float
        Factor >= 1 applied to the sampled maxima (or the certified bounds).
    method : {"sampled", "interval"}
    subdivisions : int or array_like (nx + nu,)
        Interval method: sub-boxes per dimension of :math:`(x, u)`.
    interval_f : callable, optional
        Interval method: replacement for ``model.f`` (see :func:`lipschitz_constant`).

    Returns
    -------
    LinearizationErrorEstimate
    """
    meth = _check_method(method)
    xl, xu, ul, uu = _region(model, region_lb, region_ub, u_lb, u_ub)
    fd_step = _check_positive("fd_step", fd_step, strict=True)
    safety = float(safety_factor)
    if not (math.isfinite(safety) and safety >= 1.0):
        raise ValidationError(f"safety_factor must be >= 1, got {safety_factor!r}")
    nx, nu = xl.size, ul.size
    nz = nx + nu
    S = None
    if P is not None:
        Pm = check_pd("P", as_square("P", P, nx))
        S, _ = _sqrt_and_inv_sqrt(Pm)
    if meth == "interval":
        return _interval_hessian(model, xl, xu, ul, uu, S, subdivisions, interval_f, safety)
    X, U, n_grid = _samples(xl, xu, ul, uu, n_samples, rng, grid_points)
    Z = np.hstack([X, U])
    k = Z.shape[0]
    lo = np.concatenate([xl, ul])
    hi = np.concatenate([xu, uu])
    centre = 0.5 * (lo + hi)
    h = fd_step * np.maximum(hi - lo, 1e-3 * np.maximum(1.0, np.abs(centre)))
    # batch: point p, direction l, sign s -> row (p * nz + l) * 2 + s
    Zp = np.repeat(Z, 2 * nz, axis=0)
    dirs = np.tile(np.repeat(np.arange(nz), 2), k)
    signs = np.tile(np.array([1.0, -1.0]), k * nz)
    Zp[np.arange(k * 2 * nz), dirs] += signs * h[dirs]
    A, B = region_jacobians(
        model, Zp[:, :nx], Zp[:, nx:], lo, hi, "the linearization-error (Hessian) bound"
    )
    J = np.concatenate([A, B], axis=2)
    if S is not None:
        J = S @ J
    J = J.reshape(k, nz, 2, nx, nz)
    dJ = (J[:, :, 0] - J[:, :, 1]) / (2.0 * h[None, :, None, None])  # (k, l, i, m)
    Hess = np.transpose(dJ, (0, 2, 1, 3))  # (k, i, l, m) = d2 F_i / dxi_l dxi_m
    Hess = 0.5 * (Hess + np.swapaxes(Hess, 2, 3))
    norms = np.max(np.abs(np.linalg.eigvalsh(Hess)), axis=2)  # (k, nx)
    idx = np.argmax(norms, axis=0)
    H = norms[idx, np.arange(nx)] * safety
    method = (
        f"estimate: max over {k} points ({n_grid} grid points incl. all box vertices, "
        f"{int(n_samples)} uniform, centre) of ||Hessian of F_i||_2, Hessians by central "
        "differences of the exact Jacobians"
        + (" of P^(1/2) F" if S is not None else "")
        + (f", times safety factor {safety:g}" if safety != 1.0 else "")
    )
    return LinearizationErrorEstimate(
        H=H,
        L_J=float(np.sqrt(np.sum(H * H))),
        n_samples=int(k),
        max_points=Z[idx],
        step=h,
        method=method,
        safety_factor=safety,
    )


def _interval_hessian(
    model: Any,
    xl: FloatArray,
    xu: FloatArray,
    ul: FloatArray,
    uu: FloatArray,
    S: FloatArray | None,
    subdivisions: Any,
    interval_f: Any,
    safety: float,
) -> LinearizationErrorEstimate:
    nx, nu = xl.size, ul.size
    nz = nx + nu
    lo, hi = np.concatenate([xl, ul]), np.concatenate([xu, uu])
    L, H, per = _sub_boxes(lo, hi, subdivisions)
    seed = np.eye(nz)

    def reduce(jet: Any, rows: slice) -> FloatArray:
        hess = jet.hess
        if S is not None:
            hess = linear_map(hess, S, 1)  # components of P^(1/2) F
        k = hess.lo.shape[0]
        flat_lo = hess.lo.reshape(k * nx, nz, nz)
        flat_hi = hess.hi.reshape(k * nx, nz, nz)
        return _spectral_upper(flat_lo, flat_hi).reshape(k, nx)

    bounds = np.concatenate(
        _enclose(model, L, H, nx, seed[:nx], seed[nx:], 2, interval_f, reduce), axis=0
    )
    idx = np.argmax(bounds, axis=0)
    Hb = bounds[idx, np.arange(nx)] * safety
    centres = 0.5 * (L + H)
    LJ = float(np.nextafter(np.sqrt(np.sum(Hb * Hb)) * (1.0 + _NORM_REL), np.inf))
    method = (
        "certified: second-order interval jets (outward rounding) of the discrete map"
        + (" (components of P^(1/2) F)" if S is not None else "")
        + f" over {L.shape[0]} sub-boxes ({'x'.join(map(str, per))} per dimension of (x, u)); "
        "upper bound of ||Hessian of F_i||_2 over each sub-box, maximum over the sub-boxes"
        + (f", times safety factor {safety:g}" if safety != 1.0 else "")
    )
    return LinearizationErrorEstimate(
        H=Hb,
        L_J=LJ,
        n_samples=int(L.shape[0]),
        max_points=centres[idx],
        step=np.zeros(nz),
        method=method,
        safety_factor=safety,
        is_estimate=False,
        certified=True,
        subdivisions=per,
    )
