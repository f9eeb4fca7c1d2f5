"""Scan I/O, virtual scanner and merge timings (medians), flexdrake beside the raw library.

.venv/bin/python benchmarks/scans.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[2] / "shared" / "scans"


def median_s(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def peer_reader(path: Path):
    """The plain library call a user would make without flexdrake."""
    ext = path.suffix.lower()
    if ext == ".e57":
        import pye57

        def read_e57():
            return pye57.E57(str(path)).read_scan(0, intensity=True, colors=True, row_column=True)

        return read_e57, "pye57.read_scan"
    if ext in (".las", ".laz"):
        import laspy

        return lambda: laspy.read(str(path)).xyz, "laspy.read"
    if ext == ".xyz":
        return lambda: np.loadtxt(path), "numpy.loadtxt"
    import open3d as o3d

    return lambda: o3d.io.read_point_cloud(str(path)), "open3d.io.read_point_cloud"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    from flexdrake import scans
    from flexdrake.scans import virtual

    print("## read (median of", args.repeat, "runs)")
    print(f"| {'file':22} | {'points':>8} | {'flexdrake s':>11} | {'peer s':>8} | peer")
    print(f"|{'-' * 24}|{'-' * 10}|{'-' * 13}|{'-' * 10}|-----")
    for path in sorted(SHARED.glob("*.*")):
        if path.suffix.lower() not in scans.readers.READERS:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            n = len(scans.read(path))
            ours = median_s(lambda p=path: scans.read(p), args.repeat)
        fn, name = peer_reader(path)
        peer = median_s(fn, args.repeat)
        print(f"| {path.name:22} | {n:8d} | {ours:11.3f} | {peer:8.3f} | {name}")

    print("\n## write + read back, 200k-point virtual scan")
    clouds = virtual.generate_test_field(200_000, seed=0)
    merged = scans.concatenate(clouds)
    with tempfile.TemporaryDirectory() as tmp:
        print(f"| {'format':6} | {'write s':>8} | {'read s':>8} | {'MB':>6}")
        for ext in (".ply", ".pcd", ".xyz", ".e57"):
            p = Path(tmp) / f"c{ext}"
            w = median_s(lambda p=p: scans.write_scans(p, clouds), max(1, args.repeat // 2))
            r = median_s(lambda p=p: scans.read(p), max(1, args.repeat // 2))
            print(f"| {ext:6} | {w:8.3f} | {r:8.3f} | {p.stat().st_size / 1e6:6.2f}")
    del merged

    print("\n## virtual scanner (test field, 3 stations), flexdrake vs bare open3d cast_rays")
    print(f"| {'points':>9} | {'scan s':>7} | {'rays cast':>10} | {'bare cast s':>11}")
    import open3d as o3d

    from flexdrake.scans.scene import test_field_scene

    mesh = test_field_scene().combined()
    rcs = o3d.t.geometry.RaycastingScene()
    rcs.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                      o3d.core.Tensor(mesh.faces.astype(np.uint32)))  # fmt: skip
    for n in (100_000, 1_000_000):
        t = median_s(lambda n=n: virtual.generate_test_field(n, seed=0), 3)
        c = virtual.generate_test_field(n, seed=0)
        rays = 3 * c[0].grid_shape[0] * c[0].grid_shape[1]
        d = np.random.default_rng(0).normal(size=(rays, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        r = o3d.core.Tensor(np.hstack([np.zeros_like(d), d]).astype(np.float32))
        bare = median_s(lambda r=r: rcs.cast_rays(r), 3)
        print(f"| {n:9d} | {t:7.3f} | {rays:10d} | {bare:11.3f}")

    print("\n## merge room_scan1 + room_scan2 (voxel 0.05 m)")
    a, b = scans.read(SHARED / "room_scan1.pcd"), scans.read(SHARED / "room_scan2.pcd")
    c, s = np.cos(0.6931), np.sin(0.6931)
    guess = np.array([[c, -s, 0, 1.79387], [s, c, 0, 0.720047], [0, 0, 1, 0], [0, 0, 0, 1]])
    print(f"| {'start':22} | {'s':>6} | {'fitness':>15} | {'rmse m':>15}")
    for label, kw in (
        ("identity", {}),
        ("PCL tutorial guess", {"initial": [np.eye(4), guess]}),
        ("fpfh+ransac, no guess", {"coarse": "fpfh"}),
    ):
        t0 = time.perf_counter()
        r = scans.merge([a, b], icp=True, voxel_m=0.05, **kw)
        dt = time.perf_counter() - t0
        print(f"| {label:22} | {dt:6.2f} | {r.fitness_before[1]:.3f} -> {r.fitness_after[1]:.3f}"
              f" | {r.rmse_before[1]:.4f} -> {r.rmse_after[1]:.4f}")  # fmt: skip


if __name__ == "__main__":
    main()
