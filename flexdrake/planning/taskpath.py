"""The geometry of task paths: where the tool point must go, and how the tool is held there.

A :class:`TaskPath` is a dense sampling (arc length ``s`` from its start, metres) of the tool
point's path ``p`` (n, 3), the tool axis ``axis`` (n, 3, unit) and optionally a roll
reference ``ref`` (n, 3, unit, perpendicular to the axis: the direction the jaws close along,
for a rim grip that turns with the wheel). ``part`` (n,) labels each sample: 0 lead-in,
1 the work (the cut, the rim arc), 2 lead-out.

Paths (all in the world frame, SI):

* :func:`polyline`: straight segments through points (n >= 2);
* :func:`arc`: a circle arc about ``center`` and ``axis`` of ``radius``, from ``from_deg`` to
  ``to_deg`` (right hand about the axis; 0 deg is the world x axis projected onto the arc's
  plane, or y when x is along the axis);
* :func:`nurbs`: a NURBS (:class:`flexdrake.nurbs.NurbsCurve`) sampled by arc length.

``with_leads`` adds a lead-in along the tool axis to the path's start (from ``lead_in_m``
back) and a lead-out from its end (back out along the axis).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexdrake.errors import InputError
from flexdrake.nurbs import resample_polyline

LEAD_IN, WORK, LEAD_OUT = 0, 1, 2


@dataclass
class TaskPath:
    """s (n,) m from the start; p (n, 3) m; axis (n, 3) unit; ref (n, 3) unit or None;
    part (n,) int (0 lead-in, 1 work, 2 lead-out)."""

    s: np.ndarray
    p: np.ndarray
    axis: np.ndarray
    ref: np.ndarray | None
    part: np.ndarray

    @property
    def n(self) -> int:
        return len(self.s)

    @property
    def length_m(self) -> float:
        return float(self.s[-1] - self.s[0]) if len(self.s) else 0.0

    @property
    def work_length_m(self) -> float:
        """Arc length of the work (part 1), m."""
        w = np.flatnonzero(self.part == WORK)
        return float(self.s[w[-1]] - self.s[w[0]]) if len(w) else 0.0

    def work_range(self) -> tuple[float, float]:
        """(s_start, s_end) of the work, m."""
        w = np.flatnonzero(self.part == WORK)
        if not len(w):
            return (0.0, 0.0)
        return float(self.s[w[0]]), float(self.s[w[-1]])


def unit(v, name: str = "direction") -> np.ndarray:
    a = np.asarray(v, float).reshape(-1)
    n = float(np.linalg.norm(a))
    if a.shape != (3,) or not np.isfinite(a).all() or n < 1e-12:
        raise InputError(f"{name}: expected a non-zero 3-vector, got {v!r}")
    return a / n


def perpendicular(axis) -> np.ndarray:
    """A unit vector perpendicular to ``axis``: world x projected onto the plane, or y."""
    a = unit(axis)
    for e in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
        u = e - (e @ a) * a
        if np.linalg.norm(u) > 1e-6:
            return u / np.linalg.norm(u)
    raise AssertionError("unreachable")  # pragma: no cover


def polyline(points, spacing: float = 0.001) -> tuple[np.ndarray, np.ndarray]:
    """(s (m,), p (m, 3)) of the straight segments through points (k >= 2, 3)."""
    P = np.asarray(points, float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) < 2 or not np.isfinite(P).all():
        raise InputError(f"points_m: expected >= 2 points [x, y, z], got {points!r}")
    return resample_polyline(P, spacing)


def arc_frame(axis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, a): the arc's 0-deg direction, 90-deg direction and unit axis."""
    a = unit(axis, "axis")
    u = perpendicular(a)
    return u, np.cross(a, u), a


def arc(center, axis, radius: float, from_deg: float, to_deg: float, spacing: float = 0.001):
    """(s (m,), p (m, 3), radial (m, 3) unit outward) of the arc (see the module docstring)."""
    c = np.asarray(center, float)
    u, v, _ = arc_frame(axis)
    if not radius > 0:
        raise InputError(f"radius_m: expected > 0, got {radius!r}")
    span = math.radians(to_deg - from_deg)
    L = abs(span) * radius
    k = max(1, math.ceil(L / spacing - 1e-9))
    th = math.radians(from_deg) + np.linspace(0.0, span, k + 1)
    radial = np.cos(th)[:, None] * u + np.sin(th)[:, None] * v
    return np.linspace(0.0, L, k + 1), c + radius * radial, radial


def nurbs(control_points, degree: int = 3, weights=None, spacing: float = 0.001):
    """(s (m,), p (m, 3)) of a NURBS sampled by arc length."""
    from flexdrake.nurbs import NurbsCurve

    w = list(weights) if weights else None
    curve = NurbsCurve(np.asarray(control_points, float), weights=w, degree=int(degree))
    L = curve.length()
    k = max(1, math.ceil(L / spacing - 1e-9))
    s = np.linspace(0.0, L, k + 1)
    return s, curve.point_at_length(s)


def plane_normal(p: np.ndarray) -> np.ndarray | None:
    """The unit normal of the best-fit plane of points (m, 3), None when they are (nearly)
    collinear."""
    X = p - p.mean(axis=0)
    _, sv, vt = np.linalg.svd(X, full_matrices=False)
    if len(sv) < 2 or sv[1] < 1e-6 * max(sv[0], 1e-12):
        return None
    return vt[2] if len(sv) > 2 else np.cross(vt[0], vt[1])


def with_leads(
    s: np.ndarray,
    p: np.ndarray,
    axis: np.ndarray,
    ref: np.ndarray | None,
    lead_in_m: float,
    lead_out_m: float,
    spacing: float = 0.001,
) -> TaskPath:
    """The work (s, p, axis, ref per sample) with a lead-in along the start's axis (from
    ``lead_in_m`` back) and a lead-out back along the end's axis."""
    parts_s, parts_p, parts_a, parts_r, parts_k = [], [], [], [], []
    s0 = 0.0
    if lead_in_m > 0:
        k = max(1, math.ceil(lead_in_m / spacing))
        u = np.linspace(0.0, lead_in_m, k + 1)[:-1]
        parts_s.append(u)
        parts_p.append(p[0] - (lead_in_m - u)[:, None] * axis[0])
        parts_a.append(np.repeat(axis[:1], k, axis=0))
        parts_r.append(None if ref is None else np.repeat(ref[:1], k, axis=0))
        parts_k.append(np.full(k, LEAD_IN))
        s0 = lead_in_m
    parts_s.append(s0 + s - s[0])
    parts_p.append(p)
    parts_a.append(axis)
    parts_r.append(ref)
    parts_k.append(np.full(len(s), WORK))
    if lead_out_m > 0:
        k = max(1, math.ceil(lead_out_m / spacing))
        u = np.linspace(0.0, lead_out_m, k + 1)[1:]
        parts_s.append(parts_s[-1][-1] + u)
        parts_p.append(p[-1] - u[:, None] * axis[-1])
        parts_a.append(np.repeat(axis[-1:], k, axis=0))
        parts_r.append(None if ref is None else np.repeat(ref[-1:], k, axis=0))
        parts_k.append(np.full(k, LEAD_OUT))
    R = None if ref is None else np.vstack(parts_r)
    return TaskPath(
        np.concatenate(parts_s), np.vstack(parts_p), np.vstack(parts_a), R, np.concatenate(parts_k)
    )


def line(a, b, axis, ref=None, spacing: float = 0.001, part: int = WORK) -> TaskPath:
    """The straight path from a to b (3,) with a constant axis (and ref)."""
    s, p = polyline(np.array([a, b], float), spacing)
    A = np.repeat(unit(axis)[None], len(s), axis=0)
    R = None if ref is None else np.repeat(unit(ref)[None], len(s), axis=0)
    return TaskPath(s, p, A, R, np.full(len(s), part))
