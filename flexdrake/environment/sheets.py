"""Neighbours on the point's own sheet, where a sparse surface meets a dense one.

Along a crease, a surface seen sparsely (a ceiling strip seen at a grazing angle past a pipe,
4 x 10 cm between points) meets one seen densely (the wall below it, 1 cm): the nearest
neighbours of a sparse point then lie mostly on the dense sheet. Its normal mixes the two
(25 degrees off on the ceiling of a plant room), the local outlier test compares its spacing
with the dense sheet's and flags it (two points in three there), and the fans find few
candidates whose normals agree with its own. The strip is left as a hole the shadow stage
cannot close (rays went to its points).

:func:`own_sheet` finds the rows whose nearest neighbours mostly disagree with their normal
(by more than ``DISAGREE_DEG``), searches ``WIDER`` times as many neighbours for them, and
keeps those that agree: where they make a flat patch (planarity at most
``pca.TRUSTED_PLANARITY``; not a thin pipe, whose normals turn within the
neighbourhood), the normal again from them (weighted PCA) and the kept neighbours (``idx``,
``dist``: sorted by distance, the nearest agreeing first, then the nearest others to fill
the row), in two rounds. Measured on a plant room (seed 1000, 10^6 points)
it redoes 2-3 % of the rows.
"""

from __future__ import annotations

import numpy as np

#: Neighbours whose normals differ by more than this (degrees, unsigned) are on another
#: sheet (the fans join only points within 45 degrees).
DISAGREE_DEG = 45.0
#: A row is redone when fewer than this share of its kept neighbours agree with it.
AGREE_SHARE = 0.5
#: Neighbours searched for a row redone, in multiples of the kept ones.
WIDER = 4
#: Rounds (the normals found in one choose the neighbours of the next).
ROUNDS = 2


#: The cosine of DISAGREE_DEG.
_COS_AGREE = float(np.cos(np.radians(DISAGREE_DEG)))


def _agree(normals: np.ndarray, rows: np.ndarray, nb: np.ndarray) -> np.ndarray:
    """(c, k) bool: neighbours ``nb`` (c, k) whose unsigned normal is within DISAGREE_DEG
    of their row's (compiled: :mod:`.agreement`)."""
    from flexdrake.environment.agreement import agreeing

    return agreeing(normals, rows, nb, _COS_AGREE)


def own_sheet(coords, idx, dist, nns, rel, ks: int, normals, planarity) -> int:
    """Rows of ``idx``, ``dist`` (n, m) and ``normals`` (n, 3), ``planarity`` (n,) redone in
    place (module docstring); ``coords`` the per-axis float32 columns, ``nns``/``rel`` the
    Open3D search and its points. Returns the number of rows redone."""
    from flexdrake.environment.agreement import agreeing_count
    from flexdrake.environment.pca import CHUNK, TRUSTED_PLANARITY
    from flexdrake.environment.pca import pca_normals as _pca_normals
    from flexdrake.environment.triangulate import parallel_map, split_map

    n, m = idx.shape
    search = min(WIDER * max(m, ks), n - 1)
    redone = 0
    for _ in range(ROUNDS):

        def find(s):
            # Fewer than AGREE_SHARE of the row's m kept neighbours agree.
            count = agreeing_count(normals, np.arange(n)[s], idx[s], _COS_AGREE)
            return count < AGREE_SHARE * m

        todo = np.flatnonzero(split_map(find, n))
        if len(todo) == 0:
            break

        def chunk(s, todo=todo):
            rows = todo[s : s + CHUNK]
            i, d2 = nns.knn_search(rel[rows.astype(np.int64)], search + 1)
            i = i.numpy().astype(np.int64)
            d = np.sqrt(d2.numpy())
            ok = _agree(normals, rows, i)
            ok[:, 0] = True  # the point itself
            # The normal from the agreeing ones among the nearest ks of them.
            rank = np.cumsum(ok, axis=1)
            use = ok & (rank <= ks + 1)
            nrm, pl = _pca_normals(coords, rows, i, d, ~use)
            # Kept neighbours: the nearest m agreeing, then the nearest others, by distance.
            i, d, ok = i[:, 1:], d[:, 1:], ok[:, 1:]
            pick = np.argsort(~ok, axis=1, kind="stable")[:, :m]
            pick.sort(axis=1)  # back to distance order
            i, d = np.take_along_axis(i, pick, 1), np.take_along_axis(d, pick, 1)
            # Only where the own sheet is flat (a strip along a wall, not a thin pipe whose
            # normals turn within the neighbourhood).
            flat = pl <= TRUSTED_PLANARITY
            return rows[flat], nrm[flat], pl[flat], i[flat], d[flat]

        for rows, nrm, pl, i, d in parallel_map(chunk, list(range(0, len(todo), CHUNK))):
            normals[rows], planarity[rows] = nrm, pl
            idx[rows], dist[rows] = i, d
            redone += len(rows)
    return redone
