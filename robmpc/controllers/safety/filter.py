r"""Predictive safety filter: the input closest to a proposal that keeps a robust MPC feasible.

Wabersich, Zeilinger, "Linear model predictive safety certification for learning-based
control", Proc. 57th IEEE CDC 2018, pp. 7130-7135; Wabersich, Zeilinger, "A predictive safety
filter for learning-based control of constrained nonlinear dynamical systems", *Automatica*
129:109597, 2021. Theory: docs/theory.md §11.1-11.4.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_square, as_vector, check_pd
from robmpc.backends import Solver
from robmpc.controllers.base import Controller, ControllerOptions, ControlStep, Plan, _Outcome
from robmpc.controllers.linear import ConstraintTighteningMPC, TubeMPC
from robmpc.controllers.robust import (
    ContractionTubeDesign,
    ContractionTubeMPC,
    LipschitzTubeDesign,
    LipschitzTubeMPC,
    design_contraction_tube,
    design_lipschitz_tube,
)
from robmpc.controllers.safety.linear import LinearFilterQP
from robmpc.controllers.safety.nonlinear import ProposalSLMPC
from robmpc.controllers.safety.proposal import check_proposal_law, evaluate_proposal
from robmpc.controllers.sqp import SQPSettings
from robmpc.exceptions import OptionError, ValidationError
from robmpc.ocp import OCP

__all__ = ["SafetyFilter"]

FloatArray = NDArray[np.float64]

LINEAR_TUBES: dict[str, type] = {"rigid": TubeMPC, "tightening": ConstraintTighteningMPC}
NONLINEAR_TUBES: dict[str, Callable[..., Any]] = {
    "lipschitz": design_lipschitz_tube,
    "contraction": design_contraction_tube,
}
#: Accuracy asked of the linear filter QP's solver with ``solver="auto"``: the distance is
#: resolved to about the square root of the solver's gap tolerance, so the default solver runs
#: at the high preset (:meth:`ControllerOptions.backend`).
HIGH_ACCURACY = 1e-9

#: Keywords of the linear tube controllers that shape the tube (the rest are solver options).
LINEAR_TUBE_KEYWORDS = {
    "rigid": ("K", "Z", "eps", "max_s", "initial_constraint", "max_iter_terminal"),
    "tightening": ("K", "max_iter_terminal"),
}


def engine_options(options: ControllerOptions) -> ControllerOptions:
    """The options of the nonlinear filter's QPs: the high preset for an untuned ``"auto"``.

    A QP solver stops at a duality gap ``eps``; with the distance objective that leaves the
    first input about ``sqrt(eps)`` from the minimizer (and the SQP's step test does not see
    it: every QP makes the same error), so ``solver="auto"`` without a preset or tolerances
    runs at ``"high"`` (1e-9), as the linear filter does (:meth:`ControllerOptions.backend`).
    """
    untuned = options.preset is None and options.eps_abs is None and options.eps_rel is None
    if options.solver == "auto" and untuned:
        return replace(options, preset="high")
    return options


def _keywords_of(fn: Callable[..., Any], skip: int) -> tuple[str, ...]:
    """Keyword parameters of a design function after its first ``skip`` positional ones."""
    params = list(inspect.signature(fn).parameters.values())[skip:]
    return tuple(p.name for p in params if p.kind is not inspect.Parameter.VAR_KEYWORD)


def _check_keywords(tube: str, given: dict[str, Any], allowed: tuple[str, ...]) -> None:
    bad = sorted(set(given) - set(allowed))
    if bad:
        raise OptionError(
            f"SafetyFilter(tube={tube!r}) got unexpected keyword argument(s) {bad}; the "
            f"{tube} tube takes {sorted(allowed)}"
        )


class SafetyFilter(Controller):
    r"""Predictive safety filter around a robust tube MPC (Wabersich & Zeilinger 2018, 2021).

    Given a proposal :math:`u_L` (a learned policy, a human, an aggressive controller), each
    step solves the *filter problem*: the tightened OCP of a robust tube MPC with the cost
    replaced by the distance of the applied input to the proposal,

    .. math::

        \min_{z_0, v}\ \|u_0 - u_L\|_R^2,\quad u_0 = v_0 - K (x - z_0),\quad
        \text{s.t. the tube OCP's constraints (tightened sets, } z_N \in X_f\text{)},

    and applies :math:`u_0` (docs/theory.md §11.1). The rest of the plan keeps the state
    robustly in the constraints and ends in a robust control invariant terminal set, so the
    problem stays feasible from one step to the next whatever the proposal (the shifted
    plan with the terminal law is a feasible candidate, docs/theory.md §11.2). When the
    filter problem fails numerically the base class's fallback applies that shifted safe
    plan with tube feedback. Where :math:`u_L` itself admits a feasible plan it is applied
    unchanged (docs/theory.md §11.4).

    Tubes (``tube=``):

    - linear plants: ``"rigid"`` (default; the rigid tube of :class:`robmpc.TubeMPC`,
      Mayne, Seron, Raković 2005, ``z_0`` free with ``x - z_0 \in Z``) or ``"tightening"``
      (the reachable-set tightening of :class:`robmpc.ConstraintTighteningMPC`, Chisci et
      al. 2001, ``z_0 = x``). One QP per step (:class:`LinearFilterQP`);
    - nonlinear plants: ``"lipschitz"`` or ``"contraction"`` (the designs of
      :func:`robmpc.controllers.robust.design_lipschitz_tube` and
      :func:`~robmpc.controllers.robust.design_contraction_tube`, ``z_0 = x``), solved by
      successive linearization (:class:`~robmpc.controllers.safety.nonlinear.ProposalSLMPC`,
      docs/theory.md §11.3).

    Parameters
    ----------
    problem : OCP, TubeMPC, ConstraintTighteningMPC, LipschitzTubeMPC or ContractionTubeMPC
        The nominal OCP (untightened sets, hard constraints), or a robust controller whose
        tightened problem the filter certifies against (its tube and terminal set are
        reused).
    disturbance_set : Polytope, optional
        ``W``; needed with an OCP (unless ``design=`` is given).
    proposal : callable, optional
        The law ``u_L = proposal(x)``. It can also be given per step,
        ``step(x, proposal=u_L)`` (a value or a law), which then takes precedence.
    solver, form, options, preset, on_failure :
        As for :class:`robmpc.MPC` (``form`` only for linear plants; the nonlinear filter
        QP is sparse).
    tube : {"rigid", "tightening", "lipschitz", "contraction"}, optional
        With an OCP: which tube (default ``"rigid"`` for linear plants; nonlinear plants
        need ``tube=`` or ``design=``).
    design : LipschitzTubeDesign or ContractionTubeDesign, optional
        A precomputed nonlinear tube design of ``problem``.
    weight : (nu, nu) array_like, optional
        ``R`` of the distance :math:`\|u - u_L\|_R^2` (default the identity), positive
        definite.
    settings : SQPSettings, optional
        Nonlinear plants: the SQP settings (sparse form).
    modification_tol : float
        The step counts as *modified* (``info["modified"]``) when
        :math:`\|u - u_L\|_\infty > \text{tol}\,(1 + \|u_L\|_\infty)`.
    **tube_keywords
        Passed to the tube: ``K, Z, eps, max_s, initial_constraint, max_iter_terminal`` for
        ``"rigid"``; ``K, max_iter_terminal`` for ``"tightening"``; the keywords of the design
        function for ``"lipschitz"`` / ``"contraction"`` (``region``, ``L``, ``metric``, ...).

    Attributes
    ----------
    ocp : OCP
        The tightened OCP whose feasibility is certified.
    tube_controller : TubeMPC or ConstraintTighteningMPC or None
        Linear plants: the robust controller whose tube, terminal set and OCP are used.
    design : LipschitzTubeDesign or ContractionTubeDesign or None
        Nonlinear plants: the tube design.
    filter_qp : LinearFilterQP or None
        Linear plants: the filter QP.
    engine : ProposalSLMPC or None
        Nonlinear plants: the successive-linearization solver of the filter problem.
    K : (nu, nx) ndarray or None
        Tube gain (``u = v - K (x - z)``).
    weight : (nu, nu) ndarray

    Notes
    -----
    ``ControlStep.info`` has ``"proposal"`` (:math:`u_L`), ``"modified"`` (bool),
    ``"proposal_distance"`` (:math:`\|u - u_L\|_2`) besides the usual keys.

    Raises
    ------
    ValidationError
        ``problem`` of an unsupported kind, soft state constraints, a non-callable
        ``proposal``, a bad ``weight``.
    OptionError
        Unknown ``tube`` or tube keywords.
    TighteningError
        From the tube design (empty tightened sets or terminal set).
    """

    def __init__(
        self,
        problem: Any,
        disturbance_set: Any = None,
        proposal: Callable[[FloatArray], ArrayLike] | None = None,
        solver: str | None = None,
        form: str | None = None,
        *,
        tube: str | None = None,
        design: Any = None,
        weight: ArrayLike | None = None,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        settings: SQPSettings | None = None,
        modification_tol: float = 1e-6,
        **tube_keywords: Any,
    ) -> None:
        self.proposal = check_proposal_law(proposal)
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            form=form,
            preset=preset,
            on_failure=on_failure,
        )
        Controller.__init__(self, opts)
        if not (np.isfinite(modification_tol) and modification_tol >= 0):
            raise ValidationError(
                f"modification_tol must be a finite number >= 0, got {modification_tol!r}"
            )
        self.modification_tol = float(modification_tol)
        self.tube_controller: Any = None
        self.design: Any = None
        self.filter_qp: LinearFilterQP | None = None
        self.engine: ProposalSLMPC | None = None
        self._settings = settings
        given_design = design
        if isinstance(problem, (TubeMPC, ConstraintTighteningMPC)):
            self._no_extras(disturbance_set, tube, design, tube_keywords)
            self.tube = "rigid" if isinstance(problem, TubeMPC) else "tightening"
            self.tube_controller = problem
        elif isinstance(problem, (LipschitzTubeMPC, ContractionTubeMPC)):
            self._no_extras(disturbance_set, tube, design, tube_keywords)
            given_design = problem.design
        elif not isinstance(problem, OCP):
            raise ValidationError(
                "problem must be a robmpc.OCP or a robust tube controller (TubeMPC, "
                "ConstraintTighteningMPC, LipschitzTubeMPC, ContractionTubeMPC), got "
                f"{type(problem).__name__}"
            )
        elif problem.kind == "linear" and given_design is None:
            self.tube = "rigid" if tube is None else tube
            if self.tube not in LINEAR_TUBES:
                raise OptionError(
                    f"tube must be one of {sorted(LINEAR_TUBES)} for a linear plant, got {tube!r}"
                )
            if disturbance_set is None:
                raise ValidationError("pass the disturbance_set W of the plant")
            _check_keywords(self.tube, tube_keywords, LINEAR_TUBE_KEYWORDS[self.tube])
            self.tube_controller = LINEAR_TUBES[self.tube](
                problem, disturbance_set, **tube_keywords
            )
        elif problem.kind == "nonlinear":
            if given_design is None:
                if tube not in NONLINEAR_TUBES:
                    raise OptionError(
                        f"a nonlinear plant needs tube= one of {sorted(NONLINEAR_TUBES)} (with "
                        f"its design keywords) or design=, got tube={tube!r}"
                    )
                if disturbance_set is None:
                    raise ValidationError("pass the disturbance_set W of the plant")
                fn = NONLINEAR_TUBES[tube]
                _check_keywords(tube, tube_keywords, _keywords_of(fn, 2))
                given_design = fn(problem, disturbance_set, **tube_keywords)
            elif tube_keywords or disturbance_set is not None:
                raise ValidationError(
                    "design= is a precomputed design: pass no disturbance_set and no design "
                    "keywords with it"
                )
        else:
            raise ValidationError(
                f"problem: SafetyFilter supports linear and nonlinear OCPs, got an OCP of a "
                f"{problem.kind} model" + ("" if given_design is None else " with a design=")
            )
        ocp0 = problem if isinstance(problem, OCP) else problem.ocp
        nu = ocp0.nu
        W = np.eye(nu) if weight is None else as_square("weight", weight, nu)
        self.weight = check_pd("weight", W)
        if given_design is not None:
            self._setup_nonlinear(given_design)
        else:
            self._setup_linear()

    @staticmethod
    def _no_extras(disturbance_set: Any, tube: Any, design: Any, extra: dict[str, Any]) -> None:
        if disturbance_set is not None or tube is not None or design is not None or extra:
            raise ValidationError(
                "problem is a robust controller: its tube and terminal set are reused, so "
                "pass no disturbance_set, tube, design or tube keywords with it"
            )

    # -- setup ----------------------------------------------------------------------------------
    def _setup_linear(self) -> None:
        ctrl = self.tube_controller
        self.ocp = ctrl.ocp
        self.nx, self.nu, self.horizon = self.ocp.nx, self.ocp.nu, self.ocp.horizon
        self.K = np.asarray(ctrl.K, dtype=float)
        self.filter_qp = LinearFilterQP(self.ocp, self.K, self.weight, self.options.form)
        qp = self.filter_qp.qp
        name, kwargs = self.options.backend(qp, self.options.form, inner_tol=HIGH_ACCURACY)
        self.solver = Solver(qp, name, **kwargs)
        self.kind = "linear"

    def _setup_nonlinear(self, design: Any) -> None:
        if isinstance(design, LipschitzTubeDesign):
            K = design.K
            self.tube = "lipschitz"
        elif isinstance(design, ContractionTubeDesign):
            K = design.metric.K
            self.tube = "contraction"
        else:
            raise ValidationError(
                "design must be a LipschitzTubeDesign or a ContractionTubeDesign, got "
                f"{type(design).__name__}"
            )
        if self.options.form != "sparse":
            raise OptionError("form: the nonlinear safety filter uses the sparse SL QP")
        self.design = design
        self.ocp = design.tightened_ocp
        if self.ocp.soft_state is not None:
            raise ValidationError(
                "ocp: a safety filter needs hard state constraints (soft_state=None)"
            )
        self.nx, self.nu, self.horizon = self.ocp.nx, self.ocp.nu, self.ocp.horizon
        self.K = None if K is None else np.asarray(K, dtype=float)
        self.engine = ProposalSLMPC(
            self.ocp, self.weight, self.K, self._settings, engine_options(self.options)
        )
        self.solver = self.engine.solver
        self.kind = "nonlinear"

    # -- Controller interface -------------------------------------------------------------------
    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        if state_reference is not None or input_reference is not None:
            raise ValidationError(
                "SafetyFilter.step takes no references (its cost is the distance to the "
                "proposal); pass the proposal with proposal="
            )
        u_L = self._u_L
        if self.engine is not None:
            out = self.engine.solve_proposal(x, u_L)
        else:
            out = self._solve_linear(x, u_L)
        if out.plan is not None:
            R, K = self.weight, self.K

            def cost_fn(p: Plan, x: FloatArray = x, u_L: FloatArray = u_L) -> float:
                u0 = p.inputs[0] if K is None else p.inputs[0] - K @ (x - p.states[0])
                d = u0 - u_L
                return float(d @ R @ d)

            p = out.plan
            out.plan = Plan(p.states, p.inputs, p.solution, p.slacks, p.shifted, cost_fn)
        return out

    def _solve_linear(self, x: FloatArray, u_L: FloatArray) -> _Outcome:
        fq = self.filter_qp
        assert fq is not None
        q, lo, up = fq.vectors(x, u_L)
        sol = self.solver.solve(q=q, l=lo, u=up, warm_start=self.options.warm_start)
        info: dict[str, Any] = {"iterations": sol.iterations, "solver_wall_time": sol.wall_time}
        if not sol.status.is_success or sol.x is None:
            return _Outcome(sol.status, None, sol.solve_time, info)
        X, U, slacks = fq.unpack(np.asarray(sol.x), x)
        return _Outcome(sol.status, Plan(X, U, sol, slacks, 0), sol.solve_time, info)

    def _terminal_step(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        if self.engine is not None:
            return self.engine._terminal_step(z)
        v, z_next = self.tube_controller._terminal_step(z)
        return np.asarray(v, dtype=float), np.asarray(z_next, dtype=float)

    def step(
        self,
        x: ArrayLike,
        *,
        proposal: Any = None,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """The input closest to the proposal that keeps the tube problem feasible.

        Parameters
        ----------
        x : (nx,) array_like
            Measured state.
        proposal : (nu,) array_like or callable, optional
            The proposal of this step, a value or a law ``x -> u`` (default: the law given
            at construction).
        state_reference, input_reference : None
            Not used by a filter (a ValidationError if given).

        Returns
        -------
        ControlStep
            With ``info["proposal"]``, ``info["modified"]`` and
            ``info["proposal_distance"]``.

        Raises
        ------
        ValidationError, DimensionError
            No proposal, or a proposal of the wrong shape or not finite.
        """
        xv = as_vector("x", x, self.nx)
        law = self.proposal if proposal is None else proposal
        if law is None:
            raise ValidationError(
                "proposal: no proposal given; pass SafetyFilter(..., proposal=law) or "
                "step(x, proposal=u_L)"
            )
        u_L = evaluate_proposal(law, xv, self.nu, "proposal")
        self._u_L = u_L
        res = Controller.step(
            self, xv, state_reference=state_reference, input_reference=input_reference
        )
        if self.engine is not None and res.fallback and res.plan is not None:
            self.engine.continue_from(res.plan.states, res.plan.inputs)
        gap = res.u - u_L
        scale = 1.0 + float(np.max(np.abs(u_L)))
        res.info["proposal"] = u_L
        res.info["proposal_distance"] = float(np.linalg.norm(gap))
        res.info["modified"] = bool(np.max(np.abs(gap)) > self.modification_tol * scale)
        return res

    def reset(self) -> None:
        """Forget the previous plan and counters (start of a new closed-loop run)."""
        Controller.reset(self)
        if self.engine is not None:
            self.engine.reset()

    def _rebuild_solvers(self) -> None:
        """Set up the filter problem's solver again from :attr:`options`."""
        if self.engine is not None:
            engine = ProposalSLMPC(
                self.ocp, self.weight, self.K, self._settings, engine_options(self.options)
            )
            self.engine = engine
            self.solver = engine.solver
        else:
            self._setup_linear()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(tube={self.tube!r}, nx={self.nx}, nu={self.nu}, "
            f"N={self.horizon}, solver={self.options.solver!r})"
        )
