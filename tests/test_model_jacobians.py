"""Jacobians of NonlinearModel: the construction check, finite differences, user Jacobians.

The reference everywhere is written here in plain numpy: an RK4 step of the vector field and
central differences with Richardson extrapolation of that step (``_helpers``), or closed-form
derivatives of the vector field propagated by the RK4 chain rule written below.
"""

from __future__ import annotations

import numpy as np
import pytest
from _helpers import richardson_jacobian

import robmpc
from robmpc.exceptions import DimensionError, ModelError, OptionError, ValidationError
from robmpc.models import NonlinearModel

DT = 0.05
G_L, DAMP, DRAG = 9.81, 0.1, 0.5  # g/l (1/s^2), viscous damping (1/s), quadratic drag (1/rad)


def drag_pendulum(x, u):
    """Pendulum with quadratic drag: theta' = omega, omega' = -g/l sin - b w - c w|w| + u."""
    th, w = x[..., 0], x[..., 1]
    return np.stack([w, -G_L * np.sin(th) - DAMP * w - DRAG * w * np.abs(w) + u[..., 0]], axis=-1)


def drag_pendulum_jacobian(x, u, *, wrong=False):
    """Closed-form Jacobian of the vector field; ``wrong``: d(w|w|)/dw = |w| (complex step's)."""
    th, w = x[..., 0], x[..., 1]
    k = x.shape[0]
    A = np.zeros((k, 2, 2))
    A[:, 0, 1] = 1.0
    A[:, 1, 0] = -G_L * np.cos(th)
    A[:, 1, 1] = -DAMP - (1.0 if wrong else 2.0) * DRAG * np.abs(w)
    B = np.zeros((k, 2, 1))
    B[:, 1, 0] = 1.0
    return A, B


def rk4(f, x, u, h):
    k1 = f(x, u)
    k2 = f(x + 0.5 * h * k1, u)
    k3 = f(x + 0.5 * h * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def reference_jacobian(x, u):
    """Richardson-extrapolated central differences of the RK4 step written in this file."""

    def F(z):
        return rk4(drag_pendulum, z[None, :2], z[None, 2:], DT)[0]

    J, err = richardson_jacobian(F, np.concatenate([x, u]), 2, h0=1e-3, levels=4)
    return J, err


def test_complex_step_of_quadratic_drag_is_wrong_and_the_model_is_refused():
    # the defect, reproduced without robmpc: complex step through RK4 gets d(w|w|)/dw = |w|
    x, u = np.array([0.3, 1.2]), np.array([0.0])
    h = 1e-20
    cs = rk4(drag_pendulum, (x + 1j * h * np.eye(2)[1])[None], u[None].astype(complex), DT)
    J, err = reference_jacobian(x, u)
    assert np.max(err) < 1e-9
    assert abs(cs.imag[0, 1] / h - J[1, 1]) > 1e-2  # 0.957 against 0.930
    with pytest.raises(ModelError) as info:
        NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, name="drag_pendulum")
    msg = str(info.value)
    for remedy in ("jacobian='finite-difference'", "jacobian= callable", "np.abs", "np.sqrt(w**2"):
        assert remedy in msg
    assert "drag_pendulum" in msg and "A[1, 1]" in msg
    # with bounds the check samples them
    with pytest.raises(ModelError, match="complex-step"):
        NonlinearModel(
            drag_pendulum,
            2,
            1,
            DT,
            continuous=True,
            x_bounds=([-np.pi, -8.0], [np.pi, 8.0]),
            u_bounds=([-3.0], [3.0]),
        )


def test_finite_difference_jacobians_match_independent_central_differences():
    calls = {"n": 0}

    def counted(x, u):
        calls["n"] += 1
        return drag_pendulum(x, u)

    m = NonlinearModel(counted, 2, 1, DT, continuous=True, jacobian="finite-difference")
    assert m.jacobian_method == "finite-difference"
    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(-2, 2, 12), rng.uniform(-6, 6, 12)])
    U = rng.uniform(-3, 3, (12, 1))
    calls["n"] = 0
    A, B = m.jacobians(X, U)
    assert calls["n"] == 4  # every stage and direction in one batch per RK4 stage
    for i in range(12):
        J, err = reference_jacobian(X[i], U[i])
        assert np.max(err) < 1e-8
        np.testing.assert_allclose(np.hstack([A[i], B[i]]), J, rtol=0, atol=1e-8)
    # the batched linearization the SQP uses is the same data
    A2, B2, c = m.linearize_stages(X, U)
    np.testing.assert_array_equal(A2, A)
    F = np.stack([rk4(drag_pendulum, X[i : i + 1], U[i : i + 1], DT)[0] for i in range(12)])
    np.testing.assert_allclose(
        np.einsum("kij,kj->ki", A2, X) + np.einsum("kij,kj->ki", B2, U) + c, F, atol=1e-12
    )


def test_finite_difference_steps_follow_the_scale_of_the_states():
    """A state in kelvin and one of order 1e-3: both derivatives accurate to 1e-8 relative."""
    a, b = 1e-3, 350.0

    def f(x, u):
        return np.stack([x[..., 0] * np.exp(-x[..., 1] / b) + u[..., 0], x[..., 1] ** 2], axis=-1)

    m = NonlinearModel(
        f, 2, 1, jacobian="finite-difference", x_test=[a, b], x_bounds=([0, 300], [2 * a, 400])
    )
    x, u = np.array([a, b]), np.array([0.0])
    A, B = m.jacobians(x, u)
    exact = np.array([[np.exp(-1.0), -a / b * np.exp(-1.0)], [0.0, 2 * b]])
    np.testing.assert_allclose(A[0], exact, rtol=1e-8, atol=0)
    np.testing.assert_allclose(B[0], [[1.0], [0.0]], rtol=1e-8, atol=1e-12)


def test_correct_analytic_jacobian_passes_and_a_wrong_one_raises():
    m = NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, jacobian=drag_pendulum_jacobian)
    x, u = np.array([0.3, 1.2]), np.array([0.0])
    A, B = m.jacobians(x, u)
    J, _ = reference_jacobian(x, u)
    np.testing.assert_allclose(np.hstack([A[0], B[0]]), J, rtol=0, atol=1e-9)
    assert m.check_jacobians(np.array([[1.0, -3.0], [-0.5, 2.0]]), [[0.5], [-1.0]]) == 2

    def wrong(x, u):
        return drag_pendulum_jacobian(x, u, wrong=True)

    with pytest.raises(ModelError, match=r"user \(jacobian=.*vector field"):
        NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, jacobian=wrong)
    # a discrete model with a wrong Jacobian of the map itself
    with pytest.raises(ModelError, match=r"B\[0, 0\]"):
        NonlinearModel(
            lambda x, u: x + np.sin(u),
            1,
            1,
            jacobian=lambda x, u: (np.ones((x.shape[0], 1, 1)), np.ones((x.shape[0], 1, 1))),
            u_test=[0.4],
        )


def test_every_shipped_model_passes_the_check_in_its_state_set():
    from robmpc.systems import cartpole, cstr

    for system in (cstr(), cstr(analytic_jacobian=True), cartpole()):
        model = system.model
        rng = np.random.default_rng(0)
        lo, hi = np.asarray(system.x_lb, float), np.asarray(system.x_ub, float)
        lo, hi = np.maximum(lo, -10.0), np.minimum(hi, 10.0)  # unbounded states: a box
        ulo, uhi = np.asarray(system.u_lb, float), np.asarray(system.u_ub, float)
        X = lo + (hi - lo) * rng.random((20, model.nx))
        U = ulo + (uhi - ulo) * rng.random((20, model.nu))
        assert model.check_jacobians(X, U) == 20


def test_check_passes_at_a_kink_and_skips_points_outside_the_domain():
    # np.maximum is complex-step exact away from its kink; at the kink (x_test = 0) any value
    # between the one-sided slopes is a valid generalized derivative
    def relu(x, u):
        return np.stack([np.maximum(x[..., 0], 0.0), u[..., 0] + x[..., 1]], axis=-1)

    m = NonlinearModel(relu, 2, 1)
    assert m.check_jacobians([[0.5, 0.0], [-0.5, 1.0]], [[0.0], [0.0]]) == 2

    # two tanks with sqrt outflow: undefined for negative levels, which the check skips
    def tanks(x, u):
        h1, h2 = x[..., 0], x[..., 1]
        return np.stack([-np.sqrt(h1) + u[..., 0], np.sqrt(h1) - np.sqrt(h2)], axis=-1)

    m2 = NonlinearModel(tanks, 2, 1, 0.1, continuous=True, x_test=[0.5, 0.5])
    X = np.array([[0.5, 0.5], [-0.2, 0.1], [0.3, 0.4]])
    assert m2.check_jacobians(X, np.zeros((3, 1))) == 2


def test_jacobian_option_and_bounds_are_checked():
    with pytest.raises(OptionError, match="finite-difference"):
        NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, jacobian="fd")
    with pytest.raises(DimensionError, match=r"x_bounds\[0\]"):
        NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, x_bounds=([0.0], [1.0, 1.0]))
    with pytest.raises(ValidationError, match="x_bounds"):
        NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, x_bounds=([1.0, 1.0], [0, 0]))
    # an opt-out for models too expensive to check
    m = NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, jacobian_check=False)
    with pytest.raises(ModelError, match="complex-step"):
        m.check_jacobians([0.3, 1.2], [0.0])
    # the remedy of the message works
    robmpc.NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, jacobian="finite-difference")


def test_converged_sqp_on_the_drag_pendulum_equals_an_independent_nlp():
    """With finite-difference Jacobians the converged SQP is the true optimum.

    With the unchecked complex-step Jacobian the same SQP reports OPTIMAL and converged at a
    cost 0.25 % above the optimum, inputs off by 0.48 (the defect the check now refuses).
    The reference is single shooting of the RK4 step written in this file, solved by SLSQP;
    only the terminal weight P (a number) is shared with robmpc.
    """
    from scipy.optimize import minimize

    from robmpc.controllers.nonlinear import SuccessiveLinearizationMPC

    N = 20
    Q, R = np.eye(2), np.array([[0.1]])
    m = NonlinearModel(drag_pendulum, 2, 1, DT, continuous=True, jacobian="finite-difference")
    ocp = robmpc.OCP(
        m,
        N,
        robmpc.QuadraticCost(Q, R),
        state_set=robmpc.Polytope.box([-10.0, -20.0], [10.0, 20.0]),
        input_set=robmpc.Polytope.box([-4.0], [4.0]),
    )
    P = np.asarray(ocp.cost.P)
    x0 = np.array([1.0, 2.0])
    step = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high").step(x0)
    assert step.status is robmpc.Status.OPTIMAL and step.info["sqp"].converged

    def costs(Ub):  # Ub (b, N): the costs of b input sequences, simulated as one batch
        x, total = np.tile(x0, (Ub.shape[0], 1)), np.zeros(Ub.shape[0])
        for k in range(N):
            total += np.einsum("bi,ij,bj->b", x, Q, x) + R[0, 0] * Ub[:, k] ** 2
            x = rk4(drag_pendulum, x, Ub[:, k : k + 1], DT)
        return total + np.einsum("bi,ij,bj->b", x, P, x)

    def gradient(Uv, h=1e-6):  # central differences, all directions in one batch
        E = h * np.eye(N)
        J = costs(np.vstack([Uv + E, Uv - E]))
        return (J[:N] - J[N:]) / (2 * h)

    ref = minimize(
        lambda Uv: float(costs(Uv[None])[0]),
        np.zeros(N),
        jac=gradient,
        method="SLSQP",
        bounds=[(-4.0, 4.0)] * N,
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert ref.success
    assert abs(step.plan.cost - ref.fun) <= 1e-6 * ref.fun
    np.testing.assert_allclose(step.plan.inputs[:, 0], ref.x, atol=1e-3)


def test_parameter_model_to_nonlinear_keeps_its_test_point_and_takes_the_jacobian_option():
    from robmpc.models import ParameterAffineModel

    def f0(x, u):  # undefined at the default test point x = 0
        return np.stack([np.log(x[..., 0]) + u[..., 0]], axis=-1)

    def G(x, u):
        return (x[..., 0] * np.abs(x[..., 0]))[..., None, None]  # quadratic drag-like term

    pam = ParameterAffineModel(f0, G, 1, 1, 1, 0.1, continuous=True, x_test=[2.0])
    with pytest.raises(ModelError, match="finite-difference"):
        pam.to_nonlinear([1.0])  # checked at x_test = 2, where the complex step is wrong
    m = pam.to_nonlinear([1.0], jacobian="finite-difference")
    x, u = np.array([2.0]), np.array([0.3])

    def field(xv, uv):
        return np.log(xv) + uv + xv * np.abs(xv)

    J, err = richardson_jacobian(
        lambda z: rk4(field, z[:1], z[1:], 0.1), np.concatenate([x, u]), 1, h0=1e-3, levels=4
    )
    assert np.max(err) < 1e-9
    A, B = m.jacobians(x, u)
    np.testing.assert_allclose(np.hstack([A[0], B[0]]), J, rtol=0, atol=1e-8)
