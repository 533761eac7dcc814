r"""The SQP iteration over a linearized QP: linearize, solve the QP, globalize, repeat.

One iteration at the trajectory :math:`\bar y = (\bar x, \bar u)` (docs/theory.md §6.1):

1. Jacobians of all stages in one call, :math:`A_k, B_k, c_k` with
   :math:`c_k = F(\bar x_k,\bar u_k) - A_k\bar x_k - B_k\bar u_k`;
2. load the values into the fixed-pattern QP (``Ax``, ``l``, ``u``) and solve it; a QP that
   is infeasible at this linearization is replaced by its l1-elastic relaxation
   (:func:`elastic_step`);
3. step :math:`d = y_{QP} - \bar y`; backtracking on the l1 merit
   :math:`\phi_\nu(y) = J(y) + \sum_i \nu_i v_i(y)` (:func:`merit`) with
   :math:`\nu_i \ge \kappa|\lambda_i|` and the Armijo test
   :math:`\phi(\bar y + t d) \le \phi(\bar y) + \eta t D`,
   :math:`D = \nabla J^\top d - \sum_i \nu_i v_i(\bar y)` (a bound of the directional
   derivative, docs/theory.md §6.4; :mod:`robmpc.controllers.sqp.globalization`);
4. stop when :math:`\|d\|_\infty \le` ``step_tol`` and the violation is below
   ``feasibility_tol`` (in the scaled variables), or on the contraction-rate estimate, or
   when the iterate stops moving at the QP solver's noise floor: for
   :data:`NOISE_STALL_ITERATIONS` iterations in a row the accepted move
   :math:`t\|d\|_\infty` is below ``step_tol``, the QP step itself below
   :data:`NOISE_STALL_STEP` ``step_tol``, the merit changes by less than its rounding noise
   and the violation is below ``feasibility_tol`` (an interior-point QP answer at 1e-9 can
   leave steps of 1e-7 that point nowhere, docs/theory.md §6.4).

:func:`sqp_iterate` is that loop. It knows the problem only through an
:class:`SQPSubproblem`: the linearized QP's pattern (:class:`robmpc.transcription.LinearizedQP`)
and the few problem-specific operations (linearize the model, solve the loaded QP, the
terminal law, the elastic QP), which the controller
(:class:`~robmpc.controllers.sqp.SuccessiveLinearizationMPC`) supplies.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.controllers.sqp.globalization import elastic_weight, update_penalties
from robmpc.controllers.sqp.settings import SQPReport, SQPSettings
from robmpc.exceptions import ModelError
from robmpc.status import Status
from robmpc.transcription import LinearizedQP

__all__ = [
    "Linearization",
    "PhaseTimer",
    "SQPOutcome",
    "SQPSubproblem",
    "elastic_step",
    "merit",
    "sqp_iterate",
]

FloatArray = NDArray[np.float64]
_EPS = float(np.finfo(float).eps)

#: Consecutive iterations at the QP solver's noise floor (see :func:`sqp_iterate`) after
#: which the SQP stops as converged.
NOISE_STALL_ITERATIONS = 3

#: The QP step must be below this multiple of ``step_tol`` for the noise-floor stop: a
#: larger step that the line search cannot take is a failure, not convergence.
NOISE_STALL_STEP = 1e3
Linearization = tuple[FloatArray, FloatArray, FloatArray, FloatArray]
"""``(A, B, c, F)`` of a batch of stages: Jacobians, affine offsets, values of the map."""


class PhaseTimer:
    """Wall time of one SQP/RTI step split into linearization, data update and solve (s).

    ``glue`` (everything else) is the total since construction (or since ``t0`` was set)
    minus the three phases.
    """

    __slots__ = ("glue", "lin", "solve", "t0", "upd")

    def __init__(self) -> None:
        self.lin = self.upd = self.solve = 0.0
        self.t0 = time.perf_counter()
        self.glue = 0.0

    def total(self) -> float:
        """Seconds since ``t0``."""
        return time.perf_counter() - self.t0


@dataclass(frozen=True, eq=False)
class SQPSubproblem:
    """The problem-specific pieces of the SQP iteration.

    Attributes
    ----------
    lqp : LinearizedQP
        The QP's fixed pattern: packing of the variables, rows, objective, violations.
    solve_qp : callable
        ``solve_qp(X, U, x0, q, timer, lin, y) -> (solution, y_qp, lambda, F)``: linearize at
        ``(X, U)`` (or use ``lin``, an ``(A, B, c, F)`` already known), load the values, solve;
        ``y_qp`` and ``lambda`` in the variables and rows of ``lqp`` (None when the QP failed),
        ``F = F(X_k, U_k)``. ``y`` is the iterate's decision vector.
    linearize : callable
        ``linearize(X, U) -> (A, B, c, F)`` of the stages of a trajectory (``X`` has ``N+1``
        rows, the last unused).
    linearize_rows : callable
        ``linearize_rows(Xs, U) -> (A, B, c, F)`` at the points ``(Xs[k], U[k])``.
    step : callable
        ``step(Xs, U) -> F``: the model at the points (values only).
    terminal_law : callable
        ``terminal_law(z) -> v``: the input appended when the plan is shifted.
    elastic_qp : callable or None
        ``elastic_qp() -> (LinearizedQP, Solver)``: the l1-elastic QP (built on first use);
        None when no row can be relaxed (no hard state or terminal rows).
    """

    lqp: LinearizedQP
    solve_qp: Callable[..., tuple[Any, FloatArray | None, FloatArray | None, FloatArray]]
    linearize: Callable[[FloatArray, FloatArray], Linearization]
    linearize_rows: Callable[[FloatArray, FloatArray], Linearization]
    step: Callable[[FloatArray, FloatArray], Any]
    terminal_law: Callable[[FloatArray], FloatArray]
    elastic_qp: Callable[[], tuple[LinearizedQP, Any]] | None = None


@dataclass(frozen=True, eq=False)
class SQPOutcome:
    """What :func:`sqp_iterate` returns.

    Attributes
    ----------
    status : Status
    states, inputs : ndarray
        The last iterate, ``(N+1, nx)`` and ``(N, nu)``.
    report : SQPReport
    penalty : (m,) ndarray
        The per-row merit penalties at the end (the next step starts from them).
    shift_linearization : (v_N, (A, B, c, F)) or None
        When the iteration stopped on the rate test right after a full step, the line search
        evaluated that step with the Jacobians of the ``N`` stages *and* of the terminal point
        ``(z_N, terminal_law(z_N))``; rows ``1..N`` of that batch linearize the shifted plan,
        which the next step's first QP needs. None otherwise.
    slacks : dict
        The QP slacks of the last iterate (:meth:`LinearizedQP.slacks`).
    """

    status: Status
    states: FloatArray
    inputs: FloatArray
    report: SQPReport
    penalty: FloatArray
    shift_linearization: tuple[FloatArray, Linearization] | None
    slacks: dict[str, FloatArray]


def merit(
    sub: SQPSubproblem,
    y: FloatArray,
    x0: FloatArray,
    q: FloatArray,
    nu: FloatArray | float,
    Fv: FloatArray | None = None,
    want_objective: bool = True,
    XU: tuple[FloatArray, FloatArray] | None = None,
) -> tuple[float, float, FloatArray | None]:
    """``(phi_nu(y), h(y), v(y))``: merit, l1 violation and the violation per QP row.

    ``phi = J + sum_i nu_i v_i`` (:mod:`robmpc.controllers.sqp.globalization`), the rows
    in the program's (scaled) units; ``Fv`` is ``F`` at the stages of ``y`` when known,
    ``XU`` the states and inputs of ``y`` (``lqp.unpack(y)``) when known.
    ``(inf, inf, None)`` if ``F`` fails; with ``want_objective=False`` phi is nan.
    """
    lqp = sub.lqp
    if Fv is None:
        if XU is None:
            XU = lqp.unpack(y)
        X, U = XU
        try:
            Fv = np.asarray(sub.step(X[:-1], U), dtype=float)
        except ModelError:
            return math.inf, math.inf, None
    v = lqp.violations(y, x0, Fv, XU)
    h = float(v.sum())
    if not math.isfinite(h):
        return math.inf, math.inf, None
    if not want_objective:
        return math.nan, h, v
    J = lqp.objective(y, q)[0]
    return J + float(np.dot(nu, v)) if np.ndim(nu) else J + float(nu) * h, h, v


def elastic_step(
    sub: SQPSubproblem,
    settings: SQPSettings,
    X: FloatArray,
    U: FloatArray,
    x0: FloatArray,
    q: FloatArray,
    tm: PhaseTimer,
    lin: Linearization | None,
    nu: FloatArray,
) -> tuple[FloatArray, FloatArray | None, FloatArray] | None:
    """Solve the l1-elastic QP at ``(X, U)`` (:mod:`~robmpc.controllers.sqp.globalization`).

    The state and terminal rows get slacks with the l1 weight
    ``rho = elastic_weight(nu, settings.elastic_weight)``. Returns ``(y, lambda, sigma)`` in
    the variables and rows of the plain QP (``sigma`` the slacks placed on the relaxed rows,
    zero elsewhere), or None if it fails too.
    """
    assert sub.elastic_qp is not None
    lqp = sub.lqp
    el, solver = sub.elastic_qp()
    t0 = time.perf_counter()
    A, B, c, _ = sub.linearize(X, U) if lin is None else lin
    rho = elastic_weight(nu, settings.elastic_weight)
    qe = np.concatenate([q, np.full(el.n_slack, rho)])
    Ax, lo, up = el.load(x0, A, B, c)
    t1 = time.perf_counter()
    sol = solver.solve(q=qe, l=lo, u=up, Ax=Ax, warm_start=False)
    tm.upd += t1 - t0
    tm.solve += time.perf_counter() - t1
    if not sol.status.is_success or sol.x is None:
        return None
    ye = np.asarray(sol.x)
    n = lqp.n
    y = ye[:n]
    lam = None if sol.y is None else np.asarray(sol.y)[: lqp.m]
    # the linearized violation of each plain row at the step: the slacks of the relaxed
    # (state, terminal) rows, zero elsewhere
    sigma = np.zeros(lqp.m)
    sl = ye[n:]
    rs, rt = lqp.rows.state, lqp.rows.term
    ns_x = rs.stop - rs.start
    sigma[rs] = sl[:ns_x]
    sigma[rt] = sl[ns_x:]
    return y, lam, np.maximum(sigma, 0.0)


def sqp_iterate(
    sub: SQPSubproblem,
    settings: SQPSettings,
    x0: FloatArray,
    q: FloatArray,
    X: FloatArray,
    U: FloatArray,
    *,
    penalty: FloatArray | float = 0.0,
    mode: str = "sqp",
    fill_last: bool = False,
    lin0: Linearization | None = None,
    shift_ok: bool = False,
) -> SQPOutcome:
    """Converged SQP from ``(X, U)`` for the measured state ``x0`` and cost vector ``q``.

    Parameters
    ----------
    sub : SQPSubproblem
        The linearized QP and the problem-specific operations.
    settings : SQPSettings
    x0 : (nx,) ndarray
    q : ndarray
        Linear cost term of the QP (the references).
    X, U : ndarray
        Initial trajectory ``(N+1, nx)``, ``(N, nu)``.
    penalty : float or (m,) ndarray
        Merit penalties to start from (the previous step's).
    mode : str
        Recorded in the report (``"sqp"`` or ``"rti-init"``).
    fill_last : bool
        ``X[-1]`` is a placeholder for ``F(X[-2], U[-1])`` (the shifted guess's terminal
        step), taken from the first linearization batch, which evaluates it anyway.
    lin0 : (A, B, c, F), optional
        The linearization at ``(X[:-1], U)`` if already known (the previous step's last
        line-search batch, :attr:`SQPOutcome.shift_linearization`).
    shift_ok : bool
        Whether the plan will be shifted with :attr:`SQPSubproblem.terminal_law` (then the
        rate stop may evaluate the terminal point and hand the batch on).

    Returns
    -------
    SQPOutcome
    """
    st = settings
    tm = PhaseTimer()
    lqp = sub.lqp
    y = lqp.pack(X, U)
    nu = np.zeros(lqp.m) + penalty  # one penalty per QP row
    monotone = st.penalty_update == "monotone"
    norms: list[float] = []
    sizes: list[float] = []
    stats: list[Status] = []
    its: list[int] = []
    merits: list[float] = []
    status = Status.MAX_ITER
    message = f"iteration limit {st.max_iterations} reached"
    converged = False
    stalled = 0  # consecutive iterations at the QP solver's noise floor
    h = math.nan
    n_elastic = 0
    cache: Linearization | None = lin0
    # (v, J, grad J) at the current y when known (the accepted line-search trial point)
    at_y: tuple[FloatArray, float, FloatArray] | None = None
    shift_lin: tuple[FloatArray, Linearization] | None = None
    # the rate stop can hand the next step its first linearization (SQPOutcome)
    shift_ok = st.contraction_stop and shift_ok
    # the states and inputs of the current y (lqp.unpack(y)), kept with it: one unpack per
    # iterate (None when y changed and was not unpacked yet)
    XU: tuple[FloatArray, FloatArray] | None = None
    for it in range(st.max_iterations):
        shift_lin = None
        if it == st.max_iterations // 2:
            # not converged in half the budget: Powell's decreasing penalties can make the
            # iteration cycle (Chamberlain et al. 1982); the monotone update cannot
            monotone = True
        if XU is None:
            XU = lqp.unpack(y)
        Xc, Uc = XU
        try:
            sol, ys, lam_qp, Fv = sub.solve_qp(Xc, Uc, x0, q, tm, cache, y)
        except ModelError as exc:
            status, message = Status.NUMERICAL_ERROR, f"model evaluation failed: {exc}"
            break
        except np.linalg.LinAlgError as exc:
            status = Status.NUMERICAL_ERROR
            message = f"condensed QP: Hessian not positive definite ({exc})"
            break
        if fill_last:
            # the QP does not depend on X[-1] (only on the linearization of stages
            # 0..N-1), the iterate does: put the terminal step in before the step d
            fill_last = False
            X = X.copy()
            X[-1] = Fv[-1]
            y = lqp.pack(X, U)
            XU = None
        stats.append(sol.status)
        its.append(int(sol.iterations))
        sigma: FloatArray | None = None  # linearized violation left by an elastic step
        if not sol.status.is_success or ys is None:
            ys = None
            if sub.elastic_qp is not None:
                # infeasible linearization: the l1-elastic QP (globalization, Sl1QP)
                el = elastic_step(sub, st, Xc, Uc, x0, q, tm, cache, nu)
                if el is not None:
                    ys, lam_qp, sigma = el
                    n_elastic += 1
        if ys is None:
            status = sol.status
            message = f"QP {len(stats)} ended with status {sol.status.value}"
            break
        d = np.asarray(ys) - y
        dn = float(np.abs(d).max()) if d.size else 0.0
        norms.append(dn)
        t = 1.0
        if dn <= st.step_tol:
            # converged: the full step is below tolerance; feasibility is judged at the
            # linearization point (F(y) is known there), the step changes it by O(dn)
            if at_y is not None:
                h = float(at_y[0].sum())
            else:
                h = merit(sub, y, x0, q, 0.0, Fv, want_objective=False, XU=XU)[1]
            y = y + d
            XU = lqp.unpack(y)
            at_y = None
            sizes.append(1.0)
            merits.append(math.nan)
            if h <= st.feasibility_tol:
                converged = True
                status, message = Status.OPTIMAL, "converged"
                break
            # not yet feasible at the linearization point (h is O(previous step^2)):
            # judge the new point with F only before paying for another QP
            h = merit(sub, y, x0, q, 0.0, want_objective=False, XU=XU)[1]
            if h <= st.feasibility_tol:
                converged = True
                status, message = Status.OPTIMAL, "converged (feasible after the step)"
                break
            if sigma is not None:
                # a stationary point of the l1 penalty that violates the constraints
                status = Status.INFEASIBLE
                message = (
                    f"elastic mode: the iteration stalled at a point with constraint "
                    f"violation {h:.3g} (the problem looks locally infeasible)"
                )
                break
            cache = None  # y moved: the next QP linearizes at the new point
            continue
        if st.globalization == "line_search":
            nu = update_penalties(nu, lam_qp, st.penalty_factor, monotone)
            if at_y is not None:
                v0, J0, grad = at_y
            else:
                v_at_y = merit(sub, y, x0, q, 0.0, Fv, want_objective=False, XU=XU)[2]
                assert v_at_y is not None  # y is an accepted iterate: the model evaluated there
                v0 = v_at_y
                J0, grad = lqp.objective(y, q)
            pen0 = float(nu @ v0)
            phi0 = J0 + pen0
            # directional derivative bound (globalization); an elastic step leaves
            # the linearized violation sigma on the relaxed rows
            D = float(grad @ d) - pen0
            if sigma is not None:
                D += float(nu @ sigma)
            ok = False
            # merit values below this change are rounding noise: the QP tolerance, and
            # the rounding of the defects F(x_k, u_k) - x_{k+1} (relative to the size of
            # F in the model's units, so larger for 350 K than for a deviation of 0)
            if XU is None:
                XU = lqp.unpack(y)
            Xy = XU[0]
            mag = (np.abs(Fv) + np.abs(Xy[1:])) / lqp.x_scale
            noise = 1e-10 * (1.0 + abs(phi0)) + 10.0 * _EPS * float(
                nu[lqp.rows.dyn] @ mag.reshape(-1)
            )
            # an exact QP step has D <= -d'Hd (globalization); the excess measures
            # the QP solver's error along d (an interior-point step at its tolerance can
            # even point uphill), and merit changes below it are not information
            if sigma is None:
                excess = D + float(d @ (lqp.H_op @ d))
                if excess > 0.0:
                    noise += 2.0 * excess
            cache = None
            # with the rate stop about to fire, the next QP will not be needed: evaluate
            # the full step with F only, or (default shift) with the Jacobians of the
            # stages and of the terminal point, which linearize the next step's guess
            expect_stop = False
            if st.contraction_stop and len(norms) >= 2 and norms[-2] > 0:
                th = dn / norms[-2]
                expect_stop = th < 0.5 and th / (1.0 - th) * dn <= st.step_tol
            v_t: FloatArray | None = None
            while t >= st.min_step:
                yt = y + t * d
                XUt = lqp.unpack(yt)
                Xt, Ut = XUt
                Ft = None
                if t == 1.0 and expect_stop and shift_ok:
                    ta = time.perf_counter()
                    try:
                        vN = sub.terminal_law(Xt[-1])
                        Ue = np.concatenate((Ut, vN[None]))
                        A_, B_, c_, F_ = sub.linearize_rows(Xt, Ue)
                    except ModelError:  # e.g. at the terminal point: judge with F only
                        pass
                    else:
                        n_ = lqp.horizon
                        cache = (A_[:n_], B_[:n_], c_[:n_], F_[:n_])
                        shift_lin = (vN, (A_[1:], B_[1:], c_[1:], F_[1:]))
                        Ft = F_[:n_]
                    tm.lin += time.perf_counter() - ta
                elif t == 1.0 and not expect_stop:
                    # full step: evaluate it with the Jacobians (one vectorized call),
                    # reused by the next QP when the step is accepted
                    ta = time.perf_counter()
                    try:
                        cache = sub.linearize(Xt, Ut)
                        Ft = cache[3]
                    except ModelError:
                        cache = None
                    tm.lin += time.perf_counter() - ta
                    if cache is None:
                        t *= st.backtrack
                        continue
                _, h_t, v_t = merit(sub, yt, x0, q, 0.0, Ft, want_objective=False, XU=XUt)
                J_t, g_t = lqp.objective(yt, q)
                phi_t = J_t + float(nu @ v_t) if v_t is not None else math.inf
                if phi_t <= phi0 + st.armijo * t * min(D, 0.0) + noise:
                    ok = True
                    break
                t *= st.backtrack
                cache = shift_lin = None
            if not ok:
                status = Status.NUMERICAL_ERROR
                message = (
                    f"line search failed at iteration {len(stats)} (step {dn:.3g}, "
                    f"directional derivative {D:.3g})"
                )
                break
            merits.append(phi_t)
            h = h_t
            y, XU = yt, XUt
            at_y = (v_t, J_t, g_t) if v_t is not None else None
            # an iterate that no longer moves (t ||d|| below the step tolerance) along a QP
            # step at the solver's resolution, and whose merit changes within its noise, has
            # converged as far as the QP answers allow: stop instead of spending the budget
            at_noise_floor = (
                t * dn <= st.step_tol
                and dn <= NOISE_STALL_STEP * st.step_tol
                and abs(phi_t - phi0) <= noise
                and h <= st.feasibility_tol
            )
            stalled = stalled + 1 if at_noise_floor else 0
            if stalled >= NOISE_STALL_ITERATIONS:
                converged = True
                status = Status.OPTIMAL
                message = (
                    f"converged to the QP solver's accuracy (steps of {dn:.2g}, below "
                    f"{NOISE_STALL_STEP:g} step_tol, change the merit within its rounding noise)"
                )
                sizes.append(t)
                break
        else:
            merits.append(math.nan)
            cache = None
            y = y + t * d
            XU = None
            at_y = None
        sizes.append(t)
        if (
            st.contraction_stop
            and t == 1.0
            and sigma is None
            and len(norms) >= 2
            and st.globalization == "line_search"
            and norms[-2] > 0
        ):
            theta = dn / norms[-2]
            if theta < 0.5 and theta / (1.0 - theta) * dn <= st.step_tol:
                if h <= st.feasibility_tol:
                    converged = True
                    status = Status.OPTIMAL
                    message = f"converged (rate estimate {theta:.2g})"
                    break
    slacks = lqp.slacks(y)
    if XU is None:
        XU = lqp.unpack(y)
    if math.isnan(h):
        h = merit(sub, y, x0, q, 0.0, want_objective=False, XU=XU)[1]
    if n_elastic:
        message += f"; elastic mode (l1-relaxed state/terminal rows) in {n_elastic} QP(s)"
    Xf, Uf = XU
    total = tm.total()
    rep = SQPReport(
        mode=mode,
        iterations=len(stats),
        converged=converged,
        step_norms=tuple(norms),
        step_sizes=tuple(sizes),
        qp_statuses=tuple(stats),
        qp_iterations=tuple(its),
        merit=tuple(merits),
        violation=float(h),
        penalty=float(np.max(nu)) if nu.size else 0.0,
        time_linearize=tm.lin,
        time_update=tm.upd,
        time_solve=tm.solve,
        time_glue=max(total - tm.lin - tm.upd - tm.solve, 0.0),
        message=message,
        elastic_iterations=n_elastic,
    )
    return SQPOutcome(
        status, Xf.copy(), Uf.copy(), rep, nu, shift_lin if converged else None, slacks
    )
