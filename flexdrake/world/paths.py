"""Paths: interpolation with joint and Cartesian step bounds, and the first contact.

One path checker for the whole project: :func:`check_path` (``World.check_path``), used by the
planner (:mod:`flexdrake.planning`), the manual derivation and the CLI alike, and
:func:`check_paths` for many candidate paths in one ``check_many`` batch (the planner's
shortcuts and via paths). The samples come from :func:`densify`, vectorised over every
segment of every path.
"""

from __future__ import annotations

import math

import numpy as np

from flexdrake.errors import InputError
from flexdrake.results import Status
from flexdrake.world.reports import PathReport

STEP_RAD = math.radians(0.5)
STEP_M = 0.005


def joint_kinds(world):
    ang, lin = [], []
    for s in world.kin.steps:
        if s.type == "planar":
            lin += s.qi[:2]
            ang.append(s.qi[2])
        elif s.type == "prismatic":
            lin += s.qi
        elif s.type != "fixed":
            ang += s.qi
    return np.array(ang, int), np.array(lin, int)


def _link_extents(world) -> tuple[np.ndarray, np.ndarray]:
    """(links (l,) int, extent (l,) m): per link with primitives, the largest |c| + radius
    of its root spheres (centre c in the link frame): no point of the link's primitives lies
    farther from its frame's origin."""
    t = world.tree
    cached = getattr(t, "_link_extents", None)
    if cached is None:
        roots = t.roots
        lk = t.link[roots]
        e = np.linalg.norm(t.centre_L[roots], axis=1) + t.radius[roots]
        links = np.unique(lk)
        ext = np.zeros(int(lk.max()) + 1)
        np.maximum.at(ext, lk, e)
        cached = (links, ext[links])
        t._link_extents = cached
    return cached


def pose_displacement(world, Ra, pa, Rb, pb) -> np.ndarray:
    """(k,) upper bound (m) on how far any point of the robot's primitives moves between the
    link poses (R (k, n_links, 3, 3), p (k, n_links, 3)) a and b: per link |dp| + angle x
    extent (|(Rb - Ra) c| = 2 sin(angle / 2) |c| <= angle |c|; the angle of Ra^T Rb from
    trace(Ra^T Rb) = sum of the elementwise product)."""
    links, ext = _link_extents(world)
    Ra, Rb = Ra[:, links], Rb[:, links]
    cos = np.clip(((Ra * Rb).sum(axis=(2, 3)) - 1.0) / 2.0, -1.0, 1.0)
    disp = np.linalg.norm(pb[:, links] - pa[:, links], axis=2) + np.arccos(cos) * ext
    return disp.max(axis=1)


def max_displacement(world, Qa: np.ndarray, Qb: np.ndarray) -> np.ndarray:
    """(k,) upper bound (m) on how far any point of the robot's primitives moves between
    each row of Qa and Qb (k, nq) (:func:`pose_displacement`)."""
    Ra, pa = world.fk.many(Qa)
    Rb, pb = world.fk.many(Qb)
    return pose_displacement(world, Ra, pa, Rb, pb)


def max_displacement_along(world, Q: np.ndarray) -> np.ndarray:
    """(k - 1,) :func:`max_displacement` between consecutive rows of Q (k, nq), with one
    kinematics evaluation per row."""
    R, p = world.fk.many(Q)
    return pose_displacement(world, R[:-1], p[:-1], R[1:], p[1:])


def _joint_steps(world, Qa, Qb, step_rad: float, step_m: float) -> np.ndarray:
    """(s,) int >= 1: the pieces each segment Qa -> Qb (s, nq) needs so that no angle moves
    more than ``step_rad`` and no length more than ``step_m`` per piece."""
    ang, lin = world.angle_idx, world.linear_idx
    dq = np.abs(Qb - Qa)
    k = np.ones(len(Qa), int)
    if len(ang):
        k = np.maximum(k, np.ceil(dq[:, ang].max(axis=1) / step_rad).astype(int))
    if len(lin):
        k = np.maximum(k, np.ceil(dq[:, lin].max(axis=1) / step_m).astype(int))
    return k


def densify_segments(
    world, Qa: np.ndarray, Qb: np.ndarray, step_rad: float = STEP_RAD, step_m: float = STEP_M
):
    """Samples of the straight segments from Qa to Qb (s, nq) such that between neighbours no
    angle moves more than ``step_rad``, no length more than ``step_m`` and no robot point
    more than ``step_m`` (``world.max_displacement_along``, vectorised over every segment at
    once; a segment is split until the bound holds). Returns (A (n, nq), seg (n,), u (n,)):
    the samples of every segment in order, from its start (u = 0) up to but not including
    its end, with the segment of each and its parameter u in [0, 1)."""
    Qa = np.atleast_2d(np.asarray(Qa, float))
    Qb = np.atleast_2d(np.asarray(Qb, float))
    nq = Qa.shape[1] if Qa.ndim == 2 else 0
    if len(Qa) == 0:
        return np.zeros((0, nq)), np.zeros(0, int), np.zeros(0)
    k = _joint_steps(world, Qa, Qb, step_rad, step_m)
    for _ in range(8):
        # every segment's k + 1 points (its end included), one kinematics evaluation each
        seg = np.repeat(np.arange(len(Qa)), k + 1)
        starts = np.repeat(np.cumsum(k + 1) - (k + 1), k + 1)
        j = np.arange(len(seg)) - starts
        u = j / k[seg]
        P = Qa[seg] + u[:, None] * (Qb - Qa)[seg]
        disp = world.max_displacement_along(P)
        inner = j[:-1] < k[seg[:-1]]  # pairs within a segment (not across two)
        worst = np.zeros(len(Qa))
        np.maximum.at(worst, seg[:-1][inner], disp[inner])
        bad = worst > step_m
        if not bad.any() or len(seg) > 2_000_000:
            break
        k = np.where(bad, np.ceil(k * worst / step_m * 1.05).astype(int), k)
    keep = j < k[seg]  # from the start up to but not including the end
    return P[keep], seg[keep], u[keep]


def densify(
    world, Q: np.ndarray, t: np.ndarray, step_rad: float = STEP_RAD, step_m: float = STEP_M
):
    """Samples (Qd (n, nq), td (n,)) of the polyline through Q (m, nq) at parameters t (m,)
    such that between neighbours no angle moves more than ``step_rad``, no length more than
    ``step_m`` and no robot point more than ``step_m`` (:func:`densify_segments`). The first
    row is Q[0]; every segment's samples follow, the last row is Q[-1]."""
    Q = np.atleast_2d(np.asarray(Q, float))
    t = np.asarray(t, float)
    if len(Q) < 2:
        return Q[:1].copy(), t[:1].copy()
    A, seg, u0 = densify_segments(world, Q[:-1], Q[1:], step_rad, step_m)
    ta, tb = t[:-1], t[1:]
    Qd = np.vstack([A, Q[-1:]])
    td = np.concatenate([ta[seg] + u0 * (tb - ta)[seg], t[-1:]])
    return Qd, td


def interpolate(world, qs, max_step_rad: float, max_step_m: float):
    """Samples along the piecewise-linear path through ``qs`` (k, nq) such that no angle
    moves more than ``max_step_rad``, no length more than ``max_step_m``, and no point of
    the robot more than ``max_step_m`` between consecutive samples (:func:`densify`).
    Returns (Q (n, nq), segment index (n,), t in [0, 1] (n,))."""
    qs = world.check_Q(qs, "qs")
    if len(qs) == 1:
        return qs.copy(), np.zeros(1, int), np.zeros(1)
    Q, td = densify(world, qs, np.arange(len(qs), dtype=float), max_step_rad, max_step_m)
    seg = np.minimum(np.floor(td).astype(int), len(qs) - 2)
    tt = td - seg
    return Q, seg, tt


def _report(world, Q, seg, tt, n_seg, many, max_step_m) -> PathReport:
    common = dict(
        n_checked=len(Q),
        max_displacement_m=float(max_step_m),
        min_clearance_m=float(many.min_clearance_m.min()),
        min_env_clearance_m=float(many.env_clearance_m.min()),
        warnings=many.warnings,
        clearances_m=many.min_clearance_m,
    )
    invalid = np.flatnonzero(many.invalid)
    hit = invalid if len(invalid) else np.flatnonzero(~many.free)
    if len(hit) == 0:
        return PathReport(Status.OK, "", **common)
    k = int(hit[0])
    where = f"step {k} of {len(Q)} (segment {int(seg[k])}, t = {tt[k]:.4f})"
    report = world.check(Q[k])
    if len(invalid):
        status = Status.INVALID
        reason = f"beyond the joint limits from {where}: " + "; ".join(report.limit_problems)
        n_col = int((many.statuses == Status.COLLIDING.value).sum())
        if n_col:
            reason += f"; {n_col} other step(s) colliding"
    else:
        status = Status.COLLIDING
        reason = f"first contact at {where}: {report.reason}"
    return PathReport(
        status,
        reason,
        index=int(seg[k]),
        t=float(tt[k]),
        s=float((seg[k] + tt[k]) / n_seg),
        q=Q[k],
        report=report,
        **common,
    )


def check_path(world, qs, max_step_rad: float = STEP_RAD, max_step_m: float = STEP_M) -> PathReport:
    """Check the piecewise-linear path through ``qs`` (k, nq) at every interpolated step
    (see :meth:`interpolate`). Between two checked steps no point of the robot moves more
    than ``max_step_m``, so the clearance between steps is >= the checked clearance minus
    ``max_step_m``: with the margin larger than the step no contact slips through.

    Status: ``ok`` when every step is free; ``invalid`` when a step lies beyond the joint
    limits (the box of limits is convex, so that happens only on a segment with a waypoint
    outside it); else ``colliding``. The first step that is not free is located (segment
    index, t, s) and checked with :meth:`World.check` (``report``)."""
    if not (max_step_rad > 0 and max_step_m > 0):
        raise InputError(f"check_path: steps must be positive, got {max_step_rad}, {max_step_m}")
    qs = np.atleast_2d(np.asarray(qs, float))
    if len(qs) == 1:
        qs = np.vstack([qs, qs])
    Q, seg, tt = world.interpolate(qs, max_step_rad, max_step_m)
    many = world.check_many(Q)
    return _report(world, Q, seg, tt, max(1, len(qs) - 1), many, max_step_m)


def _coarse_blocked(world, Qa, Qb, seg_owner, n_paths, step_rad, step_m, exact) -> np.ndarray:
    """(n_paths,) bool: a path with a segment point that is not free among a coarse
    pre-sampling (16 x the steps in joint space, no kinematics): such a path touches (or is
    not proven free) at a point of its own segments, whatever the fine samples say."""
    k = _joint_steps(world, Qa, Qb, 16 * step_rad, 16 * step_m)
    seg = np.repeat(np.arange(len(Qa)), k)
    j = np.arange(len(seg)) - np.repeat(np.cumsum(k) - k, k)
    u = (j + 0.5) / k[seg]  # interior points (the ends are checked by the fine pass)
    Q = world.check_Q(Qa[seg] + u[:, None] * (Qb - Qa)[seg], "paths")
    bad = np.zeros(n_paths, bool)
    bad[np.unique(seg_owner[seg[~world.check_many(Q, exact=exact).free]])] = True
    return bad


def check_paths(
    world, paths, max_step_rad: float = STEP_RAD, max_step_m: float = STEP_M, exact: bool = True
) -> np.ndarray:
    """Many candidate paths (a list of (k_j, nq) waypoint arrays) checked in a few
    ``check_many`` batches, with the samples of :func:`check_path`. Returns (len(paths),)
    bool: the path is free at every step (the verdict :func:`check_path` gives it), False
    also where a coarse pre-sample of its segments is not free (a point of the path that
    touches, or that the check cannot prove free: never a free verdict it would not give).

    Coarse to fine: the blocked candidates (most of a planner's) are found at a fraction of
    their samples, and only the others are densified and checked in full."""
    paths = [np.atleast_2d(np.asarray(W, float)) for W in paths]
    if not paths:
        return np.zeros(0, bool)
    free = np.ones(len(paths), bool)
    multi = [j for j, W in enumerate(paths) if len(W) > 1]
    if multi:
        Qa = np.vstack([paths[j][:-1] for j in multi])
        Qb = np.vstack([paths[j][1:] for j in multi])
        own = np.concatenate([np.full(len(paths[j]) - 1, j) for j in multi])
        free &= ~_coarse_blocked(world, Qa, Qb, own, len(paths), max_step_rad, max_step_m, exact)
    # the survivors: every segment densified in one call (one batch of kinematics, not one
    # per path), then checked coarse to fine
    Qa, Qb, seg_owner, ends, end_owner = [], [], [], [], []
    for j, W in enumerate(paths):
        if not free[j]:
            continue
        if len(W) > 1:
            Qa.append(W[:-1])
            Qb.append(W[1:])
            seg_owner.append(np.full(len(W) - 1, j))
        ends.append(W[-1])
        end_owner.append(j)
    if not ends:
        return free
    if Qa:
        A, seg, _ = densify_segments(world, np.vstack(Qa), np.vstack(Qb), max_step_rad, max_step_m)
        owner = np.concatenate([np.concatenate(seg_owner)[seg], end_owner])
        Q = np.vstack([A, np.array(ends)])
    else:
        owner, Q = np.array(end_owner), np.array(ends)
    Q = world.check_Q(Q, "paths")
    # every 16th sample (and every end) first, then every 4th, then the rest, each pass over
    # the paths not yet blocked. A path is free when every sample is, so the verdicts are
    # those of one pass over all samples
    pos = np.arange(len(Q))
    pos[len(Q) - len(ends) :] = 0  # the ends in the first pass
    done = np.zeros(len(Q), bool)
    for stride in (16, 4, 1):
        sel = np.flatnonzero(~done & (pos % stride == 0) & free[owner])
        if len(sel) == 0:
            continue
        done[sel] = True
        bad = sel[~world.check_many(Q[sel], exact=exact).free]
        free[np.unique(owner[bad])] = False
    return free
