"""No-return rays ("misses"): kept by the virtual scanner and E57, and clearing space in the
occupancy map up to ``miss_range_m`` but never past an occupied voxel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flexdrake.occupancy.map import FREE, OCCUPIED, UNKNOWN, OccupancyConfig, OccupancyMap
from flexdrake.scans.cloud import PointCloud, concatenate

ROOT = Path(__file__).resolve().parents[1]


def _sphere_dirs(n_el=90, n_az=180):
    el = np.radians(np.linspace(-89.0, 89.0, n_el))
    az = np.radians(np.linspace(0.0, 360.0, n_az, endpoint=False))
    E, A = np.meshgrid(el, az, indexing="ij")
    return np.column_stack(
        [(np.cos(E) * np.cos(A)).ravel(), (np.cos(E) * np.sin(A)).ravel(), np.sin(E).ravel()]
    )


def _floor_cloud(station, floor_z=0.0, dirs=None):
    """A station over an infinite floor: rays going down hit it, the others return nothing."""
    d = _sphere_dirs(180, 360) if dirs is None else dirs
    down = d[:, 2] < -0.05
    t = (floor_z - station[2]) / d[down, 2]
    return PointCloud(
        points=station + t[:, None] * d[down],
        scanner_position_W=np.asarray(station, float),
        miss_directions=d[~down],
        source="floor",
    )


def test_open_sky_is_cleared_up_to_miss_range():
    station = np.array([0.0, 0.0, 1.5])
    cloud = _floor_cloud(station)
    # the grid reaches miss_above_m over the highest point (the floor here): 5 m holds it all
    cfg = OccupancyConfig(resolution_m=0.1, miss_range_m=3.0, miss_above_m=5.0)
    m = OccupancyMap(cfg)
    m.insert_cloud(cloud)
    g = m.grid()
    up = np.array([0.0, 0.0, 1.0])
    near = station + np.outer([0.5, 1.0, 2.0, 2.7], up)
    assert np.all(g.classify(near) == FREE)
    # beyond the miss range nothing is known
    far = station + np.outer([3.4, 3.8], up)
    assert np.all(g.classify(far) == UNKNOWN)
    # without the misses the sky is unknown: the points alone say nothing about it
    m0 = OccupancyMap(OccupancyConfig(resolution_m=0.1, miss_range_m=0.0))
    m0.insert_cloud(cloud)
    assert np.all(m0.grid(g.lo, g.hi).classify(near[1:]) == UNKNOWN)
    # the sky over the station, as a region: almost all of it known free now
    lo, hi = station + np.array([-1.0, -1.0, 0.5]), station + np.array([1.0, 1.0, 2.0])
    assert g.fractions(lo, hi)["free"] > 0.9
    assert m0.grid(g.lo, g.hi).fractions(lo, hi)["free"] < 0.05


def test_scanner_range_bounds_the_clearing():
    station = np.array([0.0, 0.0, 1.5])
    cloud = _floor_cloud(station)
    m = OccupancyMap(OccupancyConfig(resolution_m=0.1, miss_range_m=4.0))
    m.insert_misses(station, cloud.miss_directions, max_range_m=1.0)
    g = m.grid(station - 3, station + 3)
    assert g.classify(station + np.array([0, 0, 0.6]))[0] == FREE
    assert g.classify(station + np.array([0, 0, 1.5]))[0] == UNKNOWN


def test_dropout_on_a_wall_never_clears_behind_it():
    """A densely scanned wall at x = 2 m; no-return rays aimed straight at it (dropouts on a
    dark patch). In front of the wall: free; the wall: occupied; behind it: unknown."""
    rng = np.random.default_rng(3)
    station = np.array([0.0, 0.0, 1.0])
    yz = rng.uniform([-1.5, -0.5], [1.5, 2.5], size=(60_000, 2))
    wall = np.column_stack([np.full(len(yz), 2.0), yz])
    aim = np.column_stack(
        [np.full(400, 2.0), rng.uniform(-1.0, 1.0, 400), rng.uniform(0.0, 2.0, 400)]
    )
    dirs = aim - station
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    cloud = PointCloud(points=wall, scanner_position_W=station, miss_directions=dirs, source="wall")
    m = OccupancyMap(OccupancyConfig(resolution_m=0.05, miss_range_m=6.0))
    m.insert_cloud(cloud)
    g = m.grid(station - 4, station + 4)
    behind = station + dirs * (np.linalg.norm(aim - station, axis=1) + 0.3)[:, None]
    infront = station + dirs * (0.7 * np.linalg.norm(aim - station, axis=1))[:, None]
    assert np.all(g.classify(behind) == UNKNOWN)
    assert np.all(g.classify(infront) == FREE)
    assert np.all(g.classify(aim) == OCCUPIED)
    # and a ray with no wall in its way still clears to its full range (up, 3 m)
    m.insert_misses(station, [[0.0, 0.0, 1.0]])
    assert m.grid(station - 4, station + 4).classify(station + np.array([0, 0, 3.0]))[0] == FREE


def test_cloud_keeps_misses_through_transform_select_and_concatenate():
    station = np.array([1.0, 2.0, 1.5])
    c = _floor_cloud(station, dirs=_sphere_dirs(20, 40))
    yaw = np.radians(30.0)
    X = np.eye(4)
    X[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    X[:3, 3] = [0.5, -0.2, 0.1]
    t = c.transformed(X)
    np.testing.assert_allclose(t.miss_directions, c.miss_directions @ X[:3, :3].T)
    np.testing.assert_allclose(np.linalg.norm(t.miss_directions, axis=1), 1.0)
    s = c.select(np.arange(len(c)) % 2 == 0)
    assert s.n_misses == c.n_misses
    same = concatenate([c, s])
    assert same.n_misses == 2 * c.n_misses  # one station: the misses still make sense
    other = _floor_cloud(station + 1.0, dirs=_sphere_dirs(20, 40))
    assert concatenate([c, other]).miss_directions is None  # two stations: dropped


def test_e57_round_trip_of_misses(tmp_path):
    pytest.importorskip("pye57")
    from flexdrake import scans
    from flexdrake.scans.e57 import write_e57

    station = np.array([0.5, -0.3, 1.5])
    c = _floor_cloud(station, dirs=_sphere_dirs(30, 60))
    rows, cols = np.divmod(np.arange(30 * 60), 60)
    down = _sphere_dirs(30, 60)[:, 2] < -0.05
    c.grid_index = np.column_stack([rows[down], cols[down]])
    c.grid_shape = (30, 60)
    c.miss_grid_index = np.column_stack([rows[~down], cols[~down]])
    c.intensity = np.linspace(0.1, 0.9, len(c))
    path = tmp_path / "m.e57"
    write_e57(path, [c])
    (r,) = scans.read_scans(path)
    assert len(r) == len(c)
    np.testing.assert_allclose(r.points, c.points, atol=1e-5)
    np.testing.assert_allclose(r.scanner_position_W, station)
    assert r.n_misses == c.n_misses
    np.testing.assert_allclose(r.miss_directions, c.miss_directions, atol=1e-6)
    np.testing.assert_array_equal(r.miss_grid_index, c.miss_grid_index)
    np.testing.assert_array_equal(r.grid_index, c.grid_index)
    assert r.max_range_m is None  # E57 keeps no scanner range


def test_e57_state_two_cells_are_dropped(tmp_path):
    pye57 = pytest.importorskip("pye57")
    from flexdrake import scans

    rng = np.random.default_rng(0)
    xyz = rng.uniform(-3, 3, size=(300, 3))
    state = np.zeros(300, np.int8)
    state[:50] = 1  # direction only
    state[50:80] = 2  # nothing valid
    xyz[:50] *= 7.0  # a direction of any length: normalised on read
    e = pye57.E57(str(tmp_path / "s.e57"), mode="w")
    e.write_scan_raw(
        {
            "cartesianX": xyz[:, 0],
            "cartesianY": xyz[:, 1],
            "cartesianZ": xyz[:, 2],
            "cartesianInvalidState": state,
        },
        name="s",
        rotation=np.array([np.cos(0.3), 0.0, 0.0, np.sin(0.3)]),  # 34.4 deg about z
        translation=np.array([1.0, 2.0, 3.0]),
    )
    e.close()
    (r,) = scans.read_scans(tmp_path / "s.e57")
    assert len(r) == 220 and r.n_misses == 50
    a = 0.6
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    d = xyz[:50] / np.linalg.norm(xyz[:50], axis=1, keepdims=True)
    np.testing.assert_allclose(r.miss_directions, d @ R.T, atol=1e-5)
    np.testing.assert_allclose(r.scanner_position_W, [1.0, 2.0, 3.0])


def test_virtual_scanner_records_misses_and_keeps_the_point_count():
    from flexdrake.scans.scene import test_field_scene
    from flexdrake.scans.virtual import VirtualScanConfig, generate_test_field, scan

    cfg = VirtualScanConfig(h_step_deg=3.0, v_step_deg=3.0, dropout_fraction=0.05)
    (c,) = scan(test_field_scene(), [[-1.5, -1.0, 1.5]], cfg, seed=1)
    rows, cols = c.grid_shape
    # every ray is either a point or a no-return ray, exactly once
    assert len(c) + c.n_misses == rows * cols
    cells = np.concatenate([c.grid_index, c.miss_grid_index])
    assert len(np.unique(cells[:, 0] * cols + cells[:, 1])) == rows * cols
    assert np.all(c.miss_directions[c.miss_directions[:, 2] > 0.99][:, 2] > 0)  # the zenith
    assert c.max_range_m == cfg.max_range_m
    clouds = generate_test_field(20_000, seed=2)
    assert sum(len(x) for x in clouds) == 20_000
    assert all(x.n_misses > 0 for x in clouds)


def test_test_field_sky_over_walls_is_known_free():
    """The committed test field (no ceiling): with its no-return rays the space above the
    walls near the stations is known free; the points alone leave it unknown."""
    from flexdrake import scans
    from flexdrake.occupancy.map import from_clouds

    clouds = scans.read_scans(ROOT / "scans" / "test_field_small.e57")
    assert all(c.n_misses > 0 for c in clouds)
    with_misses = from_clouds(clouds).grid()
    without = from_clouds(clouds, OccupancyConfig(miss_range_m=0.0)).grid(
        with_misses.lo, with_misses.hi
    )
    for c in clouds:
        s = c.scanner_position_W
        lo, hi = s + np.array([-0.4, -0.4, 1.1]), s + np.array([0.4, 0.4, 2.0])  # z = 2.6 .. 3.5 m
        assert with_misses.fractions(lo, hi)["free"] > 0.95
        assert without.fractions(lo, hi)["unknown"] > 0.9
