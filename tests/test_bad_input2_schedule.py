"""Issue 24, the schedule's cases: huge lags and durations (3), a truncated XER (5), ids that
end in FS/SS/FF/SF (6), ``--set PLAN:manual`` (7), negative delays and ``gantt --delay`` (12),
and read-only outputs checked first. Through the real entry point, in-process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from flexdrake.cli import main

REPO = Path(__file__).resolve().parents[1]


def run(args, capsys):
    """The CLI in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and "warning:" not in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith("flexdrake: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _read_only(path: Path) -> Path:
    path.write_text("keep\n")
    path.chmod(0o444)
    return path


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


# --- case 12: negative delays, gantt --delay --------------------------------------------


def test_negative_delay_beyond_the_duration_is_an_error(tmp_path, capsys):
    sched = _csv(tmp_path, "A,a,1,\nB,b,1,A\n")
    code, out, err = run(["schedule", "recover", sched, "--delay", "A=-5"], capsys)
    assert code == 2 and "A=-1" in one_error_line(err)
    code, out, err = run(["schedule", "recover", sched, "--delay", "A=-1", "--json"], capsys)
    assert code == 0, err
    assert json.loads(out)["delayed_finish_h"] == 1.0
    code, out, err = run(["schedule", "recover", sched, "--delay", "A=+1e9"], capsys)
    assert code == 2 and "100000" in one_error_line(err)


def test_gantt_delay_exits_as_recover_does(tmp_path, capsys):
    sched = REPO / "examples" / "schedule.csv"
    code_r, _, _ = run(["schedule", "recover", sched, "--delay", "A40=+6"], capsys)
    out = tmp_path / "g.html"
    code_g, _, err = run(["schedule", "gantt", sched, "--delay", "A40=+6", "-o", out], capsys)
    assert code_r == code_g == 1
    assert out.is_file() and "infeasible" in err  # drawn, and said not ok


def test_read_only_schedule_output_stops_before_the_work(tmp_path, capsys):
    sched = _csv(tmp_path, "A,a,1,\n")
    out = _read_only(tmp_path / "o.csv")
    code, _, err = run(["schedule", "update", sched, "--plan", "A", "-o", out], capsys)
    assert code == 2 and "read-only" in one_error_line(err)
    g = _read_only(tmp_path / "g.html")
    code, _, err = run(["schedule", "gantt", sched, "-o", g], capsys)
    assert code == 2 and "read-only" in one_error_line(err) and g.read_text() == "keep\n"
