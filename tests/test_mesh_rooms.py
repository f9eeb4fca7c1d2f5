"""The mesher on a generated plant room with a ceiling (flexdrake.scans.rooms, seed < 1000):
the visible surface covered and the rays from inside stopped where the scan's own point
density lets the mesher close the surface (issue 23 section 3; the benchmark, on seeds
>= 1000 at 10**6 points, is ``benchmarks/mesh.py --rooms``)."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.environment import MeshConfig, mesh_cloud
from flexdrake.environment import quality as Q

#: A room with a ceiling, a partition with a doorway, pipes, a tank and cabinets.
SEED = 7
POINTS = 120_000


def dense(clouds, probes: np.ndarray, reach_m: float) -> np.ndarray:
    """(m,) bool: which ``probes`` (m, 3) on the true surface the scan sampled densely
    enough for the mesher to be held to them: within half the local spacing ``h`` of a
    scan point (``h``: that point's distance to its 6th nearest, the spacing the mesher's
    edge bound multiplies), where ``h`` is at most ``reach_m``. A gap between points spaced
    ``h`` apart spans up to about ``1.5 h`` (the triangle's long side at the fans' angle
    bounds), so with ``reach_m = fill_max_m / 1.5`` every such gap is within the reach of the
    fill stage; at sparser spacing (grazing strips, far walls) holes are left to the shadow
    stage and are not asserted here."""
    from scipy.spatial import cKDTree

    pts = np.concatenate([c.points for c in clouds])
    tree = cKDTree(pts)
    d, i = tree.query(probes)
    h = tree.query(pts[i], 7)[0][:, 6]
    return (d <= h / 2) & (h <= reach_m)


def at_least(p: float, n: int) -> float:
    """The bound for a fraction measured on ``n`` random samples when the true fraction is
    ``p``: three binomial standard deviations below it (a false alarm about once in 700)."""
    return p - 3.0 * np.sqrt(p * (1.0 - p) / n)


@pytest.fixture(scope="module")
def room_and_scan():
    from flexdrake.scans import rooms, virtual

    room = rooms.plant_room(SEED)
    assert "ceiling" in room.scene and "partition_2" in room.scene
    cfg = virtual.VirtualScanConfig(target_points=POINTS)
    return room, virtual.scan(room.scene, room.stations_W, cfg, seed=SEED)


def _inner_box(room):
    names = [p[-1] for p in room.primitives]
    west = room.primitives[names.index("wall_2")]
    south = room.primitives[names.index("wall_0")]
    lo = np.array([west[2][0], south[2][1], 0.0])
    return lo, lo + np.asarray(room.size_m)


@pytest.mark.parametrize("poses", [True, False], ids=["e57_poses", "ply_no_poses"])
def test_room_with_a_ceiling_is_whole_where_the_scan_is_dense(room_and_scan, poses):
    from flexdrake.scans.cloud import PointCloud

    room, clouds = room_and_scan
    cloud = clouds
    if not poses:
        cloud = PointCloud(points=np.concatenate([c.points for c in clouds]), source="ply")
    res = mesh_cloud(cloud)
    assert res.ok
    if poses:
        assert res.stats["shadow_faces"] > 0
    else:
        assert res.stats["normals_without_scanner_pose"] == res.stats["n_points_used"]
    reach = MeshConfig().fill_max_m / 1.5
    st = room.stations_W
    samples = Q.visible_surface(room.scene, st, 150_000, seed=2)
    ok = dense(clouds, samples, reach)
    assert ok.sum() > 4000, ok.sum()  # enough of the room is dense for the figure to mean much
    near = Q.distance(Q.raycaster(res.mesh), samples[ok]) <= Q.TOL_M
    lo, hi = _inner_box(room)
    origins = Q.free_points(room.scene, lo, hi, 30_000, st, seed=3)
    dirs = Q.random_directions(len(origins), 4)
    t_true = Q.cast(Q.raycaster(room.scene.combined()), origins, dirs)
    hit = np.isfinite(t_true)
    o, u = origins[hit], dirs[hit]
    end = dense(clouds, o + t_true[hit, None] * u, reach)
    assert end.sum() > 1000, end.sum()
    stops = Q.ray_stops(res.mesh, room.scene, o[end], u[end], st)
    # The targets of issue 23 (surface 99 %; rays 99.5 % with poses, 98 % without), on the
    # part of the room the density puts within the mesher's reach; no surface added in front
    # of the truth there beyond the Poisson peer's 1 % on the test field.
    assert near.mean() >= at_least(0.99, len(near)), near.mean()
    assert stops["stopped"] >= at_least(0.99 if poses else 0.98, stops["rays"]), stops
    assert stops["phantom"] < 0.01, stops
    if "partition_2" in room.scene:  # the doorway stays open
        door = room.primitives[[p[-1] for p in room.primitives].index("partition_2")]
        d_lo, d_hi = door[1], door[2]
        rng = np.random.default_rng(5)
        k = len(origins)
        targets = np.c_[
            np.full(k, 0.5 * (d_lo[0] + d_hi[0])),
            rng.uniform(d_lo[1] + 0.05, d_hi[1] - 0.05, k),
            rng.uniform(0.05, d_lo[2] - 0.05, k),
        ]
        passed = Q.opening_passes(res.mesh, room.scene, origins, targets)
        assert passed["rays"] > 500 and passed["passed"] >= 0.99, passed


#: The whole room at a density where it can be meshed whole: 4 x 10**5 points.
WHOLE_POINTS = 400_000


@pytest.fixture(scope="module")
def whole_room():
    """Room SEED scanned to WHOLE_POINTS, meshed from both inputs, and the room's probes
    (visible-surface samples, rays from inside, doorway targets)."""
    from flexdrake.scans import rooms, virtual
    from flexdrake.scans.cloud import PointCloud

    room = rooms.plant_room(SEED)
    cfg = virtual.VirtualScanConfig(target_points=WHOLE_POINTS)
    clouds = virtual.scan(room.scene, room.stations_W, cfg, seed=SEED)
    ply = PointCloud(points=np.concatenate([c.points for c in clouds]), source="ply")
    probes = Q.room_probes(room, n_samples=60_000, n_rays=30_000, seed=1)
    return room, {"e57": clouds, "ply": ply}, probes


@pytest.mark.parametrize(
    "kind, stopped, covered",
    # Measured on this room (2026-12-24): with poses 97.4 % of the rays ending on seen
    # surface stopped and 96.5 % of the visible surface within 10 mm; without poses 96.9 %
    # and 96.1 % (before the free-space normals and stand-in rays: 91.1 % and 91.9 %).
    [("e57", 0.97, 0.96), ("ply", 0.96, 0.955)],
)
def test_whole_room_stops_rays_and_covers_its_visible_surface(whole_room, kind, stopped, covered):
    room, inputs, probes = whole_room
    res = mesh_cloud(inputs[kind])
    assert res.ok
    if kind == "ply":  # no pose: the shadow stage ran on rays from the normals' free space
        assert res.stats["shadow_rays_from_normals"] > 10_000
        assert res.stats["shadow_faces"] > 0
    q = Q.room_report(res.mesh, room, probes=probes)
    # Every ray and sample of the room (not only the densely scanned part), less three
    # binomial standard deviations of their counts.
    assert q["rays_seen"] > 20_000 and q["visible_samples"] > 20_000, q
    assert q["stopped_seen"] >= at_least(stopped, q["rays_seen"]), q
    assert q["coverage"] >= at_least(covered, q["visible_samples"]), q
    assert q["phantom"] < 0.02, q  # surface in front of the truth stays rare
    assert q["door_rays"] > 5000 and q["door_passed"] >= 0.99, q  # the doorway stays open


def test_normals_without_poses_face_the_free_side(whole_room):
    """Without poses, normals face the side of free space (environment/freespace.py), which
    the true surfaces' outward normals give independently; the box-centre fallback faces
    everything towards the middle of the room, wrong for what faces away from it."""
    import open3d as o3d

    from flexdrake.environment import mesher

    room, inputs, _ = whole_room
    stats = {}
    _, prep = mesher.prepare_cloud(inputs["ply"], MeshConfig().validated(), stats, {})
    assert stats["normals_without_scanner_pose"] == len(prep.points)
    truth = Q.raycaster(room.scene.combined())
    near = truth.compute_closest_points(o3d.core.Tensor(prep.points.astype(np.float32)))
    outward = near["primitive_normals"].numpy().astype(np.float64)
    agree = float((np.einsum("ij,ij->i", prep.normals, outward) > 0).mean())
    centre = 0.5 * (prep.points.min(axis=0) + prep.points.max(axis=0))
    to_centre = np.sign(np.einsum("ij,ij->i", centre - prep.points, prep.normals))
    fallback = float((np.einsum("ij,ij->i", prep.normals * to_centre[:, None], outward) > 0).mean())
    # Measured: 92.8 % against the fallback's 81.0 %.
    assert agree >= 0.90, (agree, fallback)
    assert agree >= fallback + 0.05, (agree, fallback)


def _grid(nx, ny, step, hole):
    """A flat grid in z = 0 (vertices, faces oriented +z) without the cells ``hole``
    (i0, i1, j0, j1)."""
    xs, ys = np.meshgrid(np.arange(nx + 1) * step, np.arange(ny + 1) * step, indexing="ij")
    v = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    idx = np.arange(len(v)).reshape(nx + 1, ny + 1)
    i0, i1, j0, j1 = hole
    faces = []
    for i in range(nx):
        for j in range(ny):
            if i0 <= i < i1 and j0 <= j < j1:
                continue
            a, b, c, d = idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]
            faces += [(a, b, c), (a, c, d)]
    return v, np.asarray(faces, dtype=np.int64)


def test_wide_flat_hole_no_ray_crosses_is_closed_and_a_crossed_or_bent_one_is_not():
    from flexdrake.environment import shadow as S

    step = 0.05
    # A 1 m x 1 m hole in a 3 m x 3 m floor (a blind cone no other station saw).
    v, f = _grid(60, 60, step, (20, 40, 20, 40))
    origins = np.array([[1.5, 1.5, 1.5]] * 2)
    ends = np.array([[0.2, 0.2, 0.0], [2.8, 2.8, 0.0]])  # rays that end beside the hole
    _, nf, st = S.close_shadows(v, f, origins, ends, 0.25, step, curved=False, flat_max_m=3.0)
    assert st["shadow_flat_wide"] == 1 and st["shadow_closed"] == 1
    p = v[nf]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert 0.5 * np.linalg.norm(n, axis=1).sum() == pytest.approx(1.0, rel=1e-6)
    assert (n[:, 2] > 0).all() and np.abs(p[..., 2]).max() == 0.0
    # Without flat_max_m (or wider than it) it stays open, as every hole over the bound.
    _, nf0, st0 = S.close_shadows(v, f, origins, ends, 0.25, step, curved=False)
    assert len(nf0) == 0 and st0["shadow_flat_wide"] == 0
    _, nf1, _ = S.close_shadows(v, f, origins, ends, 0.25, step, curved=False, flat_max_m=0.9)
    assert len(nf1) == 0
    # A ray through it (a doorway seen through): open.
    through = np.array([[1.5, 1.5, 1.5]]), np.array([[1.4, 1.6, -0.5]])
    _, nf2, st2 = S.close_shadows(v, f, *through, 0.25, step, curved=False, flat_max_m=3.0)
    assert len(nf2) == 0 and st2["shadow_crossed"] == 1
    # Bent: the hole's rim lifted 5 cm on one side (more than FLAT_TOL_M off one plane).
    bent = v.copy()
    bent[:, 2] = np.where(bent[:, 0] > 1.5, 0.05 * (bent[:, 0] > 1.5), 0.0)
    nv3, nf3, st3 = S.close_shadows(
        bent, f, origins, ends, 0.25, step, curved=False, flat_max_m=3.0
    )
    assert st3["shadow_flat_wide"] == 0 and st3["shadow_closed"] == 0
    # ... but its two halves lie on two planes (z = 0 and z = 5 cm), each patched on its own
    # plane (step 10, flexdrake.environment.planes): no face between the two levels, none
    # beyond the hole (x, y in 1..2 m) by more than a cell's diagonal.
    p3 = np.concatenate([bent, nv3])[nf3]
    assert st3["shadow_plane_closed"] == 2
    level = p3[..., 2]
    assert ((np.abs(level) < 1e-9) | (np.abs(level - 0.05) < 1e-9)).all()
    assert (np.ptp(level, axis=1) == 0.0).all()
    pad = step * np.sqrt(2) + 1e-9
    assert (p3[..., :2] >= 1.0 - pad).all() and (p3[..., :2] <= 2.0 + pad).all()
