"""Did a manual run do the activity? Each step's target checked at the end of the step's
operations, as the plan's steps are checked (:func:`missed_steps`).

A given operation file (``compare --ops``) may not reach what the activity asks: a run that
does not reach a step's target did not do that step, and its duration is not the activity's
manual duration. Tolerances: the re-check's resolution, 5 mm of a point and 0.5 deg of a
joint (:data:`TOL_M`, :data:`TOL_DEG`); a reach's gripper axis within the step's own
``approach_tol_deg``; a wait at least its seconds (to one 0.01 s sample).
"""

from __future__ import annotations

import math

import numpy as np

#: How far a point (the tcp, the crawler, the jaw) may end from its target, m.
TOL_M = 0.005
#: How far a joint angle (or the crawler's heading) may end from its target, deg.
TOL_DEG = 0.5


def _angle_deg(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _wrap_deg(x: float) -> float:
    return abs((x + 180.0) % 360.0 - 180.0)


def step_miss(step, robot, q, q_plan, seconds_done: float) -> str | None:
    """Why the posture ``q`` (nq,) at the end of activity ``step``'s manual operations does
    not meet the step's target (``q_plan``: the plan's posture there), or None when it does.
    ``seconds_done``: the manual step's duration (for ``wait``)."""
    kind = step.kind
    if kind == "reach":
        X = robot.X_WTcp(q)
        err = float(np.linalg.norm(X.translation() - np.asarray(step.target_m, float)))
        if err > TOL_M:
            return f"the tcp ends {err * 1000:.0f} mm from the target {list(step.target_m)} m"
        if step.approach is not None and len(step.approach):
            ang = _angle_deg(X.rotation().matrix()[:, 2], step.approach)
            if ang > float(step.approach_tol_deg) + TOL_DEG:
                return (
                    f"the gripper axis ends {ang:.1f} deg from the approach "
                    f"{list(step.approach)} (tolerance {step.approach_tol_deg:g} deg)"
                )
        return None
    if kind == "move_tcp":
        err = float(np.linalg.norm(robot.p_WTcp(q) - robot.p_WTcp(q_plan)))
        if err > TOL_M:
            return f"the tcp ends {err * 1000:.0f} mm from the end of the line"
        return None
    if kind == "posture":
        for name, v in (step.posture_deg or {}).items():
            got = math.degrees(float(q[robot.index(name)]))
            if abs(got - float(v)) > TOL_DEG:
                return f"{name} ends at {got:.2f} deg, the step asks {float(v):g} deg"
        for name, v in (step.posture_m or {}).items():
            got = float(q[robot.index(name)])
            if abs(got - float(v)) > TOL_M:
                return f"{name} ends at {got:.4f} m, the step asks {float(v):g} m"
        return None
    if kind == "drive":
        to = step.to
        x, y = float(q[robot.index("crawler_x")]), float(q[robot.index("crawler_y")])
        err = math.hypot(x - to.x_m, y - to.y_m)
        if err > TOL_M:
            return f"the crawler ends {err * 1000:.0f} mm from ({to.x_m:g}, {to.y_m:g}) m"
        yaw = math.degrees(float(q[robot.index("crawler_qz")]))
        if _wrap_deg(yaw - to.yaw_deg) > TOL_DEG:
            return f"the crawler's heading ends at {yaw:.1f} deg, the step asks {to.yaw_deg:g}"
        return None
    if kind == "grip":
        got = float(q[robot.index("grip")])
        if abs(got - float(step.width_m)) > TOL_M:
            return f"the jaw ends {got * 1000:.0f} mm open, the step asks {step.width_m * 1000:.0f}"
        return None
    if kind == "wait":
        if seconds_done < float(step.seconds) - 0.01 - 1e-9:
            return f"{seconds_done:.2f} s waited of {float(step.seconds):g} s"
        return None
    return None  # a kind this check does not know: the plan's own check stands


def missed_steps(activity, robot, run, times: dict, plan) -> list[tuple[str, str, str]]:
    """[(step name, kind, why)] of the activity's steps whose targets the manual ``run``
    (a :class:`~flexdrake.manual.simulate.ManualRun`) does not reach at the end of the
    step's operations (``times``: {step: (t_start_s, t_end_s, n_operations)}, from
    :func:`flexdrake.compare.steps.step_times`); ``plan`` gives the planned posture at each
    step's end. A step with no operation that the run's posture already meets counts as done."""
    steps = {s.name: s for s in getattr(activity, "steps", None) or []}
    t_plan, Q_plan = np.asarray(plan.trajectory.t, float), np.asarray(plan.trajectory.q, float)
    t, Q = np.asarray(run.t, float), np.asarray(run.Q, float)
    by_name = {s.name: s for s in plan.steps}
    out = []
    for name, (a, b, _n) in times.items():
        step, ps = steps.get(name), by_name.get(name)
        if step is None or ps is None or not len(t):
            continue
        k = min(int(np.searchsorted(t, b - 1e-9)), len(t) - 1)
        j = min(int(np.searchsorted(t_plan, ps.t_end_s - 1e-9)), len(t_plan) - 1)
        if b > t[-1] + 1e-9:
            out.append((name, step.kind, f"the run stopped at {t[-1]:.2f} s, before the step"))
            continue
        why = step_miss(step, robot, Q[k], Q_plan[j], b - a)
        if why is not None:
            out.append((name, step.kind, why))
    return out
