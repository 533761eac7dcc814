"""Deprecated alias of robmpc.transcription.cvxpy_export; removed in the next release."""

import warnings

from robmpc.transcription.cvxpy_export import CvxpyOCP, to_cvxpy

__all__ = ["CvxpyOCP", "to_cvxpy"]

warnings.warn(
    "robmpc.cvxpy_export is deprecated: import from robmpc.transcription "
    "(robmpc.transcription.cvxpy_export); the alias is removed in the next release",
    DeprecationWarning,
    stacklevel=2,
)
