"""The operator's sequence for a planned activity: one console part at a time, from each
step's goal posture to the next.

For a motion step the posture change is split into single-part moves (turn1, swing1, swing2,
bend_up/down, bend_left/right, swing3, suspension, turn2, grip). The console bends the four
flexible joints together, so a bend move keeps the planned posture's *total* bend per axis
(and so the hand's direction); the tcp then differs from the plan by ``tcp_error_m``.

The order of the moves is searched with the world: a depth-first search over the orders in
which every single-part move (the straight joint motion of that part) is collision-free
(``World.check_path``), trying first what an operator does first (raise, retract, turn,
extend, lower, judged by the tcp's motion), with the failed sets remembered. Where no order
is free, the step is split at postures taken from the planned path (recursively), and
failing that the preferred order is kept and the step is reported as colliding.

A drive step is turn, drive (forwards or backwards, whichever turns less), turn; when that is
blocked, the legs of the planned drive are followed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.manual.ops import WAIT, Operation
from flexdrake.results import Result, Status

TURN_PARTS = ("turn1", "crawler_turn")


@dataclass
class StepGoal:
    """One step to derive: its goal posture q_goal (nq,), the planned path from the previous
    goal (k, nq) or None, and for ``wait`` the seconds."""

    name: str
    kind: str
    q_goal: np.ndarray
    path: np.ndarray | None = None
    seconds: float = 0.0
    task: dict = field(default_factory=dict)  # turn / cut: the plan's task figures


@dataclass
class DeriveConfig:
    """min_deg, min_m : smaller moves are left out (an operator would not make them);
    max_checks : single-move checks per step before falling back to the planned path;
    max_split : how many times a step may be halved at planned postures;
    fit_tcp : for reach and move_tcp steps, fit the console's moves (bends equal) so that the
        tcp reaches the planned tcp pose, instead of only keeping the total bend."""

    min_deg: float = 0.05
    min_m: float = 0.001
    max_checks: int = 120
    max_split: int = 3
    fit_tcp: bool = True


@dataclass
class Derivation(Result):
    """The derived sequence. ``operations`` (not in the JSON) is the editable list;
    ``steps`` per step: name, kind, first (index of its first operation), operations
    (count), order (parts), splits, free (every move checked free), tcp_error_m."""

    status: Status
    reason: str
    n_operations: int = 0
    steps: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    checks: int = 0
    operations: list = field(default_factory=list, metadata={"json": False})
    q_end: np.ndarray | None = field(default=None, metadata={"json": False})


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class _Deriver:
    def __init__(self, world, config: DeriveConfig):
        self.world, self.robot, self.config = world, world.robot, config
        r = self.robot
        self.ix, self.iy, self.iz = (r.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
        self.checks = 0
        self.angular = r.angular_mask()
        # console groups: parts sharing one set of positions (bend_up/bend_down ...)
        self.groups: list[tuple[list[int], list[tuple[str, np.ndarray]]]] = []
        seen = {}
        for p in r.parts.values():
            if p.kind == "heading" or p.name == "crawler_turn":
                continue
            idx = tuple(r.index(n) for n, _ in p.positions)
            signs = np.array([s for _, s in p.positions], float)
            if idx not in seen:
                seen[idx] = len(self.groups)
                self.groups.append((list(idx), []))
            self.groups[seen[idx]][1].append((p.name, signs))

    # -- moves ---------------------------------------------------------------------------
    def small(self, part: str, amount: float) -> bool:
        unit = self.robot.parts[part].unit
        lim = math.radians(self.config.min_deg) if unit == "rad" else self.config.min_m
        return abs(amount) < lim

    def arm_moves(self, q_from, q_to, allowed=None) -> list[tuple[str, float, np.ndarray]]:
        """Single-part moves (part, amount, dq (nq,)) from q_from towards q_to (no crawler);
        only of the groups with a position in ``allowed`` ((nq,) bool; None: all)."""
        out = []
        for idx, members in self.groups:
            if allowed is not None and not allowed[idx].any():
                continue
            d = q_to[idx] - q_from[idx]
            name, signs = members[0]
            amount = float(np.mean(d * signs))  # a bend keeps the total bend
            if len(members) > 1 and amount < 0:
                name, signs = members[1]
                amount = float(np.mean(d * signs))
            if self.small(name, amount):
                continue
            dq = np.zeros(self.robot.nq)
            dq[idx] = amount * signs
            out.append((name, amount, dq))
        return out

    def free(self, qa, qb) -> bool:
        self.checks += 1
        return self.world.check_path(np.array([qa, qb])).free

    def preference(self, part: str, q, dq) -> float:
        if part in TURN_PARTS:
            return 2.0
        if part == "suspension":  # the hand's slide: extend out, retract in
            return 3.0 if dq[self.robot.index("suspension")] > 0 else 1.0
        r = self.robot
        a, b = r.p_WTcp(q), r.p_WTcp(q + dq)
        base = q[[self.ix, self.iy]]
        dz = b[2] - a[2]
        dr = np.linalg.norm(b[:2] - base) - np.linalg.norm(a[:2] - base)
        if dz > 0.01:
            return 0.0  # raise
        if dz < -0.01:
            return 4.0  # lower
        return 1.0 if dr < 0 else 3.0  # retract before turning, extend after

    def order(self, q0, moves):
        """A collision-free order of ``moves`` from q0 (list of indices), or None."""
        n = len(moves)
        failed: set[int] = set()
        budget = [self.config.max_checks]

        def dfs(mask: int, q):
            if mask == (1 << n) - 1:
                return []
            if mask in failed or budget[0] <= 0:
                return None
            todo = [k for k in range(n) if not mask >> k & 1]
            todo.sort(key=lambda k: self.preference(moves[k][0], q, moves[k][2]))
            for k in todo:
                if mask | 1 << k in failed:
                    continue
                budget[0] -= 1
                q1 = q + moves[k][2]
                if self.free(q, q1):
                    rest = dfs(mask | 1 << k, q1)
                    if rest is not None:
                        return [k, *rest]
                if budget[0] <= 0:
                    return None
            failed.add(mask)
            return None

        return dfs(0, np.asarray(q0, float))

    def preferred(self, q0, moves):
        q, out, todo = np.asarray(q0, float), [], list(range(len(moves)))
        while todo:
            todo.sort(key=lambda k: self.preference(moves[k][0], q, moves[k][2]))
            k = todo.pop(0)
            out.append(k)
            q = q + moves[k][2]
        return out

    # -- steps ---------------------------------------------------------------------------
    def fit(self, q, q_goal, moves, allowed=None):
        """Moves whose amounts put the tcp where the planned posture puts it (position, and
        the gripper's axes), within the console's rule (the bends equal), by least squares
        from the projected moves; moves below ``min_deg`` / ``min_m`` are then left out and
        the rest fitted again. Kept only when it brings the tcp closer."""
        from scipy.optimize import least_squares

        r = self.robot
        X_goal = r.X_WTcp(q_goal)
        p_goal, R_goal = X_goal.translation().copy(), X_goal.rotation().matrix().copy()
        groups = [
            (idx, members)
            for idx, members in self.groups
            if members[0][0] != "grip" and (allowed is None or allowed[idx].any())
        ]

        def err(qq):
            X = r.X_WTcp(qq)
            R = X.rotation().matrix()
            return np.concatenate(
                [X.translation() - p_goal, 0.5 * (R[:, 2] - R_goal[:, 2]),
                 0.2 * (R[:, 0] - R_goal[:, 0])]
            )  # fmt: skip

        def solve(active, x0):
            lo, hi = [], []
            for k in active:
                idx, members = groups[k]
                signs = members[0][1]
                a_lo = np.where(signs > 0, r.q_lower[idx] - q[idx], q[idx] - r.q_upper[idx])
                a_hi = np.where(signs > 0, r.q_upper[idx] - q[idx], q[idx] - r.q_lower[idx])
                lo.append(float(np.max(a_lo)))
                hi.append(float(np.min(a_hi)))
            lo, hi = np.array(lo), np.array(hi)
            x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
            if not len(active):
                return x0
            res = least_squares(
                lambda x: err(self._q_fit(q, groups, active, x)), x0, bounds=(lo, hi),
                xtol=1e-10, ftol=1e-10, max_nfev=200,
            )  # fmt: skip
            return res.x

        start = {m[0]: m[1] for m in moves}
        x0, active = [], list(range(len(groups)))
        for _idx, members in groups:
            a = 0.0
            for name, signs in members:
                if name in start:
                    a = start[name] * (1.0 if signs[0] == members[0][1][0] else -1.0)
            x0.append(a)
        x = solve(active, np.array(x0))
        keep = [k for k in active if not self.small(groups[k][1][0][0], x[k])]
        x = solve(keep, x[keep]) if keep else np.zeros(0)
        q_fit = self._q_fit(q, groups, keep, x)
        base = self._end(q, moves)
        if np.linalg.norm(err(q_fit)[:3]) >= np.linalg.norm(err(base)[:3]):
            return moves
        out = [m for m in moves if m[0] == "grip"]
        for k, a in zip(keep, x, strict=True):
            idx, members = groups[k]
            name, signs = members[0]
            if len(members) > 1 and a < 0:
                name, signs, a = members[1][0], members[1][1], -a
            if self.small(name, a):
                continue
            dq = np.zeros(r.nq)
            dq[idx] = a * signs
            out.append((name, float(a), dq))
        return out

    @staticmethod
    def _q_fit(q, groups, active, x):
        out = np.array(q, float)
        for k, a in zip(active, np.atleast_1d(x), strict=True):
            idx, members = groups[k]
            out[idx] += a * members[0][1]
        return out

    def motion(self, q0, q_goal, path, depth: int, fit: bool = False, allowed=None):
        """(ops as (part, amount), q_end, free, splits); only the groups with a position in
        ``allowed`` move (those the plan moves in this step)."""
        q0 = np.asarray(q0, float)
        pre, q, free = self.crawler_block(q0, q_goal, None)
        moves = self.arm_moves(q, q_goal, allowed)
        if fit:
            moves = self.fit(q, q_goal, moves, allowed)
        order = self.order(q, moves)
        if order is not None:
            return pre + [(moves[k][0], moves[k][1]) for k in order], self._end(q, moves), free, 0
        if path is not None and len(path) > 2 and depth < self.config.max_split:
            mid = path[len(path) // 2]
            a = self.motion(q0, mid, path[: len(path) // 2 + 1], depth + 1, False, allowed)
            b = self.motion(a[1], q_goal, path[len(path) // 2 :], depth + 1, fit, allowed)
            return a[0] + b[0], b[1], a[2] and b[2], 1 + a[3] + b[3]
        order = self.preferred(q, moves)
        return pre + [(moves[k][0], moves[k][1]) for k in order], self._end(q, moves), False, 0

    def _end(self, q, moves):
        return q + sum((m[2] for m in moves), np.zeros(self.robot.nq))

    def crawler_block(self, q0, q_goal, path):
        """Turn, drive, turn from q0's base to q_goal's base (arm kept); the planned legs
        when the direct ones are blocked. Returns (ops, q_end, free)."""
        q = np.asarray(q0, float).copy()
        goal = np.asarray(q_goal, float)
        dx, dy = goal[self.ix] - q[self.ix], goal[self.iy] - q[self.iy]
        dist = math.hypot(dx, dy)
        dyaw_total = _wrap(goal[self.iz] - q[self.iz])
        if dist < self.config.min_m and self.small("crawler_turn", dyaw_total):
            return [], q, True
        legs = []
        if dist >= self.config.min_m:
            head = math.atan2(dy, dx)
            tf, tb = _wrap(head - q[self.iz]), _wrap(head + math.pi - q[self.iz])
            sign = 1.0 if abs(tf) + abs(_wrap(goal[self.iz] - head)) <= abs(tb) + abs(
                _wrap(goal[self.iz] - head - math.pi)
            ) else -1.0  # fmt: skip
            legs.append(("crawler_turn", tf if sign > 0 else tb))
            legs.append(("crawler_forward", sign * dist))
            yaw_after = head if sign > 0 else head + math.pi
            legs.append(("crawler_turn", _wrap(goal[self.iz] - yaw_after)))
        else:
            legs.append(("crawler_turn", dyaw_total))
        legs = [(p, a) for p, a in legs if not self.small(p, a)]
        ops, q_end, ok = self.apply_legs(q, legs)
        if not ok and path is not None:
            legs = self.legs_from_path(path)
            ops2, q_end2, ok2 = self.apply_legs(q, legs)
            if ok2:
                return ops2, q_end2, True
        return ops, q_end, ok

    def apply_legs(self, q, legs):
        ok, out, q = True, [], q.copy()
        for part, amount in legs:
            q1 = q.copy()
            if part == "crawler_turn":
                q1[self.iz] += amount
            else:
                q1[self.ix] += math.cos(q[self.iz]) * amount
                q1[self.iy] += math.sin(q[self.iz]) * amount
            ok = self.free(q, q1) and ok
            out.append((part, amount))
            q = q1
        return out, q, ok

    def legs_from_path(self, path):
        """Turn / drive legs of a planned drive (k, nq): runs of steps that turn or move."""
        P = np.asarray(path, float)
        d = np.diff(P, axis=0)
        turn = np.abs(d[:, self.iz]) > 1e-9
        move = np.hypot(d[:, self.ix], d[:, self.iy]) > 1e-9
        kind = np.where(move, 1, np.where(turn, 0, -1))
        legs = []
        k = 0
        while k < len(kind):
            if kind[k] < 0:
                k += 1
                continue
            j = k
            while j + 1 < len(kind) and kind[j + 1] == kind[k]:
                j += 1
            a, b = P[k], P[j + 1]
            if kind[k] == 0:
                legs.append(("crawler_turn", float(b[self.iz] - a[self.iz])))
            else:
                delta = b[[self.ix, self.iy]] - a[[self.ix, self.iy]]
                heading = np.array([math.cos(a[self.iz]), math.sin(a[self.iz])])
                legs.append(("crawler_forward", float(delta @ heading)))
            k = j + 1
        return [(p, a) for p, a in legs if not self.small(p, a)]


def derive(world, start_q, goals: list[StepGoal], config: DeriveConfig | None = None):
    """Derive the operator's sequence through ``goals`` from ``start_q`` (nq,).

    Returns a :class:`Derivation` (ok when every single-part move was checked free,
    colliding otherwise, naming the steps)."""
    config = config or DeriveConfig()
    d = _Deriver(world, config)
    robot = world.robot
    q = world.check_q(start_q, "start_q").astype(float)
    ops: list[Operation] = []
    steps, warnings, bad, infeasible = [], [], [], []
    for g in goals:
        manual_task: dict = {}
        first = len(ops)
        free, splits = True, 0
        if g.kind == "wait":
            pairs = [(WAIT, None)] if g.seconds > 0 else []
            q_end = q
        elif g.kind == "drive":
            pairs, q_end, free = d.crawler_block(q, g.q_goal, g.path)
        elif g.kind in ("turn", "cut") and g.task and g.path is not None:
            from flexdrake.manual.staircase import task_ops

            pairs, q_end, free, manual_task = task_ops(d, q, g)
            if manual_task["status"] != "ok":
                infeasible.append(f"step {g.name!r}: {manual_task['reason']}")
        else:
            fit = config.fit_tcp and g.kind in ("reach", "move_tcp")
            allowed = None
            if g.path is not None and len(g.path):
                span = np.abs(np.asarray(g.path, float) - g.path[0]).max(axis=0)
                allowed = span > np.where(d.angular, math.radians(config.min_deg), config.min_m)
            pairs, q_end, free, splits = d.motion(q, g.q_goal, g.path, 0, fit, allowed)
        for part, amount in pairs:
            if part == WAIT:
                ops.append(Operation(WAIT, None, float(g.seconds), 1.0, f"step {g.name}"))
            else:
                ops.append(Operation(part, float(amount), None, 1.0, f"step {g.name}"))
        tcp_err = float(np.linalg.norm(robot.p_WTcp(q_end) - robot.p_WTcp(g.q_goal)))
        if not free:
            bad.append(g.name)
            warnings.append(
                f"step {g.name!r}: no collision-free order of single-part moves found"
                + (f" (split {splits} times along the planned path)" if splits else "")
            )
        steps.append(
            {
                "name": g.name,
                "kind": g.kind,
                "first": first,
                "operations": len(ops) - first,
                "order": [p for p, _ in pairs],
                "splits": splits,
                "free": free,
                "tcp_error_m": tcp_err,
            }
            | ({"task": manual_task} if manual_task else {})
        )
        q = q_end
    status = Status.OK if not bad else Status.COLLIDING
    reason = "" if not bad else f"no free single-part order for step(s) {', '.join(bad)}"
    if infeasible:
        status, reason = Status.INFEASIBLE, "; ".join(infeasible)
    return Derivation(
        status=status,
        reason=reason,
        n_operations=len(ops),
        steps=steps,
        warnings=warnings,
        checks=d.checks,
        operations=ops,
        q_end=q,
    )


def goals_from_plan(plan, activity=None) -> list[StepGoal]:
    """One :class:`StepGoal` per planned step: the goal posture is the plan's trajectory at
    the step's end, its path the trajectory between the step's start and end."""
    traj = plan.trajectory
    t, Q = np.asarray(traj.t, float), np.asarray(traj.q, float)
    out = []
    for s in plan.steps:
        if Status(s.status) is not Status.OK:
            break
        a = int(np.searchsorted(t, s.t_start_s - 1e-9))
        b = min(int(np.searchsorted(t, s.t_end_s - 1e-9)), len(t) - 1)
        seconds = float(s.duration_s) if s.kind == "wait" else 0.0
        g = StepGoal(s.name, s.kind, Q[b].copy(), Q[a : b + 1].copy(), seconds)
        g.task = dict(getattr(s, "task", None) or {})
        out.append(g)
    return out
