"""Replays: keyframe reduction (against an independent interpolation), the HTML's content and
size, contact and held-object tracks, and the room's display budget."""

import json
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from flexdrake.errors import InputError
from flexdrake.viz.keyframes import change_frames, keep_frames, quaternions


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build

    return build()


@pytest.fixture(scope="module")
def env():
    import trimesh

    from flexdrake.environment import Environment

    e = Environment()
    X = np.eye(4)
    X[2, 3] = -0.01
    e.add_box("floor", [8, 8, 0.02], X)
    # a dense sphere: 327k faces, over the display budget
    e.add_mesh("rubble", trimesh.creation.icosphere(7, 0.3).apply_translation([-1, -1.6, 0.3]))
    return e


def _interp_check(P, R, keep, frames):
    """Independent re-interpolation (scipy Slerp) of the kept frames at every frame."""
    slerp = Slerp(keep, Rotation.from_matrix(R[keep]))
    Rf = slerp(frames)
    P_i = np.stack([np.interp(frames, keep, P[keep, j]) for j in range(3)], axis=1)
    dp = np.linalg.norm(P_i - P, axis=1).max()
    da = (Rf.inv() * Rotation.from_matrix(R)).magnitude().max()
    return dp, da


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.integers(3, 400))
def test_keyframes_reproduce_every_frame(seed, m):
    rng = np.random.default_rng(seed)
    # a smooth random motion with still phases
    s = np.cumsum(np.maximum(rng.normal(0, 1, m), 0)) / m
    P = np.stack([np.sin(3 * s), np.cos(2 * s), s**2], axis=1)
    R = Rotation.from_rotvec(np.stack([s, 0.5 * s**2, np.sin(s)], axis=1)).as_matrix()
    tol = 5e-4
    keep = keep_frames(P, quaternions(R), tol, tol)
    assert keep[0] == 0 and keep[-1] == m - 1 and np.all(np.diff(keep) > 0)
    dp, da = _interp_check(P, R, keep, np.arange(m))
    assert dp <= tol + 1e-12 and da <= tol + 1e-9


def test_keyframes_of_a_still_body_are_two():
    P = np.zeros((500, 3))
    R = np.repeat(np.eye(3)[None], 500, axis=0)
    assert list(keep_frames(P, quaternions(R))) == [0, 499]
    assert list(change_frames(np.array([0, 0, 1, 1, 0]))) == [0, 2, 4]


def _payload(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="flexdrake-data">(.*?)</script>', html)
    return json.loads(m.group(1))


def test_replay_html(robot, env, tmp_path):
    from flexdrake.viz.replay import write_replay_html

    t = np.arange(0, 20.0 + 1e-9, 0.01)
    q0 = robot.q_from_dict({"swing2": -math.radians(45)})
    q1 = robot.q_from_dict({"crawler_x": 0.5, "turn1": 1.0, "swing2": -0.2})
    s = np.clip(t / 10.0, 0, 1)
    Q = q0 + s[:, None] * (q1 - q0)
    result = {
        "steps": [
            {"name": "go", "kind": "reach", "t_start_s": 0, "t_end_s": 10, "min_clearance_m": 0.1},
            {"name": "cut", "kind": "wait", "t_start_s": 10, "t_end_s": 20},
        ],
        "contacts": [{"t_start_s": 2, "t_end_s": 3, "parts": ["jaw"], "p_W": [1, 2, 3]}],
    }
    info = write_replay_html(
        tmp_path / "r.html",
        robot=robot,
        environment=env,
        t=t,
        Q=Q,
        result=result,
        held=[{"t_start_s": 5, "t_end_s": 15, "radius_m": 0.1, "height_m": 0.2}],
        title="a <test>",
    )
    html = (tmp_path / "r.html").read_text()
    assert info.size_bytes == len(html.encode())
    # the room within the display budget; the robot drawn per body; frames at 30/s
    assert info.room_faces <= 100_000 and info.room_faces > 50_000
    assert info.frames == 601
    assert 0 < info.keyframes < info.frames * 14
    data = _payload(html)
    assert data["t_end"] == pytest.approx(20.0)
    assert [s["name"] for s in data["steps"]] == ["go", "cut"]
    assert data["contacts"][0]["parts"] == ["jaw"]
    assert set(data["cameras"]) == {"iso", "top", "front", "side"}
    assert "a &lt;test&gt;" in html and "a <test>" not in html
    # self-contained: no external script or stylesheet
    assert not re.search(r'<script[^>]+src=|<link[^>]+href="http', html)


def test_replay_bad_input(robot, tmp_path):
    from flexdrake.viz.replay import write_replay_html

    with pytest.raises(InputError, match="shape"):
        write_replay_html(
            tmp_path / "x.html", robot=robot, environment=None, t=[0, 1], Q=np.zeros((2, 3))
        )
    Q = np.zeros((2, robot.nq))
    Q[1, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        write_replay_html(tmp_path / "x.html", robot=robot, environment=None, t=[0, 1], Q=Q)
    assert not (tmp_path / "x.html").exists()


@pytest.mark.slow
def test_replay_180s_under_25mb(robot, tmp_path):
    """The issue's budget: a 180 s activity at 30 frames/s with a room of over 10^6 faces
    stays under 25 MB (the room is decimated to 10^5 faces, the robot is not)."""
    import trimesh

    from flexdrake.environment import Environment
    from flexdrake.viz.replay import write_replay_html

    env = Environment()
    room = trimesh.creation.icosphere(8, 4.0)  # 1.3 million faces
    env.add_mesh("room", room, kind="scan")
    t = np.arange(0, 180.0 + 1e-9, 0.01)
    q0 = robot.q_from_dict({"swing2": -math.radians(45)})
    q1 = robot.q_from_dict({"crawler_x": 1.0, "crawler_qz": 2.0, "turn1": 2.0, "swing1": 0.4,
                            "arm0_qy": 0.3, "arm2_qx": 0.3, "turn2": 3.0})  # fmt: skip
    s = 0.5 - 0.5 * np.cos(2 * np.pi * t / 20.0)  # always moving
    Q = q0 + s[:, None] * (q1 - q0)
    ghost = {"t": t, "Q": q1 - s[:, None] * (q1 - q0), "label": "manual"}
    info = write_replay_html(tmp_path / "r.html", robot=robot, environment=env, t=t, Q=Q,
                             ghost=ghost)  # fmt: skip
    assert len(room.faces) > 1_000_000 and info.room_faces <= 100_000
    assert info.frames == 5401
    assert info.size_bytes < 25e6, info.size_bytes


def _trimesh_of(shape):
    """An independent mesh of a Drake shape (trimesh's primitives), in the shape's frame."""
    import trimesh
    from pydrake.geometry import Box, Capsule, Cylinder

    if isinstance(shape, Box):
        return trimesh.creation.box([shape.width(), shape.depth(), shape.height()])
    if isinstance(shape, Cylinder):
        return trimesh.creation.cylinder(shape.radius(), shape.length(), sections=256)
    if isinstance(shape, Capsule):
        m = trimesh.creation.capsule(shape.length(), shape.radius(), count=[64, 64])
        return m.apply_translation(-0.5 * (m.bounds[0] + m.bounds[1]))  # centred, along z
    raise AssertionError(type(shape).__name__)


def test_cutaway_heights_bound_the_robot(robot):
    """The cut-away's heights (bounding-box corners of every geometry) against trimesh's own
    meshes of the same shapes, at random postures: never below the drawn robot's highest
    point (the ceiling cut cannot cut the robot), and above it by less than what a box
    around a round shape can add (support of the box minus that of the shape: at most
    (sqrt(2) - 1) r for a cylinder, (sqrt(3) - 1) r for a capsule)."""
    from flexdrake.viz.cutaway import heights
    from flexdrake.viz.scene import body_poses, robot_bodies

    bodies = robot_bodies(robot)
    rng = np.random.default_rng(3)
    lo_q, hi_q = np.asarray(robot.q_lower, float), np.asarray(robot.q_upper, float)
    lo_q, hi_q = np.maximum(lo_q, -3.0), np.minimum(hi_q, 3.0)
    Q = lo_q + rng.random((12, robot.nq)) * (hi_q - lo_q)
    X = body_poses(robot, bodies, Q)
    lo, hi = heights(bodies, X)
    meshes = [[_trimesh_of(s) for s in b.shapes] for b in bodies]
    for k in range(len(Q)):
        for j, b in enumerate(bodies):
            zs, slack = [], 0.0
            for m, X_BG, shape in zip(meshes[j], b.X_BG, b.shapes, strict=True):
                T = X[k, j] @ np.asarray(X_BG)
                zs.append(m.vertices @ T[2, :3] + T[2, 3])
                if hasattr(shape, "radius"):
                    slack = max(slack, (math.sqrt(3) - 1) * shape.radius())
            z = np.concatenate(zs)
            assert hi[k, j] >= z.max() - 1e-9 and lo[k, j] <= z.min() + 1e-9
            assert hi[k, j] - z.max() <= slack + 1e-6 and z.min() - lo[k, j] <= slack + 1e-6


def test_replay_cutaway_in_a_room_with_a_ceiling(robot, tmp_path):
    """The cut-away's settings for a plant room with a ceiling: on by default, the ceiling
    cut above everything the robot reaches (its tcp, independently from the plant) and below
    the room's ceiling, the floor cut just above the crawler's tracks; off with
    ``cut_away=False``; none without a room."""
    from flexdrake.scans.rooms import plant_room
    from flexdrake.viz.cutaway import CEILING_CLEARANCE_M, FLOOR_CLEARANCE_M
    from flexdrake.viz.replay import write_replay_html
    from flexdrake.viz.scene import tcp_poses

    room = plant_room(6)
    t = np.arange(0, 4.0 + 1e-9, 0.02)
    q0 = robot.q_from_dict({"turn1": -2.0, "swing2": 0.15})
    q1 = robot.q_from_dict({"turn1": 0.0, "swing2": 0.25})
    Q = q0 + (t / 4.0)[:, None] * (q1 - q0)
    write_replay_html(tmp_path / "a.html", robot=robot, environment=room.scene, t=t, Q=Q)
    cut = _payload((tmp_path / "a.html").read_text())["cutaway"]
    assert cut["on"] is True and cut["room"] == ["room", "unknown"]
    tcp_top = tcp_poses(robot, Q)[:, 2, 3].max()
    assert tcp_top + CEILING_CLEARANCE_M <= cut["ceiling_z"] < room.size_m[2]
    # the crawler stands on the floor (z = 0): its tracks' lowest point
    assert cut["floor_z"] == pytest.approx(FLOOR_CLEARANCE_M, abs=1e-9)
    write_replay_html(tmp_path / "b.html", robot=robot, environment=room.scene, t=t, Q=Q,
                      cut_away=False)  # fmt: skip
    html = (tmp_path / "b.html").read_text()
    assert _payload(html)["cutaway"]["on"] is False and "flexdrakeCutaway" in html
    write_replay_html(tmp_path / "c.html", robot=robot, environment=None, t=t, Q=Q)
    assert _payload((tmp_path / "c.html").read_text())["cutaway"] is None
