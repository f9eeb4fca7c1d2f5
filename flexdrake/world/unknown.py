"""Unknown space in the collision world: an obstacle of its own, merged into the room's field.

With ``unknown="unsafe"`` (the default for environments whose scans came with stations), a
robot part that overlaps space no scanner saw is not free. The unknown space's field
(:func:`flexdrake.world.occupancy.unknown_field`, exact on its nodes) is sampled at the room
field's nodes as lower and upper bounds and merged into them by ``min``: the distance to the
union of the room and the unknown space is the smaller of the two distances, still
1-Lipschitz, and the field's between-node bounds (Lipschitz, Jensen) hold for it, so
``check`` and ``check_many`` cost the same as without unknown space. Outside the room's grid
everything is unknown (lower bound -inf). Contacts whose nearer obstacle is the unknown space
get ``kind: "unknown"`` with the centre of the nearest unknown voxel.

The robot's own start pose sits where the scanner could not see: :func:`mark_known_free`
marks the space the robot's spheres take at a configuration, padded by a clearance, as known
free (the robot was standing there).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from flexdrake.errors import InputError

MODES = ("unsafe", "free")
#: the unknown distances merged into a field are exact up to this far from its grid (m)
EXTEND_M = 0.5


def rays_of_files(environment, unit: str = "m", placement=None):
    """An :class:`~flexdrake.world.occupancy.OccupancyMap` of the scan files among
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
    return env.occupancy


def check_mode(mode: str | None) -> str | None:
    if mode is not None and mode not in MODES:
        raise InputError(f"unknown = {mode!r}: expected one of {MODES}")
    return mode


def _merged(room, unk, grid, z_min=None):
    """The room field with the unknown space merged in (node values: min). On a lattice
    aligned with the voxels the unknown distances are computed exactly at the room's nodes
    (one distance transform); otherwise the unknown field's bounds are sampled there."""
    from flexdrake.world.field import F32_EPS_M
    from flexdrake.world.occupancy import _corner_distances, aligned, unknown_cells

    if aligned(grid, room.origin, room.h):
        # the lattice is extended by E on every side and what lies beyond the extension
        # counts as unknown: values are exact up to E from the room's lattice and lower
        # bounds beyond (the floor field is a thin slab of the grid)
        e = int(np.ceil(EXTEND_M / room.h))
        origin_x = room.origin - e * room.h
        dims_x = tuple(int(n) + 2 * e for n in room.dims)
        cells = unknown_cells(grid, origin_x, room.h, dims_x, z_min)
        # depth inside unknown space: the voxel corner nearest each room node, whose exact
        # depth plus the offset bounds the node's depth (1-Lipschitz)
        k = round(grid.resolution_m / room.h)
        off = np.rint((origin_x - grid.lo) / room.h).astype(np.int64)
        vd = np.asarray(-unk.lo, np.float64)  # depth (>= 0 inside) at the voxel corners

        def depth(ij):
            g = ij + off
            v = np.clip(np.rint(g / k).astype(np.int64), 0, np.array(vd.shape) - 1)
            dist = room.h * np.linalg.norm(g - v * k, axis=1)
            return (vd[v[:, 0], v[:, 1], v[:, 2]] + dist).astype(np.float32)

        d = _corner_distances(cells, room.h, inside_depth=depth)
        d = d[e : e + room.dims[0], e : e + room.dims[1], e : e + room.dims[2]]
        lo_u, hi_u = d - np.float32(F32_EPS_M), d + np.float32(F32_EPS_M)
        hi_u = np.where(d < 0, np.float32(0.0), hi_u)  # inside: only <= 0 is known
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
    info = dict(room.info)
    info["unknown"] = unk.info
    return dataclasses.replace(
        room,
        lo=np.minimum(room.lo, lo_u),
        hi=np.minimum(room.hi, hi_u),
        has_hollow=True,  # outside the grid: unknown
        info=info,
    )


def attach(world, grid) -> None:
    """Make ``grid`` (a :class:`~flexdrake.world.occupancy.VoxelGrid`) the unknown space of
    ``world``: its fields get the unknown space merged in (kept apart for the reports)."""
    if world.field is None:
        raise InputError("unknown space: the world has no room to merge it with")
    if getattr(world, "_room_field", None) is None:
        world._room_field = world.field
        world._room_floor_field = world.floor_field
    world.unknown_grid = grid
    _rebuild(world)


def _rebuild(world) -> None:
    from flexdrake.world.occupancy import unknown_field

    grid = world.unknown_grid
    world.unknown_field = unknown_field(grid)
    world.field = _merged(world._room_field, world.unknown_field, grid)
    world.floor_unknown_field = None
    if world._room_floor_field is not None:
        world.floor_unknown_field = unknown_field(grid, z_min=world.floor_z)
        world.floor_field = _merged(
            world._room_floor_field, world.floor_unknown_field, grid, world.floor_z
        )


def _leaves(world, q, name: str = "q"):
    """(leaf node indices (k,), their centres in world (k, 3) m) of the robot's sphere trees
    at ``q`` (nq,)."""
    q = world.check_q(q, name)
    R, p = world.kin.poses(q[None])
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
    grid = occupancy.grid(lo, hi)
    for c, r in spheres:
        grid.mark_free(c, r)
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
    pass the start pose to ``build_world(known_free=...)`` to carve before building).
    Returns the number of voxels that changed."""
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
    from flexdrake.world.occupancy import nearest_unknown_centre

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
    d = unknown_lower(world, c, floor) - t.radius[leaves]
    i = int(np.argmin(d))
    from flexdrake.world.occupancy import nearest_unknown_centre

    z_min = world.floor_z if floor[i] else None
    v = nearest_unknown_centre(world.unknown_grid, c[i][None], z_min)[0]
    return float(d[i]), (int(lk[i]), v)


def warn_free_mode() -> None:
    warnings.warn(
        "unknown='free': space no scanner saw is treated as empty (the robot may be called "
        "free where nothing is known)",
        stacklevel=3,
    )
