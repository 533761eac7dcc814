r"""Nonlinear benchmark plants of the problem zoo (continuous-time, RK4 at the sample time).

Each factory returns an :class:`~robmpc.systems.ExampleSystem` whose model integrates a
continuous vector field :math:`\dot x = f(x, u)` with classical RK4 (input held over the
sample), plus an additive disturbance on the discrete state update,
:math:`x^+ = F(x, u) + E w`, :math:`|w_i| \le \bar w_i`. ``x_ref``, ``u_ref`` is an equilibrium
(:math:`f(x_{ref}, u_{ref}) = 0`, hence a fixed point of RK4), and every cold start is a
steady state held by a constant input in U (``steady_inputs``).

==================  ==========================================================  ==  ==  ==
factory             plant                                                       nx  nu  nw
==================  ==========================================================  ==  ==  ==
pendulum_drag()     torque-driven pendulum with quadratic drag ``c w |w|``       2   1   1
van_der_pol()       forced Van der Pol oscillator                                2   1   2
kinematic_car()     kinematic bicycle, lane keeping on a straight road           3   2   3
planar_quadrotor()  planar quadrotor (PVTOL), two rotor thrusts                  6   2   3
two_tank()          two cascaded tanks with ``sqrt`` outflow (Torricelli)        2   1   2
bioreactor()        chemostat with substrate-inhibited (Haldane) growth          2   1   2
==================  ==========================================================  ==  ==  ==
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robmpc.models import NonlinearModel, ParameterAffineModel
from robmpc.systems.base import ExampleSystem, _make

__all__ = [
    "bioreactor",
    "kinematic_car",
    "pendulum_drag",
    "planar_quadrotor",
    "two_tank",
    "van_der_pol",
]

GRAVITY = 9.81


# ----------------------------------------------------------------------------------------------
# pendulum with quadratic drag
# ----------------------------------------------------------------------------------------------


def pendulum_drag(
    *,
    mass: float = 1.0,
    length: float = 1.0,
    drag: float = 0.5,
    dt: float = 0.05,
    substeps: int = 1,
    u_max: float = 15.0,
    omega_max: float = 8.0,
    w_bound: float = 0.01,
    horizon: int = 30,
) -> ExampleSystem:
    r"""Pendulum driven by a torque, with quadratic (aerodynamic) drag, stabilized upright.

    State :math:`x = (\theta, \omega)`: angle from the hanging position [rad] and angular rate
    [rad/s]; input the torque :math:`\tau` [N m]. With a point mass :math:`m` at length
    :math:`l`,

    .. math::

        \dot\theta = \omega,\qquad
        \dot\omega = -\frac{g}{l}\sin\theta - c\,\omega|\omega| + \frac{\tau}{m l^2}.

    The drag :math:`c\,\omega|\omega|` is continuously differentiable but not analytic, so
    complex-step differentiation is wrong for it (``|w + ih| = |w| + O(h^2)`` carries no
    imaginary part): the model is given the exact Jacobian of the vector field,

    .. math::

        \frac{\partial f}{\partial x} = \begin{bmatrix} 0 & 1 \\ -\frac{g}{l}\cos\theta &
        -2c|\omega| \end{bmatrix},\qquad
        \frac{\partial f}{\partial \tau} = \begin{bmatrix} 0 \\ 1/(m l^2) \end{bmatrix},

    propagated through RK4 by the chain rule (``NonlinearModel(jacobian=...)``).

    Target the upright equilibrium :math:`(\pi, 0)`, :math:`\tau = 0` (open-loop unstable);
    cold start the hanging equilibrium :math:`(0, 0)` at :math:`\tau = 0`. With
    :math:`|\tau| \le 15 > m g l`, the pendulum can be lifted without swinging.

    The disturbance is a change of the angular rate per sample,
    :math:`E = (0, 1)^T`, :math:`|w| \le` ``w_bound`` rad/s.
    """
    g_l = GRAVITY / length
    inv_ml2 = 1.0 / (mass * length**2)
    c = float(drag)

    def pendulum_drag_rhs(x: Any, u: Any) -> Any:
        th, om = x[..., 0], x[..., 1]
        return np.stack([om, -g_l * np.sin(th) - c * om * np.abs(om) + inv_ml2 * u[..., 0]], -1)

    def pendulum_drag_jacobian(x: Any, u: Any) -> tuple[Any, Any]:
        x = np.asarray(x, dtype=float)
        A = np.zeros((*x.shape[:-1], 2, 2))
        A[..., 0, 1] = 1.0
        A[..., 1, 0] = -g_l * np.cos(x[..., 0])
        A[..., 1, 1] = -2.0 * c * np.abs(x[..., 1])
        B = np.zeros((*x.shape[:-1], 2, 1))
        B[..., 1, 0] = inv_ml2
        return A, B

    x_lb = np.array([-0.5 * np.pi, -omega_max], dtype=float)
    x_ub = np.array([1.5 * np.pi, omega_max], dtype=float)
    u_lb = np.array([-u_max], dtype=float)
    u_ub = np.array([u_max], dtype=float)
    model = NonlinearModel(
        pendulum_drag_rhs,
        2,
        1,
        dt,
        continuous=True,
        jacobian=pendulum_drag_jacobian,
        E=[[0.0], [1.0]],
        substeps=substeps,
        name="pendulum_drag",
        x_bounds=(x_lb, x_ub),
        u_bounds=(u_lb, u_ub),
    )
    system: ExampleSystem = _make(
        name="pendulum_drag",
        model=model,
        x_lb=x_lb,
        x_ub=x_ub,
        u_lb=u_lb,
        u_ub=u_ub,
        w_bound=w_bound,
        Q=np.diag([10.0, 1.0]),
        R=[[0.01]],
        horizon=horizon,
        x0=[np.pi - 0.2, 0.0],
        x_ref=[np.pi, 0.0],
        u_ref=[0.0],
        initial_states={
            "near": [np.pi - 0.2, 0.0],
            "far": [1.0, -2.0],
            "cold": [0.0, 0.0],
        },
        steady_inputs={"cold": [0.0]},
        state_names=("theta", "omega"),
        state_units=("rad", "rad/s"),
        input_names=("tau",),
        input_units=("N m",),
        disturbance_meaning="E = (0, 1)': a change of the angular rate per sample, "
        f"|w| <= {w_bound:g} rad/s",
        open_loop_stable=False,
        description=f"pendulum with quadratic drag c w|w| (m={mass:g} kg, l={length:g} m, "
        f"c={c:g}), upright target, hanging cold start, analytic Jacobian, RK4 dt={dt:g} s",
        reference="simple pendulum with quadratic air drag; e.g. R. Tedrake, Underactuated "
        "Robotics, MIT course notes, ch. 2 (the simple pendulum), with the drag law of "
        "K. J. Astrom, K. Furuta, Swinging up a pendulum by energy control, Automatica "
        "36(2):287-295, 2000 (friction terms)",
        extra={"mass": mass, "length": length, "drag": c, "jacobian": pendulum_drag_jacobian},
    )
    return system


# ----------------------------------------------------------------------------------------------
# Van der Pol
# ----------------------------------------------------------------------------------------------


def van_der_pol(
    *,
    mu: float = 1.0,
    dt: float = 0.1,
    substeps: int = 1,
    u_max: float = 2.0,
    w_bound: float = 0.005,
    horizon: int = 20,
) -> ExampleSystem:
    r"""Forced Van der Pol oscillator, stabilized at its unstable focus.

    .. math::

        \dot x_1 = x_2,\qquad \dot x_2 = \mu (1 - x_1^2) x_2 - x_1 + u .

    The origin (``u = 0``) is unstable for :math:`\mu > 0` (eigenvalues
    :math:`\mu/2 \pm \sqrt{\mu^2/4 - 1}`). A constant input :math:`u = a` has the equilibrium
    :math:`(a, 0)`, asymptotically stable for :math:`|a| > 1`; the cold start is
    :math:`(-1.5, 0)` held by :math:`u = -1.5`. The disturbance is additive on both states,
    ``E = I``.

    Parameter-affine model: the damping :math:`\mu` enters affinely,
    :math:`\dot x = (x_2, -x_1 + u) + (0, \mu_0 (1 - x_1^2) x_2)^T \vartheta` with
    :math:`\vartheta = \mu / \mu_0` (nominal 1), Euler-discretized.
    """
    m = float(mu)

    def van_der_pol_rhs(x: Any, u: Any) -> Any:
        x1, x2 = x[..., 0], x[..., 1]
        return np.stack([x2, m * (1.0 - x1 * x1) * x2 - x1 + u[..., 0]], axis=-1)

    x_lb = np.array([-3.0, -4.0], dtype=float)
    x_ub = np.array([3.0, 4.0], dtype=float)
    u_lb = np.array([-u_max], dtype=float)
    u_ub = np.array([u_max], dtype=float)
    model = NonlinearModel(
        van_der_pol_rhs,
        2,
        1,
        dt,
        continuous=True,
        substeps=substeps,
        name="van_der_pol",
        x_bounds=(x_lb, x_ub),
        u_bounds=(u_lb, u_ub),
    )

    def vdp_f0(x: Any, u: Any) -> Any:
        x = np.asarray(x)
        return np.stack([x[..., 1], -x[..., 0] + np.asarray(u)[..., 0]], axis=-1)

    def vdp_G(x: Any, u: Any) -> Any:
        x = np.asarray(x)
        g = m * (1.0 - x[..., 0] ** 2) * x[..., 1]
        return np.stack([np.zeros_like(g), g], axis=-1)[..., None]

    pmodel = ParameterAffineModel(
        vdp_f0,
        vdp_G,
        2,
        1,
        1,
        dt,
        continuous=True,
        theta_nominal=[1.0],
        name="van_der_pol_parameter_affine",
    )
    system: ExampleSystem = _make(
        name="van_der_pol",
        model=model,
        x_lb=x_lb,
        x_ub=x_ub,
        u_lb=u_lb,
        u_ub=u_ub,
        w_bound=w_bound,
        Q=np.eye(2),
        R=[[0.1]],
        horizon=horizon,
        x0=[0.3, -0.2],
        initial_states={
            "near": [0.3, -0.2],
            "far": [2.0, 2.0],
            "cold": [-1.5, 0.0],
        },
        steady_inputs={"cold": [-1.5]},
        state_names=("x1", "x2"),
        state_units=("-", "-"),
        input_names=("u",),
        input_units=("-",),
        disturbance_meaning=f"additive on both discrete states, E = I, |w_i| <= {w_bound:g}",
        open_loop_stable=False,
        parameter_model=pmodel,
        description=f"forced Van der Pol oscillator, mu={m:g}, target the unstable origin, "
        f"RK4 dt={dt:g}",
        reference="B. van der Pol, On relaxation-oscillations, Philosophical Magazine 2(11):"
        "978-992, 1926; H. K. Khalil, Nonlinear Systems, 3rd ed., Prentice Hall 2002, "
        "Example 2.6",
    )
    return system


# ----------------------------------------------------------------------------------------------
# kinematic car
# ----------------------------------------------------------------------------------------------


def kinematic_car(
    *,
    wheelbase: float = 2.7,
    v_ref: float = 5.0,
    dt: float = 0.1,
    substeps: int = 1,
    w_bound: tuple[float, float, float] = (0.01, 0.002, 0.01),
    horizon: int = 20,
) -> ExampleSystem:
    r"""Kinematic bicycle model keeping the centre line of a straight lane.

    State :math:`x = (e_y, e_\psi, v)`: lateral offset from the centre line [m], heading error
    [rad], speed [m/s] (rear-axle reference point); input :math:`u = (a, \delta)`: longitudinal
    acceleration [m/s^2] and front steering angle [rad], wheelbase :math:`L`:

    .. math::

        \dot e_y = v \sin e_\psi,\qquad \dot e_\psi = \frac{v}{L}\tan\delta,\qquad \dot v = a.

    Target: on the centre line at ``v_ref``, ``u = 0``; its linearization is a chain of
    integrators (not asymptotically stable) and controllable for ``v_ref > 0``. Cold start: the
    car parked 1.5 m off the centre line (:math:`v = 0`, steady at ``u = 0``), where the
    linearization cannot steer. The disturbance is additive on all three states, ``E = I``.
    """
    L = float(wheelbase)

    def kinematic_car_rhs(x: Any, u: Any) -> Any:
        ep, v = x[..., 1], x[..., 2]
        return np.stack([v * np.sin(ep), v / L * np.tan(u[..., 1]), u[..., 0]], axis=-1)

    x_lb = np.array([-3.0, -0.8, -1.0], dtype=float)
    x_ub = np.array([3.0, 0.8, 15.0], dtype=float)
    u_lb = np.array([-4.0, -0.5], dtype=float)
    u_ub = np.array([2.0, 0.5], dtype=float)
    model = NonlinearModel(
        kinematic_car_rhs,
        3,
        2,
        dt,
        continuous=True,
        substeps=substeps,
        name="kinematic_car",
        x_bounds=(x_lb, x_ub),
        u_bounds=(u_lb, u_ub),
    )
    system: ExampleSystem = _make(
        name="kinematic_car",
        model=model,
        x_lb=x_lb,
        x_ub=x_ub,
        u_lb=u_lb,
        u_ub=u_ub,
        w_bound=w_bound,
        Q=np.diag([1.0, 1.0, 0.1]),
        R=np.diag([0.1, 1.0]),
        horizon=horizon,
        x0=[0.3, 0.02, v_ref + 0.2],
        x_ref=[0.0, 0.0, v_ref],
        u_ref=[0.0, 0.0],
        initial_states={
            "near": [0.3, 0.02, v_ref + 0.2],
            "far": [-2.0, 0.3, 8.0],
            "cold": [1.5, 0.0, 0.0],
        },
        steady_inputs={"cold": [0.0, 0.0]},
        state_names=("e_y", "e_psi", "v"),
        state_units=("m", "rad", "m/s"),
        input_names=("a", "delta"),
        input_units=("m/s^2", "rad"),
        disturbance_meaning="additive on the discrete states, E = I, |w| <= "
        f"{tuple(w_bound)} (m, rad, m/s) per sample",
        open_loop_stable=False,
        description=f"kinematic bicycle (L={L:g} m) lane keeping at v_ref={v_ref:g} m/s, "
        f"cold start parked off the centre line, RK4 dt={dt:g} s",
        reference="R. Rajamani, Vehicle Dynamics and Control, 2nd ed., Springer 2012, "
        "section 2.2; J. Kong, M. Pfeiffer, G. Schildbach, F. Borrelli, Kinematic and dynamic "
        "vehicle models for autonomous driving control design, IEEE IV 2015",
    )
    return system


# ----------------------------------------------------------------------------------------------
# planar quadrotor
# ----------------------------------------------------------------------------------------------


def planar_quadrotor(
    *,
    mass: float = 0.468,
    arm: float = 0.225,
    inertia: float = 4.856e-3,
    dt: float = 0.05,
    substeps: int = 1,
    w_bound: tuple[float, float, float] = (0.005, 0.005, 0.02),
    horizon: int = 25,
) -> ExampleSystem:
    r"""Planar quadrotor (PVTOL) in the vertical plane, stabilized at hover.

    State :math:`x = (y, z, \phi, \dot y, \dot z, \dot\phi)` [m, m, rad, m/s, m/s, rad/s]
    (horizontal and vertical position, roll); inputs the two rotor thrusts
    :math:`(F_1, F_2)` [N], at distance ``arm`` from the centre of mass:

    .. math::

        \ddot y = -\frac{F_1 + F_2}{m}\sin\phi,\qquad
        \ddot z = \frac{F_1 + F_2}{m}\cos\phi - g,\qquad
        \ddot\phi = \frac{l\,(F_1 - F_2)}{J}.

    Mass, arm and inertia default to the quadrotor of Luukkonen (2011) (its :math:`I_{xx}`).
    Every hover :math:`(y, z, 0, 0, 0, 0)` at :math:`F_1 = F_2 = m g / 2` is an equilibrium;
    the target is the origin, the cold start a hover 3 m aside and 2 m up. The linearization
    has double integrators (not asymptotically stable). The disturbance acts on the
    velocities: :math:`E = [0; I_3]`, :math:`|w| \le` ``w_bound`` (m/s, m/s, rad/s) per sample.
    """
    m, l, J = float(mass), float(arm), float(inertia)
    hover = 0.5 * m * GRAVITY

    def planar_quadrotor_rhs(x: Any, u: Any) -> Any:
        phi = x[..., 2]
        thrust = (u[..., 0] + u[..., 1]) / m
        return np.stack(
            [
                x[..., 3],
                x[..., 4],
                x[..., 5],
                -thrust * np.sin(phi),
                thrust * np.cos(phi) - GRAVITY,
                (l / J) * (u[..., 0] - u[..., 1]),
            ],
            axis=-1,
        )

    x_lb = np.array([-5.0, -5.0, -np.pi / 3, -3.0, -3.0, -4.0], dtype=float)
    x_ub = np.array([5.0, 5.0, np.pi / 3, 3.0, 3.0, 4.0], dtype=float)
    u_lb = np.array([0.0, 0.0], dtype=float)
    u_ub = np.array([2.0 * hover, 2.0 * hover], dtype=float)
    model = NonlinearModel(
        planar_quadrotor_rhs,
        6,
        2,
        dt,
        continuous=True,
        E=np.vstack([np.zeros((3, 3)), np.eye(3)]),
        substeps=substeps,
        name="planar_quadrotor",
        u_test=[hover, hover],
        x_bounds=(x_lb, x_ub),
        u_bounds=(u_lb, u_ub),
    )
    system: ExampleSystem = _make(
        name="planar_quadrotor",
        model=model,
        x_lb=x_lb,
        x_ub=x_ub,
        u_lb=u_lb,
        u_ub=u_ub,
        w_bound=w_bound,
        Q=np.diag([1.0, 1.0, 1.0, 0.1, 0.1, 0.1]),
        R=0.1 * np.eye(2),
        horizon=horizon,
        x0=[0.2, -0.1, 0.05, 0.0, 0.0, 0.0],
        u_ref=[hover, hover],
        initial_states={
            "near": [0.2, -0.1, 0.05, 0.0, 0.0, 0.0],
            "far": [-3.0, -2.0, 0.3, 1.0, -1.0, 0.0],
            "cold": [3.0, 2.0, 0.0, 0.0, 0.0, 0.0],
        },
        steady_inputs={"cold": [hover, hover]},
        state_names=("y", "z", "phi", "y_dot", "z_dot", "phi_dot"),
        state_units=("m", "m", "rad", "m/s", "m/s", "rad/s"),
        input_names=("F1", "F2"),
        input_units=("N", "N"),
        disturbance_meaning="E = [0; I3]: changes of the three velocities per sample, |w| <= "
        f"{tuple(w_bound)} (m/s, m/s, rad/s)",
        open_loop_stable=False,
        description=f"planar quadrotor (m={m:g} kg, l={l:g} m, J={J:g} kg m^2) at hover, "
        f"RK4 dt={dt:g} s",
        reference="T. Luukkonen, Modelling and control of quadcopter, Aalto University, 2011 "
        "(mass, arm, inertia); R. Tedrake, Underactuated Robotics, MIT course notes, planar "
        "quadrotor",
    )
    return system


# ----------------------------------------------------------------------------------------------
# two tanks
# ----------------------------------------------------------------------------------------------


def two_tank(
    *,
    dt: float = 5.0,
    substeps: int = 1,
    u_ref: float = 3.0,
    u_cold: float = 1.5,
    w_bound: tuple[float, float] = (0.02, 0.02),
    horizon: int = 20,
) -> ExampleSystem:
    r"""Two cascaded tanks with free outflow through an orifice (Torricelli's law).

    A pump with voltage :math:`v` [V] feeds the upper tank, which drains into the lower one:

    .. math::

        A_1 \dot h_1 = k v - a_1\sqrt{2 g h_1},\qquad
        A_2 \dot h_2 = a_1\sqrt{2 g h_1} - a_2\sqrt{2 g h_2},

    levels :math:`h_i` [cm], :math:`g = 981` cm/s^2, and the tank and pump data of
    Johansson's quadruple-tank process (its tanks 3 and 1): :math:`A_1 = A_2 = 28` cm^2,
    :math:`a_1 = a_2 = 0.071` cm^2, :math:`k = 3.33` cm^3/(V s). The steady state at voltage
    :math:`v` is :math:`h_1 = h_2 = (k v / a)^2 / (2 g)`; the target is the one at ``u_ref``,
    the cold start the one at ``u_cold`` (asymptotically stable, like every steady state here).
    The square root makes the model stiff near empty tanks, so X keeps :math:`h_i \ge 1` cm.
    The disturbance is additive on both levels, ``E = I`` [cm per sample].

    Parameter-affine model: the orifice areas enter affinely, with
    :math:`\vartheta_i = a_i / 0.071` (nominal (1, 1)) and
    :math:`G(h) = \begin{bmatrix} -0.071\sqrt{2 g h_1}/A_1 & 0 \\
    0.071\sqrt{2 g h_1}/A_2 & -0.071\sqrt{2 g h_2}/A_2 \end{bmatrix}`, Euler-discretized.
    """
    A1 = A2 = 28.0
    a1 = a2 = 0.071
    k = 3.33
    g = 981.0

    def two_tank_rhs(x: Any, u: Any) -> Any:
        q1 = a1 * np.sqrt(2.0 * g * x[..., 0])
        q2 = a2 * np.sqrt(2.0 * g * x[..., 1])
        return np.stack([(k * u[..., 0] - q1) / A1, (q1 - q2) / A2], axis=-1)

    def level(v: float) -> float:
        return (k * v / a1) ** 2 / (2.0 * g)

    href, hcold = level(u_ref), level(u_cold)
    x_lb = np.array([1.0, 1.0], dtype=float)
    x_ub = np.array([20.0, 20.0], dtype=float)
    u_lb = np.array([0.0], dtype=float)
    u_ub = np.array([6.0], dtype=float)
    model = NonlinearModel(
        two_tank_rhs,
        2,
        1,
        dt,
        continuous=True,
        substeps=substeps,
        name="two_tank",
        x_test=[href, href],
        u_test=[u_ref],
        x_bounds=(x_lb, x_ub),
        u_bounds=(u_lb, u_ub),
    )

    def tank_f0(x: Any, u: Any) -> Any:
        x = np.asarray(x)
        inflow = k * np.asarray(u)[..., 0] / A1
        return np.stack([inflow, np.zeros_like(inflow * x[..., 1])], axis=-1)

    def tank_G(x: Any, u: Any) -> Any:
        x = np.asarray(x)
        q1 = a1 * np.sqrt(2.0 * g * x[..., 0])
        q2 = a2 * np.sqrt(2.0 * g * x[..., 1])
        z = np.zeros_like(q1)
        return np.stack(
            [np.stack([-q1 / A1, z], axis=-1), np.stack([q1 / A2, -q2 / A2], axis=-1)], axis=-2
        )

    pmodel = ParameterAffineModel(
        tank_f0,
        tank_G,
        2,
        1,
        2,
        dt,
        continuous=True,
        theta_nominal=[1.0, 1.0],
        name="two_tank_parameter_affine",
        x_test=[href, href],
        u_test=[u_ref],
    )
    system: ExampleSystem = _make(
        name="two_tank",
        model=model,
        x_lb=x_lb,
        x_ub=x_ub,
        u_lb=u_lb,
        u_ub=u_ub,
        w_bound=w_bound,
        Q=np.eye(2),
        R=[[1.0]],
        horizon=horizon,
        x0=[href + 1.0, href - 0.5],
        x_ref=[href, href],
        u_ref=[u_ref],
        initial_states={
            "near": [href + 1.0, href - 0.5],
            "far": [18.0, 4.0],
            "cold": [hcold, hcold],
        },
        steady_inputs={"cold": [u_cold]},
        state_names=("h1", "h2"),
        state_units=("cm", "cm"),
        input_names=("v",),
        input_units=("V",),
        disturbance_meaning="additive on both levels per sample, E = I, |w| <= "
        f"{tuple(w_bound)} cm",
        open_loop_stable=True,
        parameter_model=pmodel,
        description=f"two cascaded tanks with sqrt outflow, target levels {href:.2f} cm at "
        f"{u_ref:g} V, cold start {hcold:.2f} cm at {u_cold:g} V, RK4 dt={dt:g} s",
        reference="K. H. Johansson, The quadruple-tank process: a multivariable laboratory "
        "process with an adjustable zero, IEEE Trans. Control Systems Technology 8(3):456-465, "
        "2000 (tank, orifice and pump data)",
        extra={"A": (A1, A2), "a": (a1, a2), "k": k, "g": g},
    )
    return system


# ----------------------------------------------------------------------------------------------
# bioreactor
# ----------------------------------------------------------------------------------------------


def bioreactor(
    *,
    dt: float = 0.5,
    substeps: int = 2,
    w_bound: tuple[float, float] = (1e-3, 1e-3),
    horizon: int = 20,
) -> ExampleSystem:
    r"""Continuous bioreactor (chemostat) with substrate inhibition, at its unstable steady state.

    Biomass :math:`x_1` [g/L], substrate :math:`x_2` [g/L], dilution rate :math:`D` [1/h] as
    input, time in hours:

    .. math::

        \dot x_1 = (\mu(x_2) - D)\,x_1,\qquad
        \dot x_2 = D\,(x_{2f} - x_2) - \frac{\mu(x_2)\,x_1}{Y},\qquad
        \mu(x_2) = \frac{\mu_{max} x_2}{k_m + x_2 + k_1 x_2^2},

    with Bequette's data :math:`\mu_{max} = 0.53` 1/h, :math:`k_m = 0.12` g/L,
    :math:`k_1 = 0.4545` L/g, :math:`Y = 0.4`, :math:`x_{2f} = 4` g/L. At :math:`D = 0.3` 1/h
    there are three steady states: wash-out :math:`(0, 4)`, the unstable
    :math:`(0.995103, 1.512243)` (the target) and the stable :math:`(1.530163, 0.174593)`
    (the cold start).

    Parameter-affine model: :math:`\mu_{max}` enters affinely,
    :math:`\dot x = f_0(x, D) + G(x)\,\vartheta` with :math:`\vartheta = \mu_{max}/0.53`
    (nominal 1), :math:`G(x) = 0.53\,\phi(x_2) x_1 (1, -1/Y)^T`,
    :math:`\phi = x_2/(k_m + x_2 + k_1 x_2^2)`, Euler-discretized
    (:class:`~robmpc.models.ParameterAffineModel`). The disturbance is additive on both
    concentrations, ``E = I`` [g/L per sample].
    """
    mu_max, km, k1, Y, x2f = 0.53, 0.12, 0.4545, 0.4, 4.0
    D_ref = 0.3

    def phi(s: Any) -> Any:
        return s / (km + s + k1 * s * s)

    def bioreactor_rhs(x: Any, u: Any) -> Any:
        x1, x2, D = x[..., 0], x[..., 1], u[..., 0]
        growth = mu_max * phi(x2) * x1
        return np.stack([growth - D * x1, D * (x2f - x2) - growth / Y], axis=-1)

    def f0(x: Any, u: Any) -> Any:
        x = np.asarray(x)
        D = np.asarray(u)[..., 0]
        return np.stack([-D * x[..., 0], D * (x2f - x[..., 1])], axis=-1)

    def G(x: Any, u: Any) -> Any:
        x = np.asarray(x)
        growth = mu_max * phi(x[..., 1]) * x[..., 0]
        return np.stack([growth, -growth / Y], axis=-1)[..., None]

    # the two nonzero steady states at D_ref: mu(x2) = D_ref is a quadratic in x2
    roots = np.sort(np.roots([D_ref * k1, D_ref - mu_max, D_ref * km]).real)
    steady = np.array([[Y * (x2f - s), s] for s in roots])  # [stable, unstable]
    target, cold = steady[1], steady[0]
    near = target + np.array([0.05, -0.1])
    x_lb = np.array([0.0, 0.0], dtype=float)
    x_ub = np.array([2.0, 4.0], dtype=float)
    u_lb = np.array([0.0], dtype=float)
    u_ub = np.array([0.6], dtype=float)
    model = NonlinearModel(
        bioreactor_rhs,
        2,
        1,
        dt,
        continuous=True,
        substeps=substeps,
        name="bioreactor",
        x_test=target,
        u_test=[D_ref],
        x_bounds=(x_lb, x_ub),
        u_bounds=(u_lb, u_ub),
    )
    pmodel = ParameterAffineModel(
        f0,
        G,
        2,
        1,
        1,
        dt,
        continuous=True,
        theta_nominal=[1.0],
        name="bioreactor_parameter_affine",
        x_test=target,
        u_test=[D_ref],
    )
    system: ExampleSystem = _make(
        name="bioreactor",
        model=model,
        x_lb=x_lb,
        x_ub=x_ub,
        u_lb=u_lb,
        u_ub=u_ub,
        w_bound=w_bound,
        Q=np.eye(2),
        R=[[1.0]],
        horizon=horizon,
        x0=near,
        x_ref=target,
        u_ref=[D_ref],
        initial_states={
            "near": near,
            "far": [0.5, 3.0],
            "cold": cold,
        },
        steady_inputs={"cold": [D_ref]},
        state_names=("biomass", "substrate"),
        state_units=("g/L", "g/L"),
        input_names=("D",),
        input_units=("1/h",),
        disturbance_meaning="additive on both concentrations per sample, E = I, |w| <= "
        f"{tuple(w_bound)} g/L",
        open_loop_stable=False,
        parameter_model=pmodel,
        description="chemostat with Haldane (substrate-inhibited) growth, target the unstable "
        f"steady state ({target[0]:.4f}, {target[1]:.4f}) at D = 0.3 1/h, cold start the stable "
        f"one ({cold[0]:.4f}, {cold[1]:.4f}), RK4 dt={dt:g} h",
        reference="B. W. Bequette, Process Dynamics: Modeling, Analysis, and Simulation, "
        "Prentice Hall 1998, bioreactor with substrate inhibition; B. W. Bequette, Process "
        "Control: Modeling, Design, and Simulation, Prentice Hall 2003",
        extra={
            "mu_max": mu_max,
            "km": km,
            "k1": k1,
            "Y": Y,
            "x2f": x2f,
            "steady_states": np.vstack([[0.0, x2f], steady]),
        },
    )
    return system
