"""Deprecated alias of robmpc.controllers.sqp.globalization; removed in the next release."""

import warnings

from robmpc.controllers.sqp.globalization import elastic_weight, update_penalties

warnings.warn(
    "robmpc.controllers.sqp_globalization is deprecated and will be removed in the next "
    "release; import from robmpc.controllers.sqp.globalization",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = ["elastic_weight", "update_penalties"]
