r"""Bring your own CasADi model: exact AD Jacobians and compiled evaluation.

:func:`from_casadi` turns a CasADi ``Function`` (or SX/MX expressions with their symbols) into a
:class:`CasadiModel`, a :class:`robmpc.NonlinearModel` that every nonlinear controller accepts
unchanged. The discrete map is

.. math::

    x^+ = F(x, u) + E w ,

with ``F = f`` for a discrete model and, for ``continuous=True``, ``F`` the classical RK4 map of
the vector field ``f`` with ``substeps`` steps of length :math:`h = dt / \text{substeps}`
(the same formula as :func:`robmpc.models.rk4_step`, written in CasADi symbols):

.. math::

    k_1 = f(x,u),\ k_2 = f(x + \tfrac h2 k_1, u),\ k_3 = f(x + \tfrac h2 k_2, u),\
    k_4 = f(x + h k_3, u),\quad x^+ = x + \tfrac h6 (k_1 + 2k_2 + 2k_3 + k_4).

**Derivatives.** :math:`A = \partial F/\partial x` and :math:`B = \partial F/\partial u` come
from CasADi's automatic differentiation (``casadi.jacobian``), exact to rounding for any
expression CasADi can differentiate, including the non-analytic ``fabs``, ``fmax`` and
``if_else`` (where the complex step of a numpy model is silently wrong).

**Evaluation.** All ``k`` stages are evaluated in one call of ``Function.map(k)``: one mapped
function returns :math:`F` and both Jacobians (for :meth:`CasadiModel.linearize_stages` and the
SQP), another only the values (for :meth:`CasadiModel.step`). Each is always called through the
``Function.buffer()`` interface with preallocated float64 arrays, which avoids the per-call
overhead of CasADi's ordinary Python call. The mapped functions and their buffers are cached per
``k`` (the last few batch sizes). A model holds one set of buffers, so it must not be evaluated
from several threads at once.

**Compilation.** With a C compiler on the path (``cc``, or ``$CC``) the two stage functions are
written as C by CasADi's code generator, compiled once (``cc -O2 -shared -fPIC``) and loaded
with ``casadi.external``. The shared library is cached under the user's cache directory
(``$XDG_CACHE_HOME/robmpc/casadi`` or ``~/.cache/robmpc/casadi``), keyed by a SHA-256 of the
functions' serialization and the CasADi version, so a second construction of the same model
loads it without compiling (``model.info["compiled_now"]`` is False). At construction the
compiled functions are checked against the uncompiled ones at a few points (values and
Jacobians to 1e-12 relative). Without a compiler, or with ``compile=False``, the SX virtual
machine is used through the same buffer interface (:class:`CasadiFallbackWarning`, once).

**Interval certificates.** For SX graphs (and MX functions that expand to SX), ``model.f`` is
the vector field as a numpy-style callable that replays the SX graph one instruction at a time
with numpy operations (:class:`robmpc.models.casadi_graph.SXGraphFunction`), so it runs on
:class:`robmpc.interval.Interval` and :class:`~robmpc.interval.Jet` arrays and the certified
(``method="interval"``) Lipschitz, Jacobian and terminal certificates work. Operations without
an interval form raise: ``if_else`` and comparisons a :class:`~robmpc.exceptions.ModelError`
naming the operation, ``fabs``/``fmax`` on jets an :class:`~robmpc.exceptions.IntervalError`;
an MX model that does not expand has ``f = None`` (the certificate raises
:class:`~robmpc.exceptions.IntervalError`). Certify with the numpy model then (``interval_f=``
of the certifying function), or use ``method="sampled"``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

try:  # the optional dependency robmpc[casadi] (the functions say how to install it)
    import casadi  # noqa: F401
except ImportError:  # pragma: no cover - depends on the environment
    pass

from robmpc._validation import as_vector
from robmpc.derivatives import check_jacobians
from robmpc.exceptions import DimensionError, ModelError, RobMPCWarning, ValidationError
from robmpc.models.casadi_graph import SXGraphFunction, import_casadi
from robmpc.models.nonlinear import NonlinearModel

__all__ = [
    "CasadiFallbackWarning",
    "CasadiModel",
    "casadi_cache_dir",
    "from_casadi",
]

FloatArray = NDArray[np.float64]

_COMPARE_POINTS = 6  # points at which compiled and virtual-machine functions are compared
_COMPARE_RTOL = 1e-12
_MAPPED_CACHE = 8  # mapped functions kept per model and kind (one per batch size k)


class CasadiFallbackWarning(RobMPCWarning):
    """A CasADi model runs on the SX virtual machine because it could not be compiled."""


def casadi_cache_dir() -> Path:
    """Directory of the compiled CasADi models: ``$XDG_CACHE_HOME/robmpc/casadi``.

    Falls back to ``~/.cache/robmpc/casadi`` when ``XDG_CACHE_HOME`` is unset.
    """
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "robmpc" / "casadi"


def _compiler() -> str | None:
    cc = os.environ.get("CC")
    if cc and shutil.which(cc.split()[0]):
        return cc
    for cand in ("cc", "gcc", "clang"):
        if shutil.which(cand):
            return cand
    return None


def _warn_fallback(reason: str) -> None:
    # one call site: the default warning filter shows it once per process
    warnings.warn(
        f"CasADi model not compiled ({reason}): using the SX virtual machine through the "
        "buffer interface; install a C compiler (cc) "
        "or pass compile=False to silence this",
        CasadiFallbackWarning,
        stacklevel=2,
    )


# ----------------------------------------------------------------------------------------------
# buffer-interface evaluation
# ----------------------------------------------------------------------------------------------


class _Mapped:
    """A function mapped over ``k`` stages, with its buffer bound to persistent arrays.

    The inputs are copied into the bound input arrays and the outputs copied out of the bound
    output arrays: binding an array (``set_arg``/``set_res``) costs more than copying a few
    hundred numbers, so it is done once, at construction.
    """

    __slots__ = ("buf", "k", "outs", "trigger", "u", "x")

    def __init__(self, fun: Any, k: int, nx: int, nu: int) -> None:
        fm = fun.map(k) if k != 1 else fun
        self.buf, self.trigger = fm.buffer()
        self.k = k
        self.x = np.zeros((k, nx))  # C order (k, nx) is CasADi's column-major (nx, k)
        self.u = np.zeros((k, nu))
        self.buf.set_arg(0, self.x.reshape(-1).data)
        self.buf.set_arg(1, self.u.reshape(-1).data)
        self.outs = [np.zeros(int(fm.nnz_out(j))) for j in range(fm.n_out())]
        for j, o in enumerate(self.outs):
            self.buf.set_res(j, o.data)

    def __call__(self, X: Any, U: Any) -> list[FloatArray]:
        self.x[...] = X
        self.u[...] = U
        self.trigger()
        return [o.copy() for o in self.outs]


def _check_points(X: Any, U: Any, nx: int, nu: int, name: str) -> tuple[Any, Any, int]:
    """``(X, U, k)`` for real ``X (k, nx)``, ``U (k, nu)`` (copied into the buffers later)."""
    if not isinstance(X, np.ndarray):
        X = np.asarray(X, dtype=float)
    if not isinstance(U, np.ndarray):
        U = np.asarray(U, dtype=float)
    if X.dtype.kind == "c" or U.dtype.kind == "c":
        raise ModelError(
            f"{name}: a CasADi model is evaluated in real arithmetic (its Jacobians come from "
            "automatic differentiation, not the complex step)"
        )
    if X.ndim != 2 or X.shape[1] != nx or U.ndim != 2 or U.shape[1] != nu:
        raise DimensionError(
            f"{name}: expected X (k, {nx}) and U (k, {nu}), got {X.shape} and {U.shape}"
        )
    if X.shape[0] != U.shape[0]:
        raise DimensionError(f"{name}: X has {X.shape[0]} rows but U has {U.shape[0]}")
    return X, U, X.shape[0]


# ----------------------------------------------------------------------------------------------
# CasadiModel
# ----------------------------------------------------------------------------------------------


class CasadiModel(NonlinearModel):
    r"""A :class:`robmpc.NonlinearModel` whose map and Jacobians are CasADi functions.

    Built by :func:`from_casadi`; see the module docstring for the maths, the evaluation path
    and the compilation. The controllers' interface (``nx, nu, nw, dt, E, step, jacobians,
    linearize_stages, linearize, lipschitz_estimate, check_jacobians``) is that of
    :class:`~robmpc.NonlinearModel`.

    Attributes
    ----------
    map_function : casadi.Function
        ``(x, u) -> F(x, u)`` (one stage, SX or MX, uncompiled).
    linearization_function : casadi.Function
        ``(x, u) -> (F, A^T, B^T)`` (one stage, dense outputs; transposed so that the
        column-major mapped output is the row-major ``(k, nx, nx)`` stack of ``A``).
    vector_field : casadi.Function
        ``(x, u) -> f(x, u)`` as given (the map itself for a discrete model).
    f : callable
        The vector field as a numpy-style callable (:class:`SXGraphFunction`) for the interval
        certificates, or None when the function is MX that does not expand to SX.
    info : dict
        ``backend`` ("compiled" or "virtual machine"), ``compiled_now`` (True if this
        construction ran the compiler, False if the library came from the cache), ``library``
        (path of the shared library or None), ``key`` (the cache key), ``casadi_version``,
        ``fallback_reason`` (why the VM is used, or None).
    """

    jacobian_method = "automatic-differentiation"

    def __init__(
        self,
        vector_field: Any,
        *,
        nx: int,
        nu: int,
        dt: float | None,
        continuous: bool,
        substeps: int,
        E: ArrayLike | None,
        nw: int | None,
        name: str,
        x_bounds: tuple[ArrayLike, ArrayLike] | None,
        u_bounds: tuple[ArrayLike, ArrayLike] | None,
        x_test: ArrayLike | None,
        u_test: ArrayLike | None,
        compile: bool | None,
        cache_dir: str | os.PathLike[str] | None,
        jacobian_check: bool,
    ) -> None:
        ca = import_casadi()
        self.vector_field = vector_field
        self._arguments = {
            "nx": nx,
            "nu": nu,
            "dt": dt,
            "continuous": continuous,
            "substeps": substeps,
            "E": E,
            "nw": nw,
            "name": name,
            "x_bounds": x_bounds,
            "u_bounds": u_bounds,
            "x_test": x_test,
            "u_test": u_test,
            "compile": compile,
            "cache_dir": None if cache_dir is None else str(cache_dir),
            "jacobian_check": False,
        }
        sym = vector_field.is_a("SXFunction")
        S = ca.SX if sym else ca.MX
        xs, us = S.sym("x", nx), S.sym("u", nu)
        field_py: Any = None
        if sym:
            field_py = SXGraphFunction(vector_field, name)
        F = _discrete_map(vector_field, xs, us, continuous, dt, substeps)
        self.map_function = ca.Function(f"{name}_map", [xs, us], [F], ["x", "u"], ["F"])
        self.linearization_function = ca.Function(
            f"{name}_lin",
            [xs, us],
            [F, ca.densify(ca.jacobian(F, xs).T), ca.densify(ca.jacobian(F, us).T)],
            ["x", "u"],
            ["F", "At", "Bt"],
        )

        self._init_attributes(
            field_py,
            nx,
            nu,
            dt,
            continuous,
            substeps,
            E,
            nw,
            name,
            x_bounds,
            u_bounds,
            x_test,
            u_test,
        )
        self._map_fun, self._lin_fun = self.map_function, self.linearization_function
        self.info: dict[str, Any] = {
            "backend": "virtual machine",
            "compiled_now": False,
            "library": None,
            "key": None,
            "casadi_version": ca.__version__,
            "fallback_reason": None,
        }
        if compile is None or compile:
            self._compile(cache_dir)
        else:
            self.info["fallback_reason"] = "compile=False"
        self._mapped_values: dict[int, _Mapped] = {}
        self._mapped_lin: dict[int, _Mapped] = {}
        self._validate_at_test_point()
        if jacobian_check:
            X, U = self._check_points(self.x_test, self.u_test)
            self.check_jacobians(X, U)
        self._evaluations = 0  # the construction's own checks are not counted

    # -- construction --------------------------------------------------------------------------

    def _init_attributes(
        self,
        field_py: Any,
        nx: int,
        nu: int,
        dt: float | None,
        continuous: bool,
        substeps: int,
        E: ArrayLike | None,
        nw: int | None,
        name: str,
        x_bounds: Any,
        u_bounds: Any,
        x_test: Any,
        u_test: Any,
    ) -> None:
        # the parent validates the dimensions, dt, E and the bounds; its test evaluation of f
        # runs on a placeholder (the CasADi map is evaluated at the test point afterwards)
        super().__init__(
            _placeholder(nx),
            nx,
            nu,
            dt,
            continuous=continuous,
            jacobian="finite-difference",
            nw=nw,
            E=E,
            substeps=substeps,
            name=name,
            x_test=x_test,
            u_test=u_test,
            x_bounds=x_bounds,
            u_bounds=u_bounds,
            jacobian_check=False,
        )
        self.f = field_py
        self.jacobian_function = None
        self.jacobian_method = "automatic-differentiation"
        self.vectorized = True

    def _compile(self, cache_dir: Any) -> None:
        ca = import_casadi()
        cc = _compiler()
        if cc is None:
            self.info["fallback_reason"] = "no C compiler found (cc, gcc, clang or $CC)"
            _warn_fallback(self.info["fallback_reason"])
            return
        payload = (
            self.map_function.serialize()
            + "\n"
            + self.linearization_function.serialize()
            + "\n"
            + ca.__version__
            + "\n-O2"
        )
        key = hashlib.sha256(payload.encode()).hexdigest()[:24]
        root = Path(cache_dir) if cache_dir is not None else casadi_cache_dir()
        lib = root / f"robmpc_{key}.so"
        self.info["key"] = key
        compiled_now = False
        if not lib.exists():
            try:
                root.mkdir(parents=True, exist_ok=True)
                with tempfile.TemporaryDirectory(dir=root) as tmp:
                    cname = f"robmpc_{key}.c"
                    cg = ca.CodeGenerator(cname, {"with_header": False})
                    cg.add(self.map_function)
                    cg.add(self.linearization_function)
                    cg.generate(tmp + os.sep)
                    tmp_lib = Path(tmp) / f"robmpc_{key}.so"
                    subprocess.run(
                        [
                            *cc.split(),
                            "-O2",
                            "-shared",
                            "-fPIC",
                            "-o",
                            str(tmp_lib),
                            str(Path(tmp) / cname),
                            "-lm",
                        ],
                        check=True,
                        capture_output=True,
                        text=True,
                    )
                    os.replace(tmp_lib, lib)  # atomic: a concurrent build sees all or nothing
                compiled_now = True
            except (OSError, subprocess.CalledProcessError) as exc:
                detail = getattr(exc, "stderr", "") or str(exc)
                self.info["fallback_reason"] = f"compilation failed: {detail.strip()[:200]}"
                _warn_fallback(self.info["fallback_reason"])
                return
        try:
            map_c = ca.external(self.map_function.name(), str(lib))
            lin_c = ca.external(self.linearization_function.name(), str(lib))
        except RuntimeError as exc:
            self.info["fallback_reason"] = f"could not load {lib}: {exc}"
            _warn_fallback(self.info["fallback_reason"])
            return
        self._check_compiled(map_c, lin_c, lib)
        self._map_fun, self._lin_fun = map_c, lin_c
        self.info.update(backend="compiled", compiled_now=compiled_now, library=str(lib))

    def _check_compiled(self, map_c: Any, lin_c: Any, lib: Path) -> None:
        """Compiled == uncompiled at x_test and sampled points (values, Jacobians, 1e-12)."""
        X, U = self._check_points(self.x_test, self.u_test)
        X, U = X[:_COMPARE_POINTS], U[:_COMPARE_POINTS]
        k = X.shape[0]
        nx, nu = self.nx, self.nu
        ref = [
            *_Mapped(self.linearization_function, k, nx, nu)(X, U),
            *_Mapped(self.map_function, k, nx, nu)(X, U),
        ]
        got = [*_Mapped(lin_c, k, nx, nu)(X, U), *_Mapped(map_c, k, nx, nu)(X, U)]
        for what, r, g in zip(("F", "A", "B", "F (values only)"), ref, got):
            ok = np.isfinite(r)
            scale = np.maximum(np.abs(r), 1.0)
            if not np.all(np.abs(g - r)[ok] <= _COMPARE_RTOL * scale[ok]):
                raise ModelError(
                    f"{self.name}: the compiled CasADi function ({lib}) disagrees with the "
                    f"uncompiled one in {what} (max relative difference "
                    f"{float(np.max(np.abs(g - r)[ok] / scale[ok])):.3g} > {_COMPARE_RTOL:g}); "
                    "delete the cached library or pass compile=False"
                )

    def _validate_at_test_point(self) -> None:
        F = self._values(self.x_test[None], self.u_test[None])
        if not np.all(np.isfinite(F)):
            raise ModelError(
                f"{self.name}: F(x_test, u_test) returned NaN or inf ({F[0]}); pass "
                "x_test/u_test inside the model's domain"
            )

    def __reduce__(self) -> tuple[Any, tuple[str, dict[str, Any]]]:
        """Pickle as the serialized vector field and the construction arguments.

        The buffers and compiled functions are not picklable; unpickling rebuilds the model
        (a compiled library is found in the cache).
        """
        return _rebuild, (self.vector_field.serialize(), self._arguments)

    def __repr__(self) -> str:
        kind = "continuous, RK4" if self.continuous else "discrete"
        return (
            f"CasadiModel({self.name}, nx={self.nx}, nu={self.nu}, nw={self.nw}, "
            f"dt={self.dt}, {kind}, {self.info['backend']})"
        )

    # -- evaluation ----------------------------------------------------------------------------

    def _values(self, X: Any, U: Any) -> FloatArray:
        X, U, k = _check_points(X, U, self.nx, self.nu, self.name)
        if k == 0:
            return np.zeros((0, self.nx))
        self._evaluations += 1
        mf = self._mapped_values.get(k)
        if mf is None:
            mf = _remember(self._mapped_values, k, _Mapped(self._map_fun, k, self.nx, self.nu))
        return mf(X, U)[0].reshape(k, self.nx)

    def _map(self, X: Any, U: Any) -> Any:
        """Discrete map ``F`` on a batch (values-only mapped function)."""
        return self._values(X, U)

    def step(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """Next state ``F(x, u) + E w``; ``x (k, nx)``, ``u (k, nu)`` give ``(k, nx)``.

        As :meth:`robmpc.NonlinearModel.step`; batches that are already finite float64
        arrays of matching shapes skip the generic validation.
        """
        if (
            w is None
            and type(x) is np.ndarray
            and type(u) is np.ndarray
            and x.dtype == np.float64
            and u.dtype == np.float64
            and x.ndim == 2
            and u.ndim == 2
            and x.shape[1] == self.nx
            and u.shape[1] == self.nu
            and x.shape[0] == u.shape[0]
            and np.isfinite(x).all()
            and np.isfinite(u).all()
        ):
            out = self._values(x, u)
            if not np.isfinite(out).all():
                raise ModelError(f"{self.name}: the model returned NaN or inf")
            return out
        return super().step(x, u, w)

    def values_and_jacobians(
        self, X: ArrayLike, U: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        r"""Values and AD Jacobians at the points ``(X[k], U[k])``, from one mapped call.

        Returns ``(F (k, nx), A (k, nx, nx), B (k, nx, nu))`` with
        :math:`F_k = F(x_k, u_k)`, :math:`A_k = \partial_x F`, :math:`B_k = \partial_u F`
        (new arrays).
        """
        return self._values_and_jacobians(X, U)  # type: ignore[arg-type]

    def _values_and_jacobians(
        self, X: FloatArray, U: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(F (k, nx), A (k, nx, nx), B (k, nx, nu))`` from one mapped buffer call."""
        X, U, k = _check_points(X, U, self.nx, self.nu, self.name)
        nx, nu = self.nx, self.nu
        if k == 0:
            return np.zeros((0, nx)), np.zeros((0, nx, nx)), np.zeros((0, nx, nu))
        self._evaluations += 1
        mf = self._mapped_lin.get(k)
        if mf is None:
            mf = _remember(self._mapped_lin, k, _Mapped(self._lin_fun, k, nx, nu))
        F, At, Bt = mf(X, U)
        return F.reshape(k, nx), At.reshape(k, nx, nx), Bt.reshape(k, nx, nu)

    def _check(self, X: FloatArray, U: FloatArray, A: FloatArray, B: FloatArray) -> int:
        return check_jacobians(
            self._safe_map,
            X,
            U,
            A,
            B,
            self._typical,
            source="CasADi automatic differentiation",
            name=self.name,
            remedies="Check the CasADi expression (a non-smooth point, or NaN nearby)",
        )


def _rebuild(serialized: str, arguments: dict[str, Any]) -> CasadiModel:
    """Unpickle a :class:`CasadiModel` (see :meth:`CasadiModel.__reduce__`)."""
    ca = import_casadi()
    return CasadiModel(ca.Function.deserialize(serialized), **arguments)


def _remember(cache: dict[int, _Mapped], k: int, mapped: _Mapped) -> _Mapped:
    """Store ``mapped`` for batch size ``k``, dropping the oldest entry beyond the limit."""
    if len(cache) >= _MAPPED_CACHE:
        cache.pop(next(iter(cache)))
    cache[k] = mapped
    return mapped


def _placeholder(nx: int) -> Any:
    def zeros(X: Any, U: Any) -> Any:
        return np.zeros((np.shape(X)[0], nx))

    return zeros


def _discrete_map(field: Any, xs: Any, us: Any, continuous: bool, dt: Any, substeps: int) -> Any:
    """``F(x, u)`` in symbols: ``field`` itself, or ``substeps`` RK4 steps of it."""
    if not continuous:
        return field(xs, us)
    h = float(dt) / substeps
    x = xs
    for _ in range(substeps):
        k1 = field(x, us)
        k2 = field(x + 0.5 * h * k1, us)
        k3 = field(x + 0.5 * h * k2, us)
        k4 = field(x + h * k3, us)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


# ----------------------------------------------------------------------------------------------
# from_casadi
# ----------------------------------------------------------------------------------------------


def _column_size(ca: Any, sp: Any, what: str) -> int:
    if sp.size2() != 1 and sp.size1() != 1:
        raise DimensionError(f"{what} must be a column vector, got shape {sp.size1()}x{sp.size2()}")
    return int(sp.numel())


def _as_function(ca: Any, f: Any, x: Any, u: Any, name: str) -> Any:
    """A dense one-output CasADi Function ``(x, u) -> y`` from a Function or an expression."""
    if isinstance(f, ca.Function):
        if x is not None or u is not None:
            raise ValidationError(
                "f: pass the symbols x= and u= only with an SX/MX expression, not with a "
                "casadi.Function"
            )
        if f.n_in() != 2:
            raise ValidationError(
                f"f: a casadi.Function (x, u) -> x+ (or xdot) must have 2 inputs, got "
                f"{f.n_in()} ({', '.join(f.name_in())})"
            )
        if f.n_out() != 1:
            raise ValidationError(
                f"f: a casadi.Function (x, u) -> x+ (or xdot) must have 1 output, got "
                f"{f.n_out()} ({', '.join(f.name_out())})"
            )
        for i, nm in ((0, "x"), (1, "u")):
            _column_size(ca, f.sparsity_in(i), f"f: input {i} ({nm})")
        _column_size(ca, f.sparsity_out(0), "f: the output")
        if f.is_a("MXFunction"):
            try:
                f = f.expand()
            except RuntimeError:
                pass  # keep MX (e.g. it calls external code): no numpy form for certificates
        return f
    if isinstance(f, (ca.SX, ca.MX)):
        if x is None or u is None:
            raise ValidationError(
                "f: an SX/MX expression needs its symbols: from_casadi(expr, x=x_sym, u=u_sym)"
            )
        for nm, s in (("x", x), ("u", u)):
            if not isinstance(s, type(f)):
                raise ValidationError(
                    f"{nm} must be a {type(f).__name__} symbol like the expression, got "
                    f"{type(s).__name__}"
                )
            if not s.is_valid_input():
                raise ValidationError(f"{nm} must be a purely symbolic {type(f).__name__}")
            _column_size(ca, s.sparsity(), nm)
        _column_size(ca, f.sparsity(), "f")
        fun = ca.Function(name, [x, u], [ca.densify(f)], ["x", "u"], ["y"])
        if fun.is_a("MXFunction"):
            try:
                fun = fun.expand()
            except RuntimeError:
                pass
        return fun
    raise ValidationError(
        f"f must be a casadi.Function (x, u) -> x+ or an SX/MX expression, got {type(f).__name__}"
    )


def from_casadi(
    f: Any,
    *,
    x: Any = None,
    u: Any = None,
    nx: int | None = None,
    nu: int | None = None,
    dt: float | None = None,
    continuous: bool = False,
    substeps: int = 1,
    E: ArrayLike | None = None,
    nw: int | None = None,
    name: str | None = None,
    x_bounds: tuple[ArrayLike, ArrayLike] | None = None,
    u_bounds: tuple[ArrayLike, ArrayLike] | None = None,
    x_test: ArrayLike | None = None,
    u_test: ArrayLike | None = None,
    compile: bool | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    jacobian_check: bool = False,
) -> CasadiModel:
    r"""A :class:`CasadiModel` from a CasADi Function or expression.

    Parameters
    ----------
    f : casadi.Function or casadi.SX or casadi.MX
        ``(x, u) -> x+`` (discrete) or ``(x, u) -> xdot`` (``continuous=True``): a Function
        with two dense column-vector inputs and one output, or an expression of the symbols
        ``x`` and ``u``.
    x, u : casadi.SX or casadi.MX, optional
        The symbols of an expression ``f`` (column vectors; required then, refused with a
        Function).
    nx, nu : int, optional
        Expected dimensions, checked against the function (default: read from it).
    dt : float, optional
        Sampling time; required for ``continuous=True``.
    continuous : bool
        Whether ``f`` is a vector field, integrated by RK4 with ``substeps`` steps per sample.
    substeps : int
    E : array_like (nx, nw), optional
        Disturbance matrix of ``x+ = F(x, u) + E w`` (default identity).
    nw : int, optional
    name : str, optional
        Name in messages, ``repr`` and the generated C symbols (default the Function's name).
    x_bounds, u_bounds : (lower, upper), optional
        Boxes the model is used on (sampled points of the compiled-vs-VM check and of
        ``check_jacobians``; typical magnitudes of the finite-difference check).
    x_test, u_test : array_like, optional
        A point inside the model's domain (default zeros).
    compile : bool, optional
        None (default): compile when a C compiler is found, else the virtual machine with a
        :class:`CasadiFallbackWarning`; True: the same; False: the virtual machine, silently.
    cache_dir : path, optional
        Where compiled libraries are cached (default :func:`casadi_cache_dir`).
    jacobian_check : bool
        Also check the AD Jacobians against central differences at construction (default
        False: AD is exact; the check is for a suspected non-smooth model).

    Returns
    -------
    CasadiModel

    Examples
    --------
    A pendulum with friction ``|w| w`` (no complex-step caveat: AD handles ``fabs``):

    >>> import casadi as ca
    >>> x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    >>> xdot = ca.vertcat(x[1], -ca.sin(x[0]) - 0.1 * ca.fabs(x[1]) * x[1] + u[0])
    >>> model = from_casadi(xdot, x=x, u=u, dt=0.05, continuous=True, substeps=2)
    >>> A, B = model.jacobians([[0.1, 0.0]], [[0.0]])  # doctest: +SKIP

    Raises
    ------
    ValidationError
        Wrong argument types, a Function with the wrong number of inputs or outputs, an
        expression without its symbols.
    DimensionError
        Symbol or output sizes that disagree with each other or with ``nx``/``nu``/``E``.
    ModelError
        NaN at the test point, or a compiled function that disagrees with the uncompiled one.
    """
    ca = import_casadi()
    fname = str(name) if name is not None else None
    base = fname or (f.name() if isinstance(f, ca.Function) else "casadi_model")
    safe = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in base) or "casadi_model"
    if not (safe[0].isalpha() or safe[0] == "_"):
        safe = "m_" + safe
    fun = _as_function(ca, f, x, u, safe)
    n_x = int(fun.nnz_in(0))
    n_u = int(fun.nnz_in(1))
    n_out = int(fun.numel_out(0))
    for arg, want, got in (("nx", nx, n_x), ("nu", nu, n_u)):
        if want is not None and int(want) != got:
            src = "x" if arg == "nx" else "u"
            raise DimensionError(f"{arg}={want} but the CasADi symbol {src} has size {got}")
    if n_out != n_x:
        raise DimensionError(
            f"f: the output has size {n_out} but x has size {n_x} (f must return x+ or xdot "
            "of the state's size)"
        )
    if continuous and dt is None:
        raise ValidationError("dt is required for continuous=True (the RK4 sample time)")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValidationError(f"substeps must be a positive integer, got {substeps!r}")
    if x_test is not None:
        x_test = as_vector("x_test", x_test, n_x)
    if u_test is not None:
        u_test = as_vector("u_test", u_test, n_u)
    return CasadiModel(
        fun,
        nx=n_x,
        nu=n_u,
        dt=dt,
        continuous=bool(continuous),
        substeps=int(substeps),
        E=E,
        nw=nw,
        name=safe,
        x_bounds=x_bounds,
        u_bounds=u_bounds,
        x_test=x_test,
        u_test=u_test,
        compile=compile,
        cache_dir=cache_dir,
        jacobian_check=jacobian_check,
    )
