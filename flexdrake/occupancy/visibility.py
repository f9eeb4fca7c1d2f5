"""What a station saw, as a range image: the free space in front of its measured surfaces.

A terrestrial scanner samples its field of view on a grid of directions at one angular step.
The ray of each sample crossed free space up to its return; OctoMap's ray insertion
(:class:`~flexdrake.occupancy.map.OccupancyMap`) marks the voxels those rays cross. At a
distance the rays are further apart than a voxel, so voxels *between* neighbouring rays stay
unknown although the scanner saw the surface behind them: a speckle of unknown voxels in the
middle of seen space (with the committed test field, a few percent of the voxels around the
rubble).

This module closes that gap with the visibility of the range image itself. Each station's
returns are binned into a spherical image (elevation x azimuth pixels, 1.5 times the scan's
angular step, so that every pixel of a regular scan holds at least one return); a pixel keeps
its *nearest* return. A voxel is seen free from that station when every point of it lies
nearer than the nearest return of every pixel its angular footprint overlaps, less a range
tolerance:

    |c - s| + rho <= min over the footprint of r_min - tol,   rho = half the voxel diagonal

with the footprint the directions within asin(rho / |c - s|) of the centre's, widened by one
pixel on every side (a surface reaching into the footprint between two returns is caught by
the return beyond it; only what fits between neighbouring returns can hide). Pixels without a
return (outside the field of view, dropouts, no-return rays) count as range 0: nothing behind
them is called free. A voxel that holds a measured point is never free (its own return is in
its footprint). What this assumes is what every mesh of the scan assumes: no object thinner
than the scan's step hides between neighbouring returns.

Rectangle minima come from block-minimum images (windows of 2^a x 2^b pixels, built by
doubling, azimuth wrapped): four windows at the corners of a voxel's footprint rectangle
cover it exactly (a sparse table). The rectangle in (elevation, azimuth) holds the
footprint's cone (its azimuth half-width is asin(rho / d) / cos(|el| + asin(rho / d))).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexdrake.errors import InputError

# pixels no finer than this (a 0.036 deg scan would otherwise make 10^8 pixels); coarser
# pixels only take the minimum over more returns (fewer voxels free near depth edges)
MIN_PIXEL_RAD = math.radians(0.1)
PIXEL_OVER_STEP = 1.5
MAX_FOOTPRINT_RAD = math.radians(30.0)


@dataclass
class RangeImage:
    """The nearest return per pixel of one station.

    p_WS : (3,) float, m, the station
    pixel_el_rad, pixel_az_rad : pixel size in elevation and azimuth, rad
    r_min : (n_el, n_az) float32, m, nearest return in each pixel; 0 where none. Row i covers
        elevations [-pi/2 + i * pixel_el, ...), column j azimuths [-pi + j * pixel_az, ...)
    """

    p_WS: np.ndarray
    pixel_el_rad: float
    pixel_az_rad: float
    r_min: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(int(v) for v in self.r_min.shape)


def _angles(D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range (n,), elevation (n,), azimuth (n,)) of the vectors D (n, 3)."""
    r = np.linalg.norm(D, axis=1)
    el = np.arcsin(np.clip(D[:, 2] / np.maximum(r, 1e-300), -1.0, 1.0))
    az = np.arctan2(D[:, 1], D[:, 0])
    return r, el, az


def _pixels(D: np.ndarray, shape, pixel_el_rad: float, pixel_az_rad: float):
    """(range (m,), row (m,), column (m,)) of the vectors D (m, 3) in an image of ``shape``
    (n_el, n_az) with those pixel sizes."""
    r, el, az = _angles(D)
    i = np.clip(((el + math.pi / 2) / pixel_el_rad).astype(np.int64), 0, shape[0] - 1)
    j = np.clip(((az + math.pi) / pixel_az_rad).astype(np.int64), 0, shape[1] - 1)
    return r, i, j


def angular_steps(points: np.ndarray, p_WS: np.ndarray, grid_index=None) -> tuple[float, float]:
    """(elevation step, azimuth step), rad, of a scan of ``points`` (n, 3) m from ``p_WS``.

    With the scanner's grid (``grid_index`` (n, 2) row, col) the steps are the median angular
    differences between grid neighbours along each grid axis; without it, the median angle to
    each point's nearest neighbour (in direction) serves for both."""
    P = np.asarray(points, float).reshape(-1, 3)
    s = np.asarray(p_WS, float).reshape(3)
    _, el, az = _angles(P - s)
    if grid_index is not None and len(grid_index) == len(P) and len(P) > 1:
        from flexdrake.scans.cloud import grid_neighbours

        right, down, _ = grid_neighbours(grid_index)
        med = []
        for nb in (right, down):
            ok = nb >= 0
            if not ok.any():
                med.append((0.0, 0.0))
                continue
            de = np.abs(el[ok] - el[nb[ok]])
            da = np.abs(np.angle(np.exp(1j * (az[ok] - az[nb[ok]]))))
            med.append((float(np.median(de)), float(np.median(da))))
        # one grid axis runs along elevation, the other along azimuth
        (e1, a1), (e2, a2) = med
        e, a = (e1, a2) if e1 - a1 > e2 - a2 else (e2, a1)
        if e > 0 and a > 0:
            return e, a
    from scipy.spatial import cKDTree

    U = (P - s) / np.maximum(np.linalg.norm(P - s, axis=1), 1e-300)[:, None]
    if len(U) < 2:
        raise InputError("range image: a scan needs at least 2 points")
    sub = U if len(U) <= 200_000 else U[:: len(U) // 200_000]
    dist, _ = cKDTree(U).query(sub, k=2)
    step = float(np.median(2.0 * np.arcsin(np.clip(dist[:, 1] / 2.0, 0.0, 1.0))))
    return step, step


def range_image(points: np.ndarray, p_WS: np.ndarray, grid_index=None) -> RangeImage:
    """The :class:`RangeImage` of a scan: ``points`` (n, 3) m measured from ``p_WS`` (3,) m,
    with the scanner's ``grid_index`` (n, 2) when known (better steps)."""
    P = np.asarray(points, float).reshape(-1, 3)
    s = np.asarray(p_WS, float).reshape(3)
    fin = np.isfinite(P).all(axis=1)
    if grid_index is not None:
        grid_index = np.asarray(grid_index)[fin]
    P = P[fin]
    e_step, a_step = angular_steps(P, s, grid_index)
    n_el = max(1, math.floor(math.pi / max(PIXEL_OVER_STEP * e_step, MIN_PIXEL_RAD)))
    n_az = max(1, math.floor(2 * math.pi / max(PIXEL_OVER_STEP * a_step, MIN_PIXEL_RAD)))
    p_el, p_az = math.pi / n_el, 2 * math.pi / n_az
    r, i, j = _pixels(P - s, (n_el, n_az), p_el, p_az)
    img = np.full((n_el, n_az), np.inf, np.float32)
    np.minimum.at(img, (i, j), r.astype(np.float32))
    img[~np.isfinite(img)] = 0.0
    return RangeImage(s, p_el, p_az, img)


def _block_min(img: np.ndarray, a: int, b: int, rows: list) -> np.ndarray:
    """(n_el, n_az) float32: the minimum of ``img`` over [i, i + 2^a) x [j, j + 2^b) at each
    (i, j); azimuth wraps, rows beyond the image count as 0. ``rows`` caches the row
    minima by a (rows[0] is img)."""
    if not rows:
        rows.append(img)
    while len(rows) <= a:
        p, w = rows[-1], 1 << (len(rows) - 1)
        sh = np.zeros_like(p)
        sh[: max(0, p.shape[0] - w)] = p[w:]
        rows.append(np.minimum(p, sh))
    out = rows[a]
    for k in range(b):
        out = np.minimum(out, np.roll(out, -(1 << k), axis=1))
    return out


def seen_free(image: RangeImage, centres: np.ndarray, half_diag_m: float, tol_m: float):
    """(k,) bool: which voxels (centres (k, 3) m, half diagonal ``half_diag_m``) lie entirely
    in front of the returns of ``image``'s pixels over their angular footprint, by at least
    ``tol_m`` (see the module docstring)."""
    C = np.asarray(centres, float).reshape(-1, 3)
    out = np.zeros(len(C), bool)
    if len(C) == 0:
        return out
    n_el, n_az = image.shape
    d, el, az = _angles(C - image.p_WS)
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha = np.arcsin(np.clip(half_diag_m / d, 0.0, 1.0))
    ok = (d > 2.0 * half_diag_m) & (alpha <= MAX_FOOTPRINT_RAD)
    top = np.abs(el) + alpha
    ok &= top < math.pi / 2 - 1e-6
    idx = np.flatnonzero(ok)
    if len(idx) == 0:
        return out
    el, az, alpha, d, top = el[idx], az[idx], alpha[idx], d[idx], top[idx]
    beta = alpha / np.cos(top)  # azimuth half-width of the footprint
    i0 = np.floor((el - alpha + math.pi / 2) / image.pixel_el_rad).astype(np.int64)
    i1 = np.floor((el + alpha + math.pi / 2) / image.pixel_el_rad).astype(np.int64)
    j0 = np.floor((az - beta + math.pi) / image.pixel_az_rad).astype(np.int64)
    j1 = np.floor((az + beta + math.pi) / image.pixel_az_rad).astype(np.int64)
    # one pixel more on every side: a surface that reaches into the footprint between two
    # returns is then caught by the return beyond it (only what fits between neighbouring
    # returns can hide: the scan's own resolution)
    i0, i1, j0, j1 = i0 - 1, i1 + 1, j0 - 1, j1 + 1
    i0, i1 = np.clip(i0, 0, n_el - 1), np.clip(i1, 0, n_el - 1)
    wi = i1 - i0 + 1
    wj = j1 - j0 + 1
    full = wj >= n_az
    j0 = np.mod(j0, n_az)
    wj = np.where(full, n_az, wj)
    # a window of 2^a x 2^b (the largest powers within the rectangle) at each of its four
    # corners covers it exactly: the minimum over the four is the rectangle's (sparse table)
    a = np.floor(np.log2(wi)).astype(np.int64)
    b = np.floor(np.log2(wj)).astype(np.int64)
    need = d + half_diag_m + tol_m
    rows_cache: list = []
    keys = a * 64 + b
    for key in np.unique(keys):
        sel = np.flatnonzero(keys == key)
        ka, kb = int(key // 64), int(key % 64)
        block = _block_min(image.r_min, ka, kb, rows_cache)
        ia, ib = i0[sel], i1[sel] - (1 << ka) + 1
        ja, jb = j0[sel], np.mod(j0[sel] + wj[sel] - (1 << kb), n_az)
        m = np.minimum(
            np.minimum(block[ia, ja], block[ia, jb]), np.minimum(block[ib, ja], block[ib, jb])
        )
        out[idx[sel]] = m >= need[sel]
    return out


def carve_seen(state: np.ndarray, lo: np.ndarray, resolution_m: float, images, tol_m: float):
    """Mark the unknown voxels of ``state`` (nx, ny, nz; low corner ``lo`` (3,) m, edge
    ``resolution_m``) that some image sees free (:func:`seen_free`) as free. Returns the
    number of voxels changed."""
    from flexdrake.occupancy.voxels import FREE, UNKNOWN

    if not images:
        return 0
    cells = np.argwhere(state == UNKNOWN)
    if len(cells) == 0:
        return 0
    centres = np.asarray(lo, float) + (cells + 0.5) * resolution_m
    hd = 0.5 * math.sqrt(3.0) * resolution_m
    hit = np.zeros(len(cells), bool)
    for im in images:
        rest = np.flatnonzero(~hit)
        if len(rest) == 0:
            break
        hit[rest] = seen_free(im, centres[rest], hd, tol_m)
    c = cells[hit]
    state[c[:, 0], c[:, 1], c[:, 2]] = FREE
    return int(hit.sum())


def near_return_range(image: RangeImage, directions: np.ndarray) -> np.ndarray:
    """(m,) float, m: the nearest return of ``image`` within one pixel of each of
    ``directions`` (m, 3) (world frame, from the station); inf where no pixel there holds a
    return. A no-return ray next to returns may be a dropout on their surface (a dark or
    grazing patch): it clears space only up to here."""
    D = np.asarray(directions, float).reshape(-1, 3)
    n_el, n_az = image.shape
    _, i, j = _pixels(D, image.shape, image.pixel_el_rad, image.pixel_az_rad)
    r = np.where(image.r_min > 0, image.r_min, np.float32(np.inf))
    out = np.full(len(D), np.inf)
    for di in (-1, 0, 1):
        ii = np.clip(i + di, 0, n_el - 1)
        for dj in (-1, 0, 1):
            out = np.minimum(out, r[ii, np.mod(j + dj, n_az)])
    return out


def add_cleared(image: RangeImage, directions: np.ndarray, lengths_m: np.ndarray) -> None:
    """Enter no-return rays into ``image``: each of ``directions`` (m, 3) cleared space up to
    ``lengths_m`` (m,) m (as the occupancy map cleared it: never past the first occupied
    voxel or the nearest return beside it). A pixel keeps the smallest of its returns and
    its cleared lengths; one without either stays 0."""
    D = np.asarray(directions, float).reshape(-1, 3)
    L = np.asarray(lengths_m, float).reshape(-1)
    ok = np.isfinite(L) & (L > 0)
    D, L = D[ok], L[ok]
    if len(D) == 0:
        return
    _, i, j = _pixels(D, image.shape, image.pixel_el_rad, image.pixel_az_rad)
    cleared = np.full(image.shape, np.inf, np.float32)
    np.minimum.at(cleared, (i, j), L.astype(np.float32))
    r = image.r_min
    has = np.isfinite(cleared)
    image.r_min = np.where(
        r > 0, np.where(has, np.minimum(r, cleared), r), np.where(has, cleared, 0.0)
    ).astype(np.float32)
