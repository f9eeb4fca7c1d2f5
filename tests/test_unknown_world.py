"""Unknown space in the collision world: never free where no scanner saw, the same verdicts in
check and check_many, contacts of kind "unknown", known-free start poses, unknown="free"."""

from __future__ import annotations

import numpy as np
import pytest
from trimesh.transformations import translation_matrix

from flexdrake.environment import Environment
from flexdrake.errors import InputError, SpecError
from flexdrake.world import WorldConfig, build_world


def _shell(rng, centre, radius, n=120_000):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.asarray(centre) + radius * d


@pytest.fixture(scope="module")
def scanned(robot_once):
    """A room seen from one station: a floor disc of points and a dome, the station at
    (0, 0, 1.5) m, radius 2.5 m; a crate and a floor slab as parts. Inside the dome is known
    free; beyond it is unknown. (A 5 cm field grid keeps the test fast.)"""
    from flexdrake.scans import PointCloud

    rng = np.random.default_rng(0)
    station = np.array([0.0, 0.0, 1.5])
    dome = _shell(rng, station, 2.5)
    dome = dome[dome[:, 2] > 0.0]
    r = 2.5 * np.sqrt(rng.uniform(0, 1, 150_000))
    a = rng.uniform(0, 2 * np.pi, 150_000)
    floor = np.column_stack([r * np.cos(a), r * np.sin(a), rng.normal(0, 0.002, 150_000)])
    env = Environment()
    env.add_box("crate", [0.4, 0.4, 0.4], X_WP=translation_matrix([0.0, -2.0, 0.2]))
    env.add_box("slab", [5.0, 5.0, 0.1], X_WP=translation_matrix([0.0, 0.0, -0.05]))
    env.add_rays([PointCloud(np.vstack([dome, floor]), scanner_position_W=station)])
    return robot_once, env


@pytest.fixture(scope="module")
def robot_once():
    from flexdrake.robot import build

    return build()


@pytest.fixture(scope="module")
def worlds(scanned):
    robot, env = scanned
    with pytest.warns(UserWarning, match="unknown='free'"):
        free = build_world(robot, env, unknown="free", config=CONFIG)
    return build_world(robot, env, config=CONFIG), free


CONFIG = WorldConfig(grid_m=0.05)


def _q_at(robot, x, y, yaw=np.pi):
    return robot.q_from_dict({"crawler_x": x, "crawler_y": y, "crawler_qz": yaw, "swing2": 0.3})


def test_default_is_unsafe_and_unknown_is_never_free(worlds, scanned):
    robot, _ = scanned
    unsafe, free = worlds
    assert unsafe.unknown_mode == "unsafe" and free.unknown_mode == "free"
    q_in = _q_at(robot, 1.2, 0.0)  # facing -x: the whole robot inside the dome
    assert unsafe.check(q_in).ok and free.check(q_in).ok
    # the crawler beyond the dome, its arm reaching in: part of the robot in unknown space
    q_out = _q_at(robot, 2.4, 1.2)
    assert free.check(q_out).ok  # nothing but the slab there: surfaces alone say free
    rep = unsafe.check(q_out)
    assert rep.status == "colliding"
    kinds = {c.kind for c in rep.contacts}
    assert "unknown" in kinds
    c = next(c for c in rep.contacts if c.kind == "unknown")
    assert np.linalg.norm(c.point_W - np.array([0, 0, 1.5])) > 2.4  # a voxel beyond the dome
    d = rep.to_dict()
    assert any(k["kind"] == "unknown" for k in d["contacts"])
    assert "unknown space at (" in c.describe() and "unknown space" in rep.reason
    # the exact verifier agrees that it is not free
    assert unsafe.verify(q_out).status == "colliding"
    assert unsafe.verify(q_in).ok


def test_check_many_matches_check_and_is_conservative(worlds, scanned):
    robot, _ = scanned
    unsafe, free = worlds
    rng = np.random.default_rng(1)
    Q = np.array([robot.random_q(rng, base_range_m=2.5) for _ in range(300)])
    many_u = unsafe.check_many(Q)
    many_f = free.check_many(Q)
    single = np.array([unsafe.check(q).status == "colliding" for q in Q[:60]])
    np.testing.assert_array_equal(many_u.colliding[:60], single)
    # unknown space only adds obstacles: every free verdict with it is free without it
    assert not np.any(many_u.free & many_f.colliding)
    assert np.all(many_u.min_clearance_m <= many_f.min_clearance_m + 1e-9)
    assert many_u.colliding.sum() > many_f.colliding.sum()


def test_known_free_start_pose(scanned):
    robot, env = scanned
    q_out = _q_at(robot, 2.4, 1.2)
    world = build_world(robot, env, known_free=q_out, config=CONFIG)
    assert world.check(q_out).ok  # the robot stood there: its space is known free
    world2 = build_world(robot, env, config=CONFIG)
    assert world2.check(q_out).status == "colliding"
    # marking later works inside the world's grid (the crawler's rear 2.6 m out, beyond the
    # dome: unknown until marked)
    q2 = _q_at(robot, 2.0, 0.0)
    assert world2.check(q2).status == "colliding"
    assert world2.mark_known_free(q2, 0.1) > 0
    assert world2.check(q2).ok
    # a different pose further out is still unknown
    assert world2.check(_q_at(robot, -1.5, -2.4, 0.0)).status == "colliding"


def test_cad_only_environment_is_unchanged(robot_once):
    env = Environment()
    env.add_box("crate", [0.4, 0.4, 0.4], X_WP=translation_matrix([0.0, -2.0, 0.2]))
    w = build_world(robot_once, env, config=CONFIG)
    assert not env.rays and w.unknown_mode == "none"
    assert w.check(_q_at(robot_once, 2.4, 1.2)).ok


def test_bad_unknown_mode(scanned):
    robot, env = scanned
    with pytest.raises(InputError, match="unknown"):
        build_world(robot, env, unknown="maybe")
    with pytest.raises(SpecError, match=r"WorldConfig\.unknown"):
        WorldConfig(unknown="sometimes").validate()
