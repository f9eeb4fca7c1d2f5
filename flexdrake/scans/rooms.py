"""Generated plant rooms: rooms nobody tuned for, for benchmarks and tests.

:func:`plant_room` draws a closed room from a seed: a floor slab, four walls and a ceiling, a
partition with a doorway, pipes at several heights (along the walls and across the room,
horizontal and vertical), a tank and cabinets, and scanner stations on free floor. Every part
is a watertight trimesh in the world frame (metres, floor top at z = 0, the robot's base at
the origin facing +x), so an independent exact signed distance to the truth is always at hand.

The crawler's parking box (:attr:`PlantRoom.keepout_W`) around the origin is kept clear of
every obstacle so that the robot fits in its transport posture; the clutter starts just
outside it, within the arm's reach, so straight joint segments are often blocked.

Seeds: tests use seeds below 1000; benchmarks use seeds from 1000 up, so that a benchmark's
figures come from rooms no test saw.

>>> room = plant_room(1000)                                    # doctest: +SKIP
>>> sorted(room.scene)[:3], room.stations_W.shape               # doctest: +SKIP
(['cabinet_0', 'ceiling', 'floor'], (3, 3))
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flexdrake.scans.scene import Scene, _box, _pipe

#: The crawler's parking box (x0, y0, z0, x1, y1, z1), metres, robot frame at the origin:
#: the crawler (1.4 m x 0.9 m, its column at x = 0.25 m) with 0.35 m to spare, up to the
#: column's top.
KEEPOUT_W = (-1.05, -0.8, 0.0, 1.3, 0.8, 2.1)


@dataclasses.dataclass
class PlantRoom:
    """A generated room.

    scene : Scene, watertight parts in world, metres
    stations_W : (k, 3) float, metres, scanner origins on free floor (1.3-1.7 m tripods)
    keepout_W : (2, 3) float, metres, the box around the origin kept free of obstacles
    size_m : (3,) float, metres, inner length (x), width (y), height (z)
    seed : int
    """

    scene: Scene
    stations_W: np.ndarray
    keepout_W: np.ndarray
    size_m: np.ndarray
    seed: int
    ceiling: bool = True
    #: obstacle primitives ('box', lo (3,), hi (3,)) and ('cyl', centre_xy (2,), z0, z1,
    #: radius) with their part names, for placement tests
    primitives: list = dataclasses.field(default_factory=list)

    def distance_to_obstacles(self, p_W: np.ndarray) -> np.ndarray:
        """(n,) float, metres: a lower bound on the distance from each point (n, 3) to the
        obstacles (walls, pipes, tank, cabinets, ceiling; not the floor). Negative inside."""
        p = np.atleast_2d(np.asarray(p_W, float))
        out = np.full(len(p), np.inf)
        for prim in self.primitives:
            out = np.minimum(out, _prim_distance(prim, p))
        return out


def _prim_distance(prim, p: np.ndarray) -> np.ndarray:
    if prim[0] == "box":
        lo, hi = prim[1], prim[2]
        c, h = (lo + hi) / 2, (hi - lo) / 2
        q = np.abs(p - c) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)
    if prim[0] == "seg":  # a capsule-bounded pipe: segment a-b, radius r
        a, b, r = prim[1], prim[2], prim[3]
        ab = b - a
        t = np.clip(((p - a) @ ab) / (ab @ ab), 0.0, 1.0)
        return np.linalg.norm(p - (a + t[:, None] * ab), axis=1) - r
    raise ValueError(prim[0])


def _overlaps_keepout(lo, hi, keep, gap=0.0) -> bool:
    return bool(np.all(lo < keep[1] + gap) and np.all(hi > keep[0] - gap))


def plant_room(seed: int, *, ceiling: bool = True, n_stations: int = 3) -> PlantRoom:
    """A plant room drawn from ``seed`` (see the module docstring).

    Parameters
    ----------
    seed : int; the same seed gives the same room
    ceiling : bool, a ceiling slab over the room (every real room has one)
    n_stations : int >= 1, scanner stations

    Returns
    -------
    PlantRoom
    """
    import trimesh

    rng = np.random.default_rng([seed, 20261221])
    keep = np.array(KEEPOUT_W, float).reshape(2, 3)
    L = rng.uniform(5.5, 8.0)
    W = rng.uniform(5.0, 7.0)
    H = rng.uniform(2.6, 3.4)
    t = 0.2
    # the room's inner box, the origin placed at random inside it (the keepout inside with
    # at least 0.4 m to the walls on every side)
    x0 = -rng.uniform(-keep[0, 0] + 0.4, L - keep[1, 0] - 0.4)
    y0 = -rng.uniform(-keep[0, 1] + 0.4, W - keep[1, 1] - 0.4)
    lo_in, hi_in = np.array([x0, y0, 0.0]), np.array([x0 + L, y0 + W, H])
    s = Scene()
    prims: list = []

    def box(name, lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        s[name] = _box(lo, hi)
        prims.append(("box", lo, hi, name))

    s["floor"] = _box([x0 - t, y0 - t, -0.2], [x0 + L + t, y0 + W + t, 0.0])
    box("wall_0", [x0 - t, y0 - t, 0], [x0 + L + t, y0, H])  # south
    box("wall_1", [x0 - t, y0 + W, 0], [x0 + L + t, y0 + W + t, H])  # north
    box("wall_2", [x0 - t, y0, 0], [x0, y0 + W, H])  # west
    box("wall_3", [x0 + L, y0, 0], [x0 + L + t, y0 + W, H])  # east
    if ceiling:
        box("ceiling", [x0 - t, y0 - t, H], [x0 + L + t, y0 + W + t, H + 0.2])

    # a partition across x with a doorway, on the side with more room beyond the keepout
    room_east = lo_in[0] + L - keep[1, 0]
    room_west = keep[0, 0] - lo_in[0]
    if max(room_east, room_west) > 1.6:
        if room_east >= room_west:
            xp = rng.uniform(keep[1, 0] + 0.5, lo_in[0] + L - 0.8)
        else:
            xp = rng.uniform(lo_in[0] + 0.8, keep[0, 0] - 0.6)
        door_w = rng.uniform(0.9, 1.3)
        door_h = rng.uniform(2.0, min(2.3, H - 0.2))
        yd = rng.uniform(y0 + 0.3, y0 + W - 0.3 - door_w)
        tp = 0.12
        box("partition_0", [xp, y0, 0], [xp + tp, yd, H])
        box("partition_1", [xp, yd + door_w, 0], [xp + tp, y0 + W, H])
        box("partition_2", [xp, yd, door_h], [xp + tp, yd + door_w, H])

    def free_of_keepout(lo, hi, gap=0.05):
        return not _overlaps_keepout(np.asarray(lo), np.asarray(hi), keep, gap)

    # pipes: horizontal runs across the room and along walls, vertical risers
    n_pipes = int(rng.integers(3, 7))
    k = 0
    for _ in range(60):
        if k >= n_pipes:
            break
        d = rng.uniform(0.05, 0.3)
        r = d / 2
        kind = rng.choice(["x", "y", "z"], p=[0.4, 0.4, 0.2])
        if kind == "z":
            xy = rng.uniform(lo_in[:2] + r, hi_in[:2] - r)
            a, b = np.r_[xy, 0.0], np.r_[xy, H]
        else:
            z = rng.uniform(0.35, H - 0.15 - r)
            ax = 0 if kind == "x" else 1
            other = 1 - ax
            a = np.zeros(3)
            a[other] = rng.uniform(lo_in[other] + r, hi_in[other] - r)
            a[2] = z
            b = a.copy()
            a[ax], b[ax] = lo_in[ax], hi_in[ax]
        plo, phi = np.minimum(a, b) - r, np.maximum(a, b) + r
        if not free_of_keepout(plo, phi):
            continue
        s[f"pipe_{k}"] = _pipe(a, b, d, sections=24)
        prims.append(("seg", a, b, r, f"pipe_{k}"))
        k += 1

    def place_box(name, size, against_wall: bool):
        for _ in range(80):
            sx, sy, sz = size
            if rng.random() < 0.5:
                sx, sy = sy, sx
            lo = np.r_[rng.uniform(lo_in[:2], hi_in[:2] - [sx, sy]), 0.0]
            if against_wall:  # snap to the nearest wall
                dists = [lo[0] - lo_in[0], hi_in[0] - lo[0] - sx, lo[1] - lo_in[1]]
                dists.append(hi_in[1] - lo[1] - sy)
                j = int(np.argmin(dists))
                lo = lo.copy()
                if j == 0:
                    lo[0] = lo_in[0]
                elif j == 1:
                    lo[0] = hi_in[0] - sx
                elif j == 2:
                    lo[1] = lo_in[1]
                else:
                    lo[1] = hi_in[1] - sy
            hi = lo + np.array([sx, sy, sz])
            if free_of_keepout(lo, hi, 0.1):
                box(name, lo, hi)
                return True
        return False

    for i in range(int(rng.integers(1, 4))):
        place_box(
            f"cabinet_{i}",
            (rng.uniform(0.6, 1.2), rng.uniform(0.4, 0.6), rng.uniform(1.2, 2.0)),
            against_wall=True,
        )
    # a tank: a vertical closed cylinder on the floor
    for _ in range(80):
        rt = rng.uniform(0.35, 0.7)
        ht = rng.uniform(1.2, min(2.4, H - 0.2))
        c = rng.uniform(lo_in[:2] + rt, hi_in[:2] - rt)
        lo, hi = np.r_[c - rt, 0.0], np.r_[c + rt, ht]
        if free_of_keepout(lo, hi, 0.2):
            s["tank"] = trimesh.creation.cylinder(
                radius=rt, segment=[[*c, 0.0], [*c, ht]], sections=48
            )
            # a lower bound of the distance to the cylinder: the distance to its bounding
            # box (the cylinder lies inside the box)
            prims.append(("box", lo, hi, "tank"))
            break

    room = PlantRoom(
        scene=s,
        stations_W=np.zeros((0, 3)),
        keepout_W=keep,
        size_m=np.array([L, W, H]),
        seed=seed,
        ceiling=ceiling,
        primitives=list(prims),
    )
    room.stations_W = _stations(room, rng, n_stations, lo_in, hi_in)
    return room


def _stations(room: PlantRoom, rng, n: int, lo_in, hi_in) -> np.ndarray:
    """n tripod positions: the first inside the keepout (the robot is not there yet), the
    others on free floor at least 0.4 m from every obstacle, spread apart."""
    keep = room.keepout_W
    out = [np.r_[rng.uniform(keep[0, :2] + 0.2, keep[1, :2] - 0.2), rng.uniform(1.3, 1.7)]]
    cand = np.c_[
        rng.uniform(lo_in[0] + 0.4, hi_in[0] - 0.4, 4000),
        rng.uniform(lo_in[1] + 0.4, hi_in[1] - 0.4, 4000),
        rng.uniform(1.3, 1.7, 4000),
    ]
    # free at the tripod's foot, its head and in between
    clear = np.ones(len(cand), bool)
    for z in (0.1, 0.8, None):
        q = cand.copy()
        if z is not None:
            q[:, 2] = z
        clear &= room.distance_to_obstacles(q) > 0.4
    cand = cand[clear]
    while len(out) < n and len(cand):
        d = np.min(np.linalg.norm(cand[:, None, :2] - np.array(out)[None, :, :2], axis=2), axis=1)
        j = int(np.argmax(d))  # the farthest from the stations so far
        out.append(cand[j])
        cand = np.delete(cand, j, axis=0)
    return np.array(out[:n], float)
