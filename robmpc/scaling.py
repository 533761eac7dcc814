r"""Variable scaling of a nonlinear OCP: typical magnitudes of the states and inputs.

A model written in physical units (a concentration in mol/L next to a temperature in K) gives
an SQP whose step norms, feasibility measure, merit function and QP data mix numbers of very
different size. The successive-linearization QP is solved in the scaled variables

.. math::

    \tilde x = D_x^{-1} x,\qquad \tilde u = D_u^{-1} u,\qquad
    D_x = \mathrm{diag}(s_x),\ D_u = \mathrm{diag}(s_u),

with the dynamics rows divided by :math:`s_x` as well, so that a change of units
:math:`x \mapsto T x + t` with diagonal :math:`T` (and the constraint sets, references and
weights transformed with it) leaves the scaled QP, and hence the SQP iterates, tolerances and
iteration counts, unchanged. This is the variable scaling of the SQP literature (Gill,
Murray & Wright, *Practical Optimization*, 1981, §8.7; Betts, *Practical Methods for Optimal
Control Using Nonlinear Programming*, 2nd ed., SIAM 2010, §1.16), with the scales taken from
the problem data as IPOPT's automatic scaling takes them from the gradients (Wächter &
Biegler, *Math. Program.* 106:25-57, 2006, §3.8).

Scale of component ``i`` (first rule that gives a positive finite number):

1. the half-width of the bounding box of the constraint set in that component (exact, by two
   LPs on ``F x <= f``);
2. the largest magnitude of that component's reference over the horizon;
3. one.

Rule 1 transforms with the units (a box ``[300, 400]`` K has half-width 50 K, the same box
in scaled units ``[-5, 5]`` half-width 5), which is what makes the iteration counts
independent of the units. Rule 2 does not follow a shift of the origin; give the scales
explicitly (``SQPSettings(scaling=(x_scale, u_scale))``) for unbounded components whose
origin is arbitrary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import OptionError

__all__ = ["VariableScaling", "box_half_widths", "variable_scaling"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class VariableScaling:
    """Scales ``s_x (nx,)``, ``s_u (nu,)`` of the states and inputs (``x = s_x * x_tilde``).

    Attributes
    ----------
    x_scale, u_scale : ndarray
        Positive, finite.
    source : str
        ``"auto"`` (from the sets and references), ``"user"`` or ``"none"`` (all ones).
    """

    x_scale: FloatArray
    u_scale: FloatArray
    source: str

    @property
    def is_identity(self) -> bool:
        """All scales are one."""
        return bool(np.all(self.x_scale == 1.0) and np.all(self.u_scale == 1.0))


def box_half_widths(F: FloatArray | None, f: FloatArray | None, n: int) -> FloatArray:
    """Half-widths of the bounding box of ``{z : F z <= f}`` per component (inf: unbounded).

    Axis-aligned rows give the box directly; otherwise two LPs per component (HiGHS). An
    empty or failed LP gives ``inf`` for that component (the caller falls back).
    """
    out = np.full(n, math.inf)
    if F is None or f is None or F.shape[0] == 0:
        return out
    F = np.asarray(F, dtype=float)
    f = np.asarray(f, dtype=float)
    nnz = np.count_nonzero(F, axis=1)
    if np.all(nnz == 1):  # a box: read the bounds off the rows
        hi = np.full(n, math.inf)
        lo = np.full(n, -math.inf)
        for row, b in zip(F, f):
            j = int(np.flatnonzero(row)[0])
            if row[j] > 0:
                hi[j] = min(hi[j], b / row[j])
            else:
                lo[j] = max(lo[j], b / row[j])
        w = 0.5 * (hi - lo)
        return np.where(np.isfinite(w) & (w > 0), w, math.inf)
    from scipy.optimize import linprog

    for j in range(n):
        c = np.zeros(n)
        c[j] = 1.0
        vals = []
        for sgn in (1.0, -1.0):
            res = linprog(-sgn * c, A_ub=F, b_ub=f, bounds=[(None, None)] * n, method="highs")
            vals.append(sgn * -res.fun if res.status == 0 else math.nan)
        w = 0.5 * (vals[0] - vals[1])
        if math.isfinite(w) and w > 0:
            out[j] = w
    return out


def _check_scale(name: str, value: ArrayLike, n: int) -> FloatArray:
    try:
        s = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise OptionError(
            f"{name} must be a vector of {n} positive numbers, got {value!r}"
        ) from None
    if s.size == 1 and n != 1:
        s = np.full(n, float(s[0]))
    if s.size != n or not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise OptionError(
            f"{name} must be {n} positive finite numbers (typical magnitudes of the "
            f"components), got {value!r}"
        )
    return s


def variable_scaling(ocp: Any, setting: Any = "auto") -> VariableScaling:
    """The scaling of a :class:`robmpc.NonlinearOCP` for the setting ``"auto"``, ``"none"``
    or ``(x_scale, u_scale)`` (see the module docstring for the rules of ``"auto"``)."""
    nx, nu = int(ocp.nx), int(ocp.nu)
    if isinstance(setting, str):
        if setting == "none":
            return VariableScaling(np.ones(nx), np.ones(nu), "none")
        if setting != "auto":
            raise OptionError(
                f"scaling must be 'auto', 'none' or (x_scale, u_scale), got {setting!r}"
            )
        sx = box_half_widths(ocp.F, ocp.f, nx)
        su = box_half_widths(ocp.G, ocp.g, nu)
        for s, ref in ((sx, ocp.state_reference), (su, ocp.input_reference)):
            r = np.max(np.abs(np.asarray(ref, dtype=float)), axis=0)
            bad = ~np.isfinite(s)
            s[bad] = np.where(r[bad] > 0, r[bad], 1.0)
        return VariableScaling(sx, su, "auto")
    if not (isinstance(setting, tuple | list) and len(setting) == 2):
        raise OptionError(f"scaling must be 'auto', 'none' or (x_scale, u_scale), got {setting!r}")
    return VariableScaling(
        _check_scale("scaling[0] (x_scale)", setting[0], nx),
        _check_scale("scaling[1] (u_scale)", setting[1], nu),
        "user",
    )
