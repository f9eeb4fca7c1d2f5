"""The :class:`PointCloud` container shared by every reader, writer and the virtual scanner."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from flexdrake.errors import ScanError


def as_matrix4(X_AB: Any) -> np.ndarray:
    """A rigid transform as a (4, 4) float array; accepts a 4x4 array-like or a pydrake
    ``RigidTransform`` (anything with ``GetAsMatrix4``)."""
    if hasattr(X_AB, "GetAsMatrix4"):
        return np.asarray(X_AB.GetAsMatrix4(), dtype=float)
    X = np.asarray(X_AB, dtype=float)
    if X.shape != (4, 4):
        raise ScanError(f"transform: expected a 4x4 matrix or RigidTransform, got shape {X.shape}")
    return X


@dataclasses.dataclass
class PointCloud:
    """A measured or simulated point cloud, in world coordinates.

    Attributes
    ----------
    points : (n, 3) float64, metres
    normals : (n, 3) float64 unit vectors, or None
    colors : (n, 3) float64 in [0, 1], or None
    intensity : (n,) float64, or None (scanner units, usually in [0, 1])
    scanner_position_W : (3,) float64, metres, or None
        Origin of the scanner station in world; orients normals towards the scanner.
    grid_shape : (rows, cols) or None
        Size of the scanner's row/column grid for structured scans (E57, organised PCD).
    grid_index : (n, 2) int64 (row, col), or None
    source : str
        Where the cloud came from (file name, scan name or "virtual").
    dropped : int
        Number of NaN/inf points dropped when the cloud was read.
    miss_directions : (m, 3) float64 unit vectors, world frame, or None
        Rays of this station that brought no return (nothing within range, or a dropout on
        a dark or grazing surface: a scanner cannot tell which). They start at
        ``scanner_position_W``; the occupancy map clears them up to the first occupied
        voxel, at most ``OccupancyConfig.miss_range_m`` (see
        :meth:`flexdrake.occupancy.map.OccupancyMap.insert_misses`).
    miss_grid_index : (m, 2) int64 (row, col), or None
        Grid cells of the no-return rays (structured scans).
    max_range_m : float or None
        The scanner's range, metres, where known (a no-return ray saw nothing up to it).
    """

    points: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    intensity: np.ndarray | None = None
    scanner_position_W: np.ndarray | None = None
    grid_shape: tuple[int, int] | None = None
    grid_index: np.ndarray | None = None
    source: str = ""
    dropped: int = 0
    miss_directions: np.ndarray | None = None
    miss_grid_index: np.ndarray | None = None
    max_range_m: float | None = None

    def __post_init__(self):
        self.points = np.ascontiguousarray(np.asarray(self.points, dtype=np.float64))
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ScanError(
                f"{self.source or 'cloud'}: points must be (n, 3), got {self.points.shape}"
            )
        n = len(self.points)
        for name, width, dtype in (
            ("normals", 3, np.float64),
            ("colors", 3, np.float64),
            ("intensity", None, np.float64),
            ("grid_index", 2, np.int64),
        ):
            value = getattr(self, name)
            if value is None:
                continue
            value = np.ascontiguousarray(np.asarray(value, dtype=dtype))
            expected = (n,) if width is None else (n, width)
            if value.shape != expected:
                where = self.source or "cloud"
                raise ScanError(f"{where}: {name} must be {expected}, got {value.shape}")
            setattr(self, name, value)
        if self.scanner_position_W is not None:
            self.scanner_position_W = np.asarray(self.scanner_position_W, dtype=np.float64)
            if self.scanner_position_W.shape != (3,):
                raise ScanError(
                    f"{self.source or 'cloud'}: scanner_position_W must be (3,), "
                    f"got {self.scanner_position_W.shape}"
                )
        if self.grid_shape is not None:
            self.grid_shape = (int(self.grid_shape[0]), int(self.grid_shape[1]))
        where = self.source or "cloud"
        if self.miss_directions is not None:
            d = np.ascontiguousarray(np.asarray(self.miss_directions, dtype=np.float64))
            if d.ndim != 2 or d.shape[1] != 3:
                raise ScanError(f"{where}: miss_directions must be (m, 3), got {d.shape}")
            self.miss_directions = d
        if self.miss_grid_index is not None:
            g = np.ascontiguousarray(np.asarray(self.miss_grid_index, dtype=np.int64))
            m = 0 if self.miss_directions is None else len(self.miss_directions)
            if g.shape != (m, 2):
                raise ScanError(f"{where}: miss_grid_index must be ({m}, 2), got {g.shape}")
            self.miss_grid_index = g
        if self.max_range_m is not None:
            self.max_range_m = float(self.max_range_m)
            if not self.max_range_m > 0:
                raise ScanError(f"{where}: max_range_m = {self.max_range_m!r}: expected > 0 m")

    @property
    def n_misses(self) -> int:
        """Number of no-return rays kept (0 if none)."""
        return 0 if self.miss_directions is None else len(self.miss_directions)

    def __len__(self) -> int:
        return len(self.points)

    def filled_miss_directions(self) -> np.ndarray | None:
        """(m', 3) unit vectors, world frame: the no-return rays plus, where the grid is known,
        the directions halfway between grid-adjacent no-return cells (row and column
        neighbours, and the centre of each 2 x 2 block of them). A grid scanner samples its
        field of view at one angular step; between two neighbouring rays that both found
        nothing, the in-between direction is taken as found-nothing too (nothing thinner
        than the step hides there: the points' own rays make the same assumption about
        their surfaces). None without misses; the plain misses without a grid."""
        d = self.miss_directions
        if d is None or self.miss_grid_index is None or len(d) == 0:
            return d
        right, down, diag = grid_neighbours(self.miss_grid_index)
        out = [d]
        for nb in (right, down):
            ok = nb >= 0
            out.append(d[ok] + d[nb[ok]])
        ok = (right >= 0) & (down >= 0) & (diag >= 0)
        out.append(d[ok] + d[right[ok]] + d[down[ok]] + d[diag[ok]])
        D = np.concatenate(out)
        n = np.linalg.norm(D, axis=1)
        return D[n > 1e-9] / n[n > 1e-9, None]

    def filled_points(self, max_range_ratio: float = 0.1) -> np.ndarray:
        """(n', 3) float, m: the points plus, where the grid is known, the midpoints of
        grid-adjacent points (row and column neighbours, and the centre of each 2 x 2 block)
        whose ranges from the station differ by less than ``max_range_ratio``: neighbours on
        one continuous surface, as the mesher joins them. The rays to the midpoints cross the
        space between the two measured rays, which the surface's visibility says is free (a
        coarse grid would otherwise leave unknown holes between its rays at a distance).
        The plain points without a grid or a station."""
        P, g, s = self.points, self.grid_index, self.scanner_position_W
        if g is None or s is None or len(P) < 2:
            return P
        rng = np.linalg.norm(P - s, axis=1)

        def close(a, b):
            return (b >= 0) & (np.abs(rng[a] - rng[np.maximum(b, 0)]) < max_range_ratio * rng[a])

        idx = np.arange(len(P))
        right, down, diag = grid_neighbours(g)
        out = [P]
        for nb in (right, down):
            ok = close(idx, nb)
            out.append(0.5 * (P[ok] + P[nb[ok]]))
        ok = close(idx, right) & close(idx, down) & close(idx, diag)
        out.append(0.25 * (P[ok] + P[right[ok]] + P[down[ok]] + P[diag[ok]]))
        return np.concatenate(out)

    def fields(self) -> list[str]:
        """Names of the optional fields present (e.g. ``["intensity", "colors", "grid"]``)."""
        out = [f for f in ("normals", "colors", "intensity") if getattr(self, f) is not None]
        if self.grid_index is not None:
            out.append("grid")
        if self.scanner_position_W is not None:
            out.append("scanner_position")
        if self.miss_directions is not None:
            out.append("misses")
        return out

    def scaled(self, scale: float) -> PointCloud:
        """This cloud with every length (points, scanner position, range) times ``scale``
        (a unit conversion); itself when ``scale`` is 1."""
        if scale == 1.0:
            return self
        return dataclasses.replace(
            self,
            points=self.points * scale,
            scanner_position_W=(
                None if self.scanner_position_W is None else self.scanner_position_W * scale
            ),
            max_range_m=None if self.max_range_m is None else self.max_range_m * scale,
        )

    def transformed(self, X_AB: Any) -> PointCloud:
        """This cloud (expressed in frame B) expressed in frame A.

        Parameters
        ----------
        X_AB : (4, 4) float or pydrake ``RigidTransform``
        """
        X = as_matrix4(X_AB)
        R, p = X[:3, :3], X[:3, 3]
        return dataclasses.replace(
            self,
            points=self.points @ R.T + p,
            normals=None if self.normals is None else self.normals @ R.T,
            miss_directions=None if self.miss_directions is None else self.miss_directions @ R.T,
            scanner_position_W=(
                None if self.scanner_position_W is None else R @ self.scanner_position_W + p
            ),
        )

    def select(self, mask: np.ndarray) -> PointCloud:
        """The subset of points picked by ``mask`` ((n,) bool, or an index array); the
        no-return rays are kept (they belong to the station, not to the points)."""
        mask = np.asarray(mask)
        if mask.dtype == bool and mask.shape != (len(self),):
            raise ScanError(f"select: mask must be ({len(self)},) bool, got {mask.shape}")

        def pick(a):
            return None if a is None else a[mask]

        return dataclasses.replace(
            self,
            points=self.points[mask],
            normals=pick(self.normals),
            colors=pick(self.colors),
            intensity=pick(self.intensity),
            grid_index=pick(self.grid_index),
        )

    def extent(self) -> np.ndarray:
        """(3,) float, metres: size of the axis-aligned bounding box (zeros if empty)."""
        if len(self) == 0:
            return np.zeros(3)
        return self.points.max(axis=0) - self.points.min(axis=0)

    def to_open3d(self):
        """This cloud as an ``open3d.geometry.PointCloud`` (points, normals, colours)."""
        import open3d as o3d

        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        if self.normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(self.normals)
        if self.colors is not None:
            pcd.colors = o3d.utility.Vector3dVector(np.clip(self.colors, 0.0, 1.0))
        return pcd


def concatenate(clouds: list[PointCloud], source: str = "") -> PointCloud:
    """Stack clouds into one. A field is kept only if every cloud has it; grids are dropped
    and the scanner position is kept only if all clouds share it. No-return rays are kept
    only when every cloud has them and all share one station (a direction means nothing
    without its station); otherwise they are dropped. Feed the occupancy map per scan
    (:meth:`flexdrake.environment.Environment.add_rays` does) rather than merged."""
    if not clouds:
        raise ScanError(f"{source or 'merge'}: no clouds to concatenate")

    def stack(name):
        values = [getattr(c, name) for c in clouds]
        if any(v is None for v in values):
            return None
        return np.concatenate(values, axis=0)

    positions = [c.scanner_position_W for c in clouds]
    same_station = all(p is not None for p in positions) and all(
        np.allclose(p, positions[0]) for p in positions
    )
    if len(clouds) == 1:
        c = clouds[0]
        return dataclasses.replace(c, source=source or c.source)
    misses = stack("miss_directions") if same_station else None
    ranges = [c.max_range_m for c in clouds]
    return PointCloud(
        miss_directions=misses,
        max_range_m=ranges[0] if misses is not None and len(set(ranges)) == 1 else None,
        points=np.concatenate([c.points for c in clouds], axis=0),
        normals=stack("normals"),
        colors=stack("colors"),
        intensity=stack("intensity"),
        scanner_position_W=positions[0] if same_station else None,
        source=source or "+".join(c.source for c in clouds),
    )


def grid_neighbours(grid_index: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(right, down, diagonal) (n,) int: for each cell of ``grid_index`` (n, 2) (row, col),
    the index of the cell at (row, col + 1), (row + 1, col) and (row + 1, col + 1); -1 where
    there is none."""
    g = np.asarray(grid_index, np.int64)
    cols = int(g[:, 1].max()) + 2
    code = g[:, 0] * cols + g[:, 1]
    order = np.argsort(code)
    sc = code[order]

    def find(c):
        i = np.clip(np.searchsorted(sc, c), 0, len(sc) - 1)
        return np.where(sc[i] == c, order[i], -1)

    return find(code + 1), find(code + cols), find(code + cols + 1)
