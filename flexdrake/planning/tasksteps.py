"""The fields of the task steps ``turn`` and ``cut`` and their checks (bad input: one line
naming the step, the field and what was expected).

turn : ``stem_point_m`` (3,), ``stem_axis`` (3,) (out of the valve, towards where the
    gripper comes from), ``radius_m`` (0: the hub, > 0: the rim), ``angle_deg`` (the total,
    right hand about the stem axis; more than 360 for several turns), ``handle_rate_deg_s``,
    ``grip_width_m``, ``workpiece`` (the environment part of the wheel), ``approach_m``
    (0.1), ``axis_tol_deg`` (2), ``mode`` (coaxial | rim; default: coaxial at the hub, rim
    on the rim), ``allowance_m`` (the zone where the gripper may touch the wheel, 0.1)
cut : the path, one of ``points_m`` (k, 3) (one point: a cut in place), ``center_m`` /
    ``axis`` / ``radius_m`` / ``from_deg`` / ``to_deg`` (an arc or circle), or
    ``control_points_m`` / ``degree`` / ``weights`` (a NURBS); ``feed_m_s``, ``tool_axis``
    ((3,), or [] for normal to the path's surface), ``tol_m`` (0.002), ``tol_deg`` (2),
    ``lead_in_m``, ``lead_out_m`` (0.05), ``workpiece``, ``allowance_m`` (default the
    tool's ``kerf_m``)
"""

from __future__ import annotations

import math

import numpy as np


def validate_task_step(f: str, s, bad, vec3) -> None:
    """Check a turn or cut step ``s``; ``bad(field, value, expected)`` raises."""
    if s.kind == "turn":
        if not s.stem_point_m:
            bad(f"{f}.stem_point_m", s.stem_point_m, "the stem's point [x, y, z] in metres")
        vec3("stem_point_m", s.stem_point_m, unit=False)
        if not s.stem_axis:
            bad(f"{f}.stem_axis", s.stem_axis, "the stem's direction [x, y, z]")
        vec3("stem_axis", s.stem_axis)
        if not (math.isfinite(s.radius_m) and s.radius_m >= 0):
            bad(f"{f}.radius_m", s.radius_m, "0 (the hub) or the rim's radius > 0 in metres")
        if not (math.isfinite(s.angle_deg) and s.angle_deg != 0):
            bad(f"{f}.angle_deg", s.angle_deg, "a non-zero angle in degrees")
        if not (math.isfinite(s.handle_rate_deg_s) and s.handle_rate_deg_s > 0):
            bad(f"{f}.handle_rate_deg_s", s.handle_rate_deg_s, "a rate > 0 deg/s")
        if s.grip_width_m is None or not (math.isfinite(s.grip_width_m) and s.grip_width_m >= 0):
            bad(f"{f}.grip_width_m", s.grip_width_m, "the jaw opening on the handle in metres")
        if not (0 < s.axis_tol_deg <= 45):
            bad(f"{f}.axis_tol_deg", s.axis_tol_deg, "an angle in (0, 45] deg")
        if s.mode not in ("", "coaxial", "rim"):
            bad(f"{f}.mode", s.mode, "coaxial or rim (or leave it out)")
        if s.mode == "rim" and not s.radius_m > 0:
            bad(f"{f}.radius_m", s.radius_m, "a rim radius > 0 for mode rim")
    else:
        given = [bool(s.points_m), bool(s.center_m), bool(s.control_points_m)]
        if sum(given) != 1:
            bad(
                f"{f}.points_m",
                s.points_m,
                "exactly one path: points_m, or center_m/axis/radius_m/from_deg/to_deg, "
                "or control_points_m",
            )
        if s.points_m:
            P = np.asarray(s.points_m, float)
            if P.ndim != 2 or P.shape[1] != 3 or not np.isfinite(P).all():
                bad(f"{f}.points_m", s.points_m, "a list of points [x, y, z] in metres")
        if s.center_m:
            vec3("center_m", s.center_m, unit=False)
            if not s.axis:
                bad(f"{f}.axis", s.axis, "the arc's axis [x, y, z]")
            vec3("axis", s.axis)
            if not s.radius_m > 0:
                bad(f"{f}.radius_m", s.radius_m, "the arc's radius > 0 in metres")
            if not (math.isfinite(s.to_deg - s.from_deg) and s.to_deg != s.from_deg):
                bad(f"{f}.to_deg", s.to_deg, f"an angle other than from_deg = {s.from_deg}")
        if s.control_points_m:
            P = np.asarray(s.control_points_m, float)
            if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2 or not np.isfinite(P).all():
                bad(f"{f}.control_points_m", s.control_points_m, ">= 2 points [x, y, z]")
            if not 1 <= s.degree < len(P):
                bad(f"{f}.degree", s.degree, f"an integer in [1, {len(P) - 1}]")
            if s.weights and (len(s.weights) != len(P) or min(s.weights) <= 0):
                bad(f"{f}.weights", s.weights, f"{len(P)} positive weights")
        one_point = bool(s.points_m) and np.ptp(np.asarray(s.points_m, float), axis=0).max() < 1e-9
        if not one_point and not (math.isfinite(s.feed_m_s) and s.feed_m_s > 0):
            bad(f"{f}.feed_m_s", s.feed_m_s, "the tool point's speed while cutting, > 0 m/s")
        if s.tool_axis:
            vec3("tool_axis", s.tool_axis)
        for name in ("lead_in_m", "lead_out_m"):
            v = getattr(s, name)
            if not (math.isfinite(v) and v >= 0):
                bad(f"{f}.{name}", v, "a length >= 0 m")
    if not (math.isfinite(s.approach_m) and s.approach_m >= 0):
        bad(f"{f}.approach_m", s.approach_m, "a length >= 0 m")
    if not (s.tol_m > 0 and 0 < s.tol_deg <= 90):
        bad(f"{f}.tol_m", [s.tol_m, s.tol_deg], "tol_m > 0 m and tol_deg in (0, 90]")
    if s.allowance_m is not None and not (math.isfinite(s.allowance_m) and s.allowance_m >= 0):
        bad(f"{f}.allowance_m", s.allowance_m, "a length >= 0 m")
