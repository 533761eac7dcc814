r"""Jacobian polytopes: the convex hull of :math:`[\partial_x F, \partial_u F]` over a region.

:func:`jacobian_polytope` returns vertices :math:`(A_i, B_i)` whose hull contains (certified)
or approximates (sampled) every Jacobian of the model on the box, for the LMI design of a
contraction metric (docs/theory.md §1.5).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, QhullError

from robmpc.exceptions import (
    ValidationError,
)
from robmpc.tubes.base import FloatArray, _check_positive
from robmpc.tubes.estimates.certified import _check_method, _enclose, _sub_boxes
from robmpc.tubes.estimates.sampling import _region, _samples, region_jacobians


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
        A, B = region_jacobians(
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
        try:
            return J[np.sort(ConvexHull(C).vertices)]
        except QhullError:  # numerically degenerate cloud: keep all points
            return J
    return J
