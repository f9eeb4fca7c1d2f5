"""The :class:`Environment`: an ordered collection of named parts (scan meshes, CAD objects and
primitives), all in world coordinates and metres."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError, SpecError

KINDS = ("scan", "cad", "primitive")
#: Extensions read as meshes; ``.ply`` is a mesh only when it has faces.
MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".off", ".ply")


def is_mesh_file(path) -> bool:
    """Whether ``path`` holds a triangle mesh (OBJ/STL/GLB/glTF/OFF, or a PLY with faces)
    rather than a point cloud."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix != ".ply":
        return suffix in MESH_SUFFIXES
    from flexdrake.scans.readers import ply_header

    header = ply_header(path)
    return any(el[0] == "face" and el[1] > 0 for el in header["elements"])


@dataclasses.dataclass
class EnvPart:
    """One named part.

    name : str, unique in its environment
    mesh : trimesh.Trimesh, vertices in metres, world frame
    kind : ``scan`` (meshed from a scan), ``cad`` (a mesh file or object) or ``primitive``
    source : where it came from (file, ``box``, ...)
    X_applied : (4, 4) float, the rigid transform applied to the source's coordinates (after
        the unit scale) to bring them into the world frame: ``p_W = X_applied @ p_source``
        (identity unless placed or moved)
    placement : what :mod:`flexdrake.scans.placement` did (``unit``, ``level_floor``,
        ``floor_height_m``, ``transform``, ``crop``, ...); empty when not placed
    """

    name: str
    mesh: object
    kind: str
    source: str = ""
    X_applied: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    placement: dict = dataclasses.field(default_factory=dict)


def _pose(X_WP) -> np.ndarray:
    if X_WP is None:
        return np.eye(4)
    if hasattr(X_WP, "GetAsMatrix4"):
        X_WP = X_WP.GetAsMatrix4()
    X = np.asarray(X_WP, dtype=float)
    if X.shape != (4, 4) or not np.isfinite(X).all():
        raise SpecError(f"X_WP: expected a finite 4x4 matrix or RigidTransform, got {X.shape}")
    R = X[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise SpecError("X_WP: the rotation block is not a proper rotation matrix")
    return X


def _positive(name: str, **values) -> None:
    for field, v in values.items():
        arr = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.isfinite(arr).all() or (arr <= 0).any():
            raise SpecError(f"primitive {name!r}: {field} must be positive metres, got {v!r}")


class Environment:
    """An ordered collection of named parts; :meth:`combined` gives one mesh with the part of
    each face."""

    def __init__(self, parts: list[EnvPart] | None = None):
        self._parts: list[EnvPart] = []
        #: the scans' rays: (cloud, station (3,) m) of every scan with a station, kept by
        #: :meth:`add_rays`; the collision world makes the occupancy map of what the scanners
        #: saw from them (:func:`flexdrake.occupancy.map.occupancy_map`). Empty: CAD only
        self.rays: list = []
        #: the occupancy map's settings (:class:`flexdrake.occupancy.map.OccupancyConfig`;
        #: None: its defaults)
        self.ray_config = None
        for p in parts or []:
            self._add(p)

    def add_rays(self, clouds, stations=None, config=None) -> int:
        """Keep the rays of ``clouds`` (PointClouds, world frame, m), each from its own
        ``scanner_position_W`` or from ``stations`` (k, 3) m, one per cloud, for the
        occupancy map of what the scanners saw (known free / occupied / unknown: no-return
        rays, ``miss_directions``, clear space too), which the collision world makes.
        Clouds without a station are skipped; ``config``: the map's settings. Returns the
        number of points whose rays were kept."""
        n = 0
        for i, c in enumerate(clouds):
            s = c.scanner_position_W if stations is None else np.asarray(stations[i], float)
            if s is None:
                continue
            self.rays.append((c, np.asarray(s, float).reshape(3)))
            n += len(c.points)
        if config is not None:
            self.ray_config = config
        return n

    # -- building -----------------------------------------------------------------------------
    def _add(self, part: EnvPart) -> EnvPart:
        import trimesh

        if not isinstance(part.name, str) or not part.name:
            raise SpecError(
                f"environment part name: expected a non-empty string, got {part.name!r}"
            )
        if part.name in self.names:
            raise SpecError(f"environment part {part.name!r}: the name is already used")
        if part.kind not in KINDS:
            raise SpecError(f"environment part {part.name!r}: kind {part.kind!r} not in {KINDS}")
        if not isinstance(part.mesh, trimesh.Trimesh) or len(part.mesh.faces) == 0:
            raise InputError(f"environment part {part.name!r}: expected a non-empty triangle mesh")
        if not np.isfinite(part.mesh.vertices).all():
            raise InputError(f"environment part {part.name!r}: mesh has NaN/inf vertices")
        self._parts.append(part)
        return part

    def add_mesh(self, name: str, mesh, kind: str = "cad", source: str = "") -> EnvPart:
        """Add a trimesh mesh (metres, world frame) as part ``name``."""
        return self._add(EnvPart(name, mesh, kind, source or "mesh"))

    def add_file(
        self,
        path,
        name: str | None = None,
        unit: str = "m",
        method: str = "paper",
        config=None,
        kind: str | None = None,
        placement=None,
        rays: bool = True,
        force: bool = False,
    ) -> EnvPart:
        """Add a file: a mesh file (OBJ/STL/GLB/glTF/OFF, PLY with faces) is loaded with
        trimesh (kind ``cad`` unless ``kind`` says otherwise, e.g. ``scan`` for the output of
        ``flexdrake mesh``); a point cloud file (E57, LAS/LAZ, PCD, XYZ/PTS, PLY without
        faces) is meshed with :func:`flexdrake.environment.mesh_cloud` (kind ``scan``).
        ``name`` defaults to the file's stem. ``placement`` (a
        :class:`flexdrake.scans.placement.Placement`; its ``unit`` replaces ``unit``) puts
        the file into the world frame first (level floor, transform, crop); the part records
        ``X_applied`` and the placement info. With ``rays``, the scans' rays (from their
        stations, where the format keeps them, placed the same way) also go into
        :attr:`occupancy`. A file whose extent is implausible for its unit (a millimetre scan
        read as metres: :func:`flexdrake.scans.units.check_extent`) raises InputError unless
        ``force`` (or ``placement.force``)."""
        from flexdrake import scans
        from flexdrake.scans.units import strict_extent

        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: file not found")
        if path.stat().st_size == 0:
            raise InputError(f"{path}: file is empty")
        name = name or path.stem
        is_mesh = is_mesh_file(path)
        X, info = np.eye(4), {}
        if placement is not None:
            import dataclasses as dc

            from flexdrake.scans.placement import apply_placement_mesh

            placement.validate()
            unit = placement.unit
            force = force or bool(placement.force)
            here = dc.replace(placement, unit="m")
        if is_mesh:
            with strict_extent(force):
                mesh = scans.read_mesh(path, unit=unit)
            if placement is not None:
                mesh, X, info = apply_placement_mesh(mesh, here)
            return self._add(EnvPart(name, mesh, kind or "cad", str(path), X, info))
        from flexdrake.environment.mesher import mesh_cloud

        with strict_extent(force):
            clouds = scans.read_scans(path, unit=unit)
        if placement is not None:
            from flexdrake.scans.placement import apply_placement_many

            clouds, X, info = apply_placement_many(clouds, here)
        if rays:
            self.add_rays(clouds)
        from flexdrake.scans.cloud import concatenate

        cloud = clouds[0] if len(clouds) == 1 else concatenate(clouds, source=path.name)
        result = mesh_cloud(cloud, method=method, config=config)
        if not result.ok:
            raise InputError(f"{path}: meshing failed: {result.reason}")
        return self._add(EnvPart(name, result.mesh, kind or "scan", str(path), X, info))

    def add_box(self, name: str, size, X_WP=None) -> EnvPart:
        """A box of ``size`` (3,) metres (full extents), centred at the pose X_WP (4, 4)."""
        import trimesh

        _positive(name, size=size)
        size = np.asarray(size, dtype=float).reshape(3)
        mesh = trimesh.creation.box(extents=size, transform=_pose(X_WP))
        return self._add(EnvPart(name, mesh, "primitive", f"box {size.tolist()}"))

    def add_cylinder(
        self, name: str, radius: float, length: float, X_WP=None, sections: int = 32
    ) -> EnvPart:
        """A cylinder along the z axis of the pose X_WP, centred at its origin (metres)."""
        import trimesh

        _positive(name, radius=radius, length=length)
        mesh = trimesh.creation.cylinder(
            radius=float(radius), height=float(length), sections=sections, transform=_pose(X_WP)
        )
        return self._add(EnvPart(name, mesh, "primitive", f"cylinder r={radius} l={length}"))

    def add_sphere(self, name: str, radius: float, X_WP=None, subdivisions: int = 3) -> EnvPart:
        """A sphere (icosphere) of ``radius`` metres centred at the origin of X_WP."""
        import trimesh

        _positive(name, radius=radius)
        mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=float(radius))
        mesh.apply_transform(_pose(X_WP))
        return self._add(EnvPart(name, mesh, "primitive", f"sphere r={radius}"))

    # -- queries ------------------------------------------------------------------------------
    @property
    def parts(self) -> list[EnvPart]:
        return list(self._parts)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self._parts]

    def __len__(self) -> int:
        return len(self._parts)

    def __getitem__(self, name: str) -> EnvPart:
        for p in self._parts:
            if p.name == name:
                return p
        raise KeyError(f"environment has no part {name!r} (parts: {self.names})")

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float, metres: min and max corner of all parts."""
        if not self._parts:
            raise InputError("environment is empty: no bounds")
        b = np.array([p.mesh.bounds for p in self._parts])
        return np.stack([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])

    def combined(self):
        """All parts as one trimesh.Trimesh; ``face_attributes["part"]`` (f,) int is the index
        of each face's part in :attr:`names` (also in ``metadata["part_names"]``)."""
        import trimesh

        if not self._parts:
            raise InputError("environment is empty: nothing to combine")
        verts, faces, part, offset = [], [], [], 0
        for i, p in enumerate(self._parts):
            verts.append(np.asarray(p.mesh.vertices, dtype=float))
            faces.append(np.asarray(p.mesh.faces, dtype=np.int64) + offset)
            part.append(np.full(len(p.mesh.faces), i, dtype=np.int64))
            offset += len(p.mesh.vertices)
        mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
        mesh.face_attributes["part"] = np.concatenate(part)
        mesh.metadata["part_names"] = self.names
        return mesh

    def transformed(self, X_AW) -> Environment:
        """A copy with every part moved by X_AW (4, 4) (this environment expressed in A)."""
        X = _pose(X_AW)
        out = Environment()
        for p in self._parts:
            m = p.mesh.copy()
            m.apply_transform(X)
            out._add(EnvPart(p.name, m, p.kind, p.source, X @ p.X_applied, dict(p.placement)))
        return out

    # -- files --------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write a GLB with one named node per part; kinds and sources go in the scene's
        extras. Written atomically (temporary file and rename). Vertices are stored as
        float32 (glTF), i.e. to about 1e-7 of the coordinates."""
        import trimesh

        from flexdrake.config import write_atomic

        path = Path(path)
        if path.suffix.lower() != ".glb":
            raise SpecError(f"{path}: an environment is saved as .glb")
        if not self._parts:
            raise InputError("environment is empty: nothing to save")
        scene = trimesh.Scene()
        for p in self._parts:
            scene.add_geometry(p.mesh, geom_name=p.name, node_name=p.name)
        from flexdrake.results import jsonable

        scene.metadata["flexdrake_parts"] = [
            {
                "name": p.name,
                "kind": p.kind,
                "source": p.source,
                "X_applied": np.asarray(p.X_applied, dtype=float).tolist(),
                "placement": jsonable(p.placement),
            }
            for p in self._parts
        ]
        return write_atomic(path, scene.export(file_type="glb"))

    @classmethod
    def load(cls, path: str | os.PathLike) -> Environment:
        """Read an environment written by :meth:`save` (a GLB from elsewhere loads too: each
        geometry becomes a ``cad`` part named after it)."""
        import trimesh

        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: file not found")
        if path.stat().st_size == 0:
            raise InputError(f"{path}: file is empty")
        try:
            scene = trimesh.load(str(path), force="scene")
        except Exception as exc:
            raise InputError(f"{path}: not a readable GLB ({type(exc).__name__}: {exc})") from exc
        info = {d["name"]: d for d in scene.metadata.get("flexdrake_parts", [])}
        order = list(info) or list(scene.graph.nodes_geometry)
        env = cls()
        for name in order:
            if name not in scene.graph.nodes_geometry:
                raise InputError(f"{path}: part {name!r} listed but missing from the scene")
            X, geom = scene.graph[name]
            mesh = scene.geometry[geom].copy()
            mesh.apply_transform(X)
            d = info.get(name, {})
            X = np.asarray(d.get("X_applied", np.eye(4)), dtype=float)
            if X.shape != (4, 4):
                raise InputError(f"{path}: part {name!r}: X_applied is not a 4x4 matrix")
            part = EnvPart(
                name,
                mesh,
                d.get("kind", "cad"),
                d.get("source", str(path)),
                X,
                dict(d.get("placement") or {}),
            )
            env._add(part)
        if not env._parts:
            raise InputError(f"{path}: holds no mesh parts")
        return env
