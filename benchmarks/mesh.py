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

Walls without holes (issue 8 section 5): on the test field, whose true surfaces are known,
a second table gives the measures of :mod:`flexdrake.environment.quality` for each mesher:
the visible surface within 10 mm of the mesh (coverage), the rays from inside the room
stopped by the mesh (all rays that hit the truth, and those whose true hit a station sees),
phantom hits (mesh > 10 mm before any true surface) and the rays through the doorway that
pass; and each mesher's time as a fraction of Poisson's (medians). Rows without the shadow
stage (``shadow_max_m = 0``), the fill stage (``fill_gap = 0``) or either show what each
closes, and what phantom hits each adds. Targets at 1e6 points:
coverage >= 99 %, stopped >= 99.5 %, time <= 0.5 x Poisson, faces within the preset. The
peer is Open3D's own normals (Ks = 50 nearest neighbours, turned to the scanner) + Poisson
depth 9 on the same subsampled points; Poisson on the paper mesher's normals is printed
too. The runs are interleaved (paper, peer, Poisson on our normals, again), so that load
from other jobs falls on each alike; read the CPU columns when the machine is shared.

    .venv/bin/python benchmarks/mesh.py            # full (several minutes on 2 cores)
    .venv/bin/python benchmarks/mesh.py --quick    # 1e5 field and the pump room only
    .venv/bin/python benchmarks/mesh.py --field-only --runs 3   # the 1e6 walls table only
    .venv/bin/python benchmarks/mesh.py --rooms 5  # generated plant rooms (issue 23 section 3)
    .venv/bin/python benchmarks/mesh.py --rooms 5 --room-seed 2000 --misses  # and what passes

Rooms (``--rooms N``): N plant rooms of :func:`flexdrake.scans.rooms.plant_room` (ceiling,
partition with a doorway, pipes, a tank, cabinets), seeds from ``--room-seed`` (1000: no
test uses seeds >= 1000), station layouts of 3, 4 and 2 stations in turn, scanned with
:func:`flexdrake.scans.virtual.scan` to ``--points`` points (default 10**6). Each room is
meshed from two inputs: the scans with the stations' poses (as from an E57) and the same
points without them (as from a PLY); the peer, Open3D normals + Poisson depth 9, meshes
both too. Per room and input: time, its ratio to the peer's, faces, the visible surface
within 10 mm (coverage), the scan points within 10 mm, the rays from inside stopped (all,
and those ending on surface a station sees), phantom hits and doorway rays passing
(:func:`flexdrake.environment.quality.room_report`); then the median and the worst room.
With ``--misses``, the seen rays that pass the paper mesh are grouped by the true part they
hit, with their median incidence on it and from the best station (``mesh_misses.py``).
Before the first room, each mesher meshes a small scan once, untimed (one-off imports and
compiled kernels loaded from numba's cache would fall on the first room alone).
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
    row["mesh"] = best.mesh
    row["timings_s"] = {
        k: statistics.median(r.stats["timings_s"].get(k, 0.0) for r in results) for k in STAGES
    }
    row["total_s"] = statistics.median(r.stats["total_s"] for r in results)
    row["status"] = best.status
    row["cpu_s"] = statistics.median(cpu)
    return row


def run_o3d_poisson(cloud, runs, depth=9):
    """The peer as the issue names it: Open3D normals + Poisson (depth 9), on the same
    cleaned and subsampled points as the meshers above (stages 1-2 of ``mesh_cloud``).

    Normals: Open3D ``estimate_normals`` over the Ks = 50 nearest neighbours, turned to
    face each point's scanner; then screened Poisson, the lowest 2 % density trimmed (as
    the ``poisson`` backend), the preset's budget and the same deviation measure. Returns
    a row like :func:`run` (medians of ``runs``)."""
    import numpy as np
    import open3d as o3d
    import trimesh

    from flexdrake.environment import MeshConfig, mesher, prepare

    cfg = MeshConfig().validated()
    walls_s, cpus, parts = [], [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        stats, timings = {}, {}
        cleaned, g, _ = mesher.subsampled(cloud, cfg, stats, timings)
        t = time.perf_counter()
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(g.points))
        pc.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(cfg.ks))
        normals, _ = prepare.orient_normals(g.points, np.asarray(pc.normals), g.viewpoints)
        pc.normals = o3d.utility.Vector3dVector(normals)
        timings["neighbours"] = time.perf_counter() - t
        t = time.perf_counter()
        m, density = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=depth)
        density = np.asarray(density)
        m.remove_vertices_by_mask(density < np.quantile(density, 0.02))
        timings["mesh"] = time.perf_counter() - t
        t = time.perf_counter()
        v, f = mesher.simplify(
            np.asarray(m.vertices), np.asarray(m.triangles), cfg.faces_max, cfg.vertex_budget
        )
        mesh = trimesh.Trimesh(v, f, process=False)
        mesh.remove_unreferenced_vertices()
        timings["simplify"] = time.perf_counter() - t
        t = time.perf_counter()
        stats.update(mesher.deviation(mesh, cleaned.points, cfg.deviation_samples))
        timings["deviation"] = time.perf_counter() - t
        walls_s.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        stats.update(faces=len(mesh.faces), vertices=len(mesh.vertices), timings_s=timings)
        stats.update(faces_before_merge=len(m.triangles), faces_after_merge=len(m.triangles))
        parts.append((stats, mesh))
    row = dict(parts[-1][0])
    row["mesh"] = parts[-1][1]
    row["timings_s"] = {
        k: statistics.median(p[0]["timings_s"].get(k, 0.0) for p in parts) for k in STAGES
    }
    row["total_s"] = statistics.median(walls_s)
    row["cpu_s"] = statistics.median(cpus)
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
    ap.add_argument(
        "--field-only", action="store_true", help="only the walls table on the 1e6 field"
    )
    ap.add_argument("--rooms", type=int, default=0, help="N generated plant rooms only")
    ap.add_argument("--room-seed", type=int, default=1000, help="first room seed (>= 1000)")
    ap.add_argument("--points", type=float, default=1e6, help="points per room scan")
    ap.add_argument("--no-peer", action="store_true", help="rooms: skip the Poisson peer")
    ap.add_argument(
        "--peer-e57-only", action="store_true", help="rooms: the peer on the E57 input only"
    )
    ap.add_argument(
        "--misses",
        action="store_true",
        help="rooms: after each paper row, the parts whose seen rays pass the mesh",
    )
    args = ap.parse_args(argv)

    from flexdrake import scans
    from flexdrake.scans import virtual

    if args.rooms > 0:
        rooms(
            args.rooms,
            args.room_seed,
            int(args.points),
            peer=not args.no_peer,
            peer_bare=not args.peer_e57_only,
            misses=args.misses,
        )
        return
    if args.field_only:
        walls(virtual.generate_test_field(1_000_000, seed=0), "field 1e6", args.runs)
        return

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

    print("\nWalls without holes (test field, measures of flexdrake.environment.quality):\n")
    for name, cloud in clouds:
        if name.startswith("field"):
            n = sum(len(c) for c in cloud)
            walls(cloud, name, runs if n <= 200_000 else max(1, min(runs, 3)))


def walls(cloud, name, runs):
    """The quality table on a test-field cloud: paper (default), Poisson depth 9 (the peer,
    and on the paper's normals), paper without the shadow stage, without the fill stage,
    without either; times are medians of ``runs`` (one run for the last three)."""
    from flexdrake.environment import PRESETS
    from flexdrake.environment.quality import test_field_report

    # Interleaved, so that a change in the machine's load hits every mesher alike.
    paper, o3d_rows, ours = [], [], []
    for _ in range(runs):
        paper.append(run(cloud, "paper", 1))
        o3d_rows.append(run_o3d_poisson(cloud, 1))
        ours.append(run(cloud, "poisson", 1, merge=False))
    rows = [
        ("paper", _median_row(paper)),
        ("Open3D normals + poisson d9 (peer)", _median_row(o3d_rows)),
        ("paper's normals + poisson d9", _median_row(ours)),
        ("paper, no shadow stage", run(cloud, "paper", 1, shadow_max_m=0.0)),
        ("paper, no fill stage", run(cloud, "paper", 1, fill_gap=0.0)),
        ("paper, neither", run(cloud, "paper", 1, fill_gap=0.0, shadow_max_m=0.0)),
    ]
    poisson_s, poisson_cpu = rows[1][1]["total_s"], rows[1][1]["cpu_s"]
    print(
        f"cloud: {name}; time: median of {runs} interleaved run(s) (paper, the two Poisson"
        " rows), 1 (the last three); 'x Poisson': against the peer, Open3D normals + Poisson"
    )
    print(
        "| mesher | total s | cpu s | x Poisson time | x Poisson cpu | faces | within budget |"
        " coverage % | stopped % | stopped (seen) % | along ray % | along ray (seen) % |"
        " phantom % | doorway passes % |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    budget = PRESETS["pc"][1]
    for label, row in rows:
        q = test_field_report(row["mesh"])
        print(
            f"| {label} | {row['total_s']:.2f} | {row['cpu_s']:.1f} | "
            f"{row['total_s'] / poisson_s:.2f} | {row['cpu_s'] / poisson_cpu:.2f} | "
            f"{row['faces']:,} | {'yes' if row['faces'] <= budget else 'NO'} | "
            f"{100 * q['coverage']:.2f} | {100 * q['stopped']:.2f} | "
            f"{100 * q['stopped_seen']:.2f} | {100 * q['stopped_along_ray']:.2f} | "
            f"{100 * q['stopped_along_ray_seen']:.2f} | {100 * q['phantom']:.2f} | "
            f"{100 * q['door_passed']:.2f} |",
            flush=True,
        )
    print(
        f"(visible samples {q['visible_samples']:,}; rays from inside hitting the truth "
        f"{q['rays']:,}, of them seen {q['rays_seen']:,}; doorway rays {q['door_rays']:,})"
    )
    ours_s, ours_cpu = rows[2][1]["total_s"], rows[2][1]["cpu_s"]
    print(
        f"paper against Poisson on the paper's normals: {rows[0][1]['total_s'] / ours_s:.2f} x"
        f" time, {rows[0][1]['cpu_s'] / ours_cpu:.2f} x cpu"
    )
    for label, row in rows:
        if "wall_runs_s" in row:
            print(f"runs, {label}: wall s {row['wall_runs_s']}, cpu s {row['cpu_runs_s']}")
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")


#: Station counts of the room layouts, in turn.
ROOM_LAYOUTS = (3, 4, 2)
#: The room measures: (key of room_report, column head).
ROOM_MEASURES = (
    ("coverage", "surface within 10 mm %"),
    ("points_within", "scan points within 10 mm %"),
    ("stopped", "rays stopped %"),
    ("stopped_seen", "stopped (seen) %"),
    ("phantom", "phantom %"),
    ("door_passed", "doorway passes %"),
)


def _without_poses(clouds):
    """The points of ``clouds`` as one cloud with no scanner pose, grid or misses (a PLY)."""
    import numpy as np

    from flexdrake.scans.cloud import PointCloud

    return PointCloud(points=np.concatenate([c.points for c in clouds]), source="ply")


def _warm_up(gen, virtual, seed, peer):
    """Mesh a small scan of room ``seed`` once with each mesher, untimed: the first mesh of a
    process pays one-off costs (imports of trimesh and Open3D's modules, numba's compiled
    kernels loaded from their cache) that would otherwise fall on the first room alone."""
    room = gen.plant_room(seed, n_stations=ROOM_LAYOUTS[0])
    small = virtual.scan(
        room.scene, room.stations_W, virtual.VirtualScanConfig(target_points=50_000), seed=seed
    )
    for cloud in (small, _without_poses(small)):
        run(cloud, "paper", 1)
        if peer:
            run_o3d_poisson(cloud, 1)


def rooms(n_rooms, first_seed, n_points, peer=True, peer_bare=True, misses=False):
    """The rooms table (module docstring): per room, input and mesher, then the median and
    the worst room of each measure (the worst: the lowest, the highest for phantom hits and
    the time ratio)."""
    import numpy as np

    from flexdrake.environment.quality import room_probes, room_report
    from flexdrake.scans import rooms as gen
    from flexdrake.scans import virtual

    head = (
        "| room | stations | input | mesher | total s | cpu s | x peer time | x peer cpu | faces | "
        + " | ".join(h for _, h in ROOM_MEASURES)
        + " |"
    )
    print(
        f"rooms: {n_rooms} from seed {first_seed}; {n_points:,} points each; "
        f"peer: Open3D normals + Poisson d9 on the same input\n"
    )
    _warm_up(gen, virtual, first_seed, peer)
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    table = []  # (input, mesher, ratio, report)
    miss_lines = []  # --misses: per room and input, the parts whose seen rays pass
    for i in range(n_rooms):
        seed = first_seed + i
        k = ROOM_LAYOUTS[i % len(ROOM_LAYOUTS)]
        room = gen.plant_room(seed, n_stations=k)
        cfg = virtual.VirtualScanConfig(target_points=n_points)
        clouds = virtual.scan(room.scene, room.stations_W, cfg, seed=seed)
        points = np.concatenate([c.points for c in clouds])
        probes = room_probes(room)  # the same samples and rays for every mesh of the room
        for label, cloud in (("E57 (poses)", clouds), ("PLY (no poses)", _without_poses(clouds))):
            rows = [("paper", run(cloud, "paper", 1))]
            if peer and (peer_bare or label.startswith("E57")):
                rows.append(("peer", run_o3d_poisson(cloud, 1)))
            if len(rows) > 1:
                peer_s, peer_cpu = rows[-1][1]["total_s"], rows[-1][1]["cpu_s"]
            elif not label.startswith("E57") and peer:
                pass  # the E57 peer's times (the same points) stand for it
            else:
                peer_s = peer_cpu = float("nan")
            for mesher, row in rows:
                q = room_report(row["mesh"], room, points, probes=probes)
                ratio = row["total_s"] / peer_s
                table.append((label, mesher, ratio, q, row["cpu_s"] / peer_cpu))
                print(
                    f"| {seed} | {k} | {label} | {mesher} | {row['total_s']:.2f} | "
                    f"{row['cpu_s']:.1f} | {ratio:.2f} | {row['cpu_s'] / peer_cpu:.2f} | "
                    f"{row['faces']:,} | "
                    + " | ".join(
                        f"{100 * q.get(key, float('nan')):.2f}" for key, _ in ROOM_MEASURES
                    )
                    + " |",
                    flush=True,
                )
                if misses and mesher == "paper":
                    from mesh_misses import format_misses, misses_by_part

                    parts = misses_by_part(row["mesh"], room, probes)
                    miss_lines.append(f"- {seed} {label}:" + format_misses(parts, q["rays_seen"]))
    if miss_lines:
        print("\nSeen rays passing the paper mesh, by the true part they hit (most first):\n")
        print("\n".join(miss_lines))
    print("\nMedian and worst room:\n")
    head = (
        "| input | mesher | | x peer time | x peer cpu | "
        + " | ".join(h for _, h in ROOM_MEASURES)
        + " |"
    )
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for label in ("E57 (poses)", "PLY (no poses)"):
        for mesher in ("paper", "peer") if peer else ("paper",):
            sel = [t for t in table if t[0] == label and t[1] == mesher]
            if not sel:
                continue
            ratios = [t[2] for t in sel]
            cpus = [t[4] for t in sel]
            for what, pick, pick_hi in (
                ("median", statistics.median, statistics.median),
                ("worst", min, max),
            ):
                cells = []
                for key, _ in ROOM_MEASURES:
                    vals = [t[3][key] for t in sel if key in t[3]]
                    f = pick_hi if key == "phantom" else pick
                    cells.append(f"{100 * f(vals):.2f}" if vals else "-")
                print(
                    f"| {label} | {mesher} | {what} | {pick_hi(ratios):.2f} | "
                    f"{pick_hi(cpus):.2f} | " + " | ".join(cells) + " |"
                )
    r = table[0][3]
    print(
        f"(per room: visible samples ~{r['visible_samples']:,}, rays from inside hitting the "
        f"truth ~{r['rays']:,}; load average at the end: {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} cores)"
    )


def _median_row(rows):
    """One row from single runs: medians of the times, the figures of the last run."""
    row = dict(rows[-1])
    row["timings_s"] = {
        k: statistics.median(r["timings_s"].get(k, 0.0) for r in rows) for k in STAGES
    }
    row["total_s"] = statistics.median(r["total_s"] for r in rows)
    row["cpu_s"] = statistics.median(r["cpu_s"] for r in rows)
    row["wall_runs_s"] = [round(r["total_s"], 2) for r in rows]
    row["cpu_runs_s"] = [round(r["cpu_s"], 2) for r in rows]
    return row


if __name__ == "__main__":
    main()
