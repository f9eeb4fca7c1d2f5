"""Free space seen from the points themselves, for clouds without the scanner's poses (a PLY).

A scan with its stations' poses says where space is empty: the ray from the station to each
return. A merged cloud without poses says it less directly: in front of a scanned surface,
along its normal, the space up to the next measured surface is (nearly always) empty, and
behind the room's enclosure there is nothing at all. :class:`Occupancy` marks the cells of a
grid that hold points (dilated by one cell, so that a surface sampled a few cells apart
stays closed), and :meth:`Occupancy.march` walks rays through it to the first occupied cell.

Two uses, both only for points without a known scanner position:

- :func:`orient_by_free_space`: a normal's sign. Walked both ways from the point, the side
  that leaves the grid without meeting a point is behind the enclosure (a wall's outside, the
  floor's underside) and the other is in front; when both meet points, the side with more
  free space in front is the seen one (a pipe's front faces the room, its back the wall
  15 cm behind; a partition's far face faces the room beyond, 2 m away, not the near face
  12 cm behind; when both are free as far as they are walked, the side left sooner: a
  thin wall's other side is reached through it). The fallback of
  :func:`flexdrake.environment.prepare.orient_normals`, facing the centre of the bounding
  box, is wrong for everything that faces away from it (the far sides of pipes, tanks,
  partitions): 13 % of the points of a plant room at 10^6 points, 0.6 % by free space.
- :func:`normal_rays`: stand-ins for the scanner's rays, from the free point in front of
  each of a sample of points, along its normal, back to the point: the shadow stage
  (:mod:`flexdrake.environment.shadow`) closes only holes that none of them crosses.
"""

from __future__ import annotations

import numpy as np

#: Largest number of grid cells (bool), about 64 MB: coarser cells for larger clouds.
MAX_CELLS = 64_000_000
#: How far a normal is walked each way to find its free side, metres: a wall's outside is
#: left within its thickness, a pipe's back meets the wall behind within centimetres, the
#: room in front is free for metres (at 0.6 m, 3 % of a plant room's points are turned wrong,
#: against 0.6 % at 1 m).
ORIENT_REACH_M = 1.0
#: Cells a ray walks through its own surface's (dilated) cells before it must be free.
OWN_CELLS = 4.0
#: Rays per chunk of :meth:`Occupancy.march`.
MARCH_CHUNK = 50_000


class Occupancy:
    """Cells of size ``cell_m`` holding at least one of ``points`` (n, 3), metres, dilated
    by one cell (26-neighbourhood)."""

    def __init__(self, points: np.ndarray, cell_m: float):
        from flexdrake.environment.marching import mark_dilated

        lo, hi = points.min(axis=0), points.max(axis=0)
        extent = np.maximum(hi - lo, 1e-9)
        cell = max(float(cell_m), float(np.cbrt(np.prod(extent + 4 * cell_m) / MAX_CELLS)))
        self.cell = cell
        self.lo = lo - 2 * cell
        self.shape = np.ceil((hi - self.lo) / cell).astype(np.int64) + 3
        self.grid = np.zeros(tuple(self.shape), dtype=bool)
        ijk = np.floor((points - self.lo) / cell).astype(np.int64)
        # Each point's cell and its 26 neighbours (compiled: no pass over the whole grid).
        mark_dilated(ijk, np.asarray(self.shape, dtype=np.int64), self.grid.reshape(-1))

    def march(
        self, origins: np.ndarray, dirs: np.ndarray, start_m: float, max_m: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Walk rays ``origins`` + t ``dirs`` (r, 3), unit dirs, from t = ``start_m`` in
        steps of one cell (a surface's dilated cells are at least three thick, so no step
        jumps over one); the cells of the ray's own surface, occupied from the start, are
        walked through (up to ``OWN_CELLS``) before the first occupied cell counts.
        Returns (t (r,), metres, of the last free sample before the first occupied cell
        (``max_m`` when none within it); escaped (r,) bool: the ray left the grid first).
        Chunks of rays run on a thread per core."""
        from flexdrake.environment.triangulate import parallel_map

        t_free = np.full(len(origins), float(max_m))
        escaped = np.zeros(len(origins), dtype=bool)
        own = np.full(len(origins), float(max_m))

        def chunk(s):
            sl = slice(s, min(s + MARCH_CHUNK, len(origins)))
            t_free[sl], escaped[sl], own[sl] = self._march(origins[sl], dirs[sl], start_m, max_m)

        parallel_map(chunk, list(range(0, len(origins), MARCH_CHUNK)))
        self.last_own_m = own
        return t_free, escaped

    def _march(self, origins, dirs, start_m, max_m):
        from flexdrake.environment.marching import walk

        # In cell units, float32; the grid's two empty cells of padding below the points
        # make truncation towards zero as good as floor until a ray has left.
        o = ((origins - self.lo) / self.cell).astype(np.float32)
        d = np.ascontiguousarray(dirs, dtype=np.float32)
        r = len(o)
        t_free = np.full(r, float(max_m))
        escaped = np.zeros(r, dtype=bool)
        own = np.full(r, float(max_m))  # how far it walked in its own surface's cells
        k = float(start_m) / self.cell
        walk(
            o,
            d,
            self.grid.ravel(),
            np.asarray(self.shape, dtype=np.int64),
            k,
            float(max_m) / self.cell,
            k + OWN_CELLS,
            self.cell,
            t_free,
            escaped,
            own,
        )
        return t_free, escaped, own


def orient_by_free_space(occ: Occupancy, points, normals, rows, max_m: float):
    """Normals (n, 3) of ``rows`` flipped, in place, to face the free side (module
    docstring); other rows untouched. Returns how many rows were decided (not left to the
    fallback: both ways met nothing)."""
    if len(rows) == 0:
        return 0
    p, n = points[rows], normals[rows]
    start = occ.cell
    t_pos, esc_pos = occ.march(p, n, start, max_m)
    own_pos = occ.last_own_m
    t_neg, esc_neg = occ.march(p, -n, start, max_m)
    own_neg = occ.last_own_m
    # Both free as far as they were walked: the side that left the point's cells sooner
    # (the other side of a thin wall is reached through it).
    tie = (t_pos >= max_m) & (t_neg >= max_m)
    longer = np.where(tie, own_neg < own_pos, t_neg > t_pos)
    flip = (esc_pos & ~esc_neg) | (~esc_pos & ~esc_neg & longer)
    decided = ~(esc_pos & esc_neg)
    normals[rows[flip]] = -normals[rows[flip]]
    return int(decided.sum())


def normal_rays(occ: Occupancy, points, normals, rows, max_m: float, min_m: float):
    """Stand-ins for scanner rays (origins, ends) (r, 3), metres: from the last free sample
    along each of ``rows``' (oriented) normals back to the point; rays that leave the grid
    or are shorter than ``min_m`` are left out."""
    p, n = points[rows], normals[rows]
    t, escaped = occ.march(p, n, occ.cell, max_m)
    keep = ~escaped & (t >= min_m)
    return p[keep] + t[keep, None] * n[keep], p[keep]
