r"""Linear benchmark plants of the problem zoo: motors, aircraft, vehicles, balancing systems.

Every plant is a published continuous-time model :math:`\dot x = A_c x + B_c u + E_c d`,
discretized exactly by zero-order hold (:func:`zoh`): with the input and the physical
disturbance ``d`` held over the sample,

.. math::

    x^+ = A x + B u + E w,\qquad A = e^{A_c \Delta t},\quad
    [B, E] = \int_0^{\Delta t} e^{A_c s}\,ds\,[B_c, E_c],

so ``w`` in W is that physical disturbance (a load torque, a force, a gust) and ``E`` has as
many columns as it has components (one for several plants: a low-rank ``E W``). Where a
plant's disturbance is instead additive on the discrete state, ``E`` is given directly (the
entry's ``disturbance_meaning`` says which). States and inputs are deviations from the
operating point, so the target is ``x_ref = 0``, ``u_ref = 0``.

======================  ==================================================  ==  ==  ==
factory                 plant                                               nx  nu  nw
======================  ==================================================  ==  ==  ==
dc_motor()              DC motor position servo (CTMS data, badly scaled)    3   1   1
aircraft_pitch()        aircraft pitch dynamics (CTMS, Boeing-type data)     3   1   1
afti16()                AFTI-16 longitudinal dynamics (open-loop unstable)   4   2   4
quadrotor_hover()       quadrotor linearized at hover                       12   4   3
cartpole_linear()       cart-pole linearized upright (open-loop unstable)    4   1   1
ball_and_beam()         ball and beam (CTMS), beam acceleration input        4   1   1
======================  ==================================================  ==  ==  ==
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from robmpc.models import LinearModel
from robmpc.systems.base import ExampleSystem, _make
from robmpc.systems.cartpole import CartpoleParameters

__all__ = [
    "afti16",
    "aircraft_pitch",
    "ball_and_beam",
    "cartpole_linear",
    "dc_motor",
    "quadrotor_hover",
    "zoh",
]

FloatArray = NDArray[np.float64]
GRAVITY = 9.81


def zoh(
    Ac: ArrayLike, Bc: ArrayLike, Ec: ArrayLike, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""Zero-order-hold discretization ``(A, B, E)`` of :math:`\dot x = A_c x + B_c u + E_c d`.

    From one matrix exponential (Van Loan),
    :math:`\exp\!\big(\begin{bmatrix} A_c & [B_c\ E_c] \\ 0 & 0 \end{bmatrix}\Delta t\big)
    = \begin{bmatrix} A & [B\ E] \\ 0 & I \end{bmatrix}`.
    """
    Ac = np.asarray(Ac, dtype=float)
    G = np.hstack([np.asarray(Bc, dtype=float), np.asarray(Ec, dtype=float)])
    nx, m = Ac.shape[0], G.shape[1]
    M = np.zeros((nx + m, nx + m))
    M[:nx, :nx] = Ac
    M[:nx, nx:] = G
    Phi = scipy.linalg.expm(M * dt)
    nu = np.asarray(Bc).reshape(nx, -1).shape[1]
    return Phi[:nx, :nx], Phi[:nx, nx : nx + nu], Phi[:nx, nx + nu :]


def steady_state(model: LinearModel, u: ArrayLike) -> FloatArray:
    """The steady state ``x = A x + B u`` held by the constant input ``u`` (least squares)."""
    A, B = model.A, model.B
    x, *_ = np.linalg.lstsq(np.eye(model.nx) - A, B @ np.asarray(u, dtype=float), rcond=None)
    return x


def _linear(
    *,
    name: str,
    Ac: FloatArray,
    Bc: FloatArray,
    dt: float,
    Ec: FloatArray | None = None,
    E: FloatArray | None = None,
    x_max: ArrayLike,
    u_max: ArrayLike,
    x_min: ArrayLike | None = None,
    u_min: ArrayLike | None = None,
    initial_states: Mapping[str, ArrayLike],
    steady_inputs: Mapping[str, ArrayLike],
    extra_data: Mapping[str, Any] | None = None,
    **more: Any,
) -> ExampleSystem:
    """ZOH-discretize (``Ec`` given) or take the discrete ``E``, and assemble the entry."""
    if Ec is not None:
        A, B, Ed = zoh(Ac, Bc, Ec, dt)
    else:
        A, B, _ = zoh(Ac, Bc, np.zeros((Ac.shape[0], 0)), dt)
        Ed = np.asarray(E, dtype=float)
    model = LinearModel(A, B, Ed, dt=dt)
    xu = np.asarray(x_max, dtype=float)
    uu = np.asarray(u_max, dtype=float)
    xl = -xu if x_min is None else np.asarray(x_min, dtype=float)
    ul = -uu if u_min is None else np.asarray(u_min, dtype=float)
    rho = float(max(abs(np.linalg.eigvals(A))))
    system: ExampleSystem = _make(
        name=name,
        model=model,
        x_lb=xl,
        x_ub=xu,
        u_lb=ul,
        u_ub=uu,
        x0=initial_states["near"],
        initial_states=initial_states,
        steady_inputs=steady_inputs,
        open_loop_stable=rho < 1.0 - 1e-9,
        extra={"Ac": Ac, "Bc": Bc, "Ec": Ec, "dt": dt, **(extra_data or {})},
        **more,
    )
    return system


# ----------------------------------------------------------------------------------------------
# DC motor position
# ----------------------------------------------------------------------------------------------


def dc_motor(
    *,
    dt: float = 0.005,
    horizon: int = 20,
    V_max: float = 12.0,
    w_bound: float = 2e-4,
) -> ExampleSystem:
    r"""DC motor position servo with the armature inductance (CTMS data; badly scaled).

    State :math:`(\theta, \omega, i)` [rad, rad/s, A], input the armature voltage :math:`V`
    [V], disturbance a load torque :math:`\tau_L` [N m]:

    .. math::

        \dot\theta = \omega,\qquad J\dot\omega = -b\omega + K i - \tau_L,\qquad
        L\,\dot i = -K\omega - R i + V,

    with :math:`J = 3.2284\cdot10^{-6}` kg m^2, :math:`b = 3.5077\cdot10^{-6}` N m s,
    :math:`K = 0.0274` N m/A = V s/rad, :math:`R = 4` Ohm, :math:`L = 2.75\cdot10^{-6}` H.
    :math:`A_c` has entries from 1 to :math:`R/L \approx 1.5\cdot10^6`; the electrical
    mode is far faster than the sample (it is exactly zero-order held). Transfer function
    :math:`\theta(s)/V(s) = K / (s((Js + b)(Ls + R) + K^2))`. The load torque enters through
    :math:`E_c = (0, -1/J, 0)^T` (``E`` of shape (3, 1)). Every position at rest is a steady
    state at :math:`V = 0`; the cold start is :math:`\theta = 3` rad.
    """
    J, b, K, R, L = 3.2284e-6, 3.5077e-6, 0.0274, 4.0, 2.75e-6
    Ac = np.array([[0.0, 1.0, 0.0], [0.0, -b / J, K / J], [0.0, -K / L, -R / L]])
    Bc = np.array([[0.0], [0.0], [1.0 / L]])
    Ec = np.array([[0.0], [-1.0 / J], [0.0]])
    return _linear(
        name="dc_motor",
        Ac=Ac,
        Bc=Bc,
        Ec=Ec,
        dt=dt,
        x_max=[4.0, 200.0, 5.0],
        u_max=[V_max],
        w_bound=w_bound,
        Q=np.diag([1.0, 1e-3, 0.0]),
        R=[[1e-3]],
        horizon=horizon,
        initial_states={
            "near": [0.3, 0.0, 0.0],
            "far": [-3.5, 50.0, 0.0],
            "cold": [3.0, 0.0, 0.0],
        },
        steady_inputs={"cold": [0.0]},
        state_names=("theta", "omega", "i"),
        state_units=("rad", "rad/s", "A"),
        input_names=("V",),
        input_units=("V",),
        disturbance_meaning=f"load torque tau_L [N m] held over the sample, |tau_L| <= "
        f"{w_bound:g}, E = ZOH of (0, -1/J, 0)'",
        description=f"DC motor position servo (CTMS parameters), ZOH dt={dt:g} s",
        reference="W. Messner, D. Tilbury et al., Control Tutorials for MATLAB and Simulink "
        "(CTMS), University of Michigan: DC Motor Position, System Modeling",
    )


# ----------------------------------------------------------------------------------------------
# aircraft pitch
# ----------------------------------------------------------------------------------------------


def aircraft_pitch(
    *,
    dt: float = 0.05,
    horizon: int = 20,
    delta_max: float = 0.35,
    w_bound: float = 0.01,
) -> ExampleSystem:
    r"""Longitudinal pitch dynamics of a transport aircraft in cruise (CTMS Aircraft Pitch).

    State :math:`(\alpha, q, \theta)`: angle of attack [rad], pitch rate [rad/s], pitch angle
    [rad]; input the elevator deflection :math:`\delta` [rad]:

    .. math::

        \dot x = \begin{bmatrix} -0.313 & 56.7 & 0 \\ -0.0139 & -0.426 & 0 \\ 0 & 56.7 & 0
        \end{bmatrix} x + \begin{bmatrix} 0.232 \\ 0.0203 \\ 0 \end{bmatrix}\delta,

    whose transfer function is :math:`\theta(s)/\delta(s) = (1.151 s + 0.1774) /
    (s^3 + 0.739 s^2 + 0.921 s)` (the published one). The disturbance is a vertical gust
    acting on the angle of attack, :math:`E_c = (1, 0, 0)^T` [rad/s] (``E`` of shape (3, 1)).
    Steady states: :math:`(0, 0, \theta)` at :math:`\delta = 0`; cold start
    :math:`\theta = 0.4` rad.
    """
    Ac = np.array([[-0.313, 56.7, 0.0], [-0.0139, -0.426, 0.0], [0.0, 56.7, 0.0]])
    Bc = np.array([[0.232], [0.0203], [0.0]])
    Ec = np.array([[1.0], [0.0], [0.0]])
    return _linear(
        name="aircraft_pitch",
        Ac=Ac,
        Bc=Bc,
        Ec=Ec,
        dt=dt,
        x_max=[0.3, 0.5, 0.5],
        u_max=[delta_max],
        w_bound=w_bound,
        Q=np.diag([1.0, 1.0, 10.0]),
        R=[[1.0]],
        horizon=horizon,
        initial_states={
            "near": [0.0, 0.0, 0.05],
            "far": [0.05, 0.0, -0.45],
            "cold": [0.0, 0.0, 0.4],
        },
        steady_inputs={"cold": [0.0]},
        state_names=("alpha", "q", "theta"),
        state_units=("rad", "rad/s", "rad"),
        input_names=("delta",),
        input_units=("rad",),
        disturbance_meaning=f"gust rate on the angle of attack [rad/s] held over the sample, "
        f"|w| <= {w_bound:g}, E = ZOH of (1, 0, 0)'",
        description=f"aircraft pitch (CTMS), ZOH dt={dt:g} s",
        reference="W. Messner, D. Tilbury et al., Control Tutorials for MATLAB and Simulink "
        "(CTMS): Aircraft Pitch, System Modeling (data of a Boeing commercial aircraft)",
    )


# ----------------------------------------------------------------------------------------------
# AFTI-16
# ----------------------------------------------------------------------------------------------


def afti16(
    *,
    dt: float = 0.05,
    horizon: int = 10,
    w_bound: float | ArrayLike = (0.01, 0.001, 0.001, 0.001),
) -> ExampleSystem:
    r"""AFTI-16 longitudinal dynamics (Kapasouris, Athans, Stein; Bemporad's MPC example).

    States :math:`x = (u, \alpha, q, \theta)` (forward speed, angle of attack, pitch rate,
    pitch angle; in the units of the original model, speed [ft/s], angles [deg], rate
    [deg/s]), inputs the elevator and flaperon angles [deg]:

    .. math::

        A_c = \begin{bmatrix} -0.0151 & -60.5651 & 0 & -32.174 \\
                              -0.0001 & -1.3411 & 0.9929 & 0 \\
                               0.00018 & 43.2541 & -0.86939 & 0 \\
                               0 & 0 & 1 & 0 \end{bmatrix},\quad
        B_c = \begin{bmatrix} -2.516 & -13.136 \\ -0.1689 & -0.2514 \\
                              -17.251 & -1.5766 \\ 0 & 0 \end{bmatrix},

    sampled at 0.05 s, inputs :math:`|u_i| \le 25` deg, angle of attack
    :math:`|\alpha| \le 0.5` deg (Bemporad's output constraint). Open-loop unstable
    (a real pole near +5.5). Entries of :math:`A_c` span six orders of magnitude. Added bounds
    make X compact: :math:`|u| \le 100`, :math:`|q| \le 20`, :math:`|\theta| \le 20`.
    The disturbance is additive on the discrete states, ``E = I``. Steady states
    :math:`x = -A_c^{-1} B_c u` have :math:`q = 0` and a speed gain of thousands of ft/s per
    degree of input; the cold start is the one with :math:`u = -60` ft/s and
    :math:`\alpha = 0.3` deg (inputs about (1.0, -2.2) deg).
    """
    Ac = np.array(
        [
            [-0.0151, -60.5651, 0.0, -32.174],
            [-0.0001, -1.3411, 0.9929, 0.0],
            [0.00018, 43.2541, -0.86939, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]
    )
    Bc = np.array([[-2.516, -13.136], [-0.1689, -0.2514], [-17.251, -1.5766], [0.0, 0.0]])
    # steady states x = -Ac^{-1} Bc u: the speed gain is thousands of ft/s per degree, so
    # the cold start is the one with speed -60 ft/s and angle of attack 0.3 deg
    gain = -np.linalg.solve(Ac, Bc)
    u_cold = np.linalg.solve(gain[:2], [-60.0, 0.3])
    x_cold = gain @ u_cold
    return _linear(
        name="afti16",
        Ac=Ac,
        Bc=Bc,
        E=np.eye(4),
        dt=dt,
        x_max=[100.0, 0.5, 20.0, 20.0],
        u_max=[25.0, 25.0],
        w_bound=w_bound,
        Q=np.diag([1e-4, 100.0, 1e-2, 1.0]),
        R=1e-2 * np.eye(2),
        horizon=horizon,
        initial_states={
            "near": [0.0, 0.0, 0.0, 1.0],
            "far": [0.0, 0.0, 0.0, -15.0],
            "cold": x_cold,
        },
        steady_inputs={"cold": u_cold},
        state_names=("u", "alpha", "q", "theta"),
        state_units=("ft/s", "deg", "deg/s", "deg"),
        input_names=("elevator", "flaperon"),
        input_units=("deg", "deg"),
        disturbance_meaning="additive on the discrete states, E = I, |w| <= "
        f"{tuple(np.broadcast_to(w_bound, 4))} per sample",
        description=f"AFTI-16 aircraft, longitudinal, ZOH dt={dt:g} s; open-loop unstable",
        reference="P. Kapasouris, M. Athans, G. Stein, Design of feedback control systems for "
        "unstable plants with saturating actuators, IFAC Symp. Nonlinear Control System "
        "Design, 1990, pp. 302-307; A. Bemporad, A. Casavola, E. Mosca, IEEE TAC 42(3):"
        "340-349, 1997 (the MPC Toolbox / Hybrid Toolbox afti16 example)",
    )


# ----------------------------------------------------------------------------------------------
# quadrotor at hover
# ----------------------------------------------------------------------------------------------


def quadrotor_hover(
    *,
    mass: float = 0.468,
    inertia: tuple[float, float, float] = (4.856e-3, 4.856e-3, 8.801e-3),
    dt: float = 0.05,
    horizon: int = 20,
    w_bound: float = 0.005,
) -> ExampleSystem:
    r"""Quadrotor linearized at hover (small angles, ZYX Euler angles).

    State :math:`(x, y, z, \phi, \theta, \psi, \dot x, \dot y, \dot z, p, q, r)` [m, rad,
    m/s, rad/s], inputs the thrust deviation from hover :math:`\Delta T` [N] and the body
    torques :math:`(\tau_\phi, \tau_\theta, \tau_\psi)` [N m]. At hover
    (:math:`T = m g`), :math:`\ddot x = g\theta`, :math:`\ddot y = -g\phi`,
    :math:`\ddot z = \Delta T / m`, :math:`\dot p = \tau_\phi / I_{xx}` and so on: twelve
    integrators (not asymptotically stable). Mass and inertias of Luukkonen (2011). The
    disturbance is a wind acceleration on the three velocities, :math:`E_c = [0; 0; I_3; 0]`
    [m/s^2] (``E`` of shape (12, 3)). Every hover position is a steady state at ``u = 0``;
    the cold start hovers at (2, -2, 1) m.
    """
    Ixx, Iyy, Izz = inertia
    Ac = np.zeros((12, 12))
    Ac[0:3, 6:9] = np.eye(3)
    Ac[3:6, 9:12] = np.eye(3)
    Ac[6, 4] = GRAVITY
    Ac[7, 3] = -GRAVITY
    Bc = np.zeros((12, 4))
    Bc[8, 0] = 1.0 / mass
    Bc[9, 1], Bc[10, 2], Bc[11, 3] = 1.0 / Ixx, 1.0 / Iyy, 1.0 / Izz
    Ec = np.zeros((12, 3))
    Ec[6:9] = np.eye(3)
    far = np.zeros(12)
    far[:3] = [-2.5, 2.5, -2.0]
    cold = np.zeros(12)
    cold[:3] = [2.0, -2.0, 1.0]
    near = np.zeros(12)
    near[:3] = [0.2, -0.1, 0.1]
    pos, ang, vel, rate = 3.0, 0.5, 2.0, 3.0
    return _linear(
        name="quadrotor_hover",
        Ac=Ac,
        Bc=Bc,
        Ec=Ec,
        dt=dt,
        x_max=[pos] * 3 + [ang] * 3 + [vel] * 3 + [rate] * 3,
        u_max=[3.0, 0.1, 0.1, 0.05],
        w_bound=w_bound,
        Q=np.diag([1.0] * 3 + [0.1] * 3 + [0.1] * 3 + [0.01] * 3),
        R=np.diag([0.1, 10.0, 10.0, 10.0]),
        horizon=horizon,
        initial_states={"near": near, "far": far, "cold": cold},
        steady_inputs={"cold": np.zeros(4)},
        state_names=("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r"),
        state_units=("m",) * 3 + ("rad",) * 3 + ("m/s",) * 3 + ("rad/s",) * 3,
        input_names=("dT", "tau_phi", "tau_theta", "tau_psi"),
        input_units=("N", "N m", "N m", "N m"),
        disturbance_meaning=f"wind acceleration on (vx, vy, vz) [m/s^2] held over the sample, "
        f"|w_i| <= {w_bound:g}, E = ZOH of [0; 0; I3; 0]",
        description=f"quadrotor linearized at hover (m={mass:g} kg), ZOH dt={dt:g} s",
        reference="T. Luukkonen, Modelling and control of quadcopter, Aalto University, 2011 "
        "(model and parameters); S. Bouabdallah, Design and control of quadrotors with "
        "application to autonomous flying, EPFL thesis, 2007",
    )


# ----------------------------------------------------------------------------------------------
# cart-pole, linearized
# ----------------------------------------------------------------------------------------------


def cartpole_linear(
    *,
    dt: float = 0.05,
    horizon: int = 20,
    F_max: float = 10.0,
    w_bound: float = 0.2,
) -> ExampleSystem:
    r"""The cart-pole of :func:`robmpc.systems.cartpole` linearized at the upright equilibrium.

    :math:`\ddot p = (F - m g \phi)/M`, :math:`\ddot\phi = ((M + m) g \phi - F)/(M l)`
    (:meth:`CartpoleParameters.linearization`), M = 1 kg, m = 0.1 kg, l = 0.5 m;
    open-loop unstable (continuous poles :math:`\pm\sqrt{(M+m) g/(M l)}`). The disturbance
    is a horizontal force on the cart [N], :math:`E_c = B_c` (``E`` of shape (4, 1)). Every
    upright rest position is a steady state at ``F = 0``; the cold start is
    :math:`p = -0.8` m.
    """
    Ac, Bc = CartpoleParameters().linearization()
    return _linear(
        name="cartpole_linear",
        Ac=Ac,
        Bc=Bc,
        Ec=Bc.copy(),
        dt=dt,
        x_max=[1.0, 0.5, 2.0, 3.0],
        u_max=[F_max],
        w_bound=w_bound,
        Q=np.diag([1.0, 10.0, 0.1, 0.1]),
        R=[[0.01]],
        horizon=horizon,
        initial_states={
            "near": [0.0, 0.05, 0.0, 0.0],
            "far": [0.6, -0.3, 0.0, 0.0],
            "cold": [-0.8, 0.0, 0.0, 0.0],
        },
        steady_inputs={"cold": [0.0]},
        state_names=("p", "phi", "p_dot", "phi_dot"),
        state_units=("m", "rad", "m/s", "rad/s"),
        input_names=("F",),
        input_units=("N",),
        disturbance_meaning=f"horizontal force on the cart [N] held over the sample, |w| <= "
        f"{w_bound:g}, E = ZOH of B_c",
        description=f"cart-pole linearized upright (M=1, m=0.1, l=0.5), ZOH dt={dt:g} s",
        reference="frictionless cart-pole linearized upright; e.g. K. J. Astrom, R. M. Murray, "
        "Feedback Systems, Princeton 2008, Example 2.1 (balance systems)",
    )


# ----------------------------------------------------------------------------------------------
# ball and beam
# ----------------------------------------------------------------------------------------------


def ball_and_beam(
    *,
    dt: float = 0.05,
    horizon: int = 20,
    w_bound: float = 0.002,
) -> ExampleSystem:
    r"""Ball rolling on a beam, beam angular acceleration as input (CTMS Ball & Beam).

    State :math:`(r, \dot r, \alpha, \dot\alpha)`: ball position [m], its speed [m/s], beam
    angle [rad], its rate [rad/s]; input :math:`\ddot\alpha` [rad/s^2]. Linearized at the
    level beam, :math:`\ddot r = \frac{m g}{J/R^2 + m}\,\alpha` with the CTMS data
    :math:`m = 0.111` kg, :math:`R = 0.015` m, :math:`J = 9.99\cdot10^{-6}` kg m^2,
    :math:`g = 9.8` m/s^2 (coefficient 7.0; CTMS's :math:`P(s) = 0.21/s^2` from the gear angle
    is this times :math:`d/L = 0.03`). Four integrators (not asymptotically stable). The
    disturbance is a push on the ball [m/s^2], :math:`E_c = (0, 1, 0, 0)^T` (``E`` of shape
    (4, 1)). Every ball position on the level beam is a steady state at zero input; the cold
    start is :math:`r = 0.3` m.
    """
    m, Rb, J, g = 0.111, 0.015, 9.99e-6, 9.8
    a = m * g / (J / Rb**2 + m)
    Ac = np.array(
        [[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, a, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]]
    )
    Bc = np.array([[0.0], [0.0], [0.0], [1.0]])
    Ec = np.array([[0.0], [1.0], [0.0], [0.0]])
    return _linear(
        name="ball_and_beam",
        Ac=Ac,
        Bc=Bc,
        Ec=Ec,
        dt=dt,
        x_max=[0.5, 1.0, 0.3, 2.0],
        u_max=[5.0],
        w_bound=w_bound,
        Q=np.diag([10.0, 1.0, 1.0, 0.1]),
        R=[[0.1]],
        horizon=horizon,
        initial_states={
            "near": [0.05, 0.0, 0.0, 0.0],
            "far": [-0.4, 0.2, 0.0, 0.0],
            "cold": [0.3, 0.0, 0.0, 0.0],
        },
        steady_inputs={"cold": [0.0]},
        state_names=("r", "r_dot", "alpha", "alpha_dot"),
        state_units=("m", "m/s", "rad", "rad/s"),
        input_names=("alpha_ddot",),
        input_units=("rad/s^2",),
        disturbance_meaning=f"push on the ball [m/s^2] held over the sample, |w| <= "
        f"{w_bound:g}, E = ZOH of (0, 1, 0, 0)'",
        description=f"ball and beam (CTMS), ZOH dt={dt:g} s",
        reference="W. Messner, D. Tilbury et al., Control Tutorials for MATLAB and Simulink "
        "(CTMS): Ball & Beam, System Modeling",
    )
