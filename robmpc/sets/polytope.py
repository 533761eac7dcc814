"""Convex polyhedra in H-representation, :math:`P = \\{x : H x \\le h\\}`.

Linear programs are solved with HiGHS through :func:`scipy.optimize.linprog`; vertex
enumeration, convex hulls and volumes use qhull through :mod:`scipy.spatial`.

Exactness of the operations (for compact operands):

* Pontryagin difference :math:`P \\ominus S = \\{x : x + S \\subseteq P\\}
  = \\{x : H_i x \\le h_i - h_S(H_i^\\top)\\}` is exact for any convex set ``S`` with a support
  function (docs/theory.md §0.1). No vertices are needed.
* Minkowski sum :math:`P \\oplus Q = \\operatorname{conv}\\{v + w\\}` over the vertices ``v`` of
  ``P`` and ``w`` of ``Q`` is exact, and costs a convex hull (low dimensions).
* Affine image :math:`M P + t`: exact; by substitution when ``M`` is invertible, by vertices
  otherwise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import DimensionError, SetError, ValidationError
from robmpc.sets.base import ConvexSet

__all__ = ["Polytope"]

FloatArray = NDArray[np.float64]

#: HiGHS tolerances used for every LP in this module.
_LP_OPTIONS = {
    "primal_feasibility_tolerance": 1e-10,
    "dual_feasibility_tolerance": 1e-10,
}
#: Directions per block LP in :meth:`Polytope.support`.
_SUPPORT_CHUNK = 128


def _linprog(c: FloatArray, A_ub: Any, b_ub: FloatArray, **kw: Any) -> Any:
    return linprog(
        c,
        A_ub=A_ub,
        b_ub=b_ub,
        bounds=kw.pop("bounds", (None, None)),
        method="highs",
        options=_LP_OPTIONS,
        **kw,
    )


def _support_lp(H: FloatArray, h: FloatArray, D: FloatArray) -> FloatArray:
    """Support values of ``{x : H x <= h}`` (assumed nonempty) in the rows of ``D``.

    The directions are solved together as one block-diagonal LP
    ``max sum_j d_j^T x_j  s.t.  H x_j <= h`` (separable, so each block is optimal for its own
    direction); a chunk that is unbounded is re-solved direction by direction and the unbounded
    directions get ``+inf``.
    """
    k, n = D.shape
    out = np.empty(k)
    # Scale to unit-norm rows and an O(1) right-hand side: h_P(d) = s h_{P/s}(d). Without it
    # HiGHS fails ("Status 0: Not Set") on tiny sets such as A_K^N W at 1e-10 tolerances.
    norms = np.linalg.norm(H, axis=1)
    norms[norms == 0.0] = 1.0
    H = H / norms[:, None]
    h = h / norms
    scale = float(np.max(np.abs(h))) if h.size else 1.0
    if not np.isfinite(scale) or scale == 0.0:
        scale = 1.0
    h = h / scale
    # Unit directions too (h_P(t d) = t h_P(d)): rows like H A^k with A Schur shrink to ~1e-20.
    dnorm = np.linalg.norm(D, axis=1)
    zero_dir = dnorm == 0.0
    D = D / np.where(zero_dir, 1.0, dnorm)[:, None]
    scale_k = scale * dnorm
    Hs = sp.csr_matrix(H)
    for start in range(0, k, _SUPPORT_CHUNK):
        Dc = D[start : start + _SUPPORT_CHUNK]
        kc = Dc.shape[0]
        A = sp.block_diag([Hs] * kc, format="csr")
        res = _linprog(-Dc.ravel(), A, np.tile(h, kc))
        if res.status == 0:
            X = res.x.reshape(kc, n)
            out[start : start + kc] = scale_k[start : start + kc] * np.einsum("ij,ij->i", Dc, X)
            continue
        if res.status == 2:
            raise SetError("the polytope is empty; its support function is -inf everywhere")
        for j in range(kc):
            r = _linprog(-Dc[j], Hs, h)
            if r.status == 0:
                out[start + j] = scale_k[start + j] * float(Dc[j] @ r.x)
            elif r.status == 3:
                out[start + j] = 0.0 if zero_dir[start + j] else np.inf
            elif r.status == 2:
                raise SetError("the polytope is empty; its support function is -inf everywhere")
            else:  # pragma: no cover - numerical trouble in HiGHS
                raise SetError(f"support LP failed: {r.message}")
    return out


def _dedupe_rows(H: FloatArray, h: FloatArray, tol: float = 1e-9) -> tuple[FloatArray, FloatArray]:
    """Normalize rows to unit norm, drop trivial rows and duplicates (keeping the tightest)."""
    norms = np.linalg.norm(H, axis=1)
    zero = norms <= tol
    if np.any(zero & (h < -tol)):
        # 0 <= negative: keep one infeasible row so that the set stays empty.
        n = H.shape[1]
        return np.zeros((1, n)), np.array([-1.0])
    H = H[~zero] / norms[~zero, None]
    h = h[~zero] / norms[~zero]
    if H.shape[0] == 0:
        return H, h
    # Rows equal after rounding to 1e-9 are one constraint direction: keep its first row with
    # the smallest right-hand side of the group (rounding never merges distinct directions).
    key = np.round(H, 9) + 0.0  # + 0.0 turns -0.0 into 0.0 (np.unique compares bytes)
    _, first, group = np.unique(key, axis=0, return_index=True, return_inverse=True)
    group = group.reshape(-1)
    hmin = np.full(first.shape[0], np.inf)
    np.minimum.at(hmin, group, h)
    return H[first], hmin


def _affine_frame(
    V: FloatArray, distinct: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Points, centroid ``c`` and orthonormal bases of the affine hull of ``V``.

    Returns ``(V, c, B, N)`` with the rows of ``B`` (r, n) spanning the directions of the
    affine hull and the rows of ``N`` (n - r, n) its normal space, from the SVD of the
    centred points (singular values below a relative 1e-10 count as zero). With
    ``distinct`` the returned points are deduplicated first.
    """
    n = V.shape[1]
    if distinct or V.shape[0] <= 1:
        V = np.unique(V, axis=0)
    c = V.mean(axis=0)
    if V.shape[0] == 1:
        return V, c, np.zeros((0, n)), np.eye(n)
    Y = V - c
    scale = max(1.0, float(np.max(np.abs(V))))
    # Thin SVD: only the right singular vectors are needed. The full one also builds the
    # k x k left factor, O(k^2) memory for a cloud of k points.
    _, S, Vt = np.linalg.svd(Y, full_matrices=Y.shape[0] < n)
    r = int(np.sum(S > 1e-10 * scale * max(1.0, math.sqrt(V.shape[0]))))
    return V, c, Vt[:r], Vt[r:]


def _qhull(Z: FloatArray) -> ConvexHull:
    try:
        return ConvexHull(Z)
    except QhullError:  # pragma: no cover - nearly degenerate input
        return ConvexHull(Z, qhull_options="QJ")


def _hull_vertices(V: FloatArray) -> FloatArray:
    """Vertices of ``conv(V)`` (any affine dimension), without the facets."""
    V, c, B, _ = _affine_frame(V, distinct=False)  # qhull ignores repeated points
    r = B.shape[0]
    if r == 0:
        return V[:1]
    y = (V - c) @ B.T
    if r == 1:
        return V[[int(np.argmin(y[:, 0])), int(np.argmax(y[:, 0]))]]
    return V[_qhull(y).vertices]


def _hull_hrep(V: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """H-representation and pruned vertices of ``conv(V)`` (any affine dimension).

    Lower-dimensional hulls are described in their affine hull (qhull on the projected points)
    plus the equalities ``N (x - c) = 0`` written as two inequalities each.
    """
    n = V.shape[1]
    V, c, B, N = _affine_frame(V)
    r = B.shape[0]
    Y = V - c
    rows: list[FloatArray] = []
    rhs: list[FloatArray] = []
    if r == 0:
        verts = c.reshape(1, n)
    elif r == 1:
        y = Y @ B[0]
        lo, hi = int(np.argmin(y)), int(np.argmax(y))
        rows += [B[0:1], -B[0:1]]
        rhs += [np.array([y[hi] + B[0] @ c]), np.array([-(y[lo] + B[0] @ c)])]
        verts = V[[lo, hi]]
    else:
        hull = _qhull(Y @ B.T)
        G = hull.equations[:, :-1]  # G z + g0 <= 0
        g = -hull.equations[:, -1]
        Hx = G @ B  # G B (x - c) <= g
        rows.append(Hx)
        rhs.append(g + Hx @ c)
        verts = V[hull.vertices]
    if N.shape[0]:
        rows += [N, -N]
        rhs += [N @ c, -(N @ c)]
    H = np.vstack(rows)
    h = np.concatenate(rhs)
    H, h = _dedupe_rows(H, h)
    return H, h, verts


class Polytope(ConvexSet):
    """Convex polyhedron :math:`P = \\{x \\in \\mathbb{R}^n : H x \\le h\\}`.

    Parameters
    ----------
    H : array_like, shape (m, n)
        Constraint normals (rows). ``m = 0`` describes the whole space.
    h : array_like, shape (m,)
        Right-hand sides.

    Notes
    -----
    The object is immutable; vertices, emptiness and boundedness are computed on demand and
    cached. Polyhedra need not be bounded: :meth:`support` returns ``+inf`` in directions
    where :math:`P` is unbounded. Operations that need a compact set (vertices, volume,
    Minkowski sum, non-invertible affine images) raise :class:`~robmpc.exceptions.SetError`
    for an unbounded or empty polytope.

    Operators: ``P + Q`` (Minkowski sum), ``P + t`` (translation), ``P - S`` (Pontryagin
    difference with any :class:`ConvexSet` ``S``), ``P - t``, ``M @ P`` (linear image),
    ``a * P`` (scaling), ``P & Q`` (intersection).
    """

    def __init__(self, H: ArrayLike, h: ArrayLike) -> None:
        Hm = as_matrix("H", H)
        hv = as_vector("h", h, Hm.shape[0]) if Hm.shape[0] else np.zeros(0)
        if Hm.shape[1] == 0:
            raise DimensionError("H must have at least one column (the dimension n >= 1)")
        Hm.setflags(write=False)
        hv.setflags(write=False)
        self._H: FloatArray = Hm
        self._h: FloatArray = hv
        self._vertices: FloatArray | None = None
        self._empty: bool | None = None
        self._bounded: bool | None = None
        self._cheb: tuple[FloatArray, float] | None = None
        self._from_vertices = False
        self._box: tuple[FloatArray, FloatArray] | None = None

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, lb: ArrayLike, ub: ArrayLike) -> Polytope:
        """Box :math:`\\{x : lb \\le x \\le ub\\}`.

        ``lb`` and ``ub`` are vectors of the same length (a scalar is broadcast to the length
        of the other); ``lb <= ub`` elementwise, else :class:`SetError` (empty box).
        """
        n = max(int(np.size(lb)), int(np.size(ub)))
        lo = as_vector("lb", lb, n, allow_scalar=True)
        hi = as_vector("ub", ub, n, allow_scalar=True)
        if np.any(lo > hi):
            i = int(np.argmax(lo > hi))
            raise SetError(f"empty box: lb[{i}] = {lo[i]:g} > ub[{i}] = {hi[i]:g}")
        n = lo.shape[0]
        I = np.eye(n)
        P = cls(np.vstack([I, -I]), np.concatenate([hi, -lo]))
        P._empty, P._bounded = False, True
        P._box = (lo, hi)
        return P

    @classmethod
    def unit_ball_inf(cls, n: int, r: float = 1.0) -> Polytope:
        """Infinity-norm ball :math:`\\{x : \\|x\\|_\\infty \\le r\\}` in :math:`\\mathbb{R}^n`."""
        if int(n) != n or n < 1:
            raise DimensionError(f"n must be a positive integer, got {n!r}")
        if not np.isfinite(r) or r < 0:
            raise ValidationError(f"r must be a finite nonnegative radius, got {r!r}")
        return cls.box(-float(r) * np.ones(int(n)), float(r) * np.ones(int(n)))

    @classmethod
    def from_vertices(cls, V: ArrayLike) -> Polytope:
        """Convex hull :math:`\\operatorname{conv}\\{v_1, \\dots, v_k\\}` of the rows of ``V``.

        The H-representation comes from qhull and is irredundant; points that are not vertices
        are pruned. Lower-dimensional hulls (a segment in the plane, a single point) are
        supported: they get equality rows written as pairs of inequalities.
        """
        Vm = as_matrix("V", V)
        if Vm.shape[0] == 0:
            raise SetError("V has no rows: the convex hull of no points is empty")
        H, h, verts = _hull_hrep(Vm)
        P = cls(H, h)
        P._vertices = verts
        P._vertices.setflags(write=False)
        P._empty, P._bounded = False, True
        P._from_vertices = True
        return P

    @classmethod
    def product(cls, P: Polytope, Q: Polytope) -> Polytope:
        """Cartesian product :math:`P \\times Q = \\{(x, y) : x \\in P,\\ y \\in Q\\}`.

        The H-representation is block diagonal, ``diag(H_P, H_Q) (x, y) <= (h_P, h_Q)``; the
        support function separates, :math:`h_{P \\times Q}(a, b) = h_P(a) + h_Q(b)`. A product
        of boxes is a box; the vertices (all pairs) are kept when both factors know theirs
        and there are at most 4096 pairs.
        """
        for name, S in (("P", P), ("Q", Q)):
            if not isinstance(S, Polytope):
                raise SetError(f"{name} must be a Polytope, got {type(S).__name__}")
        if P._box is not None and Q._box is not None:
            lo = np.concatenate([P._box[0], Q._box[0]])
            return cls.box(lo, np.concatenate([P._box[1], Q._box[1]]))
        H = np.zeros((P.n_constraints + Q.n_constraints, P.dim + Q.dim))
        H[: P.n_constraints, : P.dim] = P.H
        H[P.n_constraints :, P.dim :] = Q.H
        R = cls(H, np.concatenate([P.h, Q.h]))
        VP, VQ = P._vertices, Q._vertices
        if VP is not None and VQ is not None and VP.shape[0] * VQ.shape[0] <= 4096:
            V = np.hstack([np.repeat(VP, VQ.shape[0], axis=0), np.tile(VQ, (VP.shape[0], 1))])
            V.setflags(write=False)
            R._vertices = V
            R._empty, R._bounded = False, True
        return R

    # ------------------------------------------------------------------ basic properties
    @property
    def H(self) -> FloatArray:
        """Constraint normals, shape ``(m, n)`` (read-only)."""
        return self._H

    @property
    def h(self) -> FloatArray:
        """Right-hand sides, shape ``(m,)`` (read-only)."""
        return self._h

    @property
    def dim(self) -> int:
        return int(self._H.shape[1])

    @property
    def n_constraints(self) -> int:
        """Number ``m`` of inequalities in the representation."""
        return int(self._H.shape[0])

    def __repr__(self) -> str:
        return f"Polytope(dim={self.dim}, n_constraints={self.n_constraints})"

    # ------------------------------------------------------------------ LP-based queries
    def is_empty(self) -> bool:
        """True if :math:`\\{x : H x \\le h\\}` has no point (one feasibility LP, cached)."""
        if self._empty is None:
            if self.n_constraints == 0:
                self._empty = False
            else:
                res = _linprog(np.zeros(self.dim), self._H, self._h)
                if res.status not in (0, 2):  # pragma: no cover
                    raise SetError(f"feasibility LP failed: {res.message}")
                self._empty = res.status == 2
        return self._empty

    def is_bounded(self) -> bool:
        """True if the polytope is bounded (an empty polytope counts as bounded).

        Checks the recession cone :math:`\\{d : H d \\le 0\\} = \\{0\\}` through the support
        function in the :math:`2n` directions :math:`\\pm e_i`.
        """
        if self._bounded is None:
            if self.is_empty():
                self._bounded = True
            else:
                I = np.eye(self.dim)
                vals = _support_lp(self._H, self._h, np.vstack([I, -I]))
                self._bounded = bool(np.all(np.isfinite(vals)))
        return self._bounded

    def _require_nonempty(self, what: str) -> None:
        if self.is_empty():
            raise SetError(f"{what}: the polytope is empty (no x satisfies H x <= h)")

    def _require_bounded(self, what: str) -> None:
        self._require_nonempty(what)
        if not self.is_bounded():
            raise SetError(f"{what}: the polytope is unbounded; add constraints to bound it")

    def support(self, d: ArrayLike) -> Any:
        """Support function :math:`h_P(d) = \\max\\{d^\\top x : H x \\le h\\}`.

        Parameters
        ----------
        d : array_like, shape (n,) or (k, n)

        Returns
        -------
        float or ndarray, shape (k,)
            ``+inf`` in directions where the polytope is unbounded.

        Raises
        ------
        SetError
            If the polytope is empty (the support function would be :math:`-\\infty`).

        Notes
        -----
        Uses the cached vertices, :math:`h_P(d) = \\max_i d^\\top v_i`, when they are known
        (built by :meth:`from_vertices`, or computed before) or cheap (bounded polytopes in
        dimension <= 3), and the closed form :math:`\\sum_i \\max(d_i l_i, d_i u_i)` for a
        :meth:`box`; otherwise all directions are solved as block-diagonal LPs by HiGHS.
        """
        D, single = self._directions("d", d)
        if self._box is not None:  # closed form sum_i max(d_i lb_i, d_i ub_i)
            lo, hi = self._box
            vals = np.sum(np.maximum(D * lo, D * hi), axis=1)
            return float(vals[0]) if single else vals
        self._require_nonempty("support")
        if self._vertices is None and self.dim <= 3 and self.is_bounded():
            try:
                self.vertices()
            except SetError:  # flat polytope given by inequalities: use LPs
                pass
        if self._vertices is not None:
            vals = np.max(D @ self._vertices.T, axis=1)
        elif self.n_constraints == 0:
            vals = np.where(np.any(D != 0, axis=1), np.inf, 0.0)
        else:
            vals = _support_lp(self._H, self._h, D)
        return float(vals[0]) if single else vals

    def contains(self, x: ArrayLike, tol: float = 1e-9) -> Any:
        """Membership :math:`H x \\le h + tol`; ``x`` ``(n,)`` -> bool, ``(k, n)`` -> ``(k,)``."""
        X, single = self._points("x", x)
        if self.n_constraints == 0:
            ok = np.ones(X.shape[0], dtype=bool)
        else:
            ok = np.all(X @ self._H.T <= self._h + tol, axis=1)
        return bool(ok[0]) if single else ok

    def chebyshev_center(self) -> tuple[FloatArray, float]:
        """Centre and radius of the largest Euclidean ball inside the polytope.

        Solves :math:`\\max r` s.t. :math:`H_i x + r \\|H_i\\|_2 \\le h_i`, :math:`r \\ge 0`.

        Raises
        ------
        SetError
            If the polytope is empty, or if the radius is unbounded (e.g. a half-space).
        """
        if self._cheb is None:
            self._require_nonempty("chebyshev_center")
            if self.n_constraints == 0:
                raise SetError("chebyshev_center: the polytope contains balls of any radius")
            n = self.dim
            norms = np.linalg.norm(self._H, axis=1)
            A = np.hstack([self._H, norms[:, None]])
            c = np.zeros(n + 1)
            c[-1] = -1.0
            bounds = [(None, None)] * n + [(0, None)]
            res = _linprog(c, A, np.asarray(self._h), bounds=bounds)
            if res.status == 3:
                raise SetError("chebyshev_center: the polytope contains balls of any radius")
            if res.status != 0:
                raise SetError(f"chebyshev_center: LP failed ({res.message})")
            self._cheb = (res.x[:n].copy(), float(max(res.x[n], 0.0)))
        return self._cheb[0].copy(), self._cheb[1]

    def interior_point(self) -> FloatArray:
        """A point of the polytope as deep inside as possible (the Chebyshev centre)."""
        return self.chebyshev_center()[0]

    def remove_redundant(self, tol: float = 1e-9) -> Polytope:
        """Equivalent polytope without redundant inequalities.

        Rows are normalized to unit norm and exact duplicates merged; then row ``i`` is
        redundant if :math:`\\max\\{H_i x : H_j x \\le h_j,\\ j \\ne i \\text{ kept},\\
        H_i x \\le h_i + 1\\} \\le h_i + tol` (one HiGHS LP per row, rows dropped as found).

        Raises
        ------
        SetError
            If the polytope is empty.
        """
        self._require_nonempty("remove_redundant")
        if self._from_vertices:
            return self
        H, h = _dedupe_rows(np.asarray(self._H), np.asarray(self._h))
        m = H.shape[0]
        keep = np.ones(m, dtype=bool)
        for i in range(m):
            keep[i] = False
            A = H[keep]
            b = h[keep]
            A = np.vstack([A, H[i : i + 1]])
            b = np.append(b, h[i] + 1.0)
            res = _linprog(-H[i], A, b)
            if res.status != 0:  # pragma: no cover
                raise SetError(f"remove_redundant: LP failed ({res.message})")
            if -res.fun > h[i] + tol * max(1.0, abs(h[i])):
                keep[i] = True
        P = Polytope(H[keep], h[keep])
        P._empty, P._bounded, P._vertices = self._empty, self._bounded, self._vertices
        return P

    # ------------------------------------------------------------------ vertex-based queries
    def vertices(self) -> FloatArray:
        """Vertices, shape ``(k, n)``; in 2-D in counter-clockwise order.

        Computed by qhull's half-space intersection around the Chebyshev centre, then pruned
        with a convex hull; cached.

        Raises
        ------
        SetError
            If the polytope is empty, unbounded, or (when built from an H-representation) not
            full-dimensional.
        """
        if self._vertices is None:
            self._require_bounded("vertices")
            n = self.dim
            if n == 1:
                vals = _support_lp(
                    np.asarray(self._H), np.asarray(self._h), np.array([[-1.0], [1.0]])
                )
                lo, hi = -vals[0], vals[1]
                V = np.array([[lo], [hi]]) if hi > lo else np.array([[lo]])
            else:
                center, radius = self.chebyshev_center()
                scale = max(1.0, float(np.max(np.abs(center))))
                if radius <= 1e-9 * scale:
                    raise SetError(
                        "vertices: the polytope is not full-dimensional (Chebyshev radius "
                        f"{radius:.3g}); build it with Polytope.from_vertices instead"
                    )
                H, h = _dedupe_rows(np.asarray(self._H), np.asarray(self._h))
                hs = HalfspaceIntersection(np.hstack([H, -h[:, None]]), center)
                pts = hs.intersections
                pts = pts[np.all(np.isfinite(pts), axis=1)]
                hull = ConvexHull(pts)
                V = pts[hull.vertices]
            V.setflags(write=False)
            self._vertices = V
        return self._vertices.copy()

    def volume(self) -> float:
        """Lebesgue measure (length / area / volume); 0 for empty or flat polytopes.

        Raises
        ------
        SetError
            If the polytope is unbounded.
        """
        if self.is_empty():
            return 0.0
        self._require_bounded("volume")
        if self.dim == 1:
            V = self.vertices()
            return float(V.max() - V.min())
        try:
            V = self.vertices()
        except SetError:
            return 0.0  # not full-dimensional
        if V.shape[0] <= self.dim:
            return 0.0
        Y = V - V.mean(axis=0)
        if np.linalg.matrix_rank(Y, tol=1e-10 * max(1.0, float(np.abs(V).max()))) < self.dim:
            return 0.0
        return float(ConvexHull(V).volume)

    # ------------------------------------------------------------------ set operations
    def affine_map(self, M: ArrayLike, t: ArrayLike | None = None) -> Polytope:
        """Image :math:`\\{M x + t : x \\in P\\}`, ``M`` of shape ``(p, n)``.

        For square invertible ``M``: :math:`\\{y : H M^{-1} y \\le h + H M^{-1} t\\}`
        (no vertices, works for unbounded polytopes). Otherwise the hull of the mapped
        vertices (requires a bounded polytope).
        """
        Mm = as_matrix("M", M, (None, self.dim))
        p = Mm.shape[0]
        tv = np.zeros(p) if t is None else as_vector("t", t, p)
        if p == self.dim and np.linalg.cond(Mm) < 1e12:
            Minv = np.linalg.inv(Mm)
            HM = self._H @ Minv
            P = Polytope(HM, self._h + HM @ tv)
            P._empty, P._bounded = self._empty, self._bounded
            if self._box is not None and np.count_nonzero(Mm - np.diag(np.diag(Mm))) == 0:
                a, b = np.diag(Mm) * self._box[0] + tv, np.diag(Mm) * self._box[1] + tv
                P._box = (np.minimum(a, b), np.maximum(a, b))
            V = self._vertices
            if V is None and self._box is not None and self.dim <= 10:
                # Box corners: the image's support then stays exact even when M is badly
                # conditioned (e.g. A_K^N W, a thin sliver whose H-rep defeats LP solvers).
                lo, hi = self._box
                corners = np.array(np.meshgrid(*[[0, 1]] * self.dim, indexing="ij"))
                corners = corners.reshape(self.dim, -1).T
                V = lo + corners * (hi - lo)
            if V is not None:
                P._vertices = V @ Mm.T + tv
                P._vertices.setflags(write=False)
                P._from_vertices = self._from_vertices
            return P
        self._require_bounded("affine_map with a non-invertible M")
        return Polytope.from_vertices(self.vertices() @ Mm.T + tv)

    def linear_map(self, M: ArrayLike) -> Polytope:
        """Image :math:`M P = \\{M x : x \\in P\\}`."""
        return self.affine_map(M)

    def translate(self, t: ArrayLike) -> Polytope:
        """Translate: :math:`P + t = \\{x : H x \\le h + H t\\}`."""
        return self.affine_map(np.eye(self.dim), as_vector("t", t, self.dim))

    def scale(self, a: float) -> Polytope:
        """Scaled set :math:`a P = \\{a x : x \\in P\\}` for a real scalar ``a``."""
        a = float(a)
        if not np.isfinite(a):
            raise ValidationError(f"a must be finite, got {a!r}")
        if a == 0.0:
            self._require_nonempty("scale")
            return Polytope.from_vertices(np.zeros((1, self.dim)))
        return self.affine_map(a * np.eye(self.dim))

    def intersect(self, other: Polytope) -> Polytope:
        """Intersection :math:`P \\cap Q` (stacked inequalities; may be empty)."""
        if not isinstance(other, Polytope):
            raise SetError(f"other must be a Polytope, got {type(other).__name__}")
        _check_same_dim("other", self, other)
        return Polytope(np.vstack([self._H, other.H]), np.concatenate([self._h, other.h]))

    def minkowski_sum(self, other: Polytope) -> Polytope:
        """Minkowski sum :math:`P \\oplus Q = \\{p + q\\}` (exact; vertices of both + qhull).

        Both polytopes must be bounded and nonempty. For tightening use support functions
        instead: :math:`h_{P \\oplus Q} = h_P + h_Q`.
        """
        if not isinstance(other, Polytope):
            raise SetError(
                f"minkowski_sum of a Polytope and a {type(other).__name__} is not a polytope; "
                "use support functions (h_P + h_S) instead"
            )
        _check_same_dim("other", self, other)
        self._require_bounded("minkowski_sum")
        other._require_bounded("minkowski_sum (other)")
        V1, V2 = self.vertices(), other.vertices()
        S = (V1[:, None, :] + V2[None, :, :]).reshape(-1, self.dim)
        return Polytope.from_vertices(S)

    def pontryagin_difference(self, S: ConvexSet) -> Polytope:
        """Pontryagin difference :math:`P \\ominus S = \\{x : x + S \\subseteq P\\}`.

        Exact for any convex set ``S`` with a support function:
        :math:`P \\ominus S = \\{x : H_i x \\le h_i - h_S(H_i^\\top)\\}`. The result may be
        empty (check :meth:`is_empty`).

        Raises
        ------
        SetError
            If ``S`` is unbounded in a direction ``H_i`` (then :math:`P \\ominus S` is empty or
            not representable with these rows) or ``S`` is empty.
        """
        if isinstance(S, np.ndarray | list | tuple):
            return self.translate(-as_vector("S", S, self.dim))
        if not isinstance(S, ConvexSet):
            raise SetError(f"S must be a ConvexSet, got {type(S).__name__}")
        _check_same_dim("S", self, S)
        if self.n_constraints == 0:
            return Polytope(self._H, self._h)
        hS = np.atleast_1d(S.support(self._H))
        if not np.all(np.isfinite(hS)):
            raise SetError("pontryagin_difference: S is unbounded along a row of H")
        return Polytope(self._H, self._h - hS)

    def is_subset_of(self, other: ConvexSet, tol: float = 1e-8) -> bool:
        """Containment :math:`P \\subseteq Q`.

        For a polytope ``Q = {G x <= g}``: :math:`h_P(G_j^\\top) \\le g_j` for all ``j``. For
        any other convex ``Q``: every vertex of ``P`` lies in ``Q`` (``P`` bounded).
        """
        _check_same_dim("other", self, other)
        if self.is_empty():
            return True
        if isinstance(other, Polytope):
            if other.n_constraints == 0:
                return True
            hs = np.atleast_1d(self.support(other.H))
            return bool(np.all(hs <= other.h + tol * np.maximum(1.0, np.abs(other.h))))
        self._require_bounded("is_subset_of")
        return bool(np.all(other.contains(self.vertices(), tol=tol)))

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw a 2-D polytope (see :func:`robmpc.plotting.plot_polytope`)."""
        from robmpc.plotting import plot_polytope  # lazy: plotting needs matplotlib (optional)

        return plot_polytope(self, ax=ax, **kwargs)

    # ------------------------------------------------------------------ operators
    def __add__(self, other: object) -> Polytope:
        if isinstance(other, Polytope):
            return self.minkowski_sum(other)
        if isinstance(other, np.ndarray | list | tuple):
            return self.translate(np.asarray(other, dtype=float))
        return NotImplemented

    __radd__ = __add__

    def __sub__(self, other: object) -> Polytope:
        if isinstance(other, ConvexSet):
            return self.pontryagin_difference(other)
        if isinstance(other, np.ndarray | list | tuple):
            return self.translate(-as_vector("other", other, self.dim))
        return NotImplemented

    def __rmatmul__(self, M: object) -> Polytope:
        return self.linear_map(np.asarray(M, dtype=float))

    def __mul__(self, a: object) -> Polytope:
        if isinstance(a, int | float | np.floating | np.integer):
            return self.scale(float(a))
        return NotImplemented

    __rmul__ = __mul__

    def __and__(self, other: object) -> Polytope:
        if isinstance(other, Polytope):
            return self.intersect(other)
        return NotImplemented


def _check_same_dim(name: str, a: ConvexSet, b: ConvexSet) -> None:
    if not isinstance(b, ConvexSet):
        raise SetError(f"{name} must be a ConvexSet, got {type(b).__name__}")
    if a.dim != b.dim:
        raise DimensionError(f"{name} has dimension {b.dim}, expected {a.dim}")
