"""Deprecated alias of :mod:`robmpc.tubes`; removed in the next release.

Import the tubes and the offline tube design from :mod:`robmpc.tubes` instead.
"""

from __future__ import annotations

import warnings

import robmpc.tubes
from robmpc.tubes import *  # noqa: F403  (the public names are listed once, in robmpc.tubes)

warnings.warn(
    "robmpc.tightening is deprecated and will be removed in the next release; import from "
    "robmpc.tubes instead",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = robmpc.tubes.__all__
