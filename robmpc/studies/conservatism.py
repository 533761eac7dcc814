"""The conservatism-vs-horizon study (docs/theory.md §5.4): controllers by name, one grid
point per call.

Controllers (all on a linear example plant of :mod:`robmpc.systems`, ``u = -K x`` with the LQR
gain ``K`` of the plant's ``Q, R``; ``W`` the plant's disturbance box scaled by ``w_scale``):

``"mpc"``
    Nominal :class:`MPC` with the maximal positively invariant terminal set of the
    LQR loop in ``X ∩ {-K x in U}`` (Gilbert & Tan 1991).
``"tightening"``
    :class:`ConstraintTighteningMPC` (Chisci, Rossiter, Zappa 2001).
``"tube"``
    Rigid :class:`TubeMPC` (Mayne, Seron, Raković 2005).
``"lipschitz"``, ``"lipschitz_prestab"``, ``"contraction"``
    Nominal MPC on the OCP tightened by the per-stage margins of
    :class:`LipschitzTube` (``L = ||A||_2``, ``mu = max_W ||w||_2``, open-loop inputs),
    :class:`PrestabilizedLipschitzTube` (``L_K = ||A - B K||_2``; input rows tightened
    by ``||K^T G_j||_2 r_k``) and :class:`ContractionTube` (metric ``P`` = the LQR
    Riccati solution, ``rho = ||P^{1/2} (A - BK) P^{-1/2}||_2 < 1``, ``w̄ = max_W ||w||_P``).
    For a linear plant these constants are exact (no sampling). The terminal set is the
    maximal positively invariant set of the LQR loop inside the stage-``N`` tightened
    constraints; the robust terminal conditions of the nonlinear theory (docs/theory.md §1.5 (K3),
    Lipschitz (T3)) are *not* imposed, so these regions compare the tightenings, not
    certified recursive feasibility. (The nonlinear successive-linearization controllers of
    :mod:`robmpc.controllers` are the ones to use on nonlinear plants.)

:func:`horizon_point` computes, for one (system, controller, horizon, w_scale, solver,
seed): the feasible-region area (exact projection in 2-D or in the plane of the first two
states), the largest relative margin, and the closed-loop cost over Monte Carlo runs from the
plant's suggested ``x0`` (NaN when ``x0`` is outside the region).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from robmpc import systems
from robmpc.controllers import (
    MPC,
    ConstraintTighteningMPC,
    ContractionTubeMPC,
    LipschitzTubeMPC,
    SuccessiveLinearizationMPC,
    TubeMPC,
)
from robmpc.controllers.robust.common import input_box
from robmpc.controllers.robust.metric import sampled_jacobians
from robmpc.cost import QuadraticCost
from robmpc.disturbances import UniformDisturbance, VertexDisturbance
from robmpc.exceptions import OptionError, TighteningError
from robmpc.lqr import dlqr
from robmpc.ocp import OCP, lqr_terminal_ingredients
from robmpc.studies.metrics import closed_loop_cost
from robmpc.studies.regions import feasibility_set, feasible_region
from robmpc.systems.cstr import cstr
from robmpc.tubes import (
    ContractionTube,
    LipschitzTube,
    PrestabilizedLipschitzTube,
    check_nonempty,
    contraction_metric,
    disturbance_bound,
    disturbance_bound_P,
)

__all__ = [
    "CONTROLLERS",
    "CSTR_REGION",
    "LINEAR_SYSTEMS",
    "NONLINEAR_CONTROLLERS",
    "build_controller",
    "build_cstr_controller",
    "cstr_horizon_point",
    "cstr_system",
    "example_system",
    "horizon_point",
]

#: Controller names understood by :func:`build_controller`.
CONTROLLERS: tuple[str, ...] = (
    "mpc",
    "tightening",
    "tube",
    "lipschitz",
    "lipschitz_prestab",
    "contraction",
)
#: Linear example systems of :mod:`robmpc.systems` usable in the study.
LINEAR_SYSTEMS: tuple[str, ...] = ("double_integrator", "oscillating_masses")


def example_system(name: str, w_scale: float = 1.0) -> Any:
    """A linear example plant by name, with its disturbance bound scaled by ``w_scale``."""
    if name not in LINEAR_SYSTEMS:
        raise OptionError(f"unknown system {name!r}; choose one of {list(LINEAR_SYSTEMS)}")
    factory = getattr(systems, name)
    base = factory()
    if w_scale == 1.0:
        return base
    return factory(w_bound=float(np.max(base.w_bound)) * float(w_scale))


def _margin_mpc(
    system: Any, ocp0: Any, tube: Any, K: np.ndarray, solver: str, tighten_inputs: bool
) -> Any:
    N = ocp0.horizon
    mu = tube.state_margins(ocp0.F, N)
    check_nonempty(ocp0.F, ocp0.f, mu[1:], name="state")
    nu = None
    if tighten_inputs:
        nu_all = tube.input_margins(ocp0.G, N + 1)
        nu = nu_all[:N]
        check_nonempty(ocp0.G, ocp0.g, nu_all, name="input")
    term = lqr_terminal_ingredients(
        ocp0.model,
        ocp0.cost,
        ocp0.state_set,
        ocp0.input_set,
        K=K,
        state_margin=mu[N],
        input_margin=None if nu is None else tube.input_margins(ocp0.G, N + 1)[N],
    ).terminal_set
    ctrl = MPC(ocp0.replace(state_margins=mu, input_margins=nu, terminal_set=term), solver=solver)
    ctrl.tube = tube  # type: ignore[attr-defined]
    return ctrl


def build_controller(
    name: str,
    system: Any,
    horizon: int,
    *,
    solver: str = "clarabel",
) -> Any:
    """Controller ``name`` (see :data:`CONTROLLERS` and the module docstring) for ``system``.

    Raises
    ------
    OptionError
        Unknown name.
    TighteningError
        The tightened constraints or the terminal set are empty at this horizon (the
        controller does not exist: its feasible region is empty).
    """
    if name not in CONTROLLERS:
        raise OptionError(f"unknown controller {name!r}; choose one of {list(CONTROLLERS)}")
    model = system.model
    X, U, W = system.state_set(), system.input_set(), system.disturbance_set()
    cost = QuadraticCost(system.Q, system.R)
    ocp0 = OCP(model, int(horizon), cost, state_set=X, input_set=U)
    K, P, _ = dlqr(model.A, model.B, system.Q, system.R)
    A_K = model.A - model.B @ K
    if name == "mpc":
        term = lqr_terminal_ingredients(model, cost, X, U).terminal_set
        return MPC(ocp0.replace(terminal_set=term), solver=solver)
    if name == "tightening":
        return ConstraintTighteningMPC(ocp0, W, solver=solver)
    if name == "tube":
        return TubeMPC(ocp0, W, solver=solver)
    E = getattr(model, "E", None)
    Wx = W if E is None else W.affine_map(np.asarray(E, dtype=float))
    if name == "lipschitz":
        tube: Any = LipschitzTube(
            float(np.linalg.norm(model.A, 2)), disturbance_bound(Wx, "2"), "2"
        )
        return _margin_mpc(system, ocp0, tube, K, solver, tighten_inputs=False)
    if name == "lipschitz_prestab":
        tube = PrestabilizedLipschitzTube(
            float(np.linalg.norm(A_K, 2)), disturbance_bound(Wx, "2"), K, "2"
        )
        return _margin_mpc(system, ocp0, tube, K, solver, tighten_inputs=True)
    # contraction
    w_eig, V = np.linalg.eigh(P)
    Ph = (V * np.sqrt(w_eig)) @ V.T
    Pih = (V / np.sqrt(w_eig)) @ V.T
    rho = float(np.linalg.norm(Ph @ A_K @ Pih, 2))
    tube = ContractionTube(P, K, rho, disturbance_bound_P(P, Wx))
    return _margin_mpc(system, ocp0, tube, K, solver, tighten_inputs=True)


def horizon_point(
    system: str = "double_integrator",
    controller: str = "tube",
    horizon: int = 5,
    w_scale: float = 1.0,
    solver: str = "clarabel",
    seed: int = 0,
    *,
    runs: int = 0,
    steps: int = 15,
    region: str = "projection",
    keep_vertices: bool = True,
) -> dict[str, Any]:
    """One point of the conservatism-vs-horizon study (picklable, for :func:`robmpc.sweep`).

    Parameters
    ----------
    system, controller : str
        Names from :data:`LINEAR_SYSTEMS` and :data:`CONTROLLERS`.
    horizon : int
    w_scale : float
        Multiplies the disturbance bound of the plant.
    solver : str
        Backend of the controller (closed loop) and, for ``region="rays"``, of the
        feasibility problems.
    seed : int
        Seed of the Monte Carlo disturbances (``numpy.random.default_rng(seed)``).
    runs, steps : int
        Monte Carlo runs (0: no closed loop) and their length.
    region : {"projection", "rays"}
        Method of :func:`robmpc.studies.feasible_region` (in the plane of the first two states
        through the origin when ``nx > 2``).
    keep_vertices : bool
        Return the region's vertices (for plots).

    Returns
    -------
    dict
        ``exists`` (False when the tightened sets are empty), ``area``, ``area_error``,
        ``n_vertices``, ``vertices`` (list of ``[y1, y2]``), ``max_relative_margin``,
        ``x0_feasible``, ``cost_mean``, ``cost_std``, ``violations``, ``fallbacks``,
        ``solve_time_median`` (s), ``build_time``, ``region_time`` (s).
    """
    sysm = example_system(system, w_scale)
    out: dict[str, Any] = {
        "exists": True,
        "area": 0.0,
        "area_error": 0.0,
        "n_vertices": 0,
        "max_relative_margin": math.nan,
        "x0_feasible": False,
        "cost_mean": math.nan,
        "cost_std": math.nan,
        "violations": 0,
        "fallbacks": 0,
        "solve_time_median": math.nan,
        "build_time": math.nan,
        "region_time": math.nan,
    }
    if keep_vertices:
        out["vertices"] = []
    t0 = time.perf_counter()
    try:
        ctrl = build_controller(controller, sysm, horizon, solver=solver)
    except TighteningError:
        out["exists"] = False
        return out
    out["build_time"] = time.perf_counter() - t0
    ocp = ctrl.ocp
    rel = []
    if ocp.state_margins is not None:
        rel.append(np.max(ocp.state_margins / np.abs(ocp.f)[None, :]))
    if ocp.input_margins is not None:
        rel.append(np.max(ocp.input_margins / np.abs(ocp.g)[None, :]))
    out["max_relative_margin"] = float(max(rel)) if rel else 0.0
    nx = sysm.nx
    plane = None if nx == 2 else (np.zeros(nx), np.eye(nx)[:, :2])
    t1 = time.perf_counter()
    fs = feasibility_set(ctrl)
    reg = feasible_region(fs, method=region, plane=plane, solver=None)  # type: ignore[arg-type]
    out["region_time"] = time.perf_counter() - t1
    out["area"] = reg.area
    out["area_error"] = reg.error_bound
    out["n_vertices"] = int(reg.vertices.shape[0])
    if keep_vertices:
        out["vertices"] = reg.vertices.tolist()
    x0 = np.asarray(sysm.x0, dtype=float)
    out["x0_feasible"] = bool(fs.contains(x0))
    if runs > 0 and out["x0_feasible"]:
        W = sysm.disturbance_set()
        res = closed_loop_cost(
            sysm.model,
            ctrl,
            x0,
            steps,
            runs=runs,
            disturbance=UniformDisturbance(W),
            rng=np.random.default_rng(seed),
            Q=sysm.Q,
            R=sysm.R,
            state_set=sysm.state_set(),
            input_set=sysm.input_set(),
        )
        out["cost_mean"] = res.mean
        out["cost_std"] = res.std
        out["violations"] = res.violations
        out["fallbacks"] = int(np.sum(res.result.fallbacks))
        out["solve_time_median"] = res.solve_times["median"]
    return out


# ---------------------------------------------------------------------------------------------
# the nonlinear study: robust successive-linearization MPC on the CSTR
# ---------------------------------------------------------------------------------------------
#: Controller names of :func:`build_cstr_controller`.
NONLINEAR_CONTROLLERS: tuple[str, ...] = (
    "sl_mpc",
    "lipschitz",
    "lipschitz_prestab",
    "contraction",
)
#: Region (scaled CSTR state box, C_A in [0.45, 0.55] mol/L, T in [345, 351] K) where the
#: Lipschitz constants and the contraction metric are estimated; the robust controllers keep
#: their tubes inside it.
CSTR_REGION: tuple[tuple[float, float], tuple[float, float]] = ((-0.5, -0.5), (0.5, 0.1))

_METRICS: dict[tuple[float, float], Any] = {}


def cstr_system(w_bound: float = 2e-3) -> Any:
    """The CSTR of :func:`robmpc.systems.cstr` with ``dt = 0.1 min``, ``T <= 351 K`` and
    ``|w_i| <= w_bound`` (scaled units), as used by :func:`cstr_horizon_point`."""
    return cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=float(w_bound))


def build_cstr_controller(
    name: str, system: Any, horizon: int, *, solver: str = "osqp", preset: str | None = "high"
) -> Any:
    """A successive-linearization controller on the CSTR by name (converged SQP).

    ``"sl_mpc"``: nominal :class:`~robmpc.controllers.sqp.SuccessiveLinearizationMPC`;
    ``"lipschitz"``: :class:`~robmpc.controllers.robust.LipschitzTubeMPC` (open loop, L
    estimated over :data:`CSTR_REGION`); ``"lipschitz_prestab"``: the same with the LQR
    pre-stabilizer in the LQR P-norm; ``"contraction"``:
    :class:`~robmpc.controllers.robust.ContractionTubeMPC` (metric from the LMI at sampled
    Jacobians of the region, computed once per process and reused for every horizon).

    Raises
    ------
    TighteningError
        When the tightened sets are empty or the terminal conditions cannot hold.
    """
    if name not in NONLINEAR_CONTROLLERS:
        raise OptionError(
            f"unknown controller {name!r}; choose one of {list(NONLINEAR_CONTROLLERS)}"
        )
    ocp = OCP(
        system.model,
        int(horizon),
        QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
        state_reference=system.x_ref,
        input_reference=system.u_ref,
    )
    W = system.disturbance_set()
    region = (np.array(CSTR_REGION[0]), np.array(CSTR_REGION[1]))
    kw: dict[str, Any] = {"preset": preset}
    if name == "sl_mpc":
        return SuccessiveLinearizationMPC(ocp, solver, **kw)
    if name == "lipschitz":
        return LipschitzTubeMPC(ocp, W, solver, region=region, **kw)
    if name == "lipschitz_prestab":
        return LipschitzTubeMPC(ocp, W, solver, region=region, K="lqr", norm="lqr", **kw)
    key = (float(system.model.dt), float(CSTR_REGION[1][1]))
    if key not in _METRICS:
        _METRICS[key] = _cstr_metric(ocp, region)
    return ContractionTubeMPC(ocp, W, solver, region=region, metric=_METRICS[key], **kw)


def _cstr_metric(ocp: Any, region: tuple[np.ndarray, np.ndarray]) -> Any:
    """The contraction metric ContractionTubeMPC computes by default (LMI at the exact
    Jacobians of a 5-per-dimension grid of region x input box), computed once."""
    # the controllers' own sampling, so that the metric is the default one
    A, B = sampled_jacobians(ocp.model, region, input_box(ocp), 5)
    return contraction_metric(A, B)


def cstr_horizon_point(
    controller: str = "contraction",
    horizon: int = 10,
    w_bound: float = 2e-3,
    seed: int = 0,
    *,
    runs: int = 0,
    steps: int = 30,
    rays: int = 16,
    max_rays: int = 32,
    ray_tol: float = 1e-3,
    keep_vertices: bool = True,
    area_tol: float | None = None,
    max_checks: int = 4000,
) -> dict[str, Any]:
    """One point of the nonlinear conservatism study on the CSTR (for :func:`robmpc.sweep`).

    The feasible region is found by ray bisection from the operating point with the
    controller's own converged SQP as the feasibility test
    (:func:`robmpc.studies.controller_feasibility`), inside :data:`CSTR_REGION` (so every
    controller is measured in the same box); areas are in scaled units (multiply by
    ``0.1 mol/L x 10 K`` for physical ones). The closed loop starts at
    ``(C_A, T) = (0.47 mol/L, 347 K)`` with vertex disturbances drawn from
    ``numpy.random.default_rng(seed)``; the cost is
    ``sum (x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref)``.

    With ``area_tol`` (e.g. ``0.01``) the rays are refined until the proven area error is at
    most that fraction of the area (docs/theory.md §12; budget ``max_checks`` feasibility
    checks, ``rays`` initial rays, at least 8); the result then also has ``area_upper``,
    ``area_relative_error`` and ``area_converged``. Without it the fixed rule of
    ``rays``/``max_rays`` is used, as before.

    Returns
    -------
    dict
        ``exists``, ``area``, ``area_error``, ``n_vertices``, ``vertices``, ``n_solves``,
        ``x0_feasible``, ``cost_mean``, ``cost_std``, ``violations``, ``fallbacks``,
        ``max_relative_margin``, ``tube_rate`` (L, L_K or rho; NaN for nominal),
        ``build_time``, ``region_time`` (s).
    """
    system = cstr_system(w_bound)
    out: dict[str, Any] = {
        "exists": True,
        "area": 0.0,
        "area_error": 0.0,
        "n_vertices": 0,
        "n_solves": 0,
        "x0_feasible": False,
        "cost_mean": math.nan,
        "cost_std": math.nan,
        "violations": 0,
        "fallbacks": 0,
        "max_relative_margin": math.nan,
        "tube_rate": math.nan,
        "build_time": math.nan,
        "region_time": math.nan,
    }
    if keep_vertices:
        out["vertices"] = []
    t0 = time.perf_counter()
    try:
        ctrl = build_cstr_controller(controller, system, horizon)
    except TighteningError:
        out["exists"] = False
        return out
    out["build_time"] = time.perf_counter() - t0
    rate = getattr(ctrl, "rho", None)
    if rate is None:
        rate = getattr(ctrl, "L", None)
    out["tube_rate"] = math.nan if rate is None else float(rate)
    ocp = ctrl.ocp
    rel = []
    if getattr(ocp, "state_margins", None) is not None:
        f = np.abs(np.asarray(ocp.f, dtype=float))
        rel.append(np.max(np.asarray(ocp.state_margins)[:, : f.size] / np.maximum(f, 1e-12)))
    out["max_relative_margin"] = float(max(rel)) if rel else 0.0
    t1 = time.perf_counter()
    reg = feasible_region(
        ctrl,
        method="rays",
        bounds=CSTR_REGION,
        center=np.asarray(system.x_ref, dtype=float),
        rays=rays,
        max_rays=max_rays,
        rtol=1e-3,
        ray_tol=ray_tol,
        area_tol=area_tol,
        max_checks=max_checks,
    )
    out["region_time"] = time.perf_counter() - t1
    if area_tol is not None:
        out["area_upper"] = reg.area_bounds[1]
        out["area_relative_error"] = reg.relative_error
        out["area_converged"] = bool(reg.info["converged"])
    out["area"] = reg.area
    out["area_error"] = reg.error_bound
    out["n_vertices"] = int(reg.vertices.shape[0])
    out["n_solves"] = reg.n_problems
    if keep_vertices:
        out["vertices"] = reg.vertices.tolist()
    x0 = system.to_scaled_state(np.array([0.47, 347.0]))
    ctrl.reset()
    out["x0_feasible"] = bool(ctrl.step(x0).success)
    ctrl.reset()
    if runs > 0 and out["x0_feasible"]:
        res = closed_loop_cost(
            system.model,
            ctrl,
            x0,
            steps,
            runs=runs,
            disturbance=VertexDisturbance(system.disturbance_set()),
            rng=np.random.default_rng(seed),
            Q=system.Q,
            R=system.R,
            state_set=system.state_set(),
            input_set=system.input_set(),
            state_reference=system.x_ref,
            input_reference=system.u_ref,
        )
        out["cost_mean"] = res.mean
        out["cost_std"] = res.std
        out["violations"] = res.violations
        out["fallbacks"] = int(np.sum(res.result.fallbacks))
    return out
