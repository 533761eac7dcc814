r"""Pendulum on a cart (cart-pole), continuous-time nonlinear, around the upright equilibrium.

State :math:`x = (p, \phi, \dot p, \dot\phi)`: cart position [m], pole angle from upright [rad]
(positive clockwise as seen with the cart moving right), their rates; input: horizontal force
:math:`F` [N] on the cart. Point mass :math:`m` at distance :math:`l` from the frictionless
pivot, cart mass :math:`M`, no friction. From the Lagrangian,

.. math::

    \ddot p = \frac{F + m l \dot\phi^2 \sin\phi - m g \sin\phi\cos\phi}{M + m\sin^2\phi},\qquad
    \ddot \phi = \frac{(M + m) g \sin\phi - F\cos\phi - m l \dot\phi^2 \sin\phi\cos\phi}
                      {l\,(M + m\sin^2\phi)} .

Linearized at the upright equilibrium :math:`x = 0, F = 0`:
:math:`\ddot p = (F - m g \phi)/M`, :math:`\ddot\phi = ((M+m) g \phi - F)/(M l)`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from robmpc.models import NonlinearModel
from robmpc.systems.base import ExampleSystem, _make

__all__ = ["CartpoleParameters", "cartpole", "cartpole_rhs"]


@dataclass(frozen=True)
class CartpoleParameters:
    """Cart mass ``M`` [kg], pole mass ``m`` [kg], pole length ``l`` [m], gravity ``g``."""

    M: float = 1.0
    m: float = 0.1
    l: float = 0.5
    g: float = 9.81

    def linearization(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous-time ``(Ac, Bc)`` at the upright equilibrium (closed form)."""
        M, m, l, g = self.M, self.m, self.l, self.g
        Ac = np.array(
            [
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [0.0, -m * g / M, 0.0, 0.0],
                [0.0, (M + m) * g / (M * l), 0.0, 0.0],
            ]
        )
        Bc = np.array([[0.0], [0.0], [1.0 / M], [-1.0 / (M * l)]])
        return Ac, Bc


def cartpole_rhs(x: Any, u: Any, params: CartpoleParameters | None = None) -> Any:
    """Vector field ``dx/dt`` of the cart-pole, batched over rows (complex-safe)."""
    p = params or CartpoleParameters()
    x = np.asarray(x)
    u = np.asarray(u)
    phi, pdot, phidot, F = x[..., 1], x[..., 2], x[..., 3], u[..., 0]
    s, c = np.sin(phi), np.cos(phi)
    den = p.M + p.m * s**2
    pdd = (F + p.m * p.l * phidot**2 * s - p.m * p.g * s * c) / den
    phidd = ((p.M + p.m) * p.g * s - F * c - p.m * p.l * phidot**2 * s * c) / (p.l * den)
    return np.stack([pdot, phidot, pdd, phidd], axis=-1)


def cartpole(
    *,
    dt: float = 0.05,
    substeps: int = 2,
    params: CartpoleParameters | None = None,
    p_max: float = 1.0,
    phi_max: float = 0.5,
    v_max: float = 2.0,
    omega_max: float = 3.0,
    F_max: float = 10.0,
    w_bound: float = 1e-3,
    horizon: int = 20,
    x0: tuple[float, float, float, float] = (0.0, 0.2, 0.0, 0.0),
) -> ExampleSystem:
    """Cart-pole stabilization at the upright equilibrium as an :class:`ExampleSystem`.

    Parameters
    ----------
    dt : float
        Sampling time [s]; RK4 with ``substeps`` steps per sample.
    params : CartpoleParameters, optional
        Default M = 1 kg, m = 0.1 kg, l = 0.5 m, g = 9.81 m/s^2.
    p_max, phi_max, v_max, omega_max : float
        Box ``|p| <= p_max`` [m], ``|phi| <= phi_max`` [rad], ``|p'| <= v_max`` [m/s],
        ``|phi'| <= omega_max`` [rad/s].
    F_max : float
        ``|F| <= F_max`` [N].
    w_bound : float
        Additive disturbance bound per state and sample.
    horizon : int
    x0 : initial state (default: pole tilted by 0.2 rad, at rest).

    Notes
    -----
    Weights ``Q = diag(1, 10, 0.1, 0.1)``, ``R = 0.01``.
    """
    p = params or CartpoleParameters()

    def cartpole_f(x: Any, u: Any) -> Any:
        return cartpole_rhs(x, u, p)

    model = NonlinearModel(
        cartpole_f, 4, 1, dt, continuous=True, substeps=substeps, name="cartpole"
    )
    xb = np.array([p_max, phi_max, v_max, omega_max], dtype=float)
    system: ExampleSystem = _make(
        name="cartpole",
        model=model,
        x_lb=-xb,
        x_ub=xb,
        u_lb=[-F_max],
        u_ub=[F_max],
        w_bound=w_bound,
        Q=np.diag([1.0, 10.0, 0.1, 0.1]),
        R=[[0.01]],
        horizon=horizon,
        x0=x0,
        initial_states={
            "near": [0.0, 0.05, 0.0, 0.0],
            "far": [0.6, -0.4, 0.0, 0.0],
            "cold": [-0.8 * p_max, 0.0, 0.0, 0.0],
        },
        steady_inputs={"cold": [0.0]},
        state_names=("p", "phi", "p_dot", "phi_dot"),
        state_units=("m", "rad", "m/s", "rad/s"),
        input_names=("F",),
        input_units=("N",),
        disturbance_meaning=f"additive on all four discrete states, E = I, |w_i| <= {w_bound:g}",
        open_loop_stable=False,
        description=f"cart-pole (M={p.M:g}, m={p.m:g}, l={p.l:g}), upright equilibrium, "
        f"RK4 dt={dt:g} s",
        reference="standard frictionless cart-pole (point-mass pole), derived from the Lagrangian",
        extra={"params": p},
    )
    return system
