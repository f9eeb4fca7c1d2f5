"""A whole sweep: its variants as tasks on the engine, each row written as it arrives, then
the table, the summary and the figures (:func:`run_sweep`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from flexdrake.results import Result, Status


@dataclass
class SweepResult(Result):
    """The sweep as a whole: ``ok`` when every variant has its result, at least one is ok
    and none ``failed`` (a crash, not a verdict); else the reason says which. counts : by
    status; best : the shortest ok variant and its values; duration_quantiles_s : of the ok
    variants; planned_now / resumed : variants planned by this run / kept from an earlier
    one (``--resume``); wall_s : this run; files : what was written."""

    status: Status
    reason: str
    variants: int = 0
    counts: dict = field(default_factory=dict)
    best: dict | None = None
    duration_quantiles_s: dict = field(default_factory=dict)
    varied: list = field(default_factory=list)
    planned_now: int = 0
    resumed: int = 0
    scheduler: str = "local"
    workers: int = 0
    wall_s: float = 0.0
    cluster_s: float = 0.0
    task_s: dict = field(default_factory=dict)
    world_builds_by_worker: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    rows: list = field(default_factory=list, metadata={"json": False})


def tasks_of(sweep, variants, out_dir) -> list[dict]:
    """The engine's tasks (plain dicts) of ``variants``; ``source`` is the variant file."""
    from flexdrake.sweep.outputs import fingerprint

    out = []
    for v in variants:
        t = {
            "id": v.id,
            "yaml": v.yaml,
            "source": str((Path(out_dir) / "variants" / f"{v.id}.yaml").resolve()),
            "seed": v.seed,
            "key": v.key,
            "compare": bool(sweep.config.compare),
            "kind": "plan",
        }
        t["fingerprint"] = fingerprint(t)
        out.append(t)
    return out


def run_sweep(
    sweep,
    out_dir,
    *,
    scheduler: str = "local",
    workers: int | None = None,
    resume: bool = False,
    figures: bool = True,
    session=None,
) -> SweepResult:
    """Run ``sweep`` (a :class:`~flexdrake.sweep.variants.Sweep`, or a sweep file) into
    ``out_dir``; see :mod:`flexdrake.sweep.outputs` for the files. ``session``: an open
    :class:`~flexdrake.sweep.engine.Session` to run on (else one for ``scheduler``)."""
    from flexdrake.sweep import engine, outputs
    from flexdrake.sweep.variants import NOISE, load_sweep, variants

    if not hasattr(sweep, "axes"):
        sweep = load_sweep(sweep)
    out_dir = Path(out_dir)
    vs = variants(sweep)
    tasks = tasks_of(sweep, vs, out_dir)
    store = outputs.Store(out_dir, resume=resume)
    for t in tasks:
        store.write_variant(t)
    rows = store.finished(tasks) if resume else {}
    todo = [t for t in tasks if t["id"] not in rows]
    fps = {t["id"]: t["fingerprint"] for t in tasks}

    def on_result(row: dict) -> None:
        row["fingerprint"] = fps[row["variant"]]
        store.write(row)
        rows[row["variant"]] = row

    resumed = len(rows)
    info = {"scheduler": scheduler, "workers": 0, "wall_s": 0.0, "cluster_s": 0.0}
    if todo:
        info = engine.run_tasks(
            todo, on_result, scheduler=scheduler, workers=workers, session=session
        )
    names = [a.where for a in sweep.activities]
    paths = sweep.paths
    table = outputs.table_rows(list(rows.values()), vs, paths, names)
    cols = outputs.columns(paths, sweep.config.compare, len(names) > 1)
    files = outputs.write_table(out_dir, table, cols)
    summary = outputs.summarize(table, paths)
    if figures:
        from flexdrake.sweep.figures import write_figures

        noise = next((dataclasses.asdict(a) for a in sweep.axes if a.path == NOISE), None)
        files.update(write_figures(out_dir, table, paths, noise))
    counts = summary["counts"]
    status, reason = Status.OK, ""
    if counts.get("failed"):
        status = Status.FAILED
        reason = f"{counts['failed']} of {len(table)} variants failed (see their reason)"
    elif not counts.get("ok"):
        status = Status.INFEASIBLE
        reason = f"none of the {len(table)} variants is ok"
    result = SweepResult(
        status,
        reason,
        variants=len(table),
        counts=counts,
        best=summary["best"],
        duration_quantiles_s=summary["duration_quantiles_s"],
        varied=paths,
        planned_now=len(todo),
        resumed=resumed,
        scheduler=info["scheduler"],
        workers=int(info.get("workers", 0)),
        wall_s=float(info["wall_s"]),
        cluster_s=float(info.get("cluster_s", 0.0)),
        task_s=summary["task_s"],
        world_builds_by_worker=summary["world_builds_by_worker"],
        rows=table,
    )
    files["summary.json"] = str(out_dir / "summary.json")
    result.files = dict(files)
    outputs.write_summary(out_dir, result.to_dict())
    return result
