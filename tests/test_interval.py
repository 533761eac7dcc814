"""Interval arithmetic (robmpc.interval) and the certified bounds of robmpc.tubes.estimates.

Every enclosure is checked against independent point evaluations (numpy on floats at random
points of the box), closed forms, or the model's own exact Jacobians.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.exceptions import OptionError
from robmpc.interval import Interval, IntervalError, Jet, discrete_map_jet, jet_variables
from robmpc.systems.cstr import cstr, cstr_rhs
from robmpc.tubes.estimates import (
    jacobian_polytope,
    linearization_error_bound,
    lipschitz_constant,
)

REGION = ([-0.5, -0.5], [0.5, 0.1])  # as in tests/test_nonlinear_tubes.py


def _random_boxes(rng, n, lo, hi, max_width):
    a = rng.uniform(lo, hi, n)
    w = rng.uniform(0, max_width, n)
    return a, a + w


def _points_in(rng, lo, hi, m):
    t = rng.random((m, *np.shape(lo)))
    t[0], t[1] = 0.0, 1.0  # the endpoints themselves
    return np.clip(lo + t * (hi - lo), lo, hi)  # lo + (hi - lo) can round above hi


UNARY = [
    (np.exp, (-30.0, 30.0)),
    (np.log, (1e-3, 100.0)),
    (np.sqrt, (0.0, 100.0)),
    (np.sin, (-20.0, 20.0)),
    (np.cos, (-20.0, 20.0)),
    (np.tanh, (-5.0, 5.0)),
    (np.sinh, (-5.0, 5.0)),
    (np.cosh, (-5.0, 5.0)),
    (np.arctan, (-10.0, 10.0)),
    (np.square, (-3.0, 3.0)),
    (np.negative, (-3.0, 3.0)),
    (np.absolute, (-3.0, 3.0)),
    (np.reciprocal, (0.1, 10.0)),
]


@pytest.mark.parametrize(("fn", "dom"), UNARY, ids=[u[0].__name__ for u in UNARY])
def test_unary_enclosures_contain_point_values(fn, dom) -> None:
    rng = np.random.default_rng(1)
    lo, hi = _random_boxes(rng, 400, dom[0], dom[1] - 5.0 if dom[1] > 5 else dom[1], 5.0)
    hi = np.minimum(hi, dom[1])
    enc = fn(Interval(lo, hi))
    pts = _points_in(rng, lo, hi, 200)  # (200, 400)
    vals = fn(pts)
    assert np.all(enc.lo <= vals) and np.all(vals <= enc.hi)
    # and the enclosure is not trivially wide: within 1e-6 of the sampled range at the
    # monotone/smooth functions where the sampled range includes the extremes closely
    assert np.all(enc.lo >= np.min(vals, axis=0) - 1e-6 * (1 + np.abs(vals).max(axis=0)) - 0.1)


@pytest.mark.parametrize("op", ["add", "sub", "mul", "div", "pow2", "pow3", "powm2", "pow05"])
def test_binary_and_power_enclosures_contain_point_values(op) -> None:
    rng = np.random.default_rng(2)
    alo, ahi = _random_boxes(rng, 300, -4.0, 4.0, 3.0)
    blo, bhi = _random_boxes(rng, 300, 0.2, 4.0, 2.0)  # positive: division and powers
    if op == "pow05":
        alo, ahi = np.abs(alo), np.abs(alo) + (ahi - alo)
    a, b = Interval(alo, ahi), Interval(blo, bhi)
    fns = {
        "add": lambda x, y: x + y,
        "sub": lambda x, y: x - y,
        "mul": lambda x, y: x * y,
        "div": lambda x, y: x / y,
        "pow2": lambda x, y: x**2,
        "pow3": lambda x, y: x**3,
        "powm2": lambda x, y: y**-2,
        "pow05": lambda x, y: x**0.5,
    }
    enc = fns[op](a, b)
    xa = _points_in(rng, alo, ahi, 100)
    xb = _points_in(rng, blo, bhi, 100)
    vals = fns[op](xa, xb)
    assert np.all(enc.lo <= vals) and np.all(vals <= enc.hi)


def test_closed_form_ranges() -> None:
    x = Interval(-1.0, 2.0)
    sq = x**2
    assert float(sq.lo) == 0.0 and 4.0 <= float(sq.hi) <= 4.0 * (1 + 1e-14)
    # x * x does not know both factors are the same variable: [-2, 4] (dependency effect)
    xx = x * x
    assert -2.0 * (1 + 1e-14) <= float(xx.lo) <= -2.0 and 4.0 <= float(xx.hi) <= 4.0 + 1e-14
    s = np.sin(Interval(0.0, 4.0))
    assert float(s.hi) == 1.0 and np.sin(4.0) - 1e-14 <= float(s.lo) <= np.sin(4.0)
    c = np.cos(Interval(-0.1, 3.3))  # contains 0 and pi: the full range
    assert float(c.lo) == -1.0 and float(c.hi) == 1.0
    e = np.exp(Interval(-1.0, 1.0))
    assert np.exp(-1) * (1 - 1e-14) <= float(e.lo) <= np.exp(-1)
    assert np.exp(1) <= float(e.hi) <= np.exp(1) * (1 + 1e-14)
    # outward rounding: a point interval of 0.1 + 0.2 contains the exact real sum
    t = Interval(0.1) + Interval(0.2)
    assert float(t.lo) < 0.1 + 0.2 < float(t.hi) or float(t.lo) < float(t.hi)
    from fractions import Fraction

    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(float(t.lo)) <= exact <= Fraction(float(t.hi))
    p = Interval(1.0) / Interval(3.0)
    assert Fraction(float(p.lo)) <= Fraction(1, 3) <= Fraction(float(p.hi))


def test_edge_cases_large_exp_division_by_zero_and_domains() -> None:
    e = np.exp(Interval(0.0, 1000.0))
    assert float(e.lo) <= 1.0 and np.isinf(float(e.hi)) and not np.isnan(float(e.hi))
    prod = e * Interval(0.0, 1.0)  # 0 * inf: no information, but no NaN
    assert float(prod.lo) <= 0.0 and np.isinf(float(prod.hi))
    with pytest.raises(IntervalError, match="containing 0"):
        Interval(1.0) / Interval(-1.0, 1.0)
    with pytest.raises(IntervalError, match="containing 0"):
        Interval(-1.0, 1.0) ** -1
    with pytest.raises(IntervalError, match="log"):
        np.log(Interval(-1.0, 1.0))
    with pytest.raises(IntervalError, match="sqrt"):
        np.sqrt(Interval(-1.0, 1.0))
    with pytest.raises(IntervalError, match="truth value"):
        bool(Interval(0.0, 1.0) > 0.5)
    with pytest.raises(IntervalError, match="converted to a float"):
        float(Interval(0.0, 1.0))
    with pytest.raises(IntervalError, match="not supported"):
        np.arcsin(Interval(0.0, 0.5))
    with pytest.raises(robmpc.exceptions.ValidationError, match="lo must be <= hi"):
        Interval([0.0, 2.0], [1.0, 1.0])


def test_matmul_with_constant_matrices_encloses_products() -> None:
    rng = np.random.default_rng(3)
    M = rng.normal(size=(3, 4))
    lo = rng.normal(size=(50, 4))
    hi = lo + rng.random((50, 4))
    enc = Interval(lo, hi) @ M.T  # (50, 3)
    enc2 = M @ Interval(lo[0], hi[0])  # (3,)
    pts = _points_in(rng, lo, hi, 300)  # (300, 50, 4)
    vals = pts @ M.T
    assert np.all(enc.lo <= vals) and np.all(vals <= enc.hi)
    assert np.all(enc2.lo <= vals[:, 0]) and np.all(vals[:, 0] <= enc2.hi)
    # the product of a point interval is tight (to rounding)
    pt = Interval(lo) @ M.T
    assert np.allclose(pt.lo, lo @ M.T, rtol=1e-13, atol=1e-13)
    assert np.allclose(pt.hi, lo @ M.T, rtol=1e-13, atol=1e-13)


def _g(x, y):
    return np.exp(0.3 * x) * np.sin(y) + x**3 / (1.0 + y**2) + np.tanh(x * y)


def _g_derivatives(x, y):
    """Analytic gradient and Hessian of _g (independent of the jets)."""
    e, s, c = np.exp(0.3 * x), np.sin(y), np.cos(y)
    q = 1.0 + y**2
    t = np.tanh(x * y)
    d = 1 - t**2
    dd = -2 * t * d
    gx = 0.3 * e * s + 3 * x**2 / q + y * d
    gy = e * c - 2 * y * x**3 / q**2 + x * d
    gxx = 0.09 * e * s + 6 * x / q + y * y * dd
    gxy = 0.3 * e * c - 6 * x**2 * y / q**2 + d + x * y * dd
    gyy = -e * s + x**3 * (6 * y**2 - 2) / q**3 + x * x * dd
    return np.stack([gx, gy], -1), np.stack(
        [np.stack([gxx, gxy], -1), np.stack([gxy, gyy], -1)], -2
    )


def test_jet_derivatives_contain_exact_gradients_and_hessians() -> None:
    rng = np.random.default_rng(4)
    lo = rng.uniform(-1.5, 1.0, (60, 2))
    hi = lo + rng.uniform(0.01, 0.5, (60, 2))
    Z = jet_variables(lo, hi, np.eye(2), order=2)
    out = _g(Z[:, 0], Z[:, 1])
    assert isinstance(out, Jet) and out.shape == (60,)
    pts = _points_in(rng, lo, hi, 100)  # (100, 60, 2)
    val = _g(pts[..., 0], pts[..., 1])
    grad, hess = _g_derivatives(pts[..., 0], pts[..., 1])
    tol = 1e-12
    assert np.all(out.val.lo <= val + tol) and np.all(val - tol <= out.val.hi)
    assert np.all(out.der.lo <= grad + tol) and np.all(grad - tol <= out.der.hi)
    assert np.all(out.hess.lo <= hess + tol) and np.all(hess - tol <= out.hess.hi)
    # and the enclosures shrink onto the point values for tiny boxes
    Zs = jet_variables(lo, lo + 1e-9, np.eye(2), order=2)
    small = _g(Zs[:, 0], Zs[:, 1])
    g0, h0 = _g_derivatives(lo[:, 0], lo[:, 1])
    assert np.allclose(small.der.mid, g0, atol=1e-6) and np.allclose(small.hess.mid, h0, atol=1e-5)


def test_object_array_path_matches_vectorized_path() -> None:
    """Model code calling np.asarray(x) (cstr_rhs) runs on the 0-d-interval object array."""
    rng = np.random.default_rng(5)
    lo = np.column_stack([rng.uniform(0.3, 0.6, 8), rng.uniform(340, 355, 8)])
    hi = lo + np.array([0.01, 0.5])
    ulo = rng.uniform(290, 320, (8, 1))
    X = jet_variables(lo, hi, np.eye(3)[:2])
    U = jet_variables(ulo, ulo + 1.0, np.eye(3)[2:])
    out = cstr_rhs(X, U)  # np.asarray inside: object path
    from robmpc.interval import as_jet

    J = as_jet(out, X, (8, 2))
    pts = _points_in(rng, np.hstack([lo, ulo]), np.hstack([hi, ulo + 1.0]), 200)
    vals = cstr_rhs(pts[..., :2], pts[..., 2:])
    assert np.all(J.val.lo <= vals) and np.all(vals <= J.val.hi)


# ----------------------------------------------------------------------------------------------
# certified bounds of the CSTR discrete map
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cstr_case():
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    p = sysc.params
    xo, xs, uo, us = sysc.x_offset, sysc.x_scale, sysc.u_offset, sysc.u_scale
    a, b, th = p.q / p.V, p.UA / (p.rho * p.cp * p.V), p.theta_nominal

    def f(x, u):  # the scaled CSTR field written without float buffers
        CA = xo[0] + xs[0] * x[..., 0]
        T = xo[1] + xs[1] * x[..., 1]
        Tc = uo[0] + us[0] * u[..., 0]
        g = np.exp(-p.E_R / T) * CA
        d0 = a * (p.CAf - CA) - th[0] * g
        d1 = a * (p.Tf - T) + b * (Tc - T) + th[1] * g
        return np.stack([d0 / xs[0], d1 / xs[1]], axis=-1)

    rng = np.random.default_rng(6)
    X = rng.uniform(REGION[0], REGION[1], (50, 2))
    U = rng.uniform(sysc.u_lb, sysc.u_ub, (50, 1))
    assert np.allclose(f(X, U), sysc.model.f(X, U), rtol=1e-13, atol=1e-12)  # same function
    return sysc, f


def _dense(sysc, m, seed):
    rng = np.random.default_rng(seed)
    X = rng.uniform(REGION[0], REGION[1], (m, 2))
    U = rng.uniform(sysc.u_lb, sysc.u_ub, (m, 1))
    return X, U


def test_cstr_model_runs_on_intervals_and_buffer_code_is_refused(cstr_case) -> None:
    sysc, f = cstr_case
    # the CSTR's own f switches to its buffer-free form on intervals: same certified bound
    direct = lipschitz_constant(
        sysc.model, *REGION, sysc.u_lb, sysc.u_ub, method="interval", subdivisions=4
    )
    given = lipschitz_constant(
        sysc.model,
        *REGION,
        sysc.u_lb,
        sysc.u_ub,
        method="interval",
        subdivisions=4,
        interval_f=f,
    )
    assert direct.certified and direct.value == pytest.approx(given.value, rel=1e-12)

    def buffered(x, u):  # model code that writes into a float buffer cannot be enclosed
        x = np.asarray(x)
        out = np.empty(x.shape, dtype=float)
        np.multiply(x, -1.0, out=out)
        return out

    m = robmpc.NonlinearModel(buffered, 2, 1, 0.1, continuous=True)
    with pytest.raises(IntervalError, match=r"float array.*method='sampled'"):
        lipschitz_constant(m, *REGION, sysc.u_lb, sysc.u_ub, method="interval")


def test_cstr_certified_lipschitz_bounds_sampled_and_dense_jacobians(cstr_case) -> None:
    sysc, f = cstr_case
    sampled = lipschitz_constant(
        sysc.model, *REGION, sysc.u_lb, sysc.u_ub, rng=np.random.default_rng(0)
    )
    assert sampled.is_estimate and not sampled.certified and "estimate" in sampled.method
    X, U = _dense(sysc, 20000, 7)
    A, _ = sysc.model.jacobians(X, U)
    dense = float(np.max(np.linalg.norm(A, 2, axis=(1, 2))))
    values = {}
    for k in (1, 2, 4, 8, 16):
        c = lipschitz_constant(
            sysc.model,
            *REGION,
            sysc.u_lb,
            sysc.u_ub,
            method="interval",
            subdivisions=k,
            interval_f=f,
        )
        assert c.certified and not c.is_estimate and c.method.startswith("certified")
        assert np.isfinite(c.value)
        assert c.value >= sampled.raw_value and c.value >= dense
        assert c.lower_bound is not None and c.lower_bound <= dense + 1e-12
        values[k] = c.value
    ratios = {k: v / sampled.raw_value for k, v in values.items()}
    print("certified / sampled:", ratios)
    assert ratios[1] < 3.0  # not absurd even without subdivision
    assert ratios[16] < 1.1  # and close with 16^3 sub-boxes
    assert values[16] < values[4] < values[1]


def test_cstr_certified_closed_loop_and_P_norm(cstr_case) -> None:
    sysc, f = cstr_case
    K = np.array([[0.5, 1.5]])
    P = np.array([[2.0, 0.3], [0.3, 1.0]])
    c = lipschitz_constant(
        sysc.model,
        *REGION,
        sysc.u_lb,
        sysc.u_ub,
        norm=P,
        K=K,
        method="interval",
        subdivisions=8,
        interval_f=f,
    )
    X, U = _dense(sysc, 5000, 8)
    A, B = sysc.model.jacobians(X, U)
    lam, V = np.linalg.eigh(P)
    S, Si = (V * np.sqrt(lam)) @ V.T, (V / np.sqrt(lam)) @ V.T
    dense = np.max(np.linalg.norm(S @ (A - B @ K) @ Si, 2, axis=(1, 2)))
    assert c.closed_loop and dense <= c.value < 1.5 * dense
    for norm in ("inf", "1"):
        ci = lipschitz_constant(
            sysc.model,
            *REGION,
            sysc.u_lb,
            sysc.u_ub,
            norm=norm,
            method="interval",
            subdivisions=8,
            interval_f=f,
        )
        d = np.max(np.linalg.norm(A, {"inf": np.inf, "1": 1}[norm], axis=(1, 2)))
        assert d <= ci.value < 1.5 * d


def test_cstr_certified_jacobian_box_contains_every_jacobian(cstr_case) -> None:
    sysc, f = cstr_case
    jp = jacobian_polytope(
        sysc.model,
        *REGION,
        sysc.u_lb,
        sysc.u_ub,
        method="interval",
        subdivisions=8,
        interval_f=f,
    )
    assert jp.certified and not jp.is_estimate and jp.kind == "box"
    X, U = _dense(sysc, 20000, 9)
    A, B = sysc.model.jacobians(X, U)
    assert np.all(A >= jp.A_lb) and np.all(A <= jp.A_ub)
    assert np.all(B >= jp.B_lb) and np.all(B <= jp.B_ub)
    assert all(jp.contains(a, b, tol=0.0) for a, b in zip(A[:200], B[:200]))
    # vertices are the corners of that box
    assert np.all(jp.A_vertices.min(axis=0) == jp.A_lb)
    # not absurdly wide: each entry's width within 2x the sampled range's
    span = np.concatenate([A, B], axis=2)
    samp = span.max(axis=0) - span.min(axis=0)
    width = np.concatenate([jp.A_ub - jp.A_lb, jp.B_ub - jp.B_lb], axis=1)
    assert np.all(width <= 2.0 * samp + 1e-12)
    assert jp.method.startswith("certified box")


@pytest.fixture(scope="module")
def cstr_hull(cstr_case):
    sysc, _ = cstr_case
    box = jacobian_polytope(
        sysc.model, *REGION, sysc.u_lb, sysc.u_ub, method="interval", subdivisions=8
    )
    hull = jacobian_polytope(
        sysc.model,
        *REGION,
        sysc.u_lb,
        sysc.u_ub,
        method="interval",
        kind="hull",
        subdivisions=8,
    )
    return box, hull


def _facets(V):
    """Facet inequalities ``N z <= c`` of conv(V), each checked here to be a supporting
    hyperplane through d affinely independent vertices (qhull only proposes them)."""
    from scipy.spatial import ConvexHull

    d = V.shape[1]
    F = ConvexHull(V).equations
    N, c = F[:, :-1], -F[:, -1]
    r = V @ N.T - c  # (n, facets)
    assert np.all(r <= 1e-12)
    for k in range(len(F)):
        P = V[np.abs(r[:, k]) <= 1e-12]
        assert len(P) >= d and np.linalg.matrix_rank(P[1:] - P[0], tol=1e-10) == d - 1
    return np.column_stack([N, c])


def test_cstr_certified_hull_contains_every_jacobian_and_lies_in_the_box(cstr_case, cstr_hull):
    from scipy.optimize import linprog

    sysc, _ = cstr_case
    box, hull = cstr_hull
    assert hull.certified and not hull.is_estimate and hull.kind == "hull"
    assert hull.method.startswith("certified hull") and "verified" in hull.method
    assert 6 < hull.n_vertices <= 1024
    X, U = _dense(sysc, 20000, 21)  # a fresh dense sample of the region
    A, B = sysc.model.jacobians(X, U)
    J = np.concatenate([A, B], axis=2).reshape(len(X), -1)
    V = np.concatenate([hull.A_vertices, hull.B_vertices], axis=2).reshape(hull.n_vertices, -1)
    lo = np.concatenate([hull.A_lb, hull.B_lb], axis=1).ravel()
    hi = np.concatenate([hull.A_ub, hull.B_ub], axis=1).ravel()
    assert np.all(J >= lo) and np.all(J <= hi)
    var = np.flatnonzero(V.max(axis=0) > V.min(axis=0))
    const = np.setdiff1d(np.arange(V.shape[1]), var)
    # constant entries (a few ulps wide enclosures) sit at their midpoint, as in the box
    assert np.allclose(J[:, const], V[0, const], rtol=1e-12, atol=1e-12)
    Vv, Jv = V[:, var], J[:, var]
    # (1) an LP per point: lambda >= 0, sum lambda = 1, Vv^T lambda = J  (feasibility), with a
    # 1e-9 relative slack only for the LP's own rounding; checked on a random subset of 1000
    rng = np.random.default_rng(22)
    A_eq = np.vstack([Vv.T, np.ones((1, len(Vv)))])
    for j in rng.choice(len(Jv), 1000, replace=False):
        b = np.append(Jv[j], 1.0)
        res = linprog(np.zeros(len(Vv)), A_eq=A_eq, b_eq=b, bounds=(0, None), method="highs")
        assert res.status == 0
        assert np.allclose(A_eq @ res.x, b, rtol=0, atol=1e-9 * (1 + np.abs(b).max()))
    # (1') all 20000 points against the inflated hull's facets, computed here independently
    scale = np.abs(Vv).max(axis=0)
    F = _facets(Vv / scale)
    assert len(F) > Vv.shape[1]
    assert np.all((Jv / scale) @ F[:, :-1].T <= F[:, -1] + 1e-12)
    # the margin is real: some facet is near-active (the hull is tight, not a loose box)
    slack = F[:, -1] - (Jv / scale) @ F[:, :-1].T
    assert slack.min() < 0.05 * (F[:, -1] - (Vv / scale).mean(axis=0) @ F[:, :-1].T).max()
    # (2) inside the certified box (up to the 1e-9 inflation about the centroid)
    blo = np.concatenate([box.A_lb, box.B_lb], axis=1).ravel()
    bhi = np.concatenate([box.A_ub, box.B_ub], axis=1).ravel()
    tol = 2e-9 * (bhi - blo) + 1e-15
    assert np.all(V >= blo - tol) and np.all(V <= bhi + tol)
    assert hull.n_vertices > box.n_vertices  # more vertices, ...
    # ... but much smaller: most corners of the box lie outside the hull
    Bv = np.concatenate([box.A_vertices, box.B_vertices], axis=2).reshape(box.n_vertices, -1)
    out = (Bv[:, var] / scale) @ F[:, :-1].T - F[:, -1]
    frac_out = float(np.mean(out.max(axis=1) > 1e-9))
    from scipy.spatial import ConvexHull

    vol = ConvexHull(Vv / scale).volume / np.prod((bhi - blo)[var] / scale)
    print(f"box corners outside the hull: {frac_out:.2f}; hull/box volume: {vol:.3g}")
    assert frac_out > 0.5 and vol < 0.2


def test_cstr_certified_hull_admits_a_contraction_metric(cstr_case, cstr_hull) -> None:
    from robmpc.exceptions import TighteningError
    from robmpc.tubes import contraction_metric

    sysc, _ = cstr_case
    box, hull = cstr_hull
    with pytest.raises(TighteningError, match="no contraction metric"):
        contraction_metric(box.A_vertices, box.B_vertices)
    m = contraction_metric(hull.A_vertices, hull.B_vertices)
    P, K, rho = np.asarray(m.P), np.asarray(m.K), float(m.rate)
    # the sampled hull (an estimate) gives rho ~ 0.62; the certified hull's rate is larger
    print("certified hull:", hull.n_vertices, "vertices, rho =", rho)
    assert 0.624 < rho < 0.99
    # the LMI at every vertex, checked with numpy eigenvalues:
    # [[rho^2 E, (A E + B Y)^T], [A E + B Y, E]] >= 0, E = P^-1, Y = -K E
    E = np.linalg.inv(P)
    Y = -K @ E
    for Av, Bv in zip(hull.A_vertices, hull.B_vertices):
        M = Av @ E + Bv @ Y
        S = np.block([[rho**2 * E, M.T], [M, E]])
        assert np.linalg.eigvalsh(0.5 * (S + S.T))[0] >= -1e-7 * np.linalg.eigvalsh(E)[-1]
    # hence contraction at the exact Jacobians of a dense sample of the region
    X, U = _dense(sysc, 20000, 23)
    Aj, Bj = sysc.model.jacobians(X, U)
    lam, V = np.linalg.eigh(P)
    Ph, Pmh = (V * np.sqrt(lam)) @ V.T, (V / np.sqrt(lam)) @ V.T
    rates = np.linalg.norm(Ph @ (Aj - Bj @ K) @ Pmh, 2, axis=(1, 2))
    assert np.all(rates <= rho + 1e-6)


def test_certified_hull_max_vertices_and_affine_model() -> None:
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    with pytest.raises(robmpc.exceptions.ValidationError, match="fewer subdivisions"):
        jacobian_polytope(
            sysc.model,
            *REGION,
            sysc.u_lb,
            sysc.u_ub,
            method="interval",
            kind="hull",
            subdivisions=4,
            max_vertices=20,
        )
    # an affine model: one point (every entry constant)
    rng = np.random.default_rng(24)
    A, B = rng.normal(size=(2, 2)), rng.normal(size=(2, 1))
    m = robmpc.LinearModel(A, B)
    jp = jacobian_polytope(m, [-1, -1], [1, 1], [-1], [1], method="interval", kind="hull")
    assert jp.certified and jp.n_vertices == 1
    assert np.allclose(jp.A_vertices[0], A) and np.allclose(jp.B_vertices[0], B)


def test_cstr_certified_hessian_bound_dominates_finite_differences(cstr_case) -> None:
    sysc, f = cstr_case
    hb = linearization_error_bound(
        sysc.model,
        *REGION,
        sysc.u_lb,
        sysc.u_ub,
        method="interval",
        subdivisions=4,
        interval_f=f,
    )
    assert hb.certified and not hb.is_estimate and np.all(np.isfinite(hb.H))
    rng = np.random.default_rng(10)
    lo = np.concatenate([REGION[0], sysc.u_lb])
    hi = np.concatenate([REGION[1], sysc.u_ub])
    h = 1e-3
    Z = rng.uniform(lo + h, hi - h, (3000, 3))
    D = rng.normal(size=(3000, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)

    def F(Zs):
        return sysc.model.step(Zs[:, :2], Zs[:, 2:])

    sd = (F(Z + h * D) - 2 * F(Z) + F(Z - h * D)) / h**2  # ~ d^T Hess F_i d
    assert np.all(np.abs(sd) <= hb.H * (1 + 1e-3) + 1e-6)
    # the remainder bound itself: |F(xi) - F(xb) - J(xb)(xi - xb)| <= H/2 |xi - xb|^2
    Zb = rng.uniform(lo, hi, (3000, 3))
    Zq = rng.uniform(lo, hi, (3000, 3))
    A, B = sysc.model.jacobians(Zb[:, :2], Zb[:, 2:])
    J = np.concatenate([A, B], axis=2)
    r = F(Zq) - F(Zb) - np.einsum("kij,kj->ki", J, Zq - Zb)
    d2 = np.sum((Zq - Zb) ** 2, axis=1)
    assert np.all(np.abs(r) <= 0.5 * hb.H * d2[:, None] + 1e-12)
    assert np.all(np.linalg.norm(r, axis=1) <= 0.5 * hb.L_J * d2 + 1e-12)
    sampled = linearization_error_bound(
        sysc.model, *REGION, sysc.u_lb, sysc.u_ub, rng=np.random.default_rng(0)
    )
    assert np.all(hb.H >= sampled.H) and np.all(hb.H < 5 * sampled.H)


def test_linear_model_certified_constant_equals_exact_norm() -> None:
    rng = np.random.default_rng(11)
    A = rng.normal(size=(3, 3))
    B = rng.normal(size=(3, 2))
    K = rng.normal(size=(2, 3))
    m = robmpc.LinearModel(A, B)
    box = (-np.ones(3), np.ones(3), -np.ones(2), np.ones(2))
    c = lipschitz_constant(m, *box, method="interval", subdivisions=2)
    assert c.certified
    assert np.linalg.norm(A, 2) <= c.value <= np.linalg.norm(A, 2) * (1 + 1e-9)
    ck = lipschitz_constant(m, *box, K=K, norm="inf", method="interval", subdivisions=1)
    exact = np.max(np.sum(np.abs(A - B @ K), axis=1))
    assert exact <= ck.value <= exact * (1 + 1e-9)
    hb = linearization_error_bound(m, *box, method="interval", subdivisions=1)
    assert np.all(hb.H <= 1e-300)  # affine map: zero Hessian (up to the denormal widening)


def test_interval_errors_name_the_way_out() -> None:
    def f_branch(x, u):
        return np.stack([x[..., 0] if x[..., 0] > 0 else -x[..., 0], u[..., 0]], axis=-1)

    def f_max(x, u):
        return np.stack([np.maximum(x[..., 0], 0.0), u[..., 0] + x[..., 1]], axis=-1)

    for fn in (f_branch, f_max):
        m = robmpc.NonlinearModel(fn, 2, 1, vectorized=fn is f_max)
        with pytest.raises(IntervalError, match="method='sampled'"):
            lipschitz_constant(m, [-1, -1], [1, 1], [-1], [1], method="interval")
    m = robmpc.LinearModel(np.eye(2), np.ones((2, 1)))
    with pytest.raises(OptionError, match="method"):
        lipschitz_constant(m, [-1, -1], [1, 1], [-1], [1], method="exact")
    with pytest.raises(robmpc.exceptions.ValidationError, match="subdivisions"):
        lipschitz_constant(m, [-1, -1], [1, 1], [-1], [1], method="interval", subdivisions=0)


def test_discrete_map_jet_matches_model_step_and_jacobians(cstr_case) -> None:
    """The jet of the RK4 map is built as the model builds it (substeps included)."""
    _, f = cstr_case
    sysc = cstr(dt=0.1, substeps=3, T_bounds=(300.0, 351.0))
    X, U = _dense(sysc, 30, 13)
    J = discrete_map_jet(
        sysc.model, X, X, U, U, x_seed=np.eye(3)[:2], u_seed=np.eye(3)[2:], interval_f=f
    )
    F = sysc.model.step(X, U)
    A, B = sysc.model.jacobians(X, U)
    assert np.all(J.val.lo <= F + 1e-12) and np.all(F - 1e-12 <= J.val.hi)
    assert np.allclose(J.val.mid, F, rtol=1e-12, atol=1e-12)
    assert np.allclose(J.der.mid, np.concatenate([A, B], axis=2), rtol=1e-9, atol=1e-10)
    assert np.all(J.der.width < 1e-9)


def test_lipschitz_tube_mpc_accepts_a_certified_constant(cstr_case) -> None:
    from robmpc.controllers.nonlinear import LipschitzTubeMPC, NonlinearOCP

    _, f = cstr_case
    sysw = cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=1e-4)
    ocp = NonlinearOCP(
        sysw.model,
        3,
        robmpc.QuadraticCost(sysw.Q, sysw.R),
        state_set=sysw.state_set(),
        input_set=sysw.input_set(),
        state_reference=sysw.x_ref,
        input_reference=sysw.u_ref,
    )
    c = lipschitz_constant(
        sysw.model,
        *REGION,
        sysw.u_lb,
        sysw.u_ub,
        method="interval",
        subdivisions=16,
        interval_f=f,
    )
    ctrl = LipschitzTubeMPC(ocp, sysw.disturbance_set(), L=c, region=REGION)
    assert ctrl.L == c.value and ctrl.lipschitz is c
    assert ctrl.lipschitz_method.startswith("certified")
    step = ctrl.step(sysw.to_scaled_state((0.47, 347.0)))
    assert step.success
