"""Plane geometry on point arrays: polygon area, convex hulls, half-plane polygons.

Pure numpy helpers used by the feasible-region studies (:mod:`robmpc.studies.regions`) and
the plots (:mod:`robmpc.plotting`). They sit at the bottom of the package (they import only
numpy and :mod:`robmpc.exceptions`), so any layer may use them.

All polygons are ``(k, 2)`` arrays of vertices in boundary order; the convex ones produced
here are counter-clockwise.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError

__all__ = [
    "convex_hull_ccw",
    "halfplane_polygon",
    "in_convex_polygon",
    "polygon_area",
    "sort_ccw",
    "triangle_area",
    "wedge_excess",
]

FloatArray = NDArray[np.float64]


def polygon_area(vertices: ArrayLike) -> float:
    """Area of a simple polygon with vertices in boundary order (shoelace formula).

    .. math:: A = \\tfrac12 \\Big| \\sum_i x_i y_{i+1} - y_i x_{i+1} \\Big| .

    Fewer than three vertices give 0.

    Raises
    ------
    DimensionError
        ``vertices`` is not of shape ``(k, 2)``.
    """
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2:
        raise DimensionError(f"vertices must have shape (k, 2), got {V.shape}")
    if V.shape[0] < 3:
        return 0.0
    x, y = V[:, 0], V[:, 1]
    return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def convex_hull_ccw(points: FloatArray, tol: float) -> NDArray[np.int64]:
    """Indices of the convex hull vertices of 2-D points, counter-clockwise.

    Andrew's monotone chain: the points sorted by ``(x, y)``, a lower and an upper chain that
    drop every point making a turn of cross product ``<= tol`` (so collinear points and
    points within ``tol`` of an edge are not vertices). One point gives its index; copies
    of one point give one or two indices of it (callers treat fewer than three as degenerate).
    """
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


def sort_ccw(vertices: FloatArray) -> FloatArray:
    """The vertices of a convex polygon ordered counter-clockwise by their angle about the
    centroid (unchanged when there are fewer than three)."""
    V = np.asarray(vertices, dtype=float)
    if V.shape[0] > 2:
        c = V.mean(axis=0)
        V = V[np.argsort(np.arctan2(V[:, 1] - c[1], V[:, 0] - c[0]))]
    return V


def halfplane_polygon(normals: FloatArray, values: FloatArray) -> FloatArray:
    """Vertices of ``{y : n_i^T y <= v_i}`` (counter-clockwise) by clipping a bounding box.

    Sutherland-Hodgman clipping, one half-plane at a time; it never needs a vertex enumeration,
    so a strip of zero width or a single point comes out as a polygon of (near) zero area
    instead of an error. The box is the one of the directions ``±e1, ±e2``, which must be among
    the normals.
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


def in_convex_polygon(vertices: FloatArray, points: FloatArray, tol: float = 1e-9) -> Any:
    """Boolean array: which of the ``(k, 2)`` points lie in the counter-clockwise convex
    polygon (each edge cross product ``>= -tol * max(|edge|, 1)``); all False for fewer than
    three vertices."""
    Y = np.atleast_2d(np.asarray(points, dtype=float))
    V = vertices
    if V.shape[0] < 3:
        return np.zeros(Y.shape[0], dtype=bool)
    E = np.roll(V, -1, axis=0) - V
    cross = E[None, :, 0] * (Y[:, None, 1] - V[None, :, 1]) - E[None, :, 1] * (
        Y[:, None, 0] - V[None, :, 0]
    )
    scale = np.linalg.norm(E, axis=1)[None, :]
    return np.all(cross >= -tol * np.maximum(scale, 1.0), axis=1)


def triangle_area(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    """Signed area of the triangle ``a, b, c`` (positive when counter-clockwise)."""
    return 0.5 * float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def wedge_excess(
    p0: FloatArray, p1: FloatArray, p2: FloatArray, p3: FloatArray, c: FloatArray
) -> float:
    """Area that a convex set through p0..p3 (in order) can have beyond the chord p1-p2.

    By convexity, the boundary between the rays through ``p1`` and ``p2`` lies outside the
    chord and inside the lines ``p0 p1`` and ``p3 p2`` extended; the excess is at most the
    triangle ``p1, q, p2`` with ``q`` the intersection of those lines. Parallel lines give 0;
    lines that diverge (only by round-off on a straight piece of boundary) give the larger of
    the triangles ``p0 p1 p2`` and ``p1 p2 p3``. ``c`` (the rays' center) is not used by the
    bound.
    """
    d1 = p1 - p0
    d2 = p2 - p3
    M = np.column_stack([d1, -d2])
    if abs(np.linalg.det(M)) < 1e-14 * (1 + np.abs(M).max() ** 2):
        return 0.0
    s, t = np.linalg.solve(M, p2 - p1)
    if s < 0 or t < 0:  # lines diverge: only by round-off on a straight piece of boundary
        return max(abs(triangle_area(p0, p1, p2)), abs(triangle_area(p1, p2, p3)))
    q = p1 + s * d1
    return abs(triangle_area(p1, q, p2))
