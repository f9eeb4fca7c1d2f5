"""The environment as the world sees it: named triangle meshes with a sign rule.

:func:`environment_parts` accepts any mix of: an :class:`flexdrake.environment.Environment`
(or anything with ``.parts`` of objects with ``name``, ``mesh``, ``kind``, ``source``), a
``dict`` name -> ``trimesh.Trimesh`` (e.g. :func:`flexdrake.scans.virtual.test_field_scene`),
a single ``trimesh.Trimesh``, a file path (OBJ/PLY/STL/GLB/..., or a point cloud that the
environment package meshes), a :class:`Primitive`, or a list of these.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError, ScanError


@dataclass
class WorldPart:
    """name : unique; mesh : trimesh.Trimesh (world, m); kind : scan/cad/primitive;
    sign : solid (closed, outward), hollow (closed, inward: a room shell) or surface (open);
    X_applied : (4, 4) the placement applied to the file's mesh (None: none), placement its
    info (floor found, ...)."""

    name: str
    mesh: object
    kind: str = "cad"
    source: str = ""
    sign: str = "surface"
    X_applied: np.ndarray | None = None
    placement: dict | None = None


@dataclass
class Primitive:
    """A named primitive: ``kind`` box (dims = full size xyz), cylinder (radius, length along
    the pose's z) or sphere (radius,); ``X_WP`` (4, 4) pose, default identity."""

    name: str
    kind: str
    dims: tuple[float, ...]
    X_WP: np.ndarray | None = None

    def mesh(self):
        import trimesh

        X = np.eye(4) if self.X_WP is None else np.asarray(self.X_WP, float)
        d = np.asarray(self.dims, float).reshape(-1)
        if not np.isfinite(d).all() or (d <= 0).any():
            raise InputError(f"primitive {self.name!r}: dims {self.dims!r} must be positive m")
        if self.kind == "box":
            return trimesh.creation.box(extents=d[:3], transform=X)
        if self.kind == "cylinder":
            return trimesh.creation.cylinder(radius=d[0], height=d[1], sections=64, transform=X)
        if self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=4, radius=d[0])
            return m.apply_transform(X)
        raise InputError(f"primitive {self.name!r}: kind {self.kind!r} not box/cylinder/sphere")


def sign_rule(mesh) -> str:
    """``solid`` / ``hollow`` for a closed, consistently wound mesh (by the sign of its
    volume), else ``surface``. Closed and consistently wound: every directed edge occurs
    once, and so does its reverse (each edge has two faces, on opposite turns), as trimesh's
    ``is_watertight and is_winding_consistent``, compiled (a tenth of trimesh's time at 10^6
    faces in numpy, less again compiled); trimesh decides meshes with degenerate edges."""
    from flexdrake.world.lattice_kernels import closed_and_wound, volume6

    F = np.asarray(mesh.faces, np.int64)
    if len(F) == 0:
        return "surface"
    E = F[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    if np.any(E[:, 0] == E[:, 1]):
        try:
            closed = bool(mesh.is_watertight and mesh.is_winding_consistent)
        except Exception:
            closed = False
    else:  # compiled (:func:`.lattice_kernels.closed_and_wound`)
        closed = bool(closed_and_wound(np.ascontiguousarray(F), int(F.max()) + 1))
    if not closed:
        return "surface"
    volume = volume6(np.ascontiguousarray(mesh.vertices, float), np.ascontiguousarray(F)) / 6.0
    return "solid" if volume > 0 else "hollow"


def _check_mesh(name: str, mesh, source: str):
    import trimesh

    if not isinstance(mesh, trimesh.Trimesh):
        raise InputError(f"environment part {name!r} ({source}): expected a trimesh.Trimesh")
    if len(mesh.faces) == 0:
        raise ScanError(f"environment part {name!r} ({source}): the mesh has no triangles")
    if not np.isfinite(np.asarray(mesh.vertices)).all():
        raise InputError(f"environment part {name!r} ({source}): NaN/inf vertices")


def _scaled(parts: list[WorldPart], scale: float) -> list[WorldPart]:
    if scale != 1.0:
        for p in parts:
            p.mesh = p.mesh.copy()
            p.mesh.apply_scale(scale)
    return parts


def _placed(parts: list[WorldPart], placement) -> list[WorldPart]:
    """Each part's mesh put into the world frame by ``placement`` (level floor, transform,
    crop; already in metres); the applied X (4, 4) is kept in ``part.X_applied``."""
    import dataclasses

    from flexdrake.scans.placement import apply_placement_mesh

    rest = dataclasses.replace(placement, unit="m")
    out = []
    for p in parts:
        mesh, X, info = apply_placement_mesh(p.mesh, rest)
        if len(mesh.faces) == 0:
            continue  # cropped away
        out.append(WorldPart(p.name, mesh, p.kind, p.source, p.sign, X, info))
    if not out:
        raise ScanError(f"environment: nothing is left after the placement {placement}")
    return out


def _load_file(path: Path, unit: str = "m", placement=None) -> list[WorldPart]:
    parts = _read_file(path, unit, force=bool(getattr(placement, "force", False)))
    if placement is not None and not placement.is_identity:
        parts = _placed(parts, placement)
    return parts


def _read_file(path: Path, unit: str = "m", force: bool = False) -> list[WorldPart]:
    from flexdrake.scans.units import unit_scale

    scale = unit_scale(unit)
    if not path.is_file():
        raise InputError(f"{path}: environment file not found")
    if path.stat().st_size == 0:
        raise ScanError(f"{path}: environment file is empty")
    try:
        from flexdrake.environment import Environment
    except ImportError:  # the environment package is optional here
        Environment = None
    if Environment is not None and path.suffix.lower() == ".glb":
        return _scaled(_from_parts(Environment.load(path).parts), scale)
    if Environment is not None:
        env = Environment()
        env.add_file(path, unit=unit, force=force)
        return _from_parts(env.parts)
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="mesh")
    except Exception as exc:
        raise ScanError(f"{path}: not a readable mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ScanError(f"{path}: holds no triangles")
    return _scaled([WorldPart(path.stem, loaded, "cad", str(path))], scale)


def _from_parts(parts) -> list[WorldPart]:
    return [
        WorldPart(p.name, p.mesh, getattr(p, "kind", "cad"), getattr(p, "source", ""))
        for p in parts
    ]


def environment_parts(environment, unit: str = "m", placement=None) -> list[WorldPart]:
    """Normalise ``environment`` (see the module docstring) to a list of :class:`WorldPart`
    with unique names and a sign rule each. ``None`` or ``[]``: no parts.

    unit : length unit of the *files* among them (m, mm, cm, ft, in; see
        :mod:`flexdrake.scans.units`); meshes and primitives given as objects are in metres.
    placement : a :class:`flexdrake.scans.placement.Placement` for the files (its unit, when
        not m, replaces ``unit``): level floor, transform, crop, applied to each file's parts."""
    if placement is not None:
        placement.validate()
        if str(placement.unit).lower() != "m":
            unit = placement.unit
    import trimesh

    items = environment if isinstance(environment, list | tuple) else [environment]
    out: list[WorldPart] = []
    for item in items:
        if item is None:
            continue
        if isinstance(item, str | os.PathLike):
            out += _load_file(Path(item), unit, placement)
        elif isinstance(item, Primitive):
            out.append(WorldPart(item.name, item.mesh(), "primitive", item.kind))
        elif isinstance(item, WorldPart):
            out.append(item)
        elif isinstance(item, trimesh.Trimesh):
            out.append(WorldPart(f"part_{len(out)}", item, "cad", "mesh"))
        elif isinstance(item, dict):
            for name, mesh in item.items():
                out.append(WorldPart(str(name), mesh, "cad", "dict"))
        elif hasattr(item, "parts"):
            out += _from_parts(item.parts)
        else:
            raise InputError(
                f"environment: cannot use a {type(item).__name__}; expected a path, a "
                "trimesh.Trimesh, a dict of them, a Primitive or an Environment"
            )
    seen = set()
    for p in out:
        _check_mesh(p.name, p.mesh, p.source)
        if p.name in seen:
            raise InputError(f"environment: part name {p.name!r} is used twice")
        seen.add(p.name)
        p.sign = sign_rule(p.mesh)
    return out
