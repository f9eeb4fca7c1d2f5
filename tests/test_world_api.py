"""The world's contracts: one robot built once, precedence of settings, one result shape,
joint limits, clearances reported apart, warnings, and thread safety."""

from __future__ import annotations

import importlib
import json
import math
import sys
import threading

import numpy as np
import pytest
import trimesh

from flexdrake.errors import SpecError
from flexdrake.results import Status
from flexdrake.robot import build, load_spec
from flexdrake.scans.virtual import test_field_scene as field_scene
from flexdrake.world import WorldConfig, build_world

PARTS = ("floor", "wall_1", "rubble", "pipe_3")


@pytest.fixture(scope="module")
def robot():
    return build(load_spec())


@pytest.fixture(scope="module")
def scene():
    s = field_scene()
    return {k: s[k] for k in PARTS}


@pytest.fixture(scope="module")
def world(robot, scene):
    return build_world(robot, scene, config=WorldConfig(grid_m=0.05))


def _random_q(robot, rng, n, base_range=1.0):
    return np.array([robot.random_q(rng, base_range) for _ in range(n)])


def test_one_robot_one_plant_one_description(monkeypatch):
    """Issue 8: build_world ran describe() 7 times and built plants of its own (one more per
    check_many thread). Count both: the robot's build makes one plant and one description;
    the world and every query on it make none."""
    from pydrake import planning
    from pydrake.multibody import plant as mbp

    import flexdrake.robot.description as description

    calls = {"describe": 0, "plants": 0}
    real_describe = description.describe

    def counting_describe(spec):
        calls["describe"] += 1
        return real_describe(spec)

    for name in (
        "flexdrake.robot.description",
        "flexdrake.robot.model",
        "flexdrake.robot.sdformat",
        "flexdrake.world.kinematics",
        "flexdrake.world.shapes",
    ):
        monkeypatch.setattr(importlib.import_module(name), "describe", counting_describe, False)

    def counting(real):
        def make(*args, **kwargs):
            calls["plants"] += 1
            return real(*args, **kwargs)

        return make

    monkeypatch.setattr(
        mbp, "AddMultibodyPlantSceneGraph", counting(mbp.AddMultibodyPlantSceneGraph)
    )
    monkeypatch.setattr(planning, "RobotDiagramBuilder", counting(planning.RobotDiagramBuilder))

    def no_obj(*args, **kwargs):
        raise AssertionError("the world exported a room mesh to OBJ text")

    monkeypatch.setattr(trimesh.exchange.obj, "export_obj", no_obj)

    robot = build(load_spec())
    assert calls == {"describe": 1, "plants": 1}
    box = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    box.apply_translation([1.5, 0.0, 0.2])
    cfg = WorldConfig(grid_m=0.1, verify_spacing_m=0.02, threads=2, chunk=16)
    w = build_world(robot, {"box": box}, config=cfg)
    rng = np.random.default_rng(0)
    Q = _random_q(robot, rng, 64)
    w.check(Q[0])
    w.check_many(Q)  # four chunks on two threads
    w.verify(Q[1])
    w.clearance(Q[2])
    w.clearance_gradient(Q[3])
    w.check_path(np.array([Q[0], Q[0] + 0.01]))
    assert calls == {"describe": 1, "plants": 1}
    assert w.plant is robot.plant and w.scene_graph is robot.scene_graph
    assert w.robot is robot
    # a second world of the same robot shares its derived data
    w2 = build_world(robot, None)
    assert w2.kin is w.kin and w2.tree is w.tree
    assert calls == {"describe": 1, "plants": 1}


def test_precedence_defaults_file_explicit(robot, tmp_path):
    """defaults < config (object or YAML file) < explicit argument; unset changes nothing."""
    box = {"box": trimesh.creation.box(extents=[0.5, 0.5, 0.5])}
    coarse = {"grid_m": 0.1}
    assert build_world(robot, box, config=WorldConfig(**coarse)).margin_m == 0.02
    cfg = WorldConfig(margin_m=0.05, **coarse)
    assert build_world(robot, box, config=cfg).margin_m == 0.05
    assert build_world(robot, box, margin_m=0.03, config=cfg).margin_m == 0.03
    assert build_world(robot, box, margin_m=None, config=cfg).margin_m == 0.05
    assert cfg.margin_m == 0.05  # the caller's config is not changed
    path = tmp_path / "world.yaml"
    path.write_text("margin_m: 0.04\ngrid_m: 0.1\n")
    assert build_world(robot, box, config=str(path)).margin_m == 0.04
    w = build_world(robot, box, margin_m=0.01, config=path)
    assert w.margin_m == 0.01 and w.config.grid_m == 0.1
    assert WorldConfig.load(path, overrides="horizon_m: 0.5").horizon_m == 0.5


@pytest.mark.parametrize(
    "field_name, value, expected",
    [
        ("margin_m", -0.01, ">= 0"),
        ("margin_m", math.nan, "finite"),
        ("grid_m", 0.0, "positive"),
        ("self_horizon_m", -1.0, "positive"),
        ("threads", -1, "integer"),
        ("chunk", 0, "integer"),
        ("limit_tol", -1e-3, ">= 0"),
    ],
)
def test_config_validation_names_the_field(field_name, value, expected):
    cfg = WorldConfig(**{field_name: value})
    with pytest.raises(SpecError, match=rf"WorldConfig\.{field_name} = .*expected .*{expected}"):
        cfg.validate()


def test_config_file_errors_are_spec_errors(robot, tmp_path):
    for text, word in (("margin: 0.02\n", "margin"), ("grid_m: -1\n", "grid_m"), (": [\n", "YAML")):
        path = tmp_path / "bad.yaml"
        path.write_text(text)
        with pytest.raises(SpecError, match=word):
            build_world(robot, None, config=path)
    with pytest.raises(SpecError, match=r"WorldConfig\.margin_m"):
        build_world(robot, None, margin_m=-1.0)


def test_result_shape(world, robot):
    rep = world.check(robot.q_from_dict({"swing2": -0.6}))
    d = rep.to_dict()
    assert list(d)[:2] == ["status", "reason"] and d["status"] == "ok" and d["reason"] == ""
    assert rep.status is Status.OK and rep.free and not rep.colliding
    json.dumps(d, allow_nan=False)
    Q = _random_q(robot, np.random.default_rng(5), 20)
    many = world.check_many(Q)
    dm = many.to_dict()
    assert list(dm)[:2] == ["status", "reason"]
    assert dm["n_configs"] == 20 and dm["n_free"] + dm["n_colliding"] + dm["n_invalid"] == 20
    json.dumps(dm, allow_nan=False)
    path = world.check_path(Q[:3])
    dp = path.to_dict()
    assert list(dp)[:2] == ["status", "reason"] and dp["status"] in ("ok", "colliding")
    assert "clearances_m" not in dp
    json.dumps(dp, allow_nan=False)


def test_beyond_the_limits_is_invalid_everywhere(world, robot):
    """Issue 11: a configuration beyond the joint limits is never free, whatever its
    clearance: status invalid, naming the position, its value and its limit."""
    free = robot.q_from_dict({"swing2": -0.6})
    assert world.check(free).status == "ok"
    cases = [("arm0_qy", 5.0, "22.5"), ("grip", -0.5, "0.2"), ("suspension", 2.0, "0.15")]
    Q = []
    for name, value, limit in cases:
        q = free.copy()
        q[robot.index(name)] = value
        Q.append(q)
        for rep in (world.check(q), world.verify(q)):
            # beyond the limits is invalid: not free, and not called colliding (nothing touches)
            assert rep.status == "invalid" and not rep.colliding and not rep.free
            assert rep.limit_violation > 0
            (problem,) = rep.limit_problems
            assert name in problem and f"{value:g}" in problem and limit in problem
            assert name in rep.reason
    many = world.check_many(np.array([free, *Q]))
    assert list(many.statuses) == ["ok", "invalid", "invalid", "invalid"]
    assert many.status == "invalid" and list(many.free) == [True, False, False, False]
    assert list(many.invalid) == [False, True, True, True] and not many.colliding.any()
    # a path through a waypoint beyond the limits: invalid, located on its way there
    path = world.check_path(np.array([free, Q[0]]))
    assert path.status == "invalid" and path.index == 0 and 0 < path.t <= 1
    assert "arm0_qy" in path.reason
    # within the tolerance of a solver's bound: still within the limits
    q = free.copy()
    q[robot.index("grip")] = robot.q_upper[robot.index("grip")] + 1e-8
    assert world.check(q).status == "ok"


def test_clearances_apart_and_uncapped(robot, scene, world):
    """Issue 11: the self clearance (0.03 m between the crawler body and the column, capped
    by its query horizon) hid the room clearance. Both are reported apart; a capped self
    value says it is a bound."""
    q = robot.q_from_dict({"swing2": -0.6, "arm1_qy": -0.2, "swing3": 0.5})
    rep = world.check(q)
    exact = world.verify(q)
    assert rep.self_clearance_m == pytest.approx(0.03, abs=1e-6) and not rep.self_clearance_is_bound
    assert exact.env_clearance_m > 0.15  # the room is far: the room figure shows it
    assert rep.env_clearance_m > 0.1 and rep.env_clearance_m <= exact.env_clearance_m + 1e-9
    assert rep.min_clearance_m == pytest.approx(min(rep.env_clearance_m, rep.self_clearance_m))
    # a self horizon below that pair: the self value is the horizon, flagged as a bound,
    # and the room clearance is unchanged
    low = build_world(robot, scene, config=WorldConfig(grid_m=0.05, self_horizon_m=0.025))
    r2 = low.check(q)
    assert r2.self_clearance_is_bound and r2.self_clearance_m == pytest.approx(0.025)
    assert r2.env_clearance_m == pytest.approx(rep.env_clearance_m, abs=1e-12)
    assert "self >= 0.025" in r2.clearance_text()
    # world.clearance: the same lower bound as check, without the report
    assert world.clearance(q) == pytest.approx(rep.min_clearance_m, abs=1e-12)
    assert world.clearance(q, horizon_m=0.0) <= rep.min_clearance_m + 1e-12


def test_far_robot_and_far_scan_are_named(robot, world, scene):
    far = robot.q_from_dict({"crawler_x": 1.0e6, "swing2": -0.6})
    rep = world.check(far)
    assert rep.status == "ok" and rep.env_clearance_m > 9.9e5  # true, and uncapped
    assert any("outside the environment's bounds" in w for w in rep.warnings)
    assert not world.check(robot.q_from_dict({"swing2": -0.6})).warnings
    many = world.check_many(np.array([robot.q_default(), far]))
    assert any(w.startswith("rows 1:") for w in many.warnings)
    # a room 20 km from the origin (survey coordinates): named at build time
    moved = {"wall_1": scene["wall_1"].copy().apply_translation([20_000.0, 0, 0])}
    w = build_world(robot, moved, config=WorldConfig(grid_m=0.1))
    assert any("km from the origin" in x for x in w.warnings)
    assert any("km from the origin" in x for x in w.check(robot.q_default()).warnings)


def test_concurrent_checks_match_serial(world, robot):
    """check and check_many from two threads at once give the serial answers (each call
    has a Drake context of its own)."""
    rng = np.random.default_rng(9)
    Qa = _random_q(robot, rng, 150, 1.2)
    Qb = _random_q(robot, rng, 200, 1.2)
    serial_a = [world.check(q).min_clearance_m for q in Qa]
    serial_b = world.check_many(Qb).min_clearance_m
    serial_s = [world.self_pairs(q, 0.1) for q in Qa[:50]]
    got, errors = {}, []

    def singles():
        try:
            got["a"] = [world.check(q).min_clearance_m for q in Qa]
            got["s"] = [world.self_pairs(q, 0.1) for q in Qa[:50]]
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    def batches():
        try:
            got["b"] = [world.check_many(Qb).min_clearance_m for _ in range(3)]
        except Exception as exc:  # pragma: no cover
            errors.append(exc)

    threads = [threading.Thread(target=singles), threading.Thread(target=batches)]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads often: a shared context would show
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert not errors, errors
    np.testing.assert_array_equal(got["a"], serial_a)
    for b in got["b"]:
        np.testing.assert_array_equal(b, serial_b)
    for a, b in zip(got["s"], serial_s, strict=True):
        assert [p.distance_m for p in a] == [p.distance_m for p in b]


def test_each_thread_holds_its_own_context(world):
    """Two threads inside ``world.query()`` at once hold different Drake contexts."""
    barrier = threading.Barrier(2)
    held = []

    def hold():
        with world.query() as dm:
            held.append(dm)
            barrier.wait(timeout=30)

    threads = [threading.Thread(target=hold) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(held) == 2 and held[0] is not held[1]
    assert held[0].context is not held[1].context


@pytest.mark.slow
def test_the_demo_builds_one_plant(monkeypatch, tmp_path):
    """Issue 8: the demo built three plants (robot, world, viewer). Now one: the IK, the
    world and the viewer all use the robot's."""
    import sys
    from pathlib import Path

    from pydrake import planning
    from pydrake.multibody import plant as mbp

    import flexdrake.robot.description as description
    from flexdrake.config import load_typed

    examples = Path(__file__).resolve().parents[1] / "examples"
    monkeypatch.syspath_prepend(str(examples))
    calls = {"describe": 0, "plants": 0}
    real_describe = description.describe

    def counting_describe(spec):
        calls["describe"] += 1
        return real_describe(spec)

    for name in (
        "flexdrake.robot.description",
        "flexdrake.robot.model",
        "flexdrake.robot.sdformat",
    ):
        monkeypatch.setattr(importlib.import_module(name), "describe", counting_describe)

    def counting(real):
        def make(*args, **kwargs):
            calls["plants"] += 1
            return real(*args, **kwargs)

        return make

    monkeypatch.setattr(
        mbp, "AddMultibodyPlantSceneGraph", counting(mbp.AddMultibodyPlantSceneGraph)
    )
    monkeypatch.setattr(planning, "RobotDiagramBuilder", counting(planning.RobotDiagramBuilder))
    sys.modules.pop("demo", None)
    demo = importlib.import_module("demo")
    cfg = load_typed(demo.DemoConfig, filename=str(examples / "demo.yaml"))
    cfg.out_dir = str(tmp_path)
    summary = demo.run(config=cfg)
    assert calls == {"describe": 1, "plants": 1}
    assert summary["collision"]["check"]["status"] in ("ok", "colliding", "invalid")


@pytest.fixture(scope="module", params=["world", "held"])
def any_world(request, world, robot):
    """Every implementation of flexdrake.world.api.CollisionWorld: the world, and the world
    with a small object held in the gripper."""
    if request.param == "world":
        return world
    from flexdrake.world.held import HeldObject, with_held

    q = robot.q_from_dict({"swing2": -0.6})
    return with_held(world, HeldObject.cylinder(robot, q, 0.03, 0.05))


def test_every_world_keeps_the_interface(any_world, robot):
    """One interface test on every implementation (as Drake's collision_checker_test): the
    members of the Protocol exist, check and check_many agree row by row, a path's verdict
    covers its waypoints', and the exact verifier's sampled clearance is never below the
    conservative check's lower bound (lower <= truth <= sampled)."""
    from flexdrake.world.api import CollisionWorld

    assert isinstance(any_world, CollisionWorld)
    assert any_world.robot is robot and any_world.margin_m == pytest.approx(0.02, abs=0.02)
    rng = np.random.default_rng(31)
    Q = np.vstack([robot.q_from_dict({"swing2": -0.6}), _random_q(robot, rng, 11, 0.3)])
    many = any_world.check_many(Q)
    for i, q in enumerate(Q):
        one = any_world.check(q)
        assert one.status.value == many.statuses[i], i
        assert bool(one.free) == bool(many.free[i])
        assert not (one.free and one.colliding)
        if i < 4:
            ex = any_world.verify(q)
            if math.isfinite(one.min_clearance_m) and math.isfinite(ex.min_clearance_m):
                assert one.min_clearance_m <= ex.min_clearance_m + 1e-6, i
    path = any_world.check_path(Q[:3])
    if not all(any_world.check(q).free for q in Q[:3]):
        assert not path.free
    assert np.asarray(any_world.max_displacement(Q[:-1], Q[1:])).shape == (len(Q) - 1,)


def test_fast_bounds_are_stricter_and_lower(any_world, robot):
    """``check_many(exact=False)``, the planner's validity test (the field's bound and the
    sphere-pair self screen, the exact self distance only where the screen cannot decide):
    every configuration it calls free is free by the default check, and its self clearance
    never exceeds the exact self distance (``world.self_pairs``, capped at the horizon).
    Random postures, many with the arm folded onto itself (the self screen's hard cases)."""
    rng = np.random.default_rng(47)
    Q = _random_q(robot, rng, 120, 0.3)
    fast = any_world.check_many(Q, exact=False)
    full = any_world.check_many(Q)
    assert not (fast.free & ~full.free).any()
    assert fast.free.sum() >= 10  # the property is not vacuous
    horizon = max(any_world.config.self_horizon_m, any_world.margin_m)
    for i in np.flatnonzero(fast.free):
        d = min([horizon] + [s.distance_m for s in any_world.self_pairs(Q[i], horizon)])
        assert fast.self_clearance_m[i] <= d + 1e-9, i


def test_batched_env_gradients_match_the_single_ones(any_world, robot):
    """``env_gradients`` (one batch, the KTO constraint's gradients) gives row by row the
    environment bound and gradient of ``clearance_gradient`` (one configuration at a time,
    Drake's forward kinematics instead of the batched numpy one: equal to rounding; the
    single one is checked against finite differences in test_world.py)."""
    rng = np.random.default_rng(53)
    Q = np.vstack([robot.q_from_dict({"swing2": -0.6}), _random_q(robot, rng, 15, 0.3)])
    lo, G = any_world.env_gradients(Q)
    assert lo.shape == (len(Q),) and G.shape == (len(Q), robot.nq)
    near = 0
    for i, q in enumerate(Q):
        one = any_world.clearance_gradient(q)
        if not math.isfinite(one.env_clearance_m):
            assert not math.isfinite(lo[i]) and not G[i].any()
            continue
        near += 1
        assert lo[i] == pytest.approx(one.env_clearance_m, abs=1e-9), i
        np.testing.assert_allclose(G[i], one.env_gradient, atol=1e-7, err_msg=str(i))
    assert near >= 5  # not vacuous: most rows have something within the horizon
