"""Stage 2, the path: the straight joint-space segment when ``World.check_path`` calls it free,
else OMPL's RRTConnect with the World as its validity checker, then OMPL's PathSimplifier
(shortcutting) and a final ``check_path`` of the simplified path at 0.5 deg / 5 mm.

OMPL plans over the moving positions only (the others stay at the start's values); its random
generator is seeded (``ompl.util.RNG.setSeed``), so a plan is reproducible for a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class PathResult:
    """status : ok | colliding | failed; planner : straight | rrtconnect;
    waypoints : (k, nq); reason; contacts : lines of the first contact of the straight
    segment (when blocked)."""

    status: str
    planner: str
    waypoints: np.ndarray | None = None
    reason: str = ""
    contacts: list[str] = field(default_factory=list)
    straight_free: bool = False


def _quiet_ompl():
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_ERROR)
    try:  # nanobind's leak report at exit is noise on stderr
        import ompl._ompl as core

        getattr(core, "set_leak_warnings", lambda *_: None)(False)
    except ImportError:
        pass


def moving_indices(robot, q0, q1) -> np.ndarray:
    """Positions that the arm planner may move: every arm/wrist position (not the crawler,
    not the gripper)."""
    return np.array(
        [
            i
            for i, n in enumerate(robot.position_names)
            if not n.startswith("crawler") and n != "grip"
        ],
        int,
    )


def rrt_connect(world, q0, q1, idx, seed: int, time_s: float = 3.0):
    """OMPL RRTConnect + simplification from q0 to q1 (nq,), moving positions ``idx``.
    Returns (k, nq) waypoints or None."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    _quiet_ompl()
    ou.RNG.setSeed(int(seed) + 1)
    robot = world.robot
    n = len(idx)
    lo = np.maximum(robot.q_lower[idx], np.minimum(q0[idx], q1[idx]) - math.pi)
    hi = np.minimum(robot.q_upper[idx], np.maximum(q0[idx], q1[idx]) + math.pi)
    space = ob.RealVectorStateSpace(n)
    b = ob.RealVectorBounds(n)
    for k in range(n):
        b.setLow(k, float(lo[k]))
        b.setHigh(k, float(hi[k]))
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    base = np.asarray(q0, float).copy()

    def full(state) -> np.ndarray:
        q = base.copy()
        q[idx] = [state[k] for k in range(n)]
        return q

    def valid(state) -> bool:
        return not world.check(full(state)).colliding

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    extent = float(space.getMaximumExtent())
    # about 1 deg between edge checks; the simplified path is re-checked at 0.5 deg / 5 mm
    si.setStateValidityCheckingResolution(min(0.05, math.radians(1.0) / max(extent, 1e-9)))
    start, goal = space.allocState(), space.allocState()
    for k in range(n):
        start[k] = float(q0[idx[k]])
        goal[k] = float(q1[idx[k]])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    solved = ss.solve(float(time_s))
    if not solved or not ss.haveExactSolutionPath():
        return None
    ss.simplifySolution(min(1.0, 0.5 * time_s))
    p = ss.getSolutionPath()
    W = np.array([full(p.getState(i)) for i in range(p.getStateCount())])
    W[0], W[-1] = q0, q1
    return W


def plan_path(world, q0, q1, seed: int = 0, time_s: float = 3.0, attempts: int = 3) -> PathResult:
    """The path from q0 to q1 (nq,): straight when free, else RRTConnect (see module)."""
    from flexdrake.planning.recheck import contact_lines

    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    straight = world.check_path(np.array([q0, q1]))
    if not straight.colliding:
        return PathResult("ok", "straight", np.array([q0, q1]), straight_free=True)
    lines = contact_lines(straight.report) if straight.report is not None else []
    idx = moving_indices(world.robot, q0, q1)
    for a in range(attempts):
        W = rrt_connect(world, q0, q1, idx, seed + 7919 * a, time_s)
        if W is None:
            continue
        rep = world.check_path(W)
        if not rep.colliding:
            return PathResult("ok", "rrtconnect", W, contacts=lines)
    return PathResult(
        "colliding",
        "rrtconnect",
        None,
        f"the straight motion is blocked ({straight.reason}) and RRTConnect found no free "
        f"path in {attempts} x {time_s:.0f} s",
        lines,
    )
