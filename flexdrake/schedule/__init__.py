"""Schedules: read and write CSV, Primavera P6 XER and MS Project MSPDI; the critical path
method on calendars; updating robot activities from plans; recovering from delays; Gantt
charts.

>>> from flexdrake.schedule import load_schedule, cpm
>>> s = load_schedule("examples/schedule.csv")               # doctest: +SKIP
>>> cpm(s, calendar="5x8").project_finish_h                  # doctest: +SKIP
"""

from __future__ import annotations

__all__ = [
    "Schedule",
    "ScheduleError",
    "cpm",
    "gantt",
    "load_schedule",
    "recover",
    "save_schedule",
    "update",
    "update_from_results",
]


def __getattr__(name):
    import importlib

    where = {
        "Schedule": "model",
        "ScheduleError": "model",
        "Activity": "model",
        "Relation": "model",
        "cpm": "critical",
        "CpmResult": "critical",
        "load_schedule": "io",
        "save_schedule": "io",
        "update": "updates",
        "update_from_results": "updates",
        "UpdateReport": "updates",
        "recover": "recovery",
        "RecoveryResult": "recovery",
        "gantt": "charts",
    }
    if name not in where:
        raise AttributeError(name)
    return getattr(importlib.import_module(f"flexdrake.schedule.{where[name]}"), name)
