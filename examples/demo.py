"""The main job (``make demo``): build the robot, pose it, and write a Meshcat HTML replay and a
JSON summary into ``results/``. Later stages (IK, collision, planning) extend it.

    .venv/bin/python examples/demo.py [--config examples/demo.yaml] [--out-dir results]
"""

import argparse
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


@dataclass
class DemoConfig:
    spec: str = ""  # robot spec YAML; empty = models/flexarm.yaml
    out_dir: str = "results"
    # A reach posture typed by a person: degrees for angles, metres for the rest.
    pose_deg: dict[str, float] = field(
        default_factory=lambda: {
            "swing1": 5.0,
            "swing2": 10.0,
            "arm0_qy": 5.0,
            "arm1_qy": 5.0,
            "arm2_qy": 5.0,
            "arm3_qy": 5.0,
            "arm2_qx": -10.0,
            "arm3_qx": -10.0,
            "swing3": 15.0,
        }
    )
    pose_m: dict[str, float] = field(default_factory=lambda: {"grip": 0.15})
    motion_s: float = 6.0  # duration of the recorded straight -> pose motion


def run(*, config: DemoConfig) -> dict:
    from flexdrake.config import write_atomic
    from flexdrake.robot import build, load_spec
    from flexdrake.viz.meshcat_scene import add_marker, robot_view, start_meshcat, write_html

    t0 = time.perf_counter()
    spec = load_spec(config.spec or None)
    robot = build(spec)
    q0 = robot.q_default()
    values = {k: np.radians(v) for k, v in config.pose_deg.items()} | dict(config.pose_m)
    q1 = robot.q_from_dict(values)
    if not robot.within_limits(q1):
        raise SystemExit("demo: the configured pose is outside the joint limits")
    p_tcp = robot.p_WTcp(q1)

    meshcat = start_meshcat()
    view = robot_view(spec, meshcat)
    times = np.linspace(0.0, config.motion_s, 61)
    Q = q0 + (times / config.motion_s)[:, None] * (q1 - q0)
    view.record(times, Q)
    add_marker(meshcat, "/tcp", p_tcp, 0.03, (0.1, 0.8, 0.2, 1.0))
    out = REPO / config.out_dir if not Path(config.out_dir).is_absolute() else Path(config.out_dir)
    html = write_html(meshcat, out / "demo.html")
    summary = {
        "robot": spec.name,
        "nq": robot.nq,
        "position_names": robot.position_names,
        "arm_length_m": spec.arm.length,
        "tcp_at_zero_m": robot.p_WTcp(q0).tolist(),
        "pose": robot.q_to_dict(q1),
        "tcp_at_pose_m": p_tcp.tolist(),
        "html": str(html),
        "elapsed_s": round(time.perf_counter() - t0, 3),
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
    print(json.dumps({k: summary[k] for k in ("tcp_at_zero_m", "tcp_at_pose_m", "html")}, indent=2))
    print(f"wrote {summary['html']} and {Path(summary['html']).with_name('demo.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
