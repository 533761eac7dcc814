r"""Robust adaptive tube MPC with an ellipsoidal parameter set (one SOCP per step).

Controllers
-----------
:class:`AdaptiveTubeMPC`
    Linear parameter-affine plants :math:`x^+ = A(\theta) x + B(\theta) u + E w`,
    :math:`A(\theta) = A_0 + \sum_i \theta_i A_i`, :math:`B(\theta) = B_0 + \sum_i \theta_i B_i`
    (:class:`robmpc.LinearParameterAffineModel`), :math:`\theta \in \Theta_t = E(c_t,
    \Sigma_t)`, :math:`w \in W` (a box).
:class:`AdaptiveSLMPC`
    Nonlinear parameter-affine plants :math:`x^+ = f_0(x,u) + G(x,u)\theta + E w`
    (:class:`robmpc.ParameterAffineModel`, e.g. the CSTR of docs/theory.md §4.5), by successive
    linearization along the previous plan (real-time iteration, Diehl, Bock, Schlöder 2005):
    the linearized model is again parameter-affine, with stage-dependent matrices, and the
    same SOCP is solved.

References: Lorenzen, Cannon, Allgöwer, "Robust MPC with recursive model update",
*Automatica* 103:461-471, 2019 (tube that contains every successor for every parameter of
the current set, nested set updates, point estimate for the cost); Köhler, Andina,
Soloperto, Müller, Allgöwer, "Linear robust adaptive model predictive control: computational
complexity and conservatism", IEEE CDC 2019 (scalar tube in a contraction metric, LMS point
estimate); Köhler, Soloperto, Müller, Allgöwer, IEEE TAC 66(2), 2021 (contraction tubes);
Guay, Adetola, DeHaan, *Robust and Adaptive Model Predictive Control of Nonlinear Systems*,
IET 2015 (set-based adaptive estimation with resets only to nested sets, Algorithm 7.2.1;
the CSTR study of its discrete-time chapters). The formulation is docs/theory.md §5.3 (derived
in the project, not copied from the papers) with the changes listed below.

The optimal control problem
---------------------------
Let :math:`S = P^{1/2}` (contraction metric :math:`P`, gain :math:`K`, rate :math:`\rho`,
robmpc sign :math:`u = v - K(x - z)`), :math:`\bar w = \max_{w \in W}\|E w\|_P`, and
:math:`D(z, v) = [A_1 z + B_1 v, \dots, A_p z + B_p v]`. At time :math:`t`, with the
measured state :math:`x`, the set :math:`E(c, \Sigma)` and the point estimate
:math:`\hat\theta`:

.. math::

    \min\ & \sum_{k<N} \|\hat z_k - x_r\|_Q^2 + \|\hat u_k - u_r\|_R^2
            + \|\hat z_N - x_r\|_{P_f}^2 \\
    \text{s.t. }\ & s_0 \ge \|S(x - z_0)\|_2 \\
    & r_k \ge \|S(A(c) z_k + B(c) v_k - z_{k+1})\|_2 \\
    & t_k \ge \|S\, D(z_k, v_k)\, \Sigma^{1/2}\|_F \\
    & s_{k+1} \ge \rho s_k + r_k + t_k + \bar w \\
    & F_j z_k + \|P^{-1/2} F_j^T\|_2\, s_k \le f_j \quad (k = 0..N) \\
    & G_j v_k + \|P^{-1/2} K^T G_j^T\|_2\, s_k \le g_j \quad (k = 0..N-1) \\
    & \|S(z_N - x_r)\|_2 \le \alpha, \quad s_N \le \bar s \\
    & \hat z_0 = x,\ \hat z_{k+1} = A(\hat\theta)\hat z_k + B(\hat\theta)\hat u_k,\
      \hat u_k = v_k - K(\hat z_k - z_k).

The applied input :math:`u = v_0 - K(x - z_0)` equals the cost's first input
:math:`\hat u_0` (because :math:`\hat z_0 = x`), so it is unique (:math:`R \succ 0`) even
when the tube variables are not.

*Tube.* The set :math:`X_k = \{x : \|x - z_k\|_P \le s_k\}` contains every state reachable
at stage :math:`k` for every :math:`\theta \in E(c, \Sigma)` and :math:`w \in W`: for
:math:`x = z_k + e`, :math:`\|e\|_P \le s_k`,

.. math::

    x^+ - z_{k+1} = \underbrace{A(c) z_k + B(c) v_k - z_{k+1}}_{\text{mismatch}}
    + A_K(\theta) e + D(z_k, v_k)(\theta - c) + E w ,

with :math:`\|A_K(\theta) e\|_P \le \rho \|e\|_P` for every :math:`\theta` of the box used in
the offline LMI (:func:`robmpc.contraction_metric` at the box vertices; :math:`A_K(\theta)`
is affine in :math:`\theta`) and :math:`\max_{\theta \in E(c,\Sigma)} \|S D (\theta - c)\| =
\|S D \Sigma^{1/2}\|_2 \le \|S D \Sigma^{1/2}\|_F` (docs/theory.md §3.5). The next nominal state
:math:`z_{k+1}` is a free variable, as in Lorenzen et al.'s homothetic tube, and the mismatch
:math:`r_k` is paid in the tube; this (a change from docs/theory.md §5.3, where
:math:`z_{k+1} = A(\hat\theta) z_k + B(\hat\theta) v_k`) is what makes the shifted plan
feasible after the centre of the set moves.

*Tightening.* :math:`\{e : \|e\|_P \le s\}` has support :math:`s\|P^{-1/2} c\|_2`, so the
state rows are tightened by :math:`\|P^{-1/2}F_j^T\| s_k` and the input rows (real input
:math:`u = v - K e`) by :math:`\|P^{-1/2} K^T G_j^T\| s_k`.

*Terminal set.* :math:`X_f = \{z : \|z - x_r\|_P \le \alpha\}` with the terminal law
:math:`v = u_r - K(z - x_r)`. It is invariant for :math:`A_K(\theta)` for every
:math:`\theta` of the box (contraction), and with :math:`\gamma = \max_{\|S\zeta\| \le 1}
\|S D(\zeta, -K\zeta)\Sigma_0^{1/2}\|_F`, :math:`t_0 = \|S D(x_r, u_r)\Sigma_0^{1/2}\|_F`
and the drift bound :math:`r_0 = \max_{c \in \Theta_0}\|S(A(c)x_r + B(c)u_r - x_r)\|` the
level :math:`\bar s` satisfies :math:`\rho\bar s + \alpha\gamma + t_0 + r_0 + \bar w \le
\bar s` and :math:`(\alpha + \bar s)\|P^{-1/2}c_j\| \le d_j - c_j^T (x_r, u_r)` for every
state and input row. ``alpha`` is the largest value with both (closed form); a
:class:`~robmpc.exceptions.TighteningError` reports when none exists. Linear regulation to the
origin has :math:`t_0 = r_0 = 0`.

Recursive feasibility under set updates
---------------------------------------
If :math:`\Theta_{t+1} = E(c', \Sigma') \subseteq E(c, \Sigma) = \Theta_t` (the nesting rule
of :class:`robmpc.SetMembershipEstimator`, docs/theory.md §4.3), the shifted plan
:math:`(z_{k+1}, v_{k+1}, s_{k+1})` completed by the terminal law is feasible at :math:`t+1`:
the initial constraint holds because :math:`X_1` contains the true successor; the terminal
step by the invariance of :math:`(X_f, \bar s)`; and each stage because the bound of the new
set never exceeds that of the old one,

.. math::

    \|m + L(c' - c)\| + \|L \Sigma'^{1/2}\|_F \le \|m\| + \|L \Sigma^{1/2}\|_F,\qquad
    L = S D(z, v),

which follows (triangle inequality on the first norm) from :math:`\|L a\| + \|L M\|_F \le
\|L\|_F` for every ellipsoid :math:`E(a, M M^T)` inside the unit ball (substitute
:math:`L \leftarrow L\Sigma^{1/2}`, :math:`a = \Sigma^{-1/2}(c' - c)`,
:math:`M = \Sigma^{-1/2}\Sigma'^{1/2}`). *Proof.* :math:`E(a, MM^T) \subseteq B` means
:math:`\|a + M\zeta\| \le 1` whenever :math:`\|\zeta\| \le 1`; by the S-lemma (lossless for one
constraint) this holds iff some :math:`\lambda \ge 0` makes
:math:`\begin{bmatrix}1-\lambda & 0 & a^T\\ 0 & \lambda I & M^T\\ a & M & I\end{bmatrix}
\succeq 0`, and for :math:`0 < \lambda < 1` (the endpoints are the limits :math:`M = 0`,
:math:`a = 0`) the Schur complement of the upper-left block gives
:math:`aa^T/\mu + MM^T/(1-\mu) \preceq I` with :math:`\mu = 1 - \lambda`. Then

.. math::

    (\|La\| + \|LM\|_F)^2 \le \frac{\|La\|^2}{\mu} + \frac{\|LM\|_F^2}{1-\mu}
    = \operatorname{tr}\Big(L\big(\tfrac{aa^T}{\mu} + \tfrac{MM^T}{1-\mu}\big)L^T\Big)
    \le \operatorname{tr}(LL^T) = \|L\|_F^2,

the first step by Cauchy-Schwarz, :math:`(x + y)^2 \le (x^2/\mu + y^2/(1-\mu))(\mu + 1 -
\mu)`. :math:`\square` (A property test in ``tests/test_adaptive_mpc.py`` also checks the
inequality on random nested pairs.)

Fixed structure, changing values
--------------------------------
:class:`robmpc.Solver` updates the *values* of ``P``, ``A`` and of the cone blocks in place
(clarabel natively: ``Solver.solve(Ax=..., Gx=..., g=...)``), so every coefficient that
depends on :math:`c`, :math:`\Sigma^{1/2}`, :math:`\hat\theta` or :math:`x` is written
straight into the rows where it acts: :math:`S A(c)`, :math:`S B(c)`, :math:`S a(c)` into the
mismatch cones, the columns of :math:`S D(z, v) \Sigma^{1/2}` into the parametric cones,
:math:`S x` into the offset of the initial cone, the point-estimate model into the linear
prediction rows. The SOCP solved is the one above with two exact eliminations: the mismatch
bound :math:`r_k` is substituted into the tube row, :math:`\|S(A(c) z_k + B(c) v_k -
z_{k+1})\| \le s_{k+1} - \rho s_k - t_k - \bar w` (``info["mismatch"]`` reports the norm
at the solution), and :math:`\hat z_0 = x` is substituted into the cost and the first
prediction row (the cost's linear term and constant then depend on :math:`x`). Every block
is stored dense with explicit zeros, so the sparsity pattern never changes and the problem
is never rebuilt; :math:`P, K, \rho` are fixed offline. With ``solver="clarabel"`` the
controllers turn Clarabel's iterative refinement off by default
(:data:`CLARABEL_DEFAULT_OPTIONS`, overridable through ``solver_options``).

Estimation
----------
The set comes from :class:`robmpc.SetMembershipEstimator` (optimal bounding ellipsoids with
the nested acceptance rule) fed with :math:`y = x^+ - A_0 x - B_0 u = D(x,u)\theta + E w`
(box noise :math:`|(E w)_i| \le \sum_j |E_{ij}| \bar w_j`); the point estimate of the cost is
:class:`robmpc.ProjectedLMS` (normalized, projected onto the current set) or
:class:`robmpc.RLSPointEstimator` projected onto the set, or the set centre. Both are
updated inside :meth:`step` from the previous state and input, so the usual three-line closed
loop (:func:`robmpc.simulate`) runs the adaptive controller unchanged; :meth:`reset` restores
the prior.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_square, as_vector, check_psd
from robmpc.controllers.base import Controller, ControllerOptions, ControlStep, Plan, _Outcome
from robmpc.exceptions import (
    DimensionError,
    ModelError,
    OptionError,
    TighteningError,
    ValidationError,
)
from robmpc.ocp import constraint_rows

__all__ = [
    "AdaptiveSLMPC",
    "AdaptiveSettings",
    "AdaptiveTubeMPC",
    "StageModel",
    "TubeDesign",
]

FloatArray = NDArray[np.float64]
_NO_TERMINAL = 1.0e2

#: Clarabel options of the adaptive controllers with ``solver="clarabel"``; keys given in
#: ``solver_options`` override them. Iterative refinement is off: on the example of
#: ``benchmarks/adaptive_mpc_step.py`` (N = 10, 20; 40 closed-loop steps each) it changed
#: neither the iteration count (6-7) nor the answer (first input 5e-15, objective 2e-14
#: relative, primal residual 1e-14, dual 9e-9 with and without) and cost ~40% of the solve.
CLARABEL_DEFAULT_OPTIONS: Mapping[str, Any] = MappingProxyType(
    {"iterative_refinement_enable": False}
)


def _solver_options(solver: str, solver_options: dict[str, Any] | None) -> dict[str, Any] | None:
    """``solver_options`` on top of :data:`CLARABEL_DEFAULT_OPTIONS` (native clarabel only)."""
    if solver != "clarabel":
        return solver_options
    out = dict(CLARABEL_DEFAULT_OPTIONS)
    if solver_options is not None:
        out.update(solver_options)
    return out


PointEstimate = Literal["lms", "rls", "center"]


# ----------------------------------------------------------------------------------------------
# settings and design
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AdaptiveSettings:
    r"""Settings of the adaptive controllers (estimation and offline design).

    Attributes
    ----------
    update_set : bool
        Update the parameter set and the point estimate online (False: the non-adaptive
        robust controller with the prior set and the prior centre as the cost's model).
    point_estimate : {"lms", "rls", "center"}
        Point estimate for the cost: projected normalized LMS, RLS projected onto the set, or
        the centre of the current set.
    lms_gain : float
        Step of the normalized LMS, ``mu / (eps + ||D||_F^2)``, in (0, 2).
    criterion : {"volume", "trace"}
        Weight selection of the optimal bounding ellipsoid update.
    rho : float or None
        Contraction rate of the offline LMI (None: the smallest feasible rate by bisection).
        A rate slightly above the smallest gives a better conditioned metric.
    lmi_objective : {"condition", "logdet", "trace"}
        Shape objective of :func:`robmpc.contraction_metric`.
    lmi_solver : str
        cvxpy SDP solver of the LMI.
    iterations : int
        Successive-linearization iterations per step (:class:`AdaptiveSLMPC` only).
    first_iterations : int
        Iterations at the first step, when there is no previous plan to linearize along.
    linearization_allowance : float
        Extra disturbance in the metric added to ``w_bar`` for the linearization error
        (:class:`AdaptiveSLMPC`; 0 = none; not a certified bound).
    certified : bool
        :class:`AdaptiveSLMPC` only: the certified tube of docs/theory.md §6.2-6.3 (see the class
        docstring, "Certified mode"): certified (interval) Jacobian box for the metric LMI,
        certified Hessian bound for the linearization remainder paid as a constant allowance
        in ``w_bar``, a trust region around the linearization point and the region ``C``
        as extra tightened state rows. Default False (the sampled design).
    trust_region : float
        Certified mode: :math:`\bar\tau`, the radius in the 2-norm of ``(z_k, v_k)`` around
        the linearization point (imposed as the box :math:`\|\cdot\|_\infty \le \bar\tau /
        \sqrt{n_x + n_u}`), in the model's (scaled) coordinates. Positive.
    interval_subdivisions : int
        Certified mode: sub-boxes per state and input dimension of the interval enclosures
        (the parameter dimensions are not split: the map is affine in them). Positive.
    terminal : {"tube", "none"}
        ``"tube"``: the terminal set and level of the module docstring (a
        :class:`~robmpc.exceptions.TighteningError` if none exists). ``"none"``: no terminal
        constraint (the bounds are set to an inactive value, the structure is kept); this
        gives up the recursive-feasibility argument and is meant for nonlinear plants whose
        parametric uncertainty does not vanish at the target (the CSTR: its equilibrium
        depends on the parameters).
    """

    update_set: bool = True
    point_estimate: str = "lms"
    lms_gain: float = 0.5
    criterion: str = "volume"
    rho: float | None = None
    lmi_objective: str = "condition"
    lmi_solver: str = "CLARABEL"
    iterations: int = 1
    first_iterations: int = 3
    linearization_allowance: float = 0.0
    terminal: str = "tube"
    certified: bool = False
    trust_region: float = 0.05
    interval_subdivisions: int = 4

    def __post_init__(self) -> None:
        if not isinstance(self.certified, bool):
            raise OptionError(f"certified must be True or False, got {self.certified!r}")
        tr = self.trust_region
        if (
            isinstance(tr, bool)
            or not isinstance(tr, (int, float))
            or not (math.isfinite(tr) and tr > 0.0)
        ):
            raise OptionError(f"trust_region must be a positive finite number, got {tr!r}")
        sub = self.interval_subdivisions
        if isinstance(sub, bool) or not isinstance(sub, int) or sub < 1:
            raise OptionError(f"interval_subdivisions must be a positive integer, got {sub!r}")
        if self.terminal not in ("tube", "none"):
            raise OptionError(f"terminal must be 'tube' or 'none', got {self.terminal!r}")
        if self.point_estimate not in ("lms", "rls", "center"):
            raise OptionError(
                f"point_estimate must be 'lms', 'rls' or 'center', got {self.point_estimate!r}"
            )
        if self.criterion not in ("volume", "trace"):
            raise OptionError(f"criterion must be 'volume' or 'trace', got {self.criterion!r}")
        if not (isinstance(self.lms_gain, (int, float)) and 0.0 < self.lms_gain < 2.0):
            raise OptionError(f"lms_gain must be in (0, 2), got {self.lms_gain!r}")
        if self.rho is not None and not (0.0 <= float(self.rho) < 1.0):
            raise OptionError(f"rho must be in [0, 1), got {self.rho!r}")
        for name in ("iterations", "first_iterations"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise OptionError(f"{name} must be a positive integer, got {val!r}")
        if not (
            self.linearization_allowance >= 0.0 and math.isfinite(self.linearization_allowance)
        ):
            raise OptionError(
                f"linearization_allowance must be >= 0, got {self.linearization_allowance!r}"
            )


@dataclass(frozen=True, eq=False)
class TubeDesign:
    r"""Offline ingredients of the adaptive tube (see the module docstring).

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


@dataclass(frozen=True, eq=False)
class StageModel:
    r"""Stage-wise parameter-affine prediction model (linear, or a linearization).

    .. math::

        x_{k+1} = a_k + A_k x_k + B_k u_k + \sum_i \theta_i (d_{ik} + A_{ik} x_k + B_{ik} u_k),

    so :math:`D_k(x, u) = [d_{ik} + A_{ik} x + B_{ik} u]_i`.

    Attributes
    ----------
    A, B, a : ndarray (N, nx, nx), (N, nx, nu), (N, nx)
    Ai, Bi, di : ndarray (N, p, nx, nx), (N, p, nx, nu), (N, p, nx)
    """

    A: FloatArray
    B: FloatArray
    a: FloatArray
    Ai: FloatArray
    Bi: FloatArray
    di: FloatArray

    def at(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        r""":math:`(A_k(\theta), B_k(\theta), a_k(\theta))` for all stages."""
        A = self.A + np.einsum("i,kirc->krc", theta, self.Ai)
        B = self.B + np.einsum("i,kirc->krc", theta, self.Bi)
        a = self.a + np.einsum("i,kir->kr", theta, self.di)
        return A, B, a

    def D(self, k: int, x: FloatArray, u: FloatArray) -> FloatArray:
        """Regressor of stage ``k`` at ``(x, u)``, shape (nx, p)."""
        cols = self.di[k] + self.Ai[k] @ x + self.Bi[k] @ u
        return np.asarray(cols.T, dtype=float)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------
# the SOCP with fixed structure
# ----------------------------------------------------------------------------------------------


class _Triplets:
    """COO triplets of a sparse matrix with a fixed pattern; each block remembers its slice."""

    def __init__(self) -> None:
        self.rows: list[NDArray[np.int64]] = []
        self.cols: list[NDArray[np.int64]] = []
        self.vals: list[FloatArray] = []
        self.count = 0

    def add(self, r: ArrayLike, c: ArrayLike, val: ArrayLike) -> slice:
        r_arr = np.asarray(r, dtype=np.int64)
        rr = r_arr.ravel()
        cc = np.broadcast_to(np.asarray(c, dtype=np.int64), r_arr.shape).ravel()
        vv = np.broadcast_to(np.asarray(val, dtype=float), r_arr.shape).ravel()
        self.rows.append(rr)
        self.cols.append(cc)
        self.vals.append(np.array(vv))
        s = slice(self.count, self.count + rr.size)
        self.count += rr.size
        return s

    def labelled(self, shape: tuple[int, int]) -> tuple[sp.csc_matrix, FloatArray]:
        """CSC matrix whose data are the triplet numbers + 1, and the triplet values."""
        R = np.concatenate(self.rows) if self.rows else np.zeros(0, np.int64)
        C = np.concatenate(self.cols) if self.cols else np.zeros(0, np.int64)
        lab = sp.csc_matrix((np.arange(1, R.size + 1, dtype=float), (R, C)), shape=shape)
        lab.sort_indices()
        if lab.nnz != R.size:  # pragma: no cover - construction bug guard
            raise RuntimeError("duplicate entries in the adaptive SOCP pattern")
        vals = np.concatenate(self.vals) if self.vals else np.zeros(0)
        return lab, vals


def _grid(
    r0: NDArray[np.int64], c0: NDArray[np.int64], nr: int, nc: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Dense blocks, one per stage: r0, c0 (K,) start indices -> (K, nr, nc) index grids."""
    R_ = r0[:, None, None] + np.arange(nr)[None, :, None] + 0 * np.arange(nc)[None, None]
    C_ = c0[:, None, None] + 0 * np.arange(nr)[None, :, None] + np.arange(nc)[None, None]
    return R_, C_


class _TubeSOCP:
    r"""The SOCP of the module docstring with a fixed structure; per step only values change.

    Decision vector (:class:`robmpc.Layout`): ``z`` (N+1, nx), ``v`` (N, nu), ``s`` (N+1),
    ``t`` (N), ``zh`` (N, nx) = :math:`\hat z_1..\hat z_N` (:math:`\hat z_0 = x` is
    substituted). Cones, with the set/estimate-dependent coefficients in their values:

    * :math:`\|S z_0 - S x\| \le s_0` (offset :math:`S x`);
    * :math:`\|S A_k(c) z_k + S B_k(c) v_k - S z_{k+1} + S a_k(c)\| \le s_{k+1} - \rho s_k
      - t_k - \bar w` (the mismatch :math:`r_k` of the module docstring is the norm; its
      epigraph variable is eliminated into the tube row);
    * :math:`\|\mathrm{vec}(S D_k(z_k, v_k)\Sigma^{1/2})\| \le t_k`, rows ordered
      :math:`(j, r)`: :math:`\sum_i \Sigma^{1/2}_{ij}(S A_{ik} z_k + S B_{ik} v_k +
      S d_{ik})_r`;
    * :math:`\|S z_N - S x_r\| \le \alpha`.

    Linear rows: the point-estimate prediction (equalities; row 0 has :math:`x` in its
    bound), the tightened state and input rows, :math:`s_N \le \bar s`. The cost is
    :math:`\frac12 y^T P y + q(x)^T y + \text{const}(x)` with a constant ``P``.
    """

    def __init__(
        self,
        nx: int,
        nu: int,
        p: int,
        N: int,
        design: TubeDesign,
        S: FloatArray,
        Fx: FloatArray,
        fx: FloatArray,
        Gu: FloatArray,
        gu: FloatArray,
        Q: FloatArray,
        R: FloatArray,
        Pf: FloatArray,
        x_r: FloatArray,
        u_r: FloatArray,
        trust: bool = False,
    ) -> None:
        from robmpc.programs import SOCP, Layout, SecondOrderCone

        self.nx, self.nu, self.p, self.N = nx, nu, p, N
        self.S = S
        self.K = K = design.K
        self.rho, self.w_bar = design.rho, design.w_bar
        self.x_r, self.u_r = x_r, u_r
        lay = Layout()
        self.layout = lay
        iz = lay.add("z", (N + 1, nx))
        iv = lay.add("v", (N, nu))
        i_s = lay.add("s", N + 1)
        it = lay.add("t", N)
        izh = lay.add("zh", (N, nx))  # zh_1 .. zh_N
        n = lay.size

        def z(k: int) -> int:
            return iz.start + k * nx

        def v(k: int) -> int:
            return iv.start + k * nu

        def zh(k: int) -> int:  # k = 1..N
            return izh.start + (k - 1) * nx

        ks = np.arange(N, dtype=np.int64)
        ks1 = np.arange(1, N, dtype=np.int64)

        # ---- linear rows ----------------------------------------------------------------
        A = _Triplets()
        lo: list[FloatArray] = []
        up: list[FloatArray] = []
        m = 0
        # zh_{k+1} - (A_h - B_h K) zh_k - B_h v_k - B_h K z_k = a_h  (zh_0 = x: row 0 has
        # (A_h - B_h K) x in its bound)
        self.rows_h = slice(m, m + N * nx)
        rb = m + ks * nx
        A.add(rb[:, None] + np.arange(nx)[None], izh.start + ks[:, None] * nx + np.arange(nx), 1.0)
        R_, C_ = _grid(m + ks1 * nx, izh.start + (ks1 - 1) * nx, nx, nx)
        self.a_hzh = A.add(R_, C_, 0.0)
        R_, C_ = _grid(rb, iv.start + ks * nu, nx, nu)
        self.a_hv = A.add(R_, C_, 0.0)
        R_, C_ = _grid(rb, iz.start + ks * nx, nx, nx)
        self.a_hz = A.add(R_, C_, 0.0)
        # the three point-estimate blocks are consecutive triplets: one slice for load()
        self.a_h = slice(self.a_hzh.start, self.a_hz.stop)
        if not (self.a_hzh.stop == self.a_hv.start and self.a_hv.stop == self.a_hz.start):
            raise RuntimeError("point-estimate blocks are not contiguous")  # pragma: no cover
        lo.append(np.zeros(N * nx))
        up.append(np.zeros(N * nx))
        m += N * nx
        # F z_k + cx s_k <= f   (k = 0..N)
        mx = Fx.shape[0]
        if mx:
            kk = np.arange(N + 1, dtype=np.int64)
            rb = m + kk * mx
            R_, C_ = _grid(rb, iz.start + kk * nx, mx, nx)
            A.add(R_, C_, np.broadcast_to(Fx, (N + 1, mx, nx)))
            A.add(
                rb[:, None] + np.arange(mx)[None],
                (i_s.start + kk)[:, None] + 0 * np.arange(mx)[None],
                np.broadcast_to(design.state_row_norms, (N + 1, mx)),
            )
            lo.append(np.full((N + 1) * mx, -np.inf))
            up.append(np.tile(fx, N + 1))
            m += (N + 1) * mx
        # G v_k + cu s_k <= g   (k = 0..N-1)
        mu = Gu.shape[0]
        if mu:
            rb = m + ks * mu
            R_, C_ = _grid(rb, iv.start + ks * nu, mu, nu)
            A.add(R_, C_, np.broadcast_to(Gu, (N, mu, nu)))
            A.add(
                rb[:, None] + np.arange(mu)[None],
                (i_s.start + ks)[:, None] + 0 * np.arange(mu)[None],
                np.broadcast_to(design.input_row_norms, (N, mu)),
            )
            lo.append(np.full(N * mu, -np.inf))
            up.append(np.tile(gu, N))
            m += N * mu
        # s_N <= s_bar
        A.add([m], [i_s.start + N], 1.0)
        lo.append(np.array([-np.inf]))
        up.append(np.array([design.s_bar]))
        m += 1
        # trust region (certified mode): xi_bar_k - delta <= (z_k, v_k) <= xi_bar_k + delta,
        # rows (k, [z_k; v_k]); the bounds are written every step (set_trust_region)
        self.rows_trust: slice | None = None
        if trust:
            nzv = nx + nu
            self.rows_trust = slice(m, m + N * nzv)
            rb = m + ks * nzv
            A.add(
                rb[:, None] + np.arange(nx)[None], iz.start + ks[:, None] * nx + np.arange(nx), 1.0
            )
            A.add(
                rb[:, None] + nx + np.arange(nu)[None],
                iv.start + ks[:, None] * nu + np.arange(nu),
                1.0,
            )
            lo.append(np.full(N * nzv, -1.0))
            up.append(np.full(N * nzv, 1.0))
            m += N * nzv
        labA, self.vals = A.labelled((m, n))
        self.perm = (labA.data - 1.0).astype(np.int64)
        self._indices, self._indptr = labA.indices.copy(), labA.indptr.copy()
        self.shape = (m, n)
        self.l = np.concatenate(lo)
        self.u = np.concatenate(up)

        # ---- cone rows (stacked; cone i is a contiguous row range, its first row is "t") ---
        C = _Triplets()
        ranges: list[tuple[int, int]] = []
        g_parts: list[FloatArray] = []
        mc = 0
        # ||S z_0 - S x|| <= s_0
        C.add([mc], [i_s.start], 1.0)
        R_, C_ = _grid(np.array([mc + 1]), np.array([z(0)]), nx, nx)
        C.add(R_, C_, -S[None])
        self.g_0 = slice(mc + 1, mc + 1 + nx)
        ranges.append((mc, mc + 1 + nx))
        g_parts.append(np.zeros(1 + nx))
        mc += 1 + nx
        # mismatch: ||S A_k(c) z_k + S B_k(c) v_k - S z_{k+1} + S a_k(c)||
        #           <= s_{k+1} - rho s_k - t_k - w_bar
        d = 1 + nx
        rb = mc + ks * d
        C.add(rb, i_s.start + ks + 1, 1.0)
        C.add(rb, i_s.start + ks, -design.rho)
        C.add(rb, it.start + ks, -1.0)
        R_, C_ = _grid(rb + 1, iz.start + ks * nx, nx, nx)
        self.c_rz = C.add(R_, C_, 0.0)
        R_, C_ = _grid(rb + 1, iv.start + ks * nu, nx, nu)
        self.c_rv = C.add(R_, C_, 0.0)
        R_, C_ = _grid(rb + 1, iz.start + (ks + 1) * nx, nx, nx)
        C.add(R_, C_, np.broadcast_to(-S, (N, nx, nx)))
        self.g_r = (rb[:, None] + 1 + np.arange(nx)[None]).ravel()
        for k in range(N):
            ranges.append((int(rb[k]), int(rb[k]) + d))
            g_parts.append(np.concatenate([[-design.w_bar], np.zeros(nx)]))
        mc += N * d
        # parametric term: ||vec(S D_k(z_k, v_k) Sigma^{1/2})|| <= t_k, rows (j, r)
        d = 1 + nx * p
        rb = mc + ks * d
        C.add(rb, it.start + ks, 1.0)
        R_, C_ = _grid(rb + 1, iz.start + ks * nx, nx * p, nx)
        self.c_tz = C.add(R_, C_, 0.0)
        R_, C_ = _grid(rb + 1, iv.start + ks * nu, nx * p, nu)
        self.c_tv = C.add(R_, C_, 0.0)
        self.g_t = (rb[:, None] + 1 + np.arange(nx * p)[None]).ravel()
        for k in range(N):
            ranges.append((int(rb[k]), int(rb[k]) + d))
            g_parts.append(np.zeros(d))
        mc += N * d
        # terminal: ||S z_N - S x_r|| <= alpha
        R_, C_ = _grid(np.array([mc + 1]), np.array([z(N)]), nx, nx)
        C.add(R_, C_, S[None])
        ranges.append((mc, mc + 1 + nx))
        g_parts.append(np.concatenate([[design.alpha], -S @ x_r]))
        mc += 1 + nx
        labC, self.cvals = C.labelled((mc, n))
        labC_r = labC.tocsr()
        cperm: list[NDArray[np.int64]] = []
        cpatterns = []
        for a, b in ranges:
            sub = labC_r[a:b].tocsc()
            sub.sort_indices()
            cperm.append((sub.data - 1.0).astype(np.int64))
            cpatterns.append((sub.indices.astype(np.int64), sub.indptr.astype(np.int64), sub.shape))
        self.cperm = np.concatenate(cperm)
        self.gvec = np.concatenate(g_parts)

        # ---- cost ------------------------------------------------------------------------
        # stage 0: uh_0 = v_0 + K z_0 - K x (zh_0 = x); stages k >= 1: uh_k = M [v_k; zh_k;
        # z_k] with M = [I, -K, K]. q and the constant are affine / quadratic in (x, x_r, u_r).
        Pm = sp.lil_matrix((n, n))
        Lx = np.zeros((n, nx))
        Lu = np.zeros((n, nu))
        Lxx = np.zeros((n, nx))
        Wsum = np.zeros((nx, nx))  # weights of zh_1..zh_N
        for k in range(1, N + 1):
            W = Q if k < N else Pf
            sl = slice(zh(k), zh(k) + nx)
            Pm[sl, sl] = Pm[sl, sl].toarray() + 2.0 * W
            Lx[sl] += -2.0 * W
            Wsum += W
        idx0 = np.concatenate([np.arange(v(0), v(0) + nu), np.arange(z(0), z(0) + nx)])
        M0 = np.hstack([np.eye(nu), K])
        Pm[np.ix_(idx0, idx0)] = Pm[np.ix_(idx0, idx0)].toarray() + 2.0 * M0.T @ R @ M0
        Lu[idx0] += -2.0 * M0.T @ R
        Lxx[idx0] += -2.0 * M0.T @ R @ K
        M = np.hstack([np.eye(nu), -K, K])
        for k in range(1, N):
            idx = np.concatenate(
                [
                    np.arange(v(k), v(k) + nu),
                    np.arange(zh(k), zh(k) + nx),
                    np.arange(z(k), z(k) + nx),
                ]
            )
            Pm[np.ix_(idx, idx)] = Pm[np.ix_(idx, idx)].toarray() + 2.0 * M.T @ R @ M
            Lu[idx] += -2.0 * M.T @ R
        self._Lx, self._Lu, self._Lxx = Lx, Lu, Lxx
        self._rows0 = np.flatnonzero(np.any(Lxx != 0.0, axis=1))  # only (v_0, z_0) depend on x
        self._Lxx0 = Lxx[self._rows0]
        self._target_key: tuple[bytes, bytes] | None = None
        self._Qh, self._Rh = _sqrtm_psd(Q), _sqrtm_psd(R)
        self._W = np.vstack([self._Qh, self._Rh @ K])
        self._w_target = np.zeros(nx + nu)
        self._q_target = np.zeros(n)
        self._c_target = 0.0
        self._Wsum, self._RN, self._Q, self._R = Wsum, N * R, Q, R
        qv, self.objective_constant = self.cost_terms(np.zeros(nx), x_r, u_r)
        Pc = sp.csc_matrix(Pm)

        cones = []
        k0 = 0
        for (a, b), (ind, ptr, shp) in zip(ranges, cpatterns):
            nnz = int(ptr[-1])
            G = sp.csc_matrix((self.cvals[self.cperm[k0 : k0 + nnz]], ind, ptr), shape=shp)
            cones.append(SecondOrderCone(G, self.gvec[a:b]))
            k0 += nnz
        self.program = SOCP(Pc, qv, self.matrix(), self.l, self.u, cones)
        prog = self.program
        if not (
            np.array_equal(prog.A.indices, self._indices)
            and np.array_equal(prog.A.indptr, self._indptr)
            and all(
                np.array_equal(c.G.indices, ind) and np.array_equal(c.G.indptr, ptr)
                for c, (ind, ptr, _) in zip(prog.cones, cpatterns)
            )
        ):  # pragma: no cover - the program must keep the patterns and their order
            raise RuntimeError("the SOCP changed the constraint pattern")
        self._prep_key: StageModel | None = None
        self._prep: tuple[FloatArray, ...] = ()
        # (stage model, centre bytes, sqrt-shape bytes) of the cone values the solver holds;
        # load() sets pending_key when it wrote new ones (the caller uploads Gx, then commits)
        self.cone_key: tuple[Any, bytes, bytes] | None = None
        self.pending_key: tuple[Any, bytes, bytes] | None = None

    def set_trust_region(self, Z: FloatArray, V: FloatArray, delta: float) -> None:
        r"""Bounds :math:`|(z_k, v_k) - (\bar z_k, \bar v_k)|_\infty \le \delta` (``k < N``)."""
        if self.rows_trust is None:  # pragma: no cover - only built in certified mode
            raise RuntimeError("this SOCP has no trust-region rows")
        centre = np.hstack([Z[: self.N], V[: self.N]]).ravel()
        self.l[self.rows_trust] = centre - delta
        self.u[self.rows_trust] = centre + delta

    def Gx_pending(self) -> FloatArray | None:
        """The cone matrix values if :meth:`load` changed them since the last commit."""
        return None if self.pending_key is None else self.Gx()

    def commit(self) -> None:
        """The solver now holds the values of the last :meth:`load`."""
        if self.pending_key is not None:
            self.cone_key, self.pending_key = self.pending_key, None

    def matrix(self) -> sp.csc_matrix:
        return sp.csc_matrix((self.vals[self.perm], self._indices, self._indptr), shape=self.shape)

    def cost_terms(
        self, x: FloatArray, x_r: FloatArray, u_r: FloatArray
    ) -> tuple[FloatArray, float]:
        r"""Linear cost ``q`` and objective constant at the state ``x`` for the target.

        With :math:`\hat z_0 = x` substituted, the constant holds
        :math:`\|x - x_r\|_Q^2 + \sum_{k \ge 1}\|x_r\|_{W_k}^2 + N\|u_r\|_R^2` and the
        :math:`x`-parts of :math:`\|v_0 + K z_0 - K x - u_r\|_R^2`. The target parts are
        computed once per target; per state only the rows of :math:`(v_0, z_0)` change.
        """
        key = (x_r.tobytes(), u_r.tobytes())
        if self._target_key != key:
            self._q_target = self._Lx @ x_r + self._Lu @ u_r
            self._c_target = float(
                x_r @ self._Wsum @ x_r + u_r @ self._RN @ u_r - u_r @ self._R @ u_r
            )
            self._w_target = np.concatenate([-self._Qh @ x_r, self._Rh @ u_r])
            self._target_key = key
        q = self._q_target.copy()
        q[self._rows0] += self._Lxx0 @ x
        # ||x - x_r||_Q^2 + ||K x + u_r||_R^2 as the squared norm of [Q^1/2 (x - x_r);
        # R^1/2 (K x + u_r)] = W x + w (a sum of squares: no cancellation)
        w = self._W @ x + self._w_target
        return q, self._c_target + float(w @ w)

    def _prepare(self, tube: StageModel) -> tuple[FloatArray, ...]:
        r"""Metric-scaled, flattened stage data (cached per StageModel object).

        Also the point-estimate prediction rows as affine maps of :math:`\hat\theta`: with
        ``w = [1, theta]``, ``w @ H`` are the values of the blocks ``(B_h K - A_h)_{1..N-1},
        -B_h, -B_h K`` (contiguous in the value array) followed by the offsets ``a_h``, and
        ``w @ M0`` (rows reshaped) is :math:`A_h - B_h K` of stage 0 (its product with ``x``
        goes into the first bound).
        """
        if self._prep_key is tube:
            return self._prep
        S, K = self.S, self.K
        N, nx, nu, p = self.N, self.nx, self.nu, self.p
        SA = np.matmul(S, tube.A).reshape(N, nx * nx)
        SB = np.matmul(S, tube.B).reshape(N, nx * nu)
        Sa = tube.a @ S.T
        SAi = np.matmul(S, tube.Ai).reshape(N, p, nx * nx)
        SBi = np.matmul(S, tube.Bi).reshape(N, p, nx * nu)
        Sdi = tube.di @ S.T  # (N, p, nx)

        def blocks(A: FloatArray, B: FloatArray) -> FloatArray:
            BK = np.matmul(B, K)
            return np.concatenate([(BK[1:] - A[1:]).ravel(), -B.ravel(), -BK.ravel()])

        # rows [theta = 0 part; coefficients of theta_i] of [prediction values | offsets a_h]
        H = np.stack(
            [np.concatenate([blocks(tube.A, tube.B), tube.a.ravel()])]
            + [
                np.concatenate([blocks(tube.Ai[:, i], tube.Bi[:, i]), tube.di[:, i].ravel()])
                for i in range(p)
            ]
        )
        # rows (i, r) of [A_h - B_h K at theta = 0; its coefficients of theta_i], stage 0
        M0 = np.concatenate(
            [(tube.A[0] - tube.B[0] @ K)[None], tube.Ai[0] - np.matmul(tube.Bi[0], K)]
        ).reshape((p + 1) * nx, nx)
        self._prep = (SA, SB, Sa, SAi, SBi, Sdi, H, M0)
        self._prep_key = tube
        return self._prep

    def load(
        self,
        tube: StageModel,
        center: FloatArray,
        sqrt_shape: FloatArray,
        theta_hat: FloatArray,
        x: FloatArray,
    ) -> None:
        r"""Write the values that depend on the set, the point estimate, the stage model and x.

        Mismatch cones get ``S A_k(c)``, ``S B_k(c)`` and the offset ``S a_k(c)``; rows
        ``(k, j, r)`` of the parametric cones get :math:`\sum_i \Sigma^{1/2}_{ij} (S
        A_{ik})_r` (and the same for ``B`` and ``d``); the prediction rows get the
        point-estimate model; the initial cone the offset :math:`S x`. Only values change:
        every block is stored dense, explicit zeros included.
        """
        SA, SB, Sa, SAi, SBi, Sdi, H, M0 = self._prepare(tube)
        g = self.gvec
        key = (tube, center.tobytes(), sqrt_shape.tobytes())
        if self.cone_key is None or not (
            self.cone_key[0] is tube and self.cone_key[1:] == key[1:]
        ):  # the set (or the stage model) changed: new cone matrix values
            self.cone_key = None  # until commit(): an interrupted upload is redone next time
            cv = self.cvals
            cv[self.c_rz] = (SA + center @ SAi).ravel()
            cv[self.c_rv] = (SB + center @ SBi).ravel()
            g[self.g_r] = (Sa + center @ Sdi).ravel()
            ShT = sqrt_shape.T
            cv[self.c_tz] = np.matmul(ShT, SAi).ravel()
            cv[self.c_tv] = np.matmul(ShT, SBi).ravel()
            g[self.g_t] = np.matmul(ShT, Sdi).ravel()
            self.pending_key = key
        else:
            self.pending_key = None
        g[self.g_0] = self.S @ x
        # cost model with the point estimate: prediction rows affine in theta_hat
        w = np.concatenate([[1.0], theta_hat])
        hv = w @ H
        nh = self.a_h.stop - self.a_h.start
        self.vals[self.a_h] = hv[:nh]
        ah = hv[nh:]
        ah[: self.nx] += w @ (M0 @ x).reshape(self.p + 1, self.nx)
        self.l[self.rows_h] = ah
        self.u[self.rows_h] = ah

    def Ax(self) -> FloatArray:
        return np.asarray(self.vals[self.perm])

    def Gx(self) -> FloatArray:
        return np.asarray(self.cvals[self.cperm])

    def mismatch(
        self, parts: dict[str, FloatArray], tube: StageModel, center: FloatArray
    ) -> FloatArray:
        r""":math:`r_k = \|S(A_k(c) z_k + B_k(c) v_k + a_k(c) - z_{k+1})\|` of a solution."""
        A, B, a = tube.at(center)
        Z, V = parts["z"], parts["v"]
        e = np.einsum("kij,kj->ki", A, Z[:-1]) + np.einsum("kij,kj->ki", B, V) + a - Z[1:]
        return np.asarray(np.linalg.norm(e @ self.S.T, axis=1))


# ----------------------------------------------------------------------------------------------
# controller base
# ----------------------------------------------------------------------------------------------


@dataclass
class _History:
    theta_hat: list[FloatArray] = field(default_factory=list)
    centers: list[FloatArray] = field(default_factory=list)
    shapes: list[FloatArray] = field(default_factory=list)
    tube: list[FloatArray] = field(default_factory=list)
    param_terms: list[FloatArray] = field(default_factory=list)


class _AdaptiveBase(Controller):
    """Shared machinery: estimator, point estimate, the SOCP, step/reset."""

    settings: AdaptiveSettings
    design: TubeDesign
    N: int
    p: int
    x_r: FloatArray
    u_r: FloatArray
    _cost_target: tuple[FloatArray, FloatArray] | None = None

    # -- set up --------------------------------------------------------------------------------
    def _init_common(
        self,
        model: Any,
        horizon: int,
        prior: Any,
        w_bound: Any,
        state_set: Any,
        input_set: Any,
        Q: ArrayLike | None,
        R: ArrayLike | None,
        settings: AdaptiveSettings | None,
        options: ControllerOptions,
    ) -> None:
        """Checks and data shared by the constructors (``model`` is already type-checked).

        ``Q`` / ``R`` default to identities and ``settings`` to ``AdaptiveSettings()``.
        """
        self.model = model
        nx, nu, p = model.nx, model.nu, model.ntheta
        E = np.asarray(model.E, dtype=float)
        Q = np.eye(nx) if Q is None else Q
        R = np.eye(nu) if R is None else R
        settings = settings or AdaptiveSettings()
        Controller.__init__(self, options)
        if not isinstance(settings, AdaptiveSettings):
            raise OptionError(
                f"settings must be an AdaptiveSettings, got {type(settings).__name__}"
            )
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or horizon < 1:
            raise ValidationError(f"horizon must be a positive integer, got {horizon!r}")
        self.settings = settings
        self.nx, self.nu, self.p, self.horizon = nx, nu, p, int(horizon)
        self.N = int(horizon)
        self.prior_center, self.prior_shape = _prior(prior, p)
        self.E = E
        self.w_box = _w_bound(w_bound, E.shape[1])
        self.noise_box = np.abs(E) @ self.w_box  # |(E w)_i| <= noise_box_i
        self.Fx, self.fx = _rows_or_empty("state_set", state_set, nx)
        self.Gu, self.gu = _rows_or_empty("input_set", input_set, nu)
        self.Q = check_psd("Q", as_square("Q", Q, nx))
        self.R = as_square("R", R, nu)
        lam = np.linalg.eigvalsh(0.5 * (self.R + self.R.T))
        if lam[0] <= 0:
            raise ValidationError("R must be positive definite")
        half = np.sqrt(np.diag(self.prior_shape))
        self.theta_box = (self.prior_center - half, self.prior_center + half)

    def _finish_setup(self, P_terminal: ArrayLike | None) -> None:
        d = self.design
        self.K = d.K
        self.S = _sqrtm_psd(d.P)
        if P_terminal is None:
            Pf = self._default_terminal_weight()
        else:
            Pf = check_psd("P_terminal", as_square("P_terminal", P_terminal, self.nx))
        self.P_terminal = Pf
        self.socp = _TubeSOCP(
            self.nx,
            self.nu,
            self.p,
            self.N,
            d,
            self.S,
            self.Fx,
            self.fx,
            self.Gu,
            self.gu,
            self.Q,
            self.R,
            Pf,
            self.x_r,
            self.u_r,
            trust=self.settings.certified,
        )
        self._make_solver()
        self.reset()

    def _rebuild_solvers(self) -> None:
        """An own copy of the SOCP (its cone values are tracked per solver) and its solver."""
        self.socp = copy.deepcopy(self.socp)
        self._make_solver()

    def _make_solver(self) -> None:
        """Set up the SOCP solver from :attr:`options` (clarabel gets its default options)."""
        from robmpc.backends import Solver

        opts = self.options
        name, kwargs = opts.backend(self.socp.program, "sparse")
        kwargs["options"] = _solver_options(name, opts.solver_options)
        self.solver = Solver(self.socp.program, name, **kwargs)

    def _default_terminal_weight(self) -> FloatArray:
        from robmpc.lqr import dlqr

        A, B = self._nominal_AB()
        try:
            _, Pf, _ = dlqr(A, B, self.Q + 1e-9 * np.eye(self.nx), self.R)
        except Exception:
            import scipy.linalg

            AK = A - B @ self.design.K
            Pf = scipy.linalg.solve_discrete_lyapunov(
                AK.T, self.Q + self.design.K.T @ self.R @ self.design.K
            )
        return np.asarray(0.5 * (Pf + Pf.T))

    def _nominal_AB(self) -> tuple[FloatArray, FloatArray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _make_estimators(self) -> None:
        from robmpc.estimation import ProjectedLMS, RLSPointEstimator, SetMembershipEstimator

        self.estimator = SetMembershipEstimator(
            (self.prior_center, self.prior_shape),
            self.noise_box,
            criterion=self.settings.criterion,  # type: ignore[arg-type]
            nested=True,
            scale=self._estimator_scale(),
        )
        pe = self.settings.point_estimate
        self._lms = (
            ProjectedLMS(self.prior_center, self.settings.lms_gain, self.estimator, normalized=True)
            if pe == "lms"
            else None
        )
        self._rls = RLSPointEstimator(self.prior_center, self.prior_shape) if pe == "rls" else None
        self._theta_hat = self.prior_center.copy()

    def _estimator_scale(self) -> FloatArray | None:
        return None

    def reset(self) -> None:
        """Forget the plan and restore the prior set and point estimate (new closed-loop run)."""
        Controller.reset(self)
        self._make_estimators()
        self._prev: tuple[FloatArray, FloatArray] | None = None
        self.history = _History()
        self._set_center = self.prior_center.copy()
        self._set_shape = self.prior_shape.copy()
        self._sqrt_shape = _sqrtm_psd(self._set_shape)
        self._fixed_set = False
        self._n_set_updates = 0

    # -- estimation ----------------------------------------------------------------------------
    def _regression(
        self, x: FloatArray, u: FloatArray, x_next: FloatArray
    ) -> tuple[FloatArray, FloatArray]:  # pragma: no cover
        raise NotImplementedError

    def observe(self, x: ArrayLike, u: ArrayLike, x_next: ArrayLike) -> bool:
        """Update the set and the point estimate with one transition ``(x, u) -> x_next``.

        Called by :meth:`step` automatically; call it directly only when driving the
        estimator by hand. Returns whether the controller's set changed.
        """
        xv = as_vector("x", x, self.nx)
        uv = as_vector("u", u, self.nu)
        xn = as_vector("x_next", x_next, self.nx)
        G, y = self._regression(xv, uv, xn)
        changed = False
        if self.settings.update_set and not self._fixed_set:
            res = self.estimator.update(G, y)
            if res.accepted:
                self._set_center = np.asarray(self.estimator.center, dtype=float)
                self._set_shape = np.asarray(self.estimator.shape, dtype=float)
                self._sqrt_shape = _sqrtm_psd(self._set_shape)
                self._n_set_updates += 1
                changed = True
            pe = self.settings.point_estimate
            if pe == "lms" and self._lms is not None:
                self._theta_hat = self._lms.update(G, y)
            elif pe == "rls" and self._rls is not None:
                from robmpc.estimation import project_onto_ellipsoid

                th = self._rls.update(G, y)
                self._theta_hat = project_onto_ellipsoid(th, self.estimator.set)
            else:
                self._theta_hat = self._set_center.copy()
        return changed

    def set_parameter_set(
        self, center: ArrayLike, shape: ArrayLike, *, freeze: bool = True
    ) -> None:
        """Impose the parameter set ``E(center, shape)`` (studies of the feasible region).

        The set must lie inside the prior (the offline metric is valid only there; checked
        exactly). With ``freeze`` the online update is switched off until :meth:`reset`.
        """
        from robmpc.sets import Ellipsoid

        c = as_vector("center", center, self.p)
        Sm = check_psd("shape", as_square("shape", shape, self.p))
        prior = Ellipsoid(self.prior_center, self.prior_shape)
        if not prior.contains_ellipsoid(Ellipsoid(c, Sm), tol=1e-9):
            raise ValidationError("the parameter set must lie inside the prior ellipsoid")
        self._set_center, self._set_shape = c, Sm
        self._sqrt_shape = _sqrtm_psd(Sm)
        self._theta_hat = c.copy()
        self._fixed_set = bool(freeze)

    # -- properties ----------------------------------------------------------------------------
    @property
    def parameter_set(self) -> Any:
        """The parameter set the controller currently uses (:class:`robmpc.Ellipsoid`)."""
        from robmpc.sets import Ellipsoid

        return Ellipsoid(self._set_center, self._set_shape)

    @property
    def theta_hat(self) -> FloatArray:
        """Current point estimate (the cost's model)."""
        return self._theta_hat.copy()

    @property
    def n_set_updates(self) -> int:
        """Number of accepted (nested) set updates since :meth:`reset`."""
        return self._n_set_updates

    # -- the step ------------------------------------------------------------------------------
    def step(
        self,
        x: ArrayLike,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """Update the estimates with the last transition, then solve and return the input.

        References are fixed at construction (``x_ref``, ``u_ref``); passing others raises
        :class:`~robmpc.exceptions.OptionError`.
        """
        if state_reference is not None or input_reference is not None:
            raise OptionError(
                f"{type(self).__name__} regulates to the fixed target given at construction; "
                "time-varying references are not supported"
            )
        xv = as_vector("x", x, self.nx)
        t0 = time.perf_counter()
        if self._prev is not None:
            self.observe(self._prev[0], self._prev[1], xv)
        t_est = time.perf_counter() - t0
        res = Controller.step(self, xv)
        res.info["estimator_time"] = t_est
        self._prev = (xv, np.asarray(res.u, dtype=float))
        h = self.history
        h.theta_hat.append(self._theta_hat.copy())
        h.centers.append(self._set_center.copy())
        h.shapes.append(self._set_shape.copy())
        return res

    def _stage_model(
        self, x: FloatArray, guess: tuple[FloatArray, FloatArray] | None = None
    ) -> StageModel:  # pragma: no cover - abstract
        raise NotImplementedError

    def _solve_once(self, x: FloatArray, tube: StageModel) -> tuple[Any, dict[str, FloatArray]]:
        soc = self.socp
        soc.load(tube, self._set_center, self._sqrt_shape, self._theta_hat, x)
        target = self._cost_target if self._cost_target is not None else (self.x_r, self.u_r)
        q, soc.objective_constant = soc.cost_terms(x, *target)
        # the cone matrices change only with the set / stage model; g (S x) every step
        sol = self.solver.solve(
            q=q, l=soc.l, u=soc.u, Ax=soc.Ax(), Gx=soc.Gx_pending(), g=soc.gvec, warm_start=False
        )
        soc.commit()
        parts = soc.layout.unpack(sol.x) if sol.x is not None else {}
        return sol, parts

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        iters = (
            self.settings.iterations
            if self._last_plan is not None
            else self.settings.first_iterations
        )
        iters = iters if self._iterative else 1
        solve_time = 0.0
        sol: Any = None
        parts: dict[str, FloatArray] = {}
        guess: tuple[FloatArray, FloatArray] | None = None
        for _ in range(iters):
            tube = self._stage_model(x, guess)
            sol, parts = self._solve_once(x, tube)
            solve_time += float(sol.solve_time) if sol.solve_time == sol.solve_time else 0.0
            if not sol.status.is_success or sol.x is None:
                break
            guess = (parts["z"].copy(), parts["v"].copy())
        info: dict[str, Any] = {"iterations": sol.iterations, "solver_wall_time": sol.wall_time}
        if not sol.status.is_success or sol.x is None:
            return _Outcome(sol.status, None, solve_time, info)
        Z, V = parts["z"].copy(), parts["v"].copy()
        info["tube"] = parts["s"].copy()
        info["param_terms"] = parts["t"].copy()
        info["mismatch"] = self.socp.mismatch(parts, tube, self._set_center)
        self._last_tube = (tube, Z, V)
        self.history.tube.append(parts["s"].copy())
        self.history.param_terms.append(parts["t"].copy())
        cost = float(sol.objective) + self.socp.objective_constant
        plan = Plan(states=Z, inputs=V, solution=sol, cost_fn=lambda _plan: cost)
        return _Outcome(sol.status, plan, solve_time, info)

    _iterative = False

    def _terminal_step(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        v = self.u_r - self.design.K @ (z - self.x_r)
        return v, self._nominal_successor(z, v)

    def _nominal_successor(self, z: FloatArray, v: FloatArray) -> FloatArray:  # pragma: no cover
        raise NotImplementedError

    def _input_rows(self) -> tuple[FloatArray, FloatArray] | None:
        """``U = {u : Gu u <= gu}`` (the ``input_set`` given at construction)."""
        return (self.Gu, self.gu) if self.Gu.shape[0] else None

    # -- analysis ------------------------------------------------------------------------------
    def is_feasible(self, x: ArrayLike) -> bool:
        """Whether the SOCP is feasible at ``x`` with the current set (no state is changed)."""
        xv = as_vector("x", x, self.nx)
        tube = self._stage_model(xv)
        sol, _ = self._solve_once(xv, tube)
        return bool(sol.status.is_success)

    def tube_sizes(
        self,
        states: ArrayLike,
        inputs: ArrayLike,
        *,
        shape: ArrayLike | None = None,
        stage_model: StageModel | None = None,
    ) -> FloatArray:
        r"""Tube sizes of a fixed nominal plan under the set shape ``shape`` (default current).

        :math:`\sigma_0 = 0`, :math:`\sigma_{k+1} = \rho\sigma_k + \|S D_k(z_k, v_k)
        \Sigma^{1/2}\|_F + \bar w` (the mismatch is taken as zero): the part of the tightening
        that the set determines. The margins of state row :math:`j` at stage :math:`k` are
        ``design.state_row_norms[j] * sigma[k]``.
        """
        Z = as_matrix("states", states, (self.N + 1, self.nx))
        V = as_matrix("inputs", inputs, (self.N, self.nu))
        Sig = self._set_shape if shape is None else as_square("shape", shape, self.p)
        Sh = _sqrtm_psd(np.asarray(Sig, dtype=float))
        tube = stage_model if stage_model is not None else self._stage_model(Z[0])
        d = self.design
        sig = np.zeros(self.N + 1)
        for k in range(self.N):
            t = float(np.linalg.norm(self.S @ tube.D(k, Z[k], V[k]) @ Sh))
            sig[k + 1] = d.rho * sig[k] + t + d.w_bar
        return sig

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(nx={self.nx}, nu={self.nu}, ntheta={self.p}, N={self.N}, "
            f"solver={self.options.solver!r}, rho={self.design.rho:.4g}, "
            f"set_updates={self._n_set_updates})"
        )


# ----------------------------------------------------------------------------------------------
# linear
# ----------------------------------------------------------------------------------------------


class AdaptiveTubeMPC(_AdaptiveBase):
    r"""Robust adaptive tube MPC for linear parameter-affine systems (one SOCP per step).

    Lorenzen, Cannon, Allgöwer, *Automatica* 103:461-471, 2019; Köhler, Andina, Soloperto,
    Müller, Allgöwer, IEEE CDC 2019; Guay, Adetola, DeHaan (IET 2015), Algorithm 7.2.1 for the
    nested set updates. The optimal control problem, the tube, the terminal set and the
    recursive-feasibility argument are in the module docstring (:mod:`robmpc.controllers.adaptive`).
    Regulation to the origin.

    Parameters
    ----------
    model : LinearParameterAffineModel
        :math:`x^+ = A(\theta)x + B(\theta)u + E w`.
    prior : robmpc.Ellipsoid or (center, shape)
        Prior parameter set :math:`\Theta_0 = E(c_0, \Sigma_0)` (must contain the true
        parameter); dimension ``model.ntheta``, shape symmetric positive definite.
    w_bound : float or array_like (nw,)
        Disturbance box :math:`|w_i| \le \bar w_i` (positive); the set estimator uses it as
        the noise bound.
    state_set, input_set : robmpc.Polytope, optional
        Constraints :math:`F x \le f`, :math:`G u \le g` (the origin must be interior).
    Q, R : array_like
        Stage weights of the cost's (point-estimate) prediction.
    horizon : int
        :math:`N`.
    P_terminal : array_like, optional
        Terminal weight (default: the LQR Riccati matrix of the prior-centre model).
    metric : robmpc.ContractionMetric, optional
        Offline :math:`P, K, \rho`. Default: :func:`robmpc.contraction_metric` at the vertices
        of the box :math:`c_0 \pm \sqrt{\mathrm{diag}\,\Sigma_0}`, which contains the prior.
        A given metric must be valid on that box (the certified rate is rechecked there).
    settings : AdaptiveSettings
    solver : str
        SOCP backend (default ``"clarabel"``; ``"cvxpy:CLARABEL"`` etc. also work).
    on_failure : {"fallback", "raise"}
    eps_abs, eps_rel, max_iter, time_limit, preset, solver_options
        Solver options (:class:`robmpc.ControllerOptions`). With ``solver="clarabel"`` the
        native options start from :data:`CLARABEL_DEFAULT_OPTIONS` (iterative refinement
        off); ``solver_options={"iterative_refinement_enable": True}`` restores Clarabel's
        default. ``preset`` and the tolerances are applied as usual.

    Attributes
    ----------
    design : TubeDesign
    socp : the program builder (``socp.program`` is the :class:`robmpc.SOCP` set up once)
    solver : robmpc.Solver
    estimator : robmpc.SetMembershipEstimator
    history : per-step point estimates, set centres and shapes, planned tubes

    Raises
    ------
    DimensionError
        Prior of the wrong dimension, wrong weights or sets.
    ValidationError
        Non-PD prior, non-positive noise bound, bad horizon.
    TighteningError
        No contraction metric on the box, or no terminal set.
    """

    def __init__(
        self,
        model: Any,
        prior: Any,
        w_bound: float | ArrayLike,
        *,
        state_set: Any = None,
        input_set: Any = None,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        horizon: int = 10,
        P_terminal: ArrayLike | None = None,
        metric: Any = None,
        settings: AdaptiveSettings | None = None,
        solver: str = "clarabel",
        on_failure: str = "fallback",
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        from robmpc.models import LinearParameterAffineModel

        if not isinstance(model, LinearParameterAffineModel):
            raise ModelError(
                "model must be a robmpc.LinearParameterAffineModel (for nonlinear "
                f"parameter-affine models use AdaptiveSLMPC), got {type(model).__name__}"
            )
        opts = ControllerOptions.from_keywords(
            solver=solver,
            on_failure=on_failure,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            time_limit=time_limit,
            preset=preset,
            solver_options=_solver_options(solver, solver_options),
        )
        self._init_common(
            model, horizon, prior, w_bound, state_set, input_set, Q, R, settings, opts
        )
        if self.settings.certified:
            raise OptionError(
                "settings.certified is for AdaptiveSLMPC (nonlinear plants); the tube of "
                "AdaptiveTubeMPC is already exact for linear parameter-affine plants"
            )
        nx, nu, p = self.nx, self.nu, self.p
        self.x_r = np.zeros(nx)
        self.u_r = np.zeros(nu)
        lo, hi = self.theta_box
        thv = _box_vertices(lo, hi)
        Av = np.stack([model.A_of(th) for th in thv])
        Bv = np.stack([model.B_of(th) for th in thv])
        self.metric = metric if metric is not None else _lmi(Av, Bv, self.settings)
        self.design = _design(
            self.metric, Av, Bv, self, self._param_map_linear, r0=0.0, t0=0.0, allowance=0.0
        )
        N = self.N
        self._tube_model = StageModel(
            A=np.broadcast_to(model.A0, (N, nx, nx)).copy(),
            B=np.broadcast_to(model.B0, (N, nx, nu)).copy(),
            a=np.zeros((N, nx)),
            Ai=np.broadcast_to(model.A_list, (N, p, nx, nx)).copy(),
            Bi=np.broadcast_to(model.B_list, (N, p, nx, nu)).copy(),
            di=np.zeros((N, p, nx)),
        )
        self._finish_setup(P_terminal)

    def _param_map_linear(self, Sinv: FloatArray) -> FloatArray:
        """Matrix of zeta -> vec(S D(S^-1 zeta, -K S^-1 zeta) Sigma0^{1/2})."""
        m = self.model
        Sh0 = _sqrtm_psd(self.prior_shape)
        cols = []
        for j in range(self.nx):
            zc = Sinv[:, j]
            D = m.D(zc, -self.metric.K @ zc)
            cols.append((_sqrtm_psd(self.metric.P) @ D @ Sh0).ravel())
        return np.stack(cols, axis=1)

    def _nominal_AB(self) -> tuple[FloatArray, FloatArray]:
        return self.model.A_of(self.prior_center), self.model.B_of(self.prior_center)

    def _regression(
        self, x: FloatArray, u: FloatArray, x_next: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        m = self.model
        return m.D(x, u), x_next - m.A0 @ x - m.B0 @ u

    def _stage_model(self, x: FloatArray, guess: Any = None) -> StageModel:
        return self._tube_model

    def _nominal_successor(self, z: FloatArray, v: FloatArray) -> FloatArray:
        c = self._set_center
        return np.asarray(self.model.A_of(c) @ z + self.model.B_of(c) @ v)


def _lmi(Av: FloatArray, Bv: FloatArray, settings: AdaptiveSettings) -> Any:
    from robmpc.tubes.contraction import contraction_metric

    return contraction_metric(
        Av,
        Bv,
        rho=settings.rho,
        objective=settings.lmi_objective,
        solver=settings.lmi_solver,
    )


def _design(
    metric: Any,
    Av: FloatArray,
    Bv: FloatArray,
    ctrl: _AdaptiveBase,
    param_map: Any,
    *,
    r0: float,
    t0: float,
    allowance: float,
    gamma: float | None = None,
) -> TubeDesign:
    from robmpc.tubes.estimates import disturbance_bound_P

    P = np.asarray(metric.P, dtype=float)
    K = np.asarray(metric.K, dtype=float)
    if P.shape != (ctrl.nx, ctrl.nx) or K.shape != (ctrl.nu, ctrl.nx):
        raise DimensionError(
            f"metric must have P ({ctrl.nx}, {ctrl.nx}) and K ({ctrl.nu}, {ctrl.nx}), got "
            f"{P.shape} and {K.shape}"
        )
    S = _sqrtm_psd(P)
    Si = np.linalg.inv(S)
    rates = np.linalg.norm(S @ (Av - Bv @ K) @ Si, ord=2, axis=(1, 2))
    rho = max(float(np.max(rates)), float(getattr(metric, "rho", 0.0)))
    if rho >= 1.0:
        raise TighteningError(
            f"the metric does not contract on the parameter box (rate {rho:.4g} >= 1)"
        )
    Wv = _box_vertices(-ctrl.w_box, ctrl.w_box) @ ctrl.E.T
    w_bar = disturbance_bound_P(P, Wv) + allowance
    if gamma is None:
        gamma = float(np.linalg.norm(param_map(Si), 2))
    if ctrl.settings.terminal == "tube":
        alpha, s_bar, cx, cu = _terminal_design(
            S, K, rho, w_bar, ctrl.Fx, ctrl.fx, ctrl.Gu, ctrl.gu, ctrl.x_r, ctrl.u_r, gamma, t0, r0
        )
    else:  # no terminal constraint (inactive bounds keep the structure)
        cx = np.linalg.norm(ctrl.Fx @ Si, axis=1) if ctrl.Fx.shape[0] else np.zeros(0)
        cu = np.linalg.norm(ctrl.Gu @ K @ Si, axis=1) if ctrl.Gu.shape[0] else np.zeros(0)
        scale = max([1.0, *np.abs(ctrl.fx).tolist(), *np.abs(ctrl.gu).tolist()])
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
        theta_box=ctrl.theta_box,
    )


# ----------------------------------------------------------------------------------------------
# nonlinear (successive linearization)
# ----------------------------------------------------------------------------------------------


def _input_vertices(jp: Any, nx: int, nu: int) -> tuple[FloatArray, FloatArray]:
    """Distinct ``(A, B_u)`` vertex pairs of a Jacobian polytope of the augmented map.

    The augmented map's inputs are ``(u, theta)``; only the ``u`` columns of ``B`` enter the
    contraction LMI, and dropping the ``theta`` columns makes many vertices coincide.
    """
    AB = np.concatenate([jp.A_vertices, jp.B_vertices[:, :, :nu]], axis=2)
    ABu = np.unique(AB.reshape(AB.shape[0], -1), axis=0).reshape(-1, nx, nx + nu)
    return ABu[:, :, :nx], ABu[:, :, nx:]


class AdaptiveSLMPC(_AdaptiveBase):
    r"""Robust adaptive MPC for nonlinear parameter-affine models by successive linearization.

    The model :math:`x^+ = F(x, u, \theta) = f_0(x,u) + G(x,u)\theta + E w` (the discrete
    form of a :class:`robmpc.ParameterAffineModel`: forward Euler for continuous models) is
    linearized at every step along the shifted previous plan :math:`(\bar z_k, \bar v_k)`
    (real-time iteration: Diehl, Bock, Schlöder, *SIAM J. Control Optim.* 43(5), 2005).
    Because :math:`F` is affine in :math:`\theta`, its Jacobian is too,
    :math:`J_k(\theta) = J_{0k} + \sum_i \theta_i J_{ik}` (exact Jacobians of all stages and
    all :math:`\theta = 0, e_1, \dots, e_p` in one batched complex-step call of
    :meth:`robmpc.NonlinearModel.linearize_stages`), so the linearization is a
    :class:`StageModel` with :math:`D_k(z, v) = G(\bar z_k, \bar v_k) + [J_{ik}((z,v) -
    (\bar z_k, \bar v_k))]_i` and the SOCP of :class:`AdaptiveTubeMPC` applies unchanged
    (stage-dependent values, same sparsity pattern). Offline, :math:`P, K, \rho` come from the
    LMI at the vertices of a box of Jacobians sampled over ``region`` x inputs x the parameter
    box (:func:`robmpc.jacobian_polytope`: an *estimate*).

    **What is not certified (default mode).** The linearization error is not bounded (only
    the optional ``settings.linearization_allowance`` is added to :math:`\bar w`), the
    Jacobian box is sampled, and the terminal quantities at the target are computed from the
    linearization there. Constraint satisfaction and recursive feasibility are therefore
    checked by simulation, not guaranteed.

    **Certified mode** (``AdaptiveSettings(certified=True, trust_region=tau_bar,
    interval_subdivisions=...)``; docs/theory.md §6.2-6.3, error model "nominal"). Let
    :math:`C` = ``region`` (a box), :math:`U` = ``u_region`` (must contain the box of
    ``input_set``), :math:`\Theta_b` the parameter box, :math:`\bar\xi_k = (\bar z_k,
    \bar v_k)` the linearization point (the shifted previous plan, clipped into
    :math:`C \times U`) and :math:`F_{\mathrm{lin},k}` the linearization there. For
    :math:`x \in X_k = \{\|x - z_k\|_P \le s_k\}`, :math:`\kappa = v_k - K(x - z_k)`,

    .. math::

        F(x, \kappa, \theta) + Ew - z_{k+1} = [F(x,\kappa,\theta) - F(z_k,v_k,\theta)]
        + [F - F_{\mathrm{lin},k}](z_k,v_k,\theta)
        + [F_{\mathrm{lin},k}(z_k,v_k,\theta) - F_{\mathrm{lin},k}(z_k,v_k,c)]
        + [F_{\mathrm{lin},k}(z_k,v_k,c) - z_{k+1}] + Ew,

    whose P-norm is at most :math:`\rho s_k + \tfrac12\tilde L\bar\tau^2 + t_k + r_k +
    \bar w_0`:

    (i) :math:`\rho`: the LMI is imposed at the vertices of a **certified** box of the
    Jacobians :math:`(\partial_x F, \partial_u F)` of the augmented map over
    :math:`C \times U \times \Theta_b` (:func:`robmpc.tubes.estimates.jacobian_polytope`,
    ``method="interval"``), so :math:`\|S(A - BK)S^{-1}\| \le \rho` for every Jacobian
    there (convexity of the norm); by the mean-value theorem along the segment from
    :math:`(z_k, v_k)` to :math:`(x, \kappa)` (in :math:`C \times U` since both ends are and
    both sets are convex) the first bracket is at most :math:`\rho\|x - z_k\|_P`, for the
    nonlinear map and every :math:`\theta \in \Theta_b`;
    (ii) the remainder: ``linearization_error_bound(method="interval")`` gives certified
    :math:`H_i \ge \sup \|\nabla^2 F_i\|_2` over :math:`C \times U \times \Theta_b` (the
    :math:`(x,u)` block of the Hessian has norm at most that of the full one), hence
    :math:`\|r\|_2 \le \tfrac12\|H\|_2\tau^2` (:math:`\|H\|_2` = ``L_J``) for
    :math:`\|(z_k,v_k) - \bar\xi_k\|_2 \le \tau`, and :math:`\|r\|_P = \|S r\|_2 \le
    \|S\|_2\|r\|_2`: the constant **allowance** :math:`\tfrac12\|S\|_2 L_J \bar\tau^2` is
    added to :math:`\bar w`. The SOCP gets the trust region :math:`\|(z_k, v_k) -
    \bar\xi_k\|_\infty \le \bar\tau/\sqrt{n_x+n_u}` (:math:`k < N`; linear rows whose
    bounds are rewritten every step, which implies the 2-norm bound);
    (iii) :math:`t_k, r_k` as in the module docstring (exact for the linearized model).
    The tube must stay in :math:`C`: the box rows of :math:`C` are appended to the state rows
    and tightened like them (:math:`F_C z_k + \|P^{-1/2}F_C^T\| s_k \le f_C`, so
    :math:`X_k \subseteq C`); the inputs :math:`\kappa` stay in ``input_set`` :math:`\subseteq
    U` by the input rows.

    *Terminal ingredients for the nonlinear map* (``terminal="tube"``). With
    :math:`v = u_r - K(z - x_r)` on :math:`X_f`, the appended stage is linearized at its own
    point, so its remainder is 0 and :math:`D_N = G(z_N, v_N)`; choosing
    :math:`z_{N+1} = x_r + F(z_N, v, c) - F(x_r, u_r, c)` gives
    :math:`\|z_{N+1} - x_r\|_P \le \rho\alpha` by (i) and the mismatch
    :math:`r_N = \|F(x_r,u_r,c) - x_r\|_P \le r_0 = \max_{\theta \in \Theta_b}\|S(F(x_r,
    u_r,\theta) - x_r)\|` (the maximum of a convex function of an affine map of
    :math:`\theta`: attained at a box vertex, computed exactly); :math:`t_N \le t_0 +
    \gamma\|z_N - x_r\|_P` with :math:`t_0 = \|S G(x_r,u_r)\Sigma_0^{1/2}\|_F` and
    :math:`\gamma = \|S\|_2 L_J \|[I; -K]S^{-1}\|_2 \|\Sigma_0^{1/2}\|_2` (row :math:`i` of
    :math:`G` is :math:`\partial_\theta F_i`, whose :math:`(x,u)`-derivative is a block of
    :math:`\nabla^2 F_i`, so :math:`\|\Delta G\|_F \le L_J \|\Delta\xi\|_2`); the closed
    form of :func:`_terminal_design` then applies with the region rows included (so
    :math:`X_f \oplus \bar s` stays in :math:`C`). On the CSTR this fails
    (:math:`r_0, t_0 > 0`: the equilibrium depends on :math:`\theta`) and
    ``terminal="none"`` must be used.

    *What the certified mode proves and what it does not.* At every step whose SOCP is
    solved, every successor for every :math:`\theta` of the current set and :math:`w \in W`
    lies in the planned tube, the tube lies in :math:`C` and the state constraints, and the
    applied inputs satisfy the input constraints; after a failed solve the fallback applies
    the shifted plan with its feedback, whose tube stays valid (the set only shrinks) for
    the remaining stages of the last solved plan (not beyond its horizon).
    **Recursive feasibility is not proved**: re-linearizing changes :math:`F_{\mathrm{lin}}`
    and :math:`D` of the shifted candidate by up to the remainder bound, which the constant
    allowance does not pay a second time. A state outside :math:`C` makes the SOCP infeasible
    (fallback, or :class:`robmpc.InfeasibleError` with ``on_failure="raise"``);
    linearization points outside :math:`C \times U` are clipped into it. ``design.certified``
    and ``design.certificate`` report the method strings, :math:`\rho`, the allowance, and
    the terminal quantities. :class:`~robmpc.exceptions.TighteningError` if the LMI at the
    certified vertices has no solution (shrink ``region`` or the prior) or no terminal set
    exists.

    Parameters
    ----------
    model : ParameterAffineModel
        Vectorized, complex-safe ``f0`` and ``G`` (complex-step Jacobians).
    prior, w_bound, state_set, input_set, Q, R, horizon, P_terminal, settings, solver, ...
        As for :class:`AdaptiveTubeMPC`.
    x_ref, u_ref : array_like
        Target (an equilibrium of the prior-centre model).
    region : (lb, ub)
        State box over which the Jacobians are sampled for the metric (default: the box of
        ``state_set``); in certified mode the region :math:`C` of the certificate.
    u_region : (lb, ub), optional
        Input box for the sampling (default: the box of ``input_set``).
    rng : numpy.random.Generator, optional
        For the Jacobian sampling.
    target : callable, optional
        ``target(theta_hat) -> (x_r, u_r)``: the cost's target for the current point estimate
        (e.g. the equilibrium of the point-estimate model with the desired temperature), so the
        certainty-equivalent prediction is steered to its own steady state; the terminal set
        and law keep ``x_ref``, ``u_ref``. Default: the fixed ``x_ref``, ``u_ref``.
    """

    _iterative = True

    def __init__(
        self,
        model: Any,
        prior: Any,
        w_bound: float | ArrayLike,
        *,
        x_ref: ArrayLike,
        u_ref: ArrayLike,
        state_set: Any = None,
        input_set: Any = None,
        Q: ArrayLike | None = None,
        R: ArrayLike | None = None,
        horizon: int = 10,
        P_terminal: ArrayLike | None = None,
        metric: Any = None,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        u_region: tuple[ArrayLike, ArrayLike] | None = None,
        settings: AdaptiveSettings | None = None,
        solver: str = "clarabel",
        on_failure: str = "fallback",
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        solver_options: dict[str, Any] | None = None,
        rng: np.random.Generator | None = None,
        target: Callable[[FloatArray], tuple[ArrayLike, ArrayLike]] | None = None,
    ) -> None:
        from robmpc.models import NonlinearModel, ParameterAffineModel

        if target is not None and not callable(target):
            raise ValidationError("target must be a callable theta -> (x_ref, u_ref)")
        self._target_fn = target

        if not isinstance(model, ParameterAffineModel):
            raise ModelError(
                f"model must be a robmpc.ParameterAffineModel, got {type(model).__name__}"
            )
        if not model.vectorized:
            raise ModelError("AdaptiveSLMPC needs a vectorized, complex-safe model (f0, G)")
        opts = ControllerOptions.from_keywords(
            solver=solver,
            on_failure=on_failure,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            time_limit=time_limit,
            preset=preset,
            solver_options=_solver_options(solver, solver_options),
        )
        self._init_common(
            model, horizon, prior, w_bound, state_set, input_set, Q, R, settings, opts
        )
        nx, nu, p = self.nx, self.nu, self.p
        self.x_r = as_vector("x_ref", x_ref, nx)
        self.u_r = as_vector("u_ref", u_ref, nu)
        f0, Gf, dt, cont = model.f0, model.G, model.dt, model.continuous

        def f_aug(x: Any, ua: Any) -> Any:
            u = ua[..., :nu]
            th = ua[..., nu:]
            rhs = np.asarray(f0(x, u)) + np.einsum("...ij,...j->...i", np.asarray(Gf(x, u)), th)
            return x + dt * rhs if cont else rhs

        xt = self.x_r
        ut = np.concatenate([self.u_r, self.prior_center])
        self.augmented = NonlinearModel(
            f_aug, nx, nu + p, None, name=f"{model.name}_aug", x_test=xt, u_test=ut
        )
        # offline metric over region x inputs x parameter box
        if region is None:
            region = _box_of(self.Fx, self.fx, nx, "state_set")
        if u_region is None:
            u_region = _box_of(self.Gu, self.gu, nu, "input_set")
        xl = as_vector("region[0]", region[0], nx)
        xu = as_vector("region[1]", region[1], nx)
        ul = as_vector("u_region[0]", u_region[0], nu)
        uu = as_vector("u_region[1]", u_region[1], nu)
        lo, hi = self.theta_box
        from robmpc.tubes.estimates import jacobian_polytope

        self._certified_region: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        if self.settings.certified:
            self._certified_setup(metric, xl, xu, ul, uu, P_terminal)
            return
        jp = jacobian_polytope(
            self.augmented,
            xl,
            xu,
            np.concatenate([ul, lo]),
            np.concatenate([uu, hi]),
            n_samples=400,
            rng=rng if rng is not None else np.random.default_rng(0),
            max_vertices=4096,
        )
        Av, Bv = _input_vertices(jp, nx, nu)
        self.jacobian_box = jp
        self.metric = metric if metric is not None else _lmi(Av, Bv, self.settings)
        # terminal quantities from the linearization at the target
        lin = self._linearize(np.tile(self.x_r, (self.N, 1)), np.tile(self.u_r, (self.N, 1)))
        S = _sqrtm_psd(np.asarray(self.metric.P, dtype=float))
        Sh0 = _sqrtm_psd(self.prior_shape)
        Dr = lin.D(0, self.x_r, self.u_r)
        t0 = float(np.linalg.norm(S @ Dr @ Sh0))
        Ac, Bc, ac = lin.at(self.prior_center)
        drift = Ac[0] @ self.x_r + Bc[0] @ self.u_r + ac[0] - self.x_r
        r0 = float(np.linalg.norm(S @ drift)) + float(np.linalg.norm(S @ Dr @ Sh0, 2))
        self._lin_ref = lin

        def pmap(Sinv: FloatArray) -> FloatArray:
            cols = []
            for j in range(nx):
                zc = Sinv[:, j]
                Dj = lin.D(0, self.x_r + zc, self.u_r - self.metric.K @ zc) - Dr
                cols.append((S @ Dj @ Sh0).ravel())
            return np.stack(cols, axis=1)

        self.design = _design(
            self.metric,
            Av,
            Bv,
            self,
            pmap,
            r0=r0,
            t0=t0,
            allowance=self.settings.linearization_allowance,
        )
        self._finish_setup(P_terminal)

    def _interval_map(self, x: Any, ua: Any) -> Any:
        """The augmented discrete map written with operations that keep interval jets."""
        nu, p, m = self.nu, self.p, self.model
        u = ua[..., :nu]
        th = ua[..., nu:]
        rhs = m.f0(x, u)
        Gm = m.G(x, u)
        for j in range(p):
            rhs = rhs + Gm[..., :, j] * th[..., j : j + 1]
        return x + m.dt * rhs if m.continuous else rhs

    def _certified_setup(
        self,
        metric: Any,
        xl: FloatArray,
        xu: FloatArray,
        ul: FloatArray,
        uu: FloatArray,
        P_terminal: ArrayLike | None,
    ) -> None:
        """Offline design of the certified mode (class docstring, "Certified mode")."""
        from robmpc.tubes.estimates import jacobian_polytope, linearization_error_bound

        nx, nu, p = self.nx, self.nu, self.p
        st = self.settings
        if not (np.all(np.isfinite(xl)) and np.all(np.isfinite(xu)) and np.all(xl < xu)):
            raise ValidationError("certified mode: region must be a bounded box with lb < ub")
        if self.Gu.shape[0]:
            bl, bu = _box_of(self.Gu, self.gu, nu, "input_set")
            if np.any(bl < ul - 1e-12) or np.any(bu > uu + 1e-12):
                raise ValidationError(
                    "certified mode: the box of input_set must lie inside u_region (every "
                    f"applied input must be in the certified input box); got input box "
                    f"[{bl}, {bu}] and u_region [{ul}, {uu}]"
                )
        if np.any(self.x_r <= xl) or np.any(self.x_r >= xu):
            raise ValidationError("certified mode: x_ref must lie in the interior of region")
        lo, hi = self.theta_box
        za_l, za_u = np.concatenate([ul, lo]), np.concatenate([uu, hi])
        subs = np.array([st.interval_subdivisions] * (nx + nu) + [1] * p)
        jp = jacobian_polytope(
            self.augmented,
            xl,
            xu,
            za_l,
            za_u,
            method="interval",
            subdivisions=subs,
            max_vertices=1 << 16,
            interval_f=self._interval_map,
        )
        if not jp.certified:  # pragma: no cover - method="interval" always certifies
            raise TighteningError("certified mode: the Jacobian box is not certified")
        Av, Bv = _input_vertices(jp, nx, nu)
        self.jacobian_box = jp
        if metric is None:
            try:
                metric = _lmi(Av, Bv, st)
            except TighteningError as exc:
                raise TighteningError(
                    "certified mode: the contraction LMI at the vertices of the certified "
                    f"Jacobian box over region [{xl}, {xu}] x inputs [{ul}, {uu}] x the "
                    f"parameter box has no solution ({exc}); shrink the region or the prior"
                ) from exc
        self.metric = metric
        hb = linearization_error_bound(
            self.augmented,
            xl,
            xu,
            za_l,
            za_u,
            method="interval",
            subdivisions=subs,
            interval_f=self._interval_map,
        )
        P = np.asarray(metric.P, dtype=float)
        S = _sqrtm_psd(P)
        Si = np.linalg.inv(S)
        nS = float(np.linalg.norm(S, 2))
        tau = float(st.trust_region)
        # ||r||_P <= ||S||_2 ||r||_2 <= ||S||_2 (1/2) ||H||_2 tau^2, ||H||_2 = L_J
        allowance = 0.5 * nS * float(hb.L_J) * tau**2
        Sh0 = _sqrtm_psd(self.prior_shape)
        # terminal quantities of the nonlinear map (class docstring)
        Gr = np.asarray(self.model.regressor(self.x_r, self.u_r), dtype=float)
        t0 = float(np.linalg.norm(S @ Gr @ Sh0))
        verts = _box_vertices(lo, hi)
        drifts = np.array([self.model.step(self.x_r, self.u_r, th) - self.x_r for th in verts])
        r0 = float(np.max(np.linalg.norm(drifts @ S.T, axis=1)))
        IK = np.vstack([np.eye(nx), -np.asarray(metric.K, dtype=float)])
        gamma = (
            nS * float(hb.L_J) * float(np.linalg.norm(IK @ Si, 2)) * float(np.linalg.norm(Sh0, 2))
        )
        # region rows: F_C z_k + ||S^-1 F_C^T|| s_k <= f_C, appended to the state rows
        FC = np.vstack([np.eye(nx), -np.eye(nx)])
        fC = np.concatenate([xu, -xl])
        self.Fx = np.vstack([self.Fx, FC])
        self.fx = np.concatenate([self.fx, fC])
        self._certified_region = (xl, xu, ul, uu)
        self._lin_ref = self._linearize(
            np.tile(self.x_r, (self.N, 1)), np.tile(self.u_r, (self.N, 1))
        )
        design = _design(
            metric,
            Av,
            Bv,
            self,
            None,
            r0=r0,
            t0=t0,
            allowance=allowance + st.linearization_allowance,
            gamma=gamma,
        )
        from robmpc.tubes.estimates import disturbance_bound_P

        Wv = _box_vertices(-self.w_box, self.w_box) @ self.E.T
        cert = {
            "jacobian_method": (
                "certified: interval hull of first-order interval-jet enclosures "
                "(robmpc.tubes.estimates.jacobian_polytope, method='interval', subdivisions "
                f"{jp.subdivisions}) of the augmented map over region x u_region x theta box"
            ),
            "hessian_method": str(hb.method),
            "rho": design.rho,
            "allowance": allowance,
            "L_J": float(hb.L_J),
            "H": np.asarray(hb.H, dtype=float).copy(),
            "trust_region": tau,
            "region": (xl.copy(), xu.copy()),
            "u_region": (ul.copy(), uu.copy()),
            "w_bar_disturbance": float(disturbance_bound_P(P, Wv)),
            "gamma": gamma,
            "r0": r0,
            "t0": t0,
            "n_vertices": int(Av.shape[0]),
            "subdivisions": tuple(int(v) for v in subs),
        }
        self.design = dataclasses.replace(
            design, certified=True, certificate=MappingProxyType(cert)
        )
        self._finish_setup(P_terminal)

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        if self._target_fn is not None:
            xr, ur = self._target_fn(self._theta_hat.copy())
            self._cost_target = (
                as_vector("target()[0]", xr, self.nx),
                as_vector("target()[1]", ur, self.nu),
            )
        return super()._solve(x, state_reference, input_reference)

    def _linearize(self, Z: FloatArray, V: FloatArray) -> StageModel:
        """Linearize the discrete model along ``(Z (N, nx), V (N, nu))`` for theta = 0, e_i."""
        N, nx, nu, p = Z.shape[0], self.nx, self.nu, self.p
        thetas = np.vstack([np.zeros(p), np.eye(p)])  # (p+1, p)
        X = np.tile(Z, (p + 1, 1))
        Ua = np.hstack([np.tile(V, (p + 1, 1)), np.repeat(thetas, N, axis=0)])
        A, Bfull, _ = self.augmented.linearize_stages(X, Ua)
        A = A.reshape(p + 1, N, nx, nx)
        Bu = Bfull[:, :, :nu].reshape(p + 1, N, nx, nu)
        Gd = Bfull[:N, :, nu:]  # (N, nx, p): regressor at the plan
        F0 = self.augmented.discrete_map(Z, np.hstack([V, np.zeros((N, p))]))
        A0, B0 = A[0], Bu[0]
        a0 = F0 - np.einsum("kij,kj->ki", A0, Z) - np.einsum("kij,kj->ki", B0, V)
        Ai = np.transpose(A[1:] - A0[None], (1, 0, 2, 3))  # (N, p, nx, nx)
        Bi = np.transpose(Bu[1:] - B0[None], (1, 0, 2, 3))
        di = (
            np.transpose(Gd, (0, 2, 1))
            - np.einsum("kirc,kc->kir", Ai, Z)
            - np.einsum("kirc,kc->kir", Bi, V)
        )
        return StageModel(A=A0, B=B0, a=a0, Ai=Ai, Bi=Bi, di=di)

    def _guess(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        r"""Linearization trajectory: the shifted plan, else a rollout of the terminal law.

        The rollout :math:`z_{k+1} = f(z_k, \operatorname{proj}_U(u_r - K (z_k - x_r)),
        \hat\theta)` from ``x`` is abandoned as soon as it runs away (leaves
        :math:`|z - x| \le 10 (1 + |x|)`, overflows, or the model fails there; an Euler
        model can diverge within the horizon far from the target), and the guess is then the
        measured state held with the input reference.
        """
        N = self.N
        if self._last_plan is not None:
            plan = self.shift_plan(self._last_plan)
            return plan.states[:N], plan.inputs
        Z = np.empty((N, self.nx))
        V = np.empty((N, self.nu))
        z = x.copy()
        c = self._set_center
        bound = 10.0 * (1.0 + np.abs(x))
        ran_away = False
        with np.errstate(all="ignore"):
            for k in range(N):
                if not (np.all(np.isfinite(z)) and np.all(np.abs(z - x) <= bound)):
                    ran_away = True
                    break
                v = self.project_input(self.u_r - self.design.K @ (z - self.x_r))
                Z[k], V[k] = z, v
                if k + 1 < N:
                    try:
                        z = np.asarray(self.model.step(z, v, c), dtype=float)
                    except ModelError:
                        ran_away = True
                        break
        if ran_away:
            Z[:] = x
            V[:] = self.u_r
        return Z, V

    def _stage_model(self, x: FloatArray, guess: Any = None) -> StageModel:
        if guess is None:
            Z, V = self._guess(x)
        else:
            Z, V = guess[0][: self.N], guess[1]
        if self._certified_region is not None:
            # linearize inside C x U (the remainder bound holds for any point there)
            xl, xu, ul, uu = self._certified_region
            Z, V = np.clip(Z, xl, xu), np.clip(V, ul, uu)
            delta = self.settings.trust_region / math.sqrt(self.nx + self.nu)
            self.socp.set_trust_region(Z, V, delta)
        return self._linearize(Z, V)

    def _regression(
        self, x: FloatArray, u: FloatArray, x_next: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        m = self.model
        return m.regressor(x, u), x_next - m.f0_discrete(x, u)

    def _nominal_AB(self) -> tuple[FloatArray, FloatArray]:
        Ac, Bc, _ = self._lin_ref.at(self.prior_center)
        return Ac[0], Bc[0]

    def _nominal_successor(self, z: FloatArray, v: FloatArray) -> FloatArray:
        return np.asarray(self.model.step(z, v, self._set_center), dtype=float)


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
