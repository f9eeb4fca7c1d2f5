"""The robot, the environment and the collision world of an activity (:func:`load_world`)."""

from __future__ import annotations

from pathlib import Path

_CACHE: dict = {}


def _add_entry(env, activity, i: int, entry) -> None:
    """Add environment entry i to ``env``: a file (a mesh used as it is, a point cloud meshed,
    its scans' rays kept for the unknown space), placed by its unit, level_floor, transform
    and crop (:mod:`flexdrake.scans.placement`)."""
    from flexdrake.scans.placement import Placement

    path = activity.resolve(entry.file, f"environment[{i}].file")
    name = entry.name or path.stem
    if name in env.names:
        name = f"{name}_{i}"
    placement = Placement(
        unit=entry.unit,
        level_floor=bool(entry.level_floor),
        transform=list(entry.transform),
        crop=list(entry.crop),
        force=bool(entry.force),
    )
    env.add_file(path, name=name, placement=placement)


def _key(activity) -> tuple:
    files = []
    for i, e in enumerate(activity.environment):
        p = activity.resolve(e.file, f"environment[{i}].file")
        files.append(
            (
                str(p.resolve()),
                p.stat().st_mtime,
                e.unit,
                e.name,
                e.level_floor,
                tuple(e.transform),
                tuple(e.crop),
                e.force,
            )
        )
    robot = str(activity.resolve(activity.robot, "robot").resolve()) if activity.robot else ""
    st = activity.start
    start = (st.base, sorted(st.posture_deg.items()), sorted(st.posture_m.items()))
    return (tuple(files), robot, float(activity.margin_m), activity.unknown, repr(start))


def load_spec_of(activity):
    """The robot spec of the activity (its ``robot`` file, or the default)."""
    from flexdrake.robot import load_spec

    if activity.robot:
        return load_spec(activity.resolve(activity.robot, "robot"))
    return load_spec()


def start_floor_warning(activity, env) -> str | None:
    """A warning when the crawler's start pose (its tracks at z = 0) floats more than 5 cm
    above the floor found in the scanned parts (RANSAC, :func:`flexdrake.scans.placement.
    find_floor`) or sits below it: the scan is then not in the robot's frame (level it, or
    give a transform). None when it stands on it, or when no part is a scan."""
    import numpy as np

    from flexdrake.errors import FlexdrakeError
    from flexdrake.scans.placement import find_floor, floor_gap_warning

    scans = [p.mesh.vertices for p in env.parts if p.kind == "scan"]
    if not scans:
        return None
    try:
        plane, _, _ = find_floor(np.asarray(np.vstack(scans), float))
    except FlexdrakeError:
        return None  # no floor found: nothing to compare with
    b = activity.start.base
    return floor_gap_warning(np.array([b.x_m, b.y_m, 0.0]), plane, "the crawler's start pose")


def load_world(activity, world_config=None, cache: bool = True):
    """(robot, environment, world) of an :class:`~flexdrake.planning.Activity`.

    Scans are meshed with the default mesher, meshes are used as they are; the world has the
    activity's ``margin_m``. Results are cached per process by the files (and their
    modification times), the robot file and the margin.
    """
    from flexdrake.environment import Environment
    from flexdrake.robot import build
    from flexdrake.world import build_world

    key = _key(activity) if cache and world_config is None else None
    if key is not None and key in _CACHE:
        return _CACHE[key]
    robot = build(load_spec_of(activity))
    env = Environment()
    for i, entry in enumerate(activity.environment):
        _add_entry(env, activity, i, entry)
    from flexdrake.planning.activity import start_posture

    # the robot stands at its start pose, where the scanner could not see: known free
    world = build_world(
        robot,
        env,
        margin_m=activity.margin_m,
        config=world_config,
        unknown=activity.unknown or None,
        known_free=start_posture(activity, robot),
    )
    gap = start_floor_warning(activity, env)
    if gap:
        import warnings

        world.warnings.append(gap)
        warnings.warn(gap, stacklevel=2)
    out = (robot, env, world)
    if key is not None:
        if len(_CACHE) >= 4:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = out
    return out


def resolve_path(base: str | Path, name: str) -> Path:
    """``name`` relative to the folder of ``base`` (a file), or as given when absolute."""
    p = Path(name)
    return p if p.is_absolute() else Path(base).parent / p
