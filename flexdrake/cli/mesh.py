"""``flexdrake mesh``: mesh point clouds into an environment mesh (thin wrapper over
:func:`flexdrake.environment.mesh_cloud`)."""

from __future__ import annotations

import json
from pathlib import Path

import click

from flexdrake.cli import emit
from flexdrake.environment.config import MeshConfig

_DEFAULTS = MeshConfig()
OUT_SUFFIXES = (".ply", ".obj", ".stl", ".glb", ".off")


@click.command("mesh")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output mesh (.ply, .obj, .stl, .glb, .off), written atomically.",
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
@click.option("--face-budget", type=int, default=0, help="Most faces (0: the preset's).")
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
@click.option("--unit", default="m", show_default=True, help="Unit of the input coordinates.")
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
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
    unit,
    as_json,
):
    """Mesh the point clouds INPUT... (E57, LAS/LAZ, PLY, PCD, XYZ/PTS) into one mesh."""
    from flexdrake import scans
    from flexdrake.config import write_atomic
    from flexdrake.environment import mesh_cloud
    from flexdrake.errors import InputError, SpecError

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
    ).validated()
    clouds = [scans.read(path, unit=unit) for path in inputs]
    result = mesh_cloud(clouds, method=method, config=config)
    if result.status != "ok":
        raise InputError(f"mesh: {result.reason}")
    write_atomic(out, result.mesh.export(file_type=out.suffix.lower().lstrip(".")))
    stats = {**result.stats, "out": str(out), "status": result.status}
    if as_json:
        emit(json.dumps(stats, indent=2, default=float))
        return
    t = stats["timings_s"]
    emit(
        f"{out}: {stats['faces']} faces, {stats['vertices']} vertices from "
        f"{stats['n_points_used']} of {stats['n_points_in']} points ({method}); "
        f"faces before merge {stats['faces_before_merge']}"
    )
    if "deviation_mean_m" in stats:
        emit(
            f"deviation of the points from the mesh: mean {stats['deviation_mean_m']:.4f} m, "
            f"p99 {stats['deviation_p99_m']:.4f} m, max {stats['deviation_max_m']:.4f} m"
        )
    emit(
        "timings: "
        + ", ".join(f"{k} {v:.2f} s" for k, v in t.items())
        + f"; total {stats['total_s']:.2f} s"
    )
