"""Property-based tests (hypothesis) of every reader and parser of the inputs: point files
(PLY, PCD, XYZ, PTS, LAS, E57), YAML configs, transform files and placements. Random bytes,
truncations, NaN/inf, huge and tiny values and wrong units give either a result or a
FlexdrakeError, never another exception; a result holds only finite points."""

from __future__ import annotations

import struct
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flexdrake import scans
from flexdrake.config import load_typed
from flexdrake.errors import FlexdrakeError, SpecError

REPO = Path(__file__).resolve().parents[1]
SETTINGS = settings(
    max_examples=int(__import__("os").environ.get("FUZZ_N", 60)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=not __import__("os").environ.get("FUZZ_N"),
)

FORMATS = [".ply", ".pcd", ".xyz", ".pts", ".txt", ".las", ".laz", ".e57"]


def read_or_error(path: Path):
    """scans.read_scans(path): a list of clouds with finite (n, 3) points, or None after a
    FlexdrakeError. Any other exception fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            clouds = scans.read_scans(path)
        except FlexdrakeError as exc:
            assert str(exc).strip() and "\n" not in str(exc).strip(), repr(exc)
            return None
    assert clouds
    for c in clouds:
        assert c.points.dtype == np.float64 and c.points.ndim == 2 and c.points.shape[1] == 3
        assert len(c) > 0 and np.isfinite(c.points).all()
    return clouds


def _in_tmp(name: str, data: bytes):
    d = tempfile.TemporaryDirectory()
    path = Path(d.name) / name
    path.write_bytes(data)
    return d, path


@SETTINGS
@given(ext=st.sampled_from(FORMATS), data=st.binary(min_size=0, max_size=2000))
def test_random_bytes(ext, data):
    d, path = _in_tmp(f"f{ext}", data)
    with d:
        read_or_error(path)


def _sample_files() -> dict[str, bytes]:
    """Small valid files of every format, written here."""
    rng = np.random.default_rng(0)
    cloud = scans.PointCloud(
        rng.uniform(-2, 2, (60, 3)),
        intensity=rng.uniform(0, 1, 60),
        colors=rng.uniform(0, 1, (60, 3)),
        scanner_position_W=np.zeros(3),
    )
    out = {}
    with tempfile.TemporaryDirectory() as d:
        for ext in (".ply", ".pcd", ".xyz", ".e57"):
            p = Path(d) / f"s{ext}"
            scans.write(p, cloud)
            out[ext] = p.read_bytes()
        import laspy

        header = laspy.LasHeader(point_format=3, version="1.2")
        header.scales = np.array([0.001, 0.001, 0.001])
        las = laspy.LasData(header)
        las.x, las.y, las.z = cloud.points.T
        p = Path(d) / "s.las"
        las.write(str(p))
        out[".las"] = p.read_bytes()
    out[".pts"] = b"60\n" + b"".join(
        f"{x} {y} {z} 0.5 10 20 30\n".encode() for x, y, z in cloud.points
    )
    head = "ply\nformat ascii 1.0\nelement vertex 60\nproperty float x\nproperty float y\n"
    head += "property float z\nend_header\n"
    out["ascii.ply"] = (head + "".join(f"{x} {y} {z}\n" for x, y, z in cloud.points)).encode()
    return out


SAMPLES = _sample_files()


@SETTINGS
@given(name=st.sampled_from(sorted(SAMPLES)), cut=st.floats(0.0, 1.0))
def test_truncated_files(name, cut):
    data = SAMPLES[name]
    n = int(cut * len(data))
    ext = name if name.startswith(".") else Path(name).suffix
    d, path = _in_tmp(f"t{ext}", data[:n])
    with d:
        clouds = read_or_error(path)
        if clouds is not None and n < len(data) and ext in (".ply", ".pcd", ".las", ".e57"):
            # a binary file cut short must not read as the whole cloud
            assert sum(len(c) for c in clouds) <= 60


@SETTINGS
@example(name=".pcd", flips=[(0.03515625, 128)])  # found by fuzzing: a non-UTF-8 field name
@given(
    name=st.sampled_from(sorted(SAMPLES)),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), min_size=1, max_size=8),
)
def test_corrupted_bytes(name, flips):
    data = bytearray(SAMPLES[name])
    for where, value in flips:
        data[min(int(where * len(data)), len(data) - 1)] = value
    ext = name if name.startswith(".") else Path(name).suffix
    d, path = _in_tmp(f"c{ext}", bytes(data))
    with d:
        read_or_error(path)


SPECIAL = st.sampled_from([np.nan, np.inf, -np.inf, 1e308, -1e308, 1e-308, 5e-324, 0.0, -0.0])
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), SPECIAL)


@SETTINGS
@example(points=[(0.0, 0.0, 0.0), (0.0, 0.0, 5e-324)], fmt="ascii.ply")  # found by fuzzing
@given(
    points=st.lists(st.tuples(VALUES, VALUES, VALUES), min_size=1, max_size=30),
    fmt=st.sampled_from(["ascii.ply", "binary.ply", ".pcd", ".xyz", ".pts"]),
)
def test_any_float_values(points, fmt):
    """Any float64 coordinates, NaN/inf/huge/tiny included: the finite points come back
    (ASCII formats: exactly as written by repr), the others are dropped and counted."""
    pts = np.array(points, dtype=np.float64)
    finite = np.isfinite(pts).all(axis=1)
    if fmt == "ascii.ply":
        head = f"ply\nformat ascii 1.0\nelement vertex {len(pts)}\nproperty double x\n"
        head += "property double y\nproperty double z\nend_header\n"
        data = (head + "".join(" ".join(repr(float(v)) for v in p) + "\n" for p in pts)).encode()
    elif fmt == "binary.ply":
        head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(pts)}\n"
        head += "property double x\nproperty double y\nproperty double z\nend_header\n"
        data = head.encode() + b"".join(struct.pack("<3d", *p) for p in pts)
    elif fmt == ".pcd":
        head = (
            "VERSION 0.7\nFIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\n"
            f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\n"
            "DATA binary\n"
        )
        data = head.encode() + pts.astype("<f8").tobytes()
    elif fmt == ".pts":
        data = (f"{len(pts)}\n" + "".join(" ".join(repr(float(v)) for v in p) + "\n"
                                          for p in pts)).encode()  # fmt: skip
    else:
        data = "".join(" ".join(repr(float(v)) for v in p) + "\n" for p in pts).encode()
    ext = ".ply" if fmt.endswith(".ply") else fmt
    d, path = _in_tmp(f"v{ext}", data)
    with d:
        clouds = read_or_error(path)
        if not finite.any():
            assert clouds is None  # all NaN/inf: an error, not an empty cloud
            return
        assert clouds is not None
        (cloud,) = clouds
        assert cloud.dropped == int((~finite).sum())
        np.testing.assert_array_equal(cloud.points, pts[finite])


@SETTINGS
@given(unit=st.text(max_size=6))
def test_units(unit):
    from flexdrake.scans.units import UNITS

    path = REPO / "scans" / "test_field_small.e57"
    if unit.lower() in UNITS:
        return
    with pytest.raises(FlexdrakeError, match="unknown"):
        scans.read_scans(path, unit=unit)


@pytest.mark.parametrize("unit", ["m", "mm", "cm", "ft", "in"])
def test_every_unit_scales_exactly(unit):
    from flexdrake.scans.units import UNITS

    d, path = _in_tmp("u.ply", SAMPLES["ascii.ply"])
    with d, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        metres = scans.read(path)
        other = scans.read(path, unit=unit)
    np.testing.assert_allclose(other.points, metres.points * UNITS[unit], rtol=1e-15)


# --- YAML configs ---------------------------------------------------------------------------


def _schemas():
    from flexdrake.robot.spec import RobotSpec
    from flexdrake.scans.placement import Placement
    from flexdrake.scans.virtual import TestFieldSpec

    return [RobotSpec, TestFieldSpec, Placement]


SCHEMAS = _schemas()


def load_or_error(schema, text: str):
    try:
        return load_typed(schema, data=text)
    except SpecError as exc:
        assert str(exc).strip() and "\n" not in str(exc).strip(), repr(exc)
        return None


@SETTINGS
@given(schema=st.sampled_from(SCHEMAS), text=st.text(max_size=300))
def test_yaml_random_text(schema, text):
    load_or_error(schema, text)


def _field_names(schema) -> list[str]:
    import dataclasses

    names = []
    for f in dataclasses.fields(schema):
        names.append(f.name)
        default = getattr(schema(), f.name)
        if dataclasses.is_dataclass(default):
            names += [g.name for g in dataclasses.fields(default)]
    return names


SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**20), 10**20),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)


@SETTINGS
@given(data=st.data(), schema=st.sampled_from(SCHEMAS))
def test_yaml_structures_with_real_field_names(data, schema):
    """Mappings whose keys are (mostly) real field names and whose values are anything: a
    loaded config or one SpecError line."""
    import yaml

    keys = st.one_of(st.sampled_from(_field_names(schema)), st.text(max_size=6))
    tree = st.recursive(
        SCALARS,
        lambda children: st.one_of(
            st.lists(children, max_size=4), st.dictionaries(keys, children, max_size=4)
        ),
        max_leaves=12,
    )
    doc = data.draw(st.dictionaries(keys, tree, max_size=6))
    text = yaml.safe_dump(doc, allow_unicode=True)
    result = load_or_error(schema, text)
    if result is not None and hasattr(result, "validate"):
        try:
            result.validate()
        except FlexdrakeError:
            pass


@SETTINGS
@given(cut=st.integers(0, 4000))
def test_truncated_robot_spec(cut):
    from flexdrake.robot.spec import RobotSpec, validate

    text = (REPO / "models" / "flexarm.yaml").read_text()[:cut]
    spec = load_or_error(RobotSpec, text)
    if spec is not None:
        try:
            validate(spec)
        except SpecError:
            pass


# --- transform files and placements ------------------------------------------------------


@SETTINGS
@given(text=st.text(max_size=200))
def test_transform_file_random_text(text):
    from flexdrake.scans.placement import read_transform_file

    d, path = _in_tmp("X.txt", text.encode("utf-8", "replace"))
    with d:
        try:
            values = read_transform_file(path)
        except SpecError:
            return
        assert len(values) in (4, 16) and np.isfinite(values).all()


@SETTINGS
@given(
    transform=st.one_of(
        st.just([]),
        st.lists(VALUES, min_size=4, max_size=4),
        st.lists(VALUES, min_size=16, max_size=16),
        st.lists(VALUES, max_size=20),
    ),
    crop=st.one_of(st.just([]), st.lists(VALUES, max_size=7)),
    unit=st.sampled_from(["m", "mm", "ft", "parsec", ""]),
)
def test_placement_any_values(transform, crop, unit):
    from flexdrake.scans.placement import Placement, apply_placement

    placement = Placement(unit=unit, transform=list(transform), crop=list(crop))
    rng = np.random.default_rng(0)
    cloud = scans.PointCloud(rng.uniform(-1, 1, (50, 3)))
    try:
        out, X, _ = apply_placement(cloud, placement)
    except FlexdrakeError:
        return
    assert np.isfinite(out.points).all() and np.isfinite(X).all()
    assert np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-5)
