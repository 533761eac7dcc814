"""Optimal control problem (OCP) description for linear MPC: frozen and solver-free.

An :class:`OCP` describes, for the nominal prediction model
``x_{k+1} = A x_k + B u_k + c``,

.. math::

    \\min_{x, u, \\sigma}\\; J(x, u; r, s) + \\rho_1 \\mathbf 1^\\top \\sigma
        + \\rho_2 \\|\\sigma\\|_2^2
    \\quad\\text{s.t.}\\quad
    \\begin{aligned}
      & x_0 = \\hat x \\quad\\text{or}\\quad \\hat x - x_0 \\in \\mathcal Z
         && \\text{(initial condition)}\\\\
      & x_{k+1} = A x_k + B u_k + c, && k = 0..N-1\\\\
      & F x_k \\le f - \\mu_k + \\sigma_k && \\text{(state set, stage margins } \\mu_k)\\\\
      & G u_k \\le g - \\nu_k && \\text{(input set, stage margins } \\nu_k)\\\\
      & H_f x_N \\le h_f + \\sigma_N^f && \\text{(terminal set)}
    \\end{aligned}

with the quadratic cost ``J`` of :class:`robmpc.cost.QuadraticCost`, references ``r`` (N+1, nx)
and ``s`` (N, nu), and slacks ``sigma >= 0`` only when soft state constraints are asked for
(exact l1 penalty: for ``rho_1`` larger than the largest multiplier of the hard problem the
slacks are zero whenever the hard problem is feasible; Kerrigan & Maciejowski, "Soft
constraints and exact penalty functions in model predictive control", UKACC 2000).

State constraints are imposed at stages ``1..N`` when ``x_0`` is the measured state, and at
``0..N`` when ``x_0`` is a decision variable (``initial_set`` given: rigid tube MPC).

The robust controllers build their tightened OCP from yours with :meth:`OCP.replace`
(margins, initial set, terminal set); the transcription (:mod:`robmpc.transcribe`) and the
cvxpy export (:meth:`OCP.to_cvxpy`) read only this description.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_vector
from robmpc.cost import QuadraticCost, riccati_terminal_weight
from robmpc.exceptions import DimensionError, OptionError, SetError, ValidationError

if TYPE_CHECKING:
    from robmpc.cvxpy_export import CvxpyOCP

__all__ = [
    "OCP",
    "LiftedSet",
    "SoftConstraints",
    "TerminalIngredients",
    "constraint_rows",
    "lqr_terminal_ingredients",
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


@dataclass(frozen=True, eq=False)
class OCP:
    """Linear-quadratic optimal control problem (see the module docstring for the maths).

    Parameters
    ----------
    model : LinearModel
        Prediction model with ``A``, ``B``, ``c`` (``c`` may be None), ``nx``, ``nu``.
    horizon : int
        Prediction horizon ``N >= 1``.
    cost : QuadraticCost
        Stage and terminal weights. A missing terminal weight is replaced by the LQR
        cost-to-go (``dlqr``).
    state_set, input_set, terminal_set : Polytope, optional
        ``X = {x : F x <= f}``, ``U = {u : G u <= g}``, ``X_f = {x : H_f x <= h_f}``.
    state_reference : array_like, optional
        ``(nx,)`` constant or ``(N+1, nx)`` varying over the horizon (default 0).
    input_reference : array_like, optional
        ``(nu,)`` or ``(N, nu)`` (default 0).
    soft_state : SoftConstraints or bool, optional
        Soften the state (and terminal) constraints with an exact l1 penalty. ``True`` means
        ``SoftConstraints()``.
    state_margins : (N+1, m_X) array_like, optional
        Per-stage tightening ``mu_k`` of the rows of ``state_set`` (robust controllers).
    input_margins : (N, m_U) array_like, optional
        Per-stage tightening ``nu_k`` of the rows of ``input_set``.
    initial_set : Polytope or LiftedSet, optional
        If given, ``x_0`` is a decision variable with ``x_hat - x_0`` in this set (rigid tube
        MPC, Mayne et al. 2005); otherwise ``x_0 = x_hat``. A :class:`LiftedSet` adds the
        variables ``w_i`` of its lifted representation.
    """

    model: Any
    horizon: int
    cost: QuadraticCost
    state_set: Any = None
    input_set: Any = None
    terminal_set: Any = None
    state_reference: FloatArray | None = None
    input_reference: FloatArray | None = None
    soft_state: SoftConstraints | None = None
    state_margins: FloatArray | None = None
    input_margins: FloatArray | None = None
    initial_set: Any = None
    # derived (not init)
    nx: int = field(init=False)
    nu: int = field(init=False)
    A: FloatArray = field(init=False, repr=False)
    B: FloatArray = field(init=False, repr=False)
    c: FloatArray = field(init=False, repr=False)
    F: FloatArray | None = field(init=False, repr=False)
    f: FloatArray | None = field(init=False, repr=False)
    G: FloatArray | None = field(init=False, repr=False)
    g: FloatArray | None = field(init=False, repr=False)
    Hf: FloatArray | None = field(init=False, repr=False)
    hf: FloatArray | None = field(init=False, repr=False)
    Hz: FloatArray | None = field(init=False, repr=False)
    hz: FloatArray | None = field(init=False, repr=False)
    lifted: LiftedSet | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = object.__setattr__
        m = self.model
        for attr in ("A", "B"):
            if not hasattr(m, attr):
                raise ValidationError(
                    f"model must be a linear model with A and B (robmpc.LinearModel), "
                    f"got {type(m).__name__}"
                )
        A = np.asarray(m.A, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise DimensionError(f"model.A must be square, got shape {A.shape}")
        nx = A.shape[0]
        B = as_matrix("model.B", m.B, (nx, None))
        nu = B.shape[1]
        c_attr = getattr(m, "c", None)
        c = _vector_or_zeros("model.c", c_attr, nx)
        N = check_horizon(self.horizon)
        s(self, "horizon", N)
        check_cost(self.cost, nx, nu)
        cost = self.cost
        if cost.P is None:
            _, P = riccati_terminal_weight(A, B, cost.Q, cost.R, cost.S)
            cost = QuadraticCost(cost.Q, cost.R, P, cost.S)
        s(self, "cost", cost)
        s(self, "nx", nx)
        s(self, "nu", nu)
        s(self, "A", A)
        s(self, "B", B)
        s(self, "c", c)
        F, f, G, g, Hf, hf = set_rows(self.state_set, self.input_set, self.terminal_set, nx, nu)
        Hz = hz = None
        lifted = None
        if isinstance(self.initial_set, LiftedSet):
            if self.initial_set.dim != nx:
                raise DimensionError(
                    f"initial_set has dimension {self.initial_set.dim}, expected {nx}"
                )
            lifted = self.initial_set
        elif self.initial_set is not None:
            Hz, hz = constraint_rows("initial_set", self.initial_set, nx)
        s(self, "lifted", lifted)
        for k, v in (("F", F), ("f", f), ("G", G), ("g", g), ("Hf", Hf), ("hf", hf)):
            s(self, k, v)
        s(self, "Hz", Hz)
        s(self, "hz", hz)
        s(
            self,
            "state_reference",
            stage_reference("state_reference", self.state_reference, N + 1, nx),
        )
        s(self, "input_reference", stage_reference("input_reference", self.input_reference, N, nu))
        s(self, "soft_state", soft_constraints(self.soft_state))
        if self.state_margins is not None:
            if F is None:
                raise ValidationError("state_margins given without a state_set")
            mu = np.asarray(self.state_margins, dtype=float)
            if mu.ndim == 1:
                mu = np.tile(as_vector("state_margins", mu, F.shape[0]), (N + 1, 1))
            s(self, "state_margins", as_matrix("state_margins", mu, (N + 1, F.shape[0])))
        if self.input_margins is not None:
            if G is None:
                raise ValidationError("input_margins given without an input_set")
            nu_m = np.asarray(self.input_margins, dtype=float)
            if nu_m.ndim == 1:
                nu_m = np.tile(as_vector("input_margins", nu_m, G.shape[0]), (N, 1))
            s(self, "input_margins", as_matrix("input_margins", nu_m, (N, G.shape[0])))

    # -- convenience -------------------------------------------------------------------------
    @property
    def free_initial_state(self) -> bool:
        """True when ``x_0`` is a decision variable (an initial set is given)."""
        return self.initial_set is not None

    @property
    def N(self) -> int:
        """The horizon (alias)."""
        return self.horizon

    def replace(self, **changes: Any) -> OCP:
        """Return a copy with some fields replaced (like :func:`dataclasses.replace`)."""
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

    def with_lqr_terminal_set(self, max_iter: int = 200) -> OCP:
        """Copy with the LQR terminal set (see :func:`lqr_terminal_ingredients`).

        The maximal positively invariant set of ``A - B K`` (``K`` the LQR gain of the cost)
        inside the state set and ``-K x`` in the input set, both tightened by the last-stage
        margins when the OCP has margins.
        """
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
        """Export to a parametrized cvxpy Problem; see :func:`robmpc.cvxpy_export.to_cvxpy`."""
        from robmpc.cvxpy_export import to_cvxpy

        return to_cvxpy(self)

    def transcribe(self, form: str = "sparse") -> Any:
        """Transcribe to QP data; see :func:`robmpc.transcribe.transcribe`."""
        from robmpc.transcribe import transcribe

        return transcribe(self, form=form)  # type: ignore[arg-type]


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
    from robmpc.exceptions import TighteningError
    from robmpc.sets import Polytope, max_positively_invariant, max_robust_positively_invariant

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
