"""Exceptions raised by robmpc.

Every error that robmpc raises on purpose is a :class:`RobMPCError`. Errors caused by bad
input are also :class:`ValueError` (or :class:`TypeError`) so that generic code catching the
builtin classes keeps working. Numerical outcomes of a solve (infeasible, iteration limit,
inaccurate) are *not* exceptions by default: they come back as a :class:`robmpc.Status` on the
result, and ``raise_for_status()`` / ``check=True`` turns them into :class:`SolveError`.

Public names
------------
:class:`RobMPCError`
    Base class of every exception robmpc raises on purpose.
:class:`DimensionError`, :class:`ValidationError` (both :class:`ValueError`)
    A wrong shape, or an invalid value (not symmetric, not PSD/PD, out of range).
:class:`ModelError`, :class:`IntervalError` (:class:`ValueError`)
    An ill-posed model (wrong shape, NaN or inf from a model function); an expression that
    cannot be enclosed in interval arithmetic (:mod:`robmpc.interval`).
:class:`SetError`, :class:`TighteningError` (:class:`ValueError`)
    An empty, unbounded or unusable set; a tightening that left an empty set.
:class:`OptionError` (:class:`TypeError`)
    An unknown keyword, misspelled option or option of the wrong type.
:class:`EstimationError` (:class:`ValueError`)
    Bad input to an estimator.
:class:`BackendNotFound` (:class:`LookupError`)
    The requested solver backend is unknown or not installed.
:class:`BackendError` (:class:`RuntimeError`)
    A solver raised; its exception is chained as ``__cause__``.
:class:`SolveError`, :class:`InfeasibleError` (:class:`RuntimeError`)
    A non-success (resp. infeasible) status where the caller asked for an error; carries
    ``status``.
:class:`RobMPCWarning`, :class:`SolverFailureWarning` (:class:`UserWarning`)
    Base class of robmpc's warnings; a controller that keeps applying its fallback because
    its solves keep failing (issued once per controller).
"""

from __future__ import annotations

__all__ = [
    "BackendError",
    "BackendNotFound",
    "DimensionError",
    "EstimationError",
    "InfeasibleError",
    "IntervalError",
    "ModelError",
    "OptionError",
    "RobMPCError",
    "RobMPCWarning",
    "SetError",
    "SolveError",
    "SolverFailureWarning",
    "TighteningError",
    "ValidationError",
]


class RobMPCError(Exception):
    """Base class of every exception robmpc raises on purpose."""


class DimensionError(RobMPCError, ValueError):
    """An array argument has the wrong shape, or shapes of several arguments disagree."""


class ValidationError(RobMPCError, ValueError):
    """A value (not a shape) is invalid: not symmetric, not PSD/PD, not positive, out of range."""


class ModelError(RobMPCError, ValueError):
    """A model is ill-posed: a model function returns the wrong shape, NaN or inf, ..."""


class IntervalError(ModelError):
    """An expression cannot be evaluated (or enclosed) in interval arithmetic (robmpc.interval)."""


class SetError(RobMPCError, ValueError):
    """A set is empty, unbounded or otherwise unusable where a proper set is needed."""


class TighteningError(SetError):
    """Tightening left an empty set: the disturbance is too large for the constraints."""


class OptionError(RobMPCError, TypeError):
    """An unknown keyword, misspelled option or option of the wrong type."""


class EstimationError(RobMPCError, ValueError):
    """Bad input to an estimator (non-PD shape, non-positive noise bound, wrong data shape)."""


class BackendNotFound(RobMPCError, LookupError):
    """The requested solver backend is unknown or not installed."""


class BackendError(RobMPCError, RuntimeError):
    """A solver raised an exception; the original exception is chained as ``__cause__``."""


class SolveError(RobMPCError, RuntimeError):
    """A solve ended with a non-success status and the caller asked for an error.

    Attributes
    ----------
    status : robmpc.Status
        The status the solver ended with.
    """

    def __init__(self, message: str, status: object = None) -> None:
        super().__init__(message)
        self.status = status


class InfeasibleError(SolveError):
    """The problem was reported (primal) infeasible and the caller asked for an error."""


class RobMPCWarning(UserWarning):
    """Base class of every warning robmpc issues."""


class SolverFailureWarning(RobMPCWarning):
    """A controller's solves keep failing and it keeps applying its fallback.

    Issued once per controller; the message names the solver, the last status and how to
    change the solver or its preset.
    """
