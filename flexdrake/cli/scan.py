"""``flexdrake scan``: inspect, convert, merge and simulate laser scans."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from flexdrake.scans.units import UNITS

_UNIT = click.option(
    "--unit",
    default="m",
    show_default=True,
    type=click.Choice(list(UNITS)),
    help="Length unit of the input file(s).",
)


def _round(a, nd=4):
    return None if a is None else [round(float(x), nd) for x in a]


def scan_summary(path, unit: str = "m") -> dict:
    """Per-scan point count, bounds, extent, scanner position and fields of a scan file."""
    from flexdrake import scans

    clouds = scans.read_scans(path, unit=unit)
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
    return {
        "file": str(path),
        "unit": unit,
        "scans": rows,
        "total_points": sum(r["points"] for r in rows),
    }


def _show_warning(message, category, filename, lineno, file=None, line=None):
    click.echo(f"flexdrake: warning: {message}", err=True)


@click.group()
def cli():
    """Read, convert, merge and simulate laser scans (E57, LAS/LAZ, PLY, PCD, XYZ/PTS)."""
    import warnings

    warnings.showwarning = _show_warning


@cli.command()
@click.argument("file", type=click.Path(path_type=Path))
@_UNIT
@click.option("--json", "as_json", is_flag=True, help="Print JSON to stdout.")
def info(file, unit, as_json):
    """Per-scan point count, extent, scanner position and fields of FILE."""
    summary = scan_summary(file, unit)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    click.echo(
        f"{summary['file']}: {len(summary['scans'])} scan(s), "
        f"{summary['total_points']} points (unit {unit})"
    )
    for r in summary["scans"]:
        dropped = f" ({r['dropped_invalid']} NaN/inf dropped)" if r["dropped_invalid"] else ""
        click.echo(f"  [{r['index']}] {r['source']}: {r['points']} points{dropped}")
        click.echo(f"      extent {r['extent_m']} m, min {r['min_m']}, max {r['max_m']}")
        click.echo(
            f"      scanner position {r['scanner_position_m']}, grid {r['grid_shape']}, "
            f"fields {', '.join(r['fields']) or '-'}"
        )


@cli.command()
@click.argument("src", type=click.Path(path_type=Path))
@click.argument("dst", type=click.Path(path_type=Path))
@_UNIT
def convert(src, dst, unit):
    """Convert SRC to DST (format by extension; E57 keeps one scan per input scan)."""
    from flexdrake import scans

    clouds = scans.read_scans(src, unit=unit)
    scans.write_scans(dst, clouds)
    click.echo(
        f"wrote {dst}: {sum(len(c) for c in clouds)} points, {len(clouds)} scan(s)", err=True
    )


@cli.command()
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path))
@click.option("--icp", is_flag=True, help="Refine each scan's pose by point-to-plane ICP.")
@click.option(
    "--coarse",
    default="none",
    show_default=True,
    type=click.Choice(["none", "fpfh"]),
    help="Global registration before ICP (fpfh: FPFH + RANSAC) for unknown poses.",
)
@click.option("--voxel", "voxel_m", default=0.05, show_default=True, help="ICP voxel, metres.")
@_UNIT
@click.option("--json", "as_json", is_flag=True, help="Print the merge report as JSON.")
def merge(inputs, out, icp, coarse, voxel_m, unit, as_json):
    """Merge the scans of INPUTS (every scan of every file) into OUT."""
    from flexdrake import scans

    clouds = [c for path in inputs for c in scans.read_scans(path, unit=unit)]
    result = scans.merge(clouds, icp=icp, voxel_m=voxel_m, coarse=coarse)
    scans.write(out, result.cloud)
    report = {
        "status": result.status,
        "reason": result.reason,
        "out": str(out),
        "points": len(result.cloud),
        "scans": [
            {
                "source": c.source,
                "fitness_before": round(fb, 4),
                "fitness_after": round(fa, 4),
                "rmse_before_m": round(rb, 5),
                "rmse_after_m": round(ra, 5),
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
        ],
    }
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(f"{result.status}: {result.reason}; wrote {out} ({len(result.cloud)} points)")
        for s in report["scans"][1:] if icp else []:
            click.echo(
                f"  {s['source']}: fitness {s['fitness_before']} -> {s['fitness_after']}, "
                f"rmse {s['rmse_before_m']} -> {s['rmse_after_m']} m"
            )
    if result.status == "poor_overlap":
        click.echo(f"flexdrake: warning: {result.reason}", err=True)


@cli.command()
@click.option(
    "--points",
    "n_points",
    type=int,
    default=None,
    help="Total points over all stations (default: the config's n_points).",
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
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path),
    help="Output scan (.e57: one scan per station; .ply/.pcd/.xyz: merged).",
)
@click.option(
    "--scene-out",
    type=click.Path(path_type=Path),
    default=None,
    help="Also write the CAD scene (.glb, or a folder with one .ply per part).",
)
@click.option("--json", "as_json", is_flag=True, help="Print a summary as JSON.")
def virtual(n_points, seed, config, out, scene_out, as_json):
    """Simulate a terrestrial laser scan of the reference test field."""
    import time

    from flexdrake import scans
    from flexdrake.scans import scene as scene_mod
    from flexdrake.scans import virtual as v

    if config is None and v.default_spec_path().is_file():
        config = v.default_spec_path()
    spec = v.load_spec(config)
    if n_points is not None:
        spec.n_points = n_points
    if seed is not None:
        spec.seed = seed
    t0 = time.perf_counter()
    clouds = v.generate_from_spec(spec)
    seconds = time.perf_counter() - t0
    scans.write_scans(out, clouds)
    if scene_out is not None:
        scene_mod.write_scene(scene_out, scene_mod.test_field_scene())
    summary = {
        "out": str(out),
        "scene_out": None if scene_out is None else str(scene_out),
        "points": sum(len(c) for c in clouds),
        "per_station": [len(c) for c in clouds],
        "stations_m": [_round(c.scanner_position_W) for c in clouds],
        "seed": spec.seed,
        "simulate_s": round(seconds, 3),
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        click.echo(
            f"wrote {out}: {summary['points']} points from {len(clouds)} stations "
            f"(seed {spec.seed}, {seconds:.2f} s)",
            err=True,
        )


if __name__ == "__main__":
    from flexdrake.cli import main

    sys.exit(main(["scan", *sys.argv[1:]]))
