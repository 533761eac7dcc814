r"""A CasADi SX graph evaluated with numpy operations (for interval certificates).

:class:`SXGraphFunction` replays the instruction list of an SX ``Function`` with numpy
operators and ufuncs, so the same expression runs on float arrays and on robmpc's
:class:`~robmpc.interval.Interval` and :class:`~robmpc.interval.Jet` arrays. Each instruction
``w_o = op(w_a, w_b)`` of the graph becomes the numpy operation of ``op`` applied to whole
columns (``x[..., i]``), so a batch of ``k`` points costs one numpy call per instruction.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robmpc.exceptions import ModelError

_casadi_module: Any
try:  # the optional dependency robmpc[casadi]: this module imports without it
    import casadi as _casadi_module
except ImportError:  # pragma: no cover - depends on the environment
    _casadi_module = None

__all__ = ["SXGraphFunction", "import_casadi"]


def import_casadi() -> Any:
    """The casadi module, or an ImportError that says how to install it."""
    if _casadi_module is None:  # pragma: no cover - depends on the environment
        raise ImportError(
            "CasADi models need casadi: pip install 'robmpc[casadi]' (or pip install casadi)"
        )
    return _casadi_module


# ----------------------------------------------------------------------------------------------
# the SX graph on numpy-like arrays (interval certificates)
# ----------------------------------------------------------------------------------------------


def _sx_ops(ca: Any) -> dict[int, Any]:
    """CasADi operation codes -> numpy implementations (elementwise, on any array-like)."""
    return {
        ca.OP_ADD: lambda a, b: a + b,
        ca.OP_SUB: lambda a, b: a - b,
        ca.OP_MUL: lambda a, b: a * b,
        ca.OP_DIV: lambda a, b: a / b,
        ca.OP_NEG: lambda a: -a,
        ca.OP_EXP: np.exp,
        ca.OP_LOG: np.log,
        ca.OP_POW: lambda a, b: a**b,
        ca.OP_CONSTPOW: lambda a, b: a**b,
        ca.OP_SQRT: np.sqrt,
        ca.OP_SQ: np.square,
        ca.OP_TWICE: lambda a: 2.0 * a,
        ca.OP_SIN: np.sin,
        ca.OP_COS: np.cos,
        ca.OP_TAN: np.tan,
        ca.OP_ATAN: np.arctan,
        ca.OP_TANH: np.tanh,
        ca.OP_SINH: np.sinh,
        ca.OP_COSH: np.cosh,
        ca.OP_FABS: np.abs,
        ca.OP_FMAX: np.maximum,
        ca.OP_FMIN: np.minimum,
        ca.OP_INV: lambda a: 1.0 / a,
        ca.OP_ASSIGN: lambda a: a,
    }


class SXGraphFunction:
    r"""A CasADi SX ``Function`` ``(x, u) -> y`` evaluated with numpy operations.

    A matrix output (``nx x ntheta``) comes back with shape ``(..., nx, ntheta)``. Walks the
    function's instruction list (``Function.instruction_id`` and friends) and applies
    the numpy operation of each instruction to the columns ``x[..., i]``, ``u[..., j]``, then
    stacks the outputs with :func:`numpy.stack` (``axis=-1``). Because only operators and numpy
    ufuncs are used, it runs on float arrays of any batch shape and on
    :class:`robmpc.interval.Interval` / :class:`~robmpc.interval.Jet` arrays: this is what the
    interval-arithmetic certificates evaluate.

    Raises
    ------
    robmpc.exceptions.IntervalError
        (from the interval code) for operations without an enclosure on intervals.
    ModelError
        For a CasADi operation that has no numpy counterpart here (``if_else``, comparisons,
        ...): certify with the numpy model instead.
    """

    def __init__(self, fun: Any, name: str) -> None:
        ca = import_casadi()
        self.name = name
        self.__name__ = name
        self._ops = _sx_ops(ca)
        self._op_names = {
            getattr(ca, a): a
            for a in dir(ca)
            if a.startswith("OP_") and isinstance(getattr(ca, a), int)
        }
        self._ca = ca
        self._n_out = int(fun.nnz_out(0))
        if self._n_out != int(fun.numel_out(0)):
            raise ModelError(f"{name}: the output must be dense (casadi.densify)")
        self._rows, self._cols = int(fun.size1_out(0)), int(fun.size2_out(0))
        prog = []
        for k in range(fun.n_instructions()):
            op = int(fun.instruction_id(k))
            prog.append(
                (
                    op,
                    list(fun.instruction_input(k)),
                    list(fun.instruction_output(k)),
                    float(fun.instruction_constant(k)) if op == ca.OP_CONST else 0.0,
                )
            )
        self._prog = prog
        self._n_work = int(fun.sz_w())

    def __call__(self, x: Any, u: Any) -> Any:
        ca = self._ca
        w: list[Any] = [None] * max(self._n_work, 1)
        outs: list[Any] = [None] * self._n_out
        args = (x, u)
        for op, ins, outs_idx, const in self._prog:
            if op == ca.OP_INPUT:
                w[outs_idx[0]] = args[ins[0]][..., ins[1]]
            elif op == ca.OP_OUTPUT:
                outs[outs_idx[1]] = w[ins[0]]
            elif op == ca.OP_CONST:
                w[outs_idx[0]] = const
            else:
                fn = self._ops.get(op)
                if fn is None:
                    raise ModelError(
                        f"{self.name}: the CasADi operation {self._op_names.get(op, op)} has no "
                        "numpy/interval counterpart; certify with the numpy model "
                        "(interval_f=) or use method='sampled'"
                    )
                w[outs_idx[0]] = fn(*(w[i] for i in ins))
        zero = None
        cols = []
        for o in outs:
            if o is None or np.ndim(o) == 0:  # a constant output: broadcast over the batch
                if zero is None:
                    zero = 0.0 * x[..., 0]
                o = zero + (0.0 if o is None else o)
            cols.append(o)
        if self._cols == 1 or self._rows == 1:
            return np.stack(cols, axis=-1)
        # a matrix output (the regressor G): nonzeros are column-major
        r = self._rows
        rows = [np.stack(cols[i::r], axis=-1) for i in range(r)]
        return np.stack(rows, axis=-2)
