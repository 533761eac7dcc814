"""An independent NLP solve of a nonlinear robmpc.OCP: multiple shooting + scipy's SLSQP.

Written without robmpc's SQP, QP transcription or Jacobians: the decision vector is
``z = (x_1..x_N, u_0..u_{N-1})`` (``x_0`` fixed to the measured state), the dynamics are the
equality constraints ``x_{k+1} - F(x_k, u_k) = 0`` with the *same discrete map* ``F``
(``ocp.model.step``), the cost is the quadratic stage and terminal cost with the OCP's
weights and references, and the state rows (stages 1..N, minus the margins), input rows and
terminal rows are inequality constraints (those on a single variable also as SLSQP bounds).
Constraint Jacobians are central differences of ``F`` with one Richardson extrapolation
(all stages in one batched call per direction), so nothing is shared with the
complex-step or analytic Jacobians the SQP uses. Only the data of the problem are shared
(model, weights, terminal weight P, sets, references), which is what "the same discretized
OCP" means.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from robmpc.exceptions import ModelError


@dataclass(frozen=True)
class NLPResult:
    cost: float
    X: np.ndarray
    U: np.ndarray
    success: bool
    message: str
    max_defect: float
    max_violation: float


def _central(fun, h):
    """Central difference with one Richardson extrapolation (error O(h^4))."""
    d1 = (fun(h) - fun(-h)) / (2.0 * h)
    d2 = (fun(h / 2) - fun(-h / 2)) / h
    return d2 + (d2 - d1) / 3.0


def _fd_jacobians(step, X, U, h_x, h_u):
    """Differences of ``F`` at all stage points at once: (A (N,nx,nx), B (N,nx,nu))."""
    N, nx = X.shape
    nu = U.shape[1]
    A = np.empty((N, nx, nx))
    B = np.empty((N, nx, nu))
    for j in range(nx):
        e = np.zeros(nx)
        e[j] = 1.0
        A[:, :, j] = _central(lambda h, e=e: step(X + h * e, U), h_x[j])
    for j in range(nu):
        e = np.zeros(nu)
        e[j] = 1.0
        B[:, :, j] = _central(lambda h, e=e: step(X, U + h * e), h_u[j])
    return A, B


def solve_reference(ocp, x0, X_guess=None, U_guess=None, *, units=None, maxiter=1000, ftol=1e-11):
    """Solve the OCP from ``x0`` with SLSQP; default guess: ``x0`` held, the input reference.

    ``units``: ``(x_scale, u_scale, x_offset, u_offset)``; SLSQP (not invariant to units)
    then works in ``(x - x_offset) / x_scale``, ``(u - u_offset) / u_scale`` with the
    defects divided by ``x_scale``. Returns an :class:`NLPResult` (cost of the discretized
    OCP at SLSQP's point, defects and the largest inequality violation there).
    """
    if ocp.soft_state is not None:
        raise NotImplementedError("soft state constraints are not transcribed here")
    model = ocp.model
    nx, nu, N = ocp.nx, ocp.nu, ocp.horizon
    x0 = np.asarray(x0, dtype=float)
    xr = np.asarray(ocp.state_reference, dtype=float)
    ur = np.asarray(ocp.input_reference, dtype=float)
    Q, R, P = (np.asarray(ocp.cost.Q), np.asarray(ocp.cost.R), np.asarray(ocp.cost.P))
    S = None if ocp.cost.S is None else np.asarray(ocp.cost.S)
    nX = N * nx
    if units is None:
        units = (np.ones(nx), np.ones(nu), np.zeros(nx), np.zeros(nu))
    sx, su, ox, ou = (np.asarray(a, dtype=float) for a in units)
    zs = np.concatenate([np.tile(sx, N), np.tile(su, N)])  # z = zo + zs * w
    zo = np.concatenate([np.tile(ox, N), np.tile(ou, N)])
    dscale = np.tile(sx, N)

    def step(X, U):
        try:
            return np.asarray(model.step(X, U), dtype=float)
        except ModelError:
            # F undefined there (an RK4 stage overflows): a huge defect makes SLSQP's line
            # search reject the trial point
            return np.full(X.shape, 1e10)

    def split(z):
        X = np.vstack([x0, z[:nX].reshape(N, nx)])
        U = z[nX:].reshape(N, nu)
        return X, U

    def cost(z):
        X, U = split(z)
        e, v = X - xr, U - ur
        J = np.einsum("ki,ij,kj->", e[:N], Q, e[:N]) + np.einsum("ki,ij,kj->", v, R, v)
        if S is not None:
            J += 2.0 * np.einsum("ki,ij,kj->", e[:N], S, v)
        return float(J + e[N] @ P @ e[N])

    def cost_grad(z):
        X, U = split(z)
        e, v = X - xr, U - ur
        gx = 2.0 * e @ Q.T
        gx[N] = 2.0 * P @ e[N]
        gu = 2.0 * v @ R.T
        if S is not None:
            gx[:N] += 2.0 * v @ S.T
            gu += 2.0 * e[:N] @ S
        return np.concatenate([gx[1:].reshape(-1), gu.reshape(-1)])

    # difference steps relative to the size of the components along the guess
    def defects(z):
        X, U = split(z)
        return (X[1:] - step(X[:-1], U)).reshape(-1)

    def defects_jac(z):
        X, U = split(z)
        hx = 1e-3 * sx
        hu = 1e-3 * su
        A, B = _fd_jacobians(step, X[:-1], U, hx, hu)
        Jx = np.zeros((N, nx, N + 1, nx))
        Ju = np.zeros((N, nx, N, nu))
        for k in range(N):
            Jx[k, :, k + 1] = np.eye(nx)
            Jx[k, :, k] = -A[k]
            Ju[k, :, k] = -B[k]
        Jx = Jx.reshape(N * nx, (N + 1) * nx)[:, nx:]
        return np.hstack([Jx, Ju.reshape(N * nx, N * nu)])

    rows, rhs = [], []  # linear inequalities  M z <= b
    nz = nX + N * nu
    if ocp.F is not None and ocp.F.shape[0]:
        F, f = np.asarray(ocp.F), np.asarray(ocp.f)
        marg = (
            np.zeros((N + 1, F.shape[0]))
            if ocp.state_margins is None
            else np.asarray(ocp.state_margins)
        )
        for k in range(1, N + 1):
            M = np.zeros((F.shape[0], nz))
            M[:, (k - 1) * nx : k * nx] = F
            rows.append(M)
            rhs.append(f - marg[k])
    if ocp.G is not None and ocp.G.shape[0]:
        G, g = np.asarray(ocp.G), np.asarray(ocp.g)
        marg = (
            np.zeros((N, G.shape[0]))
            if ocp.input_margins is None
            else np.asarray(ocp.input_margins)
        )
        for k in range(N):
            M = np.zeros((G.shape[0], nz))
            M[:, nX + k * nu : nX + (k + 1) * nu] = G
            rows.append(M)
            rhs.append(g - marg[k])
    if ocp.Hf is not None and ocp.Hf.shape[0]:
        M = np.zeros((ocp.Hf.shape[0], nz))
        M[:, (N - 1) * nx : N * nx] = ocp.Hf
        rows.append(M)
        rhs.append(np.asarray(ocp.hf))
    if rows:
        Mi = np.vstack(rows)
        bi = np.concatenate(rhs)
    else:
        Mi, bi = np.zeros((0, nz)), np.zeros(0)
    # rows on one variable are also given as bounds: SLSQP keeps every iterate within its
    # bounds, so the model is never evaluated outside the boxes (e.g. below 300 K)
    lb = np.full(nz, -np.inf)
    ub = np.full(nz, np.inf)
    for row, b in zip(Mi, bi):
        nzj = np.flatnonzero(row)
        if nzj.size == 1:
            j = int(nzj[0])
            if row[j] > 0:
                ub[j] = min(ub[j], b / row[j])
            else:
                lb[j] = max(lb[j], b / row[j])

    # the same functions in the scaled variables w (z = zo + zs * w)
    def to_z(w):
        return zo + zs * w

    cons = [
        {
            "type": "eq",
            "fun": lambda w: defects(to_z(w)) / dscale,
            "jac": lambda w: defects_jac(to_z(w)) * zs[None, :] / dscale[:, None],
        }
    ]
    if bi.size:
        Ms = Mi * zs[None, :]
        cons.append({"type": "ineq", "fun": lambda w: bi - Mi @ to_z(w), "jac": lambda w: -Ms})
    Xg = np.tile(x0, (N + 1, 1)) if X_guess is None else np.asarray(X_guess, dtype=float)
    Ug = ur.copy() if U_guess is None else np.asarray(U_guess, dtype=float)
    z0 = np.concatenate([Xg[1:].reshape(-1), Ug.reshape(-1)])
    w = (z0 - zo) / zs
    for _ in range(3):
        res = minimize(
            lambda w: cost(to_z(w)),
            w,
            jac=lambda w: cost_grad(to_z(w)) * zs,
            method="SLSQP",
            constraints=cons,
            bounds=list(zip((lb - zo) / zs, (ub - zo) / zs)),
            options={"ftol": ftol, "maxiter": maxiter},
        )
        # SLSQP can stall near the optimum on a non-descent search direction (its
        # quasi-Newton matrix): a fresh start from the point it reached resets that matrix
        if res.success or "directional derivative" not in str(res.message):
            break
        w = res.x
    z = to_z(res.x)
    X, U = split(z)
    dmax = float(np.max(np.abs(defects(z)))) if N else 0.0
    vmax = float(np.max(Mi @ z - bi)) if bi.size else 0.0
    return NLPResult(cost(z), X, U, bool(res.success), str(res.message), dmax, vmax)
