"""The schedule model: activities, relationships, calendars and the project start.

A :class:`Schedule` is what every reader returns and every writer takes. Durations are in
hours (working hours on the activity's calendar); lags are in hours on the predecessor's
calendar, as P6 computes them by default.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import re
from typing import Any

from flexdrake.errors import ScheduleError
from flexdrake.schedule.graph import topological_order

RELATION_TYPES = ("FS", "SS", "FF", "SF")

#: The largest duration, remaining duration, lag or constraint a schedule may hold, hours
#: (|value|): 10^5 h is 11.4 years of continuous time, 48 years of a 5x8 calendar. Beyond
#: it a value is a typo (or a unit mistake), and its dates would leave the calendars' reach.
MAX_HOURS = 1.0e5


@dataclasses.dataclass
class Relation:
    """``pred`` -> this activity, of ``type`` (FS, SS, FF or SF) with ``lag_h`` hours."""

    pred: str
    type: str = "FS"
    lag_h: float = 0.0

    def text(self) -> str:
        """The CSV form, e.g. ``A20SS+2``."""
        t = "" if self.type == "FS" else self.type
        lag = "" if self.lag_h == 0 else f"{self.lag_h:+g}"
        return f"{self.pred}{t}{lag}"


@dataclasses.dataclass
class Activity:
    """One activity. ``duration_h`` is the planned (original) duration in working hours;
    ``remaining_h`` is the remaining duration of an activity in progress (None: not started,
    the whole duration remains); ``done`` marks a completed activity."""

    id: str
    name: str = ""
    duration_h: float = 0.0
    preds: list[Relation] = dataclasses.field(default_factory=list)
    activity: str = ""  # path of a flexdrake activity YAML (a robot activity)
    calendar: str = ""  # calendar name; "" = the schedule's default
    snet_h: float | None = None  # start no earlier than, hours from the project start
    remaining_h: float | None = None
    done: bool = False
    milestone: str = ""  # "start" or "finish" (P6's TT_Mile / TT_FinMile); "" = not known
    line: int = 0  # where it was read (CSV line), for messages

    @property
    def robot(self) -> bool:
        return bool(self.activity)

    @property
    def work_h(self) -> float:
        """The duration the CPM schedules: remaining work for an activity in progress."""
        if self.done:
            return 0.0
        return self.duration_h if self.remaining_h is None else self.remaining_h


@dataclasses.dataclass
class Schedule:
    """Activities in file order, their calendars, and the project start (a naive local
    datetime). ``fmt`` is ``csv``, ``xer`` or ``mspdi``; ``source`` keeps what a writer needs
    to round-trip the file (the original text, the MPXJ project)."""

    activities: dict[str, Activity]
    calendars: dict[str, Any] = dataclasses.field(default_factory=dict)
    default_calendar: str = ""
    start: dt.datetime | None = None
    data_date: dt.datetime | None = None
    path: str = ""
    fmt: str = "csv"
    source: Any = None

    def copy(self) -> Schedule:
        acts = {k: dataclasses.replace(a, preds=list(a.preds)) for k, a in self.activities.items()}
        return dataclasses.replace(self, activities=acts)

    def __len__(self) -> int:
        return len(self.activities)


_REL = re.compile(
    r"^\s*(?P<id>[^\s;]+?)(?P<type>FS|SS|FF|SF)?\s*(?P<lag>[+-]\s*[0-9.]+(?:[eE][+-]?[0-9]+)?)?"
    r"\s*(?:h)?\s*$"
)
#: A trailing lag: +-NUMBER, optionally followed by h.
_LAG = re.compile(r"(?P<lag>[+-]\s*(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?)\s*(?:h)?\s*$")


def _expected(text: str, where: str) -> ScheduleError:
    return ScheduleError(
        f"{where}: predecessor {text.strip()!r}: expected ID[FS|SS|FF|SF][+-LAG] (e.g. A20SS+2)"
    )


def _lag_hours(text: str, lag: str | None, where: str) -> float:
    try:
        lag_h = float(lag.replace(" ", "")) if lag else 0.0
    except ValueError:
        raise ScheduleError(f"{where}: predecessor {text.strip()!r}: lag is not a number") from None
    if lag_h != lag_h or abs(lag_h) == float("inf"):
        raise ScheduleError(f"{where}: predecessor {text.strip()!r}: lag must be finite")
    return lag_h


def _readings(text: str, ids) -> list[tuple[str, str, str | None]]:
    """Every way to read ``text`` as (an id in ``ids``, a type, a lag text or None), best
    first: the whole text as an id; then an id, no type, a lag; then an id, a type (the
    suffix FS/SS/FF/SF) and an optional lag."""
    t = text.strip()
    out: list[tuple[str, str, str | None]] = []
    if t in ids:
        out.append((t, "FS", None))
    m = _LAG.search(t)
    heads = [(t, None)]
    if m and m.start() > 0:
        heads.append((t[: m.start()].rstrip(), m.group("lag")))
    for head, lag in heads:
        if lag is not None and head in ids:
            out.append((head, "FS", lag))
        if len(head) > 2 and head[-2:] in RELATION_TYPES and head[:-2] in ids:
            out.append((head[:-2], head[-2:], lag))
    return out


def parse_relation(text: str, *, where: str, ids=None) -> Relation:
    """``ID[TYPE][±LAG h]`` -> :class:`Relation`; a bad one raises :class:`ScheduleError`
    naming ``where``.

    ids : the schedule's activity ids (a set). With them, an id that ends in FS/SS/FF/SF
        or holds a ``-`` is read as itself: the whole text, when it is an id, is that
        activity (``AFS`` is activity AFS when it exists, not A + FS); else the readings that
        name an existing id are taken, and when two remain (``AFS+2`` with both A and AFS)
        the text is ambiguous, an error that says how to write each (``AFSFS+2``, ``A+2``).
        Without ids, the id is the shortest prefix (the syntax alone)."""
    if ids is not None:
        found = _readings(text, ids)
        if len(found) > 1 and found[0][2] is not None:
            # no whole-text id: an id with a lag against an id with a type suffix
            (a, _, lag), (b, typ, _) = found[0], found[1]
            other = f", {b}{lag} for the second" if typ == "FS" else ""
            raise ScheduleError(
                f"{where}: predecessor {text.strip()!r} is ambiguous: activity {a!r} with a lag "
                f"of {lag} h, or activity {b!r} with {typ} and that lag; write {a}FS{lag} for "
                f"the first{other}, or rename one of them"
            )
        if found:
            rid, typ, lag = found[0]
            return Relation(rid, typ, _lag_hours(text, lag, where))
    m = _REL.match(text)
    if not m or not m.group("id"):
        raise _expected(text, where)
    rid, typ, lag = m.group("id"), m.group("type") or "FS", m.group("lag")
    if re.search(r"[+-]", rid):
        raise ScheduleError(
            f"{where}: predecessor {text.strip()!r}: bad type or lag "
            "(expected ID[FS|SS|FF|SF][+-LAG hours])"
        )
    lag_h = _lag_hours(text, lag, where)
    if ids is not None:
        t = text.strip()
        lm = _LAG.search(t)
        head = t[: lm.start()].rstrip() if lm and lm.start() > 0 else t
        nor = ""
        if len(head) > 2 and head[-2:] in RELATION_TYPES:
            nor = f" (nor is there an activity {head[:-2]!r} for {head[:-2]} + {head[-2:]})"
        raise ScheduleError(f"{where}: unknown predecessor {head!r}{nor}")
    return Relation(rid, typ, lag_h)


def parse_relations(text: str, *, where: str, ids=None) -> list[Relation]:
    """The ``;``-separated predecessors of ``text`` (see :func:`parse_relation`)."""
    return [parse_relation(p, where=where, ids=ids) for p in (text or "").split(";") if p.strip()]


def check_schedule(s: Schedule) -> list[str]:
    """Every predecessor defined, relation types known, durations >= 0, no cycle (named in
    order). Raises :class:`ScheduleError`; returns the ids in a topological order."""

    for a in s.activities.values():
        where = _where(s, a)
        for name, v in (("duration_h", a.duration_h), ("remaining_h", a.remaining_h)):
            if v is not None and not (v >= 0 and v != float("inf")):
                raise ScheduleError(f"{where}: {name} = {v}: expected a finite number >= 0")
            if v is not None and v > MAX_HOURS:
                raise ScheduleError(
                    f"{where}: {name} = {v:g} h: expected at most {MAX_HOURS:g} h (11.4 years)"
                )
        if a.snet_h is not None and not abs(a.snet_h) <= MAX_HOURS:
            raise ScheduleError(
                f"{where}: constraint SNET:{a.snet_h:g}: expected at most {MAX_HOURS:g} h from "
                "the project start"
            )
        for r in a.preds:
            if not abs(r.lag_h) <= MAX_HOURS:
                raise ScheduleError(
                    f"{where}: predecessor {r.text()!r}: lag {r.lag_h:g} h: expected at most "
                    f"{MAX_HOURS:g} h either way"
                )
            if r.pred not in s.activities:
                raise ScheduleError(f"{where}: unknown predecessor {r.pred!r}")
            if r.type not in RELATION_TYPES:
                raise ScheduleError(f"{where}: relation type {r.type!r}: expected FS, SS, FF, SF")
    return topological_order(s)


def _where(s: Schedule, a: Activity) -> str:
    loc = s.path or "<schedule>"
    if a.line:
        loc += f":{a.line}"
    return f"{loc}: activity {a.id!r}"
