"""Feasible regions whose first support points coincide, and ray oracles whose tests raise.

* A one-step MPC on an unstable plant with a nearly singular ``A`` has a long, thin feasible
  region: the support points in the first eight directions of the projection fall on the same
  two vertices. The region is ``{x : exists u in U, A x + B u in X}``, i.e.
  ``A^{-1} (X + (-B) U)`` (``A`` invertible), so its area is ``area(X + (-B) U) / |det A|``
  (closed form). It is also computed here by an independent projection: the vertices of the
  lifted polytope ``{(x0, u0)}`` written out by hand (enumerated), and scipy's ``linprog``
  (HiGHS) support function of the same polytope in 48 directions.
* A truly flat region (X with ``x2 = 0``) must come out flat, with a proven outer bound.
* A controller whose ``step`` raises on some states: the ray method treats those states as
  infeasible and counts them in ``info["uncertain"]``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

import robmpc
from robmpc.exceptions import ModelError
from robmpc.studies import controller_feasibility, feasible_region

X_LB, X_UB = np.array([-5.0, -5.0]), np.array([5.0, 5.0])
U_MAX = 1.0
B = np.array([[1.0], [0.0]])

# unstable (one eigenvalue > 1), nearly singular: det A = 0.2, 0.2, 0.075, 0.06
PLANTS = [
    [[3.0, 2.0], [1.4, 1.0]],
    [[2.0, 1.0], [1.0, 0.6]],
    [[1.5, 3.0], [0.5, 1.05]],
    [[1.1, 2.0], [0.3, 0.6]],
]


def _mpc(A, x_lb=X_LB, x_ub=X_UB):
    model = robmpc.LinearModel(np.asarray(A, dtype=float), B)
    ocp = robmpc.OCP(
        model,
        1,
        robmpc.QuadraticCost(np.eye(2), np.eye(1)),
        state_set=robmpc.Polytope.box(x_lb, x_ub),
        input_set=robmpc.Polytope.box([-U_MAX], [U_MAX]),
    )
    return robmpc.MPC(ocp, solver="clarabel")


def _support(A, d, x_lb=X_LB, x_ub=X_UB):
    """max d'x0 s.t. x_lb <= A x0 + B u <= x_ub, |u| <= U_MAX (variables (x0, u), HiGHS)."""
    A = np.asarray(A, dtype=float)
    M = np.hstack([A, B])
    res = linprog(
        -np.concatenate([d, [0.0]]),
        A_ub=np.vstack([M, -M]),
        b_ub=np.concatenate([x_ub, -x_lb]),
        bounds=[(None, None), (None, None), (-U_MAX, U_MAX)],
        method="highs",
    )
    assert res.status == 0
    return res.x[:2]


def _vertex_enumeration_area(A, x_lb=X_LB, x_ub=X_UB):
    """Area of the projection onto x0 of the lifted polytope {(x0, u)}, by its vertices.

    The polytope has six facets in R^3 (``A x0 + B u`` within the box, ``|u| <= U_MAX``);
    every vertex is the solution of three of them that satisfies the others. The projection
    of a polytope is the convex hull of its projected vertices.
    """
    A = np.asarray(A, dtype=float)
    M = np.hstack([A, B])
    G = np.vstack([M, -M, [[0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]]])
    g = np.concatenate([x_ub, -x_lb, [U_MAX, U_MAX]])
    V = []
    for rows in itertools.combinations(range(G.shape[0]), 3):
        S = G[list(rows)]
        if abs(np.linalg.det(S)) < 1e-12:
            continue
        v = np.linalg.solve(S, g[list(rows)])
        if np.all(G @ v <= g + 1e-9 * (1 + np.abs(g))):
            V.append(v[:2])
    return ConvexHull(np.array(V)).volume


@pytest.mark.parametrize("A", PLANTS)
def test_thin_region_whose_first_support_points_coincide(A):
    A = np.asarray(A, dtype=float)
    assert np.max(np.abs(np.linalg.eigvals(A))) > 1.0  # open-loop unstable
    # the case of the defect: the projection's first eight directions hit only two points
    th = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    first = np.array([_support(A, np.array([math.cos(t), math.sin(t)])) for t in th])
    # ... all on one line (the segment between two vertices): their hull has no area
    i, j = np.unravel_index(np.argmax(np.linalg.norm(first[:, None] - first[None], axis=2)), (8, 8))
    e = (first[j] - first[i]) / np.linalg.norm(first[j] - first[i])
    off_line = np.abs((first - first[i]) @ np.array([e[1], -e[0]]))
    assert np.max(off_line) <= 1e-9 * np.linalg.norm(first[j] - first[i])

    closed_form = 12.0 * 10.0 / abs(np.linalg.det(A))  # area of X + (-B) U over |det A|
    assert _vertex_enumeration_area(A) == pytest.approx(closed_form, rel=1e-9)

    mpc = _mpc(A)
    reg = feasible_region(mpc)
    assert reg.area == pytest.approx(closed_form, rel=1e-7)
    assert reg.area_bounds[0] <= closed_form * (1 + 1e-7)
    assert reg.area_bounds[1] >= closed_form * (1 - 1e-7)
    assert reg.error_bound <= 1e-6 * closed_form
    assert reg.vertices.shape[0] == 4  # a parallelogram
    # its support function equals the lifted polyhedron's (linprog) in many directions
    th = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
    for d in np.column_stack([np.cos(th), np.sin(th)]):
        h_ref = float(d @ _support(A, d))
        assert float(np.max(reg.vertices @ d)) == pytest.approx(h_ref, rel=1e-8, abs=1e-8)
    rays = feasible_region(mpc, method="rays")
    assert rays.area == pytest.approx(closed_form, rel=1e-3)
    assert rays.info["uncertain"] == 0


def test_flat_region_is_reported_flat_with_a_proven_bound():
    # x2 = 0 in X: the region is the segment A^{-1} ([-6, 6] x {0}), length 12 |A^{-1} e1|
    A = np.array([[2.0, 1.0], [1.0, 0.6]])
    lb, ub = np.array([-5.0, 0.0]), np.array([5.0, 0.0])
    reg = feasible_region(_mpc(A, lb, ub))
    assert reg.area == 0.0
    ends = np.array([_support(A, d, lb, ub) for d in (np.array([1.0, 0]), np.array([-1.0, 0]))])
    length = float(np.linalg.norm(ends[0] - ends[1]))
    assert length == pytest.approx(12.0 * np.linalg.norm(np.linalg.solve(A, [1.0, 0.0])))
    # the outer polygon is a strip of (numerically) zero width around the segment
    assert reg.area_bounds[1] <= 1e-6 * length**2
    seg = reg.vertices
    assert seg.shape[0] == 2
    assert float(np.linalg.norm(seg[0] - seg[1])) == pytest.approx(length, rel=1e-7)


# ---------------------------------------------------------------------------------------------
# a controller step that raises
# ---------------------------------------------------------------------------------------------
RADIUS = 0.5


class _RaisesOutsideDisc(robmpc.SuccessiveLinearizationMPC):
    """A real SL-MPC whose step raises a robmpc error outside the disc |x| <= RADIUS."""

    def step(self, x, **kwargs):
        if float(np.linalg.norm(x)) > RADIUS:
            raise ModelError("the initial-guess simulation diverged (test plant)")
        return super().step(x, **kwargs)


def _double_integrator_sl():
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    Bd = np.array([[0.5], [1.0]])
    model = robmpc.NonlinearModel(lambda x, u: x @ A.T + u @ Bd.T, 2, 1)
    ocp = robmpc.OCP(
        model,
        3,
        robmpc.QuadraticCost(np.eye(2), np.eye(1)),
        state_set=robmpc.Polytope.box([-10.0, -10.0], [10.0, 10.0]),
        input_set=robmpc.Polytope.box([-1.0], [1.0]),
    )
    return _RaisesOutsideDisc(ocp, "clarabel")


def test_ray_oracle_counts_a_raising_step_as_uncertain_and_infeasible():
    ctrl = _double_integrator_sl()
    # the states |x| <= 0.5 are feasible for the unconstrained-looking 3-step problem
    assert ctrl.step(np.array([0.3, -0.4])).success
    bounds = ([-2.0, -2.0], [2.0, 2.0])
    reg = feasible_region(
        ctrl, method="rays", bounds=bounds, center=[0.0, 0.0], rays=8, max_rays=8, ray_tol=1e-4
    )
    # every ray stops at the disc: the polygon is the inscribed octagon of radius RADIUS
    r = np.linalg.norm(reg.vertices, axis=1)
    assert np.all(np.abs(r - RADIUS) <= 1e-3)
    octagon = 2.0 * math.sqrt(2.0) * RADIUS**2
    assert reg.area == pytest.approx(octagon, rel=1e-2)
    assert reg.area <= math.pi * RADIUS**2
    assert reg.info["uncertain"] >= 8  # at least one raising test per ray
    x_bad, message = reg.info["failures"][0]
    assert np.linalg.norm(x_bad) > RADIUS and "ModelError" in message

    # the same through controller_feasibility (a callable): the counts are reported too
    feas = controller_feasibility(ctrl)
    reg2 = feasible_region(
        feas,
        method="rays",
        plane=(np.zeros(2), np.eye(2)),
        bounds=bounds,
        center=[0.0, 0.0],
        rays=8,
        max_rays=8,
        ray_tol=1e-4,
    )
    assert reg2.info["uncertain"] == feas.uncertain >= 8
    assert reg2.n_problems == feas.count


def test_ray_center_where_the_step_raises_says_why():
    ctrl = _double_integrator_sl()
    with pytest.raises(robmpc.exceptions.SetError, match="ModelError"):
        feasible_region(ctrl, method="rays", bounds=([-2.0, -2.0], [2.0, 2.0]), center=[1.0, 1.0])
