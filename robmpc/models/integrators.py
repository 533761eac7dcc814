"""Explicit integrators for continuous-time models (classical RK4 with ``u`` held constant)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def rk4_step(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float, substeps: int = 1) -> Any:
    r"""Integrate ``dx/dt = f(x, u)`` over ``h * substeps`` with ``u`` held constant (RK4).

    Each substep of length ``h`` is the classical fourth-order Runge-Kutta step

    .. math::

        k_1 = f(x, u),\ k_2 = f(x + \tfrac h2 k_1, u),\ k_3 = f(x + \tfrac h2 k_2, u),\
        k_4 = f(x + h k_3, u),\quad x^+ = x + \tfrac h6 (k_1 + 2k_2 + 2k_3 + k_4).

    ``f`` is called on whatever arrays are passed (batches, complex perturbations).
    """
    for _ in range(substeps):
        k1 = f(x, u)
        k2 = f(x + 0.5 * h * k1, u)
        k3 = f(x + 0.5 * h * k2, u)
        k4 = f(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x
