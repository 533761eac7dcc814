r"""Robust adaptive MPC for nonlinear parameter-affine models by successive linearization.

The plant is :math:`x^+ = f_0(x,u) + G(x,u)\theta + E w` (:class:`robmpc.ParameterAffineModel`,
e.g. the CSTR of docs/theory.md §4.5). It is linearized at every step along the previous
point-estimate prediction (real-time iteration, Diehl, Bock, Schlöder 2005; the prediction,
unlike the tube centre, is unique at the optimum: docs/theory.md §5.6); the linearization is
again parameter-affine, with stage-dependent matrices, and the SOCP of the linear controller
(docs/theory.md §5.5) is solved with those values. In the default mode the Jacobian box of
the metric is sampled and the linearization error is not bounded; the certified mode bounds
both (docs/theory.md §6.2-6.3; the class docstring states what it proves).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector
from robmpc.controllers.adaptive.base import (
    _AdaptiveBase,
    _check_references,
    _default_options,
    _problem,
)
from robmpc.controllers.adaptive.design import (
    _box_of,
    _box_vertices,
    _input_vertices,
    _lmi,
    _sqrtm_psd,
)
from robmpc.controllers.adaptive.settings import AdaptiveSettings
from robmpc.controllers.adaptive.socp import StageModel
from robmpc.controllers.base import ControllerOptions, _Outcome
from robmpc.exceptions import ModelError, TighteningError, ValidationError
from robmpc.models import NonlinearModel, ParameterAffineModel
from robmpc.tubes import disturbance_bound_P, jacobian_polytope, linearization_error_bound

__all__ = ["AdaptiveSLMPC"]

FloatArray = NDArray[np.float64]


class AdaptiveSLMPC(_AdaptiveBase):
    r"""Robust adaptive MPC for nonlinear parameter-affine models by successive linearization.

    The model :math:`x^+ = F(x, u, \theta) = f_0(x,u) + G(x,u)\theta + E w` (the discrete
    form of a :class:`robmpc.ParameterAffineModel`: forward Euler for continuous models) is
    linearized at every step along a trajectory :math:`(\bar z_k, \bar v_k)` (real-time
    iteration: Diehl, Bock, Schlöder, *SIAM J. Control Optim.* 43(5), 2005): the shifted
    point-estimate prediction :math:`(\hat z, \hat u)` of the previous step, then, for the
    further ``iterations``, that of the last iterate. The returned plan is the tube centre
    :math:`(z, v)`, which is not unique at the optimum (the cost sees it only through
    :math:`K z`); the prediction is, so the iterates do not depend on the solver
    (docs/theory.md §5.6). The certified mode linearizes along :math:`(z, v)` (below).
    Because :math:`F` is affine in :math:`\theta`, its Jacobian is too,
    :math:`J_k(\theta) = J_{0k} + \sum_i \theta_i J_{ik}` (exact Jacobians of all stages and
    all :math:`\theta = 0, e_1, \dots, e_p` in one batched complex-step call of
    :meth:`robmpc.NonlinearModel.linearize_stages`), so the linearization is a
    :class:`StageModel` with :math:`D_k(z, v) = G(\bar z_k, \bar v_k) + [J_{ik}((z,v) -
    (\bar z_k, \bar v_k))]_i` and the SOCP of :class:`AdaptiveTubeMPC` applies unchanged
    (stage-dependent values, same sparsity pattern). Offline, :math:`P, K, \rho` come from the
    LMI at the vertices of a box of Jacobians sampled over ``region`` x inputs x the parameter
    box (:func:`robmpc.tubes.jacobian_polytope`: an *estimate*).

    **What is not certified (default mode).** The linearization error is not bounded (only
    the optional ``settings.linearization_allowance`` is added to :math:`\bar w`), the
    Jacobian box is sampled, and the terminal quantities at the target are computed from the
    linearization there. Constraint satisfaction and recursive feasibility are therefore
    checked by simulation, not guaranteed.

    **Certified mode** (``AdaptiveSettings(certified=True, trust_region=tau_bar,
    interval_subdivisions=...)``; docs/theory.md §6.2-6.3, error model "nominal"). Let
    :math:`C` = ``region`` (a box), :math:`U` = ``u_region`` (must contain the box of
    ``input_set``), :math:`\Theta_b` the parameter box, :math:`\bar\xi_k = (\bar z_k,
    \bar v_k)` the linearization point (the shifted previous plan, clipped into
    :math:`C \times U`) and :math:`F_{\mathrm{lin},k}` the linearization there. For
    :math:`x \in X_k = \{\|x - z_k\|_P \le s_k\}`, :math:`\kappa = v_k - K(x - z_k)`,

    .. math::

        F(x, \kappa, \theta) + Ew - z_{k+1} = [F(x,\kappa,\theta) - F(z_k,v_k,\theta)]
        + [F - F_{\mathrm{lin},k}](z_k,v_k,\theta)
        + [F_{\mathrm{lin},k}(z_k,v_k,\theta) - F_{\mathrm{lin},k}(z_k,v_k,c)]
        + [F_{\mathrm{lin},k}(z_k,v_k,c) - z_{k+1}] + Ew,

    whose P-norm is at most :math:`\rho s_k + \tfrac12\tilde L\bar\tau^2 + t_k + r_k +
    \bar w_0`:

    (i) :math:`\rho`: the LMI is imposed at the vertices of a **certified** box of the
    Jacobians :math:`(\partial_x F, \partial_u F)` of the augmented map over
    :math:`C \times U \times \Theta_b` (:func:`robmpc.tubes.estimates.jacobian_polytope`,
    ``method="interval"``), so :math:`\|S(A - BK)S^{-1}\| \le \rho` for every Jacobian
    there (convexity of the norm); by the mean-value theorem along the segment from
    :math:`(z_k, v_k)` to :math:`(x, \kappa)` (in :math:`C \times U` since both ends are and
    both sets are convex) the first bracket is at most :math:`\rho\|x - z_k\|_P`, for the
    nonlinear map and every :math:`\theta \in \Theta_b`;
    (ii) the remainder: ``linearization_error_bound(method="interval")`` gives certified
    :math:`H_i \ge \sup \|\nabla^2 F_i\|_2` over :math:`C \times U \times \Theta_b` (the
    :math:`(x,u)` block of the Hessian has norm at most that of the full one), hence
    :math:`\|r\|_2 \le \tfrac12\|H\|_2\tau^2` (:math:`\|H\|_2` = ``L_J``) for
    :math:`\|(z_k,v_k) - \bar\xi_k\|_2 \le \tau`, and :math:`\|r\|_P = \|S r\|_2 \le
    \|S\|_2\|r\|_2`: the constant **allowance** :math:`\tfrac12\|S\|_2 L_J \bar\tau^2` is
    added to :math:`\bar w`. The SOCP gets the trust region :math:`\|(z_k, v_k) -
    \bar\xi_k\|_\infty \le \bar\tau/\sqrt{n_x+n_u}` (:math:`k < N`; linear rows whose
    bounds are rewritten every step, which implies the 2-norm bound);
    (iii) :math:`t_k, r_k` as in docs/theory.md §5.5 (exact for the linearized model).
    The tube must stay in :math:`C`: the box rows of :math:`C` are appended to the state rows
    and tightened like them (:math:`F_C z_k + \|P^{-1/2}F_C^T\| s_k \le f_C`, so
    :math:`X_k \subseteq C`); the inputs :math:`\kappa` stay in ``input_set`` :math:`\subseteq
    U` by the input rows.

    *Terminal ingredients for the nonlinear map* (``terminal="tube"``). With
    :math:`v = u_r - K(z - x_r)` on :math:`X_f`, the appended stage is linearized at its own
    point, so its remainder is 0 and :math:`D_N = G(z_N, v_N)`; choosing
    :math:`z_{N+1} = x_r + F(z_N, v, c) - F(x_r, u_r, c)` gives
    :math:`\|z_{N+1} - x_r\|_P \le \rho\alpha` by (i) and the mismatch
    :math:`r_N = \|F(x_r,u_r,c) - x_r\|_P \le r_0 = \max_{\theta \in \Theta_b}\|S(F(x_r,
    u_r,\theta) - x_r)\|` (the maximum of a convex function of an affine map of
    :math:`\theta`: attained at a box vertex, computed exactly); :math:`t_N \le t_0 +
    \gamma\|z_N - x_r\|_P` with :math:`t_0 = \|S G(x_r,u_r)\Sigma_0^{1/2}\|_F` and
    :math:`\gamma = \|S\|_2 L_J \|[I; -K]S^{-1}\|_2 \|\Sigma_0^{1/2}\|_2` (row :math:`i` of
    :math:`G` is :math:`\partial_\theta F_i`, whose :math:`(x,u)`-derivative is a block of
    :math:`\nabla^2 F_i`, so :math:`\|\Delta G\|_F \le L_J \|\Delta\xi\|_2`); the closed
    form of :func:`~robmpc.controllers.adaptive.design_tube` then applies with the region rows
    included (so
    :math:`X_f \oplus \bar s` stays in :math:`C`). On the CSTR this fails
    (:math:`r_0, t_0 > 0`: the equilibrium depends on :math:`\theta`) and
    ``terminal="none"`` must be used.

    *What the certified mode proves and what it does not.* At every step whose SOCP is
    solved, every successor for every :math:`\theta` of the current set and :math:`w \in W`
    lies in the planned tube, the tube lies in :math:`C` and the state constraints, and the
    applied inputs satisfy the input constraints; after a failed solve the fallback applies
    the shifted plan with its feedback, whose tube stays valid (the set only shrinks) for
    the remaining stages of the last solved plan (not beyond its horizon).
    **Recursive feasibility is not proved**: re-linearizing changes :math:`F_{\mathrm{lin}}`
    and :math:`D` of the shifted candidate by up to the remainder bound, which the constant
    allowance does not pay a second time. A state outside :math:`C` makes the SOCP infeasible
    (fallback, or :class:`robmpc.InfeasibleError` with ``on_failure="raise"``);
    linearization points outside :math:`C \times U` are clipped into it. ``design.certified``
    and ``design.certificate`` report the method strings, :math:`\rho`, the allowance, and
    the terminal quantities. :class:`~robmpc.exceptions.TighteningError` if the LMI at the
    certified vertices has no solution (shrink ``region`` or the prior) or no terminal set
    exists.

    Parameters
    ----------
    ocp : OCP
        As for :class:`AdaptiveTubeMPC`, with ``ocp.model`` a
        :class:`robmpc.ParameterAffineModel` (vectorized, complex-safe ``f0`` and ``G``: the
        Jacobians are complex-step). The OCP's references, when not zero, must equal
        ``x_ref`` and ``u_ref``.
    parameter_set, disturbance_set, metric, settings, options, solver, preset, on_failure
        As for :class:`AdaptiveTubeMPC`.
    x_ref, u_ref : array_like
        Target (an equilibrium of the prior-centre model).
    region : (lb, ub)
        State box over which the Jacobians are sampled for the metric (default: the box of
        ``state_set``); in certified mode the region :math:`C` of the certificate.
    u_region : (lb, ub), optional
        Input box for the sampling (default: the box of ``input_set``).
    rng : numpy.random.Generator, optional
        For the Jacobian sampling.
    target : callable, optional
        ``target(theta_hat) -> (x_r, u_r)``: the cost's target for the current point estimate
        (e.g. the equilibrium of the point-estimate model with the desired temperature), so the
        certainty-equivalent prediction is steered to its own steady state; the terminal set
        and law keep ``x_ref``, ``u_ref``. Default: the fixed ``x_ref``, ``u_ref``.
    """

    _iterative = True

    def __init__(
        self,
        ocp: Any,
        parameter_set: Any = None,
        disturbance_set: float | ArrayLike | None = None,
        *,
        x_ref: ArrayLike,
        u_ref: ArrayLike,
        metric: Any = None,
        region: tuple[ArrayLike, ArrayLike] | None = None,
        u_region: tuple[ArrayLike, ArrayLike] | None = None,
        settings: AdaptiveSettings | None = None,
        options: ControllerOptions | None = None,
        solver: str | None = None,
        preset: str | None = None,
        on_failure: str | None = None,
        rng: np.random.Generator | None = None,
        target: Callable[[FloatArray], tuple[ArrayLike, ArrayLike]] | None = None,
        **keywords: Any,
    ) -> None:
        owner = type(self).__name__
        pb = _problem(owner, ocp, parameter_set, disturbance_set, keywords)
        model = pb.model
        if target is not None and not callable(target):
            raise ValidationError("target must be a callable theta -> (x_ref, u_ref)")
        self._target_fn = target

        if not isinstance(model, ParameterAffineModel):
            raise ModelError(
                f"model must be a robmpc.ParameterAffineModel, got {type(model).__name__}"
            )
        if not model.vectorized:
            raise ModelError("AdaptiveSLMPC needs a vectorized, complex-safe model (f0, G)")
        opts = ControllerOptions.resolve(
            _default_options(options),
            owner=owner,
            solver=solver,
            preset=preset,
            on_failure=on_failure,
            **keywords,
        )
        self._init_from_problem(pb, settings, opts)
        P_terminal = pb.P_terminal
        nx, nu, p = self.nx, self.nu, self.p
        self.x_r = as_vector("x_ref", x_ref, nx)
        self.u_r = as_vector("u_ref", u_ref, nu)
        _check_references(owner, self.ocp, self.x_r, self.u_r)
        f0, Gf, dt, cont = model.f0, model.G, model.dt, model.continuous

        def f_aug(x: Any, ua: Any) -> Any:
            u = ua[..., :nu]
            th = ua[..., nu:]
            rhs = np.asarray(f0(x, u)) + np.einsum("...ij,...j->...i", np.asarray(Gf(x, u)), th)
            return x + dt * rhs if cont else rhs

        xt = self.x_r
        ut = np.concatenate([self.u_r, self.prior_center])
        self.augmented = NonlinearModel(
            f_aug, nx, nu + p, None, name=f"{model.name}_aug", x_test=xt, u_test=ut
        )
        # the per-step linearization: the model's own augmented map when it offers one (a
        # CasADi parameter-affine model: AD Jacobians and values from one compiled call),
        # else the complex-step map above; the offline design (sampled or certified Jacobian
        # box) keeps the map above
        own = getattr(model, "augmented_model", None)
        self._linearization_model: Any = (
            own(x_test=xt, u_test=ut) if callable(own) else self.augmented
        )
        # offline metric over region x inputs x parameter box
        if region is None:
            region = _box_of(self.Fx, self.fx, nx, "state_set")
        if u_region is None:
            u_region = _box_of(self.Gu, self.gu, nu, "input_set")
        xl = as_vector("region[0]", region[0], nx)
        xu = as_vector("region[1]", region[1], nx)
        ul = as_vector("u_region[0]", u_region[0], nu)
        uu = as_vector("u_region[1]", u_region[1], nu)
        lo, hi = self.theta_box
        self._certified_region: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
        if self.settings.certified:
            self._certified_setup(metric, xl, xu, ul, uu, P_terminal)
            return
        jp = jacobian_polytope(
            self.augmented,
            xl,
            xu,
            np.concatenate([ul, lo]),
            np.concatenate([uu, hi]),
            n_samples=400,
            rng=rng if rng is not None else np.random.default_rng(0),
            max_vertices=4096,
        )
        Av, Bv = _input_vertices(jp, nx, nu)
        self.jacobian_box = jp
        self.metric = metric if metric is not None else _lmi(Av, Bv, self.settings)
        # terminal quantities from the linearization at the target
        lin = self.linearize(np.tile(self.x_r, (self.N, 1)), np.tile(self.u_r, (self.N, 1)))
        S = _sqrtm_psd(np.asarray(self.metric.P, dtype=float))
        Sh0 = _sqrtm_psd(self.prior_shape)
        Dr = lin.D(0, self.x_r, self.u_r)
        t0 = float(np.linalg.norm(S @ Dr @ Sh0))
        Ac, Bc, ac = lin.at(self.prior_center)
        drift = Ac[0] @ self.x_r + Bc[0] @ self.u_r + ac[0] - self.x_r
        r0 = float(np.linalg.norm(S @ drift)) + float(np.linalg.norm(S @ Dr @ Sh0, 2))
        self._lin_ref = lin

        def pmap(Sinv: FloatArray) -> FloatArray:
            cols = []
            for j in range(nx):
                zc = Sinv[:, j]
                Dj = lin.D(0, self.x_r + zc, self.u_r - self.metric.K @ zc) - Dr
                cols.append((S @ Dj @ Sh0).ravel())
            return np.stack(cols, axis=1)

        self.design = self._design_tube(
            self.metric,
            Av,
            Bv,
            pmap,
            r0=r0,
            t0=t0,
            allowance=self.settings.linearization_allowance,
        )
        self._finish_setup(P_terminal)

    def _interval_map(self, x: Any, ua: Any) -> Any:
        """The augmented discrete map written with operations that keep interval jets."""
        nu, p, m = self.nu, self.p, self.model
        u = ua[..., :nu]
        th = ua[..., nu:]
        rhs = m.f0(x, u)
        Gm = m.G(x, u)
        for j in range(p):
            rhs = rhs + Gm[..., :, j] * th[..., j : j + 1]
        return x + m.dt * rhs if m.continuous else rhs

    def _certified_setup(
        self,
        metric: Any,
        xl: FloatArray,
        xu: FloatArray,
        ul: FloatArray,
        uu: FloatArray,
        P_terminal: ArrayLike | None,
    ) -> None:
        """Offline design of the certified mode (class docstring, "Certified mode")."""
        nx, nu, p = self.nx, self.nu, self.p
        st = self.settings
        if not (np.all(np.isfinite(xl)) and np.all(np.isfinite(xu)) and np.all(xl < xu)):
            raise ValidationError("certified mode: region must be a bounded box with lb < ub")
        if self.Gu.shape[0]:
            bl, bu = _box_of(self.Gu, self.gu, nu, "input_set")
            if np.any(bl < ul - 1e-12) or np.any(bu > uu + 1e-12):
                raise ValidationError(
                    "certified mode: the box of input_set must lie inside u_region (every "
                    f"applied input must be in the certified input box); got input box "
                    f"[{bl}, {bu}] and u_region [{ul}, {uu}]"
                )
        if np.any(self.x_r <= xl) or np.any(self.x_r >= xu):
            raise ValidationError("certified mode: x_ref must lie in the interior of region")
        lo, hi = self.theta_box
        za_l, za_u = np.concatenate([ul, lo]), np.concatenate([uu, hi])
        subs = np.array([st.interval_subdivisions] * (nx + nu) + [1] * p)
        jp = jacobian_polytope(
            self.augmented,
            xl,
            xu,
            za_l,
            za_u,
            method="interval",
            subdivisions=subs,
            max_vertices=1 << 16,
            interval_f=self._interval_map,
        )
        if not jp.certified:  # pragma: no cover - method="interval" always certifies
            raise TighteningError("certified mode: the Jacobian box is not certified")
        Av, Bv = _input_vertices(jp, nx, nu)
        self.jacobian_box = jp
        if metric is None:
            try:
                metric = _lmi(Av, Bv, st)
            except TighteningError as exc:
                raise TighteningError(
                    "certified mode: the contraction LMI at the vertices of the certified "
                    f"Jacobian box over region [{xl}, {xu}] x inputs [{ul}, {uu}] x the "
                    f"parameter box has no solution ({exc}); shrink the region or the prior"
                ) from exc
        self.metric = metric
        hb = linearization_error_bound(
            self.augmented,
            xl,
            xu,
            za_l,
            za_u,
            method="interval",
            subdivisions=subs,
            interval_f=self._interval_map,
        )
        P = np.asarray(metric.P, dtype=float)
        S = _sqrtm_psd(P)
        Si = np.linalg.inv(S)
        nS = float(np.linalg.norm(S, 2))
        tau = float(st.trust_region)
        # ||r||_P <= ||S||_2 ||r||_2 <= ||S||_2 (1/2) ||H||_2 tau^2, ||H||_2 = L_J
        allowance = 0.5 * nS * float(hb.L_J) * tau**2
        Sh0 = _sqrtm_psd(self.prior_shape)
        # terminal quantities of the nonlinear map (class docstring)
        Gr = np.asarray(self.model.regressor(self.x_r, self.u_r), dtype=float)
        t0 = float(np.linalg.norm(S @ Gr @ Sh0))
        verts = _box_vertices(lo, hi)
        drifts = np.array([self.model.step(self.x_r, self.u_r, th) - self.x_r for th in verts])
        r0 = float(np.max(np.linalg.norm(drifts @ S.T, axis=1)))
        IK = np.vstack([np.eye(nx), -np.asarray(metric.K, dtype=float)])
        gamma = (
            nS * float(hb.L_J) * float(np.linalg.norm(IK @ Si, 2)) * float(np.linalg.norm(Sh0, 2))
        )
        # region rows: F_C z_k + ||S^-1 F_C^T|| s_k <= f_C, appended to the state rows
        FC = np.vstack([np.eye(nx), -np.eye(nx)])
        fC = np.concatenate([xu, -xl])
        self.Fx = np.vstack([self.Fx, FC])
        self.fx = np.concatenate([self.fx, fC])
        self._certified_region = (xl, xu, ul, uu)
        self._lin_ref = self.linearize(
            np.tile(self.x_r, (self.N, 1)), np.tile(self.u_r, (self.N, 1))
        )
        design = self._design_tube(
            metric,
            Av,
            Bv,
            None,
            r0=r0,
            t0=t0,
            allowance=allowance + st.linearization_allowance,
            gamma=gamma,
        )
        Wv = _box_vertices(-self.w_box, self.w_box) @ self.E.T
        cert = {
            "jacobian_method": (
                "certified: interval hull of first-order interval-jet enclosures "
                "(robmpc.tubes.estimates.jacobian_polytope, method='interval', subdivisions "
                f"{jp.subdivisions}) of the augmented map over region x u_region x theta box"
            ),
            "hessian_method": str(hb.method),
            "rho": design.rho,
            "allowance": allowance,
            "L_J": float(hb.L_J),
            "H": np.asarray(hb.H, dtype=float).copy(),
            "trust_region": tau,
            "region": (xl.copy(), xu.copy()),
            "u_region": (ul.copy(), uu.copy()),
            "w_bar_disturbance": float(disturbance_bound_P(P, Wv)),
            "gamma": gamma,
            "r0": r0,
            "t0": t0,
            "n_vertices": int(Av.shape[0]),
            "subdivisions": tuple(int(v) for v in subs),
        }
        self.design = dataclasses.replace(
            design, certified=True, certificate=MappingProxyType(cert)
        )
        self._finish_setup(P_terminal)

    def _solve(self, x: FloatArray, state_reference: Any, input_reference: Any) -> _Outcome:
        if self._target_fn is not None:
            xr, ur = self._target_fn(self._theta_hat.copy())
            self._cost_target = (
                as_vector("target()[0]", xr, self.nx),
                as_vector("target()[1]", ur, self.nu),
            )
        return super()._solve(x, state_reference, input_reference)

    def linearize(self, Z: FloatArray, V: FloatArray) -> StageModel:
        r"""The stage model of the SOCP: the discrete model linearized along a trajectory.

        Because the model is affine in :math:`\theta`, its linearization is too; the Jacobians
        at :math:`\theta = 0, e_1, \dots, e_p` along all stages come from one batched
        complex-step call.

        Parameters
        ----------
        Z : ndarray (K, nx)
            Linearization states.
        V : ndarray (K, nu)
            Linearization inputs.

        Returns
        -------
        StageModel
            :math:`x_{k+1} \approx a_k(\theta) + A_k(\theta) x_k + B_k(\theta) u_k`, exact in
            :math:`\theta` and to first order in :math:`(x_k, u_k)` about :math:`(Z_k, V_k)`.
        """
        N, nx, nu, p = Z.shape[0], self.nx, self.nu, self.p
        thetas = np.vstack([np.zeros(p), np.eye(p)])  # (p+1, p)
        X = np.tile(Z, (p + 1, 1))
        Ua = np.hstack([np.tile(V, (p + 1, 1)), np.repeat(thetas, N, axis=0)])
        lm = self._linearization_model
        if lm is self.augmented:
            A, Bfull, _ = lm.linearize_stages(X, Ua)
            F0 = lm.discrete_map(Z, np.hstack([V, np.zeros((N, p))]))
        else:
            # the model's own map: values and Jacobians of all p + 1 copies in one call; the
            # first N rows are at theta = 0
            F, A, Bfull = lm.values_and_jacobians(X, Ua)
            F0 = F[:N]
        A = A.reshape(p + 1, N, nx, nx)
        Bu = Bfull[:, :, :nu].reshape(p + 1, N, nx, nu)
        Gd = Bfull[:N, :, nu:]  # (N, nx, p): regressor at the plan
        A0, B0 = A[0], Bu[0]
        a0 = F0 - np.einsum("kij,kj->ki", A0, Z) - np.einsum("kij,kj->ki", B0, V)
        Ai = np.transpose(A[1:] - A0[None], (1, 0, 2, 3))  # (N, p, nx, nx)
        Bi = np.transpose(Bu[1:] - B0[None], (1, 0, 2, 3))
        di = (
            np.transpose(Gd, (0, 2, 1))
            - np.einsum("kirc,kc->kir", Ai, Z)
            - np.einsum("kirc,kc->kir", Bi, V)
        )
        return StageModel(A=A0, B=B0, a=a0, Ai=Ai, Bi=Bi, di=di)

    def _relinearization_point(
        self, x: FloatArray, parts: dict[str, FloatArray]
    ) -> tuple[FloatArray, FloatArray]:
        r"""The point-estimate prediction; in certified mode the tube centre :math:`(z, v)`.

        The certificate bounds the remainder at the tube centre :math:`(z_k, v_k)`, which the
        trust region keeps within :math:`\bar\tau` of the linearization point, and the shifted
        previous centre is the candidate that this trust region must admit; the certified
        mode therefore linearizes along :math:`(z, v)` (docs/theory.md §5.6).
        """
        if self._certified_region is not None:
            return parts["z"].copy(), parts["v"].copy()
        return super()._relinearization_point(x, parts)

    def _guess(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        r"""Linearization trajectory: the shifted previous one, else a rollout of the terminal law.

        The shifted previous trajectory is the point-estimate prediction :math:`(\hat z,
        \hat u)` of the last solved plan (:meth:`prediction`, unique at the optimum), shifted
        with the terminal law as often as the plan was (once, plus once per fallback since);
        in certified mode it is the shifted plan :math:`(z, v)` itself
        (:meth:`_relinearization_point`).

        The rollout :math:`z_{k+1} = f(z_k, \operatorname{proj}_U(u_r - K (z_k - x_r)),
        \hat\theta)` from ``x`` is abandoned as soon as it runs away (leaves
        :math:`|z - x| \le 10 (1 + |x|)`, overflows, or the model fails there; an Euler
        model can diverge within the horizon far from the target), and the guess is then the
        measured state held with the input reference.
        """
        N = self.N
        if self._last_plan is not None:
            pred = self._last_prediction
            if self._certified_region is not None or pred is None:
                plan = self.shift_plan(self._last_plan)
            else:
                plan = pred
                for _ in range(self._last_plan.shifted + 1):
                    plan = self.shift_plan(plan)
            return plan.states[:N], plan.inputs
        Z = np.empty((N, self.nx))
        V = np.empty((N, self.nu))
        z = x.copy()
        c = self._set_center
        bound = 10.0 * (1.0 + np.abs(x))
        ran_away = False
        with np.errstate(all="ignore"):
            for k in range(N):
                if not (np.all(np.isfinite(z)) and np.all(np.abs(z - x) <= bound)):
                    ran_away = True
                    break
                v = self.project_input(self.u_r - self.design.K @ (z - self.x_r))
                Z[k], V[k] = z, v
                if k + 1 < N:
                    try:
                        z = np.asarray(self.model.step(z, v, c), dtype=float)
                    except ModelError:
                        ran_away = True
                        break
        if ran_away:
            Z[:] = x
            V[:] = self.u_r
        return Z, V

    def _stage_model(self, x: FloatArray, guess: Any = None) -> StageModel:
        if guess is None:
            Z, V = self._guess(x)
        else:
            Z, V = guess[0][: self.N], guess[1]
        if self._certified_region is not None:
            # linearize inside C x U (the remainder bound holds for any point there)
            xl, xu, ul, uu = self._certified_region
            Z, V = np.clip(Z, xl, xu), np.clip(V, ul, uu)
            delta = self.settings.trust_region / math.sqrt(self.nx + self.nu)
            self.socp.set_trust_region(Z, V, delta)
        return self.linearize(Z, V)

    def _regression(
        self, x: FloatArray, u: FloatArray, x_next: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        m = self.model
        return m.regressor(x, u), x_next - m.f0_discrete(x, u)

    def _nominal_AB(self) -> tuple[FloatArray, FloatArray]:
        Ac, Bc, _ = self._lin_ref.at(self.prior_center)
        return Ac[0], Bc[0]

    def _nominal_successor(self, z: FloatArray, v: FloatArray) -> FloatArray:
        return np.asarray(self.model.step(z, v, self._set_center), dtype=float)
