"""plan.html: a self-contained Meshcat replay of a plan.

Uses ``flexdrake.viz.replay.write_replay_html`` when it is installed (the replay issue enriches
it), else the plain Meshcat recording of :mod:`flexdrake.viz.meshcat_scene`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

HTML_DT = 0.1


def _frames(plan, dt: float = HTML_DT):
    traj = plan.trajectory
    t, Q = traj.t, traj.q
    if len(t) < 2:
        return np.array([0.0, 0.1]), np.vstack([Q[:1], Q[:1]]) if len(Q) else Q
    step = max(1, round(dt / max(t[1] - t[0], 1e-9)))
    keep = np.unique(np.append(np.arange(0, len(t), step), len(t) - 1))
    return t[keep], Q[keep]


def _meshes(world=None, environment=None):
    if environment is not None:
        for p in environment.parts:
            yield p.name, p.mesh
    elif world is not None:
        yield from world.environment_meshes()


def write_plan_html(path, plan, *, robot, world=None, environment=None) -> Path:
    """Write the replay of ``plan`` to ``path`` (atomically)."""
    t, Q = _frames(plan)
    try:
        from flexdrake.viz.replay import write_replay_html
    except ImportError:
        write_replay_html = None
    if write_replay_html is not None and environment is not None:
        write_replay_html(
            path,
            robot=robot,
            environment=environment,
            t=t,
            Q=Q,
            result=plan,
            held=plan.info.get("held") or None,
            title="flexdrake plan",
        )
        return Path(path)
    from flexdrake.viz.meshcat_scene import add_mesh, robot_view, start_meshcat, write_html

    meshcat = start_meshcat()
    view = robot_view(robot.spec, meshcat)
    for name, mesh in _meshes(world, environment):
        add_mesh(
            meshcat, f"/environment/{name}", mesh.vertices, mesh.faces, (0.75, 0.72, 0.65, 1.0)
        )
    meshcat.SetCameraPose(np.array([1.5, 3.5, 5.5]), np.array([-0.3, -0.8, 0.3]))
    view.record(t, Q)
    return write_html(meshcat, path)
