r"""Robust successive-linearization MPC with a linearization-error tube (SOCP).

Offline, :func:`design_robust_sl` designs the metric (:func:`design_metric`), the remainder
constant :math:`\tilde L`, the :math:`\tau = 0` tube, its bound :math:`\bar s` and the terminal
set (docs/theory.md §6.2-6.3) and returns a frozen :class:`RobustSLDesign`. Online,
:class:`RobustSLMPC` solves one :class:`~robmpc.controllers.robust.socp.RobustSOCP` per sample
(or ``scp_iterations``), linearized along the shifted previous solution.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.backends import Solver, backend_capabilities
from robmpc.controllers.base import ControllerOptions, Plan, _Outcome, resolve_solver
from robmpc.controllers.robust.common import (
    MetricDesignViews,
    check_design_type,
    check_no_design_keywords,
    check_nonlinear_ocp,
    input_box,
    parent_keywords,
    region_box,
    with_region_rows,
)
from robmpc.controllers.robust.contraction import contraction_nonempty
from robmpc.controllers.robust.metric import (
    JACOBIAN_SAMPLES,
    MetricDesign,
    bounded_subdivisions,
    design_metric,
    metric_keywords_given,
)
from robmpc.controllers.robust.socp import RobustSOCP
from robmpc.controllers.robust.terminal import (
    TerminalDesign,
    certify_terminal_design,
    design_terminal,
    terminal_check_mode,
    terminal_coordinates,
    terminal_cost_mode,
)
from robmpc.controllers.sqp import SQPSettings, SuccessiveLinearizationMPC
from robmpc.exceptions import (
    DimensionError,
    ModelError,
    OptionError,
    TighteningError,
    ValidationError,
)
from robmpc.ocp import OCP, constraint_rows
from robmpc.sets import Polytope
from robmpc.status import Status
from robmpc.tubes import (
    LinearizationErrorEstimate,
    check_nonempty,
    linearization_error_bound,
)
from robmpc.tubes.norms import inv_sqrt_apply

FloatArray = NDArray[np.float64]

__all__ = ["RobustSLDesign", "RobustSLMPC", "RobustSLSettings", "design_robust_sl"]


@dataclass(frozen=True)
class RobustSLSettings:
    r"""Settings of :class:`RobustSLMPC`.

    Attributes
    ----------
    trust_region : float
        Upper bound ``tau_bar`` of the trust radii ``tau_k`` (Euclidean, in (z, v)).
    scp_iterations : int
        SOCPs per sampling instant (1: RTI style; more: sequential convex programming
        around the new iterate, docs/theory.md §6.3 step 5).
    terminal_slack : float
        ``s_bar = (1 + terminal_slack) s_inf``: room for ``tau > 0`` above the fixed point
        ``s_inf`` of ``s = rho s + w_bar + L/2 (c_xi s)^2``.
    tau_weight : float
        Small quadratic weight on ``tau`` (keeps the SOCP strictly convex in ``tau``).
    error_model : {"theory", "nominal"}
        ``"theory"``: the bound of docs/theory.md §6.2, remainder evaluated at the *real*
        :math:`\xi`, :math:`\|\xi - \bar\xi\| \le \tau + c_\xi s`.
        ``"nominal"``: remainder at the nominal :math:`(z, v)` only (``c_xi = 0``). Valid
        because the contraction already bounds the true map along the error:
        :math:`e^+ = [F(x, v - Ke) - F(z, v)] + [F(z, v) - F_{lin}(z, v)] + w`, so
        :math:`\|e^+\|_P \le \rho s + \tfrac12 \tilde L \tau^2 + \bar w` (much less
        conservative: ``c_xi`` is large for aggressive gains).
    """

    trust_region: float = 0.02
    scp_iterations: int = 1
    terminal_slack: float = 0.5
    tau_weight: float = 1e-6
    error_model: str = "theory"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.trust_region) and self.trust_region > 0):
            raise OptionError(f"trust_region must be positive, got {self.trust_region}")
        if int(self.scp_iterations) < 1:
            raise OptionError(f"scp_iterations must be >= 1, got {self.scp_iterations}")
        if not self.terminal_slack >= 0:
            raise OptionError(f"terminal_slack must be >= 0, got {self.terminal_slack}")
        if not self.tau_weight >= 0:
            raise OptionError(f"tau_weight must be >= 0, got {self.tau_weight}")
        if self.error_model not in ("theory", "nominal"):
            raise OptionError(
                f"error_model must be 'theory' or 'nominal', got {self.error_model!r}"
            )


def _linearization_constant(
    ocp: OCP,
    box: tuple[FloatArray, FloatArray],
    ubox: tuple[FloatArray, FloatArray],
    P: FloatArray,
    L_tilde: Any,
    rng: np.random.Generator,
    subdivisions: Any,
    interval_f: Any,
) -> tuple[float, str, Any]:
    r"""``L_tilde`` of :class:`RobustSLMPC` in the metric ``P``: value, label, estimate or None.

    A :class:`~robmpc.tubes.estimates.LinearizationErrorEstimate` computed in the Euclidean
    norm bounds :math:`\|r\|_2 \le \tfrac12 L_J d^2`, so :math:`\|r\|_P \le
    \|P^{1/2}\|_2 \tfrac12 L_J d^2`: it is converted with :math:`\lambda_{max}(P)^{1/2}`
    (rounded up). One computed in some ``P``-metric is refused (which ``P`` is not recorded).
    """
    if L_tilde is None or (isinstance(L_tilde, str) and L_tilde == "interval"):
        meth = "sampled" if L_tilde is None else "interval"
        est = linearization_error_bound(
            ocp.model,
            box[0],
            box[1],
            ubox[0],
            ubox[1],
            P=P,
            rng=rng,
            method=meth,
            subdivisions=bounded_subdivisions(subdivisions, box, ubox),
            interval_f=interval_f,
        )
        return float(est.L_J), est.method, est
    if isinstance(L_tilde, str):
        raise OptionError(
            f"L_tilde must be a number, 'interval' or a LinearizationErrorEstimate, got {L_tilde!r}"
        )
    if isinstance(L_tilde, LinearizationErrorEstimate):
        if L_tilde.H.shape != (ocp.nx,):
            raise DimensionError(
                f"L_tilde has {L_tilde.H.shape[0]} components, the model has nx = {ocp.nx}"
            )
        if "P^(1/2)" in L_tilde.method:
            raise ValidationError(
                "L_tilde was computed in a P-metric (linearization_error_bound(..., P=...)), "
                "and which P is not recorded: pass one computed without P (it is converted "
                "to the controller's metric), L_tilde='interval' (computed here in the "
                "metric) or a number"
            )
        factor = float(np.sqrt(np.max(np.linalg.eigvalsh(0.5 * (P + P.T)))))
        Lt = float(np.nextafter(L_tilde.L_J * factor * (1.0 + 1e-12), np.inf))
        if not (math.isfinite(Lt) and Lt > 0):
            raise ValidationError(f"L_tilde must be positive, got L_J = {L_tilde.L_J!r}")
        return (
            Lt,
            f"{L_tilde.method}; converted to the metric P by ||P^(1/2)||_2 = {factor:.6g} "
            "(||r||_P <= ||P^(1/2)||_2 ||r||_2)",
            L_tilde,
        )
    try:
        Lt = float(L_tilde)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"L_tilde must be positive, got {L_tilde!r}") from exc
    if not (math.isfinite(Lt) and Lt > 0):
        raise ValidationError(f"L_tilde must be positive, got {L_tilde!r}")
    return Lt, "given by the user", None


@dataclass(frozen=True, eq=False)
class RobustSLDesign:
    r"""The offline part of :class:`RobustSLMPC` (see :func:`design_robust_sl`).

    Attributes
    ----------
    metric : MetricDesign
        Metric :math:`P`, gain :math:`K`, rate, provenance and :math:`\bar w_P`.
    rho, w_bar : float
    L_tilde : float
        Remainder constant in the metric.
    L_tilde_method : str
        Provenance of ``L_tilde``.
    linearization_error : LinearizationErrorEstimate or None
    c_xi : float
        :math:`\|P^{-1/2}\|_2 (1 + \|K\|_2^2)^{1/2}` (0 with ``error_model="nominal"``).
    s_nominal : ndarray (N+1,)
        The :math:`\tau = 0` tube :math:`s^{(0)}`.
    s_bar : float
        Bound of :math:`s_N`, ``(1 + terminal_slack)`` times the fixed point.
    terminal : TerminalDesign or None
    robust_settings : RobustSLSettings
    nominal_ocp : OCP
        The OCP with the terminal weight of the terminal design (the SOCP's cost).
    initial_ocp : OCP
        The nominal OCP tightened with :math:`s^{(0)}`, solved by converged SQP at the first
        step.
    socp : RobustSOCP
        The fixed-pattern SOCP (the controller works on a copy of its buffers).
    """

    metric: MetricDesign
    rho: float
    w_bar: float
    L_tilde: float
    L_tilde_method: str
    linearization_error: Any
    c_xi: float
    s_nominal: FloatArray
    s_bar: float
    terminal: TerminalDesign | None
    robust_settings: RobustSLSettings
    nominal_ocp: OCP
    initial_ocp: OCP
    socp: RobustSOCP


def _nominal_tube(rho: float, w_bar: float, L: float, c_xi: float, N: int) -> tuple[Any, float]:
    r"""The :math:`\tau = 0` tube :math:`s^{(0)}` over ``N`` steps and its fixed point."""
    s0 = np.zeros(N + 1)
    for k in range(N):
        if s0[k] > 1e6:  # diverged: reported below (no fixed point)
            s0[k + 1 :] = np.inf
            break
        s0[k + 1] = rho * s0[k] + w_bar + 0.5 * L * (c_xi * s0[k]) ** 2
    s_inf = s0[-1]
    for _ in range(10000):
        nxt = rho * s_inf + w_bar + 0.5 * L * (c_xi * s_inf) ** 2
        if not math.isfinite(nxt) or nxt > 1e6:
            raise TighteningError(
                "the linearization-error tube has no fixed point: w_bar + L/2 (c_xi s)^2 "
                f"outgrows the contraction (rho = {rho:.4g}, w_bar = {w_bar:.4g}, "
                f"L = {L:.4g}, c_xi = {c_xi:.4g}); shrink the region or "
                "the disturbance"
            )
        if abs(nxt - s_inf) <= 1e-14:
            break
        s_inf = nxt
    return s0, float(s_inf)


def design_robust_sl(
    ocp: OCP,
    disturbance_set: Any,
    *,
    region: tuple[ArrayLike, ArrayLike],
    metric: Any = None,
    L_tilde: Any = None,
    rho: float | None = None,
    grid_points: int = 5,
    jacobian_samples: int = JACOBIAN_SAMPLES,
    jacobians: Any = None,
    subdivisions: int | ArrayLike = 8,
    interval_f: Any = None,
    robust_settings: RobustSLSettings | None = None,
    terminal_cost: str = "auto",
    terminal_check: str = "sampled",
    rng: np.random.Generator | None = None,
) -> RobustSLDesign:
    r"""The linearization-error tube of :class:`RobustSLMPC` for ``ocp`` and ``disturbance_set``.

    Metric by :func:`design_metric` (no rate back-off), :math:`\tilde L` by
    :func:`robmpc.tubes.linearization_error_bound` in the metric, the :math:`\tau = 0` tube
    :math:`s^{(0)}` and its fixed point :math:`s_\infty`, :math:`\bar s = (1 +` ``terminal_slack``
    :math:`) \max(s_\infty, s^{(0)}_N)`, and the terminal set for the tube bounded by
    :math:`\bar s`: (K2) with margins :math:`c\,\bar s`, (K3) with margin
    :math:`c\,\rho^N (\bar w + \tfrac12 \tilde L \bar\tau^2)` (the shifted candidate deviates at
    the end by the disturbance and the remainder of the last step) (docs/theory.md §6.2-6.3).

    Parameters
    ----------
    ocp, disturbance_set, region, metric, L_tilde, rho, grid_points, jacobian_samples,
    jacobians, subdivisions, interval_f, robust_settings, terminal_cost, terminal_check, rng :
        As for :class:`RobustSLMPC`.

    Returns
    -------
    RobustSLDesign

    Raises
    ------
    TighteningError
        The tube has no fixed point, the tightened sets are empty, or the terminal conditions
        cannot hold.
    """
    check_nonlinear_ocp(ocp)
    rs = robust_settings if robust_settings is not None else RobustSLSettings()
    if not isinstance(rs, RobustSLSettings):
        raise OptionError("robust_settings must be a RobustSLSettings")
    nx, N = ocp.nx, ocp.horizon
    tc_mode = terminal_cost_mode(terminal_cost, ocp)
    t_check = terminal_check_mode(terminal_check)
    gen = rng if rng is not None else np.random.default_rng(0)
    box = region_box(region, nx)
    assert box is not None
    ubox = input_box(ocp)
    md = design_metric(
        ocp, disturbance_set, box, metric=metric, jacobians=jacobians, rho=rho,
        grid_points=grid_points, subdivisions=subdivisions, interval_f=interval_f,
        jacobian_samples=jacobian_samples, rng=gen,
    )  # fmt: skip
    P, K = md.P, md.K
    rate, w_bar = float(md.metric.rate), md.w_bar
    L_t, L_t_method, lin_err = _linearization_constant(
        ocp, box, ubox, P, L_tilde, gen, subdivisions, interval_f
    )
    lamP = np.linalg.eigvalsh(P)
    c_xi = float(np.sqrt(1.0 + np.linalg.norm(K, 2) ** 2) / np.sqrt(lamP[0]))
    if rs.error_model == "nominal":
        c_xi = 0.0
    s0, s_inf = _nominal_tube(rate, w_bar, L_t, c_xi, N)
    s_bar = float((1.0 + rs.terminal_slack) * max(s_inf, s0[-1]))
    F, f = with_region_rows(ocp, box)
    cF = None if F is None else inv_sqrt_apply(P, F)
    cG = None if ocp.G is None else inv_sqrt_apply(P, ocp.G @ K)
    mX = None if cF is None else np.outer(s0, cF)
    mU = None if cG is None else np.outer(s0[:N], cG)
    if F is not None and f is not None and mX is not None:
        contraction_nonempty("RobustSLMPC", rate, w_bar, F, f, mX, P)
        assert cF is not None
        check_nonempty(F, f, np.asarray(s_bar * cF)[None], name="state (s_bar)")
    lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
    assert ocp.cost.P is not None
    T = terminal_coordinates(lin.A - lin.B @ ocp.K_terminal, np.asarray(ocp.cost.P))
    cT = float(np.max(inv_sqrt_apply(P, T)))
    need = cT * rate**N * (w_bar + 0.5 * L_t * rs.trust_region**2)
    fN = None if F is None or f is None or cF is None else f - s_bar * cF
    gN = None if ocp.g is None or cG is None else ocp.g - s_bar * cG
    Xf = ocp.terminal_set
    terminal: TerminalDesign | None = None
    if Xf is None:
        terminal = design_terminal(
            "contraction", ocp, F, fN, ocp.G, gN, need, cT, gen, terminal_cost=tc_mode
        )
        if t_check == "interval":
            terminal = certify_terminal_design(terminal, ocp, interval_f)
        Xf = terminal.terminal_set
        if terminal.cost_scale != 1.0:  # (K1): the SOCP and the SQP use c P_f
            assert terminal.terminal_weight is not None
            ocp = ocp.replace(cost=ocp.cost.with_terminal_weight(terminal.terminal_weight))
    Hf, hf = constraint_rows("terminal_set", Xf, nx)
    cH = inv_sqrt_apply(P, Hf)
    state_set = Polytope(F, f) if F is not None and f is not None else ocp.state_set
    init_ocp = ocp.replace(
        state_set=state_set,
        state_margins=mX,
        input_margins=mU,
        terminal_set=Polytope(Hf, hf - cH * s0[-1]),
    )
    socp = RobustSOCP(
        ocp, F, f, cF, cG, Hf, hf, cH, rate, w_bar, L_t, c_xi, s_bar,
        rs.trust_region, rs.tau_weight,
    )  # fmt: skip
    return RobustSLDesign(
        metric=md,
        rho=rate,
        w_bar=w_bar,
        L_tilde=L_t,
        L_tilde_method=L_t_method,
        linearization_error=lin_err,
        c_xi=c_xi,
        s_nominal=s0,
        s_bar=s_bar,
        terminal=terminal,
        robust_settings=rs,
        nominal_ocp=ocp,
        initial_ocp=init_ocp,
        socp=socp,
    )


class RobustSLMPC(MetricDesignViews, SuccessiveLinearizationMPC):
    r"""Robust successive-linearization MPC with a linearization-error tube (SOCP).

    docs/theory.md §6.2-6.3, in the RTI spirit of Diehl, Bock, Schlöder (2005) and with the
    contraction tube of Köhler et al. (IEEE TAC 2021). With :math:`\xi = (x, u)`, the nominal
    prediction uses the dynamics linearized at the previous solution :math:`\bar\xi_k`,
    :math:`z_{k+1} = F(\bar\xi_k) + J_k((z_k, v_k) - \bar\xi_k)`, and the remainder of the
    linearization, :math:`\|r\|_P \le \tfrac12 \tilde L \|\xi - \bar\xi\|_2^2`
    (:func:`robmpc.tubes.linearization_error_bound`), is added to the tube. With the trust
    regions :math:`\|(z_k, v_k) - \bar\xi_k\|_2 \le \tau_k \le \bar\tau` and
    :math:`\|\xi_k - \bar\xi_k\| \le \tau_k + c_\xi s_k`,
    :math:`c_\xi = \|P^{-1/2}\|_2 (1 + \|K\|_2^2)^{1/2}`, the tube obeys

    .. math::

        s_{k+1} - \rho s_k - \bar w_P \ \ge\ \tfrac12 \tilde L (\tau_k + c_\xi s_k)^2 ,

    a rotated second-order cone :math:`2\,a\,b \ge w^2` with
    :math:`a = s_{k+1} - \rho s_k - \bar w_P`, :math:`b = 1/\tilde L`,
    :math:`w = \tau_k + c_\xi s_k`. The constraints are tightened by the tube as in §1.5
    (:math:`F_j z_k + \|P^{-1/2}F_j^T\| s_k \le f_j`, :math:`G_j v_k + \|P^{-1/2}K^T G_j^T\|
    s_k \le g_j`), :math:`s_0 = 0`, :math:`z_0 = x`, :math:`s_N \le \bar s`,
    :math:`z_N \in X_f`. The subproblem is an SOCP with one fixed pattern (the Jacobian values
    and the vectors are updated per step, the cone matrices are constant), solved by Clarabel
    through :class:`robmpc.programs.SOCP` and :class:`robmpc.Solver`. Applied input
    :math:`u = v_0` (:math:`z_0 = x`); the fallback shifts the plan with
    :math:`u = v - K (x - z)`.

    The first step (no previous solution) is initialized by converged SQP of the nominal
    problem tightened with the :math:`\tau = 0` tube :math:`s^{(0)}` (so the first SOCP is
    feasible at its linearization point).

    Parameters
    ----------
    ocp : OCP
        An OCP of a nonlinear model (``ocp.kind == "nonlinear"``).
    disturbance_set : Polytope or vertices, optional
        ``W`` (needed unless ``design`` is given).
    region : (lb, ub), optional
        State box for the metric LMI and the Hessian bound (added to the state constraints).
    metric : ContractionMetric, optional
        Default: designed over ``region`` as in :class:`ContractionTubeMPC`.
    L_tilde : float, "interval" or LinearizationErrorEstimate, optional
        Remainder constant in the P-metric; default: ``linearization_error_bound(..., P=P).L_J``
        over ``region`` x input box (a sampled estimate; see :attr:`L_tilde_method`).
        ``"interval"``: the same with ``method="interval"`` (certified). An estimate from
        :func:`robmpc.tubes.estimates.linearization_error_bound` computed *without* ``P``
        (e.g. certified) is converted, ``L_tilde = ||P^{1/2}||_2 L_J``, and keeps its label;
        one computed with some ``P`` is refused (:class:`ValidationError`: its ``P`` is not
        recorded).
    grid_points, jacobian_samples, jacobians, subdivisions, interval_f :
        As for :class:`ContractionTubeMPC`: at most ``jacobian_samples`` Jacobian samples
        and 4096 interval sub-boxes (``subdivisions``/``interval_f`` also serve
        ``L_tilde="interval"``, with the same sub-box bound).
    robust_settings : RobustSLSettings, optional
        Trust region, SOCPs per step, terminal slack and the ``error_model``: ``"theory"``
        (default, the bound above) or ``"nominal"`` (``c_xi = 0``: remainder at the nominal
        point only, justified in :class:`RobustSLSettings`; far less conservative).
    terminal_cost : {"auto", "scale", "check"}
        The cost-decrease half of (K1), :math:`\|z^+ - r\|_{P_f}^2 - \|z - r\|_{P_f}^2 +
        \ell(z, \kappa_f(z)) \le 0`, sampled on the terminal level set
        (:class:`TerminalDesign`). ``"check"``: the OCP's terminal weight as given, a
        :class:`TighteningError` naming (K1) if no level works; ``"scale"``: ``P_f`` is
        multiplied by ``c = 1.1 c*`` when the sampled smallest factor ``c* > 1`` (reported in
        ``terminal.cost_scale``; the SOCP, the initial SQP and ``nominal_ocp`` use it);
        ``"auto"`` (default): ``"scale"`` for the default weight (``cost.P=None``: the DARE
        weight of the linearization at the target, which the nonlinearity breaks by a few per
        cent) and
        ``"check"`` for a user-given one (never changed without being asked).
    terminal_check : {"sampled", "interval"}
        How the terminal invariance and the (K1) cost decrease of the designed terminal set are
        checked. ``"sampled"`` (default): on the grid and random points of the level set
        (``terminal.is_estimate`` True). ``"interval"``: in addition, proved on the whole
        level set by interval arithmetic on the model's RK4 map
        (:func:`robmpc.tubes.terminal.certify_terminal`; a second-order Taylor bound proves the
        decrease at the target itself); the proof is ``terminal.certificate`` and
        ``terminal.is_estimate`` is False. A :class:`TighteningError` says which condition could
        not be proved.
    rng : numpy.random.Generator, optional
    design : RobustSLDesign, optional
        A precomputed design (:func:`design_robust_sl`, of this ``ocp``); then the design
        keywords above are not given and ``disturbance_set``, ``region`` may be omitted.
    solver : str, optional
        Shortcut for ``options.solver``; must support second-order cones. Default (and for
        ``options.solver="auto"``): ``"clarabel"``, for the SOCP and the first step's QPs.
    options : ControllerOptions, optional
    preset, on_failure : optional
        Shortcuts for the fields of ``options``.
    **solver_keywords
        Deprecated solver keywords (``eps_abs``, ...): use ``options=``.

    Attributes
    ----------
    design : RobustSLDesign
    socp : robmpc.programs.SOCP
    metric, rho, w_bar, L_tilde, c_xi, s_bar, s_nominal, terminal :
        Those of :attr:`design`.
    last_tube : dict or None
        ``s`` and ``tau`` of the last SOCP solution.
    metric_method, L_tilde_method : str
        Provenance of the metric and of ``L_tilde`` (``"estimate: ..."``/``"certified: ..."``).
    jacobians, metric_certified, linearization_error :
        The Jacobian polytope and the LinearizationErrorEstimate used (or None).
    nominal_ocp : OCP
        The OCP with the designed terminal weight (``ocp`` is the tightened one of the first
        step's SQP).
    """

    def __init__(
        self,
        ocp: OCP,
        disturbance_set: Any = None,
        solver: str | None = None,
        *,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        design: RobustSLDesign | None = None,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        metric: Any = None,
        L_tilde: Any = None,
        rho: float | None = None,
        grid_points: int = 5,
        jacobian_samples: int = JACOBIAN_SAMPLES,
        jacobians: Any = None,
        subdivisions: int | ArrayLike = 8,
        interval_f: Any = None,
        robust_settings: RobustSLSettings | None = None,
        terminal_cost: str = "auto",
        terminal_check: str = "sampled",
        rng: np.random.Generator | None = None,
        **solver_keywords: Any,
    ) -> None:
        if solver is None and (
            options is None or (isinstance(options, ControllerOptions) and options.solver == "auto")
        ):
            solver = "clarabel"  # the SOCP needs an SOC solver; the first SQP uses it too
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
        )
        if design is None:
            if disturbance_set is None or region is None:
                raise ValidationError(
                    "pass the disturbance_set and region= (or a precomputed design=)"
                )
            design = design_robust_sl(
                ocp, disturbance_set, region=region, metric=metric, L_tilde=L_tilde, rho=rho,
                grid_points=grid_points, jacobian_samples=jacobian_samples,
                jacobians=jacobians, subdivisions=subdivisions, interval_f=interval_f,
                robust_settings=robust_settings, terminal_cost=terminal_cost,
                terminal_check=terminal_check, rng=rng,
            )  # fmt: skip
            sq = design.socp
        else:
            check_design_type(design, RobustSLDesign)
            check_no_design_keywords(
                type(self).__name__,
                {
                    **metric_keywords_given(
                        metric=metric, jacobians=jacobians, rho=rho, grid_points=grid_points,
                        subdivisions=subdivisions, interval_f=interval_f,
                        jacobian_samples=jacobian_samples, rng=rng,
                    ),
                    "region": region is not None, "L_tilde": L_tilde is not None,
                    "robust_settings": robust_settings is not None,
                    "terminal_cost": terminal_cost != "auto",
                    "terminal_check": terminal_check != "sampled",
                },
            )  # fmt: skip
            sq = copy.deepcopy(design.socp)  # its data buffers are written in place per solve
        self.design = design
        # the first step's converged SQP runs on a QP solver; the SOCP on ``opts.solver``
        sl_opts = replace(opts, solver="clarabel" if opts.solver == "clarabel" else "auto")
        super().__init__(
            design.initial_ocp, settings=SQPSettings(mode="sqp"), **parent_keywords(sl_opts)
        )
        self.nominal_ocp = design.nominal_ocp
        self.sq = sq
        self.socp = sq.program
        self.socp_solver = Solver(
            self.socp,
            resolve_solver(opts.solver, self.socp, "sparse"),
            **self.options.solver_kwargs(),
        )
        self._q_socp = sq.cost_vector(
            design.nominal_ocp.state_reference, design.nominal_ocp.input_reference
        )
        self.last_tube: dict[str, FloatArray] | None = None

    # -- the design's numbers ------------------------------------------------------------------
    @property
    def robust_settings(self) -> RobustSLSettings:
        """Trust region, SOCPs per step, terminal slack, error model."""
        return self.design.robust_settings

    @property
    def L_tilde(self) -> float:
        """The remainder constant in the metric."""
        return self.design.L_tilde

    @property
    def L_tilde_method(self) -> str:
        """Provenance of :attr:`L_tilde`."""
        return self.design.L_tilde_method

    @property
    def linearization_error(self) -> Any:
        """The LinearizationErrorEstimate behind :attr:`L_tilde` (or None)."""
        return self.design.linearization_error

    @property
    def c_xi(self) -> float:
        """Factor of the tube in the deviation bound (0 for ``error_model="nominal"``)."""
        return self.design.c_xi

    @property
    def s_nominal(self) -> FloatArray:
        """The tau = 0 tube."""
        return self.design.s_nominal

    @property
    def s_bar(self) -> float:
        """The bound of the last tube size."""
        return self.design.s_bar

    @property
    def K(self) -> FloatArray:  # type: ignore[override]
        """The tube gain ``K`` of the metric (``u = v - K (x - z)``)."""
        return self.design.metric.K

    # -- Controller hooks ----------------------------------------------------------------------
    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        """One SOCP (``scp_iterations``) linearized along the shifted previous solution.

        Without a previous solution, the converged SQP of :attr:`design`'s ``initial_ocp``
        gives the linearization trajectory.
        """
        if state_reference is not None or input_reference is not None:
            raise OptionError("RobustSLMPC tracks the OCP's references only (no per-step refs)")
        self._last_refs = self._refs
        guess = self._take_guess()
        if guess is None:
            out = super()._solve(x, None, None)
            if not out.status.is_success or out.plan is None:
                return out
            Xb, Ub = out.plan.states, out.plan.inputs
        else:
            Xb, Ub = guess
        t_start = time.perf_counter()
        t_lin = t_upd = t_solve = 0.0
        info: dict[str, Any] = {}
        sol = None
        statuses: list[Status] = []
        Z = V = None
        for _ in range(self.robust_settings.scp_iterations):
            t0 = time.perf_counter()
            try:
                A, B, c = self._linearize(Xb, Ub)
            except ModelError as exc:
                return _Outcome(Status.NUMERICAL_ERROR, None, float("nan"), {"error": str(exc)})
            t1 = time.perf_counter()
            Ax, lo, up = self.sq.data(x, Xb, Ub, A, B, c)
            t2 = time.perf_counter()
            sol = self.socp_solver.solve(q=self._q_socp, l=lo, u=up, Ax=Ax, warm_start=False)
            t3 = time.perf_counter()
            t_lin += t1 - t0
            t_upd += t2 - t1
            t_solve += t3 - t2
            statuses.append(sol.status)
            if not sol.status.is_success or sol.x is None:
                break
            parts = self.sq.unpack(np.asarray(sol.x))
            Z, V = parts["z"].copy(), parts["v"].copy()
            self.last_tube = {"s": parts["s"].copy(), "tau": parts["tau"].copy()}
            Xb, Ub = Z, V
        assert sol is not None
        total = time.perf_counter() - t_start
        info.update(
            {
                "iterations": len(statuses),
                "qp_statuses": tuple(statuses),
                "time_linearize": t_lin,
                "time_update": t_upd,
                "time_solve": t_solve,
                "time_glue": max(total - t_lin - t_upd - t_solve, 0.0),
                "tube": self.last_tube,
            }
        )
        if Z is None or V is None or not statuses[-1].is_success:
            self._guess = None
            info["error"] = f"SOCP ended with status {statuses[-1].value}"
            return _Outcome(statuses[-1], None, t_solve, info)
        self._after_solve(Z, V)
        ocp = self.nominal_ocp
        xr, ur = self._refs

        def cost_fn(p: Plan) -> float:
            return ocp.trajectory_cost(p.states, p.inputs, xr, ur)

        return _Outcome(statuses[-1], Plan(Z, V, solution=sol, cost_fn=cost_fn), t_solve, info)

    def _rebuild_solvers(self) -> None:
        """The initial SQP's QP solver and the SOCP solver again from :attr:`options`.

        The SOCP keeps its backend unless ``solver`` was changed to another SOC solver.
        """
        super()._rebuild_solvers()
        self.sq = copy.deepcopy(self.sq)  # its data buffers are written in place per solve
        self.socp = self.sq.program
        name = resolve_solver(self.options.solver, self.socp, "sparse")
        if not backend_capabilities(name).soc:
            name = self.socp_solver.name
        self.socp_solver = Solver(self.socp, name, **self.options.solver_kwargs())
