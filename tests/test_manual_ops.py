"""Operation files and the console model (no world needed)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexdrake.errors import InputError
from flexdrake.manual import ConsoleConfig, ops, sample, timeline
from flexdrake.manual.console import operation_start
from flexdrake.planning.timing import trapezoid_distance, trapezoid_time
from flexdrake.robot import build, load_spec


@pytest.fixture(scope="module")
def robot():
    return build(load_spec())


CSV = """part,amount,unit,duration_s,note
swing2,-20,deg,,raise the arm
bend_down,,,3.0,hold the lever
turn1,-,,2.5,other way
suspension,100,mm,,
turn2,0.5,rad,,
wait,,,30,cut
"""


def test_csv_reads_units_and_directions(robot):
    o = ops.read_csv_text(CSV, robot, "ops.csv")
    assert [x.part for x in o] == ["swing2", "bend_down", "turn1", "suspension", "turn2", "wait"]
    assert o[0].amount == pytest.approx(math.radians(-20))
    assert o[1].amount is None and o[1].duration_s == 3.0 and o[1].direction == 1.0
    assert o[2].direction == -1.0
    assert o[3].amount == pytest.approx(0.1)
    assert o[4].amount == pytest.approx(0.5)
    assert o[5].duration_s == 30 and o[0].note == "raise the arm"
    assert [x.line for x in o] == [2, 3, 4, 5, 6, 7]


@pytest.mark.parametrize(
    ("row", "words"),
    [
        ("swingX,10,deg,,", ["line 3", "part", "swingX", "unknown part"]),
        ("suspension,10,deg,,", ["line 3", "unit", "deg", "length"]),
        ("swing1,0.1,m,,", ["line 3", "unit", "'m'", "angle"]),
        ("swing1,,,,", ["line 3", "amount", "duration_s", "missing"]),
        ("swing1,10,deg,2,", ["line 3", "both"]),
        ("swing1,ten,deg,,", ["line 3", "amount", "'ten'", "number"]),
        ("swing1,x,,2,", ["line 3", "direction"]),
        ("wait,5,,,", ["line 3", "wait"]),
    ],
)
def test_csv_errors_name_line_and_field(robot, row, words):
    text = "part,amount,unit,duration_s,note\nswing1,5,deg,,\n" + row + "\n"
    with pytest.raises(InputError) as exc:
        ops.read_csv_text(text, robot, "my_ops.csv")
    msg = str(exc.value)
    assert "my_ops.csv" in msg
    for w in words:
        assert w in msg, msg


def test_csv_header_checked(robot):
    with pytest.raises(InputError, match="header"):
        ops.read_csv_text("part,amount\nswing1,5\n", robot, "x.csv")


def test_yaml_reads_and_names_lines(robot):
    text = (
        "- {part: swing2, amount_deg: -20}\n"
        "- {part: suspension, amount_m: 0.05, note: out}\n"
        "- {part: turn1, duration_s: 2, direction: '-'}\n"
    )
    o = ops.read_yaml_text(text, robot, "o.yaml")
    assert o[0].amount == pytest.approx(math.radians(-20))
    assert o[1].amount == pytest.approx(0.05) and o[1].note == "out"
    assert o[2].direction == -1.0 and o[2].duration_s == 2
    bad = "- {part: swing2, amount_deg: -20}\n- {part: suspension, amount_deg: 3}\n"
    with pytest.raises(InputError, match=r"o.yaml, line 2: unit"):
        ops.read_yaml_text(bad, robot, "o.yaml")
    with pytest.raises(InputError, match=r"line 2: both amount_deg and duration_s are missing"):
        ops.read_yaml_text("- {part: swing2, amount_deg: 1}\n- {part: swing2}\n", robot, "o.yaml")


def test_round_trip_csv_and_yaml(robot):
    o = ops.read_csv_text(CSV, robot)
    again = ops.read_csv_text(ops.to_csv_text(o, robot), robot)
    yaml_again = ops.read_yaml_text(ops.to_yaml_text(o, robot), robot)
    for a, b, c in zip(o, again, yaml_again, strict=True):
        for x in (b, c):
            assert (a.part, a.duration_s, a.direction, a.note) == (
                x.part,
                x.duration_s,
                x.direction,
                x.note,
            )
            assert (a.amount is None) == (x.amount is None)
            if a.amount is not None:
                assert x.amount == pytest.approx(a.amount, rel=1e-5)


def test_load_unknown_extension(tmp_path, robot):
    p = tmp_path / "ops.txt"
    p.write_text("x")
    with pytest.raises(InputError, match="extension"):
        ops.load(p, robot)
    with pytest.raises(InputError, match="not found"):
        ops.load(tmp_path / "none.csv", robot)


def test_trapezoid_formulas():
    # 90 deg at 10 deg/s, 20 deg/s^2: 0.5 s ramps, 9.5 s (independent arithmetic)
    v, a = math.radians(10), math.radians(20)
    assert trapezoid_time(math.radians(90), v, a) == pytest.approx(9.5)
    # short move: triangle, 2 sqrt(d / a)
    assert trapezoid_time(math.radians(1), v, a) == pytest.approx(2 * math.sqrt(1 / 20))
    assert trapezoid_distance(9.5, v, a) == pytest.approx(math.radians(90))


def test_operation_start_rule(robot):
    """The first operation at 0; the next on the first 0.01 s sample at or after the end plus
    the switching time; float noise on a sample does not push it to the next one."""
    assert operation_start(None, 1.0, 0.01) == 0.0
    assert operation_start(3.5, 1.0, 0.01) == pytest.approx(4.5, abs=1e-12)
    assert operation_start(3.5 + 1e-13, 1.0, 0.01) == pytest.approx(4.5, abs=1e-12)
    assert operation_start(3.5 - 1e-13, 1.0, 0.01) == pytest.approx(4.5, abs=1e-12)
    assert operation_start(3.5 + 1e-6, 1.0, 0.01) == pytest.approx(4.51, abs=1e-12)
    assert operation_start(0.123, 0.0, 0.05) == pytest.approx(0.15, abs=1e-12)
    # the console model's timeline starts every operation by this rule
    o = ops.read_csv_text(
        "part,amount,unit,duration_s,note\nswing2,-7.3,deg,,\nturn1,1.234,deg,,\nturn2,2,deg,,\n",
        robot,
    )
    motions, _, _ = timeline(o, robot, robot.q_default(), ConsoleConfig(switch_s=0.37))
    for prev, m in itertools.pairwise(motions):
        assert m.t_start_s == operation_start(prev.t_end_s, 0.37, 0.01)
        assert prev.t_end_s + 0.37 <= m.t_start_s + 1e-9 < prev.t_end_s + 0.37 + 0.01


def test_timeline_durations_and_switching(robot):
    o = ops.read_csv_text(
        "part,amount,unit,duration_s,note\nswing2,-30,deg,,\nturn1,90,deg,,\nwait,,,5,\n", robot
    )
    motions, q_end, warnings = timeline(o, robot, robot.q_default(), ConsoleConfig())
    assert [m.duration_s for m in motions] == pytest.approx([3.5, 9.5, 5.0])
    assert [m.t_start_s for m in motions] == pytest.approx([0.0, 4.5, 15.0])
    assert q_end[robot.index("turn1")] == pytest.approx(math.pi / 2)
    assert not warnings
    cfg = ConsoleConfig(switch_s=2.5)
    motions, _, _ = timeline(o, robot, robot.q_default(), cfg)
    assert motions[-1].t_end_s == pytest.approx(3.5 + 9.5 + 5 + 2 * 2.5)


def test_limit_stops_with_warning(robot):
    o = ops.read_csv_text("part,amount,unit,duration_s,note\nswing1,100,deg,,\n", robot)
    motions, q_end, warnings = timeline(o, robot, robot.q_default(), ConsoleConfig())
    assert q_end[robot.index("swing1")] == pytest.approx(robot.q_upper[robot.index("swing1")])
    assert motions[0].limited and len(warnings) == 1 and "limit" in warnings[0]
    assert "line 2" in warnings[0]
    # the bend moves all four joints: the first to reach its limit stops all of them
    q0 = robot.q_from_dict({"arm1_qy": math.radians(10)})
    o = ops.read_csv_text("part,amount,unit,duration_s,note\nbend_down,30,deg,,\n", robot)
    _, q_end, warnings = timeline(o, robot, q0, ConsoleConfig())
    assert q_end[robot.index("arm1_qy")] == pytest.approx(math.radians(22.5))
    assert q_end[robot.index("arm0_qy")] == pytest.approx(math.radians(12.5))


def test_crawler_forward_follows_heading(robot):
    q0 = robot.q_from_dict({"crawler_qz": math.radians(30)})
    o = ops.read_csv_text("part,amount,unit,duration_s,note\ncrawler_forward,1.0,m,,\n", robot)
    motions, q_end, _ = timeline(o, robot, q0, ConsoleConfig())
    x, y = q_end[robot.index("crawler_x")], q_end[robot.index("crawler_y")]
    assert (x, y) == pytest.approx((math.cos(math.radians(30)), math.sin(math.radians(30))))
    _t, Q = sample(motions, q0, 0.01)
    assert np.allclose(Q[-1], q_end)


PART_NAMES = [
    "crawler_forward",
    "crawler_turn",
    "turn1",
    "swing1",
    "swing2",
    "bend_up",
    "bend_down",
    "bend_left",
    "bend_right",
    "swing3",
    "suspension",
    "turn2",
    "grip",
]

op_strategy = st.tuples(
    st.sampled_from(PART_NAMES),
    st.one_of(
        st.floats(-120, 120).map(lambda v: ("amount", v)),
        st.floats(0, 6).map(lambda v: ("duration", v)),
    ),
    st.booleans(),
)


def _ops_text(items, robot):
    rows = ["part,amount,unit,duration_s,note"]
    for name, (kind, v), neg in items:
        unit = "deg" if robot.parts[name].unit == "rad" else "m"
        if kind == "amount":
            amount = v if unit == "deg" else v / 400.0
            rows.append(f"{name},{amount!r},{unit},,")
        else:
            rows.append(f"{name},{'-' if neg else ''},,{v!r},")
    return "\n".join(rows) + "\n"


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(op_strategy, min_size=1, max_size=8), st.integers(0, 2**31 - 1))
def test_console_rule_on_random_operation_files(robot, items, seed):
    """At every sample the moving positions belong to one part, at or below its rate, and
    every position stays within its limits."""
    o = ops.read_csv_text(_ops_text(items, robot), robot)
    rng = np.random.default_rng(seed)
    q0 = robot.random_q(rng, base_range_m=1.0)
    cfg = ConsoleConfig(switch_s=float(rng.uniform(0, 1.5)))
    motions, q_end, _ = timeline(o, robot, q0, cfg)
    t, Q = sample(motions, q0, cfg.dt_s)
    dt = np.diff(t)
    assert np.all(dt > 0) and np.all(dt <= cfg.dt_s + 1e-12)
    assert np.allclose(Q[-1], q_end, atol=1e-9)
    # independent: which parts could have produced each step's set of moving positions
    part_pos = {n: {robot.index(p) for p, _ in robot.parts[n].positions} for n in PART_NAMES}
    dQ = np.diff(Q, axis=0)
    for k in range(len(dQ)):
        moving = set(np.flatnonzero(np.abs(dQ[k]) > 1e-12).tolist())
        if not moving:
            continue
        owners = [n for n, pos in part_pos.items() if moving <= pos]
        assert owners, f"step {k}: positions {moving} belong to no single part"
        # at or below the rate of that part (the smallest of its positions' rates)
        rate = min(min(robot.v_max[list(part_pos[n])]) for n in owners)
        if owners[0] == "crawler_forward":
            speed = math.hypot(*dQ[k][list(moving)]) / dt[k]
        else:
            speed = np.abs(dQ[k][list(moving)]).max() / dt[k]
        assert speed <= rate * (1 + 1e-9) + 1e-12, (k, owners, speed, rate)
    inside = (Q >= robot.q_lower - 1e-9) & (Q <= robot.q_upper + 1e-9)
    assert inside[:, np.isfinite(robot.q_lower)].all() or not robot.within_limits(q0)


def test_two_parts_at_once(robot):
    o = ops.read_csv_text(
        "part,amount,unit,duration_s,note\nswing2,-30,deg,,\nturn1,90,deg,,\nbend_up,5,deg,,\n",
        robot,
    )
    one, _, _ = timeline(o, robot, robot.q_default(), ConsoleConfig())
    two, _, _ = timeline(o, robot, robot.q_default(), ConsoleConfig(max_parts_at_once=2))
    assert [m.group for m in two] == [0, 0, 1]
    assert two[-1].t_end_s == pytest.approx(9.5 + 1.0 + trapezoid_time(math.radians(5), *(
        math.radians(10), math.radians(20))))  # fmt: skip
    assert two[-1].t_end_s < one[-1].t_end_s


def test_config_validation():
    from flexdrake.errors import SpecError

    for bad in (
        ConsoleConfig(max_parts_at_once=0),
        ConsoleConfig(switch_s=-1),
        ConsoleConfig(on_contact="panic"),
        ConsoleConfig(dt_s=0),
    ):
        with pytest.raises(SpecError, match="ConsoleConfig"):
            bad.validate()
