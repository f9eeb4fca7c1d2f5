"""Where a room's mesh lets rays through: the rays of
:func:`flexdrake.environment.quality.ray_stops` that end on surface a station sees and pass
the mesh, grouped by the true part they hit.

Used by ``benchmarks/mesh.py --rooms N --misses``. The part of a ray is the part whose own
first hit is the scene's (each part cast alone); the incidence is the angle between the ray and
the true surface's normal, and the station incidence the smallest angle between that normal
and the direction to a station that sees the point (grazing flanks read 60-90 degrees).
"""

from __future__ import annotations

import numpy as np


def misses_by_part(mesh, room, probes: dict, top: int = 6) -> list[tuple[str, int, float, float]]:
    """The parts with most passing seen rays.

    mesh : trimesh.Trimesh, the mesh measured
    room : flexdrake.scans.rooms.PlantRoom
    probes : dict of :func:`flexdrake.environment.quality.room_probes` (origins, dirs)
    top : int, parts returned

    Returns a list of (part name, passing rays, median ray incidence in degrees, median
    station incidence in degrees), most rays first.
    """
    from flexdrake.environment import quality as Q

    scene = room.scene
    o, d = probes["origins"], probes["dirs"]
    stations = np.asarray(room.stations_W, float)
    r = Q.ray_outcomes(mesh, scene, o, d, stations)
    idx, p, n, cos, truth = r["idx"], r["p"], r["normals"], r["cos"], r["truth"]
    fail = np.flatnonzero(r["seen"] & ~r["deep"])
    if len(fail) == 0:
        return []
    names = list(scene.keys())
    t_part = np.stack([Q.cast(Q.raycaster(scene[k]), o[idx[fail]], d[idx[fail]]) for k in names])
    who = np.argmin(t_part, axis=0)
    n_f = n[fail] * np.sign(-np.einsum("ij,ij->i", n[fail], d[idx[fail]]))[:, None]
    st_cos = np.full(len(fail), -1.0)
    for st in stations:  # the stations that see each point, one at a time
        sees = Q.seen_from(truth, p[fail], st[None], n[fail])
        to_st = st - p[fail]
        to_st /= np.linalg.norm(to_st, axis=1, keepdims=True)
        c = np.einsum("ij,ij->i", n_f, to_st)
        st_cos = np.where(sees, np.maximum(st_cos, c), st_cos)
    inc = np.degrees(np.arccos(np.clip(cos[fail], 0.0, 1.0)))
    st_inc = np.degrees(np.arccos(np.clip(st_cos, -1.0, 1.0)))
    counts = np.bincount(who, minlength=len(names))
    out = []
    for i in np.argsort(-counts, kind="stable")[:top]:
        if counts[i]:
            sel = who == i
            out.append(
                (
                    names[i],
                    int(counts[i]),
                    float(np.median(inc[sel])),
                    float(np.median(st_inc[sel])),
                )
            )
    return out


def format_misses(rows: list[tuple[str, int, float, float]], n_seen: int) -> str:
    """One line: each part's passing rays (share of the seen rays) and median incidences."""
    if not rows:
        return " none"
    cells = [
        f"{name} {k} ({100 * k / max(n_seen, 1):.2f} %, ray {inc:.0f} deg, station {st:.0f} deg)"
        for name, k, inc, st in rows
    ]
    return " " + "; ".join(cells)
