"""CAD scenes for the virtual scanner: named watertight parts in world (z = 0 floor, metres),
and the reference test field.

The test field (centred on the origin) is a 5 m x 5 m area, x and y in [-2.5, 2.5], enclosed
by thin partitions 2.0-2.5 m high with a 1 m door gap in the south wall (y = -2.5) and a
partition stub from the west wall, a 6 m x 6 m floor slab (top at z = 0), five pipes
(horizontal and vertical, 50-200 mm diameter), a hand-wheel valve on a pipe, a cone of
rubble (base diameter 0.278 m) and an 80 cm x 80 cm marker square on the floor. The middle
(|x| < 1, |y| < 0.7) is free for the robot.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from flexdrake.errors import ScanError

#: Test-field constants (metres).
FIELD_HALF_M = 2.5
WALL_THICKNESS_M = 0.1
RUBBLE_BASE_DIAMETER_M = 0.278
RUBBLE_HEIGHT_M = 0.12
RUBBLE_CENTRE_W = (-1.0, -1.6)
MARKER_SIZE_M = 0.8
MARKER_THICKNESS_M = 0.002
MARKER_CENTRE_W = (1.2, -1.2)
DOOR_X_M = (0.3, 1.3)
#: Default scanner stations (tripod 1.5 m high) inside the field.
DEFAULT_STATIONS = ((-1.5, -1.0, 1.5), (1.6, 0.3, 1.5), (-0.3, 1.7, 1.5))

# RGB in [0, 1] and a reflectance (albedo) per part kind, for simulated colour and intensity.
_APPEARANCE = {
    "floor": ((0.55, 0.55, 0.52), 0.45),
    "wall": ((0.80, 0.78, 0.72), 0.70),
    "pipe": ((0.60, 0.62, 0.66), 0.55),
    "valve": ((0.75, 0.12, 0.10), 0.35),
    "rubble": ((0.45, 0.38, 0.30), 0.30),
    "marker": ((0.95, 0.85, 0.10), 0.90),
    "ceiling": ((0.85, 0.85, 0.82), 0.70),
    "partition": ((0.78, 0.76, 0.70), 0.70),
    "tank": ((0.50, 0.58, 0.62), 0.50),
    "cabinet": ((0.35, 0.45, 0.55), 0.45),
}


class Scene(dict):
    """Named parts: ``name -> trimesh.Trimesh`` in world, metres. A dict with helpers."""

    def combined(self):
        """All parts as one ``trimesh.Trimesh`` (faces in part order)."""
        import trimesh

        if not self:
            raise ScanError("scene: no parts")
        return trimesh.util.concatenate(list(self.values()))

    def appearance(self, name: str) -> tuple[tuple[float, float, float], float]:
        """(rgb in [0, 1], reflectance in [0, 1]) of a part, by its name's prefix."""
        kind = name.split("_")[0]
        return _APPEARANCE.get(kind, ((0.7, 0.7, 0.7), 0.5))

    def bounds(self) -> np.ndarray:
        """(2, 3) float, metres: the axis-aligned bounds of all parts."""
        b = np.array([m.bounds for m in self.values()])
        return np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def _box(lo, hi):
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=_translation((lo + hi) / 2))


def _translation(p):
    X = np.eye(4)
    X[:3, 3] = p
    return X


def _pipe(a, b, diameter, sections=32):
    import trimesh

    return trimesh.creation.cylinder(radius=diameter / 2, segment=[a, b], sections=sections)


def test_field_scene() -> Scene:
    """The reference test field (see the module docstring); every part is watertight."""
    import trimesh

    h, t = FIELD_HALF_M, WALL_THICKNESS_M
    s = Scene()
    s["floor"] = _box([-3.0, -3.0, -0.2], [3.0, 3.0, 0.0])
    s["wall_0"] = _box([-h - t, h, 0], [h + t, h + t, 2.4])  # north
    s["wall_1"] = _box([h, -h, 0], [h + t, h, 2.2])  # east
    s["wall_2"] = _box([-h - t, -h, 0], [-h, h, 2.5])  # west
    s["wall_3"] = _box([-h - t, -h - t, 0], [DOOR_X_M[0], -h, 2.0])  # south, west of the door
    s["wall_4"] = _box([DOOR_X_M[1], -h - t, 0], [h + t, -h, 2.0])  # south, east of the door
    s["wall_5"] = _box([-h, 0.9, 0], [-1.3, 1.0, 2.0])  # partition stub from the west wall
    s["pipe_0"] = _pipe([-2.0, 2.3, 1.8], [2.0, 2.3, 1.8], 0.100)  # horizontal along x
    s["pipe_1"] = _pipe([2.25, 2.25, 0.0], [2.25, 2.25, 2.2], 0.080)  # vertical, NE corner
    s["pipe_2"] = _pipe([-2.25, -2.2, 0.4], [-2.25, 0.7, 0.4], 0.200)  # low, along y, west
    s["pipe_3"] = _pipe([2.2, -1.5, 0.0], [2.2, -1.5, 2.0], 0.050)  # small-bore vertical
    s["pipe_4"] = _pipe([2.35, -2.2, 1.2], [2.35, 1.8, 1.2], 0.060)  # small-bore along y, east
    # hand-wheel valve on top of pipe_2: a stem through the centre of a torus rim
    stem_xy, top = (-2.25, -0.5), 0.5
    wheel = trimesh.creation.torus(major_radius=0.12, minor_radius=0.012, major_sections=48)
    wheel.apply_translation([stem_xy[0], stem_xy[1], top + 0.25])
    stem = _pipe([stem_xy[0], stem_xy[1], top - 0.01], [stem_xy[0], stem_xy[1], top + 0.25], 0.03)
    s["valve"] = trimesh.util.concatenate([stem, wheel])
    cone = trimesh.creation.cone(
        radius=RUBBLE_BASE_DIAMETER_M / 2, height=RUBBLE_HEIGHT_M, sections=64
    )
    cone.apply_translation([*RUBBLE_CENTRE_W, 0.0])
    s["rubble"] = cone
    mx, my, half = *MARKER_CENTRE_W, MARKER_SIZE_M / 2
    s["marker"] = _box([mx - half, my - half, 0.0], [mx + half, my + half, MARKER_THICKNESS_M])
    return s


def write_scene(path: str | os.PathLike, scene: Scene) -> Path:
    """Save a scene keeping part names: ``.glb`` (one named node per part) or a folder
    (no suffix: one ``<name>.ply`` per part). Atomic per file. Returns the path."""
    import trimesh

    from flexdrake.config import write_atomic

    path = Path(path)
    if not scene:
        raise ScanError(f"{path}: scene has no parts to write")
    if path.suffix.lower() == ".glb":
        ts = trimesh.Scene()
        for name, mesh in scene.items():
            ts.add_geometry(mesh, geom_name=name, node_name=name)
        return write_atomic(path, ts.export(file_type="glb"))
    if path.suffix:
        raise ScanError(f"{path}: scene format {path.suffix!r} unknown (use .glb or a folder)")
    path.mkdir(parents=True, exist_ok=True)
    for name, mesh in scene.items():
        write_atomic(path / f"{name}.ply", mesh.export(file_type="ply"))
    return path


def read_scene(path: str | os.PathLike) -> Scene:
    """Load a scene written by :func:`write_scene` (a .glb or a folder of .ply/.obj/.stl)."""
    import trimesh

    path = Path(path)
    if not path.exists():
        raise ScanError(f"{path}: scene not found")
    scene = Scene()
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".ply", ".obj", ".stl"))
        if not files:
            raise ScanError(f"{path}: folder holds no .ply/.obj/.stl parts")
        for f in files:
            scene[f.stem] = trimesh.load(str(f), force="mesh")
        return scene
    try:
        loaded = trimesh.load(str(path))
    except Exception as exc:
        raise ScanError(f"{path}: not a readable scene ({type(exc).__name__}: {exc})") from exc
    if isinstance(loaded, trimesh.Trimesh):
        scene[path.stem] = loaded
        return scene
    for node in loaded.graph.nodes_geometry:
        X, geom = loaded.graph[node]
        mesh = loaded.geometry[geom].copy()
        mesh.apply_transform(X)
        scene[node] = mesh
    if not scene:
        raise ScanError(f"{path}: scene holds no meshes")
    return scene
