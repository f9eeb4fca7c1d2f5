"""Stage 1, the goal: a collision-free IK posture for ``reach`` and ``move_tcp`` steps.

``reach``: a warm IK solve from the current posture, kept when its straight motion is free;
else several world-aware IK solutions (``ik.solve_candidates``), the free one nearest the
current posture (in time: the largest |dq_i| / v_i) whose straight motion is free first.
``move_tcp``: the tcp follows the straight line, as IK solutions every ``step_m`` (5 cm) along
it, each seeded by the last, with the gripper axis kept within a small angle of its start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.planning.recheck import check_path as _fast_check_path
from flexdrake.results import Status

ARM_FREE = ["turn1", "swing1", "swing2", "arm*", "swing3", "suspension", "turn2"]


@dataclass
class Goal:
    """status : ok | unreachable | colliding | failed; q : (nq,) goal posture;
    waypoints : (k, nq) for move_tcp (the line), else [q_start, q]; reason; contacts."""

    status: Status
    reason: str = ""
    q: np.ndarray | None = None
    waypoints: np.ndarray | None = None
    contacts: list[str] = field(default_factory=list)
    n_candidates: int = 0
    alternatives: list = field(default_factory=list)  # other free goals, nearest first


def time_distance(robot, q0, q1) -> float:
    return float(np.max(np.abs(np.asarray(q1) - np.asarray(q0)) / robot.v_max))


def _ik(robot, target, approach, tol_deg, q_seed, seed, posture_weight=None):
    from flexdrake import ik

    cfg = _config(tol_deg, seed, posture_weight)
    return ik.solve(robot, target, approach=approach, q_seed=q_seed, config=cfg)


def _config(tol_deg, seed, posture_weight=None):
    from flexdrake import ik

    cfg = ik.IkConfig(
        free_joints=list(ARM_FREE),
        approach_tol_deg=float(tol_deg),
        random_seed=int(seed),
        max_attempts=4,
    )
    if posture_weight is not None:
        cfg.posture_weight = float(posture_weight)
    return cfg


def reach_goal(world, q0, target, approach=None, tol_deg: float = 10.0, n: int = 4, rng=None):
    """A free IK goal for the tcp ``target`` (3,) m from the current posture q0 (nq,):
    ``ik.solve_candidates`` in the world (each candidate free), the nearest in time whose
    straight motion is free, else the nearest; the IK's own verdict when there is none."""
    from flexdrake import ik
    from flexdrake.planning.recheck import contact_lines

    robot = world.robot
    seed = int(rng.integers(1 << 30)) if rng is not None else 0
    cfg = _config(tol_deg, seed, posture_weight=1.0)
    # one warm solve first: near the current posture; kept when its straight motion is free
    first = ik.solve(robot, target, approach=approach, q_seed=q0, config=cfg, world=world)
    if str(getattr(first.status, "value", first.status)) == "ok":
        q = np.asarray(first.q_vector, float)
        if (
            robot.limit_violation(q) <= 1e-9
            and not _fast_check_path(world, np.array([q0, q])).colliding
        ):
            return Goal(Status.OK, q=q, waypoints=np.array([q0, q]), n_candidates=1)
    elif str(getattr(first.status, "value", first.status)) == "unreachable":
        return Goal(Status.UNREACHABLE, f"target unreachable: {first.reason}")

    def free_candidates(config, attempts):
        cands = ik.solve_candidates(
            robot,
            target,
            approach=approach,
            q_seed=q0,
            world=world,
            n=n,
            config=config,
            max_attempts=attempts,
        )
        qs = [np.asarray(c.q_vector, float) for c in cands]
        return [q for q in qs if robot.limit_violation(q) <= 1e-9], len(cands)

    qs, n_cands = free_candidates(cfg, 2 * n + 2)
    if not qs:  # none free: a second round, other seeds and three times the attempts
        # without the pull towards the current posture: other branches of the arm
        qs, n_cands = free_candidates(_config(tol_deg, seed + 7919), 3 * (2 * n + 2))
    if qs:
        qs.sort(key=lambda q: time_distance(robot, q0, q))
        for q in qs[:3]:
            if not _fast_check_path(world, np.array([q0, q])).colliding:
                return Goal(Status.OK, q=q, waypoints=np.array([q0, q]), n_candidates=n_cands)
        return Goal(
            Status.OK,
            q=qs[0],
            waypoints=np.array([q0, qs[0]]),
            n_candidates=n_cands,
            alternatives=qs[1:3],
        )
    res = first
    status = str(getattr(res.status, "value", res.status))
    if status == "ok":
        q = np.asarray(res.q_vector, float)
        return Goal(Status.OK, q=q, waypoints=np.array([q0, q]), n_candidates=1)
    if status == "unreachable":
        return Goal(Status.UNREACHABLE, f"target unreachable: {res.reason}")
    if status == "colliding":
        q = np.asarray(res.q_vector, float)
        return Goal(
            Status.COLLIDING,
            f"every IK solution for the target touches something ({res.reason})",
            q=q,
            contacts=contact_lines(world.check(q)),
        )
    return Goal(Status.FAILED, f"IK failed: {res.reason}")


def line_goal(world, q0, delta, step_m: float = 0.05, tol_deg: float = 3.0):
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
        if str(getattr(res.status, "value", res.status)) != "ok":
            return Goal(
                Status.UNREACHABLE if str(res.status) == "unreachable" else Status.FAILED,
                f"the tcp cannot follow the line past {np.round(target, 3).tolist()} m "
                f"({res.reason})",
            )
        q = np.asarray(res.q_vector, float)
        if time_distance(robot, qs[-1], q) > 3.0:  # the IK jumped to another branch
            return Goal(Status.FAILED, f"IK jumped to another posture at {np.round(target, 3)} m")
        qs.append(q)
    W = np.array(qs)
    rep = world.check(W[-1])
    if rep.colliding:
        return Goal(
            Status.COLLIDING,
            "the end of the line touches something",
            q=W[-1],
            contacts=contact_lines(rep),
        )
    return Goal(Status.OK, q=W[-1], waypoints=W, n_candidates=n)


def posture_goal(robot, world, q0, posture_deg, posture_m, name: str = "") -> Goal:
    """The posture asked for by a ``posture`` step: the arm positions named (degrees /
    metres), the others at the spec's defaults, the crawler and the gripper as in q0 (nq,).
    Status invalid beyond the limits, colliding when the posture itself touches something
    (the step has no other solution), else ok."""
    from flexdrake.planning.activity import posture_values
    from flexdrake.planning.recheck import contact_lines

    values = posture_values(robot, posture_deg, posture_m, f"step {name!r}")
    q1 = np.asarray(q0, float).copy()
    for i, n in enumerate(robot.position_names):
        if not n.startswith("crawler") and n != "grip":
            q1[i] = robot.q_default()[i]
    for n, v in values.items():
        q1[robot.index(n)] = v
    problems = robot.limit_problems(q1)
    if problems:
        return Goal(Status.INVALID, f"posture outside the limits: {'; '.join(problems)}", q=q1)
    rep = world.check(q1)
    if rep.colliding:
        return Goal(
            Status.COLLIDING, "the posture touches something", q=q1, contacts=contact_lines(rep)
        )
    return Goal(Status.OK, q=q1, waypoints=np.array([q0, q1]))
