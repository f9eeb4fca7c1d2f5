"""The HTML replays of results: plan.html, manual.html and compare.html.

The stages that make the results (planning, manual, compare) write their data files; the
replays are written here, through the one replay writer
(:func:`flexdrake.viz.replay.write_replay_html`, the robot drawn from its own plant), so that
no stage below ``viz`` imports it. Each file is written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: the replay's frame spacing (s) of a plan's trajectory
HTML_DT = 0.1


def _frames(plan, dt: float = HTML_DT):
    """(t (k,), Q (k, nq)): the plan's trajectory thinned to about ``dt`` s per frame."""
    traj = plan.trajectory
    t, Q = traj.t, traj.q
    if len(t) < 2:
        return np.array([0.0, 0.1]), np.vstack([Q[:1], Q[:1]]) if len(Q) else Q
    step = max(1, round(dt / max(t[1] - t[0], 1e-9)))
    keep = np.unique(np.append(np.arange(0, len(t), step), len(t) - 1))
    return t[keep], Q[keep]


def write_plan_html(path, plan, *, robot, world=None, environment=None) -> Path:
    """Write the replay of ``plan`` to ``path``; the room is ``environment``, or the world's
    parts."""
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


def write_manual_html(path, run, *, robot, environment=None) -> Path:
    """Write the replay of a manual run (:class:`flexdrake.manual.ManualRun`) to ``path``."""
    from flexdrake.viz.replay import write_replay_html

    write_replay_html(
        path,
        robot=robot,
        environment=environment,
        t=run.t,
        Q=run.Q,
        result=run.to_dict(),
        title="manual run",
    )
    return Path(path)


def write_compare_html(path, comparison, *, robot, environment=None) -> Path:
    """Write the replay of a comparison to ``path``: the optimal plan solid, the manual run
    translucent beside it, with the manual run's contacts."""
    from flexdrake.viz.replay import write_replay_html

    plan, run = comparison.plan, comparison.run
    title = (
        f"optimal (solid) against manual (translucent): ratio {comparison.ratio:.2f}"
        if comparison.ratio
        else "optimal against manual"
    )
    write_replay_html(
        path,
        robot=robot,
        environment=environment,
        t=plan.trajectory.t,
        Q=plan.trajectory.q,
        result=plan.to_dict(),
        contacts=comparison.contacts,
        ghost={"t": run.t, "Q": run.Q, "label": "manual"},
        title=title,
    )
    return Path(path)
