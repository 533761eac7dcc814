"""Solver-independent status vocabulary.

Each backend maps its solver's own statuses onto :class:`Status`; the groups
(:attr:`Status.is_success`, :attr:`Status.is_infeasible`) are what controllers and studies
look at.

Public names: :class:`Status` and its named groups, frozensets of members that the hot paths
of the backends test membership against directly: ``SUCCESS`` (optimal, possibly inaccurate),
``INFEASIBLE``, ``UNBOUNDED`` (each possibly inaccurate), ``LIMIT`` (iteration or time limit)
and ``USABLE`` (``SUCCESS | LIMIT``: the statuses whose ``x`` and duals a backend returns).
"""

from __future__ import annotations

from enum import Enum

__all__ = ["INFEASIBLE", "LIMIT", "SUCCESS", "UNBOUNDED", "USABLE", "Status"]


class Status(str, Enum):
    """Outcome of a solve.

    Members
    -------
    OPTIMAL
        Converged to the requested tolerances.
    OPTIMAL_INACCURATE
        Converged to reduced tolerances only (still usable, counted as success).
    INFEASIBLE
        Primal infeasible (a certificate was found).
    UNBOUNDED
        Dual infeasible: the objective is unbounded below.
    MAX_ITER
        The iteration limit was hit before convergence.
    TIME_LIMIT
        The time limit was hit before convergence.
    NUMERICAL_ERROR
        The solver stopped on a numerical failure.
    NOT_SOLVED
        No solve has been attempted (or the solver returned no status at all).
    """

    OPTIMAL = "optimal"
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    INFEASIBLE = "infeasible"
    INFEASIBLE_INACCURATE = "infeasible_inaccurate"
    UNBOUNDED = "unbounded"
    UNBOUNDED_INACCURATE = "unbounded_inaccurate"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    NUMERICAL_ERROR = "numerical_error"
    NOT_SOLVED = "not_solved"

    @property
    def is_success(self) -> bool:
        """True for OPTIMAL and OPTIMAL_INACCURATE: ``x`` is a usable solution."""
        return self in SUCCESS

    @property
    def is_infeasible(self) -> bool:
        """True when the solver reported (possibly inaccurate) primal infeasibility."""
        return self in INFEASIBLE

    @property
    def is_unbounded(self) -> bool:
        """True when the solver reported (possibly inaccurate) dual infeasibility."""
        return self in UNBOUNDED

    @property
    def is_limit(self) -> bool:
        """True when an iteration or time limit stopped the solver."""
        return self in LIMIT


# The groups as module-level sets: a frozenset lookup is what the properties do, and the hot
# paths of the backends test membership directly (no property call on every solve).
#: OPTIMAL and OPTIMAL_INACCURATE: ``x`` is a usable solution
SUCCESS: frozenset[Status] = frozenset({Status.OPTIMAL, Status.OPTIMAL_INACCURATE})
#: primal infeasibility, possibly inaccurate
INFEASIBLE: frozenset[Status] = frozenset({Status.INFEASIBLE, Status.INFEASIBLE_INACCURATE})
#: dual infeasibility, possibly inaccurate
UNBOUNDED: frozenset[Status] = frozenset({Status.UNBOUNDED, Status.UNBOUNDED_INACCURATE})
#: an iteration or time limit stopped the solver
LIMIT: frozenset[Status] = frozenset({Status.MAX_ITER, Status.TIME_LIMIT})
#: statuses whose ``x`` (and duals) a backend returns: success or a limit
USABLE: frozenset[Status] = SUCCESS | LIMIT
