"""Exact intersection of the room's triangles with the robot's convex primitives.

A surface sample of a primitive measures the distance from the primitive's *surface* to the
room; when a triangle cuts through the primitive that distance is about zero however deep the
cut goes, and an open surface (a scan) has no inside to sign it with. These tests decide from
the triangles themselves whether a primitive meets the surface, and how deep the surface
reaches into it:

``triangle_depth(kind, dims, T)`` for triangles T (n, 3, 3) in the primitive's frame returns
(hit (n,) bool, depth (n,) m): ``hit`` is True exactly when the closed triangle meets the
closed primitive (up to float rounding), and ``depth`` >= 0 is then a lower bound on how far
the triangle reaches inside it, max over its points x in the primitive of the distance from x
to the primitive's surface (exact for spheres and capsules; for boxes and cylinders the best
of the intersection polygon's vertices, its centroid and, for the cylinder, the polygon's
point nearest the axis, each a point of the triangle inside the primitive).

* sphere (r): the distance from the centre to the triangle (closest point, all seven Voronoi
  regions) is below r; depth = r - that distance;
* capsule (r, length): the distance from the axis segment to the triangle (zero when the
  segment pierces it, else the least of its end points to the triangle and of its three edges
  to the segment) is below r; depth = r - that distance;
* box (sizes): the triangle clipped by the six face planes (Sutherland-Hodgman) is not empty;
* cylinder (r, length): the triangle clipped by the two cap planes, projected along the axis,
  comes within r of the axis (0 when the projection holds it, else its edges' distances); the
  depth also tries the centroid of the part inside an inscribed 12-sided prism.

Every function is vectorised over the triangles; points are float64 metres.
"""

from __future__ import annotations

import numpy as np

_TINY = 1e-300


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def point_segment(P, A, B):
    """(closest point (n, 3), squared distance (n,)) from P to the segments AB, all (n, 3)."""
    ab = B - A
    den = _dot(ab, ab)
    t = np.clip(_dot(P - A, ab) / np.maximum(den, _TINY), 0.0, 1.0)
    t = np.where(den > 0, t, 0.0)
    C = A + t[:, None] * ab
    return C, _dot(P - C, P - C)


def point_triangle(P, T):
    """(closest point (n, 3), squared distance (n,)) from points P (n, 3) to triangles
    T (n, 3, 3): the least of the projection into the face (when it falls inside) and the
    three edges; degenerate triangles come out of their edges."""
    A, B, C = T[:, 0], T[:, 1], T[:, 2]
    best, d2 = point_segment(P, A, B)
    for U, V in ((B, C), (C, A)):
        q, e = point_segment(P, U, V)
        take = e < d2
        best = np.where(take[:, None], q, best)
        d2 = np.where(take, e, d2)
    n = np.cross(B - A, C - A)
    nn = _dot(n, n)
    ok = nn > 0
    s = _dot(P - A, n) / np.maximum(nn, _TINY)
    X = P - s[:, None] * n
    # inside when X lies on the inner side of every edge
    inside = ok.copy()
    for U, V in ((A, B), (B, C), (C, A)):
        inside &= _dot(np.cross(V - U, X - U), n) >= 0
    e = s * s * nn
    take = inside & (e < d2)
    best = np.where(take[:, None], X, best)
    d2 = np.where(take, e, d2)
    return best, d2


def segment_segment(P1, Q1, P2, Q2):
    """Squared distance (n,) between segments P1Q1 and P2Q2 (all (n, 3)); degenerate
    segments (points) included (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1, d2, r = Q1 - P1, Q2 - P2, P1 - P2
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    c, b = _dot(d1, r), _dot(d1, d2)
    a_ = np.maximum(a, _TINY)
    e_ = np.maximum(e, _TINY)
    den = a * e - b * b
    s = np.where(den > 1e-12 * a * e, np.clip((b * f - c * e) / np.maximum(den, _TINY), 0, 1), 0)
    t = (b * s + f) / e_
    lo, hi = t < 0, t > 1
    s = np.where(lo, np.clip(-c / a_, 0, 1), np.where(hi, np.clip((b - c) / a_, 0, 1), s))
    t = np.clip(t, 0, 1)
    # a point against a segment, a point against a point
    pa, pe = a <= 0, e <= 0
    t = np.where(pa & ~pe, np.clip(f / e_, 0, 1), t)
    s = np.where(pa, 0.0, s)
    s = np.where(pe & ~pa, np.clip(-c / a_, 0, 1), s)
    t = np.where(pe, 0.0, t)
    D = (P1 + s[:, None] * d1) - (P2 + t[:, None] * d2)
    return _dot(D, D)


def segment_triangle(A, B, T):
    """Squared distance (n,) between segments AB (n, 3) and triangles T (n, 3, 3): zero
    where the segment pierces the triangle, else the least of its end points against the
    triangle and of the triangle's edges against the segment."""
    _, d2 = point_triangle(A, T)
    d2 = np.minimum(d2, point_triangle(B, T)[1])
    for i in range(3):
        d2 = np.minimum(d2, segment_segment(A, B, T[:, i], T[:, (i + 1) % 3]))
    V0 = T[:, 0]
    n = np.cross(T[:, 1] - V0, T[:, 2] - V0)
    sa, sb = _dot(A - V0, n), _dot(B - V0, n)
    cross = (sa * sb <= 0) & (sa != sb)
    if cross.any():
        i = np.flatnonzero(cross)
        u = sa[i] / (sa[i] - sb[i])
        X = A[i] + u[:, None] * (B[i] - A[i])
        _, e = point_triangle(X, T[i])
        # the crossing point in the face: distance zero (its rounding is below e)
        d2[i] = np.where(e <= 1e-18 + 1e-12 * _dot(X - V0[i], X - V0[i]), 0.0, d2[i])
    return d2


def clip(poly, cnt, normal, offset):
    """Clip convex polygons poly (n, K, 3) with cnt (n,) vertices by the half-spaces
    normal . x <= offset (normal (3,)). Returns (poly (n, K + 1, 3), cnt (n,))."""
    n, K, _ = poly.shape
    out = np.zeros((n, K + 1, 3))
    if n == 0:
        return out, cnt
    idx = np.arange(K)
    valid = idx[None, :] < cnt[:, None]
    nxt = np.where(idx[None, :] + 1 < cnt[:, None], idx[None, :] + 1, 0)
    cur = poly
    nx = np.take_along_axis(poly, nxt[:, :, None], axis=1)
    sc = poly @ normal - offset
    sn = np.take_along_axis(sc, nxt, axis=1)
    inc = sc <= 0
    inn = sn <= 0
    u = sc / np.where(sc != sn, sc - sn, 1.0)
    X = cur + u[:, :, None] * (nx - cur)
    cand = np.stack([cur, X], axis=2).reshape(n, 2 * K, 3)
    # a crossing at a vertex on the plane is that vertex, emitted once as a vertex
    cross = (inc != inn) & (sc != 0) & (sn != 0)
    keep = np.stack([valid & inc, valid & cross], axis=2).reshape(n, 2 * K)
    order = np.argsort(~keep, axis=1, kind="stable")[:, : K + 1]
    out = np.take_along_axis(cand, order[:, :, None], axis=1)
    return out, np.minimum(keep.sum(axis=1), K + 1)


def _poly_candidates(poly, cnt):
    """(n, K + 1, 3) the polygons' vertices and their centroid, (n, K + 1) which exist."""
    K = poly.shape[1]
    valid = np.arange(K)[None, :] < cnt[:, None]
    cen = (poly * valid[:, :, None]).sum(axis=1) / np.maximum(cnt, 1)[:, None]
    pts = np.concatenate([poly, cen[:, None, :]], axis=1)
    ok = np.concatenate([valid, (cnt > 0)[:, None]], axis=1)
    return pts, ok


def _box(h, T):
    poly, cnt = T.copy(), np.full(len(T), 3)
    for ax in range(3):
        for sgn in (1.0, -1.0):
            nrm = np.zeros(3)
            nrm[ax] = sgn
            poly, cnt = clip(poly, cnt, nrm, h[ax])
    pts, ok = _poly_candidates(poly, cnt)
    dep = np.where(ok, (h - np.abs(pts)).min(axis=2), -np.inf)
    k = np.argmax(dep, axis=1)
    depth = dep[np.arange(len(T)), k]
    hit = cnt > 0
    return hit, np.where(hit, np.maximum(depth, 0.0), 0.0), pts[np.arange(len(T)), k]


def _cylinder(r, half, T):
    poly, cnt = T.copy(), np.full(len(T), 3)
    ez = np.array([0.0, 0.0, 1.0])
    poly, cnt = clip(poly, cnt, ez, half)
    poly, cnt = clip(poly, cnt, -ez, half)
    n, K, _ = poly.shape
    idx = np.arange(K)
    valid = idx[None, :] < cnt[:, None]
    nxt = np.where(idx[None, :] + 1 < cnt[:, None], idx[None, :] + 1, 0)
    U = poly
    V = np.take_along_axis(poly, nxt[:, :, None], axis=1)
    # 2-D distance from the axis (the origin of xy) to the projected polygon
    u2, v2 = U[:, :, :2], V[:, :, :2]
    e = v2 - u2
    ee = _dot(e, e)
    t = np.where(ee > 0, np.clip(-_dot(u2, e) / np.maximum(ee, _TINY), 0, 1), 0.0)
    q = u2 + t[:, :, None] * e
    dq = np.where(valid, np.hypot(q[:, :, 0], q[:, :, 1]), np.inf)
    k = np.argmin(dq, axis=1)
    rho = dq[np.arange(n), k]
    x_edge = (U + t[:, :, None] * (V - U))[np.arange(n), k]
    cr = u2[:, :, 0] * v2[:, :, 1] - u2[:, :, 1] * v2[:, :, 0]
    pos = np.where(valid, cr >= 0, True).all(axis=1)
    neg = np.where(valid, cr <= 0, True).all(axis=1)
    holds = (pos | neg) & (cnt >= 3)
    rho = np.where(holds, 0.0, rho)
    hit = (cnt > 0) & (rho <= r)
    # points of the triangle inside: the one nearest the axis, the centroid, their midpoint
    nrm = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    nz = nrm[:, 2]
    z_ax = _dot(T[:, 0], nrm) / np.where(np.abs(nz) > 0, nz, 1.0)
    use_ax = holds & (np.abs(nz) > 1e-12 * np.linalg.norm(nrm, axis=1))
    x_star = np.where(use_ax[:, None], np.column_stack([0 * z_ax, 0 * z_ax, z_ax]), x_edge)
    pts, ok = _poly_candidates(poly, cnt)
    cen = pts[:, -1]
    extra = np.stack([x_star, 0.5 * (x_star + cen)], axis=1)
    # and the centroid of the part inside an inscribed 12-sided prism (inside the cylinder)
    ip, ic = poly, cnt
    for a in np.arange(12) * (np.pi / 6):
        ip, ic = clip(ip, ic, np.array([np.cos(a), np.sin(a), 0.0]), r * np.cos(np.pi / 12))
    in_pts, in_ok = _poly_candidates(ip, ic)
    pts = np.concatenate([pts, extra, in_pts[:, -1:]], axis=1)
    ok = np.concatenate([ok, np.repeat((cnt > 0)[:, None], 2, axis=1), in_ok[:, -1:]], axis=1)
    dep = np.minimum(r - np.hypot(pts[:, :, 0], pts[:, :, 1]), half - np.abs(pts[:, :, 2]))
    dep = np.where(ok, dep, -np.inf)
    k = np.argmax(dep, axis=1)
    depth = dep[np.arange(n), k]
    return hit, np.where(hit, np.maximum(depth, 0.0), 0.0), pts[np.arange(n), k]


def triangle_depth(kind: str, dims, T: np.ndarray, witness: bool = False):
    """(hit (n,) bool, depth (n,) m) of triangles T (n, 3, 3), given in the primitive's frame
    (see the module docstring); ``kind`` box, cylinder, capsule or sphere with Drake's dims.
    With ``witness`` also (n, 3): the point of each hit triangle at that depth in the
    primitive (NaN for capsules, whose depth comes from a distance)."""
    T = np.asarray(T, float).reshape(-1, 3, 3)
    if len(T) == 0:
        out = np.zeros(0, bool), np.zeros(0)
        return (*out, np.zeros((0, 3))) if witness else out
    if kind == "box":
        hit, depth, w = _box(0.5 * np.asarray(dims[:3], float), T)
    elif kind == "cylinder":
        hit, depth, w = _cylinder(float(dims[0]), 0.5 * float(dims[1]), T)
    elif kind in ("capsule", "sphere"):
        r = float(dims[0])
        half = 0.5 * float(dims[1]) if kind == "capsule" else 0.0
        n = len(T)
        A = np.tile([0.0, 0.0, -half], (n, 1))
        if kind == "sphere":
            w, d2 = point_triangle(A, T)
        else:
            d2 = segment_triangle(A, np.tile([0.0, 0.0, half], (n, 1)), T)
            w = np.full((n, 3), np.nan)
        d = np.sqrt(d2)
        hit = d <= r
        depth = np.where(hit, r - d, 0.0)
    else:
        raise NotImplementedError(f"shape kind {kind!r}")
    return (hit, depth, w) if witness else (hit, depth)


def extent(kind: str, dims) -> np.ndarray:
    """(3,) half sizes of the primitive's axis-aligned box in its own frame, metres."""
    d = [float(v) for v in dims]
    if kind == "box":
        return 0.5 * np.asarray(d[:3])
    if kind == "cylinder":
        return np.array([d[0], d[0], 0.5 * d[1]])
    if kind == "capsule":
        return np.array([d[0], d[0], 0.5 * d[1] + d[0]])
    return np.full(3, d[0])


class TriangleIndex:
    """Every triangle of some parts, found by the sphere it may meet: the triangles are
    binned by size (their farthest vertex from the centroid, in powers of two) and each bin
    has a KD-tree of centroids, so that a query of radius R asks each bin for R plus its
    largest size (no triangle is missed, whatever their sizes). Built lazily, once."""

    def __init__(self, parts):
        from scipy.spatial import cKDTree

        Vs, Fs, P, off = [], [], [], 0
        for i, p in enumerate(parts):
            Vs.append(np.asarray(p.vertices, float))
            Fs.append(np.asarray(p.faces, np.int64) + off)
            P.append(np.full(len(p.faces), i, np.int32))
            off += len(p.vertices)
        self.V = np.concatenate(Vs) if Vs else np.zeros((0, 3))
        self.F = np.concatenate(Fs) if Fs else np.zeros((0, 3), np.int64)
        self.part = np.concatenate(P) if P else np.zeros(0, np.int32)
        corners = [self.V[self.F[:, i]] for i in range(3)]
        self.centre = (corners[0] + corners[1] + corners[2]) / 3.0
        self.size = np.max([np.linalg.norm(c - self.centre, axis=1) for c in corners], axis=0)
        del corners
        b = np.ceil(np.log2(np.maximum(self.size, 1e-3) / 1e-3)).astype(np.int64)
        self.bins = []
        for k in np.unique(b):
            sel = np.flatnonzero(b == k)
            # an unbalanced, uncompacted tree builds ~3x faster, and queries as fast here
            tree = cKDTree(self.centre[sel], leafsize=32, balanced_tree=False, compact_nodes=False)
            self.bins.append((sel, float(self.size[sel].max()), tree))

    def near(self, p: np.ndarray, radius: float) -> np.ndarray:
        """Indices of every triangle that may come within ``radius`` (m) of p (3,)."""
        out = []
        for sel, top, tree in self.bins:
            got = tree.query_ball_point(p, radius + top)
            if got:
                out.append(sel[np.asarray(got, np.int64)])
        if not out:
            return np.zeros(0, np.int64)
        idx = np.concatenate(out)
        d = np.linalg.norm(self.centre[idx] - p, axis=1)
        return idx[d <= radius + self.size[idx] + 1e-9]
