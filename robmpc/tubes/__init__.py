r"""Tubes and constraint tightening: per-stage margins from support functions.

Every robust controller in robmpc tightens the constraints of a *nominal* prediction so that the
real (disturbed) trajectory satisfies the original ones. Constraints are rows

.. math::

    F x \le f \quad\text{(states)}, \qquad G u \le g \quad\text{(inputs)},

and a tube returns the margins of each row at each prediction stage:

* ``tube.state_margins(F, horizon)`` -> array ``(N+1, m_x)``,
* ``tube.input_margins(G, horizon)`` -> array ``(N, m_u)``,

so that the tightened nominal constraints are

.. math::

    F z_k \le f - m^x_k \quad (k = 0..N), \qquad G \bar u_k \le g - m^u_k \quad (k = 0..N-1).

Here :math:`z_k` is the nominal state and :math:`\bar u_k` the *nominal input* (the input the
nominal model is driven with). The real input is :math:`u_k = \bar u_k - K (x_k - z_k)` for the
feedback tubes (robmpc's sign convention ``u = -K x``, tube law ``u = v - K (x - z)``) and
:math:`u_k = \bar u_k` for open-loop tubes (:class:`LipschitzTube`); each class states its
parametrization in :attr:`input_parametrization`.

Tightening a polytope needs support functions only (docs/theory.md §0.1):
:math:`\{x : F x \le f\} \ominus S = \{x : F_j x \le f_j - h_S(F_j^T)\ \forall j\}`, exact for any
compact :math:`S`. So no Minkowski algebra is ever done here.

Tubes
-----
:class:`RigidTube`
    Mayne, Seron, Raković (2005): constant margins :math:`h_Z(F_j^T)` for an RPI set :math:`Z`.
:class:`ReachableSetTube`
    Chisci, Rossiter, Zappa (2001): margins :math:`h_{\mathcal F_k}(F_j^T)`,
    :math:`\mathcal F_k = \bigoplus_{i<k} A_K^i W`.
:class:`LipschitzTube`, :class:`PrestabilizedLipschitzTube`
    Limón Marruedo, Álamo, Camacho (CDC 2002): norm-ball tubes of radius
    :math:`r_k = \mu (L^k - 1)/(L - 1)`.
:class:`ProbabilisticTube`
    Hewing & Zeilinger (CDC 2018): chance-constraint margins
    :math:`\gamma \sqrt{F_j \Sigma_k F_j^T}` from the error covariance (Gaussian or
    Chebyshev); :func:`chance_multiplier`, :func:`error_covariances`,
    :func:`stationary_covariance`, :func:`prs_margins`, :func:`probabilistic_reachable_set`.
:class:`ContractionTube`
    Köhler, Soloperto, Müller, Allgöwer (IEEE TAC 2021); Bayer, Bürger, Allgöwer (ECC 2013):
    scalar tube :math:`s_{k+1} = \rho s_k + \bar w` in a contraction metric :math:`\|\cdot\|_P`.
:func:`design_ellipsoidal_tube` (:class:`EllipsoidalTubeDesign`)
    Kothare, Balakrishnan, Morari (1996): an LMI-designed RPI ellipsoid and gain, checked by
    :func:`ellipsoid_rpi_margin` (docs/theory.md §10).

Every tube implements the :class:`Tube` contract; the sets it bounds need only a support
function (:class:`SupportSet`).

Offline design (estimates, not certificates, wherever sampling is involved), each returning a
frozen result object:

* :func:`contraction_metric` -> :class:`ContractionMetric` (metric :math:`P`, gain :math:`K`,
  rate :math:`\rho`);
* :func:`jacobian_polytope` -> :class:`JacobianPolytope` (the Jacobians over a region);
* :func:`lipschitz_constant` -> :class:`LipschitzEstimate`;
* :func:`linearization_error_bound` -> :class:`LinearizationErrorEstimate` (second-derivative
  bounds);
* :func:`disturbance_bound` (smallest :math:`\mu` with :math:`W \subseteq \{\|w\| \le \mu\}`)
  and :func:`disturbance_bound_P` (:math:`\bar w = \max_{w \in W} \|w\|_P`);
  :func:`dual_norm` (dual norms of constraint rows).

Emptiness checks :func:`check_nonempty`. Terminal conditions of the Lipschitz tube:
:func:`lipschitz_terminal_condition`, :func:`lipschitz_max_horizon`,
:func:`lipschitz_horizon_bounds` (the horizons for which the terminal condition holds),
:func:`terminal_level` (the level of an ellipsoidal terminal set) and
:func:`terminal_norm_lipschitz` (the Lipschitz constant of the terminal cost in the tube norm).
The interval-arithmetic proof of terminal invariance and cost decrease:
:func:`certify_terminal` -> :class:`TerminalCertificate`.

Modules
-------
:mod:`~robmpc.tubes.base` (the :class:`Tube` contract, :func:`check_nonempty`),
:mod:`~robmpc.tubes.norms` (dual norms), :mod:`~robmpc.tubes.linear`,
:mod:`~robmpc.tubes.lipschitz`, :mod:`~robmpc.tubes.contraction`,
:mod:`~robmpc.tubes.terminal` and the offline bounds :mod:`robmpc.tubes.estimates`. Import the
public names from here. ``robmpc.tightening`` is a deprecated alias of this package.
"""

from __future__ import annotations

from robmpc.tubes.base import SupportSet, Tube, check_nonempty
from robmpc.tubes.contraction import (
    ContractionMetric,
    ContractionTube,
    contraction_metric,
)
from robmpc.tubes.ellipsoidal import (
    EllipsoidalTubeDesign,
    design_ellipsoidal_tube,
    ellipsoid_rpi_margin,
)
from robmpc.tubes.estimates import (
    JacobianPolytope,
    LinearizationErrorEstimate,
    LipschitzEstimate,
    disturbance_bound,
    disturbance_bound_P,
    jacobian_polytope,
    linearization_error_bound,
    lipschitz_constant,
)
from robmpc.tubes.linear import (
    ReachableSetTube,
    RigidTube,
)
from robmpc.tubes.lipschitz import (
    LipschitzTube,
    PrestabilizedLipschitzTube,
    lipschitz_horizon_bounds,
    lipschitz_max_horizon,
    lipschitz_terminal_condition,
    terminal_level,
    terminal_norm_lipschitz,
)
from robmpc.tubes.norms import dual_norm
from robmpc.tubes.probabilistic import (
    ProbabilisticTube,
    chance_multiplier,
    error_covariances,
    probabilistic_reachable_set,
    prs_margins,
    stationary_covariance,
)
from robmpc.tubes.terminal import (
    TerminalCertificate,
    certify_terminal,
)

__all__ = [
    "ContractionMetric",
    "ContractionTube",
    "EllipsoidalTubeDesign",
    "JacobianPolytope",
    "LinearizationErrorEstimate",
    "LipschitzEstimate",
    "LipschitzTube",
    "PrestabilizedLipschitzTube",
    "ProbabilisticTube",
    "ReachableSetTube",
    "RigidTube",
    "SupportSet",
    "TerminalCertificate",
    "Tube",
    "certify_terminal",
    "chance_multiplier",
    "check_nonempty",
    "contraction_metric",
    "design_ellipsoidal_tube",
    "disturbance_bound",
    "disturbance_bound_P",
    "dual_norm",
    "ellipsoid_rpi_margin",
    "error_covariances",
    "jacobian_polytope",
    "linearization_error_bound",
    "lipschitz_constant",
    "lipschitz_horizon_bounds",
    "lipschitz_max_horizon",
    "lipschitz_terminal_condition",
    "probabilistic_reachable_set",
    "prs_margins",
    "stationary_covariance",
    "terminal_level",
    "terminal_norm_lipschitz",
]
