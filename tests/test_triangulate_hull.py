"""The fans' visible neighbours (flexdrake.environment.fan_kernels.hull_rows) against an
independent computation: the neighbours of the centre in scipy's 2D Delaunay triangulation of
the centre and its candidates, on random rings (centre inside them, and beside them: a gap of
at least pi)."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

from flexdrake.environment.fan_kernels import hull_rows


def _visible(points: np.ndarray) -> list[set[int]]:
    """Rows (c, m, 2) of candidates around a centre at the origin: the visible ones by the
    fans' rule (angle sort, inversion, hull)."""
    x, y = points[..., 0].astype(np.float32), points[..., 1].astype(np.float32)
    order = np.argsort(np.arctan2(y, x), axis=1)
    x, y = np.take_along_axis(x, order, 1), np.take_along_axis(y, order, 1)
    r2 = x * x + y * y
    alive = np.ones(x.shape, dtype=bool)
    pos, count = hull_rows(x / r2, y / r2, alive)
    return [set(order[r, pos[r, : count[r]]].tolist()) for r in range(len(points))]


def _delaunay(points: np.ndarray) -> list[set[int]]:
    out = []
    for row in points:
        tri = Delaunay(np.vstack([[0.0, 0.0], row]))
        indptr, nbr = tri.vertex_neighbor_vertices
        out.append({int(j) - 1 for j in nbr[indptr[0] : indptr[1]]})
    return out


@pytest.mark.parametrize("m", [5, 12, 24])
@pytest.mark.parametrize("spread", [2 * np.pi, 0.8 * np.pi])
def test_visible_neighbours_are_the_delaunay_neighbours(m, spread):
    rng = np.random.default_rng(m)
    c = 300
    ang = rng.uniform(0.0, spread, (c, m)) + rng.uniform(0, 2 * np.pi, (c, 1))
    rad = rng.uniform(0.2, 1.0, (c, m)) ** 0.5
    points = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=2)
    got, want = _visible(points), _delaunay(points)
    assert got == want
    # Rotating and scaling the ring changes nothing (the rule is about shape only).
    rot = np.array([[np.cos(1.1), -np.sin(1.1)], [np.sin(1.1), np.cos(1.1)]])
    assert _visible(3.0 * points @ rot.T) == got


def test_rows_with_invalid_candidates_sorted_anywhere():
    """Candidates not alive (masked out) are ignored wherever they sit in the row."""
    rng = np.random.default_rng(5)
    c, m = 200, 12
    ang = rng.uniform(0, 2 * np.pi, (c, m))
    rad = rng.uniform(0.2, 1.0, (c, m))
    x, y = (rad * np.cos(ang)).astype(np.float32), (rad * np.sin(ang)).astype(np.float32)
    order = np.argsort(np.arctan2(y, x), axis=1)
    x, y = np.take_along_axis(x, order, 1), np.take_along_axis(y, order, 1)
    alive = rng.random((c, m)) < 0.7
    r2 = x * x + y * y
    pos, count = hull_rows(x / r2, y / r2, alive)
    for r in range(c):
        cols = np.flatnonzero(alive[r])
        pts = np.c_[x[r, cols], y[r, cols]].astype(float)
        if len(cols) < 3:
            continue
        tri = Delaunay(np.vstack([[0.0, 0.0], pts]))
        indptr, nbr = tri.vertex_neighbor_vertices
        want = {int(cols[j - 1]) for j in nbr[indptr[0] : indptr[1]]}
        assert set(pos[r, : count[r]].tolist()) == want
