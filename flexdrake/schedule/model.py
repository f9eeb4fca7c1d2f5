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

from flexdrake.errors import InputError

RELATION_TYPES = ("FS", "SS", "FF", "SF")


class ScheduleError(InputError):
    """A schedule file or value is invalid; the message names the file, line or activity."""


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


def parse_relation(text: str, *, where: str) -> Relation:
    """``ID[TYPE][±LAG h]`` -> :class:`Relation`; a bad one raises :class:`ScheduleError`
    naming ``where``."""
    m = _REL.match(text)
    if not m or not m.group("id"):
        raise ScheduleError(
            f"{where}: predecessor {text.strip()!r}: expected ID[FS|SS|FF|SF][+-LAG] (e.g. A20SS+2)"
        )
    rid, typ, lag = m.group("id"), m.group("type") or "FS", m.group("lag")
    if re.search(r"[+-]", rid):
        raise ScheduleError(
            f"{where}: predecessor {text.strip()!r}: bad type or lag "
            "(expected ID[FS|SS|FF|SF][+-LAG hours])"
        )
    try:
        lag_h = float(lag.replace(" ", "")) if lag else 0.0
    except ValueError:
        raise ScheduleError(f"{where}: predecessor {text.strip()!r}: lag is not a number") from None
    if lag_h != lag_h or abs(lag_h) == float("inf"):
        raise ScheduleError(f"{where}: predecessor {text.strip()!r}: lag must be finite")
    return Relation(rid, typ, lag_h)


def parse_relations(text: str, *, where: str) -> list[Relation]:
    return [parse_relation(p, where=where) for p in (text or "").split(";") if p.strip()]


def check_schedule(s: Schedule) -> list[str]:
    """Every predecessor defined, relation types known, durations >= 0, no cycle (named in
    order). Raises :class:`ScheduleError`; returns the ids in a topological order."""
    from flexdrake.schedule.graph import topological_order

    for a in s.activities.values():
        where = _where(s, a)
        for name, v in (("duration_h", a.duration_h), ("remaining_h", a.remaining_h)):
            if v is not None and not (v >= 0 and v != float("inf")):
                raise ScheduleError(f"{where}: {name} = {v}: expected a finite number >= 0")
        for r in a.preds:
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
