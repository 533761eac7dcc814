"""Deprecated alias of robmpc.transcription.linear; removed in the next release."""

import warnings

from robmpc.transcription.linear import Transcription, merge_opposite_rows, transcribe

__all__ = ["Transcription", "merge_opposite_rows", "transcribe"]

warnings.warn(
    "robmpc.transcribe is deprecated: import from robmpc.transcription "
    "(robmpc.transcription.linear); the alias is removed in the next release",
    DeprecationWarning,
    stacklevel=2,
)
