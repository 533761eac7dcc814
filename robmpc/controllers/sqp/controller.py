r"""Nominal nonlinear MPC by successive linearization: :class:`SuccessiveLinearizationMPC`.

Sequential quadratic programming with a Gauss-Newton Hessian on an :class:`robmpc.OCP` of a
nonlinear model (docs/theory.md §6.1), in two modes (:class:`SQPSettings`):

* ``mode="sqp"``: converged SQP, *linearize -> QP* until the step is below ``step_tol``,
  globalized by a line search on the l1 exact penalty merit function with one penalty per
  row and an l1-elastic QP when a linearization is infeasible (docs/theory.md §6.4;
  :mod:`robmpc.controllers.sqp.iteration`, :mod:`robmpc.controllers.sqp.globalization`).
  The QPs are solved in variables scaled by the constraint sets
  (:mod:`robmpc.controllers.sqp.scaling`), so the iteration does not depend on the units of
  the model;
* ``mode="rti"``: the real-time iteration (:mod:`robmpc.controllers.sqp.rti`; Diehl, Bock,
  Schlöder 2005; Gros et al. 2020): one QP per sampling instant.
  :meth:`~SuccessiveLinearizationMPC.prepare` linearizes along the *shifted previous
  solution* before the measurement arrives and loads the new matrix values into the solver;
  :meth:`~SuccessiveLinearizationMPC.feedback` only writes the measured state into the
  bounds and solves. ``step(x)`` is ``feedback(x)``
  followed by ``prepare()`` for the next instant.

The QP (:class:`robmpc.transcription.LinearizedQP`) is built once; per iteration only the
values of the Jacobian blocks (``Ax``) and the vectors ``q, l, u`` change, updated in place
in the backend. The Jacobians of all stages come from one vectorized call
(:meth:`robmpc.NonlinearModel.linearize_stages`).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix
from robmpc.backends import Solver
from robmpc.controllers.base import (
    Controller,
    ControllerOptions,
    ControlStep,
    Plan,
    _Outcome,
)
from robmpc.controllers.sqp.iteration import (
    Linearization,
    PhaseTimer,
    SQPSubproblem,
    sqp_iterate,
)
from robmpc.controllers.sqp.rti import RTIPreparation, rti_feedback, rti_prepare
from robmpc.controllers.sqp.scaling import VariableScaling, variable_scaling
from robmpc.controllers.sqp.settings import SQPReport, SQPSettings
from robmpc.exceptions import (
    BackendError,
    DimensionError,
    ModelError,
    OptionError,
    ValidationError,
)
from robmpc.models import NonlinearModel
from robmpc.ocp import OCP, SoftConstraints, stage_reference
from robmpc.programs import QP
from robmpc.status import Status
from robmpc.transcription import CondensedLinearizedQP, LinearizedQP

__all__ = ["SuccessiveLinearizationMPC"]

FloatArray = NDArray[np.float64]


def _describe_ocp(ocp: Any) -> str:
    """``ocp``'s type, and its model kind when it is an :class:`OCP` (for error messages)."""
    if isinstance(ocp, OCP):
        return f"an OCP of a {ocp.kind} model"
    return type(ocp).__name__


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
    solver : str, optional
        Shortcut for ``options.solver``: the QP backend, or ``"auto"`` (the default):
        clarabel for the sparse form, DAQP for a small condensed QP
        (:func:`robmpc.controllers.base.resolve_solver`); the fast path needs a backend with
        matrix-value updates.
    options : ControllerOptions, optional
        QP solver and failure options (:meth:`ControllerOptions.resolve`). The QP form is
        :attr:`SQPSettings.form`, not ``options.form``.
    preset : str, optional
        Shortcut for ``options.preset``.
    on_failure : {"fallback", "raise"}, optional
        Shortcut for ``options.on_failure``; see :mod:`robmpc.controllers.base` (shifted
        previous plan; the terminal law ``u = s - K_f (x - r)`` without a plan).
    settings : SQPSettings, optional
    initial_guess : (X (N+1, nx), U (N, nu)), optional
        Linearization trajectory of the first step (default: the measured state held
        constant and the input reference). The model and its Jacobians are evaluated along
        it at construction.
    **solver_keywords
        ``warm_start, eps_abs, eps_rel, max_iter, time_limit, solver_options``: deprecated
        (DeprecationWarning), pass them in ``options``.

    Raises
    ------
    ValidationError
        ``ocp`` is not an :class:`robmpc.OCP` of a nonlinear model.
    OptionError
        ``settings`` is not an :class:`SQPSettings`, or an option is unknown.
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

    Notes
    -----
    Every step reports an :class:`SQPReport` in ``ControlStep.info["sqp"]``; ``info`` also
    has the flat keys ``iterations``, ``qp_statuses``, ``step_norms``, ``time_*``,
    ``preparation_time`` (RTI) and ``shift_linearized`` (converged SQP: the last line-search
    batch also linearized the shifted plan, which the next step's first QP reuses).

    Subclasses (the robust controllers) compute their design first, set what their hooks
    read (e.g. the tube gain :attr:`K`), and then call
    ``super().__init__(tightened_ocp, solver, options=..., settings=...)`` once. The hooks
    they may override are ``_solve``, ``_rebuild_solvers``, ``_terminal_step`` and
    ``_shifted``.
    """

    #: Tube feedback gain of the robust subclasses (``u = v - K (x - z)``); None here.
    K: FloatArray | None = None

    def __init__(
        self,
        ocp: OCP,
        solver: str | None = None,
        *,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        settings: SQPSettings | None = None,
        initial_guess: tuple[ArrayLike, ArrayLike] | None = None,
        **solver_keywords: Any,
    ) -> None:
        if not (isinstance(ocp, OCP) and ocp.kind == "nonlinear"):
            raise ValidationError(
                f"ocp must be a robmpc.OCP of a nonlinear model, got {_describe_ocp(ocp)}"
            )
        if settings is None:
            settings = SQPSettings()
        if not isinstance(settings, SQPSettings):
            raise OptionError(f"settings must be an SQPSettings, got {type(settings).__name__}")
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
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
    def _build(self, ocp: OCP) -> None:
        self.ocp = ocp
        self.model = ocp.model
        self.nx, self.nu, self.horizon = ocp.nx, ocp.nu, ocp.horizon
        c = ocp.cost
        assert c.P is not None
        self.scaling: VariableScaling = variable_scaling(ocp, self.settings.scaling)
        self._elastic: tuple[LinearizedQP, Any] | None = None
        self._sub: SQPSubproblem | None = None  # built on first use (_subproblem)
        self.lqp = self._linearized_qp(ocp.soft_state)
        self.cqp: CondensedLinearizedQP | None = None
        form = self.settings.form
        if form == "auto":
            form = "sparse"  # condensing costs more than it saves (see SQPSettings.form)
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
        program without dynamics coupling, whose scaling can be so wrong for the later QPs
        that the solver reaches its iteration limit on them.
        """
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
        # (plan states, v_N, (A, B, c, F) of the shifted plan): SQPOutcome.shift_linearization
        self._pending_lin: tuple[FloatArray, FloatArray, Linearization] | None = None
        self._shift_lin: tuple[FloatArray, Linearization] | None = None
        self._prepared: RTIPreparation | None = None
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

    def _linearize_values(self, X: FloatArray, U: FloatArray) -> Linearization:
        """``(A, B, c, F)`` of all stages; ``F = F(x_k, u_k)`` comes out of the same batch."""
        return self._linearize_rows(X[:-1], U)

    def _linearize_rows(self, Xs: FloatArray, U: FloatArray) -> Linearization:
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

    def _qp(
        self,
        X: FloatArray,
        U: FloatArray,
        x0: FloatArray,
        q: FloatArray,
        tm: PhaseTimer,
        lin: Linearization | None = None,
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
            Ax, lo, up = self.lqp.load(x0, A, B, c)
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
        lin0: Linearization | None = None,
    ) -> tuple[Status, FloatArray, FloatArray, SQPReport]:
        """Converged SQP from ``(X, U)`` (:func:`~robmpc.controllers.sqp.iteration.sqp_iterate`).

        Keeps the penalties for the next step, and in ``self._shift_lin`` the linearization
        of the shifted plan when the iteration handed one on.
        """
        out = sqp_iterate(
            self._subproblem(),
            self.settings,
            x0,
            q,
            X,
            U,
            penalty=self._penalty,
            mode=mode,
            fill_last=fill_last,
            lin0=lin0,
            shift_ok=self._lazy_shift(),
        )
        self._penalty = out.penalty
        self._shift_lin = out.shift_linearization
        self._last_slacks = out.slacks
        return out.status, out.states, out.inputs, out.report

    def _elastic_possible(self) -> bool:
        """Whether an infeasible QP can be relaxed (hard state or terminal rows exist)."""
        ocp = self.ocp
        if ocp.soft_state is not None:
            return False
        return (ocp.F is not None and ocp.F.shape[0] > 0) or (
            ocp.Hf is not None and ocp.Hf.shape[0] > 0
        )

    def _subproblem(self) -> SQPSubproblem:
        """This controller's pieces of the SQP iteration (bound to this object).

        Built once per :meth:`_build` (the pattern and the bound methods do not change
        between steps).
        """
        if self._sub is not None and self._sub.lqp is self.lqp:
            return self._sub
        self._sub = SQPSubproblem(
            lqp=self.lqp,
            solve_qp=self._qp,
            linearize=self._linearize_values,
            linearize_rows=self._linearize_rows,
            step=self.model.step,
            terminal_law=self.terminal_law,
            elastic_qp=self._elastic_solver if self._elastic_possible() else None,
        )
        return self._sub

    def _elastic_solver(self) -> tuple[LinearizedQP, Any]:
        """The l1-elastic QP of this OCP and its solver, built on first use."""
        if self._elastic is None:
            el = self._linearized_qp(
                SoftConstraints(weight=1.0, quadratic_weight=0.0, terminal=True)
            )
            name, kwargs = self.options.backend(el.qp, "sparse", inner_tol=self.settings.step_tol)
            self._elastic = (el, Solver(el.qp, name, **kwargs))
        return self._elastic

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
        q = self._references(state_reference, input_reference)[2]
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
        self._prepared = rti_prepare(
            self.lqp, self.cqp, self.solver, self._linearize_values, X, U, q, fill_last=lazy
        )
        if lazy and self._prepared.linearized:
            self._guess = (X, U)
        self.preparation_time = time.perf_counter() - t0

    def _rti_feedback(self, x0: FloatArray) -> tuple[Status, FloatArray, FloatArray, SQPReport]:
        prep = self._prepared
        assert prep is not None
        self._prepared = None
        status, X, U, rep, slacks = rti_feedback(
            prep, self.lqp, self.cqp, self.solver, x0, warm_start=self.options.warm_start
        )
        if slacks is not None:
            self._last_slacks = slacks
        return status, X, U, rep

    # -- Controller interface ------------------------------------------------------------------
    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        xr, ur, q = self._references(state_reference, input_reference)
        self._last_refs = (xr, ur)
        st = self.settings
        if st.mode == "rti" and self._prepared is not None and self._prepared.error is not None:
            err = self._prepared.error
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
                if self._prepared is None or self._prepared.error is not None:
                    err = "model evaluation failed" if self._prepared is None else ""
                    err = err or str(self._prepared.error)  # type: ignore[union-attr]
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
        info["shift_linearized"] = shift_lin is not None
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
