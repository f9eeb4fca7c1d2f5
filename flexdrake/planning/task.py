"""``kind: cut`` (and what ``kind: turn`` shares with it): the tool point follows a task path,
planned as motion.

A cut, in order:

1. the task path (:mod:`.taskpath`): the lead-in along the tool axis to the path's start,
   the path (a polyline, an arc or circle, a NURBS), the lead-out back along the axis;
2. the posture at the lead-in's start, from the posture before the step (Newton steps of
   :class:`flexdrake.ik.track.Tracker`), reached by a straight joint move (the connection);
3. dense IK along the whole task path, each sample from the previous one, with the change
   of every position between samples bounded (no branch jumps);
4. where a constant feed cannot be held (the joint rates, accelerations or the pump at
   ``feed_m_s``), ``infeasible`` with the arc length, the tool point and what limits;
5. toppra with the path speed: the feed on the path (within 0.3 % below it), free on the
   leads; the joint rates, accelerations and the pump flow;
6. the measurements by forward kinematics of the timed trajectory every 5 ms: the largest
   distance of the tool point from the task path and of the tool axis from the path's axis,
   the tool point's speed over the cut;
7. the world for the re-check: with the workpiece allowance (:mod:`flexdrake.world.
   allowance`, a zone of ``kerf_m`` around the task path where the workpiece may be touched)
   and the tool (:mod:`flexdrake.robot.tool`).

A tool that cuts in place (``tool.kind: shear``, or a path of one point) closes on the point
for its process time between the lead-in and the lead-out.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.planning import taskpath as tp
from flexdrake.planning.timing import TimedPath, concatenate, hold_path

SPACING_M = 0.001
FEED_BAND = 0.003  # the feed is held in [f (1 - band), f]
MEASURE_DT = 0.005
RAMP_M = 1e-4  # from rest to the feed (and back) within this of the cut's ends


@dataclass
class TaskOutcome:
    """What a task step hands back to the planner: status ok | infeasible | failed, the reason,
    the timed trajectory (None unless ok), the planner label, the lower bound (s), the world
    for the re-check (the allowance and the tool) and the figures for plan.json."""

    status: str
    reason: str = ""
    timed: TimedPath | None = None
    planner: str = ""
    lower_bound_s: float = 0.0
    world: object = None
    info: dict = field(default_factory=dict)


# -- shared ------------------------------------------------------------------------------
def free_mask(robot) -> np.ndarray:
    """(nq,) the positions a task step moves: the arm and the wrist (not the crawler, not the
    jaws)."""
    m = np.ones(robot.nq, bool)
    for i, n in enumerate(robot.position_names):
        if n.startswith("crawler") or n == "grip":
            m[i] = False
    return m


def activity_tool(pl):
    """The tool of the activity (``tool:``) or of the robot spec, or None; validated."""
    cache = pl.__dict__.setdefault("_task_cache", {})
    if "tool" not in cache:
        t = getattr(pl.activity, "tool", None) or getattr(pl.robot.spec, "tool", None)
        if t is not None:
            t.validate(pl.activity.where, pl.activity.resolve)
        cache["tool"] = t
    return cache["tool"]


def task_world(pl, world, path_points, radius: float, workpiece: str):
    """The world for the re-check of a task step: the allowance for ``workpiece`` within
    ``radius`` of the points (k, 3) (none without a workpiece), with the held object or the
    tool of ``world``. Returns (world, zone or None)."""
    from flexdrake.world.held import HeldWorld

    if not workpiece:
        return world, None
    base = world.base if isinstance(world, HeldWorld) else world
    names = [p.name for p in getattr(base, "parts", [])]
    if workpiece not in names:
        raise SpecError(
            f"{pl.activity.where}: workpiece = {workpiece!r}: expected one of the environment "
            f"parts {', '.join(names)}"
        )
    from flexdrake.world.allowance import capsule_zone, with_allowance

    P = np.asarray(path_points, float)
    keep = np.r_[0, np.flatnonzero(np.linalg.norm(np.diff(P, axis=0), axis=1) > 0) + 1]
    zone = capsule_zone(P[keep][:: max(1, len(keep) // 400)].reshape(-1, 3), radius, 0.005)
    view, zone = with_allowance(base, zone, workpiece)
    if isinstance(world, HeldWorld):
        view = HeldWorld(view, world.held)
    return view, zone


def joint_move(pl, q0, q1) -> TimedPath:
    """The rest-to-rest straight joint move from q0 to q1."""
    return pl.time(np.array([q0, q1]))


def measure(tracker, timed: TimedPath, path: tp.TaskPath, dt: float = MEASURE_DT) -> dict:
    """The timed trajectory against the task path, by forward kinematics every dt: the largest
    tool-point distance from the path polyline (m), axis angle from the path's axis (rad), and
    roll angle from its reference (rad); the nearest path arc length per sample; times."""
    from scipy.spatial import cKDTree

    t = np.arange(0.0, timed.duration, dt)
    t = np.append(t, timed.duration)
    Q = timed.q(t)
    P, A, B = tracker.poses(Q)
    tree = cKDTree(path.p)
    _, j = tree.query(P)
    best = np.full(len(P), np.inf)
    s_near = path.s[j].astype(float)
    for off in (-1, 0):
        a = np.clip(j + off, 0, path.n - 2)
        b = a + 1
        ab = path.p[b] - path.p[a]
        L2 = np.maximum((ab * ab).sum(axis=1), 1e-18)
        u = np.clip(((P - path.p[a]) * ab).sum(axis=1) / L2, 0.0, 1.0)
        d = np.linalg.norm(P - (path.p[a] + u[:, None] * ab), axis=1)
        better = d < best
        best = np.where(better, d, best)
        s_near = np.where(better, path.s[a] + u * (path.s[b] - path.s[a]), s_near)
    ang = np.arccos(np.clip((A * path.axis[j]).sum(axis=1), -1.0, 1.0))
    roll = np.zeros(len(P))
    if path.ref is not None:
        Bp = B - (B * path.axis[j]).sum(axis=1)[:, None] * path.axis[j]
        Bp /= np.maximum(np.linalg.norm(Bp, axis=1), 1e-12)[:, None]
        # the jaws are a pair: the roll counts up to a half turn
        roll = np.arccos(np.clip(np.abs((Bp * path.ref[j]).sum(axis=1)), 0.0, 1.0))
    return {"t": t, "P": P, "dev_m": best, "ang_rad": ang, "roll_rad": roll, "s": s_near}


def feed_held(m: dict, path: tp.TaskPath, ramp_m: float) -> tuple[float, float]:
    """(min, max) tool-point speed (m/s) over the work by finite differences of the measured
    tool points (between samples inside the work, beyond ``ramp_m`` from its ends where the
    speed rises from rest)."""
    s0, s1 = path.work_range()
    t, P, s = m["t"], m["P"], m["s"]
    inside = (s >= s0 + ramp_m) & (s <= s1 - ramp_m)
    both = inside[:-1] & inside[1:]
    if not both.any():
        return math.nan, math.nan
    v = np.linalg.norm(np.diff(P, axis=0), axis=1) / np.maximum(np.diff(t), 1e-12)
    return float(v[both].min()), float(v[both].max())


def _where(path: tp.TaskPath, k: int) -> str:
    k = int(np.clip(k, 0, path.n - 1))
    s0, _ = path.work_range()
    label = {tp.LEAD_IN: "lead-in", tp.WORK: "the path", tp.LEAD_OUT: "lead-out"}[int(path.part[k])]
    x, y, z = path.p[k]
    return (
        f"on {label} at s = {path.s[k] - s0:.3f} m from the path's start, "
        f"({x:.3f}, {y:.3f}, {z:.3f}) m"
    )


# -- cut -----------------------------------------------------------------------------------
def cut_geometry(step, p_now) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s (n,), p (n, 3), axis (n, 3)) of the step's path and tool axis."""
    radial = None
    if step.points_m:
        P = np.asarray(step.points_m, float)
        if len(P) == 1 or np.linalg.norm(np.ptp(P, axis=0)) < 1e-9:
            s, p = np.zeros(1), P[:1]
        else:
            s, p = tp.polyline(P, SPACING_M)
    elif step.control_points_m:
        s, p = tp.nurbs(step.control_points_m, step.degree, step.weights, SPACING_M)
    else:
        s, p, radial = tp.arc(
            step.center_m, step.axis, step.radius_m, step.from_deg, step.to_deg, SPACING_M
        )
    if step.tool_axis:
        A = np.repeat(tp.unit(step.tool_axis, "tool_axis")[None], len(s), axis=0)
    elif radial is not None:
        A = -radial  # normal to the cylinder the arc lies on, into it
    else:
        n = tp.plane_normal(p) if len(p) >= 3 else None
        if n is None:
            raise SpecError(
                f"step {step.name!r}: tool_axis = normal: the path has no plane (a line or a "
                "point); give tool_axis as a direction"
            )
        if n @ (p[0] - p_now) < 0:
            n = -n
        A = np.repeat(n[None], len(s), axis=0)
    return s, p, A


def _fail(status, reason, **kw) -> TaskOutcome:
    return TaskOutcome(status, reason, **kw)


def follow(pl, step, st, path: tp.TaskPath, tracker, tol_m, tol_rad):
    """(q_first, track, connect TimedPath) or a TaskOutcome saying why not."""
    q_first, ep, ea, er, _conv = tracker.solve(
        st.q, path.p[0], path.axis[0], None if path.ref is None else path.ref[0], iters=80
    )
    if not (ep <= tol_m and max(ea, er) <= tol_rad):
        return _fail(
            "infeasible",
            f"the tool cannot be put at the start ({_where(path, 0)}) from the posture "
            f"before the step: {ep * 1000:.1f} mm, {math.degrees(max(ea, er)):.1f} deg off",
        )
    tr = tracker.track(q_first, path.p, path.axis, path.ref, tol_m=tol_m, tol_rad=tol_rad, s=path.s)
    if not tr.ok:
        return _fail("infeasible", f"{tr.reason.split(':', 1)[1].strip()} {_where(path, tr.index)}")
    return q_first, tr, joint_move(pl, st.q, q_first)


def _time_follow(pl, path: tp.TaskPath, Q, v_work_lo, v_work_hi):
    """Each part of the path (lead-in, work, lead-out) timed rest to rest on its own (the
    corners between them are kinks: the tool stops there), the work with the path speed in
    [v_work_lo, v_work_hi]."""
    from flexdrake.planning.pathtime import ramp_length, time_task_path

    r = pl.robot
    pieces = []
    ramp = 0.0
    cuts = np.flatnonzero(np.diff(path.part)) + 1
    bounds = np.r_[0, cuts, path.n]
    for a, b in itertools.pairwise(bounds):
        work = int(path.part[a]) == tp.WORK
        # a lead shares the corner sample with the work
        a0 = a - 1 if (not work and a > 0) else a
        b = b + 1 if (not work and b < path.n and path.part[b] == tp.WORK) else b
        if b - a0 < 2:
            continue
        lo, hi = (v_work_lo, v_work_hi) if work else (0.0, np.inf)
        if work:
            ramp = ramp_length(path.s[a0:b], Q[a0:b], v_work_hi, r.a_max)
        pieces.append(
            time_task_path(
                path.s[a0:b],
                Q[a0:b],
                lambda g, lo=lo: np.full(len(g), lo),
                lambda g, hi=hi: np.full(len(g), hi),
                r.v_max,
                r.a_max,
                pl.flow,
                pl.pump,
                ramp_m=ramp if work else 0.0,
                lower=r.q_lower,
                upper=r.q_upper,
            )
        )
    for piece in pieces:
        if piece.status != "ok":
            return piece
    out = concatenate(pieces)
    out.ramp_m = ramp
    return out


def _feed_check(pl, path: tp.TaskPath, Q, feed) -> str:
    from flexdrake.planning.pathtime import feed_limits, joint_spline

    s0, s1 = path.work_range()
    if s1 <= s0:
        return ""
    grid = np.linspace(s0, s1, max(2, int((s1 - s0) / 0.002)))
    w = np.flatnonzero(path.part == tp.WORK)  # the work alone: the corners are kinks
    sp = joint_spline(path.s[w], Q[w])
    bad = feed_limits(
        sp,
        grid,
        np.full(len(grid), feed),
        pl.robot.v_max,
        pl.robot.a_max,
        pl.flow,
        pl.pump,
        pl.robot.position_names,
    )
    if not bad:
        return ""
    s_bad, why = bad[0]
    k = int(np.searchsorted(path.s, s_bad))
    return f"the feed {feed * 1000:.1f} mm/s cannot be held {_where(path, k)}: {why}"


def plan_cut(pl, step, st, world) -> TaskOutcome:
    """A ``cut`` step (see the module docstring)."""
    t0 = time.perf_counter()
    robot = pl.robot
    tool = activity_tool(pl)
    p_T = tool.p_T if tool is not None else np.zeros(3)
    a_T = tool.a_T if tool is not None else np.array([0.0, 0.0, 1.0])
    from flexdrake.ik.track import Tracker

    tracker = Tracker(robot, free_mask(robot), p_T, a_T)
    p_now = tracker.pose(st.q)[0]
    s, p, A = cut_geometry(step, p_now)
    in_place = len(s) == 1 or (tool is not None and tool.kind == "shear")
    if in_place and len(s) > 1:
        raise SpecError(
            f"{pl.activity.where}: step {step.name!r}: points_m: the tool {tool.name!r} cuts "
            "in place (a shear): expected one point"
        )
    feed = float(step.feed_m_s)
    if not in_place and tool is not None and not (tool.feed_min_m_s <= feed <= tool.feed_max_m_s):
        raise SpecError(
            f"{pl.activity.where}: step {step.name!r}: feed_m_s = {feed}: expected within the "
            f"tool's range [{tool.feed_min_m_s}, {tool.feed_max_m_s}] m/s"
        )
    path = tp.with_leads(s, p, A, None, step.lead_in_m, step.lead_out_m, SPACING_M)
    tol_ik = min(step.tol_m * 0.05, 1e-4)
    tol_rad = min(math.radians(step.tol_deg) * 0.05, 1e-4)
    got = follow(pl, step, st, path, tracker, tol_ik, tol_rad)
    if isinstance(got, TaskOutcome):
        got.planner = "task"
        return got
    _, tr, connect = got
    t_ik = time.perf_counter() - t0
    process = tool.process_time_s(pl.pump) if (tool is not None and in_place) else 0.0
    if in_place:
        k = int(np.flatnonzero(path.part == tp.WORK)[0])
        pieces = []
        from flexdrake.planning.pathtime import time_free_path

        for a, b in ((0, k + 1), (k, path.n)):
            if b - a >= 2:
                pieces.append(time_free_path(pl, path.s[a:b], tr.q[a:b]))
            if a == 0:
                pieces.append(hold_path(tr.q[k], process))
        task = concatenate(pieces)
    else:
        why = _feed_check(pl, path, tr.q, feed)
        if why:
            return _fail("infeasible", why, planner="task")
        task = _time_follow(pl, path, tr.q, feed * (1.0 - FEED_BAND), feed)
    if task.status != "ok":
        return _fail("failed", f"the timing of the path failed: {task.reason}", planner="task")
    m = measure(tracker, task, path)
    ramp = float(getattr(task, "ramp_m", 0.0))
    fmin, fmax = feed_held(m, path, ramp + RAMP_M) if not in_place else (math.nan, math.nan)
    radius = (
        step.allowance_m
        if step.allowance_m is not None
        else (tool.kerf_m if tool is not None else 0.03)
    )
    wcheck, zone = task_world(pl, world, path.p, radius, step.workpiece)
    info = {
        "mode": "in_place" if in_place else "feed",
        "cut_length_m": path.work_length_m,
        "feed_m_s": feed if not in_place else 0.0,
        "feed_held_min_m_s": fmin,
        "feed_held_max_m_s": fmax,
        "feed_ramp_m": ramp,
        "process_s": process,
        "max_path_deviation_mm": float(m["dev_m"].max() * 1000),
        "max_orientation_deviation_deg": float(np.degrees(m["ang_rad"].max())),
        "tol_m": step.tol_m,
        "tol_deg": step.tol_deg,
        "ik_samples": int(path.n),
        "ik_time_s": t_ik,
        "max_step_rad": float(tr.max_step.max()) if len(tr.max_step) else 0.0,
        "tool": tool.name if tool is not None else "gripper",
        "tool_point_m": [float(v) for v in p_T],
        "tool_axis_tcp": [float(v) for v in a_T],
        "workpiece": step.workpiece,
        "allowance_m": float(radius) if zone is not None else 0.0,
        "t_task_start_s": connect.duration,
        "path_m": _thin(path.p).tolist(),
        "zone_m": _thin(path.p).tolist() if zone is not None else [],
    }
    bad = _deviation(info)
    if bad:
        return _fail("failed", bad, planner="task", info=info)
    lb = path.work_length_m / feed if feed > 0 and not in_place else 0.0
    # the re-check samples the slow cut as densely as the chord bound needs (SparseTimedPath)
    timed = sparse(concatenate([connect, task]))
    return TaskOutcome("ok", "", timed, "task", lb + process, wcheck, info)


def _thin(P: np.ndarray, n: int = 300) -> np.ndarray:
    step = max(1, len(P) // n)
    return np.vstack([P[::step], P[-1:]])


def _deviation(info: dict) -> str:
    if info["max_path_deviation_mm"] > info["tol_m"] * 1000:
        return (
            f"the timed path leaves the task path by {info['max_path_deviation_mm']:.2f} mm "
            f"(tol_m {info['tol_m'] * 1000:.1f} mm)"
        )
    if info["max_orientation_deviation_deg"] > info["tol_deg"]:
        return (
            f"the tool axis leaves the path's by {info['max_orientation_deviation_deg']:.2f} "
            f"deg (tol_deg {info['tol_deg']})"
        )
    return ""


# -- the planner's hooks ------------------------------------------------------------------
def tool_held(pl):
    """The activity's tool as a held object on the hand (cached), or None."""
    cache = pl.__dict__.setdefault("_task_cache", {})
    if "tool_held" not in cache:
        tool = activity_tool(pl)
        if tool is None:
            cache["tool_held"] = None
        else:
            from flexdrake.world.held import HeldObject

            cache["tool_held"] = HeldObject.from_tool(pl.robot, tool, pl.activity.resolve)
    return cache["tool_held"]


def tool_drawn(pl, t_end_s: float) -> list[dict]:
    """The replay's entry for the tool (drawn on the tcp for the whole plan), or []."""
    tool = activity_tool(pl)
    if tool is None:
        return []
    from flexdrake.robot.tool import tool_drawing

    d = tool_drawing(tool, t_end_s)
    return [d] if d is not None else []


# -- the re-check's samples ---------------------------------------------------------------
CHORD_TOL = 4e-6  # rad or m: the trajectory leaves the chord between re-check samples by less


class SparseTimedPath(TimedPath):
    """A TimedPath whose ``sample(dt)`` (what the re-check reads) keeps only the samples the
    chord bound needs: between two kept samples t_a, t_b the trajectory leaves their chord by
    at most max|q''| (t_b - t_a)^2 / 8 <= 4e-6 (rad or m), the bound the re-check states for
    its 0.01 s samples at the full accelerations; the slow motions of a task step (a feed of
    mm/s) need far fewer. The re-check then interpolates the chords at 0.5 deg / 5 mm."""

    def sample(self, dt: float = 0.01):
        t, Q = TimedPath.sample(self, dt)
        if len(t) < 3:
            return t, Q
        A = np.abs(self.qdd(t))
        keep = [0]
        a_run = A[0].copy()
        for i in range(1, len(t)):
            a_run = np.maximum(a_run, A[i])
            span = t[i] - t[keep[-1]]
            if float(a_run.max()) * span * span / 8.0 > CHORD_TOL or span > 1.0:
                keep.append(i - 1)
                a_run = np.maximum(A[i - 1], A[i])
        if keep[-1] != len(t) - 1:
            keep.append(len(t) - 1)
        keep = np.unique(keep)
        return t[keep], Q[keep]


def sparse(timed: TimedPath) -> SparseTimedPath:
    return SparseTimedPath(
        timed.duration,
        timed.q,
        timed.qd,
        timed.qdd,
        timed.status,
        timed.reason,
        timed.slowdown,
    )
