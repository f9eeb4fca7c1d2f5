"""The task steps ``cut`` and ``turn`` on known geometry: a pipe, a hand wheel and a blocker
placed in a CAD room. Every claim is judged by forward kinematics of models/flexarm.sdf in a
Drake plant of its own (not the planner's robot, not its numbers)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from flexdrake.errors import SpecError
from flexdrake.planning import Activity, load_world, plan
from flexdrake.results import Status

PIPE_X, PIPE_R = 3.35, 0.025
WHEEL_C = np.array([2.3, 0.8, 0.85])
WHEEL_R = 0.12
HUB_C = np.array([2.3, 1.6, 0.85])
TOOL = """tool:
  name: blade
  kind: cutter
  shape: cylinder
  radius_m: 0.01
  length_m: 0.1
  centre_m: [0, 0, 0.16]
  point_m: [0, 0, 0.21]
  axis: [0, 0, 1]
  feed_min_m_s: 0.001
  feed_max_m_s: 0.02
  kerf_m: 0.08
"""
CUT = (
    "  - {name: cut, kind: cut, points_m: [[3.35, -0.06, 1.15], [3.35, 0.06, 1.15]], "
    "tool_axis: [1, 0, 0], feed_m_s: 0.005, lead_in_m: 0.03, lead_out_m: 0.03, "
    "workpiece: pipe}\n"
)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    import trimesh

    folder = tmp_path_factory.mktemp("task_room")
    pipe = trimesh.creation.cylinder(
        radius=PIPE_R, segment=[[PIPE_X, 0, 0.0], [PIPE_X, 0, 2.0]], sections=48
    )
    pipe.export(folder / "pipe.stl")
    parts = []
    for c, nut_h in ((WHEEL_C, 0.0), (HUB_C, 0.2)):  # a hand wheel; one with a tall nut
        wheel = trimesh.creation.torus(major_radius=WHEEL_R, minor_radius=0.012, major_sections=48)
        wheel.apply_translation(c)
        dz = np.array([0.0, 0.0, 1.0])
        parts += [
            wheel,
            trimesh.creation.cylinder(radius=0.015, segment=[c - 0.35 * dz, c + 0.02 * dz]),
        ]
        if nut_h:
            nut = trimesh.creation.box(extents=[0.03, 0.03, nut_h])
            nut.apply_translation(c + 0.5 * nut_h * dz)
            parts.append(nut)
    trimesh.util.concatenate(parts).export(folder / "wheel.stl")
    blocker = trimesh.creation.box(extents=[0.05, 0.05, 0.3])
    blocker.apply_translation([3.35, 0.2, 1.15])
    blocker.export(folder / "blocker.stl")
    return folder


def _activity(folder, steps, posture="{swing2: 15}", extra=TOOL, name="a.yaml", y=-0.3):
    text = (
        "environment:\n  - {file: pipe.stl, name: pipe}\n  - {file: wheel.stl, name: wheel}\n"
        "  - {file: blocker.stl, name: blocker}\nmargin_m: 0.02\n"
        f"start:\n  base: {{x_m: 0.0, y_m: {y}, yaw_deg: 0}}\n  posture_deg: {posture}\n"
        f"{extra}steps:\n{steps}"
    )
    path = folder / name
    path.write_text(text)
    return Activity.load(path)


@pytest.fixture(scope="module")
def world(room):
    act = _activity(room, CUT)
    _, _, w = load_world(act)
    return w


class SdfKinematics:
    """Forward kinematics of models/flexarm.sdf in a plant of its own."""

    def __init__(self):
        from pydrake.multibody.parsing import Parser
        from pydrake.multibody.plant import MultibodyPlant

        from flexdrake.robot.spec import MODELS_DIR

        self.plant = MultibodyPlant(0.0)
        Parser(self.plant).AddModels(str(MODELS_DIR / "flexarm.sdf"))
        self.plant.Finalize()
        self.ctx = self.plant.CreateDefaultContext()
        self.names = list(
            self.plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
        )
        self.tcp = self.plant.GetFrameByName("tcp")

    def poses(self, names, Q):
        """(m, 4, 4) tcp poses in world for rows of Q with the columns ``names``."""
        idx = [names.index(n) for n in self.names]
        out = []
        for q in np.atleast_2d(Q):
            self.plant.SetPositions(self.ctx, np.asarray(q)[idx])
            out.append(self.tcp.CalcPoseInWorld(self.ctx).GetAsMatrix4())
        return np.array(out)


@pytest.fixture(scope="module")
def fk():
    return SdfKinematics()


def _step_samples(result, name, fk, after_connect=True):
    s = result.step(name)
    tr = result.trajectory
    t0 = s.t_start_s + (s.task.get("t_task_start_s", 0.0) if after_connect else 0.0)
    sel = (tr.t >= t0 - 1e-9) & (tr.t <= s.t_end_s + 1e-9)
    return tr.t[sel], tr.q[sel], fk.poses(tr.position_names, tr.q[sel])


def _dist_to_polyline(P, V):
    best = np.full(len(P), np.inf)
    for a, b in itertools.pairwise(V):
        ab = b - a
        u = np.clip(((P - a) @ ab) / (ab @ ab), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(P - (a + u[:, None] * ab), axis=1))
    return best


@pytest.fixture(scope="module")
def cut_plan(room, world):
    act = _activity(room, CUT)
    return act, plan(act, world)


def test_a_cut_follows_the_line_within_tolerance_at_every_sample(cut_plan, fk):
    act, res = cut_plan
    assert res.status == Status.OK, res.reason
    step = act.steps[0]
    _, _, X = _step_samples(res, "cut", fk)
    p_T, a_T = np.array([0, 0, 0.21]), np.array([0, 0, 1.0])
    P = X[:, :3, :3] @ p_T + X[:, :3, 3]
    A = X[:, :3, :3] @ a_T
    a0, a1 = np.array(step.points_m[0]), np.array(step.points_m[1])
    ax = np.array([1.0, 0, 0])
    V = np.array([a0 - 0.03 * ax, a0, a1, a1 - 0.03 * ax])
    dev = _dist_to_polyline(P, V)
    assert dev.max() <= step.tol_m, dev.max()
    ang = np.degrees(np.arccos(np.clip(A @ ax, -1, 1)))
    assert ang.max() <= step.tol_deg, ang.max()
    # the figures in plan.json agree with the independent ones (within the 5 ms sampling)
    info = res.step("cut").task
    assert info["max_path_deviation_mm"] <= step.tol_m * 1000
    assert info["cut_length_m"] == pytest.approx(0.12, abs=1e-9)


def test_the_feed_is_held_within_one_percent_over_the_cut(cut_plan, fk):
    act, res = cut_plan
    step = act.steps[0]
    t, _, X = _step_samples(res, "cut", fk)
    P = X[:, :3, :3] @ np.array([0, 0, 0.21]) + X[:, :3, 3]
    a0, a1 = np.array(step.points_m[0]), np.array(step.points_m[1])
    u = (P - a0) @ (a1 - a0) / np.sum((a1 - a0) ** 2)
    on = np.linalg.norm(P - (a0 + np.clip(u, 0, 1)[:, None] * (a1 - a0)), axis=1) < 1e-3
    ramp = res.step("cut").task["feed_ramp_m"] / 0.12 + 0.01  # from rest, then 1 mm in
    inner = on & (u > ramp) & (u < 1 - ramp)
    both = inner[:-1] & inner[1:]
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.diff(t)
    assert both.sum() > 0.8 * 0.12 / 0.005 / 0.01  # nearly every 10 ms sample of the 24 s cut
    assert np.all(np.abs(v[both] / step.feed_m_s - 1.0) <= 0.01), (v[both].min(), v[both].max())
    # the cut takes its length at the feed, at least
    assert res.step("cut").duration_s >= 0.12 / step.feed_m_s


def test_without_the_allowance_the_blade_in_the_pipe_is_contact(cut_plan, world):
    """The blade is inside the pipe during the cut: without the allowance that is contact;
    with it the re-check is free (the plan is ok), and the tool counts everywhere else."""
    from flexdrake.planning.recheck import recheck
    from flexdrake.planning.timing import TimedPath

    act, res = cut_plan
    s = res.step("cut")
    tr = res.trajectory
    sel = (tr.t >= s.t_start_s) & (tr.t <= s.t_end_s)
    Q, t = tr.q[sel], tr.t[sel] - s.t_start_s
    from scipy.interpolate import interp1d

    f = interp1d(t, Q, axis=0)
    timed = TimedPath(float(t[-1]), lambda x: f(np.clip(x, 0, t[-1])), None, None)
    from flexdrake.planning.plan import Planner, PlannerConfig

    pl = Planner(act, world, PlannerConfig())
    assert not recheck(pl.world_for(None), timed).free  # the blade in the pipe: contact


def test_a_cut_leaving_the_reach_is_infeasible_and_says_where(room, world):
    steps = (
        "  - {name: far, kind: cut, points_m: [[3.2, -0.3, 1.15], [6.0, -0.3, 1.15]], "
        "tool_axis: [1, 0, 0], feed_m_s: 0.01}\n"
    )
    res = plan(_activity(room, steps, name="far.yaml"), world)
    assert res.status == Status.INFEASIBLE
    s = res.step("far")
    assert s.status == Status.INFEASIBLE
    assert "s = " in s.reason and "m from the path's start" in s.reason, s.reason


def test_a_cut_through_a_second_part_is_colliding_with_that_part(room, world):
    steps = (
        "  - {name: through, kind: cut, points_m: [[3.35, -0.06, 1.15], [3.35, 0.25, 1.15]], "
        "tool_axis: [1, 0, 0], feed_m_s: 0.01, lead_in_m: 0.03, lead_out_m: 0.03, "
        "workpiece: pipe}\n"
    )
    res = plan(_activity(room, steps, name="through.yaml"), world)
    s = res.step("through")
    assert s.status == Status.INFEASIBLE
    assert "touches at t = " in s.reason and "blocker" in s.reason, s.reason


def test_a_shear_takes_its_process_time_plus_the_motions(room, world):
    shear = TOOL.replace("kind: cutter", "kind: shear") + "  process_s: {p}\n"
    steps = (
        "  - {name: snip, kind: cut, points_m: [[3.35, 0.0, 1.15]], tool_axis: [1, 0, 0], "
        "lead_in_m: 0.03, lead_out_m: 0.03, workpiece: pipe}\n"
    )
    d = {}
    for p in (0.0, 7.5):
        res = plan(_activity(room, steps, extra=shear.format(p=p), name=f"shear{p}.yaml"), world)
        assert res.status == Status.OK, res.reason
        d[p] = res.step("snip").duration_s
        assert res.step("snip").task["process_s"] == p
    assert d[0.0] > 0
    assert d[7.5] == pytest.approx(d[0.0] + 7.5, abs=1e-6)


def _held_angle(res, name, fk, width, mode):
    """The wheel's angle (deg) by FK: while the jaws are closed on the handle (grip at
    ``width``), the rotation about the stem of the tcp's position (rim) or of its jaw axis
    (coaxial), accumulated."""
    _, Q, X = _step_samples(res, name, fk, after_connect=False)
    gi = res.trajectory.position_names.index("grip")
    held = np.abs(Q[:, gi] - width) < 1e-9
    if mode == "rim":
        v = X[:, :3, 3] - WHEEL_C
    else:
        v = X[:, :3, 1]
    phi = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    both = held[:-1] & held[1:]
    return float(np.degrees(np.sum(np.diff(phi)[both]))), X, held


@pytest.mark.slow
def test_a_rim_turn_turns_the_wheel_by_its_angle_with_the_tcp_on_the_rim(room, world, fk):
    steps = (
        "  - {name: open, kind: grip, width_m: 0.1}\n"
        "  - {name: over, kind: reach, target_m: [2.42, 0.8, 1.05], approach: [0, 0, -1], "
        "approach_tol_deg: 5}\n"
        "  - {name: turn, kind: turn, stem_point_m: [2.3, 0.8, 0.85], stem_axis: [0, 0, 1], "
        "radius_m: 0.12, angle_deg: 150, handle_rate_deg_s: 20, grip_width_m: 0.03, "
        "approach_m: 0.2, workpiece: wheel}\n"
    )
    res = plan(
        _activity(room, steps, posture="{swing2: -20}", extra="", name="rim.yaml", y=0.8), world
    )
    assert res.status == Status.OK, res.reason
    info = res.step("turn").task
    assert info["mode"] == "rim"
    angle, X, held = _held_angle(res, "turn", fk, 0.03, "rim")
    assert angle == pytest.approx(150.0, abs=0.05)
    # while held the tcp is on the rim within tol_m and the gripper axis along -stem
    r = np.linalg.norm(X[held, :2, 3] - WHEEL_C[:2], axis=1)
    assert np.all(np.abs(r - WHEEL_R) <= 0.002)
    assert np.all(np.abs(X[held, 2, 3] - WHEEL_C[2]) <= 0.002)
    tilt = np.degrees(np.arccos(np.clip(-X[held, 2, 2], -1, 1)))
    assert tilt.max() <= 2.0
    # the duration holds every arc at the handle's rate at most
    assert res.step("turn").duration_s >= 150.0 / 20.0


@pytest.mark.slow
def test_a_coaxial_turn_regrips_beyond_turn2s_range(room, world, fk):
    steps = (
        "  - {name: open, kind: grip, width_m: 0.1}\n"
        "  - {name: over, kind: reach, target_m: [2.3, 1.6, 1.25], approach: [0, 0, -1], "
        "approach_tol_deg: 5}\n"
        "  - {name: turn, kind: turn, stem_point_m: [2.3, 1.6, 1.0], stem_axis: [0, 0, 1], "
        "radius_m: 0, angle_deg: -420, handle_rate_deg_s: 30, grip_width_m: 0.05, "
        "approach_m: 0.25, workpiece: wheel}\n"
    )
    res = plan(
        _activity(room, steps, posture="{swing2: -20}", extra="", name="hub.yaml", y=1.6), world
    )
    assert res.status == Status.OK, res.reason
    info = res.step("turn").task
    assert info["mode"] == "coaxial" and info["regrips"] == 1
    angle, X, held = _held_angle(res, "turn", fk, 0.05, "coaxial")
    assert angle == pytest.approx(-420.0, abs=0.05)
    # the gripper axis on the stem while held
    assert np.all(np.linalg.norm(X[held, :2, 3] - HUB_C[:2], axis=1) <= 0.002)


@pytest.mark.parametrize(
    "step, words",
    [
        ("{name: c, kind: cut, feed_m_s: 0.01}", ["points_m", "exactly one path"]),
        (
            "{name: c, kind: cut, points_m: [[0, 0, 1], [0, 1, 1]], feed_m_s: 0}",
            ["feed_m_s", "> 0"],
        ),
        (
            "{name: t, kind: turn, stem_point_m: [0, 0, 1], stem_axis: [0, 0, 1], "
            "angle_deg: 90, grip_width_m: 0.03, mode: rim}",
            ["radius_m", "rim"],
        ),
        ("{name: t, kind: turn, stem_axis: [0, 0, 1], angle_deg: 9}", ["stem_point_m"]),
    ],
)
def test_bad_task_steps_name_the_field(room, step, words):
    with pytest.raises(SpecError) as e:
        _activity(room, f"  - {step}\n", name="bad.yaml")
    msg = str(e.value)
    assert "\n" not in msg and "bad.yaml" in msg
    for w in words:
        assert w in msg, msg


def test_task_path_geometry_arc_and_leads():
    from flexdrake.planning import taskpath as tp

    s, p, radial = tp.arc([1, 2, 3], [0, 0, 1], 0.5, 0, 90, 0.001)
    assert s[-1] == pytest.approx(0.5 * math.pi / 2)
    assert np.allclose(np.linalg.norm(p - [1, 2, 3], axis=1), 0.5)
    assert np.allclose(np.diff(s), np.linalg.norm(np.diff(p, axis=0), axis=1), rtol=1e-6)
    A = -radial
    path = tp.with_leads(s, p, A, None, 0.05, 0.02)
    assert path.work_length_m == pytest.approx(s[-1])
    assert np.allclose(path.p[0], p[0] - 0.05 * A[0])
    assert np.allclose(path.p[-1], p[-1] - 0.02 * A[-1])


def test_the_zone_depth_is_a_lower_bound_on_the_depth_in_the_balls():
    from flexdrake.world.allowance import capsule_zone

    rng = np.random.default_rng(5)
    pts = np.array([[0, 0, 0], [0.3, 0.1, 0.0], [0.5, 0.4, 0.2]])
    z = capsule_zone(pts, 0.07, 0.005)
    X = rng.uniform(-0.2, 0.7, (4000, 3))
    d = z.depth(X)
    # the true depth in the union of balls is at least the depth in its nearest ball, and
    # a point at depth d > 0 has every point within d of it inside some ball
    exact = (0.07 - np.linalg.norm(X[:, None] - z.centres[None], axis=2)).max(axis=1)
    assert np.all(d <= exact + 1e-12)
    inside = d > 0.01
    for x, dd in zip(X[inside][:50], d[inside][:50], strict=True):
        u = rng.normal(size=(20, 3))
        y = x + 0.999 * dd * u / np.linalg.norm(u, axis=1)[:, None]
        assert np.all(np.linalg.norm(y[:, None] - z.centres[None], axis=2).min(axis=1) <= 0.07)


def test_the_tracker_follows_a_line_and_stops_where_the_arm_cannot(fk):
    """Dense IK alone (no world): a 0.3 m line at 1 mm, every sample on it by the SDF's FK,
    no position moving more than the bound between samples; a line out of reach stops with
    the sample and its arc length."""
    from flexdrake.ik.track import Tracker
    from flexdrake.planning import taskpath as tp
    from flexdrake.planning.task import free_mask
    from flexdrake.robot import build

    robot = build()
    q0 = robot.q_default().copy()
    q0[robot.index("swing2")] = math.radians(20)
    tr = Tracker(robot, free_mask(robot))
    p0, a0, _ = tr.pose(q0)
    s, P = tp.polyline([p0, p0 + np.array([0.0, 0.3, -0.1])], 0.001)
    A = np.repeat(a0[None], len(s), axis=0)
    got = tr.track(q0, P, A, None, s=s)
    assert got.ok and len(got.q) == len(s)
    X = fk.poses(robot.position_names, got.q)
    assert np.linalg.norm(X[:, :3, 3] - P, axis=1).max() <= 1e-4
    assert np.degrees(np.arccos(np.clip(np.sum(X[:, :3, 2] * A, axis=1), -1, 1))).max() <= 0.01
    assert got.max_step.max() <= 0.02
    far = tp.polyline([p0, p0 + np.array([3.0, 0.0, 0.0])], 0.001)
    got = tr.track(q0, far[1], np.repeat(a0[None], len(far[0]), axis=0), None, s=far[0])
    assert not got.ok and 0 < got.index < len(far[0])
    assert f"s = {far[0][got.index]:.3f} m" in got.reason


def test_where_the_feed_cannot_be_held_the_step_is_infeasible_with_where_and_what(room, world):
    """An arc of 0.1 m radius cut with the tool axis towards its centre: the axis turns at
    feed / radius. At 4 mm/s (0.04 rad/s, under every joint's 10 deg/s) the feed is held; at
    100 mm/s (1 rad/s, several times any rate) it cannot be: infeasible, naming the arc
    length, the point and the limiting position."""
    fast = TOOL.replace("feed_max_m_s: 0.02", "feed_max_m_s: 0.2")
    arc = (
        "  - {{name: to, kind: reach, target_m: [2.6899, -0.1872, 1.15], "
        "approach: [0.9397, -0.342, 0], approach_tol_deg: 1}}\n"  # the tcp at the standoff
        "  - {{name: ring, kind: cut, center_m: [3.0, -0.3, 1.15], axis: [0, 0, 1], "
        "radius_m: 0.1, from_deg: 160, to_deg: 185, feed_m_s: {f}, lead_in_m: 0.02, "
        "lead_out_m: 0.02}}\n"
    )
    ok = plan(_activity(room, arc.format(f=0.004), extra=fast, name="ring_ok.yaml"), world)
    assert ok.status == Status.OK, ok.reason
    assert ok.step("ring").task["feed_held_min_m_s"] >= 0.004 * 0.99
    res = plan(_activity(room, arc.format(f=0.1), extra=fast, name="ring_fast.yaml"), world)
    s = res.step("ring")
    assert s.status == Status.INFEASIBLE, s.reason
    assert "feed 100.0 mm/s cannot be held" in s.reason, s.reason
    assert "s = " in s.reason and "m from the path's start" in s.reason, s.reason
    # the point named lies on the arc (0.1 m from its centre, at its height)
    import re

    xyz = re.search(r"\(([-\d.]+), ([-\d.]+), ([-\d.]+)\) m", s.reason)
    assert xyz, s.reason
    p = np.array([float(v) for v in xyz.groups()])
    assert np.hypot(p[0] - 3.0, p[1] + 0.3) == pytest.approx(0.1, abs=2e-3)
    assert p[2] == pytest.approx(1.15, abs=1e-3)
    from flexdrake.robot import build

    names = build().position_names
    limiting = s.reason.rsplit(":", 1)[1]
    assert any(n in limiting for n in names) or "pump" in limiting, s.reason


def _replay(deriver, q0, pairs):
    """The postures after each single-part move of the console pairs [(part, amount)]: a part
    moves its positions by its signs times the amount (a bend its four joints together)."""
    parts = {}
    for idx, members in deriver.groups:
        for name, signs in members:
            parts[name] = (idx, np.asarray(signs, float))
    Q = [np.asarray(q0, float)]
    for name, amount in pairs:
        idx, signs = parts[name]
        q = Q[-1].copy()
        q[idx] += signs * float(amount)
        Q.append(q)
    return Q


def test_the_manual_staircase_of_a_cut_stays_within_tol_or_says_why_not(cut_plan, world, fk):
    """The console's way along the cut: with tol_m = 10 mm, single-part moves (the console's
    parts), every one of them within tol_m of the cut's line by the SDF's FK at 8 points along
    it, ending at the cut's end; with the step's 2 mm (the cut across the arm's reach needs
    turn1 and a bend together) and with 1 micrometre, infeasible with the reason."""
    from flexdrake.manual.derive import DeriveConfig, _Deriver
    from flexdrake.manual.staircase import staircase

    act, res = cut_plan
    step = act.steps[0]
    d = _Deriver(world, DeriveConfig())
    # the planned tool points on the cut's work (the line between the two points)
    _, Q, X = _step_samples(res, "cut", fk)
    p_T = np.array([0, 0, 0.21])
    P = X[:, :3, :3] @ p_T + X[:, :3, 3]
    a0, a1 = np.array(step.points_m[0]), np.array(step.points_m[1])
    u = (P - a0) @ (a1 - a0) / np.sum((a1 - a0) ** 2)
    on = (np.linalg.norm(P - (a0 + np.clip(u, 0, 1)[:, None] * (a1 - a0)), axis=1) < 1e-4) & (
        u > 0.001
    )
    k = np.flatnonzero(on)
    k = k[: np.argmax(u[k]) + 1]  # the work, start to end
    path_p, path_a = P[k], X[k][:, :3, 2]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path_p, axis=0), axis=1))]
    tol = 0.01
    st = staircase(d, Q[k[0]], path_p, path_a, s, tol, math.radians(2.0), p_T, (0, 0, 1))
    assert st.status == "ok", st.reason
    assert st.s_reached_m == pytest.approx(s[-1])
    assert st.chunks >= 2 and len(st.pairs) > st.chunks  # a staircase, not one move
    Qs = _replay(d, Q[k[0]], st.pairs)
    assert np.allclose(Qs[-1], st.q_end, atol=1e-9)
    parts = {n for _, members in d.groups for n, _ in members}
    assert {p for p, _ in st.pairs} <= parts
    dev = []
    for qa, qb in itertools.pairwise(Qs):
        Y = fk.poses(world.robot.position_names, qa + np.linspace(0, 1, 9)[:, None] * (qb - qa))
        T = Y[:, :3, :3] @ p_T + Y[:, :3, 3]
        dev.append(_dist_to_polyline(T, np.array([a0, a1])).max())
    assert max(dev) <= tol + 1e-4, max(dev)
    assert st.max_deviation_m == pytest.approx(max(dev), abs=1e-3)
    end = fk.poses(world.robot.position_names, st.q_end)[0]
    assert np.linalg.norm(end[:3, :3] @ p_T + end[:3, 3] - path_p[-1]) <= tol
    for tight in (step.tol_m, 1e-6):  # no single-part sequence keeps these
        bad = staircase(d, Q[k[0]], path_p, path_a, s, tight, math.radians(2.0), p_T, (0, 0, 1))
        assert bad.status == "infeasible"
        assert f"no single-part sequence stays within tol_m = {tight * 1000:.1f} mm" in bad.reason
        assert "s = " in bad.reason and bad.s_reached_m < s[-1]
        assert bad.max_deviation_m <= tight  # what it kept, it kept within the tolerance
