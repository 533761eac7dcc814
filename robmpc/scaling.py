r"""Variable scaling of a nonlinear OCP: typical magnitudes of the states and inputs.

A model written in physical units (a concentration in mol/L next to a temperature in K) gives
an SQP whose step norms, feasibility measure, merit function and QP data mix numbers of very
different size. The successive-linearization QP is solved in the scaled variables

.. math::

    \tilde x = D_x^{-1} (x - o_x),\qquad \tilde u = D_u^{-1} (u - o_u),\qquad
    D_x = \mathrm{diag}(s_x),\ D_u = \mathrm{diag}(s_u),

with the dynamics rows divided by :math:`s_x` as well, so that a change of units
:math:`x \mapsto T x + t` with diagonal :math:`T` (and the constraint sets, references and
weights transformed with it) leaves the scaled QP, and hence the SQP iterates, tolerances and
iteration counts, unchanged. The offsets matter for solvers with relative stopping criteria
(Clarabel, OSQP): a temperature of 350 K is not a deviation of 0. This is the variable
scaling of the SQP literature (Gill, Murray & Wright, *Practical Optimization*, 1981, §8.7;
Betts, *Practical Methods for Optimal Control Using Nonlinear Programming*, 2nd ed., SIAM
2010, §1.16), with the scales taken from the problem data as IPOPT's automatic scaling takes
them from the gradients (Wächter & Biegler, *Math. Program.* 106:25-57, 2006, §3.8).

Scale of component ``i`` (first rule that gives a positive finite number):

1. the half-width of the bounding box of the constraint set in that component (exact, by two
   LPs on ``F x <= f``);
2. the largest magnitude of that component's reference over the horizon;
3. one.

Offset of component ``i``: the centre of the bounding box when it is bounded on both sides,
otherwise the reference at the last stage.

Rule 1 and the offsets transform with the units (a box ``[300, 400]`` K has half-width 50 K
and centre 350 K; the same box in scaled units ``[-5, 5]`` has half-width 5 and centre 0),
which is what makes the iteration counts independent of the units. Rule 2 does not follow a
shift of the origin; give the scales explicitly (``SQPSettings(scaling=(x_scale, u_scale,
x_offset, u_offset))``) for unbounded components whose origin is arbitrary.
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
    """Scales and offsets of the states and inputs (``x = x_offset + x_scale * x_tilde``).

    Attributes
    ----------
    x_scale, u_scale : ndarray
        Positive, finite.
    source : str
        ``"auto"`` (from the sets and references), ``"user"`` or ``"none"`` (all ones).
    x_offset, u_offset : ndarray
        Finite (zeros for ``"none"``).
    """

    x_scale: FloatArray
    u_scale: FloatArray
    source: str
    x_offset: FloatArray
    u_offset: FloatArray

    @property
    def is_identity(self) -> bool:
        """All scales are one."""
        return bool(np.all(self.x_scale == 1.0) and np.all(self.u_scale == 1.0))


def box_half_widths(
    F: FloatArray | None, f: FloatArray | None, n: int
) -> tuple[FloatArray, FloatArray]:
    """Half-widths and centres of the bounding box of ``{z : F z <= f}`` per component.

    ``inf`` half-width (and nan centre) where a component is unbounded on a side. Axis-aligned
    rows give the box directly; otherwise two LPs per component (HiGHS). An empty or failed
    LP counts as unbounded (the caller falls back).
    """
    out = np.full(n, math.inf)
    mid = np.full(n, math.nan)
    if F is None or f is None or F.shape[0] == 0:
        return out, mid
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
        ok = np.isfinite(w) & (w > 0)
        return np.where(ok, w, math.inf), np.where(ok, 0.5 * (hi + lo), math.nan)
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
            mid[j] = 0.5 * (vals[0] + vals[1])
    return out, mid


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
    """The scaling of a :class:`robmpc.OCP` for a setting.

    ``setting``: ``"auto"`` (the rules of the module docstring), ``"none"``,
    ``(x_scale, u_scale)`` (zero offsets) or ``(x_scale, u_scale, x_offset, u_offset)``.
    """
    nx, nu = int(ocp.nx), int(ocp.nu)
    usage = (
        "scaling must be 'auto', 'none', (x_scale, u_scale) or "
        "(x_scale, u_scale, x_offset, u_offset)"
    )
    if isinstance(setting, str):
        if setting == "none":
            return VariableScaling(np.ones(nx), np.ones(nu), "none", np.zeros(nx), np.zeros(nu))
        if setting != "auto":
            raise OptionError(f"{usage}, got {setting!r}")
        sx, ox = box_half_widths(ocp.F, ocp.f, nx)
        su, ou = box_half_widths(ocp.G, ocp.g, nu)
        for s, o, ref in (
            (sx, ox, ocp.state_reference),
            (su, ou, ocp.input_reference),
        ):
            refs = np.asarray(ref, dtype=float)
            r = np.max(np.abs(refs), axis=0)
            bad = ~np.isfinite(s)
            s[bad] = np.where(r[bad] > 0, r[bad], 1.0)
            o[bad] = refs[-1][bad]
        return VariableScaling(sx, su, "auto", ox, ou)
    if not (isinstance(setting, tuple | list) and len(setting) in (2, 4)):
        raise OptionError(f"{usage}, got {setting!r}")
    parts = list(setting)
    sx = _check_scale("scaling[0] (x_scale)", parts[0], nx)
    su = _check_scale("scaling[1] (u_scale)", parts[1], nu)
    ox, ou = np.zeros(nx), np.zeros(nu)
    if len(parts) == 4:
        ox = _check_offset("scaling[2] (x_offset)", parts[2], nx)
        ou = _check_offset("scaling[3] (u_offset)", parts[3], nu)
    return VariableScaling(sx, su, "user", ox, ou)


def _check_offset(name: str, value: ArrayLike, n: int) -> FloatArray:
    try:
        o = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise OptionError(f"{name} must be a vector of {n} finite numbers, got {value!r}") from None
    if o.size == 1 and n != 1:
        o = np.full(n, float(o[0]))
    if o.size != n or not np.all(np.isfinite(o)):
        raise OptionError(f"{name} must be {n} finite numbers, got {value!r}")
    return o
