"""The ``"cvxpy:<SOLVER>"`` route: the program as a cvxpy problem.

For modeling freedom, offline work and as the test oracle — not the online path. The problem is
built once with ``cp.Parameter`` for ``q`` and the finite parts of ``l, u`` (DPP), so re-solves
with new vectors reuse cvxpy's canonicalization; new matrix values, or a change of which rows are
equalities / have finite bounds, rebuild it; so do new cone values (``Gx`` / ``g``).

Constraints: ``A_eq x == b``, ``A_up x <= u``, ``A_lo x >= l`` and ``cp.SOC(G[0]x + g[0],
G[1:]x + g[1:])``. cvxpy's duals are nonnegative for the inequalities and its equality dual
enters the Lagrangian with a plus sign, so robmpc's ``y`` is ``dual_up - dual_lo`` (plus the
equality dual); the SOC dual ``(z_t, z_w)`` is robmpc's cone dual.
"""

from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from robmpc.backends.base import (
    Backend,
    BackendCapabilities,
    RowPartition,
    Settings,
    mapped_options,
)
from robmpc.exceptions import OptionError
from robmpc.programs import QP, cones_with_values
from robmpc.solution import Solution
from robmpc.status import Status

__all__ = ["SOC_SOLVERS", "STATUS_MAP", "CvxpyBackend", "qp_capable"]

STATUS_MAP: dict[str | None, Status] = {
    cp.OPTIMAL: Status.OPTIMAL,
    cp.OPTIMAL_INACCURATE: Status.OPTIMAL_INACCURATE,
    cp.INFEASIBLE: Status.INFEASIBLE,
    cp.INFEASIBLE_INACCURATE: Status.INFEASIBLE_INACCURATE,
    cp.UNBOUNDED: Status.UNBOUNDED,
    cp.UNBOUNDED_INACCURATE: Status.UNBOUNDED_INACCURATE,
    cp.USER_LIMIT: Status.MAX_ITER,  # cvxpy merges iteration and time limits
    cp.SOLVER_ERROR: Status.NUMERICAL_ERROR,
    None: Status.NOT_SOLVED,
}


def _soc_solvers() -> frozenset[str]:
    from cvxpy.constraints import SOC
    from cvxpy.reductions.solvers.defines import SOLVER_MAP_CONIC

    return frozenset(
        k
        for k, v in SOLVER_MAP_CONIC.items()
        if SOC in v.SUPPORTED_CONSTRAINTS and k not in {"ECOS_BB"}
    )


#: cvxpy solvers that accept second-order cones (continuous problems).
SOC_SOLVERS: frozenset[str] = _soc_solvers()


def qp_capable(name: str) -> bool:
    """True when cvxpy can send a (continuous) QP to solver ``name``."""
    from cvxpy.reductions.solvers.defines import QP_SOLVERS

    return name in QP_SOLVERS or name in SOC_SOLVERS


#: robmpc setting -> cvxpy solve() keywords per solver
_OPTION_NAMES: dict[str, dict[str, tuple[str, ...]]] = {
    "OSQP": {
        "eps_abs": ("eps_abs",),
        "eps_rel": ("eps_rel",),
        "max_iter": ("max_iter",),
        "time_limit": ("time_limit",),
    },
    "CLARABEL": {
        "eps_abs": ("tol_gap_abs", "tol_feas"),
        "eps_rel": ("tol_gap_rel",),
        "max_iter": ("max_iter",),
        "time_limit": ("time_limit",),
    },
    "SCS": {
        "eps_abs": ("eps_abs",),
        "eps_rel": ("eps_rel",),
        "max_iter": ("max_iters",),
        "time_limit": ("time_limit_secs",),
    },
    "ECOS": {"eps_abs": ("abstol", "feastol"), "eps_rel": ("reltol",), "max_iter": ("max_iters",)},
    "CVXOPT": {
        "eps_abs": ("abstol", "feastol"),
        "eps_rel": ("reltol",),
        "max_iter": ("max_iters",),
    },
    # PIQP and DAQP: every termination tolerance follows the preset, as in the native backends
    "PIQP": {
        "eps_abs": ("eps_abs", "eps_duality_gap_abs"),
        "eps_rel": ("eps_rel", "eps_duality_gap_rel"),
        "max_iter": ("max_iter",),
    },
    "PROXQP": {"eps_abs": ("eps_abs",), "eps_rel": ("eps_rel",), "max_iter": ("max_iter",)},
    "DAQP": {"eps_abs": ("primal_tol", "dual_tol"), "max_iter": ("iter_limit",)},
    "HIGHS": {"time_limit": ("time_limit",)},
}


def cvxpy_options(sub: str, settings: Settings) -> dict[str, Any]:
    """Map robmpc settings to the solver keywords of ``cvxpy.Problem.solve``."""
    kw = mapped_options(settings, _OPTION_NAMES.get(sub, {}), f"cvxpy:{sub}")
    reserved = {"solver", "warm_start", "verbose"}
    bad = reserved & set(settings.options)
    if bad:
        raise OptionError(f"options may not set {sorted(bad)}; robmpc passes those itself")
    kw.update(settings.options)
    return kw


class CvxpyBackend(Backend):
    """cvxpy route with Parameters for q, l, u."""

    name = "cvxpy"

    def __init__(self, sub: str) -> None:
        self.sub = sub
        self.name = f"cvxpy:{sub}"  # type: ignore[misc]
        self.capabilities = BackendCapabilities(  # type: ignore[misc]
            qp=True,
            soc=sub in SOC_SOLVERS,
            warm_start=sub != "PROXQP",
            vector_update=True,
            matrix_update=False,
            prefers="sparse",
            time_limit="time_limit" in _OPTION_NAMES.get(sub, {}),
        )

    def setup(self, program: QP, settings: Settings) -> None:
        if not qp_capable(self.sub):
            raise OptionError(
                f"cvxpy solver {self.sub!r} cannot solve continuous QPs (LP or mixed-integer "
                "only); pick e.g. cvxpy:CLARABEL, cvxpy:OSQP"
            )
        self.program = program
        self.settings = settings
        self._kw = cvxpy_options(self.sub, settings)
        self._q, self._l, self._u = program.q, program.l, program.u
        self._Px, self._Ax = program.P.data, program.A.data
        self._cones = program.cones
        self._build()

    def _build(self) -> None:
        prog = self.program
        n = prog.n
        part = RowPartition(self._l, self._u)
        self._part = part
        P = sp.csc_matrix((self._Px, prog.P.indices, prog.P.indptr), shape=prog.P.shape)
        A = sp.csc_matrix((self._Ax, prog.A.indices, prog.A.indptr), shape=prog.A.shape).tocsr()
        x = cp.Variable(n)
        qpar = cp.Parameter(n, value=self._q)
        obj: Any = qpar @ x
        if P.nnz and np.any(P.data != 0):
            obj = obj + 0.5 * cp.quad_form(x, cp.psd_wrap(P))
        cons: list[Any] = []
        self._pars: dict[str, Any] = {"q": qpar}
        self._ceq = self._cup = self._clo = None
        if part.eq.size:
            b = cp.Parameter(part.eq.size, value=self._l[part.eq])
            self._ceq = A[part.eq] @ x == b
            cons.append(self._ceq)
            self._pars["b"] = b
        if part.up.size:
            up = cp.Parameter(part.up.size, value=self._u[part.up])
            self._cup = A[part.up] @ x <= up
            cons.append(self._cup)
            self._pars["u"] = up
        if part.lo.size:
            lo = cp.Parameter(part.lo.size, value=self._l[part.lo])
            self._clo = A[part.lo] @ x >= lo
            cons.append(self._clo)
            self._pars["l"] = lo
        self._csoc = []
        for c in self._cones:
            G = c.G.tocsr()
            t = G[0] @ x + c.g[0]
            w = G[1:] @ x + c.g[1:]
            con = cp.SOC(cp.reshape(t, (), order="C") if t.shape != () else t, w)
            self._csoc.append(con)
            cons.append(con)
        self._x = x
        self._prob = cp.Problem(cp.Minimize(obj), cons)
        self._P = P

    def update(self, q=None, l=None, u=None, Px=None, Ax=None, *, Gx=None, g=None) -> None:  # type: ignore[no-untyped-def]
        """New vectors go into the Parameters; new P, A or cone values rebuild the problem."""
        rebuild = False
        if Gx is not None or g is not None:
            self._cones = cones_with_values(self._cones, Gx, g)
            rebuild = True
        if q is not None:
            self._q = q
        if l is not None:
            self._l = l
        if u is not None:
            self._u = u
        if Px is not None:
            self._Px = Px
            rebuild = True
        if Ax is not None:
            self._Ax = Ax
            rebuild = True
        if (l is not None or u is not None) and not self._part.same(self._l, self._u):
            rebuild = True
        if rebuild:
            self._build()
            return
        p = self._part
        self._pars["q"].value = self._q
        if "b" in self._pars:
            self._pars["b"].value = self._l[p.eq]
        if "u" in self._pars:
            self._pars["u"].value = self._u[p.up]
        if "l" in self._pars:
            self._pars["l"].value = self._l[p.lo]

    def solve(self, warm_start=True) -> Solution:  # type: ignore[no-untyped-def]
        prob = self._prob
        if warm_start is not True and warm_start is not False and warm_start[0] is not None:
            self._x.value = np.asarray(warm_start[0], dtype=float)
        try:
            with warnings.catch_warnings():
                # "Solution may be inaccurate": the status says so (OPTIMAL_INACCURATE)
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(
                    solver=self.sub,
                    # cvxpy 1.9's PROXQP interface fails in its warm-start update path
                    warm_start=warm_start is not False and self.sub != "PROXQP",
                    verbose=self.settings.verbose,
                    **self._kw,
                )
            raw = prob.status
        except cp.SolverError as exc:
            raw = cp.SOLVER_ERROR
            self._last_error = exc
        status = STATUS_MAP.get(raw, Status.NOT_SOLVED)
        x = y = None
        zc: list[np.ndarray] | None = None
        if (status.is_success or status.is_limit) and self._x.value is not None:
            x = np.array(self._x.value, dtype=float).reshape(-1)
            p = self._part
            y = np.zeros(self.program.m)
            if self._ceq is not None and self._ceq.dual_value is not None:
                y[p.eq] = self._ceq.dual_value
            if self._cup is not None and self._cup.dual_value is not None:
                y[p.up] += self._cup.dual_value
            if self._clo is not None and self._clo.dual_value is not None:
                y[p.lo] -= self._clo.dual_value
            if self._csoc:
                zs: list[np.ndarray] = []
                for con in self._csoc:
                    dv = con.dual_value
                    if dv is None:
                        break
                    zs.append(
                        np.concatenate([np.atleast_1d(dv[0]).ravel(), np.asarray(dv[1]).ravel()])
                    )
                zc = zs if len(zs) == len(self._csoc) else None
        stats = prob.solver_stats if raw != cp.SOLVER_ERROR else None
        solve_time = float(stats.solve_time) if stats and stats.solve_time is not None else np.nan
        setup_time = float(stats.setup_time) if stats and stats.setup_time is not None else 0.0
        iters = int(stats.num_iters) if stats and stats.num_iters is not None else -1
        obj = float(prob.value) if x is not None and prob.value is not None else float("nan")
        return Solution(
            status,
            x,
            y,
            obj,
            iters,
            solve_time,
            setup_time,
            0.0,
            self.name,
            self.program,
            z=zc,
            raw_status=raw,
            info=stats,
        )
