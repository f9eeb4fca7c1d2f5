"""Deriving the operator's sequence with a real World built from boxes of known geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexdrake.manual import ops, simulate
from flexdrake.manual.derive import StepGoal, derive
from flexdrake.results import Status


def _ray_box(env, name, r0, r1, z0, z1, angle_deg, width=0.3):
    """A box along the ray at ``angle_deg`` from the turn1 axis (x = 0.25), from radius r0
    to r1 and height z0 to z1."""
    from pydrake.math import RigidTransform, RotationMatrix

    a = math.radians(angle_deg)
    rc = 0.5 * (r0 + r1)
    p = [0.25 + rc * math.cos(a), rc * math.sin(a), 0.5 * (z0 + z1)]
    env.add_box(name, [r1 - r0, width, z1 - z0], RigidTransform(RotationMatrix.MakeZRotation(a), p))


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build, load_spec

    return build(load_spec())


def _world(robot, boxes):
    from pydrake.math import RigidTransform

    from flexdrake.environment import Environment
    from flexdrake.world import build_world

    env = Environment()
    env.add_box("floor", [6, 6, 0.1], RigidTransform([1.0, 0.5, -0.05]))
    for b in boxes:
        _ray_box(env, *b)
    return build_world(robot, env, margin_m=0.02)


@pytest.fixture(scope="module")
def beam_world(robot):
    # a beam above the sweep at 30 deg: the raised arm cannot turn past it, the lowered can
    return _world(robot, [("beam", 1.4, 3.6, 2.45, 2.9, 30.0)])


def test_search_finds_the_free_order(robot, beam_world):
    world = beam_world
    q0 = robot.q_from_dict({"swing2": math.radians(-30)})
    goal = robot.q_from_dict({"swing2": math.radians(10), "turn1": math.radians(60)})
    # independent: turning first (what an operator would try: turn before lowering) hits the
    # beam; lowering first is free
    q_turned = q0.copy()
    q_turned[robot.index("turn1")] = goal[robot.index("turn1")]
    q_lowered = q0.copy()
    q_lowered[robot.index("swing2")] = goal[robot.index("swing2")]
    assert world.check_path(np.array([q0, q_turned])).colliding
    assert world.check_path(np.array([q0, q_lowered])).free
    d = derive(world, q0, [StepGoal("reach", "posture", goal)])
    assert d.status == Status.OK, d.reason
    assert d.steps[0]["order"] == ["swing2", "turn1"]
    assert d.n_operations == 2 and d.steps[0]["free"]
    assert np.allclose(d.q_end, goal, atol=1e-9)
    # the derived file runs free on the console model (checked at every sample)
    run = simulate(d.operations, world, q0)
    assert run.status == Status.OK, run.reason
    assert np.allclose(run.Q[-1], goal, atol=1e-9)


def test_free_space_keeps_the_operator_order(robot, beam_world):
    """Raise first, then turn, then extend, then lower."""
    world = beam_world
    q0 = robot.q_from_dict({"swing2": math.radians(20)})  # lowered
    goal = robot.q_from_dict(
        {"swing2": math.radians(-20), "turn1": math.radians(-60), "suspension": 0.1}
    )
    d = derive(world, q0, [StepGoal("up", "posture", goal)])
    assert d.status == Status.OK
    assert d.steps[0]["order"] == ["swing2", "turn1", "suspension"]
    q1 = robot.q_from_dict({"swing2": math.radians(30), "turn1": 0.0}, base=goal)
    d = derive(world, goal, [StepGoal("down", "posture", q1)])
    assert d.steps[0]["order"] == ["turn1", "swing2"]  # lowering comes last


def test_bends_keep_the_total_bend(robot, beam_world):
    q0 = robot.q_default()
    bends = {"arm0_qy": 0.1, "arm1_qy": 0.2, "arm2_qy": 0.3, "arm3_qy": 0.0}
    goal = robot.q_from_dict(bends | {"arm1_qx": -0.2})
    d = derive(beam_world, q0, [StepGoal("bend", "posture", goal)])
    by_part = {o.part: o.amount for o in d.operations}
    assert by_part["bend_down"] == pytest.approx(0.15)  # mean of the four qy
    assert by_part["bend_left"] == pytest.approx(0.05)  # - mean of the four qx
    qy = [d.q_end[robot.index(f"arm{i}_qy")] for i in range(4)]
    assert sum(qy) == pytest.approx(sum(bends.values()))
    assert d.steps[0]["tcp_error_m"] > 0


@pytest.mark.slow
def test_split_at_planned_postures(robot):
    # above: a beam stops the raised arm at 30 deg; below: a post stops the lowered arm.
    world = _world(robot, [("beam", 1.3, 2.3, 2.6, 3.2, 30.0), ("post", 1.3, 2.3, 0.0, 1.7, 30.0)])
    q0 = robot.q_from_dict({"swing2": math.radians(-30)})
    goal = robot.q_from_dict({"swing2": math.radians(10), "turn1": math.radians(60)})
    for first in ("turn1", "swing2"):
        q1 = q0.copy()
        q1[robot.index(first)] = goal[robot.index(first)]
        assert world.check_path(np.array([q0, q1, goal])).colliding, first
    s = np.linspace(0, 1, 41)[:, None]
    path = q0 + s * (goal - q0)  # the planned (coordinated) path
    assert world.check_path(path).free
    d = derive(world, q0, [StepGoal("reach", "posture", goal, path)])
    assert d.status == Status.OK, d.reason
    assert d.steps[0]["splits"] >= 1 and d.n_operations >= 4
    run = simulate(d.operations, world, q0)
    assert run.status == Status.OK, run.reason
    assert np.allclose(run.Q[-1], goal, atol=1e-6)


def test_drive_wait_and_grip_steps(robot, beam_world):
    q0 = robot.q_from_dict({"swing2": math.radians(-30)})
    q_drive = robot.q_from_dict(
        {"crawler_x": -1.0, "crawler_y": -1.0, "crawler_qz": math.radians(-135)}, base=q0
    )
    q_grip = q_drive.copy()
    q_grip[robot.index("grip")] = 0.05
    goals = [
        StepGoal("drive", "drive", q_drive),
        StepGoal("cut", "wait", q_drive, seconds=30.0),
        StepGoal("open", "grip", q_grip),
    ]
    d = derive(beam_world, q0, goals)
    parts = [o.part for o in d.operations]
    # heading -135 deg points at (-1, -1): one turn and a forward drive, no final turn
    assert parts == ["crawler_turn", "crawler_forward", "wait", "grip"]
    assert d.operations[1].amount == pytest.approx(math.sqrt(2))
    assert d.operations[2].duration_s == 30.0
    assert d.operations[3].amount == pytest.approx(-0.05)  # grip + closes: opening is -
    text = ops.to_csv_text(d.operations, robot)
    again = ops.read_csv_text(text, robot)
    assert [o.part for o in again] == parts
    run = simulate(again, beam_world, q0)
    assert np.allclose(run.Q[-1], q_grip, atol=1e-5)


def test_reach_fits_the_tcp_with_equal_bends(robot, beam_world):
    """The planned posture bends its joints unequally (a spline); the console bends them
    equally, and the other parts make up for it so that the tcp lands where planned."""
    q0 = robot.q_from_dict({"swing2": math.radians(-20)})
    bends = {"arm0_qy": 0.05, "arm1_qy": 0.15, "arm2_qy": 0.25, "arm3_qy": 0.1}
    goal = robot.q_from_dict(bends | {"swing2": math.radians(-5), "turn1": math.radians(-30)})
    path = q0 + np.linspace(0, 1, 11)[:, None] * (goal - q0)
    d = derive(beam_world, q0, [StepGoal("reach", "reach", goal, path)])
    assert d.status == Status.OK
    qy = [d.q_end[robot.index(f"arm{i}_qy")] for i in range(4)]
    assert np.ptp(qy) < 1e-12  # the console's rule: one bend for all four joints
    X_goal, X_end = robot.X_WTcp(goal), robot.X_WTcp(d.q_end)
    assert np.linalg.norm(X_end.translation() - X_goal.translation()) < 0.002
    z_goal, z_end = X_goal.rotation().matrix()[:, 2], X_end.rotation().matrix()[:, 2]
    assert math.degrees(math.acos(min(1.0, float(z_goal @ z_end)))) < 1.0
    # without the fit only the total bend is kept, and the tcp misses by centimetres
    from flexdrake.manual.derive import DeriveConfig

    plain = derive(beam_world, q0, [StepGoal("reach", "reach", goal, path)],
                   DeriveConfig(fit_tcp=False))  # fmt: skip
    assert plain.steps[0]["tcp_error_m"] > 0.01
    # only the parts the plan moves are used (turn2, suspension, swing1 stay)
    assert not {"turn2", "suspension", "grip"} & {o.part for o in d.operations}
