"""The robot, the environment and the collision world of an activity (:func:`load_world`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flexdrake.errors import SpecError

_CACHE: dict = {}


def _transform_matrix(values, where: str) -> np.ndarray:
    v = [float(x) for x in values]
    if len(v) == 4:
        x, y, z, yaw = v
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        X = np.eye(4)
        X[:2, :2] = [[c, -s], [s, c]]
        X[:3, 3] = [x, y, z]
        return X
    if len(v) == 16:
        return np.asarray(v, float).reshape(4, 4)
    raise SpecError(f"{where}.transform = {values!r}: expected X Y Z YAW_DEG or 16 numbers")


def _placement_module():
    try:
        from flexdrake.scans import placement
    except ImportError:
        return None
    return placement


def _add_entry(env, activity, i: int, entry) -> None:
    """Add environment entry i to ``env``: a file, meshed when it is a point cloud, placed by
    its level_floor / transform / crop."""
    from flexdrake import scans
    from flexdrake.environment.container import MESH_SUFFIXES

    where = f"{activity.where}: environment[{i}]"
    path = activity.resolve(entry.file, f"environment[{i}].file")
    name = entry.name or path.stem
    if name in env.names:
        name = f"{name}_{i}"
    placed = entry.level_floor or entry.crop or entry.transform
    if not placed:
        env.add_file(path, name=name, unit=entry.unit)
        return
    placement = _placement_module()
    if placement is not None:
        suffix = path.suffix.lower()
        is_mesh = suffix in MESH_SUFFIXES
        if suffix == ".ply":
            from flexdrake.scans.readers import ply_header

            header = ply_header(path)
            is_mesh = any(el[0] == "face" and el[1] > 0 for el in header["elements"])
        pl = placement.Placement(
            unit=entry.unit,
            level_floor=bool(entry.level_floor),
            transform=list(entry.transform),
            crop=list(entry.crop),
        )
        if is_mesh:
            mesh = scans.read_mesh(path, unit="m")
            mesh = placement.apply_placement_mesh(mesh, pl)[0]
            env.add_mesh(name, mesh, kind="cad", source=str(path))
            return
        from flexdrake.environment import mesh_cloud

        cloud = placement.read_placed(path, pl)[0]
        res = mesh_cloud(cloud)
        if res.status != "ok":
            raise SpecError(f"{where}: {path}: meshing failed: {res.reason}")
        env.add_mesh(name, res.mesh, kind="scan", source=str(path))
        return
    if entry.level_floor or entry.crop:
        raise SpecError(
            f"{where}: level_floor / crop need flexdrake.scans.placement (not installed yet); "
            "use transform: [X, Y, Z, YAW_DEG]"
        )
    env.add_file(path, name=name, unit=entry.unit)
    part = env[name]
    part.mesh.apply_transform(_transform_matrix(entry.transform, where))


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
            )
        )
    robot = str(activity.resolve(activity.robot, "robot").resolve()) if activity.robot else ""
    return (tuple(files), robot, float(activity.margin_m))


def load_spec_of(activity):
    """The robot spec of the activity (its ``robot`` file, or the default)."""
    from flexdrake.robot import load_spec

    if activity.robot:
        return load_spec(activity.resolve(activity.robot, "robot"))
    return load_spec()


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
    world = build_world(robot, env, margin_m=activity.margin_m, config=world_config)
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
