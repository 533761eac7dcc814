r"""Multi-stage (scenario-tree) robust MPC, docs/theory.md §8.

Public names: :class:`MultiStageMPC`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.backends import Solver
from robmpc.controllers.base import Controller, ControllerOptions, Plan, _Outcome
from robmpc.controllers.multistage.dynamics import EdgeDynamics, dynamics_kind
from robmpc.controllers.multistage.sqp import tree_sqp
from robmpc.controllers.multistage.transcription import TreeQP
from robmpc.controllers.multistage.tree import (
    ScenarioTree,
    realizations,
    scenario_tree,
    set_points,
)
from robmpc.controllers.sqp import SQPSettings
from robmpc.cost import QuadraticCost, riccati_terminal_weight
from robmpc.exceptions import ModelError, OptionError, ValidationError
from robmpc.ocp import OCP
from robmpc.programs import QP
from robmpc.status import Status

__all__ = ["MultiStageMPC"]

FloatArray = NDArray[np.float64]


class MultiStageMPC(Controller):
    r"""Multi-stage robust MPC on a scenario tree over the vertices of the uncertainty.

    At each step it solves (docs/theory.md §8.1-8.2)

    .. math::

        \min\ \sum_{s=1}^{S} \omega_s J(x^s, u^s)
        \quad\text{s.t.}\quad x^s_0 = \hat x,\
        x^s_{k+1} = F(x^s_k, u^s_k; \theta^s_k) + E w^s_k,\
        x^s_k \in X,\ u^s_k \in U,\ x^s_N \in X_f,\
        u^s_k = u^{s'}_k \text{ when } s, s' \text{ share the history up to } k,

    where the scenarios :math:`s` are the root-to-leaf paths of a tree that branches over the
    ``M`` realizations :math:`(\theta_r, w_r)` (the vertices of ``parameter_set`` times the
    vertices of ``disturbance_set``) at the first ``robust_horizon`` stages and keeps each
    branch's realization constant afterwards. The non-anticipativity constraint is built
    into the variables: one input per tree node. Lucia, Finkler & Engell, "Multi-stage
    nonlinear model predictive control applied to a semi-batch polymerization reactor under
    uncertainty", *J. Process Control* 23(9):1306-1319, 2013; Scokaert & Mayne, "Min-max
    feedback model predictive control for constrained linear systems", *IEEE Trans. Autom.
    Control* 43(8):1136-1142, 1998 (the feedback over a tree of vertex disturbances).

    Linear models (:class:`robmpc.LinearModel`, :class:`robmpc.LinearParameterAffineModel`)
    give one sparse QP, transcribed once; each step changes only the bounds of the root
    state (and the cost vector when the references change) and re-solves with a warm
    :class:`robmpc.Solver`. Nonlinear models (:class:`robmpc.NonlinearModel` with a
    disturbance tree, :class:`robmpc.ParameterAffineModel` with parameters and/or
    disturbances) are solved by a Gauss-Newton SQP with the l1-merit line search of
    :class:`robmpc.SuccessiveLinearizationMPC` (:mod:`robmpc.controllers.multistage.sqp`,
    docs/theory.md §8.3); every scenario is linearized in the same batch and QP.

    The returned :class:`Plan` is scenario 0, the path that takes realization 0 at every
    branching (with ``include_nominal=True`` that is the nominal prediction); all scenarios
    are in ``ControlStep.info["tree_states"]`` ``(S, N+1, nx)`` and
    ``info["tree_inputs"]`` ``(S, N, nu)``, the weighted cost in ``info["cost"]``. The
    fallback is the base class's (shifted scenario-0 plan, with the LQR terminal law of the
    nominal model linearized at the terminal reference).

    Parameters
    ----------
    ocp : robmpc.OCP
        The problem; hard state constraints (``soft_state`` is not supported), ``x_0`` the
        measured state. For a parameter-affine model without ``cost.P`` the terminal weight
        is the LQR cost-to-go of the nominal model linearized at ``(r_N, s_{N-1})``.
    parameter_set : Polytope or (k, ntheta) array_like, optional
        Parameter-affine models only: a polytope (its vertices; a box its corners) or explicit
        parameter values.
    disturbance_set : Polytope or (k, nw) array_like, optional
        The additive disturbance ``E w`` of the model: a polytope (its vertices) or points.
    robust_horizon : int
        Stages with branching, ``1 <= robust_horizon <= N`` (default 1).
    weights : (S,) array_like, optional
        Scenario weights (normalized to sum 1; default equal).
    include_nominal : bool
        Add the nominal realization ``(theta_nominal, w = 0)`` as realization 0.
    settings : SQPSettings, optional
        SQP settings for nonlinear models (``mode="rti"``: one QP per step after a converged
        first step).
    options, solver, preset, on_failure
        As every controller (:class:`ControllerOptions`); every QP backend works. The SQP of
        a nonlinear model needs QP answers more accurate than ``settings.feasibility_tol``
        (1e-8): ``solver="auto"`` selects clarabel with the ``"high"`` preset; with another
        backend pass ``preset="high"`` (proxqp's default accuracy stalls the iteration, which
        then ends with status MAX_ITER and a message saying so).

    Attributes
    ----------
    tree : ScenarioTree
    qp : TreeQP
    solver : robmpc.Solver
    K : None
        No tube feedback (the tree is the feedback).

    Raises
    ------
    ValidationError
        Not an OCP, a soft or free-initial-state OCP, a ``parameter_set`` with a model that
        has no parameters, neither set given, a bad ``robust_horizon`` or bad ``weights``.
    DimensionError
        A set of the wrong dimension or without points, ``weights`` of the wrong length.
    SetError
        A set whose vertices cannot be enumerated.
    """

    def __init__(
        self,
        ocp: OCP,
        parameter_set: Any = None,
        disturbance_set: Any = None,
        *,
        robust_horizon: int = 1,
        weights: ArrayLike | None = None,
        include_nominal: bool = False,
        settings: SQPSettings | None = None,
        options: ControllerOptions | None = None,
        solver: str | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
    ) -> None:
        options = ControllerOptions.resolve(
            options, owner="MultiStageMPC", solver=solver, preset=preset, on_failure=on_failure
        )
        super().__init__(options)
        if not isinstance(ocp, OCP):
            raise ValidationError(f"ocp must be a robmpc.OCP, got {type(ocp).__name__}")
        if ocp.free_initial_state:
            raise ValidationError(
                "MultiStageMPC: ocp.initial_set is not supported (x_0 is the measured state); "
                "build the OCP without initial_set"
            )
        if ocp.soft_state is not None:
            raise ValidationError(
                "MultiStageMPC: soft_state is not supported; build the OCP with hard state "
                "constraints"
            )
        if settings is None:
            settings = SQPSettings()
        elif not isinstance(settings, SQPSettings):
            raise OptionError(
                f"settings must be a robmpc.SQPSettings, got {type(settings).__name__}"
            )
        self.settings = settings
        self.ocp = ocp
        self.nx, self.nu, self.horizon = ocp.nx, ocp.nu, ocp.horizon
        self.K = None
        model = ocp.model
        kind = dynamics_kind(ocp)
        has_theta = kind in ("linear_parameter", "parameter_affine")
        if parameter_set is not None and not has_theta:
            raise ValidationError(
                f"parameter_set needs a parameter-affine model (robmpc.ParameterAffineModel or "
                f"LinearParameterAffineModel), got a {ocp.kind} model {type(model).__name__}; "
                "pass the uncertainty as disturbance_set"
            )
        if parameter_set is None and disturbance_set is None:
            raise ValidationError(
                "MultiStageMPC needs a parameter_set and/or a disturbance_set: without "
                "uncertainty the scenario tree is empty"
            )
        E = getattr(model, "E", None)
        nw = 0 if E is None else int(np.asarray(E).shape[1])
        if disturbance_set is not None and E is None:
            raise ValidationError(
                f"disturbance_set given but the model {type(model).__name__} has no "
                "disturbance matrix E"
            )
        th_pts = (
            None
            if parameter_set is None
            else set_points("parameter_set", parameter_set, int(model.ntheta))
        )
        w_pts = (
            None if disturbance_set is None else set_points("disturbance_set", disturbance_set, nw)
        )
        th_nom = np.asarray(model.theta_nominal, dtype=float) if has_theta else np.zeros(0)
        T, W = realizations(
            th_pts, w_pts, theta_nominal=th_nom, nw=nw, include_nominal=bool(include_nominal)
        )
        self.tree: ScenarioTree = scenario_tree(T, W, ocp.horizon, robust_horizon, weights)
        self.dynamics = EdgeDynamics(ocp, self.tree)
        self.cost, self.K_terminal = self._terminal_ingredients()
        F, fk = ocp.F, ocp.tightened_state_bounds()
        G, gk = ocp.G, ocp.tightened_input_bounds()
        self.qp = TreeQP(
            self.tree,
            self.nx,
            self.nu,
            self.cost,
            None if F is None or fk is None else (F, fk),
            None if G is None or gk is None else (G, gk),
            None if ocp.Hf is None or ocp.hf is None else (ocp.Hf, ocp.hf),
        )
        xr, ur = ocp.references()
        if self.dynamics.linear:
            A, B = self.dynamics.constant_matrices()
            self._c = self.dynamics.constant_offsets()
        else:
            # the pattern's initial values: the model linearized at the references
            d = self.tree.depth[self.tree.parent[1:]]
            A, B, self._c, _ = self.dynamics.linearize(xr[d], ur[d])
        p = self.qp.program
        Am = p.A.copy()
        Am.data = self.qp.matrix_values(A, B)
        self.program = QP(p.P, p.q, Am, p.l, p.u, check_convexity=False)
        self._rebuild_solvers()
        self._guess: tuple[FloatArray, FloatArray] | None = None
        self._penalty: FloatArray | float = 0.0

    # -- construction helpers -----------------------------------------------------------------
    def _terminal_ingredients(self) -> tuple[QuadraticCost, FloatArray]:
        """The cost with its terminal weight and the terminal-law gain ``K`` (``u = s - K dx``)."""
        ocp, cost = self.ocp, self.ocp.cost
        xr, ur = ocp.references()
        if ocp.kind == "nonlinear" and ocp.K_terminal is not None:
            return cost, np.asarray(ocp.K_terminal, dtype=float)
        try:
            A, B = self.dynamics.nominal_jacobians(xr[-1], ur[-1])
            K, P = riccati_terminal_weight(A, B, cost.Q, cost.R, cost.S)
        except (ValidationError, ModelError, np.linalg.LinAlgError) as exc:
            if cost.P is None:
                raise ValidationError(
                    "MultiStageMPC: no terminal weight: cost.P is None and the LQR of the "
                    f"nominal model at the terminal reference failed ({exc}); pass cost.P"
                ) from exc
            return cost, np.zeros((self.nu, self.nx))
        if cost.P is None:
            cost = cost.with_terminal_weight(P)
        return cost, K

    def _rebuild_solvers(self) -> None:
        inner = None if self.dynamics.linear else self.settings.step_tol
        name, kwargs = self.options.backend(self.program, "sparse", inner_tol=inner)
        self.solver = Solver(self.program, name, **kwargs)

    # -- sizes --------------------------------------------------------------------------------
    @property
    def qp_size(self) -> dict[str, int]:
        """Sizes: ``variables``, ``rows``, ``nonzeros`` (A and P), ``scenarios``, ``nodes``."""
        p = self.program
        return {
            "variables": int(p.n),
            "rows": int(p.m),
            "nonzeros": int(p.A.nnz + p.P.nnz),
            "scenarios": self.tree.n_scenarios,
            "nodes": self.tree.n_nodes,
        }

    # -- Controller ---------------------------------------------------------------------------
    def _terminal_step(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        xr, ur = self.ocp.references()
        v = ur[-1] - self.K_terminal @ (z - xr[-1])
        return np.asarray(v, dtype=float), self.dynamics.nominal_step(z, v)

    def _initial_guess(self, x: FloatArray, ur: FloatArray) -> tuple[FloatArray, FloatArray]:
        """SQP starting point: the shifted scenario-0 plan at every node of each depth, or
        (first step) the tree rolled out with the input references.

        The shifted plan is not rolled out: an open-loop rollout of an unstable plant (the
        CSTR) under another parameter runs away, and the SQP starts from infeasible points.
        """
        tree, tq = self.tree, self.qp
        d_in, d_all = tree.depth[: tq.n_inner], tree.depth
        if self._last_plan is not None and self._last_plan.shifted == 0:
            shifted = self.shift_plan(self._last_plan)
            X = np.asarray(shifted.states[d_all], dtype=float)
            X[0] = x
            return X, np.asarray(shifted.inputs[d_in], dtype=float)
        U = np.asarray(ur[d_in], dtype=float)
        X = np.tile(x, (tq.n_nodes, 1))
        par = tree.parent[1:]
        try:
            for _ in range(self.horizon):
                X[1:] = self.dynamics.values(X[par], U[par])
        except ModelError:
            X = np.tile(x, (tq.n_nodes, 1))
        return X, U

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        xr, ur = self.ocp.references(state_reference, input_reference)
        q, const = self.qp.linear_cost(xr, ur)
        info: dict[str, Any] = {}
        if self.dynamics.linear:
            lo, up = self.qp.bounds(x, self._c)
            sol = self.solver.solve(q=q, l=lo, u=up, warm_start=self.options.warm_start)
            status = sol.status
            info["iterations"] = int(sol.iterations or 0)
            solve_time = float(sol.solve_time) if sol.solve_time is not None else math.nan
            if not status.is_success or sol.x is None:
                return _Outcome(status, None, solve_time, info)
            y = np.asarray(sol.x, dtype=float)
            X, U = self.qp.unpack(y)
        else:
            X0, U0 = self._initial_guess(x, ur)
            rti = self.settings.mode == "rti" and self._guess is not None
            res = tree_sqp(
                self.qp,
                self.solver,
                self.dynamics,
                self.settings,
                x,
                q,
                X0,
                U0,
                penalty=self._penalty,
                max_iterations=1 if rti else None,
                warm_start=self.options.warm_start,
            )
            sol, status, X, U = res.solution, res.status, res.X, res.U
            if rti and status == Status.MAX_ITER:
                status = Status.OPTIMAL
            solve_time = res.solve_time
            info.update(
                iterations=res.iterations,
                qp_iterations=res.qp_iterations,
                step_norms=res.step_norms,
                violation=res.violation,
                message=res.message,
            )
            if not status.is_success:
                return _Outcome(status, None, solve_time, info)
            self._penalty = res.penalty
            self._guess = (X, U)
            y = self.qp.pack(X, U)
        Xs, Us = self.qp.scenarios(X, U)
        info["tree_states"] = Xs
        info["tree_inputs"] = Us
        info["cost"] = self.qp.objective(y, q, const)[0]
        ocp = self.ocp

        def cost_fn(plan: Plan) -> float:
            return ocp.trajectory_cost(plan.states, plan.inputs, xr, ur)

        plan = Plan(Xs[0].copy(), Us[0].copy(), sol, {}, 0, cost_fn=cost_fn)
        return _Outcome(status, plan, solve_time if math.isfinite(solve_time) else math.nan, info)

    def reset(self) -> None:
        """Forget the previous plan, the SQP warm start and the counters."""
        super().reset()
        self._guess = None
        self._penalty = 0.0
