r"""Parameter-affine models from CasADi: :math:`x^+ = f_0(x,u) + G(x,u)\,\theta + E w`.

:func:`parameter_affine_from_casadi` builds a :class:`CasadiParameterAffineModel`, a
:class:`robmpc.ParameterAffineModel` whose ``f0`` and ``G`` are CasADi expressions. As for
:class:`robmpc.ParameterAffineModel`, a continuous model :math:`\dot x = f_0 + G\theta` is
discretized by forward Euler for estimation and prediction,

.. math::

    x^+ = x + dt\, f_0(x, u) + dt\, G(x, u)\,\theta + E w ,

the only one-step scheme that keeps the model affine in :math:`\theta`.

``f0`` and ``G`` are exposed as numpy-style callables (:class:`robmpc.models.casadi_graph.
SXGraphFunction`, the SX graph replayed with numpy operations), so every consumer of a
:class:`~robmpc.ParameterAffineModel` works unchanged, including complex-step Jacobians
(analytic operations only) and interval certificates. Two constructors give the fast
:class:`~robmpc.models.casadi.CasadiModel` path (AD Jacobians, compiled, buffer calls):

* :meth:`CasadiParameterAffineModel.to_nonlinear`: the plant with a fixed :math:`\theta`
  (RK4 for continuous models);
* :meth:`CasadiParameterAffineModel.augmented_model`: the discrete map with the parameter as
  extra inputs, :math:`(x, [u; \theta]) \mapsto f_{0,d}(x,u) + G_d(x,u)\theta`, the model the
  adaptive successive-linearization controller linearizes.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

try:  # the optional dependency robmpc[casadi] (the functions say how to install it)
    import casadi  # noqa: F401
except ImportError:  # pragma: no cover - depends on the environment
    pass

from robmpc._validation import as_vector
from robmpc.exceptions import DimensionError, ValidationError
from robmpc.models.casadi import CasadiModel, from_casadi
from robmpc.models.casadi_graph import SXGraphFunction, import_casadi
from robmpc.models.parameter_affine import ParameterAffineModel

__all__ = ["CasadiParameterAffineModel", "parameter_affine_from_casadi"]


class CasadiParameterAffineModel(ParameterAffineModel):
    r"""A :class:`robmpc.ParameterAffineModel` with CasADi ``f0`` and ``G``.

    Built by :func:`parameter_affine_from_casadi` (see the module docstring).

    Attributes
    ----------
    f0_function, G_function : casadi.Function
        ``(x, u) -> f0`` (``nx``) and ``(x, u) -> G`` (``nx x ntheta``, dense), SX.
    f0, G : SXGraphFunction
        The same functions as numpy-style callables (batched like ``ParameterAffineModel``).
    """

    def __init__(
        self,
        f0_function: Any,
        G_function: Any,
        *,
        dt: float | None,
        continuous: bool,
        E: ArrayLike | None,
        theta_nominal: ArrayLike | None,
        name: str,
        x_test: ArrayLike | None,
        u_test: ArrayLike | None,
        compile: bool | None,
        cache_dir: str | os.PathLike[str] | None,
    ) -> None:
        self.f0_function = f0_function
        self.G_function = G_function
        self._compile = compile
        self._cache_dir = cache_dir
        nx, nu = int(f0_function.nnz_in(0)), int(f0_function.nnz_in(1))
        super().__init__(
            SXGraphFunction(f0_function, f"{name}_f0"),
            SXGraphFunction(G_function, f"{name}_G"),
            nx,
            nu,
            int(G_function.size2_out(0)),
            dt,
            continuous=continuous,
            E=E,
            theta_nominal=theta_nominal,
            name=name,
            x_test=x_test,
            u_test=u_test,
        )

    def _symbols(self) -> tuple[Any, Any, Any, Any, Any]:
        ca = import_casadi()
        x = ca.SX.sym("x", self.nx)
        u = ca.SX.sym("u", self.nu)
        th = ca.SX.sym("theta", self.ntheta)
        return ca, x, u, th, self.f0_function(x, u) + ca.mtimes(self.G_function(x, u), th)

    def to_nonlinear(
        self,
        theta: ArrayLike | None = None,
        *,
        substeps: int = 1,
        x_test: ArrayLike | None = None,
        u_test: ArrayLike | None = None,
        jacobian: str | None = None,
    ) -> CasadiModel:
        r"""The model with fixed :math:`\theta` as a :class:`~robmpc.models.casadi.CasadiModel`.

        Continuous models are integrated by RK4 (not Euler), as
        :meth:`robmpc.ParameterAffineModel.to_nonlinear`. ``jacobian`` is accepted for the
        parent's signature and must be None (the Jacobians come from AD).
        """
        if jacobian is not None:
            raise ValidationError("jacobian: a CasADi model has AD Jacobians; pass None")
        th = self.theta_nominal if theta is None else as_vector("theta", theta, self.ntheta)
        ca, x, u, tsym, rhs = self._symbols()
        expr = ca.substitute(rhs, tsym, ca.DM(th))
        return from_casadi(
            expr,
            x=x,
            u=u,
            dt=self.dt,
            continuous=self.continuous,
            substeps=substeps,
            E=self.E,
            name=f"{self.name}_theta",
            x_test=self.x_test if x_test is None else x_test,
            u_test=self.u_test if u_test is None else u_test,
            compile=self._compile,
            cache_dir=self._cache_dir,
        )

    def augmented_model(
        self, x_test: ArrayLike | None = None, u_test: ArrayLike | None = None
    ) -> CasadiModel:
        r"""The discrete map with :math:`\theta` as inputs: a ``(nx, nu + ntheta)`` model.

        :math:`(x, v) \mapsto f_{0,d}(x, u) + G_d(x, u)\theta` with :math:`v = [u; \theta]`
        (Euler for continuous models, as this model's ``step``), with AD Jacobians with
        respect to :math:`x` and :math:`v`.
        """
        ca, x, u, th, rhs = self._symbols()
        v = ca.vertcat(u, th)
        F = x + self.dt * rhs if self.continuous else rhs
        ut = None
        if u_test is not None:
            ut = as_vector("u_test", u_test, self.nu + self.ntheta)
        return from_casadi(
            F,
            x=x,
            u=v,
            dt=self.dt,
            E=self.E,
            name=f"{self.name}_aug",
            x_test=self.x_test if x_test is None else x_test,
            u_test=np.concatenate([self.u_test, self.theta_nominal]) if ut is None else ut,
            compile=self._compile,
            cache_dir=self._cache_dir,
        )


def _function(ca: Any, expr: Any, x: Any, u: Any, what: str, name: str) -> Any:
    if isinstance(expr, ca.Function):
        if expr.n_in() != 2 or expr.n_out() != 1:
            raise ValidationError(
                f"{what}: a casadi.Function (x, u) -> {what} must have 2 inputs and 1 output, "
                f"got {expr.n_in()} and {expr.n_out()}"
            )
        fun = expr
    elif isinstance(expr, (ca.SX, ca.MX)):
        if x is None or u is None:
            raise ValidationError(f"{what}: an SX/MX expression needs its symbols: pass x= and u=")
        fun = ca.Function(f"{name}_{what}", [x, u], [ca.densify(expr)], ["x", "u"], [what])
    else:
        raise ValidationError(
            f"{what} must be a casadi.Function or an SX/MX expression, got {type(expr).__name__}"
        )
    if not fun.is_a("SXFunction"):
        try:
            fun = fun.expand()
        except RuntimeError as exc:
            raise ValidationError(
                f"{what}: the function must expand to SX (no external calls)"
            ) from exc
    return fun


def parameter_affine_from_casadi(
    f0: Any,
    G: Any,
    *,
    x: Any = None,
    u: Any = None,
    dt: float | None = None,
    continuous: bool = False,
    E: ArrayLike | None = None,
    theta_nominal: ArrayLike | None = None,
    name: str | None = None,
    x_test: ArrayLike | None = None,
    u_test: ArrayLike | None = None,
    compile: bool | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
) -> CasadiParameterAffineModel:
    r"""A :class:`CasadiParameterAffineModel` :math:`x^+ = f_0 + G\theta + E w` from CasADi.

    Parameters
    ----------
    f0 : casadi.Function or casadi.SX or casadi.MX
        ``(x, u) -> f0`` of size ``nx`` (or an expression of the symbols ``x``, ``u``).
    G : casadi.Function or casadi.SX or casadi.MX
        ``(x, u) -> G`` of shape ``(nx, ntheta)``.
    x, u : casadi symbols, optional
        Required with expressions.
    dt, continuous, E, theta_nominal, name, x_test, u_test
        As :class:`robmpc.ParameterAffineModel`.
    compile, cache_dir
        As :func:`robmpc.models.casadi.from_casadi`, for the models of :meth:`~Casadi
        ParameterAffineModel.to_nonlinear` and :meth:`~CasadiParameterAffineModel.
        augmented_model`.

    Raises
    ------
    ValidationError
        Wrong argument types, functions with the wrong number of inputs or outputs.
    DimensionError
        ``f0`` of another size than ``x``, ``G`` with another number of rows, or ``f0`` and
        ``G`` with different inputs.
    """
    ca = import_casadi()
    base = str(name) if name is not None else "parameter_affine"
    safe = "".join(ch if ch.isalnum() or ch == "_" else "_" for ch in base)
    f0f = _function(ca, f0, x, u, "f0", safe)
    Gf = _function(ca, G, x, u, "G", safe)
    nx, nu = int(f0f.nnz_in(0)), int(f0f.nnz_in(1))
    if (int(Gf.nnz_in(0)), int(Gf.nnz_in(1))) != (nx, nu):
        raise DimensionError(
            f"G: its inputs have sizes ({Gf.nnz_in(0)}, {Gf.nnz_in(1)}), those of f0 ({nx}, {nu})"
        )
    if int(f0f.numel_out(0)) != nx or f0f.size2_out(0) != 1:
        raise DimensionError(f"f0: the output must be a column of size nx={nx}")
    if int(Gf.size1_out(0)) != nx:
        raise DimensionError(f"G: the output must have nx={nx} rows, got {Gf.size1_out(0)}")
    return CasadiParameterAffineModel(
        f0f,
        Gf,
        dt=dt,
        continuous=bool(continuous),
        E=E,
        theta_nominal=theta_nominal,
        name=safe,
        x_test=x_test,
        u_test=u_test,
        compile=compile,
        cache_dir=cache_dir,
    )
