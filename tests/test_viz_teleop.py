"""Teleop, headless: the step function fed with lever commands. Its trajectory is what the
recorded operation file gives under the console rules (recomputed here independently, by
integrating the velocity profile), one part moves at a time at or below its rate, limits
stop a part exactly there, and the app checks and colours every update."""

import csv
import io
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad

from flexdrake.errors import InputError
from flexdrake.manual.console import operation_start
from flexdrake.viz.teleop import TeleopConfig, TeleopSession


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build

    return build()


def _start(robot):
    return robot.q_from_dict({"swing2": -math.radians(45)})


def _rate(robot, part):
    idx = [robot.index(n) for n, _ in part.positions]
    return float(np.min(robot.v_max[idx])), float(np.min(robot.a_max[idx]))


def _stroke(tau, D, r, a):
    """Distance along a rest-to-rest move of length D: the integral of its velocity
    v = min(a t, v_peak, a (T - t)) (a different route from the code's closed form)."""
    if D == 0:
        return 0.0
    vp = min(r, math.sqrt(D * a))
    T = D / vp + vp / a
    tau = min(max(tau, 0.0), T)
    val, _ = quad(lambda t: max(0.0, min(a * t, vp, a * (T - t))), 0.0, tau,
                  points=[vp / a, T - vp / a], epsabs=1e-12, epsrel=1e-12, limit=200)  # fmt: skip
    return val, T


def _replay(robot, ops_csv, start_q, times, switch_s=1.0, dt=0.01):
    """q at ``times`` from the operation file, by the console rules: the start rule is the
    console model's (one definition), the motion is integrated here independently."""
    rows = list(csv.DictReader(io.StringIO(ops_csv)))
    motions, q, t = [], start_q.copy(), None
    for row in rows:
        part = robot.parts[row["part"]]
        amount = float(row["amount"]) * (math.pi / 180 if row["unit"] == "deg" else 1.0)
        r, a = _rate(robot, part)
        t = operation_start(t, switch_s, dt)
        _, T = _stroke(0.0, abs(amount), r, a) if amount else (0, 0.0)
        heading = q[robot.index("crawler_qz")]
        motions.append((t, part, amount, r, a, heading, q.copy()))
        q = _apply(robot, part, q, amount, heading)
        t += T
    out = []
    for tt in times:
        qq = start_q.copy()
        for t0, part, amount, r, a, heading, _ in motions:
            if tt <= t0 or amount == 0:
                continue
            s, _ = _stroke(tt - t0, abs(amount), r, a)
            qq = _apply(robot, part, qq, math.copysign(s, amount), heading)
        out.append(qq)
    return np.array(out)


def _apply(robot, part, q, s, heading):
    q = q.copy()
    if part.kind == "heading":
        q[robot.index("crawler_x")] += math.cos(heading) * s
        q[robot.index("crawler_y")] += math.sin(heading) * s
    else:
        for n, sign in part.positions:
            q[robot.index(n)] += sign * s
    return q


PARTS = ["crawler_forward", "crawler_turn", "turn1", "swing1", "swing2", "bend_down",
         "bend_left", "swing3", "suspension", "turn2", "grip"]  # fmt: skip


@settings(max_examples=120, deadline=None)
# hypothesis's minimal counter-example to the old code (7.6e-5 off): swing1 held past its limit
# (it stops there at 3.5 s, the lever is let go at 4.54 s) stamped the samples of that push
# with the operator's time, so they overlapped the crawler operation the file starts at 4.5 s
@example(script=[("swing1", -1, 83, 0), ("crawler_forward", -1, 2, 0)], dt=0.0546875)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(PARTS), st.sampled_from([-1, 1]), st.integers(1, 90), st.integers(0, 40)
        ),
        min_size=1,
        max_size=5,
    ),
    st.floats(0.01, 0.06),
)
def test_session_replays_exactly(robot, script, dt):
    session = TeleopSession(robot, _start(robot))
    for part, direction, hold, idle in script:
        for _ in range(hold):
            session.step({part: direction}, dt)
        for _ in range(idle):
            session.step({}, dt)
    session.stop()
    times = np.array([t for t, _ in session.samples])
    Q = np.array([q for _, q in session.samples])
    assert np.all(np.diff(times) >= 0)  # the simulated time never runs back
    ref = _replay(robot, session.operations_csv(), _start(robot), times)
    np.testing.assert_allclose(Q, ref, atol=1e-6, rtol=0)
    # the console rule: one part moves between samples, at most at its rate
    for (t0, q0), (t1, q1) in zip(session.samples[:-1], session.samples[1:], strict=True):
        moved = np.flatnonzero(np.abs(q1 - q0) > 1e-12)
        if not len(moved) or t1 <= t0:
            continue
        owners = [p for p, part in robot.parts.items()
                  if set(moved) <= {robot.index(n) for n, _ in part.positions}]  # fmt: skip
        assert owners, [robot.position_names[i] for i in moved]
        r, _ = _rate(robot, robot.parts[owners[0]])
        step = np.abs(q1 - q0)[moved].max()
        if robot.parts[owners[0]].kind == "heading":
            d = q1 - q0
            step = float(np.hypot(d[robot.index("crawler_x")], d[robot.index("crawler_y")]))
        assert step <= r * (t1 - t0) * (1 + 1e-9) + 1e-12


def test_push_past_a_limit_ends_there(robot):
    """A lever held on after its part reached a limit: the operation ends at the limit (the
    rest of the push is idle time), the samples never run past it, and the next operation
    starts the switching time after it, as the operation file replays."""
    dt = 0.0546875
    session = TeleopSession(robot, _start(robot))
    for _ in range(83):  # 4.54 s of swing1 -; it reaches its limit at 3.5 s
        session.step({"swing1": -1}, dt)
    for _ in range(2):
        session.step({"crawler_forward": -1}, dt)
    session.stop()
    first, second = session.operations
    r, a = _rate(robot, robot.parts["swing1"])
    room = -robot.q_lower[robot.index("swing1")]  # swing1 starts at 0
    assert first.amount == pytest.approx(-room, abs=1e-12)
    assert first.duration_s == pytest.approx(room / r + r / a, abs=1e-12)
    assert second.t_start_s == pytest.approx(4.5, abs=1e-12)
    times = [t for t, _ in session.samples]
    assert times == sorted(times)
    assert max(t for t in times if t < second.t_start_s) == pytest.approx(3.5, abs=1e-12)
    Q = np.array([q for _, q in session.samples])
    ref = _replay(robot, session.operations_csv(), _start(robot), np.array(times))
    np.testing.assert_allclose(Q, ref, atol=1e-9, rtol=0)


def test_limit_stops_exactly(robot):
    session = TeleopSession(robot, _start(robot))
    i = robot.index("swing1")
    for _ in range(2000):
        session.step({"swing1": 1}, 0.05)
    session.stop()
    assert session.q[i] == pytest.approx(robot.q_upper[i], abs=1e-12)
    assert max(q[i] for _, q in session.samples) <= robot.q_upper[i] + 1e-12
    assert robot.limit_violation(session.q) == 0.0
    # at the limit a further push does nothing (no empty operation recorded)
    n = len(session.operations)
    session.step({"swing1": 1}, 0.05)
    session.stop()
    assert len(session.operations) == n


def test_one_part_at_a_time(robot):
    session = TeleopSession(robot, _start(robot))
    res = session.step({"turn1": 1, "swing1": 1}, 0.1)
    assert res.moving == ["turn1"] and res.ignored == ["swing1"]
    free = TeleopSession(robot, _start(robot), TeleopConfig(one_part_at_a_time=False))
    res = free.step({"turn1": 1, "swing1": 1}, 0.1)
    assert sorted(res.moving) == ["swing1", "turn1"]
    free.stop()
    with pytest.raises(InputError, match="one-part-at-a-time"):
        free.operations_csv()
    with pytest.raises(InputError, match="unknown part"):
        session.step({"swing9": 1}, 0.1)


def test_idle_time_is_not_simulated(robot):
    session = TeleopSession(robot, _start(robot))
    for _ in range(10):
        session.step({"turn1": 1}, 0.1)
    session.stop()
    end = session.duration_s
    for _ in range(100):
        session.step({}, 0.1)  # the operator thinks for 10 s
    assert session.duration_s == end
    session.step({"swing1": 1}, 0.0)
    assert session.t == pytest.approx(math.ceil((end + 1.0) / 0.01 - 1e-9) * 0.01)


def test_app_checks_and_colours(robot):
    from pydrake.geometry import Meshcat

    from flexdrake.viz.teleop_app import TeleopApp, lever_name
    from flexdrake.world import build_world

    world = build_world(robot, None)
    meshcat = Meshcat()
    session = TeleopSession(robot, robot.q_from_dict({"swing2": 0.3}))
    app = TeleopApp(meshcat, world, session)
    # swing2 + folds the boom towards the column: the check must see the column come close
    seen = set()
    for _ in range(120):
        st_ = app.tick(0.05, {"swing2": 1})
        seen |= st_.yellow | st_.red
        if st_.red:
            break
    assert {"column", "segment0"} & seen, seen
    assert app.rate_hz() >= 30.0
    # the sliders are the levers
    meshcat.SetSliderValue(lever_name("turn1"), 1.0)
    assert app.commands() == {"turn1": 1}


@pytest.mark.parametrize("hold_ticks", [2, 7, 40])
def test_release_brakes_at_once(robot, hold_ticks):
    """Held for h s then let go: the part brakes from that moment at its acceleration, so the
    operation lasts h + v(h) / a and covers the distance travelled plus v(h)^2 / (2 a)."""
    dt = 0.05
    session = TeleopSession(robot, _start(robot))
    for _ in range(hold_ticks):
        session.step({"turn1": 1}, dt)
    session.stop()
    (op,) = session.operations
    r, a = _rate(robot, robot.parts["turn1"])
    h = hold_ticks * dt
    v = min(a * h, r)
    travelled, _ = quad(lambda t: min(a * t, r), 0.0, h, points=[r / a])
    assert op.duration_s == pytest.approx(h + v / a, abs=1e-9)
    assert op.amount == pytest.approx(travelled + v * v / (2 * a), abs=1e-9)


def test_record_replays_through_flexdrake_manual(robot):
    """The recorded file, read and timed by flexdrake.manual (the console model that
    ``flexdrake manual`` runs), gives the session's trajectory to 1e-6 at every sample."""
    from flexdrake.manual import ConsoleConfig, sample, timeline
    from flexdrake.manual.ops import read_csv_text

    rng = np.random.default_rng(7)
    session = TeleopSession(robot, _start(robot))
    for _ in range(6):
        part = PARTS[rng.integers(len(PARTS))]
        direction = int(rng.choice([-1, 1]))
        for _ in range(int(rng.integers(5, 120))):
            session.step({part: direction}, 0.01)  # console ticks on the 0.01 s grid
        for _ in range(int(rng.integers(0, 50))):
            session.step({}, 0.01)
    session.stop()  # the last lever: released, braking on the grid
    ops = read_csv_text(session.operations_csv(), robot.parts)
    # the record is lossless: the strokes read back are the session's, to the bit
    assert [op.amount for op in ops] == [op.amount for op in session.operations]
    motions, q_end, warnings = timeline(ops, robot, _start(robot), ConsoleConfig())
    assert not warnings
    t, Q = sample(motions, _start(robot), 0.01)
    assert t[-1] == pytest.approx(session.duration_s, abs=1e-9)
    np.testing.assert_allclose(q_end, session.q, atol=1e-9)
    for ts, qs in session.samples:
        # on the 0.01 s grid while a part moves; an operation's end lies between samples,
        # and its posture holds at the next one (the switching time follows)
        k = min(math.ceil(ts / 0.01 - 1e-9), len(t) - 1)
        np.testing.assert_allclose(Q[k], qs, atol=1e-6, rtol=0)


@pytest.mark.slow
def test_teleop_cli_runs_and_records(tmp_path, capsys):
    import json

    import trimesh

    from flexdrake.cli import main

    box = trimesh.creation.box([2.5, 2.5, 0.02])
    box.apply_translation([0, 0, -0.01])
    box.export(tmp_path / "floor.stl")
    rec = tmp_path / "ops.csv"
    args = ["teleop", "--environment", str(tmp_path / "floor.stl"), "--duration", "0.4",
            "--record", str(rec), "--json"]  # fmt: skip
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["operations"] == 0 and out["updates"] >= 3
    assert rec.read_text().splitlines() == ["part,amount,unit,duration_s,note"]
    assert main([*args[:-3], "--all-parts", "--record", str(rec)]) == 2
    assert "one-part-at-a-time" in capsys.readouterr().err


@pytest.mark.slow
def test_record_through_the_manual_cli_and_view(robot, tmp_path, capsys):
    """End to end: a teleop session recorded, ``flexdrake manual`` replays the file in the
    activity (manual_trajectory.csv equals the session to 1e-6), ``flexdrake view`` shows it."""
    import json

    import trimesh

    from flexdrake.cli import main
    from flexdrake.planning import Activity
    from flexdrake.planning.activity import start_posture

    box = trimesh.creation.box([2.5, 2.5, 0.02])
    box.apply_translation([0, 0, -0.01])
    box.export(tmp_path / "floor.stl")
    (tmp_path / "act.yaml").write_text(
        "environment:\n  - {file: floor.stl}\n"
        "start:\n  base: {x_m: 0.1, y_m: 0.0, yaw_deg: 30}\n  posture_deg: {swing2: -45}\n"
        "steps:\n  - {name: home, kind: posture, posture_deg: {swing2: -45}}\n"
    )
    q0 = start_posture(Activity.load(tmp_path / "act.yaml"), robot)
    session = TeleopSession(robot, q0)
    for part, d, n in [("turn1", 1, 150), ("crawler_forward", -1, 60), ("swing2", 1, 90)]:
        for _ in range(n):
            session.step({part: d}, 0.01)
        session.stop()
    (tmp_path / "ops.csv").write_text(session.operations_csv())
    out = tmp_path / "out"
    args = ["manual", str(tmp_path / "ops.csv"), "--activity", str(tmp_path / "act.yaml")]
    assert main([*args, "-o", str(out), "--json"]) in (0, 1)
    capsys.readouterr()
    data = np.loadtxt(out / "manual_trajectory.csv", delimiter=",", skiprows=1)
    t, Q = data[:, 0], data[:, 1:]
    assert t[-1] == pytest.approx(session.duration_s, abs=1e-6)
    # the file keeps only the ends of each stretch where the robot stands still: linear in t
    for ts, qs in session.samples:
        q_file = np.array([np.interp(ts, t, Q[:, j]) for j in range(Q.shape[1])])
        np.testing.assert_allclose(q_file, qs, atol=1e-6, rtol=0)
    view = ["view", str(out / "manual.json"), "--activity", str(tmp_path / "act.yaml"), "--json"]
    assert main(view) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["kind"] == "manual" and res["duration_s"] == pytest.approx(session.duration_s)
