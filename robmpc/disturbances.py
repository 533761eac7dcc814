"""Disturbance samplers over sets, seeded by a :class:`numpy.random.Generator`.

Every sampler has ``dim`` and ``sample(rng, shape) -> array (*shape, dim)``, so a whole Monte
Carlo batch ``(runs, T, nw)`` is drawn in one vectorized call.

Public names
------------
:class:`DisturbanceSampler`
    The abstract base: ``dim``, ``sample(rng, shape)`` and ``sequence(steps, rng)``.
:class:`ZeroDisturbance`
    ``w = 0``.
:class:`UniformDisturbance`
    Uniform over ``W``. Exact (independent coordinates) when ``W`` is a box; otherwise
    rejection sampling from the bounding box of ``W`` (computed by support functions),
    vectorized in batches.
:class:`VertexDisturbance`
    A uniformly random vertex of ``W`` at each step (worst-case style excitation for
    polytopic ``W``).
:class:`FixedDisturbance`
    A given sequence ``(T, nw)``, the same for every run.
:func:`as_disturbance`
    A sampler from ``None`` (zero), an array ``(T, nw)`` (fixed) or a sampler, its dimension
    checked against ``nw``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix
from robmpc.exceptions import DimensionError, OptionError, SetError, ValidationError

__all__ = [
    "DisturbanceSampler",
    "FixedDisturbance",
    "UniformDisturbance",
    "VertexDisturbance",
    "ZeroDisturbance",
    "as_disturbance",
]

FloatArray = NDArray[np.float64]


def _shape(shape: int | tuple[int, ...]) -> tuple[int, ...]:
    if isinstance(shape, (int, np.integer)):
        return (int(shape),)
    return tuple(int(s) for s in shape)


def _rng(rng: np.random.Generator | None) -> np.random.Generator:
    if rng is None:
        return np.random.default_rng()
    if not isinstance(rng, np.random.Generator):
        raise ValidationError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got "
            f"{type(rng).__name__}"
        )
    return rng


class DisturbanceSampler(ABC):
    """Base class: ``sample(rng, shape)`` returns ``(*shape, dim)``."""

    dim: int

    @abstractmethod
    def sample(
        self, rng: np.random.Generator | None, shape: int | tuple[int, ...]
    ) -> FloatArray:  # pragma: no cover - abstract
        """Draw disturbances of shape ``(*shape, dim)``."""

    def sequence(self, steps: int, rng: np.random.Generator | None = None) -> FloatArray:
        """A sequence ``(steps, dim)``."""
        return self.sample(rng, (int(steps),))


class ZeroDisturbance(DisturbanceSampler):
    """``w = 0`` (nominal simulation).

    Parameters
    ----------
    dim : int or set
        The disturbance dimension ``nw``, or a disturbance set ``W`` (a Polytope, Ellipsoid,
        ...; its ``dim`` is used), as :class:`UniformDisturbance` and
        :class:`VertexDisturbance` take it.
    """

    def __init__(self, dim: Any) -> None:
        if hasattr(dim, "dim") and hasattr(dim, "support"):  # a set W
            dim = dim.dim
        integral = isinstance(dim, (int, np.integer)) or (
            isinstance(dim, (float, np.floating)) and float(dim).is_integer()
        )
        if isinstance(dim, (bool, np.bool_)) or not integral:
            raise DimensionError(
                "ZeroDisturbance(dim): dim must be the disturbance dimension nw (a nonnegative "
                f"integer, e.g. ZeroDisturbance(model.nw)) or a disturbance set W, got "
                f"{type(dim).__name__} {dim!r}"
            )
        if dim < 0:
            raise DimensionError(f"ZeroDisturbance(dim): dim must be >= 0, got {dim}")
        self.dim = int(dim)

    def sample(self, rng: np.random.Generator | None, shape: int | tuple[int, ...]) -> FloatArray:
        return np.zeros((*_shape(shape), self.dim))

    def __repr__(self) -> str:
        return f"ZeroDisturbance(dim={self.dim})"


def _bounding_box(W: Any) -> tuple[FloatArray, FloatArray]:
    n = int(W.dim)
    I = np.eye(n)
    ub = np.asarray(W.support(I), dtype=float)
    lb = -np.asarray(W.support(-I), dtype=float)
    if not (np.all(np.isfinite(ub)) and np.all(np.isfinite(lb))):
        raise SetError("the disturbance set must be bounded to sample from it")
    return lb, ub


def _is_box(W: Any, lb: FloatArray, ub: FloatArray, tol: float = 1e-9) -> bool:
    """True when ``W`` equals its bounding box (all box corners inside ``W``)."""
    n = lb.shape[0]
    if n > 12 or not hasattr(W, "contains"):
        return False
    corners = np.array(np.meshgrid(*[[0.0, 1.0]] * n, indexing="ij")).reshape(n, -1).T
    pts = lb + corners * (ub - lb)
    return bool(np.all(W.contains(pts, tol=tol * max(1.0, float(np.max(np.abs(pts)))))))


class UniformDisturbance(DisturbanceSampler):
    """Uniform distribution over a bounded set ``W`` (box: exact; else rejection).

    Parameters
    ----------
    W : set
        Needs ``dim``, ``support`` and ``contains`` (:class:`robmpc.Polytope`,
        :class:`robmpc.Ellipsoid`).
    max_batches : int
        Rejection-sampling batches before giving up (raises :class:`SetError`; happens only
        for nearly flat sets).
    """

    def __init__(self, W: Any, max_batches: int = 1000) -> None:
        if not hasattr(W, "support") or not hasattr(W, "dim"):
            raise SetError(f"W must be a set with dim and support, got {type(W).__name__}")
        self.W = W
        self.dim = int(W.dim)
        self.lb, self.ub = _bounding_box(W)
        self.is_box = _is_box(W, self.lb, self.ub)
        self.max_batches = int(max_batches)

    def sample(self, rng: np.random.Generator | None, shape: int | tuple[int, ...]) -> FloatArray:
        g = _rng(rng)
        shp = _shape(shape)
        total = int(np.prod(shp)) if shp else 1
        if self.is_box:
            out = g.uniform(self.lb, self.ub, size=(total, self.dim))
            return out.reshape(*shp, self.dim)
        got: list[FloatArray] = []
        have = 0
        batch = max(64, 2 * total)
        for _ in range(self.max_batches):
            cand = g.uniform(self.lb, self.ub, size=(batch, self.dim))
            keep = cand[np.asarray(self.W.contains(cand), dtype=bool)]
            got.append(keep)
            have += keep.shape[0]
            if have >= total:
                return np.vstack(got)[:total].reshape(*shp, self.dim)
        raise SetError(
            "UniformDisturbance: rejection sampling accepted too few points (is W flat?)"
        )

    def __repr__(self) -> str:
        return f"UniformDisturbance(dim={self.dim}, box={self.is_box})"


class VertexDisturbance(DisturbanceSampler):
    """A uniformly random vertex of a polytope ``W`` at each step (worst-case excitation).

    Parameters
    ----------
    W : Polytope or (k, nw) array_like
        The set (its ``vertices()`` are used) or the vertices themselves.
    """

    def __init__(self, W: Any) -> None:
        V = None
        if hasattr(W, "support") and hasattr(W, "dim") and int(W.dim) <= 12:
            lb, ub = _bounding_box(W)
            if _is_box(W, lb, ub):  # corners directly (no vertex enumeration)
                n = lb.shape[0]
                corners = np.array(np.meshgrid(*[[0.0, 1.0]] * n, indexing="ij"))
                V = lb + corners.reshape(n, -1).T * (ub - lb)
        if V is not None:
            pass
        elif hasattr(W, "vertices"):
            V = np.asarray(W.vertices(), dtype=float)
        else:
            V = as_matrix("W", W)
        if V.ndim != 2 or V.shape[0] == 0:
            raise SetError("VertexDisturbance needs at least one vertex")
        self.vertices = V
        self.dim = int(V.shape[1])

    def sample(self, rng: np.random.Generator | None, shape: int | tuple[int, ...]) -> FloatArray:
        g = _rng(rng)
        shp = _shape(shape)
        idx = g.integers(0, self.vertices.shape[0], size=shp)
        return self.vertices[idx]

    def __repr__(self) -> str:
        return f"VertexDisturbance(dim={self.dim}, vertices={self.vertices.shape[0]})"


class FixedDisturbance(DisturbanceSampler):
    """A fixed sequence ``(T, nw)``; ``sample(rng, (runs, T))`` repeats it for every run."""

    def __init__(self, values: ArrayLike) -> None:
        self.values = as_matrix("disturbance", values)
        self.dim = int(self.values.shape[1])

    def sample(self, rng: np.random.Generator | None, shape: int | tuple[int, ...]) -> FloatArray:
        shp = _shape(shape)
        T = shp[-1]
        if T > self.values.shape[0]:
            raise DimensionError(
                f"the fixed disturbance has {self.values.shape[0]} steps, {T} are needed"
            )
        seq = self.values[:T]
        return np.broadcast_to(seq, (*shp[:-1], T, self.dim)).copy()

    def __repr__(self) -> str:
        return f"FixedDisturbance(steps={self.values.shape[0]}, dim={self.dim})"


def as_disturbance(disturbance: Any, nw: int) -> DisturbanceSampler:
    """Sampler from ``None`` (zero), an array ``(T, nw)`` (fixed) or a sampler (checked)."""
    if disturbance is None:
        return ZeroDisturbance(nw)
    if isinstance(disturbance, DisturbanceSampler):
        sampler = disturbance
    elif isinstance(disturbance, (np.ndarray, list, tuple)):
        sampler = FixedDisturbance(disturbance)
    else:
        raise OptionError(
            "disturbance must be None, an array (T, nw) or a sampler (UniformDisturbance(W), "
            f"VertexDisturbance(W), ZeroDisturbance(nw)); got {type(disturbance).__name__}. "
            "For a set W write UniformDisturbance(W) or VertexDisturbance(W)."
        )
    if sampler.dim != nw:
        raise DimensionError(f"the disturbance has dimension {sampler.dim}, the plant nw = {nw}")
    return sampler
