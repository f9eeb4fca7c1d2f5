"""The compiled (numba) weighted PCA of :func:`flexdrake.environment.pca.pca_normals`.

It replaces the numpy of the neighbourhoods' per-coordinate (c, k) float32 arrays (the
weights' sigma and exponents, three gathers of the neighbours' coordinates, their offsets,
the weighted offsets, their sums and six einsums: about fifteen (c, k) temporaries per
chunk) and of the closed-form eigenvectors' (c,) arrays with one loop per row and buffers
of k entries; only the weights' exp stays numpy's (in place). A chunk of 2 x 10^4 rows of
51 neighbours of a plant room (seed 1001): 36-42 ms of CPU in numpy, 15 ms with this
(measured on the shared machine, load 2.5).

The arithmetic is numpy's, operation for operation, so that the normals are the same to the
bit: float32 offsets, weights and products; row sums in numpy's pairwise order (eight
partial sums, then ((0 + 1) + (2 + 3)) + ((4 + 5) + (6 + 7)), then the rest; halves above
128 entries); the einsum dot products of two rows in the order of its baseline SIMD loop
(x86-64-v2: four lanes, blocks of 16 summed last to first, no fused multiply-add, then
(0 + 1) + (2 + 3)); the covariance entries and the eigenvectors in float64 (libm's pow,
acos and cos, as numpy's loops use them on x86-64). numba compiles on first use
(``cache=True``: once per machine).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: Entries summed in one block by numpy's pairwise summation (``PW_BLOCKSIZE``).
_PW_BLOCK = 128


@njit(cache=True, nogil=True, error_model="numpy")
def _block(x, s, n):
    """numpy's pairwise sum (float32) of ``x[s : s + n]``, n <= ``_PW_BLOCK``."""
    if n < 8:
        res = np.float32(-0.0)
        for i in range(s, s + n):
            res += x[i]
        return res
    a0, a1, a2, a3 = x[s], x[s + 1], x[s + 2], x[s + 3]
    a4, a5, a6, a7 = x[s + 4], x[s + 5], x[s + 6], x[s + 7]
    i = 8
    stop = n - n % 8
    while i < stop:
        a0 += x[s + i]
        a1 += x[s + i + 1]
        a2 += x[s + i + 2]
        a3 += x[s + i + 3]
        a4 += x[s + i + 4]
        a5 += x[s + i + 5]
        a6 += x[s + i + 6]
        a7 += x[s + i + 7]
        i += 8
    res = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))
    while i < n:
        res += x[s + i]
        i += 1
    return res


@njit(cache=True, nogil=True, error_model="numpy")
def _pairwise(x, n, frames, values):
    """numpy's pairwise sum (float32) of ``x[:n]``: blocks of at most ``_PW_BLOCK``, halves
    (rounded down to a multiple of 8) above, summed as the recursion would. ``frames``
    (d, 3) int64 and ``values`` (d,) float32 are scratch (d = 64 covers any n): the
    recursion unrolled, as numba's cache does not keep recursive functions."""
    if n <= _PW_BLOCK:
        return _block(x, 0, n)
    top = 0  # frames: start, length, state (0 new, 1 first half done, 2 both done)
    frames[0, 0], frames[0, 1], frames[0, 2] = 0, n, 0
    nv = 0
    while top >= 0:
        s, m, state = frames[top, 0], frames[top, 1], frames[top, 2]
        if m <= _PW_BLOCK:
            values[nv] = _block(x, s, m)
            nv += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if state == 0:
            frames[top, 2] = 1
            top += 1
            frames[top, 0], frames[top, 1], frames[top, 2] = s, half, 0
        elif state == 1:
            frames[top, 2] = 2
            top += 1
            frames[top, 0], frames[top, 1], frames[top, 2] = s + half, m - half, 0
        else:
            nv -= 1
            values[nv - 1] = values[nv - 1] + values[nv]
            top -= 1
    return values[0]


@njit(cache=True, nogil=True, error_model="numpy")
def _dot(x, y, n):
    """numpy's einsum ``"k,k->"`` (float32) of ``x[:n]``, ``y[:n]`` (module docstring): four
    lanes, the lanes past the end adding 0 * 0 (as its zero-filled loads do)."""
    zero = np.float32(0.0)
    a0 = a1 = a2 = a3 = zero
    j = 0
    while n - j >= 16:
        a0 = x[j] * y[j] + (
            x[j + 4] * y[j + 4] + (x[j + 8] * y[j + 8] + (x[j + 12] * y[j + 12] + a0))
        )
        a1 = x[j + 1] * y[j + 1] + (
            x[j + 5] * y[j + 5] + (x[j + 9] * y[j + 9] + (x[j + 13] * y[j + 13] + a1))
        )
        a2 = x[j + 2] * y[j + 2] + (
            x[j + 6] * y[j + 6] + (x[j + 10] * y[j + 10] + (x[j + 14] * y[j + 14] + a2))
        )
        a3 = x[j + 3] * y[j + 3] + (
            x[j + 7] * y[j + 7] + (x[j + 11] * y[j + 11] + (x[j + 15] * y[j + 15] + a3))
        )
        j += 16
    while j < n:
        a0 = x[j] * y[j] + a0
        a1 = (x[j + 1] * y[j + 1] if j + 1 < n else zero * zero) + a1
        a2 = (x[j + 2] * y[j + 2] if j + 2 < n else zero * zero) + a2
        a3 = (x[j + 3] * y[j + 3] if j + 3 < n else zero * zero) + a3
        j += 4
    return (a0 + a1) + (a2 + a3)


@njit(cache=True, nogil=True, error_model="numpy")
def gauss_exponents(d, drop, masked, out):
    """``out`` (c, k) float32 = -0.5 (d / sigma)^2 for the neighbour distances ``d`` (c, k)
    float32, metres, sigma the row's mean distance (at least 1e-12) over the entries not
    ``drop`` (c, k) bool (all of them unless ``masked``): the exponents of the Gaussian
    weights of :func:`covariances` (numpy's exp makes the weights, in place)."""
    c, k = d.shape
    buf = np.empty(k, dtype=np.float32)
    frames = np.empty((64, 3), dtype=np.int64)
    values = np.empty(64, dtype=np.float32)
    for r in range(c):
        if masked:
            cnt = 0
            for j in range(k):
                keep = not drop[r, j]
                buf[j] = d[r, j] * np.float32(keep)
                cnt += keep
            sigma = _pairwise(buf, k, frames, values) / np.float32(max(cnt, 1))
        else:
            sigma = _pairwise(d[r], k, frames, values) / np.float32(k)
        sigma = max(sigma, np.float32(1e-12))
        for j in range(k):
            t = d[r, j] / sigma
            out[r, j] = np.float32(-0.5) * (t * t)


@njit(cache=True, nogil=True, error_model="numpy")
def covariances(c0, c1, c2, rows, nb, w, drop, masked, out):
    """Weighted covariances of the neighbourhoods.

    c0, c1, c2 : (n,) float32, the points' coordinates (metres, relative to any origin)
    rows : (c,) int, the rows' own points; nb : (c, k) int, their neighbours
    w : (c, k) float32, the weights (not yet normalised; a row of zeros gives NaN)
    drop : (c, k) bool, entries that weigh nothing (used only when ``masked``)
    out : (6, c) float64, filled with the upper entries 00, 01, 02, 11, 12, 22 of
        sum_j w_j q_j q_j^T - m m^T, q_j the offsets of the neighbours from the row's point,
        w_j the weights over their sum, m = sum_j w_j q_j (pca.pca_normals)."""
    c, k = nb.shape
    wn = np.empty(k, dtype=np.float32)
    q = np.empty((3, k), dtype=np.float32)
    wq = np.empty((3, k), dtype=np.float32)
    mean = np.empty(3, dtype=np.float64)
    frames = np.empty((64, 3), dtype=np.int64)
    values = np.empty(64, dtype=np.float32)
    for r in range(c):
        for j in range(k):
            wn[j] = w[r, j] * np.float32(not drop[r, j]) if masked else w[r, j]
        ws = _pairwise(wn, k, frames, values)
        i0 = rows[r]
        x0, y0, z0 = c0[i0], c1[i0], c2[i0]
        for j in range(k):
            wn[j] = wn[j] / ws
            p = nb[r, j]
            q[0, j] = c0[p] - x0
            q[1, j] = c1[p] - y0
            q[2, j] = c2[p] - z0
            wq[0, j] = wn[j] * q[0, j]
            wq[1, j] = wn[j] * q[1, j]
            wq[2, j] = wn[j] * q[2, j]
        for a in range(3):
            mean[a] = np.float64(_pairwise(wq[a], k, frames, values))
        e = 0
        for a in range(3):
            for b in range(a, 3):
                out[e, r] = np.float64(_dot(wq[a], q[b], k)) - mean[a] * mean[b]
                e += 1


#: The phase of the smallest root in the trigonometric solution (as numpy evaluated it).
_THIRD_TURN = 2.0 * np.pi / 3.0


@njit(cache=True, nogil=True, error_model="numpy")
def _maximum(a, b):
    """numpy's ``maximum`` of two floats (NaN when either is)."""
    if np.isnan(a) or np.isnan(b):
        return a + b
    return a if a >= b else b


@njit(cache=True, nogil=True, error_model="numpy")
def smallest_eigenvectors(c, vec, planarity):
    """``pca.smallest_eigenvector`` of the matrices whose upper entries are the columns of
    ``c`` (6, m) float64: unit eigenvectors ``vec`` (m, 3) and eigenvalue over trace
    ``planarity`` (m,), filled in place; its float64 arithmetic in its order (libm's pow,
    acos, cos, as numpy's on x86-64), no (m,) temporaries."""
    for r in range(c.shape[1]):
        a00, a01, a02, a11, a12, a22 = c[0, r], c[1, r], c[2, r], c[3, r], c[4, r], c[5, r]
        q = (a00 + a11 + a22) / 3.0
        p1 = a01 * a01 + a02 * a02 + a12 * a12
        b00, b11, b22 = a00 - q, a11 - q, a22 - q
        p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
        safe = p if p > 0 else 1.0
        det = (
            b00 * (b11 * b22 - a12 * a12)
            - a01 * (a01 * b22 - a12 * a02)
            + a02 * (a01 * a12 - b11 * a02)
        ) / math.pow(safe, 3.0)
        h = det / 2.0
        if h < -1.0:
            h = -1.0
        elif h > 1.0:
            h = 1.0
        phi = math.acos(h) / 3.0
        lam = q + 2.0 * p * math.cos(phi + _THIRD_TURN) if p > 0 else q
        d0, d1, d2 = a00 - lam, a11 - lam, a22 - lam
        x0, y0, z0 = a01 * a12 - a02 * d1, a02 * a01 - d0 * a12, d0 * d1 - a01 * a01
        x1, y1, z1 = a01 * d2 - a02 * a12, a02 * a02 - d0 * d2, d0 * a12 - a01 * a02
        x2, y2, z2 = d1 * d2 - a12 * a12, a12 * a02 - a01 * d2, a01 * a12 - d1 * a02
        n0 = x0 * x0 + y0 * y0 + z0 * z0
        n1 = x1 * x1 + y1 * y1 + z1 * z1
        n2 = x2 * x2 + y2 * y2 + z2 * z2
        x, y, z, nn = x0, y0, z0, n0
        if n1 > n0:
            x, y, z, nn = x1, y1, z1, n1
        if n2 > _maximum(n0, n1):
            x, y, z, nn = x2, y2, z2, n2
        size = np.sqrt(nn)
        if size > 0:
            vec[r, 0], vec[r, 1], vec[r, 2] = x / size, y / size, z / size
        else:  # isotropic or degenerate: any unit vector
            vec[r, 0], vec[r, 1], vec[r, 2] = 0.0, 0.0, 1.0
        planarity[r] = _maximum(lam, 0.0) / _maximum(a00 + a11 + a22, 1e-30)
