"""Configurations from CSV files and the library side of ``flexdrake collide``.

A configuration CSV has a header of Drake position names (``robot.position_names``: ``swing1``,
``arm0_qx``, ``crawler_x``, ...), angles in radians and lengths in metres; an angle may be
given in degrees instead by naming its column ``<position>_deg`` (``swing1_deg``). An optional
``name`` column labels the rows. Missing positions take the robot's default pose.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError
from flexdrake.results import Result, Status, worst

LABEL_COLUMN = "name"


@dataclass
class ConfigTable:
    """Q (m, nq) float, SI; names (m,) row labels ('' without a ``name`` column);
    degree_columns: positions given in degrees; radian_columns: angles given in radians."""

    Q: np.ndarray
    names: list[str]
    degree_columns: list[str]
    radian_columns: list[str]


def read_config_table(path: str | os.PathLike, robot) -> ConfigTable:
    """Read a configuration CSV (see the module docstring). InputError names the file, line
    and column of anything wrong."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: configurations file not found")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a readable CSV text file ({exc})") from None
    if not rows:
        raise InputError(f"{path}: empty; expected a header of position names and rows")
    header = [h.strip() for h in rows[0]]
    if len(set(header)) != len(header):
        raise InputError(f"{path}: a column appears twice in the header {header}")
    angular = dict(zip(robot.position_names, robot.angular_mask(), strict=True))
    cols: list[tuple[int, int, float]] = []  # (csv column, q index, scale)
    label_col = None
    degree, radian, seen = [], [], {}
    for c, h in enumerate(header):
        if h == LABEL_COLUMN:
            label_col = c
            continue
        name, scale = h, 1.0
        if h not in angular and h.endswith("_deg") and h[:-4] in angular:
            name, scale = h[:-4], math.pi / 180.0
            if not angular[name]:
                raise InputError(
                    f"{path}: column {h!r}: {name} is a length (m), not an angle; "
                    f"name the column {name!r}"
                )
            degree.append(name)
        elif h not in angular:
            raise InputError(
                f"{path}: unknown column {h!r}; expected position names from "
                f"{robot.position_names} (angles in rad), an angle as '<name>_deg' in degrees, "
                f"or {LABEL_COLUMN!r}"
            )
        elif angular[h]:
            radian.append(h)
        if name in seen:
            raise InputError(f"{path}: {name} is given twice (columns {seen[name]!r} and {h!r})")
        seen[name] = h
        cols.append((c, robot.index(name), scale))
    Q = np.tile(robot.q_default(), (len(rows) - 1, 1))
    names = []
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(f"{path}: line {r} has {len(row)} values, the header {len(header)}")
        names.append(row[label_col].strip() if label_col is not None else "")
        for c, k, scale in cols:
            text = row[c].strip()
            try:
                v = float(text)
            except ValueError:
                raise InputError(
                    f"{path}: line {r}, column {header[c]!r}: {text!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise InputError(f"{path}: line {r}, column {header[c]!r}: {text!r} not finite")
            Q[r - 2, k] = v * scale
    if len(Q) == 0:
        raise InputError(f"{path}: a header but no configurations")
    return ConfigTable(Q, names, degree, radian)


def read_configs_csv(path: str | os.PathLike, robot) -> np.ndarray:
    """Configurations (m, nq) float, SI, from a CSV (see :func:`read_config_table`)."""
    return read_config_table(path, robot).Q


def degree_hints(robot, q: np.ndarray, radian_columns: list[str], tol: float) -> list[str]:
    """For positions of q given in radians that break their limits but would lie within
    them read as degrees: a line suggesting the ``_deg`` column."""
    out = []
    for name in radian_columns:
        i = robot.index(name)
        v, lo, hi = q[i], robot.q_lower[i], robot.q_upper[i]
        if (v < lo - tol or v > hi + tol) and lo <= math.radians(v) <= hi:
            out.append(
                f"{name} = {v:g} looks like degrees: name the column {name}_deg "
                "(the column without _deg is in radians)"
            )
    return out


@dataclass
class CollideResult(Result):
    """The result of ``flexdrake collide``.

    status : ok (every row free) | colliding | invalid (the least ok row)
    rows : one CollisionReport dict per configuration (row order) with ``row`` (0-based)
        and ``name``
    warnings : the world's and every distinct row warning (also printed on stderr)
    """

    status: Status
    reason: str
    n_configs: int
    n_free: int
    n_colliding: int
    n_invalid: int
    margin_m: float
    unit: str
    exact: bool
    warnings: list[str] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)


def collide(
    env_files: list[str],
    configs: str,
    margin_m: float | None = None,
    exact: bool = False,
    config=None,
    unit: str = "m",
    robot=None,
    progress: bool = False,
    placement=None,
    unknown: str | None = None,
) -> CollideResult:
    """Check every configuration of the CSV ``configs`` against the environment files.

    margin_m : None keeps the config's (default 0.02 m); config : WorldConfig or its YAML
    unit : length unit of the environment files (m, mm, cm, ft, in)
    placement : a :class:`flexdrake.scans.placement.Placement` for the environment files
        (level floor, transform, crop; its unit replaces ``unit`` when not m)
    exact : use :meth:`World.verify` (sampled against the true triangles) per row
    robot : a built Robot (default: the default spec, built once)
    unknown : "unsafe" / "free" / None (unsafe for scans with stations): see
        :func:`flexdrake.world.build_world`
    """
    from flexdrake.robot import build, load_spec
    from flexdrake.world.build import build_world

    if not env_files:
        raise InputError("collide: give at least one --env file")
    robot = robot if robot is not None else build(load_spec())
    table = read_config_table(configs, robot)
    world = build_world(
        robot,
        [str(f) for f in env_files],
        margin_m=margin_m,
        config=config,
        unit=unit,
        placement=placement,
        unknown=unknown,
    )
    if placement is not None and str(placement.unit).lower() != "m":
        unit = placement.unit
    rows, warnings = [], list(world.warnings)
    row_warnings: dict[str, tuple[str, list[int]]] = {}  # kind -> (first text, rows)
    counts = {s: 0 for s in Status}
    it = enumerate(table.Q)
    if progress:
        try:
            from flexdrake.progress import bar
        except ImportError:  # pragma: no cover (older trees: plain tqdm)
            from tqdm import tqdm as bar
        it = bar(it, total=len(table.Q), desc="collide", unit="config", leave=False)
    for i, q in it:
        rep = world.verify(q) if exact else world.check(q)
        if rep.status == Status.INVALID:
            hints = degree_hints(robot, q, table.radian_columns, world.config.limit_tol)
            if hints:
                rep.reason += " (" + "; ".join(hints) + ")"
        counts[Status(rep.status)] += 1
        for w in rep.warnings:
            if w not in world.warnings:
                row_warnings.setdefault(w.split(" (")[0], (w, []))[1].append(i)
        d = rep.to_dict()
        d.pop("warnings", None)
        rows.append({"row": i, "name": table.names[i], **d})
    for first, idx in row_warnings.values():
        shown = ", ".join(map(str, idx[:10])) + (" ..." if len(idx) > 10 else "")
        warnings.append(f"row{'s' if len(idx) > 1 else ''} {shown}: {first}")
    n = len(rows)
    status = worst(s for s, k in counts.items() if k)
    n_free, n_col, n_inv = counts[Status.OK], counts[Status.COLLIDING], counts[Status.INVALID]
    reason = (
        ""
        if status.ok
        else f"of {n} configurations {n_free} free, {n_col} colliding, {n_inv} beyond the "
        "joint limits"
    )
    return CollideResult(
        status, reason, n, n_free, n_col, n_inv, world.margin_m, unit, exact, warnings, rows
    )
