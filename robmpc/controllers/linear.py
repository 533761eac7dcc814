"""Linear MPC controllers: nominal MPC, constraint-tightening MPC, rigid tube MPC.

All three transcribe their (tightened) :class:`robmpc.OCP` once into a QP
(:mod:`robmpc.transcription`), keep one :class:`robmpc.Solver` alive and per step update only
``q, l, u`` (affine in the measured state and the references), warm-started. The tightened
OCP each controller actually solves is ``controller.ocp``; ``controller.to_cvxpy()`` exports
exactly that problem.

Sign convention: ``u = -K x`` (``dlqr``), ``A_K = A - B K``, tube law ``u = v - K (x - z)``.
Disturbances enter as ``x+ = A x + B u + E w + c`` with ``w in W``; the tubes use ``E W``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix
from robmpc.backends import Solver
from robmpc.controllers.base import Controller, ControllerOptions, Plan, _Outcome
from robmpc.cost import riccati_terminal_weight
from robmpc.exceptions import (
    DimensionError,
    OptionError,
    SetError,
    TighteningError,
    ValidationError,
)
from robmpc.ocp import OCP, LiftedSet, constraint_rows
from robmpc.sets import (
    Ellipsoid,
    Polytope,
    max_positively_invariant,
    max_robust_positively_invariant,
)
from robmpc.transcription import Transcription, transcribe
from robmpc.tubes import ReachableSetTube, RigidTube, check_nonempty, ellipsoid_rpi_margin

__all__ = ["MPC", "ConstraintTighteningMPC", "LinearMPCBase", "TubeMPC"]

FloatArray = NDArray[np.float64]


def require_ocp(ocp: Any) -> None:
    """Raise unless ``ocp`` is a :class:`robmpc.OCP` (the first check of the constructors).

    Raises
    ------
    ValidationError
        ``ocp`` is of another type.
    """
    if not isinstance(ocp, OCP):
        raise ValidationError(f"ocp must be a robmpc.OCP, got {type(ocp).__name__}")


def stabilizing_gain(ocp: OCP, K: ArrayLike | None, *, consequence: str = "") -> FloatArray:
    r"""The gain ``K`` of ``u = -K x``: the LQR gain of the cost, or ``K`` checked to stabilize.

    Without ``K``, the infinite-horizon LQR gain of ``ocp.cost`` (``Q``, ``R``, ``S``) on
    ``(A, B)``; a given ``K`` must make :math:`A_K = A - B K` Schur
    (:math:`\max_i |\lambda_i(A_K)| < 1`).

    Parameters
    ----------
    ocp : OCP
        Of a linear model (``A``, ``B``).
    K : (nu, nx) array_like or None
    consequence : str, optional
        Appended to the error message (what an unstable ``A_K`` would break), e.g.
        ``"; the error covariance would grow without bound"``.

    Raises
    ------
    DimensionError
        ``K`` is not ``(nu, nx)``.
    ValidationError
        ``A - B K`` has spectral radius >= 1.
    """
    if K is None:
        Kl, _ = riccati_terminal_weight(ocp.A, ocp.B, ocp.cost.Q, ocp.cost.R, ocp.cost.S)
        return np.asarray(Kl, dtype=float)
    Km = as_matrix("K", K, (ocp.nu, ocp.nx))
    rho = float(np.max(np.abs(np.linalg.eigvals(ocp.A - ocp.B @ Km))))
    if rho >= 1.0:
        raise ValidationError(
            f"K must stabilize the model: A - B K has spectral radius {rho:.4g} >= 1 "
            f"(robmpc uses u = -K x){consequence}"
        )
    return Km


def _disturbance_in_state_space(model: Any, W: Any, nx: int) -> Any:
    """``E W`` as a set in state coordinates (W itself when E is the identity)."""
    if not hasattr(W, "support"):
        raise SetError(
            f"disturbance_set must be a set with a support function (robmpc.Polytope), got "
            f"{type(W).__name__}"
        )
    E = getattr(model, "E", None)
    dim = getattr(W, "dim", None)
    if E is None:
        if dim is not None and dim != nx:
            raise DimensionError(f"disturbance_set has dimension {dim}, expected nx = {nx}")
        return W
    E = np.asarray(E, dtype=float)
    if dim is not None and dim != E.shape[1]:
        raise DimensionError(
            f"disturbance_set has dimension {dim}, but the model has nw = {E.shape[1]} "
            "disturbance inputs (x+ = A x + B u + E w)"
        )
    if E.shape[0] == E.shape[1] and np.array_equal(E, np.eye(nx)):
        return W
    return W.affine_map(E)


def _terminal_polytope(
    ocp: OCP,
    K: FloatArray,
    state_bound: FloatArray | None,
    input_bound: FloatArray | None,
    disturbance: Any,
    max_iter: int,
) -> Any:
    """Maximal (robust) positively invariant set of ``A_K`` in the tightened sets."""
    rows, rhs = [], []
    if ocp.F is not None and state_bound is not None:
        rows.append(ocp.F)
        rhs.append(state_bound)
    if ocp.G is not None and input_bound is not None:
        rows.append(-ocp.G @ K)
        rhs.append(input_bound)
    if not rows:
        return None
    X = Polytope(np.vstack(rows), np.concatenate(rhs))
    A_K = ocp.A - ocp.B @ K
    try:
        if disturbance is None:
            Xf = max_positively_invariant(A_K, X, max_iter=max_iter)
        else:
            Xf = max_robust_positively_invariant(A_K, X, disturbance, max_iter=max_iter)
    except SetError as exc:
        raise TighteningError(
            f"the terminal set (maximal {'robust ' if disturbance is not None else ''}"
            "positively invariant set of the closed loop A - B K inside the tightened "
            f"constraints) could not be computed: {exc}. Tightened bounds: "
            f"{np.array2string(np.concatenate(rhs), precision=4)}"
        ) from exc
    if Xf.is_empty():
        raise TighteningError(
            "the terminal set is empty: the disturbance is too large for the constraints "
            f"(tightened bounds {np.array2string(np.concatenate(rhs), precision=4)})"
        )
    return Xf


def _disturbance_input(model: Any, W: Any, nx: int) -> tuple[FloatArray | None, Any]:
    """``(E, W)`` of ``x+ = A x + B u + E w``, ``w in W``; E is None for the identity."""
    if not hasattr(W, "support"):
        raise SetError(
            f"disturbance_set must be a set with a support function (robmpc.Polytope), got "
            f"{type(W).__name__}"
        )
    E = getattr(model, "E", None)
    dim = getattr(W, "dim", None)
    if E is None or (np.shape(E) == (nx, nx) and np.array_equal(E, np.eye(nx))):
        if dim is not None and dim != nx:
            raise DimensionError(f"disturbance_set has dimension {dim}, expected nx = {nx}")
        return None, W
    E = np.asarray(E, dtype=float)
    if dim is not None and dim != E.shape[1]:
        raise DimensionError(
            f"disturbance_set has dimension {dim}, but the model has nw = {E.shape[1]} "
            "disturbance inputs (x+ = A x + B u + E w)"
        )
    return E, W


def _lifted_size(Z: Any) -> int:
    """Inequality rows that the lifted form of ``x - z0 in Z`` adds to the QP (``s m_W``)."""
    return int(Z.generators.shape[0] * Z.W.n_constraints)


def _z_hrep(Z: Any, nx: int, budget: int | None) -> tuple[FloatArray, FloatArray] | None:
    """``(H, h)`` of ``Z`` for ``x - z0 in Z``; None when it has more than ``budget`` rows.

    Vertex enumeration of mrpi_outer's Minkowski sum grows like a power of its number of
    terms. With a ``budget`` (the rows of the lifted form) it stops at ``budget / (nx - 1)``
    vertices (at least 200): a 3-D polytope with ``V`` vertices has up to ``2 V - 4``
    facets, a polygon ``V``.
    """
    try:
        if budget is not None and hasattr(Z, "generators"):
            P = Z.to_polytope(max_vertices=max(budget // max(nx - 1, 1), 200))
            return None if P.n_constraints > budget else (np.asarray(P.H), np.asarray(P.h))
        return constraint_rows("Z", Z, nx)
    except SetError as exc:
        if budget is not None:
            return None
        raise SetError(
            f"TubeMPC needs an H-representation of Z for x - z0 in Z: {exc}. Pass "
            "your own polytopic RPI set with Z=, or initial_constraint='lifted'"
        ) from exc


def _check_rpi(
    H: FloatArray, h: FloatArray, Z: Any, A_K: FloatArray, E: FloatArray | None, W: Any
) -> None:
    """Raise TighteningError unless ``A_K Z + E W`` lies in ``Z = {H x <= h}``.

    By support functions (Mayne, Seron, Raković 2005 need this robust positive invariance
    for ``x - z in Z`` to hold at every step): row ``i`` holds iff
    ``h_Z(A_K^T H_i) + h_W(E^T H_i) <= h_i``.
    """
    lhs = np.asarray(Z.support(H @ A_K), dtype=float) + np.asarray(
        W.support(H if E is None else H @ E), dtype=float
    )
    width = np.abs(h) + np.abs(np.asarray(Z.support(-H), dtype=float))
    tol = 1e-8 * width + 1e-12 * max(1.0, float(np.max(width)))
    excess = lhs - h
    bad = np.flatnonzero(~(excess <= tol))
    if bad.size == 0:
        return
    i = int(bad[np.argmax(excess[bad] / np.maximum(width[bad], 1e-300))])
    raise TighteningError(
        f"Z is not robustly positively invariant for A_K = A - B K and E W (A_K Z + E W is "
        f"not inside Z): {bad.size} of {H.shape[0]} rows H_i z <= h_i of Z fail "
        "h_Z(A_K^T H_i) + h_W(E^T H_i) <= h_i; the worst is row "
        f"{i}, H_i = {np.array2string(H[i], precision=4)}: {lhs[i]:.6g} > h_i = {h[i]:.6g}, "
        f"by {excess[i]:.3g}. Enlarge Z or leave Z=None (the outer mRPI approximation of "
        "robmpc.mrpi_outer)"
    )


def _check_ellipsoid_rpi(Z: Ellipsoid, A_K: FloatArray, E: FloatArray | None, W: Any) -> None:
    """Raise TighteningError unless the ellipsoid ``Z`` is RPI: ``A_K Z + E W`` inside ``Z``.

    By :func:`robmpc.tubes.ellipsoid_rpi_margin` (an S-lemma test per vertex of ``W``;
    docs/theory.md §10.1); ``Z`` must be centred at the origin.
    """
    if np.any(Z.center != 0.0):
        raise SetError(
            "Z: an ellipsoidal tube must be centred at 0 (x - z in Z); pass Ellipsoid(0, shape)"
        )
    Em = np.eye(A_K.shape[0]) if E is None else E
    margin = ellipsoid_rpi_margin(A_K, np.linalg.inv(Z.shape), 1.0, W, Em)
    if margin < -1e-9:
        raise TighteningError(
            "Z is not robustly positively invariant for A_K = A - B K and E W (A_K Z + E W is "
            f"not inside the ellipsoid Z; S-procedure margin {margin:.3g} < 0). Enlarge Z, or "
            "design Z and K together with robmpc.tubes.design_ellipsoidal_tube (or use "
            "EllipsoidalTubeMPC)"
        )


class LinearMPCBase(Controller):
    """Shared machinery of the linear controllers (transcribe once, persistent solver).

    Attributes
    ----------
    ocp : OCP
        The (tightened) OCP actually solved.
    transcription : Transcription
    solver : robmpc.Solver
    K : (nu, nx) ndarray
        Gain of the tube law / terminal law / fallback (``u = -K x``).
    """

    ocp: OCP
    transcription: Transcription

    def _setup(self, ocp: OCP, K: FloatArray, options: ControllerOptions) -> None:
        Controller.__init__(self, options)
        self.ocp = ocp
        self.nx, self.nu, self.horizon = ocp.nx, ocp.nu, ocp.horizon
        self.K = K
        self.A_K = ocp.A - ocp.B @ K
        self.transcription = transcribe(ocp, options.form)  # type: ignore[arg-type]
        qp = self.transcription.program(np.zeros(ocp.nx))  # an SOCP for an ellipsoidal Z
        name, kwargs = options.backend(qp, options.form)
        self.solver = Solver(qp, name, **kwargs)
        self._refs = (ocp.state_reference, ocp.input_reference)

    def _step_references(self, state_reference: Any, input_reference: Any) -> tuple[Any, Any]:
        """The references of this step: the OCP's, or the per-step ones given to ``step``."""
        if state_reference is None and input_reference is None:
            return self._refs
        return self.ocp.references(state_reference, input_reference)

    def _outcome(
        self, sol: Any, z0: FloatArray, xr: Any, ur: Any, info: dict[str, Any]
    ) -> _Outcome:
        """The :class:`_Outcome` of the QP solution ``sol`` of :attr:`transcription`.

        A failed solve gives no plan; otherwise the plan unpacked from the initial state
        ``z0`` of the QP, whose cost is the OCP's trajectory cost for ``xr, ur`` (kept as
        the last references, for :meth:`_terminal_step`).
        """
        if not sol.status.is_success or sol.x is None:
            return _Outcome(sol.status, None, sol.solve_time, info)
        X, U, slacks = self.transcription.unpack(sol.x, z0)
        assert xr is not None and ur is not None
        self._last_refs = (xr, ur)
        cost_model = self.ocp.cost

        def cost_fn(p: Plan, xr: Any = xr, ur: Any = ur) -> float:
            return cost_model.trajectory_cost(p.states, p.inputs, xr, ur)

        plan = Plan(X, U, sol, slacks, 0, cost_fn)
        return _Outcome(sol.status, plan, sol.solve_time, info)

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        xr, ur = self._step_references(state_reference, input_reference)
        tr = self.transcription
        q, l, u = tr.vectors(x, xr, ur, check=False)
        if tr.initial_cone is None:
            sol = self.solver.solve(q=q, l=l, u=u, warm_start=self.options.warm_start)
        else:  # ellipsoidal initial set: only the cone offset depends on x
            g = tr.initial_cone.offset(x)
            sol = self.solver.solve(q=q, l=l, u=u, g=g, warm_start=self.options.warm_start)
        info: dict[str, Any] = {"iterations": sol.iterations, "solver_wall_time": sol.wall_time}
        return self._outcome(sol, x, xr, ur, info)

    def _terminal_step(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        xr, ur = getattr(self, "_last_refs", self._refs)
        assert xr is not None and ur is not None and self.K is not None
        v = ur[-1] - self.K @ (z - xr[-1])
        return v, self.ocp.A @ z + self.ocp.B @ v + self.ocp.c

    def with_solver(self, solver: str, form: str | None = None, **options: Any) -> Any:
        """A copy of this controller with another backend (sets and tightening are reused).

        ``options`` are :class:`ControllerOptions` fields (``eps_abs``, ``preset``, ...);
        the copy starts without a previous plan (:meth:`Controller.with_options`).
        """
        return self.with_options(solver=solver, form=form or self.options.form, **options)

    def _rebuild_solvers(self) -> None:
        """Transcribe again (the form may have changed) and set up the solver."""
        assert self.K is not None
        self._setup(self.ocp, self.K, self.options)

    def to_cvxpy(self) -> Any:
        """cvxpy export of the problem this controller solves (:meth:`OCP.to_cvxpy`)."""
        return self.ocp.to_cvxpy()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(nx={self.nx}, nu={self.nu}, N={self.horizon}, "
            f"solver={self.options.solver!r}, form={self.options.form!r})"
        )


class MPC(LinearMPCBase):
    """Nominal linear MPC.

    Solves at each step the OCP of :mod:`robmpc.ocp` with ``x_0 = x`` (Mayne, Rawlings, Rao,
    Scokaert, "Constrained model predictive control: Stability and optimality", *Automatica*
    36(6):789-814, 2000; Rawlings, Mayne, Diehl, *Model Predictive Control: Theory,
    Computation, and Design*, 2nd ed., 2017, ch. 2) and applies ``u = v_0``. With the LQR
    terminal weight and a positively invariant terminal set inside the constraints
    (:func:`robmpc.ocp.lqr_terminal_ingredients`) the closed loop is recursively feasible and
    asymptotically stable for the nominal model.

    Parameters
    ----------
    ocp : OCP
    solver : str, optional
        Backend name, or ``"auto"`` (the default): clarabel for the sparse form, DAQP for a
        small condensed QP (:func:`robmpc.controllers.base.resolve_solver`).
    form : {"sparse", "condensed"}, optional
        Transcription (default ``"sparse"``).
    K : (nu, nx) array_like, optional
        Terminal/fallback law ``u = -K x`` (default: LQR gain of the cost).
    options : ControllerOptions, optional
        Solver and failure-handling options; ``solver``, ``form``, ``preset`` and
        ``on_failure`` given here override its fields (:meth:`ControllerOptions.resolve`).
    preset : str, optional
        Backend tolerance preset.
    on_failure : {"fallback", "raise"}, optional
        See :mod:`robmpc.controllers.base` (default ``"fallback"``).
    **solver_keywords
        Deprecated for one release (:class:`DeprecationWarning`): ``warm_start, eps_abs,
        eps_rel, max_iter, time_limit, solver_options``; pass them in ``options``.
    """

    def __init__(
        self,
        ocp: OCP,
        solver: str | None = None,
        form: str | None = None,
        *,
        K: ArrayLike | None = None,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        **solver_keywords: Any,
    ) -> None:
        require_ocp(ocp)
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            form=form,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
        )
        self._setup(ocp, stabilizing_gain(ocp, K), opts)


class ConstraintTighteningMPC(LinearMPCBase):
    """Constraint-tightening robust MPC with the disturbance reachable sets.

    Chisci, Rossiter, Zappa, "Systems with persistent disturbances: predictive control with
    restricted constraints", *Automatica* 37(7):1019-1028, 2001.

    Inputs are parametrized as ``u_k = -K x_k + c_k`` around a stabilizing ``K``; the error
    between the real and the nominal prediction obeys ``e_{k+1} = A_K e_k + E w_k``,
    ``e_0 = 0``, so it lies in ``F_k = sum_{i<k} A_K^i E W`` (Minkowski sum) and the nominal
    constraints are tightened by support-function sums
    (:class:`robmpc.tubes.ReachableSetTube`):

    .. math::

        F_j z_k \\le f_j - \\sum_{i<k} h_W(E^T (A_K^i)^T F_j^T), \\qquad
        G_j v_k \\le g_j - \\sum_{i<k} h_W(-E^T (K A_K^i)^T G_j^T).

    The terminal set is the maximal robust positively invariant set of ``z+ = A_K z + d``,
    ``d in A_K^N E W`` inside the stage-``N`` tightened constraints (state rows and
    ``-G K z <= g - nu_N``); this equals Chisci's condition ``A_K^j z in X ⊖ F_{N+j}`` for all
    ``j >= 0`` and gives recursive feasibility. The applied input is ``u = v_0`` (``z_0 = x``).

    Parameters
    ----------
    ocp : OCP
        Nominal OCP (untightened sets). If it has a terminal set, that set is used as given.
    disturbance_set : Polytope
        ``W`` (dimension ``nw``; mapped by the model's ``E``).
    solver, form, K, options, preset, on_failure, **solver_keywords :
        As for :class:`MPC`.
    max_iter_terminal : int
        Iteration limit of the invariant-set recursion.

    Attributes
    ----------
    tube : ReachableSetTube
    state_margins, input_margins : ndarray
        ``(N+1, m_X)``, ``(N, m_U)``.
    terminal_set : Polytope or None

    Raises
    ------
    TighteningError
        If a tightened set or the terminal set is empty (the message lists the margins).
    """

    def __init__(
        self,
        ocp: OCP,
        disturbance_set: Any,
        solver: str | None = None,
        form: str | None = None,
        *,
        K: ArrayLike | None = None,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        max_iter_terminal: int = 200,
        **solver_keywords: Any,
    ) -> None:
        require_ocp(ocp)
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            form=form,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
        )
        Km = stabilizing_gain(ocp, K)
        N = ocp.horizon
        Wx = _disturbance_in_state_space(ocp.model, disturbance_set, ocp.nx)
        self.disturbance_set = disturbance_set
        A_K = ocp.A - ocp.B @ Km
        self.tube = ReachableSetTube(A_K, Km, Wx)
        mu = nu_m = None
        mu_N = nu_N = None
        if ocp.F is not None:
            assert ocp.f is not None
            mu = self.tube.state_margins(ocp.F, N)
            check_nonempty(ocp.F, ocp.f, mu[1:], name="state")
            mu_N = ocp.f - mu[N]
        if ocp.G is not None:
            assert ocp.g is not None
            nu_all = self.tube.input_margins(ocp.G, N + 1)
            nu_m = nu_all[:N]
            check_nonempty(ocp.G, ocp.g, nu_all, name="input")
            nu_N = ocp.g - nu_all[N]
        self.state_margins = mu
        self.input_margins = nu_m
        terminal = ocp.terminal_set
        if terminal is None:
            AKN = np.linalg.matrix_power(A_K, N)
            D = Wx.affine_map(AKN)
            terminal = _terminal_polytope(ocp, Km, mu_N, nu_N, D, max_iter_terminal)
        self.terminal_set = terminal
        tight = ocp.replace(state_margins=mu, input_margins=nu_m, terminal_set=terminal)
        self._setup(tight, Km, opts)


class TubeMPC(LinearMPCBase):
    """Rigid tube MPC.

    Mayne, Seron, Raković, "Robust model predictive control of constrained linear systems with
    bounded disturbances", *Automatica* 41(2):219-224, 2005.

    With ``Z`` robust positively invariant for ``e+ = A_K e + E w`` (default: the outer mRPI
    approximation of Raković, Kerrigan, Kouramas, Mayne, IEEE TAC 50(3), 2005, via
    :func:`robmpc.mrpi_outer`), the problem is

    .. math::

        \\min_{z_0, v} J(z, v) \\quad\\text{s.t.}\\quad
        x - z_0 \\in Z,\\;
        z_{k+1} = A z_k + B v_k,\\;
        z_k \\in X \\ominus Z,\\; v_k \\in U \\ominus K Z,\\; z_N \\in X_f,

    with the initial nominal state ``z_0`` a decision variable (``x - z_0 in Z`` through an
    H-representation of ``Z``), tightening by support functions
    (:class:`robmpc.tubes.RigidTube`), terminal set ``X_f`` the maximal positively
    invariant set of ``A_K`` in ``(X ⊖ Z) ∩ {z : -K z in U ⊖ K Z}``, and the control
    ``u = v_0 - K (x - z_0)``. Then ``x_k in z_k ⊕ Z`` and the constraints hold for every
    disturbance in ``W``; ``Z`` is robustly exponentially stable.

    Parameters
    ----------
    ocp : OCP
        Nominal OCP (untightened sets). A terminal set in it is used as given.
    disturbance_set : Polytope
        ``W`` (dimension ``nw``).
    solver, form, K, options, preset, on_failure, **solver_keywords :
        As for :class:`MPC`.
    Z : set, optional
        Your own RPI set (needs ``support`` and an H-representation ``H, h`` or
        ``to_polytope()``); default ``mrpi_outer(A_K, W, eps, E=E)``, which handles a
        low-rank ``E`` (a flat ``E W``) too. A given ``Z`` is checked:
        ``h_Z(A_K^T H_i) + h_W(E^T H_i) <= h_i`` for every row ``H_i z <= h_i`` of ``Z``
        (``A_K Z ⊕ E W ⊆ Z``), else :class:`TighteningError` names the worst row. A centred
        :class:`robmpc.Ellipsoid` ``Z = E(0, S)`` is checked by the S-procedure
        (:func:`robmpc.tubes.ellipsoid_rpi_margin`, docs/theory.md §10) and makes
        ``x - z_0 in Z`` the cone ``||S^{-1/2}(x - z_0)|| <= 1``: the program is then an
        SOCP (clarabel or a ``cvxpy:*`` route); see :class:`EllipsoidalTubeMPC` for the LMI
        design of ``Z`` and ``K``.
    eps : float
        Accuracy of the mRPI outer approximation.
    max_s : int
        Largest number of terms of the mRPI outer approximation (``mrpi_outer``'s
        ``max_s``); a slow closed-loop pole needs many, and the lifted form grows with it.
    initial_constraint : {"auto", "hrep", "lifted"}
        How ``x - z_0 in Z`` enters the QP: through an H-representation of ``Z``
        (``Z.to_polytope()``, vertex enumeration of a Minkowski sum of ``s`` terms, for
        ``nx <= 4``; its vertex count grows like a power of ``s``) or through the lifted
        form ``x - z_0 = sum_{i<s} G_i w_i``, ``w_i in W`` (``Z.generators``; ``s * nw``
        extra variables, any dimension; Raković et al. 2005). "auto": the H-representation
        for ``nx <= 4`` when it has no more rows than the lifted form (``s m_W``; the
        vertex enumeration stops early when it cannot), else the lifted form.

    Attributes
    ----------
    tube : RigidTube
    Z : set
        The tube cross-section (``OuterMRPI``; ``Z.to_polytope()`` for plots).
    Z_polytope : Polytope or None
        H-representation used for ``x - z_0 in Z`` (None with the lifted form).
    initial_set : Polytope, LiftedSet or Ellipsoid
        The representation of ``Z`` in the QP (the ellipsoid: a cone of the SOCP).
    tightened_state_set, tightened_input_set : Polytope or None
        ``X ⊖ Z`` and ``U ⊖ K Z``.
    terminal_set : Polytope or None
    state_margins, input_margins : ndarray

    Raises
    ------
    TighteningError
        If ``X ⊖ Z``, ``U ⊖ K Z`` or the terminal set is empty, or a given ``Z`` is not
        robustly positively invariant.
    """

    def __init__(
        self,
        ocp: OCP,
        disturbance_set: Any,
        solver: str | None = None,
        form: str | None = None,
        *,
        K: ArrayLike | None = None,
        Z: Any = None,
        eps: float = 5e-5,
        max_s: int = 200,
        initial_constraint: str = "auto",
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        max_iter_terminal: int = 200,
        **solver_keywords: Any,
    ) -> None:
        require_ocp(ocp)
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            form=form,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
        )
        Km = stabilizing_gain(ocp, K)
        N = ocp.horizon
        A_K = ocp.A - ocp.B @ Km
        self.disturbance_set = disturbance_set
        if initial_constraint not in ("auto", "hrep", "lifted"):
            raise OptionError(
                f"initial_constraint must be 'auto', 'hrep' or 'lifted', got {initial_constraint!r}"
            )
        E, W = _disturbance_input(ocp.model, disturbance_set, ocp.nx)
        if Z is None:
            if not isinstance(W, Polytope):
                raise SetError(
                    "TubeMPC needs a polytopic disturbance set to compute the mRPI outer "
                    "approximation; pass Z= for other sets"
                )
            self.tube = RigidTube(A_K, Km, W, eps, E=E, max_s=max_s)
        else:
            self.tube = RigidTube.from_set(Z, Km, nx=ocp.nx)
        self.Z = self.tube.Z
        lifted_ok = Z is None  # the lifted form needs the generators of mrpi_outer's set
        if initial_constraint == "lifted" and not lifted_ok:
            raise OptionError("initial_constraint='lifted' needs the default Z (mrpi_outer)")
        hrep = None
        if isinstance(Z, Ellipsoid):  # x - z0 in Z is a second-order cone (an SOCP)
            if initial_constraint == "hrep":
                raise OptionError(
                    "initial_constraint='hrep' needs a polytopic Z; an ellipsoidal Z enters as "
                    "a second-order cone: leave initial_constraint='auto'"
                )
            _check_ellipsoid_rpi(Z, A_K, E, W)
        elif initial_constraint == "hrep" or not lifted_ok:
            hrep = _z_hrep(self.Z, ocp.nx, None)
        elif initial_constraint == "auto" and ocp.nx <= 4:
            hrep = _z_hrep(self.Z, ocp.nx, _lifted_size(self.Z))
        if Z is not None and hrep is not None:
            _check_rpi(hrep[0], hrep[1], self.Z, A_K, E, W)
        self.Z_polytope: Any = None
        initial: Any
        if isinstance(Z, Ellipsoid):
            initial = Z
        elif hrep is None:
            initial = LiftedSet(self.Z.generators, self.Z.W)
        else:
            self.Z_polytope = Polytope(*hrep)
            initial = self.Z_polytope
        self.initial_set = initial
        mu = nu_m = None
        self.tightened_state_set = self.tightened_input_set = None
        if ocp.F is not None:
            assert ocp.f is not None
            mu = self.tube.state_margins(ocp.F, N)
            check_nonempty(ocp.F, ocp.f, mu[:1], name="state")
            self.tightened_state_set = Polytope(ocp.F, ocp.f - mu[0])
        if ocp.G is not None:
            assert ocp.g is not None
            nu_m = self.tube.input_margins(ocp.G, N)
            check_nonempty(ocp.G, ocp.g, nu_m[:1], name="input")
            self.tightened_input_set = Polytope(ocp.G, ocp.g - nu_m[0])
        self.state_margins = mu
        self.input_margins = nu_m
        terminal = ocp.terminal_set
        if terminal is None:
            terminal = _terminal_polytope(
                ocp,
                Km,
                None if mu is None else ocp.f - mu[0],
                None if nu_m is None else ocp.g - nu_m[0],
                None,
                max_iter_terminal,
            )
        self.terminal_set = terminal
        tight = ocp.replace(
            state_margins=mu,
            input_margins=nu_m,
            terminal_set=terminal,
            initial_set=initial,
        )
        self._setup(tight, Km, opts)
