"""The exact verifier, independent of the distance field and the sphere trees.

Each robot collision primitive is sampled densely on its surface (every surface point within
``cover`` <= spacing / sqrt(2) of a sample); open3d's ``RaycastingScene`` gives each sample's
distance and closest point on the TRUE triangles of every part; samples inside a solid part
(ray parity) count as negative; environment vertices inside a primitive (a triangle wholly
inside it) count as penetration. The crawler's primitives are checked against the
environment above the floor band only (see :mod:`flexdrake.world.world`).

Touching is decided from the triangles, not from the samples: a sample's distance is about
zero wherever a triangle cuts through the primitive, however deep. Wherever some sample lies
within ``cover`` of the triangles (or a vertex lies inside), every triangle that may meet the
primitive is tested exactly against it (:mod:`flexdrake.world.intersect`). If no sample is
that near and no vertex inside, no triangle meets the primitive (a triangle meeting it either
crosses its surface, within ``cover`` of a sample, or lies wholly inside, vertices and all).
So a primitive is touching exactly when it meets a triangle, or lies inside material.

The figure of a primitive (``distance_m``):

* clear of the room: the sampled distance; the truth lies in [sampled - cover, sampled];
* a closed part (``solid``/``hollow``: inside is known): the signed clearance, negative in
  material: the deepest sample (the truth is at most that: the robot reaches at least that
  deep), or -``PROVEN_M`` where a triangle crossing the primitive proves contact but no
  sample resolves the depth (a part thinner than the sample spacing);
* an open part (``surface``, a scan: no inside): a distance, not a signed clearance; where
  the surface cuts into the primitive it is minus the surface's depth inside the primitive
  (a lower bound on that depth, at least ``PROVEN_M``). ``signed`` is False for these.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from flexdrake.world.field import F32_EPS_M, FieldPart
from flexdrake.world.intersect import TriangleIndex, extent, triangle_depth
from flexdrake.world.shapes import RobotShape, signed_distance, surface_samples
from flexdrake.world.signs import material

#: the figure (m, negative) of a contact proven by a crossing triangle whose depth the
#: samples cannot resolve
PROVEN_M = 1e-6


@dataclass
class _Scene:
    scene: object
    names: list[str]  # geometry id -> part name
    parts: list[FieldPart]
    vertices: np.ndarray
    vertex_part: np.ndarray
    _tree: object = None
    _index: TriangleIndex | None = None

    @property
    def tree(self):
        """A KD-tree of the vertices (scipy ``cKDTree``; built on first use: the fast path
        never needs it)."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.vertices)
        return self._tree

    @property
    def index(self) -> TriangleIndex:
        """Every triangle by position (built on first use)."""
        if self._index is None:
            self._index = TriangleIndex(self.parts)
        return self._index

    def closed(self, part: int) -> bool:
        return self.parts[part].sign != "surface"


def _make_scene(parts: list[FieldPart]) -> _Scene | None:
    import open3d as o3d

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
    return _Scene(scene, names, parts, V, vp)


@dataclass
class ShapeResult:
    """Per primitive: its clearance figure (m; negative: touching, see the module
    docstring), the part, the robot point and the environment point (world); ``signed``:
    the figure is a signed clearance (a closed part), not a distance to an open surface;
    ``touching``: the primitive meets the room (proven)."""

    shape: str
    link: str
    part: str
    distance_m: float
    point_robot_W: np.ndarray
    point_env_W: np.ndarray
    signed: bool = True
    touching: bool = False


@dataclass
class _Samples:
    """A primitive's surface samples grouped into patches (cells of ``PATCH_M``)."""

    points: np.ndarray  # (n, 3) shape frame
    order: np.ndarray  # sample indices grouped by patch
    starts: np.ndarray  # (k + 1,) patch boundaries in ``order``
    centre: np.ndarray  # (k, 3) patch centres, shape frame
    radius: np.ndarray  # (k,) every sample of a patch lies within this of its centre


PATCH_M = 0.08


def _patches(points: np.ndarray) -> _Samples:
    key = np.floor(points / PATCH_M).astype(np.int64)
    _, label = np.unique(key, axis=0, return_inverse=True)
    label = label.reshape(-1)
    order = np.argsort(label, kind="stable")
    counts = np.bincount(label)
    starts = np.concatenate([[0], np.cumsum(counts)])
    spans = list(itertools.pairwise(starts))
    centre = np.array([points[order[a:b]].mean(axis=0) for a, b in spans])
    radius = np.array(
        [
            np.linalg.norm(points[order[a:b]] - c, axis=1).max()
            for (a, b), c in zip(spans, centre, strict=True)
        ]
    )
    return _Samples(points, order, starts, centre, radius + 1e-9)


def shape_samples(shapes: list[RobotShape], spacing_m: float) -> tuple[list[_Samples], float]:
    """Every primitive's surface samples in patches, and the cover (m): every surface point
    lies within it of a sample. Robot-only (the world keeps them on the robot)."""
    out, cover_m = [], 0.0
    for s in shapes:
        pts, cover = surface_samples(s.kind, s.dims, spacing_m)
        out.append(_patches(pts))
        cover_m = max(cover_m, cover)
    return out, cover_m


class ExactVerifier:
    """Exact clearance of the robot's primitives to the true environment triangles.

    Samples are grouped in patches; a patch whose centre is farther than the horizon plus its
    radius from every triangle is not sampled (its clearance is above the horizon), but its
    centre's side (inside material or not) is still tested: the whole patch shares it."""

    def __init__(
        self,
        shapes: list[RobotShape],
        parts: list[FieldPart],
        floor_parts: list[FieldPart],
        floor_links: set[str],
        spacing_m: float = 0.005,
        samples: tuple[list[_Samples], float] | None = None,
    ):
        self.shapes = shapes
        self.floor_links = floor_links
        self.full = _make_scene(parts)
        self.floor = _make_scene(floor_parts)
        self.spacing_m = spacing_m
        self.samples, self.cover_m = samples or shape_samples(shapes, spacing_m)

    def shape_results(self, R_WL: np.ndarray, p_WL: np.ndarray, horizon_m: float):
        """One :class:`ShapeResult` per primitive whose clearance may be below ``horizon_m``
        (the others are certainly farther), and the smallest lower bound of those skipped
        (inf if none). R_WL (n_links, 3, 3), p_WL (n_links, 3)."""
        import open3d as o3d

        out = []
        skipped = np.inf
        for s, smp in zip(self.shapes, self.samples, strict=True):
            sc = self.floor if s.link_name in self.floor_links else self.full
            if sc is None:
                continue
            R = R_WL[s.link] @ s.R_LS
            p = R_WL[s.link] @ s.p_LS + p_WL[s.link]
            signed = [q for q in sc.parts if q.sign != "surface"]
            C = smp.centre @ R.T + p
            dc = sc.scene.compute_distance(o3d.core.Tensor(C.astype(np.float32))).numpy()
            lb_patch = dc.astype(np.float64) - smp.radius
            far = lb_patch > horizon_m
            cands: list[ShapeResult] = []
            near_surface = False
            if far.any():
                deep = material(signed, C[far]) if signed else np.zeros(far.sum(), bool)
                if deep.any():  # whole patches inside material (no surface crosses them)
                    ks = np.flatnonzero(far)[deep]
                    idx = np.concatenate([smp.order[smp.starts[k] : smp.starts[k + 1]] for k in ks])
                    P = smp.points[idx] @ R.T + p
                    got = sc.scene.compute_closest_points(o3d.core.Tensor(P.astype(np.float32)))
                    cp = got["points"].numpy().astype(np.float64)
                    dd = np.linalg.norm(P - cp, axis=1)
                    j = int(np.argmax(dd))  # the deepest sample: its depth in material
                    part = sc.names[int(got["geometry_ids"].numpy()[j])]
                    fig = -(float(dd[j]) - F32_EPS_M)
                    cands.append(
                        ShapeResult(s.name, s.link_name, part, fig, P[j], cp[j], True, True)
                    )
                else:
                    skipped = min(skipped, float(lb_patch[far].min()))
            near = np.flatnonzero(~far)
            if len(near):
                idx = np.concatenate([smp.order[smp.starts[k] : smp.starts[k + 1]] for k in near])
                P = smp.points[idx] @ R.T + p
                res = sc.scene.compute_closest_points(o3d.core.Tensor(P.astype(np.float32)))
                cp = res["points"].numpy().astype(np.float64)
                gid = res["geometry_ids"].numpy().astype(np.int64)
                d = np.linalg.norm(P - cp, axis=1)
                near_surface = bool(d.min() <= self.cover_m + 2.0 * F32_EPS_M)
                if signed:
                    d = self._sign(signed, smp, near, P, d)
                k = int(np.argmin(d))
                g = int(gid[k])
                closed = sc.closed(g)
                cands.append(
                    ShapeResult(
                        s.name, s.link_name, sc.names[g], float(d[k]), P[k], cp[k], closed, d[k] < 0
                    )
                )
            # environment vertices inside the primitive (a triangle wholly inside it)
            inside = sc.tree.query_ball_point(p, s.bounding_radius)
            if inside:
                inside = np.asarray(inside)
                V_S = (sc.vertices[inside] - p) @ R
                sd = signed_distance(s.kind, s.dims, V_S)
                j = int(np.argmin(sd))
                if sd[j] < 0:
                    v = sc.vertices[inside[j]]
                    g = int(sc.vertex_part[inside[j]])
                    cands.append(
                        ShapeResult(
                            s.name, s.link_name, sc.names[g], float(sd[j]), v, v, sc.closed(g), True
                        )
                    )
                    near_surface = True
            if near_surface:  # a triangle may cross the primitive: test them exactly
                hit = self._crossing(s, sc, R, p)
                if hit is not None:
                    cands.append(hit)
            if cands:
                out.append(_best(cands))
        return out, skipped

    def _crossing(self, s: RobotShape, sc: _Scene, R, p) -> ShapeResult | None:
        """The deepest triangle crossing the primitive ``s`` at pose (R (3, 3), p (3,)) as a
        ShapeResult (see the module docstring for its figure), or None if none does."""
        ix = sc.index
        idx = ix.near(p, s.bounding_radius)
        if not len(idx):
            return None
        T = (ix.V[ix.F[idx]] - p) @ R  # (k, 3, 3) in the primitive's frame
        h = extent(s.kind, s.dims)
        box = np.all((T.min(axis=1) <= h) & (T.max(axis=1) >= -h), axis=1)
        idx, T = idx[box], T[box]
        hit, depth = triangle_depth(s.kind, s.dims, T)
        if not hit.any():
            return None
        part = ix.part[idx]
        closed = np.array([sc.closed(g) for g in range(len(sc.parts))], bool)[part]
        # open parts: minus the surface's depth in the primitive; closed ones: proof only
        fig = np.where(closed, -PROVEN_M, -np.maximum(depth, PROVEN_M))
        fig = np.where(hit, fig, np.inf)
        k = int(np.argmin(fig))
        point = (T[k].mean(axis=0) @ R.T) + p
        g = int(part[k])
        return ShapeResult(
            s.name, s.link_name, sc.names[g], float(fig[k]), point, point, bool(closed[k]), True
        )

    def _sign(self, signed, smp: _Samples, near, P, d):
        """Negate the samples inside material. A patch whose samples all stay farther than
        2 x spacing from the triangles cannot cross a surface: one test decides it."""
        d = d.copy()
        pos = 0
        reps, rep_rows, full_rows = [], [], []
        for k in near:
            n = smp.starts[k + 1] - smp.starts[k]
            rows = np.arange(pos, pos + n)
            if d[rows].min() > 2.0 * self.spacing_m:
                reps.append(rows[0])
                rep_rows.append(rows)
            else:
                full_rows.append(rows)
            pos += n
        if reps:
            inside = material(signed, P[np.array(reps)])
            for flag, rows in zip(inside, rep_rows, strict=True):
                if flag:
                    d[rows] = -d[rows]
        if full_rows:
            rows = np.concatenate(full_rows)
            inside = material(signed, P[rows])
            d[rows[inside]] = -d[rows[inside]]
        return d


def _best(cands: list[ShapeResult]) -> ShapeResult:
    """The smallest figure; touching wins over not touching, and a signed figure over an
    unsigned one of the same value."""
    best = min(cands, key=lambda r: (r.distance_m, not r.signed))
    best.touching = any(r.touching for r in cands) or best.distance_m < 0
    if best.touching and best.distance_m >= 0:  # pragma: no cover (a touching one is lower)
        best.distance_m = -PROVEN_M
    return best
