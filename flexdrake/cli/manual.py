"""``flexdrake manual OPS.csv --activity ACTIVITY.yaml``: simulate an operation file on the
console model in the activity's room, from its start posture."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import click

from flexdrake.cli import emit, emit_json, finish, warn


@dataclass
class ManualArgs:
    ops: str
    activity: str
    out_dir: str = "results"
    max_parts_at_once: int | None = None
    switch_s: float | None = None
    on_contact: str | None = None
    html: bool = True
    write: bool = True


def check_operations(path, activity) -> None:
    """Read the operation file ``path`` against the console parts of ``activity``'s robot
    spec (no plant, no world: milliseconds), so that a bad file is named at once; raises
    InputError naming the file, line and field."""
    from flexdrake.manual import load_operations
    from flexdrake.planning.loading import load_spec_of
    from flexdrake.robot.operations import parts_table

    load_operations(path, parts_table(load_spec_of(activity).arm.n_joints))


def run(*, config: ManualArgs):
    """Load the activity's world and start posture, read the operations, simulate and write
    manual.json and manual_trajectory.csv. Returns (ManualRun, {file: path})."""
    from pathlib import Path

    from flexdrake.compare import write_manual_files
    from flexdrake.manual import ConsoleConfig, load_operations, simulate
    from flexdrake.manual.simulate import replace_config
    from flexdrake.planning import Activity, load_world
    from flexdrake.planning.activity import start_posture

    if config.write:
        from flexdrake.cli import check_outputs

        names = ("manual.json", "manual_trajectory.csv") + (("manual.html",) * config.html)
        check_outputs(*(Path(config.out_dir) / n for n in names))  # before the work
    activity = Activity.load(config.activity)
    check_operations(config.ops, activity)  # before the world is built (seconds)
    robot, environment, world = load_world(activity)
    ops = load_operations(config.ops, robot)
    console = replace_config(
        ConsoleConfig(),
        max_parts_at_once=config.max_parts_at_once,
        switch_s=config.switch_s,
        on_contact=config.on_contact,
    )
    result = simulate(ops, world, start_posture(activity, robot), console)
    paths = {}
    if config.write:
        paths = write_manual_files(result, config.out_dir, activity=activity)
        if config.html:
            from flexdrake.viz.results import write_manual_html

            html = Path(config.out_dir) / "manual.html"
            write_manual_html(html, result, robot=robot, environment=environment)
            paths["manual.html"] = str(html)
    return result, paths


@click.command("manual")
@click.argument("ops", type=click.Path(dir_okay=False))
@click.option("--activity", required=True, type=click.Path(dir_okay=False),
              help="Activity YAML: the room, the robot and the start posture.")  # fmt: skip
@click.option("-o", "--out-dir", default="results", show_default=True, help="Output folder.")
@click.option("--max-parts", "max_parts", type=int, default=None,
              help="Parts the operator moves at once (default 1).")  # fmt: skip
@click.option("--switch-s", type=float, default=None,
              help="Time between two operations, s (default 1.0).")  # fmt: skip
@click.option("--on-contact", type=click.Choice(["continue", "stop"]), default=None,
              help="Record the contact and go on (default), or stop at it.")  # fmt: skip
@click.option("--no-html", is_flag=True, help="Skip the HTML replay.")
@click.option("--json", "as_json", is_flag=True, help="Print manual.json on stdout.")
def cli(ops, activity, out_dir, max_parts, switch_s, on_contact, no_html, as_json):
    """Simulate the operation file OPS (CSV or YAML) one console part at a time, checking the
    robot at every 0.01 s sample; writes manual.json and manual_trajectory.csv."""
    result, paths = run(
        config=ManualArgs(ops, activity, out_dir, max_parts, switch_s, on_contact, not no_html)
    )
    if as_json:
        emit_json(result, paths.get("manual.json"))
    else:
        d = result.to_dict()
        emit(
            f"{d['status']}: {d['duration_s']:.1f} s, {d['n_operations']} operations"
            + (f"; {d['reason']}" if d["reason"] else "")
        )
        if d["first_contact_s"] is not None:
            emit(f"first contact (exact clearance < 0) at {d['first_contact_s']:.2f} s")
        for c in d["contacts"]:
            touch = f", touching from {c['first_touch_s']:.2f} s" if c["touching"] else ""
            emit(
                f"  contact {c['t_start_s']:.2f}-{c['t_end_s']:.2f} s: {', '.join(c['parts'])}"
                f" (min {c['min_clearance_m'] * 1000:.0f} mm{_kind(c)}{touch})"
            )
        mc = d["min_clearance_m"]
        if mc is not None:
            emit(f"min clearance {mc * 1000:.0f} mm{_kind(d)} at {d['t_s']:.2f} s")
        for w in d["warnings"]:
            warn(w)
    finish(result, paths)


def _kind(d: dict) -> str:
    """A note where a figure is a distance to an open surface, not a signed clearance."""
    if d.get("clearance_kind") != "unsigned_distance":
        return ""
    return ", a distance to an open surface: negative is its depth in the robot"


if __name__ == "__main__":
    sys.exit(cli())
