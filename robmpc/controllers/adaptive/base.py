r"""Shared machinery of the adaptive controllers: estimation, the SOCP, step and reset.

Both controllers of :mod:`robmpc.controllers.adaptive` keep the parameter set
:math:`E(c_t, \Sigma_t)` of a :class:`robmpc.SetMembershipEstimator` (optimal bounding
ellipsoids with the nested acceptance rule, docs/theory.md §4.3), fed with
:math:`y = x^+ - f_0(x, u) = D(x,u)\theta + E w` (box noise :math:`|(E w)_i| \le \sum_j
|E_{ij}| \bar w_j`), and a point estimate for the cost: :class:`robmpc.estimation.ProjectedLMS`
(normalized, projected onto the current set), :class:`robmpc.estimation.RLSPointEstimator` projected
onto the set, or the set centre. Both are updated inside :meth:`step` from the previous state
and input, so the usual closed loop (:func:`robmpc.simulate`) runs an adaptive controller
unchanged; :meth:`reset` restores the prior. With the nesting rule the shifted plan stays
feasible after every set update (docs/theory.md §5.5).
"""

from __future__ import annotations

import copy
import dataclasses
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_square, as_vector, check_psd
from robmpc.backends import Solver
from robmpc.controllers.adaptive.design import (
    TubeDesign,
    _prior,
    _rows_or_empty,
    _sqrtm_psd,
    _w_bound,
    design_tube,
)
from robmpc.controllers.adaptive.settings import AdaptiveSettings, clarabel_options
from robmpc.controllers.adaptive.socp import StageModel, TubeSOCP
from robmpc.controllers.base import Controller, ControllerOptions, ControlStep, Plan, _Outcome
from robmpc.estimation import (
    ProjectedLMS,
    RLSPointEstimator,
    SetMembershipEstimator,
    project_onto_ellipsoid,
)
from robmpc.exceptions import OptionError, ValidationError
from robmpc.lqr import dlqr
from robmpc.ocp import OCP
from robmpc.sets import Ellipsoid

FloatArray = NDArray[np.float64]


#: Keywords of the deprecated signature ``(model, prior, w_bound, *, state_set, input_set, Q, R,
#: horizon, P_terminal)``; with an OCP they are the OCP's fields.
_LEGACY_PROBLEM_KEYWORDS = (
    "prior",
    "w_bound",
    "state_set",
    "input_set",
    "Q",
    "R",
    "horizon",
    "P_terminal",
)


@dataclass(frozen=True)
class _Problem:
    """The problem data of an adaptive controller, from an OCP or the deprecated keywords."""

    model: Any
    prior: Any
    w_bound: Any
    state_set: Any
    input_set: Any
    Q: Any
    R: Any
    horizon: Any
    P_terminal: Any
    ocp: OCP | None


def _problem(
    owner: str,
    first: Any,
    parameter_set: Any,
    disturbance_set: Any,
    keywords: dict[str, Any],
) -> _Problem:
    """Read the problem from ``(ocp, parameter_set, disturbance_set)`` or the old signature.

    The problem keywords of the old signature are popped from ``keywords`` (what remains are
    solver keywords for :meth:`ControllerOptions.resolve`). The old signature, detected by a
    first argument that is not a :class:`robmpc.OCP`, warns :class:`DeprecationWarning`.
    """
    if isinstance(first, OCP):
        given = sorted(set(keywords) & set(_LEGACY_PROBLEM_KEYWORDS))
        if given:
            raise OptionError(
                f"{owner}: {given} are fields of the OCP (state_set, input_set, cost.Q, cost.R, "
                "cost.P, horizon) or the positional parameter_set and disturbance_set; do not "
                "pass them as keywords with an OCP"
            )
        if parameter_set is None or disturbance_set is None:
            raise ValidationError(
                f"{owner}(ocp, parameter_set, disturbance_set) needs the prior parameter set "
                "and the disturbance bound"
            )
        ocp = first
        unsupported = [
            name
            for name in ("terminal_set", "soft_state", "state_margins", "input_margins")
            if getattr(ocp, name, None) is not None
        ]
        if getattr(ocp, "initial_set", None) is not None:
            unsupported.append("initial_set")
        if unsupported:
            raise ValidationError(
                f"{owner} builds its own tube, tightening and terminal set; the OCP must not "
                f"set {unsupported}"
            )
        cost = ocp.cost
        S = getattr(cost, "S", None)
        if S is not None and np.any(np.asarray(S) != 0.0):
            raise ValidationError(f"{owner} does not support a cross weight S in the cost")
        return _Problem(
            model=ocp.model,
            prior=parameter_set,
            w_bound=disturbance_set,
            state_set=ocp.state_set,
            input_set=ocp.input_set,
            Q=cost.Q,
            R=cost.R,
            horizon=ocp.horizon,
            P_terminal=getattr(cost, "P", None),
            ocp=ocp,
        )
    warnings.warn(
        f"{owner}(model, prior, w_bound, Q=..., R=..., horizon=..., ...) is deprecated and will "
        f"be removed in the next release; pass {owner}(robmpc.OCP(model, horizon, "
        "robmpc.QuadraticCost(Q, R), state_set=..., input_set=...), parameter_set, "
        "disturbance_set)",
        DeprecationWarning,
        stacklevel=3,
    )
    prior = keywords.pop("prior", None) if parameter_set is None else parameter_set
    w_bound = keywords.pop("w_bound", None) if disturbance_set is None else disturbance_set
    if prior is None or w_bound is None:
        raise TypeError(f"{owner} needs the prior parameter set and the disturbance bound")
    return _Problem(
        model=first,
        prior=prior,
        w_bound=w_bound,
        state_set=keywords.pop("state_set", None),
        input_set=keywords.pop("input_set", None),
        Q=keywords.pop("Q", None),
        R=keywords.pop("R", None),
        horizon=keywords.pop("horizon", 10),
        P_terminal=keywords.pop("P_terminal", None),
        ocp=None,
    )


def _check_references(owner: str, ocp: OCP | None, x_r: FloatArray, u_r: FloatArray) -> None:
    """An OCP's references must be zero (the default) or the controller's fixed target."""
    if ocp is None:
        return
    for name, ref, target in (
        ("state_reference", ocp.state_reference, x_r),
        ("input_reference", ocp.input_reference, u_r),
    ):
        arr = np.asarray(ref, dtype=float)
        if np.any(arr != 0.0) and not np.allclose(arr, target[None, :], rtol=0.0, atol=1e-12):
            raise ValidationError(
                f"{owner} regulates to the fixed target (x_ref, u_ref) = ({x_r}, {u_r}); the "
                f"OCP's {name} must be zero or that target at every stage"
            )


def _default_options(options: ControllerOptions | None) -> ControllerOptions:
    """The base options of :meth:`ControllerOptions.resolve`: the adaptive default is clarabel."""
    return ControllerOptions(solver="clarabel") if options is None else options


def _with_clarabel_defaults(opts: ControllerOptions) -> ControllerOptions:
    """With ``solver="clarabel"`` the native options start from ``CLARABEL_DEFAULT_OPTIONS``."""
    if opts.solver != "clarabel":
        return opts
    return dataclasses.replace(
        opts, solver_options=clarabel_options(opts.solver, opts.solver_options)
    )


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
    def _init_from_problem(
        self, pb: _Problem, settings: AdaptiveSettings | None, options: ControllerOptions
    ) -> None:
        """Run :meth:`_init_common` on the checked problem ``pb``; set ``self.ocp = pb.ocp``.

        ``options`` are the constructor's resolved options (resolved there, over
        :func:`_default_options`, so that a deprecation warning points at the caller); with
        ``solver="clarabel"`` they start from ``CLARABEL_DEFAULT_OPTIONS``. The constructors
        type-check ``pb.model`` first.
        """
        self._init_common(
            pb.model,
            pb.horizon,
            pb.prior,
            pb.w_bound,
            pb.state_set,
            pb.input_set,
            pb.Q,
            pb.R,
            settings,
            _with_clarabel_defaults(options),
        )
        self.ocp = pb.ocp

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

    def _design_tube(
        self,
        metric: Any,
        Av: FloatArray,
        Bv: FloatArray,
        param_map: Any,
        *,
        r0: float,
        t0: float,
        allowance: float,
        gamma: float | None = None,
    ) -> TubeDesign:
        """:func:`design_tube` with this controller's disturbance, constraints and target."""
        return design_tube(
            metric,
            Av,
            Bv,
            E=self.E,
            w_box=self.w_box,
            state_rows=(self.Fx, self.fx),
            input_rows=(self.Gu, self.gu),
            target=(self.x_r, self.u_r),
            theta_box=self.theta_box,
            terminal=self.settings.terminal,
            param_map=param_map,
            gamma=gamma,
            r0=r0,
            t0=t0,
            allowance=allowance,
        )

    def _finish_setup(self, P_terminal: ArrayLike | None) -> None:
        d = self.design
        self.K = d.K
        self.S = _sqrtm_psd(d.P)
        if P_terminal is None:
            Pf = self._default_terminal_weight()
        else:
            Pf = check_psd("P_terminal", as_square("P_terminal", P_terminal, self.nx))
        self.P_terminal = Pf
        self.socp = TubeSOCP(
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
        opts = self.options
        name, kwargs = opts.backend(self.socp.program, "sparse")
        kwargs["options"] = clarabel_options(name, opts.solver_options)
        self.solver = Solver(self.socp.program, name, **kwargs)

    def _default_terminal_weight(self) -> FloatArray:
        A, B = self._nominal_AB()
        try:
            _, Pf, _ = dlqr(A, B, self.Q + 1e-9 * np.eye(self.nx), self.R)
        except Exception:
            AK = A - B @ self.design.K
            Pf = scipy.linalg.solve_discrete_lyapunov(
                AK.T, self.Q + self.design.K.T @ self.R @ self.design.K
            )
        return np.asarray(0.5 * (Pf + Pf.T))

    def _nominal_AB(self) -> tuple[FloatArray, FloatArray]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _make_estimators(self) -> None:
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
        self._last_prediction: Plan | None = None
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
            guess = self._relinearization_point(x, parts)
        info: dict[str, Any] = {"iterations": sol.iterations, "solver_wall_time": sol.wall_time}
        if not sol.status.is_success or sol.x is None:
            return _Outcome(sol.status, None, solve_time, info)
        Z, V = parts["z"].copy(), parts["v"].copy()
        info["tube"] = parts["s"].copy()
        info["param_terms"] = parts["t"].copy()
        info["mismatch"] = self.socp.mismatch(parts, tube, self._set_center)
        self._last_tube = (tube, Z, V)
        self._last_prediction = Plan(*self.prediction(x, parts))
        self.history.tube.append(parts["s"].copy())
        self.history.param_terms.append(parts["t"].copy())
        cost = float(sol.objective) + self.socp.objective_constant
        plan = Plan(states=Z, inputs=V, solution=sol, cost_fn=lambda _plan: cost)
        return _Outcome(sol.status, plan, solve_time, info)

    _iterative = False

    def prediction(
        self, x: FloatArray, parts: dict[str, FloatArray]
    ) -> tuple[FloatArray, FloatArray]:
        r"""The point-estimate prediction of a solution: :math:`(\hat z_0..\hat z_N)`, inputs.

        :math:`\hat z_0 = x`, :math:`\hat z_{1..N}` = ``parts["zh"]`` and the applied inputs
        :math:`\hat u_k = v_k + K(z_k - \hat z_k)` (the tube law along the prediction). Unlike
        the tube centre :math:`(z, v)`, which the cost sees only through :math:`K z` and which
        is therefore not unique at the optimum, :math:`(\hat z, \hat u)` is (the cost is
        strictly convex in :math:`\hat u` and :math:`\hat z` is a function of it;
        docs/theory.md §5.6).
        """
        Zh = np.vstack([x[None, :], parts["zh"]])
        Uh = parts["v"] + (parts["z"][:-1] - Zh[:-1]) @ self.design.K.T
        return Zh, np.asarray(Uh, dtype=float)

    def _relinearization_point(
        self, x: FloatArray, parts: dict[str, FloatArray]
    ) -> tuple[FloatArray, FloatArray]:
        """Trajectory the next successive-linearization iterate is linearized along.

        The point-estimate prediction :meth:`prediction` (unique at the optimum, so the
        iterates do not depend on which optimal point the solver returns).
        """
        return self.prediction(x, parts)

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
