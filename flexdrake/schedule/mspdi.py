"""MS Project MSPDI XML: read with MPXJ; write either by patching the original file (same
format: only the updated tasks' ``Duration`` / ``RemainingDuration`` change, byte for byte
elsewhere) or, for a schedule from another format, with MPXJ's MSPDI writer."""

from __future__ import annotations

import os
import re
from pathlib import Path

from flexdrake.schedule.model import Schedule, ScheduleError

_TASK = re.compile(rb"<Task>.*?</Task>", re.S)


def read_mspdi(path: str | os.PathLike) -> Schedule:
    from flexdrake.schedule.mpxj_bridge import read_project, schedule_from_project

    path = Path(path)
    raw = path.read_bytes()
    if b"schemas.microsoft.com/project" not in raw[:4000]:
        raise ScheduleError(f"{path}: not an MS Project MSPDI XML file")
    s = schedule_from_project(read_project(path), str(path), "mspdi")
    s.source = {
        "raw": raw,
        "original": {k: (a.duration_h, a.remaining_h) for k, a in s.activities.items()},
    }
    return s


def _pt(h: float) -> bytes:
    sec = round(h * 3600)
    return f"PT{sec // 3600}H{sec % 3600 // 60}M{sec % 60}S".encode()


def mspdi_bytes(schedule: Schedule) -> bytes:
    src = schedule.source if schedule.fmt == "mspdi" else None
    if not src:
        from flexdrake.schedule.mpxj_bridge import project_from_schedule, write_project

        return write_project(project_from_schedule(schedule), "", "mspdi")

    def patch(m: re.Match) -> bytes:
        block = m.group(0)
        idm = re.search(rb"<ID>(\d+)</ID>", block)
        if not idm:
            return block
        aid = idm.group(1).decode()
        a = schedule.activities.get(aid)
        if a is None or src["original"].get(aid) == (a.duration_h, a.remaining_h):
            return block
        block = re.sub(
            rb"<Duration>[^<]*</Duration>",
            b"<Duration>" + _pt(a.duration_h) + b"</Duration>",
            block,
            count=1,
        )
        block = re.sub(
            rb"<RemainingDuration>[^<]*</RemainingDuration>",
            b"<RemainingDuration>" + _pt(a.work_h) + b"</RemainingDuration>",
            block,
            count=1,
        )
        return block

    return _TASK.sub(patch, src["raw"])


def write_mspdi(path: str | os.PathLike, schedule: Schedule) -> Path:
    from flexdrake.config import write_atomic

    return write_atomic(path, mspdi_bytes(schedule))
