"""The exact verifier, independent of the distance field and the sphere trees.

Each robot collision primitive is sampled densely on its surface (every surface point within
``cover`` <= spacing / sqrt(2) of a sample); open3d's ``RaycastingScene`` gives each sample's
distance and closest point on the TRUE triangles of every part; samples inside a solid part
(ray parity) count as negative; environment vertices inside a primitive (a triangle wholly
inside it) count as penetration. The crawler's primitives are checked against the
environment above the floor band only (see :mod:`flexdrake.world.world`).

The result brackets the true clearance: ``lower_m = sampled - cover <= true <= sampled``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexdrake.world.field import FieldPart, material
from flexdrake.world.shapes import RobotShape, signed_distance, surface_samples


@dataclass
class _Scene:
    scene: object
    names: list[str]  # geometry id -> part name
    parts: list[FieldPart]
    vertices: np.ndarray
    vertex_part: np.ndarray
    tree: object


def _make_scene(parts: list[FieldPart]) -> _Scene | None:
    import open3d as o3d
    from scipy.spatial import cKDTree

    if not parts:
        return None
    scene = o3d.t.geometry.RaycastingScene()
    names = []
    for p in parts:
        gid = scene.add_triangles(
            o3d.core.Tensor(p.vertices.astype(np.float32)),
            o3d.core.Tensor(p.faces.astype(np.uint32)),
        )
        if gid != len(names):
            raise RuntimeError("open3d geometry ids are not sequential")
        names.append(p.name)
    V = np.concatenate([p.vertices for p in parts])
    vp = np.concatenate([np.full(len(p.vertices), i) for i, p in enumerate(parts)])
    return _Scene(scene, names, parts, V, vp, cKDTree(V))


@dataclass
class ShapeResult:
    """Per primitive: sampled clearance (m; negative: penetration), the part, the robot
    sample point and the closest environment point (world)."""

    shape: str
    link: str
    part: str
    distance_m: float
    point_robot_W: np.ndarray
    point_env_W: np.ndarray


class ExactVerifier:
    """Exact clearance of the robot's primitives to the true environment triangles."""

    def __init__(
        self,
        shapes: list[RobotShape],
        parts: list[FieldPart],
        floor_parts: list[FieldPart],
        floor_links: set[str],
        spacing_m: float = 0.005,
    ):
        self.shapes = shapes
        self.floor_links = floor_links
        self.full = _make_scene(parts)
        self.floor = _make_scene(floor_parts)
        self.samples = []
        self.cover_m = 0.0
        for s in shapes:
            pts, cover = surface_samples(s.kind, s.dims, spacing_m)
            self.samples.append(pts)
            self.cover_m = max(self.cover_m, cover)

    def shape_results(self, R_WL: np.ndarray, p_WL: np.ndarray, horizon_m: float):
        """One :class:`ShapeResult` per primitive whose clearance may be below ``horizon_m``
        (the others are certainly farther), and the smallest lower bound of those skipped
        (centre distance minus bounding radius; inf if none). R_WL (n_links, 3, 3),
        p_WL (n_links, 3)."""
        import open3d as o3d

        out = []
        skipped = np.inf
        for s, pts_S in zip(self.shapes, self.samples, strict=True):
            sc = self.floor if s.link_name in self.floor_links else self.full
            if sc is None:
                continue
            R = R_WL[s.link] @ s.R_LS
            p = R_WL[s.link] @ s.p_LS + p_WL[s.link]
            d0 = sc.scene.compute_distance(o3d.core.Tensor(p[None].astype(np.float32))).numpy()
            if float(d0[0]) - s.bounding_radius > horizon_m:
                skipped = min(skipped, float(d0[0]) - s.bounding_radius)
                continue
            P = pts_S @ R.T + p
            res = sc.scene.compute_closest_points(o3d.core.Tensor(P.astype(np.float32)))
            cp = res["points"].numpy().astype(np.float64)
            gid = res["geometry_ids"].numpy().astype(np.int64)
            d = np.linalg.norm(P - cp, axis=1)
            signed = [q for q in sc.parts if q.sign != "surface"]
            if signed:
                inside = material(signed, P)
                d[inside] = -d[inside]
            k = int(np.argmin(d))
            best = ShapeResult(s.name, s.link_name, sc.names[gid[k]], float(d[k]), P[k], cp[k])
            # environment vertices inside the primitive (a triangle wholly inside it)
            near = sc.tree.query_ball_point(p, s.bounding_radius)
            if near:
                near = np.asarray(near)
                V_S = (sc.vertices[near] - p) @ R
                sd = signed_distance(s.kind, s.dims, V_S)
                j = int(np.argmin(sd))
                if sd[j] < 0 and sd[j] < best.distance_m:
                    v = sc.vertices[near[j]]
                    best = ShapeResult(
                        s.name, s.link_name, sc.names[sc.vertex_part[near[j]]], float(sd[j]), v, v
                    )
            out.append(best)
        return out, skipped
