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
"""

from __future__ import annotations

import numpy as np

#: A loop vertex lies on a plane within this, metres (the shadow stage's ``FLAT_TOL_M``).
PLANE_TOL_M = 0.01
#: ... and its surface lies in the plane: its normal within this of the plane's, degrees.
NORMAL_DEG = 20.0
#: The shortest run of a piece, vertices.
MIN_RUN = 6
#: The vertices' least-squares plane is used when they spread this many times more across
#: the plane than off it (singular values); else their mean normal.
SPREAD = 5.0
#: Most cells of one patch's grid.
MAX_CELLS = 400_000
#: Planes looked for in one loop.
MAX_PLANES = 3
#: Candidate planes tried per loop (at vertices spread along it).
CANDIDATES = 48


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
    ``xy`` (m, 2)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    out = np.zeros(len(xy), dtype=np.int64)
    step = max(1, 4_000_000 // max(len(a), 1))
    for s in range(0, len(xy), step):
        x = xy[s : s + step, None, 0]
        y = xy[s : s + step, None, 1]
        left = (b[:, 0] - a[:, 0]) * (y - a[:, 1]) - (x - a[:, 0]) * (b[:, 1] - a[:, 1])
        up = (a[:, 1] <= y) & (b[:, 1] > y) & (left > 0)
        down = (a[:, 1] > y) & (b[:, 1] <= y) & (left < 0)
        out[s : s + step] = up.sum(axis=1) - down.sum(axis=1)
    return out


def _axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return u, np.cross(normal, u)


def plane_patches(vertices, normals, loop, cell_m: float, max_m: float) -> list[tuple]:
    """The planar patches of ``loop`` (L,) (module docstring): for each plane found, (its
    grid vertices (q, 3) metres, its faces (g, 3) into them, facing the runs' normal, its
    extent across, metres). ``vertices`` (n, 3) metres, ``normals`` (n, 3) unit vertex
    normals (zero where unknown); ``cell_m`` the grid's cell, metres; patches wider than
    ``max_m`` across are left out."""
    from scipy.spatial import ConvexHull, QhullError

    p = vertices[loop]
    n = normals[loop]
    free = np.ones(len(loop), dtype=bool)
    cos = np.cos(np.radians(NORMAL_DEG))
    out = []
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
        if len(idx) < 2 * MIN_RUN:
            continue
        u, w = _axes(normal)
        xy = np.c_[(p - c) @ u, (p - c) @ w]
        q = xy[idx] - xy[idx].mean(axis=0)
        sv = np.linalg.svd(q, full_matrices=False)
        across = float(np.ptp(q @ sv[2][1]))
        if across > max_m or across < 2 * cell_m:
            continue
        try:
            hull = ConvexHull(xy[idx])
        except QhullError:
            continue
        lo = xy[idx].min(axis=0)
        shape = np.ceil((xy[idx].max(axis=0) - lo) / cell_m).astype(np.int64) + 1
        if shape.prod() > MAX_CELLS:
            continue
        gi, gj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
        cells = np.c_[gi.ravel(), gj.ravel()]
        centre = lo + (cells + 0.5) * cell_m
        inside = (centre @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-9).all(axis=1)
        cells, centre = cells[inside], centre[inside]
        cells = cells[winding(centre, xy) != 0]
        if len(cells) == 0:
            continue
        # Grid nodes of the cells, numbered once.
        corners = (cells[:, None, :] + np.array([[0, 0], [1, 0], [1, 1], [0, 1]])[None]).reshape(
            -1, 2
        )
        key = corners[:, 0] * (shape[1] + 2) + corners[:, 1]
        uniq, inv = np.unique(key, return_inverse=True)
        ij = np.c_[uniq // (shape[1] + 2), uniq % (shape[1] + 2)]
        node_xy = lo + ij * cell_m
        verts = c + node_xy[:, :1] * u + node_xy[:, 1:] * w
        quad = inv.reshape(-1, 4)
        # (u, w, normal) is right-handed: counter-clockwise in (u, w) faces the normal.
        tri = np.concatenate([quad[:, [0, 1, 2]], quad[:, [0, 2, 3]]])
        out.append((verts, tri, across))
    return out
