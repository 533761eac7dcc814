"""Deprecated alias of robmpc.transcription.linearized and robmpc.transcription.condensed;
removed in the next release."""

import warnings

from robmpc.transcription.condensed import CondensedLinearizedQP
from robmpc.transcription.linearized import LinearizedQP, PatternBuilder

__all__ = ["CondensedLinearizedQP", "LinearizedQP", "PatternBuilder"]

warnings.warn(
    "robmpc.sl_transcribe is deprecated: import from robmpc.transcription "
    "(robmpc.transcription.linearized, robmpc.transcription.condensed); "
    "the alias is removed in the next release",
    DeprecationWarning,
    stacklevel=2,
)
