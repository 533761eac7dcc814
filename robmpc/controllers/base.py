"""Controller base class: ``step(x) -> ControlStep``, plans, timing and the fallback policy.

Every robmpc controller solves, at each sampling instant, a convex program for a *plan*
(nominal states ``z_0..z_N`` and nominal inputs ``v_0..v_{N-1}``) and applies the tube law

.. math:: u = v_0 - K (x - z_0)

(``K = 0`` for controllers without a tube; for nominal MPC ``z_0 = x`` so ``u = v_0``).

Fallback policy (``on_failure="fallback"``, the default). When the solver fails (infeasible,
iteration/time limit, numerical error, or an exception inside the solver), the controller does
not raise; it applies the **shifted previous plan** with tube feedback:

.. math::

    z^+ = (z_1, \\dots, z_N, z_{N+1}), \\quad v^+ = (v_1, \\dots, v_{N-1}, v_N), \\quad
    v_N = \\kappa_f(z_N),\\; z_{N+1} = f(z_N, v_N),

with the terminal law ``kappa_f`` of the subclass (``-K z`` for the linear controllers), and
``u = v^+_0 - K (x - z^+_0)``. For the robust controllers this is exactly the feasible
candidate of the recursive-feasibility proofs (Chisci et al. 2001; Mayne et al. 2005), so the
constraints stay satisfied when the failure is numerical. Consecutive failures keep shifting.
With no previous plan the fallback is the terminal law at the measured state,
``u = kappa_f(x)``. ``ControlStep.fallback`` records that a fallback was used and
``info["fallback"]`` which one. ``on_failure="raise"`` raises :class:`robmpc.SolveError`
(:class:`robmpc.InfeasibleError` for infeasibility) instead. A controller whose solves keep
failing warns once (:class:`robmpc.exceptions.SolverFailureWarning`, naming the solver and
the status).

Inputs always lie in ``U``. Whatever path produced it (solved plan, shifted plan with tube
feedback, terminal law), the applied input is ``u = proj_U(u_raw)``, the Euclidean projection
onto the input set (:class:`InputProjection`: a clip for boxes, an exact small QP otherwise).
``ControlStep.projected`` says when that moved the input by more than solver accuracy.

Subclasses implement :meth:`Controller._solve` (and :meth:`Controller._terminal_step` for the
shift); timing, statuses, fallback and bookkeeping live here, so nonlinear and adaptive
controllers share them.
"""

from __future__ import annotations

import copy
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector
from robmpc.backends import available_solvers, solve
from robmpc.exceptions import (
    BackendError,
    InfeasibleError,
    ModelError,
    OptionError,
    SolveError,
    SolverFailureWarning,
)
from robmpc.programs import QP
from robmpc.solution import CONSTRAINT_TOL
from robmpc.status import Status

__all__ = ["ControlStep", "Controller", "ControllerOptions", "InputProjection", "Plan"]

FloatArray = NDArray[np.float64]
OnFailure = Literal["fallback", "raise"]

#: Number of failed solves (fallbacks) after which a controller warns, once.
FAILURE_WARNING_AFTER = 3

#: The fields of :class:`ControllerOptions` that controllers take as keyword shortcuts.
SHORTCUTS = frozenset({"solver", "preset", "on_failure", "form"})

#: Largest number of variables of a condensed QP that ``solver="auto"`` gives to DAQP.
AUTO_DENSE_MAX_VARIABLES = 60


def resolve_solver(solver: str, program: QP, form: str) -> str:
    """The backend a controller uses for ``program``: ``solver``, or the default for ``"auto"``.

    ``solver="auto"`` (every controller's default) picks by problem class:

    - second-order-cone programs, and every sparse QP (the sparse transcription, the lifted
      tube constraint, the successive-linearization QP): **clarabel**, an interior-point
      method whose iteration count hardly depends on the conditioning of the data;
    - a condensed (dense) QP with at most :data:`AUTO_DENSE_MAX_VARIABLES` variables and a
      positive definite Hessian: **DAQP** (exact dual active-set method, the fastest on these
      small dense problems; positive definiteness is what its ``H = R^T R`` form needs), when
      it is installed, else clarabel.

    OSQP is not a default: as a first-order method it runs into its iteration limit on some of
    robmpc's own problems (the lifted tube QP, a DC-motor tube QP that needs 22,175 ADMM
    iterations, the condensed SL-MPC QP); ``solver="osqp"`` selects it.

    Parameters
    ----------
    solver : str
        Backend name or ``"auto"``.
    program : QP or SOCP
        The program the controller will solve (its sizes and Hessian decide).
    form : {"sparse", "condensed"}
        The transcription of ``program``.

    Returns
    -------
    str
        A backend name for :class:`robmpc.Solver`.
    """
    if solver != "auto":
        return solver
    if program.cones or form != "condensed" or program.n > AUTO_DENSE_MAX_VARIABLES:
        return "clarabel"
    if "daqp" not in available_solvers(qpsolvers=False, cvxpy=False):
        return "clarabel"
    P = program.P.toarray()
    try:
        L = np.linalg.cholesky(0.5 * (P + P.T))
    except np.linalg.LinAlgError:
        return "clarabel"
    d = np.abs(np.diag(L))
    return "daqp" if d.size and d.min() > 1e-6 * d.max() else "clarabel"


@dataclass(frozen=True)
class ControllerOptions:
    """Solver and failure-handling options of a controller.

    Attributes
    ----------
    solver : str
        Backend name (:func:`robmpc.available_solvers`), or ``"auto"`` (the default): chosen
        per problem class by :func:`resolve_solver` (clarabel for sparse QPs and SOCPs, DAQP
        for small condensed QPs).
    form : {"sparse", "condensed"}
        Transcription (see :mod:`robmpc.transcription`).
    on_failure : {"fallback", "raise"}
        What to do when a solve fails (see the module docstring).
    warm_start : bool
        Warm-start each solve from the previous solution.
    eps_abs, eps_rel : float or None
        Solver tolerances (None: the backend preset, 1e-6).
    max_iter : int or None
    time_limit : float or None
        Seconds per solve.
    preset : str or None
        Backend tolerance preset ("default", "high", "low", "native").
    solver_options : dict or None
        Solver-native options, passed unchanged.
    """

    solver: str = "auto"
    form: str = "sparse"
    on_failure: str = "fallback"
    warm_start: bool = True
    eps_abs: float | None = None
    eps_rel: float | None = None
    max_iter: int | None = None
    time_limit: float | None = None
    preset: str | None = None
    solver_options: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        if self.form not in ("sparse", "condensed"):
            raise OptionError(f"form must be 'sparse' or 'condensed', got {self.form!r}")
        if self.on_failure not in ("fallback", "raise"):
            raise OptionError(f"on_failure must be 'fallback' or 'raise', got {self.on_failure!r}")
        if not isinstance(self.solver, str):
            raise OptionError(f"solver must be a backend name (str), got {self.solver!r}")
        if not isinstance(self.warm_start, (bool, np.bool_)):
            raise OptionError(f"warm_start must be True or False, got {self.warm_start!r}")

    @classmethod
    def from_keywords(
        cls,
        *,
        solver: str,
        on_failure: str,
        eps_abs: float | None,
        eps_rel: float | None,
        max_iter: int | None,
        time_limit: float | None,
        preset: str | None,
        solver_options: dict[str, Any] | None,
        form: str = "sparse",
        warm_start: bool = True,
    ) -> ControllerOptions:
        """Options from the solver keywords of a controller's constructor.

        Parameters
        ----------
        solver, on_failure, eps_abs, eps_rel, max_iter, time_limit, preset :
            As the fields of the same name.
        solver_options : dict or None
            Copied, so later changes to the caller's dict do not reach the controller.
        form : {"sparse", "condensed"}
            Default ``"sparse"`` (controllers without a choice of transcription).
        warm_start : bool
            Default True.

        Returns
        -------
        ControllerOptions

        Raises
        ------
        OptionError
            Unknown ``form`` or ``on_failure``, or a ``solver`` that is not a string.
        """
        return cls(
            solver=solver,
            form=form,
            on_failure=on_failure,
            warm_start=warm_start,
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            time_limit=time_limit,
            preset=preset,
            solver_options=None if solver_options is None else dict(solver_options),
        )

    @classmethod
    def resolve(
        cls,
        options: ControllerOptions | None = None,
        *,
        owner: str = "controller",
        **keywords: Any,
    ) -> ControllerOptions:
        """The options of a controller from ``options=`` and its keyword shortcuts.

        Every controller takes ``options=ControllerOptions(...)`` plus the shortcuts
        ``solver``, ``preset``, ``on_failure`` (and ``form`` where it has a choice of
        transcription). A shortcut that is not None overrides the field of ``options``.

        Parameters
        ----------
        options : ControllerOptions or None
            The base options (None: the defaults).
        owner : str
            Name of the controller class, used in messages.
        **keywords
            Field values; None means "not given". ``solver``, ``preset``, ``on_failure`` and
            ``form`` are the documented shortcuts. The other fields (``warm_start``,
            ``eps_abs``, ``eps_rel``, ``max_iter``, ``time_limit``, ``solver_options``) are
            still accepted as keywords for one release, with a :class:`DeprecationWarning`.

        Returns
        -------
        ControllerOptions

        Raises
        ------
        OptionError
            ``options`` is not a ControllerOptions, or a keyword is not a field.
        """
        if options is None:
            options = cls()
        elif not isinstance(options, ControllerOptions):
            raise OptionError(
                f"{owner}: options must be a robmpc.ControllerOptions, got "
                f"{type(options).__name__}; build one with ControllerOptions(solver=..., ...)"
            )
        unknown = sorted(set(keywords) - set(cls.__dataclass_fields__))
        if unknown:
            raise OptionError(
                f"{owner} got unexpected keyword argument(s) {unknown}; solver options go in "
                f"options=ControllerOptions(...), whose fields are "
                f"{sorted(cls.__dataclass_fields__)}"
            )
        given = {k: v for k, v in keywords.items() if v is not None}
        legacy = sorted(set(given) - SHORTCUTS)
        if legacy:
            warnings.warn(
                f"{owner}: the keyword(s) {legacy} are deprecated and will be removed in the "
                f"next release; pass options=ControllerOptions({', '.join(legacy)}=...) instead",
                DeprecationWarning,
                stacklevel=3,
            )
        if "solver_options" in given:
            given["solver_options"] = dict(given["solver_options"])
        return replace(options, **given) if given else options

    def solver_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :class:`robmpc.Solver`."""
        return {
            "eps_abs": self.eps_abs,
            "eps_rel": self.eps_rel,
            "max_iter": self.max_iter,
            "time_limit": self.time_limit,
            "preset": self.preset,
            "options": self.solver_options,
        }

    def backend(
        self, program: QP, form: str, *, inner_tol: float | None = None
    ) -> tuple[str, dict[str, Any]]:
        """Backend name and :class:`robmpc.Solver` keywords for ``program``.

        Parameters
        ----------
        program : QP or SOCP
            The program the controller solves.
        form : {"sparse", "condensed"}
            Its transcription (see :func:`resolve_solver`).
        inner_tol : float, optional
            Accuracy the caller needs from each solve (the SQP step tolerance when the
            program is the subproblem of successive linearization). With ``solver="auto"``
            resolved to clarabel and no tolerance or preset given, a value below the default
            tolerance selects the ``"high"`` preset (1e-9): an interior-point answer at 1e-6
            moves the SQP iterate by about 1e-7 every iteration, and the SQP then never meets
            a step tolerance of 1e-8.

        Returns
        -------
        (str, dict)
        """
        name = resolve_solver(self.solver, program, form)
        kwargs = self.solver_kwargs()
        untuned = self.preset is None and self.eps_abs is None and self.eps_rel is None
        if (
            self.solver == "auto"
            and name == "clarabel"
            and untuned
            and inner_tol is not None
            and inner_tol < CONSTRAINT_TOL
        ):
            kwargs["preset"] = "high"
        return name, kwargs


@dataclass(frozen=True, eq=False)
class Plan:
    """A predicted nominal trajectory.

    Attributes
    ----------
    states : (N+1, nx) ndarray
        Nominal states ``z_0..z_N``.
    inputs : (N, nu) ndarray
        Nominal inputs ``v_0..v_{N-1}``.
    solution : robmpc.Solution or None
        The solve that produced it (None for a shifted fallback plan).
    slacks : dict[str, ndarray]
        Slacks of softened constraints ("state": (K, m), "terminal": (m,)); empty if hard.
    shifted : int
        How many times this plan was shifted from a solved one (0: freshly solved).
    cost_fn : callable, optional
        ``cost_fn(plan) -> float``; evaluated lazily by :attr:`cost` (keeps the step fast).
    """

    states: FloatArray
    inputs: FloatArray
    solution: Any = None
    slacks: dict[str, FloatArray] = field(default_factory=dict)
    shifted: int = 0
    cost_fn: Callable[[Plan], float] | None = field(default=None, repr=False)

    @cached_property
    def cost(self) -> float:
        """OCP cost of the plan (without slack penalty); ``nan`` if unknown."""
        return float("nan") if self.cost_fn is None else float(self.cost_fn(self))

    @property
    def first_input(self) -> FloatArray:
        """``v_0`` (nominal first input)."""
        return self.inputs[0]

    @property
    def horizon(self) -> int:
        """Number of inputs ``N``."""
        return int(self.inputs.shape[0])

    @property
    def softening(self) -> float:
        """Total slack ``sum(sigma)`` used (0 for hard constraints)."""
        return float(sum(float(np.sum(s)) for s in self.slacks.values()))

    @property
    def max_softening(self) -> float:
        """Largest single slack (0 for hard constraints)."""
        vals = [float(np.max(s)) for s in self.slacks.values() if np.size(s)]
        return max(vals) if vals else 0.0


@dataclass(frozen=True, eq=False)
class ControlStep:
    """Result of :meth:`Controller.step`.

    Attributes
    ----------
    u : (nu,) ndarray
        Input to apply.
    plan : Plan or None
        Plan the input came from (a shifted plan when ``fallback``; None if there was none).
    status : robmpc.Status
        Status of this step's solve.
    solve_time : float
        The solver's own solve time (s; ``nan`` if not reported).
    wall_time : float
        Wall time of the whole step (vector update, solve, unpacking, fallback), s.
    fallback : bool
        True when the solve failed and the fallback policy produced ``u``.
    info : dict
        Extras: ``"iterations"``, ``"fallback"`` ("shifted_plan" / "terminal_law"), ``"error"``,
        ``"softening"``, ``"projection_distance"`` (when ``u`` was projected onto ``U``).
    projected : bool
        True when the input the plan or the fallback produced violated the input set by more
        than :data:`robmpc.solution.CONSTRAINT_TOL` and ``u`` is its projection onto ``U``
        (``u`` always lies in ``U``; see :meth:`Controller.step`).
    """

    u: FloatArray
    plan: Plan | None
    status: Status
    solve_time: float
    wall_time: float
    fallback: bool
    info: dict[str, Any] = field(default_factory=dict)
    projected: bool = False

    @property
    def softening(self) -> float:
        """Total slack used by the plan (0 for hard constraints or no plan)."""
        return 0.0 if self.plan is None else self.plan.softening

    @property
    def success(self) -> bool:
        """True when the solve succeeded (no fallback)."""
        return self.status.is_success and not self.fallback


class InputProjection:
    r"""Euclidean projection onto the input set :math:`U = \{u : G u \le g\}`.

    .. math:: \operatorname{proj}_U(v) = \arg\min_{u} \|u - v\|_2^2
        \quad\text{s.t.}\quad G u \le g .

    When every row of ``G`` has a single nonzero entry ``U`` is a box and the projection is
    a clip. Otherwise the small QP is solved by clarabel (high-accuracy preset), and the
    answer is then made exact on its active set ``A``: the projection onto the affine set
    :math:`\{u : G_A u = g_A\}` is :math:`u = v - G_A^\top \lambda` with
    :math:`G_A G_A^\top \lambda = G_A v - g_A`, accepted when it is feasible and
    :math:`\lambda \ge 0` (the KKT conditions of the QP); else clarabel's answer is kept.

    Parameters
    ----------
    nu : int
        Input dimension.
    rows : (G, g) or None
        Rows of ``U`` (None: no input set, the projection is the identity).
    """

    def __init__(self, nu: int, rows: tuple[FloatArray, FloatArray] | None) -> None:
        self.nu = int(nu)
        self._rows = rows
        self.G: FloatArray | None = None
        self.g: FloatArray | None = None
        self.box: tuple[FloatArray, FloatArray] | None = None
        if rows is None or rows[0].shape[0] == 0:
            return
        G, g = rows
        self.G, self.g = G, g
        nonzero = np.abs(G) > 0
        if np.all(nonzero.sum(axis=1) == 1):
            lo = np.full(self.nu, -np.inf)
            hi = np.full(self.nu, np.inf)
            for row, b in zip(G, g):
                i = int(np.flatnonzero(row)[0])
                if row[i] > 0:
                    hi[i] = min(hi[i], b / row[i])
                else:
                    lo[i] = max(lo[i], b / row[i])
            self.box = (lo, hi)

    def has_rows(self, rows: tuple[FloatArray, FloatArray] | None) -> bool:
        """Whether this projection was built from exactly these row arrays."""
        if rows is None or self._rows is None:
            return rows is None and self._rows is None
        return rows[0] is self._rows[0] and rows[1] is self._rows[1]

    def violation(self, u: FloatArray) -> float:
        r"""Largest constraint excess :math:`\max_j (G_j u - g_j)_+` (0 inside ``U``)."""
        if self.G is None or self.g is None:
            return 0.0
        return float(max(np.max(self.G @ u - self.g), 0.0))

    def __call__(self, v: FloatArray) -> FloatArray:
        """The point of ``U`` nearest to ``v``; ``v`` itself (a copy) when it lies in ``U``."""
        v = np.array(v, dtype=float)
        if self.G is None or self.g is None or not np.all(np.isfinite(v)):
            return v
        if self.box is not None:
            return np.clip(v, *self.box)
        if np.all(self.G @ v <= self.g):
            return v
        return self._project_polytope(v, self.G, self.g)

    def _project_polytope(self, v: FloatArray, G: FloatArray, g: FloatArray) -> FloatArray:
        sol = solve(QP(np.eye(self.nu), -v, G, None, g), "clarabel", preset="high")
        if sol.x is None:
            return v
        u = np.asarray(sol.x, dtype=float)
        active = G @ u >= g - 1e-7 * (1.0 + np.abs(g))
        if np.any(active):
            GA = G[active]
            lam, *_ = np.linalg.lstsq(GA @ GA.T, GA @ v - g[active], rcond=None)
            exact = v - GA.T @ lam
            if np.all(lam >= -1e-12) and np.all(G @ exact <= g + 1e-12 * (1.0 + np.abs(g))):
                return np.asarray(exact, dtype=float)
        return u


@dataclass
class _Outcome:
    """What a subclass's ``_solve`` returns."""

    status: Status
    plan: Plan | None
    solve_time: float = float("nan")
    info: dict[str, Any] = field(default_factory=dict)


class Controller(ABC):
    """Base class of all robmpc controllers (see the module docstring for the fallback).

    Subclasses set ``self.nx``, ``self.nu``, ``self.horizon``, ``self.options`` and
    ``self.K`` (tube feedback, ``(nu, nx)`` or None) and implement :meth:`_solve` and
    :meth:`_terminal_step`.
    """

    nx: int
    nu: int
    horizon: int
    options: ControllerOptions
    K: FloatArray | None

    def __init__(self, options: ControllerOptions) -> None:
        self.options = options
        self._last_plan: Plan | None = None
        self.n_steps = 0
        self.n_fallbacks = 0
        self.n_failures_in_a_row = 0
        self._failure_warned = False

    # -- to implement -------------------------------------------------------------------------
    @abstractmethod
    def _solve(
        self, x: FloatArray, state_reference: Any, input_reference: Any
    ) -> _Outcome:  # pragma: no cover - abstract
        """Solve for measured state ``x``; return the status and the plan."""

    @abstractmethod
    def _terminal_step(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Terminal law and nominal successor: ``(v, z_next)`` at nominal state ``z``."""

    # -- shared machinery ---------------------------------------------------------------------
    def tube_input(self, x: FloatArray, z0: FloatArray, v0: FloatArray) -> FloatArray:
        """Tube law ``u = v0 - K (x - z0)`` (``u = v0`` without a tube gain)."""
        if self.K is None:
            return np.array(v0, dtype=float)
        return np.asarray(v0 - self.K @ (x - z0), dtype=float)

    def shift_plan(self, plan: Plan) -> Plan:
        """Shifted plan ``(z_1..z_N, z_{N+1})``, ``(v_1..v_{N-1}, v_N)`` with the terminal law."""
        zN = plan.states[-1]
        vN, zN1 = self._terminal_step(zN)
        states = np.vstack([plan.states[1:], zN1[None, :]])
        inputs = np.vstack([plan.inputs[1:], vN[None, :]])
        return Plan(states, inputs, None, {}, plan.shifted + 1)

    def _fallback(self, x: FloatArray) -> tuple[FloatArray, Plan | None, str]:
        if self._last_plan is not None:
            plan = self.shift_plan(self._last_plan)
            return self.tube_input(x, plan.states[0], plan.inputs[0]), plan, "shifted_plan"
        v, _ = self._terminal_step(x)
        return np.asarray(v, dtype=float), None, "terminal_law"

    def _input_rows(self) -> tuple[FloatArray, FloatArray] | None:
        """Rows ``(G, g)`` of the input set ``U = {u : G u <= g}`` (None: no input set).

        The default reads the untightened rows of ``self.ocp`` (every OCP keeps ``G, g``
        and puts the tube margins apart); controllers whose ``U`` lives elsewhere override it.
        """
        ocp = getattr(self, "ocp", None)
        G, g = getattr(ocp, "G", None), getattr(ocp, "g", None)
        if G is None or g is None:
            return None
        return np.asarray(G, dtype=float), np.asarray(g, dtype=float)

    @property
    def input_projection(self) -> InputProjection:
        """The Euclidean projection onto ``U`` that every applied input goes through."""
        rows = self._input_rows()
        cached = self.__dict__.get("_input_projection")
        if cached is None or not cached.has_rows(rows):
            cached = InputProjection(self.nu, rows)
            self.__dict__["_input_projection"] = cached
        return cached

    def project_input(self, u: FloatArray) -> FloatArray:
        """Euclidean projection of ``u`` onto the input set ``U`` (:class:`InputProjection`)."""
        return self.input_projection(np.asarray(u, dtype=float))

    def step(
        self,
        x: ArrayLike,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """Solve for the measured state ``x`` and return the input to apply.

        Parameters
        ----------
        x : (nx,) array_like
            Measured (or estimated) state.
        state_reference : (nx,) or (N+1, nx) array_like, optional
            Reference over the horizon for this step (None: the OCP's).
        input_reference : (nu,) or (N, nu) array_like, optional

        Returns
        -------
        ControlStep
        """
        t0 = time.perf_counter()
        xv = as_vector("x", x, self.nx)
        try:
            out = self._solve(xv, state_reference, input_reference)
        except (BackendError, ModelError) as exc:
            # a solver exception, or the model failing (NaN, overflow) somewhere along the
            # prediction: a numerical failure of this step, handled like any other
            out = _Outcome(Status.NUMERICAL_ERROR, None, float("nan"), {"error": str(exc)})
        self.n_steps += 1
        info = dict(out.info)
        if out.status.is_success and out.plan is not None:
            plan: Plan | None = out.plan
            assert plan is not None
            u = self.tube_input(xv, plan.states[0], plan.inputs[0])
            self._last_plan = plan
            self.n_failures_in_a_row = 0
            fallback = False
            info["softening"] = plan.softening
        else:
            if self.options.on_failure == "raise":
                msg = (
                    f"{type(self).__name__}: the solve at x = {np.array2string(xv, precision=4)} "
                    f"ended with status {out.status.value}"
                    + (f" ({info['error']})" if "error" in info else "")
                    + "; pass on_failure='fallback' to apply the shifted previous plan instead"
                )
                if out.status.is_infeasible:
                    raise InfeasibleError(msg, out.status)
                raise SolveError(msg, out.status)
            u, plan, kind = self._fallback(xv)
            if plan is not None:
                self._last_plan = plan
            self.n_fallbacks += 1
            self.n_failures_in_a_row += 1
            fallback = True
            info["fallback"] = kind
            self._monitor_failure(out.status, info)
        u, projected = self._apply_input_set(u, info)
        wall = time.perf_counter() - t0
        return ControlStep(
            u=u,
            plan=plan,
            status=out.status,
            solve_time=out.solve_time,
            wall_time=wall,
            fallback=fallback,
            info=info,
            projected=projected,
        )

    def _apply_input_set(self, u: FloatArray, info: dict[str, Any]) -> tuple[FloatArray, bool]:
        r"""``proj_U(u)`` and whether the projection moved ``u`` by more than solver accuracy.

        Every applied input is projected: the solved plan's ``v_0`` can lie outside ``U`` by
        the solver's tolerance, the tube law ``v_0 - K (x - z_0)`` of a shifted plan can lie
        far outside it when ``x - z_0`` has left the tube, and the terminal law is not
        constrained at all. The step counts as *projected* when ``u`` violated a row of ``U``
        by more than :data:`robmpc.solution.CONSTRAINT_TOL` (the tolerance under which
        :meth:`robmpc.Trajectory.violations` counts nothing); ``info["projection_distance"]``
        is :math:`\|u - \operatorname{proj}_U(u)\|_2` in either case.
        """
        proj = self.input_projection
        excess = proj.violation(u)
        if excess == 0.0:
            return u, False
        pu = proj(u)
        info["projection_distance"] = float(np.linalg.norm(pu - u))
        return pu, bool(excess > CONSTRAINT_TOL)

    def _monitor_failure(self, status: Status, info: dict[str, Any]) -> None:
        """Warn once (:class:`robmpc.exceptions.SolverFailureWarning`) when solves keep failing.

        A fallback keeps the loop running, so repeated failures are otherwise silent; the
        warning is issued when :attr:`n_fallbacks` reaches :data:`FAILURE_WARNING_AFTER` and
        then never again for this controller.
        """
        if self._failure_warned or self.n_fallbacks < FAILURE_WARNING_AFTER:
            return
        self._failure_warned = True
        opts = self.options
        name = getattr(getattr(self, "solver", None), "name", opts.solver)
        if status.is_infeasible:
            cause = (
                "the problem is infeasible at the measured states (outside the controller's "
                "feasible region, or a disturbance larger than the design's); a longer "
                "horizon or softened state constraints (soft_state=) enlarge the region"
            )
        else:
            cause = (
                "the solver does not reach its tolerance on this problem; pass another "
                "solver= (clarabel, the default for sparse problems), a looser preset= "
                "('low'), or a larger max_iter="
            )
        detail = f" ({info['error']})" if "error" in info else ""
        warnings.warn(
            f"{type(self).__name__}: {self.n_fallbacks} of {self.n_steps} solves failed and "
            f"fell back; solver {name!r} (preset {opts.preset or 'default'!r}) last "
            f"ended with status {status.value}{detail}: {cause}. This warning is shown once "
            "per controller.",
            SolverFailureWarning,
            stacklevel=3,
        )

    def __call__(self, x: ArrayLike) -> FloatArray:
        """The input ``step(x).u`` (so a controller is a feedback law ``u = kappa(x)``)."""
        return self.step(x).u

    def reset(self) -> None:
        """Forget the previous plan and counters (start of a new closed-loop run)."""
        self._last_plan = None
        self.n_steps = 0
        self.n_fallbacks = 0
        self.n_failures_in_a_row = 0

    @property
    def last_plan(self) -> Plan | None:
        """The plan of the previous step (solved or shifted)."""
        return self._last_plan

    def with_options(self, **changes: Any) -> Controller:
        """A new controller like this one with some :class:`ControllerOptions` changed.

        The offline design (tube, tightening, terminal set, metric) is shared, the solvers are
        set up again with the new options, and the copy starts without a previous plan.

        Parameters
        ----------
        **changes
            :class:`ControllerOptions` fields, e.g. ``solver="daqp"``, ``preset="high"``,
            ``max_iter=20000``, ``on_failure="raise"``.

        Returns
        -------
        Controller
            Of the same class as ``self``.

        Raises
        ------
        OptionError
            A name that is not a :class:`ControllerOptions` field, or a bad value.
        """
        names = set(ControllerOptions.__dataclass_fields__)
        bad = sorted(set(changes) - names)
        if bad:
            raise OptionError(f"with_options: unknown option(s) {bad}; valid: {sorted(names)}")
        if "solver_options" in changes and changes["solver_options"] is not None:
            changes["solver_options"] = dict(changes["solver_options"])
        options = replace(self.options, **changes)
        new = copy.copy(self)
        new.options = options
        new._rebuild_solvers()
        new.reset()
        return new

    def _rebuild_solvers(self) -> None:
        """Set up this controller's solver(s) again from :attr:`options` (for
        :meth:`with_options`)."""
        raise OptionError(f"{type(self).__name__} does not support with_options")
