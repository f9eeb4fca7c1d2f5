"""The main job (``make demo``): an example activity, end to end.

1. read the virtual test field's laser scan (``scans/test_field_small.e57``, three stations);
2. mesh it with the reference method (``paper``);
3. build the robot, place the crawler, and solve the spline IK to reach above the rubble cone
   with the gripper pointing down;
4. check the posture against the meshed room (``flexdrake.world``: the fast conservative check
   and the exact verifier), and mark any contacts in red;
5. write a self-contained Meshcat replay (``results/demo.html``) and a JSON summary
   (``results/demo.json``).

The robot is built once (``flexdrake.robot.build``) and passed along: the IK and the world
use its plant. Exit code: 0 when the IK solves, the reach posture is free and the straight
motion to it is free; 1 when any of them is not (e.g. the motion collides); 2 bad input.

    .venv/bin/python examples/demo.py [--config examples/demo.yaml] [--out-dir results]
"""

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


@dataclass
class DemoConfig:
    spec: str = ""  # robot spec YAML; empty = models/flexarm.yaml
    scan: str = "scans/test_field_small.e57"
    mesh_method: str = "paper"
    mesh_preset: str = "mobile"
    out_dir: str = "results"
    # Crawler pose on the floor, as a person types it.
    base_xy_m: list[float] = field(default_factory=lambda: [0.3, 0.1])
    base_yaw_deg: float = -127.0
    # Start posture: the arm raised (transport posture), angles in degrees.
    start_pose_deg: dict[str, float] = field(default_factory=lambda: {"swing2": -45.0})
    # The activity's reach target (tcp) and the gripper's approach direction.
    target_m: list[float] = field(default_factory=lambda: [-1.0, -1.6, 0.25])
    approach: list[float] = field(default_factory=lambda: [0.0, 0.0, -1.0])
    margin_m: float = 0.02
    motion_s: float = 8.0  # duration of the recorded straight -> reach motion


def _path(p: str) -> Path:
    return Path(p) if Path(p).is_absolute() else REPO / p


def run(*, config: DemoConfig) -> dict:
    from flexdrake import ik
    from flexdrake.config import write_atomic
    from flexdrake.environment import Environment, MeshConfig, mesh_cloud
    from flexdrake.robot import build, load_spec
    from flexdrake.scans import read_scans
    from flexdrake.viz.meshcat_scene import (
        add_marker,
        add_mesh,
        robot_view,
        start_meshcat,
        write_html,
    )
    from flexdrake.world import build_world

    timings = {}
    t = time.perf_counter()
    scans = read_scans(_path(config.scan))
    timings["read_scan_s"] = time.perf_counter() - t

    t = time.perf_counter()
    meshed = mesh_cloud(scans, config.mesh_method, MeshConfig(preset=config.mesh_preset))
    timings["mesh_s"] = time.perf_counter() - t
    if meshed.status != "ok":
        raise SystemExit(f"demo: meshing failed: {meshed.reason}")
    environment = Environment()
    environment.add_mesh("test_field", meshed.mesh, kind="scan", source=config.scan)

    t = time.perf_counter()
    spec = load_spec(config.spec or None)
    robot = build(spec)
    base = {
        "crawler_x": config.base_xy_m[0],
        "crawler_y": config.base_xy_m[1],
        "crawler_qz": math.radians(config.base_yaw_deg),
    }
    start = {k: math.radians(v) for k, v in config.start_pose_deg.items()}
    q_start = robot.q_from_dict(base | start)
    timings["build_robot_s"] = time.perf_counter() - t

    result = ik.solve(robot, config.target_m, approach=config.approach, q_seed=q_start)
    q_reach = result.q_vector

    t = time.perf_counter()
    world = build_world(robot, environment, margin_m=config.margin_m)
    timings["build_world_s"] = time.perf_counter() - t
    t = time.perf_counter()
    fast = world.check(q_reach)
    timings["check_s"] = time.perf_counter() - t
    t = time.perf_counter()
    exact = world.verify(q_reach)
    timings["verify_s"] = time.perf_counter() - t
    # The straight joint-space motion from the start posture (not yet a planned motion).
    t = time.perf_counter()
    path = world.check_path(np.array([q_start, q_reach]))
    timings["check_path_s"] = time.perf_counter() - t

    meshcat = start_meshcat()
    view = robot_view(robot, meshcat)  # the one robot: no plant of its own
    add_mesh(
        meshcat,
        "/environment/test_field",
        meshed.mesh.vertices,
        meshed.mesh.faces,
        (0.75, 0.72, 0.65, 1.0),
    )
    add_marker(meshcat, "/target", config.target_m, 0.03, (0.1, 0.8, 0.2, 1.0))
    meshcat.SetCameraPose(np.array([1.5, 3.5, 5.5]), np.array([-0.3, -0.8, 0.3]))
    contacts = exact.contacts + fast.contacts + (path.report.contacts if path.report else [])
    # one plant of record: the world uses robot.plant; the viewer (flexdrake.viz) draws it
    for k, contact in enumerate(contacts):
        add_marker(meshcat, f"/contacts/{k}", contact.point_W, 0.06, (1.0, 0.0, 0.0, 1.0))
    times = np.linspace(0.0, config.motion_s, 81)
    Q = q_start + (times / config.motion_s)[:, None] * (q_reach - q_start)
    view.record(times, Q)
    out = _path(config.out_dir)
    html = write_html(meshcat, out / "demo.html")
    summary = {
        "robot": spec.name,
        "scan": config.scan,
        "scan_points": int(sum(len(s) for s in scans)),
        "mesh": {
            "method": config.mesh_method,
            "faces": len(meshed.mesh.faces),
            "deviation_p99_m": meshed.stats.get("deviation_p99_m"),
        },
        "ik": result.to_dict(),
        "tcp_at_reach_m": robot.p_WTcp(q_reach).tolist(),
        "collision": {
            "check": fast.to_dict(),
            "verify": exact.to_dict(),
            "deviation_bound_m": world.info().get("deviation_bound_m"),
            "path": path.to_dict(),
        },
        "ok": bool(str(result.status) in ("ok", "solved") and fast.ok and path.ok),
        "timings_s": {k: round(v, 3) for k, v in timings.items()},
        "html": str(html),
    }
    write_atomic(out / "demo.json", json.dumps(summary, indent=2))
    return summary


def main(argv=None) -> int:
    from flexdrake.config import load_typed
    from flexdrake.errors import FlexdrakeError

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(REPO / "examples" / "demo.yaml"))
    parser.add_argument("--out-dir", default=None)
    args = parser.parse_args(argv)
    try:
        config = load_typed(DemoConfig, filename=args.config)
        if args.out_dir:
            config.out_dir = args.out_dir
        summary = run(config=config)
    except FlexdrakeError as exc:
        print(f"demo: error: {exc}", file=sys.stderr)
        return 2
    ik_result = summary["ik"]
    print(f"scan: {summary['scan_points']} points -> mesh {summary['mesh']['faces']} faces")
    print(
        f"ik: {ik_result['status']} tcp error {ik_result['tcp_error_m'] * 1e3:.2f} mm "
        f"in {ik_result['solve_time_s'] * 1e3:.0f} ms"
    )
    col = summary["collision"]
    for name in ("check", "verify"):
        c = col[name]
        own = ">= " if c["self_clearance_is_bound"] else ""
        print(
            f"reach posture ({name}): {c['status']}, room clearance "
            f"{c['env_clearance_m']:.3f} m, self clearance {own}{c['self_clearance_m']:.3f} m "
            f"(margin {c['margin_m']} m), {len(c['contacts'])} contacts"
        )
    p = col["path"]
    print(
        f"straight motion to the reach posture: {p['status']}, {p['n_checked']} steps, "
        f"least room clearance {p['min_env_clearance_m']:.3f} m"
        + (f" ({p['reason']})" if p["reason"] else "")
    )
    for w in col["check"].get("warnings", []):
        print(f"demo: warning: {w}", file=sys.stderr)
    print(f"wrote {summary['html']} and {Path(summary['html']).with_name('demo.json')}")
    return 0 if summary["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
