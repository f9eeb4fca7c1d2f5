"""The compiled fans (flexdrake.environment.fan_kernels) against the numpy chunk they
replace, kept here as the reference (``fans_numpy``, ``_hull_ring``: the code of main at
6a8cf4b): the same rings and the same fan triangles in the same order, bit for bit, on random
rings (gaps of pi and more, collinear and repeated candidates, rows of fewer than 3), on a
noisy box and sphere, and on an exact grid where many candidates share one angle (the rows
that take numpy's sort order)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from flexdrake.environment import MeshConfig
from flexdrake.environment import fan_kernels as K
from flexdrake.environment import triangulate as T

# ---- the numpy reference (main 6a8cf4b, flexdrake/environment/triangulate.py) ----


def _cross2(ax, ay, bx, by):
    return ax * by - ay * bx


def _compact(keep: np.ndarray, *arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The entries of each (c, m) array where ``keep`` (c, m) is True, moved to the front of
    their row in order (the rest zero), and the count per row (c,)."""
    count = keep.sum(axis=1)
    front = np.arange(keep.shape[1]) < count[:, None]
    out = []
    for a in arrays:
        b = np.zeros_like(a)
        b[front] = a[keep]
        out.append(b)
    return (*out, count)


def _ring_next(a: np.ndarray, count: np.ndarray) -> np.ndarray:
    """For a compact ring (c, m) (the first ``count`` entries of each row), each entry's
    successor (circular); entries past the count are entries of the row (not meaningful)."""
    nxt = np.empty_like(a)
    nxt[:, :-1] = a[:, 1:]
    nxt[:, -1] = a[:, -1]
    nxt[np.arange(len(a)), np.maximum(count - 1, 0)] = a[:, 0]
    return nxt


def _ring_prev(a: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Like :func:`_ring_next`, each entry's predecessor."""
    prv = np.empty_like(a)
    prv[:, 1:] = a[:, :-1]
    prv[:, 0] = a[np.arange(len(a)), np.maximum(count - 1, 0)]
    return prv


def _hull_ring(ix, iy, alive) -> tuple[np.ndarray, np.ndarray]:
    """The candidates of the inverted, angle-sorted ring (c, m) that are vertices of its hull
    (together with the centre when the ring has a gap >= pi): (pos (c, m) int16, the
    columns of the hull vertices in ring order, the first ``count`` of each row valid;
    count (c,)).

    A vertex is reflex when it lies in the triangle (centre, previous, next); such a vertex is
    never a hull vertex, so all reflex vertices of a round can be dropped together. The ring
    is kept compact (the alive candidates at the front of their row, so a neighbour is the
    next column over), and rows that had no reflex vertex in a round are done and leave the
    working set."""
    c, m = alive.shape
    cols = np.broadcast_to(np.arange(m, dtype=np.int16), (c, m))
    k = alive.sum(axis=1)
    if np.array_equal(alive, cols < k[:, None]):
        x, y, p = ix, iy, cols  # already compact (the usual case: invalid ones sort last)
    else:
        x, y, p, k = _compact(alive, ix, iy, cols)
    pos, count = np.zeros((c, m), dtype=np.int16), np.zeros(c, dtype=np.int64)
    ids = np.arange(c)
    for _ in range(m):
        if len(ids) == 0:
            break
        valid = np.arange(m) < k[:, None]
        ax, ay = _ring_prev(x, k), _ring_prev(y, k)
        bx, by = _ring_next(x, k), _ring_next(y, k)
        span = _cross2(ax, ay, bx, by)  # > 0: a -> b turns by less than pi
        ex, ey = bx - ax, by - ay
        side_v = _cross2(ex, ey, x - ax, y - ay)
        side_o = _cross2(ex, ey, -ax, -ay)
        reflex = valid & (span > 0) & (side_v * side_o >= 0) & (k[:, None] >= 3)
        hit = reflex.any(axis=1)
        done = ~hit
        pos[ids[done]], count[ids[done]] = p[done], k[done]
        ids = ids[hit]
        keep = (valid & ~reflex)[hit]
        x, y, p, k = _compact(keep, x[hit], y[hit], p[hit])
    pos[ids], count[ids] = p, k
    return pos, count


def fans_numpy(points, normals, idx, dist, valid, cfg, centres=None, n_first=T.FIRST_CANDIDATES):
    """The fan triangles (f, 3) int64 proposed by every valid point (or by ``centres``),
    counter-clockwise about the centre's normal, every edge within the centre's radius.

    Parameters
    ----------
    points, normals : (n, 3) float (metres; unit)
    idx, dist : (n, m) neighbour indices and distances (metres), sorted by distance
    valid : (n,) bool, points that take part (outliers excluded)
    cfg : MeshConfig
    """
    m = min(cfg.fan_candidates, idx.shape[1])
    cos_s = np.cos(np.radians(cfg.theta_s_max_deg))
    centres_all = np.flatnonzero(valid) if centres is None else np.asarray(centres)
    # Contiguous float32 columns (relative to the centre of the cloud) make the gathers fast.
    origin = points.mean(axis=0)
    pc = [np.ascontiguousarray(points[:, a] - origin[a], dtype=np.float32) for a in range(3)]
    nc = [np.ascontiguousarray(normals[:, a], dtype=np.float32) for a in range(3)]

    def chunk(ci, m=m, check=False):
        c = len(ci)
        nb = idx[ci, :m].astype(np.int64)
        d = dist[ci, :m]
        k6 = min(5, m - 1)
        spacing = d[:, k6]
        radius = cfg.mu * spacing
        n = normals[ci]
        ok = valid[nb] & (d <= radius[:, None]) & (d > 0) & np.isfinite(d)
        agree = sum(nc[a][nb] * nc[a][ci][:, None] for a in range(3))
        ok &= agree >= cos_s
        u, v = T._tangent_frames(n)
        u, v = u.astype(np.float32), v.astype(np.float32)
        x = np.zeros(nb.shape, dtype=np.float32)
        y = np.zeros(nb.shape, dtype=np.float32)
        rel = []
        for a in range(3):
            rel.append(pc[a][nb] - pc[a][ci][:, None])
            x += rel[a] * u[:, a : a + 1]
            y += rel[a] * v[:, a : a + 1]
        r2 = x * x + y * y
        ok &= r2 > 0
        ang = np.where(ok, np.arctan2(y, x), np.inf)
        order = np.argsort(ang, axis=1)
        x = np.take_along_axis(x, order, axis=1)
        y = np.take_along_axis(y, order, axis=1)
        alive = np.take_along_axis(ok, order, axis=1)
        r2 = np.where(alive, x * x + y * y, 1.0)
        # Inverted candidates: hull vertices are the Delaunay (visible) neighbours of p.
        ix, iy = x / r2, y / r2
        # The ring of visible neighbours: columns pos (angle-sorted), count per row.
        pos, count = _hull_ring(ix, iy, alive)
        pos_next = _ring_next(pos, count)
        in_ring = np.arange(m) < count[:, None]
        pair = in_ring & (pos_next != pos) & (count[:, None] >= 2)
        ax, ay = np.take_along_axis(x, pos, axis=1), np.take_along_axis(y, pos, axis=1)
        bx, by = np.take_along_axis(x, pos_next, axis=1), np.take_along_axis(y, pos_next, axis=1)
        pair &= _cross2(ax, ay, bx, by) > 0
        r_i, j_i = np.nonzero(pair)
        k_a, k_b = pos[r_i, j_i], pos_next[r_i, j_i]
        col_a = order[r_i, k_a]
        col_b = order[r_i, k_b]
        # The edges to the centre are candidates (shorter than the radius); the third edge:
        fa, fb = r_i * m + col_a, r_i * m + col_b
        l12 = sum((q.ravel()[fb] - q.ravel()[fa]) ** 2 for q in rel)
        rad = radius[r_i]
        good = (l12 <= rad * rad) & (l12 > 0)
        tri = np.stack([ci[r_i], nb[r_i, col_a], nb[r_i, col_b]], axis=1)[good]
        if not check:
            return tri, None
        # Is the fan from the nearest m candidates the fan from all of them? Only when p is
        # inside its ring (every gap < pi: a bounded Voronoi cell) and every further
        # candidate q lies outside the circumcircles of the fan triangles, which all pass
        # through p: |q| > 2 R_max (then q's bisector misses every vertex of p's cell).
        n_pair = pair.sum(axis=1)
        closed = (count >= 3) & (n_pair == count)
        axr, ayr, bxr, byr = x[r_i, k_a], y[r_i, k_a], x[r_i, k_b], y[r_i, k_b]
        la = np.sqrt(axr * axr + ayr * ayr)
        lb = np.sqrt(bxr * bxr + byr * byr)
        lab = np.sqrt((bxr - axr) ** 2 + (byr - ayr) ** 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            circ = la * lb * lab / (2.0 * np.abs(_cross2(axr, ayr, bxr, byr)))
        r_max = np.zeros(c, dtype=np.float32)
        np.maximum.at(r_max, r_i, np.where(np.isfinite(circ), circ, np.inf).astype(np.float32))
        rest = idx[ci, m:m_full].astype(np.int64)
        d_rest = dist[ci, m:m_full]
        near = d_rest <= radius[:, None]
        xr = np.zeros(rest.shape, dtype=np.float32)
        yr = np.zeros(rest.shape, dtype=np.float32)
        for a in range(3):
            q = pc[a][rest] - pc[a][ci][:, None]
            xr += q * u[:, a : a + 1]
            yr += q * v[:, a : a + 1]
        r_rest = np.where(near, np.sqrt(xr * xr + yr * yr), np.inf).min(axis=1, initial=np.inf)
        # A margin of 1e-3 relative covers float32 rounding.
        certain = closed & (r_rest > 2.0 * r_max * (1.0 + 1e-3) + 1e-7)
        return tri[certain[r_i][good]], ci[~certain]

    chunks = [centres_all[s : s + T.CHUNK] for s in range(0, len(centres_all), T.CHUNK)]
    m_full = m
    m_first = min(m, n_first)
    if m_first < m:
        # Two passes, same faces: the nearest FIRST_CANDIDATES first; the rows whose fan
        # further candidates could change (see ``chunk``) again with all of them.
        first = T.parallel_map(lambda ci: chunk(ci, m_first, True), chunks)
        again = np.concatenate([f[1] for f in first])
        redo = [again[s : s + T.CHUNK] for s in range(0, len(again), T.CHUNK)]
        outs = [f[0] for f in first] + [f[0] for f in T.parallel_map(chunk, redo)]
    else:
        outs = [f[0] for f in T.parallel_map(chunk, chunks)]
    if not outs:
        return np.empty((0, 3), dtype=np.int64)
    return np.concatenate(outs)


# ---- the tests ----


def _rings(rng, c, m, kind):
    """(x, y) (c, m) float32 candidates about a centre at the origin, angle-sorted, and an
    ``alive`` mask, of one ``kind``."""
    ang = rng.uniform(0.0, 2 * np.pi, (c, m))
    if kind == "gap":  # every candidate within an arc of at most pi: the centre is outside
        ang = rng.uniform(0.0, rng.uniform(0.5, 1.0, (c, 1)) * np.pi, (c, m))
    rad = rng.uniform(0.2, 1.0, (c, m)) ** 0.5
    x, y = rad * np.cos(ang), rad * np.sin(ang)
    if kind == "collinear":  # runs of candidates on lines (through the centre or not)
        t = rng.uniform(-1.0, 1.0, (c, m))
        off = rng.choice([0.0, 0.3], (c, 1))
        x = np.where(np.arange(m) < m // 2, t, x)
        y = np.where(np.arange(m) < m // 2, off, y)
    if kind == "repeated":  # the same candidate more than once
        src = rng.integers(0, max(m // 3, 1), (c, m))
        x, y = np.take_along_axis(x, src, 1), np.take_along_axis(y, src, 1)
    x, y = x.astype(np.float32), y.astype(np.float32)
    ok = (x * x + y * y) > 0
    if kind == "sparse":  # few alive, anywhere in the row: many rows of 0, 1 or 2
        ok &= rng.random((c, m)) < min(0.5, 2.0 / m)
    a = np.where(ok, np.arctan2(y, x), np.inf)
    order = np.argsort(a, axis=1)
    x, y = np.take_along_axis(x, order, 1), np.take_along_axis(y, order, 1)
    alive = np.take_along_axis(ok, order, 1)
    if kind == "sparse":
        alive = alive[:, rng.permutation(m)]
    return x, y, alive


@pytest.mark.parametrize("m", [3, 5, 12, 24])
@pytest.mark.parametrize("kind", ["full", "gap", "collinear", "repeated", "sparse"])
def test_compiled_ring_is_the_numpy_ring(m, kind):
    rng = np.random.default_rng(m * 7 + len(kind))
    x, y, alive = _rings(rng, 400, m, kind)
    r2 = np.where(alive, x * x + y * y, 1.0)
    ix, iy = x / r2, y / r2
    pos, count = K.hull_rows(ix, iy, alive)
    want_pos, want_count = _hull_ring(ix, iy, alive)
    np.testing.assert_array_equal(count, want_count)
    for r in range(len(x)):
        np.testing.assert_array_equal(pos[r, : count[r]], want_pos[r, : count[r]])
    if kind == "sparse":
        assert (count < 3).sum() > 50  # the rows of fewer than 3 are exercised
    if kind == "gap":
        assert (count > 0).all() and (count < alive.sum(axis=1)).any()


@pytest.fixture(scope="module")
def prepared(wavy_prepared):
    return wavy_prepared(20_000)


@pytest.mark.parametrize("n_first", [8, 12, 24])
def test_compiled_fans_are_the_numpy_fans(prepared, monkeypatch, n_first):
    points, normals, hood, valid, cfg = prepared
    monkeypatch.setattr(T, "FIRST_CANDIDATES", n_first)
    monkeypatch.setattr(T, "CHUNK", 3000)  # several chunks, threads side by side
    got = T.fans(points, normals, hood.idx, hood.dist, valid, cfg)
    want = fans_numpy(points, normals, hood.idx, hood.dist, valid, cfg, n_first=n_first)
    assert len(want) > 5 * valid.sum()  # about six fan triangles per point
    np.testing.assert_array_equal(got, want)
    # A subset of centres (as the mending rounds ask) with some outliers excluded.
    centres = np.flatnonzero(valid)[::7]
    v2 = valid.copy()
    v2[::13] = False
    got = T.fans(points, normals, hood.idx, hood.dist, v2, cfg, centres)
    want = fans_numpy(points, normals, hood.idx, hood.dist, v2, cfg, centres, n_first=n_first)
    np.testing.assert_array_equal(got, want)


def test_rows_with_candidates_at_one_angle_take_numpy_order(monkeypatch):
    """An exact grid (dyadic coordinates, exact normals): candidates on one ray from the
    centre have the very same float32 angle, and the rows holding them are done again in
    numpy's sort order, so the fans stay the numpy fans."""
    g = np.arange(-20, 20) / 64.0
    gx, gy = np.meshgrid(g, g)
    points = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    normals = np.tile([0.0, 0.0, 1.0], (len(points), 1))
    cfg = MeshConfig().validated()
    dist, idx = cKDTree(points).query(points, cfg.fan_candidates + 1)
    idx, dist = idx[:, 1:].astype(np.int32), dist[:, 1:].astype(np.float32)
    valid = np.ones(len(points), dtype=bool)
    # The tie path is taken: the kernel flags rows, and they are many here.
    pts = K.point_rows(points, normals, valid, points.mean(axis=0))
    ci = np.arange(len(points), dtype=np.int64)
    u, v = (a.astype(np.float32) for a in T._tangent_frames(normals))
    radius = cfg.mu * dist[:, 5]
    cos_s = float(np.cos(np.radians(cfg.theta_s_max_deg)))
    m = cfg.fan_candidates
    none = np.empty((0, m), dtype=np.intp)
    tri, per_row, _, tied = K.fan_rows(ci, idx, dist, pts, u, v, radius, cos_s, m, m, False, none)
    assert tied.sum() > len(points) // 2
    assert (per_row[tied] == 0).all() and per_row.sum() == len(tri)
    monkeypatch.setattr(T, "CHUNK", 500)
    for n_first in (12, 24):
        monkeypatch.setattr(T, "FIRST_CANDIDATES", n_first)
        got = T.fans(points, normals, idx, dist, valid, cfg)
        want = fans_numpy(points, normals, idx, dist, valid, cfg, n_first=n_first)
        assert len(want) > 3 * len(points)
        np.testing.assert_array_equal(got, want)


def orient_numpy(points, normals, faces):
    """triangulate.orient of main 6a8cf4b."""
    p = [[points[faces[:, i], a] for a in range(3)] for i in range(3)]
    u = [p[1][a] - p[0][a] for a in range(3)]
    v = [p[2][a] - p[0][a] for a in range(3)]
    fn = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    vn = [sum(normals[faces[:, i], a] for i in range(3)) for a in range(3)]
    flip = fn[0] * vn[0] + fn[1] * vn[1] + fn[2] * vn[2] < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces


def test_compiled_shape_and_orientation_are_numpys():
    """The smallest angle and the angle bounds against the numpy shape (the path with
    culprits), on random triangles, needles, caps and degenerate ones (a vertex twice, two
    points at one place); the orientation against the numpy orient."""
    rng = np.random.default_rng(3)
    points = rng.standard_normal((3000, 3))
    points[1] = points[0]  # two points at one place
    points[2] = points[0] + [1e-9, 0.0, 0.0]  # a needle's short edge
    faces = rng.integers(0, len(points), (20000, 3))
    faces[:5] = [[0, 1, 7], [0, 0, 9], [0, 2, 11], [3, 4, 3], [5, 6, 7]]
    cfg = MeshConfig().validated()
    q_ref, inb_ref, culprit = T.shape(points, faces, cfg, culprits=True)
    q, inb, none = T.shape(points, faces, cfg, culprits=False)
    assert none is None and culprit is not None
    np.testing.assert_array_equal(inb, inb_ref)
    # NaN where an edge has length 0. The same to the bit where numpy's float64 arccos is
    # libm's (as the compiled kernel's is; x86-64 without AVX-512); else within its ulp.
    import math

    x = np.random.default_rng(0).uniform(-1.0, 1.0, 1000)
    if np.array_equal(np.arccos(x), [math.acos(v) for v in x]):
        np.testing.assert_array_equal(q, q_ref)
    else:
        np.testing.assert_allclose(q, q_ref, rtol=4 * np.finfo(float).eps, atol=0)
    assert np.isnan(q[:2]).all() and inb.any() and not inb.all()
    # Independent: the smallest angle from arccos of the corner cosines, within rounding.
    ok = np.isfinite(q)
    p = points[faces[ok]]
    ang = []
    for i in range(3):
        a, b = p[:, (i + 1) % 3] - p[:, i], p[:, (i + 2) % 3] - p[:, i]
        c = (a * b).sum(1) / np.linalg.norm(a, axis=1) / np.linalg.norm(b, axis=1)
        ang.append(np.arccos(np.clip(c, -1, 1)))
    np.testing.assert_allclose(q[ok], np.min(ang, axis=0), atol=1e-6)
    normals = rng.standard_normal((len(points), 3))
    got = T.orient(points, normals, faces.copy())
    want = orient_numpy(points, normals, faces.copy())
    np.testing.assert_array_equal(got, want)
    assert (got != faces).any(axis=1).mean() > 0.3  # about half of them turned
    f32 = normals.astype(np.float32)
    np.testing.assert_array_equal(
        T.orient(points, f32, faces.copy()), orient_numpy(points, f32, faces.copy())
    )
