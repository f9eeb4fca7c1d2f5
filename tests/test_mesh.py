"""The environment mesher on known geometry, real scans and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from flexdrake.environment import MESHERS, MeshConfig, mesh_cloud
from flexdrake.errors import InputError, SpecError


def sphere_points(n, radius=1.0, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * (radius + noise * rng.standard_normal((n, 1)))


def box_points(n, size=(2.0, 1.0, 0.5), noise=0.0, seed=0):
    """Uniform samples on the surface of an axis-aligned box centred at the origin."""
    rng = np.random.default_rng(seed)
    box = trimesh.creation.box(extents=size)
    p, _ = trimesh.sample.sample_surface(box, n, seed=seed)
    return p + noise * rng.standard_normal(p.shape), box


def random_rigid(seed):
    from scipy.spatial.transform import Rotation

    X = np.eye(4)
    X[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    X[:3, 3] = np.random.default_rng(seed).uniform(-5, 5, 3)
    return X


def triangle_angles_deg(mesh):
    v = mesh.vertices[mesh.faces]
    out = []
    for i in range(3):
        a, b, c = v[:, i], v[:, (i + 1) % 3], v[:, (i + 2) % 3]
        e1, e2 = b - a, c - a
        cos = np.einsum("ij,ij->i", e1, e2) / (
            np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
        )
        out.append(np.degrees(np.arccos(np.clip(cos, -1, 1))))
    return np.stack(out, axis=1)


def test_sphere_vertices_on_surface_and_area_covered():
    r, noise = 1.5, 0.001
    # Dense random samples, voxel-subsampled to 20k points (the mesher's subsample stage).
    pts = sphere_points(80_000, r, noise, seed=1)
    res = mesh_cloud(pts, config=MeshConfig(target_points=20_000))
    assert res.status == "ok", res.reason
    m = res.mesh
    dist = np.abs(np.linalg.norm(m.vertices, axis=1) - r)
    assert dist.max() < 6 * noise
    assert m.area == pytest.approx(4 * np.pi * r**2, rel=0.03)
    assert res.stats["n_points_used"] < 22_000
    assert res.stats["deviation_p99_m"] < 0.01


def test_angle_bounds_hold_for_every_triangle_before_merge():
    pts = sphere_points(30_000, 1.0, 0.0005, seed=2)
    t_min, t_max = 17.0, 105.0
    cfg = MeshConfig(
        theta_t_min_deg=t_min,
        theta_t_max_deg=t_max,
        merge=False,
        fill_gap=0.0,
        target_points=10_000,
    )
    res = mesh_cloud(pts, config=cfg)
    ang = triangle_angles_deg(res.mesh)
    assert len(ang) > 10_000
    assert ang.min() >= t_min - 1e-6
    assert ang.max() <= t_max + 1e-6
    # No edge has more than two faces.
    edges = np.sort(res.mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert counts.max() <= 2


def boundary_edges(mesh):
    _, counts = np.unique(np.sort(mesh.edges, axis=1), axis=0, return_counts=True)
    return int((counts == 1).sum())


def test_mending_closes_sliver_holes_within_the_angle_bounds():
    # Random samples of a closed sphere: the only holes are where the local Delaunay
    # triangles break the angle bounds.
    pts = sphere_points(15_000, 1.0, 0.0, seed=11)
    cfg = dict(merge=False, outlier_ratio=0.0, fill_gap=0.0)
    plain = mesh_cloud(pts, config=MeshConfig(**cfg))
    mended = mesh_cloud(pts, config=MeshConfig(**cfg, mend_rounds=2))
    assert boundary_edges(mended.mesh) < 0.2 * boundary_edges(plain.mesh)
    assert mended.mesh.area > plain.mesh.area
    ang = triangle_angles_deg(mended.mesh)
    assert ang.min() >= 10.0 - 1e-6 and ang.max() <= 120.0 + 1e-6


def test_flat_box_merges_to_few_faces_and_stays_on_the_box():
    size = (2.0, 1.0, 0.5)
    pts, box = box_points(40_000, size, seed=3)
    res = mesh_cloud(pts, config=MeshConfig(target_points=15_000))
    assert res.status == "ok"
    before, after = res.stats["faces_before_merge"], res.stats["faces_after_merge"]
    assert after < before / 5, (before, after)
    # Vertices lie on the box surface (voxel averaging rounds the edges by up to a voxel).
    q = np.abs(res.mesh.vertices) - 0.5 * np.asarray(size)
    sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    d = np.abs(sdf)
    assert np.median(d) < 1e-9
    assert d.max() < res.stats["voxel_m"]
    # The merged mesh still covers the box surface.
    assert res.mesh.area == pytest.approx(box.area, rel=0.05)


def test_cylinder_vertices_within_noise():
    rng = np.random.default_rng(4)
    n, r, noise = 30_000, 0.3, 0.0005
    th = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, 2.0, n)
    rr = r + noise * rng.standard_normal(n)
    pts = np.c_[rr * np.cos(th), rr * np.sin(th), z]
    res = mesh_cloud(pts, config=MeshConfig(target_points=15_000))
    radial = np.hypot(res.mesh.vertices[:, 0], res.mesh.vertices[:, 1])
    assert np.abs(radial - r).max() < 6 * noise
    assert res.mesh.area == pytest.approx(2 * np.pi * r * 2.0, rel=0.05)


def test_invariance_under_random_rigid_transform():
    pts = sphere_points(8000, 1.0, 0.0, seed=5)
    # Voxels are not rotation invariant: no regularising voxels for the exact comparison.
    cfg = MeshConfig(merge=False, outlier_ratio=0.0, regularise=0.0)
    a = mesh_cloud(pts, config=cfg).mesh
    X = random_rigid(6)
    b = mesh_cloud(pts @ X[:3, :3].T + X[:3, 3], config=cfg).mesh
    assert len(a.faces) == len(b.faces)
    assert b.area == pytest.approx(a.area, rel=1e-6)
    # The same set of triangles, moved: compare sorted vertex triples by their positions.
    a.apply_transform(X)
    ca = np.sort(np.round(a.triangles_center, 6).view("f8,f8,f8").ravel())
    cb = np.sort(np.round(b.triangles_center, 6).view("f8,f8,f8").ravel())
    common = np.intersect1d(ca, cb)
    assert len(common) >= 0.99 * len(ca)
    # The full pipeline without voxels (outliers, merge): same counts and area.
    full = MeshConfig(regularise=0.0)
    full_a = mesh_cloud(pts, config=full).mesh
    full_b = mesh_cloud(pts @ X[:3, :3].T + X[:3, 3], config=full).mesh
    assert len(full_a.faces) == len(full_b.faces)
    assert full_b.area == pytest.approx(full_a.area, rel=1e-4)
    # With the default regularising voxels the surface is the same up to the voxel sampling.
    vox_a = mesh_cloud(pts).mesh
    vox_b = mesh_cloud(pts @ X[:3, :3].T + X[:3, 3]).mesh
    assert abs(len(vox_a.faces) - len(vox_b.faces)) < 0.05 * len(vox_a.faces)
    assert vox_b.area == pytest.approx(vox_a.area, rel=0.01)


@pytest.mark.parametrize("ks", [5, 9, 1001, 2.5])
def test_ks_validation(ks):
    with pytest.raises(SpecError, match=r"ks.*10\.\.1000"):
        mesh_cloud(sphere_points(500), config=MeshConfig(ks=ks))


def test_clean_drops_nan_and_duplicates():
    pts = sphere_points(3000, seed=12)
    dirty = np.concatenate([pts, pts[:100], [[np.nan, 0.0, 0.0], [0.0, np.inf, 1.0]]])
    res = mesh_cloud(dirty, config=MeshConfig(outlier_ratio=0.0, regularise=0.0))
    assert res.stats["nonfinite"] == 2 and res.stats["duplicates"] == 100
    assert res.stats["n_points_used"] == 3000


def test_degenerate_input_fails_with_a_reason():
    line = np.c_[np.linspace(0, 1, 100), np.zeros(100), np.zeros(100)]
    res = mesh_cloud(line)
    assert res.status == "failed" and "no face" in res.reason
    with pytest.raises(InputError, match="usable points"):
        mesh_cloud(np.ones((50, 3)))
    with pytest.raises(InputError, match=r"\(n, 3\)"):
        mesh_cloud(np.zeros((10, 2)))


def test_other_config_validation():
    with pytest.raises(SpecError, match="theta_t_max_deg"):
        MeshConfig(theta_t_max_deg=200).validated()
    with pytest.raises(SpecError, match="preset"):
        MeshConfig(preset="tablet").validated()
    with pytest.raises(SpecError, match="method"):
        mesh_cloud(sphere_points(500), method="marching")


def test_larger_ks_gives_smoother_normals():
    from flexdrake.environment import prepare

    pts = sphere_points(10_000, 1.0, 0.003, seed=7)
    err = {}
    for ks in (10, 100):
        hood = prepare.neighbours_kdtree(pts, ks, 24)
        true = pts / np.linalg.norm(pts, axis=1, keepdims=True)
        err[ks] = np.degrees(
            np.arccos(np.abs(np.einsum("ij,ij->i", hood.normals, true)).clip(0, 1))
        )
    assert np.median(err[100]) < 0.5 * np.median(err[10])
    # And the mesh with the smallest Ks still covers the sphere.
    res = mesh_cloud(
        sphere_points(40_000, 1.0, 0.001, seed=7), config=MeshConfig(ks=10, target_points=10_000)
    )
    assert res.mesh.area == pytest.approx(4 * np.pi, rel=0.15)


def test_pump_room_meshes_with_bounded_deviation(shared_scans):
    from flexdrake import scans

    cloud = scans.read(shared_scans / "pump_room.e57")
    res = mesh_cloud(cloud, config=MeshConfig(target_points=60_000))
    assert res.status == "ok"
    s = res.stats
    assert s["normals_without_scanner_pose"] == 0
    assert s["faces_after_merge"] < s["faces_before_merge"]
    assert s["deviation_mean_m"] < 0.005
    assert s["deviation_p99_m"] < 0.05
    # The room is ~4.6 x 4.5 x 3.7 m: the mesh spans it.
    assert np.all(np.ptp(res.mesh.vertices, axis=0) > 3.0)


def test_virtual_test_field_mesh_lies_on_the_cad_scene():
    import open3d as o3d

    from flexdrake.scans import virtual
    from flexdrake.scans.scene import test_field_scene

    clouds = virtual.generate_test_field(40_000, seed=3)
    res = mesh_cloud(clouds)
    assert res.stats["normals_without_scanner_pose"] == 0
    truth = test_field_scene().combined()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(truth.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(truth.faces, dtype=np.uint32)),
    )
    v = np.asarray(res.mesh.vertices, dtype=np.float32)
    d = scene.compute_distance(o3d.core.Tensor(v)).numpy()
    # Range noise is 2 mm (1 sigma); vertices are measured points.
    assert np.median(d) < 0.003
    assert np.quantile(d, 0.99) < 0.012
    # Faces lie on the truth too: their centroids, weighted by area (at 40k points the
    # spacing is ~5 cm: chords of the pipes and faces across creases cut corners).
    c = np.asarray(res.mesh.triangles_center, dtype=np.float32)
    dc = scene.compute_distance(o3d.core.Tensor(c)).numpy()
    area = res.mesh.area_faces
    assert area[dc < 0.02].sum() > 0.98 * area.sum()
    assert np.quantile(dc, 0.99) < 0.03


def test_grid_neighbours_agree_with_kdtree(shared_scans):
    from flexdrake import scans

    cloud = scans.read(shared_scans / "pump_room.e57")
    sub = cloud.select(np.arange(0, len(cloud)) < 40_000)
    cfg = dict(merge=False, deviation_samples=0, fill_gap=0.0)
    grid = mesh_cloud(sub, config=MeshConfig(neighbours="grid", **cfg))
    tree = mesh_cloud(sub, config=MeshConfig(neighbours="kdtree", **cfg))
    assert grid.stats["neighbours"] == "grid" and tree.stats["neighbours"] == "kdtree"
    assert grid.mesh.area == pytest.approx(tree.mesh.area, rel=0.05)


@pytest.mark.parametrize("method", ["poisson", "bpa"])
def test_open3d_backends_run(method):
    assert method in MESHERS
    pts = sphere_points(6000, 1.0, 0.0, seed=8)
    res = mesh_cloud(pts, method=method, config=MeshConfig(merge=False))
    assert res.status == "ok"
    assert res.stats["method"] == method
    assert res.stats["deviation_mean_m"] < 0.02
    assert res.mesh.area == pytest.approx(4 * np.pi, rel=0.1)


def test_face_budget_is_respected():
    pts = sphere_points(60_000, 1.0, 0.0, seed=9)
    cfg = MeshConfig(face_budget=5000, merge=False, target_points=15_000)
    res = mesh_cloud(pts, config=cfg)
    assert len(res.mesh.faces) <= 5000
    assert res.mesh.area == pytest.approx(4 * np.pi, rel=0.05)


def test_simplify_meets_vertex_budget():
    from flexdrake.environment.mesher import simplify

    sphere = trimesh.creation.icosphere(subdivisions=5)  # 10242 vertices
    v, f = simplify(sphere.vertices, sphere.faces, max_faces=10**9, max_vertices=2000)
    assert len(np.unique(f)) <= 2000
    out = trimesh.Trimesh(v, f)
    assert out.area == pytest.approx(sphere.area, rel=0.02)
    _, same_f = simplify(sphere.vertices, sphere.faces, 10**9, 10**6)
    assert len(same_f) == len(sphere.faces)


def test_cli_writes_mesh_and_json(tmp_path, capsys, shared_scans):
    from flexdrake.cli import main

    out = tmp_path / "milk.ply"
    rc = main(["mesh", str(shared_scans / "milk_carton.pcd"), "--out", str(out), "--json"])
    assert rc == 0
    stats = json.loads(capsys.readouterr().out)
    mesh = trimesh.load(out, force="mesh")
    assert len(mesh.faces) == stats["faces"] > 1000
    bad = tmp_path / "bad.ply"
    rc = main(["mesh", str(shared_scans / "milk_carton.pcd"), "--out", str(bad), "--ks", "5"])
    assert rc == 2 and not bad.exists()
    assert list(tmp_path.iterdir()) == [out]
