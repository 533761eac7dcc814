"""The catalogue of benchmark plants (the problem zoo): list them, build one by name.

:func:`catalog` lists every plant of :mod:`robmpc.systems` with its kind, dimensions, whether
a parameter-affine model exists, whether it is open-loop stable, and its reference. It builds
nothing (the entries are static data), so it is cheap to call; :meth:`CatalogEntry.build` or
:func:`load` constructs the :class:`~robmpc.systems.ExampleSystem`.

Example
-------
>>> from robmpc.systems import catalog, load
>>> [e.name for e in catalog(kind="nonlinear")][:2]
['cstr', 'cstr_physical']
>>> load("dc_motor").nx
3
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from robmpc.exceptions import ValidationError

__all__ = ["CatalogEntry", "catalog", "load"]


@dataclass(frozen=True)
class CatalogEntry:
    """One plant of the zoo, described without building it.

    Attributes
    ----------
    name : str
        Catalogue name (what :func:`load` takes).
    kind : {"linear", "nonlinear"}
        Class of the prediction model (:class:`~robmpc.models.LinearModel` or
        :class:`~robmpc.models.NonlinearModel`).
    nx, nu, nw : int
        State, input and disturbance dimensions (``nw`` is the number of columns of ``E``).
    parameter_affine : bool
        Whether the built system has a ``parameter_model`` (for the adaptive controllers).
    open_loop_stable : bool
        Whether the discrete model linearized at the target is asymptotically stable.
    reference : str
        Short citation (the built system's ``reference`` has the full one).
    factory : str
        ``"module:function"`` that builds it; ``kwargs`` are passed to it.
    """

    name: str
    kind: str
    nx: int
    nu: int
    nw: int
    parameter_affine: bool
    open_loop_stable: bool
    reference: str
    factory: str
    kwargs: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def build(self, **overrides: Any) -> Any:
        """Build the :class:`~robmpc.systems.ExampleSystem` (factory keywords may be overridden).

        The returned system's ``name`` is the catalogue name.
        """
        module, func = self.factory.split(":")
        fn = getattr(importlib.import_module(module), func)
        system = fn(**{**self.kwargs, **overrides})
        return system if system.name == self.name else replace(system, name=self.name)


def _e(
    name: str,
    kind: str,
    dims: tuple[int, int, int],
    stable: bool,
    reference: str,
    factory: str,
    *,
    parameter_affine: bool = False,
    **kwargs: Any,
) -> CatalogEntry:
    return CatalogEntry(
        name=name,
        kind=kind,
        nx=dims[0],
        nu=dims[1],
        nw=dims[2],
        parameter_affine=parameter_affine,
        open_loop_stable=stable,
        reference=reference,
        factory=factory,
        kwargs=MappingProxyType(dict(kwargs)),
    )


_S = "robmpc.systems"
_LIN = "robmpc.systems.zoo_linear"
_PROC = "robmpc.systems.zoo_linear_process"
_NL = "robmpc.systems.zoo_nonlinear"

_ENTRIES: tuple[CatalogEntry, ...] = (
    # ---- linear ---------------------------------------------------------------------------
    _e(
        "double_integrator",
        "linear",
        (2, 1, 2),
        False,
        "Mayne, Seron, Rakovic, Automatica 2005",
        f"{_S}.double_integrator:double_integrator",
    ),
    _e(
        "oscillating_masses_2",
        "linear",
        (4, 1, 4),
        False,
        "Wang, Boyd, IEEE TCST 2010",
        f"{_S}.masses:oscillating_masses",
        n_masses=2,
        actuators=((0, None),),
    ),
    _e(
        "oscillating_masses_4",
        "linear",
        (8, 2, 8),
        False,
        "Wang, Boyd, IEEE TCST 2010",
        f"{_S}.masses:oscillating_masses",
        n_masses=4,
    ),
    _e("dc_motor", "linear", (3, 1, 1), False, "CTMS, DC Motor Position", f"{_LIN}:dc_motor"),
    _e(
        "aircraft_pitch",
        "linear",
        (3, 1, 1),
        False,
        "CTMS, Aircraft Pitch",
        f"{_LIN}:aircraft_pitch",
    ),
    _e(
        "afti16",
        "linear",
        (4, 2, 4),
        False,
        "Kapasouris, Athans, Stein 1990; Bemporad et al. 1997",
        f"{_LIN}:afti16",
    ),
    _e(
        "quadrotor_hover",
        "linear",
        (12, 4, 3),
        False,
        "Luukkonen 2011",
        f"{_LIN}:quadrotor_hover",
    ),
    _e(
        "cartpole_linear",
        "linear",
        (4, 1, 1),
        False,
        "cart-pole linearized upright; Astrom, Murray 2008",
        f"{_LIN}:cartpole_linear",
    ),
    _e(
        "ball_and_beam",
        "linear",
        (4, 1, 1),
        False,
        "CTMS, Ball & Beam",
        f"{_LIN}:ball_and_beam",
    ),
    _e(
        "quadruple_tank",
        "linear",
        (4, 2, 4),
        True,
        "Johansson, IEEE TCST 2000",
        f"{_PROC}:quadruple_tank",
        parameter_affine=True,
    ),
    _e(
        "paper_machine",
        "linear",
        (4, 2, 1),
        True,
        "Ying, Rao, Sun 1992",
        f"{_PROC}:paper_machine",
    ),
    _e(
        "building_thermal",
        "linear",
        (4, 2, 1),
        True,
        "RC network; Oldewurtel et al. 2012",
        f"{_PROC}:building_thermal",
    ),
    # ---- nonlinear ------------------------------------------------------------------------
    _e(
        "cstr",
        "nonlinear",
        (2, 1, 2),
        False,
        "Seborg et al.; Henson, Seborg 1997 (scaled)",
        f"{_S}.cstr:cstr",
        parameter_affine=True,
    ),
    _e(
        "cstr_physical",
        "nonlinear",
        (2, 1, 2),
        False,
        "Seborg et al.; Henson, Seborg 1997 (physical units)",
        f"{_S}.cstr:cstr_physical",
        parameter_affine=True,
    ),
    _e(
        "cartpole",
        "nonlinear",
        (4, 1, 4),
        False,
        "frictionless cart-pole (Lagrangian)",
        f"{_S}.cartpole:cartpole",
    ),
    _e(
        "pendulum_drag",
        "nonlinear",
        (2, 1, 1),
        False,
        "pendulum with quadratic drag (Astrom, Furuta 2000)",
        f"{_NL}:pendulum_drag",
    ),
    _e(
        "van_der_pol",
        "nonlinear",
        (2, 1, 2),
        False,
        "van der Pol 1926; Khalil 2002",
        f"{_NL}:van_der_pol",
        parameter_affine=True,
    ),
    _e(
        "kinematic_car",
        "nonlinear",
        (3, 2, 3),
        False,
        "Rajamani 2012; Kong et al., IEEE IV 2015",
        f"{_NL}:kinematic_car",
    ),
    _e(
        "planar_quadrotor",
        "nonlinear",
        (6, 2, 3),
        False,
        "Luukkonen 2011 (parameters); Tedrake",
        f"{_NL}:planar_quadrotor",
    ),
    _e(
        "two_tank",
        "nonlinear",
        (2, 1, 2),
        True,
        "Johansson, IEEE TCST 2000 (tank data)",
        f"{_NL}:two_tank",
        parameter_affine=True,
    ),
    _e(
        "bioreactor",
        "nonlinear",
        (2, 1, 2),
        False,
        "Bequette 1998",
        f"{_NL}:bioreactor",
        parameter_affine=True,
    ),
)


def catalog(kind: str | None = None) -> list[CatalogEntry]:
    """All plants of the zoo, linear ones first; nothing is built.

    Parameters
    ----------
    kind : {"linear", "nonlinear"}, optional
        Keep only plants of this kind.

    Returns
    -------
    list of CatalogEntry
    """
    if kind is None:
        return list(_ENTRIES)
    if kind not in ("linear", "nonlinear"):
        raise ValidationError(f'kind must be "linear", "nonlinear" or None, got {kind!r}')
    return [e for e in _ENTRIES if e.kind == kind]


def load(name: str, **overrides: Any) -> Any:
    """Build the plant ``name`` of :func:`catalog` (keywords go to its factory).

    Raises
    ------
    ValidationError
        If ``name`` is not in the catalogue (the message lists close names and all names).
    """
    for e in _ENTRIES:
        if e.name == name:
            return e.build(**overrides)
    names = [e.name for e in _ENTRIES]
    close = difflib.get_close_matches(str(name), names, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise ValidationError(
        f"name {name!r} is not in robmpc.systems.catalog(){hint} Known: {', '.join(names)}"
    )
