"""Configurations from CSV files and the library side of ``flexdrake collide``."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import numpy as np

from flexdrake.errors import InputError


def read_configs_csv(path: str | os.PathLike, robot) -> np.ndarray:
    """Configurations (m, nq) from a CSV with a header of position names (Drake's, as in
    ``robot.position_names``); missing columns take the robot's default pose. Angles in rad,
    lengths in m. InputError names the file, row and column of anything wrong."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: configurations file not found")
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    if not rows:
        raise InputError(f"{path}: empty; expected a header of position names and rows")
    header = [h.strip() for h in rows[0]]
    unknown = [h for h in header if h not in robot.position_names]
    if unknown:
        raise InputError(
            f"{path}: unknown column(s) {unknown}; expected position names from "
            f"{robot.position_names}"
        )
    if len(set(header)) != len(header):
        raise InputError(f"{path}: a column appears twice in the header {header}")
    cols = [robot.index(h) for h in header]
    Q = np.tile(robot.q_default(), (len(rows) - 1, 1))
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise InputError(f"{path}: line {r} has {len(row)} values, the header {len(header)}")
        for c, (k, text) in enumerate(zip(cols, row, strict=True)):
            try:
                v = float(text)
            except ValueError:
                raise InputError(
                    f"{path}: line {r}, column {header[c]!r}: {text!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise InputError(f"{path}: line {r}, column {header[c]!r}: {text!r} not finite")
            Q[r - 2, k] = v
    return Q


def collide(
    env_files: list[str], configs: str, margin_m: float = 0.02, exact: bool = False, config=None
) -> list[dict]:
    """Check every configuration of the CSV ``configs`` against the environment files.
    Returns one JSON-ready dict per row (row order): colliding, min_clearance_m, contacts."""
    from flexdrake.robot import build, load_spec
    from flexdrake.world.world import build_world

    if not env_files:
        raise InputError("collide: give at least one --env file")
    robot = build(load_spec())
    Q = read_configs_csv(configs, robot)
    world = build_world(robot, [str(f) for f in env_files], margin_m=margin_m, config=config)
    out = []
    for i, q in enumerate(Q):
        rep = world.verify(q) if exact else world.check(q)
        d = rep.to_json()
        d["row"] = i
        out.append(d)
    return out
