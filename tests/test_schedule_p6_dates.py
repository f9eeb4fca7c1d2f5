"""The XER CPM against dates Primavera P6 itself computed, on a network with relationships.

tests/data/p6/h1s-fp.xer is the synthetic probe project ZZ-CPP-H1S-FP of
github.com/danafitkowski/cpp-cpm-engine (MIT; validation/p6-probes/h1-situations-2026-10-13/):
47 activities on five calendars (Mon-Fri 8 h with a lunch break, Mon-Fri 10 h, Mon-Sat 8 h,
every day 24 h, every day 12 h), 15 pairs joined by FS, SS, FF and SF with lags of +24 to -8 h
across calendars, the lag on the predecessor's calendar (``rcal_Predecessor``), one activity in
progress and a completed start milestone. Its authors imported it into Primavera P6
Professional 23.12.1, scheduled it with F9 from the data date 2026-03-11 08:00 and read P6's
results back from P6's database (p6-values.json there, which records this file's SHA-256):
tests/data/p6/h1s-fp-p6-values.csv holds them for the 46 unfinished activities (early and late
start and finish to the minute, total and free float in hours).

Of the 276 values, 272 agree exactly: every date, with P6's form of a date where one working
instant has two (a finish milestone, P6's ``TT_FinMile``, at 16:00 where its finish bound
ends a working period, not the next 08:00; its predecessors' free float measured to that
date). The 4 others are one thing, asserted below (it is not a date's form but a lag rule):

- F15A, in progress (started 2026-03-09 08:00, 16 of 24 h left), SS +24 h to F15B: P6 (its
  "start-to-start lag from Early Start" option, ``sched_lag_early_start_flag`` Y) counts the
  lag from the actual start, so only the 8 h not yet elapsed at the data date remain; we
  count the whole 24 h from the data date (late start, late finish, total and free float).
  With the lag set to the 8 h left, our CPM gives P6's values for F15A and changes nothing
  else.

A second project P6 scheduled, with progress, is below (H1-07: 171 of 174 values agree).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import hashlib
from pathlib import Path

import pytest

from flexdrake.schedule.critical import cpm
from flexdrake.schedule.io import load_schedule

DATA = Path(__file__).parent / "data" / "p6"
XER = DATA / "h1s-fp.xer"
SHA256 = "f2ae185875c99cbe5f0db2fccc6691a0d0b2d6b934452b6f85340bf6e0fdbac1"  # p6-values.json
FIELDS = ("es", "ef", "ls", "lf", "tf", "ff")
FINISH_MILESTONES = ("F2B", "F3B")


def _p6(stem: str = "h1s-fp") -> dict[str, tuple]:
    out = {}
    with open(DATA / f"{stem}-p6-values.csv", newline="") as f:
        for r in csv.DictReader(f):
            dates = (r["early_start"], r["early_finish"], r["late_start"], r["late_finish"])
            fl = (float(r["total_float_hr"]), float(r["free_float_hr"]))
            out[r["task_code"]] = (*(dt.datetime.fromisoformat(d) for d in dates), *fl)
    return out


def _ours(schedule) -> dict[str, tuple]:
    res = cpm(schedule).by_id()
    out = {}
    for k, a in res.items():
        dates = (a.es_date, a.ef_date, a.ls_date, a.lf_date)
        out[k] = (*(dt.datetime.fromisoformat(d) for d in dates), a.total_float_h, a.free_float_h)
    return out


def _differences(ours, p6) -> dict[tuple[str, str], tuple]:
    bad = {}
    for k, theirs in p6.items():
        for name, o, t in zip(FIELDS, ours[k], theirs, strict=True):
            if (abs(o - t) > 1e-6) if isinstance(t, float) else (o != t):
                bad[(k, name)] = (o, t)
    return bad


@pytest.fixture(scope="module")
def schedule():
    return load_schedule(XER)


def test_file_is_the_one_p6_scheduled():
    assert hashlib.sha256(XER.read_bytes()).hexdigest() == SHA256


def test_schedule_read_as_p6_has_it(schedule):
    assert schedule.data_date == dt.datetime(2026, 3, 11, 8)
    assert len(schedule.calendars) == 5
    rels = [(r.type, r.lag_h) for a in schedule.activities.values() for r in a.preds]
    assert len(rels) == 61 and {t for t, _ in rels} == {"FS", "SS", "FF", "SF"}
    assert min(lag for _, lag in rels) == -8 and max(lag for _, lag in rels) == 24
    assert schedule.activities["S0"].done
    assert schedule.activities["F15A"].remaining_h == 16


def test_cpm_against_dates_p6_computed(schedule):
    p6, ours = _p6(), _ours(schedule)
    assert len(p6) == 46 and set(p6) <= set(ours)
    bad = _differences(ours, p6)
    n = 6 * len(p6)
    assert n - len(bad) == 272, sorted(bad)
    assert set(bad) == {("F15A", f) for f in ("ls", "lf", "tf", "ff")}, sorted(bad)
    # the finish milestones at the end of the working period, as P6 has them
    for k in FINISH_MILESTONES:
        assert schedule.activities[k].milestone == "finish"
        assert ours[k][0] == ours[k][1] == dt.datetime(2026, 3, 16, 16)


def test_ss_lag_of_started_predecessor_counts_from_its_actual_start(schedule):
    """F15A started 2026-03-09 08:00 on Mon-Fri 8 h: by the data date (Wed 08:00) 16 h of its
    SS +24 h lag to F15B have elapsed. With the 8 h left, our CPM matches P6 on F15A's six
    values and every other activity stays as it was."""
    p6, before = _p6(), _ours(schedule)
    s = schedule.copy()  # activities and their relationship lists copied
    cal = schedule.calendars[schedule.activities["F15A"].calendar]
    elapsed = cal.work(cal.to_hours(schedule.data_date)) - cal.work(
        cal.to_hours(dt.datetime(2026, 3, 9, 8))
    )
    assert elapsed == 16
    b = s.activities["F15B"]
    b.preds = [
        dataclasses.replace(r, lag_h=r.lag_h - elapsed) if (r.pred, r.type) == ("F15A", "SS") else r
        for r in b.preds
    ]
    after = _ours(s)
    assert after["F15A"] == p6["F15A"]
    assert {k for k in p6 if after[k] != before[k]} == {"F15A"}


# H1-07: a progressed project P6 scheduled -------------------------------------------------
#
# tests/data/p6/H1-07.xer is case H1-07 of the same repository's held-out set H1
# (validation/held-out/H1/cases/, SHA-256 in cases.json there): 34 activities on two
# calendars (Mon-Thu 07:00-12:00 and 12:30-17:30 with two holidays and a short day; every day
# 24 h with a holiday), 63 FS/SS/FF relationships with lags of -16 to +40 h, 5 completed and
# 5 in progress (some out of sequence: A1120 finished before its FF predecessor A1050), a Start
# On or After (= SNET) constraint, retained logic, data date 2026-07-23 08:00. Imported into P6
# Professional 23.12.1 and scheduled with F9 on 13 October 2026; P6's values for the 29
# unfinished activities (validation/held-out/H1/p6-results.csv) are in H1-07-p6-values.csv.
# P6 gives several chains negative float here: the project finish is the finish milestone's
# late finish, 17:30 the evening before on the Mon-Thu calendar, which the 24-hour calendar's
# A1320 passes at 03:00 (-9.5 h), and that float runs back through the lags.
#
# All 174 values agree. The start milestone A1310 (P6's TT_Mile) is the telling one:
# - its late start and finish in start form, as P6's: 09-30 07:00, the start of the next
#   working period, not the end of the previous one (09-29 17:30, the same working instant);
# - its free float is 36 h, the slack to its only successor (the finish milestone, SS -8 h),
#   8 working hours past the project's finish: P6 bounds free float by the successors alone
#   (the project finish only for an activity with no successor).


@pytest.fixture(scope="module")
def h107():
    return load_schedule(DATA / "H1-07.xer")


def test_h107_file_is_the_one_p6_scheduled():
    digest = hashlib.sha256((DATA / "H1-07.xer").read_bytes()).hexdigest()
    assert digest == "da3a147311485ddad51b9b1d858ebed439c1d2969180955a61a9aa270e233087"


def test_h107_progressed_cpm_against_dates_p6_computed(h107):
    p6, ours = _p6("H1-07"), _ours(h107)
    acts = h107.activities
    assert len(p6) == 29 and sum(a.done for a in acts.values()) == 5
    assert sum(a.remaining_h is not None and not a.done and a.remaining_h < a.duration_h
               for a in acts.values()) == 5  # fmt: skip
    bad = _differences(ours, p6)
    assert not bad, sorted(bad)  # all 174 values
    assert acts["A1310"].milestone == "start" and acts["A1330"].milestone == "finish"
    cal = h107.calendars[acts["A1310"].calendar]
    work = lambda when: cal.work(cal.to_hours(when))  # noqa: E731
    # A1310's late dates: the start of a period, the same working instant as the end before
    assert ours["A1310"][2] == ours["A1310"][3] == dt.datetime(2026, 9, 30, 7)
    assert work(dt.datetime(2026, 9, 29, 17, 30)) == pytest.approx(work(ours["A1310"][2]))
    # its free float: the slack to the successor (SS -8 h), past the project finish's 28 h
    finish = max(v[1] for v in ours.values())  # the latest early finish, 09-30 07:00
    es = ours["A1310"][0]
    assert work(finish) - work(es) == pytest.approx(28.0)
    succ_bound = cal.at_finish(cal.work(cal.to_hours(ours["A1330"][0])) + 8)  # SS -8 h undone
    assert ours["A1310"][5] == pytest.approx(cal.work(succ_bound) - work(es)) == 36.0


def test_completed_activity_is_not_moved_by_its_predecessors(h107):
    """A1020 is complete; its completed predecessor A1010 has SS +40 h to it. A completed
    activity sits at the data date: the lag cannot push it (or its successor A1030, in
    progress, FF 0 from it) a week past the data date, as it did before this was fixed."""
    r = cpm(h107).by_id()
    assert h107.activities["A1020"].done
    assert dt.datetime.fromisoformat(r["A1020"].es_date) == h107.data_date
    assert dt.datetime.fromisoformat(r["A1030"].es_date) == h107.data_date  # P6's too
    # free float is never capped by (negative) total float, nor limited by a completed
    # successor: A1030 has -42.5 h of total float and 47 h of free float in P6 and ours
    assert (r["A1030"].total_float_h, r["A1030"].free_float_h) == (-42.5, 47.0)
    assert r["A1050"].free_float_h == 0.0  # FF 0 into A1120, completed out of sequence
    # completed activities are not on the critical path (their float is negative here)
    done = {k for k, a in h107.activities.items() if a.done}
    assert all(r[k].total_float_h < 0 for k in ("A1000", "A1010", "A1020"))
    assert not done & set(cpm(h107).critical_path) and "A1030" in cpm(h107).critical_path


# One calendar, SF relationships and a start milestone at a data date of 00:00 -------------
#
# The facts of a real P6 export (197 activities not started, one calendar working 08:00-16:00
# Sunday to Thursday and Saturday, dates in October 2013) that agreed with P6 on every total
# float but on 192 of 197 early dates: four successors of SF relationships, whose early finish
# P6 shows as the predecessor's start (e.g. 2013-10-24 08:00) where ours showed the end of the
# working period before (2013-10-23 16:00), and one start milestone that P6 shows at the data
# date (00:00) where ours showed the next working start. Each is the same working instant.


def _sun_thu_sat(start):
    from flexdrake.schedule.calendars import Calendar

    week = [[(8.0, 16.0)] if d != 4 else [] for d in range(7)]  # Friday off
    return Calendar("Sun-Thu+Sat 08-16", week=week, start=start, hours_per_day=8.0)


def _sf_schedule(calendars=1):
    from flexdrake.schedule.model import Activity, Relation, Schedule

    start = dt.datetime(2013, 10, 20)  # a Sunday, 00:00: data date and project start
    acts = [
        Activity("M", "start milestone", 0.0, milestone="start"),
        Activity("A", "four days", 32.0, [Relation("M")]),  # Sun-Wed 10-20..10-23
        Activity("C", "Thursday", 8.0, [Relation("A")]),  # 10-24 08:00
        Activity("B", "SF to C", 8.0, [Relation("C", "SF")]),  # finishes as C starts
        Activity("D", "FF to B", 4.0, [Relation("B", "FF")]),  # finishes with B
        Activity("E", "SF +4 h", 8.0, [Relation("C", "SF", 4.0)]),  # 10-24 12:00
        Activity("F", "finish milestone", 0.0, [Relation("A", "FF")], milestone="finish"),
    ]
    cals = {f"c{k}": _sun_thu_sat(start) for k in range(calendars)}
    for k, a in enumerate(acts):
        a.calendar = f"c{k % calendars}"
    return Schedule({a.id: a for a in acts}, cals, "c0", start, start, "sf.xer", "xer")


def test_sf_successors_and_start_milestone_as_p6_shows_them():
    r = cpm(_sf_schedule()).by_id()
    assert r["C"].es_date == "2013-10-24T08:00:00"
    # the SF successor finishes as its predecessor starts: P6's 10-24 08:00, not 10-23 16:00
    assert (r["B"].es_date, r["B"].ef_date) == ("2013-10-23T08:00:00", "2013-10-24T08:00:00")
    assert (r["D"].es_date, r["D"].ef_date) == ("2013-10-23T12:00:00", "2013-10-24T08:00:00")
    assert r["E"].ef_date == "2013-10-24T12:00:00"  # a lag walked into the period: no choice
    assert r["A"].ef_date == "2013-10-23T16:00:00"  # a plain finish: the end of the period
    assert r["F"].es_date == r["F"].ef_date == "2013-10-23T16:00:00"  # a finish milestone
    # the start milestone at the data date itself (00:00), its successor at the working start
    assert r["M"].es_date == r["M"].ef_date == "2013-10-20T00:00:00"
    assert r["A"].es_date == "2013-10-20T08:00:00"
    # each is the working instant of the other form: the hours and floats do not move
    cal = _sun_thu_sat(dt.datetime(2013, 10, 20))
    for k in "BDM":
        for h, d in ((r[k].es_h, r[k].es_date), (r[k].ef_h, r[k].ef_date)):
            assert cal.work(cal.to_hours(dt.datetime.fromisoformat(d))) == pytest.approx(h)
    # the same network with a calendar per activity (identical calendars: the wall-clock
    # passes, written independently of the single-calendar form rule) gives the same dates
    mixed = cpm(_sf_schedule(calendars=7)).by_id()
    for k, a in r.items():
        m = mixed[k]
        assert (a.es_date, a.ef_date, a.total_float_h) == (m.es_date, m.ef_date, m.total_float_h)
