r"""Certified terminal conditions: invariance and cost decrease by interval arithmetic.

For a nonlinear model :math:`x^+ = F(x, u)`, a target :math:`(r, s)`, a terminal law
:math:`\kappa_f(x) = s - K (x - r)` and the polytopic level set

.. math::

    \Phi = \{x : \|T (x - r)\|_\infty \le \alpha\}
         = \{r + M e : e \in [-1, 1]^{n_x}\},\qquad M = \alpha T^{-1},

:func:`certify_terminal` proves (or fails to prove) the two halves of the terminal conditions
that the robust SL-MPC designs of :mod:`robmpc.controllers.robust` check on samples:

* **invariance** (T2 / K1): :math:`\sup_{x \in \Phi} \|T (F(x, \kappa_f(x)) - r)\|_\infty \le
  \beta_{req}`;
* **cost decrease** (K1): :math:`\Delta(x) = \|F(x, \kappa_f(x)) - r\|_{P_f}^2 - \|x - r\|_{P_f}^2
  + \ell(x, \kappa_f(x)) \le \epsilon` on :math:`\Phi`, with the stage cost
  :math:`\ell(x, u) = \|x - r\|_Q^2 + \|u - s\|_R^2 + 2 (x - r)^T S (u - s)` and a rounding
  tolerance :math:`\epsilon \ge 0`.

Method
------
Work in the coordinates :math:`e` of the unit box, :math:`G(e) = F(r + Me, s - KMe)`. The box
is covered by sub-boxes :math:`B = e_c + [-w, w]`; on each, :mod:`robmpc.interval` encloses
the value and Jacobian of :math:`G` at the centre (a thin box around :math:`e_c`) and the
Jacobian :math:`J_B` and Hessians :math:`\nabla^2 G_i` over the whole sub-box (interval jets
through the model's exact RK4 map). Then, with :math:`\delta = e - e_c`:

* invariance, by the mean-value form: :math:`T(G(e) - r) \in T(G(e_c) - r) + T J_B
  [-w, w]`;
* cost decrease, with :math:`\Delta(e) = \|G(e) - r\|_{P_f}^2 + e^T W e`,
  :math:`W = M^T (Q - P_f + K^T R K - S K - K^T S^T) M`, by Taylor's theorem with the
  Lagrange remainder: :math:`\Delta(e) = \Delta(e_c) + g^T \delta + \tfrac12 \delta^T
  \nabla^2 \Delta(\xi) \delta` with :math:`g = \nabla \Delta(e_c)` and
  :math:`\nabla^2\Delta(\xi) \in \mathcal H_B = 2 [J_B^T P_f J_B + \sum_i (P_f (G_B - r))_i
  \nabla^2 G_i] + 2W` (an interval matrix). With :math:`\mu \ge \lambda_{\max}(H)` for all
  :math:`H \in \mathcal H_B` (centre eigenvalue plus the spectral norm of the radius,
  :math:`\lambda_{\max}(H_c) + \|R_B\|_2`),

  .. math::

      \Delta(e) \le \Delta(e_c) + \sum_j |g_j| w_j + \tfrac12 \max(\mu, 0) \|w\|^2,
      \qquad\text{and, if } \mu < 0,\qquad
      \Delta(e) \le \Delta(e_c) + \frac{\|g\|^2}{2 |\mu|}.

  The second bound is what proves the decrease at the target itself, where
  :math:`\Delta(0) = 0` and a first-order enclosure can never be negative: it needs
  :math:`\nabla^2 \Delta \prec 0` on the sub-box around :math:`e = 0`, which is the strict
  decrease of the linearization (the usual local condition) plus room for the curvature.

Sub-boxes whose bounds fail are bisected along their widest side (breadth first, all
sub-boxes of a generation in one vectorized jet evaluation) until every bound holds
(certified) or ``max_boxes`` is reached (not certified; the worst sub-box is reported).

The results are rigorous in floating point except for two float computations with explicit
safety terms: the symmetric eigenvalue :math:`\lambda_{\max}(H_c)` (padded by
:math:`10^{-12}\|H_c\|`) and the image of the unit box (padded by :math:`10^{-13}\,n_x
\operatorname{cond}(T)` to cover the rounding of :math:`M = \alpha T^{-1}`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_matrix, as_square, as_vector
from robmpc.exceptions import ValidationError
from robmpc.interval import Interval, discrete_map_jet
from robmpc.tubes.base import FloatArray, _check_positive

__all__ = ["TerminalCertificate", "certify_terminal"]


@dataclass(frozen=True, eq=False)
class TerminalCertificate:
    r"""Result of :func:`certify_terminal`.

    Attributes
    ----------
    certified : bool
        Both conditions proved on the whole level set.
    invariance_holds, cost_decrease_holds : bool
    beta_bound : float
        Certified upper bound of :math:`\sup_\Phi \|T(F(x, \kappa_f(x)) - r)\|_\infty` (over
        the final cover; ``inf`` if a sub-box could not be evaluated).
    beta_required : float
    cost_decrease_bound : float
        Certified upper bound of :math:`\sup_\Phi \Delta` (may be slightly above 0 by rounding
        at the target; compare with ``tolerance``).
    tolerance : float
        :math:`\epsilon`.
    n_boxes : int
        Sub-boxes in the final cover.
    n_evaluated : int
        Sub-boxes evaluated in total (the work done).
    worst_box : ndarray (2, nx)
        Lower and upper corner (in the unit-box coordinates ``e``) of a sub-box that failed
        at the last generation (``None`` when certified).
    method : str
    """

    certified: bool
    invariance_holds: bool
    cost_decrease_holds: bool
    beta_bound: float
    beta_required: float
    cost_decrease_bound: float
    tolerance: float
    n_boxes: int
    n_evaluated: int
    worst_box: FloatArray | None
    method: str


def certify_terminal(
    model: Any,
    T: ArrayLike,
    x_ref: ArrayLike,
    u_ref: ArrayLike,
    K: ArrayLike,
    level: float,
    beta_required: float,
    P_f: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    S: ArrayLike | None = None,
    *,
    tolerance: float = 0.0,
    max_boxes: int = 4096,
    interval_f: Any = None,
) -> TerminalCertificate:
    r"""Prove terminal invariance and the (K1) cost decrease on a polytopic level set.

    See the module docstring for the conditions and the method.

    Parameters
    ----------
    model : NonlinearModel or LinearModel
        Its discrete map is evaluated on interval jets (:func:`robmpc.interval.discrete_map_jet`).
    T : array_like (nx, nx)
        Invertible; :math:`V_f(x) = \|T(x - r)\|_\infty`.
    x_ref, u_ref : array_like
        Target :math:`(r, s)` (an equilibrium up to rounding).
    K : array_like (nu, nx)
        Terminal gain: :math:`\kappa_f(x) = s - K(x - r)`.
    level : float
        :math:`\alpha > 0` of :math:`\Phi`.
    beta_required : float
        Bound the invariance must meet (e.g. :math:`\alpha - c\rho^N\bar w` or
        :math:`\alpha_v`).
    P_f, Q, R : array_like
        Terminal weight and stage weights; ``S`` the optional cross weight (nx, nu).
    tolerance : float
        :math:`\epsilon \ge 0` for the cost decrease (rounding at the target).
    max_boxes : int
        Budget of sub-box evaluations.
    interval_f : callable, optional
        Interval-safe version of the model function (see
        :func:`robmpc.interval.discrete_map_jet`).

    Returns
    -------
    TerminalCertificate

    Raises
    ------
    IntervalError
        If the model cannot be evaluated on intervals.
    ValidationError, DimensionError
        On bad arguments.
    """
    nx, nu = int(model.nx), int(model.nu)
    Tm = as_square("T", T, nx)
    r = as_vector("x_ref", x_ref, nx)
    s = as_vector("u_ref", u_ref, nu)
    Km = as_matrix("K", K, (nu, nx))
    Pf = as_square("P_f", P_f, nx)
    Qm = as_square("Q", Q, nx)
    Rm = as_square("R", R, nu)
    Sm = None if S is None else as_matrix("S", S, (nx, nu))
    level = _check_positive("level", level, strict=True)
    beta_required = _check_positive("beta_required", beta_required, strict=False)
    tolerance = _check_positive("tolerance", tolerance, strict=False)
    if isinstance(max_boxes, bool) or not (
        isinstance(max_boxes, (int, np.integer)) and max_boxes >= 1
    ):
        raise ValidationError(f"max_boxes must be a positive integer, got {max_boxes!r}")
    cond = float(np.linalg.cond(Tm))
    if not math.isfinite(cond) or cond > 1e12:
        raise ValidationError(f"T must be well-conditioned and invertible (cond {cond:.3g})")
    M = level * np.linalg.inv(Tm)
    KM = Km @ M
    pad = 1.0 + 1e-13 * nx * max(cond, 1.0)
    W = Qm - Pf + Km.T @ Rm @ Km
    if Sm is not None:
        W = W - Sm @ Km - Km.T @ Sm.T
    W = M.T @ W @ M
    W = 0.5 * (W + W.T)

    def x_of(e_lo: FloatArray, e_hi: FloatArray) -> tuple[Any, Any]:
        """Enclosures of x = r + M e and u = s - K M e over boxes of e."""
        E = Interval(e_lo, e_hi)
        return E @ M.T + r, s - E @ KM.T

    def jet_of(e_lo: FloatArray, e_hi: FloatArray, order: int) -> Any:
        """Interval jet of G over boxes of e (derivatives w.r.t. e)."""
        xe, ue = x_of(e_lo, e_hi)
        return discrete_map_jet(
            model,
            xe.lo,
            xe.hi,
            ue.lo,
            ue.hi,
            x_seed=M,
            u_seed=-KM,
            order=order,
            interval_f=interval_f,
        )

    def evaluate(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per sub-box upper bounds of the invariance measure and of Delta."""
        c = 0.5 * (lo + hi)
        w = np.maximum(0.5 * (hi - lo), 0.0)
        w = np.nextafter(w, np.inf)  # the centre is rounded: cover the whole box
        jc = jet_of(c, c, 1)  # value and Jacobian of G at (an enclosure of) e_c
        jb = jet_of(c - w, c + w, 2)  # Jacobian and Hessians over the sub-box
        Wd = Interval(-w, w)
        Gc = jc.val - r  # (k, nx)
        # invariance: T (G(e_c) - r) + T J_B [-w, w]
        JB = jb.der  # (k, nx, nx): dG_i / de_j over the box
        step = np.sum(JB * Wd[:, None, :], axis=-1)  # (k, nx)
        V = (Gc + step) @ Tm.T
        beta_up = np.max(V.mag, axis=-1)
        # cost decrease at the centre and its gradient g = 2 J_c^T P (G_c - r) + 2 W e_c
        PG = Gc @ Pf  # (k, nx) (P symmetric)
        Ec = Interval(c, c)
        d_c = np.sum(PG * Gc, axis=-1) + np.sum((Ec @ W) * c, axis=-1)
        g = 2.0 * np.sum(jc.der * PG[:, :, None], axis=-2) + 2.0 * (Ec @ W)
        g_mag = g.mag  # (k, nx)
        # Hessian enclosure over the box: 2 [J^T P J + sum_i (P (G - r))_i H_i] + 2 W
        GB = jb.val - r
        PGB = GB @ Pf  # (k, nx)
        PJ = _batched_const_left(Pf, JB)  # (k, nx, nx): P J
        JtPJ = _batched_tmul(JB, PJ)  # (k, nx, nx): J^T P J
        curv = np.sum(jb.hess * PGB[:, :, None, None], axis=1)  # (k, nx, nx)
        Hb = 2.0 * (JtPJ + curv) + 2.0 * W
        Hc = 0.5 * (Hb.lo + Hb.hi)
        Hr = 0.5 * (Hb.hi - Hb.lo)
        Hc = 0.5 * (Hc + np.swapaxes(Hc, -1, -2))
        lam = np.linalg.eigvalsh(Hc)[..., -1]
        norm_c = np.max(np.abs(Hc), axis=(-1, -2))
        rad = np.linalg.norm(Hr, ord=2, axis=(-2, -1))
        mu = lam + rad + 1e-12 * (norm_c + rad) * nx
        w2 = np.sum(w * w, axis=-1)
        first = d_c.hi + np.sum(g_mag * w, axis=-1) + 0.5 * np.maximum(mu, 0.0) * w2
        with np.errstate(divide="ignore", invalid="ignore"):
            second = np.where(
                mu < 0, d_c.hi + np.sum(g_mag * g_mag, axis=-1) / (2.0 * np.abs(mu)), np.inf
            )
        dec_up = np.minimum(first, second)
        bad = ~np.isfinite(beta_up) | ~np.isfinite(dec_up)
        beta_up = np.where(bad, np.inf, beta_up)
        dec_up = np.where(bad, np.inf, dec_up)
        return np.nextafter(beta_up, np.inf), np.nextafter(dec_up, np.inf)

    lo = np.full((1, nx), -pad)
    hi = np.full((1, nx), pad)
    # bounds of the final cover: the accepted sub-boxes, and the failed ones of the last
    # generation when the budget runs out
    cover_beta: list[float] = []
    cover_dec: list[float] = []
    n_eval = 0
    worst: FloatArray | None = None
    while lo.shape[0]:
        n_eval += lo.shape[0]
        b, d = evaluate(lo, hi)
        ok = (b <= beta_required) & (d <= tolerance)
        fail = ~ok
        out_of_budget = fail.any() and n_eval + 2 * int(fail.sum()) > max_boxes
        keep = np.ones_like(ok) if out_of_budget else ok
        cover_beta.extend(b[keep].tolist())
        cover_dec.extend(d[keep].tolist())
        if not fail.any():
            break
        if out_of_budget:
            j = int(np.argmax(np.where(fail, np.maximum(b - beta_required, d - tolerance), -1)))
            worst = np.stack([lo[j], hi[j]])
            break
        lo, hi = lo[fail], hi[fail]
        widths = hi - lo
        axis = np.argmax(widths, axis=1)
        mid = 0.5 * (lo + hi)[np.arange(lo.shape[0]), axis]
        lo2, hi2 = lo.copy(), hi.copy()
        hi[np.arange(lo.shape[0]), axis] = mid
        lo2[np.arange(lo.shape[0]), axis] = mid
        lo, hi = np.vstack([lo, lo2]), np.vstack([hi, hi2])
    beta_all, dec_all = max(cover_beta), max(cover_dec)
    n_done = len(cover_beta)
    certified = worst is None
    method = (
        f"certified: interval jets of the discrete map over {n_done} sub-boxes of the level set "
        f"(adaptive bisection, {n_eval} evaluated), mean-value form for the invariance, "
        f"second-order Taylor bound with an interval Hessian for the cost decrease"
    )
    if not certified:
        method = "not certified: " + method.removeprefix("certified: ")
    return TerminalCertificate(
        certified=certified,
        invariance_holds=beta_all <= beta_required,
        cost_decrease_holds=dec_all <= tolerance,
        beta_bound=float(beta_all),
        beta_required=float(beta_required),
        cost_decrease_bound=float(dec_all),
        tolerance=float(tolerance),
        n_boxes=int(n_done),
        n_evaluated=int(n_eval),
        worst_box=worst,
        method=method,
    )


def _batched_const_left(P: FloatArray, J: Any) -> Any:
    """``P @ J[k]`` for every ``k`` (P constant, J an interval (k, n, m))."""
    return np.sum(J[:, None, :, :] * P[None, :, :, None], axis=2)


def _batched_tmul(J: Any, PJ: Any) -> Any:
    """``J[k]^T @ PJ[k]`` for every ``k`` (both intervals (k, n, m))."""
    return np.sum(J[:, :, :, None] * PJ[:, :, None, :], axis=1)
