"""A tool held in the gripper (a disc cutter, a band saw, a shear): its geometry, its tool
point and axis, its feed range and its process time.

In the robot spec (``tool:``) or in an activity (``tool:``, which wins)::

    tool:
      name: disc_cutter
      kind: cutter                  # cutter (moves along the path at a feed) | shear (in place)
      shape: cylinder               # cylinder (radius_m, length_m along its z) | box (size_m)
      radius_m: 0.08                #   | a mesh ``file`` with its ``unit`` (held as its box)
      length_m: 0.01
      centre_m: [0, 0, 0.1]         # the shape's centre in the tcp frame
      rpy_deg: [0, 90, 0]           # the shape's orientation in the tcp frame
      point_m: [0, 0, 0.18]         # the tool point in the tcp frame
      axis: [0, 0, 1]               # the tool axis in the tcp frame
      feed_min_m_s: 0.001
      feed_max_m_s: 0.01
      kerf_m: 0.03                  # the workpiece may be touched this far around the path
      process_s: 0                  # a shear: seconds per cut, or
      stroke_volume_l: 0            #   the cylinder's stroke volume over the pump flow

The tool is part of the robot for every collision check: a :class:`~flexdrake.world.held.
HeldObject` on the hand (sphere trees for the fast path, surface samples for the exact
check), drawn in the Meshcat replay.

This module must not use ``from __future__ import annotations`` (Drake's yaml reads the
field types).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import SpecError


@dataclass
class ToolSpec:
    """See the module docstring; lengths in m, angles in degrees (``*_deg``)."""

    name: str = "tool"
    kind: str = "cutter"
    shape: str = "cylinder"
    radius_m: float = 0.0
    length_m: float = 0.0
    size_m: list[float] = field(default_factory=list)
    file: str = ""
    unit: str = "m"
    centre_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    point_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    axis: list[float] = field(default_factory=lambda: [0.0, 0.0, 1.0])
    feed_min_m_s: float = 0.0
    feed_max_m_s: float = math.inf
    kerf_m: float = 0.03
    process_s: float = 0.0
    stroke_volume_l: float = 0.0

    def validate(self, where: str, resolve=None) -> None:
        def bad(f, v, expected):
            raise SpecError(f"{where}: tool.{f} = {v!r}: expected {expected}")

        if self.kind not in ("cutter", "shear"):
            bad("kind", self.kind, "cutter or shear")
        if self.file:
            if resolve is not None:
                resolve(self.file, "tool.file")
            if self.unit not in ("m", "mm", "cm", "ft", "in"):
                bad("unit", self.unit, "one of m, mm, cm, ft, in")
        elif self.shape == "cylinder":
            if not (self.radius_m > 0 and self.length_m > 0):
                bad("radius_m", [self.radius_m, self.length_m], "radius_m > 0 and length_m > 0")
        elif self.shape == "box":
            if len(self.size_m) != 3 or not all(v > 0 for v in self.size_m):
                bad("size_m", self.size_m, "3 positive lengths")
        else:
            bad("shape", self.shape, "cylinder or box (or a file)")
        for f in ("centre_m", "rpy_deg", "point_m", "axis"):
            v = np.asarray(getattr(self, f), float)
            if v.shape != (3,) or not np.isfinite(v).all():
                bad(f, getattr(self, f), "3 finite numbers")
        if np.linalg.norm(self.axis) < 1e-9:
            bad("axis", self.axis, "a non-zero direction")
        if not (0 <= self.feed_min_m_s <= self.feed_max_m_s):
            bad("feed_min_m_s", [self.feed_min_m_s, self.feed_max_m_s], "0 <= min <= max")
        if not (self.kerf_m >= 0 and math.isfinite(self.kerf_m)):
            bad("kerf_m", self.kerf_m, "a length >= 0")
        if not (self.process_s >= 0 and self.stroke_volume_l >= 0):
            bad("process_s", self.process_s, "a duration >= 0 (and stroke_volume_l >= 0)")

    @property
    def p_T(self) -> np.ndarray:
        """(3,) the tool point in the tcp frame, m."""
        return np.asarray(self.point_m, float)

    @property
    def a_T(self) -> np.ndarray:
        """(3,) the unit tool axis in the tcp frame."""
        a = np.asarray(self.axis, float)
        return a / np.linalg.norm(a)

    def process_time_s(self, pump_m3_s: float) -> float:
        """Seconds per cut in place: ``process_s``, or the stroke volume over the pump."""
        t = float(self.process_s)
        if self.stroke_volume_l > 0:
            t = max(t, self.stroke_volume_l * 1e-3 / pump_m3_s)
        return t

    def X_TS(self) -> np.ndarray:
        """(4, 4) the shape's pose in the tcp frame."""
        from pydrake.math import RollPitchYaw

        X = np.eye(4)
        X[:3, :3] = (
            RollPitchYaw(np.radians(np.asarray(self.rpy_deg, float))).ToRotationMatrix().matrix()
        )
        X[:3, 3] = np.asarray(self.centre_m, float)
        return X


def tool_drawing(tool: ToolSpec, t_end_s: float) -> dict | None:
    """The replay's held-object entry for a cylinder tool (None for other shapes)."""
    if tool.file or tool.shape != "cylinder":
        return None
    return {
        "t_start_s": 0.0,
        "t_end_s": float(t_end_s),
        "radius_m": float(tool.radius_m),
        "height_m": float(tool.length_m),
        "X_TH": tool.X_TS().tolist(),
        "tool": tool.name,
    }
