r"""Lipschitz constants of the discrete map over a region (docs/theory.md §1.3).

:func:`lipschitz_constant` bounds :math:`\sup_{(x, u) \in C} \|\partial_x F(x, u)\|` (or of the
pre-stabilized loop :math:`\partial_x F - \partial_u F K`) in a chosen norm: a sampled estimate
or a certified interval bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc.exceptions import (
    DimensionError,
    ValidationError,
)
from robmpc.tubes.base import FloatArray, _as_gain
from robmpc.tubes.estimates.certified import _check_method, _enclose, _induced_upper, _sub_boxes
from robmpc.tubes.estimates.sampling import (
    _closed_loop,
    _induced_norms,
    _region,
    _samples,
    region_jacobians,
)
from robmpc.tubes.norms import _norm_label, _parse_norm


@dataclass(frozen=True, eq=False)
class LipschitzEstimate:
    r"""A Lipschitz constant from :func:`lipschitz_constant`: sampled estimate or certified bound.

    Attributes
    ----------
    value : float
        ``safety_factor * raw_value``: the number to use as :math:`L` (an *estimate* if
        ``certified`` is False, a proven upper bound if it is True).
    raw_value : float
        Sampled: largest induced norm of the exact Jacobian found among the samples (a lower
        bound of the true supremum over the region). Interval: the certified upper bound.
    method : str
        How it was computed (``"estimate: ..."`` or ``"certified: ..."``).
    n_samples : int
        Number of Jacobian evaluations (sampled) or of sub-boxes (interval).
    max_point : tuple of ndarray
        ``(x, u)`` where the largest norm was found (interval: centre of the sub-box with the
        largest bound).
    norm : str
        The norm, ``"2"``, ``"inf"``, ``"1"`` or ``"P"``.
    safety_factor : float
        Factor applied to ``raw_value``.
    closed_loop : bool
        True if the Jacobian is that of the pre-stabilized loop :math:`A - B K`.
    is_estimate : bool
        True for sampled values (sampling cannot certify a supremum), False for certified.
    certified : bool
        True if ``value`` is a proven upper bound (``method="interval"``).
    subdivisions : tuple of int or None
        Sub-boxes per dimension of :math:`(x, u)` (interval method).
    lower_bound : float or None
        Interval method: largest induced norm of the exact Jacobians at the sub-box centres,
        a lower bound of the true constant (``value / lower_bound`` measures the
        overestimation).
    """

    value: float
    raw_value: float
    method: str
    n_samples: int
    max_point: tuple[FloatArray, FloatArray]
    norm: str
    safety_factor: float
    closed_loop: bool
    is_estimate: bool = True
    certified: bool = False
    subdivisions: tuple[int, ...] | None = None
    lower_bound: float | None = None

    def __float__(self) -> float:
        return self.value


def lipschitz_constant(
    model: Any,
    region_lb: ArrayLike,
    region_ub: ArrayLike,
    u_lb: ArrayLike,
    u_ub: ArrayLike,
    norm: Any = "2",
    P: ArrayLike | None = None,
    K: ArrayLike | None = None,
    *,
    n_samples: int = 2000,
    rng: np.random.Generator | None = None,
    grid_points: int = 5,
    refine: bool = True,
    safety_factor: float = 1.0,
    method: str = "sampled",
    subdivisions: int | ArrayLike = 4,
    interval_f: Any = None,
) -> LipschitzEstimate:
    r"""Lipschitz constant of the discrete map in :math:`x` over a box (sampled or certified).

    By the mean-value inequality on a convex region :math:`C`,
    :math:`\|F(x,u) - F(y,u)\| \le \sup_{C} \|\partial F/\partial x\| \, \|x - y\|`, so

    .. math::

        L = \sup_{(x,u) \in C} \|J(x, u)\|, \qquad
        J = \partial F/\partial x \ \text{or}\
        J = \partial F/\partial x - (\partial F/\partial u) K
        \ \text{(pre-stabilized loop } u = v - K x),

    in the induced norm (``"2"``: spectral; ``"inf"``: max row sum; ``"1"``: max column sum;
    P-norm: :math:`\|P^{1/2} J P^{-1/2}\|_2`). The supremum is estimated from the model's exact
    Jacobians at a tensor grid of the box (``grid_points`` per dimension, so every vertex
    combination is included), ``n_samples`` uniform random points and the centre, and (with
    ``refine``) three rounds of random samples in shrinking boxes around the best point. The
    result is a **lower estimate** of the supremum; ``safety_factor`` (e.g. 1.05) inflates it.
    Everything about it says so (``is_estimate=True``, ``method``).

    For the closed loop the Jacobians are evaluated at the actual inputs :math:`u` in the
    box ``[u_lb, u_ub]`` (the inputs the loop applies), i.e. at points :math:`(x, u)` of
    :math:`C`.

    With ``method="interval"`` the value is a **certified upper bound** instead: the box
    :math:`C` is cut into a grid of sub-boxes :math:`C_b` (``subdivisions`` per dimension),
    interval arithmetic with forward-mode derivatives (:func:`robmpc.interval.discrete_map_jet`)
    encloses :math:`\{J(x, u) : (x, u) \in C_b\}` in an interval matrix :math:`[J_b]`, and

    .. math::

        L = \max_b \sup_{M \in [J_b]} \|M\| \ \ge\ \sup_C \|J\|,

    with the sup over an interval matrix bounded exactly for ``"inf"``/``"1"`` (row/column
    sums of magnitudes) and by :math:`\min(\|\,|M|\,\|_2, \|m\|_2 + \|r\|_2)`
    (magnitude; midpoint plus radius) for the spectral and P-norms (P-norm: of
    :math:`P^{1/2}[J_b]P^{-1/2}`). The closed loop is differentiated along
    :math:`(I, -K)`, which keeps the correlation of :math:`A` and :math:`B`. The sampling
    arguments are then unused; ``lower_bound`` reports the largest norm at the sub-box
    centres, so ``value / lower_bound`` bounds the overestimation.

    Parameters
    ----------
    model : NonlinearModel or LinearModel
        Anything with ``jacobians(X (k,nx), U (k,nu)) -> (A (k,nx,nx), B (k,nx,nu))``.
    region_lb, region_ub : array_like, shape (nx,)
        State box.
    u_lb, u_ub : array_like, shape (nu,)
        Input box.
    norm : {"2", "inf", "1"} or array_like (nx, nx)
        Norm of the tube (a matrix means the P-norm).
    P : array_like (nx, nx), optional
        Same as passing ``norm=P``.
    K : array_like (nu, nx), optional
        Pre-stabilizing gain (``u = v - K x``): estimate :math:`L_K` of the closed loop.
    n_samples : int
        Number of uniform random samples (the grid and refinement come on top).
    rng : numpy.random.Generator, optional
        Source of randomness (a fresh default generator if None).
    grid_points : int
        Grid points per dimension (>= 2, reduced automatically above 20000 grid points).
    refine : bool
        Local random refinement around the best sample.
    safety_factor : float
        Factor >= 1 applied to the sampled maximum (or to the certified bound).
    method : {"sampled", "interval"}
        Sampled estimate (default) or certified interval bound.
    subdivisions : int or array_like (nx + nu,)
        Interval method: sub-boxes per dimension of :math:`(x, u)` (``k^{nx+nu}`` boxes for an
        int ``k``; the bound shrinks towards the true constant as ``k`` grows).
    interval_f : callable, optional
        Interval method: a function equal to ``model.f`` (same signature and batching) to
        evaluate on intervals when ``model.f`` itself cannot be (e.g. it writes into float
        buffers).

    Returns
    -------
    LipschitzEstimate

    Raises
    ------
    robmpc.interval.IntervalError
        ``method="interval"`` and the model cannot be evaluated on intervals (the message
        says why; use ``method="sampled"``, pass ``interval_f`` or provide the constant).
    """
    meth = _check_method(method)
    xl, xu, ul, uu = _region(model, region_lb, region_ub, u_lb, u_ub)
    if P is not None:
        if not (isinstance(norm, str) and norm == "2"):
            raise ValidationError("pass either norm= or P=, not both")
        norm = P
    kind, Pm = _parse_norm("norm", norm)
    if Pm is not None and Pm.shape[0] != xl.size:
        raise DimensionError(f"P must have shape ({xl.size}, {xl.size}), got {Pm.shape}")
    Km = _as_gain(K, xl.size)
    if Km is not None and Km.shape[0] != ul.size:
        raise DimensionError(f"K must have shape ({ul.size}, {xl.size}), got {Km.shape}")
    safety = float(safety_factor)
    if not (math.isfinite(safety) and safety >= 1.0):
        raise ValidationError(f"safety_factor must be >= 1, got {safety_factor!r}")
    if meth == "interval":
        return _interval_lipschitz(
            model, xl, xu, ul, uu, kind, Pm, Km, subdivisions, interval_f, safety
        )
    gen = rng if rng is not None else np.random.default_rng()
    X, U, n_grid = _samples(xl, xu, ul, uu, n_samples, gen, grid_points)
    box_lo, box_hi = np.concatenate([xl, ul]), np.concatenate([xu, uu])

    def evaluate(Xs: FloatArray, Us: FloatArray) -> FloatArray:
        A, B = region_jacobians(model, Xs, Us, box_lo, box_hi, "the Lipschitz estimate")
        return _induced_norms(_closed_loop(A, B, Km), kind, Pm)

    vals = evaluate(X, U)
    i = int(np.argmax(vals))
    best, bx, bu = float(vals[i]), X[i].copy(), U[i].copy()
    total = X.shape[0]
    if refine:
        lo = np.concatenate([xl, ul])
        hi = np.concatenate([xu, uu])
        width = 0.1 * (hi - lo)
        n_ref = max(50, min(500, int(n_samples) // 4))
        for _ in range(3):
            centre = np.concatenate([bx, bu])
            Z = np.clip(centre + width * (2 * gen.random((n_ref, lo.size)) - 1), lo, hi)
            v = evaluate(Z[:, : xl.size], Z[:, xl.size :])
            total += n_ref
            j = int(np.argmax(v))
            if v[j] > best:
                best, bx, bu = float(v[j]), Z[j, : xl.size].copy(), Z[j, xl.size :].copy()
            width = 0.3 * width
    what = "A - B K (pre-stabilized loop)" if Km is not None else "dF/dx"
    method = (
        f"estimate: max over {total} samples ({n_grid} grid points incl. all box vertices, "
        f"{int(n_samples)} uniform, centre"
        + (", 3 local refinement rounds" if refine else "")
        + f") of the induced {_norm_label(kind, Pm)} of the exact Jacobian {what}"
        + (f", times safety factor {safety:g}" if safety != 1.0 else "")
    )
    return LipschitzEstimate(
        value=best * safety,
        raw_value=best,
        method=method,
        n_samples=total,
        max_point=(bx, bu),
        norm=kind,
        safety_factor=safety,
        closed_loop=Km is not None,
    )


def _interval_lipschitz(
    model: Any,
    xl: FloatArray,
    xu: FloatArray,
    ul: FloatArray,
    uu: FloatArray,
    kind: str,
    Pm: FloatArray | None,
    Km: FloatArray | None,
    subdivisions: Any,
    interval_f: Any,
    safety: float,
) -> LipschitzEstimate:
    nx, nu = xl.size, ul.size
    lo, hi = np.concatenate([xl, ul]), np.concatenate([xu, uu])
    L, H, per = _sub_boxes(lo, hi, subdivisions)
    u_seed = np.zeros((nu, nx)) if Km is None else -Km

    def reduce(jet: Any, rows: slice) -> FloatArray:
        return _induced_upper(jet.der.lo, jet.der.hi, kind, Pm)

    bounds = np.concatenate(_enclose(model, L, H, nx, np.eye(nx), u_seed, 1, interval_f, reduce))
    i = int(np.argmax(bounds))
    best = float(bounds[i])
    centres = 0.5 * (L + H)
    A, B = region_jacobians(model, centres[:, :nx], centres[:, nx:], lo, hi, "the Lipschitz bound")
    lower = float(np.max(_induced_norms(_closed_loop(A, B, Km), kind, Pm)))
    what = "A - B K (pre-stabilized loop)" if Km is not None else "dF/dx"
    method = (
        f"certified: interval arithmetic (outward rounding) with forward-mode interval "
        f"derivatives of the discrete map over {L.shape[0]} sub-boxes ({'x'.join(map(str, per))}"
        f" per dimension of (x, u)); upper bound of the induced {_norm_label(kind, Pm)} of the "
        f"Jacobian {what} over each sub-box, maximum over the sub-boxes"
        + (f", times safety factor {safety:g}" if safety != 1.0 else "")
    )
    return LipschitzEstimate(
        value=best * safety,
        raw_value=best,
        method=method,
        n_samples=int(L.shape[0]),
        max_point=(centres[i, :nx].copy(), centres[i, nx:].copy()),
        norm=kind,
        safety_factor=safety,
        closed_loop=Km is not None,
        is_estimate=False,
        certified=True,
        subdivisions=per,
        lower_bound=lower,
    )
