"""The double integrator of Mayne, Seron & Raković (2005), Section 4.1 (docs/theory.md §2.3)."""

from __future__ import annotations

import numpy as np

from robmpc.models import LinearModel
from robmpc.systems.base import ExampleSystem, _make

__all__ = ["double_integrator"]


def double_integrator(
    *,
    x1_bound: float | None = 10.0,
    w_bound: float = 0.1,
    horizon: int = 9,
) -> ExampleSystem:
    r"""Tube-MPC example of Mayne, Seron & Raković, *Automatica* 41(2):219-224, 2005.

    .. math::

        x^+ = \begin{bmatrix}1 & 1\\ 0 & 1\end{bmatrix} x
              + \begin{bmatrix}0.5\\ 1\end{bmatrix} u + w,

    with :math:`X = \{x : x_2 \le 2\}`, :math:`U = \{|u| \le 1\}`,
    :math:`W = \{\|w\|_\infty \le 0.1\}`, :math:`Q = I`, :math:`R = 0.01`, :math:`N = 9`,
    :math:`x_0 = (-5, -2)`.

    Parameters
    ----------
    x1_bound : float or None
        The paper constrains only :math:`x_2 \le 2`. By default the bound
        :math:`|x_1| \le 10` is **added** (as the public reproduction script does) so that X is
        compact, which invariant-set and feasible-region computations need. Pass ``None`` for
        the paper's unbounded X.
    w_bound : float
        :math:`\|w\|_\infty` bound (paper: 0.1).
    horizon : int
        Prediction horizon (paper: 9).
    """
    model = LinearModel([[1.0, 1.0], [0.0, 1.0]], [[0.5], [1.0]], dt=1.0)
    xb = np.inf if x1_bound is None else float(x1_bound)
    system: ExampleSystem = _make(
        name="double_integrator",
        model=model,
        x_lb=[-xb, -np.inf],
        x_ub=[xb, 2.0],
        u_lb=[-1.0],
        u_ub=[1.0],
        w_bound=w_bound,
        Q=np.eye(2),
        R=[[0.01]],
        horizon=horizon,
        x0=[-5.0, -2.0],
        initial_states={"near": [-1.0, 0.5], "far": [-5.0, -2.0], "cold": [6.0, 0.0]},
        steady_inputs={"cold": [0.0]},
        state_names=("position", "velocity"),
        state_units=("-", "-"),
        input_names=("u",),
        input_units=("-",),
        disturbance_meaning="additive on both discrete states, E = I, "
        f"|w|_inf <= {w_bound:g} (the paper's W)",
        open_loop_stable=False,
        # the paper's (A, B) is the exact zero-order hold of this continuous pair at dt = 1
        extra={"Ac": np.array([[0.0, 1.0], [0.0, 0.0]]), "Bc": np.array([[0.0], [1.0]])},
        description="double integrator x+ = [[1,1],[0,1]] x + [0.5,1]' u + w; X = {x2 <= 2}"
        + ("" if x1_bound is None else f" plus |x1| <= {xb:g} (added for compactness)")
        + f"; |u| <= 1; |w|_inf <= {w_bound:g}",
        reference="D. Q. Mayne, M. M. Seron, S. V. Raković, Robust model predictive control of "
        "constrained linear systems with bounded disturbances, Automatica 41(2):219-224, 2005, "
        "Section 4.1",
    )
    return system
