"""A whole campaign on the sweep engine: every schedule row with an activity YAML planned and
compared as one task (``flexdrake schedule update SCHED --plan all``), as ``flexdrake
compare`` plans it (the activity's own seed); the new durations then go through CPM
(:func:`flexdrake.schedule.updates.update`)."""

from __future__ import annotations

from pathlib import Path


def plan_rows(todo, *, scheduler: str = "local", workers: int | None = None) -> dict:
    """Plan and compare ``todo`` [(id, mode, activity path)] on the engine.

    Returns {id: (hours of ``mode`` or None, status, reason, row)}: hours is None when that
    duration is not ok (the plan's status for ``optimal``, the comparison's for ``manual``,
    as :func:`flexdrake.cli.schedule._plan_hours` decides)."""
    from flexdrake.planning import Activity
    from flexdrake.sweep.cache import world_key
    from flexdrake.sweep.engine import run_tasks
    from flexdrake.sweep.variants import dump_activity

    tasks, modes = [], {}
    for aid, mode, path in todo:
        act = Activity.load(path)
        tasks.append(
            {
                "id": aid,
                "yaml": dump_activity(act),
                "source": str(Path(path).resolve()),
                "seed": act.seed,
                "key": world_key(act),
                "compare": True,
                "kind": "plan",
            }
        )
        modes[aid] = (mode, path)
    rows: dict = {}
    run_tasks(
        tasks,
        lambda r: rows.__setitem__(r["variant"], r),
        scheduler=scheduler,
        workers=workers,
        desc="campaign",
    )
    out = {}
    for aid, (mode, path) in modes.items():
        r = rows[aid]
        status = (r.get("plan_status") or r["status"]) if mode == "optimal" else r["status"]
        value = r.get("optimal_s") if mode == "optimal" else r.get("manual_s")
        if status != "ok" or value is None:
            reason = f"{path}: {r.get('reason') or status}"
            out[aid] = (None, status, reason, r)
        else:
            out[aid] = (float(value) / 3600.0, "ok", "", r)
    return out
