r"""Offline design of the adaptive tube: metric, disturbance level, terminal set.

:func:`design_tube` turns a contraction metric :math:`(P, K, \rho)` that is valid on a box of
parameters (the LMI at its vertices) into the frozen :class:`TubeDesign` the controllers use:
the certified rate over the box, :math:`\bar w = \max_{w \in W}\|E w\|_P`, the support
factors of the tightened state and input rows, and the terminal set
:math:`X_f = \{z : \|z - x_r\|_P \le \alpha\}` with the tube level :math:`\bar s`
(the largest :math:`\alpha` with :math:`\rho\bar s + \alpha\gamma + t_0 + r_0 + \bar w \le
\bar s` and :math:`(\alpha + \bar s)\|P^{-1/2}c_j\| \le d_j - c_j^T(x_r, u_r)` for every
constraint row, in closed form). The derivation is docs/theory.md §5.5.

The small checks of the problem data shared by the controllers (prior ellipsoid, noise bound,
constraint rows) live here too.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc._validation import as_matrix
from robmpc.controllers.adaptive.settings import AdaptiveSettings
from robmpc.exceptions import DimensionError, TighteningError, ValidationError
from robmpc.ocp import constraint_rows
from robmpc.tubes import contraction_metric, disturbance_bound_P

__all__ = ["TubeDesign", "design_tube"]

FloatArray = NDArray[np.float64]
_NO_TERMINAL = 1.0e2


@dataclass(frozen=True, eq=False)
class TubeDesign:
    r"""Offline ingredients of the adaptive tube (docs/theory.md §5.5).

    Attributes
    ----------
    P, K : ndarray
        Contraction metric and gain (``u = v - K (x - z)``).
    rho : float
        Certified contraction rate over the parameter box.
    w_bar : float
        :math:`\max_{w \in W}\|E w\|_P` (plus any linearization allowance).
    alpha : float
        Terminal set radius, :math:`X_f = \{z : \|z - x_r\|_P \le \alpha\}`.
    s_bar : float
        Terminal tube level.
    gamma : float
        Growth of the parametric term on the terminal set (per unit of :math:`\|z-x_r\|_P`).
    t0, r0 : float
        Parametric term and centre drift at the target (0 for linear regulation).
    state_row_norms, input_row_norms : ndarray
        :math:`\|P^{-1/2}F_j^T\|` and :math:`\|P^{-1/2}K^T G_j^T\|`.
    theta_box : (ndarray, ndarray)
        The parameter box of the LMI (contains the prior ellipsoid).
    certified : bool
        True for the certified mode of :class:`AdaptiveSLMPC` (``settings.certified``).
    certificate : mapping
        Certified mode: what was certified and how (``"jacobian_method"``,
        ``"hessian_method"``: the method strings of the interval results; ``"rho"``,
        ``"allowance"``, ``"L_J"``, ``"trust_region"``, ``"region"``, ``"u_region"``,
        ``"w_bar_disturbance"``, ``"gamma"``, ``"r0"``, ``"t0"``, ``"n_vertices"``). Empty
        otherwise.
    """

    P: FloatArray
    K: FloatArray
    rho: float
    w_bar: float
    alpha: float
    s_bar: float
    gamma: float
    t0: float
    r0: float
    state_row_norms: FloatArray
    input_row_norms: FloatArray
    theta_box: tuple[FloatArray, FloatArray]
    certified: bool = False
    certificate: Mapping[str, Any] = field(default_factory=dict)


def _sqrtm_psd(M: FloatArray) -> FloatArray:
    lam, U = np.linalg.eigh(0.5 * (M + M.T))
    return np.asarray((U * np.sqrt(np.maximum(lam, 0.0))) @ U.T)


def _prior(prior: Any, p: int) -> tuple[FloatArray, FloatArray]:
    """Centre and shape of the prior ellipsoid, checked (dimension p, symmetric PD)."""
    if isinstance(prior, tuple) and len(prior) == 2:
        c, S = prior
    elif hasattr(prior, "center") and hasattr(prior, "shape"):
        c, S = prior.center, prior.shape
    else:
        raise ValidationError(
            "prior must be a robmpc.Ellipsoid or a (center, shape) pair, got "
            f"{type(prior).__name__}"
        )
    cv = np.asarray(c, dtype=float).reshape(-1)
    if cv.shape[0] != p:
        raise DimensionError(
            f"prior has dimension {cv.shape[0]} but the model has ntheta = {p} parameters; "
            "pass an ellipsoid in R^ntheta"
        )
    Sm = as_matrix("prior shape", S, (p, p))
    if not np.all(np.isfinite(cv)):
        raise ValidationError("prior center must be finite")
    if not np.allclose(Sm, Sm.T, atol=1e-10 * max(1.0, float(np.max(np.abs(Sm))))):
        raise ValidationError("prior shape must be symmetric")
    lam = np.linalg.eigvalsh(0.5 * (Sm + Sm.T))
    if lam[0] <= 1e-12 * max(1.0, float(lam[-1])):
        raise ValidationError(
            f"prior shape must be positive definite (smallest eigenvalue {lam[0]:.3g}); the "
            "prior parameter set must be a full-dimensional ellipsoid"
        )
    return cv, 0.5 * (Sm + Sm.T)


def _w_bound(w_bound: Any, nw: int) -> FloatArray:
    try:
        arr = np.asarray(w_bound, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ValidationError(
            f"w_bound must be a positive number or vector, got {type(w_bound).__name__}"
        ) from exc
    if arr.size == 1:
        arr = np.full(nw, float(arr[0]))
    if arr.shape != (nw,):
        raise DimensionError(f"w_bound must be a scalar or have shape ({nw},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValidationError(
            f"w_bound (noise bound) must be positive and finite in every component, got {arr}"
        )
    return arr


def _rows_or_empty(name: str, S: Any, n: int) -> tuple[FloatArray, FloatArray]:
    if S is None:
        return np.zeros((0, n)), np.zeros(0)
    H, h = constraint_rows(name, S, n)
    keep = np.isfinite(h)
    return H[keep], h[keep]


def _box_vertices(lo: FloatArray, hi: FloatArray) -> FloatArray:
    return np.array(list(itertools.product(*zip(lo, hi))), dtype=float)


def _terminal_design(
    S: FloatArray,
    K: FloatArray,
    rho: float,
    w_bar: float,
    Fx: FloatArray,
    fx: FloatArray,
    Gu: FloatArray,
    gu: FloatArray,
    x_r: FloatArray,
    u_r: FloatArray,
    gamma: float,
    t0: float,
    r0: float,
) -> tuple[float, float, FloatArray, FloatArray]:
    Si = np.linalg.inv(S)
    cx = np.linalg.norm(Fx @ Si, axis=1) if Fx.shape[0] else np.zeros(0)
    cu = np.linalg.norm(Gu @ K @ Si, axis=1) if Gu.shape[0] else np.zeros(0)
    room_x = fx - Fx @ x_r
    room_u = gu - Gu @ u_r
    if np.any(room_x <= 0) or np.any(room_u <= 0):
        raise TighteningError(
            "the target (x_r, u_r) must lie in the interior of the state and input constraints"
        )
    ratios = [room_x[cx > 1e-14] / cx[cx > 1e-14], room_u[cu > 1e-14] / cu[cu > 1e-14]]
    allr = np.concatenate(ratios)
    beta = float(np.min(allr)) if allr.size else np.inf
    lim = (w_bar + t0 + r0) / (1.0 - rho)
    if not math.isfinite(beta):
        beta = 1e3 * max(1.0, lim)
    alpha = (beta - lim) / (1.0 + gamma / (1.0 - rho))
    if alpha <= 0.0:
        raise TighteningError(
            f"no terminal set: the steady tube size (w_bar + t0 + r0)/(1 - rho) = {lim:.4g} "
            f"exceeds the room beta = {beta:.4g} the constraints leave in the metric; reduce "
            "the disturbance or the prior set, or loosen the constraints"
        )
    return float(alpha), float(beta - alpha), cx, cu


def _lmi(Av: FloatArray, Bv: FloatArray, settings: AdaptiveSettings) -> Any:
    """Contraction metric at the vertices ``(Av, Bv)`` with the settings' rate and objective."""
    return contraction_metric(
        Av,
        Bv,
        rho=settings.rho,
        objective=settings.lmi_objective,
        solver=settings.lmi_solver,
    )


def design_tube(
    metric: Any,
    A_vertices: FloatArray,
    B_vertices: FloatArray,
    *,
    E: FloatArray,
    w_box: FloatArray,
    state_rows: tuple[FloatArray, FloatArray],
    input_rows: tuple[FloatArray, FloatArray],
    target: tuple[FloatArray, FloatArray],
    theta_box: tuple[FloatArray, FloatArray],
    terminal: str = "tube",
    param_map: Callable[[FloatArray], FloatArray] | None = None,
    gamma: float | None = None,
    r0: float = 0.0,
    t0: float = 0.0,
    allowance: float = 0.0,
) -> TubeDesign:
    r"""The frozen offline design of the adaptive tube (docs/theory.md §5.5).

    Parameters
    ----------
    metric : robmpc.tubes.ContractionMetric
        :math:`P, K` (and the rate the LMI imposed, ``metric.rho``).
    A_vertices, B_vertices : ndarray (nv, nx, nx), (nv, nx, nu)
        The vertices of the parameter (or Jacobian) box the metric must contract on; the
        certified rate is :math:`\max_v \|S(A_v - B_v K)S^{-1}\|_2` (at least ``metric.rho``).
    E : ndarray (nx, nw)
        Disturbance input matrix.
    w_box : ndarray (nw,)
        Disturbance box :math:`|w_i| \le ar w_i`.
    state_rows, input_rows : (H, h)
        Constraint rows :math:`F x \le f` and :math:`G u \le g` (possibly empty).
    target : (x_r, u_r)
        The target of the terminal set.
    theta_box : (lo, hi)
        The parameter box of the LMI (recorded in the design).
    terminal : {"tube", "none"}
        ``"none"``: no terminal constraint (inactive bounds keep the SOCP's structure).
    param_map : callable, optional
        ``S^{-1} -> `` the matrix of :math:`\zeta \mapsto \mathrm{vec}(S D(\cdot)
        \Sigma_0^{1/2})` on the terminal set; :math:`\gamma` is its spectral norm. Needed
        unless ``gamma`` is given.
    gamma, r0, t0 : float
        Terminal quantities of docs/theory.md §5.5 (0 for linear regulation).
    allowance : float
        Added to :math:`ar w` (the linearization allowance of the nonlinear controller).

    Returns
    -------
    TubeDesign

    Raises
    ------
    DimensionError
        ``metric`` has the wrong shapes.
    TighteningError
        The metric does not contract on the vertices, or no terminal set exists.
    """
    nx, nu = A_vertices.shape[1], B_vertices.shape[2]
    Fx, fx = state_rows
    Gu, gu = input_rows
    x_r, u_r = target
    P = np.asarray(metric.P, dtype=float)
    K = np.asarray(metric.K, dtype=float)
    if P.shape != (nx, nx) or K.shape != (nu, nx):
        raise DimensionError(
            f"metric must have P ({nx}, {nx}) and K ({nu}, {nx}), got {P.shape} and {K.shape}"
        )
    S = _sqrtm_psd(P)
    Si = np.linalg.inv(S)
    rates = np.linalg.norm(S @ (A_vertices - B_vertices @ K) @ Si, ord=2, axis=(1, 2))
    rho = max(float(np.max(rates)), float(getattr(metric, "rho", 0.0)))
    if rho >= 1.0:
        raise TighteningError(
            f"the metric does not contract on the parameter box (rate {rho:.4g} >= 1)"
        )
    Wv = _box_vertices(-w_box, w_box) @ E.T
    w_bar = disturbance_bound_P(P, Wv) + allowance
    if gamma is None:
        if param_map is None:
            raise ValidationError("design_tube needs param_map or gamma")
        gamma = float(np.linalg.norm(param_map(np.asarray(Si, dtype=float)), 2))
    if terminal == "tube":
        alpha, s_bar, cx, cu = _terminal_design(
            S, K, rho, w_bar, Fx, fx, Gu, gu, x_r, u_r, gamma, t0, r0
        )
    else:  # no terminal constraint (inactive bounds keep the structure)
        cx = np.linalg.norm(Fx @ Si, axis=1) if Fx.shape[0] else np.zeros(0)
        cu = np.linalg.norm(Gu @ K @ Si, axis=1) if Gu.shape[0] else np.zeros(0)
        scale = max([1.0, *np.abs(fx).tolist(), *np.abs(gu).tolist()])
        alpha = s_bar = _NO_TERMINAL * scale * float(np.linalg.norm(S, 2))
    return TubeDesign(
        P=P,
        K=K,
        rho=rho,
        w_bar=w_bar,
        alpha=alpha,
        s_bar=s_bar,
        gamma=gamma,
        t0=t0,
        r0=r0,
        state_row_norms=cx,
        input_row_norms=cu,
        theta_box=theta_box,
    )


def _input_vertices(jp: Any, nx: int, nu: int) -> tuple[FloatArray, FloatArray]:
    """Distinct ``(A, B_u)`` vertex pairs of a Jacobian polytope of the augmented map.

    The augmented map's inputs are ``(u, theta)``; only the ``u`` columns of ``B`` enter the
    contraction LMI, and dropping the ``theta`` columns makes many vertices coincide.
    """
    AB = np.concatenate([jp.A_vertices, jp.B_vertices[:, :, :nu]], axis=2)
    ABu = np.unique(AB.reshape(AB.shape[0], -1), axis=0).reshape(-1, nx, nx + nu)
    return ABu[:, :, :nx], ABu[:, :, nx:]


def _box_of(H: FloatArray, h: FloatArray, n: int, name: str) -> tuple[FloatArray, FloatArray]:
    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    for row, b in zip(H, h):
        nz = np.flatnonzero(np.abs(row) > 1e-14)
        if nz.size == 1:
            i = int(nz[0])
            if row[i] > 0:
                hi[i] = min(hi[i], b / row[i])
            else:
                lo[i] = max(lo[i], b / row[i])
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise ValidationError(
            f"{name} is not a bounded box; pass region=(lb, ub) / u_region=(lb, ub) for the "
            "Jacobian sampling"
        )
    return lo, hi
