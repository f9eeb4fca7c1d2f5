"""``kind: turn``: a valve hand wheel (or lever) turned by ``angle_deg`` about its stem, planned
as motion, with every regrip in the duration.

The gripper comes onto the handle along the stem axis from ``approach_m`` back (the gripper
axis, tcp +z, along ``-stem_axis``), closes to ``grip_width_m``, turns, opens and leaves the
same way. Two ways:

* **coaxial** (the hub, ``radius_m`` 0): the gripper axis on the stem (within
  ``axis_tol_deg``; the IK puts it there to 1e-4 rad), so ``turn2`` alone turns the wheel. Before
  the approach ``turn2`` is turned to the end of its range opposite the turn, so each stroke
  uses the whole range (less 1 deg at each end); a larger angle needs regrips: open, turn
  ``turn2`` back, close. A stroke runs at ``min(handle_rate_deg_s, turn2's rate)``;
* **rim** (``radius_m`` > 0): the tcp follows the rim circle with the jaws across the rim (tcp
  y radial), turning with the wheel: dense IK along the arc from the grip point, as far as the
  arm can follow (at most the angle left), timed by toppra with the rim speed at most
  ``radius_m * handle_rate``. Between arcs: open, back off along the stem axis, move back to
  the standoff over the first grip point (the rim is round: every arc is the same arc in the
  world), approach and close again.

The wheel's angle is the sum of the strokes (arcs) made while gripped; ``plan.json`` gets the
mode, the regrips, each stroke and when the handle was held.
"""

from __future__ import annotations

import math
import time

import numpy as np

from flexdrake.planning import taskpath as tp
from flexdrake.planning.task import (
    TaskOutcome,
    _thin,
    free_mask,
    joint_move,
    measure,
    sparse,
    task_world,
)
from flexdrake.planning.timing import concatenate, time_path
from flexdrake.results import Status

MARGIN_RAD = math.radians(1.0)  # turn2 kept this far from its limits
MIN_ARC_RAD = math.radians(5.0)  # a rim arc shorter than this is no progress
BACKOFF_SAMPLES = 20  # a rim arc ends this many samples (mm) before where the IK stopped
CHECK_CHUNK = 60  # the tracked rim is checked this many samples at a time, up to a block


def default_allowance(pl) -> float:
    """The zone (m) around the handle's path where the gripper may touch the wheel: the
    fingers' reach from the tcp (half their width and half their length), plus the margin."""
    w = pl.robot.spec.wrist
    return math.hypot(0.3 * w.palm_width_m, 0.5 * w.finger_length_m) + pl.world.margin_m


def _line_timed(pl, path, Q):
    from flexdrake.planning.pathtime import time_free_path

    return time_free_path(pl, path.s, Q)


def _reverse(path: tp.TaskPath, Q):
    s = path.s[-1] - path.s[::-1]
    rev = tp.TaskPath(
        s,
        path.p[::-1].copy(),
        path.axis[::-1].copy(),
        None if path.ref is None else path.ref[::-1].copy(),
        path.part[::-1].copy(),
    )
    return rev, Q[::-1].copy()


def _set(q, i, v):
    q = np.array(q, float)
    q[i] = v
    return q


def plan_turn(pl, step, st, world) -> TaskOutcome:
    """A ``turn`` step (see the module docstring)."""
    from flexdrake.ik.track import Tracker

    t0 = time.perf_counter()
    robot = pl.robot
    n = tp.unit(step.stem_axis, "stem_axis")
    c = np.asarray(step.stem_point_m, float)
    a = -n
    mode = step.mode or ("coaxial" if step.radius_m == 0 else "rim")
    gi, ti = robot.index("grip"), robot.index("turn2")
    width = float(step.grip_width_m)
    if width > robot.q_upper[gi]:
        return TaskOutcome(
            "invalid", f"grip_width_m = {width} m: the jaws open at most {robot.q_upper[gi]} m"
        )
    open_w = float(min(robot.q_upper[gi], max(st.q[gi], width + 0.04)))
    rate = math.radians(step.handle_rate_deg_s)
    theta = math.radians(step.angle_deg)
    radius = step.allowance_m if step.allowance_m is not None else default_allowance(pl)
    free = free_mask(robot)
    tracker = Tracker(robot, free)
    tol_m, tol_rad = min(step.tol_m * 0.05, 1e-4), min(math.radians(step.tol_deg) * 0.05, 1e-4)
    if mode == "coaxial":
        out = _coaxial(pl, step, st, tracker, c, n, a, theta, rate, open_w, width, tol_m, tol_rad)
    else:
        out = _rim(
            pl,
            step,
            st,
            tracker,
            c,
            n,
            a,
            theta,
            rate,
            open_w,
            width,
            tol_m,
            tol_rad,
            world,
            radius,
        )
    if isinstance(out, TaskOutcome):
        out.planner = f"turn:{mode}"
        return out
    pieces, info, zone_pts = out[:3]
    for p in pieces:
        if p.status != "ok":
            return TaskOutcome("failed", f"the timing failed: {p.reason}", planner=f"turn:{mode}")
    timed = sparse(concatenate(pieces))
    if len(out) > 3:  # the rim's world, made for its arc's check (the same zone)
        wcheck, zone = out[3], getattr(out[3], "allowance_zone", None)
    else:
        wcheck, zone = task_world(pl, world, zone_pts, radius, step.workpiece)
    info |= {
        "mode": mode,
        "angle_deg": float(step.angle_deg),
        "handle_rate_deg_s": float(step.handle_rate_deg_s),
        "grip_width_m": width,
        "workpiece": step.workpiece,
        "allowance_m": float(radius) if zone is not None else 0.0,
        "ik_time_s": time.perf_counter() - t0,
        "tol_m": step.tol_m,
        "tol_deg": step.tol_deg,
        "zone_m": _thin(np.asarray(zone_pts)).tolist() if zone is not None else [],
    }
    fast = rate if mode == "rim" else min(rate, float(robot.v_max[ti]))
    return TaskOutcome("ok", "", timed, f"turn:{mode}", abs(theta) / fast, wcheck, info)


def _approach(pl, step, st, tracker, g, n, a, ref, open_w, tol_m, tol_rad, pin=None):
    """(q at the standoff, the approach path, its samples) or a TaskOutcome."""
    robot = pl.robot
    gi = robot.index("grip")
    stand = g + step.approach_m * n
    path = tp.line(stand, g, a, ref, tp_spacing(step))
    q0 = _set(st.q, gi, open_w)
    qs, ep, ea, er, _ = tracker.solve(q0, path.p[0], a, ref, iters=80)
    if pin is not None:
        qs = _set(qs, pin[0], pin[1])
    if not (ep <= tol_m and max(ea, er) <= tol_rad):
        return TaskOutcome(
            "infeasible",
            f"the gripper cannot be put on the stem axis {step.approach_m} m from the handle "
            f"({stand[0]:.3f}, {stand[1]:.3f}, {stand[2]:.3f}) m: {ep * 1000:.1f} mm, "
            f"{math.degrees(max(ea, er)):.1f} deg off",
        )
    if math.degrees(ea) > step.axis_tol_deg:
        return TaskOutcome("infeasible", "the gripper axis cannot be aligned with the stem")
    tr = tracker.track(qs, path.p, path.axis, path.ref, tol_m=tol_m, tol_rad=tol_rad, s=path.s)
    if not tr.ok:
        return TaskOutcome("infeasible", f"the approach to the handle: {tr.reason}")
    return qs, path, tr.q


def tp_spacing(step) -> float:
    return 0.002


def _coaxial(pl, step, st, tracker, c, n, a, theta, rate, open_w, width, tol_m, tol_rad):
    from flexdrake.ik.track import Tracker

    robot = pl.robot
    gi, ti = robot.index("grip"), robot.index("turn2")
    lo, hi = float(robot.q_lower[ti]) + MARGIN_RAD, float(robot.q_upper[ti]) - MARGIN_RAD
    # the sign of turn2 about the gripper axis (tcp +z = -stem): wheel += -sgn * d(turn2)
    q = st.q.copy()
    y0 = tracker.pose(q)[2]
    z0 = tracker.pose(q)[1]
    y1 = tracker.pose(_set(q, ti, q[ti] + 1e-3))[2]
    sgn = 1.0 if (y1 - y0) @ np.cross(z0, y0) > 0 else -1.0
    total = -sgn * theta  # turn2's total
    d = 1.0 if total > 0 else -1.0
    start = lo if d > 0 else hi
    pinned = free_mask(robot)
    pinned[ti] = False
    tr_pin = Tracker(robot, pinned)
    got = _approach(pl, step, st, tr_pin, c, n, a, None, open_w, tol_m, tol_rad, pin=(ti, start))
    if isinstance(got, TaskOutcome):
        return got
    qs, path, Q = got
    q_at = Q[-1]
    v = robot.v_max.copy()
    v[ti] = min(v[ti], rate)
    r = robot

    def turn2_move(q0, q1, slow):
        return time_path(
            np.array([q0, q1]),
            v if slow else r.v_max,
            r.a_max,
            pl.flow,
            pl.pump,
            lower=r.q_lower,
            upper=r.q_upper,
        )

    app = _line_timed(pl, path, Q)
    rev_path, rev_Q = _reverse(path, Q)
    pieces = [joint_move(pl, st.q, qs), app]
    grips, strokes = [], []
    left = abs(total)
    span = hi - lo
    qc = _set(q_at, gi, width)
    t = sum(p.duration for p in pieces)
    while left > 1e-12:
        close = joint_move(pl, _set(qc, gi, open_w), qc)
        pieces.append(close)
        t += close.duration
        k = min(left, span)
        q1 = _set(qc, ti, qc[ti] + d * k)
        mv = turn2_move(qc, q1, True)
        pieces.append(mv)
        grips.append([t, t + mv.duration])
        strokes.append(math.degrees(-sgn * d * k))
        t += mv.duration
        left -= k
        opened = _set(q1, gi, open_w)
        op = joint_move(pl, q1, opened)
        pieces.append(op)
        t += op.duration
        if left > 1e-12:
            back = _set(opened, ti, start)
            bm = turn2_move(opened, back, False)
            pieces.append(bm)
            t += bm.duration
            qc = _set(back, gi, width)
        else:
            rev_Q = rev_Q.copy()
            rev_Q[:, ti] = opened[ti]
            pieces.append(_line_timed(pl, rev_path, rev_Q))
    m = measure(tracker, app, path)
    info = {
        "regrips": len(strokes) - 1,
        "strokes_deg": strokes,
        "angle_done_deg": float(sum(strokes)),
        "held_s": grips,
        "turn2_sign": sgn,
        "max_path_deviation_mm": float(m["dev_m"].max() * 1000),
        "max_orientation_deviation_deg": float(np.degrees(m["ang_rad"].max())),
        "axis_error_deg": float(np.degrees(m["ang_rad"][-1])),
        "path_m": [c.tolist()],
    }
    return pieces, info, np.vstack([path.p, c[None]])


def _rim(pl, step, st, tracker, c, n, a, theta, rate, open_w, width, tol_m, tol_rad, world, radius):
    robot = pl.robot
    gi = robot.index("grip")
    tol = (tol_m, tol_rad)
    u, v, _ = tp.arc_frame(n)
    p_now = tracker.pose(st.q)[0]
    dvec = p_now - c
    phi0 = math.atan2(float(dvec @ v), float(dvec @ u))
    r = float(step.radius_m)
    g0 = c + r * (math.cos(phi0) * u + math.sin(phi0) * v)
    ref0 = (g0 - c) / r
    got = _approach(pl, step, st, tracker, g0, n, a, ref0, open_w, tol_m, tol_rad)
    if isinstance(got, TaskOutcome):
        return got
    qs, path, Q = got
    d = 1.0 if theta > 0 else -1.0
    arc_total = min(abs(theta), 2 * math.pi)
    s, P, radial = tp.arc(c, n, r, math.degrees(phi0), math.degrees(phi0 + d * arc_total), 0.001)
    A = np.repeat(a[None], len(s), axis=0)
    qc = _set(Q[-1], gi, width)
    tr = tracker.track(qc, P, A, radial, tol_m=tol_m, tol_rad=tol_rad, s=s)
    k_end = len(s) if tr.ok else max(0, tr.index - BACKOFF_SAMPLES)
    # the world of the step (the allowance around the approach, the arc and above it) and
    # the arc only as far as the arm stays free in it (the conservative check)
    lifted = P[: len(tr.q)] + step.approach_m * n
    zone_all = np.vstack([path.p, P[: len(tr.q)], lifted[::-1]])
    wcheck, _ = task_world(pl, world, zone_all, radius, step.workpiece)
    blocked = ""
    if k_end > 1:
        # with 5 mm to spare: the timed arc runs between these samples
        hit = np.zeros(0, int)
        for i in range(0, k_end, CHECK_CHUNK):  # in chunks: stop at the first block
            many = wcheck.check_many(tr.q[i : min(k_end, i + CHECK_CHUNK)], accurate=True)
            bad = ~many.free | (many.min_clearance_m < wcheck.margin_m + 0.005)
            if bad.any():
                hit = i + np.flatnonzero(bad)
                break
        if len(hit):
            blocked = f"the arm is not free beyond {math.degrees(s[hit[0]] / r):.1f} deg"
            k_end = max(0, int(hit[0]) - BACKOFF_SAMPLES)
    arc_max = s[k_end - 1] / r if k_end > 1 else 0.0
    if arc_max < min(MIN_ARC_RAD, abs(theta)) - 1e-9:
        return TaskOutcome(
            "infeasible",
            f"the rim cannot be followed {math.degrees(MIN_ARC_RAD):.0f} deg from the grip "
            f"point ({g0[0]:.3f}, {g0[1]:.3f}, {g0[2]:.3f}) m: {blocked or tr.reason}",
        )
    arc_Q = tr.q[:k_end]
    app = _line_timed(pl, path, Q)
    pieces = [joint_move(pl, st.q, qs), app]
    t = sum(p.duration for p in pieces)
    grips, arcs, returns = [], [], []
    left = abs(theta)
    zone_pts = [path.p]
    dev, ang = [], []
    made = {}  # every full arc is the same arc (the same start, the same postures): once
    while left > 1e-9:
        seg_s, seg_Q, seg_P, seg_R = _arc_upto(s, arc_Q, P, radial, c, n, r, left * r)
        k = len(seg_s)
        if k < 2:
            break
        close = joint_move(pl, _set(arc_Q[0], gi, open_w), arc_Q[0])
        pieces.append(close)
        t += close.duration
        key = round(float(seg_s[-1]), 9)
        if key not in made:
            seg = tp.TaskPath(seg_s, seg_P, A[:k], seg_R, np.full(k, tp.WORK))
            arc_t = _arc_timed(pl, seg, seg_Q, r * rate)
            if arc_t.status != "ok":
                return TaskOutcome("failed", f"the timing of the rim arc failed: {arc_t.reason}")
            m = measure(tracker, arc_t, seg)
            q_end = _set(seg_Q[-1], gi, open_w)
            op = joint_move(pl, seg_Q[-1], q_end)
            # back off along the stem axis from where the arc ended
            g1 = seg_P[-1]
            up = tp.line(g1, g1 + step.approach_m * n, a, seg_R[-1], tp_spacing(step))
            tr_up = tracker.track(
                q_end, up.p, up.axis, up.ref, tol_m=tol_m, tol_rad=tol_rad, s=up.s
            )
            if not tr_up.ok:
                return TaskOutcome("infeasible", f"backing off the rim: {tr_up.reason}")
            made[key] = (seg, arc_t, m, op, up, tr_up, _line_timed(pl, up, tr_up.q), None)
        seg, arc_t, m, op, up, tr_up, up_t, back = made[key]
        dev.append(m["dev_m"].max())
        ang.append(max(m["ang_rad"].max(), m["roll_rad"].max()))
        pieces.append(arc_t)
        grips.append([t, t + arc_t.duration])
        t += arc_t.duration
        done = seg_s[-1] / r
        arcs.append(math.degrees(d * done))
        left -= done
        zone_pts.append(seg_P)
        pieces += [op, up_t]
        t += op.duration + up_t.duration
        zone_pts.append(up.p)
        if left > 1e-3 * r:  # regrip: back to the standoff over the first grip point
            if back is None:
                back = _regrip_return(pl, step, tracker, wcheck, tr_up.q[-1], qs, seg, n, tol)
                if isinstance(back, TaskOutcome):
                    return back
                made[key] = (*made[key][:7], back)
            back, how = back
            returns.append(how)
            pieces += [*back, app]
            t += sum(p.duration for p in back) + app.duration
        else:
            left = 0.0
    m_app = measure(tracker, app, path)
    info = {
        "regrips": len(arcs) - 1,
        "arcs_deg": arcs,
        "angle_done_deg": float(sum(arcs)),
        "held_s": grips,
        "arc_max_deg": math.degrees(arc_max),
        "arc_limit": blocked or (tr.reason if not tr.ok else ""),
        "max_path_deviation_mm": float(max([*dev, m_app["dev_m"].max()]) * 1000),
        "max_orientation_deviation_deg": float(np.degrees(max([*ang, m_app["ang_rad"].max()]))),
        "path_m": _thin(P[: len(arc_Q)]).tolist(),
        "regrip_returns": returns,
    }
    return pieces, info, zone_all, wcheck


def _regrip_return(pl, step, tracker, wcheck, q_up, qs, seg, n, tol):
    """The move from above the arc's end (``q_up``) back to the standoff over the first grip
    point (``qs``): the straight joint move when it is free in ``wcheck``; else back over the
    rim, the tcp along the arc lifted by ``approach_m`` from its end to its start with the
    orientation turning back (the arc's own free sweep, higher), then the straight joint move
    between the two postures of that standoff. Returns (the timed pieces, ``direct`` or
    ``over the rim``), or a TaskOutcome when neither way is free (the fast check)."""
    direct = wcheck.check_path(np.array([q_up, qs]))
    if Status(direct.status).ok:
        return [joint_move(pl, q_up, qs)], "direct"
    lift = step.approach_m * n
    P = seg.p[::-1] + lift
    R = None if seg.ref is None else seg.ref[::-1].copy()
    A = seg.axis[::-1].copy()
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    tr = tracker.track(q_up, P, A, R, tol_m=tol[0], tol_rad=tol[1], s=s)
    if tr.ok:
        over = tp.TaskPath(s, P, A, R, np.full(len(s), tp.WORK))
        Qb = np.vstack([tr.q, qs])
        chk = wcheck.check_path(Qb)
        if Status(chk.status).ok:
            return [_line_timed(pl, over, tr.q), joint_move(pl, tr.q[-1], qs)], "over the rim"
    where = getattr(direct, "reason", "") or str(direct.status)
    return TaskOutcome(
        "infeasible",
        f"the regrip cannot return over the first grip point: the straight move is not free "
        f"({where}), nor the way back over the rim" + ("" if tr.ok else f" ({tr.reason})"),
    )


def _arc_upto(s, Q, P, R, c, n, r, s_end):
    """The tracked arc (s (k,), Q (k, nq), P (k, 3), radial (k, 3)) cut at the arc length
    s_end: the last sample interpolated (in joint space, within micrometres of the rim at
    1 mm spacing) so that the arc ends at exactly s_end."""
    k = int(np.searchsorted(s[: len(Q)], s_end - 1e-12))
    if k >= len(Q):
        return s[: len(Q)], Q, P[: len(Q)], R[: len(Q)]
    if k == 0:
        return s[:1], Q[:1], P[:1], R[:1]
    w = (s_end - s[k - 1]) / (s[k] - s[k - 1])
    qk = Q[k - 1] + w * (Q[k] - Q[k - 1])
    u, v, _ = tp.arc_frame(n)
    phi = math.atan2(float(R[0] @ v), float(R[0] @ u)) + np.sign(np.cross(R[0], R[1]) @ n) * (
        s_end / r
    )
    rk = math.cos(phi) * u + math.sin(phi) * v
    return (
        np.r_[s[:k], s_end],
        np.vstack([Q[:k], qk]),
        np.vstack([P[:k], c + r * rk]),
        np.vstack([R[:k], rk]),
    )


def _arc_timed(pl, seg, Q, v_hi):
    from flexdrake.planning.pathtime import time_free_path

    return time_free_path(pl, seg.s, Q, v_hi)
