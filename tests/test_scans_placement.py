"""Placement: unit, level floor (RANSAC), transform and crop put a scan into the world frame."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flexdrake.config import load_typed
from flexdrake.errors import ScanError, SpecError
from flexdrake.scans import PointCloud
from flexdrake.scans.placement import (
    Placement,
    apply_placement,
    apply_placement_many,
    apply_placement_mesh,
    find_floor,
    find_floor_plane,
    floor_gap_warning,
    level_transform,
    read_placed,
    read_transform_file,
    transform_matrix,
)


def _rotation(axis, angle_rad):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle_rad) * K + (1 - math.cos(angle_rad)) * K @ K


def _room(rng, noise=0.002):
    """A 6 x 5 x 2.6 m room in its own level frame (floor z = 0): floor, a larger ceiling
    (with a soffit), four walls, a 1 x 0.8 m table at 0.75 m and a small pit below the floor."""

    def rect(n, x, y, z):
        return np.column_stack([rng.uniform(*x, n), rng.uniform(*y, n), rng.uniform(*z, n)])

    parts = [
        rect(20000, (-3, 3), (-2.5, 2.5), (0, 0)),  # floor
        rect(26000, (-3.5, 3.5), (-3, 3), (2.6, 2.6)),  # ceiling, larger than the floor
        rect(6000, (-3, -3), (-2.5, 2.5), (0, 2.6)),
        rect(6000, (3, 3), (-2.5, 2.5), (0, 2.6)),
        rect(6000, (-3, 3), (-2.5, -2.5), (0, 2.6)),
        rect(6000, (-3, 3), (2.5, 2.5), (0, 2.6)),
        rect(2000, (0.5, 1.5), (0.2, 1.0), (0.75, 0.75)),  # table top
        rect(300, (-2.0, -1.7), (1.0, 1.3), (-0.4, -0.4)),  # a small pit bottom
    ]
    pts = np.vstack(parts)
    return pts + rng.normal(0, noise, pts.shape), len(parts[0])


def _tilted(pts, tilt_deg=4.0, axis=(1.0, 0.6, 0.0), offset=(0.3, -2.0, -1.7)):
    X = np.eye(4)
    X[:3, :3] = _rotation(axis, math.radians(tilt_deg))
    X[:3, 3] = offset
    return pts @ X[:3, :3].T + X[:3, 3], X


def test_synthetic_tilted_floor_comes_back_level_at_zero():
    rng = np.random.default_rng(1)
    level, n_floor = _room(rng)
    pts, X_true = _tilted(level)
    out, X, info = apply_placement(PointCloud(pts), Placement(level_floor=True))
    floor_z = out.points[:n_floor, 2]
    assert abs(np.median(floor_z)) < 1e-3  # within a mm
    assert np.percentile(np.abs(floor_z), 95) < 0.006  # 3 sigma of the 2 mm noise
    # the true floor normal is X_true's z axis; levelling maps it to +z
    n_true = X_true[:3, 2]
    assert np.degrees(np.arccos(np.clip(X[:3, :3] @ n_true @ [0, 0, 1], -1, 1))) < 0.05
    # table and ceiling keep their heights, so the level frame is the room's own (up to yaw)
    assert np.median(out.points[-2300:-300, 2]) == pytest.approx(0.75, abs=3e-3)
    assert np.median(out.points[n_floor : n_floor + 26000, 2]) == pytest.approx(2.6, abs=3e-3)
    # reported height: the plane's offset along its normal, from the known pose
    assert info["floor_height_m"] == pytest.approx(float(n_true @ X_true[:3, 3]), abs=2e-3)
    assert info["floor_tilt_deg"] == pytest.approx(4.0, abs=0.05)
    assert info["floor_inlier_fraction"] > 0.2
    # X_applied is rigid and maps the input onto the output
    assert np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-12)
    assert np.allclose(pts @ X[:3, :3].T + X[:3, 3], out.points)


def test_find_floor_is_reproducible_and_agrees_with_plane():
    rng = np.random.default_rng(2)
    pts, _ = _tilted(_room(rng)[0], tilt_deg=10.0)
    a = find_floor(pts)
    b = find_floor(pts)
    assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
    plane, height, fraction = a
    assert np.linalg.norm(plane[:3]) == pytest.approx(1.0)
    assert plane[2] > 0 and height == pytest.approx(-plane[3])
    assert 0 < fraction < 1


def test_level_transform_puts_any_plane_at_zero():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = rng.normal(size=3)
        n[2] = abs(n[2]) + 0.1
        n /= np.linalg.norm(n)
        d = rng.uniform(-5, 5)
        # points on the plane n.p + d = 0
        u = np.cross(n, [1.0, 0, 0])
        u /= np.linalg.norm(u)
        w = np.cross(n, u)
        p = -d * n + rng.uniform(-3, 3, (50, 1)) * u + rng.uniform(-3, 3, (50, 1)) * w
        X = level_transform(np.array([*n, d]))
        q = p @ X[:3, :3].T + X[:3, 3]
        assert np.abs(q[:, 2]).max() < 1e-9
        assert np.linalg.det(X[:3, :3]) == pytest.approx(1.0)


def test_transform_forms_and_invariants():
    rng = np.random.default_rng(4)
    pts = rng.uniform(-2, 2, (500, 3))
    yaw = 37.0
    four = Placement(transform=[1.0, -2.0, 0.5, yaw])
    out4, X4, _ = apply_placement(PointCloud(pts), four)
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    expected = pts @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [1.0, -2.0, 0.5]
    assert np.allclose(out4.points, expected)
    sixteen = Placement(transform=X4.reshape(-1).tolist())
    out16, X16, _ = apply_placement(PointCloud(pts), sixteen)
    assert np.allclose(out16.points, out4.points) and np.allclose(X16, X4)
    # distances are preserved (rigid)
    i, j = rng.integers(0, 500, (2, 100))
    assert np.allclose(
        np.linalg.norm(pts[i] - pts[j], axis=1),
        np.linalg.norm(out4.points[i] - out4.points[j], axis=1),
    )
    # the identity changes nothing
    same, X0, info = apply_placement(PointCloud(pts), Placement())
    assert np.array_equal(same.points, pts) and np.array_equal(X0, np.eye(4))
    assert info["floor_height_m"] is None


def test_order_unit_then_level_then_transform_then_crop():
    rng = np.random.default_rng(5)
    level, _ = _room(rng, noise=0.001)
    pts_mm = _tilted(level)[0] * 1000.0
    placement = Placement(
        unit="mm",
        level_floor=True,
        transform=[10.0, 0.0, 0.0, 90.0],
        crop=[0, -10, -0.1, 20, 10, 1.0],
    )
    out, X, info = apply_placement(PointCloud(pts_mm), placement)
    # the same by hand: metres, level, then the transform, then the crop
    lev, X_level, _ = apply_placement(PointCloud(pts_mm / 1000.0), Placement(level_floor=True))
    moved = lev.points @ transform_matrix([10, 0, 0, 90])[:3, :3].T + [10.0, 0, 0]
    inside = ((moved >= [0, -10, -0.1]) & (moved <= [20, 10, 1.0])).all(axis=1)
    assert len(out) == inside.sum() == info["points"]
    assert info["cropped_out"] == len(pts_mm) - inside.sum()
    assert np.allclose(out.points, moved[inside])
    assert np.allclose(X, transform_matrix([10, 0, 0, 90]) @ X_level)
    assert info["unit_scale"] == 1e-3
    # the ceiling (z = 2.6 m) is cropped away, the floor is kept
    assert out.points[:, 2].max() <= 1.0


def test_many_scans_share_one_transform_and_crop_drops_empty_scans():
    rng = np.random.default_rng(6)
    pts, _ = _tilted(_room(rng)[0])
    a = PointCloud(pts[: len(pts) // 2], source="a")
    b = PointCloud(pts[len(pts) // 2 :], source="b")
    far = PointCloud(np.add(pts[:10], [100.0, 0, 0]), source="far")
    clouds, X, _ = apply_placement_many([a, b], Placement(level_floor=True))
    whole, X1, _ = apply_placement(PointCloud(pts), Placement(level_floor=True))
    assert np.allclose(X, X1)
    assert np.allclose(np.vstack([c.points for c in clouds]), whole.points)
    kept, _, info = apply_placement_many([a, far], Placement(crop=[-10, -10, -10, 10, 10, 10]))
    assert [c.source for c in kept] == ["a"] and info["cropped_out"] == 10
    with pytest.raises(ScanError, match="leaves none"):
        apply_placement(a, Placement(crop=[50, 50, 50, 60, 60, 60]))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"unit": "furlong"}, "unit"),
        ({"transform": [1.0, 2.0]}, "transform"),
        ({"transform": [1.0, 2.0, 3.0, float("nan")]}, "transform"),
        ({"transform": [2.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}, "transform"),
        ({"transform": [1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1]}, "transform"),
        ({"transform": [-1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}, "transform"),
        ({"crop": [0, 0, 0, 1, 1]}, "crop"),
        ({"crop": [0, 0, 0, 1, -1, 1]}, "crop"),
    ],
)
def test_validate_names_the_field(kwargs, field):
    with pytest.raises(SpecError, match=rf"^Placement\.{field} = "):
        Placement(**kwargs).validate()


def test_loads_from_yaml_and_transform_file(tmp_path):
    p = load_typed(
        Placement, data="unit: mm\nlevel_floor: true\ntransform: [1, 2, 3, 45]\ncrop: []\n"
    ).validate()
    assert p.unit == "mm" and p.level_floor and p.transform == [1, 2, 3, 45] and p.crop == []
    assert load_typed(Placement, data="{}") == Placement()
    with pytest.raises(SpecError):
        load_typed(Placement, data="level_floor: true\nrotate: 3\n")
    f = tmp_path / "X.txt"
    X = transform_matrix([0.5, 0.2, 0.0, 30.0])
    np.savetxt(f, X, header="X_W_scan")
    assert np.allclose(np.reshape(read_transform_file(f), (4, 4)), X)
    f.write_text("1 2 3\n")
    with pytest.raises(SpecError, match="3 numbers"):
        read_transform_file(f)


def test_no_floor_is_an_error():
    rng = np.random.default_rng(7)
    wall = np.column_stack([rng.uniform(-2, 2, 5000), np.zeros(5000), rng.uniform(0, 2, 5000)])
    with pytest.raises(ScanError, match="find_floor"):
        find_floor_plane(wall)


def test_mesh_is_levelled_and_cropped():
    import trimesh

    box = trimesh.creation.box(extents=[4.0, 3.0, 2.5])
    box.apply_translation([0, 0, 1.25])  # floor at z = 0
    X_tilt = np.eye(4)
    X_tilt[:3, :3] = _rotation([0.3, 1.0, 0.0], math.radians(6.0))
    X_tilt[:3, 3] = [1.0, 2.0, -1.5]
    box.apply_transform(X_tilt)
    out, _, info = apply_placement_mesh(box, Placement(level_floor=True))
    assert abs(out.vertices[:, 2].min()) < 1e-3
    assert out.vertices[:, 2].max() == pytest.approx(2.5, abs=2e-3)
    assert out.volume == pytest.approx(4 * 3 * 2.5, rel=1e-6)
    cut, _, info = apply_placement_mesh(
        box, Placement(level_floor=True, crop=[-9, -9, -1, 9, 9, 1.0])
    )
    assert cut.vertices[:, 2].max() <= 1.0 + 1e-9
    assert cut.area < out.area and info["faces"] == len(cut.faces)


def test_pump_room_floor_levelled_to_zero(shared_scans):
    from flexdrake import scans

    raw = scans.read(shared_scans / "pump_room.e57")
    cloud, _, info = read_placed(shared_scans / "pump_room.e57", Placement(level_floor=True))
    assert -1.95 < info["floor_height_m"] < -1.8  # the scanner stood ~1.9 m above the floor
    assert len(cloud) == len(raw)
    z = cloud.points[:, 2]
    near = np.abs(z) < 0.02
    assert near.mean() > 0.2  # the floor is a large part of the scan
    assert abs(np.median(z[near])) < 3e-3
    assert np.percentile(z, 1) > -0.03  # almost nothing below the floor


def test_floor_gap_warning():
    plane = np.array([0.0, 0.0, 1.0, 1.9])  # the floor at z = -1.9 m
    assert floor_gap_warning([3.0, 1.0, -1.9], plane) is None
    assert floor_gap_warning([3.0, 1.0, -1.87], plane) is None  # within 5 cm
    assert "floats 0.100 m above" in floor_gap_warning([0, 0, -1.8], plane)
    assert "0.200 m below" in floor_gap_warning([0, 0, -2.1], plane)
