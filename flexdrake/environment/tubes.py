"""The backs of tubes inside loops that join several surfaces (the shadow stage, step 9).

Where a pipe meets a wall, the hole of the pipe's unseen back joins the hole the pipe's
shadow leaves on the wall: one boundary loop that holds both, too wide and too bent to be
filled as one, whose zipped filling would cut through the free space between the pipe and
the wall. :func:`tube_strips` finds, inside such a loop, the two rims of the tube: runs of
the loop whose vertices each face a partner vertex across the hole that faces them back
(each normal turned away from the other by more than ``FACING_DEG`` past square: the
surface turns round between them, as round a pipe's back; a wall's vertices, square to
the way across or facing it, have no partner). Each pair of runs is cut out as a strip loop
of its own (the two runs, joined by a chord at each end), which the curved filling closes.
"""

from __future__ import annotations

import numpy as np

#: Two rim vertices are partners when each one's normal faces away from the other by more
#: than this, degrees past square.
FACING_DEG = 15.0
#: A partner lies across the rim: the way to it makes at least acos(ACROSS_COS) with the
#: loop's direction at the vertex.
ACROSS_COS = 0.5
#: The shortest run of a strip, vertices.
MIN_RUN = 8
#: Consecutive vertices of a run have partners at most this many loop steps apart.
MAX_JUMP = 6


def partners(vertices, normals, loop, max_m: float, min_m: float) -> np.ndarray:
    """(L,) for each vertex of ``loop`` (L,) the loop position of its nearest partner
    (module docstring) within ``min_m`` .. ``max_m`` metres, -1 where it has none."""
    p = vertices[loop]
    n = normals[loop]
    k = len(loop)
    sm = min(3, (k - 1) // 2)
    t = p[(np.arange(k) + sm) % k] - p[(np.arange(k) - sm) % k]
    t /= np.maximum(np.linalg.norm(t, axis=1), 1e-12)[:, None]
    s = np.sin(np.radians(FACING_DEG))
    out = np.full(k, -1, dtype=np.int64)
    step = max(1, 1_000_000 // k)  # rows at a time: (step, k, 3) temporaries
    for i0 in range(0, k, step):
        rows = slice(i0, min(k, i0 + step))
        d = p[None, :, :] - p[rows, None, :]  # (i, j): from i to j
        r = np.linalg.norm(d, axis=2)
        u = d / np.maximum(r, 1e-12)[..., None]
        ok = (r >= min_m) & (r <= max_m)
        ok &= np.einsum("ik,ijk->ij", n[rows], u) < -s
        ok &= np.einsum("jk,ijk->ij", n, u) > s
        ok &= np.abs(np.einsum("ik,ijk->ij", t[rows], u)) < ACROSS_COS
        r = np.where(ok, r, np.inf)
        j = np.argmin(r, axis=1)
        found = np.isfinite(r[np.arange(len(j)), j])
        out[rows] = np.where(found, j, -1)
    return out


def tube_strips(vertices, normals, loop, max_m: float, min_m: float) -> list[tuple]:
    """The strips of the tubes' backs inside ``loop`` (module docstring): for each, (the
    strip's loop (vertex ids: a run A of at least ``MIN_RUN`` vertices, then the run B of
    their partners, each in ``loop``'s order), A, B reversed): the sides to zip across
    (:func:`flexdrake.environment.arcs.zip_pair`), each from A's first vertex's end."""
    k = len(loop)
    if k < 2 * MIN_RUN:
        return []
    part = partners(vertices, normals, loop, max_m, min_m)
    used = np.zeros(k, dtype=bool)
    out = []
    has = part >= 0
    if has.all():
        start = 0
    else:
        start = int(np.flatnonzero(~has)[0])  # runs do not wrap past a vertex without one
    i = 0
    while i < k:
        a = (start + i) % k
        if part[a] < 0 or used[a]:
            i += 1
            continue
        run = [a]
        while i + len(run) < k:
            b = (start + i + len(run)) % k
            step = (part[run[-1]] - part[b]) % k  # the partners go the other way
            if part[b] < 0 or used[b] or step > MAX_JUMP:
                break
            run.append(b)
        i += len(run)
        if len(run) < MIN_RUN:
            continue
        b0, b1 = part[run[-1]], part[run[0]]  # B from b0 to b1 in the loop's order
        nb = (b1 - b0) % k + 1
        other = (b0 + np.arange(nb)) % k
        if nb < MIN_RUN or nb > 3 * len(run) or np.isin(other, run).any() or used[other].any():
            continue
        used[run] = True
        used[other] = True
        out.append((np.concatenate([loop[run], loop[other]]), loop[run], loop[other][::-1]))
    return out
