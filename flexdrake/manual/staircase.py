"""The manual way of a task step: the best one-part-at-a-time approximation of the task path
within ``tol_m`` (a staircase), or ``infeasible`` with the reason.

At the console the operator moves one part at a time (a bend moves the four joints of its
set together). A task path (the cut, the rim) is followed in chunks: for each chunk the
part amounts that put the tool point on the task path at the chunk's end (with the tool axis
along the path's, Newton steps in the console's own coordinates), then those parts one after
the other, largest first. A chunk is kept when the tool point stays within ``tol_m`` of the
task path (and the axis within ``tol_deg``) along every single-part move (each sampled by
forward kinematics); otherwise it is halved. A chunk shorter than ``min_chunk_m`` that still
leaves the tolerance means no single-part sequence stays within it there: infeasible, with the
arc length and the deviation.

A coaxial valve turn is one console part (turn2) already: its strokes are single-part moves
and pass unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

MIN_CHUNK_M = 5e-4
SAMPLES_PER_MOVE = 8


@dataclass
class Staircase:
    """status ok | infeasible; reason; pairs [(part, amount)]; q_end (nq,); chunks;
    max_deviation_m, max_angle_rad over the single-part moves; s_reached_m."""

    status: str
    reason: str = ""
    pairs: list = field(default_factory=list)
    q_end: np.ndarray | None = None
    chunks: int = 0
    max_deviation_m: float = 0.0
    max_angle_rad: float = 0.0
    s_reached_m: float = 0.0


class _Console:
    """Console coordinates: one amount per group (bend_up/down share one), q = q0 + S x."""

    def __init__(self, deriver, p_T, a_T):
        from flexdrake.ik.track import Tracker

        r = deriver.robot
        self.d = deriver
        self.groups = []
        cols = []
        for idx, members in deriver.groups:
            _name, signs = members[0]
            if any(r.position_names[i].startswith("crawler") for i in idx):
                continue
            col = np.zeros(r.nq)
            col[idx] = signs
            cols.append(col)
            self.groups.append((idx, members))
        self.S = np.array(cols).T  # (nq, ng)
        free = np.zeros(r.nq, bool)
        self.tr = Tracker(r, np.ones(r.nq, bool), p_T, a_T)
        self.free = free
        self.lower, self.upper = np.asarray(r.q_lower), np.asarray(r.q_upper)

    def solve(self, q0, p, a, iters: int = 20):
        """Amounts x (ng,) putting the tool point on p with the axis along a, from q0."""
        from pydrake.multibody.tree import JacobianWrtVariable

        tr = self.tr
        x = np.zeros(self.S.shape[1])
        t1 = np.cross(a, [1.0, 0, 0])
        if np.linalg.norm(t1) < 0.1:
            t1 = np.cross(a, [0, 1.0, 0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(a, t1)
        # a part that would take a position past its limit is held where it is (the console
        # stops there): an active set over the parts, as the tracker pins its positions
        active = np.ones(self.S.shape[1], bool)
        for _ in range(iters):
            q = np.clip(q0 + self.S @ x, self.lower, self.upper)
            P, A, _ = tr.pose(q)
            e = np.concatenate([P - p, [t1 @ A, t2 @ A]])
            if np.linalg.norm(e) < 1e-8:
                break
            J = tr.plant.CalcJacobianSpatialVelocity(
                tr.ctx, JacobianWrtVariable.kQDot, tr.frame, tr.p_T, tr.world, tr.world
            )
            Jw, Jv = J[:3], J[3:]
            Jq = np.vstack([Jv, [np.cross(A, t1) @ Jw, np.cross(A, t2) @ Jw]])
            for _pin in range(3):
                Jx = Jq @ self.S[:, active]
                dxa = -Jx.T @ np.linalg.solve(Jx @ Jx.T + 1e-10 * np.eye(5), e)
                big = np.abs(dxa).max() if len(dxa) else 0.0
                dx = np.zeros_like(x)
                dx[active] = dxa * (min(1.0, 0.2 / big) if big > 0 else 1.0)
                qn = q0 + self.S @ (x + dx)
                out = (qn < self.lower - 1e-12) | (qn > self.upper + 1e-12)
                past = active & (np.abs(self.S[out]) > 0).any(axis=0) & (dx != 0)
                if not past.any() or past.sum() >= active.sum():
                    break
                active &= ~past
            x += dx
        return x

    def moves(self, x):
        """[(part, amount, dq)] of the amounts, largest first, the small ones left out."""
        out = []
        for k, (_idx, members) in enumerate(self.groups):
            amount = float(x[k])
            name, signs = members[0]
            if len(members) > 1 and amount < 0:
                name, signs = members[1]
                amount = -amount if np.allclose(signs, -members[0][1]) else amount
            if self.d.small(name, amount):
                continue
            out.append((name, amount, self.S[:, k] * float(x[k])))
        return sorted(out, key=lambda m: -np.abs(m[2]).max())


def _deviation(console, path_p, path_a, Q):
    """(max distance (m) of the tool point from the polyline path_p, max axis angle (rad) from
    the nearest sample's axis) over the postures Q."""
    from scipy.spatial import cKDTree

    P, A, _ = console.tr.poses(Q)
    tree = cKDTree(path_p)
    _, j = tree.query(P)
    best = np.full(len(P), np.inf)
    for off in (-1, 0):
        a = np.clip(j + off, 0, len(path_p) - 2)
        b = a + 1
        ab = path_p[b] - path_p[a]
        L2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
        u = np.clip(((P - path_p[a]) * ab).sum(axis=1) / L2, 0, 1)
        best = np.minimum(best, np.linalg.norm(P - (path_p[a] + u[:, None] * ab), axis=1))
    ang = np.arccos(np.clip((A * path_a[j]).sum(axis=1), -1, 1))
    return float(best.max()), float(ang.max())


def _fine(path_p, path_a, s, spacing: float = MIN_CHUNK_M / 4):
    """The path resampled (linearly, axes renormalised) where its samples are farther apart
    than ``spacing``: a chunk can always be halved down to MIN_CHUNK_M."""
    s = np.asarray(s, float)
    if len(s) < 2 or float(np.diff(s).max()) <= spacing:
        return path_p, path_a, s
    t = np.unique(np.r_[s, np.arange(s[0], s[-1], spacing)])
    P = np.column_stack([np.interp(t, s, path_p[:, i]) for i in range(3)])
    A = np.column_stack([np.interp(t, s, path_a[:, i]) for i in range(3)])
    A /= np.maximum(np.linalg.norm(A, axis=1), 1e-12)[:, None]
    return P, A, t


def staircase(deriver, q0, path_p, path_a, s, tol_m, tol_rad, p_T=(0, 0, 0), a_T=(0, 0, 1)):
    """The staircase along the task path (points path_p (n, 3), axes path_a (n, 3), arc
    lengths s (n,)) from the posture q0 (on the path's start). Returns a :class:`Staircase`."""
    con = _Console(deriver, np.asarray(p_T, float), np.asarray(a_T, float))
    q = np.asarray(q0, float).copy()
    path_p, path_a, s = _fine(np.asarray(path_p, float), np.asarray(path_a, float), s)
    pairs, chunks = [], 0
    # onto the path's start first (the moves before it may leave the tool beside it: a bend
    # moves its four joints together); this entry is a move in free space, not held to tol
    if np.linalg.norm(con.tr.pose(q)[0] - path_p[0]) > 0.1 * tol_m:
        for name, amount, dq in con.moves(con.solve(q, path_p[0], path_a[0], iters=60)):
            pairs.append((name, amount))
            q = q + dq
    worst_d = worst_a = 0.0
    k = 0
    n = len(s)
    chunk = 0.02
    u = np.linspace(0.0, 1.0, SAMPLES_PER_MOVE + 1)[1:]
    while k < n - 1:
        target_s = s[k] + chunk
        j = int(min(n - 1, max(k + 1, np.searchsorted(s, target_s))))
        x = con.solve(q, path_p[j], path_a[j])
        mv = con.moves(x)
        Qs, qq = [], q.copy()
        for _name, _amt, dq in mv:
            Qs.append(qq + u[:, None] * dq)
            qq = qq + dq
        dev, ang = (0.0, 0.0) if not Qs else _deviation(con, path_p, path_a, np.vstack(Qs))
        # within the limits (or no farther past them than the posture it starts from)
        lim_ok = deriver.robot.limit_violation(qq) <= max(1e-9, deriver.robot.limit_violation(q))
        if dev <= tol_m and ang <= tol_rad and lim_ok:
            pairs += [(m[0], m[1]) for m in mv]
            q, k, chunks = qq, j, chunks + 1
            worst_d, worst_a = max(worst_d, dev), max(worst_a, ang)
            chunk = min(chunk * 1.5, 0.2)
            continue
        if s[j] - s[k] <= MIN_CHUNK_M:
            why = (
                f"leaves it by {dev * 1000:.2f} mm, {math.degrees(ang):.2f} deg"
                if lim_ok
                else "takes a position past its limit: "
                + "; ".join(deriver.robot.limit_problems(qq)[:2])
            )
            return Staircase(
                "infeasible",
                f"no single-part sequence stays within tol_m = {tol_m * 1000:.1f} mm "
                f"(tol_deg {math.degrees(tol_rad):.1f}) at s = {s[k]:.3f} m of the task path: "
                f"the best {(s[j] - s[k]) * 1000:.2f} mm step {why}",
                pairs,
                q,
                chunks,
                worst_d,
                worst_a,
                float(s[k]),
            )
        chunk = max((s[j] - s[k]) * 0.5, MIN_CHUNK_M * 0.5)
    return Staircase("ok", "", pairs, q, chunks, worst_d, worst_a, float(s[-1]))


def task_ops(deriver, q, goal, dt: float = 0.01):
    """The console's way through a planned turn or cut step ``goal`` (a StepGoal with the
    plan's ``task`` figures and its trajectory every dt) from q: the connection as any motion,
    then the planned task part in runs: where the tool point moves, a staircase within the
    step's tolerance of the planned tool-point path; where it stays (the jaws, a coaxial
    stroke of turn2), the single-part moves themselves. Returns (pairs, q_end, free, entry)
    with entry the figures for the derivation's step (way, chunks, max deviation, status,
    reason)."""
    task = goal.task
    Q = np.asarray(goal.path, float)
    k0 = min(len(Q) - 1, round(float(task.get("t_task_start_s", 0.0)) / dt))
    pairs, q, free, _ = deriver.motion(q, Q[k0], Q[: k0 + 1], 0, False, None)
    tol_m = float(task.get("tol_m", 0.002))
    tol_rad = math.radians(float(task.get("tol_deg", 2.0)))
    p_T = task.get("tool_point_m", [0.0, 0.0, 0.0])
    a_T = task.get("tool_axis_tcp", [0.0, 0.0, 1.0])
    con = _Console(deriver, np.asarray(p_T, float), np.asarray(a_T, float))
    P, A, _ = con.tr.poses(Q[k0:])
    step_len = np.linalg.norm(np.diff(P, axis=0), axis=1)
    moving = step_len > 1e-6
    entry = {"way": "console", "chunks": 0, "max_deviation_mm": 0.0, "status": "ok", "reason": ""}
    i = 0
    m = len(moving)
    while i < m:
        j = i
        while j < m and moving[j] == moving[i]:
            j += 1
        if not moving[i]:
            mv = deriver.arm_moves(q, Q[k0 + j])
            pairs += [(p, a) for p, a, _ in mv]
            q = q + sum((d for _, _, d in mv), np.zeros(len(q)))
        else:
            pts, axs = P[i : j + 1], A[i : j + 1]
            s = np.concatenate([[0.0], np.cumsum(step_len[i:j])])
            st = staircase(deriver, q, pts, axs, s, tol_m, tol_rad, p_T, a_T)
            entry["way"] = "staircase"
            entry["chunks"] += st.chunks
            entry["max_deviation_mm"] = max(entry["max_deviation_mm"], st.max_deviation_m * 1000)
            pairs += st.pairs
            q = st.q_end
            if st.status != "ok":
                entry["status"], entry["reason"] = "infeasible", st.reason
                return pairs, q, False, entry
        i = j
    return pairs, q, free, entry
