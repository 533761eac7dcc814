r"""Lipschitz tubes (Limón Marruedo, Álamo, Camacho, CDC 2002) and helpers for their
terminal conditions (T1), (T3) (docs/theory.md §1.2-1.4). See :mod:`robmpc.tubes` for the
margin convention.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_square, as_vector, check_pd
from robmpc.exceptions import TighteningError, ValidationError
from robmpc.tubes.base import (
    FloatArray,
    _as_gain,
    _check_horizon,
    _check_positive,
    _geometric_sums,
    _rows,
    _TubeBase,
)
from robmpc.tubes.norms import _parse_norm, _sqrt_and_inv_sqrt, dual_norm, inv_sqrt_apply

__all__ = [
    "LipschitzTube",
    "PrestabilizedLipschitzTube",
    "lipschitz_horizon_bounds",
    "lipschitz_max_horizon",
    "lipschitz_terminal_condition",
    "terminal_level",
    "terminal_norm_lipschitz",
]


@dataclass(frozen=True, eq=False)
class LipschitzTube(_TubeBase):
    r"""Open-loop Lipschitz tube: norm balls of radius :math:`r_k = \mu (L^k-1)/(L-1)`.

    Limón Marruedo, Álamo, Camacho, "Input-to-state stable MPC for constrained discrete-time
    nonlinear systems with bounded additive uncertainties", Proc. 41st IEEE CDC 2002,
    pp. 4619–4624 (docs/theory.md §1.2). For :math:`x^+ = f(x, u) + w`, :math:`\|w\| \le \mu`, and
    :math:`f` :math:`L`-Lipschitz in :math:`x` (uniformly in :math:`u`), the nominal prediction
    :math:`z_{i+1} = f(z_i, u_i)`, :math:`z_0 = x`, satisfies
    :math:`\|x_i - z_i\| \le r_i = \mu \sum_{j<i} L^j` (:math:`= i \mu` for :math:`L = 1`), so

    .. math::

        m^x_{k,j} = \|F_j\|_* \, r_k \quad (k = 0..N),

    with the dual norm :math:`\|\cdot\|_*` (see :func:`dual_norm`). Inputs are applied open
    loop (``u = ū``) and need no tightening.

    Parameters
    ----------
    L : float
        Lipschitz constant (> 0) of :math:`f` in :math:`x` in the chosen norm
        (see :func:`lipschitz_constant` for a sampled estimate).
    mu : float
        Disturbance bound (>= 0): :math:`W \subseteq \{\|w\| \le \mu\}` (see
        :func:`disturbance_bound`).
    norm : {"2", "inf", "1"} or array_like (nx, nx)
        The norm of the tube; a PD matrix ``P`` means :math:`\|x\|_P = (x^T P x)^{1/2}`.
    """

    L: float
    mu: float
    norm: Any = "2"
    input_parametrization: str = field(default="open_loop", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "L", _check_positive("L", self.L, strict=True))
        object.__setattr__(self, "mu", _check_positive("mu", self.mu, strict=False))
        kind, P = _parse_norm("norm", self.norm)
        object.__setattr__(self, "norm", kind if P is None else P)

    @property
    def _nx(self) -> int | None:
        return None if isinstance(self.norm, str) else int(np.asarray(self.norm).shape[0])

    def radii(self, horizon: int) -> FloatArray:
        r"""Tube radii :math:`r_0, ..., r_N` (:math:`r_k = \mu \sum_{i<k} L^i`), shape (N+1,)."""
        return self.mu * _geometric_sums(self.L, _check_horizon(horizon))

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``||F_j||_* r_k``, ``k = 0..N``; shape ``(N+1, m_x)``."""
        F = _rows("F", F, self._nx)
        return np.outer(self.radii(horizon), dual_norm(F, self.norm))

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:
        """Zeros ``(N, m_u)``: open-loop inputs are not tightened."""
        N = _check_horizon(horizon)
        G = _rows("G", G, None)
        return np.zeros((N, G.shape[0]))


@dataclass(frozen=True, eq=False)
class PrestabilizedLipschitzTube(_TubeBase):
    r"""Lipschitz tube of the pre-stabilized loop :math:`u = v - K x`.

    Limón Marruedo, Álamo, Camacho (CDC 2002), version with a pre-stabilizing feedback
    (docs/theory.md §1.4, written there with :math:`u = K x + v`). The nominal prediction is
    :math:`z_{i+1} = f(z_i, v_i - K z_i) =: f_K(z_i, v_i)`; with :math:`L_K` the Lipschitz
    constant of :math:`f_K` in :math:`z` (uniformly in :math:`v`), the error radius is
    :math:`r^K_k = \mu (L_K^k - 1)/(L_K - 1)` and the real input deviates from the nominal
    input :math:`\bar u_k = v_k - K z_k` by :math:`-K (x_k - z_k)`:

    .. math::

        m^x_{k,j} = \|F_j\|_*\, r^K_k, \qquad m^u_{k,j} = \|K^T G_j^T\|_*\, r^K_k,

    i.e. :math:`G (v_k - K z_k) \le g - m^u_k`. If :math:`L_K < 1` the radii saturate at
    :math:`\mu/(1 - L_K)`.

    Parameters
    ----------
    L_K : float
        Lipschitz constant (> 0) of the closed loop (``lipschitz_constant(..., K=K)``).
    mu : float
        Disturbance bound (>= 0) in the same norm.
    K : array_like, shape (nu, nx)
        Pre-stabilizing gain (``u = v - K x``).
    norm : {"2", "inf", "1"} or array_like (nx, nx)
        The tube norm.

    Notes
    -----
    ``input_parametrization = "feedback"``: margins apply to ``ū_k = v_k - K z_k``; real input
    ``u_k = v_k - K x_k = ū_k - K (x_k - z_k)``.
    """

    L_K: float
    mu: float
    K: Any
    norm: Any = "2"
    input_parametrization: str = field(default="feedback", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "L_K", _check_positive("L_K", self.L_K, strict=True))
        object.__setattr__(self, "mu", _check_positive("mu", self.mu, strict=False))
        kind, P = _parse_norm("norm", self.norm)
        object.__setattr__(self, "norm", kind if P is None else P)
        nx = None if P is None else P.shape[0]
        K = _as_gain(self.K, nx)
        object.__setattr__(self, "K", K)

    def radii(self, horizon: int) -> FloatArray:
        r"""Tube radii :math:`r^K_0, ..., r^K_N`, shape (N+1,)."""
        return self.mu * _geometric_sums(self.L_K, _check_horizon(horizon))

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``||F_j||_* r^K_k``, ``k = 0..N``; shape ``(N+1, m_x)``."""
        F = _rows("F", F, self.K.shape[1])
        return np.outer(self.radii(horizon), dual_norm(F, self.norm))

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``||K^T G_j^T||_* r^K_k``, ``k = 0..N-1``; shape ``(N, m_u)``."""
        G = _rows("G", G, self.K.shape[0])
        return np.outer(self.radii(horizon)[:-1], dual_norm(G @ self.K, self.norm))


def _terminal_args(
    alpha: float, alpha_v: float, L_V: float, L: float, mu: float
) -> tuple[float, float, float, float, float]:
    alpha = _check_positive("alpha", alpha, strict=True)
    alpha_v = _check_positive("alpha_v", alpha_v, strict=True)
    if not alpha > alpha_v:
        raise ValidationError(
            f"alpha must exceed alpha_v (Phi_alpha = {{V_f <= alpha}} must strictly contain "
            f"Omega = {{V_f <= alpha_v}}), got alpha = {alpha:.4g}, alpha_v = {alpha_v:.4g}"
        )
    L_V = _check_positive("L_V", L_V, strict=False)
    L = _check_positive("L", L, strict=True)
    mu = _check_positive("mu", mu, strict=False)
    return alpha, alpha_v, L_V, L, mu


def lipschitz_terminal_condition(
    alpha: float, alpha_v: float, L_V: float, L: float, mu: float, horizon: int
) -> float:
    r"""Check the terminal condition (T3) of the Lipschitz tube and return its slack.

    Limón Marruedo, Álamo, Camacho (CDC 2002), docs/theory.md §1.2: with a terminal cost
    :math:`V_f` that is :math:`L_V`-Lipschitz, levels :math:`\alpha > \alpha_v > 0`,
    :math:`\Phi_\alpha = \{V_f \le \alpha\}` and :math:`X_f = \Omega = \{V_f \le \alpha_v\}`,
    the shifted candidate ends in :math:`\Omega \oplus B(L^{N-1}\mu) \subseteq \Phi_\alpha`
    provided

    .. math::

        \text{(T3)}\qquad \alpha - \alpha_v \ge L_V L^{N-1} \mu .

    (T1) :math:`\Phi_\alpha \subseteq X_{N-1}`, :math:`\kappa_f(\Phi_\alpha) \subseteq U` and
    (T2) :math:`f(x, \kappa_f(x)) \in \Omega` on :math:`\Phi_\alpha` depend on the terminal
    ingredients and are the caller's to check (e.g. with the tube's margins at stage ``N-1``).

    Returns
    -------
    float
        The slack :math:`\alpha - \alpha_v - L_V L^{N-1}\mu \ge 0`.

    Raises
    ------
    TighteningError
        If (T3) fails; the message gives both sides and the largest horizon that works.
    """
    alpha, alpha_v, L_V, L, mu = _terminal_args(alpha, alpha_v, L_V, L, mu)
    N = _check_horizon(horizon)
    need = L_V * L ** (N - 1) * mu
    slack = alpha - alpha_v - need
    if slack < 0:
        n_min, n_max = lipschitz_horizon_bounds(alpha, alpha_v, L_V, L, mu)
        if n_max == 0:
            hint = "no horizon satisfies it: enlarge alpha - alpha_v or reduce mu"
        elif N > n_max:
            hint = f"the largest horizon that satisfies it is N = {n_max}"
        else:
            hint = f"it holds for N >= {n_min}"
        raise TighteningError(
            f"terminal condition (T3) alpha - alpha_v >= L_V L^(N-1) mu fails for N = {N}: "
            f"alpha - alpha_v = {alpha - alpha_v:.6g} < L_V L^(N-1) mu = {L_V:.4g} * "
            f"{L:.4g}^{N - 1} * {mu:.4g} = {need:.6g}; {hint}"
        )
    return float(slack)


def lipschitz_horizon_bounds(
    alpha: float, alpha_v: float, L_V: float, L: float, mu: float
) -> tuple[int, float]:
    r"""Horizons :math:`N \ge 1` for which (T3) :math:`\alpha - \alpha_v \ge L_V L^{N-1}\mu` holds.

    With :math:`q = (\alpha - \alpha_v)/(L_V \mu)` the condition is :math:`L^{N-1} \le q`:
    for :math:`L > 1` it holds for :math:`N \le 1 + \log q / \log L` (if :math:`q \ge 1`),
    for :math:`L < 1` for :math:`N \ge 1 + \log q / \log L`, for :math:`L = 1` for all or no
    :math:`N`.

    Returns
    -------
    (n_min, n_max) : tuple[int, float]
        (T3) holds exactly for ``n_min <= N <= n_max``; ``n_max`` is ``math.inf`` when it holds
        for all long horizons and ``0`` (with ``n_min = 1``) when no horizon works.
    """
    alpha, alpha_v, L_V, L, mu = _terminal_args(alpha, alpha_v, L_V, L, mu)
    gap = alpha - alpha_v

    def holds(N: int) -> bool:
        return gap >= L_V * L ** (N - 1) * mu

    if L_V * mu == 0.0:
        return 1, math.inf
    q = gap / (L_V * mu)
    if L == 1.0:
        return (1, math.inf) if q >= 1.0 else (1, 0)
    x = math.log(q) / math.log(L)  # L^(N-1) <= q  <=>  (N-1) <= x (L > 1) or >= x (L < 1)
    if L > 1.0:
        if q < 1.0:
            return 1, 0
        n = math.floor(x) + 1
        while n > 1 and not holds(n):  # guard against rounding at the boundary
            n -= 1
        while holds(n + 1):
            n += 1
        return 1, (n if holds(n) else 0)
    if q >= 1.0:
        return 1, math.inf
    n = max(1, math.ceil(x) + 1)
    while n > 1 and holds(n - 1):
        n -= 1
    while not holds(n):
        n += 1
    return n, math.inf


def lipschitz_max_horizon(alpha: float, alpha_v: float, L_V: float, L: float, mu: float) -> float:
    r"""Largest horizon :math:`N` for which (T3) can hold (``math.inf`` if unbounded, 0 if none).

    See :func:`lipschitz_horizon_bounds`; for :math:`L < 1` (T3) may also need a *minimum*
    horizon, which that function returns.
    """
    return lipschitz_horizon_bounds(alpha, alpha_v, L_V, L, mu)[1]


def terminal_norm_lipschitz(P_f: ArrayLike, norm: Any = "2") -> float:
    r"""Lipschitz constant :math:`L_V` of :math:`V_f(x) = \|x - c\|_{P_f}` in a tube norm.

    :math:`|V_f(x) - V_f(y)| \le \|x - y\|_{P_f} \le L_V \|x - y\|` with
    :math:`L_V = \max_{\|e\| \le 1} \|e\|_{P_f}`: :math:`\lambda_{max}(P_f)^{1/2}` for the
    2-norm, :math:`\lambda_{max}(P^{-1/2} P_f P^{-1/2})^{1/2}` for a P-norm,
    :math:`\max_i (P_f)_{ii}^{1/2}` for the 1-norm (vertices :math:`\pm e_i`) and the maximum
    over the :math:`2^n` sign vectors for the inf-norm (:math:`n \le 16`). This is the
    :math:`L_V` of (T3) for the norm-type terminal cost :math:`V_f = \|x - c\|_{P_f}` (globally
    Lipschitz, unlike the quadratic form).
    """
    Pf = check_pd("P_f", as_square("P_f", P_f))
    kind, P = _parse_norm("norm", norm)
    if kind == "2":
        return float(np.sqrt(np.linalg.eigvalsh(Pf)[-1]))
    if kind == "1":
        return float(np.sqrt(np.max(np.diag(Pf))))
    if kind == "inf":
        n = Pf.shape[0]
        if n > 16:
            raise ValidationError("the inf-norm L_V needs n <= 16 (2^n sign vectors)")
        S = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
        return float(np.sqrt(np.max(np.einsum("ki,ij,kj->k", S, Pf, S))))
    assert P is not None
    if P.shape != Pf.shape:
        raise ValidationError(f"norm matrix P {P.shape} and P_f {Pf.shape} differ in size")
    _, Pmh = _sqrt_and_inv_sqrt(P)
    return float(np.sqrt(np.linalg.eigvalsh(Pmh @ Pf @ Pmh)[-1]))


def terminal_level(
    P_f: ArrayLike,
    F: ArrayLike,
    f: ArrayLike,
    *,
    center: ArrayLike | None = None,
    K_f: ArrayLike | None = None,
    G: ArrayLike | None = None,
    g: ArrayLike | None = None,
    u_center: ArrayLike | None = None,
) -> float:
    r"""Largest level :math:`\alpha` of an ellipsoidal terminal set that satisfies (T1).

    (T1) reads :math:`\Phi_\alpha \subseteq X_{N-1}` and :math:`\kappa_f(\Phi_\alpha)
    \subseteq U`.

    For the norm-type terminal cost :math:`V_f(x) = \|x - c\|_{P_f}` the sublevel set
    :math:`\Phi_\alpha = \{x : \|x - c\|_{P_f} \le \alpha\}` is an ellipsoid with support
    :math:`F_j c + \alpha \|P_f^{-1/2} F_j^T\|_2`, so (docs/theory.md §1.2, T1)

    .. math::

        \alpha_{max} = \min\Big( \min_j \frac{f_j - F_j c}{\|P_f^{-1/2} F_j^T\|_2},
        \min_j \frac{g_j - G_j u_c}{\|P_f^{-1/2} K_f^T G_j^T\|_2} \Big)

    for the terminal law :math:`\kappa_f(x) = u_c - K_f (x - c)`. Pass the *tightened*
    right-hand sides of stage :math:`N-1` as ``f`` (``f - tube.state_margins(F, N)[N-1]``),
    and the input bounds the nominal input must meet as ``g``. Use with :math:`\alpha_v <
    \alpha_{max}` and :func:`lipschitz_terminal_condition` for (T3); (T2) (invariance of
    :math:`\Omega` under :math:`\kappa_f`) is the caller's to check.

    Returns
    -------
    float
        :math:`\alpha_{max} \ge 0` (``inf`` if no finite row constrains it).

    Raises
    ------
    TighteningError
        If the centre violates a constraint (no :math:`\alpha \ge 0` works).
    """
    Pf = check_pd("P_f", as_square("P_f", P_f))
    n = Pf.shape[0]
    Fm = _rows("F", F, n)
    fv = as_vector("f", f, Fm.shape[0], allow_inf=True)
    c = np.zeros(n) if center is None else as_vector("center", center, n)
    ratios = []
    slack = fv - Fm @ c
    den = inv_sqrt_apply(Pf, Fm) if Fm.shape[0] else np.zeros(0)
    for j in range(Fm.shape[0]):
        if not np.isfinite(slack[j]):
            continue
        if slack[j] < 0:
            raise TighteningError(
                f"the terminal centre violates state row {j}: F_j c = {Fm[j] @ c:.4g} > "
                f"f_j = {fv[j]:.4g} (tightened right-hand side)"
            )
        if den[j] > 0:
            ratios.append(slack[j] / den[j])
    if G is not None or g is not None or K_f is not None:
        if G is None or g is None or K_f is None:
            raise ValidationError("pass K_f, G and g together for the input part of (T1)")
        Kf = _as_gain(K_f, n)
        assert Kf is not None
        nu = Kf.shape[0]
        Gm = _rows("G", G, nu)
        gv = as_vector("g", g, Gm.shape[0], allow_inf=True)
        uc = np.zeros(nu) if u_center is None else as_vector("u_center", u_center, nu)
        gs = gv - Gm @ uc
        gden = inv_sqrt_apply(Pf, Gm @ Kf) if Gm.shape[0] else np.zeros(0)
        for j in range(Gm.shape[0]):
            if not np.isfinite(gs[j]):
                continue
            if gs[j] < 0:
                raise TighteningError(
                    f"the terminal input centre violates input row {j}: G_j u_c = "
                    f"{Gm[j] @ uc:.4g} > g_j = {gv[j]:.4g}"
                )
            if gden[j] > 0:
                ratios.append(gs[j] / gden[j])
    return float(min(ratios)) if ratios else math.inf
