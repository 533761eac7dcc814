"""The example-plant bundle :class:`ExampleSystem` and the helpers every factory uses.

:func:`box_constraints` turns bounds into ``H x <= h`` rows; ``_make`` (private to this
package) checks and freezes the data of one plant and assembles its :class:`ExampleSystem`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_square, as_vector, check_pd, check_psd
from robmpc.exceptions import ValidationError
from robmpc.lqr import dlqr
from robmpc.models import LinearModel, NonlinearModel
from robmpc.sets import Polytope

__all__ = ["ExampleSystem", "box_constraints"]

FloatArray = NDArray[np.float64]
HRep = tuple[FloatArray, FloatArray]


def box_constraints(lb: ArrayLike, ub: ArrayLike) -> HRep:
    """Rows ``(H, h)`` of the box ``lb <= x <= ub``; infinite bounds give no row.

    Upper bounds come first (``+e_i x <= ub_i``), then lower bounds (``-e_i x <= -lb_i``).
    """
    lo = np.asarray(lb, dtype=float).reshape(-1)
    hi = np.asarray(ub, dtype=float).reshape(-1)
    n = lo.size
    eye = np.eye(n)
    rows_u = np.isfinite(hi)
    rows_l = np.isfinite(lo)
    H = np.vstack([eye[rows_u], -eye[rows_l]])
    h = np.concatenate([hi[rows_u], -lo[rows_l]])
    return H, h


def _frozen(*arrays: FloatArray) -> None:
    for a in arrays:
        a.setflags(write=False)


@dataclass(frozen=True, eq=False, kw_only=True)
class ExampleSystem:
    """An example plant: model, constraints, disturbance bound, weights, horizon, start.

    Attributes
    ----------
    name : str
        Short identifier.
    model : LinearModel or NonlinearModel
        Discrete-time prediction model ``x+ = F(x, u) + E w``.
    state_constraints : (H, h)
        ``H x <= h`` (finite rows only; see ``x_lb``/``x_ub`` for the box part).
    input_constraints : (H, h)
        ``H u <= h``.
    disturbance_constraints : (H, h)
        ``H w <= h`` of the disturbance set W (the box ``|w_i| <= w_bound_i``).
    x_lb, x_ub, u_lb, u_ub : ndarray
        Box bounds (``±inf`` where a component is unbounded).
    w_bound : ndarray, shape (nw,)
        Half-widths of the disturbance box, ``W = {w : |w_i| <= w_bound_i}``.
    Q, R : ndarray
        Stage-cost weights ``(x - x_ref)' Q (x - x_ref) + (u - u_ref)' R (u - u_ref)``.
    horizon : int
        Suggested prediction horizon N.
    x0 : ndarray
        Suggested initial state.
    x_ref, u_ref : ndarray
        Target equilibrium (``F(x_ref, u_ref) = x_ref``).
    description, reference : str
        What the plant is and where it comes from (``reference`` is the citation).
    extra : dict
        Plant-specific data (continuous-time matrices, parameters).
    state_names, state_units, input_names, input_units : tuple of str
        Name and physical unit of each state and input component (``"-"`` if dimensionless).
    disturbance_meaning : str
        What W is: the disturbance ``w`` enters the discrete state update as ``E w``
        (``E = model.E``), with ``|w_i| <= w_bound_i``; this says what ``w`` stands for.
    initial_states : mapping of str to ndarray
        Named initial states, all inside X: ``"near"`` (close to the target; for the linear
        plants inside the feasible region of :class:`robmpc.ConstraintTighteningMPC` at
        ``horizon``), ``"far"`` (far from the target, not necessarily robustly feasible), and
        one or more cold starts ``"cold..."``: steady states of the plant far from the target,
        held by the constant input ``steady_inputs[name]``.
    steady_inputs : mapping of str to ndarray
        For each cold start, the constant input in U with ``F(x, u) = x``.
    open_loop_stable : bool or None
        Whether the discrete model linearized at ``(x_ref, u_ref)`` is asymptotically stable
        (spectral radius below one); None if not stated.
    parameter_model : ParameterAffineModel or LinearParameterAffineModel or None
        A model affine in uncertain parameters (for the adaptive controllers), if the plant has
        one.
    """

    name: str
    model: Any
    state_constraints: HRep
    input_constraints: HRep
    disturbance_constraints: HRep
    x_lb: FloatArray
    x_ub: FloatArray
    u_lb: FloatArray
    u_ub: FloatArray
    w_bound: FloatArray
    Q: FloatArray
    R: FloatArray
    horizon: int
    x0: FloatArray
    x_ref: FloatArray
    u_ref: FloatArray
    description: str = ""
    reference: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    state_names: tuple[str, ...] = ()
    state_units: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    input_units: tuple[str, ...] = ()
    disturbance_meaning: str = ""
    initial_states: Mapping[str, FloatArray] = field(default_factory=dict)
    steady_inputs: Mapping[str, FloatArray] = field(default_factory=dict)
    open_loop_stable: bool | None = None
    parameter_model: Any = None

    @property
    def kind(self) -> str:
        """``"linear"`` or ``"nonlinear"`` (the prediction model's class)."""
        return "linear" if getattr(self.model, "is_linear", False) else "nonlinear"

    @property
    def E(self) -> FloatArray:
        """Disturbance input matrix of the model, ``x+ = F(x, u) + E w``."""
        return np.asarray(self.model.E)

    @property
    def cold_starts(self) -> dict[str, tuple[FloatArray, FloatArray]]:
        """Cold starts as ``{name: (x, u)}`` with ``F(x, u) = x`` and ``u`` in U."""
        return {
            k: (v, self.steady_inputs[k])
            for k, v in self.initial_states.items()
            if k.startswith("cold")
        }

    @property
    def nx(self) -> int:
        """State dimension."""
        return int(self.model.nx)

    @property
    def nu(self) -> int:
        """Input dimension."""
        return int(self.model.nu)

    @property
    def nw(self) -> int:
        """Disturbance dimension."""
        return int(self.model.nw)

    def state_set(self) -> Polytope:
        """X as a :class:`robmpc.sets.Polytope` ``{x : H x <= h}``."""
        return Polytope(*self.state_constraints)

    def input_set(self) -> Polytope:
        """U as a :class:`robmpc.sets.Polytope`."""
        return Polytope(*self.input_constraints)

    def disturbance_set(self) -> Polytope:
        """W as a :class:`robmpc.sets.Polytope` (the box ``|w_i| <= w_bound_i``)."""
        return Polytope.box(-self.w_bound, self.w_bound)

    def lqr(self) -> tuple[FloatArray, FloatArray, NDArray[Any]]:
        """``dlqr`` of the model linearized at ``(x_ref, u_ref)`` with ``(Q, R)``: (K, P, poles)."""
        lin = self.model.linearize(self.x_ref, self.u_ref)
        return dlqr(lin.A, lin.B, self.Q, self.R)


def _make(
    *,
    name: str,
    model: LinearModel | NonlinearModel,
    x_lb: ArrayLike,
    x_ub: ArrayLike,
    u_lb: ArrayLike,
    u_ub: ArrayLike,
    w_bound: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    horizon: int,
    x0: ArrayLike,
    x_ref: ArrayLike | None = None,
    u_ref: ArrayLike | None = None,
    extra_state_rows: HRep | None = None,
    description: str = "",
    reference: str = "",
    cls: type[ExampleSystem] = ExampleSystem,
    initial_states: Mapping[str, ArrayLike] | None = None,
    steady_inputs: Mapping[str, ArrayLike] | None = None,
    **more: Any,
) -> Any:
    """Assemble an :class:`ExampleSystem` (or subclass) from bounds; arrays are read-only.

    ``initial_states`` and ``steady_inputs`` are checked for shape and frozen; every cold
    start (a name starting with ``"cold"``) needs its steady input.
    """
    nx, nu, nw = model.nx, model.nu, model.nw
    xl = as_vector("x_lb", x_lb, nx, allow_inf=True)
    xu = as_vector("x_ub", x_ub, nx, allow_inf=True)
    ul = as_vector("u_lb", u_lb, nu, allow_inf=True)
    uu = as_vector("u_ub", u_ub, nu, allow_inf=True)
    wb = as_vector("w_bound", w_bound, nw, allow_scalar=True)
    if np.any(wb < 0):
        raise ValidationError(f"w_bound must be nonnegative, got {wb}")
    Hx, hx = box_constraints(xl, xu)
    if extra_state_rows is not None:
        Hx = np.vstack([extra_state_rows[0], Hx])
        hx = np.concatenate([extra_state_rows[1], hx])
    Hu, hu = box_constraints(ul, uu)
    Hw, hw = box_constraints(-wb, wb)
    Qm = check_psd("Q", as_square("Q", Q, nx))
    Rm = check_pd("R", as_square("R", R, nu))
    xr = np.zeros(nx) if x_ref is None else as_vector("x_ref", x_ref, nx)
    ur = np.zeros(nu) if u_ref is None else as_vector("u_ref", u_ref, nu)
    x0v = as_vector("x0", x0, nx)
    starts = {
        k: as_vector(f"initial_states[{k!r}]", v, nx) for k, v in (initial_states or {}).items()
    }
    holds = {k: as_vector(f"steady_inputs[{k!r}]", v, nu) for k, v in (steady_inputs or {}).items()}
    missing = [k for k in starts if k.startswith("cold") and k not in holds]
    if missing:
        raise ValidationError(f"steady_inputs needs the input holding each cold start {missing}")
    _frozen(xl, xu, ul, uu, wb, Hx, hx, Hu, hu, Hw, hw, Qm, Rm, xr, ur, x0v)
    _frozen(*starts.values(), *holds.values())
    return cls(
        name=name,
        model=model,
        state_constraints=(Hx, hx),
        input_constraints=(Hu, hu),
        disturbance_constraints=(Hw, hw),
        x_lb=xl,
        x_ub=xu,
        u_lb=ul,
        u_ub=uu,
        w_bound=wb,
        Q=Qm,
        R=Rm,
        horizon=int(horizon),
        x0=x0v,
        x_ref=xr,
        u_ref=ur,
        description=description,
        reference=reference,
        initial_states=MappingProxyType(starts),
        steady_inputs=MappingProxyType(holds),
        **more,
    )
