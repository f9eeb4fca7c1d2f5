"""Integer keys (voxels, edges, triangles): sorting, unique keys, edge keys.

numpy 2.4's ``np.unique`` takes a hash-based path for integer arrays that is 10-100 times
slower than a sort here (0.9 s against 0.01 s for 1e6 keys; 25 s for 1.5e7), so the mesher uses
this sort-based equivalent. Its argsort packs each key with its index into one int64 when they
fit in 63 bits and sorts values (numpy's vectorised sort), 3 times faster than an unstable
``np.argsort`` and 6 times faster than a stable one on 3.6e6 edge keys; that is why edge keys
are ``min * n + max`` (about 40 bits for 5e5 vertices) rather than ``min << 32 | max``.
"""

from __future__ import annotations

import numpy as np


def index_bound(*arrays: np.ndarray) -> int:
    """One more than the largest index in ``arrays`` (1 when they are all empty): the ``n``
    of :func:`edge_keys` when the vertex count is not at hand."""
    return max((int(a.max()) for a in arrays if len(a)), default=0) + 1


def face_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The start and the end vertex (3f,) int64 each of the edges of faces (f, 3), edge
    (0 -> 1) of every face first, then (1 -> 2), then (2 -> 0): edge ``i`` belongs to face
    ``i % f``. By columns (fancy indexing of (f, 2) pairs is 3 times slower)."""
    f = np.asarray(faces, dtype=np.int64)
    a = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    b = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    return a, b


def edge_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """(e,) int64 keys of the undirected edges {a[i], b[i]} between vertices below ``n``."""
    a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
    return np.minimum(a, b) * n + np.maximum(a, b)


def half_edge_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """(e,) int64 keys of the directed edges a[i] -> b[i] between vertices below ``n``."""
    return np.asarray(a, dtype=np.int64) * n + np.asarray(b, dtype=np.int64)


def sort_with_order(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(order, sorted keys) of a 1-D integer array; the order is stable (ties keep their
    input order). One sort of packed (key - min, index) values when they fit in 63 bits,
    else a stable ``np.argsort``."""
    keys = np.asarray(keys).ravel()
    n = len(keys)
    if n < 2:
        return np.arange(n), keys.copy()
    if keys.dtype.kind == "i" or (keys.dtype.kind == "u" and keys.dtype.itemsize < 8):
        k = keys.astype(np.int64, copy=False)
        lo = int(k.min())
        bits = (int(k.max()) - lo).bit_length()
        ib = (n - 1).bit_length()
        if bits + ib <= 63:
            packed = k - lo if lo else k.copy()
            packed <<= ib
            packed |= np.arange(n, dtype=np.int64)
            packed.sort()
            order = packed & ((1 << ib) - 1)
            packed >>= ib
            if lo:
                packed += lo
            return order, packed.astype(keys.dtype, copy=False)
    order = np.argsort(keys, kind="stable")
    return order, keys[order]


def argsort(keys: np.ndarray) -> np.ndarray:
    """Stable argsort of a 1-D integer array (see :func:`sort_with_order`)."""
    return sort_with_order(keys)[0]


def unique(keys, return_index=False, return_inverse=False, return_counts=False):
    """Like ``np.unique`` for a 1-D integer array: the sorted unique keys, then (as asked) the
    index of each key's first occurrence, the inverse map and the counts. After the sort, one
    compiled pass (:func:`flexdrake.environment.key_kernels.runs`) finds the runs."""
    from flexdrake.environment.key_kernels import runs

    keys = np.asarray(keys).ravel()
    n = len(keys)
    if return_index or return_inverse:
        order, s = sort_with_order(keys)
    else:
        order = None
        s = np.sort(keys)
    starts, inverse = runs(
        s, np.empty(0, dtype=np.intp) if order is None else order, return_inverse
    )
    out = [s[starts]]
    if return_index:
        out.append(order[starts])
    if return_inverse:
        out.append(inverse)
    if return_counts:
        out.append(np.diff(np.r_[starts, n]))
    return out[0] if len(out) == 1 else tuple(out)
