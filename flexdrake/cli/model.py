"""``flexdrake model``: info, show, export."""

from __future__ import annotations

import json
import time

import click
import numpy as np

from flexdrake.cli import emit, note


def model_info(spec_path=None) -> dict:
    """The joint table, the arm's straight length and the tcp at q = 0 (SI units)."""
    from flexdrake.robot import build, load_spec

    spec = load_spec(spec_path)
    robot = build(spec)
    return {
        "model": spec.name,
        "joints": [j.to_json() for j in robot.joints],
        "arm_length_m": float(spec.arm.length),
        "tcp_at_zero_m": robot.p_WTcp(robot.q_default()).tolist(),
        "parts": {
            p.name: {
                "positions": [n for n, _ in p.positions],
                "signs": [s for _, s in p.positions],
                "kind": p.kind,
                "unit": p.unit,
            }
            for p in robot.parts.values()
        },
    }


@click.group()
def cli():
    """Inspect the robot model."""


@cli.command()
@click.option("--spec", "spec_path", type=click.Path(), default=None,
              help="Robot spec YAML (default: models/flexarm.yaml).")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def info(spec_path, as_json):
    """Every joint: type, limits, rates and the console part that drives it."""
    data = model_info(spec_path)
    if as_json:
        emit(json.dumps(data, indent=2))
        return 0
    emit(f"{'joint':<10} {'type':<10} {'position':<12} {'lower':>9} {'upper':>9} {'rate':>8}  part")
    for j in data["joints"]:
        unit_rad = j["type"] in ("revolute", "universal")
        for k, name in enumerate(j["positions"]):
            ang = unit_rad or name.endswith("qz")
            conv = np.degrees if ang else (lambda v: v)
            lo = "-inf" if j["lower"][k] is None else f"{conv(j['lower'][k]):.2f}"
            hi = "inf" if j["upper"][k] is None else f"{conv(j['upper'][k]):.2f}"
            unit = "deg" if ang else "m"
            emit(
                f"{j['name']:<10} {j['type']:<10} {name:<12} {lo:>9} {hi:>9} "
                f"{conv(j['rate'][k]):>6.3f}{unit}/s  {j['part'][k]}"
            )
    emit(f"arm straight length: {data['arm_length_m']:.3f} m")
    x, y, z = data["tcp_at_zero_m"]
    emit(f"tcp at q = 0: ({x:.3f}, {y:.3f}, {z:.3f}) m")
    return 0


@cli.command()
@click.option("--spec", "spec_path", type=click.Path(), default=None,
              help="Robot spec YAML (default: models/flexarm.yaml).")  # fmt: skip
@click.option("--out-dir", type=click.Path(), default=None, help="Default: models/.")
@click.option("--json", "as_json", is_flag=True, help="Print the written paths as JSON.")
def export(spec_path, out_dir, as_json):
    """Write the SDFormat and URDF files generated from the spec (replacing existing files,
    except read-only ones)."""
    from pathlib import Path

    from flexdrake.config import write_atomic
    from flexdrake.robot import MODELS_DIR, generate_sdf, generate_urdf, load_spec

    spec = load_spec(spec_path)
    out = Path(out_dir) if out_dir else MODELS_DIR
    src = "models/flexarm.yaml" if spec_path is None else str(spec_path)
    files = [
        (out / f"{spec.name}.sdf", generate_sdf(spec, source=src)),
        (out / f"{spec.name}.urdf", generate_urdf(spec)),
    ]
    for path, text in files:
        write_atomic(path, text)
        if not as_json:
            emit(f"wrote {path}")
    if as_json:
        emit(json.dumps({"status": "ok", "reason": "", "files": [str(p) for p, _ in files]}))
    return 0


@cli.command()
@click.option("--spec", "spec_path", type=click.Path(), default=None,
              help="Robot spec YAML (default: models/flexarm.yaml).")  # fmt: skip
@click.option("--port", type=int, default=None, help="Meshcat port (default: a free one).")
@click.option(
    "--duration",
    type=float,
    default=float("inf"),
    help="Seconds to keep serving (default: until Ctrl-C).",
)
def show(spec_path, port, duration):
    """Open the robot in Meshcat with a slider for each console operation part."""
    from flexdrake.robot import build, load_spec
    from flexdrake.viz.meshcat_scene import robot_view, start_meshcat

    spec = load_spec(spec_path)
    robot = build(spec)
    meshcat = start_meshcat(port)
    view = robot_view(robot, meshcat)
    q0 = robot.q_default()
    view.show(q0)
    camera, target = default_camera(view)
    meshcat.SetCameraPose(camera, target)
    sliders = part_sliders(robot)
    for name, (lo, hi, step) in sliders.items():
        meshcat.AddSlider(name, lo, hi, step, 0.0)
    note(f"Meshcat: {meshcat.web_url()}  (Ctrl-C to stop)")
    end = time.monotonic() + duration
    while time.monotonic() < end:
        values = {n: meshcat.GetSliderValue(n) for n in sliders}
        view.show(q_from_parts(robot, values, q0))
        time.sleep(0.05)
    return 0


def robot_bounds(view) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) metres: the box of every body origin at the view's current
    configuration, in world (pad it by the bodies' size)."""
    from pydrake.multibody.tree import BodyIndex

    plant, ctx = view.robot.plant, view.robot.plant_context
    world = plant.world_body().index()
    points = [
        plant.EvalBodyPoseInWorld(ctx, plant.get_body(BodyIndex(i))).translation()
        for i in range(plant.num_bodies())
        if BodyIndex(i) != world
    ]
    pts = np.array(points) if points else np.zeros((1, 3))
    return pts.min(axis=0), pts.max(axis=0)


def default_camera(view, fov_deg: float = 75.0, margin_m: float = 0.6):
    """(camera p_WC (3,), target p_WT (3,)) metres: looking at the robot's box (padded by
    ``margin_m``) from the front-left and above, far enough that the whole robot fits in
    Meshcat's vertical field of view ``fov_deg``."""
    lo, hi = robot_bounds(view)
    lo = lo - margin_m
    hi = hi + margin_m
    lo[2] = min(lo[2], 0.0)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    distance = radius / np.tan(np.radians(fov_deg) / 2.0)
    direction = np.array([0.35, -1.0, 0.45])
    direction /= np.linalg.norm(direction)
    return centre + distance * direction, centre


def part_sliders(robot) -> dict[str, tuple[float, float, float]]:
    """Slider ranges per operation part: paired directions (bend_up/bend_down) run 0..limit."""
    out = {}
    for part in robot.parts.values():
        i = robot.index(part.positions[0][0])
        lo, hi = robot.q_lower[i], robot.q_upper[i]
        if part.kind == "heading":
            lo, hi = -3.0, 3.0
        elif part.name.startswith("bend_"):
            lo, hi = 0.0, float(max(abs(lo), abs(hi)))
        elif part.name == "crawler_turn":
            lo, hi = -np.pi, np.pi
        elif part.name == "grip":
            lo, hi = -hi, -lo
        out[part.name] = (float(lo), float(hi), 0.005)
    return out


def q_from_parts(robot, values: dict[str, float], q0) -> np.ndarray:
    """q (nq,) from operation-part strokes, each applied with its sign from the parts table."""
    q = np.array(q0, float)
    yaw = q[robot.index("crawler_qz")] + values.get("crawler_turn", 0.0)
    for name, value in values.items():
        part = robot.parts[name]
        if part.kind == "heading":
            q[robot.index("crawler_x")] += value * np.cos(yaw)
            q[robot.index("crawler_y")] += value * np.sin(yaw)
            continue
        for pos, sign in part.positions:
            q[robot.index(pos)] += sign * value
    return np.clip(q, robot.q_lower, robot.q_upper)
