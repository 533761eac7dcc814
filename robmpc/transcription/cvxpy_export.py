"""Export of an :class:`robmpc.OCP` to a parametrized cvxpy Problem.

The exported problem is the same optimization problem as the fast path of
:mod:`robmpc.transcription.linear` (same cost, constraints, margins, soft constraints and initial
condition), written with cvxpy ``Variable`` and ``Parameter`` objects so that users can add
constraints or cost terms and solve with any cvxpy solver. The measured state and the
references are Parameters (DPP-compliant), so re-solving for a new state only re-canonicalizes
cached data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector

if TYPE_CHECKING:  # duck-typed on the OCP: robmpc.ocp imports this module (OCP.to_cvxpy)
    from robmpc.ocp import OCP

__all__ = ["CvxpyOCP", "to_cvxpy"]

FloatArray = NDArray[np.float64]


@dataclass(eq=False)
class CvxpyOCP:
    """A cvxpy version of an OCP, with its variables and parameters.

    Attributes
    ----------
    problem : cvxpy.Problem
    x0 : cvxpy.Parameter (nx,)
        Measured state.
    states : cvxpy.Variable (N+1, nx)
        Predicted (nominal) states; ``states[0]`` is free with ``x0 - states[0]`` in the
        initial set for tube MPC.
    inputs : cvxpy.Variable (N, nu)
    state_reference : cvxpy.Parameter (N+1, nx)
    input_reference : cvxpy.Parameter (N, nu)
    state_slack : cvxpy.Variable or None
        (K, m_X) slacks of the softened state rows (stages with state constraints).
    terminal_slack : cvxpy.Variable or None
    cost : cvxpy.Expression
        The objective (add terms with ``problem = cp.Problem(cp.Minimize(cost + extra), ...)``).
    constraints : dict[str, list]
        Constraint groups by name ("initial", "dynamics", "state", "input", "terminal", ...).
    """

    problem: Any
    x0: Any
    states: Any
    inputs: Any
    state_reference: Any
    input_reference: Any
    cost: Any
    constraints: dict[str, list[Any]] = field(default_factory=dict)
    state_slack: Any = None
    terminal_slack: Any = None
    ocp: OCP | None = None

    def solve(
        self,
        x0: ArrayLike,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
        **solve_kwargs: Any,
    ) -> tuple[FloatArray, FloatArray]:
        """Set the parameters, solve, and return ``(states, inputs)`` (None values if failed).

        ``solve_kwargs`` go to :meth:`cvxpy.Problem.solve` (e.g. ``solver="CLARABEL"``).
        """
        assert self.ocp is not None
        self.x0.value = as_vector("x0", x0, self.ocp.nx)
        xr, ur = self.ocp.references(state_reference, input_reference)
        self.state_reference.value = xr
        self.input_reference.value = ur
        self.problem.solve(**solve_kwargs)
        return self.states.value, self.inputs.value


def to_cvxpy(ocp: OCP) -> CvxpyOCP:
    """Build the cvxpy Problem of ``ocp`` (see :class:`CvxpyOCP`).

    Cost: ``sum_k [x_k - r_k; u_k - s_k]^T [[Q, S], [S^T, R]] [...] + (x_N - r_N)^T P (...)``
    plus ``rho_1 sum(sigma) + rho_2 ||sigma||^2`` with soft constraints.
    """
    import cvxpy as cp

    N, nx, nu = ocp.horizon, ocp.nx, ocp.nu
    X = cp.Variable((N + 1, nx), name="states")
    U = cp.Variable((N, nu), name="inputs")
    x0 = cp.Parameter(nx, name="x0", value=np.zeros(nx))
    Xr = cp.Parameter((N + 1, nx), name="state_reference", value=ocp.state_reference)
    Ur = cp.Parameter((N, nu), name="input_reference", value=ocp.input_reference)
    cost_obj = ocp.cost
    assert cost_obj.P is not None
    dX = X - Xr
    dU = U - Ur
    if cost_obj.S is None:
        terms = [
            cp.sum_squares(dX[:N] @ _sqrt_psd(cost_obj.Q).T),
            cp.sum_squares(dU @ _sqrt_psd(cost_obj.R).T),
        ]
    else:
        Wb = np.block([[cost_obj.Q, cost_obj.S], [cost_obj.S.T, cost_obj.R]])
        terms = [cp.sum_squares(cp.hstack([dX[:N], dU]) @ _sqrt_psd(Wb).T)]
    terms.append(cp.sum_squares(_sqrt_psd(cost_obj.P) @ dX[N]))
    cost = cp.sum(terms)
    cons: dict[str, list[Any]] = {}
    free_x0 = ocp.free_initial_state
    if ocp.lifted is not None:
        L = ocp.lifted
        n_gen, _, nw = L.generators.shape
        Om = cp.Variable((n_gen, nw), name="initial_set_generators")
        spread = sum(L.generators[i] @ Om[i] for i in range(n_gen))
        cons["initial_set"] = [x0 - X[0] == spread, Om @ L.H_W.T <= L.h_W[None, :]]
    elif (Zc := getattr(ocp, "initial_ellipsoid", None)) is not None:
        # x0 - z_0 in {e : (e - c)^T shape^{-1} (e - c) <= 1}, as a second-order cone
        lam, V = np.linalg.eigh(Zc.shape)
        cons["initial_set"] = [cp.norm((V / np.sqrt(lam)).T @ (x0 - X[0] - Zc.center)) <= 1]
    elif free_x0:
        cons["initial_set"] = [ocp.Hz @ (x0 - X[0]) <= ocp.hz]
    else:
        cons["initial"] = [X[0] == x0]
    cons["dynamics"] = [X[1:] == X[:N] @ ocp.A.T + U @ ocp.B.T + ocp.c[None, :]]
    soft = ocp.soft_state
    state_slack = terminal_slack = None
    if ocp.F is not None:
        bounds = ocp.tightened_state_bounds()
        assert bounds is not None
        k0 = 0 if free_x0 else 1
        rhs = bounds[k0:]
        expr = X[k0:] @ ocp.F.T
        finite = np.isfinite(rhs)
        rhs_f = np.where(finite, rhs, 0.0)
        if soft is not None:
            state_slack = cp.Variable(rhs.shape, nonneg=True, name="state_slack")
            cons["state"] = [cp.multiply(finite, expr - state_slack - rhs_f) <= 0]
            cost = cost + soft.weight * cp.sum(state_slack)
            if soft.quadratic_weight:
                cost = cost + soft.quadratic_weight * cp.sum_squares(state_slack)
        else:
            cons["state"] = [cp.multiply(finite, expr - rhs_f) <= 0]
    if ocp.G is not None:
        gb = ocp.tightened_input_bounds()
        assert gb is not None
        finite = np.isfinite(gb)
        cons["input"] = [cp.multiply(finite, U @ ocp.G.T - np.where(finite, gb, 0.0)) <= 0]
    if ocp.Hf is not None:
        assert ocp.hf is not None
        if soft is not None and soft.terminal:
            terminal_slack = cp.Variable(ocp.Hf.shape[0], nonneg=True, name="terminal_slack")
            cons["terminal"] = [ocp.Hf @ X[N] - terminal_slack <= ocp.hf]
            cost = cost + soft.weight * cp.sum(terminal_slack)
            if soft.quadratic_weight:
                cost = cost + soft.quadratic_weight * cp.sum_squares(terminal_slack)
        else:
            cons["terminal"] = [ocp.Hf @ X[N] <= ocp.hf]
    problem = cp.Problem(cp.Minimize(cost), [c for group in cons.values() for c in group])
    return CvxpyOCP(
        problem=problem,
        x0=x0,
        states=X,
        inputs=U,
        state_reference=Xr,
        input_reference=Ur,
        cost=cost,
        constraints=cons,
        state_slack=state_slack,
        terminal_slack=terminal_slack,
        ocp=ocp,
    )


def _sqrt_psd(M: FloatArray) -> FloatArray:
    """A factor ``L`` with ``L^T L = M`` (eigendecomposition; M symmetric PSD)."""
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    lam = np.clip(lam, 0.0, None)
    return np.asarray((V * np.sqrt(lam)).T, dtype=float)
