"""Benchmark of the environment mesher against Open3D's own meshers, on the same input.

Prints one table row per (cloud, method): per-stage wall-clock timings (medians over --runs
runs for clouds up to 2e5 points, one run above), total, faces before/after the planar merge,
faces and vertices out, and the deviation of the input points from the mesh. "cpu s" is the
process CPU time (all threads): it does not depend on what else runs on the machine. Then a
scaling block: the paper mesher at Ks = 50, 100 and 1000 on 1e5 points (the reference
implementation grew from 4 min at Ks=100 to 18 min at Ks=1000 on its data; this one should
grow about linearly).

Clouds: the virtual test field (flexdrake.scans.virtual.generate_test_field) at 1e5 and 1e6
points, and the real pump_room.e57 at its native size (../shared/scans).

    .venv/bin/python benchmarks/mesh.py            # full (several minutes on 2 cores)
    .venv/bin/python benchmarks/mesh.py --quick    # 1e5 field and the pump room only
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "scans"
STAGES = ("clean", "subsample", "neighbours", "mesh", "merge", "simplify", "deviation")


def run(cloud, method, runs, **cfg):
    from flexdrake.environment import MeshConfig, mesh_cloud

    results, cpu = [], []
    for _ in range(runs):
        c0 = time.process_time()
        results.append(mesh_cloud(cloud, method=method, config=MeshConfig(**cfg)))
        cpu.append(time.process_time() - c0)
    best = results[-1]
    row = dict(best.stats)
    row["timings_s"] = {
        k: statistics.median(r.stats["timings_s"].get(k, 0.0) for r in results) for k in STAGES
    }
    row["total_s"] = statistics.median(r.stats["total_s"] for r in results)
    row["status"] = best.status
    row["cpu_s"] = statistics.median(cpu)
    return row


def fmt_row(name, method, row):
    t = row["timings_s"]
    dev = row.get("deviation_mean_m", float("nan")) * 1000
    p99 = row.get("deviation_p99_m", float("nan")) * 1000
    return (
        f"| {name} | {method} | {row['n_points_used']:,} | "
        + " | ".join(f"{t[k]:.2f}" for k in STAGES)
        + f" | **{row['total_s']:.2f}** | {row['cpu_s']:.1f} | {row['faces_before_merge']:,} | "
        f"{row['faces_after_merge']:,} | {row['faces']:,} | {row['vertices']:,} | "
        f"{dev:.2f} | {p99:.1f} |"
    )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1e5 field and pump room only")
    ap.add_argument("--runs", type=int, default=3, help="runs per small cloud (median)")
    args = ap.parse_args(argv)

    from flexdrake import scans
    from flexdrake.scans import virtual

    runs = 1 if args.quick else args.runs
    clouds = [("field 1e5", virtual.generate_test_field(100_000, seed=0))]
    if not args.quick:
        clouds.append(("field 1e6", virtual.generate_test_field(1_000_000, seed=0)))
    pump = SHARED / "pump_room.e57"
    if pump.is_file():
        clouds.append(("pump_room.e57", scans.read(pump)))
    else:
        print(f"(pump_room.e57 not found at {pump}: skipped)")

    print(f"cores: {os.cpu_count()}; runs per cloud <= 2e5 points: {runs} (median)\n")
    head = (
        "| cloud | method | points used | "
        + " | ".join(STAGES)
        + " | total s | cpu s | faces before merge"
        " | after merge | faces out | vertices out | dev mean mm | dev p99 mm |"
    )
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for name, cloud in clouds:
        n = sum(len(c) for c in cloud) if isinstance(cloud, list) else len(cloud)
        r = runs if n <= 200_000 else 1
        print(fmt_row(name, "paper", run(cloud, "paper", r)), flush=True)
        print(fmt_row(name, "poisson d9", run(cloud, "poisson", 1, merge=False)), flush=True)
        if n <= 200_000 and not args.quick:
            print(fmt_row(name, "bpa", run(cloud, "bpa", 1, merge=False)), flush=True)

    print("\nScaling in Ks (paper, field 1e5, one run each):\n")
    print("| Ks | neighbours s | mesh s | merge s | total s | faces out |")
    print("|---|---|---|---|---|---|")
    field = clouds[0][1]
    for ks in (50, 100) if args.quick else (50, 100, 1000):
        t0 = time.perf_counter()
        row = run(field, "paper", 1, ks=ks)
        t = row["timings_s"]
        print(
            f"| {ks} | {t['neighbours']:.2f} | {t['mesh']:.2f} | {t['merge']:.2f} | "
            f"{time.perf_counter() - t0:.2f} | {row['faces']:,} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
