"""A robot (and optional environment meshes) in Drake's Meshcat, live or as a static HTML file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flexdrake.config import write_atomic
from flexdrake.robot.model import add_robot
from flexdrake.robot.spec import RobotSpec


def start_meshcat(port: int | None = None):
    """A Drake Meshcat server (``port`` None picks a free one from 7000 up)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    params = MeshcatParams()
    if port is not None:
        params.port = port
    return Meshcat(params)


@dataclass
class RobotView:
    """The robot's own plant + SceneGraph + MeshcatVisualizer, for drawing configurations."""

    meshcat: object
    diagram: object
    plant: object
    context: object
    plant_context: object
    visualizer: object

    def show(self, q) -> None:
        """Draw configuration ``q`` (nq,) float."""
        self.plant.SetPositions(self.plant_context, np.asarray(q, float))
        self.diagram.ForcedPublish(self.context)

    def record(self, times, Q) -> None:
        """Record frames: times (m,) s, Q (m, nq); the HTML export then replays them."""
        vis = self.visualizer
        vis.StartRecording(set_transforms_while_recording=False)
        for t, q in zip(times, Q, strict=True):
            self.context.SetTime(float(t))
            self.show(q)
        vis.StopRecording()
        vis.PublishRecording()


def robot_view(spec: RobotSpec, meshcat) -> RobotView:
    """Build the robot in a fresh diagram with a MeshcatVisualizer on ``meshcat``."""
    from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_robot(plant, spec)
    plant.Finalize()
    params = MeshcatVisualizerParams(role=Role.kIllustration)
    vis = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    return RobotView(meshcat, diagram, plant, context, plant_context, vis)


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
