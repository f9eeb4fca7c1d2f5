"""The rims of shadows carried on to where the views were cut off
(flexdrake.environment.rims), on known geometry: a wall z = 0 meshed over x, y in [0, 1]."""

import numpy as np
import pytest

from flexdrake.environment import quality as Q
from flexdrake.environment import rims as R

STEP = 0.02
STATION = np.array([[0.3, 0.5, 2.0]])


def _wall(step=STEP):
    """Vertices (n, 3) and faces (f, 3), wound to face +z, of the wall's grid."""
    g = np.arange(0.0, 1.0 + 1e-9, step)
    m = len(g)
    x, y = np.meshgrid(g, g, indexing="ij")
    v = np.c_[x.ravel(), y.ravel(), np.zeros(m * m)]
    i = np.arange(m - 1)[:, None] * m
    j = np.arange(m - 1)[None, :]
    a = (i + j).ravel()
    b, c, d = a + m, a + 1, a + m + 1  # a -> b along +x, a -> c along +y: normal +z
    return v, np.concatenate([np.c_[a, b, d], np.c_[a, d, c]])


def _with_occluder(v, f):
    """A slab at z = 0.3 over x in [0.85, 1.6]: between the station and the wall's east
    edge, as a pipe in front of a wall."""
    q = np.array([[0.85, -0.5, 0.3], [1.6, -0.5, 0.3], [1.6, 1.5, 0.3], [0.85, 1.5, 0.3]])
    n = len(v)
    return np.r_[v, q], np.r_[f, np.array([[n, n + 1, n + 2], [n, n + 2, n + 3]])]


def _run(v, f, stations=STATION, origins=None, ends=None, n_wall=None):
    n_wall = len(v) if n_wall is None else n_wall
    normals = np.tile([0.0, 0.0, 1.0], (n_wall, 1))
    spacing = np.full(n_wall, STEP)
    if origins is None:
        origins = ends = np.zeros((0, 3))
    stats = {}
    new_v, new_f = R.rim_extensions(
        v, f, stations, origins, ends, 0.02, stats, spacing, STEP, normals
    )
    return new_v, new_f, stats


def _covered(v, f, new_v, new_f, points):
    """Which ``points`` (k, 3) on z = 0 the new faces cover (a ray down from above)."""
    import trimesh

    allv = np.r_[v, new_v]
    mesh = trimesh.Trimesh(allv, new_f, process=False)
    up = np.array([0.0, 0.0, 0.5])
    t = Q.cast(Q.raycaster(mesh), points + up, np.tile(-up / 0.5, (len(points), 1)))
    return np.isfinite(t) & (np.abs(t - 0.5) < 1e-4)


def test_a_rim_whose_view_was_cut_off_is_carried_on_in_its_plane():
    v, f = _with_occluder(*_wall())
    n_wall = len(v) - 4
    new_v, new_f, stats = _run(v, f, n_wall=n_wall)
    assert stats["rim_faces"] == len(new_f) > 0
    # In the wall's plane, beyond its east edge, at most one strip's width.
    w = min(R.EXTEND * STEP, R.WIDTH_MAX_M)
    assert np.abs(new_v[:, 2]).max() < 1e-9
    assert new_v[:, 0].max() <= 1.0 + w + 1e-9
    assert new_v[:, 1].min() >= -w - 1e-9 and new_v[:, 1].max() <= 1.0 + w + 1e-9
    # Only where the station's line of sight meets the slab (z = 0.3, x >= 0.85) first: the
    # east edge, and the ends of the south and north edges under the slab's shadow.
    x_at = STATION[0, 0] + (2.0 - 0.3) / 2.0 * (new_v[:, 0] - STATION[0, 0])
    assert x_at.min() >= 0.85 - w
    # The strip beyond the last line: covered all along the edge.
    ys = np.linspace(0.05, 0.95, 50)
    probe = np.c_[np.full(50, 1.0 + 0.5 * R.EXTEND * STEP), ys, np.zeros(50)]
    assert _covered(v, f, new_v, new_f, probe).all()
    # Wound as the wall's faces: their normals face +z.
    allv = np.r_[v, new_v]
    n = np.cross(allv[new_f[:, 1]] - allv[new_f[:, 0]], allv[new_f[:, 2]] - allv[new_f[:, 0]])
    assert (n[:, 2] > 0).all()
    # The rest of the south and north edges and the west edge, whose far side the station
    # sees, are not carried on.
    assert new_v[:, 0].min() > 0.9


def test_a_rim_the_station_sees_past_is_a_real_edge():
    # The same wall without the occluder: the station sees past every edge, where the
    # surface would have returned had it gone on.
    v, f = _wall()
    new_v, new_f, stats = _run(v, f)
    assert stats["rim_edges"] > 0
    assert len(new_f) == 0 and len(new_v) == 0


def test_a_strip_a_ray_crosses_is_not_laid():
    v, f = _with_occluder(*_wall())
    n_wall = len(v) - 4
    # Rays (say, of another station) through the strip's middle third, to returns behind.
    ys = np.linspace(0.4, 0.6, 200)
    x = 1.0 + 0.5 * R.EXTEND * STEP
    origins = np.c_[np.full(200, x), ys, np.full(200, 1.0)]
    ends = np.c_[np.full(200, x), ys, np.full(200, -0.5)]
    new_v, new_f, _ = _run(v, f, origins=origins, ends=ends, n_wall=n_wall)
    probe_y = np.linspace(0.05, 0.95, 91)
    probe = np.c_[np.full(91, x), probe_y, np.zeros(91)]
    cov = _covered(v, f, new_v, new_f, probe)
    assert not cov[(probe_y > 0.42) & (probe_y < 0.58)].any()
    assert cov[(probe_y < 0.35) | (probe_y > 0.65)].all()


def test_a_station_behind_that_sees_through_keeps_the_rim_open():
    # A second station behind the wall (z < 0) looks past its east edge, where it would have
    # seen a surface from the back: a doorway's jamb, not a shadow.
    v, f = _with_occluder(*_wall())
    behind = np.array([[1.3, 0.5, -1.5]])
    new_v, _, _ = _run(v, f, stations=np.r_[STATION, behind], n_wall=len(v) - 4)
    assert not (new_v[:, 0] > 1.0 + 1e-9).any()
    # With a slab behind as well (between that station and the strip), it is laid again.
    n = len(v)
    q = np.array([[0.85, -0.5, -0.3], [1.6, -0.5, -0.3], [1.6, 1.5, -0.3], [0.85, 1.5, -0.3]])
    v2, f2 = np.r_[v, q], np.r_[f, np.array([[n, n + 1, n + 2], [n, n + 2, n + 3]])]
    new_v, _, _ = _run(v2, f2, stations=np.r_[STATION, behind], n_wall=len(v) - 4)
    assert (new_v[:, 0] > 1.0 + 1e-9).sum() > 40


@pytest.mark.parametrize("stations", [np.zeros((0, 3)), np.zeros((R.MAX_STATIONS + 1, 3))])
def test_without_known_stations_nothing_is_carried_on(stations):
    v, f = _with_occluder(*_wall())
    _, new_f, stats = _run(v, f, stations=stations, n_wall=len(v) - 4)
    assert len(new_f) == 0 and stats["rim_faces"] == 0


def test_stations_of_keeps_the_distinct_known_positions():
    a, b = [0.0, 0.0, 1.5], [2.0, 1.0, 1.4]
    vp = np.array([a, a, [np.nan] * 3, b, a, b, b])  # runs of one station, interleaved
    s = R.stations_of(vp)
    assert s.shape == (2, 3)
    assert np.allclose(s, np.unique(vp[np.isfinite(vp).all(axis=1)], axis=0))
    assert R.stations_of(np.full((3, 3), np.nan)).shape == (0, 3)
