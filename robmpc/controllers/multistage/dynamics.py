r"""The dynamics of the edges of a scenario tree, for each model kind (docs/theory.md §8.2-8.3).

The edge into node :math:`n` (parent :math:`p`, realization :math:`r`) carries

.. math:: x_n = F(x_p, u_p; \theta_r) + E w_r ,

with :math:`F` one of

- ``"linear"`` (:class:`robmpc.LinearModel`): :math:`A x + B u + c`;
- ``"linear_parameter"`` (:class:`robmpc.LinearParameterAffineModel`):
  :math:`A(\theta) x + B(\theta) u`;
- ``"parameter_affine"`` (:class:`robmpc.ParameterAffineModel`):
  :math:`f_{0,d}(x, u) + G_d(x, u)\theta` (forward Euler for continuous models, the model's
  own discretization);
- ``"nonlinear"`` (:class:`robmpc.NonlinearModel`): its discrete map, no parameters.

The first two are affine: their edge matrices are constant and the tree QP is built once.
The last two are linearized at the iterate: :meth:`EdgeDynamics.linearize` returns
:math:`A_n, B_n` and :math:`c_n = F(\bar x_p, \bar u_p) + E w_r - A_n \bar x_p - B_n \bar u_p`
for all edges in one batch. Jacobians of a parameter-affine model are complex-step
derivatives of :math:`f_{0,d} + G_d\theta` when that agrees with central differences at the
model's test point (checked at construction), else central differences.

Public names: :class:`EdgeDynamics`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.controllers.multistage.tree import ScenarioTree
from robmpc.exceptions import ModelError

__all__ = ["EdgeDynamics"]

FloatArray = NDArray[np.float64]
_H_CS = 1e-20


def dynamics_kind(ocp: Any) -> str:
    """``"linear"``, ``"linear_parameter"``, ``"parameter_affine"`` or ``"nonlinear"``."""
    if ocp.kind == "linear":
        return "linear"
    if ocp.kind == "parameter_affine":
        return "linear_parameter" if hasattr(ocp.model, "A0") else "parameter_affine"
    return "nonlinear"


class EdgeDynamics:
    """Edge maps of a tree for one prediction model (module docstring).

    Parameters
    ----------
    ocp : robmpc.OCP
    tree : ScenarioTree
    """

    def __init__(self, ocp: Any, tree: ScenarioTree) -> None:
        self.kind = dynamics_kind(ocp)
        self.model = ocp.model
        self.nx, self.nu = ocp.nx, ocp.nu
        self.tree = tree
        real = np.asarray(tree.realization[1:])
        self.theta_e = np.asarray(tree.theta[real])  # (E, ntheta)
        E = getattr(self.model, "E", None)
        nw = tree.w.shape[1]
        self.Ew = (
            np.zeros((real.size, self.nx))
            if nw == 0 or E is None
            else np.asarray(tree.w[real]) @ np.asarray(E, dtype=float).T
        )
        self.linear = self.kind in ("linear", "linear_parameter")
        self._complex_ok = True
        if self.kind == "linear":
            self._A, self._B, self._c = ocp.A, ocp.B, ocp.c
        elif self.kind == "parameter_affine":
            m = self.model
            self._complex_ok = self._check_complex_step(m.x_test, m.u_test)

    # -- the maps -----------------------------------------------------------------------------
    def _raw(self, X: Any, U: Any, theta: FloatArray) -> Any:
        """``f_{0,d}(X, U) + G_d(X, U) theta`` on a batch (complex input allowed)."""
        m = self.model
        if m.vectorized:
            f = np.asarray(m.f0(X, U))
            G = np.asarray(m.G(X, U))
        else:
            f = np.stack([np.asarray(m.f0(X[i], U[i])) for i in range(X.shape[0])])
            G = np.stack([np.asarray(m.G(X[i], U[i])) for i in range(X.shape[0])])
        out = f + np.einsum("kij,kj->ki", G, theta)
        if m.continuous:
            out = X + m.dt * out
        return out

    def values(self, Xp: FloatArray, Up: FloatArray) -> FloatArray:
        """``F(x_p, u_p; theta_r) + E w_r`` of every edge, ``(E, nx)``."""
        if self.kind == "linear":
            F = Xp @ self._A.T + Up @ self._B.T + self._c
        elif self.kind == "linear_parameter":
            A, B = self.constant_matrices()
            F = np.einsum("kij,kj->ki", A, Xp) + np.einsum("kij,kj->ki", B, Up)
        elif self.kind == "parameter_affine":
            F = np.asarray(self._raw(Xp, Up, self.theta_e), dtype=float)
        else:
            F = np.asarray(self.model.step(Xp, Up), dtype=float)
        F = F + self.Ew
        if not np.all(np.isfinite(F)):
            raise ModelError(f"{type(self.model).__name__}: the model returned NaN or inf")
        return F

    def constant_matrices(self) -> tuple[FloatArray, FloatArray]:
        """Edge matrices ``A (E, nx, nx)``, ``B (E, nx, nu)`` of an affine model."""
        k = self.theta_e.shape[0]
        if self.kind == "linear":
            return (
                np.broadcast_to(self._A, (k, self.nx, self.nx)),
                np.broadcast_to(self._B, (k, self.nx, self.nu)),
            )
        m = self.model
        A = m.A0[None] + np.einsum("kp,pij->kij", self.theta_e, m.A_list)
        B = m.B0[None] + np.einsum("kp,pij->kij", self.theta_e, m.B_list)
        return A, B

    def constant_offsets(self) -> FloatArray:
        """Edge offsets ``c (E, nx)`` of an affine model."""
        c = self.Ew.copy()
        if self.kind == "linear":
            c += self._c
        return c

    def linearize(
        self, Xp: FloatArray, Up: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(A, B, c, F)`` of every edge at the parents' ``(Xp, Up)``."""
        if self.linear:
            A, B = self.constant_matrices()
            c = self.constant_offsets()
            F = np.einsum("kij,kj->ki", A, Xp) + np.einsum("kij,kj->ki", B, Up) + c
            return A, B, c, F
        if self.kind == "nonlinear":
            A, B, c0 = self.model.linearize_stages(Xp, Up)
            A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
            c = np.asarray(c0, dtype=float) + self.Ew
            F = np.einsum("kij,kj->ki", A, Xp) + np.einsum("kij,kj->ki", B, Up) + c
        else:
            F0, A, B = self._jacobians(Xp, Up, self.theta_e)
            F = F0 + self.Ew
            c = F - np.einsum("kij,kj->ki", A, Xp) - np.einsum("kij,kj->ki", B, Up)
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B)) and np.all(np.isfinite(F))):
            raise ModelError(f"{type(self.model).__name__}: NaN or inf in the linearization")
        return A, B, c, F

    def _jacobians(
        self, X: FloatArray, U: FloatArray, theta: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Values and Jacobians of ``f_{0,d} + G_d theta`` on a batch."""
        k, nx, nu = X.shape[0], self.nx, self.nu
        nz = nx + nu
        Z = np.hstack([X, U])
        if self._complex_ok:
            Zc = np.repeat(Z[None].astype(complex), nz, axis=0)  # (nz, k, nz)
            Zc[np.arange(nz), :, np.arange(nz)] += 1j * _H_CS
            Zc = Zc.reshape(nz * k, nz)
            out = self._raw(Zc[:, :nx], Zc[:, nx:], np.tile(theta, (nz, 1)))
            out = np.asarray(out).reshape(nz, k, nx)
            F = np.asarray(out[0].real, dtype=float)
            J = np.moveaxis(out.imag / _H_CS, 0, 2)  # (k, nx, nz)
        else:
            F = np.asarray(self._raw(X, U, theta), dtype=float)
            J = np.empty((k, nx, nz))
            for j in range(nz):
                h = 1e-6 * (1.0 + np.abs(Z[:, j]))
                Zp, Zm = Z.copy(), Z.copy()
                Zp[:, j] += h
                Zm[:, j] -= h
                fp = self._raw(Zp[:, :nx], Zp[:, nx:], theta)
                fm = self._raw(Zm[:, :nx], Zm[:, nx:], theta)
                J[:, :, j] = (np.asarray(fp) - np.asarray(fm)) / (2.0 * h[:, None])
        return F, np.ascontiguousarray(J[:, :, :nx]), np.ascontiguousarray(J[:, :, nx:])

    def _check_complex_step(self, x: FloatArray, u: FloatArray) -> bool:
        th = np.asarray(self.model.theta_nominal, dtype=float)[None]
        X, U = np.asarray(x, float)[None], np.asarray(u, float)[None]
        try:
            _, A, B = self._jacobians(X, U, th)
        except Exception:  # any failure of complex arithmetic in user code
            return False
        self._complex_ok = False
        _, Af, Bf = self._jacobians(X, U, th)
        self._complex_ok = True
        ok = np.allclose(A, Af, rtol=1e-4, atol=1e-6) and np.allclose(B, Bf, rtol=1e-4, atol=1e-6)
        return bool(ok)

    # -- the nominal model (terminal law, fallback) -------------------------------------------
    def nominal_step(self, x: FloatArray, u: FloatArray) -> FloatArray:
        """The nominal successor (``theta_nominal``, ``w = 0``) of one state."""
        m = self.model
        if self.kind == "linear":
            return np.asarray(self._A @ x + self._B @ u + self._c, dtype=float)
        if self.kind == "nonlinear":
            return np.asarray(m.step(x, u), dtype=float)
        th = np.asarray(m.theta_nominal, dtype=float)
        if self.kind == "linear_parameter":
            return np.asarray(m.A_of(th) @ x + m.B_of(th) @ u, dtype=float)
        return np.asarray(self._raw(x[None], u[None], th[None])[0].real, dtype=float)

    def nominal_jacobians(self, x: FloatArray, u: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Jacobians of the nominal map at ``(x, u)``."""
        m = self.model
        if self.kind == "linear":
            return np.asarray(self._A), np.asarray(self._B)
        if self.kind == "linear_parameter":
            return m.A_of(), m.B_of()
        if self.kind == "nonlinear":
            A, B, _ = m.linearize_stages(x[None], u[None])
            return np.asarray(A[0]), np.asarray(B[0])
        th = np.asarray(m.theta_nominal, dtype=float)[None]
        _, A, B = self._jacobians(x[None], u[None], th)
        return A[0], B[0]
