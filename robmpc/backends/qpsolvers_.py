"""The generic ``"qpsolvers:<name>"`` route: any QP solver qpsolvers finds installed.

Each solve rebuilds a :class:`qpsolvers.Problem` in its ``G x <= h, A x = b`` form from the
current data (equality rows to ``A, b``; finite upper bounds to ``G`` rows, finite lower bounds
to ``-G`` rows) and calls :func:`qpsolvers.solve_problem`; nothing persists between calls, so
updates are cheap and solves are not. Dense matrices go to solvers that qpsolvers lists as dense
only. Duals: qpsolvers' ``P x + q + G' z + A' y = 0`` maps to robmpc's ``y`` by scattering
``z_up``, ``-z_lo`` and ``y``.

Status map: qpsolvers only reports ``found``: True -> OPTIMAL, False -> NOT_SOLVED (the route
cannot tell infeasible from unbounded or from a limit; use the native backend for that).
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from robmpc.backends.base import (
    Backend,
    BackendCapabilities,
    RowPartition,
    Settings,
    mapped_options,
)
from robmpc.programs import QP
from robmpc.solution import Solution
from robmpc.status import Status

__all__ = ["STATUS_MAP", "QpsolversBackend"]

#: ``solution.found`` -> Status
STATUS_MAP: dict[bool | None, Status] = {
    True: Status.OPTIMAL,
    False: Status.NOT_SOLVED,
    None: Status.NOT_SOLVED,
}

#: robmpc setting -> the keyword of each solver behind qpsolvers (None: no equivalent);
#: PIQP and DAQP: every termination tolerance follows the preset, as in the native backends
_OPTION_NAMES: dict[str, dict[str, tuple[str, ...]]] = {
    "osqp": {
        "eps_abs": ("eps_abs",),
        "eps_rel": ("eps_rel",),
        "max_iter": ("max_iter",),
        "time_limit": ("time_limit",),
    },
    "proxqp": {"eps_abs": ("eps_abs",), "eps_rel": ("eps_rel",), "max_iter": ("max_iter",)},
    "piqp": {
        "eps_abs": ("eps_abs", "eps_duality_gap_abs"),
        "eps_rel": ("eps_rel", "eps_duality_gap_rel"),
        "max_iter": ("max_iter",),
    },
    "clarabel": {
        "eps_abs": ("tol_gap_abs", "tol_feas"),
        "eps_rel": ("tol_gap_rel",),
        "max_iter": ("max_iter",),
        "time_limit": ("time_limit",),
    },
    "scs": {
        "eps_abs": ("eps_abs",),
        "eps_rel": ("eps_rel",),
        "max_iter": ("max_iters",),
        "time_limit": ("time_limit_secs",),
    },
    "cvxopt": {
        "eps_abs": ("abstol", "feastol"),
        "eps_rel": ("reltol",),
        "max_iter": ("maxiters",),
    },
    "ecos": {"eps_abs": ("abstol", "feastol"), "eps_rel": ("reltol",), "max_iter": ("max_iters",)},
    "highs": {
        "eps_abs": ("primal_feasibility_tolerance", "dual_feasibility_tolerance"),
        "time_limit": ("time_limit",),
    },
    "daqp": {
        "eps_abs": ("primal_tol", "dual_tol"),
        "max_iter": ("iter_limit",),
        "time_limit": ("time_limit",),
    },
    "quadprog": {},
}

#: solvers whose qpsolvers interface uses ``initvals``
_WARM = frozenset({"osqp", "proxqp", "scs", "cvxopt"})


def qpsolvers_options(sub: str, settings: Settings) -> dict[str, Any]:
    """Map robmpc settings to the keyword arguments of ``qpsolvers.solve_problem``."""
    kw = mapped_options(settings, _OPTION_NAMES.get(sub, {}), f"qpsolvers:{sub}")
    kw.update(settings.options)
    return kw


class QpsolversBackend(Backend):
    """Generic qpsolvers route (rebuilt each call)."""

    name = "qpsolvers"

    def __init__(self, sub: str) -> None:
        import qpsolvers

        self.sub = sub
        self.name = f"qpsolvers:{sub}"  # type: ignore[misc]
        self._dense = sub in qpsolvers.dense_solvers and sub not in qpsolvers.sparse_solvers
        self.capabilities = BackendCapabilities(  # type: ignore[misc]
            qp=True,
            soc=False,
            warm_start=sub in _WARM,
            vector_update=False,
            matrix_update=False,
            prefers="dense" if self._dense else "sparse",
            time_limit="time_limit" in _OPTION_NAMES.get(sub, {}),
            detects_infeasibility=False,
        )

    def setup(self, program: QP, settings: Settings) -> None:
        self.program = program
        self.settings = settings
        self._kw = qpsolvers_options(self.sub, settings)
        self._q, self._l, self._u = program.q, program.l, program.u
        self._Px, self._Ax = program.P.data, program.A.data
        self._x: np.ndarray | None = None

    def update(self, q=None, l=None, u=None, Px=None, Ax=None) -> None:  # type: ignore[no-untyped-def]
        if q is not None:
            self._q = q
        if l is not None:
            self._l = l
        if u is not None:
            self._u = u
        if Px is not None:
            self._Px = Px
        if Ax is not None:
            self._Ax = Ax

    def solve(self, warm_start=True) -> Solution:  # type: ignore[no-untyped-def]
        import qpsolvers

        prog = self.program
        t0 = time.perf_counter()
        P = sp.csc_matrix((self._Px, prog.P.indices, prog.P.indptr), shape=prog.P.shape)
        A = sp.csc_matrix((self._Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape).tocsr()
        part = RowPartition(self._l, self._u)
        G = (
            sp.vstack([A[part.up], -A[part.lo]], format="csc")
            if part.up.size + part.lo.size
            else None
        )
        h = np.concatenate([self._u[part.up], -self._l[part.lo]]) if G is not None else None
        Aeq = A[part.eq].tocsc() if part.eq.size else None
        b = self._l[part.eq] if part.eq.size else None
        if self._dense:
            P = P.toarray()
            G = G.toarray() if G is not None else None
            Aeq = Aeq.toarray() if Aeq is not None else None
        problem = qpsolvers.Problem(P, self._q, G, h, Aeq, b)
        initvals = None
        if self.capabilities.warm_start:
            if warm_start is True:
                initvals = self._x
            elif warm_start is not False:
                initvals = warm_start[0]
        build = time.perf_counter() - t0
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(
                problem, self.sub, initvals=initvals, verbose=self.settings.verbose, **self._kw
            )
        status = STATUS_MAP.get(sol.found, Status.NOT_SOLVED)
        x = y = None
        obj = float("nan")
        if sol.found and sol.x is not None:
            x = np.asarray(sol.x, dtype=float)
            self._x = x
            y = np.zeros(prog.m)
            if sol.y is not None and part.eq.size:
                y[part.eq] = sol.y
            if sol.z is not None and G is not None:
                nup = part.up.size
                y[part.up] += sol.z[:nup]
                y[part.lo] -= sol.z[nup:]
            obj = float(0.5 * x @ (P @ x) + self._q @ x)
        st = getattr(sol, "solve_time", None)
        solve_time = float(st) if st is not None else float("nan")
        iters = -1
        return Solution(
            status,
            x,
            y,
            obj,
            iters,
            float(solve_time),
            build + float(getattr(sol, "build_time", 0.0) or 0.0),
            0.0,
            self.name,
            self.program,
            raw_status=sol.found,
            info=sol,
        )
