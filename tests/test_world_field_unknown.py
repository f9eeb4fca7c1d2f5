"""The fast unknown-space field and known-free carve against independent computations:
scipy's full distance transform, brute-force distances to every voxel box, and the
sphere-by-sphere carve."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from flexdrake.occupancy.map import FREE, OCCUPIED, UNKNOWN, VoxelGrid
from flexdrake.world.field import F32_EPS_M
from flexdrake.world.lattice import edt
from flexdrake.world.unknown import far_gap_m, unknown_field, unknown_on_lattice, window_sq_edt


def test_edt_matches_scipy():
    rng = np.random.default_rng(0)
    m = rng.uniform(size=(23, 17, 31)) < 0.01
    want = ndimage.distance_transform_edt(~m, sampling=0.025)
    np.testing.assert_allclose(edt(m, 0.025), want, rtol=1e-6, atol=1e-7)
    assert np.isinf(edt(np.zeros((3, 4, 5), bool), 0.1)).all()


@pytest.mark.parametrize("w", [3, 9, 12])
def test_window_edt_is_exact_within_its_window_and_capped_beyond(w):
    rng = np.random.default_rng(w)
    m = rng.uniform(size=(40, 33, 29)) < 0.002
    m[0, 0, 0] = True
    sq = window_sq_edt(m, w).astype(np.int64)
    want = np.rint(ndimage.distance_transform_edt(~m) ** 2).astype(np.int64)
    near = want <= w * w
    np.testing.assert_array_equal(sq[near], want[near])
    assert np.all(sq[~near] == w * w + 1)


def _grid(rng, shape=(14, 12, 10), res=0.1):
    state = np.full(shape, FREE, np.uint8)
    state[rng.uniform(size=shape) < 0.25] = UNKNOWN
    state[rng.uniform(size=shape) < 0.05] = OCCUPIED
    state[:4, :, :] = UNKNOWN  # a thick unknown slab: nodes deep inside
    state[5:11, 4:9, 3:8] = FREE  # a free pocket: nodes far from unknown space
    return VoxelGrid(np.array([-0.3, 0.2, -0.1]), res, state)


def _truth(grid, P, z_min=None):
    """Signed distance from the points P (n, 3) to the unknown voxels (and everything outside
    the grid), by brute force over every voxel box."""
    unk = grid.unknown_mask(z_min)
    s = grid.resolution_m

    def box_dist(C):
        out = np.empty(len(P))
        for a in range(0, len(P), 1000):
            gap = np.maximum(np.abs(P[a : a + 1000, None, :] - C[None, :, :]) - s / 2, 0.0)
            out[a : a + 1000] = np.sqrt((gap**2).sum(axis=2)).min(axis=1)
        return out

    lo, hi = grid.lo, grid.hi
    inside_box = np.all((P > lo) & (P < hi), axis=1)
    d_out = np.where(inside_box, np.minimum((P - lo).min(axis=1), (hi - P).min(axis=1)), 0.0)
    d_unk = np.minimum(box_dist(grid.centres(unk)), d_out)
    depth = box_dist(grid.centres(~unk))
    return np.where(d_unk > 1e-9, d_unk, -np.where(depth > 1e-9, depth, 0.0))


@pytest.mark.parametrize(
    "h, shift, extra, z_min, far_nodes",
    [
        (0.05, (-3, -4, -5), (6, 5, 7), None, True),  # lattice beyond the grid on every side
        (0.05, (2, 3, 4), (-5, -4, -6), None, True),  # lattice inside it: extension needed
        (0.05, (-1, 0, 1), (0, 2, -12), 0.05, False),  # the floor rule, a slab of the grid
        (0.1, (-2, -1, 0), (1, 2, 3), None, False),  # one node per voxel
        (0.025, (-1, -2, -3), (1, 0, -16), None, True),  # four nodes per voxel
    ],
)
def test_unknown_on_lattice_bounds_hold_and_are_exact_near_unknown(
    h, shift, extra, z_min, far_nodes
):
    rng = np.random.default_rng(7)
    grid = _grid(rng)
    unk = unknown_field(grid, z_min=z_min)
    origin = grid.lo + h * np.array(shift)
    dims = np.rint((grid.hi - grid.lo) / h).astype(int) + 1 - np.array(shift) + np.array(extra)
    exact_m = 0.12
    lo, hi, ex = unknown_on_lattice(unk, grid, origin, h, dims, z_min, exact_m)
    assert ex >= exact_m
    ijk = np.argwhere(np.ones(tuple(dims), bool))
    P = origin + h * ijk
    true = _truth(grid, P, z_min)
    lo, hi = lo.reshape(-1).astype(float), hi.reshape(-1).astype(float)
    assert np.all(lo <= true + 1e-9) and np.all(true <= hi + 1e-9)
    near = (true >= 0) & (true <= ex - 1e-6)
    assert near.sum() > 100
    np.testing.assert_allclose(lo[near], true[near] - F32_EPS_M, atol=1e-6)
    np.testing.assert_allclose(hi[near], true[near] + F32_EPS_M, atol=1e-6)
    far = true > ex
    assert far.sum() > 10 or not far_nodes
    assert np.all(hi[far] - lo[far] <= far_gap_m(grid, h) + 1e-6)
    assert np.any(true < -0.12)  # nodes deep inside unknown space are covered too


def _mark_free_reference(grid, centres, radii):
    """The sphere-by-sphere carve (the exact sphere-box test, one sphere at a time)."""
    r = grid.resolution_m
    changed = 0
    for ci, ri in zip(centres, radii, strict=True):
        a = np.clip(np.floor((ci - ri - grid.lo) / r).astype(int), 0, grid.dims)
        b = np.clip(np.floor((ci + ri - grid.lo) / r).astype(int) + 1, 0, grid.dims)
        if np.any(b <= a):
            continue
        ix = [np.arange(a[k], b[k]) for k in range(3)]
        lo_c = [grid.lo[k] + ix[k] * r for k in range(3)]
        d2 = [
            np.maximum(np.maximum(lo_c[k] - ci[k], ci[k] - (lo_c[k] + r)), 0.0) ** 2
            for k in range(3)
        ]
        meet = (d2[0][:, None, None] + d2[1][None, :, None] + d2[2][None, None, :]) <= ri**2
        block = grid.state[a[0] : b[0], a[1] : b[1], a[2] : b[2]]
        sel = meet & (block == UNKNOWN)
        changed += int(sel.sum())
        block[sel] = FREE
    return changed


def test_vectorised_mark_free_matches_the_sphere_by_sphere_carve():
    rng = np.random.default_rng(3)
    g1 = _grid(rng, shape=(30, 25, 20), res=0.05)
    g2 = VoxelGrid(g1.origin.copy(), g1.resolution_m, g1.state.copy())
    # spheres of many sizes, some poking out of the grid, some wholly outside
    c = rng.uniform(g1.lo - 0.3, g1.hi + 0.3, size=(3000, 3))
    r = rng.uniform(0.0, 0.35, size=3000)
    n_ref = _mark_free_reference(g1, c, r)
    n = g2.mark_free(c, r)
    assert n == n_ref > 0
    np.testing.assert_array_equal(g1.state, g2.state)
    assert np.count_nonzero(g2.state == OCCUPIED) == np.count_nonzero(
        _grid(np.random.default_rng(3), shape=(30, 25, 20), res=0.05).state == OCCUPIED
    )
    assert g2.mark_free(c, r) == 0  # nothing left to carve there


def test_far_gap_is_the_nearest_corner_twice():
    g = VoxelGrid(np.zeros(3), 0.05, np.zeros((2, 2, 2), np.uint8))
    assert far_gap_m(g, 0.025) == pytest.approx(2 * math.sqrt(3) * 0.025 + 4 * F32_EPS_M)
    assert far_gap_m(g, 0.05) == pytest.approx(4 * F32_EPS_M)


def test_world_merge_with_band_nodes_merged_away_is_identical_to_exact_room_field():
    """The world skips the room's exact distances at band nodes where unknown space is nearer:
    its merged fields equal those merged from fully exact room fields, node for node."""
    import trimesh

    from flexdrake.environment import Environment
    from flexdrake.robot import build
    from flexdrake.scans import PointCloud
    from flexdrake.world import WorldConfig, build_world
    from flexdrake.world.field import build_field
    from flexdrake.world.unknown import _merged, exact_range_m
    from flexdrake.world.world import _field_part, _floor_cut

    rng = np.random.default_rng(0)
    station = np.array([0.0, 0.0, 1.2])
    d = rng.normal(size=(60_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dome = station + 2.0 * d
    dome = dome[dome[:, 2] > 0.0]
    r = 2.0 * np.sqrt(rng.uniform(0, 1, 60_000))
    a = rng.uniform(0, 2 * np.pi, 60_000)
    floor = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(60_000)])
    env = Environment()
    # an open surface (a scan mesh is one): a floor sheet and a wall sheet
    sheet = trimesh.Trimesh(
        [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]], [[0, 1, 2], [0, 2, 3]]
    )
    env.add_mesh("floor", sheet, kind="scan")
    wall = trimesh.Trimesh(
        [[1.5, -1, 0], [1.5, 1, 0], [1.5, 1, 1.5], [1.5, -1, 1.5]], [[0, 1, 2], [0, 2, 3]]
    )
    env.add_mesh("wall", wall, kind="scan")
    env.add_rays([PointCloud(np.vstack([dome, floor]), scanner_position_W=station)])
    robot = build()
    config = WorldConfig(grid_m=0.05)
    world = build_world(robot, env, config=config)
    assert all(p.sign == "surface" for p in world.parts)
    info = world._room_field.info
    assert info["band_nodes_merged_away"] > 0
    fparts = [_field_part(p) for p in world.parts]
    room = world._room_field
    full = build_field(
        fparts,
        config.grid_m,
        world.band_m,
        world.band_m + 2 * config.grid_m,
        max_nodes=config.max_nodes,
        cover=(world.unknown_grid.lo, world.unknown_grid.hi),
        align_m=world.unknown_grid.resolution_m,
    )
    assert full.dims == room.dims and np.allclose(full.origin, room.origin)
    assert full.info["band_nodes"] == info["band_nodes"] + info["band_nodes_merged_away"]
    exact = exact_range_m(world, config.grid_m)
    merged = _merged(full, world.unknown_field, world.unknown_grid, None, exact)
    np.testing.assert_array_equal(merged.lo, world.field.lo)
    np.testing.assert_array_equal(merged.hi, world.field.hi)
    floor_parts = _floor_cut(fparts, world.floor_z)
    t, fl = world.tree, world._node_floor
    pad = world.band_m + 2 * config.grid_m
    top = float((t.centre_L[fl, 2] + t.radius[fl]).max())
    full_floor = build_field(
        floor_parts,
        config.grid_m,
        world.band_m,
        pad,
        z_range=(-pad, top + pad),
        max_nodes=config.max_nodes,
        cover=(world.unknown_grid.lo, world.unknown_grid.hi),
        align_m=world.unknown_grid.resolution_m,
    )
    assert world._room_floor_field.info["band_nodes_merged_away"] > 0
    grid, z = world.unknown_grid, world.floor_z
    merged = _merged(full_floor, world.floor_unknown_field, grid, z, exact)
    # the world's floor field takes the room field's distances where their closest point lies
    # above the cut (the same triangles, another open3d scene): equal within float32 slack
    assert world._room_floor_field.info["band_nodes_reused"] > 0
    np.testing.assert_allclose(merged.lo, world.floor_field.lo, rtol=0, atol=F32_EPS_M)
    np.testing.assert_allclose(merged.hi, world.floor_field.hi, rtol=0, atol=F32_EPS_M)
