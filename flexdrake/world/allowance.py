"""The workpiece allowance: a view of a world in which the workpiece may be touched inside a
zone (the kerf of a cut, the grip on a hand wheel), and everything else counts as before.

The zone ``S`` is a union of balls (centres (k, 3) along the task path, radii (k,)): the
balls' radii are first shrunk so that no other part of the environment comes within them
(their distance to the other parts' true triangles, less half the spacing of the
centres and float slack: a second part in the way is never inside the zone). The view's
environment is the room without what lies inside ``S``; every check of the world stays a
proof for that environment:

* distance fields (room, unknown space, the floor's): a point at depth ``d`` inside one ball
  is at least ``d`` from everything outside S, so its lower bound becomes max(lower, d - 1 cm)
  (1 cm shallower: the verifier's cut below keeps triangles up to a split edge inside a ball,
  and the two must agree); the upper bound is dropped (+inf) near the zone;
* the exact verifier: the workpiece's triangles wholly inside one ball are removed (what
  remains contains the room outside S; the workpiece is then an open surface);
* the unknown voxels wholly inside one ball are free.

Everything else (the robot, its sphere trees, the held object and tool views built on top of
it) is the world's.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

F32_SLACK_M = 1e-5
EDGE_M = 0.004  # the workpiece's triangles near the zone are split to this edge length
CUT_SLACK_M = EDGE_M + 0.006  # the fields' exemption is this much shallower than the cut


@dataclass
class Zone:
    """centres (k, 3) m; radii (k,) m; spacing_m: the largest gap between neighbours."""

    centres: np.ndarray
    radii: np.ndarray
    spacing_m: float

    def __post_init__(self):
        from scipy.spatial import cKDTree

        self.centres = np.asarray(self.centres, float).reshape(-1, 3)
        self.radii = np.asarray(self.radii, float).reshape(-1)
        self._tree = cKDTree(self.centres) if len(self.centres) else None
        self._rmax = float(self.radii.max()) if len(self.radii) else 0.0

    def depth(self, x: np.ndarray, k: int = 4, reach_m: float = 1.0) -> np.ndarray:
        """(n,) a lower bound on the depth of points x (n, 3) inside S (negative: at least
        that far outside the nearest balls; -inf farther than ``reach_m`` outside them)."""
        x = np.asarray(x, float)
        out = np.full(len(x), -np.inf)
        if self._tree is None or not len(x):
            return out
        # a point outside the centres' box grown by rmax + reach is farther than that from
        # every centre: -inf, as the tree's bounded query below would say (it costs a query)
        g = self._rmax + reach_m
        lo, hi = self.centres.min(axis=0) - g, self.centres.max(axis=0) + g
        sel = np.flatnonzero(np.all((x >= lo) & (x <= hi), axis=1))
        if not len(sel):
            return out
        if len(sel) < len(x):
            out[sel] = self.depth(x[sel], k, reach_m)
            return out
        kk = min(k, len(self.centres))
        d, j = self._tree.query(x, k=kk, distance_upper_bound=g)
        d = np.atleast_2d(d.T).T if kk == 1 else d
        j = np.atleast_2d(j.T).T if kk == 1 else j
        d = d.reshape(len(x), kk)
        j = j.reshape(len(x), kk)
        ok = np.isfinite(d)
        r = np.where(ok, self.radii[np.minimum(j, len(self.radii) - 1)], 0.0)
        val = np.where(ok, r - d, -np.inf)
        return val.max(axis=1)

    def near(self, x: np.ndarray, dist: np.ndarray) -> np.ndarray:
        """(n,) bool: points that may lie within ``dist`` (n,) of S."""
        return -self.depth(x) < dist + 1e-9


def capsule_zone(points: np.ndarray, radius: float, spacing_m: float = 0.005) -> Zone:
    """Balls of ``radius`` every <= spacing_m along the polyline through points (k, 3)."""
    from flexdrake.nurbs import resample_polyline

    P = np.asarray(points, float).reshape(-1, 3)
    if len(P) == 1:
        C = P
    else:
        _, C = resample_polyline(P, spacing_m)
    return Zone(C, np.full(len(C), float(radius)), spacing_m)


def merge(zones: list[Zone]) -> Zone:
    zs = [z for z in zones if len(z.centres)]
    if not zs:
        return Zone(np.zeros((0, 3)), np.zeros(0), 0.0)
    return Zone(
        np.vstack([z.centres for z in zs]),
        np.concatenate([z.radii for z in zs]),
        max(z.spacing_m for z in zs),
    )


class _ZoneField:
    """A distance field seen through the zone (see the module docstring)."""

    def __init__(self, field, zone: Zone):
        self._f = field
        self._zone = zone

    def __getattr__(self, name):
        return getattr(self._f, name)

    def node_bounds(self, x):
        """The quick bounds of the fast path's first pass: the zone's own (full) bounds; the
        field's nearest-node ones would not see the zone."""
        return self.bounds(x)

    def bounds(self, x):
        lo, hi = self._f.bounds(x)
        x = np.asarray(x, float)
        z = self._zone
        # the depth matters where it raises lo (a point less than -lo outside the balls, or
        # inside them) or where the point may lie within a finite hi of them: elsewhere it
        # is -inf (as far away) and changes nothing
        lo_, hi_ = np.ravel(lo), np.ravel(hi)
        reach = np.maximum(
            np.where(np.isfinite(lo_), -lo_, 0.0), np.where(np.isfinite(hi_), hi_, 0.0)
        )
        reach = np.clip(reach, 0.0, 1.0) + 1e-3
        d = np.full(len(x), -np.inf)
        if z._tree is not None and len(x):
            gap = np.linalg.norm(
                np.maximum(z.centres.min(axis=0) - x, 0.0)
                + np.maximum(x - z.centres.max(axis=0), 0.0),
                axis=1,
            )
            sel = np.flatnonzero(gap <= z._rmax + reach)
            if len(sel):
                # the nearest ball's depth is a lower bound of the k nearest balls' (smaller
                # exemptions, fewer upper bounds voided: conservative); the 4 nearest where
                # the point is in or next to the zone
                d1 = z.depth(x[sel], k=1, reach_m=float(reach[sel].max()))
                near = np.flatnonzero(d1 > -0.02)
                if len(near):
                    d1[near] = z.depth(x[sel[near]], reach_m=0.03)
                d[sel] = d1
        # the exemption reaches CUT_SLACK_M less deep than the verifier's cut (a kept
        # triangle, split to EDGE_M, lies within that of the balls' boundary): the two agree
        d = d.reshape(np.shape(lo)) - CUT_SLACK_M
        lo = np.maximum(lo, d)
        hi = np.where(-d < hi + 1e-9, np.inf, hi)
        return lo, hi


def _shrink(world, zone: Zone, workpiece: str) -> Zone:
    """The zone's radii shrunk to keep clear of every part other than ``workpiece``."""
    import open3d as o3d

    from flexdrake.world.verify import _make_scene

    full = world.verifier.full
    if full is None:
        return zone
    others = [p for p in full.parts if p.name != workpiece]
    if not others:
        return zone
    sc = _make_scene(others)
    d = sc.scene.compute_distance(o3d.core.Tensor(zone.centres.astype(np.float32))).numpy()
    d = d.astype(float) - F32_SLACK_M
    r = np.minimum(zone.radii, np.maximum(d, 0.0))
    return Zone(zone.centres, r, zone.spacing_m)


def _slice(V, F, n, o):
    """(V, F) of the part of the triangles (V, F) on the side n . (x - o) >= 0."""
    import trimesh

    if not len(F):
        return V, F
    out = trimesh.intersections.slice_faces_plane(V, F, np.asarray(n, float), np.asarray(o, float))
    return np.asarray(out[0], float), np.asarray(out[1], np.int64)


def _refine_near(V, F, zone: Zone, edge_m: float):
    """(V, F) with the triangles within the zone's box (grown by edge_m) cut out at the box
    and split until no edge is longer than edge_m; the rest as it is (the pieces outside the
    box too). The cut then follows the zone's boundary to within edge_m."""
    import trimesh

    lo = zone.centres.min(axis=0) - zone.radii.max() - edge_m
    hi = zone.centres.max(axis=0) + zone.radii.max() + edge_m
    Vf = V[F]
    near = np.flatnonzero(
        np.all(Vf.max(axis=1) >= lo, axis=1) & np.all(Vf.min(axis=1) <= hi, axis=1)
    )
    if not len(near):
        return V, F
    pieces = []  # (V, F) kept as they are
    cur = (V, F[near])
    for axis in range(3):
        for sign, bound in ((1.0, lo), (-1.0, hi)):
            nrm = np.zeros(3)
            nrm[axis] = sign
            o = np.zeros(3)
            o[axis] = bound[axis]
            pieces.append(_slice(*cur, -nrm, o))  # outside this face of the box
            cur = _slice(*cur, nrm, o)
    Vs, Fs = (
        trimesh.remesh.subdivide_to_size(cur[0], cur[1], max_edge=edge_m, max_iter=20)
        if len(cur[1])
        else cur
    )
    pieces.append((np.asarray(Vs, float), np.asarray(Fs, np.int64)))
    outV, outF, off = [V], [np.delete(F, near, axis=0)], len(V)
    for pv, pf in pieces:
        if len(pf):
            outV.append(pv)
            outF.append(pf + off)
            off += len(pv)
    return np.vstack(outV), np.vstack(outF)


def _cut_part(part, zone: Zone, edge_m: float = EDGE_M):
    """The FieldPart without its triangles wholly inside one ball (an open surface); the
    triangles near the zone are split to ``edge_m`` first."""
    from flexdrake.world.field import FieldPart

    V, F = part.vertices, part.faces
    if not len(F) or zone._tree is None:
        return part
    V, F = _refine_near(np.asarray(V, float), np.asarray(F, np.int64), zone, edge_m)
    # only a triangle wholly inside the zone's box can be wholly inside one of its balls
    lo = zone.centres.min(axis=0) - zone.radii.max()
    hi = zone.centres.max(axis=0) + zone.radii.max()
    vin = np.all((V >= lo) & (V <= hi), axis=1)
    cand = np.flatnonzero(vin[F].all(axis=1))
    inside = np.zeros(len(F), bool)
    if not len(cand):
        return part
    Vc = V[F[cand]]
    cen = Vc.mean(axis=1)
    kk = min(4, len(zone.centres))
    _, j = zone._tree.query(cen, k=kk)
    j = j.reshape(len(cand), kk)
    hit = np.zeros(len(cand), bool)
    for c in range(kk):
        jc = j[:, c]
        ok = jc < len(zone.centres)
        jc = np.minimum(jc, len(zone.centres) - 1)
        r = zone.radii[jc] - F32_SLACK_M
        dv = np.linalg.norm(Vc - zone.centres[jc][:, None, :], axis=2).max(axis=1)
        hit |= ok & (dv <= r)
    inside[cand] = hit
    if not inside.any():
        return part
    keep = F[~inside]
    used = np.unique(keep)
    remap = np.full(len(V), -1, np.int64)
    remap[used] = np.arange(len(used))
    return FieldPart(part.name, V[used], remap[keep], "surface")


def with_allowance(world, zone: Zone, workpiece: str):
    """A view of ``world`` (a World, not a held view) in which the environment inside
    ``zone`` (shrunk away from every part but ``workpiece``) does not count. Returns
    (view, the shrunk zone)."""
    from flexdrake.world.verify import ExactVerifier

    zone = _shrink(world, zone, workpiece)
    view = copy.copy(world)
    for name in (
        "field",
        "floor_field",
        "unknown_field",
        "floor_unknown_field",
        "_room_field",
        "_room_floor_field",
    ):
        f = getattr(world, name, None)
        if f is not None:
            setattr(view, name, _ZoneField(f, zone))
    ver = world.verifier
    if ver.full is not None:
        parts = [(_cut_part(p, zone) if p.name == workpiece else p) for p in ver.full.parts]
        v2 = ExactVerifier(
            ver.shapes, parts, [], ver.floor_links, ver.spacing_m, (ver.samples, ver.cover_m)
        )
        v2.floor = ver.floor
        view.verifier = v2
    grid = getattr(world, "unknown_grid", None)
    if grid is not None:
        from flexdrake.occupancy.voxels import FREE, UNKNOWN

        g2 = copy.copy(grid)
        state = grid.state.copy()
        unk = np.argwhere(state == UNKNOWN)
        res = float(grid.resolution_m)
        lo = np.asarray(grid.origin, float)
        if len(unk) and zone._tree is not None:
            cen = lo + (unk + 0.5) * res
            box = np.all(
                (cen > zone.centres.min(axis=0) - zone._rmax)
                & (cen < zone.centres.max(axis=0) + zone._rmax),
                axis=1,
            )
            sel = np.flatnonzero(box)
            if len(sel):
                d = zone.depth(cen[sel])
                free = sel[d >= math.sqrt(3.0) * 0.5 * res + 1e-9]
                state[tuple(unk[free].T)] = FREE
        g2.state = state
        view.unknown_grid = g2
    view.allowance_zone = zone
    view.allowance_workpiece = workpiece
    return view, zone
