"""A robot (and optional environment meshes) in Drake's Meshcat, live or as a static HTML file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdrake.config import write_atomic


def start_meshcat(port: int | None = None):
    """A Drake Meshcat server (``port`` None picks a free one from 7000 up)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    if port is not None:
        params.port = port
    return Meshcat(params)


@dataclass
class RobotView:
    """The robot drawn in Meshcat from its own plant and SceneGraph (no second plant): one
    Meshcat node per body under ``prefix``, posed from ``robot.plant``."""

    meshcat: object
    robot: object
    bodies: list
    prefix: str = "/robot"

    def show(self, q) -> None:
        """Draw configuration ``q`` (nq,) float."""
        from flexdrake.viz.scene import body_poses

        X = body_poses(self.robot, self.bodies, self.robot.check_q(q))[0]
        for b, X_WB in zip(self.bodies, X, strict=True):
            self.meshcat.SetTransform(f"{self.prefix}/{b.name}", X_WB)

    def record(self, times, Q, fps: int = 30) -> None:
        """Animate rows of Q (m, nq) at ``times`` (m,) s (real time at ``fps``); the HTML
        export (:func:`write_html`) then replays them with Meshcat's animation controls."""
        from flexdrake.viz.replay import _Anim, _resample
        from flexdrake.viz.scene import body_poses

        times = np.asarray(times, float)
        Q = np.asarray(Q, float)
        n = int(np.floor((times[-1] - times[0]) * fps + 1e-9)) + 1
        frames_t = times[0] + np.arange(n) / fps
        X = body_poses(self.robot, self.bodies, _resample(times, Q, frames_t))
        anim = _Anim(fps)
        for j, b in enumerate(self.bodies):
            anim.poses(f"{self.prefix}/{b.name}", X[:, j])
        self.meshcat.SetAnimation(anim.a)


def robot_view(robot, meshcat, prefix: str = "/robot") -> RobotView:
    """Draw ``robot`` (a :class:`flexdrake.robot.Robot`; its own plant and SceneGraph) in
    ``meshcat``. A RobotSpec is still accepted (built once here) for old callers."""
    from flexdrake.robot import RobotSpec, build
    from flexdrake.viz.scene import robot_bodies, set_robot

    if isinstance(robot, RobotSpec):
        robot = build(robot)
    bodies = robot_bodies(robot)
    set_robot(meshcat, bodies, prefix)
    view = RobotView(meshcat, robot, bodies, prefix)
    view.show(robot.q_default())
    return view


def add_mesh(meshcat, path: str, vertices, faces, rgba=(0.7, 0.7, 0.7, 1.0)) -> None:
    """Draw a triangle mesh: vertices (n, 3) float m, faces (f, 3) int."""
    from pydrake.geometry import Rgba

    meshcat.SetTriangleMesh(
        path, np.asarray(vertices, float).T, np.asarray(faces, np.int32).T, Rgba(*rgba)
    )


def add_marker(meshcat, path: str, p_W, radius: float = 0.03, rgba=(1.0, 0.0, 0.0, 1.0)):
    """A small sphere at p_W (3,) m, e.g. a target or a contact point."""
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform

    meshcat.SetObject(path, Sphere(radius), Rgba(*rgba))
    meshcat.SetTransform(path, RigidTransform(np.asarray(p_W, float)))


def write_html(meshcat, path: str | Path) -> Path:
    """Save the current Meshcat scene (with any recording) as one self-contained HTML file."""
    return write_atomic(path, meshcat.StaticHtml())
