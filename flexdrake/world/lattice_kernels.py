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
