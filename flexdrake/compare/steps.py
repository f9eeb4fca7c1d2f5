"""The steps of a manual run: which step each operation belongs to, when each step starts
and ends, and (for the task steps ``turn`` and ``cut``) the worlds of their intervals."""

from __future__ import annotations

import re

import numpy as np

#: an operation's note that names its step: ``step NAME ...``
STEP_NOTE = re.compile(r"^\s*step\s+(\S+)")


def step_of_operations(operations, step_names: list[str]) -> list[str | None]:
    """The step each operation belongs to: the name in its note (``step NAME ...``), else
    the step of the operation before it (the first: the first step)."""
    out, current = [], step_names[0] if step_names else None
    known = set(step_names)
    for op in operations:
        m = STEP_NOTE.match(op.note or "")
        if m and m.group(1) in known:
            current = m.group(1)
        out.append(current)
    return out


def step_times(run, operations, step_names: list[str]) -> dict[str, tuple[float, float, int]]:
    """{step: (t_start_s, t_end_s, n_operations)} of a manual run: a step ends with its last
    operation and starts where the previous step ended."""
    owner = step_of_operations(operations, step_names)
    ends: dict[str, float] = {}
    counts: dict[str, int] = {}
    for m in run.motions:
        s = owner[m.index]
        if s is None:
            continue
        ends[s] = max(ends.get(s, 0.0), min(m.t_end_s, run.duration_s))
        counts[s] = counts.get(s, 0) + 1
    out, t = {}, 0.0
    for name in step_names:
        end = ends.get(name, t)
        out[name] = (t, max(end, t), counts.get(name, 0))
        t = max(end, t)
    return out


def task_steps(plan):
    """The plan's task steps (turn, cut) with their figures."""
    return [s for s in plan.steps if s.kind in ("turn", "cut") and s.task]


def task_worlds(held_spans, activity, world, plan, operations, names, planner_config):
    """A spans callable (as :func:`flexdrake.compare.compare._held_worlds` returns) that adds
    the task steps' allowance worlds; ``held_spans`` unchanged when there are none."""
    tasks = [s for s in task_steps(plan) if s.task.get("zone_m")]
    if not tasks:
        return held_spans

    def spans(motions):
        from types import SimpleNamespace

        from flexdrake.planning.plan import Planner, PlannerConfig
        from flexdrake.planning.task import task_world

        pl = Planner(activity, world, planner_config or PlannerConfig())
        total = max((m.t_end_s for m in motions), default=0.0)
        times = step_times(SimpleNamespace(motions=motions, duration_s=total), operations, names)
        out = list(held_spans(motions)) if held_spans is not None else []
        for s in tasks:
            if s.name not in times:
                continue
            a, b, _ = times[s.name]
            w, _ = task_world(
                pl,
                pl.world_for(None),
                np.asarray(s.task["zone_m"], float),
                float(s.task["allowance_m"]),
                s.task["workpiece"],
            )
            out.append((a, b, w))
        return sorted(out, key=lambda x: x[0])

    return spans
