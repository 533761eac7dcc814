"""DAQP backend (native ``daqp.Model``: dense dual active-set QP solver).

DAQP solves ``min 1/2 x'Hx + f'x  s.t.  blower <= A x <= bupper`` with dense ``H`` and ``A`` and
per-row sense flags (5 = equality), so robmpc's form maps one to one; its multipliers satisfy
``H x + f + A' lam = 0`` with ``lam > 0`` at an active upper bound, which is robmpc's
convention. It is meant for dense / condensed problems (small n). Vector, sense and matrix
updates go through ``Model.update``; the working set of the previous solve stays in the
workspace, which is DAQP's warm start. A cold start re-sets the sense flags (clearing the
working set); an explicit warm start marks the rows with a nonzero dual as active (at the upper
bound for ``y > 0``, at the lower bound for ``y < 0``).

A singular ``H`` (e.g. an LP) is handled by DAQP's proximal-point iterations
(``eps_prox < 0`` = automatic, the default).

A positive definite ``H = R'R`` (Cholesky) is passed to DAQP in the variables ``z = R x``, as
``H = I``, ``f = R^{-T} q``, ``A R^{-1}`` (same rows, so the same bounds, duals and objective;
``x = R^{-1} z``). DAQP's update of ``A`` is several times cheaper with an identity ``H`` than
with a nearly diagonal one, even counting the product ``A R^{-1}`` (measurements in
docs/performance.md), which matters when ``Ax`` changes every solve. Singular or badly
conditioned ``H``, or an explicit ``eps_prox >= 0``, keep the original form. The switch to this
form happens at the first ``Ax`` update (one new setup, the working set is lost once): a solver
whose ``A`` never changes keeps the original form and saves the two products ``R^{-T} q`` and
``R^{-1} z`` per solve (a noticeable part of a warm DAQP re-solve of a small condensed MPC QP).

From the first ``Ax`` update on (the same new setup; with ``A`` fixed every row stays a general
row, which measured as fast for vector-only updates), rows with one structural entry ``a x_j``
(bounds, ``x0`` equalities) are passed as DAQP simple bounds on its variable ``j`` (the first
``ms`` entries of ``bupper`` / ``blower``), which DAQP
handles without a row of ``A``: in the original form always (``a != 0``), in the ``z = R x`` form
when row ``j`` of ``R^-1`` has no nonzero off its diagonal (``x_j = R^-1_jj z_j``; for a block
diagonal ``H`` every variable but the non-last ones of each dense block); the other single-entry
rows stay general rows. Several rows on one variable are intersected per update; the
multiplier of the bound goes back to the rows attaining the active end (``y_r = mu / c_r``
with ``c_r`` the row's coefficient in DAQP's variable, shared equally on ties), so the duals stay
per row in robmpc's convention. Disjoint ranges on one variable are reported as INFEASIBLE
without calling DAQP (whose setup rejects a bound with lower > upper). A bound coefficient
updated to 0 re-partitions (new setup); one changing sign carries the working set over per row.
In the ``z = R x`` form the general rows ``A[G] R^-1`` are a fixed linear map of ``Ax``,
precomputed (rebuilt with ``Px``) as a gather, a product and, where several entries meet, a
bincount, instead of a dense product per update (and, for small maps, without scipy's sparse
dispatch, whose fixed cost per call dominates at these sizes).

Per update only what changed is redone, each check exact (bytes of the inputs): DAQP's ``f``
when ``q`` changed; the variables' bounds (intersection, ties, conflicts, the per-row dual
factors) when the bound rows' ``l`` / ``u`` or coefficients changed (in an SQP only the ``x0``
rows do, once per sampling instant), else only the general rows' bounds are gathered. With at
most two rows per variable (an upper / lower pair) the intersection is one ``np.minimum`` and
the duals are ``lam[src] * factor`` per row (``factor = 1 / c_r`` at the active end, else 0);
ties (two rows at one end) and three or more rows per variable take the general mapping.
(Where the time of an update goes, DAQP's own work against the Python around it, is measured in
docs/performance.md.)
"""

from __future__ import annotations

import math
from typing import Any

import daqp
import numpy as np
import scipy.sparse as sp

from robmpc.backends.base import Backend, BackendCapabilities, Settings
from robmpc.exceptions import OptionError
from robmpc.programs import QP
from robmpc.solution import Solution
from robmpc.status import SUCCESS, USABLE, Status

__all__ = ["STATUS_MAP", "DAQPBackend"]

#: DAQP exit flags -> robmpc Status (see https://darnstrom.github.io/daqp/parameters).
STATUS_MAP: dict[int, Status] = {
    1: Status.OPTIMAL,
    2: Status.OPTIMAL,  # soft optimal: only soft constraints (sense 8) violated
    -1: Status.INFEASIBLE,
    -2: Status.NUMERICAL_ERROR,  # cycling
    -3: Status.UNBOUNDED,
    -4: Status.MAX_ITER,
    -5: Status.NUMERICAL_ERROR,  # nonconvex
    -6: Status.NUMERICAL_ERROR,  # overdetermined initial working set
    -7: Status.TIME_LIMIT,
}

_SETTING_KEYS = frozenset(
    {
        "primal_tol",
        "dual_tol",
        "zero_tol",
        "pivot_tol",
        "progress_tol",
        "cycle_tol",
        "iter_limit",
        "fval_bound",
        "eps_prox",
        "eta_prox",
        "rho_soft",
        "w_soft",
        "rel_subopt",
        "abs_subopt",
        "sing_tol",
        "refactor_tol",
        "time_limit",
        "eq_reduction",
        "presolve",
    }
)

_GATHER_MAX = 800  # entries of the A -> A[G] R^-1 map up to which it is a gather (else scipy)
_EQ = 5  # ACTIVE | IMMUTABLE
_ACTIVE = 1
_LOWER = 2


def daqp_settings(settings: Settings) -> dict[str, Any]:
    """Map robmpc settings to DAQP settings.

    ``eps_abs`` is DAQP's ``primal_tol`` (constraint violation) and ``dual_tol`` (how negative
    a multiplier of the working set may be at termination), DAQP's two termination tests, as
    qpbenchmark configures it. DAQP is an exact active-set method; ``eps_rel`` has no
    equivalent and only applies when set explicitly, as an error. Left at DAQP's own
    ``dual_tol``, the stationarity residual does not follow the preset (on qpbenchmark's
    QUADCMPC problems it stays at 5e-7 for every ``primal_tol``); with ``dual_tol = eps_abs``
    it shrinks with the tolerance.
    """
    settings.check_supported("daqp", {"eps_abs", "max_iter", "time_limit"})
    kw: dict[str, Any] = {}
    if settings.eps_abs is not None:
        kw["primal_tol"] = settings.eps_abs
        kw["dual_tol"] = settings.eps_abs
    if settings.max_iter is not None:
        kw["iter_limit"] = settings.max_iter
    if settings.time_limit is not None:
        kw["time_limit"] = settings.time_limit
    for key, val in settings.options.items():
        if key not in _SETTING_KEYS:
            raise OptionError(f"daqp has no setting {key!r}; settings: {sorted(_SETTING_KEYS)}")
        kw[key] = val
    return kw


class DAQPBackend(Backend):
    """DAQP dense active-set solver with in-place updates and working-set warm start."""

    name = "daqp"
    capabilities = BackendCapabilities(
        qp=True,
        soc=False,
        warm_start=True,
        vector_update=True,
        matrix_update=True,
        prefers="dense",
        time_limit=True,
    )

    def setup(self, program: QP, settings: Settings) -> None:
        self.program = program
        self.settings = settings
        P, A = program.P, program.A
        self._n, self._m = program.n, program.m
        self._H = np.ascontiguousarray(P.toarray())
        self._Pij = (P.indices, np.repeat(np.arange(P.shape[1]), np.diff(P.indptr)))
        self._Acols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
        self._Ax = np.array(A.data, dtype=np.float64)
        self._f = program.q
        self._bu = program.u
        self._bl = program.l
        # rows with one structural entry (bound candidates): entry index in A.data, variable
        counts = np.bincount(A.indices, minlength=A.shape[0])
        ent = np.flatnonzero(counts[A.indices] == 1)
        self._s_ent = ent
        self._s_row = A.indices[ent]
        self._s_var = self._Acols[ent]
        # DAQP cannot take m = 0: give it one free row 0 x in (-inf, inf), never active.
        self._free_row = A.shape[0] == 0
        # the z = R x form only once A values change (see _factor): until then DAQP gets the
        # problem as is, which saves two matrix-vector products per solve (R^-T q, R^-1 z)
        self._transform = False
        self._last_y: np.ndarray | None = None
        self._factor()
        self._d = self._new_model(daqp_settings(settings), check=True)

    def _new_model(self, kw: dict[str, Any], *, check: bool = False) -> Any:
        """Partition the rows, build the maps and set a new DAQP model up with settings ``kw``."""
        self._partition()
        d = daqp.Model()
        if self._Ri is None:
            H, f = self._H, self._f
        else:
            H, f = self._eye, self._Ri.T @ self._f
        self._q_raw = self._f.tobytes()  # the q DAQP's f is from
        d.setup(H, f, self._general_matrix(), *self._daqp_bounds())
        if kw:
            try:
                d.settings = kw
            except (TypeError, ValueError) as exc:
                if check:
                    raise OptionError(f"daqp settings {kw}: {exc}") from exc
                raise
        return d

    def _factor(self) -> None:
        """``H = R'R``: DAQP then sees ``z = R x`` with ``H = I`` (see the class notes).

        ``_Rc`` is ``R^-1`` when the form applies (positive definite, well conditioned ``H``),
        ``_Ri`` the one in use: ``_Rc`` once an ``Ax`` update has been seen, else None.
        """
        self._Ri: np.ndarray | None = None
        self._Rc: np.ndarray | None = None
        n = self._H.shape[0]
        if n == 0 or self.settings.options.get("eps_prox", -1.0) >= 0:
            return
        try:
            L = np.linalg.cholesky(self._H)
        except np.linalg.LinAlgError:
            return  # singular H: DAQP's proximal iterations on the original problem
        d = np.abs(np.diag(L))
        if not np.all(np.isfinite(L)) or d.min() <= 1e-6 * d.max():
            return  # badly conditioned: keep the original form
        self._Rc = np.ascontiguousarray(np.linalg.inv(L.T))
        self._eye = np.eye(n)
        if self._transform:
            self._Ri = self._Rc

    def _partition(self) -> None:
        """Split the rows into DAQP simple bounds and general rows; build the value maps.

        A row with one structural entry ``a x_j`` (``a != 0`` now) is a simple bound of DAQP's
        variable ``j`` when ``x_j`` is a multiple of DAQP's ``j``-th variable: always in the
        original form, and in the ``z = R x`` form when row ``j`` of ``R^-1`` has no nonzero
        but its diagonal (then ``a x_j = a R^-1_jj z_j``). The bound rows of one variable are
        intersected (``max`` of the lower, ``min`` of the upper ends, per update); the
        multiplier of the bound goes back to the rows attaining the active end (split equally
        on ties), divided by their coefficient. All other rows stay general rows of DAQP, in
        their order, after the ``ms = max bound variable + 1`` bounds.
        """
        n, m, Ri = self._n, self._m, self._Ri
        ent, var = self._s_ent, self._s_var
        ok = self._Ax[ent] != 0
        if not self._transform:
            # A has not changed yet: all rows stay general (bounds would add a gather and a
            # dual mapping to every vector-only update without making it faster)
            ok[:] = False
        elif Ri is not None:
            ok &= np.count_nonzero(Ri, axis=1)[var] == 1
        ent, var, row = ent[ok], var[ok], self._s_row[ok]
        order = np.lexsort((row, var))
        ent, var, row = ent[order], var[order], row[order]
        self._b_ent, self._b_row = ent, row
        self._b_scale = np.ones(ent.size) if Ri is None else np.diag(Ri)[var]
        gvar, gstart, ginv = np.unique(var, return_index=True, return_inverse=True)
        self._g_var, self._g_start, self._b_grp = gvar, gstart, ginv
        self._dups = gvar.size < var.size
        ms = int(gvar[-1]) + 1 if gvar.size else 0
        self._ms = ms
        isb = np.zeros(m, dtype=bool)
        isb[row] = True
        G = np.flatnonzero(~isb)
        self._G = G
        self._allgen = G.size == m
        mg = G.size
        self._mg = mg
        self._conflict = False
        ng, nb = gvar.size, row.size
        self._g_start2 = np.concatenate((gstart, gstart + nb))
        self._b_grp2 = np.concatenate((ginv, ginv + ng))
        self._b_row2 = np.concatenate((row, row))
        self._g_var2 = np.concatenate((gvar, gvar))
        self._sgn2 = np.concatenate((np.ones(ng), -np.ones(ng)))
        k = ms + mg
        # [bupper; blower] as one gather from [signed bounds per variable (2 ng); l; u; +inf;
        # -inf]: the variables' bounds, u[G] / l[G] for the general rows, +-inf elsewhere
        out_idx = np.concatenate((np.full(k, 2 * (ng + m)), np.full(k, 2 * (ng + m) + 1)))
        out_idx[np.concatenate((gvar, gvar + k))] = np.arange(2 * ng)
        out_idx[np.concatenate((ms + np.arange(mg), k + ms + np.arange(mg)))] = 2 * ng + (
            np.concatenate((G + m, G))  # u[G] into bupper, l[G] into blower
        )
        self._out_idx = out_idx
        self._k = k
        # that source, kept: l and u are copied in, the variables' bounds written in place
        ext = np.empty(2 * (ng + m) + 2)
        ext[-2:] = np.inf, -np.inf
        self._ext = ext
        self._ext_g, self._ext_l = ext[: 2 * ng], ext[2 * ng : 2 * ng + m]
        self._ext_u = ext[2 * ng + m : 2 * (ng + m)]
        self._b_lu_raw = b""  # the bound rows' [l; u] values _ext_g was computed from
        # at most two rows per variable (the usual upper / lower pair): the bound of a variable
        # is the min of two gathers (first and last row of its group, the same for one row)
        # instead of a reduceat; ties between the two are looked at for the duals
        sizes = np.diff(np.append(gstart, nb))
        self._pair = bool(self._dups and sizes.max() <= 2)
        if self._pair:
            last = gstart + sizes - 1
            self._s0 = np.concatenate((gstart, gstart + nb))
            self._s1 = np.concatenate((last, last + nb))
        self._tie = True
        self._CU: np.ndarray | None = None
        self._CL: np.ndarray | None = None
        # duals per program row as lam[src] * coefficient: a general row's DAQP row (factor
        # 1), a bound row's variable (factor 1 / c, or 0 where the row is not at the end of
        # the variable's bound: one factor for mu > 0, one for mu < 0, see _duals)
        src = np.empty(m, dtype=np.intp)
        src[G] = ms + np.arange(mg)
        src[row] = var
        self._y_src = src
        C = np.zeros(2 * m)
        C[G] = 1.0
        C[G + m] = 1.0
        self._C_template = C
        self._C_pos2 = np.concatenate((row, row + m))
        self._eqbytes = b""
        self._set_coefficients()
        # general rows: the values of A[G] (or of A[G] R^-1) as a linear map of Ax
        gpos = np.full(m, -1)
        gpos[G] = np.arange(mg)
        A = self.program.A
        gi = gpos[A.indices]
        e = np.flatnonzero(gi >= 0)
        gi, cols = gi[e], self._Acols[e]
        if Ri is None:
            self._g_ent = e
            self._g_flat = gi * n + cols
            self._T = False
            self._T_mat = None
            self._T_perm: np.ndarray | None = None
        else:
            Rs = sp.csr_matrix(Ri)  # R^-1 without its zeros
            lens = np.diff(Rs.indptr)[cols]
            start = np.repeat(Rs.indptr[cols] - np.cumsum(lens) + lens, lens)
            take = start + np.arange(int(lens.sum()))
            k = Rs.indices[take]
            T = sp.csc_matrix(
                (Rs.data[take], (np.repeat(gi * n, lens) + k, np.repeat(e, lens))),
                shape=(mg * n, A.nnz),
            )
            # small maps: T @ Ax as a gather, a product and a bincount over the positions T
            # reaches, in T's CSC order (the order of scipy's csc_matvec, so the same bits);
            # large ones: scipy's matvec, whose per-entry cost is lower (the crossover,
            # _GATHER_MAX, was measured: docs/performance.md)
            self._T = True
            self._T_mat = T if T.nnz > _GATHER_MAX else None
            self._T_perm = None
            if T.nnz == mg * n and np.unique(T.indices).size == T.nnz and np.all(T.data == 1.0):
                # R^-1 = I on these columns and A[G] dense (a condensed QP in Cholesky
                # coordinates): every entry of A[G] R^-1 is one entry of Ax, so one gather
                self._T_perm = np.repeat(np.arange(A.nnz), np.diff(T.indptr))[np.argsort(T.indices)]
            self._T_data = np.array(T.data)
            self._T_src = np.repeat(np.arange(T.shape[1]), np.diff(T.indptr))
            pos, inv = np.unique(T.indices, return_inverse=True)
            self._T_npos = pos.size
            self._T_inv: np.ndarray | None = None
            if pos.size < T.nnz:  # positions reached by several entries: summed by bincount
                self._T_pos, self._T_inv = pos, inv
            else:
                self._T_pos = np.array(T.indices)
        self._Mbuf = np.zeros((mg, n))
        self._Mflat = self._Mbuf.reshape(-1)  # a view

    def _set_coefficients(self) -> bool:
        """Bound coefficients in DAQP's variables from ``_Ax``; False if one is now zero."""
        a = self._Ax[self._b_ent]
        self._b_raw = a.tobytes()
        c = a * self._b_scale
        if not c.all():
            return False
        self._b_inv = 1.0 / c
        pos = c > 0
        self._b_pos = pos
        # stacked [upper ends; -lower ends] of the rows' ranges in DAQP's variable: indices
        # into [l; u] and factors (1/c, -1/c), so one gather, one product and one min-reduceat
        # per update give the bounds of all variables
        m, row = self._m, self._b_row
        self._b_idx2 = np.concatenate((np.where(pos, row + m, row), np.where(pos, row, row + m)))
        self._b_idx2e = self._b_idx2 + 2 * self._g_var.size  # the same in _ext
        self._b_lu_raw = b""  # new factors: the variables' bounds are computed again
        self._b_inv2 = np.concatenate((self._b_inv, -self._b_inv))
        self._b_inv22 = np.concatenate((self._b_inv, self._b_inv))
        coef = np.ones(m)
        coef[row] = self._b_inv
        self._y_coef = coef  # duals with one row per variable: y = lam[src] * coef
        return True

    def _general_matrix(self) -> np.ndarray:
        """DAQP's general-row matrix ``A[G]`` (or ``A[G] R^-1``) from ``_Ax``.

        One buffer, rewritten at the positions the map reaches (the others stay 0) and handed
        to DAQP by every update of ``A``; it is only written right before such an update.
        """
        if self._free_row:
            return np.zeros((1, self._n))
        if not self._T:
            self._Mflat[self._g_flat] = self._Ax[self._g_ent]
            return self._Mbuf
        if self._T_perm is not None:
            return np.reshape(self._Ax[self._T_perm], (self._mg, self._n))
        if self._T_mat is not None:
            return np.reshape(self._T_mat @ self._Ax, (self._mg, self._n))
        v = self._T_data * self._Ax[self._T_src]
        if self._T_inv is not None:
            v = np.bincount(self._T_inv, weights=v, minlength=self._T_npos)
        self._Mflat[self._T_pos] = v
        return self._Mbuf

    def _daqp_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """DAQP's ``bupper``, ``blower`` (bounds then general rows) and sense flags."""
        if self._free_row:
            bu, bl = np.array([np.inf]), np.array([-np.inf])
        elif self._allgen:
            bu, bl = self._bu, self._bl
        else:
            np.copyto(self._ext_l, self._bl)
            np.copyto(self._ext_u, self._bu)
            v = self._ext[self._b_idx2e]
            raw = v.tobytes()
            if raw != self._b_lu_raw:  # else: the variables' bounds in _ext_g stay as they are
                self._b_lu_raw = raw
                self._variable_bounds(v)
            out = self._ext[self._out_idx]  # [bupper; blower]
            k = self._k
            bu, bl = out[:k], out[k:]
        # bytes against the current mask: about half of count_nonzero(eqmask != old)
        eqbytes = (bl == bu).tobytes()
        if eqbytes != self._eqbytes:
            self._eqbytes = eqbytes
            self._sense = np.where(bl == bu, _EQ, 0).astype(np.int32)
        return bu, bl, self._sense

    def _variable_bounds(self, v: np.ndarray) -> None:
        """The variables' [upper; lower] bounds into ``_ext_g`` from the bound rows' ends ``v``
        (gathered from [l; u]; scaled in place); ties and conflicting ranges flagged."""
        v *= self._b_inv2  # [upper ends; -lower ends] per row
        if self._dups:
            ng = self._g_var.size
            self._b_v2 = v
            if self._pair:
                v = np.minimum(v[self._s0], v[self._s1])  # [upper; -lower] per variable
                # the rows at the end of their variable's bound (for _duals): one per
                # variable and side (the min is one of the two), two where both rows give
                # the same end, which then share the multiplier (the general _duals)
                self._att = self._b_v2 == v[self._b_grp2]
                self._tie = np.count_nonzero(self._att) != 2 * ng
                self._CU = None  # the dual factors, built by the next _duals
            else:
                v = np.minimum.reduceat(v, self._g_start2)
            self._g_v2 = v
            # rows of one variable with disjoint ranges: infeasible, reported by solve
            # (DAQP's setup fails on a bound with lower > upper: it gets a sorted pair)
            gap = v[:ng] + v[ng:]
            self._conflict = bool(np.count_nonzero(gap < 0.0))
            if self._conflict:
                v = np.concatenate((np.maximum(v[:ng], -v[ng:]), np.maximum(v[ng:], -v[:ng])))
        np.multiply(v, self._sgn2, out=self._ext_g)

    def _resetup(self) -> None:
        self._d = self._new_model(self._d.settings)

    def update(self, q=None, l=None, u=None, Px=None, Ax=None) -> None:  # type: ignore[no-untyped-def]
        kw: dict[str, Any] = {}
        resetup = False
        if Ax is not None and not self._transform:
            # first change of A: switch to the z = R x form if it applies (one new setup, the
            # working set is lost once; A updates are cheaper in that form from then on)
            self._transform = True
            if Px is None and (self._Rc is not None or self._s_ent.size):
                self._Ri = self._Rc  # None: the original form, with simple bounds now
                resetup = True
        if Px is not None:
            self._H[self._Pij] = Px
            had = self._Ri is not None
            self._factor()
            if had or self._Ri is not None:
                # the transformed data all change (or the form does): set up again (the
                # working set is lost; cost-matrix updates are rare)
                resetup = True
            else:
                kw["H"] = self._H
        if q is not None:
            self._f = q
        if l is not None:
            self._bl = l
        if u is not None:
            self._bu = u
        flip = bounds_moved = False
        if Ax is not None:
            self._Ax = Ax  # robmpc's copy, never changed (see robmpc.backends.base)
            if self._ms and Ax[self._b_ent].tobytes() != self._b_raw:
                old_pos = self._b_pos.tobytes()
                if not self._set_coefficients():
                    resetup = True  # a bound row's coefficient became 0: partition again
                else:
                    flip = self._b_pos.tobytes() != old_pos
                    bounds_moved = True
        if resetup:
            self._resetup()
            return
        if q is not None:
            raw = q.tobytes()
            if raw != self._q_raw or Px is not None:  # the same q (SQP): DAQP's f stays
                self._q_raw = raw
                kw["f"] = q if self._Ri is None else self._Ri.T @ q
        if not self._free_row and (l is not None or u is not None or bounds_moved):
            old = self._eqbytes
            bu, bl, sense = self._daqp_bounds()
            kw["bupper"] = bu
            kw["blower"] = bl
            if flip and self._last_y is not None:
                # a bound row changed sign: the ends of its DAQP bound swap, so the working
                # set is carried over per row (from the last duals), not per DAQP bound side
                flags = self._warm_flags(self._last_y)
                kw["sense"] = np.where(sense == _EQ, _EQ, flags).astype(np.int32)
            elif self._eqbytes != old or flip:
                kw["sense"] = sense
        if Ax is not None and self._mg:
            kw["A"] = self._general_matrix()
        if kw:
            self._d.update(**kw)

    def _duals(self, lam: np.ndarray) -> np.ndarray:
        """robmpc's ``y`` per row of the program from DAQP's multipliers (bounds, then rows)."""
        if self._free_row:
            return lam[: self._m]
        if self._allgen:
            return lam
        t = lam[self._y_src]  # per row: its DAQP row's or its variable's multiplier
        if not self._dups:
            return t * self._y_coef
        if self._pair and not self._tie:
            # one row attains each end of a variable's bound: it gets mu / c for mu > 0 at the
            # upper end, mu < 0 at the lower end ([upper ends; lower ends] factors C, 0 for
            # the rows not at that end)
            CU, CL = self._CU, self._CL
            if CU is None or CL is None:  # once per change of the variables' bounds
                C = self._C_template.copy()
                C[self._C_pos2] = self._att * self._b_inv22
                CU, CL = self._CU, self._CL = C[: self._m], C[self._m :]
            return t * np.where(t > 0.0, CU, CL)
        # the rows attaining the active end of their variable's bound share its multiplier:
        # in the stacked [upper; -lower] layout, mu > 0 selects the upper half, mu < 0 the lower
        ms = self._ms
        y = np.zeros(self._m)
        y[self._G] = lam[ms:]
        grp2 = self._b_grp2
        mr = (lam[self._g_var2] * self._sgn2)[grp2]
        act = np.flatnonzero((mr > 0) & (self._b_v2 == self._g_v2[grp2]))
        ga = grp2[act]
        share = np.bincount(ga, minlength=2 * self._g_var.size)[ga]
        y[self._b_row2[act]] = mr[act] * self._b_inv2[act] / share
        return y

    def _warm_flags(self, y0: np.ndarray) -> np.ndarray:
        """DAQP's active flags (bounds, then general rows) from robmpc duals ``y0`` per row."""
        if self._allgen:
            lam = y0
        else:
            ms = self._ms
            lam = np.zeros(ms + self._mg)
            lam[ms:] = y0[self._G]
            # the multiplier of a bound: sum of its rows' y * coefficient (robmpc convention)
            t = y0[self._b_row] / self._b_inv
            lam[self._g_var] = np.add.reduceat(t, self._g_start) if self._dups else t
        return np.where(lam > 0, _ACTIVE, np.where(lam < 0, _ACTIVE | _LOWER, 0))

    def solve(self, warm_start=True) -> Solution:  # type: ignore[no-untyped-def]
        d = self._d
        if warm_start is not True:
            sense = self._sense
            if warm_start is not False and warm_start[1] is not None and not self._free_row:
                flags = self._warm_flags(np.asarray(warm_start[1], dtype=np.float64))
                sense = np.where(sense == _EQ, _EQ, sense | flags).astype(np.int32)
            d.update(sense=sense)
        if self._conflict:
            return Solution(
                Status.INFEASIBLE,
                None,
                None,
                float("nan"),
                0,
                0.0,
                0.0,
                0.0,
                "daqp",
                self.program,
                raw_status=-1,
                info={"conflicting_bounds": True},
            )
        x, fval, flag, info = d.solve()
        if self._Ri is not None and x is not None:
            x = self._Ri @ x
        status = STATUS_MAP.get(int(flag), Status.NUMERICAL_ERROR)
        if status in SUCCESS and not math.isfinite(fval):
            status = Status.NUMERICAL_ERROR
        ok = status in USABLE
        y = self._last_y = self._duals(info["lam"]) if ok else None
        return Solution(
            status,
            x if ok else None,
            y,
            float(fval) if ok else float("nan"),
            int(info["iterations"]),
            float(info["solve_time"]),
            float(info["setup_time"]),
            0.0,
            "daqp",
            self.program,
            raw_status=int(flag),
            info=info,
        )
