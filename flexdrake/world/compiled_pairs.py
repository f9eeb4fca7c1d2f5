"""Closed-form signed distances and witness points of the robot's capsule-capsule and
box-capsule pairs.

A capsule is a segment swept by a ball of radius r, so its signed distance to a convex shape
C is the segment's signed distance to C less r, exactly (the Minkowski difference of C and the
segment is convex, and a point at signed distance s from a convex set lies at s - r from that
set grown by r). Hence:

* capsule-capsule: the two segments' distance less both radii (Ericson's closest points of
  two segments; 0 where they cross);
* box-capsule: where the segment misses the box, its distance to the box, a convex,
  piecewise-quadratic function of the segment's parameter, minimised on each piece between
  the points where the segment crosses a face's plane; where it meets the box, minus the
  depth of the origin in the zonotope box - segment, which is its smallest support value
  over its facet normals (the box's three axes and each axis crossed with the segment), and
  less r.

These are exact up to rounding. Drake answers the same pairs through FCL's GJK (libccd),
which stops early: its positive distances for these shapes run up to a few millimetres
above the truth (measured against a brute-force minimum over 20,000 points per segment:
0.0432 m for a true 0.0400 m), so a pair a few millimetres inside the margin could read as
clear. Drake stays the answer for every other pair (cylinders, boxes against boxes).

:class:`ClosedPairs` holds the rows made from the robot's shapes; its ``distances``
evaluates the rows asked at one configuration's link poses in one compiled call, and its
``witness`` gives one row's witness points and normal in Drake's convention.
"""

from __future__ import annotations

import numpy as np
from numba import njit

KIND_NONE, KIND_CAPSULES, KIND_BOX_CAPSULE = 0, 1, 2


class ClosedPairs:
    """The closed-form rows of the geometry pairs ``shape_pairs`` [(shape a, shape b)] of
    ``shapes`` (:class:`flexdrake.world.shapes.RobotShape`; index -1: no shape), in the
    pairs' order (a: Drake's A, b: its B).

    Arrays over the pairs: ``kind`` (n,) int (0: not closed form, Drake answers; 1:
    capsule-capsule; 2: box-capsule, side 0 the box), ``swapped`` (n,) bool (side 0 is the
    pair's b), ``link`` (n, 2) int, ``R_LS`` (n, 2, 3, 3), ``p_LS`` (n, 2, 3), ``dims``
    (n, 2, 3) (capsule: radius, length; box: sx, sy, sz; metres)."""

    def __init__(self, shapes, shape_pairs):
        n = len(shape_pairs)
        self.kind = np.zeros(n, np.int64)
        self.swapped = np.zeros(n, bool)
        self.link = np.zeros((n, 2), np.int64)
        self.R_LS = np.tile(np.eye(3), (n, 2, 1, 1))
        self.p_LS = np.zeros((n, 2, 3))
        self.dims = np.zeros((n, 2, 3))
        for k, (a, b) in enumerate(shape_pairs):
            if a < 0 or b < 0:
                continue
            sa, sb = shapes[a], shapes[b]
            kinds = (sa.kind, sb.kind)
            if kinds == ("capsule", "capsule"):
                self.kind[k] = KIND_CAPSULES
            elif kinds == ("box", "capsule"):
                self.kind[k] = KIND_BOX_CAPSULE
            elif kinds == ("capsule", "box"):
                self.kind[k] = KIND_BOX_CAPSULE
                self.swapped[k] = True
                sa, sb = sb, sa
            else:
                continue
            for j, s in enumerate((sa, sb)):
                self.link[k, j] = s.link
                self.R_LS[k, j] = s.R_LS
                self.p_LS[k, j] = s.p_LS
                self.dims[k, j, : len(s.dims)] = s.dims
        #: (n,) bool: the rows with a closed form
        self.closed = self.kind != KIND_NONE
        #: the arrays as the kernels take them
        self.args = (self.kind, self.link, self.R_LS, self.p_LS, self.dims)

    def distances(self, rows, R: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Signed distances (len(rows),) of ``rows`` at link poses R (n_links, 3, 3), p
        (n_links, 3), metres; nan where a row is not closed form (ask Drake)."""
        return _distances(np.asarray(rows, np.int64), *self.args, R, p)

    def witness(self, row: int, R: np.ndarray, p: np.ndarray):
        """(d, p_WCa (3,), p_WCb (3,), nhat_BA_W (3,)) of one closed-form row, in Drake's
        convention for its pair (A, B): Ca and Cb the witness points on A and B (the deepest
        points where they overlap), p_WCa - p_WCb = d nhat_BA_W, nhat_BA_W the unit
        direction in which A moves to increase the distance."""
        out = np.empty(10)
        _pair(int(row), *self.args, R, p, out)
        c0, c1, n10 = out[1:4].copy(), out[4:7].copy(), out[7:10].copy()
        if self.swapped[row]:
            return float(out[0]), c1, c0, -n10
        return float(out[0]), c0, c1, n10


# -- kernels (3-vectors in plain loops: no small-array allocations) ----------------------


@njit(cache=True)
def _distances(rows, kind, link, R_LS, p_LS, dims, R, p):
    out = np.empty(len(rows))
    buf = np.empty(10)
    for i in range(len(rows)):
        k = rows[i]
        if kind[k] == KIND_NONE:
            out[i] = np.nan
        else:
            _pair(k, kind, link, R_LS, p_LS, dims, R, p, buf)
            out[i] = buf[0]
    return out


@njit(cache=True)
def _pose(R, p, link, R_LS, p_LS, k, j, Rw, pw):
    """The world pose (Rw, pw) of side j of row k."""
    L = link[k, j]
    for r in range(3):
        for c in range(3):
            Rw[r, c] = R[L, r, 0] * R_LS[k, j, 0, c] + R[L, r, 1] * R_LS[k, j, 1, c]
            Rw[r, c] += R[L, r, 2] * R_LS[k, j, 2, c]
        pw[r] = R[L, r, 0] * p_LS[k, j, 0] + R[L, r, 1] * p_LS[k, j, 1]
        pw[r] += R[L, r, 2] * p_LS[k, j, 2] + p[L, r]


@njit(cache=True)
def _axis_ends(Rw, pw, half):
    """The ends (3,), (3,) of a capsule's axis: its frame's z through pw, +- half."""
    e0 = np.empty(3)
    e1 = np.empty(3)
    for r in range(3):
        e0[r] = pw[r] - half * Rw[r, 2]
        e1[r] = pw[r] + half * Rw[r, 2]
    return e0, e1


@njit(cache=True)
def _pair(k, kind, link, R_LS, p_LS, dims, R, p, out):
    """Row k's signed distance and witness points into out (10,): d, c0 (3,), c1 (3,), n10
    (3,) (world; c0 on side 0, c1 on side 1, c0 - c1 = d n10)."""
    Ra = np.empty((3, 3))
    pa = np.empty(3)
    Rb = np.empty((3, 3))
    pb = np.empty(3)
    _pose(R, p, link, R_LS, p_LS, k, 0, Ra, pa)
    _pose(R, p, link, R_LS, p_LS, k, 1, Rb, pb)
    rb = dims[k, 1, 0]
    b0, b1 = _axis_ends(Rb, pb, 0.5 * dims[k, 1, 1])
    if kind[k] == KIND_CAPSULES:
        ra = dims[k, 0, 0]
        a0, a1 = _axis_ends(Ra, pa, 0.5 * dims[k, 0, 1])
        _capsules(a0, a1, ra, b0, b1, rb, Ra[:, 2], Rb[:, 2], out)
        return
    # the box's frame: the segment's ends there
    s0 = np.empty(3)
    s1 = np.empty(3)
    for c in range(3):
        s0[c] = Ra[0, c] * (b0[0] - pa[0]) + Ra[1, c] * (b0[1] - pa[1]) + Ra[2, c] * (b0[2] - pa[2])
        s1[c] = Ra[0, c] * (b1[0] - pa[0]) + Ra[1, c] * (b1[1] - pa[1]) + Ra[2, c] * (b1[2] - pa[2])
    h = np.empty(3)
    for c in range(3):
        h[c] = 0.5 * dims[k, 0, c]
    loc = np.empty(10)
    box_capsule(h, s0, s1, rb, loc)
    out[0] = loc[0]
    for r in range(3):  # back to world: points by the pose, the normal by the rotation
        for j in (1, 4, 7):
            v = Ra[r, 0] * loc[j] + Ra[r, 1] * loc[j + 1] + Ra[r, 2] * loc[j + 2]
            out[j + r] = v + pa[r] if j < 7 else v


@njit(cache=True)
def _closest_on_segments(p1, q1, p2, q2):
    """Parameters (s, t) of the closest points p1 + s (q1 - p1), p2 + t (q2 - p2) of two
    segments (Ericson, Real-Time Collision Detection 5.1.9, with the degenerate cases)."""
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = d1 @ d1
    e = d2 @ d2
    f = d2 @ r
    eps = 1e-30
    if a <= eps and e <= eps:
        return 0.0, 0.0
    if a <= eps:
        return 0.0, min(max(f / e, 0.0), 1.0)
    c = d1 @ r
    if e <= eps:
        return min(max(-c / a, 0.0), 1.0), 0.0
    b = d1 @ d2
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 0.0 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t = 0.0
        s = min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t = 1.0
        s = min(max((b - c) / a, 0.0), 1.0)
    return s, t


@njit(cache=True)
def segment_distance(p1, q1, p2, q2) -> float:
    """Distance between the segments p1-q1 and p2-q2 (3,), metres."""
    s, t = _closest_on_segments(p1, q1, p2, q2)
    w = (p1 + s * (q1 - p1)) - (p2 + t * (q2 - p2))
    return np.sqrt(w @ w)


@njit(cache=True)
def _unit_normal_to(u, v, out):
    """A unit vector normal to u and v (3,) (to u alone where they are parallel)."""
    out[0] = u[1] * v[2] - u[2] * v[1]
    out[1] = u[2] * v[0] - u[0] * v[2]
    out[2] = u[0] * v[1] - u[1] * v[0]
    n = np.sqrt(out @ out)
    if n <= 1e-12:
        j = np.argmin(np.abs(u))
        e = np.zeros(3)
        e[j] = 1.0
        out[0] = u[1] * e[2] - u[2] * e[1]
        out[1] = u[2] * e[0] - u[0] * e[2]
        out[2] = u[0] * e[1] - u[1] * e[0]
        n = np.sqrt(out @ out)
    out /= n


@njit(cache=True)
def _capsules(a0, a1, ra, b0, b1, rb, za, zb, out):
    s, t = _closest_on_segments(a0, a1, b0, b1)
    qa = a0 + s * (a1 - a0)
    qb = b0 + t * (b1 - b0)
    w = qa - qb
    dist = np.sqrt(w @ w)
    n = np.empty(3)
    if dist > 1e-12:
        n[:] = w / dist
    else:  # the axes cross: apart along their common normal
        _unit_normal_to(za, zb, n)
    out[0] = dist - ra - rb
    out[1:4] = qa - ra * n
    out[4:7] = qb + rb * n
    out[7:10] = n


@njit(cache=True)
def _box_distance(h, x) -> float:
    acc = 0.0
    for j in range(3):
        g = abs(x[j]) - h[j]
        if g > 0.0:
            acc += g * g
    return np.sqrt(acc)


@njit(cache=True)
def _nearest_t(h, a, u, t_lo, t_hi) -> float:
    """The t in [t_lo, t_hi] whose point a + t u is nearest the box of half extents h: the
    distance squared is convex and quadratic between the face planes' crossings."""
    ts = np.empty(8)
    m = 0
    ts[m] = t_lo
    m += 1
    ts[m] = t_hi
    m += 1
    for j in range(3):
        if u[j] != 0.0:
            for sgn in (-1.0, 1.0):
                t = (sgn * h[j] - a[j]) / u[j]
                if t_lo < t < t_hi:
                    ts[m] = t
                    m += 1
    ts = np.sort(ts[:m])
    x = np.empty(3)
    best, best_t = np.inf, t_lo
    for i in range(2 * m - 1):
        if i % 2 == 0:
            t = ts[i // 2]
        else:  # the minimum of the quadratic piece between two crossings
            lo, hi = ts[i // 2], ts[i // 2 + 1]
            mid = 0.5 * (lo + hi)
            qa = 0.0
            qb = 0.0
            for j in range(3):
                xj = a[j] + mid * u[j]
                if xj > h[j]:
                    qa += u[j] * u[j]
                    qb += u[j] * (a[j] - h[j])
                elif xj < -h[j]:
                    qa += u[j] * u[j]
                    qb += u[j] * (a[j] + h[j])
            if qa <= 0.0:
                continue
            t = min(max(-qb / qa, lo), hi)
        for j in range(3):
            x[j] = a[j] + t * u[j]
        d = _box_distance(h, x)
        if d < best:
            best, best_t = d, t
    return best_t


@njit(cache=True)
def box_capsule(h, a, b, r, out):
    """The box of half extents h (3,) centred on its frame against the capsule of radius r
    about the segment a-b (3,) in that frame: into out (10,) the signed distance (m), the
    witness points on the box and on the capsule, and the unit direction in which the box
    moves to increase the distance (all in the box's frame)."""
    u = b - a
    t_in, t_out = 0.0, 1.0  # slabs: does the segment meet the closed box?
    for j in range(3):
        if u[j] == 0.0:
            if abs(a[j]) > h[j]:
                t_in, t_out = 1.0, 0.0
        else:
            t0 = (-h[j] - a[j]) / u[j]
            t1 = (h[j] - a[j]) / u[j]
            if t0 > t1:
                t0, t1 = t1, t0
            t_in = max(t_in, t0)
            t_out = min(t_out, t1)
    x = np.empty(3)
    n = np.empty(3)
    if t_in > t_out:  # apart
        t = _nearest_t(h, a, u, 0.0, 1.0)
        s = a + t * u
        for j in range(3):
            x[j] = min(max(s[j], -h[j]), h[j])
        w = s - x
        dist = np.sqrt(w @ w)
        if dist > 0.0:
            n[:] = w / dist
        else:  # touching to rounding: the nearest face's normal
            j = np.argmax(np.abs(s) - h)
            n[:] = 0.0
            n[j] = 1.0 if s[j] >= 0.0 else -1.0
        out[0] = dist - r
        out[1:4] = x
        out[4:7] = s - r * n
        out[7:10] = -n
        return
    # they meet: the origin's depth in {x - s : x in the box, s on the segment}, the smallest
    # support value over the zonotope's facet normals; n from the box to the capsule
    depth = np.inf
    c = np.empty(3)
    uu = np.sqrt(u @ u)
    for k in range(6):
        c[:] = 0.0
        if k < 3:
            c[k] = 1.0
        else:
            e = np.zeros(3)
            e[k - 3] = 1.0
            c[0] = e[1] * u[2] - e[2] * u[1]
            c[1] = e[2] * u[0] - e[0] * u[2]
            c[2] = e[0] * u[1] - e[1] * u[0]
            norm = np.sqrt(c @ c)
            if norm <= 1e-12 * uu:
                continue
            c /= norm
        support = h[0] * abs(c[0]) + h[1] * abs(c[1]) + h[2] * abs(c[2])
        sa = a @ c
        sb = b @ c
        if support - min(sa, sb) < depth:
            depth = support - min(sa, sb)
            n[:] = c
        if support + max(sa, sb) < depth:
            depth = support + max(sa, sb)
            n[:] = -c
    depth = max(depth, 0.0)
    # the capsule's deepest segment point: the lower end along n, or (the segment lying
    # across n) the point whose shift by the depth lands nearest the box's face
    un = u @ n
    if un > 1e-12 * uu:
        t = 0.0
    elif un < -1e-12 * uu:
        t = 1.0
    else:
        t = _nearest_t(h, a + depth * n, u, 0.0, 1.0)
    s = a + t * u
    for j in range(3):
        x[j] = min(max(s[j] + depth * n[j], -h[j]), h[j])
    out[0] = -depth - r
    out[1:4] = x
    out[4:7] = s - r * n
    out[7:10] = -n
