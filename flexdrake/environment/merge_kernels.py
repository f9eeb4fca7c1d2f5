"""The compiled (numba) loops of the merge stage (:mod:`flexdrake.environment.merge`).

They replace numpy steps that paid gathers into (k, 3) temporaries or many small array calls
per planar tile, with the same arithmetic, so the merged mesh is the same:

- :func:`close_pairs`, :func:`inside_mean`: the normal agreements of ``planar_regions``
  (``np.einsum("ij,ij->i", ...)`` over gathered rows; numpy 2.4 sums the three products
  as (x0 y0 + x2 y2) + x1 y1, and so do these);
- :func:`components`: scipy's ``connected_components`` of the face-adjacency pairs by
  union-find, labelled as scipy labels them (in the order of each component's smallest face);
- :func:`boundary_half_edges`, :func:`pinch_rounds`, :func:`boundary_loops`: a tile's
  unmatched half-edges (net counts in a hash table, no sort of every edge), its pinch
  vertices and its loops (as ``fill.boundary_loops`` walks them), each one loop instead of
  a dozen numpy calls;
- :func:`projected_areas`: the signed areas of faces projected on a plane
  (``np.cross`` then ``np.einsum("ij,j->i", ...)``).

Measured on room 1001 (10^6 points, 2 shared cores, load 3-4): the merge stage 2.2-2.9 s
of CPU with numpy, 0.9-1.3 s with these. numba compiles on first use (``cache=True``: once
per machine, some 12 s for this module, then loaded from ``__pycache__``); ``nogil`` lets
tiles run side by side in :func:`flexdrake.environment.triangulate.parallel_map` threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: 2**64 / golden ratio as a signed int64 (0x9E3779B97F4A7C15), the hash multiplier.
_GOLDEN = np.int64(-7046029254386353131)


@njit(cache=True, nogil=True, inline="always")
def _dot3(x0, x1, x2, y0, y1, y2):
    """x . y summed as numpy 2.4's einsum sums three products."""
    return (x0 * y0 + x2 * y2) + x1 * y1


@njit(cache=True, nogil=True)
def close_pairs(a, b, fn, geo, cos_n):
    """(k,) bool: faces a[i], b[i] have smoothed normals ``fn`` (f, 3) or geometric ones
    ``geo`` (f, 3) whose dot product is at least ``cos_n``."""
    out = np.empty(a.shape[0], dtype=np.bool_)
    for i in range(a.shape[0]):
        p, q = a[i], b[i]
        d = _dot3(fn[p, 0], fn[p, 1], fn[p, 2], fn[q, 0], fn[q, 1], fn[q, 2])
        if d >= cos_n:
            out[i] = True
            continue
        d = _dot3(geo[p, 0], geo[p, 1], geo[p, 2], geo[q, 0], geo[q, 1], geo[q, 2])
        out[i] = d >= cos_n
    return out


@njit(cache=True, nogil=True)
def inside_mean(fn, geo, mean, labels, cos_n):
    """(f,) bool: face i's smoothed or geometric normal (``fn``, ``geo`` (f, 3)) has a dot
    product of at least ``cos_n`` with its region's mean normal ``mean[labels[i]]``."""
    out = np.empty(fn.shape[0], dtype=np.bool_)
    for i in range(fn.shape[0]):
        m0, m1, m2 = mean[labels[i], 0], mean[labels[i], 1], mean[labels[i], 2]
        d = _dot3(fn[i, 0], fn[i, 1], fn[i, 2], m0, m1, m2)
        if d >= cos_n:
            out[i] = True
            continue
        out[i] = _dot3(geo[i, 0], geo[i, 1], geo[i, 2], m0, m1, m2) >= cos_n
    return out


@njit(cache=True, nogil=True)
def _root(parent, v):
    while parent[v] != v:
        parent[v] = parent[parent[v]]
        v = parent[v]
    return v


@njit(cache=True, nogil=True)
def components(a, b, n):
    """(n,) int64 labels of the connected components of the undirected graph on nodes
    0 .. n-1 with edges (a[i], b[i]), numbered in the order of their smallest node (as
    ``scipy.sparse.csgraph.connected_components`` numbers them)."""
    parent = np.arange(n)
    for i in range(a.shape[0]):
        ra, rb = _root(parent, a[i]), _root(parent, b[i])
        if ra != rb:
            if ra < rb:
                parent[rb] = ra
            else:
                parent[ra] = rb
    labels = np.full(n, -1, dtype=np.int64)
    k = 0
    for v in range(n):
        r = _root(parent, v)
        if labels[r] < 0:
            labels[r] = k
            k += 1
        labels[v] = labels[r]
    return labels


@njit(cache=True, nogil=True)
def _table(m):
    """An empty open-addressing table for ``m`` int64 keys (keys -1: free; load <= 1/2)."""
    cap = 16
    while cap < 2 * m:
        cap <<= 1
    return np.full(cap, -1, dtype=np.int64)


@njit(cache=True, nogil=True)
def _slot(table, key):
    """The slot of ``key`` (>= 0) in ``table``: where it is, else the free one to put it."""
    mask = table.shape[0] - 1
    h = (key * _GOLDEN >> 17) & mask  # Fibonacci hashing (int64 products wrap)
    while table[h] != key and table[h] != -1:
        h = (h + 1) & mask
    return h


@njit(cache=True, nogil=True)
def _edge_table(faces, skip):
    """The undirected edges of the faces (f, 3) not ``skip`` in a hash table: (table, the
    keys min * n + max or -1; net, the number of half-edges min -> max less max -> min;
    slots (f, 3), the slot of each face's edge j -> j + 1 (-1 when skipped); n)."""
    f = faces.shape[0]
    n = 0
    for i in range(f):
        if not skip[i]:
            for j in range(3):
                n = max(n, faces[i, j] + 1)
    table = _table(3 * f)
    net = np.zeros(table.shape[0], dtype=np.int64)
    slots = np.full((f, 3), -1, dtype=np.int64)
    for i in range(f):
        if skip[i]:
            continue
        for j in range(3):
            s, t = faces[i, j], faces[i, (j + 1) % 3]
            key = min(s, t) * n + max(s, t)
            h = _slot(table, key)
            table[h] = key
            net[h] += 1 if s < t else -1
            slots[i, j] = h
    return table, net, slots, n


@njit(cache=True, nogil=True)
def _unmatched(table, net, n):
    """The directed edges (e, 2) of the table's entries with a net count, ordered by key,
    each repeated |net| times, from min to max when net > 0."""
    k = 0
    for h in range(table.shape[0]):
        if table[h] >= 0 and net[h] != 0:
            k += 1
    keys = np.empty(k, dtype=np.int64)
    nets = np.empty(k, dtype=np.int64)
    k = 0
    for h in range(table.shape[0]):
        if table[h] >= 0 and net[h] != 0:
            keys[k], nets[k] = table[h], net[h]
            k += 1
    order = np.argsort(keys)
    e = 0
    for i in range(k):
        e += abs(nets[i])
    out = np.empty((e, 2), dtype=np.int64)
    e = 0
    for i in order:
        lo, hi = keys[i] // n, keys[i] % n
        for _ in range(abs(nets[i])):
            if nets[i] > 0:
                out[e, 0], out[e, 1] = lo, hi
            else:
                out[e, 0], out[e, 1] = hi, lo
            e += 1
    return out


@njit(cache=True, nogil=True)
def boundary_half_edges(faces, skip):
    """Directed edges (e, 2) int64 of the faces (f, 3) not ``skip`` left unmatched by an
    opposite half-edge, ordered by (min, max) vertex, an edge repeated as often as it is
    unmatched (``merge._boundary_half_edges`` of main 6a8cf4b). The net count of each
    undirected edge in a hash table; only the unmatched ones are sorted."""
    table, net, _, n = _edge_table(faces, skip)
    return _unmatched(table, net, n)


@njit(cache=True, nogil=True)
def pinch_rounds(faces, rounds):
    """Rounds (at most ``rounds``) of leaving out of a tile the faces (f, 3) at its pinch
    vertices (where two of its boundary half-edges start). Returns (stay (f,) bool, the
    faces left out; boundary (e, 2) int64, :func:`boundary_half_edges` of the others;
    settled: no pinch is left, else the boundary is empty). The edge table is built once
    and the faces left out are taken off it."""
    f = faces.shape[0]
    stay = np.zeros(f, dtype=np.bool_)
    table, net, slots, n = _edge_table(faces, stay)
    for _ in range(rounds):
        boundary = _unmatched(table, net, n)
        starts = np.sort(boundary[:, 0])
        pinch = np.empty(starts.shape[0], dtype=np.int64)
        k = 0
        for v in range(1, starts.shape[0]):
            if starts[v] == starts[v - 1] and (k == 0 or pinch[k - 1] != starts[v]):
                pinch[k] = starts[v]
                k += 1
        if k == 0:
            return stay, boundary, True
        pinch = pinch[:k]
        for i in range(f):
            if stay[i]:
                continue
            hit = False
            for j in range(3):
                at = np.searchsorted(pinch, faces[i, j])
                hit |= at < k and pinch[at] == faces[i, j]
            if hit:
                stay[i] = True
                for j in range(3):
                    net[slots[i, j]] -= 1 if faces[i, j] < faces[i, (j + 1) % 3] else -1
    return stay, np.empty((0, 2), dtype=np.int64), False


@njit(cache=True, nogil=True)
def count_distinct(values):
    """The number of distinct entries of an array of non-negative integers (any shape)."""
    v = values.ravel()
    table = _table(v.shape[0])
    k = 0
    for x in v:
        h = _slot(table, x)
        if table[h] < 0:
            table[h] = x
            k += 1
    return k


@njit(cache=True, nogil=True)
def boundary_loops(directed):
    """The loops of directed boundary edges (e, 2) as ``fill.boundary_loops`` walks them
    (without ``max_edges``): (vertices (l,) int64 of the closed loops one after another,
    their lengths (k,) int64, every chain closed). A vertex's outgoing edges are taken last
    first; the loops start at the vertices in the order they first start an edge."""
    e = directed.shape[0]
    # Local vertex numbers (the sorted distinct vertices) keep the tables small.
    ids = np.unique(directed.ravel())
    n = ids.shape[0]
    d = np.empty((e, 2), dtype=np.int64)
    for i in range(e):
        d[i, 0] = np.searchsorted(ids, directed[i, 0])
        d[i, 1] = np.searchsorted(ids, directed[i, 1])
    # Outgoing edges per start vertex, in input order (a CSR of the starts).
    deg = np.zeros(n + 1, dtype=np.int64)
    for i in range(e):
        deg[d[i, 0] + 1] += 1
    head = np.cumsum(deg)
    left = np.zeros(n, dtype=np.int64)  # outgoing edges not taken yet
    nxt = np.empty(e, dtype=np.int64)
    fill = head[:-1].copy()
    for i in range(e):
        s = d[i, 0]
        nxt[fill[s]] = d[i, 1]
        fill[s] += 1
        left[s] += 1
    first = np.empty(e, dtype=np.int64)  # the start vertices in order of first appearance
    seen = np.zeros(n, dtype=np.bool_)
    nf = 0
    for i in range(e):
        s = d[i, 0]
        if not seen[s]:
            seen[s] = True
            first[nf] = s
            nf += 1
    verts = np.empty(e, dtype=np.int64)
    lens = np.empty(e, dtype=np.int64)
    nv, nl = 0, 0
    closed = True
    for i in range(nf):
        v0 = first[i]
        while left[v0] > 0:
            left[v0] -= 1
            v = nxt[head[v0] + left[v0]]
            start = nv
            verts[nv] = v0
            nv += 1
            while v != v0 and left[v] > 0:
                verts[nv] = v
                nv += 1
                left[v] -= 1
                v = nxt[head[v] + left[v]]
            if v == v0:
                lens[nl] = nv - start
                nl += 1
            else:
                closed = False
                nv = start
    return ids[verts[:nv]], lens[:nl], closed


@njit(cache=True, nogil=True)
def projected_areas(vertices, faces, normal):
    """(f,) float64 signed areas (m^2) of faces (f, 3) projected on the plane of unit
    ``normal`` (3,): ``np.einsum("ij,j->i", np.cross(b - a, c - a), normal) * 0.5``."""
    out = np.empty(faces.shape[0], dtype=np.float64)
    n0, n1, n2 = normal[0], normal[1], normal[2]
    for i in range(faces.shape[0]):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        u0 = vertices[b, 0] - vertices[a, 0]
        u1 = vertices[b, 1] - vertices[a, 1]
        u2 = vertices[b, 2] - vertices[a, 2]
        v0 = vertices[c, 0] - vertices[a, 0]
        v1 = vertices[c, 1] - vertices[a, 1]
        v2 = vertices[c, 2] - vertices[a, 2]
        c0 = u1 * v2 - u2 * v1
        c1 = u2 * v0 - u0 * v2
        c2 = u0 * v1 - u1 * v0
        out[i] = _dot3(c0, c1, c2, n0, n1, n2) * 0.5
    return out


@njit(cache=True, nogil=True)
def region_sums(labels, fn, area, nl):
    """(nl, 3) float64: per label the sum of ``fn * area`` (f, 3) x (f,) over its faces, in
    face order (``np.bincount(labels, weights=fn[:, i] * area)`` for each i)."""
    out = np.zeros((nl, 3), dtype=np.float64)
    for i in range(labels.shape[0]):
        r = labels[i]
        out[r, 0] += fn[i, 0] * area[i]
        out[r, 1] += fn[i, 1] * area[i]
        out[r, 2] += fn[i, 2] * area[i]
    return out


@njit(cache=True, nogil=True)
def face_normals(vertices, faces):
    """Unit normals (f, 3) and areas (f,) (m^2) of faces (f, 3), float64 as
    ``merge.face_normals`` computed them with numpy columns (a normal of length 0 stays 0)."""
    f = faces.shape[0]
    c = np.empty((f, 3), dtype=np.float64)
    area = np.empty(f, dtype=np.float64)
    for i in range(f):
        a, b, d = faces[i, 0], faces[i, 1], faces[i, 2]
        x0, y0, z0 = vertices[a, 0], vertices[a, 1], vertices[a, 2]
        ux, uy, uz = vertices[b, 0] - x0, vertices[b, 1] - y0, vertices[b, 2] - z0
        vx, vy, vz = vertices[d, 0] - x0, vertices[d, 1] - y0, vertices[d, 2] - z0
        # In the vertices' type, then float64 (numpy's columns went into a float64 array).
        c0 = np.float64(uy * vz - uz * vy)
        c1 = np.float64(uz * vx - ux * vz)
        c2 = np.float64(ux * vy - uy * vx)
        norm = np.sqrt(c0**2 + c1**2 + c2**2)
        m = max(norm, 1e-300)
        c[i, 0], c[i, 1], c[i, 2] = c0 / m, c1 / m, c2 / m
        area[i] = 0.5 * norm
    return c, area


@njit(cache=True, nogil=True)
def smooth_face_normals(faces, vertex_normals, geometric):
    """``merge.smooth_face_normals``: (f, 3) float64 means of the vertices' normals, signed
    like ``geometric`` (f, 3), scaled as numpy scaled them (one factor sign / length)."""
    f = faces.shape[0]
    n = np.empty((f, 3), dtype=np.float64)
    for i in range(f):
        a, b, d = faces[i, 0], faces[i, 1], faces[i, 2]
        for k in range(3):
            n[i, k] = vertex_normals[a, k] + vertex_normals[b, k] + vertex_normals[d, k]
        size = np.sqrt(n[i, 0] ** 2 + n[i, 1] ** 2 + n[i, 2] ** 2)
        dot = n[i, 0] * geometric[i, 0] + n[i, 1] * geometric[i, 1] + n[i, 2] * geometric[i, 2]
        s = (-1.0 if dot < 0 else 1.0) / max(size, 1e-300)
        n[i, 0] *= s
        n[i, 1] *= s
        n[i, 2] *= s
    return n


@njit(cache=True, nogil=True)
def centroids(vertices, faces):
    """(f, 3) float64 face centroids of float64 ``vertices``, (v0 + v1 + v2) / 3 per
    coordinate."""
    f = faces.shape[0]
    out = np.empty((f, 3), dtype=np.float64)
    for i in range(f):
        for k in range(3):
            s = vertices[faces[i, 0], k] + vertices[faces[i, 1], k] + vertices[faces[i, 2], k]
            out[i, k] = s / 3.0
    return out
