"""``flexdrake view``: plan, manual and compare results with their trajectory CSVs, found from
the JSON; bad input is one line and exit code 2, and no partial HTML."""

import json
import math
import re

import numpy as np
import pytest

from flexdrake.cli import main


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build

    return build()


def _csv(path, robot, t, Q, extra=None):
    names = list(robot.position_names)
    cols = [t[:, None], Q]
    header = ["t", *names]
    if extra is not None:
        header.append("clearance_m")
        cols.append(extra[:, None])
    np.savetxt(path, np.hstack(cols), delimiter=",", header=",".join(header), comments="")


def _traj(robot, seconds, turn):
    t = np.arange(0, seconds + 1e-9, 0.01)
    q0 = robot.q_from_dict({"swing2": -math.radians(45)})
    q1 = robot.q_from_dict({"turn1": turn, "swing2": -0.2})
    Q = q0 + np.clip(t / seconds, 0, 1)[:, None] * (q1 - q0)
    return t, Q


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("room")
    box = trimesh.creation.box([6, 6, 0.02])
    box.apply_translation([0, 0, -0.01])
    path = d / "floor.stl"
    box.export(path)
    return path


HOLD = {"radius_m": 0.1, "height_m": 0.2}


def _payload(html):
    m = re.search(r'id="flexdrake-data">(.*?)</script>', html)
    return json.loads(m.group(1))


def test_view_plan(robot, room, tmp_path, capsys):
    t, Q = _traj(robot, 6.0, 1.0)
    _csv(tmp_path / "trajectory.csv", robot, t, Q, extra=np.linspace(0.3, 0.1, len(t)))
    plan = {
        "status": "ok",
        "reason": "",
        "duration_s": 6.0,
        "steps": [
            {"name": "reach", "kind": "reach", "t_start_s": 0, "t_end_s": 3},
            {"name": "grasp", "kind": "grip", "t_start_s": 3, "t_end_s": 4, "hold": HOLD},
            {"name": "lift", "kind": "move_tcp", "t_start_s": 4, "t_end_s": 6},
        ],
    }
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    code = main(["view", str(tmp_path / "plan.json"), "--environment", str(room), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "ok" and out["kind"] == "plan"
    html = (tmp_path / "plan.html").read_text()
    data = _payload(html)
    assert [s["name"] for s in data["steps"]] == ["reach", "grasp", "lift"]
    assert data["clearance"]["values"][0] == pytest.approx(0.3)
    # the held object: from the end of the grasp to the end of the trajectory
    assert data["held"] == [{"t_start_s": 4.0, "t_end_s": 6.0}]
    assert out["room_faces"] == 12
    # the cut-away view: on by default, off with --whole-room (the replay's toggle remains)
    assert data["cutaway"]["on"] is True
    whole = tmp_path / "whole.html"
    args = ["view", str(tmp_path / "plan.json"), "--environment", str(room), "-o", str(whole)]
    assert main([*args, "--whole-room"]) == 0
    html = whole.read_text()
    assert _payload(html)["cutaway"]["on"] is False and "b.id = 'fd-cut'" in html


def test_view_manual_and_compare(robot, room, tmp_path, capsys):
    t, Q = _traj(robot, 4.0, 1.0)
    tm, Qm = _traj(robot, 9.0, -1.0)
    _csv(tmp_path / "trajectory.csv", robot, t, Q)
    _csv(tmp_path / "manual_trajectory.csv", robot, tm, Qm)
    ops = [
        {"index": 0, "part": "turn1", "t_start_s": 0.0, "t_end_s": 5.0, "amount_deg": -57.3},
        {"index": 1, "part": "swing2", "t_start_s": 6.0, "t_end_s": 9.0, "amount_deg": 14.0},
    ]
    contact = {"t_start_s": 2.0, "t_end_s": 2.5, "parts": ["jaw", "floor"], "p_W": [0, 0, 0]}
    manual = dict(status="colliding", reason="", duration_s=9.0, n_operations=2)
    manual.update(operations=ops, first_contact_s=2.0, contacts=[contact])
    (tmp_path / "manual.json").write_text(json.dumps(manual))
    # the replay is written; the viewed run is colliding, so the view says so (exit 1)
    assert main(["view", str(tmp_path / "manual.json"), "-o", str(tmp_path / "m.html")]) == 1
    assert "colliding" in capsys.readouterr().err
    data = _payload((tmp_path / "m.html").read_text())
    assert [s["name"] for s in data["steps"]] == ["turn1 -57.3 deg", "swing2 +14.0 deg"]
    assert data["contacts"][0]["parts"] == ["jaw", "floor"]
    compare = dict(optimal_s=4.0, manual_s=9.0, ratio=0.44, manual_operations=2, manual=manual)
    compare["steps"] = [{"name": "a", "optimal_s": 4.0, "manual_s": 9.0}]
    (tmp_path / "compare.json").write_text(json.dumps(compare))
    capsys.readouterr()
    code = main(["view", str(tmp_path / "compare.json"), "--environment", str(room), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "compare" and out["duration_s"] == pytest.approx(9.0)
    html = (tmp_path / "compare.html").read_text()
    data = _payload(html)
    assert data["ghost_label"] == "manual"
    assert [s["name"] for s in data["ghost_steps"]] == ["turn1 -57.3 deg", "swing2 +14.0 deg"]
    assert data["contacts"][0]["parts"][0] == "manual:"
    assert data["steps"][0]["t_end_s"] == pytest.approx(4.0)


def test_view_bad_input(robot, tmp_path, capsys):
    (tmp_path / "plan.json").write_text("{not json")
    assert main(["view", str(tmp_path / "plan.json")]) == 2
    err = capsys.readouterr().err
    assert "plan.json" in err and "JSON" in err and "Traceback" not in err
    (tmp_path / "plan.json").write_text(json.dumps({"status": "ok", "steps": []}))
    assert main(["view", str(tmp_path / "plan.json")]) == 2
    assert "trajectory.csv" in capsys.readouterr().err
    (tmp_path / "trajectory.csv").write_text("t,swing1,bogus\n0,0,0\n")
    assert main(["view", str(tmp_path / "plan.json")]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "crawler_x" in err
    assert not (tmp_path / "plan.html").exists()


def test_view_reads_the_activity(robot, room, tmp_path, capsys):
    """The JSON names the activity: the room comes from it (flexdrake.planning.load_world)
    and the held object from its grip step with ``hold``."""
    import shutil

    shutil.copy(room, tmp_path / "floor.stl")
    (tmp_path / "act.yaml").write_text(
        "environment:\n  - {file: floor.stl}\n"
        "start:\n  base: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}\n  posture_deg: {swing2: -45}\n"
        "steps:\n"
        "  - {name: above, kind: reach, target_m: [1.0, 0.0, 0.8]}\n"
        "  - {name: grasp, kind: grip, width_m: 0.05, hold: {radius_m: 0.139, height_m: 0.2}}\n"
        "  - {name: home, kind: posture, posture_deg: {swing2: -45}}\n"
    )
    t, Q = _traj(robot, 6.0, 1.0)
    _csv(tmp_path / "trajectory.csv", robot, t, Q)
    plan = {
        "status": "ok",
        "reason": "",
        "activity": "act.yaml",
        "steps": [
            {"name": "above", "kind": "reach", "t_start_s": 0, "t_end_s": 2},
            {"name": "grasp", "kind": "grip", "t_start_s": 2, "t_end_s": 3},
            {"name": "home", "kind": "posture", "t_start_s": 3, "t_end_s": 6},
        ],
    }
    (tmp_path / "plan.json").write_text(json.dumps(plan))
    assert main(["view", str(tmp_path / "plan.json"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["room_faces"] == 12 and out["warnings"] == []
    data = _payload((tmp_path / "plan.html").read_text())
    assert data["held"] == [{"t_start_s": 3.0, "t_end_s": 6.0}]


def test_view_compare_without_the_optimal_csv(robot, room, tmp_path, capsys):
    tm, Qm = _traj(robot, 5.0, -1.0)
    _csv(tmp_path / "manual_trajectory.csv", robot, tm, Qm)
    compare = dict(optimal_s=2.0, manual_s=5.0, ratio=0.4, manual_operations=1)
    compare["steps"] = [{"name": "a", "kind": "reach", "optimal_s": 2.0, "manual_s": 5.0}]
    compare["contacts"] = [{"t_start_s": 1.0, "t_end_s": 2.0, "parts": ["jaw"], "p_W": [0, 0, 0]}]
    (tmp_path / "compare.json").write_text(json.dumps(compare))
    code = main(["view", str(tmp_path / "compare.json"), "--environment", str(room), "--json"])
    assert code == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["duration_s"] == pytest.approx(5.0) and "manual run alone" in cap.err
    data = _payload((tmp_path / "compare.html").read_text())
    assert data["ghost_label"] == "" and data["contacts"][0]["parts"] == ["jaw"]
    assert data["steps"][0]["t_end_s"] == pytest.approx(5.0)
