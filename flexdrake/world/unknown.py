"""Unknown space in the collision world: an obstacle of its own, merged into the room's field.

With ``unknown="unsafe"`` (the default for environments whose scans came with stations), a
robot part that overlaps space no scanner saw is not free. The unknown space's distances are
bounded at the room field's nodes and merged into them by ``min``: the distance to the union
of the room and the unknown space is the smaller of the two distances, still 1-Lipschitz, and
the field's between-node bounds (Lipschitz, Jensen) hold for it, so ``check`` and
``check_many`` cost the same as without unknown space. Outside the room's grid everything is
unknown (lower bound -inf). Contacts whose nearer obstacle is the unknown space get ``kind:
"unknown"`` with the centre of the nearest unknown voxel.

How the node values are made (:func:`unknown_on_lattice`; the room's lattice is aligned with
the voxels, e.g. h = 2.5 cm in 5 cm voxels): within the world's band (plus a cell diagonal)
of unknown space they are exact, from a windowed distance transform of the lattice points
that touch an unknown cell (:func:`window_sq_edt`: the nearest point of a union of
lattice-aligned cubes to a lattice point is a lattice point); farther out, and inside unknown
space, they are 1-Lipschitz bounds from the exact values at the voxel corners
(:func:`~flexdrake.world.unknown.unknown_field`), off by at most twice the distance to the
nearest corner (:func:`far_gap_m`; ``deviation_bound_far_m`` says so). The world computes them
before its room fields (:class:`LatticeBounds`), so that band nodes where unknown space is
nearer than the room skip their exact room distance: the merged node is the same.

The robot's own start pose sits where the scanner could not see: :func:`mark_known_free`
marks the space the robot's spheres take at a configuration, padded by a clearance, as known
free (the robot was standing there).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import warnings

import numpy as np

from flexdrake.errors import InputError
from flexdrake.occupancy.voxels import VoxelGrid

MODES = ("unsafe", "free")
#: the unknown distances merged into a field are exact up to this far from unknown space
#: (m; the world passes its band plus a cell diagonal); beyond, 1-Lipschitz bounds from the
#: voxel corners (off by at most a voxel's half diagonal either way)
EXACT_M = 0.25


def rays_of_files(environment, unit: str = "m", placement=None):
    """An :class:`~flexdrake.occupancy.map.OccupancyMap` of the scan files among
    ``environment`` (a path, or a list holding paths; meshes and objects are skipped), each scan
    from its station, placed like the parts (unit, ``placement``); None when none has a
    station."""
    import os
    from pathlib import Path

    from flexdrake.environment.container import Environment, is_mesh_file

    items = environment if isinstance(environment, list | tuple) else [environment]
    files = [Path(f) for f in items if isinstance(f, str | os.PathLike)]
    env = Environment()
    for f in files:
        if not f.is_file() or is_mesh_file(f):
            continue
        from flexdrake import scans

        if placement is not None and not placement.is_identity:
            import dataclasses as dc

            from flexdrake.scans.placement import apply_placement_many

            clouds = scans.read_scans(f, unit=placement.unit)
            clouds = apply_placement_many(clouds, dc.replace(placement, unit="m"))[0]
        else:
            clouds = scans.read_scans(f, unit=unit)
        env.add_rays(clouds)
    from flexdrake.occupancy.map import occupancy_map

    return occupancy_map(env)


def check_mode(mode: str | None) -> str | None:
    if mode is not None and mode not in MODES:
        raise InputError(f"unknown = {mode!r}: expected one of {MODES}")
    return mode


def _axis_slice(axis: int, a, b) -> tuple:
    s = [slice(None)] * 3
    s[axis] = slice(a, b)
    return tuple(s)


def window_sq_edt(features: np.ndarray, w: int) -> np.ndarray:
    """Squared Euclidean index distance from every node of a 3-d lattice to the nearest True
    node of ``features`` whose offset is at most ``w`` along every axis, capped at w^2 + 1
    (uint8 for w <= 11, else uint16). Exact wherever the distance is <= w nodes (the nearest
    feature then lies in the window); a value w^2 + 1 says "more than w". Three separable
    min-plus passes over the window (2 w shifts each): ~10x faster than a full transform."""
    cap = w * w + 1
    dt = np.uint8 if cap + w * w <= np.iinfo(np.uint8).max else np.uint16
    g = np.where(features, dt(0), dt(cap))
    tmp = np.empty_like(g)
    for axis in range(3):
        src, out = g, g.copy()
        for s in range(1, min(w, g.shape[axis] - 1) + 1):
            s2 = dt(s * s)
            lo, hi = _axis_slice(axis, None, -s), _axis_slice(axis, s, None)
            np.add(src[lo], s2, out=tmp[lo])
            np.minimum(out[hi], tmp[lo], out=out[hi])
            np.add(src[hi], s2, out=tmp[hi])
            np.minimum(out[lo], tmp[hi], out=out[lo])
        # values above w^2 only say "farther than w": capping them keeps the sums in range
        np.minimum(out, dt(cap), out=out)
        g = out
    return g


def _touch(cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(touch_in, inside), (a + 1, b + 1, c + 1) bool: the corners of the cells (a, b, c) that
    touch a True cell / whose cells are all True (the cells around count as True)."""
    P = np.pad(cells, 1, constant_values=True)
    t_in, t_all = P, P
    for axis in range(3):
        a, b = _axis_slice(axis, None, -1), _axis_slice(axis, 1, None)
        t_in = t_in[a] | t_in[b]
        t_all = t_all[a] & t_all[b]
    return t_in, t_all


def _coarse_bounds(unk, grid, origin, h: float, dims) -> tuple[np.ndarray, np.ndarray]:
    """(lower (dims), upper (dims)) float32 bounds on the signed distance to unknown space at
    the nodes ``origin + h * index`` of a lattice aligned with the voxels (k = voxel / h
    nodes per voxel), from the unknown field's exact voxel-corner values: 1-Lipschitz, over
    the (up to 8) voxel corners around each node, lo = max (lo_c - |p - c|), hi = min (hi_c +
    |p - c|). Corners beyond the grid (all unknown) are extrapolated the same way."""
    k = round(grid.resolution_m / h)
    off = np.rint((np.asarray(origin, float) - grid.lo) / h).astype(np.int64)
    dims = np.asarray(dims, np.int64)
    nc = np.array(unk.lo.shape, np.int64)
    p_lo = np.maximum(0, -np.floor_divide(off, k))
    p_hi = np.maximum(0, np.floor_divide(dims - 1 + off, k) + 2 - nc)
    pad = [(int(a), int(b)) for a, b in zip(p_lo, p_hi, strict=True)]
    gap = [
        k * h * np.maximum(np.maximum(-np.arange(-a, n + b), np.arange(-a, n + b) - (n - 1)), 0)
        for (a, b), n in zip(pad, nc.tolist(), strict=True)
    ]
    far = np.sqrt(
        gap[0][:, None, None] ** 2 + gap[1][None, :, None] ** 2 + gap[2][None, None, :] ** 2
    ).astype(np.float32)
    c_lo = np.pad(unk.lo, pad, mode="edge") - far
    c_hi = np.pad(unk.hi, pad, mode="edge") + far
    lo = np.empty(tuple(dims.tolist()), np.float32)
    hi = np.empty_like(lo)
    for o in itertools.product(*[range(k)] * 3):
        start = [int((oa - f) % k) for oa, f in zip(o, off.tolist(), strict=True)]
        n = [len(range(s, int(d), k)) for s, d in zip(start, dims.tolist(), strict=True)]
        if min(n) == 0:
            continue
        v0 = [(s + f - oa) // k + pl for s, f, oa, pl in zip(start, off, o, p_lo, strict=True)]
        fine = tuple(slice(s, None, k) for s in start)
        best_lo = best_hi = None
        for b in itertools.product(*[(0, 1) if oa else (0,) for oa in o]):
            r = h * math.sqrt(
                sum((oa if ba == 0 else k - oa) ** 2 for oa, ba in zip(o, b, strict=True))
            )
            sl = tuple(
                slice(int(v + ba), int(v + ba + m)) for v, ba, m in zip(v0, b, n, strict=True)
            )
            a_lo, a_hi = c_lo[sl] - np.float32(r), c_hi[sl] + np.float32(r)
            best_lo = a_lo if best_lo is None else np.maximum(best_lo, a_lo)
            best_hi = a_hi if best_hi is None else np.minimum(best_hi, a_hi)
        lo[fine], hi[fine] = best_lo, best_hi
    return lo, hi


def unknown_on_lattice(unk, grid, origin, h: float, dims, z_min=None, exact_m=EXACT_M):
    """(lower (dims), upper (dims)) float32 bounds on the signed distance (m) to the unknown
    space of ``grid`` at the nodes ``origin + h * index`` of a lattice aligned with its voxels
    (:func:`~flexdrake.world.unknown.aligned`), and the exact range (m). ``unk`` is
    :func:`~flexdrake.world.unknown.unknown_field` of the grid (the same ``z_min``).

    Within ``exact_m`` of unknown space the values are exact (up to float32 slack): the
    nearest point of a union of lattice-aligned cubes to a lattice point is a lattice point,
    so a distance transform of the nodes that touch an unknown cell is exact, and a windowed
    one (:func:`window_sq_edt`) is exact up to its window. Beyond it, and inside unknown space,
    the 1-Lipschitz bounds from the voxel corners' exact values
    (:func:`_coarse_bounds`: off by at most twice the distance to the nearest corner)."""
    from flexdrake.world.field import F32_EPS_M

    eps = np.float32(F32_EPS_M)
    w = max(1, int(np.ceil(exact_m / h - 1e-9)))
    dims = np.asarray(dims, np.int64)
    origin = np.asarray(origin, float)
    # the lattice is extended by w + 1 nodes where the voxel grid reaches beyond it, so that
    # the window sees every unknown cell within w of a node (beyond the grid all is unknown:
    # the cells around the extended lattice count as unknown, w + 1 away from its nodes)
    top = origin + h * (dims - 1)
    e_lo = np.clip(np.ceil((origin - grid.lo) / h - 1e-6), 0, w + 1).astype(np.int64)
    e_hi = np.clip(np.ceil((grid.hi - top) / h - 1e-6), 0, w + 1).astype(np.int64)
    cells = unknown_cells(grid, origin - e_lo * h, h, dims + e_lo + e_hi, z_min)
    t_in, inside = _touch(cells)
    del cells
    sq = window_sq_edt(t_in, w)
    crop = tuple(slice(int(a), int(a + n)) for a, n in zip(e_lo, dims, strict=True))
    sq, t_in, inside = sq[crop], t_in[crop], inside[crop]
    lb, ub = _coarse_bounds(unk, grid, origin, h, dims)
    exact = sq <= w * w
    table = (np.sqrt(np.arange(w * w + 2, dtype=np.float64)) * h).astype(np.float32)
    d = table[sq]
    del sq
    # beyond the window: more than w h away, and the voxel corners' bounds
    lo_u = np.where(exact, d, np.maximum(lb, np.float32(w * h)))
    hi_u = np.where(exact, d, ub)
    del d, exact
    lo_u[inside] = np.minimum(lb[inside], 0.0)  # inside unknown space: depth bounds
    del lb, ub
    edge = t_in & ~inside
    lo_u[edge] = 0.0
    lo_u -= eps
    hi_u += eps
    hi_u[inside] = 0.0  # inside: only <= 0 is known
    hi_u[edge] = eps
    return lo_u, hi_u, w * h


def far_gap_m(grid, h: float) -> float:
    """Worst upper - lower node gap (m) of :func:`unknown_on_lattice` beyond its exact range
    (twice the distance to the nearest voxel corner, and the float32 slack)."""
    from flexdrake.world.field import F32_EPS_M

    k = round(grid.resolution_m / h)
    return 2.0 * math.sqrt(3.0) * (k // 2) * h + 4 * F32_EPS_M


class LatticeBounds:
    """The unknown space of ``grid`` (floor rule ``z_min``) on room lattices, computed once:
    ``self(origin, h, dims)`` gives :func:`unknown_on_lattice`'s (lower, upper) (cached for the
    last lattice), ``field`` the unknown field itself. The world passes it to
    :func:`~flexdrake.world.field.build_field` (``other``) and then merges the same arrays."""

    def __init__(self, grid, z_min=None, exact_m: float = EXACT_M):
        self.grid, self.z_min, self.exact_m = grid, z_min, float(exact_m)
        self._field = None
        self._key = self._value = None

    @property
    def field(self):
        if self._field is None:
            self._field = unknown_field(self.grid, z_min=self.z_min)
        return self._field

    def __call__(self, origin, h: float, dims):
        """(lower, upper) (dims) float32 on the lattice, or None if it is not aligned with
        the voxels."""

        if not aligned(self.grid, origin, h):
            return None
        key = (tuple(np.asarray(origin, float).tolist()), float(h), tuple(int(n) for n in dims))
        if key != self._key:
            self._value = unknown_on_lattice(
                self.field, self.grid, origin, h, dims, self.z_min, self.exact_m
            )
            self._key = key
        return self._value[:2]


def lattice_bounds(grid, floor_z: float, exact_m: float) -> tuple:
    """(room, floor) :class:`LatticeBounds` of ``grid`` (the floor's with the floor rule)."""
    return LatticeBounds(grid, None, exact_m), LatticeBounds(grid, floor_z, exact_m)


def _merged(room, unk, grid, z_min=None, exact_m: float = EXACT_M, pre=None):
    """The room field with the unknown space merged in (node values: min). On a lattice
    aligned with the voxels: :func:`unknown_on_lattice` (exact within ``exact_m``);
    otherwise the unknown field's bounds are sampled at the room's nodes."""
    import time

    t0 = time.perf_counter()
    extra = {}
    if aligned(grid, room.origin, room.h):
        if pre is None:
            pre = LatticeBounds(grid, z_min, exact_m)
            pre._field = unk
        lo_u, hi_u = pre(room.origin, room.h, room.dims)
        ex = pre._value[2]
        gap = far_gap_m(grid, room.h)
        extra = {"exact_m": ex, "far_gap_m": gap, "merge_time_s": time.perf_counter() - t0}
    else:
        nodes = np.stack(
            np.meshgrid(*[np.arange(n) for n in room.dims], indexing="ij"), axis=-1
        ).reshape(-1, 3)
        lo_u = np.empty(len(nodes), np.float32)
        hi_u = np.empty(len(nodes), np.float32)
        for s in range(0, len(nodes), 2_000_000):
            a, b = unk.bounds(room.origin + room.h * nodes[s : s + 2_000_000])
            lo_u[s : s + 2_000_000], hi_u[s : s + 2_000_000] = a, b
        lo_u, hi_u = lo_u.reshape(room.dims), hi_u.reshape(room.dims)
        extra = {"far_gap_m": unk.worst_gap_m(), "merge_time_s": time.perf_counter() - t0}
    info = dict(room.info)
    info["unknown"] = {**unk.info, **extra}
    return dataclasses.replace(
        room,
        lo=np.minimum(room.lo, lo_u),
        hi=np.minimum(room.hi, hi_u),
        has_hollow=True,  # outside the grid: unknown
        info=info,
    )


def attach(world, grid, pre=None) -> None:
    """Make ``grid`` (a :class:`~flexdrake.occupancy.map.VoxelGrid`) the unknown space of
    ``world``: its fields get the unknown space merged in (kept apart for the reports).
    ``pre`` : the (room, floor) :class:`LatticeBounds` the fields were built with, if any."""
    if world.field is None:
        raise InputError("unknown space: the world has no room to merge it with")
    if getattr(world, "_room_field", None) is None:
        world._room_field = world.field
        world._room_floor_field = world.floor_field
    world.unknown_grid = grid
    _rebuild(world, pre)


def exact_range_m(world, h: float) -> float:
    """How far from unknown space its merged distances are exact (m): the world's band and a
    cell's diagonal (the nodes around any point within the band)."""
    return world.band_m + math.sqrt(3.0) * h


def _rebuild(world, pre=None) -> None:
    grid = world.unknown_grid
    exact = exact_range_m(world, world._room_field.h)
    if pre is None:
        pre = lattice_bounds(grid, world.floor_z, exact)
    world.unknown_field = pre[0].field
    world.field = _merged(world._room_field, pre[0].field, grid, None, exact, pre[0])
    world.floor_unknown_field = None
    if world._room_floor_field is not None:
        world.floor_unknown_field = pre[1].field
        world.floor_field = _merged(
            world._room_floor_field, pre[1].field, grid, world.floor_z, exact, pre[1]
        )
    # beyond the exact range the unknown space's node bounds are looser than the room's
    if getattr(world, "_deviation_far_room", None) is None:
        world._deviation_far_room = world.deviation_bound_far_m
    gap = world.field.info["unknown"]["far_gap_m"]
    world.deviation_bound_far_m = max(world._deviation_far_room, world.deviation_bound_m + gap)


def _leaves(world, q, name: str = "q"):
    """(leaf node indices (k,), their centres in world (k, 3) m) of the robot's sphere trees
    at ``q`` (nq,)."""
    q = world.check_q(q, name)
    R, p = world.fk.many(q[None])
    t = world.tree
    leaves = np.flatnonzero(t.leaf)
    lk = t.link[leaves]
    return leaves, np.einsum("nij,nj->ni", R[0, lk], t.centre_L[leaves]) + p[0, lk]


def _spheres(world, q, clearance_m: float):
    leaves, c = _leaves(world, q, "known_free")
    return c, world.tree.radius[leaves] + clearance_m


def known_free_grid(world, occupancy, known_free):
    """The occupancy map's voxel grid, grown to hold the robot at each known-free
    configuration (padded by the config's clearance), with that space carved known free."""
    clearance = world.config.known_free_clearance_m
    spheres = [_spheres(world, q, clearance) for q in known_free]
    lo, hi = occupancy.bounds
    pad = occupancy.config.padding_m
    lo, hi = lo - pad, hi + pad
    for c, r in spheres:
        lo = np.minimum(lo, (c - r[:, None]).min(axis=0) - pad)
        hi = np.maximum(hi, (c + r[:, None]).max(axis=0) + pad)
    t0 = time.perf_counter()
    grid = occupancy.grid(lo, hi)
    t1 = time.perf_counter()
    for c, r in spheres:
        grid.mark_free(c, r)
    times = getattr(world, "build_times_s", None)
    if times is not None:
        times["occupancy_grid"] = t1 - t0
        times["known_free_carve"] = time.perf_counter() - t1
    return grid


def carve(world, grid, q, clearance_m: float) -> int:
    """Mark the space the robot takes at ``q`` (nq,) in ``grid``, padded by ``clearance_m``
    (m), as known free (the world's fields are not touched). Returns the voxels changed."""
    if not (np.isfinite(clearance_m) and clearance_m >= 0):
        raise InputError(f"known-free clearance {clearance_m!r}: expected >= 0 m")
    c, r = _spheres(world, q, clearance_m)
    return grid.mark_free(c, r)


def mark_known_free(world, q, clearance_m: float) -> int:
    """:func:`carve` in the world's own grid, then rebuild the merged fields (a few seconds;
    pass the start pose to ``build_world(known_free=...)`` to carve before building: band
    nodes of the room that were left to unknown space keep bounds, not exact distances, when
    the carve uncovers them). Returns the number of voxels that changed."""
    if getattr(world, "unknown_grid", None) is None:
        return 0
    changed = carve(world, world.unknown_grid, q, clearance_m)
    if changed:
        _rebuild(world)
    return changed


def unknown_lower(world, centres: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """(n,) lower bound on the distance from each point (n, 3) to unknown space (the floor
    rule's field for the points marked ``floor``); +inf without unknown space."""
    out = np.full(len(centres), np.inf)
    if getattr(world, "unknown_field", None) is None:
        return out
    for fld, sel in ((world.unknown_field, ~floor), (world.floor_unknown_field, floor)):
        if fld is not None and sel.any():
            out[sel] = fld.bounds(centres[sel])[0]
    return out


def room_lower(world, centres: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """(n,) lower bound on the distance from each point to the room alone."""
    room = getattr(world, "_room_field", None) or world.field
    room_floor = getattr(world, "_room_floor_field", None) or world.floor_field
    out = np.full(len(centres), np.inf)
    for fld, sel in ((room, ~floor), (room_floor, floor)):
        if fld is not None and sel.any():
            out[sel] = fld.bounds(centres[sel])[0]
    return out


def unknown_contacts(world, link, centre, lb, floor):
    """Split raw contact spheres (link (k,), centre (k, 3), lower bound (k,), floor (k,))
    into those whose nearer obstacle is unknown space: returns (mask (k,), list of
    (link index, lower bound, voxel centre (3,)) one per link)."""
    from flexdrake.occupancy.map import nearest_unknown_centre

    k = len(centre)
    if getattr(world, "unknown_field", None) is None or k == 0:
        return np.zeros(k, bool), []
    u = unknown_lower(world, centre, floor)
    r = room_lower(world, centre, floor)
    mask = u < r
    out = []
    for li in np.unique(link[mask]):
        sel = np.flatnonzero(mask & (link == li))
        i = sel[np.argmin(lb[sel])]
        z_min = world.floor_z if floor[i] else None
        v = nearest_unknown_centre(world.unknown_grid, centre[i][None], z_min)[0]
        out.append((int(li), float(lb[i]), v))
    return mask, out


def leaf_unknown_clearance(world, q) -> tuple[float, tuple | None]:
    """(lower bound on the distance from the robot at q to unknown space, (link index,
    voxel centre) of the nearest, or None); +inf without unknown space."""
    if getattr(world, "unknown_field", None) is None:
        return np.inf, None
    t = world.tree
    leaves, c = _leaves(world, q)
    lk = t.link[leaves]
    floor = world._node_floor[leaves]
    r = t.radius[leaves]
    d = unknown_lower(world, c, floor) - r
    # the exact distances to the unknown voxels' boxes where the field's bound is low
    # (:mod:`.exact`; between nodes the field loses up to half a cell diagonal)
    near = np.flatnonzero(d < world.margin_m + 0.05)
    if len(near):
        from flexdrake.world.exact import unknown_distance

        reach = world.margin_m + 0.05 + r[near]
        e = unknown_distance(world, c[near], floor[near], reach) - r[near]
        d[near] = np.maximum(d[near], e)
    i = int(np.argmin(d))
    from flexdrake.occupancy.map import nearest_unknown_centre

    z_min = world.floor_z if floor[i] else None
    v = nearest_unknown_centre(world.unknown_grid, c[i][None], z_min)[0]
    return float(d[i]), (int(lk[i]), v)


def warn_free_mode() -> None:
    warnings.warn(
        "unknown='free': space no scanner saw is treated as empty (the robot may be called "
        "free where nothing is known)",
        stacklevel=3,
    )


# -- unknown voxels as a distance field (exact at the voxels' corners) --------------------
def _corner_distances(cells: np.ndarray, h: float, inside_depth=None) -> np.ndarray:
    """Exact signed distance (float32, m) at every corner of a lattice of cubic cells (edge
    ``h``) to the union of the cells where ``cells`` (a, b, c) is True; the cells around
    the lattice count as True. Shape (a + 1, b + 1, c + 1); negative inside the union.

    inside_depth : optional function (corner indices (k, 3)) -> (k,) upper bounds on the
        depth of those corners inside the union (then their value is minus it, a valid
        lower bound, and the second distance transform is saved)."""
    from flexdrake.world.lattice import edt

    P = np.pad(cells, 1, constant_values=True)
    # a corner touches the union if one of its 8 cells is in it (separable: OR along each
    # axis), and touches its outside unless all 8 are (AND)
    touch_in, all_in = P, P
    for axis in range(3):
        a = tuple(slice(None, -1) if k == axis else slice(None) for k in range(3))
        b = tuple(slice(1, None) if k == axis else slice(None) for k in range(3))
        touch_in, all_in = touch_in[a] | touch_in[b], all_in[a] & all_in[b]
    touch_out = ~all_in
    # the nearest point of a lattice-aligned cube to a lattice point is a lattice point of
    # its closure, so the EDT of the corners touching the union is exact at the corners
    d = edt(touch_in, h)
    inside = ~touch_out
    if inside.any() and inside_depth is not None:
        d[inside] = -inside_depth(np.argwhere(inside))
    elif inside.any():
        d_in = edt(touch_out, h) if touch_out.any() else None
        d[inside] = -d_in[inside] if d_in is not None else -np.inf
    d[touch_in & touch_out] = 0.0
    return d


def unknown_cells(grid: VoxelGrid, origin, h: float, dims, z_min: float | None = None):
    """(dims - 1) bool: the cells of the lattice ``origin + h * index`` (dims nodes per axis)
    whose centre lies in an unknown voxel of ``grid`` (or outside it). Exact (each cell inside
    one voxel) when the lattice is aligned with the voxels: (grid.lo - origin) / h and
    resolution / h integers."""
    unk = grid.unknown_mask(z_min)
    P = np.pad(unk, 1, constant_values=True)
    idx = []
    for a in range(3):
        c = origin[a] + h * (np.arange(dims[a] - 1) + 0.5)
        i = np.floor((c - grid.lo[a]) / grid.resolution_m).astype(np.int64)
        idx.append(np.clip(i, -1, grid.dims[a]) + 1)
    return P[np.ix_(*idx)]


def aligned(grid: VoxelGrid, origin, h: float) -> bool:
    """Whether the lattice ``origin + h * index`` has every voxel face of ``grid`` on it."""
    k = grid.resolution_m / h
    off = (grid.lo - np.asarray(origin, float)) / h
    return abs(k - round(k)) < 1e-6 and bool(np.all(np.abs(off - np.round(off)) < 1e-6))


def unknown_field(grid: VoxelGrid, z_min: float | None = None):
    """A signed :class:`~flexdrake.world.field.DistanceField` of the unknown space of
    ``grid`` on its voxel corners: node values are exact (see the module docstring),
    negative inside unknown space, and everything outside the grid is unknown (its lower
    bound is -inf there). With ``z_min``, unknown voxels entirely below it are left out
    (the floor rule)."""
    from flexdrake.world.field import F32_EPS_M, DistanceField

    t0 = time.perf_counter()
    r = grid.resolution_m
    unk = grid.unknown_mask(z_min)
    d = _corner_distances(unk, r)
    info = {
        "resolution_m": r,
        "dims": list(unk.shape),
        "unknown_voxels": int(unk.sum()),
        "time_s": time.perf_counter() - t0,
    }
    return DistanceField(
        origin=grid.lo.copy(),
        h=float(r),
        dims=tuple(int(v) for v in d.shape),
        lo=d - np.float32(F32_EPS_M),
        hi=d + np.float32(F32_EPS_M),
        env_lo=grid.lo.copy(),
        env_hi=grid.hi.copy(),
        has_hollow=True,  # outside the grid: unknown, lower bound -inf
        info=info,
    )
