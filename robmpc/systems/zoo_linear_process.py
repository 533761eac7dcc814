r"""Linear process plants of the problem zoo: tanks, a paper machine headbox, a building.

Same conventions as :mod:`robmpc.systems.zoo_linear`: published continuous-time models,
zero-order hold (:func:`~robmpc.systems.zoo_linear.zoh`), deviation variables (target
``x_ref = 0``, ``u_ref = 0``), and ``E`` either the ZOH image of a physical disturbance input or
given directly on the discrete state (each entry's ``disturbance_meaning`` says which).

======================  ==================================================  ==  ==  ==
factory                 plant                                               nx  nu  nw
======================  ==================================================  ==  ==  ==
quadruple_tank()        Johansson's quadruple-tank process at P- (linear)    4   2   4
paper_machine()         paper machine headbox (Ying, Rao, Sun 1992)          4   2   1
building_thermal()      two-zone building, RC network (physical units)       4   2   1
======================  ==================================================  ==  ==  ==
"""

from __future__ import annotations

import numpy as np

from robmpc.models import LinearModel, LinearParameterAffineModel
from robmpc.systems.base import ExampleSystem
from robmpc.systems.zoo_linear import _linear, steady_state, zoh

__all__ = ["building_thermal", "paper_machine", "quadruple_tank"]


# ----------------------------------------------------------------------------------------------
# quadruple tank
# ----------------------------------------------------------------------------------------------


def quadruple_tank(
    *,
    dt: float = 10.0,
    horizon: int = 20,
    w_bound: float = 0.01,
) -> ExampleSystem:
    r"""Johansson's quadruple-tank process linearized at its minimum-phase operating point P-.

    Levels :math:`h_1..h_4` [cm] (tanks 1, 2 at the bottom, 3, 4 on top), pump voltages
    :math:`v_1, v_2` [V], valve splits :math:`\gamma_1, \gamma_2`. Linearized at
    :math:`h^0`, :math:`v^0`, in deviations :math:`x = h - h^0`, :math:`u = v - v^0`:

    .. math::

        \dot x = \begin{bmatrix} -1/T_1 & 0 & A_3/(A_1 T_3) & 0 \\
                                 0 & -1/T_2 & 0 & A_4/(A_2 T_4) \\
                                 0 & 0 & -1/T_3 & 0 \\ 0 & 0 & 0 & -1/T_4 \end{bmatrix} x
                 + \begin{bmatrix} \gamma_1 k_1/A_1 & 0 \\ 0 & \gamma_2 k_2/A_2 \\
                                   0 & (1-\gamma_2) k_2/A_3 \\ (1-\gamma_1) k_1/A_4 & 0
                   \end{bmatrix} u,
        \qquad T_i = \frac{A_i}{a_i}\sqrt{\frac{2 h_i^0}{g}},

    with the paper's data: :math:`A = (28, 32, 28, 32)` cm^2, :math:`a = (0.071, 0.057, 0.071,
    0.057)` cm^2, :math:`g = 981` cm/s^2, and at P-: :math:`h^0 = (12.4, 12.7, 1.8, 1.4)` cm,
    :math:`v^0 = (3, 3)` V, :math:`k = (3.33, 3.35)` cm^3/(V s),
    :math:`\gamma = (0.70, 0.60)`, giving :math:`T \approx (62, 90, 23, 30)` s. X keeps the
    levels in [0.5, 20] cm, U the voltages in [0, 6] V. The disturbance is additive on the
    discrete levels, ``E = I`` [cm per sample]. The cold start is the steady state with both
    pumps 0.7 V below :math:`v^0` (drained tanks).

    Parameter-affine model (:class:`~robmpc.models.LinearParameterAffineModel`): the pump
    constants relative to nominal, :math:`\vartheta_j = k_j / k_j^0` (nominal (1, 1)), scale the
    columns of :math:`B_c` and therefore exactly those of the zero-order-hold B:
    :math:`B(\vartheta) = \vartheta_1 b_1 e_1^T + \vartheta_2 b_2 e_2^T`.
    """
    Ar = np.array([28.0, 32.0, 28.0, 32.0])
    a = np.array([0.071, 0.057, 0.071, 0.057])
    g = 981.0
    h0 = np.array([12.4, 12.7, 1.8, 1.4])
    k1, k2 = 3.33, 3.35
    g1, g2 = 0.70, 0.60
    T = Ar / a * np.sqrt(2.0 * h0 / g)
    Ac = np.diag(-1.0 / T)
    Ac[0, 2] = Ar[2] / (Ar[0] * T[2])
    Ac[1, 3] = Ar[3] / (Ar[1] * T[3])
    Bc = np.array(
        [
            [g1 * k1 / Ar[0], 0.0],
            [0.0, g2 * k2 / Ar[1]],
            [0.0, (1.0 - g2) * k2 / Ar[2]],
            [(1.0 - g1) * k1 / Ar[3], 0.0],
        ]
    )
    u_cold = np.array([-0.7, -0.7])
    A, B, _ = zoh(Ac, Bc, np.zeros((4, 0)), dt)
    x_cold = steady_state(LinearModel(A, B), u_cold)
    # pump constants k_j scale column j of Bc, hence of the ZOH B (linear in Bc)
    pmodel = LinearParameterAffineModel(
        A,
        np.zeros_like(B),
        [np.zeros_like(A), np.zeros_like(A)],
        [np.outer(B[:, 0], [1.0, 0.0]), np.outer(B[:, 1], [0.0, 1.0])],
        E=np.eye(4),
        dt=dt,
        theta_nominal=[1.0, 1.0],
    )
    return _linear(
        name="quadruple_tank",
        Ac=Ac,
        Bc=Bc,
        E=np.eye(4),
        dt=dt,
        x_min=0.5 - h0,
        x_max=20.0 - h0,
        u_min=[-3.0, -3.0],
        u_max=[3.0, 3.0],
        w_bound=w_bound,
        Q=np.diag([1.0, 1.0, 0.1, 0.1]),
        R=0.1 * np.eye(2),
        horizon=horizon,
        initial_states={
            "near": [0.5, -0.5, 0.1, -0.1],
            "far": [6.0, -8.0, 2.0, 0.5],
            "cold": x_cold,
        },
        steady_inputs={"cold": u_cold},
        parameter_model=pmodel,
        state_names=("h1", "h2", "h3", "h4"),
        state_units=("cm",) * 4,
        input_names=("v1", "v2"),
        input_units=("V", "V"),
        disturbance_meaning=f"additive on the discrete levels, E = I, |w_i| <= {w_bound:g} cm "
        "per sample",
        description=f"quadruple tank at P- (minimum phase), deviations from h0 = {tuple(h0)} cm, "
        f"v0 = (3, 3) V, ZOH dt={dt:g} s",
        reference="K. H. Johansson, The quadruple-tank process: a multivariable laboratory "
        "process with an adjustable zero, IEEE Trans. Control Systems Technology 8(3):456-465, "
        "2000",
        extra_data={"T": T, "h0": h0, "gamma": (g1, g2), "k": (k1, k2), "kc": 0.5},
    )


# ----------------------------------------------------------------------------------------------
# paper machine headbox
# ----------------------------------------------------------------------------------------------


def paper_machine(
    *,
    dt: float = 2.0,
    horizon: int = 10,
    w_bound: float = 0.5,
) -> ExampleSystem:
    r"""Paper machine headbox (Ying, Rao, Sun 1992), as in the MATLAB MPC Toolbox example.

    States (normalized deviations): feed-tank level :math:`H_1`, headbox level :math:`H_2`,
    feed-tank stock consistency :math:`N_1`, headbox consistency :math:`N_2`; inputs the stock
    flow :math:`G_p` and the white-water flow :math:`G_w`; time in minutes:

    .. math::

        \dot x = \begin{bmatrix} -1.93 & 0 & 0 & 0 \\ 0.394 & -0.426 & 0 & 0 \\
                                 0 & 0 & -0.63 & 0 \\ 0.82 & -0.784 & 0.413 & -0.426
                 \end{bmatrix} x
                 + \begin{bmatrix} 1.274 & 1.274 \\ 0 & 0 \\ 1.34 & -0.65 \\ 0 & 0
                   \end{bmatrix} u + \begin{bmatrix} 0 \\ 0 \\ 0.203 \\ 0\end{bmatrix} N_p,

    where the stock-consistency disturbance :math:`N_p` is the disturbance ``w``
    (``E`` of shape (4, 1)). Open-loop stable
    (poles -1.93, -0.63, -0.426 twice). The example samples at 2 min with input bounds
    :math:`|u_i| \le 10`; the states are bounded here by :math:`|x_i| \le 10` (our choice) and
    weighted on the outputs :math:`H_2, N_2` of the example plus a small weight on the rest.
    The cold start is the steady state at :math:`u = (2, -2)`.
    """
    Ac = np.array(
        [
            [-1.93, 0.0, 0.0, 0.0],
            [0.394, -0.426, 0.0, 0.0],
            [0.0, 0.0, -0.63, 0.0],
            [0.82, -0.784, 0.413, -0.426],
        ]
    )
    Bc = np.array([[1.274, 1.274], [0.0, 0.0], [1.34, -0.65], [0.0, 0.0]])
    Ec = np.array([[0.0], [0.0], [0.203], [0.0]])
    u_cold = np.array([2.0, -2.0])
    A, B, _ = zoh(Ac, Bc, Ec, dt)
    x_cold = steady_state(LinearModel(A, B), u_cold)
    return _linear(
        name="paper_machine",
        Ac=Ac,
        Bc=Bc,
        Ec=Ec,
        dt=dt,
        x_max=[10.0] * 4,
        u_max=[10.0, 10.0],
        w_bound=w_bound,
        Q=np.diag([0.1, 1.0, 0.1, 1.0]),
        R=0.36 * np.eye(2),
        horizon=horizon,
        initial_states={
            "near": [0.2, 0.5, -0.3, 0.4],
            "far": [-5.0, 6.0, 5.0, -6.0],
            "cold": x_cold,
        },
        steady_inputs={"cold": u_cold},
        state_names=("H1", "H2", "N1", "N2"),
        state_units=("-",) * 4,
        input_names=("Gp", "Gw"),
        input_units=("-", "-"),
        disturbance_meaning=f"stock consistency N_p held over the sample, |N_p| <= {w_bound:g}, "
        "E = ZOH of (0, 0, 0.203, 0)'",
        description=f"paper machine headbox, ZOH dt={dt:g} min",
        reference="Y. Ying, M. Rao, Y. Sun, Bilinear control strategy for paper-making process, "
        "Chemical Engineering Communications 111(1):13-28, 1992 (as in the MATLAB MPC Toolbox "
        "paper machine example)",
    )


# ----------------------------------------------------------------------------------------------
# building thermal model
# ----------------------------------------------------------------------------------------------


def building_thermal(
    *,
    dt: float = 900.0,
    horizon: int = 24,
    w_bound: float = 0.5,
    Q_max: float = 6000.0,
) -> ExampleSystem:
    r"""Two heated zones of a building as a thermal RC network, in physical units.

    Each zone :math:`i` has an air node :math:`T_{a,i}` (capacity :math:`C_a`) and a thermal
    mass node :math:`T_{m,i}` (walls, floor; :math:`C_m`); the air exchanges heat with its mass
    (resistance :math:`R_{am}`), the outdoor air :math:`T_o` (windows and ventilation,
    :math:`R_{ao}`) and the other zone (:math:`R_{12}`); the mass with the outdoors
    (:math:`R_{mo}`); heaters inject :math:`\dot Q_i` [W] into the air:

    .. math::

        C_a \dot T_{a,i} = \frac{T_{m,i} - T_{a,i}}{R_{am}} + \frac{T_o - T_{a,i}}{R_{ao}}
                         + \frac{T_{a,j} - T_{a,i}}{R_{12}} + \dot Q_i,\qquad
        C_m \dot T_{m,i} = \frac{T_{a,i} - T_{m,i}}{R_{am}} + \frac{T_o - T_{m,i}}{R_{mo}}.

    Values of realistic magnitude chosen by us (the structure is the usual lumped RC model
    of building MPC): :math:`C_a = 2\cdot10^6` J/K, :math:`C_m = 2\cdot10^7` J/K,
    :math:`R_{am} = 2\cdot10^{-3}`, :math:`R_{ao} = 10^{-2}`, :math:`R_{mo} = 5\cdot10^{-3}`,
    :math:`R_{12} = 5\cdot10^{-3}` K/W. States are deviations [K] from the operating point
    (air at 21 °C, outdoor at 5 °C, masses at their steady temperature); inputs are the heating
    powers' deviations [W] from the nominal heating that holds it, with
    :math:`0 \le \dot Q_i \le` ``Q_max``. B has entries of order 1e-4 K/W and R is of order
    1e-6 per W^2: a badly scaled problem. The disturbance is the outdoor temperature's
    deviation [K], :math:`E_c` its column of conductances over capacities (``E`` of shape
    (4, 1)). The cold start is the steady state with both heaters at 75 % of nominal power.
    """
    Ca, Cm = 2e6, 2e7
    Ram, Rao, Rmo, R12 = 2e-3, 1e-2, 5e-3, 5e-3
    # state (Ta1, Ta2, Tm1, Tm2)
    Ac = np.zeros((4, 4))
    for i, j in ((0, 1), (1, 0)):
        Ac[i, i] = -(1.0 / Ram + 1.0 / Rao + 1.0 / R12) / Ca
        Ac[i, j] = 1.0 / (R12 * Ca)
        Ac[i, 2 + i] = 1.0 / (Ram * Ca)
        Ac[2 + i, i] = 1.0 / (Ram * Cm)
        Ac[2 + i, 2 + i] = -(1.0 / Ram + 1.0 / Rmo) / Cm
    Bc = np.vstack([np.eye(2) / Ca, np.zeros((2, 2))])
    Ec = np.array([[1.0 / (Rao * Ca)], [1.0 / (Rao * Ca)], [1.0 / (Rmo * Cm)], [1.0 / (Rmo * Cm)]])
    # nominal heating: the steady power that holds 21 °C inside at 5 °C outside (per zone,
    # the losses to the outdoors through the windows and through the mass in series)
    dT = 16.0
    Q0 = dT / Rao + dT / (Ram + Rmo)
    u_cold = np.array([-0.25 * Q0, -0.25 * Q0])
    A, B, _ = zoh(Ac, Bc, Ec, dt)
    x_cold = steady_state(LinearModel(A, B), u_cold)
    return _linear(
        name="building_thermal",
        Ac=Ac,
        Bc=Bc,
        Ec=Ec,
        dt=dt,
        x_min=[-6.0, -6.0, -15.0, -15.0],
        x_max=[5.0, 5.0, 15.0, 15.0],
        u_min=[-Q0, -Q0],
        u_max=[Q_max - Q0, Q_max - Q0],
        w_bound=w_bound,
        Q=np.diag([1.0, 1.0, 0.0, 0.0]),
        R=1e-6 * np.eye(2),
        horizon=horizon,
        initial_states={
            "near": [0.5, -0.3, 0.0, 0.0],
            "far": [-4.0, 3.0, -3.0, 2.0],
            "cold": x_cold,
        },
        steady_inputs={"cold": u_cold},
        state_names=("T_air_1", "T_air_2", "T_mass_1", "T_mass_2"),
        state_units=("K",) * 4,
        input_names=("Q_1", "Q_2"),
        input_units=("W", "W"),
        disturbance_meaning=f"outdoor temperature deviation [K] held over the sample, |T_o - 5 C| "
        f"<= {w_bound:g} K, E = ZOH of its column of conductances over capacities",
        description=f"two-zone building RC model, nominal heating {Q0:.0f} W per zone, ZOH "
        f"dt={dt:g} s",
        reference="lumped RC building models as in F. Oldewurtel et al., Use of model "
        "predictive control and weather forecasts for energy efficient building climate "
        "control, Energy and Buildings 45:15-27, 2012; M. M. Gouda, S. Danaher, "
        "C. P. Underwood, Building thermal model reduction using nonlinear constrained "
        "optimization, Building and Environment 37(12):1255-1265, 2002 (parameters ours)",
        extra_data={"Q0": Q0, "C": (Ca, Cm), "R": (Ram, Rao, Rmo, R12)},
    )
