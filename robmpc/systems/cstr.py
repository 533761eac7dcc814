r"""Exothermic CSTR (Seborg/Henson), docs/theory.md §4.5, in scaled coordinates.

Physical model (first-order exothermic reaction A -> B, coolant temperature :math:`T_c` as
input, time in minutes):

.. math::

    \dot C_A &= \tfrac{q}{V}(C_{Af} - C_A) - k_0 e^{-E/(RT)} C_A ,\\
    \dot T &= \tfrac{q}{V}(T_f - T) + \tfrac{-\Delta H}{\rho c_p} k_0 e^{-E/(RT)} C_A
              + \tfrac{UA}{\rho c_p V}(T_c - T).

=========  =============  ===========  ======================================
symbol     value          units        field of :class:`CSTRParameters`
=========  =============  ===========  ======================================
q          100            L/min        ``q``
V          100            L            ``V``
k0         7.2e10         1/min        ``k0``
E/R        8750           K            ``E_R``
T_f        350            K            ``Tf``
ΔH         -5e4           J/mol        ``dH``
ρ          1000           g/L          ``rho``
c_p        0.239          J/(g K)      ``cp``
UA         5e4            J/(min K)    ``UA``
C_Af       1              mol/L        ``CAf``
=========  =============  ===========  ======================================

**Scaling.** The controller-facing model works in scaled, dimensionless deviations

.. math::

    x_s = \Big(\frac{C_A - 0.5}{0.1},\ \frac{T - 350}{10}\Big),\qquad
    u_s = \frac{T_c - 300}{10},

so that the operating range (:math:`C_A \in [0.3, 0.6]`, :math:`T \in [335, 363]`,
:math:`T_c \in [290, 330]`) maps to numbers of order one. Time stays in minutes. The
operating point :math:`(0.5, 350, 300)` is the origin of the scaled coordinates; it is an
equilibrium within rounding (residual :math:`(3.4\cdot10^{-5}, -7.1\cdot10^{-3})` in physical
units), and the exact equilibrium with :math:`T = 350` K is the target ``x_ref``, ``u_ref``.

**Uncertain parameters.** With :math:`\theta_1 = k_0` and
:math:`\theta_2 = (-\Delta H) k_0 / (\rho c_p)`, normalized by their nominal values
(:math:`\vartheta_i = \theta_i / \theta_i^{nom}`, nominal :math:`\vartheta = (1, 1)`),

.. math::

    \dot x = f_0(x, u) + G(x)\,\mathrm{diag}(\theta^{nom})\,\vartheta,\qquad
    G(x) = \mathrm{diag}(-e^{-E/(RT)} C_A,\ e^{-E/(RT)} C_A),

divided row-wise by the state scale in scaled coordinates; the discrete parameter model is
the forward-Euler step (see :class:`robmpc.models.ParameterAffineModel`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import ValidationError
from robmpc.interval import Interval, Jet
from robmpc.models import NonlinearModel, ParameterAffineModel
from robmpc.systems.base import ExampleSystem, _make

_INTERVAL_TYPES = (Interval, Jet)

__all__ = [
    "CSTRParameters",
    "CSTRSystem",
    "cstr",
    "cstr_equilibrium",
    "cstr_physical",
    "cstr_rhs",
    "cstr_steady_states",
]

FloatArray = NDArray[np.float64]

X_OFFSET = np.array([0.5, 350.0])
X_SCALE = np.array([0.1, 10.0])
U_OFFSET = np.array([300.0])
U_SCALE = np.array([10.0])


@dataclass(frozen=True)
class CSTRParameters:
    """Physical parameters of the CSTR (table in the module docstring)."""

    q: float = 100.0
    V: float = 100.0
    k0: float = 7.2e10
    E_R: float = 8750.0
    Tf: float = 350.0
    dH: float = -5.0e4
    rho: float = 1000.0
    cp: float = 0.239
    UA: float = 5.0e4
    CAf: float = 1.0

    @property
    def theta_nominal(self) -> FloatArray:
        r"""Physical :math:`(\theta_1, \theta_2) = (k_0, (-\Delta H) k_0 / (\rho c_p))`."""
        return np.array([self.k0, -self.dH * self.k0 / (self.rho * self.cp)])

    def rate(self, T: Any) -> Any:
        r"""Rate constant :math:`k(T) = k_0 e^{-E/(RT)}` [1/min]."""
        return self.k0 * np.exp(-self.E_R / T)


def _f0_G(x: Any, u: Any, p: CSTRParameters) -> tuple[Any, Any, Any]:
    """Physical f0 (k, 2) and the two nonzero entries e C_A of G (k,) on a batch."""
    CA, T, Tc = x[..., 0], x[..., 1], u[..., 0]
    a = p.q / p.V
    b = p.UA / (p.rho * p.cp * p.V)
    f0 = np.stack([a * (p.CAf - CA), a * (p.Tf - T) + b * (Tc - T)], axis=-1)
    g = np.exp(-p.E_R / T) * CA
    return f0, g, CA


def cstr_rhs(x: ArrayLike, u: ArrayLike, params: CSTRParameters | None = None) -> Any:
    """Physical vector field ``(dC_A/dt, dT/dt)`` [mol/(L min), K/min]; batched over rows.

    ``x = (C_A, T)``, ``u = (T_c,)``; complex input is allowed (complex-step Jacobians).
    """
    p = params or CSTRParameters()
    xa, ua = np.asarray(x), np.asarray(u)
    f0, g, _ = _f0_G(xa, ua, p)
    th = p.theta_nominal
    return f0 + np.stack([-th[0] * g, th[1] * g], axis=-1)


def cstr_equilibrium(T: float = 350.0, params: CSTRParameters | None = None) -> FloatArray:
    r"""Exact equilibrium :math:`(C_A, T, T_c)` with reactor temperature ``T``.

    :math:`C_A = \frac{q}{V} C_{Af} / (\frac{q}{V} + k(T))` and :math:`T_c` solves
    :math:`\dot T = 0`.
    """
    p = params or CSTRParameters()
    a = p.q / p.V
    b = p.UA / (p.rho * p.cp * p.V)
    k = float(p.rate(T))
    CA = a * p.CAf / (a + k)
    heat = a * (p.Tf - T) + (-p.dH) / (p.rho * p.cp) * k * CA
    Tc = T - heat / b
    return np.array([CA, T, Tc])


def cstr_steady_states(Tc: float, params: CSTRParameters | None = None) -> FloatArray:
    r"""All steady states :math:`(C_A, T)` at the coolant temperature ``Tc``, sorted by T.

    Along the equilibrium curve :math:`C_A(T) = \frac{q}{V} C_{Af} / (\frac{q}{V} + k(T))`,
    the coolant temperature that holds :math:`T` is :math:`T_c(T)` of
    :func:`cstr_equilibrium`; the steady states at ``Tc`` are the roots of
    :math:`T_c(T) - T_c` on 250..600 K, bracketed on a grid and refined by Brent's method.
    The classic parameters at :math:`T_c = 300` K give three: the low steady state
    :math:`(0.877, 324.5)`, the unstable middle one :math:`(0.5, 350)` and a high one.

    Returns
    -------
    ndarray, shape (m, 2)
    """
    from scipy.optimize import brentq

    p = params or CSTRParameters()
    a = p.q / p.V
    b = p.UA / (p.rho * p.cp * p.V)

    def gap(T: Any) -> Any:
        k = p.rate(T)
        CA = a * p.CAf / (a + k)
        return T - (a * (p.Tf - T) + (-p.dH) / (p.rho * p.cp) * k * CA) / b - Tc

    grid = np.linspace(250.0, 600.0, 3501)
    r = gap(grid)
    roots = []
    for i in np.flatnonzero(np.sign(r[:-1]) != np.sign(r[1:])):
        T = brentq(gap, grid[i], grid[i + 1], xtol=1e-13, rtol=4 * np.finfo(float).eps)
        roots.append(cstr_equilibrium(T, p)[:2])
    return np.array(roots).reshape(-1, 2)


@dataclass(frozen=True, eq=False, kw_only=True)
class CSTRSystem(ExampleSystem):
    """:class:`ExampleSystem` of the CSTR plus its physical model, scaling and parameter model.

    Attributes
    ----------
    params : CSTRParameters
    physical_model : NonlinearModel
        RK4 model in physical units (x = (C_A [mol/L], T [K]), u = T_c [K]).
    parameter_model : ParameterAffineModel
        Scaled coordinates, normalized parameters (nominal (1, 1)), Euler-discretized.
    x_offset, x_scale, u_offset, u_scale : ndarray
        ``x_s = (x - x_offset) / x_scale``, ``u_s = (u - u_offset) / u_scale``.
    physical_bounds : dict
        ``{"C_A": (lo, hi), "T": (lo, hi), "T_c": (lo, hi)}``.
    vector_field_jacobian : callable
        ``(xs, us) -> (A (k, 2, 2), B (k, 2, 1))``, the analytic Jacobians of the scaled
        vector field ``model.f`` (batched like ``model.f``).
    """

    params: CSTRParameters
    physical_model: NonlinearModel
    parameter_model: ParameterAffineModel
    x_offset: FloatArray
    x_scale: FloatArray
    u_offset: FloatArray
    u_scale: FloatArray
    physical_bounds: dict[str, tuple[float, float]]
    vector_field_jacobian: Callable[[Any, Any], tuple[Any, Any]]

    def to_scaled_state(self, x: ArrayLike) -> FloatArray:
        """Physical ``(C_A, T)`` (or rows of them) to scaled states."""
        return (np.asarray(x, dtype=float) - self.x_offset) / self.x_scale

    def to_physical_state(self, xs: ArrayLike) -> FloatArray:
        """Scaled states to physical ``(C_A [mol/L], T [K])``."""
        return np.asarray(xs, dtype=float) * self.x_scale + self.x_offset

    def to_scaled_input(self, u: ArrayLike) -> FloatArray:
        """Physical ``T_c`` [K] to the scaled input (keeps the input's shape)."""
        return (np.asarray(u, dtype=float) - self.u_offset[0]) / self.u_scale[0]

    def to_physical_input(self, us: ArrayLike) -> FloatArray:
        """Scaled input to physical ``T_c`` [K]."""
        return np.asarray(us, dtype=float) * self.u_scale[0] + self.u_offset[0]

    def rhs_physical(self, x: ArrayLike, u: ArrayLike) -> Any:
        """Physical vector field; see :func:`cstr_rhs`."""
        return cstr_rhs(x, u, self.params)


def cstr(
    *,
    dt: float = 0.1,
    substeps: int = 1,
    params: CSTRParameters | None = None,
    CA_bounds: tuple[float, float] = (0.0, 1.0),
    T_bounds: tuple[float, float] = (300.0, 400.0),
    Tc_bounds: tuple[float, float] = (290.0, 330.0),
    w_bound: float | ArrayLike = 0.01,
    horizon: int = 20,
    x0_physical: tuple[float, float] = (0.3, 335.0),
    analytic_jacobian: bool = False,
) -> CSTRSystem:
    r"""The CSTR of docs/theory.md §4.5 as an :class:`ExampleSystem` in scaled coordinates.

    Parameters
    ----------
    dt : float
        Sampling time in minutes (RK4 step ``dt / substeps``).
    substeps : int
        RK4 steps per sample.
    params : CSTRParameters, optional
        Physical parameters (default: the table of the module docstring).
    CA_bounds, T_bounds, Tc_bounds : (lo, hi)
        Physical box constraints. ``T_bounds`` defaults to a loose (300, 400) K box; the
        temperature constraint :math:`T \le 351` K of the tube studies is
        ``cstr(T_bounds=(300.0, 351.0))``. ``Tc_bounds`` default :math:`290 \le T_c \le 330`.
    w_bound : float or (2,)
        Additive disturbance bound in *scaled* states per sample (0.01 = 0.001 mol/L and
        0.1 K).
    horizon : int
    x0_physical : (C_A, T)
        Initial state in physical units (default (0.3, 335), one of the book's starts).
    analytic_jacobian : bool
        Give ``model`` the analytic Jacobian of the scaled vector field
        (:attr:`CSTRSystem.vector_field_jacobian`), propagated through RK4 by the chain rule,
        instead of complex-step Jacobians of the RK4 map. Both are exact to rounding; the
        complex-step batch is the faster of the two in numpy (4 vector-field calls on 3 k
        complex points, against 4 field and 4 Jacobian calls plus the sensitivity products on
        k points), so it is the default.

    Returns
    -------
    CSTRSystem
        ``model`` is the scaled RK4 :class:`NonlinearModel` (nx = 2, nu = 1, nw = 2);
        ``Q = I``, ``R = 0.1`` in scaled units.
    """
    p = params or CSTRParameters()
    for nm, (lo, hi) in (
        ("CA_bounds", CA_bounds),
        ("T_bounds", T_bounds),
        ("Tc_bounds", Tc_bounds),
    ):
        if not lo < hi:
            raise ValidationError(f"{nm} must satisfy lo < hi, got {(lo, hi)}")
    xo, xsc, uo, usc = X_OFFSET.copy(), X_SCALE.copy(), U_OFFSET.copy(), U_SCALE.copy()
    th_nom = p.theta_nominal

    # the scaled vector field with the constants folded in (one exp, no temporaries beyond
    # the columns); the same numbers as cstr_rhs(x, u) / x_scale up to rounding
    a = p.q / p.V
    b = p.UA / (p.rho * p.cp * p.V)
    s0, s1, su = float(xsc[0]), float(xsc[1]), float(usc[0])
    o0, o1, ou = float(xo[0]), float(xo[1]), float(uo[0])
    k1, k2 = float(th_nom[0]), float(th_nom[1])
    E = p.E_R
    # dC_s/dt = c0 - a C_s - (k1 / s0) e C ; dT_s/dt = c1 - (a + b) T_s + b su / s1 u_s
    #           + (k2 / s1) e C   with C = o0 + s0 C_s, T = o1 + s1 T_s, e = exp(-E / T)
    c0 = a * (p.CAf - o0) / s0
    c1 = (a * (p.Tf - o1) + b * (ou - o1)) / s1
    bu = b * su / s1
    ab = a + b
    r0, r1 = k1 / s0, k2 / s1

    # e C = s0 e (C_s + o0 / s0), -E / T = (-E / s1) / (T_s + o1 / s1): fewer array operations
    mE1, o1s, o0s = -E / s1, o1 / s1, o0 / s0
    q0, q1 = r0 * s0, r1 * s0

    def cstr_scaled_generic(xs: Any, us: Any) -> Any:
        """The same field without float buffers (runs on robmpc.interval.Interval and Jet)."""
        x0, x1 = xs[..., 0], xs[..., 1]
        g = np.exp(mE1 / (x1 + o1s)) * (x0 + o0s)
        y0 = c0 - a * x0 - q0 * g
        y1 = c1 - ab * x1 + bu * us[..., 0] + q1 * g
        return np.stack([y0, y1], axis=-1)

    def cstr_scaled(xs: Any, us: Any) -> Any:
        if isinstance(xs, _INTERVAL_TYPES) or isinstance(us, _INTERVAL_TYPES):
            # certified bounds (robmpc.tubes.estimates, method="interval")
            return cstr_scaled_generic(xs, us)
        xs = np.asarray(xs)
        us = np.asarray(us)
        x0, x1 = xs[..., 0], xs[..., 1]
        g = x1 + o1s
        g = np.exp(mE1 / g)
        g *= x0 + o0s  # e (C_s + o0/s0) = e C / s0
        dtype = complex if xs.dtype.kind == "c" or us.dtype.kind == "c" else float
        if xs.shape[:-1] == us.shape[:-1]:
            out = np.empty(xs.shape, dtype=dtype)
        else:
            out = np.empty((*np.broadcast_shapes(xs.shape[:-1], us.shape[:-1]), 2), dtype=dtype)
        y0, y1 = out[..., 0], out[..., 1]
        np.multiply(x0, -a, out=y0)
        y0 += c0
        y0 -= q0 * g
        np.multiply(x1, -ab, out=y1)
        y1 += c1
        y1 += bu * us[..., 0]
        y1 += q1 * g
        return out

    def cstr_scaled_jacobian(xs: Any, us: Any) -> tuple[Any, Any]:
        """Analytic Jacobians (A (k, 2, 2), B (k, 2, 1)) of the scaled vector field."""
        xs = np.asarray(xs, dtype=float)
        us = np.asarray(us, dtype=float)
        C = o0 + s0 * xs[..., 0]
        T = o1 + s1 * xs[..., 1]
        e = np.exp(-E / T)
        # d(e C)/dC_s = s0 e ; d(e C)/dT_s = s1 e C E / T^2
        gC = s0 * e
        gT = (s1 * E) * e * C / (T * T)
        A = np.empty((*xs.shape[:-1], 2, 2))
        A[..., 0, 0] = -a - r0 * gC
        A[..., 0, 1] = -r0 * gT
        A[..., 1, 0] = r1 * gC
        A[..., 1, 1] = r1 * gT - ab
        B = np.zeros((*us.shape[:-1], 2, 1))
        B[..., 1, 0] = bu
        return A, B

    def cstr_f0_scaled(xs: Any, us: Any) -> Any:
        f0, _, _ = _f0_G(xo + xsc * xs, uo + usc * us, p)
        return f0 / xsc

    def cstr_G_scaled(xs: Any, us: Any) -> Any:
        _, g, _ = _f0_G(xo + xsc * xs, uo + usc * us, p)
        z = np.zeros_like(g)
        row0 = np.stack([-th_nom[0] * g / xsc[0], z], axis=-1)
        row1 = np.stack([z, th_nom[1] * g / xsc[1]], axis=-1)
        return np.stack([row0, row1], axis=-2)

    model = NonlinearModel(
        cstr_scaled,
        2,
        1,
        dt,
        continuous=True,
        jacobian=cstr_scaled_jacobian if analytic_jacobian else None,
        substeps=substeps,
        name="cstr_scaled",
    )
    physical = NonlinearModel(
        lambda x, u: cstr_rhs(x, u, p),
        2,
        1,
        dt,
        continuous=True,
        substeps=substeps,
        name="cstr_physical",
        x_test=xo,
        u_test=uo,
    )
    pmodel = ParameterAffineModel(
        cstr_f0_scaled,
        cstr_G_scaled,
        2,
        1,
        2,
        dt,
        continuous=True,
        theta_nominal=np.ones(2),
        name="cstr_parameter_affine",
    )
    eq = cstr_equilibrium(350.0, p)
    low = cstr_steady_states(float(eq[2]), p)[0]
    lo_phys = np.array([CA_bounds[0], T_bounds[0]])
    hi_phys = np.array([CA_bounds[1], T_bounds[1]])
    system: CSTRSystem = _make(
        name="cstr",
        model=model,
        x_lb=(lo_phys - xo) / xsc,
        x_ub=(hi_phys - xo) / xsc,
        u_lb=[(Tc_bounds[0] - uo[0]) / usc[0]],
        u_ub=[(Tc_bounds[1] - uo[0]) / usc[0]],
        w_bound=w_bound,
        Q=np.eye(2),
        R=[[0.1]],
        horizon=horizon,
        x0=(np.asarray(x0_physical, dtype=float) - xo) / xsc,
        x_ref=(eq[:2] - xo) / xsc,
        u_ref=[(eq[2] - uo[0]) / usc[0]],
        initial_states={
            "near": (np.array([0.52, 348.0]) - xo) / xsc,
            "far": (np.array([0.3, 335.0]) - xo) / xsc,
            "far_rich": (np.array([0.7, 335.0]) - xo) / xsc,
            "cold": (low - xo) / xsc,
        },
        steady_inputs={"cold": [(eq[2] - uo[0]) / usc[0]]},
        state_names=("C_A_scaled", "T_scaled"),
        state_units=("0.1 mol/L", "10 K"),
        input_names=("T_c_scaled",),
        input_units=("10 K",),
        disturbance_meaning="additive on the scaled discrete state update, E = I: |w| <= w_bound "
        "per sample (0.01 = 0.001 mol/L and 0.1 K)",
        open_loop_stable=False,
        description="exothermic CSTR, scaled states ((C_A-0.5)/0.1, (T-350)/10), input "
        f"(T_c-300)/10, RK4 dt={dt:g} min; unstable equilibrium (0.5, 350, 300)",
        reference="Seborg/Henson CSTR (docs/theory.md §4.5); Guay, Adetola, DeHaan, Robust and "
        "Adaptive MPC of Nonlinear Systems, IET 2015, ch. 13-14",
        cls=CSTRSystem,
        params=p,
        physical_model=physical,
        parameter_model=pmodel,
        x_offset=xo,
        x_scale=xsc,
        u_offset=uo,
        u_scale=usc,
        physical_bounds={"C_A": tuple(CA_bounds), "T": tuple(T_bounds), "T_c": tuple(Tc_bounds)},
        vector_field_jacobian=cstr_scaled_jacobian,
    )
    return system


def cstr_physical(
    *,
    dt: float = 0.1,
    substeps: int = 1,
    params: CSTRParameters | None = None,
    CA_bounds: tuple[float, float] = (0.0, 1.0),
    T_bounds: tuple[float, float] = (300.0, 400.0),
    Tc_bounds: tuple[float, float] = (290.0, 330.0),
    w_bound: tuple[float, float] = (1e-3, 0.1),
    horizon: int = 20,
) -> ExampleSystem:
    r"""The CSTR of :func:`cstr` in physical, unscaled units, started from its low steady state.

    States :math:`x = (C_A\ [\mathrm{mol/L}], T\ [\mathrm{K}])`, input the coolant
    temperature :math:`T_c` [K], time in minutes, RK4 on the vector field :func:`cstr_rhs`
    (parameters of the module docstring: Seborg, Edgar, Mellichamp; Henson & Seborg). The
    target is the open-loop unstable middle steady state with :math:`T = 350` K
    (:func:`cstr_equilibrium`); the cold start ``"cold"`` is the low steady state at the same
    coolant temperature, :math:`(C_A, T) \approx (0.877, 324.5)` (:func:`cstr_steady_states`).

    The weights are those of :func:`cstr` expressed in physical units,
    :math:`Q = \mathrm{diag}(1/0.1^2, 1/10^2)`, :math:`R = 0.1/10^2`, so both models pose the
    same optimal control problem; the entries of Q span four orders of magnitude, which is
    the point of this entry (a badly scaled, physical-units problem).

    Parameters
    ----------
    dt, substeps, params, CA_bounds, T_bounds, Tc_bounds, horizon
        As in :func:`cstr`.
    w_bound : (2,)
        Disturbance per sample on ``(C_A, T)``: ``x+ = F(x, u) + w``, ``E = I``.

    Returns
    -------
    ExampleSystem
        ``parameter_model`` is the forward-Euler :class:`ParameterAffineModel` in physical
        units with normalized parameters :math:`\vartheta = (k_0, (-\Delta H) k_0 / (\rho c_p))
        / \text{nominal}` (nominal (1, 1)).
    """
    p = params or CSTRParameters()
    for nm, (lo, hi) in (
        ("CA_bounds", CA_bounds),
        ("T_bounds", T_bounds),
        ("Tc_bounds", Tc_bounds),
    ):
        if not lo < hi:
            raise ValidationError(f"{nm} must satisfy lo < hi, got {(lo, hi)}")
    th_nom = p.theta_nominal

    def cstr_physical_rhs(x: Any, u: Any) -> Any:
        return cstr_rhs(x, u, p)

    def f0_phys(x: Any, u: Any) -> Any:
        return _f0_G(np.asarray(x), np.asarray(u), p)[0]

    def G_phys(x: Any, u: Any) -> Any:
        _, g, _ = _f0_G(np.asarray(x), np.asarray(u), p)
        z = np.zeros_like(g)
        row0 = np.stack([-th_nom[0] * g, z], axis=-1)
        row1 = np.stack([z, th_nom[1] * g], axis=-1)
        return np.stack([row0, row1], axis=-2)

    xt, ut = X_OFFSET.copy(), U_OFFSET.copy()
    model = NonlinearModel(
        cstr_physical_rhs,
        2,
        1,
        dt,
        continuous=True,
        substeps=substeps,
        name="cstr_physical",
        x_test=xt,
        u_test=ut,
        x_bounds=([CA_bounds[0], T_bounds[0]], [CA_bounds[1], T_bounds[1]]),
        u_bounds=([Tc_bounds[0]], [Tc_bounds[1]]),
    )
    pmodel = ParameterAffineModel(
        f0_phys,
        G_phys,
        2,
        1,
        2,
        dt,
        continuous=True,
        theta_nominal=np.ones(2),
        name="cstr_physical_parameter_affine",
        x_test=xt,
        u_test=ut,
    )
    eq = cstr_equilibrium(350.0, p)
    low = cstr_steady_states(float(eq[2]), p)[0]
    system: ExampleSystem = _make(
        name="cstr_physical",
        model=model,
        x_lb=[CA_bounds[0], T_bounds[0]],
        x_ub=[CA_bounds[1], T_bounds[1]],
        u_lb=[Tc_bounds[0]],
        u_ub=[Tc_bounds[1]],
        w_bound=w_bound,
        Q=np.diag([1.0 / X_SCALE[0] ** 2, 1.0 / X_SCALE[1] ** 2]),
        R=[[0.1 / U_SCALE[0] ** 2]],
        horizon=horizon,
        x0=low,
        x_ref=eq[:2],
        u_ref=eq[2:],
        initial_states={
            "near": [0.52, 348.0],
            "far": [0.3, 335.0],
            "far_rich": [0.7, 335.0],
            "cold": low,
        },
        steady_inputs={"cold": eq[2:]},
        state_names=("C_A", "T"),
        state_units=("mol/L", "K"),
        input_names=("T_c",),
        input_units=("K",),
        disturbance_meaning="additive on the discrete state update, E = I: |w_C_A| <= "
        f"{w_bound[0]:g} mol/L, |w_T| <= {w_bound[1]:g} K per sample",
        open_loop_stable=False,
        parameter_model=pmodel,
        description="exothermic CSTR in physical units (C_A [mol/L], T [K], T_c [K]), RK4 "
        f"dt={dt:g} min; target the unstable middle steady state (0.5, 350), cold start the "
        f"low steady state ({low[0]:.3f}, {low[1]:.1f})",
        reference="D. E. Seborg, T. F. Edgar, D. A. Mellichamp, Process Dynamics and Control, "
        "Wiley (exothermic CSTR example); M. A. Henson, D. E. Seborg, Nonlinear Process Control, "
        "Prentice Hall 1997, ch. 1",
        extra={"params": p, "steady_states": cstr_steady_states(float(eq[2]), p)},
    )
    return system
