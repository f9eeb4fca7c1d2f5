"""Checking a sampled trajectory at every sample: the fast conservative world check on every
(distinct) sample, finer checks only where they are needed.

1. ``world.check_many`` on every distinct sample gives a lower bound on the clearance; a sample
   whose bound is at least the margin is proven free (a robot standing still is checked once).
2. A *probe* of one sample brackets its true clearance: ``world.check`` gives [lower, lower +
   deviation]; when that bracket straddles the boundary in question (the margin, or 0 for the
   first touch), ``world.verify`` gives the exact clearance.
3. Between two samples the clearance changes by at most how far any point of the robot moves,
   which is at most the sum of the per-step displacements (``world.max_displacement``). So a
   gap between two probed samples is decided without more checks when that bound keeps every
   sample in it on one side of the boundary; otherwise its middle is probed (bisection). Each
   run of flagged samples is resolved this way to sample resolution: the contact intervals'
   ends are exact, and so is the first touch (walked from the start of each interval; the
   exact check decides touching from the triangles, so a robot that cuts through a surface is
   touching however deep it goes, and between probes the clearance bound moves by at most
   the displacement bound).
4. The minimum clearance: the exact clearance of each interval's deepest probes, then of the
   valleys of the bound: up to ``max_candidates`` of them are bracketed by ``world.check``
   and the lowest settled exactly (at most ``max_verify`` extra exact checks);
   ``min_clearance_lower_m`` is the proven lower bound over all samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

FREE, NEAR, TOUCH = 0, 1, 2


@dataclass
class SampleCheck:
    """Outcome of :func:`check_samples` (arrays of length n, one per sample).

    category : 0 free, 1 within the margin (touching samples are also 1)
    lower_m : proven lower bound on the clearance at each sample (m)
    intervals : (start, end, first_touch or -1) sample indices of each run within the margin
    reports : {sample index: CollisionReport} of the finer checks made (exact ones have
        ``exact`` set)
    """

    category: np.ndarray
    lower_m: np.ndarray
    intervals: list = field(default_factory=list)
    reports: dict = field(default_factory=dict)
    n_unique: int = 0
    n_check: int = 0
    n_verify: int = 0
    min_index: int = -1
    min_clearance_m: float = math.inf


class _Prober:
    def __init__(self, world, Qu):
        self.world, self.Qu = world, Qu
        self.margin = world.margin_m
        self.checks: dict[int, object] = {}
        self.exact: dict[int, object] = {}

    def bracket(self, u: int, boundary: float | None = None) -> tuple[float, float]:
        """[lo, hi] of the true clearance at u; exact when the check straddles boundary."""
        if u in self.exact:
            e = self.exact[u].min_clearance_m
            return e, e
        rep = self.checks.get(u)
        if rep is None:
            rep = self.checks[u] = self.world.check(self.Qu[u])
        lo, hi = rep.min_clearance_m, rep.min_clearance_m + rep.deviation_m
        if boundary is None or (lo < boundary <= hi and math.isfinite(boundary)):
            e = self.verify(u).min_clearance_m
            return e, e
        return lo, hi

    def touch_bracket(self, u: int) -> tuple[float, float]:
        """[lo, hi] of the true clearance at u for the first touch (boundary 0): the fast
        check's bracket unless it straddles zero, then the exact check's, which decides
        touching exactly (:meth:`World.verify`): touching, hi is its (negative) figure and
        lo unknown (-inf); clear, the truth lies in [max(figure - cover, 0), figure]."""
        if u not in self.exact:
            lo, hi = self.bracket(u, math.inf)  # the fast check only
            if not lo < 0.0 <= hi:
                return lo, hi
        rep = self.verify(u)
        e = rep.min_clearance_m
        if e < 0.0:
            return -math.inf, e
        return max(e - rep.deviation_m, 0.0), e

    def verify(self, u: int):
        if u not in self.exact:
            self.exact[u] = self.world.verify(self.Qu[u])
        return self.exact[u]

    def best_report(self, u: int):
        return self.exact.get(u) or self.checks.get(u)


def check_samples(
    world, Q: np.ndarray, max_verify: int = 2, max_candidates: int = 40
) -> SampleCheck:
    """Check every row of Q (n, nq). See the module docstring."""
    n = len(Q)
    margin = world.margin_m
    changed = np.ones(n, bool)
    changed[1:] = np.any(Q[1:] != Q[:-1], axis=1)
    uidx = np.flatnonzero(changed)
    group = np.cumsum(changed) - 1
    Qu = Q[uidx]
    fast = world.check_many(Qu)
    lower_u = np.asarray(fast.min_clearance_m, float).copy()
    cat_u = np.zeros(len(uidx), int)
    flagged = np.asarray(~fast.free, bool)
    pr = _Prober(world, Qu)
    # cumulative displacement bound D (D[k] - D[a] >= how far any point moves from a to k)
    D = np.zeros(len(uidx))
    runs = []
    if flagged.any():
        edges = np.flatnonzero(np.diff(np.r_[0, flagged.astype(int), 0]))
        runs = list(zip(edges[::2], edges[1::2] - 1, strict=True))
        steps = np.zeros(len(uidx))
        for s, e in runs:
            a, b = max(s - 1, 0), min(e + 1, len(uidx) - 1)
            if b > a:
                steps[a + 1 : b + 1] = world.max_displacement(Qu[a:b], Qu[a + 1 : b + 1])
        D = np.cumsum(steps)

    def cat_of(lo, hi):
        return FREE if lo >= margin else NEAR

    def probe(u):
        lo, hi = pr.bracket(u, margin)
        lower_u[u] = max(lower_u[u], lo)
        return lo, hi

    for s, e in runs:
        b_s, b_e = probe(s), probe(e)
        cat_u[s], cat_u[e] = cat_of(*b_s), cat_of(*b_e)
        stack = [(s, e)]
        while stack:
            a, b = stack.pop()
            if b - a <= 1:
                continue
            (lo_a, hi_a), (lo_b, hi_b) = pr.bracket(a, margin), pr.bracket(b, margin)
            ca, cb = cat_u[a], cat_u[b]
            if ca == cb:
                ks = np.arange(a + 1, b)
                da, db = D[ks] - D[a], D[b] - D[ks]
                if ca == NEAR:
                    ok = (hi_a + da < margin) | (hi_b + db < margin)
                else:
                    ok = (lo_a - da >= margin) | (lo_b - db >= margin)
                if ok.all():
                    cat_u[ks] = ca
                    lower_u[ks] = np.maximum(lower_u[ks], np.maximum(lo_a - da, lo_b - db))
                    continue
            m = (a + b) // 2
            cat_u[m] = cat_of(*probe(m))
            stack += [(a, m), (m, b)]

    # contact intervals and the first touch in each (walk: skip what is proven not touching)
    intervals = []
    near = cat_u >= NEAR
    if near.any():
        edges = np.flatnonzero(np.diff(np.r_[0, near.astype(int), 0]))
        for s, e in zip(edges[::2], edges[1::2] - 1, strict=True):
            k, touch = s, -1
            while k <= e:
                lo, hi = pr.touch_bracket(k)
                lower_u[k] = max(lower_u[k], lo)
                if hi < 0.0:
                    touch = k
                    break
                ks = np.arange(k + 1, e + 1)
                ok = lo - (D[ks] - D[k]) >= 0.0
                bad = np.flatnonzero(~ok)
                if len(bad) == 0:
                    break
                k = int(ks[bad[0]])
            # the deepest probe of the interval, exactly
            inside = [u for u in set(pr.checks) | set(pr.exact) if s <= u <= e]

            def lo_of(u):
                return pr.best_report(u).min_clearance_m

            def hi_of(u):
                r = pr.best_report(u)
                return r.min_clearance_m + (0.0 if r.exact else r.deviation_m)

            pr.verify(min(inside, key=lo_of))
            pr.verify(min(inside, key=hi_of))
            intervals.append((int(s), int(e), int(touch)))
    for u, rep in pr.exact.items():
        e = rep.min_clearance_m
        if e >= 0.0:  # clear: the truth is within the cover below the figure, and >= 0
            lower_u[u] = max(lower_u[u], max(e - rep.deviation_m, 0.0))
        else:  # touching: the robot reaches at least that deep; nothing bounds it below
            lower_u[u] = min(lower_u[u], e)

    best_u, best = -1, math.inf
    for u, rep in pr.exact.items():
        if rep.min_clearance_m < best:
            best_u, best = u, rep.min_clearance_m
    # the minimum clearance: candidates are the valleys of the bound; the fast check brackets
    # them, the exact check settles the lowest (at most max_verify of them)
    lo_all = lower_u
    valley = np.ones(len(lo_all), bool)
    valley[1:] &= lo_all[1:] <= lo_all[:-1]
    valley[:-1] &= lo_all[:-1] <= lo_all[1:]
    cand = np.flatnonzero(valley)
    cand = cand[np.argsort(lo_all[cand], kind="stable")][:max_candidates]
    brackets = []
    for u in cand:
        if lo_all[u] >= best:
            break
        lo, hi = pr.bracket(int(u), math.inf)  # the fast check only
        brackets.append((lo, hi, int(u)))
    if brackets:
        cap = min(hi for _, hi, _ in brackets)
        spent = 0
        for lo, _, u in sorted(brackets):
            if lo >= best or lo > cap or spent >= max_verify:
                break
            if u in pr.exact:
                continue
            rep = pr.verify(u)
            spent += 1
            if rep.min_clearance_m < best:
                best_u, best = u, rep.min_clearance_m
    to_sample = {int(uidx[u]): r for u, r in pr.checks.items()}
    to_sample.update({int(uidx[u]): r for u, r in pr.exact.items()})
    # intervals in sample indices (a still robot repeats its unique sample)
    last = np.r_[uidx[1:] - 1, n - 1]
    return SampleCheck(
        category=cat_u[group],
        lower_m=lower_u[group],
        intervals=[
            (int(uidx[s]), int(last[e]), int(uidx[k]) if k >= 0 else -1) for s, e, k in intervals
        ],
        reports=to_sample,
        n_unique=len(uidx),
        n_check=len(pr.checks),
        n_verify=len(pr.exact),
        min_index=int(uidx[best_u]) if best_u >= 0 else -1,
        min_clearance_m=best,
    )


def check_spans(world, t: np.ndarray, Q: np.ndarray, spans, max_verify: int = 2) -> SampleCheck:
    """:func:`check_samples` with other worlds for time spans [(t_start_s, t_end_s, world)]
    (samples with t_start_s <= t <= t_end_s; e.g. a world with a held object) and ``world``
    elsewhere; the pieces are joined (an interval across a joint is one interval)."""
    n = len(Q)
    owner = np.full(n, -1)
    for k, (a, b, _) in enumerate(spans):
        owner[(t >= a - 1e-9) & (t <= b + 1e-9)] = k
    if (owner < 0).all():
        return check_samples(world, Q, max_verify)
    cuts = np.flatnonzero(np.diff(owner)) + 1
    bounds = list(zip(np.r_[0, cuts], np.r_[cuts, n], strict=True))
    cat, low = np.zeros(n, int), np.zeros(n)
    out = SampleCheck(category=cat, lower_m=low)
    for a, b in bounds:
        w = world if owner[a] < 0 else spans[owner[a]][2]
        part = check_samples(w, Q[a:b], max_verify)
        cat[a:b], low[a:b] = part.category, part.lower_m
        for s, e, k in part.intervals:
            s, e, k = s + a, e + a, (k + a if k >= 0 else -1)
            if out.intervals and out.intervals[-1][1] == s - 1:
                s0, _, k0 = out.intervals.pop()
                s, k = s0, (k0 if k0 >= 0 else k)
            out.intervals.append((s, e, k))
        out.reports.update({u + a: r for u, r in part.reports.items()})
        out.n_unique += part.n_unique
        out.n_check += part.n_check
        out.n_verify += part.n_verify
        if part.min_clearance_m < out.min_clearance_m:
            out.min_clearance_m, out.min_index = part.min_clearance_m, part.min_index + a
    return out


def contact_intervals(t: np.ndarray, chk: SampleCheck) -> list[dict]:
    """Every run of samples within the margin: {t_start_s, t_end_s, touching,
    first_touch_s, min_clearance_m, clearance_kind, t_min_s, parts, pairs, p_W}; the parts,
    pairs and point come from the exact check with the smallest clearance in the run
    (``clearance_kind``: ``signed``, or ``unsigned_distance`` where that figure is a distance
    to an open surface, negative where the surface cuts into the robot: see
    :meth:`flexdrake.world.World.verify`)."""
    out = []
    for s, e, touch in chk.intervals:
        inside = [(k, r) for k, r in chk.reports.items() if s <= k <= e and r.exact]
        k, rep = min(inside, key=lambda kr: kr[1].min_clearance_m)
        contacts = sorted(rep.contacts, key=lambda c: c.distance_m)
        parts = sorted({c.link for c in contacts} | {c.other for c in contacts})
        out.append(
            {
                "t_start_s": float(t[s]),
                "t_end_s": float(t[e]),
                "touching": touch >= 0,
                "first_touch_s": float(t[touch]) if touch >= 0 else None,
                "min_clearance_m": float(rep.min_clearance_m),
                "clearance_kind": getattr(rep, "clearance_kind", "signed"),
                "t_min_s": float(t[k]),
                "parts": parts,
                "pairs": [
                    {
                        "link": c.link,
                        "other": c.other,
                        "kind": c.kind,
                        "distance_m": float(c.distance_m),
                    }
                    for c in contacts
                ],
                "p_W": [float(v) for v in contacts[0].point_W] if contacts else None,
            }
        )
    return out
