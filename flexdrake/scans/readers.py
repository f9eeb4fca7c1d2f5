"""Scan readers, picked by file extension: E57 (pye57), LAS/LAZ (laspy), PLY/PCD (open3d),
XYZ/PTS/TXT (numpy), and meshes (trimesh).

Every reader returns clouds in world coordinates in the file's unit; :func:`read_scans`
then drops NaN/inf points, converts to metres, rejects empty clouds and checks the extent.
"""

from __future__ import annotations

import os
import re
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexdrake.errors import ScanError
from flexdrake.scans.cloud import PointCloud, concatenate
from flexdrake.scans.native import captured, first_line
from flexdrake.scans.units import check_extent, unit_scale


class DroppedPointsWarning(UserWarning):
    """Points with NaN/inf coordinates were dropped on read."""


def _check_file(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise ScanError(f"{path}: file not found")
    if not path.is_file():
        raise ScanError(f"{path}: not a file")
    if path.stat().st_size == 0:
        raise ScanError(f"{path}: file is empty (0 bytes)")
    return path


def _normalise_colors(c: np.ndarray) -> np.ndarray:
    """Colours as float in [0, 1] from uint8, uint16 or float storage."""
    if c.dtype == np.uint8:
        return c / 255.0
    if c.dtype == np.uint16:
        return c / (255.0 if c.max(initial=0) <= 255 else 65535.0)
    c = c.astype(np.float64)
    return c / 255.0 if c.max(initial=0.0) > 1.0 else c


# --- PLY / PCD (open3d) -----------------------------------------------------------------

_PLY_SIZES = {
    "char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2,
    "uint16": 2, "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip


def ply_header(path: Path) -> dict:
    """Parse a PLY header: ``{"format", "elements": [(name, count, [props])], "size"}``
    where ``size`` is the header length in bytes."""
    with open(path, "rb") as f:
        if f.readline(64).strip() != b"ply":
            raise ScanError(f"{path}: not a PLY file (no 'ply' magic line)")
        fmt, elements = None, []
        for _ in range(100_000):
            line = f.readline(4096)
            if not line:
                raise ScanError(f"{path}: truncated PLY header (no end_header)")
            words = line.decode("ascii", "replace").split()
            if not words:
                continue
            try:
                if words[0] == "format":
                    fmt = words[1]
                elif words[0] == "element":
                    count = int(words[2])
                    if count < 0:
                        raise ValueError(f"negative count {count}")
                    elements.append((words[1], count, []))
                elif words[0] == "property" and elements:
                    if len(words) < 3 or (words[1] == "list" and len(words) < 5):
                        raise ValueError(f"incomplete property line {line.strip()!r}")
                    elements[-1][2].append(words[1:])
                elif words[0] == "end_header":
                    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
                        raise ValueError(f"unknown format {fmt!r}")
                    return {"format": fmt, "elements": elements, "size": f.tell()}
            except (IndexError, ValueError) as exc:
                raise ScanError(f"{path}: bad PLY header ({exc})") from None
    raise ScanError(f"{path}: bad PLY header (no end_header in 100000 lines)")


_PLY_COLOR = {
    ("red", "green", "blue"),
    ("r", "g", "b"),
    ("diffuse_red", "diffuse_green", "diffuse_blue"),
}
_PLY_INTENSITY = ("intensity", "scalar_intensity", "scalar_Intensity", "reflectance")


def _read_ply_ascii(path: Path, header: dict) -> list[PointCloud]:
    """An ASCII PLY's vertices, parsed here (Python's float reads nan and inf; open3d's RPly
    fails on them and returns garbage)."""
    skip, vertex = 0, None
    for name, count, props in header["elements"]:
        if name == "vertex":
            vertex = (count, props)
            break
        skip += count
    if vertex is None or vertex[0] == 0:
        raise ScanError(f"{path}: the file holds no points (no vertex element)")
    count, props = vertex
    if any(p[0] == "list" for p in props):
        raise ScanError(f"{path}: ASCII PLY vertices with list properties are not supported")
    names = [p[1] for p in props]
    col = {n: i for i, n in enumerate(names)}
    if not all(k in col for k in ("x", "y", "z")):
        raise ScanError(f"{path}: PLY vertex has no x y z properties (it has {names})")
    with open(path, "rb") as f:
        f.seek(header["size"])
        lines = [line for line in f.read().decode("ascii", "replace").splitlines() if line.strip()]
    rows = lines[skip : skip + count]
    if len(rows) < count:
        raise ScanError(f"{path}: truncated PLY: {len(rows)} vertex lines, header promises {count}")
    data = np.empty((count, len(names)), dtype=np.float64)
    for i, line in enumerate(rows):
        words = line.split()
        if len(words) != len(names):
            raise ScanError(
                f"{path}: vertex {i} (data line {skip + i + 1}) has {len(words)} values, "
                f"expected {len(names)} ({' '.join(names)})"
            )
        try:
            data[i] = [float(w) for w in words]
        except ValueError:
            raise ScanError(
                f"{path}: vertex {i} (data line {skip + i + 1}): {line.strip()[:60]!r} is not "
                "numbers"
            ) from None
    pts = data[:, [col["x"], col["y"], col["z"]]]
    normals = colors = intensity = None
    if all(k in col for k in ("nx", "ny", "nz")):
        normals = data[:, [col["nx"], col["ny"], col["nz"]]]
    for triple in _PLY_COLOR:
        if all(k in col for k in triple):
            types = {props[col[k]][0] for k in triple}
            rgb = data[:, [col[k] for k in triple]]
            if types & {"ushort", "uint16"}:
                rgb = rgb / 65535.0
            elif types & {"uchar", "uint8", "char", "int8"} or np.nanmax(rgb, initial=0) > 1:
                rgb = rgb / 255.0
            colors = np.clip(np.nan_to_num(rgb), 0.0, 1.0)
            break
    for key in _PLY_INTENSITY:
        if key in col:
            intensity = data[:, col[key]]
            break
    return [
        PointCloud(
            points=pts, normals=normals, colors=colors, intensity=intensity, source=path.name
        )
    ]


def _check_ply_complete(path: Path, header: dict) -> None:
    """Raise if the file is shorter than its header says (open3d reads truncated PLY files
    without an error, filling the rest with garbage)."""
    data = path.stat().st_size - header["size"]
    if header["format"] == "ascii":
        with open(path, "rb") as f:
            f.seek(header["size"])
            lines = sum(1 for line in f if line.strip())
        need = sum(count for _, count, _ in header["elements"])
        if lines < need:
            raise ScanError(f"{path}: truncated PLY: {lines} data lines, header promises {need}")
        return
    need = 0
    for name, count, props in header["elements"]:
        if any(p[0] == "list" for p in props):
            need += count  # at least one byte per row; exact size depends on the lists
            continue
        try:
            need += count * sum(_PLY_SIZES[p[0]] for p in props)
        except KeyError as exc:
            raise ScanError(f"{path}: PLY element {name!r} has unknown type {exc}") from None
    if data < need:
        raise ScanError(
            f"{path}: truncated PLY: {data} data bytes, header promises at least {need}"
        )


def _plain_text(line: str) -> str:
    """A native message without terminal colour codes."""
    return re.sub(r"\x1b\[[0-9;]*m", "", line).strip()


def _pcd_header(path: Path) -> dict:
    head = {}
    with open(path, "rb") as f:
        for _ in range(64):
            line = f.readline(4096).decode("ascii", "replace").strip()
            if not line or line.startswith("#"):
                continue
            key, _, value = line.partition(" ")
            head[key.upper()] = value.split()
            if key.upper() == "DATA":
                break
    if "DATA" not in head:
        raise ScanError(f"{path}: not a PCD file (no DATA line in the header)")
    return head


def _read_open3d(path: Path) -> list[PointCloud]:
    import open3d as o3d

    ext = path.suffix.lower()
    expected = grid_shape = scanner = None
    if ext == ".ply":
        header = ply_header(path)
        _check_ply_complete(path, header)
        expected = next((c for n, c, _ in header["elements"] if n == "vertex"), 0)
    else:
        head = _pcd_header(path)
        try:
            expected = int(head.get("POINTS", head.get("WIDTH", ["0"]))[0])
            w, h = int(head.get("WIDTH", ["0"])[0]), int(head.get("HEIGHT", ["1"])[0])
            if h > 1:
                grid_shape = (h, w)
            vp = [float(v) for v in head.get("VIEWPOINT", [])]
            if len(vp) == 7:
                scanner = np.array(vp[:3])
        except ValueError as exc:
            raise ScanError(f"{path}: bad PCD header ({exc})") from exc
    if ext == ".ply" and header["format"] == "ascii":
        return _read_ply_ascii(path, header)
    with captured() as native:
        try:
            pcd = o3d.t.io.read_point_cloud(str(path), remove_nan_points=False)
        except Exception as exc:
            raise ScanError(f"{path}: open3d cannot read it ({first_line(exc)})") from None
    failure = [
        line.strip()
        for line in native.text.splitlines()
        if "fail" in line.lower() or "error" in line.lower()
    ]
    if failure:
        raise ScanError(f"{path}: unreadable or corrupt ({_plain_text(failure[0])})")
    try:
        attrs = {name: value.numpy() for name, value in pcd.point.items()}
    except (UnicodeDecodeError, RuntimeError, ValueError) as exc:
        raise ScanError(f"{path}: corrupt field names or data ({type(exc).__name__})") from None
    if "positions" not in attrs:
        if expected == 0:
            raise ScanError(f"{path}: the file holds no points")
        raise ScanError(f"{path}: unreadable or truncated (open3d read no points of {expected})")
    pts = attrs["positions"].astype(np.float64)
    if expected is not None and len(pts) != expected:
        raise ScanError(f"{path}: truncated: read {len(pts)} points, header promises {expected}")
    colors = _normalise_colors(attrs["colors"]) if "colors" in attrs else None
    normals = attrs["normals"] if "normals" in attrs else None
    intensity = attrs["intensity"].reshape(-1) if "intensity" in attrs else None
    grid_index = None
    if grid_shape is not None and grid_shape[0] * grid_shape[1] == len(pts):
        rows, cols = np.divmod(np.arange(len(pts)), grid_shape[1])
        grid_index = np.column_stack([rows, cols])
    else:
        grid_shape = None
    return [
        PointCloud(
            points=pts,
            normals=normals,
            colors=colors,
            intensity=intensity,
            scanner_position_W=scanner,
            grid_shape=grid_shape,
            grid_index=grid_index,
            source=path.name,
        )
    ]


# --- text: XYZ / PTS / TXT (numpy) ---------------------------------------------------------

_COLUMN_ALIASES = {
    "red": "r", "green": "g", "blue": "b", "i": "intensity", "reflectance": "intensity",
}  # fmt: skip


def _read_text(path: Path) -> list[PointCloud]:
    """``x y z [...]`` per line. A PTS file starts with a point-count line. A first comment
    line naming columns (``# x y z intensity r g b``) is used; otherwise 4 columns are
    x y z intensity, 6 are x y z r g b (or normals if unit length), 7 are PTS-style
    x y z intensity r g b."""
    with open(path, encoding="utf-8", errors="replace") as f:
        first = f.readline()
    names = None
    skip = 0
    count = None
    if first.lstrip().startswith("#"):
        words = re.split(r"[\s,]+", first.lstrip("# \t").strip().lower())
        if words[:3] == ["x", "y", "z"]:
            names = [_COLUMN_ALIASES.get(w, w) for w in words]
    elif len(first.split()) == 1:
        try:
            count = int(first.strip())
            skip = 1
        except ValueError:
            raise ScanError(f"{path}: first line {first.strip()!r} is not a point count") from None
    delimiter = "," if "," in _first_data_line(path, skip) else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on empty input; we raise below
            data = np.loadtxt(
                path, comments="#", skiprows=skip, ndmin=2, dtype=np.float64, delimiter=delimiter
            )
    except ValueError as exc:
        raise ScanError(f"{path}: malformed or truncated text point file ({exc})") from exc
    if data.size == 0:
        raise ScanError(f"{path}: the file holds no points")
    if count is not None and len(data) != count:
        raise ScanError(f"{path}: truncated: {len(data)} point lines, the header says {count}")
    ncol = data.shape[1]
    if ncol < 3:
        raise ScanError(f"{path}: {ncol} columns per line, expected at least x y z")
    if names is None or len(names) != ncol:
        names = _guess_columns(data)
    col = {n: i for i, n in enumerate(names)}
    pts = data[:, :3]
    intensity = data[:, col["intensity"]] if "intensity" in col else None
    colors = normals = None
    if all(k in col for k in ("r", "g", "b")):
        rgb = data[:, [col["r"], col["g"], col["b"]]]
        colors = rgb / 255.0 if rgb.max(initial=0.0) > 1.0 else rgb
    if all(k in col for k in ("nx", "ny", "nz")):
        normals = data[:, [col["nx"], col["ny"], col["nz"]]]
    return [
        PointCloud(
            points=pts, normals=normals, colors=colors, intensity=intensity, source=path.name
        )
    ]


def _first_data_line(path: Path, skip: int) -> str:
    with open(path, encoding="utf-8", errors="replace") as f:
        for i, line in enumerate(f):
            if i >= skip and line.strip() and not line.lstrip().startswith("#"):
                return line
    return ""


def _guess_columns(data: np.ndarray) -> list[str]:
    ncol = data.shape[1]
    extra = [f"c{i}" for i in range(ncol)]
    if ncol == 4:
        return ["x", "y", "z", "intensity"]
    if ncol == 6:
        six = data[:, 3:6]
        finite = six[np.isfinite(six).all(axis=1)]
        unit = len(finite) and np.allclose(np.linalg.norm(finite, axis=1), 1.0, atol=1e-3)
        integers = len(finite) and np.all(finite == np.round(finite)) and finite.max() > 1
        if unit and not integers:
            return ["x", "y", "z", "nx", "ny", "nz"]
        return ["x", "y", "z", "r", "g", "b"]
    if ncol >= 7:
        return ["x", "y", "z", "intensity", "r", "g", "b", *extra[7:]]
    return ["x", "y", "z", *extra[3:]]


# --- LAS / LAZ (laspy) ---------------------------------------------------------------------


def _read_las(path: Path) -> list[PointCloud]:
    import laspy

    try:
        las = laspy.read(str(path))
    except Exception as exc:
        raise ScanError(
            f"{path}: not a readable LAS/LAZ file ({type(exc).__name__}: {exc})"
        ) from exc
    n_header = int(las.header.point_count)
    if len(las.points) != n_header:
        raise ScanError(f"{path}: truncated: read {len(las.points)} points, header says {n_header}")
    # scaled coordinates: X * scale + offset (laspy applies the header's scale and offset)
    pts = np.column_stack(
        [np.asarray(las.x, float), np.asarray(las.y, float), np.asarray(las.z, float)]
    )
    dims = set(las.point_format.dimension_names)
    intensity = np.asarray(las.intensity, float) / 65535.0 if "intensity" in dims else None
    colors = None
    if {"red", "green", "blue"} <= dims:
        colors = _normalise_colors(
            np.column_stack([las.red, las.green, las.blue]).astype(np.uint16)
        )
    return [PointCloud(points=pts, colors=colors, intensity=intensity, source=path.name)]


def _read_e57(path: Path) -> list[PointCloud]:
    from flexdrake.scans.e57 import read_e57

    return read_e57(path)


#: extension -> reader(path) -> list of clouds in world, file units. Add formats here.
READERS: dict[str, Callable[[Path], list[PointCloud]]] = {
    ".e57": _read_e57,
    ".las": _read_las,
    ".laz": _read_las,
    ".ply": _read_open3d,
    ".pcd": _read_open3d,
    ".xyz": _read_text,
    ".pts": _read_text,
    ".txt": _read_text,
}


def read_scans(path: str | os.PathLike, unit: str = "m") -> list[PointCloud]:
    """Read every scan of a file, each in world coordinates (its pose applied), in metres.

    Parameters
    ----------
    path : scan file (.e57, .las, .laz, .ply, .pcd, .xyz, .pts, .txt)
    unit : length unit of the file: m, mm, cm, ft or in

    Returns
    -------
    list of PointCloud, one per scan, NaN/inf points dropped (``cloud.dropped`` counts them).

    Raises ScanError for a missing, unknown, empty, all-NaN, truncated or corrupt file.
    """
    scale = unit_scale(unit)
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in READERS:
        hint = (
            "; it is a mesh format: use flexdrake.scans.read_mesh" if ext in MESH_EXTENSIONS else ""
        )
        raise ScanError(
            f"{path}: unknown scan format {ext or '(no extension)'!r} "
            f"(expected one of {', '.join(sorted(READERS))}){hint}"
        )
    path = _check_file(path)
    clouds = READERS[ext](path)
    if not clouds:
        raise ScanError(f"{path}: the file holds no scans")
    out = []
    for cloud in clouds:
        if len(cloud) == 0:
            raise ScanError(f"{path}: scan {cloud.source!r} holds no points")
        finite = np.isfinite(cloud.points).all(axis=1)
        n_bad = int(len(cloud) - finite.sum())
        if n_bad == len(cloud):
            raise ScanError(f"{path}: all {n_bad} points of {cloud.source!r} are NaN or inf")
        if n_bad:
            warnings.warn(
                f"{path}: dropped {n_bad} of {len(cloud)} points with NaN/inf coordinates "
                f"in {cloud.source!r}",
                DroppedPointsWarning,
                stacklevel=2,
            )
            cloud = cloud.select(finite)
        cloud = cloud.scaled(scale)
        cloud.dropped = n_bad
        out.append(cloud)
    check_extent(np.concatenate([c.points for c in out]), unit, str(path))
    return out


def read(path: str | os.PathLike, unit: str = "m") -> PointCloud:
    """Read a scan file as one cloud in metres: all its scans merged by their poses.

    See :func:`read_scans` for formats and errors."""
    clouds = read_scans(path, unit=unit)
    merged = concatenate(clouds, source=Path(path).name)
    merged.dropped = sum(c.dropped for c in clouds)
    return merged


MESH_EXTENSIONS = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")


def read_mesh(path: str | os.PathLike, unit: str = "m"):
    """Read a triangle mesh (OBJ, STL, PLY with faces, GLB/glTF, OFF) with trimesh, in metres.
    Multi-part files (GLB scenes) are concatenated into one mesh in world.

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh

    scale = unit_scale(unit)
    path = Path(path)
    if path.suffix.lower() not in MESH_EXTENSIONS:
        raise ScanError(
            f"{path}: unknown mesh format {path.suffix or '(no extension)'!r} "
            f"(expected one of {', '.join(MESH_EXTENSIONS)})"
        )
    path = _check_file(path)
    if path.suffix.lower() == ".ply":
        _check_ply_complete(path, ply_header(path))
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as exc:
        raise ScanError(f"{path}: not a readable mesh ({type(exc).__name__}: {exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ScanError(f"{path}: holds no triangles (a point cloud? use flexdrake.scans.read)")
    if not np.isfinite(mesh.vertices).all():
        raise ScanError(f"{path}: mesh has NaN/inf vertices")
    if scale != 1.0:
        mesh.apply_scale(scale)
    check_extent(mesh.vertices, unit, str(path))
    return mesh
