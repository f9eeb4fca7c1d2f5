"""``flexdrake collide``: collision and clearance of configurations from a CSV.

Exit codes: 0 every configuration free; 1 the command ran but a configuration is colliding
or beyond the joint limits (invalid); 2 bad input or usage.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field

import click

from flexdrake.cli import emit
from flexdrake.cli.scan import placement_from_options, placement_options


@dataclass
class CollideOptions:
    """The command's options (see ``flexdrake collide --help``); None keeps the library's."""

    configs: str
    env_files: list[str] = field(default_factory=list)
    unit: str = "m"
    placement: object = None  # flexdrake.scans.placement.Placement
    margin_m: float | None = None
    world_config: str | None = None
    exact: bool = False
    progress: bool = False
    unknown: str | None = None


def run(*, config: CollideOptions):
    """The library call behind the command: :func:`flexdrake.world.configs.collide`."""
    from flexdrake.world.configs import collide

    return collide(
        list(config.env_files),
        config.configs,
        margin_m=config.margin_m,
        exact=config.exact,
        config=config.world_config,
        unit=config.unit,
        progress=config.progress,
        placement=config.placement,
        unknown=config.unknown,
    )


def _clearance(value, bound: bool = False) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{'>=' if bound else ''}{value:.3f}"


@click.command()
@click.option(
    "--env",
    "env_files",
    multiple=True,
    required=True,
    type=click.Path(),
    help="Environment file (mesh OBJ/PLY/STL/GLB, or a scan E57/PLY/PCD/LAS to mesh); repeatable.",
)
@click.option(
    "--configs",
    required=True,
    type=click.Path(),
    help="CSV, one column per position name (angles in rad, or '<name>_deg' in degrees; "
    "lengths in m; optional 'name'); missing columns take the default pose.",
)
@placement_options
@click.option(
    "--margin",
    type=float,
    default=None,
    show_default="the config's, 0.02",
    help="Safety margin, m (overrides --config).",
)
@click.option(
    "--config",
    "world_config",
    type=click.Path(),
    default=None,
    show_default="none: the library's defaults",
    help="WorldConfig YAML (margin_m, grid_m, horizon_m, ...).",
)
@click.option("--exact", is_flag=True, help="Use the exact verifier instead of the fast path.")
@click.option(
    "--force",
    is_flag=True,
    help="Use a file whose extent is implausible for --unit as it is (a warning, not an error).",
)
@click.option(
    "--unknown",
    type=click.Choice(["unsafe", "free"]),
    default=None,
    show_default="unsafe for scans with stations",
    help="Space no scanner saw: 'unsafe' (not free) or 'free' (surfaces only, warned).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
def cli(
    env_files,
    configs,
    unit,
    level_floor,
    transform,
    transform_file,
    crop,
    margin,
    world_config,
    exact,
    force,
    unknown,
    as_json,
):
    """Is each configuration free, colliding or beyond the joint limits (invalid), and what
    are its room and self clearances?

    Exit codes: 0 every configuration free; 1 a configuration colliding or invalid; 2 bad
    input. Example: flexdrake collide --env scans/test_field_small.e57 --configs
    examples/configs.csv"""
    placement = placement_from_options(unit, level_floor, transform, transform_file, crop)
    placement.force = force
    result = run(
        config=CollideOptions(
            configs=configs,
            env_files=list(env_files),
            unit=unit,
            placement=None if placement.is_identity and not force else placement,
            margin_m=margin,
            world_config=world_config,
            exact=exact,
            progress=not as_json and sys.stderr.isatty(),
            unknown=unknown,
        )
    )
    for w in result.warnings:
        click.echo(f"flexdrake: warning: {w}", err=True)
    if as_json:
        emit(json.dumps(result.to_dict(), indent=1))
    else:
        emit(f"{'row':>4} {'status':<10} {'room_m':>8} {'self_m':>8}  contacts / problems")
        for r in result.rows:
            room = _clearance(r["env_clearance_m"])
            own = _clearance(r["self_clearance_m"], r["self_clearance_is_bound"])
            if r["status"] == "invalid":
                what = r["reason"].removeprefix("beyond the joint limits: ")
            else:
                what = ", ".join(f"{k['link']}-{k['other']}" for k in r["contacts"][:4])
            label = f" {r['name']}" if r["name"] else ""
            emit(f"{r['row']:>4} {r['status']:<10} {room:>8} {own:>8}{label}  {what}")
        emit(
            f"{result.n_configs} configuration(s): {result.n_free} free, {result.n_colliding} "
            f"colliding, {result.n_invalid} invalid (margin {result.margin_m} m; room_m and "
            "self_m are lower bounds, '>=' where the self query stops at its horizon; angles "
            "in degrees)"
        )
        if any(r.get("clearance_kind") == "unsigned_distance" for r in result.rows):
            emit(
                "room_m near an open surface (a scan: no inside) is a distance to it, not a "
                "signed clearance; negative: the surface cuts into the robot that deep"
            )
    return result.exit_code
