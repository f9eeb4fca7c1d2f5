"""Primavera P6 XER: read with MPXJ; write either by patching the original file (same
format: only the updated activities' duration fields change, byte for byte elsewhere) or,
for a schedule from another format, with MPXJ's XER writer."""

from __future__ import annotations

import os
from pathlib import Path

from flexdrake.schedule.model import Schedule, ScheduleError


def read_xer(path: str | os.PathLike) -> Schedule:
    from flexdrake.schedule.mpxj_bridge import read_project, schedule_from_project

    path = Path(path)
    raw = path.read_bytes()
    if not raw.startswith(b"ERMHDR"):
        raise ScheduleError(f"{path}: not an XER file (expected it to start with ERMHDR)")
    check_structure(raw, path)
    s = schedule_from_project(read_project(path), str(path), "xer")
    s.source = {
        "raw": raw,
        "original": {k: (a.duration_h, a.remaining_h) for k, a in s.activities.items()},
    }
    return s


def check_structure(raw: bytes, path) -> None:
    """Raise :class:`ScheduleError` naming the line when the XER text ``raw`` is not whole:
    no ``%E`` end marker (a truncated file: MPXJ would read the tables before the cut as the
    whole schedule), a ``%R`` row before its table's ``%F`` line, or a row whose field count
    is not its ``%F`` line's (a row cut short, or one with a stray tab)."""
    text = raw.decode("latin-1")
    lines = text.split("\r\n" if "\r\n" in text else "\n")
    last = len(lines)
    while last > 0 and not lines[last - 1].strip():
        last -= 1
    if last == 0 or lines[last - 1].strip() != "%E":
        raise ScheduleError(
            f"{path}:{last}: no %E end marker after the last line (the file is truncated; "
            "expected the last line to be %E)"
        )
    table, fields, fline = None, None, 0
    for k, line in enumerate(lines[: last - 1], start=1):
        if line.startswith("%T\t"):
            table, fields = line[3:].strip(), None
        elif line.startswith("%F\t"):
            fields, fline = line[3:].split("\t"), k
        elif line.startswith("%R\t"):
            if fields is None:
                raise ScheduleError(
                    f"{path}:{k}: a %R row of table {table!r} before its %F (field names) line"
                )
            n = len(line[3:].split("\t"))
            if n != len(fields):
                raise ScheduleError(
                    f"{path}:{k}: a row of table {table!r} with {n} fields, expected "
                    f"{len(fields)} (the %F line {fline}); the row is cut short or holds a "
                    "stray tab"
                )
        elif line.startswith("%E"):
            raise ScheduleError(f"{path}:{k}: %E (the end marker) before the end of the file")
        elif k > 1:
            raise ScheduleError(
                f"{path}:{k}: {line[:20]!r}: expected a %T, %F or %R line (a row cut short, "
                "or a line that is not XER)"
            )


def xer_bytes(schedule: Schedule) -> bytes:
    """The XER text of ``schedule``: the original with only changed durations rewritten
    when it came from an XER, else MPXJ's export."""
    src = schedule.source if schedule.fmt == "xer" else None
    if not src:
        from flexdrake.schedule.mpxj_bridge import project_from_schedule, write_project

        return write_project(project_from_schedule(schedule), "", "xer")
    text = src["raw"].decode("latin-1")  # lossless for any byte; only ASCII is rewritten
    nl = "\r\n" if "\r\n" in text else "\n"
    lines = text.split(nl)
    table, fields = None, []
    from flexdrake.schedule.csvio import format_hours

    for k, line in enumerate(lines):
        if line.startswith("%T\t"):
            table = line[3:].strip()
        elif line.startswith("%F\t"):
            fields = line[3:].split("\t")
        elif line.startswith("%R\t") and table == "TASK":
            vals = line[3:].split("\t")
            col = {f: i for i, f in enumerate(fields)}
            code = vals[col["task_code"]] if "task_code" in col else None
            a = schedule.activities.get(code)
            if a is None or src["original"].get(code) == (a.duration_h, a.remaining_h):
                continue
            for f, v in (("target_drtn_hr_cnt", a.duration_h), ("remain_drtn_hr_cnt", a.work_h)):
                if f in col and col[f] < len(vals):
                    vals[col[f]] = format_hours(v)
            lines[k] = "%R\t" + "\t".join(vals)
    return nl.join(lines).encode("latin-1")


def write_xer(path: str | os.PathLike, schedule: Schedule) -> Path:
    from flexdrake.config import write_atomic

    return write_atomic(path, xer_bytes(schedule))
