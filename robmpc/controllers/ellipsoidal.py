r"""Robust tube MPC with an ellipsoidal tube designed by LMIs (docs/theory.md §10).

Offline, :func:`robmpc.tubes.design_ellipsoidal_tube` finds the metric ``P``, the gain ``K``
and the size ``delta`` of an ellipsoid :math:`Z = \{e : e^\top P e \le \delta^2\}` that is
robustly positively invariant for :math:`e^+ = (A - B K) e + E w`, :math:`w \in W`, at a
given contraction rate (Kothare, Balakrishnan, Morari 1996). Online, one SOCP per step
(the rigid tube of Mayne, Seron, Raković 2005 with an ellipsoidal cross-section):

.. math::

    \min_{z_0, v}\ J(z, v) \quad\text{s.t.}\quad \|P^{1/2}(x - z_0)\|_2 \le \delta,\
    z_{k+1} = A z_k + B v_k,\
    F_j z_k \le f_j - \delta \|P^{-1/2} F_j^\top\|_2,\
    G_j v_k \le g_j - \delta \|P^{-1/2} K^\top G_j^\top\|_2,\ z_N \in X_f,

and ``u = v_0 - K (x - z_0)``. :class:`EllipsoidalTubeMPC` is :class:`robmpc.TubeMPC` with
``Z`` and ``K`` from the LMI design: the transcription, the terminal set (the maximal
positively invariant set of ``A_K`` inside the tightened constraints) and the fallback are
those of :class:`TubeMPC`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.controllers.base import ControllerOptions
from robmpc.controllers.linear import TubeMPC, require_ocp
from robmpc.exceptions import TighteningError, ValidationError
from robmpc.ocp import OCP, constraint_rows
from robmpc.tubes import EllipsoidalTubeDesign, design_ellipsoidal_tube

__all__ = ["EllipsoidalTubeMPC", "terminal_set_excess"]

FloatArray = NDArray[np.float64]


def terminal_set_excess(
    terminal_set: Any,
    A_K: FloatArray,
    K: FloatArray,
    state_rows: tuple[FloatArray, FloatArray] | None,
    input_rows: tuple[FloatArray, FloatArray] | None,
) -> float:
    r"""Largest violation of the terminal conditions of a polytope :math:`X_f = \{H z \le h\}`.

    By support functions (one LP each): invariance
    :math:`h_{X_f}(A_K^\top H_i) - h_i`, state containment :math:`h_{X_f}(F_j^\top) - \bar f_j`
    and input containment :math:`h_{X_f}(-K^\top G_j^\top) - \bar g_j` with the tightened
    right-hand sides :math:`\bar f, \bar g`. ``<= 0`` (up to rounding) means :math:`X_f` is
    positively invariant for ``A_K`` and admissible for the terminal law ``v = -K z``.
    """
    nx = A_K.shape[0]
    H, h = constraint_rows("terminal_set", terminal_set, nx)
    worst = float(np.max(np.asarray(terminal_set.support(H @ A_K)) - h))
    for rows, M in ((state_rows, None), (input_rows, K)):
        if rows is None:
            continue
        C, c = rows
        D = C if M is None else -C @ M
        fin = np.isfinite(c)
        if np.any(fin):
            worst = max(worst, float(np.max(np.asarray(terminal_set.support(D[fin])) - c[fin])))
    return worst


class EllipsoidalTubeMPC(TubeMPC):
    r"""Robust MPC with an ellipsoidal tube designed by LMIs (an SOCP per step).

    Kothare, Balakrishnan, Morari, "Robust constrained model predictive control using linear
    matrix inequalities", *Automatica* 32(10):1361-1379, 1996 (the LMI design of an invariant
    ellipsoid and its feedback); Mayne, Seron, Raković, "Robust model predictive control of
    constrained linear systems with bounded disturbances", *Automatica* 41(2):219-224, 2005,
    and Langson, Chryssochoos, Raković, Mayne, "Robust model predictive control using
    tubes", *Automatica* 40(1):125-133, 2004 (the tube MPC with the initial nominal state a
    decision variable). The maths, with the derivation of the LMI, is docs/theory.md §10.

    Parameters
    ----------
    ocp : OCP
        Nominal OCP of a linear model (untightened sets). A terminal set in it is used as
        given and checked (:func:`terminal_set_excess`); else the maximal positively
        invariant set of ``A_K`` inside the tightened constraints.
    disturbance_set : Polytope or Ellipsoid
        ``W`` (dimension ``nw``; mapped by the model's ``E``); an ellipsoid centred at 0.
    solver, form, options, preset, on_failure, **solver_keywords :
        As for :class:`robmpc.MPC`; the SOCP needs clarabel (``"auto"``) or a ``cvxpy:*``
        route.
    design : EllipsoidalTubeDesign, optional
        The offline design; default ``design_ellipsoidal_tube(A, B, W, rate=rate, E=E,
        state_set=..., input_set=..., objective=objective, solver=sdp_solver)``.
    rate : float or None
        Contraction rate of the default design, in (0, 1); None searches for the rate with
        the smallest design objective (:func:`robmpc.tubes.design_ellipsoidal_tube`).
    objective : {"auto", "tightening", "trace"}
        Objective of the default design.
    sdp_solver : str
        cvxpy SDP solver of the default design (``"CLARABEL"``, ``"SCS"``).
    max_iter_terminal : int
        Iteration limit of the terminal-set recursion.

    Attributes
    ----------
    design : EllipsoidalTubeDesign
    P, delta : ndarray, float
        The metric and the size of the tube ``{e : e^T P e <= delta^2}``.
    Z : Ellipsoid
        ``E(0, delta^2 P^{-1})``.
    terminal_excess : float
        :func:`terminal_set_excess` of the terminal set used (``<= 1e-7`` checked).
    The other attributes are those of :class:`robmpc.TubeMPC`.

    Raises
    ------
    ValidationError
        ``rate`` outside (0, 1), a model that is not linear, a design for another model.
    TighteningError
        The LMI is infeasible at ``rate``, a tightened set is empty, or the terminal set is
        empty or fails its check.
    """

    def __init__(
        self,
        ocp: OCP,
        disturbance_set: Any,
        solver: str | None = None,
        form: str | None = None,
        *,
        design: EllipsoidalTubeDesign | None = None,
        rate: float | None = 0.9,
        objective: str = "auto",
        sdp_solver: str = "CLARABEL",
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        max_iter_terminal: int = 200,
        **solver_keywords: Any,
    ) -> None:
        require_ocp(ocp)
        if ocp.kind != "linear":
            raise ValidationError(
                f"EllipsoidalTubeMPC needs an OCP of a linear model (A, B), got a {ocp.kind} model"
            )
        E = getattr(ocp.model, "E", None)
        if design is None:
            design = design_ellipsoidal_tube(
                ocp.A,
                ocp.B,
                disturbance_set,
                rate=rate,
                E=E,
                state_set=ocp.state_set,
                input_set=ocp.input_set,
                objective=objective,
                solver=sdp_solver,
            )
        elif not isinstance(design, EllipsoidalTubeDesign):
            raise ValidationError(
                f"design must be an EllipsoidalTubeDesign (design_ellipsoidal_tube), got "
                f"{type(design).__name__}"
            )
        elif design.A.shape != ocp.A.shape or not (
            np.allclose(design.A, ocp.A) and np.allclose(design.B, ocp.B)
        ):
            raise ValidationError(
                "design was computed for another model (its A, B differ from ocp's); pass "
                "design=design_ellipsoidal_tube(ocp.A, ocp.B, W, ...) or design=None"
            )
        self.design = design
        super().__init__(
            ocp,
            disturbance_set,
            solver,
            form,
            K=design.K,
            Z=design.Z,
            options=options,
            preset=preset,
            on_failure=on_failure,
            max_iter_terminal=max_iter_terminal,
            **solver_keywords,
        )
        self.P = design.P
        self.delta = design.delta
        Xt, Ut = self.tightened_state_set, self.tightened_input_set
        rows_x = None if Xt is None else (np.asarray(Xt.H), np.asarray(Xt.h))
        rows_u = None if Ut is None else (np.asarray(Ut.H), np.asarray(Ut.h))
        self.terminal_excess = float("-inf")
        if self.terminal_set is not None:
            exc = terminal_set_excess(self.terminal_set, self.A_K, design.K, rows_x, rows_u)
            self.terminal_excess = exc
            if exc > 1e-7:
                raise TighteningError(
                    "the terminal set is not admissible for the ellipsoidal tube: it is not "
                    "positively invariant for A - B K or not inside the tightened constraints "
                    f"(largest excess {exc:.3g}); pass terminal_set=None in the OCP (the "
                    "maximal positively invariant set) or a smaller terminal set"
                )
