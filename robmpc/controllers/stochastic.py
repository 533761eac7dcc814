r"""Stochastic MPC with chance constraints: PRS tightening in the indirect-feedback form.

Hewing & Zeilinger, "Stochastic model predictive control for linear systems using
probabilistic reachable sets", IEEE CDC 2018; Hewing, Wabersich & Zeilinger, "Recursively
feasible stochastic model predictive control using indirect feedback", *Automatica*
119:109095, 2020. The mathematics is in docs/theory.md §9; the margins are those of
:class:`robmpc.tubes.ProbabilisticTube`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.controllers.base import ControllerOptions, ControlStep, _Outcome
from robmpc.controllers.linear import LinearMPCBase, require_ocp, stabilizing_gain
from robmpc.exceptions import OptionError, SetError, TighteningError, ValidationError
from robmpc.ocp import OCP
from robmpc.sets import Polytope, max_positively_invariant
from robmpc.transcription import transcribe
from robmpc.tubes import ProbabilisticTube, check_nonempty

__all__ = ["StochasticMPC"]

FloatArray = NDArray[np.float64]


def _difference(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a - b`` with 0 where both are the same infinite bound (a row without that side)."""
    same = a == b
    out = np.zeros_like(a)
    np.subtract(a, b, out=out, where=~same)
    return out


class StochasticMPC(LinearMPCBase):
    r"""Stochastic MPC with chance constraints (indirect feedback, PRS tightening).

    Hewing & Zeilinger, IEEE CDC 2018 (probabilistic reachable sets); Hewing, Wabersich &
    Zeilinger, *Automatica* 119:109095, 2020 (indirect feedback); docs/theory.md §9.

    For ``x+ = A x + B u + E w + c`` with i.i.d. ``w`` of mean 0 and covariance
    :math:`\Sigma_w` the controller keeps a nominal state :math:`z` that is **not** reset to
    the measurement: :math:`z_0 = x_0`, then :math:`z_{t+1} = z_{1|t}` (the nominal
    prediction). At time ``t`` it solves, for the fixed :math:`z_{0|t} = z_t`,

    .. math::

        \min_v\ J(z, v) \quad\text{s.t.}\quad z_{i+1|t} = A z_{i|t} + B v_{i|t} + c,\
        F z_{i|t} \le f - m^x_{t+i}\ (i = 1..N),\ G v_{i|t} \le g - m^u_{t+i},\
        z_{N|t} \in Z_f,

    and applies :math:`u_t = v_{0|t} - K (x_t - z_t)`. The error :math:`e = x - z` obeys
    :math:`e^+ = A_K e + E w`, :math:`e_0 = 0`, whatever the QP does, so its covariance
    :math:`\Sigma_k` (:math:`\Sigma_{k+1} = A_K \Sigma_k A_K^T + E \Sigma_w E^T`,
    :math:`\Sigma_0 = 0`) is known offline and the margins
    :math:`m_{k,j} = \gamma_j \sqrt{h_j^T \Sigma_k h_j}` give
    :math:`P(F_j x_t \le f_j) \ge 1 - p_j` (individual) or :math:`P(x_t \in X) \ge 1 - p`
    (``joint=True``, ellipsoidal PRS) at every time ``t``, with :math:`\gamma` from
    :func:`robmpc.tubes.chance_multiplier` (Gaussian quantiles, or the Cantelli / Markov
    bounds for any distribution of that covariance). Input rows are tightened for
    :math:`u = v - K e` (covariance :math:`K \Sigma_k K^T`). The nominal problem is
    deterministic, so the shifted plan stays feasible (recursive feasibility, §9.3): the
    margins depend on the absolute time ``t + i`` and are nondecreasing in it.

    The cost is the nominal one: the expected cost of the real system differs by the
    constant :meth:`expected_cost_offset`.

    Parameters
    ----------
    ocp : OCP
        Nominal OCP of a linear model (untightened sets). A terminal set in it is used as
        given (it should be positively invariant for ``A - B K`` inside the sets tightened
        with :math:`\Sigma_\infty`).
    noise_covariance : (nw, nw) array_like
        :math:`\Sigma_w` of ``w`` (mapped by the model's ``E``), symmetric PSD.
    solver, form, options, preset, on_failure, **solver_keywords :
        As for :class:`robmpc.MPC`.
    K : (nu, nx) array_like, optional
        Error feedback ``u = v - K (x - z)`` and terminal law (default: the LQR gain).
    state_risk, input_risk : float or array_like
        Allowed violation probability ``p`` in (0, 1), one for all rows or one per row of
        the state / input set (``joint=False``), one per set (``joint=True``). A two-sided
        bound (``Polytope.box``) is two rows: each may be violated with probability ``p``.
    distribution : {"gaussian", "chebyshev"}
        ``"gaussian"``: Gaussian noise (quantiles :math:`\Phi^{-1}(1-p)`,
        :math:`\chi^2_n{}^{-1}(1-p)`). ``"chebyshev"``: distribution-free, any noise with
        covariance :math:`\Sigma_w` (Cantelli :math:`\sqrt{(1-p)/p}`, Markov :math:`n/p`).
    joint : bool
        Joint chance constraints through the ellipsoidal PRS instead of per-row ones.
    transient : bool
        True (default): margins from :math:`\Sigma_{t+i}` (small at the start); False:
        :math:`\Sigma_\infty` at every stage (constant margins, more conservative).
    terminal : {"auto", "none"}
        "auto": the OCP's terminal set, or (if it has none) the maximal positively invariant
        set of ``A - B K`` in :math:`\{z : F z \le f - m^x_\infty,\ -G K z \le g -
        m^u_\infty\}` (margins of :math:`\Sigma_\infty`). "none": no terminal constraint;
        then the shifted plan need not be feasible, recursive feasibility is lost and so is
        the chance-constraint guarantee after a failed solve (the fallback keeps running).
    saturate : bool
        False (default): the input ``v - K e`` is applied as is; it satisfies ``U`` with
        probability ``1 - input_risk`` (``info["input_excess"]`` records a violation). True:
        the base-class projection onto ``U`` (inputs always in ``U``); a projected step makes
        ``e`` leave the recursion above, so the state guarantee then holds only approximately.
    settle_rtol : float
        ``transient=True`` uses :math:`\Sigma_k` up to the first ``k`` with
        :math:`\|\Sigma_\infty - \Sigma_k\| \le` ``settle_rtol`` :math:`\|\Sigma_\infty\|`,
        and :math:`\Sigma_\infty \succeq \Sigma_k` after it (safe, monotone).
    max_iter_terminal : int
        Iteration limit of the invariant-set recursion.

    Attributes
    ----------
    tube : ProbabilisticTube
    ocp : OCP
        The OCP with the stationary margins (what :meth:`to_cvxpy` exports); at time ``t``
        the QP uses :meth:`margins_at` ``(t)`` instead.
    state_margins, input_margins : ndarray or None
        Stationary margins ``(m_X,)``, ``(m_U,)`` (of :math:`\Sigma_\infty`).
    terminal_set : Polytope or None
    settling_steps : int
        Last time index with its own covariance (0 with ``transient=False``).
    nominal_state : ndarray or None
        :math:`z_t` for the next step (None before the first step and after :meth:`reset`).

    Raises
    ------
    ValidationError
        A risk outside (0, 1), a covariance that is not symmetric PSD, a non-stabilizing
        ``K`` or a model that is not linear.
    DimensionError
        A covariance or risk vector of the wrong size.
    TighteningError
        A tightened set or the terminal set is empty.
    """

    def __init__(
        self,
        ocp: OCP,
        noise_covariance: ArrayLike,
        solver: str | None = None,
        form: str | None = None,
        *,
        K: ArrayLike | None = None,
        state_risk: Any = 0.05,
        input_risk: Any = 0.05,
        distribution: str = "gaussian",
        joint: bool = False,
        transient: bool = True,
        terminal: str = "auto",
        saturate: bool = False,
        settle_rtol: float = 1e-6,
        options: ControllerOptions | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        max_iter_terminal: int = 200,
        **solver_keywords: Any,
    ) -> None:
        require_ocp(ocp)
        if ocp.kind != "linear":
            raise ValidationError(
                f"StochasticMPC needs an OCP of a linear model, got a {ocp.kind} model"
            )
        if ocp.initial_set is not None:
            raise ValidationError(
                "StochasticMPC fixes z_0 to the nominal state; pass an OCP without initial_set"
            )
        if terminal not in ("auto", "none"):
            raise OptionError(f"terminal must be 'auto' or 'none', got {terminal!r}")
        for name, flag in (("transient", transient), ("saturate", saturate), ("joint", joint)):
            if not isinstance(flag, bool | np.bool_):
                raise OptionError(f"{name} must be True or False, got {flag!r}")
        rt = float(settle_rtol)
        if not (np.isfinite(rt) and rt > 0):
            raise ValidationError(f"settle_rtol must be a positive number, got {settle_rtol!r}")
        opts = ControllerOptions.resolve(
            options,
            owner=type(self).__name__,
            solver=solver,
            form=form,
            preset=preset,
            on_failure=on_failure,
            **solver_keywords,
        )
        Km = stabilizing_gain(ocp, K, consequence="; the error covariance would grow without bound")
        A_K = ocp.A - ocp.B @ Km
        self.tube = ProbabilisticTube(
            A_K,
            Km,
            noise_covariance,
            state_risk,
            input_risk,
            distribution,
            joint=bool(joint),
            E=getattr(ocp.model, "E", None),
        )
        self.noise_covariance = np.asarray(noise_covariance, dtype=float)
        self.distribution = distribution
        self.joint = bool(joint)
        self.transient = bool(transient)
        self.saturate = bool(saturate)
        N = ocp.horizon
        # the multipliers are checked against the rows now (a risk vector of the wrong size)
        self._gamma_x = None if ocp.F is None else self.tube.state_multiplier(ocp.F.shape[0])
        self._gamma_u = None if ocp.G is None else self.tube.input_multiplier(ocp.G.shape[0])
        self.settling_steps = self.tube.settling_steps(rt) if self.transient else 0
        self._covariances = self.tube.covariances(max(self.settling_steps, 1))
        S_inf = self.tube.stationary
        mu = nu_m = None
        if ocp.F is not None:
            assert ocp.f is not None
            mu = self.tube.state_margins_for(ocp.F, S_inf)[0]
            check_nonempty(ocp.F, ocp.f, mu, name="state")
        if ocp.G is not None:
            assert ocp.g is not None
            nu_m = self.tube.input_margins_for(ocp.G, S_inf)[0]
            check_nonempty(ocp.G, ocp.g, nu_m, name="input")
        self.state_margins = mu
        self.input_margins = nu_m
        if terminal == "none":
            Xf = None
        elif ocp.terminal_set is not None:
            Xf = ocp.terminal_set
        else:
            Xf = self._terminal_set(ocp, Km, mu, nu_m, max_iter_terminal)
        self.terminal_set = Xf
        base = ocp.replace(
            state_margins=None if mu is None else np.tile(mu, (N + 1, 1)),
            input_margins=None if nu_m is None else np.tile(nu_m, (N, 1)),
            terminal_set=Xf,
        )
        self._z: FloatArray | None = None
        self._setup(base, Km, opts)
        self._offsets: dict[int, tuple[FloatArray, FloatArray]] = {}

    # -- offline design -----------------------------------------------------------------------
    @staticmethod
    def _terminal_set(
        ocp: OCP,
        K: FloatArray,
        mu: FloatArray | None,
        nu_m: FloatArray | None,
        max_iter: int,
    ) -> Polytope | None:
        """Maximal positively invariant set of ``A_K`` in the stationary tightened sets."""
        rows: list[FloatArray] = []
        rhs: list[FloatArray] = []
        if mu is not None and ocp.F is not None and ocp.f is not None:
            rows.append(ocp.F)
            rhs.append(ocp.f - mu)
        if nu_m is not None and ocp.G is not None and ocp.g is not None:
            rows.append(-ocp.G @ K)
            rhs.append(ocp.g - nu_m)
        if not rows:
            return None
        X = Polytope(np.vstack(rows), np.concatenate(rhs))
        try:
            Xf = max_positively_invariant(ocp.A - ocp.B @ K, X, max_iter=max_iter)
        except SetError as exc:
            raise TighteningError(
                "the terminal set (maximal positively invariant set of A - B K inside the "
                f"constraints tightened with the stationary covariance) failed: {exc}"
            ) from exc
        if Xf.is_empty():
            bounds = np.array2string(np.concatenate(rhs), precision=4)
            raise TighteningError(
                "the terminal set is empty: the noise covariance is too large for the "
                f"constraints (tightened bounds {bounds})"
            )
        return Xf

    def covariance_at(self, k: int) -> FloatArray:
        r""":math:`\Sigma_k` as used by the tightening (:math:`\Sigma_\infty` after
        :attr:`settling_steps`, and for every ``k`` with ``transient=False``)."""
        if self.transient and k <= self.settling_steps:
            return np.asarray(self._covariances[k])
        return self.tube.stationary

    def margins_at(self, t: int) -> tuple[FloatArray | None, FloatArray | None]:
        """State ``(N+1, m_X)`` and input ``(N, m_U)`` margins of the QP at time ``t``.

        Stage ``i`` uses :math:`\\Sigma_{t+i}` (:meth:`covariance_at`); stage 0 of the
        states is fixed (``z_{0|t} = z_t``) and not constrained.
        """
        ocp, N = self.ocp, self.horizon
        S = np.stack([self.covariance_at(t + i) for i in range(N + 1)])
        mx = None if ocp.F is None else self.tube.state_margins_for(ocp.F, S)
        mu = None if ocp.G is None else self.tube.input_margins_for(ocp.G, S[:N])
        return mx, mu

    def _vector_offsets(self, t: int) -> tuple[FloatArray, FloatArray] | None:
        """``(l, u)`` offsets of time ``t`` relative to the stationary transcription."""
        if not self.transient or t > self.settling_steps:
            return None
        got = self._offsets.get(t)
        if got is None:
            mx, mu = self.margins_at(t)
            tr_t = transcribe(
                self.ocp.replace(state_margins=mx, input_margins=mu),
                self.options.form,  # type: ignore[arg-type]
            )
            base = self.transcription
            got = (_difference(tr_t.l0, base.l0), _difference(tr_t.u0, base.u0))
            self._offsets[t] = got
        return got

    def expected_cost_offset(self, t: int = 0) -> float:
        r""":math:`E[J(x, u)] - J(z, v)` of the prediction at time ``t``.

        With :math:`x = z + e`, :math:`u = v - K e`, :math:`E e = 0`:
        :math:`\sum_{i<N} \operatorname{tr}((Q + K^T R K - S K - K^T S^T)\Sigma_{t+i})
        + \operatorname{tr}(P \Sigma_{t+N})` (uses the covariances of the tightening).
        """
        c, K = self.ocp.cost, self.K
        assert K is not None and c.P is not None
        W = c.Q + K.T @ c.R @ K
        if c.S is not None:
            W = W - c.S @ K - K.T @ c.S.T
        N = self.horizon
        total = sum(float(np.trace(W @ self.covariance_at(t + i))) for i in range(N))
        return total + float(np.trace(c.P @ self.covariance_at(t + N)))

    # -- online -------------------------------------------------------------------------------
    @property
    def nominal_state(self) -> FloatArray | None:
        """:math:`z_t` of the next step (None: the next step starts from the measurement)."""
        return None if self._z is None else self._z.copy()

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        z = x if self._z is None else self._z
        xr, ur = self._step_references(state_reference, input_reference)
        tr = self.transcription
        q, l, u = tr.vectors(z, xr, ur, check=False)
        off = self._vector_offsets(self.n_steps)
        if off is not None:
            l, u = l + off[0], u + off[1]
        sol = self.solver.solve(q=q, l=l, u=u, warm_start=self.options.warm_start)
        info: dict[str, Any] = {
            "iterations": sol.iterations,
            "solver_wall_time": sol.wall_time,
            "time_index": self.n_steps,
        }
        return self._outcome(sol, z, xr, ur, info)

    def step(
        self,
        x: ArrayLike,
        *,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> ControlStep:
        """:meth:`Controller.step`, then the nominal state moves to :math:`z_{1|t}`.

        The applied input is ``u = v_0 - K (x - z_t)`` of the solved plan, or of the shifted
        previous plan when the solve fails (the base-class fallback; in the indirect-feedback
        scheme the shifted plan is the feasible candidate, so the guarantee is kept).
        """
        z = None if self._z is None else self._z
        out = super().step(x, state_reference=state_reference, input_reference=input_reference)
        if out.plan is not None:
            self._z = np.array(out.plan.states[1], dtype=float)
        else:  # first step failed: terminal law at z_0 = x
            z0 = np.asarray(x, dtype=float) if z is None else z
            self._z = np.asarray(self._terminal_step(z0)[1], dtype=float)
        return out

    def _apply_input_set(self, u: FloatArray, info: dict[str, Any]) -> tuple[FloatArray, bool]:
        if self.saturate:
            return super()._apply_input_set(u, info)
        if self.ocp.G is not None:
            excess = self.input_projection.violation(u)
            if excess > 0.0:
                info["input_excess"] = float(excess)
        return u, False

    def reset(self) -> None:
        """Forget the plan and counters, and the nominal state (next ``z_0`` is the measurement)."""
        super().reset()
        self._z = None

    def _rebuild_solvers(self) -> None:
        super()._rebuild_solvers()
        self._offsets = {}

    def __repr__(self) -> str:
        return (
            f"StochasticMPC(nx={self.nx}, nu={self.nu}, N={self.horizon}, "
            f"distribution={self.distribution!r}, joint={self.joint}, "
            f"solver={self.options.solver!r}, form={self.options.form!r})"
        )
