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

Of the 276 values, 266 agree exactly. The 10 others are three things, each asserted below:

- Finish milestones (F2B, F3B, P6's ``TT_FinMile``): P6 puts a finish milestone at the end of
  the working period (16:00), we put every milestone's early dates at the next working
  instant (08:00 the next working day): the same working instant on its calendar (4 dates).
- The free float of their predecessors on other calendars (F2A, F3A): P6 measures it to the
  16:00 date, we to the 08:00 one; the difference is exactly the working time of the
  predecessor's calendar between the two (2 h on Mon-Fri 07-17, 16 h on the 24-hour one).
- F15A, in progress (started 2026-03-09 08:00, 16 of 24 h left), SS +24 h to F15B: P6 (its
  "start-to-start lag from Early Start" option, ``sched_lag_early_start_flag`` Y) counts the
  lag from the actual start, so only the 8 h not yet elapsed at the data date remain; we
  count the whole 24 h from the data date (late start, late finish, total and free float).
  With the lag set to the 8 h left, our CPM gives P6's values for F15A and changes nothing
  else.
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


def _p6() -> dict[str, tuple]:
    out = {}
    with open(DATA / "h1s-fp-p6-values.csv", newline="") as f:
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
    assert n - len(bad) == 266, sorted(bad)
    expected = {(k, f) for k in FINISH_MILESTONES for f in ("es", "ef")}
    expected |= {("F2A", "ff"), ("F3A", "ff")}
    expected |= {("F15A", f) for f in ("ls", "lf", "tf", "ff")}
    assert set(bad) == expected, sorted(set(bad) ^ expected)

    cals = {k: schedule.calendars[a.calendar] for k, a in schedule.activities.items()}

    def work(k, when):  # cumulative working hours of k's calendar at a wall-clock time
        return cals[k].work(cals[k].to_hours(when))

    # 1. finish milestones: P6 at the end of a working period, ours at the start of the next
    # one, the same working instant on the milestone's calendar
    for k in FINISH_MILESTONES:
        for f in ("es", "ef"):
            o, t = bad[(k, f)]
            assert t.time() == dt.time(16) and o == dt.datetime.combine(
                t.date(), dt.time(8)
            ) + dt.timedelta(days=1)
            assert work(k, o) == pytest.approx(work(k, t))
    # 2. free float of the milestone's predecessor on another calendar: ours to our date, P6's
    # to its date; the difference is the predecessor's working time between them
    for a, b in (("F2A", "F2B"), ("F3A", "F3B")):
        o, t = bad[(a, "ff")]
        gap = work(a, ours[b][0]) - work(a, p6[b][0])
        assert gap > 0 and o - t == pytest.approx(gap)
    assert bad[("F2A", "ff")] == (12.0, 10.0) and bad[("F3A", "ff")] == (136.0, 120.0)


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
