r"""Nonlinear models :math:`x^+ = F(x, u) + E w` (:class:`NonlinearModel`).

``F`` is the user's discrete map or ``substeps`` RK4 steps of a continuous ``f``
(:func:`robmpc.models.rk4_step`); Jacobians are exact to rounding error (user Jacobian through
the chain rule, or complex step), or central differences (:mod:`robmpc.models`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_vector
from robmpc.derivatives import (
    REMEDIES,
    central_difference_jacobians,
    check_jacobians,
    complex_step_jacobians,
    rk4_chain_rule,
)
from robmpc.exceptions import ModelError, OptionError, ValidationError
from robmpc.models.common import (
    FloatArray,
    ModelFunction,
    _bounds,
    _check_dim,
    _check_dt,
    _disturbance,
    _disturbance_matrix,
    _finish,
    _pair,
)
from robmpc.models.integrators import rk4_step
from robmpc.models.linear import LinearModel

_JACOBIAN_METHODS = ("complex-step", "finite-difference")


_CHECK_SAMPLES = 4  # points sampled around x_test (or in the bounds) by the Jacobian check


_CHECK_RADIUS = 0.1  # half-width of that neighbourhood, relative to max(|x_test|, 1)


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
        self._evaluations = 0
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
        self._evaluations = 0  # the construction's own checks are not counted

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

    @classmethod
    def from_casadi(cls, f: Any, **options: Any) -> NonlinearModel:
        """A model from a CasADi Function or expression, with AD Jacobians and compiled code.

        See :func:`robmpc.models.casadi.from_casadi` for the arguments (``x``, ``u``, ``dt``,
        ``continuous``, ``substeps``, ``E``, ``compile``, ...). Needs the optional
        dependency casadi (``pip install robmpc[casadi]``).

        Returns
        -------
        robmpc.models.casadi.CasadiModel
            A subclass of :class:`NonlinearModel`: every nonlinear controller accepts it.
        """
        # optional dependency: casadi is imported only when a CasADi model is asked for
        from robmpc.models.casadi import from_casadi

        return from_casadi(f, **options)

    # -- discrete map --------------------------------------------------------------------------

    @property
    def evaluations(self) -> int:
        """Number of batched evaluations of the discrete map ``F`` since construction.

        Every evaluation of ``F`` on a batch of points counts once, whatever the batch size
        and whether derivatives come with it: a :meth:`step` or :meth:`discrete_map`; a
        complex-step or finite-difference batch of :meth:`jacobians` or
        :meth:`linearize_stages` (all ``k (nx + nu)`` perturbed points go through ``F`` in one
        call); a chain-rule batch through a user ``jacobian=``. :meth:`check_jacobians` counts
        two (the Jacobians and the difference stencil; none for ``"finite-difference"``). One
        evaluation of a continuous model runs ``f`` ``4 substeps`` times (and ``f`` runs once
        per point with ``vectorized=False``). The test evaluation and Jacobian check of the
        construction are not counted: a new model reads 0.

        Read-only; take the difference of two readings to count the evaluations of a piece
        of code, for example one controller step. The cost is one integer increment per
        evaluation. :class:`robmpc.models.casadi.CasadiModel` counts each mapped CasADi
        call (values, or values with Jacobians) once in the same way.
        """
        return self._evaluations

    def _map(self, X: Any, U: Any) -> Any:
        """Discrete map F on a batch (no disturbance); works on complex arrays too."""
        self._evaluations += 1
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
        self._evaluations += 1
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
