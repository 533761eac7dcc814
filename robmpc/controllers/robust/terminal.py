r"""Polytopic terminal ingredients of the robust SL-MPCs and the checks that close them.

:func:`design_terminal` searches the largest level of :math:`V_f(x) = \|T (x - r)\|_\infty`
at which the terminal conditions of the Lipschitz tube, (T1)-(T3) (docs/theory.md §1.2), or of
the contraction tube, (K1)-(K3) (docs/theory.md §1.5), hold; the linear conditions are exact
(support functions), the invariance and the (K1) cost decrease are sampled.
:func:`certify_terminal_design` proves the sampled ones by interval arithmetic
(:func:`robmpc.tubes.terminal.certify_terminal`). The result is a frozen
:class:`TerminalDesign`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from robmpc.cost import QuadraticCost, riccati_terminal_weight
from robmpc.exceptions import ModelError, OptionError, TighteningError, ValidationError
from robmpc.interval import IntervalError
from robmpc.sets import Polytope
from robmpc.tubes.terminal import certify_terminal

if TYPE_CHECKING:
    from robmpc.ocp import OCP

FloatArray = NDArray[np.float64]

__all__ = [
    "TERMINAL_BOXES",
    "TerminalDesign",
    "certify_terminal_design",
    "design_terminal",
    "terminal_check_mode",
    "terminal_coordinates",
    "terminal_cost_mode",
]


@dataclass(frozen=True, eq=False)
class TerminalDesign:
    r"""Polytopic terminal ingredients of a robust SL-MPC and the checks that close them.

    The terminal function is the polyhedral norm :math:`V_f(x) = \|T (x - r)\|_\infty` around
    the target :math:`r` with terminal law :math:`\kappa_f(x) = s - K_f (x - r)` (LQR at the
    target), so every level set is a polytope (the QP stays a QP). ``T`` is chosen among
    :math:`P_{LQR}^{1/2}` and the (real) eigenvector coordinates of :math:`A - B K_f`, the one
    with the smallest :math:`\|T (A - BK_f) T^{-1}\|_\infty`.

    The terminal *cost* is the OCP's :math:`\|x - r\|_{P_f}^2`. Its half of (K1) (docs/theory.md
    §1.5), the cost decrease

    .. math::

        \Delta(z) = \|f(z, \kappa_f(z)) - r\|_{P_f}^2 - \|z - r\|_{P_f}^2
        + \ell(z, \kappa_f(z)) \le 0 ,\qquad
        \ell(z, u) = \|z - r\|_Q^2 + \|u - s\|_R^2 + 2 (z - r)^T S (u - s),

    is checked on the same points as the sampled invariance (the grid and the uniform points
    of the chosen level set: :math:`X_f` for the contraction tube, :math:`\Phi_\alpha
    \supseteq X_f` for the Lipschitz tube), up to the rounding tolerance
    :math:`\epsilon = c\,(10^{-12} \max_i \|z_i - r\|_{P}^2 + 2 \|f(r, s) - r\|_{P}^2)`.
    With :math:`P_f = c P` and :math:`\delta_i = \|z_i^+ - r\|_P^2 - \|z_i - r\|_P^2`, it
    holds at every sample iff :math:`c \ge c^\ast = \max_i \ell_i / (\epsilon_1 - \delta_i)`
    (with :math:`\epsilon_1 = \epsilon / c`; no :math:`c` works if some sample with
    :math:`\ell_i > 0` has :math:`\delta_i \ge \epsilon_1`). ``terminal_cost="scale"`` keeps
    :math:`P` if :math:`c^\ast \le 1` and otherwise uses :math:`c = 1.1\,c^\ast` (10 % room for
    points between the samples); ``"check"`` requires :math:`c^\ast \le 1`. The level is the
    largest one of the search grid at which (K1) (both halves) and (K3) (or (T2)/(T3)) hold.

    Attributes
    ----------
    kind : {"lipschitz", "contraction"}
        Which conditions were checked: (T1)-(T3) of Limón Marruedo et al. (docs/theory.md §1.2) or
        (K1)-(K3) of Köhler et al. (docs/theory.md §1.5).
    T : ndarray (nx, nx)
    alpha : float
        Level of :math:`\Phi_\alpha = \{V_f \le \alpha\}` (Lipschitz) / of :math:`X_f`
        (contraction).
    alpha_terminal : float
        Level of the terminal constraint set :math:`X_f = \{V_f \le \alpha_f\}` imposed on
        :math:`z_N` (:math:`\Omega = \{V_f \le \alpha_v\}` for the Lipschitz tube).
    beta : float
        Sampled :math:`\sup_{x \in \Phi_\alpha} V_f(f(x, \kappa_f(x)))`.
    required_margin : float
        Lipschitz: :math:`L_V L^{N-1} \mu` of (T3); contraction: :math:`c\,\rho^N \bar w`
        of (K3).
    alpha_max : float
        Largest level allowed by the (linear, exactly checked) constraint conditions (T1)/(K2).
    terminal_set : Polytope
    K : ndarray (nu, nx)
        Terminal gain :math:`K_f`.
    n_samples : int
        Points used for the sampled invariance check (T2)/(K1, K3) and the cost decrease.
    method : str
    is_estimate : bool
        True: the invariance and cost-decrease checks are sampled, not certified.
    terminal_weight : ndarray (nx, nx)
        :math:`P_f = c P` actually used as terminal cost (the controller's ``ocp.cost.P``).
    cost_scale : float
        :math:`c` (1.0: the OCP's terminal weight unchanged).
    cost_scale_required : float
        Sampled :math:`c^\ast` (:math:`\le 1`: the OCP's weight already decreases).
    cost_decrease_margin : float
        :math:`\max_i \Delta(z_i)` with :math:`P_f` (must be :math:`\le` the tolerance).
    cost_decrease_ratio : float
        :math:`\max_i \Delta(z_i) / \ell_i` over the samples with :math:`\ell_i > 0`
        (``-0.1`` or less after scaling: the decrease beats the stage cost by 10 %).
    cost_decrease_tolerance : float
        :math:`\epsilon`.
    cost_decrease_point : ndarray (nx,)
        The sample attaining :math:`\max_i \Delta(z_i) / \ell_i`.
    cost_decrease_checked_on : str
        Which points (``"sampled: ..."``, or ``"certified: ..."`` with
        ``terminal_check="interval"``).
    terminal_cost_mode : {"scale", "check"}
    certificate : TerminalCertificate or None
        With ``terminal_check="interval"``: the interval-arithmetic proof of the invariance and
        of the cost decrease on the level set (:func:`robmpc.tubes.terminal.certify_terminal`);
        then ``is_estimate`` is False.
    """

    kind: str
    T: FloatArray
    alpha: float
    alpha_terminal: float
    beta: float
    required_margin: float
    alpha_max: float
    terminal_set: Any
    K: FloatArray
    n_samples: int
    method: str
    is_estimate: bool = True
    terminal_weight: FloatArray | None = None
    cost_scale: float = 1.0
    cost_scale_required: float = math.nan
    cost_decrease_margin: float = math.nan
    cost_decrease_ratio: float = math.nan
    cost_decrease_tolerance: float = math.nan
    cost_decrease_point: FloatArray | None = None
    cost_decrease_checked_on: str = ""
    terminal_cost_mode: str = "check"
    certificate: Any = None


_K1_SCALE_ROOM = 1.1  # c = 1.1 c* when the terminal weight has to be scaled
_K1_SCALE_MAX = 1e6  # larger factors count as "cannot hold" (the level is reduced instead)


def terminal_coordinates(A_K: FloatArray, P: FloatArray) -> FloatArray:
    r"""Coordinates ``T`` of :math:`V_f = \|T (x - r)\|_\infty` for the closed loop ``A_K``.

    Among :math:`P^{1/2}` and the inverse of the (real, well-conditioned) eigenvector matrix
    of ``A_K``, the one with the smallest :math:`\|T A_K T^{-1}\|_\infty`, scaled to
    :math:`\max |T_{ij}| = 1`.
    """
    lam, V = np.linalg.eigh(0.5 * (P + P.T))
    cands = [(V * np.sqrt(lam)) @ V.T]
    ev, W = np.linalg.eig(A_K)
    if np.all(np.abs(ev.imag) < 1e-12) and np.linalg.cond(W.real) < 1e8:
        cands.append(np.linalg.inv(W.real))
    best = min(
        cands,
        key=lambda T: float(np.max(np.sum(np.abs(T @ A_K @ np.linalg.inv(T)), axis=1))),
    )
    return np.asarray(best / np.max(np.abs(best)), dtype=float)


def _box_support(T: FloatArray, C: FloatArray) -> FloatArray:
    """Support of the unit box ``{e : ||T e||_inf <= 1}`` in the rows ``C``: ``||T^{-T} c||_1``."""
    if C.shape[0] == 0:
        return np.zeros(0)
    return np.sum(np.abs(np.linalg.solve(T.T, C.T)), axis=0)


def _alpha_limit(
    T: FloatArray,
    xr: FloatArray,
    ur: FloatArray,
    K: FloatArray,
    F: FloatArray | None,
    fb: FloatArray | None,
    G: FloatArray | None,
    gb: FloatArray | None,
) -> float:
    """Largest ``alpha`` with ``{||T(x-r)||_inf <= alpha}`` in ``F x <= fb``, ``G k_f <= gb``."""
    lim = math.inf
    if F is not None and fb is not None and F.shape[0]:
        slack = fb - F @ xr
        sup = _box_support(T, F)
        lim = min(lim, float(np.min(np.where(sup > 0, slack / np.maximum(sup, 1e-300), np.inf))))
        if np.any(slack < 0):
            lim = -1.0
    if G is not None and gb is not None and G.shape[0]:
        slack = gb - G @ ur
        sup = _box_support(T, G @ K)
        lim = min(lim, float(np.min(np.where(sup > 0, slack / np.maximum(sup, 1e-300), np.inf))))
        if np.any(slack < 0):
            lim = -1.0
    return lim


@dataclass
class _LevelSamples:
    """Per-level results of the sampled terminal checks (see :func:`_sampled_levels`)."""

    beta: FloatArray  # max V_f(z+) (invariance)
    c_req: FloatArray  # smallest P_f scale with the sampled cost decrease (inf: none)
    points: list[FloatArray | None]  # the samples z of each level
    delta: list[FloatArray | None]  # ||z+ - r||_P^2 - ||z - r||_P^2
    stage: list[FloatArray | None]  # l(z, k_f(z))
    tol1: FloatArray  # rounding tolerance per unit of c
    n_points: int


def _sampled_levels(
    model: Any,
    T: FloatArray,
    xr: FloatArray,
    ur: FloatArray,
    K: FloatArray,
    alphas: FloatArray,
    rng: np.random.Generator,
    n_random: int,
    cost: QuadraticCost,
) -> _LevelSamples:
    r"""Invariance ``beta(alpha) = max V_f(f(x, kappa_f(x)))`` and the (K1) cost decrease.

    The samples of each ``Phi_alpha`` are ``r + alpha T^{-1} y`` for a grid of the unit box
    (``41, 21, 9, 5`` points per dimension for ``nx = 1, 2, 3, >3``, centre included) and
    ``n_random`` uniform points; ``c_req`` is :math:`c^\ast` of :class:`TerminalDesign`.
    """
    nx = T.shape[0]
    per = {1: 41, 2: 21, 3: 9}.get(nx, 5)
    axes = [np.linspace(-1.0, 1.0, per)] * nx
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, nx)
    Y = np.vstack([grid, rng.uniform(-1.0, 1.0, (n_random, nx))])
    Tinv = np.linalg.inv(T)
    assert cost.P is not None
    P = np.asarray(cost.P, dtype=float)
    Q, R = np.asarray(cost.Q, dtype=float), np.asarray(cost.R, dtype=float)
    S = None if cost.S is None else np.asarray(cost.S, dtype=float)
    try:
        e_eq = np.asarray(model.step(xr, ur), dtype=float) - xr
        floor = float(e_eq @ P @ e_eq) if np.all(np.isfinite(e_eq)) else math.inf
    except ModelError:
        floor = math.inf
    out = _LevelSamples(
        beta=np.empty(alphas.size),
        c_req=np.full(alphas.size, math.inf),
        points=[],
        delta=[],
        stage=[],
        tol1=np.full(alphas.size, math.inf),
        n_points=int(Y.shape[0]),
    )
    for i, a in enumerate(alphas):
        X = xr + (a * Y) @ Tinv.T
        U = ur - (X - xr) @ K.T
        try:
            Xn = np.asarray(model.step(X, U), dtype=float)
        except ModelError:
            out.beta[i] = math.inf
            out.points.append(None)
            out.delta.append(None)
            out.stage.append(None)
            continue
        out.beta[i] = float(np.max(np.abs((Xn - xr) @ T.T)))
        E, En, Du = X - xr, Xn - xr, U - ur
        v0 = np.einsum("ki,ij,kj->k", E, P, E)
        dV = np.einsum("ki,ij,kj->k", En, P, En) - v0
        ell = np.einsum("ki,ij,kj->k", E, Q, E) + np.einsum("ki,ij,kj->k", Du, R, Du)
        if S is not None:
            ell = ell + 2.0 * np.einsum("ki,ij,kj->k", E, S, Du)
        tol1 = 1e-12 * float(np.max(v0)) + 2.0 * floor
        a_i = dV - tol1  # need c a_i + l_i <= 0
        neg = a_i < 0
        if np.all(np.isfinite(dV)) and not np.any(~neg & ((ell > 0) | (a_i > 0))):
            out.c_req[i] = float(np.max(np.where(neg, ell / np.where(neg, -a_i, 1.0), 0.0)))
        out.tol1[i] = tol1
        out.points.append(X)
        out.delta.append(dV)
        out.stage.append(ell)
    return out


def _terminal_polytope(T: FloatArray, xr: FloatArray, level: float) -> Any:
    H = np.vstack([T, -T])
    h = np.concatenate([level + T @ xr, level - T @ xr])
    return Polytope(H, h)


def terminal_cost_mode(mode: Any, ocp: OCP) -> str:
    """Resolve ``terminal_cost``: ``"auto"`` -> ``"scale"`` for the default weight, else check.

    The default weight is the one :class:`OCP` fills in for ``cost.P=None``: the DARE
    solution of the linearization at the terminal reference (recomputed and compared exactly;
    a user-given ``P`` equal to it bit for bit is treated as the default).
    """
    if mode not in ("auto", "scale", "check"):
        raise OptionError(f"terminal_cost must be 'auto', 'scale' or 'check', got {mode!r}")
    if mode != "auto":
        return str(mode)
    lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
    try:
        _, P_dare = riccati_terminal_weight(lin.A, lin.B, ocp.cost.Q, ocp.cost.R, ocp.cost.S)
    except ValidationError:
        return "check"
    return "scale" if np.array_equal(np.asarray(ocp.cost.P), P_dare) else "check"


def _k1_ok(c_req: float, mode: str) -> bool:
    return c_req <= 1.0 or (mode == "scale" and c_req * _K1_SCALE_ROOM <= _K1_SCALE_MAX)


TERMINAL_BOXES = 4096  # sub-box budget of terminal_check="interval"


def terminal_check_mode(mode: Any) -> str:
    """Check ``terminal_check`` (``"sampled"`` or ``"interval"``)."""
    if mode not in ("sampled", "interval"):
        raise OptionError(f"terminal_check must be 'sampled' or 'interval', got {mode!r}")
    return str(mode)


def certify_terminal_design(
    design: TerminalDesign, ocp: OCP, interval_f: Any = None
) -> TerminalDesign:
    """``design`` with its invariance and cost decrease proved (``terminal_check="interval"``).

    Raises :class:`TighteningError` when the proof fails within the sub-box budget.
    """
    cost = ocp.cost
    P_f = design.terminal_weight if design.terminal_weight is not None else cost.P
    assert P_f is not None
    required = (
        design.alpha_terminal
        if design.kind == "lipschitz"
        else design.alpha - design.required_margin
    )
    try:
        cert = certify_terminal(
            ocp.model,
            design.T,
            ocp.state_reference[-1],
            ocp.input_reference[-1],
            design.K,
            design.alpha,
            required,
            P_f,
            cost.Q,
            cost.R,
            cost.S,
            tolerance=design.cost_decrease_tolerance,
            max_boxes=TERMINAL_BOXES,
            interval_f=interval_f,
        )
    except IntervalError as exc:
        raise TighteningError(f"terminal_check='interval': {exc}") from exc
    if not cert.certified:
        which = []
        if not cert.invariance_holds:
            which.append(
                f"invariance (bound {cert.beta_bound:.6g} > required {cert.beta_required:.6g};"
                f" sampled {design.beta:.6g})"
            )
        if not cert.cost_decrease_holds:
            which.append(
                f"the (K1) cost decrease (bound {cert.cost_decrease_bound:.4g} > tolerance "
                f"{cert.tolerance:.3g})"
            )
        raise TighteningError(
            f"terminal_check='interval': {' and '.join(which)} not proved on the terminal "
            f"level set (level {design.alpha:.6g}) within {TERMINAL_BOXES} sub-boxes; the "
            "sampled design may hold with too little room to certify: use a smaller region or "
            "disturbance bound, or terminal_check='sampled' (or call "
            "robmpc.tubes.terminal.certify_terminal with a larger max_boxes)"
        )
    label = "(T1)-(T3)" if design.kind == "lipschitz" else "(K1)-(K3)"
    return replace(
        design,
        is_estimate=False,
        certificate=cert,
        cost_decrease_checked_on=cert.method,
        method=(
            f"V_f = ||T (x - r)||_inf; linear conditions exact (support functions), invariance "
            f"and (K1) cost decrease certified by interval arithmetic ({label}; sup V_f(f) <= "
            f"{cert.beta_bound:.6g} <= {cert.beta_required:.6g}, sup of the decrease <= "
            f"{cert.cost_decrease_bound:.3g}); terminal weight scaled by "
            f"{design.cost_scale:.4g} ({design.terminal_cost_mode})"
        ),
    )


def design_terminal(
    kind: str,
    ocp: OCP,
    F: FloatArray | None,
    fb: FloatArray | None,
    G: FloatArray | None,
    gb: FloatArray | None,
    required: float,
    L_V_or_c: float,
    rng: np.random.Generator | None,
    n_random: int = 2000,
    terminal_cost: str = "check",
) -> TerminalDesign:
    r"""Search the largest terminal level satisfying (T1)-(T3) or (K1)-(K3) (see TerminalDesign).

    Both kinds also need the cost decrease of (K1) on the sampled level set;
    ``terminal_cost`` (``"scale"`` or ``"check"``, resolved by :func:`terminal_cost_mode`)
    says whether the OCP's terminal weight may be scaled up to get it.
    """
    model = ocp.model
    xr = ocp.state_reference[-1]
    ur = ocp.input_reference[-1]
    lin = model.linearize(xr, ur)
    K = ocp.K_terminal
    assert ocp.cost.P is not None
    T = terminal_coordinates(lin.A - lin.B @ K, np.asarray(ocp.cost.P))
    a_max = _alpha_limit(T, xr, ur, K, F, fb, G, gb)
    label = "(T1)-(T3)" if kind == "lipschitz" else "(K1)-(K3)"
    if not a_max > 0:
        raise TighteningError(
            f"terminal conditions {label} cannot hold: the target {np.round(xr, 6)} (input "
            f"{np.round(ur, 6)}) violates the tightened constraints at the end of the horizon "
            "(no terminal set around it fits); reduce the disturbance bound or the horizon, or "
            "use a tube with feedback"
        )
    if not math.isfinite(a_max):
        a_max = 1.0
    gen = rng if rng is not None else np.random.default_rng(0)
    alphas = a_max * np.linspace(1.0, 0.01, 100)
    lev = _sampled_levels(model, T, xr, ur, K, alphas, gen, n_random, ocp.cost)
    betas, n_pts = lev.beta, lev.n_points
    best: tuple[int, float, float, float] | None = None
    invariant: list[int] = []  # levels where invariance and (K3)/(T3) hold
    for i, (a, b) in enumerate(zip(alphas, betas)):
        if kind == "lipschitz":
            a_v = a - required * (1.0 + 1e-9) - 1e-15  # (T3), largest Omega (rounding-safe)
            if a_v > 0 and b <= a_v:  # (T2)
                invariant.append(i)
                if _k1_ok(lev.c_req[i], terminal_cost) and (best is None or a_v > best[2]):
                    best = (i, float(a), float(a_v), float(b))
        else:
            if b + required <= a:  # (K1) invariance and (K3) robustness margin
                invariant.append(i)
                if _k1_ok(lev.c_req[i], terminal_cost):
                    best = (i, float(a), float(a), float(b))
                    break
    if best is None and invariant:
        j = invariant[-1]  # the smallest invariant level: the easiest for the decrease
        X, dV, ell = lev.points[j], lev.delta[j], lev.stage[j]
        assert X is not None and dV is not None and ell is not None
        w = int(np.argmax(dV + ell - lev.tol1[j]))
        cr = lev.c_req[j]
        how = (
            "no scaling of P_f helps: the P_f-norm itself does not decrease there; shrink "
            "the region/terminal set or choose P_f with A_K^T P_f A_K < P_f"
            if not math.isfinite(cr)
            else (
                f"it holds with P_f scaled by c >= {cr:.4g}: pass terminal_cost='scale' (uses "
                f"{_K1_SCALE_ROOM:g} c*) or a terminal weight at least {cr:.4g} x the given one"
                if terminal_cost == "check"
                else f"the factor needed, {cr:.4g}, exceeds {_K1_SCALE_MAX:g}"
            )
        )
        raise TighteningError(
            f"terminal condition (K1) cannot hold: the cost decrease ||f(z, k_f(z)) - r||^2_Pf "
            f"- ||z - r||^2_Pf + l(z, k_f(z)) <= 0 fails on the sampled terminal set at every "
            f"level where invariance holds (alpha down to {alphas[j]:.4g}); worst sample z = "
            f"{np.array2string(X[w], precision=6)}: value {dV[w] + ell[w]:.4g} (stage cost "
            f"{ell[w]:.4g}); {how}"
        )
    if best is None:
        i = int(np.argmin(betas / alphas))
        what = "alpha - L_V L^(N-1) mu" if kind == "lipschitz" else "alpha - c rho^N w_bar"
        raise TighteningError(
            f"terminal conditions {label} cannot hold: over the admissible terminal levels "
            f"alpha <= {a_max:.4g} (from the tightened constraints) the sampled "
            f"V_f(f(x, kappa_f(x))) reaches at best beta = {betas[i]:.4g} at alpha = "
            f"{alphas[i]:.4g}, but {what} "
            f"needs a margin of {required:.4g}. The tube grows too fast for a terminal set "
            "to close recursive feasibility: shorten the horizon, reduce the disturbance bound "
            "or use a tube with feedback/contraction."
        )
    i, a, a_t, b = best
    cr = float(lev.c_req[i])
    c = 1.0 if cr <= 1.0 else _K1_SCALE_ROOM * cr
    X, dV, ell = lev.points[i], lev.delta[i], lev.stage[i]
    assert X is not None and dV is not None and ell is not None
    dec = c * dV + ell
    pos = ell > 0
    ratio = np.where(pos, dec / np.where(pos, ell, 1.0), -np.inf)
    w = int(np.argmax(ratio))
    Pf = c * np.asarray(ocp.cost.P, dtype=float)
    where = "X_f" if kind == "contraction" else "Phi_alpha (contains X_f = Omega)"
    checked_on = (
        f"sampled: {n_pts} points of {where} at level {a:.4g} (grid of the unit box and "
        f"{n_random} uniform points), no certificate between them"
    )
    method = (
        f"V_f = ||T (x - r)||_inf; linear conditions exact (support functions), invariance "
        f"and (K1) cost decrease sampled at {n_pts} points per level ({label}); margin "
        f"constant {L_V_or_c:.4g}; terminal weight scaled by {c:.4g} ({terminal_cost})"
    )
    return TerminalDesign(
        kind=kind,
        T=T,
        alpha=a,
        alpha_terminal=a_t,
        beta=b,
        required_margin=float(required),
        alpha_max=float(a_max),
        terminal_set=_terminal_polytope(T, xr, a_t),
        K=np.asarray(K, dtype=float),
        n_samples=n_pts,
        method=method,
        terminal_weight=Pf,
        cost_scale=float(c),
        cost_scale_required=cr,
        cost_decrease_margin=float(np.max(dec)),
        cost_decrease_ratio=float(ratio[w]),
        cost_decrease_tolerance=float(c * lev.tol1[i]),
        cost_decrease_point=np.array(X[w]),
        cost_decrease_checked_on=checked_on,
        terminal_cost_mode=terminal_cost,
    )
