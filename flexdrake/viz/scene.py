"""Drawing in Drake's Meshcat from the robot's own plant and SceneGraph (no second plant).

The robot's illustration geometries are read from ``robot.scene_graph``'s inspector and set
once per body under ``prefix/<body>``; a configuration is then drawn by setting each body's
pose X_WB (from ``robot.plant``), live or as keyframes of a MeshcatAnimation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Colours (RGBA) used throughout the viewer.
ROOM_RGBA = (0.78, 0.75, 0.68, 1.0)
CAD_RGBA = (0.55, 0.62, 0.72, 1.0)
RED = (1.0, 0.05, 0.05, 1.0)
YELLOW = (1.0, 0.85, 0.0, 1.0)
BLUE = (0.1, 0.3, 1.0, 1.0)
TCP_RGBA = (0.0, 0.7, 0.2, 1.0)
HELD_RGBA = (0.55, 0.35, 0.2, 1.0)
#: Display budget of the room (faces): the ``mobile`` preset's.
DISPLAY_FACES = 100_000
#: How much the red / yellow copies of a body's geometry are inflated (scale factor), so
#: that they cover the body's own colours while shown.
HIGHLIGHT_SCALE = 1.03


@dataclass
class BodyGeometry:
    """One body's illustration geometries: shapes and their poses X_BG (4, 4) in the body."""

    name: str
    index: object  # BodyIndex
    shapes: list = field(default_factory=list)
    X_BG: list = field(default_factory=list)
    rgba: list = field(default_factory=list)


def robot_bodies(robot) -> list[BodyGeometry]:
    """The robot's bodies that carry illustration geometry, in body-index order."""
    from pydrake.geometry import Rgba, Role
    from pydrake.multibody.tree import BodyIndex

    plant, inspector = robot.plant, robot.scene_graph.model_inspector()
    out = []
    for b in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(b))
        frame_id = plant.GetBodyFrameIdIfExists(body.index())
        if frame_id is None:
            continue
        gids = inspector.GetGeometries(frame_id, Role.kIllustration)
        if not gids:
            continue
        geo = BodyGeometry(body.name(), body.index())
        for g in gids:
            geo.shapes.append(inspector.GetShape(g))
            geo.X_BG.append(inspector.GetPoseInFrame(g).GetAsMatrix4())
            props = inspector.GetIllustrationProperties(g)
            rgba = Rgba(0.8, 0.8, 0.8, 1.0)
            if props is not None and props.HasProperty("phong", "diffuse"):
                rgba = props.GetProperty("phong", "diffuse")
            geo.rgba.append((rgba.r(), rgba.g(), rgba.b(), rgba.a()))
        out.append(geo)
    return out


def set_robot(meshcat, bodies, prefix: str = "/robot", alpha: float | None = None) -> None:
    """Set every body's geometry under ``prefix/<body>/visual/<i>``; with ``alpha`` all
    colours get that opacity (a ghost)."""
    from pydrake.geometry import Rgba

    for b in bodies:
        for i, (shape, X, rgba) in enumerate(zip(b.shapes, b.X_BG, b.rgba, strict=True)):
            path = f"{prefix}/{b.name}/visual/{i}"
            c = rgba if alpha is None else (*rgba[:3], alpha)
            meshcat.SetObject(path, shape, Rgba(*c))
            meshcat.SetTransform(path, X)


def set_highlight(meshcat, body, path: str, rgba) -> None:
    """An inflated copy of ``body``'s geometry in one colour at ``path`` (hidden), to show
    while the body is in contact (red) or within the margin (yellow)."""
    from pydrake.geometry import Rgba

    for i, (shape, X) in enumerate(zip(body.shapes, body.X_BG, strict=True)):
        p = f"{path}/{i}"
        meshcat.SetObject(p, shape, Rgba(*rgba))
        S = np.array(X, float)
        S[:3, :3] = S[:3, :3] * HIGHLIGHT_SCALE
        meshcat.SetTransform(p, S)
    meshcat.SetProperty(path, "visible", False)


def body_poses(robot, bodies, Q) -> np.ndarray:
    """(m, n_bodies, 4, 4) float: X_WB of each body for each row of Q (m, nq), from the
    robot's own plant."""
    Q = np.atleast_2d(np.asarray(Q, float))
    plant, ctx = robot.plant, robot.plant_context
    out = np.empty((len(Q), len(bodies), 4, 4))
    handles = [plant.get_body(b.index) for b in bodies]
    for k, q in enumerate(Q):
        plant.SetPositions(ctx, q)
        for j, body in enumerate(handles):
            out[k, j] = plant.EvalBodyPoseInWorld(ctx, body).GetAsMatrix4()
    return out


def tcp_poses(robot, Q) -> np.ndarray:
    """(m, 4, 4) float: X_WTcp for each row of Q (m, nq)."""
    Q = np.atleast_2d(np.asarray(Q, float))
    out = np.empty((len(Q), 4, 4))
    for k, q in enumerate(Q):
        robot.set_q(q)
        out[k] = robot.tcp_frame.CalcPoseInWorld(robot.plant_context).GetAsMatrix4()
    return out


def decimate(V: np.ndarray, F: np.ndarray, max_faces: int):
    """(vertices, faces) with at most ``max_faces`` faces, for display only: vertex
    clustering (open3d) on a grid sized from the surface area, refined until within the
    budget. Fast (about 1 s for 10^6 faces) and it always gets there, where quadric
    decimation can stall on subdivided or scanned meshes (fast-simplification stopped at 4.2e5
    of 8.6e5 faces after 150 s on the test field at 10^6 faces); the collision checks always
    use the full room."""
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(V, float)),
        o3d.utility.Vector3iVector(np.asarray(F, np.int32)),
    )
    area = max(mesh.get_surface_area(), 1e-12)
    voxel = math.sqrt(area / (0.5 * max_faces))  # about two faces per grid cell of the surface
    out_V, out_F = np.asarray(V, float), np.asarray(F, np.int64)
    for _ in range(12):
        r = mesh.simplify_vertex_clustering(voxel)
        r.remove_degenerate_triangles()
        n = len(r.triangles)
        if n <= max_faces:
            out_V, out_F = np.asarray(r.vertices), np.asarray(r.triangles, np.int64)
            break
        voxel *= max(1.05, math.sqrt(n / max_faces))
    else:  # a pathological mesh: keep every k-th face (holes, but within the budget)
        out_F = out_F[:: math.ceil(len(out_F) / max_faces)]
    return out_V, out_F


def display_meshes(environment, max_faces: int = DISPLAY_FACES):
    """Yield (name, kind, vertices (n, 3), faces (f, 3)) of every part of ``environment`` (an
    Environment, a World's parts, a dict name -> trimesh, or one trimesh), decimated
    (:func:`decimate`) so that all parts together hold at most ``max_faces``
    faces; each part gets a share of the budget in proportion to its faces."""
    if environment is None:
        return
    if hasattr(environment, "faces") and hasattr(environment, "vertices"):  # one mesh
        parts = [("room", "scan", environment)]
    elif hasattr(environment, "parts") and not callable(environment.parts):  # Environment
        parts = [(p.name, p.kind, p.mesh) for p in environment.parts]
    elif hasattr(environment, "items"):  # name -> mesh (a Scene, a dict)
        parts = [(str(k), "cad", m) for k, m in environment.items()]
    else:  # a World's parts
        parts = [(p.name, getattr(p, "kind", "cad"), p.mesh) for p in environment]
    # smallest parts first: they keep their faces while their share allows, the rest of the
    # budget goes to the larger parts in proportion to their faces
    order = sorted(range(len(parts)), key=lambda i: len(parts[i][2].faces))
    budget, left = max_faces, sum(len(m.faces) for _, _, m in parts)
    out = {}
    for i in order:
        name, kind, mesh = parts[i]
        V = np.asarray(mesh.vertices, float)
        F = np.asarray(mesh.faces, np.int64)
        share = max(budget * len(F) // max(left, 1), 4)
        if len(F) > share:
            V, F = decimate(V, F, share)
        budget -= len(F)
        left -= len(mesh.faces)
        out[i] = (name, kind, V, F)
    for i in range(len(parts)):
        yield out[i]


def set_room(meshcat, environment, prefix: str = "/room", max_faces: int = DISPLAY_FACES):
    """Draw the environment (decimated to ``max_faces``); returns the number of faces drawn."""
    from pydrake.geometry import Rgba

    n = 0
    for name, kind, V, F in display_meshes(environment, max_faces):
        rgba = ROOM_RGBA if kind == "scan" else CAD_RGBA
        meshcat.SetTriangleMesh(
            f"{prefix}/{name}",
            np.ascontiguousarray(V.T, float),
            np.ascontiguousarray(F.T, np.int32),
            Rgba(*rgba),
        )
        n += len(F)
    return n


def set_points(meshcat, path: str, points, rgba=BLUE, point_size: float = 0.03) -> None:
    """Points (n, 3) metres as a Meshcat point cloud."""
    from pydrake.geometry import Rgba
    from pydrake.perception import BaseField, Fields, PointCloud

    P = np.asarray(points, float).reshape(-1, 3)
    cloud = PointCloud(len(P), Fields(BaseField.kXYZs))
    cloud.mutable_xyzs()[:] = P.T
    meshcat.SetObject(path, cloud, point_size, Rgba(*rgba))


def set_line(meshcat, path: str, points, rgba=TCP_RGBA, width: float = 2.0) -> None:
    """A polyline through points (n, 3) metres."""
    from pydrake.geometry import Rgba

    P = np.asarray(points, float).reshape(-1, 3)
    if len(P) >= 2:
        meshcat.SetLine(path, np.ascontiguousarray(P.T), width, Rgba(*rgba))


def set_marker(meshcat, path: str, p_W, radius: float = 0.04, rgba=RED) -> None:
    """A sphere at p_W (3,) metres."""
    from pydrake.geometry import Rgba, Sphere

    meshcat.SetObject(path, Sphere(radius), Rgba(*rgba))
    X = np.eye(4)
    X[:3, 3] = np.asarray(p_W, float).reshape(3)
    meshcat.SetTransform(path, X)
