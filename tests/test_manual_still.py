"""Issue 24, case 4: a still stretch (a wait, a switch, a lever held at a limit) costs the manual
simulation nothing however long it is; the samples kept are the dense ones where the robot
moves, and the run's figures are those of the dense samples (checked independently)."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexdrake.manual import ConsoleConfig, ops, sample, simulate, timeline
from flexdrake.manual.console import MAX_RUN_S, expand, knots
from flexdrake.results import Status

HEADER = "part,amount,unit,duration_s,note\n"


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build, load_spec

    return build(load_spec())


@pytest.fixture(scope="module")
def world(robot):
    from pydrake.math import RigidTransform

    from flexdrake.environment import Environment
    from flexdrake.world import build_world

    env = Environment()
    env.add_box("floor", [6, 6, 0.1], RigidTransform([1.0, 0.5, -0.05]))
    # a post beside the straight arm: turn1 +34 deg or so brings the arm into it
    env.add_box("post", [0.4, 0.3, 1.0], RigidTransform([2.3, 1.25, 1.9]))
    return build_world(robot, env, margin_m=0.02)


item = st.one_of(
    st.tuples(st.just("wait"), st.just(""), st.floats(0, 3)),
    st.tuples(
        st.just("amount"), st.sampled_from(["turn1", "swing2", "bend_up", "turn2"]),
        st.floats(-50, 50),
    ),
    st.tuples(st.just("duration"), st.sampled_from(["turn1", "swing3"]), st.floats(0, 4)),
)  # fmt: skip


def _text(items) -> str:
    rows = []
    for kind, part, v in items:
        if kind == "wait":
            rows.append(f"wait,,,{v!r},")
        elif kind == "duration":
            rows.append(f"{part},-,,{v!r},")
        else:
            rows.append(f"{part},{v!r},deg,,")
    return HEADER + "\n".join(rows) + "\n"


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(item, min_size=1, max_size=7), st.floats(0, 1.5), st.floats(-0.5, 0.5))
def test_knots_are_the_dense_samples(robot, items, switch_s, tb):
    """The rows of knots() are samples of sample() (same times, same postures); every dense
    sample is the rows linearly interpolated, and so are the central differences (flow)."""
    o = ops.read_csv_text(_text(items), robot)
    cfg = ConsoleConfig(switch_s=switch_s)
    motions, _, _ = timeline(o, robot, robot.q_default(), cfg)
    t_d, Q_d = sample(motions, robot.q_default(), cfg.dt_s)
    total = t_d[-1]
    k, t, Q = knots(motions, robot.q_default(), cfg.dt_s, [total / 2 + tb])
    assert k[0] == 0 and k[-1] == len(t_d) - 1 and np.all(np.diff(k) > 0)
    assert np.array_equal(t, t_d[k]) and np.array_equal(Q, Q_d[k])
    assert np.array_equal(expand(k, Q), Q_d)
    Q_i = np.stack([np.interp(t_d, t, Q[:, j]) for j in range(robot.nq)], axis=1)
    assert np.allclose(Q_i, Q_d, rtol=0, atol=1e-12)
    if len(t_d) > 2:
        V_d = np.gradient(Q_d, t_d, axis=0)
        assert np.allclose(np.gradient(Q, t, axis=0), V_d[k], rtol=0, atol=1e-9)
    # a dropped sample lies inside a still stretch: it and both neighbours are equal
    dropped = np.setdiff1d(np.arange(len(t_d)), k)
    if len(dropped):
        assert np.all(Q_d[dropped - 1] == Q_d[dropped]) and np.all(Q_d[dropped + 1] == Q_d[dropped])


def _trapezoid_s(t, d, v, a):
    """By hand: the rest-to-rest trapezoid's distance at t (d > v^2 / a: it cruises)."""
    ta, T = v / a, d / v + v / a
    t = np.clip(t, 0.0, T)
    return np.where(
        t < ta,
        0.5 * a * t**2,
        np.where(t <= T - ta, 0.5 * a * ta**2 + v * (t - ta), d - 0.5 * a * (T - t) ** 2),
    )


def test_a_long_wait_runs_in_bounded_memory_with_the_dense_figures(world, robot):
    """Wait 10^5 s (the per-operation bound), sweep turn1 40 deg through the post, wait 10^5 s,
    sweep back: 2 x 10^7 samples, whose dense (n, nq) array alone would take 2.9 GB. The peak
    memory is that of the same run with 1 s waits; the duration and the first touch are those
    computed by hand (the trapezoid) and by the exact check of each sample of the sweep."""
    long_text = HEADER + "wait,,,1e5,\nturn1,40,deg,,\nwait,,,1e5,\nturn1,-40,deg,,\n"
    short_text = long_text.replace("1e5", "1")
    q0 = robot.q_default()
    peaks = {}
    runs = {}
    for name, text in (("short", short_text), ("long", long_text)):
        o = ops.read_csv_text(text, robot)
        tracemalloc.start()
        runs[name] = simulate(o, world, q0)
        peaks[name] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    run = runs["long"]
    dense_bytes = run.samples * robot.nq * 8
    assert run.samples == 20_001_201 and dense_bytes > 2.8e9
    assert peaks["long"] < 1.3 * peaks["short"] + 5e6 and peaks["long"] < dense_bytes / 50
    assert run.trajectory_rows < 2000 and run.checked_configurations < 2000
    # the duration by hand: each operation starts on the first 0.01 s sample after the end
    # of the one before plus the 1 s switch; a 40 deg turn1 sweep cruises (d > v^2 / a)
    i = robot.index("turn1")
    v, a, d = robot.v_max[i], robot.a_max[i], math.radians(40)
    T = d / v + v / a
    t1 = 1e5 + 1.0  # on the grid
    t2 = math.ceil((t1 + T + 1.0) / 0.01 - 1e-9) * 0.01
    t3 = t2 + 1e5 + 1.0
    assert run.duration_s == pytest.approx(t3 + T, abs=1e-6)
    assert run.status == Status.COLLIDING and len(run.contacts) == 2
    # the first touch by the exact check of every sample of the first sweep
    ts = np.arange(0, math.ceil(T / 0.01) + 1) * 0.01
    E = []
    for s in _trapezoid_s(ts, d, v, a):
        q = q0.copy()
        q[i] += s
        E.append(world.verify(q).min_clearance_m)
    E = np.array(E)
    assert (E < 0).any()
    assert run.first_contact_s == pytest.approx(t1 + ts[np.argmax(E < 0)], abs=1e-6)
    # the moment of contact: the first sample within the margin (exactly so, as the
    # fast check's bracket is settled by the exact check where it straddles the margin)
    j = int(np.argmax(E < world.margin_m))
    assert run.first_within_margin_s == pytest.approx(t1 + ts[j], abs=1e-6)
    # the same verdict as the short run, shifted by the extra waiting
    short = runs["short"]
    assert run.first_contact_s - short.first_contact_s == pytest.approx(1e5 - 1, abs=1e-6)
    assert run.min_clearance_m == pytest.approx(short.min_clearance_m, abs=1e-9)


def test_a_contact_held_through_a_long_wait_is_one_interval(world, robot):
    """turn1 +36 deg ends inside the post; the robot then waits 10^5 s in contact: one
    interval from the sweep to the start of the way back, touching, checked once."""
    text = HEADER + "turn1,36,deg,,\nwait,,,1e5,\nturn1,-36,deg,,\n"
    q0 = robot.q_default()
    run = simulate(ops.read_csv_text(text, robot), world, q0)
    i = robot.index("turn1")
    q_end = q0.copy()
    q_end[i] += math.radians(36)
    assert world.verify(q_end).min_clearance_m < 0  # independent: it ends touching
    v, a = robot.v_max[i], robot.a_max[i]
    T = math.radians(36) / v + v / a
    wait_start = math.ceil((T + 1.0) / 0.01 - 1e-9) * 0.01
    back = wait_start + 1e5 + 1.0
    assert run.status == Status.COLLIDING and run.contacts[0]["touching"]
    c = run.contacts[0]
    assert c["t_start_s"] < T and c["t_end_s"] >= back - 1e-6
    assert run.first_contact_s < T
    assert run.trajectory_rows < 2000
    stop = simulate(ops.read_csv_text(text, robot), world, q0, ConsoleConfig(on_contact="stop"))
    assert stop.duration_s == pytest.approx(run.first_within_margin_s)


def test_a_run_longer_than_its_bound_is_an_error(robot):
    from flexdrake.errors import InputError

    o = ops.read_csv_text(HEADER + "wait,,,1e5,\n" * 11, robot)
    motions, _, _ = timeline(o, robot, robot.q_default(), ConsoleConfig())
    assert motions[-1].t_end_s > MAX_RUN_S
    with pytest.raises(InputError, match="a run may last"):
        knots(motions, robot.q_default(), 0.01)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.001, 50), st.booleans()), min_size=1, max_size=8))
def test_replay_frames_left_out_lie_in_still_stretches(pieces):
    """The replay computes poses only at frames near a motion: every frame left out has the
    posture of the nearest computed frames on both sides (interpolated independently)."""
    from flexdrake.viz.replay import _moving_frames

    t, Q = [0.0], [np.zeros(2)]
    for dur, moves in pieces:
        t.append(t[-1] + dur)
        Q.append(Q[-1] + (np.array([dur, -1.0]) if moves else 0.0))
    t, Q = np.array(t), np.array(Q)
    times = np.arange(math.floor(t[-1] * 30 + 1e-9) + 1) / 30
    frames = _moving_frames(times, [(t, Q)])
    assert frames[0] == 0 and frames[-1] == len(times) - 1
    Qf = np.stack([np.interp(times, t, Q[:, j]) for j in range(2)], axis=1)
    out = np.setdiff1d(np.arange(len(times)), frames)
    if len(out):
        left = frames[np.searchsorted(frames, out) - 1]
        right = frames[np.searchsorted(frames, out)]
        assert np.array_equal(Qf[out], Qf[left]) and np.array_equal(Qf[out], Qf[right])


def test_replay_of_a_long_wait_costs_what_the_motion_costs(robot, tmp_path):
    """A manual-style trajectory that waits 10^4 s between two 4 s motions: 3 x 10^5 frames at
    30 fps, whose poses (frames x bodies x 4 x 4 doubles) would take over 0.5 GB; the replay's
    peak memory is that of the same motions with a 1 s wait."""
    from flexdrake.viz.replay import write_replay_html

    i = robot.index("turn1")
    peaks, infos = {}, {}
    for wait in (1.0, 1e4):
        s = np.linspace(0, 1, 401)
        t = np.r_[4 * s, 4 + wait + 4 * s]
        Q = np.tile(robot.q_default(), (len(t), 1))
        Q[:, i] = np.r_[0.5 * s, 0.5 - 0.5 * s]
        tracemalloc.start()
        infos[wait] = write_replay_html(
            tmp_path / f"{wait}.html", robot=robot, environment=None, t=t, Q=Q
        )
        peaks[wait] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert infos[1e4].frames > 3e5 and infos[1e4].duration_s == pytest.approx(1e4 + 8)
    assert infos[1e4].keyframes <= infos[1.0].keyframes + 4 * 40
    assert peaks[1e4] < peaks[1.0] + 30e6
