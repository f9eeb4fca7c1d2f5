"""Batch spline IK: read targets from a CSV, solve each (warm-started by the previous
solution, with a cold solve whenever the warm one fails: the same verdicts as single
solves), write the solved postures as a configuration CSV."""

from __future__ import annotations

import csv
import io
import os
import sys
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError
from flexdrake.ik.config import IkConfig, IkResult
from flexdrake.ik.solver import solve

KNOWN_COLUMNS = ("x", "y", "z", "ax", "ay", "az")


def read_targets_csv(path: str | os.PathLike, with_approach: bool = False, warn=None):
    """Targets from a CSV with a header naming columns x, y, z (metres), and optionally
    ax, ay, az (an approach direction per row; empty cells = none).

    Unknown columns are ignored with a warning naming them (``warn(text)``, default: a line
    on stderr). An approach given only in part (say ax, ay without az) is an InputError
    naming the columns, in the header or in a row.

    Returns
    -------
    targets : (n, 3) float, metres
    approaches : list of (3,) float or None, one per row (only with ``with_approach``)
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found (expected a CSV with columns x, y, z)")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (UnicodeDecodeError, OSError) as exc:
        raise InputError(f"{path}: cannot read as a text CSV ({exc})") from None
    reader = csv.DictReader(io.StringIO(text))
    fields = [(f or "").strip().lower() for f in (reader.fieldnames or [])]
    if not {"x", "y", "z"} <= set(fields):
        raise InputError(f"{path}: header {reader.fieldnames} lacks columns x, y, z")
    if len(set(fields)) != len(fields):
        raise InputError(f"{path}: a column appears twice in the header {reader.fieldnames}")
    unknown = [f for f in fields if f not in KNOWN_COLUMNS]
    if unknown:
        (warn or _warn)(
            f"{path}: ignoring unknown column(s) {unknown}; known columns are {list(KNOWN_COLUMNS)}"
        )
    app_cols = [c for c in ("ax", "ay", "az") if c in fields]
    if app_cols and len(app_cols) != 3:
        missing = [c for c in ("ax", "ay", "az") if c not in fields]
        raise InputError(
            f"{path}: approach columns {app_cols} given without {missing}; give all of "
            "ax, ay, az (or none)"
        )
    reader.fieldnames = fields
    rows, approaches = [], []
    for line, row in enumerate(reader, start=2):
        if None in row:
            raise InputError(f"{path}:{line}: more values than the header has columns")
        rows.append(_numbers(path, line, row, ("x", "y", "z")))
        a = None
        if app_cols:
            filled = [c for c in app_cols if (row.get(c) or "").strip()]
            if filled and len(filled) != 3:
                empty = [c for c in app_cols if c not in filled]
                raise InputError(
                    f"{path}:{line}: approach given in part ({', '.join(filled)} without "
                    f"{', '.join(empty)}); fill all of ax, ay, az or leave them all empty"
                )
            if filled:
                a = _numbers(path, line, row, ("ax", "ay", "az"))
                if np.linalg.norm(a) == 0.0:
                    raise InputError(f"{path}:{line}: ax, ay, az must not all be 0")
        approaches.append(a)
    if not rows:
        raise InputError(f"{path}: no target rows")
    targets = np.array(rows, dtype=float)
    return (targets, approaches) if with_approach else targets


def _warn(text: str) -> None:
    print(f"flexdrake: warning: {text}", file=sys.stderr)


def _numbers(path, line, row, cols) -> list[float]:
    try:
        v = [float(row[c]) for c in cols]
    except (TypeError, ValueError):
        raise InputError(
            f"{path}:{line}: {', '.join(cols)} must be numbers, got {[row.get(c) for c in cols]}"
        ) from None
    if not np.all(np.isfinite(v)):
        raise InputError(f"{path}:{line}: {', '.join(cols)} must be finite, got {v}")
    return v


def base_seed(robot, base_xy_yaw) -> np.ndarray:
    """robot.q_default() with the crawler at (x m, y m, yaw rad)."""
    q = np.asarray(robot.q_default(), dtype=float).copy()
    names = list(robot.position_names)
    for name, v in zip(("crawler_x", "crawler_y", "crawler_qz"), base_xy_yaw, strict=True):
        if name not in names:
            raise InputError(f"base: the robot has no position {name!r}")
        q[names.index(name)] = float(v)
    return q


def _bar(iterable, total: int, progress: bool):
    if not progress:
        return iterable
    try:
        from flexdrake.progress import bar
    except ImportError:  # older trees: plain tqdm, quiet unless stderr is a terminal
        from tqdm import tqdm

        return tqdm(
            iterable,
            total=total,
            desc="ik",
            unit="target",
            file=sys.stderr,
            disable=not sys.stderr.isatty(),
            delay=2.0,
            leave=False,
        )
    return bar(iterable, total=total, desc="ik", unit="target")


def solve_targets(
    robot,
    targets,
    approach=None,
    q_seed=None,
    config: IkConfig | None = None,
    warm_start: bool = True,
    world=None,
    progress: bool = False,
    warm_max_m: float = 0.5,
) -> list[IkResult]:
    """Solve each target in order. With ``warm_start`` the last ok posture seeds the next
    solve when its tcp lies within ``warm_max_m`` (m) of the next target (a far seed gives
    no speed, and a long projection a less smooth bend), else ``q_seed`` does; a warm solve
    that fails solves cold, so the verdicts are those of single solves (a warm start may be
    faster, never worse). The fixed joints stay those of ``q_seed``.

    targets : (n, 3) float, metres
    approach : None, one (3,) direction for all, or a list of n (3,) directions or None
    progress : show a tqdm bar on stderr (quiet when stderr is not a terminal)

    Returns
    -------
    results : list of IkResult, in input order
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    if approach is None or (len(approach) == 3 and np.isscalar(approach[0])):
        approach = [approach] * len(targets)
    if len(approach) != len(targets):
        raise InputError(f"approach: expected {len(targets)} directions, got {len(approach)}")
    out = []
    last = None  # (tcp position, posture) of the last ok solve
    for p, a in _bar(zip(targets, approach, strict=True), len(targets), progress):
        seed = q_seed
        if warm_start and last is not None and np.linalg.norm(last[0] - p) <= warm_max_m:
            seed = last[1]
        r = solve(robot, p, approach=a, q_seed=seed, config=config, world=world)
        out.append(r)
        if r.success:
            last = (p, r.q_vector)
    return out


def postures_csv(robot, results) -> str:
    """The ok postures as CSV text: a header of position names (``robot.position_names``),
    one row per ok result (what ``flexdrake collide --configs`` reads). Angles in rad,
    lengths in m."""
    names = list(robot.position_names)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for r in results:
        if r.success:
            w.writerow([repr(float(v)) for v in r.q_vector])
    return buf.getvalue()
