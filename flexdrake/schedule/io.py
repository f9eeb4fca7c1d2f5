"""One entry point for reading and writing schedules, by file extension."""

from __future__ import annotations

import datetime as dt
import os
from pathlib import Path

from flexdrake.schedule.model import Schedule, ScheduleError

FORMATS = {".csv": "csv", ".xer": "xer", ".xml": "mspdi"}


def fmt_of(path: str | os.PathLike) -> str:
    ext = Path(path).suffix.lower()
    if ext not in FORMATS:
        raise ScheduleError(f"{path}: unknown schedule format {ext!r} (expected .csv, .xer, .xml)")
    return FORMATS[ext]


def load_schedule(path: str | os.PathLike, *, start: dt.datetime | None = None) -> Schedule:
    """Read a CSV, XER or MSPDI schedule, checked (unknown predecessors, cycles, durations).
    ``start`` sets the project start of a CSV (which has none)."""
    from flexdrake.schedule.model import check_schedule

    path = Path(path)
    if not path.is_file():
        raise ScheduleError(f"{path}: file not found (expected a .csv, .xer or .xml schedule)")
    fmt = fmt_of(path)
    if fmt == "csv":
        from flexdrake.schedule.csvio import read_csv

        s = read_csv(path)
        s.start = start
    elif fmt == "xer":
        from flexdrake.schedule.xer import read_xer

        s = read_xer(path)
    else:
        from flexdrake.schedule.mspdi import read_mspdi

        s = read_mspdi(path)
    if start is not None:
        s.start = start
    check_schedule(s)
    return s


def save_schedule(path: str | os.PathLike, schedule: Schedule) -> Path:
    """Write ``schedule`` in the format of ``path``'s extension, atomically. The same format
    as it was read in changes only the updated durations."""
    fmt = fmt_of(path)
    if fmt == "csv":
        from flexdrake.schedule.csvio import write_csv

        return write_csv(path, schedule)
    if fmt == "xer":
        from flexdrake.schedule.xer import write_xer

        return write_xer(path, schedule)
    from flexdrake.schedule.mspdi import write_mspdi

    return write_mspdi(path, schedule)
