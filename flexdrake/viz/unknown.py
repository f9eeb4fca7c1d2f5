"""Unknown space, drawn: translucent boxes where no scanner saw, so that an engineer sees where
to set up the next station.

The occupancy grid (5 cm voxels) is decimated to coarse cells (``cell_m``, 20 cm by default): a
cell is unknown when most of its voxels are. Only the *frontier* is drawn by default, the
unknown cells next to known free space (the shadows behind pipes, under tanks, inside
cabinets), not the solid unknown beyond the walls; and at most ``max_cells`` of them.
"""

from __future__ import annotations

import numpy as np

UNKNOWN_RGBA = (0.85, 0.35, 0.95, 0.25)

_CUBE_V = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], float)
_CUBE_F = np.array(
    [
        [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
        [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],
    ]
)  # fmt: skip


def coarse_cells(grid, cell_m: float = 0.2, frontier: bool = True):
    """(lo corners (k, 3) m, edge m) of the coarse unknown cells of ``grid`` (a
    :class:`flexdrake.occupancy.map.VoxelGrid`): mostly-unknown cells, only those next to a
    mostly-free cell when ``frontier``."""
    from flexdrake.occupancy.map import FREE, UNKNOWN

    k = max(1, round(cell_m / grid.resolution_m))
    n = [int(np.ceil(d / k)) for d in grid.dims]
    pad = [(0, n[a] * k - grid.dims[a]) for a in range(3)]
    s = np.pad(grid.state, pad, constant_values=UNKNOWN)
    blocks = s.reshape(n[0], k, n[1], k, n[2], k)
    unknown = (blocks == UNKNOWN).mean(axis=(1, 3, 5)) > 0.5
    free = (blocks == FREE).mean(axis=(1, 3, 5)) > 0.5
    keep = unknown
    if frontier:
        f = np.pad(free, 1)  # no wrap-around: beyond the grid nothing is known free
        near = np.zeros_like(free)
        for a in range(3):
            for d in (1, -1):
                near |= np.roll(f, d, axis=a)[1:-1, 1:-1, 1:-1]
        keep = unknown & near
    idx = np.argwhere(keep)
    edge = k * grid.resolution_m
    return grid.lo + idx * edge, edge


def unknown_mesh(grid, cell_m: float = 0.2, frontier: bool = True, max_cells: int = 20_000):
    """(vertices (v, 3) m, faces (f, 3) int, cells drawn, cells found): boxes of the coarse
    unknown cells (the nearest ``max_cells`` to the stations when there are more)."""
    lo, edge = coarse_cells(grid, cell_m, frontier)
    found = len(lo)
    if found > max_cells:
        st = grid.stations if len(grid.stations) else grid.lo[None] + 0.5 * (grid.hi - grid.lo)
        d = np.min(np.linalg.norm(lo[:, None, :] + edge / 2 - st[None], axis=2), axis=1)
        lo = lo[np.argsort(d)[:max_cells]]
    V = (lo[:, None, :] + edge * _CUBE_V[None]).reshape(-1, 3)
    F = (_CUBE_F[None] + 8 * np.arange(len(lo))[:, None, None]).reshape(-1, 3)
    return V, F, len(lo), found


def set_unknown(meshcat, grid, path: str = "/unknown", **kw) -> int:
    """Draw the unknown space of ``grid`` in ``meshcat`` (translucent violet boxes); returns
    the number of cells drawn. ``kw``: see :func:`unknown_mesh`."""
    from pydrake.geometry import Rgba

    V, F, n, _ = unknown_mesh(grid, **kw)
    if n:
        meshcat.SetTriangleMesh(
            path,
            np.ascontiguousarray(V.T, float),
            np.ascontiguousarray(F.T, np.int32),
            Rgba(*UNKNOWN_RGBA),
        )
    return n
