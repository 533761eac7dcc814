"""The optimal control problem (OCP): one frozen, solver-free problem statement.

An :class:`OCP` describes, for a prediction model ``x_{k+1} = F(x_k, u_k)``,

.. math::

    \\min_{x, u, \\sigma}\\; J(x, u; r, s) + \\rho_1 \\mathbf 1^\\top \\sigma
        + \\rho_2 \\|\\sigma\\|_2^2
    \\quad\\text{s.t.}\\quad
    \\begin{aligned}
      & x_0 = \\hat x \\quad\\text{or}\\quad \\hat x - x_0 \\in \\mathcal Z
         && \\text{(initial condition)}\\\\
      & x_{k+1} = F(x_k, u_k), && k = 0..N-1\\\\
      & F_X x_k \\le f - \\mu_k + \\sigma_k && \\text{(state set, stage margins } \\mu_k)\\\\
      & G u_k \\le g - \\nu_k && \\text{(input set, stage margins } \\nu_k)\\\\
      & H_f x_N \\le h_f + \\sigma_N^f && \\text{(terminal set)}
    \\end{aligned}

with the quadratic cost ``J`` of :class:`robmpc.cost.QuadraticCost`, references ``r`` (N+1, nx)
and ``s`` (N, nu), and slacks ``sigma >= 0`` only when soft state constraints are asked for
(exact l1 penalty: for ``rho_1`` larger than the largest multiplier of the hard problem the
slacks are zero whenever the hard problem is feasible; Kerrigan & Maciejowski, "Soft
constraints and exact penalty functions in model predictive control", UKACC 2000).

One statement serves three kinds of model (:attr:`OCP.kind`), with the same checks of the
horizon, the cost, the sets, the references and the margins:

* ``"linear"``: ``F(x, u) = A x + B u + c`` (:class:`robmpc.LinearModel`, anything with
  ``A`` and ``B``). The OCP also holds ``A``, ``B``, ``c``; a missing terminal weight is the
  LQR cost-to-go of ``(A, B)``. The linear controllers, the transcription
  (:mod:`robmpc.transcription`) and the cvxpy export (:meth:`OCP.to_cvxpy`) read this.
* ``"nonlinear"``: :class:`robmpc.NonlinearModel` or anything with ``nx``, ``nu``,
  ``step(x, u)`` and ``linearize_stages(X, U)``. A missing terminal weight is the LQR
  cost-to-go of the model linearized at the terminal reference ``(r_N, s_{N-1})``, whose gain
  is :attr:`OCP.K_terminal` (terminal law ``u = s_{N-1} - K (x - r_N)``). The
  successive-linearization controllers read this.
* ``"parameter_affine"``: :class:`robmpc.ParameterAffineModel` or
  :class:`robmpc.LinearParameterAffineModel` (anything with ``nx``, ``nu``, ``ntheta``,
  ``step`` and ``regressor``): ``F(x, u) = f_0(x, u) + G(x, u) theta`` with an unknown
  ``theta``. The cost is kept as given (the adaptive controllers design the terminal
  ingredients for their parameter set).

State constraints are imposed at stages ``1..N`` when ``x_0`` is the measured state, and at
``0..N`` when ``x_0`` is a decision variable (``initial_set`` given: rigid tube MPC, linear
models only).

The robust controllers build their tightened OCP from yours with :meth:`OCP.replace`
(margins, initial set, terminal set).

Public names: :class:`OCP` (and its deprecated alias :class:`NonlinearOCP`),
:func:`model_kind`, :class:`SoftConstraints`, :class:`LiftedSet`, :func:`constraint_rows`,
:func:`lqr_terminal_ingredients` and its :class:`TerminalIngredients`.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.cost import QuadraticCost, riccati_terminal_weight
from robmpc.exceptions import (
    DimensionError,
    OptionError,
    SetError,
    TighteningError,
    ValidationError,
)
from robmpc.sets import (
    Ellipsoid,
    Polytope,
    max_positively_invariant,
    max_robust_positively_invariant,
)
from robmpc.transcription.cvxpy_export import to_cvxpy
from robmpc.transcription.linear import transcribe

if TYPE_CHECKING:
    from robmpc.transcription.cvxpy_export import CvxpyOCP

__all__ = [
    "OCP",
    "LiftedSet",
    "NonlinearOCP",
    "SoftConstraints",
    "TerminalIngredients",
    "constraint_rows",
    "lqr_terminal_ingredients",
    "model_kind",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SoftConstraints:
    """Soft state (and terminal) constraints with an exact l1 penalty.

    Attributes
    ----------
    weight : float
        l1 penalty ``rho_1`` per unit of slack (per constraint row and stage). Must exceed the
        largest Lagrange multiplier of the hard problem for the penalty to be exact.
    quadratic_weight : float
        Optional quadratic penalty ``rho_2`` (0 keeps the penalty exact).
    terminal : bool
        Also soften the terminal set (default True, so that the softened problem is always
        feasible).
    tol : float
        Slack below this counts as "no softening" in reports.
    """

    weight: float = 1e4
    quadratic_weight: float = 0.0
    terminal: bool = True
    tol: float = 1e-6

    def __post_init__(self) -> None:
        if not (np.isfinite(self.weight) and self.weight > 0):
            raise ValidationError(f"SoftConstraints.weight must be positive, got {self.weight}")
        if not (np.isfinite(self.quadratic_weight) and self.quadratic_weight >= 0):
            raise ValidationError(
                f"SoftConstraints.quadratic_weight must be >= 0, got {self.quadratic_weight}"
            )
        if not self.tol >= 0:
            raise ValidationError(f"SoftConstraints.tol must be >= 0, got {self.tol}")


def constraint_rows(name: str, S: Any, n: int) -> tuple[FloatArray, FloatArray]:
    """Return ``(H, h)`` of a polytope-like set ``{z : H z <= h}`` of dimension ``n``.

    Accepts any object with ``H`` (m, n) and ``h`` (m,) attributes (:class:`robmpc.Polytope`)
    or an object with ``to_polytope()`` (outer mRPI). Raises :class:`DimensionError` naming
    ``name`` when the dimension is not ``n``.
    """
    if not (hasattr(S, "H") and hasattr(S, "h")) and hasattr(S, "to_polytope"):
        S = S.to_polytope()
    if not (hasattr(S, "H") and hasattr(S, "h")):
        raise SetError(
            f"{name} must be a polytope {{z : H z <= h}} (robmpc.Polytope), got {type(S).__name__}"
        )
    H = np.asarray(S.H, dtype=float)
    if H.ndim != 2 or H.shape[1] != n:
        raise DimensionError(
            f"{name} has dimension {H.shape[1] if H.ndim == 2 else '?'}, expected {n}"
        )
    H = as_matrix(f"{name}.H", H, (None, n))
    h = as_vector(f"{name}.h", S.h, H.shape[0], allow_inf=True)
    return H, h


@dataclass(frozen=True, eq=False)
class LiftedSet:
    """A set given as a sum of linear images, ``Z = {sum_i G_i w_i : w_i in W}``.

    This is the lifted representation of the outer mRPI approximation
    ``Z = (1 - alpha)^{-1} sum_{i<s} A_K^i W`` (Raković et al. 2005; docs/theory.md §2.2): the
    constraint ``x - z_0 in Z`` becomes ``x - z_0 = sum_i G_i w_i`` with ``H_W w_i <= h_W``,
    so no vertex or facet enumeration is needed (any dimension).

    Attributes
    ----------
    generators : (s, n, nw) ndarray
        ``G_i``.
    W : Polytope
        ``{w : H_W w <= h_W}`` in ``R^nw``.
    """

    generators: FloatArray
    W: Any

    def __post_init__(self) -> None:
        G = np.asarray(self.generators, dtype=float)
        if G.ndim != 3:
            raise DimensionError(f"generators must have shape (s, n, nw), got {G.shape}")
        object.__setattr__(self, "generators", G)
        constraint_rows("W", self.W, G.shape[2])

    @property
    def dim(self) -> int:
        return int(self.generators.shape[1])

    @property
    def H_W(self) -> FloatArray:
        return constraint_rows("W", self.W, self.generators.shape[2])[0]

    @property
    def h_W(self) -> FloatArray:
        return constraint_rows("W", self.W, self.generators.shape[2])[1]

    def support(self, d: ArrayLike) -> Any:
        """``h_Z(d) = sum_i h_W(G_i^T d)``; ``d`` (n,) or (k, n)."""
        D = np.atleast_2d(np.asarray(d, dtype=float))
        dirs = np.einsum("inw,kn->ikw", self.generators, D)  # (s, k, nw)
        s_, k, nw = dirs.shape
        vals = np.asarray(self.W.support(dirs.reshape(s_ * k, nw)), dtype=float)
        out = vals.reshape(s_, k).sum(axis=0)
        return float(out[0]) if np.ndim(d) == 1 else out

    @classmethod
    def from_mrpi(cls, Z: Any) -> LiftedSet:
        """From :func:`robmpc.mrpi_outer`'s result: ``G_i = (1 - alpha)^{-1} A_cl^i E``.

        ``E`` is the identity when ``W`` is in state coordinates, the disturbance input for a
        set ``E W``, and ``[E_0, delta I]`` with ``W = W_0 x [-1, 1]^n`` when ``E W`` was
        flat and :func:`robmpc.mrpi_outer` inflated it (``Z.generators`` and ``Z.W`` hold
        exactly that). Only the un-mapped set qualifies: an image ``M Z + t`` has an offset.
        """
        n = np.asarray(Z.A_cl).shape[0]
        if int(Z.dim) != n or np.any(np.asarray(Z.offset) != 0.0):
            raise SetError(
                "LiftedSet.from_mrpi needs the un-mapped outer mRPI set (mrpi_outer's result), "
                "not an affine image of it"
            )
        return cls(np.asarray(Z.generators), Z.W)


def _vector_or_zeros(name: str, value: ArrayLike | None, n: int) -> FloatArray:
    """``value`` checked as an ``(n,)`` vector, or zeros when it is None."""
    return np.zeros(n) if value is None else as_vector(name, value, n)


def stage_reference(name: str, value: ArrayLike | None, rows: int, n: int) -> FloatArray:
    """A reference as ``(rows, n)``: None -> zeros, a scalar or ``(n,)`` -> constant rows."""
    if value is None:
        return np.zeros((rows, n))
    arr = np.asarray(value, dtype=float)
    if arr.ndim <= 1:
        vec = as_vector(name, arr, n, allow_scalar=True)
        return np.tile(vec, (rows, 1))
    return as_matrix(name, arr, (rows, n))


def check_horizon(horizon: Any) -> int:
    """The horizon as an ``int >= 1`` (bools and non-integers are rejected)."""
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)):
        raise ValidationError(f"horizon must be an integer >= 1, got {horizon!r}")
    N = int(horizon)
    if N < 1:
        raise ValidationError(f"horizon must be >= 1, got {N}")
    return N


def check_cost(cost: Any, nx: int, nu: int) -> None:
    """``cost`` must be a :class:`QuadraticCost` of the model's dimensions."""
    if not isinstance(cost, QuadraticCost):
        raise ValidationError(f"cost must be a robmpc.QuadraticCost, got {type(cost).__name__}")
    if cost.nx != nx or cost.nu != nu:
        raise DimensionError(
            f"cost has (nx, nu) = ({cost.nx}, {cost.nu}) but the model has ({nx}, {nu})"
        )


def set_rows(
    state_set: Any, input_set: Any, terminal_set: Any, nx: int, nu: int
) -> tuple[FloatArray | None, ...]:
    """``(F, f, G, g, Hf, hf)``: the rows of the state, input and terminal sets (None if absent)."""
    F = f = G = g = Hf = hf = None
    if state_set is not None:
        F, f = constraint_rows("state_set", state_set, nx)
    if input_set is not None:
        G, g = constraint_rows("input_set", input_set, nu)
    if terminal_set is not None:
        Hf, hf = constraint_rows("terminal_set", terminal_set, nx)
    return F, f, G, g, Hf, hf


def soft_constraints(soft: Any) -> SoftConstraints | None:
    """``soft_state`` normalized: True -> default :class:`SoftConstraints`, False/None -> None."""
    if soft is True:
        return SoftConstraints()
    if soft is False or soft is None:
        return None
    if not isinstance(soft, SoftConstraints):
        raise OptionError(f"soft_state must be a SoftConstraints, True/False or None, got {soft!r}")
    return soft


def model_kind(model: Any) -> str:
    """The kind of a prediction model: ``"linear"``, ``"parameter_affine"`` or ``"nonlinear"``.

    Linear: has ``A`` and ``B``. Parameter-affine: has ``nx``, ``nu``, ``ntheta``, ``step`` and
    ``regressor``. Nonlinear: has ``nx``, ``nu``, ``step`` and ``linearize_stages``. Raises
    :class:`ValidationError` naming ``model`` for anything else.
    """
    if hasattr(model, "A") and hasattr(model, "B"):
        return "linear"
    if all(hasattr(model, a) for a in ("nx", "nu", "ntheta", "step", "regressor")):
        return "parameter_affine"
    missing = [a for a in ("nx", "nu", "step", "linearize_stages") if not hasattr(model, a)]
    if not missing:
        return "nonlinear"
    raise ValidationError(
        "model must be a robmpc.LinearModel (with A and B), a robmpc.NonlinearModel (with nx, "
        "nu, step, linearize_stages) or a parameter-affine model (with nx, nu, ntheta, step, "
        f"regressor), got {type(model).__name__} without {missing[0]!r}"
    )


def stage_margins(name: str, value: Any, rows: int, m: int) -> FloatArray:
    """Per-stage margins as ``(rows, m)``: an ``(m,)`` vector is the same margin at every stage."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1:
        arr = np.tile(as_vector(name, arr, m), (rows, 1))
    return as_matrix(name, arr, (rows, m))


@dataclass(frozen=True, eq=False)
class OCP:
    r"""Optimal control problem of a linear, nonlinear or parameter-affine model.

    The maths is in the module docstring. For a nonlinear model it reads

    .. math::

        \min_{x,u}\ \sum_{k<N} \|x_k - r_k\|_Q^2 + \|u_k - s_k\|_R^2 + \|x_N - r_N\|_P^2
        \quad\text{s.t.}\quad x_0 = \hat x,\ x_{k+1} = F(x_k, u_k),\
        F_X x_k \le f - m^x_k\ (k=1..N),\ G u_k \le g - m^u_k,\ x_N \in X_f .

    Parameters
    ----------
    model : LinearModel, NonlinearModel, ParameterAffineModel or LinearParameterAffineModel
        Prediction model; its kind is :attr:`kind` (see :func:`model_kind`).
    horizon : int
        Prediction horizon ``N >= 1``.
    cost : QuadraticCost
        Stage and terminal weights. A missing terminal weight ``P`` is the LQR cost-to-go
        (``dlqr``) of ``(A, B)`` for a linear model, of the model linearized at the terminal
        reference ``(r_N, s_{N-1})`` for a nonlinear one; it stays missing for a
        parameter-affine model.
    state_set, input_set, terminal_set : Polytope, optional
        ``X = {x : F x <= f}``, ``U = {u : G u <= g}``, ``X_f = {x : H_f x <= h_f}``.
    state_reference : array_like, optional
        ``(nx,)`` constant or ``(N+1, nx)`` varying over the horizon (default 0).
    input_reference : array_like, optional
        ``(nu,)`` or ``(N, nu)`` (default 0). With a target equilibrium pass
        ``(x_ref, u_ref)``.
    soft_state : SoftConstraints or bool, optional
        Soften the state (and terminal) constraints with an exact l1 penalty. ``True`` means
        ``SoftConstraints()``. Keeps the QPs feasible under model mismatch.
    state_margins : (N+1, m_X) or (m_X,) array_like, optional
        Per-stage tightening ``mu_k`` of the rows of ``state_set`` (robust controllers); a
        vector is the same margin at every stage.
    input_margins : (N, m_U) or (m_U,) array_like, optional
        Per-stage tightening ``nu_k`` of the rows of ``input_set``.
    initial_set : Polytope, LiftedSet or Ellipsoid, optional
        Linear models only. If given, ``x_0`` is a decision variable with ``x_hat - x_0`` in
        this set (rigid tube MPC, Mayne et al. 2005); otherwise ``x_0 = x_hat``. A
        :class:`LiftedSet` adds the variables ``w_i`` of its lifted representation; an
        :class:`Ellipsoid` ``E(c, S)`` is the cone ``||S^{-1/2}(x_hat - x_0 - c)|| <= 1``, and
        the transcription is then an SOCP (``Transcription.program``; docs/theory.md §10.2).

    Attributes
    ----------
    kind : {"linear", "nonlinear", "parameter_affine"}
    nx, nu : int
    A, B, c : ndarray or None
        The linear model's matrices (None for the other kinds).
    F, f, G, g, Hf, hf : ndarray or None
        Rows of the state, input and terminal sets.
    Hz, hz, lifted
        The initial set (linear models).
    K_terminal : (nu, nx) ndarray or None
        Nonlinear models: the LQR gain at the terminal reference (terminal law
        ``u = s_{N-1} - K (x - r_N)``); zero when the linearization there is not stabilizable
        and ``cost.P`` was given. None for the other kinds.

    Raises
    ------
    ValidationError
        A wrong argument type (naming the argument), a horizon that is not an integer >= 1,
        margins without their set, an initial set with a model that is not linear.
    DimensionError
        A set, reference, margin or cost of the wrong dimension.
    """

    model: Any
    horizon: int
    cost: QuadraticCost
    state_set: Any = None
    input_set: Any = None
    terminal_set: Any = None
    # the references are (N+1, nx) and (N, nu) arrays after construction
    state_reference: Any = None
    input_reference: Any = None
    soft_state: SoftConstraints | None = None
    state_margins: FloatArray | None = None
    input_margins: FloatArray | None = None
    initial_set: Any = None
    # derived (not init)
    kind: str = field(init=False)
    nx: int = field(init=False)
    nu: int = field(init=False)
    # A, B, c: arrays for linear models, None for the other kinds
    A: Any = field(init=False, repr=False)
    B: Any = field(init=False, repr=False)
    c: Any = field(init=False, repr=False)
    F: FloatArray | None = field(init=False, repr=False)
    f: FloatArray | None = field(init=False, repr=False)
    G: FloatArray | None = field(init=False, repr=False)
    g: FloatArray | None = field(init=False, repr=False)
    Hf: FloatArray | None = field(init=False, repr=False)
    hf: FloatArray | None = field(init=False, repr=False)
    Hz: FloatArray | None = field(init=False, repr=False)
    hz: FloatArray | None = field(init=False, repr=False)
    lifted: LiftedSet | None = field(init=False, repr=False)
    K_terminal: Any = field(init=False, repr=False)  # (nu, nx) array for nonlinear models

    def __post_init__(self) -> None:
        s = object.__setattr__
        kind = model_kind(self.model)
        s(self, "kind", kind)
        A: FloatArray | None = None
        B: FloatArray | None = None
        c: FloatArray | None = None
        K_terminal: FloatArray | None = None
        if kind == "linear":
            A, B, c = _linear_matrices(self.model)
            nx, nu = B.shape
        else:
            nx, nu = int(self.model.nx), int(self.model.nu)
        N = check_horizon(self.horizon)
        s(self, "horizon", N)
        check_cost(self.cost, nx, nu)
        s(self, "nx", nx)
        s(self, "nu", nu)
        s(self, "A", A)
        s(self, "B", B)
        s(self, "c", c)
        xr = stage_reference("state_reference", self.state_reference, N + 1, nx)
        ur = stage_reference("input_reference", self.input_reference, N, nu)
        s(self, "state_reference", xr)
        s(self, "input_reference", ur)
        cost = self.cost
        if A is not None and B is not None:  # linear
            if cost.P is None:
                _, P = riccati_terminal_weight(A, B, cost.Q, cost.R, cost.S)
                cost = QuadraticCost(cost.Q, cost.R, P, cost.S)
        elif kind == "nonlinear":
            K_terminal, cost = _nonlinear_terminal(self.model, cost, xr[-1], ur[-1])
        s(self, "cost", cost)
        s(self, "K_terminal", K_terminal)
        F, f, G, g, Hf, hf = set_rows(self.state_set, self.input_set, self.terminal_set, nx, nu)
        for k, v in (("F", F), ("f", f), ("G", G), ("g", g), ("Hf", Hf), ("hf", hf)):
            s(self, k, v)
        Hz = hz = None
        lifted = None
        if self.initial_set is not None and kind != "linear":
            raise ValidationError(
                f"initial_set needs a linear model (x_0 free in an initial set), got a {kind} "
                f"model {type(self.model).__name__}"
            )
        if isinstance(self.initial_set, (LiftedSet, Ellipsoid)):  # an ellipsoid: one cone
            if self.initial_set.dim != nx:
                raise DimensionError(
                    f"initial_set has dimension {self.initial_set.dim}, expected {nx}"
                )
            lifted = self.initial_set if isinstance(self.initial_set, LiftedSet) else None
        elif self.initial_set is not None:
            Hz, hz = constraint_rows("initial_set", self.initial_set, nx)
        s(self, "lifted", lifted)
        s(self, "Hz", Hz)
        s(self, "hz", hz)
        s(self, "soft_state", soft_constraints(self.soft_state))
        if self.state_margins is not None:
            if F is None:
                raise ValidationError("state_margins given without a state_set")
            mu = stage_margins("state_margins", self.state_margins, N + 1, F.shape[0])
            s(self, "state_margins", mu)
        if self.input_margins is not None:
            if G is None:
                raise ValidationError("input_margins given without an input_set")
            s(
                self,
                "input_margins",
                stage_margins("input_margins", self.input_margins, N, G.shape[0]),
            )

    # -- convenience -------------------------------------------------------------------------
    @property
    def free_initial_state(self) -> bool:
        """True when ``x_0`` is a decision variable (an initial set is given)."""
        return self.initial_set is not None

    @property
    def initial_ellipsoid(self) -> Ellipsoid | None:
        """The initial set when it is an :class:`Ellipsoid` (an SOCP; else None)."""
        return self.initial_set if isinstance(self.initial_set, Ellipsoid) else None

    @property
    def N(self) -> int:
        """The horizon (alias)."""
        return self.horizon

    def replace(self, **changes: Any) -> OCP:
        """Return a copy with some fields replaced (like :func:`dataclasses.replace`).

        The derived attributes are computed again. A new horizon keeps the stage-wise arrays
        (references, margins) that are constant over the stages; one that varies must be
        passed anew.
        """
        names = {f.name for f in dataclasses.fields(self) if f.init}
        bad = sorted(set(changes) - names)
        if bad:
            raise OptionError(f"unknown OCP field(s) {bad}; valid: {sorted(names)}")
        kw = {n: getattr(self, n) for n in names}
        if "horizon" in changes and changes["horizon"] != self.horizon:
            # stage-wise arrays: keep them only when constant over the stages
            for name in ("state_reference", "input_reference", "state_margins", "input_margins"):
                arr = kw[name]
                if name in changes or arr is None:
                    continue
                if np.all(arr == arr[:1]):
                    kw[name] = arr[0].copy()
                else:
                    raise DimensionError(
                        f"{name} varies over the stages; pass a new {name} with the new horizon"
                    )
        kw.update(changes)
        return OCP(**kw)

    def trajectory_cost(
        self,
        X: FloatArray,
        U: FloatArray,
        xr: FloatArray | None = None,
        ur: FloatArray | None = None,
    ) -> float:
        """Cost of ``X (N+1, nx)``, ``U (N, nu)`` (default references: the OCP's)."""
        xr = self.state_reference if xr is None else xr
        ur = self.input_reference if ur is None else ur
        return self.cost.trajectory_cost(X, U, xr, ur)

    def tightened_state_bounds(self) -> FloatArray | None:
        """Right-hand sides ``f - mu_k`` per stage, shape (N+1, m_X) (None without a state set)."""
        if self.f is None:
            return None
        mu = self.state_margins if self.state_margins is not None else 0.0
        return np.asarray(self.f[None, :] - mu, dtype=float) * np.ones((self.horizon + 1, 1))

    def tightened_input_bounds(self) -> FloatArray | None:
        """Right-hand sides ``g - nu_k`` per stage, shape (N, m_U) (None without an input set)."""
        if self.g is None:
            return None
        nu_m = self.input_margins if self.input_margins is not None else 0.0
        return np.asarray(self.g[None, :] - nu_m, dtype=float) * np.ones((self.horizon, 1))

    def references(
        self, state_reference: ArrayLike | None = None, input_reference: ArrayLike | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Validated references ``(N+1, nx)``, ``(N, nu)``; ``None`` means the OCP's own."""
        xr = (
            self.state_reference
            if state_reference is None
            else stage_reference("state_reference", state_reference, self.horizon + 1, self.nx)
        )
        ur = (
            self.input_reference
            if input_reference is None
            else stage_reference("input_reference", input_reference, self.horizon, self.nu)
        )
        assert xr is not None and ur is not None
        return xr, ur

    def _require_linear(self, what: str) -> None:
        if self.kind != "linear":
            raise ValidationError(
                f"{what} needs an OCP of a linear model (A, B), got a {self.kind} model "
                f"{type(self.model).__name__}"
            )

    def with_lqr_terminal_set(self, max_iter: int = 200) -> OCP:
        """Copy with the LQR terminal set (see :func:`lqr_terminal_ingredients`); linear models.

        The maximal positively invariant set of ``A - B K`` (``K`` the LQR gain of the cost)
        inside the state set and ``-K x`` in the input set, both tightened by the last-stage
        margins when the OCP has margins.
        """
        self._require_linear("OCP.with_lqr_terminal_set")
        mu = None if self.state_margins is None else self.state_margins[-1]
        nu_m = None if self.input_margins is None else self.input_margins[-1]
        ti = lqr_terminal_ingredients(
            self.model,
            self.cost,
            self.state_set,
            self.input_set,
            state_margin=mu,
            input_margin=nu_m,
            max_iter=max_iter,
        )
        return self.replace(terminal_set=ti.terminal_set)

    def to_cvxpy(self) -> CvxpyOCP:
        """Export to a parametrized cvxpy Problem; see :func:`robmpc.transcription.to_cvxpy`."""
        self._require_linear("OCP.to_cvxpy")
        return to_cvxpy(self)

    def transcribe(self, form: str = "sparse") -> Any:
        """Transcribe to QP data; see :func:`robmpc.transcription.transcribe` (linear models)."""
        self._require_linear("OCP.transcribe")
        return transcribe(self, form=form)  # type: ignore[arg-type]


def _linear_matrices(m: Any) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(A, B, c)`` of a linear model checked (``c`` zeros when absent)."""
    A = np.asarray(m.A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise DimensionError(f"model.A must be square, got shape {A.shape}")
    nx = A.shape[0]
    B = as_matrix("model.B", m.B, (nx, None))
    c = _vector_or_zeros("model.c", getattr(m, "c", None), nx)
    return A, B, c


def _nonlinear_terminal(
    model: Any, cost: QuadraticCost, x_ref: FloatArray, u_ref: FloatArray
) -> tuple[FloatArray, QuadraticCost]:
    """``(K_terminal, cost)``: LQR gain at ``(x_ref, u_ref)``, ``P`` filled in when missing.

    Without a stabilizable linearization the given ``cost.P`` is kept with ``K = 0``
    (terminal law ``u = s``); without one and without ``cost.P`` the error propagates.
    """
    nx, nu = cost.nx, cost.nu
    lin = model.linearize(x_ref, u_ref)
    try:
        K, P = riccati_terminal_weight(lin.A, lin.B, cost.Q, cost.R, cost.S)
    except ValidationError:
        if cost.P is None:
            raise
        K, P = np.zeros((nu, nx)), cost.P
    if cost.P is None:
        cost = cost.with_terminal_weight(P)
    return K, cost


class _DeprecatedNonlinearOCP(type):
    """Metaclass of the :class:`NonlinearOCP` alias: calls build an :class:`OCP`."""

    _ORDER = (
        "model",
        "horizon",
        "cost",
        "state_set",
        "input_set",
        "terminal_set",
        "state_reference",
        "input_reference",
        "state_margins",
        "input_margins",
        "soft_state",
    )

    def __call__(cls, *args: Any, **kwargs: Any) -> OCP:
        warnings.warn(
            "robmpc.NonlinearOCP is deprecated and will be removed in the next release; use "
            "robmpc.OCP, which takes nonlinear models",
            DeprecationWarning,
            stacklevel=2,
        )
        if len(args) > len(cls._ORDER):
            raise TypeError(f"NonlinearOCP takes at most {len(cls._ORDER)} positional arguments")
        for name, value in zip(cls._ORDER, args):
            if name in kwargs:
                raise TypeError(f"NonlinearOCP got multiple values for argument {name!r}")
            kwargs[name] = value
        if "model" in kwargs and model_kind(kwargs["model"]) != "nonlinear":
            m = kwargs["model"]
            raise ValidationError(
                "model must be a robmpc.NonlinearModel (with nx, nu, step, linearize_stages), "
                f"got {type(m).__name__}; robmpc.OCP takes the other kinds"
            )
        return OCP(**kwargs)

    def __instancecheck__(cls, obj: Any) -> bool:
        return isinstance(obj, OCP) and obj.kind == "nonlinear"


if TYPE_CHECKING:  # type checkers see the alias as the class it builds
    NonlinearOCP = OCP
else:

    class NonlinearOCP(metaclass=_DeprecatedNonlinearOCP):
        """Deprecated alias: ``NonlinearOCP(...)`` warns and returns ``OCP(...)``.

        Removed in the next release; :class:`OCP` takes nonlinear models. The positional order
        of the old class (``..., state_margins, input_margins, soft_state``) is kept, and so is
        its refusal of models that are not nonlinear.
        ``isinstance(ocp, NonlinearOCP)`` is true for an :class:`OCP` of a nonlinear model.
        """


@dataclass(frozen=True, eq=False)
class TerminalIngredients:
    """LQR terminal ingredients.

    Attributes
    ----------
    K : (nu, nx) ndarray
        LQR gain, ``u = -K x``.
    P : (nx, nx) ndarray
        Terminal weight (DARE solution).
    terminal_set : Polytope
        Maximal positively invariant set of ``x+ = (A - B K) x`` inside
        ``{x : F x <= f - mu, -G K x <= g - nu}`` (Gilbert & Tan 1991).
    """

    K: FloatArray
    P: FloatArray
    terminal_set: Any


def lqr_terminal_ingredients(
    model: Any,
    cost: QuadraticCost,
    state_set: Any,
    input_set: Any,
    *,
    K: ArrayLike | None = None,
    state_margin: ArrayLike | None = None,
    input_margin: ArrayLike | None = None,
    disturbance_set: Any = None,
    max_iter: int = 200,
) -> TerminalIngredients:
    """LQR gain, DARE weight and maximal (robust) positively invariant terminal set.

    The terminal set is the maximal positively invariant set (Gilbert & Tan 1991) of the LQR
    closed loop ``x+ = A_K x``, ``A_K = A - B K``, inside the tightened constraint set

    .. math:: \\{x : F x \\le f - \\mu,\\; -G K x \\le g - \\nu\\}

    or, with ``disturbance_set`` ``D`` given, the maximal *robust* positively invariant set
    for ``x+ = A_K x + d``, ``d in D`` (used by constraint-tightening MPC with
    ``D = A_K^N E W``, Chisci et al. 2001).

    Raises
    ------
    TighteningError
        If the terminal set is empty (constraints too tight).
    """
    A = np.asarray(model.A, dtype=float)
    B = np.asarray(model.B, dtype=float)
    nx, nu = B.shape
    Kl, P = riccati_terminal_weight(A, B, cost.Q, cost.R, cost.S)
    Km = Kl if K is None else as_matrix("K", K, (nu, nx))
    if cost.P is not None:
        P = cost.P
    rows: list[FloatArray] = []
    rhs: list[FloatArray] = []
    if state_set is not None:
        F, f = constraint_rows("state_set", state_set, nx)
        mu = _vector_or_zeros("state_margin", state_margin, F.shape[0])
        rows.append(F)
        rhs.append(f - mu)
    if input_set is not None:
        G, g = constraint_rows("input_set", input_set, nu)
        nu_m = _vector_or_zeros("input_margin", input_margin, G.shape[0])
        rows.append(-G @ Km)
        rhs.append(g - nu_m)
    if not rows:
        raise SetError("lqr_terminal_ingredients needs a state_set or an input_set")
    X = Polytope(np.vstack(rows), np.concatenate(rhs))
    A_K = A - B @ Km
    try:
        if disturbance_set is None:
            Xf = max_positively_invariant(A_K, X, max_iter=max_iter)
        else:
            Xf = max_robust_positively_invariant(A_K, X, disturbance_set, max_iter=max_iter)
    except SetError as exc:
        raise TighteningError(
            f"the terminal set could not be computed: {exc} (tightened bounds: "
            f"{np.concatenate(rhs)})"
        ) from exc
    if Xf.is_empty():
        raise TighteningError(
            "the terminal set (maximal positively invariant set of the LQR closed loop in the "
            "tightened constraints) is empty; the disturbance is too large for the constraints "
            f"(tightened bounds: {np.concatenate(rhs)})"
        )
    return TerminalIngredients(K=Km, P=P, terminal_set=Xf)
