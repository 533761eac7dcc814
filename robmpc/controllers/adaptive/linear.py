r"""Robust adaptive tube MPC for linear parameter-affine systems (one SOCP per step).

The plant is :math:`x^+ = A(\theta) x + B(\theta) u + E w` with
:math:`A(\theta) = A_0 + \sum_i \theta_i A_i`, :math:`B(\theta) = B_0 + \sum_i \theta_i B_i`
(:class:`robmpc.LinearParameterAffineModel`), :math:`\theta \in \Theta_t = E(c_t, \Sigma_t)`
and :math:`w \in W` (a box). At every step the controller updates the parameter set and the
point estimate with the last transition and solves one SOCP whose tube
:math:`\{x : \|x - z_k\|_P \le s_k\}` contains every successor for every parameter of the
current set and every disturbance; with nested set updates the closed loop is recursively
feasible and satisfies the constraints. The problem, the tube, the terminal set and the proof
are docs/theory.md §5.5 (the formulation of §5.3 with the next nominal state free).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.controllers.adaptive.base import (
    _AdaptiveBase,
    _check_references,
    _default_options,
    _problem,
)
from robmpc.controllers.adaptive.design import _box_vertices, _lmi, _sqrtm_psd
from robmpc.controllers.adaptive.settings import AdaptiveSettings
from robmpc.controllers.adaptive.socp import StageModel
from robmpc.controllers.base import ControllerOptions
from robmpc.exceptions import ModelError, OptionError
from robmpc.models import LinearParameterAffineModel

__all__ = ["AdaptiveTubeMPC"]

FloatArray = NDArray[np.float64]


class AdaptiveTubeMPC(_AdaptiveBase):
    r"""Robust adaptive tube MPC for linear parameter-affine systems (one SOCP per step).

    Lorenzen, Cannon, Allgöwer, *Automatica* 103:461-471, 2019; Köhler, Andina, Soloperto,
    Müller, Allgöwer, IEEE CDC 2019; Guay, Adetola, DeHaan (IET 2015), Algorithm 7.2.1 for the
    nested set updates. The optimal control problem, the tube, the terminal set and the
    recursive-feasibility argument are docs/theory.md §5.5. Regulation to the origin.

    Parameters
    ----------
    ocp : OCP
        The problem: ``ocp.model`` a :class:`robmpc.LinearParameterAffineModel`
        (:math:`x^+ = A(\theta)x + B(\theta)u + E w`), ``ocp.cost`` the stage weights
        ``Q, R`` of the cost's (point-estimate) prediction and the terminal weight ``P``
        (None: the LQR Riccati matrix of the prior-centre model), ``ocp.state_set``,
        ``ocp.input_set`` the constraints :math:`F x \le f`, :math:`G u \le g` (the origin
        must be interior), ``ocp.horizon`` :math:`N`. The OCP must not have a terminal set,
        soft constraints or margins: the controller builds its own.
    parameter_set : robmpc.Ellipsoid or (center, shape)
        Prior parameter set :math:`\Theta_0 = E(c_0, \Sigma_0)` (must contain the true
        parameter); dimension ``model.ntheta``, shape symmetric positive definite.
    disturbance_set : float or array_like (nw,)
        Disturbance box :math:`|w_i| \le \bar w_i` (positive); the set estimator uses it as
        the noise bound.
    metric : robmpc.tubes.ContractionMetric, optional
        Offline :math:`P, K, \rho`. Default: :func:`robmpc.tubes.contraction_metric` at the vertices
        of the box :math:`c_0 \pm \sqrt{\mathrm{diag}\,\Sigma_0}`, which contains the prior.
        A given metric must be valid on that box (the certified rate is rechecked there).
    settings : AdaptiveSettings
    options : ControllerOptions, optional
        Solver options (default: ``ControllerOptions(solver="clarabel")``). With the clarabel
        backend the native options start from :data:`CLARABEL_DEFAULT_OPTIONS` (iterative
        refinement off); ``solver_options={"iterative_refinement_enable": True}`` restores
        Clarabel's default.
    solver, preset, on_failure : optional
        Shortcuts for the fields of ``options`` (``"cvxpy:CLARABEL"`` etc. also work).
    **keywords
        Deprecated for one release: the old signature ``AdaptiveTubeMPC(model, prior,
        w_bound, *, state_set, input_set, Q, R, horizon=10, P_terminal)`` (detected by a first
        argument that is not an OCP) and the solver keywords ``eps_abs, eps_rel, max_iter,
        time_limit, solver_options, warm_start``; both warn :class:`DeprecationWarning`.

    Attributes
    ----------
    ocp : OCP or None
        The problem given (None with the deprecated signature).
    design : TubeDesign
    socp : the program builder (``socp.program`` is the :class:`robmpc.programs.SOCP` set up once)
    solver : robmpc.Solver
    estimator : robmpc.SetMembershipEstimator
    history : per-step point estimates, set centres and shapes, planned tubes

    Raises
    ------
    DimensionError
        Prior of the wrong dimension, wrong weights or sets.
    ValidationError
        Non-PD prior, non-positive noise bound, bad horizon; an OCP with a terminal set, soft
        constraints, margins, a cross weight or non-zero references.
    TighteningError
        No contraction metric on the box, or no terminal set.
    """

    def __init__(
        self,
        ocp: Any,
        parameter_set: Any = None,
        disturbance_set: float | ArrayLike | None = None,
        *,
        metric: Any = None,
        settings: AdaptiveSettings | None = None,
        options: ControllerOptions | None = None,
        solver: str | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        **keywords: Any,
    ) -> None:
        owner = type(self).__name__
        pb = _problem(owner, ocp, parameter_set, disturbance_set, keywords)
        model = pb.model
        if not isinstance(model, LinearParameterAffineModel):
            raise ModelError(
                "model must be a robmpc.LinearParameterAffineModel (for nonlinear "
                f"parameter-affine models use AdaptiveSLMPC), got {type(model).__name__}"
            )
        opts = ControllerOptions.resolve(
            _default_options(options),
            owner=owner,
            solver=solver,
            preset=preset,
            on_failure=on_failure,
            **keywords,
        )
        self._init_from_problem(pb, settings, opts)
        if self.settings.certified:
            raise OptionError(
                "settings.certified is for AdaptiveSLMPC (nonlinear plants); the tube of "
                "AdaptiveTubeMPC is already exact for linear parameter-affine plants"
            )
        nx, nu, p = self.nx, self.nu, self.p
        self.x_r = np.zeros(nx)
        self.u_r = np.zeros(nu)
        _check_references(owner, self.ocp, self.x_r, self.u_r)
        lo, hi = self.theta_box
        thv = _box_vertices(lo, hi)
        Av = np.stack([model.A_of(th) for th in thv])
        Bv = np.stack([model.B_of(th) for th in thv])
        self.metric = metric if metric is not None else _lmi(Av, Bv, self.settings)
        self.design = self._design_tube(
            self.metric, Av, Bv, self._param_map_linear, r0=0.0, t0=0.0, allowance=0.0
        )
        N = self.N
        self._stage_model_linear = StageModel(
            A=np.broadcast_to(model.A0, (N, nx, nx)).copy(),
            B=np.broadcast_to(model.B0, (N, nx, nu)).copy(),
            a=np.zeros((N, nx)),
            Ai=np.broadcast_to(model.A_list, (N, p, nx, nx)).copy(),
            Bi=np.broadcast_to(model.B_list, (N, p, nx, nu)).copy(),
            di=np.zeros((N, p, nx)),
        )
        self._finish_setup(pb.P_terminal)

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

    @property
    def stage_model(self) -> StageModel:
        r"""The prediction model of every stage of the SOCP (constant for a linear plant).

        :math:`A_k = A_0`, :math:`B_k = B_0`, :math:`A_{ik} = A_i`, :math:`B_{ik} = B_i`, no
        offsets.
        """
        return self._stage_model_linear

    def _stage_model(self, x: FloatArray, guess: Any = None) -> StageModel:
        return self._stage_model_linear

    def _nominal_successor(self, z: FloatArray, v: FloatArray) -> FloatArray:
        c = self._set_center
        return np.asarray(self.model.A_of(c) @ z + self.model.B_of(c) @ v)
