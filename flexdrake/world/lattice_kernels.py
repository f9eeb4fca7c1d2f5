"""Compiled (numba) lattice kernels of the field's build: the Euclidean distance transform
(:func:`squared_edt`, exact, as scipy's) and the surface sampling of
:func:`flexdrake.world.lattice.occupied_nodes` (:func:`mark_triangles`: the same points, each
triangle split into k^2 similar ones, k = ceil(longest edge / spacing), their vertices, by
the same float64 operations in the same order, rounded to the same nodes) in one pass over
the triangles instead of numpy's arrays of every sample (about 10^7 at 10^6 triangles)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _mark(occ, x0, x1, x2, top, stride):
    i0, i1, i2 = np.rint(x0), np.rint(x1), np.rint(x2)
    if i0 >= 0 and i1 >= 0 and i2 >= 0 and i0 <= top[0] and i1 <= top[1] and i2 <= top[2]:
        occ[int(i0) * stride[0] + int(i1) * stride[1] + int(i2)] = True


@njit(cache=True, nogil=True)
def mark_triangles(occ, G, F, h, spacing, top, stride):
    """Mark in ``occ`` (flat bool) the nodes nearest to the inner sample points of the
    triangles F (f, 3) of the vertices G (n, 3) in lattice units (the corners are the
    caller's); triangles wholly more than half a cell off the lattice are skipped. Returns
    the number of points."""
    n_points = 0
    for t in range(F.shape[0]):
        a, b, c = F[t, 0], F[t, 1], F[t, 2]
        reach = True
        for d in range(3):
            lo = min(min(G[a, d], G[b, d]), G[c, d])
            hi = max(max(G[a, d], G[b, d]), G[c, d])
            if hi < -0.5 or lo > top[d] + 0.5:
                reach = False
        if not reach:
            continue
        ab2 = (G[b, 0] - G[a, 0]) ** 2 + (G[b, 1] - G[a, 1]) ** 2 + (G[b, 2] - G[a, 2]) ** 2
        bc2 = (G[c, 0] - G[b, 0]) ** 2 + (G[c, 1] - G[b, 1]) ** 2 + (G[c, 2] - G[b, 2]) ** 2
        ca2 = (G[a, 0] - G[c, 0]) ** 2 + (G[a, 1] - G[c, 1]) ** 2 + (G[a, 2] - G[c, 2]) ** 2
        e = h * math.sqrt(max(max(ab2, bc2), ca2))
        kk = max(1, int(math.ceil(e / spacing)))  # noqa: RUF046 (numba)
        if kk == 1:
            continue
        u0, u1, u2 = G[b, 0] - G[a, 0], G[b, 1] - G[a, 1], G[b, 2] - G[a, 2]
        v0, v1, v2 = G[c, 0] - G[a, 0], G[c, 1] - G[a, 1], G[c, 2] - G[a, 2]
        for i in range(kk + 1):
            for j in range(kk + 1 - i):
                if (i == 0 or i == kk) and (j == 0 or j == kk):
                    continue  # a corner: a vertex of the mesh
                u = i / kk
                v = j / kk
                _mark(
                    occ,
                    (G[a, 0] + u * u0) + v * v0,
                    (G[a, 1] + u * u1) + v * v1,
                    (G[a, 2] + u * u2) + v * v2,
                    top,
                    stride,
                )
                n_points += 1
    return n_points


@njit(cache=True, nogil=True)
def _envelope(f, n, out, v, z):
    """The 1-D squared distance transform (Felzenszwalb and Huttenlocher): out[x] = min_q
    (x - q)^2 + f[q] over the q with finite f (inf where there is none). Exact: the data are
    integers, and an intersection of two parabolas, a fraction with denominator below 2 n,
    is never within rounding of an integer it does not equal."""
    k = -1
    for q in range(n):
        if f[q] == np.inf:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -np.inf
            z[1] = np.inf
            continue
        p = v[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
        while s <= z[k]:  # never at k = 0 (z[0] = -inf)
            k -= 1
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = np.inf
    if k < 0:
        for x in range(n):
            out[x] = np.inf
        return
    j = 0
    for x in range(n):
        while z[j + 1] < x:
            j += 1
        p = v[j]
        out[x] = (x - p) * (x - p) + f[p]


@njit(cache=True, nogil=True)
def squared_edt(features):
    """(d0, d1, d2) float64 squared distance, in nodes, from every node of the 3-D bool
    array ``features`` to its nearest True node (inf without one): three 1-D passes."""
    n0, n1, n2 = features.shape
    D = np.empty((n0, n1, n2))
    m = max(n0, max(n1, n2))
    f = np.empty(m)
    out = np.empty(m)
    v = np.empty(m, np.int64)
    z = np.empty(m + 1)
    for i in range(n0):
        for j in range(n1):
            for k in range(n2):
                f[k] = 0.0 if features[i, j, k] else np.inf
            _envelope(f, n2, out, v, z)
            for k in range(n2):
                D[i, j, k] = out[k]
    for i in range(n0):
        for k in range(n2):
            for j in range(n1):
                f[j] = D[i, j, k]
            _envelope(f, n1, out, v, z)
            for j in range(n1):
                D[i, j, k] = out[j]
    for j in range(n1):
        for k in range(n2):
            for i in range(n0):
                f[i] = D[i, j, k]
            _envelope(f, n0, out, v, z)
            for i in range(n0):
                D[i, j, k] = out[i]
    return D


@njit(cache=True, nogil=True)
def _root(parent, i):
    """The root of ``i`` in the forest ``parent`` (paths compressed on the way)."""
    r = i
    while parent[r] != r:
        r = parent[r]
    while parent[i] != r:
        nxt = parent[i]
        parent[i] = r
        i = nxt
    return r


@njit(cache=True, nogil=True)
def join_shell(ids, shell, lo, dims, h, slack, parent):
    """Join in the forest ``parent`` (over the ids) the id of every node s of ``shell`` (flat
    indices) with the id of each of its 26 neighbours n (``ids`` (N,) of every node of the
    lattice ``dims``, spacing h) for which ``lo[s] + lo[n] > |s - n| + slack``: ``lo`` (N,)
    lower bounds on the distance to every surface, so every point of the segment s-n is
    nearer to one end than that end's bound, and the segment meets no surface. Id 0 (the
    nodes left unsigned) is never joined."""
    n0, n1, n2 = dims[0], dims[1], dims[2]
    sy = n1 * n2
    for k in range(shell.shape[0]):
        s = shell[k]
        i, j, m = s // sy, (s // n2) % n1, s % n2
        a = _root(parent, ids[s])
        for di in range(-1, 2):
            if i + di < 0 or i + di >= n0:
                continue
            for dj in range(-1, 2):
                if j + dj < 0 or j + dj >= n1:
                    continue
                for dm in range(-1, 2):
                    if m + dm < 0 or m + dm >= n2 or (di == 0 and dj == 0 and dm == 0):
                        continue
                    n = s + di * sy + dj * n2 + dm
                    if ids[n] == 0:  # not signed
                        continue
                    if lo[s] + lo[n] <= h * math.sqrt(di * di + dj * dj + dm * dm) + slack:
                        continue
                    b = _root(parent, ids[n])
                    if a < b:
                        parent[b] = a
                    elif b < a:
                        parent[a] = b
                        a = b


@njit(cache=True, nogil=True)
def group_ends(ids, parent):
    """(root (m,) of every id, first (m,), last (m,)): the first and the last node (flat
    index, -1 for a root with none) of each root's group, ``ids`` (N,) of every node."""
    m = parent.shape[0]
    root = np.empty(m, np.int64)
    for i in range(m):
        root[i] = _root(parent, i)
    first = np.full(m, -1, np.int64)
    last = np.full(m, -1, np.int64)
    for x in range(ids.shape[0]):
        r = root[ids[x]]
        if first[r] < 0:
            first[r] = x
        last[r] = x
    return root, first, last


@njit(cache=True, nogil=True)
def blocked_nonzero(mask, b):
    """The flat (C-order) indices of the True nodes of the 3-D bool array ``mask``, block by
    block: blocks of b^3 nodes in raster order, raster order inside each. Queries of nearby
    points in a row share the search tree's cache (open3d's closest points: about 8 % less
    CPU than in plain raster order, whose rows run across the whole room)."""
    n0, n1, n2 = mask.shape
    count = 0
    for i in range(n0):
        for j in range(n1):
            for m in range(n2):
                if mask[i, j, m]:
                    count += 1
    out = np.empty(count, np.int64)
    k = 0
    for b0 in range(0, n0, b):
        for b1 in range(0, n1, b):
            for b2 in range(0, n2, b):
                for i in range(b0, min(b0 + b, n0)):
                    for j in range(b1, min(b1 + b, n1)):
                        for m in range(b2, min(b2 + b, n2)):
                            if mask[i, j, m]:
                                out[k] = (i * n1 + j) * n2 + m
                                k += 1
    return out


@njit(cache=True, nogil=True)
def node_points(idx, dims, origin, h):
    """(n, 3) float32 positions ``origin + h * (i, j, k)`` (m) of the flat (C-order) node
    indices ``idx`` (n,) of the lattice ``dims``: numpy's ``ijk * h + origin`` (float64)
    rounded to float32, without its (n, 3) index and float64 arrays."""
    n1, n2 = dims[1], dims[2]
    out = np.empty((idx.shape[0], 3), np.float32)
    for k in range(idx.shape[0]):
        f = idx[k]
        out[k, 0] = (f // (n1 * n2)) * h + origin[0]
        out[k, 1] = ((f // n2) % n1) * h + origin[1]
        out[k, 2] = (f % n2) * h + origin[2]
    return out


@njit(cache=True, nogil=True)
def _edge_buckets(F, n_vertices):
    """The triangles F (f, 3)'s edges bucketed by their lower vertex (a counting sort):
    (start (n_vertices + 1,), other (3 f,), face (3 f,), turn (3 f,) int8): vertex v's edges
    are start[v]:start[v + 1], each with its higher vertex, its face and its turn (+1 where
    the face runs from the lower vertex to the higher)."""
    nf = F.shape[0]
    start = np.zeros(n_vertices + 1, np.int64)
    for f in range(nf):
        for e in range(3):
            start[min(F[f, e], F[f, (e + 1) % 3]) + 1] += 1
    for v in range(n_vertices):
        start[v + 1] += start[v]
    pos = start[:-1].copy()
    other = np.empty(3 * nf, np.int64)
    face = np.empty(3 * nf, np.int64)
    turn = np.empty(3 * nf, np.int8)
    for f in range(nf):
        for e in range(3):
            a, b = F[f, e], F[f, (e + 1) % 3]
            k = pos[min(a, b)]
            other[k] = max(a, b)
            face[k] = f
            turn[k] = 1 if a < b else -1
            pos[min(a, b)] += 1
    return start, other, face, turn


@njit(cache=True, nogil=True)
def face_components(F, n_vertices):
    """(ok, label (f,) int64, number of components) of the triangles F (f, 3): faces sharing
    an edge are connected (union-find; the edges bucketed by their lower vertex, a counting
    sort); ``ok`` False when some edge has one face or more than two. Components are
    numbered in the order of their first face (as scipy's ``connected_components`` numbers
    them)."""
    nf = F.shape[0]
    label = np.full(nf, -1, np.int64)
    start, other, face, _ = _edge_buckets(F, n_vertices)
    parent = np.arange(nf)
    for v in range(n_vertices):
        for i in range(start[v], start[v + 1]):
            n_same, mate = 0, -1
            for j in range(start[v], start[v + 1]):
                if other[j] == other[i]:
                    n_same += 1
                    if j != i:
                        mate = j
            if n_same != 2:
                return False, label, 0
            if mate > i:
                ra, rb = _root(parent, face[i]), _root(parent, face[mate])
                if ra < rb:
                    parent[rb] = ra
                elif rb < ra:
                    parent[ra] = rb
    n = 0
    for f in range(nf):  # a root is its component's first face (unions keep the smaller)
        r = _root(parent, f)
        if label[r] < 0:
            label[r] = n
            n += 1
        label[f] = label[r]
    return True, label, n


@njit(cache=True, nogil=True)
def closed_and_wound(F, n_vertices):
    """Whether the triangles F (f, 3) (no degenerate edge) are closed and consistently
    wound: every directed edge a->b occurs once and so does b->a (each edge in exactly two
    faces, on opposite turns). The edges bucketed by their lower vertex (a counting sort)."""
    start, other, _, turn = _edge_buckets(F, n_vertices)
    for v in range(n_vertices):
        for i in range(start[v], start[v + 1]):
            n_same, sum_turn = 0, 0
            for j in range(start[v], start[v + 1]):
                if other[j] == other[i]:
                    n_same += 1
                    sum_turn += turn[j]
            if n_same != 2 or sum_turn != 0:
                return False
    return True


@njit(cache=True, nogil=True)
def volume6(V, F):
    """Six times the signed volume of the triangles F (f, 3) of the vertices V (n, 3):
    sum over the faces of a . (b x c)."""
    s = 0.0
    for f in range(F.shape[0]):
        a, b, c = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
        s += a[0] * (b[1] * c[2] - b[2] * c[1])
        s += a[1] * (b[2] * c[0] - b[0] * c[2])
        s += a[2] * (b[0] * c[1] - b[1] * c[0])
    return s
