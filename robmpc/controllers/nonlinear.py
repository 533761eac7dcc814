r"""Nonlinear (robust) MPC by successive linearization.

Controllers
-----------
:class:`SuccessiveLinearizationMPC`
    Nominal NMPC for a :class:`robmpc.NonlinearModel` by sequential quadratic programming with a
    Gauss-Newton Hessian. Two modes (:class:`SQPSettings`):

    * ``mode="sqp"``: converged SQP, iterate *linearize -> QP* until the step is below
      ``step_tol``, globalized by a backtracking line search on the l1 exact penalty merit
      function with one penalty per constraint row (Han 1977; Powell 1978; Nocedal & Wright,
      *Numerical Optimization*, 2nd ed., Alg. 18.3), so it also converges from poor initial
      guesses; a QP that is infeasible at the current linearization is replaced by its
      l1-elastic relaxation (Fletcher's Sl1QP; SNOPT's elastic mode), see
      :mod:`robmpc.controllers.sqp_globalization`. The QPs are solved in variables scaled
      by the constraint sets (:mod:`robmpc.scaling`), so the iteration does not depend on the
      units of the model;
    * ``mode="rti"``: the real-time iteration of Diehl, Bock, Schlöder, "A real-time iteration
      scheme for nonlinear optimization in optimal feedback control", *SIAM J. Control Optim.*
      43(5):1714-1736, 2005 (see also Gros, Zanon, Quirynen, Bemporad, Diehl, "From linear to
      nonlinear MPC: bridging the gap via the real-time iteration", *Int. J. Control*
      93(1):62-80, 2020): one QP per sampling instant. :meth:`~SuccessiveLinearizationMPC.prepare`
      linearizes along the *shifted previous solution* before the measurement arrives and loads
      the new matrix values into the solver; :meth:`~SuccessiveLinearizationMPC.feedback`
      only writes the measured state into the bounds and solves. ``step(x)`` is
      ``feedback(x)`` followed by ``prepare()`` for the next instant.

    The QP (:class:`robmpc.sl_transcribe.LinearizedQP`) is built once; per iteration only the
    values of the Jacobian blocks (``Ax``) and the vectors ``q, l, u`` change, updated in place
    in the backend (OSQP / Clarabel). The Jacobians of all stages come from one vectorized call
    (:meth:`robmpc.NonlinearModel.linearize_stages`).

:class:`LipschitzTubeMPC`
    Robust SL-MPC with Lipschitz-based constraint tightening, Limón Marruedo, Álamo, Camacho,
    "Input-to-state stable MPC for constrained discrete-time nonlinear systems with bounded
    additive uncertainties", Proc. 41st IEEE CDC 2002 (docs/theory.md §1.2-1.4), open loop or with a
    pre-stabilizing feedback ``u = v - K x``, and the terminal conditions (T1)-(T3).

:class:`ContractionTubeMPC`
    Robust SL-MPC with a contraction (incremental-stability) tube, Köhler, Soloperto, Müller,
    Allgöwer, "A computationally efficient robust model predictive control framework for
    uncertain nonlinear systems", IEEE TAC 66(2):794-801, 2021 (docs/theory.md §1.5): metric
    ``P``, gain ``K`` and rate ``rho`` from the LMI at Jacobian vertices, tube
    ``s_{k+1} = rho s_k + w_bar``, control ``u = v_0 - K (x - z_0)``.

:class:`RobustSLMPC`
    The linearization-error tube of docs/theory.md §6.2-6.3: the remainder of the linearization is
    bounded by a second-order term and added to the tube,
    ``s_{k+1} - rho s_k - w_bar >= 1/2 L (tau_k + c_xi s_k)^2`` (a rotated second-order cone)
    with trust regions ``||(z_k, v_k) - xi_bar_k|| <= tau_k``; one SOCP per sample (RTI
    style), solved by Clarabel through robmpc's SOCP program and backend layer.

Sign convention: ``u = -K x``; tube law ``u = v - K (x - z)``. All tubes here start at the
measured state (``z_0 = x``), so the applied input is ``u = v_0``; ``K`` acts in the
recursive-feasibility candidate and in the fallback (shifted plan with tube feedback).

Notes
-----
* Every step reports an :class:`SQPReport` in ``ControlStep.info["sqp"]`` (iterations, step
  norms and sizes, the status and iterations of each QP, final violation, time split into
  linearization / update / solve / glue); ``info`` also has the flat keys ``iterations``,
  ``qp_statuses``, ``step_norms``, ``time_*`` and ``preparation_time`` (RTI).
* The Lipschitz and contraction tubes bound the deviation from the *exact* nominal prediction
  ``z_{k+1} = F(z_k, v_k)``: their guarantee holds for converged SQP (``mode="sqp"``, up to the
  step tolerance). With ``mode="rti"`` the plan satisfies only the linearized dynamics; the
  unaccounted linearization error is what :class:`RobustSLMPC` adds to its tube.
* By default Lipschitz constants, contraction metrics (LMI at *sampled* Jacobians) and Hessian
  bounds are sampled estimates, reported as such (``lipschitz_method``, ``metric_method``,
  ``L_tilde_method``). Certified bounds of :mod:`robmpc.tubes.estimates` (``method="interval"``)
  are accepted and keep their ``"certified: ..."`` label (``L=``, ``jacobians=``,
  ``L_tilde=``). The terminal invariance and (K1) cost-decrease checks are sampled by default
  (:class:`TerminalDesign`; the linear conditions, constraint containment, are exact);
  ``terminal_check="interval"`` proves them on the whole terminal level set
  (:mod:`robmpc.tubes.terminal`).
* Soft state constraints (``OCP(soft_state=True)``) keep the QPs feasible under model
  mismatch and at poor linearization points (elastic mode). OSQP may hit its iteration limit on
  the softened QPs at tight tolerances; Clarabel handles them well.
"""

from __future__ import annotations

import copy
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.controllers.base import (
    Controller,
    ControllerOptions,
    ControlStep,
    Plan,
    _Outcome,
    resolve_solver,
)
from robmpc.controllers.sqp_globalization import elastic_weight, update_penalties
from robmpc.cost import QuadraticCost
from robmpc.exceptions import (
    BackendError,
    DimensionError,
    ModelError,
    OptionError,
    TighteningError,
    ValidationError,
)
from robmpc.models import NonlinearModel
from robmpc.ocp import (
    OCP,
    NonlinearOCP,
    SoftConstraints,
    constraint_rows,
    stage_reference,
)
from robmpc.scaling import VariableScaling, variable_scaling
from robmpc.sl_transcribe import CondensedLinearizedQP, LinearizedQP, PatternBuilder
from robmpc.status import Status

__all__ = [
    "ContractionTubeMPC",
    "LipschitzTubeMPC",
    "NonlinearOCP",
    "RobustSLMPC",
    "RobustSLSettings",
    "SQPReport",
    "SQPSettings",
    "SuccessiveLinearizationMPC",
    "TerminalDesign",
]

FloatArray = NDArray[np.float64]
_EPS = float(np.finfo(float).eps)
# (A, B, c, F) of a batch of stages: Jacobians, affine offsets and values of the discrete map
_Linearization = tuple[FloatArray, FloatArray, FloatArray, FloatArray]


# ----------------------------------------------------------------------------------------------
# problem description and settings
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SQPSettings:
    r"""Settings of the successive-linearization iteration.

    Attributes
    ----------
    mode : {"sqp", "rti"}
        Converged SQP or one real-time iteration per sampling instant.
    max_iterations : int
        SQP iteration limit (mode ``"sqp"`` and the RTI initialization).
    step_tol : float
        Converged when ``||Delta y||_inf <= step_tol`` (full QP step) and the constraint
        violation is below ``feasibility_tol``.
    feasibility_tol : float
        l1 violation of the nonlinear equality and the inequality constraints.
    globalization : {"line_search", "none"}
        Backtracking Armijo line search on the l1 exact penalty merit with one penalty per
        QP row, ``phi = J + sum_i nu_i v_i`` (``v_i`` the violation of the initial-state,
        dynamics and inequality rows, in the scaled units), ``nu_i >= penalty_factor *
        |lambda_i|`` (QP multipliers; see ``penalty_update``), or full steps.
    armijo : float
        Sufficient-decrease constant ``eta`` in ``phi(y + t d) <= phi(y) + eta t D``.
    backtrack : float
        Step reduction factor in (0, 1).
    min_step : float
        Smallest step ``t`` before the line search gives up (status NUMERICAL_ERROR).
    penalty_factor : float
        Safety factor (> 1) of each row's penalty over its multiplier.
    regularization : float
        Added to the diagonal of the Gauss-Newton Hessian (0: exact GN model).
    rti_initialization : {"sqp", "none"}
        RTI: at the first step (no previous solution) run converged SQP (``"sqp"``) or a single
        QP linearized at the constant initial guess (``"none"``).
    contraction_stop : bool
        Also stop when the observed linear rate :math:`\theta = \|d_k\|/\|d_{k-1}\| < 1/2`
        bounds the remaining distance to the limit, :math:`\theta/(1-\theta)\,\|d_k\|
        \le` ``step_tol`` (after a full step whose violation is below ``feasibility_tol``).
        Saves the last, confirming QP of a linearly converging Gauss-Newton iteration; the
        bound is an estimate (it assumes the rate does not grow: the standard a-posteriori
        estimate of a contraction, :math:`\|y_{k+1} - y^*\| \le \theta/(1-\theta)\|d_k\|`).
        On by default: on the CSTR benchmark it cuts the QPs per step from 3.1 to 2.1 with the
        same cost (relative difference to IPOPT 1.9e-9 with and without it); set False to
        always confirm convergence with a last QP.
    form : {"auto", "sparse", "condensed"}
        QP given to the solver: ``"sparse"`` (states and inputs, dynamics as equality rows,
        :class:`robmpc.sl_transcribe.LinearizedQP`) or ``"condensed"`` (states eliminated
        through the linearized dynamics, inputs and slacks only, in Cholesky coordinates with
        an identity Hessian, :class:`robmpc.sl_transcribe.CondensedLinearizedQP`). Both give
        the same QP solution, so the same iterates (up to the QP tolerance). ``"auto"`` (the
        default) is ``"sparse"`` for every backend: measured on the CSTR benchmark (N = 20,
        DAQP) the condensing in numpy (triangular solve, ``M^T H M``, Cholesky, products, about
        100 us per QP) costs more than it saves in the dense solver (the DAQP solve and its
        ``A`` update drop from ~115 to ~60 us per QP), so the condensed form is opt-in. Its
        dense BLAS-3 calls on small matrices suffer from multithreaded BLAS on a loaded
        machine (10-50 ms per SQP step measured on 2 shared cores, against about 1 ms with
        ``OPENBLAS_NUM_THREADS=1``): set that variable for small condensed problems.
    scaling : "auto", "none", (x_scale, u_scale) or (x_scale, u_scale, x_offset, u_offset)
        Variable scaling of the QP (:mod:`robmpc.scaling`): the QPs are solved in
        ``(x - x_offset) / x_scale``, ``(u - u_offset) / u_scale``, and ``step_tol`` and
        ``feasibility_tol`` are measured in those units (the dynamics defects divided by
        ``x_scale``). ``"auto"`` takes the scales from the half-widths and the offsets from
        the centres of the constraint sets' bounding boxes (for unbounded components the
        references' magnitudes, else 1, and the references), so that a model written in
        other units (K instead of a scaled deviation) gives the same iterates and iteration
        counts. A tuple: typical magnitudes (and centres) given by the user; ``"none"``: the
        model's units as they are.
    penalty_update : {"powell", "monotone"}
        Update of the per-row penalties of the l1 merit function
        (:mod:`robmpc.controllers.sqp_globalization`): Powell's (1978) average
        ``max(k|lambda_i|, (nu_i + k|lambda_i|)/2)``, which lets a penalty decrease with its
        multiplier (switched to the monotone one after ``max_iterations // 2`` iterations
        without convergence), or the monotone ``max(nu_i, k|lambda_i|)`` throughout.
    elastic_weight : float
        Smallest l1 weight of the slacks of the elastic QP, solved in place of a QP that is
        infeasible at the current linearization (Fletcher's Sl1QP, SNOPT's elastic mode; see
        :mod:`robmpc.controllers.sqp_globalization`). The report counts those iterations
        (:attr:`SQPReport.elastic_iterations`).
    """

    mode: str = "sqp"
    max_iterations: int = 100
    step_tol: float = 1e-8
    feasibility_tol: float = 1e-8
    globalization: str = "line_search"
    armijo: float = 1e-4
    backtrack: float = 0.5
    min_step: float = 1e-10
    penalty_factor: float = 2.0
    regularization: float = 0.0
    rti_initialization: str = "sqp"
    contraction_stop: bool = True
    form: str = "auto"
    scaling: Any = "auto"
    penalty_update: str = "powell"
    elastic_weight: float = 1e4

    def __post_init__(self) -> None:
        if self.penalty_update not in ("powell", "monotone"):
            raise OptionError(
                "SQPSettings.penalty_update must be 'powell' or 'monotone', got "
                f"{self.penalty_update!r}"
            )
        if not (isinstance(self.scaling, str) and self.scaling in ("auto", "none")):
            sc = self.scaling
            if not (isinstance(sc, tuple | list) and len(sc) in (2, 4)):
                raise OptionError(
                    "SQPSettings.scaling must be 'auto', 'none', (x_scale, u_scale) or "
                    f"(x_scale, u_scale, x_offset, u_offset), got {sc!r}"
                )
            try:
                frozen = tuple(
                    tuple(float(v) for v in np.asarray(part, dtype=float).reshape(-1))
                    for part in sc
                )
            except (TypeError, ValueError):
                raise OptionError(
                    f"SQPSettings.scaling: (x_scale, u_scale) must hold numbers, got {sc!r}"
                ) from None
            object.__setattr__(self, "scaling", frozen)
        if not isinstance(self.contraction_stop, bool):
            raise OptionError(
                f"SQPSettings.contraction_stop must be True or False, got {self.contraction_stop!r}"
            )
        if self.form not in ("auto", "sparse", "condensed"):
            raise OptionError(
                f"SQPSettings.form must be 'auto', 'sparse' or 'condensed', got {self.form!r}"
            )
        if self.mode not in ("sqp", "rti"):
            raise OptionError(f"SQPSettings.mode must be 'sqp' or 'rti', got {self.mode!r}")
        if self.globalization not in ("line_search", "none"):
            raise OptionError(
                "SQPSettings.globalization must be 'line_search' or 'none', got "
                f"{self.globalization!r}"
            )
        if self.rti_initialization not in ("sqp", "none"):
            raise OptionError(
                "SQPSettings.rti_initialization must be 'sqp' or 'none', got "
                f"{self.rti_initialization!r}"
            )
        if isinstance(self.max_iterations, bool) or int(self.max_iterations) < 1:
            raise OptionError(f"max_iterations must be >= 1, got {self.max_iterations!r}")
        for name in ("step_tol", "feasibility_tol", "armijo", "min_step", "elastic_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise OptionError(f"SQPSettings.{name} must be positive, got {v!r}")
        if not 0.0 < self.backtrack < 1.0:
            raise OptionError(f"SQPSettings.backtrack must be in (0, 1), got {self.backtrack}")
        if not self.penalty_factor > 1.0:
            raise OptionError(f"penalty_factor must be > 1, got {self.penalty_factor}")
        if not self.regularization >= 0.0:
            raise OptionError(f"regularization must be >= 0, got {self.regularization}")


@dataclass(frozen=True)
class SQPReport:
    """What one controller step's SQP/RTI did (``ControlStep.info["sqp"]``).

    Attributes
    ----------
    mode : str
        ``"sqp"``, ``"rti"`` or ``"rti-init"`` (converged SQP at the first RTI step).
    iterations : int
        Number of QPs solved.
    converged : bool
        Step and violation below tolerance (always False for a plain RTI step).
    step_norms : tuple of float
        ``||Delta y||_inf`` of each full QP step.
    step_sizes : tuple of float
        Accepted line-search step ``t`` per iteration.
    qp_statuses : tuple of Status
    qp_iterations : tuple of int
        Solver iterations of each QP.
    merit : tuple of float
        Merit value after each iteration (nan without line search).
    violation : float
        Final l1 constraint violation (nonlinear dynamics and inequalities).
    penalty : float
        Final penalty parameter ``nu``.
    time_linearize, time_update, time_solve, time_glue : float
        Seconds in Jacobian evaluation, data updates (building and loading ``Ax, q, l, u``),
        the solver (wall time of ``Solver.solve`` minus its update), and everything else.
    message : str
        How the iteration ended; it also says when the elastic mode was used.
    elastic_iterations : int
        Iterations whose QP was infeasible and whose step came from the l1-elastic QP
        (:mod:`robmpc.controllers.sqp_globalization`); 0 when every QP was feasible.
    """

    mode: str
    iterations: int
    converged: bool
    step_norms: tuple[float, ...]
    step_sizes: tuple[float, ...]
    qp_statuses: tuple[Status, ...]
    qp_iterations: tuple[int, ...]
    merit: tuple[float, ...]
    violation: float
    penalty: float
    time_linearize: float
    time_update: float
    time_solve: float
    time_glue: float
    message: str = ""
    elastic_iterations: int = 0


def _describe_ocp(ocp: Any) -> str:
    """``ocp``'s type, and its model kind when it is an :class:`OCP` (for error messages)."""
    if isinstance(ocp, OCP):
        return f"an OCP of a {ocp.kind} model"
    return type(ocp).__name__


class _Timer:
    __slots__ = ("glue", "lin", "solve", "t0", "upd")

    def __init__(self) -> None:
        self.lin = self.upd = self.solve = 0.0
        self.t0 = time.perf_counter()
        self.glue = 0.0

    def total(self) -> float:
        return time.perf_counter() - self.t0


# ----------------------------------------------------------------------------------------------
# nominal successive linearization
# ----------------------------------------------------------------------------------------------


class SuccessiveLinearizationMPC(Controller):
    r"""Nonlinear MPC by successive linearization (converged SQP or RTI).

    See the module docstring for the algorithm and references (Diehl, Bock, Schlöder 2005;
    Gros et al. 2020). One iteration at the trajectory :math:`\bar y = (\bar x, \bar u)`:

    1. Jacobians of all stages in one call, :math:`A_k, B_k, c_k` with
       :math:`c_k = F(\bar x_k,\bar u_k) - A_k\bar x_k - B_k\bar u_k`;
    2. load the values into the fixed-pattern QP (``Ax``, ``l``, ``u``) and solve it;
    3. step :math:`d = y_{QP} - \bar y`; ``mode="sqp"``: backtracking on the l1 merit
       :math:`\phi_\nu(y) = J(y) + \sum_i \nu_i |c_i(y)|` with :math:`\nu_i \ge 2|\lambda_i|`
       and the Armijo test :math:`\phi(\bar y + t d) \le \phi(\bar y) + \eta t D`,
       :math:`D = \nabla J^\top d - \sum_i \nu_i |c_i(\bar y)|` (a bound of the directional
       derivative: Nocedal & Wright, Thm. 18.2); repeat until :math:`\|d\|_\infty \le`
       ``step_tol`` (in the scaled variables, :attr:`SQPSettings.scaling`).

    With the Gauss-Newton Hessian the SQP converges linearly to a KKT point of the discretized
    OCP (fast when the multipliers times the curvature of the dynamics are small).

    Parameters
    ----------
    ocp : OCP
        Of a nonlinear model (``ocp.kind == "nonlinear"``).
    solver : str
        QP backend, or ``"auto"`` (default): clarabel for the sparse form, DAQP for a small
        condensed QP (:func:`robmpc.controllers.base.resolve_solver`); the fast path needs a
        backend with matrix-value updates.
    settings : SQPSettings, optional
    on_failure : {"fallback", "raise"}
        See :mod:`robmpc.controllers.base` (shifted previous plan; the terminal law
        ``u = s - K_f (x - r)`` without a plan).
    warm_start, eps_abs, eps_rel, max_iter, time_limit, preset, solver_options :
        QP solver options (:class:`ControllerOptions`).
    initial_guess : (X (N+1, nx), U (N, nu)), optional
        Linearization trajectory of the first step (default: the measured state held
        constant and the input reference). The model and its Jacobians are evaluated along
        it at construction.

    Raises
    ------
    ModelError
        The model fails or overflows along ``initial_guess`` (the message names the stage).

    Attributes
    ----------
    ocp : OCP
    lqp : LinearizedQP
    solver : robmpc.Solver
    last_report : SQPReport or None
    preparation_time : float
        Wall time of the last :meth:`prepare` (s).
    """

    def __init__(
        self,
        ocp: NonlinearOCP,
        solver: str = "auto",
        *,
        settings: SQPSettings | None = None,
        on_failure: str = "fallback",
        warm_start: bool = True,
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        solver_options: dict[str, Any] | None = None,
        initial_guess: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> None:
        if not (isinstance(ocp, OCP) and ocp.kind == "nonlinear"):
            raise ValidationError(
                f"ocp must be a robmpc.OCP of a nonlinear model, got {_describe_ocp(ocp)}"
            )
        if settings is None:
            settings = SQPSettings()
        if not isinstance(settings, SQPSettings):
            raise OptionError(f"settings must be an SQPSettings, got {type(settings).__name__}")
        opts = ControllerOptions.from_keywords(
            solver=solver,
            on_failure=on_failure,
            warm_start=warm_start,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            time_limit=time_limit,
            preset=preset,
            solver_options=solver_options,
        )
        Controller.__init__(self, opts)
        self.settings = settings
        self._build(ocp)
        self._initial_guess = None
        if initial_guess is not None:
            X0 = as_matrix("initial_guess[0]", initial_guess[0], (self.horizon + 1, self.nx))
            U0 = as_matrix("initial_guess[1]", initial_guess[1], (self.horizon, self.nu))
            self._check_guess(X0, U0)
            self._initial_guess = (X0, U0)
        self._reset_state()

    def _check_guess(self, X: FloatArray, U: FloatArray) -> None:
        """Raise a ModelError naming ``initial_guess`` if the model or its Jacobians fail on it.

        A guess where ``F`` overflows would otherwise reach the QP solver as NaN data and
        come back as the solver's own complaint about its data.
        """
        try:
            with np.errstate(all="ignore"):
                A, B, _, Fv = self._linearize_rows(X[:-1], U)
        except ModelError as exc:
            raise ModelError(
                f"initial_guess: the model fails along the guess ({exc}); give states and "
                "inputs inside the model's domain (e.g. a simulation that stays bounded)"
            ) from None
        # beyond sqrt(max float) the solver's products and factorizations overflow
        huge = math.sqrt(np.finfo(float).max)
        with np.errstate(invalid="ignore"):
            bad = ~(
                (np.abs(Fv) < huge).all(axis=1)
                & (np.abs(A) < huge).all(axis=(1, 2))
                & (np.abs(B) < huge).all(axis=(1, 2))
            )
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ModelError(
                f"initial_guess: F or its Jacobians overflow (NaN, inf or beyond 1e154) at "
                f"stage {k} of the guess "
                f"(x = {X[k]}, u = {U[k]}); give states and inputs inside the model's domain "
                "(e.g. a simulation that stays bounded)"
            )

    # -- construction --------------------------------------------------------------------------
    def _build(self, ocp: NonlinearOCP) -> None:
        from robmpc.backends import Solver

        self.ocp = ocp
        self.model = ocp.model
        self.nx, self.nu, self.horizon = ocp.nx, ocp.nu, ocp.horizon
        if not hasattr(self, "K"):
            self.K = None
        c = ocp.cost
        assert c.P is not None
        self.scaling: VariableScaling = variable_scaling(ocp, self.settings.scaling)
        self._elastic: tuple[LinearizedQP, Any] | None = None
        self.lqp = self._linearized_qp(ocp.soft_state)
        self.cqp: CondensedLinearizedQP | None = None
        form = self.settings.form
        if form == "auto":
            form = "sparse"  # measured faster at the sizes tried (see SQPSettings.form)
        elif form == "condensed":
            self.cqp = CondensedLinearizedQP(self.lqp)
        self.form = form
        program = self.lqp.qp if self.cqp is None else self.cqp.qp
        if self.cqp is None:
            program = self._representative(program)
        # a backend without native matrix updates still works (robmpc.Solver sets it up
        # again), it is just not the fast path
        name, kwargs = self.options.backend(program, form, inner_tol=self.settings.step_tol)
        self.solver = Solver(program, name, **kwargs)
        self._refs = (ocp.state_reference, ocp.input_reference)
        self._q_refs = self.lqp.cost_vector(*self._refs)

    def _linearized_qp(self, soft: SoftConstraints | None) -> LinearizedQP:
        """The SQP subproblem's pattern for this OCP, in the controller's variable scaling,
        with the state (and terminal) rows softened by ``soft`` (None: hard)."""
        ocp, c = self.ocp, self.ocp.cost
        assert c.P is not None
        sc = self.scaling
        return LinearizedQP(
            ocp.nx,
            ocp.nu,
            ocp.horizon,
            np.asarray(c.Q),
            np.asarray(c.R),
            np.asarray(c.P),
            None if c.S is None else np.asarray(c.S),
            ocp.F,
            ocp.f,
            ocp.G,
            ocp.g,
            ocp.Hf,
            ocp.hf,
            ocp.state_margins,
            ocp.input_margins,
            self.settings.regularization,
            soft,
            sc.x_scale,
            sc.u_scale,
            sc.x_offset,
            sc.u_offset,
        )

    def _representative(self, program: Any) -> Any:
        """``program`` with the Jacobians at the terminal reference in place of zeros.

        Solvers that equilibrate the data at setup and keep that scaling through in-place
        updates (Clarabel, OSQP) then equilibrate a linearization of the model instead of a
        program without dynamics coupling (on the soft CSTR the latter left Clarabel at its
        iteration limit on QPs it solves in 15 iterations from a fresh setup).
        """
        from robmpc.programs import QP

        ocp = self.ocp
        try:
            lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
            N = self.horizon
            A = np.broadcast_to(np.asarray(lin.A, dtype=float), (N, self.nx, self.nx))
            B = np.broadcast_to(np.asarray(lin.B, dtype=float), (N, self.nx, self.nu))
            Ax = self.lqp.constraint_values(A, B)
        except (ModelError, ValidationError, DimensionError):
            return program
        if not np.all(np.isfinite(Ax)):
            return program
        Am = program.A.copy()
        Am.data = Ax
        return QP(program.P, program.q, Am, program.l, program.u)

    def _reset_state(self) -> None:
        self._guess: tuple[FloatArray, FloatArray] | None = None
        self._pending: tuple[FloatArray, FloatArray] | None = None
        # (plan states, v_N, (A, B, c, F) of the shifted plan): see _sqp's ``_shift_lin``
        self._pending_lin: tuple[FloatArray, FloatArray, _Linearization] | None = None
        self._shift_lin: tuple[FloatArray, _Linearization] | None = None
        self._prepared: dict[str, Any] | None = None
        self.last_report: SQPReport | None = None
        self.preparation_time = float("nan")
        self._penalty: FloatArray | float = 0.0  # per-row penalties once a step has run

    def reset(self) -> None:
        """Forget the previous plan, the linearization trajectory and the counters."""
        Controller.reset(self)
        self._reset_state()

    def _rebuild_solvers(self) -> None:
        """Build the linearized QP and its solver again from :attr:`options`."""
        self._build(self.ocp)

    # -- helpers -------------------------------------------------------------------------------
    def _references(self, sref: Any, iref: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        if sref is None and iref is None:
            return self._refs[0], self._refs[1], self._q_refs
        N = self.horizon
        xr = (
            self._refs[0]
            if sref is None
            else stage_reference("state_reference", sref, N + 1, self.nx)
        )
        ur = self._refs[1] if iref is None else stage_reference("input_reference", iref, N, self.nu)
        return xr, ur, self.lqp.cost_vector(xr, ur)

    def terminal_law(self, z: FloatArray) -> FloatArray:
        """Terminal law ``u = s_{N-1} - K_f (z - r_N)`` (LQR at the terminal reference)."""
        xr, ur = getattr(self, "_last_refs", self._refs)
        return np.asarray(ur[-1] - self.ocp.K_terminal @ (z - xr[-1]), dtype=float)

    def _terminal_step(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        v = self.terminal_law(z)
        try:
            return v, np.asarray(self.model.step(z, v), dtype=float)
        except ModelError:  # the model fails at (z, v): hold z (only used for a shifted plan)
            return v, np.array(z, dtype=float)

    def _default_guess(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self._initial_guess is not None and self._last_plan is None:
            X, U = self._initial_guess
            return X.copy(), U.copy()
        _, ur = self._refs
        return np.tile(x, (self.horizon + 1, 1)), np.array(ur, dtype=float)

    def _lazy_shift(self) -> bool:
        """Whether the shift's terminal step may come out of the next linearization batch.

        True unless a subclass overrides the shift or the terminal step (then it is done
        eagerly, by :meth:`_shifted`).
        """
        cls = type(self)
        return (
            cls._shifted is SuccessiveLinearizationMPC._shifted
            and cls._terminal_step is SuccessiveLinearizationMPC._terminal_step
        )

    def _shifted(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        vN, zN1 = self._terminal_step(X[-1])
        return np.vstack([X[1:], zN1[None]]), np.vstack([U[1:], vN[None]])

    def _linearize(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        A, B, c = self._linearize_values(X, U)[:3]
        return A, B, c

    def _linearize_values(self, X: FloatArray, U: FloatArray) -> _Linearization:
        """``(A, B, c, F)`` of all stages; ``F = F(x_k, u_k)`` comes out of the same batch."""
        return self._linearize_rows(X[:-1], U)

    def _linearize_rows(self, Xs: FloatArray, U: FloatArray) -> _Linearization:
        """``(A, B, c, F)`` at the points ``(Xs[k], U[k])`` (one batched model call)."""
        m = self.model
        vj = getattr(m, "_values_and_jacobians", None)
        if (
            vj is None
            or type(m).linearize_stages is not NonlinearModel.linearize_stages
            or "linearize_stages" in getattr(m, "__dict__", {})
        ):  # a model with its own linearize_stages: use it
            A, B, c = self.model.linearize_stages(Xs, U)
            F = c + np.einsum("kij,kj->ki", A, Xs) + np.einsum("kij,kj->ki", B, U)
            return A, B, c, F
        F, A, B = vj(np.ascontiguousarray(Xs, dtype=float), np.ascontiguousarray(U, dtype=float))
        c = F - (A @ Xs[:, :, None])[:, :, 0]  # batched mat-vecs (cheaper than einsum here)
        c -= (B @ U[:, :, None])[:, :, 0]
        return A, B, c, F

    def _merit(
        self,
        y: FloatArray,
        x0: FloatArray,
        q: FloatArray,
        nu: FloatArray | float,
        Fv: FloatArray | None = None,
        want_objective: bool = True,
    ) -> tuple[float, float, FloatArray | None]:
        """``(phi_nu(y), h(y), v(y))``: merit, l1 violation and the violation per QP row.

        ``phi = J + sum_i nu_i v_i`` (:mod:`robmpc.controllers.sqp_globalization`), the rows
        in the program's (scaled) units. ``(inf, inf, None)`` if ``F`` fails; with
        ``want_objective=False`` phi is nan.
        """
        if Fv is None:
            X, U = self.lqp.unpack(y)
            try:
                Fv = np.asarray(self.model.step(X[:-1], U), dtype=float)
            except ModelError:
                return math.inf, math.inf, None
        v = self.lqp.violations(y, x0, Fv)
        h = float(v.sum())
        if not math.isfinite(h):
            return math.inf, math.inf, None
        if not want_objective:
            return math.nan, h, v
        J = self.lqp.objective(y, q)[0]
        return J + float(np.dot(nu, v)) if np.ndim(nu) else J + float(nu) * h, h, v

    def _qp(
        self,
        X: FloatArray,
        U: FloatArray,
        x0: FloatArray,
        q: FloatArray,
        tm: _Timer,
        lin: _Linearization | None = None,
        w_bar: FloatArray | None = None,
    ) -> tuple[Any, FloatArray | None, FloatArray | None, FloatArray]:
        """Linearize at (X, U) (or use ``lin``), load values and solve.

        ``w_bar``: the iterate's decision vector (the centre of the condensed program).

        Returns ``(solution, y, lambda, F)``: the solver's solution, the primal and dual
        solution in the variables and rows of the sparse QP (None when the QP failed) and
        ``F(X_k, U_k)``.
        """
        t0 = time.perf_counter()
        A, B, c, Fv = self._linearize_values(X, U) if lin is None else lin
        t1 = time.perf_counter()
        cqp = self.cqp
        if cqp is None:
            Ax = self.lqp.constraint_values(A, B)
            lo, up = self.lqp.bounds(x0, c, A, B)
            t2 = time.perf_counter()
            sol = self.solver.solve(q=q, l=lo, u=up, Ax=Ax, warm_start=self.options.warm_start)
            t3 = time.perf_counter()
            ys, lam = sol.x, sol.y
            t4 = t3
        else:
            Ax = cqp.condense(A, B, c, q)
            # centred at the iterate: the program's variable is the step (see the class notes)
            qz, lo, up = cqp.vectors(x0, None if w_bar is None else w_bar[cqp.n_states :])
            t2 = time.perf_counter()
            sol = self.solver.solve(q=qz, l=lo, u=up, Ax=Ax, warm_start=self.options.warm_start)
            t3 = time.perf_counter()
            ys = lam = None
            if sol.x is not None:
                ys, lam = cqp.expand(sol.x, sol.y, x0)
            t4 = time.perf_counter()
        tm.lin += t1 - t0
        tm.upd += t2 - t1 + t4 - t3
        tm.solve += t3 - t2
        return sol, ys, lam, Fv

    # -- converged SQP -------------------------------------------------------------------------
    def _sqp(
        self,
        x0: FloatArray,
        q: FloatArray,
        X: FloatArray,
        U: FloatArray,
        mode: str = "sqp",
        fill_last: bool = False,
        lin0: _Linearization | None = None,
    ) -> tuple[Status, FloatArray, FloatArray, SQPReport]:
        """Converged SQP from ``(X, U)``.

        ``fill_last``: ``X[-1]`` is a placeholder for ``F(X[-2], U[-1])`` (the shifted guess's
        terminal step), taken from the first linearization batch, which evaluates it anyway.
        ``lin0``: ``(A, B, c, F)`` at ``(X[:-1], U)`` if already known (the previous step's
        last line-search batch, see ``_shift_lin``).

        Sets ``self._shift_lin``: when the iteration stops on the rate test right after a
        full step, the line search evaluated that step with the Jacobians on the ``N`` stages
        *and* the terminal point ``(z_N, terminal_law(z_N))``; rows ``1..N`` of that batch are the
        linearization of the shifted plan, which the next step's first QP needs. Stored as
        ``(v_N, (A, B, c, F))``; None otherwise.
        """
        st = self.settings
        tm = _Timer()
        lqp = self.lqp
        y = lqp.pack(X, U)
        nu = np.zeros(lqp.m) + self._penalty  # one penalty per QP row
        monotone = st.penalty_update == "monotone"
        norms: list[float] = []
        sizes: list[float] = []
        stats: list[Status] = []
        its: list[int] = []
        merits: list[float] = []
        status = Status.MAX_ITER
        message = f"iteration limit {st.max_iterations} reached"
        converged = False
        h = math.nan
        n_elastic = 0
        cache: _Linearization | None = lin0
        # (v, J, grad J) at the current y when known (the accepted line-search trial point)
        at_y: tuple[FloatArray, float, FloatArray] | None = None
        shift_lin: tuple[FloatArray, _Linearization] | None = None
        # the rate stop can hand the next step its first linearization (see the docstring)
        shift_ok = st.contraction_stop and self._lazy_shift()
        for it in range(st.max_iterations):
            shift_lin = None
            if it == st.max_iterations // 2:
                # not converged in half the budget: Powell's decreasing penalties can make the
                # iteration cycle (Chamberlain et al. 1982); the monotone update cannot
                monotone = True
            Xc, Uc = lqp.unpack(y)
            try:
                sol, ys, lam_qp, Fv = self._qp(Xc, Uc, x0, q, tm, cache, y)
            except ModelError as exc:
                status, message = Status.NUMERICAL_ERROR, f"model evaluation failed: {exc}"
                break
            except np.linalg.LinAlgError as exc:
                status = Status.NUMERICAL_ERROR
                message = f"condensed QP: Hessian not positive definite ({exc})"
                break
            if fill_last:
                # the QP does not depend on X[-1] (only on the linearization of stages
                # 0..N-1), the iterate does: put the terminal step in before the step d
                fill_last = False
                X = X.copy()
                X[-1] = Fv[-1]
                y = lqp.pack(X, U)
            stats.append(sol.status)
            its.append(int(sol.iterations))
            sigma: FloatArray | None = None  # linearized violation left by an elastic step
            if not sol.status.is_success or ys is None:
                ys = None
                if self._elastic_possible():
                    # infeasible linearization: the l1-elastic QP (sqp_globalization, Sl1QP)
                    el = self._elastic_qp(Xc, Uc, x0, q, tm, cache, Fv, nu)
                    if el is not None:
                        ys, lam_qp, sigma = el
                        n_elastic += 1
            if ys is None:
                status = sol.status
                message = f"QP {len(stats)} ended with status {sol.status.value}"
                break
            d = np.asarray(ys) - y
            dn = float(np.abs(d).max()) if d.size else 0.0
            norms.append(dn)
            t = 1.0
            if dn <= st.step_tol:
                # converged: the full step is below tolerance; feasibility is judged at the
                # linearization point (F(y) is known there), the step changes it by O(dn)
                if at_y is not None:
                    h = float(at_y[0].sum())
                else:
                    h = self._merit(y, x0, q, 0.0, Fv, want_objective=False)[1]
                y = y + d
                at_y = None
                sizes.append(1.0)
                merits.append(math.nan)
                if h <= st.feasibility_tol:
                    converged = True
                    status, message = Status.OPTIMAL, "converged"
                    break
                # not yet feasible at the linearization point (h is O(previous step^2)):
                # judge the new point with F only before paying for another QP
                h = self._merit(y, x0, q, 0.0, want_objective=False)[1]
                if h <= st.feasibility_tol:
                    converged = True
                    status, message = Status.OPTIMAL, "converged (feasible after the step)"
                    break
                if sigma is not None:
                    # a stationary point of the l1 penalty that violates the constraints
                    status = Status.INFEASIBLE
                    message = (
                        f"elastic mode: the iteration stalled at a point with constraint "
                        f"violation {h:.3g} (the problem looks locally infeasible)"
                    )
                    break
                cache = None  # y moved: the next QP linearizes at the new point
                continue
            if st.globalization == "line_search":
                nu = update_penalties(nu, lam_qp, st.penalty_factor, monotone)
                if at_y is not None:
                    v0, J0, grad = at_y
                else:
                    v_at_y = self._merit(y, x0, q, 0.0, Fv, want_objective=False)[2]
                    assert v_at_y is not None  # y is an accepted iterate: the model evaluated there
                    v0 = v_at_y
                    J0, grad = lqp.objective(y, q)
                pen0 = float(nu @ v0)
                phi0 = J0 + pen0
                # directional derivative bound (sqp_globalization); an elastic step leaves
                # the linearized violation sigma on the relaxed rows
                D = float(grad @ d) - pen0
                if sigma is not None:
                    D += float(nu @ sigma)
                ok = False
                # merit values below this change are rounding noise: the QP tolerance, and
                # the rounding of the defects F(x_k, u_k) - x_{k+1} (relative to the size of
                # F in the model's units, so larger for 350 K than for a deviation of 0)
                Xy = lqp.unpack(y)[0]
                mag = (np.abs(Fv) + np.abs(Xy[1:])) / lqp.x_scale
                noise = 1e-10 * (1.0 + abs(phi0)) + 10.0 * _EPS * float(
                    nu[lqp.rows.dyn] @ mag.reshape(-1)
                )
                # an exact QP step has D <= -d'Hd (sqp_globalization); the excess measures
                # the QP solver's error along d (an interior-point step at its tolerance can
                # even point uphill), and merit changes below it are not information
                if sigma is None:
                    excess = D + float(d @ (lqp.H_op @ d))
                    if excess > 0.0:
                        noise += 2.0 * excess
                cache = None
                # with the rate stop about to fire, the next QP will not be needed: evaluate
                # the full step with F only, or (default shift) with the Jacobians of the
                # stages and of the terminal point, which linearize the next step's guess
                expect_stop = False
                if st.contraction_stop and len(norms) >= 2 and norms[-2] > 0:
                    th = dn / norms[-2]
                    expect_stop = th < 0.5 and th / (1.0 - th) * dn <= st.step_tol
                v_t: FloatArray | None = None
                while t >= st.min_step:
                    yt = y + t * d
                    Ft = None
                    if t == 1.0 and expect_stop and shift_ok:
                        Xt, Ut = lqp.unpack(yt)
                        ta = time.perf_counter()
                        try:
                            vN = self.terminal_law(Xt[-1])
                            Ue = np.concatenate((Ut, vN[None]))
                            A_, B_, c_, F_ = self._linearize_rows(Xt, Ue)
                        except ModelError:  # e.g. at the terminal point: judge with F only
                            pass
                        else:
                            n_ = self.horizon
                            cache = (A_[:n_], B_[:n_], c_[:n_], F_[:n_])
                            shift_lin = (vN, (A_[1:], B_[1:], c_[1:], F_[1:]))
                            Ft = F_[:n_]
                        tm.lin += time.perf_counter() - ta
                    elif t == 1.0 and not expect_stop:
                        # full step: evaluate it with the Jacobians (one vectorized call),
                        # reused by the next QP when the step is accepted
                        Xt, Ut = lqp.unpack(yt)
                        ta = time.perf_counter()
                        try:
                            cache = self._linearize_values(Xt, Ut)
                            Ft = cache[3]
                        except ModelError:
                            cache = None
                        tm.lin += time.perf_counter() - ta
                        if cache is None:
                            t *= st.backtrack
                            continue
                    _, h_t, v_t = self._merit(yt, x0, q, 0.0, Ft, want_objective=False)
                    J_t, g_t = lqp.objective(yt, q)
                    phi_t = J_t + float(nu @ v_t) if v_t is not None else math.inf
                    if phi_t <= phi0 + st.armijo * t * min(D, 0.0) + noise:
                        ok = True
                        break
                    t *= st.backtrack
                    cache = shift_lin = None
                if not ok:
                    status = Status.NUMERICAL_ERROR
                    message = (
                        f"line search failed at iteration {len(stats)} (step {dn:.3g}, "
                        f"directional derivative {D:.3g})"
                    )
                    break
                merits.append(phi_t)
                h = h_t
                y = yt
                at_y = (v_t, J_t, g_t) if v_t is not None else None
            else:
                merits.append(math.nan)
                cache = None
                y = y + t * d
                at_y = None
            sizes.append(t)
            if (
                st.contraction_stop
                and t == 1.0
                and sigma is None
                and len(norms) >= 2
                and st.globalization == "line_search"
                and norms[-2] > 0
            ):
                theta = dn / norms[-2]
                if theta < 0.5 and theta / (1.0 - theta) * dn <= st.step_tol:
                    if h <= st.feasibility_tol:
                        converged = True
                        status = Status.OPTIMAL
                        message = f"converged (rate estimate {theta:.2g})"
                        break
        self._penalty = nu
        self._shift_lin = shift_lin if converged else None
        self._last_slacks = lqp.slacks(y)
        if math.isnan(h):
            h = self._merit(y, x0, q, 0.0, want_objective=False)[1]
        if n_elastic:
            message += f"; elastic mode (l1-relaxed state/terminal rows) in {n_elastic} QP(s)"
        Xf, Uf = lqp.unpack(y)
        total = tm.total()
        rep = SQPReport(
            mode=mode,
            iterations=len(stats),
            converged=converged,
            step_norms=tuple(norms),
            step_sizes=tuple(sizes),
            qp_statuses=tuple(stats),
            qp_iterations=tuple(its),
            merit=tuple(merits),
            violation=float(h),
            penalty=float(np.max(nu)) if nu.size else 0.0,
            time_linearize=tm.lin,
            time_update=tm.upd,
            time_solve=tm.solve,
            time_glue=max(total - tm.lin - tm.upd - tm.solve, 0.0),
            message=message,
            elastic_iterations=n_elastic,
        )
        return status, Xf.copy(), Uf.copy(), rep

    def _elastic_possible(self) -> bool:
        """Whether an infeasible QP can be relaxed (hard state or terminal rows exist)."""
        ocp = self.ocp
        if ocp.soft_state is not None:
            return False
        return (ocp.F is not None and ocp.F.shape[0] > 0) or (
            ocp.Hf is not None and ocp.Hf.shape[0] > 0
        )

    def _elastic_qp(
        self,
        X: FloatArray,
        U: FloatArray,
        x0: FloatArray,
        q: FloatArray,
        tm: _Timer,
        lin: _Linearization | None,
        Fv: FloatArray,
        nu: FloatArray,
    ) -> tuple[FloatArray, FloatArray | None, FloatArray] | None:
        """Solve the l1-elastic QP at ``(X, U)`` (:mod:`~robmpc.controllers.sqp_globalization`).

        Returns ``(y, lambda, sigma)`` in the variables and rows of the plain QP (``sigma``
        the slacks placed on the relaxed rows, zero elsewhere), or None if it fails too.
        """
        from robmpc.backends import Solver

        lqp = self.lqp
        if self._elastic is None:
            el = self._linearized_qp(
                SoftConstraints(weight=1.0, quadratic_weight=0.0, terminal=True)
            )
            name, kwargs = self.options.backend(el.qp, "sparse", inner_tol=self.settings.step_tol)
            solver = Solver(el.qp, name, **kwargs)
            self._elastic = (el, solver)
        el, solver = self._elastic
        t0 = time.perf_counter()
        A, B, c, _ = self._linearize_values(X, U) if lin is None else lin
        rho = elastic_weight(nu, self.settings.elastic_weight)
        qe = np.concatenate([q, np.full(el.n_slack, rho)])
        Ax = el.constraint_values(A, B)
        lo, up = el.bounds(x0, c, A, B)
        t1 = time.perf_counter()
        sol = solver.solve(q=qe, l=lo, u=up, Ax=Ax, warm_start=False)
        tm.upd += t1 - t0
        tm.solve += time.perf_counter() - t1
        if not sol.status.is_success or sol.x is None:
            return None
        ye = np.asarray(sol.x)
        n = lqp.n
        y = ye[:n]
        lam = None if sol.y is None else np.asarray(sol.y)[: lqp.m]
        # the linearized violation of each plain row at the step: the slacks of the relaxed
        # (state, terminal) rows, zero elsewhere
        sigma = np.zeros(lqp.m)
        sl = ye[n:]
        rs, rt = lqp.rows.state, lqp.rows.term
        ns_x = rs.stop - rs.start
        sigma[rs] = sl[:ns_x]
        sigma[rt] = sl[ns_x:]
        return y, lam, np.maximum(sigma, 0.0)

    # -- real-time iteration -------------------------------------------------------------------
    def prepare(
        self,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> None:
        """RTI preparation phase: linearize along the shifted previous solution, load values.

        Runs before the next measurement is available: shifts the last plan by one stage
        (appending the terminal law), evaluates all Jacobians in one call and loads ``Ax``,
        ``q`` and the dynamics part of ``l, u`` into the solver. Does nothing without a
        previous plan (the first :meth:`feedback` then initializes, see
        :attr:`SQPSettings.rti_initialization`). Model failures are recorded and surface as a
        failed status at the next :meth:`feedback`.
        """
        t0 = time.perf_counter()
        xr, ur, q = self._references(state_reference, input_reference)
        self._prepared = None
        lazy = self._pending is not None and self._guess is None and self._lazy_shift()
        if lazy:
            # shift lazily: the terminal step F(z_N, v_N) is the last row of the batch below
            assert self._pending is not None
            Xp, Up = self._pending
            self._pending = None
            vN = self.terminal_law(Xp[-1])
            X, U = np.concatenate((Xp[1:], Xp[-1:])), np.concatenate((Up[1:], vN[None]))
        else:
            guess = self._take_guess()
            if guess is None:
                self.preparation_time = time.perf_counter() - t0
                return
            X, U = guess
        tm = _Timer()
        lo: FloatArray | None
        up: FloatArray | None
        w_bar: FloatArray | None = None
        try:
            ta = time.perf_counter()
            A, B, c, F = self._linearize_values(X, U)
            if lazy:
                X[-1] = F[-1]
                self._guess = (X, U)
            tb = time.perf_counter()
            if self.cqp is None:
                Ax = self.lqp.constraint_values(A, B)
                lo, up = self.lqp.bounds(X[0], c, A, B)
                self.solver.update(q=q, Ax=Ax)
            else:
                # condensed: the x0-dependent parts of q, l, u are affine maps applied at the
                # feedback (CondensedLinearizedQP.vectors), centred at the guess's inputs
                Ax = self.cqp.condense(A, B, c, q)
                self.solver.update(Ax=Ax)
                lo = up = None
                w_bar = self.lqp.pack(X, U)[self.cqp.n_states :]
            tc = time.perf_counter()
            tm.lin, tm.upd = tb - ta, tc - tb
            self._prepared = {
                "lo": lo,
                "up": up,
                "q": q,
                "refs": (xr, ur),
                "timer": tm,
                "w_bar": w_bar,
            }
        except ModelError as exc:
            self._prepared = {"error": f"model evaluation failed: {exc}", "refs": (xr, ur)}
        except np.linalg.LinAlgError as exc:
            self._prepared = {
                "error": f"condensed QP: Hessian not positive definite ({exc})",
                "refs": (xr, ur),
            }
        self.preparation_time = time.perf_counter() - t0

    def _rti_feedback(self, x0: FloatArray) -> tuple[Status, FloatArray, FloatArray, SQPReport]:
        prep = self._prepared
        assert prep is not None
        tm: _Timer = prep["timer"]
        tm.t0 = time.perf_counter()
        cqp = self.cqp
        if cqp is None:
            lo, up = prep["lo"], prep["up"]
            rows = self.lqp.rows.init
            x0s = self.lqp.initial_state(x0)
            lo[rows] = x0s
            up[rows] = x0s
            ts = time.perf_counter()
            sol = self.solver.solve(l=lo, u=up, warm_start=self.options.warm_start)
        else:
            qz, lo, up = cqp.vectors(x0, prep["w_bar"])
            ts = time.perf_counter()
            sol = self.solver.solve(q=qz, l=lo, u=up, warm_start=self.options.warm_start)
        tm.solve = time.perf_counter() - ts
        self._prepared = None
        ok = sol.status.is_success and sol.x is not None
        if ok:
            xs = np.asarray(sol.x)
            ys = xs if cqp is None else cqp.expand(xs, None, x0)[0]
            X, U = self.lqp.unpack(ys)
            X, U = X.copy(), U.copy()
            self._last_slacks = self.lqp.slacks(ys)
        else:
            X = np.zeros((self.horizon + 1, self.nx))
            U = np.zeros((self.horizon, self.nu))
        total = tm.total()
        rep = SQPReport(
            mode="rti",
            iterations=1,
            converged=False,
            step_norms=(),
            step_sizes=(1.0,),
            qp_statuses=(sol.status,),
            qp_iterations=(int(sol.iterations),),
            merit=(math.nan,),
            violation=math.nan,
            penalty=math.nan,
            time_linearize=tm.lin,
            time_update=tm.upd,
            time_solve=tm.solve,
            time_glue=max(total - tm.solve, 0.0),
            message="rti step" if ok else f"QP ended with status {sol.status.value}",
        )
        return sol.status, X, U, rep

    # -- Controller interface ------------------------------------------------------------------
    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        xr, ur, q = self._references(state_reference, input_reference)
        self._last_refs = (xr, ur)
        st = self.settings
        if st.mode == "rti" and self._prepared is not None and "error" in self._prepared:
            err = self._prepared["error"]
            self._prepared = None
            self._guess = self._pending = None
            return _Outcome(Status.NUMERICAL_ERROR, None, float("nan"), {"error": err})
        if st.mode == "rti" and self._prepared is not None:
            status, X, U, rep = self._rti_feedback(x)
        else:
            fill_last = False
            lin0 = None
            if (
                st.mode == "sqp"
                and self._pending is not None
                and self._guess is None
                and self._lazy_shift()
            ):
                # shift lazily: the terminal step F(z_N, v_N) comes out of the first
                # linearization batch of the SQP (one model evaluation less per step)
                Xp, Up = self._pending
                self._pending = None
                vN = self.terminal_law(Xp[-1])
                X0 = np.concatenate((Xp[1:], Xp[-1:]))
                U0 = np.concatenate((Up[1:], vN[None]))
                fill_last = True
                pl = self._pending_lin
                if pl is not None and pl[0] is Xp and bool((pl[1] == vN).all()):
                    lin0 = pl[2]  # the previous step's last batch (see _sqp)
            else:
                guess = self._take_guess()
                if guess is not None:
                    X0, U0 = guess
                else:
                    X0, U0 = self._default_guess(x)
            if st.mode == "rti" and st.rti_initialization == "none":
                self._guess = (X0, U0)
                self.prepare(state_reference=state_reference, input_reference=input_reference)
                if self._prepared is None or "error" in self._prepared:
                    err = "model evaluation failed" if self._prepared is None else ""
                    err = err or self._prepared["error"]  # type: ignore[index]
                    self._prepared = None
                    self._guess = None
                    return _Outcome(Status.NUMERICAL_ERROR, None, float("nan"), {"error": err})
                status, X, U, rep = self._rti_feedback(x)
            else:
                mode = "sqp" if st.mode == "sqp" else "rti-init"
                status, X, U, rep = self._sqp(x, q, X0, U0, mode, fill_last, lin0)
        self.last_report = rep
        info: dict[str, Any] = {
            "sqp": rep,
            "iterations": rep.iterations,
            "qp_statuses": rep.qp_statuses,
            "step_norms": rep.step_norms,
            "time_linearize": rep.time_linearize,
            "time_update": rep.time_update,
            "time_solve": rep.time_solve,
            "time_glue": rep.time_glue,
            "preparation_time": self.preparation_time,
        }
        if rep.message and not status.is_success:
            info["error"] = rep.message
        if not status.is_success:
            self._guess = self._pending = None
            return _Outcome(status, None, rep.time_solve, info)
        self._after_solve(X, U)
        shift_lin = self._shift_lin if rep.mode == "sqp" else None
        if shift_lin is not None:
            self._pending_lin = (X, shift_lin[0], shift_lin[1])
        ocp = self.ocp

        def cost_fn(p: Plan) -> float:
            return ocp.trajectory_cost(p.states, p.inputs, xr, ur)

        slacks = {k: v.copy() for k, v in getattr(self, "_last_slacks", {}).items()}
        plan = Plan(X, U, solution=self.solver.last_solution, slacks=slacks, cost_fn=cost_fn)
        return _Outcome(status, plan, rep.time_solve, info)

    def _after_solve(self, X: FloatArray, U: FloatArray) -> None:
        """Remember the solution; it is shifted lazily (in the preparation phase)."""
        self._pending = (X, U)
        self._pending_lin = None
        self._guess = None

    def _take_guess(self) -> tuple[FloatArray, FloatArray] | None:
        """The shifted previous solution (next linearization trajectory), or None."""
        if self._pending is not None:
            X, U = self._pending
            self._pending = None
            try:
                self._guess = self._shifted(X, U)
            except ModelError:
                self._guess = None
        return self._guess

    def feedback(
        self,
        x: ArrayLike,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """RTI feedback phase: write ``x`` into the prepared QP and solve (one QP).

        In ``mode="sqp"`` this is the whole converged SQP. Returns the :class:`ControlStep`
        (with :class:`SQPReport` in ``info["sqp"]``).
        """
        try:
            return Controller.step(
                self, x, state_reference=state_reference, input_reference=input_reference
            )
        except BackendError:  # pragma: no cover - Controller.step already maps these
            raise

    def step(
        self,
        x: ArrayLike,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """One sampling instant: :meth:`feedback`, then (RTI) :meth:`prepare` for the next.

        The preparation is done with the same references; its time is reported as
        ``preparation_time`` in the *next* step's info (and in :attr:`preparation_time`).
        """
        out = self.feedback(x, state_reference=state_reference, input_reference=input_reference)
        if self.settings.mode == "rti":
            if out.fallback and self._last_plan is not None:
                self._after_solve(self._last_plan.states, self._last_plan.inputs)
            self.prepare(state_reference=state_reference, input_reference=input_reference)
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(nx={self.nx}, nu={self.nu}, N={self.horizon}, "
            f"mode={self.settings.mode!r}, solver={self.options.solver!r})"
        )


# ----------------------------------------------------------------------------------------------
# terminal ingredients of the robust variants
# ----------------------------------------------------------------------------------------------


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


def _terminal_coordinates(A_K: FloatArray, P: FloatArray) -> FloatArray:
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
    from robmpc.sets import Polytope

    H = np.vstack([T, -T])
    h = np.concatenate([level + T @ xr, level - T @ xr])
    return Polytope(H, h)


def _terminal_cost_mode(mode: Any, ocp: NonlinearOCP) -> str:
    """Resolve ``terminal_cost``: ``"auto"`` -> ``"scale"`` for the default weight, else check.

    The default weight is the one :class:`NonlinearOCP` fills in for ``cost.P=None``: the DARE
    solution of the linearization at the terminal reference (recomputed and compared exactly;
    a user-given ``P`` equal to it bit for bit is treated as the default).
    """
    if mode not in ("auto", "scale", "check"):
        raise OptionError(f"terminal_cost must be 'auto', 'scale' or 'check', got {mode!r}")
    if mode != "auto":
        return str(mode)
    from robmpc.cost import riccati_terminal_weight

    lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
    try:
        _, P_dare = riccati_terminal_weight(lin.A, lin.B, ocp.cost.Q, ocp.cost.R, ocp.cost.S)
    except ValidationError:
        return "check"
    return "scale" if np.array_equal(np.asarray(ocp.cost.P), P_dare) else "check"


def _k1_ok(c_req: float, mode: str) -> bool:
    return c_req <= 1.0 or (mode == "scale" and c_req * _K1_SCALE_ROOM <= _K1_SCALE_MAX)


_TERMINAL_BOXES = 4096  # sub-box budget of terminal_check="interval"


def _terminal_check_mode(mode: Any) -> str:
    if mode not in ("sampled", "interval"):
        raise OptionError(f"terminal_check must be 'sampled' or 'interval', got {mode!r}")
    return str(mode)


def _certify_terminal_design(
    design: TerminalDesign, ocp: NonlinearOCP, interval_f: Any = None
) -> TerminalDesign:
    """``design`` with its invariance and cost decrease proved (``terminal_check="interval"``).

    Raises :class:`TighteningError` when the proof fails within the sub-box budget.
    """
    from dataclasses import replace

    from robmpc.interval import IntervalError
    from robmpc.tubes.terminal import certify_terminal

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
            max_boxes=_TERMINAL_BOXES,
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
            f"level set (level {design.alpha:.6g}) within {_TERMINAL_BOXES} sub-boxes; the "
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


def _design_terminal(
    kind: str,
    ocp: NonlinearOCP,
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
    ``terminal_cost`` (``"scale"`` or ``"check"``, resolved by :func:`_terminal_cost_mode`)
    says whether the OCP's terminal weight may be scaled up to get it.
    """
    model = ocp.model
    xr = ocp.state_reference[-1]
    ur = ocp.input_reference[-1]
    lin = model.linearize(xr, ur)
    K = ocp.K_terminal
    assert ocp.cost.P is not None
    T = _terminal_coordinates(lin.A - lin.B @ K, np.asarray(ocp.cost.P))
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


def _disturbance_vertices(model: Any, W: Any) -> FloatArray:
    """Vertices of ``E W`` in state coordinates."""
    from robmpc.tubes.estimates import _set_vertices

    V = _set_vertices("disturbance_set", W, None)
    if V is None or V.size == 0:
        raise ValidationError(
            "disturbance_set must be a box Polytope, a set with vertices() or an array of "
            f"vertices, got {type(W).__name__}"
        )
    E = np.asarray(getattr(model, "E", np.eye(V.shape[1])), dtype=float)
    if E.shape[1] != V.shape[1]:
        raise DimensionError(
            f"disturbance_set has dimension {V.shape[1]}, the model has nw = {E.shape[1]}"
        )
    return np.asarray(V @ E.T, dtype=float)


def _region_box(
    region: tuple[ArrayLike, ArrayLike] | None, nx: int, name: str = "region"
) -> tuple[FloatArray, FloatArray] | None:
    if region is None:
        return None
    lo = as_vector(f"{name}[0]", region[0], nx)
    hi = as_vector(f"{name}[1]", region[1], nx)
    if np.any(hi <= lo):
        raise ValidationError(f"{name}: every lower bound must be below the upper bound")
    return lo, hi


def _with_region_rows(
    ocp: NonlinearOCP, box: tuple[FloatArray, FloatArray] | None
) -> tuple[FloatArray | None, FloatArray | None]:
    """State rows of the OCP plus the rows of the region box (the tube must stay inside)."""
    F, f = ocp.F, ocp.f
    if box is None:
        return F, f
    I = np.eye(ocp.nx)
    Fr = np.vstack([I, -I])
    fr = np.concatenate([box[1], -box[0]])
    if F is None or f is None:
        return Fr, fr
    return np.vstack([F, Fr]), np.concatenate([f, fr])


def _robust_kwargs(
    on_failure: str,
    warm_start: bool,
    eps_abs: float | None,
    eps_rel: float | None,
    max_iter: int | None,
    time_limit: float | None,
    preset: str | None,
    solver_options: dict[str, Any] | None,
) -> dict[str, Any]:
    return {
        "on_failure": on_failure,
        "warm_start": warm_start,
        "eps_abs": eps_abs,
        "eps_rel": eps_rel,
        "max_iter": max_iter,
        "time_limit": time_limit,
        "preset": preset,
        "solver_options": solver_options,
    }


def _init_tightened(
    ctrl: Any,
    ocp: NonlinearOCP,
    state_set: Any,
    state_margins: Any,
    input_margins: Any,
    terminal_set: Any,
    K: FloatArray | None,
    solver: str,
    settings: SQPSettings | None,
    kwargs: dict[str, Any],
    terminal: TerminalDesign | None = None,
) -> None:
    """Set up a tube controller as the nominal SL-MPC of the tightened OCP.

    ``state_set`` replaces the OCP's state set when given (the region box added to it); the
    untightened OCP stays available as ``ctrl.nominal_ocp`` and the tube gain as ``ctrl.K``.
    A terminal design with ``cost_scale != 1`` replaces the terminal weight (the tightened
    ``ctrl.ocp`` has it; ``ctrl.nominal_ocp`` keeps the user's cost).
    """
    cost = ocp.cost
    if terminal is not None and terminal.cost_scale != 1.0:
        assert terminal.terminal_weight is not None
        cost = cost.with_terminal_weight(terminal.terminal_weight)
    tight = ocp.replace(
        cost=cost,
        state_set=ocp.state_set if state_set is None else state_set,
        state_margins=state_margins,
        input_margins=input_margins,
        terminal_set=terminal_set,
    )
    ctrl.K = K
    SuccessiveLinearizationMPC.__init__(ctrl, tight, solver, settings=settings, **kwargs)
    ctrl.nominal_ocp = ocp


# ----------------------------------------------------------------------------------------------
# Lipschitz tube
# ----------------------------------------------------------------------------------------------


def _lipschitz_nonempty(
    ctrl: Any,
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
    :func:`robmpc.tightening.check_nonempty`), the tube at that stage, the largest horizon
    that works and the remedies that shrink :math:`L^k \mu`. ``first`` is the stage of
    ``margins[0]``.
    """
    from robmpc.tightening import check_nonempty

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
    radii = ctrl.tube.radii(N)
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
        f"N = {N}: with L = {ctrl.L:.6g} ({ctrl.lipschitz_method}) and mu = "
        f"{ctrl.mu:.4g} the radius r_k = mu (L^k - 1)/(L - 1) is r_{k_bad} = "
        f"{radii[min(k_bad, radii.size - 1)]:.4g}, and the tightened {what} set is empty from "
        f"there on ({detail}). This is what the Lipschitz bound gives on this region, not a "
        "solver failure; what makes it smaller: " + "; ".join(fixes)
    )


class LipschitzTubeMPC(SuccessiveLinearizationMPC):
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
    the same for both), the applied input is :math:`u = \bar u_0` (``z_0 = x``).

    Terminal ingredients (docs/theory.md §1.2, checked at construction, :class:`TerminalDesign`):
    :math:`V_f = \|T(x-r)\|_\infty`, :math:`\Phi_\alpha = \{V_f \le \alpha\}`,
    :math:`X_f = \Omega = \{V_f \le \alpha_v\}` with
    (T1) :math:`\Phi_\alpha \subseteq X_{N-1}`, :math:`\kappa_f(\Phi_\alpha) \subseteq U_{N-1}`
    (exact, by support functions), (T2) :math:`f(x,\kappa_f(x)) \in \Omega` on
    :math:`\Phi_\alpha` (sampled), (T3) :math:`\alpha - \alpha_v \ge L_V L^{N-1}\mu`
    (:func:`robmpc.tightening.lipschitz_terminal_condition`). The stage-``N`` state rows use the
    stage-``N-1`` margins (:math:`\Omega \subseteq \Phi_\alpha \subseteq X_{N-1}`).

    Parameters
    ----------
    ocp : NonlinearOCP
        Nominal problem (untightened sets; its terminal set, if any, is used as given and
        the terminal conditions are then not checked).
    disturbance_set : Polytope or (k, nw) vertices
        ``W``; ``mu`` is its bound in the tube norm (:func:`robmpc.tightening.disturbance_bound`,
        of ``E W``).
    L : float or LipschitzEstimate, optional
        Lipschitz constant (of the closed loop if ``K`` is given). Default: estimated over
        ``region`` by :func:`robmpc.tightening.lipschitz_constant` (reported in
        :attr:`lipschitz_method`).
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
        not be proved. About a second on the 2-state CSTR.
    rng : numpy.random.Generator, optional
        For the sampled estimates.
    solver, settings, on_failure, ... :
        As for :class:`SuccessiveLinearizationMPC`.

    Attributes
    ----------
    tube : LipschitzTube or PrestabilizedLipschitzTube
    L, mu : float
    lipschitz : LipschitzEstimate or None
    lipschitz_method : str
    terminal : TerminalDesign or None

    Raises
    ------
    ValidationError
        Non-positive or non-finite ``L``; no ``L`` and no ``region``.
    TighteningError
        Empty tightened sets, or terminal conditions that cannot hold (the message gives the
        numbers).
    """

    def __init__(
        self,
        ocp: NonlinearOCP,
        disturbance_set: Any,
        solver: str = "auto",
        *,
        L: Any = None,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        K: Any = None,
        norm: Any = "2",
        safety_factor: float = 1.0,
        terminal_cost: str = "auto",
        terminal_check: str = "sampled",
        rng: np.random.Generator | None = None,
        settings: SQPSettings | None = None,
        on_failure: str = "fallback",
        warm_start: bool = True,
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        from robmpc.tightening import (
            LipschitzTube,
            PrestabilizedLipschitzTube,
            disturbance_bound,
            dual_norm,
            lipschitz_constant,
            lipschitz_terminal_condition,
        )

        if not isinstance(ocp, NonlinearOCP):
            raise ValidationError(f"ocp must be a robmpc.NonlinearOCP, got {type(ocp).__name__}")
        nx, nu, N = ocp.nx, ocp.nu, ocp.horizon
        tc_mode = _terminal_cost_mode(terminal_cost, ocp)
        t_check = _terminal_check_mode(terminal_check)
        gen = rng if rng is not None else np.random.default_rng(0)
        if isinstance(K, str):
            if K != "lqr":
                raise OptionError(f"K must be 'lqr', an array (nu, nx) or None, got {K!r}")
            Km: FloatArray | None = np.asarray(ocp.K_terminal, dtype=float)
        elif K is None:
            Km = None
        else:
            Km = as_matrix("K", K, (nu, nx))
        if isinstance(norm, str) and norm == "lqr":
            from robmpc.cost import riccati_terminal_weight

            lin = ocp.model.linearize(ocp.state_reference[-1], ocp.input_reference[-1])
            _, Pn = riccati_terminal_weight(lin.A, lin.B, ocp.cost.Q, ocp.cost.R, ocp.cost.S)
            norm = Pn
        box = _region_box(region, nx)
        self.lipschitz = None
        if L is None:
            if box is None:
                raise ValidationError(
                    "pass the Lipschitz constant L or a region=(lb, ub) to estimate it over"
                )
            if ocp.G is None or ocp.g is None:
                raise ValidationError("estimating L needs an input_set (the inputs' range)")
            from robmpc.sets import Polytope

            Upoly = Polytope(ocp.G, ocp.g)
            u_lo = np.array([-Upoly.support(-e) for e in np.eye(nu)])
            u_hi = np.array([Upoly.support(e) for e in np.eye(nu)])
            est = lipschitz_constant(
                ocp.model,
                box[0],
                box[1],
                u_lo,
                u_hi,
                norm=norm,
                K=Km,
                rng=gen,
                safety_factor=safety_factor,
            )
            self.lipschitz = est
            Lv = float(est.value)
            self.lipschitz_method = est.method
        else:
            raw = getattr(L, "value", L)
            try:
                Lv = float(raw)
            except (TypeError, ValueError) as exc:
                raise ValidationError(f"L must be a positive number, got {L!r}") from exc
            if not (math.isfinite(Lv) and Lv > 0):
                raise ValidationError(
                    f"L must be a positive finite Lipschitz constant, got {L!r}; estimate one "
                    "with robmpc.tightening.lipschitz_constant or pass region="
                )
            self.lipschitz = L if hasattr(L, "method") else None
            self.lipschitz_method = getattr(L, "method", "given by the user")
        Wv = _disturbance_vertices(ocp.model, disturbance_set)
        mu = disturbance_bound(Wv, norm)
        self.L, self.mu = Lv, float(mu)
        if Km is None:
            self.tube: Any = LipschitzTube(Lv, mu, norm)
        else:
            self.tube = PrestabilizedLipschitzTube(Lv, mu, Km, norm)
        F, f = _with_region_rows(ocp, box)
        mX = mU = None
        if F is not None and f is not None:
            mX = self.tube.state_margins(F, N)
            mX[N] = mX[N - 1]
            _lipschitz_nonempty(self, F, f, mX, 1, "state", box, Km, norm, N)
        if ocp.G is not None and ocp.g is not None:
            mU = self.tube.input_margins(ocp.G, N)
            _lipschitz_nonempty(self, ocp.G, ocp.g, mU, 0, "input", box, Km, norm, N)
        self.terminal: TerminalDesign | None = None
        terminal_set = ocp.terminal_set
        if terminal_set is None:
            T_tmp = None
            Lrate = Lv
            # L_V of V_f = ||T (x - r)||_inf in the tube norm: max_i ||T_i||_*
            fb = None if F is None or f is None or mX is None else f - mX[N - 1]
            gb = None if ocp.g is None else (ocp.g - mU[N - 1] if mU is not None else ocp.g)
            xr = ocp.state_reference[-1]
            ur = ocp.input_reference[-1]
            lin = ocp.model.linearize(xr, ur)
            assert ocp.cost.P is not None
            T_tmp = _terminal_coordinates(lin.A - lin.B @ ocp.K_terminal, np.asarray(ocp.cost.P))
            L_V = float(np.max(dual_norm(T_tmp, norm)))
            need = L_V * Lrate ** (N - 1) * mu
            self.terminal = _design_terminal(
                "lipschitz",
                ocp,
                F,
                fb,
                ocp.G,
                gb,
                need,
                L_V,
                gen,
                terminal_cost=tc_mode,
            )
            if t_check == "interval":
                self.terminal = _certify_terminal_design(self.terminal, ocp)
            # (T3) through the tightening module's check (raises TighteningError if it fails)
            lipschitz_terminal_condition(
                self.terminal.alpha, self.terminal.alpha_terminal, L_V, Lrate, mu, N
            )
            terminal_set = self.terminal.terminal_set
        from robmpc.sets import Polytope

        _init_tightened(
            self,
            ocp,
            Polytope(F, f) if box is not None and F is not None and f is not None else None,
            mX,
            mU,
            terminal_set,
            Km,
            solver,
            settings,
            _robust_kwargs(
                on_failure,
                warm_start,
                eps_abs,
                eps_rel,
                max_iter,
                time_limit,
                preset,
                solver_options,
            ),
            self.terminal,
        )


# ----------------------------------------------------------------------------------------------
# contraction tube
# ----------------------------------------------------------------------------------------------


JACOBIAN_SAMPLES = 1024


def _jacobian_samples(
    model: Any,
    box: tuple[FloatArray, FloatArray],
    u_box: tuple[FloatArray, FloatArray],
    grid_points: int,
    budget: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> tuple[FloatArray, FloatArray, str]:
    """Exact Jacobians at at most ``budget`` points of region x input box, and how chosen.

    The ``grid_points`` grid when it fits the budget, else corners, centre and a scrambled
    Sobol' cover (:func:`robmpc.tubes.estimates._budget_points`): the count, and so the
    metric LMI, no longer grows like ``grid_points^(nx + nu)``.
    """
    from robmpc.tubes.estimates import _budget_points, _region_jacobians

    lo = np.concatenate([box[0], u_box[0]])
    hi = np.concatenate([box[1], u_box[1]])
    Z, how = _budget_points(lo, hi, grid_points, budget, rng)
    nx = box[0].size
    A, B = _region_jacobians(model, Z[:, :nx], Z[:, nx:], lo, hi, "the contraction metric")
    return A, B, how


def _sampled_jacobians(
    model: Any,
    box: tuple[FloatArray, FloatArray],
    u_box: tuple[FloatArray, FloatArray],
    grid_points: int,
    budget: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The Jacobians of :func:`_jacobian_samples` (without the description)."""
    A, B, _ = _jacobian_samples(model, box, u_box, grid_points, budget, rng)
    return A, B


INTERVAL_BOXES = 4096
INTERVAL_VERTICES = 1 << 14


def _bounded_subdivisions(
    subdivisions: Any,
    box: tuple[FloatArray, FloatArray],
    u_box: tuple[FloatArray, FloatArray],
    limit: int = INTERVAL_BOXES,
) -> Any:
    r"""``subdivisions`` with at most ``limit`` sub-boxes of region x input box in all.

    The interval route encloses the Jacobians on every sub-box, :math:`k^{d}` of them for an
    int ``k`` over :math:`d` non-degenerate dimensions: an int is lowered to the largest
    :math:`k' \le k` with :math:`k'^{d} \le` ``limit`` (still certified, only wider
    enclosures); an explicit per-dimension array over the limit is refused.
    """
    lo = np.concatenate([box[0], u_box[0]])
    hi = np.concatenate([box[1], u_box[1]])
    d = int(np.count_nonzero(hi > lo))
    if isinstance(subdivisions, int | np.integer) and not isinstance(subdivisions, bool):
        k = int(subdivisions)
        while k > 1 and k**d > limit:
            k -= 1
        return k
    per = np.asarray(subdivisions)
    if per.ndim == 1 and per.size == lo.size and per.dtype.kind in "iu":
        count = int(np.prod(np.where(hi > lo, per, 1), dtype=float))
        if count > limit:
            raise ValidationError(
                f"subdivisions={per.tolist()} gives {count} sub-boxes of region x input box, "
                f"more than the {limit} the controller computes (their enclosures are "
                "evaluated one by one): split only the dimensions that matter, or pass a "
                "JacobianPolytope computed with robmpc.tubes.estimates.jacobian_polytope"
            )
    return subdivisions


def _input_box(ocp: NonlinearOCP) -> tuple[FloatArray, FloatArray]:
    from robmpc.sets import Polytope

    if ocp.G is None or ocp.g is None:
        raise ValidationError("the contraction metric design needs an input_set (inputs' range)")
    U = Polytope(ocp.G, ocp.g)
    E = np.eye(ocp.nu)
    return np.array([-U.support(-e) for e in E]), np.array([U.support(e) for e in E])


def _design_metric(
    ocp: NonlinearOCP,
    box: tuple[FloatArray, FloatArray] | None,
    metric: Any,
    jacobians: Any,
    rho: float | None,
    grid_points: int,
    subdivisions: Any,
    interval_f: Any,
    jacobian_samples: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> tuple[Any, str, Any]:
    r"""Contraction metric, its provenance label and the Jacobian polytope used (or None).

    ``jacobians``: ``None``/``"grid"`` (exact Jacobians at at most ``jacobian_samples``
    points of region x input box, an estimate), ``"interval"`` (certified box of
    :func:`robmpc.tubes.estimates.jacobian_polytope` with ``method="interval"``, at most
    ``INTERVAL_BOXES`` sub-boxes) or a :class:`~robmpc.tubes.estimates.JacobianPolytope`
    (checked to contain the exact Jacobians at those points).
    """
    from robmpc.tightening import contraction_metric
    from robmpc.tubes.estimates import JacobianPolytope, jacobian_polytope

    if metric is not None:
        if jacobians is not None:
            raise ValidationError("pass either metric= or jacobians=, not both")
        return metric, "given by the user", None
    if box is None:
        raise ValidationError(
            "pass a ContractionMetric (metric=), or a region=(lb, ub) to design it over"
        )
    ubox = _input_box(ocp)
    if jacobians is None or (isinstance(jacobians, str) and jacobians == "grid"):
        A, B, how = _jacobian_samples(ocp.model, box, ubox, grid_points, jacobian_samples, rng)
        m = contraction_metric(A, B, rho=rho)
        return (
            m,
            f"estimate: LMI at the exact Jacobians of region x input box at a {how} (their "
            f"hull need not contain every Jacobian; {m.n_lmis} of the {A.shape[0]} carried "
            f"an LMI block, all checked); rate {m.rate:.4g}",
            None,
        )
    if isinstance(jacobians, str):
        if jacobians != "interval":
            raise OptionError(
                f"jacobians must be 'grid', 'interval' or a JacobianPolytope, got {jacobians!r}"
            )
        jp = jacobian_polytope(
            ocp.model,
            box[0],
            box[1],
            ubox[0],
            ubox[1],
            method="interval",
            subdivisions=_bounded_subdivisions(subdivisions, box, ubox),
            interval_f=interval_f,
            max_vertices=INTERVAL_VERTICES,
        )
    elif isinstance(jacobians, JacobianPolytope):
        jp = jacobians
        nx, nu = ocp.nx, ocp.nu
        if jp.A_lb.shape != (nx, nx) or jp.B_lb.shape != (nx, nu):
            raise DimensionError(
                f"jacobians has A {jp.A_lb.shape} and B {jp.B_lb.shape}, the model needs "
                f"({nx}, {nx}) and ({nx}, {nu})"
            )
        A, B = _sampled_jacobians(ocp.model, box, ubox, grid_points, jacobian_samples, rng)
        scale = max(1.0, float(np.max(np.abs(A))), float(np.max(np.abs(B))))
        tol = 1e-9 * scale
        out = (
            np.any(A < jp.A_lb - tol, axis=(1, 2))
            | np.any(A > jp.A_ub + tol, axis=(1, 2))
            | np.any(B < jp.B_lb - tol, axis=(1, 2))
            | np.any(B > jp.B_ub + tol, axis=(1, 2))
        )
        if np.any(out):
            raise ValidationError(
                f"jacobians does not contain the exact Jacobians at {int(out.sum())} of "
                f"{out.size} grid points of region x input box: compute it over (at least) "
                "the controller's region and the input set"
            )
    else:
        raise ValidationError(
            "jacobians must be 'grid', 'interval' or a robmpc JacobianPolytope "
            f"(jacobian_polytope(...)), got {type(jacobians).__name__}"
        )
    m = contraction_metric(jp.A_vertices, jp.B_vertices, rho=rho)
    sub = "x".join(map(str, jp.subdivisions)) if jp.subdivisions else "?"
    if jp.certified:
        label = (
            f"certified: the Jacobian box (interval arithmetic, {sub} sub-boxes per dimension "
            "of (x, u)) contains every Jacobian over the region it was computed for; LMI at "
            f"its {jp.n_vertices} vertices solved by SDP and re-verified in floating point "
            f"(max vertex rate {m.rho_certified:.6g} <= rho = {m.rate:.4g})"
        )
    else:
        label = (
            f"estimate: LMI at the {jp.n_vertices} vertices of a sampled Jacobian "
            f"{jp.kind} ({jp.n_samples} samples, inflation {jp.inflation:g}); rate "
            f"{m.rate:.4g}"
        )
    return m, label, jp


def _linearization_constant(
    ocp: NonlinearOCP,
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
    from robmpc.tubes.estimates import LinearizationErrorEstimate, linearization_error_bound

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
            subdivisions=_bounded_subdivisions(subdivisions, box, ubox),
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


def _contraction_nonempty(
    ctrl: Any, F: FloatArray, f: FloatArray, margins: FloatArray, P: FloatArray
) -> None:
    r"""Refuse a contraction tube whose tightened state sets are empty, with the cause.

    The margins are :math:`\|P^{-1/2}F_j^T\|_2 s_k` with :math:`s_k \to \bar w/(1-\rho)`
    (Köhler et al., IEEE TAC 2021): they grow with the rate, the disturbance in the metric
    and the metric's condition number. ``margins`` holds stages ``0..N``; the message
    names the first empty stage (``1..N``) and what shrinks the margins.
    """
    from robmpc.tightening import check_nonempty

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
        f"{type(ctrl).__name__}: the contraction tube outgrows the state constraints at "
        f"stage {k_bad}: rate rho = {ctrl.rho:.4g}, disturbance w_bar = {ctrl.w_bar:.4g} "
        f"in the metric P (condition number {lam[-1] / lam[0]:.3g}; the tube tends to "
        f"w_bar / (1 - rho) = {ctrl.w_bar / (1.0 - ctrl.rho):.4g}), and the tightened state "
        f"set is empty from there on ({detail}). What makes the margins smaller: "
        + "; ".join(fixes)
    )


def _rate_backoff(design: Any) -> Any:
    r"""Construction with the rate backed off when the smallest rate's tube does not fit.

    Without ``rho`` the metric is designed at the smallest feasible rate :math:`\rho^*`,
    where the LMI is nearly infeasible and the metric ill-conditioned; its margins
    :math:`\|P^{-1/2}F_j^T\| s_k` (large for an ill-conditioned :math:`P`) then often
    empty the tightened sets, while a larger rate with a rounder metric fits (van der Pol,
    two tanks). So when the construction with :math:`\rho^*` raises a TighteningError
    after the metric exists, it is repeated at :math:`\rho^* + f (1 - \rho^*)`,
    :math:`f = 0.5, 0.75, 0.9` (three SDPs more at most); the first that succeeds is kept and
    :attr:`metric_method` says so, otherwise the first error is raised with the rates tried.
    A given ``rho`` or ``metric`` is used as it is. (Used by ContractionTubeMPC only: on
    RobustSLMPC the backed-off design built a controller whose first SOCP failed.)
    """
    import functools
    import inspect

    sig = inspect.signature(design)

    @functools.wraps(design)
    def init(self: Any, *args: Any, **kwargs: Any) -> None:
        try:
            design(self, *args, **kwargs)
            return
        except TighteningError as exc:
            first = exc
        bound = sig.bind(self, *args, **kwargs)
        bound.apply_defaults()
        arguments = dict(bound.arguments)
        arguments.pop("self")
        m = self.__dict__.get("metric")
        if m is None or arguments["rho"] is not None or arguments["metric"] is not None:
            raise first
        r0 = float(m.rate)
        tried: list[float] = []
        for f in (0.5, 0.75, 0.9):
            r = r0 + f * (1.0 - r0)
            if r >= 0.9999:
                break
            tried.append(r)
            self.__dict__.pop("metric", None)
            try:
                design(self, **{**arguments, "rho": r})
            except TighteningError:
                continue
            self.metric_method += (
                f"; rate backed off from the smallest feasible {r0:.4g} to {r:.4g}, whose "
                "rounder metric fits the constraints (at the smallest rate: "
                f"{str(first)[:300]})"
            )
            return
        shown = ", ".join(f"{r:.4g}" for r in tried)
        raise TighteningError(
            f"{first} [also tried the larger rates {shown} above the smallest feasible "
            f"{r0:.4g}: none fits either]"
        ) from first

    return init


class ContractionTubeMPC(SuccessiveLinearizationMPC):
    r"""Robust SL-MPC with a contraction tube (Köhler, Soloperto, Müller, Allgöwer 2021).

    Köhler, Soloperto, Müller, Allgöwer, "A computationally efficient robust model predictive
    control framework for uncertain nonlinear systems", IEEE TAC 66(2):794-801, 2021;
    Bayer, Bürger, Allgöwer, ECC 2013 (docs/theory.md §1.5). Offline: a metric :math:`P`, gain
    :math:`K` and rate :math:`\rho < 1` with
    :math:`\|f(x, v - K(x - z)) - f(z, v)\|_P \le \rho \|x - z\|_P` on the region, from the LMI
    of :func:`robmpc.tightening.contraction_metric` at Jacobians of the region; the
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
    ocp : NonlinearOCP
    disturbance_set : Polytope or vertices
    metric : ContractionMetric, optional
        From :func:`robmpc.tightening.contraction_metric`. Default: designed here from the
        exact Jacobians at sample points of ``region`` x input box (their convex hull is the
        LMI's polytope: an estimate, see :attr:`metric_method`). The LMI is convex in
        :math:`(A, B)`, so it is imposed on a working set of the samples that grows only
        by samples the metric violates; every sample is checked in floating point (see
        :func:`robmpc.tightening.contraction_metric`, ``max_lmis``).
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
        not be proved. About a second on the 2-state CSTR.
    rng : numpy.random.Generator, optional
    solver, settings, on_failure, ... :
        As for :class:`SuccessiveLinearizationMPC`.

    Attributes
    ----------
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
    """

    def _design(
        self,
        ocp: NonlinearOCP,
        disturbance_set: Any,
        solver: str = "auto",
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
        settings: SQPSettings | None = None,
        on_failure: str = "fallback",
        warm_start: bool = True,
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        from robmpc.tightening import (
            ContractionTube,
            check_nonempty,
            disturbance_bound,
        )
        from robmpc.tubes._common import _inv_sqrt_apply

        if not isinstance(ocp, NonlinearOCP):
            raise ValidationError(f"ocp must be a robmpc.NonlinearOCP, got {type(ocp).__name__}")
        nx, N = ocp.nx, ocp.horizon
        tc_mode = _terminal_cost_mode(terminal_cost, ocp)
        t_check = _terminal_check_mode(terminal_check)
        gen = rng if rng is not None else np.random.default_rng(0)
        box = _region_box(region, nx)
        metric, self.metric_method, self.jacobians = _design_metric(
            ocp,
            box,
            metric,
            jacobians,
            rho,
            grid_points,
            subdivisions,
            interval_f,
            jacobian_samples,
            gen,
        )
        self.metric_certified = bool(self.jacobians is not None and self.jacobians.certified)
        self.metric = metric
        P = np.asarray(metric.P, dtype=float)
        Kc = np.asarray(metric.K, dtype=float)
        Wv = _disturbance_vertices(ocp.model, disturbance_set)
        w_bar = disturbance_bound(Wv, P)
        self.tube = ContractionTube(P, Kc, metric.rate, w_bar)
        self.w_bar, self.rho = float(w_bar), float(self.tube.rho)
        F, f = _with_region_rows(ocp, box)
        mX = mU = None
        if F is not None and f is not None:
            mX = self.tube.state_margins(F, N)
            _contraction_nonempty(self, F, f, mX, P)
        gN = None
        if ocp.G is not None and ocp.g is not None:
            mU_all = self.tube.input_margins(ocp.G, N + 1)
            mU = mU_all[:N]
            check_nonempty(ocp.G, ocp.g, mU_all, name="input")
            gN = ocp.g - mU_all[N]
        self.terminal: TerminalDesign | None = None
        terminal_set = ocp.terminal_set
        if terminal_set is None:
            xr = ocp.state_reference[-1]
            ur = ocp.input_reference[-1]
            lin = ocp.model.linearize(xr, ur)
            assert ocp.cost.P is not None
            T = _terminal_coordinates(lin.A - lin.B @ ocp.K_terminal, np.asarray(ocp.cost.P))
            c = float(np.max(_inv_sqrt_apply(P, T)))
            need = c * self.rho**N * self.w_bar
            fN = None if F is None or f is None or mX is None else f - mX[N]
            self.terminal = _design_terminal(
                "contraction",
                ocp,
                F,
                fN,
                ocp.G,
                gN,
                need,
                c,
                gen,
                terminal_cost=tc_mode,
            )
            if t_check == "interval":
                self.terminal = _certify_terminal_design(self.terminal, ocp, interval_f)
            terminal_set = self.terminal.terminal_set
        from robmpc.sets import Polytope

        _init_tightened(
            self,
            ocp,
            Polytope(F, f) if box is not None and F is not None and f is not None else None,
            mX,
            mU,
            terminal_set,
            Kc,
            solver,
            settings,
            _robust_kwargs(
                on_failure,
                warm_start,
                eps_abs,
                eps_rel,
                max_iter,
                time_limit,
                preset,
                solver_options,
            ),
            self.terminal,
        )

    __init__ = _rate_backoff(_design)


# ----------------------------------------------------------------------------------------------
# linearization-error tube (SOCP)
# ----------------------------------------------------------------------------------------------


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


class _RobustSOCP:
    """Fixed-pattern SOCP of docs/theory.md §6.2 (see :class:`RobustSLMPC`)."""

    def __init__(
        self,
        ocp: NonlinearOCP,
        F: FloatArray | None,
        f: FloatArray | None,
        cF: FloatArray | None,
        cG: FloatArray | None,
        Hf: FloatArray | None,
        hf: FloatArray | None,
        cH: FloatArray | None,
        rho: float,
        w_bar: float,
        L_tilde: float,
        c_xi: float,
        s_bar: float,
        tau_bar: float,
        tau_weight: float,
    ) -> None:
        from robmpc.programs import SOCP, RotatedSecondOrderCone, SecondOrderCone

        nx, nu, N = ocp.nx, ocp.nu, ocp.horizon
        nxi = nx + nu
        self.nx, self.nu, self.horizon = nx, nu, N
        oz = 0
        ov = oz + (N + 1) * nx
        os_ = ov + N * nu
        ot = os_ + N + 1
        od = ot + N
        n = od + N * nxi
        self.n = n
        self.sl = {
            "z": slice(oz, ov),
            "v": slice(ov, os_),
            "s": slice(os_, ot),
            "tau": slice(ot, od),
            "d": slice(od, n),
        }
        c = ocp.cost
        assert c.P is not None
        Q, R, P = np.asarray(c.Q), np.asarray(c.R), np.asarray(c.P)
        self.Q, self.R, self.P = Q, R, P
        Hz = sp.block_diag([2.0 * Q] * N + [2.0 * P])
        Hv = sp.block_diag([2.0 * R] * N)
        Hs = sp.csc_matrix((N + 1, N + 1))
        Ht = tau_weight * 2.0 * sp.eye(N)
        Hd = sp.csc_matrix((N * nxi, N * nxi))
        self.H = sp.csc_matrix(sp.block_diag([Hz, Hv, Hs, Ht, Hd], format="csc"))
        b = PatternBuilder(n)
        r_init = b.add_rows(nx + 1)
        b.const(r_init, oz, np.eye(nx))
        b.const(r_init + nx, os_, np.ones((1, 1)))
        r_dyn = b.add_rows(N * nx)
        for k in range(N):
            b.const(r_dyn + k * nx, oz + (k + 1) * nx, np.eye(nx))
            b.dynamic(r_dyn + k * nx, oz + k * nx, (nx, nx))
        for k in range(N):
            b.dynamic(r_dyn + k * nx, ov + k * nu, (nx, nu))
        r_dev = b.add_rows(N * nxi)
        for k in range(N):
            r = r_dev + k * nxi
            b.const(r, od + k * nxi, np.eye(nxi))
            b.const(r, oz + k * nx, -np.eye(nxi)[:, :nx])
            b.const(r, ov + k * nu, -np.eye(nxi)[:, nx:])
        mx = 0 if F is None else F.shape[0]
        r_st = b.add_rows(N * mx)
        if F is not None and cF is not None and mx:
            for k in range(1, N + 1):
                b.const(r_st + (k - 1) * mx, oz + k * nx, F)
                b.const(r_st + (k - 1) * mx, os_ + k, cF[:, None])
        G, g = ocp.G, ocp.g
        mu = 0 if G is None else G.shape[0]
        r_in = b.add_rows(N * mu)
        if G is not None and cG is not None and mu:
            for k in range(N):
                b.const(r_in + k * mu, ov + k * nu, G)
                b.const(r_in + k * mu, os_ + k, cG[:, None])
        mf = 0 if Hf is None else Hf.shape[0]
        r_tf = b.add_rows(mf + 1)
        if Hf is not None and cH is not None and mf:
            b.const(r_tf, oz + N * nx, Hf)
            b.const(r_tf, os_ + N, cH[:, None])
        b.const(r_tf + mf, os_ + N, np.ones((1, 1)))
        r_tau = b.add_rows(N)
        b.const(r_tau, ot, np.eye(N))
        A = b.build()
        m = b.nrows
        self.builder = b
        self.m = m
        lo = np.full(m, -np.inf)
        up = np.full(m, np.inf)
        lo[r_init : r_init + nx + 1] = up[r_init : r_init + nx + 1] = 0.0
        lo[r_dyn : r_dyn + N * nx] = up[r_dyn : r_dyn + N * nx] = 0.0
        lo[r_dev : r_dev + N * nxi] = up[r_dev : r_dev + N * nxi] = 0.0
        if mx and f is not None:
            up[r_st : r_st + N * mx] = np.tile(f, N)
        if mu and g is not None:
            up[r_in : r_in + N * mu] = np.tile(g, N)
        if mf and hf is not None:
            up[r_tf : r_tf + mf] = hf
        up[r_tf + mf] = s_bar
        lo[r_tau : r_tau + N] = 0.0
        up[r_tau : r_tau + N] = tau_bar
        self._lo, self._up = lo, up
        self.rows = {
            "init": slice(r_init, r_init + nx),
            "dyn": slice(r_dyn, r_dyn + N * nx),
            "dev": slice(r_dev, r_dev + N * nxi),
        }
        cones: list[Any] = []
        for k in range(N):
            Gc = sp.lil_matrix((1 + nxi, n))
            Gc[0, ot + k] = 1.0
            for i in range(nxi):
                Gc[1 + i, od + k * nxi + i] = 1.0
            cones.append(SecondOrderCone(Gc.tocsc()))
        for k in range(N):
            Gr = sp.lil_matrix((3, n))
            Gr[0, os_ + k + 1] = 1.0
            Gr[0, os_ + k] = -rho
            Gr[2, ot + k] = 1.0
            Gr[2, os_ + k] = c_xi
            gr = np.array([-w_bar, 1.0 / L_tilde, 0.0])
            cones.append(RotatedSecondOrderCone(Gr.tocsc(), gr))
        self.program = SOCP(self.H, np.zeros(n), A, lo, up, cones)
        self._nA = N * nx * nx

    def cost_vector(self, xr: FloatArray, ur: FloatArray) -> FloatArray:
        N = self.horizon
        q = np.zeros(self.n)
        Wx = np.concatenate([np.repeat(self.Q[None], N, axis=0), self.P[None]], axis=0)
        q[self.sl["z"]] = (-2.0 * np.einsum("kij,kj->ki", Wx, xr)).reshape(-1)
        q[self.sl["v"]] = (-2.0 * ur @ self.R.T).reshape(-1)
        return q

    def data(
        self,
        x0: FloatArray,
        Xb: FloatArray,
        Ub: FloatArray,
        A: FloatArray,
        B: FloatArray,
        c: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        d = np.concatenate([-A.reshape(-1), -B.reshape(-1)])
        Ax = self.builder.data(d)
        lo, up = self._lo.copy(), self._up.copy()
        lo[self.rows["init"]] = up[self.rows["init"]] = x0
        lo[self.rows["dyn"]] = up[self.rows["dyn"]] = c.reshape(-1)
        xi = -np.hstack([Xb[:-1], Ub]).reshape(-1)
        lo[self.rows["dev"]] = up[self.rows["dev"]] = xi
        return Ax, lo, up

    def unpack(self, y: FloatArray) -> dict[str, FloatArray]:
        N = self.horizon
        return {
            "z": y[self.sl["z"]].reshape(N + 1, self.nx),
            "v": y[self.sl["v"]].reshape(N, self.nu),
            "s": y[self.sl["s"]],
            "tau": y[self.sl["tau"]],
        }


class RobustSLMPC(SuccessiveLinearizationMPC):
    r"""Robust successive-linearization MPC with a linearization-error tube (SOCP).

    docs/theory.md §6.2-6.3, in the RTI spirit of Diehl, Bock, Schlöder (2005) and with the
    contraction tube of Köhler et al. (IEEE TAC 2021). With :math:`\xi = (x, u)`, the nominal
    prediction uses the dynamics linearized at the previous solution :math:`\bar\xi_k`,
    :math:`z_{k+1} = F(\bar\xi_k) + J_k((z_k, v_k) - \bar\xi_k)`, and the remainder of the
    linearization, :math:`\|r\|_P \le \tfrac12 \tilde L \|\xi - \bar\xi\|_2^2`
    (:func:`robmpc.tightening.linearization_error_bound`), is added to the tube. With the trust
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
    through :class:`robmpc.SOCP` and :class:`robmpc.Solver`. Applied input
    :math:`u = v_0` (:math:`z_0 = x`); the fallback shifts the plan with
    :math:`u = v - K (x - z)`.

    The first step (no previous solution) is initialized by converged SQP of the nominal
    problem tightened with the :math:`\tau = 0` tube :math:`s^{(0)}` (so the first SOCP is
    feasible at its linearization point).

    Parameters
    ----------
    ocp : NonlinearOCP
    disturbance_set : Polytope or vertices
    region : (lb, ub)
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
        ``"auto"`` (default):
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
        not be proved. About a second on the 2-state CSTR.
    solver : str
        Must support second-order cones (default ``"clarabel"``).

    Attributes
    ----------
    socp : robmpc.SOCP
    metric, rho, w_bar, L_tilde, c_xi, s_bar, s_nominal, terminal, last_tube : ...
    metric_method, L_tilde_method : str
        Provenance of the metric and of ``L_tilde`` (``"estimate: ..."``/``"certified: ..."``).
    jacobians, metric_certified, linearization_error :
        The Jacobian polytope and the LinearizationErrorEstimate used (or None).
    """

    def __init__(
        self,
        ocp: NonlinearOCP,
        disturbance_set: Any,
        solver: str = "clarabel",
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
        on_failure: str = "fallback",
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        solver_options: dict[str, Any] | None = None,
    ) -> None:
        from robmpc.backends import Solver
        from robmpc.sets import Polytope
        from robmpc.tightening import disturbance_bound
        from robmpc.tubes._common import _inv_sqrt_apply

        if not isinstance(ocp, NonlinearOCP):
            raise ValidationError(f"ocp must be a robmpc.NonlinearOCP, got {type(ocp).__name__}")
        rs = robust_settings if robust_settings is not None else RobustSLSettings()
        if not isinstance(rs, RobustSLSettings):
            raise OptionError("robust_settings must be a RobustSLSettings")
        self.robust_settings = rs
        nx, N = ocp.nx, ocp.horizon
        tc_mode = _terminal_cost_mode(terminal_cost, ocp)
        t_check = _terminal_check_mode(terminal_check)
        gen = rng if rng is not None else np.random.default_rng(0)
        box = _region_box(region, nx)
        assert box is not None
        ubox = _input_box(ocp)
        metric, self.metric_method, self.jacobians = _design_metric(
            ocp,
            box,
            metric,
            jacobians,
            rho,
            grid_points,
            subdivisions,
            interval_f,
            jacobian_samples,
            gen,
        )
        self.metric_certified = bool(self.jacobians is not None and self.jacobians.certified)
        self.metric = metric
        P = np.asarray(metric.P, dtype=float)
        K = np.asarray(metric.K, dtype=float)
        self.rho = float(metric.rate)
        Wv = _disturbance_vertices(ocp.model, disturbance_set)
        self.w_bar = float(disturbance_bound(Wv, P))
        self.L_tilde, self.L_tilde_method, self.linearization_error = _linearization_constant(
            ocp, box, ubox, P, L_tilde, gen, subdivisions, interval_f
        )
        lamP = np.linalg.eigvalsh(P)
        self.c_xi = float(np.sqrt(1.0 + np.linalg.norm(K, 2) ** 2) / np.sqrt(lamP[0]))
        if rs.error_model == "nominal":
            self.c_xi = 0.0
        # tau = 0 tube and its fixed point
        s0 = np.zeros(N + 1)
        for k in range(N):
            if s0[k] > 1e6:  # diverged: reported below (no fixed point)
                s0[k + 1 :] = np.inf
                break
            s0[k + 1] = (
                self.rho * s0[k] + self.w_bar + 0.5 * self.L_tilde * (self.c_xi * s0[k]) ** 2
            )
        s_inf = s0[-1]
        for _ in range(10000):
            nxt = self.rho * s_inf + self.w_bar + 0.5 * self.L_tilde * (self.c_xi * s_inf) ** 2
            if not math.isfinite(nxt) or nxt > 1e6:
                raise TighteningError(
                    "the linearization-error tube has no fixed point: w_bar + L/2 (c_xi s)^2 "
                    f"outgrows the contraction (rho = {self.rho:.4g}, w_bar = {self.w_bar:.4g}, "
                    f"L = {self.L_tilde:.4g}, c_xi = {self.c_xi:.4g}); shrink the region or "
                    "the disturbance"
                )
            if abs(nxt - s_inf) <= 1e-14:
                break
            s_inf = nxt
        self.s_nominal = s0
        self.s_bar = float((1.0 + rs.terminal_slack) * max(s_inf, s0[-1]))
        F, f = _with_region_rows(ocp, box)
        cF = None if F is None else _inv_sqrt_apply(P, F)
        cG = None if ocp.G is None else _inv_sqrt_apply(P, ocp.G @ K)
        mX = None if cF is None else np.outer(s0, cF)
        mU = None if cG is None else np.outer(s0[:N], cG)
        from robmpc.tightening import check_nonempty

        if F is not None and f is not None and mX is not None:
            _contraction_nonempty(self, F, f, mX, P)
            assert cF is not None
            check_nonempty(F, f, np.asarray(self.s_bar * cF)[None], name="state (s_bar)")
        # terminal set for the tube bounded by s_bar: (K2) with margins c s_bar, (K3) margin
        xr = ocp.state_reference[-1]
        ur = ocp.input_reference[-1]
        lin = ocp.model.linearize(xr, ur)
        assert ocp.cost.P is not None
        T = _terminal_coordinates(lin.A - lin.B @ ocp.K_terminal, np.asarray(ocp.cost.P))
        cT = float(np.max(_inv_sqrt_apply(P, T)))
        # (K3): the shifted candidate deviates at the end by at most
        # rho^N (w_bar + L/2 tau_bar^2) (disturbance and remainder of the last step)
        need = cT * self.rho**N * (self.w_bar + 0.5 * self.L_tilde * rs.trust_region**2)
        fN = None if F is None or f is None or cF is None else f - self.s_bar * cF
        gN = None if ocp.g is None or cG is None else ocp.g - self.s_bar * cG
        Xf = ocp.terminal_set
        self.terminal: TerminalDesign | None = None
        if Xf is None:
            self.terminal = _design_terminal(
                "contraction", ocp, F, fN, ocp.G, gN, need, cT, gen, terminal_cost=tc_mode
            )
            if t_check == "interval":
                self.terminal = _certify_terminal_design(self.terminal, ocp, interval_f)
            Xf = self.terminal.terminal_set
            if self.terminal.cost_scale != 1.0:  # (K1): the SOCP and the SQP use c P_f
                assert self.terminal.terminal_weight is not None
                ocp = ocp.replace(cost=ocp.cost.with_terminal_weight(self.terminal.terminal_weight))
        Hf, hf = constraint_rows("terminal_set", Xf, nx)
        cH = _inv_sqrt_apply(P, Hf)
        # nominal SQP for the initialization
        state_set = Polytope(F, f) if F is not None and f is not None else ocp.state_set
        init_ocp = ocp.replace(
            state_set=state_set,
            state_margins=mX,
            input_margins=mU,
            terminal_set=Polytope(Hf, hf - cH * s0[-1]),
        )
        self.K = K
        SuccessiveLinearizationMPC.__init__(
            self,
            init_ocp,
            "clarabel" if solver == "clarabel" else "auto",
            settings=SQPSettings(mode="sqp"),
            on_failure=on_failure,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            time_limit=time_limit,
            preset=preset,
            solver_options=solver_options,
        )
        self.K = K
        self.nominal_ocp = ocp
        self.sq = _RobustSOCP(
            ocp,
            F,
            f,
            cF,
            cG,
            Hf,
            hf,
            cH,
            self.rho,
            self.w_bar,
            self.L_tilde,
            self.c_xi,
            self.s_bar,
            rs.trust_region,
            rs.tau_weight,
        )
        self.socp = self.sq.program
        self.socp_solver = Solver(
            self.socp, resolve_solver(solver, self.socp, "sparse"), **self.options.solver_kwargs()
        )
        self._q_socp = self.sq.cost_vector(ocp.state_reference, ocp.input_reference)
        self.last_tube: dict[str, FloatArray] | None = None

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        if state_reference is not None or input_reference is not None:
            raise OptionError("RobustSLMPC tracks the OCP's references only (no per-step refs)")
        self._last_refs = self._refs
        guess = self._take_guess()
        if guess is None:
            out = SuccessiveLinearizationMPC._solve(self, x, None, None)
            if not out.status.is_success or out.plan is None:
                return out
            Xb, Ub = out.plan.states, out.plan.inputs
        else:
            Xb, Ub = guess
        tm = _Timer()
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
            tm.lin += t1 - t0
            tm.upd += t2 - t1
            tm.solve += t3 - t2
            statuses.append(sol.status)
            if not sol.status.is_success or sol.x is None:
                break
            parts = self.sq.unpack(np.asarray(sol.x))
            Z, V = parts["z"].copy(), parts["v"].copy()
            self.last_tube = {"s": parts["s"].copy(), "tau": parts["tau"].copy()}
            Xb, Ub = Z, V
        assert sol is not None
        info.update(
            {
                "iterations": len(statuses),
                "qp_statuses": tuple(statuses),
                "time_linearize": tm.lin,
                "time_update": tm.upd,
                "time_solve": tm.solve,
                "time_glue": max(tm.total() - tm.lin - tm.upd - tm.solve, 0.0),
                "tube": self.last_tube,
            }
        )
        if Z is None or V is None or not statuses[-1].is_success:
            self._guess = None
            info["error"] = f"SOCP ended with status {statuses[-1].value}"
            return _Outcome(statuses[-1], None, tm.solve, info)
        self._after_solve(Z, V)
        ocp = self.nominal_ocp
        xr, ur = self._refs

        def cost_fn(p: Plan) -> float:
            return ocp.trajectory_cost(p.states, p.inputs, xr, ur)

        return _Outcome(statuses[-1], Plan(Z, V, solution=sol, cost_fn=cost_fn), tm.solve, info)

    def _rebuild_solvers(self) -> None:
        """The initial SQP's QP solver and the SOCP solver again from :attr:`options`.

        The SOCP keeps its backend unless ``solver`` was changed to another SOC solver.
        """
        from robmpc.backends import Solver, backend_capabilities

        SuccessiveLinearizationMPC._rebuild_solvers(self)
        self.sq = copy.deepcopy(self.sq)  # its data buffers are written in place per solve
        self.socp = self.sq.program
        name = resolve_solver(self.options.solver, self.socp, "sparse")
        if not backend_capabilities(name).soc:
            name = self.socp_solver.name
        self.socp_solver = Solver(self.socp, name, **self.options.solver_kwargs())

    def step(
        self,
        x: ArrayLike,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """One SOCP (``scp_iterations``) linearized along the shifted previous solution."""
        return Controller.step(
            self, x, state_reference=state_reference, input_reference=input_reference
        )
