"""Working-time calendars: which hours of which days are worked, with exceptions.

Times are hours from the project start (a naive local datetime), on a continuous clock;
``work(t)`` is the working hours from the project start up to ``t`` on this calendar.
The continuous calendar (every hour works) is the identity and the default.

>>> import datetime as dt
>>> c = parse_calendar("5x8", start=dt.datetime(2027, 1, 1, 8))   # a Friday
>>> c.date(c.at_finish(16.0)).isoformat()    # 16 working hours: Friday and Monday
'2027-01-04T16:00:00'
"""

from __future__ import annotations

import bisect
import dataclasses
import datetime as dt
import re

from flexdrake.errors import InputError

Interval = tuple[float, float]  # (start, end) hours of a day, 0 <= start < end <= 24


@dataclasses.dataclass
class Calendar:
    """``week[d]``: the working intervals of weekday d (0 = Monday), hours of the day;
    ``exceptions``: date -> intervals for that date ([] = a holiday). ``continuous``: every
    hour works (the identity; ``week`` and ``exceptions`` ignored)."""

    name: str = "continuous"
    week: list[list[Interval]] = dataclasses.field(default_factory=lambda: [[] for _ in range(7)])
    exceptions: dict[dt.date, list[Interval]] = dataclasses.field(default_factory=dict)
    continuous: bool = False
    start: dt.datetime = dt.datetime(2000, 1, 3)
    hours_per_day: float = 24.0

    def __post_init__(self):
        if not self.continuous and not any(self.week) and not any(self.exceptions.values()):
            raise InputError(f"calendar {self.name!r}: no working time in any week")
        self._lo = self._hi = 0
        self._t0: list[float] = []
        self._c0: list[float] = []
        self._ln: list[float] = []
        if not self.continuous:
            self._build(-400, 3700)

    # --- the working-time table -------------------------------------------------------------
    def _build(self, lo_day: int, hi_day: int) -> None:
        t0, ln = [], []
        day0 = self.start.date()
        off = (dt.datetime.combine(day0, dt.time()) - self.start).total_seconds() / 3600.0
        for k in range(lo_day, hi_day):
            d = day0 + dt.timedelta(days=k)
            ivs = self.exceptions.get(d)
            if ivs is None:
                ivs = self.week[d.weekday()]
            for s, e in ivs:
                t0.append(off + 24.0 * k + s)
                ln.append(e - s)
        if not t0:
            raise InputError(f"calendar {self.name!r}: no working time near the project start")
        c0, acc = [], 0.0
        for x in ln:
            c0.append(acc)
            acc += x
        i = bisect.bisect_right(t0, 0.0) - 1
        w0 = 0.0 if i < 0 else c0[i] + min(0.0 - t0[i], ln[i])
        self._t0, self._ln, self._c0 = t0, ln, [c - w0 for c in c0]
        self._lo, self._hi = lo_day, hi_day
        self._tmin, self._tmax = t0[0], t0[-1] + ln[-1]

    def _grow(self) -> None:
        span = self._hi - self._lo
        self._build(self._lo - span, self._hi + span)

    # --- conversions --------------------------------------------------------------------------
    def work(self, t: float) -> float:
        """Working hours from the project start to ``t`` (negative before it)."""
        if self.continuous:
            return t
        while not (self._tmin <= t <= self._tmax) and self._hi - self._lo < _MAX_SPAN_DAYS:
            self._grow()
        if not (self._tmin <= t <= self._tmax):
            raise self._beyond(f"time {t:g} h")
        i = bisect.bisect_right(self._t0, t) - 1
        if i < 0:
            return self._c0[0]
        return self._c0[i] + min(t - self._t0[i], self._ln[i])

    def _find(self, w: float, side: str) -> float:
        while not (self._c0[0] < w < self._c0[-1]) and self._hi - self._lo < _MAX_SPAN_DAYS:
            self._grow()
        if not (self._c0[0] <= w <= self._c0[-1] + self._ln[-1]):
            raise self._beyond(f"{w:g} working hours")
        f = bisect.bisect_right if side == "start" else bisect.bisect_left
        i = max(f(self._c0, w) - 1, 0)
        return self._t0[i] + (w - self._c0[i])

    def at_start(self, w: float) -> float:
        """The earliest working time at which ``w`` working hours have passed (a start:
        on a boundary, the start of the next working period)."""
        return w if self.continuous else self._find(w, "start")

    def at_finish(self, w: float) -> float:
        """The earliest time at which ``w`` working hours have passed (a finish: on a
        boundary, the end of the working period before it)."""
        return w if self.continuous else self._find(w, "finish")

    def next_start(self, t: float) -> float:
        return self.at_start(self.work(t))

    def prev_finish(self, t: float) -> float:
        return self.at_finish(self.work(t))

    def date(self, t: float) -> dt.datetime:
        """The local datetime of time ``t`` (hours from the project start), to the second.
        Raises InputError when it is not a date (beyond the years 1-9999, or not finite)."""
        try:
            return self.start + dt.timedelta(seconds=round(t * 3600.0))
        except (OverflowError, ValueError):
            raise InputError(
                f"{t:g} h from the project start {self.start:%Y-%m-%d} is beyond the calendar's "
                "years 1-9999 (are the durations and lags in hours?)"
            ) from None

    def _beyond(self, what: str) -> InputError:
        years = (self._hi - self._lo) / 2 / 365.25
        return InputError(
            f"calendar {self.name!r}: {what} from the project start is beyond its reach "
            f"(about {years:.0f} years either way; are the durations and lags in hours?)"
        )

    def to_hours(self, when: dt.datetime) -> float:
        return (when - self.start).total_seconds() / 3600.0

    def with_start(self, start: dt.datetime) -> Calendar:
        return dataclasses.replace(self, start=start)


#: The widest working-time table a calendar builds, days (about 550 years).
_MAX_SPAN_DAYS = 200000

_SPEC = re.compile(r"^\s*(\d)\s*x\s*(\d+(?:\.\d+)?)\s*$")


def continuous(start: dt.datetime | None = None) -> Calendar:
    return Calendar("continuous", continuous=True, start=start or dt.datetime(2000, 1, 3))


def parse_calendar(spec: str, *, start: dt.datetime, holidays=()) -> Calendar:
    """``continuous`` (also ``7x24``) or ``DxH``: D working days from Monday, H hours a day
    from 08:00 (or ending at midnight when 8 + H > 24), with ``holidays`` (dates) off."""
    text = (spec or "continuous").strip().lower()
    if text in ("continuous", "7x24", "24x7", ""):
        return continuous(start)
    m = _SPEC.match(text)
    if not m:
        raise InputError(f"calendar {spec!r}: expected 'continuous' or DAYSxHOURS such as 5x8")
    days, hours = int(m.group(1)), float(m.group(2))
    if not (1 <= days <= 7 and 0 < hours <= 24):
        raise InputError(f"calendar {spec!r}: expected 1-7 days and 0-24 hours a day")
    if days == 7 and hours == 24:
        return continuous(start)
    s = 8.0 if 8.0 + hours <= 24 else 24.0 - hours
    week = [[(s, s + hours)] if d < days else [] for d in range(7)]
    exc = {d: [] for d in holidays}
    return Calendar(text, week=week, exceptions=exc, start=start, hours_per_day=hours)
