"""Batch spline IK for the command line: read targets, solve each, report as JSON-able dicts."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError
from flexdrake.ik.config import IkConfig
from flexdrake.ik.spline import solve


def read_targets_csv(path: str | os.PathLike, with_approach: bool = False):
    """Targets from a CSV with a header naming columns x, y, z (metres), and optionally
    ax, ay, az (an approach direction per row; empty cells = none). Other columns are ignored.

    Returns
    -------
    targets : (n, 3) float, metres
    approaches : list of (3,) float or None, one per row (only with ``with_approach``)
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found (expected a CSV with columns x, y, z)")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        fields = [f.strip().lower() for f in (reader.fieldnames or [])]
        if not {"x", "y", "z"} <= set(fields):
            raise InputError(f"{path}: header {reader.fieldnames} lacks columns x, y, z")
        has_approach = {"ax", "ay", "az"} <= set(fields)
        reader.fieldnames = fields
        rows, approaches = [], []
        for line, row in enumerate(reader, start=2):
            rows.append(_numbers(path, line, row, ("x", "y", "z")))
            a = None
            if has_approach and any((row.get(c) or "").strip() for c in ("ax", "ay", "az")):
                a = _numbers(path, line, row, ("ax", "ay", "az"))
                if np.linalg.norm(a) == 0.0:
                    raise InputError(f"{path}:{line}: ax, ay, az must not all be 0")
            approaches.append(a)
    if not rows:
        raise InputError(f"{path}: no target rows")
    targets = np.array(rows, dtype=float)
    return (targets, approaches) if with_approach else targets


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


def solve_targets(
    robot,
    targets,
    approach=None,
    q_seed=None,
    config: IkConfig | None = None,
    warm_start: bool = True,
) -> list[dict]:
    """Solve each target in order; each solved posture seeds the next when ``warm_start``.

    targets : (n, 3) float, metres
    approach : None, one (3,) direction for all, or a list of n (3,) directions or None

    Returns
    -------
    results : list of dict (IkResult.to_dict() plus the target), in input order
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 3)
    if approach is None or (len(approach) == 3 and np.isscalar(approach[0])):
        approach = [approach] * len(targets)
    out = []
    seed = q_seed
    for p, a in zip(targets, approach, strict=True):
        r = solve(robot, p, approach=a, q_seed=seed, config=config)
        d = r.to_dict()
        d["target_p_W"] = p.tolist()
        out.append(d)
        if warm_start and r.status == "solved":
            seed = r.q_vector
    return out
