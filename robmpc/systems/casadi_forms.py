r"""CasADi forms of the example plants: the same systems with a :class:`CasadiModel`.

Each constructor takes the keywords of its numpy counterpart, builds that system, and returns it
with ``model`` replaced by :func:`robmpc.models.casadi.from_casadi` of the same equations written
in CasADi symbols (same ``dt``, ``substeps``, RK4, ``E`` and bounds). Constraints, weights,
references and ``extra`` are those of the numpy system, so the two forms are interchangeable in
every controller; their maps and Jacobians agree to rounding (the tests check 1e-12).

Needs the optional dependency casadi (``pip install 'robmpc[casadi]'``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from robmpc.exceptions import DimensionError, ValidationError
from robmpc.models.casadi import CasadiModel, from_casadi
from robmpc.models.casadi_parameter_affine import parameter_affine_from_casadi
from robmpc.systems.base import ExampleSystem
from robmpc.systems.cartpole import CartpoleParameters, cartpole
from robmpc.systems.cstr import CSTRSystem, cstr
from robmpc.systems.zoo_nonlinear import GRAVITY, planar_quadrotor

__all__ = ["cartpole_casadi", "cstr_casadi", "planar_quadrotor_casadi", "with_casadi_model"]


def with_casadi_model(system: ExampleSystem, model: CasadiModel, **replace: Any) -> Any:
    """``system`` with its ``model`` (and the fields in ``replace``) replaced.

    The dimensions and ``dt`` of the new model must be those of the old one.
    """
    old = system.model
    for attr in ("nx", "nu", "nw", "dt"):
        if getattr(old, attr) != getattr(model, attr):
            raise DimensionError(
                f"{system.name}: the CasADi model has {attr}={getattr(model, attr)}, the "
                f"system's model {getattr(old, attr)}"
            )
    return dataclasses.replace(system, model=model, **replace)


def _casadi() -> Any:
    try:
        import casadi
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("the CasADi forms need casadi: pip install 'robmpc[casadi]'") from exc
    return casadi


def _casadi_model_like(
    system: ExampleSystem,
    rhs: Any,
    x: Any,
    u: Any,
    name: str,
    compile: bool | None,
    **keywords: Any,
) -> CasadiModel:
    """:func:`from_casadi` of the vector field ``rhs`` with the settings of ``system.model``.

    Continuous time, integrated by RK4 with the numpy model's ``dt``, ``substeps`` and ``E``;
    the state and input bounds of ``system``; ``keywords`` (e.g. ``u_test``) go on to
    :func:`from_casadi`.
    """
    m = system.model
    return from_casadi(
        rhs,
        x=x,
        u=u,
        dt=m.dt,
        continuous=True,
        substeps=m.substeps,
        E=m.E,
        name=name,
        x_bounds=(system.x_lb, system.x_ub),
        u_bounds=(system.u_lb, system.u_ub),
        compile=compile,
        **keywords,
    )


def cstr_casadi(*, compile: bool | None = None, **kwargs: Any) -> CSTRSystem:
    r"""The scaled CSTR of :func:`robmpc.systems.cstr` with a :class:`CasadiModel`.

    The scaled vector field (docs/theory.md §4.5) in CasADi symbols: with
    :math:`C = o_0 + s_0 x_0`, :math:`T = o_1 + s_1 x_1`, :math:`T_c = o_u + s_u u`,

    .. math::

        \dot x_0 = \frac{1}{s_0}\left(\tfrac qV (C_{Af} - C) - \theta_1 e^{-E/T} C\right),\qquad
        \dot x_1 = \frac{1}{s_1}\left(\tfrac qV (T_f - T) + \tfrac{UA}{\rho c_p V}(T_c - T)
                   + \theta_2 e^{-E/T} C\right),

    integrated by RK4 like the numpy model. ``parameter_model`` is replaced too, by the
    :class:`~robmpc.models.casadi_parameter_affine.CasadiParameterAffineModel` of the same
    :math:`f_0` and :math:`G = \operatorname{diag}(-\theta_1 e^{-E/T} C / s_0,\
    \theta_2 e^{-E/T} C / s_1)` (nominal :math:`\theta = (1, 1)`). ``analytic_jacobian`` is
    not accepted (the Jacobians come from automatic differentiation); ``compile`` goes to
    :func:`~robmpc.models.casadi.from_casadi`; the other keywords are those of ``cstr``.
    """
    if "analytic_jacobian" in kwargs:
        raise ValidationError("cstr_casadi: analytic_jacobian does not apply (AD Jacobians)")
    ca = _casadi()
    system = cstr(**kwargs)
    p = system.params
    xo, xsc = system.x_offset, system.x_scale
    uo, usc = system.u_offset, system.u_scale
    th = p.theta_nominal
    a = p.q / p.V
    b = p.UA / (p.rho * p.cp * p.V)
    x = ca.SX.sym("x", 2)
    u = ca.SX.sym("u", 1)
    C = float(xo[0]) + float(xsc[0]) * x[0]
    T = float(xo[1]) + float(xsc[1]) * x[1]
    Tc = float(uo[0]) + float(usc[0]) * u[0]
    g = ca.exp(-p.E_R / T) * C
    rhs = ca.vertcat(
        (a * (p.CAf - C) - float(th[0]) * g) / float(xsc[0]),
        (a * (p.Tf - T) + b * (Tc - T) + float(th[1]) * g) / float(xsc[1]),
    )
    model = _casadi_model_like(system, rhs, x, u, "cstr_scaled_casadi", compile)
    f0 = ca.vertcat(
        a * (p.CAf - C) / float(xsc[0]), (a * (p.Tf - T) + b * (Tc - T)) / float(xsc[1])
    )
    G = ca.SX.zeros(2, 2)
    G[0, 0] = -float(th[0]) * g / float(xsc[0])
    G[1, 1] = float(th[1]) * g / float(xsc[1])
    pm = system.parameter_model
    pmodel = parameter_affine_from_casadi(
        f0,
        G,
        x=x,
        u=u,
        dt=pm.dt,
        continuous=pm.continuous,
        E=pm.E,
        theta_nominal=pm.theta_nominal,
        name="cstr_parameter_affine_casadi",
        compile=compile,
    )
    result: CSTRSystem = with_casadi_model(system, model, parameter_model=pmodel)
    return result


def cartpole_casadi(*, compile: bool | None = None, **kwargs: Any) -> ExampleSystem:
    r"""The cart-pole of :func:`robmpc.systems.cartpole` with a :class:`CasADi model <CasadiModel>`.

    The vector field of :func:`robmpc.systems.cartpole.cartpole_rhs` in CasADi symbols
    (:math:`s = \sin\phi`, :math:`c = \cos\phi`, :math:`d = M + m s^2`):

    .. math::

        \ddot p = \frac{F + m l \dot\phi^2 s - m g s c}{d},\qquad
        \ddot\phi = \frac{(M + m) g s - F c - m l \dot\phi^2 s c}{l d},

    integrated by RK4 with the numpy model's ``dt`` and ``substeps``. ``compile`` goes to
    :func:`~robmpc.models.casadi.from_casadi`; the other keywords are those of ``cartpole``.
    """
    ca = _casadi()
    system = cartpole(**kwargs)
    p: CartpoleParameters = system.extra["params"]
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 1)
    phi, pdot, phidot, F = x[1], x[2], x[3], u[0]
    s, c = ca.sin(phi), ca.cos(phi)
    den = p.M + p.m * s**2
    pdd = (F + p.m * p.l * phidot**2 * s - p.m * p.g * s * c) / den
    phidd = ((p.M + p.m) * p.g * s - F * c - p.m * p.l * phidot**2 * s * c) / (p.l * den)
    rhs = ca.vertcat(pdot, phidot, pdd, phidd)
    model = _casadi_model_like(system, rhs, x, u, "cartpole_casadi", compile)
    return with_casadi_model(system, model)


def planar_quadrotor_casadi(
    *,
    mass: float = 0.468,
    arm: float = 0.225,
    inertia: float = 4.856e-3,
    compile: bool | None = None,
    **kwargs: Any,
) -> ExampleSystem:
    r"""The planar quadrotor of :func:`robmpc.systems.planar_quadrotor` with a CasADi model.

    The vector field in CasADi symbols (:math:`x = (y, z, \phi, \dot y, \dot z, \dot\phi)`,
    :math:`u = (F_1, F_2)`),

    .. math::

        \ddot y = -\frac{F_1 + F_2}{m}\sin\phi,\qquad
        \ddot z = \frac{F_1 + F_2}{m}\cos\phi - g,\qquad
        \ddot\phi = \frac{l\,(F_1 - F_2)}{J},

    integrated by RK4 like the numpy model (nx = 6, nu = 2). ``compile`` goes to
    :func:`~robmpc.models.casadi.from_casadi`; the other keywords are those of
    ``planar_quadrotor``.
    """
    ca = _casadi()
    system = planar_quadrotor(mass=mass, arm=arm, inertia=inertia, **kwargs)
    m, l, J = float(mass), float(arm), float(inertia)
    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 2)
    thrust = (u[0] + u[1]) / m
    rhs = ca.vertcat(
        x[3],
        x[4],
        x[5],
        -thrust * ca.sin(x[2]),
        thrust * ca.cos(x[2]) - GRAVITY,
        (l / J) * (u[0] - u[1]),
    )
    model = _casadi_model_like(
        system, rhs, x, u, "planar_quadrotor_casadi", compile, u_test=system.model.u_test
    )
    return with_casadi_model(system, model)
