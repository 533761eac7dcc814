"""Ready-made example plants with their constraint sets, weights and horizons.

:func:`catalog` lists every plant of the problem zoo (kind, dimensions, stability, reference)
without building anything; :func:`load` builds one by name. Each factory returns a frozen
:class:`ExampleSystem` bundle: the model plus the sets as plain arrays (``H x <= h`` pairs
and boxes); :meth:`ExampleSystem.state_set` & co. turn them into
:class:`robmpc.sets.Polytope` objects on demand.

======================  ============================================================  =======
factory                 plant                                                          model
======================  ============================================================  =======
double_integrator()     tube-MPC example of Mayne et al. 2005 (docs/theory.md §E2)     linear
oscillating_masses()    chain of masses and springs (Wang & Boyd 2010 style), ZOH      linear
cstr()                  exothermic CSTR (docs/theory.md §4.5), scaled, RK4             nonlin.
cartpole()              pendulum on a cart, upright equilibrium, RK4                   nonlin.
cstr_physical()         CSTR in physical units, cold start at the low steady state     nonlin.
zoo_linear              DC motor, aircraft pitch, AFTI-16, quadrotor at hover,         linear
                        cart-pole and ball-and-beam linearizations
zoo_linear_process      quadruple tank, paper machine headbox, building RC model       linear
zoo_nonlinear           pendulum with drag, Van der Pol, kinematic car, planar         nonlin.
                        quadrotor, two tanks, bioreactor
======================  ============================================================  =======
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
