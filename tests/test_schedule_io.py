"""Reading and writing schedules: CSV errors, CSV fuzzing, round trips through independent
readers (csv, xerparser, ElementTree), an XER checked against dates P6 computed."""

from __future__ import annotations

import csv
import datetime as dt
import xml.etree.ElementTree as ET

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flexdrake.errors import FlexdrakeError
from flexdrake.schedule.critical import cpm
from flexdrake.schedule.io import load_schedule, save_schedule
from flexdrake.schedule.model import ScheduleError
from flexdrake.schedule.updates import update

HEADER = "id,name,duration_h,predecessors\n"


def write(tmp_path, text, name="s.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "body,needle",
    [
        ("A,a,1,\nB,b,2,Z\n", r"s.csv:3: activity 'B': unknown predecessor 'Z'"),
        ("A,a,1,C\nB,b,2,A\nC,c,1,B\n", "cycle: A -> B -> C -> A"),
        ("A,a,1,\nB,b,2,A+1x\n", "s.csv:3: activity 'B': predecessor 'A+1x'"),
        ("A,a,1,\nB,b,2,AXX+1\n", "s.csv:3: activity 'B': unknown predecessor 'AXX'"),
        ("A,a,1,\nB,b,2,AFS+x\n", "s.csv:3: activity 'B': predecessor 'AFS+x'"),
        ("A,a,-1,\n", "s.csv:2: activity 'A': duration_h = '-1': expected a finite number >= 0"),
        ("A,a,abc,\n", "s.csv:2: activity 'A': duration_h = 'abc': expected a number"),
        ("A,a,1,\nA,b,1,\n", "s.csv:3: activity 'A': id given twice (first on line 2)"),
        ("A,a,1,A\n", "s.csv:2: activity 'A': its own predecessor"),
    ],
)
def test_bad_input_one_line_naming_file_line_activity(tmp_path, body, needle):
    p = write(tmp_path, HEADER + body)
    with pytest.raises(ScheduleError) as e:
        load_schedule(p)
    msg = str(e.value)
    assert needle in msg and "\n" not in msg and str(p) in msg


def test_missing_column_named(tmp_path):
    p = write(tmp_path, "id,name,predecessors\nA,a,\n")
    with pytest.raises(ScheduleError, match=r"s.csv:1: missing column\(s\) duration_h"):
        load_schedule(p)


def test_cycle_named_in_order(tmp_path):
    p = write(tmp_path, HEADER + "A,a,1,\nB,b,1,A;D\nC,c,1,B\nD,d,1,CSS+1\nE,e,1,D\n")
    with pytest.raises(ScheduleError) as e:
        load_schedule(p)
    assert "B -> C -> D -> B" in str(e.value)


def test_predecessor_syntax(tmp_path):
    p = write(
        tmp_path, HEADER + "A20,a,1,\nA30,b,1,\nA50,c,2,\nX,x,1,A30;A20SS+2;A50FF-1;A30SF+0.5h\n"
    )
    s = load_schedule(p)
    rels = [(r.pred, r.type, r.lag_h) for r in s.activities["X"].preds]
    assert rels == [("A30", "FS", 0), ("A20", "SS", 2), ("A50", "FF", -1), ("A30", "SF", 0.5)]


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.binary(max_size=400))
def test_random_bytes_give_a_schedule_or_a_flexdrake_error(tmp_path, data):
    p = tmp_path / "fuzz.csv"
    p.write_bytes(data)
    try:
        s = load_schedule(p)
    except FlexdrakeError as e:
        assert "\n" not in str(e)
    else:
        cpm(s)


field = st.one_of(
    st.text(max_size=8),
    st.sampled_from(["", "nan", "inf", "-0", "1e308", "1e-320", "A", "A;", ";;", "AFS", "A+",
                     "ASS+-1", "A FF -2", "B;C", "A SF+1e3", "\x00", '"', "\r\n"]),
)  # fmt: skip


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(rows=st.lists(st.tuples(st.sampled_from(["A", "B", "C", "", "A "]), field, field, field),
                     max_size=5))  # fmt: skip
def test_weird_values_give_a_schedule_or_a_flexdrake_error(tmp_path, rows):
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["id", "name", "duration_h", "predecessors"])
    w.writerows(rows)
    p = tmp_path / "weird.csv"
    p.write_text(buf.getvalue())
    try:
        s = load_schedule(p)
    except FlexdrakeError:
        return
    r = cpm(s)
    assert r.project_finish_h >= 0


def test_csv_round_trip_changes_only_the_updated_duration(tmp_path):
    src = "examples/schedule.csv"
    s = load_schedule(src)
    new, _ = update(s, {"A80": 0.4321})
    out = tmp_path / "out.csv"
    save_schedule(out, new)
    before = list(csv.DictReader(open(src, newline="")))
    after = list(csv.DictReader(open(out, newline="")))
    assert len(before) == len(after)
    for b, a in zip(before, after, strict=True):
        if b["id"] == "A80":
            assert float(a["duration_h"]) == pytest.approx(0.4321)
            b = dict(b, duration_h=a["duration_h"])
        assert a == b


def _xer_tables(path):
    """Independent: xerparser's view of every activity and relationship."""
    from xerparser import Xer

    x = Xer.reader(str(path))
    tasks = {
        t.task_code: (t.name, t.target_drtn_hr_cnt, t.remain_drtn_hr_cnt, t.calendar.name,
                      t.status.name)
        for t in x.tasks.values()
    }  # fmt: skip
    rels = sorted(
        (r.predecessor.task_code, r.successor.task_code, r.link, r.lag)
        for r in x.relationships.values()
    )
    cals = {c.name: (c.day_hr_cnt, c.week_hr_cnt, c.data) for c in x.calendars.values()}
    proj = [(p.short_name, p.plan_start_date, p.data_date) for p in x.projects.values()]
    return tasks, rels, cals, proj


def test_xer_round_trip_through_xerparser(tmp_path):
    s = load_schedule("examples/schedule.csv", start=dt.datetime(2027, 1, 4, 8))
    first = tmp_path / "sched.xer"
    save_schedule(first, s)  # MPXJ's XER writer
    t0, r0, c0, p0 = _xer_tables(first)
    assert set(t0) == set(s.activities)
    assert len(r0) == sum(len(a.preds) for a in s.activities.values())
    x = load_schedule(first)
    assert cpm(x).project_finish_h == pytest.approx(cpm(s).project_finish_h)
    new, _ = update(x, {"A60": 0.25, "A100": 1.5})
    second = tmp_path / "updated.xer"
    save_schedule(second, new)  # the patch writer: only the two activities change
    t1, r1, c1, p1 = _xer_tables(second)
    assert (r1, c1, p1) == (r0, c0, p0)
    for code in t0:
        if code in ("A60", "A100"):
            want = {"A60": 0.25, "A100": 1.5}[code]
            assert t1[code][1] == pytest.approx(want) and t1[code][2] == pytest.approx(want)
            assert t1[code][0] == t0[code][0] and t1[code][3:] == t0[code][3:]
        else:
            assert t1[code] == t0[code]
    a, b = first.read_bytes().splitlines(), second.read_bytes().splitlines()
    assert len(a) == len(b) and sum(x != y for x, y in zip(a, b, strict=True)) == 2


def _mspdi_tasks(path):
    """Independent: ElementTree's view of the MSPDI tasks and links."""
    ns = {"p": "http://schemas.microsoft.com/project"}
    root = ET.parse(path).getroot()
    tasks = {}
    for t in root.iterfind("p:Tasks/p:Task", ns):
        links = sorted(
            (ln.findtext("p:PredecessorUID", "", ns), ln.findtext("p:Type", "", ns),
             ln.findtext("p:LinkLag", "", ns))
            for ln in t.iterfind("p:PredecessorLink", ns)
        )  # fmt: skip
        tasks[t.findtext("p:ID", "", ns)] = {
            "name": t.findtext("p:Name", "", ns),
            "duration": t.findtext("p:Duration", "", ns),
            "links": links,
            "calendar": t.findtext("p:CalendarUID", "", ns),
        }
    cals = ET.tostring(root.find("p:Calendars", ns))
    return tasks, cals, root.findtext("p:StartDate", "", ns)


def test_mspdi_round_trip_through_elementtree(tmp_path):
    s = load_schedule("examples/schedule.csv", start=dt.datetime(2027, 1, 4, 8))
    first = tmp_path / "sched.xml"
    save_schedule(first, s)
    t0, c0, st0 = _mspdi_tasks(first)
    x = load_schedule(first)
    assert cpm(x).project_finish_h == pytest.approx(cpm(s).project_finish_h)
    ids = {a.name: a.id for a in x.activities.values()}
    target = ids["Rubble removal (robot)"]
    new, _ = update(x, {target: 0.75})
    second = tmp_path / "updated.xml"
    save_schedule(second, new)
    t1, c1, st1 = _mspdi_tasks(second)
    assert (c1, st1) == (c0, st0)
    for k in t0:
        if k == target:
            assert t1[k]["duration"] == "PT0H45M0S"
            assert {**t1[k], "duration": ""} == {**t0[k], "duration": ""}
        else:
            assert t1[k] == t0[k]


def _p6_xer_text() -> str:
    """An XER with the facts of MPXJ's test file ``junit/data/calendar/invalid/invalid-8.4.xer``
    (github.com/joniles/mpxj, exported from Primavera P6 8.4 on 2015-02-25): project EC00640,
    data date 2015-02-24, calendar 178 "Corporate - Standard Full Time" (Monday to Friday
    08:00-16:00), activities with remaining durations 800, 600, 200 and 0 h, and the early
    dates P6 computed for them."""
    cal = (
        "(0||CalendarData()((0||DaysOfWeek()((0||1()())"
        + "".join(f"(0||{d}()((0||0(f|16:00|s|08:00)())))" for d in range(2, 7))
        + "(0||7()())))(0||Exceptions()((0||0(d|40179)())))))"
    )

    def row(*v):
        return "%R\t" + "\t".join(str(x) for x in v)

    tasks = [  # code, status, remaining h, actual start
        ("A1000", "TK_NotStart", 800, ""), ("A1010", "TK_Active", 600, "2015-02-24 08:00"),
        ("A1020", "TK_Active", 200, "2015-02-24 08:00"),
        ("A1030", "TK_Active", 0, "2015-02-24 08:00"),
    ]  # fmt: skip
    lines = [
        "ERMHDR\t8.4\t2015-02-25\tProject\tadmin\tadmin\tdbxDatabaseNoName\tProject Management"
        "\tUSD",
        "%T\tPROJECT",
        "%F\tproj_id\tproj_short_name\tclndr_id\tlast_recalc_date\tplan_start_date\tadd_date\texport_flag",
        row(4507, "EC00640", 178, "2015-02-24 00:00", "2015-02-24 00:00", "2015-02-24 00:00", "Y"),
        "%T\tCALENDAR",
        "%F\tclndr_id\tdefault_flag\tclndr_name\tproj_id\tbase_clndr_id\tclndr_type\tday_hr_cnt\tclndr_data",
        row(178, "Y", "Corporate - Standard Full Time", "", "", "CA_Base", 8, cal),
        "%T\tPROJWBS",
        "%F\twbs_id\tproj_id\tseq_num\tproj_node_flag\tstatus_code\twbs_short_name\twbs_name",
        row(26010, 4507, 400, "Y", "WS_Open", "EC00640", "Percent Complete Test"),
        "%T\tTASK",
        "%F\ttask_id\tproj_id\twbs_id\tclndr_id\ttask_type\tduration_type\tstatus_code\ttask_code"
        "\ttask_name\tremain_drtn_hr_cnt\ttarget_drtn_hr_cnt\tact_start_date",
    ]
    for k, (code, status, rem, act) in enumerate(tasks):
        lines.append(row(101717 + k, 4507, 26010, 178, "TT_Task", "DT_FixedDUR2", status, code,
                         code, rem, 800, act))  # fmt: skip
    lines += [
        "%T\tTASKPRED",
        "%F\ttask_pred_id\ttask_id\tpred_task_id\tpred_type\tlag_hr_cnt",
        "%E",
        "",
    ]
    return "\r\n".join(lines)


def test_xer_against_dates_p6_computed(tmp_path):
    p = tmp_path / "p6.xer"
    p.write_text(_p6_xer_text())
    r = cpm(load_schedule(p)).by_id()
    p6 = {  # early start, early finish, as P6 8.4 stored them in the file
        "A1000": ("2015-02-24T08:00:00", "2015-07-13T16:00:00"),
        "A1010": ("2015-02-24T08:00:00", "2015-06-08T16:00:00"),
        "A1020": ("2015-02-24T08:00:00", "2015-03-30T16:00:00"),
        "A1030": ("2015-02-24T08:00:00", "2015-02-24T08:00:00"),
    }
    for code, (es, ef) in p6.items():
        assert (r[code].es_date, r[code].ef_date) == (es, ef), code
