r"""Sample points of a box of :math:`(x, u)` and the model's Jacobians at them.

The sampled estimates (``method="sampled"``) of :mod:`robmpc.tubes.estimates` evaluate the
model's exact Jacobians on a grid (all vertex combinations included), uniform random points
and the centre of the box; :func:`budget_points` covers a box with at most a given number of
points in any dimension; :func:`region_jacobians` names the first point where the model has no
finite Jacobian.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.stats import qmc

from robmpc._validation import as_vector
from robmpc.exceptions import (
    ModelError,
    ValidationError,
)
from robmpc.tubes.base import FloatArray
from robmpc.tubes.norms import _sqrt_and_inv_sqrt


def _region(
    model: Any,
    region_lb: ArrayLike,
    region_ub: ArrayLike,
    u_lb: ArrayLike,
    u_ub: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    nx = getattr(model, "nx", None)
    nu = getattr(model, "nu", None)
    xl = as_vector("region_lb", region_lb, nx)
    xu = as_vector("region_ub", region_ub, xl.shape[0])
    ul = as_vector("u_lb", u_lb, nu)
    uu = as_vector("u_ub", u_ub, ul.shape[0])
    for name, lo, hi in (("region", xl, xu), ("u", ul, uu)):
        bad = np.flatnonzero(hi < lo)
        if bad.size:
            j = int(bad[0])
            raise ValidationError(
                f"{name}_lb[{j}] = {lo[j]:.4g} exceeds {name}_ub[{j}] = {hi[j]:.4g}"
            )
    if not hasattr(model, "jacobians"):
        raise ValidationError(
            f"model must provide jacobians(X, U) (robmpc.NonlinearModel / LinearModel), got "
            f"{type(model).__name__}"
        )
    return xl, xu, ul, uu


def _grid_points(lo: FloatArray, hi: FloatArray, per_dim: int, max_points: int) -> FloatArray:
    """Tensor grid with ``per_dim`` points per (non-degenerate) dimension, corners included."""
    free = np.flatnonzero(hi > lo)
    per_dim = max(2, int(per_dim))
    while per_dim > 2 and per_dim**free.size > max_points:
        per_dim -= 1
    if per_dim**free.size > max_points:
        return np.zeros((0, lo.size))
    axes = [np.linspace(lo[j], hi[j], per_dim) for j in free]
    pts = np.tile(lo, (per_dim**free.size, 1))
    if free.size:
        mesh = np.meshgrid(*axes, indexing="ij")
        pts[:, free] = np.stack([m.ravel() for m in mesh], axis=1)
    return pts


def budget_points(
    lo: FloatArray,
    hi: FloatArray,
    grid_points: int,
    budget: int,
    rng: np.random.Generator | None,
) -> tuple[FloatArray, str]:
    r"""At most ``budget`` points of the box ``[lo, hi]`` that cover it and its corners.

    The tensor grid with ``grid_points`` per (non-degenerate) dimension when it has at most
    ``budget`` points (all corners and the centre are on it for odd ``grid_points``).
    Otherwise, since a grid grows like ``grid_points^d``: the :math:`2^d` corners (a random
    subset of ``budget // 2`` of them when there are more), the centre, and a scrambled
    Sobol' sequence (:class:`scipy.stats.qmc.Sobol`; Owen, "Scrambling Sobol' and
    Niederreiter-Xing points", J. Complexity 14, 1998) for the rest: a low-discrepancy
    cover whose size does not depend on ``d``.

    Parameters
    ----------
    lo, hi : ndarray (d,)
        The box (degenerate dimensions, ``lo == hi``, are not sampled).
    grid_points : int
        Points per dimension of the tensor grid, at least 2.
    budget : int
        Largest number of points, at least 2.
    rng : numpy.random.Generator or None
        Source of the random corners and the Sobol' scrambling (``None``: seed 0, so the
        points are reproducible).

    Returns
    -------
    points : ndarray (k, d)
    description : str
        How the points were chosen (for reports).
    """
    if isinstance(budget, bool) or not isinstance(budget, int | np.integer) or budget < 2:
        raise ValidationError(
            f"the sample budget must be an integer >= 2, got {budget!r} (jacobian_samples=)"
        )
    g = int(grid_points)
    if g < 2:
        raise ValidationError(f"grid_points must be >= 2, got {grid_points!r}")
    free = np.flatnonzero(hi > lo)
    d = int(free.size)
    if g**d <= budget:
        return _grid_points(lo, hi, g, g**d), f"grid of {g} per dimension ({g**d} points)"
    gen = rng if rng is not None else np.random.default_rng(0)
    n_corner = budget // 2
    if d < 62 and 2**d <= n_corner:
        bits = np.array(list(itertools.product((0, 1), repeat=d)), dtype=bool)
        corner_how = f"all {2**d} corners"
    else:
        # distinct random corners: rows of random bits, duplicates dropped
        bits = np.unique(gen.random((n_corner, d)) < 0.5, axis=0)
        corner_how = f"{bits.shape[0]} random corners of {2.0**d:.4g}"
    corners = np.tile(lo, (bits.shape[0], 1))
    corners[:, free] = np.where(bits, hi[free], lo[free])
    centre = 0.5 * (lo + hi)[None]
    rest = budget - corners.shape[0] - 1
    m = math.floor(math.log2(rest)) if rest >= 1 else 0
    inner = np.tile(lo, (0, 1))
    if rest >= 1:
        sob = qmc.Sobol(d, scramble=True, seed=gen).random_base2(m)
        inner = np.tile(lo, (sob.shape[0], 1))
        inner[:, free] = lo[free] + (hi[free] - lo[free]) * sob
    pts = np.vstack([corners, centre, inner])
    how = (
        f"{pts.shape[0]} points: {corner_how}, the centre and {inner.shape[0]} scrambled "
        f"Sobol' points (the {g}-per-dimension grid would have {float(g) ** d:.4g})"
    )
    return pts, how


def _samples(
    xl: FloatArray,
    xu: FloatArray,
    ul: FloatArray,
    uu: FloatArray,
    n_samples: int,
    rng: np.random.Generator | None,
    grid_points: int,
    max_grid: int = 20000,
) -> tuple[FloatArray, FloatArray, int]:
    """Grid (with all vertex combinations) plus uniform random samples of the box."""
    if isinstance(n_samples, bool) or not isinstance(n_samples, int | np.integer) or n_samples < 0:
        raise ValidationError(f"n_samples must be a non-negative integer, got {n_samples!r}")
    lo = np.concatenate([xl, ul])
    hi = np.concatenate([xu, uu])
    grid = _grid_points(lo, hi, grid_points, max_grid)
    gen = rng if rng is not None else np.random.default_rng()
    rand = lo + (hi - lo) * gen.random((int(n_samples), lo.size))
    Z = np.vstack([grid, rand, 0.5 * (lo + hi)[None]])
    nx = xl.size
    return Z[:, :nx], Z[:, nx:], grid.shape[0]


def _induced_norms(J: FloatArray, kind: str, P: FloatArray | None) -> FloatArray:
    """Induced norms of a stack ``(k, n, n)``."""
    if kind == "2":
        return np.linalg.norm(J, ord=2, axis=(1, 2))
    if kind == "inf":
        return np.max(np.sum(np.abs(J), axis=2), axis=1)
    if kind == "1":
        return np.max(np.sum(np.abs(J), axis=1), axis=1)
    assert P is not None
    S, Si = _sqrt_and_inv_sqrt(P)
    return np.linalg.norm(S @ J @ Si, ord=2, axis=(1, 2))


def _closed_loop(A: FloatArray, B: FloatArray, K: FloatArray | None) -> FloatArray:
    return A if K is None else A - B @ K


def _finite_jacobians(model: Any, X: FloatArray, U: FloatArray) -> bool:
    """Whether the model's Jacobians at every row of ``(X, U)`` exist and are finite."""
    try:
        with np.errstate(all="ignore"):
            A, B = model.jacobians(X, U)
    except ModelError:
        return False
    return bool(np.all(np.isfinite(A)) and np.all(np.isfinite(B)))


def region_jacobians(
    model: Any,
    X: FloatArray,
    U: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    what: str = "the estimate",
) -> tuple[FloatArray, FloatArray]:
    r"""The model's Jacobians at sample points of the box ``[lo, hi]`` of :math:`(x, u)`.

    A model that overflows somewhere on the box (an explicit integrator that is unstable at
    the fast end of a stiff model, an ``exp`` of a large argument, a ``sqrt`` of a negative
    level) has no finite Jacobian there, so no Lipschitz constant, Jacobian polytope or
    Hessian bound over the box exists. Instead of the bare "NaN or inf" of the Jacobian
    routine, the error then names the first such point (found by bisection of the batch:
    :math:`O(\log k)` extra evaluations), the value of the map there and what to change.

    Parameters
    ----------
    model : LinearModel or NonlinearModel
        Anything with ``jacobians(X, U)`` and ``step(x, u)``.
    X : ndarray (k, nx)
    U : ndarray (k, nu)
        The sample points.
    lo, hi : ndarray (nx + nu,)
        The box of :math:`(x, u)` the points come from (named in the error).
    what : str
        What needs the Jacobians (the start of the error message).

    Returns
    -------
    A : ndarray (k, nx, nx)
    B : ndarray (k, nx, nu)
        :math:`\partial F / \partial x` and :math:`\partial F / \partial u` at the points.

    Raises
    ------
    ModelError
        If a Jacobian at one of the points is not finite.
    """
    ok = True
    try:
        with np.errstate(all="ignore"):
            A, B = model.jacobians(X, U)
        A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        ok = bool(np.all(np.isfinite(A)) and np.all(np.isfinite(B)))
    except ModelError:
        ok = False
    if ok:
        return A, B
    rows = np.arange(X.shape[0])
    while rows.size > 1:  # keep the half that holds a bad point
        half = rows[: rows.size // 2]
        rows = rows[rows.size // 2 :] if _finite_jacobians(model, X[half], U[half]) else half
    i = int(rows[0])
    x, u = X[i], U[i]
    try:
        with np.errstate(all="ignore"):
            val = np.asarray(model.step(x, u), dtype=float)
        shown = np.array2string(val, precision=4)
        finite = bool(np.all(np.isfinite(val)))
    except Exception as exc:  # the model's own failure, reported as text
        shown, finite = f"an error ({type(exc).__name__}: {exc})", False
    nx = x.size
    cause = (
        "the map itself is not finite there"
        if not finite
        else "the map is finite but its derivative overflows (the map grows explosively there)"
    )
    name = getattr(model, "name", type(model).__name__)
    raise ModelError(
        f"{what} needs the model's Jacobians on the whole box of (x, u), but {name} has no "
        f"finite Jacobian at x = {np.array2string(x, precision=6)}, u = "
        f"{np.array2string(u, precision=6)} (F(x, u) = {shown}: {cause}; typically an "
        "explicit integrator that is unstable at this end of a stiff model, or a point "
        "outside the model's domain). The box is region = "
        f"({np.array2string(lo[:nx], precision=6)}, {np.array2string(hi[:nx], precision=6)}) "
        f"times the input box ({np.array2string(lo[nx:], precision=6)}, "
        f"{np.array2string(hi[nx:], precision=6)}): pass a smaller region= (around the "
        "target, where the model is valid), or make the model finite there (e.g. more "
        "integrator substeps)"
    )
