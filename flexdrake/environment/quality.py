"""How well a mesh stands for a scanned scene whose true surfaces are known (the virtual test
field, synthetic rooms): the measures shared by the tests and ``benchmarks/mesh.py``.

Definitions (all lengths in metres):

- **visible surface**: points sampled uniformly by area on the true surfaces that at least
  one station can see: the ray from the station to the point hits the true scene first at
  that point, within the scanner's range and field of view (elevation >= ``v_min_deg``) and
  at an incidence below ``grazing_cutoff_deg`` (returns beyond it are always lost).
- **coverage**: the fraction of the visible-surface samples within ``tol_m`` (10 mm) of the
  mesh (Open3D ``RaycastingScene.compute_distance``).
- **rays from inside**: rays from random free-space points of the room volume (outside every
  true part and seen by a station, so the scan says something about them) in random
  directions that hit the true scene; a ray is *stopped* when it hits the mesh before it
  is ``tol_m`` (10 mm) deep behind its true hit, depth along the surface normal
  (``stopped``), or, stricter, before it is 10 mm past the hit along the ray
  (``stopped_along_ray``; a ray grazing a wall at 83 degrees then passes a mesh only
  1.3 mm behind it). ``*_seen``: only the rays whose true hit is on the visible surface (a
  wall hidden behind a pipe from every station cannot be meshed from the scan).
- **phantom hits**: rays that hit the mesh more than ``tol_m`` before any true surface (or
  where there is none): surface added where there was none.
- **openings**: rays from inside through points of a real opening (a doorway): they pass
  when the mesh is not hit before the opening.
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Distance within which a surface point counts as covered, metres.
TOL_M = 0.01


@dataclasses.dataclass
class ScannerView:
    """What a station can see (defaults: :class:`flexdrake.scans.virtual.VirtualScanConfig`).

    v_min_deg : lowest elevation of a ray, degrees (the blind cone under the tripod)
    min_range_m, max_range_m : range window, metres
    grazing_cutoff_deg : incidence (from the surface normal) beyond which nothing returns
    """

    v_min_deg: float = -60.0
    min_range_m: float = 0.4
    max_range_m: float = 80.0
    grazing_cutoff_deg: float = 87.0


def _scene(vertices, faces):
    import open3d as o3d

    rcs = o3d.t.geometry.RaycastingScene()
    rcs.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    return rcs


def raycaster(mesh):
    """An Open3D RaycastingScene of a trimesh mesh (or of a Scene's combined mesh)."""
    if hasattr(mesh, "combined"):
        mesh = mesh.combined()
    return _scene(mesh.vertices, mesh.faces)


def cast(rcs, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(n,) distance to the first hit along unit ``dirs`` (n, 3) from ``origins`` (n, 3)
    (inf where nothing is hit)."""
    import open3d as o3d

    rays = np.empty((len(dirs), 6), np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = dirs
    if len(rays) == 0:
        return np.empty(0)
    return rcs.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)


def distance(rcs, points: np.ndarray) -> np.ndarray:
    """(n,) unsigned distance of ``points`` (n, 3) to the surface of ``rcs``."""
    import open3d as o3d

    if len(points) == 0:
        return np.empty(0)
    q = o3d.core.Tensor(np.ascontiguousarray(points, dtype=np.float32))
    return rcs.compute_distance(q).numpy().astype(np.float64)


def seen_from(truth_rcs, points, stations, normals=None, view: ScannerView | None = None):
    """(n,) bool: which ``points`` (n, 3) some station of ``stations`` (k, 3) sees.

    A point is seen from a station when the first true hit of the ray towards it lies at the
    point (within 2 mm), in the range window and the field of view, and (with ``normals``
    (n, 3) given) at an incidence below the grazing cutoff."""
    view = view or ScannerView()
    seen = np.zeros(len(points), dtype=bool)
    cos_cut = np.cos(np.radians(view.grazing_cutoff_deg))
    for o in np.asarray(stations, dtype=float).reshape(-1, 3):
        d = points - o
        r = np.linalg.norm(d, axis=1)
        u = d / np.maximum(r, 1e-12)[:, None]
        ok = (r >= view.min_range_m) & (r <= view.max_range_m)
        ok &= u[:, 2] >= np.sin(np.radians(view.v_min_deg))
        if normals is not None:
            ok &= np.abs(np.einsum("ij,ij->i", u, normals)) >= cos_cut
        todo = np.flatnonzero(ok & ~seen)
        t = cast(truth_rcs, np.broadcast_to(o, (len(todo), 3)), u[todo])
        seen[todo] = t >= r[todo] - 2e-3
    return seen


def visible_surface(scene, stations, n: int = 200_000, seed: int = 0, view=None):
    """(m, 3) samples of the true surfaces of ``scene`` (a Scene or trimesh mesh) that a
    station sees (see the module docstring); ``n`` samples are drawn before the test."""
    import trimesh

    mesh = scene.combined() if hasattr(scene, "combined") else scene
    pts, face = trimesh.sample.sample_surface(mesh, n, seed=seed)
    rcs = raycaster(mesh)
    seen = seen_from(rcs, pts, stations, mesh.face_normals[face], view)
    return pts[seen]


def coverage(mesh, samples: np.ndarray, tol_m: float = TOL_M) -> float:
    """Fraction of ``samples`` (m, 3) within ``tol_m`` of ``mesh`` (trimesh); 0 for no face."""
    if len(mesh.faces) == 0 or len(samples) == 0:
        return 0.0
    return float((distance(raycaster(mesh), samples) <= tol_m).mean())


def free_points(scene, lo, hi, n: int, stations, seed: int = 0, clearance_m: float = 0.02):
    """(m, 3) random points of the box ``lo``..``hi`` (3,) outside every part of ``scene``,
    at least ``clearance_m`` from any true surface and seen from a station (line of sight)."""
    import open3d as o3d

    mesh = scene.combined() if hasattr(scene, "combined") else scene
    rcs = raycaster(mesh)
    rng = np.random.default_rng(seed)
    p = rng.uniform(lo, hi, size=(n, 3))
    occ = rcs.compute_occupancy(o3d.core.Tensor(p.astype(np.float32)), nsamples=3).numpy()
    p = p[occ < 0.5]
    p = p[distance(rcs, p) >= clearance_m]
    return p[seen_from(rcs, p, stations, view=ScannerView(v_min_deg=-90.0, min_range_m=0.0))]


def random_directions(n: int, seed: int = 0) -> np.ndarray:
    """(n, 3) unit vectors uniform on the sphere."""
    v = np.random.default_rng(seed).standard_normal((n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def ray_outcomes(mesh, scene, origins, dirs, stations=None, tol_m: float = TOL_M, view=None):
    """Each ray from inside against the mesh and the truth, the arrays :func:`ray_stops`
    sums up.

    Returns a dict: ``idx`` (h,) int, the rays that hit the true scene; ``p`` (h, 3) float,
    metres, their true hits; ``normals`` (h, 3) the true surface's unit normals there; ``cos``
    (h,) |cos| of the incidence; ``deep`` (h,) bool, stopped by the mesh before going deeper
    than ``tol_m`` along the normal; ``along`` (h,) bool, stopped within ``tol_m`` along the
    ray; ``phantom`` (r,) bool over all rays, the mesh hit more than ``tol_m`` before the
    truth; ``seen`` (h,) bool, the true hit seen by a station (None without ``stations``);
    ``truth`` the truth's ray-casting scene."""
    import open3d as o3d

    truth = scene.combined() if hasattr(scene, "combined") else scene
    t_rcs = raycaster(truth)
    t_true = cast(t_rcs, origins, dirs)
    t_mesh = cast(raycaster(mesh), origins, dirs) if len(mesh.faces) else np.full(len(dirs), np.inf)
    idx = np.flatnonzero(np.isfinite(t_true))
    p = origins[idx] + t_true[idx, None] * dirs[idx]
    q = t_rcs.compute_closest_points(o3d.core.Tensor(p.astype(np.float32)))
    normals = q["primitive_normals"].numpy().astype(np.float64)
    cos_inc = np.abs(np.einsum("ij,ij->i", normals, dirs[idx]))
    return {
        "idx": idx,
        "p": p,
        "normals": normals,
        "cos": cos_inc,
        "along": t_mesh[idx] <= t_true[idx] + tol_m,
        "deep": t_mesh[idx] <= t_true[idx] + tol_m / np.maximum(cos_inc, 0.1),
        "phantom": t_mesh < t_true - tol_m,
        "seen": None if stations is None else seen_from(t_rcs, p, stations, normals, view),
        "truth": t_rcs,
    }


def ray_stops(mesh, scene, origins, dirs, stations=None, tol_m: float = TOL_M, view=None):
    """Rays from inside against the mesh and the truth (see the module docstring).

    Returns a dict: ``rays`` (that hit the true scene); ``stopped``: the fraction of them
    that hit the mesh before going deeper than ``tol_m`` into the true surface (depth along
    its normal: ``t_mesh <= t_true + tol_m / cos(incidence)``, the factor capped at 10, so
    that a mesh 2 mm behind a wall still stops a ray that grazes it); ``stopped_along_ray``:
    the stricter ``t_mesh <= t_true + tol_m`` (a grazing ray then counts as passing a mesh
    1.3 mm off at 83 degrees); ``rays_seen`` / ``stopped_seen`` /
    ``stopped_along_ray_seen``: the same for the rays whose true hit a station sees (with
    ``stations``); ``phantom``: the fraction of all rays that hit the mesh more than
    ``tol_m`` before the truth, or where the truth has none. The rays one by one:
    :func:`ray_outcomes`."""
    r = ray_outcomes(mesh, scene, origins, dirs, stations, tol_m, view)
    deep, along = r["deep"], r["along"]

    def frac(x):
        return float(x.mean()) if len(x) else float("nan")

    out = {
        "rays": len(r["idx"]),
        "stopped": frac(deep),
        "stopped_along_ray": frac(along),
        "phantom": float(r["phantom"].mean()) if len(dirs) else float("nan"),
    }
    if stations is not None:
        seen = r["seen"]
        out["rays_seen"] = int(seen.sum())
        out["stopped_seen"] = frac(deep[seen])
        out["stopped_along_ray_seen"] = frac(along[seen])
    return out


def opening_passes(mesh, scene, origins, targets, tol_m: float = TOL_M) -> dict:
    """Rays from ``origins`` (n, 3) to ``targets`` (n, 3) in a real opening.

    Only rays whose true first hit lies beyond the target count. Returns ``rays`` and
    ``passed``: the fraction whose mesh hit (if any) also lies beyond ``target - tol_m``."""
    d = targets - origins
    r = np.linalg.norm(d, axis=1)
    u = d / r[:, None]
    truth = scene.combined() if hasattr(scene, "combined") else scene
    clear = cast(raycaster(truth), origins, u) > r
    t_mesh = cast(raycaster(mesh), origins[clear], u[clear]) if len(mesh.faces) else np.inf
    passed = np.broadcast_to(t_mesh, (int(clear.sum()),)) > r[clear] - tol_m
    return {"rays": int(clear.sum()), "passed": float(passed.mean()) if clear.any() else 1.0}


def test_field_report(mesh, n_samples: int = 200_000, n_rays: int = 100_000, seed: int = 0):
    """Every measure on the virtual test field (:func:`flexdrake.scans.scene.test_field_scene`,
    default stations): ``coverage``, ``visible_samples``, the keys of :func:`ray_stops`,
    ``door_rays``, ``door_passed``."""
    from flexdrake.scans import scene as sc

    scene = sc.test_field_scene()
    stations = np.asarray(sc.DEFAULT_STATIONS)
    samples = visible_surface(scene, stations, n_samples, seed)
    h = sc.FIELD_HALF_M
    origins = free_points(scene, [-h, -h, 0.0], [h, h, 2.0], n_rays, stations, seed)
    dirs = random_directions(len(origins), seed + 1)
    out = {"coverage": coverage(mesh, samples), "visible_samples": len(samples)}
    out.update(ray_stops(mesh, scene, origins, dirs, stations))
    rng = np.random.default_rng(seed + 2)
    k = len(origins)
    x0, x1 = sc.DOOR_X_M
    door = np.c_[
        rng.uniform(x0 + 0.05, x1 - 0.05, k),
        np.full(k, -h - sc.WALL_THICKNESS_M / 2),
        rng.uniform(0.05, 1.95, k),
    ]
    o = opening_passes(mesh, scene, origins, door)
    out["door_rays"], out["door_passed"] = o["rays"], o["passed"]
    return out


def room_probes(room, n_samples: int = 200_000, n_rays: int = 100_000, seed: int = 0) -> dict:
    """The mesh-independent part of :func:`room_report`, drawn once per room: ``samples``
    (m, 3) of the visible surface, ray ``origins`` and ``dirs`` (r, 3) from free points of the
    room's inner box, and ``door`` (r, 3) targets in the partition's doorway (None without)."""
    scene, stations = room.scene, np.asarray(room.stations_W, float)
    samples = visible_surface(scene, stations, n_samples, seed)
    # The inner box: the west wall's inner face, the south wall's, the floor.
    names = [p[-1] for p in room.primitives]
    west = room.primitives[names.index("wall_2")]
    south = room.primitives[names.index("wall_0")]
    lo = np.array([west[2][0], south[2][1], 0.0])
    hi = lo + np.asarray(room.size_m, float)
    origins = free_points(scene, lo, hi, n_rays, stations, seed)
    dirs = random_directions(len(origins), seed + 1)
    door = None
    if "partition_2" in names:
        d_lo, d_hi = room.primitives[names.index("partition_2")][1:3]
        rng = np.random.default_rng(seed + 2)
        k = len(origins)
        door = np.c_[
            np.full(k, 0.5 * (d_lo[0] + d_hi[0])),
            rng.uniform(d_lo[1] + 0.05, d_hi[1] - 0.05, k),
            rng.uniform(0.05, d_lo[2] - 0.05, k),
        ]
    return {"samples": samples, "origins": origins, "dirs": dirs, "door": door}


def room_report(
    mesh,
    room,
    points: np.ndarray | None = None,
    n_samples: int = 200_000,
    n_rays: int = 100_000,
    seed: int = 0,
    probes: dict | None = None,
) -> dict:
    """Every measure on a generated plant room (:func:`flexdrake.scans.rooms.plant_room`):
    ``coverage``, ``visible_samples``, the keys of :func:`ray_stops` (free points of the
    room's inner box, random directions), ``door_rays`` / ``door_passed`` (rays from inside
    to points of the partition's doorway, when the room has one) and, with ``points``
    (m, 3), the scan points, ``points_within``: the fraction of them within ``TOL_M`` of
    the mesh. ``probes``: :func:`room_probes` of the room, to measure several meshes on the
    same samples and rays (drawn here when None)."""
    pr = probes if probes is not None else room_probes(room, n_samples, n_rays, seed)
    scene, stations = room.scene, np.asarray(room.stations_W, float)
    out = {"coverage": coverage(mesh, pr["samples"]), "visible_samples": len(pr["samples"])}
    out.update(ray_stops(mesh, scene, pr["origins"], pr["dirs"], stations))
    if pr["door"] is not None:
        o = opening_passes(mesh, scene, pr["origins"], pr["door"])
        out["door_rays"], out["door_passed"] = o["rays"], o["passed"]
    if points is not None and len(mesh.faces):
        pts = np.asarray(points, float)
        if len(pts) > n_samples:
            pts = pts[np.random.default_rng(seed + 3).choice(len(pts), n_samples, replace=False)]
        out["points_within"] = float((distance(raycaster(mesh), pts) <= TOL_M).mean())
    return out
