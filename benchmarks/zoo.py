"""Every controller family on every zoo plant: build time, step time, fallbacks, violations.

The plants come from :func:`robmpc.systems.catalog` when the library has it (otherwise from
the example factories of :mod:`robmpc.systems` plus the two DC-motor plants of
:func:`local_plants`). :func:`controllers_for` maps one plant to the controllers that apply to
it, built as a new user writes them (default solver and settings); ``tests/test_zoo.py`` uses
the same two functions, so the test and this table see the same problems.

One table row per plant and controller:

* ``build``: construction time (offline tube, terminal set, metric, first transcription); a
  construction that raises prints the error class instead of a time;
* ``step med``: median wall time per closed-loop step;
* ``fallbacks`` / ``violations``: steps that fell back to the shifted plan or the terminal law,
  and steps with a state or input violation (``Trajectory.violations``), over the runs from
  the plant's listed initial states (first step must be a successful solve) under vertex and
  uniform disturbances (nominal controllers: disturbance-free, from the same starts);
* ``gap``: for converged SQP, the relative cost gap ``(J_sqp - J_ipopt) / max(1, |J_ipopt|)``
  of the first problem from each start against CasADi + IPOPT on the same discretized OCP
  (same RK4 steps, cost, bounds and terminal weight, no terminal set) started cold (states
  held at ``x0``, inputs at the reference); ``no casadi`` when the plant's right-hand side
  does not evaluate on CasADi symbols (``n/a`` for the other controllers).

A second table compares the CSTR in physical units with the scaled CSTR of
:mod:`robmpc.systems` on the same closed loop: SQP iterations per step (median and max)
and the per-step median time, with the ratio physical / scaled.

Run: ``.venv/bin/python -m benchmarks.zoo [--quick] [--plants a,b] [--controllers x,y]``
"""

from __future__ import annotations

import argparse
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

import robmpc
from robmpc import (
    MPC,
    OCP,
    AdaptiveSLMPC,
    AdaptiveTubeMPC,
    ConstraintTighteningMPC,
    ContractionTubeMPC,
    LinearModel,
    LinearParameterAffineModel,
    LipschitzTubeMPC,
    QuadraticCost,
    RobustSLMPC,
    SQPSettings,
    SuccessiveLinearizationMPC,
    TubeMPC,
)
from robmpc.systems import ExampleSystem, box_constraints

REGION_FRACTION = 0.1

# -- the plants ---------------------------------------------------------------------------------


def _example(
    name: str,
    model: Any,
    x_lb: Any,
    x_ub: Any,
    u_lb: Any,
    u_ub: Any,
    w_bound: Any,
    Q: Any,
    R: Any,
    horizon: int,
    x0: Any,
    description: str,
    reference: str,
    starts: dict[str, Any],
) -> ExampleSystem:
    """An :class:`ExampleSystem` from box bounds (the public dataclass, no private helper)."""
    xl, xu = np.asarray(x_lb, float), np.asarray(x_ub, float)
    ul, uu = np.asarray(u_lb, float), np.asarray(u_ub, float)
    wb = np.broadcast_to(np.asarray(w_bound, float), (model.nw,)).copy()
    return ExampleSystem(
        name=name,
        model=model,
        state_constraints=box_constraints(xl, xu),
        input_constraints=box_constraints(ul, uu),
        disturbance_constraints=box_constraints(-wb, wb),
        x_lb=xl,
        x_ub=xu,
        u_lb=ul,
        u_ub=uu,
        w_bound=wb,
        Q=np.asarray(Q, float),
        R=np.asarray(R, float),
        horizon=horizon,
        x0=np.asarray(x0, float),
        x_ref=np.zeros(model.nx),
        u_ref=np.zeros(model.nu),
        description=description,
        reference=reference,
        extra={"initial_states": {k: np.asarray(v, float) for k, v in starts.items()}},
    )


def dc_motor(*, load_disturbance: bool = False) -> ExampleSystem:
    """DC motor position control, nx = 3 (angle, speed, current), voltage input, ZOH 0.05 s.

    Parameters of the CTMS speed example (Messner & Tilbury, *Control Tutorials for MATLAB and
    Simulink*, "DC Motor Speed: System Modeling": J = 0.01, b = 0.1, K = 0.01, R = 1, L = 0.5)
    with the angle added as a state. ``load_disturbance=False``: an additive disturbance on
    every state (E = I, |w_i| <= 1e-3); ``True``: a load torque on the speed equation only,
    E of shape (3, 1) (the ZOH integral of the torque column), |w| <= 1e-3.
    """
    J, b, K, R, L = 0.01, 0.1, 0.01, 1.0, 0.5
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -b / J, K / J], [0.0, -K / L, -R / L]])
    Bc = np.array([[0.0], [0.0], [1.0 / L]])
    dt = 0.05
    if load_disturbance:
        model = LinearModel.from_continuous(Ac, Bc, dt, Ec=np.array([[0.0], [1.0 / J], [0.0]]))
        name = "dc_motor_load"
    else:
        zoh = LinearModel.from_continuous(Ac, Bc, dt)
        model = LinearModel(zoh.A, zoh.B, dt=dt)
        name = "dc_motor"
    return _example(
        name,
        model,
        [-np.pi, -10.0, -5.0],
        [np.pi, 10.0, 5.0],
        [-12.0],
        [12.0],
        1e-3,
        np.diag([10.0, 0.1, 0.1]),
        [[0.01]],
        20,
        [1.0, 0.0, 0.0],
        "DC motor angle/speed/current, voltage input |V| <= 12, ZOH dt = 0.05 s",
        "B. Messner, D. Tilbury, Control Tutorials for MATLAB and Simulink (CTMS), DC motor",
        {"near": [0.2, 0.0, 0.0], "far": [2.5, 0.0, 0.0], "cold": [-2.0, 1.0, 0.5]},
    )


def local_plants() -> list[ExampleSystem]:
    """The plants of :mod:`robmpc.systems` (before the catalogue) plus the two DC motors."""
    from robmpc.systems import cartpole, cstr, double_integrator, oscillating_masses

    reactor = cstr(T_bounds=(300.0, 351.0), w_bound=2e-3)
    reactor.extra["region"] = (np.array([-0.5, -0.5]), np.array([0.5, 0.1]))
    reactor.extra["initial_states"] = {
        "near": reactor.to_scaled_state((0.47, 347.0)),
        "far": reactor.to_scaled_state((0.3, 335.0)),
    }
    return [
        double_integrator(),
        oscillating_masses(),
        dc_motor(),
        dc_motor(load_disturbance=True),
        reactor,
        cartpole(),
    ]


def dc_motor_box() -> ExampleSystem:
    """The catalogue's DC motor with an additive disturbance on every state (E = I).

    ``|w_i| <= 1e-3`` times the state box's half-width, the case of issue 12 item 3 (the
    catalogue's ``dc_motor`` has a load-torque disturbance, E of shape (3, 1)).
    """
    import dataclasses

    base = robmpc.systems.load("dc_motor")
    model = LinearModel(base.model.A, base.model.B, dt=base.model.dt)
    half = 0.5 * (np.asarray(base.x_ub, float) - np.asarray(base.x_lb, float))
    wb = 1e-3 * np.where(np.isfinite(half), half, 1.0)
    wb.setflags(write=False)
    return dataclasses.replace(
        base,
        name="dc_motor_box",
        model=model,
        w_bound=wb,
        disturbance_constraints=box_constraints(-wb, wb),
        disturbance_meaning="additive disturbance on every state, |w_i| <= 1e-3 of its range",
    )


def zoo_plants() -> list[ExampleSystem]:
    """The zoo: every plant of ``robmpc.systems.catalog()`` plus :func:`dc_motor_box`.

    Before the catalogue existed: :func:`local_plants`.
    """
    catalog = getattr(robmpc.systems, "catalog", None)
    if catalog is None:
        return local_plants()
    return [entry.build() for entry in catalog()] + [dc_motor_box()]


def is_linear(system: ExampleSystem) -> bool:
    """A plant with a linear prediction model (the linear controllers apply)."""
    kind = getattr(system, "kind", None)
    if kind is not None:
        return kind == "linear"
    return hasattr(system.model, "A") and hasattr(system.model, "B")


def initial_states(system: ExampleSystem) -> dict[str, np.ndarray]:
    """The plant's named initial states (near / far / cold), or ``{"x0": x0}``."""
    named = getattr(system, "initial_states", None)
    if named is None:
        named = system.extra.get("initial_states")
    if not named:
        return {"x0": np.asarray(system.x0, float)}
    return {str(k): np.asarray(v, float) for k, v in dict(named).items()}


def region_box(system: ExampleSystem) -> tuple[np.ndarray, np.ndarray] | None:
    """The box over which a nonlinear tube is designed.

    The plant's own ``region`` when it lists one; otherwise the target plus or minus a tenth
    of the state box's half-widths, clipped to the box (over the whole box the Lipschitz
    constants and Jacobian spreads of most plants leave no tube). None when the state box is
    unbounded in some direction (the nonlinear tubes then need a user-given region).
    """
    given = getattr(system, "region", None) or system.extra.get("region")
    if given is not None:
        lo, hi = given
        return np.asarray(lo, float), np.asarray(hi, float)
    lo, hi = np.asarray(system.x_lb, float), np.asarray(system.x_ub, float)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        return None
    half = REGION_FRACTION * 0.5 * (hi - lo)
    xr = np.asarray(system.x_ref, float)
    return np.maximum(lo, xr - half), np.minimum(hi, xr + half)


def linear_ocp(system: ExampleSystem) -> OCP:
    """The plant's nominal linear OCP (its sets, weights, horizon and target)."""
    return OCP(
        system.model,
        system.horizon,
        QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
        state_reference=system.x_ref,
        input_reference=system.u_ref,
    )


def nonlinear_ocp(system: ExampleSystem) -> OCP:
    """The plant's nominal nonlinear OCP (LQR terminal weight at the target, no terminal set)."""
    return OCP(
        system.model,
        system.horizon,
        QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
        state_reference=system.x_ref,
        input_reference=system.u_ref,
    )


def adaptive_ocp(system: ExampleSystem, pm: Any) -> OCP:
    """The OCP of the adaptive families: the parameter model, identity weights (their default)."""
    return OCP(
        pm,
        system.horizon,
        QuadraticCost(np.eye(pm.nx), np.eye(pm.nu)),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )


@dataclass(frozen=True)
class Family:
    """One controller family on one plant.

    Attributes
    ----------
    name : str
        Table and test id (``MPC``, ``TubeMPC``, ``SQP``, ``RTI``, ...).
    robust : bool
        Guarantees constraint satisfaction under every disturbance in W (closed-loop check).
    build : callable
        ``() -> Controller``, as a new user writes it (default solver and settings).
    plant : model
        What the closed loop runs on (the prediction model, or the parameter model at a
        parameter inside the prior set for the adaptive controllers).
    converged_sqp : bool
        The controller solves the nonlinear OCP to convergence (cost gap against IPOPT).
    """

    name: str
    robust: bool
    build: Callable[[], Any]
    plant: Any
    converged_sqp: bool = False


def _parameter_prior(pm: Any) -> tuple[np.ndarray, float]:
    """Prior ball of the adaptive controllers: 5 % around the nominal parameter."""
    theta = np.asarray(getattr(pm, "theta_nominal", np.ones(pm.ntheta)), float)
    return theta, 0.05 * max(1.0, float(np.linalg.norm(theta)))


class _ParameterPlant:
    """The parameter-affine model at a fixed true parameter, as a plant for ``simulate``."""

    def __init__(self, pm: Any, theta: np.ndarray, nw: int) -> None:
        self.pm, self.theta = pm, theta
        self.nx, self.nu, self.nw = int(pm.nx), int(pm.nu), nw

    @classmethod
    def inside_prior(cls, pm: Any, center: np.ndarray, radius: float, nw: int) -> _ParameterPlant:
        """The plant at a true parameter halfway to the prior ball's boundary (off its centre,
        so the estimator has something to learn)."""
        return cls(pm, center + 0.5 * radius / np.sqrt(center.size), nw)

    def step(self, x: Any, u: Any, w: Any = None) -> Any:
        return self.pm.step(x, u, self.theta, w)


def controllers_for(system: ExampleSystem) -> list[Family]:
    """The controller families that apply to ``system``, each with its builder.

    Linear plants: MPC, ConstraintTighteningMPC, TubeMPC (and AdaptiveTubeMPC with a
    ``LinearParameterAffineModel`` in ``system.parameter_model``). Nonlinear plants:
    SuccessiveLinearizationMPC with converged SQP and with RTI; with a bounded region
    (:func:`region_box`) LipschitzTubeMPC, ContractionTubeMPC and RobustSLMPC; AdaptiveSLMPC
    with a ``ParameterAffineModel``.
    """
    W = system.disturbance_set()
    pm = getattr(system, "parameter_model", None)
    fams: list[Family] = []
    if is_linear(system):
        # the OCP is part of each construction (its LQR terminal weight can be refused)
        fams += [
            Family("MPC", False, lambda: MPC(linear_ocp(system)), system.model),
            Family(
                "ConstraintTighteningMPC",
                True,
                lambda: ConstraintTighteningMPC(linear_ocp(system), W),
                system.model,
            ),
            Family("TubeMPC", True, lambda: TubeMPC(linear_ocp(system), W), system.model),
        ]
        if isinstance(pm, LinearParameterAffineModel):
            center, radius = _parameter_prior(pm)

            def adaptive_tube() -> Any:
                return AdaptiveTubeMPC(
                    adaptive_ocp(system, pm),
                    robmpc.Ellipsoid.ball(center, radius),
                    float(np.max(system.w_bound)),
                )

            fams.append(
                Family(
                    "AdaptiveTubeMPC",
                    True,
                    adaptive_tube,
                    _ParameterPlant.inside_prior(pm, center, radius, pm.nx),
                )
            )
        return fams
    rti = SQPSettings(mode="rti")
    fams += [
        Family(
            "SQP",
            False,
            lambda: SuccessiveLinearizationMPC(nonlinear_ocp(system)),
            system.model,
            True,
        ),
        Family(
            "RTI",
            False,
            lambda: SuccessiveLinearizationMPC(nonlinear_ocp(system), settings=rti),
            system.model,
        ),
    ]
    box = region_box(system)
    if box is not None:
        fams += [
            Family(
                "LipschitzTubeMPC",
                True,
                lambda: LipschitzTubeMPC(nonlinear_ocp(system), W, region=box),
                system.model,
            ),
            Family(
                "ContractionTubeMPC",
                True,
                lambda: ContractionTubeMPC(nonlinear_ocp(system), W, region=box),
                system.model,
            ),
            Family(
                "RobustSLMPC",
                True,
                lambda: RobustSLMPC(nonlinear_ocp(system), W, region=box),
                system.model,
            ),
        ]
    if pm is not None and not isinstance(pm, LinearParameterAffineModel):
        center, radius = _parameter_prior(pm)

        def adaptive_sl() -> Any:
            kw: dict[str, Any] = {}
            if box is not None:
                kw["region"] = box
            return AdaptiveSLMPC(
                adaptive_ocp(system, pm),
                robmpc.Ellipsoid.ball(center, radius),
                float(np.max(system.w_bound)),
                x_ref=system.x_ref,
                u_ref=system.u_ref,
                **kw,
            )

        fams.append(
            Family(
                "AdaptiveSLMPC",
                True,
                adaptive_sl,
                _ParameterPlant.inside_prior(pm, center, radius, system.nw),
            )
        )
    return fams


# families whose offline design can grow without bound (mRPI vertices, LMI samples)
OFFLINE_HEAVY = {"TubeMPC", "ContractionTubeMPC", "RobustSLMPC", "AdaptiveSLMPC"}

# -- bounded construction -----------------------------------------------------------------------


class BuildTimeout(Exception):
    """Construction did not finish within the allowed time."""


@contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`BuildTimeout` in the main thread after ``seconds`` (POSIX timer).

    The alarm fires between Python bytecodes, so a construction stuck in a loop of numpy
    calls is interrupted at the next call.
    """

    def _raise(signum: int, frame: Any) -> None:
        raise BuildTimeout(f"construction did not finish within {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, _raise)  # main thread only (POSIX)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


# -- CasADi + IPOPT reference ---------------------------------------------------------------------


def symbolic_field(system: ExampleSystem) -> Callable[[Any, Any], Any] | None:
    """The plant's vector field (or discrete map) on CasADi symbols, or None.

    The model's own ``f`` is called on numpy object arrays of CasADi ``SX`` scalars (numpy
    ufuncs such as ``np.exp`` dispatch to CasADi); a model written with float buffers fails
    that, and a plant that exposes ``rhs_physical`` and its scaling (the CSTR) is evaluated
    through its physical right-hand side instead.
    """
    import casadi as ca

    model = system.model
    nx, nu = system.nx, system.nu

    def wrap(fun: Callable[[Any, Any], Any]) -> Callable[[Any, Any], Any]:
        def g(x: Any, u: Any) -> Any:
            xo = np.array([x[i] for i in range(nx)], dtype=object).reshape(1, nx)
            uo = np.array([u[i] for i in range(nu)], dtype=object).reshape(1, nu)
            out = np.asarray(fun(xo, uo), dtype=object).reshape(-1)
            return ca.vertcat(*[ca.SX(v) if not isinstance(v, ca.SX) else v for v in out])

        return g

    candidates = [wrap(model.f)]
    if hasattr(system, "rhs_physical") and hasattr(system, "x_scale"):
        xo, xs = np.asarray(system.x_offset), np.asarray(system.x_scale)
        uo, us = np.asarray(system.u_offset), np.asarray(system.u_scale)
        candidates.append(
            wrap(lambda x, u: system.rhs_physical(xo + xs * x, uo + us * u) / xs)  # type: ignore[attr-defined]
        )
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    test_x = np.asarray(system.x_ref, float) + 1e-3
    test_u = np.asarray(system.u_ref, float) + 1e-3
    for g in candidates:
        try:
            expr = g(x, u)
            val = np.asarray(ca.Function("f", [x, u], [expr])(test_x, test_u), float).reshape(-1)
        except Exception:  # any failure means "not symbolic"
            continue
        ref = np.asarray(model.f(test_x[None], test_u[None]), float).reshape(-1)
        if np.allclose(val, ref, rtol=1e-9, atol=1e-12):
            return g
    return None


class IpoptReference:
    """CasADi + IPOPT on the discretized OCP of a nonlinear :class:`robmpc.OCP` (multiple shooting).

    Same discrete map (RK4 with the model's ``substeps``, or the model's discrete ``f``), same
    stage and terminal weights and references, the state box on stages 1..N (and the general
    rows of X as nonlinear constraints), the input rows, the terminal set rows when the OCP
    has one. Exact Hessian, ``tol`` 1e-10, started cold: states held at ``x0``, inputs at
    the reference.
    """

    def __init__(self, system: ExampleSystem, ocp: OCP, field: Any) -> None:
        import casadi as ca

        model = system.model
        nx, nu, N = ocp.nx, ocp.nu, ocp.horizon
        self.nx, self.nu, self.N = nx, nu, N
        self.ocp = ocp
        if model.continuous:
            h = float(model.dt) / int(model.substeps)

            def step(x: Any, u: Any) -> Any:
                for _ in range(int(model.substeps)):
                    k1 = field(x, u)
                    k2 = field(x + h / 2 * k1, u)
                    k3 = field(x + h / 2 * k2, u)
                    k4 = field(x + h * k3, u)
                    x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                return x

        else:
            step = field
        Q, R, P = (np.asarray(m, float) for m in (ocp.cost.Q, ocp.cost.R, ocp.cost.P))
        xr, ur = ocp.state_reference, ocp.input_reference
        X = ca.SX.sym("X", nx, N + 1)
        U = ca.SX.sym("U", nu, N)
        x0 = ca.SX.sym("x0", nx)
        J = 0
        g, lbg, ubg = [X[:, 0] - x0], [np.zeros(nx)], [np.zeros(nx)]
        for k in range(N):
            e, v = X[:, k] - xr[k], U[:, k] - ur[k]
            J += ca.mtimes([e.T, Q, e]) + ca.mtimes([v.T, R, v])
            g.append(X[:, k + 1] - step(X[:, k], U[:, k]))
            lbg.append(np.zeros(nx))
            ubg.append(np.zeros(nx))
            for H, hv, z in ((ocp.F, ocp.f, X[:, k + 1]), (ocp.G, ocp.g, U[:, k])):
                if H is not None:
                    g.append(ca.mtimes(ca.DM(H), z))
                    lbg.append(np.full(H.shape[0], -np.inf))
                    ubg.append(np.asarray(hv, float))
        if ocp.Hf is not None:
            g.append(ca.mtimes(ca.DM(ocp.Hf), X[:, N]))
            lbg.append(np.full(ocp.Hf.shape[0], -np.inf))
            ubg.append(np.asarray(ocp.hf, float))
        e = X[:, N] - xr[N]
        J += ca.mtimes([e.T, P, e])
        w = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
        nlp = {"x": w, "p": x0, "f": J, "g": ca.vertcat(*g)}
        opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-10, "ipopt.sb": "yes"}
        self.solver = ca.nlpsol("zoo", "ipopt", nlp, opts)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)

    def solve(self, x0: np.ndarray) -> tuple[float, int, bool]:
        """``(cost, iterations, success)`` of the OCP at ``x0`` from the cold start."""
        N = self.N
        Xg = np.tile(np.asarray(x0, float), N + 1)  # column-major (nx, N+1) = states in order
        Ug = np.asarray(self.ocp.input_reference, float).reshape(-1)
        sol = self.solver(x0=np.concatenate([Xg, Ug]), p=x0, lbg=self.lbg, ubg=self.ubg)
        st = self.solver.stats()
        return float(sol["f"]), int(st["iter_count"]), bool(st["success"])


def sqp_gap(system: ExampleSystem, ctrl: Any, ref: IpoptReference) -> tuple[float, str]:
    """Worst relative cost gap of the first SQP problem over the plant's starts, and a note."""
    gaps, notes = [], []
    for name, x0 in initial_states(system).items():
        ctrl.reset()
        step = ctrl.step(x0)
        J_ip, _, ok = ref.solve(x0)
        if not ok:
            notes.append(f"{name}: ipopt failed")
            continue
        if not step.success or step.plan is None:
            notes.append(f"{name}: sqp {step.status.value}")
            continue
        # the true cost of the SQP inputs: simulate them through the model from x0
        Xs = [np.asarray(x0, float)]
        for u in step.plan.inputs:
            Xs.append(np.asarray(system.model.step(Xs[-1], u), float))
        J = ctrl.ocp.trajectory_cost(np.array(Xs), np.asarray(step.plan.inputs))
        gaps.append((J - J_ip) / max(1.0, abs(J_ip)))
    return (max(gaps) if gaps else float("nan")), "; ".join(notes)


# -- the table ---------------------------------------------------------------------------------


def _closed_loop(
    system: ExampleSystem, fam: Family, ctrl: Any, runs: int, steps: int, seed: int
) -> dict[str, Any]:
    """Closed loop from the listed starts (robust: those whose first step succeeds)."""
    starts = list(initial_states(system).values())
    if fam.robust:
        ok = []
        for x in [*starts, np.asarray(system.x_ref, float)]:
            ctrl.reset()
            st = ctrl.step(x)
            if st.success and not st.fallback:
                ok.append(x)
        ctrl.reset()
        starts = ok
    if not starts:
        return {"runs": 0, "note": "no feasible start"}
    X0 = np.array(starts)
    W = system.disturbance_set()
    samplers = [robmpc.VertexDisturbance(W), robmpc.disturbances.UniformDisturbance(W)]
    wall, fallbacks, viol, worst, n = [], 0, 0, 0.0, 0
    for i, sampler in enumerate(samplers):
        k = max(1, runs // len(samplers))
        res = robmpc.monte_carlo(
            fam.plant,
            ctrl,
            X0[np.arange(k) % len(X0)],
            steps,
            disturbance=sampler,
            rng=np.random.default_rng(seed + i),
        )
        wall.append(res.wall_times.reshape(-1))
        fallbacks += int(res.fallbacks.sum())
        v = res.violations(system.state_set(), system.input_set())
        viol += v.count
        worst = max(worst, v.max_state, v.max_input)
        n += res.runs
    return {
        "runs": n,
        "step_median": float(np.median(np.concatenate(wall))),
        "fallbacks": fallbacks,
        "violations": viol,
        "max_violation": worst,
        "steps": n * steps,
        "note": "",
    }


def run_zoo(
    plants: list[ExampleSystem],
    families: set[str] | None,
    runs: int,
    steps: int,
    build_limit: float,
    seed: int,
    with_ipopt: bool,
    isolate: bool = True,
) -> list[dict[str, Any]]:
    """One row per plant and controller family (see the module docstring)."""
    rows = []
    for system in plants:
        ref: IpoptReference | None = None
        ref_note = ""
        for fam in controllers_for(system):
            if families is not None and fam.name not in families:
                continue
            row: dict[str, Any] = {
                "plant": system.name,
                "nx": system.nx,
                "controller": fam.name,
                "build": float("nan"),
                "step_median": float("nan"),
                "runs": 0,
                "fallbacks": 0,
                "violations": 0,
                "max_violation": float("nan"),
                "gap": float("nan"),
                "note": "",
            }
            t0 = time.perf_counter()
            try:
                if isolate and fam.name in OFFLINE_HEAVY:
                    # a construction stuck in one C call ignores the alarm: learn first
                    finishes_in_child(fam.build, build_limit)
                    t0 = time.perf_counter()
                with time_limit(build_limit):
                    ctrl = fam.build()
            except BuildTimeout:
                row["note"] = f"not finished in {build_limit:g} s"
                row["build"] = time.perf_counter() - t0
                rows.append(row)
                continue
            except robmpc.RobMPCError as exc:
                # the child's errors come back as "Kind: message"
                kind = type(exc).__name__
                if kind == "RobMPCError":
                    kind = str(exc).split(":")[0]
                row["note"] = f"refused: {kind}"
                row["build"] = time.perf_counter() - t0
                rows.append(row)
                continue
            row["build"] = time.perf_counter() - t0
            try:
                row.update(_closed_loop(system, fam, ctrl, runs, steps, seed))
            except robmpc.RobMPCError as exc:  # a step must never raise: report it
                row["note"] = f"step raised {type(exc).__name__}"
                rows.append(row)
                continue
            if fam.converged_sqp and with_ipopt:
                if ref is None and not ref_note:
                    field = symbolic_field(system)
                    if field is None:
                        ref_note = "no casadi (rhs not symbolic)"
                    else:
                        ref = IpoptReference(system, ctrl.ocp, field)
                if ref is not None:
                    row["gap"], note = sqp_gap(system, ctrl, ref)
                    row["note"] = "; ".join(s for s in (row["note"], note) if s)
                else:
                    row["note"] = ref_note
            rows.append(row)
    return rows


def cstr_units(steps: int) -> list[dict[str, Any]]:
    """Converged SQP on the CSTR in physical units and scaled, same closed loop.

    From (C_A, T) = (0.7 mol/L, 335 K) to the 350 K steady state, disturbance-free, the same
    OCP in both coordinates (weights transformed by the scaling), default settings.
    """
    from robmpc.systems import cstr

    sysc = cstr(T_bounds=(300.0, 351.0))
    xs, us = np.asarray(sysc.x_scale), np.asarray(sysc.u_scale)
    Ds, Du = np.diag(1 / xs), np.diag(1 / us)
    phys_X = robmpc.Polytope.box(
        sysc.to_physical_state(sysc.x_lb), sysc.to_physical_state(sysc.x_ub)
    )
    lo_u, hi_u = sysc.to_physical_input(sysc.u_lb), sysc.to_physical_input(sysc.u_ub)
    phys_U = robmpc.Polytope.box(lo_u, hi_u)
    x_ref_p = sysc.to_physical_state(sysc.x_ref)
    u_ref_p = np.atleast_1d(sysc.to_physical_input(sysc.u_ref))
    variants = {
        "scaled": (
            sysc.model,
            OCP(
                sysc.model,
                sysc.horizon,
                QuadraticCost(sysc.Q, sysc.R),
                state_set=sysc.state_set(),
                input_set=sysc.input_set(),
                state_reference=sysc.x_ref,
                input_reference=sysc.u_ref,
            ),
            sysc.to_scaled_state((0.7, 335.0)),
        ),
        "physical": (
            sysc.physical_model,
            OCP(
                sysc.physical_model,
                sysc.horizon,
                QuadraticCost(Ds @ sysc.Q @ Ds, Du @ sysc.R @ Du),
                state_set=phys_X,
                input_set=phys_U,
                state_reference=x_ref_p,
                input_reference=u_ref_p,
            ),
            np.array([0.7, 335.0]),
        ),
    }
    rows = []
    for name, (model, ocp, x0) in variants.items():
        ctrl = SuccessiveLinearizationMPC(ocp)
        x = np.asarray(x0, float)
        its, wall, fb = [], [], 0
        for _ in range(steps):
            st = ctrl.step(x)
            rep = st.info.get("sqp")
            its.append(rep.iterations if rep is not None else 0)
            wall.append(st.wall_time)
            fb += int(st.fallback)
            x = np.asarray(model.step(x, st.u), float)
        rows.append(
            {
                "cstr": name,
                "sqp_it_median": float(np.median(its)),
                "sqp_it_max": int(np.max(its)),
                "step_median": float(np.median(wall)),
                "fallbacks": fb,
                "final_T": float(x[1] if name == "physical" else sysc.to_physical_state(x)[1]),
            }
        )
    base = rows[0]["step_median"]
    for r in rows:
        r["time_ratio"] = r["step_median"] / base
    return rows


def _fmt(v: Any, spec: str) -> str:
    if isinstance(v, float) and not np.isfinite(v):
        return "n/a"
    return format(v, spec)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The zoo table as markdown (one row per plant and controller)."""
    head = (
        "| plant | nx | controller | build [s] | step med [ms] | runs | fallbacks "
        "| violations | max viol. | gap | note |"
    )
    lines = [head, "|" + "---|" * 11]
    for r in rows:
        step_ms = r["step_median"] * 1e3 if np.isfinite(r["step_median"]) else float("nan")
        lines.append(
            f"| {r['plant']} | {r['nx']} | {r['controller']} | {_fmt(r['build'], '.2f')} "
            f"| {_fmt(step_ms, '.2f')} | {r['runs']} | {r['fallbacks']} | {r['violations']} "
            f"| {_fmt(r['max_violation'], '.1e')} | {_fmt(r['gap'], '.1e')} | {r['note']} |"
        )
    return "\n".join(lines)


def format_units(rows: list[dict[str, Any]]) -> str:
    """The physical-vs-scaled CSTR table as markdown."""
    lines = [
        "| CSTR | SQP it. median | SQP it. max | step med [ms] | ratio | fallbacks | final T [K] |",
        "|" + "---|" * 7,
    ]
    for r in rows:
        lines.append(
            f"| {r['cstr']} | {r['sqp_it_median']:.0f} | {r['sqp_it_max']} "
            f"| {r['step_median'] * 1e3:.2f} | {r['time_ratio']:.2f} | {r['fallbacks']} "
            f"| {r['final_T']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer runs and steps")
    ap.add_argument("--plants", default="", help="comma-separated plant names (default: all)")
    ap.add_argument("--controllers", default="", help="comma-separated families (default: all)")
    ap.add_argument("--runs", type=int, default=None, help="closed-loop runs per row")
    ap.add_argument("--steps", type=int, default=None, help="steps per run")
    ap.add_argument("--build-limit", type=float, default=60.0, help="seconds per construction")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-ipopt", action="store_true", help="skip the CasADi+IPOPT cost gap")
    ap.add_argument("--no-units", action="store_true", help="skip the physical/scaled CSTR table")
    ap.add_argument(
        "--no-isolate",
        action="store_true",
        help="build the tube designs in this process only (no child process killed at the limit)",
    )
    ap.add_argument("--units-steps", type=int, default=None, help="steps of the CSTR table")
    args = ap.parse_args(argv)
    runs = args.runs or (4 if args.quick else 20)
    steps = args.steps or (8 if args.quick else 30)
    plants = zoo_plants()
    if args.plants:
        wanted = args.plants.split(",")
        unknown = sorted(set(wanted) - {p.name for p in plants})
        if unknown:
            ap.error(f"unknown plants {unknown}; known: {[p.name for p in plants]}")
        plants = [p for p in plants if p.name in wanted]
    families = set(args.controllers.split(",")) if args.controllers else None
    with_ipopt = not args.no_ipopt
    if with_ipopt:
        try:
            import casadi  # noqa: F401
        except ImportError:
            print("casadi is not installed: the gap column is skipped (pip install robmpc[bench])")
            with_ipopt = False
    rows = run_zoo(
        plants,
        families,
        runs,
        steps,
        args.build_limit,
        args.seed,
        with_ipopt,
        isolate=not args.no_isolate,
    )
    print(format_table(rows))
    units: list[dict[str, Any]] = []
    if not args.no_units:
        units = cstr_units(args.units_steps or (12 if args.quick else 30))
        print()
        print(format_units(units))
    return {"rows": rows, "units": units}


def finishes_in_child(build: Callable[[], Any], seconds: float, memory: float = 4e9) -> None:
    """Run ``build()`` in a forked child, killed after ``seconds`` or above ``memory`` bytes.

    For constructions that are known to hang inside one long C call (where the alarm of
    :func:`time_limit` fires only after the call returns) or to eat memory: the parent learns
    the outcome without running the risk. Raises :class:`BuildTimeout` when the child is
    killed, re-raises a robmpc error of the child as ``RobMPCError`` with its message, and
    returns when the child finished.
    """
    import multiprocessing as mp
    import resource

    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)

    def target() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (int(memory), int(memory)))
        try:
            build()
            child.send(("ok", ""))
        except robmpc.RobMPCError as exc:
            child.send((type(exc).__name__, str(exc)))
        except MemoryError:
            child.send(("MemoryError", f"construction exceeded {memory:g} bytes"))

    proc = ctx.Process(target=target, daemon=True)
    proc.start()
    try:
        ready = parent.poll(seconds)
        outcome = parent.recv() if ready else None
    finally:
        if proc.is_alive():
            proc.kill()
        proc.join()
    if outcome is None:
        raise BuildTimeout(f"construction did not finish within {seconds:g} s (child killed)")
    kind, message = outcome
    if kind == "MemoryError":
        raise BuildTimeout(message)
    if kind != "ok":
        raise robmpc.RobMPCError(f"{kind}: {message}")


if __name__ == "__main__":
    main()
