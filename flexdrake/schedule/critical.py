"""The critical path method: forward and backward passes with FS/SS/FF/SF and lags.

Each activity runs on its calendar; a lag counts on the predecessor's calendar (P6's
default); floats are working hours on the activity's own calendar. With one calendar for
all (the continuous default, or ``--calendar 5x8``) the passes run directly on its working
hours, which is exact and fast. Activities start no earlier than the data date (the project
start for a plain CSV); completed ones take no time and sit at the data date (their
predecessors' lags do not move them); those in progress count their remaining duration.
Free float is the least slack to a successor's early dates (to the project finish for an
activity with no successor left to do, as in P6); a completed successor sets no limit,
and total float does not cap it (as in P6).

Forward pass (E = early, d = duration, L = lag)::

    FS: ES_j >= EF_i + L    SS: ES_j >= ES_i + L    FF: EF_j >= EF_i + L    SF: EF_j >= ES_i + L

and the backward pass mirrors it from the project finish (the latest early finish).

With a calendar per activity (XER, MSPDI) the passes run on the wall clock (hours from the
project start) and every relationship holds there (:func:`_passes_mixed`): the lag is
walked on the predecessor's calendar; a start bound (FS, SS) moves to the successor's next
working instant; a finish bound (FF, SF) stays where the successor's calendar works or a
working period ends, else moves to the start of its next working period (the successor
never finishes before what it depends on, even where its calendar is off when the
predecessor's works), and the start is that finish less the duration on the activity's own
calendar. The backward pass mirrors it; a milestone sits at or before its late bounds.
"""

from __future__ import annotations

import dataclasses
import datetime as dt

from flexdrake.results import Result, Status
from flexdrake.schedule.calendars import Calendar, continuous, parse_calendar
from flexdrake.schedule.model import Schedule, check_schedule

TOL_H = 1e-6


@dataclasses.dataclass
class ActivityDates:
    """Hours from the project start (working hours of the project calendar), floats in
    working hours of the activity's calendar; dates as ISO 8601 local times (with a
    calendar)."""

    id: str
    es_h: float
    ef_h: float
    ls_h: float
    lf_h: float
    total_float_h: float
    free_float_h: float
    critical: bool
    duration_h: float = 0.0
    name: str = ""
    robot: bool = False
    es_date: str | None = None
    ef_date: str | None = None
    ls_date: str | None = None
    lf_date: str | None = None

    def to_dict(self) -> dict:
        out = {
            k: getattr(self, k)
            for k in ("id", "es_h", "ef_h", "ls_h", "lf_h", "total_float_h", "free_float_h")
        }
        out["critical"] = self.critical
        out.update(duration_h=self.duration_h, name=self.name, robot=self.robot)
        if self.es_date is not None:
            out.update(
                es_date=self.es_date,
                ef_date=self.ef_date,
                ls_date=self.ls_date,
                lf_date=self.lf_date,
            )
        return out


@dataclasses.dataclass
class CpmResult(Result):
    status: Status
    reason: str
    project_finish_h: float
    critical_path: list[str]
    activities: list[ActivityDates]
    calendar: str = "continuous"
    project_start: str | None = None
    project_finish_date: str | None = None
    data_date_h: float = 0.0

    def by_id(self) -> dict[str, ActivityDates]:
        return {a.id: a for a in self.activities}


def resolve_calendars(schedule: Schedule, calendar=None) -> tuple[list[Calendar], Calendar]:
    """(the calendar of each activity in file order, the project calendar). ``calendar``
    (a :class:`Calendar` or a spec such as ``5x8``) overrides every activity's."""
    start = schedule.start or dt.datetime.combine(dt.date.today(), dt.time(8))
    if calendar is not None:
        cal = calendar if isinstance(calendar, Calendar) else parse_calendar(calendar, start=start)
        return [cal] * len(schedule), cal
    cals: dict[str, Calendar] = {}
    for name, c in schedule.calendars.items():
        cals[name] = c
    default = cals.get(schedule.default_calendar) or continuous(start)
    out = []
    for a in schedule.activities.values():
        if a.calendar and a.calendar not in cals:
            cals[a.calendar] = parse_calendar(a.calendar, start=start)
        out.append(cals[a.calendar] if a.calendar else default)
    return out, default


def cpm(schedule: Schedule, calendar=None, *, check: bool = True) -> CpmResult:
    """Early/late dates, total and free float and the critical path of ``schedule``.

    calendar : None (each activity's own; continuous when none), a spec such as ``"5x8"``
        or a :class:`Calendar`, for every activity.
    """
    from flexdrake.schedule.graph import topological_order

    order_ids = check_schedule(schedule) if check else topological_order(schedule)
    acts = list(schedule.activities.values())
    index = {a.id: i for i, a in enumerate(acts)}
    cals, pcal = resolve_calendars(schedule, calendar)
    single = all(c is cals[0] for c in cals)
    ident = continuous(pcal.start)
    ecal = [ident] * len(acts) if single else cals  # the calendars the passes run on
    axis = cals[0] if single else ident  # converts pass times to hours / dates
    order = [index[k] for k in order_ids]
    dd = 0.0
    if schedule.data_date is not None and schedule.start is not None:
        dd = (schedule.data_date - schedule.start).total_seconds() / 3600.0
        dd = axis.work(dd) if single else dd
    n = len(acts)
    dur = [a.work_h for a in acts]
    done = [a.done for a in acts]
    snet = [
        None if a.snet_h is None else (axis.work(a.snet_h) if single else a.snet_h) for a in acts
    ]
    preds = [[(index[r.pred], r.type, r.lag_h) for r in a.preds] for a in acts]
    succs: list[list[tuple[int, str, float]]] = [[] for _ in range(n)]
    for j in range(n):
        for i, typ, lag in preds[j]:
            succs[i].append((j, typ, lag))
    es, ef, ls, lf = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    free = [0.0] * n
    mile = [a.milestone for a in acts]
    # P6's form of a date where one working instant has two (16:00 = the next 08:00):
    ef_start = [False] * n  # an early finish at a start bound (SF) shows as that start
    at_dd = [False] * n  # a start milestone that only the data date places sits at it
    if single:
        _passes_single(order, dur, preds, succs, dd, snet, es, ef, ls, lf, free, done, ef_start)
    else:
        _passes_mixed(order, dur, preds, succs, dd, snet, ecal, es, ef, ls, lf, free, done, mile)
    for j in range(n):
        at_dd[j] = mile[j] == "start" and not done[j] and _data_date_only(j, preds, snet, dd, es)
    finish = max(ef) if n else 0.0
    rows = []
    for i, a in enumerate(acts):
        ci = ecal[i]
        tf = (lf[i] - ef[i]) if single else ci.work(lf[i]) - ci.work(ef[i])
        h = (lambda t: t) if single else pcal.work
        row = ActivityDates(
            a.id,
            _r(h(es[i])),
            _r(h(ef[i])),
            _r(h(ls[i])),
            _r(h(lf[i])),
            _r(tf),
            _r(free[i]),
            tf <= TOL_H and not a.done,  # a completed activity is not critical (P6)
            duration_h=dur[i],
            name=a.name,
            robot=a.robot,
        )
        if not cals[i].continuous or schedule.start is not None:
            c = cals[i]
            if single:
                fin = dur[i] > 0 or mile[i] == "finish"  # finish form (a period's end)
                e = c.at_start if ef_start[i] or not fin else c.at_finish  # the early finish
                late = c.at_finish if fin else c.at_start
                row.es_date = _iso(c, c.at_start(es[i]) if dur[i] else e(es[i]))
                row.ef_date = _iso(c, e(ef[i]))
                row.ls_date = _iso(c, c.at_start(ls[i]) if dur[i] else late(ls[i]))
                row.lf_date = _iso(c, late(lf[i]))
            else:
                row.es_date, row.ef_date = _iso(c, es[i]), _iso(c, ef[i])
                row.ls_date, row.lf_date = _iso(c, ls[i]), _iso(c, lf[i])
            if at_dd[i] and schedule.data_date is not None:  # P6: at the data date itself
                row.es_date = row.ef_date = schedule.data_date.isoformat()
        rows.append(row)
    crit = [a.id for a in sorted((r for r in rows if r.critical), key=lambda r: (r.es_h, r.ef_h))]
    pf_h = _r(finish if single else pcal.work(finish))
    dated = any(r.es_date for r in rows)
    return CpmResult(
        Status.OK,
        "",
        pf_h,
        crit,
        rows,
        calendar=pcal.name if single else "per activity",
        project_start=_iso(pcal, 0.0) if dated else None,
        project_finish_date=(
            _iso(pcal, axis.at_finish(finish) if single else finish) if dated else None
        ),
        data_date_h=_r(dd if single else pcal.work(dd)),
    )


def _passes_single(
    order, dur, preds, succs, dd, snet, es, ef, ls, lf, free, done, ef_start=None
) -> None:
    """Both passes on one calendar's working hours (every time below is working hours).

    ``ef_start[j]`` is set where the early finish is a finish bound that falls on the start
    of a working period, as on the wall clock of :func:`_passes_mixed`: a predecessor's
    start (SF) or a start-form finish (FF) with no lag, or a negative lag (walked back to a
    period's start). P6 shows such a finish as that start (08:00, not the 16:00 before)."""
    ef_start = [False] * len(dur) if ef_start is None else ef_start
    for j in order:
        best = dd if snet[j] is None else max(dd, snet[j])
        bounds = [(best + dur[j], True, False)]  # (finish, in start form, a finish bound)
        for i, typ, lag in () if done[j] else preds[j]:
            ref = ef[i] if typ[0] == "F" else es[i]
            t = ref + lag - (dur[j] if typ[1] == "F" else 0.0)
            best = max(best, t)
            fb = typ[1] == "F"
            form = not fb or lag < 0 or (lag == 0 and (typ[0] == "S" or ef_start[i]))
            bounds.append((t + dur[j], form, fb))
        es[j], ef[j] = best, best + dur[j]
        # the latest of the driving bounds on the wall clock: a task's finish is in start form
        # only at a finish bound in start form; a milestone is at whichever bound drives it
        tied = [(form, fb) for b, form, fb in bounds if b >= ef[j] - TOL_H]
        ef_start[j] = any(form and (fb or not dur[j]) for form, fb in tied)
    finish = max(ef) if ef else 0.0
    for i in reversed(order):
        late = finish  # free float: to the project finish only when no successor is left
        early = float("inf") if any(not done[j] for j, _, _ in succs[i]) else finish
        for j, typ, lag in succs[i]:
            for k, (sj, fj) in enumerate(((ls[j], lf[j]), (es[j], ef[j]))):
                t = (sj if typ[1] == "S" else fj) - lag + (dur[i] if typ[0] == "S" else 0.0)
                if k == 0:
                    late = min(late, t)
                elif not done[j]:  # a completed successor cannot be delayed: no limit
                    early = min(early, t)
        lf[i], ls[i] = late, late - dur[i]
        free[i] = early - ef[i]


def _passes_mixed(
    order, dur, preds, succs, dd, snet, cal, es, ef, ls, lf, free, done, mile=None
) -> None:
    """Both passes with a calendar per activity, on the continuous clock (hours from the
    project start). A relationship's date is moved by its lag on the predecessor's calendar
    (:func:`_shift`), then bounds the successor's start (FS, SS) or finish (FF, SF). A start
    bound moves to the next working instant of the successor's calendar; a finish bound
    stays where it is when the successor's calendar works there (or a period ends there),
    else it moves to the start of the successor's next working period, so that the
    successor never finishes before the date it depends on, even where the two calendars
    do not work at the same times. The start is then the finish less the duration, on the
    activity's calendar. The backward pass mirrors this (a late start bound on the previous
    working instant).

    Milestones (``mile[j]``: "start", "finish" or "" when not known) take P6's form of
    their instant: a finish milestone driven by a finish bound sits at that bound (16:00, the
    end of a working period, where P6 puts it), a start milestone's late date at the start
    of the next working period (the same working instant on its calendar)."""
    mile = mile or [""] * len(dur)
    for j in order:
        cj, dj = cal[j], dur[j]
        start_b = cj.next_start(dd if snet[j] is None else max(dd, snet[j]))
        finish_b = None
        if done[j]:  # completed: its dates are behind the data date, nothing moves it
            es[j] = ef[j] = dd
            continue
        for i, typ, lag in preds[j]:
            t = _shift(cal[i], ef[i] if typ[0] == "F" else es[i], lag)
            if typ[1] == "S":
                start_b = max(start_b, cj.next_start(t))
            else:
                finish_b = t if finish_b is None else max(finish_b, t)
        if not dj:  # a milestone: one instant, in start form (as P6's) ...
            if finish_b is None:
                es[j] = ef[j] = start_b
            elif mile[j] == "finish":  # ... but a finish milestone at its finish bound
                es[j] = ef[j] = max(start_b, _finish_on(cj, finish_b))
            else:
                es[j] = ef[j] = max(start_b, cj.next_start(finish_b))
            continue
        s, f = start_b, None
        if finish_b is not None:
            f = _finish_on(cj, finish_b)
            s = max(s, cj.at_start(cj.work(f) - dj))
        es[j] = s
        ef[j] = cj.at_finish(cj.work(s) + dj)
        if f is not None and f > ef[j]:
            ef[j] = f  # the same working instant, after the bound (a finish at 08:00)
    finish = max(ef) if ef else 0.0
    for i in reversed(order):
        ci, di = cal[i], dur[i]
        late_f = ci.prev_finish(finish)
        late_s = None
        # free float, working hours of ci: to the successors' early dates (P6: a negative lag
        # can let an activity run past the project finish); to the project finish when no
        # successor is left to do
        live = any(not done[j] for j, _, _ in succs[i])
        slack = float("inf") if live else ci.work(late_f) - ci.work(ef[i])
        for j, typ, lag in succs[i]:
            b_late = _shift(ci, ls[j] if typ[1] == "S" else lf[j], -lag)
            b_early = _shift(ci, es[j] if typ[1] == "S" else ef[j], -lag)
            own = ef[i] if typ[0] == "F" else es[i]
            if not done[j]:  # a completed successor cannot be delayed: no limit
                slack = min(slack, ci.work(b_early) - ci.work(own))
            if typ[0] == "F":
                late_f = min(late_f, ci.prev_finish(b_late))
            else:
                late_s = b_late if late_s is None else min(late_s, b_late)
        free[i] = slack
        if not di:  # a milestone: one instant, at or before both bounds
            lf[i] = ls[i] = late_f if late_s is None else min(late_f, _start_on(ci, late_s))
            if mile[i] == "start":  # in start form: P6's date of the same working instant
                lf[i] = ls[i] = ci.next_start(lf[i])
            continue
        f, st = late_f, None
        if late_s is not None:
            st = _start_on(ci, late_s)
            f = min(f, ci.at_finish(ci.work(st) + di))
        lf[i] = f
        ls[i] = ci.at_start(ci.work(f) - di)
        if st is not None and st < ls[i]:
            ls[i] = st  # the same working instant, before the bound (a start at 16:00)


def _data_date_only(j, preds, snet, dd, es) -> bool:
    """Whether activity j's early start is the data date's and no relationship or constraint
    has placed it there (then P6 shows a start milestone at the data date itself)."""
    return not preds[j] and (snet[j] is None or snet[j] <= dd) and es[j] >= dd - TOL_H


def _finish_on(cal: Calendar, t: float) -> float:
    """The earliest instant >= ``t`` at which an activity on ``cal`` can finish: ``t``
    when ``cal`` works at ``t`` or a working period ends there, else the start of the next
    working period."""
    f = cal.at_finish(cal.work(t))  # the end of the working time before t (or t itself)
    return t if f >= t - TOL_H else cal.at_start(cal.work(t))


def _start_on(cal: Calendar, t: float) -> float:
    """The latest instant <= ``t`` at which an activity on ``cal`` can start: ``t`` when
    ``cal`` works at ``t`` or a working period starts there, else the end of the previous
    working period."""
    s = cal.at_start(cal.work(t))  # the start of the working time after t (or t itself)
    return t if s <= t + TOL_H else cal.at_finish(cal.work(t))


def _shift(cal: Calendar, t: float, lag: float, start: bool = False) -> float:
    """``t`` moved by ``lag`` working hours of ``cal``, walking: forward it stops at the
    first instant the hours are done (the end of a working period), backward at the last
    (the start of one), as MPXJ's P6 scheduler does. ``start`` is unused (kept for the
    callers' symmetry)."""
    if lag == 0:
        return t
    w = cal.work(t) + lag
    return cal.at_finish(w) if lag > 0 else cal.at_start(w)


def _r(x: float) -> float:
    return round(x, 6) + 0.0


def _iso(cal: Calendar, t: float) -> str:
    return cal.date(t).isoformat()
