"""The exact second opinion (flexdrake.world.exact) against known geometry: a box room of
solid walls and random configurations, and unknown voxels against a brute-force distance.

It never calls free what the exact verifier (sampled, >= the truth) finds below the margin,
and it frees every configuration whose leaf spheres the analytic distances prove free where
the field's between-node bound had lost it."""

from __future__ import annotations

import math
import types

import numpy as np
import pytest
from trimesh.transformations import translation_matrix

from flexdrake.environment import Environment
from flexdrake.occupancy.voxels import FREE, OCCUPIED, UNKNOWN, VoxelGrid
from flexdrake.world import WorldConfig, build_world
from flexdrake.world.exact import env_lower, sphere_lower, unknown_distance

H = 0.05  # a coarse grid: its half cell diagonal (43 mm) exceeds the 20 mm margin
#: the room: a floor slab and four solid walls (lo, hi) boxes, metres
BOXES = [
    ((-1.6, -1.6, -0.1), (1.6, 1.6, 0.0)),
    ((-1.6, -1.6, 0.0), (-1.5, 1.6, 2.0)),
    ((1.5, -1.6, 0.0), (1.6, 1.6, 2.0)),
    ((-1.5, -1.6, 0.0), (1.5, -1.5, 2.0)),
    ((-1.5, 1.5, 0.0), (1.5, 1.6, 2.0)),
]


@pytest.fixture(scope="module")
def room():
    from flexdrake.robot import build

    robot = build()
    env = Environment()
    for i, (lo, hi) in enumerate(BOXES):
        lo, hi = np.array(lo), np.array(hi)
        env.add_box(f"box_{i}", hi - lo, X_WP=translation_matrix(0.5 * (lo + hi)))
    return robot, build_world(robot, env, config=WorldConfig(grid_m=H))


def _box_distance(P, lo, hi):
    """Signed distance from points P (..., 3) to the box [lo, hi] (negative inside)."""
    lo, hi = np.asarray(lo), np.asarray(hi)
    out = np.maximum(lo - P, P - hi)
    outside = np.linalg.norm(np.maximum(out, 0.0), axis=-1)
    return np.where(out.max(axis=-1) > 0, outside, out.max(axis=-1))


def _analytic(world, P, floor):
    """Signed distance of points P (n, 3) to the room (the crawler's points: the room above
    the floor band)."""
    z = world.floor_z
    d = np.full(len(P), np.inf)
    for lo, hi in BOXES:
        if hi[2] > z:
            lo_c = (lo[0], lo[1], max(lo[2], z))
            d = np.where(floor, np.minimum(d, _box_distance(P, lo_c, hi)), d)
        d = np.where(floor, d, np.minimum(d, _box_distance(P, lo, hi)))
    return d


def _leaves(world, q):
    t = world.tree
    leaves = np.flatnonzero(t.leaf)
    lk = t.link[leaves]
    R, p = world.kin.poses(q[None])
    c = np.einsum("nij,nj->ni", R[0, lk], t.centre_L[leaves]) + p[0, lk]
    return c, t.radius[leaves], world._node_floor[leaves]


def _leaf_bound(world, Q):
    """(m,) min over the leaf spheres of (analytic centre distance - radius)."""
    out = []
    for q in Q:
        c, r, floor = _leaves(world, q)
        out.append(float((_analytic(world, c, floor) - r).min()))
    return np.array(out)


def _near_the_wall(world, robot, rng, n):
    """Random postures, the crawler moved along +x so that the leaf spheres' analytic bound
    is a few mm above the margin, set by the wall at x = 1.5 (1.5 - max(x + r) - target):
    where the field's bound loses."""
    ix = robot.index("crawler_x")
    out = []
    while len(out) < n:
        q = robot.random_q(rng, 0.3)
        if robot.limit_violation(q) > 1e-9:
            continue
        c, r, floor = _leaves(world, q)
        target = world.margin_m + rng.uniform(0.0005, 0.02)
        s = 1.5 - float((c[:, 0] + r).max()) - target
        got = float((_analytic(world, c + np.array([s, 0.0, 0.0]), floor) - r).min())
        if abs(got - target) > 1e-9:  # another wall (or the floor) is nearer
            continue
        q = q.copy()
        q[ix] += s
        out.append(q)
    return np.array(out)


def test_sphere_near_a_wall_between_cell_centres(room):
    """Points at known distances from a wall, between the grid's nodes: the field's bound
    loses up to half a cell diagonal, the exact distance does not."""
    _, world = room
    rng = np.random.default_rng(0)
    n = 400
    d_true = rng.uniform(0.005, 0.08, n)
    # the wall's face x = 1.5; y, z in the middle of the field's cells
    o = world.field.origin
    y = o[1] + H * (np.floor((rng.uniform(-1, 1, n) - o[1]) / H) + 0.5)
    z = o[2] + H * (np.floor((rng.uniform(0.5, 1.5, n) - o[2]) / H) + 0.5)
    P = np.column_stack([1.5 - d_true, y, z])
    floor = np.zeros(n, bool)
    r = rng.uniform(0.0, 0.03, n)
    field_lb = world.field.bounds(P)[0] - r
    exact = sphere_lower(world, P, r, floor, 0.1)
    np.testing.assert_allclose(exact, d_true - r, atol=1e-4)
    assert np.all(exact <= d_true - r + 1e-9)  # a lower bound
    assert np.all(field_lb <= d_true - r + 1e-6)
    lost = field_lb < exact - 0.01
    assert lost.sum() > n // 4  # the field loses > 10 mm for many of them


def test_second_opinion_sound_and_frees_what_the_field_lost(room):
    robot, world = room
    rng = np.random.default_rng(3)
    Q = np.vstack(
        [_near_the_wall(world, robot, rng, 8)] + [robot.random_q(rng, 0.4)[None] for _ in range(20)]
    )
    Q = Q[robot.limit_violation(Q) <= 1e-9]
    margin = world.margin_m
    R, p = world.kin.poses(Q)
    field_only, _, _ = world._env(R, p, decide=True, horizon=0.0)
    many = world.check_many(Q)
    leaf = _leaf_bound(world, Q)
    e = env_lower(world, R, p)
    # never above the leaf spheres' analytic bound... unless a coarser sphere proved more:
    # what it says is a lower bound on the verifier's sampled clearance (>= the truth)
    free = np.flatnonzero(many.env_clearance_m >= margin)
    assert len(free) >= 8
    for i in free:
        v = world.verify(Q[i])
        assert v.env_clearance_m >= margin - 1e-9, (i, v.env_clearance_m)
        assert e[i] <= v.env_clearance_m + 1e-6
    # frees every configuration the analytic leaf bound proves free (with f32 slack) but the
    # field's bound did not
    lost = (field_only < margin) & (leaf >= margin + 1e-4)
    assert lost.sum() >= 2, (lost.sum(), len(Q))
    assert np.all(many.env_clearance_m[lost] >= margin)
    # ... and check() agrees with check_many (verdicts and the environment part)
    for i in np.flatnonzero(lost)[:5]:
        rep = world.check(Q[i])
        assert rep.env_clearance_m >= margin
        assert (rep.status == "ok") == (many.statuses[i] == "ok")
    # the analytic leaf bound is a lower bound for every row proven colliding by the exact
    # opinion: below the margin
    col = (many.env_clearance_m < margin) & (field_only < margin)
    assert np.all(leaf[col] < margin + 1e-4)


def _grid(rng):
    state = rng.choice([UNKNOWN, FREE, OCCUPIED], size=(14, 12, 10), p=[0.1, 0.8, 0.1])
    state[3:9, 3:9, 2:8] = FREE  # a free pocket
    return VoxelGrid(np.array([0.3, -0.2, -0.1]), 0.05, state.astype(np.uint8))


def _brute(grid, P, z_min=None):
    unk = grid.unknown_mask(z_min)
    idx = np.argwhere(unk)
    lo = grid.lo + idx * grid.resolution_m
    hi = lo + grid.resolution_m
    gap = np.maximum(np.maximum(lo[None] - P[:, None], P[:, None] - hi[None]), 0.0)
    d = np.sqrt((gap**2).sum(axis=2)).min(axis=1)
    inside = np.all((P > grid.lo) & (P < grid.hi), axis=1)
    box = np.minimum((P - grid.lo).min(axis=1), (grid.hi - P).min(axis=1))
    return np.minimum(d, np.where(inside, box, 0.0))


@pytest.mark.parametrize("floor_rule", [False, True])
def test_unknown_distance_matches_brute_force(floor_rule):
    rng = np.random.default_rng(7)
    grid = _grid(rng)
    z_floor = 0.07
    world = types.SimpleNamespace(unknown_grid=grid, unknown_field=object(), floor_z=z_floor)
    P = rng.uniform(grid.lo - 0.05, grid.hi + 0.05, (3000, 3))
    floor = np.full(len(P), floor_rule)
    reach = rng.uniform(0.01, 0.2, len(P))
    got = unknown_distance(world, P, floor, reach)
    truth = _brute(grid, P, z_floor if floor_rule else None)
    assert np.all(got <= truth + 1e-9)  # a lower bound
    np.testing.assert_allclose(got, np.minimum(truth, got), atol=1e-8)
    near = truth < reach
    assert near.sum() > 300
    np.testing.assert_allclose(got[near], truth[near], atol=1e-8)  # exact within reach
    assert np.all(got[~near] >= reach[~near] - 1e-8)
    # no unknown space: +inf
    none = types.SimpleNamespace(unknown_grid=None, unknown_field=None, floor_z=0.0)
    assert np.all(np.isinf(unknown_distance(none, P[:5], floor[:5], reach[:5])))
    assert math.isfinite(float(got.max()))
