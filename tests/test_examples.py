"""Every shipped example YAML gets a smoke test: examples/<name>.yaml with a script runs
examples/<name>.py; activity YAMLs load as activities; the schedule options drive a recovery;
and the README's main job (examples/main_job.py) runs end to end."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ALL_YAML = sorted((REPO / "examples").rglob("*.yaml"))
EXAMPLES = [p for p in ALL_YAML if p.with_suffix(".py").is_file()]
# the standalone plan of the example activity is also the main job's first stage
SLOW = {"rubble_removal"}


def test_there_are_examples():
    assert any(p.stem == "demo" for p in EXAMPLES)


def _run(args, tmp_path, timeout=900):
    return subprocess.run(
        [sys.executable, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
    )


def _check_outputs(tmp_path):
    outputs = list(tmp_path.iterdir())
    assert outputs, "the example wrote nothing"
    for p in outputs:
        if p.suffix == ".json":
            json.loads(p.read_text())
        if p.suffix == ".html":
            assert "<html" in p.read_text()[:2000].lower()


@pytest.mark.parametrize(
    "yaml_path",
    [pytest.param(p, marks=pytest.mark.slow) if p.stem in SLOW else p for p in EXAMPLES],
    ids=[p.stem for p in EXAMPLES],
)
def test_example_runs(yaml_path, tmp_path):
    script = yaml_path.with_suffix(".py")
    r = _run([script, "--config", yaml_path, "--out-dir", tmp_path], tmp_path)
    # exit code 1: the example ran but a result is not ok (e.g. the demo's motion collides)
    assert r.returncode in (0, 1), r.stdout[-2000:] + r.stderr[-4000:]
    _check_outputs(tmp_path)
    if yaml_path.stem == "demo":
        check_demo(tmp_path, r.returncode)


def test_every_yaml_has_a_smoke_test():
    """A YAML without a script is an activity (it loads) or the schedule options (it drives a
    recovery of the example schedule): nothing shipped goes untested."""
    from flexdrake.planning import Activity
    from flexdrake.schedule import load_schedule
    from flexdrake.schedule.recovery import recover

    for p in ALL_YAML:
        if p in EXAMPLES:
            continue
        if p.name == "schedule_options.yaml":
            from flexdrake.schedule.recovery import load_options, parse_delay

            s = load_schedule(REPO / "examples" / "schedule.csv")
            options = load_options(p)
            first = next(iter(options))
            res = recover(s, [parse_delay(f"{first}=+4")], options)
            d = res.to_dict()
            assert d["finish_h"] <= d["delayed_finish_h"] + 1e-9
            continue
        if "vary" in (p.read_text(encoding="utf-8")):
            # a sweep file: it loads, and every variant is an activity that validates (variants()
            # validates each and raises SpecError naming the variant)
            from flexdrake.sweep.variants import load_sweep, variants

            vs = variants(load_sweep(p))
            assert vs, f"{p}: a sweep without variants"
            assert all(v.yaml for v in vs)
            continue
        a = Activity.load(p)
        assert a.steps, f"{p}: an activity without steps"


def test_main_job_runs_end_to_end(tmp_path):
    """The main job's rubble removal (``--rows A80``): plan -> comparison -> schedule update;
    every output parses, and the exit code follows the verdicts."""
    _main_job(tmp_path, ["--rows", "A80"])


@pytest.mark.slow
def test_make_demo_plans_the_three_robot_rows(tmp_path):
    """make demo (the default rows A60, A80, A100): the valve turn and the pipe cut are feasible
    in the committed scan and all three rows take their optimal durations in the schedule."""
    _main_job(tmp_path, [], three=True)


def _main_job(tmp_path, extra, three=False):
    r = _run(
        [REPO / "examples" / "main_job.py", "--out-dir", tmp_path, *extra],
        tmp_path,
        timeout=2400 if three else 900,
    )
    assert r.returncode in (0, 1), r.stdout[-3000:] + r.stderr[-4000:]
    _check_outputs(tmp_path)
    plan = json.loads((tmp_path / "plan.json").read_text())
    assert (tmp_path / "trajectory.csv").read_text().startswith("t,")
    out = tmp_path
    # the example activity is feasible in the committed scan with unknown space unsafe
    # (the default): the whole chain runs and the demo exits 0
    assert plan["status"] == "ok", plan["reason"]
    assert plan["unknown_space"] == "unsafe"
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-4000:]
    assert "WARNING" not in r.stderr  # no library noise (toppra) on the console
    assert len(plan["steps"]) >= 8
    cmp = json.loads((out / "compare.json").read_text())
    assert cmp["optimal_s"] == pytest.approx(plan["duration_s"], rel=1e-6)
    assert cmp["manual_s"] > cmp["optimal_s"]
    assert "critical path after" in r.stdout
    assert (out / "schedule.csv").is_file() and (out / "gantt.html").is_file()
    if not three:
        return
    # the valve isolation (A60, a turn) and the pipe cutting (A100, a cut) are planned too,
    # feasible in the committed scan, and all three rows take their optimal durations
    import csv

    with open(out / "schedule.csv", newline="") as f:
        rows = {row["id"]: row for row in csv.DictReader(f)}
    for aid, kind in (("A60", "turn"), ("A100", "cut")):
        p = json.loads((out / aid / "plan.json").read_text())
        assert p["status"] == "ok", p["reason"]
        assert p["unknown_space"] == "unsafe"
        task = [st for st in p["steps"] if st["kind"] == kind]
        assert task and all(st["status"] == "ok" for st in task)
        c = json.loads((out / aid / "compare.json").read_text())
        assert c["optimal_s"] == pytest.approx(p["duration_s"], rel=1e-6)
        if c["status"] != "ok":  # the manual way's verdict is said, not hidden
            assert f"{aid}: the manual way is {c['status']}" in r.stdout
    for aid, folder in (("A60", out / "A60"), ("A80", out), ("A100", out / "A100")):
        c = json.loads((folder / "compare.json").read_text())
        assert float(rows[aid]["duration_h"]) == pytest.approx(c["optimal_s"] / 3600, abs=1e-3)


def check_demo(out, returncode):
    """The README's main job: it reaches its target and checks it truthfully."""
    summary = json.loads((out / "demo.json").read_text())
    assert len((out / "demo.html").read_text()) > 10_000
    assert summary["ik"]["status"] in ("ok", "solved")
    assert summary["tcp_at_reach_m"] == pytest.approx([-1.0, -1.6, 0.25], abs=1e-3)
    assert summary["mesh"]["faces"] > 1000
    col = summary["collision"]
    # The fast check is conservative: whatever the exact verifier finds, it finds too.
    if col["verify"]["status"] != "ok":
        assert col["check"]["status"] != "ok"
    assert col["check"]["env_clearance_m"] <= col["verify"]["env_clearance_m"] + 1e-9
    assert col["path"]["status"] in ("ok", "colliding") and col["path"]["n_checked"] > 10
    # the exit code follows the verdicts: 1 when the motion (or the posture) is not free
    all_ok = col["check"]["status"] == "ok" and col["path"]["status"] == "ok"
    assert returncode == (0 if all_ok else 1)
