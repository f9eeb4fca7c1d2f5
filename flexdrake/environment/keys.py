"""Unique integer keys (voxels, edges, triangles) by sorting.

numpy 2.4's ``np.unique`` takes a hash-based path for integer arrays that is 10-100 times
slower than a sort here (0.9 s against 0.01 s for 1e6 keys; 25 s for 1.5e7), so the mesher uses
this sort-based equivalent.
"""

from __future__ import annotations

import numpy as np


def unique(keys, return_index=False, return_inverse=False, return_counts=False, first=True):
    """Like ``np.unique`` for a 1-D integer array: the sorted unique keys, then (as asked) the
    index of each key's first occurrence (with ``first=False``: of any one occurrence, by a
    faster unstable sort), the inverse map and the counts."""
    keys = np.asarray(keys).ravel()
    n = len(keys)
    if return_index or return_inverse:
        # Stable only when the first occurrences are asked for (it is 2.5 times slower).
        order = np.argsort(keys, kind="stable" if return_index and first else None)
        s = keys[order]
    else:
        order = None
        s = np.sort(keys)
    flag = np.ones(n, dtype=bool)
    if n > 1:
        flag[1:] = s[1:] != s[:-1]
    out = [s[flag]]
    if return_index:
        out.append(order[flag])
    if return_inverse:
        inverse = np.empty(n, dtype=np.intp)
        inverse[order] = np.cumsum(flag) - 1
        out.append(inverse)
    if return_counts:
        starts = np.flatnonzero(flag)
        out.append(np.diff(np.r_[starts, n]))
    return out[0] if len(out) == 1 else tuple(out)
