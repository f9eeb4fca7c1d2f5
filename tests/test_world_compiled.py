"""The compiled fast path (:mod:`flexdrake.world.compiled`, issue 23 §4) against independent
computations: the numpy descent it replaces, the field's numpy bounds and trimesh's signed
distance to the true triangles, and every robot-robot pair's exact distance asked one by one
(the closed form where it has one, tested against brute force in test_world_pairs.py; Drake
for the rest), on random configurations of a generated plant room no other test uses (many
folded onto themselves: the self screen's hard cases)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from flexdrake.world import WorldConfig, build_world
from flexdrake.world.compiled import Kernels, _bounds, field_args
from flexdrake.world.selfcheck import self_distance


def every_pair(world, dm, q, R, p) -> list:
    """Every candidate robot-robot pair at q, eagerly and one by one (no screen): SelfPair
    (link_a, link_b, distance, point_W) from the closed form (its witness, computed at once)
    or from Drake's query of that pair alone."""
    from flexdrake.world.drake_model import SelfPair

    out = []
    dm.set_positions(q)
    for k, geoms in enumerate(world._self_geoms):
        if world._closed_pairs.closed[k]:
            d, a, b, n = world._closed_pairs.witness(k, R, p)
            out.append(SelfPair(*world._self_names[k], d, a, b, n))
        else:
            out += dm.pair_distances(geoms, np.inf, np.inf)[1]
    return out


@pytest.fixture(scope="module")
def plant():
    from flexdrake.robot import build, load_spec
    from flexdrake.scans.rooms import plant_room

    robot = build(load_spec())
    room = plant_room(11).scene.combined()  # tests use seeds < 1000 (benchmarks >= 1000)
    world = build_world(robot, {"room": room}, config=WorldConfig(grid_m=0.05, threads=1))
    rng = np.random.default_rng(4242)
    lo, hi = room.bounds
    centre, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo) - 1.2, 0.2)
    Q = np.array([robot.random_q(rng, 0.0) for _ in range(80)])
    for name, k in (("crawler_x", 0), ("crawler_y", 1)):
        Q[:, robot.index(name)] = rng.uniform(centre[k] - half[k], centre[k] + half[k], len(Q))
    return robot, room, world, Q


def test_field_bounds_kernel_is_the_numpy_bound_and_holds_the_true_distance(plant):
    import open3d as o3d

    _, room, world, _ = plant
    fld = world.field
    rng = np.random.default_rng(5)
    lo, hi = fld.env_lo - 1.0, fld.env_hi + 1.0  # some points outside the grid too
    X = rng.uniform(lo, hi, (3000, 3))
    a, b = fld.bounds(X)
    F = field_args(fld)
    k = np.array([_bounds(F, *x) for x in X])
    assert np.allclose(k[:, 0], a, rtol=0, atol=1e-9) and np.allclose(k[:, 1], b, atol=1e-9)
    # the true distance to the triangles (a scene of its own: open3d, float32): a positive
    # lower bound (outside) is at most it, a negative upper bound (inside) at least minus it
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(room.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(room.faces, np.uint32)),
    )
    truth = scene.compute_distance(o3d.core.Tensor(X.astype(np.float32))).numpy()
    out, ins = k[:, 0] > 0, k[:, 1] < 0
    assert out.sum() > 500 and ins.sum() > 20
    assert np.all(k[out, 0] <= truth[out] + 1e-4) and np.all(-k[ins, 1] <= truth[ins] + 1e-4)
    # a hollow field is unknown outside its grid: -inf, not the box distance
    hollow = dataclasses.replace(fld, has_hollow=True)
    out = np.flatnonzero(~np.isfinite(b))[:50]
    assert len(out) and all(_bounds(field_args(hollow), *X[i])[0] == -np.inf for i in out)


def test_compiled_descent_is_the_numpy_descent(plant):
    _, _, world, Q = plant
    R, p = world.kin.poses(Q)
    margin = world.margin_m
    for i in range(len(Q)):
        a_lo, a_up, a_raw = world._env(R[i : i + 1], p[i : i + 1], keep_contacts=True)
        b_lo, b_up, b_raw = world._env_one(R[i : i + 1], p[i : i + 1])
        assert b_lo[0] == pytest.approx(a_lo[0], abs=1e-9) and b_up[0] == pytest.approx(
            a_up[0], abs=1e-9
        )
        nodes = [
            sorted(np.concatenate([r[1] for r in raw]).tolist()) if raw else []
            for raw in (a_raw, b_raw)
        ]
        assert nodes[0] == nodes[1], i
    # many at once, refined as far as the verdict needs: the same verdicts and certain
    # contacts (the upper bound below the margin), never looser than numpy's (which keeps
    # the nearest-node bounds of a configuration with a certain contact throughout)
    a_lo, a_up, _ = world._env(R, p, decide=True, horizon=0.0)
    b_lo, b_up = world._env_many(R, p, 0.0)
    assert np.array_equal(a_lo < margin, b_lo < margin)
    assert np.array_equal(a_up < margin, b_up < margin)
    assert np.all(b_lo >= a_lo - 1e-12) and np.all(b_lo <= b_up + 1e-12)
    assert 0 < (b_lo < margin).sum() < len(Q)  # both verdicts exercised
    # refined to the horizon (check_many(accurate=True)): the same values
    a_lo, a_up, _ = world._env(R, p, decide=True, horizon=None)
    b_lo, b_up = world._env_many(R, p, None)
    assert np.allclose(a_lo, b_lo, atol=1e-9) and np.allclose(a_up, b_up, atol=1e-9)


def test_self_screen_against_every_pair_asked(plant):
    robot, _, world, _ = plant
    rng = np.random.default_rng(99)
    Q = np.array([robot.random_q(rng, 0.0) for _ in range(150)])
    h, margin = max(world.config.self_horizon_m, world.margin_m), world.margin_m
    n_bound = n_contact = 0
    with world.query() as dm:
        for q in Q:
            R, p = world.fk.one(q)
            every = every_pair(world, dm, q, R[0], p[0])
            truth = min([s.distance_m for s in every], default=h)
            truth = min(truth, h)
            pairs = [s for s in every if s.distance_m < margin]
            # exact mode: the smallest value and contact pairs, from the pairs the spheres
            # leave (the same numbers: each pair's value comes from one computation)
            dm.set_positions(q)
            d, ours = self_distance(world, dm, R[0], p[0], h, margin)
            assert d == pytest.approx(truth, abs=1e-12)
            key = sorted((s.link_a, s.link_b, round(s.distance_m, 9)) for s in pairs)
            assert key == sorted((s.link_a, s.link_b, round(s.distance_m, 9)) for s in ours)
            for s, t in zip(
                sorted(ours, key=lambda s: s.distance_m),
                sorted(pairs, key=lambda s: s.distance_m),
                strict=True,
            ):
                assert np.allclose(s.point_W, t.point_W, atol=1e-9)
            # each geometry pair's sphere bound: where positive (the spheres keep the two
            # shapes apart), below its own exact distance; where they meet, not positive;
            # and U (the best sphere pair's upper bound) above the smallest distance
            lo, _, up = world._kernels.self_one(R[0], p[0], margin, h)
            exact = np.array([s.distance_m for s in every])
            assert np.all(lo[lo > 0] <= exact[lo > 0] + 1e-9)
            assert np.all(lo[exact < 0] <= 0)
            assert up >= exact.min() - 1e-5  # Drake's own distance is iterative (GJK)
            near = exact < h
            n_bound += int((lo[near] >= margin).sum())
            n_contact += truth < margin
    assert n_bound >= 10 and n_contact >= 10  # pairs ruled out, and contacts


def test_check_reports_against_the_exact_verifier(plant):
    """check and check_many (compiled) call nothing free that the exact verifier finds within
    the margin and agree with each other; check's self figure is the smallest of every pair
    asked one by one, and check_many's never above it (a sphere bound where it is flagged)."""
    _, _, world, Q = plant
    many = world.check_many(Q)
    h = max(world.config.self_horizon_m, world.margin_m)
    with world.query() as dm:
        exact_self = []
        for q in Q:
            R, p = world.fk.one(q)
            every = every_pair(world, dm, q, R[0], p[0])
            exact_self.append(min([h] + [s.distance_m for s in every]))
    for i, q in enumerate(Q):
        rep = world.check(q)
        assert rep.status == many.statuses[i], i
        assert rep.self_clearance_m == pytest.approx(exact_self[i], abs=1e-9)
        assert rep.self_clearance_is_bound == (exact_self[i] >= h)
        assert many.self_clearance_m[i] <= exact_self[i] + 1e-9
        if many.free[i] and not many.self_clearance_is_bound[i]:
            assert many.self_clearance_m[i] == pytest.approx(exact_self[i], abs=1e-9)
        if rep.free:
            v = world.verify(q)
            assert v.min_clearance_m >= world.margin_m, i
    assert many.free.sum() >= 3


def test_a_pair_without_spheres_is_left_to_drake(plant):
    """A candidate pair with no spheres on one side (a geometry that is none of the trees'
    shapes) is never settled by the spheres; every robot geometry pair is screened here."""
    _, _, world, Q = plant
    R, p = world.kin.poses(Q[:1])
    k = Kernels(world.tree, world._node_floor, [(-1, 0), (0, len(world.shapes) - 1)])
    lo, _, _ = k.self_one(R[0], p[0], world.margin_m, 0.1)
    assert lo[0] == -np.inf and np.isfinite(lo[1])
    assert len(world._kernels.unscreened) == 0 and world._kernels.n_pairs >= 50


def test_compiled_kinematics_is_drakes(plant):
    """The compiled link poses (one and many) against Drake's ``CalcPoseInWorld``, also beyond
    the joint limits and far from the origin."""
    robot, _, world, _ = plant
    rng = np.random.default_rng(31)
    lo, hi = np.asarray(robot.q_lower, float), np.asarray(robot.q_upper, float)
    fin = np.isfinite(lo) & np.isfinite(hi)
    span = np.where(fin, np.where(fin, hi, 1.0) - np.where(fin, lo, 0.0), 20.0)
    mid = np.where(fin, 0.5 * (np.where(fin, lo, 0.0) + np.where(fin, hi, 0.0)), 0.0)
    Q = mid + rng.uniform(-0.75, 0.75, (40, world.nq)) * span
    R, p = world.fk.many(Q)
    plant, ctx = robot.plant, robot.plant.CreateDefaultContext()
    bodies = [plant.GetBodyByName(n, robot.instance) for n in world.kin.link_names]
    for i, q in enumerate(Q):
        plant.SetPositions(ctx, q)
        R1, p1 = world.fk.one(q)
        assert np.array_equal(R1[0], R[i]) and np.array_equal(p1[0], p[i])
        for k, b in enumerate(bodies):
            X = b.EvalPoseInWorld(ctx).GetAsMatrix4()
            assert np.allclose(R[i, k], X[:3, :3], atol=1e-12)
            assert np.allclose(p[i, k], X[:3, 3], atol=1e-9 * (1 + np.abs(X[:3, 3]).max()))


def test_self_bounds_do_not_move_with_the_crawler(plant):
    """The self screen's bounds depend on the posture, not on where the crawler stands: a
    rigid motion of the whole robot (the planar joint's x, y and yaw) leaves them (and the
    pairs Drake is asked for) unchanged, to rounding."""
    robot, _, world, Q = plant
    rng = np.random.default_rng(8)
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    h, margin = max(world.config.self_horizon_m, world.margin_m), world.margin_m
    for q in Q[:40]:
        q2 = q.copy()
        q2[ix] += rng.uniform(-5, 5)
        q2[iy] += rng.uniform(-5, 5)
        q2[iz] += rng.uniform(-np.pi, np.pi)
        a = world._kernels.self_one(*(x[0] for x in world.fk.one(q)), margin, h, 1 << 30)
        b = world._kernels.self_one(*(x[0] for x in world.fk.one(q2)), margin, h, 1 << 30)
        fin = np.isfinite(a[0])
        assert np.array_equal(fin, np.isfinite(b[0]))
        assert np.allclose(a[0][fin], b[0][fin], atol=1e-9)
        far = np.abs(a[0][fin] - margin) > 1e-6  # away from the threshold: the same asks
        assert np.array_equal((a[0][fin] < margin)[far], (b[0][fin] < margin)[far])


def test_contact_points_when_read_are_the_eager_ones(plant):
    """check's contacts carry their points lazily: read, they are the closest points of the
    true triangles (open3d, a scene of its own) to the contact sphere, on the surface, and
    the self pairs' witness points computed at once, pair by pair; a pickled report holds
    plain points."""
    import pickle

    import open3d as o3d

    _, room, world, Q = plant
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(room.vertices, np.float32)),
        o3d.core.Tensor(np.asarray(room.faces, np.uint32)),
    )
    margin = world.margin_m
    n_env = n_self = 0
    for q in Q[:40]:
        rep = world.check(q)
        with world.query() as dm:
            R, p = world.fk.one(q)
            truth = [s for s in every_pair(world, dm, q, R[0], p[0]) if s.distance_m < margin]
        for c in rep.contacts:
            if c.kind == "environment":
                d = scene.compute_distance(o3d.core.Tensor(c.point_W[None].astype(np.float32)))
                assert float(d.numpy()[0]) < 1e-5  # on the triangles
                n_env += 1
            elif c.kind == "self":
                same = [
                    t
                    for t in truth
                    if (t.link_a, t.link_b) == (c.link, c.other)
                    and abs(t.distance_m - c.distance_m) < 1e-9
                ]
                # (two shapes of one link may reach the same depth: one of them is it)
                assert any(np.allclose(c.point_W, t.point_W, atol=1e-9) for t in same)
                n_self += 1
        assert sum(c.kind == "self" for c in rep.contacts) == len(truth)
        back = pickle.loads(pickle.dumps(rep))
        assert [type(c).__name__ for c in back.contacts] == ["Contact"] * len(rep.contacts)
        for a, b in zip(back.contacts, rep.contacts, strict=True):
            assert np.array_equal(a.point_W, b.point_W) and a.distance_m == b.distance_m
    assert n_env >= 10 and n_self >= 10
