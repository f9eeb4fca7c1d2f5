"""flexdrake's own schedule CSV: ``id,name,duration_h,predecessors`` and the optional columns
``activity`` (a flexdrake activity YAML), ``calendar``, ``constraint`` (``SNET:<hours>``) and
``remaining_h`` (the remaining duration of an activity in progress; 0 = complete).

``predecessors`` is a ``;``-separated list of ``ID[TYPE][±LAG]``: TYPE is FS (default), SS,
FF or SF, LAG is in hours and may be negative, e.g. ``A30;A20SS+2;A50FF-1``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path

from flexdrake.schedule.model import Activity, Schedule, ScheduleError, parse_relations

REQUIRED = ("id", "name", "duration_h", "predecessors")
OPTIONAL = ("activity", "calendar", "constraint", "remaining_h")


def read_csv(path: str | os.PathLike, *, text: str | None = None) -> Schedule:
    """Read a schedule CSV (``text`` instead of the file when given). Every problem raises
    :class:`ScheduleError` naming the file, line and activity."""
    path = Path(path)
    if text is None:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise ScheduleError(f"{path}: cannot read ({exc.strerror or exc})") from None
        try:
            text = data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ScheduleError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    if "\x00" in text:
        raise ScheduleError(f"{path}: holds NUL bytes (expected CSV text)")
    newline = "\r\n" if "\r\n" in text else "\n"
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise ScheduleError(f"{path}: not valid CSV ({exc})") from None
    # keep the physical line of each row for messages
    lines, reader = [], csv.reader(io.StringIO(text, newline=""))
    try:
        for _ in reader:
            lines.append(reader.line_num)
    except csv.Error as exc:  # pragma: no cover - same text parsed above
        raise ScheduleError(f"{path}: not valid CSV ({exc})") from None
    while rows and not any(c.strip() for c in rows[0]):
        rows.pop(0)
        lines.pop(0)
    if not rows:
        raise ScheduleError(f"{path}: empty (expected the header {','.join(REQUIRED)})")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise ScheduleError(
            f"{path}:{lines[0]}: missing column(s) {', '.join(missing)} "
            f"(expected the header {','.join(REQUIRED)}[,{','.join(OPTIONAL)}])"
        )
    dup = sorted({h for h in header if header.count(h) > 1 and h})
    if dup:
        raise ScheduleError(f"{path}:{lines[0]}: column(s) {', '.join(dup)} given twice")
    col = {h: k for k, h in enumerate(header)}
    acts: dict[str, Activity] = {}
    texts: dict[str, tuple[str, str]] = {}  # id -> (its predecessors' text, where)
    records = []
    for row, line in zip(rows[1:], lines[1:], strict=True):
        if not any(c.strip() for c in row):
            records.append(None)
            continue
        if len(row) > len(header):
            raise ScheduleError(f"{path}:{line}: {len(row)} fields, the header has {len(header)}")
        row = row + [""] * (len(header) - len(row))

        def get(name, row=row):
            return row[col[name]].strip() if name in col else ""

        aid = get("id")
        where = f"{path}:{line}: activity {aid!r}"
        if not aid:
            raise ScheduleError(f"{path}:{line}: empty id")
        if aid in acts:
            raise ScheduleError(f"{where}: id given twice (first on line {acts[aid].line})")
        a = Activity(
            aid,
            get("name"),
            _hours(get("duration_h"), "duration_h", where),
            [],
            activity=get("activity"),
            calendar=get("calendar"),
            line=line,
        )
        if get("remaining_h"):
            a.remaining_h = _hours(get("remaining_h"), "remaining_h", where)
            a.done = a.remaining_h == 0
        if get("constraint"):
            a.snet_h = _constraint(get("constraint"), where)
        acts[aid] = a
        texts[aid] = (get("predecessors"), where)
        records.append(aid)
    if not acts:
        raise ScheduleError(f"{path}: no activities after the header")
    ids = set(acts)
    for aid, (text, where) in texts.items():
        # read once every id is known: an id that ends in FS/SS/FF/SF is itself
        acts[aid].preds = parse_relations(text, where=where, ids=ids)
    for a in acts.values():
        for r in a.preds:
            if r.pred not in acts:
                raise ScheduleError(
                    f"{path}:{a.line}: activity {a.id!r}: unknown predecessor {r.pred!r}"
                )
            if r.pred == a.id:
                raise ScheduleError(f"{path}:{a.line}: activity {a.id!r}: its own predecessor")
    s = Schedule(acts, path=str(path), fmt="csv")
    s.source = {"header": rows[0], "rows": rows[1:], "ids": records, "newline": newline}
    return s


def _hours(text: str, name: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ScheduleError(f"{where}: {name} = {text!r}: expected a number of hours") from None
    if not math.isfinite(v) or v < 0:
        raise ScheduleError(f"{where}: {name} = {text!r}: expected a finite number >= 0")
    return v


def _constraint(text: str, where: str) -> float:
    kind, _, value = text.partition(":")
    if kind.strip().upper() != "SNET" or not value.strip():
        raise ScheduleError(
            f"{where}: constraint {text!r}: expected SNET:<hours from the project start>"
        )
    try:
        v = float(value)
    except ValueError:
        raise ScheduleError(f"{where}: constraint {text!r}: hours are not a number") from None
    if not math.isfinite(v):
        raise ScheduleError(f"{where}: constraint {text!r}: hours must be finite")
    return v


def format_hours(h: float) -> str:
    """Hours as short text: 2.5 -> '2.5', 3.0 -> '3', to 1e-6 h."""
    return f"{round(h, 6):.6f}".rstrip("0").rstrip(".")


def csv_text(schedule: Schedule) -> str:
    """The schedule as CSV. A schedule read from CSV keeps every row and column as it was,
    with only changed durations rewritten."""
    src = schedule.source if schedule.fmt == "csv" and isinstance(schedule.source, dict) else None
    out = io.StringIO()
    nl = src["newline"] if src else "\n"
    w = csv.writer(out, lineterminator=nl)
    if src:
        header = [h.strip() for h in src["header"]]
        w.writerow(src["header"])
        col = {h: k for k, h in enumerate(header)}
        for row, aid in zip(src["rows"], src["ids"], strict=True):
            row = list(row)
            if aid is not None:
                a = schedule.activities[aid]
                row = row + [""] * (len(header) - len(row))
                k = col["duration_h"]
                if _hours_differ(row[k], a.duration_h):
                    row[k] = format_hours(a.duration_h)
                if (
                    "remaining_h" in col
                    and row[col["remaining_h"]].strip()
                    and a.remaining_h is not None
                ):
                    k = col["remaining_h"]
                    if _hours_differ(row[k], a.remaining_h):
                        row[k] = format_hours(a.remaining_h)
            w.writerow(row)
        return out.getvalue()
    cols = [*REQUIRED, "activity", "calendar", "constraint", "remaining_h"]
    w.writerow(cols)
    for a in schedule.activities.values():
        rem = "" if a.remaining_h is None and not a.done else format_hours(a.work_h)
        w.writerow(
            [
                a.id,
                a.name,
                format_hours(a.duration_h),
                ";".join(r.text() for r in a.preds),
                a.activity,
                a.calendar,
                "" if a.snet_h is None else f"SNET:{format_hours(a.snet_h)}",
                rem,
            ]
        )
    return out.getvalue()


def _hours_differ(text: str, value: float) -> bool:
    try:
        return abs(float(text) - value) > 1e-9
    except ValueError:
        return True


def write_csv(path: str | os.PathLike, schedule: Schedule) -> Path:
    from flexdrake.config import write_atomic

    return write_atomic(path, csv_text(schedule))
