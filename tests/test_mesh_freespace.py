"""The free-space walk of clouds without poses (environment/freespace.py, marching.py)."""

from __future__ import annotations

import numpy as np

from flexdrake.environment import freespace


def _slab_room(h=0.02):
    """Points on a floor (z = 0) and a ceiling (z = 2 m), 2 x 2 m, ``h`` apart, metres."""
    u = np.arange(0.0, 2.0 + 1e-9, h)
    x, y = np.meshgrid(u, u, indexing="ij")
    floor = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    ceiling = floor + np.array([0.0, 0.0, 2.0])
    return np.concatenate([floor, ceiling])


def _reference_march(occ, origins, dirs, start_m, max_m):
    """The walk one cell at a time in numpy for every ray at once (the form the compiled
    walk replaced): (t_free, escaped, own)."""
    o = ((origins - occ.lo) / occ.cell).astype(np.float32)
    d = np.asarray(dirs, dtype=np.float32)
    r = len(o)
    t_free, own = np.full(r, float(max_m)), np.full(r, float(max_m))
    escaped, left = np.zeros(r, dtype=bool), np.zeros(r, dtype=bool)
    active = np.arange(r)
    flat, shape = occ.grid.ravel(), occ.shape
    k0 = float(start_m) / occ.cell
    k, k_max, k_own = k0, float(max_m) / occ.cell, k0 + freespace.OWN_CELLS
    while len(active) and k <= k_max:
        q = (o + np.float32(k) * d).astype(np.int64)
        out = ((q < 0) | (q >= shape)).any(axis=1)
        np.clip(q, 0, shape - 1, out=q)
        occupied = flat[(q[:, 0] * shape[1] + q[:, 1]) * shape[2] + q[:, 2]] & ~out
        hit = occupied & (left | (k >= k_own))
        now = ~occupied & ~left
        own[active[now]] = (k - k0) * occ.cell
        left |= ~occupied
        t_free[active[hit]] = max(k - 1.0, k0) * occ.cell
        escaped[active[out]] = True
        keep = ~(out | hit)
        active, o, d, left = active[keep], o[keep], d[keep], left[keep]
        k += 1.0
    return t_free, escaped, own


def test_walk_stops_before_the_opposite_surface_and_escapes_behind_it():
    pts = _slab_room()
    occ = freespace.Occupancy(pts, 0.02)
    rng = np.random.default_rng(3)
    rows = rng.choice(len(pts) // 2, 200, replace=False)  # floor points, inside the slab
    inner = np.abs(pts[rows, :2] - 1.0).max(axis=1) < 0.6
    p = pts[rows[inner]]
    up = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    t, esc = occ.march(p, up, occ.cell, 3.0)
    # Up: the ceiling's dilated cells start at most 2 cells below z = 2 (its own cell and
    # one of dilation), and the walk stops one sample before them.
    assert not esc.any()
    assert np.all(t <= 2.0 - occ.cell + 1e-9) and np.all(t >= 2.0 - 4 * occ.cell)
    # Down: nothing below the floor; the ray leaves the grid.
    t, esc = occ.march(p, -up, occ.cell, 3.0)
    assert esc.all()
    # A walk shorter than the room: free all the way, not escaped.
    t, esc = occ.march(p, up, occ.cell, 1.0)
    assert not esc.any() and np.all(t == 1.0)


def test_compiled_walk_equals_the_step_by_step_walk():
    pts = _slab_room()
    rng = np.random.default_rng(5)
    occ = freespace.Occupancy(pts, 0.02)
    p = pts[rng.choice(len(pts), 3000, replace=False)]
    d = rng.normal(size=p.shape)
    d /= np.linalg.norm(d, axis=1)[:, None]
    for max_m in (0.3, 1.0, 5.0):
        t, esc = occ.march(p, d, occ.cell, max_m)
        t_ref, esc_ref, own_ref = _reference_march(occ, p, d, occ.cell, max_m)
        assert esc.any() and (~esc).any()
        np.testing.assert_array_equal(esc, esc_ref)
        np.testing.assert_array_equal(t, t_ref)
        np.testing.assert_array_equal(occ.last_own_m, own_ref)


def test_occupancy_is_the_dilated_cells_of_the_points():
    # The compiled marking against scipy's binary dilation of the points' cells by the
    # 26-neighbourhood (what it replaced): clustered and scattered points, duplicates, the
    # extremes of the box (the grid's first and last occupied cells).
    from scipy import ndimage

    rng = np.random.default_rng(5)
    pts = np.concatenate(
        [
            rng.uniform(0.0, 1.0, (300, 3)),
            0.5 + 0.01 * rng.standard_normal((200, 3)),
            np.zeros((3, 3)),
            np.ones((2, 3)),
            [[0.0, 1.0, 0.0], [1.0, 0.0, 1.0]],
        ]
    )
    for cell in (0.013, 0.05, 0.2):
        occ = freespace.Occupancy(pts, cell)
        grid = np.zeros(tuple(occ.shape), dtype=bool)
        ijk = np.floor((pts - occ.lo) / occ.cell).astype(np.int64)
        grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        ref = ndimage.binary_dilation(grid, np.ones((3, 3, 3), dtype=bool))
        assert occ.grid.shape == ref.shape and np.array_equal(occ.grid, ref)
        # Known geometry: a point's cell and the cells a cell away.
        i, j, k = ijk[0]
        assert occ.grid[i - 1 : i + 2, j - 1 : j + 2, k - 1 : k + 2].all()
    # Cells at the grid's faces: the neighbours outside are left out.
    from flexdrake.environment.marching import mark_dilated

    shape = np.array([4, 5, 6])
    flat = np.zeros(shape.prod(), dtype=bool)
    mark_dilated(np.array([[0, 0, 0], [3, 4, 5]]), shape, flat)
    ref = np.zeros(tuple(shape), dtype=bool)
    ref[:2, :2, :2] = ref[2:, 3:, 4:] = True
    assert np.array_equal(flat.reshape(tuple(shape)), ref)
