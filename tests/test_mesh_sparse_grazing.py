"""A flat face seen only at grazing incidence from one station (environment/sparse.py): its
scan lines grow farther apart along it and lose most of their returns."""

from __future__ import annotations

import numpy as np
from test_mesh_sparse import CELL, _mesh  # tests/ is on sys.path (rootdir conftest)

from flexdrake.environment import sparse
from flexdrake.environment.quality import distance

#: The station, 0.45 m in front of the wall x = 0 (y 0 to 2.5 m, z 0 to 2.4 m), 3 m
#: before its near end: the wall seen at 81-86 degrees.
STATION = np.array([-0.45, -3.0, 1.2])
#: The scanner's angular step (columns and rows), radians.
STEP = 0.006


def _grazing_wall(seed=0, y_max=2.5, hole=None):
    """(vertices, faces, normals, rays' origins and ends): the wall's returns (no face) and
    a small meshed floor square away from it. Vertical scan lines a column step apart in
    azimuth (12 cm apart at the near end, 40 cm at the far one), a row step apart along
    them; each return kept with the probability of the virtual scanner's grazing ramp
    (1 at 75 degrees, 0 at 87), 1 mm of noise; normals turned about their line (a lone
    line's own PCA) by up to 20 degrees, one in seven by up to 75 (room 3001's partition
    face at 84 degrees: 85 % of its loose points' normals within 20 degrees). ``hole``
    (y0, y1, z0, z1): no return there."""
    rng = np.random.default_rng(seed)
    d = -STATION[0]
    az = np.arange(np.arctan2(d, y_max - STATION[1]), np.arctan2(d, -STATION[1]), STEP)
    ys = d / np.tan(az) + STATION[1]
    pts = []
    for y in ys:
        r_h = np.hypot(d, y - STATION[1])
        el = np.arange(np.arctan2(-STATION[2], r_h), np.arctan2(2.4 - STATION[2], r_h), STEP)
        z = STATION[2] + r_h * np.tan(el)
        p = np.column_stack([np.zeros(len(z)), np.full(len(z), y), z])
        to = p - STATION
        inc = np.degrees(np.arccos(np.abs(to[:, 0]) / np.linalg.norm(to, axis=1)))
        keep = rng.random(len(z)) >= np.clip((inc - 75.0) / 12.0, 0.0, 1.0)
        pts.append(p[keep])
    wall = np.concatenate(pts)
    if hole is not None:
        y0, y1, z0, z1 = hole
        inside = (wall[:, 1] > y0) & (wall[:, 1] < y1) & (wall[:, 2] > z0) & (wall[:, 2] < z1)
        wall = wall[~inside]
    wall[:, 0] += 0.001 * rng.standard_normal(len(wall))
    wide = rng.random(len(wall)) < 0.15
    turn = np.radians(
        np.where(wide, rng.uniform(-75.0, 75.0, len(wall)), rng.uniform(-20.0, 20.0, len(wall)))
    )
    n = np.column_stack([-np.cos(turn), np.sin(turn), np.zeros(len(wall))])
    floor = np.array([[2.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 1.0, 0.0], [2.0, 1.0, 0.0]])
    v = np.concatenate([wall, floor])
    n = np.concatenate([n, np.tile([0.0, 0.0, 1.0], (4, 1))])
    k = len(wall)
    f = np.array([[k, k + 1, k + 2], [k, k + 2, k + 3]])
    return v, f, n, np.tile(STATION, (k, 1)), wall


def _samples(y0, y1, z0, z1, n=6000, seed=1):
    rng = np.random.default_rng(seed)
    return np.column_stack([np.zeros(n), rng.uniform(y0, y1, n), rng.uniform(z0, z1, n)])


def test_a_wall_seen_at_grazing_incidence_is_closed_on_its_plane():
    # Past 1.2 m the lines are 20-40 cm apart and keep a quarter to a tenth of their
    # returns: their points fall into sets too small to be flat sets of their own, and
    # the closing of the near set leaves holes where two neighbouring lines lost theirs.
    # Taken in by the near set (on its plane) and with those holes filled, the face is
    # closed as far as its last line.
    v, f, n, o, e = _grazing_wall()
    stats = {}
    nv, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert stats["sparse_patches"] >= 1 and len(nf)
    assert np.abs(nv[:, 0]).max() < 0.005  # on the wall's plane only
    last = e[:, 1].max()
    mesh = _mesh(v, f, nv, nf)
    near = (distance(mesh, _samples(0.0, 1.2, 0.2, 2.2)) <= 0.01).mean()
    far = (distance(mesh, _samples(1.2, last, 0.2, 2.2)) <= 0.01).mean()
    assert near >= 0.99 and far >= 0.85, (near, far)  # main: 0.93 and 0.59; this 0.99, 0.93
    # Nothing beyond the points' outline by more than a cell and a half.
    assert nv[:, 1].max() <= last + 1.5 * CELL
    assert nv[:, 2].min() >= -1.5 * CELL and nv[:, 2].max() <= 2.4 + 1.5 * CELL


def test_a_doorway_in_a_grazing_wall_stays_open():
    # The same wall with a 0.8 m doorway (y 0.9 to 1.7 m, floor to 2 m): no return there,
    # and nothing laid in it.
    v, f, n, o, e = _grazing_wall(hole=(0.9, 1.7, -1.0, 2.0))
    stats = {}
    nv, nf = sparse.sparse_patches(v, f, n, o, e, 0.02, CELL, len(v), stats)
    assert len(nf)
    mesh = _mesh(v, f, nv, nf)
    door = _samples(0.9 + 0.5 * sparse.CLOSE_M, 1.7 - 0.5 * sparse.CLOSE_M, 0.0, 1.8)
    assert (distance(mesh, door) > 0.01).all()
