"""The range-image visibility carve (flexdrake.occupancy.visibility): the voxels it calls free
are seen, checked by ray casting against the true scene; shadows stay unknown; the steps
are read back from the scan."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexdrake.occupancy.map import FREE, OCCUPIED, UNKNOWN, OccupancyConfig, OccupancyMap
from flexdrake.occupancy.visibility import angular_steps, range_image, seen_free
from flexdrake.scans.scene import Scene, _box
from flexdrake.scans.virtual import VirtualScanConfig, scan


def _room(rng):
    """A closed 5 x 4 x 3 m room (walls 0.2 m) with three random boxes on the floor."""
    s = Scene()
    s["floor"] = _box([-2.7, -2.2, -0.2], [2.7, 2.2, 0.0])
    s["ceiling"] = _box([-2.7, -2.2, 3.0], [2.7, 2.2, 3.2])
    s["wall_0"] = _box([-2.7, 2.0, 0.0], [2.7, 2.2, 3.0])
    s["wall_1"] = _box([-2.7, -2.2, 0.0], [2.7, -2.0, 3.0])
    s["wall_2"] = _box([2.5, -2.0, 0.0], [2.7, 2.0, 3.0])
    s["wall_3"] = _box([-2.7, -2.0, 0.0], [-2.5, 2.0, 3.0])
    boxes = []
    for k in range(3):
        c = rng.uniform([-2.0, -1.5], [2.0, 1.5])
        half = rng.uniform(0.15, 0.4, 2)
        top = rng.uniform(0.3, 1.2)
        lo, hi = np.r_[c - half, 0.0], np.r_[c + half, top]
        s[f"box_{k}"] = _box(lo, hi)
        boxes.append((lo, hi))
    return s, boxes


def _raycaster(scene):
    """An Open3D raycasting scene of every part (the independent geometry)."""
    import open3d as o3d

    rcs = o3d.t.geometry.RaycastingScene()
    for m in scene.values():
        rcs.add_triangles(
            o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
            o3d.core.Tensor(np.asarray(m.faces, np.uint32)),
        )
    return rcs


def _visible(scene, station, points):
    """(k,) bool: whether the segment from the station to each point meets no surface."""
    import open3d as o3d

    rcs = _raycaster(scene)
    d = points - station
    dist = np.linalg.norm(d, axis=1)
    rays = np.hstack([np.broadcast_to(station, d.shape), d / dist[:, None]]).astype(np.float32)
    t = rcs.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    return t > dist - 1e-4


def _surface_distance(scene, points):
    import open3d as o3d

    return _raycaster(scene).compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _voxel_samples(centres, res):
    """(k, 9, 3): the 8 corners and the centre of each voxel."""
    offs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    corners = centres[:, None, :] + 0.5 * res * offs[None]
    return np.concatenate([corners, centres[:, None, :]], axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_seen_free_voxels_are_seen_and_shadows_stay_unknown(seed):
    rng = np.random.default_rng(seed)
    scene, boxes = _room(rng)
    station = np.r_[rng.uniform([-2.0, -1.6], [2.0, 1.6]), 1.5]
    for lo, hi in boxes:  # the tripod stands clear of the boxes
        if np.all(station[:2] > lo[:2] - 0.3) and np.all(station[:2] < hi[:2] + 0.3):
            station[:2] = [2.2, 1.7]
    cfg = VirtualScanConfig(h_step_deg=2.0, v_step_deg=2.0, dropout_fraction=0.0, v_min_deg=-89)
    (cloud,) = scan(scene, [station], cfg, seed=seed)
    res = 0.1
    plain = OccupancyMap(OccupancyConfig(resolution_m=res, hit_fill=False, seen_free=False))
    plain.insert_cloud(cloud)
    seen = OccupancyMap(OccupancyConfig(resolution_m=res, hit_fill=False))
    seen.insert_cloud(cloud)
    lo, hi = np.array([-2.6, -2.1, -0.1]), np.array([2.6, 2.1, 3.1])
    g0, g1 = plain.grid(lo, hi), seen.grid(lo, hi)
    new = (g1.state == FREE) & (g0.state != FREE)
    assert np.all(g1.state[g0.state == OCCUPIED] == OCCUPIED)  # never un-occupied
    centres = g1.centres(new)
    samples = _voxel_samples(centres, res).reshape(-1, 3)
    vis = _visible(scene, station, samples).reshape(-1, 9)
    # every corner and the centre of every voxel it calls free is in the station's sight
    assert vis.all(), f"{(~vis.all(axis=1)).sum()} of {len(vis)} carved voxels not seen"
    # and no free voxel reaches into a box (the boxes' insides are never seen)
    free_c = g1.centres(g1.state == FREE)
    for blo, bhi in boxes:
        inside = np.all((free_c > blo + 0.5 * res) & (free_c < bhi - 0.5 * res), axis=1)
        assert not inside.any()
    # a voxel hidden from the station at all its corners and centre stays unknown
    all_c = g1.centres(np.ones(g1.dims, bool))
    hid = ~_visible(scene, station, _voxel_samples(all_c, res).reshape(-1, 3)).reshape(-1, 9)
    hidden = hid.all(axis=1) & np.all((all_c > lo + res) & (all_c < hi - res), axis=1)
    inside_any = np.zeros(len(all_c), bool)
    for blo, bhi in boxes:
        inside_any |= np.all((all_c > blo) & (all_c < bhi), axis=1)
    hidden &= ~inside_any
    assert hidden.sum() > 0
    assert np.all(g1.classify(all_c[hidden]) != FREE)
    # of the voxels the station sees whole, away from every surface by more than the
    # footprint's widening (two 3 deg pixels at up to 4.5 m), it leaves almost none unknown
    whole = (~hid).all(axis=1) & np.all((all_c > lo + res) & (all_c < hi - res), axis=1)
    near = np.asarray(_surface_distance(scene, all_c[whole])) < 0.45
    sel = np.flatnonzero(whole)[~near]
    u0 = np.mean(g0.classify(all_c[sel]) == UNKNOWN)
    u1 = np.mean(g1.classify(all_c[sel]) == UNKNOWN)
    print(f"unknown among wholly seen voxels: rays {u0:.4f}, with the image {u1:.4f}")
    assert u1 <= 0.5 * u0 and u1 < 0.01


def test_steps_are_read_back_from_the_grid_and_without_it():
    rng = np.random.default_rng(3)
    scene, _ = _room(rng)
    cfg = VirtualScanConfig(h_step_deg=1.2, v_step_deg=0.8, dropout_fraction=0.0)
    (cloud,) = scan(scene, [[0.1, 0.2, 1.4]], cfg)
    e, a = angular_steps(cloud.points, cloud.scanner_position_W, cloud.grid_index)
    assert math.degrees(e) == pytest.approx(0.8, rel=0.02)
    assert math.degrees(a) == pytest.approx(1.2, rel=0.02)
    e2, a2 = angular_steps(cloud.points, cloud.scanner_position_W)
    assert 0.5 <= math.degrees(e2) <= 1.3 and e2 == a2
    im = range_image(cloud.points, cloud.scanner_position_W, cloud.grid_index)
    # every pixel inside the field of view holds a return (pixels are 1.5 steps)
    rows = np.flatnonzero((im.r_min > 0).any(axis=1))
    assert (im.r_min[rows[1:-1]] > 0).mean() > 0.999


def test_a_voxel_behind_a_return_or_holding_one_is_not_seen_free():
    # a wall at x = 3 m seen on a 1 deg grid from the origin
    az = np.radians(np.arange(-20, 20.5, 1.0))
    el = np.radians(np.arange(-20, 20.5, 1.0))
    A, E = np.meshgrid(az, el)
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    P = d * (3.0 / d[:, 0])[:, None]
    im = range_image(P, np.zeros(3), None)
    res = 0.05
    hd = 0.5 * math.sqrt(3) * res
    xs = np.array([1.0, 2.0, 2.9, 2.96, 3.0, 3.2])
    C = np.column_stack([xs, np.full(6, 0.1), np.full(6, -0.05)])
    free = seen_free(im, C, hd, 0.02)
    assert free.tolist() == [True, True, True, False, False, False]
    # outside the scanned field of view: never free
    assert not seen_free(im, np.array([[1.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), hd, 0.02).any()


def test_marched_rays_stop_no_later_than_octomaps_castray():
    import pyoctomap

    from flexdrake.occupancy.raymarch import hit_grid, march

    rng = np.random.default_rng(5)
    r = 0.05
    # a few random walls of points (planes with holes) around a station
    P = []
    for _ in range(6):
        c = rng.uniform(-2, 2, 3)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        u = np.cross(n, [0.3, 0.1, 1.0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        ab = rng.uniform(-0.8, 0.8, (3000, 2))
        P.append(c + ab[:, :1] * u + ab[:, 1:] * v)
    P = np.vstack(P)
    s = np.array([0.05, -0.02, 0.01])
    tree = pyoctomap.OcTree(r)
    tree.insertPointCloud(np.ascontiguousarray(P), s)
    D = rng.normal(size=(3000, 3))
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    limit, reach = 4.0, 4.1
    hg = hit_grid(np.floor(P / r).astype(np.int64), r, 10**8)
    got = march(hg, r, s, D, reach, limit)
    back = r * (0.5 * math.sqrt(3) + 1.0)
    end = np.zeros(3)
    short = []
    for i in range(len(D)):
        if tree.castRay(s, D[i], end, True, reach):
            ref = min(limit, math.dist(s, end) - back)
            # never clears further than castRay's rule ...
            assert got[i] <= ref + 1e-9
            short.append(ref - got[i])
    # ... and mostly within two voxels of it (it stops also beside a return, and
    # counts a return whose voxel OctoMap's log-odds later called free)
    assert len(short) > 300
    assert np.median(short) <= 2.0 * r and np.mean(np.array(short) <= 3.0 * r) > 0.75
    # the marched length never reaches a voxel that holds a return
    for i in rng.choice(len(D), 300, replace=False):
        ts = np.arange(0.0, max(got[i], 0.0), 0.005)
        keys = np.floor((s + D[i] * ts[:, None]) / r).astype(np.int64)
        held = set(map(tuple, np.floor(P / r).astype(np.int64)))
        assert not any(tuple(k) in held for k in keys)
