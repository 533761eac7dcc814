"""Ellipsoidal tubes designed by LMIs (docs/theory.md §10): design, tightening, SOCP, closed loop.

Oracles: the LMI of §10.1 evaluated with numpy eigenvalues at the returned (P, K); sampling of
A_K e + E w for e on the boundary of Z; numpy norms for the tightening; an independent cvxpy
formulation solved by ECOS (robmpc uses clarabel); Monte Carlo constraint satisfaction.
"""

from __future__ import annotations

import numpy as np
import pytest

cp = pytest.importorskip("cvxpy")

from robmpc import OCP, LinearModel, QuadraticCost  # noqa: E402
from robmpc.controllers import EllipsoidalTubeMPC, TubeMPC  # noqa: E402
from robmpc.exceptions import RobMPCError, SetError, TighteningError, ValidationError  # noqa: E402
from robmpc.sets import Ellipsoid, Polytope  # noqa: E402
from robmpc.status import Status  # noqa: E402
from robmpc.studies import feasible_region  # noqa: E402
from robmpc.tubes import design_ellipsoidal_tube, ellipsoid_rpi_margin  # noqa: E402

A = np.array([[1.0, 1.0], [0.0, 1.0]])
B = np.array([[0.5], [1.0]])
W = Polytope.box([-0.1, -0.1], [0.1, 0.1])
X = Polytope.box([-5.0, -2.0], [5.0, 2.0])
U = Polytope.box([-1.0], [1.0])
N = 8


def _ocp(E=None):
    return OCP(LinearModel(A, B, E), N, QuadraticCost(np.eye(2), np.eye(1)), X, U)


@pytest.fixture(scope="module")
def ctrl():
    return EllipsoidalTubeMPC(_ocp(), W, rate=0.8, preset="high")


def _inv_sqrt_norm(P, C):
    """``||P^{-1/2} c||`` row-wise, as ``sqrt(c^T P^{-1} c)`` (numpy solve)."""
    return np.sqrt(np.einsum("ij,ji->i", C, np.linalg.solve(P, C.T)))


def _lmi_matrices(d, Wv, lam):
    """The LMI (10.2) at ``Q = delta_lmi^2 P^{-1}``, ``Y = -K Q`` for each vertex."""
    Q = d.delta_lmi**2 * np.linalg.inv(d.P)
    Y = -d.K @ Q
    AQBY = A @ Q + B @ Y
    out = []
    for w in Wv:
        w = w[:, None]
        out.append(
            np.block(
                [
                    [lam**2 * Q, np.zeros((2, 1)), AQBY.T],
                    [np.zeros((1, 2)), np.array([[1 - lam**2]]), w.T],
                    [AQBY, w, Q],
                ]
            )
        )
    return Q, out


# -- (a) the design against the LMI, by sampling, and the tightening ------------------------


@pytest.mark.parametrize("rate", [0.6, 0.8, 0.95])
def test_design_satisfies_the_lmi(rate):
    d = design_ellipsoidal_tube(A, B, W, rate=rate, state_set=X, input_set=U)
    Q, mats = _lmi_matrices(d, W.vertices(), rate)
    scale = np.max(np.abs(Q))
    for M in mats:
        assert np.linalg.eigvalsh(0.5 * (M + M.T))[0] >= -1e-7 * scale
    # contraction: A_K^T P A_K <= rate^2 P
    AK = A - B @ d.K
    C = rate**2 * d.P - AK.T @ d.P @ AK
    assert np.linalg.eigvalsh(0.5 * (C + C.T))[0] >= -1e-7 * np.max(np.abs(d.P))
    assert d.contraction <= rate + 1e-6
    # normalization: max_w ||w||_P = 1, and 1 <= delta <= min(delta_lmi, 1 / (1 - rate))
    wP = np.sqrt(np.einsum("ij,jk,ik->i", W.vertices(), d.P, W.vertices()))
    assert np.max(wP) == pytest.approx(1.0, rel=1e-9)
    assert 1.0 <= d.delta <= d.delta_lmi * (1 + 1e-6)
    assert d.delta <= 1.0 / (1.0 - d.contraction) + 1e-6


@pytest.mark.parametrize("kind", ["polytope", "ellipsoid"])
def test_tube_is_rpi_by_sampling(kind):
    rng = np.random.default_rng(1)
    Wset = W if kind == "polytope" else Ellipsoid.ball([0.0, 0.0], 0.1)
    d = design_ellipsoidal_tube(A, B, Wset, rate=0.8, state_set=X, input_set=U)
    AK = A - B @ d.K
    lam, V = np.linalg.eigh(d.P)
    Pis = (V / np.sqrt(lam)) @ V.T  # P^{-1/2}
    th = rng.uniform(0, 2 * np.pi, 4000)
    e = d.delta * np.c_[np.cos(th), np.sin(th)] @ Pis.T  # on the boundary of Z
    if kind == "polytope":
        ws = W.vertices()
    else:
        ph = rng.uniform(0, 2 * np.pi, 200)
        ws = 0.1 * np.c_[np.cos(ph), np.sin(ph)]
    worst = 0.0
    for w in ws:
        nxt = e @ AK.T + w
        worst = max(worst, float(np.max(np.einsum("ij,jk,ik->i", nxt, d.P, nxt))))
    assert worst <= d.delta**2 * (1 + 1e-8)
    if kind == "polytope":
        # delta is the smallest certified size (exact S-lemma test): the sample nearly touches
        assert worst >= 0.995 * d.delta**2
        assert ellipsoid_rpi_margin(AK, d.P, 0.98 * d.delta, W) < 0


def test_tightening_against_numpy(ctrl):
    d = ctrl.design
    F, f = np.asarray(X.H), np.asarray(X.h)
    G, g = np.asarray(U.H), np.asarray(U.h)
    mu = d.delta * _inv_sqrt_norm(d.P, F)
    nu = d.delta * _inv_sqrt_norm(d.P, G @ d.K)
    np.testing.assert_allclose(ctrl.state_margins, np.tile(mu, (N + 1, 1)), rtol=1e-12)
    np.testing.assert_allclose(ctrl.input_margins, np.tile(nu, (N, 1)), rtol=1e-12)
    np.testing.assert_allclose(ctrl.tightened_state_set.h, f - mu, rtol=1e-12)
    np.testing.assert_allclose(ctrl.tightened_input_set.h, g - nu, rtol=1e-12)
    assert ctrl.terminal_excess <= 1e-7
    assert ctrl.transcription.initial_cone is not None
    assert ctrl.solver.program.cones  # an SOCP


# -- (b) Monte Carlo closed loop -------------------------------------------------------------


@pytest.mark.parametrize("sampler", ["vertex", "uniform"])
def test_monte_carlo_no_violations(ctrl, sampler):
    rng = np.random.default_rng(7 if sampler == "vertex" else 8)
    Ph, d = ctrl.design.P, ctrl.design.delta
    x0s = [np.array([-4.0, 1.5]), np.array([4.0, -1.0]), np.array([-2.5, -1.5])]
    n_steps = n_viol = 0
    for run in range(12):
        x = x0s[run % 3] + rng.uniform(-0.2, 0.2, 2)
        ctrl.reset()
        for _ in range(20):
            st = ctrl.step(x)
            assert st.status is Status.OPTIMAL and not st.fallback  # recursive feasibility
            z0 = st.plan.states[0]
            e = x - z0
            assert e @ Ph @ e <= d * d * (1 + 1e-6)  # x in z_0 + Z
            if sampler == "vertex":
                w = rng.choice([-0.1, 0.1], size=2)
            else:
                w = rng.uniform(-0.1, 0.1, size=2)
            n_viol += int(not U.contains(st.u, tol=1e-7))
            x = A @ x + B @ st.u + w
            n_viol += int(not X.contains(x, tol=1e-7))
            n_steps += 1
    assert n_steps == 240
    assert n_viol == 0


# -- (c) the first input against an independent cvxpy formulation (ECOS) ---------------------


@pytest.mark.parametrize("form", ["sparse", "condensed"])
def test_first_input_matches_independent_cvxpy(ctrl, form):
    from scipy.linalg import solve_discrete_are

    c = ctrl if form == "sparse" else ctrl.with_solver("auto", form="condensed", preset="high")
    d = c.design
    Pf = solve_discrete_are(A, B, np.eye(2), np.eye(1))
    lam, V = np.linalg.eigh(d.P)
    Ph = (V * np.sqrt(lam)) @ V.T
    F, f = np.asarray(X.H), np.asarray(X.h)
    G, g = np.asarray(U.H), np.asarray(U.h)
    fb = f - d.delta * _inv_sqrt_norm(d.P, F)
    gb = g - d.delta * _inv_sqrt_norm(d.P, G @ d.K)
    Hf, hf = np.asarray(c.terminal_set.H), np.asarray(c.terminal_set.h)
    z = cp.Variable((N + 1, 2))
    v = cp.Variable((N, 1))
    xp = cp.Parameter(2)
    cost = sum(cp.sum_squares(z[k]) + cp.sum_squares(v[k]) for k in range(N))
    cost += cp.quad_form(z[N], 0.5 * (Pf + Pf.T))
    cons = [cp.norm(Ph @ (xp - z[0])) <= d.delta]
    cons += [z[k + 1] == A @ z[k] + B @ v[k] for k in range(N)]
    cons += [F @ z[k] <= fb for k in range(N + 1)]
    cons += [G @ v[k] <= gb for k in range(N)]
    cons += [Hf @ z[N] <= hf]
    prob = cp.Problem(cp.Minimize(cost), cons)
    for x in ([-4.0, 1.5], [3.0, -1.2], [0.3, 0.2], [-1.0, 1.9]):
        xp.value = np.asarray(x)
        prob.solve(solver="ECOS", abstol=1e-10, reltol=1e-10, feastol=1e-10, max_iters=500)
        assert prob.status == cp.OPTIMAL
        u_ref = v.value[0] - d.K @ (np.asarray(x) - z.value[0])
        st = c.step(np.asarray(x))
        assert st.status is Status.OPTIMAL
        np.testing.assert_allclose(st.u, u_ref, atol=1e-6)


def test_cvxpy_route_and_given_tube_in_tube_mpc(ctrl):
    d = ctrl.design
    t = TubeMPC(_ocp(), W, K=d.K, Z=d.Z, solver="cvxpy:CLARABEL")
    x = np.array([-4.0, 1.5])
    np.testing.assert_allclose(t.step(x).u, ctrl.step(x).u, atol=1e-5)


def test_ocp_with_ellipsoidal_initial_set_is_an_socp():
    Z = Ellipsoid([0.1, 0.0], np.diag([0.04, 0.01]))
    ocp = OCP(LinearModel(A, B), 5, QuadraticCost(np.eye(2), np.eye(1)), X, U, initial_set=Z)
    tr = ocp.transcribe()
    with pytest.raises(SetError, match="program"):
        tr.qp(np.zeros(2))
    prog = tr.program(np.array([1.0, 0.5]))
    from robmpc.backends import solve

    sol = solve(prog, "clarabel", preset="high")
    Xs, _, _ = tr.unpack(sol.x, np.array([1.0, 0.5]))
    r = np.array([1.0, 0.5]) - Xs[0] - Z.center
    # the unconstrained optimum pulls z_0 to 0, so the cone is active
    assert r @ np.linalg.solve(Z.shape, r) == pytest.approx(1.0, abs=1e-6)


# -- (d) bad input ---------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [0.0, 1.0, 1.5, -0.2, "fast"])
def test_rate_outside_unit_interval(rate):
    with pytest.raises(ValidationError, match="rate"):
        design_ellipsoidal_tube(A, B, W, rate=rate)


def test_infeasible_lmi_names_rate():
    A2 = np.diag([1.2, 0.5])
    B2 = np.array([[0.0], [1.0]])  # the mode 1.2 is not controllable
    with pytest.raises(TighteningError, match="rate") as exc:
        design_ellipsoidal_tube(A2, B2, W, rate=0.9)
    assert "stabilizable" in str(exc.value)
    K = np.array([[0.0, 0.1]])  # A - B K = diag(0.9, 0.4) contracts no faster than 0.9
    with pytest.raises(TighteningError, match="rate >"):
        design_ellipsoidal_tube(np.diag([0.9, 0.5]), B2, W, rate=0.5, K=K)


def test_empty_tightened_set():
    big = Polytope.box([-1.5, -1.5], [1.5, 1.5])
    with pytest.raises(TighteningError):
        EllipsoidalTubeMPC(_ocp(), big, rate=0.8)


def test_tube_mpc_rejects_a_non_invariant_ellipsoid(ctrl):
    d = ctrl.design
    with pytest.raises(TighteningError, match="Z is not robustly positively invariant"):
        TubeMPC(_ocp(), W, K=d.K, Z=Ellipsoid([0.0, 0.0], 0.8**2 * d.shape))


def test_off_centre_ellipsoidal_disturbance():
    with pytest.raises(SetError, match="disturbance_set"):
        design_ellipsoidal_tube(A, B, Ellipsoid([0.01, 0.0], 0.01 * np.eye(2)), rate=0.8)


def test_design_for_another_model(ctrl):
    other = OCP(LinearModel(2 * A, B), N, QuadraticCost(np.eye(2), np.eye(1)), X, U)
    with pytest.raises(ValidationError, match="design"):
        EllipsoidalTubeMPC(other, W, design=ctrl.design)


def test_rate_search_is_no_worse_than_fixed_rates():
    best = design_ellipsoidal_tube(A, B, W, rate=None, state_set=X, input_set=U)
    assert 0.05 <= best.rate <= 0.995
    for r in (0.5, 0.8, 0.9):
        d = design_ellipsoidal_tube(A, B, W, rate=r, state_set=X, input_set=U)
        assert best.objective_value <= d.objective_value * (1 + 1e-6)


def test_disturbance_input_matrix_and_scs():
    """x+ = A x + B u + E w with a scalar w; the SDP solved by SCS; the loop stays feasible."""
    E = np.array([[0.0], [1.0]])
    W1 = Polytope.box([-0.15], [0.15])
    ocp = _ocp(E)
    c = EllipsoidalTubeMPC(ocp, W1, rate=0.7, sdp_solver="SCS")
    d = c.design
    AK = A - B @ d.K
    assert ellipsoid_rpi_margin(AK, d.P, d.delta, W1, E) >= 0
    rng = np.random.default_rng(3)
    x = np.array([-4.0, 1.8])
    for _ in range(25):
        st = c.step(x)
        assert st.status is Status.OPTIMAL
        assert U.contains(st.u, tol=1e-7)
        x = A @ x + B @ st.u + E @ rng.choice([-0.15, 0.15], size=1)
        assert X.contains(x, tol=1e-7)


@pytest.mark.parametrize("route", ["cvxpy:CLARABEL", "cvxpy:ECOS", "cvxpy:SCS"])
def test_cvxpy_routes_agree(ctrl, route):
    x = np.array([-4.0, 1.5])
    st = ctrl.with_solver(route).step(x)
    assert st.status is Status.OPTIMAL
    np.testing.assert_allclose(st.u, ctrl.step(x).u, atol=1e-4)


def test_given_terminal_set_is_checked(ctrl):
    Xf = ctrl.terminal_set
    half = Polytope(Xf.H, 0.5 * np.asarray(Xf.h))  # A_K (Xf / 2) = (A_K Xf) / 2: invariant
    ok = EllipsoidalTubeMPC(_ocp().replace(terminal_set=half), W, design=ctrl.design)
    assert ok.terminal_excess <= 1e-9
    with pytest.raises(TighteningError, match="terminal set"):
        EllipsoidalTubeMPC(_ocp().replace(terminal_set=X), W, design=ctrl.design)


def test_ellipsoidal_disturbance_closed_loop():
    """W a disk, w sampled on its boundary; TubeMPC's own S-procedure check accepts Z."""
    Wd = Ellipsoid.ball([0.0, 0.0], 0.1)
    c = EllipsoidalTubeMPC(_ocp(), Wd, rate=0.8)
    rng = np.random.default_rng(11)
    for _run in range(6):
        x = np.array([-4.0, 1.5]) + rng.uniform(-0.2, 0.2, 2)
        c.reset()
        for _ in range(15):
            st = c.step(x)
            assert st.status is Status.OPTIMAL
            assert U.contains(st.u, tol=1e-7)
            ph = rng.uniform(0, 2 * np.pi)
            x = A @ x + B @ st.u + 0.1 * np.array([np.cos(ph), np.sin(ph)])
            assert X.contains(x, tol=1e-7)


def test_hrep_initial_constraint_refused_for_an_ellipsoid(ctrl):
    from robmpc.exceptions import OptionError

    d = ctrl.design
    with pytest.raises(OptionError, match="initial_constraint"):
        TubeMPC(_ocp(), W, K=d.K, Z=d.Z, initial_constraint="hrep")


def test_feasible_region_sees_the_initial_cone(ctrl):
    """The region of an ellipsoidal-tube controller goes through its SOCP (the cone is not a
    linear row): its area is below that of X, and points found feasible are feasible for the
    controller's own step."""
    with pytest.raises(RobMPCError):  # no polyhedral projection of an SOCP's feasible set
        feasible_region(ctrl, method="projection")
    reg = feasible_region(ctrl, method="rays", rays=24, bounds=X, center=np.zeros(2))
    assert reg.area < 0.99 * 40.0  # X = [-5, 5] x [-2, 2]; the tube's tightening cuts into it
    verts = np.asarray(reg.vertices)
    inner = 0.95 * verts  # the region contains the origin and is star-shaped about it
    for v in inner[::4]:
        assert ctrl.step(v).status is Status.OPTIMAL


def test_cvxpy_export_of_the_ellipsoidal_tube(ctrl):
    """``to_cvxpy`` writes the initial cone; solved by ECOS it gives robmpc's first input."""
    cv = ctrl.to_cvxpy()
    x = np.array([-3.0, -1.0])
    cv.x0.value = x
    cv.problem.solve(solver="ECOS", abstol=1e-10, reltol=1e-10, feastol=1e-10)
    assert cv.problem.status == "optimal"
    st = ctrl.step(x)
    z0, v0 = cv.states.value[0], cv.inputs.value[0]
    u_cvx = v0 - ctrl.K @ (x - z0)
    np.testing.assert_allclose(st.u, u_cvx, atol=1e-5)
