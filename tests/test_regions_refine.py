"""Ray regions refined to a proven relative area error (docs/theory.md §12).

Oracles: the exact area of a polytope region from the projection method (support LPs, an
independent computation from the ray bisection), closed-form areas of an ellipse and of a
rotated square given by callables, and the check counts of uniform rays with the same bound.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from robmpc.exceptions import OptionError, ValidationError
from robmpc.studies import feasible_region
from robmpc.studies.conservatism import build_controller, example_system


@pytest.fixture(scope="module")
def tube_controller():
    return build_controller("tube", example_system("double_integrator"), 5)


@pytest.fixture(scope="module")
def exact(tube_controller):
    return feasible_region(tube_controller, method="projection")


def test_refined_bounds_contain_the_exact_area(tube_controller, exact):
    assert exact.error_bound <= 1e-9 * exact.area
    reg = feasible_region(tube_controller, method="rays", area_tol=0.01)
    lo, hi = reg.area_bounds
    assert lo <= exact.area <= hi
    assert reg.relative_error <= 0.01
    assert reg.info["converged"] and reg.info["assumption"] == "convex"
    assert reg.info["uncertain"] == 0
    # the inner polygon is inside the exact region (its points were proven feasible)
    assert np.all(exact.contains(reg.vertices, tol=1e-6))
    # every bracket's outer radius is outside (or on) the exact region
    c = reg.info["center"]
    th, _r_in, r_out = reg.info["brackets"].T
    D = np.column_stack([np.cos(th), np.sin(th)])
    outside = c + (r_out[:, None] * (1 + 1e-6)) * D
    assert not np.any(exact.contains(outside, tol=-1e-9))


@pytest.mark.parametrize("tol", [0.02, 0.005])
def test_tolerance_is_met_and_honest(tube_controller, exact, tol):
    reg = feasible_region(tube_controller, method="rays", area_tol=tol)
    assert reg.relative_error <= tol
    assert reg.area_bounds[0] <= exact.area <= reg.area_bounds[1]


def test_adaptive_needs_fewer_checks_than_uniform_rays(tube_controller, exact):
    ada = feasible_region(tube_controller, method="rays", area_tol=0.01)
    uni = feasible_region(tube_controller, method="rays", area_tol=0.01, refine="uniform")
    for reg in (ada, uni):
        assert reg.info["converged"]
        assert reg.relative_error <= 0.01
        assert reg.area_bounds[0] <= exact.area <= reg.area_bounds[1]
    assert ada.info["checks"] < 0.6 * uni.info["checks"]


def test_budget_stops_with_valid_bounds(tube_controller, exact):
    # the initial rays (8 here) are always found; the budget caps the refinement after them
    reg = feasible_region(tube_controller, method="rays", area_tol=1e-4, rays=8, max_checks=150)
    assert not reg.info["converged"]
    assert reg.info["checks"] <= 150
    assert reg.area_bounds[0] <= exact.area <= reg.area_bounds[1]
    assert reg.relative_error > 1e-4


def _plane():
    return (np.zeros(2), np.eye(2))


def test_ellipse_callable_closed_form():
    a, b, phi = 2.0, 0.5, 0.4
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    M = R @ np.diag([1 / a**2, 1 / b**2]) @ R.T
    ctr = np.array([0.3, -0.2])

    def inside(x):
        e = np.asarray(x) - ctr
        return float(e @ M @ e) <= 1.0

    reg = feasible_region(
        inside,
        method="rays",
        plane=_plane(),
        bounds=([-5.0, -5.0], [5.0, 5.0]),
        center=ctr,
        area_tol=0.01,
        ray_tol=1e-9,
    )
    true = math.pi * a * b
    assert reg.area_bounds[0] <= true <= reg.area_bounds[1]
    assert reg.relative_error <= 0.01


def test_box_cap_square_closed_form():
    # the region is the whole plane, cut by bounds to a square of side 2: area 4, and the
    # rays end at the cap (proven brackets of zero width)
    reg = feasible_region(
        lambda x: True,
        method="rays",
        plane=_plane(),
        bounds=([-1.0, -1.0], [1.0, 1.0]),
        center=np.array([0.2, 0.1]),
        area_tol=0.01,
    )
    assert reg.area_bounds[0] <= 4.0 <= reg.area_bounds[1] + 1e-9
    assert reg.relative_error <= 0.01


def test_default_call_unchanged(tube_controller):
    a = feasible_region(tube_controller, method="rays")
    b = feasible_region(tube_controller, method="rays", area_tol=None, max_checks=10)
    assert "area_tol" not in a.info
    assert a.n_problems == b.n_problems
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert a.area_bounds == b.area_bounds


def test_bad_arguments(tube_controller):
    with pytest.raises(ValidationError, match="area_tol"):
        feasible_region(tube_controller, method="rays", area_tol=-0.1)
    with pytest.raises(ValidationError, match="max_checks"):
        feasible_region(tube_controller, method="rays", area_tol=0.01, max_checks=0)
    with pytest.raises(ValidationError, match="rays"):
        feasible_region(tube_controller, method="rays", area_tol=0.01, rays=4)
    with pytest.raises(OptionError, match="refine"):
        feasible_region(tube_controller, method="rays", area_tol=0.01, refine="random")


def test_tests_without_answer_are_flagged():
    # a unit disk whose test gives no answer on a thin wedge (reported through the
    # callable's ``uncertain`` count, as controller_feasibility does): those states count as
    # infeasible, and the result says that its bounds are not proven
    class Inside:
        uncertain = 0

        def __call__(self, x):
            x = np.asarray(x)
            if abs(math.atan2(x[1], x[0]) - 1.0) < 0.05 and x @ x > 0.25:
                self.uncertain += 1
                return False
            return float(x @ x) <= 1.0

    reg = feasible_region(
        Inside(),
        method="rays",
        plane=_plane(),
        bounds=([-2.0, -2.0], [2.0, 2.0]),
        center=np.zeros(2),
        area_tol=0.01,
    )
    assert reg.info["uncertain"] > 0 and not reg.info["proven"]
    clean = feasible_region(
        lambda x: float(np.asarray(x) @ np.asarray(x)) <= 1.0,
        method="rays",
        plane=_plane(),
        bounds=([-2.0, -2.0], [2.0, 2.0]),
        center=np.zeros(2),
        area_tol=0.01,
    )
    assert clean.info["proven"]
    assert clean.area_bounds[0] <= math.pi <= clean.area_bounds[1]
