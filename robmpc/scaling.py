"""Deprecated alias of robmpc.controllers.sqp.scaling; removed in the next release."""

import warnings

from robmpc.controllers.sqp.scaling import VariableScaling, box_half_widths, variable_scaling

warnings.warn(
    "robmpc.scaling is deprecated and will be removed in the next release; import from "
    "robmpc.controllers.sqp.scaling",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = ["VariableScaling", "box_half_widths", "variable_scaling"]
