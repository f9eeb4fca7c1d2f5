"""Optimal against manual on a small activity in a room of boxes (real planner, real world)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from flexdrake.results import Status

ACTIVITY = """\
environment:
  - {file: room.stl}
margin_m: 0.02
start:
  base: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}
  posture_deg: {swing2: -30}
steps:
  - {name: swing_out, kind: posture, posture_deg: {swing2: -15, turn1: 40, swing3: 20}}
  - {name: open, kind: grip, width_m: 0.08}
  - {name: back, kind: posture, posture_deg: {swing2: -30}}
  - {name: cut, kind: wait, seconds: 5}
"""


@pytest.fixture(scope="module")
def activity_path(tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("act")
    floor = trimesh.creation.box([6, 6, 0.1])
    floor.apply_translation([1.0, 0.5, -0.05])
    wall = trimesh.creation.box([0.2, 6, 2.5])
    wall.apply_translation([-2.0, 0.5, 1.25])
    trimesh.util.concatenate([floor, wall]).export(d / "room.stl")
    (d / "activity.yaml").write_text(ACTIVITY)
    return d / "activity.yaml"


@pytest.fixture(scope="module")
def comparison(activity_path):
    from flexdrake.compare import compare
    from flexdrake.planning import Activity

    return compare(Activity.load(activity_path))


def test_totals_and_steps_add_up(comparison):
    c = comparison
    assert c.plan_status == "ok", c.reason
    assert c.status == Status.OK, c.reason
    assert c.ratio == pytest.approx(c.optimal_s / c.manual_s)
    assert sum(s["optimal_s"] for s in c.steps) == pytest.approx(c.optimal_s, abs=1e-6)
    assert sum(s["manual_s"] for s in c.steps) == pytest.approx(c.manual_s, abs=1e-6)
    assert sum(s["operations"] for s in c.steps) == c.manual_operations
    assert [s["name"] for s in c.steps] == ["swing_out", "open", "back", "cut"]
    # independent arithmetic: the manual run is the console's trapezoids plus switching
    v, a = math.radians(10), math.radians(20)

    def trap(deg):
        d = math.radians(abs(deg))
        return d / v + v / a if d >= v * v / a else 2 * math.sqrt(d / a)

    out = {s["name"]: s for s in c.steps}
    assert out["swing_out"]["operations"] == 3
    assert out["swing_out"]["manual_s"] == pytest.approx(
        trap(15) + trap(40) + trap(20) + 2.0, abs=0.02
    )
    assert out["cut"]["manual_s"] == pytest.approx(5.0 + 1.0, abs=0.011)
    # the plan moves the parts together: faster than one at a time, never below its bound
    assert out["swing_out"]["optimal_s"] < out["swing_out"]["manual_s"]
    for s in c.steps:
        assert s["optimal_s"] >= s["lower_bound_s"] - 1e-6


def test_manual_run_reaches_the_plan_goals(comparison):
    c = comparison
    plan_q = c.plan.trajectory.q[-1]
    assert np.allclose(c.run.Q[-1], plan_q, atol=math.radians(0.06))


def test_files(comparison, activity_path, tmp_path):
    from flexdrake.compare import write_compare_files
    from flexdrake.manual import load_operations, simulate
    from flexdrake.planning import Activity, load_world

    robot, _env, world = load_world(Activity.load(activity_path))
    paths = write_compare_files(comparison, tmp_path, robot=robot)
    for name in (
        "compare.json",
        "compare.csv",
        "manual_ops.csv",
        "manual_trajectory.csv",
        "compare_angles.png",
        "compare_steps.png",
        "compare_flow.png",
    ):
        assert (tmp_path / name).is_file(), name
    d = json.loads((tmp_path / "compare.json").read_text())
    for key in ("optimal_s", "manual_s", "ratio", "manual_operations", "steps", "contacts",
                "min_clearance_m", "t_s"):  # fmt: skip
        assert key in d
    for key in ("name", "optimal_s", "manual_s", "operations", "first_contact_s"):
        assert key in d["steps"][0]
    rows = list(csv.DictReader((tmp_path / "compare.csv").open()))
    assert rows[-1]["step"] == "total"
    assert float(rows[-1]["manual_s"]) == pytest.approx(comparison.manual_s, rel=1e-5)
    for name in ("compare_angles.png", "compare_steps.png", "compare_flow.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the editable operation file runs again to the same result
    ops = load_operations(tmp_path / "manual_ops.csv", robot)
    again = simulate(ops, world, comparison.plan.trajectory.q[0])
    assert again.duration_s == pytest.approx(comparison.manual_s, abs=0.011)
    assert np.allclose(again.Q[-1], comparison.run.Q[-1], atol=1e-5)
    assert set(paths) >= {"compare.json", "manual_ops.csv"}


def test_manual_cli(activity_path, tmp_path, capfd):
    from flexdrake.cli import main

    ops = tmp_path / "ops.csv"
    ops.write_text(
        "part,amount,unit,duration_s,note\nswing2,-10,deg,,\nturn1,30,deg,,\nturn1,-30,deg,,\n"
    )
    out = tmp_path / "out"
    code = main(["manual", str(ops), "--activity", str(activity_path), "-o", str(out), "--no-html"])
    assert code == 0
    d = json.loads((out / "manual.json").read_text())
    assert d["status"] == "ok" and d["first_contact_s"] is None
    assert d["duration_s"] == pytest.approx(1.5 + 1 + 3.5 + 1 + 3.5)  # 10 deg, 30, 30
    header = (out / "manual_trajectory.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t" and "turn1" in header
    # into the wall: exit code 1, the contact named
    ops.write_text("part,amount,unit,duration_s,note\nswing2,50,deg,,\nturn1,170,deg,,\n")
    code = main(["manual", str(ops), "--activity", str(activity_path), "-o", str(out), "--no-html"])
    assert code == 1
    d = json.loads((out / "manual.json").read_text())
    assert d["status"] == "colliding" and d["contacts"]
    assert "room" in " ".join(d["contacts"][0]["parts"])
    # bad input: exit 2, nothing written
    bad = tmp_path / "bad.csv"
    bad.write_text("part,amount,unit,duration_s,note\nswing9,1,deg,,\n")
    code = main(["manual", str(bad), "--activity", str(activity_path), "-o", str(tmp_path / "x")])
    assert code == 2 and not (tmp_path / "x").exists()
    # --json: stdout parses
    ops.write_text("part,amount,unit,duration_s,note\nswing2,-10,deg,,\n")
    capfd.readouterr()
    code = main(["manual", str(ops), "--activity", str(activity_path), "-o", str(out), "--json",
                 "--no-html"])  # fmt: skip
    assert code == 0
    printed = json.loads(capfd.readouterr().out)
    assert printed["status"] == "ok" and printed["n_operations"] == 1
