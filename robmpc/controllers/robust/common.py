"""Helpers shared by the robust successive-linearization controllers.

The check that a problem is an :class:`~robmpc.ocp.OCP` of a nonlinear model, the
disturbance in state coordinates, the region box and its constraint rows, the input box,
the tightened OCP a tube controller runs its nominal SL-MPC on, the checks of a precomputed
``design=``, and the read-only views of a controller's frozen design
(:class:`TerminalDesignViews`, :class:`MetricDesignViews`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector
from robmpc.exceptions import DimensionError, ValidationError
from robmpc.ocp import OCP
from robmpc.sets import Polytope
from robmpc.tubes.estimates import set_vertices

if TYPE_CHECKING:
    from robmpc.controllers.robust.terminal import TerminalDesign

FloatArray = NDArray[np.float64]

__all__ = [
    "MetricDesignViews",
    "TerminalDesignViews",
    "check_design_type",
    "check_no_design_keywords",
    "check_nonlinear_ocp",
    "disturbance_vertices",
    "input_box",
    "parent_keywords",
    "region_box",
    "region_state_set",
    "tightened_ocp",
    "with_region_rows",
]


def check_nonlinear_ocp(ocp: Any) -> None:
    """Raise unless ``ocp`` is a :class:`~robmpc.ocp.OCP` of a nonlinear model.

    Raises
    ------
    ValidationError
        ``ocp`` is not an OCP, or its model is not nonlinear (``ocp.kind != "nonlinear"``).
    """
    if isinstance(ocp, OCP) and ocp.kind == "nonlinear":
        return
    got = f"an OCP of a {ocp.kind} model" if isinstance(ocp, OCP) else type(ocp).__name__
    raise ValidationError(f"ocp must be a robmpc.OCP of a nonlinear model, got {got}")


def disturbance_vertices(model: Any, disturbance_set: Any) -> FloatArray:
    """Vertices of ``E W`` in state coordinates.

    Parameters
    ----------
    model : NonlinearModel
        Its ``E`` (default identity) maps the disturbance into the state.
    disturbance_set : Polytope, set with ``vertices()`` or array (k, nw)
        ``W``.

    Returns
    -------
    ndarray (k, nx)

    Raises
    ------
    ValidationError
        ``disturbance_set`` has no vertices.
    DimensionError
        Its dimension is not the model's ``nw``.
    """
    V = set_vertices("disturbance_set", disturbance_set, None)
    if V is None or V.size == 0:
        raise ValidationError(
            "disturbance_set must be a box Polytope, a set with vertices() or an array of "
            f"vertices, got {type(disturbance_set).__name__}"
        )
    E = np.asarray(getattr(model, "E", np.eye(V.shape[1])), dtype=float)
    if E.shape[1] != V.shape[1]:
        raise DimensionError(
            f"disturbance_set has dimension {V.shape[1]}, the model has nw = {E.shape[1]}"
        )
    return np.asarray(V @ E.T, dtype=float)


def region_box(
    region: tuple[ArrayLike, ArrayLike] | None, nx: int, name: str = "region"
) -> tuple[FloatArray, FloatArray] | None:
    """``region = (lb, ub)`` checked as a state box (None stays None)."""
    if region is None:
        return None
    lo = as_vector(f"{name}[0]", region[0], nx)
    hi = as_vector(f"{name}[1]", region[1], nx)
    if np.any(hi <= lo):
        raise ValidationError(f"{name}: every lower bound must be below the upper bound")
    return lo, hi


def with_region_rows(
    ocp: OCP, box: tuple[FloatArray, FloatArray] | None
) -> tuple[FloatArray | None, FloatArray | None]:
    """State rows of the OCP plus the rows of the region box (the tube must stay inside)."""
    F, f = ocp.F, ocp.f
    if box is None:
        return F, f
    I = np.eye(ocp.nx)
    Fr = np.vstack([I, -I])
    fr = np.concatenate([box[1], -box[0]])
    if F is None or f is None:
        return Fr, fr
    return np.vstack([F, Fr]), np.concatenate([f, fr])


def input_box(ocp: OCP) -> tuple[FloatArray, FloatArray]:
    """The bounding box ``(lb, ub)`` of the OCP's input set.

    Raises
    ------
    ValidationError
        The OCP has no input set.
    """
    if ocp.G is None or ocp.g is None:
        raise ValidationError("the contraction metric design needs an input_set (inputs' range)")
    U = Polytope(ocp.G, ocp.g)
    E = np.eye(ocp.nu)
    return np.array([-U.support(-e) for e in E]), np.array([U.support(e) for e in E])


def tightened_ocp(
    ocp: OCP,
    state_set: Any,
    state_margins: Any,
    input_margins: Any,
    terminal_set: Any,
    terminal: TerminalDesign | None = None,
) -> OCP:
    """The OCP a tube controller solves: ``ocp`` with the tube margins and terminal set.

    ``state_set`` replaces the OCP's state set when given (the region box added to it). A
    terminal design with ``cost_scale != 1`` replaces the terminal weight.
    """
    cost = ocp.cost
    if terminal is not None and terminal.cost_scale != 1.0:
        assert terminal.terminal_weight is not None
        cost = cost.with_terminal_weight(terminal.terminal_weight)
    return ocp.replace(
        cost=cost,
        state_set=ocp.state_set if state_set is None else state_set,
        state_margins=state_margins,
        input_margins=input_margins,
        terminal_set=terminal_set,
    )


def region_state_set(
    box: tuple[FloatArray, FloatArray] | None, F: FloatArray | None, f: FloatArray | None
) -> Polytope | None:
    """The state set with the region rows (None when there is no region: keep the OCP's)."""
    if box is None or F is None or f is None:
        return None
    return Polytope(F, f)


def parent_keywords(options: Any) -> dict[str, Any]:
    """The keywords that hand resolved :class:`ControllerOptions` to the SL-MPC constructor.

    The one place where the tube controllers pass their options on to
    :class:`~robmpc.controllers.sqp.SuccessiveLinearizationMPC`, which takes them as
    ``options=`` unchanged.
    """
    return {"options": options}


def check_no_design_keywords(owner: str, given: dict[str, Any]) -> None:
    """Refuse design keywords next to a precomputed ``design=`` (they would be ignored).

    ``given`` maps each design keyword to whether it differs from its default.
    """
    clash = sorted(k for k, v in given.items() if v)
    if clash:
        raise ValidationError(
            f"{owner}: design= is a precomputed design; the design keyword(s) {clash} would "
            "be ignored: pass them to the design function instead"
        )


def check_design_type(design: Any, design_type: type) -> None:
    """Raise unless a precomputed ``design=`` is an instance of ``design_type``.

    Raises
    ------
    ValidationError
        ``design`` is of another type (the message names the expected one).
    """
    if not isinstance(design, design_type):
        raise ValidationError(
            f"design must be a {design_type.__name__}, got {type(design).__name__}"
        )


class TerminalDesignViews:
    """Read-only view of the terminal ingredients of a tube controller's frozen ``design``.

    Mixed into the tube controllers (put it before the SL-MPC base), whose ``design`` has a
    ``terminal`` field.
    """

    design: Any

    @property
    def terminal(self) -> TerminalDesign | None:
        """The designed terminal ingredients (None for the OCP's own terminal set)."""
        return self.design.terminal


class MetricDesignViews(TerminalDesignViews):
    """Read-only views of a contraction-metric design: ``design.metric``, ``rho``, ``w_bar``.

    Mixed into the controllers whose ``design`` holds a
    :class:`~robmpc.controllers.robust.MetricDesign` as ``metric`` and the rate ``rho`` and
    disturbance bound ``w_bar`` in that metric (:class:`ContractionTubeMPC`,
    :class:`RobustSLMPC`). The tube gain ``K`` stays on the controllers: it overrides the
    controller's own ``K`` attribute.
    """

    @property
    def metric(self) -> Any:
        """The contraction metric (``P``, ``K``, ``rate``)."""
        return self.design.metric.metric

    @property
    def metric_method(self) -> str:
        """Provenance of the metric."""
        return self.design.metric.method

    @property
    def jacobians(self) -> Any:
        """The Jacobian polytope of the LMI (None for the grid or a given metric)."""
        return self.design.metric.jacobians

    @property
    def metric_certified(self) -> bool:
        """True if the LMI vertices come from a certified Jacobian enclosure."""
        return self.design.metric.certified

    @property
    def rho(self) -> float:
        """The contraction rate."""
        return self.design.rho

    @property
    def w_bar(self) -> float:
        """The disturbance bound in the metric."""
        return self.design.w_bar
