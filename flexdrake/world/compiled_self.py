"""Compiled (numba) sphere-pair screen of robot self-collision (:mod:`.compiled`'s
:class:`Kernels` calls it): per candidate geometry pair, a lower bound on the two shapes'
distance from the sphere trees, refined only as far as Drake's exact query needs to be asked
(see :func:`_self_core`)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flexdrake.world.compiled_pairs import _pair as closed_pair

_INF = math.inf
#: sphere pairs of one link pair that the self screen looks at to tighten its bound above the
#: margin (below it, refinement goes on to the leaves: the verdict needs it)
SELF_BUDGET = 8
#: sphere pairs after which a link pair still undecided is left to Drake (bound -inf)
SELF_GIVE_UP = 256


@njit(cache=True, nogil=True)
def _centre(R, p, cL, link, nd):
    lk = link[nd]
    a0, a1, a2 = cL[nd, 0], cL[nd, 1], cL[nd, 2]
    return (
        R[lk, 0, 0] * a0 + R[lk, 0, 1] * a1 + R[lk, 0, 2] * a2 + p[lk, 0],
        R[lk, 1, 0] * a0 + R[lk, 1, 1] * a1 + R[lk, 1, 2] * a2 + p[lk, 1],
        R[lk, 2, 0] * a0 + R[lk, 2, 1] * a1 + R[lk, 2, 2] * a2 + p[lk, 2],
    )


@njit(cache=True, nogil=True)
def _self_core(
    R, p, cL, rad, over, link, children, leaf, a0, b0, k0, n_pairs, margin, horizon, budget, S, C
):
    """Sphere-pair bounds of the self clearance per candidate link pair, at link poses R (nl,
    3, 3), p (nl, 3), from the root pairs (a0, b0) of link pair k0 (each (n,), sorted by
    k0). S : :attr:`Kernels.shape_spheres` (root_slot (nodes,), roots, the shapes' spheres
    s_link, s_c (in the link frame), s_r, pair_shapes (n_pairs, 2), start (n_pairs + 1,):
    pair k's root pairs are start[k]:start[k + 1]).

    A sphere pair's lower bound is ``|c_a - c_b| - r_a - r_b``; its upper bound
    ``max(|c_a - c_b| + sd_a + sd_b, 0)`` with sd = overshoot - radius, the centre's signed
    distance to its shape: outside, a point of the shape lies sd from the centre; inside,
    the ball of radius -sd about it lies in the shape, so the points of the two shapes
    nearest along c_a -> c_b are at most that far apart (and a negative value means the
    shapes meet: the signed distance is <= 0). A pair is refined (its
    larger non-leaf sphere split) while its lower bound is below thr = max(margin, min(U,
    horizon)), U the best upper bound so far; a link pair with a pair of leaves below the
    margin, or with any sphere pair whose upper bound is below the margin (the two shapes
    come that close for certain: refining overlapping shapes to their leaves was most of the
    kernel's time), is not refined further (the caller asks Drake for its exact distance,
    its bound is below the margin: the frontier still covers both shapes); one that
    took more than ``budget`` sphere pairs refines only its pairs below the margin (the
    verdict needs them; the tightness above the margin is not worth more), and one that took
    more than :data:`SELF_GIVE_UP` stops with the bound -inf (Drake's one pair query is cheaper
    than more refinement of two overlapping links).

    Returns (lower (n_pairs,), thr, upper): the smallest final sphere-pair bound of each
    pair (+inf for none; where positive, a lower bound on the pair's distance: no leaves
    overlap, so the shapes are apart by at least that; where the shapes meet it is <= 0 but
    no bound on the depth), the final threshold and U. A pair whose bound is >= thr cannot
    hold the smallest self distance below the horizon, nor one below the margin.

    C : the closed-form pairs' arrays (:attr:`.compiled_pairs.ClosedPairs.args`: kind, link,
    R_LS, p_LS, dims): a pair with a closed form that the shapes' spheres do not settle gets
    its exact signed distance (a bound that is also the value; also an upper bound for thr)
    instead of refinement."""
    n = a0.shape[0]
    lower = np.full(n_pairs, _INF)
    hit = np.zeros(n_pairs, np.bool_)
    count = np.zeros(n_pairs, np.int64)
    cap = max(4 * n, 1024)
    ca = np.empty(cap, np.int64)
    cb = np.empty(cap, np.int64)
    ck = np.empty(cap, np.int64)
    na = np.empty(cap, np.int64)
    nb = np.empty(cap, np.int64)
    nk = np.empty(cap, np.int64)
    low = np.empty(cap)
    upper = _INF
    thr = max(margin, horizon)
    # the roots' world centres once (each root is in many root pairs), then one sphere per
    # shape (containing its roots): a pair of shapes whose spheres are thr apart has every
    # root pair final at the first level, with a bound at least the shapes' spheres' bound
    root_slot, roots, s_link, s_c, s_r, pair_shapes, start = S
    rc = np.empty((roots.shape[0], 3))
    for j in range(roots.shape[0]):
        rc[j, 0], rc[j, 1], rc[j, 2] = _centre(R, p, cL, link, roots[j])
    sc = np.empty((s_r.shape[0], 3))
    for j in range(s_r.shape[0]):
        sc[j, 0], sc[j, 1], sc[j, 2] = _centre(R, p, s_c, s_link, j)
    n = 0
    kind, c_link, c_R, c_p, c_dims = C
    buf = np.empty(10)
    for k in range(n_pairs):
        sa, sb = pair_shapes[k, 0], pair_shapes[k, 1]
        if sa >= 0 and sb >= 0:
            d = math.sqrt(
                (sc[sa, 0] - sc[sb, 0]) ** 2
                + (sc[sa, 1] - sc[sb, 1]) ** 2
                + (sc[sa, 2] - sc[sb, 2]) ** 2
            )
            lo = d - s_r[sa] - s_r[sb]
            if lo >= thr:
                lower[k] = lo
                continue
        if kind[k] != 0:  # closed form: the exact value
            closed_pair(k, kind, c_link, c_R, c_p, c_dims, R, p, buf)
            lower[k] = buf[0]
            upper = min(upper, max(buf[0], 0.0))
            continue
        for j in range(start[k], start[k + 1]):
            ca[n] = a0[j]
            cb[n] = b0[j]
            ck[n] = k0[j]
            n += 1
    while n > 0:
        for i in range(n):
            a, b = ca[i], cb[i]
            if root_slot[a] >= 0:
                j = root_slot[a]
                xa0, xa1, xa2 = rc[j, 0], rc[j, 1], rc[j, 2]
            else:
                xa0, xa1, xa2 = _centre(R, p, cL, link, a)
            if root_slot[b] >= 0:
                j = root_slot[b]
                xb0, xb1, xb2 = rc[j, 0], rc[j, 1], rc[j, 2]
            else:
                xb0, xb1, xb2 = _centre(R, p, cL, link, b)
            d = math.sqrt((xa0 - xb0) ** 2 + (xa1 - xb1) ** 2 + (xa2 - xb2) ** 2)
            lo = d - rad[a] - rad[b]
            low[i] = lo
            k = ck[i]
            count[k] += 1
            up = max(d + (over[a] - rad[a]) + (over[b] - rad[b]), 0.0)
            # a pair of leaves below the margin, or any sphere pair whose upper bound is
            # below it (the shapes come within the margin for certain): Drake decides
            if (lo < margin and leaf[a] and leaf[b]) or up < margin or count[k] > SELF_GIVE_UP:
                hit[k] = True
            upper = min(upper, up)
        thr = max(margin, min(upper, horizon))
        m2 = 0
        for i in range(n):
            a, b, k = ca[i], cb[i], ck[i]
            if (
                low[i] >= thr
                or (leaf[a] and leaf[b])
                or hit[k]
                or (low[i] >= margin and count[k] > budget)
            ):
                lower[k] = min(lower[k], low[i])
                continue
            split_a = not leaf[a] and (rad[a] >= rad[b] or leaf[b])
            s = a if split_a else b
            for j in range(children.shape[1]):
                ch = children[s, j]
                if ch < 0:
                    continue
                if m2 == na.shape[0]:  # grow the next level's buffers
                    na2 = np.empty(2 * m2, np.int64)
                    nb2 = np.empty(2 * m2, np.int64)
                    nk2 = np.empty(2 * m2, np.int64)
                    na2[:m2] = na[:m2]
                    nb2[:m2] = nb[:m2]
                    nk2[:m2] = nk[:m2]
                    na, nb, nk = na2, nb2, nk2
                na[m2] = ch if split_a else a
                nb[m2] = b if split_a else ch
                nk[m2] = k
                m2 += 1
        if m2 > ca.shape[0]:
            ca = np.empty(na.shape[0], np.int64)
            cb = np.empty(na.shape[0], np.int64)
            ck = np.empty(na.shape[0], np.int64)
            low = np.empty(na.shape[0])
        n = m2
        ca[:n] = na[:n]
        cb[:n] = nb[:n]
        ck[:n] = nk[:n]
    for k in range(n_pairs):
        if hit[k] and count[k] > SELF_GIVE_UP:  # undecided after that many: Drake decides
            lower[k] = -_INF
    return lower, thr, upper


@njit(cache=True, nogil=True)
def _self_many(R, p, cL, rad, over, link, children, leaf, a0, b0, k0, n_pairs, margin, horizon,
               budget, S, C, lower, thr, upper):  # fmt: skip
    for k in range(R.shape[0]):
        lo, th, up = _self_core(
            R[k],
            p[k],
            cL,
            rad,
            over,
            link,
            children,
            leaf,
            a0,
            b0,
            k0,
            n_pairs,
            margin,
            horizon,
            budget,
            S,
            C,
        )
        lower[k, :] = lo
        thr[k] = th
        upper[k] = up


@njit(cache=True, nogil=True)
def self_split(lo, closed, margin):
    """The screen's answer lo (n_pairs,) split for :func:`.selfcheck.self_distance`: (ask,
    d_closed, rest) with ask the rows below the margin (index order), d_closed the smallest
    value of the closed-form rows (their exact values; +inf for none) and rest the other rows
    without a closed form, by increasing bound (finite ones only)."""
    n = lo.shape[0]
    ask = np.empty(n, np.int64)
    other = np.empty(n, np.int64)
    na = 0
    no = 0
    d_closed = _INF
    for k in range(n):
        if closed[k]:
            d_closed = min(d_closed, lo[k])
        if lo[k] < margin:
            ask[na] = k
            na += 1
        elif not closed[k] and lo[k] < _INF:
            other[no] = k
            no += 1
    rest = other[:no][np.argsort(lo[other[:no]], kind="mergesort")]
    return ask[:na], d_closed, rest


def _shape_spheres(tree, shape_pairs, roots_of: dict, pair_of_root_pair: list) -> tuple:
    """The self kernel's view of the shapes (see :func:`_self_core`'s ``S``): each shape's
    sphere holds its root spheres (centre: their centres' mean), so it holds the shape."""
    ps = np.array(shape_pairs, np.int64).reshape(-1, 2)
    n_shapes = max(int(tree.shape.max()) if len(tree.shape) else -1, int(ps.max(initial=-1))) + 1
    s_link = np.zeros(n_shapes, np.int64)
    s_c = np.zeros((n_shapes, 3))
    s_r = np.full(n_shapes, np.inf)  # no roots: never settled by its sphere
    for k, rs in roots_of.items():
        c = tree.centre_L[rs].mean(axis=0)
        s_link[k], s_c[k] = int(tree.link[rs[0]]), c
        s_r[k] = float((np.linalg.norm(tree.centre_L[rs] - c, axis=1) + tree.radius[rs]).max())
    roots = np.asarray(tree.roots, np.int64)
    root_slot = np.full(len(tree.radius), -1, np.int64)
    root_slot[roots] = np.arange(len(roots))
    start = np.searchsorted(np.asarray(pair_of_root_pair, np.int64), np.arange(len(ps) + 1))
    return (root_slot, roots, s_link, s_c, s_r, ps, start.astype(np.int64))
