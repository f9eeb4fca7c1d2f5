"""Building the collision world: :func:`build_world` (defaults < config < explicit
arguments; the scans' rays make the unknown space)."""

from __future__ import annotations

import dataclasses
import os

import numpy as np

from flexdrake.errors import InputError
from flexdrake.world.config import WorldConfig
from flexdrake.world.parts import environment_parts
from flexdrake.world.world import World


def build_world(
    robot=None,
    environment=None,
    margin_m: float | None = None,
    config=None,
    *,
    unit="m",
    placement=None,
    unknown: str | None = None,
    known_free=None,
) -> World:
    """Build the collision world of ``robot`` in ``environment``.

    robot : a :class:`flexdrake.robot.Robot` (used as is: its plant, description and
        cached derived data; nothing is rebuilt), a RobotSpec, or None for the default spec
    environment : see :func:`flexdrake.world.parts.environment_parts` (an Environment, a
        dict of meshes, files, primitives, or a list of them)
    margin_m : safety margin (m); None (default) keeps the config's
    config : :class:`WorldConfig`, or a YAML file of one; None: the defaults
    unit : length unit of environment *files* (m, mm, cm, ft, in)
    placement : a :class:`flexdrake.scans.placement.Placement` (level floor, transform,
        crop) for environment files; the applied transform is in ``world.info()``
    unknown : ``"unsafe"`` (a robot part in space no scanner saw is not free) or ``"free"``
        (today's surfaces-only behaviour, with a warning); None: the config's ``unknown``,
        whose default is unsafe when the environment holds scans with stations
        (``environment.rays``) and nothing otherwise (CAD: outside is free)
    known_free : configurations (k, nq) or one (nq,) whose space (padded by the config's
        ``known_free_clearance_m``) is known free, e.g. the start pose

    Precedence: WorldConfig defaults < ``config`` (file or object) < explicit arguments; an
    argument left unset changes nothing. Raises SpecError for a bad config value.
    """
    from flexdrake.robot import Robot, RobotSpec, build, load_spec

    if isinstance(config, str | os.PathLike):
        config = WorldConfig.load(config)
    elif config is not None and not isinstance(config, WorldConfig):
        raise InputError(
            f"build_world: config is a {type(config).__name__}; expected a "
            "WorldConfig or a YAML file"
        )
    config = dataclasses.replace(config) if config is not None else WorldConfig()
    if margin_m is not None:
        config.margin_m = margin_m
    config.validate()
    config.margin_m = float(config.margin_m)
    if robot is None or isinstance(robot, RobotSpec):
        robot = build(robot or load_spec())
    elif not isinstance(robot, Robot):
        raise InputError(f"build_world: robot is a {type(robot).__name__}; expected a Robot")
    from flexdrake.world import unknown as unk

    parts = environment_parts(environment, unit=unit, placement=placement)
    mode = unk.check_mode(unknown if unknown is not None else (config.unknown or None))
    from flexdrake.occupancy.map import occupancy_map

    # the map of what the scanners saw, from the environment's rays or the scan files it
    # names (none in free mode: unseen space is then treated as empty, with a warning)
    has_rays = bool(getattr(environment, "rays", None))
    occupancy = None
    if mode != "free":
        occupancy = occupancy_map(environment) or unk.rays_of_files(environment, unit, placement)
    free_qs = () if known_free is None else list(np.atleast_2d(np.asarray(known_free, float)))
    world = World(robot, parts, config, occupancy=occupancy, known_free=free_qs)
    if mode == "free" and (has_rays or _scan_files(environment)):
        world.unknown_mode = "free"
        world.warnings.append(
            "unknown='free': space no scanner saw is treated as empty (surfaces only)"
        )
        unk.warn_free_mode()
    elif occupancy is None and mode == "unsafe":
        world.warnings.append(
            "unknown='unsafe' but the environment has no scans with stations: nothing is known "
            "of unseen space (CAD: outside the parts is free)"
        )
    return world


def _scan_files(environment) -> bool:
    """Whether ``environment`` (a path or a list holding paths) names a scan file (not a
    mesh): in ``unknown='free'`` mode its rays are not read, but the warning is still due."""
    from pathlib import Path

    from flexdrake.environment.container import is_mesh_file

    items = environment if isinstance(environment, list | tuple) else [environment]
    files = [Path(f) for f in items if isinstance(f, str | os.PathLike)]
    return any(f.is_file() and not is_mesh_file(f) for f in files)
