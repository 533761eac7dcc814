r"""Robust SL-MPC with a contraction tube (Köhler, Soloperto, Müller, Allgöwer, IEEE TAC 2021).

Offline, :func:`design_contraction_tube` designs the metric (:func:`design_metric`), the tube
:math:`s_{k+1} = \rho s_k + \bar w`, the margins and the terminal set of (K1)-(K3)
(docs/theory.md §1.5) and returns a frozen :class:`ContractionTubeDesign`, whose
``tightened_ocp`` :class:`ContractionTubeMPC` runs as a nominal SL-MPC.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.controllers.base import ControllerOptions
from robmpc.controllers.robust.common import (
    MetricDesignViews,
    check_design_type,
    check_no_design_keywords,
    check_nonlinear_ocp,
    parent_keywords,
    region_box,
    region_state_set,
    tightened_ocp,
    with_region_rows,
)
from robmpc.controllers.robust.metric import (
    JACOBIAN_SAMPLES,
    MetricDesign,
    design_metric,
    metric_keywords_given,
)
from robmpc.controllers.robust.terminal import (
    TerminalDesign,
    certify_terminal_design,
    design_terminal,
    terminal_check_mode,
    terminal_coordinates,
    terminal_cost_mode,
)
from robmpc.controllers.sqp import SQPSettings, SuccessiveLinearizationMPC
from robmpc.exceptions import TighteningError, ValidationError
from robmpc.ocp import OCP
from robmpc.tubes import ContractionTube, check_nonempty
from robmpc.tubes.norms import inv_sqrt_apply

FloatArray = NDArray[np.float64]

__all__ = [
    "ContractionTubeDesign",
    "ContractionTubeMPC",
    "contraction_nonempty",
    "design_contraction_tube",
]

# rates tried above the smallest feasible one: rho* + f (1 - rho*)
_BACKOFF_FRACTIONS = (0.5, 0.75, 0.9)


@dataclass(frozen=True, eq=False)
class ContractionTubeDesign:
    r"""The offline part of :class:`ContractionTubeMPC` (see :func:`design_contraction_tube`).

    Attributes
    ----------
    metric : MetricDesign
        Metric :math:`P`, gain :math:`K`, rate, provenance and :math:`\bar w`.
    tube : ContractionTube
    rho, w_bar : float
        Contraction rate and disturbance bound in the metric.
    state_margins, input_margins : ndarray or None
        Margins of the state rows (stages ``0..N``) and input rows (``0..N-1``).
    terminal : TerminalDesign or None
        The designed terminal ingredients (None when the OCP has its own terminal set).
    tightened_ocp : OCP
        The OCP the controller solves.
    """

    metric: MetricDesign
    tube: Any
    rho: float
    w_bar: float
    state_margins: FloatArray | None
    input_margins: FloatArray | None
    terminal: TerminalDesign | None
    tightened_ocp: OCP


def contraction_nonempty(
    owner: str,
    rho: float,
    w_bar: float,
    F: FloatArray,
    f: FloatArray,
    margins: FloatArray,
    P: FloatArray,
) -> None:
    r"""Refuse a contraction tube whose tightened state sets are empty, with the cause.

    The margins are :math:`\|P^{-1/2}F_j^T\|_2 s_k` with :math:`s_k \to \bar w/(1-\rho)`
    (Köhler et al., IEEE TAC 2021): they grow with the rate, the disturbance in the metric
    and the metric's condition number. ``margins`` holds stages ``0..N``; the message
    names the first empty stage (``1..N``) and what shrinks the margins. ``owner`` names the
    controller in the message.

    Raises
    ------
    TighteningError
        Some tightened state set is empty.
    """
    try:
        check_nonempty(F, f, margins[1:], name="state")
        return
    except TighteningError as exc:
        detail = str(exc)
    k_bad = 1
    for k in range(1, margins.shape[0]):
        try:
            check_nonempty(F, f, margins[k], name="state")
        except TighteningError as exc:
            k_bad, detail = k, str(exc).replace("at stage 0", f"at stage {k}")
            break
    lam = np.linalg.eigvalsh(0.5 * (P + P.T))
    fixes = [
        f"a horizon N <= {k_bad - 1}"
        if k_bad > 1
        else "no horizon works (the first step's tube is already too large)",
        "a smaller disturbance set",
        "a smaller region= (a faster and rounder metric)",
        "a metric designed with a rate above the smallest (rho=, or metric= from "
        "contraction_metric(..., objective='tightening'), which minimizes these margins)",
    ]
    raise TighteningError(
        f"{owner}: the contraction tube outgrows the state constraints at "
        f"stage {k_bad}: rate rho = {rho:.4g}, disturbance w_bar = {w_bar:.4g} "
        f"in the metric P (condition number {lam[-1] / lam[0]:.3g}; the tube tends to "
        f"w_bar / (1 - rho) = {w_bar / (1.0 - rho):.4g}), and the tightened state "
        f"set is empty from there on ({detail}). What makes the margins smaller: "
        + "; ".join(fixes)
    )


def _tube_on(
    ocp: OCP,
    md: MetricDesign,
    box: tuple[FloatArray, FloatArray] | None,
    tc_mode: str,
    t_check: str,
    gen: np.random.Generator,
    interval_f: Any,
) -> ContractionTubeDesign:
    """The tube, margins, terminal set and tightened OCP for the metric ``md``."""
    N = ocp.horizon
    P, Kc = md.P, md.K
    tube = ContractionTube(P, Kc, md.metric.rate, md.w_bar)
    w_bar, rho = float(md.w_bar), float(tube.rho)
    F, f = with_region_rows(ocp, box)
    mX = mU = None
    if F is not None and f is not None:
        mX = tube.state_margins(F, N)
        contraction_nonempty("ContractionTubeMPC", rho, w_bar, F, f, mX, P)
    gN = None
    if ocp.G is not None and ocp.g is not None:
        mU_all = tube.input_margins(ocp.G, N + 1)
        mU = mU_all[:N]
        check_nonempty(ocp.G, ocp.g, mU_all, name="input")
        gN = ocp.g - mU_all[N]
    terminal: TerminalDesign | None = None
    terminal_set = ocp.terminal_set
    if terminal_set is None:
        lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
        assert ocp.cost.P is not None
        T = terminal_coordinates(lin.A - lin.B @ ocp.K_terminal, np.asarray(ocp.cost.P))
        c = float(np.max(inv_sqrt_apply(P, T)))
        need = c * rho**N * w_bar
        fN = None if F is None or f is None or mX is None else f - mX[N]
        terminal = design_terminal(
            "contraction", ocp, F, fN, ocp.G, gN, need, c, gen, terminal_cost=tc_mode
        )
        if t_check == "interval":
            terminal = certify_terminal_design(terminal, ocp, interval_f)
        terminal_set = terminal.terminal_set
    tight = tightened_ocp(ocp, region_state_set(box, F, f), mX, mU, terminal_set, terminal)
    return ContractionTubeDesign(
        metric=md,
        tube=tube,
        rho=rho,
        w_bar=w_bar,
        state_margins=mX,
        input_margins=mU,
        terminal=terminal,
        tightened_ocp=tight,
    )


def design_contraction_tube(
    ocp: OCP,
    disturbance_set: Any,
    *,
    metric: Any = None,
    region: tuple[ArrayLike, ArrayLike] | None = None,
    rho: float | None = None,
    grid_points: int = 5,
    jacobian_samples: int = JACOBIAN_SAMPLES,
    jacobians: Any = None,
    subdivisions: int | ArrayLike = 8,
    interval_f: Any = None,
    terminal_cost: str = "auto",
    terminal_check: str = "sampled",
    rng: np.random.Generator | None = None,
) -> ContractionTubeDesign:
    r"""The contraction tube, its margins and terminal set for ``ocp`` under ``disturbance_set``.

    The metric comes from :func:`robmpc.controllers.robust.design_metric`; the tube is
    :math:`s_{k+1} = \rho s_k + \bar w`, :math:`s_0 = 0`, with the margins
    :math:`\|P^{-1/2} F_j^T\| s_k` and :math:`\|P^{-1/2} K^T G_j^T\| s_k`; the terminal set
    :math:`X_f = \{\|T(x - r)\|_\infty \le \alpha\}` satisfies (K1) invariance, (K2) the
    constraints with the stage-``N`` margins (exact) and (K3)
    :math:`\beta(\alpha) + c\,\rho^N \bar w \le \alpha`, :math:`c = \max_i\|P^{-1/2}T_i^T\|`
    (sampled) (docs/theory.md §1.5).

    Without ``rho`` and ``metric`` the LMI is solved at the smallest feasible rate
    :math:`\rho^*`, where the metric is ill-conditioned and its margins often empty the
    tightened sets while a larger rate with a rounder metric fits. So when that design raises
    a :class:`TighteningError` after the metric exists, it is repeated at
    :math:`\rho^* + f (1 - \rho^*)`, :math:`f = 0.5, 0.75, 0.9`; the first that succeeds is
    kept (``metric.method`` says so), otherwise the first error is raised with the rates
    tried.

    Parameters
    ----------
    ocp : OCP
        An OCP of a nonlinear model (``ocp.kind == "nonlinear"``).
    disturbance_set : Polytope or vertices
    metric : ContractionMetric, optional
        From :func:`robmpc.tubes.contraction_metric`; default: designed over ``region``.
    region : (lb, ub)
        State box where the contraction must hold; added to the state constraints with the
        tube margins.
    rho : float, optional
        Solve the LMI at this rate instead of the smallest feasible one (no back-off).
    grid_points, jacobian_samples, jacobians, subdivisions, interval_f :
        How the LMI's Jacobians are chosen, see :func:`design_metric` and
        :class:`ContractionTubeMPC`.
    terminal_cost, terminal_check : str
        As for :func:`robmpc.controllers.robust.design_lipschitz_tube`.
    rng : numpy.random.Generator, optional

    Returns
    -------
    ContractionTubeDesign

    Raises
    ------
    ValidationError
        No metric and no region; inconsistent ``jacobians``.
    TighteningError
        Empty tightened sets at every rate tried, or terminal conditions that cannot hold.
    """
    designed: list[MetricDesign] = []

    def attempt(rate: float | None) -> ContractionTubeDesign:
        check_nonlinear_ocp(ocp)
        tc_mode = terminal_cost_mode(terminal_cost, ocp)
        t_check = terminal_check_mode(terminal_check)
        gen = rng if rng is not None else np.random.default_rng(0)
        box = region_box(region, ocp.nx)
        md = design_metric(
            ocp, disturbance_set, box, metric=metric, jacobians=jacobians, rho=rate,
            grid_points=grid_points, subdivisions=subdivisions, interval_f=interval_f,
            jacobian_samples=jacobian_samples, rng=gen,
        )  # fmt: skip
        designed.append(md)
        return _tube_on(ocp, md, box, tc_mode, t_check, gen, interval_f)

    try:
        return attempt(rho)
    except TighteningError as exc:
        first = exc
    if not designed or rho is not None or metric is not None:
        raise first
    r0 = float(designed[0].metric.rate)
    tried: list[float] = []
    for frac in _BACKOFF_FRACTIONS:
        r = r0 + frac * (1.0 - r0)
        if r >= 0.9999:
            break
        tried.append(r)
        try:
            d = attempt(r)
        except TighteningError:
            continue
        note = (
            f"; rate backed off from the smallest feasible {r0:.4g} to {r:.4g}, whose "
            f"rounder metric fits the constraints (at the smallest rate: {str(first)[:300]})"
        )
        return replace(d, metric=replace(d.metric, method=d.metric.method + note))
    shown = ", ".join(f"{r:.4g}" for r in tried)
    raise TighteningError(
        f"{first} [also tried the larger rates {shown} above the smallest feasible "
        f"{r0:.4g}: none fits either]"
    ) from first


class ContractionTubeMPC(MetricDesignViews, SuccessiveLinearizationMPC):
    r"""Robust SL-MPC with a contraction tube (Köhler, Soloperto, Müller, Allgöwer 2021).

    Köhler, Soloperto, Müller, Allgöwer, "A computationally efficient robust model predictive
    control framework for uncertain nonlinear systems", IEEE TAC 66(2):794-801, 2021;
    Bayer, Bürger, Allgöwer, ECC 2013 (docs/theory.md §1.5). Offline: a metric :math:`P`, gain
    :math:`K` and rate :math:`\rho < 1` with
    :math:`\|f(x, v - K(x - z)) - f(z, v)\|_P \le \rho \|x - z\|_P` on the region, from the LMI
    of :func:`robmpc.tubes.contraction_metric` at Jacobians of the region; the
    disturbance bound :math:`\bar w = \max_{w \in W}\|E w\|_P`. Online the tube is
    :math:`s_{k+1} = \rho s_k + \bar w`, :math:`s_0 = 0` (``z_0 = x``), and the SL QP gets the
    margins of docs/theory.md §1.5

    .. math::

        F_j z_k + \|P^{-1/2} F_j^T\| s_k \le f_j,\qquad
        G_j v_k + \|P^{-1/2} K^T G_j^T\| s_k \le g_j ,

    with the control :math:`u = v_0 - K (x - z_0) = v_0`; the plan's real inputs follow
    :math:`u_k = v_k - K (x_k - z_k)` (used by the fallback). Terminal set
    :math:`X_f = \{\|T(x - r)\|_\infty \le \alpha\}` with (K1) invariance under
    :math:`\kappa_f`, (K2) constraints with the stage-``N`` margins (exact) and (K3)
    :math:`\beta(\alpha) + c\,\rho^N \bar w \le \alpha`, :math:`c = \max_i\|P^{-1/2}T_i^T\|`
    (sampled); see :class:`TerminalDesign`. Less conservative than :class:`LipschitzTubeMPC`:
    the tube saturates at :math:`\bar w/(1-\rho)` instead of growing like :math:`L^k`.

    Parameters
    ----------
    ocp : OCP
        An OCP of a nonlinear model (``ocp.kind == "nonlinear"``).
    disturbance_set : Polytope or vertices, optional
        ``W`` (needed unless ``design`` is given).
    metric : ContractionMetric, optional
        From :func:`robmpc.tubes.contraction_metric`. Default: designed here from the
        exact Jacobians at sample points of ``region`` x input box (their convex hull is the
        LMI's polytope: an estimate, see :attr:`metric_method`). The LMI is convex in
        :math:`(A, B)`, so it is imposed on a working set of the samples that grows only
        by samples the metric violates; every sample is checked in floating point (see
        :func:`robmpc.tubes.contraction_metric`, ``max_lmis``).
    region : (lb, ub)
        State box where the contraction must hold; added to the state constraints with the
        tube margins.
    rho : float, optional
        Solve the LMI at this rate instead of the smallest feasible one. Without it the
        smallest feasible rate :math:`\rho^*` is tried first and, when its (ill-conditioned)
        metric empties the tightened sets, :math:`\rho^* + f(1 - \rho^*)` for
        :math:`f = 0.5, 0.75, 0.9` (:attr:`metric_method` says which rate was kept).
    grid_points : int
        Points per dimension of the sample grid (while it fits ``jacobian_samples``).
    jacobian_samples : int
        Bound on the Jacobian samples of the default design (default 1024). The
        ``grid_points^(nx + nu)`` grid is used when it has at most this many points (every
        corner and, for odd ``grid_points``, the centre on it); otherwise, as the grid grows
        exponentially with ``nx + nu`` (5^8 = 390625 for nx + nu = 8), the samples are the
        :math:`2^{nx+nu}` corners of region x input box (``jacobian_samples // 2`` random
        ones when there are more), the centre and a scrambled Sobol' cover of the rest of
        the budget. The design stays an estimate (:attr:`metric_method` says which points).
    jacobians : {"grid", "interval"} or JacobianPolytope, optional
        Vertices of the LMI. ``None``/``"grid"``: the exact Jacobians at the sample points
        above (an estimate). ``"interval"``: the **certified** box of
        :func:`robmpc.tubes.estimates.jacobian_polytope` with ``method="interval"`` over
        ``region`` x input box (``subdivisions``, ``interval_f``), label ``"certified: ..."``;
        at most 4096 sub-boxes (an int ``subdivisions`` is lowered to fit, see
        ``subdivisions``) and :math:`2^{14}` box vertices (else a ValidationError).
        A :class:`~robmpc.tubes.estimates.JacobianPolytope` is used as given (its
        ``certified`` flag decides the label) after checking that it contains the exact
        Jacobians at the grid of ``region`` x input box. The certified box forgets how the
        entries vary together, so it is larger than the sampled hull: on the CSTR box
        ``([-0.5, -0.5], [0.5, 0.1])`` no rate <= 0.9999 exists, on ``([-0.1, -0.1], [0.1,
        0.1])`` with 16 sub-boxes per dimension rho = 0.967 (grid: 0.438). Not with
        ``metric=``.
    subdivisions : int or array_like (nx + nu,)
        Sub-boxes per dimension for the interval bounds. At most 4096 sub-boxes in all, as
        their number grows like ``subdivisions^(nx + nu)``: an int ``k`` is lowered to the
        largest ``k'`` with ``k'^(nx + nu) <= 4096`` (a certified, only looser, enclosure;
        the label gives the counts), an array over the limit is refused.
    interval_f : callable, optional
        Replacement of ``model.f`` on intervals (see
        :func:`robmpc.tubes.estimates.lipschitz_constant`).
    terminal_cost : {"auto", "scale", "check"}
        The cost-decrease half of (K1), :math:`\|z^+ - r\|_{P_f}^2 - \|z - r\|_{P_f}^2 +
        \ell(z, \kappa_f(z)) \le 0`, sampled on the terminal level set
        (:class:`TerminalDesign`). ``"check"``: the OCP's terminal weight as given, a
        :class:`TighteningError` naming (K1) if no level works; ``"scale"``: ``P_f`` is
        multiplied by ``c = 1.1 c*`` when the sampled smallest factor ``c* > 1`` (reported in
        ``terminal.cost_scale``; the tightened ``ocp`` carries it); ``"auto"`` (default):
        ``"scale"`` for the default weight (``cost.P=None``: the DARE weight of the
        linearization at the target, which the nonlinearity breaks by a few per cent) and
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
    design : ContractionTubeDesign, optional
        A precomputed design (:func:`design_contraction_tube`, of this ``ocp``); then the
        design keywords above are not given and ``disturbance_set`` may be omitted.
    solver, preset, on_failure : optional
        Shortcuts for the fields of ``options``.
    options : ControllerOptions, optional
    settings : SQPSettings, optional
    **solver_keywords
        Deprecated solver keywords (``warm_start``, ``eps_abs``, ...): use ``options=``.

    Attributes
    ----------
    design : ContractionTubeDesign
    metric : ContractionMetric
    metric_method : str
        Provenance: ``"estimate: ..."``, ``"certified: ..."`` or ``"given by the user"``.
    jacobians : JacobianPolytope or None
        The polytope of the LMI (None for the grid or a given metric).
    metric_certified : bool
        True if the LMI vertices come from a certified Jacobian enclosure.
    tube : ContractionTube
    w_bar, rho : float
    terminal : TerminalDesign or None
    nominal_ocp : OCP
        The untightened OCP (``ocp`` is the tightened one).
    """

    def __init__(
        self,
        ocp: OCP,
        disturbance_set: Any = None,
        solver: str | None = None,
        *,
        design: ContractionTubeDesign | None = None,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        settings: SQPSettings | None = None,
        metric: Any = None,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        rho: float | None = None,
        grid_points: int = 5,
        jacobian_samples: int = JACOBIAN_SAMPLES,
        jacobians: Any = None,
        subdivisions: int | ArrayLike = 8,
        interval_f: Any = None,
        terminal_cost: str = "auto",
        terminal_check: str = "sampled",
        rng: np.random.Generator | None = None,
        **solver_keywords: Any,
    ) -> None:
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
        )
        if design is None:
            if disturbance_set is None:
                raise ValidationError("pass the disturbance_set (or a precomputed design=)")
            design = design_contraction_tube(
                ocp, disturbance_set, metric=metric, region=region, rho=rho,
                grid_points=grid_points, jacobian_samples=jacobian_samples,
                jacobians=jacobians, subdivisions=subdivisions, interval_f=interval_f,
                terminal_cost=terminal_cost, terminal_check=terminal_check, rng=rng,
            )  # fmt: skip
        else:
            check_design_type(design, ContractionTubeDesign)
            check_no_design_keywords(
                type(self).__name__,
                {
                    **metric_keywords_given(
                        metric=metric, jacobians=jacobians, rho=rho, grid_points=grid_points,
                        subdivisions=subdivisions, interval_f=interval_f,
                        jacobian_samples=jacobian_samples, rng=rng,
                    ),
                    "region": region is not None,
                    "terminal_cost": terminal_cost != "auto",
                    "terminal_check": terminal_check != "sampled",
                },
            )  # fmt: skip
        self.design = design
        super().__init__(design.tightened_ocp, settings=settings, **parent_keywords(opts))
        self.nominal_ocp = ocp

    @property
    def tube(self) -> Any:
        """The contraction tube."""
        return self.design.tube

    @property
    def K(self) -> FloatArray:  # type: ignore[override]
        """The tube gain ``K`` of the metric (``u = v - K (x - z)``)."""
        return self.design.metric.K
