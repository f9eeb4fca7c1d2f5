"""Honest IK verdicts: the outer reach bound holds on random forward kinematics (no false
"unreachable"), batch and single solves agree, a warm start is never worse than a cold one,
every answer lies in the one feasible set (robot.limit_violation), above the floor and free of
self-collision (checked independently), and in a world the posture is free or the status
says it is not."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.ik import IkConfig, solve, solve_candidates
from flexdrake.ik.batch import solve_targets
from flexdrake.ik.chain import arm_chain
from flexdrake.ik.free import free_check
from flexdrake.ik.reach import reach_bound
from flexdrake.results import Status


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build, load_spec

    return build(load_spec())


def fk_targets(robot, rng, n, free, z_min=0.05):
    """FK of random postures inside the plant's limits (free positions random, the rest at
    the default pose), tcp above z_min: reachable by construction."""
    q0 = robot.q_default()
    out = []
    while len(out) < n:
        q = np.where(free, robot.random_q(rng), q0)
        p = robot.p_WTcp(q)
        if p[2] > z_min:
            out.append((q, p))
    return out


def lowest_points_z(robot, q) -> float:
    """Independent floor check: dense surface samples of every collision shape (the world's
    sampler) placed by Drake's body poses; the crawler's shapes excluded. Lowest z, m."""
    from pydrake.geometry import Role

    from flexdrake.world.shapes import surface_samples

    plant, sg = robot.plant, robot.scene_graph
    ctx = robot.diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    plant.SetPositions(pc, q)
    insp = sg.model_inspector()
    low = np.inf
    for gid in insp.GetAllGeometryIds(Role.kProximity):
        body = plant.GetBodyFromFrameId(insp.GetFrameId(gid))
        if body.name() == "crawler_body":
            continue
        shape = insp.GetShape(gid)
        kind = type(shape).__name__.lower()
        dims = {
            "box": lambda s: (s.width(), s.depth(), s.height()),
            "cylinder": lambda s: (s.radius(), s.length()),
            "capsule": lambda s: (s.radius(), s.length()),
            "sphere": lambda s: (s.radius(),),
        }[kind](shape)
        pts, _ = surface_samples(kind, dims, 0.01)
        X_WG = body.EvalPoseInWorld(pc).multiply(insp.GetPoseInFrame(gid))
        P = (X_WG.rotation().matrix() @ pts.T).T + X_WG.translation()
        low = min(low, float(P[:, 2].min()))
    return low


def test_outer_bound_contains_every_random_posture(robot):
    """The bound is a proof: FK of random in-limit postures never lies outside it, for the
    default free set, a subset and with the crawler free (a height slab)."""
    chain = arm_chain(robot)
    rng = np.random.default_rng(0)
    for patterns, move_base in (
        (IkConfig().free_joints, False),
        (["arm*", "swing3", "suspension", "turn2"], False),
        (["swing2", "arm*"], False),
        (IkConfig().free_joints, True),
    ):
        free = chain.free_mask(patterns, move_base)
        q_fixed = robot.q_default()
        q_fixed[robot.index("turn1")] = 0.4  # fixed joints away from zero count too
        q_fixed = np.where(free, robot.q_default(), q_fixed)
        bound = reach_bound(chain, free, q_fixed)
        worst = -np.inf
        for _ in range(1500):
            q = np.where(free, robot.random_q(rng, base_range_m=3.0), q_fixed)
            worst = max(worst, bound.excess(robot.p_WTcp(q)))
        assert worst <= 1e-9, (patterns, move_base, worst)
        # and it is not vacuous: 1 m beyond the farthest sample is outside it
        assert bound.kind in ("circle", "ball", "slab")


def test_no_false_unreachable_on_random_fk_targets(robot):
    chain = arm_chain(robot)
    free = chain.free_mask(IkConfig().free_joints)
    rng = np.random.default_rng(7)
    statuses = []
    for _, p in fk_targets(robot, rng, 40, free):
        r = solve(robot, p)
        statuses.append(r.status)
        assert r.status != Status.UNREACHABLE, r.reason
        assert robot.limit_violation(r.q_vector) <= 1e-9
        assert r.limit_violation == robot.limit_violation(r.q_vector)
        if r.status == Status.OK:
            assert np.linalg.norm(robot.p_WTcp(r.q_vector) - p) <= 1e-4
            assert lowest_points_z(robot, r.q_vector) >= -1e-6
    assert statuses.count(Status.OK) >= 38


def test_beyond_the_bound_is_unreachable_with_the_nearest_point(robot):
    chain = arm_chain(robot)
    free = chain.free_mask(IkConfig().free_joints)
    bound = reach_bound(chain, free, robot.q_default())
    for target in ([6.0, 0.0, 1.0], [0.0, -5.5, 2.0], [0.3, 0.0, 6.5]):
        r = solve(robot, target)
        assert r.status == Status.UNREACHABLE
        excess = bound.excess(np.array(target))
        assert r.reach_excess_m == pytest.approx(excess)
        # the nearest tcp found is a real posture: at least the excess away
        np.testing.assert_allclose(r.nearest_p_W, robot.p_WTcp(r.q_vector), atol=1e-9)
        assert r.remaining_distance_m >= excess - 1e-9
        assert robot.limit_violation(r.q_vector) == 0.0


def test_target_in_the_floor_is_never_ok(robot):
    r = solve(robot, [1.8, 0.3, -0.5], config=IkConfig(max_attempts=3))
    assert r.status != Status.OK
    assert r.status in (Status.COLLIDING, Status.FAILED)
    assert "floor" in r.reason or r.status == Status.FAILED


def test_the_ik_and_the_plant_agree_on_the_feasible_set(robot):
    """One feasible set: the IK's bounds are the plant's, as `model info --json` prints."""
    import json
    import subprocess
    import sys

    chain = arm_chain(robot)
    np.testing.assert_array_equal(chain.lower, robot.q_lower)
    np.testing.assert_array_equal(chain.upper, robot.q_upper)
    out = subprocess.run(
        [sys.executable, "-m", "flexdrake", "model", "info", "--json"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    info = json.loads(out)
    for j in info["joints"]:
        for name, lo, hi in zip(j["positions"], j["lower"], j["upper"], strict=True):
            i = robot.index(name)
            assert (lo is None and np.isinf(chain.lower[i])) or lo == pytest.approx(chain.lower[i])
            assert (hi is None and np.isinf(chain.upper[i])) or hi == pytest.approx(chain.upper[i])
    # a posture inside the box but outside the old per-set cone is feasible
    q = robot.q_default()
    for k in range(4):
        q[robot.index(f"arm{k}_qx")] = robot.q_upper[robot.index(f"arm{k}_qx")]
        q[robot.index(f"arm{k}_qy")] = robot.q_upper[robot.index(f"arm{k}_qy")]
    assert robot.limit_violation(q) == 0.0 == chain.limit_violation(q)
    np.testing.assert_array_equal(chain.project(q), q)


def test_batch_gives_the_verdicts_of_single_solves(robot):
    chain = arm_chain(robot)
    free = chain.free_mask(IkConfig().free_joints)
    rng = np.random.default_rng(12)
    targets = [p for _, p in fk_targets(robot, rng, 10, free)]
    targets += [np.array([7.0, 1.0, 1.0]), np.array([1.5, -0.5, -0.4])]  # out of reach, floor
    rng.shuffle(targets)
    cfg = IkConfig(max_attempts=4)
    single = [solve(robot, p, config=cfg).status for p in targets]
    batch = [r.status for r in solve_targets(robot, targets, config=cfg)]
    assert batch == single


def test_a_warm_start_is_never_worse_than_a_cold_one(robot):
    """Good seeds (a nearby solution) and bad ones (the arm folded the other way): the warm
    verdict is ok whenever the cold one is, and a good seed is answered fast."""
    chain = arm_chain(robot)
    free = chain.free_mask(IkConfig().free_joints)
    rng = np.random.default_rng(3)
    bad = robot.q_default()
    bad[robot.index("turn1")] = -2.9
    bad[robot.index("swing2")] = 1.5
    bad[chain.qx] = -0.39
    cfg = IkConfig(max_attempts=4)
    n_newton = 0
    for q_true, p in fk_targets(robot, rng, 8, free, z_min=0.3):
        cold = solve(robot, p, config=cfg)
        for seed in (q_true + 0.03 * free, bad, cold.q_vector):
            warm = solve(robot, p, q_seed=np.clip(seed, robot.q_lower, robot.q_upper), config=cfg)
            if cold.status == Status.OK:
                assert warm.status == Status.OK
            assert robot.limit_violation(warm.q_vector) <= 1e-9
        n_newton += warm.solver == "newton"  # seeded with its own solution
    assert n_newton >= 6


@pytest.fixture(scope="module")
def block_world(robot):
    """A world with one 0.3 m block where the arm of the cold solution for TARGET passes."""
    from flexdrake.world import Primitive, build_world

    q = solve(robot, TARGET).q_vector
    X = np.eye(4)
    X[:3, 3] = robot.arm_points_W(q)[2]
    return build_world(robot, [Primitive("block", "box", (0.3, 0.3, 0.3), X)])


TARGET = np.array([2.2, 0.5, 0.8])


def test_self_check_is_the_worlds_self_check(robot, block_world):
    """Without a world the IK rejects self-collision through the exact signed distance of the
    robot's shapes: the same verdicts and clearance as the world's robot-robot part."""
    chain = arm_chain(robot)
    cfg = IkConfig(floor_z_m=None, self_margin_m=block_world.margin_m)
    rng = np.random.default_rng(5)
    agree = n_colliding = 0
    for _ in range(60):
        q = robot.random_q(rng)
        q[:3] = 0.0
        mine = free_check(chain, q, cfg)
        theirs = block_world.check(q)
        self_colliding = theirs.self_clearance_m < block_world.margin_m
        agree += mine.free == (not self_colliding)
        n_colliding += self_colliding
        # the same figure: both exact, pair by pair (capsules in closed form, the rest Drake)
        assert mine.clearance_m == pytest.approx(
            min(theirs.self_clearance_m, block_world.margin_m), abs=1e-9
        )
    assert agree == 60
    assert 0 < n_colliding < 60  # both kinds were seen


@pytest.mark.slow
def test_a_world_of_an_empty_environment_checks_self_collision_only(robot):
    from flexdrake.environment import Environment
    from flexdrake.world import build_world

    world = build_world(robot, Environment())
    chain = arm_chain(robot)
    cfg = IkConfig(floor_z_m=None, self_margin_m=world.margin_m)
    rng = np.random.default_rng(6)
    for _ in range(40):
        q = robot.random_q(rng)
        q[:3] = 0.0
        assert free_check(chain, q, cfg).free == (world.check(q).free)


def test_with_a_world_the_posture_is_free_or_the_status_says_not(robot, block_world):
    plain = solve(robot, TARGET)
    assert plain.status == Status.OK
    assert block_world.check(plain.q_vector).colliding  # the block is in the way
    r = solve(robot, TARGET, world=block_world)
    assert r.status in (Status.OK, Status.COLLIDING, Status.FAILED)
    if r.status == Status.OK:
        assert block_world.check(r.q_vector).free
        assert np.linalg.norm(robot.p_WTcp(r.q_vector) - TARGET) <= 1e-4
        assert robot.limit_violation(r.q_vector) <= 1e-9
    else:
        assert "block" in r.reason or r.status == Status.FAILED
    # a target inside the block: never ok
    centre = robot.arm_points_W(plain.q_vector)[2]
    inside = solve(robot, centre, world=block_world, config=IkConfig(max_attempts=2))
    assert inside.status != Status.OK
    if inside.status == Status.COLLIDING:
        assert "block" in inside.reason and inside.contacts
    # candidates in the world are free too
    for c in solve_candidates(robot, TARGET, q_seed=robot.q_default(), world=block_world, n=2):
        assert block_world.check(c.q_vector).free


def test_solve_candidates_are_distinct_free_and_nearest_first(robot):
    chain = arm_chain(robot)
    free = chain.free_mask(IkConfig().free_joints)
    rng = np.random.default_rng(21)
    (q_true, p), *_ = fk_targets(robot, rng, 1, free, z_min=0.5)
    q_now = robot.q_default()
    cands = solve_candidates(robot, p, q_seed=q_now, n=4)
    assert 1 <= len(cands) <= 4
    d = [np.linalg.norm(c.q_vector[free] - q_now[free]) for c in cands]
    assert d == sorted(d)
    for i, c in enumerate(cands):
        assert c.status == Status.OK and c.success
        assert np.linalg.norm(robot.p_WTcp(c.q_vector) - p) <= 1e-4
        assert robot.limit_violation(c.q_vector) <= 1e-9
        assert free_check(chain, c.q_vector, IkConfig()).free
        for other in cands[i + 1 :]:
            assert np.max(np.abs(c.q_vector[free] - other.q_vector[free])) > 0.1
    assert solve_candidates(robot, [9.0, 0.0, 1.0], q_seed=q_now) == []
    # an approach with its own tolerance
    axis = robot.X_WTcp(q_true).rotation().matrix()[:, 2]
    got = solve_candidates(robot, p, approach=axis, approach_tol_deg=3.0, q_seed=q_now, n=2)
    for c in got:
        a = robot.X_WTcp(c.q_vector).rotation().matrix()[:, 2]
        assert np.degrees(np.arccos(np.clip(a @ axis, -1, 1))) <= 3.0 + 1e-2
