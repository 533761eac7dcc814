"""The conservatism study over the robust paradigms: one table per plant (docs/theory.md §5.4,
§12).

A **paradigm** is a named builder ``build(system, horizon, solver) -> controller`` with the
facts the study needs (is it robust? does it apply to this plant?), kept in the registry
:data:`PARADIGMS`. Adding a controller to the study is one builder and one
:func:`register_paradigm` call::

    def _build_multistage(system, horizon, solver):
        return MultiStageMPC(ocp_of(system, horizon), system.disturbance_set(), solver=solver)

    register_paradigm("multistage", _build_multistage, robust=True, kind="linear",
                      description="scenario tree over the vertices of W")

The registered paradigms today: the linear family of
:mod:`robmpc.studies.conservatism` (``mpc``, ``tightening``, ``tube``, ``lipschitz``,
``lipschitz_prestab``, ``contraction``: :func:`~robmpc.studies.conservatism.build_controller`)
, ``adaptive_tube`` (:class:`~robmpc.controllers.AdaptiveTubeMPC` on plants with a
``parameter_model``, prior ball :data:`ADAPTIVE_PRIOR`; its SOCP has no QP transcription, so its
region is by rays) and the successive-linearization family on the CSTR (``sl_mpc``,
``lipschitz_sl``, ``lipschitz_prestab_sl``, ``contraction_sl``:
:func:`~robmpc.studies.conservatism.build_cstr_controller`, tubes estimated over
:data:`~robmpc.studies.conservatism.CSTR_REGION`).

:func:`paradigm_study` computes, per horizon and paradigm:

* the feasible-region area in the plane of the first two states: exact by projection when the
  controller's problem is a QP with a polyhedral feasible set, otherwise by rays refined to the
  proven relative error ``area_tol`` (docs/theory.md §12), with the bounds in the table;
* the closed-loop cost over Monte Carlo runs (vertex or uniform disturbances of ``W``);
* the empirical violation rate (state/input violations per closed-loop step) with its
  one-sided 95 % Clopper-Pearson upper bound;
* the median per-step solve time.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import beta

from robmpc import systems
from robmpc.controllers import (
    AdaptiveTubeMPC,
    EllipsoidalTubeMPC,
    MultiStageMPC,
    SafetyFilter,
    StochasticMPC,
)
from robmpc.cost import QuadraticCost
from robmpc.disturbances import UniformDisturbance, VertexDisturbance
from robmpc.exceptions import OptionError, SetError, TighteningError, ValidationError
from robmpc.lqr import dlqr
from robmpc.models import LinearParameterAffineModel
from robmpc.ocp import OCP
from robmpc.sets import Ellipsoid
from robmpc.studies.conservatism import (
    CSTR_REGION,
    build_controller,
    build_cstr_controller,
    cstr_system,
)
from robmpc.studies.metrics import closed_loop_cost
from robmpc.studies.regions import feasibility_set, feasible_region
from robmpc.studies.regions.feasibility import _has_qp

__all__ = [
    "ADAPTIVE_PRIOR",
    "PARADIGMS",
    "Paradigm",
    "ScaledSystem",
    "paradigm_point",
    "paradigm_study",
    "register_paradigm",
    "study_system",
]

Builder = Callable[[Any, int, str], Any]


@dataclass(frozen=True)
class Paradigm:
    """A controller family of the study.

    Attributes
    ----------
    name : str
    build : callable
        ``build(system, horizon, solver) -> controller``; raises
        :class:`~robmpc.exceptions.TighteningError` when the controller does not exist at this
        horizon (empty tightened sets): the study records ``exists=False``.
    robust : bool
        Does the controller guarantee constraint satisfaction for every disturbance in ``W``
        (the study's violation rate must then be 0)?
    kind : {"linear", "nonlinear"}
        The plants it applies to (``system.model`` linear, or nonlinear).
    description : str
    requires : callable, optional
        ``requires(system) -> bool``: a further condition on the plant (e.g. a
        parameter-affine model).
    """

    name: str
    build: Builder
    robust: bool
    kind: str
    description: str = ""
    requires: Callable[[Any], bool] | None = None

    def applies(self, system: Any) -> bool:
        """Does this paradigm apply to ``system`` (its model kind and ``requires``)?"""
        if _kind(system) != self.kind:
            return False
        return True if self.requires is None else bool(self.requires(system))


#: The registry: paradigm name -> :class:`Paradigm` (see :func:`register_paradigm`).
PARADIGMS: dict[str, Paradigm] = {}


def register_paradigm(
    name: str,
    build: Builder,
    *,
    robust: bool,
    kind: str,
    description: str = "",
    requires: Callable[[Any], bool] | None = None,
    replace: bool = False,
) -> Paradigm:
    """Add a paradigm to :data:`PARADIGMS` (one builder function per controller).

    Raises
    ------
    OptionError
        ``name`` is taken (pass ``replace=True``) or ``kind`` is not linear/nonlinear.
    """
    if kind not in ("linear", "nonlinear"):
        raise OptionError(f"kind must be 'linear' or 'nonlinear', got {kind!r}")
    if name in PARADIGMS and not replace:
        raise OptionError(f"paradigm {name!r} is registered already; pass replace=True")
    if not callable(build):
        raise ValidationError(
            f"build must be a callable build(system, horizon, solver), got {build!r}"
        )
    p = Paradigm(name, build, bool(robust), kind, description, requires)
    PARADIGMS[name] = p
    return p


def _kind(system: Any) -> str:
    A = getattr(system.model, "A", None)
    return "linear" if isinstance(A, np.ndarray) else "nonlinear"


def _linear(name: str) -> Builder:
    def build(system: Any, horizon: int, solver: str) -> Any:
        return build_controller(name, system, horizon, solver=solver)

    build.__name__ = f"build_{name}"
    return build


def _cstr(name: str) -> Builder:
    def build(system: Any, horizon: int, solver: str) -> Any:
        # the study's QP backend, not OSQP: near the region's boundary OSQP ends linearized QPs
        # at its iteration limit instead of certifying infeasibility, and a ray test without
        # an answer counts as infeasible (docs/theory.md §12.4)
        return build_cstr_controller(name, system, horizon, solver=solver, preset=None)

    build.__name__ = f"build_{name}_sl"
    return build


for _name, _robust, _desc in (
    ("mpc", False, "nominal MPC, LQR terminal set (Gilbert & Tan 1991)"),
    ("tightening", True, "ConstraintTighteningMPC (Chisci, Rossiter, Zappa 2001)"),
    ("tube", True, "rigid TubeMPC (Mayne, Seron, Rakovic 2005)"),
    ("lipschitz", False, "Lipschitz-tube margins, open loop (no robust terminal set)"),
    ("lipschitz_prestab", False, "pre-stabilized Lipschitz-tube margins (no robust terminal set)"),
    ("contraction", False, "contraction-tube margins in the LQR metric (no robust terminal set)"),
):
    register_paradigm(_name, _linear(_name), robust=_robust, kind="linear", description=_desc)
for _name, _robust, _desc in (
    ("sl_mpc", False, "nominal successive-linearization MPC (converged SQP)"),
    ("lipschitz", True, "LipschitzTubeMPC (Limon Marruedo et al. 2002)"),
    ("lipschitz_prestab", True, "LipschitzTubeMPC with the LQR pre-stabilizer"),
    ("contraction", True, "ContractionTubeMPC (contraction metric by LMI)"),
):
    register_paradigm(
        "sl_mpc" if _name == "sl_mpc" else f"{_name}_sl",
        _cstr(_name),
        robust=_robust,
        kind="nonlinear",
        description=_desc,
    )


def _has_parameter_model(system: Any) -> bool:
    return isinstance(getattr(system, "parameter_model", None), LinearParameterAffineModel)


#: Radius of the prior parameter ball of ``adaptive_tube``, relative to the nominal parameter.
ADAPTIVE_PRIOR = 0.05


def _build_adaptive(system: Any, horizon: int, solver: str) -> Any:
    pm = system.parameter_model
    ocp = OCP(
        pm,
        int(horizon),
        QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )
    theta = np.asarray(pm.theta_nominal, dtype=float)
    radius = ADAPTIVE_PRIOR * max(float(np.max(np.abs(theta))), 1.0)
    prior = Ellipsoid(theta, radius**2 * np.eye(theta.size))
    return AdaptiveTubeMPC(ocp, prior, np.asarray(system.w_bound, dtype=float), solver=solver)


register_paradigm(
    "adaptive_tube",
    _build_adaptive,
    robust=True,
    kind="linear",
    description="AdaptiveTubeMPC (prior: a 5 % ball about the nominal parameter)",
    requires=_has_parameter_model,
)


def _linear_ocp(system: Any, horizon: int) -> OCP:
    return OCP(
        system.model,
        int(horizon),
        QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )


def _build_multistage(system: Any, horizon: int, solver: str) -> Any:
    return MultiStageMPC(
        _linear_ocp(system, horizon), disturbance_set=system.disturbance_set(), solver=solver
    )


def _uniform_covariance(system: Any) -> np.ndarray:
    """Covariance of ``w`` uniform on the plant's disturbance box: ``diag(b^2 / 3)``."""
    b = np.broadcast_to(np.asarray(system.w_bound, dtype=float), (system.nw,))
    return np.diag(b**2 / 3.0)


def _build_stochastic(system: Any, horizon: int, solver: str) -> Any:
    return StochasticMPC(
        _linear_ocp(system, horizon),
        _uniform_covariance(system),
        solver=solver,
        distribution="chebyshev",
        saturate=True,
    )


def _build_ellipsoidal(system: Any, horizon: int, solver: str) -> Any:
    return EllipsoidalTubeMPC(_linear_ocp(system, horizon), system.disturbance_set(), solver=solver)


def _build_safety_filter(system: Any, horizon: int, solver: str) -> Any:
    model = system.model
    K, _, _ = dlqr(model.A, model.B, system.Q, system.R)

    def lqr_proposal(x: np.ndarray) -> np.ndarray:
        return -K @ np.asarray(x, dtype=float)

    return SafetyFilter(
        _linear_ocp(system, horizon),
        system.disturbance_set(),
        proposal=lqr_proposal,
        solver=solver,
    )


for _name, _build, _robust, _desc in (
    (
        "multistage",
        _build_multistage,
        True,
        "MultiStageMPC over the disturbance vertices, robust horizon 1 (Lucia et al. 2013)",
    ),
    (
        "stochastic",
        _build_stochastic,
        False,
        "StochasticMPC, Chebyshev PRS of the uniform noise, 5 % risk (Hewing et al. 2020)",
    ),
    (
        "ellipsoidal_tube",
        _build_ellipsoidal,
        True,
        "EllipsoidalTubeMPC, LMI-designed tube (Kothare et al. 1996; Mayne et al. 2005)",
    ),
    (
        "safety_filter",
        _build_safety_filter,
        True,
        "SafetyFilter of the LQR law on the rigid tube (Wabersich & Zeilinger 2018)",
    ),
):
    register_paradigm(_name, _build, robust=_robust, kind="linear", description=_desc)


class ScaledSystem:
    """A plant of :mod:`robmpc.systems` whose disturbance set is scaled by ``w_scale``
    (``disturbance_set()`` returns ``w_scale * W``; every other attribute is the plant's)."""

    def __init__(self, system: Any, w_scale: float) -> None:
        if not (math.isfinite(float(w_scale)) and float(w_scale) > 0):
            raise ValidationError(f"w_scale must be a positive number, got {w_scale!r}")
        self._system = system
        self.w_scale = float(w_scale)

    def disturbance_set(self) -> Any:
        W = self._system.disturbance_set()
        return W if self.w_scale == 1.0 else W.affine_map(self.w_scale * np.eye(W.dim))

    @property
    def w_bound(self) -> Any:
        return np.asarray(self._system.w_bound, dtype=float) * self.w_scale

    def __getattr__(self, item: str) -> Any:
        return getattr(self._system, item)


def study_system(system: Any, w_scale: float = 1.0) -> Any:
    """The plant of the study: a name (``"cstr"``: :func:`cstr_system`, the study's CSTR;
    any other: :func:`robmpc.systems.load`) or a plant object, with ``W`` scaled."""
    if isinstance(system, str):
        base = cstr_system() if system == "cstr" else systems.load(system)
        base_name = system
    else:
        base = system
        base_name = getattr(system, "name", type(system).__name__)
    out = ScaledSystem(base, w_scale)
    out.study_name = base_name  # type: ignore[attr-defined]
    return out


def _is_cstr(system: Any) -> bool:
    return "cstr" in str(getattr(system, "study_name", getattr(system, "name", ""))).lower()


def _x0(system: Any, x0: Any = None) -> np.ndarray:
    if x0 is not None:
        return np.asarray(x0, dtype=float).reshape(-1)
    if _is_cstr(system):
        return np.asarray(system.to_scaled_state(np.array([0.47, 347.0])), dtype=float)
    return np.asarray(system.x0, dtype=float)


def _region(ctrl: Any, system: Any, area_tol: float, max_checks: int) -> Any:
    nx = int(system.nx)
    plane = None if nx == 2 else (np.zeros(nx), np.eye(nx)[:, :2])
    if _has_qp(ctrl):
        fs = feasibility_set(ctrl)
        try:
            return feasible_region(fs, method="projection", plane=plane, max_lps=400)
        except SetError:
            # the projection did not close (degenerate facets): refined rays on the same QP,
            # whose region is convex, so the §12 bounds hold without assumption
            return feasible_region(
                fs, method="rays", plane=plane, area_tol=area_tol, max_checks=max_checks
            )
    if _is_cstr(system):
        bounds: Any = CSTR_REGION
    else:
        bounds = (np.asarray(system.x_lb, dtype=float), np.asarray(system.x_ub, dtype=float))
    center = np.asarray(getattr(system, "x_ref", np.zeros(nx)), dtype=float)[:2]
    return feasible_region(
        ctrl,
        method="rays",
        plane=plane,
        bounds=bounds,
        center=center,
        rays=16,
        ray_tol=1e-3,
        area_tol=area_tol,
        max_checks=max_checks,
    )


def _clopper_pearson_upper(k: int, n: int, level: float = 0.95) -> float:
    """One-sided upper confidence bound of a binomial rate (k events in n trials)."""
    if n <= 0:
        return math.nan
    if k >= n:
        return 1.0
    return float(beta.ppf(level, k + 1, n - k))


def paradigm_point(
    system: Any,
    paradigm: str,
    horizon: int,
    *,
    w_scale: float = 1.0,
    runs: int = 3,
    steps: int = 15,
    disturbance: str = "vertex",
    seed: int = 0,
    area_tol: float = 0.01,
    max_checks: int = 2000,
    solver: str = "clarabel",
    x0: Any = None,
) -> dict[str, Any]:
    """One row of :func:`paradigm_study` (see there for the columns)."""
    if paradigm not in PARADIGMS:
        raise OptionError(f"unknown paradigm {paradigm!r}; choose one of {sorted(PARADIGMS)}")
    if disturbance not in ("vertex", "uniform"):
        raise OptionError(f"disturbance must be 'vertex' or 'uniform', got {disturbance!r}")
    sysm = system if isinstance(system, ScaledSystem) else study_system(system, w_scale)
    par = PARADIGMS[paradigm]
    if not par.applies(sysm):
        raise OptionError(
            f"paradigm {paradigm!r} is for {par.kind} plants"
            + ("" if par.requires is None else " that meet its requires()")
            + f"; {sysm.study_name!r} is {_kind(sysm)}"
        )
    row: dict[str, Any] = {
        "system": str(sysm.study_name),
        "paradigm": paradigm,
        "horizon": int(horizon),
        "w_scale": sysm.w_scale,
        "robust": par.robust,
        "exists": True,
        "area": 0.0,
        "area_lower": 0.0,
        "area_upper": 0.0,
        "area_error": 0.0,
        "area_relative_error": 0.0,
        "area_method": "",
        "area_checks": 0,
        "area_converged": True,
        "area_uncertain": 0,
        "x0_feasible": False,
        "cost_mean": math.nan,
        "cost_std": math.nan,
        "violations": 0,
        "steps_run": 0,
        "violation_rate": math.nan,
        "violation_rate_upper": math.nan,
        "fallbacks": 0,
        "solve_time_median": math.nan,
        "build_time": math.nan,
        "region_time": math.nan,
    }
    t0 = time.perf_counter()
    try:
        ctrl = par.build(sysm, int(horizon), solver)
    except TighteningError:
        row["exists"] = False
        return row
    row["build_time"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    reg = _region(ctrl, sysm, area_tol, max_checks)
    row["region_time"] = time.perf_counter() - t1
    lo, hi = reg.area_bounds
    row.update(
        area=reg.area,
        area_lower=lo,
        area_upper=hi,
        area_error=reg.error_bound,
        area_relative_error=reg.relative_error,
        area_method=reg.method,
        area_checks=reg.n_problems,
        area_converged=bool(reg.info.get("converged", True)),
        area_uncertain=int(reg.info.get("uncertain", 0)),
    )
    x0 = _x0(sysm, x0)
    if x0.size != int(sysm.nx):
        raise ValidationError(f"x0 must have {sysm.nx} entries, got {x0.size}")
    if hasattr(ctrl, "reset"):
        ctrl.reset()
    if _has_qp(ctrl):
        row["x0_feasible"] = bool(feasibility_set(ctrl).contains(x0))
    else:
        row["x0_feasible"] = bool(ctrl.step(x0).success)
        ctrl.reset()
    if runs > 0 and row["x0_feasible"]:
        W = sysm.disturbance_set()
        dist = VertexDisturbance(W) if disturbance == "vertex" else UniformDisturbance(W)
        refs: dict[str, Any] = {}
        if par.kind == "nonlinear":
            refs = {"state_reference": sysm.x_ref, "input_reference": sysm.u_ref}
        res = closed_loop_cost(
            sysm.model,
            ctrl,
            x0,
            int(steps),
            runs=int(runs),
            disturbance=dist,
            rng=np.random.default_rng(seed),
            Q=sysm.Q,
            R=sysm.R,
            state_set=sysm.state_set(),
            input_set=sysm.input_set(),
            **refs,
        )
        n = int(runs) * int(steps)
        row.update(
            cost_mean=res.mean,
            cost_std=res.std,
            violations=int(res.violations),
            steps_run=n,
            violation_rate=res.violations / n,
            violation_rate_upper=_clopper_pearson_upper(int(res.violations), n),
            fallbacks=int(np.sum(res.result.fallbacks)),
            solve_time_median=res.solve_times["median"],
        )
    return row


def paradigm_study(
    system: Any,
    horizons: Sequence[int],
    paradigms: Sequence[str] | None = None,
    *,
    w_scales: Sequence[float] = (1.0,),
    runs: int = 3,
    steps: int = 15,
    disturbance: str = "vertex",
    seed: int = 0,
    area_tol: float = 0.01,
    max_checks: int = 2000,
    solver: str = "clarabel",
    x0: Any = None,
) -> Any:
    """The conservatism study over the paradigms of :data:`PARADIGMS` on one plant.

    Parameters
    ----------
    system : str or plant
        A name (``"cstr"`` for :func:`~robmpc.studies.conservatism.cstr_system`, otherwise
        :func:`robmpc.systems.load`) or a plant object of :mod:`robmpc.systems`.
    horizons : sequence of int
    paradigms : sequence of str, optional
        Names in :data:`PARADIGMS` (default: every paradigm that applies to the plant).
    w_scales : sequence of float
        Multipliers of the plant's disturbance set; one block of rows per scale.
    runs, steps : int
        Monte Carlo runs and their length (0 runs: regions only).
    disturbance : {"vertex", "uniform"}
        Disturbances drawn from the vertices of ``W`` or uniformly in it.
    seed : int
        ``numpy.random.default_rng(seed)`` of each closed loop.
    area_tol : float
        Relative proven area error of the ray regions (docs/theory.md §12).
    max_checks : int
        Feasibility checks budget of one ray region.
    solver : str
        QP backend of every controller (and so of the ray tests of the nonlinear ones): one
        that certifies infeasibility (clarabel, daqp), not a first-order method.
    x0 : array_like, optional
        Initial state of the closed loops (default: the plant's ``x0``; on the CSTR
        ``(C_A, T) = (0.47 mol/L, 347 K)``). Where it is outside a controller's region the
        closed-loop columns are NaN.

    Returns
    -------
    pandas.DataFrame
        One row per (w_scale, horizon, paradigm): ``system, paradigm, horizon, w_scale,
        robust, exists, area, area_lower, area_upper, area_error, area_relative_error,
        area_method, area_checks, area_converged, area_uncertain`` (ray tests without an
        answer, counted infeasible: the ray bounds are proven only when it is 0),
        ``x0_feasible, cost_mean, cost_std, violations, steps_run, violation_rate,
        violation_rate_upper, fallbacks, solve_time_median`` (s), ``build_time,
        region_time`` (s).
    """
    import pandas as pd

    if isinstance(horizons, (int, np.integer)) or not len(horizons):
        raise ValidationError(f"horizons must be a non-empty list of integers, got {horizons!r}")
    probe = study_system(system)
    names = (
        [p.name for p in PARADIGMS.values() if p.applies(probe)]
        if paradigms is None
        else list(paradigms)
    )
    rows = []
    for w in w_scales:
        sysm = study_system(system, w)
        for N in horizons:
            for name in names:
                rows.append(
                    paradigm_point(
                        sysm,
                        name,
                        int(N),
                        runs=runs,
                        steps=steps,
                        disturbance=disturbance,
                        seed=seed,
                        area_tol=area_tol,
                        max_checks=max_checks,
                        solver=solver,
                        x0=x0,
                    )
                )
    return pd.DataFrame(rows)
