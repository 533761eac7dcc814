"""Feasible regions and study metrics, checked against independent computations.

* Nominal MPC region of the Mayne-Seron-Rakovic double integrator: exact projection (support
  LPs) versus ray bisection with backend feasibility QPs, and versus the backward recursion of
  one-step controllable sets with robmpc.Polytope operations (K_N = X_f,
  K_k = X ∩ Pre(K_{k+1}), region = Pre(K_1), Pre(K) = A^{-1}(K ⊕ (-B) U): exact for an
  invertible A).
* Robust regions are subsets of the nominal one (vertices tested by exact LPs).
* Rigid-tube region grows with N and saturates.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.studies import (
    build_controller,
    example_system,
    feasibility_set,
    feasible_region,
    feasible_volume,
    margin_table,
    polygon_area,
    shifted_geometric_mean,
    solve_time_stats,
    tightening_margins,
)
from robmpc.systems import double_integrator


@pytest.fixture(scope="module")
def di():
    return double_integrator()


def _nominal(system, N):
    X, U = system.state_set(), system.input_set()
    cost = robmpc.QuadraticCost(system.Q, system.R)
    term = robmpc.lqr_terminal_ingredients(system.model, cost, X, U).terminal_set
    ocp = robmpc.OCP(system.model, N, cost, state_set=X, input_set=U, terminal_set=term)
    return robmpc.MPC(ocp, solver="clarabel"), term


def _backward_recursion_area(system, N, terminal):
    A, B = system.model.A, system.model.B
    X, U = system.state_set(), system.input_set()
    Ainv = np.linalg.inv(A)

    def pre(K):
        return K.minkowski_sum(U.affine_map(-B)).affine_map(Ainv)

    K = terminal
    for _ in range(N - 1):
        K = X.intersect(pre(K)).remove_redundant()
    return pre(K).volume()


def test_polygon_area_unit_square():
    assert polygon_area([[0, 0], [1, 0], [1, 1], [0, 1]]) == pytest.approx(1.0)
    assert polygon_area([[0, 0], [1, 0]]) == 0.0


@pytest.mark.parametrize("N", [3, 7])
def test_nominal_region_projection_rays_and_recursion_agree(di, N):
    mpc, term = _nominal(di, N)
    exact = feasible_region(mpc, method="projection")
    rays = feasible_region(mpc, method="rays")
    reference = _backward_recursion_area(di, N, term)
    assert exact.area == pytest.approx(reference, rel=1e-7)
    assert exact.error_bound <= 1e-8 * exact.area
    # ray bisection through the backend: within 1e-3 (it is ~1e-6 in practice)
    assert abs(rays.area - exact.area) <= 1e-3 * exact.area
    assert rays.area_bounds[0] <= exact.area * (1 + 1e-6)
    assert rays.area_bounds[1] >= exact.area * (1 - 1e-6)
    assert rays.info["uncertain"] == 0
    # every ray boundary point lies on the exact polygon's boundary (within the bisection tol)
    inside = exact.contains(rays.vertices, tol=1e-5)
    assert np.all(inside)
    outward = exact.contains(rays.vertices * 1.0 + 1e-3 * (rays.vertices - rays.info["center"]))
    assert not np.any(outward)


def test_projection_vertices_feasible_and_just_outside_infeasible(di):
    mpc, _ = _nominal(di, 5)
    reg = feasible_region(mpc)
    fs = feasibility_set(mpc)
    c = reg.vertices.mean(axis=0)
    for v in reg.vertices:
        assert fs.contains(v + 1e-7 * (c - v))
        assert not fs.contains(v + 1e-3 * (v - c))
    # and the closed loop from a vertex (pulled slightly inside) is solved by the controller
    step = mpc.step(reg.vertices[0] + 1e-4 * (c - reg.vertices[0]))
    assert step.status.is_success


@pytest.mark.parametrize("N", [3, 8])
@pytest.mark.parametrize("name", ["tightening", "tube", "contraction"])
def test_robust_regions_inside_nominal(di, N, name):
    nominal = feasibility_set(_nominal(di, N)[0])
    robust = feasible_region(build_controller(name, di, N))
    assert robust.area > 0
    assert robust.area < feasible_region(nominal).area
    c = robust.vertices.mean(axis=0)
    for v in robust.vertices:
        assert nominal.contains(v + 1e-7 * (c - v)), (name, v)


def test_rigid_tube_region_grows_and_saturates(di):
    W = di.disturbance_set()
    cost = robmpc.QuadraticCost(di.Q, di.R)
    areas = []
    Ns = [1, 2, 4, 8, 12, 16, 20]
    for N in Ns:
        ocp = robmpc.OCP(di.model, N, cost, state_set=di.state_set(), input_set=di.input_set())
        areas.append(feasible_region(robmpc.TubeMPC(ocp, W, solver="clarabel")).area)
    a = np.array(areas)
    assert np.all(np.diff(a) >= -1e-9 * a[-1])
    assert a[1] > 1.5 * a[0]
    assert a[-1] == pytest.approx(a[-2], rel=1e-9)  # saturated (it is from N = 15 on)
    # the limit lies inside X ⊖ Z ⊕ Z ⊆ X: area of X = 20 * (2 - x2_min) is finite here; compare
    # with the nominal limit instead: strictly smaller
    assert a[-1] < feasible_region(_nominal(di, 20)[0]).area


def test_region_in_a_plane_of_a_higher_dimensional_state():
    system = robmpc.systems.oscillating_masses(horizon=5)
    cost = robmpc.QuadraticCost(system.Q, system.R)
    ocp = robmpc.OCP(
        system.model, 5, cost, state_set=system.state_set(), input_set=system.input_set()
    )
    ctrl = robmpc.MPC(ocp, solver="clarabel")  # x1 = A x0 + B u0 in a box bounds the plane
    nx = system.nx
    plane = (np.zeros(nx), np.eye(nx)[:, :2])
    reg = feasible_region(ctrl, plane=plane)
    rays = feasible_region(ctrl, plane=plane, method="rays")
    assert reg.area > 0
    assert abs(rays.area - reg.area) <= 1e-3 * reg.area
    assert reg.states.shape == (reg.vertices.shape[0], nx)
    with pytest.raises(robmpc.exceptions.DimensionError, match="plane"):
        feasible_region(ctrl)


def test_sampled_volume_matches_exact_area(di):
    mpc, _ = _nominal(di, 4)
    exact = feasible_region(mpc).area
    box = ([-12.0, -5.0], [12.0, 4.0])
    est = feasible_volume(mpc, box, samples=2000, rng=np.random.default_rng(0))
    assert abs(est.volume - exact) <= 4 * est.stderr
    assert est.box_volume == pytest.approx(24 * 9)


def test_unbounded_region_needs_bounds(di):
    cost = robmpc.QuadraticCost(di.Q, di.R)
    # N = 1 without a terminal set: x1 is only constrained through x1 + x2 + u/2
    ocp = robmpc.OCP(di.model, 1, cost, state_set=di.state_set(), input_set=di.input_set())
    mpc = robmpc.MPC(ocp, solver="clarabel")
    with pytest.raises(robmpc.exceptions.SetError, match="bounds="):
        feasible_region(mpc)
    reg = feasible_region(mpc, bounds=([-20.0, -20.0], [20.0, 20.0]))
    assert reg.area > 0


def test_tightening_margins_match_tube_support_sums(di):
    ctrl = build_controller("tightening", di, 4)
    df = tightening_margins(ctrl)
    K, _, _ = robmpc.dlqr(di.model.A, di.model.B, di.Q, di.R)
    A_K = di.model.A - di.model.B @ K
    # Chisci: margin of x2 <= 2 at stage k is sum_{i<k} h_W((A_K^i)^T e2) = 0.1 ||(A_K^i)^T e2||_1
    e2 = np.array([0.0, 1.0])
    row = int(np.flatnonzero(np.all(np.isclose(di.state_set().H, e2), axis=1))[0])
    for k in range(5):
        expect = sum(0.1 * np.abs(np.linalg.matrix_power(A_K, i).T @ e2).sum() for i in range(k))
        got = df[(df["set"] == "state") & (df["stage"] == k) & (df["row"] == row)]["margin"]
        assert float(got.iloc[0]) == pytest.approx(expect, rel=1e-9, abs=1e-12)


def test_margin_table_lipschitz_growth_and_contraction_saturation():
    # docs/theory.md §1.3 / 1.5 tables: r_N / mu = sum_{i<N} L^i ; s_N / w = (1 - rho^N) / (1 - rho)
    X = robmpc.Polytope.box([-1.0, -1.0], [1.0, 1.0])
    lip = margin_table(robmpc.tubes.LipschitzTube(1.1, 1.0, "2"), 20, X)
    m = lip[(lip["set"] == "state") & (lip["row"] == 0)].set_index("stage")["margin"]
    assert m[20] == pytest.approx(57.27, rel=1e-3)
    ct = robmpc.tubes.ContractionTube(np.eye(2), np.zeros((1, 2)), 0.9, 1.0)
    c = margin_table(ct, 20, X).query("set == 'state' and row == 0").set_index("stage")["margin"]
    assert c[20] == pytest.approx(8.7842, rel=1e-4)


def test_shifted_geometric_mean_and_time_stats():
    assert shifted_geometric_mean([1.0, 1.0, 1.0]) == pytest.approx(1.0)
    v = np.array([1.0, 10.0, 100.0])
    assert shifted_geometric_mean(v, shift=1.0) == pytest.approx(np.exp(np.mean(np.log(v + 1))) - 1)
    with pytest.raises(robmpc.exceptions.ValidationError):
        shifted_geometric_mean([-1.0])
    st = solve_time_stats([1.0, 2.0, 3.0, np.nan])
    assert st["n"] == 3 and st["median"] == 2.0 and st["max"] == 3.0


def test_closed_loop_cost_matches_simulation(di):
    ctrl = build_controller("tube", di, 10)
    W = di.disturbance_set()
    res = robmpc.studies.closed_loop_cost(
        di.model,
        ctrl,
        di.x0,
        12,
        runs=3,
        disturbance=robmpc.VertexDisturbance(W),
        rng=np.random.default_rng(1),
        state_set=di.state_set(),
        input_set=di.input_set(),
    )
    # recompute run 0 by hand from the stored trajectory
    traj = res.result.trajectory(0)
    manual = sum(x @ di.Q @ x + u @ di.R @ u for x, u in zip(traj.states[:-1], traj.inputs))
    assert res.costs[0] == pytest.approx(manual, rel=1e-12)
    assert res.violations == 0  # rigid tube: no violation under vertex disturbances
    assert np.all(res.feasible)


def test_example_system_scaling_and_unknown_names():
    s = example_system("double_integrator", 2.0)
    assert np.allclose(s.w_bound, 0.2)
    with pytest.raises(robmpc.exceptions.OptionError, match="unknown controller"):
        build_controller("nope", s, 3)
    with pytest.raises(robmpc.exceptions.OptionError, match="unknown system"):
        example_system("nope")


def test_region_by_controller_steps_matches_exact_projection(di):
    # rays with the controller's own step (any controller, e.g. nonlinear) as the oracle
    from robmpc.studies import controller_feasibility

    mpc, _ = _nominal(di, 4)
    exact = feasible_region(mpc)
    feas = controller_feasibility(mpc)
    by_steps = feasible_region(
        feas,
        method="rays",
        plane=(np.zeros(2), np.eye(2)),
        bounds=([-20.0, -10.0], [20.0, 10.0]),
        center=[0.0, 0.0],
        ray_tol=1e-6,
        max_rays=256,
    )
    assert abs(by_steps.area - exact.area) <= 2e-3 * exact.area
    assert by_steps.n_problems == feas.count
    with pytest.raises(robmpc.exceptions.ValidationError, match="bounds="):
        feasible_region(feas, method="rays", plane=(np.zeros(2), np.eye(2)))


def test_cstr_open_loop_lipschitz_tube_dies_out_with_the_horizon():
    from robmpc.studies import cstr_horizon_point

    short = cstr_horizon_point("lipschitz", 2, 1e-4, rays=8, max_rays=8, ray_tol=1e-2)
    long = cstr_horizon_point("lipschitz", 8, 1e-4, keep_vertices=False)
    assert short["exists"] and short["area"] > 0 and short["tube_rate"] > 1.0
    assert not long["exists"] and long["area"] == 0.0
