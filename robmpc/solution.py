"""The result of a solve: :class:`Solution`.

Sign convention of the duals (every backend converts its solver's convention to this one):

.. math::

    P x + q + A^\\top y - \\sum_i G_i^\\top z_i = 0,

with ``y_i > 0`` when the upper bound ``u_i`` is active, ``y_i < 0`` when the lower bound
``l_i`` is active, ``y_i = 0`` for inactive rows (either sign for equalities), and each cone
dual ``z_i`` in the (self-dual) second-order cone. The Lagrangian is
``L = 1/2 x'Px + q'x + y_+'(Ax - u) + y_-'(l - Ax) - sum_i z_i'(G_i x + g_i)`` with
``y = y_+ - y_-``.

Residuals are computed from the problem data, not taken from the solver, and only when asked.

Public names
------------
:class:`Solution`
    Status, primal ``x``, duals ``y`` and ``z``, objective, times and iterations of one solve;
    the residuals (``primal_residual``, ``dual_residual``, ``duality_gap``,
    ``kkt_residuals``) and ``raise_for_status``.
:data:`CONSTRAINT_TOL`
    The constraint excess (``1e-6``, the default preset's ``eps_abs``) below which
    simulations, studies and input projections count no violation.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.exceptions import InfeasibleError, SolveError
from robmpc.programs import QP
from robmpc.status import Status

__all__ = ["CONSTRAINT_TOL", "Solution"]

FloatArray = NDArray[np.float64]

#: Constraint excess that is solver accuracy, not a violation: the absolute tolerance of the
#: backends' default preset (``eps_abs = 1e-6``). :meth:`robmpc.Trajectory.violations`,
#: :func:`robmpc.studies.closed_loop_cost` and a controller's input projection
#: (``ControlStep.projected``) all count an excess ``max_j (H_j z - h_j)`` only above it.
CONSTRAINT_TOL = 1e-6


class Solution:
    """Outcome of one solve.

    Attributes
    ----------
    status : robmpc.Status
        Mapped from the solver's own status (one status map per backend module).
    x : (n,) ndarray or None
        Primal solution (None when the solver returned none).
    y : (m,) ndarray or None
        Duals of ``l <= A x <= u`` in robmpc's convention (see the module docstring).
    z : list of ndarray or None
        Duals of the cone blocks (SOCP only), each in its second-order cone.
    objective : float
        ``1/2 x'Px + q'x`` as reported by the solver (``nan`` if none).
    iterations : int
        Solver iterations (``-1`` if unknown).
    solve_time : float
        The solver's own solve time in seconds (``nan`` if it does not report one).
    setup_time : float
        Setup / factorization time reported by the solver or measured around the setup call
        (0 for a warm re-solve without setup).
    wall_time : float
        robmpc's wall time for this call (update + solve + result conversion), seconds.
    solver : str
        Backend name, e.g. ``"osqp"``, ``"qpsolvers:quadprog"``, ``"cvxpy:CLARABEL"``.
    raw_status : object
        The solver's own status value.
    info : object
        The solver's own info / result object (for debugging; not stable API).
    """

    __slots__ = (
        "_Ax",
        "_Px",
        "_duals",
        "_l",
        "_program",
        "_q",
        "_u",
        "_y",
        "_z",
        "info",
        "iterations",
        "objective",
        "raw_status",
        "setup_time",
        "solve_time",
        "solver",
        "status",
        "wall_time",
        "x",
    )

    def __init__(
        self,
        status: Status,
        x: FloatArray | None,
        y: FloatArray | None,
        objective: float,
        iterations: int,
        solve_time: float,
        setup_time: float,
        wall_time: float,
        solver: str,
        program: QP,
        *,
        z: list[FloatArray] | None = None,
        raw_status: Any = None,
        info: Any = None,
        data: tuple[Any, Any, Any, Any, Any] | None = None,
        duals: Callable[[], tuple[FloatArray | None, list[FloatArray] | None]] | None = None,
    ) -> None:
        self.status = status
        self.x = x
        self._y = y
        self._z = z
        # lazy duals: a backend whose result object is a per-solve snapshot may pass a callable
        # returning (y, z), converted only when y or z is first read
        self._duals = duals
        self.objective = objective
        self.iterations = iterations
        self.solve_time = solve_time
        self.setup_time = setup_time
        self.wall_time = wall_time
        self.solver = solver
        self.raw_status = raw_status
        self.info = info
        self._program = program
        # data actually solved when it differs from program: (q, l, u, Px, Ax), None = same
        if data is None:
            self._q = self._l = self._u = self._Px = self._Ax = None
        else:
            self._q, self._l, self._u, self._Px, self._Ax = data

    # ------------------------------------------------------------------------------------------
    def _load_duals(self) -> None:
        fn = self._duals
        self._duals = None
        if fn is not None:
            self._y, self._z = fn()

    @property
    def y(self) -> FloatArray | None:
        """Duals of ``l <= A x <= u`` (robmpc's sign convention, see the module docstring)."""
        if self._duals is not None:
            self._load_duals()
        return self._y

    @y.setter
    def y(self, value: FloatArray | None) -> None:
        self._duals = None
        self._y = value

    @property
    def z(self) -> list[FloatArray] | None:
        """Cone duals (SOCP only), each in its second-order cone."""
        if self._duals is not None:
            self._load_duals()
        return self._z

    @z.setter
    def z(self, value: list[FloatArray] | None) -> None:
        if self._duals is not None:
            self._load_duals()
        self._z = value

    @property
    def program(self) -> QP:
        """The program with the data of this solve (vectors and matrix values as updated)."""
        p = self._program
        if (
            self._q is None
            and self._l is None
            and self._u is None
            and self._Px is None
            and (self._Ax is None)
        ):
            return p
        P = p.P
        if self._Px is not None:
            P = sp.csc_matrix((self._Px, p.P.indices, p.P.indptr), shape=p.P.shape)
        A = p.A
        if self._Ax is not None:
            A = sp.csc_matrix((self._Ax, p.A.indices, p.A.indptr), shape=p.A.shape)
        return QP._unchecked(
            P,
            p.q if self._q is None else self._q,
            A,
            p.l if self._l is None else self._l,
            p.u if self._u is None else self._u,
            p.cones,
        )

    @property
    def success(self) -> bool:
        """``status.is_success`` (OPTIMAL or OPTIMAL_INACCURATE)."""
        return self.status.is_success

    def _need_x(self) -> FloatArray:
        if self.x is None:
            raise SolveError(
                f"no primal solution to evaluate (status {self.status.value})", self.status
            )
        return self.x

    def primal_residual(self) -> float:
        """Largest violation of ``l <= A x <= u`` and of the cones at ``x`` (inf-norm).

        Computed from the data; 0 means feasible.
        """
        x = self._need_x()
        prog = self.program
        r = 0.0
        if prog.m:
            Ax = prog.A @ x
            r = float(max(np.max(Ax - prog.u, initial=0.0), np.max(prog.l - Ax, initial=0.0)))
        for c in prog.cones:
            r = max(r, c.residual(x))
        return r

    def dual_residual(self) -> float:
        """``||P x + q + A^T y - sum G_i^T z_i||_inf`` (stationarity), from the data.

        Missing duals count as zero. Dual feasibility of ``y`` (sign pattern versus the active
        bounds) is measured by :meth:`duality_gap`.
        """
        x = self._need_x()
        prog = self.program
        g = prog.P @ x + prog.q
        if self.y is not None and prog.m:
            g = g + prog.A.T @ self.y
        if self.z is not None:
            for c, zi in zip(prog.cones, self.z):
                g = g - c.G.T @ zi
        return float(np.max(np.abs(g), initial=0.0))

    def duality_gap(self) -> float:
        """``|primal objective - dual objective|`` from the data.

        The dual objective is ``-1/2 x'Px - sum_i (u_i y_i^+ - l_i y_i^-) - sum_i g_i'z_i``
        (``y^+ = max(y, 0)``, ``y^- = max(-y, 0)``). Dual mass on an infinite bound (a tiny
        wrong-sign multiplier of a first-order solver) is left out here; it shows in
        :meth:`dual_residual` and :meth:`dual_infeasibility`.
        """
        x = self._need_x()
        prog = self.program
        xPx = float(x @ (prog.P @ x))
        primal = 0.5 * xPx + float(prog.q @ x)
        dual = -0.5 * xPx
        if self.y is not None and prog.m:
            fu = np.isfinite(prog.u)
            fl = np.isfinite(prog.l)
            yp = np.where(fu, np.maximum(self.y, 0.0), 0.0)
            ym = np.where(fl, np.maximum(-self.y, 0.0), 0.0)
            dual -= float(np.sum(np.where(fu, prog.u, 0.0) * yp))
            dual += float(np.sum(np.where(fl, prog.l, 0.0) * ym))
        if self.z is not None:
            for c, zi in zip(prog.cones, self.z):
                dual -= float(c.g @ zi)
        return float(abs(primal - dual))

    def dual_infeasibility(self) -> float:
        """Largest dual mass on an infinite bound, and cone-dual violation (0 when feasible).

        ``max_i y_i^+`` over rows with ``u_i = +inf``, ``max_i y_i^-`` over rows with
        ``l_i = -inf``, and ``max(0, ||z_w|| - z_t)`` for each cone dual.
        """
        self._need_x()
        prog = self.program
        r = 0.0
        if self.y is not None and prog.m:
            r = float(
                max(
                    np.max(np.where(np.isinf(prog.u), self.y, 0.0), initial=0.0),
                    np.max(np.where(np.isinf(prog.l), -self.y, 0.0), initial=0.0),
                )
            )
        if self.z is not None:
            for zi in self.z:
                r = max(r, float(np.linalg.norm(zi[1:]) - zi[0]))
        return r

    def kkt_residuals(self) -> dict[str, float]:
        """``{"primal", "dual", "gap", "dual_infeasibility"}`` residuals in one call."""
        return {
            "primal": self.primal_residual(),
            "dual": self.dual_residual(),
            "gap": self.duality_gap(),
            "dual_infeasibility": self.dual_infeasibility(),
        }

    def raise_for_status(self) -> Solution:
        """Raise unless the solve succeeded; return ``self`` otherwise (for chaining).

        Raises
        ------
        InfeasibleError
            The solver reported (possibly inaccurate) primal infeasibility.
        SolveError
            Any other non-success status (unbounded, limits, numerical error, not solved).
        """
        st = self.status
        if st.is_success:
            return self
        if st.is_infeasible:
            raise InfeasibleError(f"{self.solver}: problem is infeasible ({st.value})", st)
        hint = ""
        if st.is_limit:
            hint = "; raise max_iter / time_limit or use preset='low'"
        raise SolveError(f"{self.solver}: solve failed with status {st.value}{hint}", st)

    def __repr__(self) -> str:
        return (
            f"Solution(status={self.status.value}, solver={self.solver!r}, "
            f"objective={self.objective:.6g}, iterations={self.iterations}, "
            f"solve_time={self.solve_time:.3g}s, wall_time={self.wall_time:.3g}s)"
        )
