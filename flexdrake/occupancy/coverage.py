"""Scan coverage: how much of a region the scans know, and where the next station should go.

:func:`coverage` reports the fractions of a box that are known free, occupied and unknown
(from an :class:`~flexdrake.occupancy.map.OccupancyMap`'s voxel grid) and ranks candidate
stations on a grid over the floor by the unknown volume of the region each would reveal: a ray
from the candidate to an unknown voxel reveals it when no *occupied* voxel lies before it
(unknown voxels on the way are taken as empty, the optimistic reading a surveyor uses when
choosing where to set up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError
from flexdrake.occupancy.map import FREE, OCCUPIED, UNKNOWN, VoxelGrid
from flexdrake.results import Result, Status


@dataclass
class CoverageResult(Result):
    """Known and unknown space in a region, and the best next station.

    region_m : [x0, y0, z0, x1, y1, z1], m
    free_fraction, occupied_fraction, unknown_fraction : of the region's volume
    unknown_volume_m3 : unknown volume in the region
    suggested_station_m : (3,) the candidate that reveals the most, or None
    revealed_volume_m3 : the unknown volume it would reveal (estimate from sampled voxels)
    candidates : list of {position_m, revealed_volume_m3}, best first (at most 10)
    """

    status: Status
    reason: str
    region_m: list[float]
    free_fraction: float
    occupied_fraction: float
    unknown_fraction: float
    unknown_volume_m3: float
    resolution_m: float
    suggested_station_m: list[float] | None = None
    revealed_volume_m3: float = 0.0
    candidates: list[dict] = field(default_factory=list)
    stations_m: list[list[float]] = field(default_factory=list)


def _blocked(
    grid: VoxelGrid, s: np.ndarray, T: np.ndarray, max_range: float, min_elevation_deg: float
) -> np.ndarray:
    """(m,) bool: the ray from s (3,) to each target T (m, 3) meets an occupied voxel before
    the target's own voxel, is longer than max_range, or points below the scanner's field of
    view (its blind cone under the tripod: elevation below min_elevation_deg)."""
    r = grid.resolution_m
    D = T - s
    L = np.linalg.norm(D, axis=1)
    step = 0.5 * r
    n = math.ceil(L.max() / step) + 1
    elevation = np.degrees(np.arcsin(np.clip(D[:, 2] / np.maximum(L, 1e-12), -1.0, 1.0)))
    out = (L > max_range) | (elevation < min_elevation_deg)
    dims = np.array(grid.dims)
    flat = grid.state.reshape(-1)
    stride = np.array([dims[1] * dims[2], dims[2], 1])
    for a in range(0, len(T), 2048):
        d, ln = D[a : a + 2048], L[a : a + 2048]
        u = d / np.maximum(ln, 1e-12)[:, None]
        t = np.arange(n) * step  # (n,)
        P = s + u[:, None, :] * t[None, :, None]  # (m, n, 3)
        ijk = np.floor((P - grid.lo) / r).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < dims), axis=2)
        k = np.where(inside, ijk @ stride, 0)
        st = np.where(inside, flat[k], UNKNOWN)
        before = t[None, :] < (ln[:, None] - 0.9 * r)
        out[a : a + 2048] |= np.any((st == OCCUPIED) & before, axis=1)
    return out


def coverage(
    grid: VoxelGrid,
    region_lo,
    region_hi,
    *,
    station_height_m: float = 1.5,
    candidate_spacing_m: float = 0.5,
    max_range_m: float = 80.0,
    min_elevation_deg: float = -60.0,
    samples: int = 4000,
    seed: int = 0,
) -> CoverageResult:
    """Fractions of the box [region_lo, region_hi] (m) known free / occupied / unknown, and
    the candidate station (on a ``candidate_spacing_m`` grid over the region's floor, at
    ``station_height_m`` above the region's bottom, standing in known free space) that
    reveals the most unknown volume of the region. ``min_elevation_deg`` is the lower edge
    of the scanner's field of view (-60 deg: the blind cone under the tripod), ``max_range_m``
    its range."""
    lo, hi = np.asarray(region_lo, float), np.asarray(region_hi, float)
    states = grid.region_states(lo, hi)
    n = states.size
    v = grid.resolution_m**3
    frac = {
        k: float(np.count_nonzero(states == s)) / n
        for k, s in (("free", FREE), ("occupied", OCCUPIED), ("unknown", UNKNOWN))
    }
    unknown_volume = frac["unknown"] * float(np.prod(hi - lo))
    res = CoverageResult(
        Status.OK,
        "",
        [*lo.tolist(), *hi.tolist()],
        frac["free"],
        frac["occupied"],
        frac["unknown"],
        unknown_volume,
        grid.resolution_m,
        stations_m=grid.stations.tolist(),
    )
    r = grid.resolution_m
    axes = [np.arange(lo[a] + r / 2, hi[a], r) for a in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    unknown = centres[states.reshape(-1) == UNKNOWN]
    if len(unknown) == 0:
        res.reason = "the region holds no unknown space"
        return res
    rng = np.random.default_rng(seed)
    if len(unknown) > samples:
        unknown = unknown[rng.choice(len(unknown), samples, replace=False)]
    weight = frac["unknown"] * n * v / len(unknown)  # m^3 per sampled voxel
    z = lo[2] + station_height_m
    xs = np.arange(lo[0] + candidate_spacing_m / 2, hi[0], candidate_spacing_m)
    ys = np.arange(lo[1] + candidate_spacing_m / 2, hi[1], candidate_spacing_m)
    cand = np.array([(x, y, z) for x in xs for y in ys], float).reshape(-1, 3)
    if len(cand):
        # a tripod stands on the floor: the column under the station must be known free
        zs = np.arange(lo[2] + 0.2, z + 1e-9, 0.5 * r)
        col = cand[:, None, :].repeat(len(zs), axis=1)
        col[:, :, 2] = zs[None, :]
        free = (grid.classify(col.reshape(-1, 3)) == FREE).reshape(len(cand), -1).all(axis=1)
        cand = cand[free]
    if len(cand) == 0:
        res.reason = "no candidate station stands in known free space in the region"
        return res
    ranked = []
    for s in cand:
        seen = ~_blocked(grid, s, unknown, max_range_m, min_elevation_deg)
        ranked.append((float(seen.sum()) * weight, s))
    ranked.sort(key=lambda e: -e[0])
    res.candidates = [
        {"position_m": s.tolist(), "revealed_volume_m3": vol} for vol, s in ranked[:10]
    ]
    best_vol, best = ranked[0]
    if best_vol <= 0:
        res.reason = "no candidate station sees any of the unknown space"
        return res
    res.suggested_station_m = best.tolist()
    res.revealed_volume_m3 = best_vol
    return res


def parse_region(values) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) from X0 Y0 Z0 X1 Y1 Z1 (m); InputError naming the problem."""
    v = np.asarray(values, float).reshape(-1)
    if v.shape != (6,) or not np.isfinite(v).all():
        raise InputError(f"--region: expected 6 finite numbers X0 Y0 Z0 X1 Y1 Z1 (m), got {values}")
    lo, hi = v[:3], v[3:]
    if not np.all(hi > lo):
        raise InputError(f"--region: expected X1 > X0, Y1 > Y0, Z1 > Z0, got {v.tolist()}")
    return lo, hi
