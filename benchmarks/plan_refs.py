"""The OMPL side of the rooms benchmark (``benchmarks/plan_rooms.py``): the reference
durations (BIT* with a time objective, then the planner's own shortcuts and timing) and the
feasibility probe of a failed step (a free path found by BIT* or by RRTConnect, planners
that are not flexdrake's, proves the step feasible; none proves nothing).

Both run OMPL over the joints that move between the two postures, within the joint limits,
with the planner's validity test (``World.check_many``; the exact second opinion at the two
ends) and its edge check (``World.check_path``'s samples), and accept a solution only when
``World.check_path`` passes it whole.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np


def _setup(world, q0, q1, seed: int):
    """(SimpleSetup, full, keep): OMPL over the positions that differ between q0 and q1
    (nq,), seeded; ``full(state) -> (nq,)`` the posture of a state; ``keep``: the Python
    objects OMPL refers to (hold them while the setup is used)."""
    from ompl import base as ob
    from ompl import geometric as og

    from flexdrake.planning.path import _EdgeValidator, _quiet_ompl, moving_indices, seed_ompl

    robot = world.robot
    idx = moving_indices(robot, q0, q1)
    n = len(idx)
    _quiet_ompl()
    seed_ompl(seed)
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for k in range(n):
        bounds.setLow(k, float(robot.q_lower[idx[k]]))
        bounds.setHigh(k, float(robot.q_upper[idx[k]]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    base = np.asarray(q0, float)

    def full(state, base=base):
        q = base.copy()
        q[idx] = [state[k] for k in range(n)]
        return q

    ends = (np.asarray(q0, float), np.asarray(q1, float))

    def valid(s, ends=ends):
        q = full(s)
        exact = any(np.allclose(q, e, rtol=0.0, atol=1e-12) for e in ends)
        return bool(world.check_many(q[None], exact=exact).free[0])

    ss.setStateValidityChecker(valid)
    si.setMotionValidator(_EdgeValidator(si, world, full, ends))
    start, goal = space.allocState(), space.allocState()
    for k in range(n):
        start[k], goal[k] = float(q0[idx[k]]), float(q1[idx[k]])
    ss.setStartAndGoalStates(start, goal)
    return ss, full, (space, si, start, goal, valid)


def _solution(ss, full, world, q0, q1):
    """The solution path (k, nq) with its exact ends if it passes ``World.check_path``, or
    None."""
    if not ss.haveExactSolutionPath():
        return None
    p = ss.getSolutionPath()
    W = np.array([full(p.getState(i)) for i in range(p.getStateCount())])
    W[0], W[-1] = q0, q1
    return W if world.check_path(W).free else None


def witness_path(world, q0, q1, seed: int, time_s: float = 10.0):
    """A free path (k, nq) from q0 to q1 (nq,) - the straight segment when it is free, else
    OMPL's RRTConnect within ``time_s`` - or None (feasibility unknown)."""
    from ompl import geometric as og

    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    if world.check_path(np.array([q0, q1])).free:
        return np.array([q0, q1])
    ss, full, _keep = _setup(world, q0, q1, seed)  # _keep: alive while ss is used
    ss.setPlanner(og.RRTConnect(ss.getSpaceInformation()))
    ss.solve(float(time_s))
    return _solution(ss, full, world, q0, q1)


def reference_run(world, act, q0, q1, time_s: float, seed: int) -> float:
    """The duration (s) of one BIT* run with a time objective (per edge the rest-to-rest
    trapezoid time, max over the joints, and the pump), ``time_s`` of CPU time, shortened by the
    planner's time-aware shortcuts and timed as the planner times a detour (no KTO); nan
    when it found no free path."""
    from ompl import base as ob
    from ompl import geometric as og

    from flexdrake.planning.path import PathResult
    from flexdrake.planning.plan import Planner, PlannerConfig
    from flexdrake.planning.shortcut import shortcut
    from flexdrake.results import Status

    pl = Planner(act, world, PlannerConfig(refine=False, progress=False))
    cost = pl.segment_cost
    ss, full, _keep = _setup(world, q0, q1, seed)  # _keep: alive while ss is used
    si = ss.getSpaceInformation()

    class TimeObjective(ob.OptimizationObjective):
        def stateCost(self, s):
            return ob.Cost(0.0)

        def motionCost(self, s1, s2):
            return ob.Cost(float(cost(full(s1)[None], full(s2)[None])[0]))

        def motionCostHeuristic(self, s1, s2):
            return self.motionCost(s1, s2)

    obj = TimeObjective(si)
    ss.setOptimizationObjective(obj)
    ss.setPlanner(og.BITstar(si))
    # ``time_s`` of this process's CPU time (all its threads): the same work on a busy
    # machine as on an idle one
    t_end = time.process_time() + float(time_s)
    ptc = ob.PlannerTerminationCondition(lambda: time.process_time() > t_end)
    ss.solve(ptc)
    W = _solution(ss, full, world, q0, q1)
    if W is None:
        return math.nan
    Ws = shortcut(world, W, cost, seed=seed)
    out = pl.checked(world, pl.detour(world, PathResult(Status.OK, "bitstar", Ws, raw=W), q1))
    return float(out.timed.duration) if Status(out.status).ok else math.nan


def reference_duration(world, act, q0, q1, time_s: float, runs: int, seed: int, cache=None):
    """The best (s) of ``runs`` :func:`reference_run` s (seeds ``seed + r``), nan if none
    found a path; each run's figure kept in ``cache`` (:class:`RefCache`, optional)."""
    best = math.nan
    for r in range(runs):
        if cache is None:
            d = reference_run(world, act, q0, q1, time_s, seed + r)
        else:
            d = cache.get(
                cache.run_key(seed, r, time_s, q0, q1),
                lambda r=r: reference_run(world, act, q0, q1, time_s, seed + r),
            )
        best = float(np.fmin(best, d))  # nan: no path in that run
    return best


class RefCache:
    """Reference runs already made, kept in a JSON-lines file (``--ref-cache``): one line per
    run, keyed by the run's seed and index, its time, and the step's start and goal postures
    (rounded to 1e-9). A later run whose plan starts and ends a step in the same postures
    reuses the figure (a reference run depends on nothing else but the shortcut and timing
    code), and three runs reuse the one of an earlier single-run benchmark; any other run is
    made and appended. Lines from before the per-run keys (``{room}/{step}/{runs}x{time}``)
    are read as their first run when they were of one run."""

    def __init__(self, path):
        import json

        self.path = Path(path) if path else None
        self.known: dict = {}
        if self.path is not None and self.path.exists():
            for line in self.path.read_text().splitlines():
                if line.strip():
                    d = json.loads(line)
                    self.known[d["key"]] = d["ref"]

    @staticmethod
    def run_key(seed, r, time_s, q0, q1) -> str:
        qs = ",".join(f"{x:.9f}" for x in np.concatenate([q0, q1]))
        return f"run/{seed}/{r}/{time_s:g}/{qs}"

    @staticmethod
    def _legacy(key: str) -> str | None:
        """The key a single-run benchmark of session 9 gave run 0 (room, step = seed // 10,
        seed % 10)."""
        _, seed, r, time_s, qs = key.split("/", 4)
        if r != "0":
            return None
        room, step = divmod(int(seed), 10)
        return f"{room}/{step}/1x{time_s}/{qs}"

    def get(self, key, compute):
        for k in (key, self._legacy(key)):
            if k is not None and k in self.known:
                return self.known[k]
        ref = float(compute())
        self.known[key] = ref
        if self.path is not None:
            import json

            with open(self.path, "a") as fh:
                fh.write(json.dumps({"key": key, "ref": ref}) + "\n")
        return ref
