"""What the scanners saw: known free, occupied and unknown space.

A laser scan records surfaces. The ray from a station to each point it measured crossed free
space (up to the point, less one voxel) and ended on something occupied; everything no ray
crossed is *unknown*. :class:`OccupancyMap` builds this probabilistic occupancy map with
OctoMap (``pyoctomap``: ``insertPointCloud(points, origin)`` does the ray insertion, with
OctoMap's log-odds updates, so several scans merge and a re-scan updates the map).

:class:`VoxelGrid` is the map as a dense grid of states (``UNKNOWN``, ``FREE``,
``OCCUPIED``) over a box; outside the box everything is unknown. The collision world turns
the unknown voxels into a distance field of their own (:func:`flexdrake.world.unknown.
unknown_field`).

>>> m = OccupancyMap()                                     # doctest: +SKIP
>>> m.insert(points_W, p_WStation)                         # doctest: +SKIP
>>> grid = m.grid()                                        # doctest: +SKIP
>>> grid.fractions(lo, hi)                                 # doctest: +SKIP
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass

import numpy as np

from flexdrake.errors import InputError, SpecError
from flexdrake.occupancy.voxels import FREE, OCCUPIED, STATE_NAMES, UNKNOWN, VoxelGrid

__all__ = [
    "FREE",
    "OCCUPIED",
    "STATE_NAMES",
    "UNKNOWN",
    "OccupancyConfig",
    "OccupancyMap",
    "VoxelGrid",
    "from_clouds",
    "nearest_unknown_centre",
]


@dataclass
class OccupancyConfig:
    """Settings of the occupancy map (SI).

    resolution_m : voxel edge (OctoMap's resolution), 5 cm by default
    max_range_m : rays longer than this are cut (their end is then not occupied); 0 = none
    padding_m : the dense grid covers the stations and points padded by this
    prob_hit, prob_miss : OctoMap's sensor model (probability of occupied for a hit / a miss)
    max_voxels : largest dense grid (a guard against a 10 km cloud)
    miss_range_m : how far a no-return ray clears space, m (never past the first occupied
        voxel along it, less one voxel: a "miss" may be a dropout on a dark wall); 0: misses
        clear nothing
    miss_fill : also clear the directions halfway between grid-adjacent no-return rays
        (:meth:`~flexdrake.scans.PointCloud.filled_miss_directions`; each still stops at the
        first occupied voxel), so that a coarse grid leaves no holes between its rays
    hit_fill : also cast rays to the midpoints of grid-adjacent points on one surface
        (:meth:`~flexdrake.scans.PointCloud.filled_points`), so that a coarse grid leaves no
        unknown holes between its rays at a distance
    miss_above_m : the dense grid reaches this far above the highest point to hold what
        no-return rays cleared (the sky of a room without a ceiling); sideways and below, it
        covers the points and stations only
    seen_free : also mark free the voxels that lie in front of a station's returns over
        their whole angular footprint (:mod:`flexdrake.occupancy.visibility`: the space between
        neighbouring rays that OctoMap's ray traversal leaves unknown at a distance)
    seen_tol_m : range tolerance of that test, m (a voxel must lie this much in front)
    """

    resolution_m: float = 0.05
    max_range_m: float = 0.0
    padding_m: float = 0.5
    prob_hit: float = 0.7
    prob_miss: float = 0.4
    max_voxels: int = 40_000_000
    miss_range_m: float = 4.0
    miss_fill: bool = True
    miss_above_m: float = 2.0
    hit_fill: bool = True
    seen_free: bool = True
    seen_tol_m: float = 0.02

    def validate(self) -> None:
        if not (math.isfinite(self.resolution_m) and 0.005 <= self.resolution_m <= 1.0):
            raise SpecError(
                f"OccupancyConfig.resolution_m = {self.resolution_m!r}: expected 0.005 to 1 m"
            )
        if not (math.isfinite(self.max_range_m) and self.max_range_m >= 0):
            raise SpecError(
                f"OccupancyConfig.max_range_m = {self.max_range_m!r}: expected >= 0 m (0: none)"
            )
        if not (math.isfinite(self.miss_above_m) and self.miss_above_m >= 0):
            raise SpecError(
                f"OccupancyConfig.miss_above_m = {self.miss_above_m!r}: expected >= 0 m"
            )
        if not (math.isfinite(self.miss_range_m) and self.miss_range_m >= 0):
            raise SpecError(
                f"OccupancyConfig.miss_range_m = {self.miss_range_m!r}: expected >= 0 m (0: off)"
            )
        if not (math.isfinite(self.seen_tol_m) and self.seen_tol_m >= 0):
            raise SpecError(f"OccupancyConfig.seen_tol_m = {self.seen_tol_m!r}: expected >= 0 m")
        if not (math.isfinite(self.padding_m) and self.padding_m >= 0):
            raise SpecError(f"OccupancyConfig.padding_m = {self.padding_m!r}: expected >= 0 m")
        for name in ("prob_hit", "prob_miss"):
            v = getattr(self, name)
            if not (0.0 < v < 1.0):
                raise SpecError(f"OccupancyConfig.{name} = {v!r}: expected a probability in (0, 1)")
        if not self.prob_miss < 0.5 < self.prob_hit:
            raise SpecError(
                "OccupancyConfig: expected prob_miss < 0.5 < prob_hit, got "
                f"{self.prob_miss!r}, {self.prob_hit!r}"
            )


class OccupancyMap:
    """A probabilistic occupancy map (OctoMap) filled by ray insertion.

    >>> m = OccupancyMap(OccupancyConfig(resolution_m=0.05))        # doctest: +SKIP
    >>> for cloud in clouds: m.insert_cloud(cloud)                  # doctest: +SKIP
    """

    def __init__(self, config: OccupancyConfig | None = None):
        import pyoctomap

        self.config = OccupancyConfig() if config is None else config
        self.config.validate()
        self.tree = pyoctomap.OcTree(float(self.config.resolution_m))
        self.tree.setProbHit(float(self.config.prob_hit))
        self.tree.setProbMiss(float(self.config.prob_miss))
        self.stations: list[np.ndarray] = []
        self._lo = np.full(3, np.inf)
        self._hi = np.full(3, -np.inf)
        self._points_top = -np.inf
        self.n_points = 0
        self.n_misses = 0
        self.insert_time_s = 0.0
        self.miss_time_s = 0.0
        self.images: list = []  # one RangeImage per station (visibility.seen_free)
        self._hits: list[np.ndarray] = []  # voxel keys (k, 3) of every return inserted
        self._hit_grid = None
        self._pending: list[tuple] = []  # no-return rays waiting for every scan's points
        self.seen_time_s = 0.0
        self.seen_carved = 0

    def insert(self, points_W: np.ndarray, p_WS: np.ndarray) -> int:
        """Insert the rays from the station ``p_WS`` (3,) m to ``points_W`` (n, 3) m.
        Non-finite points are dropped. Returns the number of rays inserted."""
        P = np.asarray(points_W, np.float64).reshape(-1, 3)
        P = np.ascontiguousarray(P[np.isfinite(P).all(axis=1)])
        s = np.asarray(p_WS, np.float64).reshape(-1)
        if s.shape != (3,) or not np.isfinite(s).all():
            raise InputError(f"scanner station {p_WS!r}: expected 3 finite coordinates (m)")
        if len(P) == 0:
            return 0
        t = time.perf_counter()
        self.tree.insertPointCloud(
            P,
            s,
            max_range=float(self.config.max_range_m or -1.0),
        )
        self.insert_time_s += time.perf_counter() - t
        self.stations.append(s)
        self._hits.append(np.floor(P / float(self.config.resolution_m)).astype(np.int64))
        self._hit_grid = None  # (re)built from the hits when the no-return rays are cleared
        self._lo = np.minimum(self._lo, np.minimum(P.min(axis=0), s))
        self._hi = np.maximum(self._hi, np.maximum(P.max(axis=0), s))
        self._points_top = max(self._points_top, float(P[:, 2].max()), float(s[2]))
        self.n_points += len(P)
        return len(P)

    def insert_misses(
        self, p_WS: np.ndarray, directions: np.ndarray, max_range_m=None, image=None
    ) -> int:
        """Clear the no-return rays of one scan: from the station ``p_WS`` (3,) m along each
        of ``directions`` (m, 3) (unit vectors, world frame) up to the first occupied voxel
        less one voxel, and at most ``config.miss_range_m`` (and ``max_range_m``, the
        scanner's range, when known). Call it *after* that scan's points are inserted
        (:meth:`insert_cloud` does): a no-return ray may be a dropout on a dark wall, and
        only the wall's own points stop it there. With ``image`` (the scan's
        :class:`~flexdrake.occupancy.visibility.RangeImage`), a ray also stops short of the
        nearest return within a pixel of it (a grazing or dark patch of a surface whose own
        points are too sparse to mark its voxels occupied), and what each ray cleared is
        entered into the image (:func:`~flexdrake.occupancy.visibility.add_cleared`). Non-finite
        or zero directions are dropped.

        The segments go in with OctoMap's ``insertPointCloud(points, origin, max_range)``,
        which marks a ray free up to ``max_range`` and leaves an endpoint beyond it
        unmarked: the rays are grouped by their length rounded down to a voxel, one call
        per group, so no ray clears past its own limit. Of rays through the same half-voxel
        cell at the full range only one is cast and cleared (the others cross the same voxels, up to
        a voxel's width). Returns the number of no-return rays given (valid ones)."""
        s = np.asarray(p_WS, np.float64).reshape(-1)
        if s.shape != (3,) or not np.isfinite(s).all():
            raise InputError(f"scanner station {p_WS!r}: expected 3 finite coordinates (m)")
        D = np.asarray(directions, np.float64).reshape(-1, 3)
        norm = np.linalg.norm(D, axis=1)
        ok = np.isfinite(D).all(axis=1) & (norm > 1e-9)
        D = D[ok] / norm[ok, None]
        limit = float(self.config.miss_range_m)
        if max_range_m is not None and max_range_m > 0:
            limit = min(limit, float(max_range_m))
        if self.config.max_range_m > 0:
            limit = min(limit, float(self.config.max_range_m))
        r = float(self.config.resolution_m)
        if len(D) == 0 or limit < 2 * r:
            return 0
        t = time.perf_counter()
        n_rays = len(D)
        # rays through the same half-voxel cell at the full range cross nearly the same
        # voxels: cast and clear one of each; only
        # rays that are cast are cleared, so each cleared segment is checked on its own path
        # (cells of half a voxel at the full range: neighbouring kept rays stay within a
        # voxel of each other at every nearer range, so the traced voxels leave no gaps)
        ijk = np.floor(D * (2.0 * limit / r)).astype(np.int64) + (1 << 20)
        key = (ijk[:, 0] << 42) | (ijk[:, 1] << 21) | ijk[:, 2]
        from flexdrake.environment.keys import unique

        _, first = unique(key, return_index=True)
        D = D[np.sort(first)]
        # length of each ray: the first occupied voxel (unknown cells are passed), less one
        # voxel (its centre lies up to half a diagonal beyond its near face)
        reach = limit + 2 * r
        cap = None
        if image is not None:
            from flexdrake.occupancy.visibility import near_return_range

            cap = near_return_range(image, D) - r * (0.5 * math.sqrt(3) + 1.0)
        lengths = self._march(s, D, reach, limit, cap)
        if lengths is None:  # the hits' box is too large for a dense grid: OctoMap's castRay
            lengths = np.full(len(D), limit)
            end = np.zeros(3)
            cast = self.tree.castRay
            for i in range(len(D)):
                if cast(s, D[i], end, True, reach):
                    lengths[i] = min(limit, math.dist(s, end) - r * (0.5 * math.sqrt(3) + 1.0))
            if cap is not None:
                lengths = np.minimum(lengths, cap)
        # one insertion per length bin (a voxel wide): free up to the bin's lower edge
        k = np.floor(lengths / r + 1e-9).astype(np.int64)
        keep = k >= 1
        D, k = D[keep], k[keep]
        if image is not None:
            from flexdrake.occupancy.visibility import add_cleared

            add_cleared(image, D, k * r)  # what each ray cleared (its bin's lower edge)
        order = np.argsort(k, kind="stable")
        D, k = D[order], k[order]
        # (no bin at all when every ray stops within a voxel of the station)
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]]) if len(k) else np.zeros(0, int)
        bounds = np.r_[starts, len(k)]
        pairs = list(itertools.pairwise(bounds.tolist())) if len(k) else []
        for i, (a, b) in enumerate(pairs):
            edge = k[a] * r
            ends = np.ascontiguousarray(s + D[a:b] * (edge + r))
            # lazy (inner nodes updated once at the end) except the last, longest bin, which
            # holds most rays and lets OctoMap prune the uniform free space as it goes
            lazy = i < len(pairs) - 1
            self.tree.insertPointCloud(ends, s, max_range=float(edge), lazy_eval=lazy)
        if len(D):
            # the dense grid grows only upwards with what no-return rays clear (the open sky
            # of a room without a ceiling), at most miss_above_m over the highest point:
            # beyond the scanned footprint a few rays say little, and the robot works inside
            seg_top = float((s[2] + D[:, 2] * (k * r)).max())
            top = min(seg_top, self._points_top + float(self.config.miss_above_m))
            self._hi[2] = max(self._hi[2], top)
        self.miss_time_s += time.perf_counter() - t
        self.n_misses += n_rays
        return n_rays

    def _march(self, s, D, reach, limit, cap=None):
        """How far each no-return ray may clear (:func:`~flexdrake.occupancy.raymarch.march`
        over the returns inserted so far); None when their box is too large."""
        from flexdrake.occupancy.raymarch import hit_grid, march

        r = float(self.config.resolution_m)
        if self._hit_grid is None:
            # the grid takes repeated keys as they are: no unique pass needed
            keys = np.concatenate(self._hits) if self._hits else None
            self._hit_grid = hit_grid(keys, r, self.config.max_voxels)
        if self._hit_grid is None:
            return None
        return march(self._hit_grid, r, s, D, reach, limit, cap)

    def insert_cloud(self, cloud, station=None) -> int:
        """Insert a :class:`~flexdrake.scans.PointCloud` from its ``scanner_position_W``
        (or ``station`` (3,), m, for formats without one), then its no-return rays
        (``cloud.miss_directions``, if any) with :meth:`insert_misses`. Returns the number
        of point rays inserted."""
        s = cloud.scanner_position_W if station is None else station
        if s is None:
            raise InputError(
                f"{cloud.source or 'cloud'}: no scanner station (the format keeps none); "
                "pass --station X Y Z"
            )
        # the cloud's own station (given or not): its grid describes the rays from there
        own = cloud.scanner_position_W is not None and (
            station is None or np.allclose(station, cloud.scanner_position_W, atol=1e-9)
        )
        pts = cloud.filled_points() if self.config.hit_fill and own else cloud.points
        n = self.insert(pts, s)
        misses = getattr(cloud, "miss_directions", None)
        image = None
        if len(cloud.points) > 1 and (self.config.seen_free or misses is not None):
            from flexdrake.occupancy.visibility import range_image

            t = time.perf_counter()
            g = cloud.grid_index if own else None
            image = range_image(cloud.points, s, g)
            if self.config.seen_free:
                self.images.append(image)
            self.seen_time_s += time.perf_counter() - t
        if misses is not None and len(misses) and self.config.miss_fill:
            misses = cloud.filled_miss_directions()
        if misses is not None and len(misses):
            if not self.stations:
                self.stations.append(np.asarray(s, np.float64).reshape(3))
            # cleared when the map is read (flush): by then every scan's points are in, so
            # a no-return ray stops at a surface that another station saw, whatever the order
            self._pending.append((s, misses, getattr(cloud, "max_range_m", None), image))
        return n

    def flush(self) -> None:
        """Clear the queued no-return rays of every inserted cloud (:meth:`insert_cloud`
        queues them; :meth:`grid` and :attr:`bounds` flush first)."""
        while self._pending:
            self.insert_misses(*self._pending.pop(0))

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo (3,), hi (3,)) of every inserted point and station, m."""
        self.flush()
        if not self.stations:
            raise InputError("occupancy map: nothing inserted yet")
        return self._lo.copy(), self._hi.copy()

    def grid(self, lo=None, hi=None) -> VoxelGrid:
        """The map as a :class:`VoxelGrid` over [lo, hi] (default: the inserted bounds
        padded by ``padding_m``), aligned to OctoMap's voxels."""
        self.flush()
        r = float(self.config.resolution_m)
        if lo is None or hi is None:
            blo, bhi = self.bounds
            pad = self.config.padding_m
            lo = blo - pad if lo is None else np.asarray(lo, float)
            hi = bhi + pad if hi is None else np.asarray(hi, float)
        lo = np.floor(np.asarray(lo, float) / r) * r
        hi = np.ceil(np.asarray(hi, float) / r) * r
        dims = np.maximum(np.rint((hi - lo) / r).astype(np.int64), 1)
        if int(np.prod(dims)) > self.config.max_voxels:
            raise InputError(
                f"occupancy grid {tuple(dims)} = {int(np.prod(dims)):,} voxels at {r} m exceeds "
                f"{self.config.max_voxels:,}: the cloud spans {hi - lo} m (wrong unit? crop it)"
            )
        state = np.zeros(tuple(dims), np.uint8)
        centres, sizes, occupied = [], [], []
        for it in self.tree.begin_leafs():
            centres.append(it.getCoordinate())
            sizes.append(it.getSize())
            occupied.append(self.tree.isNodeOccupied(it))
        if centres:
            C = np.asarray(centres, float)
            S = np.asarray(sizes, float)
            O = np.asarray(occupied, bool)
            # leaves are cubes of 2^k voxels: fill each with its state
            for size in np.unique(S):
                sel = S == size
                k = round(size / r)
                a = np.rint((C[sel] - size / 2 - lo) / r).astype(np.int64)
                val = np.where(O[sel], OCCUPIED, FREE).astype(np.uint8)
                offs = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
                ijk = (a[:, None, :] + offs[None, :, :]).reshape(-1, 3)
                v = np.repeat(val, len(offs))
                ok = np.all((ijk >= 0) & (ijk < dims), axis=1)
                ijk, v = ijk[ok], v[ok]
                state[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = v
        if self.images:
            from flexdrake.occupancy.visibility import carve_seen

            t = time.perf_counter()
            self.seen_carved = carve_seen(state, lo, r, self.images, self.config.seen_tol_m)
            self.seen_time_s += time.perf_counter() - t
        return VoxelGrid(lo, r, state, np.array(self.stations).reshape(-1, 3))


def occupancy_map(environment) -> OccupancyMap | None:
    """The occupancy map of the rays an :class:`~flexdrake.environment.Environment` keeps
    (``environment.rays``: each scan's points, then its no-return rays, from its station),
    with its ``ray_config``; None without rays (CAD only, or scans without stations)."""
    rays = getattr(environment, "rays", None)
    if not rays:
        return None
    m = OccupancyMap(getattr(environment, "ray_config", None))
    for cloud, station in rays:
        m.insert_cloud(cloud, station)
    return m


def from_clouds(clouds, config: OccupancyConfig | None = None, stations=None) -> OccupancyMap:
    """An :class:`OccupancyMap` of every cloud, each from its own station (or from
    ``stations`` (k, 3), m, one per cloud, for formats without one)."""
    m = OccupancyMap(config)
    for i, c in enumerate(clouds):
        m.insert_cloud(c, None if stations is None else stations[i])
    return m


def nearest_unknown_centre(grid: VoxelGrid, points: np.ndarray, z_min=None) -> np.ndarray:
    """(n, 3) float, m: centre of the unknown voxel nearest each point (n, 3); a point outside
    the grid (where everything is unknown) gets itself back. Searches growing boxes of voxels
    around each point (no global search tree)."""
    P = np.asarray(points, float).reshape(-1, 3)
    out = P.copy()
    unk = grid.unknown_mask(z_min)
    r = grid.resolution_m
    dims = np.array(grid.dims)
    for n, p in enumerate(P):
        c = np.floor((p - grid.lo) / r).astype(np.int64)
        if np.any(c < 0) or np.any(c >= dims):
            continue
        half = 2
        while True:
            a = np.maximum(c - half, 0)
            b = np.minimum(c + half + 1, dims)
            sub = np.argwhere(unk[a[0] : b[0], a[1] : b[1], a[2] : b[2]])
            if len(sub):
                centres = (sub + a + 0.5) * r + grid.lo
                d = np.linalg.norm(centres - p, axis=1)
                # a nearer voxel could lie just outside this box only if d > the box's reach
                if d.min() <= half * r or (np.all(a == 0) and np.all(b == dims)):
                    out[n] = centres[np.argmin(d)]
                    break
            if np.all(a == 0) and np.all(b == dims):
                # no unknown voxel in the grid: the nearest unknown is beyond its boundary
                out[n] = np.clip(p, grid.lo, grid.hi)
                break
            half *= 2
    return out
