"""ProxQP backend (native ``proxsuite.proxqp.sparse.QP``, proximal augmented Lagrangian).

ProxQP's form is ``min 1/2 x'Hx + g'x  s.t.  A x = b,  l <= C x <= u`` with infinite bounds
allowed; its duals satisfy ``H x + g + A' y + C' z = 0`` with ``z > 0`` at an active upper
bound, i.e. robmpc's convention on both blocks. Equality rows go to ``A, b``, the others to
``C``; a change of which rows are equalities triggers a new setup. Vectors and matrix values are
updated in place with ``update``.

Dense or sparse: small or dense programs (``n <= 100`` or nonzero density of ``[P; A]`` at least
25%) use ``proxqp.dense.QP``, the others ``proxqp.sparse.QP``. The sparse solver returned a
spurious PRIMAL_INFEASIBLE on qpbenchmark's LIPMWALK28 (n = 16, dense data) that the dense
solver solves.

Warm start: in proxsuite 0.8.0, starting from the previous result after an ``update``
(``WARM_START_WITH_PREVIOUS_RESULT``) returned spurious infeasibility in a share of solves, so
every solve uses ``EQUALITY_CONSTRAINED_INITIAL_GUESS`` (the capability reports no warm start).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import proxsuite
import scipy.sparse as sp

from robmpc.backends.base import (
    Backend,
    BackendCapabilities,
    RowPartition,
    RowSelect,
    Settings,
    set_native_options,
)
from robmpc.programs import QP
from robmpc.solution import Solution
from robmpc.status import USABLE, Status

__all__ = ["STATUS_MAP", "ProxQPBackend"]

_pq = proxsuite.proxqp
_O = _pq.QPSolverOutput
STATUS_MAP: dict[Any, Status] = {
    _O.PROXQP_SOLVED: Status.OPTIMAL,
    _O.PROXQP_MAX_ITER_REACHED: Status.MAX_ITER,
    _O.PROXQP_PRIMAL_INFEASIBLE: Status.INFEASIBLE,
    _O.PROXQP_DUAL_INFEASIBLE: Status.UNBOUNDED,
    # "closest primal feasible" is a least-squares answer to an infeasible problem
    _O.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: Status.INFEASIBLE_INACCURATE,
    _O.PROXQP_NOT_RUN: Status.NOT_SOLVED,
}


def _apply_settings(qp: Any, settings: Settings) -> None:
    settings.check_supported("proxqp", {"eps_abs", "eps_rel", "max_iter"})
    st = qp.settings
    st.verbose = settings.verbose
    st.compute_timings = True
    st.initial_guess = _pq.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
    # without the gap check ProxQP stops on primal/dual residuals alone, which accepted points
    # 0.2% off the optimal objective on qpbenchmark's LIPMWALK0 at eps 1e-6
    st.check_duality_gap = True
    if settings.eps_abs is not None:
        st.eps_abs = settings.eps_abs
        st.eps_duality_gap_abs = settings.eps_abs
    if settings.eps_rel is not None:
        st.eps_rel = settings.eps_rel
        st.eps_duality_gap_rel = settings.eps_rel
    if settings.max_iter is not None:
        st.max_iter = settings.max_iter
    set_native_options(st, settings.options, "proxqp", "proxsuite.proxqp.Settings")


class ProxQPBackend(Backend):
    """ProxQP (dense or sparse) solver with in-place vector and matrix-value updates."""

    name = "proxqp"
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
        self._selA = RowSelect(prog.A, part.eq)
        self._selC = RowSelect(prog.A, part.ineq)
        n, m = prog.n, prog.m
        density = (prog.P.nnz + prog.A.nnz) / max(1, n * (n + m))
        self._dense = n <= 100 or density >= 0.25
        neq, nin = part.eq.size, part.ineq.size
        qp = (_pq.dense if self._dense else _pq.sparse).QP(n, neq, nin)
        _apply_settings(qp, self.settings)
        qp.init(
            self._H(Px),
            self._q,
            self._mat(self._selA, Ax) if neq else None,
            self._l[part.eq] if neq else None,
            self._mat(self._selC, Ax) if nin else None,
            self._l[part.ineq] if nin else None,
            self._u[part.ineq] if nin else None,
        )
        self._qp = qp
        self._Px, self._Ax = Px, Ax
        self._first = True

    def _H(self, Px: np.ndarray) -> Any:
        prog = self.program
        H = sp.csc_matrix((Px, prog.P.indices, prog.P.indptr), shape=prog.P.shape)
        return np.asfortranarray(H.toarray()) if self._dense else H

    def _mat(self, sel: RowSelect, Ax: np.ndarray) -> Any:
        M = sel.matrix(Ax)
        return np.asfortranarray(M.toarray()) if self._dense else M

    def update(self, q=None, l=None, u=None, Px=None, Ax=None) -> None:  # type: ignore[no-untyped-def]
        kw: dict[str, Any] = {}
        p = self._part
        if q is not None:
            self._q = q
            kw["g"] = q
        if l is not None or u is not None:
            if l is not None:
                self._l = l
            if u is not None:
                self._u = u
            if not p.same_eq(self._l, self._u):
                self._build(self._Px if Px is None else Px, self._Ax if Ax is None else Ax)
                return
            if p.eq.size:
                kw["b"] = self._l[p.eq]
            if p.ineq.size:
                kw["l"] = self._l[p.ineq]
                kw["u"] = self._u[p.ineq]
        if Px is not None:
            self._Px = Px
            kw["H"] = self._H(Px)
        if Ax is not None:
            self._Ax = Ax
            if p.eq.size:
                kw["A"] = self._mat(self._selA, Ax)
            if p.ineq.size:
                kw["C"] = self._mat(self._selC, Ax)
        if kw:
            self._qp.update(**kw)

    def solve(self, warm_start=True) -> Solution:  # type: ignore[no-untyped-def]
        self._qp.solve()
        r = self._qp.results
        info = r.info
        status = STATUS_MAP.get(info.status, Status.NOT_SOLVED)
        x: np.ndarray | None = None
        duals = None
        if status in USABLE:
            # r.x, r.y, r.z refer to the solver's results (overwritten by the next solve): copy
            # them now; the eq / ineq reordering of the duals waits until y is first read
            x = np.array(r.x)
            part = self._part
            y_eq = np.array(r.y) if part.eq.size else None
            y_in = np.array(r.z) if part.ineq.size else None

            def duals() -> tuple[np.ndarray, None]:
                return part.eq_ineq_duals(y_eq, y_in), None

        setup_time = float(info.setup_time) * 1e-6 if self._first else 0.0
        self._first = False
        return Solution(
            status,
            x,
            None,
            float(info.objValue),
            int(info.iter),
            float(info.solve_time) * 1e-6,  # proxsuite reports microseconds
            setup_time,
            0.0,
            "proxqp",
            self.program,
            raw_status=info.status,
            info=info,
            duals=duals,
        )
