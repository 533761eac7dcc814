"""CasADi models (robmpc.models.casadi.from_casadi): agreement with the numpy plants, AD
Jacobians of non-smooth models, compiled vs virtual machine, the library cache, bad input, and
the converged SQP with a CasADi model."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

import robmpc  # noqa: E402
from robmpc.exceptions import DimensionError, ModelError, ValidationError  # noqa: E402
from robmpc.models.casadi import CasadiFallbackWarning, CasadiModel, from_casadi  # noqa: E402
from robmpc.systems.cartpole import cartpole  # noqa: E402
from robmpc.systems.casadi_forms import (  # noqa: E402
    cartpole_casadi,
    cstr_casadi,
    planar_quadrotor_casadi,
)
from robmpc.systems.cstr import cstr  # noqa: E402
from robmpc.systems.zoo_nonlinear import planar_quadrotor  # noqa: E402

N_POINTS = 500


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("casadi_cache")


@pytest.fixture(autouse=True)
def _private_cache(cache, monkeypatch):
    """Compiled libraries go to a temporary cache, not the user's."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))


def _box_points(system, k, seed=0):
    rng = np.random.default_rng(seed)
    X = system.x_lb + (system.x_ub - system.x_lb) * rng.random((k, system.model.nx))
    U = system.u_lb + (system.u_ub - system.u_lb) * rng.random((k, system.model.nu))
    return X, U


def _rel(a, b):
    """Max over points of |a - b| relative to max(1, the point's largest |b|)."""
    ax = tuple(range(1, b.ndim))
    return float(np.max(np.max(np.abs(a - b), axis=ax) / np.maximum(1.0, np.abs(b).max(axis=ax))))


# -- the two forms of the example plants -------------------------------------------------------


@pytest.mark.parametrize(
    "pair",
    [
        # the CSTR on its operating box of the tube studies (T <= 351 K); RK4 of the stiff
        # runaway region amplifies rounding differences far beyond 1e-12 relative
        (lambda: cstr_casadi(T_bounds=(300.0, 351.0)), lambda: cstr(T_bounds=(300.0, 351.0))),
        (cartpole_casadi, cartpole),
        (planar_quadrotor_casadi, planar_quadrotor),
    ],
    ids=["cstr", "cartpole", "planar_quadrotor"],
)
def test_casadi_forms_agree_with_numpy_models(pair) -> None:
    sc, sn = pair[0](), pair[1]()
    assert isinstance(sc.model, CasadiModel)
    X, U = _box_points(sn, N_POINTS)
    Fc, Ac, Bc = sc.model.step(X, U), *sc.model.jacobians(X, U)
    Fn, An, Bn = sn.model.step(X, U), *sn.model.jacobians(X, U)
    assert _rel(Fc, Fn) <= 1e-12
    assert _rel(Ac, An) <= 1e-12
    assert _rel(Bc, Bn) <= 1e-12
    for a, b in zip(sc.model.linearize_stages(X, U), sn.model.linearize_stages(X, U)):
        assert _rel(a, b) <= 1e-12
    # single points and the disturbance keep NonlinearModel's conventions
    w = np.full(sn.model.nw, 1e-3)
    np.testing.assert_allclose(
        sc.model.step(X[0], U[0], w), sn.model.step(X[0], U[0], w), rtol=1e-12, atol=1e-12
    )
    assert sc.model.linearize(X[0], U[0]).A.shape == (sn.model.nx, sn.model.nx)
    # everything but the model is the numpy system's
    np.testing.assert_array_equal(sc.x_ub, sn.x_ub)
    np.testing.assert_array_equal(sc.Q, sn.Q)


def test_compiled_equals_virtual_machine(cache) -> None:
    comp = cstr_casadi(T_bounds=(300.0, 351.0))
    vm = cstr_casadi(T_bounds=(300.0, 351.0), compile=False)
    assert comp.model.info["backend"] == "compiled"
    assert vm.model.info["backend"] == "virtual machine"
    X, U = _box_points(comp, 200, seed=1)
    for a, b in zip(comp.model.linearize_stages(X, U), vm.model.linearize_stages(X, U)):
        assert _rel(a, b) <= 1e-12
    assert _rel(comp.model.step(X, U), vm.model.step(X, U)) <= 1e-12


def _model(cache, expr_scale=1.0, **kw):
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f = ca.vertcat(x[1], -expr_scale * ca.sin(x[0]) + u[0])
    return from_casadi(f, x=x, u=u, dt=0.1, continuous=True, cache_dir=cache, **kw)


def test_library_cache_is_reused(tmp_path) -> None:
    m1 = _model(tmp_path, 2.5)
    m2 = _model(tmp_path, 2.5)
    assert m1.info["backend"] == m2.info["backend"] == "compiled"
    assert m1.info["compiled_now"] and not m2.info["compiled_now"]
    assert m1.info["library"] == m2.info["library"]
    other = _model(tmp_path, 3.5)  # another function: another key, another library
    assert other.info["compiled_now"] and other.info["key"] != m1.info["key"]


def test_no_compiler_falls_back_to_the_vm_with_a_warning(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("CC", raising=False)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        m = _model(tmp_path, 4.5)
    assert m.info["backend"] == "virtual machine" and "compiler" in m.info["fallback_reason"]
    assert any(issubclass(r.category, CasadiFallbackWarning) for r in rec)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _model(tmp_path, 4.5, compile=False)  # asked for: no warning


# -- AD through non-smooth operations -----------------------------------------------------------


def _central(model, X, U, h=1e-6):
    nx, nu = model.nx, model.nu
    A = np.empty((X.shape[0], nx, nx))
    B = np.empty((X.shape[0], nx, nu))
    for j in range(nx):
        e = np.zeros(nx)
        e[j] = h
        A[:, :, j] = (model.step(X + e, U) - model.step(X - e, U)) / (2 * h)
    for j in range(nu):
        e = np.zeros(nu)
        e[j] = h
        B[:, :, j] = (model.step(X, U + e) - model.step(X, U - e)) / (2 * h)
    return A, B


def test_abs_fmax_if_else_jacobians_against_central_differences(tmp_path) -> None:
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f = ca.vertcat(
        x[0] + 0.1 * x[1] * ca.fabs(x[1]),  # w |w|: complex step would get |w|, not 2|w|
        ca.fmax(x[1], 0.5 * u[0]) + ca.if_else(x[0] > 0, x[0] ** 2, -x[0]),
    )
    m = from_casadi(f, x=x, u=u, name="nonsmooth", cache_dir=tmp_path)
    rng = np.random.default_rng(3)
    X = rng.uniform(-2, 2, (300, 2))
    U = rng.uniform(-2, 2, (300, 1))
    # keep away from the kinks (|x1| = 0, x1 = u/2, x0 = 0) by more than the step
    keep = (np.abs(X[:, 1]) > 1e-3) & (np.abs(X[:, 1] - 0.5 * U[:, 0]) > 1e-3)
    keep &= np.abs(X[:, 0]) > 1e-3
    X, U = X[keep], U[keep]
    A, B = m.jacobians(X, U)
    Ad, Bd = _central(m, X, U)
    np.testing.assert_allclose(A, Ad, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(B, Bd, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(A[:, 0, 1], 0.2 * np.abs(X[:, 1]), rtol=1e-14)
    assert m.check_jacobians(X[:5], U[:5]) == 5


# -- interval certificates walk the SX graph ----------------------------------------------------


def test_interval_certificate_of_a_casadi_model_matches_the_numpy_one() -> None:
    from robmpc.tubes import lipschitz_constant

    sc, sn = cstr_casadi(T_bounds=(300.0, 351.0)), cstr(T_bounds=(300.0, 351.0))
    box = (sn.x_lb, sn.x_ub, sn.u_lb, sn.u_ub)
    Lc = lipschitz_constant(sc.model, *box, method="interval", subdivisions=4)
    Ln = lipschitz_constant(sn.model, *box, method="interval", subdivisions=4)
    assert Lc.certified
    np.testing.assert_allclose(Lc.value, Ln.value, rtol=1e-9)


def test_interval_certificate_names_the_unsupported_operation(tmp_path) -> None:
    from robmpc.tubes import lipschitz_constant

    x = ca.SX.sym("x", 1)
    u = ca.SX.sym("u", 1)
    m = from_casadi(ca.if_else(x[0] > 0, x, 0.5 * x) + u, x=x, u=u, cache_dir=tmp_path)
    with pytest.raises(ModelError, match="certify with the numpy model"):
        lipschitz_constant(m, [-1.0], [1.0], [-1.0], [1.0], method="interval")


# -- bad input ----------------------------------------------------------------------------------


def test_bad_input_names_the_argument(tmp_path) -> None:
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    f = ca.vertcat(x[1], u[0])
    with pytest.raises(DimensionError, match="nx=3"):
        from_casadi(f, x=x, u=u, nx=3, cache_dir=tmp_path)
    with pytest.raises(DimensionError, match="nu=2"):
        from_casadi(f, x=x, u=u, nu=2, cache_dir=tmp_path)
    with pytest.raises(DimensionError, match="output has size 1"):
        from_casadi(u[0], x=x, u=u, cache_dir=tmp_path)
    M = ca.SX.sym("M", 2, 2)
    with pytest.raises(DimensionError, match="x must be a column vector"):
        from_casadi(ca.vec(M), x=M, u=u, cache_dir=tmp_path)
    with pytest.raises(ValidationError, match="needs its symbols"):
        from_casadi(f, x=x, cache_dir=tmp_path)
    F3 = ca.Function("F3", [x, u, ca.SX.sym("p")], [f])
    with pytest.raises(ValidationError, match=r"f: .*must have 2 inputs, got 3"):
        from_casadi(F3, cache_dir=tmp_path)
    F2 = ca.Function("F2", [x, u], [f, f])
    with pytest.raises(ValidationError, match="must have 1 output, got 2"):
        from_casadi(F2, cache_dir=tmp_path)
    with pytest.raises(ValidationError, match=r"f must be a casadi\.Function"):
        from_casadi(lambda x, u: x, cache_dir=tmp_path)
    with pytest.raises(ValidationError, match="dt is required"):
        from_casadi(f, x=x, u=u, continuous=True, cache_dir=tmp_path)
    m = from_casadi(ca.Function("F", [x, u], [f]), cache_dir=tmp_path)
    with pytest.raises(DimensionError, match="u must have length 1"):
        m.step(np.zeros(2), np.zeros(2))


def test_function_and_mx_inputs(tmp_path) -> None:
    x = ca.MX.sym("x", 2)
    u = ca.MX.sym("u", 1)
    f = ca.vertcat(x[1], -ca.sin(x[0]) + u)
    m_expr = from_casadi(f, x=x, u=u, dt=0.1, continuous=True, substeps=2, cache_dir=tmp_path)
    m_fun = from_casadi(
        ca.Function("pend", [x, u], [f]), dt=0.1, continuous=True, substeps=2, cache_dir=tmp_path
    )
    X = np.array([[0.1, 0.2], [0.3, -0.4]])
    U = np.array([[0.5], [-0.5]])
    np.testing.assert_allclose(m_expr.step(X, U), m_fun.step(X, U), rtol=1e-14)
    assert m_fun.name == "pend" and m_fun.f is not None  # MX expanded to SX: a numpy form


# -- controllers accept it unchanged ------------------------------------------------------------


def test_converged_sqp_first_input_matches_numpy_model() -> None:
    N = 20
    results = []
    for make in (cstr, cstr_casadi):
        s = make(dt=0.1, T_bounds=(300.0, 351.0))
        ocp = robmpc.OCP(
            s.model,
            N,
            robmpc.QuadraticCost(s.Q, s.R),
            state_set=s.state_set(),
            input_set=s.input_set(),
            state_reference=s.x_ref,
            input_reference=s.u_ref,
        )
        ctrl = robmpc.SuccessiveLinearizationMPC(ocp, "daqp", preset="high")
        st = ctrl.step(s.initial_states["far"])
        assert st.info["sqp"].converged
        results.append(st.u)
    np.testing.assert_allclose(results[1], results[0], atol=1e-8, rtol=0)


def _ocp(s, N):
    return robmpc.OCP(
        s.model,
        N,
        robmpc.QuadraticCost(s.Q, s.R),
        state_set=s.state_set(),
        input_set=s.input_set(),
        state_reference=s.x_ref,
        input_reference=s.u_ref,
    )


REGION = ([-0.5, -0.5], [0.5, 0.1])


@pytest.mark.parametrize(
    "make_ctrl",
    [
        lambda s, ocp: robmpc.SuccessiveLinearizationMPC(
            ocp, "osqp", settings=robmpc.SQPSettings(mode="rti")
        ),
        lambda s, ocp: robmpc.LipschitzTubeMPC(
            ocp, s.disturbance_set(), region=REGION, K="lqr", norm="lqr", preset="high"
        ),
        lambda s, ocp: robmpc.ContractionTubeMPC(
            ocp, s.disturbance_set(), region=REGION, preset="high"
        ),
        lambda s, ocp: robmpc.RobustSLMPC(
            ocp,
            s.disturbance_set(),
            region=REGION,
            rho=0.9,
            robust_settings=robmpc.RobustSLSettings(error_model="nominal"),
        ),
    ],
    ids=["rti", "lipschitz", "contraction", "robust_sl"],
)
def test_nonlinear_controllers_accept_the_casadi_model(make_ctrl) -> None:
    us = []
    for make in (cstr, cstr_casadi):
        s = make(dt=0.1, T_bounds=(300.0, 351.0), w_bound=2e-3)
        ctrl = make_ctrl(s, _ocp(s, 10))
        x = s.to_scaled_state((0.47, 347.0))
        st = ctrl.step(x)
        assert st.success
        us.append([st.u, ctrl.step(s.model.step(x, st.u)).u])
    np.testing.assert_allclose(us[1], us[0], atol=1e-6, rtol=0)


def test_casadi_parameter_affine_model_agrees_and_drives_adaptive_sl() -> None:
    sc, sn = cstr_casadi(T_bounds=(300.0, 351.0)), cstr(T_bounds=(300.0, 351.0))
    pc, pn = sc.parameter_model, sn.parameter_model
    X, U = _box_points(sn, 200, seed=4)
    th = np.array([1.03, 0.96])
    assert _rel(pc.step(X, U, th), pn.step(X, U, th)) <= 1e-12
    assert _rel(pc.regressor(X, U), pn.regressor(X, U)) <= 1e-12
    assert _rel(pc.to_nonlinear(th).step(X, U), pn.to_nonlinear(th).step(X, U)) <= 1e-12
    aug = pc.augmented_model()
    V = np.hstack([U, np.tile(th, (len(U), 1))])
    assert isinstance(aug, CasadiModel) and aug.nu == 3
    assert _rel(aug.step(X, V), pn.step(X, U, th)) <= 1e-12
    # the adaptive SL controller takes the CasADi parameter model unchanged
    us = []
    for s in (
        cstr(dt=0.1, Tc_bounds=(250.0, 350.0)),
        cstr_casadi(dt=0.1, Tc_bounds=(250.0, 350.0)),
    ):
        ocp = robmpc.OCP(
            s.parameter_model,
            15,
            robmpc.QuadraticCost(np.eye(2), np.eye(1)),
            state_set=robmpc.Polytope.box(s.x_lb, s.x_ub),
            input_set=robmpc.Polytope.box(s.u_lb, s.u_ub),
        )
        ctrl = robmpc.AdaptiveSLMPC(
            ocp,
            robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
            0.005,
            x_ref=s.x_ref,
            u_ref=s.u_ref,
            region=([-0.6, -0.6], [0.6, 0.6]),
            settings=robmpc.AdaptiveSettings(rho=0.95, terminal="none"),
        )
        st = ctrl.step(s.to_scaled_state((0.47, 347.0)))
        assert st.success
        us.append(st.u)
    np.testing.assert_allclose(us[1], us[0], atol=1e-6, rtol=0)


def test_pickle_round_trip(tmp_path) -> None:
    import pickle

    m = _model(tmp_path, 1.5)
    m2 = pickle.loads(pickle.dumps(m))
    assert isinstance(m2, CasadiModel) and not m2.info["compiled_now"]  # from the cache
    X = np.array([[0.1, 0.2], [0.3, -0.4]])
    U = np.array([[0.5], [-0.5]])
    np.testing.assert_array_equal(m2.step(X, U), m.step(X, U))


def test_adaptive_sl_linearizes_with_the_models_augmented_map() -> None:
    # AdaptiveSLMPC takes the CasADi model's augmented map (AD, one compiled call) for its
    # per-step linearization; the complex-step map of the same f0, G (the numpy path, an
    # independent derivative) gives the same stage model to 1e-10
    from robmpc.controllers.adaptive.socp import StageModel

    s = cstr_casadi(dt=0.1, Tc_bounds=(250.0, 350.0))
    ocp = robmpc.OCP(
        s.parameter_model,
        15,
        robmpc.QuadraticCost(s.Q, s.R),
        state_set=robmpc.Polytope.box(s.x_lb, s.x_ub),
        input_set=robmpc.Polytope.box(s.u_lb, s.u_ub),
    )
    ctrl = robmpc.AdaptiveSLMPC(
        ocp,
        robmpc.Ellipsoid.ball([1.0, 1.0], 0.05),
        0.005,
        x_ref=s.x_ref,
        u_ref=s.u_ref,
        region=([-0.6, -0.6], [0.6, 0.6]),
        settings=robmpc.AdaptiveSettings(rho=0.95, terminal="none"),
    )
    assert isinstance(ctrl._linearization_model, CasadiModel)
    rng = np.random.default_rng(7)
    Z = rng.uniform(-0.5, 0.5, (15, 2))
    V = rng.uniform(-0.5, 0.5, (15, 1))
    fast = ctrl.linearize(Z, V)
    ctrl._linearization_model = ctrl.augmented  # the complex-step map
    slow = ctrl.linearize(Z, V)
    assert isinstance(fast, StageModel)
    for name in ("A", "B", "a", "Ai", "Bi", "di"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=0, atol=1e-10)
    # and the closed loops agree: a few steps on either linearization
    x0 = s.to_scaled_state((0.47, 347.0))
    runs = []
    for model in (ctrl.augmented, None):
        ctrl.reset()
        if model is None:
            ctrl._linearization_model = s.parameter_model.augmented_model(
                x_test=s.x_ref, u_test=np.concatenate([s.u_ref, ctrl.prior_center])
            )
        x, us = x0.copy(), []
        for _ in range(3):
            st = ctrl.step(x)
            assert st.success
            us.append(st.u)
            x = s.model.step(x, st.u)
        runs.append(np.array(us))
    # (the SOCP solver's tolerance amplifies the 1e-15 differences of the two derivatives)
    np.testing.assert_allclose(runs[1], runs[0], rtol=0, atol=1e-8)


def test_casadi_model_counts_its_evaluations():
    """``evaluations`` counts batched calls, as for the numpy model (construction excluded)."""
    s = cstr_casadi(compile=False)
    m = s.model
    assert m.evaluations == 0
    X = np.tile(np.asarray(s.x_ref, float), (5, 1))
    U = np.tile(np.asarray(s.u_ref, float), (5, 1))
    m.step(X, U)
    m.linearize_stages(X, U)
    assert m.evaluations == 2
