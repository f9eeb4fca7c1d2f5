"""Timing (toppra) under the joint rates, accelerations and the pump flow, and the flow model."""

import itertools
import math

import numpy as np
import pytest

from flexdrake.planning.plan import lower_bound
from flexdrake.planning.timing import time_path, trapezoid_profile, trapezoid_time
from flexdrake.robot import build
from flexdrake.robot.hydraulics import FlowModel


@pytest.fixture(scope="module")
def robot():
    return build()


@pytest.fixture(scope="module")
def flow(robot):
    return FlowModel(robot)


def _random_move(robot, rng, n_joints=5):
    q0 = robot.q_default()
    names = ["turn1", "swing1", "swing2", "arm0_qy", "arm1_qx", "arm2_qy", "swing3", "suspension"]
    q1 = q0.copy()
    for n in rng.choice(names, n_joints, replace=False):
        i = robot.index(n)
        q1[i] = rng.uniform(robot.q_lower[i], robot.q_upper[i]) * 0.8
    return q0, q1


def _limits_kept(tp, robot, flow, pump, tol=2e-3):
    t = np.linspace(0.0, tp.duration, 3000)
    V, A = tp.qd(t), tp.qdd(t)
    assert (np.abs(V) <= robot.v_max * (1 + tol)).all()
    assert (np.abs(A) <= robot.a_max * (1 + tol)).all()
    if pump is not None:
        assert flow.flow(tp.q(t), V).max() <= pump * (1 + tol)


def test_trapezoid_profile_reaches_the_distance_in_the_time():
    for d, v, a in [(1.0, 0.2, 0.5), (0.01, 0.2, 0.5), (2.0, 0.17, 0.35)]:
        T = float(trapezoid_time(d, v, a))
        s, sd, sdd = trapezoid_profile(np.linspace(0, T, 2001), d, v, a)
        assert s[-1] == pytest.approx(d, abs=1e-12) and sd[-1] == pytest.approx(0, abs=1e-12)
        assert sd.max() <= v + 1e-12 and np.abs(sdd).max() <= a + 1e-12
        # integrate the speed: the distance again (an independent check of the profile)
        assert np.trapezoid(sd, np.linspace(0, T, 2001)) == pytest.approx(d, rel=1e-4)


def test_straight_motion_meets_the_trapezoid_bound_and_keeps_the_limits(robot, flow):
    rng = np.random.default_rng(1)
    for _ in range(4):
        q0, q1 = _random_move(robot, rng)
        tp = time_path([q0, q1], robot.v_max, robot.a_max, flow, 1.0)  # pump far too big to bind
        lb = lower_bound(robot, None, None, q0, q1)
        # rest-to-rest along a straight line: the slowest joint's trapezoid is optimal
        assert lb <= tp.duration <= 1.02 * lb
        _limits_kept(tp, robot, flow, None)


def test_sampled_trajectories_keep_velocity_acceleration_and_flow(robot, flow):
    rng = np.random.default_rng(2)
    pump = 12.0 / 60000
    for _ in range(3):
        q0, q1 = _random_move(robot, rng, 6)
        mid = 0.5 * (q0 + q1) + rng.normal(0, 0.05, robot.nq) * (robot.angular_mask() * 1.0)
        mid = np.clip(mid, robot.q_lower, robot.q_upper)
        mid[:3] = q0[:3]
        tp = time_path([q0, mid, q1], robot.v_max, robot.a_max, flow, pump)
        _limits_kept(tp, robot, flow, pump)
        assert tp.duration >= lower_bound(robot, flow, pump, q0, q1) - 1e-9


def test_a_smaller_pump_never_makes_a_motion_faster(robot, flow):
    rng = np.random.default_rng(3)
    q0, q1 = _random_move(robot, rng, 6)
    durations = [
        time_path([q0, q1], robot.v_max, robot.a_max, flow, p / 60000).duration
        for p in (5, 10, 20, 40, 80)
    ]
    assert all(a >= b - 1e-6 for a, b in itertools.pairwise(durations))
    assert durations[0] > durations[-1]  # and the pump does bind here


def test_a_pump_above_the_rate_limited_flows_changes_nothing(robot, flow):
    big = flow.max_rate_flow(robot.v_max) * 1.01
    rng = np.random.default_rng(4)
    for _ in range(3):
        q0, q1 = _random_move(robot, rng, 7)
        free = time_path([q0, q1], robot.v_max, robot.a_max)
        pumped = time_path([q0, q1], robot.v_max, robot.a_max, flow, big)
        assert pumped.duration == pytest.approx(free.duration, rel=1e-9)


def test_rate_limited_flow_bounds_every_flow(robot, flow):
    rng = np.random.default_rng(5)
    Q = np.array([robot.random_q(rng) for _ in range(500)])
    V = rng.uniform(-1, 1, Q.shape) * robot.v_max
    assert flow.flow(Q, V).max() <= flow.max_rate_flow(robot.v_max)


def test_flow_of_a_swing_cylinder_extending_and_retracting(robot, flow):
    hyd = robot.spec.hydraulics
    cyl = next(a for a in hyd.actuators if a.position == "swing1")
    q = robot.q_default()
    v = np.zeros(robot.nq)
    v[robot.index("swing1")] = 0.1
    a_piston = math.pi * cyl.bore_m**2 / 4
    a_annulus = a_piston - math.pi * cyl.rod_m**2 / 4
    eta = hyd.volumetric_efficiency
    assert flow.flow(q[None], v[None])[0] == pytest.approx(a_piston * cyl.lever_m_rad * 0.1 / eta)
    assert flow.flow(q[None], -v[None])[0] == pytest.approx(a_annulus * cyl.lever_m_rad * 0.1 / eta)


def test_flow_of_the_arm_pistons_by_finite_differences(robot, flow):
    from flexdrake.robot.pistons import piston_strokes

    spec = robot.spec
    hyd = spec.hydraulics
    rng = np.random.default_rng(6)
    q = robot.q_default()
    q[robot.index("arm1_qx")], q[robot.index("arm1_qy")] = rng.uniform(-0.3, 0.3, 2)
    v = np.zeros(robot.nq)
    v[robot.index("arm1_qx")], v[robot.index("arm1_qy")] = 0.1, -0.07
    h = 1e-5
    args = (spec.arm.piston_offset_m, spec.arm.piston_span_m)
    qx, qy = q[robot.index("arm1_qx")], q[robot.index("arm1_qy")]
    y1 = piston_strokes(qx + h * 0.1, qy - h * 0.07, *args)
    y0 = piston_strokes(qx - h * 0.1, qy + h * 0.07, *args)
    rate = (y1 - y0) / (2 * h)
    ap = math.pi * hyd.arm_piston_bore_m**2 / 4
    aa = ap - math.pi * hyd.arm_piston_rod_m**2 / 4
    expected = np.sum(np.where(rate > 0, ap, aa) * np.abs(rate)) / hyd.volumetric_efficiency
    assert flow.flow(q[None], v[None])[0] == pytest.approx(expected, rel=1e-5)


def test_drive_lower_bound_is_the_tracked_vehicles_and_the_legs_meet_it():
    from flexdrake.planning.drive import drive_lower_bound, legs, time_legs
    from flexdrake.planning.timing import trapezoid_time
    from flexdrake.robot import build

    robot = build()
    rng = np.random.default_rng(3)
    idx = [robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz")]
    for _ in range(40):
        q0 = robot.q_default().copy()
        q0[idx] = [*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        q1 = q0.copy()
        q1[idx] = [*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]
        lb = drive_lower_bound(robot, q0, q1)
        dq = q1[idx] - q0[idx]
        dq[2] = (dq[2] + np.pi) % (2 * np.pi) - np.pi  # the shortest turn
        per_axis = float(trapezoid_time(dq, robot.v_max[idx], robot.a_max[idx]).max())
        W = legs(robot, q0, q1[idx][None, :2], q1[idx][2])
        d = float(time_legs(robot, W).duration)
        assert per_axis <= lb + 1e-9  # tighter than the per-position bound
        assert lb <= d + 1e-9  # the planner's direct legs never beat it
    # aligned: drive straight ahead along the heading, no turns -> the legs take the bound
    q0 = robot.q_default().copy()
    q1 = q0.copy()
    q1[idx[0]] = 1.5
    W = legs(robot, q0, q1[idx][None, :2], q1[idx][2])
    assert float(time_legs(robot, W).duration) == pytest.approx(drive_lower_bound(robot, q0, q1))


def test_displaced_volume_bounds_the_integrated_flow_row_by_row(robot, flow):
    """volumes() of a batch equals volume() row by row, and no straight motion draws less:
    the integral of the flow along the segment (fine midpoint rule) is at least the volume."""
    rng = np.random.default_rng(11)
    pairs = [_random_move(robot, rng) for _ in range(6)]
    Q0, Q1 = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    batch = flow.volumes(Q0, Q1)
    assert batch.shape == (6,)
    for k in range(6):
        assert batch[k] == flow.volume(Q0[k], Q1[k])
        s = (np.arange(4000) + 0.5) / 4000
        Q = Q0[k] + s[:, None] * (Q1[k] - Q0[k])
        drawn = flow.flow(Q, np.tile(Q1[k] - Q0[k], (len(s), 1))).mean()
        assert drawn >= batch[k] * (1 - 1e-6)


def test_the_segment_bound_never_exceeds_the_rest_timing_of_a_polyline(robot, flow):
    """The detour times resting at the corners only where the fastest blend is not below
    ``path_time`` (the segments' rest-to-rest bounds, trapezoids and pump): that is sound
    only if no toppra rest timing of the polyline beats it."""
    from flexdrake.planning.shortcut import path_time, segment_time
    from flexdrake.planning.timing import concatenate

    pump = 0.6 * flow.max_rate_flow(robot.v_max)  # the pump binds on some segments
    cost = segment_time(robot, flow, pump)
    rng = np.random.default_rng(21)
    for _ in range(6):
        q0, q1 = _random_move(robot, rng)
        _, q2 = _random_move(robot, rng)
        W = np.array([q0, q1, q2])
        rest = concatenate(
            [time_path(W[i : i + 2], robot.v_max, robot.a_max, flow, pump) for i in range(2)]
        )
        assert path_time(cost, W) <= rest.duration * (1 + 1e-9)
