"""Virtual scanner and test-field scene, checked against the known CAD geometry."""

import dataclasses

import numpy as np
import pytest

from flexdrake import scans
from flexdrake.errors import InputError, SpecError
from flexdrake.scans import scene as S
from flexdrake.scans import virtual as V

FAST = V.VirtualScanConfig(h_step_deg=0.8, v_step_deg=0.8)


@pytest.fixture(scope="module")
def field():
    return S.test_field_scene()


@pytest.fixture(scope="module")
def labelled(field):
    return V.scan_labelled(field, S.DEFAULT_STATIONS, FAST, seed=1)


def test_scene_parts_and_dimensions(field):
    names = set(field)
    assert {"floor", "valve", "rubble", "marker", "pipe_0", "pipe_1", "wall_0"} <= names
    assert sum(n.startswith("wall_") for n in names) >= 4
    for name, mesh in field.items():
        assert mesh.is_watertight and mesh.is_volume, name
    rubble = field["rubble"]
    base = rubble.vertices[np.abs(rubble.vertices[:, 2]) < 1e-9]
    centre = base.mean(axis=0)
    radius = np.linalg.norm(base[:, :2] - centre[:2], axis=1)
    assert 2 * radius.max() == pytest.approx(0.278, abs=1e-9)
    assert rubble.bounds[0, 2] == pytest.approx(0.0)
    marker = field["marker"]
    np.testing.assert_allclose(marker.extents[:2], [0.8, 0.8], atol=1e-12)
    assert marker.bounds[0, 2] == pytest.approx(0.0) and marker.extents[2] < 0.01
    # small-bore pipes exist: 50-100 mm diameter
    diameters = [min(field[n].extents) for n in names if n.startswith("pipe_")]
    assert any(0.05 - 1e-9 <= d <= 0.1 + 1e-9 for d in diameters)
    # the middle is free for the robot (crawler 1.4 x 0.9 m): only floor/marker reach z ~ 0
    for name, mesh in field.items():
        lo, hi = mesh.bounds
        overlaps = (lo[0] < 1.0 and hi[0] > -1.0) and (lo[1] < 0.7 and hi[1] > -0.7)
        assert not overlaps or hi[2] <= 0.0 + 1e-12, name
    # 5 m x 5 m enclosure, walls 2.0-2.5 m high
    walls = [field[n] for n in names if n.startswith("wall_")]
    assert all(2.0 - 1e-9 <= w.bounds[1, 2] <= 2.5 + 1e-9 for w in walls)
    inner = np.array([w.bounds for w in walls])
    assert inner[:, 0, :2].min() == pytest.approx(-2.6) and inner[:, 1, :2].max() == pytest.approx(
        2.6
    )


def _wall_boxes(field):
    return [field[n].bounds for n in field if n.startswith("wall_")]


def test_points_on_known_surfaces(field, labelled):
    clouds, labels = labelled
    names = list(field)
    sigma = FAST.range_noise_m
    seen = {}
    for cloud, lab in zip(clouds, labels, strict=True):
        d = cloud.points - cloud.scanner_position_W
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        floor = lab == names.index("floor")
        assert floor.sum() > 1000
        # floor top z = 0: range error is z / u_z, Gaussian with the configured sigma
        err = cloud.points[floor, 2] / -u[floor, 2]
        assert np.abs(err).max() < 6 * sigma
        assert np.std(err) == pytest.approx(sigma, rel=0.15)
        for name in ("pipe_0", "pipe_1", "pipe_3"):
            m = lab == names.index(name)
            seen[name] = seen.get(name, 0) + int(m.sum())
            mesh = field[name]
            axis = np.argmax(mesh.extents)
            others = [i for i in range(3) if i != axis]
            centre = mesh.bounds.mean(axis=0)[others]
            radius = min(mesh.extents) / 2
            dist = np.linalg.norm(cloud.points[m][:, others] - centre, axis=1)
            sagitta = radius * (1 - np.cos(np.pi / 32))
            assert np.all(np.abs(dist - radius) < 6 * sigma + sagitta), name
        for name in names:
            if not name.startswith("wall_"):
                continue
            lo, hi = field[name].bounds
            pts = cloud.points[lab == names.index(name)]
            seen[name] = seen.get(name, 0) + len(pts)
            # on the box surface: inside the box grown by the noise, outside it shrunk
            assert np.all((pts > lo - 6 * sigma) & (pts < hi + 6 * sigma)), name
            gap = np.minimum(pts - lo, hi - pts).min(axis=1)
            assert np.all(gap < 6 * sigma), name
    assert all(v > 20 for v in seen.values()), seen


def test_noise_free_points_exactly_on_scene(field):
    import open3d as o3d

    cfg = dataclasses.replace(FAST, range_noise_m=0.0)
    clouds = V.scan(field, S.DEFAULT_STATIONS[:1], cfg, seed=0)
    combined = field.combined()
    rcs = o3d.t.geometry.RaycastingScene()
    rcs.add_triangles(
        o3d.core.Tensor(combined.vertices.astype(np.float32)),
        o3d.core.Tensor(combined.faces.astype(np.uint32)),
    )
    pts = clouds[0].points
    dist = rcs.compute_distance(o3d.core.Tensor(pts.astype(np.float32))).numpy()
    # Only float32 rounding separates the points from the surface: Open3D casts the rays in
    # float32 (a hit's error a few eps32 times the range), and the points and the triangles
    # are rounded to float32 here (eps32 times the coordinates). 16 eps32 (range + |x|) is
    # about 1.6e-5 m here; measured 1.1e-6 m. A point off the surface by a range step fails.
    reach = np.linalg.norm(pts - clouds[0].scanner_position_W, axis=1).max() + np.abs(pts).max()
    assert dist.max() < 16 * np.finfo(np.float32).eps * reach


def _segment_hits_box(p0, p1, lo, hi):
    """Slab test: does the segment p0->p1 ((n, 3) each) pass through the open box?"""
    d = p1 - p0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - p0) / d
        t1 = (hi - p0) / d
    tmin = np.nanmax(np.where(np.isnan(t0), -np.inf, np.minimum(t0, t1)), axis=1)
    tmax = np.nanmin(np.where(np.isnan(t0), np.inf, np.maximum(t0, t1)), axis=1)
    inside_axis = (d != 0) | ((p0 > lo) & (p0 < hi))
    return inside_axis.all(axis=1) & (tmin < tmax) & (tmax > 0) & (tmin < 1)


def test_occlusion_no_point_behind_a_wall(field, labelled):
    clouds, _ = labelled
    boxes = _wall_boxes(field)
    for cloud in clouds:
        s = cloud.scanner_position_W
        d = cloud.points - s
        r = np.linalg.norm(d, axis=1, keepdims=True)
        end = s + d * (1 - 0.02 / r)  # stop 2 cm short of the point
        for lo, hi in boxes:
            hits = _segment_hits_box(np.broadcast_to(s, end.shape), end, lo + 1e-3, hi - 1e-3)
            assert not hits.any(), (lo, hi, cloud.points[hits][:3])
        # some rays leave through the door gap and land on the slab outside the walls
    outside = np.concatenate([c.points[:, 1] < -2.6 for c in clouds])
    door = np.concatenate([c.points[c.points[:, 1] < -2.6, 0] for c in clouds])
    assert outside.any() and np.all(np.abs(door - 0.8) < 1.5)


def test_recast_first_hit_is_the_point(field, labelled):
    import open3d as o3d

    clouds, _ = labelled
    combined = field.combined()
    rcs = o3d.t.geometry.RaycastingScene()
    rcs.add_triangles(
        o3d.core.Tensor(combined.vertices.astype(np.float32)),
        o3d.core.Tensor(combined.faces.astype(np.uint32)),
    )
    for cloud in clouds:
        d = cloud.points - cloud.scanner_position_W
        r = np.linalg.norm(d, axis=1)
        rays = np.hstack([np.broadcast_to(cloud.scanner_position_W, d.shape), d / r[:, None]])
        t = rcs.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        assert np.abs(t - r).max() < 6 * FAST.range_noise_m + 1e-4


def test_grid_indices_consistent(labelled):
    clouds, _ = labelled
    for cloud in clouds:
        rows, cols = cloud.grid_shape
        assert rows == int(150 / 0.8) + 1 and cols == 450
        gi = cloud.grid_index
        assert gi.min() >= 0 and (gi[:, 0] < rows).all() and (gi[:, 1] < cols).all()
        assert len(np.unique(gi, axis=0)) == len(cloud)
        el = np.radians(90.0 - 0.8 * gi[:, 0])
        az = np.radians(0.8 * gi[:, 1])
        u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        d = cloud.points - cloud.scanner_position_W
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        assert np.degrees(np.arccos(np.clip((u * d).sum(1), -1, 1))).max() < 1e-4
        assert (el >= np.radians(-60.0) - 1e-12).all()


def test_grazing_and_range_limits(field):
    cfg = dataclasses.replace(FAST, dropout_fraction=0.0, grazing_soft_deg=60.0,
                              grazing_cutoff_deg=70.0, max_range_m=3.0)  # fmt: skip
    clouds, labels = V.scan_labelled(field, S.DEFAULT_STATIONS, cfg, seed=2)
    floor = list(field).index("floor")
    for cloud, lab in zip(clouds, labels, strict=True):
        d = cloud.points - cloud.scanner_position_W
        r = np.linalg.norm(d, axis=1)
        assert r.max() < 3.0 + 6 * cfg.range_noise_m
        inc = np.degrees(np.arccos(np.abs(d[lab == floor, 2]) / r[lab == floor]))
        assert inc.max() < 70.0 + 0.1


def test_seed_reproducible(field):
    a = V.scan(field, S.DEFAULT_STATIONS, FAST, seed=5)
    b = V.scan(field, S.DEFAULT_STATIONS, FAST, seed=5)
    c = V.scan(field, S.DEFAULT_STATIONS, FAST, seed=6)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.points, y.points)
        np.testing.assert_array_equal(x.grid_index, y.grid_index)
    assert not np.array_equal(a[0].points[:100], c[0].points[:100])


def test_generate_exact_count_and_fields():
    clouds = V.generate_test_field(30_000, seed=3)
    assert len(clouds) == 3 and sum(len(c) for c in clouds) == 30_000
    for c, st in zip(clouds, S.DEFAULT_STATIONS, strict=True):
        np.testing.assert_allclose(c.scanner_position_W, st)
        assert 0 <= c.intensity.min() and c.intensity.max() <= 1
        assert c.colors.shape == (len(c), 3)


def test_intensity_follows_reflectance_and_incidence(field, labelled):
    clouds, labels = labelled
    names = list(field)
    cloud, lab = clouds[0], labels[0]
    floor = lab == names.index("floor")
    d = cloud.points[floor] - cloud.scanner_position_W
    cos_inc = np.abs(d[:, 2]) / np.linalg.norm(d, axis=1)
    assert np.corrcoef(cos_inc, cloud.intensity[floor])[0, 1] > 0.8


def test_write_scene_keeps_names(field, tmp_path):
    for target in (tmp_path / "field.glb", tmp_path / "parts"):
        S.write_scene(target, field)
        back = S.read_scene(target)
        assert set(back) == set(field)
        for name in field:
            np.testing.assert_allclose(back[name].bounds, field[name].bounds, atol=1e-6)


def test_config_errors():
    with pytest.raises(SpecError, match="h_step_deg = -1"):
        V.scan(S.test_field_scene(), S.DEFAULT_STATIONS, V.VirtualScanConfig(h_step_deg=-1))
    with pytest.raises(InputError, match=r"stations\[1\] = \[2.55, 0.0, 1.0\]: inside a solid"):
        V.scan(S.test_field_scene(), [[0, 0, 1.5], [2.55, 0.0, 1.0]], FAST)
    with pytest.raises(InputError, match=r"stations: expected \(k, 3\)"):
        V.scan(S.test_field_scene(), [[0, 0]], FAST)


def test_committed_small_scan_matches_generator():
    spec = V.load_spec(V.default_spec_path())
    path = V.default_spec_path().parent / "test_field_small.e57"
    assert path.stat().st_size < 2_500_000  # 50k points + ~44k no-return cells
    stored = scans.read_scans(path)
    fresh = V.generate_from_spec(spec)
    assert [len(c) for c in stored] == [len(c) for c in fresh]
    assert sum(len(c) for c in stored) == spec.n_points
    for s, f in zip(stored, fresh, strict=True):
        np.testing.assert_allclose(s.points, f.points, atol=2e-5)  # E57 single precision
        np.testing.assert_array_equal(s.grid_index, f.grid_index)
        np.testing.assert_allclose(s.scanner_position_W, f.scanner_position_W)
        np.testing.assert_allclose(s.miss_directions, f.miss_directions, atol=1e-6)
        np.testing.assert_array_equal(s.miss_grid_index, f.miss_grid_index)


def test_scanned_marker_and_rubble_sizes(field):
    """Measured from the scan itself: the marker square spans 0.8 m, rubble fits 0.278 m."""
    cfg = dataclasses.replace(FAST, h_step_deg=0.25, v_step_deg=0.25, v_max_deg=0.0)
    clouds, labels = V.scan_labelled(field, S.DEFAULT_STATIONS, cfg, seed=0)
    names = list(field)
    pts = np.concatenate(clouds_pts(clouds, labels, names.index("marker")))
    span = np.ptp(pts[:, :2], axis=0)
    assert np.all(span <= 0.8 + 6 * cfg.range_noise_m) and np.all(span > 0.75), span
    rub = np.concatenate(clouds_pts(clouds, labels, names.index("rubble")))
    r = np.linalg.norm(rub[:, :2] - np.array(S.RUBBLE_CENTRE_W), axis=1)
    assert len(rub) > 50 and r.max() <= 0.139 + 0.01 and r.max() > 0.12
    assert rub[:, 2].max() <= S.RUBBLE_HEIGHT_M + 0.01


def clouds_pts(clouds, labels, part):
    return [c.points[lab == part] for c, lab in zip(clouds, labels, strict=True)]
