"""The re-check of every timed trajectory: a plan is called feasible only after it.

The trajectory is sampled every ``dt`` (0.01 s) and the polyline through the samples is
interpolated so that no angle moves more than 0.5 deg and no point of the robot (held object
included) more than 5 mm between checks (``World.interpolate``); every sample goes through the
conservative check (``World.check_many``: never free when touching). Between samples the
trajectory leaves the polyline by less than ``a dt^2 / 8`` (4e-6 rad at 0.35 rad/s^2). The
clearance reported is exact: ``World.verify`` at the worst samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.results import Status
from flexdrake.world.paths import STEP_M, STEP_RAD, densify

__all__ = ["STEP_M", "STEP_RAD", "Recheck", "check_path", "contact_lines", "densify", "recheck"]


@dataclass
class Recheck:
    """status : ok (free) | colliding;
    min_clearance_m : the true minimum of what was measured exactly (``World.verify`` at the
        worst samples): the room clearance and the self clearance where Drake measured it
        (never a query horizon); at a contact: the check's lower bound there;
    env_clearance_m, self_clearance_m : the two apart (self: inf when never measured);
    self_clearance_bound_m : where the self distance was not measured (nothing within the
        query's horizon), it is at least this (the horizon, m); None when measured everywhere;
    t_s : time (s, from the trajectory's start) of that minimum, or of the first contact;
    parts : [robot link, other part] at the minimum or at the first contact;
    contacts : one line per contact at the first colliding sample; n_checked samples;
    n_verified : samples verified exactly."""

    status: Status
    min_clearance_m: float = math.inf
    t_s: float = 0.0
    parts: list[str] = field(default_factory=list)
    contacts: list[str] = field(default_factory=list)
    n_checked: int = 0
    env_clearance_m: float = math.inf
    self_clearance_m: float = math.inf
    self_clearance_bound_m: float | None = None
    n_verified: int = 0

    @property
    def free(self) -> bool:
        return self.status is Status.OK


def _parts_of_min(world, q, report) -> list[str]:
    """[link, other] of the smallest clearance at q (from the exact report when it has
    contacts, else from the verifier's per-shape results or the self pairs)."""
    if report.contacts:
        c = min(report.contacts, key=lambda c: c.distance_m)
        return [c.link, c.other]
    extra = getattr(report, "held_parts", None)
    if extra:
        return list(extra)
    try:
        R, p = world.fk.one(q)
        pairs = world.self_pairs(q, max(world.config.self_horizon_m, world.margin_m))
        res, _ = world.verifier.shape_results(R[0], p[0], max(world.config.horizon_m, 0.05))
        env = min(res, key=lambda r: r.distance_m, default=None)
        slf = min(pairs, key=lambda s: s.distance_m, default=None)
        if slf is not None and (env is None or slf.distance_m <= env.distance_m):
            return [slf.link_a, slf.link_b]
        if env is not None:
            return [env.link, env.part]
    except (AttributeError, IndexError, TypeError):
        pass
    return []


def contact_lines(report) -> list[str]:
    """One line per contact of a CollisionReport (and its limit problems)."""
    lines = [c.describe() for c in report.contacts[:6]]
    lines += list(getattr(report, "limit_problems", []) or [])[:3]
    if not lines and getattr(report, "reason", ""):
        lines.append(report.reason)
    return lines


def recheck(world, timed, dt: float = 0.01, n_verify: int = 3) -> Recheck:
    """Re-check a :class:`~flexdrake.planning.timing.TimedPath` against ``world`` (a World
    or a held-object view of one)."""
    ts, Q = timed.sample(dt)
    # samples where nothing moves add nothing (a wait): keep the first of each run
    moved = np.r_[True, np.any(np.abs(np.diff(Q, axis=0)) > 1e-12, axis=1)]
    moved[-1] = True
    ts, Q = ts[moved], Q[moved]
    if len(Q) == 1:
        Q = np.vstack([Q, Q])
        ts = np.array([0.0, 0.0])
    Qd, t_dense = densify(world, Q, ts)
    many = world.check_many(Qd)
    hit = np.flatnonzero(~many.free)
    if len(hit):
        k = int(hit[0])
        rep = world.check(Qd[k])
        parts = [rep.contacts[0].link, rep.contacts[0].other] if rep.contacts else []
        return Recheck(
            Status.COLLIDING,
            float(rep.min_clearance_m),
            float(t_dense[k]),
            parts,
            contact_lines(rep),
            len(Qd),
        )
    # candidates: distinct local minima of the fast bound, tightened (``accurate``: refined
    # to the leaves below the horizon), then the exact verifier at the worst of those
    # (the fast bound is loose above the margin: the tight one, on every 4th sample and the
    # fast bound's local minima, ranks them; within its deviation bound of the truth)
    order = np.argsort(many.min_clearance_m)
    cands: list[int] = []
    for i in order:
        if all(abs(int(i) - j) > 20 for j in cands):
            cands.append(int(i))
        if len(cands) >= 8 * n_verify:
            break
    cands = sorted(set(cands) | set(range(0, len(Qd), 4)) | {len(Qd) - 1})
    tight = world.check_many(Qd[cands], accurate=True).min_clearance_m
    picked: list[int] = []
    for k in np.argsort(tight):
        if all(abs(cands[k] - j) > 20 for j in picked):
            picked.append(cands[k])
        if len(picked) >= n_verify:
            break
    best, env_min, self_min, self_bound = None, math.inf, math.inf, None
    for i in picked:
        rep = world.verify(Qd[i])
        env = float(rep.env_clearance_m)
        slf = math.inf if rep.self_clearance_is_bound else float(rep.self_clearance_m)
        if rep.self_clearance_is_bound:
            b = float(rep.self_clearance_m)
            self_bound = b if self_bound is None else min(self_bound, b)
        env_min, self_min = min(env_min, env), min(self_min, slf)
        measured = min(env, slf)
        if best is None or measured < best[2]:
            best = (i, rep, measured)
    i, rep, measured = best
    figures = dict(
        n_checked=len(Qd),
        env_clearance_m=env_min,
        self_clearance_m=self_min,
        self_clearance_bound_m=self_bound,
        n_verified=len(picked),
    )
    # every sample is proven free by the conservative check (its lower bound >= margin), so
    # the truth is >= the margin; the exact samples give the figure. A sampled clearance
    # below the margin would contradict that proof: report it as a contact.
    if measured < world.margin_m:
        return Recheck(
            Status.COLLIDING,
            float(measured),
            float(t_dense[i]),
            _parts_of_min(world, Qd[i], rep),
            contact_lines(rep),
            **figures,
        )
    return Recheck(
        Status.OK,
        float(measured),
        float(t_dense[i]),
        _parts_of_min(world, Qd[i], rep),
        [],
        **figures,
    )


def check_path(world, W):
    """The one path checker, ``World.check_path`` (:func:`flexdrake.world.paths.check_path`)
    of the polyline through W (k, nq) at 0.5 deg / 5 mm: a PathReport."""
    return world.check_path(np.atleast_2d(np.asarray(W, float)), STEP_RAD, STEP_M)
