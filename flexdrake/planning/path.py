"""Stage 2, the path: the straight joint-space segment when ``World.check_path`` calls it free,
else via paths, a batched bidirectional RRT, a lazy roadmap (:mod:`.roadmap`) and OMPL's
RRTConnect with the World as its validity checker (:func:`plan_path`), then time-aware
shortcuts (:mod:`.shortcut`) and a final ``check_path`` at 0.5 deg / 5 mm.

The searches plan over the moving positions only (the others stay at the start's values);
OMPL's random generator is re-seeded before every search (:func:`seed_ompl`), so the same
seed gives the same path in one process as in a fresh one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from flexdrake.planning.recheck import check_path as _fast_check_path
from flexdrake.results import Status


@dataclass
class PathResult:
    """status : ok | failed (no free path found; not a proof); planner : straight | via |
    rrtconnect;
    waypoints : (k, nq); reason; contacts : lines of the first contact of the straight
    segment (when blocked)."""

    status: Status
    planner: str
    waypoints: np.ndarray | None = None
    reason: str = ""
    contacts: list[str] = field(default_factory=list)
    straight_free: bool = False
    raw: np.ndarray | None = None  # (k0, nq): the path before the shortcuts
    shortcut: dict = field(default_factory=dict)  # the shortcutting's counts


_OMPL_FIRST_SEED = 20_201  # OMPL's seed generator starts here in every process
_OMPL_STREAMS = 1009


def seed_ompl(seed: int) -> None:
    """Make OMPL's next random draws a function of ``seed`` alone, in any process and after
    any earlier planning. OMPL has one process-wide seed generator: every RNG (a planner's
    sampler, its nearest-neighbour structure, the simplifier) takes its seed from it when it
    is constructed, and ``RNG.setSeed`` restarts the generator at the *first* seed ever set
    (it can be set once). So: set it (once, to a constant), restart it, and skip
    ``seed mod 1009`` seeds by constructing throwaway RNGs; the planners are constructed after
    this call. Two calls with the same seed give the same draws (the same plan, when the
    planner stops on its first solution before its time limit); seeds 1009 apart share a
    stream. Not thread-safe: planning threads share the generator (use processes)."""
    from ompl import util as ou

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)  # "random number generation already started": we know
    try:
        ou.RNG.setSeed(_OMPL_FIRST_SEED)
        for _ in range(int(seed) % _OMPL_STREAMS):
            ou.RNG()
    finally:
        ou.setLogLevel(level)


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


def _edge_validator_class():
    from ompl import base as ob

    class EdgeValidator(ob.MotionValidator):
        """OMPL's motion check of an edge as one ``check_many`` batch of its samples."""

        def __init__(self, si, world, full, ends=()):
            super().__init__(si)
            self.world, self.full, self.ends = world, full, ends

        def checkMotion(self, s1, s2, *rest):
            from flexdrake.world.paths import densify

            W = np.array([self.full(s1), self.full(s2)])
            Q, _ = densify(self.world, W, np.array([0.0, 1.0]), math.radians(1.0), 0.01)
            if self.world.check_many(Q, exact=False).free.all():
                return True
            # an edge from the start or the goal (free by the exact check, possibly within
            # the field's bound of the room): the exact second opinion decides
            if any(np.allclose(w, e, rtol=0.0, atol=1e-12) for w in W for e in self.ends):
                return bool(self.world.check_many(Q, exact=True).free.all())
            return False

    return EdgeValidator


def _EdgeValidator(si, world, full, ends=()):
    return _edge_validator_class()(si, world, full, ends)


def rrt_connect(world, q0, q1, idx, seed: int, time_s: float = 3.0, widen: float = 0.6):
    """OMPL RRTConnect from q0 to q1 (nq,), moving positions ``idx`` within the joint limits
    and ``widen`` (rad or m) beyond the box of q0 and q1; edges checked in batches; OMPL's
    generator re-seeded first (:func:`seed_ompl`). Returns the raw (k, nq) waypoints (to be
    shortened by :func:`flexdrake.planning.shortcut.shortcut`) or None."""
    from ompl import base as ob
    from ompl import geometric as og

    _quiet_ompl()
    seed_ompl(seed)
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

    ends = (np.asarray(q0, float), np.asarray(q1, float))

    def valid(state) -> bool:
        # the field's bound alone (stricter than the path check's exact second opinion):
        # states proven only by it lie so near contact that the edges between them at
        # the resolution below would often dip in, and the path check throw the path away;
        # the start and the goal (free by the exact check) by the exact second opinion
        q = full(state)
        exact = any(np.allclose(q, e, rtol=0.0, atol=1e-12) for e in ends)
        return bool(world.check_many(q[None], exact=exact).free[0])

    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    # every edge checked as one batch (one check_many call, not one Python call per state),
    # at the path check's samples (0.5 deg / 5 mm) with the field's bound alone (stricter
    # than the path check's exact second opinion: its edges pass the path check)
    si.setMotionValidator(_EdgeValidator(si, world, full, ends))
    start, goal = space.allocState(), space.allocState()
    for k in range(n):
        start[k] = float(q0[idx[k]])
        goal[k] = float(q1[idx[k]])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    solved = ss.solve(float(time_s))
    if not solved or not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    W = np.array([full(p.getState(i)) for i in range(p.getStateCount())])
    W[0], W[-1] = q0, q1
    return W


def birrt(
    world,
    q0,
    q1,
    idx,
    seed: int,
    time_s: float = 3.0,
    widen: float = 0.6,
    batch: int = 16,
    step: float = 0.3,
    connect: float = 0.8,
    iterations: int | None = None,
    goals=None,
    stats: dict | None = None,
):
    """A bidirectional RRT with batched checks (issue 20 §2): every iteration grows one tree
    towards ``batch`` uniform samples in the box (``widen`` beyond q0 and q1, within the
    limits; a quarter of them nodes of the other tree), checks all new edges as one
    ``check_many`` batch (2 deg / 2 cm, the field's bound alone; the path found is checked at
    0.5 deg / 5 mm), then tries to join each new node to its nearest
    node of the other tree (edges up to ``connect`` rad, again one batch) and swaps the trees.
    Distances: Euclidean over the moving positions ``idx``, lengths x 5. Seeded numpy draws:
    the same seed gives the same path. ``iterations``: the budget in iterations (then the
    result does not depend on the machine's speed; ``time_s`` is a wall-time cap), else
    ``time_s`` alone. ``goals`` (g, nq): more free goal postures, roots of the goal tree
    beside q1 (the path ends at whichever it reaches first). ``stats``: a dict given gets
    ``iterations`` (the iterations run). Returns (k, nq) waypoints (W[-1] the goal reached)
    or None."""
    import time as _time

    from flexdrake.world.paths import check_paths

    robot = world.robot
    rng = np.random.default_rng(seed)
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    G = (
        np.vstack([q1[None], np.asarray(goals, float).reshape(-1, len(q1))])
        if goals is not None
        else q1[None]
    )
    wid = np.where(robot.angular_mask()[idx], widen, 0.2 * widen)
    lo = np.maximum(robot.q_lower[idx], np.minimum(q0[idx], q1[idx]) - wid)
    hi = np.minimum(robot.q_upper[idx], np.maximum(q0[idx], G[:, idx].max(axis=0)) + wid)
    lo = np.maximum(robot.q_lower[idx], np.minimum(lo, G[:, idx].min(axis=0) - wid))
    w = np.where(robot.angular_mask()[idx], 1.0, 5.0)  # metric weights

    def full(X):
        Q = np.tile(q0, (len(X), 1))
        Q[:, idx] = X
        return Q

    trees = [
        {"X": q0[idx][None].copy(), "parent": np.array([-1])},
        {"X": G[:, idx].copy(), "parent": np.full(len(G), -1)},
    ]
    n_roots = (1, len(G))

    def nearest(T, P):
        d = (((T["X"][:, None, :] - P[None, :, :]) * w) ** 2).sum(axis=2)
        k = np.argmin(d, axis=0)
        return k, np.sqrt(d[k, np.arange(len(P))])

    def trace(T, k):
        out = []
        while k >= 0:
            out.append(T["X"][k])
            root = k
            k = int(T["parent"][k])
        return out, root

    # coarse edges (2 deg / 2 cm): the path is checked at 0.5 deg / 5 mm when found
    edge = dict(max_step_rad=math.radians(2.0), max_step_m=0.02, exact=False)
    t_end = _time.perf_counter() + float(time_s)
    a = 0
    it = 0
    while _time.perf_counter() < t_end and (iterations is None or it < iterations):
        it += 1
        A, B = trees[a], trees[1 - a]
        S = rng.uniform(lo, hi, (batch, len(idx)))
        m = batch // 4  # goal bias: towards the other tree
        S[:m] = B["X"][rng.integers(len(B["X"]), size=m)]
        k, d = nearest(A, S)
        frac = np.minimum(1.0, step / np.maximum(d, 1e-12))[:, None]
        new = A["X"][k] + frac * (S - A["X"][k])
        segs = [full(np.array([A["X"][kk], x])) for kk, x in zip(k, new, strict=True)]
        free = check_paths(world, segs, **edge)
        root = np.flatnonzero((k < n_roots[a]) & ~free)
        if len(root):  # from the start or the goal, which may lie within the field's
            # bound of the room (free by the exact second opinion): decided by it too
            edge_exact = dict(edge, exact=True)
            free[root] = check_paths(world, [segs[i] for i in root], **edge_exact)
        if free.any():
            base = len(A["X"])
            A["X"] = np.vstack([A["X"], new[free]])
            A["parent"] = np.concatenate([A["parent"], k[free]])
            added = np.arange(base, len(A["X"]))
            kb, db = nearest(B, A["X"][added])
            near = db <= connect
            if near.any():
                cand = [(int(i), int(j)) for i, j in zip(added[near], kb[near], strict=True)]
                ok = check_paths(
                    world, [full(np.array([A["X"][i], B["X"][j]])) for i, j in cand], **edge
                )
                for (i, j), f in zip(cand, ok, strict=True):
                    if f:
                        (pa, ra), (pb, rb) = trace(A, i), trace(B, j)
                        pa = pa[::-1]
                        X = np.array(pa + pb) if a == 0 else np.array(pb[::-1] + pa[::-1])
                        W = full(X)
                        W[0], W[-1] = q0, G[rb if a == 0 else ra]
                        if stats is not None:
                            stats["iterations"] = it
                        return W
        a = 1 - a
    if stats is not None:
        stats["iterations"] = it
    return None


GROUPS = (
    ("swing3", "suspension", "turn2"),
    ("turn1",),
    ("arm",),
    ("swing1", "swing2"),
)


def _group_mask(names, prefixes) -> np.ndarray:
    """(nq,) bool: the positions whose names start with one of ``prefixes``."""
    return np.array([any(n.startswith(p) for p in prefixes) for n in names])


def joint_groups(robot) -> list[np.ndarray]:
    """(nq,) bool masks of the joint groups a partial shortcut moves on their own: the
    groups of :data:`GROUPS` and the single swings and the wrist's turn."""
    names = robot.position_names
    out = [_group_mask(names, g) for g in GROUPS]
    for single in ("swing1", "swing2", "swing3", "turn2"):
        out.append(np.array([n == single for n in names]))
    return [m for m in out if m.any()]


def via_paths(world, q0, q1):
    """Two-leg paths through simple via postures: one group of positions (the wrist, the
    turntable, the flexible arm, the swings) moves first or last, or the arm is raised on the
    way. Returns the free path (3, nq) with the smallest time bound, or None."""
    from flexdrake.planning.timing import trapezoid_time

    robot = world.robot
    names = robot.position_names
    vias = []
    for g in GROUPS:
        sel = _group_mask(names, g)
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
    from flexdrake.world.paths import check_paths

    ok = world.check_many(np.array(vias)).free
    cands = sorted([v for v, k in zip(vias, ok, strict=True) if k], key=bound)[:6]
    paths = [np.array([q0, v, q1]) for v in cands]
    for W, free in zip(paths, check_paths(world, paths), strict=True):  # one batch
        if free:
            return W
    return None


def _retreats(history, q0, most: int = 3):
    """The ways back along ``history`` (free polylines (k_j, nq) in order, the last ending
    at q0 (nq,)): (m, nq) polylines from q0 back to the start of the last, the last two, ...
    polylines (up to ``most``). Nothing when the history does not end at q0."""
    hist = [np.atleast_2d(np.asarray(P, float)) for P in history if len(P) > 1]
    if not hist or not np.allclose(hist[-1][-1], q0, rtol=0.0, atol=1e-6):
        return
    back = [np.asarray(q0, float)[None]]
    for P in reversed(hist[-most:]):
        if not np.allclose(P[-1], back[-1][-1], rtol=0.0, atol=1e-6):
            return  # not one connected way back
        back.append(P[::-1][1:])
        yield np.vstack(back)


def _retrace(world, q0, q1, idx, goals, seed, roadmaps, history, time_s, iterations, found):
    """A free path (k, nq) from q0 back along the way the plan came (:func:`_retreats`) to
    where an earlier step started, and on from there to q1 or one of ``goals``: the straight
    segment, the batched RRT near the two postures, or a quarter of the roadmap's searches
    (most recent step first); None if none is found. ``found(W) -> bool``: the path check."""
    for R in _retreats(history, q0):
        h = R[-1]
        idx_h = np.union1d(idx, moving_indices(world.robot, h, q1))
        W = np.array([h, q1]) if found(np.array([h, q1])) else None
        if W is None:
            W = birrt(
                world, h, q1, idx_h, seed, 20 * time_s, 0.6, iterations=iterations, goals=goals
            )
        if W is None:
            W = _roadmap_path(world, h, q1, idx_h, goals, seed, roadmaps, 200)
        W = None if W is None else np.vstack([R, W[1:]])
        if found(W):
            return W
    return None


def _roadmap_path(world, q0, q1, idx, goals, seed, cache, rounds):
    """A path over the lazy roadmap of ``world`` (built once per world and fixed positions,
    kept in ``cache``) to q1 or any of ``goals``; None if none was found in ``rounds``
    searches (a budget in work, not wall time: the same result on a busy machine)."""
    from flexdrake.planning import roadmap

    fixed = np.setdiff1d(np.arange(len(q0)), idx)
    key = (id(world), tuple(np.round(q0[fixed], 9)), tuple(idx))
    cache = {} if cache is None else cache
    rm = cache.get(key)
    if rm is None or rm.world is not world:
        rm = roadmap.build_roadmap(world, q0, idx, seed)
        rm.world = world
        cache[key] = rm
    G = q1[None] if goals is None else np.vstack([q1[None], np.asarray(goals, float)])
    W, _ = roadmap.search(world, rm, q0, G, time_s=120.0, max_rounds=rounds)
    return W


def plan_path(
    world,
    q0,
    q1,
    seed: int = 0,
    time_s: float = 1.5,
    attempts: int = 2,
    direct: bool = True,
    cost=None,
    goals=None,
    iterations: int = 60,
    roadmaps: dict | None = None,
    roadmap_rounds: int = 800,
    more_goals=None,
    history=(),
) -> PathResult:
    """The path from q0 to q1 (nq,), the first free one of: the straight segment; a via
    path; the batched RRT near the two postures (``iterations``); the lazy roadmap
    (:mod:`flexdrake.planning.roadmap`, ``roadmap_rounds`` searches; ``roadmaps``: a cache
    of roadmaps by world and fixed positions, kept between steps); the roadmap towards the
    goals ``more_goals()`` gives (a reach's IK across the arm's redundancy); the batched RRT
    within the limits (four times the iterations); OMPL's RRTConnect. Every path but the straight
    one is shortened by time-aware shortcuts when ``cost``
    (:func:`flexdrake.planning.shortcut.segment_time`) is given. ``direct=False`` skips the
    straight and via paths (a re-plan after the timed trajectory along them failed its
    re-check). ``goals`` (g, nq): other free goal postures the path may end at instead of
    q1 (its last row is the goal reached). ``history``: the free polylines (k_j, nq) the plan
    came along to q0, in order (the last ends at q0): when the roadmap finds no path, the
    path may go back along them to where an earlier step started and on from there
    (:func:`_retrace`). Status ok, or failed (no free path found: nothing is proven; the
    reason says what was tried)."""
    from flexdrake.planning.recheck import contact_lines
    from flexdrake.planning.shortcut import partial_shortcut, shortcut

    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    t_path = time.perf_counter()
    straight = _fast_check_path(world, np.array([q0, q1]))
    if straight.free and direct:
        return PathResult(Status.OK, "straight", np.array([q0, q1]), straight_free=True)
    lines = contact_lines(straight.report) if straight.report is not None else []

    def shortened(planner, W):
        stats: dict = {"search_s": time.perf_counter() - t_path}
        t_short = time.perf_counter()
        Ws = W
        if cost is not None:
            Ws = shortcut(world, W, cost, seed=seed, stats=stats)
            # then one joint group at a time (the wrist's swing out and back while the arm
            # turns), and full shortcuts again over what that straightened
            Ws = partial_shortcut(world, Ws, cost, joint_groups(world.robot), seed, stats=stats)
            if stats.get("partial_applied"):
                Ws = shortcut(world, Ws, cost, seed=seed + 1, rounds=3)
        stats["shortcut_s"] = time.perf_counter() - t_short
        return PathResult(Status.OK, planner, Ws, contacts=lines, raw=W, shortcut=stats)

    W = via_paths(world, q0, q1) if direct else None
    if W is not None:
        return shortened("via", W)
    idx = moving_indices(world.robot, q0, q1)
    t_start = time.perf_counter()
    tried: list[str] = []

    def found(W):
        return W is not None and _fast_check_path(world, W).free

    # 1. the batched bidirectional RRT near the two postures (a budget in iterations: the
    # same path on a busy machine as on an idle one; 20 x the time as a wall-time cap)
    W = birrt(world, q0, q1, idx, seed, 20 * time_s, 0.6, iterations=iterations, goals=goals)
    tried.append(f"a batched RRT ({iterations} iterations)")
    if found(W):
        return shortened("birrt", W)
    # 2. the lazy roadmap (drawn in, turned, extended), towards every goal known: half its
    # searches, then (2b) back the way the plan came, then the other half
    first = roadmap_rounds // 2 if len(history) else roadmap_rounds
    W = _roadmap_path(world, q0, q1, idx, goals, seed, roadmaps, first)
    tried.append(f"a lazy roadmap ({roadmap_rounds} searches)")
    if found(W):
        return shortened("roadmap", W)
    W = _retrace(world, q0, q1, idx, goals, seed, roadmaps, history, time_s, iterations, found)
    if W is not None:
        return shortened("retrace", W)
    if len(history):
        tried.append(f"back the way the plan came ({min(len(history), 3)} step(s)), on from there")
        W = _roadmap_path(world, q0, q1, idx, goals, seed, roadmaps, roadmap_rounds - first)
    if found(W):
        return shortened("roadmap", W)
    # 3. more goals across the arm's redundancy (a reach), the roadmap towards all of them
    extra = more_goals() if more_goals is not None else []
    if len(extra):
        G = np.asarray(extra, float)
        if goals is not None:
            G = np.vstack([np.asarray(goals, float).reshape(-1, len(q1)), G])
        W = _roadmap_path(world, q0, q1, idx, G, seed, roadmaps, roadmap_rounds)
        tried.append(f"the roadmap towards {len(extra)} more IK goals")
        if found(W):
            return shortened("roadmap", W)
    # 4. the batched RRT within the joint limits, four times the budget; OMPL's RRTConnect
    for a in range(1, attempts):
        its = iterations * 4**a
        t_a = time_s * 2**a
        W = birrt(
            world, q0, q1, idx, seed + 7919 * a, 20 * t_a, math.pi, iterations=its, goals=goals
        )
        tried.append(f"a batched RRT within the limits ({its} iterations)")
        if found(W):
            return shortened("birrt", W)
    t_c = time_s * 2 ** max(attempts - 1, 0)
    W = rrt_connect(world, q0, q1, idx, seed + 7919 * attempts, t_c, math.pi)
    tried.append(f"OMPL's RRTConnect ({t_c:.0f} s)")
    if found(W):
        return shortened("rrtconnect", W)
    spent = time.perf_counter() - t_start
    return PathResult(
        Status.FAILED,
        "birrt",
        None,
        f"the straight motion is blocked ({straight.reason}) and no free path was found: "
        f"{', '.join(tried)} ({spent:.1f} s)",
        lines,
    )
