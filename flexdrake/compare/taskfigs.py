"""What the comparison adds for the task steps (``turn``, ``cut``):

* :func:`task_worlds`: for the manual run, the world of each task step's interval has the
  step's workpiece allowance (the zone the plan used, from plan.json's ``zone_m`` and
  ``allowance_m``), as the plan's re-check had; the tool counts everywhere;
* :func:`task_pngs`: one figure per task step, ``compare_task_<step>.png``: the task path
  against the two tool-point paths (optimal and manual, by forward kinematics), seen from
  above and from the side.
"""

from __future__ import annotations

import numpy as np


def _task_steps(plan):
    return [s for s in plan.steps if s.kind in ("turn", "cut") and s.task]


def task_worlds(held_spans, activity, world, plan, operations, names, planner_config):
    """A spans callable (as :func:`flexdrake.compare.compare._held_worlds` returns) that adds
    the task steps' allowance worlds; ``held_spans`` unchanged when there are none."""
    tasks = [s for s in _task_steps(plan) if s.task.get("zone_m")]
    if not tasks:
        return held_spans

    def spans(motions):
        from types import SimpleNamespace

        from flexdrake.compare.compare import step_times
        from flexdrake.planning.plan import Planner, PlannerConfig
        from flexdrake.planning.task import task_world

        pl = Planner(activity, world, planner_config or PlannerConfig())
        total = max((m.t_end_s for m in motions), default=0.0)
        times = step_times(SimpleNamespace(motions=motions, duration_s=total), operations, names)
        out = list(held_spans(motions)) if held_spans is not None else []
        for s in tasks:
            if s.name not in times:
                continue
            a, b, _ = times[s.name]
            w, _ = task_world(
                pl,
                pl.world_for(None),
                np.asarray(s.task["zone_m"], float),
                float(s.task["allowance_m"]),
                s.task["workpiece"],
            )
            out.append((a, b, w))
        return sorted(out, key=lambda x: x[0])

    return spans


def _tool_points(robot, names, Q, p_T):
    from flexdrake.ik.track import Tracker

    idx = [names.index(n) for n in robot.position_names]
    tr = Tracker(robot, np.ones(robot.nq, bool), p_T)
    return tr.poses(np.asarray(Q)[:, idx])[0]


def task_pngs(comparison) -> dict[str, bytes]:
    """{``compare_task_<step>.png``: PNG} for every task step of the comparison."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexdrake.compare.figures import _png

    plan, run = comparison.plan, comparison.run
    if plan is None or run is None:
        return {}
    robot = getattr(comparison, "robot", None)
    tasks = _task_steps(plan)
    if not tasks or robot is None:
        return {}
    man = {s["name"]: s for s in comparison.steps}
    out = {}
    for s in tasks:
        p_T = np.asarray(s.task.get("tool_point_m", [0.0, 0.0, 0.0]), float)
        tr = plan.trajectory
        sel = (tr.t >= s.t_start_s) & (tr.t <= s.t_end_s)
        P_opt = _tool_points(robot, list(tr.position_names), tr.q[sel], p_T)
        m = man.get(s.name, {})
        a = m.get("manual_start_s")
        b = m.get("manual_end_s")
        P_man = None
        if a is not None and b is not None:
            selm = (run.t >= a) & (run.t <= b)
            if selm.any():
                P_man = _tool_points(robot, list(run.position_names), run.Q[selm], p_T)
        path = np.asarray(s.task.get("path_m", []), float).reshape(-1, 3)
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.5))
        for ax, (i, j, lab) in zip(
            axes, ((0, 1, "top (x, y)"), (0, 2, "side (x, z)")), strict=True
        ):
            if len(path):
                ax.plot(path[:, i], path[:, j], "k-", lw=3, alpha=0.35, label="task path")
            ax.plot(P_opt[:, i], P_opt[:, j], "b-", lw=1, label="optimal tool point")
            if P_man is not None:
                ax.plot(P_man[:, i], P_man[:, j], "r--", lw=1, label="manual tool point")
            ax.set_title(f"{s.name} ({s.kind}, {s.task.get('mode', '')}): {lab}")
            ax.set_aspect("equal", adjustable="datalim")
            ax.set_xlabel("m")
        axes[0].legend(loc="best", fontsize=8)
        fig.tight_layout()
        out[f"compare_task_{s.name}.png"] = _png(fig)
        plt.close(fig)
    return out
