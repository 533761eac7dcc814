"""Closed-loop simulation and Monte Carlo.

:func:`simulate` runs ``x_{t+1} = plant.step(x_t, u_t, w_t)`` with ``u_t`` from a controller
for ``T`` steps and returns a :class:`Trajectory`. :func:`monte_carlo` repeats that over many
disturbance sequences and initial states and returns arrays ``(runs, T+1, nx)`` etc. All
disturbances of a Monte Carlo study are drawn up front from one ``numpy.random.Generator``
(one vectorized call), so results do not depend on how runs are distributed over workers; runs
can go to any ``concurrent.futures`` executor (in chunks, one controller per chunk).

Public names
------------
:func:`simulate`
    One closed loop of ``T`` steps from ``x0`` with a controller or a feedback law
    ``u = law(x)``, a disturbance sampler or sequence and optional references.
:class:`Trajectory`
    Its result: states, inputs, disturbances, statuses, times, fallbacks, softening and
    nominal states per step, with ``violations``, ``closed_loop_cost``, ``to_pandas`` and
    ``plot``.
:func:`monte_carlo`
    The closed loop over many disturbance sequences and initial states, serially, on an
    executor, or (``vectorized=True``) as one batched plant step per time step for a
    feedback law.
:class:`MonteCarloResult`
    Its result: the same quantities as arrays ``(runs, T, ...)``, with
    ``recursively_feasible``, ``violations`` and ``trajectory(i)``.
:class:`Violations`
    Constraint violations ``max_j (H_j z - h_j)_+`` per step, with counts above ``tol``
    (``n_state``, ``n_input``, ``count``) and maxima.
"""

from __future__ import annotations

import itertools
import time
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.disturbances import as_disturbance
from robmpc.exceptions import DimensionError, OptionError, ValidationError
from robmpc.ocp import constraint_rows
from robmpc.sets import Polytope
from robmpc.solution import CONSTRAINT_TOL
from robmpc.status import Status

__all__ = ["MonteCarloResult", "Trajectory", "Violations", "monte_carlo", "simulate"]

FloatArray = NDArray[np.float64]


def _violation(H: FloatArray, h: FloatArray, Z: FloatArray) -> FloatArray:
    """``max_j (H_j z - h_j)_+`` along the last axis of ``Z`` (``...``-shaped result)."""
    if H.shape[0] == 0:
        return np.zeros(Z.shape[:-1])
    return np.asarray(np.maximum(np.max(Z @ H.T - h, axis=-1), 0.0), dtype=float)


@dataclass(frozen=True, eq=False)
class Violations:
    """Constraint violations ``max_j (H_j z - h_j)_+`` per time step (0 = satisfied).

    Attributes
    ----------
    state : ndarray (T+1,) or (runs, T+1), or None
    input : ndarray (T,) or (runs, T), or None
    tol : float
        Violations ``<= tol`` are not counted (default of the callers:
        :data:`robmpc.solution.CONSTRAINT_TOL`).
    """

    state: FloatArray | None
    input: FloatArray | None
    tol: float

    @property
    def n_state(self) -> int:
        """Number of time steps (over all runs) with a state violation above ``tol``."""
        return 0 if self.state is None else int(np.sum(self.state > self.tol))

    @property
    def n_input(self) -> int:
        """Number of time steps with an input violation above ``tol``."""
        return 0 if self.input is None else int(np.sum(self.input > self.tol))

    @property
    def count(self) -> int:
        """``n_state + n_input``."""
        return self.n_state + self.n_input

    @property
    def max_state(self) -> float:
        return 0.0 if self.state is None or not self.state.size else float(np.max(self.state))

    @property
    def max_input(self) -> float:
        return 0.0 if self.input is None or not self.input.size else float(np.max(self.input))


def _violations(
    states: FloatArray, inputs: FloatArray, state_set: Any, input_set: Any, tol: float
) -> Violations:
    sv = iv = None
    if state_set is not None:
        H, h = constraint_rows("state_set", state_set, states.shape[-1])
        sv = _violation(H, h, states)
    if input_set is not None:
        G, g = constraint_rows("input_set", input_set, inputs.shape[-1])
        iv = _violation(G, g, inputs)
    return Violations(sv, iv, float(tol))


@dataclass(eq=False)
class Trajectory:
    """Closed-loop trajectory.

    Attributes
    ----------
    states : (T+1, nx) ndarray
    inputs : (T, nu) ndarray
    disturbances : (T, nw) ndarray
    statuses : list of Status
        Solver status at each step.
    solve_times, wall_times : (T,) ndarray
        Solver time and whole-step wall time of the controller (s).
    fallbacks : (T,) bool ndarray
    softening : (T,) ndarray
        Slack used at each step (0 for hard constraints).
    nominal_states : (T, nx) ndarray
        First nominal state ``z_0`` of each plan (``x`` for nominal MPC; NaN without a plan).
    plans : list or None
        The plans (only with ``keep_plans=True``).
    cost : QuadraticCost or None
        The controller's cost (default weights of :meth:`closed_loop_cost`).
    dt : float or None
    projected : (T,) bool ndarray or None
        Steps whose input the controller projected onto its input set by more than solver
        accuracy (``ControlStep.projected``); None for a plain feedback law.
    """

    states: FloatArray
    inputs: FloatArray
    disturbances: FloatArray
    statuses: list[Status]
    solve_times: FloatArray
    wall_times: FloatArray
    fallbacks: NDArray[np.bool_]
    softening: FloatArray
    nominal_states: FloatArray
    plans: list[Any] | None = None
    cost: Any = None
    dt: float | None = None
    info: dict[str, Any] = field(default_factory=dict)
    projected: NDArray[np.bool_] | None = None

    @property
    def steps(self) -> int:
        """Number of steps ``T``."""
        return int(self.inputs.shape[0])

    @property
    def time(self) -> FloatArray:
        """Time of each state sample (``k * dt``, or ``k`` without ``dt``)."""
        return np.arange(self.steps + 1, dtype=float) * (1.0 if self.dt is None else float(self.dt))

    @property
    def n_fallbacks(self) -> int:
        return int(np.sum(self.fallbacks))

    @property
    def all_feasible(self) -> bool:
        """True when every step's solve succeeded (recursive feasibility observed)."""
        return all(s.is_success for s in self.statuses)

    def violations(
        self, state_set: Any = None, input_set: Any = None, tol: float = CONSTRAINT_TOL
    ) -> Violations:
        """Violations of ``state_set`` (by ``states``) and ``input_set`` (by ``inputs``).

        A step counts when a constraint is exceeded by more than ``tol`` (default
        :data:`robmpc.solution.CONSTRAINT_TOL`, 1e-6, the solvers' default tolerance: smaller
        excesses are solver accuracy).
        """
        return _violations(self.states, self.inputs, state_set, input_set, tol)

    def closed_loop_cost(self, Q: ArrayLike | None = None, R: ArrayLike | None = None) -> float:
        """``sum_t x_t^T Q x_t + u_t^T R u_t`` over the ``T`` steps (default: the controller's)."""
        if Q is None or R is None:
            if self.cost is None:
                raise ValidationError("no cost weights known; pass Q and R")
            Q = self.cost.Q if Q is None else Q
            R = self.cost.R if R is None else R
        Qm = np.asarray(Q, dtype=float)
        Rm = np.asarray(R, dtype=float)
        X = self.states[:-1]
        U = self.inputs
        return float(np.einsum("ti,ij,tj->", X, Qm, X) + np.einsum("ti,ij,tj->", U, Rm, U))

    def to_pandas(self) -> Any:
        """One row per step: time, x*, u*, w*, status, solve/wall time, fallback, softening."""
        import pandas as pd

        T = self.steps
        data: dict[str, Any] = {"time": self.time[:T]}
        for i in range(self.states.shape[1]):
            data[f"x{i}"] = self.states[:T, i]
        for i in range(self.inputs.shape[1]):
            data[f"u{i}"] = self.inputs[:, i]
        for i in range(self.disturbances.shape[1]):
            data[f"w{i}"] = self.disturbances[:, i]
        data["status"] = [s.value for s in self.statuses]
        data["solve_time"] = self.solve_times
        data["wall_time"] = self.wall_times
        data["fallback"] = self.fallbacks
        data["softening"] = self.softening
        return pd.DataFrame(data)

    def plot(self, axes: Any = None, state_set: Any = None, **kwargs: Any) -> Any:
        """States and inputs over time (two axes); returns the axes array.

        With ``state_set`` given, a 2-D state has its phase plot drawn on a third axis with
        the set.
        """
        import matplotlib.pyplot as plt

        nplots = 3 if state_set is not None and self.states.shape[1] == 2 else 2
        if axes is None:
            _, axes = plt.subplots(1, nplots, figsize=(4.5 * nplots, 3.5))
        t = self.time
        for i in range(self.states.shape[1]):
            axes[0].plot(t, self.states[:, i], label=f"x{i}", **kwargs)
        axes[0].set_xlabel("time")
        axes[0].legend()
        for i in range(self.inputs.shape[1]):
            axes[1].step(t[:-1], self.inputs[:, i], where="post", label=f"u{i}", **kwargs)
        axes[1].set_xlabel("time")
        axes[1].legend()
        if nplots == 3:
            if hasattr(state_set, "H") and hasattr(state_set, "h"):
                # clip (possibly unbounded) sets to a box around the trajectory
                lo, hi = self.states.min(axis=0), self.states.max(axis=0)
                pad = 0.5 * (hi - lo) + 1.0
                I = np.eye(2)
                clipped = Polytope(
                    np.vstack([state_set.H, I, -I]),
                    np.concatenate([state_set.h, hi + pad, -(lo - pad)]),
                )
                clipped.plot(ax=axes[2], alpha=0.2)
            elif hasattr(state_set, "plot"):
                state_set.plot(ax=axes[2], alpha=0.2)
            axes[2].plot(self.states[:, 0], self.states[:, 1], "o-", ms=3)
            axes[2].set_xlabel("x0")
            axes[2].set_ylabel("x1")
        return axes


def _reference_window(ref: Any, t: int, rows: int) -> Any:
    """The reference for step ``t``: None, a constant, ``ref(t)`` or a window of an array."""
    if ref is None:
        return None
    if callable(ref):
        return ref(t)
    arr = np.asarray(ref, dtype=float)
    if arr.ndim <= 1:
        return arr
    if arr.shape[0] < t + rows:
        # hold the last value beyond the end of the given reference
        pad = np.repeat(arr[-1:], t + rows - arr.shape[0], axis=0)
        arr = np.vstack([arr, pad])
    return arr[t : t + rows]


def _count(name: str, value: Any) -> int:
    """``value`` as a nonnegative int (bools, floats with a fraction and strings rejected)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        ok = isinstance(value, (float, np.floating)) and float(value).is_integer()
        if not ok:
            raise ValidationError(f"{name} must be a nonnegative integer, got {value!r}")
    n = int(value)
    if n < 0:
        raise ValidationError(f"{name} must be a nonnegative integer, got {value!r}")
    return n


def _plant_dims(plant: Any) -> tuple[int, int]:
    """``(nx, nu)`` of a plant model; a clear error for objects that are not models."""
    if not (hasattr(plant, "nx") and hasattr(plant, "nu") and hasattr(plant, "step")):
        raise ValidationError(
            "plant must be a robmpc model with nx, nu and step(x, u, w) (robmpc.LinearModel, "
            f"robmpc.NonlinearModel, ...), got {type(plant).__name__}"
        )
    return int(plant.nx), int(plant.nu)


def simulate(
    plant: Any,
    controller: Any,
    x0: ArrayLike,
    steps: int,
    disturbance: Any = None,
    rng: np.random.Generator | None = None,
    *,
    state_reference: Any = None,
    input_reference: Any = None,
    reset: bool = True,
    keep_plans: bool = False,
) -> Trajectory:
    """Simulate the closed loop ``x+ = plant.step(x, u, w)``, ``u = controller.step(x).u``.

    Parameters
    ----------
    plant : model
        Anything with ``nx``, ``nu`` (``nw``) and ``step(x, u, w)`` (:class:`robmpc.LinearModel`,
        :class:`robmpc.NonlinearModel`).
    controller : Controller or callable
        A robmpc controller (``step(x, state_reference=..., input_reference=...)``) or a
        feedback law ``u = controller(x)``.
    x0 : (nx,) array_like
    steps : int
        Number of steps ``T``.
    disturbance : sampler, (T, nw) array or None
        :class:`UniformDisturbance`, :class:`VertexDisturbance`, :class:`ZeroDisturbance`,
        a fixed array, or None (zero).
    rng : numpy.random.Generator, optional
        For the disturbance sampler.
    state_reference, input_reference : optional
        References for the controller: a constant vector, a callable ``t -> (N+1, nx)``, or a
        long array ``(T+N+1, nx)`` of which step ``t`` gets rows ``t..t+N`` (the last row is
        held beyond its end).
    reset : bool
        Call ``controller.reset()`` first (forget the previous plan).
    keep_plans : bool
        Store every plan in ``Trajectory.plans``.
    """
    T = _count("steps", steps)
    nx, nu = _plant_dims(plant)
    nw = int(getattr(plant, "nw", nx))
    x = as_vector("x0", x0, nx)
    sampler = as_disturbance(disturbance, nw)
    Wseq = sampler.sample(rng, (T,)) if T else np.zeros((0, nw))
    is_ctrl = hasattr(controller, "step") and hasattr(controller, "reset")
    if not is_ctrl and not callable(controller):
        raise OptionError("controller must be a robmpc controller or a callable x -> u")
    if is_ctrl and reset:
        controller.reset()
    N = int(getattr(controller, "horizon", 0))
    X = np.empty((T + 1, nx))
    U = np.empty((T, nu))
    Z0 = np.full((T, nx), np.nan)
    st: list[Status] = []
    ts = np.full(T, np.nan)
    tw = np.full(T, np.nan)
    fb = np.zeros(T, dtype=bool)
    proj = np.zeros(T, dtype=bool)
    soft = np.zeros(T)
    plans: list[Any] | None = [] if keep_plans else None
    X[0] = x
    for t in range(T):
        if is_ctrl:
            kw = {}
            xr = _reference_window(state_reference, t, N + 1)
            ur = _reference_window(input_reference, t, N)
            if xr is not None:
                kw["state_reference"] = xr
            if ur is not None:
                kw["input_reference"] = ur
            res = controller.step(x, **kw)
            u = res.u
            st.append(res.status)
            ts[t] = res.solve_time
            tw[t] = res.wall_time
            fb[t] = res.fallback
            proj[t] = bool(getattr(res, "projected", False))
            soft[t] = res.softening
            if res.plan is not None:
                Z0[t] = res.plan.states[0]
            if plans is not None:
                plans.append(res.plan)
        else:
            t0 = time.perf_counter()
            u = np.asarray(controller(x), dtype=float).reshape(nu)
            tw[t] = time.perf_counter() - t0
            st.append(Status.OPTIMAL)
        U[t] = u
        x = np.asarray(plant.step(x, u, Wseq[t]), dtype=float).reshape(nx)
        X[t + 1] = x
    cost = getattr(getattr(controller, "ocp", None), "cost", None)
    return Trajectory(
        states=X,
        inputs=U,
        disturbances=Wseq,
        statuses=st,
        solve_times=ts,
        wall_times=tw,
        fallbacks=fb,
        softening=soft,
        nominal_states=Z0,
        plans=plans,
        cost=cost,
        dt=getattr(plant, "dt", None),
        projected=proj if is_ctrl else None,
    )


@dataclass(eq=False)
class MonteCarloResult:
    """Arrays over runs.

    Attributes
    ----------
    states : (runs, T+1, nx)
    inputs : (runs, T, nu)
    disturbances : (runs, T, nw)
    statuses : (runs, T) ndarray of str (``Status`` values)
    success : (runs, T) bool
        Solve succeeded.
    fallbacks : (runs, T) bool
    solve_times, wall_times, softening : (runs, T)
    nominal_states : (runs, T, nx)
    wall_time : float
        Total wall time of the study (s).
    """

    states: FloatArray
    inputs: FloatArray
    disturbances: FloatArray
    statuses: NDArray[Any]
    success: NDArray[np.bool_]
    fallbacks: NDArray[np.bool_]
    solve_times: FloatArray
    wall_times: FloatArray
    softening: FloatArray
    nominal_states: FloatArray
    wall_time: float = float("nan")

    @property
    def runs(self) -> int:
        return int(self.states.shape[0])

    @property
    def recursively_feasible(self) -> NDArray[np.bool_]:
        """Per run: every solve succeeded, shape (runs,)."""
        return np.asarray(np.all(self.success, axis=1))

    def violations(
        self, state_set: Any = None, input_set: Any = None, tol: float = CONSTRAINT_TOL
    ) -> Violations:
        """Violations with arrays ``(runs, T+1)`` / ``(runs, T)`` (``tol`` as for
        :meth:`Trajectory.violations`)."""
        return _violations(self.states, self.inputs, state_set, input_set, tol)

    def trajectory(self, i: int) -> Trajectory:
        """Run ``i`` as a :class:`Trajectory`."""
        return Trajectory(
            states=self.states[i],
            inputs=self.inputs[i],
            disturbances=self.disturbances[i],
            statuses=[Status(s) for s in self.statuses[i]],
            solve_times=self.solve_times[i],
            wall_times=self.wall_times[i],
            fallbacks=self.fallbacks[i],
            softening=self.softening[i],
            nominal_states=self.nominal_states[i],
        )


def _run_chunk(
    plant: Any,
    controller: Any,
    x0s: FloatArray,
    W: FloatArray,
    state_reference: Any,
    input_reference: Any,
    factory: bool = False,
) -> list[Trajectory]:
    ctrl = controller() if factory else controller
    out = []
    for i in range(x0s.shape[0]):
        out.append(
            simulate(
                plant,
                ctrl,
                x0s[i],
                W.shape[1],
                W[i],
                state_reference=state_reference,
                input_reference=input_reference,
                reset=True,
            )
        )
    return out


def monte_carlo(
    plant: Any,
    controller: Any,
    x0: ArrayLike,
    steps: int,
    *,
    runs: int | None = None,
    disturbance: Any = None,
    rng: np.random.Generator | None = None,
    executor: Executor | None = None,
    chunks: int | None = None,
    state_reference: Any = None,
    input_reference: Any = None,
    vectorized: bool = False,
) -> MonteCarloResult:
    """Closed-loop Monte Carlo over disturbance sequences and initial states.

    Parameters
    ----------
    plant : model
    controller : Controller, feedback law, or (with an executor) a factory
        Without an executor: a controller instance (reused, reset before each run) or a
        feedback law ``u = controller(x)``. With an ``executor``: a zero-argument factory
        returning a controller (picklable for process pools), so that each chunk builds its
        own controller and solver.
    x0 : (nx,) or (runs, nx) array_like
        One initial state for all runs, or one per run.
    steps : int
        ``T``.
    runs : int, optional
        Number of runs (default: ``len(x0)`` for 2-D ``x0``, else 1).
    disturbance : sampler, (T, nw) array or None
        All ``(runs, T, nw)`` disturbances are drawn at once from ``rng`` before any run.
    rng : numpy.random.Generator, optional
    executor : concurrent.futures.Executor, optional
        Runs are split into ``chunks`` (default: 4 per worker or 8) submitted to it.
    state_reference, input_reference : optional
        As in :func:`simulate`.
    vectorized : bool
        For a feedback law ``controller(X) -> U`` that accepts a batch ``X (runs, nx)``
        (LQR, explicit MPC, ...) and a plant whose ``step`` is batched
        (:class:`robmpc.LinearModel`): all runs advance together, one call per time step.
    """
    t_start = time.perf_counter()
    T = _count("steps", steps)
    if runs is not None and _count("runs", runs) < 1:
        raise ValidationError(f"runs must be >= 1, got {runs!r}")
    if chunks is not None and _count("chunks", chunks) < 1:
        raise ValidationError(f"chunks must be >= 1 (or None for the default), got {chunks!r}")
    nx, _ = _plant_dims(plant)
    nw = int(getattr(plant, "nw", nx))
    X0 = np.asarray(x0, dtype=float)
    if X0.ndim == 1:
        X0 = as_vector("x0", X0, nx)
        R = 1 if runs is None else int(runs)
        X0s = np.tile(X0, (R, 1))
    else:
        X0s = as_matrix("x0", X0, (None, nx))
        R = X0s.shape[0]
        if runs is not None and int(runs) != R:
            raise DimensionError(f"x0 has {R} rows but runs = {runs}")
    if R < 1:
        raise ValidationError(f"runs must be >= 1, got {R}")
    sampler = as_disturbance(disturbance, nw)
    W = sampler.sample(rng, (R, T))
    if vectorized:
        if hasattr(controller, "step") or not callable(controller):
            raise OptionError(
                "vectorized=True needs a batched feedback law controller(X) -> U; robmpc "
                "controllers solve one QP per state (use an executor to parallelize them)"
            )
        return _vectorized(plant, controller, X0s, W, t_start)
    if executor is None:
        trajs = _run_chunk(plant, controller, X0s, W, state_reference, input_reference)
    else:
        if hasattr(controller, "step"):
            raise OptionError(
                "with an executor pass a controller factory (a callable returning a new "
                "controller), not a controller instance: solver objects cannot be shared"
            )
        n_chunks = chunks or min(R, 4 * int(getattr(executor, "_max_workers", 2) or 2))
        bounds = np.linspace(0, R, n_chunks + 1).astype(int)
        futures = [
            executor.submit(
                _run_chunk,
                plant,
                controller,
                X0s[a:b],
                W[a:b],
                state_reference,
                input_reference,
                True,
            )
            for a, b in itertools.pairwise(bounds)
            if b > a
        ]
        trajs = [tr for fut in futures for tr in fut.result()]
    return MonteCarloResult(
        states=np.stack([t.states for t in trajs]),
        inputs=np.stack([t.inputs for t in trajs]),
        disturbances=np.stack([t.disturbances for t in trajs]),
        statuses=np.array([[s.value for s in t.statuses] for t in trajs], dtype=object),
        success=np.array([[s.is_success for s in t.statuses] for t in trajs], dtype=bool),
        fallbacks=np.stack([t.fallbacks for t in trajs]),
        solve_times=np.stack([t.solve_times for t in trajs]),
        wall_times=np.stack([t.wall_times for t in trajs]),
        softening=np.stack([t.softening for t in trajs]),
        nominal_states=np.stack([t.nominal_states for t in trajs]),
        wall_time=time.perf_counter() - t_start,
    )


def _vectorized(
    plant: Any, law: Any, X0s: FloatArray, W: FloatArray, t_start: float
) -> MonteCarloResult:
    R, T, _ = W.shape
    nx, nu = int(plant.nx), int(plant.nu)
    X = np.empty((R, T + 1, nx))
    U = np.empty((R, T, nu))
    tw = np.empty((R, T))
    X[:, 0] = X0s
    for t in range(T):
        t0 = time.perf_counter()
        u = np.asarray(law(X[:, t]), dtype=float).reshape(R, nu)
        tw[:, t] = (time.perf_counter() - t0) / R
        U[:, t] = u
        X[:, t + 1] = np.asarray(plant.step(X[:, t], u, W[:, t]), dtype=float).reshape(R, nx)
    ok = np.ones((R, T), dtype=bool)
    return MonteCarloResult(
        states=X,
        inputs=U,
        disturbances=W,
        statuses=np.full((R, T), Status.OPTIMAL.value, dtype=object),
        success=ok,
        fallbacks=~ok,
        solve_times=np.full((R, T), np.nan),
        wall_times=tw,
        softening=np.zeros((R, T)),
        nominal_states=np.full((R, T, nx), np.nan),
        wall_time=time.perf_counter() - t_start,
    )
