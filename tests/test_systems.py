"""Example systems against published data (docs/theory.md §E2, E6), closed forms and independent
derivatives."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from _helpers import richardson_jacobian, taylor4

from robmpc.exceptions import DimensionError, ValidationError
from robmpc.models import LinearModel, NonlinearModel
from robmpc.systems import (
    ExampleSystem,
    box_constraints,
    cartpole,
    cstr,
    double_integrator,
    oscillating_masses,
)
from robmpc.systems.cartpole import CartpoleParameters, cartpole_rhs
from robmpc.systems.cstr import CSTRParameters, cstr_equilibrium, cstr_rhs

# ------------------------------------------------------------------------------------------
# double integrator (docs/theory.md §E2)
# ------------------------------------------------------------------------------------------


def test_double_integrator_is_theory_e2():
    s = double_integrator()
    assert isinstance(s, ExampleSystem) and isinstance(s.model, LinearModel)
    np.testing.assert_array_equal(s.model.A, [[1, 1], [0, 1]])
    np.testing.assert_array_equal(s.model.B, [[0.5], [1]])
    np.testing.assert_array_equal(s.Q, np.eye(2))
    np.testing.assert_array_equal(s.R, [[0.01]])
    assert s.horizon == 9
    np.testing.assert_array_equal(s.x0, [-5, -2])
    np.testing.assert_array_equal(s.w_bound, [0.1, 0.1])
    H, h = s.state_constraints
    # x2 <= 2 and |x1| <= 10: check membership row by row
    inside = [[-5, -2], [9.9, 2.0], [-10, -50]]
    outside = [[0, 2.01], [10.1, 0], [-10.1, 0]]
    assert all(np.all(H @ x <= h + 1e-12) for x in inside)
    assert not any(np.all(H @ x <= h + 1e-12) for x in outside)
    Hu, hu = s.input_constraints
    assert np.all(Hu @ [1.0] <= hu) and not np.all(Hu @ [1.01] <= hu)
    # paper's X (no x1 bound): only x2 <= 2
    s2 = double_integrator(x1_bound=None)
    H2, h2 = s2.state_constraints
    np.testing.assert_array_equal(H2, [[0, 1]])
    np.testing.assert_array_equal(h2, [2])
    assert s.x_lb[1] == -np.inf


def test_double_integrator_sets_as_polytopes():
    pytest.importorskip("robmpc.sets")
    s = double_integrator()
    X, U, W = s.state_set(), s.input_set(), s.disturbance_set()
    assert X.contains(np.array([-5.0, -2.0])) and not X.contains(np.array([0.0, 2.5]))
    assert U.contains(np.array([-1.0])) and not U.contains(np.array([1.5]))
    assert W.contains(np.array([0.1, -0.1])) and not W.contains(np.array([0.11, 0.0]))


def test_arrays_are_read_only():
    s = double_integrator()
    with pytest.raises(ValueError):
        s.Q[0, 0] = 5.0
    with pytest.raises(AttributeError):
        s.horizon = 3  # frozen dataclass


def test_box_constraints_drop_infinite_bounds():
    H, h = box_constraints([-1, -np.inf], [2, 3])
    np.testing.assert_array_equal(H, [[1, 0], [0, 1], [-1, 0]])
    np.testing.assert_array_equal(h, [2, 3, 1])


# ------------------------------------------------------------------------------------------
# oscillating masses
# ------------------------------------------------------------------------------------------


def test_oscillating_masses_zoh_and_structure():
    s = oscillating_masses()
    assert (s.nx, s.nu) == (8, 2)
    Ac, Bc = s.extra["Ac"], s.extra["Bc"]
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(8), 0), 0.5, method="zoh")
    np.testing.assert_allclose(s.model.A, Ad, atol=1e-13)
    np.testing.assert_allclose(s.model.B, Bd, atol=1e-13)
    # undamped chain: continuous eigenvalues +-i*omega_j with omega_j = 2 sin(j pi / (2(n+1)))
    n = 4
    omega = 2 * np.sin(np.arange(1, n + 1) * np.pi / (2 * (n + 1)))
    np.testing.assert_allclose(
        np.sort(np.abs(np.linalg.eigvals(Ac).imag)), np.sort(np.repeat(omega, 2)), atol=1e-12
    )
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(s.model.A)), 1.0, atol=1e-12)
    # tensions are internal forces: no net force on the chain
    np.testing.assert_allclose(Bc[n:].sum(axis=0), 0.0)
    np.testing.assert_array_equal(s.x_ub, 4.0)
    np.testing.assert_array_equal(s.u_ub, 0.5)


def test_oscillating_masses_six_masses_wang_boyd_actuators():
    s = oscillating_masses(6)
    T = s.extra["Bc"][6:]
    # tensions between masses (1,2), (3,5), (4,6) as in Wang & Boyd's masses_example
    expected = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]])
    np.testing.assert_array_equal(T, expected)
    assert s.nx == 12
    with pytest.raises(ValidationError, match="n_masses"):
        oscillating_masses(1)
    with pytest.raises(ValidationError, match=r"actuators\[0\]"):
        oscillating_masses(3, actuators=[(0, 0)])
    with pytest.raises(ValidationError, match="dt"):
        oscillating_masses(dt=0.0)


# ------------------------------------------------------------------------------------------
# CSTR (docs/theory.md §4.5 / E6)
# ------------------------------------------------------------------------------------------


def test_cstr_theory_e6_numbers():
    p = CSTRParameters()
    assert float(p.rate(350.0)) == pytest.approx(0.999932, abs=5e-7)
    res = cstr_rhs(np.array([0.5, 350.0]), np.array([300.0]))
    np.testing.assert_allclose(res, [3.4e-5, -7.1e-3], rtol=0.03)
    field = NonlinearModel(lambda x, u: cstr_rhs(x, u), 2, 1, x_test=[0.5, 350.0], u_test=[300.0])
    A, B = field.jacobians([0.5, 350.0], [300.0])
    np.testing.assert_allclose(A[0], [[-1.99990, -0.0357], [209.19, 4.379]], rtol=2e-3)
    ev = np.sort(np.linalg.eigvals(A[0]).real)
    np.testing.assert_allclose(ev, [-0.4543, 2.8334], atol=1e-3)
    np.testing.assert_allclose(B[0], [[0.0], [5e4 / (1000 * 0.239 * 100)]], rtol=1e-14)
    assert p.theta_nominal[1] == pytest.approx(1.506e13, rel=1e-3)


def test_cstr_exact_equilibrium_and_scaling():
    s = cstr()
    eq = cstr_equilibrium(350.0)
    np.testing.assert_allclose(cstr_rhs(eq[:2], eq[2:]), 0.0, atol=1e-9)
    np.testing.assert_allclose(s.to_physical_state(s.x_ref), eq[:2], atol=1e-13)
    assert float(s.to_physical_input(s.u_ref[0])) == pytest.approx(eq[2], abs=1e-12)
    # the scaled discrete model keeps the equilibrium
    np.testing.assert_allclose(s.model.step(s.x_ref, s.u_ref), s.x_ref, atol=1e-12)
    # constraints: 290 <= Tc <= 330 -> -1 <= u_s <= 3; T <= 351 -> x_s2 <= 0.1
    np.testing.assert_allclose([s.u_lb[0], s.u_ub[0]], [-1.0, 3.0])
    s351 = cstr(T_bounds=(300.0, 351.0))
    assert s351.x_ub[1] == pytest.approx(0.1)
    assert s351.physical_bounds["T"] == (300.0, 351.0)
    np.testing.assert_allclose(s.to_physical_state(s.x0), [0.3, 335.0])
    x = np.array([[0.42, 347.0], [0.6, 355.0]])
    np.testing.assert_allclose(s.to_physical_state(s.to_scaled_state(x)), x)
    # scaled vector field = D^-1 f(physical): compare one Euler-free quantity, the field itself
    D = np.diag(s.x_scale)
    xs = s.to_scaled_state(x[0])
    f_s = (s.model.f(xs[None], np.array([[0.4]])))[0]
    np.testing.assert_allclose(D @ f_s, cstr_rhs(x[0], [304.0]), rtol=1e-13)
    # the physical RK4 model and the scaled one are the same map
    np.testing.assert_allclose(
        s.to_physical_state(s.model.step(xs, [0.4])),
        s.physical_model.step(x[0], [304.0]),
        rtol=1e-12,
    )
    with pytest.raises(ValidationError, match="T_bounds"):
        cstr(T_bounds=(351.0, 300.0))


def test_cstr_rk4_jacobians_complex_step_vs_richardson():
    s = cstr()
    m = s.model
    for xs, us in [((-2.0, -1.5), (0.5,)), ((1.0, 1.3), (-0.5,)), ((0.0, 0.0), (0.0,))]:
        x, u = np.array(xs), np.array(us)
        A, B = m.jacobians(x, u)
        J_ref, err = richardson_jacobian(lambda z: m.step(z[:2], z[2:]), np.concatenate([x, u]), 2)
        J = np.hstack([A[0], B[0]])
        scale = np.abs(J).max()
        assert err.max() < 1e-10 * scale
        np.testing.assert_allclose(J, J_ref, rtol=1e-9, atol=1e-11 * scale)
    # at the operating point the discrete Jacobian has one unstable eigenvalue ~ exp(2.83 dt)
    A0, _ = m.jacobians(np.zeros(2), np.zeros(1))
    ev = np.sort(np.abs(np.linalg.eigvals(A0[0])))
    np.testing.assert_allclose(ev, np.exp(np.array([-0.4543, 2.8334]) * 0.1), rtol=1e-3)


def test_cstr_vectorized_horizon_one_call_per_rk4_stage():
    s = cstr(substeps=2)
    m = s.model
    calls = {"n": 0}
    f = m.f

    def counting(x, u):
        calls["n"] += 1
        return f(x, u)

    mc = NonlinearModel(counting, 2, 1, m.dt, continuous=True, substeps=2)
    rng = np.random.default_rng(3)
    X = rng.uniform(-1, 1, size=(20, 2))
    U = rng.uniform(-1, 1, size=(20, 1))
    calls["n"] = 0
    A, B = mc.jacobians(X, U)
    assert calls["n"] == 4 * 2  # one batched call per RK4 stage, independent of k = 20
    for i in (0, 7, 19):
        Ai, Bi = m.jacobians(X[i], U[i])
        np.testing.assert_allclose(A[i], Ai[0], rtol=0, atol=1e-15 * np.abs(Ai).max())
        np.testing.assert_allclose(B[i], Bi[0], rtol=0, atol=1e-15 * np.abs(Bi).max())


def test_cstr_parameter_affine_model():
    s = cstr()
    pm = s.parameter_model
    dt = s.model.dt
    rng = np.random.default_rng(7)
    X = rng.uniform(-2, 1, size=(5, 2))
    U = rng.uniform(-1, 3, size=(5, 1))
    # nominal theta: the Euler-discretized affine form is the Euler step of the CSTR field
    euler = X + dt * s.model.f(X, U)
    np.testing.assert_allclose(pm.step(X, U, [1.0, 1.0]), euler, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(
        pm.f0_discrete(X, U) + pm.regressor(X, U) @ np.ones(2), euler, rtol=1e-13, atol=1e-13
    )
    # theta = (a, a) is the plant with k0 scaled by a (both parameters are proportional to k0)
    a = 1.07
    pa = CSTRParameters(k0=7.2e10 * a)
    xp = s.to_physical_state(X)
    up = s.to_physical_input(U)
    euler_a = xp + dt * cstr_rhs(xp, up, pa)
    np.testing.assert_allclose(s.to_physical_state(pm.step(X, U, [a, a])), euler_a, rtol=1e-12)
    # regressor structure: diagonal, with the signs of docs/theory.md §4.5
    G = pm.regressor(X[0], U[0])
    assert G.shape == (2, 2) and G[0, 1] == 0 and G[1, 0] == 0 and G[0, 0] < 0 < G[1, 1]
    # RK4 version with the nominal theta is the scaled RK4 model
    nl = pm.to_nonlinear([1.0, 1.0])
    np.testing.assert_allclose(nl.step(X, U), s.model.step(X, U), rtol=1e-13, atol=1e-14)
    with pytest.raises(DimensionError, match="theta"):
        pm.step(X[0], U[0], [1.0])


# ------------------------------------------------------------------------------------------
# cart-pole
# ------------------------------------------------------------------------------------------


def test_cartpole_linearization_closed_form():
    s = cartpole()
    p = CartpoleParameters()
    Ac, Bc = p.linearization()
    field = NonlinearModel(lambda x, u: cartpole_rhs(x, u, p), 4, 1)
    A, B = field.jacobians(np.zeros(4), np.zeros(1))
    np.testing.assert_allclose(A[0], Ac, atol=1e-15)
    np.testing.assert_allclose(B[0], Bc, atol=1e-15)
    # RK4 map at an equilibrium: Jacobian = (4th-order Taylor polynomial of expm(Ac h))^substeps
    h = s.model.dt / s.model.substeps
    Ad, _ = s.model.jacobians(np.zeros(4), np.zeros(1))
    np.testing.assert_allclose(
        Ad[0], np.linalg.matrix_power(taylor4(Ac * h), s.model.substeps), atol=1e-14
    )
    # upright is unstable, hanging down (phi = pi) is also an equilibrium
    assert np.max(np.linalg.eigvals(Ac).real) > 0
    np.testing.assert_allclose(cartpole_rhs([0.3, np.pi, 0, 0], [0.0]), 0.0, atol=1e-14)
    K, _, poles = s.lqr()
    assert K.shape == (1, 4) and np.all(np.abs(poles) < 1)


def test_cartpole_jacobians_vs_richardson_and_energy():
    s = cartpole()
    m = s.model
    x = np.array([0.2, 0.4, -0.3, 1.0])
    u = np.array([2.0])
    A, B = m.jacobians(x, u)
    J_ref, err = richardson_jacobian(lambda z: m.step(z[:4], z[4:]), np.concatenate([x, u]), 4)
    assert err.max() < 1e-10
    np.testing.assert_allclose(np.hstack([A[0], B[0]]), J_ref, rtol=1e-9, atol=1e-11)
    # with F = 0 the energy is conserved up to the RK4 error, which is 4th order in the step
    p = CartpoleParameters()

    def energy(z):
        _, phi, v, om = z
        kin = 0.5 * (p.M + p.m) * v**2 + p.m * p.l * np.cos(phi) * v * om
        return kin + 0.5 * p.m * p.l**2 * om**2 + p.m * p.g * p.l * np.cos(phi)

    def drift(substeps):
        model = cartpole(substeps=substeps).model
        z = np.array([0.0, 0.3, 0.1, 0.0])
        e0 = energy(z)
        for _ in range(20):
            z = model.step(z, [0.0])
        return abs(energy(z) - e0) / abs(e0)

    d2, d4 = drift(2), drift(4)
    assert d2 < 1e-5
    assert 8.0 < d2 / d4 < 32.0  # halving the step divides the error by ~2^4


def test_cstr_analytic_jacobian_matches_complex_step():
    s = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    rng = np.random.default_rng(11)
    X = rng.uniform(-2.0, 1.0, size=(30, 2))
    U = rng.uniform(-1.0, 3.0, size=(30, 1))
    # vector field: analytic vs complex step of model.f
    A, B = s.vector_field_jacobian(X, U)
    h = 1e-20
    Jx = np.stack([s.model.f(X + 1j * h * np.eye(2)[j], U).imag / h for j in range(2)], -1)
    Ju = (s.model.f(X.astype(complex), U + 1j * h).imag / h)[..., None]
    np.testing.assert_allclose(A, Jx, rtol=1e-13, atol=1e-13 * np.abs(Jx).max())
    np.testing.assert_allclose(B, Ju, rtol=1e-13, atol=1e-13 * np.abs(Ju).max())
    # the scaled field equals the physical one
    ref = cstr_rhs(s.to_physical_state(X), s.to_physical_input(U), s.params) / s.x_scale
    np.testing.assert_allclose(s.model.f(X, U), ref, rtol=1e-13, atol=1e-12)
    # discrete map: chain rule through RK4 (analytic) vs complex step (default)
    sa = cstr(dt=0.1, T_bounds=(300.0, 351.0), analytic_jacobian=True, substeps=2)
    sc = cstr(dt=0.1, T_bounds=(300.0, 351.0), substeps=2)
    Aa, Ba, ca = sa.model.linearize_stages(X, U)
    Ac, Bc, cc = sc.model.linearize_stages(X, U)
    np.testing.assert_allclose(Aa, Ac, rtol=1e-12, atol=1e-12 * np.abs(Ac).max())
    np.testing.assert_allclose(Ba, Bc, rtol=1e-12, atol=1e-12 * np.abs(Bc).max())
    np.testing.assert_allclose(ca, cc, rtol=1e-12, atol=1e-12)
