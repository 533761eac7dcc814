r"""The two phases of the real-time iteration (RTI): prepare before the measurement, then solve.

Diehl, Bock, Schlöder, "A real-time iteration scheme for nonlinear optimization in optimal
feedback control", *SIAM J. Control Optim.* 43(5):1714-1736, 2005; Gros, Zanon, Quirynen,
Bemporad, Diehl, "From linear to nonlinear MPC: bridging the gap via the real-time
iteration", *Int. J. Control* 93(1):62-80, 2020 (docs/theory.md §6.1). One QP per sampling
instant:

* :func:`rti_prepare` (before ``x`` is known): linearize along the shifted previous solution
  in one batched call and load ``Ax``, ``q`` and the dynamics part of ``l, u`` into the
  solver;
* :func:`rti_feedback` (when ``x`` arrives): write ``x`` into the initial-state rows (the
  condensed form: apply the affine maps of ``x``) and solve.

The controller (:class:`~robmpc.controllers.sqp.SuccessiveLinearizationMPC`) owns the shift
of the plan and the guesses; these functions see only the QP, its solver and the model's
linearization.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.controllers.sqp.iteration import Linearization, PhaseTimer
from robmpc.controllers.sqp.settings import SQPReport
from robmpc.exceptions import ModelError
from robmpc.status import Status
from robmpc.transcription import CondensedLinearizedQP, LinearizedQP

__all__ = ["RTIPreparation", "rti_feedback", "rti_prepare"]

FloatArray = NDArray[np.float64]


@dataclass(eq=False)
class RTIPreparation:
    """A prepared RTI step: the loaded QP's remaining vectors, or why preparing failed.

    Attributes
    ----------
    q : ndarray or None
        Linear cost term (loaded already for the sparse form).
    timer : PhaseTimer or None
        Linearization and update times of the preparation.
    lo, up : ndarray or None
        Bounds of the sparse QP without the initial state (None for the condensed form).
    w_bar : ndarray or None
        Condensed form: the guess's inputs (and slacks), the centre of the program.
    error : str or None
        Set when the model or the condensing failed; the feedback then reports a failure.
    linearized : bool
        The model was linearized (and ``X[-1]`` filled in), even if the condensing failed.
    """

    q: FloatArray | None = None
    timer: PhaseTimer | None = None
    lo: FloatArray | None = None
    up: FloatArray | None = None
    w_bar: FloatArray | None = None
    error: str | None = None
    linearized: bool = False


def rti_prepare(
    lqp: LinearizedQP,
    cqp: CondensedLinearizedQP | None,
    solver: Any,
    linearize: Callable[[FloatArray, FloatArray], Linearization],
    X: FloatArray,
    U: FloatArray,
    q: FloatArray,
    *,
    fill_last: bool = False,
) -> RTIPreparation:
    """Linearize at ``(X, U)`` and load the values into ``solver`` (the preparation phase).

    ``fill_last``: ``X[-1]`` is a placeholder for the shifted plan's terminal step
    ``F(X[-2], U[-1])``, written into ``X`` in place from the last row of the batch.
    Model failures and a condensed Hessian that is not positive definite are returned in
    :attr:`RTIPreparation.error`.
    """
    tm = PhaseTimer()
    lo: FloatArray | None
    up: FloatArray | None
    w_bar: FloatArray | None = None
    linearized = False
    try:
        ta = time.perf_counter()
        A, B, c, F = linearize(X, U)
        if fill_last:
            X[-1] = F[-1]
        linearized = True
        tb = time.perf_counter()
        if cqp is None:
            Ax = lqp.constraint_values(A, B)
            lo, up = lqp.bounds(X[0], c, A, B)
            solver.update(q=q, Ax=Ax)
        else:
            # condensed: the x0-dependent parts of q, l, u are affine maps applied at the
            # feedback (CondensedLinearizedQP.vectors), centred at the guess's inputs
            Ax = cqp.condense(A, B, c, q)
            solver.update(Ax=Ax)
            lo = up = None
            w_bar = lqp.pack(X, U)[cqp.n_states :]
        tc = time.perf_counter()
        tm.lin, tm.upd = tb - ta, tc - tb
        return RTIPreparation(q=q, timer=tm, lo=lo, up=up, w_bar=w_bar, linearized=True)
    except ModelError as exc:
        return RTIPreparation(error=f"model evaluation failed: {exc}")
    except np.linalg.LinAlgError as exc:
        return RTIPreparation(
            error=f"condensed QP: Hessian not positive definite ({exc})", linearized=linearized
        )


def rti_feedback(
    prep: RTIPreparation,
    lqp: LinearizedQP,
    cqp: CondensedLinearizedQP | None,
    solver: Any,
    x0: FloatArray,
    *,
    warm_start: bool = True,
) -> tuple[Status, FloatArray, FloatArray, SQPReport, dict[str, FloatArray] | None]:
    """Solve the prepared QP for the measured state ``x0`` (the feedback phase).

    Returns ``(status, X, U, report, slacks)``; ``X, U`` are zeros and ``slacks`` None when
    the QP failed.
    """
    tm = prep.timer
    assert tm is not None and prep.error is None
    tm.t0 = time.perf_counter()
    if cqp is None:
        lo, up = prep.lo, prep.up
        assert lo is not None and up is not None
        rows = lqp.rows.init
        x0s = lqp.initial_state(x0)
        lo[rows] = x0s
        up[rows] = x0s
        ts = time.perf_counter()
        sol = solver.solve(l=lo, u=up, warm_start=warm_start)
    else:
        qz, lo, up = cqp.vectors(x0, prep.w_bar)
        ts = time.perf_counter()
        sol = solver.solve(q=qz, l=lo, u=up, warm_start=warm_start)
    tm.solve = time.perf_counter() - ts
    ok = sol.status.is_success and sol.x is not None
    slacks = None
    if ok:
        xs = np.asarray(sol.x)
        ys = xs if cqp is None else cqp.expand(xs, None, x0)[0]
        X, U = lqp.unpack(ys)
        X, U = X.copy(), U.copy()
        slacks = lqp.slacks(ys)
    else:
        X = np.zeros((lqp.horizon + 1, lqp.nx))
        U = np.zeros((lqp.horizon, lqp.nu))
    total = tm.total()
    rep = SQPReport(
        mode="rti",
        iterations=1,
        converged=False,
        step_norms=(),
        step_sizes=(1.0,),
        qp_statuses=(sol.status,),
        qp_iterations=(int(sol.iterations),),
        merit=(math.nan,),
        violation=math.nan,
        penalty=math.nan,
        time_linearize=tm.lin,
        time_update=tm.upd,
        time_solve=tm.solve,
        time_glue=max(total - tm.solve, 0.0),
        message="rti step" if ok else f"QP ended with status {sol.status.value}",
    )
    return sol.status, X, U, rep, slacks
