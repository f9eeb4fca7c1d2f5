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

from flexdrake.planning.recheck import check_path as _fast_check_path
from flexdrake.results import Status


@dataclass
class PathResult:
    """status : ok | colliding | failed; planner : straight | rrtconnect;
    waypoints : (k, nq); reason; contacts : lines of the first contact of the straight
    segment (when blocked)."""

    status: Status
    planner: str
    waypoints: np.ndarray | None = None
    reason: str = ""
    contacts: list[str] = field(default_factory=list)
    straight_free: bool = False


_SEEDED: list[int] = []


def _seed_ompl(seed: int) -> None:
    """OMPL's generator can be seeded once per process, before its first use: every later
    RNG draws its seed from that sequence, so a fresh process (the CLI) plans the same path
    for the same seed."""
    from ompl import util as ou

    if not _SEEDED:
        ou.setLogLevel(ou.LOG_NONE)  # a re-seed after reset_ompl_seed() is meant: no error line
        ou.RNG.setSeed(int(seed) + 1)
        ou.setLogLevel(ou.LOG_ERROR)
        _SEEDED.append(int(seed))


def reset_ompl_seed() -> None:
    """Forget this process's OMPL seed: the next plan seeds OMPL's generator again, as in a
    fresh process (a sweep worker plans many activities, each as ``flexdrake plan`` would;
    ``RNG.setSeed`` after use re-seeds the seed generator, checked in tests/test_sweep.py)."""
    _SEEDED.clear()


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


def rrt_connect(world, q0, q1, idx, seed: int, time_s: float = 3.0, widen: float = 0.6):
    """OMPL RRTConnect + simplification from q0 to q1 (nq,), moving positions ``idx`` within
    the joint limits and ``widen`` (rad or m) beyond the box of q0 and q1.
    Returns (k, nq) waypoints or None."""
    from ompl import base as ob
    from ompl import geometric as og

    _quiet_ompl()
    _seed_ompl(seed)
    robot = world.robot
    n = len(idx)
    wid = np.where(robot.angular_mask()[idx], widen, 0.2 * widen)
    lo = np.maximum(robot.q_lower[idx], np.minimum(q0[idx], q1[idx]) - wid)
    hi = np.minimum(robot.q_upper[idx], np.maximum(q0[idx], q1[idx]) + wid)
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
        # the field's bound alone (stricter than the path check's exact second opinion):
        # states proven only by it lie so near contact that the edges between them at
        # the resolution below would often dip in, and the path check throw the path away
        return not bool(world.check_many(full(state)[None], exact=False).colliding[0])

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    extent = float(space.getMaximumExtent())
    # about 2 deg between edge checks; the simplified path is re-checked at 0.5 deg / 5 mm
    si.setStateValidityCheckingResolution(min(0.05, math.radians(2.0) / max(extent, 1e-9)))
    start, goal = space.allocState(), space.allocState()
    for k in range(n):
        start[k] = float(q0[idx[k]])
        goal[k] = float(q1[idx[k]])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    solved = ss.solve(float(time_s))
    if not solved or not ss.haveExactSolutionPath():
        return None
    ss.simplifySolution(min(0.5, 0.3 * time_s))
    p = ss.getSolutionPath()
    W = np.array([full(p.getState(i)) for i in range(p.getStateCount())])
    W[0], W[-1] = q0, q1
    return W


GROUPS = (
    ("swing3", "suspension", "turn2"),
    ("turn1",),
    ("arm",),
    ("swing1", "swing2"),
)


def via_paths(world, q0, q1):
    """Two-leg paths through simple via postures: one group of positions (the wrist, the
    turntable, the flexible arm, the swings) moves first or last, or the arm is raised on the
    way. Returns the free path (3, nq) with the smallest time bound, or None."""
    from flexdrake.planning.timing import trapezoid_time

    robot = world.robot
    names = robot.position_names
    vias = []
    for g in GROUPS:
        sel = np.array([any(n.startswith(p) for p in g) for n in names])
        if not np.any(np.abs(q1 - q0)[sel] > 1e-6) or np.all(np.abs(q1 - q0)[~sel] < 1e-6):
            continue
        vias.append(np.where(sel, q1, q0))
        vias.append(np.where(sel, q0, q1))
    lift = 0.5 * (q0 + q1)
    i2 = robot.index("swing2")
    lift[i2] = max(robot.q_lower[i2], min(q0[i2], q1[i2]) - 0.35)
    vias.append(lift)

    def bound(v):
        return float(
            trapezoid_time(v - q0, robot.v_max, robot.a_max).max()
            + trapezoid_time(q1 - v, robot.v_max, robot.a_max).max()
        )

    vias = [v for v in vias if robot.limit_violation(v) <= 1e-9]
    if not vias:
        return None
    ok = ~world.check_many(np.array(vias)).colliding
    for v in sorted([v for v, k in zip(vias, ok, strict=True) if k], key=bound)[:5]:
        W = np.array([q0, v, q1])
        if not _fast_check_path(world, W).colliding:
            return W
    return None


def plan_path(
    world, q0, q1, seed: int = 0, time_s: float = 1.5, attempts: int = 2, direct: bool = True
) -> PathResult:
    """The path from q0 to q1 (nq,): straight when free, else RRTConnect (see module).
    ``direct=False`` skips the straight and via paths (a re-plan after the timed trajectory
    along them failed its re-check)."""
    from flexdrake.planning.recheck import contact_lines

    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    straight = _fast_check_path(world, np.array([q0, q1]))
    if not straight.colliding and direct:
        return PathResult(Status.OK, "straight", np.array([q0, q1]), straight_free=True)
    lines = contact_lines(straight.report) if straight.report is not None else []
    W = via_paths(world, q0, q1) if direct else None
    if W is not None:
        return PathResult(Status.OK, "via", W, contacts=lines)
    idx = moving_indices(world.robot, q0, q1)
    for a in range(attempts):
        # each attempt: a wider box and twice the time
        widen = 0.6 if a == 0 else math.pi
        W = rrt_connect(world, q0, q1, idx, seed + 7919 * a, time_s * 2**a, widen)
        if W is None:
            continue
        rep = _fast_check_path(world, W)
        if not rep.colliding:
            return PathResult(Status.OK, "rrtconnect", W, contacts=lines)
    return PathResult(
        Status.COLLIDING,
        "rrtconnect",
        None,
        f"the straight motion is blocked ({straight.reason}) and RRTConnect found no free "
        f"path in {attempts} attempts ({time_s * (2**attempts - 1):.1f} s)",
        lines,
    )
