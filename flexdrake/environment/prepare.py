"""The stages before meshing: gather the input, clean it, subsample it by voxels, search the
neighbours once and estimate oriented normals from them.

Everything is vectorised numpy/scipy; no Python loop runs over points (only over chunks).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flexdrake.environment.keys import argsort, index_bound, unique
from flexdrake.environment.pca import (  # noqa: F401 (re-exported)
    CHUNK,
    TRUSTED_PLANARITY,
    smallest_eigenvector,
)
from flexdrake.environment.pca import pca_normals as _pca_normals
from flexdrake.environment.triangulate import parallel_map, split_map
from flexdrake.errors import InputError


@dataclasses.dataclass
class Gathered:
    """Points from one or more clouds, with what is known about where they were seen from.

    points : (n, 3) float, metres
    viewpoints : (n, 3) float, metres; NaN rows where the scanner position is unknown
    grid_index : (n, 2) int or None (only for a single structured scan)
    """

    points: np.ndarray
    viewpoints: np.ndarray
    grid_index: np.ndarray | None = None
    source: str = ""


def gather(cloud) -> Gathered:
    """Accept a ``PointCloud``, a list of them, or a (n, 3) array of points in metres."""
    if isinstance(cloud, np.ndarray):
        clouds = [cloud]
    elif isinstance(cloud, list | tuple):
        clouds = list(cloud)
    else:
        clouds = [cloud]
    if not clouds:
        raise InputError("mesh input: no point cloud given")
    pts, vps, grids, sources = [], [], [], []
    for c in clouds:
        if isinstance(c, np.ndarray):
            p, vp, grid, src = c, None, None, "array"
        else:
            p = c.points
            vp = getattr(c, "scanner_position_W", None)
            grid = getattr(c, "grid_index", None)
            src = getattr(c, "source", "") or "cloud"
        p = np.asarray(p, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"mesh input {src}: points must be (n, 3), got shape {p.shape}")
        pts.append(p)
        v = np.full_like(p, np.nan) if vp is None else np.broadcast_to(vp, p.shape)
        vps.append(v)
        grids.append(grid)
        sources.append(src)
    grid = grids[0] if len(clouds) == 1 and grids[0] is not None else None
    return Gathered(
        points=np.concatenate(pts),
        viewpoints=np.concatenate(vps),
        grid_index=None if grid is None else np.asarray(grid, dtype=np.int64),
        source="+".join(sources),
    )


def clean(g: Gathered, dedup: bool = True) -> tuple[Gathered, dict]:
    """Drop non-finite points and (with ``dedup``) exact duplicates; voxel subsampling merges
    duplicates anyway. Returns the cleaned input and counts."""
    n0 = len(g.points)
    finite = np.isfinite(g.points).all(axis=1)
    if not finite.all():
        g = _select(g, finite)
    dup = np.zeros(len(g.points), dtype=bool)
    if dedup:
        # Exact duplicates by a 64-bit hash of the coordinates' bit patterns (a false match
        # between distinct points has odds of about n**2 / 2**65).
        bits = np.ascontiguousarray(g.points + 0.0).view(np.uint64)  # + 0.0 turns -0.0 into 0.0
        h = (
            bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)
            ^ bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)
            ^ bits[:, 2] * np.uint64(0x165667B19E3779F9)
        )
        hs = np.sort(h)
        if len(hs) > 1 and (hs[1:] == hs[:-1]).any():  # (one value sort rules most out)
            _, first = unique(h, return_index=True)
            dup = np.ones(len(h), dtype=bool)
            dup[first] = False
            g = _select(g, ~dup)
    if len(g.points) < 3:
        raise InputError(
            f"mesh input {g.source}: {len(g.points)} usable points after cleaning (of {n0}); "
            "need at least 3 finite, distinct points"
        )
    return g, {"nonfinite": int((~finite).sum()), "duplicates": int(dup.sum())}


def _select(g: Gathered, mask: np.ndarray) -> Gathered:
    return Gathered(
        points=g.points[mask],
        viewpoints=g.viewpoints[mask],
        grid_index=None if g.grid_index is None else g.grid_index[mask],
        source=g.source,
    )


def _voxel_keys(points: np.ndarray, size: float, columns=None) -> np.ndarray:
    """(n,) int64 keys of the voxels of edge ``size`` holding each point, in x, y, z order
    (mixed radix over the occupied extent, so that they are as small as they can be: see
    :mod:`flexdrake.environment.keys`).

    ``columns``: the points' coordinates as three contiguous arrays, offset to start at 0
    (faster when keys are made several times)."""
    if columns is None:
        lo = points.min(axis=0)
        columns = [np.ascontiguousarray(points[:, a] - lo[a]) for a in range(3)]
    inv = 1.0 / size
    qs = [(c * inv).astype(np.int64) for c in columns]  # non-negative: truncation is floor
    dims = [index_bound(q) for q in qs]
    if dims[0] * dims[1] * dims[2] >= 2**62:
        raise InputError(
            f"voxel size {size:.3g} m is too small for a cloud "
            f"{np.ptp(points, axis=0).max():.3g} m across (more than 2**62 voxels in its "
            "bounding box); raise voxel_m or lower target_points"
        )
    key = qs[0] * dims[1]
    key += qs[1]
    key *= dims[2]
    key += qs[2]
    return key


def _search_voxel_size(points, columns, target: float, size: float, rounds: int = 8):
    """(size, keys): secant rounds on ``count ~ size**-alpha`` until the number of occupied
    voxels is within 80..110 % of ``target`` (alpha = 2, a surface, at first)."""
    tried: list[tuple[float, int]] = []
    for _ in range(rounds):
        keys = _voxel_keys(points, size, columns)
        count = len(unique(keys))
        tried.append((size, count))
        if 0.8 * target <= count <= 1.1 * target:
            break
        alpha = 2.0
        if len(tried) >= 2:
            (s0, c0), (s1, c1) = tried[-2], tried[-1]
            if s0 != s1 and c0 > 0 and c1 > 0 and c0 != c1:
                alpha = float(np.clip(-np.log(c1 / c0) / np.log(s1 / s0), 0.5, 3.0))
        size *= float((max(count, 1) / (0.95 * target)) ** (1.0 / alpha))
    else:
        keys = _voxel_keys(points, size, columns)
    return size, keys


def voxel_subsample(g: Gathered, target: int, voxel_m: float = 0.0) -> tuple[Gathered, float]:
    """Average the points in each voxel so that about ``target`` points remain.

    With ``voxel_m > 0`` that voxel size is used; else, when the cloud has more than ``target``
    points, the size is found by a few secant rounds on ``count ~ v**-alpha`` (alpha = 2 for a
    surface at first), until the count is within 80..110 % of ``target``. Returns the
    subsampled input and the voxel size used (0.0 when nothing was done). The grid index is
    dropped (the grid no longer applies).
    """
    p = g.points
    n = len(p)
    if voxel_m <= 0.0 and n <= target:
        return g, 0.0
    lo = p.min(axis=0)
    columns = [np.ascontiguousarray(p[:, a] - lo[a]) for a in range(3)]
    if voxel_m > 0.0:
        size = voxel_m
        keys = _voxel_keys(p, size, columns)
    else:
        extent = np.ptp(p, axis=0)
        area = 2.0 * (extent[0] * extent[1] + extent[1] * extent[2] + extent[0] * extent[2])
        size = max(float(np.sqrt(area / target)), 1e-6)
        if n > 8 * target:
            # First search on a random 1/f of the points for target/f voxels: the points per
            # voxel, hence the occupancy, are the same, and on a surface the size scales by
            # sqrt(f). The full cloud then needs one or two rounds only.
            f = n / (4.0 * target)
            pick = np.random.default_rng(0).integers(0, n, int(n / f))
            sub = [c[pick] for c in columns]
            size = _search_voxel_size(p[pick], sub, target / f, size * np.sqrt(f))[0]
            size /= np.sqrt(f)
        size, keys = _search_voxel_size(p, columns, target, size, rounds=4 if n > 8 * target else 8)
    uniq, inverse = unique(keys, return_inverse=True)
    counts = np.bincount(inverse, minlength=len(uniq)).astype(np.float64)
    out = np.empty((len(uniq), 3))
    vps = np.empty((len(uniq), 3))
    for axis in range(3):
        out[:, axis] = (
            np.bincount(inverse, weights=columns[axis], minlength=len(uniq)) / counts + lo[axis]
        )
        vps[:, axis] = (
            np.bincount(inverse, weights=g.viewpoints[:, axis], minlength=len(uniq)) / counts
        )
    return Gathered(points=out, viewpoints=vps, grid_index=None, source=g.source), size


def median_spacing(points: np.ndarray, samples: int = 20_000) -> float:
    """Median distance (metres) from a random sample of the points to their nearest other
    point (a kd-tree on all points; 0.0 when undefined)."""
    from scipy.spatial import cKDTree

    if len(points) < 2:
        return 0.0
    rng = np.random.default_rng(0)
    pick = rng.choice(len(points), min(samples, len(points)), replace=False)
    # An unbalanced, uncompacted tree builds twice as fast as the default, and leaves of 64
    # rather than 16 take a third off that (0.14 -> 0.09 s at 1e6 points); one query of 2e4
    # points needs no more.
    tree = cKDTree(points, leafsize=64, balanced_tree=False, compact_nodes=False)
    d, _ = tree.query(points[pick], k=2, workers=-1)
    d = d[:, 1][np.isfinite(d[:, 1])]
    return float(np.median(d)) if len(d) else 0.0


def locality_order(points: np.ndarray) -> np.ndarray:
    """(n,) permutation putting points that are close in space close in memory (coarse voxel
    order); it roughly halves the time of the neighbour search on large clouds."""
    extent = float(np.ptp(points, axis=0).max()) or 1.0
    cell = max(extent / 256.0, 1e-9)
    return argsort(_voxel_keys(points, cell))


@dataclasses.dataclass
class Neighbourhood:
    """The neighbour search, done once and shared by outliers, normals and triangles.

    idx : (n, m) int32, the nearest ``m`` neighbours of each point by distance, self excluded
    dist : (n, m) float32, metres (the search's own precision; half the memory of float64)
    normals : (n, 3) float, unit, oriented towards the viewpoint
    planarity : (n,) float, smallest eigenvalue / trace of the weighted covariance
    """

    idx: np.ndarray
    dist: np.ndarray
    normals: np.ndarray
    planarity: np.ndarray
    method: str


def _columns(points: np.ndarray) -> list[np.ndarray]:
    """Contiguous float32 coordinate columns, relative to the cloud's centre (fast gathers)."""
    c = points.mean(axis=0)
    return [np.ascontiguousarray(points[:, a] - c[a], dtype=np.float32) for a in range(3)]


def neighbours_kdtree(points: np.ndarray, ks: int, keep: int, sides: bool = False) -> Neighbourhood:
    """Search the ``ks`` nearest neighbours of every point once (Open3D's nearest neighbour
    search on coordinates relative to the cloud's centre, float32; measured 1.5 times faster
    than scipy's cKDTree at Ks = 50), estimate the normals from all of them and keep the
    nearest ``keep`` for the later stages. With ``sides``, the normals of points whose
    neighbourhood mixes two sheets (a thin wall's two faces) are estimated again without
    the other sheet (:func:`_other_side_normals`), and the rows whose kept neighbours
    mostly lie on another sheet (a sparse strip along a dense wall) get neighbours and
    normals from their own (:func:`flexdrake.environment.sheets.own_sheet`); without, they
    are the plain weighted PCA."""
    import open3d as o3d

    n = len(points)
    k = min(ks, n - 1)
    keep = min(keep, k)
    coords = _columns(points)
    rel = o3d.core.Tensor(np.ascontiguousarray(np.stack(coords, axis=1)))
    nns = o3d.core.nns.NearestNeighborSearch(rel)
    nns.knn_index()
    idx = np.empty((n, keep), dtype=np.int32)
    dist = np.empty((n, keep), dtype=np.float32)
    normals = np.empty((n, 3))
    planarity = np.empty(n)

    def chunk(s):
        e = min(s + step, n)
        i, d2 = nns.knn_search(rel[s:e], k + 1)
        i = i.numpy()
        d = np.sqrt(d2.numpy())  # float32: enough for the weights
        normals[s:e], planarity[s:e] = _pca_normals(coords, np.arange(s, e), i, d)
        # The nearest is the point itself (distance 0; with exact duplicates, perhaps its twin).
        idx[s:e] = i[:, 1 : keep + 1]
        dist[s:e] = d[:, 1 : keep + 1]

    # One chunk per thread: the search and the numpy work release the GIL. Chunks hold at
    # most 1e6 neighbour entries, whatever Ks, to bound memory.
    step = max(1000, min(CHUNK, 1_000_000 // (k + 1)))
    parallel_map(chunk, list(range(0, n, step)))
    if sides:
        from flexdrake.environment.sheets import own_sheet

        _other_side_normals(coords, idx, nns, rel, k, normals, planarity)
        own_sheet(coords, idx, dist, nns, rel, k, normals, planarity)
    return Neighbourhood(idx, dist, normals, planarity, "kdtree")


#: A point p farther off the plane of a trusted neighbour q (``pca.TRUSTED_PLANARITY``) than
#: this fraction of their distance (p more than asin(0.5) = 30 degrees off q's tangent
#: plane) lies on another surface.
OFF_PLANE = 0.5
#: ... or farther off it than this, metres, whatever their distance: a point of a face seen
#: sparsely, 2-3 cm from a densely seen wall it meets in a corner (its Ks neighbours
#: mostly on the wall, whose planes it is well within 30 degrees of), is on another
#: surface too (the 10 mm within which a surface counts as covered; five times the
#: scanner's range noise). On a curved surface a neighbour d away is d^2 / (2 r) off (1 cm
#: at d = 5 cm on a pipe of r = 12.5 cm), but a row and its neighbours there are alike:
#: only rows whose neighbourhood is not flat are looked at, and only flat neighbours are
#: dropped.
OFF_PLANE_M = 0.01
#: A row this far from flat (two sheets mixed give about 0.3; the largest is 1/3) is
#: looked at with all its Ks neighbours.
MIXED_PLANARITY = 0.1
#: Rounds of :func:`_other_side_normals`.
SIDE_ROUNDS = 2


def _off_plane(coords, normals, rows, nb, trusted):
    """(c, k) bool: the neighbours ``nb`` (c, k) of ``rows`` (c,) that are ``trusted`` (n,)
    and from whose tangent plane (``normals``, unsigned) the row's point lies more than
    ``OFF_PLANE`` of their distance, or more than ``OFF_PLANE_M`` (compiled:
    :func:`flexdrake.environment.agreement.off_plane_mask`, float32)."""
    from flexdrake.environment.agreement import off_plane_mask

    out = np.empty(nb.shape, dtype=bool)
    ratio2 = np.float32(OFF_PLANE**2)
    off2 = np.float32(OFF_PLANE_M**2) if OFF_PLANE_M > 0 else np.float32(-1.0)
    off_plane_mask(*coords, normals, rows, nb, trusted, ratio2, off2, out)
    return out


def _other_side_normals(coords, idx, nns, rel, k, normals, planarity) -> int:
    """Normals again, in place, without the neighbours that lie on another surface.

    Where a surface seen sparsely (a partition's far side, seen from one station at a
    slant) lies within the Ks neighbours of a densely seen one (the partition's near side,
    12 cm away), most of a sparse point's neighbours are on the other side: its weighted
    PCA then mixes the two sheets and its normal can fall into the wall's plane. A
    neighbour q on a flat patch (``TRUSTED_PLANARITY``) from whose plane p lies more than
    ``OFF_PLANE`` of their distance off is on another sheet (a chord of a surface within
    45 degrees of normal leaves its tangent plane by at most 22.5 degrees); the rows that
    have such a neighbour among their nearest ``idx`` get their normal from the others
    (``SIDE_ROUNDS`` rounds; the normals are unoriented here). Only rows whose own
    neighbourhood is not flat are looked at: a mixed one never is. Returns the rows redone."""
    redone = 0
    for _ in range(SIDE_ROUNDS):
        trusted = planarity <= TRUSTED_PLANARITY
        # Only a row whose own neighbourhood is not flat can have mixed two sheets.
        maybe = np.flatnonzero(~trusted)

        def find(s, trusted=trusted, maybe=maybe):
            rows = maybe[s]
            return _off_plane(coords, normals, rows, idx[rows], trusted).any(axis=1)

        todo = maybe[split_map(find, len(maybe))] if len(maybe) else maybe
        # A row far from flat may have the other sheet among its Ks neighbours only
        # (beyond the nearest kept): look again at all of those.
        # (In the first round only: the later ones look at what the first changed.)
        if redone == 0:
            todo = np.union1d(todo, np.flatnonzero(planarity > MIXED_PLANARITY))
        if len(todo) == 0:
            break
        redone += len(todo)

        def chunk(s, todo=todo, trusted=trusted):
            rows = todo[s : s + CHUNK]
            i, d2 = nns.knn_search(rel[rows.astype(np.int64)], k + 1)
            i = i.numpy().astype(np.int64)
            d = np.sqrt(d2.numpy())
            other = _off_plane(coords, normals, rows, i, trusted)
            # The other sheet's neighbours weigh nothing; the point itself (column 0) stays.
            other[:, 0] = False
            return rows, *_pca_normals(coords, rows, i, d, other)

        outs = parallel_map(chunk, list(range(0, len(todo), CHUNK)))
        for rows, nrm, pl in outs:
            normals[rows], planarity[rows] = nrm, pl
    return redone


def neighbours_grid(points: np.ndarray, grid_index: np.ndarray, ks: int, keep: int):
    """Neighbours of a structured scan from its row/column grid: the ``ks`` nearest (in 3D) of
    the points in a square window of the grid around each point. No tree is built."""
    n = len(points)
    rc = grid_index - grid_index.min(axis=0)
    rows, cols = rc.max(axis=0) + 1
    image = np.full((rows + 0, cols + 0), -1, dtype=np.int64)
    image[rc[:, 0], rc[:, 1]] = np.arange(n)
    # The smallest square window with about 1.5 Ks cells (rows and columns are anisotropic).
    w = max(1, int(np.ceil((np.sqrt(1.5 * ks + 1) - 1) / 2)))
    dr, dc = np.mgrid[-w : w + 1, -w : w + 1]
    off = np.c_[dr.ravel(), dc.ravel()]
    off = off[np.argsort((off**2).sum(axis=1), kind="stable")][1:]
    k = min(ks, len(off))
    keep = min(keep, k)
    idx = np.empty((n, keep), dtype=np.int32)
    dist = np.empty((n, keep), dtype=np.float32)
    normals = np.empty((n, 3))
    planarity = np.empty(n)
    coords = _columns(points)
    rc32, off32 = rc.astype(np.int32), off.astype(np.int32)
    image_flat = image.ravel().astype(np.int32)

    def chunk(s):
        e = min(s + CHUNK, n)
        r = rc32[s:e, 0:1] + off32[None, :, 0]
        c = rc32[s:e, 1:2] + off32[None, :, 1]
        inside = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        flat = np.where(inside, r * cols + c, 0)
        cand = np.where(inside, image_flat[flat], -1)
        safe = np.maximum(cand, 0)
        d2 = sum((x[safe] - x[s:e, None]) ** 2 for x in coords)
        d2[cand < 0] = np.inf
        part = np.argpartition(d2, k - 1, axis=1)[:, :k]
        dk = np.take_along_axis(d2, part, axis=1)
        o = np.argsort(dk, axis=1)
        part = np.take_along_axis(part, o, axis=1)
        dk = np.sqrt(np.take_along_axis(dk, o, axis=1).astype(np.float64))
        ik = np.take_along_axis(cand, part, axis=1)
        self_col = np.arange(s, e)[:, None]
        missing = ~np.isfinite(dk)
        # Rows with fewer than k valid points repeat their farthest valid neighbour in the PCA.
        n_ok = (~missing).sum(axis=1, keepdims=True)
        last = np.maximum(n_ok - 1, 0)
        ik_pca = np.where(missing, np.take_along_axis(ik, last, axis=1), ik)
        dk_pca = np.where(missing, np.take_along_axis(dk, last, axis=1), dk)
        ik_pca = np.where(ik_pca < 0, self_col, ik_pca)
        dk_pca = np.where(np.isfinite(dk_pca), dk_pca, 0.0)
        i_all = np.concatenate([self_col, ik_pca], axis=1)
        d_all = np.concatenate([np.zeros((e - s, 1)), dk_pca], axis=1)
        normals[s:e], planarity[s:e] = _pca_normals(coords, np.arange(s, e), i_all, d_all)
        idx[s:e] = np.where(missing, self_col, ik)[:, :keep]
        dist[s:e] = dk[:, :keep]

    parallel_map(chunk, list(range(0, n, CHUNK)))
    return Neighbourhood(idx, dist, normals, planarity, "grid")


def orient_normals(points, normals, viewpoints) -> tuple[np.ndarray, int]:
    """Flip normals to face the viewpoint of each point; points with an unknown viewpoint (NaN)
    face the centre of the bounding box of all points (right for a room scanned from inside).
    Returns the normals and the number of points that used the fallback."""
    from flexdrake.environment.agreement import face_viewpoints

    points, normals, viewpoints = (
        np.ascontiguousarray(a, dtype=np.float64) for a in (points, normals, viewpoints)
    )
    out = np.empty_like(normals)
    used = face_viewpoints(points, normals, viewpoints, out)  # compiled
    return out, int(used)


def outlier_mask(
    dist: np.ndarray, idx: np.ndarray, k: int, ratio: float, normals: np.ndarray | None = None
) -> np.ndarray:
    """(n,) bool, True for outliers by a *local* distance test.

    ``dist``, ``idx`` : (n, >=k) neighbour distances (metres) and indices. The mean distance
    ``m`` of each point to its ``k`` nearest neighbours is compared with the median ``m`` of
    those neighbours; the point is an outlier when it is more than ``ratio`` times larger
    (0 disables the test). A global test (mean plus 3 standard deviations, as PCL/Open3D's
    statistical filter) takes a region scanned sparsely (far away, at a grazing angle) for
    outliers: on the virtual test field it dropped 2 % of the points, all of them real, and
    the mesh lost 6 % of the visible surface. A point without a finite neighbour distance is
    an outlier. With ``normals`` (n, 3), only the neighbours whose normal agrees with the
    point's within 45 degrees (unsigned) make the median, when any does: a sparse strip
    along a dense wall is compared with itself, not with the wall."""
    n = len(dist)
    if ratio <= 0 or n == 0:
        return np.zeros(n, dtype=bool)
    from flexdrake.environment.agreement import agreeing_median, neighbour_means

    # The mean of each row's k nearest distances, then the median of its neighbours' means,
    # row by row (compiled; the rows split over the cores).
    def means(s):
        out = np.empty(s.stop - s.start)
        neighbour_means(dist[s], k, out)
        return out

    mean = split_map(means, n)

    nrm = np.zeros((1, 3)) if normals is None else normals

    def ref(s):
        out = np.empty(s.stop - s.start)
        rows = np.arange(s.start, s.stop)
        agreeing_median(mean, nrm, rows, idx[s, :k], np.cos(np.pi / 4), normals is not None, out)
        return out

    local = split_map(ref, n)
    out = ~np.isfinite(mean)
    ok = np.isfinite(local) & (local > 0)
    out |= ok & (mean > ratio * np.where(ok, local, 1.0))
    return out
