"""The compiled (numba) test of which neighbours' normals agree with their row's, used by
:mod:`.sheets` and :func:`.prepare.outlier_mask`.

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
