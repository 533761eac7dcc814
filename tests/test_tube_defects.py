"""TubeMPC and invariant-set defects of issue 12, section 3, items 3, 4, 5 and 10.

Every check is independent of robmpc's own set code: support functions are recomputed by
HiGHS LPs (``scipy.optimize.linprog``) on the lifted form ``Z = {sum_i G_i w_i : w_i in W}``
or on an H-representation, or in closed form for boxes.

* Item 3: a DC motor (nx = 3, box W on every state) builds in bounded time; its Z is RPI, the
  tightened sets equal ``X ⊖ Z`` and the closed loop under vertex disturbances stays in X, U.
* Item 4: a flat ``E W`` (E of shape (nx, 1)) gives an RPI set, full-dimensional or not.
* Item 5: a user Z that is not RPI is refused; a true RPI set is accepted.
* Item 10: the error messages name the slow pole, and a small W no longer breaks the
  contraction LMI.
"""

from __future__ import annotations

import re
import time
from typing import Any

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linprog

import robmpc
from robmpc import OCP, LinearModel, Polytope, QuadraticCost, TighteningError, TubeMPC, mrpi_outer
from robmpc.exceptions import SetError
from robmpc.systems import double_integrator
from robmpc.tightening import contraction_metric


# ----------------------------------------------------------------------------- helpers
def dc_motor(dt: float = 0.1, E: np.ndarray | None = None) -> LinearModel:
    """Armature-controlled DC motor, x = (angle, speed, current), ZOH (by scipy's expm).

    J = 0.01 kg m^2, b = 0.1 N m s, K = 0.01 N m/A, R = 1 Ohm, L = 0.5 H.
    """
    J, b, K, R, L = 0.01, 0.1, 0.01, 1.0, 0.5
    Ac = np.array([[0, 1, 0], [0, -b / J, K / J], [0, -K / L, -R / L]])
    Bc = np.array([[0.0], [0.0], [1 / L]])
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = Ac, Bc
    Phi = scipy.linalg.expm(M * dt)
    return LinearModel(Phi[:3, :3], Phi[:3, 3:], E=E)


X_DC = Polytope.box([-10, -20, -5], [10, 20, 5])
U_DC = Polytope.box([-12], [12])
Q_DC = np.diag([3000.0, 1.0, 1.0])


def dc_ocp(model: LinearModel) -> OCP:
    return OCP(model, 10, QuadraticCost(Q_DC, np.eye(1)), X_DC, U_DC)


def lifted_support(G: np.ndarray, HW: np.ndarray, hW: np.ndarray, d: np.ndarray) -> float:
    """max d^T sum_i G_i w_i s.t. H_W w_i <= h_W, one HiGHS LP (independent of robmpc)."""
    s = G.shape[0]
    c = -np.concatenate([G[i].T @ d for i in range(s)])
    A_ub = scipy.linalg.block_diag(*[HW] * s)
    res = linprog(c, A_ub=A_ub, b_ub=np.tile(hW, s), bounds=(None, None), method="highs")
    assert res.status == 0, res.message
    return -float(res.fun)


def hrep_support(H: np.ndarray, h: np.ndarray, d: np.ndarray) -> float:
    res = linprog(-d, A_ub=H, b_ub=h, bounds=(None, None), method="highs")
    assert res.status == 0, res.message
    return -float(res.fun)


def box_support(D: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    D = np.atleast_2d(D)
    return np.sum(np.maximum(D * lo, D * hi), axis=1)


def directions(n: int, k: int, seed: int) -> np.ndarray:
    I = np.eye(n)
    rng = np.random.default_rng(seed)
    return np.vstack([I, -I, rng.normal(size=(k, n))])


def our_generators(Z: robmpc.sets.OuterMRPI) -> np.ndarray:
    """``G_i = (1 - alpha)^{-1} A^i E`` rebuilt from the recursion's s, alpha, A, E."""
    A = Z.A_cl
    E = np.eye(A.shape[0]) if Z.E is None else Z.E
    return np.array([np.linalg.matrix_power(A, i) @ E for i in range(Z.s)]) / (1 - Z.alpha)


# ------------------------------------------------------------------------ item 3: DC motor
@pytest.fixture(scope="module")
def dc_tube() -> tuple[TubeMPC, float]:
    ocp = dc_ocp(dc_motor())
    W = Polytope.box(-0.01 * np.ones(3), 0.01 * np.ones(3))
    t0 = time.perf_counter()
    tube = TubeMPC(ocp, W, solver="clarabel")
    return tube, time.perf_counter() - t0


def test_dc_motor_builds_in_bounded_time(dc_tube: tuple[TubeMPC, float]) -> None:
    tube, seconds = dc_tube
    # The H-representation of this Z has about 14 000 facets (48 terms); the default
    # switches to the lifted x - z0 in Z instead of enumerating them.
    assert tube.Z.s >= 40
    assert isinstance(tube.initial_set, robmpc.ocp.LiftedSet) and tube.Z_polytope is None
    assert seconds < 60.0


def test_dc_motor_z_is_rpi_by_independent_lps(dc_tube: tuple[TubeMPC, float]) -> None:
    tube, _ = dc_tube
    A_K = tube.A_K
    G = tube.initial_set.generators
    np.testing.assert_allclose(G, our_generators(tube.Z), rtol=1e-12, atol=1e-15)
    HW, hW = np.vstack([np.eye(3), -np.eye(3)]), 0.01 * np.ones(6)
    # RKKM05's lemma: A_K^s W within alpha W gives A_K Z + W within Z. Check the inclusion
    # by one LP per facet of W.
    As = np.linalg.matrix_power(A_K, tube.Z.s)
    for f, g in zip(HW, hW):
        assert hrep_support(HW, hW, As.T @ f) <= tube.Z.alpha * g * (1 + 1e-9)
    # And the support inequality h_Z(A_K^T d) + h_W(d) <= h_Z(d) in sampled directions.
    for d in directions(3, 12, seed=0):
        lhs = lifted_support(G, HW, hW, A_K.T @ d) + 0.01 * np.abs(d).sum()
        assert lhs <= lifted_support(G, HW, hW, d) * (1 + 1e-9) + 1e-12


def test_dc_motor_tightened_sets_equal_x_minus_z(dc_tube: tuple[TubeMPC, float]) -> None:
    tube, _ = dc_tube
    G = tube.initial_set.generators
    HW, hW = np.vstack([np.eye(3), -np.eye(3)]), 0.01 * np.ones(6)
    F, f = np.asarray(X_DC.H), np.asarray(X_DC.h)
    hZ = np.array([lifted_support(G, HW, hW, row) for row in F])
    np.testing.assert_allclose(tube.tightened_state_set.h, f - hZ, rtol=1e-9, atol=1e-12)
    Gu, gu = np.asarray(U_DC.H), np.asarray(U_DC.h)
    hKZ = np.array([lifted_support(G, HW, hW, -tube.K.T @ row) for row in Gu])
    np.testing.assert_allclose(tube.tightened_input_set.h, gu - hKZ, rtol=1e-9, atol=1e-12)


def test_dc_motor_closed_loop_has_no_violations(dc_tube: tuple[TubeMPC, float]) -> None:
    tube, _ = dc_tube
    plant = tube.ocp.model
    W = Polytope.box(-0.01 * np.ones(3), 0.01 * np.ones(3))
    x0 = np.array([0.4, 0.0, 0.0])
    assert tube.step(x0).status.is_success
    rng = np.random.default_rng(7)
    for _ in range(6):
        traj = robmpc.simulate(plant, tube, x0, 25, robmpc.VertexDisturbance(W), rng=rng)
        assert not np.any(traj.fallbacks)
        assert np.all(X_DC.contains(traj.states, tol=1e-6))
        assert np.all(U_DC.contains(traj.inputs, tol=1e-6))


def test_hrep_vertex_enumeration_is_bounded() -> None:
    # Asking for the H-representation of the same Z is refused quickly with a clear error
    # (vertex budget), not a 15 GB SVD.
    m = dc_motor()
    K, _, _ = robmpc.dlqr(m.A, m.B, Q_DC, np.eye(1))
    A = m.A - m.B @ K
    Z = mrpi_outer(A, Polytope.box(-0.01 * np.ones(3), 0.01 * np.ones(3)))
    t0 = time.perf_counter()
    with pytest.raises(SetError, match="max_vertices"):
        Z.to_polytope(max_vertices=500)
    assert time.perf_counter() - t0 < 30.0


def test_hull_of_a_large_point_cloud_is_cheap() -> None:
    # The hull of 40 000 points of a flat set (a square in R^3) needs only the n right
    # singular vectors; the full SVD would need a 40 000 x 40 000 factor (12.8 GB).
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-1, 1, size=(40_000, 2)), np.zeros(40_000)])
    P = np.vstack([P, [[1, 1, 0], [1, -1, 0], [-1, 1, 0], [-1, -1, 0]]])
    S = Polytope.from_vertices(P)
    V = S.vertices()
    assert sorted(map(tuple, np.round(V, 12))) == [(-1, -1, 0), (-1, 1, 0), (1, -1, 0), (1, 1, 0)]
    assert S.contains([0.5, 0.5, 0.0]) and not S.contains([0.5, 0.5, 1e-3])


# ------------------------------------------------------------------ item 4: flat E W
def test_flat_disturbance_dc_motor_gives_an_rpi_tube() -> None:
    E = np.array([[0.0], [1.0], [0.0]])
    ocp = dc_ocp(dc_motor(E=E))
    W = Polytope.box([-1e-3], [1e-3])
    tube = TubeMPC(ocp, W, solver="clarabel")
    Z = tube.Z
    A_K = tube.A_K
    # Lifted form Z = {sum_i G_i v_i : v_i in V}; rebuild V (W x [-1, 1]^3 when inflated) and
    # check h_Z(A_K^T d) + h_{EW}(d) <= h_Z(d) by LPs, h_{EW}(d) = 1e-3 |E^T d|.
    G = tube.initial_set.generators
    HV, hV = np.asarray(Z.W.H), np.asarray(Z.W.h)
    assert G.shape[2] == HV.shape[1]
    for d in directions(3, 12, seed=1):
        lhs = lifted_support(G, HV, hV, A_K.T @ d) + 1e-3 * abs(float(E[:, 0] @ d))
        assert lhs <= lifted_support(G, HV, hV, d) + 1e-12
    # Accuracy: F_inf within Z within F_inf + eps (inf-norm), F_inf by a long partial sum.
    for d in directions(3, 6, seed=2):
        F_long = sum(
            1e-3 * abs(float(E[:, 0] @ np.linalg.matrix_power(A_K, i).T @ d)) for i in range(400)
        )
        hZ = lifted_support(G, HV, hV, d)
        assert F_long - 1e-12 <= hZ <= F_long + Z.eps * np.abs(d).sum() + 1e-12
    x0 = np.array([0.4, 0.0, 0.0])
    rng = np.random.default_rng(3)
    for _ in range(3):
        traj = robmpc.simulate(ocp.model, tube, x0, 20, robmpc.VertexDisturbance(W), rng=rng)
        assert not np.any(traj.fallbacks)
        assert np.all(X_DC.contains(traj.states, tol=1e-6))
        assert np.all(U_DC.contains(traj.inputs, tol=1e-6))


def test_flat_disturbance_with_a_lower_dimensional_mrpi() -> None:
    # x2 is never disturbed: the mRPI set is the segment {|x1| <= 1e-3 / (1 - 0.5)} x {0}.
    A = np.diag([0.5, 0.8])
    E = np.array([[1.0], [0.0]])
    W = Polytope.box([-1e-3], [1e-3])
    Z = mrpi_outer(A, W, E=E)
    P = Z.to_polytope()
    H, h = np.asarray(P.H), np.asarray(P.h)
    for Hi, hi in zip(H, h):  # every facet: h_Z(A^T H_i) + h_EW(H_i) <= h_i
        assert hrep_support(H, h, A.T @ Hi) + 1e-3 * abs(Hi[0]) <= hi + 1e-12
    # Within eps of the segment in the inf-norm, and containing it.
    assert hrep_support(H, h, np.array([1.0, 0.0])) >= 2e-3 - 1e-12
    assert hrep_support(H, h, np.array([1.0, 0.0])) <= 2e-3 + Z.eps
    assert hrep_support(H, h, np.array([0.0, 1.0])) <= Z.eps
    # The same disturbance given as the flat polytope E W in state coordinates.
    Z2 = mrpi_outer(A, W.affine_map(E))
    D = directions(2, 20, seed=5)
    F_long = sum(1e-3 * np.abs(D @ np.linalg.matrix_power(A, i) @ E[:, 0]) for i in range(200))
    h2 = Z2.support(D)
    assert np.all(h2 >= F_long - 1e-12)
    assert np.all(h2 <= F_long + Z2.eps * np.abs(D).sum(axis=1) + 1e-12)


def test_product_polytope_support_is_the_sum() -> None:
    P = Polytope.from_vertices([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    Q = Polytope([[1.0], [-1.0]], [3.0, 1.0])
    R = Polytope.product(P, Q)
    for d in directions(3, 10, seed=6):
        ref = hrep_support(np.asarray(P.H), np.asarray(P.h), d[:2]) + max(3 * d[2], -d[2])
        assert R.support(d) == pytest.approx(ref, abs=1e-9)
        assert hrep_support(np.asarray(R.H), np.asarray(R.h), d) == pytest.approx(ref, abs=1e-9)


def test_flat_disturbance_double_integrator_hrep_is_rpi() -> None:
    sys_ = double_integrator()
    model = LinearModel(sys_.model.A, sys_.model.B, E=[[0.0], [1.0]])
    ocp = OCP(model, 9, QuadraticCost(sys_.Q, sys_.R), sys_.state_set(), sys_.input_set())
    tube = TubeMPC(ocp, Polytope.box([-0.1], [0.1]), solver="clarabel")
    assert tube.Z_polytope is not None
    H, h = np.asarray(tube.Z_polytope.H), np.asarray(tube.Z_polytope.h)
    for Hi, hi in zip(H, h):
        assert hrep_support(H, h, tube.A_K.T @ Hi) + 0.1 * abs(Hi[1]) <= hi + 1e-10


def test_origin_on_the_boundary_of_w_gives_an_rpi_set() -> None:
    A = np.array([[0.6, 0.4], [-0.2, 0.7]])
    lo, hi = np.array([0.0, -0.1]), np.array([0.2, 0.1])
    Z = mrpi_outer(A, Polytope.box(lo, hi))
    P = Z.to_polytope()
    H, h = np.asarray(P.H), np.asarray(P.h)
    for Hi, hz in zip(H, h):
        assert hrep_support(H, h, A.T @ Hi) + box_support(Hi, lo, hi)[0] <= hz + 1e-12


# ------------------------------------------------------------------ item 5: user Z
@pytest.fixture(scope="module")
def di_ocp() -> OCP:
    s = double_integrator()
    return OCP(s.model, s.horizon, QuadraticCost(s.Q, s.R), s.state_set(), s.input_set())


def test_user_z_that_is_not_rpi_is_refused(di_ocp: OCP) -> None:
    W = double_integrator().disturbance_set()
    tiny = Polytope.box([-1e-3, -1e-3], [1e-3, 1e-3])
    with pytest.raises(TighteningError, match=r"not robustly positively invariant.*row"):
        TubeMPC(di_ocp, W, Z=tiny)


def test_user_z_that_is_rpi_is_accepted(di_ocp: OCP) -> None:
    W = double_integrator().disturbance_set()
    default = TubeMPC(di_ocp, W, solver="clarabel")
    # 1.05 Z is RPI too (A_K (cZ) + W within c (A_K Z + W) for c >= 1); check independently.
    Zp = default.Z_polytope.scale(1.05)
    H, h = np.asarray(Zp.H), np.asarray(Zp.h)
    for Hi, hi in zip(H, h):
        assert hrep_support(H, h, default.A_K.T @ Hi) + 0.1 * np.abs(Hi).sum() <= hi + 1e-10
    tube = TubeMPC(di_ocp, W, Z=Zp, solver="clarabel")
    assert tube.step(double_integrator().x0).status.is_success


def test_user_z_slightly_too_small_is_refused(di_ocp: OCP) -> None:
    W = double_integrator().disturbance_set()
    Zp = TubeMPC(di_ocp, W, solver="clarabel").Z_polytope.scale(0.9)
    with pytest.raises(TighteningError, match="by "):
        TubeMPC(di_ocp, W, Z=Zp)


# ------------------------------------------------------------------ item 10: messages
def test_mrpi_slow_pole_message_names_the_pole() -> None:
    A = np.diag([0.99, 0.5])
    W = Polytope.box([-1.0, -1.0], [1.0, 1.0])
    with pytest.raises(SetError, match=r"modulus 0\.99\b.*faster") as info:
        mrpi_outer(A, W, max_s=50)
    assert "LQR" in str(info.value)
    # The s it predicts is right: with max_s at that value the recursion succeeds.
    s_pred = int(re.search(r"about s = (\d+)", str(info.value)).group(1))
    assert abs(mrpi_outer(A, W, max_s=2 * s_pred).s - s_pred) <= 0.05 * s_pred + 2


def _tightening_metric(wb: float) -> tuple[Any, np.ndarray, np.ndarray]:
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    F = np.array([[0.0, 0.5], [0.1, 0.0], [-0.1, 0.0]])
    G = np.array([[1.0], [-1.0]])
    W = Polytope.box([-wb, -wb], [wb, wb])
    return contraction_metric(A, B, rho=0.9, objective="tightening", W=W, F=F, G=G), A, B


def objective(m: Any) -> float:
    F = np.array([[0.0, 0.5], [0.1, 0.0], [-0.1, 0.0]])
    G = np.array([[1.0], [-1.0]])
    Pinv = np.linalg.inv(m.P)
    rows = np.vstack([F, G @ m.K])
    return float(np.max(np.einsum("ki,ij,kj->k", rows, Pinv, rows)))


def test_contraction_metric_small_w() -> None:
    small, A, B = _tightening_metric(1e-3)
    big, _, _ = _tightening_metric(1e-1)
    # Rate certified independently with numpy: ||P^1/2 (A - B K) P^-1/2||_2 <= 0.9.
    S = scipy.linalg.sqrtm(small.P).real
    rate = np.linalg.norm(S @ (A - B @ small.K) @ np.linalg.inv(S), 2)
    assert rate <= 0.9 + 1e-6
    # ||w||_P <= 1 at the vertices of W.
    corners = 1e-3 * np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]])
    assert np.max(np.einsum("ki,ij,kj->k", corners, small.P, corners)) <= 1 + 1e-6
    # The LMI is homogeneous: scaling W by 100 scales the optimal E, hence the optimal
    # objective max_j ||P^-1/2 F_j||^2, ||P^-1/2 K^T G_j||^2, by 1e4.
    assert objective(small) * 1e4 == pytest.approx(objective(big), rel=1e-3)


def test_contraction_metric_infeasible_message_is_about_the_plant() -> None:
    # An unstable mode that the input cannot move: no K gives rate 0.9.
    A = np.diag([1.2, 0.5])
    B = np.array([[0.0], [1.0]])
    W = Polytope.box([-1e-2, -1e-2], [1e-2, 1e-2])
    with pytest.raises(TighteningError, match=r"stabilizable") as info:
        contraction_metric(A, B, rho=0.9, objective="tightening", W=W, F=np.eye(2))
    assert "Jacobian" not in str(info.value)


def test_tube_mpc_slow_pole_message_and_max_s() -> None:
    ocp = dc_ocp(dc_motor())
    W = Polytope.box(-0.01 * np.ones(3), 0.01 * np.ones(3))
    K, _, _ = robmpc.dlqr(ocp.A, ocp.B, Q_DC, np.eye(1))
    r = float(np.max(np.abs(np.linalg.eigvals(ocp.A - ocp.B @ K))))
    with pytest.raises(SetError, match=rf"max_s = 20\b.*modulus {r:.6g}.*faster feedback K"):
        TubeMPC(ocp, W, solver="clarabel", max_s=20)
