"""The compiled (numba) tests of which neighbours lie on their row's sheet: whose normals
agree with the row's (:mod:`.sheets`, :func:`.prepare.outlier_mask`), and from whose plane
the row's point lies off (:func:`off_plane_mask`, for ``prepare._other_side_normals``).

It replaces ``np.abs(np.einsum("cj,ckj->ck", normals[rows], normals[nb])) >= cos_min``,
which made two (c, k, 3) gathers and a (c, k) temporary for every row: one loop per row,
no temporaries (a plant room's 5.6 x 10^5 points, 24 neighbours each: 0.58 s of CPU in
numpy, 0.035 s compiled). The dot product is summed in einsum's order,
(x0 y0 + x2 y2) + x1 y1 (float64), so the same neighbours agree.
numba compiles on first use (``cache=True``: once per machine).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexdrake.environment.compiled_pca import _pairwise


@njit(cache=True, nogil=True)
def _dot(normals, i, q):
    return (normals[i, 0] * normals[q, 0] + normals[i, 2] * normals[q, 2]) + normals[
        i, 1
    ] * normals[q, 1]


@njit(cache=True, nogil=True)
def agree_count(normals, rows, nb, cos_min, out):
    """``out[r]`` = how many of the neighbours ``nb[r]`` (c, k) of point ``rows[r]`` (c,)
    have a unit normal (``normals`` (n, 3) float64) within the angle whose cosine is
    ``cos_min`` of the row's, unsigned (|dot| >= ``cos_min``)."""
    for r in range(nb.shape[0]):
        i = rows[r]
        cnt = 0
        for j in range(nb.shape[1]):
            if abs(_dot(normals, i, nb[r, j])) >= cos_min:
                cnt += 1
        out[r] = cnt


@njit(cache=True, nogil=True)
def agree_mask(normals, rows, nb, cos_min, out):
    """``out[r, j]`` (c, k) bool: neighbour ``nb[r, j]`` agrees with point ``rows[r]``
    (:func:`agree_count`)."""
    for r in range(nb.shape[0]):
        i = rows[r]
        for j in range(nb.shape[1]):
            out[r, j] = abs(_dot(normals, i, nb[r, j])) >= cos_min


def agreeing(normals: np.ndarray, rows: np.ndarray, nb: np.ndarray, cos_min: float) -> np.ndarray:
    """(c, k) bool mask of :func:`agree_mask` for ``rows`` (c,) and ``nb`` (c, k) int."""
    out = np.empty(nb.shape, dtype=bool)
    agree_mask(normals, rows, nb, float(cos_min), out)
    return out


def agreeing_count(normals: np.ndarray, rows: np.ndarray, nb: np.ndarray, cos_min: float):
    """(c,) int64 counts of :func:`agree_count` for ``rows`` (c,) and ``nb`` (c, k) int."""
    out = np.empty(len(nb), dtype=np.int64)
    agree_count(normals, rows, nb, float(cos_min), out)
    return out


@njit(cache=True, nogil=True)
def off_plane_mask(c0, c1, c2, normals, rows, nb, trusted, ratio2, off2, out):
    """``out[r, j]`` (c, k) bool: neighbour q = ``nb[r, j]`` is ``trusted`` ((n,) bool) and
    the point p = ``rows[r]`` lies off q's tangent plane (unit ``normals`` (n, 3) float64,
    unsigned) by z with z^2 > ``ratio2`` |p - q|^2 or z^2 > ``off2`` (float32 squares;
    ``off2`` < 0: no such test). ``c0``, ``c1``, ``c2`` (n,) float32 are the coordinates.

    The float32 arithmetic of the numpy it replaces (``prepare._off_plane``), in its order:
    offsets p - q, |p - q|^2 = (x^2 + y^2) + z^2, z = (x n0 + y n1) + z n2."""
    for r in range(nb.shape[0]):
        i = rows[r]
        px, py, pz = c0[i], c1[i], c2[i]
        for j in range(nb.shape[1]):
            q = nb[r, j]
            if not trusted[q]:
                out[r, j] = False
                continue
            x, y, z = px - c0[q], py - c1[q], pz - c2[q]
            d2 = (x * x + y * y) + z * z
            h = (x * np.float32(normals[q, 0]) + y * np.float32(normals[q, 1])) + z * np.float32(
                normals[q, 2]
            )
            h2 = h * h
            out[r, j] = h2 > ratio2 * d2 or (off2 >= 0 and h2 > off2)


@njit(cache=True, nogil=True)
def agreeing_median(values, normals, rows, nb, cos_min, use_normals, out):
    """``out[r]`` = the median of the finite ``values[nb[r, j]]`` ((n,) float64) over the
    neighbours ``nb`` (c, k) of point ``rows[r]`` that agree with it (:func:`agree_count`;
    all of them when none does, or without ``use_normals``); NaN when none is finite.

    It replaces ``prepare._local_median`` of the masked (c, k) gathers (a sort of every
    row, numpy's nanmedian for rows with a gap): the middle value, or half the sum of the
    two middle ones, as numpy's."""
    k = nb.shape[1]
    v = np.empty(k)
    ok = np.empty(k, dtype=np.bool_)
    for r in range(nb.shape[0]):
        i = rows[r]
        anyone = False
        for j in range(k):
            ok[j] = (not use_normals) or abs(_dot(normals, i, nb[r, j])) >= cos_min
            anyone |= ok[j]
        m = 0
        for j in range(k):
            x = values[nb[r, j]]
            if (ok[j] or not anyone) and np.isfinite(x):
                # Insertion into the sorted v[:m].
                t = m
                while t > 0 and v[t - 1] > x:
                    v[t] = v[t - 1]
                    t -= 1
                v[t] = x
                m += 1
        out[r] = 0.5 * (v[(m - 1) // 2] + v[m // 2]) if m > 0 else np.nan


@njit(cache=True, nogil=True)
def face_viewpoints(points, normals, viewpoints, out):
    """``out`` (n, 3) = ``normals`` (n, 3) flipped where they point away from the row's
    viewpoint (``viewpoints`` (n, 3); the centre of the points' bounding box for rows with
    a non-finite one): dot(n, v - p) < 0, summed as numpy's einsum (:func:`_dot`'s order).
    Returns the rows that used the centre. Replaces ``prepare.orient_normals``' numpy (a
    copy of the viewpoints, their offsets, a (n, 3) ``where``, the box by axis)."""
    fallback = np.zeros(3)
    for i in range(points.shape[0]):
        if not np.isfinite(viewpoints[i]).all():
            for a in range(3):
                lo, hi = points[0, a], points[0, a]
                for j in range(points.shape[0]):
                    lo, hi = min(lo, points[j, a]), max(hi, points[j, a])
                fallback[a] = 0.5 * (lo + hi)
            break
    used = 0
    for i in range(points.shape[0]):
        v0, v1, v2 = viewpoints[i, 0], viewpoints[i, 1], viewpoints[i, 2]
        if not (np.isfinite(v0) and np.isfinite(v1) and np.isfinite(v2)):
            v0, v1, v2 = fallback[0], fallback[1], fallback[2]
            used += 1
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        dot = (n0 * (v0 - points[i, 0]) + n2 * (v2 - points[i, 2])) + n1 * (v1 - points[i, 1])
        if dot < 0:
            out[i, 0], out[i, 1], out[i, 2] = -n0, -n1, -n2
        else:
            out[i, 0], out[i, 1], out[i, 2] = n0, n1, n2
    return used


@njit(cache=True, nogil=True)
def neighbour_means(dist, k, out):
    """``out[r]`` (n,) float64 = the mean of the finite ones of ``dist[r, :k]`` ((n, >= k)
    float32 or float64, metres; inf when none is): their sum in numpy's pairwise order over
    the row with the others as 0 (``compiled_pca._pairwise``, in ``dist``'s type), over
    their count in float64, as ``prepare.outlier_mask``'s numpy did."""
    buf = np.empty(k, dtype=dist.dtype)
    frames = np.empty((64, 3), dtype=np.int64)
    values = np.empty(64, dtype=dist.dtype)
    for r in range(dist.shape[0]):
        cnt = 0
        for j in range(k):
            x = dist[r, j]
            if np.isfinite(x):
                buf[j] = x
                cnt += 1
            else:
                buf[j] = 0.0
        total = _pairwise(buf, k, frames, values)
        out[r] = np.float64(total) / cnt if cnt > 0 else np.inf
