"""Stage 1, the goal: a collision-free IK posture for ``reach`` and ``move_tcp`` steps.

``reach``: several IK solutions (from the current posture and from perturbed seeds), keep the
free one nearest the current posture (in time: the largest |dq_i| / v_i). ``move_tcp``: the tcp
follows the straight line, as IK solutions every ``step_m`` along it, each seeded by the last,
with the gripper axis kept within a small angle of its start direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.planning.recheck import check_path as _fast_check_path

ARM_FREE = ["turn1", "swing1", "swing2", "arm*", "swing3", "suspension", "turn2"]


@dataclass
class Goal:
    """status : ok | unreachable | colliding | failed; q : (nq,) goal posture;
    waypoints : (k, nq) for move_tcp (the line), else [q_start, q]; reason; contacts."""

    status: str
    reason: str = ""
    q: np.ndarray | None = None
    waypoints: np.ndarray | None = None
    contacts: list[str] = field(default_factory=list)
    n_candidates: int = 0


def time_distance(robot, q0, q1) -> float:
    return float(np.max(np.abs(np.asarray(q1) - np.asarray(q0)) / robot.v_max))


def _ik(robot, target, approach, tol_deg, q_seed, seed, posture_weight=None):
    from flexdrake import ik

    cfg = ik.IkConfig(
        free_joints=list(ARM_FREE),
        approach_tol_deg=float(tol_deg),
        random_seed=int(seed),
        max_attempts=4,
    )
    if posture_weight is not None:
        cfg.posture_weight = float(posture_weight)
    return ik.solve(robot, target, approach=approach, q_seed=q_seed, config=cfg)


def reach_goal(world, q0, target, approach=None, tol_deg: float = 10.0, n: int = 4, rng=None):
    """A free IK goal for the tcp ``target`` (3,) m from the current posture q0 (nq,)."""
    from flexdrake.planning.recheck import contact_lines

    robot = world.robot
    rng = rng or np.random.default_rng(0)
    lo, hi = robot.q_lower, robot.q_upper
    idx = [robot.index(n) for n in robot.position_names if not n.startswith(("crawler", "grip"))]
    free, colliding, unreachable, failed = [], [], None, None
    tries = 0
    for k in range(n + 4):
        if k == 0:
            seed_q = q0
        else:
            seed_q = q0.copy()
            span = np.where(np.isfinite(hi - lo), hi - lo, 2.0)[idx]
            seed_q[idx] = np.clip(q0[idx] + rng.normal(0, 0.25, len(idx)) * span, lo[idx], hi[idx])
        # first near the current posture (strong posture pull), then the IK's own shape
        res = _ik(robot, target, approach, tol_deg, seed_q, k, 1.0 if k % 2 == 0 else None)
        tries += 1
        if res.status == "unreachable":
            unreachable = res
            if k >= 1 and not free and not colliding:
                break
            continue
        if res.status != "ok":
            failed = res
            continue
        q = np.asarray(res.q_vector, float)
        if robot.limit_violation(q) > 1e-9:
            failed = res
            continue
        rep = world.check(q)
        (colliding if rep.colliding else free).append((q, rep))
        if len(free) >= n or (free and k >= n - 1):
            break
    if free:
        # nearest first; the first whose straight motion is free wins
        free.sort(key=lambda c: time_distance(robot, q0, c[0]))
        for q, _ in free[:3]:
            if not _fast_check_path(world, np.array([q0, q])).colliding:
                return Goal("ok", q=q, waypoints=np.array([q0, q]), n_candidates=tries)
        q = free[0][0]
        return Goal("ok", q=q, waypoints=np.array([q0, q]), n_candidates=tries)
    if colliding:
        q, rep = min(colliding, key=lambda c: -c[1].min_clearance_m)
        return Goal(
            "colliding",
            f"every IK solution for the target touches something ({len(colliding)} tried)",
            q=q,
            contacts=contact_lines(rep),
            n_candidates=tries,
        )
    if unreachable is not None:
        return Goal("unreachable", f"target unreachable: {unreachable.reason}", n_candidates=tries)
    why = failed.reason if failed is not None else "no IK solution"
    return Goal("failed", f"IK failed: {why}", n_candidates=tries)


def line_goal(world, q0, delta, step_m: float = 0.02, tol_deg: float = 3.0):
    """IK postures along the straight tcp line from p_tcp(q0) to p_tcp(q0) + delta (3,) m,
    every ``step_m``, the gripper axis within ``tol_deg`` of its start direction."""
    from flexdrake.planning.recheck import contact_lines

    robot = world.robot
    X = robot.X_WTcp(q0)
    p0 = X.translation().copy()
    axis = X.rotation().matrix()[:, 2].copy()
    delta = np.asarray(delta, float)
    n = max(1, math.ceil(np.linalg.norm(delta) / step_m))
    qs = [np.asarray(q0, float)]
    for k in range(1, n + 1):
        target = p0 + delta * (k / n)
        res = _ik(robot, target, axis, tol_deg, qs[-1], k, posture_weight=1.0)
        if res.status != "ok":
            return Goal(
                "unreachable" if res.status == "unreachable" else "failed",
                f"the tcp cannot follow the line past {np.round(target, 3).tolist()} m "
                f"({res.reason})",
            )
        q = np.asarray(res.q_vector, float)
        if time_distance(robot, qs[-1], q) > 3.0:  # the IK jumped to another branch
            return Goal("failed", f"IK jumped to another posture at {np.round(target, 3)} m")
        qs.append(q)
    W = np.array(qs)
    rep = world.check(W[-1])
    if rep.colliding:
        return Goal(
            "colliding",
            "the end of the line touches something",
            q=W[-1],
            contacts=contact_lines(rep),
        )
    return Goal("ok", q=W[-1], waypoints=W, n_candidates=n)
