"""The XER CPM on mixed calendars against MPXJ's PrimaveraScheduler, a second CPM engine
written independently of this one and tuned by its authors against P6 (org.mpxj.cpm).

Random networks on two calendars (5x8 with two holidays, 6x10), lags on the predecessor's
calendar, written as XER by MPXJ, read back by flexdrake and scheduled by both engines.
Dates are compared as P6 compares them: equal, or the same working instant (a finish at
16:00 equals the next day's 08:00 start on that calendar).

FS and SS relationships (with negative lags) agree on every date. FF and SF across mixed
calendars do not always agree (measured in docs/schedule.md: MPXJ gives some SF successors
an early finish minus start that is not their duration); those are not asserted here.
"""

from __future__ import annotations

import datetime as dt
import random

import pytest
from test_schedule_cpm import random_schedule  # tests/ is on sys.path (rootdir conftest)

from flexdrake.schedule.calendars import parse_calendar
from flexdrake.schedule.critical import cpm
from flexdrake.schedule.io import load_schedule, save_schedule
from flexdrake.schedule.mpxj_bridge import _py_dt, read_project, start_jvm

START = dt.datetime(2027, 1, 4, 8)


def _network(seed: int, types: tuple[str, ...], negative: bool):
    s = random_schedule(25, seed)
    rng = random.Random(seed)
    hol = [dt.date(2027, 1, 6), dt.date(2027, 1, 15)]
    s.calendars = {
        "day": parse_calendar("5x8", start=START, holidays=hol),
        "long": parse_calendar("6x10", start=START),
    }
    s.default_calendar, s.start, s.path = "day", START, "rand.xer"
    for a in s.activities.values():
        a.calendar = rng.choice(["day", "long"])
        a.duration_h = round(a.duration_h * 4) / 4  # P6 keeps minutes
        for r in a.preds:
            r.lag_h = float(round(r.lag_h)) if negative else abs(float(round(r.lag_h)))
            r.type = r.type if r.type in types else "FS"
    return s


def _compare(tmp_path, seed, types, negative):
    start_jvm()  # before the Java imports, whichever test runs first
    from java.time import LocalDateTime  # type: ignore[import-not-found]
    from org.mpxj.cpm import PrimaveraScheduler  # type: ignore[import-not-found]

    s = _network(seed, types, negative)
    path = tmp_path / f"rand{seed}.xer"
    save_schedule(path, s)
    x = load_schedule(path)
    ours = cpm(x).by_id()
    project = read_project(path)
    PrimaveraScheduler().schedule(project, LocalDateTime.of(2027, 1, 4, 8, 0))
    bad, n = [], 0
    for t in project.getTasks():
        if t.getSummary():
            continue
        aid = str(t.getActivityID())
        cal = x.calendars[x.activities[aid].calendar]
        a = ours[aid]
        for name, theirs, mine in (
            ("ES", t.getEarlyStart(), a.es_date), ("EF", t.getEarlyFinish(), a.ef_date),
            ("LS", t.getLateStart(), a.ls_date), ("LF", t.getLateFinish(), a.lf_date),
        ):  # fmt: skip
            n += 1
            th, me = _py_dt(theirs), dt.datetime.fromisoformat(mine)
            if th != me and abs(cal.work(cal.to_hours(th)) - cal.work(cal.to_hours(me))) > 1e-6:
                bad.append((aid, name, str(th), mine))
    return bad, n


@pytest.mark.parametrize("seed", range(8))
def test_fs_ss_with_negative_lags_match_mpxj_primavera_scheduler(tmp_path, seed):
    bad, n = _compare(tmp_path, seed, ("FS", "SS"), negative=True)
    assert n == 100 and not bad, bad
