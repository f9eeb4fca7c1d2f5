"""``flexdrake sweep SWEEP.yaml -o DIR [--json] [--scheduler local|none|ADDRESS]``: many plans
of variants of an activity (base poses, pump flow, margin, registration error, seeds) on Dask.

Writes DIR/variants/, DIR/done/ (one row per finished variant, at once), results.parquet,
results.csv, summary.json and the figures (heatmap.png/.html, durations.png). Exit 0 when
every variant has a result, at least one is ok and none failed; 1 otherwise; 2 on bad input.
"""

from __future__ import annotations

from dataclasses import dataclass

import click

SCHEDULER_HELP = (
    "local: a LocalCluster of worker processes (one per core, or --workers); none: in this "
    "process; or a Dask scheduler's address (tcp://HOST:PORT) started with `dask scheduler`."
)


@dataclass
class SweepCommand:
    """sweep : the sweep file; out_dir : where its files go; scheduler, workers : see
    :func:`flexdrake.sweep.engine.run_tasks`; resume : keep the rows in DIR/done."""

    sweep: str = ""
    out_dir: str = "results/sweep"
    scheduler: str = "local"
    workers: int | None = None
    resume: bool = False
    figures: bool = True


def run(*, config: SweepCommand):
    """Returns the :class:`~flexdrake.sweep.runner.SweepResult`."""
    from flexdrake.sweep.runner import run_sweep
    from flexdrake.sweep.variants import load_sweep

    check_workers(config.workers)
    sweep = load_sweep(config.sweep)
    return run_sweep(
        sweep,
        config.out_dir,
        scheduler=config.scheduler,
        workers=config.workers,
        resume=config.resume,
        figures=config.figures,
    )


def check_workers(workers) -> None:
    from flexdrake.errors import InputError

    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: expected at least 1 worker process")


def table(r) -> str:
    lines = [f"{r.variants} variants: " + ", ".join(f"{k} {v}" for k, v in r.counts.items())]
    if r.best:
        vals = ", ".join(f"{k}={v}" for k, v in r.best["values"].items())
        lines.append(f"best: {r.best['variant']} {r.best['optimal_s']:.2f} s ({vals})")
    q = r.duration_quantiles_s
    if q:
        lines.append(
            f"duration: min {q['p0']:.2f} s, median {q['p50']:.2f} s, max {q['p100']:.2f} s"
        )
    lines.append(
        f"planned now {r.planned_now}, kept {r.resumed}; {r.wall_s:.1f} s on "
        f"{r.workers} worker(s) ({r.scheduler})"
    )
    return "\n".join(lines)


@click.command("sweep")
@click.argument("sweep", type=click.Path(dir_okay=False))
@click.option("-o", "--out-dir", default="results/sweep", show_default=True, help="Output folder.")
@click.option("--scheduler", default="local", show_default=True, help=SCHEDULER_HELP)
@click.option(
    "--workers",
    type=int,
    default=None,
    help="Worker processes of the local cluster (default: one per core).",
)
@click.option("--resume", is_flag=True, help="Keep the finished variants in DIR/done.")
@click.option("--no-figures", is_flag=True, help="Skip the figures.")
@click.option("--json", "as_json", is_flag=True, help="Print summary.json on stdout.")
def cli(sweep, out_dir, scheduler, workers, resume, no_figures, as_json):
    """Plan every variant of SWEEP.yaml (a grid, or `samples: N` drawn with `seed`) on Dask,
    and write the table, the summary and the figures to DIR."""
    from flexdrake.cli import report

    r = run(config=SweepCommand(sweep, out_dir, scheduler, workers, resume, not no_figures))
    report(r, as_json, r.files.get("summary.json"), table(r))
