"""``flexdrake teleop --activity ACTIVITY.yaml``: drive the robot part by part in Meshcat at the
console's rates, checked against the room at every update (see :mod:`flexdrake.viz.teleop`)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import click


@dataclass
class TeleopRunConfig:
    """activity : the activity YAML (robot, room, start posture); environment / spec : the
    room files and the robot without an activity; record : operation file to write at the
    end (``flexdrake manual`` replays it); ik : the interactive IK mode; duration_s : how
    long to run (inf: until Ctrl-C); port : Meshcat's port (0: the first free from 7000)."""

    activity: str = ""
    environment: list[str] = field(default_factory=list)
    spec: str = ""
    record: str = ""
    ik: bool = False
    one_part_at_a_time: bool = True
    switch_s: float = 1.0
    rate_hz: float = 30.0
    duration_s: float = math.inf
    port: int = 0


def start_posture(world, activity):
    """The activity's start posture (base pose and posture_deg), or the robot's default."""
    robot = world.robot
    if activity is None:
        return robot.q_default()
    try:
        from flexdrake.planning.activity import start_posture as planned_start
    except ImportError:
        planned_start = None
    if planned_start is not None:
        return planned_start(activity, robot)
    s = activity.start
    values = {}
    if getattr(s, "base", None) is not None:
        values = {"crawler_x": s.base.x_m, "crawler_y": s.base.y_m,
                  "crawler_qz": math.radians(s.base.yaw_deg)}  # fmt: skip
    values |= {k: math.radians(v) for k, v in (s.posture_deg or {}).items()}
    values |= dict(s.posture_m or {})
    return robot.q_from_dict(values)


def run(*, config: TeleopRunConfig, meshcat=None, should_stop=None):
    """Open the console in Meshcat and run it; returns a summary dict."""
    from flexdrake.config import write_atomic
    from flexdrake.errors import InputError
    from flexdrake.viz.live import load_live_world
    from flexdrake.viz.teleop import TeleopConfig, TeleopSession
    from flexdrake.viz.teleop_app import TeleopApp

    if config.record and not config.one_part_at_a_time:
        raise InputError("--record needs the one-part-at-a-time rule (a replayable file)")
    if config.record and config.ik:
        raise InputError("--record records console operations; it does not apply to --ik")
    from flexdrake.cli import check_outputs, check_port, check_seconds

    check_port(config.port)
    check_seconds(config.duration_s)
    check_outputs(config.record)  # before the session, whose recording would be lost
    world, env, activity = load_live_world(config.activity, config.environment, config.spec)
    tc = TeleopConfig(config.one_part_at_a_time, config.switch_s, 0.01, config.rate_hz)
    session = TeleopSession(world.robot, start_posture(world, activity), tc)
    if meshcat is None:
        from flexdrake.viz.meshcat_scene import start_meshcat

        meshcat = start_meshcat(config.port or None)
        click.echo(f"Meshcat: {meshcat.web_url()}  (Ctrl-C to stop)", err=True)
    app = TeleopApp(meshcat, world, session, env if env is not None and len(env) else None,
                    ik_mode=config.ik, recording=bool(config.record))  # fmt: skip
    app.run(config.duration_s, should_stop)
    if config.record:
        write_atomic(config.record, session.operations_csv())
    return {
        "operations": len(session.operations),
        "simulated_s": session.duration_s,
        "updates": len(app.update_times),
        "update_rate_hz": app.rate_hz(),
        "min_clearance_m": app.state.min_clearance_m,
        "recorded": config.record,
        "messages": app.messages,
    }


@click.command()
@click.option("--activity", default=None, type=click.Path(), help="Activity YAML.")
@click.option("--environment", multiple=True, type=click.Path(), help="Room file; repeatable.")
@click.option("--spec", default=None, help="Robot spec YAML (without --activity).")
@click.option("--record", default=None, type=click.Path(), help="Operation file to write.")
@click.option("--ik", is_flag=True, help="Interactive IK: move the curve's control points.")
@click.option("--all-parts", is_flag=True, help="Switch the one-part-at-a-time rule off.")
@click.option("--duration", "duration_s", type=float, default=None, help="Seconds to run.")
@click.option("--port", type=int, default=None, help="Meshcat port.")
@click.option("--json", "as_json", is_flag=True, help="Print the session summary as JSON.")
def cli(activity, environment, spec, record, ik, all_parts, duration_s, port, as_json):
    """Drive the robot part by part in Meshcat: a lever per console part (keys in the
    controls panel), at the part's rate, checked against the room at every update."""
    import dataclasses

    given = dict(activity=activity, spec=spec, record=record, duration_s=duration_s, port=port)
    given = {k: v for k, v in given.items() if v is not None}
    if environment:
        given["environment"] = list(environment)
    config = dataclasses.replace(TeleopRunConfig(), ik=ik, one_part_at_a_time=not all_parts,
                                 **given)  # fmt: skip
    out = run(config=config)
    if as_json:
        click.echo(json.dumps(out, indent=1, default=float))
    else:
        click.echo(
            f"{out['operations']} operations, {out['simulated_s']:.2f} s simulated, "
            f"{out['updates']} updates (median {out['update_rate_hz']:.0f} Hz possible)"
        )
