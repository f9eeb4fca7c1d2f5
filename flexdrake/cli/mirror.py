"""``flexdrake mirror --listen HOST:PORT``: the real robot's joint states (JSON lines over UDP)
shown live in Meshcat with the collision colours (see :mod:`flexdrake.viz.mirror`)."""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field

import click


@dataclass
class MirrorConfig:
    """listen : HOST:PORT to receive on; record : trajectory CSV of the received states
    (written at the end, atomically); activity / environment / spec / margin_m : the room and
    the robot; duration_s : how long to listen (inf: until Ctrl-C); max_states : stop after
    that many states (0: no limit); port : Meshcat's port (0: the first free from 7000)."""

    listen: str = "127.0.0.1:9870"
    record: str = ""
    activity: str = ""
    environment: list[str] = field(default_factory=list)
    spec: str = ""
    margin_m: float | None = None
    duration_s: float = math.inf
    max_states: int = 0
    port: int = 0


def run(*, config: MirrorConfig, meshcat=None, on_ready=None):
    """Listen, mirror and (optionally) record; returns a MirrorResult."""
    from flexdrake.cli import check_outputs, check_port, check_seconds
    from flexdrake.config import write_atomic
    from flexdrake.errors import InputError
    from flexdrake.viz.live import LiveScene, load_live_world
    from flexdrake.viz.mirror import Mirror, open_socket, parse_address, serve

    host, port = parse_address(config.listen)
    check_port(config.port)
    check_seconds(config.duration_s)
    if config.max_states < 0:
        raise InputError(f"--max-states {config.max_states}: expected >= 0 (0: no limit)")
    check_outputs(config.record)  # before the session, whose recording would be lost
    world, env, _ = load_live_world(
        config.activity, config.environment, config.spec, config.margin_m
    )
    if meshcat is None:
        from flexdrake.viz.meshcat_scene import start_meshcat

        meshcat = start_meshcat(config.port or None)
    live = LiveScene(meshcat, world, env if env is not None and len(env) else None)
    mirror = Mirror(live, record=bool(config.record))
    live.update(mirror.q, 0.0)
    sock = open_socket(host, port)
    try:
        if on_ready is not None:
            on_ready(sock.getsockname(), meshcat)
        serve(mirror, sock, config.duration_s, config.max_states or None)
    except KeyboardInterrupt:
        pass
    finally:
        sock.close()
        if config.record:
            write_atomic(config.record, mirror.trajectory_csv())
    return mirror.result(config.record)


@click.command()
@click.option("--listen", required=True, help="HOST:PORT to receive JSON-line states on (UDP).")
@click.option("--record", default=None, type=click.Path(), help="Trajectory CSV to write.")
@click.option("--activity", default=None, type=click.Path(), help="Activity YAML (room, robot).")
@click.option("--environment", multiple=True, type=click.Path(), help="Room file; repeatable.")
@click.option("--spec", default=None, help="Robot spec YAML (without --activity).")
@click.option("--margin", "margin_m", type=float, default=None, help="Safety margin, m.")
@click.option("--duration", "duration_s", type=float, default=None, help="Seconds to listen.")
@click.option("--max-states", type=int, default=None, help="Stop after this many states.")
@click.option("--port", type=int, default=None, help="Meshcat port.")
@click.option("--json", "as_json", is_flag=True, help="Print the session summary as JSON.")
def cli(listen, record, activity, environment, spec, margin_m, duration_s, max_states, port,
        as_json):  # fmt: skip
    """Mirror the real robot live in Meshcat from JSON lines over UDP:
    {"t": 12.34, "q": {"swing1": 0.1, ...}}."""
    import dataclasses

    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(levelname)s: %(message)s")
    given = dict(listen=listen, record=record, activity=activity, spec=spec, margin_m=margin_m,
                 duration_s=duration_s, max_states=max_states, port=port)  # fmt: skip
    if environment:
        given["environment"] = list(environment)
    config = dataclasses.replace(
        MirrorConfig(), **{k: v for k, v in given.items() if v is not None}
    )

    def ready(addr, meshcat):
        click.echo(f"listening on udp://{addr[0]}:{addr[1]}; Meshcat: {meshcat.web_url()}",
                   err=True)  # fmt: skip

    res = run(config=config, on_ready=ready)
    d = res.to_dict()
    if as_json:
        click.echo(json.dumps(d, indent=1))
    else:
        click.echo(
            f"{d['states']} states in {d['datagrams']} datagrams, {d['drawn']} drawn, bad: "
            f"{d['bad'] or 0}, latency median {d['latency_median_ms'] or float('nan'):.2f} ms, "
            f"{d['warnings']} clearance warning(s), {d['invalid']} state(s) beyond the limits"
        )
        if d["reason"]:
            click.echo(f"flexdrake: {d['status']}: {d['reason']}", err=True)
    click.get_current_context().exit(res.exit_code)
