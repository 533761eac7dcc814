"""Ready-made example plants with their constraint sets, weights and horizons.

:func:`catalog` lists every plant of the problem zoo (kind, dimensions, stability, reference)
without building anything; :func:`load` builds one by name. Each factory returns a frozen
:class:`ExampleSystem` bundle: the model plus the sets as plain arrays (``H x <= h`` pairs
and boxes); :meth:`ExampleSystem.state_set` & co. turn them into
:class:`robmpc.sets.Polytope` objects on demand.

Public names
------------
:class:`ExampleSystem`
    The bundle: model, constraints, disturbance box, weights ``Q, R``, horizon, ``x0``,
    target ``x_ref, u_ref``, description and reference.
:func:`catalog`, :class:`CatalogEntry`, :func:`load`
    Every plant of the zoo described without building it (name, kind, ``nx, nu, nw``,
    parameter-affine, open-loop stable, reference, factory); build one by name.
:func:`box_constraints`
    The rows ``(H, h)`` of a box ``lb <= x <= ub`` (infinite bounds give no row).

Linear plants:

:func:`double_integrator`
    The tube-MPC example of Mayne et al. 2005 (docs/theory.md §E2).
:func:`oscillating_masses`
    A chain of masses and springs (Wang & Boyd 2010 style), zero-order hold.
:func:`dc_motor`, :func:`aircraft_pitch`, :func:`ball_and_beam`
    DC motor position servo with armature inductance (badly scaled), transport aircraft
    pitch in cruise, ball and beam (CTMS data).
:func:`afti16`
    AFTI-16 longitudinal dynamics (Kapasouris, Athans, Stein; Bemporad's MPC example).
:func:`quadrotor_hover`, :func:`cartpole_linear`
    A quadrotor linearized at hover; the cart-pole linearized upright.
:func:`quadruple_tank`, :func:`paper_machine`, :func:`building_thermal`
    Johansson's quadruple-tank process (minimum-phase point), a paper machine headbox
    (Ying, Rao, Sun 1992), two heated building zones as a thermal RC network.

Nonlinear plants (RK4 of a vector field):

:func:`cstr`, :class:`CSTRSystem`, :class:`CSTRParameters`
    The exothermic CSTR of docs/theory.md §4.5 in scaled coordinates; its bundle (with the
    physical model, scaling and parameter-affine model) and physical parameters.
:func:`cstr_physical`
    The CSTR in physical units, cold start at the low steady state.
:func:`cartpole`, :class:`CartpoleParameters`
    A pendulum on a cart at its upright equilibrium; its masses, length and gravity.
:func:`pendulum_drag`, :func:`van_der_pol`, :func:`kinematic_car`
    A torque-driven pendulum with quadratic drag held upright, the forced Van der Pol
    oscillator at its unstable focus, a kinematic bicycle keeping a lane's centre line.
:func:`planar_quadrotor`, :func:`two_tank`, :func:`bioreactor`
    A planar quadrotor (PVTOL) at hover, two cascaded tanks with orifice outflow, a
    chemostat with substrate inhibition at its unstable steady state.
"""

from __future__ import annotations

from robmpc.systems.base import ExampleSystem, box_constraints
from robmpc.systems.cartpole import CartpoleParameters, cartpole
from robmpc.systems.catalog import CatalogEntry, catalog, load
from robmpc.systems.cstr import CSTRParameters, CSTRSystem, cstr, cstr_physical
from robmpc.systems.double_integrator import double_integrator
from robmpc.systems.masses import oscillating_masses
from robmpc.systems.zoo_linear import (
    afti16,
    aircraft_pitch,
    ball_and_beam,
    cartpole_linear,
    dc_motor,
    quadrotor_hover,
)
from robmpc.systems.zoo_linear_process import (
    building_thermal,
    paper_machine,
    quadruple_tank,
)
from robmpc.systems.zoo_nonlinear import (
    bioreactor,
    kinematic_car,
    pendulum_drag,
    planar_quadrotor,
    two_tank,
    van_der_pol,
)

__all__ = [
    "CSTRParameters",
    "CSTRSystem",
    "CartpoleParameters",
    "CatalogEntry",
    "ExampleSystem",
    "afti16",
    "aircraft_pitch",
    "ball_and_beam",
    "bioreactor",
    "box_constraints",
    "building_thermal",
    "cartpole",
    "cartpole_linear",
    "catalog",
    "cstr",
    "cstr_physical",
    "dc_motor",
    "double_integrator",
    "kinematic_car",
    "load",
    "oscillating_masses",
    "paper_machine",
    "pendulum_drag",
    "planar_quadrotor",
    "quadrotor_hover",
    "quadruple_tank",
    "two_tank",
    "van_der_pol",
]
