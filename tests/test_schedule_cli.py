"""``flexdrake schedule``: JSON keys, updates from result files, recovery, Gantt, errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

from flexdrake.cli import main


def run(args, capsys):
    try:
        code = main(args)
    except SystemExit as e:  # a result that is not ok exits 1
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


OPTS = "examples/schedule_options.yaml"


@pytest.fixture
def sched(tmp_path):
    p = tmp_path / "schedule.csv"
    shutil.copy("examples/schedule.csv", p)
    return p


def test_cpm_json_keys(sched, capsys):
    code, out, _ = run(["schedule", "cpm", str(sched), "--json", "--calendar", "5x8",
                        "--start", "2027-01-04"], capsys)  # fmt: skip
    d = json.loads(out)
    assert code == 0 and d["status"] == "ok"
    assert {"project_finish_h", "critical_path", "activities"} <= set(d)
    a = d["activities"][0]
    for k in ("id", "es_h", "ef_h", "ls_h", "lf_h", "total_float_h", "free_float_h", "critical",
              "es_date", "ef_date", "ls_date", "lf_date"):  # fmt: skip
        assert k in a
    assert a["es_date"] == "2027-01-04T08:00:00"
    assert d["critical_path"][0] == "A10" and d["critical_path"][-1] == "A180"


def test_update_from_plan_manual_and_compare_json(sched, tmp_path, capsys):
    (tmp_path / "plan.json").write_text(
        json.dumps({"status": "ok", "reason": "", "duration_s": 900})
    )
    (tmp_path / "manual.json").write_text(json.dumps({"status": "ok", "duration_s": 5400}))
    (tmp_path / "compare.json").write_text(
        json.dumps({"status": "ok", "optimal_s": 1800, "manual_s": 7200})
    )
    out = tmp_path / "out.csv"
    code, text, _ = run([
        "schedule", "update", str(sched), "--set", f"A80={tmp_path / 'plan.json'}",
        "--set", f"A60={tmp_path / 'manual.json'}",
        "--set", f"A100={tmp_path / 'compare.json'}:manual", "--overhead-h", "0.5",
        "-o", str(out), "--json",
    ], capsys)  # fmt: skip
    d = json.loads(text)
    assert code == 0
    assert {
        "finish_before_h",
        "finish_after_h",
        "critical_before",
        "critical_after",
        "changed",
    } <= set(d)
    new = {c["id"]: c["new_duration_h"] for c in d["changed"]}
    assert new == {"A80": 0.75, "A60": 2.0, "A100": 2.5}
    from flexdrake.schedule import cpm, load_schedule

    assert d["finish_before_h"] == cpm(load_schedule(sched)).project_finish_h
    assert d["finish_after_h"] == cpm(load_schedule(out)).project_finish_h
    # A60 (valve isolation) is critical and on a pure FS chain: +1.5 h at least
    assert d["finish_after_h"] >= d["finish_before_h"] + 1.5 - 1e-9
    assert out.exists() and "A100," in out.read_text()
    # the XER output through -o keeps the update
    code, _, _ = run(["schedule", "update", str(sched), "--set", f"A80={tmp_path / 'plan.json'}",
                      "-o", str(tmp_path / "out.xer")], capsys)  # fmt: skip
    assert code == 0 and (tmp_path / "out.xer").read_bytes().startswith(b"ERMHDR")


def test_update_from_results_python_api(sched, tmp_path):
    from flexdrake.schedule import update_from_results

    (tmp_path / "compare.json").write_text(json.dumps({"optimal_s": 360.0, "manual_s": 3600.0}))
    rep = update_from_results(sched, {"A60": f"{tmp_path / 'compare.json'}:optimal"})
    assert rep.changed[0].new_duration_h == pytest.approx(0.1)
    assert rep.finish_after_h == pytest.approx(rep.finish_before_h - 0.4)
    assert rep.critical_before and rep.critical_after


def test_bad_result_and_not_ok_plan(sched, tmp_path, capsys):
    (tmp_path / "bad.json").write_text(json.dumps({"status": "infeasible", "reason": "blocked"}))
    code, out, err = run(
        ["schedule", "update", str(sched), "--set", f"A80={tmp_path / 'bad.json'}"], capsys
    )
    assert code == 2 and out == "" and "infeasible" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(["schedule", "update", str(sched), "--set", "A80"], capsys)
    assert code == 2 and "ID=RESULT" in err


def test_recover_json(sched, capsys):
    code, out, _ = run(["schedule", "recover", str(sched), "--delay", "A20=+6", "--options",
                        "examples/schedule_options.yaml", "--json"], capsys)  # fmt: skip
    d = json.loads(out)
    assert code == 0 and d["recoverable"] is True
    assert d["finish_h"] <= d["original_finish_h"] < d["delayed_finish_h"]
    for k in (
        "recoverable",
        "original_finish_h",
        "delayed_finish_h",
        "finish_h",
        "cost",
        "choices",
    ):
        assert k in d
    code, out, _ = run(["schedule", "recover", str(sched), "--delay", "A20=+40", "--options",
                        "examples/schedule_options.yaml", "--json"], capsys)  # fmt: skip
    d = json.loads(out)
    assert code == 1 and d["recoverable"] is False and d["finish_h"] > d["original_finish_h"]


def test_gantt_html_and_png(sched, tmp_path, capsys):
    for name in ("g.html", "g.png"):
        code, _, _ = run(["schedule", "gantt", str(sched), "-o", str(tmp_path / name),
                          "--delay", "A20=+6", "--options", OPTS], capsys)  # fmt: skip
        assert code == 0
    html = (tmp_path / "g.html").read_text()
    assert "plotly" in html and "#d62728" in html and "[robot]" in html and "before" in html
    assert (tmp_path / "g.png").read_bytes()[:4] == b"\x89PNG"


def test_cycle_error_from_the_command_line(tmp_path):
    p = tmp_path / "c.csv"
    p.write_text("id,name,duration_h,predecessors\nA,a,1,B\nB,b,1,A\n")
    r = subprocess.run([sys.executable, "-m", "flexdrake", "schedule", "cpm", str(p)],
                       capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().count("\n") == 0 and "A -> B -> A" in r.stderr


def test_example_schedule_and_activity_yamls():
    """The example's robot activities load as flexdrake.planning.Activity (the planner's
    own loader, which checks the fields and resolves the files)."""
    from pathlib import Path

    from flexdrake.planning import Activity
    from flexdrake.schedule import load_schedule

    s = load_schedule("examples/schedule.csv")
    robots = [a for a in s.activities.values() if a.robot]
    assert len(s) >= 15 and len(robots) >= 4
    kinds = set()
    for a in robots:
        act = Activity.load(Path("examples") / a.activity)
        assert len(act.steps) >= 3
        # every robot activity moves the arm to a target
        assert {st.kind for st in act.steps} & {"reach", "move_tcp"}
        kinds |= {st.kind for st in act.steps}
    # the valve and the cut are planned as motions (turn, cut), not as waits
    assert kinds >= {"drive", "reach", "grip", "turn", "cut"}
