"""Drive steps: the crawler is a tracked vehicle. It turns in place, drives along its heading
(forwards or backwards, whichever turns less) and turns again; it never moves sideways. The
arm keeps its posture; every leg is checked against the room (``World.check_path`` on the
crawler's x, y, yaw). When the direct legs are blocked, via points are drawn in the plane
(seeded) and the first free turn-drive sequence is kept.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.planning.recheck import check_path as _fast_check_path
from flexdrake.planning.timing import along_line, concatenate, trapezoid_time
from flexdrake.results import Status


@dataclass
class DrivePlan:
    """status : ok | colliding (every leg tried is blocked); waypoints (k, nq) of the legs;
    timed : their TimedPath; planner : straight | via_points; contacts of the direct legs."""

    status: Status
    reason: str = ""
    waypoints: np.ndarray | None = None  # (k, nq): every turn and straight leg
    timed: object = None
    planner: str = "straight"
    contacts: list[str] = field(default_factory=list)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def legs(robot, q0, xy_via, yaw_goal: float) -> np.ndarray:
    """Waypoints (k, nq) of turn / drive legs from q0 through the points ``xy_via`` (m, 2)
    ending at heading ``yaw_goal`` (rad; reached by the shortest turn)."""
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    q = np.asarray(q0, float).copy()
    out = [q.copy()]
    for x, y in np.atleast_2d(xy_via):
        dx, dy = x - q[ix], y - q[iy]
        if math.hypot(dx, dy) < 1e-4:
            continue
        head = math.atan2(dy, dx)
        turn_f = _wrap(head - q[iz])
        turn_b = _wrap(head + math.pi - q[iz])
        turn = turn_f if abs(turn_f) <= abs(turn_b) else turn_b
        if abs(turn) > 1e-6:
            q[iz] += turn
            out.append(q.copy())
        q[ix], q[iy] = x, y
        out.append(q.copy())
    turn = _wrap(yaw_goal - q[iz])
    if abs(turn) > 1e-6:
        q[iz] += turn
        out.append(q.copy())
    return np.array(out)


def time_legs(robot, W: np.ndarray):
    """Rest-to-rest trapezoids along each leg (turn: turn rate; drive: forward rate)."""
    c = robot.spec.crawler
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    parts = []
    for a, b in itertools.pairwise(W):
        dist = math.hypot(b[ix] - a[ix], b[iy] - a[iy])
        if dist > 1e-9:
            parts.append(along_line(a, b, dist, c.forward_rate_m_s, c.forward_accel_m_s2))
        else:
            ang = abs(b[iz] - a[iz])
            parts.append(
                along_line(
                    a, b, ang, math.radians(c.turn_rate_deg_s), math.radians(c.turn_accel_deg_s2)
                )
            )
    return concatenate(parts)


def drive_lower_bound(robot, q0, q1) -> float:
    """The time no drive from q0 to q1 (nq,) can beat as the tracked vehicle moves: turn in
    place, drive along the heading (forwards or backwards), turn, one leg at a time and each
    from rest to rest; the least over driving forwards and backwards, s. (The per-position
    trapezoids bound it from below too, and are never larger.)"""
    c = robot.spec.crawler
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    w, aw = math.radians(c.turn_rate_deg_s), math.radians(c.turn_accel_deg_s2)

    def turn(angle: float) -> float:
        return float(trapezoid_time(np.array([abs(_wrap(angle))]), [w], [aw])[0])

    dist = math.hypot(q1[ix] - q0[ix], q1[iy] - q0[iy])
    if dist < 1e-4:
        return turn(q1[iz] - q0[iz])
    drive = float(trapezoid_time(np.array([dist]), [c.forward_rate_m_s], [c.forward_accel_m_s2])[0])
    head = math.atan2(q1[iy] - q0[iy], q1[ix] - q0[ix])
    return min(turn(h - q0[iz]) + drive + turn(q1[iz] - h) for h in (head, head + math.pi))


def plan_drive(world, q0, goal_xy, goal_yaw: float, seed: int = 0, tries: int = 40) -> DrivePlan:
    """Plan a drive from q0 (nq,) to the crawler pose (goal_xy (2,) m, goal_yaw rad)."""
    from flexdrake.planning.recheck import contact_lines

    robot = world.robot
    goal_xy = np.asarray(goal_xy, float)
    W = legs(robot, q0, goal_xy[None], goal_yaw)
    rep = _fast_check_path(world, W)
    if rep.free:
        return DrivePlan(Status.OK, waypoints=W, timed=time_legs(robot, W))
    first = contact_lines(rep.report) if rep.report is not None else []
    rng = np.random.default_rng(seed)
    ix, iy = robot.index("crawler_x"), robot.index("crawler_y")
    p0 = np.array([q0[ix], q0[iy]])
    span = max(1.0, float(np.linalg.norm(goal_xy - p0)))
    best = None
    for _ in range(tries):
        via = 0.5 * (p0 + goal_xy) + rng.normal(0.0, 0.6 * span, 2)
        Wv = legs(robot, q0, np.array([via, goal_xy]), goal_yaw)
        if _fast_check_path(world, Wv).free:
            timed = time_legs(robot, Wv)
            if best is None or timed.duration < best[1].duration:
                best = (Wv, timed)
            if best is not None and _ >= 8:
                break
    if best is not None:
        return DrivePlan(Status.OK, waypoints=best[0], timed=best[1], planner="via_points")
    return DrivePlan(
        Status.COLLIDING,
        f"the drive is blocked ({rep.reason}); no free via point found in {tries} tries",
        contacts=first,
    )
