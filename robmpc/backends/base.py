"""Backend protocol, capabilities and the solver-independent settings.

A backend wraps one solver behind three calls:

``setup(program, settings)``
    build the solver object once (factorizations, workspace);
``update(q=None, l=None, u=None, Px=None, Ax=None, *, Gx=None, g=None)``
    change vectors and matrix *values* (CSC data in the order of ``program.P.data`` /
    ``program.A.data``; P full symmetric) inside the fixed sparsity pattern — natively where the
    solver can, otherwise by re-setup. ``Gx`` / ``g`` (cone values in the order of
    :meth:`robmpc.programs.SOCP.cone_values`) are passed only to SOC-capable backends, and only when
    given, so QP-only backends keep the five-argument form;
``solve(warm_start)``
    solve and return a :class:`robmpc.Solution` with robmpc's dual sign convention.

The arrays a backend receives are already checked by :class:`robmpc.Solver` (float64, shape, no
NaN; inf only in ``l`` / ``u``) and owned by robmpc (never changed after they are passed), so
backends do not copy or re-validate them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.exceptions import OptionError
from robmpc.programs import QP
from robmpc.solution import Solution

__all__ = [
    "PRESETS",
    "Backend",
    "BackendCapabilities",
    "RowPartition",
    "RowSelect",
    "Settings",
    "make_settings",
]

FloatArray = NDArray[np.float64]

#: Tolerance presets: ``(eps_abs, eps_rel)``. ``"native"`` keeps each solver's own defaults.
PRESETS: Mapping[str, tuple[float | None, float | None]] = MappingProxyType(
    {
        "default": (1e-6, 1e-6),
        "high": (1e-9, 1e-9),
        "low": (1e-4, 1e-4),
        "native": (None, None),
    }
)


@dataclass(frozen=True)
class BackendCapabilities:
    """What a backend supports.

    All backends accept re-solves with new vectors and matrix values; the ``*_update`` flags
    say whether that happens natively in place (fast) or by rebuilding the solver.
    """

    qp: bool = True
    """Solves QPs (every backend does)."""
    soc: bool = False
    """Accepts second-order-cone blocks (SOCPs)."""
    warm_start: bool = False
    """Re-solves start from the previous solution (or a given one)."""
    vector_update: bool = False
    """q, l, u can be updated in place without a new setup."""
    matrix_update: bool = False
    """Values of P and A inside a fixed sparsity pattern can be updated in place."""
    cone_update: bool = False
    """Values of the cone blocks (``G_i`` data inside their fixed patterns, offsets ``g_i``)
    can be updated in place. SOC-capable backends without it accept the same update by
    rebuilding (the cvxpy routes); QP-only backends never receive cones."""
    prefers: Literal["sparse", "dense"] = "sparse"
    """Matrix format the solver works with internally."""
    time_limit: bool = False
    """The solver honours ``time_limit``."""
    detects_infeasibility: bool = True
    """The solver reports primal infeasibility / unboundedness with its own status."""


@dataclass(frozen=True)
class Settings:
    """Solver-independent settings, mapped by each backend to its solver's option names.

    ``None`` means "solver default".
    """

    eps_abs: float | None = 1e-6
    """Absolute tolerance (primal / dual residuals, gap)."""
    eps_rel: float | None = 1e-6
    """Relative tolerance."""
    max_iter: int | None = None
    """Iteration limit."""
    time_limit: float | None = None
    """Wall-clock limit of the solver in seconds."""
    verbose: bool = False
    """Let the solver print its log."""
    options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """Solver-native options, passed through unchanged (they override the mapped ones)."""
    explicit: frozenset[str] = frozenset()
    """Which of eps_abs/eps_rel/max_iter/time_limit the caller set explicitly (not a preset).

    A backend that cannot honour an explicit setting raises :class:`OptionError`; preset values
    are applied where the solver has a matching option and skipped otherwise."""

    def check_supported(self, backend: str, supported: set[str]) -> None:
        """Raise :class:`OptionError` for an explicitly set option ``backend`` cannot honour."""
        bad = sorted(self.explicit - supported)
        if bad:
            raise OptionError(
                f"backend {backend!r} has no equivalent of {', '.join(bad)}; drop it or pass "
                f"the solver's own option through options={{...}}"
            )


def make_settings(
    *,
    eps_abs: float | None = None,
    eps_rel: float | None = None,
    max_iter: int | None = None,
    time_limit: float | None = None,
    preset: str | None = None,
    options: Mapping[str, Any] | None = None,
    verbose: bool = False,
) -> Settings:
    """Resolve keyword arguments and a preset into :class:`Settings`.

    ``preset=None`` is ``"default"`` (``eps_abs = eps_rel = 1e-6`` for every solver, so that
    solvers are compared at matched tolerances); ``"high"`` is 1e-9, ``"low"`` 1e-4 and
    ``"native"`` leaves each solver's own defaults. Explicit ``eps_abs`` / ``eps_rel`` override
    the preset.
    """
    name = "default" if preset is None else preset
    if name not in PRESETS:
        raise OptionError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    pa, pr = PRESETS[name]
    explicit = set()
    for key, val in (("eps_abs", eps_abs), ("eps_rel", eps_rel)):
        if val is not None:
            if not isinstance(val, (int, float, np.floating)) or not val > 0:
                raise OptionError(f"{key} must be a positive number, got {val!r}")
            explicit.add(key)
    if max_iter is not None:
        if (
            isinstance(max_iter, bool)
            or not isinstance(max_iter, (int, np.integer))
            or (max_iter < 1)
        ):
            raise OptionError(f"max_iter must be a positive integer, got {max_iter!r}")
        explicit.add("max_iter")
    if time_limit is not None:
        if not isinstance(time_limit, (int, float, np.floating)) or not time_limit > 0:
            raise OptionError(
                f"time_limit must be a positive number of seconds, got {time_limit!r}"
            )
        explicit.add("time_limit")
    if options is None:
        opts: Mapping[str, Any] = MappingProxyType({})
    elif isinstance(options, Mapping):
        opts = MappingProxyType(dict(options))
    else:
        raise OptionError(f"options must be a dict of solver-native options, got {type(options)}")
    return Settings(
        eps_abs=float(eps_abs) if eps_abs is not None else pa,
        eps_rel=float(eps_rel) if eps_rel is not None else pr,
        max_iter=int(max_iter) if max_iter is not None else None,
        time_limit=float(time_limit) if time_limit is not None else None,
        verbose=bool(verbose),
        options=opts,
        explicit=frozenset(explicit),
    )


def mapped_options(
    settings: Settings, names: Mapping[str, tuple[str, ...]], backend: str
) -> dict[str, Any]:
    """Solver keywords for the solver-independent settings, by a table of native names.

    Parameters
    ----------
    settings : Settings
        The resolved settings.
    names : mapping of str to tuple of str
        For each of ``eps_abs``, ``eps_rel``, ``max_iter``, ``time_limit`` the solver has, the
        native keywords it sets (one robmpc setting may set several); a missing key means no
        equivalent.
    backend : str
        Backend name for the error message.

    Returns
    -------
    dict
        ``{native keyword: value}`` for the settings that are not ``None`` (the caller adds
        ``settings.options``).

    Raises
    ------
    OptionError
        An explicitly set option has no equivalent in ``names``.
    """
    settings.check_supported(backend, set(names))
    kw: dict[str, Any] = {}
    for key in ("eps_abs", "eps_rel", "max_iter", "time_limit"):
        val = getattr(settings, key)
        if val is not None:
            for native in names.get(key, ()):
                kw[native] = val
    return kw


def set_native_options(st: Any, options: Mapping[str, Any], solver: str, see: str) -> None:
    """Set solver-native ``options`` as attributes of the solver's settings object ``st``.

    Parameters
    ----------
    st : object
        The solver's settings object (attributes are its options).
    options : mapping
        ``Settings.options``.
    solver : str
        Solver name for the error messages.
    see : str
        Where the solver documents its settings (named in the error message).

    Raises
    ------
    OptionError
        ``st`` has no such (public) attribute, or rejects the value.
    """
    for key, val in options.items():
        if key.startswith("_") or not hasattr(st, key):
            raise OptionError(f"{solver} has no setting {key!r} (see {see})")
        try:
            setattr(st, key, val)
        except (TypeError, ValueError) as exc:
            raise OptionError(f"{solver} setting {key!r} = {val!r}: {exc}") from exc


def triu_mask(P: sp.csc_matrix) -> NDArray[np.bool_]:
    """Mask of the entries of full-symmetric CSC ``P`` in its upper triangle (row <= col).

    Because CSC stores columns in order with sorted rows, ``P.data[mask]`` is exactly the data
    array of ``scipy.sparse.triu(P)`` in CSC order (explicit zeros included).
    """
    cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
    return P.indices <= cols


def triu_csc(
    P: sp.csc_matrix, mask: NDArray[np.bool_], data: FloatArray | None = None
) -> sp.csc_matrix:
    """Upper triangle of ``P`` as CSC keeping explicit zeros (``data`` overrides the values)."""
    cols = np.repeat(np.arange(P.shape[1]), np.diff(P.indptr))
    d = P.data if data is None else data
    counts = np.bincount(cols[mask], minlength=P.shape[1])
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return sp.csc_matrix((d[mask].copy(), P.indices[mask].copy(), indptr), shape=P.shape)


class Backend(ABC):
    """One solver behind ``setup / update / solve``.

    Subclasses set the class attributes ``name`` and ``capabilities`` and a status map
    (``STATUS_MAP``) from the solver's statuses to :class:`robmpc.Status` in their module.
    """

    name: ClassVar[str] = ""
    capabilities: ClassVar[BackendCapabilities] = BackendCapabilities()

    program: QP
    settings: Settings

    @abstractmethod
    def setup(self, program: QP, settings: Settings) -> None:
        """Build the solver for ``program`` (called once; again only when a structure changes)."""

    @abstractmethod
    def update(
        self,
        q: FloatArray | None = None,
        l: FloatArray | None = None,
        u: FloatArray | None = None,
        Px: FloatArray | None = None,
        Ax: FloatArray | None = None,
    ) -> None:
        """Update vectors and matrix values (CSC data of the setup pattern).

        SOC-capable backends also take the keywords ``Gx`` (concatenated ``G_i.data``) and
        ``g`` (concatenated offsets ``g_i``), in the order of
        :meth:`robmpc.programs.SOCP.cone_values`; :class:`robmpc.Solver` passes them only when
        the caller gives them, so QP-only backends may implement the five positional arguments
        alone.
        """

    @abstractmethod
    def solve(
        self, warm_start: bool | tuple[FloatArray | None, FloatArray | None] = True
    ) -> Solution:
        """Solve with the current data.

        ``warm_start`` is True (continue from the previous solution where the solver can), False
        (cold start) or a pair ``(x, y)`` (y in robmpc's convention, may be None).
        """


class RowPartition:
    """Split of the rows of ``l <= A x <= u`` for solvers that need them sorted by kind.

    ``eq``: rows with ``l == u``; ``ineq``: the others; ``up`` / ``lo``: non-equality rows with a
    finite upper / lower bound (for one-sided forms ``A x <= u``, ``-A x <= -l``). ``same(l, u)``
    tells whether new bounds keep the partition (otherwise the backend re-setups).
    """

    __slots__ = (
        "_eq_bytes",
        "eq",
        "eq_mask",
        "fl_raw",
        "fu_raw",
        "ineq",
        "lo",
        "lo_fin",
        "up",
        "up_fin",
    )

    def __init__(self, l: FloatArray, u: FloatArray) -> None:
        self.eq_mask = l == u
        self.fu_raw = u < np.inf
        self.fl_raw = l > -np.inf
        self.up_fin = self.fu_raw & ~self.eq_mask
        self.lo_fin = self.fl_raw & ~self.eq_mask
        self.eq = np.flatnonzero(self.eq_mask)
        self.ineq = np.flatnonzero(~self.eq_mask)
        self.up = np.flatnonzero(self.up_fin)
        self.lo = np.flatnonzero(self.lo_fin)
        self._eq_bytes = self.eq_mask.tobytes()

    # bytes of the new mask against the setup's: one comparison and a memcmp, cheaper than
    # count_nonzero((l == u) != eq_mask) or array_equal
    def same_eq(self, l: FloatArray, u: FloatArray) -> bool:
        """True when the equality rows are unchanged."""
        return (l == u).tobytes() == self._eq_bytes

    def same(self, l: FloatArray, u: FloatArray) -> bool:
        """True when equality rows and finiteness of the one-sided bounds are unchanged."""
        return not (
            np.count_nonzero((l == u) != self.eq_mask)
            or np.count_nonzero((u < np.inf) != self.fu_raw)
            or np.count_nonzero((l > -np.inf) != self.fl_raw)
        )

    def eq_ineq_duals(self, y_eq: FloatArray | None, y_ineq: FloatArray | None) -> FloatArray:
        """robmpc's ``y`` from the duals of the ``eq`` rows and of the ``ineq`` rows, in order.

        With only one kind of row the given array itself is returned (no copy): pass arrays
        the caller owns. The block of an absent kind may be None.
        """
        if not self.eq.size:
            return np.empty(0) if y_ineq is None else np.asarray(y_ineq, dtype=np.float64)
        if not self.ineq.size:
            return np.asarray(y_eq, dtype=np.float64)
        y = np.empty(self.eq_mask.size)
        y[self.eq] = y_eq
        y[self.ineq] = y_ineq
        return y


class RowSelect:
    """Data of ``A[rows]`` in CSC order as a gather from ``A.data`` (fixed pattern)."""

    def __init__(self, A: sp.csc_matrix, rows: NDArray[np.intp]) -> None:
        m, n = A.shape
        lab = sp.csc_matrix(
            (np.arange(1, A.nnz + 1, dtype=float), A.indices, A.indptr), shape=(m, n)
        )
        sub = lab[rows, :].tocsc()
        sub.sort_indices()
        self.perm = sub.data.astype(np.int64) - 1
        self.indices = sub.indices.astype(np.int64)
        self.indptr = sub.indptr.astype(np.int64)
        self.shape = sub.shape

    def matrix(self, Ax: FloatArray) -> sp.csc_matrix:
        """``A[rows]`` with the values ``Ax`` (CSC data of ``A``)."""
        return sp.csc_matrix((Ax[self.perm], self.indices, self.indptr), shape=self.shape)
