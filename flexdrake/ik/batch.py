"""Batch spline IK for the command line: read targets, solve each, report as JSON-able dicts."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError
from flexdrake.ik.config import IkConfig
from flexdrake.ik.spline import solve


def read_targets_csv(path: str | os.PathLike) -> np.ndarray:
    """Targets from a CSV with a header naming columns x, y, z (metres; other columns ignored).

    Returns
    -------
    targets : (n, 3) float, metres
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found (expected a CSV with columns x, y, z)")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        fields = [f.strip().lower() for f in (reader.fieldnames or [])]
        if not {"x", "y", "z"} <= set(fields):
            raise InputError(f"{path}: header {reader.fieldnames} lacks columns x, y, z")
        reader.fieldnames = fields
        rows = []
        for line, row in enumerate(reader, start=2):
            try:
                p = [float(row[c]) for c in ("x", "y", "z")]
            except (TypeError, ValueError):
                raise InputError(
                    f"{path}:{line}: x, y, z must be numbers, got "
                    f"{[row.get(c) for c in ('x', 'y', 'z')]}"
                ) from None
            if not np.all(np.isfinite(p)):
                raise InputError(f"{path}:{line}: x, y, z must be finite, got {p}")
            rows.append(p)
    if not rows:
        raise InputError(f"{path}: no target rows")
    return np.array(rows, dtype=float)


def base_seed(robot, base_xy_yaw) -> np.ndarray:
    """robot.q_default() with the crawler at (x m, y m, yaw rad)."""
    q = np.asarray(robot.q_default(), dtype=float).copy()
    names = list(robot.position_names)
    for name, v in zip(("crawler_x", "crawler_y", "crawler_qz"), base_xy_yaw, strict=True):
        if name not in names:
            raise InputError(f"base: the robot has no position {name!r}")
        q[names.index(name)] = float(v)
    return q


def solve_targets(
    robot,
    targets,
    approach=None,
    q_seed=None,
    config: IkConfig | None = None,
    warm_start: bool = True,
) -> list[dict]:
    """Solve each target in order; each solved posture seeds the next when ``warm_start``.

    Returns
    -------
    results : list of dict (IkResult.to_dict() plus the target), in input order
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    out = []
    seed = q_seed
    for p in targets:
        r = solve(robot, p, approach=approach, q_seed=seed, config=config)
        d = r.to_dict()
        d["target_p_W"] = p.tolist()
        out.append(d)
        if warm_start and r.status == "solved":
            seed = r.q_vector
    return out
