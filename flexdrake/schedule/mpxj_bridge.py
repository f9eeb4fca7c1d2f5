"""MPXJ (Java, through JPype) for P6 XER and MS Project MSPDI: the JVM starts lazily, once
per process, only when such a file is touched. MPXJ's jars ship in the ``mpxj`` wheel, so
this works offline.
"""

from __future__ import annotations

import datetime as dt
import os
import threading

from flexdrake.schedule.calendars import Calendar
from flexdrake.schedule.model import Activity, Relation, Schedule, ScheduleError

_LOCK = threading.Lock()
_TYPES = {
    "FINISH_START": "FS",
    "START_START": "SS",
    "FINISH_FINISH": "FF",
    "START_FINISH": "SF",
    "FS": "FS",
    "SS": "SS",
    "FF": "FF",
    "SF": "SF",
}
_DAYS = ("MONDAY", "TUESDAY", "WEDNESDAY", "THURSDAY", "FRIDAY", "SATURDAY", "SUNDAY")
HORIZON_DAYS = (-400, 3700)  # calendar days read around the project start (as Calendar builds)


def start_jvm() -> None:
    """Start the JVM with MPXJ on its class path (once; later calls return at once)."""
    with _LOCK:
        import jpype

        if jpype.isJVMStarted():
            return
        import mpxj  # noqa: F401  (adds MPXJ's jars to the class path)

        if not os.path.exists("/usr/bin/java") and not os.environ.get("JAVA_HOME"):
            raise ScheduleError(
                "XER/MSPDI need a Java runtime (apt-get install default-jre-headless)"
            )
        jpype.startJVM("-Xss4m", "-Dlog4j2.level=OFF", convertStrings=True)


def read_project(path: str | os.PathLike):
    """The MPXJ ProjectFile of ``path`` (any format MPXJ reads)."""
    start_jvm()
    import jpype
    from org.mpxj.reader import UniversalProjectReader  # type: ignore[import-not-found]

    try:
        project = UniversalProjectReader().read(str(path))
    except jpype.JException as exc:
        raise ScheduleError(f"{path}: MPXJ cannot read it ({exc.getMessage()})") from None
    if project is None:
        raise ScheduleError(f"{path}: not a schedule MPXJ recognises")
    return project


def _py_dt(x) -> dt.datetime | None:
    if x is None:
        return None
    return dt.datetime(
        x.getYear(), x.getMonthValue(), x.getDayOfMonth(), x.getHour(), x.getMinute()
    )


def _hours(duration, props) -> float:
    from org.mpxj import TimeUnit  # type: ignore[import-not-found]

    if duration is None:
        return 0.0
    return float(duration.convertUnits(TimeUnit.HOURS, props).getDuration())


def _ranges(hours) -> list[tuple[float, float]]:
    out = []
    for r in hours or []:
        s, e = r.getStart(), r.getEnd()
        sh = s.getHour() + s.getMinute() / 60.0
        eh = e.getHour() + e.getMinute() / 60.0
        if eh <= sh:
            eh += 24.0  # an end at midnight
        out.append((sh, eh))
    return out


def calendar_from_mpxj(cal, start: dt.datetime) -> Calendar:
    """A :class:`Calendar` with the effective working hours of an MPXJ ProjectCalendar:
    its week (through base calendars) and every day around ``start`` that differs from it
    (holidays, exceptions)."""
    from java.time import DayOfWeek, LocalDate  # type: ignore[import-not-found]

    week = [_ranges(cal.getHours(getattr(DayOfWeek, d))) for d in _DAYS]
    exc = {}
    d0 = start.date()
    j0 = LocalDate.of(d0.year, d0.month, d0.day)
    for k in range(*HORIZON_DAYS):
        day = d0 + dt.timedelta(days=k)
        r = _ranges(cal.getHours(j0.plusDays(k)))
        if r != week[day.weekday()]:
            exc[day] = r
    hpd = max((sum(e - s for s, e in w) for w in week), default=8.0) or 8.0
    return Calendar(
        str(cal.getName() or f"calendar {cal.getUniqueID()}"),
        week=week,
        exceptions=exc,
        start=start,
        hours_per_day=hpd,
    )


def schedule_from_project(project, path: str, fmt: str) -> Schedule:
    """A :class:`Schedule` of the MPXJ project's activities (summaries / WBS skipped). The
    id is P6's Activity ID (``task_code``) for XER and MS Project's ID for MSPDI."""
    props = project.getProjectProperties()
    start = _py_dt(props.getPlannedStart()) if fmt == "xer" else None
    start = start or _py_dt(props.getStartDate())
    if start is None:
        raise ScheduleError(f"{path}: no project start")
    data_date = _py_dt(props.getStatusDate())
    default = project.getDefaultCalendar()
    cals: dict[str, Calendar] = {}
    by_uid: dict[int, Calendar] = {}

    def cal_of(c) -> str:
        if c is None:
            c = default
        if c is None:
            return ""
        uid = int(c.getUniqueID())
        if uid not in by_uid:
            name = str(c.getName() or uid)
            if name in cals:
                name = f"{name} ({uid})"
            by_uid[uid] = cals[name] = calendar_from_mpxj(c, start)
        return next(k for k, v in cals.items() if v is by_uid[uid])

    acts: dict[str, Activity] = {}
    tid: dict[int, str] = {}
    tasks = [t for t in project.getTasks() if not t.getSummary() and t.getUniqueID() is not None]
    if fmt == "mspdi":
        tasks = [t for t in tasks if t.getName() is not None or t.getPredecessors()]
    for t in tasks:
        aid = str(t.getActivityID()) if fmt == "xer" and t.getActivityID() else str(t.getID())
        if aid in acts:
            raise ScheduleError(f"{path}: activity {aid!r}: id given twice")
        if fmt == "xer":
            planned = _hours(t.getPlannedDuration(), props)
        else:
            planned = _hours(t.getDuration(), props)
        rem = t.getRemainingDuration()
        a = Activity(aid, str(t.getName() or ""), planned, calendar=cal_of(t.getCalendar()))
        if t.getActualFinish() is not None:
            a.done, a.remaining_h = True, 0.0
        elif rem is not None and (t.getActualStart() is not None or fmt == "xer"):
            a.remaining_h = _hours(rem, props)
        kind = str(t.getActivityType() or "")
        a.milestone = {"START_MILESTONE": "start", "FINISH_MILESTONE": "finish"}.get(kind, "")
        ct, cd = t.getConstraintType(), _py_dt(t.getConstraintDate())
        if ct is not None and cd is not None and str(ct) == "START_NO_EARLIER_THAN":
            a.snet_h = (cd - start).total_seconds() / 3600.0
        acts[aid] = a
        tid[int(t.getUniqueID())] = aid
    for t in tasks:
        succ = acts[tid[int(t.getUniqueID())]]
        for r in t.getPredecessors():
            p = r.getPredecessorTask()
            if p is None or int(p.getUniqueID()) not in tid:
                raise ScheduleError(
                    f"{path}: activity {succ.id!r}: predecessor {p} is a summary or missing "
                    "(links to summaries are not supported)"
                )
            typ = _TYPES.get(str(r.getType()))
            if typ is None:
                raise ScheduleError(f"{path}: activity {succ.id!r}: relation type {r.getType()}")
            succ.preds.append(Relation(tid[int(p.getUniqueID())], typ, _hours(r.getLag(), props)))
    default_name = cal_of(default) if default is not None else ""
    if not acts:
        raise ScheduleError(f"{path}: no activities")
    return Schedule(acts, cals, default_name, start, data_date, path=str(path), fmt=fmt)


def project_from_schedule(s: Schedule, calendar: Calendar | None = None):
    """A new MPXJ ProjectFile for ``s``: its activities, relationships (type, lag),
    calendars (weeks and the exceptions near the start) and project start."""
    start_jvm()
    from java.time import DayOfWeek, LocalDate, LocalDateTime, LocalTime  # type: ignore
    from org.mpxj import (  # type: ignore[import-not-found]
        DayType,
        Duration,
        LocalTimeRange,
        ProjectFile,
        RelationType,
        TimeUnit,
    )
    from org.mpxj import Relation as JRelation

    from flexdrake.schedule.calendars import continuous

    pf = ProjectFile()
    start = s.start or dt.datetime.combine(dt.date.today(), dt.time(8))
    props = pf.getProjectProperties()
    jstart = LocalDateTime.of(start.year, start.month, start.day, start.hour, start.minute)
    props.setStartDate(jstart)
    props.setPlannedStart(jstart)
    props.setExportFlag(True)  # P6 marks the exported project; xerparser reads only those
    code = (os.path.splitext(os.path.basename(s.path or "schedule"))[0] or "FD")[:40]
    props.setProjectID(code)
    props.setCreationDate(jstart)
    d = s.data_date or start  # P6 always stores a data date (last_recalc_date)
    props.setStatusDate(LocalDateTime.of(d.year, d.month, d.day, d.hour, d.minute))
    made = {}

    def jcal(c: Calendar):
        if id(c) in made:
            return made[id(c)]
        jc = pf.addCalendar()
        jc.setName(c.name)
        for k, dname in enumerate(_DAYS):
            day = getattr(DayOfWeek, dname)
            ivs = [(0.0, 24.0)] if c.continuous else c.week[k]
            jc.setCalendarDayType(day, DayType.WORKING if ivs else DayType.NON_WORKING)
            hours = jc.addCalendarHours(day)
            for a, b in ivs:
                hours.add(LocalTimeRange(_lt(LocalTime, a), _lt(LocalTime, b)))
        for d, ivs in sorted(c.exceptions.items()):
            ex = jc.addCalendarException(LocalDate.of(d.year, d.month, d.day))
            for a, b in ivs:
                ex.add(LocalTimeRange(_lt(LocalTime, a), _lt(LocalTime, b)))
        made[id(c)] = jc
        return jc

    cals = dict(s.calendars)
    base = calendar or cals.get(s.default_calendar) or continuous(start)
    dflt = jcal(base)
    pf.setDefaultCalendar(dflt)
    props.setDefaultCalendar(dflt)
    tasks = {}
    from flexdrake.schedule.calendars import parse_calendar
    from flexdrake.schedule.critical import cpm

    dated = s.copy()
    dated.start = start
    dates = cpm(dated, calendar).by_id()  # P6 exports carry the scheduled dates

    def jdt(iso: str):
        d = dt.datetime.fromisoformat(iso)
        return LocalDateTime.of(d.year, d.month, d.day, d.hour, d.minute)

    finish = max((r.ef_date for r in dates.values()), default=None)
    if finish:
        props.setScheduledFinish(jdt(finish))
        props.setFinishDate(jdt(finish))
    wbs = pf.addTask()  # one WBS node: P6 (and xerparser) expect a PROJWBS table
    wbs.setName(code)
    wbs.setWBS(code)  # P6's project node carries the project's short name
    for a in s.activities.values():
        t = wbs.addTask()
        t.setName(a.name or a.id)
        t.setActivityID(a.id)
        h = Duration.getInstance(float(a.duration_h), TimeUnit.HOURS)
        t.setDuration(h)
        t.setPlannedDuration(h)
        t.setRemainingDuration(Duration.getInstance(float(a.work_h), TimeUnit.HOURS))
        if calendar is None and a.calendar:
            c = cals.get(a.calendar) or parse_calendar(a.calendar, start=start)
            cals.setdefault(a.calendar, c)
            t.setCalendar(jcal(c))
        else:
            t.setCalendar(dflt)
        if a.snet_h is not None:
            from org.mpxj import ConstraintType  # type: ignore[import-not-found]

            when = start + dt.timedelta(hours=a.snet_h)
            t.setConstraintType(ConstraintType.START_NO_EARLIER_THAN)
            t.setConstraintDate(
                LocalDateTime.of(when.year, when.month, when.day, when.hour, when.minute)
            )
        r = dates[a.id]
        t.setPlannedStart(jdt(r.es_date))
        t.setPlannedFinish(jdt(r.ef_date))
        for setter, iso in (
            ("Start", r.es_date),
            ("Finish", r.ef_date),
            ("EarlyStart", r.es_date),
            ("EarlyFinish", r.ef_date),
            ("LateStart", r.ls_date),
            ("LateFinish", r.lf_date),
            ("RemainingEarlyStart", r.es_date),
            ("RemainingEarlyFinish", r.ef_date),
            ("RemainingLateStart", r.ls_date),
            ("RemainingLateFinish", r.lf_date),
        ):
            getattr(t, f"set{setter}")(jdt(iso))
        t.setPhysicalPercentComplete(0.0 if not a.done else 100.0)
        t.setPercentageComplete(0.0 if not a.done else 100.0)
        t.setTotalSlack(Duration.getInstance(float(r.total_float_h), TimeUnit.HOURS))
        t.setFreeSlack(Duration.getInstance(float(r.free_float_h), TimeUnit.HOURS))
        tasks[a.id] = t
    rtype = {
        "FS": RelationType.FINISH_START,
        "SS": RelationType.START_START,
        "FF": RelationType.FINISH_FINISH,
        "SF": RelationType.START_FINISH,
    }
    for a in s.activities.values():
        for r in a.preds:
            b = JRelation.Builder().predecessorTask(tasks[r.pred]).successorTask(tasks[a.id])
            b = b.type(rtype[r.type]).lag(Duration.getInstance(float(r.lag_h), TimeUnit.HOURS))
            tasks[a.id].addPredecessor(b)
    return pf


def _lt(LocalTime, h: float):
    if h >= 24.0:
        return LocalTime.MIDNIGHT
    m = round(h * 60)
    return LocalTime.of(m // 60, m % 60)


def write_project(pf, path: str | os.PathLike, fmt: str) -> bytes:
    """The bytes MPXJ writes for ``pf`` in ``fmt`` (xer or mspdi)."""
    import tempfile

    from org.mpxj.writer import FileFormat, UniversalProjectWriter  # type: ignore

    ff = FileFormat.XER if fmt == "xer" else FileFormat.MSPDI
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out")
        UniversalProjectWriter(ff).write(pf, out)
        with open(out, "rb") as f:
            return f.read()
