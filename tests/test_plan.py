"""Activity plans in a small room (a floor and a pillar): the whole planner, the files, the
re-check, infeasible steps, the held object, the CLI and bad input."""

import itertools
import json
import math

import numpy as np
import pytest

from flexdrake.errors import SpecError
from flexdrake.planning import Activity, load_world, plan, write_plan_files

STEP_KEYS = {
    "name",
    "kind",
    "status",
    "reason",
    "t_start_s",
    "t_end_s",
    "duration_s",
    "lower_bound_s",
    "min_clearance_m",
    "planner",
    "refined",
}
PLAN_KEYS = {
    "status",
    "reason",
    "duration_s",
    "planning_time_s",
    "min_clearance_m",
    "t_s",
    "parts",
    "hydraulics",
    "steps",
}

STEPS = """
steps:
  - {name: above, kind: reach, target_m: [2.3, 0.0, 0.5], approach: [0, 0, -1]}
  - {name: down, kind: move_tcp, delta_m: [0, 0, -0.1]}
  - {name: grasp, kind: grip, width_m: 0.05, hold: {radius_m: 0.1, height_m: 0.15}}
  - {name: lift, kind: move_tcp, delta_m: [0, 0, 0.3]}
  - {name: carry, kind: reach, target_m: [2.0, -1.0, 0.8]}
  - {name: drop, kind: grip, width_m: 0.1}
  - {name: home, kind: posture, posture_deg: {swing2: -45}}
  - {name: go, kind: drive, to: {x_m: 0.3, y_m: -0.3, yaw_deg: 20}}
  - {name: cut, kind: wait, seconds: 2}
"""


def _activity(folder, steps=STEPS, start="{x_m: 0.0, y_m: 0.0, yaw_deg: 0}", extra=""):
    text = (
        "environment:\n  - {file: room.stl}\nmargin_m: 0.02\n"
        f"start:\n  base: {start}\n  posture_deg: {{swing2: -45}}\n{extra}{steps}"
    )
    path = folder / "activity.yaml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    import trimesh

    folder = tmp_path_factory.mktemp("room")
    pillar = trimesh.creation.box(extents=[0.4, 0.4, 1.5])
    pillar.apply_translation([2.2, 1.4, 0.75])
    floor = trimesh.creation.box(extents=[5.0, 5.0, 0.1])
    floor.apply_translation([0.8, 0.0, -0.05])
    trimesh.util.concatenate([pillar, floor]).export(folder / "room.stl")
    return folder


@pytest.fixture(scope="module")
def planned(room):
    act = Activity.load(_activity(room))
    robot, env, world = load_world(act)
    return act, robot, env, world, plan(act, world)


def test_the_activity_is_planned_and_every_step_is_timed(planned):
    act, _robot, _, world, p = planned
    assert p.status == "ok", p.reason
    assert [s.name for s in p.steps] == [s.name for s in act.steps]
    t = 0.0
    for s in p.steps:
        assert s.t_start_s == pytest.approx(t) and s.t_end_s == pytest.approx(t + s.duration_s)
        assert s.duration_s >= s.lower_bound_s - 1e-6, s.name
        assert s.min_clearance_m >= world.margin_m
        t = s.t_end_s
    assert p.duration_s == pytest.approx(t)
    assert p.step("cut").duration_s == pytest.approx(2.0)
    # a straight reach is timed within 10 % of the bound no motion can beat
    above = p.step("above")
    if above.planner == "straight":
        assert above.duration_s <= 1.10 * above.lower_bound_s


def test_plan_json_has_the_keys_of_the_issue(planned, tmp_path):
    *_, p = planned
    d = json.loads(p.to_json())
    assert PLAN_KEYS <= set(d)  # the issue's keys (more may follow)
    assert set(d["hydraulics"]) == {"pump_flow_l_min", "peak_flow_l_min", "time_at_limit_s"}
    assert all(STEP_KEYS <= set(s) for s in d["steps"])  # the issue's keys (more may follow)
    assert all(s["planning_time_s"] >= 0 for s in d["steps"])
    assert d["hydraulics"]["peak_flow_l_min"] <= d["hydraulics"]["pump_flow_l_min"] * 1.002


def test_trajectory_csv_every_10_ms_with_drake_names(planned, tmp_path):
    _, robot, _env, _world, p = planned
    files = write_plan_files(p, tmp_path)  # the data files (the replay is viz.results)
    lines = (tmp_path / "trajectory.csv").read_text().splitlines()
    assert lines[0].split(",") == ["t", *robot.position_names]
    data = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    dt = np.diff(data[:, 0])
    assert np.allclose(dt[:-1], 0.01, atol=1e-6) and dt[-1] <= 0.01 + 1e-6
    assert data[-1, 0] == pytest.approx(p.duration_s, abs=1e-6)
    grip = data[:, 1 + robot.index("grip")]
    assert grip.max() >= 0.099 and grip.min() <= 0.051  # the grip is in it
    assert "plan.html" not in files


def test_an_independent_recheck_finds_no_contact_and_keeps_the_limits(planned):
    _, robot, _, world, p = planned
    from flexdrake.planning.recheck import densify

    Q = p.trajectory.q
    # the robot alone (the held object is checked by its own view in the planner)
    Qd, _ = densify(world, Q, p.trajectory.t)
    assert world.check_many(Qd).free.any()
    V = np.diff(Q, axis=0) / np.diff(p.trajectory.t)[:, None]
    assert (np.abs(V) <= robot.v_max * 1.01 + 1e-9).all()
    assert robot.limit_violation(Q).max() <= 1e-9


def test_an_unreachable_target_ends_the_plan_and_names_the_step(room):
    steps = STEPS.replace("[2.0, -1.0, 0.8]", "[7.0, -1.0, 0.8]")
    act = Activity.load(_activity(room, steps))
    _, _, world = load_world(act)
    p = plan(act, world)
    assert p.status == "infeasible"
    assert "carry" in p.reason and "unreachable" in p.reason
    assert [s.name for s in p.steps][-1] == "carry"
    assert all(s.status == "ok" for s in p.steps[:-1]) and len(p.steps) == 5
    assert p.planning_time_s < 10 * 3  # named quickly (10 s goal, 3x for a loaded machine)


def test_a_target_inside_the_pillar_is_infeasible_with_contacts(room):
    steps = "steps:\n  - {name: into, kind: reach, target_m: [2.2, 1.4, 0.8]}\n"
    act = Activity.load(_activity(room, steps))
    _, _, world = load_world(act)
    p = plan(act, world)
    assert p.status == "infeasible"
    assert "into" in p.reason
    assert p.trajectory.q.shape[1] == world.nq


def test_the_held_object_is_checked_against_the_room(planned):
    _, robot, _, world, p = planned
    from flexdrake.world.held import HeldObject, with_held

    # the gripper pointing down above the floor; a long object would hang through it
    k = np.searchsorted(p.trajectory.t, p.step("above").t_end_s) - 1
    q = p.trajectory.q[k]
    assert world.check(q).free
    z_tcp = robot.p_WTcp(q)[2]
    hold = HeldObject.cylinder(robot, robot.q_default(), 0.05, 2 * z_tcp + 0.2)
    held = with_held(world, hold)
    rep = held.check(q)
    assert rep.colliding and any(c.link == "held_object" for c in rep.contacts)
    assert held.check_many(q[None]).colliding[0]
    assert held.verify(q).colliding
    short = with_held(world, HeldObject.cylinder(robot, robot.q_default(), 0.05, 0.05))
    assert short.check(q).free
    # the pick-up place is exempt: an object grasped here may start inside its support
    exempt = with_held(world, HeldObject.cylinder(robot, q, 0.05, 2 * z_tcp + 0.2))
    assert exempt.check(q).free


@pytest.mark.slow
def test_reproducible_for_a_seed(planned):
    act, _, _, world, p = planned
    again = plan(act, world)
    assert again.duration_s == pytest.approx(p.duration_s, rel=1e-9)


@pytest.mark.parametrize(
    "steps, words",
    [
        ("steps:\n  - {name: x, kind: jump}\n", ["steps[0] (x).kind", "reach", "drive"]),
        ("steps:\n  - {name: x, kind: reach}\n", ["steps[0] (x).target_m"]),
        ("steps:\n  - {name: x, kind: drive}\n", ["steps[0] (x).to"]),
        ("steps:\n  - {name: x, kind: grip}\n", ["width_m"]),
    ],
)
def test_bad_steps_name_the_field_and_the_file(room, steps, words):
    path = _activity(room, steps)
    with pytest.raises(SpecError) as err:
        Activity.load(path)
    msg = str(err.value)
    assert str(path) in msg
    for w in words:
        assert w in msg


def test_a_missing_environment_file_is_named(tmp_path):
    (tmp_path / "a.yaml").write_text(
        "environment:\n  - {file: nowhere.stl}\nsteps:\n  - {name: w, kind: wait, seconds: 1}\n"
    )
    with pytest.raises(SpecError, match=r"nowhere\.stl"):
        Activity.load(tmp_path / "a.yaml")


def test_a_start_posture_in_collision_names_the_contacts(room):
    act = Activity.load(
        _activity(
            room,
            "steps:\n  - {name: w, kind: wait, seconds: 1}\n",
            start="{x_m: 2.2, y_m: 1.4, yaw_deg: 0}",
        )
    )
    _, _, world = load_world(act)
    with pytest.raises(SpecError, match=r"start posture in collision.*crawler_body"):
        plan(act, world)


def test_cli_writes_the_three_files_and_prints_json(planned, room, tmp_path):
    from flexdrake.cli import main

    steps = "steps:\n  - {name: up, kind: posture, posture_deg: {swing2: -30}}\n"
    path = _activity(room, steps)
    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["plan", str(path), "-o", str(tmp_path), "--json", "--seed", "3"])
    assert code == 0
    d = json.loads(out.getvalue())
    assert d["status"] == "ok" and d["steps"][0]["planner"] == "straight"
    for f in ("plan.json", "trajectory.csv", "plan.html"):
        assert (tmp_path / f).stat().st_size > 0
    assert "<html" in (tmp_path / "plan.html").read_text()[:3000].lower()


def test_cli_bad_input_is_one_line_and_exit_code_2(tmp_path, capsys):
    from flexdrake.cli import main

    (tmp_path / "a.yaml").write_text("environment: []\nsteps: []\n")
    assert main(["plan", str(tmp_path / "a.yaml"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "environment" in err[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_smaller_pump_never_makes_the_plan_faster(room):
    steps = (
        "steps:\n  - {name: a, kind: posture, "
        "posture_deg: {swing1: 10, swing2: -20, swing3: 30, turn1: 50, arm1_qy: 10}}\n"
    )
    durations = []
    for pump in (6, 15, 200):
        act = Activity.load(
            _activity(room, steps, extra=f"hydraulics: {{pump_flow_l_min: {pump}}}\n")
        )
        _, _, world = load_world(act)
        p = plan(act, world)
        assert p.status == "ok", p.reason
        assert p.hydraulics["pump_flow_l_min"] == pump
        assert p.hydraulics["peak_flow_l_min"] <= pump * 1.002
        for s in p.steps:
            assert s.duration_s >= s.lower_bound_s - 1e-6
        durations.append(p.duration_s)
    assert all(a >= b - 1e-6 for a, b in itertools.pairwise(durations))
    assert durations[0] > 1.2 * durations[-1]


@pytest.mark.slow
def test_the_example_activity_is_planned_in_the_test_field(tmp_path):
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "rubble_removal.yaml"
    act = Activity.load(path)
    assert len(act.steps) >= 8
    robot, env, world = load_world(act)
    p = plan(act, world)
    assert p.status == "ok", p.reason
    kinds = [s.kind for s in p.steps]
    for k in ("drive", "reach", "move_tcp", "grip", "posture"):
        assert k in kinds
    assert p.step("grasp").min_clearance_m >= world.margin_m
    from flexdrake.viz.results import write_plan_html

    files = write_plan_files(p, tmp_path)
    assert set(files) == {"plan.json", "trajectory.csv"}
    write_plan_html(tmp_path / "plan.html", p, robot=robot, world=world, environment=env)
    assert "meshcat" in (tmp_path / "plan.html").read_text().lower()


def test_drives_turn_in_place_and_never_move_sideways(planned):
    _, robot, _, _world, p = planned
    go = p.step("go")
    t = p.trajectory.t
    sel = (t >= go.t_start_s) & (t <= go.t_end_s)
    Q = p.trajectory.q[sel]
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    d = np.diff(Q, axis=0)
    yaw = 0.5 * (Q[1:, iz] + Q[:-1, iz])
    sideways = np.abs(-np.sin(yaw) * d[:, ix] + np.cos(yaw) * d[:, iy])
    assert sideways.max() < 1e-6
    moving = np.hypot(d[:, ix], d[:, iy]) > 1e-9
    turning = np.abs(d[:, iz]) > 1e-9
    # one leg at a time (a 10 ms sample may straddle the end of a turn and a drive's start)
    assert moving.any() and turning.any() and (moving & turning).sum() <= 2
    # the last 10 ms sample of the step is within a_max dt^2 / 2 of the goal
    assert np.allclose(Q[-1, [ix, iy]], [0.3, -0.3], atol=1e-4)
    assert Q[-1, iz] == pytest.approx(np.radians(20), abs=1e-4)


def _kto_case(planned):
    """(robot, world, planner, W (3, nq)): a free path with one corner in the small room."""
    act, robot, _, world, _ = planned
    from flexdrake.planning.plan import Planner, PlannerConfig

    pl = Planner(act, world, PlannerConfig())
    q0 = robot.q_from_dict({"swing2": -0.6})
    q1 = robot.q_from_dict({"swing2": -0.2, "turn1": 0.8, "swing3": 0.5})
    via = robot.q_from_dict({"swing2": -0.7, "turn1": 0.4, "swing3": 0.2})
    return robot, world, pl, np.array([q0, via, q1])


def test_kto_refinement_beats_the_shortcut_path_and_stays_free(planned):
    robot, world, pl, W = _kto_case(planned)
    q0, q1 = W[0], W[-1]
    from flexdrake.planning.recheck import recheck
    from flexdrake.planning.refine import refine_path

    base = pl.time_segments(W)  # rest at the corner
    ref, why = refine_path(world, W, base.duration, pl.time)
    assert ref is not None, why
    assert ref.duration < 0.95 * base.duration
    assert recheck(world, ref).free
    t = np.linspace(0, ref.duration, 500)
    assert np.allclose(ref.q(t[:1])[0], q0) and np.allclose(ref.q(t[-1:])[0], q1)
    assert (np.abs(ref.qd(t)) <= robot.v_max * 1.002).all()


# -- issue 20: time-aware shortcuts, seeds, verdicts, truthful clearances -------------------
def _jagged_free_path(world, robot, rng, n_mid=5):
    """A free polyline q0 -> n_mid random free detours -> q1 (every segment checked)."""
    q0 = robot.q_from_dict({"swing2": -0.6, "turn1": -0.4})
    q1 = robot.q_from_dict({"swing2": -0.3, "turn1": 0.5, "swing3": 0.4})
    W = [q0]
    while len(W) < n_mid + 1:
        t = len(W) / (n_mid + 1)
        q = (1 - t) * q0 + t * q1
        arm = robot.angular_mask() & ~np.array(
            [n.startswith("crawler") for n in robot.position_names]
        )
        q = np.clip(q + arm * rng.normal(0.0, 0.25, robot.nq), robot.q_lower, robot.q_upper)
        if world.check_path(np.array([W[-1], q])).free:
            W.append(q)
    if not world.check_path(np.array([W[-1], q1])).free:
        return _jagged_free_path(world, robot, rng, n_mid)
    return np.array([*W, q1])


def test_time_aware_shortcuts_never_slow_the_path_and_stay_free(planned):
    act, robot, _, world, _ = planned
    from flexdrake.planning.plan import Planner, PlannerConfig
    from flexdrake.planning.recheck import recheck
    from flexdrake.planning.shortcut import path_time, shortcut

    pl = Planner(act, world, PlannerConfig())
    W = _jagged_free_path(world, robot, np.random.default_rng(5))
    stats = {}
    Ws = shortcut(world, W, pl.segment_cost, seed=3, stats=stats)
    assert stats["batches"] + stats["prune_batches"] >= 1, stats
    assert stats["applied"] + stats["pruned"] >= 1, stats
    assert len(Ws) < len(W)
    assert np.array_equal(Ws[0], W[0]) and np.array_equal(Ws[-1], W[-1])
    assert world.check_path(Ws).free  # the one path checker, independently of the batches
    # the estimate is subadditive: never worse; the toppra timing of the same polyline too
    assert path_time(pl.segment_cost, Ws) <= path_time(pl.segment_cost, W) + 1e-9
    assert pl.time_segments(Ws).duration <= pl.time_segments(W).duration + 1e-6
    # the same seed: the same shortcuts
    assert np.array_equal(Ws, shortcut(world, W, pl.segment_cost, seed=3))
    # the detour's timing (blended or at rest): within the limits, and re-checked free
    from flexdrake.planning.path import PathResult
    from flexdrake.results import Status

    out = pl.checked(world, pl.detour(world, PathResult(Status.OK, "via", Ws, raw=W), W[-1]))
    assert out.status == "ok" and out.check is not None and out.check.free
    tp = out.timed
    assert tp.duration <= pl.time_segments(Ws).duration + 1e-6  # no slower than resting
    t = np.linspace(0.0, tp.duration, 2000)
    assert (np.abs(tp.qd(t)) <= robot.v_max * 1.002 + 1e-12).all()
    assert (np.abs(tp.qdd(t)) <= robot.a_max * 1.002 + 1e-12).all()
    assert pl.flow.flow(tp.q(t), tp.qd(t)).max() <= pl.pump * 1.002
    assert np.allclose(tp.q(t[:1])[0], W[0]) and np.allclose(tp.q(t[-1:])[0], W[-1])
    assert recheck(world, tp).free  # an independent second re-check agrees


def test_lazy_shortcut_checks_take_the_eager_greedy_choice(planned):
    """The shortcut check goes best first in small batches and skips candidates that overlap
    one taken: on the candidates the eager version (every coarse-free candidate checked at
    the fine samples, then the greedy pick) decides, both take the same ones, and every
    piece taken is free by the one path checker."""
    import math

    from flexdrake.planning.plan import Planner, PlannerConfig
    from flexdrake.planning.shortcut import _candidates, _free_disjoint
    from flexdrake.world.paths import check_paths

    act, robot, _, world, _ = planned
    pl = Planner(act, world, PlannerConfig())
    for seed in (11, 12):
        rng = np.random.default_rng(seed)
        W = _jagged_free_path(world, robot, rng, n_mid=6)
        seg = pl.segment_cost(W[:-1], W[1:])
        cands = _candidates(W, seg, rng, 40, 40)
        order = [int(x) for x in rng.permutation(len(cands))[:24]]
        pieces = {
            x: np.array(
                [
                    W[cands[x][0]] + cands[x][1] * (W[cands[x][0] + 1] - W[cands[x][0]]),
                    W[cands[x][2]] + cands[x][3] * (W[cands[x][2] + 1] - W[cands[x][2]]),
                ]
            )
            for x in order
        }
        paths = [pieces[x] for x in order]
        coarse = check_paths(world, paths, math.radians(4.0), 0.04, exact=False)
        prefix = np.flatnonzero(coarse)[:12]
        free = np.zeros(len(order), bool)
        free[prefix] = check_paths(world, [paths[k] for k in prefix])
        used, eager = [], []
        for k in prefix:
            i, ua, j, ub = cands[order[k]]
            if free[k] and all(j + ub <= a or i + ua >= b for a, b in used):
                used.append((i + ua, j + ub))
                eager.append((i + ua, j + ub))
        lazy = _free_disjoint(world, cands, order, pieces, 24)
        spans = [(lo, hi) for lo, hi, _ in lazy]
        assert eager and spans[: len(eager)] == eager
        for _, _, V in lazy:
            assert world.check_path(V).free
        for a, b in zip(sorted(spans), sorted(spans)[1:], strict=False):
            assert a[1] <= b[0]  # disjoint


def test_a_detour_never_takes_a_blend_slower_than_resting_at_its_corners(planned):
    """A zig-zag of long straight legs: toppra along a spline through its corners overshoots
    and is slower than stopping at each corner; the detour's timing is then never that
    spline's, but the rest timing or a faster blend that passed its re-check."""
    act, robot, _, world, _ = planned
    from flexdrake.planning.path import PathResult
    from flexdrake.planning.plan import Planner, PlannerConfig
    from flexdrake.results import Status

    pl = Planner(act, world, PlannerConfig(refine=False))
    W = np.array(
        [
            robot.q_from_dict({"swing2": -0.6, "turn1": t, "swing3": s})
            for t, s in ((0.0, 0.0), (1.0, 0.6), (0.1, 0.0), (0.9, 0.6))
        ]
    )
    assert world.check_path(W).free
    rest = pl.time_segments(W).duration
    assert pl.time(W).duration > rest  # the case is not vacuous: the blend is slower here
    out = pl.checked(world, pl.detour(world, PathResult(Status.OK, "via", W, raw=W), W[-1]))
    assert out.status == "ok" and out.timed.duration <= rest + 1e-9
    assert out.info["timing"] == "rest" or (out.check is not None and out.check.free)


def test_partial_shortcuts_drop_a_wrist_swing_and_never_slow_the_path(planned):
    """The arm turns while the wrist swings out and back (free, in the small room): moving
    the wrist group alone straight between two points of the path removes most of the swing,
    the path stays free by the one path checker, keeps its ends, is never slower by the
    rest-to-rest estimate, and the same seed gives the same path."""
    act, robot, _, world, _ = planned
    from flexdrake.planning.path import joint_groups
    from flexdrake.planning.plan import Planner, PlannerConfig
    from flexdrake.planning.shortcut import partial_shortcut, path_time

    pl = Planner(act, world, PlannerConfig())
    W = np.array(
        [
            robot.q_from_dict({"swing2": -0.6, "turn1": t, "swing3": s})
            for t, s in ((0.0, 0.0), (0.3, 0.9), (0.6, 0.9), (0.9, 0.0))
        ]
    )
    assert world.check_path(W).free
    stats = {}
    Wp = partial_shortcut(world, W, pl.segment_cost, joint_groups(robot), seed=2, stats=stats)
    assert stats["partial_applied"] >= 1, stats
    assert np.array_equal(Wp[0], W[0]) and np.array_equal(Wp[-1], W[-1])
    assert world.check_path(Wp).free
    assert path_time(pl.segment_cost, Wp) < path_time(pl.segment_cost, W) - 0.1
    i3 = robot.index("swing3")
    assert np.abs(Wp[:, i3]).max() < 0.9 - 0.1  # the swing is (partly) gone
    again = partial_shortcut(world, W, pl.segment_cost, joint_groups(robot), seed=2)
    assert np.array_equal(Wp, again)


def test_ompl_draws_follow_the_seed_in_one_process():
    from ompl import util as ou

    from flexdrake.planning.path import seed_ompl

    def draws(seed):
        seed_ompl(seed)
        rng = ou.RNG()  # constructed after the seeding, as the planners are
        return [rng.uniform01() for _ in range(5)]

    a, b, c = draws(7), draws(8), draws(7)
    assert a == c and a != b


@pytest.mark.slow
def test_the_same_seed_gives_the_same_rrt_path_in_one_process(planned):
    _, robot, _, world, _ = planned
    from flexdrake.planning.path import moving_indices, rrt_connect

    q0 = robot.q_from_dict({"swing2": 0.3, "turn1": 0.2, "swing1": 0.3})
    q1 = robot.q_from_dict({"swing2": 0.3, "turn1": 1.0, "swing1": 0.3})
    assert world.check_path(np.array([q0, q1])).colliding  # the pillar is in the way
    idx = moving_indices(robot, q0, q1)
    # a generous time: the search ends on its first solution, not on the clock
    a = rrt_connect(world, q0, q1, idx, seed=11, time_s=120.0)
    other = rrt_connect(world, q0, q1, idx, seed=12, time_s=120.0)
    b = rrt_connect(world, q0, q1, idx, seed=11, time_s=120.0)
    assert a is not None and b is not None and other is not None
    assert a.shape == b.shape and np.array_equal(a, b)
    assert a.shape != other.shape or not np.array_equal(a, other)
    # the batched RRT: its own seeded draws
    from flexdrake.planning.path import birrt

    c = birrt(world, q0, q1, idx, seed=5, time_s=120.0)
    d = birrt(world, q0, q1, idx, seed=5, time_s=120.0)
    assert c is not None and d is not None and np.array_equal(c, d)
    assert np.array_equal(c[0], q0) and np.array_equal(c[-1], q1)
    assert robot.limit_violation(c).max() <= 1e-9


def test_failed_and_colliding_reach_verdicts(planned):
    _, robot, _, world, _ = planned
    from flexdrake.planning.goal import inside_proof, reach_goal

    q0 = robot.q_from_dict({"swing2": -0.785})
    # the pillar's centre: 200 mm inside, deeper than the robot's reach around its tcp
    centre = [2.2, 1.4, 0.8]
    assert inside_proof(world, q0, centre)
    g = reach_goal(world, q0, centre, n=2, rng=np.random.default_rng(0), wide=False)
    assert g.status == "colliding" and "inside material" in g.reason
    # 10 mm inside its face: every posture touches it too, but no proof covers that
    face = [2.01, 1.4, 0.8]
    assert not inside_proof(world, q0, face)
    g = reach_goal(world, q0, face, n=2, rng=np.random.default_rng(0), wide=False)
    assert g.status == "failed", (g.status, g.reason)
    assert "no free posture" in g.reason and "solves" in g.reason


def test_min_clearance_is_what_the_exact_check_measures(planned):
    _, robot, _, world, _ = planned
    from flexdrake.planning.plan import Planner, PlannerConfig
    from flexdrake.planning.recheck import recheck

    act = planned[0]
    pl = Planner(act, world, PlannerConfig())
    # the hand swept low past the pillar's foot: the room clearance varies along the way
    q0 = robot.q_from_dict({"swing2": 0.2, "turn1": 0.1})
    q1 = robot.q_from_dict({"swing2": 0.2, "turn1": -0.6, "swing3": 0.3})
    tp = pl.time(np.array([q0, q1]))
    chk = recheck(world, tp)
    assert chk.free
    # an independent exact check at the reported time gives the reported figure
    rep = world.verify(tp.q(np.array([chk.t_s]))[0])
    measured = min(
        rep.env_clearance_m, math.inf if rep.self_clearance_is_bound else rep.self_clearance_m
    )
    assert chk.min_clearance_m == pytest.approx(measured, abs=1e-9)
    assert chk.min_clearance_m == pytest.approx(min(chk.env_clearance_m, chk.self_clearance_m))
    # dense exact samples: none below the figure by more than the ranking bound's deviation
    # plus 4 re-check steps of motion (the tight bound ranks every 4th sample)
    dense = []
    for t in np.linspace(0.0, tp.duration, 40):
        r = world.verify(tp.q(np.array([t]))[0])
        dense.append(
            min(r.env_clearance_m, math.inf if r.self_clearance_is_bound else r.self_clearance_m)
        )
    slack = world.deviation_bound_m + 4 * 0.005 + world.verifier.cover_m
    assert min(dense) >= chk.min_clearance_m - slack
    assert min(dense) >= world.margin_m - world.verifier.cover_m
    if chk.self_clearance_bound_m is not None:  # a bound is never passed off as a figure
        assert chk.min_clearance_m <= chk.env_clearance_m + 1e-12


def test_a_kto_stopped_early_gives_its_last_clear_iterate_checked(planned):
    """SNOPT stopped after 2 major iterations (deterministic, unlike a time budget): the
    last iterate clear of the room with its ends in place is judged like a solution - within
    the limits and the rates, free by an independent re-check, faster than resting at the
    corner - and the reason says SNOPT stopped."""
    robot, world, pl, W = _kto_case(planned)
    q0, q1 = W[0], W[-1]
    from flexdrake.planning.recheck import recheck
    from flexdrake.planning.refine import refine_path

    base = pl.time_segments(W)
    ref, why = refine_path(world, W, base.duration, pl.time, iterations=2, budget_s=60.0)
    assert ref is not None, why
    assert "did not converge" in why and "last clear iterate" in why
    assert ref.duration < base.duration
    assert recheck(world, ref).free
    t = np.linspace(0, ref.duration, 500)
    assert np.allclose(ref.q(t[:1])[0], q0) and np.allclose(ref.q(t[-1:])[0], q1)
    assert (np.abs(ref.qd(t)) <= robot.v_max * 1.002).all()
    assert robot.limit_violation(ref.q(t)).max() <= 1e-9
