"""The problem zoo (robmpc.systems.catalog): every entry against its own claims, closed forms,
independent integrations and the published numbers of its source.

Invariants checked for every entry: dimensions and kind as catalogued, ``F(x_ref, u_ref) =
x_ref``, initial states in X, cold starts steady under their recorded input in U, ``u_ref`` in
U, Q PSD, R PD, the claimed open-loop (in)stability equal to the spectral radius of the
linearization, Jacobians equal to Richardson-extrapolated central differences of the discrete
map. Linear entries: the model is the zero-order hold of the continuous matrices
(scipy.signal.cont2discrete), and ConstraintTighteningMPC is feasible at the "near" state.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from _helpers import richardson_jacobian
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

import robmpc
from robmpc.exceptions import ModelError, ValidationError
from robmpc.systems import catalog, load

ENTRIES = catalog()
NAMES = [e.name for e in ENTRIES]
LINEAR = [e.name for e in catalog("linear")]
NONLINEAR = [e.name for e in catalog("nonlinear")]
_BUILT: dict[str, object] = {}


def built(name):
    if name not in _BUILT:
        _BUILT[name] = load(name)
    return _BUILT[name]


def entry(name):
    return next(e for e in ENTRIES if e.name == name)


def in_box(s, x, tol=1e-12):
    H, h = s.state_constraints
    return bool(np.all(H @ x <= h + tol * (1 + np.abs(h))))


def in_U(s, u, tol=1e-12):
    H, h = s.input_constraints
    return bool(np.all(H @ u <= h + tol * (1 + np.abs(h))))


# ------------------------------------------------------------------------------------------
# the catalogue itself
# ------------------------------------------------------------------------------------------


def test_catalog_is_static_and_covers_the_issue():
    t = time.perf_counter()
    for _ in range(1000):
        catalog()
    assert time.perf_counter() - t < 0.5  # static data: nothing is built
    assert len(NAMES) == len(set(NAMES))
    assert len(LINEAR) >= 12 and len(NONLINEAR) >= 8
    nxs = {e.nx for e in catalog("linear")}
    assert min(nxs) == 2 and max(nxs) == 12
    assert {"cstr", "cstr_physical", "cartpole", "pendulum_drag"} <= set(NONLINEAR)
    assert any(e.parameter_affine for e in ENTRIES)
    assert {e.name for e in ENTRIES if e.parameter_affine} >= {"cstr", "cstr_physical"}
    # low-rank disturbance input, open-loop unstable (spectral radius > 1), badly scaled
    assert any(e.nw == 1 and e.nx > 1 for e in catalog("linear"))
    rho = {n: max(abs(np.linalg.eigvals(built(n).model.A))) for n in LINEAR}
    assert sum(r > 1.01 for r in rho.values()) >= 2
    spans = []
    for n in LINEAR:
        Ac = built(n).extra["Ac"]
        nz = np.abs(Ac[Ac != 0])
        spans.append(nz.max() / nz.min())
    assert max(spans) > 1e6


def test_catalog_filters_and_load_errors():
    assert all(e.kind == "linear" for e in catalog("linear"))
    assert catalog("linear") + catalog("nonlinear") == catalog()
    with pytest.raises(ValidationError, match="kind"):
        catalog("hybrid")
    with pytest.raises(ValidationError, match=r"dc_motor"):
        load("dc_motr")
    s = load("dc_motor", horizon=7)
    assert s.horizon == 7 and s.name == "dc_motor"
    assert entry("oscillating_masses_2").build().name == "oscillating_masses_2"


# ------------------------------------------------------------------------------------------
# invariants of every entry
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_entry_matches_catalog_and_is_consistent(name):
    e, s = entry(name), built(name)
    assert (s.nx, s.nu, s.nw) == (e.nx, e.nu, e.nw)
    assert s.kind == e.kind
    assert s.E.shape == (e.nx, e.nw)
    assert (s.parameter_model is not None) == e.parameter_affine
    assert s.open_loop_stable is e.open_loop_stable
    assert s.reference and s.disturbance_meaning and s.description
    assert len(s.state_names) == len(s.state_units) == s.nx
    assert len(s.input_names) == len(s.input_units) == s.nu
    assert s.horizon >= 1 and np.all(s.w_bound > 0)
    # the target is an equilibrium inside X and U
    np.testing.assert_allclose(s.model.step(s.x_ref, s.u_ref), s.x_ref, rtol=0, atol=1e-9)
    assert in_box(s, s.x_ref) and in_U(s, s.u_ref)
    # weights
    assert np.linalg.eigvalsh(s.Q).min() >= -1e-12 * max(1.0, np.abs(s.Q).max())
    assert np.linalg.eigvalsh(s.R).min() > 0
    np.testing.assert_array_equal(s.Q, s.Q.T)
    # named initial states: near, far, and at least one cold start, all in X
    starts = s.initial_states
    assert {"near", "far"} <= set(starts) and any(k.startswith("cold") for k in starts)
    for k, x in starts.items():
        assert in_box(s, x), (k, x)
    # near is nearer to the target than far, in the cost's metric plus a unit floor
    d = {
        k: np.sqrt((x - s.x_ref) @ (s.Q + 1e-6 * np.eye(s.nx)) @ (x - s.x_ref))
        for k, x in starts.items()
    }
    assert d["near"] < d["far"] and d["near"] < min(v for k, v in d.items() if k.startswith("cold"))
    # cold starts: steady states held by the recorded constant input in U, far from the target
    for k, (x, u) in s.cold_starts.items():
        assert in_U(s, u)
        np.testing.assert_allclose(s.model.step(x, u), x, rtol=1e-12, atol=1e-10)
        assert d[k] > 3 * d["near"]


@pytest.mark.parametrize("name", NAMES)
def test_open_loop_stability_claim_matches_eigenvalues(name):
    s = built(name)
    A = s.model.linearize(s.x_ref, s.u_ref).A
    rho = max(abs(np.linalg.eigvals(A)))
    if s.open_loop_stable:
        assert rho < 1 - 1e-6
    else:
        assert rho >= 1 - 1e-9


@pytest.mark.parametrize("name", NONLINEAR)
def test_nonlinear_jacobians_match_central_differences(name):
    """At the target and at the near state (exact Jacobians, incl. the analytic one of the
    non-analytic drag model): Richardson-extrapolated central differences of the RK4 map."""
    s = built(name)
    nx = s.nx
    for x in (s.x_ref, s.initial_states["near"], s.initial_states["far"]):
        u = s.u_ref
        z = np.concatenate([x, u])

        def F(zz):
            return s.model.step(zz[:nx], zz[nx:])

        J, err = richardson_jacobian(F, z, nx, h0=1e-3 * max(1.0, np.abs(z).max()))
        A, B = s.model.jacobians(x, u)
        Jm = np.hstack([A[0], B[0]])
        np.testing.assert_allclose(Jm, J, rtol=1e-6, atol=1e-8 + 10 * err.max())


@pytest.mark.parametrize("name", NONLINEAR)
def test_nonlinear_rk4_matches_an_independent_integration(name):
    """One sample of the RK4 map against scipy's adaptive integrator on the vector field."""
    s = built(name)
    f = s.model.f
    x, u = s.initial_states["far"], s.u_ref
    sol = solve_ivp(
        lambda t, y: np.asarray(f(y[None], u[None]))[0],
        (0.0, s.model.dt),
        x,
        rtol=1e-11,
        atol=1e-12,
        method="DOP853",
    )
    scale = np.maximum(1.0, np.abs(x))
    np.testing.assert_allclose(s.model.step(x, u) / scale, sol.y[:, -1] / scale, atol=2e-4)


@pytest.mark.parametrize("name", [e.name for e in ENTRIES if e.parameter_affine])
def test_parameter_model_at_nominal_is_the_plant(name):
    """Linear: the same discrete map; nonlinear: the forward-Euler step of the same field."""
    s = built(name)
    pm = s.parameter_model
    assert (pm.nx, pm.nu) == (s.nx, s.nu)
    th = pm.theta_nominal
    for x in (s.initial_states["near"], s.initial_states["far"]):
        u = s.u_ref + 0.1 * (s.u_ub - s.u_lb) * np.linspace(-1, 1, s.nu) / 2
        if s.kind == "linear":
            np.testing.assert_allclose(pm.step(x, u, theta=th), s.model.step(x, u), rtol=1e-12)
        else:
            euler = x + s.model.dt * np.asarray(s.model.f(x[None], u[None]))[0]
            np.testing.assert_allclose(pm.step(x, u, theta=th), euler, rtol=1e-12, atol=1e-14)
    # a perturbed parameter changes the map (the parameter is identifiable from some step)
    x = s.initial_states["far"]
    assert not np.allclose(pm.step(x, u, theta=1.2 * th), pm.step(x, u, theta=th))


@pytest.mark.parametrize("name", LINEAR)
def test_linear_zoh_matches_cont2discrete(name):
    s = built(name)
    Ac, Bc, Ec = s.extra["Ac"], s.extra["Bc"], s.extra.get("Ec")
    dt = s.model.dt
    G = Bc if Ec is None else np.hstack([Bc, Ec])
    Ad, Gd, *_ = scipy.signal.cont2discrete((Ac, G, np.eye(s.nx), 0), dt, method="zoh")
    np.testing.assert_allclose(s.model.A, Ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(s.model.B, Gd[:, : s.nu], rtol=1e-9, atol=1e-12)
    if Ec is not None:
        np.testing.assert_allclose(s.model.E, Gd[:, s.nu :], rtol=1e-9, atol=1e-12)
    # and A = expm(Ac dt) directly
    np.testing.assert_allclose(s.model.A, scipy.linalg.expm(Ac * dt), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("name", LINEAR)
def test_constraint_tightening_feasible_at_near(name):
    """W is sized so that the robust controller is feasible at the near state and horizon."""
    s = built(name)
    ocp = robmpc.OCP(
        s.model,
        s.horizon,
        robmpc.QuadraticCost(s.Q, s.R),
        state_set=s.state_set(),
        input_set=s.input_set(),
    )
    ctrl = robmpc.ConstraintTighteningMPC(ocp, s.disturbance_set(), solver="clarabel")
    step = ctrl.step(s.initial_states["near"])
    assert step.status.is_success and not step.fallback
    assert in_U(s, step.u, tol=1e-6)


@pytest.mark.parametrize("name", LINEAR)
def test_nominal_mpc_feasible_from_every_initial_state(name):
    """Every listed start, far and cold ones included, is feasible for nominal MPC at the
    listed horizon (the zoo's starts are usable by every controller's nominal problem)."""
    s = built(name)
    ocp = robmpc.OCP(
        s.model,
        s.horizon,
        robmpc.QuadraticCost(s.Q, s.R),
        state_set=s.state_set(),
        input_set=s.input_set(),
    )
    ctrl = robmpc.MPC(ocp, solver="clarabel")
    for k, x in s.initial_states.items():
        step = ctrl.step(x)
        assert step.status.is_success and not step.fallback, k


# ------------------------------------------------------------------------------------------
# published numbers
# ------------------------------------------------------------------------------------------


def test_cstr_physical_steady_states_seborg():
    """Low steady state (0.877, 324.5) and the unstable middle one (0.5, 350) at T_c = 300 K;
    the physical and scaled models are the same map."""
    s = built("cstr_physical")
    cold = s.initial_states["cold"]
    assert cold[0] == pytest.approx(0.877, abs=1e-3) and cold[1] == pytest.approx(324.5, abs=0.05)
    assert s.x_ref[0] == pytest.approx(0.5, abs=1e-3) and s.x_ref[1] == 350.0
    assert s.u_ref[0] == pytest.approx(300.0, abs=0.01)
    # independent: C_A from the mass balance, T_c from the energy balance, at T = 324.4784
    k = 7.2e10 * np.exp(-8750.0 / s.initial_states["cold"][1])
    assert s.initial_states["cold"][0] == pytest.approx(1.0 / (1.0 + k), rel=1e-12)
    # continuous Jacobian at the target: one unstable real eigenvalue (2.83 1/min)
    field = robmpc.NonlinearModel(s.model.f, 2, 1, x_test=s.x_ref, u_test=s.u_ref)
    A, _ = field.jacobians(s.x_ref, s.u_ref)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(A[0]).real), [-0.4543, 2.8334], atol=2e-3)
    sc = built("cstr")
    for x in (s.initial_states["far"], s.initial_states["cold"]):
        xs_next = sc.model.step(sc.to_scaled_state(x), sc.to_scaled_input(s.u_ref))
        np.testing.assert_allclose(
            sc.to_physical_state(xs_next), s.model.step(x, s.u_ref), rtol=1e-10
        )
    np.testing.assert_allclose(
        sc.to_physical_state(sc.initial_states["cold"]), s.initial_states["cold"], rtol=1e-12
    )
    # the parameter-affine model is the Euler step of the same field at the nominal parameter
    pm = s.parameter_model
    x, u = s.initial_states["near"], s.u_ref
    euler = x + s.model.dt * np.asarray(s.model.f(x[None], u[None]))[0]
    np.testing.assert_allclose(pm.step(x, u, theta=np.ones(2)), euler, rtol=1e-12)


def test_bioreactor_bequette_steady_states():
    s = built("bioreactor")
    np.testing.assert_allclose(s.x_ref, [0.995103, 1.512243], atol=2e-6)
    np.testing.assert_allclose(s.initial_states["cold"], [1.530163, 0.174593], atol=2e-6)
    # wash-out is the third steady state
    f = s.model.f
    np.testing.assert_allclose(f(np.array([[0.0, 4.0]]), np.array([[0.3]])), 0.0, atol=1e-15)
    # the parameter model at the nominal parameter is the Euler step of the same field
    x, u = s.initial_states["near"], s.u_ref
    euler = x + s.model.dt * np.asarray(f(x[None], u[None]))[0]
    np.testing.assert_allclose(s.parameter_model.step(x, u, theta=[1.0]), euler, rtol=1e-12)


def test_quadruple_tank_johansson_time_constants_and_gains():
    s = built("quadruple_tank")
    T = s.extra["T"]
    np.testing.assert_allclose(T, [62.0, 90.0, 23.0, 30.0], rtol=0.04)  # paper: (62, 90, 23, 30)
    # transfer matrix at s = 0 with y = kc (h1, h2): the paper's G-(0) = [[2.6, 1.5], [1.4, 2.8]]
    Ac, Bc = s.extra["Ac"], s.extra["Bc"]
    C = 0.5 * np.eye(4)[:2]
    G0 = -C @ np.linalg.solve(Ac, Bc)
    np.testing.assert_allclose(G0, [[2.6, 1.5], [1.4, 2.8]], atol=0.06)
    # gamma1 + gamma2 > 1: minimum phase, the transmission zeros are in the left half plane
    z = np.roots(np.polymul([T[2], 1.0], [T[3], 1.0]) * 0.7 * 0.6 - [0, 0, 0.3 * 0.4])
    assert np.all(z.real < 0)


def test_aircraft_pitch_ctms_transfer_function():
    s = built("aircraft_pitch")
    num, den = scipy.signal.ss2tf(s.extra["Ac"], s.extra["Bc"], [[0.0, 0.0, 1.0]], [[0.0]])
    np.testing.assert_allclose(den, [1.0, 0.739, 0.921, 0.0], atol=5e-4)
    np.testing.assert_allclose(num[0][-2:], [1.151, 0.1774], rtol=1e-3)


def test_dc_motor_ctms_transfer_function():
    """CTMS: P(s) = 0.0274 / (8.878e-12 s^3 + 1.291e-05 s^2 + 0.0007648 s)."""
    s = built("dc_motor")
    num, den = scipy.signal.ss2tf(s.extra["Ac"], s.extra["Bc"], [[1.0, 0.0, 0.0]], [[0.0]])
    num, den = num[0] * 8.878e-12 / den[0], den * 8.878e-12 / den[0]
    np.testing.assert_allclose(den, [8.878e-12, 1.291e-5, 7.648e-4, 0.0], rtol=1e-3, atol=1e-16)
    np.testing.assert_allclose(num[-1], 0.0274, rtol=1e-3)
    # load torque enters the speed equation only, with -1/J
    np.testing.assert_allclose(s.extra["Ec"].ravel(), [0.0, -1.0 / 3.2284e-6, 0.0])


def test_afti16_bemporad_data_and_instability():
    s = built("afti16")
    Ac = s.extra["Ac"]
    assert Ac[0, 1] == -60.5651 and Ac[2, 1] == 43.2541 and s.extra["Bc"][2, 0] == -17.251
    ev = np.linalg.eigvals(Ac)
    # the open-loop poles of the MPC Toolbox example: -7.6636, 5.4530, -0.0075 +- 0.0556i
    np.testing.assert_allclose(np.sort(ev.real), [-7.6636, -0.0075, -0.0075, 5.4530], atol=1e-4)
    np.testing.assert_allclose(np.sort(np.abs(ev.imag)), [0, 0, 0.0556, 0.0556], atol=1e-4)
    np.testing.assert_array_equal(s.u_ub, [25.0, 25.0])
    assert s.x_ub[1] == 0.5  # |alpha| <= 0.5 deg
    np.testing.assert_allclose(
        Ac @ s.initial_states["cold"] + s.extra["Bc"] @ s.steady_inputs["cold"], 0.0, atol=1e-10
    )


def test_paper_machine_ying_data():
    s = built("paper_machine")
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(s.extra["Ac"]).real), [-1.93, -0.63, -0.426, -0.426]
    )
    assert s.extra["Bc"][0, 0] == 1.274 and s.extra["Bc"][2, 1] == -0.65
    np.testing.assert_array_equal(s.extra["Ec"].ravel(), [0.0, 0.0, 0.203, 0.0])


def test_ball_and_beam_ctms_coefficient():
    s = built("ball_and_beam")
    a = s.extra["Ac"][1, 2]
    assert a == pytest.approx(7.0, rel=2e-3)
    assert a * 0.03 / 1.0 == pytest.approx(0.21, rel=2e-3)  # CTMS P(s) = 0.21 / s^2


def test_cartpole_linear_poles_and_consistency_with_nonlinear():
    s = built("cartpole_linear")
    lam = np.sqrt((1.0 + 0.1) * 9.81 / (1.0 * 0.5))
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(s.extra["Ac"]).real), [-lam, 0.0, 0.0, lam], atol=1e-6
    )
    nl = built("cartpole")
    A = nl.model.linearize(nl.x_ref, nl.u_ref).A
    # RK4 (2 substeps of 0.025 s) against exact ZOH: agree to the RK4 error
    np.testing.assert_allclose(A, s.model.A, atol=1e-5)


def test_building_nominal_heating_energy_balance():
    """Absolute temperatures: 21 C inside, 5 C outside, masses at the series-resistance value,
    nominal heating: the continuous model is at rest (independent computation of Q0)."""
    s = built("building_thermal")
    Ram, Rao, Rmo, _ = s.extra["R"]
    Q0 = 16.0 / Rao + 16.0 / (Ram + Rmo)
    assert s.extra["Q0"] == pytest.approx(Q0)
    Tm = (21.0 * Rmo + 5.0 * Ram) / (Ram + Rmo)
    x_abs = np.array([21.0, 21.0, Tm, Tm])
    rate = s.extra["Ac"] @ x_abs + s.extra["Bc"] @ [Q0, Q0] + s.extra["Ec"][:, 0] * 5.0
    np.testing.assert_allclose(rate, 0.0, atol=1e-12)
    assert s.u_lb[0] == pytest.approx(-Q0)  # heaters cannot cool


def test_two_tank_torricelli_steady_state():
    s = built("two_tank")
    k, a, g = s.extra["k"], s.extra["a"][0], s.extra["g"]
    h = (k * 3.0 / a) ** 2 / (2 * g)
    np.testing.assert_allclose(s.x_ref, [h, h], rtol=1e-14)
    # independent root of the upper-tank balance for the cold start
    hc = brentq(lambda z: k * 1.5 - a * np.sqrt(2 * g * z), 0.1, 20.0, xtol=1e-14)
    np.testing.assert_allclose(s.initial_states["cold"], [hc, hc], rtol=1e-10)


def test_pendulum_drag_needs_its_analytic_jacobian():
    """The drag w|w| is not analytic: a complex step through np.abs gives d(w|w|)/dw = |w|
    instead of 2|w|. The model's Jacobian is the exact one (central differences agree)."""
    s = built("pendulum_drag")
    c = s.extra["drag"]
    x, u = np.array([2.5, 1.5]), np.array([0.5])
    h = 1e-20
    xc = x + np.array([0.0, 1j * h])
    f_c = np.asarray(s.model.f(xc[None], u[None].astype(complex)))[0]
    assert f_c[1].imag / h == pytest.approx(-c * abs(x[1]), rel=1e-12)  # the wrong answer
    A, _ = s.extra["jacobian"](x[None], u[None])
    assert A[0, 1, 1] == pytest.approx(-2 * c * abs(x[1]), rel=1e-14)

    def F(z):
        return s.model.step(z[:2], z[2:])

    J, _ = richardson_jacobian(F, np.concatenate([x, u]), 2, h0=1e-3)
    Ad, Bd = s.model.jacobians(x, u)
    np.testing.assert_allclose(np.hstack([Ad[0], Bd[0]]), J, rtol=1e-8, atol=1e-10)
    assert s.E.shape == (2, 1)
    # without it, the construction check of the complex-step Jacobian refuses the model
    with pytest.raises(ModelError):
        robmpc.NonlinearModel(
            s.model.f,
            2,
            1,
            s.model.dt,
            continuous=True,
            x_bounds=(s.x_lb, s.x_ub),
            u_bounds=(s.u_lb, s.u_ub),
        )


def test_van_der_pol_linearization_khalil():
    s = built("van_der_pol")
    field = robmpc.NonlinearModel(s.model.f, 2, 1)
    A, _ = field.jacobians(np.zeros(2), np.zeros(1))
    np.testing.assert_allclose(A[0], [[0.0, 1.0], [-1.0, 1.0]], atol=1e-15)
    ev = np.linalg.eigvals(A[0])
    np.testing.assert_allclose(np.sort_complex(ev), [0.5 - 0.75**0.5 * 1j, 0.5 + 0.75**0.5 * 1j])
    # the cold start (-1.5, 0) is an asymptotically stable equilibrium (|a| > 1)
    Ac, _ = field.jacobians(s.initial_states["cold"], s.steady_inputs["cold"])
    assert np.linalg.eigvals(Ac[0]).real.max() < 0


def test_kinematic_car_and_planar_quadrotor_hover():
    car = built("kinematic_car")
    lin = car.model.linearize(car.x_ref, car.u_ref)
    ctrb = np.hstack([np.linalg.matrix_power(lin.A, i) @ lin.B for i in range(3)])
    assert np.linalg.matrix_rank(ctrb) == 3
    # parked: the linearization cannot steer (the cold start is hard for linearization)
    park = car.model.linearize(car.initial_states["cold"], car.steady_inputs["cold"])
    assert abs(park.B[0, 1]) < 1e-15 and abs(park.B[1, 1]) < 1e-15
    quad = built("planar_quadrotor")
    np.testing.assert_allclose(quad.u_ref.sum(), 0.468 * 9.81, rtol=1e-14)
    lin = quad.model.linearize(quad.x_ref, quad.u_ref)
    ctrb = np.hstack([np.linalg.matrix_power(lin.A, i) @ lin.B for i in range(6)])
    assert np.linalg.matrix_rank(ctrb) == 6


def test_quadrotor_hover_structure():
    s = built("quadrotor_hover")
    Ac, Bc = s.extra["Ac"], s.extra["Bc"]
    assert Ac[6, 4] == 9.81 and Ac[7, 3] == -9.81
    np.testing.assert_allclose(
        np.diag(Bc[8:, :]), [1 / 0.468, 1 / 4.856e-3, 1 / 4.856e-3, 1 / 8.801e-3]
    )
    ctrb = np.hstack([np.linalg.matrix_power(s.model.A, i) @ s.model.B for i in range(12)])
    assert np.linalg.matrix_rank(ctrb) == 12


def test_oscillating_masses_cold_start_is_the_static_deflection():
    s = built("oscillating_masses_4")
    n = 4
    lap = 2 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    T = s.extra["Bc"][n:]
    p = s.initial_states["cold"][:n]
    np.testing.assert_allclose(lap @ p, T @ s.steady_inputs["cold"], atol=1e-14)
    np.testing.assert_array_equal(s.x0, s.initial_states["far"])  # x0 kept as before


def test_readme_plants_table_lists_the_catalog():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = text.split("## Plants", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in section.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            rows[cells[0].strip("`")] = cells[1:6]
    assert set(rows) == set(NAMES)
    for e in ENTRIES:
        stable = "yes" if e.open_loop_stable else "no"
        assert rows[e.name] == [e.kind, str(e.nx), str(e.nu), str(e.nw), stable], e.name
