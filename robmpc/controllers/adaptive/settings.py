r"""Settings of the adaptive controllers (estimation, offline design, solver defaults).

:class:`AdaptiveSettings` collects the choices of the adaptive controllers
(:class:`~robmpc.AdaptiveTubeMPC`, :class:`~robmpc.AdaptiveSLMPC`) that are not solver
options: how the parameter set and the point estimate are updated, how the offline
contraction metric is computed, and the terminal ingredients (docs/theory.md §5.5).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

from robmpc.exceptions import OptionError

__all__ = ["CLARABEL_DEFAULT_OPTIONS", "AdaptiveSettings", "PointEstimate", "clarabel_options"]

#: Clarabel options of the adaptive controllers with ``solver="clarabel"``; keys given in
#: ``solver_options`` override them. Iterative refinement is off: on these well-scaled SOCPs
#: it changes neither the iteration count nor the answer beyond the solver tolerances, and it
#: is a sizeable part of each solve (``benchmarks/adaptive_mpc_step.py`` measures both).
CLARABEL_DEFAULT_OPTIONS: Mapping[str, Any] = MappingProxyType(
    {"iterative_refinement_enable": False}
)


def clarabel_options(solver: str, solver_options: dict[str, Any] | None) -> dict[str, Any] | None:
    """``solver_options`` on top of :data:`CLARABEL_DEFAULT_OPTIONS` (native clarabel only).

    Parameters
    ----------
    solver : str
        The backend name the controller resolved.
    solver_options : dict or None
        The user's solver-native options; its keys override the defaults.

    Returns
    -------
    dict or None
        ``solver_options`` unchanged for other backends.
    """
    if solver != "clarabel":
        return solver_options
    out = dict(CLARABEL_DEFAULT_OPTIONS)
    if solver_options is not None:
        out.update(solver_options)
    return out


PointEstimate = Literal["lms", "rls", "center"]


@dataclass(frozen=True)
class AdaptiveSettings:
    r"""Settings of the adaptive controllers (estimation and offline design).

    Attributes
    ----------
    update_set : bool
        Update the parameter set and the point estimate online (False: the non-adaptive
        robust controller with the prior set and the prior centre as the cost's model).
    point_estimate : {"lms", "rls", "center"}
        Point estimate for the cost: projected normalized LMS, RLS projected onto the set, or
        the centre of the current set.
    lms_gain : float
        Step of the normalized LMS, ``mu / (eps + ||D||_F^2)``, in (0, 2).
    criterion : {"volume", "trace"}
        Weight selection of the optimal bounding ellipsoid update.
    rho : float or None
        Contraction rate of the offline LMI (None: the smallest feasible rate by bisection).
        A rate slightly above the smallest gives a better conditioned metric.
    lmi_objective : {"condition", "logdet", "trace"}
        Shape objective of :func:`robmpc.tubes.contraction_metric`.
    lmi_solver : str
        cvxpy SDP solver of the LMI.
    iterations : int
        Successive-linearization iterations per step (:class:`AdaptiveSLMPC` only).
    first_iterations : int
        Iterations at the first step, when there is no previous plan to linearize along.
    linearization_allowance : float
        Extra disturbance in the metric added to ``w_bar`` for the linearization error
        (:class:`AdaptiveSLMPC`; 0 = none; not a certified bound).
    certified : bool
        :class:`AdaptiveSLMPC` only: the certified tube of docs/theory.md §6.2-6.3 (see the class
        docstring, "Certified mode"): certified (interval) Jacobian box for the metric LMI,
        certified Hessian bound for the linearization remainder paid as a constant allowance
        in ``w_bar``, a trust region around the linearization point and the region ``C``
        as extra tightened state rows. Default False (the sampled design).
    trust_region : float
        Certified mode: :math:`\bar\tau`, the radius in the 2-norm of ``(z_k, v_k)`` around
        the linearization point (imposed as the box :math:`\|\cdot\|_\infty \le \bar\tau /
        \sqrt{n_x + n_u}`), in the model's (scaled) coordinates. Positive.
    interval_subdivisions : int
        Certified mode: sub-boxes per state and input dimension of the interval enclosures
        (the parameter dimensions are not split: the map is affine in them). Positive.
    terminal : {"tube", "none"}
        ``"tube"``: the terminal set and level of docs/theory.md §5.5 (a
        :class:`~robmpc.exceptions.TighteningError` if none exists). ``"none"``: no terminal
        constraint (the bounds are set to an inactive value, the structure is kept); this
        gives up the recursive-feasibility argument and is meant for nonlinear plants whose
        parametric uncertainty does not vanish at the target (the CSTR: its equilibrium
        depends on the parameters).
    """

    update_set: bool = True
    point_estimate: str = "lms"
    lms_gain: float = 0.5
    criterion: str = "volume"
    rho: float | None = None
    lmi_objective: str = "condition"
    lmi_solver: str = "CLARABEL"
    iterations: int = 1
    first_iterations: int = 3
    linearization_allowance: float = 0.0
    terminal: str = "tube"
    certified: bool = False
    trust_region: float = 0.05
    interval_subdivisions: int = 4

    def __post_init__(self) -> None:
        if not isinstance(self.certified, bool):
            raise OptionError(f"certified must be True or False, got {self.certified!r}")
        tr = self.trust_region
        if (
            isinstance(tr, bool)
            or not isinstance(tr, (int, float))
            or not (math.isfinite(tr) and tr > 0.0)
        ):
            raise OptionError(f"trust_region must be a positive finite number, got {tr!r}")
        sub = self.interval_subdivisions
        if isinstance(sub, bool) or not isinstance(sub, int) or sub < 1:
            raise OptionError(f"interval_subdivisions must be a positive integer, got {sub!r}")
        if self.terminal not in ("tube", "none"):
            raise OptionError(f"terminal must be 'tube' or 'none', got {self.terminal!r}")
        if self.point_estimate not in ("lms", "rls", "center"):
            raise OptionError(
                f"point_estimate must be 'lms', 'rls' or 'center', got {self.point_estimate!r}"
            )
        if self.criterion not in ("volume", "trace"):
            raise OptionError(f"criterion must be 'volume' or 'trace', got {self.criterion!r}")
        if not (isinstance(self.lms_gain, (int, float)) and 0.0 < self.lms_gain < 2.0):
            raise OptionError(f"lms_gain must be in (0, 2), got {self.lms_gain!r}")
        if self.rho is not None and not (0.0 <= float(self.rho) < 1.0):
            raise OptionError(f"rho must be in [0, 1), got {self.rho!r}")
        for name in ("iterations", "first_iterations"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise OptionError(f"{name} must be a positive integer, got {val!r}")
        if not (
            self.linearization_allowance >= 0.0 and math.isfinite(self.linearization_allowance)
        ):
            raise OptionError(
                f"linearization_allowance must be >= 0, got {self.linearization_allowance!r}"
            )
