"""The compiled (numba) walk of :meth:`flexdrake.environment.freespace.Occupancy.march`, and
the dilated marking of the cells that hold points (:class:`.freespace.Occupancy`).

One loop per ray, stopping where the ray stops, where the numpy walk paid a dozen array
calls per step for every ray still going (5 s of CPU on a plant room's 5.7 x 10^5 points
without poses, 0.3 s compiled). The arithmetic is the numpy walk's, step for step (float32
sample positions truncated to cells, float64 distances), so the results are the same.
numba compiles on first use (``cache=True``: once per machine, then loaded from
``__pycache__``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def walk(o, d, flat, shape, k_start, k_max, k_own, cell, t_free, escaped, own):
    """Walk each ray i from cell-unit position ``o[i]`` (float32, (r, 3)) along ``d[i]``
    (float32, unit) at k = ``k_start``, ``k_start`` + 1, ... while k <= ``k_max`` through
    the occupancy ``flat`` (bool, the grid of ``shape`` (3,) int64 raveled in C order).

    The cells occupied from the start (the ray's own surface) are walked through until the
    first free one or k >= ``k_own``; then the first occupied cell stops the ray:
    ``t_free[i]`` = max(k - 1, k_start) * ``cell`` (metres). A ray whose cell leaves the
    grid first gets ``escaped[i]`` = True. ``own[i]`` = (k - k_start) * ``cell`` at the
    first free cell. Outputs are filled in place; rays that do neither keep their values."""
    s0, s1, s2 = shape[0], shape[1], shape[2]
    for i in range(o.shape[0]):
        k = k_start
        left = False
        while k <= k_max:
            kf = np.float32(k)
            q0 = np.int64(o[i, 0] + kf * d[i, 0])
            q1 = np.int64(o[i, 1] + kf * d[i, 1])
            q2 = np.int64(o[i, 2] + kf * d[i, 2])
            if q0 < 0 or q0 >= s0 or q1 < 0 or q1 >= s1 or q2 < 0 or q2 >= s2:
                escaped[i] = True
                break
            occupied = flat[(q0 * s1 + q1) * s2 + q2]
            if occupied and (left or k >= k_own):
                t_free[i] = max(k - 1.0, k_start) * cell
                break
            if not occupied and not left:
                own[i] = (k - k_start) * cell
                left = True
            k += 1.0


@njit(cache=True, nogil=True)
def mark_dilated(ijk, shape, flat):
    """Set ``flat`` (bool, the grid of ``shape`` (3,) int64 raveled in C order) True in the
    3 x 3 x 3 cells around each cell ``ijk`` (p, 3) int64 (those inside the grid): the
    binary dilation of the points' cells by the 26-neighbourhood, without a pass over the
    whole grid (scipy's ``binary_dilation`` of a plant room's 64 x 10^6 cells: 0.3 s)."""
    s0, s1, s2 = shape[0], shape[1], shape[2]
    for p in range(ijk.shape[0]):
        i, j, k = ijk[p, 0], ijk[p, 1], ijk[p, 2]
        for a in range(max(i - 1, 0), min(i + 2, s0)):
            for b in range(max(j - 1, 0), min(j + 2, s1)):
                row = (a * s1 + b) * s2
                for c in range(max(k - 1, 0), min(k + 2, s2)):
                    flat[row + c] = True
