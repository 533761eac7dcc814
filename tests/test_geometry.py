"""robmpc._geometry: plane geometry checked on shapes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from robmpc import _geometry as geo
from robmpc.exceptions import DimensionError


def test_polygon_area_of_known_shapes() -> None:
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    assert geo.polygon_area(square) == pytest.approx(4.0)
    assert geo.polygon_area(square[::-1]) == pytest.approx(4.0)  # orientation-free
    assert geo.polygon_area(square[:2]) == 0.0
    t = np.linspace(0, 2 * np.pi, 1000, endpoint=False)
    assert geo.polygon_area(np.column_stack([np.cos(t), np.sin(t)])) == pytest.approx(
        np.pi, rel=1e-4
    )
    with pytest.raises(DimensionError):
        geo.polygon_area(np.zeros((4, 3)))


def test_convex_hull_ccw_drops_inner_and_collinear_points() -> None:
    rng = np.random.default_rng(0)
    corners = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    inner = rng.uniform(0.1, 0.9, size=(20, 2))
    edge_mid = np.array([[0.5, 0.0]])
    pts = np.vstack([inner, corners, edge_mid])
    hull = geo.convex_hull_ccw(pts, 0.0)
    assert sorted(hull.tolist()) == [20, 21, 22, 23]
    V = pts[hull]
    x, y = V[:, 0], V[:, 1]
    assert 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)) == pytest.approx(1.0)  # ccw
    assert geo.convex_hull_ccw(np.ones((1, 2)), 0.0).tolist() == [0]
    same = geo.convex_hull_ccw(np.ones((3, 2)), 0.0)
    assert 1 <= same.size <= 2 and set(same.tolist()) <= {0, 1, 2}


def test_sort_ccw_and_in_convex_polygon() -> None:
    V = np.array([[1.0, 1.0], [0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    S = geo.sort_ccw(V)
    x, y = S[:, 0], S[:, 1]
    assert 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)) == pytest.approx(1.0)
    inside = geo.in_convex_polygon(S, np.array([[0.5, 0.5], [1.0, 1.0], [1.2, 0.5]]))
    assert inside.tolist() == [True, True, False]
    assert not geo.in_convex_polygon(S[:2], np.array([[0.5, 0.5]])).any()


def test_halfplane_polygon_clips_the_box() -> None:
    normals = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    normals[4] /= np.sqrt(2.0)
    values = np.array([1.0, 1.0, 0.0, 0.0, 1.0 / np.sqrt(2.0)])  # unit square cut by x+y<=1
    P = geo.halfplane_polygon(normals, values)
    assert geo.polygon_area(P) == pytest.approx(0.5)
    assert np.all(normals @ P.T <= values[:, None] + 1e-12)


def test_wedge_excess_bounds_the_area_beyond_a_chord() -> None:
    # four points of the square |x|,|y| <= 1 around the corner (1, 1): the convex set through
    # them can reach the corner, which adds the triangle (1, 0), (1, 1), (0, 1) of area 1/2
    p0, p1, p2, p3 = (np.array(p) for p in ([1.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 1.0]))
    assert geo.wedge_excess(p0, p1, p2, p3, np.zeros(2)) == pytest.approx(0.5)
    # collinear neighbours (a straight edge): nothing beyond the chord
    q = [np.array([x, 1.0]) for x in (-1.0, -0.5, 0.5, 1.0)]
    assert geo.wedge_excess(*q, np.zeros(2)) == 0.0
    assert geo.triangle_area(p1, np.array([1.0, 1.0]), p2) == pytest.approx(0.5)
