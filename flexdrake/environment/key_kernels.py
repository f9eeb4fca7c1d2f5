"""Compiled (numba) passes over integer keys for :mod:`flexdrake.environment.keys` and the
triangle keys of :mod:`flexdrake.environment.triangulate`.

Each replaces a chain of whole-array numpy passes (flags, cumulative sums, scatters, minimum
and maximum of columns) by one loop; the sorts stay numpy's. Integer arithmetic only, so the
results are the numpy chain's exactly. numba compiles on first use (``cache=True``: once per
machine, then loaded from ``__pycache__``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def runs(s, order, with_inverse):
    """The runs of equal entries of a sorted 1-D array ``s`` (n,): (starts (u,) int64, the
    first position of each run; inverse (n,) intp, the run of entry ``order[i]`` at
    ``inverse[order[i]]`` (``order`` (n,) the sort's order), empty without
    ``with_inverse``)."""
    n = s.shape[0]
    starts = np.empty(n, dtype=np.int64)
    inverse = np.empty(n if with_inverse else 0, dtype=np.intp)
    u = 0
    for i in range(n):
        if i == 0 or s[i] != s[i - 1]:
            starts[u] = i
            u += 1
        if with_inverse:
            inverse[order[i]] = u - 1
    return starts[:u], inverse


@njit(cache=True, nogil=True)
def triple_keys(faces, bits):
    """(f,) int64 keys of faces (f, 3) as unordered vertex triples: the smallest index
    shifted by 2 ``bits``, the middle one by ``bits``, the largest (indices below
    2**``bits``)."""
    f = faces.shape[0]
    out = np.empty(f, dtype=np.int64)
    for i in range(f):
        a, b, c = np.int64(faces[i, 0]), np.int64(faces[i, 1]), np.int64(faces[i, 2])
        lo = min(min(a, b), c)
        hi = max(max(a, b), c)
        out[i] = (lo << (2 * bits)) | ((a + b + c - lo - hi) << bits) | hi
    return out


@njit(cache=True, nogil=True)
def faces_over(inverse, counts, f, most):
    """(f,) bool: faces with an edge shared by more than ``most`` faces, for edge entries
    ``e`` (3f,) of face ``e % f`` with edge ``inverse[e]`` of ``counts[inverse[e]]`` faces."""
    out = np.zeros(f, dtype=np.bool_)
    for e in range(inverse.shape[0]):
        if counts[inverse[e]] > most:
            out[e % f] = True
    return out
