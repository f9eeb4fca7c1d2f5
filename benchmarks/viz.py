"""Visualisation benchmark: replay write time and size, teleop update rate with a 10^6-face
room, mirror latency; each beside a peer.

* replay: the example activity's plan when ``flexdrake.planning`` and
  ``examples/rubble_removal.yaml`` are there, else a 180 s trajectory (0.01 s samples) in
  the virtual test field; and the same trajectory in the test field subdivided to 10^6
  faces. Peer: Drake's own route, a MeshcatVisualizer recording (every frame at 30 fps,
  the room undecimated) in a diagram of its own.
* teleop: TeleopApp.tick (World check + drawing + colours) with a lever held, in the test
  field subdivided to 10^6 faces. Peer: drawing alone through Drake's MeshcatVisualizer
  (ForcedPublish).
* mirror: a stream at 50 Hz to 127.0.0.1, latency from receipt to the end of the Meshcat
  update. Peer: receipt to parsed (no check, no drawing).

    .venv/bin/python benchmarks/viz.py [--quick]

Timings on a shared 2-core machine are noisy: medians are quoted.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import statistics
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))


def _trajectory(robot, seconds: float):
    t = np.arange(0.0, seconds + 1e-9, 0.01)
    q0 = robot.q_from_dict({"crawler_x": 0.3, "crawler_y": 0.1, "crawler_qz": -2.2,
                            "swing2": -math.radians(45)})  # fmt: skip
    q1 = robot.q_from_dict({"crawler_x": -0.2, "crawler_y": -0.8, "crawler_qz": -1.9,
                            "turn1": 0.8, "swing2": -0.2, "arm0_qy": 0.2})  # fmt: skip
    s = 0.5 - 0.5 * np.cos(2 * np.pi * t / 45.0)
    return t, q0 + s[:, None] * (q1 - q0)


def big_room():
    """The test field subdivided to about 10^6 faces (benchmarks/collision.py's
    ``field_room``), cached in the temporary folder (it takes minutes to make)."""
    import tempfile

    import trimesh
    from collision import field_room

    cache = Path(tempfile.gettempdir()) / "flexdrake_field_1e6.npz"
    if cache.is_file():
        d = np.load(cache)
        return trimesh.Trimesh(d["V"], d["F"], process=False)
    mesh = field_room(1_000_000)
    np.savez(cache, V=mesh.vertices, F=mesh.faces)
    return mesh


def example_plan():
    """(robot, environment, t, Q, result dict) of the example activity, or None."""
    path = REPO / "examples" / "rubble_removal.yaml"
    try:
        from flexdrake.planning import Activity, load_world, plan
    except ImportError:
        return None
    if not path.is_file():
        return None
    act = Activity.load(path)
    robot, env, world = load_world(act)
    p = plan(act, world)
    return robot, env, p.trajectory.t, p.trajectory.q, p.to_dict()


def bench_replay(robot, rooms, out_dir: Path, repeats: int):
    from flexdrake.viz.replay import write_replay_html

    rows = []
    for name, env, t, Q, result in rooms:
        times, info = [], None
        for _ in range(repeats):
            info = write_replay_html(out_dir / f"{name}.html", robot=robot, environment=env,
                                     t=t, Q=Q, result=result, title=name)  # fmt: skip
            times.append(info.write_time_s)
        faces = sum(len(p.mesh.faces) for p in env.parts)
        print(f"[{name}] written in {info.write_time_s:.1f} s", file=sys.stderr, flush=True)
        peer_s, peer_mb = drake_recording(robot.spec, env, t, Q, out_dir / f"{name}_peer.html")
        rows.append((name, t[-1] - t[0], faces, info.room_faces, statistics.median(times),
                     info.size_bytes / 1e6, info.keyframes, peer_s, peer_mb))  # fmt: skip
    print("\nreplay (write_replay_html) | peer: Drake MeshcatVisualizer recording, every frame")
    print(f"{'case':<22}{'dur s':>7}{'room F':>10}{'shown F':>9}{'write s':>9}{'MB':>7}"
          f"{'keyfr':>8} | {'peer s':>7}{'peer MB':>9}")  # fmt: skip
    for r in rows:
        print(f"{r[0]:<22}{r[1]:>7.0f}{r[2]:>10}{r[3]:>9}{r[4]:>9.2f}{r[5]:>7.2f}{r[6]:>8}"
              f" | {r[7]:>7.2f}{r[8]:>9.2f}")  # fmt: skip
    return rows


def drake_recording(spec, env, t, Q, path: Path):
    """Drake's route: a diagram with MeshcatVisualizer, recorded at 30 fps, room as is."""
    from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from flexdrake.robot import add_robot

    t0 = time.perf_counter()
    meshcat = Meshcat()
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_robot(plant, spec)
    plant.Finalize()
    vis = MeshcatVisualizer.AddToBuilder(
        builder, sg, meshcat, MeshcatVisualizerParams(role=Role.kIllustration)
    )
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    for p in env.parts:
        V = np.asarray(p.mesh.vertices, float).T
        F = np.asarray(p.mesh.faces, np.int32).T
        meshcat.SetTriangleMesh(f"/room/{p.name}", V, F, Rgba(0.78, 0.75, 0.68, 1))
    vis.StartRecording(set_transforms_while_recording=False)
    frames = np.arange(t[0], t[-1] + 1e-9, 1 / 30.0)
    for tt in frames:
        ctx.SetTime(float(tt))
        plant.SetPositions(pc, np.array([np.interp(tt, t, Q[:, j]) for j in range(Q.shape[1])]))
        diagram.ForcedPublish(ctx)
    vis.StopRecording()
    vis.PublishRecording()
    html = meshcat.StaticHtml()
    path.write_text(html)
    return time.perf_counter() - t0, len(html.encode()) / 1e6


def bench_teleop(world, env, n: int):
    from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    from flexdrake.robot import add_robot
    from flexdrake.viz.teleop import TeleopSession
    from flexdrake.viz.teleop_app import TeleopApp

    robot = world.robot
    meshcat = Meshcat()
    q0 = robot.q_from_dict({"crawler_x": 0.3, "crawler_y": 0.1, "crawler_qz": -2.2,
                            "swing2": -math.radians(45)})  # fmt: skip
    session = TeleopSession(robot, q0)
    app = TeleopApp(meshcat, world, session, env)
    checks, draws = [], []
    parts = ["turn1", "swing1", "bend_down", "turn2"]
    for k in range(n):
        st = app.tick(1 / 30.0, {parts[(k // 60) % len(parts)]: 1 if (k // 240) % 2 == 0 else -1})
        checks.append(st.check_s)
        draws.append(st.draw_s)
    upd = np.array(app.update_times)
    # peer: Drake's MeshcatVisualizer drawing the same configurations (no check)
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    add_robot(plant, robot.spec)
    plant.Finalize()
    MeshcatVisualizer.AddToBuilder(
        builder, sg, Meshcat(), MeshcatVisualizerParams(role=Role.kIllustration)
    )
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    peer = []
    for _, q in session.samples[:n]:
        t0 = time.perf_counter()
        plant.SetPositions(pc, q)
        diagram.ForcedPublish(ctx)
        peer.append(time.perf_counter() - t0)
    print("\nteleop update (World check + draw + colours), 10^6-face room | peer: Drake "
          "MeshcatVisualizer publish (draw only)")  # fmt: skip
    print(f"{'updates':>8}{'median ms':>11}{'p95 ms':>9}{'rate Hz':>9}{'check ms':>10}"
          f"{'draw ms':>9} | {'peer ms':>8}{'peer Hz':>9}")  # fmt: skip
    med = float(np.median(upd))
    print(f"{len(upd):>8}{med * 1e3:>11.2f}{np.percentile(upd, 95) * 1e3:>9.2f}{1 / med:>9.0f}"
          f"{np.median(checks) * 1e3:>10.2f}{np.median(draws) * 1e3:>9.2f} | "
          f"{np.median(peer) * 1e3:>8.2f}{1 / np.median(peer):>9.0f}")  # fmt: skip
    return 1 / med


def bench_mirror(env_file: Path, n: int):
    from flexdrake.cli.mirror import MirrorConfig, run
    from flexdrake.viz.mirror import parse_state

    addr, ready, out = {}, threading.Event(), {}
    cfg = MirrorConfig(listen="127.0.0.1:0", environment=[str(env_file)], duration_s=n / 50 + 60,
                       max_states=n)  # fmt: skip

    def target():
        out["r"] = run(config=cfg, on_ready=lambda a, m: (addr.update(a=a), ready.set()))

    th = threading.Thread(target=target)
    th.start()
    ready.wait(600)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    msgs = []
    t0 = time.perf_counter()
    for k in range(n):
        m = json.dumps({"t": k / 50, "q": {"swing1": 0.3 * math.sin(k / 40), "turn1": k / 500}})
        msgs.append(m.encode())
        sock.sendto(msgs[-1], addr["a"])
        while time.perf_counter() < t0 + (k + 1) / 50:
            time.sleep(0.0005)
    th.join()
    res = out["r"]
    index = {"swing1": 4, "turn1": 3}
    peer = []
    for m in msgs:
        t1 = time.perf_counter()
        parse_state(m, index)
        peer.append((time.perf_counter() - t1) * 1e3)
    print("\nmirror latency, receipt -> Meshcat update (50 Hz stream) | peer: receipt -> parsed")
    print(f"{'states':>7}{'drawn':>7}{'median ms':>11}{'p95 ms':>9}{'max ms':>9} | {'peer ms':>8}")
    print(f"{res.states:>7}{res.drawn:>7}{res.latency_median_ms:>11.2f}{res.latency_p95_ms:>9.2f}"
          f"{res.latency_max_ms:>9.2f} | {np.median(peer):>8.3f}")  # fmt: skip
    return res.latency_median_ms


def main():
    import tempfile

    import trimesh

    from flexdrake.environment import Environment
    from flexdrake.robot import build
    from flexdrake.scans.virtual import test_field_scene
    from flexdrake.world import build_world

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer updates and repeats")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp(prefix="flexdrake_viz_"))
    robot = build()
    field = Environment()
    for name, mesh in test_field_scene().items():
        field.add_mesh(name, mesh, kind="cad")
    t, Q = _trajectory(robot, 180.0)
    big = Environment()
    big.add_mesh("test_field_1e6", big_room(), kind="scan")
    rooms = []
    ex = example_plan()
    if ex is not None:
        _, env, te, Qe, res = ex
        rooms.append(("example activity", env, te, Qe, res))
    rooms.append(("test field, 180 s", field, t, Q, None))
    rooms.append(("10^6 faces, 180 s", big, t, Q, None))
    bench_replay(robot, rooms, out, 1 if args.quick else 3)
    world = build_world(robot, big)
    bench_teleop(world, big, 300 if args.quick else 900)
    floor = out / "floor.stl"
    box = trimesh.creation.box([6, 6, 0.02])
    box.apply_translation([0, 0, -0.01])
    box.export(floor)
    bench_mirror(floor, 250 if args.quick else 1000)
    print(f"\n(files in {out})")


if __name__ == "__main__":
    main()
