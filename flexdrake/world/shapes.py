"""The robot's collision primitives (from its description, ``robot.description``) in their
own frames: signed distance, inside tests and dense surface samples.

Frames follow Drake: a ``box`` (sx, sy, sz) is centred on its frame; a ``cylinder`` and a
``capsule`` (radius, length) lie along z, centred (the capsule's caps extend ``radius`` beyond
``length / 2``); a ``sphere`` (radius,) is centred.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexdrake.robot.description import rpy_matrix


@dataclass
class RobotShape:
    """One collision primitive of a link.

    link : int, index into ``Kinematics.link_names``; link_name : str
    kind : box, cylinder, capsule or sphere; dims : its Drake dimensions, metres
    R_LS (3, 3), p_LS (3,) : pose of the shape in the link frame
    """

    name: str
    link: int
    link_name: str
    kind: str
    dims: tuple[float, ...]
    R_LS: np.ndarray
    p_LS: np.ndarray

    @property
    def bounding_radius(self) -> float:
        """Radius of a sphere about the shape's origin that contains it, metres."""
        d = self.dims
        if self.kind == "box":
            return 0.5 * math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        if self.kind == "cylinder":
            return math.hypot(d[0], 0.5 * d[1])
        if self.kind == "capsule":
            return d[0] + 0.5 * d[1]
        return d[0]


def robot_shapes(robot, link_names: list[str]) -> list[RobotShape]:
    """Every collision shape of ``robot`` (a :class:`flexdrake.robot.Robot`, from its
    ``description``), with its link's index into ``link_names``."""
    out = []
    for link in robot.description.links:
        for s in link.collisions:
            out.append(
                RobotShape(
                    s.name,
                    link_names.index(link.name),
                    link.name,
                    s.kind,
                    tuple(float(v) for v in s.dims),
                    rpy_matrix(s.rpy),
                    np.asarray(s.xyz, float),
                )
            )
    return out


def signed_distance(kind: str, dims, p: np.ndarray) -> np.ndarray:
    """Signed distance (n,) from points ``p`` (n, 3) in the shape frame to the shape, metres
    (negative inside)."""
    p = np.asarray(p, float)
    if kind == "box":
        q = np.abs(p) - 0.5 * np.asarray(dims[:3], float)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)
    if kind == "cylinder":
        r, half = dims[0], 0.5 * dims[1]
        q = np.column_stack([np.hypot(p[:, 0], p[:, 1]) - r, np.abs(p[:, 2]) - half])
        return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)
    if kind == "capsule":
        r, half = dims[0], 0.5 * dims[1]
        z = np.clip(p[:, 2], -half, half)
        return np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + (p[:, 2] - z) ** 2) - r
    if kind == "sphere":
        return np.linalg.norm(p, axis=1) - dims[0]
    raise NotImplementedError(f"shape kind {kind!r}")


def _grid(a: float, b: float, step: float) -> np.ndarray:
    n = max(1, math.ceil((b - a) / step))
    return np.linspace(a, b, n + 1)


def _rect(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    U, V = np.meshgrid(u, v, indexing="ij")
    return np.column_stack([U.ravel(), V.ravel()])


def surface_samples(kind: str, dims, spacing: float) -> tuple[np.ndarray, float]:
    """Points on the shape's surface, in its frame, no farther than ``spacing`` apart along
    each parameter direction.

    Returns (points (n, 3), cover) where every surface point lies within ``cover`` metres
    of a sample (``cover`` <= spacing / sqrt(2) plus the chord error of curved faces).
    """
    pts = []
    if kind == "box":
        h = 0.5 * np.asarray(dims[:3], float)
        for ax in range(3):
            u_ax, v_ax = [a for a in range(3) if a != ax]
            uv = _rect(_grid(-h[u_ax], h[u_ax], spacing), _grid(-h[v_ax], h[v_ax], spacing))
            for sign in (-1.0, 1.0):
                f = np.empty((len(uv), 3))
                f[:, ax] = sign * h[ax]
                f[:, u_ax], f[:, v_ax] = uv[:, 0], uv[:, 1]
                pts.append(f)
        return np.concatenate(pts), spacing / math.sqrt(2.0) + 1e-9
    if kind in ("cylinder", "capsule", "sphere"):
        r = dims[0]
        half = 0.5 * dims[1] if kind != "sphere" else 0.0
        n_theta = max(8, math.ceil(2 * math.pi * r / spacing))
        theta = np.linspace(0, 2 * math.pi, n_theta, endpoint=False)
        if kind != "sphere":
            tz = _rect(theta, _grid(-half, half, spacing))
            pts.append(np.column_stack([r * np.cos(tz[:, 0]), r * np.sin(tz[:, 0]), tz[:, 1]]))
        if kind == "cylinder":
            for z in (-half, half):
                rr = _grid(0.0, r, spacing)
                for ri in rr:
                    n = max(1, math.ceil(2 * math.pi * ri / spacing))
                    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
                    pts.append(np.column_stack([ri * np.cos(t), ri * np.sin(t), np.full(n, z)]))
        else:  # hemispherical caps (or a whole sphere): latitude rings
            n_lat = max(2, math.ceil(0.5 * math.pi * r / spacing))
            for sign in (-1.0, 1.0):
                for phi in np.linspace(0.0, 0.5 * math.pi, n_lat + 1):
                    rr = r * math.cos(phi)
                    n = max(1, math.ceil(2 * math.pi * rr / spacing))
                    t = np.linspace(0, 2 * math.pi, n, endpoint=False)
                    z = sign * (half + r * math.sin(phi))
                    pts.append(np.column_stack([rr * np.cos(t), rr * np.sin(t), np.full(n, z)]))
        # every surface point is within spacing/sqrt(2) of a sample in parameter space; the
        # chord between samples is shorter than the arc, so the bound holds in space too.
        return np.concatenate(pts), spacing / math.sqrt(2.0) + 1e-9
    raise NotImplementedError(f"shape kind {kind!r}")
