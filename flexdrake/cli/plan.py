"""``flexdrake plan ACTIVITY.yaml [-o DIR] [--json] [--seed N]``: plan an activity.

Writes ``plan.json``, ``trajectory.csv`` and ``plan.html`` to DIR (default ``results/``), each
atomically; ``--json`` also prints plan.json on stdout (everything else goes to stderr). Exit
code 0 when the plan is ok, 1 when it is infeasible or failed, 2 on bad input.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import click


@dataclass
class PlanCommand:
    """activity : the activity YAML; out_dir : where the three files go; seed : None keeps
    the activity's; refine : the KTO refinement; html : write plan.html; quiet : no table."""

    activity: str = ""
    out_dir: str = "results"
    seed: int | None = None
    refine: bool = True
    html: bool = True
    quiet: bool = False


def run(*, config: PlanCommand):
    """Plan ``config.activity``; returns (Plan, {file: path})."""
    from pathlib import Path

    from flexdrake.cli import check_outputs
    from flexdrake.planning import Activity, load_world, plan, write_plan_files

    names = ("plan.json", "trajectory.csv") + (("plan.html",) if config.html else ())
    check_outputs(*(Path(config.out_dir) / n for n in names))  # before the planning
    activity = Activity.load(config.activity)
    progress = None if not config.quiet else False
    robot, environment, world = load_world(activity)
    result = plan(activity, world, seed=config.seed, refine=config.refine, progress=progress)
    files = write_plan_files(result, config.out_dir)
    if config.html and result.trajectory is not None:
        from flexdrake.viz.results import write_plan_html

        html = Path(config.out_dir) / "plan.html"
        write_plan_html(html, result, robot=robot, world=world, environment=environment)
        files["plan.html"] = str(html)
    return result, files


@click.command()
@click.argument("activity", type=click.Path())
@click.option("-o", "--out-dir", default="results", show_default=True, help="Output folder.")
@click.option("--json", "as_json", is_flag=True, help="Print plan.json on stdout.")
@click.option("--seed", type=int, default=None, help="Random seed (default: the activity's).")
@click.option("--no-refine", is_flag=True, help="Skip the KTO refinement (shortcut + toppra).")
@click.option("--no-html", is_flag=True, help="Do not write plan.html.")
def cli(activity, out_dir, as_json, seed, no_refine, no_html):
    """Plan an activity: can the robot do it without touching the room, and how long does it
    take at the hydraulics' limits?"""
    from flexdrake.planning import steps_table

    config = PlanCommand(activity, out_dir, seed, not no_refine, not no_html, as_json)
    result, files = run(config=config)
    if as_json:
        click.echo(result.to_json())
    else:
        click.echo(steps_table(result))
        click.echo("wrote " + ", ".join(files.values()), file=sys.stderr)
    click.get_current_context().exit(result.exit_code)
