"""Scan writers, picked by extension: .ply/.pcd (open3d), .xyz (text), .e57 (pye57).
Writes are atomic: a temporary file in the same folder, then ``os.replace``."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from flexdrake.errors import ScanError
from flexdrake.scans.cloud import PointCloud


def _write_open3d(path: Path, clouds: list[PointCloud]) -> None:
    import open3d as o3d

    cloud = _single(path, clouds)
    pcd = o3d.t.geometry.PointCloud(o3d.core.Tensor(cloud.points))
    if cloud.normals is not None:
        pcd.point.normals = o3d.core.Tensor(cloud.normals)
    if cloud.colors is not None:
        pcd.point.colors = o3d.core.Tensor(np.clip(cloud.colors, 0, 1).astype(np.float32))
    if cloud.intensity is not None:
        pcd.point.intensity = o3d.core.Tensor(cloud.intensity.astype(np.float32).reshape(-1, 1))
    if not o3d.t.io.write_point_cloud(str(path), pcd, write_ascii=False, compressed=False):
        raise ScanError(f"{path}: open3d failed to write the point cloud")


def _write_xyz(path: Path, clouds: list[PointCloud]) -> None:
    cloud = _single(path, clouds)
    names, cols, fmt = ["x", "y", "z"], [cloud.points], ["%.9g"] * 3
    if cloud.intensity is not None:
        names.append("intensity")
        cols.append(cloud.intensity[:, None])
        fmt.append("%.7g")
    if cloud.colors is not None:
        names += ["r", "g", "b"]
        cols.append(np.clip(np.rint(cloud.colors * 255), 0, 255))
        fmt += ["%d"] * 3
    if cloud.normals is not None:
        names += ["nx", "ny", "nz"]
        cols.append(cloud.normals)
        fmt += ["%.7g"] * 3
    np.savetxt(path, np.hstack(cols), fmt=fmt, header=" ".join(names), comments="# ")


def _write_e57(path: Path, clouds: list[PointCloud]) -> None:
    from flexdrake.scans.e57 import write_e57

    write_e57(path, clouds)


def _single(path: Path, clouds: list[PointCloud]) -> PointCloud:
    if len(clouds) == 1:
        return clouds[0]
    from flexdrake.scans.cloud import concatenate

    return concatenate(clouds, source=path.name)


#: extension -> writer(path, clouds). E57 keeps each cloud as a scan; others merge them.
WRITERS: dict[str, Callable[[Path, list[PointCloud]], None]] = {
    ".ply": _write_open3d,
    ".pcd": _write_open3d,
    ".xyz": _write_xyz,
    ".e57": _write_e57,
}


def write_scans(path: str | os.PathLike, clouds: list[PointCloud]) -> Path:
    """Write several scans to ``path``: E57 keeps one scan per cloud with its scanner pose;
    other formats store the merged cloud. Atomic: no half-written file on failure."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in WRITERS:
        raise ScanError(
            f"{path}: cannot write format {ext or '(no extension)'!r} "
            f"(expected one of {', '.join(sorted(WRITERS))})"
        )
    clouds = list(clouds)
    if not clouds or any(len(c) == 0 for c in clouds):
        raise ScanError(f"{path}: refusing to write an empty point cloud")
    for c in clouds:
        if not np.isfinite(c.points).all():
            raise ScanError(f"{path}: cloud {c.source!r} has NaN/inf points; drop them first")
    from flexdrake.config import atomic_output

    # open3d and pye57 choose the format by extension, so the temporary name keeps it; any
    # error names the output, never the temporary file.
    with atomic_output(path, suffix=ext) as tmp:
        try:
            WRITERS[ext](tmp, clouds)
        except Exception as exc:
            message = str(exc).replace(str(tmp), str(path))
            if isinstance(exc, ScanError) and message.startswith(str(path)):
                raise ScanError(message) from None
            raise ScanError(f"{path}: write failed ({type(exc).__name__}: {message})") from None
        if tmp.stat().st_size == 0:
            raise ScanError(f"{path}: the writer produced no output")
    return path


def write(path: str | os.PathLike, cloud: PointCloud) -> Path:
    """Write one cloud to ``path`` (.ply, .pcd, .xyz or .e57; E57 stores the scanner pose),
    atomically. Returns the path."""
    return write_scans(path, [cloud])
