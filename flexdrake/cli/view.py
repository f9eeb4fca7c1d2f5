"""``flexdrake view RESULT``: a self-contained Meshcat replay of a plan, a manual run or a
comparison (see :mod:`flexdrake.viz.view`)."""

from __future__ import annotations

import json

import click


def run(*, config):
    """Write the replay for ``config`` (:class:`flexdrake.viz.view.ViewConfig`)."""
    from flexdrake.viz.view import view

    return view(config)


@click.command()
@click.argument("result", type=click.Path())
@click.option("-o", "--output", default=None, help="HTML to write (default: RESULT.html).")
@click.option("--open", "open_", is_flag=True, help="Open the replay in the web browser.")
@click.option(
    "--activity", default=None, type=click.Path(), help="Activity YAML (default: the result's)."
)
@click.option("--spec", default=None, help="Robot spec YAML when there is no activity.")
@click.option(
    "--environment",
    "environment",
    multiple=True,
    type=click.Path(),
    help="Mesh / scan / GLB shown instead of the activity's room; repeatable.",
)
@click.option("--max-faces", type=int, default=None, help="Display budget of the room (faces).")
@click.option("--fps", type=int, default=None, help="Animation frames per second (30).")
@click.option(
    "--unknown",
    "show_unknown",
    is_flag=True,
    help="Also draw the unknown space (no scanner saw it) next to known free space.",
)
@click.option(
    "--whole-room",
    is_flag=True,
    help="Open with the whole room shown; by default the cut-away view hides the ceiling and"
    " the room between the camera and the robot (the replay's button or key C switches it).",
)
@click.option("--json", "as_json", is_flag=True, help="Print what was written as JSON.")
def cli(
    result, output, open_, activity, spec, environment, max_faces, fps, show_unknown, whole_room,
    as_json,
):  # fmt: skip
    """Replay RESULT (plan.json, manual.json or compare.json) in Meshcat, as one HTML file."""
    from flexdrake.viz.view import ViewConfig, replace

    config = replace(
        ViewConfig(),
        result=result,
        output=output,
        activity=activity,
        spec=spec,
        environment=list(environment) or None,
        max_faces=max_faces,
        fps=fps,
        unknown=show_unknown or None,
        whole_room=whole_room or None,
    )
    res = run(config=config)
    if as_json:
        click.echo(json.dumps(res.to_dict(), indent=1))
    else:
        click.echo(res.html)
        click.echo(
            f"{res.kind}: {res.duration_s:.1f} s, {res.frames} frames, {res.keyframes} keyframes,"
            f" room {res.room_faces} faces, {res.size_bytes / 1e6:.1f} MB"
            f" in {res.write_time_s:.1f} s",
            err=True,
        )
    if open_:
        import webbrowser
        from pathlib import Path

        webbrowser.open(Path(res.html).resolve().as_uri())
