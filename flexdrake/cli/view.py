"""``flexdrake view RESULT``: a self-contained Meshcat replay of a plan, a manual run or a
comparison (see :mod:`flexdrake.viz.view`)."""

from __future__ import annotations

import json

import click


def run(*, config):
    """Write the replay for ``config`` (:class:`flexdrake.viz.view.ViewConfig`). The result's
    status is the viewed result's verdict: a replay of an infeasible plan (or a colliding
    manual run) is written, and its status says so and where (the step, the contact)."""
    import dataclasses

    from flexdrake.cli import check_outputs
    from flexdrake.results import Status
    from flexdrake.viz.view import view

    if config.output:
        check_outputs(config.output)
    res = view(config)
    status, reason = verdict_of(config.result)
    if status is not Status.OK:
        res = dataclasses.replace(res, status=status, reason=reason)
    return res


def verdict_of(path):
    """(Status, reason) of the result JSON ``path``: its ``status`` (a comparison's worst of
    its own and its plan's), and a reason naming where it is not ok: the first step that
    is not, or the first contact."""
    from flexdrake.results import Status

    try:
        data = json.loads(open(path, encoding="utf-8").read())
    except (OSError, ValueError):
        return Status.OK, ""  # view() itself has read it: nothing more to say
    if not isinstance(data, dict):
        return Status.OK, ""
    names = [data.get("status", "ok"), data.get("plan_status") or "ok"]
    bad = [s for s in names if s != "ok"]
    if not bad:
        return Status.OK, ""
    try:
        status = Status(bad[0])
    except ValueError:
        status = Status.FAILED
    where = ""
    step = next((s for s in data.get("steps") or [] if s.get("status", "ok") != "ok"), None)
    if step is not None:
        where = f"step {step.get('name', '?')!r} ({step.get('kind', '')}) {step.get('status')}"
        if step.get("reason"):
            where += f": {step['reason']}"
    elif data.get("contacts"):
        c = data["contacts"][0]
        parts = ", ".join(c.get("parts") or [])
        where = f"first contact at t = {c.get('t_start_s', float('nan')):.2f} s ({parts})"
    reason = " ".join(str(where or data.get("reason") or status.value).split())
    return status, f"the viewed result is {status.value}: {reason}"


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
    if not res.ok:
        click.echo(f"flexdrake: {res.reason}", err=True)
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
    if not res.ok:
        raise click.exceptions.Exit(res.exit_code)
