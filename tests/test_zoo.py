"""Every controller family on every zoo plant it applies to (issue 12, section 2).

The plants are the zoo of ``robmpc.systems`` (:func:`benchmarks.zoo.zoo_plants`) and the
controllers are built as a new user writes them, with default solvers and settings
(:func:`benchmarks.zoo.controllers_for`, shared with ``benchmarks/zoo.py``). Checked:

* construction finishes within ``BUILD_LIMIT`` seconds, or is refused with a robmpc error
  that has a message; where it finishes, its offline result is checked independently (LQR /
  DARE terminal weights by scipy, Chisci margins by closed-form support sums of the box W and
  terminal invariance by HiGHS LPs, rigid-tube invariance of Z by HiGHS LPs, Lipschitz
  constants and contraction rates against fresh samples of the model);
* every applied input lies in U, from every listed initial state (fallback paths included);
* robust controllers, started where their first step is a successful solve, never violate X
  or U in closed loop under vertex and uniform disturbances in W (``Trajectory.violations``);
* on linear plants every backend that reports success gives the first input of an
  independent cvxpy transcription of the same OCP, in both QP forms.

Cases that fail because of a defect listed in issue 12 are marked xfail (not strict) with
the item number, so that the mark can go when the fix lands.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import linprog

import robmpc
from benchmarks.zoo import (
    BuildTimeout,
    Family,
    controllers_for,
    finishes_in_child,
    initial_states,
    is_linear,
    linear_ocp,
    region_box,
    time_limit,
    zoo_plants,
)
from robmpc.exceptions import RobMPCError
from robmpc.systems import ExampleSystem

BUILD_LIMIT = 60.0  # seconds; contraction-metric LMIs take 20-30 s on a loaded 2-core machine
VERTEX_RUNS, UNIFORM_RUNS, STEPS = 4, 4, 15
INPUT_STEPS = 10

PLANTS = {s.name: s for s in zoo_plants()}
FAMILIES = {name: {f.name: f for f in controllers_for(s)} for name, s in PLANTS.items()}

# Cases where a refusal is wrong: the issue's own reports (a 3-state motor with a box W; a
# flat E W of a 3-state motor).
MUST_BUILD = {("dc_motor_box", "TubeMPC"), ("dc_motor", "TubeMPC")}

# (plant, family, check) -> reason; check in {"build", "inputs", "closed_loop"}
# ("build" marks every check of the case: nothing runs without a controller). Empty: the
# defects of issue 12 that these checks found (items 2, 3, 4, 7, 10, the unbounded
# contraction-metric LMI and the unresolved solver='auto') are fixed on main.
KNOWN: dict[tuple[str, str, str], str] = {}
# constructions that can hang inside one C call or eat memory: tried in a child process first
HANGS: set[tuple[str, str]] = set()
HANG_LIMIT = 10.0  # seconds for the known hangs (a fixed construction takes far less)
# (plant, solver) -> reason for the backend agreement
KNOWN_BACKENDS: dict[tuple[str, str], str] = {
    ("cartpole_linear", "cvxpy:ECOS"): "backend layer (not in issue 12): cvxpy's ECOS route at "
    "the high preset reports optimal away from the optimum",
}


def _cases(check: str, which: Any = None) -> list[Any]:
    out = []
    for plant, fams in FAMILIES.items():
        for fam in fams.values():
            if which is not None and not which(PLANTS[plant], fam):
                continue
            marks: list[Any] = [pytest.mark.xdist_group(name=f"zoo_{plant}")]
            for key in ((plant, fam.name, check), (plant, fam.name, "build")):
                if key in KNOWN:
                    marks.append(pytest.mark.xfail(strict=False, reason=KNOWN[key]))
                    break
            out.append(pytest.param(plant, fam.name, marks=marks, id=f"{plant}-{fam.name}"))
    return out


# -- construction, once per worker ------------------------------------------------------------

_BUILT: dict[tuple[str, str], tuple[Any, BaseException | None]] = {}


def _build(plant: str, family: str) -> tuple[Any, BaseException | None]:
    """The controller (or the exception its construction raised), built at most once."""
    key = (plant, family)
    if key not in _BUILT:
        fam = FAMILIES[plant][family]
        try:
            if key in HANGS:
                finishes_in_child(fam.build, HANG_LIMIT)
            with time_limit(BUILD_LIMIT):
                _BUILT[key] = (fam.build(), None)
        except (RobMPCError, BuildTimeout) as exc:
            _BUILT[key] = (None, exc)
    return _BUILT[key]


def _controller(plant: str, family: str) -> Any:
    """The built controller; a refused construction skips the closed-loop checks."""
    ctrl, exc = _build(plant, family)
    if isinstance(exc, BuildTimeout):
        pytest.fail(f"{plant} / {family}: {exc}")
    if exc is not None:
        pytest.skip(f"{family} refuses {plant}: {type(exc).__name__}: {exc}")
    return ctrl


def lp_support(H: np.ndarray, h: np.ndarray, d: np.ndarray) -> float:
    """``max d'x s.t. H x <= h`` by scipy HiGHS."""
    # rows normalized (the same polytope); HiGHS' default choice can stop with "Not Set" on the
    # large hulls of the badly scaled plants (dc_motor), so the simplex and the IPM are tried too
    scale = np.linalg.norm(H, axis=1)
    for method in ("highs", "highs-ds", "highs-ipm"):
        res = linprog(
            -d,
            A_ub=H / scale[:, None],
            b_ub=h / scale,
            bounds=[(None, None)] * H.shape[1],
            method=method,
        )
        if res.status == 0:
            break
    assert res.status == 0, res.message
    return float(-res.fun)


def box_support(w_bound: np.ndarray, E: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Support of ``E W`` for the box ``W = {|w_i| <= w_bound_i}``: ``|E' d| . w_bound``."""
    return np.abs(np.atleast_2d(d) @ E) @ w_bound


def _E(system: ExampleSystem) -> np.ndarray:
    E = getattr(system.model, "E", None)
    return np.eye(system.nx) if E is None else np.asarray(E, float).reshape(system.nx, -1)


def _dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    return scipy.linalg.solve_discrete_are(A, B, Q, R)


def _fd_jacobians(model: Any, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Central differences of the discrete map (independent of the model's own Jacobians)."""
    nx, nu = x.size, u.size
    A, B = np.empty((nx, nx)), np.empty((nx, nu))
    for i in range(nx):
        h = 1e-6 * max(1.0, abs(x[i]))
        e = np.zeros(nx)
        e[i] = h
        A[:, i] = (model.step(x + e, u) - model.step(x - e, u)) / (2 * h)
    for i in range(nu):
        h = 1e-6 * max(1.0, abs(u[i]))
        e = np.zeros(nu)
        e[i] = h
        B[:, i] = (model.step(x, u + e) - model.step(x, u - e)) / (2 * h)
    return A, B


def _input_box(system: ExampleSystem) -> tuple[np.ndarray, np.ndarray]:
    U = system.input_set()
    lo = np.array([-U.support(-e) for e in np.eye(system.nu)])
    hi = np.array([U.support(e) for e in np.eye(system.nu)])
    return lo, hi


def _sample_region(system: ExampleSystem, n: int, rng: np.random.Generator) -> Any:
    box = region_box(system)
    assert box is not None
    lo, hi = box
    ulo, uhi = _input_box(system)
    return rng.uniform(lo, hi, (n, system.nx)), rng.uniform(ulo, uhi, (n, system.nu))


# -- checks of the offline design ---------------------------------------------------------------


def _check_chisci(system: ExampleSystem, ctrl: Any) -> None:
    """Margins = sums of box supports; X_f robustly invariant and inside the stage-N set."""
    K, N = np.asarray(ctrl.K), system.horizon
    A, B = np.asarray(system.model.A), np.asarray(system.model.B)
    A_K, E = A - B @ K, _E(system)
    F, f = system.state_constraints
    G, _ = system.input_constraints
    wb = np.asarray(system.w_bound, float)
    mu = np.zeros((N + 1, F.shape[0]))
    nu = np.zeros((N, G.shape[0]))
    Ai = np.eye(system.nx)
    for k in range(1, N + 1):
        mu[k] = mu[k - 1] + box_support(wb, E, F @ Ai)
        if k < N:
            nu[k] = nu[k - 1] + box_support(wb, E, -(G @ K @ Ai))
        Ai = A_K @ Ai
    np.testing.assert_allclose(ctrl.ocp.F, F)
    np.testing.assert_allclose(ctrl.state_margins, mu, atol=1e-9, rtol=1e-9)
    np.testing.assert_allclose(ctrl.input_margins, nu, atol=1e-9, rtol=1e-9)
    Xf = ctrl.terminal_set
    AKN = np.linalg.matrix_power(A_K, N)
    rows = np.arange(Xf.H.shape[0])
    if rows.size > 200:  # a random subset of the rows of large terminal sets
        rows = np.random.default_rng(0).choice(rows, 200, replace=False)
    for j in rows:
        Hj, hj = Xf.H[j], Xf.h[j]
        lhs = lp_support(Xf.H, Xf.h, A_K.T @ Hj) + box_support(wb, E, AKN.T @ Hj)[0]
        assert lhs <= hj + 1e-7 * (1 + abs(hj)), (j, lhs, hj)
    for j in range(F.shape[0]):
        assert lp_support(Xf.H, Xf.h, F[j]) <= f[j] - mu[N, j] + 1e-7 * (1 + abs(f[j]))


def _check_tube(system: ExampleSystem, ctrl: Any) -> None:
    """Z robustly positively invariant for A_K and E W (HiGHS LPs); margins = supports of Z."""
    A, B = np.asarray(system.model.A), np.asarray(system.model.B)
    A_K, E = A - B @ np.asarray(ctrl.K), _E(system)
    wb = np.asarray(system.w_bound, float)
    F, _ = system.state_constraints
    if ctrl.Z_polytope is not None:
        Hz, hz = ctrl.Z_polytope.H, ctrl.Z_polytope.h

        def hZ(d: np.ndarray) -> float:
            return lp_support(Hz, hz, d)

        dirs = Hz
    else:  # lifted form: the support function of Z itself, in fresh directions
        hZ = lambda d: float(ctrl.Z.support(d))  # noqa: E731
        rng = np.random.default_rng(1)
        dirs = np.vstack([np.eye(system.nx), -np.eye(system.nx), rng.normal(size=(40, system.nx))])
    for d in dirs[:200]:
        lhs = hZ(A_K.T @ d) + box_support(wb, E, d)[0]
        assert lhs <= hZ(d) + 1e-7 * (1 + abs(hZ(d))), (d, lhs, hZ(d))
    for j in range(F.shape[0]):
        assert ctrl.state_margins[0, j] >= hZ(F[j]) - 1e-7


def _check_terminal_weight(system: ExampleSystem, ctrl: Any) -> None:
    """The default terminal weight is the DARE solution at the target (scipy)."""
    if is_linear(system):
        A, B = np.asarray(system.model.A), np.asarray(system.model.B)
    else:
        A, B = _fd_jacobians(system.model, system.x_ref, system.u_ref)
    P = _dare(A, B, system.Q, system.R)
    np.testing.assert_allclose(ctrl.ocp.cost.P, P, rtol=1e-4, atol=1e-6 * np.abs(P).max())


def _check_lipschitz(system: ExampleSystem, ctrl: Any) -> None:
    """No fresh pair of the region has a larger 2-norm ratio than L (5 % sampling slack)."""
    if ctrl.tube.__class__.__name__ != "LipschitzTube":
        return
    rng = np.random.default_rng(3)
    X, U = _sample_region(system, 200, rng)
    Y, _ = _sample_region(system, 200, rng)
    model = system.model
    ratio = max(
        np.linalg.norm(model.step(x, u) - model.step(y, u)) / np.linalg.norm(x - y)
        for x, y, u in zip(X, Y, U)
    )
    assert ratio <= 1.05 * ctrl.L, (ratio, ctrl.L)


def _check_contraction(system: ExampleSystem, ctrl: Any) -> None:
    """``|P^(1/2) (A - B K) P^(-1/2)|_2 <= rho`` at fresh samples (5 % sampling slack)."""
    P, K, rho = np.asarray(ctrl.metric.P), np.asarray(ctrl.metric.K), float(ctrl.rho)
    S = scipy.linalg.sqrtm(P).real
    Si = np.linalg.inv(S)
    rng = np.random.default_rng(4)
    X, U = _sample_region(system, 60, rng)
    worst = 0.0
    for x, u in zip(X, U):
        A, B = _fd_jacobians(system.model, x, u)
        worst = max(worst, np.linalg.norm(S @ (A - B @ K) @ Si, 2))
    assert worst <= 1.05 * rho, (worst, rho)


CHECKS = {
    "MPC": _check_terminal_weight,
    "ConstraintTighteningMPC": _check_chisci,
    "TubeMPC": _check_tube,
    "SQP": _check_terminal_weight,
    "RTI": _check_terminal_weight,
    "LipschitzTubeMPC": _check_lipschitz,
    "ContractionTubeMPC": _check_contraction,
    "RobustSLMPC": _check_contraction,
}


@pytest.mark.parametrize(("plant", "family"), _cases("build"))
def test_construction_finishes_or_is_refused_clearly(plant: str, family: str) -> None:
    ctrl, exc = _build(plant, family)
    assert not isinstance(exc, BuildTimeout), f"{plant} / {family}: {exc}"
    if exc is not None:
        assert (plant, family) not in MUST_BUILD, f"{plant} / {family} refused: {exc!r}"
        # a refusal is an answer: a robmpc error that says what is wrong, and says it right
        msg = str(exc)
        assert isinstance(exc, RobMPCError) and len(msg) > 20, repr(exc)
        system = PLANTS[plant]
        if "origin in its interior" in msg:
            assert np.any(np.asarray(system.w_bound) <= 0), f"W contains 0 in its interior: {msg}"
        if "max_s" in msg:
            assert "pole" in msg, f"the mRPI refusal does not name the slow pole: {msg}"
        return
    check = CHECKS.get(family)
    if check is not None:
        check(PLANTS[plant], ctrl)


# -- closed loop ------------------------------------------------------------------------------


def _first_step_ok(ctrl: Any, x: np.ndarray) -> bool:
    ctrl.reset()
    step = ctrl.step(x)
    ctrl.reset()
    return bool(step.success and not step.fallback)


@pytest.mark.parametrize(("plant", "family"), _cases("inputs"))
def test_applied_inputs_lie_in_U_from_every_start(plant: str, family: str) -> None:
    """From every listed start (feasible or not), under vertex disturbances: u in U."""
    system, fam = PLANTS[plant], FAMILIES[plant][family]
    ctrl = _controller(plant, family)
    starts = np.array(list(initial_states(system).values()))
    res = robmpc.monte_carlo(
        fam.plant,
        ctrl,
        starts,
        INPUT_STEPS,
        disturbance=robmpc.VertexDisturbance(system.disturbance_set()),
        rng=np.random.default_rng(12),
    )
    v = res.violations(input_set=system.input_set())
    assert v.n_input == 0, f"max input violation {v.max_input:.3g}"


def _robust(system: ExampleSystem, fam: Family) -> bool:
    return fam.robust


@pytest.mark.slow
@pytest.mark.parametrize(("plant", "family"), _cases("closed_loop", _robust))
def test_robust_closed_loop_never_violates(plant: str, family: str) -> None:
    """Started where the first step is a successful solve: no violation of X or U."""
    system, fam = PLANTS[plant], FAMILIES[plant][family]
    ctrl = _controller(plant, family)
    candidates = [*initial_states(system).values(), np.asarray(system.x_ref, float)]
    starts = [x for x in candidates if _first_step_ok(ctrl, x)]
    assert starts, f"{family} cannot solve its first problem from any start, not even the target"
    X0 = np.array(starts)
    W = system.disturbance_set()
    for sampler, runs, seed in (
        (robmpc.VertexDisturbance(W), VERTEX_RUNS, 1),
        (robmpc.disturbances.UniformDisturbance(W), UNIFORM_RUNS, 2),
    ):
        res = robmpc.monte_carlo(
            fam.plant,
            ctrl,
            X0[np.arange(runs) % len(X0)],
            STEPS,
            disturbance=sampler,
            rng=np.random.default_rng(seed),
        )
        v = res.violations(system.state_set(), system.input_set())
        assert v.count == 0, (
            f"{type(sampler).__name__}: {v.n_state} state / {v.n_input} input violations "
            f"(max {v.max_state:.3g} / {v.max_input:.3g}), fallbacks {int(res.fallbacks.sum())}"
        )


# -- backends ---------------------------------------------------------------------------------


def _cvxpy_first_input(system: ExampleSystem, x0: np.ndarray, solver: str) -> np.ndarray | None:
    """First input of the nominal OCP written from scratch in cvxpy (x_0 = x, X on 1..N)."""
    import cvxpy as cp

    m = system.model
    A, B = np.asarray(m.A), np.asarray(m.B)
    c = np.zeros(system.nx) if getattr(m, "c", None) is None else np.asarray(m.c, float)
    N, Q, R = system.horizon, system.Q, system.R
    P = _dare(A, B, Q, R)
    xr, ur = np.asarray(system.x_ref, float), np.asarray(system.u_ref, float)
    F, f = system.state_constraints
    G, g = system.input_constraints
    x = cp.Variable((N + 1, system.nx))
    u = cp.Variable((N, system.nu))
    cons = [x[0] == x0]
    cost = 0
    for k in range(N):
        cons += [x[k + 1] == A @ x[k] + B @ u[k] + c, G @ u[k] <= g, F @ x[k + 1] <= f]
        cost += cp.quad_form(x[k] - xr, Q) + cp.quad_form(u[k] - ur, R)
    cost += cp.quad_form(x[N] - xr, P)
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=solver)
    if prob.status != "optimal":
        return None
    return np.asarray(u.value[0])


_REFS: dict[str, tuple[np.ndarray, dict[str, np.ndarray]]] = {}


def _references(plant: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A start where the nominal OCP is feasible, and its first input by two cvxpy solvers."""
    if plant not in _REFS:
        system = PLANTS[plant]
        try:
            robmpc.MPC(linear_ocp(system))
        except RobMPCError as exc:
            pytest.skip(f"MPC refuses {plant} (checked by the construction test): {exc}")
        for x in [*initial_states(system).values(), np.asarray(system.x_ref, float)]:
            refs = {s: _cvxpy_first_input(system, x, s) for s in ("CLARABEL", "PIQP")}
            if all(r is not None for r in refs.values()):
                _REFS[plant] = (x, refs)  # type: ignore[assignment]
                break
        else:
            pytest.fail("the nominal OCP is infeasible from every start")
    return _REFS[plant]


# The wrapper routes (qpsolvers:*, cvxpy:*) run the same solvers as the native backends through
# another layer; they are checked on these plants (a small one, a badly scaled one with a flat
# E W, an unstable one), the native backends on every plant. All routes on all plants took most
# of the suite's time budget (the HiGHS routes alone run into their time limits on
# building_thermal).
WRAPPER_PLANTS = {"double_integrator", "dc_motor", "cartpole_linear"}


def _backend_cases() -> list[Any]:
    out = []
    native = set(robmpc.available_solvers(qpsolvers=False, cvxpy=False))
    for name, s in PLANTS.items():
        if not is_linear(s):
            continue
        for solver in robmpc.available_solvers():
            if solver not in native and name not in WRAPPER_PLANTS:
                continue
            marks: list[Any] = [pytest.mark.xdist_group(name=f"zoo_{name}")]
            if (name, solver) in KNOWN_BACKENDS:
                marks.append(pytest.mark.xfail(strict=False, reason=KNOWN_BACKENDS[name, solver]))
            out.append(pytest.param(name, solver, marks=marks, id=f"{name}-{solver}"))
    return out


def _input_scale(system: ExampleSystem) -> float:
    ulo, uhi = _input_box(system)
    return max(1.0, float(np.max(uhi - ulo)))


def _refused() -> set[tuple[str, str]]:
    out = set()
    for name, system in PLANTS.items():
        if is_linear(system):
            try:
                robmpc.MPC(linear_ocp(system))
            except RobMPCError:
                out.add((name, "MPC"))
    return out


def test_cvxpy_references_agree() -> None:
    """The two independent references agree with each other on every linear plant."""
    for name, system in PLANTS.items():
        if is_linear(system) and (name, "MPC") not in _refused():
            _, refs = _references(name)
            atol = 1e-4 * _input_scale(system)
            np.testing.assert_allclose(refs["CLARABEL"], refs["PIQP"], atol=atol, err_msg=name)


@pytest.mark.parametrize(("plant", "solver"), _backend_cases())
def test_every_successful_backend_agrees_on_the_first_input(plant: str, solver: str) -> None:
    """Both forms, high preset: a backend that reports success gives the optimal first input."""
    system = PLANTS[plant]
    x0, refs = _references(plant)
    # compare with the reference computed by a different solver
    ref = refs["PIQP"] if "clarabel" in solver.lower() else refs["CLARABEL"]
    atol = 1e-5 * _input_scale(system)
    base = robmpc.MPC(linear_ocp(system), preset="high")
    for form in ("sparse", "condensed"):
        try:
            # a time limit: a route that honours it reports failure instead of running for minutes
            step = base.with_solver(solver, form, preset="high", time_limit=10.0).step(x0)
        except RobMPCError:
            continue  # a backend that refuses the problem reports no success
        if step.success and not step.fallback:
            np.testing.assert_allclose(
                step.u, ref, atol=atol, rtol=0, err_msg=f"{form}: {step.status.value}"
            )
