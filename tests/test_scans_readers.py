"""Scan readers on the real shared scans and on files written here with independent tools."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from flexdrake import scans
from flexdrake.errors import InputError, ScanError

# README table of ../shared/scans: file -> points (valid points for office_rgbd).
README_COUNTS = {
    "pump_room.e57": 155_201,
    "room_scan1.pcd": 112_586,
    "room_scan2.pcd": 112_624,
    "apartment_room.ply": 36_674,
    "hall_scan.xyz": 88_206,
    "office_rgbd.pcd": 254_456,
    "milk_carton.pcd": 13_704,
    "autzen_trim.laz": 110_000,
    "simple.las": 1_065,
}


@pytest.mark.parametrize("name", sorted(README_COUNTS))
def test_shared_scan_point_counts(shared_scans, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # LAS extent and office NaN warnings are expected
        cloud = scans.read(shared_scans / name)
    assert len(cloud) == README_COUNTS[name]
    assert cloud.points.dtype == np.float64 and cloud.points.shape == (README_COUNTS[name], 3)
    assert np.isfinite(cloud.points).all()


def test_office_rgbd_nan_dropped_and_grid(shared_scans):
    with pytest.warns(scans.DroppedPointsWarning, match="dropped 52744 of 307200"):
        cloud = scans.read(shared_scans / "office_rgbd.pcd")
    assert cloud.dropped == 307_200 - 254_456
    assert cloud.grid_shape == (480, 640)
    assert cloud.colors is not None and 0 <= cloud.colors.min() and cloud.colors.max() <= 1
    # grid index is the organised position: row * width + col, unique, inside the grid
    flat = cloud.grid_index[:, 0] * 640 + cloud.grid_index[:, 1]
    assert len(np.unique(flat)) == len(cloud) and flat.max() < 480 * 640


def test_e57_fields_match_pye57(shared_scans):
    import pye57

    cloud = scans.read(shared_scans / "pump_room.e57")
    ref = pye57.E57(str(shared_scans / "pump_room.e57")).read_scan(
        0, intensity=True, colors=True, row_column=True
    )
    xyz = np.column_stack([ref["cartesianX"], ref["cartesianY"], ref["cartesianZ"]])
    np.testing.assert_allclose(cloud.points, xyz, atol=1e-9)
    np.testing.assert_allclose(cloud.intensity, ref["intensity"], rtol=1e-6)
    np.testing.assert_allclose(cloud.colors[:, 0] * 255, ref["colorRed"], atol=1e-6)
    np.testing.assert_array_equal(cloud.grid_index[:, 0], ref["rowIndex"])
    np.testing.assert_array_equal(cloud.grid_index[:, 1], ref["columnIndex"])
    assert cloud.grid_shape == (1074, 345)
    assert len(np.unique(cloud.grid_index, axis=0)) == len(cloud)  # one point per cell
    np.testing.assert_allclose(cloud.scanner_position_W, 0.0)


def test_e57_pose_applied(tmp_path):
    """Scans written with pye57 under known poses come back in world, scanner at t."""
    import pye57
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    path = tmp_path / "two.e57"
    truth = []
    with pye57.E57(str(path), mode="w") as e57:
        for i in range(2):
            local = rng.uniform(-3, 3, (500, 3))
            rot = Rotation.random(random_state=i)
            t = rng.uniform(-10, 10, 3)
            x, y, z, w = rot.as_quat()
            e57.write_scan_raw(
                {"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2]},
                name=f"s{i}",
                rotation=np.array([w, x, y, z]),
                translation=t,
            )
            truth.append((rot.apply(local) + t, t))
    clouds = scans.read_scans(path)
    assert len(clouds) == 2
    for cloud, (world, t) in zip(clouds, truth, strict=True):
        np.testing.assert_allclose(cloud.points, world, atol=1e-5)  # E57 single precision
        np.testing.assert_allclose(cloud.scanner_position_W, t, atol=1e-12)
    merged = scans.read(path)
    assert len(merged) == 1000
    np.testing.assert_allclose(merged.points[500:], truth[1][0], atol=1e-5)


def test_las_scale_offset(shared_scans, tmp_path):
    import laspy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cloud = scans.read(shared_scans / "simple.las")
    las = laspy.read(str(shared_scans / "simple.las"))
    np.testing.assert_allclose(cloud.points, np.column_stack([las.x, las.y, las.z]))
    # a file with a non-trivial scale and offset: X_int * scale + offset
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = np.array([0.001, 0.002, 0.0005])
    header.offsets = np.array([100.0, -50.0, 7.0])
    out = laspy.LasData(header)
    ints = np.random.default_rng(0).integers(-3000, 3000, (200, 3))
    out.X, out.Y, out.Z = ints.T
    out.write(str(tmp_path / "s.laz"))
    got = scans.read(tmp_path / "s.laz")
    np.testing.assert_allclose(got.points, ints * header.scales + header.offsets, atol=1e-9)


def test_units_and_warning(shared_scans, tmp_path):
    metres = scans.read(shared_scans / "apartment_room.ply")
    with pytest.warns(UserWarning, match="unit='m'"):
        mm = scans.read(shared_scans / "apartment_room.ply", unit="mm")
    np.testing.assert_allclose(mm.points, metres.points * 1e-3)
    ft = scans.read(shared_scans / "apartment_room.ply", unit="ft")
    np.testing.assert_allclose(ft.points, metres.points * 0.3048)
    # the same room stored in millimetres, read as metres: warns and names mm
    scans.write(tmp_path / "room_mm.ply", scans.PointCloud(points=metres.points * 1000.0))
    with pytest.warns(UserWarning, match="probably in mm"):
        scans.read(tmp_path / "room_mm.ply")
    with pytest.warns(UserWarning, match="georeferenced"):
        scans.read(shared_scans / "autzen_trim.laz")
    with pytest.raises(InputError, match="unit 'furlong': unknown"):
        scans.read(shared_scans / "apartment_room.ply", unit="furlong")


def _cloud(n=300, seed=0, grid=False):
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    kw = {}
    if grid:
        idx = rng.permutation(20 * 30)[:n]
        kw = dict(grid_shape=(20, 30), grid_index=np.column_stack(np.divmod(idx, 30)))
    return scans.PointCloud(
        points=rng.uniform(-4, 4, (n, 3)),
        normals=normals / np.linalg.norm(normals, axis=1, keepdims=True),
        colors=rng.integers(0, 256, (n, 3)) / 255.0,
        intensity=rng.uniform(0, 1, n),
        scanner_position_W=np.array([0.5, -1.0, 1.5]),
        source="test",
        **kw,
    )


@pytest.mark.parametrize("ext", [".ply", ".pcd", ".xyz", ".e57"])
def test_round_trip(tmp_path, ext):
    cloud = _cloud(grid=True)
    path = scans.write(tmp_path / f"c{ext}", cloud)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp file left behind
    back = scans.read(path)
    tol = 1e-5 if ext == ".e57" else 1e-7  # E57 via pye57 stores single precision
    np.testing.assert_allclose(back.points, cloud.points, atol=tol)
    np.testing.assert_allclose(back.intensity, cloud.intensity, atol=1e-6)
    np.testing.assert_allclose(back.colors, cloud.colors, atol=1e-6)
    if ext in (".ply", ".pcd", ".xyz"):
        np.testing.assert_allclose(back.normals, cloud.normals, atol=1e-6)
    if ext == ".e57":
        np.testing.assert_allclose(back.scanner_position_W, cloud.scanner_position_W)
        np.testing.assert_array_equal(back.grid_index, cloud.grid_index)


def test_bad_inputs(shared_scans, tmp_path):
    with pytest.raises(ScanError, match=r"nope\.ply: file not found"):
        scans.read(tmp_path / "nope.ply")
    (tmp_path / "a.foo").write_text("1 2 3\n")
    with pytest.raises(ScanError, match=r"a\.foo: unknown scan format '\.foo'"):
        scans.read(tmp_path / "a.foo")
    (tmp_path / "empty.xyz").write_text("")
    with pytest.raises(ScanError, match=r"empty\.xyz.*empty"):
        scans.read(tmp_path / "empty.xyz")
    (tmp_path / "comments.xyz").write_text("# x y z\n")
    with pytest.raises(ScanError, match="no points"):
        scans.read(tmp_path / "comments.xyz")
    (tmp_path / "nan.xyz").write_text("nan nan nan\ninf 1 2\n")
    with pytest.raises(ScanError, match=r"nan\.xyz: all 2 points .* NaN or inf"):
        scans.read(tmp_path / "nan.xyz")
    (tmp_path / "ragged.xyz").write_text("1 2 3\n4 5\n")
    with pytest.raises(ScanError, match=r"ragged\.xyz: malformed"):
        scans.read(tmp_path / "ragged.xyz")
    (tmp_path / "short.pts").write_text("3\n1 2 3 0 0 0 0\n1 2 3 0 0 0 0\n")
    with pytest.raises(ScanError, match=r"short\.pts: truncated: 2 point lines"):
        scans.read(tmp_path / "short.pts")
    with pytest.raises(ScanError, match="empty point cloud"):
        scans.write(tmp_path / "x.ply", scans.PointCloud(points=np.zeros((0, 3))))
    with pytest.raises(ScanError, match="cannot write format"):
        scans.write(tmp_path / "x.las", _cloud())


@pytest.mark.parametrize(
    "name", ["pump_room.e57", "room_scan1.pcd", "apartment_room.ply", "autzen_trim.laz",
             "simple.las", "hall_scan.xyz"],
)  # fmt: skip
def test_truncated_files_fail_loudly(shared_scans, tmp_path, name):
    data = (shared_scans / name).read_bytes()
    cut = tmp_path / name
    if name.endswith(".xyz"):  # cut in the middle of a line, after its first number
        end = data.index(b" ", len(data) // 2)
    else:
        end = len(data) // 2
    cut.write_bytes(data[:end])
    with pytest.raises(ScanError, match=name.replace(".", r"\.")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scans.read(cut)


def test_text_columns(tmp_path):
    rng = np.random.default_rng(1)
    xyz = rng.uniform(-2, 2, (50, 3))
    inten = rng.integers(-2048, 2047, 50)
    rgb = rng.integers(0, 256, (50, 3))
    rows = [
        f"{x} {y} {z} {i} {r} {g} {b}"
        for (x, y, z), i, (r, g, b) in zip(xyz, inten, rgb, strict=True)
    ]
    (tmp_path / "a.pts").write_text("50\n" + "\n".join(rows) + "\n")
    cloud = scans.read(tmp_path / "a.pts")
    np.testing.assert_allclose(cloud.points, xyz)
    np.testing.assert_allclose(cloud.intensity, inten)
    np.testing.assert_allclose(cloud.colors, rgb / 255.0)
    # comma-separated with a header naming the columns, in another order
    lines = ["# x, y, z, nx, ny, nz"] + [",".join(map(str, [*p, 0, 0, 1])) for p in xyz]
    (tmp_path / "b.txt").write_text("\n".join(lines) + "\n")
    cloud = scans.read(tmp_path / "b.txt", unit="in")
    np.testing.assert_allclose(cloud.points, xyz * 0.0254)
    np.testing.assert_allclose(cloud.normals, np.tile([0.0, 0.0, 1.0], (50, 1)))
    assert cloud.colors is None and cloud.intensity is None


def test_transformed_and_select_match_drake():
    from pydrake.math import RigidTransform, RollPitchYaw

    cloud = _cloud()
    X = RigidTransform(RollPitchYaw(0.3, -0.2, 1.1), [1.0, 2.0, -0.5])
    moved = cloud.transformed(X)
    np.testing.assert_allclose(
        moved.points, (X.GetAsMatrix34() @ np.c_[cloud.points, np.ones(300)].T).T
    )
    np.testing.assert_allclose(moved.scanner_position_W, X @ cloud.scanner_position_W)
    np.testing.assert_allclose(moved.normals, cloud.normals @ X.rotation().matrix().T, atol=1e-12)
    back = moved.transformed(X.inverse())
    np.testing.assert_allclose(back.points, cloud.points, atol=1e-12)
    sub = cloud.select(cloud.points[:, 2] > 0)
    assert len(sub) == int((cloud.points[:, 2] > 0).sum()) and (sub.points[:, 2] > 0).all()
    assert len(sub.intensity) == len(sub) and len(sub.colors) == len(sub)


def test_read_mesh(tmp_path):
    import trimesh

    box = trimesh.creation.box(extents=[200.0, 300.0, 400.0])
    box.export(tmp_path / "box.stl")
    box.export(tmp_path / "box.ply")
    for name in ("box.stl", "box.ply"):
        mesh = scans.read_mesh(tmp_path / name, unit="cm")
        np.testing.assert_allclose(mesh.extents, [2.0, 3.0, 4.0])
        assert mesh.is_watertight
    with pytest.raises(ScanError, match="no triangles"):
        scans.read_mesh(scans.write(tmp_path / "pts.ply", _cloud()))
