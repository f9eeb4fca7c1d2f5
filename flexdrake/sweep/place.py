"""Where the crawler should stand (``flexdrake place``), on the sweep engine.

For a step: the drive that brings the crawler to it (the last ``drive`` at or before the
step) gets every base pose of a grid over the region (x, y; ``yaw_steps`` headings evenly over
the full turn, or the drive's own heading for 1); each is a sweep variant planned up to the
step. Candidates are ranked by that duration (ok ones first). The best ones are then planned
as the whole activity, exactly as ``flexdrake plan`` plans ``placed.yaml``; the first of them
that is ok is written as ``placed.yaml``. Without a step, the first drive is placed for the
whole activity.

For ``start``: where the crawler, in its start posture, is free: every pose of the grid is
checked (:meth:`World.check`, a lower bound of the clearance against the margin) in the world
*without* the start's known-free space (the start itself is what is asked). A pose is ``ok``
(free), or ``colliding`` touching the room's surfaces or itself, or touching only unknown space
(``blocked_by: unknown``: the scanners did not see it, so it is not known free), or
``invalid`` (beyond the limits). The map is start_map.png / .html.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.results import Result, Status

#: Candidates planned as the whole activity, best first, until one is ok.
VERIFY = 3
#: Start poses per task of the start map (a check is milliseconds: tasks of many poses).
POSES_PER_TASK = 40


@dataclass
class PlaceResult(Result):
    """step : the step placed (or start); drive : the drive step whose target was varied;
    candidates : ranked [{rank, x_m, y_m, yaw_deg, status, reason, duration_s, variant}];
    best : the candidate written to placed.yaml with the whole plan's status and duration
    (``verified``); files."""

    status: Status
    reason: str
    step: str = ""
    drive: str = ""
    region_m: list = field(default_factory=list)
    candidates: list = field(default_factory=list)
    best: dict | None = None
    free: int = 0
    files: dict = field(default_factory=dict)


def grid_poses(region, steps: int, yaws: list[float]) -> list[tuple[float, float, float]]:
    """(x, y, yaw_deg) of the steps x steps grid over region [x0, y0, x1, y1] (corners
    included) times ``yaws``."""
    x0, y0, x1, y1 = region
    xs = np.unique(np.linspace(x0, x1, steps)) if steps > 1 else np.array([(x0 + x1) / 2])
    ys = np.unique(np.linspace(y0, y1, steps)) if steps > 1 else np.array([(y0 + y1) / 2])
    return [(float(x), float(y), float(w)) for x in xs for y in ys for w in yaws]


def headings(base_deg: float, k: int) -> list[float]:
    """k headings evenly over the full turn starting at ``base_deg`` (in (-180, 180])."""
    out = []
    for i in range(k):
        w = (base_deg + 360.0 * i / k + 180.0) % 360.0 - 180.0
        out.append(180.0 if w == -180.0 else round(w, 9))
    return out


def check_region(region, yaw_steps: int, steps: int) -> None:
    from flexdrake.errors import InputError

    x0, y0, x1, y1 = (float(v) for v in region)
    if not all(math.isfinite(v) for v in (x0, y0, x1, y1)) or not (x0 <= x1 and y0 <= y1):
        raise InputError(
            f"--region {x0} {y0} {x1} {y1}: expected X0 Y0 X1 Y1 with X0 <= X1, Y0 <= Y1"
        )
    if yaw_steps < 1:
        raise InputError(f"--yaw-steps {yaw_steps}: expected at least 1 heading")
    if steps < 1:
        raise InputError(f"--steps {steps}: expected at least 1 position per axis")


def drive_for(activity, step: str | None) -> str:
    """The drive step to vary for ``step`` (None: the first drive, for the whole activity)."""
    names = [s.name for s in activity.steps]
    if step is None:
        drives = [s.name for s in activity.steps if s.kind == "drive"]
        if not drives:
            raise SpecError(f"{activity.where}: no drive step to place (use --step start)")
        return drives[0]
    if step not in names:
        raise SpecError(
            f"{activity.where}: --step {step!r}: no such step (steps: start, {', '.join(names)})"
        )
    before = [s.name for s in activity.steps[: names.index(step) + 1] if s.kind == "drive"]
    if not before:
        raise SpecError(
            f"{activity.where}: --step {step!r}: no drive step at or before it: the crawler "
            "stands at its start there (place the start with --step start)"
        )
    return before[-1]


def place(
    activity_path,
    out_dir,
    *,
    step: str | None,
    region,
    yaw_steps: int = 1,
    steps: int = 5,
    scheduler: str = "local",
    workers: int | None = None,
) -> PlaceResult:
    """Rank base poses for ``step`` (see the module docstring); writes place.json, placed.yaml
    (when a candidate's whole plan is ok), the sweep of the candidates in ``out_dir``/sweep and
    its heat map."""
    from flexdrake.planning import Activity
    from flexdrake.sweep import engine

    check_region(region, yaw_steps, steps)
    act = Activity.load(activity_path)
    out_dir = Path(out_dir)
    with engine.Session(scheduler, workers) as session:
        if step == "start":
            return _place_start(act, out_dir, region, yaw_steps, steps, session)
        return _place_step(act, out_dir, step, region, yaw_steps, steps, session)


def _place_step(act, out_dir, step, region, yaw_steps, steps, session) -> PlaceResult:
    from flexdrake.config import write_atomic
    from flexdrake.sweep.runner import run_sweep
    from flexdrake.sweep.variants import Axis, Sweep, SweepConfig, dump_activity

    drive = drive_for(act, step)
    to = next(s for s in act.steps if s.name == drive).to
    px, py, pw = (f"steps.{drive}.to.{f}" for f in ("x_m", "y_m", "yaw_deg"))
    x0, y0, x1, y1 = (float(v) for v in region)
    axes = [
        Axis(px, "grid", lo=x0, hi=x1, steps=steps),
        Axis(py, "grid", lo=y0, hi=y1, steps=steps),
    ]
    if steps == 1:
        axes = [Axis(px, "list", values=[(x0 + x1) / 2]), Axis(py, "list", values=[(y0 + y1) / 2])]
    if yaw_steps > 1:
        axes.append(Axis(pw, "list", values=headings(to.yaw_deg, yaw_steps)))
    cfg = SweepConfig(activity=act.where, until=step or "", seed=act.seed)
    sweep = Sweep(cfg, axes, [act], act.where)
    res = run_sweep(sweep, out_dir / "sweep", session=session)
    cands = []
    for r in res.rows:
        cands.append(
            {
                "variant": r["variant"],
                "x_m": r[px],
                "y_m": r[py],
                "yaw_deg": r.get(pw, to.yaw_deg),
                "status": r["status"],
                "reason": r.get("reason", ""),
                "duration_s": r.get("optimal_s"),
            }
        )
    cands.sort(key=lambda c: (c["status"] != "ok", c["duration_s"] or math.inf, c["variant"]))
    for i, c in enumerate(cands):
        c["rank"] = i + 1
    best, files = None, {}
    ok = [c for c in cands if c["status"] == "ok"]
    whole = [_placed(act, drive, c) for c in ok[:VERIFY]]
    if whole:
        checked = _verify(whole, out_dir, session)
        for c, (placed, row) in zip(ok, checked, strict=False):
            c["whole_status"], c["whole_duration_s"] = row["status"], row.get("optimal_s")
            if row["status"] == "ok" and best is None:
                best = dict(c, verified=True, whole_reason="")
                files["placed.yaml"] = str(
                    write_atomic(out_dir / "placed.yaml", dump_activity(placed))
                )
            elif row["status"] != "ok":
                c["whole_reason"] = row.get("reason", "")
    if best is not None:
        status, reason = Status.OK, ""
    elif ok:
        status = Status.INFEASIBLE
        reason = (
            f"{len(ok)} poses reach step {step or 'the end'!r}, but the whole activity is not ok "
            f"from the best {len(whole)} (see whole_reason)"
        )
    else:
        status = Status.INFEASIBLE
        reason = f"no pose of the region is ok for step {step!r} (see the candidates' reasons)"
    for k in ("heatmap.png", "heatmap.html"):
        if k in res.files:
            files[k] = res.files[k]
    result = PlaceResult(
        status, reason, step or "", drive, [float(v) for v in region], cands, best, len(ok), files
    )
    files["place.json"] = str(out_dir / "place.json")
    write_atomic(out_dir / "place.json", json.dumps(result.to_dict(), indent=1))
    return result


def _placed(act, drive: str, cand: dict):
    """The whole activity with ``drive``'s target at the candidate's pose."""
    from flexdrake.sweep.variants import set_path

    a = copy.deepcopy(act)
    for f in ("x_m", "y_m", "yaw_deg"):
        set_path(a, f"steps.{drive}.to.{f}", float(cand[f]))
    return a


def _verify(activities, out_dir, session) -> list:
    """Plan each whole activity (as `flexdrake plan` plans placed.yaml, with the activity's
    seed) on the engine; [(activity, row)] in the given order."""
    from flexdrake.sweep.cache import world_key
    from flexdrake.sweep.variants import dump_activity

    tasks = []
    for i, a in enumerate(activities):
        tasks.append(
            {
                "id": f"whole{i}",
                "yaml": dump_activity(a),
                "source": str(out_dir / "placed.yaml"),
                "seed": a.seed,
                "key": world_key(a),
                "compare": False,
                "kind": "plan",
            }
        )
    rows = {}
    session.run(tasks, lambda r: rows.__setitem__(r["variant"], r), desc="whole plans")
    return [(a, rows[t["id"]]) for a, t in zip(activities, tasks, strict=True)]


# -- the start map -----------------------------------------------------------------------


def _place_start(act, out_dir, region, yaw_steps, steps, session) -> PlaceResult:
    from flexdrake.config import write_atomic
    from flexdrake.sweep import figures
    from flexdrake.sweep.cache import world_key
    from flexdrake.sweep.engine import chunks
    from flexdrake.sweep.variants import dump_activity

    poses = grid_poses(region, steps, headings(act.start.base.yaw_deg, yaw_steps))
    text, key = dump_activity(act), world_key(act, known_free=False)
    tasks = [
        {
            "id": f"start{i:04d}",
            "yaml": text,
            "source": act.where,
            "seed": act.seed,
            "key": key,
            "kind": "start",
            "poses": batch,
        }
        for i, batch in enumerate(chunks(poses, POSES_PER_TASK))
    ]
    rows: list = []
    session.run(tasks, rows.append, desc="start map")
    cells, failed = [], [r for r in rows if r["status"] != "ok"]
    for r in sorted(rows, key=lambda r: r["variant"]):
        cells.extend(r.get("poses", []))
    free = [c for c in cells if c["status"] == "ok"]
    free.sort(key=lambda c: -(c["clearance_m"] or 0.0))
    files = {}
    if cells:
        xk, yk = "start.base.x_m", "start.base.y_m"
        fig_rows = [dict(c, **{xk: c["x_m"], yk: c["y_m"]}) for c in cells]
        labels = ("start posture free (fraction of headings)", "clearance (m, median of the free)")
        title = "where the crawler in its start posture is free"
        files["start_map.png"] = figures.heatmap_png(
            out_dir / "start_map.png", fig_rows, xk, yk, title, "clearance_m", labels
        )
        files["start_map.html"] = figures.heatmap_html(
            out_dir / "start_map.html", fig_rows, xk, yk, title, "clearance_m", labels
        )
    best = dict(free[0], rank=1) if free else None
    if failed:
        status, reason = Status.FAILED, f"{len(failed)} batches failed: {failed[0]['reason']}"
    elif free:
        status, reason = Status.OK, ""
    else:
        status, reason = Status.COLLIDING, "the start posture is free nowhere in the region"
    result = PlaceResult(
        status, reason, "start", "", [float(v) for v in region], cells, best, len(free), files
    )
    files["place.json"] = str(out_dir / "place.json")
    write_atomic(out_dir / "place.json", json.dumps(result.to_dict(), indent=1))
    return result
