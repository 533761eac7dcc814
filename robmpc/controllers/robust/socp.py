r"""The fixed-pattern SOCP of the linearization-error tube (docs/theory.md §6.2).

Variables ``(z, v, s, tau, d)``: nominal states and inputs, tube sizes, trust radii and the
deviations ``d_k = (z_k, v_k) - xi_bar_k`` from the linearization trajectory. The cone
matrices are constant; per step only the Jacobian values and the vectors change
(:meth:`RobustSOCP.data`), so the backend is set up once.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.programs import SOCP, RotatedSecondOrderCone, SecondOrderCone
from robmpc.transcription import PatternBuilder

if TYPE_CHECKING:
    from robmpc.ocp import OCP

FloatArray = NDArray[np.float64]

__all__ = ["RobustSOCP"]


class RobustSOCP:
    r"""Fixed-pattern SOCP of docs/theory.md §6.2 (see :class:`RobustSLMPC`).

    Rows: initial state and :math:`s_0 = 0`; linearized dynamics
    :math:`z_{k+1} - A_k z_k - B_k v_k = c_k`; deviations
    :math:`d_k - (z_k, v_k) = -\bar\xi_k`; tightened state rows
    :math:`F z_k + c_F s_k \le f` (:math:`k = 1..N`) and input rows
    :math:`G v_k + c_G s_k \le g`; terminal rows :math:`H_f z_N + c_H s_N \le h_f` and
    :math:`s_N \le \bar s`; :math:`0 \le \tau_k \le \bar\tau`. Cones:
    :math:`\|d_k\|_2 \le \tau_k` and the rotated cones
    :math:`2 (s_{k+1} - \rho s_k - \bar w) / \tilde L \ge (\tau_k + c_\xi s_k)^2`.

    Attributes
    ----------
    program : SOCP
    n, m : int
        Variables and linear rows.
    sl : dict of slice
        The blocks ``z, v, s, tau, d`` of the variable vector.
    """

    def __init__(
        self,
        ocp: OCP,
        F: FloatArray | None,
        f: FloatArray | None,
        cF: FloatArray | None,
        cG: FloatArray | None,
        Hf: FloatArray | None,
        hf: FloatArray | None,
        cH: FloatArray | None,
        rho: float,
        w_bar: float,
        L_tilde: float,
        c_xi: float,
        s_bar: float,
        tau_bar: float,
        tau_weight: float,
    ) -> None:
        nx, nu, N = ocp.nx, ocp.nu, ocp.horizon
        nxi = nx + nu
        self.nx, self.nu, self.horizon = nx, nu, N
        oz = 0
        ov = oz + (N + 1) * nx
        os_ = ov + N * nu
        ot = os_ + N + 1
        od = ot + N
        n = od + N * nxi
        self.n = n
        self.sl = {
            "z": slice(oz, ov),
            "v": slice(ov, os_),
            "s": slice(os_, ot),
            "tau": slice(ot, od),
            "d": slice(od, n),
        }
        c = ocp.cost
        assert c.P is not None
        Q, R, P = np.asarray(c.Q), np.asarray(c.R), np.asarray(c.P)
        self.Q, self.R, self.P = Q, R, P
        Hz = sp.block_diag([2.0 * Q] * N + [2.0 * P])
        Hv = sp.block_diag([2.0 * R] * N)
        Hs = sp.csc_matrix((N + 1, N + 1))
        Ht = tau_weight * 2.0 * sp.eye(N)
        Hd = sp.csc_matrix((N * nxi, N * nxi))
        self.H = sp.csc_matrix(sp.block_diag([Hz, Hv, Hs, Ht, Hd], format="csc"))
        b = PatternBuilder(n)
        r_init = b.add_rows(nx + 1)
        b.const(r_init, oz, np.eye(nx))
        b.const(r_init + nx, os_, np.ones((1, 1)))
        r_dyn = b.add_rows(N * nx)
        for k in range(N):
            b.const(r_dyn + k * nx, oz + (k + 1) * nx, np.eye(nx))
            b.dynamic(r_dyn + k * nx, oz + k * nx, (nx, nx))
        for k in range(N):
            b.dynamic(r_dyn + k * nx, ov + k * nu, (nx, nu))
        r_dev = b.add_rows(N * nxi)
        for k in range(N):
            r = r_dev + k * nxi
            b.const(r, od + k * nxi, np.eye(nxi))
            b.const(r, oz + k * nx, -np.eye(nxi)[:, :nx])
            b.const(r, ov + k * nu, -np.eye(nxi)[:, nx:])
        mx = 0 if F is None else F.shape[0]
        r_st = b.add_rows(N * mx)
        if F is not None and cF is not None and mx:
            for k in range(1, N + 1):
                b.const(r_st + (k - 1) * mx, oz + k * nx, F)
                b.const(r_st + (k - 1) * mx, os_ + k, cF[:, None])
        G, g = ocp.G, ocp.g
        mu = 0 if G is None else G.shape[0]
        r_in = b.add_rows(N * mu)
        if G is not None and cG is not None and mu:
            for k in range(N):
                b.const(r_in + k * mu, ov + k * nu, G)
                b.const(r_in + k * mu, os_ + k, cG[:, None])
        mf = 0 if Hf is None else Hf.shape[0]
        r_tf = b.add_rows(mf + 1)
        if Hf is not None and cH is not None and mf:
            b.const(r_tf, oz + N * nx, Hf)
            b.const(r_tf, os_ + N, cH[:, None])
        b.const(r_tf + mf, os_ + N, np.ones((1, 1)))
        r_tau = b.add_rows(N)
        b.const(r_tau, ot, np.eye(N))
        A = b.build()
        m = b.nrows
        self.builder = b
        self.m = m
        lo = np.full(m, -np.inf)
        up = np.full(m, np.inf)
        lo[r_init : r_init + nx + 1] = up[r_init : r_init + nx + 1] = 0.0
        lo[r_dyn : r_dyn + N * nx] = up[r_dyn : r_dyn + N * nx] = 0.0
        lo[r_dev : r_dev + N * nxi] = up[r_dev : r_dev + N * nxi] = 0.0
        if mx and f is not None:
            up[r_st : r_st + N * mx] = np.tile(f, N)
        if mu and g is not None:
            up[r_in : r_in + N * mu] = np.tile(g, N)
        if mf and hf is not None:
            up[r_tf : r_tf + mf] = hf
        up[r_tf + mf] = s_bar
        lo[r_tau : r_tau + N] = 0.0
        up[r_tau : r_tau + N] = tau_bar
        self._lo, self._up = lo, up
        self.rows = {
            "init": slice(r_init, r_init + nx),
            "dyn": slice(r_dyn, r_dyn + N * nx),
            "dev": slice(r_dev, r_dev + N * nxi),
        }
        cones: list[Any] = []
        for k in range(N):
            Gc = sp.lil_matrix((1 + nxi, n))
            Gc[0, ot + k] = 1.0
            for i in range(nxi):
                Gc[1 + i, od + k * nxi + i] = 1.0
            cones.append(SecondOrderCone(Gc.tocsc()))
        for k in range(N):
            Gr = sp.lil_matrix((3, n))
            Gr[0, os_ + k + 1] = 1.0
            Gr[0, os_ + k] = -rho
            Gr[2, ot + k] = 1.0
            Gr[2, os_ + k] = c_xi
            gr = np.array([-w_bar, 1.0 / L_tilde, 0.0])
            cones.append(RotatedSecondOrderCone(Gr.tocsc(), gr))
        self.program = SOCP(self.H, np.zeros(n), A, lo, up, cones)
        self._nA = N * nx * nx

    def cost_vector(self, xr: FloatArray, ur: FloatArray) -> FloatArray:
        """Linear cost term of tracking ``xr`` (N+1, nx) and ``ur`` (N, nu)."""
        N = self.horizon
        q = np.zeros(self.n)
        Wx = np.concatenate([np.repeat(self.Q[None], N, axis=0), self.P[None]], axis=0)
        q[self.sl["z"]] = (-2.0 * np.einsum("kij,kj->ki", Wx, xr)).reshape(-1)
        q[self.sl["v"]] = (-2.0 * ur @ self.R.T).reshape(-1)
        return q

    def data(
        self,
        x0: FloatArray,
        Xb: FloatArray,
        Ub: FloatArray,
        A: FloatArray,
        B: FloatArray,
        c: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Matrix values ``Ax`` and bounds ``l, u`` at the linearization ``(Xb, Ub)``.

        ``A, B, c`` are the stage Jacobians and offsets along it, ``x0`` the measured state.
        """
        d = np.concatenate([-A.reshape(-1), -B.reshape(-1)])
        Ax = self.builder.data(d)
        lo, up = self._lo.copy(), self._up.copy()
        lo[self.rows["init"]] = up[self.rows["init"]] = x0
        lo[self.rows["dyn"]] = up[self.rows["dyn"]] = c.reshape(-1)
        xi = -np.hstack([Xb[:-1], Ub]).reshape(-1)
        lo[self.rows["dev"]] = up[self.rows["dev"]] = xi
        return Ax, lo, up

    def unpack(self, y: FloatArray) -> dict[str, FloatArray]:
        """The blocks ``z, v, s, tau`` of a solution ``y``."""
        N = self.horizon
        return {
            "z": y[self.sl["z"]].reshape(N + 1, self.nx),
            "v": y[self.sl["v"]].reshape(N, self.nu),
            "s": y[self.sl["s"]],
            "tau": y[self.sl["tau"]],
        }
