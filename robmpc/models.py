r"""Plant models: linear, nonlinear (discrete or continuous with RK4) and parameter-affine.

All models share the discrete-time view the controllers use,

.. math::

    x_{k+1} = F(x_k, u_k) + E w_k ,

with states ``x`` of length ``nx``, inputs ``u`` of length ``nu`` and additive disturbances ``w``
of length ``nw``. Every ``step`` accepts a single point (``x`` of shape ``(nx,)``) or a batch
(``x`` of shape ``(k, nx)``, ``u`` of shape ``(k, nu)``) and returns the same leading shape.

Jacobians are those of the *discrete-time* map ``F``: ``jacobians(X, U)`` returns
``A_k = dF/dx (x_k, u_k)`` and ``B_k = dF/du (x_k, u_k)`` stacked over the first axis. For
:class:`NonlinearModel` they are exact to rounding error: either propagated from a user Jacobian
of ``f`` through the Runge-Kutta map by the chain rule, or computed by the complex-step method
through that map,

.. math::

    \frac{\partial F}{\partial z_j}(z) = \frac{\operatorname{Im} F(z + i h e_j)}{h} + O(h^2),
    \qquad h = 10^{-20},

which has no subtractive cancellation, so the result is exact to machine precision for model
code built from analytic numpy operations (Squire & Trapp 1998; Martins et al. 2003), or, with
``jacobian="finite-difference"``, by central differences (accurate to about 1e-10, for any
model code). All ``k (nx + nu)`` perturbed points of a horizon are evaluated in one batched
call of ``f`` (per Runge-Kutta stage). Complex-step and user Jacobians are checked against
central differences at construction, since non-analytic code (``np.abs``) makes the complex
step silently wrong (:mod:`robmpc.derivatives`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_square, as_vector
from robmpc.derivatives import (
    REMEDIES,
    central_difference_jacobians,
    check_jacobians,
    complex_step_jacobians,
    rk4_chain_rule,
)
from robmpc.exceptions import DimensionError, ModelError, OptionError, ValidationError

__all__ = [
    "LinearModel",
    "LinearParameterAffineModel",
    "NonlinearModel",
    "ParameterAffineModel",
    "rk4_step",
]

FloatArray = NDArray[np.float64]
ModelFunction = Callable[[Any, Any], Any]

_JACOBIAN_METHODS = ("complex-step", "finite-difference")
_CHECK_SAMPLES = 4  # points sampled around x_test (or in the bounds) by the Jacobian check
_CHECK_RADIUS = 0.1  # half-width of that neighbourhood, relative to max(|x_test|, 1)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def _as_points(name: str, value: ArrayLike, n: int) -> tuple[FloatArray, bool]:
    """Return ``value`` as a ``(k, n)`` float array and whether the input was a single point."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if arr.ndim == 0 and n == 1:
        arr = arr.reshape(1)
    if arr.ndim == 1:
        if arr.shape[0] != n:
            raise DimensionError(f"{name} must have length {n}, got {arr.shape[0]}")
        single = True
        arr = arr.reshape(1, n)
    elif arr.ndim == 2:
        if arr.shape[1] != n:
            raise DimensionError(
                f"{name} must have shape ({n},) or (k, {n}), got shape {arr.shape}"
            )
        single = False
    else:
        raise DimensionError(f"{name} must have shape ({n},) or (k, {n}), got shape {arr.shape}")
    if not np.isfinite(arr).all():
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise DimensionError(f"{name} contains NaN or inf (first at index {idx})")
    return arr, single


def _pair(
    x: ArrayLike, u: ArrayLike, nx: int, nu: int, xname: str = "x", uname: str = "u"
) -> tuple[FloatArray, FloatArray, bool]:
    """Validate a state/input pair; broadcast a single point against a batch."""
    X, sx = _as_points(xname, x, nx)
    U, su = _as_points(uname, u, nu)
    if X.shape[0] != U.shape[0]:
        if X.shape[0] == 1 and sx:
            X = np.repeat(X, U.shape[0], axis=0)
        elif U.shape[0] == 1 and su:
            U = np.repeat(U, X.shape[0], axis=0)
        else:
            raise DimensionError(
                f"{xname} and {uname} must have the same number of rows, got {X.shape[0]} "
                f"and {U.shape[0]}"
            )
    return X, U, bool(sx and su)


def _disturbance(w: ArrayLike | None, k: int, nw: int) -> FloatArray | None:
    if w is None:
        return None
    W, single = _as_points("w", w, nw)
    if W.shape[0] != k:
        if W.shape[0] == 1 and single:
            W = np.repeat(W, k, axis=0)
        else:
            raise DimensionError(f"w must have {k} rows to match x, got {W.shape[0]}")
    return W


def _column_matrix(name: str, M: ArrayLike, nrows: int, ncols: int | None = None) -> FloatArray:
    """A matrix with ``nrows`` rows; a 1-D array is read as a single column."""
    if np.ndim(M) == 1:
        return as_matrix(name, M, (nrows, 1))
    return as_matrix(name, M, (nrows, ncols))


def _disturbance_matrix(
    E: ArrayLike | None, nx: int, nw: int | None = None, name: str = "E"
) -> FloatArray:
    """Disturbance matrix: ``E`` checked to have nx rows (and nw columns if given), else I."""
    if E is None:
        if nw is None or nw == nx:
            return np.eye(nx)
        if nw == 0:
            return np.zeros((nx, 0))
        raise DimensionError(f"nw={nw} differs from nx={nx}: pass E of shape ({nx}, {nw})")
    return _column_matrix(name, E, nx, nw)


def rk4_step(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, substeps: int = 1) -> Any:
    r"""Integrate ``dx/dt = f(x, u)`` over ``h * substeps`` with ``u`` held constant (RK4).

    Each substep of length ``h`` is the classical fourth-order Runge-Kutta step

    .. math::

        k_1 = f(x, u),\ k_2 = f(x + \tfrac h2 k_1, u),\ k_3 = f(x + \tfrac h2 k_2, u),\
        k_4 = f(x + h k_3, u),\quad x^+ = x + \tfrac h6 (k_1 + 2k_2 + 2k_3 + k_4).

    ``f`` is called on whatever arrays are passed (batches, complex perturbations).
    """
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _finish(out: FloatArray, single: bool) -> FloatArray:
    return out[0] if single else out


# ----------------------------------------------------------------------------------------------
# LinearModel
# ----------------------------------------------------------------------------------------------


class LinearModel:
    r"""Discrete-time affine model :math:`x^+ = A x + B u + E w + c`.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
        State matrix.
    B : array_like, shape (nx, nu)
        Input matrix (a 1-D array of length nx is taken as one column).
    E : array_like, shape (nx, nw), optional
        Disturbance matrix; defaults to the identity (``nw = nx``): ``w`` adds to the discrete
        state update, so a set ``W`` bounds the one-step state error. :meth:`from_continuous`
        has the same default (its ``Ec`` discretizes a continuous-time disturbance input
        instead).
    c : array_like, shape (nx,), optional
        Constant offset (affine term); defaults to zero.
    dt : float, optional
        Sampling time, for information and simulation; None if unknown.

    Attributes
    ----------
    A, B, E, c, dt, nx, nu, nw
    """

    is_linear = True

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        E: ArrayLike | None = None,
        c: ArrayLike | None = None,
        dt: float | None = None,
    ) -> None:
        self.A: FloatArray = as_square("A", A)
        nx = self.A.shape[0]
        self.B: FloatArray = _column_matrix("B", B, nx)
        self.E: FloatArray = _disturbance_matrix(E, nx)
        self.c: FloatArray = np.zeros(nx) if c is None else as_vector("c", c, nx)
        self.dt: float | None = _check_dt(dt, required=False)
        self.nx: int = nx
        self.nu: int = self.B.shape[1]
        self.nw: int = self.E.shape[1]
        for arr in (self.A, self.B, self.E, self.c):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return f"LinearModel(nx={self.nx}, nu={self.nu}, nw={self.nw}, dt={self.dt})"

    # -- evaluation ----------------------------------------------------------------------------

    def step(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """Next state ``A x + B u + E w + c``; ``x (k, nx)``, ``u (k, nu)`` give ``(k, nx)``."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = X @ self.A.T + U @ self.B.T + self.c
        W = _disturbance(w, X.shape[0], self.nw)
        if W is not None:
            out = out + W @ self.E.T
        return _finish(out, single)

    def jacobians(self, X: ArrayLike, U: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Stacked Jacobians ``(A (k, nx, nx), B (k, nx, nu))`` (constant for a linear model)."""
        Xa, _, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        k = Xa.shape[0]
        return (
            np.broadcast_to(self.A, (k, self.nx, self.nx)).copy(),
            np.broadcast_to(self.B, (k, self.nx, self.nu)).copy(),
        )

    def affine_terms(self, X: ArrayLike, U: ArrayLike) -> FloatArray:
        """Offsets ``F(x_k, u_k) - A x_k - B u_k = c`` per stage, shape ``(k, nx)``."""
        Xa, _, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        return np.broadcast_to(self.c, Xa.shape).copy()

    def linearize(self, x: ArrayLike | None = None, u: ArrayLike | None = None) -> LinearModel:
        """A linear model is its own linearization; returns ``self``."""
        return self

    # -- constructors --------------------------------------------------------------------------

    @classmethod
    def from_continuous(
        cls,
        Ac: ArrayLike,
        Bc: ArrayLike,
        dt: float,
        Ec: ArrayLike | None = None,
        cc: ArrayLike | None = None,
        *,
        E: ArrayLike | None = None,
    ) -> LinearModel:
        r"""Exact zero-order-hold discretization of :math:`\dot x = A_c x + B_c u + c_c`.

        ``u`` and the constant ``c_c`` are held constant over each sample. With the augmented
        matrix

        .. math::

            M = \begin{bmatrix} A_c & B_c & c_c \\ 0 & 0 & 0 \end{bmatrix},\qquad
            e^{M\,dt} = \begin{bmatrix} A & B & c \\ 0 & I & \end{bmatrix},

        so :math:`A = e^{A_c dt}` and :math:`[B, c] = \int_0^{dt} e^{A_c s}\,ds\,[B_c, c_c]`
        (computed with :func:`scipy.linalg.expm`, valid also for singular :math:`A_c`).

        **What the disturbance means.** By default, as in :class:`LinearModel`, ``w`` adds to
        the *discrete* state update, :math:`x^+ = A x + B u + c + w` (``E = I``), so a set ``W``
        bounds the one-step state error in the state's own units whichever constructor built
        the model; pass ``E`` (shape ``(nx, nw)``) for another discrete disturbance matrix.
        For a *continuous-time* disturbance input :math:`\dot x = \dots + E_c w` with ``w``
        held over the sample, pass ``Ec``: it is discretized with ``u``,
        :math:`E = \int_0^{dt} e^{A_c s}\,ds\,E_c` (``W`` then bounds ``w``, for example a
        force, and its effect on the state scales with ``dt``).

        Parameters
        ----------
        Ac : (nx, nx); Bc : (nx, nu); dt : float > 0
        Ec : (nx, nw), optional
            Continuous-time disturbance input, discretized by zero-order hold.
        cc : (nx,), optional, default zero
            Constant term of the vector field.
        E : (nx, nw), optional
            Discrete-time disturbance matrix, used as given; default the identity when ``Ec``
            is not given. Pass ``E`` or ``Ec``, not both.
        """
        A = as_square("Ac", Ac)
        nx = A.shape[0]
        B = _column_matrix("Bc", Bc, nx)
        h = _check_dt(dt, required=True)
        assert h is not None
        if Ec is not None and E is not None:
            raise ValidationError(
                "pass either E (discrete-time disturbance matrix, used as given) or Ec "
                "(continuous-time disturbance input, discretized by zero-order hold), not both"
            )
        Ecm = None if Ec is None else _column_matrix("Ec", Ec, nx)
        c = np.zeros(nx) if cc is None else as_vector("cc", cc, nx)
        nu = B.shape[1]
        nw = 0 if Ecm is None else Ecm.shape[1]
        n = nx + nu + nw + 1
        M = np.zeros((n, n))
        M[:nx, :nx] = A
        M[:nx, nx : nx + nu] = B
        if Ecm is not None:
            M[:nx, nx + nu : nx + nu + nw] = Ecm
        M[:nx, -1] = c
        Phi = scipy.linalg.expm(M * h)
        Ad = Phi[:nx, :nx]
        Bd = Phi[:nx, nx : nx + nu]
        Ed = Phi[:nx, nx + nu : nx + nu + nw] if Ecm is not None else E
        cd = Phi[:nx, -1]
        return cls(Ad, Bd, Ed, cd if cc is not None else None, dt=h)

    @classmethod
    def from_statespace(cls, sys: Any, dt: float | None = None) -> LinearModel:
        """Build from a python-control ``StateSpace`` (``C``, ``D`` are ignored).

        A discrete-time system is taken as is (with its ``dt``; ``dt=True``, i.e. unspecified, maps
        to ``None``). A continuous-time one is discretized by zero-order hold with ``dt``, which
        is then required. The disturbance matrix is the identity (``w`` adds to the discrete
        state update, as in :class:`LinearModel` and :meth:`from_continuous`).

        Raises
        ------
        ImportError
            If python-control is not installed.
        """
        try:
            import control
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError(
                "LinearModel.from_statespace needs python-control: pip install control"
            ) from exc
        if not isinstance(sys, control.StateSpace):
            raise ModelError(f"sys must be a control.StateSpace, got {type(sys).__name__}")
        A = np.asarray(sys.A, dtype=float)
        B = np.asarray(sys.B, dtype=float)
        if sys.isdtime(strict=True):
            if dt is not None and sys.dt is not True and not np.isclose(float(sys.dt), dt):
                raise ValidationError(
                    f"dt={dt} disagrees with the discrete system's sampling time {sys.dt}"
                )
            sdt = None if sys.dt is True else float(sys.dt)
            return cls(A, B, dt=sdt if sdt is not None else dt)
        if dt is None:
            raise ValidationError(
                "sys is continuous-time: pass dt to discretize it by zero-order hold"
            )
        return cls.from_continuous(A, B, dt)


def _check_dt(dt: float | None, *, required: bool, name: str = "dt") -> float | None:
    if dt is None:
        if required:
            raise ValidationError(f"{name} is required (a positive sampling time)")
        return None
    try:
        val = float(dt)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} must be a positive number, got {dt!r}") from exc
    if not np.isfinite(val) or val <= 0:
        raise ValidationError(f"{name} must be a positive finite number, got {dt!r}")
    return val


# ----------------------------------------------------------------------------------------------
# NonlinearModel
# ----------------------------------------------------------------------------------------------


class NonlinearModel:
    r"""Nonlinear model, discrete :math:`x^+ = f(x,u) + E w` or continuous with RK4.

    For ``continuous=True`` the function is a vector field :math:`\dot x = f(x, u)`, and the
    discrete map :math:`F` integrates it over one sample ``dt`` with ``substeps`` classical RK4
    steps of length ``dt / substeps`` with ``u`` held constant (see :func:`rk4_step`). The
    disturbance enters additively after the map: :math:`x^+ = F(x, u) + E w`.

    Parameters
    ----------
    f : callable
        ``f(x, u)``. With ``vectorized=True`` (default) it must accept a batch ``x (k, nx)``,
        ``u (k, nu)`` and return ``(k, nx)``: write it with column access ``x[..., i]`` (or
        ``x[:, i]``) and :func:`numpy.stack` / :func:`numpy.empty_like`. With ``vectorized=False``
        it takes ``x (nx,)``, ``u (nu,)`` and returns ``(nx,)``; robmpc loops over batches.
    nx, nu : int
        State and input dimensions.
    dt : float, optional
        Sampling time; required for continuous models.
    continuous : bool
        Whether ``f`` is a continuous-time vector field (integrated by RK4).
    jacobian : callable or {"complex-step", "finite-difference"}, optional
        How the Jacobians of the discrete map are computed (:mod:`robmpc.derivatives`).

        - ``None`` or ``"complex-step"`` (default): complex step through the map, exact to
          rounding for analytic model code (see the Notes).
        - ``"finite-difference"``: central differences of the map, all stages and directions
          in one batched call, with steps :math:`\epsilon^{1/3} \max(|z_j|, s_j)` where
          :math:`s_j` is the typical magnitude of state or input ``j`` (the half-width of
          ``x_bounds`` / ``u_bounds`` or ``|x_test_j|``, whichever is larger; without bounds
          at least 1). Accurate to about :math:`10^{-10}` relative; works for any model code
          (``np.abs``, ``np.maximum``, branches, ``math.*``).
        - a callable ``jacobian(x, u) -> (A, B)``: the Jacobians of ``f`` (of the vector
          field for continuous models; they are propagated through RK4 by the chain rule).
          Same batching convention as ``f``: ``(k, nx, nx)``, ``(k, nx, nu)`` when
          vectorized.
    nw : int, optional
        Disturbance dimension; default ``nx`` (``E = I``) or ``E.shape[1]``.
    E : array_like (nx, nw), optional
        Disturbance matrix; default identity.
    vectorized : bool
        See ``f``.
    substeps : int
        RK4 steps per sample (continuous models).
    name : str, optional
        Used in messages and ``repr``.
    x_test, u_test : array_like, optional
        Point at which ``f`` is checked at construction (default zeros). Pick one inside the
        domain of ``f`` if zero is not (e.g. a temperature of 0 K).
    x_bounds, u_bounds : (array_like, array_like), optional
        Boxes ``(lower, upper)`` of the states and inputs the model is used on. The Jacobian
        check samples its points there, and their half-widths are the typical magnitudes
        that scale finite-difference steps.
    jacobian_check : bool
        Check the complex-step or user Jacobians against central differences at
        construction (default True; see the Notes).

    Notes
    -----
    **Jacobian check.** At construction the Jacobians of the discrete map (complex-step, or
    from ``jacobian=``) are compared with central differences at ``(x_test, u_test)`` and at
    a few points sampled in ``x_bounds`` x ``u_bounds`` (without bounds: within 10 % of
    ``max(|x_test|, 1)`` around the test point), in one batched evaluation, with a tolerance
    from the truncation and rounding error estimates of the differences
    (:func:`robmpc.derivatives.check_jacobians`). A disagreement raises
    :class:`~robmpc.exceptions.ModelError` that names the remedies. Sampled points where
    ``f`` is undefined (NaN, inf or an exception) are skipped.
    :meth:`check_jacobians` runs the same check at any points, e.g. in a state set.

    **Complex-step Jacobians need complex-safe model code.** ``f`` is called with complex arrays
    ``x + i h e_j`` (``h = 1e-20``). Use numpy ufuncs that accept complex input
    (``np.exp``, ``np.sin``, ``np.sqrt``, ``**``, arithmetic), not ``math.exp``; do not
    allocate real outputs (``np.zeros((k, nx))`` and assign into it), use ``np.empty_like(x)``
    or :func:`numpy.stack`; avoid non-analytic operations (``abs``, ``np.maximum``,
    comparisons, ``np.real``). A model that drops the imaginary part is detected (the output is
    real) and reported as :class:`~robmpc.exceptions.ModelError` when Jacobians are first
    asked for; one whose complex-step Jacobian is wrong (``w * np.abs(w)`` gets
    :math:`|w|` instead of :math:`2|w|`) is caught by the Jacobian check at construction.
    Either way, pass ``jacobian="finite-difference"`` or an analytic ``jacobian=``.

    Raises
    ------
    ModelError
        If ``f`` fails at the test point, returns the wrong shape, or NaN/inf, or if the
        Jacobian check fails.
    """

    is_linear = False

    def __init__(
        self,
        f: ModelFunction,
        nx: int,
        nu: int,
        dt: float | None = None,
        *,
        continuous: bool = False,
        jacobian: Callable[[Any, Any], tuple[Any, Any]] | str | None = None,
        nw: int | None = None,
        E: ArrayLike | None = None,
        vectorized: bool = True,
        substeps: int = 1,
        name: str | None = None,
        x_test: ArrayLike | None = None,
        u_test: ArrayLike | None = None,
        x_bounds: tuple[ArrayLike, ArrayLike] | None = None,
        u_bounds: tuple[ArrayLike, ArrayLike] | None = None,
        jacobian_check: bool = True,
    ) -> None:
        if not callable(f):
            raise ModelError(f"f must be callable, got {type(f).__name__}")
        self.nx: int = _check_dim("nx", nx)
        self.nu: int = _check_dim("nu", nu, allow_zero=True)
        self.continuous: bool = bool(continuous)
        self.dt: float | None = _check_dt(dt, required=self.continuous)
        if (
            not isinstance(substeps, (int, np.integer))
            or isinstance(substeps, bool)
            or substeps < 1
        ):
            raise ValidationError(f"substeps must be a positive integer, got {substeps!r}")
        self.substeps: int = int(substeps)
        if nw is not None:
            nw = _check_dim("nw", nw, allow_zero=True)
        self.E: FloatArray = _disturbance_matrix(E, self.nx, nw)
        self.E.setflags(write=False)
        self.nw: int = self.E.shape[1]
        self.f = f
        self._perturbations: dict[int, tuple[Any, Any]] = {}
        if isinstance(jacobian, str):
            if jacobian not in _JACOBIAN_METHODS:
                raise OptionError(
                    f"jacobian must be a callable, 'complex-step' or 'finite-difference', "
                    f"got {jacobian!r}"
                )
            self.jacobian_method: str = jacobian
            self.jacobian_function: Callable[[Any, Any], tuple[Any, Any]] | None = None
        elif jacobian is None:
            self.jacobian_method, self.jacobian_function = "complex-step", None
        elif callable(jacobian):
            self.jacobian_method, self.jacobian_function = "analytic", jacobian
        else:
            raise ModelError(
                f"jacobian must be callable, 'complex-step' or 'finite-difference', got "
                f"{type(jacobian).__name__}"
            )
        self.vectorized: bool = bool(vectorized)
        self.name: str = str(name or getattr(f, "__name__", "f"))
        x0 = np.zeros(self.nx) if x_test is None else as_vector("x_test", x_test, self.nx)
        u0 = np.zeros(self.nu) if u_test is None else as_vector("u_test", u_test, self.nu)
        self.x_test: FloatArray = x0
        self.u_test: FloatArray = u0
        self.x_bounds = _bounds("x_bounds", x_bounds, self.nx)
        self.u_bounds = _bounds("u_bounds", u_bounds, self.nu)
        # typical magnitudes of (x, u): they scale finite-difference steps
        typ = []
        for z0, bnd in ((x0, self.x_bounds), (u0, self.u_bounds)):
            base = np.ones_like(z0) if bnd is None else 0.5 * (bnd[1] - bnd[0])
            typ.append(np.maximum(np.abs(z0), base))
        self._typical: FloatArray = np.concatenate(typ)
        self._typical[self._typical <= 0.0] = 1.0
        self._validate(x0, u0)
        if jacobian_check:
            self._construction_check(x0, u0)

    def __repr__(self) -> str:
        kind = "continuous, RK4" if self.continuous else "discrete"
        return (
            f"NonlinearModel({self.name}, nx={self.nx}, nu={self.nu}, nw={self.nw}, "
            f"dt={self.dt}, {kind})"
        )

    # -- construction checks -------------------------------------------------------------------

    def _validate(self, x0: FloatArray, u0: FloatArray) -> None:
        X = np.stack([x0, x0])
        U = np.stack([u0, u0])
        out = self._call_f(X, U, what="at the test point")
        if not np.allclose(out[0], out[1], rtol=1e-12, atol=0.0, equal_nan=True):
            raise ModelError(
                f"{self.name}: f returned different rows for identical batch rows; "
                "with vectorized=True, f must map x (k, nx), u (k, nu) row by row"
            )
        if not np.all(np.isfinite(out)):
            raise ModelError(
                f"{self.name}: f(x_test, u_test) returned NaN or inf "
                f"({out[0]}); pass x_test/u_test inside the model's domain"
            )
        if self.jacobian_function is not None:
            A, B = self._call_jacobian(X, U)
            if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
                raise ModelError(f"{self.name}: jacobian(x_test, u_test) returned NaN or inf")

    def _check_points(self, x0: FloatArray, u0: FloatArray) -> tuple[FloatArray, FloatArray]:
        r"""``x_test`` and a few points sampled in the bounds (else around ``x_test``).

        The samples are the first points of the additive recurrence of Roberts (2018) in
        ``[0, 1)^(nx + nu)`` (a reproducible low-discrepancy set):
        :math:`r_i = \{(i + \tfrac12)\,\varphi_d^{-(1, \dots, d)}\}`, i = 0, 1, ..., with
        :math:`\varphi_d^{d+1} = \varphi_d + 1`.
        """
        d = self.nx + self.nu
        phi = 2.0
        for _ in range(30):  # fixed point of phi = (1 + phi)^(1/(d+1))
            phi = (1.0 + phi) ** (1.0 / (d + 1))
        alpha = phi ** -np.arange(1, d + 1)
        R = np.mod((np.arange(1, _CHECK_SAMPLES + 1)[:, None] - 0.5) * alpha, 1.0)
        cols = []
        for z0, bnd, r in (
            (x0, self.x_bounds, R[:, : self.nx]),
            (u0, self.u_bounds, R[:, self.nx :]),
        ):
            if bnd is None:
                half = _CHECK_RADIUS * np.maximum(np.abs(z0), 1.0)
                lo, hi = z0 - half, z0 + half
            else:
                lo, hi = bnd
            cols.append(np.vstack([z0, lo + (hi - lo) * r]))
        return cols[0], cols[1]

    def _safe_map(self, X: Any, U: Any) -> Any:
        """The discrete map, NaN where ``f`` fails (points outside the model's domain)."""
        with np.errstate(all="ignore"):
            try:
                return np.asarray(self._map(X, U), dtype=float)
            except ModelError:
                return np.full((X.shape[0], self.nx), np.nan)

    def _construction_check(self, x0: FloatArray, u0: FloatArray) -> None:
        """Jacobian check at ``x_test`` and sampled points (skipped for finite differences)."""
        if self.jacobian_method == "finite-difference":
            return
        X, U = self._check_points(x0, u0)
        try:
            with np.errstate(all="ignore"):
                _, A, B = self._values_and_jacobians(X, U)
        except ModelError:
            X, U = X[:1], U[:1]  # a sampled point outside the domain: check at x_test only
            try:
                _, A, B = self._values_and_jacobians(X, U)
            except ModelError:
                if self.jacobian_method == "analytic":
                    raise
                return  # complex step impossible: reported when Jacobians are asked for
        if self._check(X, U, A, B) == 0 and X.shape[0] > 1:
            self._check(X[:1], U[:1], A[:1], B[:1])

    def _check(self, X: FloatArray, U: FloatArray, A: FloatArray, B: FloatArray) -> int:
        if self.jacobian_method == "analytic":
            source = "user (jacobian=" + (", chain rule through RK4)" if self.continuous else ")")
            remedies = (
                "Check the jacobian= callable: it must return (df/dx, df/du) of f"
                + (" (of the vector field, not of the RK4 map)" if self.continuous else "")
                + " at the points it is given; or pass jacobian='finite-difference'"
            )
        else:
            source, remedies = "complex-step", REMEDIES
        return check_jacobians(
            self._safe_map,
            X,
            U,
            A,
            B,
            self._typical,
            source=source,
            name=self.name,
            remedies=remedies,
        )

    def check_jacobians(self, X: ArrayLike, U: ArrayLike) -> int:
        """Check the model's Jacobians against central differences at the points ``(X, U)``.

        The check of the construction (:func:`robmpc.derivatives.check_jacobians`) at any
        points, for example sampled in a state set. Points whose difference stencil leaves
        the domain of ``f`` (NaN, inf) are skipped. With ``jacobian="finite-difference"``
        there is nothing to check.

        Returns
        -------
        int
            The number of points checked.

        Raises
        ------
        ModelError
            If the Jacobians disagree with central differences beyond their error estimate.
        """
        Xa, Ua, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        if self.jacobian_method == "finite-difference":
            return 0
        with np.errstate(all="ignore"):
            _, A, B = self._values_and_jacobians(Xa, Ua)
        return self._check(Xa, Ua, A, B)

    def _call_f(self, X: Any, U: Any, what: str = "") -> Any:
        """Call ``f`` on a batch (real or complex) and check the output shape."""
        k = X.shape[0]
        try:
            if self.vectorized:
                out = self.f(X, U)
            else:
                out = (
                    np.stack([np.asarray(self.f(X[i], U[i])) for i in range(k)])
                    if k
                    else np.zeros((0, self.nx), dtype=X.dtype)
                )
        except ModelError:
            raise
        except Exception as exc:
            hint = ""
            if self.vectorized and not np.iscomplexobj(X):
                hint = (
                    " (with vectorized=True, f receives batches x (k, nx), u (k, nu); write "
                    "it with x[..., i] or pass vectorized=False)"
                )
            if np.iscomplexobj(X):
                hint = (
                    " (f was called with complex input for complex-step Jacobians: use "
                    "numpy functions such as np.exp instead of math.exp, or pass jacobian=)"
                )
            raise ModelError(
                f"{self.name}: f(x, u) raised {type(exc).__name__}: {exc} {what}{hint}"
            ) from exc
        out = np.asarray(out)
        if out.shape != (k, self.nx):
            if self.vectorized:
                raise ModelError(
                    f"{self.name}: f(x, u) with x of shape {X.shape} and u of shape {U.shape} "
                    f"returned shape {out.shape}, expected ({k}, {self.nx}) {what}; a vectorized "
                    "f must accept batches (use x[..., i]) or pass vectorized=False"
                )
            raise ModelError(
                f"{self.name}: f(x, u) with x of shape ({self.nx},) returned "
                f"shape {out.shape[1:]}, expected ({self.nx},) {what}"
            )
        if out.dtype.kind not in "biufc" and X.dtype.kind != "c":
            raise ModelError(f"{self.name}: f returned non-numeric dtype {out.dtype}")
        return out

    def _call_jacobian(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        k = X.shape[0]
        jac = self.jacobian_function
        assert jac is not None
        try:
            if self.vectorized:
                A, B = jac(X, U)
                A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
            else:
                pairs = [jac(X[i], U[i]) for i in range(k)]
                A = np.stack([np.asarray(p[0], dtype=float) for p in pairs])
                B = np.stack([np.asarray(p[1], dtype=float) for p in pairs])
        except Exception as exc:
            raise ModelError(
                f"{self.name}: jacobian(x, u) raised {type(exc).__name__}: {exc}"
            ) from exc
        if A.shape != (k, self.nx, self.nx) or B.shape != (k, self.nx, self.nu):
            raise ModelError(
                f"{self.name}: jacobian(x, u) returned shapes {A.shape[1:]} and "
                f"{B.shape[1:]} per point, expected ({self.nx}, {self.nx}) and "
                f"({self.nx}, {self.nu})"
            )
        return A, B

    # -- discrete map --------------------------------------------------------------------------

    def _map(self, X: Any, U: Any) -> Any:
        """Discrete map F on a batch (no disturbance); works on complex arrays too."""
        if not self.continuous:
            return self._call_f(X, U)
        assert self.dt is not None
        return rk4_step(self._call_f, X, U, self.dt / self.substeps, self.substeps)

    def step(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> FloatArray:
        """Next state ``F(x, u) + E w``; ``x (k, nx)``, ``u (k, nu)`` give ``(k, nx)``."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = np.asarray(self._map(X, U), dtype=float)
        if not np.isfinite(out).all():
            raise ModelError(f"{self.name}: the model returned NaN or inf")
        W = _disturbance(w, X.shape[0], self.nw)
        if W is not None:
            out = out + W @ self.E.T
        return _finish(out, single)

    def discrete_map(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """``F(x, u)`` without disturbance (same as ``step(x, u)``)."""
        return self.step(x, u)

    # -- derivatives ---------------------------------------------------------------------------

    def _values_and_jacobians(
        self, X: FloatArray, U: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        if self.jacobian_function is not None:
            return self._chain_rule(X, U)
        if self.jacobian_method == "finite-difference":
            return central_difference_jacobians(self._map, X, U, self._typical, self.name)
        return complex_step_jacobians(self._map, X, U, self._perturbations, self.name)

    def _chain_rule(
        self, X: FloatArray, U: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Values and Jacobians of F from the user Jacobian of f (chain rule through RK4)."""
        if not self.continuous:
            F = np.asarray(self._call_f(X, U), dtype=float)
            A, B = self._call_jacobian(X, U)
            return F, A, B
        assert self.dt is not None
        return rk4_chain_rule(
            self._call_f, self._call_jacobian, X, U, self.dt / self.substeps, self.substeps
        )

    def jacobians(self, X: ArrayLike, U: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Exact Jacobians of the discrete map at all stages in one batched evaluation.

        Parameters
        ----------
        X : array_like, shape (k, nx) (or (nx,))
        U : array_like, shape (k, nu) (or (nu,))

        Returns
        -------
        A : ndarray, shape (k, nx, nx)
            ``dF/dx (x_i, u_i)``.
        B : ndarray, shape (k, nx, nu)
            ``dF/du (x_i, u_i)``.
        """
        Xa, Ua, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        _, A, B = self._values_and_jacobians(Xa, Ua)
        return A, B

    def linearize_stages(
        self, X: ArrayLike, U: ArrayLike
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        r"""Affine models of all stages in one batched evaluation.

        Returns ``(A (k,nx,nx), B (k,nx,nu), c (k,nx))`` with
        :math:`F(x, u) \approx A_i x + B_i u + c_i` near :math:`(\bar x_i, \bar u_i)`, i.e.
        :math:`c_i = F(\bar x_i, \bar u_i) - A_i \bar x_i - B_i \bar u_i`. The values
        :math:`F(\bar x_i, \bar u_i)` come out of the complex-step evaluation for free.
        """
        Xa, Ua, _ = _pair(X, U, self.nx, self.nu, "X", "U")
        F, A, B = self._values_and_jacobians(Xa, Ua)
        c = F - np.einsum("kij,kj->ki", A, Xa) - np.einsum("kij,kj->ki", B, Ua)
        return A, B, c

    def affine_terms(self, X: ArrayLike, U: ArrayLike) -> FloatArray:
        """Per-stage offsets ``F(x_i, u_i) - A_i x_i - B_i u_i``, shape ``(k, nx)``."""
        return self.linearize_stages(X, U)[2]

    def linearize(self, x: ArrayLike, u: ArrayLike) -> LinearModel:
        r"""Affine model :math:`x^+ \approx A x + B u + c + E w` of the discrete map at (x, u).

        ``c = F(x, u) - A x - B u``, so the returned :class:`LinearModel` is exact at (x, u).
        """
        xv = as_vector("x", x, self.nx)
        uv = as_vector("u", u, self.nu)
        A, B, c = self.linearize_stages(xv[None], uv[None])
        return LinearModel(A[0], B[0], self.E, c[0], dt=self.dt)

    def lipschitz_estimate(
        self,
        x_bounds: tuple[ArrayLike, ArrayLike],
        u_bounds: tuple[ArrayLike, ArrayLike],
        *,
        n_samples: int = 1000,
        ord: float = 2,
        rng: np.random.Generator | None = None,
    ) -> float:
        r"""Sampled estimate of the Lipschitz constant of F in x over a box.

        Returns :math:`\max_i \|\partial F/\partial x(x_i, u_i)\|` over ``n_samples`` uniform
        samples of the box (plus its centre), in the induced norm ``ord`` (2, 1 or ``np.inf``).
        This is a *lower* estimate of the true constant :math:`\sup \|\partial F/\partial x\|`
        (sampling can miss the maximum): inflate it or use a certified bound where a guarantee
        is needed.
        """
        xl = as_vector("x_bounds[0]", x_bounds[0], self.nx)
        xu = as_vector("x_bounds[1]", x_bounds[1], self.nx)
        ul = as_vector("u_bounds[0]", u_bounds[0], self.nu)
        uu = as_vector("u_bounds[1]", u_bounds[1], self.nu)
        if np.any(xu < xl) or np.any(uu < ul):
            raise ValidationError("x_bounds/u_bounds: each lower bound must not exceed the upper")
        gen = rng if rng is not None else np.random.default_rng()
        X = np.vstack([0.5 * (xl + xu), xl + (xu - xl) * gen.random((n_samples, self.nx))])
        U = np.vstack([0.5 * (ul + uu), ul + (uu - ul) * gen.random((n_samples, self.nu))])
        A, _ = self.jacobians(X, U)
        return float(np.max(np.linalg.norm(A, ord=ord, axis=(1, 2))))


def _bounds(
    name: str, value: tuple[ArrayLike, ArrayLike] | None, n: int
) -> tuple[FloatArray, FloatArray] | None:
    """A box ``(lower, upper)`` with finite entries and ``lower <= upper``, or None."""
    if value is None:
        return None
    try:
        lo, hi = value
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} must be a pair (lower, upper) of length-{n} arrays") from exc
    lo_v = as_vector(f"{name}[0]", lo, n, allow_scalar=True)
    hi_v = as_vector(f"{name}[1]", hi, n, allow_scalar=True)
    if np.any(hi_v < lo_v):
        raise ValidationError(f"{name}: each lower bound must not exceed the upper bound")
    lo_v.setflags(write=False)
    hi_v.setflags(write=False)
    return lo_v, hi_v


def _check_dim(name: str, n: Any, allow_zero: bool = False) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise ValidationError(f"{name} must be an integer, got {n!r}")
    if n < (0 if allow_zero else 1):
        raise ValidationError(f"{name} must be {'>= 0' if allow_zero else '>= 1'}, got {n}")
    return int(n)


# ----------------------------------------------------------------------------------------------
# parameter-affine models
# ----------------------------------------------------------------------------------------------


class ParameterAffineModel:
    r"""Model affine in unknown parameters: :math:`x^+ = f_0(x,u) + G(x,u)\,\theta + E w`.

    For ``continuous=True`` the functions describe :math:`\dot x = f_0(x,u) + G(x,u)\theta`,
    and the discrete model used for estimation and prediction is the **forward Euler** step

    .. math::

        x^+ = \underbrace{x + dt\, f_0(x,u)}_{f_{0,d}(x,u)}
              + \underbrace{dt\, G(x,u)}_{G_d(x,u)}\,\theta + E w ,

    the only one-step scheme that keeps the discrete model affine in :math:`\theta`
    (RK4 would not). Its local error is :math:`O(dt^2)`; add it to the disturbance bound, or
    simulate the plant with :meth:`to_nonlinear` (RK4) and treat the mismatch as disturbance.

    Parameters
    ----------
    f0 : callable
        ``f0(x, u)`` -> ``(nx,)`` (or ``(k, nx)`` when vectorized), like
        :class:`NonlinearModel`'s ``f``.
    G : callable
        ``G(x, u)`` -> ``(nx, ntheta)`` (or ``(k, nx, ntheta)`` when vectorized).
    nx, nu, ntheta : int
    dt : float, optional
        Sampling time; required for continuous models.
    continuous : bool
    E : array_like (nx, nw), optional
        Disturbance matrix, default identity.
    theta_nominal : array_like (ntheta,), optional
        Nominal parameter value (default zeros).
    vectorized : bool
        Whether ``f0`` and ``G`` accept batches.
    name : str, optional
    x_test, u_test : array_like, optional
        Test point for the construction checks (default zeros).
    """

    def __init__(
        self,
        f0: ModelFunction,
        G: ModelFunction,
        nx: int,
        nu: int,
        ntheta: int,
        dt: float | None = None,
        *,
        continuous: bool = False,
        E: ArrayLike | None = None,
        theta_nominal: ArrayLike | None = None,
        vectorized: bool = True,
        name: str | None = None,
        x_test: ArrayLike | None = None,
        u_test: ArrayLike | None = None,
    ) -> None:
        if not callable(f0):
            raise ModelError(f"f0 must be callable, got {type(f0).__name__}")
        if not callable(G):
            raise ModelError(f"G must be callable, got {type(G).__name__}")
        self.nx: int = _check_dim("nx", nx)
        self.nu: int = _check_dim("nu", nu, allow_zero=True)
        self.ntheta: int = _check_dim("ntheta", ntheta)
        self.continuous: bool = bool(continuous)
        self.dt: float | None = _check_dt(dt, required=self.continuous)
        self.E: FloatArray = _disturbance_matrix(E, self.nx)
        self.E.setflags(write=False)
        self.nw: int = self.E.shape[1]
        self.theta_nominal: FloatArray = (
            np.zeros(self.ntheta)
            if theta_nominal is None
            else as_vector("theta_nominal", theta_nominal, self.ntheta)
        )
        self.f0 = f0
        self.G = G
        self.vectorized: bool = bool(vectorized)
        self.name: str = str(name or getattr(f0, "__name__", "f0"))
        x0 = np.zeros(self.nx) if x_test is None else as_vector("x_test", x_test, self.nx)
        u0 = np.zeros(self.nu) if u_test is None else as_vector("u_test", u_test, self.nu)
        self.x_test: FloatArray = x0
        self.u_test: FloatArray = u0
        Xt, Ut = np.stack([x0, x0]), np.stack([u0, u0])
        v0 = self._eval(f0, "f0", Xt, Ut, (self.nx,))
        g0 = self._eval(G, "G", Xt, Ut, (self.nx, self.ntheta))
        for nm, val in (("f0", v0), ("G", g0)):
            if not np.all(np.isfinite(val)):
                raise ModelError(
                    f"{self.name}: {nm}(x_test, u_test) returned NaN or inf; pass "
                    "x_test/u_test inside the model's domain"
                )

    def __repr__(self) -> str:
        return (
            f"ParameterAffineModel({self.name}, nx={self.nx}, nu={self.nu}, "
            f"ntheta={self.ntheta}, dt={self.dt}, continuous={self.continuous})"
        )

    def _eval(self, fun: ModelFunction, fname: str, X: Any, U: Any, shape: tuple[int, ...]) -> Any:
        k = X.shape[0]
        try:
            if self.vectorized:
                out = np.asarray(fun(X, U))
            else:
                out = np.stack([np.asarray(fun(X[i], U[i])) for i in range(k)])
        except Exception as exc:
            raise ModelError(
                f"{self.name}: {fname}(x, u) raised {type(exc).__name__}: {exc}"
            ) from exc
        if out.shape != (k, *shape):
            got = out.shape if self.vectorized else out.shape[1:]
            want = (k, *shape) if self.vectorized else shape
            raise ModelError(
                f"{self.name}: {fname}(x, u) returned shape {got}, expected {want}"
                + (
                    "; a vectorized function must accept batches x (k, nx)"
                    if self.vectorized
                    else ""
                )
            )
        return out

    def f0_discrete(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """Discrete-time drift :math:`f_{0,d}(x, u)` (``x + dt f0`` for continuous models)."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = np.asarray(self._eval(self.f0, "f0", X, U, (self.nx,)), dtype=float)
        if self.continuous:
            assert self.dt is not None
            out = X + self.dt * out
        return _finish(out, single)

    def regressor(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """Discrete-time regressor :math:`G_d(x, u)`, shape ``(nx, ntheta)`` or batched."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = np.asarray(self._eval(self.G, "G", X, U, (self.nx, self.ntheta)), dtype=float)
        if self.continuous:
            assert self.dt is not None
            out = self.dt * out
        return out[0] if single else out

    def step(
        self,
        x: ArrayLike,
        u: ArrayLike,
        theta: ArrayLike | None = None,
        w: ArrayLike | None = None,
    ) -> FloatArray:
        r"""Next state :math:`f_{0,d}(x,u) + G_d(x,u)\theta + E w` (theta default nominal)."""
        th = self.theta_nominal if theta is None else as_vector("theta", theta, self.ntheta)
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = self.f0_discrete(X, U) + self.regressor(X, U) @ th
        W = _disturbance(w, X.shape[0], self.nw)
        if W is not None:
            out = out + W @ self.E.T
        return _finish(out, single)

    def _vector_field(self, th: FloatArray) -> ModelFunction:
        f0, G = self.f0, self.G

        def f(x: Any, u: Any) -> Any:
            return np.asarray(f0(x, u)) + np.asarray(G(x, u)) @ th

        f.__name__ = f"{self.name}_theta"
        return f

    def to_nonlinear(
        self,
        theta: ArrayLike | None = None,
        *,
        substeps: int = 1,
        x_test: ArrayLike | None = None,
        u_test: ArrayLike | None = None,
        jacobian: str | None = None,
    ) -> NonlinearModel:
        r"""The model with fixed :math:`\theta` as a :class:`NonlinearModel`.

        Continuous models are integrated by RK4 (not Euler), so this is the model to simulate
        the plant with the true parameter. Complex-step Jacobians work if ``f0`` and ``G`` are
        complex-safe and analytic (checked at construction); otherwise pass
        ``jacobian="finite-difference"``. ``x_test`` / ``u_test`` default to this model's.
        """
        th = self.theta_nominal if theta is None else as_vector("theta", theta, self.ntheta)
        return NonlinearModel(
            self._vector_field(th),
            self.nx,
            self.nu,
            self.dt,
            continuous=self.continuous,
            E=self.E,
            vectorized=self.vectorized,
            substeps=substeps,
            name=f"{self.name}(theta)",
            x_test=self.x_test if x_test is None else x_test,
            u_test=self.u_test if u_test is None else u_test,
            jacobian=jacobian,
        )


class LinearParameterAffineModel:
    r"""Linear model with parameter-affine matrices.

    .. math::

        x^+ = A(\theta) x + B(\theta) u + E w,\qquad
        A(\theta) = A_0 + \sum_i \theta_i A_i,\quad B(\theta) = B_0 + \sum_i \theta_i B_i,

    equivalently :math:`x^+ = A_0 x + B_0 u + D(x, u)\,\theta + E w` with the regressor
    :math:`D(x, u) = [A_1 x + B_1 u, \dots, A_p x + B_p u]` of shape ``(nx, ntheta)``.

    Parameters
    ----------
    A0 : (nx, nx); B0 : (nx, nu)
    A_list : sequence of (nx, nx), length ntheta
    B_list : sequence of (nx, nu), length ntheta
    E : (nx, nw), optional, default identity
    dt : float, optional
    theta_nominal : (ntheta,), optional, default zeros
    """

    def __init__(
        self,
        A0: ArrayLike,
        B0: ArrayLike,
        A_list: Sequence[ArrayLike],
        B_list: Sequence[ArrayLike],
        E: ArrayLike | None = None,
        dt: float | None = None,
        theta_nominal: ArrayLike | None = None,
    ) -> None:
        self.A0: FloatArray = as_square("A0", A0)
        nx = self.A0.shape[0]
        self.B0: FloatArray = _column_matrix("B0", B0, nx)
        nu = self.B0.shape[1]
        if len(A_list) != len(B_list):
            raise DimensionError(
                f"A_list and B_list must have the same length (ntheta), got "
                f"{len(A_list)} and {len(B_list)}"
            )
        if len(A_list) == 0:
            raise DimensionError("A_list must contain at least one matrix (ntheta >= 1)")
        self.A_list: FloatArray = np.stack(
            [as_matrix(f"A_list[{i}]", Ai, (nx, nx)) for i, Ai in enumerate(A_list)]
        )
        self.B_list: FloatArray = np.stack(
            [as_matrix(f"B_list[{i}]", Bi, (nx, nu)) for i, Bi in enumerate(B_list)]
        )
        self.E: FloatArray = _disturbance_matrix(E, nx)
        self.dt: float | None = _check_dt(dt, required=False)
        self.nx, self.nu, self.nw = nx, nu, self.E.shape[1]
        self.ntheta: int = self.A_list.shape[0]
        self.theta_nominal: FloatArray = (
            np.zeros(self.ntheta)
            if theta_nominal is None
            else as_vector("theta_nominal", theta_nominal, self.ntheta)
        )
        for arr in (self.A0, self.B0, self.A_list, self.B_list, self.E):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return (
            f"LinearParameterAffineModel(nx={self.nx}, nu={self.nu}, ntheta={self.ntheta}, "
            f"nw={self.nw})"
        )

    def _theta(self, theta: ArrayLike | None) -> FloatArray:
        return self.theta_nominal if theta is None else as_vector("theta", theta, self.ntheta)

    def A_of(self, theta: ArrayLike | None = None) -> FloatArray:
        r""":math:`A(\theta) = A_0 + \sum_i \theta_i A_i` (theta default nominal)."""
        return self.A0 + np.tensordot(self._theta(theta), self.A_list, axes=1)

    def B_of(self, theta: ArrayLike | None = None) -> FloatArray:
        r""":math:`B(\theta) = B_0 + \sum_i \theta_i B_i` (theta default nominal)."""
        return self.B0 + np.tensordot(self._theta(theta), self.B_list, axes=1)

    def D(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """Regressor ``[A_i x + B_i u]_i``: ``(nx, ntheta)``, or ``(k, nx, ntheta)`` batched."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = np.einsum("pij,kj->kip", self.A_list, X) + np.einsum("pij,kj->kip", self.B_list, U)
        return out[0] if single else out

    regressor = D

    def f0_discrete(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """Parameter-free part ``A0 x + B0 u``."""
        X, U, single = _pair(x, u, self.nx, self.nu)
        return _finish(X @ self.A0.T + U @ self.B0.T, single)

    def model(self, theta: ArrayLike | None = None) -> LinearModel:
        r"""The :class:`LinearModel` :math:`(A(\theta), B(\theta), E)`."""
        return LinearModel(self.A_of(theta), self.B_of(theta), self.E, dt=self.dt)

    def step(
        self,
        x: ArrayLike,
        u: ArrayLike,
        theta: ArrayLike | None = None,
        w: ArrayLike | None = None,
    ) -> FloatArray:
        r"""Next state :math:`A(\theta) x + B(\theta) u + E w`."""
        th = self._theta(theta)
        X, U, single = _pair(x, u, self.nx, self.nu)
        out = X @ self.A_of(th).T + U @ self.B_of(th).T
        W = _disturbance(w, X.shape[0], self.nw)
        if W is not None:
            out = out + W @ self.E.T
        return _finish(out, single)
