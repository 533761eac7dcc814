"""Settings and report of the successive-linearization iteration (SQP and RTI).

:class:`SQPSettings` configures :class:`robmpc.controllers.sqp.SuccessiveLinearizationMPC`
(mode, tolerances, globalization, QP form, variable scaling); every step reports what the
iteration did in an :class:`SQPReport` (``ControlStep.info["sqp"]``). The algorithm is in
:mod:`robmpc.controllers.sqp.iteration` and docs/theory.md §6.1-6.4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from robmpc.exceptions import OptionError
from robmpc.status import Status

__all__ = ["SQPReport", "SQPSettings"]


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
        On by default; set False to always confirm convergence with a last QP.
    form : {"auto", "sparse", "condensed"}
        QP given to the solver: ``"sparse"`` (states and inputs, dynamics as equality rows,
        :class:`robmpc.transcription.LinearizedQP`) or ``"condensed"`` (states eliminated
        through the linearized dynamics, inputs and slacks only, in Cholesky coordinates with
        an identity Hessian, :class:`robmpc.transcription.CondensedLinearizedQP`). Both give
        the same QP solution, so the same iterates (up to the QP tolerance). ``"auto"`` (the
        default) is ``"sparse"`` for every backend: the condensing in numpy (triangular solve,
        ``M^T H M``, Cholesky) costs more than the dense solver saves at the sizes of the
        benchmarks (benchmarks/README.md), so the condensed form is opt-in. Its dense BLAS-3
        calls on small matrices suffer from multithreaded BLAS on a loaded machine: set
        ``OPENBLAS_NUM_THREADS=1`` for small condensed problems.
    scaling : "auto", "none", (x_scale, u_scale) or (x_scale, u_scale, x_offset, u_offset)
        Variable scaling of the QP (:mod:`robmpc.controllers.sqp.scaling`): the QPs are solved in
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
        (:mod:`robmpc.controllers.sqp.globalization`): Powell's (1978) average
        ``max(k|lambda_i|, (nu_i + k|lambda_i|)/2)``, which lets a penalty decrease with its
        multiplier (switched to the monotone one after ``max_iterations // 2`` iterations
        without convergence), or the monotone ``max(nu_i, k|lambda_i|)`` throughout.
    elastic_weight : float
        Smallest l1 weight of the slacks of the elastic QP, solved in place of a QP that is
        infeasible at the current linearization (Fletcher's Sl1QP, SNOPT's elastic mode; see
        :mod:`robmpc.controllers.sqp.globalization`). The report counts those iterations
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
        (:mod:`robmpc.controllers.sqp.globalization`); 0 when every QP was feasible.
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
