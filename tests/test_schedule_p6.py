"""The XER CPM on mixed calendars against MPXJ's PrimaveraScheduler, a second CPM engine
written independently of this one and tuned by its authors against P6 (org.mpxj.cpm).

Random networks on two calendars (5x8 with two holidays, 6x10), lags on the predecessor's
calendar, written as XER by MPXJ, read back by flexdrake and scheduled by both engines.
Dates are compared as P6 compares them: equal, or the same working instant (a finish at
16:00 equals the next day's 08:00 start on that calendar).

FS and SS relationships (with negative lags) agree on every date. With FF and SF the two
engines differ on some dates, and the test below asserts that each difference is one of
MPXJ's, checked on the wall clock (15-minute slots, tests/test_schedule_calendars_mixed.py):

- an early date differs only at or after (downstream of) an activity whose MPXJ early dates
  break a relationship (an FF/SF successor finishing before the date it depends on, e.g.
  at 16:00 on the day before its bound, which falls on its calendar's holiday) or its
  duration (an SF successor whose early start to finish is not its duration on its own
  calendar: MPXJ takes the duration off on the predecessor's calendar);
- a late date differs only where the project finish differs (MPXJ's last activity finishing
  before its FF/SF bound, as above), where MPXJ's late dates break an SF relationship
  downstream, or where MPXJ puts a later activity's late date at the end of the previous
  working period (the same working instant on that calendar, an earlier wall-clock time
  that a predecessor on another calendar then inherits).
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


def _slot_dates(x, project):
    """MPXJ's and our ES/EF/LS/LF of every activity as 15-minute slot instants, the slot
    calendars, and the network."""
    import networkx as nx
    from test_schedule_calendars_mixed import K0, Slots

    slot = lambda d: round((d - START).total_seconds() / 900) + K0  # noqa: E731
    ours = cpm(x).by_id()
    sl = {name: Slots(c) for name, c in x.calendars.items()}
    cal = {k: sl[a.calendar] for k, a in x.activities.items()}
    names = (("es", "EarlyStart"), ("ef", "EarlyFinish"), ("ls", "LateStart"), ("lf", "LateFinish"))
    theirs = {
        str(t.getActivityID()): {n: slot(_py_dt(getattr(t, f"get{m}")())) for n, m in names}
        for t in project.getTasks()
        if not t.getSummary()
    }
    mine = {k: {n: slot(dt.datetime.fromisoformat(getattr(a, f"{n}_date"))) for n, _ in names}
            for k, a in ours.items()}  # fmt: skip
    g = nx.DiGraph()
    g.add_nodes_from(x.activities)
    g.add_edges_from((r.pred, k) for k, a in x.activities.items() for r in a.preds)
    return theirs, mine, cal, g


def _broken(x, d, cal, early: bool) -> dict[str, bool]:
    """Activities whose dates ``d`` (early or late) break their duration or a relationship
    (marked on the successor for early dates, on the predecessor for late ones)."""
    s_, f_ = ("es", "ef") if early else ("ls", "lf")
    out = {k: False for k in x.activities}
    for k, a in x.activities.items():
        c = cal[k]
        out[k] |= bool(c.count[d[k][f_]] - c.count[d[k][s_]] != round(a.work_h * 4))
        for r in a.preds:
            t = cal[r.pred].shift(d[r.pred][f_ if r.type[0] == "F" else s_], round(r.lag_h * 4))
            if d[k][s_ if r.type[1] == "S" else f_] < t:
                out[k if early else r.pred] = True
    return out


def _earlier_same_instant(theirs, mine, cal, u) -> bool:
    """MPXJ's late date of ``u`` is ours at the end of the previous working period."""
    c = cal[u]
    return any(
        theirs[u][m] < mine[u][m] and c.count[theirs[u][m]] == c.count[mine[u][m]]
        for m in ("ls", "lf")
    )


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize("types", [("FS", "SS", "FF"), ("FS", "SS", "FF", "SF")])
def test_ff_sf_differences_from_mpxj_are_mpxj_breaking_a_relationship(tmp_path, seed, types):
    start_jvm()
    import networkx as nx
    from java.time import LocalDateTime  # type: ignore[import-not-found]
    from org.mpxj.cpm import PrimaveraScheduler  # type: ignore[import-not-found]

    path = tmp_path / f"rand{seed}.xer"
    save_schedule(path, _network(seed, types, negative=False))
    x = load_schedule(path)
    project = read_project(path)
    PrimaveraScheduler().schedule(project, LocalDateTime.of(2027, 1, 4, 8, 0))
    theirs, mine, cal, g = _slot_dates(x, project)
    assert not any(_broken(x, mine, cal, True).values())  # ours keep every relationship
    assert not any(_broken(x, mine, cal, False).values())
    early_bad = _broken(x, theirs, cal, True)
    late_bad = _broken(x, theirs, cal, False)
    finish_differs = max(v["ef"] for v in mine.values()) != max(v["ef"] for v in theirs.values())
    unexplained = []
    for k in x.activities:
        c = cal[k]
        for n in ("es", "ef", "ls", "lf"):
            a, b = mine[k][n], theirs[k][n]
            if a == b or c.count[a] == c.count[b]:
                continue  # equal, or the same working instant of its calendar
            if n in ("es", "ef"):
                ok = any(early_bad[u] for u in nx.ancestors(g, k) | {k})
            else:
                down = nx.descendants(g, k) | {k}
                ok = (
                    (finish_differs and any(early_bad.values()))
                    or any(late_bad[u] for u in down)
                    or any(_earlier_same_instant(theirs, mine, cal, u) for u in down)
                )
            if not ok:
                unexplained.append((k, n))
    assert not unexplained, unexplained


@pytest.mark.parametrize("seed", range(8))
def test_fs_ss_with_negative_lags_match_mpxj_primavera_scheduler(tmp_path, seed):
    bad, n = _compare(tmp_path, seed, ("FS", "SS"), negative=True)
    assert n == 100 and not bad, bad
