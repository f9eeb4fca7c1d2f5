"""Compiled (numba) kernels of the fast path: the sphere descent against the distance fields
and the sphere-pair screen of robot self-collision, for one configuration or many.

They compute what :meth:`FastPath._env` and :class:`.selfcheck.SelfScreen` compute in numpy,
with the same bounds (:meth:`DistanceField.bounds`, the trilinear corner bounds; never the
looser nearest-node ones) and the same refinement rules, level by level; per call they cost
microseconds where the numpy versions pay about 100 numpy calls per tree level. The numpy
versions stay: they serve views whose field is not a plain :class:`DistanceField` (the
workpiece allowance) and the callers that want the final spheres (``witness``).

numba compiles on first use (``cache=True``: once per machine, about 15 s, then loaded from
``__pycache__`` in about 0.3 s); :func:`warm_up` runs every kernel once, at world build.
"""

from __future__ import annotations

import math
import threading

import numpy as np
from numba import njit

from flexdrake.world.compiled_self import (  # noqa: F401 (re-exported)
    SELF_BUDGET,
    SELF_GIVE_UP,
    _self_core,
    _self_many,
    _shape_spheres,
    self_split,
)

_INF = math.inf


@njit(cache=True, nogil=True)
def _bounds(F, x0, x1, x2):
    """(lower, upper) of :meth:`DistanceField.bounds` at one point (x0, x1, x2), m.

    F : (lo_f (N,) float32, hi_f (N,) float32, geo (14,) float64) with geo = origin (3), h,
    dims (3), env_lo (3), env_hi (3), hollow (1.0 / 0.0)."""
    lo_f, hi_f, geo = F
    h = geo[3]
    d0, d1, d2 = int(geo[4]), int(geo[5]), int(geo[6])
    g0 = (x0 - geo[0]) / h
    g1 = (x1 - geo[1]) / h
    g2 = (x2 - geo[2]) / h
    f0, f1, f2 = math.floor(g0), math.floor(g1), math.floor(g2)
    if not (f0 >= 0 and f0 <= d0 - 2 and f1 >= 0 and f1 <= d1 - 2 and f2 >= 0 and f2 <= d2 - 2):
        if geo[13] != 0.0:
            return -_INF, _INF
        a = max(max(geo[7] - x0, x0 - geo[10]), 0.0)
        b = max(max(geo[8] - x1, x1 - geo[11]), 0.0)
        c = max(max(geo[9] - x2, x2 - geo[12]), 0.0)
        return math.sqrt(a * a + b * b + c * c), _INF
    i0, i1, i2 = int(f0), int(f1), int(f2)
    t0, t1, t2 = g0 - f0, g1 - f1, g2 - f2
    u0, u1, u2 = 1.0 - t0, 1.0 - t1, 1.0 - t2
    sy = d1 * d2
    base = i0 * sy + i1 * d2 + i2
    J2 = h * h * (t0 * u0 + t1 * u1 + t2 * u2)
    J = math.sqrt(J2)
    lip_lo = -_INF
    lip_hi = _INF
    wl = 0.0
    wl2 = 0.0
    wh = 0.0
    lmin = _INF
    rmin = _INF
    for bx in range(2):
        wx = t0 if bx else u0
        ox = u0 if bx else t0  # offset to the corner along x, in cells
        for by in range(2):
            wy = t1 if by else u1
            oy = u1 if by else t1
            for bz in range(2):
                wz = t2 if bz else u2
                oz = u2 if bz else t2
                k = base + bx * sy + by * d2 + bz
                lc = np.float64(lo_f[k])
                hc = np.float64(hi_f[k])
                r = h * math.sqrt(ox * ox + oy * oy + oz * oz)
                w = wx * wy * wz
                lip_lo = max(lip_lo, lc - r)
                lip_hi = min(lip_hi, hc + r)
                wl += w * lc
                wl2 += w * lc * lc
                wh += w * hc
                lmin = min(lmin, lc)
                rmin = min(rmin, r)
    lb = max(lip_lo, wl - J)
    sq = math.sqrt(max(wl2 - J2, 0.0))
    if lmin >= 0.0 and sq > rmin:
        lb = max(lb, sq)
    ub = min(lip_hi, wh + J)
    return lb, ub


@njit(cache=True, nogil=True)
def _node_bounds(F, x0, x1, x2):
    """(lower, upper) of :meth:`DistanceField.node_bounds` at one point: the nearest node n
    alone, ``lo_n - |x - n| <= d(x) <= hi_n + |x - n|`` (never tighter than :func:`_bounds`;
    outside the grid the same)."""
    lo_f, hi_f, geo = F
    h = geo[3]
    d0, d1, d2 = int(geo[4]), int(geo[5]), int(geo[6])
    g0 = (x0 - geo[0]) / h
    g1 = (x1 - geo[1]) / h
    g2 = (x2 - geo[2]) / h
    f0, f1, f2 = math.floor(g0), math.floor(g1), math.floor(g2)
    if not (f0 >= 0 and f0 <= d0 - 2 and f1 >= 0 and f1 <= d1 - 2 and f2 >= 0 and f2 <= d2 - 2):
        return _bounds(F, x0, x1, x2)
    n0, n1, n2 = math.floor(g0 + 0.5), math.floor(g1 + 0.5), math.floor(g2 + 0.5)
    k = int(n0) * d1 * d2 + int(n1) * d2 + int(n2)
    r = h * math.sqrt((g0 - n0) ** 2 + (g1 - n1) ** 2 + (g2 - n2) ** 2)
    return np.float64(lo_f[k]) - r, np.float64(hi_f[k]) + r


@njit(cache=True, nogil=True)
def _descend_core(
    R, p, cL, rad, over, link, children, leaf, roots, floor, F0, F1, has0, has1,
    margin, horizon, keep, decide, certain, quick,
    cur, plb, nxt, nplb, slb, sub, cen, ref, link_hit, c_node, c_cen, c_lb,
):  # fmt: skip
    """One configuration's descent; the arguments are :func:`descend_one`'s, unpacked, plus
    work arrays (each at least the tree's size; ``cen`` (n, 3)). Returns (lower, upper,
    number of contacts written to c_node, c_cen, c_lb). ``quick``: each sphere's nearest-node
    bounds first, the corner bounds only where those decide nothing (neither free nor a
    certain contact: the same verdicts, as in :meth:`FastPath._env`)."""
    n = roots.shape[0]
    for i in range(n):
        cur[i] = roots[i]
        plb[i] = -_INF
    for k in range(link_hit.shape[0]):
        link_hit[k] = False
    lower = _INF
    upper = _INF
    nc = 0
    while n > 0:
        for i in range(n):
            nd = cur[i]
            lk = link[nd]
            a0, a1, a2 = cL[nd, 0], cL[nd, 1], cL[nd, 2]
            x0 = R[lk, 0, 0] * a0 + R[lk, 0, 1] * a1 + R[lk, 0, 2] * a2 + p[lk, 0]
            x1 = R[lk, 1, 0] * a0 + R[lk, 1, 1] * a1 + R[lk, 1, 2] * a2 + p[lk, 1]
            x2 = R[lk, 2, 0] * a0 + R[lk, 2, 1] * a1 + R[lk, 2, 2] * a2 + p[lk, 2]
            cen[i, 0], cen[i, 1], cen[i, 2] = x0, x1, x2
            fl = floor[nd]
            has = has1 if fl else has0
            sd = over[nd] - rad[nd]
            s = u = _INF
            if has and quick:  # the nearest node first: enough where it decides
                if fl:
                    flo, fhi = _node_bounds(F1, x0, x1, x2)
                else:
                    flo, fhi = _node_bounds(F0, x0, x1, x2)
                s = max(flo - rad[nd], plb[i])
                u = fhi + sd if sd >= 0.0 else fhi - min(max(flo, 0.0), -sd)
            if has and (not quick or (s < margin and u >= margin)):
                if fl:
                    flo, fhi = _bounds(F1, x0, x1, x2)
                else:
                    flo, fhi = _bounds(F0, x0, x1, x2)
                s = max(flo - rad[nd], plb[i])
                u = fhi + sd if sd >= 0.0 else fhi - min(max(flo, 0.0), -sd)
            slb[i] = s
            sub[i] = u
            upper = min(upper, u)
        thr = max(margin, min(upper, horizon))
        for i in range(n):
            nd = cur[i]
            r_ = slb[i] < thr and not leaf[nd] and sub[i] >= margin
            ref[i] = r_
            if not r_:
                lower = min(lower, slb[i])
                if keep and slb[i] < margin:
                    c_node[nc] = nd
                    c_cen[nc, 0], c_cen[nc, 1], c_cen[nc, 2] = cen[i, 0], cen[i, 1], cen[i, 2]
                    c_lb[nc] = slb[i]
                    nc += 1
                    link_hit[link[nd]] = True
        # a link already in contact needs no finer spheres below the margin
        if keep:
            for i in range(n):
                if ref[i] and slb[i] < margin and link_hit[link[cur[i]]]:
                    lower = min(lower, slb[i])
                    ref[i] = False
        # certain: a configuration whose upper bound is below the margin touches; decide:
        # one whose lower bound is below it is colliding; either keeps the bounds it has
        stop = (certain and upper < margin) or (decide and lower < margin)
        m2 = 0
        for i in range(n):
            if not ref[i]:
                continue
            if stop:
                lower = min(lower, slb[i])
                continue
            nd = cur[i]
            for j in range(children.shape[1]):
                ch = children[nd, j]
                if ch >= 0:
                    nxt[m2] = ch
                    nplb[m2] = slb[i]
                    m2 += 1
        n = m2
        for i in range(n):
            cur[i] = nxt[i]
            plb[i] = nplb[i]
    return lower, upper, nc


@njit(cache=True, nogil=True)
def _many_core(
    R, p, cL, rad, over, link, children, leaf, roots, floor, F0, F1, has0, has1,
    margin, horizon, decide, lower, upper,
):  # fmt: skip
    """:func:`_descend_core` for every configuration of R (m, nl, 3, 3), p (m, nl, 3), without
    contacts; writes lower (m,), upper (m,)."""
    n = rad.shape[0]
    cur = np.empty(n, np.int64)
    nxt = np.empty(n, np.int64)
    plb = np.empty(n)
    nplb = np.empty(n)
    slb = np.empty(n)
    sub = np.empty(n)
    cen = np.empty((n, 3))
    ref = np.empty(n, np.bool_)
    link_hit = np.zeros(R.shape[1], np.bool_)
    c_node = np.empty(0, np.int64)
    c_cen = np.empty((0, 3))
    c_lb = np.empty(0)
    quick = decide and horizon <= 0.0
    for k in range(R.shape[0]):
        lower[k], upper[k], _ = _descend_core(
            R[k], p[k], cL, rad, over, link, children, leaf, roots, floor, F0, F1, has0,
            has1, margin, horizon, False, decide, False, quick, cur, plb, nxt, nplb, slb, sub,
            cen, ref, link_hit, c_node, c_cen, c_lb,
        )  # fmt: skip


def field_args(fld) -> tuple | None:
    """The kernels' view (lo_f, hi_f, geo) of a :class:`DistanceField` (cached on it), or
    None for anything else (a view such as the workpiece allowance's: the numpy path)."""
    from flexdrake.world.field import DistanceField

    if fld is None or type(fld) is not DistanceField:
        return None
    c = fld.__dict__.get("_kernel_args")
    if c is None or c[0] is not fld.lo or c[1] is not fld.hi:
        geo = np.concatenate(
            [
                np.asarray(fld.origin, float),
                [float(fld.h)],
                np.asarray(fld.dims, float),
                np.asarray(fld.env_lo, float),
                np.asarray(fld.env_hi, float),
                [1.0 if fld.has_hollow else 0.0],
            ]
        )
        lo_f = np.ascontiguousarray(fld.lo, np.float32).reshape(-1)
        hi_f = np.ascontiguousarray(fld.hi, np.float32).reshape(-1)
        c = (fld.lo, fld.hi, (lo_f, hi_f, geo))
        fld.__dict__["_kernel_args"] = c
    return c[2]


_NO_FIELD = (np.zeros(8, np.float32), np.zeros(8, np.float32), np.zeros(14))


class Kernels:
    """The compiled fast path of one world: its sphere tree's arrays, and the fields' views
    taken afresh at each call (unknown space may replace a world's fields).

    tree : :class:`SphereTree`; node_floor (n,) bool (the floor field's spheres); shape_pairs
    : the self screen's pairs of the tree's shapes ((a, b) shape indices; -1: no spheres, the
    pair is always left to Drake); closed : the pairs' :class:`.compiled_pairs.ClosedPairs`
    (their exact values in the screen; None: spheres alone)."""

    def __init__(self, tree, node_floor, shape_pairs, closed=None):
        self.T = (
            np.ascontiguousarray(tree.centre_L, float),
            np.ascontiguousarray(tree.radius, float),
            np.ascontiguousarray(tree.overshoot, float),
            np.ascontiguousarray(tree.link, np.int64),
            np.ascontiguousarray(tree.children, np.int64),
            np.ascontiguousarray(tree.leaf, np.bool_),
            np.ascontiguousarray(tree.roots, np.int64),
            np.ascontiguousarray(node_floor, np.bool_),
        )
        roots_of: dict[int, list[int]] = {}
        for r in tree.roots:
            roots_of.setdefault(int(tree.shape[r]), []).append(int(r))
        a, b, k = [], [], []
        for i, (la, lb) in enumerate(shape_pairs):
            for ra in roots_of.get(la, []):
                for rb in roots_of.get(lb, []):
                    a.append(ra)
                    b.append(rb)
                    k.append(i)
        self.n_pairs = len(shape_pairs)
        self.pairs = (np.array(a, np.int64), np.array(b, np.int64), np.array(k, np.int64))
        if closed is None:
            from flexdrake.world.compiled_pairs import ClosedPairs

            closed = ClosedPairs([], [(-1, -1)] * len(shape_pairs))
        self.C = closed.args
        #: pairs without spheres on both sides and no closed form: always asked
        self.unscreened = np.array(
            [
                i
                for i, (la, lb) in enumerate(shape_pairs)
                if (la not in roots_of or lb not in roots_of) and not closed.closed[i]
            ],
            np.int64,
        )
        self.n_nodes = len(tree.radius)
        self.S = _shape_spheres(tree, shape_pairs, roots_of, k)
        self._local = threading.local()
        #: sphere pairs a link pair may take in the self screen before Drake is asked
        self.budget = SELF_BUDGET

    def fields(self, field, floor_field):
        """(F0, F1, has0, has1) for the kernels, or None when a field is not plain (the
        last answer kept while the same fields hold the same node arrays)."""
        key = tuple(
            x for f in (field, floor_field) for x in (f, getattr(f, "lo", 0), getattr(f, "hi", 0))
        )
        last = self.__dict__.get("_last_fields")
        if last is not None and all(a is b for a, b in zip(last[0], key, strict=True)):
            return last[1]
        out = self._fields(field, floor_field)
        self._last_fields = (key, out)
        return out

    @staticmethod
    def _fields(field, floor_field):
        f0, f1 = field_args(field), field_args(floor_field)
        if (f0 is None and field is not None) or (f1 is None and floor_field is not None):
            return None
        return (
            _NO_FIELD if f0 is None else f0,
            _NO_FIELD if f1 is None else f1,
            f0 is not None,
            f1 is not None,
        )

    def descend_one(self, R, p, F, margin, horizon, keep=True):
        """One configuration (R (nl, 3, 3), p (nl, 3)): (lower, upper, contacts) as
        :meth:`FastPath._env` with ``keep_contacts`` (contacts: [(cfg (k,), node (k,), centre
        (k, 3), lower (k,))], empty without any)."""
        buf = self._buffers(R.shape[0])
        lower, upper, nc = _descend_core(
            np.ascontiguousarray(R, float),
            np.ascontiguousarray(p, float),
            *self.T,
            *F,
            margin,
            horizon,
            keep,
            False,
            False,
            False,
            *buf,
        )
        raw = []
        if nc:
            c_node, c_cen, c_lb = buf[-3:]
            raw.append(
                (np.zeros(nc, np.int64), c_node[:nc].copy(), c_cen[:nc].copy(), c_lb[:nc].copy())
            )
        return lower, upper, raw

    def _buffers(self, n_links: int) -> tuple:
        """This thread's work arrays for :func:`_descend_core` (a tree's size each: made once,
        not at every check)."""
        buf = getattr(self._local, "buf", None)
        if buf is None or buf[8].shape[0] != n_links:
            n = self.n_nodes
            buf = (
                np.empty(n, np.int64),
                np.empty(n),
                np.empty(n, np.int64),
                np.empty(n),
                np.empty(n),
                np.empty(n),
                np.empty((n, 3)),
                np.empty(n, np.bool_),
                np.zeros(n_links, np.bool_),
                np.empty(n, np.int64),
                np.empty((n, 3)),
                np.empty(n),
            )
            self._local.buf = buf
        return buf

    def descend_many(self, R, p, F, margin, horizon, decide=True):
        """(lower (m,), upper (m,)) of every configuration of R (m, nl, 3, 3), p (m, nl, 3),
        as :meth:`FastPath._env` with ``decide`` (refined only as far as the verdict needs at
        horizon 0: each sphere's nearest-node bounds first, as there; the same verdicts)."""
        m = len(R)
        lower = np.empty(m)
        upper = np.empty(m)
        _many_core(
            np.ascontiguousarray(R, float),
            np.ascontiguousarray(p, float),
            *self.T,
            *F,
            margin,
            horizon,
            decide,
            lower,
            upper,
        )
        return lower, upper

    def self_one(self, R, p, margin, horizon, budget=None) -> tuple[np.ndarray, float, float]:
        """(lower (n_pairs,), thr, upper) of :func:`_self_core` at R (nl, 3, 3), p (nl, 3);
        the link pairs without spheres get -inf. budget: None for :data:`SELF_BUDGET`."""
        t = self.T
        b = self.budget if budget is None else int(budget)
        lo, thr, up = _self_core(
            np.ascontiguousarray(R, float),
            np.ascontiguousarray(p, float),
            t[0], t[1], t[2], t[3], t[4], t[5],
            *self.pairs, self.n_pairs, float(margin), float(horizon), b, self.S, self.C,
        )  # fmt: skip
        lo[self.unscreened] = -np.inf
        return lo, float(thr), float(up)

    def self_split(self, lo, closed, margin):
        """(ask, d_closed, rest) of :func:`.compiled_self.self_split`."""
        return self_split(lo, closed, float(margin))

    def self_many(self, R, p, margin, horizon, budget=None):
        """(lower (m, n_pairs), thr (m,), upper (m,)) of :func:`_self_core` for each
        configuration."""
        m = len(R)
        lower = np.empty((m, self.n_pairs))
        thr = np.empty(m)
        upper = np.empty(m)
        t = self.T
        b = self.budget if budget is None else int(budget)
        _self_many(
            np.ascontiguousarray(R, float),
            np.ascontiguousarray(p, float),
            t[0], t[1], t[2], t[3], t[4], t[5],
            *self.pairs, self.n_pairs, float(margin), float(horizon), b, self.S, self.C, lower,
            thr, upper,
        )  # fmt: skip
        lower[:, self.unscreened] = -np.inf
        return lower, thr, upper


def warm_up(world) -> None:
    """Run every kernel once on ``world`` (a :class:`World`) at a posture within the joint
    limits: numba compiles them on first use (or loads them from its cache)."""
    q = np.clip(np.zeros(world.nq), world.robot.q_lower, world.robot.q_upper)
    R, p = world.fk.many(q[None])
    world.fk.one(q)
    world._env_one(R, p)
    world._env_many(R, p, 0.0)
    world._kernels.self_one(R[0], p[0], world.margin_m, world.margin_m)
    world._kernels.self_many(R, p, world.margin_m, world.margin_m)
