"""Oscillating masses: a chain of masses and springs between two walls (Wang & Boyd style)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robmpc.exceptions import ValidationError
from robmpc.models import LinearModel
from robmpc.systems.base import ExampleSystem, _make

__all__ = ["default_actuators", "oscillating_masses"]


def default_actuators(n_masses: int) -> list[tuple[int, int | None]]:
    """Actuator placement used by :func:`oscillating_masses` when none is given.

    For 6 masses, the placement of Wang & Boyd's ``masses_example``: tensions between masses
    (1, 2), (3, 5) and (4, 6) (1-based). Otherwise tensions between the adjacent pairs
    (1, 2), (3, 4), ... (``n_masses // 2`` inputs).
    """
    if n_masses == 6:
        return [(0, 1), (2, 4), (3, 5)]
    return [(2 * j, 2 * j + 1) for j in range(n_masses // 2)]


def oscillating_masses(
    n_masses: int = 4,
    *,
    mass: float = 1.0,
    spring: float = 1.0,
    damping: float = 0.0,
    dt: float = 0.5,
    actuators: Sequence[tuple[int, int | None]] | None = None,
    x_max: float = 4.0,
    u_max: float = 0.5,
    w_bound: float = 0.01,
    horizon: int = 10,
) -> ExampleSystem:
    r"""Chain of ``n_masses`` masses coupled by springs to each other and to walls at both ends.

    State :math:`x = (p_1, \dots, p_n, v_1, \dots, v_n)` (displacements, then velocities),
    :math:`n_x = 2 n`. With the stiffness matrix :math:`K_s = k\,\mathrm{tridiag}(-1, 2, -1)`
    (walls at both ends) and the same pattern for the dampers,

    .. math::

        \dot p = v,\qquad m \dot v = -K_s p - D_s v + T u + w_f ,

    where column :math:`j` of :math:`T` is :math:`e_a - e_b` for an actuator exerting a tension
    between masses :math:`a` and :math:`b` (a force :math:`+u_j` on mass a and
    :math:`-u_j` on mass b), or :math:`e_a` for a force on mass a alone (``(a, None)``).
    Discretized exactly by zero-order hold (:meth:`LinearModel.from_continuous`). The
    disturbance enters the state additively (``E = I``), ``|w_i| <= w_bound``.

    Defaults follow the oscillating-masses example of Y. Wang and S. Boyd, "Fast model
    predictive control using online optimization", IEEE TCST 18(2):267-278, 2010, as its
    public code ``masses_example.m`` has it: unit masses and springs, no damping,
    :math:`Q = I`, :math:`R = I`, :math:`|x_i| \le 4`, :math:`|u_i| \le 0.5`, horizon 10, and
    for 6 masses the same actuators. Our choices: ``dt = 0.5`` (their code uses other values
    in places), the default 4 masses (nx = 8, nu = 2, tensions between masses 1-2 and 3-4), and
    ``w_bound = 0.01`` on every state (their simulation draws velocity disturbances uniformly
    from [-0.5, 0.5], far too large for a robust tube at these bounds: with the LQR gain for
    (Q, R) = (I, I) the rigid tube Z = mrpi_outer(A - BK, W) has input margins
    max_j h_Z(K^T e_j) = 34.5 w_bound, so the tightened input set is empty for
    w_bound > 0.0145).

    Parameters
    ----------
    n_masses : int >= 2
    mass, spring, damping : float
        Mass m, spring constant k, damping constant of each damper.
    dt : float
        Sampling time.
    actuators : sequence of (a, b) or (a, None), optional
        0-based mass indices; default :func:`default_actuators`.
    x_max, u_max : float
        Box bounds ``|x_i| <= x_max`` (positions and velocities), ``|u_j| <= u_max``.
    w_bound : float
        Disturbance bound per state component.
    horizon : int
    """
    if isinstance(n_masses, bool) or not isinstance(n_masses, (int, np.integer)) or n_masses < 2:
        raise ValidationError(f"n_masses must be an integer >= 2, got {n_masses!r}")
    for nm, val in (
        ("mass", mass),
        ("spring", spring),
        ("dt", dt),
        ("x_max", x_max),
        ("u_max", u_max),
    ):
        if not np.isfinite(val) or val <= 0:
            raise ValidationError(f"{nm} must be positive, got {val!r}")
    if not np.isfinite(damping) or damping < 0:
        raise ValidationError(f"damping must be nonnegative, got {damping!r}")
    n = int(n_masses)
    acts = list(default_actuators(n) if actuators is None else actuators)
    if not acts:
        raise ValidationError("actuators must contain at least one actuator")
    T = np.zeros((n, len(acts)))
    for j, act in enumerate(acts):
        a, b = act
        if not (0 <= a < n) or (b is not None and not (0 <= b < n and b != a)):
            raise ValidationError(
                f"actuators[{j}] = {act!r}: indices must be distinct masses in 0..{n - 1}"
            )
        T[a, j] += 1.0
        if b is not None:
            T[b, j] -= 1.0
    lap = 2.0 * np.eye(n) - np.eye(n, k=1) - np.eye(n, k=-1)
    Ac = np.block([[np.zeros((n, n)), np.eye(n)], [-spring / mass * lap, -damping / mass * lap]])
    Bc = np.vstack([np.zeros((n, len(acts))), T / mass])
    model = LinearModel.from_continuous(Ac, Bc, dt)
    model = LinearModel(model.A, model.B, np.eye(2 * n), dt=dt)
    nx, nu = 2 * n, len(acts)
    x0 = np.zeros(nx)
    x0[0] = 1.5
    x0[n - 1] = -1.5
    # cold start: the chain at rest under constant tensions 0.8 u_max, K_s p = T u, v = 0
    u_cold = 0.8 * u_max * np.ones(len(acts))
    p_cold = np.linalg.solve(spring * lap, T @ u_cold)
    near = np.zeros(nx)
    near[0] = 0.05
    system: ExampleSystem = _make(
        name="oscillating_masses",
        model=model,
        x_lb=-x_max * np.ones(nx),
        x_ub=x_max * np.ones(nx),
        u_lb=-u_max * np.ones(nu),
        u_ub=u_max * np.ones(nu),
        w_bound=w_bound,
        Q=np.eye(nx),
        R=np.eye(nu),
        horizon=horizon,
        x0=x0,
        initial_states={"near": near, "far": x0, "cold": np.concatenate([p_cold, np.zeros(n)])},
        steady_inputs={"cold": u_cold},
        state_names=tuple(f"p{i + 1}" for i in range(n)) + tuple(f"v{i + 1}" for i in range(n)),
        state_units=("m",) * n + ("m/s",) * n,
        input_names=tuple(f"T{j + 1}" for j in range(nu)),
        input_units=("N",) * nu,
        disturbance_meaning=f"additive on every discrete state, E = I, |w_i| <= {w_bound:g}",
        open_loop_stable=bool(damping > 0),
        description=f"{n} masses (m={mass:g}) and {n + 1} springs (k={spring:g}, damping "
        f"{damping:g}) between two walls, {nu} actuators {acts}, ZOH dt={dt:g}",
        reference="Y. Wang, S. Boyd, Fast model predictive control using online optimization, "
        "IEEE Trans. Control Systems Technology 18(2):267-278, 2010 (oscillating masses)",
        extra={"Ac": Ac, "Bc": Bc, "actuators": acts},
    )
    return system
