"""Updating activity durations from flexdrake results (plan.json, manual.json, compare.json)
and reporting what that did to the project finish and the critical path."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

from flexdrake.results import Result, Status
from flexdrake.schedule.model import Schedule, ScheduleError

MODES = ("optimal", "manual")


@dataclasses.dataclass
class Change:
    id: str
    old_duration_h: float
    new_duration_h: float
    float_before_h: float
    float_after_h: float
    source: str = ""


@dataclasses.dataclass
class UpdateReport(Result):
    """Before and after an update: finishes in hours from the project start."""

    status: Status
    reason: str
    finish_before_h: float
    finish_after_h: float
    critical_before: list[str]
    critical_after: list[str]
    changed: list[Change]
    output: str = ""
    schedule: Schedule | None = dataclasses.field(default=None, metadata={"json": False})
    before: object = dataclasses.field(default=None, metadata={"json": False})
    after: object = dataclasses.field(default=None, metadata={"json": False})


def result_hours(path: str | os.PathLike, mode: str | None = None) -> float:
    """The duration (hours) in a flexdrake result: ``duration_s`` of a plan.json or
    manual.json, ``optimal_s`` or ``manual_s`` (``mode``, default optimal) of a
    compare.json. A result that is not ok has no duration and raises ScheduleError; for
    ``optimal_s`` that is the plan's status (``plan_status``: a manual run that touches the
    room does not make the optimal plan's duration wrong), else the result's ``status``."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise ScheduleError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScheduleError(f"{path}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ScheduleError(
            f"{path}: expected a JSON object (plan.json, manual.json, compare.json)"
        )
    if mode is not None and mode not in MODES:
        raise ScheduleError(f"{path}: mode {mode!r}: expected optimal or manual")
    status = data.get("status", "ok")
    if mode != "manual" and "optimal_s" in data and "plan_status" in data:
        status = data["plan_status"]  # the optimal duration stands on the plan alone
    if status != "ok":
        raise ScheduleError(
            f"{path}: status {status!r} ({data.get('reason', '')}): no duration to use"
        )
    if "optimal_s" in data or "manual_s" in data:
        key = f"{mode or 'optimal'}_s"
    elif "duration_s" in data:
        key = "duration_s"
        # a plan.json holds the optimal duration only, a manual.json the manual one only:
        # an explicit mode that the file does not hold is an error, never the other figure
        kind = "manual" if "operations" in data or "n_operations" in data else "optimal"
        if mode is not None and mode != kind:
            what = "a manual run (manual.json)" if kind == "manual" else "a plan (plan.json)"
            raise ScheduleError(
                f"{path}:{mode}: the file is {what} and holds no {mode} duration; use "
                f"{path}:{kind}, or a compare.json for both"
            )
    else:
        raise ScheduleError(
            f"{path}: no duration_s (plan.json, manual.json) or optimal_s/manual_s (compare.json)"
        )
    v = data.get(key)
    if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
        raise ScheduleError(f"{path}: {key} = {v!r}: expected a number of seconds >= 0")
    return float(v) / 3600.0


def parse_set(text: str) -> tuple[str, str, str | None]:
    """``ID=RESULT[:optimal|:manual]`` -> (id, path, mode)."""
    aid, eq, rest = text.partition("=")
    if not eq or not aid.strip() or not rest.strip():
        raise ScheduleError(f"--set {text!r}: expected ID=RESULT.json[:optimal|:manual]")
    mode = None
    head, colon, tail = rest.rpartition(":")
    if colon and tail in MODES:
        rest, mode = head, tail
    return aid.strip(), rest, mode


def update(schedule: Schedule, hours: dict[str, float], *, calendar=None, source=None):
    """A copy of ``schedule`` with ``hours`` {id: new duration h}, and the
    :class:`UpdateReport`. An activity in progress keeps its progress: its remaining
    duration shrinks or grows with the duration."""
    from flexdrake.schedule.critical import cpm

    for aid, h in hours.items():
        if aid not in schedule.activities:
            raise ScheduleError(f"{schedule.path}: activity {aid!r} is not in the schedule")
        if not (isinstance(h, int | float) and math.isfinite(h) and h >= 0):
            raise ScheduleError(f"activity {aid!r}: duration {h!r} h: expected >= 0")
    before = cpm(schedule, calendar)
    new = schedule.copy()
    for aid, h in hours.items():
        a = new.activities[aid]
        if a.remaining_h is not None and not a.done:
            a.remaining_h = max(0.0, a.remaining_h + h - a.duration_h)
        a.duration_h = float(h)
    after = cpm(new, calendar)
    b, c = before.by_id(), after.by_id()
    changed = [
        Change(
            aid,
            schedule.activities[aid].duration_h,
            float(h),
            b[aid].total_float_h,
            c[aid].total_float_h,
            (source or {}).get(aid, ""),
        )
        for aid, h in hours.items()
    ]
    report = UpdateReport(
        Status.OK,
        "",
        before.project_finish_h,
        after.project_finish_h,
        before.critical_path,
        after.critical_path,
        changed,
        schedule=new,
        before=before,
        after=after,
    )
    return new, report


def update_from_results(
    path: str | os.PathLike,
    results: dict[str, str],
    *,
    overhead_h: float = 0.0,
    out: str | os.PathLike | None = None,
    calendar=None,
) -> UpdateReport:
    """Update schedule ``path`` from ``results`` {id: "RESULT.json[:optimal|:manual]"} (each
    new duration = the result's hours + ``overhead_h``); write ``out`` when given (format by
    extension). Returns the report with the finish and critical path before and after."""
    from flexdrake.schedule.io import load_schedule, save_schedule

    if not (math.isfinite(overhead_h) and overhead_h >= 0):
        raise ScheduleError(f"overhead_h = {overhead_h}: expected hours >= 0")
    s = load_schedule(path)
    hours, src = {}, {}
    for aid, spec in results.items():
        _, p, mode = parse_set(f"{aid}={spec}")
        hours[aid] = result_hours(p, mode) + overhead_h
        src[aid] = spec
    new, report = update(s, hours, calendar=calendar, source=src)
    if out is not None:
        save_schedule(out, new)
        report.output = str(out)
    return report
