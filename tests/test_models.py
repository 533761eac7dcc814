"""Models: ZOH against scipy/python-control, exact RK4 Jacobians, parameter-affine forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal
from _helpers import richardson_jacobian, taylor4

from robmpc.exceptions import DimensionError, ModelError, ValidationError
from robmpc.models import (
    LinearModel,
    LinearParameterAffineModel,
    NonlinearModel,
    ParameterAffineModel,
)

RNG = np.random.default_rng(12345)


# ------------------------------------------------------------------------------------------
# LinearModel
# ------------------------------------------------------------------------------------------


def test_zoh_matches_scipy_cont2discrete_with_E_and_c():
    nx, nu, nw = 3, 2, 2
    Ac = RNG.normal(size=(nx, nx))
    Bc = RNG.normal(size=(nx, nu))
    Ec = RNG.normal(size=(nx, nw))
    cc = RNG.normal(size=nx)
    dt = 0.37
    m = LinearModel.from_continuous(Ac, Bc, dt, Ec=Ec, cc=cc)
    # reference: treat [u, w, 1] as one input held constant over the sample
    Bbig = np.hstack([Bc, Ec, cc[:, None]])
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, Bbig, np.eye(nx), 0), dt, method="zoh")
    np.testing.assert_allclose(m.A, Ad, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(m.B, Bd[:, :nu], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(m.E, Bd[:, nu : nu + nw], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(m.c, Bd[:, -1], rtol=1e-12, atol=1e-13)
    assert (m.nx, m.nu, m.nw, m.dt) == (nx, nu, nw, dt)


def test_zoh_singular_Ac_double_integrator():
    # continuous double integrator: exact ZOH is A=[[1,T],[0,1]], B=[T^2/2, T]
    T = 0.5
    m = LinearModel.from_continuous([[0, 1], [0, 0]], [0, 1], T)
    np.testing.assert_allclose(m.A, [[1, T], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(m.B, [[T**2 / 2], [T]], atol=1e-15)
    np.testing.assert_array_equal(m.E, np.eye(2))  # default: w adds to the discrete update
    mc = LinearModel.from_continuous([[0, 1], [0, 0]], [0, 1], T, Ec=np.eye(2))
    np.testing.assert_allclose(mc.E, [[T, T**2 / 2], [0, T]], atol=1e-15)  # ZOH of Ec = I


def _dc_motor():
    """DC motor position model, x = (angle, speed, current), u = voltage.

    Parameters of the Carnegie Mellon / Michigan "Control Tutorials for MATLAB" DC motor
    (J = 0.01 kg m^2, b = 0.1 N m s, K = 0.01 N m/A, R = 1 ohm, L = 0.5 H).
    """
    J, b, K, R, L = 0.01, 0.1, 0.01, 1.0, 0.5
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -b / J, K / J], [0.0, -K / L, -R / L]])
    Bc = np.array([[0.0], [0.0], [1.0 / L]])
    return Ac, Bc


def test_from_continuous_default_disturbance_means_what_linear_model_means():
    """Same W, same margins: both constructors default to w adding to the discrete update."""
    from robmpc import Polytope, dlqr
    from robmpc.tubes import ReachableSetTube

    Ac, Bc = _dc_motor()
    dt = 0.05
    mc = LinearModel.from_continuous(Ac, Bc, dt)
    md = LinearModel(mc.A, mc.B)
    np.testing.assert_array_equal(mc.E, np.eye(3))
    np.testing.assert_array_equal(mc.E, md.E)
    K, _, _ = dlqr(mc.A, mc.B, np.eye(3), np.eye(1))
    W = Polytope.box(-0.01 * np.ones(3), 0.01 * np.ones(3))
    F = np.vstack([np.eye(3), [[1.0, -1.0, 0.5]]])
    G = np.array([[1.0], [-1.0]])
    margins = []
    for m in (mc, md):
        tube = ReachableSetTube(m.A - m.B @ K, K, W.affine_map(m.E))
        margins.append((tube.state_margins(F, 8), tube.input_margins(G, 8)))
    for a, b in zip(*margins):
        np.testing.assert_allclose(a, b, rtol=1e-12)
    # closed form of the first stage: the error after one step is w itself, h_W(F_j) = 0.01 |F_j|_1
    np.testing.assert_allclose(margins[0][0][1], 0.01 * np.abs(F).sum(axis=1), rtol=1e-12)


def test_from_continuous_Ec_is_the_zoh_integral_and_E_is_used_as_given():
    import scipy.integrate

    Ac, Bc = _dc_motor()
    Ec = np.array([[0.0], [1.0 / 0.01], [0.0]])  # a load torque, through 1/J
    dt = 0.05
    m = LinearModel.from_continuous(Ac, Bc, dt, Ec=Ec)
    # independent: quadrature of s -> e^{Ac s} Ec over [0, dt], and the augmented exponential
    quad, _ = scipy.integrate.quad_vec(
        lambda s: scipy.linalg.expm(Ac * s) @ Ec, 0.0, dt, epsabs=1e-13, epsrel=1e-12
    )
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = Ac, Ec
    aug = scipy.linalg.expm(M * dt)[:3, 3:]
    np.testing.assert_allclose(m.E, quad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m.E, aug, rtol=1e-12, atol=1e-14)
    assert m.nw == 1
    Ed = np.array([[0.0], [1.0], [0.0]])
    np.testing.assert_array_equal(LinearModel.from_continuous(Ac, Bc, dt, E=Ed).E, Ed)
    with pytest.raises(ValidationError, match=r"E .*Ec"):
        LinearModel.from_continuous(Ac, Bc, dt, Ec=Ec, E=Ed)


@pytest.mark.parametrize("R", [0.01, np.float64(0.01), np.array(0.01), [0.01], [[0.01]]])
def test_scalar_input_weight_is_accepted_as_python_control_does(R):
    control = pytest.importorskip("control")
    import robmpc

    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    K_ref, P_ref, _ = control.dlqr(A, B, np.eye(2), R)
    K, P, _ = robmpc.dlqr(A, B, np.eye(2), R)
    np.testing.assert_allclose(K, K_ref, rtol=1e-9)
    np.testing.assert_allclose(P, P_ref, rtol=1e-9)
    cost = robmpc.QuadraticCost(np.eye(2), R)
    assert cost.R.shape == (1, 1) and cost.nu == 1
    ocp = robmpc.OCP(LinearModel(A, B), 5, cost)
    np.testing.assert_allclose(ocp.cost.P, P_ref, rtol=1e-9)
    # one state: a scalar Q as well
    K1_ref, P1_ref, _ = control.dlqr(1.2, 1.0, 2.0, R)
    K1, P1, _ = robmpc.dlqr([[1.2]], [[1.0]], 2.0, R)
    np.testing.assert_allclose(K1, K1_ref, rtol=1e-9)
    np.testing.assert_allclose(P1, P1_ref, rtol=1e-9)


def test_scalar_weight_for_several_inputs_is_refused_with_the_fix():
    import robmpc

    control = pytest.importorskip("control")
    A, B = np.eye(2), np.eye(2)
    with pytest.raises(control.ControlDimension):  # python-control refuses it too
        control.dlqr(A, B, np.eye(2), 0.5)
    with pytest.raises(DimensionError, match=r"R must have shape \(2, 2\).*np.eye\(2\)"):
        robmpc.dlqr(A, B, np.eye(2), 0.5)
    with pytest.raises(DimensionError, match=r"Q must have shape \(2, 2\)"):
        robmpc.dlqr(A, B, 1.0, np.eye(2))


def test_from_statespace_matches_control_c2d():
    control = pytest.importorskip("control")
    sys = control.rss(4, 1, 2, strictly_proper=True)
    dt = 0.2
    m = LinearModel.from_statespace(sys, dt=dt)
    sysd = control.c2d(sys, dt, method="zoh")
    np.testing.assert_allclose(m.A, sysd.A, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(m.B, sysd.B, rtol=1e-10, atol=1e-12)
    assert m.dt == dt
    # discrete systems are taken as is
    md = LinearModel.from_statespace(sysd)
    np.testing.assert_array_equal(md.A, sysd.A)
    assert md.dt == pytest.approx(dt)
    with pytest.raises(ValidationError, match="dt"):
        LinearModel.from_statespace(sys)
    with pytest.raises(ModelError, match="sys"):
        LinearModel.from_statespace("not a system", dt=0.1)


def test_linear_step_batched_and_jacobians():
    A = RNG.normal(size=(3, 3))
    B = RNG.normal(size=(3, 2))
    E = RNG.normal(size=(3, 1))
    c = RNG.normal(size=3)
    m = LinearModel(A, B, E, c, dt=0.1)
    X = RNG.normal(size=(7, 3))
    U = RNG.normal(size=(7, 2))
    W = RNG.normal(size=(7, 1))
    out = m.step(X, U, W)
    for i in range(7):
        np.testing.assert_allclose(out[i], A @ X[i] + B @ U[i] + E @ W[i] + c, atol=1e-14)
        np.testing.assert_allclose(m.step(X[i], U[i], W[i]), out[i], atol=1e-14)
    Aj, Bj = m.jacobians(X, U)
    assert Aj.shape == (7, 3, 3) and Bj.shape == (7, 3, 2)
    np.testing.assert_array_equal(Aj[4], A)
    np.testing.assert_allclose(m.affine_terms(X, U), np.tile(c, (7, 1)))
    assert LinearModel(A, B).nw == 3


def test_linear_model_bad_input():
    with pytest.raises(DimensionError, match="A"):
        LinearModel(np.ones((2, 3)), np.ones((2, 1)))
    with pytest.raises(DimensionError, match="B"):
        LinearModel(np.eye(2), np.ones((3, 1)))
    with pytest.raises(DimensionError, match="A"):
        LinearModel([[1.0, np.inf], [0.0, 1.0]], [1.0, 0.0])
    with pytest.raises(DimensionError, match="E"):
        LinearModel(np.eye(2), np.ones((2, 1)), E=np.ones((3, 2)))
    with pytest.raises(DimensionError, match="c"):
        LinearModel(np.eye(2), np.ones((2, 1)), c=[1.0, 2.0, 3.0])
    with pytest.raises(ValidationError, match="dt"):
        LinearModel(np.eye(2), np.ones((2, 1)), dt=-1.0)
    m = LinearModel(np.eye(2), np.ones((2, 1)))
    with pytest.raises(DimensionError, match="x"):
        m.step([1.0, 2.0, 3.0], [0.0])
    with pytest.raises(DimensionError, match="u"):
        m.step([1.0, 2.0], [0.0, 1.0])
    with pytest.raises(DimensionError, match="x"):
        m.step([np.nan, 2.0], [0.0])
    with pytest.raises(DimensionError, match="rows"):
        m.step(np.ones((3, 2)), np.ones((4, 1)))
    with pytest.raises(ValidationError, match="dt"):
        LinearModel.from_continuous(np.eye(2), np.ones((2, 1)), 0.0)


# ------------------------------------------------------------------------------------------
# NonlinearModel: exact Jacobians
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("substeps", [1, 3])
def test_rk4_of_linear_ode_complex_step_equals_taylor_polynomial(substeps):
    nx, nu = 4, 2
    Ac = RNG.normal(size=(nx, nx))
    Bc = RNG.normal(size=(nx, nu))
    dt = 0.3
    h = dt / substeps

    def f(x, u):
        return x @ Ac.T + u @ Bc.T

    m = NonlinearModel(f, nx, nu, dt, continuous=True, substeps=substeps)
    X = RNG.normal(size=(3, nx))
    U = RNG.normal(size=(3, nu))
    A, B = m.jacobians(X, U)
    # one RK4 step of a linear ODE is x+ = T4(Ac h) x + S4 Bc u, S4 = sum_{k=1..4} Ac^{k-1} h^k/k!
    Phi = taylor4(Ac * h)
    S4 = np.zeros((nx, nx))
    term = np.eye(nx) * h
    for k in range(1, 5):
        S4 += term
        term = term @ Ac * h / (k + 1)
    A_ref = np.linalg.matrix_power(Phi, substeps)
    B_ref = sum(np.linalg.matrix_power(Phi, i) for i in range(substeps)) @ S4 @ Bc
    for i in range(3):
        np.testing.assert_allclose(A[i], A_ref, rtol=0, atol=1e-13 * max(1, np.abs(A_ref).max()))
        np.testing.assert_allclose(B[i], B_ref, rtol=0, atol=1e-13 * max(1, np.abs(B_ref).max()))


def pendulum_cart_like(x, u):
    # a smooth nonlinear field with exp/sin/cos/division, written for batches
    s, c = np.sin(x[..., 1]), np.cos(x[..., 1])
    den = 1.0 + 0.3 * s**2
    return np.stack(
        [
            x[..., 2],
            x[..., 3],
            (u[..., 0] + 0.2 * s * x[..., 3] ** 2 - 0.5 * s * c) / den,
            (-u[..., 0] * c + np.exp(-0.1 * x[..., 0] ** 2) * s) / den + 0.1 * u[..., 1],
        ],
        axis=-1,
    )


def test_complex_step_against_richardson_and_chain_rule():
    nx, nu, dt = 4, 2, 0.1
    m = NonlinearModel(pendulum_cart_like, nx, nu, dt, continuous=True, substeps=2)
    x = np.array([0.3, 0.4, -0.2, 0.5])
    u = np.array([0.7, -0.3])
    A, B = m.jacobians(x, u)
    J_ref, err = richardson_jacobian(lambda z: m.step(z[:nx], z[nx:]), np.concatenate([x, u]), nx)
    J = np.hstack([A[0], B[0]])
    assert np.max(err) < 1e-10
    np.testing.assert_allclose(J, J_ref, rtol=1e-9, atol=1e-11)

    # user Jacobian of the vector field, from complex step on f itself (exact), propagated
    # through RK4 by the chain rule, must agree with complex step through RK4
    fm = NonlinearModel(pendulum_cart_like, nx, nu)  # discrete "model" = the field itself

    def jac(X, U):
        return fm.jacobians(X, U)

    mj = NonlinearModel(pendulum_cart_like, nx, nu, dt, continuous=True, substeps=2, jacobian=jac)
    Aj, Bj = mj.jacobians(x, u)
    np.testing.assert_allclose(Aj, A, rtol=0, atol=1e-14)
    np.testing.assert_allclose(Bj, B, rtol=0, atol=1e-14)


def test_vectorized_jacobians_one_call_and_equal_per_stage():
    calls = {"n": 0}

    def f(x, u):
        calls["n"] += 1
        return np.stack(
            [x[:, 0] + 0.1 * np.sin(x[:, 1]) * u[:, 0], np.exp(-x[:, 0]) * x[:, 1] + u[:, 0] ** 3],
            axis=1,
        )

    m = NonlinearModel(f, 2, 1)  # discrete
    X = RNG.normal(size=(20, 2))
    U = RNG.normal(size=(20, 1))
    calls["n"] = 0
    A, B = m.jacobians(X, U)
    assert calls["n"] == 1
    per_A = [m.jacobians(X[i], U[i])[0][0] for i in range(20)]
    np.testing.assert_array_equal(A, np.stack(per_A))
    # analytic Jacobian of this map
    x0, x1, u0 = X[:, 0], X[:, 1], U[:, 0]
    np.testing.assert_allclose(A[:, 0, 1], 0.1 * np.cos(x1) * u0, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(A[:, 1, 0], -np.exp(-x0) * x1, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(B[:, 1, 0], 3 * u0**2, rtol=1e-14)

    # continuous RK4: one batched call per RK4 stage, independent of k
    mc = NonlinearModel(f, 2, 1, 0.1, continuous=True, substeps=2)
    calls["n"] = 0
    mc.jacobians(X, U)
    assert calls["n"] == 4 * 2
    calls["n"] = 0
    mc.jacobians(X[:3], U[:3])
    assert calls["n"] == 4 * 2


def test_non_vectorized_model_loops_and_agrees():
    def f_point(x, u):
        return np.array([x[1], -np.sin(x[0]) + u[0]])

    def f_batch(x, u):
        return np.stack([x[:, 1], -np.sin(x[:, 0]) + u[:, 0]], axis=1)

    m1 = NonlinearModel(f_point, 2, 1, 0.05, continuous=True, vectorized=False)
    m2 = NonlinearModel(f_batch, 2, 1, 0.05, continuous=True)
    X = RNG.normal(size=(5, 2))
    U = RNG.normal(size=(5, 1))
    np.testing.assert_allclose(m1.step(X, U), m2.step(X, U), atol=1e-15)
    np.testing.assert_allclose(m1.jacobians(X, U)[0], m2.jacobians(X, U)[0], atol=1e-15)


def test_linearize_and_affine_terms_are_exact_at_the_point():
    m = NonlinearModel(pendulum_cart_like, 4, 2, 0.1, continuous=True, nw=4)
    x = np.array([0.1, -0.2, 0.3, 0.0])
    u = np.array([0.5, 0.1])
    lin = m.linearize(x, u)
    assert isinstance(lin, LinearModel)
    np.testing.assert_allclose(lin.step(x, u), m.step(x, u), atol=1e-15)
    # first-order accuracy: error of the affine model is O(|dz|^2)
    dx = 1e-4 * np.array([1.0, -1.0, 0.5, 0.2])
    e1 = np.abs(lin.step(x + dx, u) - m.step(x + dx, u)).max()
    e2 = np.abs(lin.step(x + 2 * dx, u) - m.step(x + 2 * dx, u)).max()
    assert 3.0 < e2 / e1 < 5.0
    X = np.stack([x, x + dx])
    U = np.stack([u, u])
    A, B, c = m.linearize_stages(X, U)
    np.testing.assert_allclose(
        np.einsum("kij,kj->ki", A, X) + np.einsum("kij,kj->ki", B, U) + c,
        m.step(X, U),
        atol=1e-14,
    )
    np.testing.assert_allclose(m.affine_terms(X, U), c)


def test_step_adds_disturbance():
    E = np.array([[1.0], [2.0]])
    m = NonlinearModel(lambda x, u: 0.5 * x + u, 2, 1, E=E)
    assert m.nw == 1
    np.testing.assert_allclose(m.step([1.0, 1.0], [0.0], [0.1]), [0.6, 0.7])


def test_lipschitz_estimate_linear_model_is_norm_of_A():
    A = np.array([[0.9, 0.5], [0.0, 0.8]])
    m = NonlinearModel(lambda x, u: x @ A.T + u, 2, 2)
    L = m.lipschitz_estimate(
        ([-1, -1], [1, 1]), ([-1, -1], [1, 1]), n_samples=10, rng=np.random.default_rng(0)
    )
    assert L == pytest.approx(np.linalg.norm(A, 2), rel=1e-12)


def test_nonlinear_model_bad_functions_are_reported():
    with pytest.raises(ModelError, match=r"f\b.*shape"):
        NonlinearModel(lambda x, u: x[:, :1], 2, 1)
    with pytest.raises(ModelError, match="NaN"):
        NonlinearModel(lambda x, u: np.full_like(x, np.nan), 2, 1)
    with pytest.raises(ModelError, match="bad_f"):

        def bad_f(x, u):
            raise RuntimeError("boom")

        NonlinearModel(bad_f, 2, 1)
    # a single-point function declared vectorized is caught
    with pytest.raises(ModelError, match="vectorized"):
        NonlinearModel(lambda x, u: np.array([x[1], u[0]]), 2, 1)
    with pytest.raises(ValidationError, match="dt"):
        NonlinearModel(lambda x, u: x, 2, 1, continuous=True)
    with pytest.raises(ValidationError, match="substeps"):
        NonlinearModel(lambda x, u: x, 2, 1, 0.1, continuous=True, substeps=0)
    with pytest.raises(ValidationError, match="nx"):
        NonlinearModel(lambda x, u: x, 0, 1)
    with pytest.raises(DimensionError, match="x_test"):
        NonlinearModel(lambda x, u: x, 2, 1, x_test=[1.0])
    with pytest.raises(ModelError, match="f must be callable"):
        NonlinearModel("f", 2, 1)
    # x_test lets a function with a restricted domain be checked inside it
    m = NonlinearModel(lambda x, u: np.log(x), 1, 1, x_test=[2.0])
    assert m.step([np.e], [0.0])[0] == pytest.approx(1.0)


def test_complex_unsafe_model_code_is_detected():
    def with_math(x, u):
        return (
            np.array([[math.exp(x[0, 0])]])
            if x.shape[0] == 1
            else np.stack([[math.exp(v)] for v in x[:, 0]])
        )

    m = NonlinearModel(with_math, 1, 1)
    with pytest.raises(ModelError, match="complex"):
        m.jacobians([0.0], [0.0])

    def real_alloc(x, u):
        out = np.zeros((x.shape[0], 1))
        out[:, 0] = x[:, 0].real ** 2
        return out

    m2 = NonlinearModel(real_alloc, 1, 1)
    with pytest.raises(ModelError, match="complex"):
        m2.jacobians([1.0], [0.0])


def test_user_jacobian_wrong_shape():
    with pytest.raises(ModelError, match="jacobian"):
        NonlinearModel(lambda x, u: x, 2, 1, jacobian=lambda x, u: (np.eye(2), np.ones((2, 1))))


# ------------------------------------------------------------------------------------------
# parameter-affine models
# ------------------------------------------------------------------------------------------


def test_parameter_affine_discrete_and_continuous():
    def f0(x, u):
        return np.stack([-x[:, 0] + u[:, 0], x[:, 0] * x[:, 1]], axis=1)

    def G(x, u):
        k = x.shape[0]
        g = np.zeros((k, 2, 3), dtype=np.result_type(x, u))
        g[:, 0, 0] = np.sin(x[:, 1])
        g[:, 1, 1] = x[:, 0] ** 2
        g[:, 1, 2] = u[:, 0]
        return g

    theta = np.array([0.5, -1.0, 2.0])
    x = np.array([0.3, -0.7])
    u = np.array([1.2])
    md = ParameterAffineModel(f0, G, 2, 1, 3)
    ref = f0(x[None], u[None])[0] + G(x[None], u[None])[0] @ theta
    np.testing.assert_allclose(md.step(x, u, theta), ref, atol=1e-15)
    assert md.regressor(x, u).shape == (2, 3)
    dt = 0.05
    mc = ParameterAffineModel(f0, G, 2, 1, 3, dt, continuous=True, theta_nominal=theta)
    np.testing.assert_allclose(mc.step(x, u), x + dt * ref, atol=1e-15)  # Euler
    np.testing.assert_allclose(mc.f0_discrete(x, u) + mc.regressor(x, u) @ theta, x + dt * ref)
    nl = mc.to_nonlinear(theta)
    # RK4 vs Euler differ by O(dt^2) only
    d = np.abs(nl.step(x, u) - mc.step(x, u)).max()
    assert 0 < d < 10 * dt**2
    X = RNG.normal(size=(4, 2))
    U = RNG.normal(size=(4, 1))
    assert mc.regressor(X, U).shape == (4, 2, 3)
    with pytest.raises(ModelError, match="G"):
        ParameterAffineModel(f0, lambda x, u: np.zeros((x.shape[0], 2, 2)), 2, 1, 3)
    with pytest.raises(DimensionError, match="theta"):
        md.step(x, u, [1.0, 2.0])


def test_linear_parameter_affine_regressor_identity():
    nx, nu, p = 3, 2, 4
    A0 = RNG.normal(size=(nx, nx))
    B0 = RNG.normal(size=(nx, nu))
    Al = [RNG.normal(size=(nx, nx)) for _ in range(p)]
    Bl = [RNG.normal(size=(nx, nu)) for _ in range(p)]
    m = LinearParameterAffineModel(A0, B0, Al, Bl)
    theta = RNG.normal(size=p)
    x = RNG.normal(size=nx)
    u = RNG.normal(size=nu)
    At = A0 + sum(t * Ai for t, Ai in zip(theta, Al))
    Bt = B0 + sum(t * Bi for t, Bi in zip(theta, Bl))
    np.testing.assert_allclose(m.A_of(theta), At, atol=1e-14)
    np.testing.assert_allclose(m.B_of(theta), Bt, atol=1e-14)
    np.testing.assert_allclose(m.D(x, u) @ theta, (At - A0) @ x + (Bt - B0) @ u, atol=1e-13)
    np.testing.assert_allclose(m.step(x, u, theta), At @ x + Bt @ u, atol=1e-13)
    np.testing.assert_allclose(m.model(theta).A, At)
    X = RNG.normal(size=(5, nx))
    U = RNG.normal(size=(5, nu))
    D = m.D(X, U)
    assert D.shape == (5, nx, p)
    np.testing.assert_allclose(D[2], m.D(X[2], U[2]))
    with pytest.raises(DimensionError, match=r"B_list\[1\]"):
        LinearParameterAffineModel(A0, B0, Al[:2], [Bl[0], np.ones((nx, nu + 1))])
    with pytest.raises(DimensionError, match="same length"):
        LinearParameterAffineModel(A0, B0, Al, Bl[:2])
