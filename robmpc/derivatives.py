r"""Jacobians of discrete-time maps: complex step, central differences, and their check.

Every function here works on a batched map ``F(X, U) -> (k, nx)`` (``X (k, nx)``,
``U (k, nu)``), the discrete map of a :class:`robmpc.NonlinearModel`, and evaluates all the
perturbed points of a batch of ``k`` stages in **one** call of ``F``.

**Complex step** (Squire & Trapp, *SIAM Review* 40(1), 1998; Martins, Sturdza & Alonso,
*ACM TOMS* 29(3), 2003). For ``F`` analytic in ``z = (x, u)``,

.. math::

    \frac{\partial F}{\partial z_j}(z) = \frac{\operatorname{Im} F(z + i h e_j)}{h} + O(h^2),
    \qquad h = 10^{-20},

with no subtractive cancellation: exact to rounding. It is silently **wrong** for model code
that is not analytic: ``np.abs`` returns :math:`|x + ih| = \sqrt{x^2 + h^2}` (no imaginary
part), so ``w * np.abs(w)`` gets the derivative :math:`|w|` instead of :math:`2|w|`.

**Central differences** (Gill, Murray & Wright, *Practical Optimization*, 1981, sec. 8.6;
Dennis & Schnabel, *Numerical Methods for Unconstrained Optimization*, 1983, sec. 5.4),

.. math::

    D_j(h) = \frac{F(z + h e_j) - F(z - h e_j)}{2h}
           = \frac{\partial F}{\partial z_j} + \frac{h^2}{6} F'''_j + O(h^4)
             \ \pm\ \frac{\eta}{h},

with :math:`\eta` the rounding noise of one evaluation of ``F``. The step
:math:`h_j = \epsilon^{1/3} \max(|z_j|, s_j)` (:math:`\epsilon` the machine epsilon, :math:`s_j`
the typical magnitude of :math:`z_j`) balances the two error terms, so the derivative is
accurate to about :math:`\epsilon^{2/3} \approx 4\cdot 10^{-11}` relative to the scale of ``F``.

**The check** (:func:`check_jacobians`) compares Jacobians from any source against the
Richardson extrapolation :math:`R_j = D_j(h) + (D_j(h) - D_j(2h))/3` (error :math:`O(h^4)`)
with the tolerance

.. math::

    \tau = \kappa \left(|D_j(h) - D_j(2h)| + \frac{2\eta}{h}\right),\qquad \kappa = 10,

where :math:`|D_j(h) - D_j(2h)| \approx \tfrac{h^2}{2}|F'''_j|` estimates the truncation error
(three times that of :math:`D_j(h)`, far more than that of :math:`R_j`) and
:math:`\eta_i = 8\epsilon\,(\max |F_i| + \sum_l |\partial F_i/\partial z_l| \max(|z_l|,
s_l))` (the maximum over the stencil, and the condition number of evaluating :math:`F_i` at
inputs of typical size: the effect of rounding them, which also covers intermediate terms of
that size that cancel in :math:`F_i`, as at an equilibrium) bounds the rounding noise. A
Jacobian within :math:`\tau` of :math:`R_j` passes. At a kink of a piecewise-smooth ``F``
(for example ``np.maximum(x, 0)`` at 0) the one-sided extrapolations
:math:`R^\pm_j = 2 D^\pm_j(h) - D^\pm_j(2h)` differ; every value between them (a Clarke
generalized derivative) passes too.

Public names
------------
:func:`complex_step_jacobians`
    Values and Jacobians ``(F, A, B)`` of a batch by the complex step (one call of ``F``).
:func:`central_difference_jacobians`
    Values and Jacobians ``(F, A, B)`` by central differences (one call of ``F``).
:func:`finite_difference_steps`
    The central-difference steps :math:`h_{ij} = \epsilon^{1/3} \max(|z_{ij}|, s_j)`, exactly
    representable.
:func:`check_jacobians`
    Checks Jacobians from any source against the Richardson reference above; raises
    :class:`robmpc.exceptions.ModelError` naming the point and entry that disagree.
:func:`rk4_chain_rule`
    Values and exact Jacobians of ``substeps`` RK4 steps, from the vector field's Jacobians
    by the chain rule through the RK4 stages.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.exceptions import ModelError

__all__ = [
    "central_difference_jacobians",
    "check_jacobians",
    "complex_step_jacobians",
    "finite_difference_steps",
    "rk4_chain_rule",
]

FloatArray = NDArray[np.float64]
BatchMap = Callable[[Any, Any], Any]

COMPLEX_STEP = 1e-20
_EPS = float(np.finfo(float).eps)
_CBRT_EPS = _EPS ** (1.0 / 3.0)
_SAFETY = 10.0  # kappa of the module docstring
_NOISE = 8.0  # eta = _NOISE * eps * (max |F| + condition)
_ComplexWarning: type[Warning] = getattr(
    getattr(np, "exceptions", np), "ComplexWarning", RuntimeWarning
)

REMEDIES = (
    "Remedies: pass jacobian='finite-difference' (central differences, no complex "
    "arithmetic); pass an analytic jacobian= callable; or write f without non-analytic "
    "operations (np.abs, np.sign, np.maximum/np.minimum, comparisons, branches), for "
    "example w * np.abs(w) as w * np.sqrt(w**2 + d**2) with a small d"
)


def complex_step_jacobians(
    fmap: BatchMap,
    X: FloatArray,
    U: FloatArray,
    cache: dict[int, tuple[Any, Any]] | None = None,
    name: str = "f",
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Values and Jacobians ``(F (k, nx), A (k, nx, nx), B (k, nx, nu))`` by the complex step.

    All ``k (nx + nu)`` points ``z_i + i h e_j`` go through ``fmap`` in one call; ``cache``
    keeps the perturbation arrays of each batch size between calls.

    Raises
    ------
    ModelError
        If ``fmap`` drops the imaginary part (real output, :class:`numpy.ComplexWarning`),
        or returns NaN or inf.
    """
    k, nx = X.shape
    nu = U.shape[1]
    nz = nx + nu
    h = COMPLEX_STEP
    # batch layout: point i, direction j -> row i * nz + j
    pert = None if cache is None else cache.get(k)
    if pert is None:
        eye = np.eye(nz) * (1j * h)
        pert = (
            np.ascontiguousarray(np.tile(eye[:, :nx], (k, 1))),
            np.ascontiguousarray(np.tile(eye[:, nx:], (k, 1))),
        )
        if cache is not None:
            if len(cache) > 8:
                cache.clear()
            cache[k] = pert
    Xc = np.repeat(X, nz, axis=0) + pert[0]
    Uc = np.repeat(U, nz, axis=0) + pert[1]
    with warnings.catch_warnings():
        # model code that drops imaginary parts (real buffers, math.*) must fail loudly
        warnings.simplefilter("error", _ComplexWarning)
        try:
            out = np.asarray(fmap(Xc, Uc))
        except _ComplexWarning as exc:
            raise ModelError(
                f"{name}: f discards the imaginary part of complex input ({exc}), so "
                "complex-step Jacobians are impossible. " + REMEDIES
            ) from exc
    if not np.iscomplexobj(out):
        raise ModelError(
            f"{name}: f returned a real array for complex input, so complex-step "
            "Jacobians are impossible (use np.empty_like(x) or np.stack instead of "
            "np.zeros((k, nx)) and numpy functions instead of math.*). " + REMEDIES
        )
    if not np.isfinite(out).all():
        raise ModelError(f"{name}: Jacobians contain NaN or inf")
    out = out.reshape(k, nz, nx)
    J = out.imag  # (k, nz, nx): J[i, j, :] = h dF/dz_j
    F = out.real[:, 0, :] if nz else np.asarray(fmap(X, U), dtype=float)
    A = np.swapaxes(J[:, :nx, :], 1, 2) * (1.0 / h)
    B = np.swapaxes(J[:, nx:, :], 1, 2) * (1.0 / h)
    return np.ascontiguousarray(F, dtype=float), A, B


def rk4_chain_rule(
    f: BatchMap,
    jac: Callable[[Any, Any], tuple[FloatArray, FloatArray]],
    X: FloatArray,
    U: FloatArray,
    h: float,
    substeps: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    r"""Values and Jacobians ``(F, A, B)`` of ``substeps`` RK4 steps of length ``h``.

    ``f(x, u)`` is the vector field and ``jac(x, u) -> (df/dx, df/du)`` its Jacobians, both
    batched. The sensitivities of state and input together, :math:`S = [\partial x/\partial
    x_0, \partial x/\partial u]` of shape ``(k, nx, nx + nu)``, follow each RK4 stage by the
    chain rule, :math:`D_i = A_i (S + c_i h D_{i-1}) + [0, B_i]` with :math:`c = (0, \tfrac12,
    \tfrac12, 1)`, and :math:`S^+ = S + \tfrac h6 (D_1 + 2 D_2 + 2 D_3 + D_4)`: the exact
    derivative of the RK4 map (the map is differentiated, not the ODE).
    """
    k, nx = X.shape
    nu = U.shape[1]
    hh = 0.5 * h
    h6 = h / 6.0
    S = np.zeros((k, nx, nx + nu))
    S[:, np.arange(nx), np.arange(nx)] = 1.0
    x = X
    for _ in range(substeps):
        k1 = f(x, U)
        A1, B1 = jac(x, U)
        D1 = A1 @ S
        D1[:, :, nx:] += B1
        x2 = x + hh * k1
        k2 = f(x2, U)
        A2, B2 = jac(x2, U)
        D2 = A2 @ (S + hh * D1)
        D2[:, :, nx:] += B2
        x3 = x + hh * k2
        k3 = f(x3, U)
        A3, B3 = jac(x3, U)
        D3 = A3 @ (S + hh * D2)
        D3[:, :, nx:] += B3
        x4 = x + h * k3
        k4 = f(x4, U)
        A4, B4 = jac(x4, U)
        D4 = A4 @ (S + h * D3)
        D4[:, :, nx:] += B4
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        x = x + h6 * k2
        D2 += D3
        D2 *= 2.0
        D2 += D1
        D2 += D4
        D2 *= h6
        S = S + D2
    return (
        np.asarray(x, dtype=float),
        np.ascontiguousarray(S[:, :, :nx]),
        np.ascontiguousarray(S[:, :, nx:]),
    )


def finite_difference_steps(Z: FloatArray, typical: FloatArray) -> FloatArray:
    r"""Central-difference steps :math:`h_{ij} = \epsilon^{1/3} \max(|z_{ij}|, s_j)`.

    ``Z (k, nz)`` are the points, ``typical (nz,)`` the typical magnitudes :math:`s_j > 0`.
    The returned steps are exactly representable offsets: ``(z + h) - z == h``.
    """
    H = _CBRT_EPS * np.maximum(np.abs(Z), typical)
    return (Z + H) - Z


def _stencil(
    fmap: BatchMap, Z: FloatArray, nx: int, H: FloatArray, offsets: tuple[float, ...]
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``F`` at ``z_i + t h_ij e_j`` for each offset ``t`` and at the points ``z_i``, one call.

    Returns the values ``(len(offsets), k, nz, nx)``, the values at the points ``(k, nx)`` and
    the realized offsets ``(z + t h) - z``, shape ``(len(offsets), k, nz)``.
    """
    k, nz = Z.shape
    T = np.asarray(offsets, dtype=float)
    eye = np.eye(nz)
    # rows ordered (offset, point, direction), then the k points themselves
    P = Z[None, :, None, :] + T[:, None, None, None] * H[None, :, :, None] * eye[None, None]
    D = np.einsum("tkjj->tkj", P) - Z[None, :, :]
    rows = np.vstack([P.reshape(-1, nz), Z])
    out = np.asarray(fmap(rows[:, :nx], rows[:, nx:]), dtype=float)
    return out[:-k].reshape(T.size, k, nz, -1), out[-k:], D


def central_difference_jacobians(
    fmap: BatchMap, X: FloatArray, U: FloatArray, typical: FloatArray, name: str = "f"
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Values and Jacobians ``(F, A, B)`` by central differences (one batched call).

    ``typical (nx + nu,)`` are the typical magnitudes of ``(x, u)`` that set the steps
    (:func:`finite_difference_steps`). The batch holds the ``k`` points themselves and the
    ``2 k (nx + nu)`` perturbed ones.

    Raises
    ------
    ModelError
        If ``fmap`` returns NaN or inf at a perturbed point (a point at the edge of the
        model's domain).
    """
    k, nx = X.shape
    Z = np.hstack([X, U])
    nz = Z.shape[1]
    H = finite_difference_steps(Z, typical)
    eye = np.eye(nz)
    P = np.concatenate([Z[:, None, :] + H[:, :, None] * eye, Z[:, None, :] - H[:, :, None] * eye])
    rows = np.vstack([Z, P.reshape(-1, nz)])
    out = np.asarray(fmap(rows[:, :nx], rows[:, nx:]), dtype=float)
    if not np.isfinite(out).all():
        raise ModelError(
            f"{name}: f returned NaN or inf at a point perturbed for finite differences "
            "(steps eps^(1/3) max(|z|, typical)); the point is at the edge of the model's domain"
        )
    F = out[:k]
    plus = out[k : k + k * nz].reshape(k, nz, nx)
    minus = out[k + k * nz :].reshape(k, nz, nx)
    J = (plus - minus) / (2.0 * H)[:, :, None]  # (k, nz, nx)
    J = np.swapaxes(J, 1, 2)
    return np.ascontiguousarray(F), np.ascontiguousarray(J[:, :, :nx]), J[:, :, nx:].copy()


def check_jacobians(
    fmap: BatchMap,
    X: FloatArray,
    U: FloatArray,
    A: FloatArray,
    B: FloatArray,
    typical: FloatArray,
    *,
    source: str,
    name: str = "f",
    remedies: str = REMEDIES,
) -> int:
    """Check Jacobians ``A (k, nx, nx)``, ``B (k, nx, nu)`` of ``fmap`` at the points ``(X, U)``.

    The reference and tolerance are those of the module docstring; one batched call of
    ``fmap`` evaluates the ``4 k (nx + nu)`` stencil points and the ``k`` points. Points
    whose stencil leaves the model's domain (NaN or inf) are skipped.

    Parameters
    ----------
    fmap : callable
        Batched map ``F(X, U) -> (k, nx)``.
    X, U : ndarray, shapes (k, nx), (k, nu)
    A, B : ndarray
        The Jacobians to check.
    typical : ndarray, shape (nx + nu,)
        Typical magnitudes of ``(x, u)`` (steps as :func:`finite_difference_steps`).
    source : str
        Where the Jacobians come from, for the message (e.g. ``"complex-step"``).
    name : str
        Model name for the message.
    remedies : str
        What the user can do, appended to the message.

    Returns
    -------
    int
        The number of points checked.

    Raises
    ------
    ModelError
        If an entry disagrees with the central-difference reference beyond its error
        estimate at some checked point; the message names the point, the entry and both
        values.
    """
    k, nx = X.shape
    Z = np.hstack([X, U])
    nz = Z.shape[1]
    if nz == 0 or k == 0:
        return 0
    H = finite_difference_steps(Z, typical)
    Fs, Fz, D = _stencil(fmap, Z, nx, H, (1.0, -1.0, 2.0, -2.0))
    f1, m1, f2, m2 = Fs[0], Fs[1], Fs[2], Fs[3]
    f0 = Fz[:, None, :]
    d1, e1, d2, e2 = (D[i][:, :, None] for i in range(4))
    ok = np.asarray(np.isfinite(Fs).all(axis=(0, 2, 3)) & np.isfinite(Fz).all(axis=1))
    if not ok.any():
        return 0
    J = np.concatenate([A, B], axis=2)  # (k, nx, nz)
    J = np.swapaxes(J, 1, 2)  # (k, nz, nx), the layout of the stencil
    with np.errstate(invalid="ignore", over="ignore"):
        c1 = (f1 - m1) / (d1 - e1)
        c2 = (f2 - m2) / (d2 - e2)
        rich = c1 + (c1 - c2) / 3.0
        # rounding noise of one evaluation: |F| and the condition sum_l |dF/dz_l| max(|z_l|,
        # s_l) (the effect of rounding inputs of typical size, which also covers intermediate
        # terms of that size that cancel in F, e.g. at an equilibrium)
        cond = np.einsum("kli,kl->ki", np.abs(c1), np.maximum(np.abs(Z), typical))[:, None, :]
        eta = _NOISE * _EPS * (np.maximum(np.max(np.abs(Fs), axis=0), np.abs(f0)) + cond)
        hmin = np.minimum(np.abs(d1), np.abs(e1))
        tol = _SAFETY * (np.abs(c1 - c2) + 2.0 * eta / hmin)
        bad: NDArray[np.bool_] = np.abs(J - rich) > tol + 4.0 * _EPS * np.abs(J)
        if bad[ok].any():
            # a kink: every value between the one-sided extrapolations passes
            p1, p2 = (f1 - f0) / d1, (f2 - f0) / d2
            n1, n2 = (m1 - f0) / e1, (m2 - f0) / e2
            rp, rn = 2.0 * p1 - p2, 2.0 * n1 - n2
            tol1 = _SAFETY * (np.abs(p1 - p2) + np.abs(n1 - n2) + 4.0 * eta / hmin)
            lo = np.minimum(rp, rn) - tol1
            hi = np.maximum(rp, rn) + tol1
            bad &= (J < lo) | (J > hi)
    bad &= ok[:, None, None]
    if not bad.any():
        return int(ok.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(bad, np.abs(J - rich) / np.maximum(tol, 1e-300), 0.0)
    i, j, r = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    entry = f"A[{r}, {j}] = dF_{r}/dx_{j}" if j < nx else f"B[{r}, {j - nx}] = dF_{r}/du_{j - nx}"
    raise ModelError(
        f"{name}: the {source} Jacobian of the discrete map disagrees with central "
        f"differences at x = {np.array2string(X[i], precision=6)}, "
        f"u = {np.array2string(U[i], precision=6)}: {entry} is {J[i, j, r]:.6g} "
        f"({source}) against {rich[i, j, r]:.6g} (central differences, error estimate "
        f"{tol[i, j, r]:.2g}); {int(bad.any(axis=(1, 2)).sum())} of {int(ok.sum())} checked "
        f"points disagree. {remedies}"
    )
