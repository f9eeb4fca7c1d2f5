"""The compiled (numba) zip of two sides of a strip (:func:`flexdrake.environment.arcs.zip_pair`).

The zip walks the two sides one vertex at a time, comparing two distances a step: a Python
loop paid two ``np.linalg.norm`` calls a step (0.1 s a room over 400 loops). Compiled, with
the same arithmetic (the distance as ``sqrt`` of the sum of the three squares, in that
order, which is what ``np.linalg.norm`` computes for a 3-vector), the steps are the same.
numba compiles on first use (``cache=True``: once per machine, then loaded from
``__pycache__``).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def zip_steps(p, q):
    """For sides ``p`` (a, 3) and ``q`` (b, 3) (vertex positions, metres, from one end of
    a strip to the other): the positions (i, j) (m,) int64 each of the diagonals of the
    zip (the first (0, 0), the last (a - 1, b - 1)) and its steps (m - 1,) int64: 0 when it
    moved on ``p`` (the nearer of p[i + 1] to q[j] and p[i] to q[j + 1], ties to ``p``),
    1 on ``q``."""
    a, b = p.shape[0], q.shape[0]
    m = a + b - 1
    ii = np.zeros(m, dtype=np.int64)
    jj = np.zeros(m, dtype=np.int64)
    steps = np.zeros(m - 1, dtype=np.int64)
    i = j = 0
    k = 0
    while i < a - 1 or j < b - 1:
        if j == b - 1:
            on_p = True
        elif i == a - 1:
            on_p = False
        else:
            x0, x1, x2 = p[i + 1, 0] - q[j, 0], p[i + 1, 1] - q[j, 1], p[i + 1, 2] - q[j, 2]
            y0, y1, y2 = p[i, 0] - q[j + 1, 0], p[i, 1] - q[j + 1, 1], p[i, 2] - q[j + 1, 2]
            da = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
            db = np.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
            on_p = da <= db
        if on_p:
            i += 1
        else:
            j += 1
        steps[k] = 0 if on_p else 1
        k += 1
        ii[k] = i
        jj[k] = j
    return ii, jj, steps
