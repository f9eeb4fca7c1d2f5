"""The exact second opinion of the fast path: leaf spheres against the true obstacles.

The fast path (:mod:`.fastpath`) bounds a sphere's clearance by the distance field's lower
bound at its centre, which between grid nodes may lose up to half a cell diagonal
(sqrt(3)/2 h = 21.7 mm at h = 25 mm, more than the 20 mm margin). A configuration it cannot
prove free gets a second opinion here: every final sphere below the margin (a leaf of the
robot's sphere trees, which contain the robot's primitives) is bounded by

* the exact distance from its centre to the room's triangles (open3d ``RaycastingScene``,
  the verifier's scenes: the whole room, or the room above the floor band for the crawler's
  spheres; negative inside a solid part), less float32 slack, and
* the exact distance from its centre to the unknown space (the union of the unknown voxels'
  boxes, and everything outside the voxel grid; the crawler's spheres skip voxels wholly below
  the floor band), from the voxels within reach of the sphere,

minus its radius. Every point of a sphere lies within its radius of the centre, and the
spheres contain the robot, so the smallest of these bounds is a lower bound on the robot's
clearance to the room and the unknown space: it only turns "touching" into "free" with that
proof. A configuration whose upper bound is already below the margin (a certain contact)
is not looked at again.
"""

from __future__ import annotations

import numpy as np

from flexdrake.world.field import F32_EPS_M
from flexdrake.world.signs import material

#: points per vectorised block of the unknown-voxel search (points x window voxels)
_BLOCK = 2_000_000


def room_distance(world, centres: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """(n,) lower bound (m) on the signed distance from each point (n, 3) to the room's
    triangles (the room above the floor band for the points marked ``floor`` (n,) bool):
    exact up to float32 slack; inside a solid part (or outside a hollow one) minus the
    distance to its surface; +inf where that room is empty. Near an open part the distance
    is unsigned: a sphere (centre, radius r) meets the surface only where d - r < 0, so
    :func:`sphere_lower` stays a lower bound on its clearance (never clear of a crossing)."""
    import open3d as o3d

    out = np.full(len(centres), np.inf)
    ver = world.verifier
    for fl in (False, True):
        sel = np.flatnonzero(floor == fl)
        sc = ver.floor if fl else ver.full
        if not len(sel) or sc is None:
            continue
        c = centres[sel]
        raw = sc.scene.compute_distance(o3d.core.Tensor(c.astype(np.float32))).numpy()
        raw = raw.astype(np.float64)
        d = raw - F32_EPS_M
        signed = [q for q in sc.parts if q.sign != "surface"]
        if signed:
            mat = material(signed, c)
            d[mat] = -(raw[mat] + F32_EPS_M)  # at least that deep in material
        out[sel] = d
    return out


def unknown_distance(world, centres: np.ndarray, floor: np.ndarray, reach: np.ndarray):
    """(n,) lower bound (m) on the distance from each point (n, 3) to the unknown space of
    ``world`` (its voxel grid's unknown voxels as closed boxes, and everything outside the
    grid; for points marked ``floor``, voxels wholly below the floor band are left out): exact
    up to ``reach`` (n,) m, at least ``reach`` beyond it. +inf without unknown space."""
    n = len(centres)
    grid = getattr(world, "unknown_grid", None)
    if grid is None or getattr(world, "unknown_field", None) is None or n == 0:
        return np.full(n, np.inf)
    from flexdrake.occupancy.voxels import UNKNOWN

    res = float(grid.resolution_m)
    lo, hi = grid.lo, grid.hi
    dims = np.array(grid.dims, np.int64)
    c = np.asarray(centres, float)
    # outside the grid everything is unknown: the distance to the box's outside
    in_box = np.all((c > lo) & (c < hi), axis=1)
    out = np.where(in_box, np.minimum((c - lo).min(axis=1), (hi - c).min(axis=1)), 0.0)
    # a voxel k whole voxels away along some axis lies at least (k - 1) res from the point:
    # a window of half width w holds every voxel nearer than w res (one window per width)
    ws = np.maximum(1, np.ceil(np.asarray(reach, float) / res).astype(np.int64) + 1)
    v = np.floor((c - lo) / res).astype(np.int64)
    state = grid.state
    z_floor = float(world.floor_z)
    for w in np.unique(ws).tolist():
        ax = np.arange(-w, w + 1)
        offs = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), axis=-1).reshape(-1, 3)
        idx = np.flatnonzero(ws == w)
        step = max(1, _BLOCK // len(offs))
        for s in range(0, len(idx), step):
            sl = idx[s : s + step]
            J = v[sl, None, :] + offs[None, :, :]  # (b, K, 3)
            ing = np.all((J >= 0) & (J < dims), axis=2)
            Jc = np.clip(J, 0, dims - 1)
            unk = ing & (state[Jc[..., 0], Jc[..., 1], Jc[..., 2]] == UNKNOWN)
            fl = floor[sl]
            if fl.any():  # the floor rule: voxels whose top is at or below the band
                top = lo[2] + res * (Jc[..., 2] + 1)
                unk &= ~(fl[:, None] & (top <= z_floor))
            b_lo = lo + J * res
            cc = c[sl, None, :]
            gap = np.maximum(np.maximum(b_lo - cc, cc - (b_lo + res)), 0.0)
            d = np.where(unk, np.sqrt((gap * gap).sum(axis=2)), np.inf).min(axis=1)
            out[sl] = np.minimum(out[sl], np.minimum(d, (w - 1) * res))
    return out - 1e-9


def sphere_lower(world, centres, radius, floor, need_m: float) -> np.ndarray:
    """(n,) lower bound (m) on the clearance of each sphere (centre (n, 3), radius (n,)) to
    the room and the unknown space: the exact distances from its centre less its radius;
    exact up to ``need_m`` (a larger value is a valid, looser bound)."""
    c = np.asarray(centres, float)
    r = np.asarray(radius, float)
    d = room_distance(world, c, floor)
    reach = np.maximum(need_m + r, 0.0) + 1e-6
    # the unknown space only where the room does not already keep the sphere below need_m
    ask = d - r >= need_m
    u = np.full(len(c), np.inf)
    if ask.any():
        u[ask] = unknown_distance(world, c[ask], floor[ask], reach[ask])
    return np.minimum(d, u) - r


def env_lower(world, R, p, need_m: float | None = None, verdict_only: bool = False):
    """(m,) lower bounds (m) on the robot-environment clearance of link poses R (m, nl, 3, 3),
    p (m, nl, 3): the fast path's final spheres, those below ``need_m`` (default the margin)
    bounded again by :func:`sphere_lower`; where the upper bound is already below the margin (a
    certain contact: nothing to prove) the fast path's lower bound.

    verdict_only : only whether each bound reaches ``need_m`` matters: a configuration with a
        final coarse sphere below it gets no exact pass (none could lift it), and the others
        first ask their lowest leaf alone; where that stays below ``need_m`` the rest keep
        their fast bounds (every value stays a valid lower bound; the same verdicts)."""
    m = len(R)
    margin = world.config.margin_m
    need = margin if need_m is None else float(need_m)
    if m == 0:
        return np.zeros(0)
    witness: list = []
    lower, upper, _ = world._env(R, p, horizon=0.0, witness=witness, certain=True)
    if not witness:
        return lower
    cfg = np.concatenate([w[0] for w in witness])
    node = np.concatenate([w[1] for w in witness])
    c = np.concatenate([w[2] for w in witness])
    slb = np.concatenate([w[3] for w in witness])
    t = world.tree
    low = slb < need
    # a configuration whose upper bound is below the margin touches for certain
    certain = (upper < margin)[cfg]
    ask = np.flatnonzero(low & ~certain & t.leaf[node])
    bound = slb.copy()

    def raise_(sel):
        e = sphere_lower(world, c[sel], t.radius[node[sel]], world._node_floor[node[sel]], need)
        bound[sel] = np.maximum(bound[sel], e)

    if verdict_only and len(ask):
        stuck = np.zeros(m, bool)
        stuck[cfg[low & ~t.leaf[node]]] = True
        ask = ask[~stuck[cfg[ask]]]
        if len(ask):
            o = ask[np.lexsort((slb[ask], cfg[ask]))]
            first = o[np.r_[True, cfg[o][1:] != cfg[o][:-1]]]
            raise_(first)
            done = np.zeros(m, bool)
            done[cfg[first][bound[first] < need]] = True
            ask = np.setdiff1d(ask[~done[cfg[ask]]], first, assume_unique=True)
    if len(ask):
        raise_(ask)
    out = np.full(m, np.inf)
    np.minimum.at(out, cfg, bound)
    out[upper < margin] = np.minimum(out[upper < margin], lower[upper < margin])
    return out


def contact_lower(world, raw) -> list:
    """The raw sphere contacts of :meth:`FastPath._env` (``keep_contacts``) with their lower
    bounds raised by :func:`sphere_lower`; those now at or above the margin dropped."""
    margin = world.config.margin_m
    out = []
    t = world.tree
    for cfg, node, c, lb in raw:
        lb2 = lb.copy()
        leaf = np.flatnonzero(t.leaf[node])  # coarser spheres stopped on purpose: kept
        if len(leaf):
            n = node[leaf]
            e = sphere_lower(world, c[leaf], t.radius[n], world._node_floor[n], margin)
            lb2[leaf] = np.maximum(lb[leaf], e)
        keep = lb2 < margin
        if keep.any():
            out.append((cfg[keep], node[keep], c[keep], lb2[keep]))
    return out
