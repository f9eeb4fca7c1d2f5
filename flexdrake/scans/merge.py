"""Merge scans into one cloud, optionally refining each scan's pose by point-to-plane ICP
(open3d) against the scans merged before it."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from flexdrake.errors import ScanError
from flexdrake.progress import bar
from flexdrake.results import Result, Status
from flexdrake.scans.cloud import PointCloud, as_matrix4, concatenate


@dataclasses.dataclass
class MergeResult(Result):
    """Outcome of :func:`merge`.

    Attributes
    ----------
    status : Status.OK (merged; ICP, when asked, aligned every scan to at least
        ``min_fitness``) or Status.FAILED (ICP left some scan overlapping poorly)
    reason : human-readable explanation
    cloud : the merged PointCloud (world, metres); not in ``to_dict``
    transforms : list of (4, 4) float, the correction applied to each scan after its
        initial pose (identity for the first scan and when ICP is off)
    fitness_before, fitness_after : list of float, one per scan, fraction of the scan's
        (downsampled) points with a correspondence within ``max_correspondence_m``
        (1.0 for scan 0; without ICP, both None: not measured)
    rmse_before, rmse_after : list of float, metres, RMSE of those correspondences
    refined : whether ICP refined the poses
    """

    status: Status
    reason: str
    cloud: PointCloud = dataclasses.field(metadata={"json": False})
    transforms: list[np.ndarray]
    fitness_before: list[float | None]
    fitness_after: list[float | None]
    rmse_before: list[float | None]
    rmse_after: list[float | None]
    refined: bool = False
    min_fitness: float = 0.3


def _prepared(cloud: PointCloud, voxel_m: float):
    import open3d as o3d

    pcd = cloud.to_open3d().voxel_down_sample(voxel_m)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel_m, max_nn=30))
    if cloud.scanner_position_W is not None:
        pcd.orient_normals_towards_camera_location(cloud.scanner_position_W)
    return pcd


def _icp(cloud, target_cloud, source, target, T, voxel_m, dmax, max_iterations):
    """Point-to-plane ICP, coarse to fine: voxel x4, x2, x1, correspondences 2 x voxel."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    for level in (4.0, 2.0, 1.0):
        v = voxel_m * level
        src = source if level == 1.0 else _prepared(cloud, v)
        tgt = target if level == 1.0 else _prepared(target_cloud, v)
        res = reg.registration_icp(
            src,
            tgt,
            max(dmax, 2.0 * v) if level > 1.0 else dmax,
            T,
            reg.TransformationEstimationPointToPlane(),
            reg.ICPConvergenceCriteria(max_iteration=max_iterations),
        )
        T = np.asarray(res.transformation)
    return T


def _fpfh_ransac(cloud, target_cloud, voxel_m, seed):
    """X_target_source (4, 4) from FPFH feature matching and RANSAC (open3d)."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(int(seed))

    def features(c):
        p = _prepared(c, voxel_m)
        f = reg.compute_fpfh_feature(
            p, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * voxel_m, max_nn=100)
        )
        return p, f

    src, fs = features(cloud)
    tgt, ft = features(target_cloud)
    d = 1.5 * voxel_m
    res = reg.registration_ransac_based_on_feature_matching(
        src,
        tgt,
        fs,
        ft,
        True,
        d,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [
            reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            reg.CorrespondenceCheckerBasedOnDistance(d),
        ],
        reg.RANSACConvergenceCriteria(100000, 0.999),
    )
    return np.asarray(res.transformation)


#: coarse (global) registration methods by name: (cloud, target, voxel_m, seed) -> 4x4.
COARSE = {"none": None, "fpfh": _fpfh_ransac}


def merge(
    clouds: list[PointCloud],
    icp: bool = False,
    voxel_m: float = 0.05,
    max_correspondence_m: float | None = None,
    initial: list[Any] | None = None,
    max_iterations: int = 60,
    min_fitness: float = 0.3,
    coarse: str = "none",
    coarse_voxel_m: float = 0.25,
    seed: int = 0,
) -> MergeResult:
    """Merge ``clouds`` (each already in world by its pose) into one.

    Parameters
    ----------
    clouds : list of PointCloud
    icp : refine each scan (after the first) by multi-scale point-to-plane ICP against the
        union of the scans before it
    voxel_m : float, metres, voxel size for the downsampled copies ICP works on
    max_correspondence_m : float, metres, correspondence distance of the finest ICP level
        and of the reported fitness/RMSE (default ``2 * voxel_m``)
    initial : optional list of X_W_Wi (4x4 or RigidTransform), one per cloud, applied
        before ICP (a rough manual alignment)
    min_fitness : below this final fitness (some scan), status is FAILED ("overlaps poorly")
    coarse : "none", or "fpfh": before ICP, a global registration (FPFH features + RANSAC,
        open3d) on copies downsampled to ``coarse_voxel_m``; ICP then starts from both the
        given pose and the RANSAC pose and keeps the better fit (for scans whose relative
        pose is unknown)
    seed : random seed of the RANSAC step
    """
    import open3d as o3d

    clouds = list(clouds)
    if not clouds:
        raise ScanError("merge: no clouds given")
    if voxel_m <= 0:
        raise ScanError(f"merge: voxel_m must be positive, got {voxel_m}")
    dmax = 2.0 * voxel_m if max_correspondence_m is None else float(max_correspondence_m)
    if dmax <= 0:
        raise ScanError(f"merge: max_correspondence_m must be positive, got {dmax}")
    if coarse not in COARSE:
        raise ScanError(f"merge: coarse={coarse!r} unknown (expected one of {', '.join(COARSE)})")
    if initial is not None:
        if len(initial) != len(clouds):
            raise ScanError(f"merge: {len(initial)} initial poses for {len(clouds)} clouds")
        clouds = [c.transformed(as_matrix4(X)) for c, X in zip(clouds, initial, strict=True)]
    reg = o3d.pipelines.registration
    placed = [clouds[0]]
    transforms = [np.eye(4)]
    if not icp:
        none = [None] * len(clouds)
        return MergeResult(
            Status.OK,
            f"{len(clouds)} scan(s) merged by their given poses (no ICP: alignment not checked)",
            concatenate(clouds, source="merged"),
            [np.eye(4) for _ in clouds],
            none, list(none), list(none), list(none),
            refined=False, min_fitness=min_fitness,
        )  # fmt: skip
    fb, fa, rb, ra = [1.0], [1.0], [0.0], [0.0]
    for cloud in bar(clouds[1:], desc="ICP merge", unit="scan"):
        target_cloud = concatenate(placed)
        target = _prepared(target_cloud, voxel_m)
        source = _prepared(cloud, voxel_m)
        before = reg.evaluate_registration(source, target, dmax, np.eye(4))
        starts = [np.eye(4)]
        if coarse != "none":
            starts.append(COARSE[coarse](cloud, target_cloud, coarse_voxel_m, seed))
        best = None
        for start in starts:
            T = _icp(cloud, target_cloud, source, target, start, voxel_m, dmax, max_iterations)
            score = reg.evaluate_registration(source, target, dmax, T)
            key = (score.fitness, -score.inlier_rmse)
            if best is None or key > best[2]:
                best = (T, score, key)
        T, after, _ = best
        fb.append(float(before.fitness))
        rb.append(float(before.inlier_rmse))
        fa.append(float(after.fitness))
        ra.append(float(after.inlier_rmse))
        transforms.append(T)
        placed.append(cloud.transformed(T))
    merged = concatenate(placed, source="merged")
    worst = int(np.argmin(fa))
    if fa[worst] < min_fitness:
        status = Status.FAILED
        reason = (
            f"scan {worst} ({clouds[worst].source}) overlaps poorly after ICP: fitness "
            f"{fa[worst]:.2f} < {min_fitness} within {dmax:.3g} m; give a rough initial pose"
        )
    else:
        status = Status.OK
        reason = f"{len(clouds)} scans aligned, worst fitness {fa[worst]:.2f}"
    return MergeResult(
        status, reason, merged, transforms, fb, fa, rb, ra, refined=True, min_fitness=min_fitness
    )
