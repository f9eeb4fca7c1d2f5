"""The manual run against a real World (boxes of known geometry), checked independently."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flexdrake.manual import ConsoleConfig, ops, sample, simulate, timeline
from flexdrake.results import Status

OPS_SWEEP = """part,amount,unit,duration_s,note
turn1,40,deg,,sweep into the post
turn1,-40,deg,,and back
"""


@pytest.fixture(scope="module")
def world():
    from pydrake.math import RigidTransform

    from flexdrake.environment import Environment
    from flexdrake.robot import build, load_spec
    from flexdrake.world import build_world

    env = Environment()
    env.add_box("floor", [6, 6, 0.1], RigidTransform([1.0, 0.5, -0.05]))
    # a post beside the straight arm (arm along +x at z ~ 1.95 m): turn1 + sweeps into it
    env.add_box("post", [0.4, 0.3, 1.0], RigidTransform([2.3, 1.25, 1.9]))
    return build_world(build(load_spec()), env, margin_m=0.02)


def _brute(world, Q):
    return np.array([world.verify(q).min_clearance_m for q in Q])


def test_contact_intervals_match_exact_check_of_every_sample(world):
    robot = world.robot
    o = ops.read_csv_text(OPS_SWEEP, robot)
    cfg = ConsoleConfig(dt_s=0.05)
    run = simulate(o, world, robot.q_default(), cfg)
    assert run.status == Status.COLLIDING
    E = _brute(world, run.Q)  # independent: the exact clearance at every sample
    cover = world.verifier.cover_m
    near = E < world.margin_m
    assert near.any() and not near[0]
    got = np.zeros(len(E), bool)
    for c in run.contacts:
        got |= (run.t >= c["t_start_s"] - 1e-9) & (run.t <= c["t_end_s"] + 1e-9)
    unsure = np.abs(E - world.margin_m) < cover
    assert np.array_equal(got[~unsure], near[~unsure])
    # the moment of contact and the first touch (exact clearance < 0)
    assert run.first_within_margin_s == pytest.approx(run.t[np.argmax(near)])
    touch = E < 0
    if touch.any():
        assert run.first_contact_s == pytest.approx(run.t[np.argmax(touch)], abs=cfg.dt_s)
        assert run.contacts[0]["touching"]
    c = run.contacts[0]
    assert "post" in c["parts"] and len(c["p_W"]) == 3
    # the contact point lies on the post (within the verifier's cover)
    p = np.array(c["p_W"])
    assert np.all(np.abs(p - [2.3, 1.25, 1.9]) <= np.array([0.2, 0.15, 0.5]) + 0.01)
    # the minimum clearance is an exact value, not below the brute-force minimum
    assert run.min_clearance_m >= E.min() - 1e-9
    assert run.min_clearance_m == pytest.approx(E.min(), abs=0.02)
    assert run.min_clearance_lower_m <= E.min() + 1e-9
    assert run.continued


def test_stop_at_contact(world):
    robot = world.robot
    o = ops.read_csv_text(OPS_SWEEP, robot)
    go_on = simulate(o, world, robot.q_default(), ConsoleConfig(dt_s=0.05))
    stop = simulate(o, world, robot.q_default(), ConsoleConfig(dt_s=0.05, on_contact="stop"))
    assert stop.duration_s == pytest.approx(go_on.first_within_margin_s)
    assert not stop.continued and stop.status == Status.COLLIDING
    assert "stopped" in stop.reason
    assert stop.duration_s < go_on.duration_s
    assert len(stop.t) == len(stop.Q) and stop.t[-1] == pytest.approx(stop.duration_s)


def test_free_run_is_ok_and_serialises(world, tmp_path):
    robot = world.robot
    text = "part,amount,unit,duration_s,note\nturn1,-40,deg,,away from the post\nswing2,-20,deg,,\n"
    run = simulate(ops.read_csv_text(text, robot), world, robot.q_default())
    assert run.status == Status.OK and run.contacts == [] and run.first_contact_s is None
    d = json.loads(json.dumps(run.to_dict()))
    for key in ("status", "reason", "duration_s", "operations", "first_contact_s", "contacts"):
        assert key in d
    assert d["min_clearance_m"] is not None and d["min_clearance_m"] >= world.margin_m
    assert d["duration_s"] == pytest.approx(4.5 + 1.0 + 2.5)
    # the trajectory CSV: header t + Drake's position names, a row every 0.01 s where the
    # robot moves; the 1 s switch between the two operations (the robot still) keeps its
    # first two and last two samples, and the rows interpolated in t are the dense samples
    lines = run.trajectory_csv().splitlines()
    assert lines[0].split(",") == ["t", *world.position_names]
    data = np.loadtxt(lines[1:], delimiter=",")
    assert data.shape == (len(run.t), 1 + world.nq) == (run.trajectory_rows, 1 + world.nq)
    dt = np.diff(data[:, 0])
    assert run.samples == 801 and len(data) < 801 - 90
    assert np.all(np.isclose(dt, 0.01, atol=1e-6) | (dt > 0.9))
    motions, _, _ = timeline(
        ops.read_csv_text(text, robot), robot, robot.q_default(), ConsoleConfig()
    )
    t_d, Q_d = sample(motions, robot.q_default(), 0.01)
    Q_i = np.stack([np.interp(t_d, data[:, 0], data[:, 1 + j]) for j in range(world.nq)], 1)
    assert np.allclose(Q_i, Q_d, atol=1e-7)
    assert math.degrees(data[-1, 1 + robot.index("turn1")]) == pytest.approx(-40, abs=1e-5)
    # an independent exact check at the reported minimum
    k = int(np.argmin(np.abs(run.t - run.t_s)))
    assert world.verify(run.Q[k]).min_clearance_m == pytest.approx(run.min_clearance_m)


def test_start_outside_limits_is_an_error(world):
    from flexdrake.errors import InputError

    robot = world.robot
    q = robot.q_default()
    q[robot.index("swing1")] = math.radians(80)
    with pytest.raises(InputError, match="swing1"):
        simulate(ops.read_csv_text(OPS_SWEEP, robot), world, q)


def test_other_worlds_for_time_spans(world):
    """A span checked in another world (as a held object's world is): a room without the
    post there, so the sweep's contact disappears inside the span and stays outside it."""
    from pydrake.math import RigidTransform

    from flexdrake.environment import Environment
    from flexdrake.world import build_world

    robot = world.robot
    env = Environment()
    env.add_box("floor", [6, 6, 0.1], RigidTransform([1.0, 0.5, -0.05]))
    bare = build_world(robot, env, margin_m=0.02)
    o = ops.read_csv_text(OPS_SWEEP, robot)
    cfg = ConsoleConfig(dt_s=0.05)
    full = simulate(o, world, robot.q_default(), cfg)
    # the first operation (the sweep out) in the bare room: only the way back touches
    split = full.motions[0].t_end_s + 0.5  # within the switching pause
    assert any(k["t_start_s"] < split for k in full.contacts)
    after = [k for k in full.contacts if k["t_start_s"] > split]
    assert after and all(k["t_end_s"] < split or k["t_start_s"] > split for k in full.contacts)
    part = simulate(o, world, robot.q_default(), cfg, worlds=lambda m: [(0.0, split, bare)])
    got = [x for k in part.contacts for x in (k["t_start_s"], k["t_end_s"])]
    assert got == pytest.approx([x for k in after for x in (k["t_start_s"], k["t_end_s"])])
    assert part.first_within_margin_s == pytest.approx(after[0]["t_start_s"])
