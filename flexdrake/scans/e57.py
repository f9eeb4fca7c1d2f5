"""E57 (ASTM E2807) reading and writing through pye57: every scan, its pose, intensity,
colour and row/column grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flexdrake.errors import ScanError
from flexdrake.scans.cloud import PointCloud
from flexdrake.scans.native import captured, first_line


def _quaternion_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    q = np.array([w, x, y, z], dtype=float)
    norm = np.linalg.norm(q)
    if not norm > 0:
        return np.eye(3)
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _pose(node) -> np.ndarray:
    """X_WS (4, 4) of a data3D scan node (identity where the pose is absent)."""
    X = np.eye(4)
    if not node.isDefined("pose"):
        return X
    pose = node["pose"]
    if pose.isDefined("rotation"):
        r = pose["rotation"]
        X[:3, :3] = _quaternion_matrix(*(float(r[k].value()) for k in ("w", "x", "y", "z")))
    if pose.isDefined("translation"):
        t = pose["translation"]
        X[:3, 3] = [float(t[k].value()) for k in ("x", "y", "z")]
    return X


def _limit(node, group: str, key: str, default: float) -> float:
    try:
        return float(node[group][key].value())
    except Exception:
        return default


def read_e57(path: Path) -> list[PointCloud]:
    """Every scan of an E57 file, each in world (its pose applied), in file units.
    libE57's own output is kept off the terminal; its errors become one line."""
    import pye57

    with captured():
        try:
            e57 = pye57.E57(str(path))
        except Exception as exc:
            raise ScanError(f"{path}: not a readable E57 file ({first_line(exc)})") from None
        clouds = []
        try:
            try:
                count = int(e57.scan_count)
            except Exception as exc:
                raise ScanError(f"{path}: not a readable E57 file ({first_line(exc)})") from None
            for i in range(count):
                clouds.append(_read_scan(e57, i, path))
        finally:
            _close(e57)
    return clouds


def _close(e57) -> None:
    """Close a pye57 file; a broken one may fail to close (the error raised before says
    why): then make sure its ``__del__`` does not try again and print a traceback."""
    try:
        e57.close()
    except Exception:
        pass
    finally:
        e57.__dict__.pop("image_file", None)


def _read_scan(e57, index: int, path: Path) -> PointCloud:
    try:
        header = e57.get_header(index)
        node = header.node
        name = str(node["name"].value()) if node.isDefined("name") else f"scan {index}"
        raw = e57.read_scan_raw(index, ignore_unsupported_fields=True)
    except Exception as exc:
        raise ScanError(f"{path}: scan {index} cannot be read ({first_line(exc)})") from None
    where = f"{path.name}[{index}:{name}]"
    if all(k in raw for k in ("cartesianX", "cartesianY", "cartesianZ")):
        xyz = np.column_stack([raw["cartesianX"], raw["cartesianY"], raw["cartesianZ"]])
        invalid = raw.get("cartesianInvalidState")
        direction = xyz  # state 1: "direction only" (the vector's length means nothing)
    elif all(k in raw for k in ("sphericalRange", "sphericalAzimuth", "sphericalElevation")):
        r, az, el = raw["sphericalRange"], raw["sphericalAzimuth"], raw["sphericalElevation"]
        direction = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        xyz = r[:, None] * direction
        invalid = raw.get("sphericalInvalidState")  # state 1: range invalid, angles valid
    else:
        raise ScanError(f"{where}: no cartesian or spherical coordinates in {sorted(raw)}")
    keep = np.ones(len(xyz), bool) if invalid is None else invalid == 0
    misses = miss_grid = None
    if invalid is not None:
        # no-return cells: a direction without a range (state 1); state 2 cells say nothing
        norm = np.linalg.norm(direction, axis=1)
        m = (invalid == 1) & np.isfinite(direction).all(axis=1) & (norm > 1e-9)
        misses = direction[m] / norm[m, None]
        if "rowIndex" in raw and "columnIndex" in raw:
            miss_grid = np.column_stack([raw["rowIndex"][m], raw["columnIndex"][m]])
    colors = None
    if all(k in raw for k in ("colorRed", "colorGreen", "colorBlue")):
        maxima = [
            _limit(node, "colorLimits", f"color{c}Maximum", 255.0) for c in ("Red", "Green", "Blue")
        ]
        colors = np.column_stack(
            [
                raw[f"color{c}"] / max(m, 1.0)
                for c, m in zip(("Red", "Green", "Blue"), maxima, strict=True)
            ]
        )
    intensity = raw.get("intensity")
    grid_index = grid_shape = None
    if "rowIndex" in raw and "columnIndex" in raw:
        grid_index = np.column_stack([raw["rowIndex"], raw["columnIndex"]]).astype(np.int64)
        rows = _limit(node, "indexBounds", "rowMaximum", -1) + 1
        cols = _limit(node, "indexBounds", "columnMaximum", -1) + 1
        if len(grid_index):
            rows = max(rows, grid_index[:, 0].max() + 1)
            cols = max(cols, grid_index[:, 1].max() + 1)
        grid_shape = (int(rows), int(cols))
    X_WS = _pose(node)
    if misses is not None and not keep.all():
        # the point fields below are per point: keep the valid records only
        xyz = xyz[keep]
        colors = None if colors is None else colors[keep]
        intensity = None if intensity is None else np.asarray(intensity)[keep]
        grid_index = None if grid_index is None else grid_index[keep]
        keep = np.ones(len(xyz), bool)
    cloud = PointCloud(
        points=xyz,
        colors=colors,
        intensity=intensity,
        grid_shape=grid_shape,
        grid_index=grid_index,
        scanner_position_W=np.zeros(3),
        source=where,
        miss_directions=misses,
        miss_grid_index=miss_grid,
    )
    if not keep.all():
        cloud = cloud.select(keep)
    return cloud if np.array_equal(X_WS, np.eye(4)) else cloud.transformed(X_WS)


def write_e57(path: str | Path, clouds: list[PointCloud]) -> None:
    """Write ``clouds`` (world coordinates) as the scans of one E57 file (not atomic; see
    :func:`flexdrake.scans.write`). Each scan's pose is a translation to its
    ``scanner_position_W`` (identity rotation); points are stored relative to it. No-return
    rays (``miss_directions``) follow the points as invalid cells with
    ``cartesianInvalidState`` = 1 ("direction only": the unit direction in the scanner
    frame), with their grid cells; E57 keeps no scanner range, so ``max_range_m`` is not
    stored (reading gives None; the occupancy map's ``miss_range_m`` bounds them)."""
    import pye57

    with captured():
        try:
            _write_e57(pye57, path, clouds)
        except ScanError:
            raise
        except Exception as exc:
            raise ScanError(f"{path}: cannot write E57 ({first_line(exc)})") from None


def _write_e57(pye57, path, clouds) -> None:
    e57 = pye57.E57(str(path), mode="w")
    try:
        _write_scans(e57, path, clouds)
        e57.close()  # finishes the file: its errors count
    except BaseException:
        _close(e57)
        raise
    e57.__dict__.pop("image_file", None)


def _write_scans(e57, path, clouds) -> None:
    for i, cloud in enumerate(clouds):
        origin = np.zeros(3) if cloud.scanner_position_W is None else cloud.scanner_position_W
        local = cloud.points - origin
        # no-return rays need their station, and their grid cells when the points have them
        misses = cloud.miss_directions if cloud.scanner_position_W is not None else None
        if misses is not None and (cloud.grid_index is None) != (cloud.miss_grid_index is None):
            misses = None
        m = 0 if misses is None else len(misses)
        n = len(local)

        def padded(a, m=m):
            return a if m == 0 else np.concatenate([a, np.zeros((m, *a.shape[1:]), a.dtype)])

        xyz = local if m == 0 else np.concatenate([local, misses])
        data = {
            "cartesianX": xyz[:, 0],
            "cartesianY": xyz[:, 1],
            "cartesianZ": xyz[:, 2],
        }
        if m:
            state = np.zeros(n + m, np.int8)
            state[n:] = 1
            data["cartesianInvalidState"] = state
        if cloud.intensity is not None:
            data["intensity"] = padded(cloud.intensity.astype(np.float32))
        if cloud.colors is not None:
            c8 = np.clip(np.rint(cloud.colors * 255.0), 0, 255).astype(np.uint8)
            data["colorRed"], data["colorGreen"], data["colorBlue"] = padded(c8).T
        if cloud.grid_index is not None:
            grid = (
                cloud.grid_index
                if m == 0
                else np.concatenate([cloud.grid_index, cloud.miss_grid_index])
            )
            if grid.max(initial=0) > 65535 or grid.min(initial=0) < 0:
                raise ScanError(f"{path}: grid index outside 0..65535 cannot be stored in E57")
            data["rowIndex"] = grid[:, 0].astype(np.uint16)
            data["columnIndex"] = grid[:, 1].astype(np.uint16)
        name = Path(cloud.source).name if cloud.source else f"scan {i}"
        e57.write_scan_raw(
            data,
            name=name or f"scan {i}",
            rotation=np.array([1.0, 0.0, 0.0, 0.0]),
            translation=np.asarray(origin, dtype=float),
        )
