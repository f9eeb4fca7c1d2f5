"""Tanks (cylinders wider than a pipe) laid on their fitted cylinders
(flexdrake.environment.tanks, through flexdrake.environment.laying.cylinder_fillings)."""

import numpy as np

from flexdrake.environment import laying as L
from flexdrake.environment import quality as Q
from flexdrake.environment.planes import plane_axes

# A tilted axis (no direction is special) through CENTRE; a 0.5 m radius, 1.5 m long.
AXIS = np.array([0.3, 1.0, 0.2]) / np.linalg.norm([0.3, 1.0, 0.2])
CENTRE = np.array([0.0, 0.0, 1.5])
R = 0.5
LENGTH = 1.5
E1, E2 = plane_axes(AXIS)  # E1 x E2 = AXIS


def _on(t, th, r=R):
    return (
        CENTRE
        + t[..., None] * AXIS
        + r[..., None] * (np.cos(th)[..., None] * E1 + np.sin(th)[..., None] * E2)
    )


def _grid_faces(rows, cols, first):
    i = np.arange(rows - 1)[:, None] * cols
    j = np.arange(cols - 1)[None, :]
    a = (i + j).ravel()
    b, c, d = a + 1, a + cols, a + cols + 1
    # Round the axis (a -> b), then along it (a -> c): outward.
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]) + first


def _tank_scan(seed=0):
    """The tank seen from two stations across it: two strips of 100 degrees meshed densely
    (2 cm apart, 1.5 mm of noise), the flanks between them (80 degrees each) sampled only
    by scan lines 10 cm apart along the axis with points 4 degrees apart round it (no
    face: too sparse to triangulate). Returns (vertices, faces, stations, flank bearings)."""
    rng = np.random.default_rng(seed)
    ts = np.arange(0.0, LENGTH + 1e-9, 0.02)
    verts, faces = [], []
    for lo, hi in ((-50, 50), (130, 230)):
        th = np.radians(np.arange(lo, hi + 1e-9, np.degrees(0.02 / R)))
        tt, hh = np.meshgrid(ts, th, indexing="ij")
        r = R + rng.normal(0.0, 0.0015, tt.shape)
        faces.append(_grid_faces(len(ts), len(th), sum(len(v) for v in verts)))
        verts.append(_on(tt, hh, r).reshape(-1, 3))
    flanks = ((50, 130), (230, 310))
    for lo, hi in flanks:
        tt, hh = np.meshgrid(
            np.arange(0.05, LENGTH, 0.1), np.radians(np.arange(lo + 2, hi, 4.0)), indexing="ij"
        )
        verts.append(_on(tt, hh, R + rng.normal(0.0, 0.0015, tt.shape)).reshape(-1, 3))
    verts = np.concatenate(verts)
    mid = CENTRE + 0.5 * LENGTH * AXIS
    stations = np.array([mid + 4.0 * E1, mid - 4.0 * E1])
    return verts, np.concatenate(faces), stations, flanks


def _rays(verts, stations):
    """Each station to the points it faces (the returns on the tank itself)."""
    d = verts - CENTRE
    side = (d @ E1) < 0  # the far side from station 0
    return stations[side.astype(int)], verts


def _flank_samples(flanks, n=4000, seed=1):
    rng = np.random.default_rng(seed)
    lo, hi = np.radians(np.array(flanks, dtype=float)).T
    k = rng.integers(0, len(lo), n)
    return _on(rng.uniform(0.1, LENGTH - 0.1, n), rng.uniform(lo[k], hi[k]), np.full(n, R))


def test_a_tanks_open_flanks_are_closed_on_its_cylinder(closes):
    verts, faces, stations, flanks = _tank_scan()
    origins, ends = _rays(verts, stations)
    stats = {}
    new_v, new_f = L.cylinder_fillings(verts, faces, origins, ends, 0.02, stats, reach_m=0.125)
    assert stats["tank_tubes"] == 1
    assert stats["tank_faces"] > 0 and "tank_s" in stats
    # The new vertices lie on the true cylinder, within 2 mm.
    d = new_v - CENTRE
    rr = np.linalg.norm(d - np.outer(d @ AXIS, AXIS), axis=1)
    assert np.abs(rr - R).max() < 0.002
    samples = _flank_samples(flanks)
    before, after = closes(verts, faces, new_v, new_f, samples)
    assert before < 0.5  # open without it
    assert after >= 0.99


def test_a_ray_through_the_tank_keeps_its_faces_out():
    # A ray that saw through the tank's line (no tank there) drops the faces it crosses.
    verts, faces, stations, _ = _tank_scan()
    origins, ends = _rays(verts, stations)
    mid = CENTRE + 0.7 * LENGTH * AXIS
    o = mid + 4.0 * E2
    e = mid - 4.0 * E2
    origins = np.concatenate([origins, o[None]])
    ends = np.concatenate([ends, e[None]])
    stats = {}
    new_v, new_f = L.cylinder_fillings(verts, faces, origins, ends, 0.02, stats)
    assert stats["tank_tubes"] == 1
    hit = Q.cast(Q._scene(np.concatenate([verts, new_v]), new_f), o[None], ((e - o) / 8.0)[None])
    assert not np.isfinite(hit).any()


def _grid(origin, u, v, nu, nv, step, rng):
    a, b = np.meshgrid(np.arange(nu) * step, np.arange(nv) * step, indexing="ij")
    p = origin + a[..., None] * u + b[..., None] * v
    return p.reshape(-1, 3) + rng.normal(0.0, 0.0015, (nu * nv, 3)), _grid_faces(nu, nv, 0)


def _oriented(verts, faces, normal):
    n = np.cross(verts[faces[:, 1]] - verts[faces[:, 0]], verts[faces[:, 2]] - verts[faces[:, 0]])
    faces = faces.copy()
    flip = n @ normal < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces


def test_a_box_corner_and_a_holed_wall_get_no_tank():
    rng = np.random.default_rng(2)
    x, y, z = np.eye(3)
    # A box's convex edge along x (its top and its front, 1.5 m long, 0.6 m wide), with a
    # slot 4 cm wide open along the edge; and a wall with a 0.5 m hole in it.
    top, f_top = _grid(np.array([0.0, -0.62, 0.0]), x, y, 76, 31, 0.02, rng)
    front, f_front = _grid(np.array([0.0, 0.0, -0.62]), x, z, 76, 31, 0.02, rng)
    wall, f_wall = _grid(np.array([3.0, -1.0, 0.0]), y, z, 101, 101, 0.02, rng)
    c = wall - np.array([3.0, 0.0, 1.0])
    hole = np.linalg.norm(c[:, 1:], axis=1) < 0.25
    f_wall = f_wall[~hole[f_wall].any(axis=1)]
    f_top = _oriented(top, f_top, z)
    f_front = _oriented(front, f_front, y)
    f_wall = _oriented(wall, f_wall, -x)
    verts = np.concatenate([top, front, wall])
    faces = np.concatenate([f_top, f_front + len(top), f_wall + len(top) + len(front)])
    station = np.array([0.75, 2.0, 1.5])
    ends = verts[::3]
    stats = {}
    _, new_f = L.cylinder_fillings(
        verts, faces, np.repeat(station[None], len(ends), 0), ends, 0.02, stats
    )
    assert stats["tank_tubes"] == 0
    assert stats["cylinder_tubes"] == 0
    assert len(new_f) == 0


def test_the_inside_of_a_round_wall_gets_no_tank():
    # The same strips seen from inside (a round room's wall, its faces turned to the axis):
    # the normals face the axis, not away from it.
    verts, faces, _, _ = _tank_scan()
    faces = faces[:, [0, 2, 1]]
    station = CENTRE + 0.5 * LENGTH * AXIS
    stats = {}
    _, new_f = L.cylinder_fillings(
        verts, faces, np.repeat(station[None], len(verts), 0), verts, 0.02, stats
    )
    assert stats["tank_tubes"] == 0
    assert len(new_f) == 0
