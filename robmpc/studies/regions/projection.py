"""Exact projection of the feasible region onto a plane by support LPs.

The support function of the projection is an LP over ``(y, z)``:
:math:`h(d) = \\max\\{d^\\top y : (c + S y, z) \\in \\mathcal P\\}` (HiGHS). The polygon is
found by the *convex-hull method* of projection (Lassez & Lassez 1992, the 2-D case of
Kamenev's / "equality set" projections): start from the support points of a few
directions; for every edge of their convex hull ask the support in the edge's outward
normal; a support value on the edge (within ``tol``) proves the edge is a facet of the
projection, otherwise the new support point is a new vertex. It stops when every edge is
proved, i.e. when the inner polygon (hull of support points, inside the region) and the
outer polygon (intersection of all support half-planes, containing the region) agree. Both
areas are reported, so the error is stated, not assumed; the number of LPs is about twice
the number of vertices.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.optimize import linprog

from robmpc._geometry import convex_hull_ccw, halfplane_polygon, polygon_area
from robmpc.exceptions import SetError
from robmpc.studies.regions.feasibility import _LP_OPTIONS, FeasibilitySet, _new_highs

FloatArray = NDArray[np.float64]


class _SupportOracle:
    """``max d^T y`` over ``(y, z)`` feasible, by HiGHS.

    With ``highspy`` installed, one HiGHS model is kept and only its objective changes between
    directions (a simplex warm-started from the previous direction's basis); otherwise each
    direction is one ``linprog(method="highs")`` call.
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
        hull = convex_hull_ccw(P, tol * scale * scale * 1e-3)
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
    hull = convex_hull_ccw(P, tol * scale * scale * 1e-3)
    V = P[hull]
    inner = polygon_area(V)
    outer = polygon_area(halfplane_polygon(np.array(normals), np.array(values)))
    return V, (inner, max(outer, inner)), oracle.count
