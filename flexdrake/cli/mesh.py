"""``flexdrake mesh``: mesh point clouds into an environment mesh (thin wrapper over
:func:`flexdrake.environment.mesh_cloud`), after putting them into the robot's frame
(``--unit``, ``--level-floor``, ``--transform``, ``--crop``; :mod:`flexdrake.scans.placement`).

A cloud whose extent is implausible for its unit (a millimetre scan read as metres) stops the
command with one line naming the likely unit, unless ``--force``. Exit codes: 0 meshed, 1 the
mesher made no face (nothing written), 2 bad input or usage."""

from __future__ import annotations

import json
from pathlib import Path

import click

from flexdrake.cli import emit
from flexdrake.cli.scan import placement_from_options, placement_options
from flexdrake.environment.config import MeshConfig

_DEFAULTS = MeshConfig()
OUT_SUFFIXES = (".ply", ".obj", ".stl", ".glb", ".off")


@click.command("mesh")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output mesh (.ply, .obj, .stl, .off; .glb: an environment recording the placement "
    "applied), written atomically; an existing file is replaced (unless read-only).",
)
@click.option(
    "--method", type=click.Choice(["paper", "poisson", "bpa"]), default="paper", show_default=True
)
@click.option(
    "--preset",
    type=click.Choice(["pc", "mobile"]),
    default=_DEFAULTS.preset,
    show_default=True,
    help="pc: <= 1e6 vertices; mobile: <= 1e5.",
)
@click.option(
    "--ks",
    type=int,
    default=_DEFAULTS.ks,
    show_default=True,
    help="Nearest neighbours per point, 10..1000.",
)
@click.option(
    "--theta-t-min-deg",
    type=float,
    default=_DEFAULTS.theta_t_min_deg,
    show_default=True,
    help="Smallest triangle angle.",
)
@click.option(
    "--theta-t-max-deg",
    type=float,
    default=_DEFAULTS.theta_t_max_deg,
    show_default=True,
    help="Largest triangle angle.",
)
@click.option(
    "--theta-n-max-deg",
    type=float,
    default=_DEFAULTS.theta_n_max_deg,
    show_default=True,
    help="Faces whose normals differ by less are merged.",
)
@click.option(
    "--target-points",
    type=int,
    default=_DEFAULTS.target_points,
    show_default=True,
    help="Voxel-subsample to about this many points.",
)
@click.option(
    "--face-budget",
    type=int,
    default=_DEFAULTS.face_budget,
    show_default=True,
    help="Most faces (0: the preset's).",
)
@click.option("--no-merge", is_flag=True, help="Skip the planar merge stage.")
@click.option(
    "--neighbours",
    type=click.Choice(["auto", "kdtree", "grid"]),
    default="auto",
    show_default=True,
    help="Neighbour search; grid: a single structured scan's row/column grid.",
)
@click.option(
    "--mend-rounds",
    type=int,
    default=_DEFAULTS.mend_rounds,
    show_default=True,
    help="Rounds of mending out-of-bounds triangles by dropping the point that forces them.",
)
@click.option(
    "--fill-gap",
    type=float,
    default=_DEFAULTS.fill_gap,
    show_default=True,
    help="Close holes up to this many times the local point spacing (0: no fill stage).",
)
@click.option(
    "--fill-max-m",
    type=float,
    default=_DEFAULTS.fill_max_m,
    show_default=True,
    help="No face the fill stage adds is longer than this (metres; 0: no cap).",
)
@click.option(
    "--shadow-max-m",
    type=float,
    default=_DEFAULTS.shadow_max_m,
    show_default=True,
    help="Close holes up to this wide (metres) that no scanner ray crosses: shadows behind "
    "pipes, the unseen backs of pipes (0: no shadow stage).",
)
@placement_options
@click.option(
    "--force",
    is_flag=True,
    help="Mesh even when a cloud's extent is implausible for --unit (a warning, not an error).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON (stdout).")
def cli(
    inputs,
    out,
    method,
    preset,
    ks,
    theta_t_min_deg,
    theta_t_max_deg,
    theta_n_max_deg,
    target_points,
    face_budget,
    no_merge,
    neighbours,
    mend_rounds,
    fill_gap,
    fill_max_m,
    shadow_max_m,
    unit,
    level_floor,
    transform,
    transform_file,
    crop,
    force,
    as_json,
):
    """Mesh the point clouds INPUT... (E57, LAS/LAZ, PLY, PCD, XYZ/PTS) into one mesh."""
    from flexdrake.errors import SpecError

    out = Path(out)
    if out.suffix.lower() not in OUT_SUFFIXES:
        raise SpecError(f"--out {out}: expected one of {', '.join(OUT_SUFFIXES)}")
    config = MeshConfig(
        ks=ks,
        theta_t_min_deg=theta_t_min_deg,
        theta_t_max_deg=theta_t_max_deg,
        theta_n_max_deg=theta_n_max_deg,
        target_points=target_points,
        preset=preset,
        face_budget=face_budget,
        merge=not no_merge,
        neighbours=neighbours,
        mend_rounds=mend_rounds,
        fill_gap=fill_gap,
        fill_max_m=fill_max_m,
        shadow_max_m=shadow_max_m,
    )
    config.validate()
    placement = placement_from_options(unit, level_floor, transform, transform_file, crop)
    return run(
        inputs=inputs, out=out, method=method, config=config, placement=placement,
        force=force, as_json=as_json,
    )  # fmt: skip


def read_inputs(inputs, placement, force: bool = False):
    """Every scan of the files ``inputs`` in ``placement.unit``, placed with one transform
    (the floor found on their union). Returns (clouds, X_applied (4, 4), info or None).

    An implausible extent for the unit (:class:`flexdrake.scans.units.ExtentWarning`) raises
    :class:`InputError` naming the file and the likely unit, unless ``force`` (then it stays a
    warning)."""
    import dataclasses
    import warnings

    import numpy as np

    from flexdrake import scans
    from flexdrake.errors import InputError
    from flexdrake.scans.placement import apply_placement_many
    from flexdrake.scans.units import ExtentWarning

    clouds = []
    for path in inputs:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            clouds += scans.read_scans(path, unit=placement.unit)
        for w in caught:
            if issubclass(w.category, ExtentWarning) and not force:
                raise InputError(
                    f"{w.message}; pass --unit (m, mm, cm, ft, in) for the file's unit, or "
                    "--force to mesh it as it is"
                )
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    rest = dataclasses.replace(placement, unit="m")
    if rest.is_identity:
        return clouds, np.eye(4), None
    clouds, X, info = apply_placement_many(clouds, rest)
    info["unit"], info["unit_scale"] = placement.unit, scans.unit_scale(placement.unit)
    return clouds, X, info


def run(*, inputs, out, method="paper", config=None, placement=None, force=False, as_json=False):
    """Read, place and mesh ``inputs``; write ``out``; print the result (a summary, or JSON:
    ``status``, ``reason``, the mesher's figures, ``out``, ``placement`` with ``X_applied``).
    Returns the exit code: 0 meshed, 1 no face could be made (nothing written)."""
    from flexdrake.config import write_atomic
    from flexdrake.environment import Environment, mesh_cloud
    from flexdrake.results import jsonable
    from flexdrake.scans.placement import Placement

    out = Path(out)
    placement = placement or Placement()
    clouds, X, info = read_inputs(inputs, placement, force)
    result = mesh_cloud(clouds, method=method, config=config)
    report = result.to_dict()
    report["out"] = str(out) if result.ok else None
    report["placement"] = None if info is None else {**info, "X_applied": X.tolist()}
    if result.ok:
        if out.suffix.lower() == ".glb":
            env = Environment()
            env.add_mesh(out.stem, result.mesh, kind="scan", source="+".join(map(str, inputs)))
            part = env[out.stem]
            part.X_applied, part.placement = X, dict(info or {})
            env.save(out)
        else:
            write_atomic(out, result.mesh.export(file_type=out.suffix.lower().lstrip(".")))
    if as_json:
        emit(json.dumps(jsonable(report), indent=2))
        return result.exit_code
    if not result.ok:
        click.echo(f"flexdrake: mesh: {result.status}: {result.reason} (nothing written)", err=True)
        return result.exit_code
    stats = result.stats
    t = stats["timings_s"]
    emit(
        f"{out}: {stats['faces']} faces, {stats['vertices']} vertices from "
        f"{stats['n_points_used']} of {stats['n_points_in']} points ({method}); "
        f"faces before merge {stats['faces_before_merge']}"
    )
    if "fill_faces" in stats:
        emit(
            f"fill: {stats.get('relaxed_faces', 0)} faces from spare proposals, "
            f"{stats['stitch_faces']} across creases, {stats['holes_filled']} of "
            f"{stats['holes']} small holes closed (widest {stats['fill_diameter_max_m']:.3f} m)"
        )
    if "deviation_mean_m" in stats:
        emit(
            f"deviation of the points from the mesh: mean {stats['deviation_mean_m']:.4f} m, "
            f"p99 {stats['deviation_p99_m']:.4f} m, max {stats['deviation_max_m']:.4f} m"
        )
    if info is not None:
        floor = info.get("floor_height_m")
        emit(
            "placement: "
            + (f"floor found at z = {floor:.3f} m and levelled; " if floor is not None else "")
            + f"X_applied translation {[round(v, 3) for v in X[:3, 3].tolist()]} m"
            + (f"; cropped out {info['cropped_out']} points" if info.get("crop") else "")
        )
    emit(
        "timings: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in t.items())
        + f"; total {stats['total_s']:.2f} s"
    )
    return 0
