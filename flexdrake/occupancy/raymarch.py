"""How far a no-return ray may clear: marched through a dense grid of the returns.

A no-return ray clears space up to the first voxel that holds a return (a dropout on a wall
must not clear the room behind it). OctoMap's ``castRay`` answers that one ray at a time in
Python; here all rays are sampled at once (numpy) against the voxels holding a return,
grown by one voxel, which makes the answer conservative: see :func:`march`.
"""

from __future__ import annotations

import math

import numpy as np


def hit_grid(keys: np.ndarray | None, resolution_m: float, max_voxels: int):
    """(origin (3,) m, grid (a, b, c) bool): the voxels of ``keys`` ((k, 3) int, voxel
    indices floor(p / resolution_m) of the returns; repeats allowed) grown by one voxel
    (26-neighbourhood); None without keys or when the box exceeds ``max_voxels``."""
    from scipy import ndimage

    if keys is None or len(keys) == 0:
        return None
    K = np.asarray(keys, np.int64)
    k_lo = K.min(axis=0) - 2
    dims = K.max(axis=0) - k_lo + 3
    if int(np.prod(dims)) > max_voxels:
        return None
    g = np.zeros(tuple(int(v) for v in dims), bool)
    g[tuple((K - k_lo).T)] = True
    g = ndimage.binary_dilation(g, structure=np.ones((3, 3, 3), bool))
    return k_lo * float(resolution_m), g


def march(hit, resolution_m, s, D, reach, limit, cap=None) -> np.ndarray:
    """(m,) float, m: how far each ray (station ``s`` (3,) m, unit directions ``D`` (m, 3))
    may clear: up to ``limit`` (and ``cap`` (m,) when given), and short of the first sample
    in the grown grid ``hit`` (from :func:`hit_grid`), less a voxel and a half diagonal.

    Rays are sampled every half voxel up to ``reach``: a ray that enters a voxel holding a
    return has a sample within half a voxel of its entry point, which lies in that voxel or
    a neighbour, so it is caught no later than its entry (OctoMap's castRay rule, here
    conservative: about two voxels shorter, median)."""
    origin, g = hit
    r = float(resolution_m)
    s = np.asarray(s, float).reshape(3)
    D = np.asarray(D, float).reshape(-1, 3)
    back = r * (0.5 * math.sqrt(3) + 1.0)
    out = np.full(len(D), float(limit))
    if cap is not None:
        out = np.minimum(out, cap)
    # march each ray only as far as it could clear: sorted by that, in chunks
    need = np.minimum(out + back + r, reach)
    order = np.argsort(need)
    flat = g.ravel()
    nx, ny, nz = g.shape
    half = 0.5 * r
    for a in range(0, len(D), 8192):
        idx = order[a : a + 8192]
        if need[idx[-1]] <= 0:
            continue
        ts = np.arange(0.0, need[idx[-1]] + half, half)
        P = (s - origin)[None, None, :] + D[idx, None, :] * ts[None, :, None]
        ijk = np.floor(P / r).astype(np.int32)
        i, j, k = ijk[..., 0], ijk[..., 1], ijk[..., 2]
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny) & (k >= 0) & (k < nz)
        lin = np.where(inside, (i.astype(np.int64) * ny + j) * nz + k, 0)
        occ = inside & flat[lin]
        hit_any = occ.any(axis=1)
        t_hit = ts[np.argmax(occ, axis=1)] - back
        out[idx] = np.where(hit_any, np.minimum(out[idx], t_hit), out[idx])
    return out
