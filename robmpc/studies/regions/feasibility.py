"""The constraint set of a controller's problem and exact feasibility tests.

Every linear robmpc controller transcribes its (tightened) OCP into a QP whose constraints are
affine in the measured state ``x`` (:mod:`robmpc.transcription`):

.. math:: l_0 + L_x x \\le A z \\le u_0 + L_x x ,

so the set of feasible initial states is the projection onto ``x`` of the polyhedron

.. math:: \\mathcal P = \\{(x, z) : l_0 \\le A z - L_x x \\le u_0\\},
   \\qquad \\mathcal X_N = \\{x : \\exists z,\\ (x, z) \\in \\mathcal P\\}.

:class:`FeasibilitySet` holds :math:`\\mathcal P`; :func:`is_feasible` tests one state by an
exact LP and :func:`feasible_volume` estimates the volume of :math:`\\mathcal X_N` in a box by
sampling (any state dimension).
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from robmpc._validation import as_vector
from robmpc.exceptions import ValidationError
from robmpc.ocp import OCP
from robmpc.transcription import Transcription, transcribe

__all__ = [
    "FeasibilitySet",
    "VolumeEstimate",
    "feasibility_set",
    "feasible_volume",
    "is_feasible",
]

FloatArray = NDArray[np.float64]

_LP_OPTIONS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}


@dataclass(frozen=True, eq=False)
class FeasibilitySet:
    """The constraint set of a controller's problem in ``(x, z)`` form.

    ``{(x, z) : l0 <= A z - L_x x <= u0}`` with ``x`` the measured state (``nx``) and ``z``
    the decision vector (``n``). Built from a transcription by :func:`feasibility_set`.

    Attributes
    ----------
    A : scipy.sparse.csr_matrix
        ``(m, n)`` constraint matrix of the QP.
    L_x : scipy.sparse.csr_matrix
        ``(m, nx)``: ``l = l0 + L_x x``, ``u = u0 + L_x x``.
    l0, u0 : ndarray
        ``(m,)`` constant parts (``±inf`` allowed).
    transcription : Transcription or None
        Where the data came from (used for backend feasibility problems).
    """

    A: sp.csr_matrix
    L_x: sp.csr_matrix
    l0: FloatArray
    u0: FloatArray
    transcription: Any = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def nx(self) -> int:
        """State dimension."""
        return int(self.L_x.shape[1])

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.A.shape[1])

    def lp_rows(
        self, origin: FloatArray, basis: FloatArray
    ) -> tuple[sp.csr_matrix, FloatArray, sp.csr_matrix | None, FloatArray | None]:
        """Rows over ``(y, z)`` with ``x = origin + basis @ y``: ``(A_ub, b_ub, A_eq, b_eq)``."""
        LS = sp.csr_matrix(self.L_x @ basis)
        Lc = self.L_x @ origin
        M = sp.hstack([-LS, self.A], format="csr")  # M (y, z) = A z - L_x S y
        lo = self.l0 + Lc
        hi = self.u0 + Lc
        eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) <= 1e-12 * (1 + np.abs(hi)))
        up = np.isfinite(hi) & ~eq
        low = np.isfinite(lo) & ~eq
        A_ub = sp.vstack([M[np.flatnonzero(up)], -M[np.flatnonzero(low)]], format="csr")
        b_ub = np.concatenate([hi[up], -lo[low]])
        if np.any(eq):
            return A_ub, b_ub, M[np.flatnonzero(eq)], hi[eq]
        return A_ub, b_ub, None, None

    def contains(self, x: ArrayLike) -> bool:
        """Exact test (LP by HiGHS): is there a ``z`` with ``(x, z)`` feasible?

        With ``highspy`` installed one HiGHS model is kept on this object and only its row
        bounds change between calls (a warm-started dual simplex); otherwise each call is a
        :func:`scipy.optimize.linprog` solve.
        """
        xv = as_vector("x", x, self.nx)
        lo = self.l0 + self.L_x @ xv
        hi = self.u0 + self.L_x @ xv
        h = self._highs_rows()
        if h is not None:
            highspy, model = h
            inf = highspy.kHighsInf
            m = lo.size
            model.changeRowsBounds(
                m,
                np.arange(m, dtype=np.int32),
                np.where(np.isfinite(lo), lo, -inf),
                np.where(np.isfinite(hi), hi, inf),
            )
            model.run()
            st = model.getModelStatus()
            if st == highspy.HighsModelStatus.kOptimal:
                return True
            if st == highspy.HighsModelStatus.kInfeasible:
                return False
            # anything else: fall through to a fresh linprog solve
        eq = np.isfinite(lo) & np.isfinite(hi) & (np.abs(hi - lo) <= 1e-12 * (1 + np.abs(hi)))
        up = np.isfinite(hi) & ~eq
        low = np.isfinite(lo) & ~eq
        A_ub = sp.vstack([self.A[np.flatnonzero(up)], -self.A[np.flatnonzero(low)]], format="csr")
        b_ub = np.concatenate([hi[up], -lo[low]])
        res = linprog(
            np.zeros(self.n),
            A_ub=A_ub,
            b_ub=b_ub,
            A_eq=self.A[np.flatnonzero(eq)] if np.any(eq) else None,
            b_eq=hi[eq] if np.any(eq) else None,
            bounds=(None, None),
            method="highs",
            options=_LP_OPTIONS,
        )
        return bool(res.status == 0)

    def _highs_rows(self) -> tuple[Any, Any] | None:
        """(highspy, model over z with rows A z) kept in the cache; None without highspy."""
        if "highs" in self._cache:
            return self._cache["highs"]  # type: ignore[no-any-return]
        try:
            import highspy
        except ImportError:  # pragma: no cover - highspy is in the solvers extra
            self._cache["highs"] = None
            return None
        M = sp.csc_matrix(self.A)
        M.sort_indices()
        inf = highspy.kHighsInf
        model = _new_highs(highspy)
        for k, v in _LP_OPTIONS.items():
            model.setOptionValue(k, v)
        lp = highspy.HighsLp()
        lp.num_col_ = self.n
        lp.num_row_ = int(M.shape[0])
        lp.col_cost_ = np.zeros(self.n)
        lp.col_lower_ = np.full(self.n, -inf)
        lp.col_upper_ = np.full(self.n, inf)
        lp.row_lower_ = np.full(M.shape[0], -inf)
        lp.row_upper_ = np.full(M.shape[0], inf)
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = M.indptr.astype(np.int32)
        lp.a_matrix_.index_ = M.indices.astype(np.int32)
        lp.a_matrix_.value_ = M.data.astype(float)
        model.passModel(lp)
        self._cache["highs"] = (highspy, model)
        return self._cache["highs"]  # type: ignore[no-any-return]


def _transcription_of(obj: Any) -> Any:
    """The QP transcription of a controller, a Transcription or an OCP (sparse form)."""
    if isinstance(obj, Transcription):
        return obj
    if isinstance(obj, OCP):
        return transcribe(obj, "sparse")
    tr = getattr(obj, "transcription", None)
    if isinstance(tr, Transcription):
        return tr
    raise ValidationError(
        f"expected a controller with a .transcription (MPC, ConstraintTighteningMPC, TubeMPC), "
        f"a robmpc.transcription.Transcription or a robmpc.OCP, got {type(obj).__name__}"
    )


def feasibility_set(obj: Any) -> FeasibilitySet:
    """The ``(x, z)`` constraint set of a controller, transcription or OCP.

    Parameters
    ----------
    obj : controller, Transcription or OCP
        A linear controller (its tightened problem, ``controller.transcription``), a
        :class:`robmpc.transcription.Transcription`, or an :class:`robmpc.OCP` (transcribed
        sparsely).
    """
    tr = _transcription_of(obj)
    return FeasibilitySet(
        A=sp.csr_matrix(tr.A),
        L_x=sp.csr_matrix(tr.L_x),
        l0=np.asarray(tr.l0, dtype=float),
        u0=np.asarray(tr.u0, dtype=float),
        transcription=tr,
    )


def _has_qp(obj: Any) -> bool:
    """Does ``obj`` carry a QP transcription (a Transcription, an OCP, or a controller with one)?

    An ellipsoidal initial set makes the program an SOCP (the cone is not among the linear
    rows), so such problems go to the step-based ray path.
    """
    if isinstance(obj, OCP):
        return getattr(obj, "initial_ellipsoid", None) is None
    tr = obj if isinstance(obj, Transcription) else getattr(obj, "transcription", None)
    return isinstance(tr, Transcription) and getattr(tr, "initial_cone", None) is None


def _new_highs(highspy: Any) -> Any:
    """A silent ``highspy.Highs()`` (its constructor prints a banner to the C-level stdout)."""
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout
        h = highspy.Highs()
    else:
        try:
            with open(os.devnull, "w") as null:
                os.dup2(null.fileno(), 1)
                h = highspy.Highs()
        finally:
            os.dup2(saved, 1)
            os.close(saved)
    h.setOptionValue("output_flag", False)
    return h


def is_feasible(controller: Any, x: ArrayLike) -> bool:
    """Is the controller's problem feasible at the measured state ``x``? (exact LP, HiGHS)."""
    fs = controller if isinstance(controller, FeasibilitySet) else feasibility_set(controller)
    return fs.contains(x)


@dataclass(frozen=True)
class VolumeEstimate:
    """Monte Carlo estimate of the volume of a feasible region inside a box.

    Attributes
    ----------
    volume : float
        ``fraction * box volume``.
    fraction : float
        Share of the ``samples`` uniform points of the box that are feasible.
    stderr : float
        Standard error of ``volume`` (binomial: ``sqrt(p (1-p) / n) * box volume``).
    samples : int
    box_volume : float
    """

    volume: float
    fraction: float
    stderr: float
    samples: int
    box_volume: float


def feasible_volume(
    controller: Any,
    box: tuple[ArrayLike, ArrayLike],
    samples: int = 1000,
    rng: np.random.Generator | None = None,
) -> VolumeEstimate:
    """Sampled volume of the feasible region inside ``box = (lb, ub)`` (any state dimension).

    Draws ``samples`` points uniformly in the box and tests each by an exact feasibility LP
    (:meth:`FeasibilitySet.contains`); the estimate is unbiased with the binomial standard
    error reported. Use it for ``nx > 2``; for 2-D use :func:`feasible_region`.
    """
    fs = controller if isinstance(controller, FeasibilitySet) else feasibility_set(controller)
    lo = as_vector("box lower", box[0], fs.nx)
    hi = as_vector("box upper", box[1], fs.nx)
    if np.any(hi <= lo):
        raise ValidationError("box upper bounds must exceed the lower bounds")
    n = int(samples)
    if n < 1:
        raise ValidationError(f"samples must be >= 1, got {samples}")
    gen = np.random.default_rng() if rng is None else rng
    X = lo + (hi - lo) * gen.random((n, fs.nx))
    hits = sum(fs.contains(x) for x in X)
    p = hits / n
    vol = float(np.prod(hi - lo))
    return VolumeEstimate(
        volume=p * vol,
        fraction=p,
        stderr=math.sqrt(p * (1 - p) / n) * vol,
        samples=n,
        box_volume=vol,
    )
