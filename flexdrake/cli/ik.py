"""``flexdrake ik``: spline IK for one tcp target or a CSV of them."""

from __future__ import annotations

import json
import math

import click

from flexdrake.cli import emit
from flexdrake.errors import InputError


@click.command("ik")
@click.option("--target", nargs=3, type=float, default=None, help="tcp target X Y Z, metres.")
@click.option(
    "--targets",
    "targets_csv",
    type=click.Path(dir_okay=False),
    default=None,
    help="CSV with columns x, y, z (metres) and optionally ax, ay, az: one solve per row.",
)
@click.option(
    "--approach", nargs=3, type=float, default=None, help="Gripper axis direction AX AY AZ."
)
@click.option("--approach-tol-deg", type=float, default=None, help="Approach tolerance, degrees.")
@click.option("--move-base", is_flag=True, help="Also move the crawler and turn1.")
@click.option(
    "--base", nargs=2, type=float, default=None, help="Crawler position X Y, metres (fixed)."
)
@click.option("--base-yaw-deg", type=float, default=0.0, help="Crawler yaw, degrees.")
@click.option("--solver", type=click.Choice(["snopt", "ipopt"]), default=None)
@click.option("--controllers", type=int, default=None, help="Curve control points (3..5).")
@click.option("--spec", "spec_path", type=click.Path(dir_okay=False), default=None)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="IkConfig YAML (free_joints, n_controllers, solver, ...); flags override it.",
)
@click.option("--json", "as_json", is_flag=True, help="JSON on stdout.")
def cli(
    target,
    targets_csv,
    approach,
    approach_tol_deg,
    move_base,
    base,
    base_yaw_deg,
    solver,
    controllers,
    spec_path,
    config_path,
    as_json,
):
    """Pose the arm on a curve so that the tcp reaches TARGET (or every row of --targets)."""
    from flexdrake.config import load_typed
    from flexdrake.ik import IkConfig
    from flexdrake.ik.batch import base_seed, read_targets_csv, solve_targets
    from flexdrake.robot import build, load_spec

    if (target is None) == (targets_csv is None):
        raise InputError("ik: give exactly one of --target X Y Z or --targets FILE.csv")
    if target is not None:
        targets, approaches = [list(target)], None
    else:
        targets, approaches = read_targets_csv(targets_csv, with_approach=True)
        if approach is not None:  # --approach applies to rows without their own
            approaches = [a if a is not None else list(approach) for a in approaches]
    cfg = load_typed(IkConfig, filename=config_path) if config_path else IkConfig()
    if move_base:
        cfg.move_base = True
    if approach_tol_deg is not None:
        cfg.approach_tol_deg = approach_tol_deg
    if solver is not None:
        cfg.solver = solver
    if controllers is not None:
        cfg.n_controllers = controllers
    robot = build(load_spec(spec_path))
    q_seed = None
    if base is not None or base_yaw_deg:
        xy = base if base is not None else (0.0, 0.0)
        q_seed = base_seed(robot, (xy[0], xy[1], math.radians(base_yaw_deg)))
    if approaches is None:
        approaches = approach
    results = solve_targets(robot, targets, approach=approaches, q_seed=q_seed, config=cfg)
    if as_json:
        payload = results if targets_csv is not None else results[0]
        emit(json.dumps(payload, indent=1))
        return
    for r in results:
        x, y, z = r["target_p_W"]
        line = (
            f"target ({x:.3f}, {y:.3f}, {z:.3f}) m: {r['status']}, tcp error "
            f"{r['tcp_error_m'] * 1e3:.3f} mm, curve fit {_mm(r['curve_fit_rms_m'])} mm, "
            f"{r['solve_time_s'] * 1e3:.0f} ms"
        )
        if r["status"] == "unreachable":
            line += f", {r['remaining_distance_m']:.3f} m short"
        elif r["reason"]:
            line += f" ({r['reason']})"
        emit(line)
        if r["status"] == "solved" and len(results) == 1:
            for name, v in r["q"].items():
                emit(f"  {name:14s} {v: .6f}")


def _mm(v):
    return "n/a" if v is None else f"{v * 1e3:.3f}"
