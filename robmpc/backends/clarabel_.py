"""Clarabel backend (native persistent API, QP and SOCP).

Conic form: ``min 1/2 x'Px + q'x  s.t.  A_c x + s = b, s in K``. robmpc's rows map to

* equality rows ``l_i = u_i``: ``A_i x + s = l_i``, ``s`` in the zero cone;
* finite upper bounds: ``A_i x + s = u_i``, finite lower bounds: ``-A_i x + s = -l_i``, both in
  the nonnegative cone (infinite bounds are dropped);
* each cone ``||G[1:]x + g[1:]|| <= G[0]x + g[0]``: ``-G x + s = g``, ``s`` in the SOC.

Clarabel's stationarity ``P x + q + A_c' z = 0`` gives ``y_i = z`` on equality and upper rows and
``y_i = -z`` on lower rows, and the cone duals directly. Data updates (``solver.update``) need
``presolve_enable = False`` and ``input_sparse_dropzeros = False``, which this backend sets. Of
the matrices only the entries that differ from the loaded ones are sent (an ``(indices,
values)`` update), the vectors ``q`` and ``b`` whole. A change of which rows are equalities or
have finite bounds needs a new setup (done automatically). Clarabel is an interior-point
method: there is no warm start.
"""

from __future__ import annotations

import time
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp

from robmpc.backends.base import (
    Backend,
    BackendCapabilities,
    RowPartition,
    Settings,
    set_native_options,
    triu_csc,
    triu_mask,
)
from robmpc.programs import QP
from robmpc.solution import Solution
from robmpc.status import Status

__all__ = ["STATUS_MAP", "ClarabelBackend"]

_S = clarabel.SolverStatus
STATUS_MAP: dict[Any, Status] = {
    _S.Solved: Status.OPTIMAL,
    _S.AlmostSolved: Status.OPTIMAL_INACCURATE,
    _S.PrimalInfeasible: Status.INFEASIBLE,
    _S.AlmostPrimalInfeasible: Status.INFEASIBLE_INACCURATE,
    _S.DualInfeasible: Status.UNBOUNDED,
    _S.AlmostDualInfeasible: Status.UNBOUNDED_INACCURATE,
    _S.MaxIterations: Status.MAX_ITER,
    _S.MaxTime: Status.TIME_LIMIT,
    _S.NumericalError: Status.NUMERICAL_ERROR,
    _S.InsufficientProgress: Status.NUMERICAL_ERROR,
    _S.Unsolved: Status.NOT_SOLVED,
}
if hasattr(_S, "CallbackTerminated"):
    STATUS_MAP[_S.CallbackTerminated] = Status.NOT_SOLVED


def clarabel_settings(settings: Settings) -> Any:
    """Map robmpc settings to ``clarabel.DefaultSettings`` (data updates enabled)."""
    st = clarabel.DefaultSettings()
    st.verbose = settings.verbose
    st.presolve_enable = False
    st.input_sparse_dropzeros = False
    if settings.eps_abs is not None:
        st.tol_gap_abs = settings.eps_abs
        st.tol_feas = settings.eps_abs
    if settings.eps_rel is not None:
        st.tol_gap_rel = settings.eps_rel
    if settings.max_iter is not None:
        st.max_iter = settings.max_iter
    if settings.time_limit is not None:
        st.time_limit = settings.time_limit
    set_native_options(st, settings.options, "clarabel", "clarabel.DefaultSettings")
    return st


class ClarabelBackend(Backend):
    """Clarabel interior-point solver, QPs and SOCPs, with in-place data updates."""

    name = "clarabel"
    capabilities = BackendCapabilities(
        qp=True,
        soc=True,
        warm_start=False,
        vector_update=True,
        matrix_update=True,
        cone_update=True,
        prefers="sparse",
        time_limit=True,
    )

    def setup(self, program: QP, settings: Settings) -> None:
        self.program = program
        self.settings = settings
        self._st = clarabel_settings(settings)
        self._q = program.q
        self._l = program.l
        self._u = program.u
        cones = program.cones
        self._cone_data = np.concatenate([c.G.data for c in cones]) if cones else np.zeros(0)
        self._g = np.concatenate([c.g for c in cones]) if cones else np.zeros(0)
        self._build(program.P.data, program.A.data)

    def _build(self, Px: np.ndarray, Ax: np.ndarray) -> None:
        prog = self.program
        m, n = prog.m, prog.n
        part = RowPartition(self._l, self._u)
        self._part = part
        self._kinds = self._row_kinds()
        neq, nup, nlo = part.eq.size, part.up.size, part.lo.size
        # labelled stacked constraint matrix: entries refer to A.data (+-(k+1)) or cone data
        lab_A = sp.csc_matrix(
            (np.arange(1, prog.A.nnz + 1, dtype=float), prog.A.indices, prog.A.indptr),
            shape=(m, n),
        )
        rows = np.concatenate([part.eq, part.up, part.lo])
        signs = np.concatenate([np.ones(neq + nup), -np.ones(nlo)])
        S = sp.csc_matrix((signs, (np.arange(rows.size), rows)), shape=(rows.size, m))
        blocks = [S @ lab_A]
        offset = prog.A.nnz
        for c in prog.cones:
            G = c.G.tocsc()
            blocks.append(
                sp.csc_matrix(
                    (-(offset + 1 + np.arange(G.nnz, dtype=float)), G.indices, G.indptr),
                    shape=G.shape,
                )
            )
            offset += G.nnz
        L = sp.vstack(blocks, format="csc") if blocks else sp.csc_matrix((0, n))
        L.sort_indices()
        lab = L.data
        self._perm = (np.abs(lab) - 1).astype(np.int64)
        self._sign = np.sign(lab)
        self._Lpattern = (L.indices.astype(np.int64), L.indptr.astype(np.int64), L.shape)
        self._Pmask = triu_mask(prog.P)
        # b = [l[eq], u[up], -l[lo], g] as one signed gather from [l, u, g]
        self._bidx = np.concatenate(
            [part.eq, m + part.up, part.lo, 2 * m + np.arange(self._g.size)]
        ).astype(np.int64)
        self._bsign = np.concatenate([np.ones(neq + nup), -np.ones(nlo), np.ones(self._g.size)])
        Pt = triu_csc(prog.P, self._Pmask, Px)
        Ac = self._Ac(Ax)
        b = self._b()
        cones: list[Any] = []
        if neq:
            cones.append(clarabel.ZeroConeT(neq))
        if nup + nlo:
            cones.append(clarabel.NonnegativeConeT(nup + nlo))
        for c in prog.cones:
            cones.append(clarabel.SecondOrderConeT(c.dim))
        self._neq, self._nup, self._nlo = neq, nup, nlo
        self._nlin = neq + nup + nlo
        t0 = time.perf_counter()
        self._solver = clarabel.DefaultSolver(Pt, self._q, Ac, b, cones, self._st)
        self._setup_time = time.perf_counter() - t0
        self._Px_cur = Px
        self._Ax_cur = Ax
        # the (unscaled) matrix data Clarabel holds, to send only the entries that change
        self._loaded = {"A": Ac.data.copy(), "P": Pt.data.copy()}

    def _row_kinds(self) -> bytes:
        """Equality rows and finite bounds of the current ``l, u`` (what the setup depends on)."""
        l, u = self._l, self._u
        return (l == u).tobytes() + (u < np.inf).tobytes() + (l > -np.inf).tobytes()

    def _Ac(self, Ax: np.ndarray) -> sp.csc_matrix:
        idx, ptr, shape = self._Lpattern
        return sp.csc_matrix((self._Ac_data(Ax), idx, ptr), shape=shape)

    def _Ac_data(self, Ax: np.ndarray) -> np.ndarray:
        src = np.concatenate([Ax, self._cone_data]) if self._cone_data.size else Ax
        return self._sign * src[self._perm]

    def _b(self) -> np.ndarray:
        src = np.concatenate([self._l, self._u, self._g])
        return self._bsign * src[self._bidx]

    def update(self, q=None, l=None, u=None, Px=None, Ax=None, *, Gx=None, g=None) -> None:  # type: ignore[no-untyped-def]
        """Vectors, matrix values and cone values in place (one ``solver.update`` call).

        The cone rows are rows of Clarabel's ``A`` and ``b`` (``-G x + s = g``), so new cone
        values ``Gx`` / ``g`` are a value update of ``A`` / ``b`` with the setup pattern. Of
        ``P`` and ``A`` only the entries that differ from the data Clarabel holds are sent (as
        an ``(indices, values)`` update when they are fewer than half); vectors are sent whole
        (cheaper than finding their changes).
        """
        # Python lists, not arrays: clarabel 0.11 reads an ndarray element by element, a
        # list much faster even counting tolist() (docs/performance.md)
        send: dict[str, Any] = {}
        if Gx is not None:
            self._cone_data = Gx
            if Ax is None:
                Ax = self._Ax_cur
        if g is not None:
            self._g = g
        if q is not None:
            self._q = q
            send["q"] = q.tolist()
        if l is not None or u is not None:
            if l is not None:
                self._l = l
            if u is not None:
                self._u = u
            if self._row_kinds() != self._kinds:  # cheaper than RowPartition.same
                self._build(self._Px_cur if Px is None else Px, self._Ax_cur if Ax is None else Ax)
                return
            send["b"] = self._b().tolist()
        elif g is not None:
            send["b"] = self._b().tolist()
        if Px is not None:
            self._Px_cur = Px
            self._send_changed(send, "P", Px[self._Pmask])
        if Ax is not None:
            self._Ax_cur = Ax
            self._send_changed(send, "A", self._Ac_data(Ax))
        if send:
            self._solver.update(**send)

    def _send_changed(self, send: dict[str, Any], key: str, val: np.ndarray) -> None:
        """Queue the entries of matrix data ``val`` that differ from the loaded ones."""
        idx = (val != self._loaded[key]).nonzero()[0]
        if idx.size:
            self._loaded[key] = val
            send[key] = (
                (idx.tolist(), val[idx].tolist()) if 2 * idx.size < val.size else val.tolist()
            )

    def solve(self, warm_start=True) -> Solution:  # type: ignore[no-untyped-def]
        r = self._solver.solve()
        status = STATUS_MAP.get(r.status, Status.NOT_SOLVED)
        x = np.fromiter(r.x, dtype=np.float64, count=self.program.n)
        setup_time, self._setup_time = self._setup_time, 0.0
        # r is a per-solve snapshot, so the duals can be converted lazily (only if asked)
        part, neq, nup, nlin = self._part, self._neq, self._nup, self._nlin
        m, cones = self.program.m, self.program.cones

        def duals() -> tuple[np.ndarray, list[np.ndarray] | None]:
            z = np.fromiter(r.z, dtype=np.float64)
            y = np.zeros(m)
            y[part.eq] = z[:neq]
            y[part.up] = z[neq : neq + nup]
            y[part.lo] -= z[neq + nup : nlin]
            zc = None
            if cones:
                zc = []
                k = nlin
                for c in cones:
                    zc.append(z[k : k + c.dim])
                    k += c.dim
            return y, zc

        return Solution(
            status,
            x,
            None,
            r.obj_val,
            r.iterations,
            r.solve_time,
            setup_time,
            0.0,
            "clarabel",
            self.program,
            raw_status=r.status,
            info=r,
            duals=duals,
        )
