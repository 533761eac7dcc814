"""Feasible regions of MPC controllers: the initial states from which their problem is feasible.

Every linear robmpc controller transcribes its (tightened) OCP into a QP whose constraints are
affine in the measured state ``x`` (:mod:`robmpc.transcribe`):

.. math:: l_0 + L_x x \\le A z \\le u_0 + L_x x ,

so the feasible region is the projection onto ``x`` of the polyhedron

.. math:: \\mathcal P = \\{(x, z) : l_0 \\le A z - L_x x \\le u_0\\},
   \\qquad \\mathcal X_N = \\{x : \\exists z,\\ (x, z) \\in \\mathcal P\\}.

It is convex. Two independent ways to compute it in a 2-D plane ``x = c + S y``
(``S`` (nx, 2); the whole state space when ``nx = 2``):

``method="projection"`` (exact)
    The support function of the projection is an LP over ``(y, z)``:
    :math:`h(d) = \\max\\{d^\\top y : (c + S y, z) \\in \\mathcal P\\}` (HiGHS). The polygon is
    found by the *convex-hull method* of projection (Lassez & Lassez 1992, the 2-D case of
    Kamenev's / "equality set" projections): start from the support points of a few
    directions; for every edge of their convex hull ask the support in the edge's outward
    normal; a support value on the edge (within ``tol``) proves the edge is a facet of the
    projection, otherwise the new support point is a new vertex. It stops when every edge is
    proved, i.e. when the inner polygon (hull of support points, inside the region) and the
    outer polygon (intersection of all support half-planes, containing the region) agree. The
    result reports both areas (``area_bounds``), so the error is stated, not assumed; the
    number of LPs is about twice the number of vertices.

``method="rays"``
    Bisection along rays from an interior point, each test a feasibility problem solved by a
    backend of :mod:`robmpc.backends` (the controller's own QP data with the new ``x``; the
    status decides). Rays are refined adaptively where the boundary turns. The polygon through
    the boundary points is inside the region (convexity), so its area is a lower bound; the
    remaining error is the area between consecutive rays, reported as ``error_bound``.

Higher dimensions: :func:`feasible_region` on a 2-D slice (``plane=``), or
:func:`feasible_volume`, a Monte Carlo estimate of the volume fraction of a box (with its
standard error).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import (
    DimensionError,
    OptionError,
    RobMPCError,
    SetError,
    SolveError,
    ValidationError,
)

__all__ = [
    "FeasibilitySet",
    "FeasibleRegion",
    "VolumeEstimate",
    "controller_feasibility",
    "feasibility_set",
    "feasible_region",
    "feasible_volume",
    "is_feasible",
    "polygon_area",
]

FloatArray = NDArray[np.float64]
Method = Literal["projection", "rays"]

_LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


def polygon_area(vertices: ArrayLike) -> float:
    """Area of a simple polygon with vertices in boundary order (shoelace formula)."""
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2:
        raise DimensionError(f"vertices must have shape (k, 2), got {V.shape}")
    if V.shape[0] < 3:
        return 0.0
    x, y = V[:, 0], V[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _hull_ccw(points: FloatArray, tol: float) -> NDArray[np.int64]:
    """Indices of the convex hull vertices of 2-D points, counter-clockwise (monotone chain)."""
    order = np.lexsort((points[:, 1], points[:, 0]))

    def cross(o: FloatArray, a: FloatArray, b: FloatArray) -> float:
        return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))

    lower: list[int] = []
    for i in order:
        while len(lower) >= 2 and cross(points[lower[-2]], points[lower[-1]], points[i]) <= tol:
            lower.pop()
        lower.append(int(i))
    upper: list[int] = []
    for i in order[::-1]:
        while len(upper) >= 2 and cross(points[upper[-2]], points[upper[-1]], points[i]) <= tol:
            upper.pop()
        upper.append(int(i))
    hull = lower[:-1] + upper[:-1]
    return np.asarray(hull if hull else [int(order[0])], dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# the polyhedron {(x, z) : l0 <= A z - L_x x <= u0}
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class FeasibilitySet:
    """The constraint set of a controller's problem in ``(x, z)`` form.

    ``{(x, z) : l0 <= A z - L_x x <= u0}`` with ``x`` the measured state (``nx``) and ``z``
    the decision vector (``n``). Built from a transcription by :func:`feasibility_set`.

    Attributes
    ----------
    A : scipy.sparse.csr_matrix
        ``(m, n)`` constraint matrix of the QP.
    L_x : scipy.sparse.csr_matrix
        ``(m, nx)``: ``l = l0 + L_x x``, ``u = u0 + L_x x``.
    l0, u0 : ndarray
        ``(m,)`` constant parts (``±inf`` allowed).
    transcription : Transcription or None
        Where the data came from (used for backend feasibility problems).
    """

    A: sp.csr_matrix
    L_x: sp.csr_matrix
    l0: FloatArray
    u0: FloatArray
    transcription: Any = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def nx(self) -> int:
        """State dimension."""
        return int(self.L_x.shape[1])

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.A.shape[1])

    def lp_rows(
        self, origin: FloatArray, basis: FloatArray
    ) -> tuple[sp.csr_matrix, FloatArray, sp.csr_matrix | None, FloatArray | None]:
        """Rows over ``(y, z)`` with ``x = origin + basis @ y``: ``(A_ub, b_ub, A_eq, b_eq)``."""
        LS = sp.csr_matrix(self.L_x @ basis)
        Lc = self.L_x @ origin
        M = sp.hstack([-LS, self.A], format="csr")  # M (y, z) = A z - L_x S y
        lo = self.l0 + Lc
        hi = self.u0 + Lc
        eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) <= 1e-12 * (1 + np.abs(hi)))
        up = np.isfinite(hi) & ~eq
        low = np.isfinite(lo) & ~eq
        A_ub = sp.vstack([M[np.flatnonzero(up)], -M[np.flatnonzero(low)]], format="csr")
        b_ub = np.concatenate([hi[up], -lo[low]])
        if np.any(eq):
            return A_ub, b_ub, M[np.flatnonzero(eq)], hi[eq]
        return A_ub, b_ub, None, None

    def contains(self, x: ArrayLike) -> bool:
        """Exact test (LP by HiGHS): is there a ``z`` with ``(x, z)`` feasible?

        With ``highspy`` installed one HiGHS model is kept on this object and only its row
        bounds change between calls (a warm-started dual simplex); otherwise each call is a
        :func:`scipy.optimize.linprog` solve.
        """
        xv = as_vector("x", x, self.nx)
        lo = self.l0 + self.L_x @ xv
        hi = self.u0 + self.L_x @ xv
        h = self._highs_rows()
        if h is not None:
            highspy, model = h
            inf = highspy.kHighsInf
            m = lo.size
            model.changeRowsBounds(
                m,
                np.arange(m, dtype=np.int32),
                np.where(np.isfinite(lo), lo, -inf),
                np.where(np.isfinite(hi), hi, inf),
            )
            model.run()
            st = model.getModelStatus()
            if st == highspy.HighsModelStatus.kOptimal:
                return True
            if st == highspy.HighsModelStatus.kInfeasible:
                return False
            # anything else: fall through to a fresh linprog solve
        eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) <= 1e-12 * (1 + np.abs(hi)))
        up = np.isfinite(hi) & ~eq
        low = np.isfinite(lo) & ~eq
        A_ub = sp.vstack([self.A[np.flatnonzero(up)], -self.A[np.flatnonzero(low)]], format="csr")
        b_ub = np.concatenate([hi[up], -lo[low]])
        res = linprog(
            np.zeros(self.n),
            A_ub=A_ub,
            b_ub=b_ub,
            A_eq=self.A[np.flatnonzero(eq)] if np.any(eq) else None,
            b_eq=hi[eq] if np.any(eq) else None,
            bounds=(None, None),
            method="highs",
            options=_LP_OPTIONS,
        )
        return bool(res.status == 0)

    def _highs_rows(self) -> tuple[Any, Any] | None:
        """(highspy, model over z with rows A z) kept in the cache; None without highspy."""
        if "highs" in self._cache:
            return self._cache["highs"]  # type: ignore[no-any-return]
        try:
            import highspy
        except ImportError:  # pragma: no cover - highspy is in the solvers extra
            self._cache["highs"] = None
            return None
        M = sp.csc_matrix(self.A)
        M.sort_indices()
        inf = highspy.kHighsInf
        model = _new_highs(highspy)
        for k, v in _LP_OPTIONS.items():
            model.setOptionValue(k, v)
        lp = highspy.HighsLp()
        lp.num_col_ = self.n
        lp.num_row_ = int(M.shape[0])
        lp.col_cost_ = np.zeros(self.n)
        lp.col_lower_ = np.full(self.n, -inf)
        lp.col_upper_ = np.full(self.n, inf)
        lp.row_lower_ = np.full(M.shape[0], -inf)
        lp.row_upper_ = np.full(M.shape[0], inf)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = M.indptr.astype(np.int32)
        lp.a_matrix_.index_ = M.indices.astype(np.int32)
        lp.a_matrix_.value_ = M.data.astype(float)
        model.passModel(lp)
        self._cache["highs"] = (highspy, model)
        return self._cache["highs"]  # type: ignore[no-any-return]


def _transcription_of(obj: Any) -> Any:
    from robmpc.ocp import OCP
    from robmpc.transcribe import Transcription, transcribe

    if isinstance(obj, Transcription):
        return obj
    if isinstance(obj, OCP):
        return transcribe(obj, "sparse")
    tr = getattr(obj, "transcription", None)
    if isinstance(tr, Transcription):
        return tr
    raise ValidationError(
        f"expected a controller with a .transcription (MPC, ConstraintTighteningMPC, TubeMPC), "
        f"a robmpc.Transcription or a robmpc.OCP, got {type(obj).__name__}"
    )


def feasibility_set(obj: Any) -> FeasibilitySet:
    """The ``(x, z)`` constraint set of a controller, transcription or OCP.

    Parameters
    ----------
    obj : controller, Transcription or OCP
        A linear controller (its tightened problem, ``controller.transcription``), a
        :class:`robmpc.Transcription`, or an :class:`robmpc.OCP` (transcribed sparsely).
    """
    tr = _transcription_of(obj)
    return FeasibilitySet(
        A=sp.csr_matrix(tr.A),
        L_x=sp.csr_matrix(tr.L_x),
        l0=np.asarray(tr.l0, dtype=float),
        u0=np.asarray(tr.u0, dtype=float),
        transcription=tr,
    )


# ---------------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class FeasibleRegion:
    """A 2-D feasible region (or a 2-D slice ``x = origin + basis @ y`` of one).

    Attributes
    ----------
    vertices : (k, 2) ndarray
        Boundary polygon in plane coordinates ``y``, counter-clockwise (the exact vertices for
        ``method="projection"``, the ray boundary points for ``method="rays"``).
    area : float
        Area of the polygon (in ``y`` coordinates).
    method : str
        ``"projection"`` or ``"rays"``.
    area_bounds : (float, float)
        Proven ``(lower, upper)`` bounds on the true area (projection: inner and outer
        polygon; rays: polygon area and polygon plus the sectors between rays).
    error_bound : float
        ``area_bounds[1] - area_bounds[0]``.
    n_problems : int
        LPs (projection) or feasibility problems (rays) solved.
    origin : (nx,) ndarray
    basis : (nx, 2) ndarray
    info : dict
        Method details: ``"rays"``, ``"center"``, ``"uncertain"`` (tests that gave no
        answer: a status that was neither success nor infeasibility, or a solve or controller
        step that raised; each counts as infeasible), ``"failures"`` (the first few of those
        that raised, as ``(x, message)``), ``"solver"``.
    """

    vertices: FloatArray
    area: float
    method: str
    area_bounds: tuple[float, float]
    error_bound: float
    n_problems: int
    origin: FloatArray
    basis: FloatArray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def is_empty(self) -> bool:
        """True when no initial state in the plane is feasible."""
        return self.vertices.shape[0] == 0

    @property
    def states(self) -> FloatArray:
        """Boundary vertices as states ``origin + basis @ y``, shape ``(k, nx)``."""
        return self.origin[None, :] + self.vertices @ self.basis.T

    def contains(self, y: ArrayLike, tol: float = 1e-9) -> Any:
        """Are point(s) ``y`` (plane coordinates) in the polygon? (2,) -> bool, (k, 2) -> array."""
        Y = np.atleast_2d(np.asarray(y, dtype=float))
        V = self.vertices
        if V.shape[0] < 3:
            out = np.zeros(Y.shape[0], dtype=bool)
        else:
            E = np.roll(V, -1, axis=0) - V
            cross = E[None, :, 0] * (Y[:, None, 1] - V[None, :, 1]) - E[None, :, 1] * (
                Y[:, None, 0] - V[None, :, 0]
            )
            scale = np.linalg.norm(E, axis=1)[None, :]
            out = np.all(cross >= -tol * np.maximum(scale, 1.0), axis=1)
        return bool(out[0]) if np.ndim(y) == 1 else out

    def to_polytope(self) -> Any:
        """The polygon as a :class:`robmpc.Polytope` (plane coordinates)."""
        from robmpc.sets import Polytope

        return Polytope.from_vertices(self.vertices)

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw the polygon (:func:`robmpc.plotting.plot_polygon`); returns the axes."""
        from robmpc.plotting import plot_polygon

        if self.is_empty:
            from robmpc.plotting import _axes

            return _axes(ax)
        return plot_polygon(self.vertices, ax=ax, **kwargs)

    def __repr__(self) -> str:
        return (
            f"FeasibleRegion(method={self.method!r}, area={self.area:.6g}, "
            f"vertices={self.vertices.shape[0]}, error_bound={self.error_bound:.2g}, "
            f"n_problems={self.n_problems})"
        )


def _plane(nx: int, plane: tuple[ArrayLike, ArrayLike] | None) -> tuple[FloatArray, FloatArray]:
    if plane is None:
        if nx != 2:
            raise DimensionError(
                f"the state has dimension {nx}; pass plane=(origin (nx,), basis (nx, 2)) for a "
                "2-D slice, or use feasible_volume() for a sampled volume estimate"
            )
        return np.zeros(2), np.eye(2)
    origin, basis = plane
    c = as_vector("plane origin", origin, nx)
    S = as_matrix("plane basis", basis, (nx, 2))
    if np.linalg.matrix_rank(S) < 2:
        raise ValidationError("plane basis must have two linearly independent columns")
    return c, S


def _bounds_rows(
    bounds: Any, origin: FloatArray, basis: FloatArray, nx: int
) -> tuple[FloatArray, FloatArray] | None:
    """Rows ``Hb (origin + S y) <= hb`` of an optional state box/polytope, in y."""
    if bounds is None:
        return None
    if hasattr(bounds, "H") and hasattr(bounds, "h"):
        H = as_matrix("bounds.H", bounds.H, (None, nx))
        h = as_vector("bounds.h", bounds.h, H.shape[0], allow_inf=True)
    else:
        try:
            lb, ub = bounds
        except (TypeError, ValueError) as exc:
            raise DimensionError(
                "bounds must be a Polytope or a pair (lb, ub) of (nx,) vectors or scalars, "
                f"got {type(bounds).__name__}"
                + (f" of shape {np.shape(bounds)}" if hasattr(bounds, "shape") else "")
            ) from exc
        lo = as_vector("bounds lower", lb, nx, allow_inf=True, allow_scalar=True)
        hi = as_vector("bounds upper", ub, nx, allow_inf=True, allow_scalar=True)
        H = np.vstack([np.eye(nx), -np.eye(nx)])
        h = np.concatenate([hi, -lo])
    keep = np.isfinite(h)
    H, h = H[keep], h[keep]
    return H @ basis, h - H @ origin


# ---------------------------------------------------------------------------------------------
# exact projection by support LPs
# ---------------------------------------------------------------------------------------------
def _new_highs(highspy: Any) -> Any:
    """A silent ``highspy.Highs()`` (its constructor prints a banner to the C-level stdout)."""
    import os
    import sys

    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        h = highspy.Highs()
    else:
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
    h.setOptionValue("output_flag", False)
    return h


class _SupportOracle:
    """``max d^T y`` over ``(y, z)`` feasible, by HiGHS.

    With ``highspy`` installed, one HiGHS model is kept and only its objective changes between
    directions (warm-started simplex, ~10x faster than :func:`scipy.optimize.linprog` here);
    otherwise each direction is one ``linprog(method="highs")`` call.
    """

    def __init__(
        self, fs: FeasibilitySet, origin: FloatArray, basis: FloatArray, extra: Any
    ) -> None:
        A_ub, b_ub, A_eq, b_eq = fs.lp_rows(origin, basis)
        if extra is not None:
            Hy, hy = extra
            E = sp.hstack([sp.csr_matrix(Hy), sp.csr_matrix((Hy.shape[0], fs.n))], format="csr")
            A_ub = sp.vstack([A_ub, E], format="csr")
            b_ub = np.concatenate([b_ub, hy])
        self.A_ub, self.b_ub, self.A_eq, self.b_eq = A_ub, b_ub, A_eq, b_eq
        self.nvar = 2 + fs.n
        self.count = 0
        self._highs = self._setup_highs()

    def _setup_highs(self) -> Any:
        try:
            import highspy
        except ImportError:  # pragma: no cover - highspy is in the solvers extra
            return None
        rows = [self.A_ub] if self.A_eq is None else [self.A_ub, self.A_eq]
        M = sp.vstack(rows, format="csc")
        M.sort_indices()
        inf = highspy.kHighsInf
        lo = np.concatenate(
            [np.full(self.A_ub.shape[0], -inf)] + ([] if self.b_eq is None else [self.b_eq])
        )
        hi = np.concatenate([self.b_ub] + ([] if self.b_eq is None else [self.b_eq]))
        h = _new_highs(highspy)
        for k, v in _LP_OPTIONS.items():
            h.setOptionValue(k, v)
        lp = highspy.HighsLp()
        lp.num_col_ = self.nvar
        lp.num_row_ = int(M.shape[0])
        lp.col_cost_ = np.zeros(self.nvar)
        lp.col_lower_ = np.full(self.nvar, -inf)
        lp.col_upper_ = np.full(self.nvar, inf)
        lp.row_lower_ = lo
        lp.row_upper_ = hi
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = M.indptr.astype(np.int32)
        lp.a_matrix_.index_ = M.indices.astype(np.int32)
        lp.a_matrix_.value_ = M.data.astype(float)
        h.passModel(lp)
        self._status = highspy.HighsModelStatus
        return h

    def _linprog(self, c: FloatArray) -> tuple[int, FloatArray | None]:
        res = linprog(
            c,
            A_ub=self.A_ub,
            b_ub=self.b_ub,
            A_eq=self.A_eq,
            b_eq=self.b_eq,
            bounds=(None, None),
            method="highs",
            options=_LP_OPTIONS,
        )
        if res.status == 0:
            return 0, np.asarray(res.x[:2], dtype=float)
        return int(res.status), None  # 2 infeasible, 3 unbounded

    def __call__(self, d: FloatArray) -> tuple[int, FloatArray | None]:
        c = np.zeros(self.nvar)
        c[:2] = -d
        self.count += 1
        h = self._highs
        if h is None:
            return self._linprog(c)
        h.changeColsCost(2, np.array([0, 1], dtype=np.int32), c[:2])
        h.run()
        st = h.getModelStatus()
        if st == self._status.kOptimal:
            return 0, np.asarray(h.getSolution().col_value[:2], dtype=float)
        if st == self._status.kInfeasible:
            return 2, None
        if st == self._status.kUnbounded:
            return 3, None
        return self._linprog(c)  # ambiguous status: ask linprog (fresh solve)


def _halfplane_polygon(normals: FloatArray, values: FloatArray) -> FloatArray:
    """Vertices of ``{y : n_i^T y <= v_i}`` (counter-clockwise) by clipping a bounding box.

    Sutherland-Hodgman clipping, one half-plane at a time; it never needs a vertex enumeration,
    so a strip of zero width or a single point comes out as a polygon of (near) zero area
    instead of an error. The box is the one of the directions ``±e1, ±e2``, which are among
    the first support directions of :func:`_project`.
    """
    box = []
    for ax, sign in ((0, 1.0), (1, 1.0), (0, -1.0), (1, -1.0)):
        d = np.zeros(2)
        d[ax] = sign
        hits = np.flatnonzero(np.all(np.abs(normals - d) <= 1e-12, axis=1))
        box.append(sign * float(np.min(values[hits])))
    x1, y1, x0, y0 = box
    poly = [np.array(v, dtype=float) for v in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    for n, v in zip(normals, values):
        if not poly:
            break
        out: list[FloatArray] = []
        k = len(poly)
        for i in range(k):
            p, q = poly[i], poly[(i + 1) % k]
            fp, fq = float(n @ p) - v, float(n @ q) - v
            if fp <= 0:
                out.append(p)
            if fp * fq < 0:  # the edge crosses the line n^T y = v
                out.append(p + (fp / (fp - fq)) * (q - p))
        poly = out
    return np.array(poly).reshape(-1, 2)


def _project(
    oracle: _SupportOracle, tol: float, max_lps: int
) -> tuple[FloatArray, tuple[float, float], int]:
    """Convex-hull projection: vertices, ``(inner, outer)`` areas, number of LPs.

    Every edge of the hull of the support points found so far is proved (or refuted) by one LP
    in its outward normal. A hull of two points is a segment with two edges, ``a -> b`` and
    ``b -> a``, whose normals are opposite: a region is reported flat only after the LPs in
    both normal directions found no point off the segment. (Eight support points that fall on
    the same two vertices of a long thin region say nothing about its width.) A hull of one
    point is proved by the first eight directions themselves: they span the plane positively,
    so their half-planes meet in that point.
    """
    angles = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    pts: list[FloatArray] = []
    normals: list[FloatArray] = []
    values: list[float] = []
    for a in angles:
        d = np.array([math.cos(a), math.sin(a)])
        st, p = oracle(d)
        if st == 2:
            return np.zeros((0, 2)), (0.0, 0.0), oracle.count
        if st == 3:
            raise SetError(
                f"the feasible region is unbounded in direction {np.round(d, 3)}; pass bounds= "
                "(a state box or polytope) to intersect it with"
            )
        if p is None:
            raise SetError(f"support LP failed with HiGHS status {st}")
        pts.append(p)
        normals.append(d)
        values.append(float(d @ p))
    P = np.array(pts)
    scale = max(1.0, float(np.max(np.abs(P))))
    confirmed: set[tuple[int, int]] = set()
    while True:
        hull = _hull_ccw(P, tol * scale * scale * 1e-3)
        if hull.size < 2:  # one point, proved by the positively spanning first directions
            break
        new_any = False
        for i in range(hull.size):
            a, b = int(hull[i]), int(hull[(i + 1) % hull.size])
            if (a, b) in confirmed:
                continue
            e = P[b] - P[a]
            n = np.array([e[1], -e[0]])
            nn = float(np.linalg.norm(n))
            if nn <= 1e-14 * scale:
                confirmed.add((a, b))
                continue
            n /= nn
            if oracle.count >= max_lps:
                raise SetError(f"projection did not converge within max_lps={max_lps} support LPs")
            st, p = oracle(n)
            if p is None:
                raise SetError(f"support LP failed with HiGHS status {st}")
            h = float(n @ p)
            normals.append(n)
            values.append(h)
            if h > float(n @ P[a]) + tol * scale:
                P = np.vstack([P, p])
                new_any = True
            else:
                confirmed.add((a, b))
        if not new_any:
            break
    hull = _hull_ccw(P, tol * scale * scale * 1e-3)
    V = P[hull]
    inner = polygon_area(V)
    outer = polygon_area(_halfplane_polygon(np.array(normals), np.array(values)))
    return V, (inner, max(outer, inner)), oracle.count


# ---------------------------------------------------------------------------------------------
# ray bisection with backend feasibility problems
# ---------------------------------------------------------------------------------------------
_STEP_FAILURES = (RobMPCError, ArithmeticError, np.linalg.LinAlgError)
"""Exceptions a feasibility test counts as "no answer" (robmpc's own and numerical ones)."""


def _record_failure(oracle: Any, x: FloatArray, exc: BaseException) -> None:
    """Count a test that gave no answer; keep the first few as ``(x, message)``."""
    oracle.uncertain += 1
    if len(oracle.failures) < 5:
        oracle.failures.append((np.array(x, dtype=float), f"{type(exc).__name__}: {exc}"))


class _FeasibilityOracle:
    """Feasibility of ``x`` by solving the controller's QP with a robmpc backend."""

    def __init__(self, fs: FeasibilitySet, solver: str, preset: str | None) -> None:
        from robmpc.backends import Solver

        tr = fs.transcription
        if tr is None:
            raise ValidationError("method='rays' needs a FeasibilitySet built from a transcription")
        self.tr = tr
        nx = fs.nx
        self.solver = Solver(tr.qp(np.zeros(nx)), solver, preset=preset)
        self.name = solver
        self.count = 0
        self.uncertain = 0
        self.failures: list[tuple[FloatArray, str]] = []

    def __call__(self, x: FloatArray) -> bool:
        self.count += 1
        try:
            q, l, u = self.tr.vectors(x, check=False)
            sol = self.solver.solve(q=q, l=l, u=u, warm_start=False)
        except _STEP_FAILURES as exc:  # a backend that raised: not a proof of infeasibility
            _record_failure(self, x, exc)
            return False
        if sol.status.is_success:
            return True
        if not sol.status.is_infeasible:
            self.uncertain += 1
        return False


def _center_message(c: FloatArray, feas: Any) -> str:
    """Why the ray center was rejected (with the failure, when the test raised)."""
    msg = f"the ray center {c} is not feasible; pass center= inside the region"
    if feas.failures:
        msg += f" (the feasibility test at the center failed: {feas.failures[-1][1]})"
    return msg


def _ray_boundary(
    feasible: Any,
    c: FloatArray,
    d: FloatArray,
    t_cap: float,
    t0: float,
    tol: float,
) -> float:
    """Largest ``t`` (within ``tol``) with ``c + t d`` feasible, ``t <= t_cap``."""
    lo, hi = 0.0, min(t0, t_cap)
    while feasible(c + hi * d):
        lo = hi
        if hi >= t_cap:
            return t_cap
        hi = min(2.0 * hi, t_cap)
        if hi > 1e8:
            raise SetError(
                f"the feasible region seems unbounded along {np.round(d, 3)}; pass bounds="
            )
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if feasible(c + mid * d):
            lo = mid
        else:
            hi = mid
    return lo


def _ray_region(
    feas: Any,
    c: FloatArray,
    to_x: Any,
    extra: Any,
    rays: int,
    max_rays: int,
    rtol: float,
    scale: float,
    ray_tol: float,
    origin: FloatArray,
    basis: FloatArray,
    solver: str,
) -> FeasibleRegion:
    """The ray-method :class:`FeasibleRegion` around ``c`` (see :func:`_rays`)."""
    V, (lo, hi), info = _rays(feas, c, to_x, extra, int(rays), int(max_rays), rtol, scale, ray_tol)
    info.update(
        {"center": c, "uncertain": feas.uncertain, "failures": feas.failures, "solver": solver}
    )
    return FeasibleRegion(
        vertices=V,
        area=lo,
        method="rays",
        area_bounds=(lo, hi),
        error_bound=hi - lo,
        n_problems=feas.count,
        origin=origin,
        basis=basis,
        info=info,
    )


def _rays(
    feasible: Any,
    center: FloatArray,
    to_x: Any,
    extra: Any,
    rays: int,
    max_rays: int,
    rtol: float,
    scale: float,
    ray_tol: float = 1e-7,
) -> tuple[FloatArray, tuple[float, float], dict[str, Any]]:
    def t_cap_of(d: FloatArray) -> float:
        if extra is None:
            return math.inf
        Hy, hy = extra
        rate = Hy @ d
        slack = hy - Hy @ center
        pos = rate > 1e-14
        return float(np.min(slack[pos] / rate[pos])) if np.any(pos) else math.inf

    tol_t = ray_tol * scale

    def point(theta: float) -> FloatArray:
        d = np.array([math.cos(theta), math.sin(theta)])
        t = _ray_boundary(lambda y: feasible(to_x(y)), center, d, t_cap_of(d), scale, tol_t)
        return center + t * d

    thetas = [float(t) for t in np.linspace(0.0, 2 * np.pi, rays, endpoint=False)]
    found = {t: point(t) for t in thetas}
    area0 = polygon_area(np.array([found[t] for t in thetas]))
    threshold = 0.25 * rtol * area0 / max(rays, 1)
    # adaptive refinement: an interval whose mid ray adds area above the threshold is split
    todo = [(thetas[i], thetas[i + 1] if i + 1 < rays else 2 * np.pi) for i in range(rays)]
    while todo and len(found) < max_rays:
        ta, tb = todo.pop()
        tm = 0.5 * (ta + tb)
        pm = point(tm)
        found[tm] = pm
        pa, pb = found[ta], found[tb % (2 * np.pi)]
        if abs(_tri(pa, pm, pb)) > threshold:
            todo += [(ta, tm), (tm, tb)]
    order = sorted(found)
    pts = [found[t] for t in order]
    thetas = order
    V = np.array(pts)
    area = polygon_area(V)
    # upper bound: between two consecutive rays the region lies in the sector of the circle
    # of radius max(|pa - c|, |pb - c|) ... capped by convexity, use the outer triangle of the
    # supporting wedge: a convex region whose boundary crosses the rays at pa, pb cannot
    # reach beyond the lines (pprev, pa) and (pb, pnext) extended; bound by that triangle.
    upper = area + sum(
        _wedge_excess(V[i - 1], V[i], V[(i + 1) % len(V)], V[(i + 2) % len(V)], center)
        for i in range(len(V))
    )
    return V, (area, upper), {"rays": len(thetas)}


def _tri(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    return 0.5 * float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _wedge_excess(
    p0: FloatArray, p1: FloatArray, p2: FloatArray, p3: FloatArray, c: FloatArray
) -> float:
    """Area that a convex set through p0..p3 (in order) can have beyond the chord p1-p2.

    By convexity, the boundary between the rays through ``p1`` and ``p2`` lies outside the
    chord and inside the lines ``p0 p1`` and ``p3 p2`` extended; the excess is at most the
    triangle ``p1, q, p2`` with ``q`` the intersection of those lines (if they meet beyond
    the chord; otherwise bounded by the sector, returned as inf -> use the chord estimate).
    """
    d1 = p1 - p0
    d2 = p2 - p3
    M = np.column_stack([d1, -d2])
    if abs(np.linalg.det(M)) < 1e-14 * (1 + np.abs(M).max() ** 2):
        return 0.0
    s, t = np.linalg.solve(M, p2 - p1)
    if s < 0 or t < 0:  # lines diverge: only by round-off on a straight piece of boundary
        return max(abs(_tri(p0, p1, p2)), abs(_tri(p1, p2, p3)))
    q = p1 + s * d1
    return abs(_tri(p1, q, p2))


# ---------------------------------------------------------------------------------------------
# public functions
# ---------------------------------------------------------------------------------------------
def feasible_region(
    controller: Any,
    *,
    method: Method = "projection",
    plane: tuple[ArrayLike, ArrayLike] | None = None,
    bounds: Any = None,
    tol: float = 1e-9,
    max_lps: int = 2000,
    solver: str | None = None,
    preset: str | None = None,
    rays: int = 32,
    max_rays: int = 1024,
    rtol: float = 1e-4,
    center: ArrayLike | None = None,
    ray_tol: float = 1e-7,
) -> FeasibleRegion:
    """Feasible region of a controller in 2-D (see the module docstring for the methods).

    Parameters
    ----------
    controller : controller, Transcription, OCP or callable
        Whose problem (the tightened problem for robust controllers). Controllers without a
        QP transcription (the successive-linearization controllers, whose QP depends on the
        linearization) and callables ``feasible(x) -> bool`` support ``method="rays"`` only:
        a state is feasible when the controller's own ``step(x)`` succeeds
        (:func:`controller_feasibility`: converged SQP for nonlinear controllers, so the
        region is that of the discretized nonlinear problem as far as the SQP finds it);
        ``bounds`` and ``center`` are then required.
    method : {"projection", "rays"}
        Exact projection by support LPs, or bisection along rays with backend feasibility
        problems.
    plane : (origin (nx,), basis (nx, 2)), optional
        The slice ``x = origin + basis @ y``; required when ``nx != 2``.
    bounds : Polytope or (lb, ub), optional
        Intersect with this state set (needed when the region is unbounded).
    tol : float
        Projection: a support value within ``tol * scale`` of an edge proves the edge.
    max_lps : int
        Projection: limit on the number of support LPs.
    solver, preset : str
        Rays: backend and tolerance preset of the feasibility problems (default ``"daqp"``,
        an exact active-set method with fast re-solves, when installed, else ``"clarabel"``;
        both certify infeasibility reliably, first-order methods such as OSQP do not near
        the boundary).
    rays, max_rays : int
        Rays: initial number of rays and the cap after adaptive refinement.
    rtol : float
        Rays: refine until each interval misses less than about ``rtol * area / rays``.
    center : (2,) array_like, optional
        Rays: start point in plane coordinates (default: the mean of the support points in
        ``±e1, ±e2``, inside the region by convexity).
    ray_tol : float
        Rays: bisection tolerance along a ray, relative to the region's size.

    Returns
    -------
    FeasibleRegion
    """
    if method not in ("projection", "rays"):
        raise OptionError(f"method must be 'projection' or 'rays', got {method!r}")
    if not isinstance(controller, FeasibilitySet) and not _has_qp(controller):
        return _region_by_steps(
            controller, method, plane, bounds, rays, max_rays, rtol, center, ray_tol
        )
    fs = controller if isinstance(controller, FeasibilitySet) else feasibility_set(controller)
    origin, basis = _plane(fs.nx, plane)
    extra = _bounds_rows(bounds, origin, basis, fs.nx)
    oracle = _SupportOracle(fs, origin, basis, extra)
    if method == "projection":
        V, (lo, hi), count = _project(oracle, tol, max_lps)
        return FeasibleRegion(
            vertices=V,
            area=polygon_area(V),
            method="projection",
            area_bounds=(lo, hi),
            error_bound=hi - lo,
            n_problems=count,
            origin=origin,
            basis=basis,
            info={"lps": count},
        )
    # rays
    if center is None:
        pts = []
        for d in (np.array([1.0, 0]), np.array([-1.0, 0]), np.array([0, 1.0]), np.array([0, -1.0])):
            st, p = oracle(d)
            if st == 2:
                return FeasibleRegion(
                    np.zeros((0, 2)), 0.0, "rays", (0.0, 0.0), 0.0, oracle.count, origin, basis
                )
            if st == 3:
                raise SetError("the feasible region is unbounded; pass bounds=")
            assert p is not None
            pts.append(p)
        P = np.array(pts)
        c = P.mean(axis=0)
        scale = 0.25 * float(np.max(np.linalg.norm(P - c, axis=1))) or 1.0
    else:
        c = as_vector("center", center, 2)
        scale = 1.0
    if solver is None:
        from robmpc.backends import available_solvers

        solver = "daqp" if "daqp" in available_solvers(qpsolvers=False, cvxpy=False) else "clarabel"
    feas = _FeasibilityOracle(fs, solver, preset)

    def to_x(y: FloatArray) -> FloatArray:
        return np.asarray(origin + basis @ y, dtype=float)

    if not feas(to_x(c)):
        raise SetError(_center_message(c, feas))
    return _ray_region(
        feas, c, to_x, extra, rays, max_rays, rtol, scale, ray_tol, origin, basis, solver
    )


def _has_qp(obj: Any) -> bool:
    from robmpc.ocp import OCP
    from robmpc.transcribe import Transcription

    return isinstance(obj, (Transcription, OCP)) or isinstance(
        getattr(obj, "transcription", None), Transcription
    )


class _StepFeasibility:
    """``x -> controller.step(x).success`` after a reset (counts calls and odd statuses).

    A step that raises (a robmpc error or a numerical one, for example from a diverging
    initial-guess simulation) proves nothing about the state: it is treated as infeasible and
    counted in ``uncertain``, with the first messages kept in ``failures``.
    """

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.nx = int(controller.nx)
        self.count = 0
        self.uncertain = 0
        self.failures: list[tuple[FloatArray, str]] = []

    def __call__(self, x: FloatArray) -> bool:
        self.count += 1
        try:
            self.controller.reset()
            step = self.controller.step(x)
        except SolveError as exc:  # on_failure="raise"
            if not getattr(getattr(exc, "status", None), "is_infeasible", False):
                _record_failure(self, x, exc)
            return False
        except _STEP_FAILURES as exc:  # the step itself failed (e.g. a diverging guess)
            _record_failure(self, x, exc)
            return False
        if step.success:
            return True
        if not step.status.is_infeasible:
            self.uncertain += 1
        return False


class _CallableFeasibility:
    """A user's ``feasible(x) -> bool``; a :func:`controller_feasibility` test reports its own
    ``uncertain`` count and ``failures``."""

    def __init__(self, func: Any, nx: int) -> None:
        self.func, self.nx, self._count = func, nx, 0
        self._own: list[tuple[FloatArray, str]] = []

    @property
    def count(self) -> int:
        return int(getattr(self.func, "count", self._count))

    @property
    def uncertain(self) -> int:
        return int(getattr(self.func, "uncertain", 0))

    @property
    def failures(self) -> list[tuple[FloatArray, str]]:
        return list(getattr(self.func, "failures", self._own))

    def __call__(self, x: FloatArray) -> bool:
        self._count += 1
        return bool(self.func(x))


def controller_feasibility(controller: Any) -> Any:
    """A feasibility test ``f(x) -> bool`` by the controller's own solve.

    ``f(x)`` resets the controller and returns ``controller.step(x).success`` (a success
    status, no fallback). For nonlinear controllers this runs their SQP / RTI iteration from
    their default initial guess. ``f.count`` counts the calls; ``f.uncertain`` the failures
    whose status was not an infeasibility (iteration limits, numerical errors) and the steps
    that raised (counted as infeasible); ``f.failures`` keeps the first few messages.
    """
    if not hasattr(controller, "step") or not hasattr(controller, "nx"):
        raise ValidationError(
            f"expected a robmpc controller (step, nx), got {type(controller).__name__}"
        )
    return _StepFeasibility(controller)


def _region_by_steps(
    controller: Any,
    method: str,
    plane: Any,
    bounds: Any,
    rays: int,
    max_rays: int,
    rtol: float,
    center: Any,
    ray_tol: float,
) -> FeasibleRegion:
    if method != "rays":
        raise OptionError(
            f"{type(controller).__name__} has no QP transcription (its QP depends on the "
            "linearization): use method='rays' with bounds= and center="
        )
    if hasattr(controller, "step"):
        feas: Any = controller_feasibility(controller)
    elif callable(controller):
        if plane is None:
            raise ValidationError("a feasibility callable needs plane=(origin, basis)")
        feas = _CallableFeasibility(controller, int(np.asarray(plane[0]).size))
    else:
        raise ValidationError(
            "expected a controller, Transcription, OCP or callable, got "
            f"{type(controller).__name__}"
        )
    if bounds is None or center is None:
        raise ValidationError(
            "a region by controller steps needs bounds= (a state box or polytope) and center= "
            "(a feasible point in plane coordinates)"
        )
    origin, basis = _plane(feas.nx, plane)
    extra = _bounds_rows(bounds, origin, basis, feas.nx)
    c = as_vector("center", center, 2)

    def to_x(y: FloatArray) -> FloatArray:
        return np.asarray(origin + basis @ y, dtype=float)

    if not feas(to_x(c)):
        raise SetError(_center_message(c, feas))
    assert extra is not None
    Hy, hy = extra
    # size scale: distance from the center to the bounds along the axes
    scale = 0.25 * float(
        np.min([v for v in np.abs((hy - Hy @ c) / np.linalg.norm(Hy, axis=1)) if v > 0])
    )
    return _ray_region(
        feas,
        c,
        to_x,
        extra,
        rays,
        max_rays,
        rtol,
        scale or 1.0,
        ray_tol,
        origin,
        basis,
        "controller.step",
    )


def is_feasible(controller: Any, x: ArrayLike) -> bool:
    """Is the controller's problem feasible at the measured state ``x``? (exact LP, HiGHS)."""
    fs = controller if isinstance(controller, FeasibilitySet) else feasibility_set(controller)
    return fs.contains(x)


@dataclass(frozen=True)
class VolumeEstimate:
    """Monte Carlo estimate of the volume of a feasible region inside a box.

    Attributes
    ----------
    volume : float
        ``fraction * box volume``.
    fraction : float
        Share of the ``samples`` uniform points of the box that are feasible.
    stderr : float
        Standard error of ``volume`` (binomial: ``sqrt(p (1-p) / n) * box volume``).
    samples : int
    box_volume : float
    """

    volume: float
    fraction: float
    stderr: float
    samples: int
    box_volume: float


def feasible_volume(
    controller: Any,
    box: tuple[ArrayLike, ArrayLike],
    samples: int = 1000,
    rng: np.random.Generator | None = None,
) -> VolumeEstimate:
    """Sampled volume of the feasible region inside ``box = (lb, ub)`` (any state dimension).

    Draws ``samples`` points uniformly in the box and tests each by an exact feasibility LP
    (:meth:`FeasibilitySet.contains`); the estimate is unbiased with the binomial standard
    error reported. Use it for ``nx > 2``; for 2-D use :func:`feasible_region`.
    """
    fs = controller if isinstance(controller, FeasibilitySet) else feasibility_set(controller)
    lo = as_vector("box lower", box[0], fs.nx)
    hi = as_vector("box upper", box[1], fs.nx)
    if np.any(hi <= lo):
        raise ValidationError("box upper bounds must exceed the lower bounds")
    n = int(samples)
    if n < 1:
        raise ValidationError(f"samples must be >= 1, got {samples}")
    gen = np.random.default_rng() if rng is None else rng
    X = lo + (hi - lo) * gen.random((n, fs.nx))
    hits = sum(fs.contains(x) for x in X)
    p = hits / n
    vol = float(np.prod(hi - lo))
    return VolumeEstimate(
        volume=p * vol,
        fraction=p,
        stderr=math.sqrt(p * (1 - p) / n) * vol,
        samples=n,
        box_volume=vol,
    )
