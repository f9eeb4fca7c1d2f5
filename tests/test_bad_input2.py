"""Issue 24: bad input, second round. Every case of the issue is a test here: no hang, no
traceback, one line and exit 2 for bad input, 1 for a result that is not ok, and no "ok"
that is not. Run through the real entry point (``flexdrake.cli.main`` in-process, or a
subprocess where the terminal output itself is the property)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexdrake.cli import main

REPO = Path(__file__).resolve().parents[1]
SMALL_E57 = REPO / "scans" / "test_field_small.e57"
BENCH = REPO / "examples" / "activities" / "bench_reach.yaml"


def run(args, capsys):
    """The CLI in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def subprocess_run(*args, timeout=300):
    """The CLI in a subprocess: (exit code, stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.run(
        [sys.executable, "-m", "flexdrake", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=timeout,
    )
    return p.returncode, p.stdout, p.stderr


def one_error_line(err: str) -> str:
    """The one line of a bad-input error (nothing else on stderr but warnings)."""
    lines = [ln for ln in err.splitlines() if ln.strip() and "warning:" not in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith("flexdrake: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _floor_xyz(path, scale=1.0, station=False):
    """A 3 m x 3 m floor of points at 3 cm (an XYZ file in 1/scale m), or a PCD whose
    VIEWPOINT is a station 1.5 m above its centre."""
    g = np.arange(-1.5, 1.5, 0.03)
    x, y = np.meshgrid(g, g)
    pts = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)] * scale
    if not station:
        np.savetxt(path, pts, fmt="%.6f")
        return path
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 {1.5 * scale} 1 0 0 0\n"
        f"POINTS {len(pts)}\nDATA ascii\n"
    )
    path.write_text(head + "".join(f"{a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in pts))
    return path


def _activity(tmp_path, body: str, name="a.yaml") -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


# --- case 11: usage errors are one line ---------------------------------------------------


@pytest.mark.parametrize(
    "args, word",
    [
        (["collide", "--unknown", "maybe"], "--unknown"),
        (["manual", "ops.csv"], "--activity"),
        (["plan", "--seed", "abc", "x.yaml"], "--seed"),
        (["nope"], "nope"),
        (["schedule", "nope"], "nope"),
    ],
)
def test_usage_errors_are_one_line_exit_2(args, word, capsys):
    code, out, err = run(args, capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert word in line and "--help" in line


def test_usage_error_in_a_subprocess_is_one_line():
    code, out, err = subprocess_run("collide", "--unknown", "maybe", timeout=120)
    assert code == 2 and out == ""
    assert "'maybe'" in one_error_line(err)


# --- case 2: a file in the wrong unit stops, unless forced ---------------------------------


def test_scan_in_the_wrong_unit_stops_collide(tmp_path, capsys):
    """The committed scan read as millimetres is a 5.5 mm room: an error at once (it used to
    go on and crash in the occupancy map); the error names the file and the likely unit."""
    csv = tmp_path / "q.csv"
    csv.write_text("swing2\n0\n")
    code, out, err = run(
        ["collide", "--env", SMALL_E57, "--configs", csv, "--unit", "mm", "--json"], capsys
    )
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "test_field_small.e57" in line and "'m'" in line and "--force" in line


def test_forced_wrong_unit_runs_and_says_not_free(tmp_path, capsys):
    """With --force the 5 mm room (its rays cover less than a voxel: the case that raised
    IndexError in insert_misses) is used as it is: a warning, and no configuration called
    free where nothing is known."""
    scan = _floor_xyz(tmp_path / "floor.pcd", scale=1.0, station=True)
    csv = tmp_path / "q.csv"
    csv.write_text("swing2\n0\n")
    args = ["collide", "--env", scan, "--configs", csv, "--unit", "mm", "--json"]
    code, out, err = run(args, capsys)
    assert code == 2 and "--force" in one_error_line(err)
    code, out, err = run([*args, "--force"], capsys)
    assert code in (0, 1) and "Traceback" not in err, err
    assert "implausible" in err or "plausible range" in err
    d = json.loads(out)
    assert d["n_configs"] == 1


def test_cad_mesh_in_the_wrong_unit_stops_plan(tmp_path, capsys):
    """A CAD mesh given ``unit: mm`` (a 5 mm bench) used to plan "ok"; it is an error naming
    the file, and ``force: true`` lets it through."""
    body = BENCH.read_text().replace(
        "{file: bench_room.obj}", f"{{file: {BENCH.parent / 'bench_room.obj'}, unit: mm}}"
    )
    act = _activity(tmp_path, body)
    code, out, err = run(["plan", act, "-o", tmp_path / "out", "--json"], capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "bench_room.obj" in line and "unit='mm'" in line
    assert not (tmp_path / "out" / "plan.json").exists()


def test_placement_force_must_be_a_bool():
    from flexdrake.errors import SpecError
    from flexdrake.scans.placement import Placement

    with pytest.raises(SpecError, match=r"Placement\.force"):
        Placement(force="yes").validate()


# --- case 10: collide --unknown free warns -------------------------------------------------


def test_collide_unknown_free_warns(tmp_path, capsys):
    scan = _floor_xyz(tmp_path / "floor.pcd", station=True)
    csv = tmp_path / "q.csv"
    csv.write_text("swing2\n0\n")
    args = ["collide", "--env", scan, "--configs", csv, "--json", "--unknown", "free"]
    code, out, err = run(args, capsys)
    assert code in (0, 1), err
    d = json.loads(out)
    assert any("unknown='free'" in w for w in d["warnings"])
    assert "flexdrake: warning: unknown='free'" in err


def test_misses_in_a_room_smaller_than_a_voxel():
    """A scan read in the wrong unit and forced (a 5 mm room): every no-return ray stops
    within a voxel of the station, so no ray clears anything (this raised IndexError in
    ``insert_misses``); the map stays unknown around it, never free."""
    from flexdrake.scans import PointCloud
    from flexdrake.world.occupancy import FREE, OccupancyConfig, OccupancyMap

    rng = np.random.default_rng(24)
    station = np.array([0.001, 0.002, 0.0015])
    pts = rng.uniform(0.0, 0.005, (500, 3))
    dirs = rng.normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    cloud = PointCloud(points=pts, scanner_position_W=station, miss_directions=dirs, source="t")
    m = OccupancyMap(OccupancyConfig(resolution_m=0.05, miss_range_m=4.0))
    m.insert_cloud(cloud)
    assert m.insert_misses(station, dirs) == len(dirs)
    lo, hi = m.bounds
    g = m.grid(station - 1.0, station + 1.0)
    far = station + dirs * 0.5
    assert not np.any(g.classify(far) == FREE)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))


# --- case 3: huge lags and durations in the schedule ---------------------------------------


def _csv(tmp_path, body, name="s.csv"):
    path = tmp_path / name
    path.write_text("id,name,duration_h,predecessors\n" + body)
    return path


@pytest.mark.parametrize(
    "body, word",
    [
        ("A,a,10,\nB,b,1,AFS+1e9\n", "lag"),
        ("A,a,1e9,\nB,b,1,A\n", "duration_h"),
        ("A,a,10,\nB,b,1,ASS-1e9\n", "lag"),
    ],
)
@pytest.mark.parametrize("extra", [[], ["--calendar", "5x8"]])
def test_huge_lags_and_durations_are_one_line(tmp_path, capsys, body, word, extra):
    sched = _csv(tmp_path, body)
    for cmd in (["cpm"], ["gantt", "-o", tmp_path / "g.html"]):
        code, out, err = run(["schedule", *cmd, sched, "--start", "2025-01-01", *extra], capsys)
        assert code == 2 and out == ""
        assert word in one_error_line(err) and "100000" in err
    assert not (tmp_path / "g.html").exists()


def test_a_finish_beyond_the_calendars_reach_is_an_error(tmp_path, capsys):
    """Each value within the bound, the sum beyond what a calendar can date: an error that
    says so, never an OverflowError, nor a date extrapolated past the working-time table."""
    rows = "".join(f"A{i},a,90000,{f'A{i - 1}' if i else ''}\n" for i in range(40))
    sched = _csv(tmp_path, rows)
    code, out, err = run(["schedule", "cpm", sched, "--start", "2025-01-01", "--calendar", "5x8"],
                         capsys)  # fmt: skip
    assert code == 2 and "beyond its reach" in one_error_line(err)
    # continuous: 3.6e6 h is year 2435, a real date
    code, out, err = run(["schedule", "cpm", sched, "--start", "2025-01-01", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["project_finish_h"] == pytest.approx(40 * 90000)


def test_calendar_date_beyond_year_9999_is_an_input_error():
    import datetime as dt

    from flexdrake.errors import InputError
    from flexdrake.schedule.calendars import continuous

    c = continuous(dt.datetime(2025, 1, 1))
    assert c.date(24.0) == dt.datetime(2025, 1, 2)
    with pytest.raises(InputError, match="9999"):
        c.date(1e9)


# --- case 5: a truncated XER -------------------------------------------------------------

P6 = REPO / "tests" / "data" / "p6" / "H1-07.xer"


def _xer_lines():
    text = P6.read_bytes().decode("latin-1")
    return text.split("\r\n")


@pytest.mark.parametrize("cut", ["half", "after_one_pred", "short_row", "no_end"])
def test_truncated_xer_is_an_error_naming_the_line(tmp_path, capsys, cut):
    lines = _xer_lines()
    path = tmp_path / "cut.xer"
    if cut == "half":
        raw = P6.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
        word = "%E"
    elif cut == "after_one_pred":
        k = next(i for i, ln in enumerate(lines) if ln.startswith("%T\tTASKPRED"))
        path.write_bytes(("\r\n".join(lines[: k + 3]) + "\r\n").encode("latin-1"))
        word = "%E"
    elif cut == "short_row":
        k = next(i for i, ln in enumerate(lines) if ln.startswith("%R\t"))
        lines[k] = "\t".join(lines[k].split("\t")[:3])
        path.write_bytes("\r\n".join(lines).encode("latin-1"))
        word = f"cut.xer:{k + 1}:"
    else:
        end = max(i for i, ln in enumerate(lines) if ln.strip() == "%E")
        path.write_bytes("\r\n".join(lines[:end]).encode("latin-1"))
        word = "%E"
    code, out, err = run(["schedule", "cpm", path], capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert word in line and "cut.xer:" in line


def test_the_whole_xer_still_reads(capsys):
    code, out, err = run(["schedule", "cpm", P6, "--json"], capsys)
    assert code == 0, err
    assert len(json.loads(out)["activities"]) > 10


# --- case 6: ids that end in FS/SS/FF/SF ---------------------------------------------------


def test_existing_id_takes_precedence_over_the_type_suffix(tmp_path, capsys):
    """A (10 h), AFS (1 h), B after AFS (1 h): by hand the finish is 10 h and the critical
    path is A (AFS is an activity, not A + FS)."""
    sched = _csv(tmp_path, "A,a,10,\nAFS,afs,1,\nB,b,1,AFS\n")
    code, out, err = run(["schedule", "cpm", sched, "--json"], capsys)
    assert code == 0, err
    d = json.loads(out)
    assert d["project_finish_h"] == 10.0 and d["critical_path"] == ["A"]
    # the id alone, with no A: was rejected as "unknown predecessor 'A'"
    sched = _csv(tmp_path, "AFF,a,10,\nB,b,1,AFF\n", "t.csv")
    code, out, err = run(["schedule", "cpm", sched, "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["critical_path"] == ["AFF", "B"]


def test_ambiguous_suffix_is_an_error_and_each_reading_can_be_written(tmp_path, capsys):
    sched = _csv(tmp_path, "A,a,10,\nAFS,afs,1,\nB,b,1,AFS+2\n")
    code, out, err = run(["schedule", "cpm", sched], capsys)
    assert code == 2 and "ambiguous" in one_error_line(err) and "AFSFS+2" in err
    for text, finish in (("AFSFS+2", 10.0), ("A+2", 13.0)):
        sched = _csv(tmp_path, f"A,a,10,\nAFS,afs,1,\nB,b,1,{text}\n", "u.csv")
        code, out, err = run(["schedule", "cpm", sched, "--json"], capsys)
        assert code == 0, err
        assert json.loads(out)["project_finish_h"] == finish


def test_ids_with_a_dash_are_themselves(tmp_path, capsys):
    """P6-style ids such as EC-100: the predecessor EC-100 is that activity, not EC with a
    lag of -100 h (when EC exists too)."""
    sched = _csv(tmp_path, "EC,ec,5,\nEC-100,x,20,\nB,b,1,EC-100\n")
    code, out, err = run(["schedule", "cpm", sched, "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["critical_path"] == ["EC-100", "B"]


# --- case 7: --set PLAN:manual ------------------------------------------------------------


def test_set_manual_from_a_plan_is_an_error(tmp_path, capsys):
    sched = _csv(tmp_path, "A,a,10,\nB,b,1,A\n")
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"status": "ok", "reason": "", "duration_s": 39.9, "steps": []}))
    manual = tmp_path / "manual.json"
    manual.write_text(
        json.dumps({"status": "ok", "reason": "", "duration_s": 120.0, "n_operations": 3})
    )
    out_csv = tmp_path / "o.csv"
    cases = [(f"{plan}:manual", False), (f"{manual}:optimal", False)]
    cases += [(f"{plan}:optimal", True), (f"{manual}:manual", True), (str(plan), True)]
    for spec, ok in cases:
        code, _, err = run(
            ["schedule", "update", sched, "--set", f"B={spec}", "-o", out_csv, "--json"], capsys
        )
        if ok:
            assert code == 0, err
        else:
            assert code == 2 and "holds no" in one_error_line(err)
            assert not out_csv.exists()
