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

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix
from robmpc.controllers.base import (
    Controller,
    ControllerOptions,
    ControlStep,
    Plan,
    _Outcome,
)
from robmpc.controllers.sqp_globalization import elastic_weight, update_penalties
from robmpc.exceptions import (
    BackendError,
    DimensionError,
    ModelError,
    OptionError,
    ValidationError,
)
from robmpc.models import NonlinearModel
from robmpc.ocp import (
    OCP,
    NonlinearOCP,
    SoftConstraints,
    stage_reference,
)
from robmpc.scaling import VariableScaling, variable_scaling
from robmpc.status import Status
from robmpc.transcription import CondensedLinearizedQP, LinearizedQP

__all__ = [
    "NonlinearOCP",
    "SQPReport",
    "SQPSettings",
    "SuccessiveLinearizationMPC",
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
