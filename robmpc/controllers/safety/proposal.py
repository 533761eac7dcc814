"""The input proposal of a safety filter: a feedback law ``x -> u_L`` or a value per step.

A *proposal* is whatever input a learned policy, a human operator or an aggressive controller
would like to apply. :func:`check_proposal_law` checks the law given to the filter at
construction; :func:`evaluate_proposal` turns the law (or a value passed to one step) into the
vector ``u_L`` the filter problem is built around. Both raise robmpc errors that name the
argument.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.exceptions import DimensionError, RobMPCError, ValidationError

__all__ = ["check_proposal_law", "evaluate_proposal"]

FloatArray = NDArray[np.float64]

ProposalLaw = Callable[[FloatArray], Any]


def check_proposal_law(proposal: Any) -> ProposalLaw | None:
    """``proposal`` if it is a feedback law ``x -> u`` (or None); else a ValidationError.

    Parameters
    ----------
    proposal : callable or None
        The law ``u_L = proposal(x)``.

    Returns
    -------
    callable or None

    Raises
    ------
    ValidationError
        ``proposal`` is not callable (an array, say): a fixed input is passed per step with
        ``step(x, proposal=u)``, or as the law ``lambda x: u``.
    """
    if proposal is None or callable(proposal):
        return proposal
    raise ValidationError(
        f"proposal must be a callable x -> u (a policy, an operator, a controller), got "
        f"{type(proposal).__name__}; pass a fixed input per step with step(x, proposal=u) "
        "or give the law lambda x: u"
    )


def evaluate_proposal(proposal: Any, x: FloatArray, nu: int, name: str = "proposal") -> FloatArray:
    """The proposed input ``u_L`` at the state ``x`` as a float vector of length ``nu``.

    Parameters
    ----------
    proposal : callable or array_like
        A law ``x -> u`` (called with a copy of ``x``) or the input itself; a scalar is
        accepted for ``nu = 1``.
    x : (nx,) ndarray
        The measured state.
    nu : int
        Number of inputs.
    name : str
        Name of the argument in messages.

    Returns
    -------
    (nu,) ndarray

    Raises
    ------
    DimensionError
        The proposal (or what the law returned) does not have ``nu`` entries.
    ValidationError
        It is not numeric or not finite, or the law raised a non-robmpc exception.
    """
    if callable(proposal):
        try:
            value = proposal(np.array(x, dtype=float))
        except RobMPCError:
            raise
        except Exception as exc:
            raise ValidationError(
                f"{name}: the proposal law raised {type(exc).__name__} at x = "
                f"{np.array2string(np.asarray(x), precision=4)}: {exc}"
            ) from exc
        where = f"{name}(x) at x = {np.array2string(np.asarray(x), precision=4)}"
    else:
        value = proposal
        where = name
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValidationError(
            f"{where} must be a numeric input vector of length nu = {nu}, got "
            f"{type(value).__name__}"
        ) from exc
    if arr.ndim == 0 and nu == 1:
        arr = arr.reshape(1)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.shape != (nu,):
        raise DimensionError(
            f"{where} must be an input vector of shape ({nu},), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValidationError(f"{where} must be finite, got {arr}")
    return np.array(arr, dtype=float)
