"""The compiled (numba) rows of :func:`flexdrake.environment.triangulate.fans`.

One loop per centre replaces the numpy chunk of the fans (the candidates' gathers and
projection, the angle sort, the visible-neighbour ring by rounds of reflex-vertex removal over
the whole chunk, the pairs of consecutive neighbours and the two-pass certainty test), which
paid some 60 array calls and (c, m) temporaries per chunk and a dozen more per round of the
ring: 2.5 thread-seconds per 10^6-point room (1001, PLY), 0.6 compiled.

The arithmetic is the numpy chunk's, operation for operation in float32 (the same sums in
the same order), so the fans are the same. The angle sort is an insertion sort by a
pseudo-angle (one division: numpy's float32 ``atan2`` took 40 ns a candidate, half the
kernel); ``atan2f`` is computed only for neighbours in that order within ``CLOSE`` of each
other, and where it is not strictly increasing there (equal angles, whose order numpy's
unstable ``argsort`` leaves open; a handful of rows per room) the row is flagged and done
again with numpy's angles and order (``order`` given). ``tests/test_triangulate_fans.py``
keeps the numpy chunk and compares.

Point data is gathered from one (n, 8) float32 row per point (:func:`point_rows`), a cache
line, rather than from seven arrays. numba compiles on first use (``cache=True``: once per
machine, some 7 s for this module, then loaded from ``__pycache__``); ``nogil`` lets the
chunks run side by side in :func:`flexdrake.environment.triangulate.parallel_map` threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_INF = np.float32(np.inf)
#: The certainty margin ``2 R (1 + 1e-3) + 1e-7`` in float32, as numpy rounds the
#: Python floats of ``2.0 * r_max * (1.0 + 1e-3) + 1e-7`` against a float32 array.
_MARGIN = np.float32(1.0 + 1e-3)
_TINY = np.float32(1e-7)
#: Neighbours in the sorted ring closer in angle than this (radians, as a sine) are checked
#: against numpy's float32 ``atan2`` (whose error, a few 1e-7, is far below it).
CLOSE = 1e-4


def point_rows(points, normals, valid, origin) -> np.ndarray:
    """(n, 8) float32 rows: the point relative to ``origin`` (metres, rounded to float32
    after the float64 difference), its unit normal, 1.0 when ``valid`` else 0.0, and 0."""
    rows = np.zeros((len(points), 8), dtype=np.float32)
    for a in range(3):
        rows[:, a] = points[:, a] - origin[a]
        rows[:, 3 + a] = normals[:, a]
    rows[:, 6] = valid
    return rows


@njit(cache=True, nogil=True)
def _pseudo_angle(x, y):
    """A float64 in (-2, 2] increasing with ``atan2(y, x)`` in (-pi, pi] (the diamond angle,
    one division where ``atan2f`` took 40 ns; its rounding, ~1e-16, is far below the
    :data:`CLOSE` of the check against ``atan2f``)."""
    if y >= 0:
        return 1.0 - x / (abs(x) + y)
    return x / (abs(x) - y) - 1.0


@njit(cache=True, nogil=True)
def _project(p, r, idx, dist, pts, u, v, rad, cos_s, m, sx, sy, sa, rel):
    """Candidates 0 .. m-1 of centre ``p`` (row ``r`` of ``u``, ``v``) in its tangent plane:
    ``sx``, ``sy`` (m,) float32 metres, ``rel`` (m, 3) float32 (the candidate minus the
    centre, metres), ``sa`` (m,) float64 the :func:`_pseudo_angle` of a usable candidate
    (valid, 0 < d <= rad, normals within ``cos_s``, off the centre), else +inf."""
    p0, p1, p2 = pts[p, 0], pts[p, 1], pts[p, 2]
    n0, n1, n2 = pts[p, 3], pts[p, 4], pts[p, 5]
    u0, u1, u2 = u[r, 0], u[r, 1], u[r, 2]
    v0, v1, v2 = v[r, 0], v[r, 1], v[r, 2]
    for j in range(m):
        q = idx[p, j]
        d = dist[p, j]
        r0, r1, r2 = pts[q, 0] - p0, pts[q, 1] - p1, pts[q, 2] - p2
        rel[j, 0], rel[j, 1], rel[j, 2] = r0, r1, r2
        xj = _F0 + r0 * u0
        xj = xj + r1 * u1
        xj = xj + r2 * u2
        yj = _F0 + r0 * v0
        yj = yj + r1 * v1
        yj = yj + r2 * v2
        sx[j], sy[j] = xj, yj
        agree = _F0 + pts[q, 3] * n0
        agree = agree + pts[q, 4] * n1
        agree = agree + pts[q, 5] * n2
        ok = pts[q, 6] != 0 and d <= rad and d > 0 and math.isfinite(d) and agree >= cos_s
        if ok and xj * xj + yj * yj > 0:
            sa[j] = _pseudo_angle(np.float64(xj), np.float64(yj))
        else:
            sa[j] = np.inf


@njit(cache=True, nogil=True)
def angles(ci, idx, dist, pts, u, v, radius, cos_s, m):
    """(c, m) float32: for each centre ``ci[r]`` the angles of the numpy chunk, ``atan2(y,
    x)`` in float32 of a usable candidate of :func:`_project`, else +inf."""
    c = ci.shape[0]
    ang = np.empty((c, m), dtype=np.float32)
    sx = np.empty(m, dtype=np.float32)
    sy = np.empty(m, dtype=np.float32)
    sa = np.empty(m, dtype=np.float64)
    rel = np.empty((m, 3), dtype=np.float32)
    for r in range(c):
        _project(ci[r], r, idx, dist, pts, u, v, radius[r], cos_s, m, sx, sy, sa, rel)
        for j in range(m):
            ang[r, j] = math.atan2(sy[j], sx[j]) if sa[j] != np.inf else _INF
    return ang


@njit(cache=True, nogil=True)
def hull_row(ix, iy, alive, hx, hy, hp, reflex):
    """The visible ring of one row (see :func:`hull_rows`): its columns in ``hp[:count]``
    (``hx``, ``hy`` (m,) float32 and ``reflex`` (m,) bool scratch); returns ``count``."""
    m = ix.shape[0]
    k = 0
    for j in range(m):
        if alive[j]:
            hx[k], hy[k], hp[k] = ix[j], iy[j], j
            k += 1
    for _ in range(m):
        if k < 3:
            break
        hit = False
        for j in range(k):
            a = k - 1 if j == 0 else j - 1
            b = 0 if j == k - 1 else j + 1
            ax, ay, bx, by = hx[a], hy[a], hx[b], hy[b]
            span = ax * by - ay * bx
            ex, ey = bx - ax, by - ay
            side_v = ex * (hy[j] - ay) - ey * (hx[j] - ax)
            side_o = ex * (-ay) - ey * (-ax)
            reflex[j] = span > 0 and side_v * side_o >= 0
            hit |= reflex[j]
        if not hit:
            break
        w = 0
        for j in range(k):
            if not reflex[j]:
                hx[w], hy[w], hp[w] = hx[j], hy[j], hp[j]
                w += 1
        k = w
    return k


@njit(cache=True, nogil=True)
def hull_rows(ix, iy, alive):
    """The candidates of the inverted, angle-sorted rings ``ix``, ``iy`` (c, m) float32 (where
    ``alive``) that are vertices of their hull (with the centre when a ring has a gap >= pi):
    (pos (c, m) int16, the columns of the hull vertices in ring order, the first ``count`` of
    each row valid, the rest 0; count (c,) int64). A vertex in the triangle (centre, previous,
    next) is reflex, never a hull vertex; all reflex vertices of a round go together, for at
    most m rounds (the rounds of the numpy ring, row by row)."""
    c, m = ix.shape
    pos = np.zeros((c, m), dtype=np.int16)
    count = np.zeros(c, dtype=np.int64)
    hx = np.empty(m, dtype=np.float32)
    hy = np.empty(m, dtype=np.float32)
    hp = np.empty(m, dtype=np.int64)
    reflex = np.empty(m, dtype=np.bool_)
    for r in range(c):
        k = hull_row(ix[r], iy[r], alive[r], hx, hy, hp, reflex)
        count[r] = k
        for j in range(k):
            pos[r, j] = hp[j]
    return pos, count


@njit(cache=True, nogil=True)
def _tied(so, px, py, pa, m):
    """Whether numpy's sort of the float32 ``atan2`` of the usable candidates (``pa`` < inf)
    might differ from the order ``so``: two neighbours in it within :data:`CLOSE` of each
    other in angle whose ``atan2f`` are not strictly increasing (equal: a tie, whose order
    numpy leaves open). Farther neighbours are in the order of their ``atan2f``."""
    for j in range(1, m):
        a, b = so[j - 1], so[j]
        if pa[b] == np.inf:
            break
        xa, ya, xb, yb = np.float64(px[a]), np.float64(py[a]), np.float64(px[b]), np.float64(py[b])
        cross = xa * yb - ya * xb
        dot = xa * xb + ya * yb
        if dot > 0 and cross * cross <= CLOSE * CLOSE * (xa * xa + ya * ya) * (xb * xb + yb * yb):
            if not math.atan2(py[a], px[a]) < math.atan2(py[b], px[b]):
                return True
    return False


@njit(cache=True, nogil=True)
def fan_rows(ci, idx, dist, pts, u, v, radius, cos_s, m, m_full, check, order):
    """The fan triangles of each centre ``ci[r]`` from its first ``m`` candidates.

    ``idx``, ``dist`` (n, >= m_full) neighbours sorted by distance (metres, float32); ``pts``
    (n, 8) :func:`point_rows`; ``u``, ``v`` (c, 3) float32 tangent frames; ``radius`` (c,)
    float32 metres; ``cos_s`` the normal-agreement cosine; ``order`` (c, m) the angle sort of
    each row, or (0, m) to sort here.

    Returns (tri (t, 3) int64: (centre, a, b) for consecutive visible neighbours a, b turning
    counter-clockwise by less than pi, with |ab| within the radius, row by row; per_row (c,)
    int64, the number of triangles of each row; certain (c,) bool; tied
    (c,) bool, rows sorted here with two usable candidates at the same angle: no triangles,
    to be done again with numpy's order). With ``check``, a row is certain when its ring is
    closed and every candidate in columns m .. ``m_full`` within the radius lies beyond twice
    the largest circumradius of its fan triangles (times 1 + 1e-3, plus 1e-7 m); only the
    triangles of certain rows are returned. Without, every row is certain."""
    c = ci.shape[0]
    given = order.shape[0] == c and c > 0
    tri = np.empty((c * m, 3), dtype=np.int64)
    certain = np.ones(c, dtype=np.bool_)
    tied = np.zeros(c, dtype=np.bool_)
    per_row = np.zeros(c, dtype=np.int64)
    px = np.empty(m, dtype=np.float32)
    py = np.empty(m, dtype=np.float32)
    pa = np.empty(m, dtype=np.float64)
    rel = np.empty((m, 3), dtype=np.float32)
    so = np.empty(m, dtype=np.int64)
    sk = np.empty(m, dtype=np.float64)
    sx = np.empty(m, dtype=np.float32)
    sy = np.empty(m, dtype=np.float32)
    ix = np.empty(m, dtype=np.float32)
    iy = np.empty(m, dtype=np.float32)
    alive = np.empty(m, dtype=np.bool_)
    hx = np.empty(m, dtype=np.float32)
    hy = np.empty(m, dtype=np.float32)
    hp = np.empty(m, dtype=np.int64)
    reflex = np.empty(m, dtype=np.bool_)
    t = 0
    for r in range(c):
        p = ci[r]
        rad = radius[r]
        _project(p, r, idx, dist, pts, u, v, rad, cos_s, m, px, py, pa, rel)
        if given:
            for j in range(m):
                so[j] = order[r, j]
        else:
            # Insertion sort by angle (stable; +inf, the unusable ones, last).
            for j in range(m):
                a = pa[j]
                i = j
                while i > 0 and sk[i - 1] > a:
                    sk[i] = sk[i - 1]
                    so[i] = so[i - 1]
                    i -= 1
                sk[i] = a
                so[i] = j
            if _tied(so, px, py, pa, m):
                tied[r] = True
                certain[r] = False
                continue
        for j in range(m):
            o = so[j]
            xj, yj = px[o], py[o]
            sx[j], sy[j] = xj, yj
            alive[j] = pa[o] != _INF
            r2 = xj * xj + yj * yj if alive[j] else _F1
            ix[j], iy[j] = xj / r2, yj / r2
        count = hull_row(ix, iy, alive, hx, hy, hp, reflex)
        t_row = t
        n_pair = 0
        r_max = _F0
        for j in range(count if count >= 2 else 0):
            ka = hp[j]
            kb = hp[0] if j == count - 1 else hp[j + 1]
            ax, ay, bx, by = sx[ka], sy[ka], sx[kb], sy[kb]
            cross = ax * by - ay * bx
            if not cross > 0:
                continue
            n_pair += 1
            ca, cb = so[ka], so[kb]
            # sum((rel[b] - rel[a]) ** 2), as numpy sums it.
            e0 = rel[cb, 0] - rel[ca, 0]
            e1 = rel[cb, 1] - rel[ca, 1]
            e2 = rel[cb, 2] - rel[ca, 2]
            l12 = _F0 + e0 * e0
            l12 = l12 + e1 * e1
            l12 = l12 + e2 * e2
            if l12 <= rad * rad and l12 > 0:
                tri[t, 0], tri[t, 1], tri[t, 2] = p, idx[p, ca], idx[p, cb]
                t += 1
            if check:
                la = math.sqrt(ax * ax + ay * ay)
                lb = math.sqrt(bx * bx + by * by)
                dx, dy = bx - ax, by - ay
                lab = math.sqrt(dx * dx + dy * dy)
                circ = la * lb * lab / (_F2 * abs(cross))
                if not math.isfinite(circ):
                    circ = _INF
                r_max = max(r_max, circ)
        if not check:
            per_row[r] = t - t_row
            continue
        ok = count >= 3 and n_pair == count
        if ok:
            p0, p1, p2 = pts[p, 0], pts[p, 1], pts[p, 2]
            u0, u1, u2 = u[r, 0], u[r, 1], u[r, 2]
            v0, v1, v2 = v[r, 0], v[r, 1], v[r, 2]
            r_rest = _INF
            for j in range(m, m_full):
                if not dist[p, j] <= rad:
                    continue
                q = idx[p, j]
                q0, q1, q2 = pts[q, 0] - p0, pts[q, 1] - p1, pts[q, 2] - p2
                xr = _F0 + q0 * u0
                xr = xr + q1 * u1
                xr = xr + q2 * u2
                yr = _F0 + q0 * v0
                yr = yr + q1 * v1
                yr = yr + q2 * v2
                r_rest = min(r_rest, math.sqrt(xr * xr + yr * yr))
            ok = r_rest > _F2 * r_max * _MARGIN + _TINY
        if not ok:
            certain[r] = False
            t = t_row
        per_row[r] = t - t_row
    return tri[:t], per_row, certain, tied


@njit(cache=True, nogil=True)
def _max_nan(a, b):
    """``np.maximum`` of two floats (NaN when either is)."""
    if a != a or b != b:
        return np.nan
    return a if a >= b else b


@njit(cache=True, nogil=True)
def _min_nan(a, b):
    """``np.minimum`` of two floats (NaN when either is)."""
    if a != a or b != b:
        return np.nan
    return a if a <= b else b


@njit(cache=True, nogil=True, inline="always")
def _diff(points, i, j):
    """``points[i] - points[j]`` of an (n, 3) array as three floats."""
    return (
        points[i, 0] - points[j, 0],
        points[i, 1] - points[j, 1],
        points[i, 2] - points[j, 2],
    )


@njit(cache=True, nogil=True, error_model="numpy")
def face_shape(points, faces, cos_min, cos_max):
    """The smallest angle (f,) float64 radians of each face (f, 3) of ``points`` (n, 3)
    float64 metres, and whether all its angles lie within the bounds (f,) bool (cosines
    within [``cos_max``, ``cos_min``]): ``triangulate.shape`` without culprits, float64 as
    numpy computes it (NaN and out of bounds for a face with an edge of length 0)."""
    f = faces.shape[0]
    quality = np.empty(f, dtype=np.float64)
    inb = np.empty(f, dtype=np.bool_)
    for i in range(f):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        e01x, e01y, e01z = _diff(points, b, a)
        e12x, e12y, e12z = _diff(points, c, b)
        e20x, e20y, e20z = _diff(points, a, c)
        l01 = math.sqrt(e01x * e01x + e01y * e01y + e01z * e01z)
        l12 = math.sqrt(e12x * e12x + e12y * e12y + e12z * e12z)
        l20 = math.sqrt(e20x * e20x + e20y * e20y + e20z * e20z)
        d0 = e20x * e01x + e20y * e01y + e20z * e01z
        d1 = e01x * e12x + e01y * e12y + e01z * e12z
        d2 = e12x * e20x + e12y * e20y + e12z * e20z
        c0 = -d0 / (l20 * l01)
        c1 = -d1 / (l01 * l12)
        c2 = -d2 / (l12 * l20)
        cmax = _max_nan(_max_nan(c0, c1), c2)
        cmin = _min_nan(_min_nan(c0, c1), c2)
        inb[i] = cmax <= cos_min and cmin >= cos_max
        quality[i] = math.acos(min(max(cmax, -1.0), 1.0)) if cmax == cmax else np.nan
    return quality, inb


@njit(cache=True, nogil=True)
def orient_faces(points, normals, faces):
    """Faces (f, 3) int64 turned in place (vertices 1 and 2 swapped) where their geometric
    normal opposes the sum of their vertices' ``normals`` (``triangulate.orient``, float64
    as numpy computes it)."""
    for i in range(faces.shape[0]):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        ux, uy, uz = _diff(points, b, a)
        vx, vy, vz = _diff(points, c, a)
        f0 = uy * vz - uz * vy
        f1 = uz * vx - ux * vz
        f2 = ux * vy - uy * vx
        # numpy's sum starts from 0 (a -0 becomes +0): no change to the sign test below.
        n0 = normals[a, 0] + normals[b, 0] + normals[c, 0]
        n1 = normals[a, 1] + normals[b, 1] + normals[c, 1]
        n2 = normals[a, 2] + normals[b, 2] + normals[c, 2]
        if f0 * n0 + f1 * n1 + f2 * n2 < 0:
            faces[i, 1], faces[i, 2] = c, b
    return faces
