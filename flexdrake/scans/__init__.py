"""Laser scans: read (E57, LAS/LAZ, PLY, PCD, XYZ/PTS), write, merge (with ICP) and
simulate (:mod:`flexdrake.scans.virtual`). Everything is in metres, in world coordinates.

>>> from flexdrake import scans
>>> cloud = scans.read("room.e57", unit="m")          # doctest: +SKIP
"""

from __future__ import annotations

import importlib

from flexdrake.scans.cloud import PointCloud, concatenate
from flexdrake.scans.merge import MergeResult, merge
from flexdrake.scans.placement import (
    Placement,
    apply_placement,
    apply_placement_mesh,
    find_floor,
    read_placed,
)
from flexdrake.scans.readers import DroppedPointsWarning, read, read_mesh, read_scans
from flexdrake.scans.units import UNITS, unit_scale
from flexdrake.scans.writers import write, write_scans

__all__ = [
    "UNITS",
    "DroppedPointsWarning",
    "MergeResult",
    "Placement",
    "PointCloud",
    "apply_placement",
    "apply_placement_mesh",
    "concatenate",
    "find_floor",
    "merge",
    "read",
    "read_mesh",
    "read_placed",
    "read_scans",
    "unit_scale",
    "write",
    "write_scans",
]

_SUBMODULES = ("virtual", "scene")


def __getattr__(name):  # lazy submodules: flexdrake.scans.virtual, flexdrake.scans.scene
    if name in _SUBMODULES:
        return importlib.import_module(f"flexdrake.scans.{name}")
    raise AttributeError(f"module 'flexdrake.scans' has no attribute {name!r}")
