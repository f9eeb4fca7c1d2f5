"""Put a scan into the robot's frame: unit, level floor, transform, crop.

A real scan is in its scanner's frame (``pump_room.e57`` has its floor at z = -1.9 m). A
:class:`Placement` says how to bring it into the robot's world frame W, in this order:

1. ``unit``: scale the file's numbers to metres;
2. ``level_floor``: find the floor plane (RANSAC, open3d ``segment_plane``), rotate it level
   (the smallest rotation taking its normal to +z) and move it to z = 0;
3. ``transform``: then apply X_W_scan: ``[x, y, z, yaw_deg]`` (a yaw about +z, then the
   translation) or the 16 numbers of a 4x4 rigid transform, row-major;
4. ``crop``: then keep what lies in the box ``[x0, y0, z0, x1, y1, z1]`` (metres, world).

>>> from flexdrake.scans.placement import Placement, read_placed
>>> cloud, X, info = read_placed("room.e57", Placement(level_floor=True))  # doctest: +SKIP
>>> info["floor_height_m"]                                                   # doctest: +SKIP
-1.9

The YAML form (for activity files' environment entries) is loaded with
``flexdrake.config.load_typed(Placement, ...)``::

    unit: m
    level_floor: true
    transform: [0.5, 0.0, 0.0, 90.0]
    crop: [-3, -3, -0.1, 3, 3, 3]

Note: this module deliberately does not use ``from __future__ import annotations`` (Drake's
``yaml_load_typed`` reads the dataclass field types).
"""

import dataclasses
import math
import os
from typing import Any

import numpy as np

from flexdrake.errors import ScanError, SpecError
from flexdrake.scans.cloud import PointCloud
from flexdrake.scans.units import UNITS, unit_scale

#: Tolerance on R^T R = I and det R = 1 for a 4x4 ``transform``.
RIGID_TOL = 1e-6


@dataclasses.dataclass
class Placement:
    """How to put a scan into the world frame (see the module docstring).

    Attributes
    ----------
    unit : length unit of the file's numbers: m, mm, cm, ft or in
    level_floor : find the floor, rotate it level and move it to z = 0
    transform : [] (identity), [x, y, z, yaw_deg] (metres, degrees) or 16 numbers of a
        row-major 4x4 rigid transform X_W_scan, applied after the levelling
    crop : [] (none) or [x0, y0, z0, x1, y1, z1], metres, the box kept, in world (after
        the transform)
    force : use a file whose extent is implausible for ``unit`` (outside 5 cm - 500 m, see
        :mod:`flexdrake.scans.units`) as it is, with a warning; by default it is an error
    """

    unit: str = "m"
    level_floor: bool = False
    transform: list[float] = dataclasses.field(default_factory=list)
    crop: list[float] = dataclasses.field(default_factory=list)
    force: bool = False

    def validate(self) -> "Placement":
        """Raise :class:`SpecError` naming ``Placement.field = value: expected ...``."""
        if str(self.unit).lower() not in UNITS:
            raise SpecError(f"Placement.unit = {self.unit!r}: expected one of {', '.join(UNITS)}")
        if not isinstance(self.level_floor, bool | np.bool_):
            raise SpecError(f"Placement.level_floor = {self.level_floor!r}: expected true/false")
        if not isinstance(self.force, bool | np.bool_):
            raise SpecError(f"Placement.force = {self.force!r}: expected true/false")
        for name, sizes in (("transform", (0, 4, 16)), ("crop", (0, 6))):
            value = list(getattr(self, name))
            if len(value) not in sizes:
                raise SpecError(
                    f"Placement.{name} = {value}: expected "
                    + (
                        "[] or X Y Z YAW_DEG (4 numbers) or a row-major 4x4 (16 numbers)"
                        if name == "transform"
                        else "[] or X0 Y0 Z0 X1 Y1 Z1 (6 numbers, metres)"
                    )
                    + f", got {len(value)} numbers"
                )
            try:
                arr = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                raise SpecError(f"Placement.{name} = {value}: expected numbers") from None
            if not np.isfinite(arr).all():
                raise SpecError(f"Placement.{name} = {value}: expected finite numbers")
        if len(self.transform) == 16:
            X = np.asarray(self.transform, float).reshape(4, 4)
            R = X[:3, :3]
            if not np.allclose(X[3], [0, 0, 0, 1], atol=RIGID_TOL):
                raise SpecError(
                    f"Placement.transform = {list(self.transform)}: last row {X[3].tolist()}, "
                    "expected 0 0 0 1 (a rigid transform)"
                )
            err = float(np.abs(R.T @ R - np.eye(3)).max())
            if err > RIGID_TOL or np.linalg.det(R) < 0:
                raise SpecError(
                    f"Placement.transform = {list(self.transform)}: the rotation part is not "
                    f"a proper rotation (|R^T R - I| = {err:.2g}, det = {np.linalg.det(R):.4g}); "
                    "expected a rigid transform (use unit for scale)"
                )
        if len(self.crop) == 6:
            lo, hi = np.asarray(self.crop[:3], float), np.asarray(self.crop[3:], float)
            if not (lo < hi).all():
                raise SpecError(
                    f"Placement.crop = {list(self.crop)}: expected X0 < X1, Y0 < Y1, Z0 < Z1"
                )
        return self

    @property
    def is_identity(self) -> bool:
        """True when applying it changes nothing."""
        return (
            unit_scale(self.unit) == 1.0
            and not self.level_floor
            and not self.transform
            and not self.crop
        )

    def transform_matrix(self) -> np.ndarray:
        """X_W_scan (4, 4) float of ``transform`` (identity when empty)."""
        return transform_matrix(self.transform)


def transform_matrix(values) -> np.ndarray:
    """(4, 4) float from [] (identity), [x, y, z, yaw_deg] or 16 row-major numbers."""
    values = [float(v) for v in values]
    X = np.eye(4)
    if len(values) == 4:
        x, y, z, yaw_deg = values
        c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
        X[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        X[:3, 3] = [x, y, z]
    elif len(values) == 16:
        X = np.asarray(values, float).reshape(4, 4)
    elif values:
        raise SpecError(
            f"transform = {values}: expected X Y Z YAW_DEG or 16 numbers, got {len(values)}"
        )
    return X


def read_transform_file(path: str | os.PathLike) -> list[float]:
    """The 16 numbers of a 4x4 matrix text file (4 rows of 4 numbers, ``#`` comments), or
    the 4 numbers X Y Z YAW_DEG on one line."""
    from pathlib import Path

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise SpecError(f"{path}: cannot read the transform file ({exc.strerror})") from None
    words = []
    for line in text.splitlines():
        words += line.split("#", 1)[0].replace(",", " ").split()
    try:
        values = [float(w) for w in words]
    except ValueError as exc:
        raise SpecError(f"{path}: transform file: {exc} (expected 16 numbers, a 4x4)") from None
    if len(values) not in (4, 16):
        raise SpecError(
            f"{path}: transform file holds {len(values)} numbers, expected 16 (a 4x4 "
            "matrix, row-major) or 4 (X Y Z YAW_DEG)"
        )
    Placement(transform=values).validate()
    return values


# --- the floor ----------------------------------------------------------------------------


@dataclasses.dataclass
class Floor:
    """The floor plane found by :func:`find_floor`.

    plane : (4,) float [a, b, c, d], a x + b y + c z + d = 0, (a, b, c) unit, c > 0 (up)
    height_m : float, metres: -d, the plane's signed offset from the origin along its
        normal (the floor's z when it is level)
    inlier_fraction : float, the fraction of all points within ``distance_m`` of the plane
    tilt_deg : angle between the plane's normal and +z, degrees
    """

    plane: np.ndarray
    height_m: float
    inlier_fraction: float
    tilt_deg: float


def _sample(points: np.ndarray, max_points: int, seed: int) -> np.ndarray:
    if len(points) <= max_points:
        return points
    rng = np.random.default_rng(seed)
    return points[rng.choice(len(points), max_points, replace=False)]


def find_floor_plane(
    points: np.ndarray,
    *,
    up=(0.0, 0.0, 1.0),
    max_tilt_deg: float = 20.0,
    distance_m: float = 0.02,
    min_fraction: float = 0.02,
    max_planes: int = 6,
    max_points: int = 200_000,
    max_ransac_points: int = 40_000,
    seed: int = 0,
) -> Floor:
    """The floor of a scan: the lowest large plane whose normal is within ``max_tilt_deg``
    of ``up``.

    The points whose local normal (open3d, estimated on a downsampled copy) is near ``up``
    are kept; open3d's RANSAC ``segment_plane`` then extracts up to ``max_planes`` planes
    one after the other (floor, ceiling, table tops, ...). Of the near-horizontal planes
    holding at least ``min_fraction`` of the points and at least a quarter of the largest
    such plane, the lowest along ``up`` is the floor; it is refit by least squares to its
    inliers. Seeded, so the same cloud gives the same plane.

    Parameters
    ----------
    points : (n, 3) float, metres
    up : (3,) the cloud's up direction (+z for a levelled scanner)

    Raises ScanError when no such plane is found.
    """
    import open3d as o3d

    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ScanError(f"find_floor: points must be (n, 3), got {pts.shape}")
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 10:
        raise ScanError(f"find_floor: {len(pts)} points, too few to find a floor")
    up = np.asarray(up, float)
    up = up / np.linalg.norm(up)
    cos_tilt = math.cos(math.radians(max_tilt_deg))
    o3d.utility.random.seed(int(seed))

    sample = _sample(pts, max_points, seed)
    extent = float(np.max(sample.max(axis=0) - sample.min(axis=0)))
    voxel = max(extent / 400.0, distance_m / 4.0, 1e-6)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sample)).voxel_down_sample(voxel)
    if len(pcd.points) > max_ransac_points:
        rng = np.random.default_rng(seed)
        pick = np.sort(rng.choice(len(pcd.points), max_ransac_points, replace=False))
        pcd = pcd.select_by_index(pick.tolist())
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=4 * voxel, max_nn=30))
    normals = np.asarray(pcd.normals)
    down = np.asarray(pcd.points)
    horizontal = np.abs(normals @ up) >= cos_tilt
    cand = down[horizontal]
    if len(cand) < 10:
        raise ScanError(
            f"find_floor: no near-horizontal surface (within {max_tilt_deg} deg of up "
            f"{up.round(3).tolist()}) in {len(pts)} points"
        )
    n_all = len(down)
    planes = []  # (height along up, count, plane)
    remaining = cand
    for _ in range(max_planes):
        if len(remaining) < max(10, min_fraction * n_all):
            break
        rest = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        model, inliers = rest.segment_plane(
            distance_threshold=distance_m, ransac_n=3, num_iterations=1000
        )
        inliers = np.asarray(inliers, dtype=np.int64)
        if len(inliers) < 3:
            break
        normal = np.asarray(model[:3], float)
        normal /= np.linalg.norm(normal)
        on_plane = remaining[inliers]
        if abs(normal @ up) >= cos_tilt:
            planes.append((float(on_plane.mean(axis=0) @ up), len(inliers), on_plane))
        keep = np.ones(len(remaining), bool)
        keep[inliers] = False
        remaining = remaining[keep]
    if not planes:
        raise ScanError(f"find_floor: no near-horizontal plane found in {len(pts)} points")
    largest = max(count for _, count, _ in planes)
    large = [p for p in planes if p[1] >= max(min_fraction * n_all, 0.25 * largest)]
    if not large:
        raise ScanError(
            f"find_floor: the largest horizontal plane holds {largest} of {n_all} sampled "
            f"points (< {min_fraction:.0%}); no floor found"
        )
    _, _, on_plane = min(large, key=lambda p: p[0])
    plane = _fit_plane(on_plane, up)
    # refit once on the inliers of all points (the full cloud, not the sample)
    dist = np.abs(pts @ plane[:3] + plane[3])
    near = dist < distance_m
    if near.sum() >= 3:
        plane = _fit_plane(pts[near], up)
        dist = np.abs(pts @ plane[:3] + plane[3])
        near = dist < distance_m
    tilt = math.degrees(math.acos(min(1.0, abs(float(plane[2])))))
    return Floor(
        plane=plane,
        height_m=float(-plane[3]),
        inlier_fraction=float(near.mean()),
        tilt_deg=tilt,
    )


def _fit_plane(points: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Least-squares plane [a, b, c, d] through ``points``, its normal towards ``up``."""
    centroid = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centroid, full_matrices=False)
    normal = vt[-1]
    if normal @ up < 0:
        normal = -normal
    normal /= np.linalg.norm(normal)
    return np.array([*normal, -float(normal @ centroid)])


def find_floor(points: np.ndarray, **kwargs) -> tuple[np.ndarray, float, float]:
    """``(plane (4,), height_m, inlier_fraction)`` of the floor; see :func:`find_floor_plane`
    (which also gives the tilt) for the method and keyword arguments."""
    floor = find_floor_plane(points, **kwargs)
    return floor.plane, floor.height_m, floor.inlier_fraction


#: A start pose more than this above the floor found "floats" (issue 11 §3), metres.
FLOAT_TOLERANCE_M = 0.05
#: ... and more than this below it "sits below" (a scanned floor is noisy by a few mm: the
#: world's floor band is 10 mm), metres.
SINK_TOLERANCE_M = 0.01


def floor_gap_warning(p_W: np.ndarray, plane: np.ndarray, what: str = "the start pose"):
    """A warning text when the point ``p_W`` ((3,) metres, e.g. the crawler's track bottom)
    floats more than 5 cm above the floor ``plane`` ([a, b, c, d], normal up) or sits below
    it; None when it stands on it."""
    n = np.asarray(plane[:3], float)
    norm = float(np.linalg.norm(n))
    gap = (float(n @ np.asarray(p_W, float)) + float(plane[3])) / norm
    if gap > FLOAT_TOLERANCE_M:
        return f"{what} floats {gap:.3f} m above the floor that was found (> {FLOAT_TOLERANCE_M} m)"
    if gap < -SINK_TOLERANCE_M:
        return f"{what} sits {-gap:.3f} m below the floor that was found"
    return None


def level_transform(plane: np.ndarray) -> np.ndarray:
    """X (4, 4): the smallest rotation taking the plane's normal to +z, then the shift that
    puts the plane at z = 0. ``plane`` is [a, b, c, d] with (a, b, c) a unit normal."""
    norm = float(np.linalg.norm(plane[:3]))
    n = np.asarray(plane[:3], float) / norm
    d = float(plane[3]) / norm
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(n, z)
    s, c = np.linalg.norm(v), float(n @ z)
    if s < 1e-12:
        R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        R = np.eye(3) + K + K @ K * ((1 - c) / s**2)
    X = np.eye(4)
    X[:3, :3] = R
    # a point p on the plane has n.p = -d, so (R p).z = n.p = -d: shift up by d
    X[2, 3] = d
    return X


# --- applying a placement -----------------------------------------------------------------


def placement_transform(points: np.ndarray, placement: Placement) -> tuple[np.ndarray, dict]:
    """The rigid X (4, 4) a placement applies to ``points`` ((n, 3), metres, already scaled
    by the unit): level floor (if asked), then ``transform``. Also the info dict."""
    placement.validate()
    info: dict[str, Any] = {
        "unit": placement.unit,
        "unit_scale": unit_scale(placement.unit),
        "level_floor": bool(placement.level_floor),
        "floor_height_m": None,
        "floor_plane": None,
        "floor_tilt_deg": None,
        "floor_inlier_fraction": None,
    }
    X = np.eye(4)
    if placement.level_floor:
        floor = find_floor_plane(points)
        X = level_transform(floor.plane)
        info.update(
            floor_height_m=round(floor.height_m, 6),
            floor_plane=[round(float(v), 8) for v in floor.plane],
            floor_tilt_deg=round(floor.tilt_deg, 4),
            floor_inlier_fraction=round(floor.inlier_fraction, 4),
        )
    X = placement.transform_matrix() @ X
    info["transform"] = [[float(v) for v in row] for row in X]
    info["crop"] = list(map(float, placement.crop)) or None
    return X, info


def crop_mask(points: np.ndarray, crop) -> np.ndarray:
    """(n,) bool: the points inside the box ``[x0, y0, z0, x1, y1, z1]`` (all when empty)."""
    if not len(crop):
        return np.ones(len(points), bool)
    lo, hi = np.asarray(crop[:3], float), np.asarray(crop[3:], float)
    return ((points >= lo) & (points <= hi)).all(axis=1)


def apply_placement_many(
    clouds: list[PointCloud], placement: Placement
) -> tuple[list[PointCloud], np.ndarray, dict]:
    """:func:`apply_placement` for the scans of one file: one transform for all (the floor
    is found on their union); scans left empty by the crop are dropped.

    Returns (clouds, X_applied (4, 4), info); ``p_out = X_applied @ (unit_scale * p_in)``.
    """
    placement.validate()
    clouds = [c.scaled(unit_scale(placement.unit)) for c in clouds]
    if not clouds:
        raise ScanError("placement: no clouds given")
    points = np.concatenate([c.points for c in clouds])
    X, info = placement_transform(points, placement)
    identity = np.array_equal(X, np.eye(4))
    out, removed = [], 0
    for c in clouds:
        if not identity:
            c = c.transformed(X)
        if placement.crop:
            mask = crop_mask(c.points, placement.crop)
            removed += int(len(c) - mask.sum())
            if not mask.all():
                c = c.select(mask)
        if len(c):
            out.append(c)
    total = len(points)
    if not out:
        raise ScanError(
            f"placement: the crop {list(placement.crop)} (metres, after the transform) "
            f"leaves none of the {total} points"
        )
    info["cropped_out"] = removed
    info["points"] = total - removed
    return out, X, info


def apply_placement(cloud: PointCloud, placement: Placement) -> tuple[PointCloud, np.ndarray, dict]:
    """Put ``cloud`` into the world frame: unit, level floor, transform, crop (in that order).

    Parameters
    ----------
    cloud : PointCloud in the file's numbers (read with ``unit="m"``); to read and place in
        one go (the unit check then names the right unit) use :func:`read_placed`
    placement : Placement

    Returns
    -------
    cloud : PointCloud, metres, world
    X_applied : (4, 4) float, the rigid transform applied after the unit scale:
        ``p_out = X_applied @ (unit_scale * p_in)``
    info : dict with ``unit``, ``unit_scale``, ``level_floor``, ``floor_height_m`` (metres,
        before levelling, None when not levelled), ``floor_plane``, ``floor_tilt_deg``,
        ``floor_inlier_fraction``, ``transform`` (X_applied as lists), ``crop``,
        ``cropped_out`` (points removed), ``points`` (points kept)
    """
    clouds, X, info = apply_placement_many([cloud], placement)
    return clouds[0], X, info


def read_placed(path: str | os.PathLike, placement: Placement):
    """Read a scan file (all its scans merged by their poses) in ``placement.unit`` and
    place it: returns ``(cloud, X_applied, info)`` as :func:`apply_placement`."""
    from flexdrake.scans.readers import read

    placement.validate()
    cloud = read(path, unit=placement.unit)
    return apply_placement(cloud, dataclasses.replace(placement, unit="m"))


def apply_placement_mesh(mesh, placement: Placement):
    """Put a ``trimesh.Trimesh`` (in the file's numbers) into the world frame: unit, level
    floor (found on points sampled on its surface, seeded), transform, then crop (the
    triangles are cut at the box faces).

    Returns (mesh (a new Trimesh), X_applied (4, 4), info) as :func:`apply_placement`.
    """
    import trimesh

    placement.validate()
    mesh = mesh.copy()
    scale = unit_scale(placement.unit)
    if scale != 1.0:
        mesh.apply_scale(scale)
    if placement.level_floor:
        area = float(mesh.area)
        count = int(min(200_000, max(20_000, area / 1e-4)))
        points, _ = trimesh.sample.sample_surface(mesh, count, seed=0)
        points = np.vstack([points, mesh.vertices])
    else:
        points = np.asarray(mesh.vertices)
    X, info = placement_transform(points, placement)
    if not np.array_equal(X, np.eye(4)):
        mesh.apply_transform(X)
    n_faces = len(mesh.faces)
    if placement.crop:
        from trimesh.intersections import slice_faces_plane

        lo, hi = np.asarray(placement.crop[:3], float), np.asarray(placement.crop[3:], float)
        vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        for axis in range(3):
            for origin, sign in ((lo, 1.0), (hi, -1.0)):
                normal = np.zeros(3)
                normal[axis] = sign
                vertices, faces, _ = slice_faces_plane(
                    vertices=vertices, faces=faces, plane_normal=normal, plane_origin=origin
                )
                if len(faces) == 0:
                    raise ScanError(
                        f"placement: the crop {list(placement.crop)} (metres, after the "
                        f"transform) leaves none of the mesh's {n_faces} triangles"
                    )
        mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    info["cropped_out"] = None
    info["points"] = None
    info["faces"] = len(mesh.faces)
    return mesh, X, info
