"""``flexdrake compare ACTIVITY.yaml``: plan the activity, derive and simulate the manual
sequence, and set optimal against manual per step."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import click

from flexdrake.cli import emit, emit_json, finish, warn


@dataclass
class CompareArgs:
    activity: str
    out_dir: str = "results"
    ops: str | None = None
    seed: int | None = None
    switch_s: float | None = None
    max_parts_at_once: int | None = None
    figures: bool = True
    html: bool = True
    write: bool = True


def run(*, config: CompareArgs):
    """Returns (Comparison, {file: path})."""
    from flexdrake.compare import compare, write_compare_files
    from flexdrake.manual import ConsoleConfig, load_operations
    from flexdrake.manual.simulate import replace_config
    from flexdrake.planning import Activity, PlannerConfig, load_world

    if config.write:
        from pathlib import Path

        from flexdrake.cli import check_outputs

        names = ("compare.json", "plan.json", "trajectory.csv", "compare.csv")
        names += ("manual_ops.csv", "manual_trajectory.csv")
        check_outputs(*(Path(config.out_dir) / n for n in names))  # before the planning
    activity = Activity.load(config.activity)
    if config.ops:
        from flexdrake.cli.manual import check_operations

        check_operations(config.ops, activity)  # before the world is built (seconds)
    robot, environment, world = load_world(activity)
    operations = load_operations(config.ops, robot) if config.ops else None
    console = replace_config(
        ConsoleConfig(), switch_s=config.switch_s, max_parts_at_once=config.max_parts_at_once
    )
    planner = PlannerConfig()
    if config.seed is not None:
        planner.seed = config.seed
    result = compare(
        activity, world=world, operations=operations, console=console, planner_config=planner
    )
    paths = {}
    if config.write:
        paths = write_compare_files(
            result, config.out_dir, robot=robot, activity=activity, figures=config.figures
        )
        if config.html:
            from pathlib import Path

            from flexdrake.viz.results import write_compare_html

            html = Path(config.out_dir) / "compare.html"
            write_compare_html(html, result, robot=robot, environment=environment)
            paths["compare.html"] = str(html)
    return result, paths


@click.command("compare")
@click.argument("activity", type=click.Path(dir_okay=False))
@click.option("-o", "--out-dir", default="results", show_default=True, help="Output folder.")
@click.option("--ops", type=click.Path(dir_okay=False), default=None,
              help="Use this (edited) operation file instead of deriving one.")  # fmt: skip
@click.option("--seed", type=int, default=None, help="Planner seed (default: the activity's).")
@click.option("--switch-s", type=float, default=None,
              help="Time between two operations, s (default 1.0).")  # fmt: skip
@click.option("--max-parts", "max_parts", type=int, default=None,
              help="Parts the operator moves at once (default 1).")  # fmt: skip
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures.")
@click.option("--no-html", is_flag=True, help="Skip the HTML replay.")
@click.option("--json", "as_json", is_flag=True, help="Print compare.json on stdout.")
def cli(activity, out_dir, ops, seed, switch_s, max_parts, no_figures, no_html, as_json):
    """Optimal against manual for ACTIVITY: writes compare.json, compare.csv,
    manual_ops.csv, manual_trajectory.csv and the figures."""
    result, paths = run(
        config=CompareArgs(
            activity, out_dir, ops, seed, switch_s, max_parts, not no_figures, not no_html
        )
    )
    if as_json:
        emit_json(result, paths.get("compare.json"))
    else:
        emit(result.table())
        if result.ratio is not None:
            emit(
                f"optimal {result.optimal_s:.1f} s / manual {result.manual_s:.1f} s = "
                f"{result.ratio:.2f} ({result.manual_operations} manual operations)"
            )
        if result.reason:
            emit(f"{result.status.value}: {result.reason}")
        for w in result.warnings:
            warn(w)
    finish(result, paths)


if __name__ == "__main__":
    sys.exit(cli())
