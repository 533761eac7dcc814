r"""Interval arithmetic with outward rounding, and interval jets (forward-mode derivatives).

This package turns model code written with numpy into a *certified* range enclosure: an
:class:`Interval` holds elementwise bounds ``lo <= x <= hi`` (numpy arrays of any shape), and
every operation returns an interval that contains the result of the operation applied to
*every* point of its operands, in exact real arithmetic. A :class:`Jet` carries, in addition,
interval enclosures of the first (and optionally second) derivatives with respect to ``n``
independent variables, so evaluating a map :math:`F` on a jet seeded over a box :math:`Z`
encloses

.. math::

    \{F(z) : z \in Z\},\qquad \{\partial F(z) : z \in Z\},\qquad
    \{\nabla^2 F_i(z) : z \in Z\}.

It lives below :mod:`robmpc.models` in the data flow (it imports only
:mod:`robmpc.exceptions`): it is generic numerics, not tube design, and
:mod:`robmpc.tubes.estimates` (certified Lipschitz constants, Jacobian boxes and Hessian
bounds), set code or studies can all use it without importing the tube layer.

Rounding
--------
Floating-point results are widened outward so the enclosure is rigorous in floating point:

* ``+``, ``-``, ``*``, ``/``, ``sqrt`` and ``x*x`` are correctly rounded in IEEE 754, so the
  computed endpoint is within half an ulp of the exact one; it is moved outward by **one ulp**
  (:func:`numpy.nextafter` towards :math:`\mp\infty`).
* ``exp``, ``log``, ``sin``, ``cos``, ``tanh``, ``sinh``, ``cosh``, ``arctan`` and ``**`` are
  not correctly rounded; numpy's SIMD (SVML) and libm implementations stay within 4 ulp, so
  these endpoints are moved outward by **4 ulp** (plus ``|n|`` for integer powers
  computed by repeated multiplication). Results are also clipped to the function's range
  (``exp >= 0``, ``|tanh| <= 1``, ...), which is always sound.
* Products with an operand that overflows (``0 * inf``) give :math:`[-\infty, \infty]`.

Evaluating model code
---------------------
``Interval`` and ``Jet`` implement ``__array_ufunc__`` and ``__array_function__``, so a
function written with numpy operators and ufuncs (``np.exp(-E / T) * C``, ``x[..., 0]``,
``np.stack``, ``np.empty_like(x)`` plus item assignment, products with constant matrices
``x @ A.T``) runs on them unchanged. ``np.asarray(x)`` on an interval returns an *object*
array of 0-d intervals (numpy cannot be told otherwise); everything elementwise keeps
working on it (numpy calls the elements' ``exp()``, ``sin()``, ... methods), only slower.
What cannot work, and raises :class:`IntervalError` with the reason:

* Python control flow or comparisons on values (``if x > 0``, ``np.maximum``, ``abs`` in a
  jet): an interval has no truth value;
* writing interval results into a float buffer (``out = np.empty((k, n))`` then
  ``np.multiply(x, a, out=out[:, 0])``, ``float(x)``): the enclosure would be lost;
* unsupported ufuncs and numpy functions; division by an interval containing 0; ``log``,
  ``sqrt`` of intervals reaching below 0.

Supported ufuncs: ``add subtract multiply true_divide negative positive power square
reciprocal sqrt exp log sin cos tanh sinh cosh arctan`` (plus ``absolute maximum minimum``
on plain intervals, which are not differentiable) and ``matmul`` (intervals or jets times
constant matrices; interval times interval).

Public names
------------
:class:`Interval`
    Elementwise bounds ``lo <= x <= hi`` of a numpy array, with outward-rounded arithmetic.
:class:`Jet`
    An interval value with interval first (and optionally second) derivatives with respect
    to ``n`` variables, propagated by the chain rule.
:func:`linear_map`
    A constant (or interval) matrix applied along one axis of an interval array, rounded
    outward.
:func:`jet_variables`
    Independent variables over ``k`` boxes: value ``[lo, hi]``, derivative ``seed``.
:func:`as_jet`
    A model function's result (jet, interval, constant or object array) as a jet of a shape.
:func:`discrete_map_jet`
    Interval jet of a model's discrete map :math:`F(x, u)` over state and input boxes (the
    RK4 map for continuous models).
:func:`subdivide_box`, :func:`box_vertices`
    A box split into a grid of sub-boxes that cover it exactly; the ``2^m`` vertices of a box.
:class:`IntervalError`
    Raised for what cannot be enclosed (re-exported from :mod:`robmpc.exceptions`).
"""

from __future__ import annotations

from robmpc.exceptions import IntervalError
from robmpc.interval.arithmetic import Interval, linear_map
from robmpc.interval.evaluation import (
    as_jet,
    box_vertices,
    discrete_map_jet,
    jet_variables,
    subdivide_box,
)
from robmpc.interval.jet import Jet

__all__ = [
    "Interval",
    "IntervalError",
    "Jet",
    "as_jet",
    "box_vertices",
    "discrete_map_jet",
    "jet_variables",
    "linear_map",
    "subdivide_box",
]
