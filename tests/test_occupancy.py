"""Occupancy: known free, occupied and unknown space from the scanners' rays (OctoMap), the
exact unknown-space field, and scan coverage."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.errors import InputError, SpecError
from flexdrake.occupancy.coverage import coverage, parse_region
from flexdrake.occupancy.map import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyConfig,
    OccupancyMap,
)
from flexdrake.world.unknown import unknown_field


def _sphere_points(centre, radius, n, rng):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre) + radius * d


def _shell_map(rng, station=(0.1, 0.2, 0.3), radius=1.5, res=0.05):
    m = OccupancyMap(OccupancyConfig(resolution_m=res, padding_m=0.6))
    m.insert(_sphere_points(station, radius, 60_000, rng), station)
    return m


def test_shell_inside_free_surface_occupied_outside_unknown():
    rng = np.random.default_rng(0)
    station = np.array([0.1, 0.2, 0.3])
    g = _shell_map(rng, station).grid()
    inner = _sphere_points(station, 1.0, 500, rng)
    outer = _sphere_points(station, 1.9, 500, rng)
    assert np.all(g.classify(inner) == FREE)
    assert np.all(g.classify(outer) == UNKNOWN)
    shell = _sphere_points(station, 1.5, 500, rng)
    assert np.mean(g.classify(shell) == OCCUPIED) > 0.9
    # far outside the grid: unknown, never free
    assert np.all(g.classify(np.array([[50.0, 0, 0], [0, -1e4, 3]])) == UNKNOWN)


def test_shadow_behind_an_obstacle_is_unknown_until_a_second_station_sees_it():
    # a wall of points at x = 1 (y, z in [-0.5, 0.5]) in front of a far wall at x = 3
    ys, zs = np.meshgrid(np.linspace(-0.5, 0.5, 101), np.linspace(-0.5, 0.5, 101))
    near = np.column_stack([np.full(ys.size, 1.0), ys.ravel(), zs.ravel()])
    ys2, zs2 = np.meshgrid(np.linspace(-3, 3, 301), np.linspace(-3, 3, 301))
    far = np.column_stack([np.full(ys2.size, 3.0), ys2.ravel(), zs2.ravel()])
    s1 = np.array([0.0, 0.0, 0.0])
    # station 1 sees the near wall and the far wall around it
    d = far - s1
    t = 1.0 / d[:, 0]
    hidden = (np.abs(t * d[:, 1]) <= 0.5) & (np.abs(t * d[:, 2]) <= 0.5)
    m = OccupancyMap(OccupancyConfig(resolution_m=0.05))
    m.insert(np.vstack([near, far[~hidden]]), s1)
    behind = np.array([[2.8, 0.0, 0.0], [2.5, 0.1, -0.1]])
    lo, hi = np.array([-0.5, -3.5, -3.5]), np.array([3.5, 3.5, 3.5])
    g = m.grid(lo, hi)
    assert np.all(g.classify(behind) == UNKNOWN)
    assert np.all(g.classify(np.array([[0.5, 0.0, 0.0], [2.0, 1.5, 0.0]])) == FREE)
    # a second station beside the near wall sees behind it: the map updates
    s2 = np.array([2.0, 0.6, 0.0])
    m.insert(far[np.abs(far[:, 1]) < 1.0], s2)
    g2 = m.grid(lo, hi)
    assert np.all(g2.classify(behind) == FREE)


def test_unknown_field_lower_bound_holds_and_is_exact_on_nodes():
    rng = np.random.default_rng(2)
    g = _shell_map(rng, res=0.1).grid()
    f = unknown_field(g)
    r = g.resolution_m
    C = g.centres(g.unknown_mask())

    def exact(x):  # unsigned distance to the union of unknown cubes (0 inside)
        d = np.maximum(np.abs(x[None, :] - C) - r / 2, 0.0)
        return np.sqrt((d**2).sum(axis=1)).min()

    x = rng.uniform(g.lo, g.hi, (300, 3))
    lo, _hi = f.bounds(x)
    ex = np.array([exact(p) for p in x])
    inside = g.classify(x) == UNKNOWN
    assert np.all(lo[inside] <= 1e-5)
    assert np.all(lo <= ex + 1e-5)  # never above the truth
    outside = ~inside & (ex > 0)
    assert np.median(ex[outside] - lo[outside]) < 0.5 * r  # and not loose
    # on grid nodes (voxel corners) the field is exact
    ijk = rng.integers(0, np.array(g.dims), (200, 3))
    nodes = g.lo + ijk * r
    lo_n, _ = f.bounds(nodes + 1e-9)
    ex_n = np.array([exact(p) for p in nodes])
    out_n = ex_n > 1e-9
    np.testing.assert_allclose(lo_n[out_n], ex_n[out_n], atol=1e-4)
    # outside the grid everything is unknown: the lower bound is -inf
    lo_far, _ = f.bounds(np.array([[100.0, 0, 0]]))
    assert lo_far[0] == -np.inf


def test_floor_rule_leaves_out_unknown_below_z_min():
    rng = np.random.default_rng(3)
    g = _shell_map(rng).grid()
    below = g.lo[2] + 0.2
    assert g.unknown_mask().sum() > g.unknown_mask(z_min=below).sum()
    f = unknown_field(g, z_min=below)
    lo, _ = f.bounds(np.array([[0.1, 0.2, g.lo[2] + 0.01]]))
    assert lo[0] > 0  # the unknown voxel there is exempt


def test_mark_free_clears_unknown_in_spheres_and_keeps_occupied():
    rng = np.random.default_rng(4)
    station = np.array([0.1, 0.2, 0.3])
    g = _shell_map(rng, station).grid()
    p = station + np.array([1.8, 0.0, 0.0])  # unknown, outside the shell
    assert g.classify(p[None])[0] == UNKNOWN
    occ_before = int((g.state == OCCUPIED).sum())
    n = g.mark_free(p[None], np.array([0.2]))
    assert n > 0
    assert g.classify(p[None])[0] == FREE
    assert int((g.state == OCCUPIED).sum()) == occ_before
    # every voxel that meets the sphere is now known (free or occupied)
    probe = _sphere_points(p, 0.19, 300, rng)
    assert np.all(g.classify(probe) != UNKNOWN)


def test_coverage_of_the_occluded_pocket_and_a_station_that_reveals_it():
    from flexdrake.scans.pocket import pocket_test_field
    from flexdrake.scans.scene import DEFAULT_STATIONS
    from flexdrake.scans.virtual import VirtualScanConfig, scan

    scene, plo, phi = pocket_test_field()
    clouds = scan(scene, DEFAULT_STATIONS, VirtualScanConfig(target_points=100_000))
    m = OccupancyMap()
    for c in clouds:
        m.insert_cloud(c)
    g = m.grid()
    inner_lo, inner_hi = plo + 0.05, phi - np.array([0.05, 0.05, 0.3])
    res = coverage(g, inner_lo, inner_hi)
    assert res.unknown_fraction == 1.0 and res.free_fraction == 0.0
    room = coverage(g, [-2.4, -2.4, 0.0], [2.4, 2.4, 2.0], samples=1000)
    assert 0 < room.unknown_fraction < 0.2
    assert room.free_fraction > 0.7
    assert room.suggested_station_m is not None and room.revealed_volume_m3 > 0
    d = room.to_dict()
    assert d["status"] == "ok" and list(d)[:2] == ["status", "reason"]
    # the suggestion stands in known free space, and the fractions add up
    assert g.classify(np.array([room.suggested_station_m]))[0] == FREE
    assert abs(room.free_fraction + room.occupied_fraction + room.unknown_fraction - 1) < 1e-9


def test_bad_inputs_name_the_field():
    with pytest.raises(SpecError, match="resolution_m"):
        OccupancyConfig(resolution_m=0.0).validate()
    with pytest.raises(SpecError, match="prob_hit"):
        OccupancyConfig(prob_hit=1.5).validate()
    m = OccupancyMap()
    with pytest.raises(InputError, match="station"):
        m.insert(np.zeros((3, 3)), [np.nan, 0, 0])
    with pytest.raises(InputError, match="nothing inserted"):
        m.grid()
    with pytest.raises(InputError, match="region"):
        parse_region([0, 0, 0, 1, 1])
    with pytest.raises(InputError, match="X1 > X0"):
        parse_region([0, 0, 0, -1, 1, 1])
    # a 10 km cloud does not allocate a giant grid
    m.insert(np.array([[1e4, 0, 0]]), [0, 0, 0])
    with pytest.raises(InputError, match="exceeds"):
        m.grid()


def test_hit_fill_closes_the_gaps_between_coarse_rays_but_not_across_a_depth_jump():
    from flexdrake.scans import PointCloud

    # a coarse grid scan (3 deg steps) of a wall 4 m away, and a near box in one corner
    s = np.array([0.0, 0.0, 0.0])
    az = np.radians(np.arange(-30, 31, 3.0))
    el = np.radians(np.arange(-30, 31, 3.0))
    A, E = np.meshgrid(az, el)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    rng_m = np.where((A > 0.3) & (E > 0.3), 1.0, 4.0).reshape(-1)  # the near box
    t = rng_m / d[:, 0]
    P = s + d * t[:, None]
    rows, cols = np.meshgrid(np.arange(len(el)), np.arange(len(az)), indexing="ij")
    cloud = PointCloud(P, scanner_position_W=s, grid_index=np.c_[rows.ravel(), cols.ravel()])
    filled = cloud.filled_points()
    assert len(filled) > 3 * len(P)
    # midpoints lie on the surfaces: at x = 4 (the wall) or x = 1 (the box), never between
    x = filled[:, 0]
    assert np.all(np.isclose(x, 4.0, atol=0.05) | np.isclose(x, 1.0, atol=0.05))
    # the map with the fill knows more free space between the rays at 3.5 m
    # (the range-image carve off on both sides: it would close these gaps too)
    plain = OccupancyMap(OccupancyConfig(hit_fill=False, seen_free=False))
    plain.insert_cloud(cloud)
    fill = OccupancyMap(OccupancyConfig(seen_free=False))
    fill.insert_cloud(cloud)
    lo, hi = np.array([3.4, -1.0, -1.0]), np.array([3.6, 1.0, 1.0])
    box = (lo, hi)
    f_plain = plain.grid(*box).fractions(lo, hi)["free"]
    f_fill = fill.grid(*box).fractions(lo, hi)["free"]
    assert f_fill > f_plain + 0.1
