r"""Models affine in unknown parameters :math:`\theta`.

:class:`ParameterAffineModel`: :math:`x^+ = f_0(x,u) + G(x,u)\,\theta + E w`;
:class:`LinearParameterAffineModel`: :math:`A(\theta), B(\theta)` affine in :math:`\theta`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_matrix, as_square, as_vector
from robmpc.exceptions import DimensionError, ModelError
from robmpc.models.common import (
    FloatArray,
    ModelFunction,
    _check_dim,
    _check_dt,
    _column_matrix,
    _disturbance,
    _disturbance_matrix,
    _finish,
    _pair,
)
from robmpc.models.linear import LinearModel
from robmpc.models.nonlinear import NonlinearModel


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

    @classmethod
    def from_casadi(cls, f0: Any, G: Any, **options: Any) -> ParameterAffineModel:
        """A parameter-affine model from CasADi expressions or Functions ``f0`` and ``G``.

        See :func:`robmpc.models.casadi_parameter_affine.parameter_affine_from_casadi` for the
        arguments. Needs the optional dependency casadi (``pip install robmpc[casadi]``).
        """
        # optional dependency: casadi is imported only when a CasADi model is asked for
        from robmpc.models.casadi_parameter_affine import parameter_affine_from_casadi

        return parameter_affine_from_casadi(f0, G, **options)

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
