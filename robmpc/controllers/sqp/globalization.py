r"""Globalization of the Gauss-Newton SQP of :class:`robmpc.SuccessiveLinearizationMPC`.

The merit function, the penalty update and the elastic mode used by
:func:`robmpc.controllers.sqp.iteration.sqp_iterate`; the derivations are in
docs/theory.md §6.4.

Merit function
--------------
The line search works on the l1 exact penalty function with one penalty per constraint row,

.. math::

    \phi_\nu(y) = J(y) + \sum_i \nu_i\, v_i(y),

where :math:`v_i` is the violation of row :math:`i` (an equality :math:`|c_i(y)|`, an
inequality its excess over the bound). If :math:`d` solves the QP with multipliers
:math:`\lambda` and :math:`\nu_i \ge |\lambda_i|`, then the directional derivative satisfies
:math:`D\phi_\nu(y; d) \le \nabla J^\top d - \sum_i \nu_i v_i \le -d^\top H d` (the
componentwise form of Nocedal & Wright, *Numerical Optimization*, 2nd ed., Thm. 18.2), so
:math:`d` is a descent direction. One penalty per row rather than one number
:math:`\nu \ge \|\lambda\|_\infty` for all rows is Powell's choice (M. J. D. Powell, "A fast
algorithm for nonlinearly constrained optimization calculations", *Numerical Analysis Dundee
1977*, LNM 630, 1978) and makes the merit function invariant to the scaling of each row: a
row multiplied by :math:`s` has its multiplier divided by :math:`s`. With a single penalty the
largest multiplier (of a row in mol/L, say) sets the price of a violation in K, and the line
search takes tiny steps.

Penalty update (:func:`update_penalties`): Powell's
:math:`\nu_i \leftarrow \max(\kappa|\lambda_i|, \tfrac12(\nu_i + \kappa|\lambda_i|))` with the
safety factor :math:`\kappa` (``SQPSettings.penalty_factor``), which lets a penalty come down
again once the multiplier has; the line search stays a descent method for the current
:math:`\nu` in every iteration. Its known weakness, cycling when the penalties decrease
(Chamberlain, Powell, Lemaréchal & Pedersen, "The watchdog technique for forcing convergence in
algorithms for constrained optimization", *Math. Programming Study* 16:1-17, 1982), is
guarded in :class:`SuccessiveLinearizationMPC` by switching to the monotone update
:math:`\nu_i \leftarrow \max(\nu_i, \kappa|\lambda_i|)` (Han 1977's setting, for which the
l1 line search converges globally) when half the iteration limit has passed without
convergence; ``SQPSettings(penalty_update="monotone")`` uses it from the start. (The watchdog
itself, a non-monotone acceptance of full steps, and second-order corrections are not
implemented: with per-row penalties and the variable scaling of
:mod:`robmpc.controllers.sqp.scaling` the iteration takes full steps after a few iterations.)

Elastic mode
------------
When the QP linearized at the iterate is infeasible while the nonlinear problem is not (a cold
start far from the feasible trajectories), the state and terminal rows are relaxed by slacks
with an l1 penalty, :math:`F x_k - \sigma_k \le f`, cost :math:`\rho \mathbf 1^\top\sigma`,
and the step of that QP is used with the merit penalty :math:`\nu_i \ge \rho` on the relaxed
rows: the Sl1QP of R. Fletcher, "An l1 penalty method for nonlinear constraints", in
*Numerical Optimization 1984*, SIAM 1985, pp. 26-40, and the elastic mode of SNOPT (Gill,
Murray & Saunders, *SIAM Review* 47(1):99-131, 2005, §6.2); Nocedal & Wright §18.5. The
elastic QP is built lazily on the first infeasible QP and solved only when the plain one is
infeasible; as soon as a plain QP is feasible again the iteration continues with it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["elastic_weight", "update_penalties"]

FloatArray = NDArray[np.float64]


def update_penalties(
    nu: FloatArray, lam: FloatArray | None, factor: float, monotone: bool
) -> FloatArray:
    r"""Penalties per row after a QP with multipliers ``lam`` (see the module docstring).

    Parameters
    ----------
    nu : (m,) ndarray
        Current penalties (nonnegative).
    lam : (m,) ndarray or None
        QP multipliers of the rows (None: no information, penalties kept).
    factor : float
        Safety factor :math:`\kappa > 1` over :math:`|\lambda_i|`.
    monotone : bool
        ``True``: :math:`\nu_i \leftarrow \max(\nu_i, \kappa|\lambda_i|)`; ``False``: Powell's
        average :math:`\max(\kappa|\lambda_i|, (\nu_i + \kappa|\lambda_i|)/2)`.

    Returns
    -------
    (m,) ndarray
        New penalties, each :math:`\ge \kappa|\lambda_i|` (so the QP step is a descent
        direction of the merit function).
    """
    if lam is None or lam.size != nu.size:
        return nu
    need = factor * np.abs(lam)
    if monotone:
        return np.maximum(nu, need)
    return np.maximum(need, 0.5 * (nu + need))


def elastic_weight(nu: FloatArray, floor: float) -> float:
    r"""l1 weight :math:`\rho` of the elastic QP's slacks.

    It must exceed the multipliers the relaxed rows would have in the plain QP for the
    elastic step to be the plain one whenever that exists (Fletcher 1985): the largest
    current penalty (:math:`\ge \kappa|\lambda_i|` of the last feasible QP), at least
    ``floor`` (``SQPSettings.elastic_weight``).
    """
    cur = float(np.max(nu)) if nu.size else 0.0
    return max(cur, floor)
