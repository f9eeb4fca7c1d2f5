"""NurbsCurve against independent evaluations: Drake's BsplineBasis / BsplineTrajectory on the
homogeneous control points, and a textbook de Boor written here."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson, quad

from flexdrake.errors import InputError
from flexdrake.nurbs import NurbsCurve, clamped_uniform_knots


def random_curve(rng, degree, clamped=True, repeats=True):
    n = degree + 1 + int(rng.integers(0, 6))
    P = rng.normal(size=(n, 3))
    w = rng.uniform(0.2, 5.0, n)
    n_inner = n - degree - 1
    inner = np.sort(rng.uniform(0.0, 1.0, n_inner))
    if repeats and n_inner >= 2 and degree >= 2:
        inner[1] = inner[0]  # a double interior knot (allowed up to the degree)
        inner.sort()
    if clamped:
        a, b = sorted(rng.uniform(-2.0, 2.0, 2))
        b += 0.5
        U = np.concatenate([np.full(degree + 1, a), a + (b - a) * inner, np.full(degree + 1, b)])
    else:
        U = np.sort(rng.uniform(-1.0, 2.0, n + degree + 1))
    return NurbsCurve(P, weights=w, degree=degree, knots=U), P, w, U


def params_in(curve, rng, m=60):
    a, b = curve.domain
    return np.concatenate([rng.uniform(a, b, m), [a, b], np.clip(curve.knots, a, b)])


def de_boor(U, p, C, x):
    """Textbook de Boor (one parameter, homogeneous control points C (n, 4))."""
    n = C.shape[0]
    k = int(np.searchsorted(U, x, side="right") - 1)
    k = min(max(k, p), n - 1)
    while U[k + 1] <= U[k]:
        k -= 1
    d = [C[j + k - p].copy() for j in range(p + 1)]
    for r in range(1, p + 1):
        for j in range(p, r - 1, -1):
            alpha = (x - U[j + k - p]) / (U[j + 1 + k - r] - U[j + k - p])
            d[j] = (1.0 - alpha) * d[j - 1] + alpha * d[j]
    return d[p]


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_evaluate_matches_drake_homogeneous_bspline(degree):
    from pydrake.math import BsplineBasis

    rng = np.random.default_rng(100 + degree)
    for _ in range(8):
        curve, P, w, U = random_curve(rng, degree)
        basis = BsplineBasis(degree + 1, U.tolist())
        Pw = [np.array([*(w[i] * P[i]), w[i]]) for i in range(len(w))]
        u = params_in(curve, rng)
        got = curve.evaluate(u)
        assert got.shape == (u.shape[0], 3)
        for k, uk in enumerate(u):
            h = basis.EvaluateCurve(Pw, uk)
            np.testing.assert_allclose(got[k], h[:3] / h[3], rtol=0, atol=1e-12)


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_evaluate_matches_textbook_de_boor_unclamped(degree):
    rng = np.random.default_rng(200 + degree)
    for _ in range(8):
        curve, P, w, U = random_curve(rng, degree, clamped=False)
        C = np.hstack([P * w[:, None], w[:, None]])
        u = params_in(curve, rng)
        got = curve.evaluate(u)
        for k, uk in enumerate(u):
            h = de_boor(U, degree, C, uk)
            np.testing.assert_allclose(got[k], h[:3] / h[3], rtol=0, atol=1e-12)


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5])
def test_derivatives_match_drake_quotient_rule(degree):
    from pydrake.math import BsplineBasis
    from pydrake.trajectories import BsplineTrajectory

    rng = np.random.default_rng(300 + degree)
    for _ in range(5):
        curve, P, w, U = random_curve(rng, degree, repeats=False)
        basis = BsplineBasis(degree + 1, U.tolist())
        Pw = [np.array([[*(w[i] * P[i]), w[i]]]).T for i in range(len(w))]
        traj = BsplineTrajectory(basis, Pw)
        a, b = curve.domain
        u = rng.uniform(a, b, 30)
        d1 = curve.derivative(u, 1)
        d2 = curve.derivative(u, 2)
        np.testing.assert_allclose(curve.derivative(u, 0), curve.evaluate(u), atol=1e-13)
        for k, uk in enumerate(u):
            H0 = traj.value(uk).ravel()
            H1 = traj.EvalDerivative(uk, 1).ravel()
            H2 = traj.EvalDerivative(uk, 2).ravel() if degree >= 2 else np.zeros(4)
            c0 = H0[:3] / H0[3]
            c1 = (H1[:3] - H1[3] * c0) / H0[3]
            c2 = (H2[:3] - 2.0 * H1[3] * c1 - H2[3] * c0) / H0[3]
            scale1 = 1.0 + np.abs(c1).max()
            scale2 = 1.0 + np.abs(c2).max()
            np.testing.assert_allclose(d1[k], c1, rtol=0, atol=1e-10 * scale1)
            np.testing.assert_allclose(d2[k], c2, rtol=0, atol=1e-9 * scale2)
        # Beyond the degree, every derivative of a non-rational curve vanishes.
        plain = NurbsCurve(P, degree=degree, knots=U)
        assert np.all(plain.derivative(u, degree + 1) == 0.0)


def test_quarter_circle_is_exact():
    c = NurbsCurve([[1, 0, 0], [1, 1, 0], [0, 1, 0]], weights=[1, np.sqrt(0.5), 1], degree=2)
    u = np.linspace(0.0, 1.0, 101)
    p = c.evaluate(u)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1.0, atol=1e-15)
    assert c.length() == pytest.approx(np.pi / 2, abs=1e-14)
    s = np.linspace(0.0, np.pi / 2, 37)
    q = c.point_at_length(s)
    np.testing.assert_allclose(np.arctan2(q[:, 1], q[:, 0]), s, atol=1e-12)
    # Tangent is perpendicular to the radius.
    d = c.derivative(u)
    np.testing.assert_allclose(np.einsum("ij,ij->i", p, d), 0.0, atol=1e-14)


def test_point_at_length_better_than_0p1_mm_on_a_2_m_curve():
    rng = np.random.default_rng(7)
    for degree in (2, 3, 5):
        curve, P, w, U = random_curve(rng, degree, repeats=False)
        curve = NurbsCurve(P * (2.0 / curve.length()), weights=w, degree=degree, knots=U)
        L = curve.length()
        a, b = curve.domain

        def speed(x, curve=curve):
            return float(np.linalg.norm(curve.derivative(np.array([x]))[0]))

        L_quad = quad(speed, a, b, points=np.unique(U[degree : len(w) + 1]), limit=500)[0]
        assert L == pytest.approx(L_quad, rel=1e-9)
        assert L == pytest.approx(2.0, rel=1e-9)
        # Independent inverse: Simpson on a fine grid, then interpolation in u.
        ug, sg = [np.array([a])], [np.array([0.0])]
        breaks = np.unique(U[degree : len(w) + 1])
        for lo, hi in itertools.pairwise(breaks):  # Simpson inside each span
            x = np.linspace(lo, hi, 40_001)
            cs = cumulative_simpson(np.linalg.norm(curve.derivative(x), axis=1), x=x, initial=0)
            ug.append(x[1:])
            sg.append(sg[-1][-1] + cs[1:])
        ug, sg = np.concatenate(ug), np.concatenate(sg)
        s_test = rng.uniform(0.0, L, 200)
        p_ref = curve.evaluate(np.interp(s_test, sg, ug))
        err = np.linalg.norm(curve.point_at_length(s_test) - p_ref, axis=1)
        assert err.max() < 1e-4  # the requirement: 0.1 mm on 2 m
        assert err.max() < 1e-7  # in fact far better
        s = np.linspace(0.0, L, 50)
        np.testing.assert_allclose(curve.length_at(curve.u_at_length(s)), s, atol=1e-10)
        np.testing.assert_allclose(
            curve.point_at_length(np.array([0.0, L])), curve.evaluate(np.array([a, b])), atol=1e-12
        )


def test_vectorized_speed():
    rng = np.random.default_rng(3)
    curve, *_ = random_curve(rng, 3)
    a, b = curve.domain
    u = rng.uniform(a, b, 100_000)
    # Against a peer in the same process, not a wall-clock figure (a loaded 2-core machine
    # is several times slower): scipy's compiled de Boor on the homogeneous control points,
    # runs interleaved so that both see the same load, the best of 15 each. Measured, ours
    # takes 0.4-1.1 times as long as scipy's (load 14-33); a loop over the points in Python would
    # take about 1,700 times as long. 10 x leaves room for the load changing between runs.
    from scipy.interpolate import BSpline

    _, P, w, U = random_curve(np.random.default_rng(3), 3)
    peer = BSpline(U, np.column_stack([P * w[:, None], w]), 3)
    curve.evaluate(u[:5])
    times, peer_times = [], []
    for _ in range(15):
        t0 = time.perf_counter()
        p = curve.evaluate(u)
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        h = peer(u)
        q = h[:, :3] / h[:, 3:]
        peer_times.append(time.perf_counter() - t0)
    assert p.shape == (100_000, 3)
    np.testing.assert_allclose(p, q, atol=1e-9)  # the same curve
    assert min(times) < 10 * min(peer_times)


def test_defaults_are_clamped_uniform_and_unit_weights():
    P = np.random.default_rng(1).normal(size=(6, 3))
    c = NurbsCurve(P)
    np.testing.assert_array_equal(c.knots, [0, 0, 0, 0, 1 / 3, 2 / 3, 1, 1, 1, 1])
    np.testing.assert_array_equal(c.weights, np.ones(6))
    np.testing.assert_allclose(c.evaluate(np.array([0.0, 1.0])), P[[0, -1]], atol=1e-15)
    np.testing.assert_allclose(clamped_uniform_knots(4, 3), [0, 0, 0, 0, 1, 1, 1, 1])


def test_fit_recovers_a_cubic_bspline():
    rng = np.random.default_rng(11)
    P = rng.normal(size=(5, 3))
    truth = NurbsCurve(P)
    t = np.linspace(0.0, 1.0, 40)
    X = truth.evaluate(t)
    fit = NurbsCurve.fit(X, 5, params=t)
    np.testing.assert_allclose(fit.control_points, P, atol=1e-10)
    tangent = P[1] - P[0]
    fit_t = NurbsCurve.fit(X, 5, params=t, start_tangent=tangent)
    np.testing.assert_allclose(fit_t.control_points, P, atol=1e-10)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"control_points": np.zeros((4, 2))}, "control_points"),
        ({"control_points": np.zeros((4, 3)), "knots": np.linspace(0, 1, 7)}, "knots"),
        ({"control_points": np.zeros((4, 3)), "weights": [1, 1, 0, 1]}, "weights"),
        ({"control_points": np.zeros((4, 3)), "weights": [1, 1, -2, 1]}, "weights"),
        ({"control_points": np.zeros((4, 3)), "weights": [1, 1, 1]}, "weights"),
        ({"control_points": np.zeros((4, 3)), "degree": 4}, "degree"),
        ({"control_points": np.zeros((4, 3)), "degree": 0}, "degree"),
        ({"control_points": np.zeros((4, 3)), "knots": [0, 0, 0, 0, 1, 1, 0.5, 1]}, "knots"),
        ({"control_points": np.zeros((8, 3)), "knots": [0] * 4 + [0.5] * 4 + [1] * 4}, "knots"),
    ],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(InputError, match=field):
        NurbsCurve(**kwargs)


def test_bad_parameters_are_rejected():
    c = NurbsCurve(np.eye(3), degree=2)
    with pytest.raises(InputError, match="domain"):
        c.evaluate(np.array([1.5]))
    with pytest.raises(InputError, match="order"):
        c.derivative(np.array([0.5]), order=-1)
