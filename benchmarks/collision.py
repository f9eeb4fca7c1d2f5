"""Collision world benchmark: build time, check / check_many speed, agreement with the exact
verifier, and Drake's plain Mesh queries (convex hulls) side by side.

Environments: a generated plant room (``plant_room(1000)``, closed parts, most random
configurations penetrate) subdivided to about 2 x 10^6 triangles; the virtual test field as
ONE room mesh (like a scan mesh) subdivided to about 10^4, 10^5 and 10^6 triangles, the
10^6 one cluttered with 60 random boxes (most random configurations penetrate there: the
share is reported), and the real ``pump_room.e57`` meshed
by the environment mesher (floor moved to z = 0). Random configurations: crawler in the
middle of the room, all joints uniform within their limits.

    .venv/bin/python benchmarks/collision.py [--quick] [--only plant_2e6] [--n 500]
        [--single 200] [--verify 100] [--room-seed 1000]

Reported: build s (and per 10^6 triangles, the robot's sphere trees excluded: built once per
robot), check median / p95, check_many ms per configuration, the penetrating share (exact
verify), false free (must be 0) and false colliding, Drake's plain Mesh side by side.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "scans"


def field_room(target_faces: int):
    """The test field's parts as one mesh, subdivided (edge length found by bisection) to
    about ``target_faces``."""
    import trimesh

    from flexdrake.scans.virtual import test_field_scene

    room = test_field_scene().combined()
    if len(room.faces) >= target_faces:
        return room
    lo, hi = 1e-3, float(room.extents.max())
    best = room
    for _ in range(30):
        edge = math.sqrt(lo * hi)
        V, F = trimesh.remesh.subdivide_to_size(room.vertices, room.faces, max_edge=edge)
        best = trimesh.Trimesh(V, F, process=False)
        if abs(len(F) / target_faces - 1) < 0.15:
            break
        if len(F) > target_faces:
            lo = edge
        else:
            hi = edge
    return best


def cluttered_room(target_faces: int, seed: int = 20261221, n_boxes: int = 60):
    """The subdivided test field with ``n_boxes`` random closed boxes in it (cabinets, pipe
    runs, tanks: 0.1-0.8 m, up to 2.5 m high, subdivided to 5 cm edges), as one mesh: a
    cluttered room where most random configurations penetrate."""
    import trimesh

    rng = np.random.default_rng(seed)
    room = field_room(target_faces)
    lo, hi = room.bounds
    parts = [room]
    for _ in range(n_boxes):
        c = rng.uniform(lo + 0.3, hi - 0.3)
        c[2] = rng.uniform(0.2, 2.5)
        b = trimesh.creation.box(
            extents=rng.uniform(0.1, 0.8, 3),
            transform=trimesh.transformations.translation_matrix(c),
        )
        parts.append(trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(b.vertices, b.faces, 0.05)))
    return trimesh.util.concatenate(parts)


def plant_room_mesh(target_faces: int, seed: int = 1000):
    """A generated plant room (:func:`flexdrake.scans.rooms.plant_room`: walls, a partition,
    pipes, a tank, cabinets; closed parts) as one mesh, subdivided to about
    ``target_faces`` (the closest of a few edge lengths; the count moves in steps of 4x per
    triangle). Seeds from 1000 up: rooms no test saw."""
    import trimesh

    from flexdrake.scans.rooms import plant_room

    room = plant_room(seed).scene.combined()
    V, F = np.asarray(room.vertices), np.asarray(room.faces)
    T = V[F]
    e = np.max(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2), axis=1)
    lo, hi = 1e-4, float(e.max())
    for _ in range(60):  # the edge whose 4^k split estimate gives the target
        mid = math.sqrt(lo * hi)
        k = np.ceil(np.log2(np.maximum(e / mid, 1.0)))
        if float(np.sum(4.0**k)) > target_faces:
            lo = mid
        else:
            hi = mid
    edge, best = hi, None
    for _ in range(8):
        V2, F2 = trimesh.remesh.subdivide_to_size(V, F, max_edge=edge, max_iter=20)
        off = abs(math.log(len(F2) / target_faces))
        if best is None or off < best[0]:
            best = (off, V2, F2)
        if off < 0.1:
            break
        edge *= (len(F2) / target_faces) ** 0.3
    return trimesh.Trimesh(best[1], best[2], process=False)


def pump_room():
    from flexdrake import scans
    from flexdrake.environment import mesh_cloud

    path = SHARED / "pump_room.e57"
    if not path.is_file():
        return None, f"{path} missing"
    res = mesh_cloud(scans.read(str(path)), method="paper")
    if res.status != "ok":
        return None, res.reason
    mesh = res.mesh
    floor = float(np.percentile(mesh.vertices[:, 2], 2.0))
    mesh.apply_translation([0, 0, -floor])
    return mesh, f"paper mesher, {res.stats.get('total_s', float('nan')):.1f} s"


def random_configs(robot, bounds, n, rng):
    lo, hi = bounds
    centre = 0.5 * (lo + hi)
    half = np.maximum(0.5 * (hi - lo) - 1.2, 0.2)
    Q = np.array([robot.random_q(rng, 0.0) for _ in range(n)])
    for name, k in (("crawler_x", 0), ("crawler_y", 1)):
        Q[:, robot.index(name)] = rng.uniform(centre[k] - half[k], centre[k] + half[k], n)
    return Q


def _in_memory_mesh(mesh, name: str):
    import trimesh
    from pydrake.common import MemoryFile
    from pydrake.geometry import InMemoryMesh, Mesh

    text = trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)
    return Mesh(InMemoryMesh(mesh_file=MemoryFile(text, ".obj", f"{name}.obj")), 1.0)


def drake_plain(robot, mesh, margin):
    """The peer: a RobotDiagram of its own with the room as ONE proximity Mesh (Drake uses
    its convex hull)."""
    from pydrake.geometry import ProximityProperties
    from pydrake.math import RigidTransform
    from pydrake.planning import RobotDiagramBuilder

    from flexdrake.robot import add_robot

    b = RobotDiagramBuilder(0.0)
    plant = b.plant()
    add_robot(plant, robot.spec, description=robot.description)
    plant.RegisterCollisionGeometry(
        plant.world_body(),
        RigidTransform(),
        _in_memory_mesh(mesh, "room"),
        "room",
        ProximityProperties(),
    )
    plant.Finalize()
    d = b.Build()
    ctx = d.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    sg = d.scene_graph()
    sgc = sg.GetMyContextFromRoot(ctx)
    room_ids = {
        g
        for g in sg.model_inspector().GetAllGeometryIds()
        if sg.model_inspector().GetName(g).endswith("room")
    }

    def colliding(q):
        plant.SetPositions(pc, q)
        qo = sg.get_query_output_port().Eval(sgc)
        for r in qo.ComputeSignedDistancePairwiseClosestPoints(margin):
            if (r.id_A in room_ids or r.id_B in room_ids) and r.distance < margin:
                return True
        return False

    return colliding


def run(name, mesh, note, robot, n, n_single, n_verify, rng):
    import os

    import trimesh

    from flexdrake.world import WorldConfig, build_world

    # the robot's sphere trees are built once per robot (cached on it), and numba compiles
    # the kernels once per machine (cached): neither is the room's cost; a small room here
    # loads the field build's kernels too
    build_world(
        robot, {"warm": trimesh.creation.box(extents=(1.0, 1.0, 1.0))}, config=WorldConfig()
    )
    t0 = time.perf_counter()
    world = build_world(robot, {"room": mesh}, config=WorldConfig())
    t_build = time.perf_counter() - t0
    stages = ", ".join(f"{k} {v:.1f}" for k, v in world.build_times_s.items())
    info = world.info()
    Q = random_configs(robot, mesh.bounds, n, rng)
    world.check_many(Q[:50])  # warm up (thread contexts)
    t0 = time.perf_counter()
    many = world.check_many(Q)
    t_many = time.perf_counter() - t0
    ts = []
    for q in Q[:n_single]:
        t = time.perf_counter()
        world.check(q)
        ts.append(time.perf_counter() - t)
    ts = np.array(ts) * 1e3
    # agreement with the exact verifier
    t_ver, ff, amb, fc, n_free_true, n_pen = [], 0, 0, 0, 0, 0
    exact_col = np.zeros(n_verify, bool)
    env_col = np.zeros(n_verify, bool)  # the room alone (Drake's plain query sees only it)
    dev = []  # sampled exact clearance minus the fast lower bound of check()
    for i, q in enumerate(Q[:n_verify]):
        t = time.perf_counter()
        v = world.verify(q)
        t_ver.append(time.perf_counter() - t)
        n_pen += bool(v.touching)  # the robot cuts into the room (or itself): exact
        if 0 < v.env_clearance_m < world.config.horizon_m:
            dev.append(v.env_clearance_m - world.check(q).env_clearance_m)
        lower = min(v.env_clearance_m - v.deviation_m, v.self_clearance_m)
        truly_free = lower >= world.margin_m
        truly_col = v.min_clearance_m < world.margin_m
        exact_col[i] = not truly_free
        env_col[i] = v.env_clearance_m - v.deviation_m < world.margin_m
        n_free_true += truly_free
        if many.free[i]:
            ff += truly_col
            amb += (not truly_col) and (not truly_free)
        elif truly_free:
            fc += 1
    # Drake's plain Mesh queries (convex hull) on the same configurations
    t0 = time.perf_counter()
    plain = drake_plain(robot, mesh, world.margin_m)
    t_plain_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    plain_col = np.array([plain(q) for q in Q[:n_verify]])
    t_plain = (time.perf_counter() - t0) / max(n_verify, 1)
    f = info["field"]
    print(f"\n== {name}: {len(mesh.faces):,} triangles ({note}); load {os.getloadavg()[0]:.1f}")
    print(
        f"build {t_build:6.1f} s = {t_build / len(mesh.faces) * 1e6:.1f} s per 10^6 triangles "
        f"({stages} s; field: {f['dims']} nodes, {f['band_nodes']:,} exact, samples "
        f"{f['time_samples_s']:.1f} s, EDT {f['time_edt_s']:.1f} s, exact "
        f"{f['time_exact_s']:.1f} s, signs {f['time_sign_s']:.1f} s)"
    )
    sph = info["spheres"]["leaf_overshoot_max_m"] * 1e3
    print(
        f"deviation bound {info['deviation_bound_m'] * 1e3:.1f} mm worst case for clearances "
        f"< {info['near_band_m']:.2f} m (spheres {sph:.1f} mm + grid), "
        f"{info['deviation_bound_far_m'] * 1e3:.1f} mm beyond"
    )
    print(
        f"check    median {np.median(ts):6.3f} ms   p95 {np.percentile(ts, 95):6.3f} ms "
        f"({n_single} configs)"
    )
    print(
        f"check_many {t_many / n * 1e3:6.3f} ms/config  ({n / t_many:,.0f} configs/s, {n:,} "
        f"configs, {world.config.threads or 'all'} threads); not free {(~many.free).mean():.1%}"
        f"; penetrating (exact, of {n_verify}) {n_pen / max(n_verify, 1):.1%}"
    )
    print(
        f"verify   median {np.median(t_ver) * 1e3:6.1f} ms; on {n_verify} configs: false free "
        f"{ff} (must be 0), within the sample cover {amb}, false colliding "
        f"{fc / max(n_verify - exact_col.sum(), 1):.1%} of the truly free "
        f"({n_free_true} truly free)"
    )
    dev = np.array(dev) if dev else np.zeros(1)
    print(
        f"measured deviation (exact - fast room clearance, {len(dev)} configs with 0 < it < "
        f"horizon): median {np.median(dev) * 1e3:.1f} mm, p95 {np.percentile(dev, 95) * 1e3:.1f}"
        f" mm, max {dev.max() * 1e3:.1f} mm, min {dev.min() * 1e3:.2f} mm (>= -cover)"
    )
    hull_wrong = (plain_col & ~env_col).sum() / max((~env_col).sum(), 1)
    print(
        f"Drake plain Mesh (convex hull): {t_plain * 1e3:.3f} ms/config (+{t_plain_build:.1f} s "
        f"build); robot-room colliding {plain_col.mean():.1%} vs exact {env_col.mean():.1%}; "
        f"of the truly room-free it calls colliding {hull_wrong:.1%}"
    )
    return {
        "name": name,
        "triangles": len(mesh.faces),
        "build_s": t_build,
        "build_s_per_1e6": t_build / len(mesh.faces) * 1e6,
        "check_median_ms": float(np.median(ts)),
        "check_p95_ms": float(np.percentile(ts, 95)),
        "many_ms": t_many / n * 1e3,
        "penetrating": n_pen / max(n_verify, 1),
        "false_free": int(ff),
        "false_colliding": fc / max(n_verify - exact_col.sum(), 1),
        "plain_colliding_free": float(hull_wrong),
        "dev_p95_mm": float(np.percentile(dev, 95) * 1e3),
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer configurations")
    ap.add_argument("--only", default="", help="run one environment (e.g. plant_2e6)")
    ap.add_argument("--n", type=int, default=0, help="configurations for check_many")
    ap.add_argument("--single", type=int, default=0, help="configurations for check")
    ap.add_argument("--verify", type=int, default=0, help="configurations verified exactly")
    ap.add_argument(
        "--room-seed", type=int, default=1000, help="plant_2e6: the generated room's seed"
    )
    args = ap.parse_args()
    from flexdrake.robot import build, load_spec

    robot = build(load_spec())
    rng = np.random.default_rng(0)
    n, n_single, n_verify = (2000, 200, 150) if args.quick else (10_000, 1000, 1000)
    n, n_single, n_verify = args.n or n, args.single or n_single, args.verify or n_verify
    envs = [
        ("plant_2e6", 2e6),
        ("field_1e4", 1e4),
        ("field_1e5", 1e5),
        ("field_1e6", 1e6),
        ("clutter_1e6", 1e6),
        ("pump_room", None),
    ]
    rows = []
    for name, target in envs:
        if args.only and name != args.only:
            continue
        if target is None:
            mesh, note = pump_room()
            if mesh is None:
                print(f"\n== {name}: skipped ({note})")
                continue
        elif name.startswith("plant"):
            mesh = plant_room_mesh(int(target), seed=args.room_seed)
            note = f"plant_room({args.room_seed}), subdivided"
        elif name.startswith("clutter"):
            mesh, note = cluttered_room(int(target)), "test field + 60 random boxes"
        else:
            mesh, note = field_room(int(target)), "test field, one mesh, subdivided"
        rows.append(run(name, mesh, note, robot, n, n_single, n_verify, rng))
    print(
        "\n| env | triangles | build s (per 10^6) | check median / p95 ms | check_many ms/config | "
        "penetrating | false free | false colliding | deviation p95 mm | "
        "Drake hull: free called colliding |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(
            f"| {r['name']} | {r['triangles']:,} | "
            f"{r['build_s']:.1f} ({r['build_s_per_1e6']:.1f}) | "
            f"{r['check_median_ms']:.2f} / {r['check_p95_ms']:.2f} | {r['many_ms']:.3f} | "
            f"{r['penetrating']:.0%} | {r['false_free']} | {r['false_colliding']:.1%} | "
            f"{r['dev_p95_mm']:.1f} | "
            f"{r['plain_colliding_free']:.1%} |"
        )


if __name__ == "__main__":
    main()
