"""``flexdrake schedule update SCHED --plan ID`` end to end: the row's activity YAML is planned
and compared (the real planner, world and console model, as ``flexdrake compare``), and its
optimal duration goes into the schedule.

The room is a CAD mesh written here with trimesh (a floor and a pillar: a mesh has no unknown
space), the activity three short steps (two postures and a reach), so the plan is honestly
feasible and fast. The schedule's finish and critical path after the update are computed by
hand from its five activities, independently of the CPM.
"""

from __future__ import annotations

import csv
import json

import pytest

from flexdrake.cli import main

ACTIVITY = """\
environment:
  - {{file: room.stl}}
margin_m: 0.02
start:
  base: {{x_m: 0.0, y_m: 0.0, yaw_deg: 0}}
  posture_deg: {{swing2: -45}}
steps:
  - {{name: swing_out, kind: posture, posture_deg: {{swing2: -15, turn1: 40, swing3: 20}}}}
  - {{name: above, kind: reach, target_m: [{x}, 0.0, 0.5], approach: [0, 0, -1]}}
  - {{name: home, kind: posture, posture_deg: {{swing2: -45}}}}
"""

# B is the robot activity (5 h planned), on the critical path A-B-D-E (9 h) beside C (3 h);
# D's YAML reaches 7 m away (beyond the arm's outer bound: infeasible).
SCHEDULE = """\
id,name,duration_h,predecessors,activity
A,mobilise,2,,
B,reach above the pillar base,5,A,reach.yaml
C,isolate services,3,A,
D,reach too far,1,B;C,far.yaml
E,demobilise,1,D,
"""


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("plan_sched")
    floor = trimesh.creation.box(extents=[5.0, 5.0, 0.1])
    floor.apply_translation([0.8, 0.0, -0.05])
    pillar = trimesh.creation.box(extents=[0.4, 0.4, 1.5])
    pillar.apply_translation([2.2, 1.4, 0.75])
    trimesh.util.concatenate([floor, pillar]).export(d / "room.stl")
    (d / "reach.yaml").write_text(ACTIVITY.format(x=2.3))
    (d / "far.yaml").write_text(ACTIVITY.format(x=7.0))
    (d / "sched.csv").write_text(SCHEDULE)
    return d


def run(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_plan_puts_the_optimal_duration_into_the_schedule(folder, tmp_path, capsys):
    sched, out, cdir = folder / "sched.csv", tmp_path / "out.csv", tmp_path / "cmp"
    args = ["--plan", "B", "--overhead-h", "0.25", "--compare-dir", str(cdir), "-o", str(out)]
    code, text, err = run(["schedule", "update", str(sched), *args, "--json"], capsys)
    assert code == 0, err
    d = json.loads(text)
    cmp = json.loads((cdir / "B" / "compare.json").read_text())
    assert cmp["status"] == "ok" and cmp["plan_status"] == "ok"
    assert [s["name"] for s in cmp["steps"]] == ["swing_out", "above", "home"]
    assert sum(s["optimal_s"] for s in cmp["steps"]) == pytest.approx(cmp["optimal_s"])
    new_h = cmp["optimal_s"] / 3600.0 + 0.25
    assert 0.25 < new_h < 3.0  # a few seconds of motion: B leaves the critical path

    assert d["status"] == "ok" and d["output"] == str(out)
    (c,) = d["changed"]
    assert c["id"] == "B" and c["old_duration_h"] == 5.0
    assert c["new_duration_h"] == pytest.approx(new_h, abs=1e-12)
    assert c["source"].startswith(str(cdir / "B" / "compare.json"))
    # by hand: A + max(B, C) + D + E; the total float of B is C - B after, 0 before
    assert d["finish_before_h"] == pytest.approx(2 + 5 + 1 + 1)
    assert d["finish_after_h"] == pytest.approx(2 + 3 + 1 + 1)
    assert d["critical_before"] == ["A", "B", "D", "E"]
    assert d["critical_after"] == ["A", "C", "D", "E"]
    assert c["float_before_h"] == pytest.approx(0.0)
    assert c["float_after_h"] == pytest.approx(3.0 - new_h, abs=1e-6)

    # the written schedule: only B's duration differs (to the CSV's 1e-6 h), read with csv
    rows_in = list(csv.DictReader(sched.open()))
    rows_out = list(csv.DictReader(out.open()))
    assert [r["id"] for r in rows_out] == [r["id"] for r in rows_in]
    for a, b in zip(rows_in, rows_out, strict=True):
        if a["id"] == "B":
            assert float(b["duration_h"]) == pytest.approx(new_h, abs=1e-6)
            assert {k: v for k, v in a.items() if k != "duration_h"} == {
                k: v for k, v in b.items() if k != "duration_h"
            }
        else:
            assert a == b
    assert sched.read_text() == SCHEDULE  # -o given: the input is untouched


def test_an_infeasible_activity_changes_nothing_and_exits_1(folder, tmp_path, capsys):
    import shutil

    for name in ("room.stl", "far.yaml", "reach.yaml"):
        shutil.copy(folder / name, tmp_path / name)
    sched = tmp_path / "sched.csv"
    sched.write_text(SCHEDULE)
    for extra in ([], ["--json"]):
        out = tmp_path / "out.csv"
        code, text, err = run(["schedule", "update", str(sched), "--plan", "D", "-o", str(out),
                               *extra], capsys)  # fmt: skip
        assert code == 1
        line = err.strip().splitlines()[-1]
        assert "infeasible" in line and "'above'" in line and "unreachable" in line
        assert not out.exists()
        if extra:
            d = json.loads(text)
            assert d["status"] == "infeasible" and d["changed"] == [] and d["output"] == ""
            assert d["finish_before_h"] == d["finish_after_h"] == 9.0
    # without -o the output would be SCHED itself: it is left as it was
    code, _, _ = run(["schedule", "update", str(sched), "--plan", "D"], capsys)
    assert code == 1 and sched.read_text() == SCHEDULE


def test_plan_bad_usage_is_one_line_exit_2(folder, capsys):
    sched = str(folder / "sched.csv")
    for args, word in (
        (["--plan", "C"], "'activity' YAML"),  # no activity YAML in that row
        (["--plan", "Z"], "Z"),
        (["--plan", "B:fast"], "optimal|:manual"),
        (["--plan", "B", "-o", "x.txt"], ".csv"),
    ):
        code, out, err = run(["schedule", "update", sched, *args], capsys)
        assert code == 2 and out == "" and word in err and len(err.strip().splitlines()) == 1
    assert (folder / "sched.csv").read_text() == SCHEDULE


@pytest.mark.slow
def test_the_example_schedule_plans_its_bench_activity(tmp_path, capsys):
    """``examples/schedule_plan.csv --plan P20`` (the command in docs/schedule.md): the
    bench activity (a CAD mesh, no unknown space) is feasible, and its optimal duration
    replaces the 5 h placeholder; P20 leaves the critical path to P30 (3 h)."""
    out, cdir = tmp_path / "s.csv", tmp_path / "cmp"
    args = ["examples/schedule_plan.csv", "--plan", "P20", "--compare-dir", str(cdir)]
    code, text, err = run(["schedule", "update", *args, "-o", str(out), "--json"], capsys)
    assert code == 0, err
    d = json.loads(text)
    cmp = json.loads((cdir / "P20" / "compare.json").read_text())
    assert cmp["plan_status"] == "ok" and 0 < cmp["optimal_s"] < cmp["manual_s"]
    assert d["changed"][0]["new_duration_h"] == pytest.approx(cmp["optimal_s"] / 3600.0)
    assert (d["finish_before_h"], d["finish_after_h"]) == (8.0, 6.0)
    assert d["critical_after"] == ["P10", "P30", "P40"]
