"""The closed-form capsule-capsule and box-capsule signed distances
(:mod:`flexdrake.world.compiled_pairs`) against known geometry, brute force (dense samples of
the segment, dense directions for the depth) and Drake's own query on the robot's pairs."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.world.compiled_pairs import box_capsule, segment_distance
from flexdrake.world.shapes import signed_distance


def _box_capsule(h, a, b, r):
    out = np.empty(10)
    box_capsule(np.asarray(h, float), np.asarray(a, float), np.asarray(b, float), float(r), out)
    return out[0], out[1:4], out[4:7], out[7:10]


def _f(x) -> np.ndarray:
    return np.asarray(x, float)


def _fibonacci(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])


def _rotation(rng) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q @ np.diag(np.sign(np.diag(R)))
    return Q if np.linalg.det(Q) > 0 else -Q


def test_known_geometry():
    h = np.array([1.0, 0.5, 0.25])
    # above the top face, parallel to it: 0.4 - 0.25 - r
    d, *_ = _box_capsule(h, [-0.3, 0.1, 0.4], [0.3, 0.1, 0.4], 0.05)
    assert d == pytest.approx(0.1, abs=1e-15)
    # beyond an edge (x = 1, z = 0.25), the axis along y: sqrt(0.3^2 + 0.4^2) - r
    d, *_ = _box_capsule(h, [1.3, -0.2, 0.65], [1.3, 0.2, 0.65], 0.1)
    assert d == pytest.approx(0.4, abs=1e-15)
    # through the centre along x: out through the nearest faces (z, 0.25 away), plus r
    d, wb, wc, n = _box_capsule(h, [-0.2, 0, 0], [0.2, 0, 0], 0.1)
    assert d == pytest.approx(-0.35, abs=1e-15)
    assert abs(abs(wb[2]) - 0.25) < 1e-15 and abs(abs(n[2]) - 1) < 1e-15
    assert np.allclose(wb - wc, d * n, atol=1e-15)
    # an end poking 5 cm into the top face: the depth is the end's
    d, *_ = _box_capsule(h, [0.1, 0.1, 0.2], [0.1, 0.1, 0.9], 0.02)
    assert d == pytest.approx(-0.07, abs=1e-15)
    # capsules: parallel 0.5 apart, crossing, skew 0.3 apart
    assert segment_distance(*map(_f, ([0, 0, 0.0], [1, 0, 0], [0, 0.5, 0], [1, 0.5, 0]))) == (
        pytest.approx(0.5, abs=1e-15)
    )
    assert segment_distance(*map(_f, ([-1, 0, 0.0], [1, 0, 0], [0, -1, 0], [0, 1, 0]))) == 0
    s = segment_distance(*map(_f, ([-1, 0, 0.0], [1, 0, 0], [0, -1, 0.3], [0, 1, 0.3])))
    assert s == pytest.approx(0.3, abs=1e-15)


def test_box_capsule_against_brute_force():
    """Random boxes and segments, apart and crossing. Apart: the distance is no more than any
    of 20,001 samples' distance to the box and no less than their smallest less the samples'
    Lipschitz gap (half a step); the witness points lie on the box and at r from the axis.
    Crossing: no direction of 20,000 shows a shallower support of box - segment (a missed
    facet normal would), and the witness points realise the depth (box point minus segment
    point = the depth along the normal: the depth is reached)."""
    rng = np.random.default_rng(20261225)
    dirs = _fibonacci(20000)
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    n_apart = n_cross = 0
    for _ in range(300):
        h = rng.uniform(0.05, 0.6, 3)
        a = rng.uniform(-1.0, 1.0, 3) * (h + 0.3)
        b = a + rng.normal(size=3) * rng.uniform(0.05, 0.8)
        r = rng.uniform(0.0, 0.15)
        d, wb, wc, n = _box_capsule(h, a, b, r)
        assert np.allclose(wb - wc, d * n, atol=1e-12) and abs(np.linalg.norm(n) - 1) < 1e-12
        assert abs(signed_distance("box", 2 * h, wb[None])[0]) < 1e-12  # on the box
        # the capsule's witness lies r from its axis
        u = b - a
        s = np.clip((wc - a) @ u / (u @ u), 0.0, 1.0)
        assert abs(np.linalg.norm(wc - (a + s * u)) - r) < 1e-12
        X = a + t * u
        out = np.linalg.norm(np.maximum(np.abs(X) - h, 0.0), axis=1)
        if out.min() > 0:  # apart
            n_apart += 1
            assert d + r <= out.min() + 1e-12
            assert d + r >= out.min() - 0.5 * np.linalg.norm(u) / 20000 - 1e-12
        else:
            n_cross += 1
            support = np.abs(dirs) @ h - np.minimum(dirs @ a, dirs @ b)
            assert support.min() >= -(d + r) - 1e-12
    assert n_apart >= 50 and n_cross >= 50


def test_capsules_against_brute_force_and_under_rigid_motions():
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    for _ in range(200):
        p1, q1, p2, q2 = rng.uniform(-1, 1, (4, 3))
        d = segment_distance(p1, q1, p2, q2)
        A, B = p1 + t * (q1 - p1), p2 + t * (q2 - p2)
        # the smallest over a grid of both: no less than d, no more than d + both half-steps
        from scipy.spatial import cKDTree

        brute = cKDTree(B).query(A)[0].min()
        gap = 0.5 * (np.linalg.norm(q1 - p1) + np.linalg.norm(q2 - p2)) / 2000
        assert d <= brute + 1e-12 and brute <= d + gap + 1e-12
        R, x = _rotation(rng), rng.uniform(-5, 5, 3)
        moved = segment_distance(R @ p1 + x, R @ q1 + x, R @ p2 + x, R @ q2 + x)
        assert moved == pytest.approx(d, abs=1e-12)


def test_box_capsule_under_rigid_motions_of_both():
    """Moving both shapes by one rigid motion leaves the signed distance alone: the box's
    frame moved and the segment moved by the same motion give the same segment in the box's
    frame, so this checks the world-pose arithmetic of the robot's rows instead."""
    from flexdrake.robot import build, load_spec
    from flexdrake.world.compiled_pairs import ClosedPairs
    from flexdrake.world.kinematics import Kinematics
    from flexdrake.world.shapes import robot_shapes

    robot = build(load_spec())
    kin = Kinematics(robot)
    shapes = robot_shapes(robot, kin.link_names)
    caps = [i for i, s in enumerate(shapes) if s.kind == "capsule"]
    boxes = [i for i, s in enumerate(shapes) if s.kind == "box"]
    pairs = [(b, c) for b in boxes for c in caps if shapes[b].link != shapes[c].link]
    pairs += [(c1, c2) for c1 in caps for c2 in caps if shapes[c1].link < shapes[c2].link]
    table = ClosedPairs(shapes, pairs)
    assert table.closed.all()
    rng = np.random.default_rng(11)
    rows = np.arange(len(pairs))
    for _ in range(20):
        q = robot.random_q(rng, 0.0)
        R, p = kin.poses(q[None])
        d = table.distances(rows, R[0], p[0])
        M, x = _rotation(rng), rng.uniform(-10, 10, 3)
        d2 = table.distances(rows, M @ R[0], p[0] @ M.T + x)
        assert np.allclose(d, d2, atol=1e-12)


def test_the_robots_pairs_against_drake():
    """On random postures (some beyond the limits), the closed form against Drake's own
    query of the same pair: within Drake's tolerance where they overlap (EPA), and where
    they are apart never above Drake's value by more than it (GJK stops early, above the
    truth: its witness points are points of the shapes up to its tolerance)."""
    import trimesh

    from flexdrake.robot import build, load_spec
    from flexdrake.world import WorldConfig, build_world

    robot = build(load_spec())
    box = {"b": trimesh.creation.box(extents=(1.0, 1.0, 1.0))}
    world = build_world(robot, box, config=WorldConfig(threads=1))
    table = world._closed_pairs
    rows = np.flatnonzero(table.closed)
    assert len(rows) >= 40
    rng = np.random.default_rng(5)
    n_neg = 0
    tol = 5e-5  # Drake's witness points on a capsule: measured up to 2e-5 m inside it
    with world.query() as dm:
        for i in range(150):
            q = robot.random_q(rng, 0.0)
            if i % 3 == 0:
                q = q + rng.normal(0.0, 0.5, q.shape)
            R, p = world.fk.one(q)
            d = table.distances(rows, R[0], p[0])
            dm.set_positions(q)
            drake = np.array(
                [dm.pair_distances(world._self_geoms[k], np.inf, -np.inf)[0] for k in rows]
            )
            neg = drake < 0
            n_neg += int(neg.sum())
            assert np.all(np.abs(d[neg] - drake[neg]) < tol)
            assert np.all(d[~neg] <= drake[~neg] + tol)
    assert n_neg >= 50
