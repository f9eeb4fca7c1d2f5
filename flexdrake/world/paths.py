"""Paths: interpolation with joint and Cartesian step bounds, and the first contact."""

from __future__ import annotations

import math

import numpy as np

from flexdrake.errors import InputError
from flexdrake.results import Status
from flexdrake.world.reports import PathReport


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


def max_displacement(world, Qa: np.ndarray, Qb: np.ndarray) -> np.ndarray:
    """(k,) upper bound (m) on how far any point of the robot's primitives moves between
    each row of Qa and Qb (k, nq) (root spheres: |dc| + radius x rotation angle)."""
    Ra, pa = world.kin.poses(Qa)
    Rb, pb = world.kin.poses(Qb)
    t = world.tree
    roots = t.roots
    lk = t.link[roots]
    ca = np.einsum("knij,nj->kni", Ra[:, lk], t.centre_L[roots]) + pa[:, lk]
    cb = np.einsum("knij,nj->kni", Rb[:, lk], t.centre_L[roots]) + pb[:, lk]
    dR = np.einsum("knji,knjl->knil", Ra[:, lk], Rb[:, lk])
    cos = np.clip((np.trace(dR, axis1=2, axis2=3) - 1.0) / 2.0, -1.0, 1.0)
    ang = np.arccos(cos)
    disp = np.linalg.norm(cb - ca, axis=2) + ang * t.radius[roots]
    return disp.max(axis=1)


def interpolate(world, qs, max_step_rad: float, max_step_m: float):
    """Samples along the piecewise-linear path through ``qs`` (k, nq) such that no angle
    moves more than ``max_step_rad``, no length more than ``max_step_m``, and no point of
    the robot more than ``max_step_m`` between consecutive samples.
    Returns (Q (n, nq), segment index (n,), t in [0, 1] (n,))."""
    qs = world.check_Q(qs, "qs")
    Qs, segs, ts = [qs[:1]], [np.array([0])], [np.array([0.0])]
    for i in range(len(qs) - 1):
        a, b = qs[i], qs[i + 1]
        dq = np.abs(b - a)
        n = 1
        if len(world._angle_idx):
            n = max(n, math.ceil(dq[world._angle_idx].max() / max_step_rad))
        if len(world._linear_idx):
            n = max(n, math.ceil(dq[world._linear_idx].max() / max_step_m))
        tt = np.linspace(0.0, 1.0, n + 1)
        for _ in range(4):
            Q = a + tt[:, None] * (b - a)
            disp = world.max_displacement(Q[:-1], Q[1:])
            if disp.max() <= max_step_m or len(tt) > 200_000:
                break
            k = np.maximum(1, np.ceil(disp / max_step_m).astype(int))
            tt = np.concatenate(
                [np.linspace(tt[j], tt[j + 1], k[j] + 1)[:-1] for j in range(len(k))] + [[1.0]]
            )
        Q = a + tt[:, None] * (b - a)
        Qs.append(Q[1:])
        segs.append(np.full(len(tt) - 1, i))
        ts.append(tt[1:])
    return np.concatenate(Qs), np.concatenate(segs), np.concatenate(ts)


def check_path(
    world, qs, max_step_rad: float = math.radians(0.5), max_step_m: float = 0.005
) -> PathReport:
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
    Q, seg, tt = world.interpolate(qs, max_step_rad, max_step_m)
    many = world.check_many(Q)
    n_seg = max(1, len(np.atleast_2d(qs)) - 1)
    common = dict(
        n_checked=len(Q),
        max_displacement_m=float(max_step_m),
        min_clearance_m=float(many.min_clearance_m.min()),
        min_env_clearance_m=float(many.env_clearance_m.min()),
        warnings=many.warnings,
        clearances_m=many.min_clearance_m,
    )
    invalid = np.flatnonzero(many.invalid)
    hit = invalid if len(invalid) else np.flatnonzero(many.colliding)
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
