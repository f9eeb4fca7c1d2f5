"""``flexdrake ik``: spline IK for one tcp target or a CSV of them."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import click

from flexdrake.cli import emit, warn
from flexdrake.errors import InputError
from flexdrake.ik.config import N_CONTROLLERS, IkConfig

_D = IkConfig()
_LO, _HI = N_CONTROLLERS


@dataclass
class IkRun:
    """What one ``flexdrake ik`` run asks (None: keep the IkConfig / file value).

    targets : (n, 3) float, metres; approaches : list of (3,) or None per target
    """

    targets: list = field(default_factory=list)
    approaches: list | None = None
    ik: IkConfig = field(default_factory=IkConfig)
    spec_path: str | None = None
    base_xy_m: tuple | None = None
    base_yaw_deg: float = 0.0
    env_files: list = field(default_factory=list)
    unit: str = "m"
    progress: bool = False


@dataclass
class IkRunResult:
    """robot : the Robot built for the run; results : IkResult per target, in order."""

    robot: object
    results: list


def run(*, config: IkRun) -> IkRunResult:
    """Build the robot (and the world of ``env_files``), solve every target."""
    from flexdrake.ik.batch import base_seed, solve_targets
    from flexdrake.robot import build, load_spec

    robot = build(load_spec(config.spec_path))
    world = None
    if config.env_files:
        from flexdrake.world import build_world

        world = build_world(robot, [str(f) for f in config.env_files], unit=config.unit)
    q_seed = None
    if config.base_xy_m is not None or config.base_yaw_deg:
        xy = config.base_xy_m if config.base_xy_m is not None else (0.0, 0.0)
        q_seed = base_seed(robot, (xy[0], xy[1], math.radians(config.base_yaw_deg)))
    results = solve_targets(
        robot,
        config.targets,
        approach=config.approaches,
        q_seed=q_seed,
        config=config.ik,
        world=world,
        progress=config.progress,
    )
    return IkRunResult(robot, results)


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
    "--out",
    "-o",
    "out_csv",
    type=click.Path(dir_okay=False),
    default=None,
    help="Write the ok postures as a CSV, one column per position name (what "
    "`flexdrake collide --configs` reads). Overwrites an existing file.",
)
@click.option(
    "--approach", nargs=3, type=float, default=None, help="Gripper axis direction AX AY AZ."
)
@click.option(
    "--approach-tol-deg",
    type=float,
    default=None,
    show_default=f"{_D.approach_tol_deg}",
    help="Approach tolerance, degrees.",
)
@click.option("--move-base", is_flag=True, default=False, help="Also move the crawler.")
@click.option(
    "--base",
    nargs=2,
    type=float,
    default=None,
    show_default="0 0",
    help="Crawler position X Y, metres (fixed unless --move-base).",
)
@click.option("--base-yaw-deg", type=float, default=0.0, help="Crawler yaw, degrees.")
@click.option(
    "--solver",
    type=click.Choice(["snopt", "ipopt"]),
    default=None,
    show_default=_D.solver,
    help="Solver of every attempt but the last (the fallback's).",
)
@click.option(
    "--controllers",
    type=click.IntRange(_LO, _HI),
    default=None,
    show_default=f"{_D.n_controllers}",
    help=f"Curve control points ({_LO}..{_HI}).",
)
@click.option(
    "--env",
    "env_files",
    multiple=True,
    type=click.Path(),
    help="Environment file (mesh or scan, as `collide --env`); repeatable. The postures must "
    "be free in it.",
)
@click.option("--unit", default="m", help="Length unit of the --env files (m, mm, cm, ft, in).")
@click.option(
    "--spec",
    "spec_path",
    type=click.Path(dir_okay=False),
    default=None,
    show_default="models/flexarm.yaml",
    help="Robot spec YAML.",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="IkConfig YAML (free_joints, n_controllers, solver, ...); flags override it.",
)
@click.option("--json", "as_json", is_flag=True, default=False, help="JSON on stdout.")
def cli(
    target,
    targets_csv,
    out_csv,
    approach,
    approach_tol_deg,
    move_base,
    base,
    base_yaw_deg,
    solver,
    controllers,
    env_files,
    unit,
    spec_path,
    config_path,
    as_json,
):
    """Pose the arm on a curve so that the tcp reaches TARGET (or every row of --targets).

    Exit code 0 when every target is ok, 1 when one is not (unreachable, colliding, failed),
    2 on bad input."""
    import sys

    from flexdrake.config import load_typed, write_atomic
    from flexdrake.ik.batch import postures_csv, read_targets_csv

    if (target is None) == (targets_csv is None):
        raise InputError("ik: give exactly one of --target X Y Z or --targets FILE.csv")
    if target is not None:
        targets, approaches = [list(target)], None
    else:
        targets, approaches = read_targets_csv(targets_csv, with_approach=True, warn=warn)
        if approach is not None:  # --approach applies to rows without their own
            approaches = [a if a is not None else list(approach) for a in approaches]
    if approaches is None:
        approaches = list(approach) if approach is not None else None
    cfg = load_typed(IkConfig, filename=config_path) if config_path else IkConfig()
    if move_base:
        cfg.move_base = True
    if approach_tol_deg is not None:
        cfg.approach_tol_deg = approach_tol_deg
    if solver is not None:
        cfg.solver = solver
    if controllers is not None:
        cfg.n_controllers = controllers
    cfg.validate()
    job = IkRun(
        targets=targets,
        approaches=approaches,
        ik=cfg,
        spec_path=spec_path,
        base_xy_m=tuple(base) if base is not None else None,
        base_yaw_deg=base_yaw_deg,
        env_files=list(env_files),
        unit=unit,
        progress=not as_json and targets_csv is not None and sys.stderr.isatty(),
    )
    done = run(config=job)
    results = done.results
    if out_csv is not None:
        write_atomic(out_csv, postures_csv(done.robot, results))
        n_bad = sum(not r.success for r in results)
        if n_bad:
            warn(f"{out_csv}: {n_bad} of {len(results)} target(s) not ok: not written")
    dicts = []
    for r, p in zip(results, targets, strict=True):
        d = r.to_dict()
        d["target_p_W"] = [float(v) for v in p]
        dicts.append(d)
    if as_json:
        payload = dicts if targets_csv is not None else dicts[0]
        emit(json.dumps(payload, indent=1))
    else:
        for d in dicts:
            x, y, z = d["target_p_W"]
            line = (
                f"target ({x:.3f}, {y:.3f}, {z:.3f}) m: {d['status']}, tcp error "
                f"{d['tcp_error_m'] * 1e3:.3f} mm, curve fit {_mm(d['curve_fit_rms_m'])} mm, "
                f"{d['solve_time_s'] * 1e3:.0f} ms"
            )
            if d["reason"]:
                line += f" ({d['reason']})"
            emit(line)
            if d["status"] == "ok" and len(dicts) == 1:
                angular = done.robot.angular_mask()
                for (name, v), ang in zip(d["q"].items(), angular, strict=True):
                    if ang:
                        emit(f"  {name:14s} {math.degrees(v): 10.4f} deg")
                    else:
                        emit(f"  {name:14s} {v: 10.6f} m")
    return 0 if all(r.success for r in results) else 1


def _mm(v):
    return "n/a" if v is None else f"{v * 1e3:.3f}"
