"""Names for blocks of a program's decision vector (:class:`Layout`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.exceptions import DimensionError, ValidationError

__all__ = ["Layout"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class _Block:
    slice: slice
    shape: tuple[int, ...]


class Layout:
    """Names for blocks of the decision vector.

    Examples
    --------
    >>> lay = Layout()
    >>> xs = lay.add("states", (3, 2))     # slice(0, 6)
    >>> us = lay.add("inputs", (2, 1))     # slice(6, 8)
    >>> lay.size
    8
    >>> lay.unpack(np.arange(8.0))["states"].shape
    (3, 2)
    """

    __slots__ = ("_blocks", "_size")

    def __init__(self) -> None:
        self._blocks: dict[str, _Block] = {}
        self._size = 0

    def add(self, name: str, shape: int | Sequence[int]) -> slice:
        """Append a block ``name`` of the given shape; return its slice in the vector."""
        if not isinstance(name, str) or not name:
            raise ValidationError("a layout block name must be a non-empty string")
        if name in self._blocks:
            raise ValidationError(f"layout block {name!r} already exists")
        shp: tuple[int, ...]
        if isinstance(shape, (int, np.integer)):
            shp = (int(shape),)
        else:
            shp = tuple(int(s) for s in shape)
        if any(s < 0 for s in shp):
            raise DimensionError(f"layout block {name!r} has a negative dimension {shp}")
        size = int(np.prod(shp)) if shp else 1
        sl = slice(self._size, self._size + size)
        self._blocks[name] = _Block(sl, shp)
        self._size += size
        return sl

    def slice(self, name: str) -> slice:
        """Slice of block ``name``."""
        try:
            return self._blocks[name].slice
        except KeyError:
            raise KeyError(f"no layout block {name!r}; blocks: {list(self._blocks)}") from None

    def shape(self, name: str) -> tuple[int, ...]:
        """Shape of block ``name``."""
        return self._blocks[name].shape

    @property
    def size(self) -> int:
        """Total length of the decision vector."""
        return self._size

    @property
    def names(self) -> list[str]:
        """Block names in order."""
        return list(self._blocks)

    def unpack(self, x: ArrayLike) -> dict[str, FloatArray]:
        """Split ``x`` (length :attr:`size`) into ``{name: block reshaped}`` (views)."""
        xv = np.asarray(x, dtype=float)
        if xv.shape != (self._size,):
            raise DimensionError(f"x must have shape ({self._size},), got {xv.shape}")
        return {k: xv[b.slice].reshape(b.shape) for k, b in self._blocks.items()}

    def pack(self, values: Mapping[str, ArrayLike], fill: float = 0.0) -> FloatArray:
        """Inverse of :meth:`unpack`; missing blocks are filled with ``fill``."""
        out = np.full(self._size, float(fill))
        for k, v in values.items():
            b = self._blocks[k]
            arr = np.asarray(v, dtype=float)
            if arr.size != b.slice.stop - b.slice.start:
                raise DimensionError(f"block {k!r} needs shape {b.shape}, got {arr.shape}")
            out[b.slice] = arr.reshape(-1)
        return out

    def __contains__(self, name: object) -> bool:
        return name in self._blocks

    def __len__(self) -> int:
        return len(self._blocks)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}{b.shape}" for k, b in self._blocks.items())
        return f"Layout({inner}; size={self._size})"
