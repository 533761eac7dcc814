r"""The filter problem of a nonlinear plant: successive linearization with the proposal distance.

The tube controllers of :mod:`robmpc.controllers.robust` (Lipschitz and contraction tubes)
start their nominal prediction at the measured state, ``z_0 = x``, and apply ``u = v_0``. Their
tightened OCP (``design.tightened_ocp``) with the cost replaced by the proposal distance

.. math:: \min_{z, v}\ \|v_0 - u_L\|_R^2 \quad \text{s.t. the tightened OCP's constraints}

is the nonlinear filter problem (docs/theory.md §11.3). :class:`ProposalSLMPC` solves it with
the SQP of :class:`~robmpc.controllers.sqp.SuccessiveLinearizationMPC` (Gauss-Newton
Hessian: the curvature of the dynamics is left out); its subproblem is
:class:`ProposalLinearizedQP`, the SL QP with the Hessian ``2 R`` on the block of ``v_0``
and zero elsewhere. Each step starts from the shifted previous plan (the safe candidate).

The Hessian is singular (the rest of the plan is free), and where the minimizer sits on a
curved part of the feasible set the SQP steps stop resolving ``v_0`` at about ``1e-5``. A
first input that close to the proposal is therefore checked directly: the plan with
``v_0 = u_L`` is rolled out on the model and applied if it meets every row exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.controllers.base import ControllerOptions, Plan, _Outcome
from robmpc.controllers.sqp import SQPSettings, SuccessiveLinearizationMPC
from robmpc.exceptions import ModelError, OptionError
from robmpc.ocp import OCP, SoftConstraints
from robmpc.programs import QP
from robmpc.transcription import LinearizedQP

__all__ = ["ProposalLinearizedQP", "ProposalSLMPC"]

FloatArray = NDArray[np.float64]

#: Largest gap ``|v_0 - u_L|_inf / (1 + |u_L|_inf)`` at which the proposal itself is tried
#: (rolled out and checked exactly, :meth:`ProposalSLMPC.solve_proposal`).
SNAP_TOL = 1e-3


class ProposalLinearizedQP(LinearizedQP):
    r"""The SL QP of :class:`robmpc.transcription.LinearizedQP` with the proposal distance.

    The cost is :math:`\|u_0 - u_L\|_R^2`: Hessian ``2 R`` on the block of ``u_0`` (in the
    program's scaling, :math:`\tilde H = D H D`), gradient
    :meth:`proposal_vector`. The constraints, the scaling and the slacks are those of the
    parent, built with zero stage and terminal weights.

    Parameters
    ----------
    nx, nu, horizon : int
    weight : (nu, nu) ndarray
        ``R`` of the proposal distance.
    **rows
        The constraint, scaling and softening arguments of :class:`LinearizedQP`
        (``F, f, G, g, Hf, hf, state_margins, input_margins, regularization, soft,
        x_scale, u_scale, x_offset, u_offset``).
    """

    def __init__(self, nx: int, nu: int, horizon: int, weight: FloatArray, **rows: Any) -> None:
        zx, zu = np.zeros((nx, nx)), np.zeros((nu, nu))
        super().__init__(nx, nu, horizon, zx, zu, zx, None, **rows)
        self.weight = np.asarray(weight, dtype=float)
        n = self.n
        i0 = (horizon + 1) * nx
        idx = np.arange(i0, i0 + nu)
        rr, cc = np.meshgrid(idx, idx, indexing="ij")
        E = sp.csc_matrix((2.0 * self.weight.reshape(-1), (rr.reshape(-1), cc.reshape(-1))), (n, n))
        self._Ho = self._Ho + E @ self.y_offset
        if self.scaled:
            Dy = sp.diags(self.y_scale)
            E = sp.csc_matrix(Dy @ E @ Dy)
        H = sp.csc_matrix(self.H + E)
        H.sort_indices()
        self.H = H
        old = self.qp
        self.qp = QP(H, np.zeros(n), old.A, old.l, old.u, check_convexity=False)
        self.H_op = H.toarray() if isinstance(self.H_op, np.ndarray) else H
        self._u0_slice = slice(i0, i0 + nu)

    def proposal_vector(self, u_L: FloatArray) -> FloatArray:
        """Linear cost ``q`` of :math:`\\|u_0 - u_L\\|_R^2` (in the program's scaling)."""
        q = np.zeros(self.n)
        q[self._u0_slice] = -2.0 * (self.weight @ u_L)
        if self.n_slack:
            q[self.n - self.n_slack :] = 0.0 if self.soft is None else float(self.soft.weight)
        return (q + self._Ho) * self.y_scale if self.scaled else q

    def cost_vector(self, xr: FloatArray, ur: FloatArray) -> FloatArray:
        """The proposal vector of ``u_L = 0`` (the references do not enter the cost)."""
        return self.proposal_vector(np.zeros(self.nu))


class ProposalSLMPC(SuccessiveLinearizationMPC):
    r"""Successive linearization of the nonlinear filter problem (module docstring).

    Parameters
    ----------
    ocp : OCP
        The tightened OCP of a nonlinear tube design (hard constraints).
    weight : (nu, nu) ndarray
        ``R`` of the proposal distance.
    K : (nu, nx) ndarray or None
        The tube gain of the design (used by the fallback: ``u = v - K (x - z)``).
    settings : SQPSettings or None
        ``mode="sqp"`` (the converged SQP; the real-time iteration is not supported) and
        the sparse form (the Hessian is singular, which the condensed form cannot factor).
    options : ControllerOptions
    """

    def __init__(
        self,
        ocp: OCP,
        weight: FloatArray,
        K: FloatArray | None,
        settings: SQPSettings | None,
        options: ControllerOptions,
    ) -> None:
        if settings is not None and isinstance(settings, SQPSettings):
            if settings.mode != "sqp":
                raise OptionError(
                    "settings: the nonlinear safety filter runs the converged SQP "
                    "(SQPSettings(mode='sqp')); the real-time iteration is not supported"
                )
            if settings.form == "condensed":
                raise OptionError(
                    "settings: the nonlinear safety filter needs SQPSettings(form='sparse') "
                    "(its Hessian 2R on v_0 alone is singular, the condensed form needs it "
                    "positive definite)"
                )
        self.weight = np.asarray(weight, dtype=float)
        self._proposal = np.zeros(ocp.nu)
        super().__init__(ocp, settings=settings, options=options)
        self.K = K

    def _linearized_qp(self, soft: SoftConstraints | None) -> LinearizedQP:
        ocp = self.ocp
        sc = self.scaling
        return ProposalLinearizedQP(
            ocp.nx,
            ocp.nu,
            ocp.horizon,
            self.weight,
            F=ocp.F,
            f=ocp.f,
            G=ocp.G,
            g=ocp.g,
            Hf=ocp.Hf,
            hf=ocp.hf,
            state_margins=ocp.state_margins,
            input_margins=ocp.input_margins,
            regularization=self.settings.regularization,
            soft=soft,
            x_scale=sc.x_scale,
            u_scale=sc.u_scale,
            x_offset=sc.x_offset,
            u_offset=sc.u_offset,
        )

    def _references(self, sref: Any, iref: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
        xr, ur = self._refs
        lqp = self.lqp
        assert isinstance(lqp, ProposalLinearizedQP)
        return xr, ur, lqp.proposal_vector(self._proposal)

    def solve_proposal(self, x: FloatArray, u_L: FloatArray) -> _Outcome:
        """Solve the filter problem at the measured state ``x`` for the proposal ``u_L``.

        When the SQP stops with ``v_0`` within :data:`SNAP_TOL` of ``u_L`` (its steps do not
        resolve the last digits: the Hessian is singular, see the module docstring), the
        plan with ``v_0 = u_L`` and the same later inputs is rolled out on the nominal model
        and applied if it satisfies every tightened row and the terminal set exactly
        (:meth:`certify_inputs`); ``info["snapped"]`` says so.
        """
        u_L = np.asarray(u_L, dtype=float)
        self._proposal = u_L
        out = self._solve(x, None, None)
        plan = out.plan
        out.info["snapped"] = False
        if plan is None or not out.status.is_success:
            return out
        gap = float(np.max(np.abs(plan.inputs[0] - u_L)))
        if 0.0 < gap <= SNAP_TOL * (1.0 + float(np.max(np.abs(u_L)))):
            V = np.array(plan.inputs, dtype=float)
            V[0] = u_L
            Z = self.certify_inputs(x, V)
            if Z is not None:
                out.plan = Plan(Z, V, plan.solution, plan.slacks, 0, plan.cost_fn)
                out.info["snapped"] = True
                self._after_solve(Z, V)
        return out

    def certify_inputs(self, x: FloatArray, V: FloatArray) -> FloatArray | None:
        """The nominal rollout from ``x`` under the inputs ``V`` if it meets every tightened
        row (states ``1..N``, inputs ``0..N-1``) and the terminal set, else None."""
        ocp = self.ocp
        N = self.horizon
        Z = np.empty((N + 1, self.nx))
        Z[0] = x
        try:
            with np.errstate(all="ignore"):
                for k in range(N):
                    Z[k + 1] = self.model.step(Z[k], V[k])
        except ModelError:
            return None
        if not np.all(np.isfinite(Z)):
            return None
        if ocp.F is not None and ocp.f is not None:
            mX = 0.0 if ocp.state_margins is None else ocp.state_margins[1:]
            if np.any(Z[1:] @ ocp.F.T > ocp.f - mX):
                return None
        if ocp.G is not None and ocp.g is not None:
            mU = 0.0 if ocp.input_margins is None else ocp.input_margins
            if np.any(V @ ocp.G.T > ocp.g - mU):
                return None
        if ocp.Hf is not None and ocp.hf is not None and np.any(ocp.Hf @ Z[N] > ocp.hf):
            return None
        return Z

    def continue_from(self, states: FloatArray, inputs: FloatArray) -> None:
        """Linearize the next step along this plan shifted (the fallback's safe plan)."""
        self._after_solve(np.asarray(states, dtype=float), np.asarray(inputs, dtype=float))
