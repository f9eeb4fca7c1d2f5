"""The distance field's lattice helpers: triangles clipped to a height (the floor cut), the
Euclidean distance transform of a node mask, and the nodes occupied by a mesh's surface
samples (:mod:`.field` builds on them).
"""

from __future__ import annotations

import math

import numpy as np


def clip_above(V: np.ndarray, F: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """The part of the triangles (V (n, 3), F (f, 3)) with height >= z, exactly (triangles
    crossing the plane are cut into one or two). Returns (vertices (k, 3), faces (g, 3)): the
    triangles wholly above first, on the vertices they use (shared), then the cut ones, each
    with three vertices of its own."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    above = (V[:, 2] >= z)[F]
    n_up = above.sum(axis=1)
    whole = F[n_up == 3]
    used = np.zeros(len(V), bool)
    used[whole.reshape(-1)] = True
    keep = np.flatnonzero(used)
    new = np.full(len(V), -1, np.int64)
    new[keep] = np.arange(len(keep))
    out_v, out_f, base = [V[keep]], [new[whole]], len(keep)
    for count in (1, 2):
        sel = V[F[n_up == count]]  # (k, 3, 3)
        if not len(sel):
            continue
        ab = above[n_up == count]
        # rotate each triangle so that the lone vertex (above if count 1, below if 2) is first
        lone = np.argmax(ab if count == 1 else ~ab, axis=1)
        idx = (lone[:, None] + np.arange(3)[None, :]) % 3
        R = np.take_along_axis(sel, idx[:, :, None], axis=1)
        a, b, c = R[:, 0], R[:, 1], R[:, 2]

        def cut(p, q):
            t = (z - p[:, 2]) / (q[:, 2] - p[:, 2])
            return p + t[:, None] * (q - p)

        ab_, ac_ = cut(a, b), cut(a, c)
        if count == 1:
            tris = [np.stack([a, ab_, ac_], axis=1)]
        else:
            tris = [np.stack([ab_, b, c], axis=1), np.stack([ab_, c, ac_], axis=1)]
        for tri in tris:
            out_v.append(tri.reshape(-1, 3))
            out_f.append(base + np.arange(3 * len(tri)).reshape(-1, 3))
            base += 3 * len(tri)
    return np.concatenate(out_v), np.concatenate(out_f)


def edt(features: np.ndarray, h: float) -> np.ndarray:
    """Euclidean distance (float32, m) from every node of a lattice of spacing ``h`` to the
    nearest True node of ``features`` (a 3-D bool array); +inf everywhere without one. The
    same values as ``scipy.ndimage.distance_transform_edt(~features, sampling=h)`` (exact on
    the nodes; rounded to float32), at a fraction of its time and memory: compiled, three
    exact 1-D passes (:func:`.lattice_kernels.squared_edt`)."""
    if not features.any():
        return np.full(features.shape, np.inf, np.float32)
    from flexdrake.world.lattice_kernels import squared_edt

    out = np.sqrt(squared_edt(np.ascontiguousarray(features)))
    out *= h
    return out.astype(np.float32)


def _vertex_nodes(V, F, origin, h, dims):
    """The start of :func:`occupied_nodes` (both versions): the flat (prod(dims),) bool
    occupancy with the nodes of the triangles' vertices set. Returns (occ, G (n, 3) the
    vertices in lattice units, top (3,) the last index, stride (3,), mark(P (n, 3) in
    lattice units) setting the nodes nearest to P, the number of vertices used)."""
    occ = np.zeros(int(np.prod(dims)), bool)
    stride = np.array([dims[1] * dims[2], dims[2], 1], np.int64)
    top = np.array(dims, np.int64) - 1

    def mark(P):
        ij = np.rint(P).astype(np.int64)
        ok = np.all((ij >= 0) & (ij <= top), axis=1)
        occ[ij[ok] @ stride] = True

    G = (np.asarray(V, float) - origin) / h
    used = np.zeros(len(G), bool)
    used[F.reshape(-1)] = True  # vertices of no triangle are not on the surface
    mark(G[used])
    return occ, G, top, stride, mark, int(used.sum())


def occupied_nodes(
    V: np.ndarray, F: np.ndarray, spacing: float, origin: np.ndarray, h: float, dims
) -> tuple[np.ndarray, int, float]:
    """The lattice nodes (``origin + h * index``, shape ``dims``) nearest to points on the
    triangles (V (n, 3), F (f, 3), m) such that every surface point lies within ``spacing``
    of one of those points: a triangle whose longest edge e exceeds ``spacing`` is split into
    k^2 similar triangles (k = ceil(e / spacing)) and their vertices are taken; the mesh's own
    vertices once, not per triangle. Points off the lattice are dropped. Every point of a
    triangle is within e / sqrt(3) of a vertex (an acute triangle's farthest point is its
    circumcentre, at e / (2 sin C) with C >= 60 degrees the angle opposite e; an obtuse
    triangle's is nearer than e / 2), so every surface point is within spacing / sqrt(3) of a
    point.

    Returns (occupied (dims) bool, number of points, cover = spacing / sqrt(3))."""
    dims = tuple(int(v) for v in dims)
    occ, G, top, stride, _mark, n_points = _vertex_nodes(V, F, origin, h, dims)
    # the inner points of the split triangles (compiled: :mod:`.lattice_kernels`); only
    # triangles that reach the grid (a point rounds to a node only within half a cell of it:
    # the same nodes; the floor field's grid holds a slice of the room)
    from flexdrake.world.lattice_kernels import mark_triangles

    n_points += mark_triangles(
        occ, np.ascontiguousarray(G), np.ascontiguousarray(F, np.int64), float(h),
        float(spacing), top, stride,
    )  # fmt: skip
    return occ.reshape(dims), n_points, _cover(spacing)


def _cover(spacing: float) -> float:
    """The distance within which a sampled point lies of every surface point (see
    :func:`occupied_nodes`), metres, with a relative 1e-12 for the rounding."""
    return float(spacing) / math.sqrt(3.0) * (1.0 + 1e-12)


def occupied_nodes_numpy(V, F, spacing, origin, h, dims):
    """:func:`occupied_nodes` in numpy alone (the reference of the compiled one, for tests)."""
    dims = tuple(int(v) for v in dims)
    occ, G, top, _stride, mark, n_points = _vertex_nodes(V, F, origin, h, dims)
    # only triangles that reach the grid (a point rounds to a node only within half a cell
    # of it: the same nodes; the floor field's grid holds a slice of the room)
    T_lo = np.minimum(np.minimum(G[F[:, 0]], G[F[:, 1]]), G[F[:, 2]])
    T_hi = np.maximum(np.maximum(G[F[:, 0]], G[F[:, 1]]), G[F[:, 2]])
    F = F[np.all((T_hi >= -0.5) & (T_lo <= top + 0.5), axis=1)]
    del T_lo, T_hi
    A, B, C = G[F[:, 0]], G[F[:, 1]], G[F[:, 2]]
    e = h * np.sqrt(
        np.maximum(
            np.maximum(((B - A) ** 2).sum(axis=1), ((C - B) ** 2).sum(axis=1)),
            ((A - C) ** 2).sum(axis=1),
        )
    )
    k = np.maximum(1, np.ceil(e / spacing)).astype(np.int64)
    for kk in np.unique(k[k > 1]).tolist():
        sel = np.flatnonzero(k == kk)
        i, j = np.meshgrid(np.arange(kk + 1), np.arange(kk + 1), indexing="ij")
        # the three corners are the mesh's vertices: marked already
        m = ((i + j) <= kk) & ~(((i == 0) | (i == kk)) & ((j == 0) | (j == kk)))
        u, v = i[m] / kk, j[m] / kk
        a = A[sel]
        ab, ac = B[sel] - a, C[sel] - a
        step = max(1, 2_000_000 // len(u))
        for lo in range(0, len(sel), step):
            sl = slice(lo, lo + step)
            P = a[sl, None, :] + u[None, :, None] * ab[sl, None, :]
            P += v[None, :, None] * ac[sl, None, :]
            mark(P.reshape(-1, 3))
        n_points += len(sel) * len(u)
    return occ.reshape(dims), n_points, _cover(spacing)
