"""``flexdrake scan coverage``: how much of a region the scans know, and where the next
station should go.

Each scan's rays (from its station: the E57 pose, or ``--station X Y Z`` for formats without
one) go into an occupancy map (:class:`flexdrake.occupancy.map.OccupancyMap`); the report
gives the fractions of the region that are known free, occupied and unknown, and the
candidate station on the region's floor that would reveal the most unknown volume
(:func:`flexdrake.occupancy.coverage.coverage`).

Exit codes: 0 the report is made (also when no station can be suggested: the reason says
why); 2 bad input or usage (one line).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field

import click

from flexdrake.cli import emit, note
from flexdrake.errors import FlexdrakeError, InputError
from flexdrake.occupancy.map import OccupancyConfig
from flexdrake.scans.units import UNITS


@dataclass
class CoverageOptions:
    """The command's options (see ``flexdrake scan coverage --help``).

    scans : scan files (E57 keeps its stations; others need ``stations``)
    region_m : [x0, y0, z0, x1, y1, z1], m (world frame, after the unit is applied)
    stations_m : (k, 3) m, stations for the scans without one, in the order they are read;
        a single station serves every such scan
    resolution_m : voxel edge, m (default: the occupancy map's, 0.05)
    unit : length unit of the scan files
    candidate_spacing_m : spacing of the candidate stations on the region's floor, m
    samples : unknown voxels sampled to rank the candidates (more: slower, finer)
    progress : notes on stderr
    """

    scans: list[str] = field(default_factory=list)
    region_m: list[float] = field(default_factory=list)
    stations_m: list[list[float]] = field(default_factory=list)
    resolution_m: float = OccupancyConfig.resolution_m
    unit: str = "m"
    candidate_spacing_m: float = 0.5
    samples: int = 4000
    progress: bool = False


def run(*, config: CoverageOptions):
    """Read the scans, build the occupancy map and report the region's coverage.

    Returns a :class:`flexdrake.occupancy.coverage.CoverageResult`. Raises a
    :class:`~flexdrake.errors.FlexdrakeError` (one line) for bad input."""
    import time

    import numpy as np

    from flexdrake import scans
    from flexdrake.occupancy.coverage import coverage, parse_region
    from flexdrake.occupancy.map import OccupancyMap

    lo, hi = parse_region(config.region_m)
    if not (np.isfinite(config.candidate_spacing_m) and config.candidate_spacing_m > 0):
        raise InputError(f"--spacing {config.candidate_spacing_m!r}: expected > 0 m")
    if config.samples < 1:
        raise InputError(f"--samples {config.samples!r}: expected >= 1")
    if not config.scans:
        raise InputError("coverage: expected at least one scan file")
    occ = OccupancyConfig(resolution_m=float(config.resolution_m))
    occ.validate()
    stations = [np.asarray(s, float).reshape(-1) for s in config.stations_m]
    for s in stations:
        if s.shape != (3,) or not np.isfinite(s).all():
            raise InputError(f"--station: expected 3 finite numbers X Y Z (m), got {s.tolist()}")
    t0 = time.perf_counter()
    clouds = []
    for path in config.scans:
        clouds.extend(scans.read_scans(path, unit=config.unit))
    missing = [c for c in clouds if c.scanner_position_W is None]
    if missing and not stations:
        raise InputError(
            f"{missing[0].source or config.scans[0]}: the format keeps no scanner station; "
            "pass --station X Y Z (one per such scan, or one for all)"
        )
    if missing and len(stations) not in (1, len(missing)):
        raise InputError(
            f"--station: {len(missing)} scan(s) without a station need 1 or {len(missing)} "
            f"--station, got {len(stations)}"
        )
    if stations and not missing:
        note("flexdrake: note: every scan keeps its own station; --station is not used")
    omap = OccupancyMap(occ)
    k = 0
    for c in clouds:
        if c.scanner_position_W is None:
            s = stations[0] if len(stations) == 1 else stations[k]
            k += 1
        else:
            s = c.scanner_position_W
        omap.insert(c.points, s)
    if config.progress:
        note(
            f"flexdrake: {omap.n_points:,} rays from {len(clouds)} scan(s) inserted in "
            f"{omap.insert_time_s:.1f} s ({occ.resolution_m} m voxels)"
        )
    grid = omap.grid()
    result = coverage(
        grid, lo, hi, candidate_spacing_m=config.candidate_spacing_m, samples=config.samples
    )
    if config.progress:
        note(f"flexdrake: coverage computed in {time.perf_counter() - t0:.1f} s")
    return result


def _table(res) -> list[str]:
    r = res.region_m
    lines = [
        f"region      {r[0]:.2f} {r[1]:.2f} {r[2]:.2f} .. {r[3]:.2f} {r[4]:.2f} {r[5]:.2f} m "
        f"({res.resolution_m} m voxels)",
        f"known free  {100 * res.free_fraction:6.2f} %",
        f"occupied    {100 * res.occupied_fraction:6.2f} %",
        f"unknown     {100 * res.unknown_fraction:6.2f} %  ({res.unknown_volume_m3:.3f} m^3)",
    ]
    if res.suggested_station_m is not None:
        s = res.suggested_station_m
        lines.append(
            f"next station {s[0]:.2f} {s[1]:.2f} {s[2]:.2f} m "
            f"(would reveal ~{res.revealed_volume_m3:.3f} m^3 of the unknown)"
        )
    else:
        lines.append(f"next station none: {res.reason}")
    return lines


@click.command()
@click.argument("scans", nargs=-1, required=True, type=click.Path())
@click.option(
    "--region",
    nargs=6,
    type=float,
    required=True,
    metavar="X0 Y0 Z0 X1 Y1 Z1",
    help="The box to report on, m (world frame).",
)
@click.option(
    "--station",
    "stations",
    nargs=3,
    type=float,
    multiple=True,
    metavar="X Y Z",
    help="Scanner position (m) for scans whose format keeps none (PLY, PCD, XYZ, LAS); "
    "repeat once per such scan, or give one for all.",
)
@click.option(
    "--resolution",
    type=float,
    default=OccupancyConfig.resolution_m,
    show_default=True,
    help="Voxel edge, m.",
)
@click.option(
    "--unit",
    type=click.Choice(list(UNITS)),
    default="m",
    show_default=True,
    help="Length unit of the scan files.",
)
@click.option(
    "--spacing",
    type=float,
    default=CoverageOptions.candidate_spacing_m,
    show_default=True,
    help="Spacing of the candidate stations on the region's floor, m.",
)
@click.option(
    "--samples",
    type=int,
    default=CoverageOptions.samples,
    show_default=True,
    help="Unknown voxels sampled to rank the candidates.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON on stdout.")
@click.pass_context
def cli(ctx, scans, region, stations, resolution, unit, spacing, samples, as_json):
    """Fractions of a region known free, occupied and unknown from the scans' rays, and the
    station on the region's floor that would reveal the most unknown volume."""
    try:
        result = run(
            config=CoverageOptions(
                scans=list(scans),
                region_m=list(region),
                stations_m=[list(s) for s in stations],
                resolution_m=resolution,
                unit=unit,
                candidate_spacing_m=spacing,
                samples=samples,
                progress=not as_json and sys.stderr.isatty(),
            )
        )
    except FlexdrakeError as exc:
        click.echo(f"flexdrake: error: {exc}", err=True)
        ctx.exit(2)
    if as_json:
        emit(json.dumps(result.to_dict(), indent=1))
    else:
        for line in _table(result):
            emit(line)
    return 0
