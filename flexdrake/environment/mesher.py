"""Mesh a point cloud into an environment mesh: :func:`mesh_cloud` and its backends.

Stages (timed one by one in ``MeshResult.stats["timings_s"]``):

1. ``clean``: drop non-finite points and exact duplicates;
2. ``subsample``: average by voxels down to ``target_points``; a cloud that needs no
   subsampling is still regularised by voxels of ``regularise`` times its median point spacing;
3. ``neighbours``: one search of the Ks nearest neighbours (kd-tree, or the scan grid), reused by
   the outlier test, the distance-weighted PCA normals (oriented to the scanner) and the mesher;
4. ``mesh``: the backend (``paper``: local projection triangulation with consensus;
   ``poisson`` / ``bpa``: Open3D's screened Poisson and ball pivoting, for comparison);
5. ``merge``: planar regions re-triangulated (``paper`` only; counts before/after reported);
   then ``shadow`` (``paper`` only): holes no wider than ``shadow_max_m`` that no scanner
   ray crosses are closed (:mod:`flexdrake.environment.shadow`), and flat faces sampled
   too sparsely to triangulate (scan lines 10-30 cm apart at grazing incidence) are laid
   on their planes where no ray crosses them (:mod:`flexdrake.environment.sparse`), and the
   pipes and tanks round the holes left (their grazing flanks) are laid on their fitted
   cylinders where no ray crosses them (:mod:`flexdrake.environment.cylinders`,
   :mod:`flexdrake.environment.tanks`); last, with the stations' poses, the rims whose
   view a nearer object cut off are carried on in their plane by about a scan line
   (:mod:`flexdrake.environment.rims`);
6. ``simplify``: quadric decimation to the preset's face and vertex budget, when over it;
7. ``deviation``: distances of (a random sample of) the cleaned input points to the output
   mesh (outliers and points merged by the voxels included; a point over a hole is measured to
   the nearest face, so holes show up as large distances): mean, p99 and max.

The ``paper`` mesher is close to PCL's greedy projection triangulation (Marton et al. 2009):
local projection to the tangent plane, angle bounds, consensus between neighbours, then a merge
of coplanar faces; see :mod:`flexdrake.environment.triangulate` and
:mod:`flexdrake.environment.merge`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import numpy as np

from flexdrake import progress
from flexdrake.environment import freespace, prepare
from flexdrake.environment.allocator import keep_freed_memory
from flexdrake.environment.config import MeshConfig
from flexdrake.environment.crossing import aside
from flexdrake.environment.fill import close_gaps
from flexdrake.environment.keys import unique
from flexdrake.environment.laying import cylinder_fillings
from flexdrake.environment.merge import merge_planar
from flexdrake.environment.rims import occluder_scene, rim_extensions, stations_of
from flexdrake.environment.shadow import RAY_MARGIN_M, close_shadows, patch_cell
from flexdrake.environment.sparse import sparse_patches
from flexdrake.environment.triangulate import triangulate
from flexdrake.errors import InputError, SpecError
from flexdrake.results import Result, Status


@dataclasses.dataclass
class MeshResult(Result):
    """The outcome of :func:`mesh_cloud`.

    Attributes
    ----------
    status : Status.OK, or Status.FAILED when no face could be made
    reason : why it failed (empty when ok)
    stats : dict: ``method``, ``n_points_in``, ``n_points_used``, ``voxel_m``, ``outliers``,
        ``faces_before_merge``, ``faces``, ``vertices``, ``area_m2``, ``deviation_mean_m``,
        ``deviation_p99_m``, ``deviation_max_m``, the fill stage's counts
        (``relaxed_faces``, ``stitch_faces``, ``holes``, ``holes_filled``, ``fill_faces``,
        ``fill_diameter_max_m``), the shadow stage's (``shadow_loops``, ``shadow_narrow``,
        ``shadow_closed``, ``shadow_crossed``, ``shadow_rims``, ``shadow_curved_faces``,
        ``shadow_faces``, ``shadow_width_max_m``, ``shadow_tubes_crossed``, ...; see
        :func:`flexdrake.environment.shadow.close_shadows`), the sparse faces'
        (``sparse_sets``, ``sparse_patches``, ``sparse_faces``; see
        :func:`flexdrake.environment.sparse.sparse_patches`), the laid pipes'
        (``cylinder_seeds``, ``cylinder_tubes``, ``cylinder_faces``, ``cylinder_s``) and
        tanks' (``tank_seeds``, ``tank_tubes``, ``tank_faces``, ``tank_s``; see
        :func:`flexdrake.environment.laying.cylinder_fillings`), the rims carried on
        (``rim_edges``, ``rim_faces``, ``rim_s``; see
        :func:`flexdrake.environment.rims.rim_extensions`),
        ``timings_s`` (per stage) and ``total_s``
    mesh : trimesh.Trimesh (metres), empty when status is not ok (not in :meth:`to_dict`)

    ``to_dict()`` gives ``status``, ``reason``, then the figures of ``stats``.
    """

    status: Status
    reason: str
    stats: dict = dataclasses.field(default_factory=dict, metadata={"json": False})
    mesh: object = dataclasses.field(default=None, metadata={"json": False})

    def extra_dict(self) -> dict:
        return dict(self.stats)


@dataclasses.dataclass
class Prepared:
    """What the backends receive: cleaned, subsampled points with normals and neighbours.

    points, normals : (n, 3) float (metres; unit, oriented to the scanner)
    valid : (n,) bool, not an outlier
    hood : prepare.Neighbourhood
    ray_origins, ray_ends : (r, 3) float, metres: a sample of the scanner's rays (station to
        return) of the cleaned input, the points with a known scanner position only
    stations : (s, 3) float, metres: the distinct scanner positions (none without poses)
    """

    points: np.ndarray
    normals: np.ndarray
    valid: np.ndarray
    hood: prepare.Neighbourhood
    ray_origins: np.ndarray | None = None
    ray_ends: np.ndarray | None = None
    stations: np.ndarray | None = None


#: Most scanner rays the shadow stage tests its fillings against.
SHADOW_RAYS = 300_000
#: Cells of the free-space grid of a cloud without poses, in median point spacings.
FREE_CELL = 2.0
#: Stand-in rays (from the normals' free space) for a cloud without poses: fewer than the
#: scanner's, each walked through the grid (10^5: 1.1 s of CPU at 10^6 points).
NORMAL_RAYS = 100_000


def _rays(g, n: int = SHADOW_RAYS) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``n`` rays (origins, ends) (r, 3) of the gathered input ``g``, drawn at random
    (seed 0) among the points with a known scanner position."""
    known = np.flatnonzero(np.isfinite(g.viewpoints).all(axis=1))
    if len(known) > n:
        known = np.sort(np.random.default_rng(0).choice(known, n, replace=False))
    return g.viewpoints[known], g.points[known]


def _paper(prep: Prepared, cfg: MeshConfig, stats: dict, timings: dict):
    # The scan's spacing at each point (its 6th neighbour's distance): the fill stage's and
    # the rims' length scale.
    point_spacing = prep.hood.dist[:, min(5, prep.hood.dist.shape[1] - 1)]
    t = time.perf_counter()
    faces, tri_stats, spare, spare_priority = triangulate(
        prep.points, prep.normals, prep.hood.idx, prep.hood.dist, prep.valid, cfg, True
    )
    stats.update({f"triangles_{k}": v for k, v in tri_stats.items()})
    timings["mesh"] = time.perf_counter() - t
    t = time.perf_counter()
    if cfg.fill_gap > 0:
        m = min(cfg.fan_candidates, prep.hood.idx.shape[1])
        added, fill_stats = close_gaps(
            prep.points,
            prep.normals,
            faces,
            prep.hood.idx[:, :m],
            point_spacing,
            cfg,
            spare,
            spare_priority,
        )
        faces = np.concatenate([faces, added])
        stats.update(fill_stats)
    timings["fill"] = time.perf_counter() - t
    t = time.perf_counter()
    stats["faces_before_merge"] = len(faces)
    if cfg.merge:
        faces, merge_stats = merge_planar(prep.points, faces, cfg.theta_n_max_deg, prep.normals)
        stats["planar_regions"] = merge_stats["regions"]
        stats["planar_regions_merged"] = merge_stats["regions_merged"]
    timings["merge"] = time.perf_counter() - t
    t = time.perf_counter()
    points = prep.points
    if cfg.shadow_max_m > 0 and prep.ray_origins is not None and len(prep.ray_origins):
        # Segments of the curved fillings about the points' spacing.
        spacing = float(np.median(prep.hood.dist[:, 0]))
        new_v, added, shadow_stats = close_shadows(
            prep.points,
            faces,
            prep.ray_origins,
            prep.ray_ends,
            cfg.shadow_max_m,
            spacing,
            flat_max_m=cfg.shadow_flat_max_m,
        )
        faces = np.concatenate([faces, added])
        if len(new_v):
            points = np.concatenate([prep.points, new_v])
        stats.update(shadow_stats)
        # Then the faces sampled too sparsely to triangulate, on their planes (sparse.py).
        # (the shadow stage's ray margin and patch cell)
        new_v, added = sparse_patches(
            points,
            faces,
            prep.normals,
            prep.ray_origins,
            prep.ray_ends,
            RAY_MARGIN_M,
            patch_cell(spacing),
            len(points),
            stats,
        )
        if len(new_v):
            points = np.concatenate([points, new_v])
            faces = np.concatenate([faces, added])
        # The rims' occluders (rims.py): the mesh so far, its ray-casting tree built on a
        # thread of its own while the pipes are laid.
        poses = prep.stations is not None and len(prep.stations) > 0
        occluders = aside(occluder_scene, points, faces) if poses else None
        # Then the pipes round the holes, on their fitted cylinders (cylinders.py).
        tc = time.perf_counter()
        new_v, added = cylinder_fillings(
            points,
            faces,
            prep.ray_origins,
            prep.ray_ends,
            RAY_MARGIN_M,
            stats,
            len(prep.points),
            0.5 * cfg.shadow_max_m,
        )
        if len(added):
            points = np.concatenate([points, new_v])
            faces = np.concatenate([faces, added])
        stats["cylinder_s"] = time.perf_counter() - tc
        # Last, the rims of shadows carried on to where the views were cut off (rims.py).
        tc = time.perf_counter()
        if poses:
            scenes = [occluders.result()]
            if len(added):
                scenes.append(occluder_scene(points, added))  # the pipes just laid
            new_v, added = rim_extensions(
                points,
                faces,
                prep.stations,
                prep.ray_origins,
                prep.ray_ends,
                RAY_MARGIN_M,
                stats,
                point_spacing,
                spacing,
                prep.normals,
                scenes,
            )
            if len(added):
                points = np.concatenate([points, new_v])
                faces = np.concatenate([faces, added])
        stats["rim_s"] = time.perf_counter() - tc
    timings["shadow"] = time.perf_counter() - t
    return points, faces


def _o3d_cloud(prep: Prepared):
    import open3d as o3d

    pc = o3d.geometry.PointCloud()
    pc.points = o3d.utility.Vector3dVector(prep.points[prep.valid])
    pc.normals = o3d.utility.Vector3dVector(prep.normals[prep.valid])
    return pc


def _poisson(prep: Prepared, cfg: MeshConfig, stats: dict, timings: dict, depth: int = 9):
    """Open3D screened Poisson (depth 9); vertices of the lowest 2 % density are trimmed."""
    import open3d as o3d

    t = time.perf_counter()
    mesh, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        _o3d_cloud(prep), depth=depth
    )
    density = np.asarray(density)
    if len(density):
        mesh.remove_vertices_by_mask(density < np.quantile(density, 0.02))
    timings["mesh"] = time.perf_counter() - t
    stats["faces_before_merge"] = len(mesh.triangles)
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles, dtype=np.int64)


def _bpa(prep: Prepared, cfg: MeshConfig, stats: dict, timings: dict):
    """Open3D ball pivoting with radii 1, 2 and 4 times the median point spacing."""
    import open3d as o3d

    t = time.perf_counter()
    spacing = float(np.median(prep.hood.dist[prep.valid, 0]))
    radii = o3d.utility.DoubleVector([spacing, 2 * spacing, 4 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(_o3d_cloud(prep), radii)
    timings["mesh"] = time.perf_counter() - t
    stats["faces_before_merge"] = len(mesh.triangles)
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles, dtype=np.int64)


#: Mesher name -> backend(prepared, config, stats, timings) -> (vertices, faces).
MESHERS: dict[str, Callable] = {"paper": _paper, "poisson": _poisson, "bpa": _bpa}


def subsampled(cloud, cfg: MeshConfig, stats: dict, timings: dict):
    """Stages 1-2 (clean, subsample); returns (the cleaned input, a :class:`prepare.Gathered`
    (its points (n, 3)), the subsampled :class:`prepare.Gathered`, whether the scan grid is
    used)."""
    t = time.perf_counter()
    g = prepare.gather(cloud)
    stats["n_points_in"] = len(g.points)
    use_grid = cfg.neighbours == "grid"
    # Voxel averaging merges exact duplicates: look for them only when there is no voxel stage.
    voxels = not use_grid and (cfg.voxel_m > 0.0 or len(g.points) > cfg.target_points)
    g, counts = prepare.clean(g, dedup=not voxels)
    stats.update(counts)
    cleaned = g
    timings["clean"] = time.perf_counter() - t

    t = time.perf_counter()
    if cfg.neighbours == "grid" and g.grid_index is None:
        raise SpecError("MeshConfig.neighbours: 'grid' needs a single structured scan (grid_index)")
    if use_grid:
        voxel = 0.0
    else:
        g, voxel = prepare.voxel_subsample(g, cfg.target_points, cfg.voxel_m)
        if voxel == 0.0 and cfg.regularise > 0.0:
            # Not voxelised: regularise the sampling (scan lines are dense along, sparse across).
            spacing = prepare.median_spacing(g.points)
            if spacing > 0.0:
                g, voxel = prepare.voxel_subsample(g, cfg.target_points, cfg.regularise * spacing)
        order = prepare.locality_order(g.points)
        g = prepare._select(g, order)
    if len(g.points) < 3:
        raise InputError(f"mesh input {g.source}: fewer than 3 points after subsampling")
    stats["voxel_m"] = voxel
    stats["n_points_used"] = len(g.points)
    timings["subsample"] = time.perf_counter() - t
    return cleaned, g, use_grid


def prepare_cloud(cloud, cfg: MeshConfig, stats: dict, timings: dict):
    """Stages 1-3; returns (cleaned input points (n, 3), Prepared)."""
    cleaned, g, use_grid = subsampled(cloud, cfg, stats, timings)
    t = time.perf_counter()
    keep = max(cfg.fan_candidates, cfg.outlier_k, 6)
    if use_grid:
        hood = prepare.neighbours_grid(g.points, g.grid_index, cfg.ks, keep)
    else:
        hood = prepare.neighbours_kdtree(g.points, cfg.ks, keep, sides=True)
    normals, fallback = prepare.orient_normals(g.points, hood.normals, g.viewpoints)
    occ = None
    if fallback:
        # No scanner pose: the free side of each point rather than the box's centre
        # (flexdrake.environment.freespace), and stand-ins for the scanner's rays.
        occ = freespace.Occupancy(g.points, FREE_CELL * float(np.median(hood.dist[:, 0])))
        unknown = np.flatnonzero(~np.isfinite(g.viewpoints).all(axis=1))
        reach = float(np.linalg.norm(np.ptp(g.points, axis=0)))
        stats["normals_by_free_space"] = freespace.orient_by_free_space(
            occ, g.points, normals, unknown, min(reach, freespace.ORIENT_REACH_M)
        )
    k = min(cfg.outlier_k, hood.dist.shape[1])
    valid = ~prepare.outlier_mask(hood.dist, hood.idx, k, cfg.outlier_ratio, hood.normals)
    stats["neighbours"] = hood.method
    stats["normals_without_scanner_pose"] = fallback
    stats["outliers"] = int((~valid).sum())
    origins, ends = _rays(cleaned)
    if occ is not None and len(origins) == 0:
        rows = np.flatnonzero(valid)
        if len(rows) > NORMAL_RAYS:
            rows = np.sort(np.random.default_rng(0).choice(rows, NORMAL_RAYS, replace=False))
        origins, ends = freespace.normal_rays(occ, g.points, normals, rows, reach, 4 * occ.cell)
        stats["shadow_rays_from_normals"] = len(origins)
    timings["neighbours"] = time.perf_counter() - t
    stations = stations_of(cleaned.viewpoints)
    return cleaned.points, Prepared(g.points, normals, valid, hood, origins, ends, stations)


def simplify(vertices, faces, max_faces: int, max_vertices: int):
    """Quadric decimation (fast-simplification) to at most ``max_faces`` faces and at most
    ``max_vertices`` used vertices; the input is returned unchanged when within budget."""
    target = min(max_faces, 2 * max_vertices)
    v, f = np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    for _ in range(4):
        used = len(unique(f)) if len(f) else 0
        if len(f) <= max_faces and used <= max_vertices:
            break
        import fast_simplification

        # Decimation keeps about two faces per vertex; aim lower when vertices are over.
        target = min(target, len(f) - 1)
        if used > max_vertices:
            target = min(target, int(len(f) * max_vertices / used * 0.98))
        v, f = fast_simplification.simplify(
            np.ascontiguousarray(v), np.ascontiguousarray(f), target_count=max(target, 4)
        )
        f = np.asarray(f, dtype=np.int64)
    return v, f


def deviation(mesh, points: np.ndarray, samples: int, seed: int = 0) -> dict:
    """Distances (metres) from up to ``samples`` of ``points`` (n, 3) to ``mesh`` (Open3D
    RaycastingScene): mean, 99th percentile and maximum."""
    import open3d as o3d

    if samples == 0 or len(mesh.faces) == 0:
        return {}
    if len(points) > samples:
        pick = np.random.default_rng(seed).choice(len(points), samples, replace=False)
        points = points[pick]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )
    d = scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()
    return {
        "deviation_mean_m": float(d.mean()),
        "deviation_p99_m": float(np.quantile(d, 0.99)),
        "deviation_max_m": float(d.max()),
        "deviation_samples": len(points),
    }


def mesh_cloud(cloud, method: str = "paper", config: MeshConfig | None = None) -> MeshResult:
    """Mesh a point cloud.

    Parameters
    ----------
    cloud : PointCloud, list of PointCloud, or (n, 3) float array, metres
    method : ``paper`` (default), ``poisson`` or ``bpa``
    config : MeshConfig (defaults when None)

    Returns
    -------
    MeshResult; ``status`` is ``failed`` (with ``reason``) when no face could be made.
    Invalid configuration or input raises :class:`SpecError` / :class:`InputError`.
    """
    import trimesh

    cfg = (config or MeshConfig()).validated()
    if method not in MESHERS:
        raise SpecError(f"mesh method: got {method!r}, expected one of {sorted(MESHERS)}")
    keep_freed_memory()  # freed arrays reused, not faulted in anew (see allocator)
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    stats: dict = {"method": method, "ks": cfg.ks, "preset": cfg.preset}
    # A progress bar on stderr (after 2 s, on a terminal, not under --json): one step per
    # stage group.
    with progress.bar(total=4, desc=f"mesh ({method})", unit="stage") as steps:
        steps.set_postfix_str("clean, subsample, neighbours")
        cleaned, prep = prepare_cloud(cloud, cfg, stats, timings)
        steps.update(1)
        steps.set_postfix_str("mesh, fill, merge" if method == "paper" else "mesh")
        vertices, faces = MESHERS[method](prep, cfg, stats, timings)
        stats.setdefault("faces_before_merge", len(faces))
        stats["faces_after_merge"] = len(faces)
        steps.update(1)

        steps.set_postfix_str("simplify")
        t = time.perf_counter()
        vertices, faces = simplify(vertices, faces, cfg.faces_max, cfg.vertex_budget)
        mesh = trimesh.Trimesh(vertices, faces, process=False)
        mesh.remove_unreferenced_vertices()
        timings["simplify"] = time.perf_counter() - t
        steps.update(1)

        steps.set_postfix_str("deviation")
        t = time.perf_counter()
        stats.update(deviation(mesh, cleaned, cfg.deviation_samples))
        timings["deviation"] = time.perf_counter() - t
        steps.update(1)
    stats["faces"] = len(mesh.faces)
    stats["vertices"] = len(mesh.vertices)
    stats["area_m2"] = float(mesh.area)
    stats["timings_s"] = timings
    stats["total_s"] = time.perf_counter() - t0
    if len(mesh.faces) == 0:
        return MeshResult(Status.FAILED, f"{method}: no face could be made", stats, mesh)
    return MeshResult(Status.OK, "", stats, mesh)
