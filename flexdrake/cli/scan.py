"""``flexdrake scan``: inspect, convert, merge and simulate laser scans, and put them into the
robot's frame (``--unit``, ``--level-floor``, ``--transform``, ``--crop``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from flexdrake.cli import emit, warn
from flexdrake.scans.units import UNITS

_UNIT = click.option(
    "--unit",
    default="m",
    type=click.Choice(list(UNITS)),
    help="Length unit of the input file(s).",
)
_JSON = click.option("--json", "as_json", is_flag=True, help="Print JSON to stdout.")


def placement_options(f):
    """``--unit``, ``--level-floor``, ``--transform``, ``--transform-file`` and ``--crop``
    (the fields of :class:`flexdrake.scans.placement.Placement`); any command reading scans
    can reuse them and build the placement with :func:`placement_from_options`."""
    for option in reversed(
        [
            _UNIT,
            click.option(
                "--level-floor",
                is_flag=True,
                help="Find the floor (RANSAC plane), rotate it level and move it to z = 0.",
            ),
            click.option(
                "--transform",
                nargs=4,
                type=float,
                default=None,
                metavar="X Y Z YAW_DEG",
                help="Then move the scan: a yaw about +z (degrees), then a shift (metres) "
                "[default: none].",
            ),
            click.option(
                "--transform-file",
                type=click.Path(path_type=Path),
                default=None,
                help="Like --transform, a 4x4 rigid matrix (text, 4 rows of 4 numbers) "
                "[default: none].",
            ),
            click.option(
                "--crop",
                nargs=6,
                type=float,
                default=None,
                metavar="X0 Y0 Z0 X1 Y1 Z1",
                help="Then keep only this box (metres, in the placed frame) [default: all].",
            ),
        ]
    ):
        f = option(f)
    return f


def placement_from_options(unit="m", level_floor=False, transform=None, transform_file=None,
                           crop=None):  # fmt: skip
    """The validated :class:`Placement` of the options of :func:`placement_options`."""
    from flexdrake.errors import InputError
    from flexdrake.scans.placement import Placement, read_transform_file

    if transform and transform_file is not None:
        raise InputError("give --transform or --transform-file, not both")
    values = list(transform) if transform else []
    if transform_file is not None:
        values = read_transform_file(transform_file)
    return Placement(
        unit=unit, level_floor=bool(level_floor), transform=values, crop=list(crop or [])
    ).validate()


def _round(a, nd=4):
    return None if a is None else [round(float(x), nd) for x in a]


def _floor_summary(points) -> dict:
    from flexdrake.errors import ScanError
    from flexdrake.scans.placement import find_floor_plane

    try:
        floor = find_floor_plane(points)
    except ScanError as exc:
        return {"found": False, "reason": str(exc)}
    return {
        "found": True,
        "height_m": round(floor.height_m, 4),
        "tilt_deg": round(floor.tilt_deg, 3),
        "inlier_fraction": round(floor.inlier_fraction, 4),
        "plane": _round(floor.plane, 6),
    }


def scan_summary(path, unit: str = "m", placement=None, floor: bool = True) -> dict:
    """Per-scan point count, bounds, extent, scanner position and fields of a scan file, the
    placement applied (if any) and the floor found (height in the output frame, metres)."""
    import numpy as np

    from flexdrake.results import jsonable
    from flexdrake.scans.placement import Placement

    placement = placement or Placement(unit=unit)
    clouds, applied = _read_placed_scans(path, placement)
    rows = []
    for i, c in enumerate(clouds):
        lo, hi = c.points.min(axis=0), c.points.max(axis=0)
        rows.append(
            {
                "index": i,
                "source": c.source,
                "points": len(c),
                "dropped_invalid": c.dropped,
                "min_m": _round(lo),
                "max_m": _round(hi),
                "extent_m": _round(hi - lo),
                "scanner_position_m": _round(c.scanner_position_W),
                "grid_shape": None if c.grid_shape is None else list(c.grid_shape),
                "fields": c.fields(),
            }
        )
    out = {
        "file": str(path),
        "unit": placement.unit,
        "scans": rows,
        "total_points": sum(r["points"] for r in rows),
        "dropped_invalid": sum(r["dropped_invalid"] for r in rows),
        "placement": None if applied is None else jsonable(applied),
    }
    if floor:
        out["floor"] = _floor_summary(np.concatenate([c.points for c in clouds]))
    return out


@click.group()
def cli():
    """Read, convert, merge and simulate laser scans (E57, LAS/LAZ, PLY, PCD, XYZ/PTS).

    A real scan is in its scanner's frame; --level-floor, --transform and --crop put it
    into the robot's frame (in that order, after --unit). Outputs are replaced when they
    exist (atomically), except read-only files."""


@cli.command()
@click.argument("file", type=click.Path(path_type=Path))
@placement_options
@click.option("--no-floor", is_flag=True, help="Skip the floor search (faster).")
@click.option(
    "--unknown",
    "show_unknown",
    is_flag=True,
    help="Also the fractions of the scans' box known free / occupied / unknown (their rays).",
)
@click.option(
    "--unknown-html",
    type=click.Path(path_type=Path),
    default=None,
    help="Write a Meshcat HTML of the unknown space next to known free space (default: none).",
)
@_JSON
def info(
    file,
    unit,
    level_floor,
    transform,
    transform_file,
    crop,
    no_floor,
    show_unknown,
    unknown_html,
    as_json,
):
    """Per-scan point count, extent, scanner position and fields of FILE, and the height of
    the floor found (RANSAC; in the frame after any placement options)."""
    placement = placement_from_options(unit, level_floor, transform, transform_file, crop)
    summary = scan_summary(file, placement=placement, floor=not no_floor)
    if show_unknown or unknown_html:
        summary["unknown"] = _unknown_summary(file, placement, unknown_html)
    if as_json:
        emit(json.dumps(summary, indent=2))
        return 0
    dropped = (
        f", {summary['dropped_invalid']} NaN/inf dropped" if summary["dropped_invalid"] else ""
    )
    emit(
        f"{summary['file']}: {len(summary['scans'])} scan(s), "
        f"{summary['total_points']} points (unit {summary['unit']}{dropped})"
    )
    for r in summary["scans"]:
        dropped = f" ({r['dropped_invalid']} NaN/inf dropped)" if r["dropped_invalid"] else ""
        emit(f"  [{r['index']}] {r['source']}: {r['points']} points{dropped}")
        emit(f"      extent {r['extent_m']} m, min {r['min_m']} m, max {r['max_m']} m")
        emit(
            f"      scanner position {r['scanner_position_m']} m, grid {r['grid_shape']}, "
            f"fields {', '.join(r['fields']) or '-'}"
        )
    p = summary["placement"]
    if p:
        if p["floor_height_m"] is not None:
            emit(
                f"  levelled: the floor was at {p['floor_height_m']:.3f} m, tilted "
                f"{p['floor_tilt_deg']:.2f} deg; now at z = 0"
            )
        if p["crop"]:
            emit(f"  cropped to {p['crop']} m: {p['cropped_out']} points removed")
    u = summary.get("unknown")
    if u is not None:
        emit(
            f"  rays: of the box {u['region_m']} m, {u['free_fraction']:.1%} known free, "
            f"{u['occupied_fraction']:.1%} occupied, {u['unknown_fraction']:.1%} unknown "
            f"({u['resolution_m']} m voxels)" + (f"; drawn to {u['html']}" if u["html"] else "")
        )
    f = summary.get("floor")
    if f is not None:
        if f["found"]:
            emit(
                f"  floor: z = {f['height_m']:.3f} m (plane offset along its normal), tilt "
                f"{f['tilt_deg']:.2f} deg, {f['inlier_fraction']:.0%} of the points on it"
            )
        else:
            emit(f"  floor: none found ({f['reason']})")
    return 0


def _unknown_summary(path, placement, html) -> dict:
    """Known free / occupied / unknown fractions of the scans' box, from their rays; with
    ``html``, a Meshcat page of the unknown frontier (translucent boxes) and the points."""
    import numpy as np

    from flexdrake.environment import Environment
    from flexdrake.errors import InputError
    from flexdrake.occupancy.map import occupancy_map

    clouds, _ = _read_placed_scans(path, placement)
    env = Environment()
    env.add_rays(clouds)
    occupancy = occupancy_map(env)
    if occupancy is None:
        raise InputError(
            f"{path}: --unknown: no scan keeps its station (nothing to cast rays from)"
        )
    grid = occupancy.grid()
    pts = np.vstack([c.points for c in clouds])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    f = grid.fractions(lo, hi)
    out = {
        "region_m": [*np.round(lo, 3).tolist(), *np.round(hi, 3).tolist()],
        "free_fraction": f["free"],
        "occupied_fraction": f["occupied"],
        "unknown_fraction": f["unknown"],
        "resolution_m": grid.resolution_m,
        "html": None,
    }
    if html is not None:
        from pydrake.geometry import Meshcat

        from flexdrake.config import write_atomic
        from flexdrake.viz.scene import set_points
        from flexdrake.viz.unknown import set_unknown

        meshcat = Meshcat()
        step = max(1, len(pts) // 200_000)
        set_points(meshcat, "/scan", pts[::step], (0.6, 0.6, 0.6, 1.0), 0.01)
        out["unknown_cells_drawn"] = set_unknown(meshcat, grid)
        write_atomic(html, meshcat.StaticHtml())
        out["html"] = str(html)
    return out


def _read_placed_scans(path, placement):
    """Every scan of ``path`` read in ``placement.unit`` and placed (one transform)."""
    import dataclasses

    from flexdrake import scans
    from flexdrake.scans.placement import apply_placement_many

    clouds = scans.read_scans(path, unit=placement.unit)
    rest = dataclasses.replace(placement, unit="m")
    if rest.is_identity:
        return clouds, None
    clouds, _, info_ = apply_placement_many(clouds, rest)
    info_["unit"], info_["unit_scale"] = placement.unit, scans.unit_scale(placement.unit)
    return clouds, info_


@cli.command()
@click.argument("src", type=click.Path(path_type=Path))
@click.argument("dst", type=click.Path(path_type=Path), required=False)
@click.option("-o", "--out", "out", type=click.Path(path_type=Path), default=None,
              help="The output, instead of DST [default: DST].")  # fmt: skip
@placement_options
@_JSON
def convert(src, dst, out, unit, level_floor, transform, transform_file, crop, as_json):
    """Convert SRC to DST (or -o OUT; format by extension; E57 keeps one scan per input
    scan), placed by the placement options. The output is replaced if it exists (unless
    read-only)."""
    from flexdrake import scans
    from flexdrake.errors import InputError
    from flexdrake.results import jsonable

    if (dst is None) == (out is None):
        raise InputError("scan convert: give the output once, as DST or as -o/--out")
    dst = dst if dst is not None else out

    placement = placement_from_options(unit, level_floor, transform, transform_file, crop)
    clouds, applied = _read_placed_scans(src, placement)
    scans.write_scans(dst, clouds)
    summary = {
        "status": "ok",
        "reason": "",
        "out": str(dst),
        "points": sum(len(c) for c in clouds),
        "scans": len(clouds),
        "dropped_invalid": sum(c.dropped for c in clouds),
        "placement": jsonable(applied),
    }
    if as_json:
        emit(json.dumps(summary, indent=2))
    else:
        click.echo(f"wrote {dst}: {summary['points']} points, {len(clouds)} scan(s)", err=True)
    return 0


def _r(v, nd):
    return None if v is None else round(float(v), nd)


@cli.command()
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("-o", "--out", "out", required=True, type=click.Path(path_type=Path),
              help="Merged output (.ply, .pcd, .xyz, .e57); replaced if it exists.")  # fmt: skip
@click.option("--icp", is_flag=True, help="Refine each scan's pose by point-to-plane ICP.")
@click.option(
    "--coarse",
    default="none",
    type=click.Choice(["none", "fpfh"]),
    help="Global registration before ICP (fpfh: FPFH + RANSAC) for unknown poses.",
)
@click.option("--voxel", "voxel_m", default=0.05, type=float, help="ICP voxel, metres.")
@click.option(
    "--min-fitness",
    default=0.3,
    type=click.FloatRange(0.0, 1.0),
    help="A scan whose ICP fitness stays below this is a poor merge (exit code 1).",
)
@placement_options
@_JSON
def merge(inputs, out, icp, coarse, voxel_m, min_fitness, unit, level_floor, transform,
          transform_file, crop, as_json):  # fmt: skip
    """Merge the scans of INPUTS (every scan of every file) into OUT, then place the merged
    cloud by the placement options. Exit code 1 when ICP leaves a scan overlapping poorly."""
    import dataclasses

    from flexdrake import scans
    from flexdrake.results import jsonable
    from flexdrake.scans.placement import apply_placement

    placement = placement_from_options(unit, level_floor, transform, transform_file, crop)
    clouds = [c for path in inputs for c in scans.read_scans(path, unit=placement.unit)]
    result = scans.merge(clouds, icp=icp, voxel_m=voxel_m, coarse=coarse, min_fitness=min_fitness)
    cloud, applied = result.cloud, None
    rest = dataclasses.replace(placement, unit="m")
    if not rest.is_identity:
        cloud, _, applied = apply_placement(cloud, rest)
        applied["unit"] = placement.unit
    per_scan = [
        {
            "source": c.source,
            "fitness_before": _r(fb, 4),
            "fitness_after": _r(fa, 4),
            "rmse_before_m": _r(rb, 5),
            "rmse_after_m": _r(ra, 5),
            "correction": [[round(float(x), 6) for x in row] for row in T],
        }
        for c, fb, fa, rb, ra, T in zip(
            clouds,
            result.fitness_before,
            result.fitness_after,
            result.rmse_before,
            result.rmse_after,
            result.transforms,
            strict=True,
        )
    ]
    report = {
        "status": result.status.value,
        "reason": result.reason,
        "out": str(out),
        "points": len(cloud),
        "refined": result.refined,
        "min_fitness": result.min_fitness,
        "scans": per_scan,
        "placement": jsonable(applied),
    }
    scans.write(out, cloud)  # only once everything above has worked
    if as_json:
        emit(json.dumps(report, indent=2))
    else:
        emit(f"{result.status.value}: {result.reason}; wrote {out} ({len(cloud)} points)")
        for s in per_scan[1:] if icp else []:
            emit(
                f"  {s['source']}: fitness {s['fitness_before']} -> {s['fitness_after']}, "
                f"rmse {s['rmse_before_m']} -> {s['rmse_after_m']} m"
            )
    if not result.ok:
        warn(result.reason)
        return 1
    return 0


@cli.command()
@click.option(
    "--points",
    "n_points",
    type=click.IntRange(min=1),
    default=None,
    help="Total points over all stations, > 0 (default: the config's n_points).",
)
@click.option("--seed", type=int, default=None, help="Random seed (default: the config's).")
@click.option(
    "--config",
    "config",
    type=click.Path(path_type=Path),
    default=None,
    help="Test-field YAML (stations, seed, scanner); default scans/test_field.yaml "
    "when present, else built-in defaults.",
)
@click.option(
    "-o",
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path),
    help="Output scan (.e57: one scan per station; .ply/.pcd/.xyz: merged); replaced if it exists.",
)
@click.option(
    "--scene-out",
    type=click.Path(path_type=Path),
    default=None,
    help="Also write the CAD scene (.glb, or a folder with one .ply per part) [default: none].",
)
@_JSON
def virtual(n_points, seed, config, out, scene_out, as_json):
    """Simulate a terrestrial laser scan of the reference test field."""
    import time

    from flexdrake import scans
    from flexdrake.config import check_output
    from flexdrake.scans import scene as scene_mod
    from flexdrake.scans import virtual as v

    if config is None and v.default_spec_path().is_file():
        config = v.default_spec_path()
    spec = v.load_spec(config)
    if n_points is not None:
        spec.n_points = n_points
    if seed is not None:
        spec.seed = seed
    check_output(out)  # fail before the simulation, not after
    if scene_out is not None and scene_out.suffix:
        check_output(scene_out)
    t0 = time.perf_counter()
    clouds = v.generate_from_spec(spec)
    seconds = time.perf_counter() - t0
    scans.write_scans(out, clouds)
    if scene_out is not None:
        scene_mod.write_scene(scene_out, scene_mod.test_field_scene())
    summary = {
        "status": "ok",
        "reason": "",
        "out": str(out),
        "scene_out": None if scene_out is None else str(scene_out),
        "points": sum(len(c) for c in clouds),
        "per_station": [len(c) for c in clouds],
        "stations_m": [_round(c.scanner_position_W) for c in clouds],
        "seed": spec.seed,
        "simulate_s": round(seconds, 3),
    }
    if as_json:
        emit(json.dumps(summary, indent=2))
    else:
        click.echo(
            f"wrote {out}: {summary['points']} points from {len(clouds)} stations "
            f"(seed {spec.seed}, {seconds:.2f} s)",
            err=True,
        )
    return 0


if __name__ == "__main__":
    from flexdrake.cli import main

    sys.exit(main(["scan", *sys.argv[1:]]))


def _coverage_command():
    from flexdrake.cli.coverage import cli as coverage

    return coverage


cli.add_command(_coverage_command(), name="coverage")
