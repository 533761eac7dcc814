"""Solver backends: one-shot :func:`solve`, persistent :class:`Solver`, :func:`available_solvers`.

Backend names
-------------
``"clarabel"``, ``"osqp"``, ``"daqp"``, ``"piqp"``, ``"proxqp"``
    native persistent APIs (set up once; vector and matrix-value updates in place where the
    solver has them; warm start where the method has one);
``"qpsolvers:<name>"``
    any QP solver qpsolvers finds installed (generic route: the problem is rebuilt each call);
``"cvxpy:<SOLVER>"``
    through cvxpy (q, l, u are ``cp.Parameter`` so re-solves reuse the canonicalization).

Tolerances use one vocabulary (``eps_abs``, ``eps_rel``, ``max_iter``, ``time_limit``,
``preset``) mapped to each solver's options; solver-native options go unchanged in
``options={...}``. The default preset (``preset=None`` == ``"default"``) sets
``eps_abs = eps_rel = 1e-6`` for every solver; ``preset="native"`` keeps solver defaults.

Public names
------------
:func:`solve`, :class:`Solver`, :func:`available_solvers`
    Solve a program once, keep a solver alive for re-solves, list the installed backends.
:class:`Settings`, ``PRESETS``
    The solver-independent settings and the tolerance presets (``preset -> (eps_abs,
    eps_rel)``: ``"default"``, ``"high"``, ``"low"``, ``"native"``).
:func:`backend_capabilities`, :class:`BackendCapabilities`
    What a backend supports (program classes, in-place updates, warm start).
:class:`Backend`
    The interface a backend implements (:mod:`robmpc.backends.base`).
"""

from __future__ import annotations

import difflib
import functools
import importlib
import inspect
import time
from collections.abc import Callable, Mapping
from functools import lru_cache
from typing import Any, TypeVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.backends.base import (
    PRESETS,
    Backend,
    BackendCapabilities,
    Settings,
    make_settings,
)
from robmpc.backends.qpsolvers_ import QpsolversBackend
from robmpc.exceptions import (
    BackendError,
    BackendNotFound,
    DimensionError,
    OptionError,
    RobMPCError,
    ValidationError,
)
from robmpc.programs import QP, SOCP, _as_csc, _ConeValuesSOCP
from robmpc.solution import Solution

__all__ = [
    "PRESETS",
    "Backend",
    "BackendCapabilities",
    "Settings",
    "Solver",
    "available_solvers",
    "backend_capabilities",
    "solve",
]

FloatArray = NDArray[np.float64]

# name -> (module, class, python import name, pip package)
_NATIVE: dict[str, tuple[str, str, str, str]] = {
    "clarabel": ("robmpc.backends.clarabel_", "ClarabelBackend", "clarabel", "clarabel"),
    "osqp": ("robmpc.backends.osqp_", "OSQPBackend", "osqp", "osqp"),
    "daqp": ("robmpc.backends.daqp_", "DAQPBackend", "daqp", "daqp"),
    "piqp": ("robmpc.backends.piqp_", "PIQPBackend", "piqp", "piqp"),
    "proxqp": ("robmpc.backends.proxqp_", "ProxQPBackend", "proxsuite", "proxsuite"),
}

#: pip package of each qpsolvers / cvxpy solver name (lower case), for install hints.
_PIP: dict[str, str] = {
    "clarabel": "clarabel",
    "osqp": "osqp",
    "daqp": "daqp",
    "piqp": "piqp",
    "proxqp": "proxsuite",
    "highs": "highspy",
    "quadprog": "quadprog",
    "scs": "scs",
    "ecos": "ecos",
    "cvxopt": "cvxopt",
    "gurobi": "gurobipy",
    "mosek": "Mosek",
    "qpalm": "qpalm",
    "qpoases": "qpoases",
    "hpipm": "hpipm_python",
    "kvxopt": "kvxopt",
    "qpax": "qpax",
    "sip": "sip-python",
    "copt": "coptpy",
    "xpress": "xpress",
    "glpk": "cvxopt",
    "glpk_mi": "cvxopt",
    "scip": "PySCIPOpt",
    "cplex": "cplex",
}

_EXTRA_HINT = "pip install robmpc[solvers]"


@lru_cache(maxsize=1)
def _qpsolvers_names() -> tuple[str, ...]:
    try:
        import qpsolvers
    except ImportError:  # pragma: no cover - qpsolvers is a dependency
        return ()
    return tuple(sorted(qpsolvers.available_solvers))


@lru_cache(maxsize=1)
def _cvxpy_names() -> tuple[str, ...]:
    try:
        import cvxpy as cp
    except ImportError:  # pragma: no cover - cvxpy is a dependency
        return ()
    return tuple(sorted(cp.installed_solvers()))


def _native_installed(name: str) -> bool:
    try:
        importlib.import_module(_NATIVE[name][2])
    except ImportError:
        return False
    return True


@lru_cache(maxsize=1)
def _native_names() -> tuple[str, ...]:
    return tuple(n for n in _NATIVE if _native_installed(n))


def available_solvers(
    *, native: bool = True, qpsolvers: bool = True, cvxpy: bool = True
) -> list[str]:
    """Names of the installed backends, native ones first.

    Parameters
    ----------
    native, qpsolvers, cvxpy : bool
        Include the native backends, the ``"qpsolvers:<name>"`` routes and the
        ``"cvxpy:<SOLVER>"`` routes (importing cvxpy takes about a second the first time).
    """
    out: list[str] = []
    if native:
        out += list(_native_names())
    if qpsolvers:
        out += [f"qpsolvers:{n}" for n in _qpsolvers_names()]
    if cvxpy and _cvxpy_names():
        from robmpc.backends.cvxpy_ import qp_capable

        out += [f"cvxpy:{n}" for n in _cvxpy_names() if qp_capable(n)]
    return out


def _not_found(name: str, why: str, pip: str | None) -> BackendNotFound:
    inst = ", ".join(available_solvers(cvxpy=False)) + ", cvxpy:<SOLVER>"
    how = f"; install it with `pip install {pip}` or `{_EXTRA_HINT}`" if pip else ""
    return BackendNotFound(f"solver {name!r} {why}{how}. Installed: {inst}")


def _lookup(name: str) -> Callable[[], Backend]:
    """Return a factory for backend ``name`` (imports the solver; raises BackendNotFound).

    The lookup is done before any solver call, so that a failure inside a solver is a
    BackendError and never reported as "not installed".
    """
    if not isinstance(name, str):
        raise BackendNotFound(f"solver must be a string such as 'clarabel', got {name!r}")
    if name in _NATIVE:
        modname, clsname, imp, pip = _NATIVE[name]
        try:
            importlib.import_module(imp)
        except ImportError:
            raise _not_found(name, "is not installed", pip) from None
        cls = getattr(importlib.import_module(modname), clsname)
        return cls  # type: ignore[no-any-return]
    if name.startswith("qpsolvers:"):
        sub = name.split(":", 1)[1]
        if sub not in _qpsolvers_names():
            if sub.lower() in _qpsolvers_names():
                raise _misspelled(name, f"qpsolvers:{sub.lower()}", "lower case")
            import qpsolvers

            known = sub in _PIP or hasattr(getattr(qpsolvers, "solvers", None), f"{sub}_solve_qp")
            why = "is not installed" if known else "is not a qpsolvers solver"
            raise _not_found(name, why, _PIP.get(sub) if known else None)
        return lambda: QpsolversBackend(sub)
    if name.startswith("cvxpy:"):
        sub = name.split(":", 1)[1]
        if sub not in _cvxpy_names():
            upper = sub.upper()
            if upper in _cvxpy_names():
                raise _misspelled(name, f"cvxpy:{upper}", "upper case, as cvxpy spells them")
            cpip = _PIP.get(sub.lower())
            raise _not_found(
                name, "is not installed for cvxpy" if cpip else "is not a known cvxpy solver", cpip
            )
        from robmpc.backends.cvxpy_ import CvxpyBackend

        return lambda: CvxpyBackend(sub)
    lower = name.strip().lower()
    if lower in _NATIVE:
        if _native_installed(lower):
            rule = "lower case" if name == name.strip() else "lower case, without spaces"
            raise _misspelled(name, lower, rule)
        raise _not_found(lower, f"(given as {name!r}) is not installed", _NATIVE[lower][3])
    if lower in _qpsolvers_names():
        raise _misspelled(name, f"qpsolvers:{lower}", "through qpsolvers: 'qpsolvers:<name>'")
    close = difflib.get_close_matches(lower, list(_NATIVE) + list(_qpsolvers_names()), n=1)
    why = "is unknown" + (f" (a close name is {close[0]!r})" if close else "")
    raise _not_found(name, why, _PIP.get(lower))


def _misspelled(name: str, valid: str, rule: str) -> BackendNotFound:
    """The error for an installed solver under a wrong spelling: it names the valid one."""
    return BackendNotFound(
        f"solver {name!r} is not a valid solver name; did you mean {valid!r}? That solver is "
        f"installed, and its name is spelled {valid!r} ({rule}): pass solver={valid!r}"
    )


def backend_capabilities(solver: str) -> BackendCapabilities:
    """Capabilities of backend ``solver`` (raises :class:`BackendNotFound` if unavailable)."""
    factory = _lookup(solver)
    caps = getattr(factory, "capabilities", None)
    if isinstance(caps, BackendCapabilities):
        return caps
    return factory().capabilities


def _soc_backends() -> list[str]:
    out = [n for n in _native_names() if _lookup(n).capabilities.soc]  # type: ignore[attr-defined]
    from robmpc.backends.cvxpy_ import SOC_SOLVERS

    out += [f"cvxpy:{n}" for n in _cvxpy_names() if n in SOC_SOLVERS]
    return out


_F = TypeVar("_F", bound=Callable[..., Any])


def _keyword_errors(func: _F) -> _F:
    """Turn Python's "unexpected keyword argument" TypeError into an OptionError with a hint.

    Only the error path pays: the call is tried first and the signature is checked only when a
    TypeError comes out, so a TypeError raised deeper down is re-raised unchanged.
    """
    sig = inspect.signature(func)

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except TypeError as exc:
            if isinstance(exc, OptionError):
                raise
            try:
                sig.bind(*args, **kwargs)
            except TypeError:
                known = [k for k in sig.parameters if k not in ("self", "args", "kwargs")]
                bad = [k for k in kwargs if k not in sig.parameters]
                hints = []
                for k in bad:
                    close = difflib.get_close_matches(k, known, n=1)
                    hints.append(f"{k!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
                msg = (
                    f"{func.__qualname__}() got unknown keyword(s) {', '.join(hints)}; "
                    f"accepted: {', '.join(known)}. Solver-native options go in options={{...}}"
                    if bad
                    else f"{func.__qualname__}(): {exc}"
                )
                raise OptionError(msg) from None
            raise

    return wrapper  # type: ignore[return-value]


_F64 = np.dtype(np.float64)


def _as_update_vector(name: str, v: Any, n: int, *, allow_inf: bool = False) -> FloatArray:
    """``v`` as a new float64 ``(n,)`` array, checked: shape, numbers, no NaN (no inf either
    unless ``allow_inf``, as for the bounds ``l`` / ``u``); else a :class:`DimensionError`.

    Always a copy: the Solver (current_program, Solution.program) and the backends (DAQP's
    bounds, the ProxQP / PIQP re-setup on a new equality pattern) keep the array, so a caller
    reusing its buffer must not change them. Fast path for the usual float64 (n,) ndarray;
    the value check is one ufunc and a byte search.
    """
    if v.__class__ is np.ndarray and v.dtype is _F64 and v.shape == (n,):
        arr: FloatArray = v.copy()
    else:
        try:
            arr = np.array(v, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DimensionError(
                f"{name} must be a numeric vector, got {type(v).__name__}"
            ) from exc
        if arr.shape != (n,):
            if arr.size == n:
                arr = arr.reshape(n)
            else:
                raise DimensionError(f"{name} must have shape ({n},), got {arr.shape}")
    # a bool array's bytes are 0 / 1: one memchr instead of a count or an .all() reduction
    if allow_inf:
        if b"\x01" in np.isnan(arr).tobytes():
            i = int(np.argmax(np.isnan(arr)))
            raise DimensionError(
                f"{name} contains NaN (first at index {i}); use +-inf for no bound"
            )
    elif b"\x00" in np.isfinite(arr).tobytes():
        i = int(np.argmax(~np.isfinite(arr)))
        raise DimensionError(f"{name} contains NaN or inf (first at index {i}); pass finite values")
    return arr


class Solver:
    """A persistent solver for parametric re-solves of one program.

    Set up once; then :meth:`solve` updates only the vectors (and matrix values) it is given,
    warm-starts from the last solution where the solver can, and solves.

    Parameters
    ----------
    program : QP or SOCP
    solver : str
        Backend name (see :func:`available_solvers`). Default ``"clarabel"``.
    eps_abs, eps_rel : float, optional
        Tolerances (override the preset).
    max_iter : int, optional
    time_limit : float, optional
        Seconds; an explicit value raises :class:`OptionError` for solvers without a time limit.
    preset : {"default", "high", "low", "native"}, optional
        Tolerance preset: 1e-6, 1e-9, 1e-4, or each solver's own defaults. None is "default".
    options : dict, optional
        Solver-native options passed through unchanged (override the mapped ones).
    verbose : bool
        Solver log on stdout.

    Raises
    ------
    BackendNotFound
        Unknown or uninstalled solver.
    ValidationError
        An SOCP sent to a QP-only backend (the message names the backends that can).
    OptionError
        Bad settings or an unknown native option.
    BackendError
        The solver raised during setup.
    """

    @_keyword_errors
    def __init__(
        self,
        program: QP,
        solver: str = "clarabel",
        *,
        eps_abs: float | None = None,
        eps_rel: float | None = None,
        max_iter: int | None = None,
        time_limit: float | None = None,
        preset: str | None = None,
        options: Mapping[str, Any] | None = None,
        verbose: bool = False,
    ) -> None:
        if not isinstance(program, QP):
            raise ValidationError(
                f"program must be a robmpc.QP or robmpc.programs.SOCP, got {type(program).__name__}"
            )
        factory = _lookup(solver)
        settings = make_settings(
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            time_limit=time_limit,
            preset=preset,
            options=options,
            verbose=verbose,
        )
        backend = factory()
        if program.cones and not backend.capabilities.soc:
            raise ValidationError(
                f"solver {solver!r} solves QPs only, the program has {len(program.cones)} "
                f"second-order cone(s); use one of: {', '.join(_soc_backends())}"
            )
        self.name = solver
        self.settings = settings
        self.program = program
        self._backend = backend
        self._n = program.n
        self._m = program.m
        self._P_nnz = program.P.nnz
        self._A_nnz = program.A.nnz
        self._cone_nnz = int(sum(c.G.nnz for c in program.cones))
        self._cone_rows = int(sum(c.dim for c in program.cones))
        # current data overrides relative to self.program: q, l, u, Px, Ax
        self._q: FloatArray | None = None
        self._l: FloatArray | None = None
        self._u: FloatArray | None = None
        self._Px: FloatArray | None = None
        self._Ax: FloatArray | None = None
        # current cone values (None: those of self.program) and the program handed to solutions
        self._Gx: FloatArray | None = None
        self._g: FloatArray | None = None
        self._sol_program: QP = program
        self._last: Solution | None = None
        self._setups = 0
        self._setup(program)

    def _setup(self, program: QP) -> None:
        self._setups += 1
        t0 = time.perf_counter()
        try:
            self._backend.setup(program, self.settings)
        except RobMPCError:
            raise
        except Exception as exc:
            raise BackendError(f"{self.name}: setup failed: {exc}") from exc
        self._setup_wall = time.perf_counter() - t0

    @property
    def capabilities(self) -> BackendCapabilities:
        """What the backend supports (see :class:`BackendCapabilities`)."""
        return self._backend.capabilities

    @property
    def setups(self) -> int:
        """How often the program was set up: 1 after construction, +1 for each re-setup.

        A re-setup happens when an update leaves the sparsity pattern of the program
        (:meth:`solve` or :meth:`update` with a ``P`` or ``A`` that has a new nonzero); value
        updates on the pattern never set up again.
        """
        return self._setups

    @property
    def last_solution(self) -> Solution | None:
        """The most recent :class:`Solution` (None before the first solve)."""
        return self._last

    # ------------------------------------------------------------------------------------------
    def _matrix_data(self, name: str, M: Any, pattern: sp.csc_matrix) -> FloatArray | None:
        """CSC data of ``M`` in the order of ``pattern``; None if ``M`` leaves the pattern."""
        if sp.issparse(M):
            if M.format == "csc" and M.shape == pattern.shape:
                Mc = M
            else:
                Mc = M.tocsc()
            if not Mc.has_sorted_indices:
                Mc = Mc.sorted_indices()
            if Mc.shape != pattern.shape:
                raise DimensionError(f"{name} must have shape {pattern.shape}, got {Mc.shape}")
            if np.array_equal(Mc.indptr, pattern.indptr) and np.array_equal(
                Mc.indices, pattern.indices
            ):
                return np.array(Mc.data, dtype=np.float64)
            # different pattern: fine if it is inside the setup pattern
            Mc = _as_csc(name, Mc, pattern.shape)
            Mc.eliminate_zeros()
            outside = Mc - Mc.multiply(pattern != 0) if pattern.nnz else Mc
            if sp.csc_matrix(outside).count_nonzero():
                return None
            cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
            return np.asarray(Mc[pattern.indices, cols], dtype=np.float64).reshape(-1)
        arr = np.asarray(M, dtype=np.float64)
        if arr.shape != pattern.shape:
            raise DimensionError(f"{name} must have shape {pattern.shape}, got {arr.shape}")
        cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
        data = arr[pattern.indices, cols]
        if np.count_nonzero(arr) != np.count_nonzero(data):
            return None
        return np.array(data)

    def _resetup_with(self, P: Any, A: Any) -> None:
        """Structural change: rebuild the program with the current data and set up again."""
        cur = self.current_program()
        newP = cur.P if P is None else P
        newA = cur.A if A is None else A
        prog = QP(newP, cur.q, newA, cur.l, cur.u)
        if cur.cones:
            prog = SOCP(prog.P, prog.q, prog.A, prog.l, prog.u, cur.cones)
        self.program = prog
        self._P_nnz, self._A_nnz = prog.P.nnz, prog.A.nnz
        self._q = self._l = self._u = self._Px = self._Ax = None
        self._Gx = self._g = None
        self._sol_program = prog
        self._setup(prog)

    def current_program(self) -> QP:
        """The program with the data currently loaded in the solver (cone values included)."""
        p = self._sol_program
        if (
            self._q is None
            and self._l is None
            and self._u is None
            and self._Px is None
            and (self._Ax is None)
        ):
            return p
        P = (
            p.P
            if self._Px is None
            else sp.csc_matrix((self._Px, p.P.indices, p.P.indptr), shape=p.P.shape)
        )
        A = (
            p.A
            if self._Ax is None
            else sp.csc_matrix((self._Ax, p.A.indices, p.A.indptr), shape=p.A.shape)
        )
        return QP._unchecked(
            P,
            p.q if self._q is None else self._q,
            A,
            p.l if self._l is None else self._l,
            p.u if self._u is None else self._u,
            p.cones,
        )

    def _check_cones(self, Gx: Any, g: Any) -> tuple[FloatArray | None, FloatArray | None]:
        """Cone values checked (length, finite values) and copied."""
        if not self.program.cones:
            raise ValidationError(
                "Gx / g update the values of cone blocks, but the program has no cones "
                "(a QP); pass an SOCP, or update A / Ax instead"
            )
        if Gx is not None:
            Gx = _as_update_vector("Gx", Gx, self._cone_nnz)
        if g is not None:
            g = _as_update_vector("g", g, self._cone_rows)
        return Gx, g

    def _commit_cones(self, Gx: FloatArray | None, g: FloatArray | None) -> None:
        """Record the loaded cone values; solutions get a program with them (built lazily)."""
        if Gx is not None:
            self._Gx = Gx
        if g is not None:
            self._g = g
        self._sol_program = _ConeValuesSOCP._make(self.program, self._Gx, self._g)

    @_keyword_errors
    def update(
        self,
        q: Any = None,
        l: Any = None,
        u: Any = None,
        *,
        P: Any = None,
        A: Any = None,
        Px: Any = None,
        Ax: Any = None,
        Gx: Any = None,
        g: Any = None,
    ) -> None:
        """Load new data without solving (see :meth:`solve` for the arguments)."""
        self._update(q, l, u, P, A, Px, Ax, Gx, g)

    def _update(
        self,
        q: Any,
        l: Any,
        u: Any,
        P: Any,
        A: Any,
        Px: Any,
        Ax: Any,
        Gx: Any = None,
        g: Any = None,
    ) -> None:
        prog = self.program
        cones = Gx is not None or g is not None
        if cones:
            # checked first, so that a wrong length leaves the loaded data unchanged
            Gx, g = self._check_cones(Gx, g)
        pattern_changed = False
        newPx = newAx = None
        if P is not None or A is not None:
            if P is not None and Px is not None:
                raise ValidationError("pass P or Px, not both")
            if A is not None and Ax is not None:
                raise ValidationError("pass A or Ax, not both")
            newPx = self._matrix_data("P", P, prog.P) if P is not None else None
            newAx = self._matrix_data("A", A, prog.A) if A is not None else None
            pattern_changed = (P is not None and newPx is None) or (A is not None and newAx is None)
            if not pattern_changed:
                Px = newPx if newPx is not None else Px
                Ax = newAx if newAx is not None else Ax
        if q is not None:
            q = _as_update_vector("q", q, self._n)
        if l is not None:
            l = _as_update_vector("l", l, self._m, allow_inf=True)
        if u is not None:
            u = _as_update_vector("u", u, self._m, allow_inf=True)
        if not pattern_changed:
            # checked before anything is loaded, so that a bad one leaves the data unchanged
            if Px is not None:
                Px = _as_update_vector("Px", Px, self._P_nnz)
            if Ax is not None:
                Ax = _as_update_vector("Ax", Ax, self._A_nnz)
        if q is not None:
            self._q = q
        if l is not None:
            self._l = l
        if u is not None:
            self._u = u
        if pattern_changed:
            # sparsity pattern changed: the vectors (and cone values) are applied, now rebuild
            if cones:
                self._commit_cones(Gx, g)
            self._resetup_with(P if newPx is None else None, A if newAx is None else None)
            # Raw data of the matrix whose pattern did not change still applies after the rebuild.
            px = newPx if newPx is not None else Px
            ax = newAx if newAx is not None else Ax
            if px is not None or ax is not None:
                self._update(None, None, None, None, None, px, ax)
            return
        if Px is not None:
            self._Px = Px
        if Ax is not None:
            self._Ax = Ax
        if cones:
            self._commit_cones(Gx, g)
        try:
            if cones:  # SOC-capable backends take the cone keywords (see Backend.update)
                cone_update: Any = self._backend.update
                cone_update(q, l, u, Px, Ax, Gx=Gx, g=g)
            else:
                self._backend.update(q, l, u, Px, Ax)
        except RobMPCError:
            raise
        except Exception as exc:
            raise BackendError(f"{self.name}: update failed: {exc}") from exc

    @_keyword_errors
    def solve(
        self,
        q: Any = None,
        l: Any = None,
        u: Any = None,
        *,
        P: Any = None,
        A: Any = None,
        Px: Any = None,
        Ax: Any = None,
        Gx: Any = None,
        g: Any = None,
        warm_start: bool | Solution | Any = True,
        check: bool = False,
    ) -> Solution:
        """Update the given data and solve.

        Parameters
        ----------
        q, l, u : array_like, optional
            New vectors, checked (shape, numbers, no NaN; no inf in ``q``) and copied; a
            bad one raises :class:`DimensionError` before anything is loaded.
        P, A : matrix, optional
            New matrix values. Same sparsity pattern as the setup (or inside it): the values are
            updated in place where the solver can; a different pattern triggers a new setup.
        Px, Ax : array_like, optional
            Raw CSC data in the order of ``solver.program.P.data`` (P full symmetric) /
            ``solver.program.A.data`` (finite; checked like the vectors).
        Gx : array_like, optional
            New values of the cone matrices, ``(solver.program.cone_nnz,)``: the concatenated
            CSC data ``cones[i].G.data`` (sorted indices, explicit zeros kept) in cone order,
            the order of :meth:`robmpc.programs.SOCP.cone_values`. The patterns stay fixed.
        g : array_like, optional
            New cone offsets, ``(solver.program.cone_rows,)``: the concatenated ``cones[i].g``.
            Cone values are updated in place where ``capabilities.cone_update`` (clarabel);
            the cvxpy routes rebuild the problem. A program without cones raises
            :class:`ValidationError`, a wrong length :class:`DimensionError`.
        warm_start : bool, Solution, ndarray or (x, y)
            True: start from the previous solution where the solver can; False: cold start;
            otherwise an explicit starting point.
        check : bool
            Call :meth:`Solution.raise_for_status` before returning.
        """
        t0 = time.perf_counter()
        if any(a is not None for a in (q, l, u, P, A, Px, Ax, Gx, g)):
            self._update(q, l, u, P, A, Px, Ax, Gx, g)
        if warm_start is True or warm_start is False:
            ws: Any = warm_start
        elif isinstance(warm_start, Solution):
            ws = (warm_start.x, warm_start.y)
        elif isinstance(warm_start, tuple):
            ws = warm_start
        elif warm_start is None:
            ws = False
        else:
            ws = (np.asarray(warm_start, dtype=float), None)
        try:
            sol = self._backend.solve(ws)
        except RobMPCError:
            raise
        except Exception as exc:
            raise BackendError(f"{self.name}: solve failed: {exc}") from exc
        sol._q, sol._l, sol._u, sol._Px, sol._Ax = self._q, self._l, self._u, self._Px, self._Ax
        sol._program = self._sol_program
        self._last = sol
        sol.wall_time = time.perf_counter() - t0
        if check:
            sol.raise_for_status()
        return sol

    def __repr__(self) -> str:
        return f"Solver({self.name!r}, {self.program!r})"


@_keyword_errors
def solve(
    program: QP,
    solver: str = "clarabel",
    *,
    eps_abs: float | None = None,
    eps_rel: float | None = None,
    max_iter: int | None = None,
    time_limit: float | None = None,
    preset: str | None = None,
    options: Mapping[str, Any] | None = None,
    verbose: bool = False,
    warm_start: Solution | Any = None,
    check: bool = False,
) -> Solution:
    """Solve ``program`` once with backend ``solver``.

    Same keywords as :class:`Solver`; ``warm_start`` is an optional starting point (a
    :class:`Solution`, an ``x`` or an ``(x, y)`` pair) and ``check=True`` raises on a
    non-success status. ``wall_time`` includes the setup.
    """
    t0 = time.perf_counter()
    s = Solver(
        program,
        solver,
        eps_abs=eps_abs,
        eps_rel=eps_rel,
        max_iter=max_iter,
        time_limit=time_limit,
        preset=preset,
        options=options,
        verbose=verbose,
    )
    sol = s.solve(warm_start=False if warm_start is None else warm_start, check=False)
    sol.wall_time = time.perf_counter() - t0
    if check:
        sol.raise_for_status()
    return sol
