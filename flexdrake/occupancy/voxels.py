"""Dense voxel states over a box: what the scanners saw (``UNKNOWN``, ``FREE``,
``OCCUPIED``), as :class:`~flexdrake.occupancy.map.OccupancyMap` hands them out."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
STATE_NAMES = {UNKNOWN: "unknown", FREE: "free", OCCUPIED: "occupied"}


@dataclass
class VoxelGrid:
    """Dense voxel states over a box.

    origin : (3,) float, m, the low corner of voxel (0, 0, 0)
    resolution_m : voxel edge, m
    state : (nx, ny, nz) uint8, UNKNOWN / FREE / OCCUPIED
    stations : (k, 3) float, m, the scanner positions that made it
    """

    origin: np.ndarray
    resolution_m: float
    state: np.ndarray
    stations: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def dims(self) -> tuple[int, int, int]:
        return tuple(int(v) for v in self.state.shape)

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.origin, float)

    @property
    def hi(self) -> np.ndarray:
        return self.lo + self.resolution_m * np.array(self.dims)

    def index(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(ijk (n, 3) int64, inside (n,) bool) of the voxels holding ``points`` (n, 3), m."""
        p = np.asarray(points, float).reshape(-1, 3)
        ijk = np.floor((p - self.lo) / self.resolution_m).astype(np.int64)
        inside = np.all((ijk >= 0) & (ijk < np.array(self.dims)), axis=1)
        return ijk, inside

    def classify(self, points: np.ndarray) -> np.ndarray:
        """(n,) uint8 states at ``points`` (n, 3), m; outside the grid: UNKNOWN."""
        ijk, inside = self.index(points)
        out = np.full(len(ijk), UNKNOWN, np.uint8)
        k = ijk[inside]
        out[inside] = self.state[k[:, 0], k[:, 1], k[:, 2]]
        return out

    def centres(self, mask: np.ndarray) -> np.ndarray:
        """(k, 3) float, m: centres of the voxels where ``mask`` (dims) is True."""
        return (np.argwhere(mask) + 0.5) * self.resolution_m + self.lo

    def region_states(self, lo, hi) -> np.ndarray:
        """States of the voxels whose centres lie in the box [lo, hi] (m); voxels of the box
        outside the grid count as UNKNOWN."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            raise InputError(f"region: expected X0 Y0 Z0 X1 Y1 Z1 with X1 > X0 ..., got {lo}, {hi}")
        r = self.resolution_m
        axes = [np.arange(lo[a] + r / 2, hi[a], r) for a in range(3)]
        n = [len(a) for a in axes]
        if min(n) == 0:
            raise InputError(f"region {lo}..{hi}: smaller than one voxel ({r} m)")
        if int(np.prod(n)) > 50_000_000:
            raise InputError(f"region {lo}..{hi}: {np.prod(n):,} voxels, too large")
        P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return self.classify(P).reshape(n)

    def fractions(self, lo, hi) -> dict[str, float]:
        """Fractions (0..1) of the box [lo, hi] that are known free, occupied and unknown."""
        s = self.region_states(lo, hi)
        n = s.size
        return {
            "free": float(np.count_nonzero(s == FREE)) / n,
            "occupied": float(np.count_nonzero(s == OCCUPIED)) / n,
            "unknown": float(np.count_nonzero(s == UNKNOWN)) / n,
        }

    def mark_free(self, centres: np.ndarray, radii: np.ndarray) -> int:
        """Mark every unknown voxel that meets one of the spheres (centres (k, 3), radii
        (k,), m) as known free (the robot stood there). Returns the number of voxels changed.
        Occupied voxels stay occupied (the room's mesh decides there). All spheres at once:
        per sphere the box of voxels it can reach, and the exact sphere-box distance test."""
        c = np.asarray(centres, float).reshape(-1, 3)
        rad = np.broadcast_to(np.asarray(radii, float), (len(c),))
        r = self.resolution_m
        dims = np.array(self.dims)
        a = np.clip(np.floor((c - rad[:, None] - self.lo) / r).astype(np.int64), 0, dims)
        b = np.clip(np.floor((c + rad[:, None] - self.lo) / r).astype(np.int64) + 1, 0, dims)
        keep = np.all(b > a, axis=1)
        # only boxes holding an unknown voxel can change anything (a summed-volume table)
        S = np.zeros(tuple(dims + 1), np.int32)
        S[1:, 1:, 1:] = (self.state == UNKNOWN).cumsum(0).cumsum(1).cumsum(2)
        n_unk = sum(
            (-1) ** (3 - sum(bits))
            * S[tuple(np.where(bits[k], b[:, k], a[:, k]) for k in range(3))]
            for bits in itertools.product((0, 1), repeat=3)
        )
        keep &= n_unk > 0
        c, rad, a, n = c[keep], rad[keep], a[keep], (b - a)[keep]
        hit = np.zeros(self.state.size, bool)
        stride = np.array([dims[1] * dims[2], dims[2], 1])
        order = np.argsort(n.max(axis=1), kind="stable")  # similar boxes in one batch
        for s in range(0, len(order), 2048):
            i = order[s : s + 2048]
            K = n[i].max(axis=0)
            d2, flat = [], []
            for k in range(3):
                off = np.arange(K[k])
                ix = a[i, k, None] + off  # (m, K) voxel indices along the axis
                lo_c = self.lo[k] + ix * r
                ck = c[i, k, None]
                g = np.maximum(np.maximum(lo_c - ck, ck - (lo_c + r)), 0.0) ** 2
                g[off[None, :] >= n[i, k, None]] = np.inf  # beyond this sphere's box
                d2.append(g)
                flat.append(np.minimum(ix, dims[k] - 1) * stride[k])
            # squared distance from the centre to each voxel box (same sums as per sphere)
            meet = (d2[0][:, :, None, None] + d2[1][:, None, :, None]) + d2[2][
                :, None, None, :
            ] <= (rad[i] ** 2)[:, None, None, None]
            idx = (flat[0][:, :, None, None] + flat[1][:, None, :, None]) + flat[2][
                :, None, None, :
            ]
            hit[idx[meet]] = True
        state = self.state.reshape(-1)
        sel = hit & (state == UNKNOWN)
        state[sel] = FREE
        return int(sel.sum())

    def unknown_mask(self, z_min: float | None = None) -> np.ndarray:
        """(dims) bool: unknown voxels; with ``z_min``, voxels entirely below z_min are
        left out (the crawler's floor rule)."""
        m = self.state == UNKNOWN
        if z_min is not None:
            top = self.lo[2] + self.resolution_m * (np.arange(self.dims[2]) + 1)
            m = m & (top > z_min)[None, None, :]
        return m
