"""check_many's nearest-node bounds (DistanceField.node_bounds): valid against the analytic
signed distance of a box, never tighter than the full trilinear bounds, and check_many gives
the same verdicts with them as with the full bounds everywhere."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.world.field import DistanceField, FieldPart, build_field


def _box_sd(p, c, half):
    q = np.abs(p - c) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def test_node_bounds_hold_the_box_distance_and_are_never_tighter():
    import trimesh

    c, ext = np.array([0.31, -0.12, 0.57]), np.array([0.8, 0.5, 0.6])
    box = trimesh.creation.box(extents=ext).apply_translation(c)
    part = FieldPart("box", np.asarray(box.vertices), np.asarray(box.faces), "solid")
    fld = build_field([part], 0.04, band_m=0.1, pad_m=0.3)
    rng = np.random.default_rng(3)
    x = rng.uniform(c - ext / 2 - 0.25, c + ext / 2 + 0.25, (20_000, 3))  # in the grid
    d = _box_sd(x, c, ext / 2)
    lo_q, hi_q = fld.node_bounds(x)
    lo, hi = fld.bounds(x)
    assert np.all(lo_q <= d + 1e-9) and np.all(d <= hi_q + 1e-9)
    assert np.all(lo_q <= lo + 1e-12) and np.all(hi <= hi_q + 1e-12)
    assert np.mean(hi_q - lo_q) > np.mean(hi - lo)  # looser, as it should be


@pytest.fixture(scope="module")
def world():
    from pydrake.math import RigidTransform

    from flexdrake.environment import Environment
    from flexdrake.robot import build, load_spec
    from flexdrake.world import WorldConfig, build_world

    env = Environment()
    env.add_box("floor", [6, 6, 0.1], RigidTransform([1.0, 0.5, -0.05]))
    env.add_box("post", [0.4, 0.3, 1.0], RigidTransform([2.3, 1.25, 1.9]))
    env.add_box("wall", [0.2, 4.0, 2.5], RigidTransform([2.9, 0.0, 1.25]))
    env.add_box("shelf", [1.0, 0.4, 0.05], RigidTransform([1.6, -1.0, 1.2]))
    return build_world(build(load_spec()), env, margin_m=0.02, config=WorldConfig(threads=1))


def test_check_many_verdicts_are_those_of_the_full_bounds(world, monkeypatch):
    robot = world.robot
    rng = np.random.default_rng(11)
    Q = np.array([robot.random_q(rng, 0.3) for _ in range(600)])
    quick = world.check_many(Q)
    with monkeypatch.context() as m:
        m.setattr(DistanceField, "node_bounds", DistanceField.bounds)
        full = world.check_many(Q)
    assert np.array_equal(quick.statuses, full.statuses)
    # a colliding row decided by a certain contact keeps the quick bounds of its other
    # spheres: its lower bound is never above the full bounds' one
    col = ~full.free
    assert np.all(quick.env_clearance_m[col] <= full.env_clearance_m[col] + 1e-9)
    assert 0.1 < quick.free.mean() < 0.9  # both kinds of verdict are exercised
    # the lower bounds stay below the exact clearance (checked on a sample)
    for k in np.flatnonzero(~quick.free)[:15]:
        assert quick.env_clearance_m[k] <= world.verify(Q[k]).env_clearance_m + 1e-9
