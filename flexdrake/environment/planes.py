"""The planar patches of loops that join several surfaces (the shadow stage, step 10).

A hole that joins several surfaces across free space (the ceiling's shadow above a pipe
with the pipe's unseen back, a cabinet's grazing face with the wall above it, the floor of
a blind cone with the cabinet beside it) is one boundary loop that is neither flat nor a
tube's back: its zipped filling cuts through the free space between the surfaces, where
rays cross it. Yet much of such a loop runs along one surface, a wall, the ceiling or the
floor, which goes on into the hole. :func:`plane_patches` finds, for each of up to
``MAX_PLANES`` planes, the runs of the loop (each at least ``MIN_RUN`` vertices) whose
vertices lie on the plane (within ``PLANE_TOL_M``) *and* whose surface lies in it (their
normals within ``NORMAL_DEG`` of the plane's), and lays a patch on that plane only: the
grid cells (``cell_m``) inside the convex hull of those runs (a wall, a ceiling, a box's
side is convex: its runs do not reach past it) and inside the hole as seen square to the
plane (the loop's winding number about the cell is not zero). The patch never leaves the
plane a surface was seen on, so it never cuts through the free space between surfaces.
The shadow stage keeps it where no scanner ray crosses it, and drops it whole when rays
cross more than a few of its faces (a doorway seen through).

Where two planes of a loop meet in a concave corner (the loop passes within
``CORNER_NEAR_M`` of both: the faces the triangulation lays across the crease cut it by a
few centimetres), each plane's patch goes on to the corner's line, and so does a strip
swept straight from each stretch of its runs whose surface goes on into the hole towards
the corner (:func:`corner_strips`), on its own: seen square to one plane, a loop that runs
over several surfaces may fold so that its winding leaves the band by the corner out. A
corner patch or strip is kept only where no ray crosses it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

#: A loop vertex lies on a plane within this, metres (the shadow stage's ``FLAT_TOL_M``).
PLANE_TOL_M = 0.01
#: ... and its surface lies in the plane: its normal within this of the plane's, degrees.
NORMAL_DEG = 20.0
#: The shortest run of a piece, vertices.
MIN_RUN = 4
#: The vertices' least-squares plane is used when they spread this many times more across
#: the plane than off it (singular values); else their mean normal.
SPREAD = 5.0
#: Most cells of one patch's grid.
MAX_CELLS = 400_000
#: Planes looked for in one loop.
MAX_PLANES = 6
#: Two planes of a loop meet in a corner when their normals are more than this apart, degrees.
CORNER_DEG = 45.0
#: ... and a plane's patch goes on to the corner at most this far from its runs, metres.
CORNER_MAX_M = 1.0
#: Candidate planes tried per loop (at vertices spread along it).
CANDIDATES = 48
#: The loop comes to the corner of two planes when it passes within this of both, metres:
#: the faces the triangulation lays across a concave crease (between the last points of
#: the two surfaces, a few spacings apart) cut the corner by up to a few centimetres.
CORNER_NEAR_M = 0.05


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Maximal runs of True in the circular ``mask`` (k,), as index arrays in order."""
    k = len(mask)
    if mask.all():
        return [np.arange(k)]
    if not mask.any():
        return []
    start = int(np.flatnonzero(~mask)[0])
    order = (start + np.arange(k)) % k
    m = mask[order]
    edges = np.flatnonzero(np.diff(np.r_[0, m.astype(np.int8), 0]))
    return [order[a:b] for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _best_plane(p: np.ndarray, n: np.ndarray, free: np.ndarray):
    """The plane (point, unit normal) through a candidate vertex of ``p`` (k, 3) with the
    most ``free`` vertices on it (distance and normal, module docstring), refitted."""
    cos = np.cos(np.radians(NORMAL_DEG))
    cand = np.flatnonzero(free)
    if len(cand) == 0:
        return None
    cand = cand[np.linspace(0, len(cand) - 1, min(CANDIDATES, len(cand))).astype(np.int64)]
    nc = n[cand]
    ok = np.linalg.norm(nc, axis=1) > 0.5
    cand, nc = cand[ok], nc[ok]
    if len(cand) == 0:
        return None
    d = np.abs(np.einsum("ckj,cj->ck", p[None] - p[cand][:, None], nc))  # (c, k)
    agree = np.abs(n @ nc.T).T >= cos
    count = ((d <= PLANE_TOL_M) & agree & free[None]).sum(axis=1)
    c = int(np.argmax(count))
    on = (d[c] <= PLANE_TOL_M) & agree[c] & free
    if on.sum() < 3:
        return None
    # The surface's own normal (the mean of the vertices' normals, turned to the
    # candidate's): a straight run fits many planes, its normals one.
    m = n[on] * np.sign(n[on] @ nc[c])[:, None]
    normal = m.sum(axis=0)
    normal /= np.linalg.norm(normal)
    centre = p[on].mean(axis=0)
    # Where the vertices spread over the plane (not one straight run), their least-squares
    # plane, when it agrees with the normals.
    sv, axes = np.linalg.svd(p[on] - centre, full_matrices=False)[1:]
    fit = axes[2] * np.sign(axes[2] @ normal)
    if sv[1] > SPREAD * sv[2] and fit @ normal >= cos:
        normal = fit
    return centre, normal


def winding(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """(m,) int: the winding number of the closed polygon ``poly`` (k, 2) about each of
    ``xy`` (m, 2): the signed crossings of the polygon's edges with the ray from the point
    towards +x (an edge going up, y from a to b, counts +1 where a.y <= y < b.y, going down
    -1 where b.y <= y < a.y). The points' distinct y (rows of a grid) are done at once."""
    ys, row = np.unique(xy[:, 1], return_inverse=True)
    a = poly
    b = np.roll(poly, -1, axis=0)
    lo = np.minimum(a[:, 1], b[:, 1])
    hi = np.maximum(a[:, 1], b[:, 1])
    j0 = np.searchsorted(ys, lo, "left")
    j1 = np.searchsorted(ys, hi, "left")  # rows j0 <= j < j1: lo <= y < hi
    count = np.maximum(j1 - j0, 0)
    e = np.repeat(np.arange(len(a)), count)
    if len(e) == 0:
        return np.zeros(len(xy), dtype=np.int64)
    jr = j0[e] + np.arange(len(e)) - np.repeat(np.cumsum(count) - count, count)
    y = ys[jr]
    t = (y - a[e, 1]) / (b[e, 1] - a[e, 1])
    x = a[e, 0] + t * (b[e, 0] - a[e, 0])
    sign = np.where(b[e, 1] > a[e, 1], 1, -1)
    # Per row, the crossings right of each point: sorted keys (row, x), suffix sums.
    x0 = min(float(x.min()), float(xy[:, 0].min()))
    width = max(float(x.max()), float(xy[:, 0].max())) - x0 + 1.0
    key = jr * width + (x - x0)
    order = np.argsort(key)
    key = key[order]
    suffix = np.r_[np.cumsum(sign[order][::-1])[::-1], 0]
    at = np.searchsorted(key, row * width + (xy[:, 0] - x0), "right")
    end = np.searchsorted(key, (row + 1) * width, "left")
    return suffix[at] - suffix[end]


def corner_feet(pa, ca, na, pb, cb, nb) -> np.ndarray:
    """(k, 3) metres: where the points ``pa`` (k, 3) of plane A (through ``ca``, unit normal
    ``na``) reach plane B (``cb``, ``nb``) going straight across A's line with B, in A; none
    (0, 3) unless the two meet at more than ``CORNER_DEG`` in a concave corner (A's points
    ``pa`` in front of B, towards its normal, and B's points ``pb`` (m, 3) not behind A: a
    ceiling and a wall, a floor and a box's side; at a box's edge, which is convex, each
    lies behind the other) or where the way is longer than ``CORNER_MAX_M``. B's points
    may lie on the corner's line (within ``PLANE_TOL_M`` of A): a wall meshed up to the
    ceiling has only its top edge on the loop."""
    line = _cross3(na, nb)
    if np.linalg.norm(line) < np.sin(np.radians(CORNER_DEG)):
        return np.empty((0, 3))
    if np.median((pa - cb) @ nb) <= PLANE_TOL_M or np.median((pb - ca) @ na) < -PLANE_TOL_M:
        return np.empty((0, 3))
    d = _cross3(na, line)  # in A, square to the line
    t = -((pa - cb) @ nb) / (d @ nb)
    feet = pa + t[:, None] * d
    return feet[np.abs(t) <= CORNER_MAX_M]


def corner_strips(pa, into, na, nb, cb, u, w, c, cell_m: float, max_m: float) -> list:
    """The strips (lo, cell_m, cells, across as :func:`_cells` gives them) between the runs
    of plane A (through ``c``, unit normal ``na``, in-plane axes ``u``, ``w``) and its
    concave corner with plane B (``cb``, ``nb``): ``pa`` (k, 3) metres, one run of the
    loop in order, ``into`` (k, 3) its directions into the hole. Each stretch of the run
    (``MIN_RUN`` vertices at least) whose surface goes on into the hole towards the corner
    (``into`` less than 90 degrees from the way to it; a rim at an angle to the corner's
    line is swept too, and one square to it sweeps no area), no farther than ``CORNER_MAX_M``,
    is swept straight across to the corner's line: the surface seen on A goes on to where
    it meets B. Call only for a concave corner (:func:`corner_feet` gives feet)."""
    line = _cross3(na, nb)
    d = _cross3(na, line)  # in A, square to the line
    t = -((pa - cb) @ nb) / (d @ nb)
    way = d[None] * np.sign(t)[:, None]
    ok = (np.einsum("ij,ij->i", into, way) > 0.0) & (np.abs(t) <= CORNER_MAX_M)
    ok &= np.abs(t) >= cell_m
    out = []
    edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a < MIN_RUN:
            continue
        run = pa[a:b]
        feet = run + t[a:b, None] * d
        poly = np.concatenate([run, feet[::-1]])
        xy = np.stack([(poly - c) @ u, (poly - c) @ w], axis=1)
        # Run as a hole's rim: clockwise about the normal (negative area).
        area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
        if area > 0:
            xy = xy[::-1]
        got = _cells(xy, xy, cell_m, max_m)
        if got is not None:
            out.append(got)
    return out


def _cells(xy, pts, cell_m: float, max_m: float):
    """(lo (2,), cells (k, 2), extent across) of the grid cells (``cell_m``) of a patch whose
    hull is that of ``pts`` (m, 2) and whose hole is the loop ``xy`` (L, 2), in plane
    coordinates; None when it is wider than ``max_m`` across, thinner than two cells, or
    empty. A cell is in the patch when its centre or a corner is inside both the hull and
    the hole (the loop winds round it as a hole's rim does: clockwise about the surface's
    normal; a patch's outer rim runs the other way): no gap along the rim for a ray to
    pass, and nothing more than a cell beyond it."""
    from scipy.spatial import ConvexHull, QhullError

    q = pts - pts.mean(axis=0)
    across = float(np.ptp(q @ np.linalg.svd(q, full_matrices=False)[2][1]))
    if across > max_m or across < 2 * cell_m:
        return None
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return None
    lo = pts.min(axis=0) - cell_m
    shape = np.ceil((pts.max(axis=0) + cell_m - lo) / cell_m).astype(np.int64) + 1
    if (shape + 1).prod() > MAX_CELLS:
        return None
    # Corners and centres (in half cells), inside the hull: per row of them, the span
    # the hull's half-planes a x + b y + c <= 0 leave.
    nx, ny = 2 * shape[0] + 1, 2 * shape[1] + 1
    y = lo[1] + 0.5 * cell_m * np.arange(ny)
    a, b, c = hull.equations.T
    bound = -(c[None] + b[None] * y[:, None])  # (rows, eqs): a x <= bound
    with np.errstate(divide="ignore", invalid="ignore"):
        lim = bound / a[None]
    big = np.inf
    x_hi = np.where(a[None] > 1e-12, lim, big).min(axis=1)
    x_lo = np.where(a[None] < -1e-12, lim, -big).max(axis=1)
    flat_ok = np.where(np.abs(a[None]) <= 1e-12, bound >= -1e-9, True).all(axis=1)
    i_lo = np.clip(np.ceil((x_lo - lo[0]) / (0.5 * cell_m) - 1e-9), 0, nx).astype(np.int64)
    i_hi = np.clip(np.floor((x_hi - lo[0]) / (0.5 * cell_m) + 1e-9), -1, nx - 1).astype(np.int64)
    count = np.where(flat_ok, np.maximum(i_hi - i_lo + 1, 0), 0)
    jj = np.repeat(np.arange(ny), count)
    ii = i_lo[jj] + np.arange(len(jj)) - np.repeat(np.cumsum(count) - count, count)
    if len(jj) == 0:
        return None
    at = lo + 0.5 * cell_m * np.stack([ii, jj], axis=1)
    inside = np.zeros((nx, ny), dtype=bool)
    inside[ii, jj] = winding(at, xy) < 0
    # A cell (i, j): centre (2i+1, 2j+1), corners (2i or 2i+2, 2j or 2j+2).
    cell_in = inside[1::2, 1::2].copy()
    for di in (0, 2):
        for dj in (0, 2):
            cell_in |= inside[di : di + 2 * shape[0] : 2, dj : dj + 2 * shape[1] : 2]
    cells = np.argwhere(cell_in)
    if len(cells) == 0:
        return None
    return lo, cell_m, cells, across


def plane_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (3,) spanning the plane square to the unit ``normal`` (3,), with
    u x v = normal (for u = normal x (1, 0, 0), or x (0, 1, 0) for a normal near x)."""
    # np.cross's arithmetic (each component a product minus a product) on floats: the
    # same values without its array set-up (2700 calls a room).
    n0, n1, n2 = np.asarray(normal, dtype=float).tolist()
    b0, b1, b2 = (1.0, 0.0, 0.0) if abs(n0) < 0.9 else (0.0, 1.0, 0.0)
    u = np.array([n1 * b2 - n2 * b1, n2 * b0 - n0 * b2, n0 * b1 - n1 * b0])
    u /= np.linalg.norm(u)
    u0, u1, u2 = u.tolist()
    return u, np.array([n1 * u2 - n2 * u1, n2 * u0 - n0 * u2, n0 * u1 - n1 * u0])


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors (3,): its arithmetic (each component a product minus a
    product) on floats, without its array set-up."""
    a0, a1, a2 = np.asarray(a, dtype=float).tolist()
    b0, b1, b2 = np.asarray(b, dtype=float).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


class Patch(NamedTuple):
    """A planar patch: grid cells (k, 2) int of ``cell_m`` in the plane through ``origin``
    (3,) spanned by ``u``, ``w`` (3,) (their cross product: the normal of the surface seen),
    from ``lo`` (2,) metres in (u, w); ``across_m``: its extent across, metres; ``corner``:
    it goes on from its runs to a corner with another plane; ``fallback``: then a function
    that makes the runs' own patch (or None when they have none)."""

    origin: np.ndarray
    u: np.ndarray
    w: np.ndarray
    lo: np.ndarray
    cell_m: float
    cells: np.ndarray
    across_m: float
    corner: bool = False
    fallback: Callable[[], Patch | None] | None = None


def rectangles(patch: Patch, ij0: np.ndarray, ij1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (4k, 3) metres, faces (2k, 3)) of the grid rectangles from corners ``ij0``
    to ``ij1`` (k, 2) int, two faces each (faces 2i, 2i + 1 for rectangle i), facing the
    patch's normal."""
    k = len(ij0)
    c = np.stack(
        [
            ij0,
            np.stack([ij1[:, 0], ij0[:, 1]], axis=1),
            ij1,
            np.stack([ij0[:, 0], ij1[:, 1]], axis=1),
        ],
        axis=1,
    )
    xy = patch.lo + c.reshape(-1, 2) * patch.cell_m
    v = patch.origin + xy[:, :1] * patch.u + xy[:, 1:] * patch.w
    b = 4 * np.arange(k)[:, None]
    # (u, w, normal) is right-handed: counter-clockwise in (u, w) faces the normal.
    f = np.stack([b + np.array([0, 1, 2]), b + np.array([0, 2, 3])], axis=1).reshape(-1, 3)
    return v, f


def cell_faces(patch: Patch, keep: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of the patch's cells (``keep`` (k,) bool: those only), each row's
    runs of consecutive cells as one rectangle."""
    cells = patch.cells if keep is None else patch.cells[keep]
    if len(cells) == 0:
        return np.empty((0, 3)), np.empty((0, 3), dtype=np.int64)
    cells = cells[np.lexsort((cells[:, 1], cells[:, 0]))]
    new = np.r_[True, (cells[1:, 0] != cells[:-1, 0]) | (cells[1:, 1] != cells[:-1, 1] + 1)]
    start = np.flatnonzero(new)
    stop = np.r_[start[1:], len(cells)] - 1
    return rectangles(patch, cells[start], cells[stop] + 1)


def plane_patches(vertices, normals, loop, cell_m: float, max_m: float) -> list[Patch]:
    """The planar patches of ``loop`` (L,) (module docstring), one per plane found.
    ``vertices`` (n, 3) metres, ``normals`` (n, 3) unit vertex normals (zero where unknown);
    ``cell_m`` the grid's cell, metres; patches wider than ``max_m`` across are left out."""
    p = vertices[loop]
    n = normals[loop]
    free = np.ones(len(loop), dtype=bool)
    cos = np.cos(np.radians(NORMAL_DEG))
    out, found, runs_of = [], [], []
    for _ in range(MAX_PLANES):
        if free.sum() < MIN_RUN:
            break
        best = _best_plane(p, n, free)
        if best is None:
            break
        c, normal = best
        on = (np.abs((p - c) @ normal) <= PLANE_TOL_M) & (np.abs(n @ normal) >= cos) & free
        runs = [r for r in _runs(on) if len(r) >= MIN_RUN]
        if not runs:
            break
        idx = np.concatenate(runs)
        free[idx] = False
        if len(runs) == 1 and len(runs[0]) == len(loop):
            break  # flat: the stage's step 6
        if len(idx) >= 2 * MIN_RUN:
            found.append((c, normal, idx))
            runs_of.append(runs)
    into, strips = None, []
    for a, (c, normal, idx) in enumerate(found):
        u, w = plane_axes(normal)
        xy = np.stack([(p - c) @ u, (p - c) @ w], axis=1)
        # The hole's rim as seen square to the plane, without the loop's vertices farther
        # off it than a patch ever goes (CORNER_MAX_M): a surface that far (a partition
        # 1.1 m in front of the wall, on the same loop) does not bound the hole on this
        # plane, and seen square to it, its rim would overlap the hole and cancel its
        # winding (a blind cone's floor, the wall behind and the partition opposite).
        wind = xy[np.abs((p - c) @ normal) <= CORNER_MAX_M]
        # The runs, and where they meet another plane of the loop in a concave corner.
        # (where the loop comes to the corner's line: the two surfaces are seen to meet).
        pts = [xy[idx]]
        for b, (cb, nb, ib) in enumerate(found):
            if b == a:
                continue
            near = np.maximum(np.abs((p - c) @ normal), np.abs((p - cb) @ nb)) <= CORNER_NEAR_M
            if near.sum() < 2:
                continue
            q = corner_feet(p[idx], c, normal, p[ib], cb, nb)
            if len(q):
                pts.append(np.stack([(q - c) @ u, (q - c) @ w], axis=1))
                # The strips from A's runs straight to the corner, on their own (the hole
                # as the whole loop winds round it, seen square to A, may not hold them:
                # a loop over several surfaces folds in projection).
                if into is None:
                    from flexdrake.environment.arcs import into_hole

                    into = into_hole(vertices, normals, loop)
                for r in runs_of[a]:
                    for got in corner_strips(p[r], into[r], normal, nb, cb, u, w, c, cell_m, max_m):
                        strips.append(Patch(c, u, w, *got, corner=True))

        def own(c=c, u=u, w=w, xy=wind, runs=xy[idx]):
            got = _cells(xy, runs, cell_m, max_m)
            return None if got is None else Patch(c, u, w, *got)

        if len(pts) > 1:
            # Going on to the corner: kept only where no ray crosses it, else the runs' own
            # (made when needed).
            full = _cells(wind, np.concatenate(pts), cell_m, max_m)
            if full is not None:
                out.append(Patch(c, u, w, *full, corner=True, fallback=own))
                continue
        plain = own()
        if plain is not None:
            out.append(plain)
    return out + strips
