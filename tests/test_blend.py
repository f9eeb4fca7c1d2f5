"""Corner blends of a polyline (planning/blend.py): the geometry toppra times, checked
against the polyline itself and finite differences on random polylines."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from flexdrake.planning.blend import BlendedPolyline, tighten_corners


def _random_polyline(rng, k=6, n=5):
    return np.cumsum(rng.normal(0.0, 0.5, (k, n)), axis=0)


def _distance_to_polyline(W, P):
    """(m,) the distance of each point of P (m, n) to the polyline W (k, n)."""
    best = np.full(len(P), np.inf)
    for a, b in itertools.pairwise(W):
        ab = b - a
        t = np.clip(((P - a) @ ab) / max(ab @ ab, 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(P - (a + t[:, None] * ab), axis=1))
    return best


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("frac", [0.1, 0.25, 0.5])
def test_a_blend_keeps_the_ends_the_box_and_stays_near_the_legs(seed, frac):
    rng = np.random.default_rng(seed)
    W = _random_polyline(rng)
    p = BlendedPolyline(W, frac)
    lo, hi = p.path_interval
    s = np.linspace(lo, hi, 4001)
    Q = p(s)
    assert np.allclose(Q[0], W[0], atol=1e-12) and np.allclose(Q[-1], W[-1], atol=1e-12)
    assert (Q >= W.min(axis=0) - 1e-12).all() and (Q <= W.max(axis=0) + 1e-12).all()
    # a blend of half-width d rounds its corner within d of the polyline (the curve lies in
    # the triangle of the corner and its two ends, which lie on the legs)
    L = np.linalg.norm(np.diff(W, axis=0), axis=1)
    assert _distance_to_polyline(W, Q).max() <= frac * L.max() + 1e-12
    # the parameter is arc length on the legs: the length is the legs' less what the blends cut
    assert hi - lo <= L.sum() + 1e-9


@pytest.mark.parametrize("seed", range(8))
def test_a_blend_is_tangent_continuous_at_unit_speed_and_its_derivatives_are_right(seed):
    rng = np.random.default_rng(100 + seed)
    W = _random_polyline(rng)
    p = BlendedPolyline(W, 0.3)
    lo, hi = p.path_interval
    s = np.linspace(lo, hi, 20001)[1:-1]
    d1, d2 = p(s, 1), p(s, 2)
    # unit speed on the legs and at every junction, so the timed velocity has no jump
    speed = np.linalg.norm(d1, axis=1)
    assert speed.max() <= 1.0 + 1e-9
    ends = p._ends[1:-1]
    for e in ends:
        a, b = p(np.array([e - 1e-9]), 1)[0], p(np.array([e + 1e-9]), 1)[0]
        assert np.allclose(a, b, atol=1e-6)
        assert np.linalg.norm(a) == pytest.approx(1.0, abs=1e-6)
    # derivatives against central differences (inside the pieces, away from the junctions)
    h = 1e-6
    away = np.min(np.abs(s[:, None] - p._ends[None, :]), axis=1) > 10 * h
    fd1 = (p(s[away] + h) - p(s[away] - h)) / (2 * h)
    fd2 = (p(s[away] + h, 1) - p(s[away] - h, 1)) / (2 * h)
    assert np.allclose(fd1, d1[away], atol=1e-6)
    assert np.allclose(fd2, d2[away], atol=1e-4 * (1 + np.abs(d2[away]).max()))


def test_no_blend_is_the_polyline_itself():
    rng = np.random.default_rng(7)
    W = _random_polyline(rng)
    p = BlendedPolyline(W, 0.0)
    lo, hi = p.path_interval
    L = np.linalg.norm(np.diff(W, axis=0), axis=1)
    assert hi - lo == pytest.approx(L.sum(), rel=1e-12)
    Q = p(np.linspace(lo, hi, 3001))
    assert _distance_to_polyline(W, Q).max() < 1e-9
    # the corners are on the path, at their arc lengths
    at = np.concatenate([[0.0], np.cumsum(L)])
    assert np.allclose(p(at), W, atol=1e-9)


def test_tightened_corners_lie_on_the_legs():
    rng = np.random.default_rng(3)
    W = _random_polyline(rng, k=4)
    T = tighten_corners(W, 0.15)
    assert len(T) == len(W) + 2 * (len(W) - 2)
    assert _distance_to_polyline(W, T).max() < 1e-12
