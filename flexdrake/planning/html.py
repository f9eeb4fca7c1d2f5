"""plan.html: a self-contained Meshcat replay of a plan, through the one replay writer
(:func:`flexdrake.viz.replay.write_replay_html`, the robot drawn from its own plant)."""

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


def write_plan_html(path, plan, *, robot, world=None, environment=None) -> Path:
    """Write the replay of ``plan`` to ``path`` (atomically); the room is ``environment``, or
    the world's parts."""
    from flexdrake.viz.replay import write_replay_html

    t, Q = _frames(plan)
    room = environment if environment is not None else (world.parts if world else None)
    write_replay_html(
        path,
        robot=robot,
        environment=room,
        t=t,
        Q=Q,
        result=plan,
        held=plan.info.get("held") or None,
        title="flexdrake plan",
    )
    return Path(path)
