"""Time-aware shortcutting of a free joint-space polyline (issue 20 §1).

The cost of a straight joint segment is the time no motion along it can beat: the largest
rest-to-rest trapezoid ``trapezoid(|dq_i|, v_i, a_i)`` over the positions and the displaced
volume over the pump flow (:func:`segment_time`), not its Euclidean length. First the
vertex-to-vertex jumps (:func:`prune`: from each kept vertex the farthest later one reached
free, one batch per vertex kept); then each round draws
candidate shortcuts - vertex to vertex, and between random points of two segments (partial
shortcuts) - ranks them by the time they save, checks the best ``batch`` of them as one
``check_many`` batch (:func:`flexdrake.world.paths.check_paths`, the samples of
``World.check_path``) and applies the free ones that do not overlap, best first. The draws
come from a seeded numpy generator: the same seed gives the same path.

Rest-to-rest segment times are subadditive (a trapezoid's time is concave in the distance
and zero at zero; the piston volume obeys the triangle inequality), so a shortcut never
lengthens the path's rest-at-every-corner time; the planner keeps whichever timing of the
original and the shortened path is faster (:meth:`Planner.shortest_timing`).
"""

from __future__ import annotations

import math

import numpy as np


def segment_time(robot, flow_model=None, pump_m3_s: float | None = None):
    """A function ``cost(QA (m, nq), QB (m, nq)) -> (m,)`` s: the rest-to-rest lower bound of
    the straight motion between the rows (trapezoids, and the pump when given)."""
    from flexdrake.planning.timing import trapezoid_time

    v, a = robot.v_max, robot.a_max

    def cost(QA, QB):
        QA, QB = np.atleast_2d(QA), np.atleast_2d(QB)
        t = trapezoid_time(QB - QA, v, a).max(axis=1)
        if flow_model is not None and pump_m3_s:
            t = np.maximum(t, flow_model.volumes(QA, QB) / pump_m3_s)
        return t

    return cost


def path_time(cost, W) -> float:
    """The rest-at-every-corner cost (s) of the polyline W (k, nq)."""
    W = np.asarray(W, float)
    return float(cost(W[:-1], W[1:]).sum()) if len(W) > 1 else 0.0


def _candidates(W, seg, rng, n_vertex: int, n_partial: int):
    """Candidate shortcuts (ia, ua, ib, ub): from segment ia at fraction ua to segment ib at
    fraction ub (ia < ib; ua = 0 / ub = 1 at a vertex)."""
    k = len(W) - 1  # segments
    out = set()
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    if len(pairs) > n_vertex:
        pick = rng.choice(len(pairs), n_vertex, replace=False)
        pairs = [pairs[p] for p in pick]
    for i, j in pairs:  # vertex i -> vertex j + 1
        out.add((i, 0.0, j, 1.0))
    w = seg / max(seg.sum(), 1e-12)
    for _ in range(n_partial):
        i, j = sorted(rng.choice(k, 2, replace=True, p=w))
        if i == j:
            if k == 1:
                continue
            j = min(k - 1, i + 1) if i + 1 < k else i
            i = j - 1
        out.add((int(i), float(rng.uniform(0.05, 0.95)), int(j), float(rng.uniform(0.05, 0.95))))
    return sorted(out)


def prune(world, W, cost, stats: dict | None = None):
    """Greedy vertex pruning: from each kept vertex, the farthest later vertex that the
    straight segment reaches free (all later vertices checked coarse as one batch, then the
    farthest few that pass at the path check's samples, one small batch after another until
    one is free), then on from there. W (k, nq) -> (k', nq), the same ends."""
    from flexdrake.world.paths import check_paths

    W = np.asarray(W, float)
    if len(W) < 3:
        return W
    out = [0]
    n_batches = 0
    while out[-1] < len(W) - 1:
        i = out[-1]
        js = np.arange(len(W) - 1, i + 1, -1)  # farthest first
        segs = [np.array([W[i], W[j]]) for j in js]
        coarse = check_paths(world, segs, math.radians(4.0), 0.04, exact=False)
        n_batches += 1
        nxt = i + 1
        cand = np.flatnonzero(coarse)[:6]  # the farthest few that pass the coarse check
        # at the fine samples in the order farthest first (1, then 2, then 3): the farthest
        # coarse-free jump is mostly free, and the others need not be checked then
        lo = 0
        for size in (1, 2, 3):
            part = cand[lo : lo + size]
            lo += size
            if not len(part):
                break
            fine = check_paths(world, [segs[c] for c in part])
            n_batches += 1
            if fine.any():
                nxt = int(js[part[np.argmax(fine)]])
                break
        out.append(nxt)
    if stats is not None:
        stats["prune_batches"] = n_batches
        stats["pruned"] = len(W) - len(out)
    return W[out]


def shortcut(
    world,
    W,
    cost,
    seed: int = 0,
    rounds: int = 6,
    batch: int = 24,
    n_partial: int = 48,
    min_saving_s: float = 1e-3,
    stats: dict | None = None,
):
    """A shortened free polyline (k', nq) from the free polyline W (k, nq) by time-aware
    shortcuts (see the module); W itself when nothing saves time. ``cost`` from
    :func:`segment_time`. ``stats`` (optional dict) receives the counts: rounds, candidates
    checked, batches, applied."""

    W = np.asarray(W, float)
    rng = np.random.default_rng(seed)
    st = {"rounds": 0, "checked": 0, "batches": 0, "applied": 0}
    if len(W) > 3:
        # the vertex-to-vertex jumps first (an RRT path has many), one batch per vertex kept
        Wp = prune(world, W, cost, st)
        if path_time(cost, Wp) <= path_time(cost, W):
            W = Wp
    for _ in range(rounds):
        if len(W) < 3:
            break
        st["rounds"] += 1
        seg = cost(W[:-1], W[1:])
        cands = _candidates(W, seg, rng, 4 * batch, n_partial)
        A = np.array([W[i] + ua * (W[i + 1] - W[i]) for i, ua, _, _ in cands])
        B = np.array([W[j] + ub * (W[j + 1] - W[j]) for _, _, j, ub in cands])
        # the time along the path between the two points, by the same cost (one batch each)
        ci = np.array([c[0] for c in cands])
        cj = np.array([c[2] for c in cands])
        csum = np.concatenate([[0.0], np.cumsum(seg)])  # seg[i + 1 : j].sum() for every pair
        before = cost(A, W[ci + 1]) + (csum[cj] - csum[np.minimum(ci + 1, cj)]) + cost(W[cj], B)
        saving = before - cost(A, B)
        order = [int(x) for x in np.argsort(-saving) if saving[x] > min_saving_s][:batch]
        if not order:
            break
        pieces = {x: np.array([A[x], B[x]]) for x in order}
        applied = _free_disjoint(world, cands, order, pieces, batch)
        st["checked"] += len(order)
        st["batches"] += 1
        if not applied:
            continue
        st["applied"] += len(applied)
        W = _apply(W, applied)
    if stats is not None:
        stats.update(st)
    return W


def _free_disjoint(world, cands, order, pieces, batch: int, group: int = 3):
    """The replacements (lo, hi, V) to apply: of the candidates ``order`` (best first; cands
    (ia, ua, ib, ub)) whose new pieces ``pieces[x]`` (m, nq) are free - checked coarse first
    (4 deg / 4 cm, the field's bound alone: stricter), then at the path check's own samples
    - those that do not overlap a better one. The fine check goes best first, ``group``
    candidates per batch, and skips a candidate that overlaps one already taken (it could
    not be applied), up to ``max(6, batch // 2)`` candidates in all: the greedy choice of
    checking every coarse-free candidate, with most of the checks left out."""
    from flexdrake.world.paths import check_paths

    paths = [pieces[x] for x in order]
    coarse = check_paths(world, paths, math.radians(4.0), 0.04, exact=False)
    todo = [int(k) for k in np.flatnonzero(coarse)]
    used: list[tuple[float, float]] = []
    applied = []
    budget = max(6, batch // 2)

    def span(k):
        i, ua, j, ub = cands[order[k]]
        return i + ua, j + ub

    def clear(k):
        lo, hi = span(k)
        return all(hi <= a0 or lo >= b0 for a0, b0 in used)

    while todo and budget > 0:
        todo = [k for k in todo if clear(k)]
        part, todo = todo[: min(group, budget)], todo[min(group, budget) :]
        if not part:
            break
        budget -= len(part)
        free = check_paths(world, [paths[k] for k in part])
        for k, ok in zip(part, free, strict=True):
            if ok and clear(k):
                used.append(span(k))
                applied.append((*span(k), paths[k]))
    return applied


def _apply(W, applied):
    """W with every (lo, hi, V) replacement applied: the path parameter interval [lo, hi]
    (segment index + fraction) replaced by the polyline V (m, nq), which starts and ends at
    the path's points at lo and hi (a full shortcut: V = [a, b])."""
    applied = sorted(applied, key=lambda x: x[0])
    out = [W[0]]
    pos = 0.0  # path parameter reached
    for lo, hi, V in applied:
        # the vertices strictly between pos and lo
        for v in range(int(np.floor(pos)) + 1, int(np.ceil(lo))):
            if pos < v < lo:
                out.append(W[v])
        if not np.allclose(out[-1], V[0], rtol=0, atol=1e-12):
            out.append(V[0])
        out.extend(V[1:])
        pos = hi
    for v in range(int(np.floor(pos)) + 1, len(W)):
        if v > pos + 1e-12:
            out.append(W[v])
    if not np.allclose(out[-1], W[-1], rtol=0, atol=1e-12):
        out.append(W[-1])
    Wn = np.array(out)
    keep = np.r_[True, np.any(np.abs(np.diff(Wn, axis=0)) > 1e-12, axis=1)]
    return Wn[keep]


def _partial(W, i, ua, j, ub, sel):
    """The polyline (m, nq) from the point at segment i, fraction ua, to the point at
    segment j, fraction ub, along W, with the positions ``sel`` (nq,) bool moved linearly
    between their values at the two points (by the path's own parameter) while the others
    follow the path (Geraerts and Overmars' partial shortcut)."""
    a = W[i] + ua * (W[i + 1] - W[i])
    b = W[j] + ub * (W[j + 1] - W[j])
    V = np.vstack([a[None], W[i + 1 : j + 1], b[None]])
    d = np.linalg.norm(np.diff(V[:, ~sel], axis=0), axis=1) if (~sel).any() else None
    if d is None or d.sum() <= 1e-12:
        d = np.ones(len(V) - 1)
    t = np.concatenate([[0.0], np.cumsum(d)]) / max(d.sum(), 1e-300)
    V = V.copy()
    V[:, sel] = a[sel] + t[:, None] * (b[sel] - a[sel])
    return V


def partial_shortcut(
    world,
    W,
    cost,
    groups,
    seed: int = 0,
    rounds: int = 4,
    batch: int = 24,
    n_draw: int = 96,
    min_saving_s: float = 1e-3,
    stats: dict | None = None,
):
    """Partial shortcuts: each round draws ``n_draw`` candidates (two random points of the
    path, weighted by segment time, and one of ``groups``, (nq,) bool masks), in which that
    group moves straight between the two points while the others follow the path; ranks them
    by the time they save, checks the best ``batch`` as one batch (coarse, then the path
    check's samples) and applies the free ones that do not overlap. A detour that swings the
    wrist out and back while the arm turns loses the swing. W (k, nq) free -> (k', nq)."""

    W = np.asarray(W, float)
    rng = np.random.default_rng(seed + 1)
    st = {"partial_rounds": 0, "partial_checked": 0, "partial_applied": 0}
    groups = [np.asarray(g, bool) for g in groups if np.asarray(g, bool).any()]
    for _ in range(rounds):
        if len(W) < 3 or not groups:
            break
        st["partial_rounds"] += 1
        seg = cost(W[:-1], W[1:])
        w = seg / max(seg.sum(), 1e-12)
        k = len(W) - 1
        cands, Vs = [], []
        for _ in range(n_draw):
            i, j = sorted(rng.choice(k, 2, replace=True, p=w))
            ua, ub = rng.uniform(0.0, 1.0, 2)
            if i == j and ub <= ua:
                continue
            if i == j:  # inside one segment: a straight piece already
                continue
            g = groups[int(rng.integers(len(groups)))]
            cands.append((int(i), float(ua), int(j), float(ub)))
            Vs.append(_partial(W, i, ua, j, ub, g))
        if not cands:
            break
        # the time along the path between the two points, and along the new piece: one
        # cost batch for all candidates each
        csum = np.concatenate([[0.0], np.cumsum(seg)])
        ci = np.array([c[0] for c in cands])
        cj = np.array([c[2] for c in cands])
        first = np.array([V[0] for V in Vs])
        last = np.array([V[-1] for V in Vs])
        before = cost(first, W[ci + 1]) + (csum[cj] - csum[ci + 1]) + cost(W[cj], last)
        starts = np.cumsum([0] + [len(V) - 1 for V in Vs[:-1]])
        seg_new = cost(np.vstack([V[:-1] for V in Vs]), np.vstack([V[1:] for V in Vs]))
        saving = before - np.add.reduceat(seg_new, starts)
        order = [int(x) for x in np.argsort(-saving) if saving[x] > min_saving_s][:batch]
        if not order:
            break
        applied = _free_disjoint(world, cands, order, {x: Vs[x] for x in order}, batch)
        st["partial_checked"] += len(order)
        if applied:
            st["partial_applied"] += len(applied)
            W = _apply(W, applied)
    if stats is not None:
        stats.update(st)
    return W
