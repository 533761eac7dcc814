r"""Offline bounds: Lipschitz constants, Jacobian boxes, disturbance bounds and
linearization-error (Hessian) bounds (docs/theory.md §1.3, §1.5, §6.2).

Two methods for the suprema over a box :math:`C = X \times U`:

* ``method="sampled"`` (default): the model's exact Jacobians at grid and random points.
  The result is an *estimate* (a lower estimate of a supremum) and says so
  (``is_estimate=True``, ``certified=False``, ``method`` starting with ``"estimate"``);
  inflate with ``safety_factor`` where needed.
* ``method="interval"``: interval arithmetic with outward rounding (:mod:`robmpc.interval`)
  on the model's discrete map (RK4 as the model builds it), with forward-mode interval
  derivatives, over a grid of ``subdivisions`` sub-boxes of :math:`C`; the bound is the
  maximum over the sub-boxes. The result is a **certified** upper bound (``certified=True``,
  ``is_estimate=False``, ``method`` starting with ``"certified"``), at the price of the
  overestimation of interval arithmetic, which shrinks as the sub-boxes shrink (roughly
  linearly in their width).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_matrix, as_square, as_vector, check_pd
from robmpc.exceptions import DimensionError, ModelError, OptionError, ValidationError
from robmpc.tubes._common import (
    FloatArray,
    _as_gain,
    _check_positive,
    _norm_label,
    _parse_norm,
    _sqrt_and_inv_sqrt,
    dual_norm,
)

__all__ = [
    "JacobianPolytope",
    "LinearizationErrorEstimate",
    "LipschitzEstimate",
    "disturbance_bound",
    "disturbance_bound_P",
    "jacobian_polytope",
    "linearization_error_bound",
    "lipschitz_constant",
]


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


def _budget_points(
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
    cover whose size does not depend on ``d``. Returns the points and a description.
    """
    from scipy.stats import qmc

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


def _region_jacobians(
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
        A, B = _region_jacobians(model, Xs, Us, box_lo, box_hi, "the Lipschitz estimate")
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


@dataclass(frozen=True, eq=False)
class JacobianPolytope:
    r"""Polytope estimate of the Jacobians over a region (:func:`jacobian_polytope`).

    Attributes
    ----------
    A_lb, A_ub : ndarray (nx, nx)
        Elementwise bounds of :math:`\partial F/\partial x` over the polytope.
    B_lb, B_ub : ndarray (nx, nu)
        Elementwise bounds of :math:`\partial F/\partial u`.
    A_vertices : ndarray (V, nx, nx)
        Vertices. ``kind="box"``: every combination of the bounds of the entries that vary
        (constant entries are not duplicated). ``kind="hull"``: the inflated sampled Jacobians
        that are vertices of their convex hull (``method="interval"``: the inflated vertices of
        the convex hull of all corners of the per-sub-box enclosure boxes).
    B_vertices : ndarray (V, nx, nu)
        Paired with ``A_vertices`` (vertex ``i`` is ``(A_vertices[i], B_vertices[i])``).
    n_samples : int
        Number of Jacobian evaluations.
    inflation : float
        Relative inflation (of each interval, or of the hull about its centroid).
    kind : str
        ``"box"`` or ``"hull"``.
    is_estimate : bool
        True for sampled polytopes (sampled extremes need not be the true ones).
    certified : bool
        True if the polytope provably contains every Jacobian over the region
        (``method="interval"``: the interval hull of certified enclosures).
    subdivisions : tuple of int or None
        Sub-boxes per dimension of :math:`(x, u)` (interval method).
    method : str
        How the polytope was obtained, starting with ``"estimate"`` (sampled) or
        ``"certified"`` (``"certified hull ..."`` for ``method="interval", kind="hull"``).
    """

    A_lb: FloatArray
    A_ub: FloatArray
    B_lb: FloatArray
    B_ub: FloatArray
    A_vertices: FloatArray
    B_vertices: FloatArray
    n_samples: int
    inflation: float
    kind: str = "box"
    is_estimate: bool = True
    certified: bool = False
    subdivisions: tuple[int, ...] | None = None
    method: str = ""

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return int(self.A_vertices.shape[0])

    def contains(self, A: ArrayLike, B: ArrayLike | None = None, tol: float = 1e-9) -> bool:
        """Whether the Jacobian pair lies in the polytope (box test; LP for a hull).

        With ``B=None`` only ``A`` is tested (against the projection of the polytope).
        """
        Am = np.asarray(A, dtype=float)
        ok = bool(np.all(Am >= self.A_lb - tol) and np.all(Am <= self.A_ub + tol))
        Bm = None if B is None else np.asarray(B, dtype=float)
        if Bm is not None:
            ok = ok and bool(np.all(Bm >= self.B_lb - tol) and np.all(Bm <= self.B_ub + tol))
        if not ok or self.kind == "box":
            return ok
        from scipy.optimize import linprog

        V = self.A_vertices.reshape(self.n_vertices, -1)
        target = Am.ravel()
        if Bm is not None:
            V = np.hstack([V, self.B_vertices.reshape(self.n_vertices, -1)])
            target = np.concatenate([target, Bm.ravel()])
        # feasibility of lambda >= 0, sum lambda = 1, V^T lambda = target (+- tol)
        A_eq = np.vstack([V.T, np.ones((1, V.shape[0]))])
        b_eq = np.concatenate([target, [1.0]])
        m = A_eq.shape[0]
        # slack s >= 0 on |A_eq lambda - b_eq| <= s; minimize sum s
        c = np.concatenate([np.zeros(V.shape[0]), np.ones(m)])
        A_ub = np.block([[A_eq, -np.eye(m)], [-A_eq, -np.eye(m)]])
        b_ub = np.concatenate([b_eq, -b_eq])
        res = linprog(
            c, A_ub=A_ub, b_ub=b_ub, bounds=[(0, None)] * (V.shape[0] + m), method="highs"
        )
        scale = max(1.0, float(np.max(np.abs(V))))
        return bool(res.status == 0 and res.fun <= tol * scale * m)


def jacobian_polytope(
    model: Any,
    region_lb: ArrayLike,
    region_ub: ArrayLike,
    u_lb: ArrayLike,
    u_ub: ArrayLike,
    n_samples: int = 500,
    rng: np.random.Generator | None = None,
    *,
    kind: str = "box",
    grid_points: int = 3,
    inflation: float | None = None,
    abs_margin: float = 0.0,
    max_vertices: int = 1024,
    method: str = "sampled",
    subdivisions: int | ArrayLike = 4,
    interval_f: Any = None,
) -> JacobianPolytope:
    r"""A polytope of matrices containing the Jacobians of the discrete map (sampled or certified).

    The Jacobians :math:`(A, B) = (\partial F/\partial x, \partial F/\partial u)` are
    evaluated exactly (``model.jacobians``) at a tensor grid of the box
    :math:`[x_{lb}, x_{ub}] \times [u_{lb}, u_{ub}]` with ``grid_points`` per dimension (so all
    vertex combinations of the grid are included), ``n_samples`` uniform random points and the
    centre. Two overbounds of the samples:

    * ``kind="box"`` (default): each entry's sampled range :math:`[\ell, h]` is widened to
      :math:`[\ell - \delta, h + \delta]`, :math:`\delta = \text{inflation}\,(h - \ell) +
      \text{abs\_margin}`; the vertices are all combinations of the bounds of the varying
      entries (:math:`2^{\#\text{varying}}`). Simple, but it forgets how the entries vary
      together, so it can be far larger than the set of Jacobians.
    * ``kind="hull"``: the convex hull of the sampled pairs :math:`(A, B)`, scaled about their
      centroid by :math:`1 + \text{inflation}` (vertices pruned with qhull when the matrix
      dimension is at most 8). Much tighter when entries are correlated; exact (before
      inflation) if the Jacobian is affine in :math:`(x, u)` on the box, since the grid
      contains the box vertices. Use few samples (e.g. ``n_samples=0``, ``grid_points=3``):
      every vertex is one LMI block in :func:`contraction_metric`.

    These are the vertices of the LMI of :func:`contraction_metric` (docs/theory.md §1.5:
    "vertices of a polytope containing the Jacobians"). Either is an **estimate**: the true
    extremes may lie between samples (the inflation is meant to cover that; it is no proof).

    ``method="interval"`` gives a **certified** box instead: interval
    arithmetic with forward-mode derivatives encloses :math:`\{(A, B)(x, u) : (x, u) \in
    C_b\}` over each sub-box :math:`C_b` of a grid (``subdivisions`` per dimension), and the
    box is the interval hull of these enclosures; every Jacobian over the region lies in it
    (``A_lb <= A <= A_ub``, ``B_lb <= B <= B_ub``) and so in the convex hull of its
    vertices, except that entries whose enclosure is narrower than :math:`10^{-12}` relative
    (constant entries, a few ulps wide) are put at their midpoint in the vertices instead of
    doubling their number. ``inflation`` (default 0 here) and ``abs_margin`` widen it further
    if asked.

    ``method="interval", kind="hull"`` gives a **certified hull**, usually much tighter than
    that box: the convex hull of the union of the per-sub-box enclosure boxes, i.e. of all
    corners (over the varying entries; constant entries at their midpoint as above) of every
    sub-box's interval box. Each Jacobian lies in its sub-box's box, so in the hull. The
    corners are pruned to the hull's vertices with qhull (:class:`scipy.spatial.ConvexHull`
    on the varying entries); against qhull's floating point the pruned vertices are scaled
    about their centroid by :math:`1 + 10^{-9}` and containment is then **verified**: every
    corner must satisfy the facet inequalities (``ConvexHull.equations`` of the inflated
    vertices) with value :math:`\le 0`. If that check (or qhull) fails, all corners are kept
    as the vertices (still certified, just not pruned). ``inflation`` is not used with this
    kind. Each sub-box contributes :math:`2^{\#\text{varying}}` corners, so the hull grows
    with ``subdivisions``: a :class:`ValidationError` beyond ``max_vertices`` (use fewer
    subdivisions or ``kind="box"``).

    Parameters
    ----------
    model : NonlinearModel or LinearModel
        Anything with batched ``jacobians``.
    region_lb, region_ub : array_like (nx,)
    u_lb, u_ub : array_like (nu,)
    n_samples : int
        Uniform random samples on top of the grid.
    rng : numpy.random.Generator, optional
    kind : {"box", "hull"}
    grid_points : int
        Grid points per dimension (>= 2).
    inflation : float, optional
        Relative widening (>= 0); default 5 % (sampled), 0 (interval).
    abs_margin : float
        Absolute widening (>= 0) of each interval (``kind="box"`` only).
    max_vertices : int
        :class:`ValidationError` if the polytope has more vertices.
    method : {"sampled", "interval"}
    subdivisions : int or array_like (nx + nu,)
        Interval method: sub-boxes per dimension of :math:`(x, u)`.
    interval_f : callable, optional
        Interval method: replacement for ``model.f`` (see :func:`lipschitz_constant`).

    Returns
    -------
    JacobianPolytope
    """
    meth = _check_method(method)
    xl, xu, ul, uu = _region(model, region_lb, region_ub, u_lb, u_ub)
    if inflation is None:
        inflation = 0.05 if meth == "sampled" else 0.0
    inflation = _check_positive("inflation", inflation, strict=False)
    abs_margin = _check_positive("abs_margin", abs_margin, strict=False)
    if kind not in ("box", "hull"):
        raise ValidationError(f"kind must be 'box' or 'hull', got {kind!r}")
    nx, nu = xl.size, ul.size
    per: tuple[int, ...] | None = None
    if meth == "interval":
        lo_z, hi_z = np.concatenate([xl, ul]), np.concatenate([xu, uu])
        Lb, Hb, per = _sub_boxes(lo_z, hi_z, subdivisions)
        nz = nx + nu
        seed = np.eye(nz)
        nb = int(Lb.shape[0])

        def reduce(jet: Any, rows: slice) -> tuple[FloatArray, FloatArray]:
            if kind == "hull":  # keep every sub-box's enclosure
                m = rows.stop - rows.start
                return jet.der.lo.reshape(m, -1), jet.der.hi.reshape(m, -1)
            return jet.der.lo.min(axis=0), jet.der.hi.max(axis=0)

        parts = _enclose(model, Lb, Hb, nx, seed[:nx], seed[nx:], 1, interval_f, reduce)
        if kind == "hull":
            verts, lo, hi, how = _certified_hull(
                np.concatenate([p[0] for p in parts]),
                np.concatenate([p[1] for p in parts]),
                max_vertices,
            )
            n_vert = verts.shape[0]
            desc = (
                f"certified hull: convex hull of the interval Jacobian enclosures of {nb} "
                f"sub-boxes ({n_vert} vertices, {how})"
            )
            return _polytope(verts, lo, hi, nx, nu, nb, 0.0, kind, False, True, per, desc)
        J = np.stack(
            [
                np.min([p[0] for p in parts], axis=0).ravel(),
                np.max([p[1] for p in parts], axis=0).ravel(),
            ]
        )
        n_eval = nb
    else:
        X, U, _ = _samples(xl, xu, ul, uu, n_samples, rng, grid_points)
        A, B = _region_jacobians(
            model,
            X,
            U,
            np.concatenate([xl, ul]),
            np.concatenate([xu, uu]),
            "the Jacobian polytope",
        )
        J = np.concatenate([A, B], axis=2).reshape(X.shape[0], -1)
        n_eval = int(X.shape[0])
    if kind == "hull":
        verts = _hull_vertices(J, inflation)
        if verts.shape[0] > max_vertices:
            raise ValidationError(
                f"the Jacobian hull has {verts.shape[0]} vertices > max_vertices = "
                f"{max_vertices}; use fewer samples (n_samples, grid_points) or raise "
                "max_vertices"
            )
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        n_vert = verts.shape[0]
    else:
        lo, hi = J.min(axis=0), J.max(axis=0)
        width = hi - lo
        scale = np.maximum(np.abs(lo), np.abs(hi))
        varying = width > 1e-12 * np.maximum(scale, 1.0)
        delta = np.where(varying, inflation * width + abs_margin, abs_margin)
        lo, hi = lo - delta, hi + delta
        if meth == "interval" and np.any(delta > 0):  # keep the widened box outward-rounded
            lo, hi = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
        # interval enclosures of constant entries are a few ulps wide: those (width <= 1e-12
        # relative) are put at their midpoint in the vertices, not enumerated
        var_idx = np.flatnonzero(varying if meth == "interval" else hi > lo)
        n_vert = 2**var_idx.size
        if n_vert > max_vertices:
            raise ValidationError(
                f"the Jacobian box has {var_idx.size} varying entries, i.e. {n_vert} vertices "
                f"> max_vertices = {max_vertices}; shrink the region, use kind='hull', fix "
                "entries (abs_margin=0) or raise max_vertices"
            )
        verts = np.tile(0.5 * (lo + hi), (n_vert, 1))
        for r, combo in enumerate(itertools.product((0, 1), repeat=var_idx.size)):
            sel = np.asarray(combo, dtype=bool)
            verts[r, var_idx] = np.where(sel, hi[var_idx], lo[var_idx])
    if meth == "interval":
        desc = f"certified box: interval hull of the Jacobian enclosures of {n_eval} sub-boxes"
    else:
        desc = f"estimate: sampled {kind} of {n_eval} exact Jacobians (not certified)"
    return _polytope(
        verts,
        lo,
        hi,
        nx,
        nu,
        n_eval,
        inflation,
        kind,
        meth == "sampled",
        meth == "interval",
        per,
        desc,
    )


def _polytope(
    verts: FloatArray,
    lo: FloatArray,
    hi: FloatArray,
    nx: int,
    nu: int,
    n_eval: int,
    inflation: float,
    kind: str,
    is_estimate: bool,
    certified: bool,
    per: tuple[int, ...] | None,
    desc: str,
) -> JacobianPolytope:
    n_vert = verts.shape[0]
    verts = verts.reshape(n_vert, nx, nx + nu)
    lo_m, hi_m = lo.reshape(nx, nx + nu), hi.reshape(nx, nx + nu)
    return JacobianPolytope(
        A_lb=lo_m[:, :nx],
        A_ub=hi_m[:, :nx],
        B_lb=lo_m[:, nx:],
        B_ub=hi_m[:, nx:],
        A_vertices=np.ascontiguousarray(verts[:, :, :nx]),
        B_vertices=np.ascontiguousarray(verts[:, :, nx:]),
        n_samples=n_eval,
        inflation=inflation,
        kind=kind,
        is_estimate=is_estimate,
        certified=certified,
        subdivisions=per,
        method=desc,
    )


_HULL_INFLATION = 1e-9


def _certified_hull(
    Jlo: FloatArray, Jhi: FloatArray, max_vertices: int
) -> tuple[FloatArray, FloatArray, FloatArray, str]:
    """Vertices of a polytope containing every box ``[Jlo[b], Jhi[b]]`` (rows: sub-boxes).

    Returns ``(vertices, lo, hi, how)``. Entries whose interval hull is narrower than
    ``1e-12`` relative are put at their midpoint (as for the certified box); the corners of
    every sub-box box over the other entries are pruned with qhull, the pruned set is scaled
    about its centroid by ``1 + 1e-9`` and kept only if every corner satisfies the facet
    inequalities of the scaled set; otherwise all (distinct) corners are the vertices.
    """
    lo, hi = Jlo.min(axis=0), Jhi.max(axis=0)
    scale = np.maximum(np.abs(lo), np.abs(hi))
    var_idx = np.flatnonzero(hi - lo > 1e-12 * np.maximum(scale, 1.0))
    nv = var_idx.size
    base = 0.5 * (lo + hi)
    if nv == 0:
        return base[None, :], lo, hi, "no varying entries"
    corners = np.array(list(itertools.product((0, 1), repeat=nv)), dtype=bool)
    Plo, Phi = Jlo[:, var_idx], Jhi[:, var_idx]
    pts = np.where(corners[None, :, :], Phi[:, None, :], Plo[:, None, :]).reshape(-1, nv)
    pts = np.unique(pts, axis=0)

    def full(P: FloatArray) -> FloatArray:
        out = np.tile(base, (P.shape[0], 1))
        out[:, var_idx] = P
        return out

    how = "all corners kept"
    kept = pts
    if nv == 1:
        kept = pts[[int(np.argmin(pts[:, 0])), int(np.argmax(pts[:, 0]))]]
        how = "interval"
    elif pts.shape[0] > nv + 1:
        from scipy.spatial import ConvexHull, QhullError

        try:
            V = pts[np.sort(ConvexHull(pts).vertices)]
            c = V.mean(axis=0)
            Vi = c + (1.0 + _HULL_INFLATION) * (V - c)
            eq = ConvexHull(Vi).equations  # n . x + b <= 0 inside
            step = max(1, 2**22 // max(eq.shape[0], 1))  # bounded memory
            inside = all(
                bool(np.all(pts[i : i + step] @ eq[:, :-1].T + eq[:, -1] <= 0.0))
                for i in range(0, pts.shape[0], step)
            )
            if inside:
                kept = Vi
                how = "qhull-pruned, inflated by 1e-9 and verified"
            else:
                how = "containment check failed: all corners kept"
        except QhullError:
            how = "qhull failed: all corners kept"
    if kept.shape[0] > max_vertices:
        raise ValidationError(
            f"the certified Jacobian hull has {kept.shape[0]} vertices > max_vertices = "
            f"{max_vertices} ({how}); use fewer subdivisions, kind='box' or raise max_vertices"
        )
    V = full(kept)
    return V, np.minimum(lo, V.min(axis=0)), np.maximum(hi, V.max(axis=0)), how


def _hull_vertices(J: FloatArray, inflation: float) -> FloatArray:
    """Distinct sampled points scaled about their centroid, pruned to the hull vertices.

    The hull is computed (qhull) in coordinates of the affine hull of the points (SVD), so
    lower-dimensional clouds (fewer varying directions than matrix entries) are pruned too.
    """
    J = np.unique(np.round(J, 12), axis=0)
    centre = J.mean(axis=0)
    D = (1.0 + inflation) * (J - centre)
    J = centre + D
    if J.shape[0] == 1:
        return J
    _, sv, Vt = np.linalg.svd(D, full_matrices=False)
    rank = int(np.sum(sv > 1e-10 * max(sv[0], 1e-300)))
    if rank == 0:
        return J[:1]
    C = D @ Vt[:rank].T
    if rank == 1:
        return J[[int(np.argmin(C[:, 0])), int(np.argmax(C[:, 0]))]]
    if rank <= 8 and J.shape[0] > rank + 1:
        from scipy.spatial import ConvexHull, QhullError

        try:
            return J[np.sort(ConvexHull(C).vertices)]
        except QhullError:  # numerically degenerate cloud: keep all points
            return J
    return J


def _set_vertices(name: str, W: Any, n: int | None) -> FloatArray | None:
    """Vertices of W if available (array, .vertices(), or an axis-aligned box H-rep)."""
    if not hasattr(W, "support"):
        return as_matrix(name, W, (None, n))
    H = getattr(W, "H", None)
    h = getattr(W, "h", None)
    if H is not None and h is not None:
        H = np.asarray(H, dtype=float)
        h = np.asarray(h, dtype=float)
        dim = H.shape[1]
        lb, ub = np.full(dim, -np.inf), np.full(dim, np.inf)
        is_box = True
        for row, val in zip(H, h):
            nz = np.flatnonzero(np.abs(row) > 1e-14)
            if nz.size != 1:
                is_box = False
                break
            j = int(nz[0])
            if row[j] > 0:
                ub[j] = min(ub[j], val / row[j])
            else:
                lb[j] = max(lb[j], val / row[j])
        if is_box and np.all(np.isfinite(lb)) and np.all(np.isfinite(ub)):
            return np.array(list(itertools.product(*zip(lb, ub))), dtype=float)
    vert = getattr(W, "vertices", None)
    if callable(vert):
        try:
            return np.asarray(vert(), dtype=float)
        except Exception:  # fall through to the error below
            return None
    return None


def disturbance_bound(W: Any, norm: Any = "2") -> float:
    r"""Smallest :math:`\mu` with :math:`W \subseteq \{w : \|w\| \le \mu\}`.

    A norm is convex, so its maximum over a polytope is attained at a vertex:
    :math:`\mu = \max_{v \in \mathrm{vert}(W)} \|v\|`. ``W`` may be an array of vertices
    ``(k, n)``, a set with ``vertices()``, a box given as a Polytope (vertices enumerated
    exactly), or an ellipsoid :math:`\{(w - c)^T S^{-1} (w - c) \le 1\}` (attributes
    ``center`` and ``shape``), for which the bound :math:`\|c\| + \max_{\|S^{-1/2}e\|\le 1}
    \|e\|` is used (exact when :math:`c = 0` and the norm is "2" or a P-norm).

    Parameters
    ----------
    W : set or array_like (k, n)
    norm : {"2", "inf", "1"} or array_like (n, n)
    """
    kind, P = _parse_norm("norm", norm)
    if hasattr(W, "center") and hasattr(W, "shape") and not hasattr(W, "H"):
        c = np.asarray(W.center, dtype=float)
        S = np.asarray(W.shape, dtype=float)
        Ls, Vs = np.linalg.eigh(S)
        Sh = (Vs * np.sqrt(np.maximum(Ls, 0))) @ Vs.T
        if kind == "P":
            assert P is not None
            Ph, _ = _sqrt_and_inv_sqrt(P)
            spread = float(np.linalg.norm(Ph @ Sh, 2))
            return float(np.sqrt(c @ P @ c)) + spread
        if kind == "2":
            spread = float(np.linalg.norm(Sh, 2))
        elif kind == "inf":
            spread = float(np.max(np.sqrt(np.diag(S))))
        else:  # 1-norm: max over sign vectors s of ||S^{1/2} s||_2
            n = S.shape[0]
            if n > 16:
                raise ValidationError("1-norm bound of an ellipsoid needs n <= 16")
            spread = max(
                float(np.linalg.norm(Sh @ np.array(s)))
                for s in itertools.product((-1, 1), repeat=n)
            )
        return float(dual_norm(c[None], {"2": "2", "inf": "1", "1": "inf"}[kind])[0]) + spread
    n = P.shape[0] if P is not None else None
    V = _set_vertices("W", W, n)
    if V is None or V.size == 0:
        raise ValidationError(
            "W must be an array of vertices, a box Polytope, a set with vertices(), or an "
            f"ellipsoid; got {type(W).__name__} without usable vertices"
        )
    if kind == "2":
        vals = np.linalg.norm(V, axis=1)
    elif kind == "inf":
        vals = np.max(np.abs(V), axis=1)
    elif kind == "1":
        vals = np.sum(np.abs(V), axis=1)
    else:
        assert P is not None
        if V.shape[1] != P.shape[0]:
            raise DimensionError(f"W has dimension {V.shape[1]} but P is {P.shape}")
        vals = np.sqrt(np.einsum("ki,ij,kj->k", V, P, V))
    return float(np.max(vals))


def disturbance_bound_P(P: ArrayLike, W: Any) -> float:
    r""":math:`\bar w = \max_{w \in W} \|w\|_P = \max_{v \in \mathrm{vert}(W)} (v^T P v)^{1/2}`.

    The disturbance bound of the contraction tube (docs/theory.md §1.5: "for a box, take the max
    over its vertices"). See :func:`disturbance_bound` for the accepted forms of ``W``.
    """
    Pm = check_pd("P", as_square("P", P))
    return disturbance_bound(W, Pm)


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
    A, B = _region_jacobians(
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


# ----------------------------------------------------------------------------------------------
# certified (interval) enclosures
# ----------------------------------------------------------------------------------------------

_MAX_BOXES = 200_000
_CHUNK = 4096
_NORM_REL = 1e-12  # relative margin on float norms/sums of enclosing matrices (>> n eps)


def _check_method(method: Any) -> str:
    if method not in ("sampled", "interval"):
        raise OptionError(f"method must be 'sampled' or 'interval', got {method!r}")
    return str(method)


def _sub_boxes(
    lo: FloatArray, hi: FloatArray, subdivisions: Any
) -> tuple[FloatArray, FloatArray, tuple[int, ...]]:
    """Grid of sub-boxes of ``[lo, hi]`` (``subdivisions`` per dimension, int or per-dim)."""
    from robmpc.interval import subdivide_box

    try:
        s = np.broadcast_to(np.asarray(subdivisions), lo.shape)
    except ValueError as exc:
        raise DimensionError(
            f"subdivisions must be an int or have one entry per box dimension ({lo.size}: "
            f"states then inputs), got {subdivisions!r}"
        ) from exc
    if s.dtype.kind not in "iu" or np.any(s < 1):
        raise ValidationError(f"subdivisions must be positive integers, got {subdivisions!r}")
    per = tuple(int(v) if hi[j] > lo[j] else 1 for j, v in enumerate(s))
    count = math.prod(per)
    if count > _MAX_BOXES:
        raise ValidationError(
            f"subdivisions={subdivisions!r} gives {count} sub-boxes > {_MAX_BOXES}; use fewer "
            "per dimension (an array lets you split only the dimensions that matter)"
        )
    L, H = subdivide_box(lo, hi, np.asarray(per))
    return L, H, per


def _enclose(
    model: Any,
    L: FloatArray,
    H: FloatArray,
    nx: int,
    x_seed: FloatArray,
    u_seed: FloatArray,
    order: int,
    interval_f: Any,
    reduce: Any,
) -> list[Any]:
    """Evaluate interval jets of F on the sub-boxes in chunks; ``reduce(jet, rows)`` per chunk."""
    from robmpc.interval import IntervalError, discrete_map_jet

    out = []
    for start in range(0, L.shape[0], _CHUNK):
        rows = slice(start, min(start + _CHUNK, L.shape[0]))
        try:
            jet = discrete_map_jet(
                model,
                L[rows, :nx],
                H[rows, :nx],
                L[rows, nx:],
                H[rows, nx:],
                x_seed=x_seed,
                u_seed=u_seed,
                order=order,
                interval_f=interval_f,
            )
        except IntervalError as exc:
            raise IntervalError(f"method='interval': {exc}") from exc
        out.append(reduce(jet, rows))
    return out


def _mid_rad(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Midpoint and a radius with ``[lo, hi] within [mid - rad, mid + rad]`` (rounded up)."""
    mid = 0.5 * lo + 0.5 * hi
    rad = np.nextafter(np.maximum(hi - mid, mid - lo), np.inf)
    return mid, rad


def _spectral_upper(lo: FloatArray, hi: FloatArray) -> FloatArray:
    r"""Upper bound of :math:`\sup\{\|M\|_2 : lo \le M \le hi\}` per stacked matrix.

    :math:`\|M\|_2 \le \min(\|\,|M|_{\max}\|_2,\ \|m\|_2 + \|r\|_2)` with the
    elementwise magnitude :math:`|M|_{\max}`, midpoint :math:`m` and radius :math:`r` (the
    spectral norm is monotone on nonnegative matrices and :math:`\|M - m\|_2 \le
    \|\,|M - m|\,\|_2 \le \|r\|_2`), times :math:`1 + 10^{-12}` for the rounding of the
    float SVDs.
    """
    mag = np.maximum(np.abs(lo), np.abs(hi))
    mid, rad = _mid_rad(lo, hi)
    with np.errstate(invalid="ignore"):
        if not (np.all(np.isfinite(mag))):
            return np.full(lo.shape[0], np.inf)
        a = np.linalg.norm(mag, ord=2, axis=(-2, -1))
        b = np.linalg.norm(mid, ord=2, axis=(-2, -1)) + np.linalg.norm(rad, ord=2, axis=(-2, -1))
    return np.nextafter(np.minimum(a, b) * (1.0 + _NORM_REL), np.inf)


def _induced_upper(lo: FloatArray, hi: FloatArray, kind: str, P: FloatArray | None) -> FloatArray:
    """Certified upper bound of the induced norm over interval matrices ``(k, n, n)``."""
    n = lo.shape[-1]
    if kind in ("inf", "1"):
        mag = np.maximum(np.abs(lo), np.abs(hi))
        sums = np.sum(mag, axis=2 if kind == "inf" else 1)
        return np.nextafter(np.max(sums, axis=1) * (1.0 + (n + 2) * 2.3e-16), np.inf)
    if kind == "2":
        return _spectral_upper(lo, hi)
    from robmpc.interval import _linmap, _make

    assert P is not None
    S, Si = _sqrt_and_inv_sqrt(P)
    M = _linmap(_make(lo, hi), S, 1)  # S J
    M = _linmap(M, Si.T, 2)  # (S J) Si
    return _spectral_upper(M.lo, M.hi)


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
    A, B = _region_jacobians(model, centres[:, :nx], centres[:, nx:], lo, hi, "the Lipschitz bound")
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
    from robmpc.interval import _linmap

    nx, nu = xl.size, ul.size
    nz = nx + nu
    lo, hi = np.concatenate([xl, ul]), np.concatenate([xu, uu])
    L, H, per = _sub_boxes(lo, hi, subdivisions)
    seed = np.eye(nz)

    def reduce(jet: Any, rows: slice) -> FloatArray:
        hess = jet.hess
        if S is not None:
            hess = _linmap(hess, S, 1)  # components of P^(1/2) F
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
