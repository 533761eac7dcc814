"""The nonlinear robust controllers on the zoo plants: bounded construction, clear refusals.

Issue 12, section 2 (construction finishes or is refused clearly; robust controllers keep
the constraints in closed loop). Checked against independent computations: box corners and
counts of the Jacobian samples, contraction rates recomputed with scipy's ``sqrtm`` at every
vertex, Lipschitz tube radii from the closed form, the model's own map at the overflowing
corner, and closed-loop constraint satisfaction under vertex disturbances.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
import scipy.linalg

import robmpc
from benchmarks.zoo import nonlinear_ocp, region_box
from robmpc.controllers.nonlinear import (
    _bounded_subdivisions,
    _input_box,
    _jacobian_samples,
)
from robmpc.exceptions import ModelError, TighteningError, ValidationError
from robmpc.tubes.estimates import _budget_points


def _rates(A: np.ndarray, B: np.ndarray, P: np.ndarray, K: np.ndarray) -> np.ndarray:
    S = scipy.linalg.sqrtm(P).real
    Si = np.linalg.inv(S)
    return np.array([np.linalg.norm(S @ (a - b @ K) @ Si, 2) for a, b in zip(A, B)])


def test_sample_budget_keeps_every_corner_and_the_count_bounded() -> None:
    """nx + nu = 8 (planar quadrotor): 5^8 = 390625 grid points replaced by <= 1024."""
    lo, hi = -np.arange(1.0, 9.0), np.arange(1.0, 9.0) ** 2
    pts, how = _budget_points(lo, hi, 5, 1024, np.random.default_rng(0))
    assert pts.shape[0] <= 1024 and "Sobol" in how
    assert np.all(pts >= lo) and np.all(pts <= hi)
    for c in itertools.product(*zip(lo, hi)):
        assert np.any(np.all(pts == np.array(c), axis=1)), c
    # a grid that fits the budget is kept as it was
    grid, _ = _budget_points(lo[:3], hi[:3], 5, 1024, None)
    assert grid.shape[0] == 125
    with pytest.raises(ValidationError, match="jacobian_samples"):
        _budget_points(lo, hi, 5, 1, None)


def test_working_set_metric_contracts_every_vertex() -> None:
    """Constraint generation: few LMI blocks, yet every vertex contracts at the rate."""
    s = robmpc.systems.load("cartpole")
    ocp = nonlinear_ocp(s)
    A, B, _ = _jacobian_samples(
        s.model, region_box(s), _input_box(ocp), 5, 256, np.random.default_rng(1)
    )
    assert A.shape[0] <= 256
    m = robmpc.tubes.contraction_metric(A, B, max_lmis=8, rho_tol=5e-3)
    assert m.n_lmis < A.shape[0] and m.n_vertices == A.shape[0]
    worst = float(np.max(_rates(A, B, m.P, m.K)))
    assert worst <= m.rate + 1e-6, (worst, m.rate)
    with pytest.raises(ValidationError, match="max_lmis"):
        robmpc.tubes.contraction_metric(A, B, max_lmis=0)


def test_interval_subdivisions_are_bounded() -> None:
    box = (np.zeros(4), np.ones(4))
    ubox = (np.zeros(1), np.ones(1))
    k = _bounded_subdivisions(8, box, ubox)
    assert k**5 <= 4096 < (k + 1) ** 5
    with pytest.raises(ValidationError, match="subdivisions"):
        _bounded_subdivisions(np.array([8, 8, 8, 8, 8]), box, ubox)


@pytest.mark.parametrize("plant", ["kinematic_car", "planar_quadrotor"])
def test_contraction_builds_or_refuses_in_bounded_time(plant: str) -> None:
    """nx + nu = 5 and 8: finished in seconds (the 5^(nx+nu) grid never did)."""
    s = robmpc.systems.load(plant)
    ocp = nonlinear_ocp(s)
    t = time.perf_counter()
    try:
        ctrl = robmpc.ContractionTubeMPC(ocp, s.disturbance_set(), region=region_box(s))
    except TighteningError as exc:
        assert len(str(exc)) > 40
    else:  # built: fresh exact Jacobians contract at the rate (5 % sampling slack)
        rng = np.random.default_rng(7)
        lo, hi = region_box(s)
        ulo, uhi = _input_box(ocp)
        X = rng.uniform(lo, hi, (50, s.nx))
        U = rng.uniform(ulo, uhi, (50, s.nu))
        A, B = s.model.jacobians(X, U)
        assert np.max(_rates(A, B, ctrl.metric.P, ctrl.metric.K)) <= 1.05 * ctrl.rho
    assert time.perf_counter() - t < 60.0


def test_overflowing_region_is_refused_naming_the_point_and_region() -> None:
    """Physical CSTR over its whole state box: RK4 (dt = 0.1) diverges at (1, 400 K)."""
    s = robmpc.systems.load("cstr_physical")
    ocp = nonlinear_ocp(s)
    # independent: the model's own map is not sensible at that corner
    with np.errstate(all="ignore"):
        corner = s.model.step(np.array([1.0, 400.0]), np.array([330.0]))
    assert not np.all(np.abs(corner) < 1e6)
    with pytest.raises(ModelError, match="region=") as info:
        robmpc.LipschitzTubeMPC(ocp, s.disturbance_set(), region=(s.x_lb, s.x_ub))
    msg = str(info.value)
    assert "x = [" in msg and "smaller region" in msg


def test_lipschitz_refusal_gives_the_stage_and_the_horizon_that_works() -> None:
    """Van der Pol: r_k = mu (L^k - 1)/(L - 1) against the region's half-width."""
    s = robmpc.systems.load("van_der_pol")
    ocp = nonlinear_ocp(s)
    box = region_box(s)
    L = 1.12
    W = s.disturbance_set()
    E = np.asarray(getattr(s.model, "E", np.eye(s.nx)), float)
    Wv = np.array(list(itertools.product(*[(-b, b) for b in np.asarray(s.w_bound, float)])))
    mu = max(np.linalg.norm(E @ w) for w in Wv)
    lo = np.maximum(box[0], s.x_lb)
    hi = np.minimum(box[1], s.x_ub)
    room = float(np.min(np.minimum(hi - s.x_ref, s.x_ref - lo)))
    r = mu * (L ** np.arange(ocp.horizon + 1) - 1) / (L - 1)
    k_star = int(np.argmax(r > room))
    assert 1 < k_star <= ocp.horizon
    with pytest.raises(TighteningError) as info:
        robmpc.LipschitzTubeMPC(ocp, W, L=L, region=box)
    msg = str(info.value)
    assert f"stage {k_star} " in msg and f"N <= {k_star - 1}" in msg, msg
    # with that horizon the tube fits (the construction may still refuse the terminal set)
    try:
        short = robmpc.OCP(
            s.model,
            k_star - 1,
            robmpc.QuadraticCost(s.Q, s.R),
            state_set=s.state_set(),
            input_set=s.input_set(),
            state_reference=s.x_ref,
            input_reference=s.u_ref,
        )
        robmpc.LipschitzTubeMPC(short, W, L=L, region=box)
    except TighteningError as exc:
        assert "outgrows" not in str(exc)


def test_built_lipschitz_tube_keeps_the_constraints_under_vertex_disturbances() -> None:
    s = robmpc.systems.load("two_tank")
    ocp = nonlinear_ocp(s)
    box = region_box(s)
    ctrl = robmpc.LipschitzTubeMPC(ocp, s.disturbance_set(), region=box)
    x0 = np.asarray(s.x_ref, float)
    res = robmpc.monte_carlo(
        s.model,
        ctrl,
        np.array([x0, x0]),
        12,
        disturbance=robmpc.VertexDisturbance(s.disturbance_set()),
        rng=np.random.default_rng(3),
    )
    v = res.violations(s.state_set(), s.input_set())
    assert v.count == 0, (v.max_state, v.max_input)
    # and the states stayed in the region where L holds
    Xs = np.asarray(res.states).reshape(-1, s.nx)
    assert np.all(Xs >= box[0] - 1e-9) and np.all(Xs <= box[1] + 1e-9)


def test_built_contraction_tube_keeps_the_constraints_under_vertex_disturbances() -> None:
    s = robmpc.systems.load("pendulum_drag")
    ocp = nonlinear_ocp(s)
    ctrl = robmpc.ContractionTubeMPC(ocp, s.disturbance_set(), region=region_box(s))
    starts = [np.asarray(s.x_ref, float)]
    near = s.extra.get("initial_states", {}).get("near")
    if near is not None:
        starts.append(np.asarray(near, float))
    res = robmpc.monte_carlo(
        s.model,
        ctrl,
        np.array(starts * 2),
        10,
        disturbance=robmpc.VertexDisturbance(s.disturbance_set()),
        rng=np.random.default_rng(5),
    )
    v = res.violations(s.state_set(), s.input_set())
    assert v.count == 0, (v.max_state, v.max_input)


def test_contraction_refusal_names_the_first_empty_stage() -> None:
    """Kinematic car: the stage where ||P^(-1/2) F_j|| s_k empties the box, by hand."""
    s = robmpc.systems.load("kinematic_car")
    ocp = nonlinear_ocp(s)
    box = region_box(s)
    A, B, _ = _jacobian_samples(s.model, box, _input_box(ocp), 3, 64, np.random.default_rng(2))
    m = robmpc.tubes.contraction_metric(A, B, rho_tol=1e-2)
    S = scipy.linalg.sqrtm(m.P).real
    E = np.asarray(getattr(s.model, "E", np.eye(s.nx)), float)
    Wv = np.array(list(itertools.product(*[(-b, b) for b in np.asarray(s.w_bound, float)])))
    w_bar = max(np.linalg.norm(S @ E @ w) for w in Wv)
    c = np.linalg.norm(np.linalg.inv(S), axis=0)  # ||P^(-1/2) e_i||_2 (box rows are +-e_i)
    lo, hi = np.maximum(box[0], s.x_lb), np.minimum(box[1], s.x_ub)
    rate = m.rate
    k_star = None
    for k in range(1, ocp.horizon + 1):
        s_k = w_bar * (1 - rate**k) / (1 - rate)
        if np.any(hi - lo < 2 * c * s_k):
            k_star = k
            break
    assert k_star is not None  # on this plant the tube does empty the box (at stage 2)
    try:
        robmpc.ContractionTubeMPC(ocp, s.disturbance_set(), metric=m, region=box)
    except TighteningError as exc:
        if k_star is None:
            assert "outgrows" not in str(exc)
        else:
            assert f"at stage {k_star}:" in str(exc), (k_star, str(exc))
    else:
        assert k_star is None


def test_contraction_backs_off_the_rate_when_the_smallest_does_not_fit() -> None:
    """Van der Pol: refused at the smallest rate; a larger one builds and is robust."""
    s = robmpc.systems.load("van_der_pol")
    ocp = nonlinear_ocp(s)
    box = region_box(s)
    ctrl = robmpc.ContractionTubeMPC(ocp, s.disturbance_set(), region=box)
    assert "backed off" in ctrl.metric_method
    rng = np.random.default_rng(11)
    ulo, uhi = _input_box(ocp)
    X = rng.uniform(box[0], box[1], (60, s.nx))
    U = rng.uniform(ulo, uhi, (60, s.nu))
    A, B = s.model.jacobians(X, U)
    assert np.max(_rates(A, B, ctrl.metric.P, ctrl.metric.K)) <= 1.05 * ctrl.rho
    x0 = np.asarray(s.x_ref, float)
    res = robmpc.monte_carlo(
        s.model,
        ctrl,
        np.array([x0, x0, x0]),
        10,
        disturbance=robmpc.VertexDisturbance(s.disturbance_set()),
        rng=np.random.default_rng(6),
    )
    v = res.violations(s.state_set(), s.input_set())
    assert v.count == 0, (v.max_state, v.max_input)
