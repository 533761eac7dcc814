"""PIQP backend (native ``piqp.SparseSolver``, proximal interior-point QP solver).

PIQP's form is ``min 1/2 x'Px + c'x  s.t.  A x = b,  h_l <= G x <= h_u`` (P upper triangle,
infinite ``h`` allowed). robmpc's equality rows (``l_i = u_i``) go to ``A, b`` and the others to
``G``. Duals: ``P x + c + A' y + G' (z_u - z_l) = 0``, so robmpc's ``y`` is PIQP's ``y`` on
equality rows and ``z_u - z_l`` on the others. Vectors and matrix values are updated in place
with ``update``; a change of which rows are equalities triggers a new setup. As an interior-point
method PIQP has no warm start.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import piqp
import scipy.sparse as sp

from robmpc.backends.base import (
    Backend,
    BackendCapabilities,
    RowPartition,
    RowSelect,
    Settings,
    set_native_options,
    triu_csc,
    triu_mask,
)
from robmpc.programs import QP
from robmpc.solution import Solution
from robmpc.status import USABLE, Status

__all__ = ["STATUS_MAP", "PIQPBackend"]

_S = piqp.Status
STATUS_MAP: dict[Any, Status] = {
    _S.PIQP_SOLVED: Status.OPTIMAL,
    _S.PIQP_MAX_ITER_REACHED: Status.MAX_ITER,
    _S.PIQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
    _S.PIQP_DUAL_INFEASIBLE: Status.UNBOUNDED,
    _S.PIQP_NUMERICS: Status.NUMERICAL_ERROR,
    _S.PIQP_UNSOLVED: Status.NOT_SOLVED,
    _S.PIQP_INVALID_SETTINGS: Status.NUMERICAL_ERROR,
}


def _apply_settings(solver: Any, settings: Settings) -> None:
    """Map robmpc's tolerances to PIQP's three termination tests.

    PIQP stops when the primal residual, the dual residual *and* (``check_duality_gap``,
    on by default) the duality gap are each below ``eps_abs + eps_rel * scale``, with separate
    gap tolerances ``eps_duality_gap_abs`` / ``eps_duality_gap_rel`` (defaults 1e-8 / 1e-9).
    ``eps_abs`` / ``eps_rel`` therefore set both pairs: the residual pair alone would leave
    the gap test at PIQP's default 1e-8, looser than ``preset="high"`` (1e-9) asks.
    """
    settings.check_supported("piqp", {"eps_abs", "eps_rel", "max_iter"})
    st = solver.settings
    st.verbose = settings.verbose
    st.compute_timings = True
    if settings.eps_abs is not None or settings.eps_rel is not None:
        st.check_duality_gap = True
    if settings.eps_abs is not None:
        st.eps_abs = settings.eps_abs
        st.eps_duality_gap_abs = settings.eps_abs
    if settings.eps_rel is not None:
        st.eps_rel = settings.eps_rel
        st.eps_duality_gap_rel = settings.eps_rel
    if settings.max_iter is not None:
        st.max_iter = settings.max_iter
    set_native_options(st, settings.options, "piqp", "piqp.Settings")


class PIQPBackend(Backend):
    """PIQP sparse interior-point solver with in-place vector and matrix-value updates."""

    name = "piqp"
    capabilities = BackendCapabilities(
        qp=True,
        soc=False,
        warm_start=False,
        vector_update=True,
        matrix_update=True,
        prefers="sparse",
        time_limit=False,
    )

    def setup(self, program: QP, settings: Settings) -> None:
        self.program = program
        self.settings = settings
        self._q, self._l, self._u = program.q, program.l, program.u
        self._build(program.P.data, program.A.data)

    def _build(self, Px: np.ndarray, Ax: np.ndarray) -> None:
        prog = self.program
        part = RowPartition(self._l, self._u)
        self._part = part
        self._Pmask = triu_mask(prog.P)
        self._Pt = triu_csc(prog.P, self._Pmask, Px)
        self._selA = RowSelect(prog.A, part.eq)
        self._selG = RowSelect(prog.A, part.ineq)
        s = piqp.SparseSolver()
        _apply_settings(s, self.settings)
        s.setup(
            self._Pt,
            self._q,
            self._selA.matrix(Ax),
            self._l[part.eq],
            self._selG.matrix(Ax),
            self._l[part.ineq],
            self._u[part.ineq],
        )
        self._s = s
        self._Px, self._Ax = Px, Ax

    def update(self, q=None, l=None, u=None, Px=None, Ax=None) -> None:  # type: ignore[no-untyped-def]
        kw: dict[str, Any] = {}
        if q is not None:
            self._q = q
            kw["c"] = q
        if l is not None or u is not None:
            if l is not None:
                self._l = l
            if u is not None:
                self._u = u
            if not self._part.same_eq(self._l, self._u):
                self._build(self._Px if Px is None else Px, self._Ax if Ax is None else Ax)
                return
            p = self._part
            kw["b"] = self._l[p.eq]
            kw["h_l"] = self._l[p.ineq]
            kw["h_u"] = self._u[p.ineq]
        if Px is not None:
            self._Px = Px
            kw["P"] = sp.csc_matrix(
                (Px[self._Pmask], self._Pt.indices, self._Pt.indptr), shape=self._Pt.shape
            )
        if Ax is not None:
            self._Ax = Ax
            kw["A"] = self._selA.matrix(Ax)
            kw["G"] = self._selG.matrix(Ax)
        if kw:
            self._s.update(**kw)

    def solve(self, warm_start=True) -> Solution:  # type: ignore[no-untyped-def]
        st = self._s.solve()
        r = self._s.result
        info = r.info
        status = STATUS_MAP.get(st, Status.NOT_SOLVED)
        x: np.ndarray | None = None
        duals = None
        if status in USABLE:
            # piqp's result vectors are views of the solver's workspace (overwritten by the next
            # solve): copy them now, reorder the duals only when y is first read
            x = np.array(r.x)
            part = self._part
            y_eq = np.array(r.y) if part.eq.size else None
            z_u = np.array(r.z_u) if part.ineq.size else None
            z_l = np.array(r.z_l) if part.ineq.size else None

            def duals() -> tuple[np.ndarray, None]:
                return part.eq_ineq_duals(y_eq, None if z_u is None else z_u - z_l), None

        return Solution(
            status,
            x,
            None,
            float(info.primal_obj),
            int(info.iter),
            float(info.solve_time),
            float(info.setup_time),
            0.0,
            "piqp",
            self.program,
            raw_status=st,
            info=info,
            duals=duals,
        )
