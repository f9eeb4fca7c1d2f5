"""``flexdrake place ACT.yaml --step NAME --region X0 Y0 X1 Y1 [--yaw-steps K] -o DIR``: where
the crawler should stand for a step (or, without --step, for the whole activity), base poses
ranked by duration on the sweep engine; ``--step start``: where the crawler in its start
posture is free, as a map.

Writes DIR/place.json (the ranked candidates with status and duration), DIR/placed.yaml (the
activity with the best drive target, whose whole plan is ok) and the heat map. Exit 0 when a
placement is found, 1 when none is ok, 2 on bad input.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import click

from flexdrake.cli.sweep import SCHEDULER_HELP, check_workers


@dataclass
class PlaceCommand:
    activity: str = ""
    out_dir: str = "results/place"
    step: str | None = None
    region: list = field(default_factory=list)
    yaw_steps: int = 1
    steps: int = 5
    scheduler: str = "local"
    workers: int | None = None


def run(*, config: PlaceCommand):
    """Returns the :class:`~flexdrake.sweep.place.PlaceResult`."""
    from flexdrake.sweep.place import place

    check_workers(config.workers)
    return place(
        config.activity,
        config.out_dir,
        step=config.step,
        region=config.region,
        yaw_steps=config.yaw_steps,
        steps=config.steps,
        scheduler=config.scheduler,
        workers=config.workers,
    )


def table(r) -> str:
    lines = []
    if r.step == "start":
        lines.append(f"{r.free} of {len(r.candidates)} start poses free")
        if r.best:
            b = r.best
            lines.append(
                f"most open: x {b['x_m']:.3f} m, y {b['y_m']:.3f} m, yaw "
                f"{b['yaw_deg']:.1f} deg, clearance {b['clearance_m']:.3f} m"
            )
        return "\n".join(lines)
    lines.append(f"{'rank':>4} {'x_m':>8} {'y_m':>8} {'yaw_deg':>8} {'status':<11} {'dur_s':>8}")
    for c in r.candidates[:10]:
        d = f"{c['duration_s']:8.2f}" if c["duration_s"] is not None else f"{'-':>8}"
        lines.append(
            f"{c['rank']:4d} {c['x_m']:8.3f} {c['y_m']:8.3f} {c['yaw_deg']:8.1f} "
            f"{c['status']:<11} {d}"
        )
    if r.best:
        lines.append(
            f"placed: rank {r.best['rank']}, whole activity {r.best['whole_duration_s']:.2f} s"
        )
    return "\n".join(lines)


@click.command("place")
@click.argument("activity", type=click.Path(dir_okay=False))
@click.option(
    "--step",
    default=None,
    help="The step to place the crawler for (its drive is "
    "varied), or `start` for the map of free start poses (default: the whole activity).",
)
@click.option("--region", nargs=4, type=float, required=True, help="X0 Y0 X1 Y1 (m).")
@click.option(
    "--yaw-steps",
    default=1,
    show_default=True,
    type=int,
    help="Headings over the full turn (1: the drive's own heading).",
)
@click.option(
    "--steps",
    "steps",
    default=5,
    show_default=True,
    type=int,
    help="Positions per axis of the region.",
)
@click.option("-o", "--out-dir", default="results/place", show_default=True, help="Output folder.")
@click.option("--scheduler", default="local", show_default=True, help=SCHEDULER_HELP)
@click.option("--workers", type=int, default=None, help="Worker processes of the local cluster.")
@click.option("--json", "as_json", is_flag=True, help="Print place.json on stdout.")
def cli(activity, step, region, yaw_steps, steps, out_dir, scheduler, workers, as_json):
    """Rank base poses for a step by duration (the best whole plan written as placed.yaml), or
    map where the start posture is free (--step start)."""
    from flexdrake.cli import report

    r = run(
        config=PlaceCommand(
            activity, out_dir, step, list(region), yaw_steps, steps, scheduler, workers
        )
    )
    report(r, as_json, r.files.get("place.json"), table(r))
