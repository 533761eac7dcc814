r"""Robust SL-MPC with a Lipschitz tube (Limón Marruedo, Álamo, Camacho, CDC 2002).

Offline, :func:`design_lipschitz_tube` estimates (or takes) the Lipschitz constant, builds the
tube :math:`r_k = \mu (L^k - 1)/(L - 1)`, the margins and the terminal set of (T1)-(T3)
(docs/theory.md §1.2-1.4) and returns a frozen :class:`LipschitzTubeDesign`, whose
``tightened_ocp`` :class:`LipschitzTubeMPC` runs as a nominal SL-MPC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix
from robmpc.controllers.base import ControllerOptions
from robmpc.controllers.robust.common import (
    TerminalDesignViews,
    check_design_type,
    check_no_design_keywords,
    check_nonlinear_ocp,
    disturbance_vertices,
    parent_keywords,
    region_box,
    region_state_set,
    tightened_ocp,
    with_region_rows,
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
from robmpc.cost import riccati_terminal_weight
from robmpc.exceptions import OptionError, TighteningError, ValidationError
from robmpc.ocp import OCP
from robmpc.sets import Polytope
from robmpc.tubes import (
    LipschitzTube,
    PrestabilizedLipschitzTube,
    check_nonempty,
    disturbance_bound,
    dual_norm,
    lipschitz_constant,
    lipschitz_terminal_condition,
)

FloatArray = NDArray[np.float64]

__all__ = ["LipschitzTubeDesign", "LipschitzTubeMPC", "design_lipschitz_tube"]


@dataclass(frozen=True, eq=False)
class LipschitzTubeDesign:
    r"""The offline part of :class:`LipschitzTubeMPC` (see :func:`design_lipschitz_tube`).

    Attributes
    ----------
    L : float
        Lipschitz constant (of the closed loop :math:`f(z, v - Kz)` when ``K`` is given).
    mu : float
        Bound of ``E W`` in the tube norm.
    lipschitz : LipschitzEstimate or None
        The estimate behind ``L`` (None for a plain number).
    lipschitz_method : str
        Provenance of ``L``.
    K : ndarray (nu, nx) or None
        Pre-stabilizing gain (``u = v - K x``).
    norm : str or ndarray
        The tube norm.
    tube : LipschitzTube or PrestabilizedLipschitzTube
    region : (lb, ub) or None
        State box of the estimate (its rows are added to the state constraints).
    state_margins, input_margins : ndarray or None
        Margins of the state rows (stages ``0..N``; stage ``N`` repeats ``N-1``) and of the
        input rows (stages ``0..N-1``).
    terminal : TerminalDesign or None
        The designed terminal ingredients (None when the OCP has its own terminal set).
    tightened_ocp : OCP
        The OCP the controller solves: margins, region rows, terminal set and weight.
    """

    L: float
    mu: float
    lipschitz: Any
    lipschitz_method: str
    K: FloatArray | None
    norm: Any
    tube: Any
    region: tuple[FloatArray, FloatArray] | None
    state_margins: FloatArray | None
    input_margins: FloatArray | None
    terminal: TerminalDesign | None
    tightened_ocp: OCP


def _lipschitz_nonempty(
    tube: Any,
    L: float,
    mu: float,
    lipschitz_method: str,
    F: FloatArray,
    f: FloatArray,
    margins: FloatArray,
    first: int,
    what: str,
    box: tuple[FloatArray, FloatArray] | None,
    K: FloatArray | None,
    norm: Any,
    horizon: int,
) -> None:
    r"""Refuse a Lipschitz tube whose tightened sets are empty, saying why and what helps.

    The radii :math:`r_k = \mu (L^k - 1)/(L - 1)` grow geometrically for :math:`L > 1`, so
    the tightened sets :math:`\{F z \le f - \|F_j\|_* r_k\}` are nested and empty from
    some stage :math:`k^*` on: a real limitation of the bound (Limón Marruedo et al., CDC
    2002), not of the solver. The message gives :math:`k^*` (one Chebyshev LP per stage,
    :func:`robmpc.tubes.check_nonempty`), the tube at that stage, the largest horizon
    that works and the remedies that shrink :math:`L^k \mu`. ``first`` is the stage of
    ``margins[0]``.
    """
    try:
        check_nonempty(F, f, margins[first:], name=what)
        return
    except TighteningError as exc:
        detail = str(exc)
    stage = None
    for k in range(first, margins.shape[0]):
        try:
            check_nonempty(F, f, margins[k], name=what)
        except TighteningError as exc:
            stage, detail = k, str(exc).replace("at stage 0", f"at stage {k}")
            break
    N = horizon
    radii = tube.radii(N)
    k_bad = stage if stage is not None else first
    # state rows hold at stages 1..N, input rows at 0..N-1
    n_ok = k_bad - 1 if what == "state" else k_bad
    fixes = [
        f"a horizon N <= {n_ok}"
        if n_ok >= 1
        else "no horizon works (one step of the tube is already too large)",
        "a smaller disturbance set",
    ]
    if K is None:
        fixes.append(
            "a pre-stabilizing feedback (K='lqr', often with norm='lqr'): the closed-loop "
            "constant L_K can be < 1, and the tube then saturates at mu / (1 - L_K)"
        )
    if box is not None:
        fixes.append("a smaller region= (L is the largest Jacobian norm over region x U)")
    if isinstance(norm, str) and norm in ("2", "1", "inf") and box is not None:
        half = 0.5 * (box[1] - box[0])
        if float(np.max(half) / np.min(half)) > 10.0:
            fixes.append(
                f"a tube norm in scaled units, e.g. norm=np.diag(1 / h**2) with the region's "
                f"half-widths h = {np.array2string(half, precision=3)} (the {norm}-norm ball "
                "of the disturbance in the large-unit coordinate also covers the small ones)"
            )
    raise TighteningError(
        f"LipschitzTubeMPC: the tube outgrows the {what} constraints at stage {k_bad} of "
        f"N = {N}: with L = {L:.6g} ({lipschitz_method}) and mu = "
        f"{mu:.4g} the radius r_k = mu (L^k - 1)/(L - 1) is r_{k_bad} = "
        f"{radii[min(k_bad, radii.size - 1)]:.4g}, and the tightened {what} set is empty from "
        f"there on ({detail}). This is what the Lipschitz bound gives on this region, not a "
        "solver failure; what makes it smaller: " + "; ".join(fixes)
    )


def _gain(K: Any, ocp: OCP) -> FloatArray | None:
    if isinstance(K, str):
        if K != "lqr":
            raise OptionError(f"K must be 'lqr', an array (nu, nx) or None, got {K!r}")
        return np.asarray(ocp.K_terminal, dtype=float)
    if K is None:
        return None
    return as_matrix("K", K, (ocp.nu, ocp.nx))


def _lipschitz_value(L: Any) -> tuple[float, Any, str]:
    """A given ``L`` (number or estimate): value, the estimate (or None), provenance."""
    raw = getattr(L, "value", L)
    try:
        Lv = float(raw)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"L must be a positive number, got {L!r}") from exc
    if not (math.isfinite(Lv) and Lv > 0):
        raise ValidationError(
            f"L must be a positive finite Lipschitz constant, got {L!r}; estimate one "
            "with robmpc.tubes.lipschitz_constant or pass region="
        )
    return Lv, (L if hasattr(L, "method") else None), getattr(L, "method", "given by the user")


def design_lipschitz_tube(
    ocp: OCP,
    disturbance_set: Any,
    *,
    L: Any = None,
    region: tuple[ArrayLike, ArrayLike] | None = None,
    K: Any = None,
    norm: Any = "2",
    safety_factor: float = 1.0,
    terminal_cost: str = "auto",
    terminal_check: str = "sampled",
    rng: np.random.Generator | None = None,
) -> LipschitzTubeDesign:
    r"""The Lipschitz tube, its margins and terminal set for ``ocp`` under ``disturbance_set``.

    With :math:`\|w\| \le \mu` in the tube norm, the nominal prediction from :math:`z_0 = x`
    stays within :math:`r_k = \mu (L^k-1)/(L-1)` of every realization, so the state rows get
    the margins :math:`\|F_j\|_* r_k` and, with a pre-stabilizer, the input rows
    :math:`\|K^T G_j^T\|_* r_k` (docs/theory.md §1.2-1.4). Without a terminal set in ``ocp``
    the terminal ingredients are designed (:func:`robmpc.controllers.robust.design_terminal`):
    (T1) exact, (T2) sampled, (T3) :math:`\alpha - \alpha_v \ge L_V L^{N-1}\mu` checked by
    :func:`robmpc.tubes.lipschitz_terminal_condition`. The stage-``N`` state rows use the
    stage-``N-1`` margins (:math:`\Omega \subseteq \Phi_\alpha \subseteq X_{N-1}`).

    Parameters
    ----------
    ocp : OCP
        Nominal problem of a nonlinear model (``ocp.kind == "nonlinear"``; untightened sets;
        its terminal set, if any, is used as given and the terminal conditions are then not
        checked).
    disturbance_set : Polytope or (k, nw) vertices
        ``W``; ``mu`` is its bound in the tube norm (:func:`robmpc.tubes.disturbance_bound`,
        of ``E W``).
    L : float or LipschitzEstimate, optional
        Lipschitz constant (of the closed loop if ``K`` is given). Default: estimated over
        ``region`` by :func:`robmpc.tubes.lipschitz_constant`.
    region : (lb, ub), optional
        State box of the estimate. It is also added to the state constraints (with the tube
        margins) so that real trajectories stay where the constant holds.
    K : "lqr" or array (nu, nx), optional
        Pre-stabilizing gain (``u = v - K x``); ``"lqr"``: the LQR gain at the target.
    norm : {"2", "inf", "1", "lqr"} or array (nx, nx)
        Tube norm; ``"lqr"`` is the P-norm of the LQR cost-to-go (a good choice with ``K``).
    safety_factor : float
        Inflation of an estimated constant (>= 1).
    terminal_cost : {"auto", "scale", "check"}
        The cost-decrease half of (K1), sampled on the terminal level set
        (:class:`~robmpc.controllers.robust.TerminalDesign`). ``"check"``: the OCP's terminal
        weight as given; ``"scale"``: ``P_f`` multiplied by ``c = 1.1 c*`` when the sampled
        smallest factor ``c* > 1``; ``"auto"`` (default): ``"scale"`` for the default weight
        (the DARE weight at the target) and ``"check"`` for a user-given one.
    terminal_check : {"sampled", "interval"}
        ``"interval"``: the sampled invariance and cost decrease are in addition proved on
        the whole level set by interval arithmetic
        (:func:`robmpc.tubes.terminal.certify_terminal`).
    rng : numpy.random.Generator, optional
        For the sampled estimates (default: seed 0).

    Returns
    -------
    LipschitzTubeDesign

    Raises
    ------
    ValidationError
        Non-positive or non-finite ``L``; no ``L`` and no ``region``.
    TighteningError
        Empty tightened sets, or terminal conditions that cannot hold (the message gives the
        numbers).
    """
    check_nonlinear_ocp(ocp)
    nu, N = ocp.nu, ocp.horizon
    tc_mode = terminal_cost_mode(terminal_cost, ocp)
    t_check = terminal_check_mode(terminal_check)
    gen = rng if rng is not None else np.random.default_rng(0)
    Km = _gain(K, ocp)
    if isinstance(norm, str) and norm == "lqr":
        lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
        _, norm = riccati_terminal_weight(lin.A, lin.B, ocp.cost.Q, ocp.cost.R, ocp.cost.S)
    box = region_box(region, ocp.nx)
    if L is None:
        if box is None:
            raise ValidationError(
                "pass the Lipschitz constant L or a region=(lb, ub) to estimate it over"
            )
        if ocp.G is None or ocp.g is None:
            raise ValidationError("estimating L needs an input_set (the inputs' range)")
        Upoly = Polytope(ocp.G, ocp.g)
        u_lo = np.array([-Upoly.support(-e) for e in np.eye(nu)])
        u_hi = np.array([Upoly.support(e) for e in np.eye(nu)])
        est = lipschitz_constant(
            ocp.model, box[0], box[1], u_lo, u_hi,
            norm=norm, K=Km, rng=gen, safety_factor=safety_factor,
        )  # fmt: skip
        Lv, estimate, method = float(est.value), est, est.method
    else:
        Lv, estimate, method = _lipschitz_value(L)
    mu = float(disturbance_bound(disturbance_vertices(ocp.model, disturbance_set), norm))
    tube: Any = (
        LipschitzTube(Lv, mu, norm) if Km is None else PrestabilizedLipschitzTube(Lv, mu, Km, norm)
    )
    F, f = with_region_rows(ocp, box)
    mX = mU = None
    if F is not None and f is not None:
        mX = tube.state_margins(F, N)
        mX[N] = mX[N - 1]
        _lipschitz_nonempty(tube, Lv, mu, method, F, f, mX, 1, "state", box, Km, norm, N)
    if ocp.G is not None and ocp.g is not None:
        mU = tube.input_margins(ocp.G, N)
        _lipschitz_nonempty(tube, Lv, mu, method, ocp.G, ocp.g, mU, 0, "input", box, Km, norm, N)
    terminal: TerminalDesign | None = None
    terminal_set = ocp.terminal_set
    if terminal_set is None:
        fb = None if F is None or f is None or mX is None else f - mX[N - 1]
        gb = None if ocp.g is None else (ocp.g - mU[N - 1] if mU is not None else ocp.g)
        lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
        assert ocp.cost.P is not None
        T = terminal_coordinates(lin.A - lin.B @ ocp.K_terminal, np.asarray(ocp.cost.P))
        # L_V of V_f = ||T (x - r)||_inf in the tube norm: max_i ||T_i||_*
        L_V = float(np.max(dual_norm(T, norm)))
        need = L_V * Lv ** (N - 1) * mu
        terminal = design_terminal(
            "lipschitz", ocp, F, fb, ocp.G, gb, need, L_V, gen, terminal_cost=tc_mode
        )
        if t_check == "interval":
            terminal = certify_terminal_design(terminal, ocp)
        # (T3) through the tubes' check (raises TighteningError if it fails)
        lipschitz_terminal_condition(terminal.alpha, terminal.alpha_terminal, L_V, Lv, mu, N)
        terminal_set = terminal.terminal_set
    tight = tightened_ocp(ocp, region_state_set(box, F, f), mX, mU, terminal_set, terminal)
    return LipschitzTubeDesign(
        L=Lv,
        mu=mu,
        lipschitz=estimate,
        lipschitz_method=method,
        K=Km,
        norm=norm,
        tube=tube,
        region=box,
        state_margins=mX,
        input_margins=mU,
        terminal=terminal,
        tightened_ocp=tight,
    )


class LipschitzTubeMPC(TerminalDesignViews, SuccessiveLinearizationMPC):
    r"""Robust SL-MPC with Lipschitz-based tightening (Limón Marruedo, Álamo, Camacho 2002).

    Limón Marruedo, Álamo, Camacho, "Input-to-state stable MPC for constrained discrete-time
    nonlinear systems with bounded additive uncertainties", Proc. 41st IEEE CDC 2002
    (docs/theory.md §1.2-1.4). For :math:`x^+ = f(x,u) + w`, :math:`\|w\| \le \mu`, the nominal
    prediction from :math:`z_0 = x` stays within :math:`r_k = \mu (L^k-1)/(L-1)` of every
    realization, so the SL QP gets the margins (bounds only: the QP structure is unchanged)

    .. math::

        F_j z_k \le f_j - \|F_j\|_* r_k,\qquad
        G_j \bar u_k \le g_j - \|K^T G_j^T\|_* r_k \ \ \text{(with pre-stabilizer)},

    where, with a pre-stabilizing feedback ``u = v - K x`` (robmpc sign), :math:`L` is the
    closed-loop constant :math:`L_K` of :math:`f_K(z, v) = f(z, v - Kz)` and the inputs are
    tightened too; without one, the inputs are applied open loop and not tightened. The
    decision variables are the nominal inputs :math:`\bar u_k = v_k - K z_k` (so the QP is
    the same for both), the applied input is :math:`u = \bar u_0` (``z_0 = x``). The terminal
    ingredients (T1)-(T3) are those of :func:`design_lipschitz_tube`.

    The offline part is :func:`design_lipschitz_tube`; the controller is the nominal
    :class:`SuccessiveLinearizationMPC` of its ``tightened_ocp``.

    Parameters
    ----------
    ocp : OCP
        Nominal problem of a nonlinear model (``ocp.kind == "nonlinear"``; untightened sets).
    disturbance_set : Polytope or (k, nw) vertices, optional
        ``W`` (needed unless ``design`` is given).
    solver : str, optional
        Shortcut for ``options.solver``.
    design : LipschitzTubeDesign, optional
        A precomputed design (of this ``ocp``); then the design keywords below are not given.
    options : ControllerOptions, optional
    preset, on_failure : optional
        Shortcuts for the fields of ``options``.
    settings : SQPSettings, optional
    L, region, K, norm, safety_factor, terminal_cost, terminal_check, rng :
        Design keywords, see :func:`design_lipschitz_tube`.
    **solver_keywords
        Deprecated solver keywords (``warm_start``, ``eps_abs``, ...): use ``options=``.

    Attributes
    ----------
    design : LipschitzTubeDesign
    tube, L, mu, lipschitz, lipschitz_method, terminal, K :
        Those of :attr:`design`.
    nominal_ocp : OCP
        The untightened OCP (``ocp`` is the tightened one).

    Raises
    ------
    ValidationError
        Non-positive or non-finite ``L``; no ``L`` and no ``region``; ``design`` together
        with design keywords.
    TighteningError
        Empty tightened sets, or terminal conditions that cannot hold (the message gives the
        numbers).
    """

    def __init__(
        self,
        ocp: OCP,
        disturbance_set: Any = None,
        solver: str | None = None,
        *,
        design: LipschitzTubeDesign | None = None,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        settings: SQPSettings | None = None,
        L: Any = None,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        K: Any = None,
        norm: Any = "2",
        safety_factor: float = 1.0,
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
            design = design_lipschitz_tube(
                ocp, disturbance_set, L=L, region=region, K=K, norm=norm,
                safety_factor=safety_factor, terminal_cost=terminal_cost,
                terminal_check=terminal_check, rng=rng,
            )  # fmt: skip
        else:
            check_design_type(design, LipschitzTubeDesign)
            check_no_design_keywords(
                type(self).__name__,
                {
                    "L": L is not None, "region": region is not None, "K": K is not None,
                    "norm": not (isinstance(norm, str) and norm == "2"),
                    "safety_factor": safety_factor != 1.0, "terminal_cost": terminal_cost != "auto",
                    "terminal_check": terminal_check != "sampled", "rng": rng is not None,
                },
            )  # fmt: skip
        self.design = design
        super().__init__(design.tightened_ocp, settings=settings, **parent_keywords(opts))
        self.nominal_ocp = ocp

    @property
    def tube(self) -> Any:
        """The Lipschitz tube (of :attr:`design`)."""
        return self.design.tube

    @property
    def L(self) -> float:
        """The Lipschitz constant used."""
        return self.design.L

    @property
    def mu(self) -> float:
        """The disturbance bound in the tube norm."""
        return self.design.mu

    @property
    def lipschitz(self) -> Any:
        """The LipschitzEstimate behind :attr:`L` (None for a plain number)."""
        return self.design.lipschitz

    @property
    def lipschitz_method(self) -> str:
        """Provenance of :attr:`L`."""
        return self.design.lipschitz_method

    @property
    def K(self) -> FloatArray | None:  # type: ignore[override]
        """The pre-stabilizing gain (None: open loop)."""
        return self.design.K
